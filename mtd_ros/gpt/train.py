"""``mtd train-gpt``: MTD-GPT learns all three tasks offline from datasets of whole episodes (paper Sec. IV-C).

    mtd train-gpt --data runs/data/experts --preset 1.2M -o runs/gpt

One ``TrainConfig`` is the command line (every field a flag) and ``run.json``
(``mtd_ros.gpt.config``). A training step samples ``batch_size`` windows of ``context``
steps (``mtd_ros.gpt.windows``): a task (one third each by default), an episode of it,
a start anywhere in the episode. Cross-entropy on the actions, AdamW with linear warmup
and cosine decay, gradient clipping. ``--resume`` and ``--init``: ``mtd_ros.gpt.snapshots``.

OUT holds ``log.csv`` (step, loss, action_error on a held-out 5 % of the episodes
predicted as the policy does, lr, closed-loop success per task every
``--eval-every`` steps on tuning seeds), ``last/`` (everything to ``--resume``
exactly), ``best/`` (the best by tuning success, if evaluating), ``steps/N/`` (with
``--snapshot-every``), ``gpt.json`` +
``gpt.safetensors`` (the final model) and ``run.json``.
"""

from __future__ import annotations

import csv
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
from tqdm import tqdm

from mtd_ros.core.provenance import provenance
from mtd_ros.core.tasks import TASKS
from mtd_ros.data.dataset import Dataset
from mtd_ros.gpt import checkpoint, distributed
from mtd_ros.gpt.config import (  # noqa: F401 (the names `mtd_ros.gpt.train` has always given)
    LABELS,
    SCHEDULES,
    TARGET_STATS,
    TrainConfig,
    add_arguments,
    from_arguments,
)
from mtd_ros.gpt.inputs import state_dim
from mtd_ros.gpt.model import GPT, IGNORE, N_ACTIONS, GPTConfig, preset
from mtd_ros.gpt.snapshots import init_from, load_last, resume_changes, save_last
from mtd_ros.gpt.windows import Windows, load_datasets, target_returns

LOG_COLUMNS = ["step", "loss", "action_error", "lr", "success_left", "success_straight", "success_right",
               "samples_per_s", "wall_s", "value_loss"]
"""``value_loss``: the extra heads' held-out loss (an experiment's, ``Extension.heads_loss``); empty otherwise."""
INPUTS = ("states", "rtg", "prev_actions", "timesteps", "tasks")
HeadsLoss = Callable[[torch.Tensor, dict[str, torch.Tensor]], tuple[float, int]]


@dataclass
class Extension:
    """What an experiment's trainer (``mtd_ros.research``) changes in the plain loop, and nothing else: the model
    it builds from the config (its ``forward`` takes the extra targets and adds their loss), the per-step targets
    of its extra heads, a ``Windows`` subclass, the decode rule its checkpoints carry, the policy that drives
    them in the closed-loop evaluations, and the held-out loss of its heads (summed, with the count)."""

    model: Callable[[GPTConfig], GPT] = GPT
    step_targets: Callable[[Dataset], dict[str, np.ndarray]] = lambda data: {}
    windows: type[Windows] = Windows
    meta: dict[str, Any] = field(default_factory=dict)
    policy: str = "gpt"
    heads_loss: HeadsLoss | None = None


def lr_at(step: int, config: TrainConfig) -> float:
    if step < config.warmup:
        return config.lr * (step + 1) / config.warmup
    span = max(1, config.total_steps - config.warmup)
    progress = min(1.0, (step - config.warmup) / span)
    return config.min_lr + 0.5 * (1.0 + math.cos(math.pi * progress)) * (config.lr - config.min_lr)


def _tensors(batch: dict[str, np.ndarray], device: str) -> dict[str, torch.Tensor]:
    return {k: torch.from_numpy(v).to(device) for k, v in batch.items()}


@torch.inference_mode()
def holdout_errors(model: GPT, batch: dict[str, np.ndarray] | None, device: str, chunk: int = 256,
                   heads_loss: HeadsLoss | None = None) -> tuple[float | None, float | None]:
    """On the held-out steps: the share of actions predicted wrong, and (``heads_loss``) the extra heads' loss per
    known label."""
    if batch is None:
        return None, None
    model.eval()
    wrong = total = 0
    loss, counted = 0.0, 0
    for i in range(0, len(batch["tasks"]), chunk):
        b = _tensors({k: v[i:i + chunk] for k, v in batch.items()}, device)
        logits, _ = model(**{k: b[k] for k in INPUTS})
        targets = b["targets"]
        mask = targets != IGNORE
        wrong += int((logits[..., :N_ACTIONS].argmax(-1) != targets)[mask].sum())
        total += int(mask.sum())
        if heads_loss is not None:
            part, n = heads_loss(logits, b)
            loss, counted = loss + part, counted + n
    model.train()
    return (wrong / total if total else None), (loss / counted if counted else None)


def closed_loop_success(path: Path, config: TrainConfig, scenario: Any, policy: str = "gpt") -> dict[str, float]:
    """Success per task of the checkpoint at ``path`` driving ``eval_episodes`` tuning episodes in-process."""
    from mtd_ros.eval.evaluation import evaluate
    from mtd_ros.policies.base import PolicySpec

    threads, rng = torch.get_num_threads(), torch.get_rng_state()
    try:
        results = evaluate(PolicySpec(policy, {"checkpoint": str(path)}), tuple(config.tasks), config.eval_episodes,
                           config.eval_seed, scenario, workers=1, progress=False, threads=threads)
    finally:
        torch.set_num_threads(threads)
        torch.set_rng_state(rng)
    return {t: float(np.mean([r.outcome == "arrived" for r in results if r.task == t])) for t in config.tasks}


def _scenario(data: Dataset, vehicles: int) -> Any:
    from mtd_ros.core.scenario import ScenarioConfig

    try:
        scenario = ScenarioConfig().replace(**data.manifest["scenario"])
    except (KeyError, TypeError, ValueError, AttributeError):
        scenario = ScenarioConfig()
    return scenario if scenario.vehicles_count == vehicles else scenario.replace(vehicles_count=vehicles)


def train(config: TrainConfig, command: str | None = None, progress: bool = True,
          stop_at: int | None = None, extension: Extension | None = None) -> dict[str, Any]:
    """Train as ``config`` says; ``stop_at`` stops after that step as a kill would (after writing OUT/last/);
    ``extension``: an experiment's model and targets (``mtd_ros.research``)."""
    ext = extension or Extension()
    out = Path(config.output)
    last = out / "last"
    device = config.device
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    ranks, device = distributed.start(device)
    try:
        return _train(config, command, progress and ranks.main, stop_at, ext, out, last, device, ranks)
    finally:
        distributed.stop(ranks)


def _train(config: TrainConfig, command: str | None, progress: bool, stop_at: int | None, ext: Extension,
           out: Path, last: Path, device: str, ranks: distributed.Ranks) -> dict[str, Any]:
    problem = None
    if ranks.main and last.exists() and not config.resume:
        problem = f"{out} holds a run (last/): pass --resume to continue it, or choose another --output"
    if ranks.main and config.resume and not last.exists():
        problem = f"--resume: {last} does not exist, nothing to continue"
    problem = distributed.from_main(problem, ranks)
    if problem:
        raise ValueError(problem)
    torch.set_num_threads(config.threads or distributed.default_threads(ranks))
    data, sources = load_datasets(config.data)
    windows = ext.windows(data, config, progress, ext.step_targets(data))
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
                        rtg_scale=config.rtg_scale, rtg_input=config.rtg_input)
    model = ext.model(gpt_config).to(device)
    started_from = init_from(model, config.init) if config.init else None
    opt = model.configure_optimizer(config.lr, config.weight_decay, device_type=device.split(":")[0])
    rng = np.random.default_rng([config.seed, 1])
    run_config = config.run_settings()
    state: dict[str, Any] = {"step": 0, "loss_sum": 0.0, "loss_count": 0, "best": None, "wall_s": 0.0}
    if config.resume:
        state = load_last(last, model, opt, device) if ranks.main else None
        if ranks.distributed:  # the other hosts need no copy of OUT
            state, weights, moments, torch_rng = distributed.from_main(
                (state, model.state_dict(), opt.state_dict(), torch.get_rng_state()) if ranks.main else None, ranks)
            if not ranks.main:
                model.load_state_dict(weights)
                opt.load_state_dict(moments)
                torch.set_rng_state(torch_rng)
        changed = resume_changes(state["config"], run_config, type(config))
        if changed:
            raise ValueError(f"--resume: the run in {out} was started with other settings ({', '.join(changed)}); "
                             "resume with the same flags")
        rng.bit_generator.state = state["rng_numpy"]
    trained = model
    if ranks.distributed:
        from torch.nn.parallel import DistributedDataParallel

        # an experiment's extra heads may sit out a step; the plain GPT uses every parameter
        trained = DistributedDataParallel(model, find_unused_parameters=ext.model is not GPT)
    if not ranks.main:
        return _follow(config, trained, opt, windows, rng, state, ranks, device, stop_at)
    out.mkdir(parents=True, exist_ok=True)
    meta_common = {"target_returns": targets, "return_stats": stats, "target_rule": f"{config.target} of the "
                   "returns of the data's arrived episodes per task", "target_notes": notes, "data": sources,
                   "train": run_config}
    if started_from:
        meta_common["init"] = started_from
    meta_common.update(ext.meta)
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
        state["loss_sum"] += _step(config, trained, opt, windows, rng, ranks, device, lr)
        state["loss_count"] += 1
        state["step"] = done = step + 1
        window_steps += 1
        success = None
        if config.eval_every and done % config.eval_every == 0:
            probe = checkpoint.save(model, out / "eval" / "gpt.json", preset=config.preset,
                                    vehicles_count=windows.vehicles, meta={**meta_common, "step": done})
            success = closed_loop_success(probe, config, scenario, ext.policy)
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
            error, value_loss = holdout_errors(model, holdout, device, heads_loss=ext.heads_loss)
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
            save_last(last, model, opt, {**state, "config": run_config, "rng_numpy": rng.bit_generator.state})
        if stopping and done < total:
            bar.close()
            return {"stopped_at": done}
    bar.close()
    wall = time.perf_counter() - started
    final = checkpoint.save(model, out / "gpt.json", preset=config.preset, vehicles_count=windows.vehicles,
                            meta={**meta_common, "step": total, "provenance": provenance(command)})
    run = {"config": run_config, "steps": total, "warmup_steps": config.warmup, "wall_s": round(wall, 1),
           "steps_per_s": round(total / max(wall, 1e-9), 3), "device": device, "threads": torch.get_num_threads(),
           "ranks": ranks.world,
           "parameters": model.num_params(), "data": sources, "target_returns": targets, "best": state["best"],
           "checkpoint": str(final), "provenance": provenance(command)}
    (out / "run.json").write_text(json.dumps(run, indent=1) + "\n")
    return run


def _step(config: TrainConfig, model: torch.nn.Module, opt: torch.optim.Optimizer, windows: Windows,
          rng: np.random.Generator, ranks: distributed.Ranks, device: str, lr: float) -> float:
    """One optimiser step on the global batch (this rank's slice of it); the batch's loss, as one process's."""
    for group in opt.param_groups:
        group["lr"] = lr
    batch = _tensors(distributed.share(windows.sample(rng, config.batch_size), ranks), device)
    _, loss = model(**batch)
    if ranks.distributed:  # weight by this slice's share of the labelled steps: the all-reduced mean is the batch's
        labelled = float((batch["targets"] != IGNORE).sum())
        (total,) = distributed.all_sum([labelled], ranks)
        weight = labelled / max(total, 1.0)
        loss = loss * (weight * ranks.world)
    opt.zero_grad(set_to_none=True)
    loss.backward()
    if config.grad_clip > 0:
        torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
    opt.step()
    value = float(loss.detach())
    if ranks.distributed:
        (value,) = distributed.all_sum([value / ranks.world], ranks)
    return value


def _follow(config: TrainConfig, model: torch.nn.Module, opt: torch.optim.Optimizer, windows: Windows,
            rng: np.random.Generator, state: dict[str, Any], ranks: distributed.Ranks, device: str,
            stop_at: int | None) -> dict[str, Any]:
    """A rank other than 0: the same steps, nothing written (rank 0 logs, evaluates and checkpoints)."""
    for step in range(state["step"], min(config.total_steps, stop_at or config.total_steps)):
        _step(config, model, opt, windows, rng, ranks, device, lr_at(step, config))
    return {"rank": ranks.rank, "steps": config.total_steps}


def _round(x: float | None) -> float | str:
    return "" if x is None else round(x, 5)
