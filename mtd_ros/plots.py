"""Figures a person would rather see than read (PNG, no display needed)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

OUTCOME_COLOURS = {"arrived": "#2a9d8f", "crashed": "#e76f51", "timeout": "#e9c46a"}


def outcome_bars(summaries: dict[str, dict[str, dict[str, Any]]], path: str | Path, title: str = "") -> Path:
    """Stacked success / crash / timeout bars: one panel per task, one bar per policy, 95 % CI on success."""
    tasks = [t for t in ("left", "straight", "right") if any(t in s for s in summaries.values())]
    labels = list(summaries)
    fig, axes = plt.subplots(1, len(tasks), figsize=(4 + 1.2 * len(labels) * len(tasks), 4.5), sharey=True, squeeze=False)
    for ax, task in zip(axes[0], tasks):
        x = np.arange(len(labels))
        bottom = np.zeros(len(labels))
        for outcome, colour in OUTCOME_COLOURS.items():
            rates = np.array([
                100 * (s[task][outcome]["rate"] + (s[task]["decision_timeout"]["rate"] if outcome == "timeout" else 0))
                if task in s else 0.0
                for s in summaries.values()
            ])
            ax.bar(x, rates, bottom=bottom, color=colour, label=outcome)
            bottom += rates
        lo = np.array([100 * s[task]["arrived"]["ci95"][0] if task in s else 0 for s in summaries.values()])
        hi = np.array([100 * s[task]["arrived"]["ci95"][1] if task in s else 0 for s in summaries.values()])
        mid = np.array([100 * s[task]["arrived"]["rate"] if task in s else 0 for s in summaries.values()])
        ax.errorbar(x, mid, yerr=np.clip([mid - lo, hi - mid], 0, None), fmt="none", ecolor="black", capsize=3)
        ax.set_xticks(x, labels, rotation=35, ha="right", fontsize=8)
        ax.set_title(task)
        ax.set_ylim(0, 100)
    axes[0][0].set_ylabel("% of episodes")
    axes[0][-1].legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8)  # outside: bars reach 100 %
    return save_figure(fig, path, title)


def save_figure(fig: plt.Figure, path: str | Path, title: str = "") -> Path:
    """Title, lay out and write ``fig`` as PNG (making its folder), then free it."""
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")  # keeps legends placed outside the axes
    plt.close(fig)
    return path
