"""How episodes in which the driver left the teacher's action ended, against those in which it never did.

Reads datasets whose steps carry teacher labels (``mtd dataset record --teacher``):
per task, the arrival share of the episodes that executed a speed-up where the
teacher did not, of those that executed a slow-down where the teacher did not, and
of those that followed the teacher on every step; the steps themselves that left
it (how many, which action became which, and how fast the ego was there; per
folder, and over all of them); and, over all the steps, the share that belongs
to an arrived episode with its binary entropy (the cross-entropy of always predicting that share: the floor an outcome head must get
under to have learned anything).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from mtd_ros.core.tasks import ACTIONS, OUTCOMES, SLOW_DOWN, SPEED_UP, TASKS
from mtd_ros.data.dataset import NO_LABEL, Dataset


def deviation_outcomes(data: Dataset) -> dict[str, dict[str, Any]]:
    """Per task: {group: {"episodes": n, "arrived": share}} for speed_up, slow_down, none, all."""
    a = data.arrays
    out: dict[str, dict[str, Any]] = {}
    for k, task in enumerate(TASKS):
        groups: dict[str, list[bool]] = {"speed_up": [], "slow_down": [], "none": [], "all": []}
        for i in np.nonzero(a["episode_task"] == k)[0]:
            s = data.episode_slice(int(i))
            executed, teacher = a["actions"][s], a["teacher"][s]
            labelled = teacher != NO_LABEL
            arrived = bool(a["episode_outcome"][i] == OUTCOMES.index("arrived"))
            groups["all"].append(arrived)
            if ((executed == SPEED_UP) & (teacher != SPEED_UP) & labelled).any():
                groups["speed_up"].append(arrived)
            if ((executed == SLOW_DOWN) & (teacher != SLOW_DOWN) & labelled).any():
                groups["slow_down"].append(arrived)
            if labelled.all() and (executed == teacher).all():
                groups["none"].append(arrived)
        out[task] = {g: {"episodes": len(v), "arrived": float(np.mean(v)) if v else None} for g, v in groups.items()}
    return out


def _ego_speed(a: dict[str, np.ndarray]) -> np.ndarray:
    from mtd_ros.core.scenario import FEATURES

    ego = a["obs"][:, 0]
    return np.hypot(ego[:, FEATURES.index("vx")], ego[:, FEATURES.index("vy")])


def deviating_steps(data: Dataset) -> dict[str, dict[str, Any]]:
    """Per task, over the steps with a teacher label: how many, how many executed another action (``left``), how
    often each teacher action became each other one (``"speed_up>cruise"``), and the ego's median speed [m/s] at
    the steps that left the teacher and at those that followed it: where a driver that checks its teacher (e.g.
    ``sampled`` against its rule, the rule's labels added by ``mtd dataset relabel``) overrules it."""
    a = data.arrays
    speed = _ego_speed(a)
    labelled = a["teacher"] != NO_LABEL
    left = labelled & (a["actions"] != a["teacher"])
    step_task = np.repeat(a["episode_task"], a["episode_length"])
    out: dict[str, dict[str, Any]] = {}
    for k, task in enumerate(TASKS):
        m = step_task == k
        if not (m & labelled).any():
            continue
        pairs = {f"{ACTIONS[t]}>{ACTIONS[e]}": int(((a["teacher"] == t) & (a["actions"] == e) & m).sum())
                 for t in range(3) for e in range(3) if t != e}
        out[task] = {"steps": int((m & labelled).sum()), "left": int((m & left).sum()), "pairs": pairs,
                     **{f"speed_{g}": float(np.median(speed[sel])) if sel.any() else None
                        for g, sel in (("left", m & left), ("followed", m & labelled & ~left))}}
    return out


def format_deviating(name: str, table: dict[str, dict[str, Any]]) -> str:
    names = [f"{t}>{e}" for t in ACTIONS for e in ACTIONS if t != e]
    lines = [f"{name}: steps whose executed action left the teacher's, by teacher > executed; the ego's median "
             "speed [m/s] there and where it followed",
             f"{'task':<9} {'steps':>6} {'left':>6} " + " ".join(f"{n:>18}" for n in names)
             + f" {'speed left':>10} {'followed':>9}"]
    for t, r in table.items():
        speeds = ["-" if r[k] is None else f"{r[k]:.2f}" for k in ("speed_left", "speed_followed")]
        lines.append(f"{t:<9} {r['steps']:>6} {r['left']:>6} " + " ".join(f"{r['pairs'][n]:>18}" for n in names)
                     + f" {speeds[0]:>10} {speeds[1]:>9}")
    return "\n".join(lines)


def arrival_base_rate(datasets: list[Dataset]) -> tuple[float, float]:
    """The share of all steps that belong to an arrived episode, and its binary entropy in nats."""
    arrived = steps = 0
    for d in datasets:
        a = d.arrays
        arrived += int(a["episode_length"][a["episode_outcome"] == OUTCOMES.index("arrived")].sum())
        steps += d.steps
    p = arrived / steps if steps else 0.0
    entropy = 0.0 if p in (0.0, 1.0) else -(p * math.log(p) + (1 - p) * math.log(1 - p))
    return p, entropy


def format_deviations(name: str, table: dict[str, dict[str, Any]]) -> str:
    lines = [f"{name}: arrived % of the episodes that ... (episodes)",
             f"{'task':<9} {'all':>13} {'sped up':>13} {'slowed':>13} {'never left':>13}"]
    for task, row in table.items():
        cells = [("-" if row[g]["arrived"] is None else f"{100 * row[g]['arrived']:.1f}") + f" ({row[g]['episodes']})"
                 for g in ("all", "speed_up", "slow_down", "none")]
        lines.append(f"{task:<9} " + " ".join(f"{c:>13}" for c in cells))
    return "\n".join(lines)


def teacher_confidence(data: Dataset, below: float = 0.9) -> dict[str, dict[str, float]]:
    """Per task, over the steps with the teacher's action probabilities (``mtd dataset relabel``): how many,
    the share whose most likely action has probability under ``below``, and the median of that probability."""
    top = data.arrays["teacher_probs"].max(1) if "teacher_probs" in data.arrays else np.zeros(data.steps)
    known = data.teacher_prob_steps()
    step_task = np.repeat(data.arrays["episode_task"], data.arrays["episode_length"])
    out = {}
    for k, task in enumerate(TASKS):
        p = top[known & (step_task == k)]
        if len(p):
            out[task] = {"steps": int(len(p)), "below": float((p < below).mean()), "median": float(np.median(p))}
    return out


def format_confidence(name: str, table: dict[str, dict[str, float]], below: float = 0.9) -> str:
    lines = [f"{name}: the teacher's most likely action, over the steps with its probabilities",
             f"{'task':<9} {'steps':>6} {'p < ' + str(below):>9} {'median p':>9}"]
    lines += [f"{t:<9} {r['steps']:>6} {100 * r['below']:8.1f}% {r['median']:9.3f}" for t, r in table.items()]
    return "\n".join(lines)


def standstill_labels(data: Dataset, speed: float = 1.0) -> dict[str, dict[str, float]]:
    """Per task: the share of the steps at which the ego is slower than ``speed`` m/s, and the share of each label
    there (the teacher's where the step has one, else the executed action): how often a stopped car is told to
    go."""
    a = data.arrays
    slow = _ego_speed(a) < speed
    label = np.where(a["teacher"] != NO_LABEL, a["teacher"], a["actions"]).astype(np.int64)
    step_task = np.repeat(a["episode_task"], a["episode_length"])
    out = {}
    for k, task in enumerate(TASKS):
        m = step_task == k
        if m.any():
            counts = np.bincount(label[m & slow], minlength=3)
            out[task] = {"steps": int(m.sum()), "standstill": float(slow[m].mean()),
                         **{name: float(c / max(1, counts.sum())) for name, c in zip(ACTIONS, counts)}}
    return out


def format_standstill(name: str, table: dict[str, dict[str, float]], speed: float = 1.0) -> str:
    lines = [f"{name}: steps with the ego under {speed:g} m/s, and what they were labelled",
             f"{'task':<9} {'steps':>6} {'standstill':>10} " + " ".join(f"{n:>10}" for n in ACTIONS)]
    lines += [f"{t:<9} {r['steps']:>6} {100 * r['standstill']:9.1f}% "
              + " ".join(f"{100 * r[n]:9.1f}%" for n in ACTIONS) for t, r in table.items()]
    return "\n".join(lines)
