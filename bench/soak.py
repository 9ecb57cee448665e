"""Soak: many episodes through the real stack in one run, memory and descriptors sampled per node.

    nice -n 10 .venv/bin/python bench/soak.py --episodes 1000 --json runs/soak.json

Starts mtd-record, mtd-decide and mtd-sim as processes (as mtd-launch does) on
loopback in a DDS domain of its own, runs ``--episodes`` lockstep episodes (tasks
cycled, rounded up to whole rounds) of a fast policy with short episodes, and
samples every node's RSS and open file descriptors from /proc every
``--interval`` s. Afterwards it reads the bag back and checks that every episode
was recorded whole: its start and end events, one observation per step plus the
last, one action per step. Growth is the mean of the last five samples against
the mean of the samples taken once ``--warmup`` episodes had run (allocators and
DDS histories fill up first); it passes below 10 %. Exit status 0 when
everything passed.
"""

from __future__ import annotations

import os

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ["ROS_DOMAIN_ID"] = str(1 + os.getpid() % 101)

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import signal  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections import Counter, defaultdict  # noqa: E402
from pathlib import Path  # noqa: E402

import mtd_ros_nodes  # noqa: E402,F401  (the loopback DDS profile, inherited by the nodes)
from mtd_ros import bag  # noqa: E402
from mtd_ros.core.procstat import open_fds, rss_bytes  # noqa: E402
from mtd_ros.core.tasks import TASKS  # noqa: E402
from mtd_ros.wire.messages import (  # noqa: E402
    ACTION,
    EPISODE_EVENT,
    OBSERVATION,
    MessageError,
    decode,
)
from mtd_ros_nodes.launch_params import node_command  # noqa: E402

LIMIT = 0.10


def growth(samples: list[tuple[int, float]], warmup: int) -> tuple[float, float, float]:
    """(mean after warm-up, mean of the last five, relative growth) of (episodes done, value) samples."""
    after = [v for done, v in samples if done >= warmup] or [v for _, v in samples]
    base = sum(after[: max(1, len(after) // 10)]) / max(1, len(after) // 10)
    last = sum(after[-5:]) / len(after[-5:])
    return base, last, (last - base) / base if base else 0.0


def check_bag(folder: Path) -> dict:
    """Per episode: start and end recorded, length + 1 observations, length actions."""
    obs: Counter = Counter()
    actions: Counter = Counter()
    events: dict[int, dict] = defaultdict(dict)
    for msg in bag.read_messages(folder):
        name = msg.topic.rsplit("/", 1)[-1]
        schema = {"observation": OBSERVATION, "action": ACTION, "episode": EPISODE_EVENT}[name]
        try:
            doc = decode(msg.text(), schema)
        except MessageError:
            continue
        if name == "observation":
            obs[doc["episode"]] += 1
        elif name == "action":
            actions[doc["episode"]] += 1
        else:
            events[doc["episode"]][doc["event"]] = doc
    whole = [e for e, ev in events.items() if "start" in ev and "end" in ev
             and obs[e] == ev["end"]["length"] + 1 and actions[e] == ev["end"]["length"]]
    outcomes = Counter(ev["end"]["outcome"] for ev in events.values() if "end" in ev)
    return {"episodes_with_events": len(events), "episodes_whole": len(whole), "outcomes": dict(outcomes),
            "observations": sum(obs.values()), "actions": sum(actions.values())}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=1000, help="episodes in all (rounded up to whole rounds)")
    parser.add_argument("--policy", default="constant:action=2", help="a fast policy (default: always speed up)")
    parser.add_argument("--duration", type=float, default=8.0, help="episode length before a timeout [s]")
    parser.add_argument("--interval", type=float, default=2.0, help="seconds between samples")
    parser.add_argument("--warmup", type=int, default=50, help="episodes before growth is measured")
    parser.add_argument("--json", help="write the figures here")
    parser.add_argument("--keep", help="bag and logs folder to keep (default: a temporary one, removed)")
    args = parser.parse_args(argv)
    per_task = math.ceil(args.episodes / len(TASKS))
    total = per_task * len(TASKS)
    work = Path(args.keep or tempfile.mkdtemp(prefix="mtd_soak_"))
    work.mkdir(parents=True, exist_ok=True)
    folder = work / "bag"
    specs = {
        "recorder": {"output": str(folder)},
        "decision": {"policy": args.policy, "wait_action_subscribers": 2},
        "simulator": {"tasks": list(TASKS), "episodes": per_task, "seed": 0, "duration": args.duration,
                      "wait_recorders": 1},
    }
    procs = {}
    for name, params in specs.items():
        log = open(work / f"{name}.log", "w")
        procs[name] = subprocess.Popen(node_command(name, params), stdout=log, stderr=subprocess.STDOUT,
                                       start_new_session=True)
    samples: dict[str, dict[str, list]] = {n: {"rss": [], "fds": []} for n in procs}
    start = time.monotonic()
    sim_log = work / "simulator.log"
    print(f"soak: {total} episodes ({per_task} per task) of {args.policy}, duration {args.duration:g} s; "
          f"logs and bag in {work}", flush=True)
    try:
        while procs["simulator"].poll() is None:
            done = sim_log.read_text().count("): ") if sim_log.exists() else 0  # "episode i (task, seed s): outcome"
            for name, proc in procs.items():
                if proc.poll() is None:
                    try:
                        samples[name]["rss"].append((done, rss_bytes(proc.pid)))
                        samples[name]["fds"].append((done, open_fds(proc.pid)))
                    except (OSError, ValueError):
                        pass
            failed = [n for n in ("recorder", "decision") if procs[n].poll() is not None]
            if failed:
                print(f"soak: {failed} exited early", file=sys.stderr)
                break
            time.sleep(args.interval)
        wall = time.monotonic() - start
        codes = {"simulator": procs["simulator"].wait()}
        for name in ("decision", "recorder"):
            procs[name].send_signal(signal.SIGINT)
            codes[name] = procs[name].wait(60)
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
    recorded = check_bag(folder)
    report: dict = {"episodes": total, "policy": args.policy, "duration": args.duration, "wall_s": round(wall, 1),
                    "exit_codes": codes, "recorded": recorded, "nodes": {}}
    ok = all(c == 0 for c in codes.values()) and recorded["episodes_whole"] == total
    print(f"{'node':<10} {'RSS MiB start':>13} {'after warm-up':>13} {'end':>7} {'growth':>7}   "
          f"{'fds start':>9} {'after':>6} {'end':>5} {'growth':>7}")
    for name, s in samples.items():
        rss0 = s["rss"][0][1] / 2**20 if s["rss"] else float("nan")
        rb, rl, rg = growth([(d, v / 2**20) for d, v in s["rss"]], args.warmup)
        fb, fl, fg = growth(s["fds"], args.warmup)
        fd0 = s["fds"][0][1] if s["fds"] else 0
        ok = ok and rg < LIMIT and fg < LIMIT
        report["nodes"][name] = {"samples": len(s["rss"]), "rss_mib": {"first": round(rss0, 1), "after_warmup":
                                 round(rb, 1), "last": round(rl, 1), "growth": round(rg, 4)},
                                 "fds": {"first": fd0, "after_warmup": round(fb, 1), "last": round(fl, 1),
                                         "growth": round(fg, 4)}}
        print(f"{name:<10} {rss0:13.1f} {rb:13.1f} {rl:7.1f} {100 * rg:6.1f}%   {fd0:9d} {fb:6.1f} {fl:5.1f} "
              f"{100 * fg:6.1f}%")
    print(f"episodes: {total} planned, {recorded['episodes_whole']} recorded whole "
          f"({recorded['observations']} observations, {recorded['actions']} actions; outcomes "
          f"{recorded['outcomes']}); {wall:.0f} s wall; exit codes {codes}; {'PASS' if ok else 'FAIL'}")
    report["pass"] = ok
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(report, indent=1) + "\n")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
