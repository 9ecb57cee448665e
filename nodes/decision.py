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

A policy with the ``observe_executed`` hook (``gpt``) is told the action the car
executed on the step before, from the observation's ``executed``, whenever that is
not what this node answered: a realtime fallback, or the driver's action while this
node runs in shadow mode. Its context is then the car's real history, so a swap to
it needs no warm-up. After each answer is published the node calls the policy's
``prepare`` hook where it has one (``gpt``: the keys and values of the window that
slides at the next step), so that work is not in the next decision's latency.

``scenario`` takes the simulator's ``key=value`` overrides (``mtd-launch`` passes
them), so that a policy that models the ego (the rule) sees the same max speed and
decision period as the simulator.

An observation that waited a whole decision period in the queue (its message info's
``received_timestamp``: the node was busy with a slow decision, in realtime mode) can
only be answered late, and the simulator has executed its fallback already. A policy
with a ``late`` attribute (``imagined``, ``gpt:check=imagined``) gets it set, and skips
its costly part: the policy still sees the step, but the node does not fall further
behind. In lockstep nothing waits that long. With ``deadline`` (realtime: mtd-launch sets
it), a policy with a ``deadline`` attribute is told when the answer is due (the
observation's arrival plus that fraction of the period), and a check plays only the
alternatives that fit before it.
"""

from __future__ import annotations

import json
import sys
import time
from collections import OrderedDict

from std_msgs.msg import String

from mtd_ros.core.params import UsageError, parse_assignments
from mtd_ros.core.provenance import checkpoint_hashes, code_identity
from mtd_ros.core.scenario import FEATURES, ScenarioConfig
from mtd_ros.core.tasks import check_action
from mtd_ros.core.throttle import ThrottledLog
from mtd_ros.policies import (
    PolicyError,
    check_params,
    known_policies,
    make_policy,
    needs_simulator,
)
from mtd_ros.policies.base import PolicySpec
from mtd_ros.wire.messages import (
    POLICY_INFO,
    MessageError,
    action_doc,
    decode_observation,
    encode,
)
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

ANSWERED_EPISODES = 16
MAX_STEPS = 10_000


def parameters(list_policies: bool = False) -> list[Param]:
    """The decision node's ROS parameters (declared by the node, listed by ``--help``).

    ``list_policies`` (``--help``) names the policies it can host: that imports every
    policy's module (torch for the expert and gpt ones), so the node and the
    launcher's checks do without it.
    """
    names = ": " + ", ".join(n for n in known_policies() if not needs_simulator(n)) if list_policies else ""
    return [
        Param("policy", "constant", f"policy from the registry, as name[:key=value,...]{names}"),
        Param("policy_params", "{}", "JSON object of further keyword arguments for the policy"),
        Param("scenario", [""], "the simulator's ScenarioConfig overrides as key=value (max_speed, "
                                "policy_frequency, ...): a policy that models the ego (the rule) needs them", str),
        Param("qos_depth", 1000, "depth of the reliable topic queues (a burst of junk must not push real "
                                 "messages out)"),
        Param("peer_timeout", 0.0, "exit 0 once the observation topic has had no publisher for this many seconds, "
                                   "after having had one (the simulator is gone); 0: never, the launcher stops "
                                   "the node"),
        Param("wait_action_subscribers", 0, "take observations only once this many subscribers (simulator, "
                                            "recorders) get the actions, so that none of them misses the first ones"),
        Param("deadline", 0.0, "realtime: an answer is due this fraction of a decision period after its observation "
                               "arrived, and a policy with a deadline (a check) plays only what fits before it; 0: "
                               "none (lockstep: decisions must not depend on timing). mtd-launch --mode realtime "
                               f"sets {REALTIME_DEADLINE}"),
        Param("run_id", "", RUN_ID_HELP),
    ]


REALTIME_DEADLINE = 0.9
"""the ``deadline`` mtd-launch gives a realtime decision node: a tenth of the period left for the answer's way"""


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


def scenario_config(scenario: list[str] | None) -> ScenarioConfig:
    """The simulator's scenario from its ``key=value`` overrides (the ``scenario`` parameter)."""
    return ScenarioConfig().replace(**parse_assignments(filter(None, scenario or []), "scenario"))


def build_policy(spec_text: str, params_json: str, scenario: list[str] | None = None):
    """``name[:key=value,...]`` plus a JSON object of further keyword arguments, for ``scenario`` overrides."""
    try:
        name, params = policy_spec(spec_text, params_json)
        return make_policy(name, scenario=scenario_config(scenario), **params)
    except (PolicyError, ValueError, OSError) as exc:  # a bad name or parameter, a missing checkpoint
        raise StartupError(str(exc)) from None


class DecisionNode(StackNode):
    def __init__(self) -> None:
        super().__init__("decision")
        p = declare(self, parameters())
        spec, params, depth = p["policy"], p["policy_params"], p["qos_depth"]
        self.wait_listeners = p["wait_action_subscribers"]
        self.run_id = p["run_id"]
        peer_timeout = p["peer_timeout"]
        if not 0.0 <= float(p["deadline"]) < 1.0:
            raise StartupError(f"deadline is a fraction of the decision period in [0, 1) (0: none), "
                               f"got {p['deadline']}")
        self.policy = build_policy(spec, params, list(p["scenario"]))
        self.period_ns = int(1e9 / scenario_config(list(p["scenario"])).policy_frequency)
        self.due_ns = int(float(p["deadline"]) * self.period_ns)
        self.late = 0
        """observations that had waited a decision period in the queue: answered late, cheaply (``policy.late``)"""
        self.episode: int | None = None
        self.last_step = -1
        self.last_answer: tuple[int, int, int] | None = None
        """(episode, step, action) of the latest answer"""
        self.answered_steps: OrderedDict[int, set[int]] = OrderedDict()
        """steps answered per recent episode (at most ANSWERED_EPISODES), to drop repeats"""
        self.answered = 0
        self.dropped = ThrottledLog(self.get_logger().warning)
        """every dropped observation, counted by kind; at most one log line a second per kind"""
        self.depth = depth
        self.peer_timeout = float(peer_timeout)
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
        sub = self.create_subscription(String, OBSERVATION_TOPIC, self.on_observation, reliable_qos(self.depth))
        self.finish_without_publishers([sub], self.peer_timeout, sub.topic_name)

    def drop(self, reason: str, kind: str) -> None:
        self.dropped(kind, f"dropped observation: {reason}")

    def on_observation(self, msg: String, info: dict) -> None:
        start = time.perf_counter()
        received = int(info.get("received_timestamp") or 0) if isinstance(info, dict) else 0
        late = received > 0 and time.time_ns() - received >= self.period_ns
        try:
            doc, obs = decode_observation(msg.data)
        except MessageError as exc:
            self.drop(str(exc), exc.kind)
            return
        if obs.features != FEATURES:
            self.drop(f"features {list(obs.features)}, the policies read {list(FEATURES)}", "features")
            return
        if self.is_foreign(doc.get("run_id"), "observations"):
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
        executed = obs.executed
        if (executed is not None and hasattr(self.policy, "observe_executed")
                and self.last_answer != (obs.episode, obs.step - 1, executed)):
            self.policy.observe_executed(int(executed))
        if hasattr(self.policy, "late"):
            self.policy.late = late
        if hasattr(self.policy, "deadline"):
            self.policy.deadline = (received + self.due_ns) / 1e9 if self.due_ns and received else None
        self.late += late
        try:
            action = check_action(int(self.policy.act(obs)))
        except (ValueError, TypeError, KeyError, IndexError) as exc:
            self.drop(f"episode {obs.episode} step {obs.step}: policy {self.policy.name} rejected it: {exc}",
                      "policy")
            return
        latency_ms = (time.perf_counter() - start) * 1000.0
        answer = action_doc(obs.episode, obs.step, action, self.policy.name, latency_ms, doc.get("run_id"))
        self.action_pub.publish(String(data=encode(answer)))
        self.last_answer = (obs.episode, obs.step, action)
        self.answered += 1
        if hasattr(self.policy, "prepare"):
            self.policy.prepare()  # work for the next decision that needs no new observation, after the answer

    def on_shutdown(self, executor) -> None:
        self.wait_acked([self.action_pub], timeout=2.0)
        self.dropped.flush()
        kinds = ", ".join(f"{kind}: {n}" for kind, n in sorted(self.dropped.counts.items()))
        foreign = f", ignored {self.foreign} of other runs" if self.foreign else ""
        foreign += f", {self.late} answered late (they had waited a period)" if self.late else ""
        cut = int(getattr(self.policy, "cut", 0))
        foreign += f", {cut} checks cut short by the deadline" if cut else ""
        self.get_logger().info(f"answered {self.answered} observations, dropped {sum(self.dropped.counts.values())}"
                               + (f" ({kinds})" if kinds else "") + foreign)


def main(args: list[str] | None = None) -> int:
    return run(DecisionNode, args, name="decision", help=lambda: help_text("mtd-decide", __doc__, parameters(list_policies=True)))


if __name__ == "__main__":
    sys.exit(main())
