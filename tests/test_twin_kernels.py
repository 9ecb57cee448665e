"""The frame's compiled lane searches (``mtd_ros.twin.kernels``) give the array code's numbers they replaced: every
car's coordinates on every lane and its closest lane, and the leader each car follows, on the cars of twin
episodes played for a while (seeds 7200 onwards; nothing tuned on them)."""

from __future__ import annotations

import numpy as np

from mtd_ros.core.tasks import TASKS
from mtd_ros.twin.batch import TwinBatch
from mtd_ros.twin.dynamics import NEIGHBOUR_MARGIN, ON_LANE_END, Cars, closest_lanes, leaders
from mtd_ros.twin.road import ROAD, VEHICLE_LENGTH, wrap_to_pi


def array_coordinates(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The array code ``Road.coordinates`` was: the straight lanes by projection, the arcs by angle."""
    x, y = x[..., None], y[..., None]
    s = np.empty(x.shape[:-1] + (ROAD.count,))
    lat = np.empty_like(s)
    k = ROAD.straight
    dx, dy = x - ROAD.origin[k, 0], y - ROAD.origin[k, 1]
    s[..., k] = dx * ROAD.axes[k, 0] + dy * ROAD.axes[k, 1]
    lat[..., k] = dx * ROAD.axes[k, 2] + dy * ROAD.axes[k, 3]
    k = ROAD.circular
    dx, dy = x - ROAD.origin[k, 0], y - ROAD.origin[k, 1]
    phase, radius, turn = ROAD.start_phase[k], ROAD.radius[k], ROAD.turn[k]
    phi = phase + wrap_to_pi(np.arctan2(dy, dx) - phase)
    s[..., k] = turn * (phi - phase) * radius
    lat[..., k] = turn * (radius - np.hypot(dx, dy))
    return s, lat


def array_leaders(cars: Cars, s: np.ndarray, lat: np.ndarray, m: np.ndarray, lanes: np.ndarray) -> np.ndarray:
    """The array code the leader search was: a (cars, lanes) table of what a search from each lane sees of every
    car, then the nearest one ahead in each follower's row."""
    on = (np.abs(lat) <= 2.0 + NEIGHBOUR_MARGIN) & (s >= -VEHICLE_LENGTH) & (s < ON_LANE_END)
    seen = np.full((cars.count, ROAD.count), np.inf)
    for k in reversed(range(ROAD.search.shape[1])):  # the first searched lane wins
        lanes_k = np.flatnonzero(ROAD.search[:, k] >= 0)
        searched, offset = ROAD.search[lanes_k, k], ROAD.search_offset[lanes_k, k]
        seen[:, lanes_k] = np.where(on[:, searched], s[:, searched] + offset, seen[:, lanes_k])
    table = np.full(cars.index.shape + (ROAD.count,), np.inf)
    table[cars.row, cars.slot] = seen
    table = table.reshape(-1)
    slots = cars.index.shape[1]
    row = cars.row[m]
    s_v = table[((row * slots) * ROAD.count + lanes)[:, None] + np.arange(slots) * ROAD.count]
    s_i = s[m, lanes]
    value = np.where(s_i[:, None] <= s_v, s_v, np.inf)
    value[np.arange(len(m)), cars.slot[m]] = np.inf
    nearest = value.min(axis=1)
    front = np.argmax(np.where(value == nearest[:, None], cars.rank_table[row], -1), axis=1)
    return np.where(nearest < np.inf, cars.index[row, front], -1)


def test_the_compiled_lane_searches_equal_the_array_code_on_played_episodes():
    batch = TwinBatch(48, [TASKS[i % 3] for i in range(48)])
    batch.reset(7200 + np.arange(48))
    rng = np.random.default_rng(3)
    checked = followers = 0
    for _ in range(12):
        batch.step(rng.integers(0, 3, batch.batch))
        head = batch.state.head(batch.state.used_slots())
        cars = Cars.take(head)
        s, lat, closest = ROAD.locate(cars.x, cars.y, cars.heading)
        s_ref, lat_ref = array_coordinates(cars.x, cars.y)
        np.testing.assert_array_equal(s, s_ref)
        np.testing.assert_array_equal(lat, lat_ref)
        np.testing.assert_array_equal(closest, closest_lanes(cars.heading, s_ref, lat_ref))
        m = np.flatnonzero(~cars.ego)
        for lanes in (closest[m], cars.target[m]):
            got = leaders(cars, s, lat, m, lanes)
            np.testing.assert_array_equal(got, array_leaders(cars, s, lat, m, lanes))
            followers += int((got >= 0).sum())
        checked += cars.count
    assert checked > 3000 and followers > 300  # enough cars, and enough of them behind another
