"""``mtd plot``: every figure of the project from the files the other commands write (PNG).

    mtd plot outcomes runs/baselines.json runs/gpt.json -o outcomes.png   # from `mtd evaluate --json`
    mtd plot curves runs/experts -o curves.png                            # experts' run.json + curve.csv
    mtd plot training runs/gpt/1.2M -o training.png                       # the GPT trainer's log.csv
    mtd plot sweep sparse.json default.json dense.json -o density.png     # one `mtd evaluate --json` per condition
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Callable


def read_summaries(paths: list[str], docs: list[dict] | None = None) -> dict[str, dict]:
    """Policy label -> per-task summary from ``mtd evaluate --json`` files (a repeated label gets its file's name);
    ``docs``: the files already read."""
    from mtd_ros.eval.evaluation import read_results

    summaries: dict[str, dict] = {}
    for path, doc in zip(map(Path, paths), docs or [read_results(p) for p in paths]):
        for label, tasks in doc["summary"].items():
            summaries[label if label not in summaries else f"{label} ({path.stem})"] = tasks
    return summaries


def _write(draw: Callable[[], Path]) -> int:
    """Draw, print what was written."""
    print(f"wrote {draw()}")
    return 0


def pick_summaries(summaries: dict[str, dict], policies: list[str] | None,
                   labels: list[str] | None) -> dict[str, dict]:
    """``summaries`` with only ``policies``, in their order (default: all, as read), shown as ``labels`` (one per
    policy kept; default: the policies' own labels)."""
    policies = policies or list(summaries)
    missing = [p for p in policies if p not in summaries]
    if missing:
        raise ValueError(f"--policies: no {', '.join(map(repr, missing))} in the files; they hold "
                         f"{', '.join(map(repr, summaries))}")
    if labels and len(labels) != len(policies):
        raise ValueError(f"--labels gives {len(labels)} labels for {len(policies)} policies: give one per policy")
    return {label: summaries[p] for p, label in zip(policies, labels or policies)}


def parse_reference(text: str | None) -> tuple[str, dict[str, float]] | None:
    """``LABEL=LEFT,STRAIGHT,RIGHT`` (success %, e.g. the paper's table) -> (label, success per task)."""
    from mtd_ros.core.tasks import TASKS

    if text is None:
        return None
    label, sep, values = text.rpartition("=")
    try:
        rates = [float(v) for v in values.split(",")]
    except ValueError:
        rates = []
    if not sep or not label or len(rates) != len(TASKS):
        raise ValueError(f"--reference {text!r}: give LABEL=LEFT,STRAIGHT,RIGHT, success % per task, "
                         f"e.g. \"paper's MTD-GPT=70,83,95\"")
    return label, dict(zip(TASKS, rates))


def cmd_outcomes(args: argparse.Namespace) -> int:
    from mtd_ros.views.plots import outcome_bars

    summaries = pick_summaries(read_summaries(args.results), args.policies, args.labels)
    try:
        return _write(lambda: outcome_bars(summaries, args.output, title=args.title,
                                           reference=parse_reference(args.reference)))
    except KeyError as exc:
        raise ValueError(f"every policy needs the same tasks; one lacks {exc}") from None


def read_conditions(paths: list[str], labels: list[str] | None, group: int = 1) -> list[tuple[str, dict]]:
    """One (label, summaries) per ``group`` consecutive files, in order (a condition's policies may come in
    several files); a condition's label defaults to where its scenario differs from the default one."""
    from dataclasses import asdict

    from mtd_ros.core.scenario import ScenarioConfig
    from mtd_ros.eval.evaluation import read_results

    if group < 1 or len(paths) % group:
        raise ValueError(f"--group {group}: {len(paths)} files do not split into groups of {group}")
    groups = [paths[i:i + group] for i in range(0, len(paths), group)]
    if labels and len(labels) != len(groups):
        raise ValueError(f"--labels gives {len(labels)} labels for {len(groups)} conditions: give one per condition")
    defaults = json.loads(json.dumps(asdict(ScenarioConfig())))
    conditions = []
    for i, files in enumerate(groups):
        docs = [read_results(f) for f in files]
        summaries = read_summaries(files, docs)
        scenario = docs[0].get("scenario") or {}
        overrides = {k: v for k, v in scenario.items() if defaults.get(k) != v}
        label = labels[i] if labels else (", ".join(f"{k}={v}" for k, v in overrides.items()) or "default")
        conditions.append((label, summaries))
    return conditions


def cmd_sweep(args: argparse.Namespace) -> int:
    from mtd_ros.views.plots import sweep_lines

    conditions = read_conditions(args.results, args.labels, args.group)
    try:
        return _write(lambda: sweep_lines(conditions, args.output, title=args.title, xlabel=args.xlabel))
    except KeyError as exc:
        raise ValueError(f"every condition needs the same policies and tasks; one lacks {exc}") from None


def cmd_curves(args: argparse.Namespace) -> int:
    from mtd_ros.experts.curves import plot_curves

    return _write(lambda: plot_curves(args.runs, args.output, window=args.window, key=args.metric,
                                      max_steps=args.max_steps, title=args.title))


def cmd_training(args: argparse.Namespace) -> int:
    from mtd_ros.views.training_curves import plot_training

    return _write(lambda: plot_training(args.runs, args.output, window=args.window, title=args.title))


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
    outcomes.add_argument("--policies", nargs="+", help="the policies to draw, in this order (default: all)")
    outcomes.add_argument("--labels", nargs="+", help="their names on the figure, one per policy drawn")
    outcomes.add_argument("--reference", help="a published success rate per task, drawn as a dashed line: "
                          "LABEL=LEFT,STRAIGHT,RIGHT")
    outcomes.set_defaults(func=cmd_outcomes)

    sweep = plots.add_parser("sweep", help="success per task as a condition varies (traffic density, driver "
                             "styles, target return): one line per policy, one `mtd evaluate --json` file per condition")
    sweep.add_argument("results", nargs="+", help="JSON files written by `mtd evaluate --json`, in x order")
    sweep.add_argument("-o", "--output", required=True, help="PNG to write")
    sweep.add_argument("--labels", nargs="+", help="one x label per condition (default: its scenario overrides)")
    sweep.add_argument("--group", type=int, default=1, help="files per condition (its policies in several files)")
    sweep.add_argument("--xlabel", default="")
    sweep.add_argument("--title", default="")
    sweep.set_defaults(func=cmd_sweep)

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
