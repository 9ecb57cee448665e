"""What each action would have led to: counterfactual outcomes from copies of the simulator.

At a state of a live episode (``mtd dataset record --counterfactual expert``),
from a deep copy of the env, each of the three actions is taken once and a
*continuation* policy drives to the end. The three outcomes share the future traffic (one copy
per action of the same state), so their difference is the action's, not luck's.

Each label reads the true hidden state (the other drivers' styles and
destinations, the spawns to come), but a model fitted to them by cross-entropy
learns ``E[arrive | what it sees, action]``, averaged over what it cannot see:
the value of each action under the continuation policy, a quantity a deployable
policy can act on (one step of policy improvement over the continuation).
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from mtd_ros.core.tasks import ACTIONS
from mtd_ros.sim.simulation import Simulation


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
    from mtd_ros.core.tasks import TASKS

    step_task = np.repeat(data.arrays["episode_task"], data.arrays["episode_length"])
    for k, task in enumerate(TASKS):
        rows = np.nonzero(known & (step_task == k))[0]
        if len(rows):
            yield task, rows


def choice_fails(good: np.ndarray, some: np.ndarray, chosen: np.ndarray) -> float:
    """Share of the rows whose ``chosen`` action (NO_LABEL: not counted, nor in the denominator) is not ``good``
    (rows x 3, bool) while ``some`` other action is; NaN where nothing was chosen."""
    from mtd_ros.data.dataset import NO_LABEL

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
