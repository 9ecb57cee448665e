"""Stack start-up to the first observation, and where the time goes, against a bare rclpy node's start-up.

    .venv/bin/python bench/startup.py [--quick] [--runs 3] [--json out.json]

Stack: ``mtd-launch drive --policy random:seed=1 --tasks left --episodes 1
--no-record`` from ``Popen`` to the simulator's "peers connected, starting" (it
publishes the first observation right after), with the moments between read off
the launcher's output as it arrives: the launcher's pre-start checks done (its
"run" line, then it starts the three processes), each node's constructor done
(its first log line: imports, parameters, endpoints, env), then discovery until
the simulator sees its peers. Baseline: a bare rclpy node process (import rclpy,
init, one publisher) from ``Popen`` to its first message arriving here. Also the
import time of each node's module alone (``python -c "import ..."``), which the
load beside it inflates the most. Stack and baseline alternate, ``--runs`` times;
medians.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import time
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.common import Row, child_env, median, write_rows  # noqa: E402

GOAL_S = 2.0
NODE_LINE = re.compile(r"^\[(simulator|decision|recorder)\] \[\w+\] \[(\d+\.\d+)\] \[[^\]]*\]: (.*)$")
BARE = """
import rclpy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node("bare")
pub = node.create_publisher(String, "bench/startup", 10)
try:
    while rclpy.ok():
        pub.publish(String(data="hello"))
        rclpy.spin_once(node, timeout_sec=0.01)
except Exception:  # SIGTERM shuts the context down under the loop
    pass
"""
MODULES = ("rclpy", "mtd_ros_nodes.recorder", "mtd_ros_nodes.decision", "mtd_ros_nodes.simulator", "highway_env")


def stack_once() -> dict[str, float]:
    """Seconds from Popen to each moment of a launch's start-up."""
    cmd = [sys.executable, "-m", "mtd_ros_nodes.launcher", "drive", "--policy", "random:seed=1", "--tasks", "left",
           "--episodes", "1", "--no-record"]
    t0 = time.time()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=child_env())
    moments: dict[str, float] = {}
    assert proc.stdout is not None
    for line in proc.stdout:
        if line.startswith("[launch] run"):
            moments["launcher checks done"] = time.time() - t0
        match = NODE_LINE.match(line)
        if match:
            role, stamp, message = match.group(1), float(match.group(2)), match.group(3)
            moments.setdefault(f"{role} ready", stamp - t0)
            if role == "simulator" and message.startswith("peers connected"):
                moments["first observation"] = stamp - t0
    if proc.wait() != 0 or "first observation" not in moments:
        raise RuntimeError(f"the launch failed (exit {proc.returncode}) or never started: {moments}")
    return moments


def bare_once() -> float:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String

    node = rclpy.create_node("startup_probe")
    got: list[float] = []
    node.create_subscription(String, "bench/startup", lambda _m: got.append(time.time()), 10)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    t0 = time.time()
    proc = subprocess.Popen([sys.executable, "-c", BARE], env=child_env())
    try:
        deadline = time.monotonic() + 60
        while not got and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
    finally:
        proc.terminate()
        proc.wait(30)
        node.destroy_node()
    if not got:
        raise RuntimeError("the bare node's message never arrived")
    return got[0] - t0


def import_seconds(module: str) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", f"import {module}"], check=True, env=child_env())
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="one run of each")
    parser.add_argument("--runs", type=int, help="alternating runs of stack and baseline (default 3, quick 1)")
    parser.add_argument("--json", help="write the table rows to this file")
    args = parser.parse_args(argv)
    runs = args.runs or (1 if args.quick else 3)
    import rclpy

    rclpy.init()
    stacks, bares = [], []
    try:
        for _ in range(runs):
            stacks.append(stack_once())
            bares.append(bare_once())
    finally:
        rclpy.try_shutdown()
    imports = {m: import_seconds(m) for m in MODULES}
    moments = {k: median([s[k] for s in stacks if k in s]) for k in stacks[0]}
    order = sorted(moments, key=moments.get)
    print("stack start-up, seconds from Popen (median of", runs, "runs):")
    for k in order:
        print(f"  {k:<24} {moments[k]:6.2f}")
    print("import alone: " + ", ".join(f"{m} {s:.2f} s" for m, s in imports.items()))
    first, bare = moments["first observation"], median(bares)
    where = ", ".join(f"{k} {moments[k]:.2f}" for k in order)
    rows = [Row("stack start-up to the first observation", first, bare, "s", first / bare,
                f"≤ {GOAL_S:g} s (ratio shown)", first <= GOAL_S,
                note=f"at s from Popen: {where}; imports alone: "
                     + ", ".join(f"{m} {s:.2f}" for m, s in imports.items()))]
    write_rows(args.json, rows, {"stack": stacks, "bare": bares, "imports": imports})
    return 0


if __name__ == "__main__":
    sys.exit(main())
