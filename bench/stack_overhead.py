"""What does the ROS 2 stack cost? Lockstep `mtd-launch drive` against in-process evaluation of the same plan.

    .venv/bin/python bench/stack_overhead.py --policy random:seed=1 --episodes 3 [--quick] [--json out.json]

Runs the plan (``--episodes`` per task, seeds from ``--seed``) several ways, one
after the other: in this process exactly as ``mtd evaluate --workers 1`` does
(``run_episode`` over ``episode_plan``), then ``mtd-launch drive --no-record``
and ``mtd-launch drive`` with a bag, then in-process once more (the baseline is
the in-process runs before and after each launch, so that a change of load during
the run shows on both sides; ``--repeats`` launches with a bag, each followed by
an in-process run). ``--quick``: one episode of ``left``, in-process and with a
bag only. The launcher runs its recorder either way
(``--no-record`` only puts the bag in a temporary folder), so the two launch
columns differ by where the bag goes. A launch run is timed by the simulator's
own log stamps, from "peers connected, starting" to "done" (process start-up is
shown apart as wall time). Prints episodes/s and decision steps/s with their
ratio to in-process, checks that every run gave the same episodes, and the
decision node's median and p99 ``latency_ms`` from the bag next to the
in-process ``policy.act`` time. CPU time is shown beside wall time: this
process's for in-process, every launched process's (start-up included) for a
launch. Runs on loopback in a DDS domain of its own.

Then the shipped ``gpt`` (``--gpt-episodes`` per task, 0: not), launched with a bag and run
in-process on the same plan: the decision node's own part, from taking the observation to
publishing the action (its ``latency_ms``: decode, checks, the policy's ``act``, encode), p50 /
p99, next to the in-process ``act`` alone.
"""

from __future__ import annotations

import os
import sys

if __package__ in (None, ""):
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import argparse  # noqa: E402
import json  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass, field  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from bench.common import Row, SimulatorLog, child_env, children_cpu, write_rows  # noqa: E402
from mtd_ros import bag  # noqa: E402
from mtd_ros.core.scenario import ScenarioConfig  # noqa: E402
from mtd_ros.core.tasks import TASKS  # noqa: E402
from mtd_ros.eval.evaluation import run_episode  # noqa: E402
from mtd_ros.policies.base import PolicySpec
from mtd_ros.sim.simulation import Simulation, episode_plan  # noqa: E402

GOAL = 0.90


@dataclass
class Run:
    seconds: float
    """from the first observation to the last episode end"""
    episodes: list[tuple[int, str, int, str, int]]
    """(episode, task, seed, outcome, length)"""
    wall: float = float("nan")
    """the whole command, start-up included"""
    cpu: float = float("nan")
    """CPU seconds: this process's (in-process) or every launched process's, start-up included"""
    latency_ms: list[float] = field(default_factory=list)
    times: int = 1
    """runs of the plan this one adds up (``merged``)"""

    @property
    def steps(self) -> int:
        return sum(e[-1] for e in self.episodes) * self.times


class TimedPolicy:
    """A policy whose ``act`` calls are timed."""

    def __init__(self, policy) -> None:
        self.policy, self.name, self.latency_ms = policy, policy.name, []

    def reset(self, task: str, seed: int) -> None:
        self.policy.reset(task, seed)

    def act(self, obs) -> int:
        start = time.perf_counter()
        action = self.policy.act(obs)
        self.latency_ms.append((time.perf_counter() - start) * 1000.0)
        return action


def in_process(policy: str, tasks: list[str], episodes: int, seed: int) -> Run:
    sim = Simulation(ScenarioConfig())
    timed = TimedPolicy(PolicySpec.parse(policy).build(sim))
    sim.prepare(tasks[:1])  # as the simulator node: the first env before its run, the others in it
    start, cpu = time.perf_counter(), time.process_time()
    results = [run_episode(timed, sim, spec) for spec in episode_plan(tasks, episodes, seed)]
    seconds = time.perf_counter() - start
    return Run(seconds, [(r.episode, r.task, r.seed, r.outcome, r.length) for r in results],
               cpu=time.process_time() - cpu, latency_ms=timed.latency_ms)


def launch(policy: str, tasks: list[str], episodes: int, seed: int, folder: Path | None) -> Run:
    cmd = [sys.executable, "-m", "mtd_ros_nodes.launcher", "drive", "--policy", policy, "--tasks", *tasks,
           "--episodes", str(episodes), "--seed", str(seed)]
    cmd += ["--bag-dir", str(folder)] if folder else ["--no-record"]
    start, cpu = time.perf_counter(), children_cpu()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=child_env(), timeout=1800)
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} exited with {proc.returncode}:\n{proc.stdout}\n{proc.stderr}")
    log = SimulatorLog()
    for line in proc.stdout.splitlines():
        log.feed(line)
    if not log.complete:
        raise RuntimeError(f"no start and done lines from the simulator in:\n{proc.stdout}")
    run = Run(log.seconds, log.episodes, wall, children_cpu() - cpu)
    if folder:
        run.latency_ms = [json.loads(m.text())["latency_ms"] for m in bag.read_messages(folder, ["/mtd/action"])]
    return run


def merged(runs: list[Run]) -> Run:
    """Repeated runs of one plan as one: seconds and CPU time added, latencies pooled (episodes must agree)."""
    episodes = runs[0].episodes if all(r.episodes == runs[0].episodes for r in runs) else []
    return Run(sum(r.seconds for r in runs), episodes, sum(r.wall for r in runs), sum(r.cpu for r in runs),
               [x for r in runs for x in r.latency_ms], len(runs))


def percentiles(values: list[float]) -> str:
    if not values:
        return "-"
    return f"median {np.median(values):.3f} ms, p99 {np.percentile(values, 99):.3f} ms"


def format_table(runs: dict[str, Run]) -> str:
    base = runs["in-process"]
    width = max(len(name) for name in runs) + 2
    lines = ["".join([f"{'':<24}", *(f"{name:>{width}}" for name in runs)])]

    def row(label: str, cell) -> None:
        lines.append("".join([f"{label:<24}", *(f"{cell(run):>{width}}" for run in runs.values())]))

    row("runs of the plan", lambda r: str(r.times))
    row("episodes", lambda r: str(len(r.episodes) * r.times))
    row("decision steps", lambda r: str(r.steps))
    row("run s", lambda r: f"{r.seconds:.2f}")
    row("wall s (with start-up)", lambda r: "-" if np.isnan(r.wall) else f"{r.wall:.1f}")
    row("CPU s", lambda r: f"{r.cpu:.2f}")
    row("episodes/s", lambda r: f"{len(r.episodes) / r.seconds:.2f}")
    row("decision steps/s", lambda r: f"{r.steps / r.seconds:.1f}")
    row("steps/s / in-process", lambda r: f"{(r.steps / r.seconds) / (base.steps / base.seconds):.2f}")
    row("same episodes", lambda r: "yes" if r.episodes == base.episodes else "NO")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--policy", default="random:seed=1", help="a deployable policy spec (default random:seed=1)")
    parser.add_argument("--tasks", nargs="+", default=None, choices=TASKS, help="default: all (quick: left)")
    parser.add_argument("--episodes", type=int, default=None, help="episodes per task (default 3, quick 1)")
    parser.add_argument("--seed", type=int, default=0, help="first episode seed (default 0)")
    parser.add_argument("--quick", action="store_true", help="one episode of left; in-process and with a bag only")
    parser.add_argument("--repeats", type=int, help="launches with a bag, each followed by an in-process run "
                                                     "(default 2, quick 1)")
    parser.add_argument("--keep", action="store_true", help="keep the bags (they are removed by default)")
    parser.add_argument("--gpt-episodes", type=int, default=None,
                        help="episodes per task of the shipped gpt, launched and in-process, for the decision node's own "
                             "part (default 1; 0: not)")
    parser.add_argument("--json", help="write the table rows to this file")
    args = parser.parse_args(argv)
    tasks = args.tasks or (["left"] if args.quick else list(TASKS))
    episodes = args.episodes or (1 if args.quick else 3)
    work = Path(tempfile.mkdtemp(prefix="mtd_bench_"))
    plan = (args.policy, tasks, episodes, args.seed)
    sides: dict[str, list[Run]] = {"in-process": [in_process(*plan)], "launch + bag": []}
    if not args.quick:
        sides["launch --no-record"] = [launch(*plan, None)]
    for i in range(args.repeats or (1 if args.quick else 2)):
        sides["launch + bag"].append(launch(*plan, work / f"bag{i}"))
        sides["in-process"].append(in_process(*plan))
    runs = {name: merged(side) for name, side in sides.items()}
    print(f"{args.policy}, {episodes} episodes x {', '.join(tasks)}, seeds from {args.seed}, lockstep")
    print(format_table(runs))
    node, own = runs["launch + bag"].latency_ms, runs["in-process"].latency_ms
    print(f"decision node latency_ms (bag): {percentiles(node)}; in-process policy.act: {percentiles(own)}; "
          f"median ratio {np.median(node) / np.median(own):.1f}")
    base, ours = runs["in-process"], runs["launch + bag"]
    ratio = (ours.steps / ours.seconds) / (base.steps / base.seconds)
    same = bool(base.episodes) and all(r.episodes == base.episodes for r in runs.values())
    rows = [Row("lockstep stack decision steps/s (sim + decision + recorder)", ours.steps / ours.seconds,
                base.steps / base.seconds, "steps/s", ratio, f"≥ {GOAL:.2f}x in-process", ratio >= GOAL,
                note=f"{ours.steps} steps, same episodes: {'yes' if same else 'NO'}; per-step overhead "
                     f"{(ours.seconds / ours.steps - base.seconds / base.steps) * 1e3:.1f} ms; decision node latency_ms "
                     f"{percentiles(node)}; CPU s/step stack {ours.cpu / ours.steps * 1e3:.1f} ms (all processes, "
                     f"start-up included) vs in-process {base.cpu / base.steps * 1e3:.1f} ms")]
    gpt_episodes = 1 if args.gpt_episodes is None else args.gpt_episodes
    if gpt_episodes > 0:
        rows += gpt_node_rows(tasks, gpt_episodes, args.seed, work)
    write_rows(args.json, rows, {"runs": {k: {"seconds": r.seconds, "steps": r.steps, "wall": r.wall, "cpu": r.cpu}
                                          for k, r in runs.items()}})
    if args.keep:
        print(f"bags: {work}")
    else:
        shutil.rmtree(work)
    return 0 if same else 1


def gpt_node_rows(tasks: list[str], episodes: int, seed: int, work: Path) -> list[Row]:
    """The shipped gpt's decision in the node (observation taken -> action published, the bag's ``latency_ms``)
    against its in-process ``act`` on the same plan."""
    node = launch("gpt", tasks, episodes, seed, work / "gpt").latency_ms
    own = in_process("gpt", tasks, episodes, seed).latency_ms
    print(f"shipped gpt: decision node latency_ms {percentiles(node)}; in-process act {percentiles(own)}")
    rows = []
    for q in (50, 99):
        ours, base = float(np.percentile(node, q)), float(np.percentile(own, q))
        rows.append(Row(f"decision node's own part p{q}, observation -> action published (shipped gpt)", ours, base,
                        "ms", ours / base, "≤ 1 ms (the whole decision's goal)", ours <= 1.0,
                        note=f"{len(node)} decisions in the node, {len(own)} in-process; baseline: the in-process "
                             "act of the same plan"))
    return rows


if __name__ == "__main__":
    sys.exit(main())
