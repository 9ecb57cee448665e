"""``TrainConfig``: the settings of one ``mtd train-gpt`` run, every field a flag (``add_arguments``)."""

from __future__ import annotations

import argparse
import typing
from dataclasses import MISSING, asdict, dataclass, field, fields
from typing import Any

from mtd_ros.core.tasks import TASKS
from mtd_ros.gpt.inputs import INPUTS, check_inputs
from mtd_ros.gpt.model import PRESETS

LABELS = ("executed", "teacher", "teacher-else-executed")
# cpu: 1.2M (step layout) ran 0.55 steps/s at batch 64, K = 30 on one thread of this 2-core machine under load
# (others' jobs: load average 9-11); 1,800 steps and 3 closed-loop evaluations fit an hour there.
SCHEDULES = {"cpu": 1800, "paper": 100 * 10_000}
TARGET_STATS = ("max", "p90", "p75", "p50", "mean")
RETIRED: dict[str, Any] = {"value_head": False, "value_weight": 1.0, "counterfactual_share": 0.0,
                           "value_targets": "both", "margin": 0.0, "shield_head": False, "threshold": 0.9,
                           "soft_labels": False}
"""Settings of experiments that moved to ``mtd_ros.research`` (their trainers' configs), at the values that
meant "off": a run saved with them so resumes as a plain one."""


def _f(default: Any, help: str, **extra: Any) -> Any:
    kw = {"default_factory": default} if callable(default) else {"default": default}
    return field(**kw, metadata={"help": help, **extra})


@dataclass
class TrainConfig:
    data: list[str] = _f(list, "dataset folder(s) made by `mtd dataset build` (several are concatenated)", nargs="+")
    output: str = _f("runs/gpt", "output folder", flags=("-o", "--output"))
    preset: str = _f("1.2M", "model size", choices=tuple(PRESETS))
    n_layer: int = _f(0, "layers instead of the preset's (0: the preset's)")
    n_embd: int = _f(0, "embedding size instead of the preset's, e.g. the paper's 256 (0: the preset's)")
    n_head: int = _f(0, "attention heads instead of the preset's (0: the preset's)")
    layout: str = _f("step", "token layout: step = one token <s_t, a_t-1, g_t> per step (paper), "
                     "interleaved = (g_t, s_t, a_t) tokens (Decision Transformer)", choices=("step", "interleaved"))
    task_input: bool = _f(True, "give the model the task (off: the ablation)")
    action_input: bool = _f(True, "give the model the previous action (off: the copycat ablation; step layout)")
    time_input: bool = _f(True, "give the model the episode timestep (off: the ablation; only the causal order "
                          "then tells positions, the state tells where the car is)")
    inputs: str = _f("observation", "what the model sees of a step: the normalised observation (the paper's state), "
                     "or that and rule_map's assessment of it (mtd_ros.gpt.inputs), optionally by a rule_map "
                     "with parameters: " + ", ".join(INPUTS) + ", observation+rule_map:K=V,...")
    context: int = _f(30, "K, steps per window")
    batch_size: int = _f(64, "windows per step")
    schedule: str = _f("cpu", "cpu: 1800 steps (1.2M in under an hour on 2 shared cores); paper: 100 x 10^4 steps",
                       choices=tuple(SCHEDULES))
    steps: int = _f(0, "training steps (0: the schedule's)")
    lr: float = _f(6e-4, "peak learning rate")
    min_lr: float = _f(6e-5, "learning rate at the end of the cosine decay")
    warmup_steps: int = _f(-1, "linear warmup steps (-1: 5 %% of the steps, at most 10^4)")
    weight_decay: float = _f(0.1, "AdamW weight decay of the weight matrices")
    grad_clip: float = _f(1.0, "gradient norm clip (0: none)")
    dropout: float = _f(0.1, "dropout")
    rtg_scale: float = _f(10.0, "the return-to-go is divided by this before the model sees it")
    max_timestep: int = _f(64, "timestep embedding size (episodes must be shorter)")
    rtg_input: bool = _f(True, "give the model the return-to-go (the Decision Transformer's conditioning)")
    labels: str = _f("executed", "targets: the executed actions, the teacher's labels (steps without one are "
                     "masked) or the teacher's label where there is one, else the executed action", choices=LABELS)
    success_only: bool = _f(False, "train on the arrived episodes only")
    tasks: list[str] = _f(lambda: list(TASKS), "train on these tasks' episodes only (one model per task: the "
                          "ablation); the checkpoint then refuses to drive the others", nargs="+", choices=TASKS)
    task_mix: str = _f("balanced", "balanced: a third of the windows per task; data: as the episodes come",
                       choices=("balanced", "data"))
    holdout: float = _f(0.05, "share of the episodes held out for the action error (chosen by seed)")
    target: str = _f("p90", "target return per task in the checkpoint: this statistic of the returns of the "
                     "data's arrived episodes of the task", choices=TARGET_STATS)
    log_every: int = _f(50, "steps between log.csv rows")
    eval_every: int = _f(600, "steps between closed-loop evaluations on tuning seeds (0: none)")
    eval_episodes: int = _f(10, "episodes per task of each closed-loop evaluation")
    eval_seed: int = _f(500, "first tuning seed of the closed-loop evaluations")
    snapshot_every: int = _f(0, "also keep the model every this many steps in OUT/steps/N/ (to choose the step on "
                             "tuning seeds afterwards; 0: none)")
    checkpoint_every: int = _f(200, "steps between writes of OUT/last/ (what --resume continues from)")
    seed: int = _f(0, "seed of the initialisation, the held-out split, the sampling and dropout")
    device: str = _f("auto", "auto (CUDA when present), cpu, cuda, cuda:N")
    threads: int = _f(0, "torch threads (0: OMP_NUM_THREADS if set, else the cores per local rank: all of them "
                    "without torchrun); on a machine other jobs load, 1 can be much faster "
                    "(measured here under load 10: 0.55 steps/s on 1 thread, 0.06 on 2)")
    resume: bool = _f(False, "continue the run in OUT from OUT/last/")
    init: str = _f("", "start from the weights of this GPT checkpoint instead of a random initialisation "
                   "(fine-tuning, e.g. the shipped model on your own bags); the model flags must describe it")

    def __post_init__(self) -> None:
        unknown = [t for t in self.tasks if t not in TASKS]
        if unknown or not self.tasks:
            raise ValueError(f"--tasks: give one or more of {', '.join(TASKS)}, got {' '.join(self.tasks) or 'none'}")
        check_inputs(self.inputs)

    def run_settings(self) -> dict[str, Any]:
        """The settings as ``run.json``, the checkpoints' ``train`` and a resume compare them."""
        return {k: v for k, v in asdict(self).items() if k != "resume"}

    @property
    def total_steps(self) -> int:
        return self.steps or SCHEDULES[self.schedule]

    @property
    def warmup(self) -> int:
        return self.warmup_steps if self.warmup_steps >= 0 else min(10_000, self.total_steps // 20)


def add_arguments(parser: argparse.ArgumentParser, cls: type = TrainConfig) -> None:
    """One flag per dataclass field, with its help and default."""
    hints = typing.get_type_hints(cls)
    for f in fields(cls):
        meta = dict(f.metadata)
        flags = meta.pop("flags", ("--" + f.name.replace("_", "-"),))
        default = f.default_factory() if f.default is MISSING else f.default
        kind = hints[f.name]
        kw: dict[str, Any] = {"dest": f.name, "default": default, "help": meta.pop("help") + " (default: %(default)s)"}
        if kind is bool:
            kw["action"] = argparse.BooleanOptionalAction
        elif typing.get_origin(kind) is list:
            kw.update(type=typing.get_args(kind)[0], required=not default)
        else:
            kw["type"] = kind
        parser.add_argument(*flags, **kw, **meta)


def from_arguments(args: argparse.Namespace, cls: type = TrainConfig) -> Any:
    return cls(**{f.name: getattr(args, f.name) for f in fields(cls)})


def defaults(cls: type = TrainConfig) -> dict[str, Any]:
    return {f.name: f.default_factory() if f.default is MISSING else f.default for f in fields(cls)}
