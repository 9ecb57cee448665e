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
