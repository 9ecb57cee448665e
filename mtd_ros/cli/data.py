"""``mtd dataset build`` and ``mtd dataset info``: bags -> an offline dataset, and what is in one (``record``,
``relabel``, ``deviations``: their own modules)."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from mtd_ros.cli.common import scenario_from_args
from mtd_ros.core.tasks import OUTCOMES, TASKS
from mtd_ros.data.build import MIXES, BuildOptions, build
from mtd_ros.data.dataset import Dataset, DatasetError, read_manifest
from mtd_ros.data.record import add_record_arguments


def cmd_build(args: argparse.Namespace) -> int:
    outcomes = ("arrived",) if args.success_only else tuple(args.outcomes)
    options = BuildOptions(mix=args.mix, outcomes=outcomes, policies=tuple(args.policy or ()),
                           tasks=tuple(args.tasks), allow_mixed_scenarios=args.allow_mixed_scenarios,
                           command=" ".join(["mtd", *sys.argv[1:]]))
    start = time.perf_counter()
    data = build(args.bags, options, progress=not args.quiet)
    if data.episodes == 0:
        raise DatasetError(f"no episode is left to build a dataset from ({json.dumps(data.manifest['read'])})")
    data.save(args.output)
    return print_written(data.manifest, args.output, time.perf_counter() - start)


def print_written(manifest: dict, output: str, seconds: float) -> int:
    """What a command wrote: the dataset's counts, where and how fast (exit status 0)."""
    print(format_manifest(manifest))
    print(f"wrote {output} in {seconds:.1f} s   (mtd dataset info {output})")
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    manifest = read_manifest(args.dataset)
    print(json.dumps(manifest, indent=2, sort_keys=True) if args.json else format_manifest(manifest))
    return 0


def cmd_deviations(args: argparse.Namespace) -> int:
    from mtd_ros.data.dataset import Dataset
    from mtd_ros.data.deviations import (
        arrival_base_rate,
        deviating_steps,
        deviation_outcomes,
        format_confidence,
        format_deviating,
        format_deviations,
        format_standstill,
        standstill_labels,
        teacher_confidence,
    )

    datasets = [Dataset.load(folder) for folder in args.datasets]
    for folder, data in zip(args.datasets, datasets):
        print(format_deviations(folder, deviation_outcomes(data)))
        if steps := deviating_steps(data):
            print(format_deviating(folder, steps))
        if data.teacher_prob_steps().any():
            print(format_confidence(folder, teacher_confidence(data)))
        print(format_standstill(folder, standstill_labels(data)))
    if len(datasets) > 1 and (steps := deviating_steps(Dataset.from_episodes(
            [e for d in datasets for e in d.iter_episodes()]))):
        print(format_deviating(f"all {len(datasets)} folders", steps))
    share, entropy = arrival_base_rate(datasets)
    print(f"all {sum(d.steps for d in datasets)} steps: {100 * share:.1f} % belong to an arrived episode; "
          f"predicting that share costs {entropy:.3f} nats (binary cross-entropy)")
    return 0


def format_manifest(m: dict) -> str:
    c = m["counts"]
    cf = f", {c['counterfactual_steps']} with counterfactual outcomes" if "counterfactual_steps" in c else ""
    cf += f", {c['teacher_prob_steps']} with the teacher's action probabilities" if "teacher_prob_steps" in c else ""
    cf += f", {c['shield_steps']} with shield labels" if "shield_steps" in c else ""
    lines = [f"{c['episodes']} episodes, {c['steps']} steps, {c['teacher_labelled_steps']} with a teacher label{cf}; "
             f"policies: {', '.join(f'{p} ({n})' for p, n in c['per_policy'].items()) or '-'}",
             f"{'task':<9} {'episodes':>8} {'steps':>6} {'success':>8}  " + " ".join(f"{o:>8}" for o in OUTCOMES[1:])
             + "  return mean [min, max]"]
    for task in TASKS:
        row = c["per_task"][task]
        if not row["episodes"]:
            continue
        r = row["return"]
        lines.append(f"{task:<9} {row['episodes']:>8} {row['steps']:>6} {100 * row['success_share']:7.1f}%  "
                     + " ".join(f"{row['outcomes'][o]:>8}" for o in OUTCOMES[1:])
                     + f"  {r['mean']:.2f} [{r['min']:.2f}, {r['max']:.2f}]")
    read = m.get("read")
    if read is None:  # recorded in-process (mtd dataset record): nothing was read from bags
        return "\n".join(lines)
    refused = {k: v for k, v in read["refused"].items() if v}
    lines.append(f"from {len(m['sources'])} bag(s): refused {sum(refused.values())} episode(s)"
                 + (f" ({', '.join(f'{k}: {v}' for k, v in refused.items())})" if refused else "")
                 + f", {read['invalid_messages']} invalid message(s)"
                 + (f", truncated files: {', '.join(read['truncated_files'])}" if read["truncated_files"] else "")
                 + f"; filtered out {read['filtered_out']}, dropped by the task mix {read['dropped_by_mix']}")
    return "\n".join(lines)


def add_parser(sub: argparse._SubParsersAction) -> None:
    ds = sub.add_parser("dataset", help="build an offline dataset from bags, or describe one")
    ds_sub = ds.add_subparsers(dest="dataset_command", required=True)
    b = ds_sub.add_parser("build", help="bags -> one multi-task dataset (data.safetensors + manifest.json)",
                          formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    b.add_argument("bags", nargs="+", help="bag folders or .mcap files written by mtd-record")
    b.add_argument("-o", "--output", required=True, help="dataset folder to write")
    b.add_argument("--mix", choices=MIXES, default="equal",
                   help="equal: one third per task (every task cut to the rarest one's count); all: every episode")
    b.add_argument("--success-only", action="store_true", help="keep only episodes that arrived")
    b.add_argument("--outcomes", nargs="+", choices=OUTCOMES, default=list(OUTCOMES), help="keep these outcomes")
    b.add_argument("--policy", nargs="+", help="keep only episodes driven by these policies (names)")
    b.add_argument("--tasks", nargs="+", choices=TASKS, default=list(TASKS))
    b.add_argument("--allow-mixed-scenarios", action="store_true",
                   help="build from bags recorded under different scenario configs")
    b.add_argument("--quiet", action="store_true", help="no progress bar")
    b.set_defaults(func=cmd_build)
    r = ds_sub.add_parser("record", help="record a dataset in-process, in resumable chunks (no ROS)",
                          formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    add_record_arguments(r)
    r.set_defaults(func=cmd_record)
    add_relabel_parser(ds_sub)
    dv = ds_sub.add_parser("deviations", help="how episodes that left the teacher's action ended (data with "
                           "teacher labels), how sure the teacher was (data with its action probabilities), what "
                           "stopped states were labelled, and the arrival base rate of the steps (the counterfactual "
                           "outcomes and shield labels: mtd research labels)")
    dv.add_argument("datasets", nargs="+", help="dataset folders")
    dv.set_defaults(func=cmd_deviations)
    i = ds_sub.add_parser("info", help="what a dataset holds (its manifest)")
    i.add_argument("dataset", help="dataset folder")
    i.add_argument("--json", action="store_true", help="print the whole manifest as JSON")
    i.set_defaults(func=cmd_info)


def cmd_record(args: argparse.Namespace) -> int:
    from mtd_ros.data.record import record, run_from_arguments

    run = run_from_arguments(args, scenario_from_args(args.scenario), " ".join(["mtd", *sys.argv[1:]]))
    start = time.perf_counter()
    data = record(run, Path(args.output), args.workers, progress=not args.quiet, engine=args.engine,
                  address=args.address)
    return print_written(data.manifest, args.output, time.perf_counter() - start)


def cmd_relabel(args: argparse.Namespace) -> int:
    from mtd_ros.data.relabel import relabel

    start = time.perf_counter()
    data = Dataset.load(args.dataset)
    out = relabel(data, args.teacher, str(Path(args.dataset).resolve()), " ".join(["mtd", *sys.argv[1:]]))
    out.save(args.output)
    return print_written(out.manifest, args.output, time.perf_counter() - start)


def add_relabel_parser(ds_sub: argparse._SubParsersAction) -> None:
    r = ds_sub.add_parser("relabel", help="label every step of a dataset again with a teacher's action and action "
                          "probabilities (what mtd research train-soft-labels learns): a memoryless teacher needs no "
                          "simulator, one "
                          "that reads it (sampled, oracle) labels each episode replayed from its seed",
                          formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    r.add_argument("dataset", help="dataset folder")
    r.add_argument("--teacher", default="expert", help="a memoryless policy spec with action probabilities "
                   "(expert; rule and rule_map give one-hot ones), or one that reads the simulator (sampled, oracle: "
                   "one-hot labels on the replayed episodes)")
    r.add_argument("-o", "--output", required=True, help="dataset folder to write")
    r.set_defaults(func=cmd_relabel)
