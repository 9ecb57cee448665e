"""Outcomes of several runs episode by episode: each one's shares, and for each pair where they differ.

    .venv/bin/python docs/research/scripts/outcome_pairs.py imagined=docs/results/sampled/tuning/imagined_f6_a1_500.json+docs/results/sampled/tuning/imagined_550.json \
        observed=docs/results/sampled/tuning/sampled_f5_observed_500.json+docs/results/sampled/tuning/sampled_f5_observed_550.json

Each argument is ``NAME=FILE[+FILE...]``: the ``mtd evaluate --json`` files that together hold one policy's
episodes (a run split over seed ranges, each file of one policy). ``mtd paired`` compares two policies by label
within one task; this joins the files of a run whatever their labels and counts over every task. Printed: each
run's success / crash / timeout %, then for each pair the episodes (task, seed) both hold, in how many their
outcomes differ, in how many only the first or only the second arrives, and how many of the first's failures the
second fails too. ``--seeds LO HI`` and ``--tasks`` keep only those episodes; ``--failures`` also lists each
run's failed episodes with the step they ended at.
"""

from __future__ import annotations

import argparse
import itertools
import json
from collections import Counter
from pathlib import Path


def episodes(files: str) -> dict[tuple[str, int], dict]:
    """(task, seed) -> episode (outcome, length, ...) over the ``+``-joined files, each of one policy's episodes."""
    joined: dict[tuple[str, int], dict] = {}
    for name in files.split("+"):
        runs = json.loads(Path(name).read_text())["episodes_detail"]
        if len(runs) != 1:
            raise SystemExit(f"{name}: holds {len(runs)} policies ({', '.join(runs)}); give a file of one")
        joined.update({(e["task"], int(e["seed"])): e for e in next(iter(runs.values()))})
    return joined


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="NAME=FILE[+FILE...]")
    parser.add_argument("--seeds", nargs=2, type=int, metavar=("LO", "HI"), help="only seeds LO..HI (inclusive)")
    parser.add_argument("--tasks", nargs="+", help="only these tasks")
    parser.add_argument("--failures", action="store_true", help="also list each run's failed episodes")
    args = parser.parse_args()
    runs: dict[str, dict[tuple[str, int], str]] = {}
    lengths: dict[str, dict[tuple[str, int], int]] = {}
    for run in args.runs:
        name, sep, files = run.partition("=")
        if not sep or not files:
            raise SystemExit(f"{run!r}: give NAME=FILE[+FILE...]")
        kept = {k: e for k, e in episodes(files).items()
                if (args.seeds is None or args.seeds[0] <= k[1] <= args.seeds[1])
                and (args.tasks is None or k[0] in args.tasks)}
        runs[name] = {k: e["outcome"] for k, e in kept.items()}
        lengths[name] = {k: int(e["length"]) for k, e in kept.items()}
    for name, outcome in runs.items():
        for task in sorted({t for t, _ in outcome}):
            c = Counter(o for (t, _), o in outcome.items() if t == task)
            n = sum(c.values())
            print(f"{name:12s} {task:9s} n {n:4d}  " + " / ".join(f"{100 * c[o] / n:.1f}"
                                                                   for o in ("arrived", "crashed", "timeout")))
            if args.failures:
                print("    failed (seed outcome@step): " + " ".join(
                    f"{seed} {o}@{lengths[name][t, seed]}" for (t, seed), o in sorted(outcome.items())
                    if t == task and o != "arrived"))
    for (a, ea), (b, eb) in itertools.combinations(runs.items(), 2):
        both = sorted(ea.keys() & eb.keys())
        differ = sum(ea[k] != eb[k] for k in both)
        only_a = sum(ea[k] == "arrived" != eb[k] for k in both)
        only_b = sum(eb[k] == "arrived" != ea[k] for k in both)
        fails = [k for k in both if ea[k] != "arrived"]
        print(f"{a} / {b}: {len(both)} episodes, outcomes differ in {differ}; only {a} arrives in {only_a}, only "
              f"{b} in {only_b}; of {a}'s {len(fails)} failures {b} fails {sum(eb[k] != 'arrived' for k in fails)}")


if __name__ == "__main__":
    main()
