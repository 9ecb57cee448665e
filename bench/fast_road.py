"""Is the fast road exact, and how much faster is it? Stock highway-env road classes against ``mtd_ros.sim.fast_road``.

    .venv/bin/python bench/fast_road.py --episodes 20

For every task and seed, runs the same episode (same env seed, same random
actions) on ``make_env(..., fast_road=False)`` and ``fast_road=True``, one right
after the other so that both see the same machine load, and compares their
``trace_episode`` traces (observations, rewards, outcomes, every vehicle's state
and lane after every step). Prints env steps/s for each side, the ratio, and how
many episodes were identical; exits 1 if any was not.
"""

from __future__ import annotations

import argparse
import sys
import time

from tqdm import tqdm

from mtd_ros.core.tasks import TASKS
from mtd_ros.sim.env import ScenarioConfig, make_env
from mtd_ros.sim.fast_road import trace_episode


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=20, help="per task")
    parser.add_argument("--seed", type=int, default=0, help="first env seed")
    args = parser.parse_args()
    envs = {fast: {task: make_env(task, ScenarioConfig(), fast_road=fast) for task in TASKS} for fast in (False, True)}
    seconds = {False: 0.0, True: 0.0}
    steps = {False: 0, True: 0}
    mismatched = []
    plan = [(task, args.seed + i) for i in range(args.episodes) for task in TASKS]
    for task, seed in tqdm(plan, unit="episode pair"):
        traces = {}
        for fast in (False, True):
            t0 = time.perf_counter()
            traces[fast], n = trace_episode(envs[fast][task], seed, action_seed=seed)
            seconds[fast] += time.perf_counter() - t0
            steps[fast] += n
        if traces[False] != traces[True]:
            mismatched.append((task, seed))
    rate = {fast: steps[fast] / seconds[fast] for fast in (False, True)}
    print(f"stock road : {steps[False]} env steps, {rate[False]:.1f} steps/s")
    print(f"fast road  : {steps[True]} env steps, {rate[True]:.1f} steps/s  ({rate[True] / rate[False]:.2f}x stock)")
    print(f"identical  : {len(plan) - len(mismatched)}/{len(plan)} episodes")
    for task, seed in mismatched:
        print(f"  MISMATCH {task} seed {seed}")
    return 1 if mismatched else 0


if __name__ == "__main__":
    sys.exit(main())
