"""A highway-env episode's state, exported into one row of a ``TwinBatch`` (for replays and fidelity tests).

Everything a frame reads is taken from the live env: every car's position, heading, speed, lane,
route and target lane, crash and pending impact, IDM parameters and yielding, the tow clocks, the
ego's command and the road's frame counter. What the export cannot carry is highway-env's random
stream: from the exported state on, the twin spawns from its own seed.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from mtd_ros.core.scenario import STYLES
from mtd_ros.core.tasks import TASKS
from mtd_ros.twin.road import ROAD
from mtd_ros.twin.state import EGO, TwinState

if TYPE_CHECKING:
    from mtd_ros.sim.env import IntersectionTaskEnv
    from mtd_ros.twin.batch import TwinBatch


def export_state(env: IntersectionTaskEnv, slots: int) -> TwinState:
    """The env as it stands, as a one-row ``TwinState`` (slot 0 the ego, the others in road order)."""
    vehicles = list(env.road.vehicles)
    ego = env.vehicle
    others = [v for v in vehicles if v is not ego]
    if len(others) > slots - 1:
        raise ValueError(f"the env has {len(others)} human drivers; the twin row has {slots - 1} slots")
    st = TwinState.empty(1, slots)
    st.task[0] = TASKS.index(env.task)
    st.command[0] = ego.command
    st.road_steps[0] = env.road.steps
    st.steps[0] = env.steps // max(1, env.config["simulation_frequency"] // env.config["policy_frequency"])
    st.time[0] = env.time
    st.next_rank[0] = len(vehicles)
    st.background_crashes[0] = getattr(env, "background_crashes", 0)
    st.background_gridlocks[0] = getattr(env, "background_gridlocks", 0)
    for slot, v in enumerate([ego, *others]):
        st.alive[0, slot] = True
        st.x[0, slot], st.y[0, slot] = v.position
        st.heading[0, slot], st.speed[0, slot] = v.heading, v.speed
        st.lane[0, slot] = ROAD.number(v.lane_index)
        route = [ROAD.number(lane) for lane in (v.route or [v.lane_index])]
        st.leg[0, slot] = 3 - len(route)
        st.route[0, slot, 3 - len(route):] = route
        target = ROAD.number(v.target_lane_index)
        if route[0] != target:
            raise ValueError(f"vehicle {slot}: target lane {v.target_lane_index} is not the head of its route")
        st.crashed[0, slot] = v.crashed
        if v.impact is not None:
            st.impact[0, slot], st.has_impact[0, slot] = v.impact, True
        st.rank[0, slot] = vehicles.index(v)
        if slot != EGO:
            st.target_speed[0, slot], st.delta[0, slot] = v.target_speed, v.DELTA
            st.time_wanted[0, slot], st.distance_wanted[0, slot] = v.TIME_WANTED, v.DISTANCE_WANTED
            st.comfort_acc_max[0, slot], st.comfort_acc_min[0, slot] = v.COMFORT_ACC_MAX, v.COMFORT_ACC_MIN
            st.yielding[0, slot] = bool(getattr(v, "is_yielding", False))
            st.style[0, slot] = list(STYLES).index(getattr(v, "style", "normal"))
            last = getattr(v, "last_position", None)
            if last is not None:
                st.last_x[0, slot], st.last_y[0, slot] = last
            st.stop_time[0, slot] = getattr(v, "junction_stop_time", 0.0)
    return st


def load_into(batch: TwinBatch, row: int, env: IntersectionTaskEnv, seed: int) -> None:
    """Continue ``env``'s episode in ``row`` of ``batch``; later spawns draw from ``seed``."""
    load_state(batch, row, export_state(env, batch.slots), seed)


def load_state(batch: TwinBatch, row: int, state: TwinState, seed: int) -> None:
    """Put a one-row exported ``state`` into ``row`` of ``batch``; later spawns draw from ``seed``."""
    batch.draws.seed(np.array([row]), np.array([seed]))
    batch.state.put(np.array([row]), state)
    batch.tasks[row] = state.task[0]
    batch.seeds[row] = seed
    batch.outcome[row] = 0
    batch.returns[row] = 0.0
