"""One simulation frame of B episodes: highway-env's ``road.act(); road.step(dt)`` as array code.

A frame is, in highway-env's order:

1. every vehicle acts on the positions of the frame's start: it switches its target lane at the
   end of a lane (``follow_road``), steers to the target lane's centre (``steering_control``),
   and a human driver picks its IDM acceleration behind the leader found on its lane and the
   connected lanes (``Road.neighbour_vehicles``), also on its target lane while the two differ;
   the ego holds its command;
2. every 7th frame of the road (at 15 Hz) the ``RegulatedRoad`` makes the lower-priority car of each possible
   conflict (constant-speed predictions along the routes, 0.25 .. 2.75 s) stop for one period;
3. every vehicle moves on the kinematic bicycle model, takes its pending impact, and finds its
   closest lane (position and heading);
4. every pair of vehicles is checked for collision (separating axes, with this frame's
   displacement): touching cars crash, cars about to touch get an impact for the next move.

The constants are highway-env's (``ControlledVehicle``, ``IDMVehicle``, ``RegulatedRoad``);
``tests/test_twin_open_loop.py`` compares frames against highway-env from exported states.
"""

from __future__ import annotations

import numpy as np

from mtd_ros.twin.road import ROAD, VEHICLE_LENGTH, wrap_to_pi
from mtd_ros.twin.state import EGO, TwinState

WIDTH = 2.0
DIAGONAL = float(np.sqrt(VEHICLE_LENGTH ** 2 + WIDTH ** 2))
TAU_ACC, TAU_HEADING, TAU_LATERAL = 0.6, 0.2, 0.6
TAU_PURSUIT = 0.5 * TAU_HEADING
KP_HEADING, KP_LATERAL = 1 / TAU_HEADING, 1 / TAU_LATERAL
MAX_STEERING_ANGLE = np.pi / 3
ACC_MAX = 6.0
REGULATION_FREQUENCY = 2  # RegulatedRoad's: the road rules every int(1 / dt / 2) frames (7 at 15 Hz, 2 at 5 Hz)
PREDICTION_TIMES = np.arange(0.25, 3, 0.25)
NEIGHBOUR_MARGIN = 1.0


def not_zero(x: np.ndarray, eps: float = 1e-2) -> np.ndarray:
    return np.where(np.abs(x) > eps, x, np.where(x >= 0, eps, -eps))


def gather(table: np.ndarray, index: np.ndarray) -> np.ndarray:
    """``table[b, i, index[b, i]]`` for a (B, N, L) table and a (B, N) index."""
    return np.take_along_axis(table, index[..., None], axis=-1)[..., 0]


def lane_table(state: TwinState) -> tuple[np.ndarray, np.ndarray]:
    """Every vehicle's (longitudinal, lateral) coordinates on every lane, (B, N, L) each (zeros in empty slots)."""
    b, i = np.nonzero(state.alive)
    s = np.zeros(state.alive.shape + (ROAD.count,))
    lat = np.zeros_like(s)
    s[b, i], lat[b, i] = ROAD.coordinates(state.x[b, i], state.y[b, i])
    return s, lat


def closest_lanes(heading: np.ndarray, s: np.ndarray, lat: np.ndarray) -> np.ndarray:
    """``RoadNetwork.get_closest_lane_index(position, heading)``: (..., L) coordinates in, lane numbers out."""
    angle = np.abs(wrap_to_pi(heading[..., None] - ROAD.headings_all(s)))
    d = np.abs(lat) + np.maximum(s - ROAD.length, 0) + np.maximum(0 - s, 0) + 1.0 * angle
    return np.argmin(d, axis=-1)


def on_lanes(s: np.ndarray, lat: np.ndarray) -> np.ndarray:
    """``lane.on_lane(position, margin=1)`` of every slot on every lane, (B, N, L)."""
    return (np.abs(lat) <= 2.0 + NEIGHBOUR_MARGIN) & (s >= -VEHICLE_LENGTH) & (s < ROAD.length + VEHICLE_LENGTH)


def leaders(state: TwinState, s: np.ndarray, on: np.ndarray, b: np.ndarray, i: np.ndarray,
            lanes: np.ndarray) -> np.ndarray:
    """The front vehicle of slots ``(b, i)`` searched on ``lanes`` and their connected lanes: a slot, or -1."""
    n = state.slots
    search = ROAD.search[lanes]  # (M, K)
    rows, others = b[:, None, None], np.arange(n)[None, None, :]
    on_k = on[rows, others, search[:, :, None]] & (search >= 0)[:, :, None]  # (M, K, N)
    first = np.argmax(on_k, axis=1)  # the first searched lane each other vehicle is on
    matched = on_k.any(axis=1)
    m = np.arange(len(b))[:, None]
    s_v = s[b[:, None], np.arange(n)[None, :], search[m, first]] + ROAD.search_offset[lanes][m, first]
    s_i = s[b, i, lanes]
    ahead = matched & state.alive[b] & (np.arange(n)[None, :] != i[:, None]) & (s_i[:, None] <= s_v)
    value = np.where(ahead, s_v, np.inf)
    ties = ahead & (value == value.min(axis=1, keepdims=True))
    front = np.argmax(np.where(ties, state.rank[b], -1), axis=1)  # the later one on a tie
    return np.where(ties.any(axis=1), front, -1)


def idm(state: TwinState, s: np.ndarray, b: np.ndarray, i: np.ndarray, front: np.ndarray) -> np.ndarray:
    """``IDMVehicle.acceleration`` of slots ``(b, i)`` behind ``front`` (the distance on each one's own lane)."""
    v, heading, lane = state.speed[b, i], state.heading[b, i], state.lane[b, i]
    cam, cmin = state.comfort_acc_max[b, i], state.comfort_acc_min[b, i]
    target = np.clip(state.target_speed[b, i], 0, ROAD.speed_limit[lane])
    acc = cam * (1 - np.power(np.maximum(v, 0) / np.abs(not_zero(target)), state.delta[b, i]))
    has = front >= 0
    f = np.maximum(front, 0)
    distance = s[b, f, lane] - s[b, i, lane]  # lane_distance_to, on the follower's own lane
    cos_h, sin_h = np.cos(heading), np.sin(heading)
    vf, hf = state.speed[b, f], state.heading[b, f]
    dv = (v * cos_h - vf * np.cos(hf)) * cos_h + (v * sin_h - vf * np.sin(hf)) * sin_h
    ab = -cam * cmin
    gap = state.distance_wanted[b, i] + v * state.time_wanted[b, i] + v * dv / (2 * np.sqrt(ab))
    return np.where(has, acc - cam * np.power(gap / not_zero(distance), 2), acc)


def steering(state: TwinState, b: np.ndarray, i: np.ndarray, target: np.ndarray, s: np.ndarray,
             lat: np.ndarray) -> np.ndarray:
    """``ControlledVehicle.steering_control`` of slots ``(b, i)`` towards their target lanes."""
    s_t, lat_t = s[b, i, target], lat[b, i, target]
    v = state.speed[b, i]
    future_heading = ROAD.heading_at(target, s_t + v * TAU_PURSUIT)
    lateral_speed = -KP_LATERAL * lat_t
    heading_command = np.arcsin(np.clip(lateral_speed / not_zero(v), -1, 1))
    heading_ref = future_heading + np.clip(heading_command, -np.pi / 4, np.pi / 4)
    heading_rate = KP_HEADING * wrap_to_pi(heading_ref - state.heading[b, i])
    slip = np.arcsin(np.clip(VEHICLE_LENGTH / 2 / not_zero(v) * heading_rate, -1, 1))
    return np.clip(np.arctan(2 * np.tan(slip)), -MAX_STEERING_ANGLE, MAX_STEERING_ANGLE)


def follow_road(state: TwinState, s: np.ndarray) -> None:
    """Switch to the route's next lane 2.5 m before the end of the target lane (the route's last lane stays)."""
    target = state.target
    s_t = gather(s, target)
    driving = state.alive & ~state.crashed
    driving[:, EGO] = state.alive[:, EGO]  # a crashed IDM car stops acting; the ego's act goes on
    switch = driving & (s_t > ROAD.length[target] - VEHICLE_LENGTH / 2) & (state.leg < 2)
    nxt = np.take_along_axis(state.route, np.minimum(state.leg + 1, 2)[..., None], axis=-1)[..., 0]
    state.leg = np.where(switch & (nxt >= 0), state.leg + 1, state.leg)


def act(state: TwinState, s: np.ndarray, lat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every slot's (steering, acceleration) for this frame; the target lanes advance in place."""
    follow_road(state, s)
    target = state.target
    steer, acc = np.zeros(state.alive.shape), np.zeros(state.alive.shape)
    b, i = np.nonzero(state.alive)
    steer[b, i] = steering(state, b, i, target[b, i], s, lat)
    driving = state.alive & ~state.crashed
    driving[:, EGO] = False
    b, i = np.nonzero(driving)
    if len(b):
        on = on_lanes(s, lat)
        lane = state.lane[b, i]
        a = idm(state, s, b, i, leaders(state, s, on, b, i, lane))
        changing = np.flatnonzero(lane != target[b, i])
        if len(changing):
            bc, ic = b[changing], i[changing]
            a_target = idm(state, s, bc, ic, leaders(state, s, on, bc, ic, target[bc, ic]))
            a[changing] = np.minimum(a[changing], a_target)
        acc[b, i] = np.clip(a, -ACC_MAX, ACC_MAX)
    acc[:, EGO] = state.command
    return steer, acc


def predict(state: TwinState, s: np.ndarray, b: np.ndarray, i: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``predict_trajectory_constant_speed`` of slots ``(b, i)``: (x, y, heading) at ``PREDICTION_TIMES``, (M, T)."""
    longitudinal = s[b, i, state.lane[b, i]][:, None] + state.speed[b, i][:, None] * PREDICTION_TIMES
    route = state.route[b, i][:, None, :].repeat(len(PREDICTION_TIMES), axis=1)  # (M, T, 3)
    leg = np.broadcast_to(state.leg[b, i][:, None], longitudinal.shape).copy()
    m = np.arange(len(b))[:, None]
    t = np.arange(len(PREDICTION_TIMES))[None, :]
    for _ in range(2):
        lane = route[m, t, leg]
        nxt = route[m, t, np.minimum(leg + 1, 2)]
        further = (leg < 2) & (nxt >= 0) & (longitudinal > ROAD.length[lane])
        longitudinal = np.where(further, longitudinal - ROAD.length[lane], longitudinal)
        leg = np.where(further, leg + 1, leg)
    lane = route[m, t, leg]
    x, y = ROAD.position(lane, longitudinal)
    return x, y, ROAD.heading_at(lane, longitudinal)


def road_pairs(state: TwinState) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every pair of vehicles on the road, earlier one first (``road.vehicles`` order): rows, first, second slots.

    The vehicles on the road change only between decision steps, so a step computes its pairs once."""
    first = state.rank[:, :, None] < state.rank[:, None, :]
    return np.nonzero(state.alive[:, :, None] & state.alive[:, None, :] & first)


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


def regulate(state: TwinState, s: np.ndarray, due: np.ndarray, pairs: tuple) -> None:
    """``RegulatedRoad.enforce_road_rules`` in the rows where ``due`` (B,) is set (in place)."""
    rows = due[:, None]
    state.target_speed = np.where(state.yielding & rows, ROAD.speed_limit[state.lane], state.target_speed)
    state.yielding = state.yielding & ~rows  # YIELD_DURATION = 0: a car yields for one period
    r, i, j = (a[due[pairs[0]]] for a in pairs)
    if len(r) == 0:
        return
    b, k = np.nonzero(state.alive & rows)
    px, py, ph = (np.zeros(state.alive.shape + (len(PREDICTION_TIMES),)) for _ in range(3))
    px[b, k], py[b, k], ph[b, k] = predict(state, s, b, k)
    near = np.hypot(px[r, j] - px[r, i], py[r, j] - py[r, i]) <= VEHICLE_LENGTH  # (P, T)
    p, t = np.nonzero(near)
    if len(p) == 0:
        return
    rp, ip, jp = r[p], i[p], j[p]
    a = (px[rp, ip, t], py[rp, ip, t], ph[rp, ip, t])
    c = (px[rp, jp, t], py[rp, jp, t], ph[rp, jp, t])
    size = (1.5 * VEHICLE_LENGTH, 0.9 * WIDTH)
    hit = _corner_inside(a, c, *size) | _corner_inside(c, a, *size)
    conflict = np.unique(p[hit])
    r, i, j = r[conflict], i[conflict], j[conflict]
    p1, p2 = ROAD.priority[state.lane[r, i]], ROAD.priority[state.lane[r, j]]
    dx, dy = state.x[r, j] - state.x[r, i], state.y[r, j] - state.y[r, i]
    front_12 = np.cos(state.heading[r, i]) * dx + np.sin(state.heading[r, i]) * dy
    front_21 = np.cos(state.heading[r, j]) * -dx + np.sin(state.heading[r, j]) * -dy
    yields = np.where(p1 > p2, j, np.where(p1 < p2, i, np.where(front_12 > front_21, i, j)))
    human = yields != EGO
    state.target_speed[r[human], yields[human]] = 0.0
    state.yielding[r[human], yields[human]] = True


def move(state: TwinState, steer: np.ndarray, acc: np.ndarray, dt: float, max_speed: float) -> None:
    """``Vehicle.step`` of every slot: the bicycle model, the pending impacts, the speed clamps."""
    crashed = state.crashed
    steer = np.where(crashed, 0.0, steer)
    acc = np.where(crashed, -1.0 * state.speed, acc)
    beta = np.arctan(1 / 2 * np.tan(steer))
    v = state.speed
    x = state.x + v * np.cos(state.heading + beta) * dt
    y = state.y + v * np.sin(state.heading + beta) * dt
    hit = state.has_impact & state.alive
    state.x = np.where(hit, x + state.impact[..., 0], x)
    state.y = np.where(hit, y + state.impact[..., 1], y)
    state.crashed = crashed | hit
    state.has_impact = state.has_impact & ~hit
    state.heading = state.heading + v * np.sin(beta) / (VEHICLE_LENGTH / 2) * dt
    speed = v + acc * dt
    speed = np.maximum(speed, 0.0)
    speed[:, EGO] = np.minimum(speed[:, EGO], max_speed)
    state.speed = np.where(state.alive, speed, 0.0)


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


def collide(state: TwinState, dt: float, pairs: tuple) -> None:
    """``Road.step``'s collision pass: every pair in road order, ``handle_collisions`` (in place)."""
    r, i, j = pairs
    gap = np.hypot(state.x[r, j] - state.x[r, i], state.y[r, j] - state.y[r, i])
    near = np.flatnonzero(gap <= DIAGONAL + state.speed[r, i] * dt)
    if len(near) == 0:
        return
    r, i, j = r[near], i[near], j[near]
    ax, ay = _corners(state.x[r, i], state.y[r, i], state.heading[r, i], VEHICLE_LENGTH, WIDTH, midpoints=False)
    bx, by = _corners(state.x[r, j], state.y[r, j], state.heading[r, j], VEHICLE_LENGTH, WIDTH, midpoints=False)
    hi, hj = state.heading[r, i], state.heading[r, j]
    vi, vj = state.speed[r, i], state.speed[r, j]
    disp = np.stack([vi * np.cos(hi) * dt - vj * np.cos(hj) * dt, vi * np.sin(hi) * dt - vj * np.sin(hj) * dt], -1)
    touching, will, translation = _separating_axes(ax, ay, bx, by, disp)
    state.crashed[r[touching], i[touching]] = True
    state.crashed[r[touching], j[touching]] = True
    order = np.lexsort((state.rank[r, j], state.rank[r, i], r))
    for p in order[will[order]]:  # rare: later pairs overwrite earlier impacts, as in road order
        state.impact[r[p], i[p]] = translation[p] / 2
        state.impact[r[p], j[p]] = -translation[p] / 2
        state.has_impact[r[p], i[p]] = state.has_impact[r[p], j[p]] = True


def frame(state: TwinState, s: np.ndarray, lat: np.ndarray, dt: float, max_speed: float,
          pairs: tuple | None = None) -> tuple[np.ndarray, np.ndarray]:
    """One frame of every row, in place; ``(s, lat)`` is the lane table of the frame's start, the new one is returned.

    ``pairs`` is ``road_pairs(state)``, which a caller running several frames of one decision step computes once."""
    pairs = road_pairs(state) if pairs is None else pairs
    steer, acc = act(state, s, lat)
    state.road_steps = state.road_steps + 1
    due = state.road_steps % int(1 / dt / REGULATION_FREQUENCY) == 0
    if due.any():
        regulate(state, s, due, pairs)
    move(state, steer, acc, dt, max_speed)
    s, lat = lane_table(state)
    b, i = np.nonzero(state.alive)
    state.lane[b, i] = closest_lanes(state.heading[b, i], s[b, i], lat[b, i])
    collide(state, dt, pairs)
    return s, lat


def run_frames(state: TwinState, frames: int, dt: float, max_speed: float) -> tuple[np.ndarray, np.ndarray]:
    """``frames`` frames of every row (in place), on the slots in use only; the lane table after the last one."""
    used = state.used_slots()
    head = state.head(used)
    s, lat = lane_table(head)
    pairs = road_pairs(head)
    for _ in range(frames):
        s, lat = frame(head, s, lat, dt, max_speed, pairs)
    state.set_head(head)
    full = np.zeros(state.alive.shape + (ROAD.count,))
    full_lat = np.zeros_like(full)
    full[:, :used], full_lat[:, :used] = s, lat
    return full, full_lat
