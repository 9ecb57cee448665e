"""Step the intersection one decision at a time, in the message vocabulary.

``Simulation`` is what both the in-process evaluator and the simulator node run, so
that a ROS run and an in-process run with the same plan give the same episodes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from mtd_ros.core.scenario import FEATURES, ScenarioConfig
from mtd_ros.core.tasks import check_action, check_task
from mtd_ros.wire.messages import SCHEMAS, Observation, episode_event_doc

if TYPE_CHECKING:
    from mtd_ros.sim.env import IntersectionTaskEnv


@dataclass(frozen=True)
class EpisodeSpec:
    episode: int
    task: str
    seed: int


def episode_plan(tasks: list[str] | tuple[str, ...], episodes: int, seed: int) -> list[EpisodeSpec]:
    """``episodes`` per task, tasks interleaved; episode ``i`` of every task uses seed ``seed + i``."""
    for task in tasks:
        check_task(task)
    if episodes < 0 or seed < 0:
        raise ValueError(f"episodes and seed must be non-negative, got {episodes}, {seed}")
    plan = []
    for i in range(episodes):
        for task in tasks:
            plan.append(EpisodeSpec(episode=len(plan), task=task, seed=seed + i))
    return plan


def start_event(spec: EpisodeSpec, config: ScenarioConfig, mode: str, teacher: str | None) -> dict:
    """The episode's start event: it says under what the episode runs, so that a bag describes its data."""
    from mtd_ros.core.provenance import code_identity

    return episode_event_doc("start", spec.episode, spec.task, spec.seed, scenario=config.to_dict(),
                             code=code_identity(), schemas=list(SCHEMAS), mode=mode, teacher=teacher)


class Simulation:
    """One env per task, reused across episodes; ``start`` then ``step`` until ``done``.

    highway-env is imported when the first env is made (``prepare``, or the first
    ``start``), so that a node can set up its topics first and discovery runs meanwhile.
    """

    def __init__(self, config: ScenarioConfig | None = None) -> None:
        self.config = config or ScenarioConfig()
        self._envs: dict[str, IntersectionTaskEnv] = {}
        self.env: IntersectionTaskEnv | None = None
        self.spec: EpisodeSpec | None = None
        self.step_index = 0
        self.ret = 0.0
        self.outcome: str | None = None
        self.background_crashes = 0

    def _env_for(self, task: str) -> IntersectionTaskEnv:
        if task not in self._envs:
            from mtd_ros.sim.env import make_env

            self._envs[task] = make_env(task, self.config)
        return self._envs[task]

    def prepare(self, tasks: list[str] | tuple[str, ...]) -> None:
        """Make the envs of ``tasks`` now, not at their first episode."""
        for task in tasks:
            self._env_for(check_task(task))

    def start(self, episode: int, task: str, seed: int) -> Observation:
        self.spec = EpisodeSpec(episode, check_task(task), int(seed))
        self.env = self._env_for(task)
        matrix, _ = self.env.reset(seed=int(seed))
        self.step_index, self.ret, self.outcome, self.background_crashes = 0, 0.0, None, 0
        return self._observation(matrix, 0.0)

    def step(self, action: int, fallback: bool = False) -> Observation:
        """Execute ``action`` (``fallback``: it is the safe fallback, not a decision) for one decision period."""
        if self.env is None or self.outcome is not None:
            raise RuntimeError("start an episode before stepping it, and do not step a finished one")
        action = check_action(int(action))
        matrix, reward, terminated, truncated, info = self.env.step(action)
        self.step_index += 1
        self.ret += float(reward)
        self.background_crashes = info["background_crashes"]
        if terminated or truncated:
            self.outcome = info["outcome"] or "timeout"
        return self._observation(matrix, float(reward), action, fallback)

    def branch(self) -> "Simulation":
        """This episode, as it stands, on a deep copy of the live env: stepping the copy leaves this one untouched
        (the env is deterministic, so the copy plays what this one would)."""
        import copy

        if self.env is None or self.spec is None:
            raise RuntimeError("start an episode before branching it")
        clone = Simulation.around(copy.deepcopy(self.env), self.spec, self.step_index, self.config)
        clone.ret, clone.outcome, clone.background_crashes = self.ret, self.outcome, self.background_crashes
        return clone

    @classmethod
    def around(cls, env: "IntersectionTaskEnv", spec: EpisodeSpec, step_index: int,
               config: ScenarioConfig) -> "Simulation":
        """A simulation of episode ``spec`` that goes on from ``env`` as it stands, at decision ``step_index``."""
        sim = cls(config)
        sim.env, sim._envs, sim.spec, sim.step_index = env, {spec.task: env}, spec, int(step_index)
        return sim

    def end(self, outcome: str) -> None:
        """End the running episode from outside (a decision that never came)."""
        self.outcome = outcome

    def _observation(self, matrix: np.ndarray, reward: float, executed: int | None = None,
                     fallback: bool = False) -> Observation:
        assert self.spec is not None and self.env is not None
        return Observation(
            episode=self.spec.episode,
            step=self.step_index,
            task=self.spec.task,
            seed=self.spec.seed,
            features=FEATURES,
            matrix=np.asarray(matrix, dtype=np.float64),
            reward=reward,
            done=self.outcome is not None,
            outcome=self.outcome,
            stamp=float(self.env.time),
            executed=executed,
            fallback=fallback,
        )
def split_episodes(episodes: int, seed: int, pairs: int) -> list[tuple[int, int]]:
    """(episodes per task, first seed) of each pair: contiguous seed ranges that together are ``seed..``."""
    base, extra = divmod(episodes, pairs)
    out, first = [], seed
    for i in range(pairs):
        n = base + (i < extra)
        if n:
            out.append((n, first))
        first += n
    return out
