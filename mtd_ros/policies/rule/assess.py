"""The rule's assessment: the quantities a decision is made of, for a learner to see (``mtd_ros.gpt.inputs``)."""

from __future__ import annotations

from typing import Any

import numpy as np

from mtd_ros.core.tasks import CRUISE, SLOW_DOWN, SPEED_UP
from mtd_ros.policies.rule.ego import EGO_LENGTH

ASSESSMENT: tuple[str, ...] = (
    "room", "speed", "can_stop", "stops_after_speed_up", "stops_after_cruise", "reaches_line_soon",
    "margin_speed_up", "margin_cruise_then_speed_up", "margin_slow_then_speed_up",
    "free_speed_up", "free_cruise_then_speed_up", "free_slow_then_speed_up",
    "lead", "lead_gap", "lead_speed", "cap_slow_down", "cap_cruise", "cap_speed_up",
)
"""``RulePolicy.assess``'s numbers: room to the stop line (/ 50 m) and speed (/ the limit); whether the ego can
still stop before the line now and after speeding up / cruising one period; whether speeding up reaches the line
within ``commit_time``; per profile (speed up; cruise, then speed up; slow down, then speed up) the time to the
nearest predicted conflict (/ ``horizon``; less what a merge asks beyond ``pet``) and whether it is free (>= ``pet``);
the lead car (present, gap / 50 m, speed / the limit); the following cap as one-hot."""


def assess(rule: Any, matrix: np.ndarray, task: str) -> np.ndarray:
    """``rule``'s (a ``RulePolicy``) view of one observation, as ``ASSESSMENT`` (float32, each in [-1, 1]): the quantities its
    decision is made of, not the decision. A learner given these learns how they combine (and, from
    outcomes, where they mislead) instead of the map's geometry from raw positions."""
    s0, v0, far, lead = rule._view(matrix, task)
    room, can_stop, stops_up, stops_cruise, soon, *margins, cap = rule._quantities(s0, v0, far, lead).tolist()
    gap, v_lead = (1.0, 1.0) if lead is None else ((lead[0] - s0 - EGO_LENGTH) / 50.0, lead[1] / rule.vmax)
    out = [room / 50.0, v0 / rule.vmax, can_stop, stops_up, stops_cruise, soon, *(m / rule.horizon for m in margins),
           *(float(m >= rule.pet) for m in margins), float(lead is not None), gap, v_lead,
           *(float(cap == a) for a in (SLOW_DOWN, CRUISE, SPEED_UP))]
    return np.array([min(max(v, -1.0), 1.0) for v in out], dtype=np.float32)  # np.clip's numbers, cheaper
