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
Two options model what it cannot see in other ways: ``unseen`` draws cars where a full
observation cannot vouch for the road, ``stratum`` spreads each approaching car's turns evenly
over a step's futures. Measured against the truth, neither brought the futures closer
(docs/scenario.md).

Everything here is a function of the observation, the static map and the seed, so a
decision node can run it.
"""

from __future__ import annotations

import copy
from typing import Any, Iterator

import numpy as np

from mtd_ros.core.scenario import FEATURES, STYLES, ScenarioConfig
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


STYLE_SLACK = 0.1
"""[m/s] a car seen this much faster than a style's target speed is not of that style (``fit_styles``)"""

UNSEEN_DENSITY = 0.013
"""[cars/m] how many cars the approach lanes of the other three arms hold, 5 to 80 m from their start, in the
scenario's traffic (0.97 an arm on 12 left turns of the rule, seeds 900-911, ``docs/approach_density.py``:
docs/scenario.md, "Cars where the observation cannot vouch for the road"); ``imagine(..., unseen=UNSEEN_DENSITY)``"""
UNSEEN_SPEED = (8.45, 1.10)
"""[m/s] the mean and spread of those cars' speeds, measured with it"""
SPAWN_GAP = 15.0
"""[m] highway-env spawns no car this close to another (``IntersectionEnv._spawn_vehicle``)"""


def imagine(obs: Observation, seed: Any, template: Any, config: ScenarioConfig, fit_styles: bool = False,
            unseen: float = 0.0, stratum: tuple[int, Any] | None = None,
            beliefs: np.ndarray | None = None) -> Simulation:
    """The scene of ``obs`` on a copy of ``template`` (``empty_template(obs.task, config)``), its hidden parts drawn
    from ``seed`` (anything ``numpy.random.default_rng`` takes). ``fit_styles``: each car's style is drawn among
    those whose target speed its seen speed does not exceed (``HumanVehicle.randomize_behavior``). ``unseen``
    [cars/m]: where the observation is full, cars drawn at that density where it cannot vouch for the road
    (``add_unseen``); 0: none. ``stratum``, ``(index, shared)``: the turns are stratified over the step's futures
    instead of drawn independently (``stratified_turns``): ``index`` is this future's among them, ``shared`` a seed
    they all share. ``beliefs`` (rows, styles, turns): each row's car takes its style, and on its approach lane its
    turn, drawn from its row (``draw_believed``; ``mtd_ros.planning.intentions``) instead of the prior; rows past its end
    (a memory's cars) draw as without it."""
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
    turns = None if stratum is None else stratified_turns(*stratum)
    for i, row in enumerate(obs.matrix[1:], 1):
        if row[_F["presence"]] < 0.5:
            continue
        position, heading, speed = _state(row)
        car = HumanVehicle(road, position, heading=heading, speed=speed)
        start, end = car.lane_index[:2]
        approaching = start.startswith("o")  # on its approach lane: its turn is not seen
        if not approaching:
            car.plan_route_to("o" + end[2:] if end.startswith("il") else end)
        if beliefs is not None and i < len(beliefs):
            draw_believed(car, beliefs[i], rng, approaching)
        else:
            if approaching:
                if turns is None:
                    draw_turn(car, rng)
                else:
                    car.plan_route_to("o" + str(next(turns)[int(start[1:])]))
            car.randomize_behavior(speed - STYLE_SLACK if fit_styles else None)
        road.vehicles.append(car)
    if unseen > 0 and obs.matrix[:config.vehicles_count, _F["presence"]].min() > 0.5:
        add_unseen(road, ego, road.vehicles[1:config.vehicles_count], unseen, rng)
    env.time = float(obs.stamp)
    return Simulation.around(env, EpisodeSpec(obs.episode, obs.task, obs.seed), obs.step, config)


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


def reseed(env: Any, rng: np.random.Generator) -> None:
    """The env's and its road's random streams (the spawns, the drivers' styles) drawn again from ``rng``."""
    env.np_random = np.random.default_rng(rng.integers(2 ** 63))
    env.road.np_random = np.random.default_rng(rng.integers(2 ** 63))


def stratified_turns(index: int, shared: Any) -> Iterator[dict[int, int]]:
    """Each approaching car's turn in future ``index`` of a step whose futures share the seed ``shared``: the
    ``n``-th car of every future gets an order of its three turns drawn from ``shared``, and future ``index`` takes
    the turn at ``index % 3`` of it (a map from the car's origin arm to a destination arm). Over 3 futures each
    car takes each of its turns once, over 6 twice: a proposal that crashes for one turn of one car crashes in
    a third of them, not in a binomial count around it (independent draws: 6 futures hold that turn no more than
    once with chance 0.35)."""
    rng = np.random.default_rng(shared)
    while True:
        order = rng.permutation(3)
        yield {origin: [d for d in range(4) if d != origin][order[index % 3]] for origin in range(4)}


def draw_believed(car: Any, belief: np.ndarray, rng: np.random.Generator, approaching: bool) -> None:
    """``car``'s style, and where it is ``approaching`` (on its approach lane ``o{k} -> ir{k}``) its turn, drawn from
    ``belief`` (styles x turns, the turn ``t`` leading to arm ``k + 1 + t``): else its style from the styles'
    marginal."""
    p = np.asarray(belief, dtype=float)
    if approaching:
        style, turn = divmod(int(rng.choice(p.size, p=p.ravel() / p.sum())), p.shape[1])
        car.plan_route_to("o" + str((int(car.lane_index[0][1:]) + 1 + turn) % 4))
    else:
        marginal = p.sum(axis=1)
        style = int(rng.choice(len(marginal), p=marginal / marginal.sum()))
    car.set_style(list(STYLES)[style])


def draw_turn(car: Any, rng: np.random.Generator) -> None:
    """A new destination for a car on its approach lane ``o{k} -> ir{k}``: any of the other three arms."""
    origin = int(car.lane_index[0][1:])
    car.plan_route_to("o" + str(rng.choice([d for d in range(4) if d != origin])))


def _state(row: np.ndarray) -> tuple[np.ndarray, float, float]:
    position = np.array([row[_F["x"]], row[_F["y"]]], dtype=float)
    return position, float(row[_F["heading"]]), float(np.hypot(row[_F["vx"]], row[_F["vy"]]))


__all__ = ["SPAWN_GAP", "STYLE_SLACK", "UNSEEN_DENSITY", "UNSEEN_SPEED", "add_unseen", "draw_believed", "draw_turn",
           "empty_template", "imagine", "reseed", "stratified_turns"]
