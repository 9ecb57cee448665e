"""The rule's decision: gap acceptance on the predicted conflicts and a following cap; ``RulePolicy`` and
``MapRulePolicy`` (the package docstring says how they decide)."""

from __future__ import annotations

import inspect
from typing import Any

import numpy as np
from tqdm import tqdm

import mtd_ros.policies.rule.kernels as kernels
from mtd_ros.core.tasks import CRUISE, SLOW_DOWN, SPEED_UP
from mtd_ros.policies.base import register
from mtd_ros.policies.paths import lane_map
from mtd_ros.policies.rule.assess import assess
from mtd_ros.policies.rule.ego import _PROFILES, _X, _Y, ACC, EGO_LENGTH, EgoModel, _times
from mtd_ros.policies.rule.predict import Predictor
from mtd_ros.sim.env import FEATURES, ScenarioConfig, ego_route
from mtd_ros.wire.messages import Observation


@register("rule", takes_scenario=True)
class RulePolicy(EgoModel, Predictor):
    """Gap acceptance with constant-velocity prediction; see the package docstring."""

    name = "rule"

    def __init__(self, pet: float = 0.7, reach: float = 4.5, corridor: float = 2.5, horizon: float = 7.0,
                 stop_margin: float = 1.0, dt: float = 0.1, jam_gap: float = 2.0,
                 approach_speed: float = 5.0, commit_time: float = 3.0, predict: str = "line",
                 accel: float = 2.0, fast_speed: float = 11.0, accel_below: float = float("inf"),
                 merge_pet: float = 0.0,
                 lead_angle: float = 30.0, waiting_gap: float = 0.0, scenario: ScenarioConfig | None = None) -> None:
        if predict not in ("line", "map"):
            raise ValueError(f"predict must be 'line' or 'map', got {predict!r}")
        if waiting_gap < 0:
            raise ValueError(f"waiting_gap must be >= 0 (0: off), got {waiting_gap}")
        if merge_pet < 0:
            raise ValueError(f"merge_pet must be >= 0 (0: a car predicted along the route is one to follow), "
                             f"got {merge_pet}")
        scenario = scenario or ScenarioConfig()
        self.vmax = float(scenario.max_speed)
        self.frame = 1.0 / scenario.simulation_frequency
        self.period = 1.0 / scenario.policy_frequency
        self.approach_speed, self.commit_time = float(approach_speed), float(commit_time)
        self.jam_gap = float(jam_gap)
        self.pet, self.reach, self.corridor = float(pet), float(reach), float(corridor)
        self.horizon, self.stop_margin, self.dt = float(horizon), float(stop_margin), float(dt)
        self.predict, self.accel, self.fast_speed = predict, float(accel), float(fast_speed)
        self.accel_below, self.merge_pet = float(accel_below), float(merge_pet)
        self.lead_angle, self.waiting_gap = float(lead_angle), float(waiting_gap)
        self._standing_ego: np.ndarray | None = None
        self.lanes = lane_map() if predict == "map" else None
        self.route = None
        self._prepare_tables()
        _load_kernels()

    def reset(self, task: str, seed: int) -> None:
        self.route = ego_route(task)

    def act(self, obs: Observation) -> int:
        if tuple(obs.features) != FEATURES:
            raise ValueError(f"the rule reads features {list(FEATURES)}, the observation has {list(obs.features)}")
        return self.decide(obs.matrix, obs.task)

    def decide(self, matrix: np.ndarray, task: str) -> int:
        """The action for one observation matrix (``FEATURES`` columns) on ``task``."""
        s0, v0, far, lead = self._view(matrix, task)
        q = self._quantities(s0, v0, far, lead)
        return min(int(q[-1]), self._gap_acceptance(s0, v0, q, far))

    def _quantities(self, s0: float, v0: float, far: np.ndarray, lead: tuple[float, float] | None) -> np.ndarray:
        """What the decision (and ``assess``) is made of, ``kernels.QUANTITIES``: the room to the line, whether the
        ego can still stop there (now, after speeding up, after cruising), whether speeding up reaches it within
        ``commit_time``, the three profiles' margins to the points within the horizon, the following cap."""
        t, n1 = _times(self.horizon, self.dt, self.period)
        has_lead = lead is not None
        lead_s, lead_v = lead if has_lead else (0.0, 0.0)
        return kernels.quantities(s0, v0, far, has_lead, lead_s, lead_v, t, n1, _PROFILES, ACC, self.dt, self.vmax,
                                  self.period, self.frame, self.route.stop_line, self.stop_margin, self.commit_time,
                                  self.horizon, self.pet, self.reach, self.jam_gap, EGO_LENGTH, SLOW_DOWN, CRUISE,
                                  SPEED_UP)

    def action_probs(self, task: str, matrices: np.ndarray) -> np.ndarray:
        """One-hot decisions for a batch of recorded observations (the rule is memoryless), so that
        ``mtd dataset relabel`` can label a dataset with it after the fact."""
        out = np.zeros((len(matrices), 3), np.float32)
        for i, matrix in enumerate(tqdm(matrices, desc=f"{self.name} labels ({task})", unit="step", leave=False)):
            out[i, self.decide(matrix, task)] = 1.0
        return out

    def assess(self, matrix: np.ndarray, task: str) -> np.ndarray:
        """The rule's view of one observation, as ``ASSESSMENT`` (``mtd_ros.policies.rule.assess``)."""
        return assess(self, matrix, task)

    def _view(self, matrix: np.ndarray, task: str) -> tuple[float, float, np.ndarray, tuple[float, float] | None]:
        """The ego's position on ``task``'s route and its speed, the predicted conflict points (up to
        ``_lookahead()``) and the lead car."""
        m = np.asarray(matrix, dtype=float)
        s0, v0 = self._ego_state(m, task)
        self._standing_ego = m[0, [_X, _Y]] if self.waiting_gap > 0 and v0 < 0.5 else None
        points, lead = self._conflict_points(m[1:], s0)
        return s0, v0, points, lead

    def _gap_acceptance(self, s0: float, v0: float, q: np.ndarray, far: np.ndarray) -> int:
        """Gap acceptance on the ``_quantities`` ``q`` (the package docstring, step 3)."""
        _, can_stop, stops_up, stops_cruise, soon = q[:5]
        free = q[5:8] >= self.pet  # speed up; cruise, then speed up; slow down, then speed up
        go_free = bool(free[0])
        if can_stop:  # it can still stop before the line
            if go_free and (stops_up or (soon and self._clear_to_commit(s0, v0, far))):
                return SPEED_UP  # accept the gap: close enough to trust the prediction
            # approach as fast as keeps it able to stop, to be near the line when a gap comes
            cap = np.inf if go_free else self.approach_speed
            for action, acc, stops in ((SPEED_UP, ACC, stops_up), (CRUISE, 0.0, stops_cruise)):
                if min(v0 + acc * self.period, self.vmax) <= cap and stops:
                    return action
            return SLOW_DOWN
        for action, is_free in zip((SPEED_UP, CRUISE, SLOW_DOWN), free):
            if is_free:
                return action
        return SPEED_UP

    def _clear_to_commit(self, s0: float, v0: float, far: np.ndarray) -> bool:
        """Whether the ego may commit by speeding up now, where it could no longer stop after it: a hook that
        always allows it here (``mtd_ros.research.commit_check`` checks it on ``far``, the points up to
        ``_lookahead()``)."""
        return True


_KERNELS_LOADED = False


def _load_kernels() -> None:
    """Assess one made-up scene (the ego on its left-turn approach, a car on the right turn's exit) with each predictor,
    once per process, so that the compiled kernels (``kernels``) are loaded now and the first decision costs what every
    other does."""
    global _KERNELS_LOADED
    if _KERNELS_LOADED:
        return
    _KERNELS_LOADED = True
    m = np.zeros((2, len(FEATURES)))
    m[:, FEATURES.index("presence")] = 1.0
    m[0, [_X, _Y]] = ego_route("left").xy[40]
    m[1, [_X, _Y]] = ego_route("right").xy[-40]
    m[:, FEATURES.index("vx")] = 5.0
    for predict in ("map", "line"):
        RulePolicy(predict=predict).assess(m, "left")


MAP_DEFAULTS: dict[str, Any] = {"predict": "map", "pet": 0.4, "horizon": 4.0, "accel": 2.0, "accel_below": 2.0}


@register("rule_map", takes_scenario=True)
class MapRulePolicy(RulePolicy):
    """The rule with map-aware prediction and the parameters chosen for it on the tuning seeds (``MAP_DEFAULTS``,
    docs/scenario.md "The rule with the map"). A car predicted along its lane is predicted better than along a
    straight line, so the horizon and the post-encroachment gap are shorter; only cars slower than 2 m/s are also
    predicted speeding up: those are the ones that stand in the junction and then move off."""

    name = "rule_map"

    def __init__(self, **params: Any) -> None:
        super().__init__(**{**MAP_DEFAULTS, **params})


MapRulePolicy.__signature__ = inspect.signature(RulePolicy).replace(parameters=[  # type: ignore[attr-defined]
    p.replace(default=MAP_DEFAULTS.get(p.name, p.default)) for p in inspect.signature(RulePolicy).parameters.values()])
