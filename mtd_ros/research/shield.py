"""A learned shield (tried, not shipped: docs/research/shield.md): labels of whether going and whether stopping
keeps a way out, a GPT head that learns them, and the ``gpt_shield`` policy that vetoes actions by it.

The labels, from copies of the simulator, at a state of a live episode (``mtd research record --shield``; as it
ran: ``mtd dataset record --shield``):

- ``go``: speed up until the episode ends; 1 if the ego arrives (the ``speed up`` entry of ``go_outcomes``; the
  other two are not recorded, ``NO_OUTCOME``).
- ``stop[a]``: take ``a``, then slow down for ``horizon`` steps; 1 if the ego is not hit meanwhile. A rollout ends
  early, as safe, once the ego stands still on its approach lane; and where a faster first action stops safely,
  the slower ones are taken to as well (braking sooner never brings the ego further in): they are not rolled out.

Speeding up throughout and slowing down throughout are the two ways out of any
state: across the junction, or to a stop before it (an ego that stops before the
line is never hit, ``docs/scenario.md``). An action whose go or stop outcome is 1
keeps one of them open, so a driver that only takes such actions never crashes:
after a safe go the next step's speed up is a safe go, after a safe stop the next
step's slow down is a safe stop. That is the gap acceptance the experts get wrong
(they go where a gap does not hold).

Each label reads the true hidden state (the others' styles, destinations, the
spawns to come). A model fitted to them by cross-entropy learns their chance given
what it sees, ``P(go | history)`` and ``P(stop | history)``: a shield a deployable
policy can act on by taking only actions that are likely enough to keep a way out
(``gpt_shield``). The continuations are open-loop, so a state's labels cost
two to four short rollouts, not episodes of a policy.

    mtd research record --policy ... --shield [HORIZON] [--shielded] ...   (as it ran: mtd dataset record ...)
    mtd research train-shield --data ... --threshold 0.9 ...             (as it ran: mtd train-gpt --shield-head ...)
    gpt_shield:checkpoint=runs/shield/s1/gpt.json,threshold=0.9,take_gaps=false
                                                 (as it ran: gpt:checkpoint=...,threshold=0.9,take_gaps=false)
    mtd research ship-shield --source RUN --threshold T      (as it ran: python -m mtd_ros.gpt.ship --threshold T)
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mtd_ros.core.tasks import ACTIONS, SLOW_DOWN, SPEED_UP
from mtd_ros.data.dataset import NO_OUTCOME, Dataset
from mtd_ros.gpt.config import TrainConfig, _f
from mtd_ros.policies.base import PolicyError, register
from mtd_ros.research.heads import SHIELD_OUTPUTS, HeadsPolicy, load, train_heads
from mtd_ros.sim.simulation import Simulation

STOP_HORIZON = 8
"""decision steps of slowing down a stop outcome checks: from the scenario's 8 m/s spawn speed, braking at
1 m/s^2 stops the ego in 8 s"""


def shield_outcomes(sim: Simulation, horizon: int = STOP_HORIZON) -> tuple[np.ndarray, np.ndarray]:
    """``(go, stop)``, each ``(3,)`` int8, at the live state of ``sim`` (left untouched: it branches)."""
    go = np.full(len(ACTIONS), NO_OUTCOME, np.int8)
    clone = sim.branch()
    obs = clone.step(SPEED_UP)
    while not obs.done:
        obs = clone.step(SPEED_UP)
    go[SPEED_UP] = obs.outcome == "arrived"
    stop = np.zeros(len(ACTIONS), np.int8)
    for a in reversed(range(len(ACTIONS))):  # speed up first
        clone = sim.branch()
        obs = clone.step(a)
        for _ in range(horizon):
            if obs.done or _stopped_before_the_junction(clone):
                break
            obs = clone.step(SLOW_DOWN)
        if obs.outcome != "crashed":
            stop[:a + 1] = 1
            break
    return go, stop


def _stopped_before_the_junction(sim: Simulation) -> bool:
    ego = sim.env.unwrapped.vehicle
    return ego.speed <= 1e-3 and str(ego.lane_index[0]).startswith("o")


def safe_action(preferred: int, go: np.ndarray, stop: np.ndarray, threshold: float = 0.5,
                take_gaps: bool = True) -> int:
    """Speed up where going now clears ``threshold`` (``take_gaps``: the gap is taken even where ``preferred``
    would wait); else ``preferred`` if it keeps a way out (its go or stop chance is at least ``threshold``); else
    the action likeliest to arrive among those whose go chance clears it (ties: the faster), else the likeliest
    not to be hit among those whose stop chance does (ties: the slower), else the one with the best chance of
    either.

    ``go`` / ``stop`` are the shield's labels (0 / 1: the clairvoyant shield) or a model's probabilities; a go entry
    that is unknown (``NO_OUTCOME`` or NaN) is never taken to keep a way out."""
    go, stop = np.asarray(go, np.float64), np.asarray(stop, np.float64)
    go = np.where(go < 0, np.nan, go)
    go_ok, stop_ok = go >= threshold, stop >= threshold
    if take_gaps and go_ok[SPEED_UP]:
        return SPEED_UP
    if go_ok[preferred] or stop_ok[preferred]:
        return int(preferred)
    fastest_first = slice(None, None, -1)
    if go_ok.any():
        return len(go) - 1 - int(np.where(go_ok, go, -1.0)[fastest_first].argmax())
    if stop_ok.any():
        return int(np.where(stop_ok, stop, -1.0).argmax())
    return len(go) - 1 - int(np.fmax(go, stop)[fastest_first].argmax())


def shield_summary(data) -> dict[str, dict[str, float | int]]:
    """Per task, over the steps with shield labels: how often no way out is open (every go and every stop
    outcome 0), how often going now arrives, how often the executed action keeps no way out while another does,
    and the same for the teacher's label (labelled steps only)."""
    from mtd_ros.research.counterfactual import choice_fails, rows_per_task

    a = data.arrays
    out: dict[str, dict[str, float | int]] = {}
    for task, rows in rows_per_task(data, data.shield_steps()):
        safe = (a["go_outcomes"][rows] == 1) | (a["stop_outcomes"][rows] == 1)
        some = safe.any(1)
        out[task] = {"steps": int(len(rows)), "no_way_out": float((~some).mean()),
                     "go_now_arrives": float((a["go_outcomes"][rows, SPEED_UP] == 1).mean()),
                     "executed_unsafe": choice_fails(safe, some, a["actions"][rows]),
                     "teacher_unsafe": choice_fails(safe, some, a["teacher"][rows])}
    return out


def format_shield(name: str, table: dict[str, dict[str, float | int]]) -> str:
    lines = [f"{name}: shield labels, % of the labelled steps",
             f"{'task':<9} {'steps':>6} {'no way out':>11} {'going now arrives':>18} {'executed unsafe':>16} "
             f"{'teacher unsafe':>15}  (unsafe: keeps no way out while another action does)"]
    for task, r in table.items():
        lines.append(f"{task:<9} {r['steps']:>6} {100 * r['no_way_out']:>10.1f}% {100 * r['go_now_arrives']:>17.1f}% "
                     f"{100 * r['executed_unsafe']:>15.1f}% {100 * r['teacher_unsafe']:>14.1f}%")
    return "\n".join(lines)


# ---- recording the labels ---------------------------------------------------


class ShieldLabels:
    """``go_outcomes`` / ``stop_outcomes`` of every live state (``mtd_ros.data.inprocess.StateLabels``); with
    ``shielded`` they also veto the driver (``safe_action`` without taking gaps: the clairvoyant shield; the driver
    still decides when to go, so the data visit the states a shielded driver passes through)."""

    def __init__(self, sim: Simulation, horizon: int = STOP_HORIZON, shielded: bool = False) -> None:
        if int(horizon) < 1:
            raise ValueError(f"--shield is the stop horizon in decision steps, at least 1, got {horizon}")
        self.horizon, self.shielded = int(horizon), bool(shielded)

    def __call__(self, sim: Simulation) -> dict[str, np.ndarray]:
        go, stop = shield_outcomes(sim, self.horizon)
        return {"go_outcomes": go, "stop_outcomes": stop}

    def execute(self, action: int, labels: dict[str, np.ndarray]) -> int:
        if not self.shielded:
            return action
        return safe_action(action, labels["go_outcomes"], labels["stop_outcomes"], take_gaps=False)


def shield_labels(horizon: int = STOP_HORIZON, shielded: bool = False) -> dict[str, Any]:
    """The labels as ``mtd_ros.data.record`` runs them (``record.json``'s ``labels``)."""
    return {"factory": "mtd_ros.research.shield:ShieldLabels", "horizon": int(horizon), "shielded": bool(shielded)}


# ---- the shield head --------------------------------------------------------


@dataclass
class ShieldConfig(TrainConfig):
    threshold: float = _f(0.9, "the checkpoint's default shield threshold (gpt_shield:threshold=)")

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0.0 < self.threshold <= 1.0:
            raise ValueError(f"--threshold is a probability, in (0, 1], got {self.threshold}")

    def run_settings(self) -> dict[str, Any]:
        return {**super().run_settings(), "shield_head": True}


def shield_targets(data: Dataset) -> np.ndarray:
    """(steps, 4) float32 targets of the shield head: the go outcome (speed up throughout), then each action's
    stop outcome, -1 where the data has none."""
    known = data.shield_steps()
    if not known.any():
        raise ValueError("--shield-head: the data has no shield labels (record them with "
                         "`mtd research record --shield ...`)")
    out = np.full((data.steps, SHIELD_OUTPUTS), -1.0, np.float32)
    a = data.arrays
    out[known] = np.concatenate([a["go_outcomes"][known, -1:], a["stop_outcomes"][known]], axis=1)
    return out


def train_shield(config: ShieldConfig, command: str | None = None, progress: bool = True,
                 stop_at: int | None = None) -> dict[str, Any]:
    """A GPT with a shield head, learning the go chance and each action's stop chance from the shield labels;
    its checkpoints decode with the shield at ``threshold``."""
    return train_heads(config, lambda data: {"shield_targets": shield_targets(data)}, shield_head=True,
                       decode={"rule": "shield", "threshold": config.threshold}, policy="gpt_shield",
                       command=command, progress=progress, stop_at=stop_at)


# ---- driving by it ----------------------------------------------------------


@register("gpt_shield", takes_scenario=True)
class ShieldGPTPolicy(HeadsPolicy):
    """``gpt`` with a shield head: speed up where speeding up arrives with chance >= ``threshold``, else follow
    the action head where its action keeps a way out, else the safest (``safe_action``; ``threshold``: the
    checkpoint's default); ``take_gaps=false``: the shield only vetoes, it never speeds up where the head would
    not."""

    name = "gpt_shield"

    def __init__(self, checkpoint: str | None = None, threshold: float | None = None, take_gaps: bool = True,
                 **params: Any) -> None:
        super().__init__(checkpoint=checkpoint, **params)
        if not self.config.shield_head:
            raise PolicyError("gpt_shield needs a model with a shield head (mtd research train-shield on data "
                              "recorded with --shield); this checkpoint has none")
        default = (self.checkpoint.meta.get("decode") or {}).get("threshold", 0.9)
        self.threshold = float(default if threshold is None else threshold)
        if not 0.0 < self.threshold <= 1.0:
            raise PolicyError(f"gpt_shield: threshold is a probability, in (0, 1], got {threshold}")
        self.take_gaps = bool(take_gaps)

    def _choose(self, logits: np.ndarray) -> int:
        n = len(ACTIONS)
        p = self.shield_chances(logits)
        go = np.full(n, np.nan)
        go[-1] = p[0]  # the go chance is speed up's
        return safe_action(int(logits[:n].argmax()), go, p[1:], self.threshold, self.take_gaps)

    def shield_chances(self, logits: np.ndarray) -> np.ndarray:
        """(4,) from one step's logits: the shield head's go chance, then its three stop chances."""
        first = len(ACTIONS) * (1 + int(self.config.value_head))
        return 1.0 / (1.0 + np.exp(-logits[first:first + SHIELD_OUTPUTS].astype(np.float64)))


def ship_shield(source: str | Path, dest: Path, threshold: float, evaluation: str | Path | None = None) -> Path:
    """Ship a model with a shield head with its threshold (chosen on tuning seeds), as ``mtd_ros.gpt.ship``."""
    from mtd_ros.gpt.ship import ship

    if not load(source).model.config.shield_head:
        raise ValueError(f"{source}: --threshold is for a model with a shield head; this one has none")
    if not 0.0 < threshold <= 1.0:
        raise ValueError(f"--threshold is a probability, in (0, 1], got {threshold}")
    return ship(source, dest, evaluation, decode={"rule": "shield", "threshold": float(threshold)},
                decides_by=f"the shield (threshold {float(threshold)}): speed up where the predicted chance that "
                "speeding up arrives clears it, else the action head where its action keeps a way out, else the "
                "safest", loader=load)
