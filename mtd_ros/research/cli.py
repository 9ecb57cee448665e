"""``mtd research ...``: the commands of the experiments (hooked into ``mtd`` by the ``mtd_ros.commands`` entry point).

Each experiment adds its subcommands with one ``add_*`` function listed in ``SUBCOMMANDS``; errors are the core
``mtd``'s (one line, exit 2). The commands as they ran before the experiments moved here are in each module's
docstring and in docs/research/.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any, Callable

FORMATTER = argparse.ArgumentDefaultsHelpFormatter


def _command() -> str:
    return " ".join(["mtd", *sys.argv[1:]])


def _wrote(output: str, data: Any, seconds: float) -> int:
    c = data.counts()
    print(f"wrote {output} in {seconds:.1f} s: {c['episodes']} episodes, {c['steps']} steps "
          f"(mtd dataset info {output})")
    return 0


# ---- recording: counterfactual outcomes, shield labels ----------------------


def cmd_record(args: argparse.Namespace) -> int:
    from mtd_ros.core.params import parse_assignments
    from mtd_ros.core.scenario import ScenarioConfig
    from mtd_ros.data.record import record, run_from_arguments
    from mtd_ros.research.counterfactual import counterfactual_labels
    from mtd_ros.research.shield import shield_labels

    if args.shielded and args.shield is None:
        raise ValueError("--shielded gates the driver by the shield labels: give --shield too")
    if args.shield is not None and args.shield < 1:
        raise ValueError(f"--shield is the stop horizon in decision steps, at least 1, got {args.shield}")
    if args.counterfactual is None and args.shield is None:
        raise ValueError("give --counterfactual POLICY and/or --shield (else: mtd dataset record)")
    scenario = ScenarioConfig().replace(**parse_assignments(args.scenario, "--scenario"))
    run = run_from_arguments(args, scenario, _command(), check=(args.counterfactual,))
    run["labels"] = ([counterfactual_labels(args.counterfactual)] if args.counterfactual else []) + (
        [shield_labels(args.shield, args.shielded)] if args.shield is not None else [])
    start = time.perf_counter()
    data = record(run, Path(args.output), args.workers, progress=not args.quiet, engine=args.engine,
                  address=args.address)
    return _wrote(args.output, data, time.perf_counter() - start)


def add_record(rsub: argparse._SubParsersAction) -> None:
    from mtd_ros.data.record import add_record_arguments
    from mtd_ros.research.shield import STOP_HORIZON

    r = rsub.add_parser("record", formatter_class=FORMATTER,
                        help="mtd dataset record, every state also labelled on copies of the env: counterfactual "
                        "outcomes (research.counterfactual), shield labels (research.shield)")
    add_record_arguments(r)
    r.add_argument("--counterfactual", metavar="POLICY",
                   help="also take each action at every state on a copy of the env, this policy driving on from "
                        "there, and record whether it arrives (action_outcomes: targets for train-counterfactual; "
                        "~3 rollouts per step, so ~30x slower)")
    r.add_argument("--shield", type=int, nargs="?", const=STOP_HORIZON, metavar="HORIZON",
                   help="also label every state, on copies of the env, with whether speeding up to the end "
                        f"arrives and whether each action, then slowing down for HORIZON steps (default "
                        f"{STOP_HORIZON}), is not hit: targets for train-shield, two to four short rollouts per step")
    r.add_argument("--shielded", action="store_true",
                   help="with --shield: execute the driver's action only where those outcomes keep a way out, "
                        "else the safe one (the clairvoyant shield as a veto: the driver still decides when to "
                        "go; data on the states a shielded driver visits)")
    r.set_defaults(func=cmd_record)


def cmd_labels(args: argparse.Namespace) -> int:
    from mtd_ros.data.dataset import Dataset
    from mtd_ros.research.counterfactual import counterfactual_summary, format_counterfactual
    from mtd_ros.research.shield import format_shield, shield_summary

    for folder in args.datasets:
        data = Dataset.load(folder)
        if not (data.counterfactual_steps().any() or data.shield_steps().any()):
            print(f"{folder}: no counterfactual outcomes and no shield labels")
        if data.counterfactual_steps().any():
            print(format_counterfactual(folder, counterfactual_summary(data)))
        if data.shield_steps().any():
            print(format_shield(folder, shield_summary(data)))
    return 0


def add_labels(rsub: argparse._SubParsersAction) -> None:
    r = rsub.add_parser("labels", help="what a dataset's counterfactual outcomes and shield labels say, per task "
                        "(the tables mtd dataset deviations printed)")
    r.add_argument("datasets", nargs="+", help="dataset folders")
    r.set_defaults(func=cmd_labels)


# ---- training: outcome head, counterfactual targets, shield head, soft labels


def _add_train(rsub: argparse._SubParsersAction, name: str, config: type, trainer: Callable[..., dict],
               help: str) -> None:
    from mtd_ros.gpt.config import add_arguments

    def run(args: argparse.Namespace) -> int:
        from mtd_ros.gpt.config import from_arguments

        c = from_arguments(args, config)
        result = trainer(c, command=_command(), progress=not args.quiet)
        print(json.dumps({k: result[k] for k in ("steps", "wall_s", "steps_per_s", "parameters", "target_returns",
                                                  "best")}))
        print(f"wrote {result['checkpoint']} (+ .safetensors), log.csv, run.json in {c.output}")
        return 0

    t = rsub.add_parser(name, help=help, formatter_class=FORMATTER)
    add_arguments(t, config)
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.set_defaults(func=run)


def add_train(rsub: argparse._SubParsersAction) -> None:
    from mtd_ros.research.counterfactual import CounterfactualConfig, train_counterfactual
    from mtd_ros.research.outcome_head import OutcomeHeadConfig, train_outcome_head
    from mtd_ros.research.shield import ShieldConfig, train_shield
    from mtd_ros.research.soft_labels import SoftLabelsConfig, train_soft_labels

    _add_train(rsub, "train-outcome-head", OutcomeHeadConfig, train_outcome_head,
               "mtd train-gpt with an outcome head (research.outcome_head; drive it with gpt_value)")
    _add_train(rsub, "train-counterfactual", CounterfactualConfig, train_counterfactual,
               "the outcome head taught by counterfactual outcomes (research.counterfactual)")
    _add_train(rsub, "train-shield", ShieldConfig, train_shield,
               "mtd train-gpt with a shield head on data with shield labels (research.shield; drive it with "
               "gpt_shield)")
    _add_train(rsub, "train-soft-labels", SoftLabelsConfig, train_soft_labels,
               "mtd train-gpt learning the teacher's action probabilities (research.soft_labels)")


# ---- the shield's calibration; shipping a model with its decode setting -----


def cmd_shield_check(args: argparse.Namespace) -> int:
    from mtd_ros.data.dataset import Dataset
    from mtd_ros.policies import make_policy
    from mtd_ros.research.shield_check import format_reliability, shield_predictions

    policy = make_policy("gpt_shield", checkpoint=args.checkpoint, threads=1)
    for folder in args.datasets:
        predicted, labels = shield_predictions(policy, Dataset.load(folder))
        print(format_reliability(folder, predicted, labels))
    return 0


def add_shield_check(rsub: argparse._SubParsersAction) -> None:
    check = rsub.add_parser("shield-check", help="how well a shield head's chances match the true labels of "
                            "recorded episodes (data it did not train on)")
    check.add_argument("checkpoint", help="a GPT checkpoint with a shield head (gpt.json or its run folder)")
    check.add_argument("datasets", nargs="+", help="dataset folders with shield labels (mtd research record --shield)")
    check.set_defaults(func=cmd_shield_check)


def cmd_ship(args: argparse.Namespace) -> int:
    from mtd_ros.research.outcome_head import ship_outcome_head
    from mtd_ros.research.shield import ship_shield

    if args.research_command == "ship-shield":
        path = ship_shield(args.source, Path(args.dest), args.threshold, args.evaluation)
    else:
        path = ship_outcome_head(args.source, Path(args.dest), args.margin, args.evaluation)
    print(f"wrote {path} (+ gpt.safetensors) and {path.with_name('PROVENANCE.md')}")
    return 0


def add_ship(rsub: argparse._SubParsersAction) -> None:
    for name, setting, help in (("ship-outcome-head", "--margin", "the decision margin (gpt_value:margin=)"),
                                ("ship-shield", "--threshold", "the shield threshold (gpt_shield:threshold=)")):
        s = rsub.add_parser(name, help=f"python -m mtd_ros.gpt.ship for a model with {name[5:]}: with {help}")
        s.add_argument("--source", required=True, help="trained checkpoint: run folder, .../best or a gpt.json")
        s.add_argument(setting, required=True, type=float, help=help)
        s.add_argument("--dest", required=True, help="where to ship it")
        s.add_argument("--evaluation", help="an `mtd evaluate --json` file with its rows")
        s.set_defaults(func=cmd_ship)


SUBCOMMANDS: list[Callable[[argparse._SubParsersAction], None]] = [add_record, add_labels, add_train,
                                                                    add_shield_check, add_ship]
"""Each experiment's ``add_*(rsub)``; an experiment with commands adds its function here."""


def add_parser(sub: argparse._SubParsersAction) -> None:
    group = sub.add_parser("research", help="the experiments that were tried and not shipped (mtd_ros.research, "
                           "docs/research/)")
    rsub = group.add_subparsers(dest="research_command", required=True)
    for add in SUBCOMMANDS:
        add(rsub)
