"""Collection throughput: `mtd-launch collect` with one and with two pairs against the same policy in-process.

    .venv/bin/python bench/collect_throughput.py --policy random:seed=1 --episodes 4

Runs, one after the other on the same episodes (tasks x ``--episodes``, seeds from
``--seed``): the policy stepped in-process (``mtd evaluate``'s loop, one process),
then ``mtd-launch collect --pairs 1`` and ``--pairs 2`` (simulator, decision and
recorder processes over DDS, bags written). Wall time includes the stack's start-up;
prints episodes/s of each and the ratios. Nothing else should run beside it.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from mtd_ros.evaluation import evaluate
from mtd_ros.tasks import TASKS


def collect(policy: str, episodes: int, seed: int, pairs: int, folder: Path) -> float:
    cmd = [sys.executable, "-m", "mtd_ros_nodes.launcher", "collect", "--policy", policy, "--episodes",
           str(episodes), "--seed", str(seed), "--pairs", str(pairs), "--bag-dir", str(folder)]
    t0 = time.perf_counter()
    run = subprocess.run(cmd, capture_output=True, text=True)
    if run.returncode:
        raise SystemExit(f"collect --pairs {pairs} failed:\n{run.stdout[-2000:]}\n{run.stderr[-2000:]}")
    return time.perf_counter() - t0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--policy", default="random:seed=1")
    parser.add_argument("--episodes", type=int, default=4, help="per task")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    n = args.episodes * len(TASKS)
    t0 = time.perf_counter()
    evaluate(args.policy, TASKS, args.episodes, args.seed, progress=False)
    seconds = {"in-process": time.perf_counter() - t0}
    with tempfile.TemporaryDirectory() as tmp:
        for pairs in (1, 2):
            seconds[f"collect --pairs {pairs}"] = collect(args.policy, args.episodes, args.seed, pairs,
                                                          Path(tmp) / f"p{pairs}")
    base = n / seconds["in-process"]
    print(f"{n} episodes of {args.policy}, seeds from {args.seed}")
    for name, s in seconds.items():
        print(f"{name:<18} {s:7.1f} s  {n / s:6.2f} episodes/s  {n / s / base:5.2f}x in-process")
    print(f"two pairs / one pair: {seconds['collect --pairs 1'] / seconds['collect --pairs 2']:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
