"""The planning and rule experiments of mtd_ros.research (tried, not shipped: docs/research/): each builds, plugs in
through the registry, and does what its log says it did."""

from __future__ import annotations

import pytest

from mtd_ros.policies import make_policy
from mtd_ros.sim.simulation import Simulation

pytestmark = pytest.mark.research


# ---- the rule's check at the commitment (mtd_ros.research.commit_check) ----

def test_a_commit_check_refuses_the_commitment_that_a_longer_look_shows_unsafe():
    """Straight, tuning seed 551: at step 5 rule_map commits (it could not stop after speeding up) on a gap its 4 s
    horizon shows free, and is hit three steps later; looking 7 s ahead with a 1 s gap it slows down instead."""
    from mtd_ros.core.tasks import SLOW_DOWN, SPEED_UP

    sim = Simulation()
    obs = sim.start(0, "straight", 551)
    base, strict = make_policy("rule_map"), make_policy("rule_map_commit", commit_horizon=7.0, commit_pet=1.0)
    unset = make_policy("rule_map_commit")
    assert unset.commit_horizon == unset.horizon == 4.0 and unset.commit_pet == 0.0  # no check by default
    base.reset("straight", 551), strict.reset("straight", 551)
    actions = []
    while not obs.done:
        actions.append((base.act(obs), strict.act(obs)))
        obs = sim.step(actions[-1][0])
    assert obs.outcome == "crashed"
    assert actions[5] == (SPEED_UP, SLOW_DOWN)
    assert all(a == b for a, b in actions[:5])  # the same decisions until the commitment


