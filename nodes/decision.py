"""mtd-decide: host one policy of the registry; one action per observation.

    mtd-decide --ros-args -p policy:=random:seed=3
    mtd-decide --ros-args -p policy:=constant -p policy_params:='"{\\"action\\": 1}"'

Observations that are not valid (bad JSON, schema violation, NaN, wrong shape,
unknown task) or that the policy rejects are logged with the reason and dropped.
Observations with ``done`` need no decision and get none.
"""

from __future__ import annotations

import json
import sys
import time

from mtd_ros_nodes.ros_common import (
    ACTION_TOPIC,
    OBSERVATION_TOPIC,
    POLICY_TOPIC,
    RUN_ID_HELP,
    Param,
    StackNode,
    StartupError,
    declare,
    help_text,
    latched_qos,
    reliable_qos,
    run,
)
from std_msgs.msg import String

from mtd_ros.evaluation import PolicySpec
from mtd_ros.messages import (
    OBSERVATION,
    POLICY_INFO,
    MessageError,
    Observation,
    action_doc,
    decode,
    encode,
)
from mtd_ros.params import UsageError
from mtd_ros.policies import PolicyError, check_params, known_policies, make_policy, needs_simulator
from mtd_ros.provenance import checkpoint_hashes, code_identity
from mtd_ros.tasks import check_action


def parameters() -> list[Param]:
    """The decision node's ROS parameters (declared by the node, listed by ``--help``)."""
    names = ", ".join(n for n in known_policies() if not needs_simulator(n))
    return [
        Param("policy", "constant", f"policy from the registry, as name[:key=value,...]: {names}"),
        Param("policy_params", "{}", "JSON object of further keyword arguments for the policy"),
        Param("qos_depth", 100, "depth of the reliable topic queues"),
        Param("wait_action_subscribers", 0, "take observations only once this many subscribers (simulator, "
                                            "recorders) get the actions, so that none of them misses the first ones"),
        Param("run_id", "", RUN_ID_HELP),
    ]


def policy_spec(spec_text: str, params_json: str) -> tuple[str, dict]:
    """The policy name and keyword arguments, checked as far as possible without building the policy.

    A known name that a node can host, parameters that its factory takes: mtd-launch
    calls this before it starts a node (building an expert loads torch models).
    """
    try:
        spec = PolicySpec.parse(spec_text)
        extra = json.loads(params_json or "{}")
    except (ValueError, json.JSONDecodeError) as exc:
        raise UsageError(f"bad policy parameters: {exc}") from None
    if not isinstance(extra, dict):
        raise UsageError(f"policy_params must be a JSON object, got {params_json!r}")
    params = {**spec.params, **extra}
    if needs_simulator(spec.name):
        make_policy(spec.name, **params)  # raises the registry's explanation
    check_params(spec.name, params)
    return spec.name, params


def build_policy(spec_text: str, params_json: str):
    """``name[:key=value,...]`` plus a JSON object of further keyword arguments."""
    try:
        name, params = policy_spec(spec_text, params_json)
        return make_policy(name, **params)
    except (PolicyError, ValueError, OSError) as exc:  # a bad name or parameter, a missing checkpoint
        raise StartupError(str(exc)) from None


class DecisionNode(StackNode):
    def __init__(self) -> None:
        super().__init__("decision")
        p = declare(self, parameters())
        spec, params, depth = p["policy"], p["policy_params"], p["qos_depth"]
        self.wait_listeners = p["wait_action_subscribers"]
        self.run_id = p["run_id"]
        self.policy = build_policy(spec, params)
        self.episode: int | None = None
        self.last_step = -1
        self.answered = 0
        self.dropped = 0
        self.depth = depth
        self.action_pub = self.create_publisher(String, ACTION_TOPIC, reliable_qos(depth))
        self.info_pub = self.create_publisher(String, POLICY_TOPIC, latched_qos())
        self.info_pub.publish(String(data=encode({
            "schema": POLICY_INFO, "node": self.get_fully_qualified_name(), "policy": self.policy.name,
            "spec": spec, "params": json.loads(params or "{}"), "checkpoints": checkpoint_hashes(self.policy),
            "code": code_identity(), **({"run_id": self.run_id} if self.run_id else {})})))
        observations = self.resolve_topic_name(OBSERVATION_TOPIC)
        self.get_logger().info(f"policy {self.policy.name}: observations on {observations}, "
                               f"actions on {self.action_pub.topic_name}")
        self.gate = self.create_timer(0.02, self.open_gate) if self.wait_listeners > 0 else None
        if self.gate is None:
            self.subscribe()

    def open_gate(self) -> None:
        if self.gate is not None and self.matched(self.action_pub, self.wait_listeners):
            self.destroy_timer(self.gate)
            self.gate = None
            self.get_logger().info(f"{self.wait_listeners} action subscribers connected, taking observations")
            self.subscribe()

    def subscribe(self) -> None:
        self.create_subscription(String, OBSERVATION_TOPIC, self.on_observation, reliable_qos(self.depth))

    def drop(self, reason: str) -> None:
        self.dropped += 1
        self.get_logger().warning(f"dropped observation: {reason}")

    def on_observation(self, msg: String) -> None:
        start = time.perf_counter()
        try:
            doc = decode(msg.data, OBSERVATION)
            obs = Observation.from_doc(doc)
        except MessageError as exc:
            self.drop(str(exc))
            return
        if self.is_foreign(doc.get("run_id"), "observations"):
            return
        if obs.done:
            return
        if obs.episode != self.episode or obs.step <= self.last_step:
            self.policy.reset(obs.task, obs.seed)
        self.episode, self.last_step = obs.episode, obs.step
        try:
            action = check_action(int(self.policy.act(obs)))
        except (ValueError, TypeError, KeyError, IndexError) as exc:
            self.drop(f"episode {obs.episode} step {obs.step}: policy {self.policy.name} rejected it: {exc}")
            return
        latency_ms = (time.perf_counter() - start) * 1000.0
        answer = action_doc(obs.episode, obs.step, action, self.policy.name, latency_ms, doc.get("run_id"))
        self.action_pub.publish(String(data=encode(answer)))
        self.answered += 1

    def on_shutdown(self, executor) -> None:
        self.wait_acked([self.action_pub], timeout=2.0)
        foreign = f", ignored {self.foreign} of other runs" if self.foreign else ""
        self.get_logger().info(f"answered {self.answered} observations, dropped {self.dropped}{foreign}")


def main(args: list[str] | None = None) -> int:
    return run(DecisionNode, args, name="decision", help=lambda: help_text("mtd-decide", __doc__, parameters()))


if __name__ == "__main__":
    sys.exit(main())
