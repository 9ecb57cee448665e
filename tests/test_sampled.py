"""``sampled``: the map rule checked on copies of the simulator whose hidden parts are drawn again."""

from __future__ import annotations

import numpy as np
import pytest

from mtd_ros.core.scenario import ScenarioConfig
from mtd_ros.planning.sampled import TEACHER, observed_cars, redraw_hidden
from mtd_ros.policies import PolicyError, make_policy
from mtd_ros.policies.rule import MapRulePolicy
from mtd_ros.sim.simulation import Simulation


def started(task: str, seed: int, steps: int = 3) -> Simulation:
    sim = Simulation()
    obs = sim.start(0, task, seed)
    rule = MapRulePolicy(**TEACHER)
    rule.reset(task, seed)
    for _ in range(steps):
        obs = sim.step(rule.act(obs))
    return sim


def others(sim: Simulation) -> list:
    env = sim.env.unwrapped
    return [v for v in env.road.vehicles if v is not env.vehicle]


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


def test_sampled_observed_copies_hold_only_the_cars_the_ego_observes():
    sim = Simulation()
    policy = make_policy("sampled", simulator=sim, observed=True, frequency=5)
    obs = sim.start(0, "left", 560)
    policy.reset("left", 560)
    removed = 0
    while not obs.done:
        future = policy.check.make_future(obs, [560, obs.step, 0])
        removed += len(sim.env.road.vehicles) - len(future.env.road.vehicles)
        # what the ego observes is all it keeps: the copy observes as the live env does
        assert np.allclose(future.env.observation_type.observe(), obs.matrix, atol=1e-5)
        obs = sim.step(int(policy.act(obs)))
    assert removed > 0  # left 560 has cars the observation does not hold
    plain = make_policy("sampled", simulator=sim)
    assert not plain.observed


def test_sampled_remembered_copies_also_hold_the_cars_observed_earlier_where_they_are_now():
    sim = Simulation()
    policy = make_policy("sampled", simulator=sim, observed=True, remembered=True, frequency=5)
    obs = sim.start(0, "left", 560)
    policy.reset("left", 560)
    sighted: set[int] = set()
    more = 0
    while not obs.done:
        seen = {id(v) for v in observed_cars(sim.env.road.vehicles, obs.matrix)}
        sighted |= seen
        future = policy.check.make_future(obs, [560, obs.step, 0])
        kept = {(round(v.position[0], 6), round(v.position[1], 6)) for v in future.env.road.vehicles}
        expected = {(round(v.position[0], 6), round(v.position[1], 6)) for v in sim.env.road.vehicles
                    if v is sim.env.vehicle or id(v) in sighted}
        assert kept == expected
        more += len(expected) - len(seen) - 1
        obs = sim.step(int(policy.act(obs)))
    assert more > 0  # some cars left the observation and were kept
    with pytest.raises(PolicyError, match="needs observed=true"):
        make_policy("sampled", simulator=sim, remembered=True)


def test_sampled_without_redraw_plays_the_real_future_and_redraws_turns_or_styles_alone():
    sim = started("left", 560, steps=4)

    def future(redraw):
        return others(make_policy("sampled", simulator=sim, redraw=redraw).check.make_future(None, [560, 4, 0]))

    def styles(cars):
        return [(v.style, v.target_speed) for v in cars]

    def routes(cars):
        return [list(v.route or []) for v in cars]

    real = others(sim)
    assert [tuple(v.position) for v in future(False)] == [tuple(v.position) for v in real]
    assert styles(future(False)) == styles(real) and routes(future(False)) == routes(real)
    assert styles(future("turns")) == styles(real) and routes(future("turns")) != routes(real)
    assert routes(future("styles")) == routes(real) and styles(future("styles")) != styles(real)
    with pytest.raises(PolicyError, match="redraw is what the futures draw again"):
        make_policy("sampled", simulator=sim, redraw="intentions")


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
    # fit_styles: a car seen faster than a defensive driver's target (8.5 m/s) is never drawn as one
    fitted = [imagine(obs, [600, 4, m], template, sim.config, fit_styles=True) for m in range(20)]
    fast = [v for scene in fitted for v in others(scene) if v.speed > 8.6]
    assert fast and all(v.style != "defensive" for v in fast)
    plain = [v for scene in (imagine(obs, [600, 4, m], template, sim.config) for m in range(20))
             for v in others(scene) if v.speed > 8.6]
    assert any(v.style == "defensive" for v in plain)


def test_stratified_turns_play_each_turn_of_each_approaching_car_equally_often():
    from collections import Counter

    from mtd_ros.planning.imagine import empty_template, imagine

    sim = started("left", 600, steps=4)
    obs = sim._observation(sim.env.observation_type.observe(), 0.0)
    template = empty_template("left", sim.config)
    scenes = [imagine(obs, [600, 4, m], template, sim.config, stratum=(m, [600, 4])) for m in range(6)]
    approaching = [i for i, v in enumerate(others(scenes[0])) if v.lane_index[0].startswith("o")]
    assert approaching
    for i in approaching:
        turns = Counter(tuple(others(scene)[i].route[-1][:2]) for scene in scenes)
        assert len(turns) == 3 and set(turns.values()) == {2}
    for scene in scenes:  # only the turns are stratified: the observation is the same
        assert np.allclose(scene.env.observation_type.observe(), obs.matrix, atol=1e-5)
    again = imagine(obs, [600, 4, 1], template, sim.config, stratum=(1, [600, 4]))
    assert [v.route for v in others(again)] == [v.route for v in others(scenes[1])]


def test_unseen_cars_are_drawn_only_where_a_full_observation_cannot_vouch_for_the_road():
    from mtd_ros.planning.imagine import SPAWN_GAP, empty_template, imagine

    sim = Simulation()
    obs = sim.start(0, "left", 700)
    template = empty_template("left", sim.config)
    full = added = 0
    while not obs.done and obs.step < 12:
        scenes = [imagine(obs, [700, obs.step, m], template, sim.config, unseen=0.05) for m in range(3)]
        plain = imagine(obs, [700, obs.step, 0], template, sim.config)
        is_full = bool(obs.matrix[:, 0].min() > 0.5)
        full += is_full
        for scene in scenes:
            # the drawn cars lie beyond what the ego observes: the scene still observes as the real one
            assert np.allclose(scene.env.observation_type.observe(), obs.matrix, atol=1e-5)
            extra = scene.env.road.vehicles[len(plain.env.road.vehicles):]
            added += len(extra)
            assert is_full or not extra  # an observation that is not full holds every car in range
            for car in extra:
                assert car.lane_index[0] in ("o1", "o2", "o3") and car.lane_index[1].startswith("ir")
                assert min(np.linalg.norm(v.position - car.position) for v in scene.env.road.vehicles
                           if v is not car) >= SPAWN_GAP
        # the observed cars and their draws are the plain scene's: the unseen ones are drawn after them
        assert [(v.style, tuple(v.route[-1][:2])) for v in others(scenes[0])][:len(others(plain))] == \
            [(v.style, tuple(v.route[-1][:2])) for v in others(plain)]
        obs = sim.step(1)
    assert full and added
    with pytest.raises(PolicyError, match="unseen is a density of cars per metre"):
        make_policy("imagined", unseen=1.0)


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
    assert make_policy("imagined", futures=6, accept=1, stall=True).check.accept == 1


def test_patience_holds_accept_back_until_its_second():
    with pytest.raises(PolicyError, match="patience is the episode time"):
        make_policy("imagined", patience=-1)

    def drive(**settings) -> list[int]:
        sim, policy = Simulation(), make_policy("imagined", futures=3, **settings)
        obs = sim.start(0, "left", 604)
        policy.reset("left", 604)
        actions = []
        while not obs.done:
            actions.append(int(policy.act(obs)))
            obs = sim.step(actions[-1])
        return actions

    strict = drive(accept=0)
    assert drive(accept=1, patience=1000) == strict
    assert drive(accept=2, patience=0) != strict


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


def test_wait_weighs_waiting_throughout_beside_each_action():
    from mtd_ros.core.tasks import CRUISE, SLOW_DOWN, SPEED_UP

    sim = Simulation()
    obs = sim.start(0, "left", 604)
    # every action crashes in 3 of 6 with the rule driving on after it; waiting throughout in none
    counts = {(SPEED_UP, False): 3, (CRUISE, False): 3, (SLOW_DOWN, False): 3, (SLOW_DOWN, True): 0}
    assert counted(counts)(obs, SPEED_UP) == SPEED_UP  # a tie keeps the proposal
    assert counted(counts, wait=True)(obs, SPEED_UP) == SLOW_DOWN
    # waiting is weighed only where the proposal fails, and it must beat the best count
    assert counted({**counts, (SPEED_UP, False): 0}, wait=True)(obs, SPEED_UP) == SPEED_UP
    assert counted({**counts, (CRUISE, False): 0}, wait=True)(obs, SPEED_UP) == CRUISE
    assert make_policy("imagined", wait=True).check.wait and not make_policy("imagined").check.wait


def test_patience_weighs_waiting_only_until_its_second():
    from dataclasses import replace

    from mtd_ros.core.tasks import SLOW_DOWN, SPEED_UP

    obs = Simulation().start(0, "left", 604)
    counts = {(SPEED_UP, False): 1, (1, False): 1, (SLOW_DOWN, False): 1, (SLOW_DOWN, True): 0}
    check = counted(counts, wait=True, accept=1, patience=10)
    assert check(replace(obs, stamp=9.0), SPEED_UP) == SLOW_DOWN  # holding out: the go must crash in none
    assert check(replace(obs, stamp=10.0), SPEED_UP) == SPEED_UP  # from then on accept applies
    check = counted(counts, wait=True, accept=0, patience=10)
    assert check(replace(obs, stamp=10.0), SPEED_UP) == SPEED_UP  # the go fails, but waiting is no longer weighed
    assert counted(counts, wait=True, accept=0)(replace(obs, stamp=30.0), SPEED_UP) == SLOW_DOWN  # 0: throughout


def test_wait_junction_weighs_waiting_only_once_the_ego_is_past_its_line():
    from mtd_ros.core.tasks import SLOW_DOWN, SPEED_UP

    sim = Simulation()
    obs = sim.start(0, "left", 604)
    counts = {(SPEED_UP, False): 3, (SPEED_UP, True): 3, (1, False): 3, (SLOW_DOWN, False): 3,
              (SLOW_DOWN, True): 0}
    check = counted(counts, wait="junction")
    assert check(obs, SPEED_UP) == SPEED_UP  # before its line waiting is not weighed
    while not check.rule.stands_in_junction(obs.matrix, "left", speed=float("inf")):
        obs = sim.step(SPEED_UP)
        assert not obs.done
    assert check(obs, SPEED_UP) == SLOW_DOWN
    with pytest.raises(PolicyError, match="wait is true"):
        make_policy("imagined", wait="sometimes")


def test_rush_weighs_speeding_up_throughout_beside_each_action():
    from mtd_ros.core.tasks import CRUISE, SLOW_DOWN, SPEED_UP

    sim = Simulation()
    obs = sim.start(0, "left", 604)
    # inside the junction every action crashes in 3 of 6, the rule driving on; speeding up throughout in 1
    counts = {(SPEED_UP, False): 3, (CRUISE, False): 3, (SLOW_DOWN, False): 3, (SPEED_UP, True): 1,
              (SLOW_DOWN, True): 0}
    assert counted(counts)(obs, CRUISE) == CRUISE
    assert counted(counts, rush=True)(obs, CRUISE) == SPEED_UP
    assert counted(counts, rush=True, wait=True)(obs, CRUISE) == SLOW_DOWN  # the fewest crashes still wins
    check = counted({**counts, (CRUISE, False): 4}, rush=True)
    assert check(obs, SPEED_UP) == SPEED_UP and check.overruled == 0  # the proposal's own action, held: no overrule
    assert make_policy("imagined", rush=True).check.rush and not make_policy("imagined").check.rush


def test_waiting_throughout_counts_the_same_in_processes():
    from mtd_ros.planning.sampled import IMAGINED, FuturePool, imagined_check

    sim, rule = Simulation(), MapRulePolicy(**TEACHER)
    obs = sim.start(0, "left", 604)
    rule.reset("left", 604)
    for _ in range(5):  # left 604 at its 6th decision: slowing once crashes in 2 of 6 futures
        obs = sim.step(rule.act(obs))
    for changed in ({}, {"stratify": True, "unseen": 0.05}):  # the scenes' settings reach the processes
        check = imagined_check(**changed)
        check.reset("left", 604)
        seeds = check.seeds(obs)
        alone = [check._crashes(check.build(obs, seeds), action, hold=hold) for action in (0, 2)
                 for hold in (False, True)]
        settings = {k: v for k, v in IMAGINED.items() if k not in ("memory", "workers")}
        pool = FuturePool(2, ScenarioConfig(), {**settings, **changed})
        try:
            pool.start("left")
            assert [pool.crashes(obs, seeds, action, hold=hold) for action in (0, 2) for hold in (False, True)] \
                == alone
        finally:
            pool.pool.shutdown()
        if not changed:
            assert alone[1] < alone[0]  # here slowing down throughout is safer than slowing once, the rule driving on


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


def test_margin_keeps_a_failed_proposal_unless_another_action_is_clearly_safer():
    from mtd_ros.core.tasks import CRUISE, SLOW_DOWN, SPEED_UP

    sim = Simulation()
    obs = sim.start(0, "left", 604)
    counts = {(SPEED_UP, False): 3, (CRUISE, False): 2, (SLOW_DOWN, False): 4, (SLOW_DOWN, True): 0}
    assert counted(counts)(obs, SPEED_UP) == CRUISE  # one fewer crash is enough without a margin
    assert counted(counts, margin=1)(obs, SPEED_UP) == SPEED_UP
    assert counted({**counts, (CRUISE, False): 1}, margin=1)(obs, SPEED_UP) == CRUISE
    with pytest.raises(PolicyError, match="margin: another action replaces a failed proposal"):
        make_policy("imagined", margin=6)
