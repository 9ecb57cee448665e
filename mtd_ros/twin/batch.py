"""``TwinBatch``: B intersection episodes stepped at once, one decision per row and step.

The loop of ``IntersectionTaskEnv.step`` for every row: ``simulation_frequency / policy_frequency``
frames with the ego's action held, the kinematics observation (the ego, then the nearest cars by
distance along the ego's lane), the paper's reward, the outcome, then the tows, the exits and
one spawn chance, in highway-env's order. Rows are independent: each has its task and its seed,
and ``reset(rows=...)`` starts new episodes in some rows while the others go on.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mtd_ros.core.scenario import ACCELERATIONS, FEATURES, ScenarioConfig
from mtd_ros.core.tasks import TASKS, check_task
from mtd_ros.twin.dynamics import lane_table, run_frames
from mtd_ros.twin.road import ROAD
from mtd_ros.twin.state import EGO, TwinState
from mtd_ros.twin.traffic import EXITS, Draws, leaving, set_up, spawn, tow

OUTCOME_NAMES: tuple[str | None, ...] = (None, "arrived", "crashed", "timeout")
NONE, ARRIVED, CRASHED, TIMEOUT = range(4)
COMMANDS = np.array(list(ACCELERATIONS.values()))
PERCEPTION_DISTANCE = 200.0  # AbstractEnv.PERCEPTION_DISTANCE
DEFAULT_SLOTS = 32  # a waiting ego sees up to 31 cars on the road (measured over 1,024 episodes)


@dataclass
class StepResult:
    obs: np.ndarray  # (B, vehicles_count, len(FEATURES)) float32, physical units as highway-env's
    reward: np.ndarray  # (B,)
    terminated: np.ndarray  # (B,) bool
    truncated: np.ndarray
    outcome: np.ndarray  # (B,) index into OUTCOME_NAMES


class TwinBatch:
    """B episodes of the intersection as arrays; ``tasks`` is one task for all rows or one per row."""

    def __init__(self, batch: int, tasks: str | list[str] | tuple[str, ...] = "left",
                 config: ScenarioConfig | None = None, slots: int = DEFAULT_SLOTS) -> None:
        self.config = config or ScenarioConfig()
        if batch < 1:
            raise ValueError(f"batch must be at least 1, got {batch}")
        if slots < 2:
            raise ValueError(f"slots must be at least 2 (the ego and one car), got {slots}")
        names = [tasks] * batch if isinstance(tasks, str) else list(tasks)
        if len(names) != batch:
            raise ValueError(f"{len(names)} tasks for a batch of {batch}")
        self.tasks = np.array([TASKS.index(check_task(t)) for t in names])
        self.batch, self.slots = batch, slots
        c = self.config
        self.frames = c.simulation_frequency // c.policy_frequency
        self.dt = 1 / c.simulation_frequency
        self.period = 1 / c.policy_frequency
        attempts = max(c.initial_vehicles, 1) + int(np.ceil(c.duration * c.policy_frequency)) + 2
        self.draws = Draws(batch, attempts)
        self.state = TwinState.empty(batch, slots)
        self.seeds = np.zeros(batch, dtype=np.int64)
        self.outcome = np.zeros(batch, dtype=np.int64)
        self.returns = np.zeros(batch)
        self._ready: dict[tuple[int, int], tuple] = {}

    # --- episodes -------------------------------------------------------------------

    def reset(self, seeds: np.ndarray | list[int], rows: np.ndarray | None = None,
              tasks: np.ndarray | list[str] | None = None) -> np.ndarray:
        """Start new episodes in ``rows`` (all by default) with ``seeds``; their observations (rows only)."""
        rows = np.arange(self.batch) if rows is None else np.asarray(rows, dtype=np.int64)
        seeds = np.asarray(seeds, dtype=np.int64).reshape(-1)
        if len(seeds) != len(rows):
            raise ValueError(f"{len(seeds)} seeds for {len(rows)} rows")
        if tasks is not None:
            self.tasks[rows] = [TASKS.index(check_task(t)) if isinstance(t, str) else int(t) for t in tasks]
        self.seeds[rows] = seeds
        keys = [(int(t), int(seed)) for t, seed in zip(self.tasks[rows], seeds)]
        warm = np.array([key in self._ready for key in keys], dtype=bool)
        for row, key in zip(rows[warm], [k for k, w in zip(keys, warm) if w]):
            state, uniform, normal, used = self._ready.pop(key)
            self.state.put(np.array([row]), state)
            self.draws.uniform[row], self.draws.normal[row], self.draws.used[row] = uniform, normal, used
        cold = rows[~warm]
        if len(cold):
            self.draws.seed(cold, seeds[~warm])
            self.state.put(cold, set_up(cold, self.tasks[cold], self.draws, self.config, self.slots))
        self.outcome[rows] = NONE
        self.returns[rows] = 0.0
        s, _ = lane_table(self.state)
        return self.observe(s)[rows]

    def prepare(self, seeds: np.ndarray | list[int], tasks: np.ndarray | list[int]) -> None:
        """Set up the episodes of ``seeds`` (``tasks``: indexes into TASKS) ahead, all in one batch: a later
        ``reset`` to one of them takes its state from here (the same state: an episode depends on its task and
        seed only). Setting up many episodes at once costs far less per episode than one at a time."""
        seeds = np.asarray(seeds, dtype=np.int64).reshape(-1)
        tasks = np.asarray(tasks, dtype=np.int64).reshape(-1)
        if len(seeds) == 0:
            return
        rows = np.arange(len(seeds))
        draws = Draws(len(seeds), self.draws.uniform.shape[1])
        draws.seed(rows, seeds)
        state = set_up(rows, tasks, draws, self.config, self.slots)
        for k in rows:
            self._ready[(int(tasks[k]), int(seeds[k]))] = (state.take(np.array([k])), draws.uniform[k].copy(),
                                                           draws.normal[k].copy(), int(draws.used[k]))

    def is_prepared(self, task: int, seed: int) -> bool:
        return (int(task), int(seed)) in self._ready

    def forget_prepared(self) -> None:
        self._ready.clear()

    def step(self, actions: np.ndarray | list[int]) -> StepResult:
        """One decision in every row (rows whose episode ended step on; ``reset`` them to go on)."""
        actions = np.asarray(actions, dtype=np.int64).reshape(-1)
        if actions.shape != (self.batch,) or actions.min() < 0 or actions.max() >= len(COMMANDS):
            raise ValueError(f"actions must be {self.batch} integers in 0..{len(COMMANDS) - 1}")
        c, st = self.config, self.state
        st.command = COMMANDS[actions]
        st.time = st.time + self.period
        st.steps = st.steps + 1
        s, _ = run_frames(st, self.frames, self.dt, c.max_speed)
        obs = self.observe(s)
        crashed = st.crashed[:, EGO].copy()
        arrived = self.arrived(s)
        lo, hi = c.speed_reward_range
        r_c = np.where(crashed, c.collision_penalty, 0.0)
        r_e = c.efficiency_reward * np.clip((st.speed[:, EGO] - lo) / (hi - lo), 0.0, 1.0)
        r_a = np.where(arrived, c.arrival_reward, 0.0)
        reward = c.w_c * r_c + c.w_e * r_e + c.w_a * r_a
        terminated = crashed | arrived
        truncated = ~terminated & (st.time >= c.duration)
        st.alive &= ~leaving(st, s)
        rows = np.arange(self.batch)
        spawn(st, rows, self.draws, 0.0, c.spawn_probability, np.asarray(c.style_weights, float))
        tow(st, s, self.period, c.junction_stop_limit)
        outcome = np.where(crashed, CRASHED, np.where(arrived, ARRIVED, np.where(truncated, TIMEOUT, NONE)))
        live = self.outcome == NONE
        self.returns += np.where(live, reward, 0.0)
        self.outcome = np.where(live, outcome, self.outcome)
        return StepResult(obs, reward, terminated, truncated, outcome)

    # --- what a step reports --------------------------------------------------------

    def arrived(self, s: np.ndarray) -> np.ndarray:
        """At the task's own exit, 25 m down the exit lane."""
        lane = self.state.lane[:, EGO]
        goal = ROAD.routes[0, EXITS[self.tasks], 2]
        return (lane == goal) & (s[np.arange(self.batch), EGO, lane] >= 25.0)

    def observe(self, s: np.ndarray) -> np.ndarray:
        """``KinematicObservation`` (absolute, unnormalised, sorted, see behind): (B, vehicles_count, 6) float32."""
        st, v = self.state, self.config.vehicles_count
        rows = np.arange(self.batch)
        ego_lane = st.lane[:, EGO]
        along = s[rows, :, ego_lane]  # (B, N): every car's coordinate on the ego's lane
        key = np.abs(along - along[:, EGO:EGO + 1])
        near = np.hypot(st.x - st.x[:, EGO:EGO + 1], st.y - st.y[:, EGO:EGO + 1]) < PERCEPTION_DISTANCE
        seen = st.alive & near
        seen[:, EGO] = False
        key = np.where(seen, key, np.inf)
        order = np.lexsort((st.rank, key), axis=-1)[:, :v - 1]
        shown = np.take_along_axis(seen, order, axis=1)
        slots = np.concatenate([np.zeros((self.batch, 1), dtype=np.int64), order], axis=1)
        present = np.concatenate([st.alive[:, EGO:EGO + 1], shown], axis=1)
        pick = lambda a: np.take_along_axis(a, slots, axis=1)
        heading, speed = pick(st.heading), pick(st.speed)
        obs = np.stack([np.ones_like(speed), pick(st.x), pick(st.y), speed * np.cos(heading),
                        speed * np.sin(heading), heading], axis=-1)
        obs = np.where(present[..., None], obs, 0.0)
        if obs.shape[1] < v:
            obs = np.concatenate([obs, np.zeros((self.batch, v - obs.shape[1], len(FEATURES)))], axis=1)
        return obs.astype(np.float32)

    def info(self) -> dict[str, np.ndarray]:
        st = self.state
        return {"outcome": self.outcome.copy(), "background_crashes": st.background_crashes.copy(),
                "background_gridlocks": st.background_gridlocks.copy(), "dropped_spawns": st.dropped_spawns.copy(),
                "speed": st.speed[:, EGO].copy(), "time": st.time.copy()}
