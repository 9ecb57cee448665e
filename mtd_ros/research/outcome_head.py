"""An outcome head (tried, not shipped: docs/research/outcome_head.md, assessment.md ``v0``): MTD-GPT also learns,
for each action, the chance that the episode arrives if that action is taken now, and the ``gpt_value`` policy
decides by it.

The Decision Transformer's return conditioning cannot tell a good decision from a lucky one in a stochastic scene
(the return it conditions on is partly luck); an outcome head averages the luck out, so the policy can pick the
action that arrives most often. It learns from the outcomes of the actions the data executed (each executed
action's episode arrived or not; ``mtd_ros.research.counterfactual`` adds the other actions' outcomes), so it is
trained without the return-to-go input, which would tell it the outcome it is asked to predict.

    mtd research train-outcome-head --no-rtg-input --data ... [--value-weight 1] [--margin 0.1] -o RUN
                                                 (as it ran: mtd train-gpt --value-head --no-rtg-input ...)
    gpt_value:checkpoint=RUN/gpt.json,margin=0.1          (as it ran: gpt:checkpoint=RUN/gpt.json,margin=0.1)
    gpt_value:checkpoint=RUN/gpt.json,decode=product      (as it ran: gpt:checkpoint=...,decode=product)
    gpt_value:checkpoint=RUN/gpt.json,decode=policy       (as it ran: gpt:checkpoint=...,decode=policy)
    mtd research ship-outcome-head --source RUN --margin M  (as it ran: python -m mtd_ros.gpt.ship --margin M)
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mtd_ros.core.tasks import ACTIONS, OUTCOMES
from mtd_ros.data.dataset import Dataset
from mtd_ros.gpt.config import TrainConfig, _f
from mtd_ros.gpt.model import N_ACTIONS
from mtd_ros.policies.base import PolicyError, register
from mtd_ros.research.heads import HeadsPolicy, load, train_heads

DECODES = ("policy", "value", "product")


@dataclass
class OutcomeHeadConfig(TrainConfig):
    value_weight: float = _f(1.0, "weight of the outcome head's loss against the action loss")
    margin: float = _f(0.0, "the checkpoint's default decision margin (gpt_value:margin=)")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.rtg_input:
            raise ValueError("the outcome head needs --no-rtg-input: the return-to-go of a training window tells "
                             "the outcome the head must predict")

    def run_settings(self) -> dict[str, Any]:
        return {**super().run_settings(), "value_head": True}


def outcome_targets(data: Dataset) -> np.ndarray:
    """(steps, 3) float32: 1 / 0 whether the episode of each executed action arrived, -1 for the actions not
    executed."""
    a = data.arrays
    out = np.full((data.steps, N_ACTIONS), -1.0, np.float32)
    arrived = np.repeat(a["episode_outcome"] == OUTCOMES.index("arrived"), a["episode_length"]).astype(np.float32)
    out[np.arange(data.steps), a["actions"].astype(np.int64)] = arrived
    return out


def train_outcome_head(config: OutcomeHeadConfig, command: str | None = None, progress: bool = True,
                       stop_at: int | None = None, targets: Any = None, windows: type | None = None) -> dict[str, Any]:
    """A GPT with an outcome head; ``targets`` (data -> (steps, 3)) instead of the episodes' outcomes, and a
    ``Windows`` subclass, are ``mtd_ros.research.counterfactual``'s."""
    return train_heads(config, lambda data: {"value_targets": (targets or outcome_targets)(data)}, value_head=True,
                       value_weight=config.value_weight, decode={"rule": "value", "margin": config.margin},
                       policy="gpt_value", windows=windows, command=command, progress=progress, stop_at=stop_at)


@register("gpt_value", takes_scenario=True)
class ValueGPTPolicy(HeadsPolicy):
    """``gpt`` with an outcome head. ``decode=value`` (the default): the action head's action unless another
    action's predicted chance of arriving is higher by more than ``margin`` (the checkpoint's default);
    ``decode=product``: the action of most p(action) x p(arrive | action), the data's policy kept only where it
    arrived (success-filtered cloning); ``decode=policy``: the action head alone."""

    name = "gpt_value"

    def __init__(self, checkpoint: str | None = None, decode: str | None = None, margin: float | None = None,
                 **params: Any) -> None:
        super().__init__(checkpoint=checkpoint, **params)
        default = self.checkpoint.meta.get("decode") or {}
        self.decode = decode or (default.get("rule") if default.get("rule") in DECODES else "value")
        if self.decode not in DECODES:
            raise PolicyError(f"gpt_value: decode must be one of {', '.join(DECODES)}, got {self.decode!r}")
        if not self.config.value_head:
            raise PolicyError(f"gpt_value: decode={self.decode} needs a model with an outcome head (mtd research "
                              "train-outcome-head); this checkpoint has none")
        self.margin = float(default.get("margin", 0.0) if margin is None else margin)
        if not 0.0 <= self.margin <= 1.0:
            raise PolicyError(f"gpt_value: margin is a difference of probabilities, 0..1, got {margin}")

    def _choose(self, logits: np.ndarray) -> int:
        n = len(ACTIONS)
        action = int(logits[:n].argmax())
        if self.decode == "policy":
            return action
        arrive = 1.0 / (1.0 + np.exp(-logits[n:2 * n].astype(np.float64)))
        if self.decode == "product":
            policy = np.exp(logits[:n] - logits[:n].max())
            return int((policy / policy.sum() * arrive).argmax())
        best = int(arrive.argmax())
        return best if float(arrive[best] - arrive[action]) > self.margin else action


def ship_outcome_head(source: str | Path, dest: Path, margin: float, evaluation: str | Path | None = None) -> Path:
    """Ship a model with an outcome head with its decision margin (chosen on tuning seeds), as ``mtd_ros.gpt.ship``."""
    from mtd_ros.gpt.ship import ship

    if not load(source).model.config.value_head:
        raise ValueError(f"{source}: --margin is for a model with an outcome head; this one has none")
    return ship(source, dest, evaluation, decode={"rule": "value", "margin": float(margin)},
                decides_by="the action head, unless another action's predicted chance of arriving is higher by "
                f"more than {float(margin)}", loader=load)
