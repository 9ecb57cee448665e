"""``sampled``: the map rule checked on copies of the simulator whose hidden parts are drawn again."""

from __future__ import annotations

import numpy as np
import pytest
from sim_helpers import others, started

from mtd_ros.core.scenario import ScenarioConfig
from mtd_ros.planning.sampled import TEACHER, redraw_hidden
from mtd_ros.policies import PolicyError, make_policy
from mtd_ros.policies.rule import MapRulePolicy
from mtd_ros.sim.simulation import Simulation


def test_a_redrawn_future_keeps_what_the_ego_sees_and_draws_the_rest_again():
    sim = started("left", 600)
    seen = [(v.position.copy(), v.speed, v.heading, v.lane_index) for v in others(sim)]
    routes = [list(v.route or []) for v in others(sim)]
    styles = [(v.style, v.target_speed) for v in others(sim)]
    futures = [redraw_hidden(sim.branch(), [600, 3, m]) for m in range(4)]
    for future in futures:
        for (position, speed, heading, lane), v in zip(seen, others(future)):
            assert np.array_equal(position, v.position) and speed == v.speed and heading == v.heading
            assert lane == v.lane_index
    # the live episode is untouched
    assert [list(v.route or []) for v in others(sim)] == routes
    assert [(v.style, v.target_speed) for v in others(sim)] == styles
    redrawn = [[(tuple(v.route[-1][:2]) if v.route else None, v.style, v.target_speed) for v in others(f)]
               for f in futures]
    assert any(r != redrawn[0] for r in redrawn[1:])  # the futures differ from each other
    # the same seed draws the same future
    again = redraw_hidden(sim.branch(), [600, 3, 0])
    assert [(v.style, v.target_speed, list(v.route or [])) for v in others(again)] == \
        [(v.style, v.target_speed, list(v.route or [])) for v in others(futures[0])]





def test_only_cars_that_have_not_chosen_their_turn_get_a_new_destination():
    sim = started("straight", 601, steps=6)
    future = redraw_hidden(sim.branch(), [601, 6, 0])
    for before, after in zip(others(sim), others(future)):
        open_turn = before.lane_index[0].startswith("o") and before.target_lane_index[:2] == before.lane_index[:2]
        if not open_turn:
            assert list(after.route or []) == list(before.route or [])


def test_it_reads_the_simulator_so_it_is_not_deployable_and_checks_its_parameters():
    with pytest.raises(PolicyError, match="not deployable"):
        make_policy("sampled")
    with pytest.raises(PolicyError, match="futures >= 1"):
        make_policy("sampled", simulator=Simulation(), futures=0)
    with pytest.raises(PolicyError, match="frequency >= 1"):
        make_policy("sampled", simulator=Simulation(), frequency=0)
    with pytest.raises(PolicyError, match="multiple of the scenario's policy_frequency"):
        make_policy("sampled", simulator=Simulation(), frequency=5, scenario=ScenarioConfig(policy_frequency=3))


def test_it_drives_the_rule_except_where_a_sampled_future_overrules_it():
    sim = Simulation()
    policy = make_policy("sampled", simulator=sim)
    rule = MapRulePolicy(**TEACHER)
    obs = sim.start(0, "right", 604)
    policy.reset("right", 604)
    rule.reset("right", 604)
    differ = 0
    while not obs.done:
        action, proposal = int(policy.act(obs)), int(rule.act(obs))
        differ += action != proposal
        obs = sim.step(action)
    assert policy.checked > 0  # it reached the commitment and checked it
    assert differ == policy.overruled


def test_an_imagined_scene_is_what_the_ego_sees_and_draws_the_rest_from_its_seed():
    from mtd_ros.planning.imagine import empty_template, imagine
    from mtd_ros.sim.env import ego_route

    sim = started("left", 600, steps=4)
    obs = sim._observation(sim.env.observation_type.observe(), 0.0)
    template = empty_template("left", sim.config)
    scenes = [imagine(obs, [600, 4, m], template, sim.config) for m in range(4)]
    for scene in scenes:
        assert np.allclose(scene.env.observation_type.observe(), obs.matrix, atol=1e-5)
        ego = scene.env.vehicle
        assert ego.lane_index in ego_route("left").lanes and ego.route[-1][1] == "o1"
        assert scene.step_index == obs.step and scene.env.time == obs.stamp
    assert template.road.vehicles == []  # the template stays empty

    def hidden(scene):
        return [(v.style, v.target_speed, tuple(v.route[-1][:2])) for v in others(scene)]

    assert any(hidden(s) != hidden(scenes[0]) for s in scenes[1:])
    assert hidden(imagine(obs, [600, 4, 0], template, sim.config)) == hidden(scenes[0])
    for car in others(scenes[0]):  # a car past its approach lane keeps the exit its lane leads to
        start, end = car.lane_index[:2]
        if not start.startswith("o"):
            assert car.route[-1][1] == ("o" + end[2:] if end.startswith("il") else end)




def test_imagined_is_deployable_checks_its_parameters_and_refuses_a_matrix_without_an_ego():
    from mtd_ros.planning.imagine import empty_template, imagine
    from mtd_ros.policies import needs_simulator

    assert not needs_simulator("imagined")
    with pytest.raises(PolicyError, match="imagined: futures >= 1"):
        make_policy("imagined", futures=0)
    with pytest.raises(PolicyError, match="multiple of the scenario's policy_frequency"):
        make_policy("imagined", frequency=5, scenario=ScenarioConfig(policy_frequency=3))
    sim = started("right", 602, steps=1)
    obs = sim._observation(np.zeros_like(sim.env.observation_type.observe()), 0.0)
    with pytest.raises(ValueError, match="first row is the ego"):
        imagine(obs, 0, empty_template("right", sim.config), sim.config)


@pytest.mark.slow
def test_imagined_drives_the_rule_except_where_an_imagined_future_overrules_it():
    sim = Simulation()
    policy = make_policy("imagined")
    rule = MapRulePolicy(**TEACHER)
    obs = sim.start(0, "left", 604)
    policy.reset("left", 604)
    rule.reset("left", 604)
    differ = 0
    actions = []
    while not obs.done:
        action, proposal = int(policy.act(obs)), int(rule.act(obs))
        differ += action != proposal
        actions.append(action)
        obs = sim.step(action)
    assert policy.checked > 0
    assert differ == policy.overruled > 0
    # the futures come from the episode's seed: a rerun decides the same, also with them played in 2 processes
    again = make_policy("imagined", workers=2)
    sim2 = Simulation()
    obs = sim2.start(0, "left", 604)
    again.reset("left", 604)
    assert [again.act(o) for o in _replay(sim2, obs, actions)] == actions
    assert again.check.pool.pool is not None  # its processes played them


def _replay(sim: Simulation, obs, actions: list[int]):
    for action in actions:
        yield obs
        obs = sim.step(action)


def test_the_ego_stands_in_the_junction_only_past_its_line_before_its_exit_and_slow():
    from mtd_ros.core.scenario import FEATURES
    from mtd_ros.sim.env import ego_route

    route = ego_route("left")
    rule = MapRulePolicy(**TEACHER)

    def at(s: float, speed: float) -> np.ndarray:
        m = np.zeros((10, len(FEATURES)))
        i = int(np.argmin(abs(route.s - s)))
        m[0, :] = [1, *route.xy[i], speed * np.cos(route.heading[i]), speed * np.sin(route.heading[i]),
                   route.heading[i]]
        return m

    inside = (route.stop_line + route.starts[2]) / 2
    assert rule.stands_in_junction(at(inside, 0.2), "left")
    assert not rule.stands_in_junction(at(inside, 3.0), "left")
    assert not rule.stands_in_junction(at(route.stop_line - 3, 0.0), "left")
    past = at(route.starts[2] + 3, 0.0)
    assert not rule.stands_in_junction(past, "left") and rule.on_exit(past, "left")


def test_accept_is_a_count_of_futures_and_workers_a_count_of_processes():
    with pytest.raises(PolicyError, match="accept is how many of the 3 futures"):
        make_policy("imagined", futures=3, accept=3)
    with pytest.raises(PolicyError, match="workers is how many processes"):
        make_policy("imagined", workers=0)
    assert make_policy("imagined", futures=6, accept=1).check.accept == 1



def test_a_late_answer_goes_unchecked():
    sim, policy, rule = Simulation(), make_policy("imagined"), MapRulePolicy(**TEACHER)
    obs = sim.start(0, "left", 604)
    policy.reset("left", 604)
    rule.reset("left", 604)
    policy.late = True  # what a realtime decision node sets when the observation waited a period
    while not obs.done:
        action = int(policy.act(obs))
        assert action == int(rule.act(obs))
        obs = sim.step(action)
    assert policy.checked == 0 and policy.check.late


def counted(counts: dict[tuple[int, bool], int], **settings):
    """A check at every step whose 6 futures crash as ``counts`` says, per (first action, held throughout)."""
    from mtd_ros.planning.sampled import FuturesCheck

    class Check(FuturesCheck):
        def _matters(self, obs, proposal):
            return True

        def build(self, scene, seeds):
            return []

        def _crashes(self, futures, action, stop_at=None, hold=False):
            return counts[action, hold]

    return Check(lambda obs, seed: None, lambda obs: False, futures=6, **settings)







def test_a_deadline_plays_only_the_alternatives_that_fit_before_it():
    import time

    from mtd_ros.core.tasks import CRUISE, SLOW_DOWN, SPEED_UP

    sim = Simulation()
    obs = sim.start(0, "left", 604)
    counts = {(SPEED_UP, False): 3, (CRUISE, False): 0, (SLOW_DOWN, False): 2, (SLOW_DOWN, True): 0}
    check = counted(counts)
    check.deadline = time.time() + 3600
    assert check(obs, SPEED_UP) == CRUISE and check.cut == 0  # time for every alternative: as without one
    check.deadline = time.time() - 1  # due already: none is played, and the answer is the simulator's fallback
    assert check(obs, SPEED_UP) == SLOW_DOWN and check.cut == 1
    assert check(obs, CRUISE) == CRUISE  # a proposal that passes is taken, deadline or not
    policy = make_policy("imagined")
    policy.deadline = 5.0
    assert policy.check.deadline == 5.0

