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
from mtd_ros.core.tasks import TASKS, check_action
from mtd_ros.data.dataset import Episode
from mtd_ros.policies.base import Policy, PolicySpec
from mtd_ros.policies.teacher import Teacher
from mtd_ros.sim.simulation import EpisodeSpec, Simulation, episode_plan
from mtd_ros.wire.messages import Observation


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
                    labels: Sequence[LabelsFactory] = (), backend: str = "highway",
                    batch: int | None = None) -> list[Episode]:
    """``episodes`` per task (seeds ``seed..``, as ``episode_plan``) driven by ``policy``, labelled by ``teacher``
    and, at every state, by each of ``labels`` (in order, before the driver acts).

    ``backend="twin"``: the episodes are the twin's, ``batch`` at once (``record_twin``)."""
    if not 0.0 <= beta <= 1.0:
        raise ValueError(f"beta is a probability, got {beta}")
    if beta and teacher is None:
        raise ValueError("beta mixes in the teacher's actions: give a teacher")
    if backend != "highway":
        from mtd_ros.eval.twin_eval import check_backend

        check_backend(backend)
        if labels:
            raise ValueError("state labels (counterfactual outcomes, shield labels) play on copies of highway-env's "
                             "state, which the twin does not have: record them with --backend highway")
        return record_twin(policy, tasks, episodes, seed, config, teacher, beta, progress, batch)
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


class _Recorded:
    """A twin row's player for ``record_twin``: the driver, the teacher's labels, the beta mixture."""

    def __init__(self, driver: Policy, teacher: Policy | None, beta: float) -> None:
        self.driver, self.teacher, self.beta = driver, teacher, beta
        self.spec: EpisodeSpec | None = None
        self.rng = np.random.default_rng(0)
        self.rows: list[np.ndarray] = []
        self.actions: list[int] = []
        self.taught: list[int] = []
        self.rewards: list[float] = []

    def start(self, spec: EpisodeSpec) -> None:
        self.spec, self.rows, self.actions, self.taught, self.rewards = spec, [], [], [], []
        self.rng = np.random.default_rng([spec.seed, TASKS.index(spec.task)])
        self.driver.reset(spec.task, spec.seed)
        if self.teacher is not None:
            self.teacher.reset(spec.task, spec.seed)

    def act(self, obs: Observation) -> int:
        if obs.step:
            self.rewards.append(obs.reward)
        self.rows.append(obs.matrix)
        action = check_action(int(self.driver.act(obs)))
        if self.teacher is not None:
            self.taught.append(check_action(int(self.teacher.act(obs))))
            if self.beta and self.rng.random() < self.beta:
                action = self.taught[-1]
        self.actions.append(action)
        return action

    def finish(self, obs: Observation, background_crashes: int) -> Episode:
        assert self.spec is not None
        self.rewards.append(obs.reward)
        return Episode(self.spec.task, self.spec.seed, self.spec.episode, self.driver.name, str(obs.outcome),
                       np.asarray(self.rows, dtype=np.float32), np.asarray(self.actions, dtype=np.int8),
                       np.asarray(self.rewards, dtype=np.float32),
                       np.asarray(self.taught, dtype=np.int8) if self.teacher is not None else None, "twin")


def record_twin(policy: PolicySpec | str, tasks: Iterable[str] = TASKS, episodes: int = 10, seed: int = 0,
                config: ScenarioConfig | None = None, teacher: PolicySpec | str | None = None, beta: float = 0.0,
                progress: bool = False, batch: int | None = None) -> list[Episode]:
    """``record_episodes`` on the twin: ``batch`` episodes at once (default ``min(64, episodes in the plan)``), one
    driver (and teacher) per row; the beta mixture draws from each episode's own stream (its seed and task), so an
    episode is the same whatever the batch and the chunk. A driver or teacher that reads highway-env's state is
    refused."""
    from mtd_ros.eval.twin_eval import batch_size, check_twin_policy, play, twin_policy

    config = config or ScenarioConfig()
    check_twin_policy(policy, "policy")
    if teacher is not None:
        check_twin_policy(teacher, "teacher")
    plan = episode_plan(tuple(tasks), episodes, seed)
    players = [_Recorded(twin_policy(policy, config), None if teacher is None else twin_policy(teacher, config), beta)
               for _ in range(batch_size(batch, len(plan)))]
    bar = tqdm(total=len(plan), desc="record (twin)", unit="ep", disable=not progress)
    out = play(plan, players, config, done=bar.update)
    bar.close()
    return out
