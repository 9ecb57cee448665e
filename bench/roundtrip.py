"""Observation -> action round trip between processes: the decision node against a raw rclpy echo.

    .venv/bin/python bench/roundtrip.py [--quick] [--trips 2000] [--json out.json]

This process publishes one observation document at a time and waits for the
answer, alternating between two peers in processes of their own, so that both
see the same load: the decision node (``mtd-decide``, policy ``constant``, whose
``act`` costs about a microsecond: the node's own path without a policy), and a
raw rclpy echo (``rclpy.spin``, a subscription whose callback publishes a fixed
action document of the same size), in namespaces ``/rt_ours`` and ``/rt_raw``.
Both get the same bytes (a real observation, 10 vehicles; step numbers count up,
as the node drops repeats) over the same reliable QoS; which side goes first
alternates trip by trip. Prints p50 / p99 of each and the node's overhead over the
raw pair, and the node's own ``latency_ms`` (from taking the observation to
publishing the action, read from its answers), which the load beside it distorts
less than a round trip through two scheduled processes.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.common import Row, child_env, median, percentile, write_rows  # noqa: E402

P50_GOAL, P99_GOAL_MS = 1.10, 2.0
QOS_DEPTH = 1000


def observation_texts(n: int) -> list[str]:
    from mtd_ros.wire.fuzz import template
    from mtd_ros.wire.messages import encode

    base = template("mtd_ros/Observation/1", 0, 0)
    return [encode({**base, "step": i, "stamp": float(i)}) for i in range(n)]


def echo() -> int:
    """The raw side: answer every observation with the same action bytes, nothing parsed."""
    import rclpy
    from std_msgs.msg import String

    from mtd_ros.wire.messages import action_doc, encode
    from mtd_ros_nodes.ros_common import reliable_qos

    rclpy.init()
    node = rclpy.create_node("echo", namespace="/rt_raw")
    answer = String(data=encode(action_doc(0, 0, 1, "constant", 0.01)))
    pub = node.create_publisher(String, "mtd/action", reliable_qos(QOS_DEPTH))
    node.create_subscription(String, "mtd/observation", lambda _msg: pub.publish(answer), reliable_qos(QOS_DEPTH))
    try:
        rclpy.spin(node)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def measure(trips: int, warmup: int) -> dict[str, list[float]]:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String

    from mtd_ros_nodes.ros_common import reliable_qos

    texts = observation_texts(trips + warmup)
    procs = {
        "raw": subprocess.Popen([sys.executable, __file__, "--echo"], env=child_env(), stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL),
        "ours": subprocess.Popen([sys.executable, "-m", "mtd_ros_nodes.decision", "--ros-args", "-r",
                                  "__ns:=/rt_ours", "-p", "policy:=constant:action=1", "--log-level", "warn"],
                                 env=child_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL),
    }
    rclpy.init()
    node = rclpy.create_node("roundtrip_driver")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    got: dict[str, float | None] = {"raw": None, "ours": None}
    answers: list[str] = []

    def answered(side: str, text: str) -> None:
        got[side] = time.perf_counter()
        if side == "ours":
            answers.append(text)

    pubs, subs = {}, {}
    for side in procs:
        pubs[side] = node.create_publisher(String, f"/rt_{side}/mtd/observation", reliable_qos(QOS_DEPTH))
        subs[side] = node.create_subscription(String, f"/rt_{side}/mtd/action",
                                              lambda msg, s=side: answered(s, msg.data), reliable_qos(QOS_DEPTH))

    ms: dict[str, list[float]] = {side: [] for side in procs}
    try:
        deadline = time.monotonic() + 120
        while not all(pubs[s].get_subscription_count() and subs[s].get_publisher_count() for s in procs):
            if time.monotonic() > deadline or any(p.poll() is not None for p in procs.values()):
                raise RuntimeError("the echo peers did not come up")
            executor.spin_once(timeout_sec=0.05)
        for i, text in enumerate(texts):
            for side in (("raw", "ours") if i % 2 else ("ours", "raw")):
                got[side] = None
                start = time.perf_counter()
                pubs[side].publish(String(data=text))
                limit = time.monotonic() + 10
                resend = time.monotonic() + 2
                while got[side] is None:
                    if time.monotonic() > limit:
                        raise RuntimeError(f"{side}: no answer to step {i} in 10 s")
                    if i < warmup and time.monotonic() > resend:
                        # a peer can see our publisher after we saw it: an observation sent before that is lost
                        pubs[side].publish(String(data=text))
                        resend = time.monotonic() + 2
                    executor.spin_once(timeout_sec=0.5)
                if i >= warmup:
                    ms[side].append((got[side] - start) * 1e3)
    finally:
        for p in procs.values():
            p.terminate()
        for p in procs.values():
            p.wait(30)
        node.destroy_node()
        rclpy.try_shutdown()
    ms["node latency_ms"] = [json.loads(a)["latency_ms"] for a in answers[warmup:]]
    return ms


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="200 round trips (a smoke test)")
    parser.add_argument("--trips", type=int, help="round trips per side (default 2000, quick 200)")
    parser.add_argument("--json", help="write the table rows to this file")
    parser.add_argument("--echo", action="store_true", help=argparse.SUPPRESS)  # the raw side's process
    args = parser.parse_args(argv)
    if args.echo:
        return echo()
    trips = args.trips or (200 if args.quick else 2000)
    ms = measure(trips, warmup=50)
    p50 = {s: median(v) for s, v in ms.items()}
    p99 = {s: percentile(v, 99) for s, v in ms.items()}
    rows = [
        Row("observation -> action round trip p50", p50["ours"], p50["raw"], "ms", p50["ours"] / p50["raw"],
            f"≤ {P50_GOAL:.2f}x raw rclpy", p50["ours"] / p50["raw"] <= P50_GOAL,
            note=f"{trips} trips each, alternating; the node's own latency_ms p50 "
                 f"{median(ms['node latency_ms']):.3f} ms, p99 {percentile(ms['node latency_ms'], 99):.3f} ms"),
        Row("observation -> action round trip p99", p99["ours"], p99["raw"], "ms", p99["ours"] / p99["raw"],
            f"≤ {P50_GOAL:.2f}x raw rclpy and ≤ {P99_GOAL_MS:g} ms",
            p99["ours"] / p99["raw"] <= P50_GOAL and p99["ours"] <= P99_GOAL_MS),
    ]
    write_rows(args.json, rows, {"ms": ms})
    return 0


if __name__ == "__main__":
    sys.exit(main())
