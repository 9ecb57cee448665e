"""The intersection's lanes as arrays: highway-env's ``IntersectionEnv._make_road`` without highway-env.

Twenty lanes, numbered in the order highway-env's ``RoadNetwork.graph`` iterates them (so that
``argmin`` breaks ties the way ``get_closest_lane_index`` does). Straight lanes keep a start,
a direction and a lateral direction; circular lanes a centre, a radius, a start phase and a
turning direction. Everything a frame needs about the graph is a small table: the lanes a
neighbour search looks on (the lane, its next and its previous lanes, with their offsets), the
route of every (entry, exit) pair, and the priorities of the ``RegulatedRoad``.
``tests/test_twin_road.py`` checks every number against highway-env's own network.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import mtd_ros.twin.kernels as kernels
from mtd_ros.core.scenario import APPROACH_LENGTH

LANE_WIDTH = 4.0  # highway-env's AbstractLane.DEFAULT_WIDTH
VEHICLE_LENGTH = 5.0  # AbstractLane.VEHICLE_LENGTH and Vehicle.LENGTH
SPEED_LIMIT = 10.0
STRAIGHT, CIRCULAR = 0, 1


def wrap_to_pi(x: np.ndarray) -> np.ndarray:
    return ((x + np.pi) % (2 * np.pi)) - np.pi


@dataclass(frozen=True)
class Road:
    """The lane table. Arrays are indexed by lane number; ``names[k]`` is highway-env's ``(from, to, 0)``."""

    names: tuple[tuple[str, str, int], ...]
    kind: np.ndarray  # STRAIGHT | CIRCULAR
    origin: np.ndarray  # (L, 2): straight start, circular centre
    axes: np.ndarray  # (L, 4): straight direction and lateral direction
    radius: np.ndarray
    start_phase: np.ndarray
    turn: np.ndarray  # circular direction: +1 clockwise, -1 counter-clockwise
    length: np.ndarray
    heading: np.ndarray  # straight lanes' heading
    priority: np.ndarray
    speed_limit: np.ndarray
    search: np.ndarray  # (L, K): lanes a neighbour search looks on, -1 padded
    search_offset: np.ndarray  # (L, K)
    from_junction: np.ndarray  # lane starts at an ``ir`` node (inside the junction)
    exit_lane: np.ndarray  # lane goes from ``il`` to ``o``
    routes: np.ndarray  # (4, 4, 3): the lanes from entry a to exit b (a != b)
    straight: np.ndarray  # the numbers of the straight lanes
    circular: np.ndarray  # the numbers of the arcs

    @property
    def count(self) -> int:
        return len(self.names)

    def number(self, name: tuple) -> int:
        return self.names.index((name[0], name[1], 0))

    def coordinates(self, x: np.ndarray, y: np.ndarray, lanes: np.ndarray | None = None
                    ) -> tuple[np.ndarray, np.ndarray]:
        """``local_coordinates`` of points ``(x, y)``: on every lane (``(..., L)``), or on ``lanes`` (same shape)."""
        if lanes is None:
            return self._all_coordinates(np.asarray(x, float), np.asarray(y, float))
        kind, radius, phase, turn = self.kind[lanes], self.radius[lanes], self.start_phase[lanes], self.turn[lanes]
        origin, axes = self.origin[lanes], self.axes[lanes]
        dx, dy = x - origin[..., 0], y - origin[..., 1]
        phi = phase + wrap_to_pi(np.arctan2(dy, dx) - phase)
        circular = kind == CIRCULAR
        s = np.where(circular, turn * (phi - phase) * radius, dx * axes[..., 0] + dy * axes[..., 1])
        lat = np.where(circular, turn * (radius - np.hypot(dx, dy)), dx * axes[..., 2] + dy * axes[..., 3])
        return s, lat

    def _all_coordinates(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s, lat, _ = self.locate(x, y, np.zeros(np.shape(x)))
        return s, lat

    def locate(self, x: np.ndarray, y: np.ndarray, heading: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Points' ``local_coordinates`` on every lane (``(..., L)`` each) and their closest lanes by position and
        ``heading`` (``get_closest_lane_index``): one compiled pass (``kernels.coordinates``)."""
        shape = np.shape(x)
        flat = [np.ascontiguousarray(np.ravel(v), dtype=float) for v in (x, y, heading)]
        s, lat, closest = kernels.coordinates(*flat, self.kind, self.origin, self.axes, self.radius,
                                              self.start_phase, self.turn, self.length, self.heading)
        return s.reshape(shape + (self.count,)), lat.reshape(shape + (self.count,)), closest.reshape(shape)

    def heading_at(self, lanes: np.ndarray, s: np.ndarray) -> np.ndarray:
        circular = self.kind[lanes] == CIRCULAR
        turn = self.turn[lanes]
        psi = turn * s / self.radius[lanes] + self.start_phase[lanes] + np.pi / 2 * turn
        return np.where(circular, psi, self.heading[lanes])

    def headings_all(self, s: np.ndarray) -> np.ndarray:
        """``heading_at`` on every lane, ``s`` shaped ``(..., L)``."""
        psi = self.turn * s / self.radius + self.start_phase + np.pi / 2 * self.turn
        return np.where(self.kind == CIRCULAR, psi, self.heading)

    def position(self, lanes: np.ndarray, s: np.ndarray, lateral: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        circular = self.kind[lanes] == CIRCULAR
        turn, radius = self.turn[lanes], self.radius[lanes]
        phi = turn * s / radius + self.start_phase[lanes]
        r = radius - lateral * turn
        ox, oy = self.origin[lanes, 0], self.origin[lanes, 1]
        ax = self.axes[lanes]
        x = np.where(circular, ox + r * np.cos(phi), ox + s * ax[..., 0] + lateral * ax[..., 2])
        y = np.where(circular, oy + r * np.sin(phi), oy + s * ax[..., 1] + lateral * ax[..., 3])
        return x, y


def _lanes() -> list[tuple[str, str, dict]]:
    """highway-env's ``_make_road``, in its own order of ``add_lane`` calls."""
    w = LANE_WIDTH
    right_r = w + 5
    left_r = right_r + w
    outer = right_r + w / 2
    access = APPROACH_LENGTH
    out = []
    for corner in range(4):
        angle = np.radians(90 * corner)
        priority = 3 if corner % 2 else 1
        rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
        start, end = rot @ np.array([w / 2, access + outer]), rot @ np.array([w / 2, outer])
        out.append((f"o{corner}", f"ir{corner}", {"kind": STRAIGHT, "start": start, "end": end, "priority": priority}))
        out.append((f"ir{corner}", f"il{(corner - 1) % 4}", {
            "kind": CIRCULAR, "center": rot @ np.array([outer, outer]), "radius": right_r, "start_phase": angle + np.radians(180),
            "end_phase": angle + np.radians(270), "clockwise": True, "priority": priority}))
        out.append((f"ir{corner}", f"il{(corner + 1) % 4}", {
            "kind": CIRCULAR, "center": rot @ np.array([-left_r + w / 2, left_r - w / 2]), "radius": left_r,
            "start_phase": angle + np.radians(0), "end_phase": angle + np.radians(-90), "clockwise": False,
            "priority": priority - 1}))
        start, end = rot @ np.array([w / 2, outer]), rot @ np.array([w / 2, -outer])
        out.append((f"ir{corner}", f"il{(corner + 2) % 4}", {"kind": STRAIGHT, "start": start, "end": end,
                                                                "priority": priority}))
        start = rot @ np.flip([w / 2, access + outer], axis=0)
        end = rot @ np.flip([w / 2, outer], axis=0)
        out.append((f"il{(corner - 1) % 4}", f"o{(corner - 1) % 4}", {"kind": STRAIGHT, "start": end, "end": start,
                                                                         "priority": priority}))
    return out


def build_road() -> Road:
    graph: dict[str, dict[str, dict]] = {}
    for _from, _to, spec in _lanes():
        graph.setdefault(_from, {})[_to] = spec
    names = [(f, t, 0) for f, to in graph.items() for t in to]
    specs = [graph[f][t] for f, t, _ in names]
    n = len(names)
    kind = np.array([s["kind"] for s in specs])
    origin, axes = np.zeros((n, 2)), np.zeros((n, 4))
    radius, phase, turn = np.ones(n), np.zeros(n), np.ones(n)
    length, heading = np.zeros(n), np.zeros(n)
    for i, s in enumerate(specs):
        if s["kind"] == STRAIGHT:
            start, end = np.asarray(s["start"], float), np.asarray(s["end"], float)
            length[i] = np.linalg.norm(end - start)
            direction = (end - start) / length[i]
            origin[i], axes[i] = start, [*direction, -direction[1], direction[0]]
            heading[i] = np.arctan2(end[1] - start[1], end[0] - start[0])
        else:
            origin[i], radius[i], phase[i] = s["center"], s["radius"], s["start_phase"]
            turn[i] = 1 if s["clockwise"] else -1
            length[i] = s["radius"] * (s["end_phase"] - s["start_phase"]) * turn[i]
    index = {name[:2]: i for i, name in enumerate(names)}
    # Road.neighbour_vehicles with connected lanes: the lane, then graph[to]'s lanes, then the lanes into ``from``
    search_rows, offset_rows = [], []
    for i, (f, t, _) in enumerate(names):
        row, off = [i], [0.0]
        for nxt in graph.get(t, {}):
            row.append(index[(t, nxt)])
            off.append(length[i])
        for g, to in graph.items():
            if f in to:
                row.append(index[(g, f)])
                off.append(-length[index[(g, f)]])
        search_rows.append(row)
        offset_rows.append(off)
    k = max(len(r) for r in search_rows)
    search = np.full((n, k), -1)
    search_offset = np.zeros((n, k))
    for i, (row, off) in enumerate(zip(search_rows, offset_rows)):
        search[i, :len(row)], search_offset[i, :len(off)] = row, off
    routes = np.full((4, 4, 3), -1)
    for a in range(4):
        for b in range(4):
            if a != b:
                routes[a, b] = [index[(f"o{a}", f"ir{a}")], index[(f"ir{a}", f"il{b}")], index[(f"il{b}", f"o{b}")]]
    return Road(
        names=tuple(names), kind=kind, origin=origin, axes=axes, radius=radius, start_phase=phase, turn=turn,
        length=length, heading=heading, priority=np.array([s["priority"] for s in specs]),
        speed_limit=np.full(n, SPEED_LIMIT), search=search, search_offset=search_offset,
        from_junction=np.array([f.startswith("ir") for f, _, _ in names]),
        exit_lane=np.array([f.startswith("il") and t.startswith("o") for f, t, _ in names]), routes=routes,
        straight=np.flatnonzero(kind == STRAIGHT), circular=np.flatnonzero(kind == CIRCULAR),
    )


ROAD = build_road()
