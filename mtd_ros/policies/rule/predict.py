"""The rule's predictor: every other car of the observation predicted over a short horizon, as the points (time,
route position, gap asked) where it will be on the ego's route, and the lead car; a straight line at constant
velocity (``predict=line``) or along every path the map leaves it (``predict=map``, ``mtd_ros.policies.paths``).

The loops over the cars, their paths and speed profiles are compiled (``kernels``: ``route_view``, ``locate``,
``map_points``, ``line_points``, ``margins``). What does not change between steps is made once: the lanes' paths
packed into flat arrays (``paths.PathTable``) and, for each route, a grid of the route samples that can lie within
``corridor`` of a point (``RouteGrid``, read by ``kernels._nearest``), so that each predicted point is measured
against a handful of samples, not the whole route.
"""

from __future__ import annotations

import functools
import math

import numpy as np

import mtd_ros.policies.rule.kernels as kernels
from mtd_ros.policies.paths import PathTable
from mtd_ros.policies.rule.ego import _H, _P, _VX, _VY, _X, _Y, EGO_LENGTH

OFFSETS = np.array([0.0, EGO_LENGTH / 2, -EGO_LENGTH / 2])
"""a predicted car's centre and both ends, along its direction"""
_COLUMNS = np.array([_P, _X, _Y, _VX, _VY, _H])
"""the observation's columns the kernels read (``kernels.route_view``)"""
_COS_ALONG = float(np.cos(np.radians(30)))
"""a predicted point whose direction is within 30 degrees of the route's drives along it (without merges)"""


def sq_dist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Squared distances between every point of ``a`` (N, 2) and of ``b`` (M, 2), as (N, M): the sum of the two
    squared differences, what ``np.sum(..., axis=2)`` gives bit for bit, without its slow reduction over pairs."""
    return (a[:, None, 0] - b[None, :, 0]) ** 2 + (a[:, None, 1] - b[None, :, 1]) ** 2


class RouteGrid:
    """The route samples ``xy`` near each cell of a square grid (``table``, read by ``kernels._nearest``): for any
    point, its nearest sample and the squared distance to it, exact wherever that distance is under ``corridor``
    (elsewhere only known to be at least that).

    A sample within ``corridor`` of a point lies within ``corridor`` plus half the cell's diagonal of the cell's
    centre, so each cell keeps those samples (in order, so that ties go to the first, as ``np.argmin``); cells at
    the border keep none, and a point outside the grid is measured against the border."""

    CELL = 1.0

    def __init__(self, xy: np.ndarray, corridor: float) -> None:
        cell = self.CELL
        pad = corridor + 3 * cell
        self.lo = xy.min(axis=0) - pad
        self.shape = tuple(int(n) for n in np.ceil((xy.max(axis=0) + pad - self.lo) / cell))
        radius2 = (corridor + cell * np.sqrt(0.5) + 1e-6) ** 2
        cx = self.lo[0] + (np.arange(self.shape[0]) + 0.5) * cell
        cy = self.lo[1] + (np.arange(self.shape[1]) + 0.5) * cell
        near = [np.flatnonzero(row) for x in cx
                for row in sq_dist(np.stack([np.full_like(cy, x), cy], axis=1), xy) <= radius2]
        width = max(1, max(len(n) for n in near))
        self.dummy = len(xy)
        self.table = np.full((len(near), width), self.dummy)
        for i, n in enumerate(near):
            self.table[i, :len(n)] = n
        self.top = np.array(self.shape) - 1
        self.x = np.append(xy[:, 0], 1e9)
        self.y = np.append(xy[:, 1], 1e9)


@functools.lru_cache(maxsize=32)
def _route_grid(task: str, corridor: float) -> RouteGrid:
    from mtd_ros.sim.env import ego_route

    return RouteGrid(ego_route(task).xy[::4], corridor)


@functools.lru_cache(maxsize=8)
def _route_s(task: str) -> np.ndarray:
    """The route positions of the samples a ``RouteGrid`` holds (every 4th of the route)."""
    from mtd_ros.sim.env import ego_route

    return np.ascontiguousarray(ego_route(task).s[::4])


@functools.lru_cache(maxsize=8)
def _route_directions(task: str) -> np.ndarray:
    """The unit heading vectors of the samples a ``RouteGrid`` holds (every 4th of the route)."""
    from mtd_ros.sim.env import ego_route

    heading = ego_route(task).heading[::4]
    return np.stack([np.cos(heading), np.sin(heading)], axis=-1)


@functools.lru_cache(maxsize=32)
def _path_reach(task: str, corridor: float) -> tuple[np.ndarray, np.ndarray]:
    """For each path of the lane map, the range of its ``s`` where a car's centre or ends can be within
    ``corridor`` of ``task``'s route (``PathTable.reach``)."""
    from mtd_ros.policies.paths import lane_map
    from mtd_ros.sim.env import ego_route

    return lane_map().table().reach(ego_route(task).xy[::4], corridor + EGO_LENGTH / 2)


@functools.lru_cache(maxsize=8)
def _taus(lookahead: float) -> np.ndarray:
    taus = np.arange(0.0, lookahead + 1e-9, 0.25)
    taus.flags.writeable = False
    return taus


class Predictor:
    """The part of ``RulePolicy`` that predicts the other cars (``pet``, ``reach``, ``corridor``, ``horizon``,
    ``predict``, ``accel``, ``fast_speed``, ``accel_below``, ``merge_pet``, ``lead_angle``, ``waiting_gap``,
    ``lanes``, ``route``) and measures a speed profile against the prediction."""

    def _prepare_tables(self) -> None:
        """Make the per-process constants every task's prediction reads (the route grids, the packed paths and
        where they come near each route: ~0.5 s, once per process), so that the first decision does not."""
        from mtd_ros.core.tasks import TASKS

        for task in TASKS:
            _route_grid(task, self.corridor)
            if self.predict == "map":
                _path_reach(task, self.corridor)

    def _within_horizon(self, points: np.ndarray) -> np.ndarray:
        return points[points[:, 0] <= self.horizon + 1e-9]

    def _conflict_points(self, others: np.ndarray, s0: float) -> tuple[np.ndarray, tuple[float, float] | None]:
        """Rows (time, route position, gap asked) where a crossing vehicle is predicted on the ego's path,
        and the lead car (route position, speed along the route) if one drives ahead on it.

        Each car is either on the route, driving along it (ahead of the ego: a car to follow, the nearest one
        the lead; behind: it follows the ego), or predicted (``_map_points``, ``_line_points``), its centre and
        both ends at every tau measured against the route; a car standing across the route ahead is an obstacle to
        stop behind."""
        route = self.route
        others = np.ascontiguousarray(others, dtype=float)
        lead_s, lead_v, predicted, speed = kernels.route_view(
            others, _COLUMNS, s0, route.xy, route.heading, route.s, self.corridor ** 2, self._cos_lead, OFFSETS)
        lead = None if lead_s == np.inf else (float(lead_s), float(lead_v))
        if not predicted.any():
            return np.zeros((0, 3)), lead
        if self.predict == "map":
            return self._map_points(others, predicted, speed), lead
        return self._line_points(others, predicted), lead

    @property
    def _cos_lead(self) -> float:
        """Under this cosine of the heading difference a car on the route ahead is not the lead car."""
        return math.cos(math.radians(self.lead_angle))

    def _map_points(self, others: np.ndarray, predicted: np.ndarray, speed: np.ndarray) -> np.ndarray:
        """``predict=map``'s conflict points of the ``predicted`` rows of ``others`` (at ``speed``): every path the
        map leaves each car, at its speed profiles, where it comes near the route (``PathTable.reach``)."""
        task = self.route.task
        lane, along = self._locate(others, predicted)
        ego = self._standing_ego
        table, grid = self.lanes.table(), _route_grid(task, self.corridor)
        lo, hi = _path_reach(task, self.corridor)
        return kernels.map_points(
            others, _COLUMNS, predicted, speed, lane, along, ego is not None,
            *((0.0, 0.0) if ego is None else (float(ego[0]), float(ego[1]))), self.waiting_gap,
            _taus(self._lookahead()), self.accel, self.accel_below, self.fast_speed, table.first, table.count,
            table.start, table.size, table.s, table.values, table.slope, lo, hi, self._merges(table), OFFSETS,
            grid.lo, grid.top, grid.shape[1], grid.table, grid.x, grid.y, _route_s(task), _route_directions(task),
            self.corridor ** 2, self.pet, self.merge_pet, _COS_ALONG)

    def _locate(self, others: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The lane and the distance along it of each of the ``rows`` of ``others`` (``LaneMap.locate_many``: near
        ties are left to its own code); zeros elsewhere."""
        from mtd_ros.sim.fast_road import SLACK

        g = self.lanes._geometry()
        lane, along, close = kernels.locate(others, _COLUMNS, rows, g["start"], g["axes"], g["heading"],
                                            g["centre"], g["arc"], g["length"], g["order"], SLACK)
        if close.any():
            lane[close], along[close] = self.lanes.locate_many(others[close][:, [_X, _Y]], others[close, _H])
        return lane, along

    def _line_points(self, others: np.ndarray, predicted: np.ndarray) -> np.ndarray:
        """``predict=line``'s conflict points of the ``predicted`` rows of ``others``: each car in a straight line
        at its velocity."""
        task = self.route.task
        grid = _route_grid(task, self.corridor)
        return kernels.line_points(others, _COLUMNS, predicted, _taus(self._lookahead()), OFFSETS, grid.lo,
                                   grid.top, grid.shape[1], grid.table, grid.x, grid.y, _route_s(task),
                                   self.corridor ** 2, self.pet)

    def _merges(self, table: PathTable) -> np.ndarray:
        """For each path of ``table``, whether it ends on the ego's exit lane (none without a route)."""
        if self.route is None:
            return np.zeros(len(table.paths), bool)
        key = (id(table), self.route.lanes[-1])
        if getattr(self, "_merges_key", None) != key:
            self._merges_key = key
            self._merges_of = np.array([last == self.route.lanes[-1] for last in table.last_lane])
        return self._merges_of

    def _lookahead(self) -> float:
        """How far ahead [s] the other cars are predicted: the horizon (a subclass may look further at the
        commitment than it decides on elsewhere)."""
        return self.horizon

    def _margin(self, t: np.ndarray, s: np.ndarray, points: np.ndarray) -> float:
        """``_margins`` of one profile."""
        return float(self._margins(t, s[None, :], points)[0])

    def _margins(self, t: np.ndarray, profiles: np.ndarray, points: np.ndarray) -> np.ndarray:
        """For each profile (rows of ``profiles``, at times ``t``): the smallest time between the ego and a
        predicted car within ``reach`` of the same route position (``horizon`` where there is none), less what
        that point's gap asks beyond ``pet`` (``merge_pet`` where the car merges along the route): a profile
        conflicts where it is under ``pet``."""
        return kernels.margins(t, np.ascontiguousarray(profiles), np.ascontiguousarray(points, dtype=float),
                               self.reach, self.pet, self.horizon)
