"""Episodes recorded in-process: the twin of a lockstep collect run, without ROS.

The driving policy chooses the states; a teacher (any policy spec, the oracle
included) labels each of them, exactly as the simulator node's teacher does.
With ``beta`` the teacher's own action is executed instead of the driver's with
that probability (a DAgger round's mixture). What comes out is the same
``Episode`` the bag reader makes, so every learner reads one format.

The experiments' labels (``mtd_ros.research``: counterfactual outcomes, shield labels)
plug in as ``StateLabels``: computed at every live state before the driver acts, they
add optional step arrays of the dataset format and may change what is executed.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any, Callable, Iterable, Protocol, Sequence

import numpy as np
from tqdm import tqdm

from mtd_ros.core.scenario import ScenarioConfig
from mtd_ros.core.tasks import TASKS
from mtd_ros.data.dataset import Episode
from mtd_ros.policies.base import PolicySpec
from mtd_ros.policies.teacher import Teacher
from mtd_ros.sim.simulation import Simulation, episode_plan


class StateLabels(Protocol):
    """Labels of every live state (one step array each, of ``Episode``'s optional fields), and a say in the
    action executed there."""

    def __call__(self, sim: Simulation) -> dict[str, np.ndarray]: ...

    def execute(self, action: int, labels: dict[str, np.ndarray]) -> int: ...


LabelsFactory = Callable[[Simulation], StateLabels]


def labels_from_spec(spec: dict[str, Any]) -> LabelsFactory:
    """``{"factory": "module:name", **settings}`` (as ``record.json`` holds it) -> a factory of the labels."""
    module, _, name = spec["factory"].partition(":")
    factory = getattr(import_module(module), name)
    settings = {k: v for k, v in spec.items() if k != "factory"}
    return lambda sim: factory(sim, **settings)


def record_episodes(policy: PolicySpec | str, tasks: Iterable[str] = TASKS, episodes: int = 10, seed: int = 0,
                    config: ScenarioConfig | None = None, teacher: PolicySpec | str | None = None,
                    beta: float = 0.0, progress: bool = False,
                    labels: Sequence[LabelsFactory] = ()) -> list[Episode]:
    """``episodes`` per task (seeds ``seed..``, as ``episode_plan``) driven by ``policy``, labelled by ``teacher``
    and, at every state, by each of ``labels`` (in order, before the driver acts)."""
    if not 0.0 <= beta <= 1.0:
        raise ValueError(f"beta is a probability, got {beta}")
    if beta and teacher is None:
        raise ValueError("beta mixes in the teacher's actions: give a teacher")
    policy = PolicySpec.parse(policy) if isinstance(policy, str) else policy
    sim = Simulation(config or ScenarioConfig())
    driver = policy.build(sim)
    labeller = Teacher(teacher, sim) if teacher is not None else None
    per_state = [make(sim) for make in labels]
    rng = np.random.default_rng(seed)
    plan = episode_plan(tuple(tasks), episodes, seed)
    label = policy.label + (f" labelled by {labeller.name}" if labeller else "")
    out: list[Episode] = []
    for spec in tqdm(plan, desc=label, unit="ep", disable=not progress):
        driver.reset(spec.task, spec.seed)
        if labeller:
            labeller.reset(spec.task, spec.seed)
        obs = sim.start(spec.episode, spec.task, spec.seed)
        rows, actions, taught, rewards = [], [], [], []
        extra: dict[str, list[np.ndarray]] = {}
        while not obs.done:
            rows.append(obs.matrix)
            here = [state_labels(sim) for state_labels in per_state]
            for found in here:
                for name, value in found.items():
                    extra.setdefault(name, []).append(value)
            action = int(driver.act(obs))
            if labeller:
                taught.append(labeller.label(obs).action)
                if beta and rng.random() < beta:
                    action = taught[-1]
            for state_labels, found in zip(per_state, here):
                action = state_labels.execute(action, found)
            actions.append(action)
            obs = sim.step(action)
            rewards.append(obs.reward)
        out.append(Episode(spec.task, spec.seed, spec.episode, driver.name, str(obs.outcome),
                           np.asarray(rows, dtype=np.float32), np.asarray(actions, dtype=np.int8),
                           np.asarray(rewards, dtype=np.float32),
                           np.asarray(taught, dtype=np.int8) if labeller else None, "in-process",
                           **{name: np.asarray(values, dtype=np.int8) for name, values in extra.items()}))
    return out
