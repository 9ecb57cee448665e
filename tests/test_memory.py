"""``Memory``: cars that left a full observation, kept for the imagined scenes and moved on along their lanes."""

from __future__ import annotations

import numpy as np
import pytest

from mtd_ros.core.scenario import FEATURES, ScenarioConfig
from mtd_ros.planning.imagine import empty_template
from mtd_ros.planning.memory import Memory
from mtd_ros.policies import PolicyError, make_policy
from mtd_ros.wire.messages import Observation

NETWORK = empty_template("left", ScenarioConfig()).road.network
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
        make_policy("imagined", memory=-1)
    with pytest.raises(ValueError, match="keep >= 0"):
        memory(keep=-1.0)
    assert make_policy("imagined", memory=0).check.memory is None
    assert make_policy("imagined", memory=5).check.memory.keep == 5.0



def test_imagined_builds_its_futures_from_the_remembered_scene():
    from mtd_ros.sim.simulation import Simulation

    policy = make_policy("imagined", futures=1, accept=0, memory=10)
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
    from mtd_ros.planning.sampled import tracker

    return tracker(ScenarioConfig(), keep, "simulated")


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
        make_policy("imagined", memory=10, motion="teleport")
    assert make_policy("imagined", memory=10, motion="simulated").check.memory.motion == "simulated"
