"""The oracle: a ceiling that reads the simulator, so only the evaluator may build it."""

import pytest

from mtd_ros.policies import PolicyError, make_policy, needs_simulator
from mtd_ros.policies.oracle import GhostPlanner
from mtd_ros.sim.env import make_env

# left-turn seeds where always-speed-up crashes, so the oracle has to search
SEARCH_SEEDS = (2, 11)


def test_registry_refuses_the_oracle_without_a_simulator():
    assert needs_simulator("oracle")
    with pytest.raises(PolicyError, match="reads the simulator's state.*not deployable"):
        make_policy("oracle")


@pytest.mark.parametrize("seed", SEARCH_SEEDS)
def test_the_oracles_plan_replayed_on_a_fresh_reset_arrives(seed):
    env = make_env("left")
    env.reset(seed=seed)
    plan, _, stats = GhostPlanner().plan(env)
    assert stats.found and plan

    fresh = make_env("left")
    fresh.reset(seed=seed)
    outcome = None
    for action in plan:
        _, _, terminated, truncated, info = fresh.step(action)
        outcome = info["outcome"]
        if terminated or truncated:
            break
    assert outcome == "arrived"


def test_speed_up_crashes_on_the_search_seeds():
    """The replay test above is only meaningful if the plan is not plain speed-up."""
    env = make_env("left")
    for seed in SEARCH_SEEDS:
        env.reset(seed=seed)
        outcome = None
        while outcome is None:
            *_, info = env.step(2)
            outcome = info["outcome"]
        assert outcome == "crashed", seed
