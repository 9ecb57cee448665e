"""``Intentions``: a belief over each car's style and turn, from how it moved between observations."""

from __future__ import annotations

import numpy as np
import pytest

from mtd_ros.core.scenario import FEATURES, STYLES, ScenarioConfig
from mtd_ros.core.tasks import CRUISE
from mtd_ros.planning.imagine import empty_template, imagine
from mtd_ros.planning.intentions import TURNS, Intentions, prior
from mtd_ros.planning.sampled import TEACHER, believer
from mtd_ros.policies import PolicyError, make_policy
from mtd_ros.policies.rule import MapRulePolicy
from mtd_ros.sim.simulation import Simulation
from mtd_ros.wire.messages import Observation

CONFIG = ScenarioConfig()
TEMPLATE = empty_template("left", CONFIG)
NETWORK = TEMPLATE.road.network


def row(lane: tuple[str, str, int], s: float, speed: float) -> list[float]:
    lane_ = NETWORK.get_lane(lane)
    (x, y), heading = lane_.position(s, 0.0), lane_.heading_at(s)
    return [1.0, x, y, speed * np.cos(heading), speed * np.sin(heading), heading]


def scene(cars: list[list[float]], step: int = 0) -> Observation:
    matrix = np.zeros((10, len(FEATURES)))
    matrix[:1 + len(cars)] = [row(("o0", "ir0", 0), 60.0, 6.0), *cars]
    return Observation(0, step, "left", 0, FEATURES, matrix, stamp=float(step))


def certain(obs: Observation, style: int, turn: int) -> np.ndarray:
    beliefs = np.zeros((len(obs.matrix), len(STYLES), TURNS))
    beliefs[:, style, turn] = 1.0
    return beliefs


def others(sim: Simulation) -> list:
    env = sim.env.unwrapped
    return [v for v in env.road.vehicles if v is not env.vehicle]


def test_the_prior_is_the_envs_style_weights_and_every_turn_alike():
    p = prior((0.3, 0.4, 0.3))
    assert p.shape == (len(STYLES), TURNS) and np.isclose(p.sum(), 1.0)
    assert np.allclose(p.sum(axis=1), [0.3, 0.4, 0.3]) and np.allclose(p.sum(axis=0), 1 / 3)


def test_a_certain_belief_sets_each_cars_style_and_on_its_approach_its_turn():
    obs = scene([row(("o1", "ir1", 0), 30.0, 7.0), row(("o3", "ir3", 0), 50.0, 8.0), row(("ir2", "il0", 0), 3.0, 6.0)])
    for style in range(len(STYLES)):
        for turn in range(TURNS):
            cars = others(imagine(obs, [1, 2], TEMPLATE, CONFIG, beliefs=certain(obs, style, turn)))
            assert [v.style for v in cars] == [list(STYLES)[style]] * 3
            assert cars[0].route[-1][1] == f"o{(1 + 1 + turn) % 4}" and cars[1].route[-1][1] == f"o{(3 + 1 + turn) % 4}"
            assert cars[2].route[-1][1] == "o0"  # in the junction: its lane says where it goes


def drive(style: int, steps: int = 4) -> list[Observation]:
    """The observations of a scene whose one other car, accelerating on its approach, drives ``style``."""
    obs = scene([row(("o1", "ir1", 0), 10.0, 5.0)])
    sim = imagine(obs, [3], TEMPLATE, CONFIG, beliefs=certain(obs, style, 1))
    observed = [obs]
    for _ in range(steps):
        observed.append(sim.step(CRUISE))
    return observed


@pytest.mark.parametrize("style", range(len(STYLES)))
def test_a_car_that_drives_one_style_is_believed_to_drive_it(style):
    intentions = believer(CONFIG)
    beliefs = [intentions(obs) for obs in drive(style)]
    assert np.allclose(beliefs[0][1], prior(CONFIG.style_weights))  # first seen: nothing to go on
    styles = beliefs[-1][1].sum(axis=1)
    assert int(np.argmax(styles)) == style and styles[style] > 0.9, styles


def test_a_reset_or_a_gap_in_the_steps_starts_each_car_from_the_prior_again():
    observed = drive(0)
    intentions = believer(CONFIG)
    for obs in observed[:3]:
        intentions(obs)
    assert not np.allclose(intentions.beliefs[1], prior(CONFIG.style_weights))
    intentions.reset()
    assert np.allclose(intentions(observed[3])[1], prior(CONFIG.style_weights))
    assert np.allclose(intentions(observed[1])[1], prior(CONFIG.style_weights))  # not the next step


def test_on_a_real_episode_the_beliefs_find_the_real_cars_styles():
    sim = Simulation(CONFIG)
    obs = sim.start(0, "left", 701)
    rule = MapRulePolicy(**TEACHER, scenario=CONFIG)
    rule.reset("left", 701)
    intentions = believer(CONFIG)
    given, seen = [], {}
    while not obs.done and obs.step < 15:
        beliefs = intentions(obs)
        now = {}
        for r in range(1, len(obs.matrix)):
            if obs.matrix[r, 0] < 0.5:
                continue
            car = min(sim.env.road.vehicles[1:], key=lambda v: float(np.linalg.norm(v.position - obs.matrix[r, 1:3])))
            now[id(car)] = seen.get(id(car), 0) + 1
            if now[id(car)] >= 4:
                given.append(beliefs[r].sum(axis=1)[list(STYLES).index(car.style)])
        seen = now
        obs = sim.step(rule.act(obs))
    assert len(given) >= 20 and np.mean(given) > 0.8, (len(given), np.mean(given))


def test_intentions_and_imagined_check_their_settings():
    with pytest.raises(ValueError, match="speed_noise"):
        Intentions(lambda obs, beliefs: None, speed_noise=0.0)
    with pytest.raises(PolicyError, match="replaces styles"):
        make_policy("imagined", intentions=True, styles=True)
    policy = make_policy("imagined", intentions=True)
    obs = scene([row(("o1", "ir1", 0), 30.0, 7.0)])
    policy.reset("left", 0)
    policy.act(obs)
    assert policy.check.beliefs is not None and policy.check.beliefs.shape == (10, len(STYLES), TURNS)


def test_futures_drawn_from_the_beliefs_count_the_same_in_processes():
    from mtd_ros.planning.sampled import IMAGINED, FuturePool, imagined_check

    sim, rule = Simulation(CONFIG), MapRulePolicy(**TEACHER, scenario=CONFIG)
    obs = sim.start(0, "left", 604)
    rule.reset("left", 604)
    check = imagined_check(CONFIG, intentions=True)
    check.reset("left", 604)
    for _ in range(5):
        check(obs, int(rule.act(obs)))
        obs = sim.step(rule.act(obs))
    check(obs, CRUISE)
    seeds = check.seeds(obs)
    alone = [check._crashes(check.build(obs, seeds), action) for action in (0, 1, 2)]
    beliefs, check.beliefs = check.beliefs, None
    assert [check._crashes(check.build(obs, seeds), action) for action in (0, 1, 2)] != alone  # they matter here
    check.beliefs = beliefs
    settings = {k: v for k, v in IMAGINED.items() if k not in ("memory", "workers", "intentions")}
    pool = FuturePool(2, CONFIG, settings)
    try:
        pool.start("left")
        assert [pool.crashes(obs, seeds, action, beliefs=check.beliefs) for action in (0, 1, 2)] == alone
    finally:
        pool.pool.shutdown()
