"""Expert networks: how each algorithm's network is built, exported and loaded.

An exported expert is two files side by side: ``NAME.json`` (what the network is:
algorithm, task, observation shape and normalisation, action count, architecture,
scenario, training provenance) and ``NAME.safetensors`` (the policy's weights).
Loading builds the SB3 policy from the JSON and fills in the weights: it never
unpickles anything (an SB3 ``.zip`` stores its classes with cloudpickle), and the
optimiser state, which only training needs, stays in the run directory's ``model.zip``, which
nothing here loads (``--init`` fine-tunes from the export too).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file
from stable_baselines3.common.policies import ActorCriticPolicy, BasePolicy
from stable_baselines3.common.torch_layers import FlattenExtractor
from stable_baselines3.dqn.policies import DQNPolicy

from mtd_ros.core.features import (
    NORM_FEATURES,
    NORMALISATION,
    normalise,
    normalised_space,
)
from mtd_ros.core.scenario import FEATURES
from mtd_ros.core.tasks import ACTIONS
from mtd_ros.experts.attention import EgoAttentionExtractor
from mtd_ros.wire.untrusted import UntrustedFileError, check_safetensors, read_json

FORMAT = "mtd_ros/Expert/1"
ALGOS: tuple[str, ...] = ("ppo-attention", "ppo", "dqn")

# What each algorithm's network is, in JSON-able terms (also written into every export).
ARCHITECTURES: dict[str, dict[str, Any]] = {
    "ppo-attention": {
        "extractor": "ego-attention",
        "extractor_kwargs": {"encoder_size": 64, "heads": 2, "feature_size": 128},
        "net_arch": {"pi": [64, 64], "vf": [64, 64]},
        "share_features_extractor": False,
    },
    "ppo": {"extractor": "flatten", "extractor_kwargs": {}, "net_arch": {"pi": [64, 64], "vf": [64, 64]},
            "share_features_extractor": True},
    "dqn": {"extractor": "flatten", "extractor_kwargs": {}, "net_arch": [256, 256]},
}
_EXTRACTORS = {"ego-attention": EgoAttentionExtractor, "flatten": FlattenExtractor}


class ExpertLoadError(ValueError):
    """An exported expert that cannot be loaded, or does not fit the env; the text says why."""


def check_algo(algo: str) -> str:
    if algo not in ALGOS:
        raise ValueError(f"unknown algorithm {algo!r}; known: {', '.join(ALGOS)}")
    return algo


def sb3_policy_kwargs(arch: dict[str, Any]) -> dict[str, Any]:
    """The JSON architecture as SB3 ``policy_kwargs``."""
    kwargs: dict[str, Any] = {
        "features_extractor_class": _EXTRACTORS[arch["extractor"]],
        "features_extractor_kwargs": dict(arch.get("extractor_kwargs", {})),
        "net_arch": arch["net_arch"],
    }
    if "share_features_extractor" in arch:
        kwargs["share_features_extractor"] = arch["share_features_extractor"]
    return kwargs


def build_network(algo: str, vehicles_count: int, n_actions: int = len(ACTIONS),
                  arch: dict[str, Any] | None = None) -> BasePolicy:
    """An untrained policy network of ``algo`` for a ``vehicles_count``-row observation."""
    check_algo(algo)
    arch = arch or ARCHITECTURES[algo]
    obs_space = normalised_space(vehicles_count)
    action_space = gym.spaces.Discrete(n_actions)
    cls = DQNPolicy if algo == "dqn" else ActorCriticPolicy
    policy = cls(obs_space, action_space, lambda _: 0.0, **sb3_policy_kwargs(arch))
    policy.set_training_mode(False)
    return policy


def export(policy: BasePolicy, path: str | Path, *, algo: str, task: str, meta: dict[str, Any] | None = None) -> Path:
    """Write ``path`` (.json) and its ``.safetensors`` beside it; returns the JSON path."""
    path = Path(path).with_suffix(".json")
    path.parent.mkdir(parents=True, exist_ok=True)
    shape = tuple(policy.observation_space.shape)
    config = {
        "format": FORMAT,
        "algo": check_algo(algo),
        "task": task,
        "observation": {
            "env_features": list(FEATURES),
            "vehicles_count": int(shape[0]),
            "normalisation": NORMALISATION,
            "features": list(NORM_FEATURES),
        },
        "n_actions": int(policy.action_space.n),
        "architecture": ARCHITECTURES[algo],
        "weights": path.with_suffix(".safetensors").name,
        **(meta or {}),
    }
    tensors = {k: v.detach().cpu().contiguous().clone() for k, v in policy.state_dict().items()}
    save_file(tensors, str(path.with_suffix(".safetensors")))
    path.write_text(json.dumps(config, indent=1) + "\n")
    return path


@dataclass
class Expert:
    """A loaded expert network: physical observation matrix in, action index out."""

    config: dict[str, Any]
    network: BasePolicy
    path: Path

    @property
    def task(self) -> str:
        return self.config["task"]

    @property
    def algo(self) -> str:
        return self.config["algo"]

    @property
    def observation_shape(self) -> tuple[int, int]:
        return (self.config["observation"]["vehicles_count"], len(self.config["observation"]["env_features"]))

    def check_observation(self, matrix: np.ndarray) -> None:
        if tuple(matrix.shape) != self.observation_shape:
            raise ExpertLoadError(
                f"expert {self.path} ({self.algo}, task {self.task}) was trained on {self.observation_shape[0]} x "
                f"{self.observation_shape[1]} observations, got {matrix.shape[0]} x {matrix.shape[1]}: "
                f"the env's vehicles_count or features differ from the training scenario"
            )

    @torch.no_grad()
    def act(self, matrix: np.ndarray) -> int:
        matrix = np.asarray(matrix)
        self.check_observation(matrix)
        obs = torch.as_tensor(normalise(matrix))[None]
        return int(self.network._predict(obs, deterministic=True)[0])

    @torch.no_grad()
    def probs(self, matrices: np.ndarray, chunk: int = 4096) -> np.ndarray:
        """(N, vehicles, features) physical matrices -> (N, 3) the policy's action probabilities; ``act`` is
        their argmax. Only for experts with an action distribution (PPO); a DQN has none."""
        matrices = np.asarray(matrices)
        if matrices.ndim != 3:
            raise ExpertLoadError(f"probs takes a batch of observation matrices, got shape {matrices.shape}")
        for m in matrices[:1]:
            self.check_observation(m)
        if not hasattr(self.network, "get_distribution"):
            raise ExpertLoadError(f"expert {self.path} ({self.algo}) has no action distribution, only values")
        out = [self.network.get_distribution(torch.as_tensor(normalise(matrices[i:i + chunk]))).distribution.probs
               for i in range(0, len(matrices), chunk)]
        return torch.cat(out).numpy().astype(np.float32) if out else np.zeros((0, 3), np.float32)


def resolve(path: str | Path) -> Path:
    """``NAME.json``, ``NAME.safetensors``, ``NAME`` or a run directory holding ``expert.json``."""
    p = Path(path)
    if p.is_dir():
        p = p / "expert.json"
    elif p.suffix != ".json":
        p = p.with_suffix(".json")
    return p


def load(path: str | Path, *, vehicles_count: int | None = None, n_actions: int = len(ACTIONS),
         task: str | None = None) -> Expert:
    """Load an exported expert; with ``vehicles_count`` / ``n_actions`` / ``task``, check that it fits.

    Every way of not fitting (another format, observation shape, feature set,
    action count, task, or weights that do not match the architecture) raises
    ``ExpertLoadError`` with the expected and the found value.
    """
    p = resolve(path)
    if not p.exists():
        raise ExpertLoadError(f"no expert at {path} (looked for {p})")
    try:
        config = read_json(p)
    except UntrustedFileError as exc:
        raise ExpertLoadError(f"not a JSON expert config: {exc}") from None
    if not isinstance(config, dict) or config.get("format") != FORMAT:
        raise ExpertLoadError(f"{p}: format {config.get('format') if isinstance(config, dict) else None!r}, expected {FORMAT!r}")
    try:
        return _load_checked(p, config, vehicles_count, n_actions, task)
    except (KeyError, TypeError, AttributeError) as exc:  # a field missing or of the wrong type
        raise ExpertLoadError(f"{p}: a broken expert config ({type(exc).__name__}: {exc})") from None


def _load_checked(p: Path, config: dict[str, Any], vehicles_count: int | None, n_actions: int,
                  task: str | None) -> Expert:
    obs = config["observation"]
    if tuple(obs["env_features"]) != FEATURES:
        raise ExpertLoadError(f"{p}: trained on observation features {obs['env_features']}, the env gives {list(FEATURES)}")
    if obs["normalisation"] != NORMALISATION or tuple(obs["features"]) != NORM_FEATURES:
        raise ExpertLoadError(f"{p}: normalisation {obs['normalisation']!r}, this code implements {NORMALISATION!r}")
    if vehicles_count is not None and obs["vehicles_count"] != vehicles_count:
        raise ExpertLoadError(
            f"{p}: observation shape mismatch: the model was trained on {obs['vehicles_count']} x {len(FEATURES)} "
            f"observations (vehicles_count={obs['vehicles_count']}), the env gives {vehicles_count} x {len(FEATURES)}"
        )
    if config["n_actions"] != n_actions:
        raise ExpertLoadError(f"{p}: action count mismatch: the model has {config['n_actions']} actions, "
                              f"the env has {n_actions} ({', '.join(ACTIONS)})")
    if task is not None and config["task"] != task:
        raise ExpertLoadError(f"{p}: this is the expert for task {config['task']!r}, given for task {task!r}")
    algo = config["algo"]
    if algo not in ALGOS or config["architecture"] != ARCHITECTURES[algo]:
        # the JSON says how to build the network: only the known architectures, so that a
        # crafted config cannot ask for a network of any size
        raise ExpertLoadError(f"{p}: algorithm {algo!r} with architecture {config['architecture']!r}; "
                              f"accepted: {', '.join(ALGOS)} with their architectures")
    if not (isinstance(obs["vehicles_count"], int) and 1 <= obs["vehicles_count"] <= 1024
            and isinstance(config["n_actions"], int)):
        raise ExpertLoadError(f"{p}: vehicles_count {obs['vehicles_count']!r}, n_actions {config['n_actions']!r}")
    weights = p.with_name(Path(str(config.get("weights", p.with_suffix(".safetensors").name))).name)
    if not weights.exists():
        raise ExpertLoadError(f"{p}: weights file {weights} is missing")
    network = build_network(algo, obs["vehicles_count"], config["n_actions"], config["architecture"])
    state = network.state_dict()
    expected = set(state)
    try:  # the file may be a little larger than the tensors (its header), not 4 times
        declared = check_safetensors(weights, max_bytes=4 * sum(v.numel() * v.element_size()
                                                                for v in state.values()) + (1 << 20))
    except UntrustedFileError as exc:
        raise ExpertLoadError(f"not a weights file for {p.name}: {exc}") from None
    if set(declared) != expected:
        missing, extra = sorted(expected - set(declared)), sorted(set(declared) - expected)
        raise ExpertLoadError(f"{weights}: weights do not fit the {algo} architecture in {p.name}: "
                              f"missing {missing[:5]}, unexpected {extra[:5]}")
    try:
        network.load_state_dict(load_file(str(weights)), strict=True)
    except (RuntimeError, SafetensorError) as exc:
        raise ExpertLoadError(f"{weights}: weights do not fit the {algo} architecture in {p.name}: {exc}") from None
    return Expert(config, network, p)


def copy_expert(src: str | Path, dst: str | Path, **meta: Any) -> Path:
    """Copy an exported expert to ``dst`` (.json, weights beside it as ``dst.safetensors``), adding ``meta``."""
    src_json = resolve(src)
    config = json.loads(src_json.read_text())
    dst = Path(dst).with_suffix(".json")
    dst.parent.mkdir(parents=True, exist_ok=True)
    weights = src_json.with_name(config.get("weights", src_json.with_suffix(".safetensors").name))
    dst.with_suffix(".safetensors").write_bytes(weights.read_bytes())
    config["weights"] = dst.with_suffix(".safetensors").name
    config.update(meta)
    dst.write_text(json.dumps(config, indent=1) + "\n")
    return dst
