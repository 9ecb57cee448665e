"""Markdown tables for docs/experts.md from ``mtd evaluate --json`` files.

    python -m mtd_ros.experts.report runs/eval/*.json

One row per (policy, task): success % with its 95 % Wilson interval, crash %,
timeout %, mean return and length, and the episodes and seeds it was measured on.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def describe(label: str, task: str | None = None) -> str:
    """``expert:left=runs/x,...`` -> ``ppo-attention, 4000 steps (runs/x)``; other labels as they are."""
    name, _, rest = label.partition(":")
    if name != "expert":
        return f"`{label}`"
    from mtd_ros.experts.model import resolve

    params = dict(item.partition("=")[::2] for item in rest.replace(":", ",").split(",") if "=" in item)
    paths = [params[t] for t in ((task,) if task in params else ("left", "straight", "right")) if t in params]
    if not paths:
        return "PPO-Attention (shipped)" if "directory" not in params else f"`{label}`"
    if not resolve(paths[0]).exists():  # a results file read where its runs/ directory is not
        return f"`{label}`"
    config = json.loads(resolve(paths[0]).read_text())
    training = config["training"]
    warm = training.get("warm_start")
    if warm:
        return (f"{config['algo']}, cloned from {warm['steps']} `{warm['teacher']}` steps + "
                f"{training['env_steps_done']} PPO steps (`{paths[0]}`)")
    return f"{config['algo']}, {training['env_steps_done']} steps (`{paths[0]}`)"


def markdown_table(paths: list[str | Path]) -> str:
    lines = ["| policy | task | episodes (seeds) | success % [95 % CI] | crash % | timeout % | return | length "
             "| actions slow / cruise / speed up % |",
             "|---|---|---|---|---|---|---|---|---|"]
    for path in paths:
        doc = json.loads(Path(path).read_text())
        seeds = f"{doc['seed']}..{doc['seed'] + doc['episodes'] - 1}"
        for label, summary in doc["summary"].items():
            for task, row in summary.items():
                s = row["arrived"]
                timeout = row["timeout"]["rate"] + row["decision_timeout"]["rate"]
                actions = [a for e in doc.get("episodes_detail", {}).get(label, []) if e["task"] == task
                           for a in e["actions"]]
                shares = " / ".join(f"{100 * actions.count(a) / len(actions):.0f}" for a in range(3)) if actions else "-"
                lines.append(
                    f"| {describe(label, task)} | {task} | {row['n']} ({seeds}) | {100 * s['rate']:.0f} "
                    f"[{100 * s['ci95'][0]:.0f}, {100 * s['ci95'][1]:.0f}] | {100 * row['crashed']['rate']:.0f} | "
                    f"{100 * timeout:.0f} | {row['mean_return']:.2f} | {row['mean_length']:.1f} | {shares} |"
                )
    return "\n".join(lines)


if __name__ == "__main__":
    print(markdown_table(sys.argv[1:]))
