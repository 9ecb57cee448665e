"""The fast road classes must reproduce highway-env's stock ones bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
from highway_env.road.road import RoadNetwork

from mtd_ros.core.tasks import TASKS
from mtd_ros.sim.env import ScenarioConfig, make_env
from mtd_ros.sim.fast_road import FastRegulatedRoad, FastRoadNetwork, trace_episode


@pytest.fixture(scope="module")
def network() -> FastRoadNetwork:
    return make_env("left", ScenarioConfig()).road.network


def test_env_uses_fast_classes_unless_asked_not_to() -> None:
    assert isinstance(make_env("left", ScenarioConfig()).road, FastRegulatedRoad)
    stock = make_env("left", ScenarioConfig(), fast_road=False)
    assert not isinstance(stock.road, FastRegulatedRoad)
    assert not isinstance(stock.road.network, FastRoadNetwork)


def test_closest_lane_matches_stock_everywhere(network: FastRoadNetwork) -> None:
    rng = np.random.default_rng(0)
    positions = rng.uniform(-120, 120, size=(3000, 2))
    # also points exactly on lane ends and junction entries, where lanes tie
    ends = [lane.position(s, 0.0) for lane in network._lanes for s in (0.0, lane.length)]
    positions = np.vstack([positions, ends])
    headings = rng.uniform(-4, 4, size=len(positions))
    for position, heading in zip(positions, headings):
        for h in (heading, None):
            assert network.get_closest_lane_index(position, h) == RoadNetwork.get_closest_lane_index(network, position, h)


def test_may_be_on_lanes_never_misses(network: FastRoadNetwork) -> None:
    rng = np.random.default_rng(1)
    positions = rng.uniform(-120, 120, size=(2000, 2))
    may = network.may_be_on_lanes(positions, margin=1)
    for k, lane in enumerate(network._lanes):
        on = np.array([lane.on_lane(p, margin=1) for p in positions])
        assert not np.any(on & ~may[k]), f"lane {network._indexes[k]}"
    assert may.mean() < 0.2, "the pre-filter should rule most (lane, position) pairs out"


@pytest.mark.parametrize("task", TASKS)
def test_whole_episodes_match_stock(task: str) -> None:
    for seed in (3, 4):
        fast, n = trace_episode(make_env(task, ScenarioConfig()), seed, action_seed=seed)
        stock, _ = trace_episode(make_env(task, ScenarioConfig(), fast_road=False), seed, action_seed=seed)
        assert n > 1
        assert fast == stock, f"{task} seed {seed}: first difference at step {next(i for i, (a, b) in enumerate(zip(fast, stock)) if a != b)}"


def test_observation_with_an_obstacle_matches_stock() -> None:
    from highway_env.vehicle.objects import Obstacle

    observations = []
    for fast in (True, False):
        env = make_env("straight", ScenarioConfig(initial_vehicles=0, spawn_probability=0.0), fast_road=fast)
        env.reset(seed=0)
        lane = env.vehicle.lane
        s = lane.local_coordinates(env.vehicle.position)[0] + 15.0
        env.road.objects.append(Obstacle(env.road, lane.position(s, 0), lane.heading_at(s)))
        observations.append([env.step(2)[0] for _ in range(3)])
    for fast, stock in zip(*observations):
        assert np.isnan(stock).any()  # an obstacle has no heading: pandas leaves NaN there
        np.testing.assert_array_equal(fast, stock)
