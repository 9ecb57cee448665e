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
