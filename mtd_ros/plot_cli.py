"""``mtd plot``: every figure of the project from the files the other commands write (PNG).

    mtd plot outcomes runs/baselines.json runs/gpt.json -o outcomes.png   # from `mtd evaluate --json`
    mtd plot curves runs/experts -o curves.png                            # experts' run.json + curve.csv
    mtd plot training runs/gpt/1.2M -o training.png                       # the GPT trainer's log.csv
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Callable


def read_summaries(paths: list[str]) -> dict[str, dict]:
    """Policy label -> per-task summary from ``mtd evaluate --json`` files (a repeated label gets its file's name)."""
    summaries: dict[str, dict] = {}
    for path in map(Path, paths):
        try:
            doc = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise ValueError(f"{path}: cannot read it as JSON ({exc})") from None
        summary = doc.get("summary") if isinstance(doc, dict) else None
        if not isinstance(summary, dict) or not summary:
            raise ValueError(f"{path}: no 'summary' of policies; write the file with `mtd evaluate --json FILE`")
        for label, tasks in summary.items():
            summaries[label if label not in summaries else f"{label} ({path.stem})"] = tasks
    return summaries


def _write(command: str, draw: Callable[[], Path], errors: tuple[type[Exception], ...] = (ValueError,)) -> int:
    """Draw, print what was written; a user's mistake is one line saying what to do, exit 2."""
    try:
        path = draw()
    except errors as exc:
        print(f"mtd plot {command}: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0


def cmd_outcomes(args: argparse.Namespace) -> int:
    from mtd_ros.plots import outcome_bars

    return _write("outcomes", lambda: outcome_bars(read_summaries(args.results), args.output, title=args.title),
                  (ValueError, KeyError))


def cmd_curves(args: argparse.Namespace) -> int:
    from mtd_ros.experts.curves import plot_curves

    return _write("curves", lambda: plot_curves(args.runs, args.output, window=args.window, key=args.metric,
                                                max_steps=args.max_steps, title=args.title))


def cmd_training(args: argparse.Namespace) -> int:
    from mtd_ros.training_curves import plot_training

    return _write("training", lambda: plot_training(args.runs, args.output, window=args.window, title=args.title),
                  (ValueError, OSError))


def plot_subparsers(sub: argparse._SubParsersAction) -> argparse._SubParsersAction:
    """The ``plot`` command's own subcommands (made on first use), for any module that adds a figure."""
    plot = sub.choices.get("plot")
    if plot is None:
        plot = sub.add_parser("plot", help="draw figures (PNG) from evaluation results and training logs",
                              description=__doc__.split("\n\n")[0])
    for action in plot._actions:
        if isinstance(action, argparse._SubParsersAction):
            return action
    return plot.add_subparsers(dest="plot_command", required=True)


def add_parser(sub: argparse._SubParsersAction) -> None:
    plots = plot_subparsers(sub)
    outcomes = plots.add_parser("outcomes", help="success / crash / timeout bars per task and policy "
                                "(paper Fig. Performance_Compare), from `mtd evaluate --json` files")
    outcomes.add_argument("results", nargs="+", help="JSON files written by `mtd evaluate --json`")
    outcomes.add_argument("-o", "--output", required=True, help="PNG to write")
    outcomes.add_argument("--title", default="")
    outcomes.set_defaults(func=cmd_outcomes)

    curves = plots.add_parser(
        "curves", help="experts' training curves: mean return vs env steps, one panel per task (paper Fig. RL_compare)")
    curves.add_argument("runs", nargs="+", help="run directories (run.json + curve.csv), or folders to search")
    curves.add_argument("-o", "--output", required=True, help="PNG to write")
    curves.add_argument("--window", type=int, default=50, help="episodes in the moving average")
    curves.add_argument("--metric", choices=("return", "success"), default="return")
    curves.add_argument("--max-steps", type=int, help="cut every curve at this many env steps (a common budget)")
    curves.add_argument("--title", default="")
    curves.set_defaults(func=cmd_curves)

    training = plots.add_parser("training", help="GPT training: loss, action error and success per task vs step, "
                                "from each run's log.csv")
    training.add_argument("runs", nargs="+", help="GPT run directories (holding log.csv), log.csv files, or folders")
    training.add_argument("-o", "--output", required=True, help="PNG to write")
    training.add_argument("--window", type=int, default=20, help="log rows in the moving average of loss and error")
    training.add_argument("--title", default="")
    training.set_defaults(func=cmd_training)
