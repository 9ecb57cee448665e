"""``mtd train-gpt`` and ``mtd gpt params`` (hooked into ``mtd`` by ``mtd_ros.cli``; the shield's check moved to
``mtd research shield-check``)."""

from __future__ import annotations

import argparse
import json
import sys


def cmd_train_gpt(args: argparse.Namespace) -> int:
    from mtd_ros.gpt.train import from_arguments, train

    config = from_arguments(args)
    run = train(config, command="mtd " + " ".join(sys.argv[1:]), progress=not args.quiet)
    if "rank" in run:  # torchrun: a rank other than 0, which writes nothing
        return 0
    print(json.dumps({k: run[k] for k in ("steps", "wall_s", "steps_per_s", "parameters", "target_returns", "best")}))
    print(f"wrote {run['checkpoint']} (+ .safetensors), log.csv, run.json in {config.output}")
    return 0


def cmd_gpt_params(args: argparse.Namespace) -> int:
    from mtd_ros.gpt.model import GPT, PAPER_PARAMS, PRESETS, preset

    print(f"{'preset':<7} {'layers':>6} {'embed':>6} {'heads':>5} {'parameters':>12} {'paper':>12} {'ratio':>6}")
    for name, p in PRESETS.items():
        n = GPT(preset(name, layout=args.layout)).num_params()
        print(f"{name:<7} {p['n_layer']:>6} {p['n_embd']:>6} {p['n_head']:>5} {n:>12,} {PAPER_PARAMS[name]:>12,} "
              f"{n / PAPER_PARAMS[name]:>6.3f}")
    print("(every parameter counted, embeddings and head included; a GPT-2 block has 12 d^2 + 13 d; "
          "state = 10 vehicles x 11 normalised features)")
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    from mtd_ros.gpt.train import add_arguments

    tr = sub.add_parser("train-gpt", help="train MTD-GPT offline on datasets of episodes",
                        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    add_arguments(tr)
    tr.add_argument("--quiet", action="store_true", help="no progress bar")
    tr.set_defaults(func=cmd_train_gpt)

    gpt = sub.add_parser("gpt", help="MTD-GPT model tools")
    gsub = gpt.add_subparsers(dest="gpt_command", required=True)
    params = gsub.add_parser("params", help="print every preset's parameter count next to the paper's size")
    params.add_argument("--layout", default="step", choices=("step", "interleaved"))
    params.set_defaults(func=cmd_gpt_params)
