"""Can mtd-record keep up? The recorder against a subscriber that only counts, on the same traffic.

    .venv/bin/python bench/recorder_throughput.py --rate 1000 --seconds 10
    .venv/bin/python bench/recorder_throughput.py --max --confirm 60 [--json out.json]

Publishes real Observation documents (10 vehicles x 6 features, fixed random
values) on /mtd/observation at ``--rate`` msg/s from this process, twice, one run
after the other: to a baseline subscriber process (a plain rclpy node of the same
spin loop and QoS that takes the serialised messages and only counts them), then
to a recorder node process, which is stopped with SIGINT and whose bag is read
back. Prints, for each, the delivered rate (messages over the span between the
first and the last receive), the loss, and the publish-to-receive latency
(receive time minus the publisher's source timestamp, which is also what the
bag's log and publish times hold), with the recorder's figures as ratios to the
baseline's. The documents carry a run_id and so does the recorder, as in a
launch (it reads each message's run_id to keep other runs out of the bag).

``--max`` climbs a ladder of rates (``--rates``), each run for ``--seconds`` on
each side, and reports the highest rate each sustains with zero loss (and the
publisher keeping within 3 % of the rate): the recorder's against the counter's;
``--confirm 60`` then runs both at 5,000 msg/s for 60 s (the goal's duration).
Runs on loopback in a DDS domain of its own.
"""

from __future__ import annotations

import os
import sys

if __package__ in (None, ""):
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
if "--counter" in sys.argv:  # the counter process stays in the domain of the bench that started it
    os.environ["MTD_BENCH_CHILD"] = "1"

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

from bench.common import Row, child_env, write_rows  # noqa: E402
from mtd_ros import bag  # noqa: E402
from mtd_ros.wire.messages import Observation, encode  # noqa: E402
from mtd_ros_nodes.ros_common import OBSERVATION_TOPIC, StackNode, reliable_qos, run  # noqa: E402

FEATURES = ("presence", "x", "y", "vx", "vy", "heading")
RUN_ID = "bench0001"
RATES = (1000, 2000, 5000, 8000, 12000)
RATE_GOAL, MIN_RATE = 0.8, 5000


def documents(n: int) -> list[str]:
    rng = random.Random(0)
    docs = []
    for i in range(n):
        matrix = np.array([[rng.uniform(-100, 100) for _ in FEATURES] for _ in range(10)])
        doc = Observation(i // 40, i % 40, "left", 0, FEATURES, matrix, stamp=i * 0.1).to_doc()
        docs.append(encode({**doc, "run_id": RUN_ID}))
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
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
                            env=child_env())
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


def one_rate(pub, texts: list[str], rate: float, seconds: float, work: Path) -> dict[str, dict[str, float]] | None:
    """Counter, then recorder, at ``rate`` for ``seconds``: each side's figures, with the achieved publish rate."""
    folder, counted = work / f"bag_{rate:g}", work / f"counted_{rate:g}.json"
    total = int(rate * seconds)
    rates = {
        "baseline": run_side("the baseline subscriber", [sys.executable, __file__, "--counter", str(counted)],
                             pub, texts, total, rate),
        "recorder": run_side("the recorder", [sys.executable, "-m", "mtd_ros_nodes.recorder", "--ros-args",
                                              "-p", f"output:={folder}", "-p", "topics:=[mtd/observation]",
                                              "-p", f"run_id:={RUN_ID}"],
                             pub, texts, total, rate),
    }
    if None in rates.values() or not counted.exists() or not (folder / "metadata.yaml").exists():
        print(f"a run at {rate:g} msg/s did not finish; see {work}", file=sys.stderr)
        return None
    doc = json.loads(counted.read_text())
    messages = list(bag.read_messages(folder))
    rows = {
        "baseline": summary(total, np.array(doc["received"], dtype=np.int64), np.array(doc["sent"], dtype=np.int64)),
        "recorder": summary(total, np.array([m.log_time for m in messages], dtype=np.int64),
                            np.array([m.publish_time for m in messages], dtype=np.int64)),
    }
    for side in rows:
        rows[side]["published msg/s"] = rates[side]
    shutil.rmtree(folder)
    return rows


def sustained(figures: dict[str, float], rate: float) -> bool:
    return figures["lost"] == 0 and figures["published msg/s"] >= 0.97 * rate


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rate", type=float, default=1000.0, help="messages per second (one rate)")
    parser.add_argument("--seconds", type=float, default=None, help="how long to publish, each run (default 10; "
                                                                    "--max: 5, quick 1)")
    parser.add_argument("--max", action="store_true", help="the highest rate each side sustains without loss")
    parser.add_argument("--rates", type=float, nargs="+", default=list(RATES), help="--max: the ladder of rates")
    parser.add_argument("--confirm", type=float, default=0.0, metavar="SECONDS",
                        help=f"--max: then run both sides at {MIN_RATE} msg/s for this long (the goal: 60)")
    parser.add_argument("--quick", action="store_true", help="--max over 1000 and 5000 msg/s, 1 s each")
    parser.add_argument("--keep", action="store_true", help="keep the bag (it is removed by default)")
    parser.add_argument("--json", help="--max: write the table rows to this file")
    parser.add_argument("--counter", metavar="OUT", help=argparse.SUPPRESS)  # the baseline subscriber process
    args = parser.parse_args()
    if args.counter:
        return run(lambda: Counter(args.counter), [sys.argv[0]], name="bench_counter")
    if args.max or args.quick:
        return ladder(args)

    work = Path(tempfile.mkdtemp(prefix="mtd_bench_"))
    seconds = args.seconds or 10.0
    total = int(args.rate * seconds)
    texts = documents(min(total, 2000))
    rclpy.init()
    node = rclpy.create_node("bench_publisher")
    pub = node.create_publisher(String, "mtd/observation", reliable_qos(1000))
    try:
        rows = one_rate(pub, texts, args.rate, seconds, work)
    finally:
        node.destroy_node()
        rclpy.shutdown()
    if rows is None:
        return 1
    size = sum(len(t) for t in texts) / len(texts)
    print(f"{total} messages of {size:.0f} B at {args.rate:g} msg/s, each run" + (f" in {work}" if args.keep else ""))
    print(format_table(total, {k: v["published msg/s"] for k, v in rows.items()}, rows))
    if not args.keep:
        shutil.rmtree(work)
    return 0 if rows["recorder"]["lost"] == 0 else 1


def ladder(args: argparse.Namespace) -> int:
    rates = [1000.0, 5000.0] if args.quick else sorted(args.rates)
    seconds = args.seconds or (1.0 if args.quick else 5.0)
    work = Path(tempfile.mkdtemp(prefix="mtd_bench_"))
    texts = documents(2000)
    best = {"baseline": 0.0, "recorder": 0.0}
    seen: dict[float, dict[str, dict[str, float]]] = {}
    rclpy.init()
    node = rclpy.create_node("bench_publisher")
    pub = node.create_publisher(String, "mtd/observation", reliable_qos(1000))
    try:
        for rate in rates:
            rows = one_rate(pub, texts, rate, seconds, work)
            if rows is None:
                return 1
            seen[rate] = rows
            print(f"{rate:>7g} msg/s: " + "; ".join(
                f"{side} published {r['published msg/s']:.0f}/s, delivered {r['delivered %']:.2f} %, "
                f"p99 {r['latency p99 ms']:.2f} ms" for side, r in rows.items()), flush=True)
            for side, r in rows.items():
                if sustained(r, rate) and best[side] == rate_before(rates, rate, best[side]):
                    best[side] = rate
            if not any(sustained(r, rate) for r in rows.values()):
                break
        confirmed = one_rate(pub, texts, MIN_RATE, args.confirm, work) if args.confirm and not args.quick else None
    finally:
        node.destroy_node()
        rclpy.shutdown()
        shutil.rmtree(work, ignore_errors=True)
    ratio = best["recorder"] / best["baseline"] if best["baseline"] else float("nan")
    top = max(rates)
    ceiling = " (the top of the ladder: the limit is higher)" if best["baseline"] == top else ""
    held = confirmed is not None and sustained(confirmed["recorder"], MIN_RATE)
    confirm_note = "" if confirmed is None else (
        f"; {args.confirm:g} s at {MIN_RATE} msg/s: recorder lost {confirmed['recorder']['lost']:.0f}, counter lost "
        f"{confirmed['baseline']['lost']:.0f}")
    rows = [Row("recorder: highest sustained rate with zero loss, observation-sized", best["recorder"],
                best["baseline"], "msg/s", ratio, f"≥ {RATE_GOAL:g}x counter and ≥ {MIN_RATE} msg/s for 60 s",
                ratio >= RATE_GOAL and best["recorder"] >= MIN_RATE and held and args.confirm >= 60,
                note=f"{seconds:g} s per rate, ladder {', '.join(f'{r:g}' for r in rates)}; counter's best{ceiling}; "
                     f"{sum(len(t) for t in texts) / len(texts):.0f} B documents{confirm_note}")]
    write_rows(args.json, rows, {"rates": {str(k): v for k, v in seen.items()}, "seconds": seconds,
                                 "confirm": confirmed})
    return 0


def rate_before(rates: list[float], rate: float, best: float) -> float:
    """The side's best so far must be the ladder's previous rung: a rate counts only if every lower one held."""
    i = rates.index(rate)
    return rates[i - 1] if i else 0.0


if __name__ == "__main__":
    sys.exit(main())
