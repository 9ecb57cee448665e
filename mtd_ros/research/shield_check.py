"""How well a shield head's chances match the true labels, on recorded episodes it drives through again (the
learned shield, tried, not shipped: docs/research/shield.md).

``mtd research shield-check CHECKPOINT DATA...`` (as it ran: ``mtd gpt shield-check``) replays every episode of the data
that has shield labels (``mtd research record --shield``) through the ``gpt_shield``
policy, one observation at a time with the executed actions in its context (as
it would have seen them live), and sets each predicted chance beside the label
recorded there: per bin of predicted chance, how often the label was 1. A
calibrated shield's states predicted at 0.95 go through 95 % of the time; the Brier
score (mean squared error of the chances) beside that of the base rate says how
much the head tells states apart at all. Use
data the model did not train on (a later DAgger round's, or a held-out seed
range).
"""

from __future__ import annotations

import numpy as np

from mtd_ros.core.scenario import FEATURES
from mtd_ros.data.dataset import Dataset
from mtd_ros.wire.messages import Observation

BINS = (0.0, 0.5, 0.8, 0.9, 0.95, 1.0)


def shield_predictions(policy, data: Dataset) -> tuple[np.ndarray, np.ndarray]:
    """``(predicted, labels)``, each (steps with shield labels, 4): the go chance and the three stop chances the
    policy's shield head gives at each such step, and the recorded go and stop outcomes."""
    from mtd_ros.core.tasks import SPEED_UP

    if not getattr(policy.config, "shield_head", False):
        raise ValueError(f"{policy.checkpoint.path} has no shield head (mtd research train-shield)")
    known = data.shield_steps()
    if not known.any():
        raise ValueError("the data has no shield labels (mtd research record --shield)")
    predicted, labels = [], []
    for i in range(data.episodes):
        s = data.episode_slice(i)
        if not known[s].any():
            continue
        e = data.episode(i)
        policy.reset(e.task, e.seed)
        for t in range(e.length):
            obs = Observation(i, t, e.task, e.seed, FEATURES, e.obs[t].astype(np.float64),
                              reward=0.0 if t == 0 else float(e.rewards[t - 1]), done=False)
            policy.act(obs)
            policy.observe_executed(int(e.actions[t]))
            if known[s.start + t]:
                predicted.append(policy.shield_chances(policy.last_logits.numpy()))
                labels.append([e.go_outcomes[t, SPEED_UP], *e.stop_outcomes[t]])
    return np.array(predicted), np.array(labels, dtype=np.float64)


def reliability(predicted: np.ndarray, labels: np.ndarray, bins: tuple[float, ...] = BINS) -> list[dict]:
    """Per bin of predicted chance ``[lo, hi)`` (the last one closed): the count, the mean prediction and the share
    of labels that were 1."""
    rows = []
    for k, (lo, hi) in enumerate(zip(bins[:-1], bins[1:])):
        m = (predicted >= lo) & ((predicted <= hi) if k == len(bins) - 2 else (predicted < hi))
        rows.append({"bin": [lo, hi], "count": int(m.sum()),
                     "predicted": float(predicted[m].mean()) if m.any() else None,
                     "actual": float(labels[m].mean()) if m.any() else None})
    return rows


def format_reliability(name: str, predicted: np.ndarray, labels: np.ndarray) -> str:
    heads = ["go (speed up throughout arrives)", "stop after slow down", "stop after cruise", "stop after speed up"]
    lines = [f"{name}: {len(labels)} labelled steps; per bin of predicted chance, how often the label was 1"]
    for j, head in enumerate(heads):
        brier = float(np.mean((predicted[:, j] - labels[:, j]) ** 2))
        base = float(np.mean((labels[:, j].mean() - labels[:, j]) ** 2))
        lines.append(f"  {head}: Brier score {brier:.4f} (predicting the base rate {labels[:, j].mean():.3f} "
                     f"everywhere: {base:.4f})")
        for r in reliability(predicted[:, j], labels[:, j]):
            if r["count"]:
                lines.append(f"    [{r['bin'][0]:.2f}, {r['bin'][1]:.2f}{']' if r['bin'][1] == 1.0 else ')'} "
                             f"{r['count']:>6} steps  predicted {r['predicted']:.3f}  actual {r['actual']:.3f}")
    return "\n".join(lines)
