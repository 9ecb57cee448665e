"""The planning and rule experiments of mtd_ros.research (tried, not shipped: docs/research/): each builds, plugs in
through the registry, and does what its log says it did. Moved here from tests/test_sampled.py, test_memory.py,
test_intentions.py, test_rule.py and test_gpt.py, their assertions kept."""

from __future__ import annotations

import numpy as np
import pytest
from sim_helpers import others, started

from mtd_ros.core.scenario import FEATURES, STYLES, ScenarioConfig
from mtd_ros.core.tasks import CRUISE
from mtd_ros.planning.imagine import empty_template
from mtd_ros.planning.sampled import TEACHER
from mtd_ros.policies import PolicyError, make_policy
from mtd_ros.policies.rule import MapRulePolicy
from mtd_ros.research.imagined_scene import imagine_variant
from mtd_ros.research.imagined_variants import VARIANTS, VariantCheck, variant_check
from mtd_ros.research.intentions import TURNS, Intentions, believer, prior
from mtd_ros.research.memory import Memory, tracker
from mtd_ros.research.sampled_switches import observed_cars
from mtd_ros.sim.simulation import Simulation
from mtd_ros.wire.messages import Observation

pytestmark = pytest.mark.research

CONFIG = ScenarioConfig()
NETWORK = empty_template("left", CONFIG).road.network

RESEARCH_POLICIES = {"rule_map_commit": {}, "sampled_switches": {"simulator": True}, "imagined_variants": {}}
"""every policy mtd_ros.research registers for planning and the rule"""


def test_every_research_policy_builds_from_its_entry_point():
    from importlib.metadata import entry_points

    from mtd_ros.policies import known_policies

    points = {ep.name: ep.value for ep in entry_points(group="mtd_ros.policies")}
    for name, needs in RESEARCH_POLICIES.items():
        assert name in known_policies() and points[name].startswith("mtd_ros.research.")
        policy = make_policy(name, simulator=Simulation()) if needs else make_policy(name)
        assert policy.name == name
        policy.reset("left", 0)


# ---- the rule's check at the commitment (mtd_ros.research.commit_check) ----

def test_a_commit_check_refuses_the_commitment_that_a_longer_look_shows_unsafe():
    """Straight, tuning seed 551: at step 5 rule_map commits (it could not stop after speeding up) on a gap its 4 s
    horizon shows free, and is hit three steps later; looking 7 s ahead with a 1 s gap it slows down instead."""
    from mtd_ros.core.tasks import SLOW_DOWN, SPEED_UP

    sim = Simulation()
    obs = sim.start(0, "straight", 551)
    base, strict = make_policy("rule_map"), make_policy("rule_map_commit", commit_horizon=7.0, commit_pet=1.0)
    unset = make_policy("rule_map_commit")
    assert unset.commit_horizon == unset.horizon == 4.0 and unset.commit_pet == 0.0  # no check by default
    base.reset("straight", 551), strict.reset("straight", 551)
    actions = []
    while not obs.done:
        actions.append((base.act(obs), strict.act(obs)))
        obs = sim.step(actions[-1][0])
    assert obs.outcome == "crashed"
    assert actions[5] == (SPEED_UP, SLOW_DOWN)
    assert all(a == b for a, b in actions[:5])  # the same decisions until the commitment



# ---- sampled's measurement switches (mtd_ros.research.sampled_switches) ----



def test_sampled_observed_copies_hold_only_the_cars_the_ego_observes():
    sim = Simulation()
    policy = make_policy("sampled_switches", simulator=sim, observed=True, frequency=5)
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
    plain = make_policy("sampled_switches", simulator=sim)
    assert not plain.observed


def test_sampled_remembered_copies_also_hold_the_cars_observed_earlier_where_they_are_now():
    sim = Simulation()
    policy = make_policy("sampled_switches", simulator=sim, observed=True, remembered=True, frequency=5)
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
        make_policy("sampled_switches", simulator=sim, remembered=True)


def test_sampled_without_redraw_plays_the_real_future_and_redraws_turns_or_styles_alone():
    sim = started("left", 560, steps=4)

    def future(redraw):
        return others(make_policy("sampled_switches", simulator=sim, redraw=redraw).check.make_future(None, [560, 4, 0]))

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
        make_policy("sampled_switches", simulator=sim, redraw="intentions")


def test_a_second_draw_plays_other_futures_of_the_same_states():
    sim = started("left", 600)
    first = make_policy("sampled_switches", simulator=sim)
    second = make_policy("sampled_switches", simulator=sim, draw=1)
    obs = sim._observation(sim.env.observation_type.observe(), 0.0)
    assert first.check.seeds(obs) == make_policy("sampled", simulator=sim).check.seeds(obs)
    assert second.check.seeds(obs) == [[*seed, 1] for seed in first.check.seeds(obs)]


# ---- imagined's scenes drawn in other ways (mtd_ros.research.imagined_scene, stratify, unseen) ----

def test_fitted_styles_never_draw_a_car_seen_faster_than_the_style_drives():
    from mtd_ros.planning.imagine import empty_template, imagine

    sim = started("left", 600, steps=4)
    obs = sim._observation(sim.env.observation_type.observe(), 0.0)
    template = empty_template("left", sim.config)
    # a car seen faster than a defensive driver's target (8.5 m/s) is never drawn as one
    fitted = [imagine_variant(obs, [600, 4, m], template, sim.config, fit_styles=True) for m in range(20)]
    fast = [v for scene in fitted for v in others(scene) if v.speed > 8.6]
    assert fast and all(v.style != "defensive" for v in fast)
    plain = [v for scene in (imagine(obs, [600, 4, m], template, sim.config) for m in range(20))
             for v in others(scene) if v.speed > 8.6]
    assert any(v.style == "defensive" for v in plain)
    unset = [imagine_variant(obs, [600, 4, m], template, sim.config) for m in range(3)]
    assert [[(v.style, v.route) for v in others(s)] for s in unset] == \
        [[(v.style, v.route) for v in others(imagine(obs, [600, 4, m], template, sim.config))] for m in range(3)]


def test_stratified_turns_play_each_turn_of_each_approaching_car_equally_often():
    from collections import Counter

    from mtd_ros.planning.imagine import empty_template

    sim = started("left", 600, steps=4)
    obs = sim._observation(sim.env.observation_type.observe(), 0.0)
    template = empty_template("left", sim.config)
    scenes = [imagine_variant(obs, [600, 4, m], template, sim.config, stratum=(m, [600, 4])) for m in range(6)]
    approaching = [i for i, v in enumerate(others(scenes[0])) if v.lane_index[0].startswith("o")]
    assert approaching
    for i in approaching:
        turns = Counter(tuple(others(scene)[i].route[-1][:2]) for scene in scenes)
        assert len(turns) == 3 and set(turns.values()) == {2}
    for scene in scenes:  # only the turns are stratified: the observation is the same
        assert np.allclose(scene.env.observation_type.observe(), obs.matrix, atol=1e-5)
    again = imagine_variant(obs, [600, 4, 1], template, sim.config, stratum=(1, [600, 4]))
    assert [v.route for v in others(again)] == [v.route for v in others(scenes[1])]


def test_unseen_cars_are_drawn_only_where_a_full_observation_cannot_vouch_for_the_road():
    from mtd_ros.planning.imagine import empty_template, imagine
    from mtd_ros.research.unseen import SPAWN_GAP

    sim = Simulation()
    obs = sim.start(0, "left", 700)
    template = empty_template("left", sim.config)
    full = added = 0
    while not obs.done and obs.step < 12:
        scenes = [imagine_variant(obs, [700, obs.step, m], template, sim.config, unseen=0.05) for m in range(3)]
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
        make_policy("imagined_variants", unseen=1.0)


# ---- the variants of imagined's check (mtd_ros.research.imagined_variants) ----

def test_stall_counts_a_future_whose_ego_stands_in_the_junction_as_failed():
    assert make_policy("imagined_variants", futures=6, accept=1, stall=True).check.stall
    assert not make_policy("imagined_variants").check.stall


@pytest.mark.slow
def test_patience_holds_accept_back_until_its_second():
    with pytest.raises(PolicyError, match="patience is the episode time"):
        make_policy("imagined_variants", patience=-1)

    def drive(**settings) -> list[int]:
        sim, policy = Simulation(), make_policy("imagined_variants", futures=3, **settings)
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


def counted(counts: dict[tuple[int, bool], int], **settings):
    """A check at every step whose 6 futures crash as ``counts`` says, per (first action, held throughout)."""
    class Check(VariantCheck):
        def _matters(self, obs, proposal):
            return True

        def build(self, scene, seeds):
            return []

        def _crashes(self, futures, action, stop_at=None, hold=False):
            return counts[action, hold]

    return Check(ScenarioConfig(), futures=6, **settings)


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
    assert make_policy("imagined_variants", wait=True).check.wait and not make_policy("imagined_variants").check.wait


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
        make_policy("imagined_variants", wait="sometimes")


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
    assert make_policy("imagined_variants", rush=True).check.rush and not make_policy("imagined_variants").check.rush


@pytest.mark.slow
def test_waiting_throughout_counts_the_same_in_processes():
    from mtd_ros.planning.sampled import IMAGINED, FuturePool

    sim, rule = Simulation(), MapRulePolicy(**TEACHER)
    obs = sim.start(0, "left", 604)
    rule.reset("left", 604)
    for _ in range(5):  # left 604 at its 6th decision: slowing once crashes in 2 of 6 futures
        obs = sim.step(rule.act(obs))
    for changed in ({}, {"stratify": True, "unseen": 0.05}):  # the scenes' settings reach the processes
        check = variant_check(**changed)
        check.reset("left", 604)
        seeds = check.seeds(obs)
        alone = [check._crashes(check.build(obs, seeds), action, hold=hold) for action in (0, 2)
                 for hold in (False, True)]
        settings = {k: v for k, v in {**IMAGINED, **VARIANTS}.items() if k not in ("memory", "workers")}
        pool = FuturePool(2, ScenarioConfig(), {**settings, **changed}, factory=variant_check)
        try:
            pool.start("left")
            assert [pool.crashes(obs, seeds, action, hold=hold) for action in (0, 2) for hold in (False, True)] \
                == alone
        finally:
            pool.pool.shutdown()
        if not changed:
            assert alone[1] < alone[0]  # here slowing down throughout is safer than slowing once, the rule driving on


def test_margin_keeps_a_failed_proposal_unless_another_action_is_clearly_safer():
    from mtd_ros.core.tasks import CRUISE, SLOW_DOWN, SPEED_UP

    sim = Simulation()
    obs = sim.start(0, "left", 604)
    counts = {(SPEED_UP, False): 3, (CRUISE, False): 2, (SLOW_DOWN, False): 4, (SLOW_DOWN, True): 0}
    assert counted(counts)(obs, SPEED_UP) == CRUISE  # one fewer crash is enough without a margin
    assert counted(counts, margin=1)(obs, SPEED_UP) == SPEED_UP
    assert counted({**counts, (CRUISE, False): 1}, margin=1)(obs, SPEED_UP) == CRUISE
    with pytest.raises(PolicyError, match="margin: another action replaces a failed proposal"):
        make_policy("imagined_variants", margin=6)


def test_the_gpt_check_is_pointed_at_the_variants_by_name():
    assert make_policy("gpt", check="imagined_variants", check_wait=True).check.wait
    assert not isinstance(make_policy("gpt", check="imagined").check, VariantCheck)
    tuned = make_policy("gpt", check="imagined_variants", check_intentions=True, check_frequency=15).check
    assert isinstance(tuned, VariantCheck) and tuned.intentions is not None and tuned.frequency == 15
    with pytest.raises(PolicyError, match="no parameter check_wait; the check takes check_futures"):
        make_policy("gpt", check="imagined", check_wait=True)  # the shipped check has no variants
    with pytest.raises(PolicyError, match="no parameter check_nope"):
        make_policy("gpt", check="imagined_variants", check_nope=1)


@pytest.mark.slow
def test_the_variants_unset_check_as_imagined_does():
    """Every variant off, imagined_variants decides as imagined (left 604: 8 checks, 1 overrule)."""
    sim = Simulation()
    imagined, variants = make_policy("imagined"), make_policy("imagined_variants")
    obs = sim.start(0, "left", 604)
    imagined.reset("left", 604), variants.reset("left", 604)
    while not obs.done:
        action = int(imagined.act(obs))
        assert int(variants.act(obs)) == action
        obs = sim.step(action)
    assert variants.check.checked == imagined.check.checked > 0
    assert variants.check.overruled == imagined.check.overruled


# ---- object permanence (mtd_ros.research.memory) ----

EGO = ("o0", "ir0", 0)
EXIT = ("il2", "o2", 0)


def car(lane: tuple[str, str, int], s: float, speed: float) -> list[float]:
    lane_ = NETWORK.get_lane(lane)
    (x, y), heading = lane_.position(s, 0.0), lane_.heading_at(s)
    return [1.0, x, y, speed * np.cos(heading), speed * np.sin(heading), heading]


def observed(cars: list[list[float]], stamp: float, full: bool = True, ego: float = 80.0) -> Observation:
    """The ego on its approach and ``cars``, padded to a full observation with cars on an exit lane (which the
    memory does not keep)."""
    rows = [car(EGO, ego, 0.0), *cars]
    fillers = [car(EXIT, 10.0 + 8.0 * i, 8.0) for i in range(10 - len(rows))] if full else []
    matrix = np.zeros((10, len(FEATURES)))
    matrix[:len(rows) + len(fillers)] = rows + fillers
    return Observation(0, int(stamp), "left", 0, FEATURES, matrix.astype(np.float32), stamp=stamp)


def memory(**settings) -> Memory:
    return Memory(lambda task: NETWORK, **settings)


def extra(obs: Observation, out: Observation) -> np.ndarray:
    return out.matrix[len(obs.matrix):]


def kept(m: Memory, stamp: float, full: bool = True, ego: float = 80.0) -> np.ndarray:
    """The rows ``m`` appends to an observation at ``stamp`` without the cars."""
    obs = observed([], stamp, full, ego)
    return extra(obs, m(obs))


def test_a_car_that_drops_out_of_a_full_observation_is_kept_and_moved_on_along_its_lane():
    m = memory()
    m(observed([car(("o1", "ir1", 0), 40.0, 8.0)], 0.0))
    obs = observed([], 1.0)
    out = m(obs)
    (row,) = extra(obs, out)
    assert np.allclose(row, car(("o1", "ir1", 0), 48.0, 8.0), atol=1e-4)
    assert np.array_equal(out.matrix[:len(obs.matrix)], obs.matrix)
    obs = observed([], 3.0)  # two more seconds: 16 m on
    assert np.allclose(extra(obs, m(obs))[0], car(("o1", "ir1", 0), 64.0, 8.0), atol=1e-4)


def test_on_its_approach_it_waits_at_the_line_and_past_the_junction_lane_it_is_forgotten():
    length = NETWORK.get_lane(("o1", "ir1", 0)).length
    m = memory()
    m(observed([car(("o1", "ir1", 0), length - 10, 8.0), car(("ir2", "il0", 0), 1.0, 8.0)], 0.0))
    obs = observed([], 5.0)
    rows = extra(obs, m(obs))
    assert len(rows) == 1 and np.allclose(rows[0], car(("o1", "ir1", 0), length, 8.0), atol=1e-4)


def test_a_car_seen_again_is_not_doubled_and_a_new_car_behind_on_its_arm_is_it_slower():
    m = memory()
    m(observed([car(("o1", "ir1", 0), 40.0, 8.0), car(("o2", "ir2", 0), 40.0, 8.0)], 0.0))
    m(observed([], 1.0))
    # arm 1's car is near where it was predicted (56 m); arm 2's car stood still, 16 m behind its prediction
    obs = observed([car(("o1", "ir1", 0), 55.0, 8.0), car(("o2", "ir2", 0), 40.0, 0.0)], 2.0)
    assert len(extra(obs, m(obs))) == 0


def test_a_new_car_ahead_of_a_remembered_one_does_not_explain_it():
    m = memory()
    m(observed([car(("o1", "ir1", 0), 20.0, 5.0)], 0.0))
    obs = observed([car(("o1", "ir1", 0), 90.0, 8.0)], 1.0)
    assert np.allclose(extra(obs, m(obs)), [car(("o1", "ir1", 0), 25.0, 5.0)], atol=1e-4)


def test_nothing_is_kept_beyond_keep_from_an_observation_that_is_not_full_or_after_a_reset():
    m = memory(keep=2.0)
    m(observed([car(("o1", "ir1", 0), 10.0, 1.0)], 0.0))
    assert len(kept(m, 2.0)) == 1
    assert len(kept(m, 3.0)) == 0  # unseen for 3 s > keep
    m(observed([car(("o1", "ir1", 0), 10.0, 1.0)], 4.0))
    assert len(kept(m, 5.0, full=False)) == 0  # not full: it is gone
    m(observed([car(("o1", "ir1", 0), 10.0, 1.0)], 6.0))
    m.reset()
    assert len(kept(m, 7.0)) == 0


def test_cars_on_exit_lanes_and_beside_the_ego_are_not_kept():
    line = NETWORK.get_lane(EGO).length
    m = memory()
    m(observed([car(("il1", "o1", 0), 20.0, 8.0), car(("ir0", "il1", 0), 1.0, 0.0)], 0.0, ego=line - 2))
    assert len(kept(m, 1.0, ego=line - 2)) == 0
    m = memory()
    m(observed([car(("ir0", "il1", 0), 8.0, 0.0)], 0.0, ego=line - 30))
    assert len(kept(m, 1.0, ego=line - 30)) == 1


def test_imagined_checks_its_memory_setting():
    with pytest.raises(PolicyError, match="memory is how many seconds"):
        make_policy("imagined_variants", memory=-1)
    with pytest.raises(ValueError, match="keep >= 0"):
        memory(keep=-1.0)
    assert make_policy("imagined_variants", memory=0).check.memory is None
    assert make_policy("imagined_variants", memory=5).check.memory.keep == 5.0


def test_imagined_builds_its_futures_from_the_remembered_scene():
    from mtd_ros.sim.simulation import Simulation

    policy = make_policy("imagined_variants", futures=1, accept=0, memory=10)
    make_future, rows = policy.check.make_future, []

    def recording(scene, seed):
        rows.append(len(scene.matrix))
        return make_future(scene, seed)

    policy.check.make_future = recording
    sim = Simulation()
    obs = sim.start(0, "left", 548)  # a tuning seed whose crash came from a car the observation lost
    policy.reset("left", 548)
    while not obs.done:
        obs = sim.step(int(policy.act(obs)))
    assert rows and max(rows) > sim.config.vehicles_count  # some futures held a car the observation did not


def simulated(keep: float = 10.0) -> Memory:
    return tracker(CONFIG, keep, "simulated")


def lane_s(row: np.ndarray, lane: tuple[str, str, int]) -> float:
    return float(NETWORK.get_lane(lane).local_coordinates(row[1:3])[0])


def test_a_simulated_car_runs_free_as_a_constant_one_does_and_past_its_line_it_enters_the_junction():
    m = simulated()
    m(observed([car(("o1", "ir1", 0), 40.0, 8.0)], 0.0))
    obs = observed([], 1.0)
    (row,) = extra(obs, m(obs))
    assert abs(lane_s(row, ("o1", "ir1", 0)) - 48.0) < 3.0  # free: about its speed on, whatever its style
    length = NETWORK.get_lane(("o1", "ir1", 0)).length
    m = simulated()
    m(observed([car(("o1", "ir1", 0), length - 6, 8.0)], 0.0))
    obs = observed([], 2.0)
    (row,) = extra(obs, m(obs))
    on = NETWORK.get_closest_lane_index(row[1:3].astype(float), float(row[5]))
    assert on[0] == "ir1"  # in the junction on some turn, not waiting at the line at its speed
    assert m.tracks[-1].lane[0] == "ir1"


def test_a_simulated_car_slows_behind_the_car_ahead_where_a_constant_one_runs_through_it():
    lane = ("o1", "ir1", 0)
    ahead, behind = car(lane, 50.0, 0.0), car(lane, 38.0, 9.0)
    rows = {}
    for name, m in (("constant", memory()), ("simulated", simulated())):
        m(observed([ahead, behind], 0.0))
        obs = observed([ahead], 2.0)
        (rows[name],) = extra(obs, m(obs))
    assert lane_s(rows["constant"], lane) == pytest.approx(56.0, abs=1e-3)
    assert lane_s(rows["simulated"], lane) < 50.0  # still behind the car ahead
    assert np.hypot(*rows["simulated"][3:5]) < 9.0 - 1.0


def test_the_motion_is_checked():
    with pytest.raises(ValueError, match="motion is one of"):
        memory(motion="teleport")
    with pytest.raises(ValueError, match="needs simulate"):
        memory(motion="simulated")
    with pytest.raises(PolicyError, match="motion is how the memory moves"):
        make_policy("imagined_variants", memory=10, motion="teleport")
    assert make_policy("imagined_variants", memory=10, motion="simulated").check.memory.motion == "simulated"


# ---- intentions inferred (mtd_ros.research.intentions) ----

TEMPLATE = empty_template("left", CONFIG)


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


def test_the_prior_is_the_envs_style_weights_and_every_turn_alike():
    p = prior((0.3, 0.4, 0.3))
    assert p.shape == (len(STYLES), TURNS) and np.isclose(p.sum(), 1.0)
    assert np.allclose(p.sum(axis=1), [0.3, 0.4, 0.3]) and np.allclose(p.sum(axis=0), 1 / 3)


def test_a_certain_belief_sets_each_cars_style_and_on_its_approach_its_turn():
    obs = scene([row(("o1", "ir1", 0), 30.0, 7.0), row(("o3", "ir3", 0), 50.0, 8.0), row(("ir2", "il0", 0), 3.0, 6.0)])
    for style in range(len(STYLES)):
        for turn in range(TURNS):
            cars = others(imagine_variant(obs, [1, 2], TEMPLATE, CONFIG, beliefs=certain(obs, style, turn)))
            assert [v.style for v in cars] == [list(STYLES)[style]] * 3
            assert cars[0].route[-1][1] == f"o{(1 + 1 + turn) % 4}" and cars[1].route[-1][1] == f"o{(3 + 1 + turn) % 4}"
            assert cars[2].route[-1][1] == "o0"  # in the junction: its lane says where it goes


def drive(style: int, steps: int = 4) -> list[Observation]:
    """The observations of a scene whose one other car, accelerating on its approach, drives ``style``."""
    obs = scene([row(("o1", "ir1", 0), 10.0, 5.0)])
    sim = imagine_variant(obs, [3], TEMPLATE, CONFIG, beliefs=certain(obs, style, 1))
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
        make_policy("imagined_variants", intentions=True, styles=True)
    policy = make_policy("imagined_variants", intentions=True)
    obs = scene([row(("o1", "ir1", 0), 30.0, 7.0)])
    policy.reset("left", 0)
    policy.act(obs)
    assert policy.check.beliefs is not None and policy.check.beliefs.shape == (10, len(STYLES), TURNS)


@pytest.mark.slow
def test_futures_drawn_from_the_beliefs_count_the_same_in_processes():
    from mtd_ros.planning.sampled import IMAGINED, FuturePool

    sim, rule = Simulation(CONFIG), MapRulePolicy(**TEACHER, scenario=CONFIG)
    obs = sim.start(0, "left", 604)
    rule.reset("left", 604)
    check = variant_check(CONFIG, intentions=True)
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
    settings = {k: v for k, v in {**IMAGINED, **VARIANTS}.items() if k not in ("memory", "workers", "intentions")}
    pool = FuturePool(2, CONFIG, settings, factory=variant_check)
    try:
        pool.start("left")
        assert [pool.crashes(obs, seeds, action, shared=check.beliefs) for action in (0, 1, 2)] == alone
    finally:
        pool.pool.shutdown()
