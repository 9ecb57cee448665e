"""The one trajectory container: what cloning and GPT training both read.

A ``Dataset`` holds whole episodes, step after step, in flat arrays (one row per
decision step) plus a per-episode table. Step ``t`` of an episode is: the
observation the policy saw (physical values, as recorded), the action executed
on the car (``actions``; in realtime mode a fallback replaces a missing
decision), the teacher's label for that state where one was recorded
(``teacher``, ``NO_LABEL`` elsewhere), the reward that step earned, the
return-to-go ``g_t = sum_{t' >= t} r_{t'}`` and the timestep ``t``.

On disk: ``DIR/data.safetensors`` (the arrays; safetensors never unpickles) and
``DIR/manifest.json`` (what the data is: sources with sha256, counts, scenario,
the command that built it). Both are written deterministically, so building
twice from the same bags gives byte-identical files.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from mtd_ros.core.provenance import file_sha256
from mtd_ros.core.scenario import FEATURES
from mtd_ros.core.tasks import OUTCOMES, TASKS

FORMAT = "mtd_ros/Dataset/1"
NO_LABEL = -1
NO_OUTCOME = -1
DATA_FILE = "data.safetensors"
MANIFEST_FILE = "manifest.json"
MAX_DATA_BYTES = 8 << 30
"""refuse a data file larger than this before reading it (a crafted or foreign file)"""

STEP_ARRAYS: dict[str, str] = {
    "obs": "float32", "actions": "int8", "teacher": "int8", "rewards": "float32", "rtg": "float32",
    "timesteps": "int32",
}
NO_PROBS = -1.0
OPTIONAL_STEP_ARRAYS: dict[str, tuple[str, float]] = {"action_outcomes": ("int8", NO_OUTCOME),
                                                      "teacher_probs": ("float32", NO_PROBS),
                                                      "go_outcomes": ("int8", NO_OUTCOME),
                                                      "stop_outcomes": ("int8", NO_OUTCOME)}
OUTCOME_ARRAYS = ("action_outcomes", "go_outcomes", "stop_outcomes")
"""(dtype, the value of a row not computed) of each step array a dataset may lack, each (steps, 3):
``action_outcomes``, 1 / 0 whether taking each action at that step, then the continuation policy, arrives
(``mtd research record --counterfactual``, ``mtd_ros.research.counterfactual``); ``teacher_probs``, the teacher's probability of each action
(``mtd dataset relabel``: what distillation learns from); ``go_outcomes`` / ``stop_outcomes``, 1 / 0 whether
speeding up throughout arrives (the speed-up column; the others are not recorded), and whether taking each action,
then slowing down, is not hit (``mtd research record --shield``, ``mtd_ros.research.shield``). The format keeps
them; the experiments read and write them. Data recorded without one still loads and mixes."""
EPISODE_ARRAYS: dict[str, str] = {
    "episode_start": "int64", "episode_length": "int32", "episode_task": "int8", "episode_seed": "int64",
    "episode_outcome": "int8", "episode_policy": "int16", "episode_return": "float32", "episode_id": "int64",
    "episode_source": "int16",
}


class DatasetError(ValueError):
    """A dataset folder that cannot be read as one; the text says what is wrong."""


@dataclass
class Episode:
    """One whole episode as the data stage sees it (``T`` decision steps)."""

    task: str
    seed: int
    episode: int
    policy: str
    outcome: str
    obs: np.ndarray  # (T, vehicles, len(FEATURES)) physical values
    actions: np.ndarray  # (T,) executed actions
    rewards: np.ndarray  # (T,) reward of each step
    teacher: np.ndarray | None = None  # (T,) teacher labels, NO_LABEL where none
    source: str = ""
    action_outcomes: np.ndarray | None = None  # (T, 3) counterfactual outcomes, NO_OUTCOME where none
    teacher_probs: np.ndarray | None = None  # (T, 3) the teacher's action probabilities, NO_PROBS where none
    go_outcomes: np.ndarray | None = None  # (T, 3) shield labels, speed up's column only; NO_OUTCOME where none
    stop_outcomes: np.ndarray | None = None  # (T, 3) shield labels, NO_OUTCOME where none

    @property
    def length(self) -> int:
        return int(len(self.actions))

    @property
    def ret(self) -> float:
        return float(np.sum(self.rewards, dtype=np.float64))


def returns_to_go(rewards: np.ndarray) -> np.ndarray:
    """``g_t = sum_{t' >= t} r_{t'}`` (undiscounted, as the Decision Transformer conditions on)."""
    r = np.asarray(rewards, dtype=np.float64)
    return np.cumsum(r[::-1])[::-1].astype(np.float32)


@dataclass
class Dataset:
    arrays: dict[str, np.ndarray]
    manifest: dict[str, Any] = field(default_factory=dict)

    # ---- building -----------------------------------------------------------

    @classmethod
    def from_episodes(cls, episodes: list[Episode], manifest: dict[str, Any] | None = None) -> "Dataset":
        """Pack episodes in the order given; ``manifest`` gains the counts and the policy / source tables."""
        policies = sorted({e.policy for e in episodes})
        sources = list(dict.fromkeys(e.source for e in episodes))
        if episodes:
            shapes = {e.obs.shape[1:] for e in episodes}
            if len(shapes) != 1:
                raise DatasetError(f"episodes of different observation shapes: {sorted(shapes)}")
        vehicles = episodes[0].obs.shape[1] if episodes else 0
        steps = sum(e.length for e in episodes)
        a: dict[str, np.ndarray] = {
            "obs": np.zeros((steps, vehicles, len(FEATURES)), np.float32),
            **{k: np.zeros(steps, dt) for k, dt in STEP_ARRAYS.items() if k != "obs"},
            **{k: np.zeros(len(episodes), dt) for k, dt in EPISODE_ARRAYS.items()},
        }
        for name, (dtype, missing) in OPTIONAL_STEP_ARRAYS.items():
            if any(getattr(e, name) is not None for e in episodes):
                a[name] = np.full((steps, 3), missing, dtype)
        start = 0
        for i, e in enumerate(episodes):
            if e.obs.shape[0] != e.length or len(e.rewards) != e.length:
                raise DatasetError(f"episode {e.episode} of {e.source}: {e.obs.shape[0]} observations, "
                                   f"{e.length} actions and {len(e.rewards)} rewards")
            s = slice(start, start + e.length)
            a["obs"][s] = e.obs
            a["actions"][s] = e.actions
            a["teacher"][s] = NO_LABEL if e.teacher is None else e.teacher
            a["rewards"][s] = e.rewards
            a["rtg"][s] = returns_to_go(e.rewards)
            a["timesteps"][s] = np.arange(e.length)
            for name in OPTIONAL_STEP_ARRAYS:
                if getattr(e, name) is not None:
                    a[name][s] = getattr(e, name)
            a["episode_start"][i], a["episode_length"][i] = start, e.length
            a["episode_task"][i] = TASKS.index(e.task)
            a["episode_seed"][i], a["episode_id"][i] = e.seed, e.episode
            a["episode_outcome"][i] = OUTCOMES.index(e.outcome)
            a["episode_policy"][i] = policies.index(e.policy)
            a["episode_return"][i] = e.ret
            a["episode_source"][i] = sources.index(e.source)
            start += e.length
        data = cls(a, dict(manifest or {}))
        data.manifest.update({"format": FORMAT, "features": list(FEATURES), "tasks": list(TASKS),
                              "outcomes": list(OUTCOMES), "policies": policies, "source_names": sources})
        data.manifest["counts"] = data.counts()
        return data

    # ---- what is in it ------------------------------------------------------

    @property
    def episodes(self) -> int:
        return int(len(self.arrays["episode_start"]))

    @property
    def steps(self) -> int:
        return int(len(self.arrays["actions"]))

    def counterfactual_steps(self) -> np.ndarray:
        """(steps,) bool: the steps whose ``action_outcomes`` are known (none in data recorded without them)."""
        if "action_outcomes" not in self.arrays:
            return np.zeros(self.steps, bool)
        return (self.arrays["action_outcomes"] != NO_OUTCOME).all(-1)

    def shield_steps(self) -> np.ndarray:
        """(steps,) bool: the steps with shield labels, go and stop outcomes (none in data recorded without them)."""
        if "go_outcomes" not in self.arrays or "stop_outcomes" not in self.arrays:
            return np.zeros(self.steps, bool)
        return ((self.arrays["go_outcomes"][:, -1] != NO_OUTCOME)  # speed up's: the one go outcome recorded
                & (self.arrays["stop_outcomes"] != NO_OUTCOME).all(-1))

    def teacher_prob_steps(self) -> np.ndarray:
        """(steps,) bool: the steps with the teacher's action probabilities (none in data without them)."""
        if "teacher_probs" not in self.arrays:
            return np.zeros(self.steps, bool)
        return (self.arrays["teacher_probs"] != NO_PROBS).all(-1)

    def task_of(self, i: int) -> str:
        return TASKS[int(self.arrays["episode_task"][i])]

    def outcome_of(self, i: int) -> str:
        return OUTCOMES[int(self.arrays["episode_outcome"][i])]

    def policy_of(self, i: int) -> str:
        return self.manifest["policies"][int(self.arrays["episode_policy"][i])]

    def episode_slice(self, i: int) -> slice:
        start = int(self.arrays["episode_start"][i])
        return slice(start, start + int(self.arrays["episode_length"][i]))

    def episode(self, i: int) -> Episode:
        s = self.episode_slice(i)
        teacher = self.arrays["teacher"][s]
        optional = {}
        for name, (_, missing) in OPTIONAL_STEP_ARRAYS.items():
            rows = self.arrays[name][s] if name in self.arrays else None
            optional[name] = None if rows is None or (rows == missing).all() else rows
        return Episode(self.task_of(i), int(self.arrays["episode_seed"][i]), int(self.arrays["episode_id"][i]),
                       self.policy_of(i), self.outcome_of(i), self.arrays["obs"][s], self.arrays["actions"][s],
                       self.arrays["rewards"][s], None if (teacher == NO_LABEL).all() else teacher,
                       self.manifest["source_names"][int(self.arrays["episode_source"][i])], **optional)

    def iter_episodes(self) -> Iterator[Episode]:
        for i in range(self.episodes):
            yield self.episode(i)

    def counts(self) -> dict[str, Any]:
        """Episodes per task / outcome / policy, steps, labelled steps, return statistics per task."""
        a = self.arrays
        per_task: dict[str, Any] = {}
        for k, task in enumerate(TASKS):
            idx = np.nonzero(a["episode_task"] == k)[0]
            returns = a["episode_return"][idx].astype(np.float64)
            arrived = idx[a["episode_outcome"][idx] == OUTCOMES.index("arrived")]
            per_task[task] = {
                "episodes": int(len(idx)),
                "steps": int(a["episode_length"][idx].sum()),
                "outcomes": {o: int((a["episode_outcome"][idx] == j).sum()) for j, o in enumerate(OUTCOMES)},
                "success_share": round(float(len(arrived) / len(idx)), 4) if len(idx) else None,
                "return": _stats(returns),
                "return_arrived": _stats(a["episode_return"][arrived].astype(np.float64)),
            }
        policies = self.manifest.get("policies", [])
        return {
            "episodes": self.episodes,
            "steps": self.steps,
            "teacher_labelled_steps": int((a["teacher"] != NO_LABEL).sum()),
            **({"counterfactual_steps": int(self.counterfactual_steps().sum())} if "action_outcomes" in a else {}),
            **({"teacher_prob_steps": int(self.teacher_prob_steps().sum())} if "teacher_probs" in a else {}),
            **({"shield_steps": int(self.shield_steps().sum())} if "go_outcomes" in a else {}),
            "per_task": per_task,
            "per_policy": {p: int((a["episode_policy"] == j).sum()) for j, p in enumerate(policies)},
        }

    def select(self, keep: np.ndarray | list[int]) -> "Dataset":
        """A new dataset of the episodes ``keep`` (indices, in the order given)."""
        return Dataset.from_episodes([self.episode(int(i)) for i in keep],
                                     {k: v for k, v in self.manifest.items() if k != "counts"})

    # ---- files --------------------------------------------------------------

    def save(self, folder: str | Path) -> Path:
        from safetensors.numpy import save_file

        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        save_file({k: np.ascontiguousarray(v) for k, v in sorted(self.arrays.items())}, str(folder / DATA_FILE))
        self.manifest["data_sha256"] = file_sha256(folder / DATA_FILE)
        (folder / MANIFEST_FILE).write_text(json.dumps(self.manifest, indent=2, sort_keys=True) + "\n")
        return folder

    @classmethod
    def load(cls, folder: str | Path) -> "Dataset":
        from safetensors import SafetensorError
        from safetensors.numpy import load_file

        folder = Path(folder)
        manifest = read_manifest(folder)
        data_path = folder / DATA_FILE
        if not data_path.is_file():
            raise DatasetError(f"{folder}: no {DATA_FILE}; build one with `mtd dataset build BAG... -o {folder}`")
        if data_path.stat().st_size > MAX_DATA_BYTES:
            raise DatasetError(f"{data_path}: {data_path.stat().st_size} bytes, more than the {MAX_DATA_BYTES} "
                               "a dataset may have")
        if manifest.get("data_sha256") not in (None, file_sha256(data_path)):
            raise DatasetError(f"{data_path}: its sha256 is not the one its manifest records (changed or corrupt)")
        try:
            arrays = load_file(str(data_path))
        except (SafetensorError, OSError, ValueError) as exc:
            raise DatasetError(f"{data_path}: not a readable safetensors file ({exc})") from None
        want = {**STEP_ARRAYS, **EPISODE_ARRAYS}
        missing = sorted(set(want) - set(arrays))
        if missing:
            raise DatasetError(f"{data_path}: arrays {missing} are missing")
        for name, dtype in want.items():
            if str(arrays[name].dtype) != dtype:
                raise DatasetError(f"{data_path}: array {name} is {arrays[name].dtype}, expected {dtype}")
        for name, (dtype, _) in OPTIONAL_STEP_ARRAYS.items():
            if name in arrays and str(arrays[name].dtype) != dtype:
                raise DatasetError(f"{data_path}: array {name} is {arrays[name].dtype}, expected {dtype}")
        data = cls({k: arrays[k] for k in [*want, *OPTIONAL_STEP_ARRAYS] if k in arrays}, manifest)
        data.check()
        return data

    def check(self) -> None:
        """Shapes and ranges agree with each other (a crafted file fails here, not in training)."""
        a, n, e = self.arrays, self.steps, self.episodes
        if a["obs"].ndim != 3 or a["obs"].shape[0] != n or a["obs"].shape[2] != len(FEATURES):
            raise DatasetError(f"obs has shape {a['obs'].shape}, expected ({n}, vehicles, {len(FEATURES)})")
        for k in STEP_ARRAYS:
            if len(a[k]) != n:
                raise DatasetError(f"{k} has {len(a[k])} rows, expected {n} (one per step)")
        for name in OUTCOME_ARRAYS:
            o = a.get(name)
            if o is not None and (o.shape != (n, 3) or (n and (o.min() < NO_OUTCOME or o.max() > 1))):
                raise DatasetError(f"{name} has shape {o.shape} or values outside {NO_OUTCOME}..1, "
                                   f"expected ({n}, 3)")
        if "teacher_probs" in a:
            p = a["teacher_probs"]
            known = (p != NO_PROBS).all(-1) if p.ndim == 2 else None
            if (p.shape != (n, 3) or not np.isfinite(p).all() or not ((p == NO_PROBS).all(-1) | known).all()
                    or (p[known] < 0).any() or (np.abs(p[known].sum(-1) - 1) > 1e-3).any()):
                raise DatasetError(f"teacher_probs has shape {p.shape} or rows that are neither probabilities "
                                   f"(summing to 1) nor all {NO_PROBS}, expected ({n}, 3)")
        for k in EPISODE_ARRAYS:
            if len(a[k]) != e:
                raise DatasetError(f"{k} has {len(a[k])} rows, expected {e} (one per episode)")
        ends = a["episode_start"].astype(np.int64) + a["episode_length"]
        if e and (a["episode_start"][0] != 0 or ends[-1] != n or (a["episode_start"][1:] != ends[:-1]).any()
                  or (a["episode_length"] < 1).any()):
            raise DatasetError("episode_start / episode_length do not tile the steps")
        for k, names in (("episode_task", TASKS), ("episode_outcome", OUTCOMES),
                         ("episode_policy", self.manifest.get("policies", [])),
                         ("episode_source", self.manifest.get("source_names", []))):
            if e and (a[k].min() < 0 or a[k].max() >= len(names)):
                raise DatasetError(f"{k} holds an index outside the manifest's {len(names)} names")
        for k in ("actions", "teacher"):
            if n and (a[k].max() > 2 or a[k].min() < (0 if k == "actions" else NO_LABEL)):
                raise DatasetError(f"{k} holds a value outside the 3 actions")
        if not np.isfinite(a["obs"]).all() or not np.isfinite(a["rewards"]).all():
            raise DatasetError("obs or rewards hold a non-finite number")


def read_manifest(folder: str | Path) -> dict[str, Any]:
    path = Path(folder) / MANIFEST_FILE
    if not path.is_file():
        raise DatasetError(f"{folder}: no {MANIFEST_FILE}; is it a dataset made by `mtd dataset build`?")
    try:
        manifest = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        got = manifest.get("format") if isinstance(manifest, dict) else type(manifest).__name__
        raise DatasetError(f"{path}: format {got!r}, expected {FORMAT!r}")
    return manifest


def _stats(x: np.ndarray) -> dict[str, float] | None:
    if not len(x):
        return None
    return {"mean": round(float(x.mean()), 4), "min": round(float(x.min()), 4), "max": round(float(x.max()), 4),
            "p90": round(float(np.percentile(x, 90)), 4)}
