"""How fast is the twin? Decision steps/s of ``TwinBatch`` at B = 1, 64, 1024 against highway-env, one core.

    .venv/bin/python bench/twin_speed.py                 # ~10 minutes on an idle core
    .venv/bin/python bench/twin_speed.py --quick

Both sides play random actions on the left task and start a new episode whenever one ends (resets
are counted: a reset costs highway-env and the twin 3 s of warm-up frames). highway-env runs with
the fast road (``make_env``'s default). The sides alternate in ``--rounds`` rounds of ``--seconds``
each, so that both see the same load; the figure is the median round. Also printed: the memory
per episode of the batch (tracemalloc's peak over one step, divided by B) and where a B = 1024
step spends its time (cProfile, the largest shares), the imagined check's ms per checked decision with
64 futures on the twin beside the shipped check's 6 on highway-env (the same states), and how long a
10,000-episode evaluation of ``rule`` on the twin takes.
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import statistics
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.common import Row, write_rows
from mtd_ros.twin.batch import TwinBatch

GOAL = 100.0  # x highway-env at B = 1024


def highway_rate(seconds: float, seed: int) -> float:
    from mtd_ros.sim.env import make_env

    env = make_env("left")
    rng = np.random.default_rng(seed)
    steps, t0 = 0, time.perf_counter()
    env.reset(seed=seed)
    while time.perf_counter() - t0 < seconds:
        _, _, terminated, truncated, _ = env.step(int(rng.integers(3)))
        steps += 1
        if terminated or truncated:
            seed += 1
            env.reset(seed=seed)
    return steps / (time.perf_counter() - t0)


def twin_rate(batch: int, seconds: float, seed: int) -> float:
    twin = TwinBatch(batch, "left")
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    twin.reset(seed + np.arange(batch))
    next_seed, steps = seed + batch, 0
    while time.perf_counter() - t0 < seconds:
        result = twin.step(rng.integers(0, 3, batch))
        steps += batch
        done = np.flatnonzero(result.terminated | result.truncated)
        if len(done):
            twin.reset(next_seed + np.arange(len(done)), rows=done)
            next_seed += len(done)
    return steps / (time.perf_counter() - t0)


def check_latency(episodes: int, seed: int, futures: int) -> tuple[list[float], list[float]]:
    """ms per checked decision of the imagined check on the twin (``futures`` futures) and on highway-env (its
    shipped 6), on the same states: episodes driven by the highway check, the twin one asked beside it."""
    from mtd_ros.core.tasks import TASKS
    from mtd_ros.policies import make_policy
    from mtd_ros.sim.simulation import Simulation

    checks = {"twin": make_policy("imagined", backend="twin", futures=futures), "highway": make_policy("imagined")}
    times: dict[str, list[float]] = {"twin": [], "highway": []}
    sim = Simulation()
    for k in range(episodes):
        for task in TASKS:
            obs = sim.start(k, task, seed + k)
            for check in checks.values():
                check.reset(task, seed + k)
            while not obs.done:
                actions = {}
                for name, check in checks.items():
                    before, t0 = check.checked, time.perf_counter()
                    actions[name] = check.act(obs)
                    if check.checked > before:
                        times[name].append(1e3 * (time.perf_counter() - t0))
                obs = sim.step(actions["highway"])
    return times["twin"], times["highway"]


def rule_evaluation_seconds(episodes: int, seed: int) -> float:
    from mtd_ros.core.tasks import TASKS
    from mtd_ros.eval.evaluation import evaluate
    from mtd_ros.policies.base import PolicySpec

    per_task = -(-episodes // len(TASKS))
    t0 = time.perf_counter()
    evaluate(PolicySpec.parse("rule"), list(TASKS), per_task, seed, None, 1, progress=False, backend="twin",
             batch=1024)
    return time.perf_counter() - t0


def memory_per_episode(batch: int) -> float:
    twin = TwinBatch(batch, "left")
    twin.reset(np.arange(batch))
    twin.step(np.ones(batch, dtype=int))
    tracemalloc.start()
    twin.step(np.ones(batch, dtype=int))
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    state = sum(a.nbytes for a in vars(twin.state).values()) + twin.draws.uniform.nbytes + twin.draws.normal.nbytes
    return (peak + state) / batch


def profile(batch: int, steps: int) -> list[tuple[str, float]]:
    twin = TwinBatch(batch, "left")
    twin.reset(np.arange(batch))
    rng = np.random.default_rng(0)
    profiler = cProfile.Profile()
    profiler.enable()
    for _ in range(steps):
        twin.step(rng.integers(0, 3, batch))
    profiler.disable()
    stats = pstats.Stats(profiler).stats
    total = sum(s[2] for s in stats.values())
    top = sorted(((f"{Path(k[0]).stem}.{k[2]}", s[2] / total) for k, s in stats.items()), key=lambda x: -x[1])
    return top[:8]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 64, 1024])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=8.0, help="per side and round")
    parser.add_argument("--check-episodes", type=int, default=1, help="per task, for the imagined check's latency")
    parser.add_argument("--futures", type=int, default=64, help="futures of the imagined check on the twin")
    parser.add_argument("--eval-episodes", type=int, default=10_000, help="of rule, on the twin (batch 1024)")
    parser.add_argument("--quick", action="store_true", help="one short round at B = 1 and 64")
    parser.add_argument("--json", help="write the rows here (for python -m bench)")
    args = parser.parse_args()
    if args.quick:
        args.batches, args.rounds, args.seconds, args.eval_episodes, args.futures = [1, 64], 1, 2.0, 90, 8
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    rates: dict[str, list[float]] = {"highway": [], **{str(b): [] for b in args.batches}}
    for r in range(args.rounds):
        rates["highway"].append(highway_rate(args.seconds, 1000 * r))
        for b in args.batches:
            rates[str(b)].append(twin_rate(b, args.seconds, 1000 * r))
        print(f"round {r + 1}: " + ", ".join(f"{k} {v[-1]:.0f}" for k, v in rates.items()), flush=True)
    base = statistics.median(rates["highway"])
    rows = []
    for b in args.batches:
        ours = statistics.median(rates[str(b)])
        goal = f">= {GOAL:.0f}x" if b == 1024 else "-"
        rows.append(Row(f"twin decision steps/s, B = {b} (highway-env with fast road beside it)", ours, base,
                        "steps/s", ours / base, goal, ours / base >= GOAL if b == 1024 else None))
    biggest = max(args.batches)
    rows.append(Row(f"twin memory per episode, B = {biggest}", memory_per_episode(biggest) / 1024, None, "KiB",
                    None, "-", None))
    twin_ms, highway_ms = check_latency(args.check_episodes, 900, args.futures)
    if twin_ms and highway_ms:
        ours, base = statistics.median(twin_ms), statistics.median(highway_ms)
        rows.append(Row(f"imagined check on the twin, {args.futures} futures: p50 ms per checked decision "
                        f"({len(twin_ms)} checks; highway-env's 6 futures beside it)", ours, base, "ms", ours / base,
                        "<= 20 ms", ours <= 20.0))
    seconds = rule_evaluation_seconds(args.eval_episodes, 40_000)
    rows.append(Row(f"{args.eval_episodes}-episode evaluation of rule on the twin (batch 1024)", seconds, None, "s",
                    None, "< 60 s", seconds < 60.0))
    where = profile(biggest, 2 if args.quick else 5)
    print(f"where a B = {biggest} step spends its time: " + ", ".join(f"{n} {s:.0%}" for n, s in where))
    write_rows(args.json, rows, {"rates": rates, "profile": where})
    return 0


if __name__ == "__main__":
    sys.exit(main())
