"""Traffic in and out of B episodes: the reset's set-up, the spawns, and the tows at each decision step.

Randomness is per episode: each row draws from its own buffer of uniforms and normals, filled at
reset from ``numpy.random.default_rng(seed)``, so that an episode depends on its seed only, never
on which other episodes share its batch. The draws are the same kinds as highway-env's (a spawn
chance, a route, a position and a speed noise, the IDM exponent, a style) but not the same
stream: a twin episode and a highway-env episode of one seed are different episodes.
"""

from __future__ import annotations

import numpy as np

from mtd_ros.core.scenario import APPROACH_LENGTH, STYLES, ScenarioConfig
from mtd_ros.core.tasks import DESTINATIONS, TASKS
from mtd_ros.twin.dynamics import run_frames
from mtd_ros.twin.road import ROAD, VEHICLE_LENGTH
from mtd_ros.twin.state import EGO, TwinState

EXITS = np.array([int(DESTINATIONS[t][1:]) for t in TASKS])
"""the exit road of each task (``o1`` left, ``o2`` straight, ``o3`` right); the ego enters from road 0"""
STYLE_PARAMS = np.array([[p["TIME_WANTED"], p["DISTANCE_WANTED"], p["COMFORT_ACC_MAX"], p["COMFORT_ACC_MIN"],
                          p["speed_gain"]] for p in STYLES.values()])
UNIFORMS, NORMALS = 5, 2  # draws per spawn attempt


class Draws:
    """Each row's own random numbers: ``uniform[b, k]`` and ``normal[b, k]`` of its k-th spawn attempt."""

    def __init__(self, batch: int, attempts: int) -> None:
        self.uniform = np.zeros((batch, attempts, UNIFORMS))
        self.normal = np.zeros((batch, attempts, NORMALS))
        self.used = np.zeros(batch, dtype=np.int64)

    def seed(self, rows: np.ndarray, seeds: np.ndarray) -> None:
        attempts = self.uniform.shape[1]
        for row, seed in zip(rows.tolist(), seeds.tolist()):
            rng = np.random.default_rng(int(seed))
            self.uniform[row] = rng.random((attempts, UNIFORMS))
            self.normal[row] = rng.standard_normal((attempts, NORMALS))
        self.used[rows] = 0

    def next(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k = self.used[rows]
        if (k >= self.uniform.shape[1]).any():
            raise RuntimeError("an episode ran out of random draws: it is longer than its duration allows")
        self.used[rows] = k + 1
        return self.uniform[rows, k], self.normal[rows, k]


def spawn(state: TwinState, rows: np.ndarray, draws: Draws, longitudinal: float, probability: float,
          weights: np.ndarray, position_deviation: float = 1.0, speed_deviation: float = 1.0,
          go_straight: bool = False) -> None:
    """``IntersectionEnv._spawn_vehicle`` in ``rows`` of ``state`` (``rows`` index both ``state`` and ``draws``)."""
    u, z = draws.next(rows)
    local = np.arange(len(rows))
    entry = np.minimum((u[:, 1] * 4).astype(int), 3)
    exit_ = (entry + 1 + np.minimum((u[:, 2] * 3).astype(int), 2)) % 4
    if go_straight:
        exit_ = (entry + 2) % 4
    s0 = longitudinal + 5.0 + z[:, 0] * position_deviation
    speed = 8.0 + z[:, 1] * speed_deviation
    lane = ROAD.routes[entry, exit_, 0]
    x, y = ROAD.position(lane, s0)
    crowded = (state.alive[local] & (np.hypot(state.x[local] - x[:, None], state.y[local] - y[:, None]) < 15))
    go = (u[:, 0] <= probability) & ~crowded.any(axis=1)
    slot = state.free_slot()[local]
    state.dropped_spawns[local] += go & (slot < 0)
    go &= slot >= 0
    cumulative = np.cumsum(weights / weights.sum())
    style = np.minimum(np.searchsorted(cumulative, u[:, 4], side="right"), len(STYLES) - 1)
    r, n = local[go], slot[go]
    params = STYLE_PARAMS[style[go]]
    state.alive[r, n] = True
    state.x[r, n], state.y[r, n] = x[go], y[go]
    state.heading[r, n], state.speed[r, n] = ROAD.heading[lane[go]], speed[go]
    state.lane[r, n] = lane[go]
    state.route[r, n] = ROAD.routes[entry[go], exit_[go]]
    state.leg[r, n] = 0
    state.crashed[r, n] = state.has_impact[r, n] = state.yielding[r, n] = False
    state.delta[r, n] = 3.5 + (4.5 - 3.5) * u[go, 3]
    state.style[r, n] = style[go]
    state.time_wanted[r, n], state.distance_wanted[r, n] = params[:, 0], params[:, 1]
    state.comfort_acc_max[r, n], state.comfort_acc_min[r, n] = params[:, 2], params[:, 3]
    state.target_speed[r, n] = ROAD.speed_limit[lane[go]] * params[:, 4]
    state.rank[r, n] = state.next_rank[r]
    state.next_rank[r] += 1
    state.last_x[r, n] = state.last_y[r, n] = np.nan
    state.stop_time[r, n] = 0.0


def set_up(rows: np.ndarray, tasks: np.ndarray, draws: Draws, config: ScenarioConfig, slots: int) -> TwinState:
    """``IntersectionTaskEnv._make_vehicles`` for ``len(rows)`` new episodes: spawns, 3 s of warm-up, the
    challenger, then the ego, with the cars too close to it (or ahead of it in its lane) taken away."""
    state = TwinState.empty(len(rows), slots)
    state.task[:] = tasks
    weights = np.asarray(config.style_weights, dtype=float)
    n = config.initial_vehicles
    if n > slots - 1:
        raise ValueError(f"initial_vehicles={n} needs more than the twin's {slots - 1} slots for human drivers")
    for t in range(n - 1):
        spawn(state, rows, draws, float(np.linspace(0, 80, n)[t]), 0.6, weights)
    dt = 1 / config.simulation_frequency
    run_frames(state, 3 * config.simulation_frequency, dt, config.max_speed)
    if n > 0:
        spawn(state, rows, draws, 60.0, 1.0, weights, position_deviation=0.1, speed_deviation=0.0, go_straight=True)
    start = APPROACH_LENGTH - config.spawn_distance
    ego_lane = ROAD.number(("o0", "ir0"))
    ex, ey = ROAD.position(np.array(ego_lane), np.array(start))
    state.alive[:, EGO] = True
    state.x[:, EGO], state.y[:, EGO] = ex, ey
    state.heading[:, EGO], state.speed[:, EGO] = ROAD.heading[ego_lane], config.initial_speed
    state.lane[:, EGO] = ego_lane
    state.route[:, EGO] = ROAD.routes[0, EXITS[tasks]]
    state.leg[:, EGO] = 0
    state.rank[:, EGO] = state.next_rank
    state.next_rank += 1
    s, _ = ROAD.coordinates(state.x, state.y, np.full(state.x.shape, ego_lane))
    near = np.hypot(state.x - ex, state.y - ey) < 20
    ahead = config.clear_ego_lane & (state.lane == ego_lane) & (s > start)
    gone = near | ahead
    gone[:, EGO] = False
    state.alive &= ~gone
    return state


def tow(state: TwinState, s: np.ndarray, period: float, stop_limit: float) -> None:
    """After a decision step's spawn: tow the wrecks (when the ego is whole) and the cars gridlocked in the
    junction (``IntersectionTaskEnv._count_background_crashes`` and ``_clear_gridlocks``)."""
    humans = state.alive.copy()
    humans[:, EGO] = False
    wrecks = humans & state.crashed & ~state.crashed[:, EGO:EGO + 1]
    state.background_crashes += wrecks.sum(axis=1)
    state.alive &= ~wrecks
    humans &= ~wrecks
    crept = np.hypot(state.x - state.last_x, state.y - state.last_y)
    crept = np.where(np.isnan(crept), np.inf, crept)
    state.last_x = np.where(humans, state.x, state.last_x)
    state.last_y = np.where(humans, state.y, state.last_y)
    standing = humans & ROAD.from_junction[state.lane] & (crept < 0.5)
    state.stop_time = np.where(standing, state.stop_time + period, 0.0)
    stuck = standing & (state.stop_time >= stop_limit)
    state.background_gridlocks += stuck.sum(axis=1)
    state.alive &= ~stuck


def leaving(state: TwinState, s: np.ndarray) -> np.ndarray:
    """Human drivers in the last 20 m of an exit lane (``IntersectionEnv._clear_vehicles``)."""
    own = np.take_along_axis(s, state.lane[..., None], axis=-1)[..., 0]
    out = state.alive & ROAD.exit_lane[state.lane] & (own >= ROAD.length[state.lane] - 4 * VEHICLE_LENGTH)
    out[:, EGO] = False
    return out
