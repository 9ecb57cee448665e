"""Markdown tables for docs/experts.md from ``mtd evaluate --json`` files.

    python -m mtd_ros.experts.report runs/eval/*.json

One row per (policy, task): success % with its 95 % Wilson interval, crash %,
timeout %, mean return and length, and the episodes and seeds it was measured on.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def markdown_table(paths: list[str | Path]) -> str:
    lines = ["| policy | task | episodes (seeds) | success % [95 % CI] | crash % | timeout % | return | length |",
             "|---|---|---|---|---|---|---|---|"]
    for path in paths:
        doc = json.loads(Path(path).read_text())
        seeds = f"{doc['seed']}..{doc['seed'] + doc['episodes'] - 1}"
        for label, summary in doc["summary"].items():
            for task, row in summary.items():
                s = row["arrived"]
                timeout = row["timeout"]["rate"] + row["decision_timeout"]["rate"]
                lines.append(
                    f"| `{label}` | {task} | {row['n']} ({seeds}) | {100 * s['rate']:.0f} "
                    f"[{100 * s['ci95'][0]:.0f}, {100 * s['ci95'][1]:.0f}] | {100 * row['crashed']['rate']:.0f} | "
                    f"{100 * timeout:.0f} | {row['mean_return']:.2f} | {row['mean_length']:.1f} |"
                )
    return "\n".join(lines)


if __name__ == "__main__":
    print(markdown_table(sys.argv[1:]))
