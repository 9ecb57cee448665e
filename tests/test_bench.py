"""The benchmarks run (speed is measured in bench/, never asserted here)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCRIPTS = ["codec.py", "roundtrip.py", "stack_overhead.py", "collect_throughput.py", "recorder_throughput.py",
           "startup.py", "fast_road.py", "dataset_build.py", "soak.py", "check_latency.py", "gpt_latency.py",
           "live_overhead.py", "hosts.py"]


@pytest.mark.parametrize("script", SCRIPTS)
def test_every_benchmark_says_what_it_does(script):
    out = subprocess.run([sys.executable, str(ROOT / "bench" / script), "--help"], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("usage:")


def test_the_bench_command_writes_its_table(tmp_path):
    doc = tmp_path / "doc.md"
    doc.write_text("# figures\n\n<!-- bench:table -->\nstale table\n<!-- /bench:table -->\n\nafter\n")
    out = subprocess.run([sys.executable, "-m", "bench", "--quick", "--only", "codec", "--json",
                          str(tmp_path / "b.json"), "--docs", str(doc)], cwd=ROOT, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    rows = json.loads((tmp_path / "b.json").read_text())["rows"]
    assert [r["what"] for r in rows] == ["decode + validate + encode of one observation (CPU µs)"]
    assert rows[0]["ours"] > 0 and rows[0]["baseline"] > 0 and "cores" in rows[0]["load"]
    text = doc.read_text()
    assert "stale table" not in text and text.endswith("<!-- /bench:table -->\n\nafter\n") and "| what | ours |" in text
    again = subprocess.run([sys.executable, "-m", "bench", "--from-json", str(tmp_path / "b.json"), "--markdown",
                            str(tmp_path / "t.md")], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert again.returncode == 0, again.stderr
    assert (tmp_path / "t.md").read_text() in text  # the same table, rendered from the saved rows


def test_the_gpt_rows_are_the_whole_decision_the_model_alone_and_the_check_with_the_hf_version_named(monkeypatch):
    import os

    monkeypatch.syspath_prepend(str(ROOT))
    for name in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID"):  # bench.common sets them: undone after the test
        monkeypatch.setenv(name, os.environ.get(name, ""))
    from bench.__main__ import gpt_rows

    def figure(p50: float, p99: float, n: int = 10) -> dict:
        return {"n": n, "p50": p50, "p99": p99, "mean": p50}

    figures = {"gpt": figure(0.5, 0.9), "gpt (thread cpu time)": figure(0.5, 0.9),
               "gpt model alone": figure(0.4, 0.6), "gpt model alone (thread cpu time)": figure(0.4, 0.6),
               "assessment alone": figure(0.1, 0.2), "hf": figure(4.0, 5.0), "hf model alone": figure(3.9, 4.8),
               "gpt:check=imagined, per decision": figure(1.0, 900.0),
               "gpt:check=imagined, per checked decision": figure(500.0, 950.0, 3),
               "about": {"transformers": "4.57.6", "inputs": "observation+rule_map"}}
    rows = gpt_rows(figures)
    assert [r.ours for r in rows] == [0.5, 0.9, 0.4, 0.6, 1.0, 900.0, 500.0, 950.0]
    assert [r.baseline for r in rows[:4]] == [4.0, 5.0, 3.9, 4.8]
    assert "transformers 4.57.6" in rows[0].note and [r.met for r in rows[:2]] == [True, True]
    assert all("check=imagined" in r.what for r in rows[4:]) and rows[6].note == "3 decisions"
    without_hf = gpt_rows({k: v for k, v in figures.items() if not k.startswith("hf")})
    assert without_hf[0].baseline is None and "not installed" in without_hf[0].note
