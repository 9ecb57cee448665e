"""The rule's ego model: its kinematics along its route (the speed profiles it can drive, whether it can still
stop before its line) from the ego's row of the observation and the scenario."""

from __future__ import annotations

import functools

import numpy as np

import mtd_ros.policies.rule.kernels as kernels
from mtd_ros.core.tasks import SLOW_DOWN, SPEED_UP
from mtd_ros.sim.env import ACCELERATIONS, FEATURES, ego_route

EGO_LENGTH = 5.0
ACC = ACCELERATIONS["FASTER"]
"""the acceleration of speed up (slow down is its negative) [m/s^2]"""

_P, _X, _Y, _VX, _VY, _H = (FEATURES.index(f) for f in ("presence", "x", "y", "vx", "vy", "heading"))


PROFILES = (ACC, 0.0, -ACC)
"""the first period's accelerations of the speed profiles the rule weighs, each followed by speeding up: speed up;
cruise, then speed up; slow down, then speed up"""
_PROFILES = np.array(PROFILES)


@functools.lru_cache(maxsize=16)
def _times(horizon: float, dt: float, period: float) -> tuple[np.ndarray, int]:
    """A profile's sample times, and how many of them fall in the first period."""
    t = np.arange(0.0, horizon + 1e-9, dt)
    t.flags.writeable = False
    return t, int(np.count_nonzero(t < period))


def ego_profiles(s0: float, v0: float, firsts: tuple[float, ...] | np.ndarray, then: float, horizon: float,
                 dt: float, vmax: float, period: float) -> tuple[np.ndarray, np.ndarray]:
    """Times ``(n,)`` and route positions ``(len(firsts), n)`` of the ego holding each of ``firsts`` for one period,
    then ``then``, on the env's integration: ``s += v dt``, then ``v = min(max(v + acc dt, 0), vmax)``.

    The step-by-step integration (``kernels.profiles``): speeds summed in order from each period's start, clipped
    where they pass a bound (which they then keep: they start inside the bounds and move one way)."""
    t, n1 = _times(horizon, dt, period)
    return t, kernels.profiles(float(s0), float(v0), np.asarray(firsts, dtype=float), float(then), t, n1, float(dt),
                               float(vmax))


def ego_profile(s0: float, v0: float, first: float, then: float, horizon: float, dt: float,
                vmax: float, period: float) -> tuple[np.ndarray, np.ndarray]:
    """Times and route positions of the ego holding ``first`` for one period, then ``then`` (``ego_profiles``)."""
    t, s = ego_profiles(s0, v0, (first,), then, horizon, dt, vmax, period)
    return t, s[0]


def braking_distance(v: float, dt: float, acc: float = ACC) -> float:
    """Distance to a stop at ``-acc`` from ``v`` on the env's integration (s += v dt, then v -= acc dt)."""
    return v * v / (2.0 * acc) + v * dt / 2.0


class EgoModel:
    """Where the ego is on its route and what it can still do: the part of ``RulePolicy`` that reads only the ego
    (``route``, ``vmax``, ``frame``, ``period``, ``horizon``, ``dt``, ``stop_margin``, ``commit_time``)."""

    route = None

    def _ego_state(self, m: np.ndarray, task: str) -> tuple[float, float]:
        """The ego's position on ``task``'s route and its speed."""
        if self.route is None or self.route.task != task:
            self.route = ego_route(task)
        ego = m[0]
        s0 = kernels.route_position(float(ego[_X]), float(ego[_Y]), self.route.xy, self.route.s)
        return float(s0), float(np.hypot(ego[_VX], ego[_VY]))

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

    def _speed_after(self, v0: float, acc: float) -> float:
        """The ego's speed after holding ``acc`` for one decision period."""
        return min(max(v0 + acc * self.period, 0.0), self.vmax)

    def _profiles(self, s0: float, v0: float) -> tuple[np.ndarray, np.ndarray]:
        """The times and the three ``PROFILES`` (rows), each followed by speeding up."""
        return ego_profiles(s0, v0, PROFILES, ACC, self.horizon, self.dt, self.vmax, self.period)

    def _room(self, s0: float) -> float:
        """Distance from the ego's front to where it must stop before the line (negative past it)."""
        return self.route.stop_line - self.stop_margin - (s0 + EGO_LENGTH / 2)

    def _stops_after(self, room: float, v0: float, acc: float) -> bool:
        """Whether, after holding ``acc`` for one period, the ego can still stop within ``room``."""
        v1 = self._speed_after(v0, acc)
        return room - (v0 + v1) / 2 * self.period >= braking_distance(v1, self.frame)

