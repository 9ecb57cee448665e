"""``explore``: another policy, with now and then a few steps of a different action held (tried, not shipped:
the outcome head's ``explore`` / ``hold`` data, docs/research/outcome_head.md and datasets.md).

Data for learning what each action leads to needs the actions a policy would not
take, at the moments they matter: a single random step of ±1 m/s² rarely changes
an episode, a held one (yield for a few steps, or commit) does. With chance
``epsilon`` per step (while not already deviating) the policy picks one of the
two actions ``base`` did not choose and holds it for 1..``hold`` steps; otherwise
it does what ``base`` does. Seeded from the episode seed, so a recording is
reproducible.

    explore:base=expert,epsilon=0.06,hold=4,seed=0      (the same name and parameters as it ran)
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mtd_ros.core.tasks import ACTIONS
from mtd_ros.policies.base import PolicyError, make_policy, needs_simulator, register
from mtd_ros.wire.messages import Observation


@register("explore", takes_scenario=True)
class ExplorePolicy:
    def __init__(self, base: str = "expert", epsilon: float = 0.06, hold: int = 4, seed: int = 0,
                 scenario: Any = None) -> None:
        if base == "explore" or needs_simulator(base):
            raise PolicyError(f"explore: base must be a deployable policy other than explore, got {base!r}")
        if not 0.0 <= float(epsilon) <= 1.0 or int(hold) < 1:
            raise PolicyError(f"explore: epsilon is a probability and hold at least 1, got {epsilon}, {hold}")
        self.base = make_policy(base, scenario=scenario)
        self.epsilon, self.hold, self.seed = float(epsilon), int(hold), int(seed)
        self.name = f"explore-{self.base.name}"
        self.reset("left", 0)

    def reset(self, task: str, seed: int) -> None:
        self.base.reset(task, seed)
        self.rng = np.random.default_rng([self.seed, seed])
        self.held: int | None = None
        self.left = 0

    def act(self, obs: Observation) -> int:
        action = int(self.base.act(obs))
        if self.left == 0 and self.rng.random() < self.epsilon:
            others = [a for a in range(len(ACTIONS)) if a != action]
            self.held, self.left = int(self.rng.choice(others)), int(self.rng.integers(1, self.hold + 1))
        if self.left:
            self.left -= 1
            return int(self.held)
        return action

    def observe_executed(self, action: int) -> None:
        if hasattr(self.base, "observe_executed"):
            self.base.observe_executed(action)
