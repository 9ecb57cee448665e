"""Decision latency of the shipped ``gpt`` policy, its whole decision and its model alone, against HuggingFace's
DecisionTransformerModel side by side; and what its check (``gpt:check=imagined``) costs.

    .venv/bin/python bench/gpt_latency.py --episodes 3
    .venv/bin/pip install -e ".[bench]"      # transformers (the pinned version), for the HF side

Batch 1, one CPU thread, over the steps of real episodes: the shipped ``gpt`` policy
(``--checkpoint``, else ``mtd_ros/gpt/shipped/gpt.json``; ``--random``: a randomly initialised
1.2M model that sees the observation only) drives them in-process, its observations are
recorded, then replayed step by step, round robin, to each side, so that all see the same load:

- ``gpt``: what a user runs, the policy's whole ``act``: the state (the observation normalised
  and, for the shipped model, ``rule_map``'s assessment of it), the cached model step and the
  choice; after each answer ``prepare`` recomputes, off the decision's latency, the keys and
  values of a window that will slide, as ``mtd-decide`` calls it (its time is its own row);
- ``gpt model alone``: the same policy given each step's state computed beforehand (the network
  and its cache); ``assessment alone``: the state encoder by itself;
- ``gpt recompute``: the policy with ``fast=false`` (``GPT.forward`` over the window each step);
- ``hf``: ``DecisionTransformerModel`` of the same size and context, called as its example
  ``get_action`` does (window left-padded to K with an attention mask), normalisation and argmax
  included, on the same state encoder (``hf``) or the states computed beforehand (``hf model alone``);
  the ``transformers`` version is printed (``pyproject.toml``'s ``bench`` extra pins it: 5.x is
  several times slower here than 4.x, so a ratio is only meaningful with the version named);
- ``gpt:check=imagined``: the policy with its check, on the first ``--check-episodes`` episodes of
  each task, after the others: per decision, and per checked decision (where the check plays its
  futures; elsewhere it costs nothing more).

Prints p50 / p99 / mean per side (wall clock, and the thread's CPU time, which other jobs on a
shared machine inflate less), the fast path before and after the slide, and the ratios to HF.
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
from mtd_ros.gpt.policy import SHIPPED_CHECKPOINT, GPTPolicy
from mtd_ros.sim.simulation import Simulation, episode_plan


def random_checkpoint(folder: Path, vehicles: int) -> Path:
    torch.manual_seed(0)
    model = GPT(preset("1.2M", state_dim=vehicles * 11))
    return checkpoint.save(model, folder / "gpt.json", preset="1.2M", vehicles_count=vehicles,
                           meta={"target_returns": {t: 10.5 for t in TASKS}})


def transformers_version() -> str | None:
    try:
        import transformers
    except ImportError:
        return None
    return transformers.__version__


class Precomputed:
    """A state encoder's stand-in that returns each recorded observation's state computed beforehand, so that a
    side times its model alone."""

    def __init__(self, encoder: StateEncoder, episodes: list[list]) -> None:
        self.states = {id(obs.matrix): encoder(obs.matrix, obs.task) for steps in episodes for obs in steps}

    def __call__(self, matrix: np.ndarray, task: str) -> np.ndarray:
        return self.states[id(matrix)]


class EncoderSide:
    """The state encoder alone, as a side: ``act`` encodes the observation."""

    def __init__(self, encoder: StateEncoder) -> None:
        self.encoder = encoder

    def reset(self, task: str, seed: int = 0) -> None:
        pass

    def act(self, obs) -> int:
        self.encoder(obs.matrix, obs.task)
        return 0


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

    def reset(self, task: str, seed: int = 0) -> None:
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
    parser.add_argument("--checkpoint", help="a gpt.json (default: the shipped checkpoint)")
    parser.add_argument("--random", action="store_true",
                        help="a randomly initialised 1.2M model on the observation alone instead of a checkpoint")
    parser.add_argument("--episodes", type=int, default=10, help="episodes per task")
    parser.add_argument("--check-episodes", type=int, default=1,
                        help="episodes per task replayed to gpt:check=imagined (0: none)")
    parser.add_argument("--seed", type=int, default=500)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--alone", action="store_true",
                        help="replay to the fast policy alone: nothing runs between its decisions, so its weights stay "
                             "in the CPU caches (the best case; the default round robin is the fair comparison)")
    parser.add_argument("--json", help="write the figures to this file")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    with tempfile.TemporaryDirectory() as tmp:
        if args.random:
            path = str(random_checkpoint(Path(tmp), ScenarioConfig().vehicles_count))
        else:
            path = args.checkpoint or str(SHIPPED_CHECKPOINT)
        fast = GPTPolicy(checkpoint=path)
        alone = GPTPolicy(checkpoint=path)
        slow = GPTPolicy(checkpoint=path, fast=False)
        checked = GPTPolicy(checkpoint=path, check="imagined") if args.check_episodes > 0 and not args.alone else None
    c = fast.config
    version = transformers_version()
    print(f"model: {c.n_layer} layers x {c.n_embd}, {c.n_head} heads, layout {c.layout}, K = {c.context}, "
          f"inputs {c.inputs}, {fast.model.num_params():,} parameters; {args.threads} thread(s); "
          f"transformers {version or 'not installed'}")
    episodes = record(fast, args.episodes, args.seed)
    print(f"{len(episodes)} episodes, {sum(map(len, episodes))} steps recorded")
    encoder = StateEncoder(c.inputs)
    alone._encoder = Precomputed(encoder, episodes)
    hf = hf_alone = None
    if not args.alone and version is not None:
        hf = HFDecider(c.state_dim, c.n_embd, c.n_layer, c.n_head, c.context, fast.targets, c.inputs)
        hf_alone = HFDecider(c.state_dim, c.n_embd, c.n_layer, c.n_head, c.context, fast.targets, c.inputs)
        hf_alone.encode = alone._encoder
        hf_alone.model.load_state_dict(hf.model.state_dict())
        print(f"HF DecisionTransformerModel (transformers {version}): {hf.num_params():,} parameters")
    elif not args.alone:
        print("transformers is not installed: no HF side (pip install -e '.[bench]')")
    sides = {"gpt": fast} if args.alone else {
        "gpt": fast, "gpt model alone": alone, "assessment alone": EncoderSide(StateEncoder(c.inputs)),
        "gpt recompute": slow, **({"hf": hf, "hf model alone": hf_alone} if hf else {})}
    times: dict[str, list[float]] = {k: [] for k in sides}
    cpu: dict[str, list[float]] = {k: [] for k in sides}
    before, after, between = [], [], []
    for steps in episodes:
        for side in sides.values():
            side.reset(steps[0].task, steps[0].seed)
        for obs in steps:
            for name, side in sides.items():
                t0, c0 = time.perf_counter(), time.thread_time()
                side.act(obs)
                ms = (time.perf_counter() - t0) * 1e3
                cpu[name].append((time.thread_time() - c0) * 1e3)
                times[name].append(ms)
                if name in ("gpt", "gpt model alone"):
                    if name == "gpt":
                        (before if obs.step < c.context else after).append(ms)
                    t0 = time.perf_counter()
                    side.prepare()  # as mtd-decide calls it: after the answer, off the decision's latency
                    if name == "gpt":
                        between.append((time.perf_counter() - t0) * 1e3)
    figures = {name: stats(ms) for name, ms in times.items()}
    figures.update({f"{name} (thread cpu time)": stats(ms) for name, ms in cpu.items()})
    figures["gpt, steps < K (cached)"] = stats(before)
    if after:
        figures["gpt, steps >= K (window slid)"] = stats(after)
    figures["gpt prepare, between decisions"] = stats(between)
    if checked is not None:
        every, at_check = [], []
        for steps in episodes[:args.check_episodes * len(TASKS)]:
            checked.reset(steps[0].task, steps[0].seed)
            for obs in steps:
                count = checked.check.checked
                t0 = time.perf_counter()
                checked.act(obs)
                ms = (time.perf_counter() - t0) * 1e3
                checked.prepare()
                every.append(ms)
                if checked.check.checked > count:
                    at_check.append(ms)
        figures["gpt:check=imagined, per decision"] = stats(every)
        if at_check:
            figures["gpt:check=imagined, per checked decision"] = stats(at_check)
    print(f"{'':<42} {'steps':>6} {'p50 ms':>8} {'p99 ms':>8} {'mean ms':>8}")
    for name, s in figures.items():
        print(f"{name:<42} {s['n']:>6} {s['p50']:8.3f} {s['p99']:8.3f} {s['mean']:8.3f}")
    if hf:
        for name, ref in (("gpt", "hf"), ("gpt model alone", "hf model alone"), ("gpt recompute", "hf"),
                          ("gpt (thread cpu time)", "hf (thread cpu time)")):
            print(f"{ref} / {name} (transformers {version}): p50 {figures[ref]['p50'] / figures[name]['p50']:.2f}x, "
                  f"p99 {figures[ref]['p99'] / figures[name]['p99']:.2f}x")
    if args.json:
        doc = {**figures, "about": {"transformers": version, "inputs": c.inputs, "checkpoint": path,
                                    "steps": sum(map(len, episodes)), "threads": args.threads}}
        Path(args.json).write_text(json.dumps(doc, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
