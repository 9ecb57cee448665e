"""mtd-play: replay a bag onto its topics with the recorded timing (like ``ros2 bag play``).

    mtd-play runs/bag_x --rate 2 --loop --topics /mtd/observation --remap /mtd/observation:=/other
    mtd-play runs/bag_x --topics /mtd/observation --wait-subscribers 1 --loops 3

Messages are published as recorded (serialised, no re-encoding) on the schedule of
``mtd_ros.bag.replay.schedule``: spaced by their log times divided by ``--rate``, each
loop starting where the last one ended. ``--wait-subscribers N`` holds the start until
every played topic has N subscribers. ROS arguments (``--ros-args ...``) go to
the node as usual.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time

import rclpy
from rclpy.duration import Duration
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import String

from mtd_ros.bag import STRING_TYPE, BagError, bag_files, read_messages, topic_names
from mtd_ros.bag.replay import parse_remaps, schedule
from mtd_ros.cli import HelpFormatter, OneLineParser, plain
from mtd_ros_nodes.dds import HostsError, apply_dds_options
from mtd_ros_nodes.ros_common import reliable_qos, wants_help


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = OneLineParser(prog="mtd-play", description=plain(__doc__), formatter_class=HelpFormatter)
    parser.add_argument("bag", help="a bag folder or one .mcap file")
    parser.add_argument("--rate", type=float, default=1.0, help="playback speed factor (2: twice as fast)")
    loop = parser.add_mutually_exclusive_group()
    loop.add_argument("--loop", action="store_true", help="play the bag again and again until interrupted")
    loop.add_argument("--loops", type=int, default=1, metavar="N", help="play the bag N times")
    parser.add_argument("--topics", nargs="+", metavar="TOPIC", help="play only these topics")
    parser.add_argument("--remap", nargs="+", default=[], metavar="FROM:=TO", help="publish topic FROM on TO")
    parser.add_argument("--wait-subscribers", type=int, default=0, metavar="N",
                        help="start once every played topic has N subscribers (0: at once)")
    parser.add_argument("--wait-timeout", type=float, default=60.0, help="seconds to wait for them (then exit 1)")
    parser.add_argument("--qos-depth", type=int, default=1000, help="depth of the reliable publisher queues")
    args = parser.parse_args(argv)
    if args.rate <= 0:
        parser.error("--rate must be positive")
    if args.loops < 1:
        parser.error("--loops must be at least 1")
    try:
        args.remaps = parse_remaps(args.remap)
    except ValueError as exc:
        parser.error(f"--remap: {exc}")
    return args


class Player:
    def __init__(self, node, args: argparse.Namespace, stop: threading.Event) -> None:
        self.node, self.args, self.stop = node, args, stop
        available = topic_names(args.bag, encoding="cdr")  # the ROS topics: a Foxglove scene is not played
        wanted = args.topics or available
        missing = sorted(set(wanted) - set(available))
        if missing:
            raise BagError(f"not in the bag: {', '.join(missing)}; it has {', '.join(available)}")
        qos = reliable_qos(args.qos_depth)
        self.topics = wanted
        self.publishers = {}  # by the topic published on
        for out in dict.fromkeys(args.remaps.get(t, t) for t in wanted):
            self.publishers[out] = node.create_publisher(String, out, qos)
        self.published = 0

    def wait_for_subscribers(self) -> bool:
        n = self.args.wait_subscribers
        deadline = time.monotonic() + self.args.wait_timeout
        while n > 0 and not self.stop.is_set():
            if all(p.get_subscription_count() >= n for p in self.publishers.values()):
                return True
            if time.monotonic() > deadline:
                return False
            self.stop.wait(0.02)
        return True

    def play(self) -> None:
        """Publish on the schedule until it ends or ``stop`` is set."""
        args, topics = self.args, self.topics

        def read():
            return (m for m in read_messages(args.bag, topics) if m.type_name in ("", STRING_TYPE))

        start = time.monotonic()
        for item in schedule(read, args.rate, None if args.loop else args.loops, topics, args.remaps):
            if self.stop.wait(max(0.0, start + item.offset - time.monotonic())):
                break
            self.publishers[item.topic].publish(item.message.data)
            self.published += 1

    def finish(self) -> None:
        for pub in self.publishers.values():
            if pub.get_subscription_count():
                pub.wait_for_all_acked(Duration(seconds=5.0))


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv if argv is None else argv
    try:
        argv = apply_dds_options(argv)
    except HostsError as exc:
        print(f"mtd-play: {exc}", file=sys.stderr)
        return 2
    split = argv.index("--ros-args") if "--ros-args" in argv else len(argv)
    if wants_help(argv[:1] + argv[split:]):  # rcl does not know --help
        parse_args(["--help"])
    args = parse_args(argv[1:split])  # FROM:=TO of --remap must not reach rcl as a legacy remap rule
    rclpy.init(args=argv[:1] + argv[split:], signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    node = rclpy.create_node("player")
    log = node.get_logger()
    try:
        try:
            player = Player(node, args, stop)
        except BagError as exc:
            log.error(str(exc))
            return 2
        names = {t: player.publishers[args.remaps.get(t, t)].topic_name for t in player.topics}
        targets = ", ".join(f"{t} -> {out}" if t != out else t for t, out in names.items())
        loops = "for ever" if args.loop else f"{args.loops} time{'s' if args.loops > 1 else ''}"
        log.info(f"playing {', '.join(f.name for f in bag_files(args.bag))} at rate {args.rate:g}, {loops}: {targets}")
        if not player.wait_for_subscribers():
            log.error(f"no {args.wait_subscribers} subscribers on every topic after {args.wait_timeout:g} s")
            return 1
        player.play()
        player.finish()
        log.info(f"published {player.published} messages" + (" (interrupted)" if stop.is_set() else ""))
        return 0
    except BagError as exc:
        log.error(str(exc))
        return 2
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
