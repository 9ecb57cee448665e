"""`mtd bag compare` on in-process bags: its counts are the bag's, hot swaps included (no ROS)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from bag_samples import record

from mtd_ros import bag
from mtd_ros.views.compare import compare, format_comparison, plot_agreement

SWAP = (1, 12)
"""episode 1 (right), step 12: the car follows the shadow from there on"""


@pytest.fixture(scope="module")
def swapped(tmp_path_factory):
    """rule drives, constant speed up in shadow, teacher labels; a hot swap to the shadow in episode 1."""
    folder = tmp_path_factory.mktemp("compare") / "bag"
    return record(folder, tasks=("left", "right"), episodes=1, seed=0, teacher=True, shadow="constant:action=2",
                  swap_at=SWAP)


def raw_counts(folder):
    """The same counts, straight from the messages: who drove each decision step, who answered what."""
    docs = {t: [json.loads(m.text()) for m in bag.read_messages(folder, [t])]
            for t in ("/mtd/observation", "/mtd/action", "/shadow/constant/mtd/action", "/mtd/teacher", "/mtd/swap")}
    by_step = {t: {(d["episode"], d["step"]): d["action"] for d in docs[t]}
               for t in ("/mtd/action", "/shadow/constant/mtd/action", "/mtd/teacher")}
    (swap,) = docs["/mtd/swap"]
    counts = {}
    for obs in docs["/mtd/observation"]:
        if obs["done"]:
            continue
        key = (obs["episode"], obs["step"])
        after = key >= (swap["episode"], swap["step"])
        driver, shadow = ("/shadow/constant/mtd/action", "/mtd/action") if after else (
            "/mtd/action", "/shadow/constant/mtd/action")
        pair = "rule vs constant" if after else "constant vs rule"
        for task in (obs["task"], "all"):
            row = counts.setdefault(pair, {}).setdefault(task, {"steps": 0, "agree": 0, "teacher_driver": 0,
                                                                "teacher_shadow": 0, "teacher_neither": 0})
            row["steps"] += 1
            d, s, t = by_step[driver][key], by_step[shadow][key], by_step["/mtd/teacher"][key]
            row["agree"] += d == s
            if d != s:
                row["teacher_driver" if t == d else "teacher_shadow" if t == s else "teacher_neither"] += 1
    return counts, docs


def test_counts_match_the_bag_with_a_hot_swap(swapped):
    result = compare(swapped)
    counts, docs = raw_counts(swapped)
    assert result.counts() == counts
    assert result.nodes == {"rule": "/mtd/action", "constant": "/shadow/constant/mtd/action"}
    assert result.swaps == [{"episode": SWAP[0], "step": SWAP[1], "from": "rule", "to": "constant"}]
    decisions = sum(not o["done"] for o in docs["/mtd/observation"])
    assert result.decision_steps == decisions == sum(r["all"]["steps"] for r in counts.values())
    assert result.episodes == 2 and result.driverless == 0 and result.unanswered == {}
    # after the swap the car did what the shadow said: the executed actions are the constant's
    executed = {(o["episode"], o["step"] - 1): o["executed"] for o in docs["/mtd/observation"] if o["step"]}
    assert all(executed[(SWAP[0], s)] == 2 for s in range(SWAP[1], 20) if (SWAP[0], s) in executed)
    first = result.steps[0]
    assert (first.episode, first.step, first.speed, first.distance) == (0, 0, 8.0, 60.0)  # the spawn
    along = result.along()
    assert sum(n for bins in along["constant vs rule"].values() for _, n in bins.values()) == \
        counts["constant vs rule"]["all"]["steps"]


def test_report_json_and_png(swapped, tmp_path):
    result = compare(swapped)
    text = format_comparison(result, listed=3)
    assert "constant (shadow) against rule (driving)" in text and "rule (shadow) against constant (driving)" in text
    assert f"swaps: episode {SWAP[0]} step {SWAP[1]}: rule -> constant" in text
    assert "teacher sides with" in text and "where they disagree (first 3 of" in text
    out = subprocess.run([sys.executable, "-m", "mtd_ros.cli", "bag", "compare", str(swapped), "--json",
                          str(tmp_path / "c.json"), "--plot", str(tmp_path / "c.png")],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    doc = json.loads((tmp_path / "c.json").read_text())
    assert doc["counts"] == result.counts()
    assert len(doc["disagreements"]) == sum(r["all"]["steps"] - r["all"]["agree"] for r in doc["counts"].values())
    assert (tmp_path / "c.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert plot_agreement(result, tmp_path / "again.png").exists()


@pytest.mark.slow
def test_a_bag_without_shadows_is_refused_with_one_line(tmp_path):
    folder = record(tmp_path / "plain", tasks=("right",), episodes=1, seed=0, policy="constant:action=2")
    for args, message in (([str(folder)], "holds no shadow decision node's actions"),
                          ([str(folder), "--plot", str(tmp_path / "x.gif")], "the figure is a PNG")):
        out = subprocess.run([sys.executable, "-m", "mtd_ros.cli", "bag", "compare", *args],
                             capture_output=True, text=True, timeout=120)
        lines = out.stderr.splitlines()
        assert out.returncode == 2 and len(lines) == 1 and lines[0].startswith("mtd bag compare: "), out.stderr
        assert message in lines[0]
    assert not (tmp_path / "x.gif").exists()
