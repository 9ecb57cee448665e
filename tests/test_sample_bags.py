"""The committed sample: its dataset rebuilds byte for byte from its bags, and MTD-GPT learns from it."""

from __future__ import annotations

import csv
import json
from pathlib import Path

from mtd_ros.data.build import BuildOptions, build
from mtd_ros.data.dataset import Dataset
from mtd_ros.gpt.train import TrainConfig, train

BAGS = Path(__file__).resolve().parents[1] / "bags"
SAMPLE = [BAGS / "sample_expert_oracle" / "pair0", BAGS / "sample_expert_oracle" / "pair1"]


def test_sample_dataset_rebuilds_byte_identical(tmp_path):
    committed = BAGS / "sample_dataset"
    manifest = json.loads((committed / "manifest.json").read_text())
    data = build(SAMPLE, BuildOptions(mix="all", command=manifest["command"]), progress=False)
    data.save(tmp_path / "ds")
    for name in ("data.safetensors", "manifest.json"):
        assert (tmp_path / "ds" / name).read_bytes() == (committed / name).read_bytes(), name
    loaded = Dataset.load(committed)
    assert loaded.episodes == 6 and loaded.manifest["counts"]["teacher_labelled_steps"] == loaded.steps


def test_a_short_training_run_on_the_sample_lowers_the_loss(tmp_path):
    config = TrainConfig(data=[str(BAGS / "sample_dataset")], output=str(tmp_path / "run"), preset="600K",
                         n_layer=1, n_embd=32, n_head=2, context=8, batch_size=16, steps=40, lr=3e-3,
                         log_every=10, eval_every=0, checkpoint_every=20, threads=1, device="cpu",
                         labels="teacher")
    train(config, progress=False)
    with open(tmp_path / "run" / "log.csv") as f:
        rows = list(csv.DictReader(f))
    assert float(rows[-1]["loss"]) < float(rows[0]["loss"])
