"""Decision latency of the ``gpt`` policy against HuggingFace's DecisionTransformerModel, side by side.

    .venv/bin/python bench/gpt_latency.py --episodes 10
    .venv/bin/pip install -e ".[bench]"      # transformers, for the HF side

Batch 1, one CPU thread, the 1.2M preset (6 x 128, 4 heads), K = 30, over the steps
of real episodes: the ``gpt`` policy drives them in-process (``--checkpoint``, else
a randomly initialised 1.2M model: latency does not depend on the weights), its
observations are recorded, then replayed step by step, round robin, to each
implementation, so that all see the same load:

- ``gpt`` (fast): the policy's ``act`` (cached keys / values; after each answer ``prepare``
  recomputes, off the decision's latency, the keys and values of a window that will slide,
  as ``mtd-decide`` calls it; its time is printed on its own row);
- ``gpt recompute``: the same policy with ``fast=false`` (``GPT.forward`` over the window each step);
- ``hf``: ``DecisionTransformerModel`` of the same size and context, called as its
  example ``get_action`` does (window left-padded to K with an attention mask),
  normalisation and argmax included.

Prints p50 / p99 / mean per implementation (wall clock, and the thread's CPU time,
which other jobs on a shared machine inflate less), the fast path before and after the
slide, and the ratios to HF.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from mtd_ros.core.scenario import ScenarioConfig
from mtd_ros.core.tasks import TASKS
from mtd_ros.gpt import checkpoint
from mtd_ros.gpt.inputs import StateEncoder
from mtd_ros.gpt.model import GPT, preset
from mtd_ros.gpt.policy import GPTPolicy
from mtd_ros.sim.simulation import Simulation, episode_plan


def random_checkpoint(folder: Path, vehicles: int) -> Path:
    torch.manual_seed(0)
    model = GPT(preset("1.2M", state_dim=vehicles * 11))
    return checkpoint.save(model, folder / "gpt.json", preset="1.2M", vehicles_count=vehicles,
                           meta={"target_returns": {t: 10.5 for t in TASKS}})


def record(policy: GPTPolicy, episodes: int, seed: int) -> list[list]:
    sim = Simulation(ScenarioConfig(vehicles_count=policy.checkpoint.vehicles_count))
    out = []
    for spec in episode_plan(TASKS, episodes, seed):
        policy.reset(spec.task, spec.seed)
        obs, steps = sim.start(spec.episode, spec.task, spec.seed), []
        while not obs.done:
            steps.append(obs)
            obs = sim.step(policy.act(obs))
        out.append(steps)
    return out


class HFDecider:
    """HF's DecisionTransformerModel, used as in its example ``get_action``."""

    def __init__(self, state_dim: int, hidden: int, layers: int, heads: int, K: int, targets: dict[str, float],
                 inputs: str = "observation") -> None:
        from transformers import DecisionTransformerConfig, DecisionTransformerModel

        config = DecisionTransformerConfig(state_dim=state_dim, act_dim=3, hidden_size=hidden, n_layer=layers,
                                           n_head=heads, n_inner=4 * hidden, max_ep_len=64, action_tanh=False,
                                           n_positions=1024)
        self.model = DecisionTransformerModel(config).eval()
        self.K, self.targets, self.state_dim = K, targets, state_dim
        self.encode = StateEncoder(inputs)  # the same state our side computes

    def reset(self, task: str) -> None:
        self.states, self.actions, self.rtg, self.timesteps = [], [], [self.targets[task]], []

    def act(self, obs) -> int:
        if self.states:
            self.rtg.append(self.rtg[-1] - obs.reward)
        self.states.append(self.encode(obs.matrix, obs.task))
        self.actions.append(np.zeros(3, np.float32))
        self.timesteps.append(obs.step)
        K, n = self.K, min(len(self.states), self.K)
        pad = K - n
        states = torch.zeros(1, K, self.state_dim)
        states[0, pad:] = torch.from_numpy(np.stack(self.states[-n:]))
        actions = torch.zeros(1, K, 3)
        actions[0, pad:] = torch.from_numpy(np.stack(self.actions[-n:]))
        rtg = torch.zeros(1, K, 1)
        rtg[0, pad:, 0] = torch.tensor(self.rtg[-n:]) / 10.0
        timesteps = torch.zeros(1, K, dtype=torch.long)
        timesteps[0, pad:] = torch.tensor(self.timesteps[-n:])
        mask = torch.cat([torch.zeros(pad), torch.ones(n)]).to(torch.long)[None]
        with torch.inference_mode():
            _, action_preds, _ = self.model(states=states, actions=actions, rewards=None, returns_to_go=rtg,
                                            timesteps=timesteps, attention_mask=mask, return_dict=False)
        a = int(action_preds[0, -1].argmax())
        self.actions[-1][a] = 1.0
        return a

    def num_params(self) -> int:
        return sum(p.numel() for p in self.model.parameters())


def stats(ms: list[float]) -> dict[str, float]:
    x = np.asarray(ms)
    return {"n": int(len(x)), "p50": float(np.percentile(x, 50)), "p99": float(np.percentile(x, 99)),
            "mean": float(x.mean())}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", help="a 1.2M gpt.json (default: a random 1.2M model)")
    parser.add_argument("--episodes", type=int, default=10, help="episodes per task")
    parser.add_argument("--seed", type=int, default=500)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--alone", action="store_true",
                        help="replay to the fast policy alone: nothing runs between its decisions, so its weights stay "
                             "in the CPU caches (the best case; the default round robin is the fair comparison)")
    parser.add_argument("--json", help="write the figures to this file")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    with tempfile.TemporaryDirectory() as tmp:
        path = args.checkpoint or str(random_checkpoint(Path(tmp), ScenarioConfig().vehicles_count))
        fast = GPTPolicy(checkpoint=path)
        slow = GPTPolicy(checkpoint=path, fast=False)
    c = fast.config
    print(f"model: {c.n_layer} layers x {c.n_embd}, {c.n_head} heads, layout {c.layout}, K = {c.context}, "
          f"{fast.model.num_params():,} parameters; {args.threads} thread(s)")
    episodes = record(fast, args.episodes, args.seed)
    print(f"{len(episodes)} episodes, {sum(map(len, episodes))} steps recorded")
    hf = None
    if not args.alone:
        try:
            hf = HFDecider(c.state_dim, c.n_embd, c.n_layer, c.n_head, c.context, fast.targets, c.inputs)
            print(f"HF DecisionTransformerModel: {hf.num_params():,} parameters")
        except ImportError:
            print("transformers is not installed: no HF side (pip install -e '.[bench]')")
    sides = {"gpt": fast} if args.alone else {"gpt": fast, "gpt recompute": slow, **({"hf": hf} if hf else {})}
    times: dict[str, list[float]] = {k: [] for k in sides}
    cpu: dict[str, list[float]] = {k: [] for k in sides}
    before, after, between = [], [], []
    for steps in episodes:
        for side in sides.values():
            side.reset(steps[0].task, steps[0].seed) if side is not hf else side.reset(steps[0].task)
        for obs in steps:
            for name, side in sides.items():
                t0, c0 = time.perf_counter(), time.thread_time()
                side.act(obs)
                ms = (time.perf_counter() - t0) * 1e3
                cpu[name].append((time.thread_time() - c0) * 1e3)
                times[name].append(ms)
                if name == "gpt":
                    (before if obs.step < c.context else after).append(ms)
                    t0 = time.perf_counter()
                    side.prepare()  # as mtd-decide calls it: after the answer, off the decision's latency
                    between.append((time.perf_counter() - t0) * 1e3)
    figures = {name: stats(ms) for name, ms in times.items()}
    figures.update({f"{name} (thread cpu time)": stats(ms) for name, ms in cpu.items()})
    figures["gpt, steps < K (cached)"] = stats(before)
    if after:
        figures["gpt, steps >= K (window slid)"] = stats(after)
    figures["gpt prepare, between decisions"] = stats(between)
    print(f"{'':<34} {'steps':>6} {'p50 ms':>8} {'p99 ms':>8} {'mean ms':>8}")
    for name, s in figures.items():
        print(f"{name:<34} {s['n']:>6} {s['p50']:8.3f} {s['p99']:8.3f} {s['mean']:8.3f}")
    if hf:
        for name in ("gpt", "gpt recompute", "gpt (thread cpu time)", "gpt recompute (thread cpu time)"):
            ref = figures["hf (thread cpu time)" if "cpu" in name else "hf"]
            print(f"HF / {name}: p50 {ref['p50'] / figures[name]['p50']:.2f}x, "
                  f"p99 {ref['p99'] / figures[name]['p99']:.2f}x")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
