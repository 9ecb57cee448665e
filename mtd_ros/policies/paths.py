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

    def locate(self, position: np.ndarray, heading: float) -> tuple[tuple[str, str, int], float]:
        """The lane that best fits a car's position and heading, and the car's distance along it."""
        costs = [lane.distance_with_heading(position, heading) for _, lane in self.lanes]
        index, lane = self.lanes[int(np.argmin(costs))]
        return index, float(lane.local_coordinates(position)[0])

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


_MAP: LaneMap | None = None


def lane_map() -> LaneMap:
    """The intersection's ``LaneMap`` (built once per process)."""
    global _MAP
    if _MAP is None:
        _MAP = LaneMap()
    return _MAP
