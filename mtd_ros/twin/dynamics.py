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

The frames of a decision step run on ``Cars``: the vehicles on the road, one entry per car (the set
changes only between decision steps), so that a frame is plain 1-D arithmetic over the cars and
their ``(M, L)`` lane table, with no empty slots; ``run_frames`` takes them out of the ``(B, N)``
state and writes them back.

The constants are highway-env's (``ControlledVehicle``, ``IDMVehicle``, ``RegulatedRoad``);
``tests/test_twin_open_loop.py`` compares frames against highway-env from exported states.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import mtd_ros.twin.kernels as kernels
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

LANES = ROAD.count
ON_LANE_END = ROAD.length + VEHICLE_LENGTH
SWITCH_AT = ROAD.length - VEHICLE_LENGTH / 2  # follow_road switches lanes past this longitudinal coordinate


def not_zero(x: np.ndarray, eps: float = 1e-2) -> np.ndarray:
    return np.where(np.abs(x) > eps, x, np.where(x >= 0, eps, -eps))


def gather(table: np.ndarray, index: np.ndarray) -> np.ndarray:
    """``table[..., k, index[..., k]]``: one entry of the last axis per entry of ``index``."""
    return np.take_along_axis(table, index[..., None], axis=-1)[..., 0]


def lane_table(state: TwinState) -> tuple[np.ndarray, np.ndarray]:
    """Every vehicle's (longitudinal, lateral) coordinates on every lane, (B, N, L) each (zeros in empty slots)."""
    b, i = np.nonzero(state.alive)
    s = np.zeros(state.alive.shape + (LANES,))
    lat = np.zeros_like(s)
    s[b, i], lat[b, i] = ROAD.coordinates(state.x[b, i], state.y[b, i])
    return s, lat


def closest_lanes(heading: np.ndarray, s: np.ndarray, lat: np.ndarray) -> np.ndarray:
    """``RoadNetwork.get_closest_lane_index(position, heading)``: (..., L) coordinates in, lane numbers out."""
    angle = np.abs(wrap_to_pi(heading[..., None] - ROAD.headings_all(s)))
    d = np.abs(lat) + np.maximum(s - ROAD.length, 0) + np.maximum(0 - s, 0) + 1.0 * angle
    return np.argmin(d, axis=-1)


@dataclass
class Cars:
    """The vehicles on the road during one decision step's frames: entry m is slot ``slot[m]`` of row ``row[m]``
    (in (row, slot) order); ``index`` (B, N) maps a slot back to its entry (-1: empty)."""

    row: np.ndarray
    slot: np.ndarray
    index: np.ndarray
    ego: np.ndarray  # bool
    command: np.ndarray  # the row's ego command (used where ``ego``)
    rank_table: np.ndarray  # (B, N) the state's ranks, for the leader search's ties
    pairs: tuple[np.ndarray, np.ndarray, np.ndarray]  # (row, first, second) entries, ``road_pairs`` order
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    lane: np.ndarray
    route: np.ndarray  # (M, 3)
    leg: np.ndarray
    crashed: np.ndarray
    impact: np.ndarray  # (M, 2)
    has_impact: np.ndarray
    target_speed: np.ndarray
    delta: np.ndarray
    time_wanted: np.ndarray
    distance_wanted: np.ndarray
    comfort_acc_max: np.ndarray
    comfort_acc_min: np.ndarray
    yielding: np.ndarray
    rank: np.ndarray

    MOVING = ("x", "y", "heading", "speed", "lane", "leg", "crashed", "impact", "has_impact", "target_speed",
              "yielding")
    """the fields a frame changes (``put`` writes these back)"""
    FIXED = ("route", "delta", "time_wanted", "distance_wanted", "comfort_acc_max", "comfort_acc_min", "rank")

    @classmethod
    def take(cls, state: TwinState) -> Cars:
        row, slot = np.nonzero(state.alive)
        index = np.full(state.alive.shape, -1)
        index[row, slot] = np.arange(len(row))
        r, i, j = road_pairs(state)
        fields = {name: getattr(state, name)[row, slot] for name in cls.MOVING + cls.FIXED}
        return cls(row=row, slot=slot, index=index, ego=slot == EGO, command=state.command[row],
                   rank_table=state.rank, pairs=(r, index[r, i], index[r, j]), **fields)

    def put(self, state: TwinState) -> None:
        for name in self.MOVING:
            getattr(state, name)[self.row, self.slot] = getattr(self, name)

    @property
    def count(self) -> int:
        return len(self.row)

    @property
    def target(self) -> np.ndarray:
        return gather(self.route, self.leg)


def on_lane(table: np.ndarray, lanes: np.ndarray, cars: np.ndarray | None = None) -> np.ndarray:
    """``table[m, lanes[m]]`` of an (M, L) table, for every car or for the entries ``cars``."""
    if cars is None:
        return gather(table, lanes)
    return table.reshape(-1)[cars * table.shape[1] + lanes]


def leaders(cars: Cars, s: np.ndarray, lat: np.ndarray, m: np.ndarray, lanes: np.ndarray) -> np.ndarray:
    """The front vehicle of the cars ``m`` searched on ``lanes`` and their connected lanes (``Road.neighbour_vehicles``
    on connected lanes): an entry of ``cars``, or -1. A car is seen at its coordinate on the first searched lane
    (the lane, its next, its previous lanes) it is on (``lane.on_lane`` with a margin of 1 m), plus that lane's
    offset; on a tie the later one in road order (``kernels.leaders``)."""
    return kernels.leaders(m, lanes, cars.row, cars.slot, cars.index, cars.rank_table, s, lat, ROAD.search,
                           ROAD.search_offset, ON_LANE_END, 2.0 + NEIGHBOUR_MARGIN, VEHICLE_LENGTH)


def idm(cars: Cars, s: np.ndarray, m: np.ndarray, front: np.ndarray) -> np.ndarray:
    """``IDMVehicle.acceleration`` of the cars ``m`` behind ``front`` (the distance on each one's own lane)."""
    v, heading, lane = cars.speed[m], cars.heading[m], cars.lane[m]
    cam, cmin = cars.comfort_acc_max[m], cars.comfort_acc_min[m]
    target = np.clip(cars.target_speed[m], 0, ROAD.speed_limit[lane])
    acc = cam * (1 - np.power(np.maximum(v, 0) / np.abs(not_zero(target)), cars.delta[m]))
    has = front >= 0
    f = np.where(has, front, m)  # (no front: any car, the value is not used)
    distance = on_lane(s, lane, f) - on_lane(s, lane, m)  # lane_distance_to, on the follower's own lane
    cos_h, sin_h = np.cos(heading), np.sin(heading)
    vf, hf = cars.speed[f], cars.heading[f]
    dv = (v * cos_h - vf * np.cos(hf)) * cos_h + (v * sin_h - vf * np.sin(hf)) * sin_h
    ab = -cam * cmin
    gap = cars.distance_wanted[m] + v * cars.time_wanted[m] + v * dv / (2 * np.sqrt(ab))
    return np.where(has, acc - cam * np.power(gap / not_zero(distance), 2), acc)


def steering(cars: Cars, target: np.ndarray, s: np.ndarray, lat: np.ndarray) -> np.ndarray:
    """``ControlledVehicle.steering_control`` of every car towards its target lane."""
    s_t, lat_t = on_lane(s, target), on_lane(lat, target)
    v = cars.speed
    future_heading = ROAD.heading_at(target, s_t + v * TAU_PURSUIT)
    lateral_speed = -KP_LATERAL * lat_t
    heading_command = np.arcsin(np.clip(lateral_speed / not_zero(v), -1, 1))
    heading_ref = future_heading + np.clip(heading_command, -np.pi / 4, np.pi / 4)
    heading_rate = KP_HEADING * wrap_to_pi(heading_ref - cars.heading)
    slip = np.arcsin(np.clip(VEHICLE_LENGTH / 2 / not_zero(v) * heading_rate, -1, 1))
    return np.clip(np.arctan(2 * np.tan(slip)), -MAX_STEERING_ANGLE, MAX_STEERING_ANGLE)


def follow_road(cars: Cars, s: np.ndarray) -> None:
    """Switch to the route's next lane 2.5 m before the end of the target lane (the route's last lane stays)."""
    target = cars.target
    driving = ~cars.crashed | cars.ego  # a crashed IDM car stops acting; the ego's act goes on
    switch = driving & (on_lane(s, target) > SWITCH_AT[target]) & (cars.leg < 2)
    nxt = gather(cars.route, np.minimum(cars.leg + 1, 2))
    cars.leg = np.where(switch & (nxt >= 0), cars.leg + 1, cars.leg)


def act(cars: Cars, s: np.ndarray, lat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every car's (steering, acceleration) for this frame; the target lanes advance in place."""
    follow_road(cars, s)
    target = cars.target
    steer = steering(cars, target, s, lat)
    acc = np.where(cars.ego, cars.command, 0.0)
    m = np.flatnonzero(~cars.crashed & ~cars.ego)
    if len(m):
        lane = cars.lane[m]
        a = idm(cars, s, m, leaders(cars, s, lat, m, lane))
        changing = np.flatnonzero(lane != target[m])
        if len(changing):
            mc = m[changing]
            a_target = idm(cars, s, mc, leaders(cars, s, lat, mc, target[mc]))
            a[changing] = np.minimum(a[changing], a_target)
        acc[m] = np.clip(a, -ACC_MAX, ACC_MAX)
    return steer, acc


def predict(cars: Cars, s: np.ndarray, m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``predict_trajectory_constant_speed`` of the cars ``m``: (x, y, heading) at ``PREDICTION_TIMES``, (M, T)
    (``kernels.predict``)."""
    return kernels.predict(m, s, cars.lane, cars.speed, cars.route, cars.leg, PREDICTION_TIMES, ROAD.kind,
                           ROAD.origin, ROAD.axes, ROAD.radius, ROAD.start_phase, ROAD.turn, ROAD.length,
                           ROAD.heading)


def road_pairs(state: TwinState) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every pair of vehicles on the road, earlier one first (``road.vehicles`` order): rows, first, second slots.

    The vehicles on the road change only between decision steps, so a step computes its pairs once."""
    first = state.rank[:, :, None] < state.rank[:, None, :]
    return np.nonzero(state.alive[:, :, None] & state.alive[:, None, :] & first)


def regulate(cars: Cars, s: np.ndarray, due: np.ndarray) -> None:
    """``RegulatedRoad.enforce_road_rules`` in the rows where ``due`` (B,) is set (in place)."""
    due_car = due[cars.row]
    cars.target_speed = np.where(cars.yielding & due_car, ROAD.speed_limit[cars.lane], cars.target_speed)
    cars.yielding = cars.yielding & ~due_car  # YIELD_DURATION = 0: a car yields for one period
    pair_row, first, second = cars.pairs
    in_due = due[pair_row]
    i, j = first[in_due], second[in_due]
    if len(i) == 0:
        return
    m = np.flatnonzero(due_car)
    px, py, ph = (np.zeros((cars.count, len(PREDICTION_TIMES))) for _ in range(3))
    px[m], py[m], ph[m] = predict(cars, s, m)
    # a pair conflicts where, at some time, the two come within a length and a corner of one (1.5 lengths by 0.9
    # widths) is inside the other
    conflict = np.flatnonzero(kernels.conflicts(i, j, px, py, ph, VEHICLE_LENGTH, 1.5 * VEHICLE_LENGTH, 0.9 * WIDTH))
    if len(conflict) == 0:
        return
    i, j = i[conflict], j[conflict]
    p1, p2 = ROAD.priority[cars.lane[i]], ROAD.priority[cars.lane[j]]
    dx, dy = cars.x[j] - cars.x[i], cars.y[j] - cars.y[i]
    front_12 = np.cos(cars.heading[i]) * dx + np.sin(cars.heading[i]) * dy
    front_21 = np.cos(cars.heading[j]) * -dx + np.sin(cars.heading[j]) * -dy
    yields = np.where(p1 > p2, j, np.where(p1 < p2, i, np.where(front_12 > front_21, i, j)))
    yields = yields[~cars.ego[yields]]
    cars.target_speed[yields] = 0.0
    cars.yielding[yields] = True


def move(cars: Cars, steer: np.ndarray, acc: np.ndarray, dt: float, max_speed: float) -> None:
    """``Vehicle.step`` of every car: the bicycle model, the pending impacts, the speed clamps."""
    crashed = cars.crashed
    steer = np.where(crashed, 0.0, steer)
    acc = np.where(crashed, -1.0 * cars.speed, acc)
    beta = np.arctan(1 / 2 * np.tan(steer))
    v = cars.speed
    x = cars.x + v * np.cos(cars.heading + beta) * dt
    y = cars.y + v * np.sin(cars.heading + beta) * dt
    hit = cars.has_impact
    cars.x = np.where(hit, x + cars.impact[:, 0], x)
    cars.y = np.where(hit, y + cars.impact[:, 1], y)
    cars.crashed = crashed | hit
    cars.has_impact = cars.has_impact & ~hit
    cars.heading = cars.heading + v * np.sin(beta) / (VEHICLE_LENGTH / 2) * dt
    speed = np.maximum(v + acc * dt, 0.0)
    cars.speed = np.where(cars.ego, np.minimum(speed, max_speed), speed)


def settle_empty_slots(state: TwinState, frames: int, dt: float) -> None:
    """What the frames do to the empty slots (cars taken off the road keep their last values): the first ``move``
    carries them on at their speed, straight, and stops them; a due ``regulate`` ends their yielding."""
    b, i = np.nonzero(~state.alive)
    if frames == 0 or len(b) == 0:
        return
    v, heading = state.speed[b, i], state.heading[b, i]  # steering 0: no slip, the heading stays
    state.x[b, i] = state.x[b, i] + v * np.cos(heading) * dt
    state.y[b, i] = state.y[b, i] + v * np.sin(heading) * dt
    state.speed[b, i] = 0.0
    period = int(1 / dt / REGULATION_FREQUENCY)
    due = ((state.road_steps[:, None] + np.arange(1, frames + 1)) % period == 0).any(axis=1)
    released = state.yielding[b, i] & due[b]
    b, i = b[released], i[released]
    state.target_speed[b, i] = ROAD.speed_limit[state.lane[b, i]]
    state.yielding[b, i] = False


def collide(cars: Cars, dt: float) -> None:
    """``Road.step``'s collision pass: every pair in road order, ``handle_collisions`` (in place)."""
    r, i, j = cars.pairs
    gap = np.hypot(cars.x[j] - cars.x[i], cars.y[j] - cars.y[i])
    near = np.flatnonzero(gap <= DIAGONAL + cars.speed[i] * dt)
    if len(near) == 0:
        return
    r, i, j = r[near], i[near], j[near]
    touching, will, translation = kernels.separating_axes(i, j, cars.x, cars.y, cars.heading, cars.speed, dt,
                                                          VEHICLE_LENGTH, WIDTH)
    cars.crashed[i[touching]] = True
    cars.crashed[j[touching]] = True
    order = np.lexsort((cars.rank[j], cars.rank[i], r))
    p = order[will[order]]
    if len(p):  # later pairs overwrite earlier impacts, as in road order: each car keeps its last one
        hit = np.stack([i[p], j[p]], axis=1).reshape(-1)
        impact = np.stack([translation[p] / 2, -translation[p] / 2], axis=1).reshape(-1, 2)
        car, last_from_end = np.unique(hit[::-1], return_index=True)
        cars.impact[car] = impact[len(hit) - 1 - last_from_end]
        cars.has_impact[car] = True


def frame(state: TwinState, cars: Cars, s: np.ndarray, lat: np.ndarray, dt: float, max_speed: float
          ) -> tuple[np.ndarray, np.ndarray]:
    """One frame of every row, in place; ``(s, lat)`` is the cars' (M, L) lane table of the frame's start, the new
    one is returned. ``state`` only keeps the road's clock here (``run_frames`` takes the cars out and back)."""
    steer, acc = act(cars, s, lat)
    state.road_steps = state.road_steps + 1
    due = state.road_steps % int(1 / dt / REGULATION_FREQUENCY) == 0
    if due.any():
        regulate(cars, s, due)
    move(cars, steer, acc, dt, max_speed)
    s, lat, cars.lane = ROAD.locate(cars.x, cars.y, cars.heading)
    collide(cars, dt)
    return s, lat


def run_frames(state: TwinState, frames: int, dt: float, max_speed: float) -> tuple[np.ndarray, np.ndarray]:
    """``frames`` frames of every row (in place), on the slots in use only; the (B, N, L) lane table after the
    last one (zeros in empty slots)."""
    head = state.head(state.used_slots())
    cars = Cars.take(head)
    s, lat = ROAD.coordinates(cars.x, cars.y)
    settle_empty_slots(head, frames, dt)
    for _ in range(frames):
        s, lat = frame(head, cars, s, lat, dt, max_speed)
    cars.put(head)
    state.set_head(head)
    full = np.zeros(state.alive.shape + (LANES,))
    full_lat = np.zeros_like(full)
    full[cars.row, cars.slot], full_lat[cars.row, cars.slot] = s, lat
    return full, full_lat
