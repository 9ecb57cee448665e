"""mtd-sim: run the intersection episodes of a plan, in lockstep with the decision or in real time.

    mtd-sim --ros-args -p tasks:=[left,right] -p episodes:=5 -p seed:=0 -p mode:=lockstep

The episodes are ``episode_plan(tasks, episodes, seed)`` stepped by ``Simulation``,
exactly as ``mtd evaluate`` runs them in-process. ``lockstep``: publish the
observation, step on the action answering that (episode, step); none within
``action_timeout`` ends the episode as ``decision_timeout``. ``realtime``: step
every 1/policy_frequency s of wall clock; a step without its action gets the safe
fallback (slow down), counted in the end event's ``fallbacks``. Exits 0 after the
last episode.
"""

from __future__ import annotations

import sys
import time
from collections import Counter

from mtd_ros_nodes.ros_common import (
    ACTION_TOPIC,
    EPISODE_TOPIC,
    OBSERVATION_TOPIC,
    StackNode,
    StartupError,
    describe,
    reliable_qos,
    run,
)
from rcl_interfaces.msg import ParameterType
from std_msgs.msg import String

from mtd_ros.env import ScenarioConfig
from mtd_ros.messages import (
    ACTION,
    MessageError,
    Observation,
    decode,
    encode,
    episode_event_doc,
)
from mtd_ros.simulation import Simulation, episode_plan
from mtd_ros.tasks import SLOW_DOWN, TASKS

MODES = ("lockstep", "realtime")


def _value(text: str) -> int | float | str:
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return text


class SimulatorNode(StackNode):
    def __init__(self) -> None:
        super().__init__("simulator")
        defaults = ScenarioConfig()
        p = {
            "tasks": self.declare_parameter("tasks", list(TASKS), describe(
                "tasks to drive, cycled: left, straight, right", type=ParameterType.PARAMETER_STRING_ARRAY)).value,
            "episodes": self.declare_parameter("episodes", 1, describe("episodes per task; exit 0 after them")).value,
            "seed": self.declare_parameter("seed", 0, describe("episode i of every task uses seed + i")).value,
            "mode": self.declare_parameter("mode", "lockstep", describe("lockstep or realtime")).value,
            "action_timeout": self.declare_parameter("action_timeout", 10.0, describe(
                "lockstep: seconds to wait for an action before the episode ends as decision_timeout")).value,
            "traffic_density": self.declare_parameter("traffic_density", defaults.spawn_probability, describe(
                "chance per decision step that a human-driven car enters (ScenarioConfig.spawn_probability)")).value,
            "duration": self.declare_parameter("duration", float(defaults.duration), describe(
                "episode length before a timeout [s]")).value,
            "policy_frequency": self.declare_parameter("policy_frequency", defaults.policy_frequency, describe(
                "decisions per second; realtime mode steps at this rate")).value,
            "reward_weights": self.declare_parameter(
                "reward_weights", [defaults.w_c, defaults.w_e, defaults.w_a],
                describe("w_c, w_e, w_a: weights of the collision, efficiency and arrival rewards")).value,
            "scenario": self.declare_parameter("scenario", [""], describe(
                "further ScenarioConfig overrides as key=value (reward weights, spawn distance, ...)",
                type=ParameterType.PARAMETER_STRING_ARRAY)).value,
            "wait_decision": self.declare_parameter("wait_decision", True, describe(
                "wait for a decision node to be connected before the first observation")).value,
            "wait_recorders": self.declare_parameter("wait_recorders", 0, describe(
                "recorders that must be subscribed to every topic before the first observation")).value,
            "wait_timeout": self.declare_parameter("wait_timeout", 60.0, describe(
                "seconds to wait for those peers before giving up (exit 1)")).value,
            "depth": self.declare_parameter("qos_depth", 1000, describe(
            "depth of the reliable topic queues (a burst of junk must not push real messages out)")).value,
        }
        if p["mode"] not in MODES:
            raise StartupError(f"mode must be one of {', '.join(MODES)}, got {p['mode']!r}")
        overrides = {"spawn_probability": float(p["traffic_density"]), "duration": float(p["duration"]),
                     "policy_frequency": int(p["policy_frequency"])}
        if len(p["reward_weights"]) != 3:
            raise StartupError(f"reward_weights takes 3 numbers (w_c, w_e, w_a), got {list(p['reward_weights'])}")
        overrides.update(zip(("w_c", "w_e", "w_a"), map(float, p["reward_weights"])))
        for item in filter(None, p["scenario"]):
            key, sep, value = item.partition("=")
            if not sep:
                raise StartupError(f"scenario overrides are key=value, got {item!r}")
            overrides[key] = _value(value)
        try:
            self.config = ScenarioConfig().replace(**overrides)
            self.plan = episode_plan(list(p["tasks"]), int(p["episodes"]), int(p["seed"]))
        except (TypeError, ValueError) as exc:
            raise StartupError(str(exc)) from None
        self.mode = p["mode"]
        self.action_timeout = float(p["action_timeout"])
        self.wait_decision = bool(p["wait_decision"])
        self.wait_recorders = int(p["wait_recorders"])
        self.wait_deadline = time.monotonic() + float(p["wait_timeout"])
        self.sim = Simulation(self.config)

        qos = reliable_qos(p["depth"])
        self.obs_pub = self.create_publisher(String, OBSERVATION_TOPIC, qos)
        self.episode_pub = self.create_publisher(String, EPISODE_TOPIC, qos)
        self.action_sub = self.create_subscription(String, ACTION_TOPIC, self.on_action, qos)
        self.action_topic = self.resolve_topic_name(ACTION_TOPIC)

        self.next_index = 0
        self.obs: Observation | None = None
        self.sent_at = 0.0
        self.pending: int | None = None
        self.fallbacks = 0
        self.rejected: Counter = Counter()
        """actions not acted on, by kind: the decoder's (json, schema, size, ...) or ``stray``"""
        self.started = False
        self.poll = self.create_timer(0.02, self.on_poll)
        self.clock_timer = None
        self.get_logger().info(
            f"{self.mode}: {len(self.plan)} episodes ({', '.join(p['tasks'])} x {p['episodes']}), seed {p['seed']}, "
            f"{self.config.policy_frequency} Hz decisions, observations on {self.obs_pub.topic_name}")

    # ---- start-up --------------------------------------------------------

    def peers_ready(self) -> bool:
        recorders = self.wait_recorders
        decision = 1 if self.wait_decision else 0
        return (self.obs_pub.get_subscription_count() >= decision + recorders
                and self.episode_pub.get_subscription_count() >= recorders
                and self.action_sub.get_publisher_count() >= decision
                and self.count_subscribers(self.action_topic) >= 1 + recorders)

    def on_poll(self) -> None:
        if self.finished:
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
            self.wait_acked([self.obs_pub, self.episode_pub])
            kinds = ", ".join(f"{kind}: {n}" for kind, n in sorted(self.rejected.items()))
            self.get_logger().info(f"done: {len(self.plan)} episodes; rejected {sum(self.rejected.values())} actions"
                                   + (f" ({kinds})" if kinds else ""))
            self.finished = True
            return
        spec = self.plan[self.next_index]
        self.next_index += 1
        self.fallbacks = 0
        self.pending = None
        self.episode_pub.publish(String(data=encode(episode_event_doc("start", spec.episode, spec.task, spec.seed))))
        self.publish(self.sim.start(spec.episode, spec.task, spec.seed))
        if self.mode == "realtime" and self.clock_timer is None:
            self.clock_timer = self.create_timer(1.0 / self.config.policy_frequency, self.on_clock)

    def publish(self, obs: Observation) -> None:
        self.obs = obs
        self.obs_pub.publish(String(data=encode(obs.to_doc())))
        self.sent_at = time.monotonic()
        if obs.done:
            self.end_episode(str(obs.outcome))

    def end_episode(self, outcome: str) -> None:
        spec = self.sim.spec
        end = {"outcome": outcome, "return": float(self.sim.ret), "length": int(self.sim.step_index),
               "fallbacks": self.fallbacks}
        doc = episode_event_doc("end", spec.episode, spec.task, spec.seed, **end)
        self.episode_pub.publish(String(data=encode(doc)))
        extra = f", {self.fallbacks} fallbacks" if self.mode == "realtime" else ""
        self.get_logger().info(f"episode {spec.episode} ({spec.task}, seed {spec.seed}): {outcome}, "
                               f"return {self.sim.ret:.2f}, {self.sim.step_index} steps{extra}")
        self.obs = None
        self.start_next()

    def step(self, action: int) -> None:
        self.publish(self.sim.step(action))

    # ---- actions and the clock -------------------------------------------

    def on_action(self, msg: String) -> None:
        try:
            doc = decode(msg.data, ACTION)
        except MessageError as exc:
            self.rejected[exc.kind] += 1
            self.get_logger().warning(f"dropped action: {exc}")
            return
        obs = self.obs
        if obs is None or (doc["episode"], doc["step"]) != (obs.episode, obs.step):
            self.rejected["stray"] += 1
            waiting = f"waiting for episode {obs.episode} step {obs.step}" if obs else "no step is waiting"
            self.get_logger().warning(f"ignored action for episode {doc['episode']} step {doc['step']}: {waiting}")
            return
        if self.mode == "lockstep":
            self.step(doc["action"])
        else:
            self.pending = doc["action"]

    def on_clock(self) -> None:
        if self.obs is None or self.finished:
            return
        action = self.pending
        if action is None:
            self.fallbacks += 1
            action = SLOW_DOWN
            self.get_logger().debug(f"no action in time for step {self.obs.step}: fallback slow down")
        self.pending = None
        self.step(action)


def main(args: list[str] | None = None) -> int:
    return run(SimulatorNode, args, name="simulator")


if __name__ == "__main__":
    sys.exit(main())
