"""What every node of the stack shares: loopback DDS, QoS, topic names, the spin loop.

Importing this module keeps DDS discovery on the local host unless the user chose
otherwise, so it must be imported before rclpy is initialised.
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from typing import Callable

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

OBSERVATION_TOPIC = "mtd/observation"
ACTION_TOPIC = "mtd/action"
EPISODE_TOPIC = "mtd/episode"
"""Relative names: a node's namespace (``-r __ns:=/robot1``) and remaps apply to them."""


class StartupError(RuntimeError):
    """A node that cannot start as configured; its message is logged and the process exits 2."""


def reliable_qos(depth: int = 100) -> QoSProfile:
    """Reliable, volatile, keep-last ``depth``: nothing dropped at the stack's rates."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


def describe(text: str, **kwargs) -> ParameterDescriptor:
    return ParameterDescriptor(description=text, **kwargs)


class StackNode(Node):
    """A node the spin loop can ask whether it is finished, and tell to wind down."""

    finished: bool = False
    exit_code: int = 0

    def on_shutdown(self, executor: SingleThreadedExecutor) -> None:
        """Called once after the loop ends (finished or signalled), before the node is destroyed."""

    def drain(self, executor: SingleThreadedExecutor, last_message: Callable[[], float],
              quiet: float = 0.3, limit: float = 5.0) -> None:
        """Keep taking queued messages until ``quiet`` s pass without one (at most ``limit`` s).

        ``last_message`` returns the ``time.monotonic()`` of the latest message received.
        """
        deadline = time.monotonic() + limit
        while time.monotonic() < deadline and time.monotonic() - last_message() < quiet:
            executor.spin_once(timeout_sec=0.05)
        executor.spin_once(timeout_sec=0.05)

    def finish_without_publishers(self, subscriptions: list, grace: float, what: str) -> None:
        """Finish (exit 0) once ``subscriptions`` have had no publisher for ``grace`` s, after having had one.

        A killed simulator's publishers disappear when its DDS participant's lease runs
        out (a few seconds with the loopback profile); the node then winds down the
        usual way (``on_shutdown``: the recorder finishes its bag). ``grace`` <= 0: never.
        """
        if grace <= 0:
            return
        state = {"seen": False, "since": None}

        def check() -> None:
            if self.finished:
                return
            count = sum(sub.get_publisher_count() for sub in subscriptions)
            if count:
                state["seen"], state["since"] = True, None
            elif state["seen"]:
                state["since"] = state["since"] or time.monotonic()
                if time.monotonic() - state["since"] >= grace:
                    self.get_logger().warning(f"no publisher on {what} for {grace:g} s: finishing")
                    self.finished = True

        self.create_timer(0.1, check)

    def wait_acked(self, publishers: list, timeout: float = 5.0) -> None:
        """Wait until reliable subscribers have every message published (so none is lost at exit)."""
        for pub in publishers:
            if pub.get_subscription_count() and not pub.wait_for_all_acked(Duration(seconds=timeout)):
                self.get_logger().warning(f"{pub.topic_name}: not every subscriber acknowledged in {timeout:.0f} s")


def run(make_node: Callable[[], StackNode], args: list[str] | None = None, name: str = "mtd") -> int:
    """Init rclpy, spin the node until it is finished or SIGINT/SIGTERM arrives, shut down.

    rclpy's own signal handlers would shut the context down at once; ours only ask
    the loop to stop, so the node can still drain its queues (the recorder does)
    before it is destroyed. Returns the process exit status.
    """
    args = sys.argv if args is None else args
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    node = None
    try:
        try:
            node = make_node()
        except StartupError as exc:
            rclpy.logging.get_logger(name).error(str(exc))
            return 2
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop.is_set() and not node.finished:
            executor.spin_once(timeout_sec=0.1)
        if stop.is_set() and not node.finished:
            node.get_logger().info("interrupted, shutting down")
        node.on_shutdown(executor)
        return node.exit_code
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()

