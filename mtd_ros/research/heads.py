"""MTD-GPT with extra output heads: what the outcome-head, shield and soft-label experiments train and drive.

``HeadsGPT`` is the core ``GPT`` plus, with ``value_head``, each action's arrival logit (``outcome_head``) and,
with ``shield_head``, the go logit and each action's stop logit (``shield``); its loss takes a teacher's action
probabilities where given (``soft_labels``). Its checkpoints are the core's format with those two config fields;
with both off they load in the core ``gpt`` as they always did. The logits of a step are the action head's 3,
then the outcome head's 3, then the shield's 4.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from mtd_ros.data.dataset import Dataset
from mtd_ros.gpt import checkpoint as core_checkpoint
from mtd_ros.gpt.config import TrainConfig
from mtd_ros.gpt.model import GPT, IGNORE, N_ACTIONS, GPTConfig
from mtd_ros.gpt.policy import GPTPolicy
from mtd_ros.gpt.train import Extension, train

SHIELD_OUTPUTS = 1 + N_ACTIONS  # the go logit, then each action's stop logit
TARGETS = (("value_targets", N_ACTIONS), ("shield_targets", SHIELD_OUTPUTS))
"""The extra heads' targets in a batch, in the order of their logits, with their widths."""


@dataclass(frozen=True)
class HeadsConfig(GPTConfig):
    value_head: bool = False
    shield_head: bool = False  # P(arrive | speed up throughout), and per action P(not hit | it, then slow down)

    @property
    def outputs(self) -> int:
        return N_ACTIONS * (1 + int(self.value_head)) + SHIELD_OUTPUTS * int(self.shield_head)


class HeadsGPT(GPT):
    config_class = HeadsConfig
    value_weight = 1.0  # the outcome head's loss against the action loss

    def build_heads(self, config: HeadsConfig) -> None:
        d = config.n_embd
        if config.value_head:
            self.value = nn.Linear(d, N_ACTIONS)
        if config.shield_head:
            self.shield = nn.Linear(d, SHIELD_OUTPUTS)

    def output_heads(self) -> list[nn.Linear]:
        c = self.config
        return [self.head] + ([self.value] if c.value_head else []) + ([self.shield] if c.shield_head else [])

    def forward(self, states: torch.Tensor, rtg: torch.Tensor, prev_actions: torch.Tensor, timesteps: torch.Tensor,
                tasks: torch.Tensor, targets: torch.Tensor | None = None, value_targets: torch.Tensor | None = None,
                soft_targets: torch.Tensor | None = None,
                shield_targets: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Logits (B, T, ``config.outputs``); with ``targets`` the loss: the actions' cross-entropy (against
        ``soft_targets`` (B, T, 3), a teacher's action probabilities, where given: negative rows where not), plus
        ``value_weight`` times the binary cross-entropy of each action's arrival logit against ``value_targets``
        (B, T, 3), plus that of the shield's logits against ``shield_targets`` (B, T, 4); negative where unknown."""
        x = self.features(states, rtg, prev_actions, timesteps, tasks)
        logits = self.head(x)
        loss = None
        if targets is not None and soft_targets is None:
            loss = F.cross_entropy(logits.reshape(-1, N_ACTIONS), targets.reshape(-1), ignore_index=IGNORE)
        elif targets is not None:
            flat, asked = targets.reshape(-1), targets.reshape(-1) != IGNORE
            soft = soft_targets.reshape(-1, N_ACTIONS)
            dist = torch.where(soft[:, :1] >= 0, soft, F.one_hot(flat.clamp(min=0), N_ACTIONS).to(soft.dtype))
            loss = F.cross_entropy(logits.reshape(-1, N_ACTIONS)[asked], dist[asked])
        for head, known, weight in ((getattr(self, "value", None), value_targets, self.value_weight),
                                    (getattr(self, "shield", None), shield_targets, 1.0)):
            if head is None:
                continue
            out = head(x)
            if loss is not None and known is not None:
                mask = known >= 0
                if mask.any():  # a batch may hold no step with a known label
                    loss = loss + weight * F.binary_cross_entropy_with_logits(out[mask], known[mask])
            logits = torch.cat([logits, out], dim=-1)
        return logits, loss


def load(path: str | Path, **kw: Any) -> core_checkpoint.Checkpoint:
    """A checkpoint of a ``HeadsGPT`` (or of a plain GPT: both heads off)."""
    return core_checkpoint.load(path, model_class=HeadsGPT, **kw)


def heads_loss(logits: torch.Tensor, batch: dict[str, torch.Tensor]) -> tuple[float, int]:
    """The extra heads' binary cross-entropy summed over the known labels of ``batch``, and their count."""
    first, total, counted = N_ACTIONS, 0.0, 0
    for name, width in TARGETS:
        known = batch.get(name)
        if known is None:
            continue
        mask = known >= 0
        total += float(F.binary_cross_entropy_with_logits(logits[..., first:first + width][mask], known[mask],
                                                          reduction="sum"))
        counted += int(mask.sum())
        first += width
    return total, counted


def train_heads(config: TrainConfig, step_targets: Callable[[Dataset], dict[str, np.ndarray]], *,
                value_head: bool = False, shield_head: bool = False, value_weight: float = 1.0,
                decode: dict[str, Any] | None = None, policy: str = "gpt", windows: type | None = None,
                command: str | None = None, progress: bool = True, stop_at: int | None = None) -> dict[str, Any]:
    """The core loop (``mtd_ros.gpt.train``) training a ``HeadsGPT`` on ``step_targets`` of the data."""

    def model(c: GPTConfig) -> HeadsGPT:
        m = HeadsGPT(HeadsConfig(**c.to_dict(), value_head=value_head, shield_head=shield_head))
        m.value_weight = value_weight
        return m

    extension = Extension(model=model, step_targets=step_targets, meta={"decode": decode} if decode else {},
                          policy=policy, heads_loss=heads_loss if value_head or shield_head else None)
    if windows is not None:
        extension.windows = windows
    return train(config, command=command, progress=progress, stop_at=stop_at, extension=extension)


class HeadsPolicy(GPTPolicy):
    """The ``gpt`` policy over a ``HeadsGPT`` checkpoint; subclasses decode its heads (``_choose``)."""

    def _load(self, checkpoint: str, vehicles_count: int | None, device: str) -> core_checkpoint.Checkpoint:
        return load(checkpoint, vehicles_count=vehicles_count, device=device)
