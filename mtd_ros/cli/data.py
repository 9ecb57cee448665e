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
from mtd_ros.data.shield import STOP_HORIZON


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
    from mtd_ros.data.counterfactual import (
        counterfactual_summary,
        format_counterfactual,
    )
    from mtd_ros.data.shield import format_shield, shield_summary

    for folder, data in zip(args.datasets, datasets):
        print(format_deviations(folder, deviation_outcomes(data)))
        if steps := deviating_steps(data):
            print(format_deviating(folder, steps))
        if data.counterfactual_steps().any():
            print(format_counterfactual(folder, counterfactual_summary(data)))
        if data.shield_steps().any():
            print(format_shield(folder, shield_summary(data)))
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
                           "teacher labels), what the counterfactual outcomes and the shield labels say (data with "
                           "them), how sure the teacher was (data with its action probabilities), what stopped states "
                           "were labelled, and the "
                           "arrival base rate of the steps")
    dv.add_argument("datasets", nargs="+", help="dataset folders")
    dv.set_defaults(func=cmd_deviations)
    i = ds_sub.add_parser("info", help="what a dataset holds (its manifest)")
    i.add_argument("dataset", help="dataset folder")
    i.add_argument("--json", action="store_true", help="print the whole manifest as JSON")
    i.set_defaults(func=cmd_info)


def cmd_record(args: argparse.Namespace) -> int:
    from mtd_ros.data.record import record
    from mtd_ros.policies.base import PolicySpec
    from mtd_ros.sim.simulation import Simulation

    config = scenario_from_args(args.scenario)
    sim = Simulation(config)
    for spec in (args.policy, args.teacher, args.counterfactual):
        if spec:
            PolicySpec.parse(spec).build(sim)  # a bad name or parameter fails before any worker starts
    if args.episodes < 1 or args.chunk < 1:
        raise ValueError("--episodes and --chunk must be at least 1")
    if not 0.0 <= args.beta <= 1.0 or (args.beta and not args.teacher):
        raise ValueError("--beta is the chance the teacher drives a step: 0..1, and it needs --teacher")
    if args.shield is not None and args.shield < 1:
        raise ValueError(f"--shield is the stop horizon in decision steps, at least 1, got {args.shield}")
    if args.shielded and args.shield is None:
        raise ValueError("--shielded gates the driver by the shield labels: give --shield too")
    run = {"policy": args.policy, "teacher": args.teacher, "beta": args.beta, "tasks": list(args.tasks),
           "counterfactual": args.counterfactual, "episodes": args.episodes, "seed": args.seed,
           **({"shield": args.shield, "shielded": args.shielded} if args.shield is not None else {}),
           "chunk": args.chunk, "scenario": config.to_dict(),
           "command": " ".join(["mtd", *sys.argv[1:]])}
    start = time.perf_counter()
    data = record(run, Path(args.output), args.workers, progress=not args.quiet)
    return print_written(data.manifest, args.output, time.perf_counter() - start)


def add_record_arguments(r: argparse.ArgumentParser) -> None:
    r.add_argument("--policy", required=True, help="the driving policy spec, name[:key=value,...]")
    r.add_argument("--teacher", help="a policy spec that labels every visited state (e.g. expert, oracle)")
    r.add_argument("--beta", type=float, default=0.0,
                   help="chance the teacher's action is executed instead of the driver's, per step (exploration "
                        "around the teacher: --policy random --teacher expert --beta 0.85)")
    r.add_argument("--counterfactual", metavar="POLICY",
                   help="also take each action at every state on a copy of the env, this policy driving on from "
                        "there, and record whether it arrives (action_outcomes: targets for --value-head; "
                        "~3 rollouts per step, so ~30x slower)")
    r.add_argument("--shield", type=int, nargs="?", const=STOP_HORIZON, metavar="HORIZON",
                   help="also label every state, on copies of the env, with whether speeding up to the end "
                        f"arrives and whether each action, then slowing down for HORIZON steps (default "
                        f"{STOP_HORIZON}), is not hit: targets for --shield-head, two to four short rollouts per step")
    r.add_argument("--shielded", action="store_true",
                   help="with --shield: execute the driver's action only where those outcomes keep a way out, "
                        "else the safe one (the clairvoyant shield as a veto: the driver still decides when to "
                        "go; data on the states a shielded driver visits)")
    r.add_argument("--tasks", nargs="+", choices=TASKS, default=list(TASKS))
    r.add_argument("--episodes", type=int, required=True, help="episodes per task")
    r.add_argument("--seed", type=int, required=True, help="first seed (keep clear of tuning and reported seeds)")
    r.add_argument("--chunk", type=int, default=50, help="episodes per task in one resumable chunk")
    r.add_argument("--workers", type=int, default=2, help="processes")
    r.add_argument("--scenario", nargs="*", metavar="KEY=VALUE", help="scenario overrides (ScenarioConfig)")
    r.add_argument("-o", "--output", required=True, help="dataset folder to write")
    r.add_argument("--quiet", action="store_true", help="no progress bar")


def cmd_relabel(args: argparse.Namespace) -> int:
    from mtd_ros.data.relabel import relabel

    start = time.perf_counter()
    data = Dataset.load(args.dataset)
    out = relabel(data, args.teacher, str(Path(args.dataset).resolve()), " ".join(["mtd", *sys.argv[1:]]))
    out.save(args.output)
    return print_written(out.manifest, args.output, time.perf_counter() - start)


def add_relabel_parser(ds_sub: argparse._SubParsersAction) -> None:
    r = ds_sub.add_parser("relabel", help="label every step of a dataset again with a teacher's action and action "
                          "probabilities (for train-gpt --soft-labels): a memoryless teacher needs no simulator, one "
                          "that reads it (sampled, oracle) labels each episode replayed from its seed",
                          formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    r.add_argument("dataset", help="dataset folder")
    r.add_argument("--teacher", default="expert", help="a memoryless policy spec with action probabilities "
                   "(expert; rule and rule_map give one-hot ones), or one that reads the simulator (sampled, oracle: "
                   "one-hot labels on the replayed episodes)")
    r.add_argument("-o", "--output", required=True, help="dataset folder to write")
    r.set_defaults(func=cmd_relabel)
