import json

import pytest

from mtd_ros.cli import main
from mtd_ros.eval.evaluation import evaluate, wilson_interval
from mtd_ros.policies.base import PolicySpec
from mtd_ros.sim.simulation import episode_plan


def test_two_evaluations_with_one_seed_are_identical():
    a = evaluate("random", ["left", "right"], episodes=3, seed=4, progress=False)
    b = evaluate("random", ["left", "right"], episodes=3, seed=4, progress=False)
    assert a == b
    assert [r.seed for r in a if r.task == "left"] == [4, 5, 6]


def test_workers_do_not_change_outcomes():
    one = evaluate("random", ["straight"], episodes=4, seed=0, progress=False)
    two = evaluate("random", ["straight"], episodes=4, seed=0, workers=2, progress=False)
    assert one == two


def test_episode_plan_interleaves_tasks():
    plan = episode_plan(["left", "right"], 2, 10)
    assert [(p.episode, p.task, p.seed) for p in plan] == [(0, "left", 10), (1, "right", 10), (2, "left", 11), (3, "right", 11)]
    with pytest.raises(ValueError, match="unknown task"):
        episode_plan(["up"], 1, 0)


def test_wilson_interval():
    lo, hi = wilson_interval(50, 100)
    assert lo == pytest.approx(0.404, abs=1e-3) and hi == pytest.approx(0.596, abs=1e-3)
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == 1.0


def test_policy_spec_parsing():
    spec = PolicySpec.parse("constant:action=2")
    assert spec.name == "constant" and spec.params == {"action": 2}
    with pytest.raises(ValueError, match="key=value"):
        PolicySpec.parse("constant:2")


def test_cli_writes_json_and_png(tmp_path, capsys):
    out, png = tmp_path / "r.json", tmp_path / "r.png"
    assert main(["evaluate", "--policy", "constant:action=2", "--tasks", "right", "--episodes", "2",
                 "--json", str(out), "--plot", str(png), "--quiet"]) == 0
    doc = json.loads(out.read_text())
    row = doc["summary"]["constant:action=2"]["right"]
    assert row["n"] == 2
    assert sum(row[o]["count"] for o in ("arrived", "crashed", "timeout", "decision_timeout")) == 2
    assert png.stat().st_size > 1000
    assert "success %" in capsys.readouterr().out


def test_cli_unknown_policy_fails_with_the_list(capsys):
    assert main(["evaluate", "--policy", "nope", "--episodes", "1", "--quiet"]) == 2
    assert "known policies" in capsys.readouterr().err


def test_cli_bad_policy_parameter_fails_with_a_message(capsys):
    assert main(["evaluate", "--policy", "constant:2", "--episodes", "1", "--quiet"]) == 2
    assert "'2' is not key=value" in capsys.readouterr().err
