"""``mtd case``: one situation driven by several policies, drawn step by step (paper Fig. case_analysis).

    mtd case --task left --seed 6003 --policy expert rule oracle gpt -o runs/case
    mtd case --failures runs/gpt.json --task left --limit 3 --policy gpt oracle -o runs/gpt_failures

Writes OUTPUT/case.json (every step of every policy: speed, distance to the stop
line, action, inside the junction or not; the outcomes), OUTPUT/case.png (speed,
distance and action against the step) and OUTPUT/frames.png (top-down frames where
the policies first disagree, where each enters the junction, where each ends). The
episode is the one ``mtd evaluate`` drives for that task and seed. With --failures:
one sub-folder seed_SEED per episode the focus policy failed in the results file.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mtd_ros.core.tasks import TASKS


def _report(case) -> str:
    from mtd_ros.views.case import run_legend

    lines = [f"{case.task}, seed {case.seed}: " + ("policies agree on every step" if case.first_disagreement is None
                                                  else f"policies first disagree at step {case.first_disagreement}")]
    return "\n".join(lines + [f"  {run_legend(run)}" for run in case.runs])


def _drive_one(args: argparse.Namespace, config) -> int:
    from mtd_ros.views.case import drive_case, write_case

    case = drive_case(args.task, args.seed, args.policy, config)
    print(_report(case))
    for path in write_case(case, args.output, " ".join(sys.argv)):
        print(f"wrote {path}")
    return 0


def _drive_failures(args: argparse.Namespace) -> int:
    from mtd_ros.core.scenario import ScenarioConfig
    from mtd_ros.policies.base import PolicySpec
    from mtd_ros.views.case import (
        drive_case,
        failed_seeds,
        parse_policies,
        read_results,
        write_case,
    )

    if args.seed is not None or args.scenario:
        raise ValueError("--failures takes the seeds and the scenario from the results file: "
                         "leave out --seed and --scenario")
    limit = 3 if args.limit is None else args.limit
    if limit < 1:
        raise ValueError(f"--limit must be at least 1, got {limit}")
    results = read_results(args.failures)
    focus = PolicySpec.parse(args.focus or args.policy[0])
    failed = failed_seeds(results, focus.label, args.task, source=str(args.failures))
    policies = parse_policies(args.policy)
    if focus.label not in [p.label for p in policies]:
        policies.insert(0, focus)
    config = ScenarioConfig.from_dict(results.get("scenario") or {})
    if not failed:
        print(f"{focus.label} failed no {args.task} episode of {args.failures}: nothing to draw")
        return 0
    print(f"{focus.label} failed {len(failed)} {args.task} episodes of {args.failures}; drawing seeds "
          f"{', '.join(str(s) for s, _ in failed[:limit])} with {', '.join(p.label for p in policies)}")
    for seed, recorded in failed[:limit]:
        case = drive_case(args.task, seed, policies, config)
        print(_report(case))
        now = case.outcomes[focus.label]
        if now != recorded:
            print(f"  note: {focus.label} now ends {now}, {args.failures} says {recorded} "
                  "(another model, code or scenario than the file's?)")
        for path in write_case(case, Path(args.output) / f"seed_{seed}", " ".join(sys.argv)):
            print(f"wrote {path}")
    return 0


def cmd_case(args: argparse.Namespace) -> int:
    from mtd_ros.cli.common import scenario_from_args

    if args.failures:
        return _drive_failures(args)
    if args.seed is None:
        raise ValueError("give --seed SEED (the episode to drive), or --failures RESULTS.json")
    if args.focus or args.limit is not None:
        raise ValueError("--focus and --limit go with --failures")
    return _drive_one(args, scenario_from_args(args.scenario))


def add_parser(sub: argparse._SubParsersAction) -> None:
    from mtd_ros.cli.common import HelpFormatter, plain

    case = sub.add_parser("case", help="drive one situation with several policies and draw what each did, "
                                       "step by step (speed, distance, action, key frames)",
                          formatter_class=HelpFormatter, description=plain(__doc__))
    case.add_argument("--policy", nargs="+", required=True,
                      help="policy specs 'name[:key=value,...]' to drive; policies: %(policies)s")
    case.add_argument("--task", required=True, choices=TASKS, help="the task")
    case.add_argument("--seed", type=int, help="the episode's seed (as `mtd evaluate --seed`)")
    case.add_argument("--scenario", nargs="*", metavar="KEY=VALUE",
                      help="scenario overrides, e.g. spawn_probability=0.3 (fields of mtd_ros.sim.env.ScenarioConfig)")
    case.add_argument("--failures", metavar="RESULTS.json",
                      help="a `mtd evaluate --json` file: drive the episodes of --task the focus policy failed "
                           "(crashed or timed out), under the file's scenario")
    case.add_argument("--focus", metavar="POLICY",
                      help="with --failures: the policy (a label of the file) whose failures are drawn; "
                           "default: the first --policy; driven too if --policy lacks it")
    case.add_argument("--limit", type=int, help="with --failures: draw the first N failures by seed (default: 3)")
    case.add_argument("-o", "--output", required=True, help="folder to write into")
    case.set_defaults(func=cmd_case)
