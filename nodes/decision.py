"""mtd-decide: host one policy of the registry; one action per observation.

    mtd-decide --ros-args -p policy:=random:seed=3
    mtd-decide --ros-args -p policy:=constant -p policy_params:='"{\\"action\\": 1}"'

Observations that are not valid (too large or too deeply nested, bad JSON, schema
violation, NaN, wrong shape, unknown task, other features than the env's), that
repeat an (episode, step) already answered, or that the policy rejects are logged
with the reason, counted by kind, and dropped. Observations with ``done`` need no
decision and get none. Any other well-formed observation is answered, whatever its
episode and step: only the simulator knows which (episode, step) it waits for, and
it ignores the rest. (A filter here on "the current episode" could be steered by
one stray document into dropping the real ones; remembering what was answered
cannot. A replayed bag starts its episodes again at step 0, which forgets them.)

``scenario`` takes the simulator's ``key=value`` overrides (``mtd-launch`` passes
them), so that a policy that models the ego (the rule) sees the same max speed and
decision period as the simulator.
"""

from __future__ import annotations

import json
import sys
import time
from collections import Counter, OrderedDict

from mtd_ros_nodes.ros_common import (
    ACTION_TOPIC,
    OBSERVATION_TOPIC,
    StackNode,
    StartupError,
    describe,
    reliable_qos,
    run,
)
from rcl_interfaces.msg import ParameterType
from std_msgs.msg import String

from mtd_ros.env import FEATURES, ScenarioConfig
from mtd_ros.evaluation import PolicySpec, parse_assignments
from mtd_ros.messages import (
    OBSERVATION,
    MessageError,
    Observation,
    action_doc,
    decode,
    encode,
)
from mtd_ros.policies import PolicyError, make_policy
from mtd_ros.tasks import check_action


ANSWERED_EPISODES = 16
MAX_STEPS = 10_000


def build_policy(spec_text: str, params_json: str, scenario: list[str] | None = None):
    """``name[:key=value,...]`` plus a JSON object of further keyword arguments, for ``scenario`` overrides."""
    try:
        spec = PolicySpec.parse(spec_text)
        extra = json.loads(params_json or "{}")
    except (ValueError, json.JSONDecodeError) as exc:
        raise StartupError(f"bad policy parameters: {exc}") from None
    if not isinstance(extra, dict):
        raise StartupError(f"policy_params must be a JSON object, got {params_json!r}")
    try:
        config = ScenarioConfig().replace(**parse_assignments(filter(None, scenario or []), "scenario"))
    except (TypeError, ValueError) as exc:
        raise StartupError(f"bad scenario: {exc}") from None
    try:
        return make_policy(spec.name, scenario=config, **{**spec.params, **extra})
    except (PolicyError, ValueError, OSError) as exc:  # a bad name or parameter, a missing checkpoint
        raise StartupError(str(exc)) from None


class DecisionNode(StackNode):
    def __init__(self) -> None:
        super().__init__("decision")
        spec = self.declare_parameter(
            "policy", "constant",
            describe("policy from the registry, as name[:key=value,...] (constant, random, rule, expert, gpt)"),
        ).value
        params = self.declare_parameter(
            "policy_params", "{}", describe("JSON object of keyword arguments for the policy")
        ).value
        scenario = self.declare_parameter("scenario", [""], describe(
            "the simulator's ScenarioConfig overrides as key=value (max_speed, policy_frequency, ...)",
            type=ParameterType.PARAMETER_STRING_ARRAY)).value
        depth = self.declare_parameter("qos_depth", 1000, describe(
            "depth of the reliable topic queues (a burst of junk must not push real messages out)")).value
        self.wait_listeners = self.declare_parameter("wait_action_subscribers", 0, describe(
            "take observations only once this many subscribers (simulator, recorders) get the actions, "
            "so that none of them misses the first ones")).value
        peer_timeout = self.declare_parameter("peer_timeout", 0.0, describe(
            "exit 0 once the observation topic has had no publisher for this many seconds, after having had "
            "one (the simulator is gone); 0: never, the launcher stops the node")).value
        self.policy = build_policy(spec, params, list(scenario))
        self.episode: int | None = None
        self.last_step = -1
        self.answered_steps: OrderedDict[int, set[int]] = OrderedDict()
        """steps answered per recent episode (at most ANSWERED_EPISODES), to drop repeats"""
        self.answered = 0
        self.dropped: Counter = Counter()
        self.depth = depth
        self.peer_timeout = float(peer_timeout)
        self.action_pub = self.create_publisher(String, ACTION_TOPIC, reliable_qos(depth))
        observations = self.resolve_topic_name(OBSERVATION_TOPIC)
        self.get_logger().info(f"policy {self.policy.name}: observations on {observations}, "
                               f"actions on {self.action_pub.topic_name}")
        self.gate = self.create_timer(0.02, self.open_gate) if self.wait_listeners > 0 else None
        if self.gate is None:
            self.subscribe()

    def open_gate(self) -> None:
        if self.gate is not None and self.action_pub.get_subscription_count() >= self.wait_listeners:
            self.destroy_timer(self.gate)
            self.gate = None
            self.get_logger().info(f"{self.wait_listeners} action subscribers connected, taking observations")
            self.subscribe()

    def subscribe(self) -> None:
        sub = self.create_subscription(String, OBSERVATION_TOPIC, self.on_observation, reliable_qos(self.depth))
        self.finish_without_publishers([sub], self.peer_timeout, sub.topic_name)

    def drop(self, reason: str, kind: str) -> None:
        self.dropped[kind] += 1
        self.get_logger().warning(f"dropped observation: {reason}")

    def on_observation(self, msg: String) -> None:
        start = time.perf_counter()
        try:
            obs = Observation.from_doc(decode(msg.data, OBSERVATION))
        except MessageError as exc:
            self.drop(str(exc), exc.kind)
            return
        if obs.features != FEATURES:
            self.drop(f"features {list(obs.features)}, the policies read {list(FEATURES)}", "features")
            return
        if obs.done:
            return
        steps = self.answered_steps.setdefault(obs.episode, set())
        self.answered_steps.move_to_end(obs.episode)
        if obs.step == 0:
            steps.clear()  # the episode starts (again): a new run, or a bag replayed once more
        elif obs.step in steps:
            self.drop(f"episode {obs.episode} step {obs.step} was answered already", "repeat")
            return
        if len(steps) >= MAX_STEPS:
            steps.clear()
        steps.add(obs.step)
        while len(self.answered_steps) > ANSWERED_EPISODES:
            self.answered_steps.popitem(last=False)
        if obs.episode != self.episode or obs.step <= self.last_step:
            self.policy.reset(obs.task, obs.seed)
        self.episode, self.last_step = obs.episode, obs.step
        try:
            action = check_action(int(self.policy.act(obs)))
        except (ValueError, TypeError, KeyError, IndexError) as exc:
            self.drop(f"episode {obs.episode} step {obs.step}: policy {self.policy.name} rejected it: {exc}",
                      "policy")
            return
        latency_ms = (time.perf_counter() - start) * 1000.0
        doc = action_doc(obs.episode, obs.step, action, self.policy.name, latency_ms)
        self.action_pub.publish(String(data=encode(doc)))
        self.answered += 1

    def on_shutdown(self, executor) -> None:
        self.wait_acked([self.action_pub], timeout=2.0)
        kinds = ", ".join(f"{kind}: {n}" for kind, n in sorted(self.dropped.items()))
        self.get_logger().info(f"answered {self.answered} observations, dropped {sum(self.dropped.values())}"
                               + (f" ({kinds})" if kinds else ""))


def main(args: list[str] | None = None) -> int:
    return run(DecisionNode, args, name="decision")


if __name__ == "__main__":
    sys.exit(main())
