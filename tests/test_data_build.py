"""Bags -> dataset: what the simulator reported is what the dataset holds; damaged episodes are refused by reason."""

import json
import os

import numpy as np
import pytest
from data_helpers import EPI, OBS, run_documents, write_bag

from mtd_ros.cli.data import add_parser  # noqa: F401 - the CLI module imports cleanly
from mtd_ros.core.scenario import ScenarioConfig
from mtd_ros.data.build import BuildOptions, build
from mtd_ros.data.dataset import Dataset, DatasetError, returns_to_go
from mtd_ros.data.episodes import read_bag
from mtd_ros.eval.evaluation import evaluate

TASKS = ["left", "straight", "right"]


@pytest.fixture(scope="module")
def documents():
    return run_documents("constant:action=1", TASKS, 2, 0)


def test_dataset_holds_what_the_simulator_reported(tmp_path, documents):
    data = build([write_bag(tmp_path / "bag", documents)], BuildOptions(mix="all"), progress=False)
    expected = evaluate("constant:action=1", TASKS, 2, 0, progress=False)
    assert data.episodes == len(expected) == 6
    for i, r in enumerate(expected):
        e = data.episode(i)
        assert (e.task, e.seed, e.outcome, e.length) == (r.task, r.seed, r.outcome, r.length)
        assert e.actions.tolist() == list(r.actions)
        assert e.ret == pytest.approx(r.ret, abs=1e-5)
        assert np.allclose(data.arrays["rtg"][data.episode_slice(i)], returns_to_go(e.rewards))
        assert data.arrays["rtg"][data.episode_slice(i)][0] == pytest.approx(r.ret, abs=1e-4)
    assert ScenarioConfig.from_dict(data.manifest["scenario"]) == ScenarioConfig()
    assert data.manifest["counts"]["per_policy"] == {"constant-cruise": 6}


def test_equal_mix_and_filters(tmp_path, documents):
    bag = write_bag(tmp_path / "bag", documents)
    everything = build([bag], BuildOptions(mix="all"), progress=False)
    arrived = sum(everything.outcome_of(i) == "arrived" for i in range(everything.episodes))
    only = build([bag], BuildOptions(mix="all", outcomes=("arrived",)), progress=False)
    assert only.episodes == arrived and all(only.outcome_of(i) == "arrived" for i in range(only.episodes))
    equal = build([bag], BuildOptions(mix="equal", outcomes=("arrived",)), progress=False)
    per_task = [equal.manifest["counts"]["per_task"][t]["episodes"] for t in TASKS]
    assert len(set(per_task)) == 1
    assert build([bag], BuildOptions(policies=("rule",)), progress=False).episodes == 0


def _without(documents, pick):
    """Drop the first document for which ``pick(topic, doc)`` holds."""
    i = next(i for i, (t, d) in enumerate(documents) if pick(t, d))
    return documents[:i] + documents[i + 1:], documents[i]


def _first_episode(topic, doc, t=OBS, step=3):
    return topic == t and doc["episode"] == 0 and doc.get("step") == step


@pytest.mark.parametrize("damage, reason", [
    ("drop_step", "missing_step"),
    ("duplicate_step", "duplicate_step"),
    ("swap_steps", "out_of_order_step"),
    ("no_end", "no_end_event"),
    ("invalid", "invalid_message"),
    ("bad_return", "inconsistent_return"),
])
def test_damaged_episode_is_refused_by_reason(tmp_path, documents, damage, reason):
    docs = list(documents)
    if damage == "drop_step":
        docs, _ = _without(docs, _first_episode)
    elif damage == "duplicate_step":
        i = next(i for i, (t, d) in enumerate(docs) if _first_episode(t, d))
        docs.insert(i + 1, docs[i])
    elif damage == "swap_steps":
        i = next(i for i, (t, d) in enumerate(docs) if _first_episode(t, d))
        j = next(j for j, (t, d) in enumerate(docs) if _first_episode(t, d, step=4))
        docs[i], docs[j] = docs[j], docs[i]
    elif damage == "no_end":
        docs, _ = _without(docs, lambda t, d: t == EPI and d["episode"] == 0 and d["event"] == "end")
    elif damage == "invalid":
        i = next(i for i, (t, d) in enumerate(docs) if _first_episode(t, d))
        bad = dict(docs[i][1], matrix=[[1.0, 2.0]])  # a row shorter than the features
        docs[i] = (OBS, json.dumps(bad))
    elif damage == "bad_return":
        i = next(i for i, (t, d) in enumerate(docs) if t == EPI and d["episode"] == 0 and d["event"] == "end")
        docs[i] = (EPI, dict(docs[i][1], **{"return": docs[i][1]["return"] + 1.0}))
    result = read_bag(write_bag(tmp_path / "bag", docs))
    assert result.refused == {reason: 1}
    assert [e.episode for e in result.episodes] == [1, 2, 3, 4, 5]
    data = build([tmp_path / "bag"], BuildOptions(mix="all"), progress=False)
    assert data.manifest["read"]["refused"][reason] == 1 and data.episodes == 5


def test_truncated_bag_keeps_its_complete_chunks(tmp_path, documents):
    bag = write_bag(tmp_path / "bag", documents, chunk_size=2048)
    (file,) = bag.glob("*.mcap")
    size = file.stat().st_size
    with open(file, "r+b") as f:
        f.truncate(size * 2 // 3)
    result = read_bag(bag)
    assert result.truncated == [file.name]
    assert 1 <= len(result.episodes) < 6
    assert sum(result.refused.values()) >= 1  # the episode cut in the middle has no end event
    data = build([bag], BuildOptions(mix="all"), progress=False)
    assert data.manifest["read"]["truncated_files"] == [f"bag/{file.name}"]


def test_not_a_bag_fails_clearly(tmp_path):
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "junk_0.mcap").write_bytes(b"this is not mcap" * 10)
    with pytest.raises(Exception, match="not an MCAP"):
        read_bag(tmp_path / "junk")


def test_different_scenarios_are_refused_together_unless_asked(tmp_path, documents):
    a = write_bag(tmp_path / "a", documents)
    other = run_documents("constant:action=1", ["right"], 1, 0, config=ScenarioConfig(spawn_probability=0.3))
    b = write_bag(tmp_path / "b", other)
    with pytest.raises(DatasetError, match="spawn_probability"):
        build([a, b], progress=False)
    data = build([a, b], BuildOptions(mix="all", allow_mixed_scenarios=True), progress=False)
    assert data.episodes == 7 and data.manifest["scenario"] is None


def test_build_twice_is_byte_identical(tmp_path, documents):
    bag = write_bag(tmp_path / "bag", documents)
    for name in ("x", "y"):
        build([bag], BuildOptions(command="fixed"), progress=False).save(tmp_path / name)
    for f in ("data.safetensors", "manifest.json"):
        assert (tmp_path / "x" / f).read_bytes() == (tmp_path / "y" / f).read_bytes()
    assert Dataset.load(tmp_path / "x").episodes == build([bag], progress=False).episodes


def test_cli_build_and_info(tmp_path, documents, capsys):
    from mtd_ros.cli import main

    bag = write_bag(tmp_path / "bag", documents)
    assert main(["dataset", "build", str(bag), "-o", str(tmp_path / "ds"), "--mix", "all", "--quiet"]) == 0
    assert main(["dataset", "info", str(tmp_path / "ds"), "--json"]) == 0
    out = capsys.readouterr().out
    assert '"episodes": 6' in out
    assert main(["dataset", "info", str(tmp_path / "nowhere")]) == 2
    assert main(["dataset", "build", str(tmp_path / "nowhere"), "-o", str(tmp_path / "ds2")]) == 2
    assert not os.path.exists(tmp_path / "ds2")


def test_demonstrations_are_a_view_of_the_dataset(tmp_path):
    from data_helpers import run_documents as docs_of

    from mtd_ros.experts.imitation import Demonstrations

    bag = write_bag(tmp_path / "bag", docs_of("constant:action=2", ["right"], 2, 0, teacher="constant:action=0"))
    build([bag], BuildOptions(mix="all"), progress=False).save(tmp_path / "ds")
    demos = Demonstrations.load(tmp_path / "ds")
    data = Dataset.load(tmp_path / "ds")
    assert demos.steps == data.steps and demos.meta["task"] == "right"
    assert set(demos.actions.tolist()) == {0}  # the teacher's labels, not the executed speed-ups
    assert set(data.arrays["actions"].tolist()) == {2}
    assert demos.episode_ends.tolist() == [data.episode_slice(i).stop for i in range(data.episodes)]
