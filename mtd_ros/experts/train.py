"""Train one single-task expert with Stable-Baselines3 (the script behind ``mtd train-expert``).

A plain script in the CleanRL spirit: build vectorised envs (one process each, so
both cores step the pure-Python simulator), build the SB3 learner, learn for a
budget of env steps with a progress bar in env steps/s, log every finished
episode to ``curve.csv``, and write into the output directory:

- ``curve.csv``   env_step, episode, return, length, outcome, success, wall_s;
- ``model.zip``   the SB3 model with its optimiser, for SB3 tools (``--init DIR`` reads the export, never this);
- ``expert.json`` + ``expert.safetensors``  the exported policy (what ``expert`` loads);
- ``run.json``    provenance: command, seed, steps, hyperparameters, scenario, wall time, date.

The reward is the env's (paper Eq. reward, weights in ``ScenarioConfig``); nothing
here reshapes it.
"""

from __future__ import annotations

import csv
import functools
import json
import sys
import time
from collections import deque
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import DQN, PPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv
from tqdm import tqdm

from mtd_ros.core.features import NormalisedObservation
from mtd_ros.core.provenance import env_hash, git_commit, versions
from mtd_ros.core.tasks import check_task
from mtd_ros.experts.imitation import Demonstrations, clone, concatenate
from mtd_ros.experts.model import ARCHITECTURES, check_algo, export, sb3_policy_kwargs
from mtd_ros.experts.model import load as load_expert
from mtd_ros.sim.env import ScenarioConfig, make_env

# Defaults for ~10-40 step episodes with terminal +-10: gamma 0.95 still sees the
# arrival 20 steps ahead (0.95^20 = 0.36) yet prefers getting there sooner.
HYPERPARAMETERS: dict[str, dict[str, Any]] = {
    "ppo-attention": {"learning_rate": 5e-4, "n_steps": 128, "batch_size": 64, "n_epochs": 10, "gamma": 0.95,
                      "gae_lambda": 0.95, "clip_range": 0.2, "ent_coef": 0.01},
    "ppo": {"learning_rate": 5e-4, "n_steps": 128, "batch_size": 64, "n_epochs": 10, "gamma": 0.95,
            "gae_lambda": 0.95, "clip_range": 0.2, "ent_coef": 0.01},
    # highway-env's documented SB3 DQN settings, gamma as for PPO
    "dqn": {"learning_rate": 5e-4, "buffer_size": 15000, "learning_starts": 200, "batch_size": 32, "gamma": 0.95,
            "train_freq": 1, "gradient_steps": 1, "target_update_interval": 50, "exploration_fraction": 0.7,
            "exploration_final_eps": 0.05},
}


def make_training_env(task: str, config: ScenarioConfig) -> gym.Env:
    """The task's env as the learner sees it: normalised observation, episode statistics."""
    return Monitor(NormalisedObservation(make_env(task, config)))


BACKENDS = ("highway", "twin")


def make_vec_env(task: str, config: ScenarioConfig, n_envs: int, backend: str = "highway") -> VecEnv:
    """``n_envs`` env processes of highway-env, or one twin batch of ``n_envs`` rows (``mtd_ros.twin.vector``)."""
    if backend == "twin":
        from mtd_ros.twin.vector import make_sb3_vec_env

        return make_sb3_vec_env(n_envs, task, config, normalise=True)
    if backend != "highway":
        raise ValueError(f"unknown backend {backend!r}; backends: {', '.join(BACKENDS)}")
    fns = [functools.partial(make_training_env, task, config) for _ in range(n_envs)]
    return SubprocVecEnv(fns) if n_envs > 1 else DummyVecEnv(fns)


def build_algorithm(algo: str, env: VecEnv, seed: int, overrides: dict[str, Any] | None = None,
                    init: str | Path | None = None) -> BaseAlgorithm:
    """A fresh SB3 learner; with ``init`` its policy starts from an exported expert's weights.

    ``init`` is a run directory (its ``expert.json``) or an exported ``.json`` (a
    checkpoint ``step_N.json``): safetensors + JSON, never the run's ``model.zip``,
    which SB3 loads with cloudpickle (it could run any code). The optimiser's state
    is not carried over; fine-tuning starts it afresh.
    """
    check_algo(algo)
    cls = DQN if algo == "dqn" else PPO
    hp = {**HYPERPARAMETERS[algo], **(overrides or {})}
    model = cls("MlpPolicy", env, seed=seed, device="cpu", verbose=0,
                policy_kwargs=sb3_policy_kwargs(ARCHITECTURES[algo]), **hp)
    if init is not None:
        if Path(init).suffix == ".zip":
            raise ValueError(f"--init {init}: give the run directory or its exported .json; an SB3 .zip is "
                             "never loaded (it unpickles code)")
        expert = load_expert(init, vehicles_count=int(env.observation_space.shape[0]))
        if expert.config["algo"] != algo:
            raise ValueError(f"--init {init}: an expert of {expert.config['algo']!r}, training {algo!r}")
        model.policy.load_state_dict(expert.network.state_dict(), strict=True)
    return model


class CurveLogger(BaseCallback):
    """One CSV row per finished episode (any env of the vector), and a tqdm bar in env steps/s."""

    def __init__(self, path: Path, total: int, show: bool = True, checkpoint_every: int = 0,
                 on_checkpoint: Callable[[int], None] | None = None) -> None:
        super().__init__()
        self.path = path
        self.checkpoint_every = checkpoint_every
        self.on_checkpoint = on_checkpoint
        self.next_checkpoint = checkpoint_every
        self.total = total
        self.show = show
        self.episodes = 0
        self.recent: deque[tuple[float, bool]] = deque(maxlen=100)
        self.start = time.time()

    def _on_training_start(self) -> None:
        self.file = self.path.open("w", newline="")
        self.writer = csv.writer(self.file)
        self.writer.writerow(["env_step", "episode", "return", "length", "outcome", "success", "wall_s"])
        self.first_step = self.num_timesteps
        self.bar = tqdm(total=self.total, unit="step", desc="env steps", disable=not self.show,
                        mininterval=2.0, dynamic_ncols=True)

    def _on_step(self) -> bool:
        self.bar.update(self.training_env.num_envs)
        for done, info in zip(self.locals["dones"], self.locals["infos"]):
            if not done or "episode" not in info:
                continue
            outcome = info.get("outcome") or "timeout"
            ret = float(info["episode"]["r"])
            self.episodes += 1
            self.recent.append((ret, outcome == "arrived"))
            self.writer.writerow([self.num_timesteps - self.first_step, self.episodes, f"{ret:.4f}",
                                  int(info["episode"]["l"]), outcome, int(outcome == "arrived"),
                                  f"{time.time() - self.start:.1f}"])
        if self.recent and self.n_calls % 20 == 0:
            self.file.flush()
            self.bar.set_postfix(ep=self.episodes, ret=f"{np.mean([r for r, _ in self.recent]):.2f}",
                                 success=f"{np.mean([s for _, s in self.recent]):.0%}", refresh=False)
        done_steps = self.num_timesteps - self.first_step
        if self.checkpoint_every and self.on_checkpoint and done_steps >= self.next_checkpoint:
            self.file.flush()
            self.on_checkpoint(self.next_checkpoint)
            self.next_checkpoint += self.checkpoint_every
        return True

    def _on_training_end(self) -> None:
        self.bar.close()
        self.file.close()

    def recent_success(self) -> float | None:
        return float(np.mean([s for _, s in self.recent])) if self.recent else None


def train(task: str, algo: str, steps: int, seed: int, out: str | Path, *, n_envs: int = 2,
          config: ScenarioConfig | None = None, overrides: dict[str, Any] | None = None,
          init: str | Path | None = None, command: str | None = None, progress: bool = True,
          checkpoint_every: int = 0, warm_start: str | Path | list[str | Path] | None = None, clone_epochs: int = 30,
          backend: str = "highway") -> dict[str, Any]:
    """Train ``algo`` on ``task`` for ``steps`` env steps; write the run directory ``out``; return run.json's dict.

    ``backend="twin"`` learns on the array twin (``n_envs`` rows of one batch) instead of highway-env processes;
    the experts are scored on highway-env either way.

    ``warm_start`` is one or more demonstrations files (``mtd collect-demos``): before PPO runs,
    its actor and critic are fitted to the teacher by behaviour cloning
    (``mtd_ros.experts.imitation``); the teacher's env steps count in the reported budget.

    With ``checkpoint_every`` the model and its export are also written every that many
    env steps to ``out/checkpoints/step_N.{zip,json,safetensors}``, and run.json is kept
    current, so a run that is stopped early still leaves usable, documented experts.
    """
    check_task(task)
    check_algo(algo)
    if steps <= 0 or n_envs <= 0:
        raise ValueError(f"steps and n_envs must be positive, got {steps}, {n_envs}")
    demos = None
    if warm_start is not None:
        if algo == "dqn":
            raise ValueError("--warm-start clones an actor-critic; it works with ppo-attention and ppo, not dqn")
        if init is not None:
            raise ValueError("--warm-start starts a new expert; it cannot be combined with --init")
        paths = [warm_start] if isinstance(warm_start, (str, Path)) else list(warm_start)
        demos = concatenate([Demonstrations.load(p) for p in paths])
        warm_start = ",".join(map(str, paths))
        if demos.meta.get("task") != task:
            raise ValueError(f"{warm_start}: demonstrations of task {demos.meta.get('task')!r}, training {task!r}")
    torch.set_num_threads(1)
    config = config or ScenarioConfig()
    if demos is not None and demos.obs.shape[1] != config.vehicles_count:
        raise ValueError(f"{warm_start}: demonstrations observe {demos.obs.shape[1]} vehicles, "
                         f"the scenario {config.vehicles_count}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    started = datetime.now(timezone.utc)
    t0 = time.time()
    code = {"git_commit": git_commit(), "env_py_sha256": env_hash()}  # at the start: what this run imported
    init_run = None
    if init is not None:
        run_json = (Path(init) if Path(init).is_dir() else Path(init).parent) / "run.json"
        init_run = json.loads(run_json.read_text()) if run_json.exists() else {"path": str(init)}
        init_run = {"path": str(init), **{k: init_run.get(k) for k in ("command", "task", "algo", "seed", "steps",
                                                                       "env_steps_done", "scenario", "wall_s",
                                                                       "started_utc", "git_commit", "init")}}

    def provenance(status: str) -> dict[str, Any]:
        wall = time.time() - t0
        done = int(model.num_timesteps)
        return {
            "command": command or " ".join(sys.argv),
            "status": status,
            "task": task,
            "algo": algo,
            "seed": seed,
            "steps": steps,
            "env_steps_done": done,
            "n_envs": n_envs,
            "backend": backend,
            "hyperparameters": {**HYPERPARAMETERS[algo], **(overrides or {})},
            "architecture": ARCHITECTURES[algo],
            "scenario": config.to_dict(),
            "init": init_run,
            "warm_start": warm,
            "env_steps_total": done + (demos.steps if demos is not None else 0),
            "episodes": logger.episodes,
            "train_success_last100": logger.recent_success(),
            "wall_s": round(wall, 1),
            "steps_per_s": round(done / (wall - clone_s), 1) if wall > clone_s else None,  # PPO's own steps/s
            "started_utc": started.isoformat(timespec="seconds"),
            **code,
            "versions": versions(),
        }

    def checkpoint(at: int) -> None:
        run = provenance(f"running (checkpoint at {at} env steps)")
        (out / "run.json").write_text(json.dumps(run, indent=1) + "\n")
        ckpt = out / "checkpoints"
        ckpt.mkdir(exist_ok=True)
        model.save(ckpt / f"step_{at}.zip")
        export(model.policy, ckpt / f"step_{at}.json", algo=algo, task=task, meta={"training": run})

    warm: dict[str, Any] | None = None
    clone_s = 0.0
    env = make_vec_env(task, config, n_envs, backend)
    try:
        model = build_algorithm(algo, env, seed, overrides, init)
        logger = CurveLogger(out / "curve.csv", steps, show=progress, checkpoint_every=checkpoint_every,
                             on_checkpoint=checkpoint)
        if demos is not None:
            t_clone = time.time()
            stats = clone(model.policy, demos, gamma=model.gamma, epochs=clone_epochs, seed=seed, progress=progress)
            clone_s = time.time() - t_clone
            warm = {"path": str(warm_start), "teacher": demos.meta.get("teacher"), "steps": demos.steps,
                    "episodes": demos.meta.get("episodes"), "seeds": demos.meta.get("seeds"),
                    "teacher_success": demos.meta.get("success"), "clone_epochs": clone_epochs,
                    "clone_wall_s": round(clone_s, 1),
                    "parts": [{k: m.get(k) for k in ("teacher", "driver", "beta", "episodes", "seeds", "steps",
                                                     "success", "command")} for m in demos.meta.get("parts", [demos.meta])],
                    **{k: round(v, 4) for k, v in stats.items()}}
            if checkpoint_every:
                checkpoint(0)
        model.learn(total_timesteps=steps, callback=logger, reset_num_timesteps=True)
    finally:
        env.close()
    model.save(out / "model.zip")
    run = provenance("done")
    (out / "run.json").write_text(json.dumps(run, indent=1) + "\n")
    export(model.policy, out / "expert.json", algo=algo, task=task, meta={"training": run})
    return run
