"""What a new user meets first: --help on every entry point, and bad input refused with one clear line."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from mtd_ros.core.params import UsageError
from mtd_ros.core.scenario import ScenarioConfig
from mtd_ros.policies import known_policies, needs_simulator

BIN = Path(sys.executable).parent

NODE_PARAMETERS = {
    "mtd-sim": ["tasks", "episodes", "seed", "mode", "action_timeout", "traffic_density", "duration",
                "policy_frequency", "reward_weights", "scenario", "wait_recorders", "shadows", "primary", "driver",
                "swap_freshness", "run_id"],
    "mtd-decide": ["policy", "policy_params", "wait_action_subscribers", "run_id"],
    "mtd-record": ["topics", "output", "chunk_size", "max_chunk_duration", "split_size", "split_duration",
                   "compression", "run_id"],
    "mtd-viz": ["topics", "address", "port", "backlog", "wait_viewer", "run_id"],
}


def run(*cmd: str, cwd: Path, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([str(BIN / cmd[0]), *cmd[1:]], cwd=cwd, capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("flags", [["--help"], ["--ros-args", "--help"], ["--ros-args", "-p", "episodes:=2", "-h"]])
@pytest.mark.parametrize("node", sorted(NODE_PARAMETERS))
def test_node_help_lists_the_parameters_and_starts_nothing(node, flags, tmp_path):
    out = run(node, *flags, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith(f"usage: {node}")
    for name in NODE_PARAMETERS[node]:
        assert f"\n  {name} (" in out.stdout, name
    assert "default: " in out.stdout and "``" not in out.stdout
    assert list(tmp_path.iterdir()) == []  # the recorder made no bag folder


def test_decision_help_lists_the_deployable_policies_of_the_registry(tmp_path):
    text = run("mtd-decide", "--help", cwd=tmp_path).stdout
    listed = text.split("policy from the registry", 1)[1].split("\n  policy_params", 1)[0]  # may wrap
    assert " ".join(listed.split(": ", 1)[1].split()).split(", ") == [n for n in known_policies()
                                                                    if not needs_simulator(n)]
    assert "gpt" not in text or "gpt" in known_policies()


@pytest.mark.parametrize("cmd,expected", [
    (["mtd-play", "--help"], ["--rate", "(default: 1.0)", "--loops"]),
    (["mtd-play", "--ros-args", "--help"], ["--rate", "--wait-subscribers"]),
    (["mtd-launch", "--help"], ["--policy", "--scenario", "run_id", "--shadow SPEC", "mtd swap <name>", "--live",
                                "--live-port LIVE_PORT", "(default 8765)", "(default 127.0.0.1, this machine only"]),
    (["mtd", "swap", "--help"], ["usage: mtd swap", "SetParameters", "(default: /)", "(default: 15.0)"]),
    (["mtd", "bag", "compare", "--help"], ["--plot", "--json", "(default: 10)"]),
    (["mtd", "--help"], ["evaluate", "bag", "case"]),
    (["mtd", "case", "--help"], ["--failures RESULTS.json", "--focus POLICY", "frames.png",
                                 "policies: " + ", ".join(known_policies())]),
    (["mtd", "evaluate", "--help"], ["(default: 20)", "(default: ['rule'])", "policies: " + ", ".join(known_policies())]),
    (["mtd", "train-expert", "--help"], ["(default: 20000)", "(default: ppo-attention)"]),
    (["mtd", "collect-demos", "--help"], ["(default: 200)", "policies: " + ", ".join(known_policies())]),
])
def test_cli_help_shows_defaults_and_policy_names(cmd, expected, tmp_path):
    out = run(*cmd, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    text = " ".join(out.stdout.split())
    for item in expected:
        assert item in text, item
    assert "``" not in out.stdout


BAD_LAUNCHES = {
    "unknown policy": (["--policy", "nosuch"], "unknown policy 'nosuch'"),
    "oracle in a node": (["--policy", "oracle"], "not deployable"),
    "unknown policy parameter": (["--policy", "random:speed=1"], "unexpected keyword argument 'speed'"),
    "negative episodes": (["--episodes", "-1"], "episodes must be at least 1"),
    "negative seed": (["--seed", "-1"], "seed must be a non-negative integer"),
    "scenario value type": (["--scenario", "spawn_probability=abc"], "spawn_probability: expected a number, got 'abc'"),
    "scenario without value": (["--scenario", "spawn_probability"], "'spawn_probability' is not key=value"),
    "unknown scenario field": (["--scenario", "densiti=1"], "unknown scenario parameter(s) densiti"),
    "scenario out of range": (["--scenario", "spawn_probability=2"], "spawn_probability must be in [0, 1]"),
    "policy params not an object": (["--policy-params", "[1]"], "policy_params must be a JSON object"),
    "missing params file": (["--params-file", "nosuch.yaml"], "--params-file nosuch.yaml"),
    "not an int": (["--episodes", "many"], "argument --episodes: invalid int value: 'many'"),
    "unknown shadow policy": (["--shadow", "nosuch"], "unknown policy 'nosuch'"),
    "oracle in shadow": (["--shadow", "oracle"], "not deployable"),
    "live port without live": (["--live-port", "9000"], "--live-port, --live-address and --live-wait go with --live"),
    "live with pairs": (["--live", "--pairs", "2"], "--live serves one simulator: use --pairs 1"),
    "live port out of range": (["--live", "--live-port", "70000"], "--live-port must be a port number, got 70000"),
    "live address not here": (["--live", "--live-address", "192.0.2.1"], "cannot listen on 192.0.2.1:8765"),
    "unknown role": (["--roles", "sim,drive"], "roles are sim,decide,record; got 'sim,drive'"),
    "run id with a dash": (["--run-id", "a-b"], "--run-id must be letters and digits"),
    "hosts for drive": (["--hosts", "2"], "--hosts is for collect"),
    "host index out of range": (["--hosts", "2", "--host-index", "2"], "--host-index must be in 0..1"),
    "peers without an address": (["--dds-peers", "10.0.0.2"], "--dds-peers goes with --dds-address"),
    "dds address not here": (["--dds-address", "203.0.113.77"], "--dds-address: 203.0.113.77 is not an address of this"),
    "dds address loopback": (["--dds-address", "127.0.0.1"], "is not a host's address"),
    "dds peer not an address": (["--dds-address", "203.0.113.77", "--dds-peers", "hostb"], "'hostb' is not an IPv4"),
    "shadow without decide": (["--roles", "sim", "--shadow", "rule"], "--shadow starts decision nodes"),
}


@pytest.mark.parametrize("case", sorted(BAD_LAUNCHES))
def test_bad_launch_input_fails_before_any_node_starts(case, tmp_path):
    args, message = BAD_LAUNCHES[case]
    start = time.monotonic()
    out = run("mtd-launch", "drive", *args, "--bag-dir", str(tmp_path / "bag"), cwd=tmp_path)
    elapsed = time.monotonic() - start
    assert out.returncode == 2, out.stdout + out.stderr
    assert out.stdout == ""  # no node printed anything: none was started
    lines = out.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("mtd-launch: ") and message in lines[0], out.stderr
    assert list(tmp_path.iterdir()) == []  # no bag folder, no runs/
    assert elapsed < 15, elapsed  # loose: importing the scenario (highway-env) dominates on a loaded machine


def test_a_taken_live_port_fails_before_any_node_starts(tmp_path):
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        out = run("mtd-launch", "drive", "--live", "--live-port", str(port), "--bag-dir", str(tmp_path / "bag"),
                  cwd=tmp_path)
    assert out.returncode == 2 and out.stdout == "", out.stdout + out.stderr
    assert out.stderr == f"mtd-launch: --live: cannot listen on 127.0.0.1:{port} (taken, or not an address of this " \
                         "machine): choose another --live-port\n"
    assert list(tmp_path.iterdir()) == []


def test_bad_params_file_values_fail_before_any_node_starts(tmp_path):
    params = tmp_path / "params.yaml"
    params.write_text("simulator:\n  ros__parameters:\n    episodes: lots\n")
    out = run("mtd-launch", "drive", "--params-file", str(params), "--bag-dir", str(tmp_path / "bag"), cwd=tmp_path)
    assert out.returncode == 2 and out.stdout == ""
    assert out.stderr.strip() == "mtd-launch: simulator parameter episodes: expected integer, got 'lots'"
    assert not (tmp_path / "bag").exists()


@pytest.mark.parametrize("field,value,expected", [
    ("spawn_probability", "abc", "spawn_probability: expected a number, got 'abc'"),
    ("initial_vehicles", 2.5, "initial_vehicles: expected an integer, got 2.5"),
    ("clear_ego_lane", 1, "clear_ego_lane: expected a boolean (true or false), got 1"),
    ("style_weights", "0.5,0.5", "style_weights: expected 3 values"),
    ("style_weights", (0.2, "x", 0.4), "style_weights[1]: expected a number, got 'x'"),
])
def test_scenario_type_errors_name_the_field_and_the_type(field, value, expected):
    with pytest.raises(UsageError) as err:
        ScenarioConfig().replace(**{field: value})
    assert expected in str(err.value)


def test_scenario_values_are_converted_to_the_field_types():
    config = ScenarioConfig().replace(duration=30, style_weights="0.2,0.3,0.5", clear_ego_lane=False)
    assert config.duration == 30.0 and isinstance(config.duration, float)
    assert config.style_weights == (0.2, 0.3, 0.5) and config.clear_ego_lane is False


def test_mtd_scenario_errors_are_one_line_exit_2(tmp_path):
    for args, message in ((["--scenario", "spawn_probability"], "mtd evaluate: --scenario: 'spawn_probability' is "
                                                                "not key=value; write spawn_probability=VALUE"),
                          (["--scenario", "spawn_probability=abc"], "mtd evaluate: --scenario: spawn_probability: "
                                                                    "expected a number, got 'abc'")):
        out = run("mtd", "evaluate", *args, cwd=tmp_path)
        assert out.returncode == 2 and out.stderr.strip() == message, out.stderr


@pytest.mark.slow
def test_bag_commands_name_the_reason_and_exit_2(tmp_path):
    empty, text = tmp_path / "empty.mcap", tmp_path / "notes.mcap"
    empty.write_bytes(b"")
    text.write_text("not a bag at all\n")
    cases = [
        (["bag", "info", str(empty)], "is empty (0 bytes)"),
        (["bag", "info", str(text)], "is not an MCAP file"),
        (["bag", "info", str(tmp_path / "missing")], "no bag at"),
        (["bag", "recover", str(text), "-o", str(tmp_path / "out.mcap")], "is not an MCAP file"),
        (["bag", "recover", str(empty), "-o", str(tmp_path / "out.mcap")], "is empty (0 bytes)"),
    ]
    for args, message in cases:
        out = run("mtd", *args, cwd=tmp_path)
        assert out.returncode == 2, (args, out.stdout, out.stderr)
        lines = out.stderr.splitlines()
        assert len(lines) == 1 and message in lines[0] and "recover" not in lines[0].split(":", 1)[1], lines
    assert not (tmp_path / "out.mcap").exists()
    out = run("mtd-play", str(tmp_path / "missing"), cwd=tmp_path)
    assert out.returncode == 2


def test_swap_without_a_running_simulator_exits_2_with_one_line(tmp_path):
    out = run("mtd", "swap", "gpt", "--timeout", "2", "--namespace", "/nobody_here", cwd=tmp_path)
    assert out.returncode == 2 and out.stdout == "", out.stdout + out.stderr
    lines = out.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("mtd swap: no simulator node in namespace /nobody_here within 2 s")


def test_shadows_are_for_drive_only(tmp_path):
    out = run("mtd-launch", "collect", "--shadow", "gpt", "--bag-dir", str(tmp_path / "bag"), cwd=tmp_path)
    assert out.returncode == 2 and out.stdout == "" and "--shadow is for drive" in out.stderr
    assert list(tmp_path.iterdir()) == []
