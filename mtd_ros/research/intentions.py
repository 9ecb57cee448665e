"""What the other drivers mean to do, inferred from how they moved: a belief over each car's style and turn.

highway-env draws each car's style (``STYLES``: its IDM parameters and target speed) and its
destination once, when the car spawns, and neither changes. The ego cannot observe them, but
it sees what they make the car do: a defensive driver accelerates more gently and settles
1.5 m/s slower, an aggressive one keeps a shorter gap, and a car yields, or not, by where it is
going, and in the last metres of its approach lane it steers into its turn.

``Intentions`` keeps, for every car of the observation, a belief over its style and its turn
(an array ``(styles, turns)``, the turn ``t`` leading from arm ``k`` to arm ``k + 1 + t``):
the prior (the env's style weights, every turn alike) when the car is first seen. Each step,
the previous observation is rebuilt by ``imagine`` once per hypothesis, every car driving that
style and taking that turn, and played on to now (the ego doing what it did). A car's speed
and position where it got to, against where it was observed, is the likelihood of that
hypothesis: Gaussian in the speed and position errors (``speed_noise``, ``position_noise``),
its squared error capped at ``cap`` so that a miss the rebuild causes (a car it lacks, a lane
it fits wrongly) weighs like an unlikely event, not an impossible one. The cars are matched
between the steps by where the hypotheses put them (the nearest observed car within
``match`` metres). A car in the junction shows its turn; its belief's turns stop mattering.

``draw_believed`` (``mtd_ros.research.imagined_scene``) draws each car's style and turn from its belief (``imagine_variant(..., beliefs=...)``), so
that the futures the check plays are those the cars' behaviour so far makes likely (tried, not shipped:
``imagined_variants:intentions=true``; docs/research/imagined_variants.md). It is a function of
the episode's observations only, so a decision node runs it.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from mtd_ros.core.scenario import FEATURES, STYLES, VEHICLE_LENGTH, ScenarioConfig
from mtd_ros.core.tasks import CRUISE
from mtd_ros.planning.sampled import template
from mtd_ros.research.imagined_scene import imagine_variant
from mtd_ros.wire.messages import Observation

_F = {name: FEATURES.index(name) for name in FEATURES}

TURNS = 3
"""the turns a car on its approach lane can take: to each of the other three arms"""
HYPOTHESES = [(style, turn) for style in range(len(STYLES)) for turn in range(TURNS)]


def prior(style_weights: Any) -> np.ndarray:
    """The belief in a car first seen: the env's style weights, every turn alike."""
    weights = np.asarray(style_weights, dtype=float)
    return np.outer(weights / weights.sum(), np.full(TURNS, 1.0 / TURNS))


class Intentions:
    """``intentions(obs) -> beliefs``, an array ``(rows, styles, turns)`` for the rows of ``obs.matrix`` (row 0, the
    ego, holds the prior); ``reset()`` per episode. ``simulate(obs, beliefs)`` rebuilds ``obs`` as a ``Simulation``
    whose cars take their style and turn from ``beliefs`` (``imagine``)."""

    def __init__(self, simulate: Callable[[Observation, np.ndarray], Any], style_weights: Any = (0.3, 0.4, 0.3),
                 speed_noise: float = 0.3, position_noise: float = 0.5, cap: float = 9.0,
                 match: float = VEHICLE_LENGTH) -> None:
        if min(speed_noise, position_noise, cap, match) <= 0:
            raise ValueError(f"intentions: speed_noise, position_noise, cap and match must be positive, got "
                             f"{speed_noise}, {position_noise}, {cap}, {match}")
        self.simulate, self.prior = simulate, prior(style_weights)
        self.speed_noise, self.position_noise, self.cap, self.match = (float(speed_noise), float(position_noise),
                                                                       float(cap), float(match))
        self.previous: Observation | None = None
        self.beliefs = np.zeros((0, len(STYLES), TURNS))

    def reset(self) -> None:
        self.previous, self.beliefs = None, np.zeros((0, len(STYLES), TURNS))

    def __call__(self, obs: Observation) -> np.ndarray:
        beliefs = np.repeat(self.prior[None], len(obs.matrix), axis=0)
        previous = self.previous
        if previous is not None and obs.step == previous.step + 1 and obs.task == previous.task:
            for i, j, loglik in self._evidence(previous, obs):
                posterior = self.beliefs[i] * np.exp(loglik - loglik.max())
                beliefs[j] = posterior / posterior.sum()
        self.previous, self.beliefs = obs, beliefs
        return beliefs

    def _evidence(self, previous: Observation, obs: Observation) -> list[tuple[int, int, np.ndarray]]:
        """``(i, j, loglik)``: the car of row ``i`` of ``previous`` is that of row ``j`` of ``obs``, and ``loglik``
        (styles, turns) is how likely each hypothesis makes where it got to."""
        rows = [i for i in range(1, len(previous.matrix)) if previous.matrix[i, _F["presence"]] > 0.5]
        now = [j for j in range(1, len(obs.matrix)) if obs.matrix[j, _F["presence"]] > 0.5]
        if not rows or not now:
            return []
        played = np.full((len(HYPOTHESES), len(rows), 3), np.nan)  # x, y, speed of each row's car
        action = CRUISE if obs.executed is None else int(obs.executed)
        for h, (style, turn) in enumerate(HYPOTHESES):
            belief = np.zeros((len(previous.matrix), len(STYLES), TURNS))
            belief[:, style, turn] = 1.0
            sim = self.simulate(previous, belief)
            cars = sim.env.unwrapped.road.vehicles[1:1 + len(rows)]
            sim.step(action)
            road = sim.env.unwrapped.road.vehicles
            for r, car in enumerate(cars):
                if car in road:
                    played[h, r] = (*car.position, car.speed)
        seen = obs.matrix[now][:, [_F["x"], _F["y"]]].astype(float)
        speeds = np.hypot(obs.matrix[now, _F["vx"]], obs.matrix[now, _F["vy"]])
        pairs = []
        for r in range(len(rows)):
            if np.isnan(played[:, r, 0]).all():
                continue
            centre = np.nanmean(played[:, r, :2], axis=0)
            distance = np.linalg.norm(seen - centre, axis=1)
            pairs += [(float(distance[n]), r, n) for n in range(len(now)) if distance[n] < self.match]
        evidence, taken_r, taken_n = [], set(), set()
        for _, r, n in sorted(pairs):
            if r in taken_r or n in taken_n:
                continue
            taken_r.add(r)
            taken_n.add(n)
            dp = np.linalg.norm(played[:, r, :2] - seen[n], axis=1) / self.position_noise
            dv = (played[:, r, 2] - speeds[n]) / self.speed_noise
            squared = np.nan_to_num(dp ** 2 + dv ** 2, nan=self.cap)
            loglik = -0.5 * np.minimum(squared, self.cap)
            evidence.append((rows[r], now[n], loglik.reshape(len(STYLES), TURNS)))
        return evidence


__all__ = ["HYPOTHESES", "Intentions", "TURNS", "prior"]


def believer(config: ScenarioConfig, **settings: Any) -> Intentions:
    """An ``Intentions`` on ``config``'s maps: each hypothesis is the previous scene rebuilt with every car's style
    and turn set (``imagine_variant``), played on at the scenario's own frequency; ``settings`` as ``Intentions``
    takes them (``speed_noise``, ``position_noise``, ...)."""
    def simulate(scene: Observation, beliefs: np.ndarray) -> Any:
        return imagine_variant(scene, [scene.seed, scene.step, 1 << 21], template(scene.task, config), config,
                               beliefs=beliefs)

    return Intentions(simulate, style_weights=config.style_weights, **settings)
