"""A lockstep `mtd-launch drive` run matches in-process evaluation; `mtd-play` of it reproduces its actions."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from stack_helpers import TIMEOUT, NodeRun, Probe

from mtd_ros import bag
from mtd_ros.eval.evaluation import evaluate
from mtd_ros.experts.policy import SHIPPED

POLICY = "random:seed=1"
TASKS = ["left", "straight", "right"]
EPISODES, SEED = 2, 3


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    """One launcher run; its output and bag folder."""
    work = tmp_path_factory.mktemp("drive")
    folder = work / "bag"
    cmd = [sys.executable, "-m", "mtd_ros_nodes.launcher", "drive", "--policy", POLICY, "--tasks", *TASKS,
           "--episodes", str(EPISODES), "--seed", str(SEED), "--bag-dir", str(folder)]
    run = subprocess.run(cmd, cwd=work, capture_output=True, text=True, timeout=4 * TIMEOUT)
    assert run.returncode == 0, run.stdout + run.stderr
    return run.stdout, folder


def recorded(folder, topic):
    return [json.loads(m.text()) for m in bag.read_messages(folder, [topic])]


def test_lockstep_drive_matches_in_process_evaluation(drive):
    out, folder = drive
    expected = evaluate(POLICY, TASKS, EPISODES, SEED, progress=False)
    ends = [e for e in bag.episode_events(folder) if e["event"] == "end"]
    assert [(e["episode"], e["task"], e["seed"]) for e in ends] == [(r.episode, r.task, r.seed) for r in expected]
    for event, result in zip(ends, expected):
        assert event["outcome"] == result.outcome
        assert event["length"] == result.length
        assert event["return"] == pytest.approx(result.ret, abs=1e-9)
    actions = recorded(folder, "/mtd/action")
    for result in expected:
        assert [a["action"] for a in actions if a["episode"] == result.episode] == list(result.actions)
    assert all(a["policy"] == "random" and a["latency_ms"] >= 0 for a in actions)
    for name in ("[simulator]", "[decision]", "[recorder]"):
        assert name in out
    assert "success %" in out and str(folder) in out
    info = bag.info(folder)
    assert {t.name for t in info.topics} == {"/mtd/observation", "/mtd/action", "/mtd/episode", "/mtd/policy"}
    (policy,) = recorded(folder, "/mtd/policy")
    assert policy["policy"] == "random" and policy["spec"] == POLICY and policy["checkpoints"] == {}
    start = next(e for e in bag.episode_events(folder) if e["event"] == "start")
    assert start["scenario"]["spawn_probability"] == 0.6 and start["mode"] == "lockstep"
    assert start["code"]["package_version"] and "mtd_ros/Teacher/1" in start["schemas"]
    assert sum(sum(c.values()) for c in info.episodes.values()) == len(expected)


def test_bag_info_command(drive):
    _, folder = drive
    run = subprocess.run([sys.executable, "-m", "mtd_ros.cli", "bag", "info", str(folder)],
                         capture_output=True, text=True, timeout=TIMEOUT)
    assert run.returncode == 0, run.stderr
    assert "Topic: /mtd/observation | Type: std_msgs/msg/String" in run.stdout
    assert f"Episodes:          {len(TASKS) * EPISODES}" in run.stdout


def test_replay_into_a_fresh_decision_node_reproduces_the_actions(drive, tmp_path):
    _, folder = drive
    original = [(a["episode"], a["step"], a["action"]) for a in recorded(folder, "/mtd/action")]
    probe = Probe()
    probe.subscribe("/replay/mtd/action")
    decision = NodeRun.node("decision", tmp_path, {"policy": POLICY}, ["-r", "__ns:=/replay"])
    player = None
    try:
        probe.spin_until(lambda: probe.subs["/replay/mtd/action"].get_publisher_count() >= 1,
                         "the decision node's action publisher", procs=(decision,))
        player = NodeRun("player", ["-m", "mtd_ros_nodes.player", str(folder), "--rate", "20",
                                    "--topics", "/mtd/observation",
                                    "--remap", "/mtd/observation:=/replay/mtd/observation",
                                    "--wait-subscribers", "1"], tmp_path)
        probe.spin_until(lambda: len(probe.received["/replay/mtd/action"]) >= len(original),
                         f"{len(original)} replayed actions", procs=(decision,))
        assert player.wait() == 0, player.log()
        replayed = [(a["episode"], a["step"], a["action"]) for a in probe.docs("/replay/mtd/action")]
        assert replayed == original
        assert "/mtd/observation -> /replay/mtd/observation" in player.log()
        assert decision.stop() == 0
    finally:
        decision.kill()
        if player:
            player.kill()
        probe.close()


def test_params_file_values_win_over_the_launcher_defaults_but_not_over_its_options(tmp_path):
    """``ros2 launch`` precedence: profile defaults < --params-file < options given on the command line."""
    params = tmp_path / "params.yaml"
    params.write_text("simulator:\n  ros__parameters:\n    tasks: [right]\n    episodes: 1\n    seed: 2\n"
                      "    duration: 4.0\n"
                      'decision:\n  ros__parameters:\n    policy: "constant:action=1"\n')
    folder = tmp_path / "bag"
    cmd = [sys.executable, "-m", "mtd_ros_nodes.launcher", "drive", "--params-file", str(params), "--seed", "5",
           "--bag-dir", str(folder)]
    run = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=4 * TIMEOUT)
    assert run.returncode == 0, run.stdout + run.stderr
    ends = [e for e in bag.episode_events(folder) if e["event"] == "end"]
    assert [(e["episode"], e["task"], e["seed"]) for e in ends] == [(0, "right", 5)]
    assert {a["policy"] for a in recorded(folder, "/mtd/action")} == {"constant-cruise"}
    table = run.stdout[run.stdout.index("success %"):]
    assert "constant-cruise" in table and "right" in table and "left" not in table and "straight" not in table


def test_a_drive_with_the_shipped_experts_gives_the_episodes_of_mtd_evaluate(tmp_path):
    """The experts under ``mtd_ros/experts/shipped/`` (trained on the twin or not) drive the stack as in-process."""
    folder = tmp_path / "bag"
    cmd = [sys.executable, "-m", "mtd_ros_nodes.launcher", "drive", "--policy", "expert", "--tasks", *TASKS,
           "--episodes", "1", "--seed", "5", "--bag-dir", str(folder)]
    run = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=4 * TIMEOUT)
    assert run.returncode == 0, run.stdout + run.stderr
    expected = evaluate("expert", TASKS, 1, 5, progress=False)
    ends = [e for e in bag.episode_events(folder) if e["event"] == "end"]
    assert [(e["task"], e["outcome"], e["length"]) for e in ends] == [(r.task, r.outcome, r.length) for r in expected]
    actions = recorded(folder, "/mtd/action")
    for result in expected:
        assert [a["action"] for a in actions if a["episode"] == result.episode] == list(result.actions)
    (policy,) = recorded(folder, "/mtd/policy")
    shipped = {str((SHIPPED / f"{task}.json").resolve()) for task in TASKS}
    assert shipped <= set(policy["checkpoints"]), policy["checkpoints"]
