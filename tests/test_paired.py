"""`mtd paired`: two policies' episodes paired by task and seed, the paired difference's interval, McNemar's test."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mtd_ros.cli import main
from mtd_ros.core.scenario import ScenarioConfig
from mtd_ros.eval.evaluation import EpisodeResult, results_to_json
from mtd_ros.eval.paired import PairedTask, compare


def episodes(task: str, outcomes: str, first_seed: int = 100) -> list[dict]:
    """One episode per letter: a arrived, c crashed, t timeout."""
    names = {"a": "arrived", "c": "crashed", "t": "timeout"}
    return results_to_json([EpisodeResult(i, task, first_seed + i, names[o], 0.0, 10)
                            for i, o in enumerate(outcomes)])


def write_run(path: Path, detail: dict[str, list[dict]], scenario: dict | None = None) -> str:
    doc = {"command": "test", "tasks": ["left"], "episodes": 0, "seed": 100,
           "scenario": scenario or ScenarioConfig().to_dict(), "summary": {k: {} for k in detail},
           "episodes_detail": detail}
    path.write_text(json.dumps(doc))
    return str(path)


def test_the_interval_is_newcombes_method_10():
    # Newcombe (1998), paired example (a): 36 / 12 / 2 / 0, A - B = 0.2, method 10: 0.0569 to 0.3404
    row = PairedTask("left", both=36, only_a=12, only_b=2, neither=0)
    low, high = row.interval()
    assert row.difference == pytest.approx(-0.2)
    assert (-high, -low) == pytest.approx((0.0569, 0.3404), abs=1e-4)


def test_the_interval_stays_inside_the_possible_and_holds_the_estimate():
    for counts in [(0, 0, 0, 10), (10, 0, 0, 0), (0, 10, 0, 0), (0, 0, 10, 0), (3, 1, 4, 2), (185, 9, 4, 2)]:
        row = PairedTask("right", *counts)
        low, high = row.interval()
        assert -1.0 <= low <= row.difference <= high <= 1.0


def test_mcnemar_is_the_exact_binomial_test_of_the_discordant_episodes():
    assert PairedTask("right", 185, 9, 4, 2).mcnemar_p() == pytest.approx(2 * 1093 / 2 ** 13)
    assert PairedTask("right", 5, 0, 0, 5).mcnemar_p() == 1.0
    assert PairedTask("right", 0, 0, 10, 0).mcnemar_p() == pytest.approx(2 / 2 ** 10)


def test_episodes_pair_by_task_and_seed_and_unmatched_seeds_are_left_out():
    a = episodes("left", "aacta") + episodes("right", "aa")
    b = episodes("left", "aacaa", first_seed=101) + episodes("right", "ac")  # left seeds 101..105
    rows = {row.task: row for row in compare(a, b)}
    # the seeds both ran, 101..104: a drove a c t a, b drove a a c a
    assert rows["left"].n == 4
    assert (rows["left"].both, rows["left"].only_a, rows["left"].only_b, rows["left"].neither) == (2, 0, 1, 1)
    assert (rows["right"].both, rows["right"].only_a, rows["right"].only_b, rows["right"].neither) == (1, 1, 0, 0)


def test_runs_that_share_no_episode_or_repeat_one_are_refused():
    with pytest.raises(ValueError, match="share no episode"):
        compare(episodes("left", "aa"), episodes("left", "aa", first_seed=500))
    with pytest.raises(ValueError, match="run twice"):
        compare(episodes("left", "aa") + episodes("left", "a"), episodes("left", "aa"))


def test_the_command_prints_each_task_and_writes_json(tmp_path, capsys):
    one = write_run(tmp_path / "one.json", {"expert": episodes("left", "aaaacc"), "rule": episodes("left", "accccc")})
    two = write_run(tmp_path / "two.json", {"gpt": episodes("left", "aaaaaa")})
    out = tmp_path / "paired.json"
    assert main(["paired", one, two, "--policies", "expert", "gpt", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "A: expert" in text and "B: gpt" in text and "left" in text
    doc = json.loads(out.read_text())
    row = doc["tasks"][0]
    assert (row["both"], row["only_a"], row["only_b"], row["neither"]) == (4, 0, 2, 0)
    assert row["difference"] == pytest.approx(2 / 6)


@pytest.mark.parametrize("policies, message", [
    (None, "name two with --policies"),
    (["expert", "nope"], "no policy 'nope'"),
    (["expert", "expert"], "twice"),
])
def test_the_command_says_which_policies_it_knows(tmp_path, capsys, policies, message):
    one = write_run(tmp_path / "one.json", {"expert": episodes("left", "aa"), "rule": episodes("left", "ac"),
                                            "gpt": episodes("left", "cc")})
    argv = ["paired", one] + (["--policies", *policies] if policies else [])
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "'expert'" in err


def test_runs_on_other_scenarios_or_unreadable_files_are_refused(tmp_path, capsys):
    one = write_run(tmp_path / "one.json", {"expert": episodes("left", "aa")})
    other = ScenarioConfig().to_dict() | {"spawn_probability": 0.3}
    two = write_run(tmp_path / "two.json", {"gpt": episodes("left", "aa")}, scenario=other)
    assert main(["paired", one, two]) == 2
    assert "another scenario" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    assert main(["paired", one, str(bad)]) == 2
    assert "cannot read it as JSON" in capsys.readouterr().err
