"""The shipped MTD-GPT through the real stack: `mtd-launch drive --policy gpt` gives the episodes of
`mtd evaluate --policy gpt` (the same Policy object, its rolling context fed over DDS)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from stack_helpers import TIMEOUT

from mtd_ros import bag
from mtd_ros.eval.evaluation import evaluate

TASKS = ["left", "straight", "right"]
EPISODES, SEED = 1, 7


@pytest.mark.parametrize("policy, tasks, seed", [("gpt", TASKS, SEED), ("gpt:check=imagined", ["left"], 9)])
def test_gpt_drive_matches_in_process_evaluation(tmp_path, policy, tasks, seed):
    """The check on imagined futures, too, decides in the decision node exactly as in-process: its scenes come
    from the observation message alone (left, seed 9: 7 checks, one of them overrules the model)."""
    folder = tmp_path / "bag"
    cmd = [sys.executable, "-m", "mtd_ros_nodes.launcher", "drive", "--policy", policy, "--tasks", *tasks,
           "--episodes", str(EPISODES), "--seed", str(seed), "--bag-dir", str(folder)]
    run = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=4 * TIMEOUT)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    expected = evaluate(policy, tasks, EPISODES, seed, progress=False)
    ends = [e for e in bag.episode_events(folder) if e["event"] == "end"]
    assert [(e["task"], e["seed"], e["outcome"], e["length"]) for e in ends] == \
        [(r.task, r.seed, r.outcome, r.length) for r in expected]
    for event, result in zip(ends, expected):
        assert event["return"] == pytest.approx(result.ret, abs=1e-9)
    actions = [json.loads(m.text()) for m in bag.read_messages(folder, ["/mtd/action"])]
    assert len(actions) == sum(r.length for r in expected)
    assert [a["action"] for a in actions] == [a for r in expected for a in r.actions]  # the checked ones included
    (info,) = [m for m in bag.read_messages(folder, ["/mtd/policy"])]
    assert '"policy":"gpt"' in info.text() and "gpt.safetensors" in info.text()
