"""The rule's assessment and decision (compiled loops, ``mtd_ros.policies.rule.kernels``, and array code) equal the
one-car-at-a-time code they replaced (``tests/rule_reference.py``), on states recorded from every task; the compiled
lane lookup leaves near ties to highway-env's lanes as ``LaneMap.locate_many`` does.

The states are recorded in-process, each episode driven by one of ``rule_map``, ``random`` and ``expert`` (so
that they cover cautious and reckless drives), on seeds 700 onwards; nothing is cached on disk. Compared: the
assessment (``ASSESSMENT``) and the decision of ``rule_map``, of the shipped GPT's ``rule_map`` (merges, the lead
angle, waiting cars) and of the straight-line ``rule``; and, in float64, the ego's position and speed, the lead
car, every predicted conflict point and the three profiles' margins, within 1e-9.
"""

from __future__ import annotations

import numpy as np
import pytest
import rule_reference as ref

from mtd_ros.core.scenario import FEATURES
from mtd_ros.core.tasks import TASKS
from mtd_ros.policies import make_policy
from mtd_ros.policies.paths import lane_map
from mtd_ros.policies.rule import kernels
from mtd_ros.policies.rule.predict import _COLUMNS
from mtd_ros.sim.fast_road import SLACK
from mtd_ros.sim.simulation import Simulation, episode_plan

RULES = {
    "rule_map": {},
    "shipped gpt's rule_map": {"merge_pet": 1.0, "lead_angle": 60.0, "waiting_gap": 25.0},
    "rule": None,
}
DRIVERS = ("rule_map", "random", "expert")
TOL = 1e-9


def record(seeds: range, drivers: tuple[str, ...], limit: int) -> list[tuple[np.ndarray, str]]:
    """Observation matrices and tasks of the episodes on ``seeds`` (every task), episode ``i`` driven by
    ``drivers[i % len(drivers)]``, up to ``limit`` states."""
    sim = Simulation()
    policies = {name: make_policy(name) for name in drivers}
    states: list[tuple[np.ndarray, str]] = []
    for spec in episode_plan(TASKS, len(seeds), seeds.start):
        policy = policies[drivers[spec.episode % len(drivers)]]
        policy.reset(spec.task, spec.seed)
        obs = sim.start(spec.episode, spec.task, spec.seed)
        while not obs.done and len(states) < limit:
            states.append((np.array(obs.matrix, dtype=float), spec.task))
            obs = sim.step(policy.act(obs))
        if len(states) >= limit:
            break
    return states


def rules() -> dict:
    return {name: make_policy("rule") if params is None else make_policy("rule_map", **params)
            for name, params in RULES.items()}


def compare(states: list[tuple[np.ndarray, str]], line_every: int = 1) -> dict[str, int]:
    """Assert the array code equal to the reference on every state; the number of states compared per rule."""
    compared = dict.fromkeys(RULES, 0)
    for n, (matrix, task) in enumerate(states):
        for name, rule in rules_cache.items():
            if rule.predict == "line" and n % line_every:
                continue
            rule.reset(task, 0)
            where = f"{name}, state {n} ({task})"
            seen = ref.view(rule, matrix, task)
            np.testing.assert_allclose(rule.assess(matrix, task), ref.assess(rule, matrix, task, seen), rtol=0,
                                       atol=TOL, err_msg=where)
            assert rule.decide(matrix, task) == ref.decide(rule, matrix, task, seen), where
            s0, v0, far, lead = rule._view(matrix, task)
            s1, v1, far1, lead1 = seen
            assert abs(s0 - s1) <= TOL and abs(v0 - v1) <= TOL, where
            assert (lead is None) == (lead1 is None), where
            if lead is not None:
                np.testing.assert_allclose(lead, lead1, rtol=0, atol=TOL, err_msg=where)
            assert far.shape == far1.shape, where
            np.testing.assert_allclose(far[np.lexsort(far.T)], far1[np.lexsort(far1.T)], rtol=0, atol=TOL,
                                       err_msg=where)
            points = rule._within_horizon(far)
            t, profiles = rule._profiles(s0, v0)
            old = [ref.margin(rule, *ref.profile(rule, s0, v0, first, 1.0), ref.within_horizon(rule, far1))
                   for first in (1.0, 0.0, -1.0)]
            np.testing.assert_allclose(rule._margins(t, profiles, points), old, rtol=0, atol=TOL, err_msg=where)
            compared[name] += 1
    return compared


rules_cache: dict = {}


@pytest.fixture(autouse=True)
def _rules():
    rules_cache.clear()
    rules_cache.update(rules())


def test_the_array_code_equals_the_reference_on_150_states():
    states = record(range(700, 720), ("rule_map", "random"), 150)
    assert len(states) == 150 and {task for _, task in states} == set(TASKS)
    assert compare(states, line_every=3) == {**dict.fromkeys(RULES, 150), "rule": 50}


def test_the_compiled_lane_lookup_leaves_near_ties_to_highway_env_as_locate_many_does():
    """Where a lane ends another starts at the same heading: the two costs tie, and the lanes' own code decides.
    Cars at every lane's start and end, and at random places and headings, get ``locate_many``'s lane and
    distance."""
    lanes = lane_map()
    rng = np.random.default_rng(7)
    points = [(lane.position(s, 0.0), lane.heading_at(s)) for _, lane in lanes.lanes for s in (0.0, lane.length)]
    points += [(rng.uniform(-110, 110, 2), rng.uniform(-np.pi, np.pi)) for _ in range(300)]
    xy = np.array([p for p, _ in points], dtype=float)
    h = np.array([heading for _, heading in points], dtype=float)
    others = np.zeros((len(xy), len(FEATURES)))
    others[:, FEATURES.index("presence")] = 1.0
    others[:, FEATURES.index("x")], others[:, FEATURES.index("y")] = xy[:, 0], xy[:, 1]
    others[:, FEATURES.index("heading")] = h
    rows = np.ones(len(xy), bool)
    lane, along = make_policy("rule_map")._locate(others, rows)
    want_lane, want_along = lanes.locate_many(xy, h)
    np.testing.assert_array_equal(lane, want_lane)
    np.testing.assert_allclose(along, want_along, rtol=0, atol=TOL)
    g = lanes._geometry()
    *_, close = kernels.locate(others, _COLUMNS, rows, g["start"], g["axes"], g["heading"], g["centre"], g["arc"],
                               g["length"], g["order"], SLACK)
    assert close.sum() >= len(lanes.lanes) // 2  # the ties are there, and were decided by the lanes' own code


def check_states(n: int) -> dict[str, int]:
    """``n`` states of every task (at least a fifth of them per task) compared; the count per rule."""
    states = record(range(700, 700 + n // 20 + 50), DRIVERS, n)
    assert len(states) >= n
    counts = {task: sum(t == task for _, t in states) for task in TASKS}
    assert min(counts.values()) >= n // 5, counts
    compared = compare(states, line_every=4)
    assert compared["rule_map"] == compared["shipped gpt's rule_map"] == len(states)
    return compared


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_the_array_code_equals_the_reference_on_3000_states_of_every_task():
    """Recording is most of it (~20 ms a state on an idle core). The issue's 10,000 states:
    ``.venv/bin/python tests/test_rule_arrays.py 10000`` (about four times as long)."""
    check_states(3_000)


if __name__ == "__main__":
    import sys

    rules_cache.update(rules())
    print(check_states(int(sys.argv[1]) if len(sys.argv) > 1 else 10_000))
