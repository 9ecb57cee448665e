"""The ``mtd`` command line: evaluate policies, inspect bags, train and plot."""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from mtd_ros.params import UsageError, parse_assignments
from mtd_ros.tasks import TASKS

if TYPE_CHECKING:
    from mtd_ros.env import ScenarioConfig


def plain(doc: str | None) -> str:
    """A docstring as ``--help`` shows it: reST ``literals`` without their backticks."""
    return re.sub(r"``([^`]+)``", r"\1", doc or "").strip()


def policy_names(deployable: bool = False) -> str:
    """The registry's policy names; ``deployable`` leaves out those that read the simulator (the oracle)."""
    from mtd_ros.policies import known_policies, needs_simulator

    return ", ".join(n for n in known_policies() if not (deployable and needs_simulator(n)))


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Defaults after each option's help, descriptions as written, and ``%(policies)s`` (``%(deployable)s``:
    those a node can host) replaced by the registered policy names, read only when help is shown (the
    registry imports torch)."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default is None or action.default is False or action.default == []:  # nothing worth showing
            return action.help
        return super()._get_help_string(action)

    def _expand_help(self, action: argparse.Action) -> str:
        for key, deployable in (("%(policies)s", False), ("%(deployable)s", True)):
            if action.help and key in action.help:
                action.help = action.help.replace(key, policy_names(deployable))
        return super()._expand_help(action)


class OneLineParser(argparse.ArgumentParser):
    """A usage error is one line saying what to fix (exit 2), not the usage block and then the error."""

    def error(self, message: str) -> None:
        self.exit(2, f"{self.prog}: {message} (see {self.prog} --help)\n")


def scenario_from_args(overrides: list[str] | None) -> "ScenarioConfig":
    """``--scenario key=value ...`` on top of the defaults; ``UsageError`` names the field and its type."""
    from mtd_ros.env import ScenarioConfig

    changes = parse_assignments(overrides, "--scenario")
    try:
        return ScenarioConfig().replace(**changes)
    except ValueError as exc:
        raise UsageError(f"--scenario: {exc}") from None


def write_json(path: str, doc: dict) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {path}")


def cmd_evaluate(args: argparse.Namespace) -> int:
    from mtd_ros.evaluation import PolicySpec, evaluate, format_table, results_to_json, summarise
    from mtd_ros.policies import PolicyError

    config = scenario_from_args(args.scenario)
    summaries, episodes = {}, {}
    for text in args.policy:
        try:
            spec = PolicySpec.parse(text)
            results = evaluate(spec, args.tasks, args.episodes, args.seed, config, args.workers, progress=not args.quiet)
        except (PolicyError, ValueError) as exc:
            print(f"mtd evaluate: {exc}", file=sys.stderr)
            return 2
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
            "scenario": config.to_dict(),
            "summary": summaries,
            "episodes_detail": episodes,
        }
        write_json(args.json, doc)
    if args.plot:
        from mtd_ros.plots import outcome_bars

        print(f"wrote {outcome_bars(summaries, args.plot, title=f'{args.episodes} episodes per task, seeds from {args.seed}')}")
    return 0


def cmd_paired(args: argparse.Namespace) -> int:
    from mtd_ros.paired import compare, format_paired, load_episodes, pick_policies

    try:
        episodes = load_episodes(args.results)
        label_a, label_b = pick_policies(episodes, args.policies)
        rows = compare(episodes[label_a], episodes[label_b])
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    print(format_paired(label_a, label_b, rows))
    if args.json:
        doc = {"command": " ".join(sys.argv), "results": args.results, "a": label_a, "b": label_b,
               "tasks": [row.to_dict() for row in rows]}
        write_json(args.json, doc)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="mtd", description=plain(__doc__), formatter_class=HelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)

    ev = sub.add_parser("evaluate", help="run policies in-process and print per-task outcome rates",
                        formatter_class=HelpFormatter)
    ev.add_argument("--policy", nargs="+", default=["rule"],
                    help="policy specs 'name[:key=value,...]', e.g. constant:action=2; policies: %(policies)s")
    ev.add_argument("--tasks", nargs="+", default=list(TASKS), choices=TASKS, help="tasks to run")
    ev.add_argument("--episodes", type=int, default=20, help="episodes per task")
    ev.add_argument("--seed", type=int, default=0, help="first episode seed; episode i uses seed+i")
    ev.add_argument("--workers", type=int, default=1, help="processes to run episodes in")
    ev.add_argument("--scenario", nargs="*", metavar="KEY=VALUE",
                    help="scenario overrides, e.g. spawn_probability=0.3 (fields of mtd_ros.env.ScenarioConfig)")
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

    for hook in _subcommand_hooks():
        hook(sub)
    return parser


def _subcommand_hooks() -> list:
    """Subcommands that live in their own modules register here.

    ``mtd swap`` is a ROS client, so it lives with the nodes (``mtd_ros_nodes.swap``);
    it imports rclpy only when it runs.
    """
    hooks = []
    for module in ("mtd_ros.bag_cli", "mtd_ros.data.cli", "mtd_ros.experts.cli", "mtd_ros.gpt.cli",
                   "mtd_ros.plot_cli", "mtd_ros.case_cli",
                   "mtd_ros_nodes.swap"):
        try:
            mod = __import__(module, fromlist=["add_parser"])
        except ModuleNotFoundError as exc:
            if exc.name and module.startswith(exc.name):
                continue
            raise
        hooks.append(mod.add_parser)
    return hooks


def main(argv: list[str] | None = None) -> int:
    """Usage and input errors exit 2 with one line saying what to fix, as argparse's own do."""
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except UsageError as exc:
        command = " ".join(filter(None, ("mtd", args.command, getattr(args, "bag_command", None))))
        print(f"{command}: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
