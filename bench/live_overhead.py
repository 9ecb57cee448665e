"""What does the live view cost? Lockstep `mtd-launch drive` with and without `--live`, side by side.

    .venv/bin/python bench/live_overhead.py --policy random:seed=1 --episodes 3 --repeats 2 [--json out.json]

Runs the same plan (``--episodes`` per task, seeds from ``--seed``) with
``mtd-launch drive --no-record`` three ways, one after the other in each repeat, in
turn first (so a change of load, or an order effect, shows on every side):

- ``off``: no live view (the baseline);
- ``live``: ``--live``, nobody connected (the mtd-viz node takes every message; no
  scene is built);
- ``live + viewer``: ``--live --live-wait`` and a Foxglove WebSocket client in this
  process, on the same cores, subscribed to what the layout ``layouts/mtd_live.json``
  shows (scene, ego frame, ego, decisions, log) and reading all of it, as the
  Foxglove app would (the drive starts once it watches).

Each run is timed by the simulator's own log stamps, from "peers connected,
starting" to "done" (process start-up is left out), and counts the decision steps
from its episode lines. Prints decision steps/s of each, the ratio of each live
column to ``off`` (goal: >= 0.90, i.e. the live view costs at most 10 %), the CPU
seconds of all launched processes (start-up included; less sensitive to other load
than the wall clock) and of the viewer, the bytes the viewer received, and checks that every run drove the same episodes. Runs
on loopback in a DDS domain of its own; the server binds 127.0.0.1 on a free port.
"""

from __future__ import annotations

import os
import sys

if __package__ in (None, ""):
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import argparse  # noqa: E402
import json  # noqa: E402
import re  # noqa: E402
import subprocess  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass, field  # noqa: E402

from bench.common import Row, SimulatorLog, child_env, children_cpu, write_rows  # noqa: E402
from mtd_ros.core.tasks import TASKS  # noqa: E402

GOAL = 0.90
URL_LINE = re.compile(r"Foxglove WebSocket on (ws://localhost:\d+)")
MODES = ("off", "live", "live + viewer")


@dataclass
class Run:
    seconds: float = 0.0
    steps: int = 0
    episodes: list[tuple] = field(default_factory=list)
    received: int = 0
    """bytes the viewer got"""
    cpu: float = 0.0
    """CPU seconds of every launched process (start-up included)"""
    viewer_cpu: float = 0.0
    """CPU seconds of this process while it ran (the viewer's thread, reading the launcher's output)"""

    @property
    def steps_per_s(self) -> float:
        return self.steps / self.seconds if self.seconds else float("nan")


VIEWED = {"/mtd/scene", "/tf", "/mtd/ego", "/mtd/action", "/mtd/log"}
"""the topics the layout's panels show"""


class Viewer:
    """A Foxglove WebSocket client that subscribes to the layout's topics and reads everything."""

    def __init__(self, url: str) -> None:
        from websockets.sync.client import connect

        self.ws = connect(url, subprotocols=["foxglove.websocket.v1", "foxglove.sdk.v1"], max_size=None,
                          open_timeout=120).__enter__()
        self.received = 0
        self.subscribed: set[int] = set()
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self) -> None:
        from websockets.exceptions import ConnectionClosed

        try:
            for frame in self.ws:
                if isinstance(frame, str):
                    doc = json.loads(frame)
                    new = [c["id"] for c in doc.get("channels", [])
                           if c["topic"] in VIEWED and c["id"] not in self.subscribed]
                    if doc.get("op") == "advertise" and new:
                        self.subscribed.update(new)
                        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                            {"id": c, "channelId": c} for c in new]}))
                else:
                    self.received += len(frame)
        except ConnectionClosed:
            pass

    def close(self) -> int:
        self.ws.close()
        self.thread.join(10)
        return self.received


def launch(mode: str, policy: str, tasks: list[str], episodes: int, seed: int) -> Run:
    cmd = [sys.executable, "-u", "-m", "mtd_ros_nodes.launcher", "drive", "--policy", policy, "--tasks", *tasks,
           "--episodes", str(episodes), "--seed", str(seed), "--no-record"]
    if mode != "off":
        cmd += ["--live", "--live-port", "0"] + (["--live-wait"] if mode == "live + viewer" else [])
    cpu, own = children_cpu(), time.process_time()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1,
                            env=child_env())
    run, log, viewer, lines = Run(), SimulatorLog(), None, []
    assert proc.stdout is not None
    for line in proc.stdout:
        lines.append(line)
        if mode == "live + viewer" and viewer is None and (url := URL_LINE.search(line)):
            viewer = Viewer(url.group(1))
        log.feed(line)
    code = proc.wait()
    if viewer is not None:
        run.received = viewer.close()
    if code != 0 or not log.complete:
        raise RuntimeError(f"{' '.join(cmd)} exited with {code}:\n{''.join(lines)}")
    run.episodes, run.steps, run.seconds = log.episodes, sum(e[-1] for e in log.episodes), log.seconds
    run.cpu, run.viewer_cpu = children_cpu() - cpu, time.process_time() - own
    return run


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--policy", default="random:seed=1", help="decision policy (default %(default)s)")
    parser.add_argument("--tasks", nargs="+", choices=TASKS, default=list(TASKS))
    parser.add_argument("--episodes", type=int, default=3, help="episodes per task (default %(default)s)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=2, help="runs of each mode, interleaved (default %(default)s)")
    parser.add_argument("--json", help="write the rows as JSON (for python -m bench)")
    parser.add_argument("--quick", action="store_true", help="one episode of each task, one run of each mode (a "
                        "smoke test, not figures)")
    args = parser.parse_args(argv)
    if args.quick:
        args.episodes, args.repeats = 1, 1

    totals = {mode: Run() for mode in MODES}
    for repeat in range(args.repeats):
        for mode in MODES[repeat % 3:] + MODES[: repeat % 3]:  # each mode first, second and third in turn
            run = launch(mode, args.policy, args.tasks, args.episodes, args.seed)
            total = totals[mode]
            if total.episodes and run.episodes != total.episodes[: len(run.episodes)]:
                raise RuntimeError(f"{mode}: other episodes than before: {run.episodes}")
            total.episodes = run.episodes
            total.seconds += run.seconds
            total.steps += run.steps
            total.received += run.received
            total.cpu += run.cpu
            total.viewer_cpu += run.viewer_cpu
            print(f"repeat {repeat + 1}/{args.repeats} {mode:>14}: {run.steps} steps in {run.seconds:.2f} s = "
                  f"{run.steps_per_s:.1f} steps/s, CPU {run.cpu:.2f} s (+ {run.viewer_cpu:.2f} s here)"
                  + (f", viewer got {run.received / 1e6:.1f} MB" if run.received else ""), flush=True)
    episodes = {tuple(t.episodes) for t in totals.values()}
    if len(episodes) != 1:
        raise RuntimeError("the modes drove different episodes")
    base = totals["off"].steps_per_s
    print(f"\n{'mode':>14}  {'steps/s':>8}  {'ratio':>6}  {'CPU s, all nodes':>16}  {'CPU s, viewer here':>18}")
    for mode in MODES:
        t = totals[mode]
        print(f"{mode:>14}  {t.steps_per_s:8.1f}  {t.steps_per_s / base:6.3f}  {t.cpu:16.2f}  {t.viewer_cpu:18.2f}")
    rows = [Row(f"lockstep decision steps/s, {mode} (vs no live view)", totals[mode].steps_per_s, base, "steps/s",
                totals[mode].steps_per_s / base, f">= {GOAL}", totals[mode].steps_per_s / base >= GOAL,
                note=f"{args.policy}, {args.episodes} x {len(args.tasks)} episodes, {args.repeats} repeats"
                     + (f", viewer received {totals[mode].received / 1e6:.1f} MB" if totals[mode].received else ""))
            for mode in MODES[1:]]
    print()
    write_rows(args.json, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
