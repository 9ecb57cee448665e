"""GPT training logs as three panels against the training step: loss, action error, success per task.

A run directory holds ``log.csv`` with columns ``step, loss, action_error`` and, on
the rows where the trainer evaluated, ``success_left, success_straight,
success_right`` (empty elsewhere). Any column may be missing or empty: its panel
then says so instead of failing, so a log of a run still going, or of an older
trainer, still plots.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from mtd_ros.core.tasks import TASKS

LOG_NAME = "log.csv"
SUCCESS_COLUMNS = tuple(f"success_{task}" for task in TASKS)
TASK_STYLES = {"left": "-", "straight": "--", "right": ":"}


def find_logs(paths: list[str | Path]) -> list[Path]:
    """``log.csv`` files: each path is one, a run directory holding one, or a folder searched for them."""
    found: list[Path] = []
    for p in map(Path, paths):
        if p.is_file():
            found.append(p)
        elif (p / LOG_NAME).is_file():
            found.append(p / LOG_NAME)
        elif p.is_dir():
            found.extend(sorted(p.rglob(LOG_NAME)))
    return list(dict.fromkeys(found))


def read_log(path: str | Path) -> dict[str, np.ndarray]:
    """Column name -> (step, value) pairs as a 2 x N array, keeping only the rows where the value is a number."""
    with Path(path).open(newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows or "step" not in rows[0]:
        raise ValueError(f"{path}: not a training log (needs a header with a 'step' column and at least one row)")
    columns: dict[str, np.ndarray] = {}
    for name in rows[0]:
        if name == "step" or name is None:
            continue
        pairs = []
        for row in rows:
            try:
                step, value = float(row["step"]), float(row[name])
            except (TypeError, ValueError):
                continue
            if math.isfinite(step) and math.isfinite(value):
                pairs.append((step, value))
        if pairs:
            columns[name] = np.array(pairs).T
    return columns


def _smooth(values: np.ndarray, window: int) -> np.ndarray:
    if window <= 1 or len(values) < 2 * window:
        return values
    kernel = np.ones(window) / window
    head = np.cumsum(values[: window - 1]) / np.arange(1, window)
    return np.concatenate([head, np.convolve(values, kernel, mode="valid")])


def _label(log: Path) -> str:
    return log.parent.name or str(log)


def plot_training(paths: list[str | Path], out: str | Path, window: int = 20, title: str = "") -> Path:
    """Draw every ``log.csv`` found under ``paths`` into ``out`` (PNG); one colour per run."""
    from mtd_ros.views.plots import PALETTE, legend_outside, plt, save_figure

    logs = find_logs(paths)
    if not logs:
        raise ValueError(f"no {LOG_NAME} at or under {', '.join(map(str, paths))} (give GPT run directories)")
    runs = [(_label(log), read_log(log)) for log in logs]
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.4), sharex=True, layout="constrained")
    panels = (("loss", "training loss (cross-entropy)"), ("action_error", "action error (fraction wrong)"))
    for ax, (column, ylabel) in zip(axes, panels):
        drawn = False
        for i, (label, columns) in enumerate(runs):
            if column not in columns:
                continue
            step, value = columns[column]
            colour = PALETTE[i % len(PALETTE)]
            smooth = _smooth(value, window)
            if smooth is not value:
                ax.plot(step, value, color=colour, alpha=0.25, lw=0.8)
            ax.plot(step, smooth, color=colour, lw=1.6, label=label)
            drawn = True
        _finish(ax, ylabel, drawn, column)
    ax = axes[2]
    drawn = False
    for i, (_, columns) in enumerate(runs):
        for task, column in zip(TASKS, SUCCESS_COLUMNS):
            if column in columns:
                step, value = columns[column]
                scale = 100.0 if value.max(initial=0) <= 1.0 else 1.0  # fractions or percent
                ax.plot(step, value * scale, color=PALETTE[i % len(PALETTE)], ls=TASK_STYLES[task], marker="o",
                        ms=3)  # the run's colour is named in the loss panel's legend entries
                drawn = True
    if drawn:
        for task in TASKS:  # one legend entry per line style, in grey
            ax.plot([], [], color="grey", ls=TASK_STYLES[task], label=f"success: {task}")
    ax.set_ylim(-2, 102)
    _finish(ax, "success rate (%)", drawn, "success_<task>")
    legend_outside(fig, axes, ncol=min(len(runs) + 3, 6))
    return save_figure(fig, out, title)


def _finish(ax, ylabel: str, drawn: bool, column: str) -> None:
    ax.set_xlabel("training step")
    ax.set_ylabel(ylabel)
    if not drawn:
        ax.text(0.5, 0.5, f"no '{column}' column logged", transform=ax.transAxes, ha="center", va="center",
                color="grey")
