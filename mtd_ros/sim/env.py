"""highway-env's unsignalized intersection, set up as the paper's three tasks.

``make_env(task, config)`` builds highway-env's ``intersection-v2`` logic (background
vehicles detect neighbours on connected lanes, so they rarely crash into each other)
with the changes the paper needs:

- actions 0 / 1 / 2 command -1 / 0 / +1 m/s^2, held on the ego for the whole
  decision period (stock ``_simulate`` passes the action on the first frame only);
  the ego follows its route with highway-env's lateral controller (paper Eq. 1-2)
  on the kinematic bicycle model (Eq. 3), speed clamped to ``[0, max_speed]``;
- the paper's reward ``r = w_c r_c + w_e r_e + w_a r_a`` (see ``ScenarioConfig``);
- human drivers with aggressive / normal / defensive IDM styles drawn per vehicle,
  random spawn positions and intentions, speeds clamped at zero;
- an outcome for every episode: ``arrived`` (at the task's own exit), ``crashed``
  or ``timeout``; background-only collisions are counted apart in ``info``.
"""

from __future__ import annotations

import copy
import functools
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
from highway_env.envs.common.observation import KinematicObservation
from highway_env.envs.intersection_env import ConnectedLaneIntersectionEnv
from highway_env.road.road import RoadNetwork
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.controller import MDPVehicle
from highway_env.vehicle.kinematics import Vehicle

from mtd_ros.core.scenario import (
    ACCELERATIONS,
    APPROACH_LENGTH,
    FEATURES,
    STYLES,
    VEHICLE_LENGTH,
    ScenarioConfig,
)
from mtd_ros.core.tasks import DESTINATIONS, check_task
from mtd_ros.sim.fast_road import (
    DeferredLaneUpdate,
    FastKinematicObservation,
    FastRegulatedRoad,
    FastRoadNetwork,
)

__all__ = ["ACCELERATIONS", "APPROACH_LENGTH", "ENV_ID", "FEATURES", "STYLES", "VEHICLE_LENGTH", "ScenarioConfig",
           "EgoVehicle", "HumanVehicle", "IntersectionTaskEnv", "Route", "ego_route", "make_env"]

ENV_ID = "mtd-intersection-v0"


class EgoVehicle(DeferredLaneUpdate, MDPVehicle):
    """The autonomous vehicle: a held longitudinal acceleration, route-following steering.

    Subclassing ``MDPVehicle`` keeps the stock ego's exemption from the road's
    yielding rules; the decision to yield is the policy's.
    """

    max_speed: float = 12.0
    command: float = 0.0

    def act(self, action: str | None = None) -> None:
        if action is not None:
            self.command = ACCELERATIONS[action]
        self.follow_road()
        steering = self.steering_control(self.target_lane_index)
        Vehicle.act(self, {"steering": steering, "acceleration": self.command})

    def step(self, dt: float) -> None:
        super().step(dt)
        self.speed = float(np.clip(self.speed, 0.0, self.max_speed))


class HumanVehicle(DeferredLaneUpdate, IDMVehicle):
    """An IDM driver whose style is drawn per vehicle; never reverses."""

    style: str = "normal"

    def randomize_behavior(self, reaching: float | None = None) -> None:
        """A style drawn by the road's ``style_weights``; with ``reaching``, only among the styles whose target
        speed (capped by the lane's limit, as IDM caps it) reaches it: a car seen driving faster than a defensive
        driver's target is not one. With none the draw is the env's own."""
        super().randomize_behavior()
        weights = np.asarray(getattr(self.road, "style_weights", (0.3, 0.4, 0.3)), dtype=float)
        if reaching is not None:
            limit = self.lane.speed_limit
            fits = np.array([min(limit * params["speed_gain"], limit) >= reaching for params in STYLES.values()])
            if (weights * fits).sum() > 0:
                weights = weights * fits
        p = weights / np.sum(weights)
        self.set_style(list(STYLES)[int(self.road.np_random.choice(len(STYLES), p=p))])

    def set_style(self, style: str) -> None:
        """Drive as ``style`` (a key of ``STYLES``) from now on: its IDM parameters and target speed."""
        params = STYLES[style]
        self.style = style
        for key in ("TIME_WANTED", "DISTANCE_WANTED", "COMFORT_ACC_MAX", "COMFORT_ACC_MIN"):
            setattr(self, key, params[key])
        self.target_speed = self.lane.speed_limit * params["speed_gain"]

    def step(self, dt: float) -> None:
        super().step(dt)
        if self.speed < 0:
            self.speed = 0.0


class IntersectionTaskEnv(ConnectedLaneIntersectionEnv):
    """One task of the intersection; see the module docstring."""

    scenario: ScenarioConfig
    task: str

    def __init__(self, config: dict | None = None, render_mode: str | None = None) -> None:
        config = dict(config or {})
        self.task = check_task(config.pop("task", "left"))
        self.fast_road = bool(config.pop("fast_road", True))
        self.scenario = config.pop("scenario", None) or ScenarioConfig()
        config.update(self._highway_config(self.task, self.scenario))
        super().__init__(config=config, render_mode=render_mode)

    def __deepcopy__(self, memo: dict) -> "IntersectionTaskEnv":
        """A copy that shares the road network and its lanes with this env (nothing edits them once the road is
        built, and ``reset`` builds a new one): copying is cheaper, and the lane index ``FastRoadNetwork`` keys by
        lane identity stays valid in the copy, so a copy steps as fast as the original."""
        network = getattr(getattr(self, "road", None), "network", None)
        if network is not None:
            memo.setdefault(id(network), network)
            for to_dict in network.graph.values():
                for lanes in to_dict.values():
                    for lane in lanes:
                        memo.setdefault(id(lane), lane)
        clone = self.__class__.__new__(self.__class__)
        memo[id(self)] = clone
        clone.__dict__.update(copy.deepcopy(self.__dict__, memo))
        return clone

    @staticmethod
    def _highway_config(task: str, s: ScenarioConfig) -> dict:
        return {
            "destination": DESTINATIONS[task],
            "duration": s.duration,
            "policy_frequency": s.policy_frequency,
            "simulation_frequency": s.simulation_frequency,
            "spawn_probability": s.spawn_probability,
            "initial_vehicle_count": s.initial_vehicles,
            "other_vehicles_type": "mtd_ros.sim.env.HumanVehicle",
            "observation": {
                "type": "Kinematics",
                "vehicles_count": s.vehicles_count,
                "features": list(FEATURES),
                "absolute": True,
                "normalize": False,
                "clip": False,
                "flatten": False,
                "order": "sorted",
                "see_behind": True,
            },
            "action": {"type": "DiscreteMetaAction", "longitudinal": True, "lateral": False, "target_speeds": [0, 4.5, 9]},
        }

    # --- episode set-up -------------------------------------------------------------

    def _reset(self) -> None:
        self.background_crashes = 0
        self.background_gridlocks = 0
        self._crashed_ids: set[int] = set()
        self.reward_components = {"collision": 0.0, "efficiency": 0.0, "arrival": 0.0}
        super()._reset()

    def _make_road(self) -> None:
        super()._make_road()
        if self.fast_road:
            stock = self.road
            network = FastRoadNetwork()
            network.graph = stock.network.graph
            network.freeze()
            self.road = FastRegulatedRoad(network=network, vehicles=stock.vehicles, obstacles=stock.objects,
                                          np_random=stock.np_random, record_history=stock.record_history,
                                          neighbour_vehicles_connected_lanes=stock.neighbour_vehicles_connected_lanes)
        self.road.style_weights = self.scenario.style_weights

    def define_spaces(self) -> None:
        super().define_spaces()
        if self.fast_road and type(self.observation_type) is KinematicObservation:
            options = {k: v for k, v in self.config["observation"].items() if k != "type"}
            self.observation_type = FastKinematicObservation(self, **options)
            self.observation_space = self.observation_type.space()

    def _make_vehicles(self, n_vehicles: int = 10) -> None:
        """highway-env's traffic set-up (spawns, 3 s of warm-up, a challenger) with our ego."""
        for t in range(n_vehicles - 1):
            self._spawn_vehicle(np.linspace(0, 80, n_vehicles)[t])
        frequency = self.config["simulation_frequency"]
        for _ in range(3 * frequency):
            self.road.act()
            self.road.step(1 / frequency)
        if n_vehicles > 0:
            self._spawn_vehicle(60, spawn_probability=1.0, go_straight=True, position_deviation=0.1, speed_deviation=0.0)

        lane_index = ("o0", "ir0", 0)
        lane = self.road.network.get_lane(lane_index)
        s0 = APPROACH_LENGTH - self.scenario.spawn_distance
        ego = EgoVehicle(self.road, lane.position(s0, 0.0), heading=lane.heading_at(s0), speed=self.scenario.initial_speed)
        ego.max_speed = self.scenario.max_speed
        ego.plan_route_to(DESTINATIONS[self.task])
        for v in list(self.road.vehicles):
            too_close = np.linalg.norm(v.position - ego.position) < 20
            ahead_in_lane = (
                self.scenario.clear_ego_lane
                and v.lane_index[:2] == lane_index[:2]
                and lane.local_coordinates(v.position)[0] > s0
            )
            if too_close or ahead_in_lane:
                self.road.vehicles.remove(v)
        self.road.vehicles.append(ego)
        self.controlled_vehicles = [ego]

    # --- stepping -------------------------------------------------------------------

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict]:
        obs, reward, terminated, truncated, info = super().step(action)
        self._count_background_crashes()
        self._clear_gridlocks()
        info["outcome"] = self.outcome()
        info["reward_components"] = dict(self.reward_components)
        info["background_crashes"] = self.background_crashes
        info["background_gridlocks"] = self.background_gridlocks
        return obs, reward, terminated, truncated, info

    def _count_background_crashes(self) -> None:
        """Count human-driven cars that crashed among themselves, then tow them away.

        A collision between two human drivers is not the ego's failure; it is counted
        (per car involved) in ``info["background_crashes"]``. The wrecks are removed at
        the end of the decision step, so that they never block the ego's route for the
        rest of the episode (stock highway-env leaves them standing in the junction).
        """
        if self.vehicle.crashed:
            return
        wrecks = [v for v in self.road.vehicles if v.crashed and v not in self.controlled_vehicles]
        for v in wrecks:
            if id(v) not in self._crashed_ids:
                self._crashed_ids.add(id(v))
                self.background_crashes += 1
            self.road.vehicles.remove(v)

    def _clear_gridlocks(self) -> None:
        """Tow away human-driven cars that have stood still inside the junction too long.

        The stand-still time is kept on the vehicle itself (not keyed by ``id``), so a
        deep copy of the env evolves exactly like the original.
        """
        period = 1.0 / self.config["policy_frequency"]
        for v in list(self.road.vehicles):
            if v in self.controlled_vehicles:
                continue
            last = getattr(v, "last_position", None)
            crept = np.inf if last is None else float(np.linalg.norm(v.position - last))
            v.last_position = v.position.copy()
            standing = v.lane_index[0].startswith("ir") and crept < 0.5  # IDM creeps at ~0.1 m/s when held
            v.junction_stop_time = getattr(v, "junction_stop_time", 0.0) + period if standing else 0.0
            if v.junction_stop_time >= self.scenario.junction_stop_limit:
                self.road.vehicles.remove(v)
                self.background_gridlocks += 1

    def _reward(self, action: int) -> float:
        s = self.scenario
        ego = self.vehicle
        lo, hi = s.speed_reward_range
        r_c = s.collision_penalty if ego.crashed else 0.0
        r_e = s.efficiency_reward * float(np.clip((ego.speed - lo) / (hi - lo), 0.0, 1.0))
        r_a = s.arrival_reward if self.arrived() else 0.0
        self.reward_components = {"collision": s.w_c * r_c, "efficiency": s.w_e * r_e, "arrival": s.w_a * r_a}
        return float(sum(self.reward_components.values()))

    def _rewards(self, action: int) -> dict[str, float]:
        return dict(self.reward_components)

    def arrived(self) -> bool:
        """At the task's own exit, 25 m down the exit lane (highway-env's arrival distance)."""
        ego = self.vehicle
        return (
            ego.lane_index[0].startswith("il")
            and ego.lane_index[1] == DESTINATIONS[self.task]
            and ego.lane.local_coordinates(ego.position)[0] >= 25.0
        )

    def outcome(self) -> str | None:
        if self.vehicle.crashed:
            return "crashed"
        if self.arrived():
            return "arrived"
        if self.time >= self.config["duration"]:
            return "timeout"
        return None

    def _is_terminated(self) -> bool:
        return self.vehicle.crashed or self.arrived()

    def _is_truncated(self) -> bool:
        return not self._is_terminated() and self.time >= self.config["duration"]

    def _info(self, obs: np.ndarray, action: int | None) -> dict:
        return {"speed": self.vehicle.speed, "crashed": self.vehicle.crashed, "action": action}


@dataclass(frozen=True)
class Route:
    """The ego's path for one task, sampled along its lane centres (static map knowledge).

    ``s`` is the distance along the route from the start of the approach lane ``o0``;
    ``stop_line`` is where the approach lane ends, ``goal`` where the ego counts as
    arrived (25 m down its exit lane).
    """

    task: str
    lanes: tuple[tuple[str, str, int], ...]
    starts: tuple[float, ...]
    s: np.ndarray
    xy: np.ndarray
    heading: np.ndarray
    stop_line: float
    goal: float

    def along(self, lane_index: tuple, longitudinal: float, position: np.ndarray | None = None) -> float:
        """Route distance of a point given on one of the route's lanes (else the nearest sample)."""
        key = tuple(lane_index[:2])
        for lane, start in zip(self.lanes, self.starts):
            if lane[:2] == key:
                return float(start + longitudinal)
        if position is None:
            raise ValueError(f"lane {lane_index} is not on the {self.task} route")
        return float(self.s[int(np.argmin(np.sum((self.xy - np.asarray(position)[:2]) ** 2, axis=1)))])

    def locate(self, position: np.ndarray) -> float:
        """Route distance of the route sample nearest to ``position``."""
        return float(self.s[int(np.argmin(np.sum((self.xy - np.asarray(position)[:2]) ** 2, axis=1)))])


_ROUTES: dict[tuple[str, float], Route] = {}


@functools.cache
def empty_road_network() -> RoadNetwork:
    """The intersection's road network, built once without traffic (static map knowledge)."""
    env = make_env("left", ScenarioConfig(spawn_probability=0.0, initial_vehicles=0))
    env.reset(seed=0)
    return env.road.network


def sample_lanes(network: RoadNetwork, lanes: tuple[tuple[str, str, int], ...],
                 spacing: float) -> tuple[list[float], np.ndarray, np.ndarray, np.ndarray]:
    """A chain of lanes sampled every ``spacing`` metres along their centres: each lane's start along the chain,
    and the samples' chain distance, position and heading."""
    starts, xy, heading, s_all, total = [], [], [], [], 0.0
    for index in lanes:
        lane = network.get_lane(index)
        starts.append(total)
        local = np.arange(0.0, lane.length, spacing)
        xy.extend(lane.position(x, 0.0) for x in local)
        heading.extend(lane.heading_at(x) for x in local)
        s_all.extend(total + local)
        total += lane.length
    return starts, np.asarray(s_all), np.asarray(xy), np.asarray(heading)


def ego_route(task: str, spacing: float = 0.25) -> Route:
    """The ego's route for ``task`` from highway-env's lane definitions (built once, cached)."""
    key = (check_task(task), spacing)
    if key not in _ROUTES:
        k = DESTINATIONS[task][1]
        lanes = (("o0", "ir0", 0), ("ir0", f"il{k}", 0), (f"il{k}", f"o{k}", 0))
        starts, s, xy, heading = sample_lanes(empty_road_network(), lanes, spacing)
        _ROUTES[key] = Route(task, lanes, tuple(starts), s, xy, heading, stop_line=starts[1], goal=starts[2] + 25.0)
    return _ROUTES[key]


gym.register(id=ENV_ID, entry_point="mtd_ros.sim.env:IntersectionTaskEnv")


def make_env(task: str, config: ScenarioConfig | None = None, render_mode: str | None = None,
             fast_road: bool = True) -> IntersectionTaskEnv:
    """Build the intersection for ``task`` (``left | straight | right``).

    ``fast_road=False`` runs highway-env's stock road classes instead of the
    bit-identical faster ones (``mtd_ros.sim.fast_road``): the reference they are tested against.
    """
    env = gym.make(ENV_ID, config={"task": task, "scenario": config or ScenarioConfig(), "fast_road": fast_road},
                   render_mode=render_mode, disable_env_checker=True)
    return env.unwrapped
