"""The rule baseline beats the naive policies where it matters most: left turns."""

from mtd_ros.evaluation import evaluate
from mtd_ros.messages import Observation
from mtd_ros.policies import make_policy
from mtd_ros.simulation import Simulation

SEEDS = 8


def _successes(policy: str) -> int:
    results = evaluate(policy, ["left"], episodes=SEEDS, seed=100, progress=False)
    return sum(r.outcome == "arrived" for r in results)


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
    from mtd_ros.env import ScenarioConfig
    from mtd_ros.evaluation import PolicySpec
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

    from mtd_ros.tasks import ACTIONS, CRUISE, SLOW_DOWN, SPEED_UP

    assert [ACTIONS[i] for i in (SLOW_DOWN, CRUISE, SPEED_UP)] == ["slow_down", "cruise", "speed_up"]
    root = Path(__file__).resolve().parents[1]
    for path in [*(root / "mtd_ros").rglob("*.py"), *(root / "nodes").glob("*.py")]:
        if path.name != "tasks.py":
            assert not re.search(r"^(SLOW_DOWN|CRUISE|SPEED_UP)\b.*=", path.read_text(), re.M), path
