"""``mtd train-gpt``: MTD-GPT learns all three tasks offline from datasets of whole episodes (paper Sec. IV-C).

    mtd train-gpt --data runs/data/experts --preset 1.2M -o runs/gpt

One ``TrainConfig`` is the command line (every field a flag) and ``run.json``. A
training step samples ``batch_size`` windows of ``context`` steps: a task (one third
each by default), an episode of it, a start anywhere in the episode; a window that
runs past the episode's end is padded on the right with ignored targets (with causal
attention no real step attends to a later padded one, so this is the same as left
padding with an attention mask, and needs no mask). Cross-entropy on the actions,
AdamW with linear warmup and cosine decay, gradient clipping.

OUT holds ``log.csv`` (step, loss, action_error on a held-out 5 % of the episodes
predicted as the policy does, lr, closed-loop success per task every
``--eval-every`` steps on tuning seeds), ``last/`` (everything to ``--resume``
exactly), ``best/`` (the best by tuning success, if evaluating), ``steps/N/`` (with
``--snapshot-every``), ``gpt.json`` +
``gpt.safetensors`` (the final model) and ``run.json``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import time
import typing
from dataclasses import MISSING, asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from mtd_ros.core.provenance import file_sha256, provenance
from mtd_ros.core.tasks import OUTCOMES, TASKS
from mtd_ros.data.dataset import NO_LABEL, Dataset
from mtd_ros.gpt import checkpoint
from mtd_ros.gpt.inputs import INPUTS, StateEncoder, check_inputs, state_dim
from mtd_ros.gpt.model import (
    GPT,
    IGNORE,
    N_ACTIONS,
    PRESETS,
    SHIELD_OUTPUTS,
    START,
    preset,
)

LABELS = ("executed", "teacher", "teacher-else-executed")
VALUE_TARGETS = ("outcome", "counterfactual", "both")
# cpu: 1.2M (step layout) ran 0.55 steps/s at batch 64, K = 30 on one thread of this 2-core machine under load
# (others' jobs: load average 9-11); 1,800 steps and 3 closed-loop evaluations fit an hour there.
SCHEDULES = {"cpu": 1800, "paper": 100 * 10_000}
TARGET_STATS = ("max", "p90", "p75", "p50", "mean")
LOG_COLUMNS = ["step", "loss", "action_error", "lr", "success_left", "success_straight", "success_right",
               "samples_per_s", "wall_s", "value_loss"]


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
    value_head: bool = _f(False, "also learn each action's chance of arriving from the outcomes of the executed "
                          "actions (needs --no-rtg-input: the return-to-go would tell the outcome)")
    value_weight: float = _f(1.0, "weight of the outcome head's loss against the action loss")
    counterfactual_share: float = _f(0.0, "share of each batch's windows drawn from the episodes that have "
                                     "counterfactual outcomes (0: as the task mix draws them)")
    value_targets: str = _f("both", "what the outcome head learns from: outcome = whether the episode of each "
                            "executed action arrived; counterfactual = each action's outcome where the data has "
                            "them (`mtd dataset record --counterfactual`), other steps masked; both = those where "
                            "there, the episode's outcome elsewhere", choices=VALUE_TARGETS)
    margin: float = _f(0.0, "the checkpoint's default decision margin with --value-head (gpt:margin=)")
    shield_head: bool = _f(False, "also learn the go chance and each action's stop chance from the data's shield "
                           "labels (`mtd dataset record --shield`); the checkpoint then decodes with the shield")
    threshold: float = _f(0.9, "the checkpoint's default shield threshold with --shield-head (gpt:threshold=)")
    labels: str = _f("executed", "targets: the executed actions, the teacher's labels (steps without one are "
                     "masked) or the teacher's label where there is one, else the executed action", choices=LABELS)
    soft_labels: bool = _f(False, "where the data has the teacher's action probabilities (`mtd dataset relabel`), "
                           "learn them (distillation) instead of its one label")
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
    threads: int = _f(0, "torch threads (0: all cores); on a machine other jobs load, 1 can be much faster "
                    "(measured here under load 10: 0.55 steps/s on 1 thread, 0.06 on 2)")
    resume: bool = _f(False, "continue the run in OUT from OUT/last/")
    init: str = _f("", "start from the weights of this GPT checkpoint instead of a random initialisation "
                   "(fine-tuning, e.g. the shipped model on your own bags); the model flags must describe it")

    def __post_init__(self) -> None:
        unknown = [t for t in self.tasks if t not in TASKS]
        if unknown or not self.tasks:
            raise ValueError(f"--tasks: give one or more of {', '.join(TASKS)}, got {' '.join(self.tasks) or 'none'}")
        if not 0.0 <= self.counterfactual_share <= 1.0:
            raise ValueError(f"--counterfactual-share is a share of the batch, 0..1, got {self.counterfactual_share}")
        check_inputs(self.inputs)
        if self.value_targets not in VALUE_TARGETS:
            raise ValueError(f"--value-targets must be one of {', '.join(VALUE_TARGETS)}, got {self.value_targets!r}")
        if not 0.0 < self.threshold <= 1.0:
            raise ValueError(f"--threshold is a probability, in (0, 1], got {self.threshold}")
        if self.value_head and self.rtg_input:
            raise ValueError("--value-head needs --no-rtg-input: the return-to-go of a training window tells the "
                             "outcome the head must predict")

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


# ---- the data, as windows --------------------------------------------------


def load_datasets(folders: list[str]) -> tuple[Dataset, list[dict[str, Any]]]:
    """The folders' episodes as one dataset, and what each folder was (path, manifest sha256)."""
    parts = [Dataset.load(f) for f in folders]
    sources = [{"path": str(Path(f).resolve()), "manifest_sha256": file_sha256(Path(f) / "manifest.json"),
                "data_sha256": d.manifest.get("data_sha256"), "episodes": d.episodes, "steps": d.steps}
               for f, d in zip(folders, parts)]
    if len(parts) == 1:
        return parts[0], sources
    return Dataset.from_episodes([e for d in parts for e in d.iter_episodes()]), sources


class Windows:
    """The dataset's steps as model inputs, and K-step windows sampled from its episodes."""

    def __init__(self, data: Dataset, config: TrainConfig, progress: bool = False) -> None:
        a = data.arrays
        self.vehicles = int(a["obs"].shape[1])
        self.rtg = a["rtg"].astype(np.float32)
        self.timesteps = a["timesteps"].astype(np.int64)
        self.start = a["episode_start"].astype(np.int64)
        self.length = a["episode_length"].astype(np.int64)
        self.task = a["episode_task"].astype(np.int64)
        step_task = np.repeat(self.task, self.length)
        self.states = StateEncoder(config.inputs).encode_steps(a["obs"], step_task, progress=progress)
        actions = a["actions"].astype(np.int64)
        self.actions = actions
        self.value_targets = value_targets(data, config.value_targets) if config.value_head else None
        self.shield_targets = shield_targets(data) if config.shield_head else None
        self.prev = np.concatenate([[START], actions[:-1]])
        self.prev[self.start] = START
        teacher = a["teacher"].astype(np.int64)
        if config.labels == "executed":
            self.targets = actions
        elif config.labels == "teacher":
            self.targets = np.where(teacher == NO_LABEL, IGNORE, teacher)
        else:
            self.targets = np.where(teacher == NO_LABEL, actions, teacher)
        if (self.targets == IGNORE).all():
            raise ValueError(f"--labels {config.labels}: the data has no teacher label at all")
        self.soft = None
        if config.soft_labels:
            if not data.teacher_prob_steps().any():
                raise ValueError("--soft-labels: the data has no teacher action probabilities (add them with "
                                 "`mtd dataset relabel DIR --teacher expert -o OUT`)")
            if config.labels == "executed":
                raise ValueError("--soft-labels learns the teacher's probabilities: use --labels teacher or "
                                 "teacher-else-executed")
            self.soft = a["teacher_probs"].astype(np.float32)
        self.step_task = step_task
        self.context = config.context
        keep = np.flatnonzero(np.isin(self.task, [TASKS.index(t) for t in config.tasks]))
        if not len(keep):
            raise ValueError(f"--tasks {' '.join(config.tasks)}: the data has no episode of these tasks")
        if config.success_only:
            keep = keep[a["episode_outcome"][keep] == OUTCOMES.index("arrived")]
            if not len(keep):
                raise ValueError("--success-only: the data has no arrived episode")
        rng = np.random.default_rng(config.seed)
        keep = rng.permutation(keep)
        n_hold = max(1, int(round(config.holdout * len(keep)))) if config.holdout > 0 and len(keep) > 1 else 0
        self.holdout_episodes = np.sort(keep[:n_hold])
        self.train_episodes = np.sort(keep[n_hold:])
        if config.task_mix == "balanced":
            self.pools = [p for p in (self.train_episodes[self.task[self.train_episodes] == k] for k in range(len(TASKS)))
                          if len(p)]
        else:
            self.pools = [self.train_episodes]
        self.counterfactual_share = config.counterfactual_share
        if self.counterfactual_share:
            per_episode = np.add.reduceat(data.counterfactual_steps(), self.start) if data.steps else np.zeros(0)
            self.counterfactual_episodes = self.train_episodes[per_episode[self.train_episodes] > 0]
            if not len(self.counterfactual_episodes):
                raise ValueError("--counterfactual-share: no training episode has counterfactual outcomes")

    def sample(self, rng: np.random.Generator, batch: int) -> dict[str, np.ndarray]:
        n_cf = int(round(self.counterfactual_share * batch))
        pools = rng.integers(len(self.pools), size=batch - n_cf)
        episodes = np.array([self.pools[p][rng.integers(len(self.pools[p]))] for p in pools], dtype=np.int64)
        if n_cf:
            cf = self.counterfactual_episodes
            episodes = np.concatenate([episodes, cf[rng.integers(len(cf), size=n_cf)]])
        offsets = (rng.random(batch) * self.length[episodes]).astype(np.int64)
        return self.windows(episodes, offsets, predict_from=np.zeros(batch, np.int64))

    def windows(self, episodes: np.ndarray, offsets: np.ndarray, predict_from: np.ndarray) -> dict[str, np.ndarray]:
        """Windows of ``context`` steps from ``offsets`` in ``episodes``; targets from position ``predict_from`` on."""
        pos = np.arange(self.context)
        valid = offsets[:, None] + pos < self.length[episodes, None]
        last = self.start[episodes, None] + self.length[episodes, None] - 1
        idx = np.minimum(self.start[episodes, None] + offsets[:, None] + pos, last)
        asked = valid & (pos >= predict_from[:, None])
        return {"states": self.states[idx], "rtg": self.rtg[idx], "prev_actions": self.prev[idx],
                "timesteps": self.timesteps[idx], "tasks": self.task[episodes],
                "targets": np.where(asked, self.targets[idx], IGNORE),
                **({} if self.soft is None else
                   {"soft_targets": np.where(asked[..., None], self.soft[idx], np.float32(-1))}),
                **({} if self.value_targets is None else
                   {"value_targets": np.where(asked[..., None], self.value_targets[idx], np.float32(-1))}),
                **({} if self.shield_targets is None else
                   {"shield_targets": np.where(asked[..., None], self.shield_targets[idx], np.float32(-1))})}

    def holdout_windows(self, limit: int, seed: int) -> dict[str, np.ndarray] | None:
        """The held-out steps, each predicted from the window the policy would have: the first K steps from the
        episode's start, every later step t from [t-K+1, t]."""
        eps, offs, first = [], [], []
        for e in self.holdout_episodes:
            eps.append(e), offs.append(0), first.append(0)
            for t in range(self.context, int(self.length[e])):
                eps.append(e), offs.append(t - self.context + 1), first.append(self.context - 1)
        if not eps:
            return None
        pick = np.sort(np.random.default_rng(seed).permutation(len(eps))[:limit])
        return self.windows(np.array(eps)[pick], np.array(offs)[pick], np.array(first)[pick])


def value_targets(data: Dataset, source: str) -> np.ndarray:
    """(steps, 3) float32 targets of the outcome head: 1 / 0 whether taking the action there arrived, -1 where
    unknown. ``outcome``: the episode's outcome, for the executed action only; ``counterfactual``: the data's
    ``action_outcomes`` rows; ``both``: those rows where the data has them, the episode's outcome elsewhere."""
    a = data.arrays
    out = np.full((data.steps, N_ACTIONS), -1.0, np.float32)
    arrived = np.repeat(a["episode_outcome"] == OUTCOMES.index("arrived"), a["episode_length"]).astype(np.float32)
    if source in ("outcome", "both"):
        out[np.arange(data.steps), a["actions"].astype(np.int64)] = arrived
    if source in ("counterfactual", "both"):
        known = data.counterfactual_steps()
        if source == "counterfactual" and not known.any():
            raise ValueError("--value-targets counterfactual: the data has no action_outcomes (record them with "
                             "`mtd dataset record --counterfactual POLICY`)")
        if known.any():
            out[known] = a["action_outcomes"][known]
    return out


def shield_targets(data: Dataset) -> np.ndarray:
    """(steps, 4) float32 targets of the shield head: the go outcome (speed up throughout), then each action's
    stop outcome (``mtd_ros.data.shield``), -1 where the data has none."""
    known = data.shield_steps()
    if not known.any():
        raise ValueError("--shield-head: the data has no shield labels (record them with "
                         "`mtd dataset record --shield ...`)")
    out = np.full((data.steps, SHIELD_OUTPUTS), -1.0, np.float32)
    a = data.arrays
    out[known] = np.concatenate([a["go_outcomes"][known, -1:], a["stop_outcomes"][known]], axis=1)
    return out


def target_returns(data: Dataset, stat: str) -> tuple[dict[str, float], dict[str, dict[str, float]], list[str]]:
    """Per task ``stat`` of the arrived episodes' returns (the statistics of each, and notes where one had to be
    made up)."""
    a = data.arrays
    arrived = a["episode_outcome"] == OUTCOMES.index("arrived")
    stats, targets, notes = {}, {}, []
    for k, task in enumerate(TASKS):
        r = a["episode_return"][(a["episode_task"] == k) & arrived].astype(np.float64)
        if len(r):
            stats[task] = {"count": int(len(r)), "mean": float(r.mean()), "p50": float(np.percentile(r, 50)),
                           "p75": float(np.percentile(r, 75)), "p90": float(np.percentile(r, 90)),
                           "max": float(r.max())}
            targets[task] = stats[task][stat]
    fallback = max(targets.values()) if targets else float(a["episode_return"].max(initial=0.0))
    for task in TASKS:
        if task not in targets:
            targets[task] = fallback
            notes.append(f"no arrived episode of task {task} in the data: its target is {fallback:.3f}, "
                         "the largest of the other tasks'")
    return targets, stats, notes


# ---- the loop ---------------------------------------------------------------


def resume_changes(saved: dict[str, Any], now: dict[str, Any]) -> list[str]:
    """The settings that differ between a saved run and the flags given to resume it. A setting the saved run
    predates counts as its default; the output folder may have moved; data folders compare by where they lead."""
    defaults = {f.name: f.default_factory() if f.default is MISSING else f.default for f in fields(TrainConfig)}

    def same(k: str) -> bool:
        a, b = saved.get(k, defaults.get(k)), now[k]
        if k == "data":
            return [str(Path(x).resolve()) for x in a] == [str(Path(x).resolve()) for x in b]
        return a == b

    return sorted(k for k in now if k != "output" and not same(k))


def lr_at(step: int, config: TrainConfig) -> float:
    if step < config.warmup:
        return config.lr * (step + 1) / config.warmup
    span = max(1, config.total_steps - config.warmup)
    progress = min(1.0, (step - config.warmup) / span)
    return config.min_lr + 0.5 * (1.0 + math.cos(math.pi * progress)) * (config.lr - config.min_lr)


def _tensors(batch: dict[str, np.ndarray], device: str) -> dict[str, torch.Tensor]:
    return {k: torch.from_numpy(v).to(device) for k, v in batch.items()}


@torch.inference_mode()
def holdout_errors(model: GPT, batch: dict[str, np.ndarray] | None, device: str,
                   chunk: int = 256) -> tuple[float | None, float | None]:
    """On the held-out steps: the share of actions predicted wrong, and the outcome (and shield) heads'
    cross-entropy per known label."""
    if batch is None:
        return None, None
    model.eval()
    wrong = total = 0
    bce, counted = 0.0, 0
    for i in range(0, len(batch["tasks"]), chunk):
        b = _tensors({k: v[i:i + chunk] for k, v in batch.items()}, device)
        targets, values, shield = b.pop("targets"), b.pop("value_targets", None), b.pop("shield_targets", None)
        b.pop("soft_targets", None)
        logits, _ = model(**b)
        mask = targets != IGNORE
        wrong += int((logits[..., :N_ACTIONS].argmax(-1) != targets)[mask].sum())
        total += int(mask.sum())
        first = N_ACTIONS
        for known, width in ((values, N_ACTIONS), (shield, SHIELD_OUTPUTS)):
            if known is None:
                continue
            vmask = known >= 0
            bce += float(F.binary_cross_entropy_with_logits(logits[..., first:first + width][vmask], known[vmask],
                                                            reduction="sum"))
            counted += int(vmask.sum())
            first += width
    model.train()
    return (wrong / total if total else None), (bce / counted if counted else None)


def closed_loop_success(path: Path, config: TrainConfig, scenario: Any) -> dict[str, float]:
    """Success per task of the checkpoint at ``path`` driving ``eval_episodes`` tuning episodes in-process."""
    from mtd_ros.eval.evaluation import evaluate
    from mtd_ros.policies.base import PolicySpec

    threads, rng = torch.get_num_threads(), torch.get_rng_state()
    try:
        results = evaluate(PolicySpec("gpt", {"checkpoint": str(path)}), tuple(config.tasks), config.eval_episodes,
                           config.eval_seed, scenario, workers=1, progress=False, threads=threads)
    finally:
        torch.set_num_threads(threads)
        torch.set_rng_state(rng)
    return {t: float(np.mean([r.outcome == "arrived" for r in results if r.task == t])) for t in config.tasks}


def _save_last(folder: Path, model: GPT, opt: torch.optim.Optimizer, state: dict[str, Any]) -> None:
    """Model, optimiser and RNG states as safetensors, the rest as JSON; written aside, then swapped in."""
    from safetensors.torch import save_file

    tmp = folder.with_name(folder.name + ".tmp")
    tmp.mkdir(parents=True, exist_ok=True)
    save_file({k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}, str(tmp / "model.safetensors"))
    sd = opt.state_dict()
    tensors = {f"state.{i}.{k}": v.detach().cpu().contiguous() for i, s in sd["state"].items() for k, v in s.items()}
    tensors["rng.torch"] = torch.get_rng_state()
    if torch.cuda.is_available():
        tensors["rng.cuda"] = torch.cuda.get_rng_state()
    save_file(tensors, str(tmp / "optimizer.safetensors"))
    (tmp / "state.json").write_text(json.dumps({**state, "param_groups": sd["param_groups"]}, indent=1) + "\n")
    if folder.exists():
        old = folder.with_name(folder.name + ".old")
        folder.rename(old)
        tmp.rename(folder)
        for f in old.iterdir():
            f.unlink()
        old.rmdir()
    else:
        tmp.rename(folder)


def _load_last(folder: Path, model: GPT, opt: torch.optim.Optimizer, device: str) -> dict[str, Any]:
    from safetensors.torch import load_file

    state = json.loads((folder / "state.json").read_text())
    model.load_state_dict(load_file(str(folder / "model.safetensors"), device=device))
    tensors = load_file(str(folder / "optimizer.safetensors"))
    per_param: dict[int, dict[str, torch.Tensor]] = {}
    for key, value in tensors.items():
        if key.startswith("state."):
            _, i, name = key.split(".", 2)
            per_param.setdefault(int(i), {})[name] = value
    opt.load_state_dict({"state": per_param, "param_groups": state["param_groups"]})
    torch.set_rng_state(tensors["rng.torch"])
    if "rng.cuda" in tensors and torch.cuda.is_available():
        torch.cuda.set_rng_state(tensors["rng.cuda"])
    return state


def _scenario(data: Dataset, vehicles: int) -> Any:
    from mtd_ros.sim.env import ScenarioConfig

    try:
        scenario = ScenarioConfig().replace(**data.manifest["scenario"])
    except (KeyError, TypeError, ValueError, AttributeError):
        scenario = ScenarioConfig()
    return scenario if scenario.vehicles_count == vehicles else scenario.replace(vehicles_count=vehicles)


def init_from(model: GPT, path: str) -> dict[str, Any]:
    """Copy a checkpoint's weights into ``model``; its architecture must be the one the flags describe."""
    start = checkpoint.load(path)
    ours, theirs = model.config.to_dict(), start.model.config.to_dict()
    differ = [f"{k}: {theirs.get(k)!r} there, {v!r} here" for k, v in ours.items()
              if k != "dropout" and theirs.get(k) != v]
    if differ:
        raise ValueError(f"--init {path}: that model is not the one these flags describe ({'; '.join(differ)}); "
                         "pass the flags it was trained with (its gpt.json 'train' holds them)")
    model.load_state_dict(start.model.state_dict(), strict=True)
    return {"checkpoint": str(start.path), "weights_sha256": start.meta.get("weights_sha256"),
            "step": start.meta.get("step")}


def train(config: TrainConfig, command: str | None = None, progress: bool = True,
          stop_at: int | None = None) -> dict[str, Any]:
    """Train as ``config`` says; ``stop_at`` stops after that step as a kill would (after writing OUT/last/)."""
    out = Path(config.output)
    last = out / "last"
    if last.exists() and not config.resume:
        raise ValueError(f"{out} holds a run (last/): pass --resume to continue it, or choose another --output")
    if config.resume and not last.exists():
        raise ValueError(f"--resume: {last} does not exist, nothing to continue")
    device = config.device
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    torch.set_num_threads(config.threads or os.cpu_count() or 1)
    data, sources = load_datasets(config.data)
    windows = Windows(data, config, progress=progress)
    targets, stats, notes = target_returns(data, config.target)
    if int(data.arrays["episode_length"].max()) > config.max_timestep:
        raise ValueError(f"episodes of up to {int(data.arrays['episode_length'].max())} steps, more than "
                         f"--max-timestep {config.max_timestep}")
    holdout = windows.holdout_windows(limit=2048, seed=config.seed)
    torch.manual_seed(config.seed)
    sizes = {k: getattr(config, k) for k in ("n_layer", "n_embd", "n_head") if getattr(config, k)}
    gpt_config = preset(config.preset, **sizes, dropout=config.dropout, context=config.context,
                        max_timestep=config.max_timestep, state_dim=state_dim(config.inputs, windows.vehicles),
                        inputs=config.inputs,
                        layout=config.layout, task_input=config.task_input, action_input=config.action_input,
                        time_input=config.time_input,
                        rtg_scale=config.rtg_scale, rtg_input=config.rtg_input, value_head=config.value_head,
                        shield_head=config.shield_head)
    model = GPT(gpt_config).to(device)
    started_from = init_from(model, config.init) if config.init else None
    opt = model.configure_optimizer(config.lr, config.weight_decay, device_type=device.split(":")[0])
    rng = np.random.default_rng([config.seed, 1])
    run_config = {k: v for k, v in asdict(config).items() if k != "resume"}
    state: dict[str, Any] = {"step": 0, "loss_sum": 0.0, "loss_count": 0, "best": None, "wall_s": 0.0}
    if config.resume:
        state = _load_last(last, model, opt, device)
        changed = resume_changes(state["config"], run_config)
        if changed:
            raise ValueError(f"--resume: the run in {out} was started with other settings ({', '.join(changed)}); "
                             "resume with the same flags")
        rng.bit_generator.state = state["rng_numpy"]
    out.mkdir(parents=True, exist_ok=True)
    meta_common = {"target_returns": targets, "return_stats": stats, "target_rule": f"{config.target} of the "
                   "returns of the data's arrived episodes per task", "target_notes": notes, "data": sources,
                   "train": run_config}
    if started_from:
        meta_common["init"] = started_from
    if config.value_head:
        meta_common["decode"] = {"rule": "value", "margin": config.margin}
    if config.shield_head:
        meta_common["decode"] = {"rule": "shield", "threshold": config.threshold}
    scenario = _scenario(data, windows.vehicles)
    log_path = out / "log.csv"
    rows = []
    if config.resume and log_path.exists():
        with open(log_path) as f:
            rows = [r for r in csv.DictReader(f) if int(r["step"]) <= state["step"]]
    with open(log_path, "w", newline="") as f:
        csv.DictWriter(f, LOG_COLUMNS).writeheader()
        csv.DictWriter(f, LOG_COLUMNS).writerows(rows)
    total = config.total_steps
    bar = tqdm(total=total, initial=state["step"], unit="step", disable=not progress, dynamic_ncols=True)
    started = time.perf_counter() - state["wall_s"]
    window_started, window_steps = time.perf_counter(), 0
    model.train()
    for step in range(state["step"], total):
        lr = lr_at(step, config)
        for group in opt.param_groups:
            group["lr"] = lr
        batch = _tensors(windows.sample(rng, config.batch_size), device)
        _, loss = model(**batch, value_weight=config.value_weight)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        if config.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
        opt.step()
        state["loss_sum"] += float(loss.detach())
        state["loss_count"] += 1
        state["step"] = done = step + 1
        window_steps += 1
        success = None
        if config.eval_every and done % config.eval_every == 0:
            probe = checkpoint.save(model, out / "eval" / "gpt.json", preset=config.preset,
                                    vehicles_count=windows.vehicles, meta={**meta_common, "step": done})
            success = closed_loop_success(probe, config, scenario)
            mean = float(np.mean(list(success.values())))
            if state["best"] is None or mean > state["best"]["mean_success"]:
                state["best"] = {"step": done, "mean_success": mean, "success": success}
                checkpoint.save(model, out / "best" / "gpt.json", preset=config.preset, vehicles_count=windows.vehicles,
                                meta={**meta_common, "step": done, "tuning_success": success,
                                      "provenance": provenance(command)})
        if config.snapshot_every and done % config.snapshot_every == 0:
            checkpoint.save(model, out / "steps" / str(done) / "gpt.json", preset=config.preset,
                            vehicles_count=windows.vehicles,
                            meta={**meta_common, "step": done, "provenance": provenance(command)})
        if done % config.log_every == 0 or success is not None or done == total:
            rate = window_steps * config.batch_size / max(1e-9, time.perf_counter() - window_started)
            error, value_loss = holdout_errors(model, holdout, device)
            row = {"step": done, "loss": round(state["loss_sum"] / max(1, state["loss_count"]), 6),
                   "action_error": _round(error), "value_loss": _round(value_loss), "lr": f"{lr:.3g}",
                   "samples_per_s": round(rate, 1), "wall_s": round(time.perf_counter() - started, 1),
                   **{f"success_{t}": ("" if success is None else success.get(t, "")) for t in TASKS}}
            with open(log_path, "a", newline="") as f:
                csv.DictWriter(f, LOG_COLUMNS).writerow(row)
            bar.set_postfix(loss=row["loss"], err=row["action_error"], samples_s=row["samples_per_s"])
            state["loss_sum"], state["loss_count"] = 0.0, 0
            window_started, window_steps = time.perf_counter(), 0
        bar.update()
        stopping = stop_at is not None and done >= stop_at
        if done % config.checkpoint_every == 0 or done == total or stopping:
            state["wall_s"] = time.perf_counter() - started
            _save_last(last, model, opt, {**state, "config": run_config, "rng_numpy": rng.bit_generator.state})
        if stopping and done < total:
            bar.close()
            return {"stopped_at": done}
    bar.close()
    wall = time.perf_counter() - started
    final = checkpoint.save(model, out / "gpt.json", preset=config.preset, vehicles_count=windows.vehicles,
                            meta={**meta_common, "step": total, "provenance": provenance(command)})
    run = {"config": run_config, "steps": total, "warmup_steps": config.warmup, "wall_s": round(wall, 1),
           "steps_per_s": round(total / max(wall, 1e-9), 3), "device": device, "threads": torch.get_num_threads(),
           "parameters": model.num_params(), "data": sources, "target_returns": targets, "best": state["best"],
           "checkpoint": str(final), "provenance": provenance(command)}
    (out / "run.json").write_text(json.dumps(run, indent=1) + "\n")
    return run


def _round(x: float | None) -> float | str:
    return "" if x is None else round(x, 5)
