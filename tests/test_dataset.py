"""The trajectory container: packing, return-to-go, files that round-trip and refuse tampering."""

import json

import numpy as np
import pytest

from mtd_ros.data.dataset import NO_LABEL, Dataset, DatasetError, Episode, returns_to_go


def _episode(task: str, length: int, outcome: str = "arrived", seed: int = 0, teacher: bool = False) -> Episode:
    rng = np.random.default_rng(seed)
    return Episode(task, seed, seed, "expert", outcome, rng.normal(size=(length, 10, 6)).astype(np.float32),
                   rng.integers(0, 3, length), rng.normal(size=length).astype(np.float32),
                   rng.integers(0, 3, length) if teacher else None, "bag_a")


def test_returns_to_go_sums_the_rest_of_the_episode():
    assert returns_to_go(np.array([1.0, 0.5, -10.0])).tolist() == [-8.5, -9.5, -10.0]


def test_pack_round_trip_and_byte_identical(tmp_path):
    eps = [_episode("left", 5, seed=1, teacher=True), _episode("right", 3, "crashed", seed=2)]
    data = Dataset.from_episodes(eps, {"command": "test"})
    assert data.steps == 8 and data.episodes == 2
    assert data.counts()["per_task"]["left"]["outcomes"]["arrived"] == 1
    assert (data.arrays["teacher"][5:] == NO_LABEL).all()
    data.save(tmp_path / "a")
    Dataset.from_episodes(eps, {"command": "test"}).save(tmp_path / "b")
    for name in ("data.safetensors", "manifest.json"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    back = Dataset.load(tmp_path / "a")
    e = back.episode(0)
    assert e.task == "left" and e.length == 5 and np.array_equal(e.actions, eps[0].actions)
    assert np.allclose(back.arrays["rtg"][back.episode_slice(1)], returns_to_go(eps[1].rewards))
    assert back.episode(1).teacher is None


def test_load_refuses_changed_or_foreign_files(tmp_path):
    Dataset.from_episodes([_episode("left", 4)]).save(tmp_path)
    data = (tmp_path / "data.safetensors").read_bytes()
    (tmp_path / "data.safetensors").write_bytes(data[:-8] + b"\0" * 8)
    with pytest.raises(DatasetError, match="sha256"):
        Dataset.load(tmp_path)
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    manifest["format"] = "something/else"
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(DatasetError, match="format"):
        Dataset.load(tmp_path)
    with pytest.raises(DatasetError, match="no manifest.json"):
        Dataset.load(tmp_path / "nowhere")


@pytest.mark.slow
def test_record_in_chunks_resumes_and_equals_the_in_process_episodes(tmp_path, capsys):
    import subprocess
    import sys

    from mtd_ros.core.scenario import ScenarioConfig
    from mtd_ros.data.inprocess import record_episodes
    from mtd_ros.data.record import record

    run = {"policy": "random:seed=3", "teacher": "rule", "beta": 0.5, "tasks": ["left", "right"], "episodes": 3,
           "seed": 40, "chunk": 2, "scenario": ScenarioConfig().to_dict(), "command": "test"}
    out = tmp_path / "rec"
    data = record(run, out, workers=1, progress=False)
    assert data.episodes == 6 and sorted(p.name for p in (out / "chunks").iterdir()) == ["00000", "00001"]
    want = (record_episodes("random:seed=3", ["left", "right"], 2, 40, teacher="rule", beta=0.5)
            + record_episodes("random:seed=3", ["left", "right"], 1, 42, teacher="rule", beta=0.5))
    for got, ref in zip(data.iter_episodes(), want):
        assert (got.task, got.seed, got.outcome) == (ref.task, ref.seed, ref.outcome)
        assert np.array_equal(got.actions, ref.actions) and np.array_equal(got.teacher, ref.teacher)
    first = (out / "data.safetensors").read_bytes()
    for f in (out / "chunks" / "00001").iterdir():  # as if killed before the last chunk was written
        f.unlink()
    (out / "chunks" / "00001").rmdir()
    record(run, out, workers=1, progress=False)
    assert (out / "data.safetensors").read_bytes() == first
    with pytest.raises(ValueError, match="other settings \\(teacher\\)"):
        record({**run, "teacher": "expert"}, out, workers=1, progress=False)
    more = record({**run, "episodes": 4}, out, workers=1, progress=False)  # grows: the last chunk is redone whole
    assert more.episodes == 8
    bad = subprocess.run([sys.executable, "-m", "mtd_ros.cli", "dataset", "record", "--policy", "nope",
                          "--episodes", "1", "--seed", "0", "-o", str(tmp_path / "x")], capture_output=True, text=True)
    assert bad.returncode == 2 and "unknown policy 'nope'" in bad.stderr and not (tmp_path / "x").exists()


def test_deviations_count_the_episodes_that_left_the_teacher_and_the_base_rate():
    from mtd_ros.core.scenario import FEATURES
    from mtd_ros.data.deviations import arrival_base_rate, deviation_outcomes

    def ep(i: int, executed: list[int], teacher: list[int], outcome: str) -> Episode:
        n = len(executed)
        return Episode("left", i, i, "p", outcome, np.zeros((n, 2, len(FEATURES)), np.float32),
                       np.array(executed, np.int8), np.zeros(n, np.float32), np.array(teacher, np.int8))

    data = Dataset.from_episodes([ep(0, [2, 2], [2, 0], "crashed"), ep(1, [0, 1], [1, 1], "arrived"),
                                  ep(2, [1, 1, 1], [1, 1, 1], "arrived"), ep(3, [2], [2], "timeout")])
    left = deviation_outcomes(data)["left"]
    assert left["speed_up"] == {"episodes": 1, "arrived": 0.0}
    assert left["slow_down"] == {"episodes": 1, "arrived": 1.0}
    assert left["none"] == {"episodes": 2, "arrived": 0.5}
    assert left["all"]["episodes"] == 4 and deviation_outcomes(data)["right"]["all"]["arrived"] is None
    share, entropy = arrival_base_rate([data])
    assert share == 5 / 8 and abs(entropy - 0.6616) < 1e-3


def test_deviating_steps_count_which_action_became_which_and_the_speed_there():
    from mtd_ros.core.scenario import FEATURES
    from mtd_ros.data.deviations import deviating_steps, format_deviating

    e = _episode("straight", 4, teacher=True)
    e.obs[:, 0, FEATURES.index("vx")], e.obs[:, 0, FEATURES.index("vy")] = [0.0, 3.0, 4.0, 8.0], [0.0, 4.0, 0.0, 0.0]
    e.teacher = np.array([2, 2, 1, -1], np.int8)
    e.actions = np.array([1, 2, 0, 0], np.int8)
    got = deviating_steps(Dataset.from_episodes([e]))
    assert list(got) == ["straight"]  # the other tasks have no labelled step
    row = got["straight"]
    assert row["steps"] == 3 and row["left"] == 2  # the unlabelled step counts for neither
    assert row["pairs"]["speed_up>cruise"] == 1 and row["pairs"]["cruise>slow_down"] == 1
    assert sum(row["pairs"].values()) == 2
    assert row["speed_left"] == 2.0 and row["speed_followed"] == 5.0
    assert "speed_up>cruise" in format_deviating("d", got)


def test_deviations_of_several_folders_end_with_their_steps_together(tmp_path, capsys):
    from mtd_ros.cli import main

    for name, executed in (("a", [1, 2, 0]), ("b", [2, 2, 2])):
        e = _episode("left", 3, teacher=True)
        e.teacher, e.actions = np.array([2, 2, 2], np.int8), np.array(executed, np.int8)
        Dataset.from_episodes([e]).save(tmp_path / name)
    assert main(["dataset", "deviations", str(tmp_path / "a"), str(tmp_path / "b")]) == 0
    together = capsys.readouterr().out.split("all 2 folders:")[1].splitlines()
    left = next(line.split() for line in together if line.startswith("left"))
    assert left[1:3] == ["6", "2"]  # 6 labelled steps, 2 that left the teacher, both in folder a


def test_relabel_gives_the_experts_labels_and_probabilities_of_recorded_states(tmp_path):
    """A memoryless teacher labels recorded states after the fact: on the expert's own drives, its labels are the
    executed actions; the probabilities round-trip and a bad row is refused."""
    from mtd_ros.data.inprocess import record_episodes
    from mtd_ros.data.relabel import relabel
    from mtd_ros.policies import PolicyError

    driven = record_episodes("expert", ["left", "right"], 1, 11)
    data = Dataset.from_episodes(driven + [_episode("straight", 4)])
    out = relabel(data, "expert", "src")
    p = out.arrays["teacher_probs"]
    assert p.shape == (data.steps, 3) and (np.abs(p.sum(1) - 1) < 1e-5).all()
    assert (out.arrays["teacher"] == p.argmax(1)).all()
    n = sum(e.length for e in driven)
    assert (out.arrays["teacher"][:n] == out.arrays["actions"][:n]).all()
    assert np.array_equal(out.arrays["actions"], data.arrays["actions"])
    assert out.manifest["relabel"]["teacher"] == "expert" and out.manifest["relabel"]["checkpoints"]
    out.save(tmp_path / "r")
    back = Dataset.load(tmp_path / "r")
    assert np.array_equal(back.episode(0).teacher_probs, p[:driven[0].length])
    assert back.counts()["teacher_prob_steps"] == data.steps
    assert Dataset.from_episodes([_episode("left", 3)]).teacher_prob_steps().sum() == 0
    with pytest.raises(PolicyError, match="no action probabilities"):
        relabel(data, "constant:action=1")
    back.arrays["teacher_probs"][0] = [0.5, 0.5, 0.5]
    with pytest.raises(DatasetError, match="teacher_probs"):
        back.check()


def test_relabel_with_a_simulator_teacher_replays_each_episode_and_refuses_one_that_does_not_replay():
    """The oracle reads the simulator: relabelling its own drive replays the episode from its seed, so every label
    is the action it took; a recording the env does not reproduce is refused, not labelled."""
    from mtd_ros.data.inprocess import record_episodes
    from mtd_ros.data.relabel import relabel

    data = Dataset.from_episodes(record_episodes("oracle", ["right"], 1, 13))
    out = relabel(data, "oracle", "src")
    assert np.array_equal(out.arrays["teacher"], data.arrays["actions"])
    assert (out.arrays["teacher_probs"].max(1) == 1.0).all() and out.manifest["relabel"]["teacher"] == "oracle"
    data.arrays["obs"][3, 0, 1] += 1.0
    with pytest.raises(DatasetError, match="does not replay: step 3"):
        relabel(data, "oracle")


def test_relabel_with_a_rule_gives_its_decisions_one_hot():
    """The rules are memoryless too: on rule_map's own drives, relabelled by rule_map, each label is the action it
    took; relabelled by the line-prediction rule, the labels are that rule's own decisions."""
    from mtd_ros.data.inprocess import record_episodes
    from mtd_ros.data.relabel import relabel
    from mtd_ros.policies.rule import RulePolicy

    driven = record_episodes("rule_map", ["left"], 1, 12)
    data = Dataset.from_episodes(driven)
    out = relabel(data, "rule_map", "src")
    assert np.array_equal(out.arrays["teacher"], out.arrays["actions"])
    assert set(np.unique(out.arrays["teacher_probs"])) == {0.0, 1.0}
    line = relabel(data, "rule", "src").arrays["teacher"]
    rule = RulePolicy()
    assert line.tolist() == [rule.decide(m, "left") for m in data.arrays["obs"]]


def test_teacher_confidence_counts_the_unsure_steps_per_task():
    from mtd_ros.data.deviations import teacher_confidence

    e = _episode("left", 4)
    e.teacher_probs = np.array([[0.95, 0.05, 0], [0.5, 0.3, 0.2], [0.1, 0.85, 0.05], [0, 0, 1]], np.float32)
    got = teacher_confidence(Dataset.from_episodes([e, _episode("right", 3)]))
    assert list(got) == ["left"] and got["left"]["steps"] == 4
    assert got["left"]["below"] == 0.5 and abs(got["left"]["median"] - 0.9) < 1e-6


def test_standstill_labels_share_the_stopped_steps_and_their_labels():
    from mtd_ros.core.scenario import FEATURES
    from mtd_ros.data.deviations import standstill_labels

    e = _episode("straight", 4, teacher=True)
    e.obs[:, 0, FEATURES.index("vx")], e.obs[:, 0, FEATURES.index("vy")] = [0.0, 0.5, 3.0, 0.2], 0.0
    e.teacher = np.array([1, 2, 0, -1], np.int8)
    e.actions = np.array([0, 0, 0, 1], np.int8)
    got = standstill_labels(Dataset.from_episodes([e]))["straight"]
    assert got["steps"] == 4 and got["standstill"] == 0.75
    assert abs(got["cruise"] - 2 / 3) < 1e-9 and abs(got["speed_up"] - 1 / 3) < 1e-9 and got["slow_down"] == 0


