"""Decision latency of any policies, side by side: the wall time of each ``act`` while it drives its own episodes.

    .venv/bin/python bench/decision_latency.py --policy rule_map expert gpt --episodes 5

Batch 1, one thread, on highway-env (seeds from ``--seed``, away from the reported ones). Each policy drives the
same episode plan in-process; every ``act`` is timed, wall clock and the thread's CPU time (which other jobs on a
shared machine inflate less). The policies take turns episode by episode, so that they see the same load. Prints
p50 / p99 / mean per policy and the ratio of each p50 to the first policy's.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.gpt_latency import stats  # noqa: E402
from mtd_ros.core.scenario import ScenarioConfig  # noqa: E402
from mtd_ros.core.tasks import TASKS  # noqa: E402
from mtd_ros.policies.base import PolicySpec, set_torch_threads  # noqa: E402
from mtd_ros.sim.simulation import Simulation, episode_plan  # noqa: E402


def drive(policy, sim: Simulation, spec, wall: list[float], cpu: list[float]) -> None:
    policy.reset(spec.task, spec.seed)
    obs = sim.start(spec.episode, spec.task, spec.seed)
    while not obs.done:
        t, c = time.perf_counter(), time.thread_time()
        action = int(policy.act(obs))
        cpu.append(1e3 * (time.thread_time() - c))
        wall.append(1e3 * (time.perf_counter() - t))
        obs = sim.step(action)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", nargs="+", default=["rule_map", "expert", "gpt"])
    parser.add_argument("--tasks", nargs="+", choices=TASKS, default=list(TASKS))
    parser.add_argument("--episodes", type=int, default=5, help="per task")
    parser.add_argument("--seed", type=int, default=600)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--json", help="write the figures to this file")
    args = parser.parse_args(argv)
    set_torch_threads(args.threads)
    sims = {spec: Simulation(ScenarioConfig()) for spec in args.policy}
    policies = {spec: PolicySpec.parse(spec).build(sims[spec]) for spec in args.policy}
    wall = {spec: [] for spec in args.policy}
    cpu = {spec: [] for spec in args.policy}
    for episode in episode_plan(args.tasks, args.episodes, args.seed):
        for spec in args.policy:
            drive(policies[spec], sims[spec], episode, wall[spec], cpu[spec])
    rows = {spec: {"wall_ms": stats(wall[spec]), "cpu_ms": stats(cpu[spec])} for spec in args.policy}
    base = rows[args.policy[0]]["wall_ms"]["p50"]
    print(f"decision latency, ms (batch 1, {args.threads} thread(s), {args.episodes} episodes per task, "
          f"seeds {args.seed}..)")
    print(f"{'policy':<40} {'n':>6} {'p50':>8} {'p99':>8} {'mean':>8} {'cpu p50':>8} {'cpu p99':>8} {'x p50':>7}")
    for spec, r in rows.items():
        w, c = r["wall_ms"], r["cpu_ms"]
        print(f"{spec:<40} {w['n']:>6} {w['p50']:>8.3f} {w['p99']:>8.3f} {w['mean']:>8.3f} {c['p50']:>8.3f} "
              f"{c['p99']:>8.3f} {w['p50'] / base:>7.2f}")
    if args.json:
        command = "bench/decision_latency.py " + " ".join(sys.argv[1:] if argv is None else argv)
        with open(args.json, "w") as f:
            json.dump({"command": command, "seed": args.seed, "episodes": args.episodes, "threads": args.threads,
                       "rows": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
