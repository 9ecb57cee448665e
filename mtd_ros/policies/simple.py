"""Baseline policies that ignore the scene: a constant action and a seeded random one."""

from __future__ import annotations

import numpy as np

from mtd_ros.core.tasks import ACTIONS
from mtd_ros.policies.base import PolicyError, register
from mtd_ros.wire.messages import Observation


@register("constant")
class ConstantPolicy:
    def __init__(self, action: int | str = 2) -> None:
        if isinstance(action, str) and action in ACTIONS:
            action = ACTIONS.index(action)
        if isinstance(action, str) and action.isdigit():
            action = int(action)
        if not isinstance(action, int) or not 0 <= action < len(ACTIONS):
            raise PolicyError(f"constant: action must be 0..2 or one of {', '.join(ACTIONS)}, got {action!r}")
        self.action = action
        self.name = f"constant-{ACTIONS[action]}"

    def reset(self, task: str, seed: int) -> None:
        pass

    def act(self, obs: Observation) -> int:
        return self.action


@register("random")
class RandomPolicy:
    """Uniform over the three actions, reseeded from the episode seed for reproducibility."""

    name = "random"

    def __init__(self, seed: int = 0) -> None:
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)

    def reset(self, task: str, seed: int) -> None:
        self.rng = np.random.default_rng([self.seed, seed])

    def act(self, obs: Observation) -> int:
        return int(self.rng.integers(len(ACTIONS)))
