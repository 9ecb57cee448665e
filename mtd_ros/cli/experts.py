"""``mtd train-expert`` and ``mtd collect-demos`` (hooked into ``mtd`` by ``mtd_ros.cli``; the curves plot is ``mtd plot curves``, ``mtd_ros.cli.plot``)."""

from __future__ import annotations

import argparse
import json
import sys

from mtd_ros.cli.common import HelpFormatter
from mtd_ros.core.tasks import TASKS

ALGOS = ("ppo-attention", "ppo", "dqn")  # mirrors mtd_ros.experts.model.ALGOS without importing torch


def _parse_overrides(items: list[str] | None) -> dict:
    from mtd_ros.core.params import parse_assignments

    return parse_assignments(items, "--hp")


def steps_count(text: str) -> int:
    """``20000``, ``200K``, ``10M``: env steps."""
    scale = {"K": 1_000, "M": 1_000_000}.get(text[-1:].upper(), 1)
    try:
        value = float(text[:-1] if scale > 1 else text) * scale
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a step count (e.g. 20000, 200K, 10M)") from None
    if value < 1 or value != int(value):
        raise argparse.ArgumentTypeError(f"{text!r}: steps must be a positive whole number")
    return int(value)


def cmd_train_twin_ppo(args: argparse.Namespace) -> int:
    """The plain PPO loop on the twin (``mtd_ros.experts.twin_ppo``): resumable, every core, CUDA when present."""
    import dataclasses

    from mtd_ros.cli.common import UsageError, scenario_from_args
    from mtd_ros.experts.twin_ppo import PPOConfig, train_twin_ppo

    if args.warm_start:
        raise UsageError("--warm-start clones a teacher for the SB3 trainer; with --trainer plain start from an "
                         "exported expert: --init EXPERT.json")
    overrides = _parse_overrides(args.hp)
    known = {f.name for f in dataclasses.fields(PPOConfig)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise UsageError(f"--hp {', '.join(unknown)}: not a setting of the twin PPO; settings: {', '.join(sorted(known))}")
    cfg = PPOConfig(task=args.task, steps=args.steps, envs=args.envs, seed=args.seed, algo=args.algo,
                    init=args.init, **overrides)
    if args.checkpoint_every:  # env steps, as for the SB3 trainer
        cfg = dataclasses.replace(cfg, checkpoint_every=max(1, args.checkpoint_every // (cfg.envs * cfg.rollout)))
    run = train_twin_ppo(cfg, args.output, scenario_from_args(args.scenario), command="mtd " + " ".join(sys.argv[1:]),
                         progress=not args.quiet, stop_after=args.stop_after)
    print(json.dumps({k: run[k] for k in ("task", "algo", "status", "env_steps_done", "episodes",
                                          "train_success_last100", "wall_s", "steps_per_s")}))
    print(f"wrote {args.output}/expert.json (+ .safetensors), checkpoint.pt, curve.csv, updates.csv, run.json")
    return 0


def cmd_train_expert(args: argparse.Namespace) -> int:
    from mtd_ros.cli.common import scenario_from_args
    from mtd_ros.experts.train import train

    trainer = args.trainer or ("plain" if args.backend == "twin" and args.algo != "dqn" else "sb3")
    if trainer == "plain":
        if args.backend != "twin":
            from mtd_ros.cli.common import UsageError

            raise UsageError("--trainer plain runs on the twin: add --backend twin")
        return cmd_train_twin_ppo(args)
    if args.stop_after:
        from mtd_ros.cli.common import UsageError

        raise UsageError("--stop-after is a setting of --trainer plain (the resumable twin PPO)")
    config = scenario_from_args(args.scenario)
    run = train(args.task, args.algo, args.steps, args.seed, args.output, n_envs=args.envs, config=config,
                overrides=_parse_overrides(args.hp), init=args.init, command="mtd " + " ".join(sys.argv[1:]),
                progress=not args.quiet, checkpoint_every=args.checkpoint_every, warm_start=args.warm_start,
                clone_epochs=args.clone_epochs, backend=args.backend)
    print(json.dumps({k: run[k] for k in ("task", "algo", "seed", "steps", "episodes", "train_success_last100",
                                          "wall_s", "steps_per_s")}))
    print(f"wrote {args.output}/expert.json (+ .safetensors), model.zip, curve.csv, run.json")
    return 0


def cmd_collect_demos(args: argparse.Namespace) -> int:
    from mtd_ros.cli.common import scenario_from_args
    from mtd_ros.experts.imitation import collect

    config = scenario_from_args(args.scenario)
    demos = collect(args.teacher, args.task, args.episodes, args.seed, config, progress=not args.quiet,
                    student=args.student, beta=args.beta)
    demos.meta["command"] = "mtd " + " ".join(sys.argv[1:])
    path = demos.save(args.output)
    print(json.dumps({k: demos.meta[k] for k in ("teacher", "task", "episodes", "steps", "success", "outcomes")}))
    print(f"wrote {path}")
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    tr = sub.add_parser("train-expert", help="train one single-task RL expert (Stable-Baselines3)",
                        formatter_class=HelpFormatter,
                        description="Train PPO-Attention (the paper's expert), PPO-MLP or DQN on one task; "
                                    "writes model.zip, expert.json/.safetensors, curve.csv and run.json to -o.")
    tr.add_argument("--task", required=True, choices=TASKS, help="the task to learn")
    tr.add_argument("--algo", default="ppo-attention", choices=ALGOS, help="learning algorithm")
    tr.add_argument("--steps", type=steps_count, default=20000, help="env steps: 20000, 200K, 10M (the paper: 20K)")
    tr.add_argument("--seed", type=int, default=0, help="seed of the learner and of the training episodes")
    tr.add_argument("-o", "--output", required=True, help="run directory to write")
    tr.add_argument("--envs", type=int, default=2, help="parallel env processes (rows of the batch with --backend twin)")
    tr.add_argument("--backend", choices=("highway", "twin"), default="highway",
                    help="learn on highway-env, or on the array twin (docs/twin.md); experts are scored on highway-env")
    tr.add_argument("--trainer", choices=("sb3", "plain"),
                    help="SB3's PPO / DQN, or the plain resumable PPO loop (twin only; its default there): running "
                         "the same command again resumes from the run folder's checkpoint, exactly")
    tr.add_argument("--stop-after", type=int, metavar="UPDATES",
                    help="with --trainer plain: stop after this many updates (a checkpoint is written); run the "
                         "command again to go on")
    tr.add_argument("--init", help="fine-tune from a run directory or an exported expert .json (its safetensors "
                    "weights; never model.zip, which SB3 unpickles; the optimiser starts afresh)")
    tr.add_argument("--hp", nargs="*", metavar="KEY=VALUE", help="SB3 hyperparameter overrides, e.g. gamma=0.99")
    tr.add_argument("--scenario", nargs="*", metavar="KEY=VALUE", help="scenario overrides (ScenarioConfig)")
    tr.add_argument("--checkpoint-every", type=int, default=0, metavar="STEPS",
                    help="also save model + export every STEPS env steps under -o/checkpoints/")
    tr.add_argument("--warm-start", nargs="+", metavar="DEMOS.npz",
                    help="behaviour-clone these demonstrations (mtd collect-demos) before PPO (not dqn)")
    tr.add_argument("--clone-epochs", type=int, default=30, help="behaviour-cloning epochs with --warm-start")
    tr.add_argument("--quiet", action="store_true", help="no progress bar")
    tr.set_defaults(func=cmd_train_expert)

    demos = sub.add_parser("collect-demos", help="play a teacher policy and keep its steps (for --warm-start)",
                           formatter_class=HelpFormatter,
                           description="Play a teacher (any policy spec: rule, oracle, expert, ...) on one task "
                                       "and write every step (observation, action, reward) to an .npz file.")
    demos.add_argument("--task", required=True, choices=TASKS, help="the task to play")
    demos.add_argument("--teacher", default="rule", help="policy spec name[:key=value,...]; policies: %(policies)s")
    demos.add_argument("--episodes", type=int, default=200, help="episodes to play")
    demos.add_argument("--seed", type=int, default=2000, help="first episode seed (keep clear of evaluation seeds)")
    demos.add_argument("--student", metavar="SPEC",
                       help="DAgger: this policy drives, the teacher labels every step (e.g. expert:left=RUN,tasks=left)")
    demos.add_argument("--beta", type=float, default=0.0, help="with --student: chance the teacher drives a step")
    demos.add_argument("-o", "--output", required=True, help=".npz file to write")
    demos.add_argument("--scenario", nargs="*", metavar="KEY=VALUE", help="scenario overrides (ScenarioConfig)")
    demos.add_argument("--quiet", action="store_true", help="no progress bar")
    demos.set_defaults(func=cmd_collect_demos)

