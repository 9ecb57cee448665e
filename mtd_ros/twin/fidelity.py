"""How closely the twin follows highway-env, open loop: the same state, the same actions, spawning held out.

``open_loop(task, states, seed)`` plays highway-env episodes of seeds ``seed, seed + 1, ...`` with random
actions, new spawns switched off after a random 0-7 steps; every other state from then on is exported into
a row of one ``TwinBatch``, which plays the ``steps`` actions that followed it in highway-env (spawns off too). A state *matches*
when every car present at the export stays within ``tolerance_m`` of its highway-env position and
``tolerance_speed`` of its speed at every step until the episode ends (or ``steps`` are played), and
the set of cars on the road is the same; the *outcome* matches when both end the same way (or both
still run). ``tests/test_twin_open_loop.py`` pins the rates; ``mtd twin open-loop`` prints them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mtd_ros.core.scenario import ScenarioConfig
from mtd_ros.twin.batch import DEFAULT_SLOTS, OUTCOME_NAMES, TwinBatch
from mtd_ros.twin.export import export_state, load_state


@dataclass
class OpenLoopReport:
    task: str
    states: int
    matched: int
    outcomes_matched: int
    worst_position: float  # [m] over the matched and unmatched states, the largest error at any step
    worst_speed: float
    mismatches: list[dict] = field(default_factory=list)  # the first few, to look at

    @property
    def match_rate(self) -> float:
        return self.matched / max(self.states, 1)

    @property
    def outcome_rate(self) -> float:
        return self.outcomes_matched / max(self.states, 1)

    def to_dict(self) -> dict:
        return {"task": self.task, "states": self.states, "matched": self.matched, "match_rate": self.match_rate,
                "outcomes_matched": self.outcomes_matched, "outcome_rate": self.outcome_rate,
                "worst_position_m": self.worst_position, "worst_speed_mps": self.worst_speed,
                "mismatches": self.mismatches[:5]}


def _episode_states(task: str, seed: int, config: ScenarioConfig, steps: int, slots: int) -> list[tuple]:
    """States of one highway-env episode (random actions; spawns for a random 0-7 steps, then none), each
    exported with the actions and the trace that follow it: ``(seed, state, actions, trace, outcome)``."""
    from mtd_ros.sim.env import make_env

    rng = np.random.default_rng(seed)
    env = make_env(task, config)
    env.reset(seed=seed)
    spawning = int(rng.integers(0, 8))
    exported, actions, traces, outcome = [], [], [], None
    for k in range(int(config.duration * config.policy_frequency)):
        if k == spawning:
            env.config["spawn_probability"] = 0.0
        if k >= spawning:
            exported.append((k, export_state(env, slots), [env.vehicle] + [v for v in env.road.vehicles
                                                                              if v is not env.vehicle]))
        actions.append(int(rng.integers(3)))
        _, _, terminated, truncated, info = env.step(actions[-1])
        traces.append({id(v): (v.position.copy(), v.speed) for v in env.road.vehicles})
        if terminated or truncated:
            outcome = info["outcome"] or "timeout"
            break
    end = len(actions)
    out = []
    for k, state, cars in exported:
        window = range(k, min(k + steps, end))
        trace = [[traces[t].get(id(v)) for v in cars] for t in window]
        out.append((seed, state, [actions[t] for t in window], trace, outcome if k + steps >= end else None))
    return out


def open_loop(task: str, states: int = 200, seed: int = 0, steps: int = 10, tolerance_m: float = 0.01,
              tolerance_speed: float = 0.01, config: ScenarioConfig | None = None,
              slots: int = DEFAULT_SLOTS) -> OpenLoopReport:
    config = config or ScenarioConfig()
    samples: list[tuple] = []
    k = 0
    while len(samples) < states:
        samples += _episode_states(task, seed + k, config, steps, slots)[::2]
        k += 1
    samples = samples[:states]
    batch = TwinBatch(len(samples), task, config.replace(spawn_probability=0.0), slots=slots)
    for row, (sample_seed, state, *_rest) in enumerate(samples):
        load_state(batch, row, state, sample_seed)
    errors_m = np.zeros(len(samples))
    errors_v = np.zeros(len(samples))
    same_cars = np.ones(len(samples), bool)
    ended: list[str | None] = [None] * len(samples)
    for t in range(steps):
        actions = [s[2][t] if t < len(s[2]) else 1 for s in samples]
        result = batch.step(actions)
        st = batch.state
        for row, (_seed, _env, acts, trace, _outcome) in enumerate(samples):
            if t >= len(acts) or ended[row] is not None:
                continue
            for slot, seen in enumerate(trace[t]):
                if seen is None:
                    same_cars[row] &= not st.alive[row, slot]
                    continue
                if not st.alive[row, slot]:
                    same_cars[row] = False
                    continue
                position, speed = seen
                errors_m[row] = max(errors_m[row], float(np.hypot(st.x[row, slot] - position[0],
                                                                   st.y[row, slot] - position[1])))
                errors_v[row] = max(errors_v[row], abs(float(st.speed[row, slot]) - speed))
            if result.outcome[row]:
                ended[row] = OUTCOME_NAMES[result.outcome[row]]
    matched = same_cars & (errors_m <= tolerance_m) & (errors_v <= tolerance_speed)
    outcomes = np.array([ended[row] == s[4] for row, s in enumerate(samples)])
    mismatches = [{"seed": samples[row][0], "position_m": float(errors_m[row]), "speed_mps": float(errors_v[row]),
                   "same_cars": bool(same_cars[row]), "twin": ended[row], "highway": samples[row][4]}
                  for row in np.flatnonzero(~matched | ~outcomes)]
    return OpenLoopReport(task, len(samples), int(matched.sum()), int(outcomes.sum()), float(errors_m.max()),
                          float(errors_v.max()), mismatches)


# --- closed loop: the rates of whole episodes, and the traffic -----------------------------------------------------

OUTCOMES = ("arrived", "crashed", "timeout")


def two_proportion_p(x1: int, n1: int, x2: int, n2: int) -> float:
    """Two-sided p-value of the pooled two-proportion z-test (1.0 where both rates are 0 or both 1)."""
    pooled = (x1 + x2) / (n1 + n2)
    se = math.sqrt(pooled * (1 - pooled) * (1 / n1 + 1 / n2))
    if se == 0:
        return 1.0
    return math.erfc(abs(x1 / n1 - x2 / n2) / se / math.sqrt(2))


def compare_rates(highway: dict, twin: dict, alpha: float = 0.05) -> list[dict]:
    """Per policy, task and outcome: both rates, their difference and the test's p (``mtd evaluate --json`` docs)."""
    rows = []
    for label, tasks in highway["summary"].items():
        if label not in twin["summary"]:
            continue
        for task, h in tasks.items():
            t = twin["summary"][label].get(task)
            if t is None:
                continue
            for outcome in OUTCOMES:
                x1, x2 = h[outcome]["count"], t[outcome]["count"]
                p = two_proportion_p(x1, h["n"], x2, t["n"])
                rows.append({"policy": label, "task": task, "outcome": outcome, "highway": x1 / h["n"],
                             "highway_ci95": h[outcome]["ci95"], "twin": x2 / t["n"], "twin_ci95": t[outcome]["ci95"],
                             "n_highway": h["n"], "n_twin": t["n"], "p": p, "same": p >= alpha})
    return rows


def traffic(backend: str, task: str, episodes: int, seed: int, config: ScenarioConfig | None = None) -> dict:
    """The traffic an always-waiting ego sees (slow down every step, so episodes run their whole duration): per
    episode, the mean cars on the road and in the observation per step, and the cars entering the junction per
    minute (the tests run on the episodes' figures, whose steps are not independent)."""
    config = config or ScenarioConfig()
    on_road, in_view, per_minute = [], [], []
    if backend == "highway":
        from mtd_ros.sim.env import make_env

        env = make_env(task, config)
        for e in range(episodes):
            obs, _ = env.reset(seed=seed + e)
            entered: set = set()  # the cars themselves: an id() can be reused once a car is gone
            done, road, view = False, [], []
            while not done:
                obs, _, terminated, truncated, _ = env.step(0)
                done = terminated or truncated
                road.append(len(env.road.vehicles) - 1)
                view.append(int((obs[1:, 0] > 0.5).sum()))
                entered |= {v for v in env.road.vehicles if v is not env.vehicle and v.lane_index[0][:2] == "ir"}
            on_road.append(np.mean(road))
            in_view.append(np.mean(view))
            per_minute.append(len(entered) / (len(road) / config.policy_frequency / 60))
    else:
        from mtd_ros.twin.road import ROAD

        batch = TwinBatch(episodes, task, config)
        obs = batch.reset(seed + np.arange(episodes))
        entered_sets: list[set[int]] = [set() for _ in range(episodes)]
        steps = np.zeros(episodes)
        road, view = np.zeros(episodes), np.zeros(episodes)
        for _ in range(int(config.duration * config.policy_frequency)):
            live = batch.outcome == 0
            if not live.any():
                break
            result = batch.step(np.zeros(episodes, dtype=int))
            st = batch.state
            humans = st.alive.copy()
            humans[:, 0] = False
            road += np.where(live, humans.sum(axis=1), 0)
            view += np.where(live, (result.obs[:, 1:, 0] > 0.5).sum(axis=1), 0)
            steps += live
            junction = humans & ROAD.from_junction[st.lane]
            for row in np.flatnonzero(live):
                entered_sets[row] |= set(st.rank[row, junction[row]].tolist())
        on_road, in_view = list(road / steps), list(view / steps)
        per_minute = [len(s) / (n / config.policy_frequency / 60) for s, n in zip(entered_sets, steps)]
    return {"backend": backend, "task": task, "episodes": episodes, "seed": seed,
            "cars_on_road": _mean_sd(on_road), "cars_in_view": _mean_sd(in_view),
            "junction_arrivals_per_minute": _mean_sd(per_minute)}


def _mean_sd(values: list[float]) -> dict:
    a = np.asarray(values, dtype=float)
    return {"mean": float(a.mean()), "sd": float(a.std(ddof=1)) if len(a) > 1 else 0.0, "n": len(a)}


def two_mean_p(a: dict, b: dict) -> float:
    """Two-sided p of the normal approximation to Welch's test on two means (``_mean_sd`` dicts)."""
    se = math.sqrt(a["sd"] ** 2 / a["n"] + b["sd"] ** 2 / b["n"])
    return 1.0 if se == 0 else math.erfc(abs(a["mean"] - b["mean"]) / se / math.sqrt(2))
