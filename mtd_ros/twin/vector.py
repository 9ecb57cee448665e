"""The twin as a vector env for learners: ``TwinVectorEnv`` (gymnasium) and ``TwinVecEnv`` (Stable-Baselines3).

Both hold one ``TwinBatch`` whose rows are the sub-envs, and autoreset a row on the step its episode
ends (gymnasium's ``AutoresetMode.SAME_STEP``, which is SB3's own convention too): the step returns
the new episode's first observation and puts the last one aside (``final_obs`` / ``terminal_observation``).

Seeds: ``reset(seed=s)`` gives row i the seed ``s + i``; its k-th episode after that (k = 0 at the reset)
has the seed ``s + i + k * num_envs``, so the rows never share an episode and a run is reproducible from
``s`` and the actions alone. ``reset(seed=[s_0, .., s_{B-1}])`` sets each row's base instead (then rows may meet a seed twice); ``reset()``
without a seed draws the bases from the env's ``np_random``.

Infos, per row, describe the step just taken, i.e. the episode that step belonged to, also where it
ended and the row was reset at once (the new episode has no outcome and no background crash yet):

- ``outcome``: int64, an index into ``OUTCOME_NAMES`` (0 while the episode goes on; 1 arrived, 2 crashed, 3 timeout)
- ``background_crashes``, ``background_gridlocks``, ``dropped_spawns``: int64, counts of the episode so far
- ``speed`` (the ego's, m/s) and ``time`` (s since the episode began): float64
- ``seed``: int64, the episode's seed

``TwinVectorEnv`` packs them as gymnasium does (a dict of (B,) arrays; ``final_obs`` an object array
with ``_final_obs`` its mask; ``final_info`` and ``episode`` dicts with ``_final_info`` / ``_episode``);
``TwinVecEnv`` as SB3 does (a list of one dict per row, with Python scalars, and ``outcome`` a name or None, as
highway-env's info has it, for the loggers that read it).

SB3 (and so torch) is imported only when ``TwinVecEnv`` or ``make_sb3_vec_env`` is first used.
"""

from __future__ import annotations

import time
from functools import cache
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium.vector.utils import batch_space

from mtd_ros.core.features import normalise, normalised_space
from mtd_ros.core.scenario import ACCELERATIONS, FEATURES, ScenarioConfig
from mtd_ros.core.tasks import TASKS, check_task
from mtd_ros.twin.batch import ARRIVED, DEFAULT_SLOTS, OUTCOME_NAMES, TwinBatch

__all__ = ["OUTCOME_NAMES", "TwinVectorEnv", "make_sb3_vec_env", "observation_space"]  # and TwinVecEnv, made lazily

PREPARE_AT_ONCE = 256
"""episodes set up together when a row needs its next one (at least two per row)"""
INFO_KEYS = ("outcome", "background_crashes", "background_gridlocks", "dropped_spawns", "speed", "time", "seed")


def observation_space(config: ScenarioConfig, normalised: bool = False) -> gym.spaces.Box:
    """One row's observation space: the physical kinematics matrix, or the experts' normalised one."""
    if normalised:
        return normalised_space(config.vehicles_count)
    return gym.spaces.Box(-np.inf, np.inf, shape=(config.vehicles_count, len(FEATURES)), dtype=np.float32)


class TwinVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` intersection episodes of the twin as one gymnasium vector env (same-step autoreset).

    ``tasks`` is one task for every row or one per row; ``normalise`` gives the observations as
    ``mtd_ros.core.features.normalise`` makes them (what the project's RL experts consume).
    ``reset(options={"tasks": ...})`` changes the rows' tasks (one or one per row) for good.
    With ``episode_statistics`` (the default) a row that ends reports ``infos["episode"]`` as gymnasium's
    ``RecordEpisodeStatistics`` would (return ``r``, length ``l``, seconds ``t``): do not wrap it in that too.
    """

    metadata: ClassVar[dict[str, Any]] = {"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, num_envs: int, tasks: str | list[str] | tuple[str, ...] = "left",
                 config: ScenarioConfig | None = None, normalise: bool = False, slots: int = DEFAULT_SLOTS,
                 episode_statistics: bool = True) -> None:
        self.batch = TwinBatch(num_envs, tasks, config, slots)
        self.config = self.batch.config
        self.num_envs = num_envs
        self.normalise = normalise
        self.episode_statistics = episode_statistics
        self.single_observation_space = observation_space(self.config, normalise)
        self.single_action_space = gym.spaces.Discrete(len(ACCELERATIONS))
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.base_seeds = np.zeros(num_envs, dtype=np.int64)
        self.episodes = np.zeros(num_envs, dtype=np.int64)  # episodes each row has begun since the last reset
        self.returns = np.zeros(num_envs)
        self.lengths = np.zeros(num_envs, dtype=np.int64)
        self.started = np.zeros(num_envs)  # perf_counter at each episode's start
        self.needs_reset = True

    @property
    def tasks(self) -> list[str]:
        """Each row's task (the one its next episode gets, too)."""
        return [TASKS[t] for t in self.batch.tasks]

    @property
    def seeds(self) -> np.ndarray:
        """The seed of the episode each row is in now."""
        return self.batch.seeds.copy()

    def reset(self, *, seed: int | list[int] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        options = dict(options or {})
        tasks = options.pop("tasks", None)
        if options:
            raise ValueError(f"unknown reset options {sorted(options)}: TwinVectorEnv knows only 'tasks'")
        if seed is None:
            self.base_seeds = self.np_random.integers(0, 2**31, size=self.num_envs, dtype=np.int64)
        else:
            one = isinstance(seed, (int, np.integer))
            bases = int(seed) + np.arange(self.num_envs) if one else np.asarray(seed, dtype=np.int64).reshape(-1)
            if bases.shape != (self.num_envs,):
                raise ValueError(f"{len(bases)} seeds for {self.num_envs} envs")
            if (bases < 0).any():
                raise ValueError(f"seeds must be non-negative, got {seed}")
            super().reset(seed=int(bases[0]))  # seeds np_random, which a later reset() without a seed draws from
            self.base_seeds = bases.astype(np.int64)
        if tasks is not None:
            names = [tasks] * self.num_envs if isinstance(tasks, str) else list(tasks)
            if len(names) != self.num_envs:
                raise ValueError(f"{len(names)} tasks for {self.num_envs} envs")
            self.batch.tasks[:] = [TASKS.index(check_task(t)) for t in names]
        self.episodes[:] = 0
        self.batch.forget_prepared()
        rows = np.arange(self.num_envs)
        obs = self.start(rows)
        self.needs_reset = False
        return obs, self.row_info()

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if self.needs_reset:
            raise RuntimeError("call reset() before step()")
        result = self.batch.step(np.asarray(actions).reshape(-1))
        self.returns += result.reward
        self.lengths += 1
        infos = self.row_info()
        obs = self.present(result.obs)
        done = result.terminated | result.truncated
        if done.any():
            rows = np.flatnonzero(done)
            final_obs = np.full(self.num_envs, None, dtype=object)
            for r in rows:
                final_obs[r] = obs[r]
            infos["final_obs"], infos["_final_obs"] = final_obs, done.copy()
            final_info: dict[str, Any] = {}
            for key in INFO_KEYS:
                final_info[key] = np.where(done, infos[key], np.zeros_like(infos[key]))
                final_info[f"_{key}"] = done.copy()
            infos["final_info"], infos["_final_info"] = final_info, done.copy()
            if self.episode_statistics:
                seconds = np.round(time.perf_counter() - self.started, 6)
                infos["episode"] = {"r": np.where(done, self.returns, 0.0), "l": np.where(done, self.lengths, 0),
                                    "t": np.where(done, seconds, 0.0)}
                infos["_episode"] = done.copy()
            obs = obs.copy()
            obs[rows] = self.start(rows)
        return obs, result.reward.copy(), result.terminated.copy(), result.truncated.copy(), infos

    # --- rows ---------------------------------------------------------------------------

    def start(self, rows: np.ndarray) -> np.ndarray:
        """Begin the next episode of ``rows`` (seed: base + k * num_envs); their first observations.

        The set-up of an episode (3 s of warm-up frames) costs about as much for one row as for hundreds, so when a
        row's next episode is not set up yet, the next ``ahead`` episodes of every row are set up together."""
        seeds = self.base_seeds[rows] + self.episodes[rows] * self.num_envs
        tasks = self.batch.tasks[rows]
        if not all(self.batch.is_prepared(t, s) for t, s in zip(tasks, seeds)):
            self.prepare_ahead()
        self.episodes[rows] += 1
        self.returns[rows] = 0.0
        self.lengths[rows] = 0
        self.started[rows] = time.perf_counter()
        return self.present(self.batch.reset(seeds, rows=rows))

    def prepare_ahead(self) -> None:
        ahead = max(2, -(-PREPARE_AT_ONCE // self.num_envs))
        rows = np.repeat(np.arange(self.num_envs), ahead)
        seeds = self.base_seeds[rows] + (self.episodes[rows] + np.tile(np.arange(ahead), self.num_envs)) * self.num_envs
        tasks = self.batch.tasks[rows]
        todo = np.array([not self.batch.is_prepared(t, s) for t, s in zip(tasks, seeds)], dtype=bool)
        self.batch.prepare(seeds[todo], tasks[todo])

    def present(self, obs: np.ndarray) -> np.ndarray:
        return normalise(obs) if self.normalise else obs

    def row_info(self) -> dict[str, np.ndarray]:
        info = self.batch.info()
        info["seed"] = self.batch.seeds.copy()
        return {key: info[key] for key in INFO_KEYS}

    def __repr__(self) -> str:
        return f"TwinVectorEnv(num_envs={self.num_envs}, normalise={self.normalise})"


# --- Stable-Baselines3 ---------------------------------------------------------------------

ROW_ATTRIBUTES = ("task", "seed")
"""per-row attributes ``TwinVecEnv.get_attr`` knows beyond the env's own; ``set_attr`` sets only ``task``"""


@cache
def sb3_class() -> type:
    """``TwinVecEnv``, made on first use so that importing this module imports neither SB3 nor torch."""
    from stable_baselines3.common.vec_env import VecEnv

    class TwinVecEnv(VecEnv):
        """A ``TwinVectorEnv`` as an SB3 ``VecEnv``: ``dones`` and a list of infos, per row also
        ``TimeLimit.truncated`` and, where the episode ended, ``terminal_observation``, ``episode``
        (as SB3's ``Monitor`` writes it, so that learners log ``ep_rew_mean``) and ``is_success`` (it arrived).

        The rows are arrays, not gymnasium envs: ``get_attr`` answers the env's own attributes (the same
        for every row) and the per-row ``task`` and ``seed``; ``set_attr`` sets only ``task`` (from the row's
        next episode on); ``env_method`` knows only ``get_wrapper_attr``; no row is wrapped.
        """

        def __init__(self, num_envs: int, tasks: str | list[str] | tuple[str, ...] = "left",
                     config: ScenarioConfig | None = None, normalise: bool = True,
                     slots: int = DEFAULT_SLOTS) -> None:
            self.env = TwinVectorEnv(num_envs, tasks, config, normalise, slots)
            self.actions: np.ndarray | None = None
            super().__init__(num_envs, self.env.single_observation_space, self.env.single_action_space)

        def reset(self) -> np.ndarray:
            seeds = None if self._seeds[0] is None else [int(s) for s in self._seeds]  # type: ignore[arg-type]
            options = self._options[0] or None
            obs, infos = self.env.reset(seed=seeds, options=options)
            self.reset_infos = unbatch(infos, self.num_envs)
            self._reset_seeds()
            self._reset_options()
            return obs

        def step_async(self, actions: np.ndarray) -> None:
            self.actions = np.asarray(actions)

        def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
            if self.actions is None:
                raise RuntimeError("step_wait() without step_async()")
            obs, reward, terminated, truncated, infos = self.env.step(self.actions)
            self.actions = None
            dones = terminated | truncated
            rows = unbatch(infos, self.num_envs)
            for i, info in enumerate(rows):
                info["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
                if dones[i]:
                    info["terminal_observation"] = infos["final_obs"][i]
                    info["episode"] = {k: v[i].item() for k, v in infos["episode"].items()}
                    info["is_success"] = info["outcome"] == ARRIVED
                info["outcome"] = OUTCOME_NAMES[info["outcome"]]  # a name, as highway-env's info has it
            return obs, reward.astype(np.float32), dones, rows

        def close(self) -> None:
            self.env.close()

        def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
            rows = list(self._get_indices(indices))
            if attr_name == "task":
                return [self.env.tasks[i] for i in rows]
            if attr_name == "seed":
                return [int(self.env.seeds[i]) for i in rows]
            if attr_name.startswith("_") or not hasattr(self.env, attr_name):
                raise AttributeError(f"the twin's rows have no attribute {attr_name!r}")
            return [getattr(self.env, attr_name)] * len(rows)

        def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
            if attr_name != "task":
                raise AttributeError(f"TwinVecEnv can set only 'task' on its rows, not {attr_name!r}")
            rows = list(self._get_indices(indices))
            self.env.batch.tasks[rows] = TASKS.index(check_task(value))

        def env_method(self, method_name: str, *method_args: Any, indices: Any = None,
                       **method_kwargs: Any) -> list[Any]:
            if method_name == "get_wrapper_attr":
                return self.get_attr(*method_args, indices=indices, **method_kwargs)
            raise AttributeError(f"the twin's rows are arrays, not envs: no method {method_name!r} to call on them")

        def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: Any = None) -> list[bool]:
            return [False] * len(list(self._get_indices(indices)))

        def get_images(self) -> list[np.ndarray | None]:
            raise NotImplementedError("the twin does not render; render an episode with highway-env (mtd render)")

    TwinVecEnv.__qualname__ = TwinVecEnv.__name__  # found as mtd_ros.twin.vector.TwinVecEnv (pickle, repr)
    return TwinVecEnv


def unbatch(infos: dict[str, Any], n: int) -> list[dict[str, Any]]:
    """Gymnasium's dict of (B,) arrays -> SB3's list of B dicts (``INFO_KEYS`` only, as Python scalars)."""
    return [{key: infos[key][i].item() for key in INFO_KEYS} for i in range(n)]


def make_sb3_vec_env(num_envs: int, tasks: str | list[str] | tuple[str, ...] = "left",
                     config: ScenarioConfig | None = None, normalise: bool = True,
                     slots: int = DEFAULT_SLOTS) -> Any:
    """A ``TwinVecEnv`` (an SB3 ``VecEnv``); ``normalise`` defaults to True here, as the experts learn on it."""
    return sb3_class()(num_envs, tasks, config, normalise, slots)


def __getattr__(name: str) -> Any:
    if name == "TwinVecEnv":
        return sb3_class()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
