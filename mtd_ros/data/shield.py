"""The shield's labels: what committing and what yielding would lead to, from copies of the simulator.

At a state of a live episode (``mtd dataset record --shield``):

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
(``gpt:decode=shield``). The continuations are open-loop, so a state's labels cost
two to four short rollouts, not episodes of a policy.
"""

from __future__ import annotations

import numpy as np

from mtd_ros.core.tasks import ACTIONS, SLOW_DOWN, SPEED_UP
from mtd_ros.data.dataset import NO_OUTCOME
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
    from mtd_ros.data.counterfactual import choice_fails, rows_per_task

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
