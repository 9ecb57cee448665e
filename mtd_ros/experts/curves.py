"""The paper's Fig. RL_compare from training logs: mean episode return against env steps,
one panel per task, one line per algorithm (mean over seeds, band = min..max over seeds)."""

from __future__ import annotations

import csv
import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from mtd_ros.core.tasks import TASKS

ALGO_ORDER = ("ppo-attention", "ppo", "dqn")
ALGO_LABELS = {"ppo-attention": "PPO-Attention", "ppo": "PPO (MLP)", "dqn": "DQN"}


def read_run(run_dir: str | Path) -> dict[str, Any]:
    """run.json's task / algo / seed and the curve's (env_step, return, success) columns."""
    d = Path(run_dir)
    meta = json.loads((d / "run.json").read_text())
    steps, returns, success = [], [], []
    with (d / "curve.csv").open() as f:
        for row in csv.DictReader(f):
            steps.append(int(row["env_step"]))
            returns.append(float(row["return"]))
            success.append(int(row["success"]))
    return {"dir": str(d), "task": meta["task"], "algo": meta["algo"], "seed": meta["seed"], "steps": meta["steps"],
            "env_step": np.array(steps), "return": np.array(returns), "success": np.array(success)}


def smoothed(run: dict[str, Any], grid: np.ndarray, window: int, key: str = "return") -> np.ndarray:
    """Mean of the last ``window`` episodes finished by each grid step.

    NaN before the run has 10 episodes (too noisy) and after its last episode (a run
    stopped early, or still going, is not drawn as if it had stayed flat).
    """
    values = run[key]
    cumulative = np.concatenate([[0.0], np.cumsum(values)])
    out = np.full(len(grid), np.nan)
    last = int(run["env_step"].max(initial=0))
    for i, g in enumerate(grid):
        n = int(np.searchsorted(run["env_step"], g, side="right"))
        if n >= min(window, 10) and g <= last + 40:  # 40: the longest episode (duration 40 s at 1 Hz)
            lo = max(0, n - window)
            out[i] = (cumulative[n] - cumulative[lo]) / (n - lo)
    return out


def find_runs(paths: list[str | Path]) -> list[Path]:
    """Run directories (holding run.json and curve.csv) at or under ``paths``."""
    found: list[Path] = []
    for p in map(Path, paths):
        if (p / "run.json").exists() and (p / "curve.csv").exists():
            found.append(p)
        elif p.is_dir():
            found.extend(sorted(q.parent for q in p.rglob("run.json") if (q.parent / "curve.csv").exists()))
    return sorted(set(found))


def plot_curves(paths: list[str | Path], out: str | Path, window: int = 50, points: int = 100,
                key: str = "return", max_steps: int | None = None, title: str = "") -> Path:
    """Draw every run found under ``paths`` into ``out`` (PNG); ``max_steps`` cuts the x axis (a common budget)."""
    from mtd_ros.views.plots import legend_outside, plt, save_figure

    runs = [read_run(d) for d in find_runs(paths)]
    if not runs:
        raise ValueError(f"no training runs (run.json + curve.csv) under {', '.join(map(str, paths))}")
    tasks = [t for t in TASKS if any(r["task"] == t for r in runs)]
    fig, axes = plt.subplots(1, len(tasks), figsize=(5 * len(tasks), 4.4), squeeze=False, layout="constrained")
    for ax, task, letter in zip(axes[0], tasks, "abc"):
        task_runs = [r for r in runs if r["task"] == task]
        horizon = max(int(r["env_step"].max(initial=0)) for r in task_runs) or 1
        if max_steps:
            horizon = min(horizon, max_steps)
        grid = np.linspace(horizon / points, horizon, points)
        algos = [a for a in ALGO_ORDER if any(r["algo"] == a for r in task_runs)]
        for algo in algos:
            curves = np.array([smoothed(r, grid, window, key) for r in task_runs if r["algo"] == algo])
            with warnings.catch_warnings():  # grid points before any run's first episode are NaN
                warnings.simplefilter("ignore", RuntimeWarning)
                mean = np.nanmean(curves, axis=0)
            label = f"{ALGO_LABELS.get(algo, algo)} ({len(curves)} seed{'s' if len(curves) > 1 else ''})"
            line, = ax.plot(grid, mean, label=label)
            if len(curves) > 1:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)
                    lo, hi = np.nanmin(curves, axis=0), np.nanmax(curves, axis=0)
                ax.fill_between(grid, lo, hi, color=line.get_color(), alpha=0.2)
        ax.set_title(f"({letter}) {task}")
        ax.set_xlabel("env steps")
    legend_outside(fig, axes[0])
    axes[0][0].set_ylabel(f"mean episode {'return' if key == 'return' else 'success'} (last {window} episodes)")
    return save_figure(fig, out, title)
