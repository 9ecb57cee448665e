"""What every node of the stack shares: loopback DDS, QoS, topic names, the spin loop.

Importing this module keeps DDS discovery on the local host unless the user chose
otherwise, so it must be imported before rclpy is initialised.
"""

from __future__ import annotations

import signal
import sys
import textwrap
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

import rclpy
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.duration import Duration
from rclpy.exceptions import InvalidHandle
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.subscription import Subscription

from mtd_ros_nodes.dds import HostsError, apply_dds_options

OBSERVATION_TOPIC = "mtd/observation"
ACTION_TOPIC = "mtd/action"
EPISODE_TOPIC = "mtd/episode"
TEACHER_TOPIC = "mtd/teacher"
POLICY_TOPIC = "mtd/policy"
SWAP_TOPIC = "mtd/swap"
"""Relative names: a node's namespace (``-r __ns:=/robot1``) and remaps apply to them."""

SHADOW_NAMESPACE = "shadow"
"""A shadow decision node NAME runs in namespace ``<ns>/shadow/NAME``: its actions are on ``shadow/NAME/mtd/action``."""


def shadow_topic(name: str, topic: str = ACTION_TOPIC) -> str:
    """The relative name of a shadow decision node's ``topic`` (``shadow/gpt/mtd/action``)."""
    return f"{SHADOW_NAMESPACE}/{name}/{topic}"


def nested(inner: str, outer: str) -> bool:
    """Namespace ``inner`` is ``outer`` or below it (``/car1/shadow/gpt`` is below ``/car1`` and ``/``)."""
    return inner == outer or outer == "/" or inner.startswith(outer.rstrip("/") + "/")


def take_queued(sub: Subscription) -> tuple | None:
    """The next message already queued on ``sub``, as its callback would get it, or None.

    What the executor does before each callback (rclpy's own ``take_message``), so a
    callback can take a burst of queued messages in one go instead of one executor
    round each, which costs more than the recorder's own work per message
    (bench/recorder_throughput.py).
    """
    try:
        with sub.handle:
            return sub.handle.take_message(sub.msg_type, sub.raw)
    except InvalidHandle:  # destroyed meanwhile
        return None


class StartupError(RuntimeError):
    """A node that cannot start as configured; its message is logged and the process exits 2."""


def reliable_qos(depth: int = 100) -> QoSProfile:
    """Reliable, volatile, keep-last ``depth``: nothing dropped at the stack's rates."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


def latched_qos() -> QoSProfile:
    """Reliable, transient local, keep-last 1: a late subscriber still gets the one message (policy info)."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


RUN_ID_HELP = ("identity of the run this node belongs to (mtd-launch sets it; its nodes are named "
               "<role>_<run_id>): messages of other runs are ignored and counted; empty: take every message")


@dataclass(frozen=True)
class Param:
    """One declared ROS parameter: the node declares it and ``--help`` lists it from the same entry."""

    name: str
    default: Any
    description: str
    array_of: type | None = None
    """element type of a list parameter (its default may be empty)"""

    @property
    def type_name(self) -> str:
        names = {bool: "bool", int: "integer", float: "double", str: "string"}
        if isinstance(self.default, list):
            return f"{names[self.array_of or str]} array"
        return names[type(self.default)]

    def descriptor(self) -> ParameterDescriptor:
        arrays = {str: ParameterType.PARAMETER_STRING_ARRAY, float: ParameterType.PARAMETER_DOUBLE_ARRAY,
                  int: ParameterType.PARAMETER_INTEGER_ARRAY}
        if self.array_of is None:
            return ParameterDescriptor(description=self.description)
        return ParameterDescriptor(description=self.description, type=arrays[self.array_of])


def declare(node: Node, params: list[Param]) -> dict[str, Any]:
    """Declare every parameter of the table; their values (defaults, params files, ``-p``) by name."""
    return {p.name: node.declare_parameter(p.name, p.default, p.descriptor()).value for p in params}


def help_text(prog: str, doc: str, params: list[Param]) -> str:
    """``--help`` of a node: what it does, then every ROS parameter with its type, default and description."""
    from mtd_ros.cli import plain

    def shown(value: Any) -> str:
        if isinstance(value, list):
            return "[" + ", ".join(map(shown, value)) + "]"
        return ("true" if value else "false") if isinstance(value, bool) else repr(value) if value == "" else str(value)

    lines = [f"usage: {prog} [-h] [--ros-args [-p NAME:=VALUE ...] [--params-file FILE] [-r FROM:=TO ...]]",
             "", plain(doc), "", "ROS parameters (--ros-args -p NAME:=VALUE, or a --params-file):"]
    for p in params:
        lines.append(f"  {p.name} ({p.type_name}, default: {shown(p.default)})")
        lines += textwrap.wrap(p.description, 100, initial_indent=" " * 6, subsequent_indent=" " * 6)
    lines += ["", "Namespaces and remapping work as for any ROS 2 node: -r __ns:=/car1, -r mtd/action:=/other.",
              "Several hosts: --dds-address IP --dds-peers IP,... (before --ros-args) puts DDS on this host's "
              "address and 127.0.0.1 only, with unicast discovery of the peers (docs/hosts.md)."]
    return "\n".join(lines)


def wants_help(args: list[str]) -> bool:
    """``-h``/``--help`` anywhere after the program name, ``--ros-args --help`` included (rcl refuses it)."""
    return any(a in ("-h", "--help") for a in args[1:])


class StackNode(Node):
    """A node the spin loop can ask whether it is finished, and tell to wind down."""

    finished: bool = False
    exit_code: int = 0
    run_id: str = ""
    foreign: int = 0
    """messages of other runs ignored"""

    def is_foreign(self, run_id: str | None, what: str) -> bool:
        """A message of another run, when this node has a run identity: counted, the first one logged."""
        if not self.run_id or run_id == self.run_id:
            return False
        if not self.foreign:
            self.get_logger().warning(f"ignoring {what} of another run ({run_id or 'no run_id'})")
        self.foreign += 1
        return True

    def in_run(self, node_name: str, namespace: str) -> bool:
        """Whether a node of the graph belongs to this node's run (mtd-launch names them ``<role>_<run_id>``).

        Its namespace is this node's, or above or below it: a shadow decision node runs
        in ``<ns>/shadow/<name>`` beside the simulator and recorder in ``<ns>``.
        """
        if not self.run_id:
            return True
        mine = self.get_namespace()
        return node_name.endswith(f"_{self.run_id}") and (nested(namespace, mine) or nested(mine, namespace))

    def matched(self, endpoint: Publisher | Subscription, needed: int) -> bool:
        """``endpoint`` of this node is matched with ``needed`` peers (publishers: subscribers; and back).

        Without a run identity any peers count. With one, ``needed`` of them must be
        nodes of this run, and every endpoint the graph shows must be matched, ours
        among them: the graph alone would not say that a first message gets through.
        """
        is_pub = isinstance(endpoint, Publisher)
        count = endpoint.get_subscription_count() if is_pub else endpoint.get_publisher_count()
        if not self.run_id:
            return count >= needed
        infos = (self.get_subscriptions_info_by_topic if is_pub else self.get_publishers_info_by_topic)(
            endpoint.topic_name)
        return sum(self.in_run(i.node_name, i.node_namespace) for i in infos) >= needed and count >= len(infos)

    def run_subscribers(self, topic: str) -> int:
        """Subscriptions to ``topic`` (resolved name) of this run's nodes, this one's included."""
        return sum(self.in_run(i.node_name, i.node_namespace) for i in self.get_subscriptions_info_by_topic(topic))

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


def run(make_node: Callable[[], StackNode], args: list[str] | None = None, name: str = "mtd",
        help: Callable[[], str] | None = None) -> int:
    """Init rclpy, spin the node until it is finished or SIGINT/SIGTERM arrives, shut down.

    rclpy's own signal handlers would shut the context down at once; ours only ask
    the loop to stop, so the node can still drain its queues (the recorder does)
    before it is destroyed. With ``-h``/``--help`` it prints ``help()`` and starts
    nothing. Returns the process exit status.
    """
    args = sys.argv if args is None else args
    if help is not None and wants_help(args):
        print(help())
        return 0
    try:
        args = apply_dds_options(args)
    except HostsError as exc:
        rclpy.logging.get_logger(name).error(str(exc))
        return 2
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

