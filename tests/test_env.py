import numpy as np
import pytest

from mtd_ros.core.tasks import DESTINATIONS, TASKS
from mtd_ros.sim.env import FEATURES, ScenarioConfig, make_env

TURN = {"left": -90.0, "straight": 0.0, "right": 90.0}


def _drive(env, action, seed):
    env.reset(seed=seed)
    heading0 = env.vehicle.heading
    info = {}
    done = False
    while not done:
        _, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
    turn = np.degrees((env.vehicle.heading - heading0 + np.pi) % (2 * np.pi) - np.pi)
    return info["outcome"], turn, env.vehicle.lane_index


@pytest.mark.parametrize("task", TASKS)
def test_each_task_ends_on_its_own_exit_with_its_turn(task):
    # highway-env's frame has y pointing down the screen, so a left turn is -90 degrees there.
    env = make_env(task, ScenarioConfig(spawn_probability=0.0, initial_vehicles=0))
    outcome, turn, lane = _drive(env, 2, seed=1)
    assert outcome == "arrived"
    assert lane[1] == DESTINATIONS[task]
    assert turn == pytest.approx(TURN[task], abs=5.0)


def test_arrival_at_another_exit_does_not_count():
    env = make_env("left", ScenarioConfig(spawn_probability=0.0, initial_vehicles=0))
    env.reset(seed=0)
    env.vehicle.plan_route_to("o2")  # send the ego straight on while its task is left
    for _ in range(12):
        env.step(2)
        lane = env.vehicle.lane
        if env.vehicle.lane_index[:2] == ("il2", "o2") and lane.local_coordinates(env.vehicle.position)[0] > 30:
            break
    assert env.vehicle.lane_index[:2] == ("il2", "o2")
    assert not env.arrived() and env.outcome() is None


def test_a_stopped_ego_times_out():
    env = make_env("straight", ScenarioConfig(duration=15.0))
    outcome, _, lane = _drive(env, 0, seed=3)
    assert outcome == "timeout"
    assert env.vehicle.speed == 0.0
    assert lane[:2] == ("o0", "ir0"), "braking from the start stops before the stop line"


def test_a_forced_crash_is_crashed():
    from highway_env.vehicle.objects import Obstacle

    env = make_env("right", ScenarioConfig(spawn_probability=0.0, initial_vehicles=0))
    env.reset(seed=0)
    lane = env.road.network.get_lane(("o0", "ir0", 0))
    s = lane.local_coordinates(env.vehicle.position)[0] + 15.0
    env.road.objects.append(Obstacle(env.road, lane.position(s, 0), lane.heading_at(s)))
    done, info, rewards = False, {}, []
    while not done:
        _, reward, terminated, truncated, info = env.step(2)
        rewards.append(reward)
        done = terminated or truncated
    assert info["outcome"] == "crashed"
    assert info["reward_components"]["collision"] == env.scenario.collision_penalty


def test_actions_hold_their_acceleration_for_the_whole_period():
    env = make_env("left", ScenarioConfig(spawn_probability=0.0, initial_vehicles=0, initial_speed=5.0))
    env.reset(seed=0)
    speeds = [env.vehicle.speed]
    for action in (2, 2, 1, 0):
        env.step(action)
        speeds.append(env.vehicle.speed)
    assert np.diff(speeds) == pytest.approx([1.0, 1.0, 0.0, -1.0], abs=1e-6)


def test_reward_is_the_papers_sum_with_weights():
    cfg = ScenarioConfig(spawn_probability=0.0, initial_vehicles=0, w_e=2.0, w_a=0.5)
    env = make_env("right", cfg)
    env.reset(seed=0)
    done, total, info = False, 0.0, {}
    while not done:
        _, reward, terminated, truncated, info = env.step(2)
        parts = info["reward_components"]
        assert reward == pytest.approx(sum(parts.values()))
        assert 0.0 <= parts["efficiency"] <= 2.0 * cfg.efficiency_reward
        total += reward
        done = terminated or truncated
    assert info["outcome"] == "arrived"
    assert info["reward_components"]["arrival"] == pytest.approx(0.5 * cfg.arrival_reward)
    assert info["reward_components"]["efficiency"] > 0, "arrival adds to the speed term instead of replacing it"


def test_observation_is_physical_with_names():
    env = make_env("left")
    obs, _ = env.reset(seed=5)
    assert obs.shape == (env.scenario.vehicles_count, len(FEATURES))
    assert obs[0, FEATURES.index("presence")] == 1.0
    speed = np.hypot(obs[0, FEATURES.index("vx")], obs[0, FEATURES.index("vy")])
    assert speed == pytest.approx(env.scenario.initial_speed)
    assert np.all(np.isfinite(obs))


def test_same_task_and_seed_give_the_same_episode():
    a, b = make_env("left"), make_env("left")
    for env in (a, b):
        env.reset(seed=11)
    for _ in range(8):
        oa, ra, *_ = a.step(1)
        ob, rb, *_ = b.step(1)
        np.testing.assert_array_equal(oa, ob)
        assert ra == rb


def test_bad_scenario_parameters_fail_fast():
    with pytest.raises(ValueError, match="spawn_distance"):
        ScenarioConfig(spawn_distance=150.0)
    with pytest.raises(ValueError, match="unknown scenario parameter"):
        ScenarioConfig().replace(densiti=0.3)


def test_a_style_can_be_drawn_among_those_that_reach_a_seen_speed():
    from mtd_ros.sim.env import HumanVehicle

    env = make_env("left", ScenarioConfig())
    env.reset(seed=3)
    car = next(v for v in env.unwrapped.road.vehicles if isinstance(v, HumanVehicle))
    road = env.unwrapped.road

    def draws(reaching, n=60):
        road.np_random = np.random.default_rng(0)
        out = []
        for _ in range(n):
            car.randomize_behavior(reaching)
            out.append(car.style)
        return out

    anything = draws(None)
    assert set(anything) == {"aggressive", "normal", "defensive"}
    assert draws(0.0) == anything  # every style reaches a standstill: the env's own draw
    assert set(draws(9.5)) == {"aggressive", "normal"}  # a defensive driver's target is 8.5 m/s
    assert set(draws(12.0)) == set(anything)  # no style reaches it: the draw is left as it is
