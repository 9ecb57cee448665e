"""Where another car can go: its lane from the map and the paths that continue it.

Static map knowledge, like the ego's route (``mtd_ros.sim.env.ego_route``): the lanes of
highway-env's intersection, built once. A car is placed on the lane that best fits its
observed position and heading; a car on an approach lane may still take any of the
junction's three turns, a car inside the junction follows its lane, a car on an exit
lane drives away. Nothing here reads the simulator's state: only the observation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SPACING = 0.5
"""distance between a path's samples [m]"""


@dataclass(frozen=True)
class Path:
    """A chain of lanes sampled every ``SPACING`` metres; ``s`` starts at the first lane's start."""

    lanes: tuple[tuple[str, str, int], ...]
    s: np.ndarray
    xy: np.ndarray
    heading: np.ndarray
    """unwrapped, so that it interpolates across the turn from pi to -pi"""

    def at(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions and headings at route distances ``s`` (held at the path's end beyond it)."""
        x = np.interp(s, self.s, self.xy[:, 0])
        y = np.interp(s, self.s, self.xy[:, 1])
        return np.stack([x, y], axis=-1), np.interp(s, self.s, self.heading)


class LaneMap:
    """The intersection's lanes and, for each, the paths a car on it can still take."""

    def __init__(self) -> None:
        from mtd_ros.sim.env import empty_road_network

        self.network = empty_road_network()
        self.lanes = [((a, b, i), lane) for a, to in self.network.graph.items()
                      for b, lanes in to.items() for i, lane in enumerate(lanes)]
        self._paths: dict[tuple, list[Path]] = {}
        self._table: PathTable | None = None

    def locate(self, position: np.ndarray, heading: float) -> tuple[tuple[str, str, int], float]:
        """The lane that best fits a car's position and heading, and the car's distance along it."""
        costs = [lane.distance_with_heading(position, heading) for _, lane in self.lanes]
        index, lane = self.lanes[int(np.argmin(costs))]
        return index, float(lane.local_coordinates(position)[0])

    def locate_many(self, positions: np.ndarray, headings: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``locate`` for several cars at once: each one's lane (its number in ``lanes``) and its distance along it.

        Every lane's cost is computed as arrays, the straight lanes' and the circular ones' apart (the formulas of
        highway-env's lanes, equal to their own up to ~1e-13; the intersection has no other kind); where two lanes
        come within ``fast_road.SLACK`` of the best, the lanes' own costs decide, as ``locate`` does."""
        from mtd_ros.sim.fast_road import SLACK

        g = self._geometry()
        positions = np.asarray(positions, dtype=float).reshape(-1, 2)
        headings = np.asarray(headings, dtype=float)
        x, y, h = positions[:, :1], positions[:, 1:], headings[:, None]
        s = np.empty((len(positions), len(self.lanes)))  # the lanes in ``g["order"]``: straight ones, then circular
        costs = np.empty_like(s)
        ns = len(g["straight"])
        dx, dy = x - g["start"][:, 0], y - g["start"][:, 1]
        s[:, :ns] = dx * g["axes"][:, 0] + dy * g["axes"][:, 1]
        lat = np.abs(dx * g["axes"][:, 2] + dy * g["axes"][:, 3])
        costs[:, :ns] = lat + np.abs(_wrap(h - g["heading"]))
        dx, dy = x - g["centre"][:, 0], y - g["centre"][:, 1]
        radius, phase, direction = g["arc"]
        phi = phase + _wrap(np.arctan2(dy, dx) - phase)
        arc = direction * (phi - phase) * radius
        s[:, ns:] = arc
        lat = np.abs(direction * (radius - np.hypot(dx, dy)))
        costs[:, ns:] = lat + np.abs(_wrap(h - (direction * arc / radius + phase + np.pi / 2 * direction)))
        costs += np.maximum(s - g["length"], 0) + np.maximum(-s, 0)
        best = np.argmin(costs, axis=1)
        rows = np.arange(len(positions))
        along = s[rows, best]
        lane = g["order"][best]
        close = np.count_nonzero(costs <= costs[rows, best][:, None] + SLACK, axis=1) > 1
        for n in np.flatnonzero(close):  # a near tie: the lanes' own costs, in the lanes' order, as ``locate``
            candidates = np.sort(g["order"][costs[n] <= costs[n, best[n]] + SLACK])
            exact = [self.lanes[i][1].distance_with_heading(positions[n], float(headings[n])) for i in candidates]
            lane[n] = candidates[int(np.argmin(exact))]
            along[n] = s[n, int(np.flatnonzero(g["order"] == lane[n])[0])]
        return lane, along

    def _geometry(self) -> dict:
        """The lanes' parameters as arrays, straight lanes first, for ``locate_many``."""
        if getattr(self, "_geo", None) is None:
            from highway_env.road.lane import CircularLane, StraightLane

            straight = [i for i, (_, lane) in enumerate(self.lanes) if isinstance(lane, StraightLane)]
            circular = [i for i, (_, lane) in enumerate(self.lanes) if isinstance(lane, CircularLane)]
            if len(straight) + len(circular) != len(self.lanes):
                raise ValueError("locate_many knows straight and circular lanes only")
            lanes = [lane for _, lane in self.lanes]
            self._geo = {
                "straight": straight, "order": np.array(straight + circular),
                "start": np.array([lanes[i].start for i in straight], float).reshape(-1, 2),
                "axes": np.array([[*lanes[i].direction, *lanes[i].direction_lateral] for i in straight],
                                 float).reshape(-1, 4),
                "heading": np.array([lanes[i].heading for i in straight], float),
                "centre": np.array([lanes[i].center for i in circular], float).reshape(-1, 2),
                "arc": np.array([[lanes[i].radius, lanes[i].start_phase, lanes[i].direction] for i in circular],
                                float).reshape(-1, 3).T.copy(),
                "length": np.array([float(lanes[i].length) for i in straight + circular]),
            }
        return self._geo

    def table(self) -> PathTable:
        """Every lane's paths packed into flat arrays (built once)."""
        if self._table is None:
            self._table = PathTable([self.paths(index) for index, _ in self.lanes])
        return self._table

    def paths(self, index: tuple[str, str, int]) -> list[Path]:
        """Every chain of lanes from ``index`` through the junction to an exit lane."""
        if index not in self._paths:
            self._paths[index] = [self._sample(chain) for chain in self._chains((index,))]
        return self._paths[index]

    def _chains(self, chain: tuple[tuple[str, str, int], ...]) -> list[tuple[tuple[str, str, int], ...]]:
        last = chain[-1]
        if last[0].startswith("il") or last[1] not in self.network.graph:  # an exit lane: the end of the path
            return [chain]
        return [longer for nxt in self.network.graph[last[1]] for longer in self._chains(chain + ((last[1], nxt, 0),))]

    def _sample(self, chain: tuple[tuple[str, str, int], ...]) -> Path:
        from mtd_ros.sim.env import sample_lanes

        _, s, xy, heading = sample_lanes(self.network, chain, SPACING)
        return Path(chain, s, xy, np.unwrap(heading))


def _wrap(x: np.ndarray) -> np.ndarray:
    """highway-env's ``wrap_to_pi``, on arrays."""
    return ((x + np.pi) % (2 * np.pi)) - np.pi


class PathTable:
    """The paths of every lane of a ``LaneMap`` packed into flat arrays, so that the rule's compiled loops place many
    cars along many paths as ``Path.at`` places them (``np.interp``: ``mtd_ros.policies.rule.kernels._place``)."""

    def __init__(self, by_lane: list[list[Path]]) -> None:
        paths = [path for lane in by_lane for path in lane]
        self.paths = paths
        self.first = np.cumsum([0] + [len(lane) for lane in by_lane[:-1]])
        """the number of each lane's first path"""
        self.count = np.array([len(lane) for lane in by_lane])
        self.last_lane = [path.lanes[-1] for path in paths]
        sizes = np.array([len(path.s) for path in paths])
        self.start = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        """each path's first sample in the flat arrays"""
        self.size = sizes
        self.s = np.concatenate([path.s for path in paths])
        self.values = np.concatenate([np.stack([path.xy[:, 0], path.xy[:, 1], path.heading], axis=1)
                                      for path in paths])
        self.slope = np.zeros_like(self.values)
        """np.interp's slope of each sample's segment: (fp[j+1] - fp[j]) / (xp[j+1] - xp[j])"""
        ends = self.start + sizes - 1
        inner = np.setdiff1d(np.arange(len(self.s)), ends)
        self.slope[inner] = ((self.values[inner + 1] - self.values[inner])
                             / (self.s[inner + 1] - self.s[inner])[:, None])

    def reach(self, xy: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
        """For each path, a range ``[lo, hi]`` of its ``s`` outside which ``at`` is farther than ``radius`` from
        every point of ``xy`` (by 0.1 m at least): the samples within ``radius`` plus a spacing of ``xy``, padded by
        a spacing (a position between samples is within a spacing of both; infinite where a path's end is that
        close, as positions are held there); empty (lo > hi) where no sample is."""
        d2 = np.full(len(self.s), np.inf)
        for i in range(0, len(self.s), 512):
            block = self.values[i:i + 512, :2]
            d2[i:i + 512] = np.min((block[:, None, 0] - xy[None, :, 0]) ** 2
                                   + (block[:, None, 1] - xy[None, :, 1]) ** 2, axis=1)
        near = d2 < (radius + SPACING + 0.1) ** 2
        lo, hi = np.full(len(self.paths), np.inf), np.full(len(self.paths), -np.inf)
        for n, (start, size) in enumerate(zip(self.start, self.size)):
            hits = np.flatnonzero(near[start:start + size])
            if len(hits):
                s = self.s[start:start + size]
                lo[n] = -np.inf if hits[0] == 0 else s[hits[0]] - SPACING - 0.1
                hi[n] = np.inf if hits[-1] == size - 1 else s[hits[-1]] + SPACING + 0.1
        return lo, hi


_MAP: LaneMap | None = None


def lane_map() -> LaneMap:
    """The intersection's ``LaneMap`` (built once per process)."""
    global _MAP
    if _MAP is None:
        _MAP = LaneMap()
    return _MAP
