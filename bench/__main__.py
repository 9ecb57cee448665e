"""python -m bench: every benchmark of the stack, one table of figures and ratios against their baselines.

    .venv/bin/python -m bench                      # all of them, a few minutes on 2 idle cores
    .venv/bin/python -m bench --quick              # each at its smallest (a smoke test)
    .venv/bin/python -m bench --only codec roundtrip
    .venv/bin/python -m bench --json docs/results/bench.json --docs docs/BENCHMARKS.md

Each benchmark runs as its own process (``bench/<script>.py --json``; each also
runs alone, ``--help``), one after the other, so that none measures beside
another; the table gets one row per figure with the 1-minute load average taken
when it was measured. ``--docs FILE`` writes the table into FILE between the
markers ``<!-- bench:table -->`` and ``<!-- /bench:table -->``. The GPT row comes
from ``bench/gpt_latency.py`` (HF's side when transformers, the ``bench`` extra, is installed).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench.common import ROOT, Row, load

BENCHES: dict[str, tuple[str, list[str]]] = {
    "codec": ("codec.py", []),
    "roundtrip": ("roundtrip.py", []),
    "lockstep": ("stack_overhead.py", ["--policy", "random:seed=1"]),
    "pairs": ("collect_throughput.py", ["--policy", "random:seed=1"]),
    "recorder": ("recorder_throughput.py", ["--max", "--confirm", "60"]),
    "startup": ("startup.py", []),
    "gpt": ("gpt_latency.py", ["--episodes", "3"]),
    "check": ("check_latency.py", ["--episodes", "3"]),
    "live": ("live_overhead.py", ["--repeats", "3"]),
}
GPT_P99_MS, GPT_RATIO, CHECK_MS = 1.0, 0.25, 1000.0
START, END = "<!-- bench:table -->", "<!-- /bench:table -->"


def run_bench(name: str, quick: bool, work: Path) -> list[Row]:
    script, extra = BENCHES[name]
    out = work / f"{name}.json"
    args = [*extra, "--json", str(out)]
    if quick:
        args = ["--episodes", "1"] + args[2:] if name == "gpt" else [*args, "--quick"]
    print(f"== {name}: bench/{script} {' '.join(args[:-2])}", flush=True)
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, str(ROOT / "bench" / script), *args], cwd=ROOT)
    print(f"== {name}: {time.perf_counter() - t0:.0f} s, exit {proc.returncode}", flush=True)
    if proc.returncode or not out.exists():
        return [Row(f"{name}: did not finish (exit {proc.returncode})", float("nan"), None, "", None, "-", False)]
    doc = json.loads(out.read_text())
    return gpt_rows(doc) if name == "gpt" else [Row(**r) for r in doc["rows"]]


def gpt_rows(figures: dict) -> list[Row]:
    """The [gpt] figures as rows: the shipped ``gpt`` policy's whole decision and its model alone, each against HF's
    DecisionTransformerModel (the ``transformers`` version named), and its check's cost."""
    about = figures.get("about", {})
    version = about.get("transformers")
    hf_name = f"HF DecisionTransformerModel (transformers {version})" if version else "HF"
    rows = []
    for side, ref, what in (("gpt", "hf", "whole decision (state with the assessment, model, cache)"),
                            ("gpt model alone", "hf model alone", "model alone (the state given)")):
        if side not in figures:  # a --alone run has the whole decision only
            continue
        ours, hf = figures[side], figures.get(ref)
        cpu = figures[f"{side} (thread cpu time)"]
        ratio = ours["p50"] / hf["p50"] if hf else None
        note = (f"baseline: {hf_name}, same size, same state; thread CPU time p50 / p99 "
                f"{cpu['p50']:.2f} / {cpu['p99']:.2f} ms" if hf else "transformers not installed: no HF side")
        if side == "gpt" and "assessment alone" in figures:
            note += (f"; the assessment alone p50 / p99 {figures['assessment alone']['p50']:.3f} / "
                     f"{figures['assessment alone']['p99']:.3f} ms; inputs {about.get('inputs', '?')}")
        rows += [Row(f"gpt act, {what}, p50 (batch 1, 1 thread)", ours["p50"], hf["p50"] if hf else None, "ms",
                     ratio, f"≤ {GPT_RATIO:g}x HF (≥ 4x faster)", None if ratio is None else ratio <= GPT_RATIO,
                     note=note),
                 Row(f"gpt act, {what}, p99", ours["p99"], hf["p99"] if hf else None, "ms",
                     ours["p99"] / hf["p99"] if hf else None, f"≤ {GPT_P99_MS:g} ms", ours["p99"] <= GPT_P99_MS)]
    whole = figures["gpt"]
    for key, label in (("gpt:check=imagined, per decision", "per decision"),
                       ("gpt:check=imagined, per checked decision", "per checked decision")):
        if key in figures:
            check = figures[key]
            for q in ("p50", "p99"):
                rows.append(Row(f"gpt:check=imagined {q}, {label} (against gpt without it)", check[q], whole[q],
                                "ms", check[q] / whole[q], f"≤ {CHECK_MS:g} ms (the decision period)",
                                check[q] <= CHECK_MS, note=f"{check['n']} decisions"))
    return rows


def cell(value: float | None) -> str:
    if value is None:
        return "-"
    if value != value:
        return "n/a"
    return f"{value:,.0f}" if abs(value) >= 1000 else f"{value:.3g}"


def markdown(rows: list[Row], header: str) -> str:
    lines = [header, "", "| what | ours | baseline beside it | ratio | goal | met | load (1 min) |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        met = "-" if r.met is None else "**yes**" if r.met else "**no**"
        lines.append(f"| {r.what} | {cell(r.ours)} {r.unit} | {cell(r.baseline)} {r.unit if r.baseline else ''} | "
                     f"{cell(r.ratio)} | {r.goal} | {met} | {r.load} |")
    notes = [f"- {r.what}: {r.note}" for r in rows if r.note]
    return "\n".join(lines + ([""] + notes if notes else [])) + "\n"


def machine() -> str:
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True)
    return (f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python "
            f"{platform.python_version()}, commit {commit.stdout.strip() or '?'}, "
            f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench", description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="each benchmark at its smallest (a smoke test)")
    parser.add_argument("--only", nargs="+", choices=list(BENCHES), help="these benchmarks only")
    parser.add_argument("--json", help="write the rows to this file")
    parser.add_argument("--markdown", help="write the table as markdown to this file")
    parser.add_argument("--docs", help="write the table into this markdown file, between its bench:table markers")
    parser.add_argument("--from-json", metavar="PATH", help="run nothing: the table of the rows a --json run wrote")
    args = parser.parse_args(argv)
    names = args.only or list(BENCHES)
    if args.from_json:
        saved = json.loads(Path(args.from_json).read_text())
        rows, header = [Row(**r) for r in saved["rows"]], saved["header"]
    else:
        start_load = load()
        with tempfile.TemporaryDirectory(prefix="mtd_bench_") as tmp:
            rows = [row for name in names for row in run_bench(name, args.quick, Path(tmp))]
        header = (f"`python -m bench{' --quick' if args.quick else ''}"
                  f"{' --only ' + ' '.join(names) if args.only else ''}` on {machine()}; "
                  f"load at the start {start_load}")
    table = markdown(rows, header)
    print("\n" + table)
    if args.json and not args.from_json:
        Path(args.json).write_text(json.dumps({"header": header, "rows": [r.__dict__ for r in rows]}, indent=1) + "\n")
    if args.markdown:
        Path(args.markdown).write_text(table)
    if args.docs:
        text = Path(args.docs).read_text()
        if START not in text or END not in text:
            print(f"{args.docs} has no {START} ... {END} markers", file=sys.stderr)
            return 1
        before, rest = text.split(START, 1)
        Path(args.docs).write_text(before + START + "\n" + table + END + rest.split(END, 1)[1])
    return 0 if all(r.ours == r.ours for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
