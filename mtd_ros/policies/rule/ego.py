"""The rule's ego model: its kinematics along its route (the speed profiles it can drive, whether it can still
stop before its line) from the ego's row of the observation and the scenario."""

from __future__ import annotations

import numpy as np

from mtd_ros.core.tasks import SLOW_DOWN, SPEED_UP
from mtd_ros.sim.env import ACCELERATIONS, FEATURES, ego_route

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

    def _speed_after(self, v0: float, acc: float) -> float:
        """The ego's speed after holding ``acc`` for one decision period."""
        return min(max(v0 + acc * self.period, 0.0), self.vmax)

    def _profile(self, s0: float, v0: float, first: float, then: float) -> tuple[np.ndarray, np.ndarray]:
        return ego_profile(s0, v0, first, then, self.horizon, self.dt, self.vmax, self.period)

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
