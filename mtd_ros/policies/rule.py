"""The rule baseline: gap acceptance on predicted conflicts, from the observation alone.

It sees what a decision node sees (the observation matrix and the task) plus static
map knowledge: the ego's route for the task (``mtd_ros.sim.env.ego_route``). Each step:

1. locate the ego on its route and predict every other vehicle at constant velocity
   over a short horizon (centre and both ends of the car, so that a car standing
   across the route blocks it over its length); a predicted point within
   ``corridor`` metres of the route is a point where that vehicle will be *on* the
   ego's path, at a known time. Vehicles behind the ego in its own lane are left
   out (they follow it); a car driving ahead along the route is the lead car, and a
   car standing across the route ahead is an obstacle to stop behind.
2. a speed profile of the ego conflicts with that prediction when the ego is within
   ``reach`` metres (along the route) of such a point less than ``pet`` seconds
   before or after the other vehicle is there: a post-encroachment-time gap check.
3. before the line, while the ego can still stop there at 1 m/s^2: accept the gap
   (speed up) when "speed up from now on" is conflict-free and the ego is within
   ``commit_time`` of the line (further out the prediction is not worth committing
   to) or would still be able to stop after speeding up. Otherwise approach as fast
   as keeps it able to stop before the line (at most ``approach_speed`` while a
   conflict is predicted), so that it is near the line, still rolling, when a gap
   comes. Once it cannot stop before the line it is committed: it takes the fastest
   conflict-free profile (speed up; cruise, then speed up; slow down, then speed
   up), or speeds up to clear the junction when none is.
4. a lead car caps the action at the fastest one that keeps a stopping gap.

``predict=map`` (the ``rule_map`` policy, with the parameters chosen for it) replaces the
straight line of step 1 by the map: each car is placed on the lane that fits its
observed position and heading (``mtd_ros.policies.paths``) and predicted along every
path it can still take (all three turns before the junction, its own lane inside it),
at its speed and, if it is slower than ``accel_below``, also speeding up at ``accel``.
Where a predicted car drives along the route it is a car to follow, not a crossing.

``merge_pet`` (off by default) keeps, instead, every predicted point along the route as a conflict too, and asks a
wider gap of the paths that end on the ego's exit lane: a car that merges in ahead or behind is in the same lane
afterwards, so 0.4 s between the two at the merge is a collision a second later. ``lead_angle`` widens the heading
difference under which a car on the route ahead is the lead car (one turning onto the ego's lane ahead of it).
``waiting_gap`` (off by default) predicts a standing car within that distance of the standing ego as standing
only: it waits for the ego, and predicting it moving off would have the two wait for each other until the episode
times out.

``assess`` returns the quantities a decision is made of (``ASSESSMENT``), for a learner to
see (``mtd_ros.gpt.inputs``). A check at the commitment, tried and not shipped, lives in
``mtd_ros.research.commit_check`` (the ``rule_map_commit`` policy).

The ego's kinematics (its speed limit, the frame time of the env's integration and
the decision period) come from the ``ScenarioConfig`` the policy is built with
(``make_policy("rule", scenario=config)``; the evaluator and the decision node pass
the one they run), so ``--scenario max_speed=...`` changes the rule's predictions too.
"""

from __future__ import annotations

import inspect
from typing import Any

import numpy as np
from tqdm import tqdm

from mtd_ros.core.tasks import CRUISE, SLOW_DOWN, SPEED_UP
from mtd_ros.policies.base import register
from mtd_ros.policies.paths import lane_map
from mtd_ros.sim.env import ACCELERATIONS, FEATURES, ScenarioConfig, ego_route
from mtd_ros.wire.messages import Observation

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

EGO_LENGTH = 5.0
ACC = ACCELERATIONS["FASTER"]
"""the acceleration of speed up (slow down is its negative) [m/s^2]"""

_P, _X, _Y, _VX, _VY, _H = (FEATURES.index(f) for f in ("presence", "x", "y", "vx", "vy", "heading"))


def ego_profile(s0: float, v0: float, first: float, then: float, horizon: float, dt: float,
                vmax: float, period: float) -> tuple[np.ndarray, np.ndarray]:
    """Times and route positions of the ego holding ``first`` for one period, then ``then``."""
    t = np.arange(0.0, horizon + 1e-9, dt)
    s = np.empty_like(t)
    pos, v = s0, v0
    for i, ti in enumerate(t):
        s[i] = pos
        acc = first if ti < period else then
        pos += v * dt
        v = min(max(v + acc * dt, 0.0), vmax)
    return t, s


def sq_dist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Squared distances between every point of ``a`` (N, 2) and of ``b`` (M, 2), as (N, M): the sum of the two
    squared differences, what ``np.sum(..., axis=2)`` gives bit for bit, without its slow reduction over pairs."""
    return (a[:, None, 0] - b[None, :, 0]) ** 2 + (a[:, None, 1] - b[None, :, 1]) ** 2


def braking_distance(v: float, dt: float, acc: float = ACC) -> float:
    """Distance to a stop at ``-acc`` from ``v`` on the env's integration (s += v dt, then v -= acc dt)."""
    return v * v / (2.0 * acc) + v * dt / 2.0


@register("rule", takes_scenario=True)
class RulePolicy:
    """Gap acceptance with constant-velocity prediction; see the module docstring."""

    name = "rule"

    def __init__(self, pet: float = 0.7, reach: float = 4.5, corridor: float = 2.5, horizon: float = 7.0,
                 stop_margin: float = 1.0, dt: float = 0.1, jam_gap: float = 2.0,
                 approach_speed: float = 5.0, commit_time: float = 3.0, predict: str = "line",
                 accel: float = 2.0, fast_speed: float = 11.0, accel_below: float = float("inf"),
                 merge_pet: float = 0.0,
                 lead_angle: float = 30.0, waiting_gap: float = 0.0, scenario: ScenarioConfig | None = None) -> None:
        if predict not in ("line", "map"):
            raise ValueError(f"predict must be 'line' or 'map', got {predict!r}")
        if waiting_gap < 0:
            raise ValueError(f"waiting_gap must be >= 0 (0: off), got {waiting_gap}")
        if merge_pet < 0:
            raise ValueError(f"merge_pet must be >= 0 (0: a car predicted along the route is one to follow), "
                             f"got {merge_pet}")
        scenario = scenario or ScenarioConfig()
        self.vmax = float(scenario.max_speed)
        self.frame = 1.0 / scenario.simulation_frequency
        self.period = 1.0 / scenario.policy_frequency
        self.approach_speed, self.commit_time = float(approach_speed), float(commit_time)
        self.jam_gap = float(jam_gap)
        self.pet, self.reach, self.corridor = float(pet), float(reach), float(corridor)
        self.horizon, self.stop_margin, self.dt = float(horizon), float(stop_margin), float(dt)
        self.predict, self.accel, self.fast_speed = predict, float(accel), float(fast_speed)
        self.accel_below, self.merge_pet = float(accel_below), float(merge_pet)
        self.lead_angle, self.waiting_gap = float(lead_angle), float(waiting_gap)
        self._standing_ego: np.ndarray | None = None
        self.lanes = lane_map() if predict == "map" else None
        self.route = None

    def reset(self, task: str, seed: int) -> None:
        self.route = ego_route(task)

    def act(self, obs: Observation) -> int:
        if tuple(obs.features) != FEATURES:
            raise ValueError(f"the rule reads features {list(FEATURES)}, the observation has {list(obs.features)}")
        return self.decide(obs.matrix, obs.task)

    def decide(self, matrix: np.ndarray, task: str) -> int:
        """The action for one observation matrix (``FEATURES`` columns) on ``task``."""
        s0, v0, far, lead = self._view(matrix, task)
        cap = self._following_cap(s0, v0, lead)
        return min(cap, self._gap_acceptance(s0, v0, self._within_horizon(far), far))

    def action_probs(self, task: str, matrices: np.ndarray) -> np.ndarray:
        """One-hot decisions for a batch of recorded observations (the rule is memoryless), so that
        ``mtd dataset relabel`` can label a dataset with it after the fact."""
        out = np.zeros((len(matrices), 3), np.float32)
        for i, matrix in enumerate(tqdm(matrices, desc=f"{self.name} labels ({task})", unit="step", leave=False)):
            out[i, self.decide(matrix, task)] = 1.0
        return out

    def assess(self, matrix: np.ndarray, task: str) -> np.ndarray:
        """The rule's view of one observation, as ``ASSESSMENT`` (float32, each in [-1, 1]): the quantities its
        decision is made of, not the decision. A learner given these learns how they combine (and, from
        outcomes, where they mislead) instead of the map's geometry from raw positions."""
        s0, v0, far, lead = self._view(matrix, task)
        points = self._within_horizon(far)
        room = self._room(s0)
        stops = [self._stops_after(room, v0, acc) for acc in (ACC, 0.0)]
        soon = self._reaches_line_soon(s0, v0)
        margins = [self._margin(*self._profile(s0, v0, first, ACC), points) for first in (ACC, 0.0, -ACC)]
        cap = self._following_cap(s0, v0, lead)
        gap, v_lead = (1.0, 1.0) if lead is None else ((lead[0] - s0 - EGO_LENGTH) / 50.0, lead[1] / self.vmax)
        out = [room / 50.0, v0 / self.vmax, float(room >= braking_distance(v0, self.frame)), *map(float, stops),
               float(soon), *(m / self.horizon for m in margins), *(float(m >= self.pet) for m in margins),
               float(lead is not None), gap, v_lead, *(float(cap == a) for a in (SLOW_DOWN, CRUISE, SPEED_UP))]
        return np.clip(np.asarray(out, dtype=np.float32), -1.0, 1.0)

    def _view(self, matrix: np.ndarray, task: str) -> tuple[float, float, np.ndarray, tuple[float, float] | None]:
        """The ego's position on ``task``'s route and its speed, the predicted conflict points (up to
        ``_lookahead()``) and the lead car."""
        m = np.asarray(matrix, dtype=float)
        s0, v0 = self._ego_state(m, task)
        self._standing_ego = m[0, [_X, _Y]] if self.waiting_gap > 0 and v0 < 0.5 else None
        points, lead = self._conflict_points(m[1:], s0)
        return s0, v0, points, lead

    def _ego_state(self, m: np.ndarray, task: str) -> tuple[float, float]:
        """The ego's position on ``task``'s route and its speed."""
        if self.route is None or self.route.task != task:
            self.route = ego_route(task)
        ego = m[0]
        return self.route.locate(ego[[_X, _Y]]), float(np.hypot(ego[_VX], ego[_VY]))

    def on_exit(self, matrix: np.ndarray, task: str) -> bool:
        """Whether the ego is past the junction, on its exit lane."""
        s0, _ = self._ego_state(np.asarray(matrix, dtype=float), task)
        return s0 >= self.route.starts[2]

    def stands_in_junction(self, matrix: np.ndarray, task: str, speed: float = 1.0) -> bool:
        """Whether the ego is past its stop line, not yet on its exit, and slower than ``speed`` [m/s]."""
        s0, v0 = self._ego_state(np.asarray(matrix, dtype=float), task)
        return self.route.stop_line < s0 < self.route.starts[2] and v0 < speed

    def stays_able_to_stop(self, matrix: np.ndarray, task: str, action: int) -> bool:
        """Whether the ego can stop before its line now and, for speed up or cruise, still after holding ``action``
        for one period (``assess``'s ``can_stop`` and ``stops_after_*``, without predicting the other cars)."""
        s0, v0 = self._ego_state(np.asarray(matrix, dtype=float), task)
        room = self._room(s0)
        if room < braking_distance(v0, self.frame):
            return False
        return action == SLOW_DOWN or self._stops_after(room, v0, ACC if action == SPEED_UP else 0.0)

    def _following_cap(self, s0: float, v0: float, lead: tuple[float, float] | None) -> int:
        """The fastest action that keeps a stopping gap to the lead car on the route.

        The ego brakes at only 1 m/s^2 while a human driver brakes at up to 6 (a yielding
        IDM car: highway-env clips its acceleration to ACC_MAX), so the
        gap covers the ego's braking distance less the lead's, plus a jam gap and a
        short reaction time; the lead is predicted at constant speed for one period.
        """
        if lead is None:
            return SPEED_UP
        s_lead, v_lead = lead
        period = self.period
        for action, acc in ((SPEED_UP, ACC), (CRUISE, 0.0)):
            v1 = self._speed_after(v0, acc)
            gap = (s_lead + v_lead * period) - (s0 + (v0 + v1) / 2 * period) - EGO_LENGTH
            if gap >= self.jam_gap + 0.5 * v1 + max(0.0, v1 * v1 / 2 - v_lead * v_lead / 12):
                return action
        return SLOW_DOWN

    def _speed_after(self, v0: float, acc: float) -> float:
        """The ego's speed after holding ``acc`` for one decision period."""
        return min(max(v0 + acc * self.period, 0.0), self.vmax)

    def _profile(self, s0: float, v0: float, first: float, then: float) -> tuple[np.ndarray, np.ndarray]:
        return ego_profile(s0, v0, first, then, self.horizon, self.dt, self.vmax, self.period)

    def _within_horizon(self, points: np.ndarray) -> np.ndarray:
        return points[points[:, 0] <= self.horizon + 1e-9]

    def _room(self, s0: float) -> float:
        """Distance from the ego's front to where it must stop before the line (negative past it)."""
        return self.route.stop_line - self.stop_margin - (s0 + EGO_LENGTH / 2)

    def _stops_after(self, room: float, v0: float, acc: float) -> bool:
        """Whether, after holding ``acc`` for one period, the ego can still stop within ``room``."""
        v1 = self._speed_after(v0, acc)
        return room - (v0 + v1) / 2 * self.period >= braking_distance(v1, self.frame)

    def _reaches_line_soon(self, s0: float, v0: float) -> bool:
        """Whether speeding up throughout brings the ego's front to the line within ``commit_time``."""
        t, s = self._profile(s0, v0, ACC, ACC)
        reaches_line = np.nonzero(s + EGO_LENGTH / 2 >= self.route.stop_line)[0]
        return len(reaches_line) > 0 and t[reaches_line[0]] <= self.commit_time

    def _gap_acceptance(self, s0: float, v0: float, points: np.ndarray, far: np.ndarray) -> int:
        room = self._room(s0)

        def free(first: float, then: float) -> bool:
            t, s = self._profile(s0, v0, first, then)
            return not self._conflicts(t, s, points)

        go_free = free(ACC, ACC)
        if room >= braking_distance(v0, self.frame):  # it can still stop before the line
            if go_free:
                soon = self._reaches_line_soon(s0, v0)
                if self._stops_after(room, v0, ACC) or (soon and self._clear_to_commit(s0, v0, far)):
                    return SPEED_UP  # accept the gap: close enough to trust the prediction
            # approach as fast as keeps it able to stop, to be near the line when a gap comes
            cap = np.inf if go_free else self.approach_speed
            for action, acc in ((SPEED_UP, ACC), (CRUISE, 0.0)):
                if min(v0 + acc * self.period, self.vmax) <= cap and self._stops_after(room, v0, acc):
                    return action
            return SLOW_DOWN
        if go_free:
            return SPEED_UP
        for action, first in ((SPEED_UP, ACC), (CRUISE, 0.0), (SLOW_DOWN, -ACC)):
            if free(first, ACC):
                return action
        return SPEED_UP

    def _conflict_points(self, others: np.ndarray, s0: float) -> tuple[np.ndarray, tuple[float, float] | None]:
        """Rows (time, route position) where a crossing vehicle is predicted on the ego's path,
        and the lead car (route position, speed along the route) if one drives ahead on it."""
        route = self.route
        taus = np.arange(0.0, self._lookahead() + 1e-9, 0.25)
        rows = []
        xy, s_route, heading = route.xy[::4], route.s[::4], route.heading[::4]
        heading_vectors = np.stack([np.cos(heading), np.sin(heading)], axis=-1)
        offsets = (0.0, EGO_LENGTH / 2, -EGO_LENGTH / 2)  # the car's centre and both ends
        lead: tuple[float, float] | None = None
        for row in others:
            if row[_P] < 0.5:
                continue
            p0 = row[[_X, _Y]]
            vel = row[[_VX, _VY]]
            d2 = sq_dist(p0[None, :], route.xy)[0]
            i0 = int(np.argmin(d2))
            on_path = d2[i0] < self.corridor ** 2
            along = np.cos(row[_H] - route.heading[i0]) > np.cos(np.radians(self.lead_angle))
            speed = float(np.hypot(*vel))
            if speed < 1.0 and not along:
                # a car standing across the route ahead is an obstacle to stop behind
                ends = p0[None, :] + np.outer(offsets, [np.cos(row[_H]), np.sin(row[_H])])
                e2 = sq_dist(ends, route.xy)
                k = np.unravel_index(int(np.argmin(e2)), e2.shape)[1]
                if e2.min() < self.corridor ** 2 and route.s[k] > s0 and (lead is None or route.s[k] < lead[0]):
                    lead = (float(route.s[k]), 0.0)
            if on_path and along:
                if route.s[i0] < s0:
                    continue  # behind the ego on its path: it follows the ego
                if lead is None or route.s[i0] < lead[0]:
                    lead = (float(route.s[i0]), float(max(0.0, vel @ [np.cos(route.heading[i0]), np.sin(route.heading[i0])])))
                continue
            # every prediction, its centre and both ends, at every tau, against the route at once
            predictions = self._predictions(row, taus)
            pts = np.concatenate([pred + end * direction for pred, direction, _ in predictions for end in offsets])
            directions = np.concatenate([direction for _, direction, _ in predictions for _ in offsets])
            dist2 = sq_dist(pts, xy)
            nearest = np.argmin(dist2, axis=1)
            hit = dist2[np.arange(len(pts)), nearest] < self.corridor ** 2
            gap = np.full(len(pts), self.pet)
            if self.predict == "map" and self.merge_pet > 0:  # a path that ends on the ego's exit lane merges in
                gap[np.repeat([merge for _, _, merge in predictions], len(offsets) * len(taus))] = self.merge_pet
            elif self.predict == "map":  # where it drives along the route it is a car to follow, not a crossing
                hit &= np.sum(directions * heading_vectors[nearest], axis=1) < np.cos(np.radians(30))
            times = np.tile(taus, len(predictions) * len(offsets))
            rows.append(np.stack([times[hit], s_route[nearest[hit]], gap[hit]], axis=1))
        return np.concatenate(rows).reshape(-1, 3) if rows else np.zeros((0, 3)), lead

    def _predictions(self, row: np.ndarray, taus: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, bool]]:
        """Predicted positions of a car at ``taus``, its unit direction there and whether its path ends on the ego's
        exit lane (a merge), one triple per prediction.

        ``line``: constant velocity in a straight line. ``map``: along every path the map leaves the car
        (``mtd_ros.policies.paths``), at its speed and, if slower than ``accel_below``, also speeding up at
        ``accel`` to ``fast_speed``.
        """
        p0, vel = row[[_X, _Y]], row[[_VX, _VY]]
        if self.predict == "line":
            pred = p0[None, :] + taus[:, None] * vel[None, :]
            step = np.diff(pred, axis=0, append=pred[-1:] + (pred[-1:] - pred[-2:-1] if len(pred) > 1 else 0))
            norm = np.linalg.norm(step, axis=1, keepdims=True)
            fallback = np.array([[np.cos(row[_H]), np.sin(row[_H])]])
            return [(pred, np.where(norm > 1e-6, step / np.maximum(norm, 1e-9), fallback), False)]
        speed = float(np.hypot(*vel))
        index, s0 = self.lanes.locate(p0, float(row[_H]))
        profiles = [s0 + speed * taus]
        if self.accel > 0 and speed < self.accel_below and not self._waits_for_ego(p0, speed):
            top = max(speed, self.fast_speed)
            t_top = (top - speed) / self.accel
            fast = np.where(taus < t_top, speed * taus + 0.5 * self.accel * taus ** 2,
                            speed * t_top + 0.5 * self.accel * t_top ** 2 + top * (taus - t_top))
            profiles.append(s0 + fast)
        out = []
        for path in self.lanes.paths(index):
            merge = self.route is not None and path.lanes[-1] == self.route.lanes[-1]
            for s in profiles:
                pos, heading = path.at(s)
                out.append((pos, np.stack([np.cos(heading), np.sin(heading)], axis=-1), merge))
        return out

    def _waits_for_ego(self, p0: np.ndarray, speed: float) -> bool:
        """Whether a car standing at ``p0`` is one that waits for the standing ego: both stand, within
        ``waiting_gap`` (``_view`` keeps the ego's position while it stands). highway-env's drivers hold back for a
        car they predict a conflict with or see ahead on a connected lane, so such a car moves off only after the
        ego does; predicting it speeding up would have them wait for each other until the episode times out."""
        return (self._standing_ego is not None and speed < 0.5
                and float(np.hypot(*(p0 - self._standing_ego))) < self.waiting_gap)

    def _lookahead(self) -> float:
        """How far ahead [s] the other cars are predicted: the horizon (a subclass may look further at the
        commitment than it decides on elsewhere)."""
        return self.horizon

    def _clear_to_commit(self, s0: float, v0: float, far: np.ndarray) -> bool:
        """Whether the ego may commit by speeding up now, where it could no longer stop after it: a hook that
        always allows it here (``mtd_ros.research.commit_check`` checks it on ``far``, the points up to
        ``_lookahead()``)."""
        return True

    def _conflicts(self, t: np.ndarray, s: np.ndarray, points: np.ndarray) -> bool:
        return self._margin(t, s, points) < self.pet

    def _margin(self, t: np.ndarray, s: np.ndarray, points: np.ndarray) -> float:
        """The smallest time between the ego and a predicted car within ``reach`` of the same route position
        (``horizon`` where there is none), less what that point's gap asks beyond ``pet`` (``merge_pet`` where the
        car merges along the route): the profile conflicts where it is under ``pet``."""
        near_space = np.abs(s[None, :] - points[:, 1:2]) < self.reach
        if not near_space.any():
            return self.horizon
        slack = np.abs(t[None, :] - points[:, :1]) - points[:, 2:3] + self.pet
        return float(min(self.horizon, slack[near_space].min()))


MAP_DEFAULTS: dict[str, Any] = {"predict": "map", "pet": 0.4, "horizon": 4.0, "accel": 2.0, "accel_below": 2.0}


@register("rule_map", takes_scenario=True)
class MapRulePolicy(RulePolicy):
    """The rule with map-aware prediction and the parameters chosen for it on the tuning seeds (``MAP_DEFAULTS``,
    docs/scenario.md "The rule with the map"). A car predicted along its lane is predicted better than along a
    straight line, so the horizon and the post-encroachment gap are shorter; only cars slower than 2 m/s are also
    predicted speeding up: those are the ones that stand in the junction and then move off."""

    name = "rule_map"

    def __init__(self, **params: Any) -> None:
        super().__init__(**{**MAP_DEFAULTS, **params})


MapRulePolicy.__signature__ = inspect.signature(RulePolicy).replace(parameters=[  # type: ignore[attr-defined]
    p.replace(default=MAP_DEFAULTS.get(p.name, p.default)) for p in inspect.signature(RulePolicy).parameters.values()])
