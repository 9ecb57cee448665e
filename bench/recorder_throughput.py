"""Can mtd-record keep up? The recorder against a subscriber that only counts, on the same traffic.

    .venv/bin/python bench/recorder_throughput.py --rate 1000 --seconds 10

Publishes real Observation documents (10 vehicles x 6 features, fixed random
values) on /mtd/observation at ``--rate`` msg/s from this process, twice, one run
after the other: to a baseline subscriber process (a plain rclpy node of the same
spin loop and QoS that takes the serialised messages and only counts them), then
to a recorder node process, which is stopped with SIGINT and whose bag is read
back. Prints, for each, the delivered rate (messages over the span between the
first and the last receive), the loss, and the publish-to-receive latency
(receive time minus the publisher's source timestamp, which is also what the
bag's log and publish times hold), with the recorder's figures as ratios to the
baseline's. Runs on loopback in a DDS domain of its own.
"""

from __future__ import annotations

import os
import sys

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
if "--counter" not in sys.argv:  # the counter process stays in the domain of the bench that started it
    os.environ["ROS_DOMAIN_ID"] = str(1 + os.getpid() % 101)

import argparse  # noqa: E402
import json  # noqa: E402
import random  # noqa: E402
import shutil  # noqa: E402
import signal  # noqa: E402
import subprocess  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from rclpy.duration import Duration  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from mtd_ros import bag  # noqa: E402
from mtd_ros.messages import Observation, encode  # noqa: E402
from mtd_ros_nodes.ros_common import OBSERVATION_TOPIC, StackNode, reliable_qos, run  # noqa: E402

FEATURES = ("presence", "x", "y", "vx", "vy", "heading")


def documents(n: int) -> list[str]:
    rng = random.Random(0)
    docs = []
    for i in range(n):
        matrix = np.array([[rng.uniform(-100, 100) for _ in FEATURES] for _ in range(10)])
        docs.append(encode(Observation(i // 40, i % 40, "left", 0, FEATURES, matrix, stamp=i * 0.1).to_doc()))
    return docs


class Counter(StackNode):
    """The baseline: the recorder's subscription (raw, same QoS, same spin loop), minus the writing."""

    def __init__(self, output: str) -> None:
        super().__init__("bench_counter")
        self.output = output
        self.received: list[int] = []
        self.sent: list[int] = []
        self.last_message = time.monotonic()
        self.create_subscription(String, OBSERVATION_TOPIC, self.on_message, reliable_qos(1000), raw=True)

    def on_message(self, data: bytes, info: dict) -> None:
        received = info.get("received_timestamp") or time.time_ns()
        self.received.append(received)
        self.sent.append(info.get("source_timestamp") or received)
        self.last_message = time.monotonic()

    def on_shutdown(self, executor) -> None:
        """Drain as the recorder does (until 0.3 s pass without a message), then write what arrived."""
        self.drain(executor, lambda: self.last_message)
        Path(self.output).write_text(json.dumps({"received": self.received, "sent": self.sent}))


def summary(published: int, received: np.ndarray, sent: np.ndarray) -> dict[str, float]:
    span = (received.max() - received.min()) / 1e9 if len(received) > 1 else float("nan")
    latency_ms = (received - sent) / 1e6
    return {
        "delivered msg/s": (len(received) - 1) / span if span else float("nan"),
        "delivered %": 100.0 * len(received) / published,
        "lost": float(published - len(received)),
        "latency median ms": float(np.median(latency_ms)) if len(latency_ms) else float("nan"),
        "latency p99 ms": float(np.percentile(latency_ms, 99)) if len(latency_ms) else float("nan"),
    }


def wait_for(condition, timeout: float, proc: subprocess.Popen | None = None) -> bool:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline or (proc is not None and proc.poll() is not None):
            return False
        time.sleep(0.05)
    return True


def publish(pub, texts: list[str], total: int, rate: float) -> float:
    """``total`` messages at ``rate`` msg/s; the achieved rate."""
    start = time.monotonic()
    for i in range(total):
        delay = start + i / rate - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        pub.publish(String(data=texts[i % len(texts)]))
    elapsed = time.monotonic() - start
    pub.wait_for_all_acked(Duration(seconds=30))
    return total / elapsed


def run_side(name: str, cmd: list[str], pub, texts: list[str], total: int, rate: float) -> float | None:
    """Start one subscriber process, publish to it, stop it with SIGINT; the achieved publish rate."""
    if not wait_for(lambda: pub.get_subscription_count() == 0, 30):
        print(f"{name}: the previous subscriber is still matched", file=sys.stderr)
        return None
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        if not wait_for(lambda: pub.get_subscription_count() >= 1, 60, proc):
            print(f"{name} did not come up", file=sys.stderr)
            return None
        return publish(pub, texts, total, rate)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        proc.wait(60)


def format_table(published: int, rates: dict[str, float], rows: dict[str, dict[str, float]]) -> str:
    base, rec = rows["baseline"], rows["recorder"]
    lines = [f"{'':<20}{'baseline':>12}{'recorder':>12}{'recorder/baseline':>20}",
             f"{'published msg/s':<20}{rates['baseline']:>12.0f}{rates['recorder']:>12.0f}{'':>20}"]
    for key, fmt in (("delivered msg/s", ".0f"), ("delivered %", ".2f"), ("lost", ".0f"),
                     ("latency median ms", ".3f"), ("latency p99 ms", ".3f")):
        ratio = f"{rec[key] / base[key]:.2f}" if base[key] > 0 else "-"
        lines.append(f"{key:<20}{base[key]:>12{fmt}}{rec[key]:>12{fmt}}{ratio:>20}")
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rate", type=float, default=1000.0, help="messages per second")
    parser.add_argument("--seconds", type=float, default=10.0, help="how long to publish, each run")
    parser.add_argument("--keep", action="store_true", help="keep the bag (it is removed by default)")
    parser.add_argument("--counter", metavar="OUT", help=argparse.SUPPRESS)  # the baseline subscriber process
    args = parser.parse_args()
    if args.counter:
        return run(lambda: Counter(args.counter), [sys.argv[0]], name="bench_counter")

    work = Path(tempfile.mkdtemp(prefix="mtd_bench_"))
    folder, counted = work / "bag", work / "counted.json"
    total = int(args.rate * args.seconds)
    texts = documents(min(total, 2000))
    rclpy.init()
    node = rclpy.create_node("bench_publisher")
    pub = node.create_publisher(String, "mtd/observation", reliable_qos(1000))
    try:
        rates = {
            "baseline": run_side("the baseline subscriber", [sys.executable, __file__, "--counter", str(counted)],
                                 pub, texts, total, args.rate),
            "recorder": run_side("the recorder", [sys.executable, "-m", "mtd_ros_nodes.recorder", "--ros-args",
                                                  "-p", f"output:={folder}", "-p", "topics:=[mtd/observation]"],
                                 pub, texts, total, args.rate),
        }
    finally:
        node.destroy_node()
        rclpy.shutdown()
    if None in rates.values() or not counted.exists() or not (folder / "metadata.yaml").exists():
        print(f"a run did not finish; see {work}", file=sys.stderr)
        return 1
    doc = json.loads(counted.read_text())
    messages = list(bag.read_messages(folder))
    rows = {
        "baseline": summary(total, np.array(doc["received"], dtype=np.int64), np.array(doc["sent"], dtype=np.int64)),
        "recorder": summary(total, np.array([m.log_time for m in messages], dtype=np.int64),
                            np.array([m.publish_time for m in messages], dtype=np.int64)),
    }
    size = sum(len(t) for t in texts) / len(texts)
    print(f"{total} messages of {size:.0f} B at {args.rate:g} msg/s, each run; "
          f"bag {bag.info(folder).size / 1e6:.1f} MB" + (f" in {work}" if args.keep else ""))
    print(format_table(total, rates, rows))
    if not args.keep:
        shutil.rmtree(work)
    return 0 if len(messages) == total else 1


if __name__ == "__main__":
    sys.exit(main())
