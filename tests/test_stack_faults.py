"""Invalid traffic is logged and dropped; a dead or absent decision is survived."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from stack_helpers import NodeRun, Probe

from mtd_ros import bag
from mtd_ros.core.scenario import FEATURES
from mtd_ros.core.throttle import counted
from mtd_ros.wire.messages import Observation, action_doc, encode


def observation(step: int, task: str = "left", done: bool = False) -> dict:
    matrix = np.zeros((3, len(FEATURES)))
    matrix[0, 0] = 1.0
    return Observation(0, step, task, 0, FEATURES, matrix, done=done, outcome="arrived" if done else None).to_doc()


def test_decision_node_drops_each_kind_of_invalid_observation(tmp_path):
    probe = Probe()
    probe.subscribe("/mtd/action")
    obs_pub = probe.publisher("/mtd/observation")
    decision = NodeRun.node("decision", tmp_path, {"policy": "constant:action=1"})
    try:
        probe.spin_until(lambda: obs_pub.get_subscription_count() >= 1
                         and probe.subs["/mtd/action"].get_publisher_count() >= 1,
                         "the decision node", procs=(decision,))
        missing = observation(0)
        del missing["task"]
        ragged = observation(0)
        ragged["matrix"][1] = [0.0, 1.0]
        invalid = {
            "not valid JSON": "{this is not json",
            "'task' is a required property": json.dumps(missing),
            "non-finite number": encode(observation(0)).replace('"reward":0.0', '"reward":NaN'),
            f"matrix[1]: has 2 values but there are {len(FEATURES)} features": json.dumps(ragged),
            "'up' is not one of": json.dumps({**observation(0), "task": "up"}),
            "unknown schema": json.dumps({**observation(0), "schema": "mtd_ros/Observation/9"}),
        }
        for text in invalid.values():
            probe.publish(obs_pub, text)
        probe.publish(obs_pub, encode(observation(0)))
        probe.publish(obs_pub, encode(observation(1, done=True)))
        probe.publish(obs_pub, "[1, 2]")
        probe.publish(obs_pub, encode(observation(1)))
        probe.spin_until(lambda: len(probe.received["/mtd/action"]) >= 2, "actions for the valid observations",
                         procs=(decision,))
        actions = probe.docs("/mtd/action")
        assert [(a["step"], a["action"], a["policy"]) for a in actions] == [(0, 1, "constant-cruise"),
                                                                          (1, 1, "constant-cruise")]
        assert decision.stop() == 0
        log = decision.log()
        # throttled: the first drop of each kind is logged at once, the rest of a second in one line with its count
        first_of_each_kind = list(invalid)[:4]  # json, schema, non_finite, shape; then two more schema errors
        for reason in first_of_each_kind:
            assert reason in log, f"no warning with {reason!r} in:\n{log}"
        assert "must be a JSON object" in log  # the last schema error of the second, with the count of the others
        assert counted(line for line in log.splitlines() if "dropped observation: " in line) == 7
        assert "answered 2 observations, dropped 7" in log
    finally:
        decision.kill()
        probe.close()


def test_simulator_ignores_invalid_and_stray_actions(tmp_path):
    probe = Probe()
    probe.subscribe("/mtd/observation", "/mtd/episode")
    act_pub = probe.publisher("/mtd/action")
    sim = NodeRun.node("simulator", tmp_path, {"tasks": ["right"], "episodes": 1, "seed": 0, "duration": 4.0,
                                               "action_timeout": 60.0, "wait_recorders": 0})
    try:
        probe.spin_until(lambda: probe.received["/mtd/observation"], "the first observation", procs=(sim,))
        good = action_doc(0, 0, 2, "probe", 1.0)
        bad = {
            "not valid JSON": "nope{",
            "action: 7 is greater than the maximum of 2": json.dumps({**good, "action": 7}),
            "non-finite number": encode(good).replace('"latency_ms":1.0', '"latency_ms":NaN'),
            "'episode' is a required property": json.dumps({k: v for k, v in good.items() if k != "episode"}),
            "ignored action for episode 0 step 5": encode(action_doc(0, 5, 2, "probe", 1.0)),
            "ignored action for episode 4 step 0": encode(action_doc(4, 0, 2, "probe", 1.0)),
        }
        for text in bad.values():
            probe.publish(act_pub, text)
        answered = 0

        def answer_all() -> bool:
            nonlocal answered
            docs = probe.docs("/mtd/observation")
            for obs in docs[answered:]:
                if not obs["done"]:
                    probe.publish(act_pub, encode(action_doc(0, obs["step"], 2, "probe", 1.0)))
            answered = len(docs)
            return sim.proc.poll() is not None

        probe.spin_until(answer_all, "the simulator to finish its episode")
        assert sim.wait() == 0, sim.log()
        steps = [o["step"] for o in probe.docs("/mtd/observation")]
        assert steps == list(range(len(steps))) and len(steps) >= 2
        end = [e for e in probe.docs("/mtd/episode") if e["event"] == "end"]
        assert len(end) == 1 and end[0]["length"] == steps[-1]
        log = sim.log()
        for reason in bad:
            assert reason in log, f"no warning with {reason!r} in:\n{log}"
    finally:
        sim.kill()
        probe.close()


def test_killed_decision_ends_lockstep_episodes_as_decision_timeout(tmp_path):
    """The decision reads its observations through the probe, which holds them back
    until the decision node is killed after step 1: no race with a fast lockstep run."""
    probe = Probe()
    probe.subscribe("/mtd/observation", "/mtd/action", "/mtd/episode")
    gate = probe.publisher("/gate/observation")
    decision = NodeRun.node("decision", tmp_path, {"policy": "constant:action=1"},
                            ["-r", "/mtd/observation:=/gate/observation"])
    sim = NodeRun.node("simulator", tmp_path, {"tasks": ["left"], "episodes": 2, "seed": 0, "action_timeout": 4.0})
    relayed = 0

    def relay(limit: int | None = None) -> None:
        nonlocal relayed
        texts = probe.received["/mtd/observation"]
        for text in texts[relayed:limit]:
            probe.publish(gate, text)
            relayed += 1

    def ends() -> list[dict]:
        return [e for e in probe.docs("/mtd/episode") if e["event"] == "end"]

    try:
        probe.spin_until(lambda: gate.get_subscription_count() >= 1, "the decision node", procs=(decision,))
        # the simulator has stepped on the action for step 1 once it publishes step 2
        probe.spin_until(lambda: relay(2) or any(o["step"] == 2 for o in probe.docs("/mtd/observation")),
                         "the simulator stepping on the action for step 1", procs=(sim, decision))
        decision.kill()
        probe.spin_until(lambda: relay() or len(ends()) >= 2, "two episode ends", procs=(sim,))
        assert sim.wait() == 0, sim.log()
        assert [(e["episode"], e["outcome"], e["length"]) for e in ends()] == [(0, "decision_timeout", 2),
                                                                              (1, "decision_timeout", 0)]
        assert "no action for episode 0 step 2 in 4 s: decision_timeout" in sim.log()
    finally:
        decision.kill()
        sim.kill()
        probe.close()


def test_realtime_counts_fallbacks_for_missing_and_late_actions(tmp_path):
    probe = Probe()
    probe.subscribe("/mtd/observation", "/mtd/action", "/mtd/episode")
    act_pub = probe.publisher("/mtd/action")
    sim = NodeRun.node("simulator", tmp_path, {"tasks": ["straight"], "episodes": 1, "mode": "realtime",
                                               "policy_frequency": 5, "duration": 2.0, "wait_decision": False,
                                               "wait_recorders": 1})
    try:
        probe.spin_until(lambda: len(probe.received["/mtd/observation"]) >= 2, "two observations", procs=(sim,))
        probe.publish(act_pub, encode(action_doc(0, 0, 2, "late", 1.0)))  # step 0 is past: too late
        assert sim.wait() == 0, sim.log()
        probe.spin_until(lambda: any(e["event"] == "end" for e in probe.docs("/mtd/episode")), "the end event")
        (end,) = [e for e in probe.docs("/mtd/episode") if e["event"] == "end"]
        assert end["length"] >= 2 and end["fallbacks"] == end["length"]
        assert "ignored action for episode 0 step 0" in sim.log()
    finally:
        sim.kill()
        probe.close()


def test_the_decision_node_refuses_a_deadline_outside_the_period(tmp_path):
    node = subprocess.run([sys.executable, "-m", "mtd_ros_nodes.decision", "--ros-args", "-p", "policy:=constant",
                           "-p", "deadline:=1.5"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert node.returncode == 2 and "deadline is a fraction of the decision period" in node.stdout + node.stderr


def test_the_decision_node_and_the_launcher_refuse_the_oracle(tmp_path):
    """The oracle reads simulator state: the decision node refuses it (exit 2), and mtd-launch before any node starts."""
    node = subprocess.run([sys.executable, "-m", "mtd_ros_nodes.decision", "--ros-args", "-p", "policy:=oracle"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert node.returncode == 2 and "not deployable" in node.stdout + node.stderr
    cmd = [sys.executable, "-m", "mtd_ros_nodes.launcher", "drive", "--policy", "oracle", "--tasks", "left",
           "--episodes", "1", "--no-record"]
    run = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert run.returncode == 2 and run.stdout == ""
    assert "not deployable" in run.stderr
    assert not (tmp_path / "runs").exists()


def test_realtime_keeps_stepping_with_fallbacks_when_the_decision_is_killed(tmp_path):
    probe = Probe()
    probe.subscribe("/mtd/action", "/mtd/episode")
    decision = NodeRun.node("decision", tmp_path, {"policy": "constant:action=2"})
    sim = NodeRun.node("simulator", tmp_path, {"tasks": ["left"], "episodes": 1, "mode": "realtime",
                                               "policy_frequency": 5, "duration": 4.0, "wait_recorders": 0})
    try:
        probe.spin_until(lambda: len(probe.received["/mtd/action"]) >= 3, "three actions", procs=(sim, decision))
        decision.kill()
        assert sim.wait() == 0, sim.log()  # never a hang: the clock goes on without the decision
        probe.spin_until(lambda: any(e["event"] == "end" for e in probe.docs("/mtd/episode")), "the end event")
        (end,) = [e for e in probe.docs("/mtd/episode") if e["event"] == "end"]
        assert 0 < end["fallbacks"] < end["length"], end  # steps before the kill had their actions
    finally:
        decision.kill()
        sim.kill()
        probe.close()


def test_a_killed_simulator_lets_decision_and_recorder_finish_cleanly(tmp_path):
    """With peer_timeout (opt-in; the launcher stops the nodes itself) both notice the
    simulator's publishers are gone, finish and exit 0: the bag is complete and indexed."""
    recorder = NodeRun.node("recorder", tmp_path, {"output": str(tmp_path / "bag"), "peer_timeout": 1.0})
    decision = NodeRun.node("decision", tmp_path, {"policy": "constant:action=1", "peer_timeout": 1.0,
                                                   "wait_action_subscribers": 2})
    sim = NodeRun.node("simulator", tmp_path, {"tasks": ["left"], "episodes": 20, "seed": 0, "wait_recorders": 1})
    probe = Probe()
    probe.subscribe("/mtd/observation")
    try:
        probe.spin_until(lambda: len(probe.received["/mtd/observation"]) >= 5, "the stack driving",
                         procs=(sim, decision, recorder))
        sim.kill()
        assert decision.wait() == 0, decision.log()
        assert recorder.wait() == 0, recorder.log()
        assert "no publisher on /mtd/observation for 1 s: finishing" in decision.log()
        texts = [m.text() for m in bag.read_messages(tmp_path / "bag")]  # finished: summary and index
        assert (tmp_path / "bag" / "metadata.yaml").exists()
        # the recorder is not in the lockstep loop: it may be a message or two behind the probe at the kill
        assert sum('"schema":"mtd_ros/Observation/1"' in t for t in texts) >= 1
    finally:
        for node in (sim, decision, recorder):
            node.kill()
        probe.close()


@pytest.fixture
def tiny_disk(tmp_path):
    """A 3 MiB tmpfs (needs root: the test is skipped where mounting is not allowed)."""
    mount = tmp_path / "disk"
    mount.mkdir()
    result = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=3m", "tmpfs", str(mount)], capture_output=True)
    if result.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {result.stderr.decode().strip()}")
    yield mount
    subprocess.run(["umount", "-l", str(mount)], check=False)


def test_a_full_disk_stops_the_recorder_with_a_clear_error_and_a_valid_bag(tmp_path, tiny_disk):
    probe = Probe()
    pub = probe.publisher("/mtd/observation")
    recorder = NodeRun.node("recorder", tmp_path, {"output": str(tiny_disk / "bag"), "compression": "none",
                                                    "chunk_size": 64 * 1024})
    try:
        probe.spin_until(lambda: pub.get_subscription_count() >= 1, "the recorder", procs=(recorder,))
        rng = np.random.default_rng(0)
        sent = []
        for i in range(400):  # ~8 MB of incompressible text for a 3 MiB disk
            text = json.dumps({"i": i, "noise": rng.bytes(10_000).hex()})
            sent.append(text)
            probe.publish(pub, text)
            if recorder.proc.poll() is not None:
                break
        assert recorder.wait() == 1, recorder.log()
        log = recorder.log()
        assert "recording stopped" in log and "No space left on device" in log
        texts = [m.text() for m in bag.read_messages(tiny_disk / "bag")]  # valid, indexed, with metadata.yaml
        assert texts and texts == sent[: len(texts)]
        assert f"message_count: {len(texts)}" in (tiny_disk / "bag" / "metadata.yaml").read_text()
    finally:
        recorder.kill()
        probe.close()
