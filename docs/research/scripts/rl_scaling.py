"""[rl]'s scaling figure: highway-env success per task against twin-PPO env steps, from scratch and warm.

usage: python docs/research/scripts/rl_scaling.py [--runs runs/rl] [--results docs/results/rl]
Reads the scaling points that ``rl_twin.sh curve`` wrote (``curve_TASK_RUN_STEP.json``, 100 episodes on seeds
43000-43099 each) and each snapshot's training wall time (its ``training.wall_s``), and writes
``scaling.json`` (the points) and ``docs/figures/rl_scaling.png``.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

TASKS = ("left", "straight", "right")
CURVE = re.compile(r"curve_(\w+?)_(warm|scratch)_(\d+)\.json$")


def points(results: Path, runs: Path) -> list[dict]:
    rows = []
    for path in sorted(results.glob("curve_*.json")):
        m = CURVE.search(path.name)
        if not m:
            continue
        task, run, step = m.group(1), m.group(2), int(m.group(3))
        (summary,) = json.loads(path.read_text())["summary"].values()
        row = summary[task]
        snapshot = runs / f"{task}_{run}" / "checkpoints" / f"step_{step}.json"
        wall = 0.0 if step == 0 else None
        if snapshot.exists():
            wall = json.loads(snapshot.read_text())["training"]["wall_s"]
        rows.append({"task": task, "run": run, "env_steps": step, "episodes": row["n"],
                     "success": row["arrived"]["rate"], "success_ci95": row["arrived"]["ci95"],
                     "crash": row["crashed"]["rate"], "train_wall_s": wall, "result": path.name})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=Path, default=Path("runs/rl"))
    parser.add_argument("--results", type=Path, default=Path("docs/results/rl"))
    parser.add_argument("--png", type=Path, default=Path("docs/figures/rl_scaling.png"))
    args = parser.parse_args()
    rows = points(args.results, args.runs)
    old = args.results / "scaling.json"
    if old.exists():  # keep the wall times of snapshots whose run folder is gone
        walls = {(r["task"], r["run"], r["env_steps"]): r["train_wall_s"] for r in json.loads(old.read_text())}
        for r in rows:
            if r["train_wall_s"] is None:
                r["train_wall_s"] = walls.get((r["task"], r["run"], r["env_steps"]))
    old.write_text(json.dumps(rows, indent=1) + "\n")
    tasks = [t for t in TASKS if any(r["task"] == t for r in rows)]
    fig, axes = plt.subplots(1, len(tasks), figsize=(4 * len(tasks), 3.6), sharey=True, squeeze=False)
    axes = axes[0]
    for ax, task in zip(axes, tasks):
        for run, style in (("scratch", "o--"), ("warm", "s-")):
            rs = sorted((r for r in rows if r["task"] == task and r["run"] == run), key=lambda r: r["env_steps"])
            start = [r for r in rs if r["env_steps"] == 0]  # the warm start itself: a line, the x axis is log
            if start:
                ax.axhline(100 * start[0]["success"], color="grey", ls=":", label="warm start (0 twin steps)")
            rs = [r for r in rs if r["env_steps"] > 0]
            if not rs:
                continue
            x = [r["env_steps"] for r in rs]
            y = [100 * r["success"] for r in rs]
            err = [[100 * (r["success"] - r["success_ci95"][0]) for r in rs],
                   [100 * (r["success_ci95"][1] - r["success"]) for r in rs]]
            ax.errorbar(x, y, yerr=err, fmt=style, capsize=3, label=f"PPO {run}")
        ax.set_xscale("log")
        ax.set_title(task)
        ax.set_xlabel("twin env steps")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("highway-env success % (seeds 43000-43099)")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(args.png, dpi=110)
    for r in rows:
        print(f"{r['task']:>8} {r['run']:>7} {r['env_steps']:>9}  success {100 * r['success']:5.1f} %  "
              f"crash {100 * r['crash']:5.1f} %  train {r['train_wall_s']} s")
    print(f"wrote {old} and {args.png}")


if __name__ == "__main__":
    main()
