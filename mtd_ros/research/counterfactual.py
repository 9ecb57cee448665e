"""Counterfactual outcomes (tried, not shipped: docs/research/counterfactual.md): what each action would have
led to, from copies of the simulator, as the targets of the outcome head (``mtd_ros.research.outcome_head``).

At a state of a live episode (``mtd research record --counterfactual expert``; as it ran: ``mtd dataset record
--counterfactual expert``),
from a deep copy of the env, each of the three actions is taken once and a
*continuation* policy drives to the end. The three outcomes share the future traffic (one copy
per action of the same state), so their difference is the action's, not luck's.

Each label reads the true hidden state (the other drivers' styles and
destinations, the spawns to come), but a model fitted to them by cross-entropy
learns ``E[arrive | what it sees, action]``, averaged over what it cannot see:
the value of each action under the continuation policy, a quantity a deployable
policy can act on (one step of policy improvement over the continuation).

    mtd research record --policy ... --counterfactual expert ...  (as it ran: mtd dataset record ...)
    mtd research labels DIR...              (as it ran: the counterfactual table of mtd dataset deviations DIR...)
    mtd research train-counterfactual --no-rtg-input --value-targets both --counterfactual-share 0.125 ...
                          (as it ran: mtd train-gpt --value-head --no-rtg-input --value-targets both ...)
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from mtd_ros.core.tasks import ACTIONS, TASKS
from mtd_ros.data.dataset import NO_LABEL, Dataset
from mtd_ros.gpt.config import TrainConfig, _f
from mtd_ros.gpt.windows import Windows
from mtd_ros.policies.base import PolicySpec
from mtd_ros.research.outcome_head import OutcomeHeadConfig, outcome_targets, train_outcome_head
from mtd_ros.sim.simulation import Simulation

VALUE_TARGETS = ("outcome", "counterfactual", "both")


def action_outcomes(sim: Simulation, continuation) -> np.ndarray:
    """``(3,)`` int8: 1 where taking that action now and then following ``continuation`` arrives, else 0.

    ``continuation`` is reset at every branch, so a memoryless one (``expert``, ``rule``) continues exactly as it
    would have driven from there."""
    assert sim.spec is not None
    out = np.zeros(len(ACTIONS), np.int8)
    for a in range(len(ACTIONS)):
        clone = sim.branch()
        continuation.reset(sim.spec.task, sim.spec.seed)
        obs = clone.step(a)
        while not obs.done:
            obs = clone.step(int(continuation.act(obs)))
        out[a] = obs.outcome == "arrived"
    return out


def rows_per_task(data, known: np.ndarray) -> Iterator[tuple[str, np.ndarray]]:
    """Each task with its ``known`` steps (indices), skipping tasks that have none."""
    step_task = np.repeat(data.arrays["episode_task"], data.arrays["episode_length"])
    for k, task in enumerate(TASKS):
        rows = np.nonzero(known & (step_task == k))[0]
        if len(rows):
            yield task, rows


def choice_fails(good: np.ndarray, some: np.ndarray, chosen: np.ndarray) -> float:
    """Share of the rows whose ``chosen`` action (NO_LABEL: not counted, nor in the denominator) is not ``good``
    (rows x 3, bool) while ``some`` other action is; NaN where nothing was chosen."""
    chosen = chosen.astype(np.int64)
    made = chosen != NO_LABEL
    if not made.any():
        return float("nan")
    bad = ~good[np.arange(len(chosen)), np.where(made, chosen, 0)] & some & made
    return float(bad.sum() / made.sum())


def counterfactual_summary(data) -> dict[str, dict[str, float | int]]:
    """Per task, over the steps with known outcomes: the share where every action arrives, where none does, where
    the action matters, and where the executed action (``executed_fails``) or the teacher's label
    (``teacher_fails``, labelled steps only) fails while another action arrives."""
    a = data.arrays
    out: dict[str, dict[str, float | int]] = {}
    for task, rows in rows_per_task(data, data.counterfactual_steps()):
        o = a["action_outcomes"][rows] == 1
        arrive = o.sum(1)
        some = arrive > 0
        every = arrive == len(ACTIONS)
        out[task] = {"steps": int(len(rows)), "all_arrive": float(every.mean()),
                     "none_arrives": float((arrive == 0).mean()), "action_matters": float((some & ~every).mean()),
                     "executed_fails": choice_fails(o, some, a["actions"][rows]),
                     "teacher_fails": choice_fails(o, some, a["teacher"][rows])}
    return out


def format_counterfactual(name: str, table: dict[str, dict[str, float | int]]) -> str:
    lines = [f"{name}: counterfactual outcomes, % of the labelled steps",
             f"{'task':<9} {'steps':>6} {'all arrive':>11} {'none':>6} {'matters':>8} {'executed fails':>15} "
             f"{'teacher fails':>14}  (fails: while another action arrives)"]
    for task, r in table.items():
        lines.append(f"{task:<9} {r['steps']:>6} {100 * r['all_arrive']:>10.1f}% {100 * r['none_arrives']:>5.1f}% "
                     f"{100 * r['action_matters']:>7.1f}% {100 * r['executed_fails']:>14.1f}% "
                     f"{100 * r['teacher_fails']:>13.1f}%")
    return "\n".join(lines)


class CounterfactualLabels:
    """``action_outcomes`` of every live state, ``continuation`` driving on (``mtd_ros.data.inprocess.StateLabels``);
    the driver's action is executed as it chose."""

    def __init__(self, sim: Simulation, continuation: str) -> None:
        self.follower = PolicySpec.parse(continuation).build(sim)

    def __call__(self, sim: Simulation) -> dict[str, np.ndarray]:
        return {"action_outcomes": action_outcomes(sim, self.follower)}

    def execute(self, action: int, labels: dict[str, np.ndarray]) -> int:
        return action


def counterfactual_labels(continuation: str) -> dict[str, Any]:
    """The labels as ``mtd_ros.data.record`` runs them (``record.json``'s ``labels``)."""
    return {"factory": "mtd_ros.research.counterfactual:CounterfactualLabels", "continuation": continuation}


# ---- as the outcome head's targets ------------------------------------------


@dataclass
class CounterfactualConfig(OutcomeHeadConfig):
    counterfactual_share: float = _f(0.0, "share of each batch's windows drawn from the episodes that have "
                                     "counterfactual outcomes (0: as the task mix draws them)")
    value_targets: str = _f("both", "what the outcome head learns from: outcome = whether the episode of each "
                            "executed action arrived; counterfactual = each action's outcome where the data has "
                            "them (`mtd research record --counterfactual`), other steps masked; both = those where "
                            "there, the episode's outcome elsewhere", choices=VALUE_TARGETS)

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0.0 <= self.counterfactual_share <= 1.0:
            raise ValueError(f"--counterfactual-share is a share of the batch, 0..1, got {self.counterfactual_share}")
        if self.value_targets not in VALUE_TARGETS:
            raise ValueError(f"--value-targets must be one of {', '.join(VALUE_TARGETS)}, got {self.value_targets!r}")


def value_targets(data: Dataset, source: str) -> np.ndarray:
    """(steps, 3) float32 targets of the outcome head: 1 / 0 whether taking the action there arrived, -1 where
    unknown. ``outcome``: the episode's outcome, for the executed action only; ``counterfactual``: the data's
    ``action_outcomes`` rows; ``both``: those rows where the data has them, the episode's outcome elsewhere."""
    out = outcome_targets(data) if source in ("outcome", "both") else np.full((data.steps, 3), -1.0, np.float32)
    if source in ("counterfactual", "both"):
        known = data.counterfactual_steps()
        if source == "counterfactual" and not known.any():
            raise ValueError("--value-targets counterfactual: the data has no action_outcomes (record them with "
                             "`mtd research record --counterfactual POLICY`)")
        if known.any():
            out[known] = data.arrays["action_outcomes"][known]
    return out


class CounterfactualWindows(Windows):
    """Windows with ``counterfactual_share`` of each batch drawn from the episodes with counterfactual outcomes."""

    def __init__(self, data: Dataset, config: TrainConfig, progress: bool = False,
                 step_targets: dict[str, np.ndarray] | None = None) -> None:
        super().__init__(data, config, progress, step_targets)
        self.counterfactual_share = getattr(config, "counterfactual_share", 0.0)
        if self.counterfactual_share:
            per_episode = np.add.reduceat(data.counterfactual_steps(), self.start) if data.steps else np.zeros(0)
            self.counterfactual_episodes = self.train_episodes[per_episode[self.train_episodes] > 0]
            if not len(self.counterfactual_episodes):
                raise ValueError("--counterfactual-share: no training episode has counterfactual outcomes")

    def sample_episodes(self, rng: np.random.Generator, batch: int) -> np.ndarray:
        n_cf = int(round(self.counterfactual_share * batch))
        episodes = super().sample_episodes(rng, batch - n_cf)
        if n_cf:
            cf = self.counterfactual_episodes
            episodes = np.concatenate([episodes, cf[rng.integers(len(cf), size=n_cf)]])
        return episodes


def train_counterfactual(config: CounterfactualConfig, command: str | None = None, progress: bool = True,
                         stop_at: int | None = None) -> dict[str, Any]:
    """The outcome head taught by ``value_targets`` (the counterfactual outcomes where the data has them)."""
    return train_outcome_head(config, command, progress, stop_at,
                              targets=lambda data: value_targets(data, config.value_targets),
                              windows=CounterfactualWindows)
