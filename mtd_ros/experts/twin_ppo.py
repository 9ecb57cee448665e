"""PPO on the twin, in the plain style of CleanRL: one config, one loop, and a checkpoint that resumes exactly.

The network is the experts' own (``build_network``: the paper's ego-attention actor and critic, an SB3
``ActorCriticPolicy`` module), so the result exports and loads as every other expert does. The env is one
``TwinVectorEnv`` of ``envs`` rows (normalised observations, same-step autoreset); a truncated episode's
last reward is bootstrapped with the critic's value of its final observation, as SB3 does.

A checkpoint (``checkpoint.pt`` + ``checkpoint_env.npz``, written every ``checkpoint_every`` updates and at
the end) holds everything the next update reads: the weights, Adam's moments, torch's and the shuffle's random
states, the twin's arrays, the current observation and the counters. A run killed at any point and started
again with the same command continues from its last checkpoint and ends with the same weights as a run never
killed (``tests/test_twin_ppo.py``). Each checkpoint also exports the policy to ``checkpoints/step_N.json``
(N env steps), for choosing a checkpoint on tuning seeds. ``curve.csv`` has one row per finished episode (the columns of
``mtd train-expert``'s), ``updates.csv`` one per update (losses, KL, clip fraction, steps/s).
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import time
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.nn import functional as F
from tqdm import tqdm

from mtd_ros.core.provenance import git_commit, versions
from mtd_ros.core.scenario import ScenarioConfig
from mtd_ros.core.tasks import check_task
from mtd_ros.experts.model import ARCHITECTURES, build_network, export
from mtd_ros.experts.model import load as load_expert
from mtd_ros.twin.batch import OUTCOME_NAMES
from mtd_ros.twin.vector import TwinVectorEnv

CURVE_COLUMNS = ["env_step", "episode", "return", "length", "outcome", "success", "wall_s"]
UPDATE_COLUMNS = ["update", "env_step", "policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction",
                  "steps_per_s", "wall_s"]


@dataclass(frozen=True)
class PPOConfig:
    task: str = "left"
    steps: int = 1_000_000
    """env steps (decisions) to collect in all"""
    envs: int = 64
    """rows of the twin batch"""
    rollout: int = 128
    """steps per row between updates"""
    epochs: int = 4
    minibatch: int = 2048
    learning_rate: float = 5e-4
    gamma: float = 0.95
    gae_lambda: float = 0.95
    clip: float = 0.2
    ent_coef: float = 0.01
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    seed: int = 0
    algo: str = "ppo-attention"
    init: str | None = None
    """an exported expert (.json) to start from (a warm start), else a fresh network"""
    checkpoint_every: int = 10
    """updates between checkpoints (and at the end)"""
    device: str = "auto"
    """``auto``: CUDA when present, else the CPU"""
    threads: int = 0
    """torch threads (0: every core)"""

    def __post_init__(self) -> None:
        check_task(self.task)
        if self.algo not in ("ppo-attention", "ppo"):
            raise ValueError(f"twin PPO trains ppo-attention or ppo, not {self.algo!r}")
        for name in ("steps", "envs", "rollout", "epochs", "minibatch", "checkpoint_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")

    @property
    def updates(self) -> int:
        return math.ceil(self.steps / (self.envs * self.rollout))


def _device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def env_state(env: TwinVectorEnv) -> dict[str, np.ndarray]:
    """Every array the twin env's next step reads."""
    b = env.batch
    arrays = {f"state.{k}": v for k, v in vars(b.state).items()}
    arrays.update({"draws.uniform": b.draws.uniform, "draws.normal": b.draws.normal, "draws.used": b.draws.used,
                   "batch.tasks": b.tasks, "batch.seeds": b.seeds, "batch.outcome": b.outcome,
                   "batch.returns": b.returns, "env.base_seeds": env.base_seeds, "env.episodes": env.episodes,
                   "env.returns": env.returns, "env.lengths": env.lengths})
    return arrays


def load_env_state(env: TwinVectorEnv, arrays: Any) -> None:
    b = env.batch
    for key in arrays.files:
        part, name = key.split(".", 1)
        target = {"state": b.state, "draws": b.draws, "batch": b, "env": env}[part]
        setattr(target, name, np.array(arrays[key]))
    env.needs_reset = False


class Run:
    """The run folder: its CSV logs (cut back to the checkpoint on a resume) and its checkpoint."""

    def __init__(self, out: Path) -> None:
        self.out = out
        out.mkdir(parents=True, exist_ok=True)
        self.checkpoint = out / "checkpoint.pt"
        self.env_file = out / "checkpoint_env.npz"

    def open_logs(self, curve_rows: int, update_rows: int) -> None:
        self.curve, self.curve_writer = self._open("curve.csv", CURVE_COLUMNS, curve_rows)
        self.updates, self.update_writer = self._open("updates.csv", UPDATE_COLUMNS, update_rows)

    def _open(self, name: str, columns: list[str], keep: int) -> tuple[Any, Any]:
        path = self.out / name
        rows = path.read_text().splitlines()[1:keep + 1] if keep and path.exists() else []
        handle = path.open("w", newline="")
        writer = csv.writer(handle)
        writer.writerow(columns)
        handle.writelines(row + "\n" for row in rows)
        return handle, writer

    def close(self) -> None:
        self.curve.close()
        self.updates.close()


def train_twin_ppo(cfg: PPOConfig, out: str | Path, scenario: ScenarioConfig | None = None,
                   command: str | None = None, progress: bool = True, stop_after: int | None = None,
                   ) -> dict[str, Any]:
    """Train (or resume, if ``out`` holds a checkpoint of the same config) and export ``out/expert.json``.

    ``stop_after``: stop (with a checkpoint) after that many updates of this call, as a session with a time
    limit does; the next call resumes. The export and run.json then describe the run so far."""
    scenario = scenario or ScenarioConfig()
    run = Run(Path(out))
    device = _device(cfg.device)
    torch.set_num_threads(cfg.threads or os.cpu_count() or 1)
    env = TwinVectorEnv(cfg.envs, cfg.task, scenario, normalise=True)
    init: dict[str, Any] | None = None
    if cfg.init:
        policy = load_expert(cfg.init, vehicles_count=scenario.vehicles_count).network
        init = _init_provenance(cfg.init)
    else:
        torch.manual_seed(cfg.seed)
        policy = build_network(cfg.algo, scenario.vehicles_count)
    policy.to(device)
    policy.set_training_mode(True)
    optimizer = torch.optim.Adam(policy.parameters(), lr=cfg.learning_rate, eps=1e-5)
    shuffle = np.random.default_rng(cfg.seed)
    state = {"update": 0, "env_step": 0, "episodes": 0, "successes": [], "curve_rows": 0, "wall_s": 0.0,
             "started_utc": datetime.now(UTC).isoformat(timespec="seconds")}
    if run.checkpoint.exists():
        saved = torch.load(run.checkpoint, map_location=device, weights_only=True)
        if not _continues(saved["config"], asdict(cfg)) or saved["scenario"] != scenario.to_dict():
            raise ValueError(f"{run.checkpoint}: a checkpoint of another config (only a larger --steps may continue "
                             "it); remove it or use another folder")
        policy.load_state_dict(saved["policy"])
        optimizer.load_state_dict(saved["optimizer"])
        torch.set_rng_state(saved["torch_rng"])
        if device.type == "cuda":
            torch.cuda.set_rng_state_all(saved["cuda_rng"])
        shuffle.bit_generator.state = saved["shuffle_rng"]
        state = saved["state"]
        with np.load(run.env_file, allow_pickle=False) as arrays:
            load_env_state(env, arrays)
        obs = saved["obs"].numpy()
    else:
        torch.manual_seed(cfg.seed)
        obs, _ = env.reset(seed=cfg.seed)
    run.open_logs(state["curve_rows"], state["update"])
    t_start, wall_before = time.time(), state["wall_s"]
    per_update = cfg.envs * cfg.rollout
    bar = tqdm(total=cfg.updates * per_update, initial=state["env_step"], unit="step", desc=f"twin PPO {cfg.task}",
               disable=not progress, mininterval=2.0, dynamic_ncols=True)

    def checkpoint() -> None:
        state["wall_s"] = wall_before + time.time() - t_start
        run.curve.flush()
        run.updates.flush()
        np.savez(run.out / "checkpoint_env.tmp.npz", **env_state(env))
        torch.save({"config": asdict(cfg), "scenario": scenario.to_dict(), "policy": policy.state_dict(),
                    "optimizer": optimizer.state_dict(), "torch_rng": torch.get_rng_state(),
                    "shuffle_rng": shuffle.bit_generator.state, "state": state, "obs": torch.as_tensor(obs),
                    "cuda_rng": torch.cuda.get_rng_state_all() if device.type == "cuda" else []},
                   run.out / "checkpoint.tmp.pt")
        os.replace(run.out / "checkpoint_env.tmp.npz", run.env_file)
        os.replace(run.out / "checkpoint.tmp.pt", run.checkpoint)
        export(policy, run.out / "checkpoints" / f"step_{state['env_step']}.json", algo=cfg.algo, task=cfg.task,
               meta={"training": describe(f"checkpoint at {state['env_step']} env steps")})

    def describe(status: str) -> dict[str, Any]:
        wall = wall_before + time.time() - t_start
        return {"command": command, "trainer": "twin_ppo", "status": status, "backend": "twin", "task": cfg.task,
                "algo": cfg.algo, "seed": cfg.seed, "n_envs": cfg.envs, "config": asdict(cfg),
                "scenario": scenario.to_dict(), "init": init,
                "architecture": ARCHITECTURES[cfg.algo], "env_steps_done": state["env_step"],
                "episodes": state["episodes"],
                "train_success_last100": float(np.mean(state["successes"])) if state["successes"] else None,
                "wall_s": round(wall, 1), "steps_per_s": round(state["env_step"] / max(wall, 1e-9), 1),
                "device": str(device), "started_utc": state["started_utc"], "git_commit": git_commit(),
                "versions": versions()}

    shape = (cfg.rollout, cfg.envs)
    done_here = 0
    try:
        while state["update"] < cfg.updates and (stop_after is None or done_here < stop_after):
            t_update = time.time()
            obs_buf = np.zeros(shape + obs.shape[1:], dtype=np.float32)
            actions_buf, logp_buf = np.zeros(shape, dtype=np.int64), np.zeros(shape, dtype=np.float32)
            rewards, dones, values = np.zeros(shape), np.zeros(shape), np.zeros(shape)
            policy.set_training_mode(False)
            for t in range(cfg.rollout):
                with torch.no_grad():
                    action, value, logp = policy(torch.as_tensor(obs, device=device))
                action = action.cpu().numpy()
                obs_buf[t], actions_buf[t], logp_buf[t] = obs, action, logp.cpu().numpy()
                values[t] = value.cpu().numpy().reshape(-1)
                obs, reward, terminated, truncated, infos = env.step(action)
                reward = reward.astype(np.float64)
                cut = np.flatnonzero(truncated & ~terminated)
                if len(cut):  # bootstrap a timeout with the value of where it stopped, as SB3 does
                    final = np.stack([infos["final_obs"][r] for r in cut])
                    with torch.no_grad():
                        tail = policy.predict_values(torch.as_tensor(final, device=device)).cpu().numpy()
                    reward[cut] += cfg.gamma * tail.reshape(-1)
                rewards[t], dones[t] = reward, terminated | truncated
                state["env_step"] += cfg.envs
                for r in np.flatnonzero(terminated | truncated):
                    outcome = OUTCOME_NAMES[int(infos["outcome"][r])] or "timeout"
                    state["episodes"] += 1
                    state["successes"] = (state["successes"] + [int(outcome == "arrived")])[-100:]
                    run.curve_writer.writerow([state["env_step"], state["episodes"],
                                               f"{float(infos['episode']['r'][r]):.4f}",
                                               int(infos["episode"]["l"][r]), outcome, int(outcome == "arrived"),
                                               f"{wall_before + time.time() - t_start:.1f}"])
                    state["curve_rows"] += 1
            with torch.no_grad():
                last = policy.predict_values(torch.as_tensor(obs, device=device)).cpu().numpy().reshape(-1)
            advantages = np.zeros(shape)
            running = np.zeros(cfg.envs)
            for t in reversed(range(cfg.rollout)):
                following = last if t == cfg.rollout - 1 else values[t + 1]
                going_on = 1.0 - dones[t]
                delta = rewards[t] + cfg.gamma * following * going_on - values[t]
                running = delta + cfg.gamma * cfg.gae_lambda * going_on * running
                advantages[t] = running
            returns = advantages + values
            stats = _update(policy, optimizer, shuffle, cfg, device, obs_buf.reshape(-1, *obs.shape[1:]),
                            actions_buf.reshape(-1), logp_buf.reshape(-1), advantages.reshape(-1),
                            returns.reshape(-1))
            state["update"] += 1
            rate = per_update / max(time.time() - t_update, 1e-9)
            run.update_writer.writerow([state["update"], state["env_step"], *(f"{stats[k]:.5f}" for k in
                                        ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction")),
                                        f"{rate:.1f}", f"{wall_before + time.time() - t_start:.1f}"])
            bar.update(per_update)
            if state["successes"]:
                bar.set_postfix(success=f"{np.mean(state['successes']):.0%}", ep=state["episodes"], refresh=False)
            done_here += 1
            if (state["update"] % cfg.checkpoint_every == 0 or state["update"] == cfg.updates
                    or done_here == stop_after):
                checkpoint()
    finally:
        bar.close()
        run.close()
    doc = describe("done" if state["update"] >= cfg.updates else
                   f"stopped after {state['update']} of {cfg.updates} updates (run it again to resume)")
    (run.out / "run.json").write_text(json.dumps(doc, indent=1) + "\n")
    policy.set_training_mode(False)
    export(policy.cpu(), run.out / "expert.json", algo=cfg.algo, task=cfg.task, meta={"training": doc})
    return doc


def _continues(saved: dict[str, Any], config: dict[str, Any]) -> bool:
    """Whether ``config`` goes on from a checkpoint of ``saved``: the same, or the same with more steps. The
    learning rate is constant, so a run extended after it ended equals the longer run from the start."""
    return {**saved, "steps": 0} == {**config, "steps": 0} and config["steps"] >= saved["steps"]


def _init_provenance(path: str) -> dict[str, Any]:
    """Where a warm start came from: its path and sha256, and its own training's command and status."""
    from mtd_ros.experts.model import resolve

    src = resolve(path)
    config = json.loads(src.read_text())
    weights = src.with_name(config.get("weights", src.with_suffix(".safetensors").name))
    training = config.get("training", {})
    return {"path": str(path), "weights_sha256": hashlib.sha256(weights.read_bytes()).hexdigest(),
            "command": training.get("command"), "status": training.get("status"),
            "shipped_from": config.get("shipped_from"), "env_steps_total": training.get("env_steps_total"),
            "evaluation": config.get("evaluation")}


def _update(policy: Any, optimizer: torch.optim.Optimizer, shuffle: np.random.Generator, cfg: PPOConfig,
            device: torch.device, obs: np.ndarray, actions: np.ndarray, logp_old: np.ndarray, advantages: np.ndarray,
            returns: np.ndarray) -> dict[str, float]:
    """``epochs`` passes of clipped PPO over the rollout in shuffled minibatches; the last pass's mean figures."""
    policy.set_training_mode(True)
    tensors = [torch.as_tensor(obs, device=device), torch.as_tensor(actions, device=device)]
    tensors += [torch.as_tensor(a, dtype=torch.float32, device=device) for a in (logp_old, advantages, returns)]
    n = len(actions)
    size = min(cfg.minibatch, n)
    for _ in range(cfg.epochs):
        figures: dict[str, list[float]] = {k: [] for k in ("policy_loss", "value_loss", "entropy", "approx_kl",
                                                           "clip_fraction")}
        order = torch.as_tensor(shuffle.permutation(n), device=device)
        for start in range(0, n, size):
            idx = order[start:start + size]
            o, a, old, adv, ret = (t[idx] for t in tensors)
            values, logp, entropy = policy.evaluate_actions(o, a)
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)
            log_ratio = logp - old
            ratio = log_ratio.exp()
            policy_loss = -torch.min(adv * ratio, adv * ratio.clamp(1 - cfg.clip, 1 + cfg.clip)).mean()
            value_loss = F.mse_loss(values.reshape(-1), ret)
            loss = policy_loss - cfg.ent_coef * entropy.mean() + cfg.vf_coef * value_loss
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(policy.parameters(), cfg.max_grad_norm)
            optimizer.step()
            with torch.no_grad():
                figures["policy_loss"].append(float(policy_loss))
                figures["value_loss"].append(float(value_loss))
                figures["entropy"].append(float(entropy.mean()))
                figures["approx_kl"].append(float(((ratio - 1) - log_ratio).mean()))
                figures["clip_fraction"].append(float(((ratio - 1).abs() > cfg.clip).float().mean()))
    policy.set_training_mode(False)
    return {k: float(np.mean(v)) for k, v in figures.items()}
