import pytest

from mtd_ros.policies import PolicyError, known_policies, make_policy
from mtd_ros.sim.simulation import Simulation


def test_unknown_policy_lists_the_known_ones():
    with pytest.raises(PolicyError) as err:
        make_policy("telepathy")
    for name in ("constant", "random"):
        assert name in str(err.value)
    assert set(known_policies()) >= {"constant", "random"}


@pytest.mark.parametrize("action", [0, 1, 2, "speed_up"])
def test_constant_policy(action):
    obs = Simulation().start(0, "left", 0)
    policy = make_policy("constant", action=action)
    policy.reset("left", 0)
    expected = 2 if action == "speed_up" else action
    assert policy.act(obs) == expected


def test_constant_policy_rejects_a_bad_action():
    with pytest.raises(PolicyError, match="action must be"):
        make_policy("constant", action=7)


def test_bad_parameter_names_the_policy():
    with pytest.raises(PolicyError, match="'random': bad parameters"):
        make_policy("random", temperature=2)


def test_random_policy_is_seeded_per_episode():
    obs = Simulation().start(0, "left", 0)
    a, b = make_policy("random", seed=1), make_policy("random", seed=1)
    runs = []
    for p in (a, b):
        p.reset("left", 5)
        runs.append([p.act(obs) for _ in range(30)])
    assert runs[0] == runs[1]
    assert set(runs[0]) == {0, 1, 2}
    a.reset("left", 6)
    assert [a.act(obs) for _ in range(30)] != runs[0]


