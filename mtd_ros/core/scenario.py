"""The scenario's parameters and constants, without highway-env.

``ScenarioConfig`` and its checks live here so that what only reads or checks a
scenario (the launcher's pre-start checks, the decision node, the recorder) does not
import highway-env, gymnasium and matplotlib (about a second of start-up).
``mtd_ros.sim.env`` re-exports every name, so ``from mtd_ros.sim.env import ScenarioConfig``
works as before.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any

from mtd_ros.core.params import check_fields

VEHICLE_LENGTH = 5.0
"""highway-env's ``Vehicle.LENGTH`` [m] (tests/test_scenario.py checks that they agree)"""
FEATURES: tuple[str, ...] = ("presence", "x", "y", "vx", "vy", "heading")
ACCELERATIONS: dict[str, float] = {"SLOWER": -1.0, "IDLE": 0.0, "FASTER": 1.0}
APPROACH_LENGTH = 100.0  # highway-env's access lanes: o{k} -> ir{k}, stop line at their end

# IDM parameter sets for the human drivers' styles (drawn per vehicle).
# DISTANCE_WANTED is highway-env's IDM jam distance, measured centre to centre, so it
# includes the car's length (5 m): a bumper-to-bumper jam gap of 2 / 3 / 5 m.
# (A jam distance below the length makes a follower stop *inside* the car ahead:
# measured, an aggressive driver then rear-ends an ego waiting before the line.)
STYLES: dict[str, dict[str, float]] = {
    "aggressive": {"TIME_WANTED": 0.8, "DISTANCE_WANTED": VEHICLE_LENGTH + 2.0, "COMFORT_ACC_MAX": 4.0, "COMFORT_ACC_MIN": -4.0, "speed_gain": 1.1},
    "normal": {"TIME_WANTED": 1.5, "DISTANCE_WANTED": VEHICLE_LENGTH + 3.0, "COMFORT_ACC_MAX": 3.0, "COMFORT_ACC_MIN": -3.0, "speed_gain": 1.0},
    "defensive": {"TIME_WANTED": 2.0, "DISTANCE_WANTED": VEHICLE_LENGTH + 5.0, "COMFORT_ACC_MAX": 2.0, "COMFORT_ACC_MIN": -2.5, "speed_gain": 0.85},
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
