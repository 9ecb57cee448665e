"""The training data: datasets as one, their steps as model inputs, K-step windows sampled from the episodes.

A window starts anywhere in its episode; one that runs past the episode's end is padded
on the right with ignored targets (with causal attention no real step attends to a
later padded one, so this is the same as left padding with an attention mask, and
needs no mask).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mtd_ros.core.provenance import file_sha256
from mtd_ros.core.tasks import OUTCOMES, TASKS
from mtd_ros.data.dataset import NO_LABEL, Dataset
from mtd_ros.gpt.config import TrainConfig
from mtd_ros.gpt.inputs import StateEncoder
from mtd_ros.gpt.model import IGNORE, START


def load_datasets(folders: list[str]) -> tuple[Dataset, list[dict[str, Any]]]:
    """The folders' episodes as one dataset, and what each folder was (path, manifest sha256)."""
    parts = [Dataset.load(f) for f in folders]
    sources = [{"path": str(Path(f).resolve()), "manifest_sha256": file_sha256(Path(f) / "manifest.json"),
                "data_sha256": d.manifest.get("data_sha256"), "episodes": d.episodes, "steps": d.steps}
               for f, d in zip(folders, parts)]
    if len(parts) == 1:
        return parts[0], sources
    return Dataset.from_episodes([e for d in parts for e in d.iter_episodes()]), sources


class Windows:
    """The dataset's steps as model inputs, and K-step windows sampled from its episodes."""

    def __init__(self, data: Dataset, config: TrainConfig, progress: bool = False,
                 step_targets: dict[str, np.ndarray] | None = None) -> None:
        """``step_targets``: per-step targets of extra heads (``mtd_ros.research``), name -> (steps, n) float32,
        negative where unknown; each window carries them as it carries the actions'."""
        a = data.arrays
        self.vehicles = int(a["obs"].shape[1])
        self.rtg = a["rtg"].astype(np.float32)
        self.timesteps = a["timesteps"].astype(np.int64)
        self.start = a["episode_start"].astype(np.int64)
        self.length = a["episode_length"].astype(np.int64)
        self.task = a["episode_task"].astype(np.int64)
        step_task = np.repeat(self.task, self.length)
        self.states = StateEncoder(config.inputs).encode_steps(a["obs"], step_task, progress=progress)
        actions = a["actions"].astype(np.int64)
        self.actions = actions
        self.step_targets = dict(step_targets or {})
        self.prev = np.concatenate([[START], actions[:-1]])
        self.prev[self.start] = START
        teacher = a["teacher"].astype(np.int64)
        if config.labels == "executed":
            self.targets = actions
        elif config.labels == "teacher":
            self.targets = np.where(teacher == NO_LABEL, IGNORE, teacher)
        else:
            self.targets = np.where(teacher == NO_LABEL, actions, teacher)
        if (self.targets == IGNORE).all():
            raise ValueError(f"--labels {config.labels}: the data has no teacher label at all")
        self.step_task = step_task
        self.context = config.context
        keep = np.flatnonzero(np.isin(self.task, [TASKS.index(t) for t in config.tasks]))
        if not len(keep):
            raise ValueError(f"--tasks {' '.join(config.tasks)}: the data has no episode of these tasks")
        if config.success_only:
            keep = keep[a["episode_outcome"][keep] == OUTCOMES.index("arrived")]
            if not len(keep):
                raise ValueError("--success-only: the data has no arrived episode")
        rng = np.random.default_rng(config.seed)
        keep = rng.permutation(keep)
        n_hold = max(1, int(round(config.holdout * len(keep)))) if config.holdout > 0 and len(keep) > 1 else 0
        self.holdout_episodes = np.sort(keep[:n_hold])
        self.train_episodes = np.sort(keep[n_hold:])
        if config.task_mix == "balanced":
            self.pools = [p for p in (self.train_episodes[self.task[self.train_episodes] == k] for k in range(len(TASKS)))
                          if len(p)]
        else:
            self.pools = [self.train_episodes]

    def sample(self, rng: np.random.Generator, batch: int) -> dict[str, np.ndarray]:
        episodes = self.sample_episodes(rng, batch)
        offsets = (rng.random(batch) * self.length[episodes]).astype(np.int64)
        return self.windows(episodes, offsets, predict_from=np.zeros(batch, np.int64))

    def sample_episodes(self, rng: np.random.Generator, batch: int) -> np.ndarray:
        """A pool (task) per window, then an episode of it."""
        pools = rng.integers(len(self.pools), size=batch)
        return np.array([self.pools[p][rng.integers(len(self.pools[p]))] for p in pools], dtype=np.int64)

    def windows(self, episodes: np.ndarray, offsets: np.ndarray, predict_from: np.ndarray) -> dict[str, np.ndarray]:
        """Windows of ``context`` steps from ``offsets`` in ``episodes``; targets from position ``predict_from`` on."""
        pos = np.arange(self.context)
        valid = offsets[:, None] + pos < self.length[episodes, None]
        last = self.start[episodes, None] + self.length[episodes, None] - 1
        idx = np.minimum(self.start[episodes, None] + offsets[:, None] + pos, last)
        asked = valid & (pos >= predict_from[:, None])
        return {"states": self.states[idx], "rtg": self.rtg[idx], "prev_actions": self.prev[idx],
                "timesteps": self.timesteps[idx], "tasks": self.task[episodes],
                "targets": np.where(asked, self.targets[idx], IGNORE),
                **{k: np.where(asked[..., None], v[idx], np.float32(-1)) for k, v in self.step_targets.items()}}

    def holdout_windows(self, limit: int, seed: int) -> dict[str, np.ndarray] | None:
        """The held-out steps, each predicted from the window the policy would have: the first K steps from the
        episode's start, every later step t from [t-K+1, t]."""
        eps, offs, first = [], [], []
        for e in self.holdout_episodes:
            eps.append(e), offs.append(0), first.append(0)
            for t in range(self.context, int(self.length[e])):
                eps.append(e), offs.append(t - self.context + 1), first.append(self.context - 1)
        if not eps:
            return None
        pick = np.sort(np.random.default_rng(seed).permutation(len(eps))[:limit])
        return self.windows(np.array(eps)[pick], np.array(offs)[pick], np.array(first)[pick])


def target_returns(data: Dataset, stat: str) -> tuple[dict[str, float], dict[str, dict[str, float]], list[str]]:
    """Per task ``stat`` of the arrived episodes' returns (the statistics of each, and notes where one had to be
    made up)."""
    a = data.arrays
    arrived = a["episode_outcome"] == OUTCOMES.index("arrived")
    stats, targets, notes = {}, {}, []
    for k, task in enumerate(TASKS):
        r = a["episode_return"][(a["episode_task"] == k) & arrived].astype(np.float64)
        if len(r):
            stats[task] = {"count": int(len(r)), "mean": float(r.mean()), "p50": float(np.percentile(r, 50)),
                           "p75": float(np.percentile(r, 75)), "p90": float(np.percentile(r, 90)),
                           "max": float(r.max())}
            targets[task] = stats[task][stat]
    fallback = max(targets.values()) if targets else float(a["episode_return"].max(initial=0.0))
    for task in TASKS:
        if task not in targets:
            targets[task] = fallback
            notes.append(f"no arrived episode of task {task} in the data: its target is {fallback:.3f}, "
                         "the largest of the other tasks'")
    return targets, stats, notes
