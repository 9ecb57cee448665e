"""The frame's compiled loops (``mtd_ros.twin.kernels``) give the numbers of the array code they replaced (kept
here as it was): every car's coordinates on every lane and its closest lane, the leader each car follows, the road
rules' predictions and conflicts, and the collisions' separating axes, on the cars of twin episodes played for a
while (seeds 7200 and 7300 onwards; nothing tuned on them)."""

from __future__ import annotations

import numpy as np

from mtd_ros.core.tasks import TASKS
from mtd_ros.twin import kernels
from mtd_ros.twin.batch import TwinBatch
from mtd_ros.twin.dynamics import (
    DIAGONAL,
    NEIGHBOUR_MARGIN,
    ON_LANE_END,
    PREDICTION_TIMES,
    WIDTH,
    Cars,
    closest_lanes,
    leaders,
    on_lane,
    predict,
)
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



# the array code the kernels replaced, as it was (mtd_ros/twin/dynamics.py before them)

def array_predict(cars: Cars, s: np.ndarray, m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``predict_trajectory_constant_speed`` of the cars ``m``: (x, y, heading) at ``PREDICTION_TIMES``, (M, T)."""
    longitudinal = on_lane(s, cars.lane[m], m)[:, None] + cars.speed[m][:, None] * PREDICTION_TIMES
    route = cars.route[m]
    leg = np.broadcast_to(cars.leg[m][:, None], longitudinal.shape)
    for _ in range(2):
        lane = np.take_along_axis(route, leg, axis=1)
        nxt = np.take_along_axis(route, np.minimum(leg + 1, 2), axis=1)
        further = (leg < 2) & (nxt >= 0) & (longitudinal > ROAD.length[lane])
        longitudinal = np.where(further, longitudinal - ROAD.length[lane], longitudinal)
        leg = np.where(further, leg + 1, leg)
    lane = np.take_along_axis(route, leg, axis=1)
    x, y = ROAD.position(lane, longitudinal)
    return x, y, ROAD.heading_at(lane, longitudinal)


def _corners(x: np.ndarray, y: np.ndarray, heading: np.ndarray, length: float, width: float,
             midpoints: bool) -> tuple[np.ndarray, np.ndarray]:
    """``rect_corners`` (with midpoints and centre: 9 points) or ``polygon`` (4 corners), points on the last axis."""
    hl, hw = length / 2, width / 2
    if midpoints:
        local = np.array([[-hl, -hw], [-hl, hw], [hl, hw], [hl, -hw], [0, 0], [-hl, 0], [hl, 0], [0, -hw], [0, hw]])
    else:
        local = np.array([[-hl, -hw], [-hl, hw], [hl, hw], [hl, -hw]])
    c, s = np.cos(heading)[..., None], np.sin(heading)[..., None]
    return c * local[:, 0] - s * local[:, 1] + x[..., None], s * local[:, 0] + c * local[:, 1] + y[..., None]


def _corner_inside(a: tuple, b: tuple, length: float, width: float) -> np.ndarray:
    """``has_corner_inside(a, b)`` for arrays of rectangles (x, y, heading); highway-env rotates by +angle."""
    px, py = _corners(*a, length, width, midpoints=True)
    c, s = np.cos(b[2])[..., None], np.sin(b[2])[..., None]
    dx, dy = px - b[0][..., None], py - b[1][..., None]
    u, w = c * dx - s * dy, s * dx + c * dy
    return ((-length / 2 <= u) & (u <= length / 2) & (-width / 2 <= w) & (w <= width / 2)).any(axis=-1)


def _separating_axes(ax: np.ndarray, ay: np.ndarray, bx: np.ndarray, by: np.ndarray, disp: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``utils.are_polygons_intersecting`` for P pairs of 4-corner polygons: (intersecting, will, translation)."""
    normals = []
    for px, py in ((ax, ay), (bx, by)):
        nx = -np.roll(py, -1, axis=-1) + py
        ny = np.roll(px, -1, axis=-1) - px
        norm = np.hypot(nx, ny)
        normals.append((nx / norm, ny / norm))
    nx = np.concatenate([normals[0][0], normals[1][0]], axis=-1)[..., None]  # (P, 8, 1)
    ny = np.concatenate([normals[0][1], normals[1][1]], axis=-1)[..., None]
    pa = nx * ax[:, None, :] + ny * ay[:, None, :]
    pb = nx * bx[:, None, :] + ny * by[:, None, :]
    min_a, max_a, min_b, max_b = pa.min(-1), pa.max(-1), pb.min(-1), pb.max(-1)

    def interval(lo_a, hi_a, lo_b, hi_b):
        return np.where(lo_a < lo_b, lo_b - hi_a, lo_a - hi_b)

    intersecting = (interval(min_a, max_a, min_b, max_b) <= 0).all(axis=-1)
    projection = nx[..., 0] * disp[:, None, 0] + ny[..., 0] * disp[:, None, 1]
    min_a = np.where(projection < 0, min_a + projection, min_a)
    max_a = np.where(projection < 0, max_a, max_a + projection)
    distance = interval(min_a, max_a, min_b, max_b)
    will = (distance <= 0).all(axis=-1)
    k = np.argmin(np.abs(distance), axis=-1)
    rows = np.arange(len(k))
    axis_x, axis_y = nx[rows, k, 0], ny[rows, k, 0]
    cx, cy = ax.mean(-1) - bx.mean(-1), ay.mean(-1) - by.mean(-1)
    sign = np.where(cx * axis_x + cy * axis_y > 0, 1.0, -1.0)
    magnitude = np.abs(distance[rows, k])
    return intersecting, will, np.stack([magnitude * sign * axis_x, magnitude * sign * axis_y], axis=-1)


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


def array_conflicts(cars: Cars, px: np.ndarray, py: np.ndarray, ph: np.ndarray, i: np.ndarray,
                    j: np.ndarray) -> np.ndarray:
    """The pairs the array code of ``regulate`` found in conflict (their numbers, sorted)."""
    near = np.hypot(px[j] - px[i], py[j] - py[i]) <= VEHICLE_LENGTH
    p, t = np.nonzero(near)
    a = (px[i[p], t], py[i[p], t], ph[i[p], t])
    c = (px[j[p], t], py[j[p], t], ph[j[p], t])
    size = (1.5 * VEHICLE_LENGTH, 0.9 * WIDTH)
    return np.unique(p[_corner_inside(a, c, *size) | _corner_inside(c, a, *size)])


def test_the_compiled_road_rules_and_collisions_equal_the_array_code_on_played_episodes():
    """Predictions along the routes, the pairs in conflict, and the separating axes of every pair of cars within
    reach (touching, about to touch, the translation), with the cars pushed together so that many pairs touch."""
    batch = TwinBatch(64, [TASKS[i % 3] for i in range(64)])
    batch.reset(7300 + np.arange(64))
    rng = np.random.default_rng(4)
    pairs = touching_pairs = conflicting = 0
    for _ in range(15):
        batch.step(rng.integers(0, 3, batch.batch))
        cars = Cars.take(batch.state.head(batch.state.used_slots()))
        s, lat, _ = ROAD.locate(cars.x, cars.y, cars.heading)
        m = np.arange(cars.count)
        for got, want in zip(predict(cars, s, m), array_predict(cars, s, m)):
            np.testing.assert_array_equal(got, want)
        px, py, ph = array_predict(cars, s, m)
        _, i, j = cars.pairs
        found = np.flatnonzero(kernels.conflicts(i, j, px, py, ph, VEHICLE_LENGTH, 1.5 * VEHICLE_LENGTH, 0.9 * WIDTH))
        np.testing.assert_array_equal(found, array_conflicts(cars, px, py, ph, i, j))
        conflicting += len(found)
        squeezed = (cars.x * 0.8, cars.y * 0.8, cars.heading)  # nearer each other: more pairs touch
        near = np.flatnonzero(np.hypot(squeezed[0][j] - squeezed[0][i], squeezed[1][j] - squeezed[1][i])
                              <= DIAGONAL + cars.speed[i] * 0.1)
        a, b = i[near], j[near]
        got = kernels.separating_axes(a, b, *squeezed, cars.speed, 1 / 15, VEHICLE_LENGTH, WIDTH)
        ax, ay = _corners(squeezed[0][a], squeezed[1][a], cars.heading[a], VEHICLE_LENGTH, WIDTH, midpoints=False)
        bx, by = _corners(squeezed[0][b], squeezed[1][b], cars.heading[b], VEHICLE_LENGTH, WIDTH, midpoints=False)
        ha, hb, va, vb, dt = cars.heading[a], cars.heading[b], cars.speed[a], cars.speed[b], 1 / 15
        disp = np.stack([va * np.cos(ha) * dt - vb * np.cos(hb) * dt, va * np.sin(ha) * dt - vb * np.sin(hb) * dt], -1)
        for g, w in zip(got, _separating_axes(ax, ay, bx, by, disp)):
            np.testing.assert_array_equal(g, w)
        pairs += len(near)
        touching_pairs += int(got[0].sum())
    assert pairs > 200 and touching_pairs > 20 and conflicting > 20, (pairs, touching_pairs, conflicting)
