"""GPT checkpoints: ``NAME.json`` (what the model is and where it came from) + ``NAME.safetensors`` (its weights).

Loading reads JSON and safetensors only, so it never unpickles, and every way a
file can fail to fit (another format or normalisation, unknown fields, a preset
that does not exist, weights of other shapes, a truncated or foreign file) raises
``CheckpointError`` saying what is wrong and what to do.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from mtd_ros.core.features import NORM_FEATURES, NORMALISATION
from mtd_ros.core.scenario import FEATURES
from mtd_ros.core.tasks import ACTIONS, TASKS
from mtd_ros.gpt.inputs import state_dim
from mtd_ros.gpt.model import GPT, PRESETS

FORMAT = "mtd_ros/GPT/1"
RETRAIN = "train a new one with `mtd train-gpt --data DIR -o OUT`"
RESEARCH_HEADS = {
    "value_head": "the outcome head: drive it with `gpt_value:checkpoint=PATH` (mtd_ros.research.outcome_head)",
    "shield_head": "a shield head: drive it with `gpt_shield:checkpoint=PATH` (mtd_ros.research.shield)",
}
"""Config fields of the experiments' models (``mtd_ros.research.heads``). Older checkpoints hold them; off, they
mean this model and are dropped; on, the checkpoint is a research model's, and loading it here says whose."""


class CheckpointError(ValueError):
    """A GPT checkpoint that cannot be loaded, or does not fit; the text says why."""


@dataclass
class Checkpoint:
    model: GPT
    meta: dict[str, Any]
    path: Path

    @property
    def vehicles_count(self) -> int:
        return int(self.meta["observation"]["vehicles_count"])

    @property
    def target_returns(self) -> dict[str, float]:
        return {t: float(v) for t, v in self.meta["target_returns"].items()}


def resolve(path: str | Path) -> Path:
    """``NAME.json``, ``NAME.safetensors``, ``NAME`` or a folder holding ``gpt.json``."""
    p = Path(path)
    if p.is_dir():
        return p / "gpt.json"
    return p if p.suffix == ".json" else p.with_suffix(".json")


def save(model: GPT, path: str | Path, *, preset: str, vehicles_count: int, meta: dict[str, Any]) -> Path:
    """Write ``path`` (.json) and its weights beside it; returns the JSON path."""
    from safetensors.torch import save_file

    path = resolve(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    weights = path.with_suffix(".safetensors")
    tensors = {k: v.detach().cpu().contiguous().clone() for k, v in model.state_dict().items()}
    save_file(tensors, str(weights))
    doc = {
        "format": FORMAT,
        "preset": preset,
        "config": model.config.to_dict(),
        "observation": {"env_features": list(FEATURES), "vehicles_count": int(vehicles_count),
                        "normalisation": NORMALISATION, "features": list(NORM_FEATURES)},
        "actions": list(ACTIONS),
        "tasks": list(TASKS),
        **meta,
        "weights": weights.name,
        "weights_sha256": hashlib.sha256(weights.read_bytes()).hexdigest(),
    }
    path.write_text(json.dumps(doc, indent=1) + "\n")
    return path


def load(path: str | Path, *, vehicles_count: int | None = None, device: str = "cpu",
         model_class: type[GPT] = GPT) -> Checkpoint:
    """Load a checkpoint; with ``vehicles_count``, check that it fits the scenario's observations. ``model_class``
    (a ``GPT`` subclass with its ``config_class``) is for the experiments' models (``mtd_ros.research``)."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    p = resolve(path)
    if not p.is_file():
        raise CheckpointError(f"no GPT checkpoint at {path} (looked for {p}); {RETRAIN}")
    try:
        meta = json.loads(p.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CheckpointError(f"{p}: not a JSON GPT checkpoint ({exc}); the file is corrupt or not one: "
                              f"copy it again or {RETRAIN}") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        found = meta.get("format") if isinstance(meta, dict) else type(meta).__name__
        raise CheckpointError(f"{p}: format {found!r}, expected {FORMAT!r}: not a GPT checkpoint of this code")
    missing = [k for k in ("preset", "config", "observation", "target_returns") if k not in meta]
    if missing:
        raise CheckpointError(f"{p}: missing {missing}; the file is incomplete: {RETRAIN}")
    if meta["preset"] not in PRESETS:
        raise CheckpointError(f"{p}: unknown preset {meta['preset']!r} (known: {', '.join(PRESETS)}); "
                              "it was written by other code")
    known = {f.name for f in fields(model_class.config_class)}
    fields_given = dict(meta["config"])
    for name in set(RESEARCH_HEADS) - known:
        if fields_given.get(name):
            raise CheckpointError(f"{p}: this checkpoint has {RESEARCH_HEADS[name]}")
        fields_given.pop(name, None)
    unknown = sorted(set(fields_given) - known)
    if unknown:
        raise CheckpointError(f"{p}: config fields {unknown} are unknown to this code (known: {sorted(known)}); "
                              "it was written by a newer or other version")
    try:
        config = model_class.config_class(**fields_given)
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"{p}: bad model config: {exc}") from None
    obs = meta["observation"]
    if obs.get("normalisation") != NORMALISATION or tuple(obs.get("features", ())) != NORM_FEATURES:
        raise CheckpointError(f"{p}: trained with normalisation {obs.get('normalisation')!r}, this code implements "
                              f"{NORMALISATION!r} (mtd_ros.core.features): retrain on this code's features")
    if tuple(obs.get("env_features", ())) != FEATURES:
        raise CheckpointError(f"{p}: trained on observation features {obs.get('env_features')}, the env gives "
                              f"{list(FEATURES)}")
    count = int(obs["vehicles_count"])
    fits = state_dim(config.inputs, count)
    if config.state_dim != fits:
        raise CheckpointError(f"{p}: state_dim {config.state_dim} does not fit inputs {config.inputs!r} of "
                              f"vehicles_count {count} ({fits}: {count} x "
                              f"{len(NORM_FEATURES)} features, plus the rule's assessment with observation+rule_map)")
    if vehicles_count is not None and count != vehicles_count:
        raise CheckpointError(f"{p}: trained on {count} x {len(FEATURES)} observations (vehicles_count={count}), "
                              f"the scenario gives {vehicles_count} x {len(FEATURES)}: run the scenario with "
                              f"vehicles_count={count} or train on data of this scenario")
    weights = p.with_name(meta.get("weights", p.with_suffix(".safetensors").name))
    if not weights.is_file():
        raise CheckpointError(f"{p}: its weights file {weights} is missing; copy both files together")
    try:
        state = load_file(str(weights), device=device)
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"{weights}: not a readable safetensors file ({exc}); it is truncated or corrupt: "
                              f"copy it again or {RETRAIN}") from None
    model = model_class(config)
    expected = model.state_dict()
    problems = [f"{k} missing" for k in expected if k not in state]
    problems += [f"{k} unexpected" for k in state if k not in expected]
    problems += [f"{k} has shape {list(state[k].shape)}, the config needs {list(v.shape)}"
                 for k, v in expected.items() if k in state and state[k].shape != v.shape]
    if problems:
        shown = "; ".join(problems[:4]) + (f"; and {len(problems) - 4} more" if len(problems) > 4 else "")
        raise CheckpointError(f"{weights}: the weights do not fit the model in {p.name} ({shown}); the two files "
                              "are from different models: copy the pair that belongs together")
    model.load_state_dict(state, strict=True)
    model.to(device).eval()
    targets = meta["target_returns"]
    if not isinstance(targets, dict) or set(targets) != set(TASKS):
        raise CheckpointError(f"{p}: target_returns must give a return for each of {list(TASKS)}, got {targets!r}")
    return Checkpoint(model, meta, p)
