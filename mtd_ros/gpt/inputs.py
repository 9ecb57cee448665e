"""What the GPT sees of a step: the normalised observation, and, with ``observation+rule_map``, the map rule's view.

    observation            the observation matrix normalised by ``mtd_ros.core.features`` (the paper's state)
    observation+rule_map   ... followed by ``rule_map``'s assessment of it (``mtd_ros.policies.rule.ASSESSMENT``):
                           where the ego stands against its stop line, and how close each of its speed profiles
                           comes to the cars predicted along their lanes
    observation+rule_map:K=V,...   the same, by ``rule_map`` with those parameters (``merge_pet=1,lead_angle=60``):
                           a checkpoint's ``inputs`` says exactly which rule computes its assessment

The assessment is a function of the observation, the task and the static map only, so a
dataset recorded with any policy can be encoded either way, and the deployed policy
computes it from the same observation it decides on. It is what a 1.2M GPT does not learn
from a few thousand drives: which lane a car is on, where its lane crosses the ego's route,
and when it gets there.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from tqdm import tqdm

from mtd_ros.core.features import NORM_FEATURES, load_compiled, normalise
from mtd_ros.core.tasks import TASKS

INPUTS: tuple[str, ...] = ("observation", "observation+rule_map")


def rule_params(inputs: str) -> dict[str, Any] | None:
    """The parameters of the ``rule_map`` that assesses each step for ``inputs`` (None: no assessment). Raises
    ValueError, saying what is known, for unknown inputs or parameters."""
    base, _, params = inputs.partition(":")
    if base not in INPUTS or (params and base != "observation+rule_map"):
        raise ValueError(f"unknown inputs {inputs!r}; known: {', '.join(INPUTS)}, and observation+rule_map:K=V,... "
                         "for a rule_map with parameters")
    if base == "observation":
        return None
    from mtd_ros.core.params import UsageError, parse_assignments
    from mtd_ros.policies import PolicyError
    from mtd_ros.policies.base import check_params

    try:
        values = parse_assignments(filter(None, params.split(",")), f"inputs {inputs!r}")
        check_params("rule_map", values)
    except (UsageError, PolicyError) as exc:
        raise ValueError(str(exc)) from None
    return values


def check_inputs(inputs: str) -> str:
    rule_params(inputs)
    return inputs


def state_dim(inputs: str, vehicles_count: int) -> int:
    from mtd_ros.policies.rule import ASSESSMENT

    extra = 0 if rule_params(inputs) is None else len(ASSESSMENT)
    return vehicles_count * len(NORM_FEATURES) + extra


class StateEncoder:
    """One step's physical observation matrix and task -> the model's state vector (float32, ``state_dim``)."""

    def __init__(self, inputs: str) -> None:
        params = rule_params(inputs)
        load_compiled()
        self.inputs = inputs
        self.rule = None
        if params is not None:
            from mtd_ros.policies.rule import MapRulePolicy

            self.rule = MapRulePolicy(**params)

    def __call__(self, matrix: np.ndarray, task: str) -> np.ndarray:
        state = normalise(matrix).reshape(-1)
        if self.rule is None:
            return state
        return np.concatenate([state, self.rule.assess(matrix, task)])

    def encode_steps(self, obs: np.ndarray, tasks: np.ndarray, progress: bool = True) -> np.ndarray:
        """``(steps, vehicles, features)`` matrices and each step's task index -> ``(steps, state_dim)``."""
        states = normalise(obs).reshape(len(obs), -1)
        if self.rule is None:
            return states
        extra = [self.rule.assess(m, TASKS[int(t)])
                 for m, t in tqdm(zip(obs, tasks), total=len(obs), desc="rule_map inputs", unit="step",
                                  disable=not progress, mininterval=2.0)]
        return np.concatenate([states, np.stack(extra)], axis=1).astype(np.float32)
