"""`mtd-launch collect --pairs 2 --teacher oracle` through the real stack, then `mtd dataset build`:
the dataset holds what the simulators reported, and the teacher labels are the in-process oracle's."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from stack_helpers import TIMEOUT

from mtd_ros.data.build import BuildOptions, build
from mtd_ros.data.inprocess import record_episodes

DRIVER, TEACHER = "constant:action=2", "oracle"
TASKS = ["left", "straight", "right"]
EPISODES, SEED = 2, 40


@pytest.fixture(scope="module")
def collected(tmp_path_factory):
    work = tmp_path_factory.mktemp("collect")
    folder = work / "bags"
    cmd = [sys.executable, "-m", "mtd_ros_nodes.launcher", "collect", "--policy", DRIVER, "--teacher", TEACHER,
           "--tasks", *TASKS, "--episodes", str(EPISODES), "--seed", str(SEED), "--pairs", "2",
           "--bag-dir", str(folder)]
    run = subprocess.run(cmd, cwd=work, capture_output=True, text=True, timeout=8 * TIMEOUT)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    return run, folder


def test_two_pairs_record_their_own_seed_ranges(collected):
    run, folder = collected
    assert sorted(p.name for p in folder.iterdir()) == ["pair0", "pair1"]
    assert "success %" in run.stdout and "6/6" in run.stderr  # the table, and the progress bar's count


def test_dataset_equals_the_in_process_run_with_oracle_labels(collected):
    _, folder = collected
    data = build(sorted(folder.iterdir()), BuildOptions(mix="all"), progress=False)
    expected = record_episodes(DRIVER, TASKS, EPISODES, SEED, teacher=TEACHER)
    assert data.episodes == len(expected) == EPISODES * len(TASKS)
    got = sorted((data.episode(i) for i in range(data.episodes)), key=lambda e: (e.seed, TASKS.index(e.task)))
    want = sorted(expected, key=lambda e: (e.seed, TASKS.index(e.task)))
    for g, w in zip(got, want):
        assert (g.task, g.seed, g.outcome, g.length) == (w.task, w.seed, w.outcome, w.length)
        assert g.actions.tolist() == w.actions.tolist()
        assert np.allclose(g.rewards, w.rewards, atol=1e-6) and g.ret == pytest.approx(w.ret, abs=1e-5)
        assert np.array_equal(g.obs, w.obs)
        assert g.teacher is not None and g.teacher.tolist() == w.teacher.tolist()
    assert data.manifest["read"]["refused"] == {r: 0 for r in data.manifest["read"]["refused"]}
    nodes = data.manifest["decision_nodes"]
    assert len(nodes) == 2 and {n["spec"] for n in nodes.values()} == {DRIVER}
    rtg = data.arrays["rtg"]
    for i in range(data.episodes):
        s = data.episode_slice(i)
        assert rtg[s][0] == pytest.approx(float(data.arrays["episode_return"][i]), abs=1e-4)
        assert np.allclose(np.diff(rtg[s]), -data.arrays["rewards"][s][:-1], atol=1e-5)
