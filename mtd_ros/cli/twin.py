"""``mtd twin``: how closely the twin follows highway-env (docs/twin.md).

    mtd twin open-loop --states 200 --seed 7100               # exported states, same actions, spawns held out
    mtd twin compare highway.json twin.json                   # `mtd evaluate --json` of both backends, same policy
    mtd twin traffic --episodes 300 --seed 30000              # cars on the road / in view, junction arrivals
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path

from mtd_ros.cli.common import HelpFormatter, scenario_from_args, write_json
from mtd_ros.core.tasks import TASKS


def cmd_open_loop(args: argparse.Namespace) -> int:
    from mtd_ros.twin.fidelity import open_loop

    config = scenario_from_args(args.scenario)
    reports = [open_loop(task, args.states, args.seed, args.steps, config=config) for task in args.tasks]
    print(f"| task | states | positions <= 1 cm, speeds <= 0.01 m/s for {args.steps} steps | same outcome "
          "| largest position error | largest speed error |")
    print("|---|---|---|---|---|---|")
    for r in reports:
        print(f"| {r.task} | {r.states} | {r.matched} ({r.match_rate:.1%}) | {r.outcomes_matched} "
              f"({r.outcome_rate:.1%}) | {r.worst_position:.1e} m | {r.worst_speed:.1e} m/s |")
    if args.json:
        write_json(args.json, {"command": " ".join(sys.argv), "reports": [r.to_dict() for r in reports]})
    return 0 if all(r.match_rate >= 0.95 and r.outcome_rate >= 0.98 for r in reports) else 1


def cmd_compare(args: argparse.Namespace) -> int:
    from mtd_ros.twin.fidelity import compare_rates

    highway, twin = (json.loads(Path(p).read_text()) for p in (args.highway, args.twin))
    rows = compare_rates(highway, twin, args.alpha)
    if not rows:
        raise ValueError(f"{args.highway} and {args.twin} share no policy label and task")
    print("| policy | task | episodes (highway / twin) | highway-env success [95 % CI] / crash / timeout % "
          "| twin success [95 % CI] / crash / timeout % | smallest p | same at 95 % |")
    print("|---|---|---|---|---|---|---|")
    for (policy, task), group in itertools.groupby(rows, key=lambda r: (r["policy"], r["task"])):
        group = list(group)
        h, t = (" / ".join(f"{100 * r[side]:.1f}" + (" [{:.1f}, {:.1f}]".format(*(100 * x for x in r[f"{side}_ci95"]))
                                                         if r["outcome"] == "arrived" else "") for r in group)
                for side in ("highway", "twin"))
        p = min(r["p"] for r in group)
        same = all(r["same"] for r in group)
        print(f"| {policy} | {task} | {group[0]['n_highway']} / {group[0]['n_twin']} | {h} | {t} | {p:.2f} "
              f"| {'yes' if same else 'NO'} |")
    if args.json:
        write_json(args.json, {"command": " ".join(sys.argv), "rows": rows})
    return 0


def cmd_traffic(args: argparse.Namespace) -> int:
    from mtd_ros.twin.fidelity import traffic, two_mean_p

    config = scenario_from_args(args.scenario)
    docs = []
    print("| task | figure (per episode) | highway-env mean (sd) | twin mean (sd) | p |")
    print("|---|---|---|---|---|")
    for task in args.tasks:
        h = traffic("highway", task, args.episodes, args.seed, config)
        t = traffic("twin", task, args.episodes, args.seed, config)
        docs += [h, t]
        for key in ("cars_on_road", "cars_in_view", "junction_arrivals_per_minute"):
            print(f"| {task} | {key.replace('_', ' ')} | {h[key]['mean']:.2f} ({h[key]['sd']:.2f}) "
                  f"| {t[key]['mean']:.2f} ({t[key]['sd']:.2f}) | {two_mean_p(h[key], t[key]):.2f} |")
    if args.json:
        write_json(args.json, {"command": " ".join(sys.argv), "traffic": docs})
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    twin = sub.add_parser("twin", help="the twin against highway-env: open loop, closed loop, traffic",
                          description=__doc__, formatter_class=HelpFormatter)
    commands = twin.add_subparsers(dest="twin_command", required=True)
    ol = commands.add_parser("open-loop", help="exported highway-env states played on both (spawns held out)")
    ol.add_argument("--tasks", nargs="+", default=list(TASKS), choices=TASKS)
    ol.add_argument("--states", type=int, default=200, help="per task")
    ol.add_argument("--seed", type=int, default=7100, help="first highway-env episode seed")
    ol.add_argument("--steps", type=int, default=10, help="decision steps played from each state")
    ol.set_defaults(func=cmd_open_loop)
    cp = commands.add_parser("compare", help="outcome rates of two `mtd evaluate --json` files, two-proportion tests")
    cp.add_argument("highway", help="`mtd evaluate --json` file of the highway backend")
    cp.add_argument("twin", help="`mtd evaluate --backend twin --json` file, same policies and tasks")
    cp.add_argument("--alpha", type=float, default=0.05)
    cp.set_defaults(func=cmd_compare)
    tr = commands.add_parser("traffic", help="cars on the road / in view per step, junction arrivals per minute")
    tr.add_argument("--tasks", nargs="+", default=["left"], choices=TASKS,
                    help="the ego waits before the junction, so the task changes nothing but its route")
    tr.add_argument("--episodes", type=int, default=300, help="per task and backend")
    tr.add_argument("--seed", type=int, default=30000)
    tr.set_defaults(func=cmd_traffic)
    for parser in (ol, tr):
        parser.add_argument("--scenario", nargs="*", default=[], metavar="KEY=VALUE",
                            help="ScenarioConfig overrides")
    for parser in (ol, cp, tr):
        parser.add_argument("--json", help="write the figures here")
