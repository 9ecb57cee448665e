"""Record episodes in-process (no ROS, no bag) straight into ``Episode`` objects: small datasets for tests and sweeps.

The episodes are those ``mtd evaluate`` runs (episode ``i`` of every task on seed
``seed + i``); a ``teacher`` policy, if given, labels every visited state without
driving (``Episode.teacher``), as the simulator node's teacher topic does.
"""

from __future__ import annotations

from typing import Iterable

import numpy as np

from mtd_ros.data.dataset import Episode
from mtd_ros.env import ScenarioConfig
from mtd_ros.evaluation import PolicySpec
from mtd_ros.simulation import Simulation, episode_plan
from mtd_ros.tasks import TASKS


def record_episodes(policy: PolicySpec | str, tasks: Iterable[str] = TASKS, episodes: int = 10, seed: int = 0,
                    config: ScenarioConfig | None = None, teacher: PolicySpec | str | None = None) -> list[Episode]:
    policy = PolicySpec.parse(policy) if isinstance(policy, str) else policy
    teacher = PolicySpec.parse(teacher) if isinstance(teacher, str) else teacher
    sim = Simulation(config or ScenarioConfig())
    driver = policy.build(sim)
    labeller = teacher.build(sim) if teacher else None
    out = []
    for spec in episode_plan(tuple(tasks), episodes, seed):
        driver.reset(spec.task, spec.seed)
        if labeller:
            labeller.reset(spec.task, spec.seed)
        obs = sim.start(spec.episode, spec.task, spec.seed)
        matrices, actions, rewards, labels = [], [], [], []
        while not obs.done:
            matrices.append(obs.matrix.astype(np.float32))
            if labeller:
                labels.append(int(labeller.act(obs)))
            actions.append(int(driver.act(obs)))
            obs = sim.step(actions[-1])
            rewards.append(obs.reward)
        out.append(Episode(spec.task, spec.seed, spec.episode, policy.label, str(obs.outcome), np.stack(matrices),
                           np.asarray(actions, np.int8), np.asarray(rewards, np.float32),
                           np.asarray(labels, np.int8) if labeller else None, source=f"inprocess:{policy.label}"))
    return out
