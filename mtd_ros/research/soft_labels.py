"""Soft labels (tried, not shipped: docs/research/closer_clone.md, ``soft_r0``): distillation, the GPT learning the
teacher's action probabilities by cross-entropy against them instead of its one label.

A label says only which side of the decision boundary a state fell on; the probability also says how far from
it. The probabilities come from ``mtd dataset relabel`` (core: it also makes the shipped models' relabelled data).
The model is the plain one (``HeadsGPT`` with no extra head), so its checkpoints drive as ``gpt``.

    mtd research train-soft-labels --labels teacher --data ... -o RUN
                                        (as it ran: mtd train-gpt --labels teacher --soft-labels ...)
"""

from __future__ import annotations

from typing import Any

from mtd_ros.data.dataset import Dataset
from mtd_ros.gpt.config import TrainConfig
from mtd_ros.research.heads import train_heads


class SoftLabelsConfig(TrainConfig):
    def run_settings(self) -> dict[str, Any]:
        return {**super().run_settings(), "soft_labels": True}


def soft_targets(data: Dataset, config: TrainConfig) -> dict[str, Any]:
    """The teacher's action probabilities per step (negative rows where the data has none)."""
    if not data.teacher_prob_steps().any():
        raise ValueError("--soft-labels: the data has no teacher action probabilities (add them with "
                         "`mtd dataset relabel DIR --teacher expert -o OUT`)")
    if config.labels == "executed":
        raise ValueError("--soft-labels learns the teacher's probabilities: use --labels teacher or "
                         "teacher-else-executed")
    return {"soft_targets": data.arrays["teacher_probs"].astype("float32")}


def train_soft_labels(config: TrainConfig, command: str | None = None, progress: bool = True,
                      stop_at: int | None = None) -> dict[str, Any]:
    return train_heads(config, lambda data: soft_targets(data, config), command=command, progress=progress,
                       stop_at=stop_at)
