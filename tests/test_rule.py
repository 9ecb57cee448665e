"""The rule baseline beats the naive policies where it matters most: left turns.

The predictor's design (along the lanes, merges, waiting cars) is checked on the one-car-at-a-time reference
(``tests/rule_reference.py``), which ``tests/test_rule_arrays.py`` holds the compiled predictor equal to."""

import numpy as np
import pytest
import rule_reference as ref

from mtd_ros.eval.evaluation import evaluate
from mtd_ros.policies import make_policy
from mtd_ros.sim.simulation import Simulation
from mtd_ros.wire.messages import Observation

SEEDS = 8


def _successes(policy: str) -> int:
    results = evaluate(policy, ["left"], episodes=SEEDS, seed=100, progress=False)
    return sum(r.outcome == "arrived" for r in results)


@pytest.mark.slow
def test_rule_beats_speed_up_slow_down_and_random_on_left_turns():
    rule = _successes("rule")
    assert rule > _successes("constant:action=2")
    assert rule > _successes("random")
    assert rule > 0  # always-slow-down never arrives: it stops before the line (tests/test_scenario.py)


def test_rule_sees_only_the_observation():
    sim = Simulation()
    obs = sim.start(0, "right", 3)
    rule = make_policy("rule")
    rule.reset("right", 3)
    assert isinstance(obs, Observation)
    assert rule.act(obs) in (0, 1, 2)


def test_the_rule_takes_speed_limit_frame_time_and_period_from_the_scenario():
    from mtd_ros.core.scenario import ScenarioConfig
    from mtd_ros.policies.base import PolicySpec
    from mtd_ros.policies.rule import ego_profile

    config = ScenarioConfig(max_speed=15.0, policy_frequency=3, initial_speed=8.0)
    rule = PolicySpec.parse("rule").build(Simulation(config))
    assert (rule.vmax, rule.period, rule.frame) == (15.0, 1 / 3, 1 / 15)
    default = make_policy("rule")
    assert (default.vmax, default.period) == (12.0, 1.0)
    _, s_fast = ego_profile(0.0, 11.0, 1.0, 1.0, 7.0, 0.1, rule.vmax, rule.period)
    _, s_slow = ego_profile(0.0, 11.0, 1.0, 1.0, 7.0, 0.1, default.vmax, default.period)
    assert s_fast[-1] > s_slow[-1] + 10  # the predicted ego goes faster than 12 m/s when it may
    assert rule._speed_after(11.0, 1.0) == 11.0 + 1 / 3


def test_the_decision_node_builds_the_rule_for_the_simulators_scenario():
    from mtd_ros_nodes.decision import build_policy

    rule = build_policy("rule", "{}", ["max_speed=14", "policy_frequency=5"])
    assert (rule.vmax, rule.period) == (14.0, 0.2)


def test_one_definition_of_the_actions():
    import re
    from pathlib import Path

    from mtd_ros.core.tasks import ACTIONS, CRUISE, SLOW_DOWN, SPEED_UP

    assert [ACTIONS[i] for i in (SLOW_DOWN, CRUISE, SPEED_UP)] == ["slow_down", "cruise", "speed_up"]
    root = Path(__file__).resolve().parents[1]
    for path in [*(root / "mtd_ros").rglob("*.py"), *(root / "nodes").glob("*.py")]:
        if path.name != "tasks.py":
            assert not re.search(r"^(SLOW_DOWN|CRUISE|SPEED_UP)\b.*=", path.read_text(), re.M), path


def test_the_lane_map_places_every_car_on_its_true_lane_from_the_observation_alone():
    import numpy as np

    from mtd_ros.policies.paths import lane_map

    lanes = lane_map()
    sim = Simulation()
    obs = sim.start(0, "straight", 7)
    checked = 0
    for _ in range(12):
        for row in np.asarray(obs.matrix)[1:]:
            if row[0] < 0.5:
                continue
            truth = [v for v in sim.env.road.vehicles if np.allclose(v.position, row[1:3])]
            index, along = lanes.locate(row[1:3], float(row[5]))
            assert index[:2] == truth[0].lane_index[:2]
            assert abs(along - truth[0].lane.local_coordinates(truth[0].position)[0]) < 0.5
            checked += 1
        obs = sim.step(1)
    assert checked > 30


def test_a_car_before_the_junction_may_take_any_turn_and_a_car_inside_it_only_its_own():
    from mtd_ros.policies.paths import lane_map

    lanes = lane_map()
    approach = lanes.paths(("o3", "ir3", 0))
    assert sorted(p.lanes[1][1] for p in approach) == ["il0", "il1", "il2"]
    assert all(p.lanes[-1][0].startswith("il") for p in approach)
    (inside,) = lanes.paths(("ir3", "il0", 0))
    assert inside.lanes == (("ir3", "il0", 0), ("il0", "o0", 0))
    position, _ = inside.at(inside.s[-1] + 50.0)
    assert position.tolist() == inside.xy[-1].tolist()  # held at the path's end


def test_map_prediction_follows_a_turning_car_where_a_straight_line_leaves_the_lane():
    import numpy as np

    from mtd_ros.policies.paths import lane_map

    rule = make_policy("rule", predict="map")
    line = make_policy("rule")
    (path,) = lane_map().paths(("ir3", "il0", 0))
    position, heading = path.at(np.array([3.0]))
    speed = 5.0
    row = np.array([1.0, *position[0], speed * np.cos(heading[0]), speed * np.sin(heading[0]), heading[0]])
    taus = np.arange(0.0, 3.01, 0.25)
    (curve, _, merges), *_ = ref.predictions_of(rule, row, taus, None)
    ((straight, _, _),) = ref.predictions_of(line, row, taus, None)
    expected, _ = path.at(3.0 + speed * taus)
    assert np.allclose(curve, expected)
    assert np.linalg.norm(straight[-1] - expected[-1]) > 3.0
    assert not merges  # il0 is the ego's own approach road: no task of the ego's ends there
    (merge_path,) = lane_map().paths(("ir1", "il3", 0))  # from the west, straight on: onto the right turn's exit
    position, heading = merge_path.at(np.array([3.0]))
    crossing = np.array([1.0, *position[0], speed * np.cos(heading[0]), speed * np.sin(heading[0]), heading[0]])
    rule.reset("right", 0)
    assert ref.predictions_of(rule, crossing, taus, None)[0][2]
    rule.reset("straight", 0)
    assert not ref.predictions_of(rule, crossing, taus, None)[0][2]


def test_the_rule_refuses_an_unknown_prediction():
    import pytest

    with pytest.raises(ValueError, match="predict must be 'line' or 'map'"):
        make_policy("rule", predict="curvy")
    with pytest.raises(ValueError, match="merge_pet must be >= 0"):
        make_policy("rule_map", merge_pet=-1)
    with pytest.raises(ValueError, match="waiting_gap must be >= 0"):
        make_policy("rule_map", waiting_gap=-1)


def test_rule_map_is_the_rule_with_the_map_and_its_own_defaults_each_overridable():
    from mtd_ros.core.scenario import ScenarioConfig
    from mtd_ros.policies import PolicyError, check_params
    from mtd_ros.policies.base import PolicySpec

    policy = PolicySpec.parse("rule_map:pet=0.5").build(Simulation(ScenarioConfig(max_speed=14.0)))
    assert (policy.predict, policy.pet, policy.horizon, policy.accel_below, policy.vmax) == ("map", 0.5, 4.0, 2.0, 14.0)
    import pytest

    with pytest.raises(PolicyError, match="it takes pet, reach"):
        check_params("rule_map", {"pett": 1.0})


def test_the_assessment_is_what_the_rule_decides_from():
    import numpy as np

    from mtd_ros.core.tasks import SPEED_UP
    from mtd_ros.policies.rule import ASSESSMENT, MapRulePolicy

    rule = MapRulePolicy()
    sim = Simulation()
    obs = sim.start(0, "straight", 506)
    empty = obs.matrix.copy()
    empty[1:] = 0.0
    view = dict(zip(ASSESSMENT, rule.assess(empty, "straight")))
    assert len(view) == len(ASSESSMENT) and view["lead"] == 0.0 and view["cap_speed_up"] == 1.0
    assert all(view[f"margin_{p}"] == 1.0 and view[f"free_{p}"] == 1.0
               for p in ("speed_up", "cruise_then_speed_up", "slow_then_speed_up"))
    committed = 0
    driver = MapRulePolicy()
    driver.reset("straight", 506)
    while not obs.done:
        action = driver.act(obs)
        x = rule.assess(obs.matrix, "straight")
        assert x.dtype == np.float32 and np.all(np.abs(x) <= 1.0)
        v = dict(zip(ASSESSMENT, x))
        if not v["can_stop"] and v["free_speed_up"] and v["cap_speed_up"]:  # committed, the gap is free: go
            committed += 1
            assert action == SPEED_UP
        obs = sim.step(action)
    assert committed > 0


def test_a_merge_gap_refuses_the_right_turn_into_a_car_merging_onto_the_same_exit():
    """Right, tuning seed 636: at step 5 rule_map speeds up on a 0.5 s gap to a car from the west that goes straight
    on into the lane the ego turns into, and is hit three steps later; asking a merge 1 s, it slows down there and
    arrives."""
    from mtd_ros.core.tasks import SLOW_DOWN, SPEED_UP

    outcomes, drives = {}, {}
    for name, params in (("base", {}), ("merge", {"merge_pet": 1.0, "lead_angle": 60.0})):
        sim, policy = Simulation(), make_policy("rule_map", **params)
        obs = sim.start(0, "right", 636)
        policy.reset("right", 636)
        drives[name] = []
        while not obs.done:
            drives[name].append(policy.act(obs))
            obs = sim.step(drives[name][-1])
        outcomes[name] = obs.outcome
    assert outcomes == {"base": "crashed", "merge": "arrived"}
    assert drives["base"][:5] == drives["merge"][:5]
    assert (drives["base"][5], drives["merge"][5]) == (SPEED_UP, SLOW_DOWN)


def test_a_car_standing_near_the_standing_ego_is_not_predicted_moving_off():
    """With ``waiting_gap`` a standing car within that distance of the standing ego keeps only its standing
    prediction; a farther one, or any one while the ego rolls, is still predicted speeding up too."""
    import numpy as np

    from mtd_ros.sim.env import ego_route

    route = ego_route("left")
    ego_xy = route.xy[np.searchsorted(route.s, route.stop_line)]
    taus = np.arange(0.0, 4.01, 0.25)

    def predictions(waiting_gap: float, distance: float, ego_speed: float) -> int:
        rule = make_policy("rule_map", waiting_gap=waiting_gap)
        car = np.array([1.0, ego_xy[0] - distance, ego_xy[1], 0.0, 0.0, 0.0])
        ego = np.array([1.0, *ego_xy, 0.0, ego_speed, np.pi / 2])
        rule._view(np.stack([ego, car]), "left")
        return len(ref.predictions_of(rule, car, taus, rule._standing_ego))

    moving_off = predictions(0.0, 15.0, 0.0)
    assert predictions(25.0, 15.0, 0.0) == moving_off // 2  # at its standstill only, along each path
    assert predictions(25.0, 30.0, 0.0) == moving_off
    assert predictions(25.0, 15.0, 3.0) == moving_off


def test_the_waiting_gap_ends_a_standoff_with_a_car_that_waits_for_the_ego():
    """Left, tuning seed 600: rule_map with merges stands past its stop point, waiting for a queue of cars from the
    west that stand still, waiting for it, until the episode times out; knowing those cars wait for it, it drives
    on and arrives."""
    outcomes = {}
    for name, params in (("base", {}), ("wait", {"waiting_gap": 25.0})):
        sim, policy = Simulation(), make_policy("rule_map", merge_pet=1.0, lead_angle=60.0, **params)
        obs = sim.start(0, "left", 600)
        policy.reset("left", 600)
        while not obs.done:
            obs = sim.step(policy.act(obs))
        outcomes[name] = obs.outcome
    assert outcomes == {"base": "timeout", "wait": "arrived"}


def test_squared_distances_are_what_summing_the_pair_axis_gives_bit_for_bit():
    from mtd_ros.policies.rule import sq_dist

    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(40, 2)) * 60.0, rng.normal(size=(90, 2)) * 60.0
    assert np.array_equal(sq_dist(a, b), np.sum((a[:, None, :] - b[None, :, :]) ** 2, axis=2))


def test_staying_able_to_stop_is_what_the_assessment_says_without_predicting_the_others():
    from mtd_ros.policies.rule import ASSESSMENT, MapRulePolicy

    rule, sim = MapRulePolicy(), Simulation()
    obs = sim.start(0, "right", 604)
    rule.reset("right", 604)
    seen = set()
    while not obs.done:
        view = dict(zip(ASSESSMENT, rule.assess(obs.matrix, "right")))
        after = {0: view["can_stop"], 1: view["stops_after_cruise"], 2: view["stops_after_speed_up"]}
        for action, stops in after.items():
            expected = bool(view["can_stop"] and stops)
            assert rule.stays_able_to_stop(obs.matrix, "right", action) == expected
            seen.add(expected)
        obs = sim.step(rule.act(obs))
    assert seen == {True, False}  # the episode passes its commitment
