"""The twin as a backend of the in-process evaluation (and of ``mtd dataset record``): the episode plan played on a
``TwinBatch``, B episodes at once, one policy instance per row.

Each row plays one episode of the plan at a time; when it ends, the row starts the next episode not yet played.
A twin episode depends on its seed and task only, and every policy is reset at the start of each of its episodes,
so the results are the same for any batch size. The policy sees the ``Observation`` messages that ``Simulation``
gives it on highway-env (the same features, matrix layout, stamps, rewards and outcomes); the episodes themselves
are the twin's, not highway-env's (the twin draws its traffic from its own random stream).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Generic, Protocol, TypeVar

import numpy as np

from mtd_ros.core.scenario import FEATURES, ScenarioConfig
from mtd_ros.core.tasks import TASKS, check_action
from mtd_ros.policies.base import Policy, PolicyError, PolicySpec, make_policy, needs_simulator
from mtd_ros.sim.simulation import EpisodeSpec
from mtd_ros.twin.batch import OUTCOME_NAMES, TwinBatch
from mtd_ros.wire.messages import Observation

BACKENDS: tuple[str, ...] = ("highway", "twin")
DEFAULT_BATCH = 64
IDLE = 1
PREPARE_AHEAD = 256
"""episodes of the plan set up together when a row needs its next one"""
"""the action of a row with no episode left to play (it plays its last episode again, unseen)"""

T = TypeVar("T")
T_co = TypeVar("T_co", covariant=True)


class Player(Protocol[T_co]):
    """What drives one row: told each episode's start, asked for each action, told its end (and gives the
    row's record of the episode)."""

    def start(self, spec: EpisodeSpec) -> None: ...

    def act(self, obs: Observation) -> int: ...

    def finish(self, obs: Observation, background_crashes: int) -> T_co: ...


def check_backend(backend: str) -> str:
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; backends: {', '.join(BACKENDS)}")
    return backend


def check_twin_policy(spec: PolicySpec | str, role: str = "policy") -> PolicySpec:
    """``spec``, parsed; ``PolicyError`` if it reads highway-env's state (``needs_simulator``: the oracle)."""
    spec = PolicySpec.parse(spec) if isinstance(spec, str) else spec
    if needs_simulator(spec.name):
        raise PolicyError(f"{role} {spec.name!r} reads highway-env's state (it needs the simulator), which the twin "
                          "does not have: run it with --backend highway")
    return spec


def twin_policy(spec: PolicySpec | str, config: ScenarioConfig, role: str = "policy") -> Policy:
    """A policy for twin episodes (one that reads highway-env's state is refused)."""
    spec = check_twin_policy(spec, role)
    return make_policy(spec.name, scenario=config, **spec.params)


def batch_size(batch: int | None, episodes: int) -> int:
    """Rows of the batch: ``batch`` (``min(DEFAULT_BATCH, episodes)`` when None), never more than ``episodes``."""
    if batch is not None and batch < 1:
        raise ValueError(f"--batch must be at least 1, got {batch}")
    return max(1, min(batch or DEFAULT_BATCH, episodes))


def play(plan: list[EpisodeSpec], players: list[Player[T]], config: ScenarioConfig | None = None,
         done: Callable[[], None] | None = None) -> list[T]:
    """Every episode of ``plan`` on the twin, one row per player (``len(players)`` rows, at most one per episode);
    the players' records in plan order. ``done`` is called as each episode ends."""
    config = config or ScenarioConfig()
    if not plan:
        return []
    rows = min(len(players), len(plan))
    if rows < 1:
        raise ValueError("play needs at least one player")
    twin = TwinBatch(rows, [spec.task for spec in plan[:rows]], config)
    playing: list[int | None] = list(range(rows))  # the plan index each row plays (None: none left)
    shown: list[EpisodeSpec] = list(plan[:rows])  # the episode each row's twin state is in
    steps = [0] * rows
    results: dict[int, T] = {}
    matrices = twin.reset([spec.seed for spec in shown])
    obs = [_observation(shown[r], 0, matrices[r], 0.0, False, None, float(twin.state.time[r]), None)
           for r in range(rows)]
    for r in range(rows):
        players[r].start(shown[r])
    following = rows
    while any(p is not None for p in playing):
        actions = np.full(rows, IDLE, dtype=np.int64)
        for r, index in enumerate(playing):
            if index is not None:
                actions[r] = check_action(int(players[r].act(obs[r])))
        step = twin.step(actions)
        info = twin.info()
        restart: list[int] = []
        for r in range(rows):
            outcome = OUTCOME_NAMES[int(step.outcome[r])]
            if playing[r] is None:
                if outcome is not None:
                    restart.append(r)
                continue
            steps[r] += 1
            obs[r] = _observation(shown[r], steps[r], step.obs[r], float(step.reward[r]), outcome is not None,
                                  outcome, float(info["time"][r]), int(actions[r]))
            if outcome is None:
                continue
            results[playing[r]] = players[r].finish(obs[r], int(info["background_crashes"][r]))
            if done is not None:
                done()
            restart.append(r)
            if following < len(plan):
                playing[r], shown[r] = following, plan[following]
                if not twin.is_prepared(TASKS.index(plan[following].task), plan[following].seed):
                    ahead = plan[following:following + PREPARE_AHEAD]  # set up together: far cheaper than one by one
                    twin.prepare([spec.seed for spec in ahead], [TASKS.index(spec.task) for spec in ahead])
                following += 1
            else:
                playing[r] = None
        if restart:
            matrices = twin.reset([shown[r].seed for r in restart], np.array(restart),
                                  [shown[r].task for r in restart])
            for r, matrix in zip(restart, matrices):
                if playing[r] is not None:
                    steps[r] = 0
                    obs[r] = _observation(shown[r], 0, matrix, 0.0, False, None, float(twin.state.time[r]), None)
                    players[r].start(shown[r])
    return [results[i] for i in range(len(plan))]


def _observation(spec: EpisodeSpec, step: int, matrix: np.ndarray, reward: float, done: bool, outcome: str | None,
                 stamp: float, executed: int | None) -> Observation:
    """What ``Simulation._observation`` makes of the same step."""
    return Observation(episode=spec.episode, step=step, task=spec.task, seed=spec.seed, features=FEATURES,
                       matrix=np.asarray(matrix, dtype=np.float64), reward=reward, done=done, outcome=outcome,
                       stamp=stamp, executed=executed, fallback=False)


class Evaluated(Generic[T]):
    """A player that keeps what ``EpisodeResult`` holds (``record`` makes it, from episode, task, seed, outcome,
    return, length, actions and background crashes)."""

    def __init__(self, policy: Policy, record: Callable[..., T]) -> None:
        self.policy, self.record = policy, record
        self.spec: EpisodeSpec | None = None
        self.actions: list[int] = []
        self.ret = 0.0

    def start(self, spec: EpisodeSpec) -> None:
        self.spec, self.actions, self.ret = spec, [], 0.0
        self.policy.reset(spec.task, spec.seed)

    def act(self, obs: Observation) -> int:
        self.ret += obs.reward
        action = int(self.policy.act(obs))
        self.actions.append(action)
        return action

    def finish(self, obs: Observation, background_crashes: int) -> T:
        assert self.spec is not None
        self.ret += obs.reward
        return self.record(self.spec.episode, self.spec.task, self.spec.seed, str(obs.outcome), self.ret, obs.step,
                           tuple(self.actions), background_crashes)
