"""Faster drop-ins for highway-env's hot paths that give bit-identical episodes.

One decision step is 15 simulation frames, and at every frame each vehicle looks
up its closest lane among all ~40 lanes of the intersection, looks for its
leader over the connected lanes, and twice a second every pair of vehicles is
checked for a conflict. In stock highway-env these are Python loops over numpy
scalars, and they are ~90 % of an env step's time.

Every speed-up here has the same shape, so that results never change: a
vectorised numpy *pre-filter* that is conservative (it can only keep too many
candidates, never too few) followed by highway-env's own exact code on the
candidates that are left, in highway-env's own order. Ties, float rounding and
side effects are therefore exactly those of the stock code;
``tests/test_fast_road.py`` compares whole episodes (every observation, reward
and vehicle state) against the stock classes.
"""

from __future__ import annotations

import numpy as np
from highway_env import utils
from highway_env.envs.common.observation import KinematicObservation
from highway_env.road.lane import AbstractLane, CircularLane, StraightLane
from highway_env.road.regulation import RegulatedRoad
from highway_env.road.road import LaneIndex, RoadNetwork
from highway_env.vehicle.objects import Landmark

# Slack of every pre-filter: far above the ~1e-13 disagreement between a vectorised
# and a scalar evaluation of the same formula, far below any real distance.
SLACK = 1e-6


def _wrap_to_pi(x: np.ndarray) -> np.ndarray:
    return ((x + np.pi) % (2 * np.pi)) - np.pi


class FastRoadNetwork(RoadNetwork):
    """``RoadNetwork`` whose closest-lane search evaluates all lanes at once."""

    def freeze(self) -> None:
        """Index the lanes; call once the graph is complete (it is never edited afterwards)."""
        self._indexes: list[LaneIndex] = []
        self._lanes: list[AbstractLane] = []
        for _from, to_dict in self.graph.items():
            for _to, lanes in to_dict.items():
                for _id, lane in enumerate(lanes):
                    self._indexes.append((_from, _to, _id))
                    self._lanes.append(lane)
        self.lane_numbers = {id(lane): i for i, lane in enumerate(self._lanes)}
        n = len(self._lanes)
        self._circular = np.array([type(lane) is CircularLane for lane in self._lanes])
        self._known = self._circular | np.array([type(lane) is StraightLane for lane in self._lanes])
        self._other = np.flatnonzero(~self._known)
        self._origin = np.zeros((n, 2))  # straight: start; circular: centre
        self._axes = np.zeros((n, 4))  # straight: direction, lateral direction
        self._arc = np.ones((n, 3))  # circular: radius, start phase, direction
        self._length = np.array([float(lane.length) for lane in self._lanes])
        self._heading = np.zeros(n)
        self._width = np.array([float(getattr(lane, "width", np.inf)) for lane in self._lanes])
        for i, lane in enumerate(self._lanes):
            if type(lane) is StraightLane:
                self._origin[i] = lane.start
                self._axes[i] = [*lane.direction, *lane.direction_lateral]
                self._heading[i] = lane.heading
            elif type(lane) is CircularLane:
                self._origin[i] = lane.center
                self._arc[i] = [lane.radius, lane.start_phase, lane.direction]

    def coordinates(self, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Each lane's ``local_coordinates`` and ``heading_at``, positions x lanes, vectorised.

        Equal to the lanes' own scalar results up to rounding (~1e-13); meaningless
        for lane types other than straight and circular.
        """
        x, y = positions[:, :1], positions[:, 1:]
        dx, dy = x - self._origin[:, 0], y - self._origin[:, 1]
        axes, circular = self._axes, self._circular
        radius, phase, direction = self._arc.T
        phi = phase + _wrap_to_pi(np.arctan2(dy, dx) - phase)
        arc_s = direction * (phi - phase) * radius
        s = np.where(circular, arc_s, dx * axes[:, 0] + dy * axes[:, 1])
        lat = np.where(circular, direction * (radius - np.hypot(dx, dy)), dx * axes[:, 2] + dy * axes[:, 3])
        heading = np.where(circular, direction * s / radius + phase + np.pi / 2 * direction, self._heading)
        return s, lat, heading

    def _approximate_distances(self, positions: np.ndarray, headings: np.ndarray | None) -> np.ndarray:
        """``lane.distance_with_heading``, positions x lanes, vectorised (``inf`` for other lane types)."""
        s, lat, heading_at = self.coordinates(positions)
        d = np.abs(lat) + np.maximum(s - self._length, 0) + np.maximum(-s, 0)
        if headings is not None:
            d += np.abs(_wrap_to_pi(headings[:, None] - heading_at))
        return np.where(self._known, d, np.inf)

    def may_be_on_lanes(self, positions: np.ndarray, margin: float) -> np.ndarray:
        """lanes x positions: False only where ``lane.on_lane(position, margin=margin)`` is surely False."""
        s, lat, _ = self.coordinates(positions)
        vehicle_length = AbstractLane.VEHICLE_LENGTH
        near = ((np.abs(lat) <= self._width / 2 + margin + SLACK)
                & (s >= -vehicle_length - SLACK) & (s < self._length + vehicle_length + SLACK))
        return (near | ~self._known).T

    def get_closest_lane_index(self, position: np.ndarray, heading: float | None = None) -> LaneIndex:
        if not hasattr(self, "_lanes"):
            return super().get_closest_lane_index(position, heading)
        return self.closest_lane_indexes(np.reshape(position, (1, 2)), None if heading is None else [heading])[0]

    def closest_lane_indexes(self, positions: np.ndarray, headings: list[float] | None) -> list[LaneIndex]:
        """``get_closest_lane_index`` for several positions (and headings) at once."""
        positions = np.asarray(positions, dtype=float).reshape(-1, 2)
        approx = self._approximate_distances(positions, None if headings is None else np.asarray(headings, float))
        keep = approx <= approx.min(axis=1, keepdims=True) + SLACK
        keep[:, self._other] = True
        out = []
        for n, row in enumerate(keep.tolist()):
            heading = None if headings is None else headings[n]
            candidates = [i for i, k in enumerate(row) if k]
            distances = [self._lanes[i].distance_with_heading(positions[n], heading) for i in candidates]
            out.append(self._indexes[candidates[int(np.argmin(distances))]])
        return out


class FastRegulatedRoad(RegulatedRoad):
    """``RegulatedRoad`` with pre-filtered neighbour search and conflict checks."""

    NEIGHBOUR_MARGIN = 1  # the margin stock neighbour_vehicles passes to on_lane
    _frame: tuple[list, list[list[bool]]] | None = None

    def _snapshot(self) -> tuple[list, list[list[bool]]]:
        """The road objects, and for each lane which of them may be on it (see ``may_be_on_lanes``)."""
        objects = [v for v in self.vehicles + self.objects if not isinstance(v, Landmark)]
        positions = np.array([v.position for v in objects], dtype=float).reshape(-1, 2)
        return objects, self.network.may_be_on_lanes(positions, self.NEIGHBOUR_MARGIN).tolist()

    def act(self) -> None:
        """Stock ``Road.act``; nothing moves while vehicles decide, so one snapshot serves every neighbour search."""
        self._frame = self._snapshot()
        try:
            for vehicle in self.vehicles:
                vehicle.act()
        finally:
            self._frame = None

    def neighbour_vehicles(self, vehicle, lane_index: LaneIndex = None):
        """Stock ``Road.neighbour_vehicles``; lanes a vehicle cannot be on are skipped without projecting."""
        lane_index = lane_index or vehicle.lane_index
        if not lane_index:
            return None, None
        lane = self.network.get_lane(lane_index)
        s = lane.local_coordinates(vehicle.position)[0]
        s_front = s_rear = None
        v_front = v_rear = None

        lanes_offsets: list[tuple[AbstractLane, float]] = [(lane, 0)]
        if self.neighbour_vehicles_connected_lanes:
            _from, _to, _id = lane_index
            for next_lanes in self.network.graph.get(_to, {}).values():
                if _id < len(next_lanes):
                    lanes_offsets.append((next_lanes[_id], lane.length))
                elif next_lanes:
                    lanes_offsets.append((next_lanes[0], lane.length))
            for to_dict in self.network.graph.values():
                if _from in to_dict:
                    prev_lanes = to_dict[_from]
                    if _id < len(prev_lanes):
                        prev_lane = prev_lanes[_id]
                    elif prev_lanes:
                        prev_lane = prev_lanes[0]
                    else:
                        continue
                    lanes_offsets.append((prev_lane, -prev_lane.length))

        others, near = self._frame if self._frame is not None else self._snapshot()
        numbers = [self.network.lane_numbers.get(id(search_lane)) for search_lane, _ in lanes_offsets]
        for n, v in enumerate(others):
            if v is vehicle:
                continue
            for k, (search_lane, offset) in enumerate(lanes_offsets):
                if numbers[k] is not None and not near[numbers[k]][n]:
                    continue
                s_v, lat_v = search_lane.local_coordinates(v.position)
                if not search_lane.on_lane(v.position, s_v, lat_v, margin=self.NEIGHBOUR_MARGIN):
                    continue
                s_v += offset
                if s <= s_v and (s_front is None or s_v <= s_front):
                    s_front = s_v
                    v_front = v
                if s_v < s and (s_rear is None or s_v > s_rear):
                    s_rear = s_v
                    v_rear = v
                break
        return v_front, v_rear

    def step(self, dt: float) -> None:
        """Stock ``RegulatedRoad.step``; lane look-ups batched after all vehicles moved, far pairs not collided.

        Moving one vehicle never reads another's lane, so looking the lanes up after
        the loop instead of inside it changes nothing.
        """
        self.steps += 1
        if self.steps % int(1 / dt / self.REGULATION_FREQUENCY) == 0:
            self.enforce_road_rules()
        self.pending_lane_updates: list | None = []
        try:
            for vehicle in self.vehicles:
                vehicle.step(dt)
            pending = self.pending_lane_updates
        finally:
            self.pending_lane_updates = None
        if pending:
            indexes = self.network.closest_lane_indexes(np.array([v.position for v in pending]),
                                                        [v.heading for v in pending])
            for vehicle, index in zip(pending, indexes):
                vehicle.lane_index = index
                vehicle.lane = self.network.get_lane(index)
                if self.record_history:
                    vehicle.history.appendleft(vehicle.create_from(vehicle))
        self._handle_collisions(dt)

    def _handle_collisions(self, dt: float) -> None:
        everything = self.vehicles + self.objects
        if len(everything) < 2:
            return
        positions = np.array([o.position for o in everything], dtype=float).reshape(-1, 2)
        diagonals = np.array([o.diagonal for o in everything], dtype=float)
        speeds = np.array([o.speed for o in everything], dtype=float)
        gaps = np.hypot(*(positions[None, :] - positions[:, None]).transpose(2, 0, 1))
        # RoadObject._is_colliding returns "no contact" beyond this distance
        maybe = (gaps <= (diagonals[:, None] + diagonals[None, :]) / 2 + speeds[:, None] * dt + SLACK).tolist()
        n_vehicles = len(self.vehicles)
        for i in range(n_vehicles):
            for j in range(i + 1, len(everything)):
                if maybe[i][j]:
                    self.vehicles[i].handle_collisions(everything[j], dt)

    def enforce_road_rules(self) -> None:
        """Stock ``RegulatedRoad.enforce_road_rules``, each trajectory predicted once, far pairs skipped."""
        for v in self.vehicles:
            if getattr(v, "is_yielding", False):
                if v.yield_timer >= self.YIELD_DURATION * self.REGULATION_FREQUENCY:
                    v.target_speed = v.lane.speed_limit
                    delattr(v, "color")
                    v.is_yielding = False
                else:
                    v.yield_timer += 1

        n = len(self.vehicles)
        if n < 2:
            return
        times = np.arange(0.25, 3, 0.25)  # stock is_conflict_possible's horizon and step
        # Prediction reads position, speed, lane and route only; yielding (below) changes none of them.
        trajectories = [v.predict_trajectory_constant_speed(times) for v in self.vehicles]
        points = np.array([np.array(p, dtype=float).reshape(-1, 2) for p, _ in trajectories])
        lengths = np.array([v.LENGTH for v in self.vehicles], dtype=float)
        gaps = np.linalg.norm(points[:, None] - points[None, :], axis=-1).min(axis=-1)
        maybe = gaps <= lengths[:, None] + SLACK
        for i in range(n - 1):
            for j in range(i + 1, n):
                if not maybe[i, j]:
                    continue
                v1, v2 = self.vehicles[i], self.vehicles[j]
                if self._conflict(v1, v2, trajectories[i], trajectories[j]):
                    yielding_vehicle = self.respect_priorities(v1, v2)
                    if (
                        yielding_vehicle is not None
                        and isinstance(yielding_vehicle, ControlledVehicle)
                        and not isinstance(yielding_vehicle, MDPVehicle)
                    ):
                        yielding_vehicle.color = self.YIELDING_COLOR
                        yielding_vehicle.target_speed = 0
                        yielding_vehicle.is_yielding = True
                        yielding_vehicle.yield_timer = 0

    @staticmethod
    def _conflict(v1, v2, trajectory_1, trajectory_2) -> bool:
        """Stock ``is_conflict_possible`` on already predicted trajectories."""
        positions_1, headings_1 = trajectory_1
        positions_2, headings_2 = trajectory_2
        for position_1, heading_1, position_2, heading_2 in zip(
            positions_1, headings_1, positions_2, headings_2, strict=False
        ):
            if np.linalg.norm(position_2 - position_1) > v1.LENGTH:
                continue
            if utils.rotated_rectangles_intersect(
                (position_1, 1.5 * v1.LENGTH, 0.9 * v1.WIDTH, heading_1),
                (position_2, 1.5 * v2.LENGTH, 0.9 * v2.WIDTH, heading_2),
            ):
                return True
        return False


class DeferredLaneUpdate:
    """Vehicle mixin: inside ``FastRegulatedRoad.step`` the lane look-up is left to the road's batch."""

    def on_state_update(self) -> None:
        pending = getattr(self.road, "pending_lane_updates", None)
        if pending is None:
            super().on_state_update()
        else:
            pending.append(self)


class FastKinematicObservation(KinematicObservation):
    """``KinematicObservation`` without pandas, for the raw (absolute, unnormalised, sorted) case."""

    def observe(self) -> np.ndarray:
        if not (self.absolute and not self.normalize and self.order == "sorted" and self.env.road):
            return super().observe()
        rows = [self.observer_vehicle.to_dict()]
        close = self.env.road.close_objects_to(
            self.observer_vehicle,
            self.env.PERCEPTION_DISTANCE,
            count=self.vehicles_count - 1,
            see_behind=self.see_behind,
            sort=True,
            vehicles_only=not self.include_obstacles,
        )
        if close:
            rows += [v.to_dict(None, observe_intentions=self.observe_intentions)
                     for v in close[-self.vehicles_count + 1:]]
        obs = np.zeros((max(self.vehicles_count, len(rows)), len(self.features)))
        obs[:len(rows)] = [[row.get(f, np.nan) for f in self.features] for row in rows]  # pandas fills NaN
        return obs.astype(self.space().dtype)


# imported last: highway_env.vehicle.controller imports the road modules above
from highway_env.vehicle.controller import ControlledVehicle, MDPVehicle  # noqa: E402


def trace_episode(env, seed: int, action_seed: int) -> tuple[list[bytes], int]:
    """Run one episode with uniformly random actions; return everything that can differ, as bytes, and its length.

    After every step: the observation, reward, termination flags and outcome, and
    every vehicle's position, heading, speed, lane and crash flag. Two envs whose
    traces are equal ran the same episode, bit for bit.
    """
    rng = np.random.default_rng(action_seed)
    obs, _ = env.reset(seed=seed)
    trace = [obs.tobytes()]
    done, steps = False, 0
    while not done:
        obs, reward, terminated, truncated, info = env.step(int(rng.integers(env.action_space.n)))
        steps += 1
        done = terminated or truncated
        state = np.array([[*v.position, v.heading, v.speed, v.crashed] for v in env.road.vehicles], dtype=float)
        lanes = repr([v.lane_index for v in env.road.vehicles])
        trace.append(b"|".join([obs.tobytes(), np.float64(reward).tobytes(), repr((terminated, truncated,
                                info["outcome"])).encode(), state.tobytes(), lanes.encode()]))
    return trace, steps
