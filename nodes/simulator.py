"""mtd-sim: run the intersection episodes of a plan, in lockstep with the decision or in real time.

    mtd-sim --ros-args -p tasks:=[left,right] -p episodes:=5 -p seed:=0 -p mode:=lockstep

The episodes are ``episode_plan(tasks, episodes, seed)`` stepped by ``Simulation``,
exactly as ``mtd evaluate`` runs them in-process. ``lockstep``: publish the
observation, step on the action answering that (episode, step); none within
``action_timeout`` ends the episode as ``decision_timeout``. ``realtime``: step
every 1/policy_frequency s of wall clock; a step without its action gets the safe
fallback (slow down), counted in the end event's ``fallbacks``. Exits 0 after the
last episode.

Shadow mode: ``shadows:=[gpt]`` subscribes the actions of a decision node NAME in
namespace ``shadow/NAME`` (``shadow/gpt/mtd/action``) beside the primary one
(``mtd/action``). The car executes only the actions of ``driver`` (empty: the
primary); the others are recorded, never executed. Setting ``driver`` while the
run goes (``mtd swap gpt``, or any ROS parameter client) hot swaps: the car follows
that node from the next observation on, published first as a ``Swap`` document on
``mtd/swap``. A swap to a node that has not answered within ``swap_freshness``
seconds is refused with the reason. A late action after a swap is the fallback's
job, as always in realtime.
"""

from __future__ import annotations

import re
import sys
import time
from functools import partial
from typing import Any

from rcl_interfaces.msg import SetParametersResult
from rclpy.parameter import Parameter
from std_msgs.msg import String

from mtd_ros.core.params import UsageError, parse_assignments
from mtd_ros.core.provenance import code_identity
from mtd_ros.core.scenario import ScenarioConfig
from mtd_ros.core.tasks import SLOW_DOWN, TASKS
from mtd_ros.core.throttle import ThrottledLog
from mtd_ros.policies import PolicyError
from mtd_ros.policies.teacher import Teacher
from mtd_ros.sim.simulation import EpisodeSpec, Simulation, episode_plan, start_event
from mtd_ros.wire.messages import (
    ACTION,
    MessageError,
    Observation,
    decode,
    encode,
    episode_event_doc,
    swap_doc,
    teacher_doc,
)
from mtd_ros_nodes.ros_common import (
    ACTION_TOPIC,
    EPISODE_TOPIC,
    OBSERVATION_TOPIC,
    RUN_ID_HELP,
    SWAP_TOPIC,
    TEACHER_TOPIC,
    Param,
    StackNode,
    StartupError,
    declare,
    help_text,
    reliable_qos,
    run,
    shadow_topic,
)

MODES = ("lockstep", "realtime")
NODE_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*")


def parameters() -> list[Param]:
    """The simulator's ROS parameters (declared by the node, listed by ``--help``, checked by mtd-launch)."""
    d = ScenarioConfig()
    return [
        Param("tasks", list(TASKS), "tasks to drive, cycled: left, straight, right", str),
        Param("episodes", 1, "episodes per task; exit 0 after them"),
        Param("seed", 0, "episode i of every task uses seed + i"),
        Param("mode", "lockstep", "lockstep (step on the action answering each observation) or realtime "
                                  "(step at policy_frequency on the wall clock)"),
        Param("action_timeout", 10.0, "lockstep: seconds to wait for an action before the episode ends as "
                                      "decision_timeout"),
        Param("traffic_density", d.spawn_probability, "chance per decision step that a human-driven car enters "
                                                      "(ScenarioConfig.spawn_probability)"),
        Param("duration", float(d.duration), "episode length before a timeout [s]"),
        Param("policy_frequency", d.policy_frequency, "decisions per second; realtime mode steps at this rate"),
        Param("reward_weights", [d.w_c, d.w_e, d.w_a],
              "w_c, w_e, w_a: weights of the collision, efficiency and arrival rewards", float),
        Param("scenario", [""], "further ScenarioConfig overrides as key=value (spawn_distance=50.0, "
                                "clear_ego_lane=false, ...)", str),
        Param("wait_decision", True, "wait for a decision node to be connected before the first observation"),
        Param("wait_recorders", 0, "recorders that must be subscribed to every topic before the first observation"),
        Param("wait_timeout", 60.0, "seconds to wait for those peers before giving up (exit 1)"),
        Param("qos_depth", 1000, "depth of the reliable topic queues (a burst of junk must not push real "
                                 "messages out)"),
        Param("teacher", "", "policy spec that labels every visited state on the teacher topic (e.g. oracle: "
                             "it plans on copies of this simulator); empty: none"),
        Param("shadows", [""], "decision nodes in shadow mode, by name: node NAME answers on "
                               "shadow/NAME/mtd/action; recorded, executed only once the car follows it", str),
        Param("primary", "decision", "name of the decision node on mtd/action (mtd-launch: its policy's name), "
                                     "by which driver swaps back to it"),
        Param("driver", "", "the decision node the car follows: the primary (empty: the same) or one of shadows. "
                            "Set it while running (mtd swap NAME, or any ROS parameter client) to hot swap from "
                            "the next step on"),
        Param("swap_freshness", 5.0, "a swap is refused unless that node answered an observation within this "
                                     "many seconds"),
        Param("run_id", "", RUN_ID_HELP),
    ]


def decision_topics(p: dict[str, Any]) -> dict[str, str]:
    """Decision node name -> the relative topic of its actions, the primary first; ``UsageError`` names the fix."""
    names = [p["primary"], *filter(None, p["shadows"])]
    for name in names:
        if not NODE_NAME.fullmatch(name):
            raise UsageError(f"decision node name {name!r}: use letters, digits and _, starting with a letter")
    if len(set(names)) != len(names):
        raise UsageError(f"decision node names must differ (primary and shadows), got {', '.join(names)}")
    if p["driver"] and p["driver"] not in names:
        raise UsageError(f"driver {p['driver']!r} is neither the primary nor a shadow: {', '.join(names)}")
    if not p["swap_freshness"] > 0:
        raise UsageError(f"swap_freshness must be a positive number of seconds, got {p['swap_freshness']!r}")
    return {name: ACTION_TOPIC if i == 0 else shadow_topic(name) for i, name in enumerate(names)}


def settings(p: dict[str, Any]) -> tuple[ScenarioConfig, list[EpisodeSpec]]:
    """The scenario and the episode plan that parameter values ask for.

    Raises ``ValueError`` (``UsageError`` for a type) naming the parameter to fix;
    mtd-launch calls it before it starts any node.
    """
    if p["mode"] not in MODES:
        raise UsageError(f"mode must be one of {', '.join(MODES)}, got {p['mode']!r}")
    if not p["action_timeout"] > 0:
        raise UsageError(f"action_timeout must be a positive number of seconds, got {p['action_timeout']!r}")
    if len(p["reward_weights"]) != 3:
        raise UsageError(f"reward_weights takes 3 numbers (w_c, w_e, w_a), got {list(p['reward_weights'])}")
    if not p["tasks"]:
        raise UsageError("tasks is empty: give at least one of left, straight, right")
    if p["episodes"] < 1:
        raise UsageError(f"episodes must be at least 1 per task, got {p['episodes']}")
    if p["seed"] < 0:
        raise UsageError(f"seed must be a non-negative integer, got {p['seed']}")
    decision_topics(p)
    overrides = {"spawn_probability": p["traffic_density"], "duration": p["duration"],
                 "policy_frequency": p["policy_frequency"]}
    overrides.update(zip(("w_c", "w_e", "w_a"), p["reward_weights"]))
    overrides.update(parse_assignments(filter(None, p["scenario"]), "scenario"))
    config = ScenarioConfig().replace(**overrides)
    return config, episode_plan(list(p["tasks"]), int(p["episodes"]), int(p["seed"]))


class SimulatorNode(StackNode):
    def __init__(self) -> None:
        super().__init__("simulator")
        p = declare(self, parameters())
        try:
            self.config, self.plan = settings(p)
        except ValueError as exc:
            raise StartupError(str(exc)) from None
        self.run_id = p["run_id"]
        self.topics = decision_topics(p)
        self.primary = p["primary"]
        self.driver = self.primary
        self.next_driver = p["driver"] or self.primary
        self.swap_freshness = float(p["swap_freshness"])
        self.mode = p["mode"]
        self.action_timeout = float(p["action_timeout"])
        self.wait_decision = bool(p["wait_decision"])
        self.wait_recorders = int(p["wait_recorders"])
        self.wait_timeout = float(p["wait_timeout"])
        self.wait_deadline = time.monotonic() + self.wait_timeout
        self.sim = Simulation(self.config)
        self.teacher = None
        if p["teacher"]:
            try:
                self.teacher = Teacher(p["teacher"], self.sim)
            except (PolicyError, ValueError, OSError) as exc:
                raise StartupError(f"teacher {p['teacher']!r}: {exc}") from None

        qos = reliable_qos(p["qos_depth"])
        self.obs_pub = self.create_publisher(String, OBSERVATION_TOPIC, qos)
        self.episode_pub = self.create_publisher(String, EPISODE_TOPIC, qos)
        self.teacher_pub = self.create_publisher(String, TEACHER_TOPIC, qos) if self.teacher else None
        self.action_subs = {name: self.create_subscription(String, topic, partial(self.on_action, name), qos)
                            for name, topic in self.topics.items()}
        self.action_sub = self.action_subs[self.primary]
        self.action_topic = self.resolve_topic_name(ACTION_TOPIC)
        self.resolved = {name: self.resolve_topic_name(topic) for name, topic in self.topics.items()}
        self.shadows = [name for name in self.topics if name != self.primary]
        self.swap_pub = self.create_publisher(String, SWAP_TOPIC, qos) if self.shadows else None
        self.answered_at: dict[str, float] = {}
        """decision node -> time.monotonic() of its latest answer of this run"""
        self.answered_step: dict[str, tuple[int, int]] = {}
        """decision node -> the (episode, step) it answered last"""
        self.add_on_set_parameters_callback(self.on_parameters)

        self.next_index = 0
        self.obs: Observation | None = None
        self.sent_at = 0.0
        self.pending: int | None = None
        self.fallbacks = 0
        self.rejected = ThrottledLog(self.get_logger().warning)
        """every rejected action, counted by kind; at most one log line a second per kind"""
        """actions not acted on, by kind: the decoder's (json, schema, size, ...) or ``stray``"""
        self.started = False
        self.poll = self.create_timer(0.02, self.on_poll)
        self.clock_timer = None
        self.last_decision: tuple[int, int] | None = None
        self.closing_deadline: float | None = None
        shadows = f"; shadows {', '.join(self.shadows)}" if self.shadows else ""
        # highway-env is imported here, after the endpoints exist: DDS discovery runs meanwhile
        # (the first episode's env only: the others are made at their first episode, as in-process)
        self.sim.prepare([self.plan[0].task])
        code_identity()  # cached: the first start event does not wait for git (a subprocess) in the run
        self.get_logger().info(
            f"{self.mode}: {len(self.plan)} episodes ({', '.join(p['tasks'])} x {p['episodes']}), seed {p['seed']}, "
            f"{self.config.policy_frequency} Hz decisions, observations on {self.obs_pub.topic_name}; "
            f"the car follows {self.next_driver}{shadows}")

    # ---- start-up --------------------------------------------------------

    def peers_ready(self) -> bool:
        recorders = self.wait_recorders
        decision = 1 if self.wait_decision else 0
        teacher_ready = self.teacher_pub is None or self.matched(self.teacher_pub, recorders)
        swap_ready = self.swap_pub is None or self.matched(self.swap_pub, recorders)
        return (self.matched(self.obs_pub, decision * len(self.topics) + recorders)
                and self.matched(self.episode_pub, recorders) and teacher_ready and swap_ready
                and all(self.matched(sub, decision) for sub in self.action_subs.values())
                and all(self.run_subscribers(topic) >= 1 + recorders for topic in self.resolved.values()))

    def on_poll(self) -> None:
        if self.finished:
            return
        if self.closing_deadline is not None:
            self.close_when_shadows_answered()
            return
        if not self.started:
            if self.peers_ready():
                self.started = True
                self.get_logger().info("peers connected, starting")
                self.start_next()
            elif time.monotonic() > self.wait_deadline:
                self.get_logger().error(
                    f"gave up waiting for peers (decision: {self.wait_decision}, recorders: {self.wait_recorders}): "
                    f"observation subscribers {self.obs_pub.get_subscription_count()}, "
                    f"action publishers {self.action_sub.get_publisher_count()}")
                self.exit_code, self.finished = 1, True
            return
        if (self.mode == "lockstep" and self.obs is not None
                and time.monotonic() - self.sent_at > self.action_timeout):
            self.get_logger().warning(
                f"no action for episode {self.obs.episode} step {self.obs.step} in {self.action_timeout:g} s: "
                "decision_timeout")
            self.sim.end("decision_timeout")
            self.end_episode("decision_timeout")

    # ---- episodes --------------------------------------------------------

    def start_next(self) -> None:
        if self.next_index >= len(self.plan):
            self.obs = None
            self.wait_acked([pub for pub in (self.obs_pub, self.episode_pub, self.teacher_pub, self.swap_pub) if pub])
            self.closing_deadline = time.monotonic() + self.wait_timeout
            self.close_when_shadows_answered()
            return
        spec = self.plan[self.next_index]
        self.next_index += 1
        self.fallbacks = 0
        self.pending = None
        start = start_event(spec, self.config, self.mode, self.teacher.name if self.teacher else None)
        if self.shadows:
            start["decision_nodes"] = self.resolved
        self.episode_pub.publish(String(data=encode(self.stamped(start))))
        if self.teacher:
            self.teacher.reset(spec.task, spec.seed)
        self.publish(self.sim.start(spec.episode, spec.task, spec.seed))
        if self.mode == "realtime" and self.clock_timer is None:
            self.clock_timer = self.create_timer(1.0 / self.config.policy_frequency, self.on_clock)

    def close_when_shadows_answered(self) -> None:
        """Finish once every decision node has answered the last decision step (their answers are recorded).

        Without shadows the driver has answered it already. A node that has gone
        silent for ``swap_freshness`` s, or ``wait_timeout`` s in all, is not waited for.
        """
        now = time.monotonic()
        behind = [name for name in self.topics if self.answered_step.get(name) != self.last_decision
                  and now - self.answered_at.get(name, 0.0) < self.swap_freshness]
        if behind and now < self.closing_deadline:
            return
        if behind:
            self.get_logger().warning(f"finishing without the last answers of {', '.join(behind)}")
        self.rejected.flush()
        kinds = ", ".join(f"{kind}: {n}" for kind, n in sorted(self.rejected.counts.items()))
        foreign = f"; ignored {self.foreign} actions of other runs" if self.foreign else ""
        self.get_logger().info(f"done: {len(self.plan)} episodes; rejected {sum(self.rejected.counts.values())} actions"
                               + (f" ({kinds})" if kinds else "") + foreign)
        self.finished = True

    def publish(self, obs: Observation) -> None:
        if not obs.done:
            self.last_decision = (obs.episode, obs.step)
            if self.next_driver != self.driver:
                self.swap_to(self.next_driver, obs)
        self.obs = obs
        self.obs_pub.publish(String(data=encode(self.stamped(obs.to_doc()))))
        self.sent_at = time.monotonic()
        if obs.done:
            self.end_episode(str(obs.outcome))
        elif self.teacher:
            self.label(obs)

    def label(self, obs: Observation) -> None:
        """The teacher's action for this state; computed while the decision node thinks about the same one."""
        label = self.teacher.label(obs)
        doc = teacher_doc(obs.episode, obs.step, label.action, self.teacher.name, label.latency_ms, label.searched)
        self.teacher_pub.publish(String(data=encode(self.stamped(doc))))
        self.sent_at = time.monotonic()  # the decision's timeout counts from here, not from before the label

    def end_episode(self, outcome: str) -> None:
        spec = self.sim.spec
        end = {"outcome": outcome, "return": float(self.sim.ret), "length": int(self.sim.step_index),
               "fallbacks": self.fallbacks}
        doc = episode_event_doc("end", spec.episode, spec.task, spec.seed, **end)
        self.episode_pub.publish(String(data=encode(self.stamped(doc))))
        extra = f", {self.fallbacks} fallbacks" if self.mode == "realtime" else ""
        self.get_logger().info(f"episode {spec.episode} ({spec.task}, seed {spec.seed}): {outcome}, "
                               f"return {self.sim.ret:.2f}, {self.sim.step_index} steps{extra}")
        self.obs = None
        self.start_next()

    def swap_to(self, name: str, obs: Observation) -> None:
        old = (self.driver, self.resolved[self.driver])
        self.driver = name
        self.swap_pub.publish(String(data=encode(self.stamped(swap_doc(obs.episode, obs.step, old,
                                                                       (name, self.resolved[name]))))))
        self.get_logger().info(f"swap: the car follows {name} from episode {obs.episode} step {obs.step} on "
                               f"(was {old[0]})")

    def stamped(self, doc: dict) -> dict:
        return {**doc, "run_id": self.run_id} if self.run_id else doc

    def step(self, action: int, fallback: bool = False) -> None:
        self.publish(self.sim.step(action, fallback))

    # ---- actions and the clock -------------------------------------------

    def on_action(self, name: str, msg: String) -> None:
        try:
            doc = decode(msg.data, ACTION)
        except MessageError as exc:
            self.rejected(exc.kind, f"dropped action: {exc}")
            return
        if self.is_foreign(doc.get("run_id"), f"actions on {self.resolved[name]}"):
            return
        self.answered_at[name] = time.monotonic()
        self.answered_step[name] = (doc["episode"], doc["step"])
        if name != self.driver:
            return  # a shadow's answer: the recorder has it, the car does not execute it
        obs = self.obs
        if obs is None or (doc["episode"], doc["step"]) != (obs.episode, obs.step):
            waiting = f"waiting for episode {obs.episode} step {obs.step}" if obs else "no step is waiting"
            self.rejected("stray", f"ignored action for episode {doc['episode']} step {doc['step']}: {waiting}")
            return
        if self.mode == "lockstep":
            self.step(doc["action"])
        else:
            self.pending = doc["action"]

    def on_clock(self) -> None:
        if self.obs is None or self.finished:
            return
        action, fallback = self.pending, self.pending is None
        if fallback:
            self.fallbacks += 1
            action = SLOW_DOWN
            self.get_logger().debug(f"no action in time for step {self.obs.step}: fallback slow down")
        self.pending = None
        self.step(action, fallback)

    # ---- hot swap ----------------------------------------------------------

    def on_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Only ``driver`` changes while running; the reason says what happens, or why not."""
        for param in params:
            if param.name != "driver":
                return SetParametersResult(successful=False, reason=f"{param.name} is read once at start; "
                                                                    "only driver can change while running")
            name = param.value or self.primary
            if param.type_ != Parameter.Type.STRING or name not in self.topics:
                return SetParametersResult(successful=False, reason=(
                    f"no decision node {param.value!r} in this run; it has {', '.join(self.topics)}"))
            if name == self.next_driver:
                return SetParametersResult(successful=True, reason=f"the car follows {name} already")
            refused = self.stale(name)
            if refused:
                self.get_logger().warning(f"refused a swap to {name}: {refused}")
                return SetParametersResult(successful=False, reason=refused)
            self.next_driver = name
            at = f"after episode {self.obs.episode} step {self.obs.step}" if self.obs else "at the next episode"
            self.get_logger().info(f"swap to {name} accepted: it drives from the next step on ({at})")
            return SetParametersResult(successful=True, reason=(
                f"the car follows {name} from the next step on ({at}); it was following {self.driver}"))
        return SetParametersResult(successful=True)

    def stale(self, name: str) -> str:
        """Why ``name`` cannot take over now ('' if it can): it must have answered within ``swap_freshness``."""
        topic = self.resolved[name]
        if name not in self.answered_at:
            return (f"decision node {name} ({topic}) has not answered any observation of this run: not swapping; "
                    f"the car keeps following {self.driver}")
        silent = time.monotonic() - self.answered_at[name]
        if silent > self.swap_freshness:
            return (f"decision node {name} ({topic}) has not answered for {silent:.1f} s (swap_freshness "
                    f"{self.swap_freshness:g} s): not swapping; the car keeps following {self.driver}")
        return ""


def main(args: list[str] | None = None) -> int:
    return run(SimulatorNode, args, name="simulator", help=lambda: help_text("mtd-sim", __doc__, parameters()))


if __name__ == "__main__":
    sys.exit(main())
