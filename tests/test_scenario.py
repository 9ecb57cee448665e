"""The scenario's promises, checked on fixed seeds of the default scenario.

A crash must be the ego's doing: an ego that brakes from its first step stops
before the stop line (the spawn leaves room to stop at 1 m/s^2), and a
human-driven car never runs into it while it waits there for the whole episode.
"""

import numpy as np
import pytest

from mtd_ros.core.tasks import TASKS
from mtd_ros.sim.env import ScenarioConfig, Vehicle, ego_route, make_env

WAIT_SEEDS = range(5)


@pytest.mark.slow
def test_braking_from_step_0_stops_before_the_line_and_is_never_hit():
    env = make_env("left")
    stop_line = ego_route("left").stop_line
    for seed in WAIT_SEEDS:
        env.reset(seed=seed)
        done, info = False, {}
        while not done:
            _, _, terminated, truncated, info = env.step(0)
            done = terminated or truncated
        ego = env.vehicle
        front = ego.lane.local_coordinates(ego.position)[0] + Vehicle.LENGTH / 2
        assert ego.lane_index[:2] == ("o0", "ir0") and front < stop_line, f"seed {seed}: ego past the line"
        assert ego.speed == 0.0
        assert info["outcome"] == "timeout", f"seed {seed}: a waiting ego was hit"


def test_the_ego_lane_ahead_is_clear_at_spawn():
    env = make_env("straight")
    for seed in range(20):
        env.reset(seed=seed)
        ego = env.vehicle
        s_ego = ego.lane.local_coordinates(ego.position)[0]
        for v in env.road.vehicles:
            if v is not ego and v.lane_index[:2] == ("o0", "ir0"):
                assert v.lane.local_coordinates(v.position)[0] < s_ego - 15


@pytest.mark.parametrize("task", TASKS)
def test_route_geometry_matches_the_road(task):
    route = ego_route(task)
    assert route.stop_line == pytest.approx(100.0)
    assert np.all(np.diff(route.s) > 0)
    steps = np.linalg.norm(np.diff(route.xy, axis=0), axis=1)
    assert steps.max() < 0.5, "the sampled route is continuous"


def test_human_jam_gap_is_bumper_to_bumper_positive():
    from mtd_ros.core.scenario import STYLES

    assert all(style["DISTANCE_WANTED"] > Vehicle.LENGTH for style in STYLES.values())


def test_the_light_scenario_module_agrees_with_highway_env():
    from mtd_ros.core.scenario import VEHICLE_LENGTH

    assert VEHICLE_LENGTH == Vehicle.LENGTH


def test_defaults_are_the_documented_ones():
    s = ScenarioConfig()
    assert s.clear_ego_lane
    assert 0 < s.initial_speed ** 2 / 2 + Vehicle.LENGTH < s.spawn_distance, "room to stop at 1 m/s^2"


def test_a_car_standing_in_the_junction_is_towed_away():
    from mtd_ros.sim.env import HumanVehicle

    env = make_env("right", ScenarioConfig(spawn_probability=0.0, initial_vehicles=0))
    env.reset(seed=0)
    car = HumanVehicle.make_on_lane(env.road, ("ir1", "il3", 0), longitudinal=5.0, speed=0.0)
    car.plan_route_to("o3")
    car.target_speed = 0.0
    env.road.vehicles.append(car)
    info = {}
    for _ in range(int(env.scenario.junction_stop_limit) + 2):
        *_, info = env.step(0)
        car.target_speed = 0.0  # keep it stuck, as a gridlocked car is
    assert car not in env.road.vehicles
    assert info["background_gridlocks"] == 1


def test_a_deep_copy_evolves_exactly_like_the_original():
    """The oracle plans on copies: a copy must replay the original, random state included."""
    import copy

    env = make_env("left")
    env.reset(seed=4)
    for _ in range(3):
        env.step(1)
    twin = copy.deepcopy(env)
    for action in (2, 2, 0, 1, 2, 2):
        a, ra, *_ = env.step(action)
        b, rb, *_ = twin.step(action)
        np.testing.assert_array_equal(a, b)
        assert ra == rb


def test_a_deep_copy_shares_the_road_network_and_leaves_the_original_alone():
    """The network is never edited once built, so copies share it (and the lane index keyed by lane identity
    keeps working in them); the vehicles are the copy's own."""
    import copy

    env = make_env("straight")
    env.reset(seed=7)
    twin = copy.deepcopy(env)
    road, twin_road = env.unwrapped.road, twin.unwrapped.road
    assert twin_road is not road and twin_road.network is road.network
    assert all(a is not b and a.lane is b.lane for a, b in zip(road.vehicles, twin_road.vehicles))
    assert all(road.network.lane_numbers.get(id(v.lane)) is not None for v in twin_road.vehicles)
    before = [v.position.copy() for v in road.vehicles]
    for _ in range(3):
        twin.step(2)
    assert all(np.array_equal(p, v.position) for p, v in zip(before, road.vehicles))
    env.reset(seed=8)
    assert env.unwrapped.road.network is not twin_road.network


def test_scenario_overrides_parse_booleans():
    from mtd_ros.cli import scenario_from_args

    assert scenario_from_args(["clear_ego_lane=False"]).clear_ego_lane is False
    assert scenario_from_args(["clear_ego_lane=true"]).clear_ego_lane is True
