"""What a picture of one recorded step is made of: the intersection's lanes and the vehicles.

Shared by the top-down renderer (``mtd_ros.views.render``) and the Foxglove scene
(``mtd_ros.views.foxglove``), so both draw the same map and the same boxes. The lanes
come from highway-env's road network (built once, no simulation is run); the
vehicles come only from a recorded observation document.

Coordinates are highway-env's: metres, x to the east, y to the *south* (screen
convention, y grows downward), heading measured from +x towards +y. A top-down
drawing therefore inverts its y axis, and a right-handed 3D scene mirrors y.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

VEHICLE_LENGTH = 5.0
VEHICLE_WIDTH = 2.0
STRIPED, CONTINUOUS = 1, 2
"""highway-env's ``LineType`` values (NONE = 0, CONTINUOUS_LINE = 3 is drawn as continuous)"""


@dataclass(frozen=True)
class Lane:
    """One lane of the network: its centre line and its two borders, each a polyline (N x 2)."""

    key: tuple[str, str, int]
    centre: np.ndarray
    borders: tuple[np.ndarray, np.ndarray]
    """left (lateral -width/2) and right (+width/2) border"""
    line_types: tuple[int, int]
    width: float


@lru_cache(maxsize=4)
def lanes(spacing: float = 1.0) -> tuple[Lane, ...]:
    """Every lane of the intersection, sampled every ``spacing`` m on curves (straight lanes: 2 points)."""
    from highway_env.road.lane import StraightLane

    from mtd_ros.sim.env import ScenarioConfig, make_env

    env = make_env("left", ScenarioConfig(spawn_probability=0.0, initial_vehicles=0))
    env.reset(seed=0)
    out = []
    for start, ends in env.road.network.graph.items():
        for end, lane_list in ends.items():
            for i, lane in enumerate(lane_list):
                n = 2 if isinstance(lane, StraightLane) else max(2, int(math.ceil(lane.length / spacing)) + 1)
                s = np.linspace(0.0, lane.length, n)
                w = float(lane.width_at(0.0))

                def line(lateral: float) -> np.ndarray:
                    return np.array([lane.position(x, lateral) for x in s])

                out.append(Lane((start, end, i), line(0.0), (line(-w / 2), line(w / 2)),
                                (int(lane.line_types[0]), int(lane.line_types[1])), w))
    env.close()
    return tuple(out)


@dataclass(frozen=True)
class Vehicle:
    """One present vehicle of an observation (row 0 is the ego)."""

    row: int
    x: float
    y: float
    heading: float
    vx: float = 0.0
    vy: float = 0.0

    @property
    def ego(self) -> bool:
        return self.row == 0

    @property
    def speed(self) -> float:
        return math.hypot(self.vx, self.vy)

    def corners(self, length: float = VEHICLE_LENGTH, width: float = VEHICLE_WIDTH) -> np.ndarray:
        """The box's four corners (4 x 2), in order around it, front corners first."""
        c, s = math.cos(self.heading), math.sin(self.heading)
        half = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]]) * [length / 2, width / 2]
        return np.array([self.x, self.y]) + half @ np.array([[c, s], [-s, c]])


def vehicles(doc: dict) -> list[Vehicle]:
    """The present vehicles of an observation document (``features`` + ``matrix``).

    Tolerant of other feature sets: without ``presence`` every row is present,
    without ``heading`` it comes from ``cos_h`` / ``sin_h`` or the velocity.
    """
    features = list(doc["features"])
    col = {name: i for i, name in enumerate(features)}
    if "x" not in col or "y" not in col:
        raise ValueError(f"the observation has no x / y features (it has {', '.join(features)})")
    out = []
    for row, values in enumerate(doc["matrix"]):
        def get(name: str, default: float = 0.0) -> float:
            return float(values[col[name]]) if name in col else default

        if "presence" in col and get("presence") <= 0.5:
            continue
        vx, vy = get("vx"), get("vy")
        if "heading" in col:
            heading = get("heading")
        elif "cos_h" in col and "sin_h" in col:
            heading = math.atan2(get("sin_h"), get("cos_h"))
        else:
            heading = math.atan2(vy, vx)
        out.append(Vehicle(row, get("x"), get("y"), heading, vx, vy))
    return out


def ego_speed(doc: dict) -> float | None:
    """The ego's speed [m/s], or None when the ego row is absent."""
    found = [v for v in vehicles(doc) if v.ego]
    return found[0].speed if found else None
