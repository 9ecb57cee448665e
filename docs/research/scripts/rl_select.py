"""Choose a snapshot (twin PPO, or a GPT's): the most successful on the tuning seeds, fewer crashes breaking a tie.

TASK "mean" ranks by the mean over the tasks in each result.
usage: python docs/research/scripts/rl_select.py TASK runs/rl/select/left_warm_*.json [--top K] [--json OUT]
Prints one line per snapshot (best first), or with --top K only the K best snapshots' step numbers; --json also
writes the ranking (step, success, crash, episodes) to OUT.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path


def rates(path: Path, task: str) -> tuple[float, float, int]:
    doc = json.loads(path.read_text())
    (summary,) = doc["summary"].values()
    rows = list(summary.values()) if task == "mean" else [summary[task]]
    return (sum(r["arrived"]["rate"] for r in rows) / len(rows), sum(r["crashed"]["rate"] for r in rows) / len(rows),
            sum(r["n"] for r in rows))


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("task")
    parser.add_argument("results", nargs="+", type=Path)
    parser.add_argument("--top", type=int, default=0)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    rows = []
    for path in args.results:
        step = int(re.search(r"_(\d+)\.json$", path.name).group(1))
        rows.append((*rates(path, args.task), step, path))
    rows.sort(key=lambda r: (-r[0], r[1], r[3]))
    if args.json:
        args.json.write_text(json.dumps([{"env_steps": step, "success": success, "crash": crash, "episodes": n,
                                          "result": str(path)} for success, crash, n, step, path in rows],
                                        indent=1) + "\n")
    if args.top:
        print(" ".join(str(r[3]) for r in rows[:args.top]))
        return
    for success, crash, n, step, path in rows:
        print(f"{step:>8}  success {success:6.1%}  crash {crash:6.1%}  n {n}  {path}")


if __name__ == "__main__":
    main()
