"""Two simulator / decision pairs on 2 cores against one: `mtd-launch collect --pairs 2` and `--pairs 1`.

    .venv/bin/python bench/collect_throughput.py --policy random:seed=1 --episodes 4 [--quick] [--json out.json]

Runs the same episodes (``--tasks`` x ``--episodes``, seeds from ``--seed``) with
``collect --pairs 1``, then ``--pairs 2``, then ``--pairs 1`` again (the baseline is
the mean of the two, so a change of load shows on both sides), each a launch of
simulator, decision and recorder processes per pair with bags written. Throughput
is decision steps (read from the bags) over the span from the first simulator's
"peers connected" to the last one's "done" (start-up apart); the wall time of the
whole command, start-up included, and the CPU time of all its processes are shown
beside it. Two pairs can reach 2x only with two idle cores: say what ran beside it.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.common import Row, child_env, children_cpu, write_rows  # noqa: E402
from mtd_ros.bag import episode_events  # noqa: E402
from mtd_ros.core.tasks import TASKS  # noqa: E402

GOAL = 1.8
SIM_LINE = re.compile(r"^\[simulator\d*\] \[INFO\] \[(\d+\.\d+)\] \[[^\]]*\]: (peers connected|done:)")


def collect(policy: str, tasks: list[str], episodes: int, seed: int, pairs: int, folder: Path) -> dict[str, float]:
    cmd = [sys.executable, "-m", "mtd_ros_nodes.launcher", "collect", "--policy", policy, "--tasks", *tasks,
           "--episodes", str(episodes), "--seed", str(seed), "--pairs", str(pairs), "--bag-dir", str(folder)]
    t0, cpu = time.perf_counter(), children_cpu()
    run = subprocess.run(cmd, capture_output=True, text=True, env=child_env(), timeout=3600)
    wall = time.perf_counter() - t0
    if run.returncode:
        raise SystemExit(f"collect --pairs {pairs} failed:\n{run.stdout[-2000:]}\n{run.stderr[-2000:]}")
    starts, dones = [], []
    for line in run.stdout.splitlines():
        match = SIM_LINE.match(line)
        if match:
            (starts if match.group(2) == "peers connected" else dones).append(float(match.group(1)))
    bags = [folder] if pairs == 1 else sorted(folder.glob("pair*"))
    ends = [e for bag in bags for e in episode_events(bag) if e["event"] == "end"]
    if len(starts) != pairs or len(dones) != pairs:
        raise SystemExit(f"collect --pairs {pairs}: expected {pairs} start and done lines in:\n{run.stdout[-3000:]}")
    return {"span": max(dones) - min(starts), "steps": sum(e["length"] for e in ends), "episodes": len(ends),
            "wall": wall, "cpu": children_cpu() - cpu}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--policy", default="random:seed=1")
    parser.add_argument("--tasks", nargs="+", default=None, choices=TASKS, help="default: all (quick: left)")
    parser.add_argument("--episodes", type=int, default=None, help="per task (default 4, quick 2)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="2 episodes of left")
    parser.add_argument("--json", help="write the table rows to this file")
    args = parser.parse_args(argv)
    tasks = args.tasks or (["left"] if args.quick else list(TASKS))
    episodes = args.episodes or (2 if args.quick else 4)
    runs: dict[str, dict[str, float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, pairs in (("one pair", 1), ("two pairs", 2), ("one pair again", 1)):
            runs[name] = collect(args.policy, tasks, episodes, args.seed, pairs, Path(tmp) / name.replace(" ", "_"))
    for name, r in runs.items():
        print(f"{name:<15} {r['episodes']:3.0f} episodes {r['steps']:5.0f} steps in {r['span']:6.2f} s "
              f"({r['steps'] / r['span']:6.1f} steps/s); wall {r['wall']:5.1f} s, CPU {r['cpu']:5.1f} s")
    one = {k: (runs["one pair"][k] + runs["one pair again"][k]) / 2 for k in runs["one pair"]}
    two = runs["two pairs"]
    ratio = (two["steps"] / two["span"]) / (one["steps"] / one["span"])
    rows = [Row("two simulator/decision pairs (collect --pairs 2), decision steps/s", two["steps"] / two["span"],
                one["steps"] / one["span"], "steps/s", ratio, f"≥ {GOAL:g}x one pair", ratio >= GOAL,
                note=f"{two['steps']:.0f} steps; with start-up (wall) {one['wall'] / two['wall']:.2f}x; CPU s per "
                     f"step two pairs {two['cpu'] / two['steps'] * 1e3:.0f} ms, one pair "
                     f"{one['cpu'] / one['steps'] * 1e3:.0f} ms (all processes, start-up included)")]
    write_rows(args.json, rows, {"runs": runs})
    return 0


if __name__ == "__main__":
    sys.exit(main())
