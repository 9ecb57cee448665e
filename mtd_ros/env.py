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

from dataclasses import asdict, dataclass, replace
from typing import Any

import gymnasium as gym
import numpy as np
from highway_env.envs.common.observation import KinematicObservation
from highway_env.envs.intersection_env import ConnectedLaneIntersectionEnv
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.controller import MDPVehicle
from highway_env.vehicle.kinematics import Vehicle

from mtd_ros.fast_road import DeferredLaneUpdate, FastKinematicObservation, FastRegulatedRoad, FastRoadNetwork
from mtd_ros.params import check_fields
from mtd_ros.tasks import DESTINATIONS, check_task

ENV_ID = "mtd-intersection-v0"
FEATURES: tuple[str, ...] = ("presence", "x", "y", "vx", "vy", "heading")
ACCELERATIONS: dict[str, float] = {"SLOWER": -1.0, "IDLE": 0.0, "FASTER": 1.0}
APPROACH_LENGTH = 100.0  # highway-env's access lanes: o{k} -> ir{k}, stop line at their end

# IDM parameter sets for the human drivers' styles (drawn per vehicle).
# DISTANCE_WANTED is highway-env's IDM jam distance, measured centre to centre, so it
# includes the car's length (5 m): a bumper-to-bumper jam gap of 2 / 3 / 5 m.
# (A jam distance below the length makes a follower stop *inside* the car ahead:
# measured, an aggressive driver then rear-ends an ego waiting before the line.)
STYLES: dict[str, dict[str, float]] = {
    "aggressive": {"TIME_WANTED": 0.8, "DISTANCE_WANTED": Vehicle.LENGTH + 2.0, "COMFORT_ACC_MAX": 4.0, "COMFORT_ACC_MIN": -4.0, "speed_gain": 1.1},
    "normal": {"TIME_WANTED": 1.5, "DISTANCE_WANTED": Vehicle.LENGTH + 3.0, "COMFORT_ACC_MAX": 3.0, "COMFORT_ACC_MIN": -3.0, "speed_gain": 1.0},
    "defensive": {"TIME_WANTED": 2.0, "DISTANCE_WANTED": Vehicle.LENGTH + 5.0, "COMFORT_ACC_MAX": 2.0, "COMFORT_ACC_MIN": -2.5, "speed_gain": 0.85},
}


@dataclass(frozen=True)
class ScenarioConfig:
    """Every knob of the scenario, with the defaults the scenario report argues for.

    Reward per step: ``w_c * r_c + w_e * r_e + w_a * r_a`` with
    ``r_c = collision_penalty`` on the step the ego crashes (else 0),
    ``r_e = efficiency_reward * clip((v - v_lo) / (v_hi - v_lo), 0, 1)`` for
    ``(v_lo, v_hi) = speed_reward_range`` every step, and ``r_a = arrival_reward``
    on the step it arrives. The collision and arrival terms dominate the speed
    term on purpose: an episode's whole speed bonus is at most
    ``efficiency_reward * duration * policy_frequency``.
    """

    spawn_distance: float = 60.0
    """ego's distance (centre) before the stop line at reset [m]. Braking at 1 m/s^2 from
    8 m/s takes ~33 m, so the ego can always stop before the line (highway-env's own
    ~32 m at 10 m/s cannot); farther back only lengthens episodes (docs/scenario.md)."""
    initial_speed: float = 8.0
    """ego's speed at reset [m/s]: the human drivers' spawn speed, so it enters the flow"""
    max_speed: float = 12.0
    """ego's speed is clamped to [0, max_speed] [m/s]"""
    duration: float = 40.0
    """episode length before a timeout [s]: room to wait ~30 s for a gap, as in the paper"""
    policy_frequency: int = 1
    """decisions per second [Hz]"""
    simulation_frequency: int = 15
    """simulation frames per second [Hz]"""
    spawn_probability: float = 0.6
    """traffic density: chance per decision step that a new human-driven car enters
    (highway-env's default; it sets how long a waiting ego waits for a gap)"""
    initial_vehicles: int = 10
    """human-driven cars placed at reset (highway-env's default; they make the
    conflicts an ego meets on its first pass)"""
    clear_ego_lane: bool = True
    """remove human-driven cars ahead of the ego in its approach lane at reset, so
    that the task is the crossing decision, not following a car that stops hard at
    the line (cars that merge into the ego's path in the junction remain)"""
    junction_stop_limit: float = 6.0
    """a human-driven car standing still inside the junction this long [s] is towed away:
    highway-env's yielding rule sometimes gridlocks two cars in the junction for the
    rest of the episode (measured: 4 / 30 episodes), blocking a waiting ego's route"""
    style_weights: tuple[float, float, float] = (0.3, 0.4, 0.3)
    """probability of aggressive / normal / defensive human drivers"""
    vehicles_count: int = 10
    """rows of the observation matrix: the ego and its nearest vehicles"""
    collision_penalty: float = -10.0
    efficiency_reward: float = 0.1
    speed_reward_range: tuple[float, float] = (6.0, 10.0)
    arrival_reward: float = 10.0
    w_c: float = 1.0
    w_e: float = 1.0
    w_a: float = 1.0

    def replace(self, **changes: Any) -> "ScenarioConfig":
        """A copy with ``changes``, each checked against its field's type (``UsageError`` names the field)."""
        return replace(self, **check_fields(type(self), changes, "scenario"))

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> "ScenarioConfig":
        """The inverse of ``to_dict`` after a JSON round trip (lists back to tuples)."""
        return cls().replace(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})

    def __post_init__(self) -> None:
        if not 0 < self.spawn_distance < APPROACH_LENGTH:
            raise ValueError(f"spawn_distance must be in (0, {APPROACH_LENGTH}) m, got {self.spawn_distance}")
        if not 0 <= self.initial_speed <= self.max_speed:
            raise ValueError(f"initial_speed must be in [0, max_speed={self.max_speed}], got {self.initial_speed}")
        if self.duration <= 0 or self.policy_frequency <= 0:
            raise ValueError("duration and policy_frequency must be positive")
        if self.simulation_frequency % self.policy_frequency:
            raise ValueError("simulation_frequency must be a multiple of policy_frequency")
        if self.junction_stop_limit <= 0:
            raise ValueError(f"junction_stop_limit must be positive (inf disables it), got {self.junction_stop_limit}")
        if not 0 <= self.spawn_probability <= 1:
            raise ValueError(f"spawn_probability must be in [0, 1], got {self.spawn_probability}")
        if self.vehicles_count < 1:
            raise ValueError("vehicles_count must be at least 1 (the ego)")
        if len(self.style_weights) != len(STYLES) or min(self.style_weights) < 0 or sum(self.style_weights) <= 0:
            raise ValueError(f"style_weights needs {len(STYLES)} non-negative weights (aggressive, normal, defensive)")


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

    def randomize_behavior(self) -> None:
        super().randomize_behavior()
        env_weights = getattr(self.road, "style_weights", (0.3, 0.4, 0.3))
        p = np.asarray(env_weights, dtype=float) / np.sum(env_weights)
        self.style = list(STYLES)[int(self.road.np_random.choice(len(STYLES), p=p))]
        params = STYLES[self.style]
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

    @staticmethod
    def _highway_config(task: str, s: ScenarioConfig) -> dict:
        return {
            "destination": DESTINATIONS[task],
            "duration": s.duration,
            "policy_frequency": s.policy_frequency,
            "simulation_frequency": s.simulation_frequency,
            "spawn_probability": s.spawn_probability,
            "initial_vehicle_count": s.initial_vehicles,
            "other_vehicles_type": "mtd_ros.env.HumanVehicle",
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


def ego_route(task: str, spacing: float = 0.25) -> Route:
    """The ego's route for ``task`` from highway-env's lane definitions (built once, cached)."""
    key = (check_task(task), spacing)
    if key not in _ROUTES:
        env = make_env(task, ScenarioConfig(spawn_probability=0.0, initial_vehicles=0))
        env.reset(seed=0)
        k = DESTINATIONS[task][1]
        lanes = (("o0", "ir0", 0), ("ir0", f"il{k}", 0), (f"il{k}", f"o{k}", 0))
        starts, xy, heading, s_all, total = [], [], [], [], 0.0
        for index in lanes:
            lane = env.road.network.get_lane(index)
            starts.append(total)
            local = np.arange(0.0, lane.length, spacing)
            xy.extend(lane.position(x, 0.0) for x in local)
            heading.extend(lane.heading_at(x) for x in local)
            s_all.extend(total + local)
            total += lane.length
        _ROUTES[key] = Route(task, lanes, tuple(starts), np.asarray(s_all), np.asarray(xy), np.asarray(heading),
                             stop_line=starts[1], goal=starts[2] + 25.0)
    return _ROUTES[key]


gym.register(id=ENV_ID, entry_point="mtd_ros.env:IntersectionTaskEnv")


def make_env(task: str, config: ScenarioConfig | None = None, render_mode: str | None = None,
             fast_road: bool = True) -> IntersectionTaskEnv:
    """Build the intersection for ``task`` (``left | straight | right``).

    ``fast_road=False`` runs highway-env's stock road classes instead of the
    bit-identical faster ones (``mtd_ros.fast_road``): the reference they are tested against.
    """
    env = gym.make(ENV_ID, config={"task": task, "scenario": config or ScenarioConfig(), "fast_road": fast_road},
                   render_mode=render_mode, disable_env_checker=True)
    return env.unwrapped
