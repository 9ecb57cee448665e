"""Cars drawn where a full observation cannot vouch for the road (tried, not shipped: ``imagined_variants:unseen=D``;
docs/research/imagined_variants.md). Measured against the truth, they did not bring the futures closer."""

from __future__ import annotations

from typing import Any

import numpy as np

from mtd_ros.planning.imagine import draw_turn

UNSEEN_DENSITY = 0.013
"""[cars/m] how many cars the approach lanes of the other three arms hold, 5 to 80 m from their start, in the
scenario's traffic (0.97 an arm on 12 left turns of the rule, seeds 900-911, ``docs/approach_density.py``:
docs/scenario.md, "Cars where the observation cannot vouch for the road"); ``imagine(..., unseen=UNSEEN_DENSITY)``"""
UNSEEN_SPEED = (8.45, 1.10)
"""[m/s] the mean and spread of those cars' speeds, measured with it"""
SPAWN_GAP = 15.0
"""[m] highway-env spawns no car this close to another (``IntersectionEnv._spawn_vehicle``)"""


def add_unseen(road: Any, ego: Any, observed: list[Any], density: float, rng: np.random.Generator) -> list[Any]:
    """Cars drawn where a full observation cannot vouch that there are none, added to ``road``.

    highway-env observes the ego's nearest cars by distance *along the ego's lane*
    (``Road.close_objects_to``), so a full observation says only that no car lies nearer, by that measure, than
    its farthest one. On the approach lanes of the other three arms, a stretch farther than that may hold
    cars: they are drawn there uniformly at ``density`` [cars/m] (the scenario's traffic), none within
    ``SPAWN_GAP`` of another car, each at a speed drawn from ``UNSEEN_SPEED``, with a drawn turn and style.
    Returns the cars added."""
    from mtd_ros.sim.env import HumanVehicle

    def along(position: np.ndarray) -> float:
        return abs(ego.lane.local_coordinates(position)[0] - ego.lane.local_coordinates(ego.position)[0])

    vouched = max(along(car.position) for car in observed)
    added = []
    for k in (1, 2, 3):  # the ego's own arm, 0, lies behind it
        index = (f"o{k}", f"ir{k}", 0)
        lane = road.network.get_lane(index)
        for s in np.sort(rng.uniform(0.0, lane.length, rng.poisson(density * lane.length))):
            position = lane.position(s, 0.0)
            if along(position) <= vouched or any(np.linalg.norm(v.position - position) < SPAWN_GAP
                                                 for v in road.vehicles):
                continue
            speed = float(np.clip(rng.normal(*UNSEEN_SPEED), 0.0, lane.speed_limit))
            car = HumanVehicle.make_on_lane(road, index, longitudinal=float(s), speed=speed)
            draw_turn(car, rng)
            car.randomize_behavior()
            road.vehicles.append(car)
            added.append(car)
    return added
