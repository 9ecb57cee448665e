"""Fuzz a running stack: junk on every topic while the simulator, decision and recorder drive episodes.

    .venv/bin/python -m mtd_ros_nodes.fuzz --messages 10000 --seed 0 --rate 400

Starts mtd-record, mtd-decide (``--policy``, the rule by default) and mtd-sim
(lockstep) as processes and, once the first observation is out, publishes
``--messages`` cases of ``mtd_ros.wire.fuzz.Fuzzer`` at ``--rate`` msg/s, interleaved
with the stack's own traffic: observations (to the decision node and the
recorder), actions (to the simulator and the recorder) and episode events (to the
recorder; malformed ones only, as a well-formed fake would be a real event to
any reader). The simulator runs ``--episodes`` per task and must outlast the junk.
Then it checks, and says, that:

- no node died, every one exited 0;
- every observation the simulator published was answered by the decision node;
- the episodes came out exactly as ``mtd evaluate`` runs them in-process with the
  same policy and seeds (nothing invalid was acted on);
- every junk observation was dropped (logged with its reason and counted) or
  answered with an action the simulator then ignored; every junk action was
  rejected by the simulator, logged and counted;
- the bag is complete and holds every real message; the recorder left out only
  messages over its ``max_message_size``.

Exit status 0 when every check passed. ``run_fuzz`` is what tests/test_stack_fuzz.py calls.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import rclpy
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import String

from mtd_ros import bag
from mtd_ros.core.scenario import ScenarioConfig
from mtd_ros.core.tasks import TASKS
from mtd_ros.core.throttle import counted
from mtd_ros.eval.evaluation import evaluate
from mtd_ros.wire.fuzz import SEMANTIC, Fuzzer
from mtd_ros.wire.messages import ACTION, EPISODE_EVENT, OBSERVATION, decode
from mtd_ros_nodes.launch_params import node_command
from mtd_ros_nodes.ros_common import (
    ACTION_TOPIC,
    EPISODE_TOPIC,
    OBSERVATION_TOPIC,
    reliable_qos,
)

TOPICS = {OBSERVATION: "/" + OBSERVATION_TOPIC, ACTION: "/" + ACTION_TOPIC, EPISODE_EVENT: "/" + EPISODE_TOPIC}
SHARES = {OBSERVATION: 0.45, ACTION: 0.45, EPISODE_EVENT: 0.10}
RECORDER_MAX = 1 << 20
OUTLAST = 2.0
"""seconds the simulator must run on after the last junk message, so that every one was taken"""


@dataclass
class FuzzReport:
    sent: Counter = field(default_factory=Counter)
    """junk sent, per schema"""
    kinds: Counter = field(default_factory=Counter)
    real_observations: int = 0
    unanswered: list = field(default_factory=list)
    junk_answered: int = 0
    decision_dropped: int = 0
    decision_drop_lines: int = 0
    """warning lines the decision node logged for its drops (throttled: at most one a second per kind)"""
    decision_drops_logged: int = 0
    """the drops those lines stand for"""
    decision_kinds: str = ""
    simulator_rejected: int = 0
    simulator_reject_lines: int = 0
    simulator_rejects_logged: int = 0
    simulator_kinds: str = ""
    recorder_oversized: int = 0
    oversized_sent: int = 0
    bag_messages: int = 0
    missing_in_bag: int = 0
    episodes: int = 0
    episodes_matching: int = 0
    exit_codes: dict = field(default_factory=dict)
    max_rss_mib: dict = field(default_factory=dict)
    wall_s: float = 0.0
    failures: list = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return not self.failures

    def summary(self) -> str:
        per_schema = ", ".join(f"{schema.split('/')[1]}: {n}" for schema, n in self.sent.items())
        lines = [
            f"junk sent: {sum(self.sent.values())} ({per_schema}) in {self.wall_s:.0f} s, {len(self.kinds)} kinds; "
            f"{self.oversized_sent} over 1 MiB",
            f"decision: answered all {self.real_observations} real observations"
            if not self.unanswered else f"decision: {len(self.unanswered)} real observations unanswered",
            f"decision: dropped {self.decision_dropped} junk observations ({self.decision_kinds}), "
            f"answered {self.junk_answered} well-formed strays (the simulator ignored them)",
            f"simulator: rejected {self.simulator_rejected} actions ({self.simulator_kinds}); "
            f"{self.episodes_matching}/{self.episodes} episodes as in-process",
            f"recorder: {self.bag_messages} messages in the bag, {self.missing_in_bag} real ones missing, "
            f"{self.recorder_oversized} over max_message_size left out",
            f"log lines for the drops: decision {self.decision_drop_lines}, simulator {self.simulator_reject_lines}",
            f"exit codes {self.exit_codes}; max RSS MiB {self.max_rss_mib}",
        ]
        lines += [f"FAILED: {f}" for f in self.failures] or ["PASS"]
        return "\n".join(lines)


def _rss_mib(pid: int) -> float:
    from mtd_ros.core.procstat import rss_bytes

    try:
        return rss_bytes(pid) / 2**20
    except (OSError, ValueError):
        return 0.0


def run_fuzz(workdir: Path, messages: int = 1000, seed: int = 0, rate: float = 400.0, episodes: int = 1,
             policy: str = "rule", duration: float = 40.0, timeout: float = 600.0) -> FuzzReport:
    """Fuzz a stack started in ``workdir`` (bag and node logs stay there); see the module docstring."""
    workdir.mkdir(parents=True, exist_ok=True)
    report = FuzzReport()
    folder = workdir / "bag"
    specs = {
        "recorder": {"output": str(folder), "max_message_size": RECORDER_MAX},
        # the simulator, the recorder and this driver listen to the actions
        "decision": {"policy": policy, "wait_action_subscribers": 3},
        "simulator": {"tasks": list(TASKS), "episodes": episodes, "seed": seed, "action_timeout": 60.0,
                      "duration": duration,
                      "wait_recorders": 2},  # the recorder and this driver
    }
    procs = {}
    logs = {}
    for name, params in specs.items():
        logs[name] = workdir / f"{name}.log"
        with open(logs[name], "w") as log:
            procs[name] = subprocess.Popen(node_command(name, params), stdout=log, stderr=subprocess.STDOUT,
                                           start_new_session=True)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("fuzzer", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    received: dict[str, list[str]] = {s: [] for s in TOPICS}
    for schema, topic in TOPICS.items():
        node.create_subscription(String, topic, lambda msg, s=schema: received[s].append(msg.data),
                                 reliable_qos(10000))
    pubs = {schema: node.create_publisher(String, topic, reliable_qos(1000)) for schema, topic in TOPICS.items()}
    fuzzer = Fuzzer(seed)
    episode_fuzzer = Fuzzer(seed + 1, {k: w for k, w in Fuzzer.WEIGHTS.items() if k not in SEMANTIC})
    junk: set[int] = set()
    """hashes of every junk text: this node receives its own junk too"""
    context_key = (0, 0)
    seen_real = 0
    start = time.monotonic()
    deadline = start + timeout
    junk_start = None
    junk_end = None
    schemas = list(SHARES)
    try:
        while procs["simulator"].poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.002)
            observations = received[OBSERVATION]
            for text in observations[seen_real:]:
                if hash(text) not in junk:
                    doc = json.loads(text)
                    context_key = (doc["episode"], doc["step"])
            seen_real = len(observations)
            if junk_start is None:
                if any(hash(t) not in junk for t in observations):
                    junk_start = time.monotonic()
                continue
            due = min(messages, int((time.monotonic() - junk_start) * rate)) - sum(report.sent.values())
            for _ in range(max(0, due)):
                schema = fuzzer.rng.choices(schemas, weights=[SHARES[s] for s in schemas])[0]
                source = episode_fuzzer if schema == EPISODE_EVENT else fuzzer
                first = sum(report.sent.values())
                forced = source.kinds[first] if schema != EPISODE_EVENT and first < len(source.kinds) else None
                case = source.case(schema, context_key, forced)
                junk.add(hash(case.text))
                report.sent[schema] += 1
                report.kinds[case.kind] += 1
                report.oversized_sent += _oversized(case.text)
                try:
                    pubs[schema].publish(String(data=case.text))
                except UnicodeEncodeError:  # a lone surrogate cannot cross DDS (UTF-8): it stays here
                    report.sent[schema] -= 1
                    report.kinds[case.kind] -= 1
            if sum(report.sent.values()) < messages:
                for name, proc in procs.items():
                    report.max_rss_mib[name] = round(max(report.max_rss_mib.get(name, 0.0), _rss_mib(proc.pid)), 1)
            if junk_end is None and sum(report.sent.values()) >= messages:
                junk_end = time.monotonic()
        if junk_end is None or time.monotonic() - junk_end < OUTLAST:
            # junk still on its way when the simulator exits is never counted: the sums would not add up
            report.failures.append(f"the simulator finished {'before' if junk_end is None else 'too soon after'} "
                                   f"the last of {sum(report.sent.values())} junk messages: give it more --episodes")
        report.wall_s = time.monotonic() - (junk_start or start)
        codes = {"simulator": procs["simulator"].wait(60)}
        end = time.monotonic() + 3.0
        while time.monotonic() < end:  # what is still on its way here
            executor.spin_once(timeout_sec=0.05)
        for name in ("decision", "recorder"):
            procs[name].send_signal(signal.SIGINT)
            try:
                codes[name] = procs[name].wait(60)
            except subprocess.TimeoutExpired:
                codes[name] = None
        report.exit_codes = codes
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
    _check(report, received, junk, logs, folder, policy, episodes, seed, duration)
    return report


def _check(report: FuzzReport, received: dict[str, list[str]], junk: set[int], logs: dict[str, Path],
           folder: Path, policy: str, episodes: int, seed: int, duration: float) -> None:
    fail = report.failures.append
    if any(code != 0 for code in report.exit_codes.values()):
        fail(f"a node did not exit 0: {report.exit_codes}")
    real_obs = [decode(t, OBSERVATION) for t in received[OBSERVATION] if hash(t) not in junk]
    real_keys = {(o["episode"], o["step"]) for o in real_obs if not o["done"]}
    report.real_observations = len(real_keys)
    from_decision = [decode(t, ACTION) for t in received[ACTION] if hash(t) not in junk]
    answered = {(a["episode"], a["step"]) for a in from_decision}
    report.unanswered = sorted(real_keys - answered)
    if report.unanswered:
        fail(f"{len(report.unanswered)} real observations unanswered, e.g. {report.unanswered[:5]}")
    report.junk_answered = len(from_decision) - len(real_keys)

    decision_log = logs["decision"].read_text(errors="replace")
    drop_lines = [line for line in decision_log.splitlines() if "dropped observation: " in line]
    report.decision_drop_lines, report.decision_drops_logged = len(drop_lines), counted(drop_lines)
    summary = [line for line in decision_log.splitlines() if "answered " in line and " observations, dropped " in line]
    if summary:
        tail = summary[-1].split(" observations, dropped ", 1)[1]
        report.decision_dropped = int(tail.split()[0])
        report.decision_kinds = tail.partition("(")[2].rstrip(")") or "none"
    junk_obs = report.sent[OBSERVATION]
    if report.decision_dropped + report.junk_answered != junk_obs:
        fail(f"decision: {report.decision_dropped} dropped + {report.junk_answered} answered != {junk_obs} junk "
             "observations sent")
    if report.decision_drops_logged != report.decision_dropped:
        fail(f"decision: its drop lines count {report.decision_drops_logged} drops, it made {report.decision_dropped}")

    sim_log = logs["simulator"].read_text(errors="replace")
    reject_lines = [line for line in sim_log.splitlines() if "dropped action: " in line or "ignored action for " in line]
    report.simulator_reject_lines, report.simulator_rejects_logged = len(reject_lines), counted(reject_lines)
    done = [line for line in sim_log.splitlines() if "episodes; rejected " in line]
    if done:
        tail = done[-1].split("episodes; rejected ", 1)[1]
        report.simulator_rejected = int(tail.split()[0])
        report.simulator_kinds = tail.partition("(")[2].rstrip(")") or "none"
    expected = report.sent[ACTION] + report.junk_answered
    if report.simulator_rejected != expected:
        fail(f"simulator: rejected {report.simulator_rejected} actions, expected {expected} "
             f"({report.sent[ACTION]} junk + {report.junk_answered} answers to junk observations)")
    if report.simulator_rejects_logged != report.simulator_rejected:
        fail(f"simulator: its lines count {report.simulator_rejects_logged} rejections, it made "
             f"{report.simulator_rejected}")

    ends = {e["episode"]: e for e in (decode(t, EPISODE_EVENT) for t in received[EPISODE_EVENT]
                                      if hash(t) not in junk) if e["event"] == "end"}
    scenario = ScenarioConfig(duration=duration)
    results = evaluate(policy, TASKS, episodes, seed, scenario, workers=1, progress=False)
    report.episodes = len(results)
    report.episodes_matching = sum(
        r.episode in ends and (ends[r.episode]["outcome"], ends[r.episode]["length"]) == (r.outcome, r.length)
        for r in results)
    if report.episodes_matching != report.episodes:
        fail(f"{report.episodes - report.episodes_matching} episodes differ from the in-process run")

    recorder_log = logs["recorder"].read_text(errors="replace")
    report.recorder_oversized = counted(line for line in recorder_log.splitlines() if "not recorded: a message of" in line)
    try:
        texts = Counter(m.text() for m in bag.read_messages(folder))
    except bag.BagError as exc:
        fail(f"the bag does not read: {exc}")
        return
    report.bag_messages = sum(texts.values())
    real = Counter(t for schema in TOPICS for t in received[schema] if hash(t) not in junk)
    report.missing_in_bag = sum((real - texts).values())
    if report.missing_in_bag:
        fail(f"{report.missing_in_bag} real messages missing in the bag")
    # DDS may lose a junk message over 1 MiB on the way under load (the real ones all arrive, checked above):
    # the recorder must leave out every one it gets, log each, and write none
    if report.recorder_oversized > report.oversized_sent or (report.oversized_sent and not report.recorder_oversized):
        fail(f"recorder left out {report.recorder_oversized} messages over 1 MiB, {report.oversized_sent} were sent")
    written = sum(n for t, n in texts.items() if _oversized(t))
    if written:
        fail(f"the bag holds {written} messages over 1 MiB")


def _oversized(text: str) -> bool:
    """Whether the recorder's ``max_message_size`` leaves this message out (its text, with the CDR header, the
    string's length and its NUL)."""
    return len(text.encode("utf-8", "surrogatepass")) + 9 > RECORDER_MAX


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mtd_ros_nodes.fuzz", description=__doc__.split("\n")[0])
    parser.add_argument("--messages", type=int, default=10000, help="junk messages to send (default 10000)")
    parser.add_argument("--seed", type=int, default=0, help="fuzzer seed, and the episodes' first seed")
    parser.add_argument("--rate", type=float, default=400.0, help="junk messages per second (default 400)")
    parser.add_argument("--episodes", type=int, help="episodes per task (default: enough for the junk)")
    parser.add_argument("--policy", default="rule", help="the decision node's policy (default rule)")
    parser.add_argument("--duration", type=float, default=40.0, help="episode length before a timeout [s]")
    parser.add_argument("--workdir", help="bag and logs folder (default: a new temporary one)")
    parser.add_argument("--json", help="write the report here")
    args = parser.parse_args(argv)
    os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 101))  # a domain of its own, on loopback
    episodes = args.episodes or max(1, int(args.messages / args.rate / 3) + 2)
    workdir = Path(args.workdir or tempfile.mkdtemp(prefix="mtd_fuzz_"))
    report = run_fuzz(workdir, args.messages, args.seed, args.rate, episodes, args.policy, args.duration)
    print(report.summary())
    print(f"logs and bag: {workdir}")
    if args.json:
        data = {k: (dict(v) if isinstance(v, Counter) else v) for k, v in report.__dict__.items()}
        Path(args.json).write_text(json.dumps(data, indent=1, default=str) + "\n")
    return 0 if report.passed else 1


if __name__ == "__main__":
    sys.exit(main())
