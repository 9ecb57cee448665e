"""``imagine`` on the twin: the scene of an observation as rows of a ``TwinBatch``, and the check played on them.

``observed_scene(obs, slots)`` is the part of ``mtd_ros.planning.imagine``'s scene the ego sees, as one
``TwinState`` row: the ego (slot 0) on the lane of its task's route that fits its position and heading best, and
every observed car (slots 1.., in the observation's order, which is their order on the road) at its observed
position, heading and speed, on highway-env's closest lane (``mtd_ros.twin.dynamics.closest_lanes``). A car in the
junction or on its exit keeps the exit its lane leads to (``kept_exit``); a car on its approach lane
(``approaching``) has its turn left to the draw. ``imagine_futures(obs, seeds, config, slots)`` repeats that row
once per seed and draws each row's hidden parts as ``imagine`` draws them, from the same streams: the turn of
every car on its approach lane, the style (and IDM exponent) of every car, and the seed of the stream that spawns
new cars (the twin's own spawn stream: a twin future spawns other cars than the highway future of the same seed).
For one seed the rebuilt row is the highway scene ``imagine`` builds, exported (``mtd_ros.twin.export``), car for
car: tests/test_twin_check.py checks it.

``TwinFuturesCheck`` is ``FuturesCheck`` with its futures played on the twin: every plan the check may weigh
(the proposal, then ``_plans``) on every future, as ``len(plans) x futures`` rows of one ``TwinBatch`` stepped
together, the rule driving the rows on (or the plan's action held); a future crashes as ``_crashes`` counts it
(the outcome once the row's episode ends, or after ``horizon`` decisions). The decision is the one
``FuturesCheck`` takes on those counts. Every plan is played at once, so ``deadline`` cuts nothing. This is
``gpt:check=imagined,check_backend=twin`` (``imagined_check``).

The futures run at the check's ``frequency``; the twin regulates the road as highway-env does at any frame time
(every ``int(1 / dt / 2)`` frames: every 7th at 15 Hz, every 2nd at 5 Hz). With spawns off, the twin's counts are
highway-env's at 5 and at 15 Hz (tests/test_twin_check.py).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np

from mtd_ros.core.scenario import FEATURES, STYLES, ScenarioConfig
from mtd_ros.core.tasks import DESTINATIONS, TASKS
from mtd_ros.planning.futures import FuturesCheck, Plan
from mtd_ros.planning.imagine import _state, approaching, draw_exit, kept_exit, stream_seeds
from mtd_ros.twin.batch import NONE, OUTCOME_NAMES, TwinBatch
from mtd_ros.twin.dynamics import closest_lanes
from mtd_ros.twin.road import ROAD
from mtd_ros.twin.state import EGO, TwinState
from mtd_ros.twin.traffic import STYLE_PARAMS
from mtd_ros.wire.messages import Observation

_PRESENCE = FEATURES.index("presence")
DELTA_RANGE = (3.5, 4.5)
"""``IDMVehicle.DELTA_RANGE``: the IDM exponent a driver's ``randomize_behavior`` draws"""


def _arm(node: str) -> int:
    return int(node.lstrip("oril"))


def observed_scene(obs: Observation, slots: int, config: ScenarioConfig | None = None
                   ) -> tuple[TwinState, np.ndarray]:
    """What the ego sees of ``obs``, as one twin row (the module docstring), and a (slots,) mask of the cars whose
    turn is hidden (on their approach lane: their route is left to ``draw_hidden``). Their styles are left unset."""
    config = config or ScenarioConfig()
    m = obs.matrix
    if m.ndim != 2 or m.shape[1] != len(FEATURES) or not m[0, _PRESENCE]:
        raise ValueError(f"observed_scene: needs a (vehicles, {len(FEATURES)}) observation whose first row is the "
                         f"ego, got shape {m.shape}")
    rows = [0] + [i for i in range(1, len(m)) if m[i, _PRESENCE] >= 0.5]
    if len(rows) > slots:
        raise ValueError(f"observed_scene: {len(rows)} vehicles for {slots} slots")
    st = TwinState.empty(1, slots)
    for slot, i in enumerate(rows):
        position, heading, speed = _state(m[i])
        st.alive[0, slot] = True
        st.x[0, slot], st.y[0, slot] = position
        st.heading[0, slot], st.speed[0, slot] = heading, speed
        st.rank[0, slot] = slot
    s, lat = ROAD.coordinates(st.x[0], st.y[0])  # (slots, lanes)
    lanes = closest_lanes(st.heading[0], s, lat)
    exit_ = int(DESTINATIONS[obs.task][1:])
    route = ROAD.routes[0, exit_]
    off_route = np.where(np.isin(np.arange(ROAD.count), route), 0.0, np.inf)
    lanes[EGO] = closest_lanes(st.heading[0, EGO], s[EGO], lat[EGO] + off_route)  # imagine's ego: on its route
    hidden = np.zeros(slots, bool)
    for slot in range(len(rows)):
        name = ROAD.names[lanes[slot]]
        if slot == EGO:
            entry, exit_to = 0, exit_
        elif approaching(name):
            hidden[slot] = True
            continue
        else:
            exit_to = _arm(kept_exit(name))
            entry = _arm(name[0]) if name[0].startswith("ir") else (exit_to + 2) % 4  # any entry: legs before unused
        lane_route = ROAD.routes[entry, exit_to]
        leg = int(np.flatnonzero(lane_route == lanes[slot])[0])
        st.leg[0, slot] = leg
        st.route[0, slot, leg:] = lane_route[leg:]  # as highway-env's route: from the car's lane on
    st.lane[0] = np.where(st.alive[0], lanes, 0)
    st.task[0] = TASKS.index(obs.task)
    st.time[0] = float(obs.stamp)
    st.steps[0] = int(obs.step)
    st.road_steps[0] = 3 * config.simulation_frequency  # the template's road clock: its 3 s of warm-up
    st.next_rank[0] = len(rows)
    return st, hidden


def draw_hidden(scene: TwinState, hidden: np.ndarray, seeds: Sequence[Any], config: ScenarioConfig | None = None
                ) -> tuple[TwinState, np.ndarray]:
    """``scene`` (one row of ``observed_scene``) once per seed, each row's hidden parts drawn from its seed as
    ``imagine`` with ``draw_prior`` draws them (the turns from the scene's stream, the styles from the drivers'
    stream, car by car in slot order); and each row's spawn seed (for ``Draws.seed``)."""
    config = config or ScenarioConfig()
    weights = np.asarray(config.style_weights, dtype=float)
    p = weights / weights.sum()
    k = len(seeds)
    futures = scene.repeat(k)
    spawns = np.zeros(k, dtype=np.int64)
    humans = np.flatnonzero(scene.alive[0])[1:]
    for row, seed in enumerate(seeds):
        rng = np.random.default_rng(seed)
        spawns[row], drivers_seed = stream_seeds(rng)
        drivers = np.random.default_rng(drivers_seed)
        for slot in humans:
            if hidden[slot]:
                origin = _arm(ROAD.names[scene.lane[0, slot]][0])
                futures.route[row, slot] = ROAD.routes[origin, draw_exit(origin, rng)]
                futures.leg[row, slot] = 0
            futures.delta[row, slot] = drivers.uniform(*DELTA_RANGE)
            futures.style[row, slot] = int(drivers.choice(len(STYLES), p=p))
    params = STYLE_PARAMS[futures.style[:, humans]]
    futures.time_wanted[:, humans], futures.distance_wanted[:, humans] = params[..., 0], params[..., 1]
    futures.comfort_acc_max[:, humans], futures.comfort_acc_min[:, humans] = params[..., 2], params[..., 3]
    futures.target_speed[:, humans] = ROAD.speed_limit[futures.lane[:, humans]] * params[..., 4]
    return futures, spawns


def imagine_futures(obs: Observation, seeds: Sequence[Any], config: ScenarioConfig | None = None,
                    slots: int = 24) -> tuple[TwinState, np.ndarray]:
    """``imagine(obs, seed, ...)`` for every seed, as rows of a ``TwinState``, and their spawn seeds: what
    ``TwinBatch`` rows take (``batch.state``, ``batch.draws.seed``)."""
    scene, hidden = observed_scene(obs, slots, config)
    return draw_hidden(scene, hidden, seeds, config)


class TwinFuturesCheck(FuturesCheck):
    """``FuturesCheck`` with every plan played on twin futures at once (the module docstring)."""

    def __init__(self, futures: int = 3, horizon: int = 6, frequency: int = 15, accept: int = 0,
                 scenario: ScenarioConfig | None = None, name: str = "imagined") -> None:
        config = scenario or ScenarioConfig()
        super().__init__(self._no_future, lambda obs: self.rule.on_exit(obs.matrix, obs.task), futures=futures,
                         horizon=horizon, frequency=frequency, accept=accept, scenario=config, name=name)
        self.config = config
        self.twin_config = dataclasses.replace(config, simulation_frequency=self.frequency)
        self.played = 0
        """futures played over the check's life (rows of its batches)"""

    @staticmethod
    def _no_future(obs: Observation, seed: list[int]) -> Any:
        raise NotImplementedError("TwinFuturesCheck plays its futures on the twin, not on highway-env futures")

    def __call__(self, obs: Observation, proposal: int) -> int:
        scene = self.scene = self._scene(obs)
        if self.late or not self._matters(obs, proposal):
            return proposal
        self.checked += 1
        plans = [(proposal, False), *self._plans(obs, proposal)]
        counts = self.play(scene, self.seeds(obs), plans)
        if counts[0] <= self._tolerance(obs):
            return proposal
        best = (self._to_beat(counts[0]), 0, -proposal)
        for (action, _), crashes in zip(plans[1:], counts[1:]):
            best = min(best, (min(crashes, best[0]), 1, -action))  # counted up to the count to beat, as highway's
        action = -best[2]
        self.overruled += action != proposal
        return action

    def counts(self, obs: Observation, scene: Observation | None = None, hold: bool = False) -> list[int]:
        return self.play(obs if scene is None else scene, self.seeds(obs), [(a, hold) for a in (0, 1, 2)])

    def slots(self, scene: Observation) -> int:
        """A row's vehicle slots: the observed cars and one spawn per decision played, with one to spare."""
        return len(scene.matrix) + self.horizon + 2

    def play(self, scene: Observation, seeds: list[list[int]], plans: list[Plan]) -> list[int]:
        """In how many of the futures of ``scene`` (one per seed) the ego crashes after each plan: its action, then
        the rule (or the action held) for ``horizon`` decisions."""
        k, n = len(seeds), len(plans)
        slots = self.slots(scene)
        config = dataclasses.replace(self.twin_config, vehicles_count=len(scene.matrix))
        futures, spawns = imagine_futures(scene, seeds, self.config, slots)
        batch = TwinBatch(k * n, scene.task, config, slots)
        batch.state = futures.repeat(n)  # row f * n + p: future f, plan p
        batch.draws.seed(np.arange(k * n), np.repeat(spawns, n))
        first = np.tile([action for action, _ in plans], k)
        held = np.tile([hold for _, hold in plans], k)
        result = batch.step(first)
        final, steps = result.obs.copy(), np.ones(k * n, dtype=np.int64)
        for _ in range(self.horizon):
            live = batch.outcome == NONE
            if not live.any():
                break
            actions = first.copy()
            for row in np.flatnonzero(live & ~held):
                actions[row] = self.rule.decide(result.obs[row].astype(float), scene.task)
            result = batch.step(actions)
            final[live], steps[live] = result.obs[live], steps[live] + 1
        self.played += k * n
        failed = [self._failed(self._ended(scene, final[row], int(batch.outcome[row]), int(steps[row])))
                  for row in range(k * n)]
        return np.asarray(failed, dtype=np.int64).reshape(k, n).sum(axis=0).tolist()

    def _ended(self, scene: Observation, matrix: np.ndarray, outcome: int, steps: int) -> Observation:
        """A future's last observation, as ``_failed`` reads it."""
        name = OUTCOME_NAMES[outcome]
        return Observation(episode=scene.episode, step=scene.step + steps, task=scene.task, seed=scene.seed,
                           features=FEATURES, matrix=matrix.astype(float), done=name is not None, outcome=name,
                           stamp=float(scene.stamp) + steps / self.config.policy_frequency)


__all__ = ["DELTA_RANGE", "TwinFuturesCheck", "draw_hidden", "imagine_futures",
           "observed_scene"]
