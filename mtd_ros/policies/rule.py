"""The rule baseline: gap acceptance on predicted conflicts, from the observation alone.

It sees what a decision node sees (the observation matrix and the task) plus static
map knowledge: the ego's route for the task (``mtd_ros.env.ego_route``). Each step:

1. locate the ego on its route and predict every other vehicle at constant velocity
   over a short horizon; a predicted point within ``corridor`` metres of the route
   is a point where that vehicle will be *on* the ego's path, at a known time.
   Vehicles behind the ego in its own lane are left out (they follow it).
2. a speed profile of the ego conflicts with that prediction when the ego is within
   ``reach`` metres (centre to centre, along the route) of such a point less than
   ``pet`` seconds before or after the other vehicle is there: a post-encroachment
   time gap check, which also keeps a time headway to a lead car on the route.
3. speed up if "speed up from now on" is conflict-free (accept the gap). Otherwise,
   before the stop line, keep the ability to stop there: cruise if a cruise step
   still leaves room to brake to a stop before the line and "cruise, then speed up"
   is conflict-free, else slow down. Once it cannot stop before the line any more
   (it accepted a gap, or the gap closed late) the ego is committed: it takes
   the fastest conflict-free profile (speed up, cruise, slow down), or speeds up to
   clear the junction when none is.
"""

from __future__ import annotations

import numpy as np

from mtd_ros.env import FEATURES, ego_route
from mtd_ros.messages import Observation
from mtd_ros.policies.base import register

SLOW_DOWN, CRUISE, SPEED_UP = 0, 1, 2
EGO_LENGTH = 5.0

_P, _X, _Y, _VX, _VY, _H = (FEATURES.index(f) for f in ("presence", "x", "y", "vx", "vy", "heading"))


class RoadMap:
    """Every lane of the intersection, sampled, with its successors (static map knowledge).

    Used to predict another vehicle along the lanes it can be on: constant speed,
    but along the road instead of a straight line, over every route it may take
    (the observation carries no intentions, so all of them are hypotheses).
    """

    def __init__(self, spacing: float = 0.5) -> None:
        from mtd_ros.env import ScenarioConfig, make_env

        env = make_env("left", ScenarioConfig(spawn_probability=0.0, initial_vehicles=0))
        env.reset(seed=0)
        graph = env.road.network.graph
        self.lanes: list[tuple[str, str]] = []
        self.points: list[np.ndarray] = []
        self.headings: list[np.ndarray] = []
        self.successors: dict[int, list[int]] = {}
        for a, ends in graph.items():
            for b, lanes in ends.items():
                lane = lanes[0]
                local = np.append(np.arange(0.0, lane.length, spacing), lane.length)
                self.lanes.append((a, b))
                self.points.append(np.array([lane.position(x, 0.0) for x in local]))
                self.headings.append(np.array([lane.heading_at(x) for x in local]))
        index = {lane: i for i, lane in enumerate(self.lanes)}
        for i, (a, b) in enumerate(self.lanes):
            self.successors[i] = [index[(b, c)] for c in graph.get(b, {})]
        self.spacing = spacing
        self._all = np.concatenate(self.points)
        self._all_heading = np.concatenate(self.headings)
        self._owner = np.concatenate([np.full(len(p), i) for i, p in enumerate(self.points)])
        self._offset = np.concatenate([np.arange(len(p)) for p in self.points])

    def paths(self, position: np.ndarray, heading: float, length: float) -> list[np.ndarray]:
        """Polylines from ``position`` along every lane sequence it may follow, ``length`` m long."""
        d2 = np.sum((self._all - position) ** 2, axis=1)
        aligned = np.cos(self._all_heading - heading) > np.cos(np.radians(40))
        d2 = np.where(aligned, d2, np.inf)
        best = float(np.min(d2))
        if not np.isfinite(best) or best > 9.0:
            return []
        paths = []
        starts = {}
        for k in np.nonzero(d2 <= best + 0.5)[0]:
            lane = int(self._owner[k])
            starts[lane] = min(starts.get(lane, 10**9), int(self._offset[k]))
        for lane, offset in starts.items():
            pieces = [self.points[lane][offset:]]
            self._extend(lane, pieces, len(pieces[0]) * self.spacing, length, paths)
        return paths

    def _extend(self, lane: int, pieces: list[np.ndarray], have: float, length: float, out: list) -> None:
        succ = self.successors[lane]
        if have >= length or not succ:
            out.append(np.concatenate(pieces))
            return
        for nxt in succ:
            self._extend(nxt, pieces + [self.points[nxt]], have + len(self.points[nxt]) * self.spacing, length, out)


_MAP: RoadMap | None = None


def road_map() -> RoadMap:
    global _MAP
    if _MAP is None:
        _MAP = RoadMap()
    return _MAP


def ego_profile(s0: float, v0: float, first: float, then: float, horizon: float, dt: float,
                vmax: float = 12.0, period: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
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


def braking_distance(v: float, dt: float = 1.0 / 15) -> float:
    """Distance to a stop at -1 m/s^2 from ``v`` on the env's integration (s += v dt, then v -= dt)."""
    return v * v / 2.0 + v * dt / 2.0


@register("rule")
class RulePolicy:
    """Gap acceptance with constant-velocity prediction; see the module docstring."""

    name = "rule"

    def __init__(self, pet: float = 1.5, reach: float = 6.0, corridor: float = 2.8, horizon: float = 7.0,
                 stop_margin: float = 1.0, dt: float = 0.1, jam_gap: float = 2.0, along_lanes: int = 1) -> None:
        self.jam_gap, self.along_lanes = float(jam_gap), bool(along_lanes)
        self.pet, self.reach, self.corridor = float(pet), float(reach), float(corridor)
        self.horizon, self.stop_margin, self.dt = float(horizon), float(stop_margin), float(dt)
        self.route = None

    def reset(self, task: str, seed: int) -> None:
        self.route = ego_route(task)

    def act(self, obs: Observation) -> int:
        if self.route is None or self.route.task != obs.task:
            self.route = ego_route(obs.task)
        m = np.asarray(obs.matrix, dtype=float)
        ego = m[0]
        s0 = self.route.locate(ego[[_X, _Y]])
        v0 = float(np.hypot(ego[_VX], ego[_VY]))
        points, lead = self._conflict_points(m[1:], s0)
        cap = self._following_cap(s0, v0, lead)
        return min(cap, self._gap_acceptance(s0, v0, points))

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
        for action, acc in ((SPEED_UP, 1.0), (CRUISE, 0.0)):
            v1 = min(max(v0 + acc, 0.0), 12.0)
            gap = (s_lead + v_lead) - (s0 + (v0 + v1) / 2) - EGO_LENGTH
            if gap >= self.jam_gap + 0.5 * v1 + max(0.0, v1 * v1 / 2 - v_lead * v_lead / 12):
                return action
        return SLOW_DOWN

    def _gap_acceptance(self, s0: float, v0: float, points: np.ndarray) -> int:
        front = s0 + EGO_LENGTH / 2
        room = self.route.stop_line - self.stop_margin - front

        def free(first: float, then: float) -> bool:
            t, s = ego_profile(s0, v0, first, then, self.horizon, self.dt)
            return not self._conflicts(t, s, points)

        if free(1.0, 1.0):
            return SPEED_UP
        if room >= braking_distance(v0):  # it can still stop before the line: approach only as fast as keeps it so
            if room - v0 > braking_distance(v0) and free(0.0, 1.0):
                return CRUISE
            return SLOW_DOWN
        for action, first in ((SPEED_UP, 1.0), (CRUISE, 0.0), (SLOW_DOWN, -1.0)):
            if free(first, first if action == SLOW_DOWN else 1.0):
                return action
        return SPEED_UP

    def _conflict_points(self, others: np.ndarray, s0: float) -> tuple[np.ndarray, tuple[float, float] | None]:
        """Rows (time, route position) where a crossing vehicle is predicted on the ego's path,
        and the lead car (route position, speed along the route) if one drives ahead on it."""
        route = self.route
        taus = np.arange(0.0, self.horizon + 1e-9, 0.25)
        rows = []
        lead: tuple[float, float] | None = None
        for row in others:
            if row[_P] < 0.5:
                continue
            p0 = row[[_X, _Y]]
            vel = row[[_VX, _VY]]
            d2 = np.sum((route.xy - p0) ** 2, axis=1)
            i0 = int(np.argmin(d2))
            on_path = d2[i0] < self.corridor ** 2
            along = np.cos(row[_H] - route.heading[i0]) > np.cos(np.radians(30))
            if on_path and along:
                if route.s[i0] < s0:
                    continue  # behind the ego on its path: it follows the ego
                if lead is None or route.s[i0] < lead[0]:
                    lead = (float(route.s[i0]), float(max(0.0, vel @ [np.cos(route.heading[i0]), np.sin(route.heading[i0])])))
                continue
            for pred in self._predict(p0, vel, float(row[_H]), taus):
                dist2 = np.sum((pred[:, None, :] - route.xy[None, ::4, :]) ** 2, axis=2)
                nearest = np.argmin(dist2, axis=1)
                hit = dist2[np.arange(len(taus)), nearest] < self.corridor ** 2
                for tau, j in zip(taus[hit], nearest[hit]):
                    rows.append((tau, route.s[::4][j]))
        return np.asarray(rows, dtype=float).reshape(-1, 2), lead

    def _predict(self, p0: np.ndarray, vel: np.ndarray, heading: float, taus: np.ndarray) -> list[np.ndarray]:
        """Positions at ``taus`` at constant speed along every lane sequence the vehicle may follow
        (a straight line at constant velocity when it is on no lane)."""
        speed = float(np.hypot(*vel))
        if speed < 0.1:
            return [np.repeat(p0[None, :], len(taus), axis=0)]
        paths = road_map().paths(p0, heading, speed * taus[-1] + 1.0) if self.along_lanes else []
        if not paths:
            return [p0[None, :] + taus[:, None] * vel[None, :]]
        out, seen = [], set()
        for path in paths:
            key = tuple(np.round(path[-1], 1))
            if key in seen:
                continue
            seen.add(key)
            seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
            cum = np.concatenate([[0.0], np.cumsum(seg)])
            d = np.minimum(speed * taus, cum[-1])
            out.append(np.stack([np.interp(d, cum, path[:, 0]), np.interp(d, cum, path[:, 1])], axis=1))
        return out

    def _conflicts(self, t: np.ndarray, s: np.ndarray, points: np.ndarray) -> bool:
        if len(points) == 0:
            return False
        near_time = np.abs(t[None, :] - points[:, :1]) < self.pet
        near_space = np.abs(s[None, :] - points[:, 1:2]) < self.reach
        return bool(np.any(near_time & near_space))
