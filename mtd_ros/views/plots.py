"""Figures a person would rather see than read (PNG, no display needed).

Importing this module sets the house style (``STYLE``) for every figure: the
outcome bars here, the experts' curves (``mtd_ros.experts.curves``) and the GPT
training panels (``mtd_ros.views.training_curves``). Legends go outside the axes
(``legend_outside``), so they never cover data.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

OUTCOME_COLOURS = {"arrived": "#2a9d8f", "crashed": "#e76f51", "timeout": "#e9c46a"}
PALETTE = ("#264653", "#e76f51", "#2a9d8f", "#e9c46a", "#6a4c93", "#8ab17d", "#f4a261", "#577590")
STYLE = {
    "font.size": 10, "axes.titlesize": 11, "axes.labelsize": 10, "legend.fontsize": 9,
    "xtick.labelsize": 9, "ytick.labelsize": 9, "axes.grid": True, "grid.alpha": 0.3,
    "axes.spines.top": False, "axes.spines.right": False, "figure.facecolor": "white",
    "legend.frameon": False, "axes.prop_cycle": matplotlib.cycler(color=PALETTE),
}
matplotlib.rcParams.update(STYLE)


def legend_outside(fig: plt.Figure, axes: list, ncol: int | None = None) -> None:
    """One legend for the whole figure, below the panels, from the labelled artists of ``axes`` (no repeats).

    The figure must use the constrained layout (``plt.subplots(..., layout="constrained")``).
    """
    handles: dict[str, Any] = {}
    for ax in axes:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(label, handle)
    if handles:
        fig.legend(list(handles.values()), list(handles), loc="outside lower center",
                   ncol=ncol or min(len(handles), 4))


def outcome_bars(summaries: dict[str, dict[str, dict[str, Any]]], path: str | Path, title: str = "",
                 reference: tuple[str, dict[str, float]] | None = None) -> Path:
    """Stacked success / crash / timeout bars: one panel per task, one bar per policy, 95 % CI on success;
    ``reference``: (label, success % per task), a published figure drawn across each panel as a dashed line."""
    tasks = [t for t in ("left", "straight", "right") if any(t in s for s in summaries.values())]
    labels = list(summaries)
    fig, axes = plt.subplots(1, len(tasks), figsize=(max(6.0, 1.5 + 0.75 * len(labels) * len(tasks)), 4.8), sharey=True,
                             squeeze=False, layout="constrained")
    for ax, task in zip(axes[0], tasks):
        x = np.arange(len(labels))
        bottom = np.zeros(len(labels))
        for outcome, colour in OUTCOME_COLOURS.items():
            rates = np.array([
                100 * (s[task][outcome]["rate"] + (s[task]["decision_timeout"]["rate"] if outcome == "timeout" else 0))
                if task in s else 0.0
                for s in summaries.values()
            ])
            bars = ax.bar(x, rates, bottom=bottom, color=colour, label=outcome)
            if outcome == "arrived":  # the success rate, written on its bar
                ax.bar_label(bars, labels=[f"{r:.1f}".removesuffix(".0") if r >= 8 else "" for r in rates],
                             label_type="center", fontsize=8, color="white")
            bottom += rates
        lo = np.array([100 * s[task]["arrived"]["ci95"][0] if task in s else 0 for s in summaries.values()])
        hi = np.array([100 * s[task]["arrived"]["ci95"][1] if task in s else 0 for s in summaries.values()])
        mid = np.array([100 * s[task]["arrived"]["rate"] if task in s else 0 for s in summaries.values()])
        ax.errorbar(x, mid, yerr=np.clip([mid - lo, hi - mid], 0, None), fmt="none", ecolor="black", capsize=3)
        if reference is not None and task in reference[1]:
            ax.axhline(reference[1][task], color="black", linestyle="--", linewidth=1, label=reference[0])
        ax.set_xticks(x, labels, rotation=35, ha="right", fontsize=8)
        ax.grid(axis="x", visible=False)
        ax.set_title(task)
        ax.set_ylim(0, 100)
    axes[0][0].set_ylabel("% of episodes")
    legend_outside(fig, axes[0][-1:], ncol=4)
    return save_figure(fig, path, title)


def sweep_lines(conditions: list[tuple[str, dict[str, dict[str, dict[str, Any]]]]], path: str | Path,
                title: str = "", xlabel: str = "") -> Path:
    """Success per task as a condition varies: one panel per task, one line per policy, a 95 % CI band.

    ``conditions`` is ``[(condition label, {policy: per-task summary}), ...]`` in x order; a policy missing
    from a condition leaves a gap in its line.
    """
    tasks = [t for t in ("left", "straight", "right") if any(t in s for _, c in conditions for s in c.values())]
    policies = list(dict.fromkeys(p for _, c in conditions for p in c))
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.2 * len(tasks), 3.8), sharey=True, squeeze=False,
                             layout="constrained")
    x = np.arange(len(conditions))
    for ax, task in zip(axes[0], tasks):
        for policy in policies:
            rows = [c.get(policy, {}).get(task) for _, c in conditions]
            mid = np.array([100 * r["arrived"]["rate"] if r else np.nan for r in rows])
            lo = np.array([100 * r["arrived"]["ci95"][0] if r else np.nan for r in rows])
            hi = np.array([100 * r["arrived"]["ci95"][1] if r else np.nan for r in rows])
            (line,) = ax.plot(x, mid, marker="o", label=policy)
            ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.15, linewidth=0)
        ax.set_xticks(x, [label for label, _ in conditions], rotation=20, ha="right")
        ax.set_title(task)
        ax.set_ylim(0, 102)
        if xlabel:
            ax.set_xlabel(xlabel)
    axes[0][0].set_ylabel("success % (95 % CI)")
    legend_outside(fig, axes[0][:1])
    return save_figure(fig, path, title)


def save_figure(fig: plt.Figure, path: str | Path, title: str = "") -> Path:
    """Title, lay out and write ``fig`` as PNG (making its folder), then free it."""
    if title:
        fig.suptitle(title)
    if fig.get_layout_engine() is None:
        fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")  # keeps legends placed outside the axes
    plt.close(fig)
    return path
