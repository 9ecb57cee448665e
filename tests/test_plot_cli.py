"""`mtd plot outcomes | sweep | curves | training`: each writes a non-empty PNG from the committed sample data."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from mtd_ros.cli import main
from mtd_ros.cli.plot import (
    parse_reference,
    pick_summaries,
    read_conditions,
    read_summaries,
)
from mtd_ros.core.scenario import ScenarioConfig
from mtd_ros.views.training_curves import read_log

DATA = Path(__file__).parent / "data" / "plots"


def assert_png(path: Path) -> None:
    image = np.asarray(Image.open(path).convert("RGB"))
    assert image.shape[0] > 300 and image.shape[1] > 600
    assert (image < 200).any(axis=2).mean() > 0.01  # something is drawn, not a blank canvas


@pytest.mark.parametrize("argv", [
    ["outcomes", str(DATA / "outcomes" / "rule.json"), str(DATA / "outcomes" / "baselines.json")],
    ["outcomes", str(DATA / "outcomes" / "rule.json"), str(DATA / "outcomes" / "baselines.json"),
     "--policies", "oracle", "rule", "--labels", "ceiling", "the rule", "--reference", "paper=70,83,95"],
    ["sweep", str(DATA / "outcomes" / "rule.json"), str(DATA / "outcomes" / "baselines.json"), "--labels", "a", "b"],
    ["curves", str(DATA / "experts"), "--window", "10"],
    ["training", str(DATA / "gpt")],
    ["training", str(DATA / "gpt" / "600K")],  # no success columns: that panel says so
])
def test_every_plot_command_writes_a_png(argv, tmp_path, capsys):
    out = tmp_path / "figure.png"
    assert main(["plot", *argv, "-o", str(out)]) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    assert_png(out)


def test_outcomes_merge_files_and_keep_repeated_labels_apart():
    rule = str(DATA / "outcomes" / "rule.json")
    assert list(read_summaries([rule, str(DATA / "outcomes" / "baselines.json")])) == [
        "rule", "constant:action=2", "oracle"]
    assert list(read_summaries([rule, rule])) == ["rule", "rule (rule)"]


def test_outcomes_pick_order_and_rename_policies():
    summaries = read_summaries([str(DATA / "outcomes" / "rule.json"), str(DATA / "outcomes" / "baselines.json")])
    picked = pick_summaries(summaries, ["oracle", "rule"], ["ceiling", "the rule"])
    assert list(picked) == ["ceiling", "the rule"] and picked["ceiling"] is summaries["oracle"]
    assert list(pick_summaries(summaries, None, None)) == list(summaries)
    with pytest.raises(ValueError, match="no 'expert' in the files; they hold 'rule', 'constant:action=2', 'oracle'"):
        pick_summaries(summaries, ["expert"], None)
    with pytest.raises(ValueError, match="one per policy"):
        pick_summaries(summaries, ["oracle", "rule"], ["ceiling"])


def test_a_reference_is_a_label_and_three_rates_or_a_clear_error(capsys, tmp_path):
    assert parse_reference("paper's MTD-GPT=70,83,95") == ("paper's MTD-GPT", {"left": 70, "straight": 83, "right": 95})
    assert parse_reference(None) is None
    for bad in ("70,83,95", "paper=70,83", "paper=a,b,c"):
        with pytest.raises(ValueError, match="LABEL=LEFT,STRAIGHT,RIGHT"):
            parse_reference(bad)
    out = tmp_path / "figure.png"
    assert main(["plot", "outcomes", str(DATA / "outcomes" / "rule.json"), "--reference", "x=1", "-o", str(out)]) == 2
    assert "LABEL=LEFT,STRAIGHT,RIGHT" in capsys.readouterr().err and not out.exists()


def test_sweep_conditions_group_files_and_are_labelled_by_their_scenario(tmp_path):
    rule, both = str(DATA / "outcomes" / "rule.json"), str(DATA / "outcomes" / "baselines.json")
    dense = tmp_path / "dense.json"
    doc = json.loads(Path(rule).read_text())
    dense.write_text(json.dumps({**doc, "scenario": asdict(ScenarioConfig(spawn_probability=0.9))}))
    conditions = read_conditions([rule, both, str(dense), rule], None, group=2)
    assert [label for label, _ in conditions] == ["default", "spawn_probability=0.9"]
    assert list(conditions[0][1]) == ["rule", "constant:action=2", "oracle"]
    with pytest.raises(ValueError, match="groups of 3"):
        read_conditions([rule, both], None, group=3)
    with pytest.raises(ValueError, match="one per condition"):
        read_conditions([rule, both], ["x"], group=1)


def test_training_log_tolerates_missing_and_empty_cells():
    columns = read_log(DATA / "gpt" / "1.2M" / "log.csv")
    assert set(columns) == {"loss", "action_error", "success_left", "success_straight", "success_right"}
    steps, values = columns["success_left"]
    assert len(steps) == 10 and steps[0] == 500 and values.max() <= 1  # only the rows that evaluated
    assert "success_left" not in read_log(DATA / "gpt" / "600K" / "log.csv")


@pytest.mark.parametrize("argv, message", [
    (["outcomes", "README.md"], "cannot read it as JSON"),
    (["outcomes", str(DATA / "experts" / "ppo-attention-left" / "run.json")], "mtd evaluate --json"),
    (["curves", "nowhere"], "no training runs"),
    (["training", "nowhere"], "give GPT run directories"),
    (["training", str(DATA / "outcomes" / "rule.json")], "not a training log"),
])
def test_plot_errors_say_what_to_do(argv, message, tmp_path, capsys):
    assert main(["plot", *argv, "-o", str(tmp_path / "x.png")]) == 2
    assert message in capsys.readouterr().err
