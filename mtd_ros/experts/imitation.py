"""Warm starts for PPO experts: a teacher's demonstrations, then behaviour cloning.

PPO from scratch on this intersection finds "always speed up" long before it finds
yielding (docs/experts.md): a constant action is the easiest thing the gradient
can learn, and a state-dependent yield is rare in random play. A warm start
gives PPO a policy that already yields, and a value function that already
knows what yielding is worth, and lets PPO improve on it.

1. ``collect`` plays a teacher (any registered policy: ``rule`` is deployable and
   reads only the observation; ``oracle`` reads the simulator) on seeds of its own
   and keeps every step: observation matrix, action, reward, episode boundaries.
   These env steps are part of the expert's training budget and are reported as such.
2. ``clone`` fits an SB3 actor-critic to them: cross-entropy of the teacher's
   action (the actor) plus squared error to the discounted return (the critic).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from stable_baselines3.common.policies import ActorCriticPolicy
from tqdm import tqdm

from mtd_ros.core.features import normalise
from mtd_ros.core.scenario import FEATURES, ScenarioConfig
from mtd_ros.core.tasks import ACTIONS, check_task
from mtd_ros.policies.base import PolicySpec
from mtd_ros.wire.untrusted import UntrustedFileError, check_npz

if TYPE_CHECKING:
    from mtd_ros.data.dataset import Dataset

FORMAT = "mtd_ros/Demonstrations/1"
MAX_DEMO_BYTES = 4 << 30
"""a demonstrations file whose arrays declare more than this is refused (~4 GiB: 10^7 steps)"""


@dataclass
class Demonstrations:
    """Steps of whole teacher episodes, in order: ``obs[i]`` was seen, ``actions[i]`` taken, ``rewards[i]`` got."""

    obs: np.ndarray  # (steps, vehicles, len(FEATURES)) physical values, as the env gives them
    actions: np.ndarray  # (steps,) int
    rewards: np.ndarray  # (steps,) float
    episode_ends: np.ndarray  # (episodes,) index one past each episode's last step
    meta: dict[str, Any]

    @property
    def steps(self) -> int:
        return int(len(self.actions))

    def returns(self, gamma: float) -> np.ndarray:
        """Discounted return from each step to its episode's end."""
        out = np.zeros(self.steps)
        start = 0
        for end in self.episode_ends:
            running = 0.0
            for i in range(end - 1, start - 1, -1):
                running = self.rewards[i] + gamma * running
                out[i] = running
            start = end
        return out

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(path, obs=self.obs, actions=self.actions, rewards=self.rewards,
                            episode_ends=self.episode_ends, meta=np.array(json.dumps(self.meta)))
        return path

    @classmethod
    def from_dataset(cls, data: "Dataset", labels: str = "executed") -> "Demonstrations":
        """A view of a dataset: its steps with the executed actions, or the teacher's where labelled."""
        from mtd_ros.data.dataset import NO_LABEL

        if labels not in ("executed", "teacher"):
            raise ValueError(f"labels must be executed or teacher, got {labels!r}")
        a = data.arrays
        actions = a["actions"].astype(np.int64)
        if labels == "teacher":
            actions = np.where(a["teacher"] != NO_LABEL, a["teacher"], actions).astype(np.int64)
        tasks = sorted({data.task_of(i) for i in range(data.episodes)})
        ends = (a["episode_start"] + a["episode_length"]).astype(np.int64)
        meta = {"format": FORMAT, "task": tasks[0] if len(tasks) == 1 else "+".join(tasks), "labels": labels,
                "steps": data.steps, "episodes": data.episodes, "source": data.manifest.get("command"),
                "seeds": [int(a["episode_seed"].min(initial=0)), int(a["episode_seed"].max(initial=0))]}
        return cls(a["obs"], actions, a["rewards"].astype(np.float64), ends, meta)

    @classmethod
    def load(cls, path: str | Path, max_bytes: int = MAX_DEMO_BYTES) -> "Demonstrations":
        """Read a file written by ``save``; a file from elsewhere is checked before it is read.

        The arrays' declared dtypes and shapes must be a demonstrations file's, and
        their sizes fit ``max_bytes`` (``mtd_ros.wire.untrusted.check_npz``), so a crafted
        or truncated file fails with a ``ValueError`` in bounded memory; nothing is unpickled.
        """
        path = Path(path)
        if path.is_dir():  # a dataset folder (mtd dataset build, or collect-demos -o DIR)
            from mtd_ros.data.dataset import Dataset

            return cls.from_dataset(Dataset.load(path), labels="teacher")
        try:
            declared = check_npz(path, max_bytes)
        except UntrustedFileError as exc:
            raise ValueError(f"{path}: not a demonstrations file written by `mtd collect-demos` ({exc})") from None
        kinds = {"obs": "f", "actions": "iu", "rewards": "f", "episode_ends": "iu", "meta": "U"}
        dims = {"obs": 3, "actions": 1, "rewards": 1, "episode_ends": 1, "meta": 0}
        for name, (dtype, shape) in declared.items():
            if name not in kinds or dtype.kind not in kinds[name] or len(shape) != dims[name]:
                raise ValueError(f"{path}: array {name!r} of {dtype} {shape} has no place in a demonstrations file")
        try:
            with np.load(path, allow_pickle=False) as f:
                demos = cls(f["obs"], f["actions"], f["rewards"], f["episode_ends"], json.loads(str(f["meta"])))
        except (OSError, KeyError, ValueError) as exc:
            raise ValueError(f"{path}: not a demonstrations file written by `mtd collect-demos` ({exc})") from None
        if demos.meta.get("format") != FORMAT:
            raise ValueError(f"{path}: format {demos.meta.get('format')!r}, expected {FORMAT!r}")
        if demos.obs.ndim != 3 or demos.obs.shape[2] != len(FEATURES) or len(demos.obs) != demos.steps:
            raise ValueError(f"{path}: observations of shape {demos.obs.shape} do not fit {demos.steps} steps "
                             f"of (vehicles, {len(FEATURES)}) matrices")
        ends = demos.episode_ends
        if (len(demos.rewards) != demos.steps or (len(ends) and (ends[-1] != demos.steps or np.any(np.diff(ends) <= 0)
                                                                   or ends[0] <= 0))
                or not np.all(np.isfinite(demos.obs)) or not np.all(np.isfinite(demos.rewards))
                or (demos.steps and not 0 <= demos.actions.min() <= demos.actions.max() < len(ACTIONS))):
            raise ValueError(f"{path}: inconsistent demonstrations (episode ends, rewards, non-finite values "
                             f"or actions outside 0..{len(ACTIONS) - 1})")
        return demos


def concatenate(parts: list[Demonstrations]) -> Demonstrations:
    """Several demonstration files as one (DAgger aggregates its rounds); they must be of one task."""
    if not parts:
        raise ValueError("no demonstrations given")
    tasks = {p.meta.get("task") for p in parts}
    if len(tasks) != 1:
        raise ValueError(f"demonstrations of different tasks: {sorted(map(str, tasks))}")
    if len({p.obs.shape[1:] for p in parts}) != 1:
        raise ValueError(f"demonstrations of different observation shapes: {[p.obs.shape[1:] for p in parts]}")
    if len(parts) == 1:
        return parts[0]
    offsets = np.cumsum([0] + [p.steps for p in parts[:-1]])
    meta = {"format": FORMAT, "task": tasks.pop(), "parts": [p.meta for p in parts],
            "teacher": "+".join(dict.fromkeys(str(p.meta.get("teacher")) for p in parts)),
            "episodes": sum(int(p.meta.get("episodes", len(p.episode_ends))) for p in parts),
            "steps": sum(p.steps for p in parts),
            "seeds": [min(p.meta["seeds"][0] for p in parts), max(p.meta["seeds"][1] for p in parts)],
            "success": None}
    return Demonstrations(np.concatenate([p.obs for p in parts]), np.concatenate([p.actions for p in parts]),
                          np.concatenate([p.rewards for p in parts]),
                          np.concatenate([p.episode_ends + o for p, o in zip(parts, offsets)]), meta)


def collect(teacher: str, task: str, episodes: int, seed: int, config: ScenarioConfig | None = None,
            progress: bool = True, student: str | None = None, beta: float = 0.0) -> Demonstrations:
    """Play ``teacher`` on ``episodes`` episodes of ``task`` (seeds ``seed..``) and keep every step.

    With ``student`` (a policy spec) this is a DAgger round: the student drives (the
    teacher's action is taken instead with probability ``beta``) and every step is
    labelled with the teacher's action, so the demonstrations cover the states the
    student gets itself into, not only the teacher's. The rewards are then the
    driven episode's, which is what the critic should learn. The episodes are
    recorded by ``mtd_ros.data.inprocess`` in the one trajectory format.
    """
    from mtd_ros.data.dataset import Dataset
    from mtd_ros.data.inprocess import record_episodes

    check_task(task)
    config = config or ScenarioConfig()
    if student:
        recorded = record_episodes(student, (task,), episodes, seed, config, teacher=teacher, beta=beta,
                                   progress=progress)
    else:
        recorded = record_episodes(teacher, (task,), episodes, seed, config, progress=progress)
    demos = Demonstrations.from_dataset(Dataset.from_episodes(recorded), labels="teacher")
    outcomes = [e.outcome for e in recorded]
    demos.meta.update({
        "teacher": PolicySpec.parse(teacher).label,
        "driver": student,
        "beta": beta if student else None,
        "task": task,
        "episodes": episodes,
        "seeds": [seed, seed + episodes - 1],
        "success": outcomes.count("arrived") / max(episodes, 1),  # of the driven episodes
        "outcomes": {o: outcomes.count(o) for o in sorted(set(outcomes))},
        "scenario": config.to_dict(),
    })
    return demos


def clone(policy: ActorCriticPolicy, demos: Demonstrations, *, gamma: float, epochs: int = 30,
          batch_size: int = 256, learning_rate: float = 1e-3, value_weight: float = 0.5, seed: int = 0,
          progress: bool = True) -> dict[str, float]:
    """Fit ``policy``'s actor to the teacher's actions and its critic to the discounted returns.

    Returns the last epoch's mean losses and the actor's accuracy on the demonstrations.
    """
    if demos.steps == 0:
        raise ValueError("no demonstration steps to clone")
    generator = torch.Generator().manual_seed(seed)
    obs = torch.as_tensor(normalise(demos.obs))
    actions = torch.as_tensor(demos.actions)
    returns = torch.as_tensor(demos.returns(gamma), dtype=torch.float32)
    optimiser = torch.optim.Adam(policy.parameters(), lr=learning_rate)
    policy.set_training_mode(True)
    stats: dict[str, float] = {}
    for _ in tqdm(range(epochs), desc="behaviour cloning", unit="epoch", disable=not progress):
        order = torch.randperm(demos.steps, generator=generator)
        sums = {"actor_loss": 0.0, "critic_loss": 0.0}
        for start in range(0, demos.steps, batch_size):
            idx = order[start:start + batch_size]
            values, log_prob, _ = policy.evaluate_actions(obs[idx], actions[idx])
            actor_loss = -log_prob.mean()
            critic_loss = torch.nn.functional.mse_loss(values.flatten(), returns[idx])
            optimiser.zero_grad()
            (actor_loss + value_weight * critic_loss).backward()
            optimiser.step()
            sums["actor_loss"] += actor_loss.item() * len(idx)
            sums["critic_loss"] += critic_loss.item() * len(idx)
        stats = {k: v / demos.steps for k, v in sums.items()}
    policy.set_training_mode(False)
    with torch.no_grad():
        predicted = policy.get_distribution(obs).distribution.probs.argmax(dim=1)
    stats["accuracy"] = float((predicted == actions).float().mean())
    return stats
