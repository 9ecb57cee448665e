"""Scenes the planning tests start from: a few steps of the sampled check's teacher, and the cars beside the ego."""

from __future__ import annotations

from mtd_ros.planning.sampled import TEACHER
from mtd_ros.policies.rule import MapRulePolicy
from mtd_ros.sim.simulation import Simulation


def started(task: str, seed: int, steps: int = 3) -> Simulation:
    """A simulation ``steps`` decisions into the episode, the teacher's rule driving."""
    sim = Simulation()
    obs = sim.start(0, task, seed)
    rule = MapRulePolicy(**TEACHER)
    rule.reset(task, seed)
    for _ in range(steps):
        obs = sim.step(rule.act(obs))
    return sim


def others(sim: Simulation) -> list:
    """Every vehicle on the road but the ego."""
    env = sim.env.unwrapped
    return [v for v in env.road.vehicles if v is not env.vehicle]
