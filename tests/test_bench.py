"""The benchmarks run (speed is measured in bench/, never asserted here)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCRIPTS = ["codec.py", "roundtrip.py", "stack_overhead.py", "collect_throughput.py", "recorder_throughput.py",
           "startup.py", "fast_road.py", "dataset_build.py", "soak.py", "check_latency.py"]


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
