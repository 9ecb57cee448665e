"""Can mtd-record keep up? Publish observation-sized messages at a fixed rate, count what the bag holds.

    .venv/bin/python bench/recorder_throughput.py --rate 1000 --seconds 10

Starts a recorder node process, publishes real Observation documents (10 vehicles
x 6 features, random values) on /mtd/observation at ``--rate`` msg/s from this
process, stops the recorder with SIGINT and reads the bag back. Prints the
achieved publish rate, messages recorded and lost, and the publish-to-receive
latency taken from the bag's publish and log times.
"""

from __future__ import annotations

import argparse
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 101))

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from rclpy.duration import Duration  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from mtd_ros import bag  # noqa: E402
from mtd_ros.messages import Observation, encode  # noqa: E402
from mtd_ros_nodes.ros_common import reliable_qos  # noqa: E402

FEATURES = ("presence", "x", "y", "vx", "vy", "heading")


def documents(n: int) -> list[str]:
    rng = random.Random(0)
    docs = []
    for i in range(n):
        matrix = np.array([[rng.uniform(-100, 100) for _ in FEATURES] for _ in range(10)])
        docs.append(encode(Observation(i // 40, i % 40, "left", 0, FEATURES, matrix, stamp=i * 0.1).to_doc()))
    return docs


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rate", type=float, default=1000.0, help="messages per second")
    parser.add_argument("--seconds", type=float, default=10.0, help="how long to publish")
    parser.add_argument("--keep", action="store_true", help="keep the bag (it is removed by default)")
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="mtd_bench_"))
    folder = work / "bag"
    recorder = subprocess.Popen([sys.executable, "-m", "mtd_ros_nodes.recorder", "--ros-args",
                                 "-p", f"output:={folder}", "-p", "topics:=[mtd/observation]"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    rclpy.init()
    node = rclpy.create_node("bench_publisher")
    pub = node.create_publisher(String, "mtd/observation", reliable_qos(1000))
    total = int(args.rate * args.seconds)
    texts = documents(min(total, 2000))
    try:
        deadline = time.monotonic() + 60
        while pub.get_subscription_count() < 1:
            if time.monotonic() > deadline or recorder.poll() is not None:
                print("the recorder did not come up", file=sys.stderr)
                return 1
            time.sleep(0.05)
        start = time.monotonic()
        for i in range(total):
            due = start + i / args.rate
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            pub.publish(String(data=texts[i % len(texts)]))
        elapsed = time.monotonic() - start
        pub.wait_for_all_acked(Duration(seconds=30))
    finally:
        recorder.send_signal(signal.SIGINT)
        recorder.wait(60)
        node.destroy_node()
        rclpy.shutdown()
    messages = list(bag.read_messages(folder))
    latency_ms = np.array([(m.log_time - m.publish_time) / 1e6 for m in messages])
    size = sum(len(t) for t in texts) / len(texts)
    print(f"published {total} messages of {size:.0f} B at {total / elapsed:.0f} msg/s for {elapsed:.1f} s; "
          f"recorded {len(messages)}, lost {total - len(messages)}; "
          f"publish->receive latency median {np.median(latency_ms):.2f} ms, "
          f"p99 {np.percentile(latency_ms, 99):.2f} ms; "
          f"bag {bag.info(folder).size / 1e6:.1f} MB" + (f" in {work}" if args.keep else ""))
    if not args.keep:
        shutil.rmtree(work)
    return 0 if len(messages) == total else 1


if __name__ == "__main__":
    sys.exit(main())
