"""mtd swap: hand the car to another running decision node (hot swap), through the simulator's parameters.

    mtd swap gpt                       the car follows the shadow node gpt from the next step on
    mtd swap rule                      back to the primary decision node (named by its policy)
    mtd swap gpt --namespace /car1     the simulator of the stack in /car1

A thin ROS parameter client: it finds the simulator node (``simulator`` or
``simulator_<run_id>``, as mtd-launch names it) in the namespace, sets its
``driver`` parameter through the SetParameters service and prints the simulator's
answer. The simulator refuses a node it does not know and one that has not
answered recently (``swap_freshness``): the reason is printed and the exit status
is 2. ``ros2 param set /simulator_<run_id> driver gpt`` does the same where the
ros2 CLI is installed.
"""

from __future__ import annotations

import argparse
import sys
import time

from mtd_ros.cli import HelpFormatter, OneLineParser, plain

SIMULATOR = "simulator"


class SwapError(RuntimeError):
    """No swap could be asked for (no simulator, no parameter service); the message says why."""


def simulators(node, namespace: str) -> list[str]:
    """Full names of the simulator nodes in ``namespace`` that the graph shows now."""
    return sorted(f"{ns.rstrip('/')}/{name}" for name, ns in node.get_node_names_and_namespaces()
                  if ns == namespace and (name == SIMULATOR or name.startswith(f"{SIMULATOR}_")))


def find_simulator(node, executor, namespace: str, timeout: float) -> str:
    """The one simulator in ``namespace``; waits up to ``timeout`` s for discovery to show it."""
    deadline = time.monotonic() + timeout
    found = simulators(node, namespace)
    while not found and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.1)
        found = simulators(node, namespace)
    if not found:
        raise SwapError(f"no simulator node in namespace {namespace} within {timeout:g} s: is a run going? "
                        "(mtd-launch drive --mode realtime --shadow gpt)")
    if len(found) > 1:
        raise SwapError(f"several simulators in namespace {namespace}: {', '.join(found)}; choose one with --node")
    return found[0]


def request_swap(driver: str, namespace: str = "/", simulator: str | None = None,
                 timeout: float = 15.0) -> tuple[bool, str, str]:
    """Ask the simulator to follow ``driver``: (accepted, what happens or why not, the simulator's name).

    rclpy returns the reason of a refusal only, so an accepted swap is described by
    the ``Swap`` document the simulator publishes when the new node takes over.
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from std_msgs.msg import String

    from mtd_ros.wire.messages import SWAP, MessageError, decode
    from mtd_ros_nodes.ros_common import SWAP_TOPIC, reliable_qos

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node(f"mtd_swap_{time.monotonic_ns() % 10**9}", context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        swaps: list[dict] = []

        def on_swap(msg: String) -> None:
            try:
                swaps.append(decode(msg.data, SWAP))
            except MessageError:
                pass

        node.create_subscription(String, f"{namespace.rstrip('/')}/{SWAP_TOPIC}", on_swap, reliable_qos())
        if simulator:
            target = simulator if simulator.startswith("/") else f"{namespace.rstrip('/')}/{simulator}"
        else:
            target = find_simulator(node, executor, namespace, timeout)
        client = AsyncParameterClient(node, target)
        if not client.wait_for_services(timeout_sec=timeout):
            raise SwapError(f"{target} offers no parameter service within {timeout:g} s: is it running?")
        values = wait_for(executor, client.get_parameters(["driver", "primary"]), target, timeout).values
        if (values[0].string_value or values[1].string_value) == driver:
            return True, f"the car follows {driver} already", target
        (result,) = wait_for(executor, client.set_parameters([Parameter("driver", Parameter.Type.STRING, driver)]),
                             target, timeout).results
        if not result.successful:
            return False, result.reason, target
        deadline = time.monotonic() + timeout
        while not any(doc["to"] == driver for doc in swaps) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        doc = next((doc for doc in swaps if doc["to"] == driver), None)
        if doc is None:
            return True, f"accepted: the car follows {driver} from the next step on", target
        return True, (f"the car follows {driver} from episode {doc['episode']} step {doc['step']} on "
                      f"(was {doc['from']}; actions on {doc['to_topic']})"), target
    finally:
        rclpy.try_shutdown(context=context)


def wait_for(executor, future, target: str, timeout: float):
    """The service response behind ``future``; ``SwapError`` if none comes within ``timeout`` s."""
    executor.spin_until_future_complete(future, timeout_sec=timeout)
    if not future.done() or future.result() is None:
        raise SwapError(f"{target} did not answer within {timeout:g} s")
    return future.result()


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("driver", help="the decision node the car follows from the next step on: a shadow's name "
                                       "(its policy's, e.g. gpt) or the primary's")
    parser.add_argument("--namespace", default="/", help="namespace of the stack (mtd-launch --namespace)")
    parser.add_argument("--node", help="the simulator node's name, if the namespace has several "
                                       "(simulator_<run_id>)")
    parser.add_argument("--timeout", type=float, default=15.0,
                        help="seconds to wait for discovery and for the simulator's answer")


def cmd_swap(args: argparse.Namespace) -> int:
    namespace = "/" + args.namespace.strip("/")
    try:
        accepted, reason, target = request_swap(args.driver, namespace, args.node, args.timeout)
    except SwapError as exc:
        print(f"mtd swap: {exc}", file=sys.stderr)
        return 2
    if not accepted:
        print(f"mtd swap: refused by {target}: {reason}", file=sys.stderr)
        return 2
    print(f"{target}: {reason}")
    return 0


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """``mtd swap`` on the ``mtd`` command line (rclpy is imported only when it runs)."""
    parser = subparsers.add_parser("swap", help="hot swap: the car follows another running decision node",
                                   description=plain(__doc__), formatter_class=HelpFormatter)
    add_arguments(parser)
    parser.set_defaults(func=cmd_swap)


def main(argv: list[str] | None = None) -> int:
    parser = OneLineParser(prog="mtd swap", description=plain(__doc__), formatter_class=HelpFormatter)
    add_arguments(parser)
    return cmd_swap(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
