"""``imagine`` with the ways of drawing the hidden parts that were tried on ``imagined``'s scenes and not shipped
(docs/research/imagined_variants.md): styles that fit each car's seen speed, cars where a full observation cannot
vouch for the road (``mtd_ros.research.unseen``), turns stratified over a step's futures
(``mtd_ros.research.stratify``) and styles and turns drawn from beliefs (``mtd_ros.research.intentions``)."""

from __future__ import annotations

from typing import Any

import numpy as np

from mtd_ros.core.scenario import FEATURES, STYLES, ScenarioConfig
from mtd_ros.planning.imagine import draw_turn, imagine
from mtd_ros.research.stratify import stratified_turns
from mtd_ros.research.unseen import add_unseen
from mtd_ros.sim.simulation import Simulation
from mtd_ros.wire.messages import Observation

STYLE_SLACK = 0.1
"""[m/s] a car seen this much faster than a style's target speed is not of that style (``fit_styles``)"""

_PRESENCE = FEATURES.index("presence")


def imagine_variant(obs: Observation, seed: Any, template: Any, config: ScenarioConfig, fit_styles: bool = False,
                    unseen: float = 0.0, stratum: tuple[int, Any] | None = None,
                    beliefs: np.ndarray | None = None) -> Simulation:
    """``imagine``'s scene, its hidden parts drawn in the ways tried. ``fit_styles``: each car's style is drawn among
    those whose target speed its seen speed does not exceed (``HumanVehicle.randomize_behavior``). ``unseen``
    [cars/m]: where the observation is full, cars drawn at that density where it cannot vouch for the road
    (``add_unseen``); 0: none. ``stratum``, ``(index, shared)``: the turns are stratified over the step's futures
    instead of drawn independently (``stratified_turns``): ``index`` is this future's among them, ``shared`` a seed
    they all share. ``beliefs`` (rows, styles, turns): each row's car takes its style, and on its approach lane its
    turn, drawn from its row (``draw_believed``) instead of the prior; rows past its end (a tracker's cars) draw as
    without it. With none of them set, ``imagine``'s own scene."""
    turns = None if stratum is None else stratified_turns(*stratum)

    def draw(car: Any, row: int, approaching: bool, rng: np.random.Generator) -> None:
        if beliefs is not None and row < len(beliefs):
            draw_believed(car, beliefs[row], rng, approaching)
            return
        if approaching:
            if turns is None:
                draw_turn(car, rng)
            else:
                car.plan_route_to("o" + str(next(turns)[int(car.lane_index[0][1:])]))
        car.randomize_behavior(car.speed - STYLE_SLACK if fit_styles else None)

    def extend(obs: Observation, env: Any, rng: np.random.Generator) -> None:
        if obs.matrix[:config.vehicles_count, _PRESENCE].min() > 0.5:
            road = env.road
            add_unseen(road, road.vehicles[0], road.vehicles[1:config.vehicles_count], unseen, rng)

    return imagine(obs, seed, template, config, draw, extend if unseen > 0 else None)


def draw_believed(car: Any, belief: np.ndarray, rng: np.random.Generator, approaching: bool) -> None:
    """``car``'s style, and where it is ``approaching`` (on its approach lane ``o{k} -> ir{k}``) its turn, drawn from
    ``belief`` (styles x turns, the turn ``t`` leading to arm ``k + 1 + t``): else its style from the styles'
    marginal."""
    p = np.asarray(belief, dtype=float)
    if approaching:
        style, turn = divmod(int(rng.choice(p.size, p=p.ravel() / p.sum())), p.shape[1])
        car.plan_route_to("o" + str((int(car.lane_index[0][1:]) + 1 + turn) % 4))
    else:
        marginal = p.sum(axis=1)
        style = int(rng.choice(len(marginal), p=marginal / marginal.sum()))
    car.set_style(list(STYLES)[style])
