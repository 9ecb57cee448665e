"""The clairvoyant oracle: a planner that searches action sequences on copies of the simulator.

It is the ceiling of a task, not a deployable policy: it reads the simulator's state
(``simulator.env``), so it is registered with ``needs_simulator`` and only the
in-process evaluator can build it.

Why it is cheap enough to run on every episode of a table (an env step costs ~15-40 ms,
a deep copy of the env ~1 ms):

- the env is deterministic, its random state included, so a plan checked on a deep
  copy replays exactly on the real env: the oracle searches once per episode and
  plays the plan open-loop. It compares each observation with the one the plan
  predicted and searches again from the real state if they ever differ.
- it first tries the fastest plan (speed up throughout) on a copy; most episodes
  end there, at the cost of one rollout.
- otherwise it plans the ego *alone* against recorded traffic (``GhostPlanner``):
  the others' boxes, frame by frame, from a copy with the ego removed, turned into
  an occupancy grid over the ego's route; a breadth-first search over the ego's
  exact longitudinal kinematics finds the earliest-arriving action sequence that
  keeps clear of it, for ~0.1 s of numpy instead of thousands of env steps. The
  others do react to the ego (they yield to it, follow it), so every plan is checked
  on a copy of the real env, and the traffic of a failed check is added to what
  the next plan must keep clear of.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mtd_ros.core.tasks import CRUISE, SLOW_DOWN, SPEED_UP
from mtd_ros.policies.base import register
from mtd_ros.sim.env import ego_route
from mtd_ros.wire.messages import Observation


@dataclass
class SearchStats:
    """What one search cost and found."""

    env_steps: int = 0
    nodes: int = 0
    found: bool = False
    plan: list[int] = field(default_factory=list)


# --- the ghost planner ---------------------------------------------------------------

EGO_LENGTH, EGO_WIDTH = 5.0, 2.0
MARGINS: tuple[tuple[float, float], ...] = ((1.5, 0.4), (0.8, 0.25), (0.3, 0.1))
"""(longitudinal, lateral) clearance [m] added around the ego, tried widest first"""


class Traffic:
    """Where every other vehicle was, frame by frame, recorded from a rollout on a copy.

    Cars that start behind the ego in its own approach lane are left out: they
    follow the ego (IDM), so they are never the ego's obstacle, and in a rollout
    without the ego they would drive through where it waits.
    """

    def __init__(self, route: Any, ego_s: float) -> None:
        self.route, self.ego_s = route, ego_s
        self.frames: list[np.ndarray] = []  # per frame: rows (x, y, heading, length, width)
        self._skip: dict[int, bool] = {}

    def _skipped(self, v: Any) -> bool:
        if id(v) not in self._skip:
            lane = v.lane_index[:2]
            behind = lane == self.route.lanes[0][:2] and v.lane.local_coordinates(v.position)[0] < self.ego_s
            self._skip[id(v)] = bool(behind)
        return self._skip[id(v)]

    def record(self, env: Any) -> None:
        rows = [(v.position[0], v.position[1], v.heading, v.LENGTH, v.WIDTH)
                for v in env.road.vehicles if v is not env.vehicle and not self._skipped(v)]
        self.frames.append(np.asarray(rows, dtype=float).reshape(-1, 5))

    def attach(self, env: Any) -> None:
        """Record after every simulation frame of ``env`` (a copy that is never copied again)."""
        step = env.road.step

        def recording_step(dt: float) -> None:
            step(dt)
            self.record(env)

        env.road.step = recording_step


def _occupancy(route: Any, traffics: list[Traffic], horizon: int, margin: tuple[float, float]) -> np.ndarray:
    """``occ[f, i]``: an ego at route sample ``i`` would touch another vehicle at frame ``f``."""
    n = len(route.s)
    occ = np.zeros((horizon + 1, n), dtype=bool)
    half_l, half_w = EGO_LENGTH / 2 + margin[0], EGO_WIDTH / 2 + margin[1]
    ex, ey = route.xy[:, 0], route.xy[:, 1]
    cu, su = np.cos(route.heading), np.sin(route.heading)
    for traffic in traffics:
        rec = [(f + 1, row) for f, rows in enumerate(traffic.frames[:horizon]) for row in rows]
        if not rec:
            continue
        frame = np.array([f for f, _ in rec])
        rows = np.array([r for _, r in rec])
        ox, oy, oh, ol, ow = rows.T
        reach = np.hypot(half_l, half_w) + np.hypot(ol / 2, ow / 2)
        d2 = (ox[:, None] - ex[None, :]) ** 2 + (oy[:, None] - ey[None, :]) ** 2
        r_idx, i_idx = np.nonzero(d2 < reach[:, None] ** 2)
        if len(r_idx) == 0:
            continue
        dx, dy = ox[r_idx] - ex[i_idx], oy[r_idx] - ey[i_idx]
        a_c, a_s = cu[i_idx], su[i_idx]
        b_c, b_s = np.cos(oh[r_idx]), np.sin(oh[r_idx])
        bl, bw = ol[r_idx] / 2, ow[r_idx] / 2
        overlap = np.ones(len(r_idx), dtype=bool)
        for nx, ny in ((a_c, a_s), (-a_s, a_c), (b_c, b_s), (-b_s, b_c)):
            ra = half_l * np.abs(a_c * nx + a_s * ny) + half_w * np.abs(-a_s * nx + a_c * ny)
            rb = bl * np.abs(b_c * nx + b_s * ny) + bw * np.abs(-b_s * nx + b_c * ny)
            overlap &= np.abs(dx * nx + dy * ny) <= ra + rb
        occ[frame[r_idx[overlap]], i_idx[overlap]] = True
    return occ


def ghost_plan(route: Any, s0: float, v0: float, steps: int, frames_per_step: int, dt: float,
               vmax: float, occ: np.ndarray) -> list[int] | None:
    """Earliest-arrival action sequence for the ego alone, dodging a fixed occupancy.

    A breadth-first search over decision steps on the ego's exact longitudinal
    kinematics (per frame: ``s += v dt`` then ``v = clip(v + a dt, 0, vmax)``), with
    states merged on a (speed, position) grid; actions are tried speed-up first.
    """
    spacing = route.s[1] - route.s[0]
    n = len(route.s)
    S, V = np.array([s0]), np.array([v0])
    parents: list[tuple[np.ndarray, np.ndarray]] = []
    for t in range(steps):
        new_s, new_v, par, act = [], [], [], []
        for a, acc in ((SPEED_UP, 1.0), (CRUISE, 0.0), (SLOW_DOWN, -1.0)):
            s, v = S.copy(), V.copy()
            ok = np.ones(len(s), dtype=bool)
            for j in range(frames_per_step):
                s = s + v * dt
                v = np.clip(v + acc * dt, 0.0, vmax)
                f = t * frames_per_step + j + 1
                idx = np.rint(s / spacing).astype(int)
                inside = idx < n
                hit = np.zeros(len(s), dtype=bool)
                if f < occ.shape[0]:
                    hit[inside] = occ[f, idx[inside]]
                ok &= ~hit
            new_s.append(s[ok]); new_v.append(v[ok])
            par.append(np.nonzero(ok)[0]); act.append(np.full(int(ok.sum()), a))
        s, v = np.concatenate(new_s), np.concatenate(new_v)
        par_i, act_i = np.concatenate(par), np.concatenate(act)
        if len(s) == 0:
            return None
        done = np.nonzero(s >= route.goal + 0.5)[0]
        if len(done):
            parents.append((par_i, act_i))
            return _backtrack(parents, int(done[0]))
        keys = np.stack([np.rint(v * 20).astype(int), np.floor(s / 0.25).astype(int)], axis=1)
        _, first = np.unique(keys, axis=0, return_index=True)
        first = np.sort(first)
        S, V = s[first], v[first]
        parents.append((par_i[first], act_i[first]))
    return None


def _backtrack(parents: list[tuple[np.ndarray, np.ndarray]], index: int) -> list[int]:
    actions = []
    for par, act in reversed(parents):
        actions.append(int(act[index]))
        index = int(par[index])
    return actions[::-1]


class GhostPlanner:
    """Plan the ego against recorded traffic, check the plan on a copy, learn from failures.

    1. Roll out "speed up" on a copy; if it arrives, that is the plan.
    2. Otherwise record the traffic on a copy *without* the ego (what the others do
       if nobody is in their way) and find the earliest-arriving action sequence that
       keeps clear of it (``ghost_plan``, widest clearance first).
    3. Check that plan on a copy of the real env. The others react to the ego
       (yielding, following), so a check can fail; its recorded traffic is then
       added to what the plan must keep clear of, and the planner tries again.
    """

    def __init__(self, iterations: int = 12, max_env_steps: int = 600) -> None:
        self.iterations = iterations
        self.max_env_steps = max_env_steps

    def plan(self, env: Any) -> tuple[list[int] | None, list[np.ndarray], SearchStats]:
        stats = SearchStats()
        route = ego_route(env.task)
        ego = env.vehicle
        s0 = route.along(ego.lane_index, ego.lane.local_coordinates(ego.position)[0], ego.position)
        fps = int(env.config["simulation_frequency"] // env.config["policy_frequency"])
        dt = 1.0 / env.config["simulation_frequency"]
        steps_left = int(np.ceil((env.config["duration"] - env.time) * env.config["policy_frequency"] - 1e-9))
        best: tuple[int, list[int], list[np.ndarray]] = (-1, [], [])

        def check(plan: list[int]) -> tuple[str | None, list[np.ndarray], Traffic]:
            nonlocal best
            copy_env = copy.deepcopy(env)
            traffic = Traffic(route, s0)
            traffic.attach(copy_env)
            observations, outcome = [], None
            for i in range(steps_left):
                action = plan[i] if i < len(plan) else SPEED_UP
                obs, _, terminated, truncated, info = copy_env.step(action)
                stats.env_steps += 1
                observations.append(obs)
                outcome = info["outcome"] or ("timeout" if terminated or truncated else None)
                if outcome is not None:
                    break
            played = [plan[i] if i < len(plan) else SPEED_UP for i in range(len(observations))]
            # the best plan so far: one that arrives, else one that does not crash, else the latest crash
            score = {"arrived": 10**6, "crashed": 0}.get(str(outcome), 10**3) + len(played)
            if score > best[0]:
                best = (score, played, observations)
            return outcome, observations, traffic

        outcome, observations, seen = check([SPEED_UP] * steps_left)
        stats.nodes += 1
        if outcome == "arrived":
            stats.found, stats.plan = True, best[1]
            return best[1], best[2], stats
        traffics = [seen]
        ghost_env = copy.deepcopy(env)
        ghost_env.road.vehicles.remove(ghost_env.vehicle)
        ghost = Traffic(route, s0)
        ghost.attach(ghost_env)
        recorded = 0
        tried: set[tuple[int, ...]] = set()
        for _ in range(self.iterations):
            plan = None
            horizon = min(steps_left, max(recorded, 15))
            while plan is None:
                while recorded < horizon:
                    ghost_env.step(CRUISE)
                    stats.env_steps += 1
                    recorded += 1
                for margin in MARGINS:
                    occ = _occupancy(route, [ghost] + traffics, recorded * fps, margin)
                    candidate = ghost_plan(route, s0, ego.speed, recorded, fps, dt, ego.max_speed, occ)
                    if candidate is not None and tuple(candidate) not in tried:
                        plan = candidate
                        break
                if plan is None:
                    if recorded >= steps_left or stats.env_steps >= self.max_env_steps:
                        break
                    horizon = min(steps_left, recorded + 10)
            if plan is None:
                break
            tried.add(tuple(plan))
            stats.nodes += 1
            outcome, observations, seen = check(plan)
            if outcome == "arrived":
                stats.found, stats.plan = True, best[1]
                return best[1], best[2], stats
            traffics.append(seen)
            if stats.env_steps >= self.max_env_steps:
                break
        stats.plan = best[1]
        return None, best[2], stats


@register("oracle", needs_simulator=True)
class OraclePolicy:
    """Plays the first action of a plan found on copies of the simulator; see the module docstring."""

    name = "oracle"

    def __init__(self, simulator: Any, iterations: int = 12, max_env_steps: int = 600) -> None:
        self.simulator = simulator
        self.planner = GhostPlanner(iterations=int(iterations), max_env_steps=int(max_env_steps))
        self.plan: list[int] = []
        self.predicted: list[np.ndarray] = []
        self.searches: list[SearchStats] = []
        self.last_search: SearchStats | None = None

    def reset(self, task: str, seed: int) -> None:
        self.plan, self.predicted, self.searches = [], [], []
        self._last_obs: np.ndarray | None = None

    def act(self, obs: Observation) -> int:
        on_plan = bool(self.plan) and (
            self._last_obs is None or np.array_equal(self._last_obs, obs.matrix)
        )
        if not on_plan:
            self._search()
        action = self.plan.pop(0) if self.plan else SLOW_DOWN
        self._last_obs = self.predicted.pop(0) if self.predicted else None
        return int(action)

    def _search(self) -> None:
        plan, predicted, stats = self.planner.plan(self.simulator.env)
        self.searches.append(stats)
        self.last_search = stats
        self.plan = list(plan if plan is not None else stats.plan)
        self.predicted = list(predicted)
