"""``mtd dataset relabel``: a dataset labelled again after the fact by a memoryless teacher, with its action
probabilities at every step (what distillation learns from: ``mtd research train-soft-labels``).

A teacher that decides from one observation at a time (the PPO experts, the rules) labels a recorded state exactly
as it would have labelled it live, so no simulator is needed: one batched pass of its network per task, seconds
for tens of thousands of steps (a rule: one decision per step, minutes), over any dataset (bags built by ``mtd
dataset build`` or recorded in-process). Every step's ``teacher`` becomes the argmax of its ``teacher_probs``; the
executed actions, rewards and outcomes stay what they were.

A teacher that reads the simulator (``sampled``, ``oracle``) cannot label an observation alone. For it the
episodes are replayed: each is started again from its task and seed and driven by its executed actions (the env is
deterministic, so every observation must come back as recorded, and a replay that does not fails), and the teacher
labels each state as it stands. That costs what the teacher costs live (``sampled``: seconds an episode).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mtd_ros.core.provenance import file_sha256
from mtd_ros.core.scenario import ScenarioConfig
from mtd_ros.core.tasks import TASKS
from mtd_ros.data.dataset import Dataset, DatasetError
from mtd_ros.policies import PolicyError, make_policy, needs_simulator
from mtd_ros.policies.base import PolicySpec


def relabel(data: Dataset, teacher: str, source: str = "", command: str | None = None) -> Dataset:
    """``data`` with every step labelled by ``teacher``: a policy spec whose policy has ``action_probs``, or one that
    reads the simulator (its one-hot labels on the replayed episodes, ``replayed_labels``)."""
    spec = PolicySpec.parse(teacher)
    scenario = ScenarioConfig.from_dict(data.manifest.get("scenario") or {})
    a = data.arrays
    if needs_simulator(spec.name):
        policy, probs = replayed_labels(data, spec, scenario)
    else:
        policy = make_policy(spec.name, scenario=scenario, **spec.params)
        if not hasattr(policy, "action_probs"):
            raise PolicyError(f"teacher {teacher!r} gives no action probabilities for recorded observations: "
                              "relabelling after the fact needs a memoryless teacher with action_probs (expert, "
                              "rule, rule_map) or one that reads the simulator (sampled, oracle)")
        step_task = np.repeat(a["episode_task"], a["episode_length"])
        probs = np.zeros((data.steps, 3), np.float32)
        for k, task in enumerate(TASKS):
            rows = np.flatnonzero(step_task == k)
            if len(rows):
                probs[rows] = policy.action_probs(task, a["obs"][rows])
    arrays = {**a, "teacher": probs.argmax(1).astype(np.int8), "teacher_probs": probs}
    checkpoints = {str(p): file_sha256(p) for p in getattr(policy, "checkpoints", []) if Path(p).is_file()}
    manifest = {k: v for k, v in data.manifest.items() if k not in ("counts", "data_sha256")}
    manifest["relabel"] = {"teacher": spec.label, "policy": policy.name, "checkpoints": checkpoints,
                           "source": source, "source_data_sha256": data.manifest.get("data_sha256"),
                           "command": command}
    out = Dataset(arrays, manifest)
    out.check()
    out.manifest["counts"] = out.counts()
    return out


def replayed_labels(data: Dataset, spec: PolicySpec, scenario: ScenarioConfig) -> tuple[Any, np.ndarray]:
    """A simulator teacher's one-hot labels for every step of ``data``, each episode replayed from its seed by its
    executed actions; raises DatasetError where a replayed observation is not the recorded one."""
    from tqdm import tqdm

    from mtd_ros.sim.simulation import Simulation

    sim = Simulation(scenario)
    policy = spec.build(sim)
    a = data.arrays
    probs = np.zeros((data.steps, 3), np.float32)
    for i in tqdm(range(data.episodes), desc=f"{spec.label} labels (replayed)", unit="ep", leave=False):
        s = data.episode_slice(i)
        task, seed = TASKS[int(a["episode_task"][i])], int(a["episode_seed"][i])
        obs = sim.start(i, task, seed)
        policy.reset(task, seed)
        for j, row in enumerate(range(s.start, s.stop)):
            if obs.done or not np.allclose(obs.matrix, a["obs"][row], atol=1e-4):
                raise DatasetError(f"episode {i} ({task}, seed {seed}) does not replay: step {j} differs from the "
                                   "recording (another scenario or code version?); a simulator teacher can only "
                                   "label episodes this env reproduces")
            probs[row, int(policy.act(obs))] = 1.0
            obs = sim.step(int(a["actions"][row]))
    return policy, probs
