"""A simulator rebuilt from what the ego observes, for a planner that cannot read the real one.

``imagine(obs, seed, template)`` puts the ego and every car of the observation matrix on a
copy of an empty intersection (``template``: the task's env after a reset, its traffic
removed), each at its observed position, heading and speed, on the lane that fits it
best. What the ego cannot observe is drawn from ``seed``: the destination of every car
still on its approach lane, every car's driving style (as the env draws them) and the
stream that spawns new cars. A car in the junction or on its exit keeps the exit its lane
leads to. The ego's lane comes from its task's route, which it knows.

What the rebuilt scene lacks against the real one: the cars beyond the observation's
``vehicles_count - 1`` nearest, and the turn a car has already started to take in the
last metres of its approach lane (the real env has made the junction lane its target).
Other ways to draw what it cannot see plug in as ``draw`` (each car's hidden parts) and
``extend`` (cars added to the scene); those tried are in ``mtd_ros.research``.

Everything here is a function of the observation, the static map and the seed, so a
decision node can run it.
"""

from __future__ import annotations

import copy
from typing import Any, Callable

import numpy as np

from mtd_ros.core.scenario import FEATURES, ScenarioConfig
from mtd_ros.sim.simulation import EpisodeSpec, Simulation
from mtd_ros.wire.messages import Observation

_F = {name: FEATURES.index(name) for name in FEATURES}


def empty_template(task: str, config: ScenarioConfig) -> Any:
    """``task``'s env after a reset, its traffic removed: what ``imagine`` copies."""
    from mtd_ros.sim.env import make_env

    env = make_env(task, config)
    env.reset(seed=0)
    env.road.vehicles = []
    env.controlled_vehicles = []
    return env


Draw = Callable[[Any, int, bool, np.random.Generator], None]
"""draws a placed car's hidden parts: ``(car, its row in the observation, whether it is on its approach lane, the
scene's random stream)``"""
Extend = Callable[[Observation, Any, np.random.Generator], None]
"""adds to a rebuilt scene: ``(the observation, the env, the scene's random stream)``, after every observed car"""


def draw_prior(car: Any, row: int, approaching: bool, rng: np.random.Generator) -> None:
    """As the env draws them: a turn for a car on its approach lane (``draw_turn``), a style for every car."""
    if approaching:
        draw_turn(car, rng)
    car.randomize_behavior()


def imagine(obs: Observation, seed: Any, template: Any, config: ScenarioConfig, draw: Draw = draw_prior,
            extend: Extend | None = None) -> Simulation:
    """The scene of ``obs`` on a copy of ``template`` (``empty_template(obs.task, config)``), its hidden parts drawn
    from ``seed`` (anything ``numpy.random.default_rng`` takes) by ``draw``, one car at a time in the
    observation's order; ``extend``, if given, then adds to it from the same stream."""
    from mtd_ros.core.tasks import DESTINATIONS
    from mtd_ros.sim.env import EgoVehicle, HumanVehicle, ego_route

    if obs.matrix.ndim != 2 or obs.matrix.shape[1] != len(FEATURES) or not obs.matrix[0, _F["presence"]]:
        raise ValueError(f"imagine: needs a (vehicles, {len(FEATURES)}) observation whose first row is the ego, "
                         f"got shape {obs.matrix.shape}")
    env = copy.deepcopy(template)
    rng = np.random.default_rng(seed)
    reseed(env, rng)
    road = env.road
    road.vehicles = []
    position, heading, speed = _state(obs.matrix[0])
    ego = EgoVehicle(road, position, heading=heading, speed=speed)
    ego.max_speed = config.max_speed
    lanes = ego_route(obs.task).lanes
    fit = [road.network.get_lane(index).distance_with_heading(position, heading) for index in lanes]
    ego.lane_index = ego.target_lane_index = lanes[int(np.argmin(fit))]
    ego.lane = road.network.get_lane(ego.lane_index)
    ego.plan_route_to(DESTINATIONS[obs.task])
    road.vehicles.append(ego)
    env.controlled_vehicles = [ego]
    for i, row in enumerate(obs.matrix[1:], 1):
        if row[_F["presence"]] < 0.5:
            continue
        position, heading, speed = _state(row)
        car = HumanVehicle(road, position, heading=heading, speed=speed)
        hidden = approaching(car.lane_index)  # on its approach lane: its turn is not seen
        if not hidden:
            car.plan_route_to(kept_exit(car.lane_index))
        draw(car, i, hidden, rng)
        road.vehicles.append(car)
    if extend is not None:
        extend(obs, env, rng)
    env.time = float(obs.stamp)
    return Simulation.around(env, EpisodeSpec(obs.episode, obs.task, obs.seed), obs.step, config)


def reseed(env: Any, rng: np.random.Generator) -> None:
    """The env's and its road's random streams (the spawns, the drivers' styles) drawn again from ``rng``."""
    spawns, drivers = stream_seeds(rng)
    env.np_random = np.random.default_rng(spawns)
    env.road.np_random = np.random.default_rng(drivers)


def stream_seeds(rng: np.random.Generator) -> tuple[int, int]:
    """What ``reseed`` draws from ``rng``: the seed of the stream that spawns new cars, then of the drivers' (their
    styles)."""
    return int(rng.integers(2 ** 63)), int(rng.integers(2 ** 63))


def draw_turn(car: Any, rng: np.random.Generator) -> None:
    """A new destination for a car on its approach lane ``o{k} -> ir{k}``: any of the other three arms."""
    car.plan_route_to("o" + str(draw_exit(int(car.lane_index[0][1:]), rng)))


def draw_exit(origin: int, rng: np.random.Generator) -> int:
    """The exit of a car that entered from arm ``origin``: any of the other three arms, uniformly."""
    return int(rng.choice([d for d in range(4) if d != origin]))


def approaching(lane_index: tuple) -> bool:
    """Whether a car on ``lane_index`` is on its approach lane ``o{k} -> ir{k}``, where its turn is not seen."""
    return str(lane_index[0]).startswith("o")


def kept_exit(lane_index: tuple) -> str:
    """The exit a car in the junction (``ir{k} -> il{d}``) or on its exit lane (``il{d} -> o{d}``) keeps: ``o{d}``."""
    end = str(lane_index[1])
    return "o" + end[2:] if end.startswith("il") else end


def _state(row: np.ndarray) -> tuple[np.ndarray, float, float]:
    position = np.array([row[_F["x"]], row[_F["y"]]], dtype=float)
    return position, float(row[_F["heading"]]), float(np.hypot(row[_F["vx"]], row[_F["vy"]]))


__all__ = ["Draw", "Extend", "approaching", "draw_exit", "draw_prior", "draw_turn", "empty_template", "imagine",
           "kept_exit", "reseed", "stream_seeds"]
