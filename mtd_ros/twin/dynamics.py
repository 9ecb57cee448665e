"""One simulation frame of B episodes: highway-env's ``road.act(); road.step(dt)`` as array code.

A frame is, in highway-env's order:

1. every vehicle acts on the positions of the frame's start: it switches its target lane at the
   end of a lane (``follow_road``), steers to the target lane's centre (``steering_control``),
   and a human driver picks its IDM acceleration behind the leader found on its lane and the
   connected lanes (``Road.neighbour_vehicles``), also on its target lane while the two differ;
   the ego holds its command;
2. every 7th frame of the road the ``RegulatedRoad`` makes the lower-priority car of each possible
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
REGULATION_PERIOD = 7  # int(1 / dt / RegulatedRoad.REGULATION_FREQUENCY) at 15 Hz
PREDICTION_TIMES = np.arange(0.25, 3, 0.25)
NEIGHBOUR_MARGIN = 1.0


def not_zero(x: np.ndarray, eps: float = 1e-2) -> np.ndarray:
    return np.where(np.abs(x) > eps, x, np.where(x >= 0, eps, -eps))


def gather(table: np.ndarray, index: np.ndarray) -> np.ndarray:
    """``table[b, i, index[b, i]]`` for a (B, N, L) table and a (B, N) index."""
    return np.take_along_axis(table, index[..., None], axis=-1)[..., 0]


def lane_table(state: TwinState) -> tuple[np.ndarray, np.ndarray]:
    """Every vehicle's (longitudinal, lateral) coordinates on every lane, (B, N, L) each."""
    return ROAD.coordinates(state.x, state.y)


def closest_lanes(state: TwinState, s: np.ndarray, lat: np.ndarray) -> np.ndarray:
    """``RoadNetwork.get_closest_lane_index(position, heading)`` for every slot."""
    length = ROAD.length
    angle = np.abs(wrap_to_pi(state.heading[..., None] - ROAD.headings_all(s)))
    d = np.abs(lat) + np.maximum(s - length, 0) + np.maximum(0 - s, 0) + 1.0 * angle
    return np.argmin(d, axis=-1)


def leaders(state: TwinState, s: np.ndarray, lat: np.ndarray, lanes: np.ndarray) -> np.ndarray:
    """The front vehicle of every slot searched on ``lanes`` (B, N): a slot, or -1 where there is none."""
    b, n = state.alive.shape
    on = (np.abs(lat) <= 2.0 + NEIGHBOUR_MARGIN) & (s >= -VEHICLE_LENGTH) & (s < ROAD.length + VEHICLE_LENGTH)
    search = ROAD.search[lanes]  # (B, N, K)
    valid = search >= 0
    rows = np.arange(b)[:, None, None]
    searched = np.maximum(search, 0)
    on_k = on.transpose(0, 2, 1)[rows, searched] & valid[..., None]  # (B, Ni, K, Nj)
    first = np.argmax(on_k, axis=2)  # the first searched lane each other vehicle is on
    matched = on_k.any(axis=2)
    s_k = s.transpose(0, 2, 1)[rows, searched]
    s_v = (np.take_along_axis(s_k, first[:, :, None, :], axis=2)[:, :, 0, :]
           + np.take_along_axis(ROAD.search_offset[lanes], first, axis=2))
    s_i = gather(s, lanes)
    others = state.alive[:, None, :] & ~np.eye(n, dtype=bool)[None]
    ahead = matched & others & (s_i[..., None] <= s_v)
    value = np.where(ahead, s_v, np.inf)
    best = value.min(axis=2, keepdims=True)
    ties = ahead & (value == best)
    front = np.argmax(np.where(ties, state.rank[:, None, :], -1), axis=2)  # the later one on a tie
    return np.where(ties.any(axis=2), front, -1)


def idm(state: TwinState, s: np.ndarray, front: np.ndarray) -> np.ndarray:
    """``IDMVehicle.acceleration`` of every slot behind ``front`` (distances on each slot's own lane)."""
    v = state.speed
    target = np.clip(state.target_speed, 0, ROAD.speed_limit[state.lane])
    acc = state.comfort_acc_max * (1 - np.power(np.maximum(v, 0) / np.abs(not_zero(target)), state.delta))
    has = front >= 0
    f = np.maximum(front, 0)
    rows = np.arange(s.shape[0])[:, None]
    s_own = gather(s, state.lane)
    s_front = s[rows, f, state.lane]  # the leader on the follower's own lane: lane_distance_to
    distance = s_front - s_own
    cos_h, sin_h = np.cos(state.heading), np.sin(state.heading)
    vx, vy = v * cos_h, v * sin_h
    fx, fy = np.take_along_axis(vx, f, axis=1), np.take_along_axis(vy, f, axis=1)
    dv = (vx - fx) * cos_h + (vy - fy) * sin_h
    ab = np.where(state.comfort_acc_min < 0, -state.comfort_acc_max * state.comfort_acc_min, 1.0)  # 1: no IDM (ego)
    gap = state.distance_wanted + v * state.time_wanted + v * dv / (2 * np.sqrt(ab))
    return np.where(has, acc - state.comfort_acc_max * np.power(gap / not_zero(distance), 2), acc)


def steering(state: TwinState, target: np.ndarray, s: np.ndarray, lat: np.ndarray) -> np.ndarray:
    """``ControlledVehicle.steering_control`` towards each slot's target lane."""
    s_t, lat_t = gather(s, target), gather(lat, target)
    v = state.speed
    future_heading = ROAD.heading_at(target, s_t + v * TAU_PURSUIT)
    lateral_speed = -KP_LATERAL * lat_t
    heading_command = np.arcsin(np.clip(lateral_speed / not_zero(v), -1, 1))
    heading_ref = future_heading + np.clip(heading_command, -np.pi / 4, np.pi / 4)
    heading_rate = KP_HEADING * wrap_to_pi(heading_ref - state.heading)
    slip = np.arcsin(np.clip(VEHICLE_LENGTH / 2 / not_zero(v) * heading_rate, -1, 1))
    return np.clip(np.arctan(2 * np.tan(slip)), -MAX_STEERING_ANGLE, MAX_STEERING_ANGLE)


def follow_road(state: TwinState, s: np.ndarray) -> None:
    """Switch to the route's next lane 2.5 m before the end of the target lane (the route's last lane stays)."""
    s_t = gather(s, state.target)
    driving = state.alive & ~state.crashed
    driving[:, EGO] = state.alive[:, EGO]  # a crashed IDM car stops acting; the ego's act goes on
    switch = driving & (s_t > ROAD.length[state.target] - VEHICLE_LENGTH / 2) & (state.leg < 2)
    nxt = np.take_along_axis(state.route, np.minimum(state.leg + 1, 2)[..., None], axis=-1)[..., 0]
    state.leg = np.where(switch & (nxt >= 0), state.leg + 1, state.leg)


def act(state: TwinState, s: np.ndarray, lat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every slot's (steering, acceleration) for this frame; the target lanes advance in place."""
    follow_road(state, s)
    target = state.target
    steer = steering(state, target, s, lat)
    acc = idm(state, s, leaders(state, s, lat, state.lane))
    changing = state.alive & (state.lane != target)
    if changing[:, 1:].any():
        acc = np.where(changing, np.minimum(acc, idm(state, s, leaders(state, s, lat, target))), acc)
    acc = np.clip(acc, -ACC_MAX, ACC_MAX)
    acc[:, EGO] = state.command
    return steer, acc


def predict(state: TwinState, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``predict_trajectory_constant_speed`` of every slot: (x, y, heading) at ``PREDICTION_TIMES``, (B, N, T)."""
    longitudinal = gather(s, state.lane)[..., None] + state.speed[..., None] * PREDICTION_TIMES
    leg = np.broadcast_to(state.leg[..., None], longitudinal.shape).copy()
    route = state.route[..., None, :]
    for _ in range(2):
        lane = np.take_along_axis(route, leg[..., None], axis=-1)[..., 0]
        nxt = np.take_along_axis(route, np.minimum(leg + 1, 2)[..., None], axis=-1)[..., 0]
        further = (leg < 2) & (nxt >= 0) & (longitudinal > ROAD.length[lane])
        longitudinal = np.where(further, longitudinal - ROAD.length[lane], longitudinal)
        leg = np.where(further, leg + 1, leg)
    lane = np.take_along_axis(route, leg[..., None], axis=-1)[..., 0]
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


def regulate(state: TwinState, s: np.ndarray) -> None:
    """``RegulatedRoad.enforce_road_rules`` on every row of ``state`` (in place)."""
    limit = ROAD.speed_limit[state.lane]
    state.target_speed = np.where(state.yielding, limit, state.target_speed)  # YIELD_DURATION = 0
    state.yielding = np.zeros_like(state.yielding)
    px, py, ph = predict(state, s)
    b, n = state.alive.shape
    first = state.rank[:, :, None] < state.rank[:, None, :]
    pairs = state.alive[:, :, None] & state.alive[:, None, :] & first
    near = np.hypot(px[:, None] - px[:, :, None], py[:, None] - py[:, :, None]) <= VEHICLE_LENGTH  # (B, Ni, Nj, T)
    near &= pairs[..., None]
    r, i, j, t = np.nonzero(near)
    if len(r) == 0:
        return
    a = (px[r, i, t], py[r, i, t], ph[r, i, t])
    c = (px[r, j, t], py[r, j, t], ph[r, j, t])
    hit = _corner_inside(a, c, 1.5 * VEHICLE_LENGTH, 0.9 * WIDTH) | _corner_inside(c, a, 1.5 * VEHICLE_LENGTH,
                                                                                  0.9 * WIDTH)
    conflict = np.zeros((b, n, n), bool)
    conflict[r[hit], i[hit], j[hit]] = True
    r, i, j = np.nonzero(conflict)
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


def collide(state: TwinState, dt: float) -> None:
    """``Road.step``'s collision pass: every pair in road order, ``handle_collisions`` (in place)."""
    first = state.rank[:, :, None] < state.rank[:, None, :]
    pairs = state.alive[:, :, None] & state.alive[:, None, :] & first
    gap = np.hypot(state.x[:, None] - state.x[:, :, None], state.y[:, None] - state.y[:, :, None])
    near = pairs & (gap <= DIAGONAL + state.speed[:, :, None] * dt)
    r, i, j = np.nonzero(near)
    if len(r) == 0:
        return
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


def frame(state: TwinState, s: np.ndarray, lat: np.ndarray, dt: float, max_speed: float
          ) -> tuple[np.ndarray, np.ndarray]:
    """One frame of every row, in place; ``(s, lat)`` is the lane table of the frame's start, the new one is returned."""
    steer, acc = act(state, s, lat)
    state.road_steps = state.road_steps + 1
    due = np.flatnonzero(state.road_steps % REGULATION_PERIOD == 0)
    if len(due):
        sub = state.take(due)
        regulate(sub, s[due])
        state.target_speed[due], state.yielding[due] = sub.target_speed, sub.yielding
    move(state, steer, acc, dt, max_speed)
    s, lat = lane_table(state)
    state.lane = np.where(state.alive, closest_lanes(state, s, lat), state.lane)
    collide(state, dt)
    return s, lat
