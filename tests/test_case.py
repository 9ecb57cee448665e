"""`mtd case`: one situation driven by several policies, recorded step by step and drawn."""

from __future__ import annotations

import json

import pytest
from test_plot_cli import assert_png

from mtd_ros.cli import main
from mtd_ros.core.scenario import ScenarioConfig
from mtd_ros.eval.evaluation import evaluate
from mtd_ros.views.case import CaseError, drive_case, failed_seeds, write_case

SEED = 21
"""left, seed 21: the rule waits and arrives in 14 steps, always speeding up crashes in 6 (docs/results)"""
POLICIES = ["rule", "constant:action=2"]


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    folder = tmp_path_factory.mktemp("case")
    case = drive_case("left", SEED, POLICIES)
    paths = write_case(case, folder, "mtd case (test)")
    return case, json.loads((folder / "case.json").read_text()), paths


def test_every_outcome_is_the_one_mtd_evaluate_gives(written):
    case, doc, _ = written
    for policy in POLICIES:
        [result] = evaluate(policy, ["left"], episodes=1, seed=SEED, progress=False)
        run = doc["runs"][policy]
        assert (run["outcome"], run["return"], run["length"]) == (result.outcome, result.ret, result.length)
        assert [s["action"] for s in run["steps"][:-1]] == list(result.actions)
    assert doc["outcomes"] == {"rule": "arrived", "constant:action=2": "crashed"}


def test_the_json_holds_every_step_of_every_policy(written):
    _, doc, _ = written
    assert (doc["task"], doc["seed"], doc["policies"], doc["command"]) == ("left", SEED, POLICIES, "mtd case (test)")
    assert ScenarioConfig.from_dict(doc["scenario"]) == ScenarioConfig()
    for run in doc["runs"].values():
        steps = run["steps"]
        assert len(steps) == run["length"] + 1 and [s["step"] for s in steps] == list(range(len(steps)))
        assert steps[-1]["action"] is None and all(s["action"] in (0, 1, 2) for s in steps[:-1])
        assert steps[0]["distance"] == pytest.approx(60.0) and steps[0]["speed"] == pytest.approx(8.0)
        assert run["end_step"] == steps[-1]["step"]
        assert all(s["distance"] <= 0 for s in steps if s["in_junction"])
        crossed = next((s["step"] for s in steps if s["distance"] <= 0), None)
        assert run["junction_step"] == crossed  # the first step past the stop line is the first inside
    first = doc["runs"]["rule"]["steps"], doc["runs"]["constant:action=2"]["steps"]
    k = doc["first_disagreement"]
    assert first[0][k]["action"] != first[1][k]["action"]
    assert all(a["action"] == b["action"] and a["x"] == b["x"] for a, b in zip(first[0][:k], first[1][:k]))


def test_the_pictures_are_written_and_not_blank(written):
    _, _, paths = written
    assert [p.name for p in paths] == ["case.json", "case.png", "frames.png"]
    for path in paths[1:]:
        assert_png(path)


def results_file(tmp_path, **changes):
    """A hand-made `mtd evaluate --json` document: constant:action=2 crashed left seed 21."""
    episode = {"episode": 0, "task": "left", "seed": 20, "outcome": "arrived", "ret": 10.0, "length": 8,
               "actions": [], "background_crashes": 0}
    detail = {"constant:action=2": [
        {**episode, "seed": 22, "outcome": "timeout"},
        {**episode, "seed": 20},
        {**episode, "seed": SEED, "outcome": "crashed"},
        {**episode, "task": "right", "seed": 20, "outcome": "crashed"},
    ], "rule": [{**episode, "task": "right"}]}
    doc = {"command": "mtd evaluate", "tasks": ["left", "right"], "episodes": 3, "seed": 20,
           "scenario": ScenarioConfig().to_dict(), "summary": {}, "episodes_detail": detail, **changes}
    path = tmp_path / "results.json"
    path.write_text(json.dumps(doc))
    return path, doc


def test_failures_are_the_crashes_and_timeouts_of_that_policy_and_task(tmp_path):
    _, doc = results_file(tmp_path)
    assert failed_seeds(doc, "constant:action=2", "left") == [(SEED, "crashed"), (22, "timeout")]
    assert failed_seeds(doc, "constant:action=2", "right") == [(20, "crashed")]
    with pytest.raises(CaseError, match="has no left episodes of rule; its tasks: right"):
        failed_seeds(doc, "rule", "left")
    with pytest.raises(CaseError, match="has no policy 'gpt'; it has constant:action=2, rule"):
        failed_seeds(doc, "gpt", "left")


def test_failures_command_draws_each_failed_seed_in_its_folder(tmp_path, capsys):
    path, _ = results_file(tmp_path)
    out = tmp_path / "failures"
    assert main(["case", "--failures", str(path), "--task", "left", "--limit", "1", "--policy", "rule",
                 "--focus", "constant:action=2", "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "constant:action=2 failed 2 left episodes" in printed and "note:" not in printed
    assert sorted(p.name for p in out.iterdir()) == [f"seed_{SEED}"]
    doc = json.loads((out / f"seed_{SEED}" / "case.json").read_text())
    assert doc["policies"] == ["constant:action=2", "rule"]  # the focus policy is driven first
    assert doc["outcomes"] == {"constant:action=2": "crashed", "rule": "arrived"}


@pytest.mark.parametrize("args,message", [
    (["--seed", "0", "--policy", "nosuch"], "unknown policy 'nosuch'"),
    (["--seed", "0", "--policy", "rule", "rule"], "policy rule is given twice"),
    (["--seed", "-1", "--policy", "rule"], "the seed must be non-negative"),
    (["--policy", "rule"], "give --seed SEED"),
    (["--seed", "0", "--policy", "rule", "--limit", "2"], "--focus and --limit go with --failures"),
    (["--seed", "0", "--policy", "rule", "--scenario", "spawn_probability=2"], "spawn_probability must be in"),
    (["--failures", "RESULTS", "--policy", "gpt"], "has no policy 'gpt'; it has constant:action=2, rule"),
    (["--failures", "RESULTS", "--policy", "rule"], "has no left episodes of rule; its tasks: right"),
    (["--failures", "RESULTS", "--policy", "rule", "--seed", "3"], "leave out --seed and --scenario"),
    (["--failures", "RESULTS", "--policy", "rule", "--limit", "0"], "--limit must be at least 1"),
    (["--failures", "MISSING", "--policy", "rule"], "cannot read it as JSON"),
])
def test_bad_input_is_one_line_and_exit_2(args, message, tmp_path, capsys):
    path, _ = results_file(tmp_path)
    args = [{"RESULTS": str(path), "MISSING": str(tmp_path / "missing.json")}.get(a, a) for a in args]
    assert main(["case", "--task", "left", *args, "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("mtd case: ") and message in err[0], err
    assert not (tmp_path / "out").exists()
