"""``mtd evaluate`` and ``mtd paired``: run policies in-process, compare two on the same seeds."""

from __future__ import annotations

import argparse
import sys

from mtd_ros.cli.common import HelpFormatter, scenario_from_args, write_json
from mtd_ros.core.engines import add_engine_arguments
from mtd_ros.core.tasks import TASKS

BACKENDS = ("highway", "twin")
"""as ``mtd_ros.eval.twin_eval.BACKENDS`` (not imported here: the parser is built without the evaluator)"""


def cmd_evaluate(args: argparse.Namespace) -> int:
    from mtd_ros.eval.evaluation import (
        evaluate,
        format_table,
        results_to_json,
        summarise,
    )
    from mtd_ros.policies.base import PolicySpec

    config = scenario_from_args(args.scenario)
    specs = [PolicySpec.parse(text) for text in args.policy]
    if args.backend == "twin":
        from mtd_ros.eval.twin_eval import check_twin_policy

        for spec in specs:  # before any policy runs
            check_twin_policy(spec)
    summaries, episodes = {}, {}
    for spec in specs:
        results = evaluate(spec, args.tasks, args.episodes, args.seed, config, args.workers, progress=not args.quiet,
                           backend=args.backend, batch=args.batch, engine=args.engine, address=args.address)
        summaries[spec.label] = summarise(results)
        episodes[spec.label] = results_to_json(results)
    ceiling = next((label for label in summaries if label.startswith("oracle")), None)
    print(format_table(summaries, ceiling=ceiling))
    if args.json:
        doc = {
            "command": " ".join(sys.argv),
            "tasks": args.tasks,
            "episodes": args.episodes,
            "seed": args.seed,
            "backend": args.backend,
            "scenario": config.to_dict(),
            "summary": summaries,
            "episodes_detail": episodes,
        }
        write_json(args.json, doc)
    if args.plot:
        from mtd_ros.views.plots import outcome_bars

        on = " on the twin" if args.backend == "twin" else ""
        title = f"{args.episodes} episodes per task, seeds from {args.seed}{on}"
        print(f"wrote {outcome_bars(summaries, args.plot, title=title)}")
    return 0


def cmd_paired(args: argparse.Namespace) -> int:
    from mtd_ros.eval.paired import compare, format_paired, load_episodes, pick_policies

    episodes = load_episodes(args.results)
    label_a, label_b = pick_policies(episodes, args.policies)
    rows = compare(episodes[label_a], episodes[label_b])
    print(format_paired(label_a, label_b, rows))
    if args.json:
        doc = {"command": " ".join(sys.argv), "results": args.results, "a": label_a, "b": label_b,
               "tasks": [row.to_dict() for row in rows]}
        write_json(args.json, doc)
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    ev = sub.add_parser("evaluate", help="run policies in-process and print per-task outcome rates",
                        formatter_class=HelpFormatter)
    ev.add_argument("--policy", nargs="+", default=["rule"],
                    help="policy specs 'name[:key=value,...]', e.g. constant:action=2; policies: %(policies)s")
    ev.add_argument("--tasks", nargs="+", default=list(TASKS), choices=TASKS, help="tasks to run")
    ev.add_argument("--episodes", type=int, default=20, help="episodes per task")
    ev.add_argument("--seed", type=int, default=0, help="first episode seed; episode i uses seed+i")
    ev.add_argument("--workers", type=int, default=1, help="processes to run episodes in (highway backend)")
    add_engine_arguments(ev)
    ev.add_argument("--backend", choices=BACKENDS, default="highway",
                    help="highway: highway-env, the reported tables; twin: the array twin (mtd_ros.twin), --batch "
                    "episodes at once in one process (its own traffic: other episodes than highway's of the same seeds)")
    ev.add_argument("--batch", type=int, help="twin: episodes played at once (default: min(64, episodes in the plan))")
    ev.add_argument("--scenario", nargs="*", metavar="KEY=VALUE",
                    help="scenario overrides, e.g. spawn_probability=0.3 (fields of mtd_ros.sim.env.ScenarioConfig)")
    ev.add_argument("--json", help="write the summary and every episode to this JSON file")
    ev.add_argument("--plot", help="write a PNG bar chart of the outcomes")
    ev.add_argument("--quiet", action="store_true", help="no progress bar")
    ev.set_defaults(func=cmd_evaluate)

    pa = sub.add_parser("paired", help="two policies on the same seeds: the paired success difference, its 95 %% "
                        "interval and McNemar's exact test, per task", formatter_class=HelpFormatter)
    pa.add_argument("results", nargs="+", help="`mtd evaluate --json` files that hold the two policies' episodes")
    pa.add_argument("--policies", nargs=2, metavar=("A", "B"),
                    help="the two policy labels, as the files name them (needed where they hold more than two)")
    pa.add_argument("--json", help="write the comparison to this JSON file")
    pa.set_defaults(func=cmd_paired)
