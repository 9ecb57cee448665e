"""Two `mtd-launch drive` runs at once on one ROS domain: each drives only with its own nodes."""

from __future__ import annotations

import subprocess
import sys

import pytest
from stack_helpers import TIMEOUT

from mtd_ros import bag
from mtd_ros.eval.evaluation import evaluate

TASKS = ["left", "straight", "right"]
POLICIES = {"slow": "constant:action=0", "fast": "constant:action=2"}


def test_two_concurrent_drives_on_one_domain_each_match_their_own_evaluation(tmp_path):
    procs = {}
    for name, policy in POLICIES.items():
        cmd = [sys.executable, "-m", "mtd_ros_nodes.launcher", "drive", "--policy", policy, "--tasks", *TASKS,
               "--episodes", "1", "--seed", "0", "--bag-dir", str(tmp_path / name)]
        procs[name] = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    outputs = {name: proc.communicate(timeout=6 * TIMEOUT) for name, proc in procs.items()}
    for name, proc in procs.items():
        assert proc.returncode == 0, outputs[name]
    run_ids = set()
    for name, policy in POLICIES.items():
        folder = tmp_path / name
        expected = evaluate(policy, TASKS, 1, 0, progress=False)
        ends = [e for e in bag.episode_events(folder) if e["event"] == "end"]
        assert [(e["task"], e["seed"], e["outcome"], e["length"]) for e in ends] == \
            [(r.task, r.seed, r.outcome, r.length) for r in expected], outputs[name][0]
        for event, result in zip(ends, expected):
            assert event["return"] == pytest.approx(result.ret, abs=1e-9)
        actions = [m.text() for m in bag.read_messages(folder, ["/mtd/action"])]
        policy_name = "constant-slow_down" if policy.endswith("0") else "constant-speed_up"
        assert actions and all(f'"policy":"{policy_name}"' in a for a in actions)
        run = bag.metadata(folder, bag.RUN_METADATA)
        run_ids.add(run["run_id"])
        assert all(f'"run_id":"{run["run_id"]}"' in m.text() for m in bag.read_messages(folder))
        noted = "foreign messages:" in outputs[name][0]
        assert noted == (int(run["foreign_messages"]) > 0), outputs[name][0]
    assert len(run_ids) == 2
