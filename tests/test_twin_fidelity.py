"""The closed-loop comparison's statistics and its command (the figures themselves are in docs/twin.md)."""

import json
import subprocess
import sys

import pytest

from mtd_ros.twin.fidelity import compare_rates, two_mean_p, two_proportion_p


def summary(label: str, counts: dict[str, tuple[int, int, int]]) -> dict:
    tasks = {}
    for task, (a, c, t) in counts.items():
        n = a + c + t
        tasks[task] = {"n": n, **{name: {"count": k, "rate": k / n, "ci95": [0.0, 1.0]}
                                  for name, k in zip(("arrived", "crashed", "timeout"), (a, c, t))}}
    return {"summary": {label: tasks}}


def test_two_proportion_p():
    assert two_proportion_p(50, 100, 50, 100) == pytest.approx(1.0)
    assert two_proportion_p(0, 100, 0, 100) == 1.0 and two_proportion_p(100, 100, 100, 100) == 1.0
    assert two_proportion_p(10, 100, 30, 100) == pytest.approx(0.00035, abs=1e-4)  # z = 3.57
    assert two_mean_p({"mean": 1.0, "sd": 1.0, "n": 100}, {"mean": 1.0, "sd": 1.0, "n": 100}) == pytest.approx(1.0)


def test_compare_rates_says_which_rates_differ(tmp_path):
    highway = summary("rule", {"left": (700, 100, 200), "right": (980, 20, 0)})
    twin = summary("rule", {"left": (600, 150, 250), "right": (975, 25, 0)})
    rows = compare_rates(highway, twin)
    assert len(rows) == 6
    by = {(r["task"], r["outcome"]): r for r in rows}
    assert not by["left", "arrived"]["same"] and by["right", "arrived"]["same"]
    (tmp_path / "h.json").write_text(json.dumps(highway))
    (tmp_path / "t.json").write_text(json.dumps(twin))
    out = subprocess.run([sys.executable, "-m", "mtd_ros.cli", "twin", "compare", str(tmp_path / "h.json"),
                          str(tmp_path / "t.json")], capture_output=True, text=True, check=True).stdout
    assert "| rule | left | 1000 / 1000 | 70.0 [0.0, 100.0] / 10.0 / 20.0 |" in out and "| NO |" in out
    assert "| rule | right |" in out and "| yes |" in out
