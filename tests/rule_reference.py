"""The rule's assessment and decision as they were before they became array code: one car, one prediction and one
speed profile at a time. The reference ``tests/test_rule_arrays.py`` compares the array code of
``mtd_ros.policies.rule`` with; nothing in the package uses it.

Each function takes a ``RulePolicy`` for its parameters and its scalar helpers (``_ego_state``, ``_room``,
``_stops_after``, ``_speed_after``, ``_lookahead``, ``_clear_to_commit``), which did not change; the following cap
is here (``following_cap``), as the policy had it before its decision became a compiled kernel.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mtd_ros.core.tasks import CRUISE, SLOW_DOWN, SPEED_UP
from mtd_ros.policies.rule.ego import _H, _P, _VX, _VY, _X, _Y, ACC, EGO_LENGTH, braking_distance
from mtd_ros.policies.rule.predict import sq_dist


def ego_profile(s0: float, v0: float, first: float, then: float, horizon: float, dt: float,
                vmax: float, period: float) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(0.0, horizon + 1e-9, dt)
    s = np.empty_like(t)
    pos, v = s0, v0
    for i, ti in enumerate(t):
        s[i] = pos
        acc = first if ti < period else then
        pos += v * dt
        v = min(max(v + acc * dt, 0.0), vmax)
    return t, s


def profile(rule: Any, s0: float, v0: float, first: float, then: float) -> tuple[np.ndarray, np.ndarray]:
    return ego_profile(s0, v0, first, then, rule.horizon, rule.dt, rule.vmax, rule.period)


def view(rule: Any, matrix: np.ndarray, task: str) -> tuple[float, float, np.ndarray, tuple[float, float] | None]:
    m = np.asarray(matrix, dtype=float)
    s0, v0 = rule._ego_state(m, task)
    standing_ego = m[0, [_X, _Y]] if rule.waiting_gap > 0 and v0 < 0.5 else None
    points, lead = conflict_points(rule, m[1:], s0, standing_ego)
    return s0, v0, points, lead


def conflict_points(rule: Any, others: np.ndarray, s0: float,
                    standing_ego: np.ndarray | None) -> tuple[np.ndarray, tuple[float, float] | None]:
    route = rule.route
    taus = np.arange(0.0, rule._lookahead() + 1e-9, 0.25)
    rows = []
    xy, s_route, heading = route.xy[::4], route.s[::4], route.heading[::4]
    heading_vectors = np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    offsets = (0.0, EGO_LENGTH / 2, -EGO_LENGTH / 2)
    lead: tuple[float, float] | None = None
    for row in others:
        if row[_P] < 0.5:
            continue
        p0 = row[[_X, _Y]]
        vel = row[[_VX, _VY]]
        d2 = sq_dist(p0[None, :], route.xy)[0]
        i0 = int(np.argmin(d2))
        on_path = d2[i0] < rule.corridor ** 2
        along = np.cos(row[_H] - route.heading[i0]) > np.cos(np.radians(rule.lead_angle))
        speed = float(np.hypot(*vel))
        if speed < 1.0 and not along:
            ends = p0[None, :] + np.outer(offsets, [np.cos(row[_H]), np.sin(row[_H])])
            e2 = sq_dist(ends, route.xy)
            k = np.unravel_index(int(np.argmin(e2)), e2.shape)[1]
            if e2.min() < rule.corridor ** 2 and route.s[k] > s0 and (lead is None or route.s[k] < lead[0]):
                lead = (float(route.s[k]), 0.0)
        if on_path and along:
            if route.s[i0] < s0:
                continue
            if lead is None or route.s[i0] < lead[0]:
                lead = (float(route.s[i0]),
                        float(max(0.0, vel @ [np.cos(route.heading[i0]), np.sin(route.heading[i0])])))
            continue
        predictions = predictions_of(rule, row, taus, standing_ego)
        pts = np.concatenate([pred + end * direction for pred, direction, _ in predictions for end in offsets])
        directions = np.concatenate([direction for _, direction, _ in predictions for _ in offsets])
        dist2 = sq_dist(pts, xy)
        nearest = np.argmin(dist2, axis=1)
        hit = dist2[np.arange(len(pts)), nearest] < rule.corridor ** 2
        gap = np.full(len(pts), rule.pet)
        if rule.predict == "map" and rule.merge_pet > 0:
            gap[np.repeat([merge for _, _, merge in predictions], len(offsets) * len(taus))] = rule.merge_pet
        elif rule.predict == "map":
            hit &= np.sum(directions * heading_vectors[nearest], axis=1) < np.cos(np.radians(30))
        times = np.tile(taus, len(predictions) * len(offsets))
        rows.append(np.stack([times[hit], s_route[nearest[hit]], gap[hit]], axis=1))
    return np.concatenate(rows).reshape(-1, 3) if rows else np.zeros((0, 3)), lead


def predictions_of(rule: Any, row: np.ndarray, taus: np.ndarray,
                   standing_ego: np.ndarray | None) -> list[tuple[np.ndarray, np.ndarray, bool]]:
    p0, vel = row[[_X, _Y]], row[[_VX, _VY]]
    if rule.predict == "line":
        pred = p0[None, :] + taus[:, None] * vel[None, :]
        step = np.diff(pred, axis=0, append=pred[-1:] + (pred[-1:] - pred[-2:-1] if len(pred) > 1 else 0))
        norm = np.linalg.norm(step, axis=1, keepdims=True)
        fallback = np.array([[np.cos(row[_H]), np.sin(row[_H])]])
        return [(pred, np.where(norm > 1e-6, step / np.maximum(norm, 1e-9), fallback), False)]
    speed = float(np.hypot(*vel))
    index, s0 = rule.lanes.locate(p0, float(row[_H]))
    profiles = [s0 + speed * taus]
    waits = (standing_ego is not None and speed < 0.5
             and float(np.hypot(*(p0 - standing_ego))) < rule.waiting_gap)
    if rule.accel > 0 and speed < rule.accel_below and not waits:
        top = max(speed, rule.fast_speed)
        t_top = (top - speed) / rule.accel
        fast = np.where(taus < t_top, speed * taus + 0.5 * rule.accel * taus ** 2,
                        speed * t_top + 0.5 * rule.accel * t_top ** 2 + top * (taus - t_top))
        profiles.append(s0 + fast)
    out = []
    for path in rule.lanes.paths(index):
        merge = rule.route is not None and path.lanes[-1] == rule.route.lanes[-1]
        for s in profiles:
            pos, heading = path.at(s)
            out.append((pos, np.stack([np.cos(heading), np.sin(heading)], axis=-1), merge))
    return out


def margin(rule: Any, t: np.ndarray, s: np.ndarray, points: np.ndarray) -> float:
    near_space = np.abs(s[None, :] - points[:, 1:2]) < rule.reach
    if not near_space.any():
        return rule.horizon
    slack = np.abs(t[None, :] - points[:, :1]) - points[:, 2:3] + rule.pet
    return float(min(rule.horizon, slack[near_space].min()))


def within_horizon(rule: Any, points: np.ndarray) -> np.ndarray:
    return points[points[:, 0] <= rule.horizon + 1e-9]


def reaches_line_soon(rule: Any, s0: float, v0: float) -> bool:
    t, s = profile(rule, s0, v0, ACC, ACC)
    reaches_line = np.nonzero(s + EGO_LENGTH / 2 >= rule.route.stop_line)[0]
    return len(reaches_line) > 0 and t[reaches_line[0]] <= rule.commit_time


def following_cap(rule: Any, s0: float, v0: float, lead: tuple[float, float] | None) -> int:
    """The fastest action that keeps a stopping gap to the lead car on the route."""
    if lead is None:
        return SPEED_UP
    s_lead, v_lead = lead
    period = rule.period
    for action, acc in ((SPEED_UP, ACC), (CRUISE, 0.0)):
        v1 = rule._speed_after(v0, acc)
        gap = (s_lead + v_lead * period) - (s0 + (v0 + v1) / 2 * period) - EGO_LENGTH
        if gap >= rule.jam_gap + 0.5 * v1 + max(0.0, v1 * v1 / 2 - v_lead * v_lead / 12):
            return action
    return SLOW_DOWN


def decide(rule: Any, matrix: np.ndarray, task: str, seen: tuple | None = None) -> int:
    """The decision (``seen``: ``view``'s answer for this matrix, if already computed)."""
    s0, v0, far, lead = seen or view(rule, matrix, task)
    cap = following_cap(rule, s0, v0, lead)
    points = within_horizon(rule, far)
    room = rule._room(s0)

    def free(first: float, then: float) -> bool:
        t, s = profile(rule, s0, v0, first, then)
        return not margin(rule, t, s, points) < rule.pet

    go_free = free(ACC, ACC)
    if room >= braking_distance(v0, rule.frame):
        if go_free:
            soon = reaches_line_soon(rule, s0, v0)
            if rule._stops_after(room, v0, ACC) or (soon and rule._clear_to_commit(s0, v0, far)):
                return min(cap, SPEED_UP)
        limit = np.inf if go_free else rule.approach_speed
        for action, acc in ((SPEED_UP, ACC), (CRUISE, 0.0)):
            if min(v0 + acc * rule.period, rule.vmax) <= limit and rule._stops_after(room, v0, acc):
                return min(cap, action)
        return min(cap, SLOW_DOWN)
    if go_free:
        return min(cap, SPEED_UP)
    for action, first in ((SPEED_UP, ACC), (CRUISE, 0.0), (SLOW_DOWN, -ACC)):
        if free(first, ACC):
            return min(cap, action)
    return min(cap, SPEED_UP)


def assess(rule: Any, matrix: np.ndarray, task: str, seen: tuple | None = None) -> np.ndarray:
    """The assessment (``seen``: ``view``'s answer for this matrix, if already computed)."""
    s0, v0, far, lead = seen or view(rule, matrix, task)
    points = within_horizon(rule, far)
    room = rule._room(s0)
    stops = [rule._stops_after(room, v0, acc) for acc in (ACC, 0.0)]
    soon = reaches_line_soon(rule, s0, v0)
    margins = [margin(rule, *profile(rule, s0, v0, first, ACC), points) for first in (ACC, 0.0, -ACC)]
    cap = following_cap(rule, s0, v0, lead)
    gap, v_lead = (1.0, 1.0) if lead is None else ((lead[0] - s0 - EGO_LENGTH) / 50.0, lead[1] / rule.vmax)
    out = [room / 50.0, v0 / rule.vmax, float(room >= braking_distance(v0, rule.frame)), *map(float, stops),
           float(soon), *(m / rule.horizon for m in margins), *(float(m >= rule.pet) for m in margins),
           float(lead is not None), gap, v_lead, *(float(cap == a) for a in (SLOW_DOWN, CRUISE, SPEED_UP))]
    return np.clip(np.asarray(out, dtype=np.float32), -1.0, 1.0)
