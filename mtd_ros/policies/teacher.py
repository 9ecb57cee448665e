"""The simulator's teacher: a (possibly privileged) policy that labels every visited state.

The simulator node runs it beside the driving policy: the driver chooses the
states, the teacher says what it would have done in each (DAgger-style data from
one run). Any registered policy can teach; one that reads the simulator (the
``oracle``) gets the live ``Simulation`` and plans on copies of it, never
touching the real env. The oracle keeps its plan while the executed actions and
the observations follow it and searches again only when they leave it, so a
label costs a search only where the driver disagreed with the teacher.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from mtd_ros.core.tasks import check_action
from mtd_ros.policies.base import PolicySpec
from mtd_ros.sim.simulation import Simulation
from mtd_ros.wire.messages import Observation


@dataclass(frozen=True)
class Label:
    action: int
    latency_ms: float
    searched: bool
    """the teacher planned anew for this label"""


class Teacher:
    """Label the states of one ``Simulation`` with the action of the policy ``spec``."""

    def __init__(self, spec: PolicySpec | str, sim: Simulation) -> None:
        self.spec = PolicySpec.parse(spec) if isinstance(spec, str) else spec
        self.policy = self.spec.build(sim)
        self.name = self.spec.label

    def reset(self, task: str, seed: int) -> None:
        self.policy.reset(task, seed)

    def label(self, obs: Observation) -> Label:
        before = len(getattr(self.policy, "searches", ()))
        start = time.perf_counter()
        action = check_action(int(self.policy.act(obs)))
        latency_ms = (time.perf_counter() - start) * 1000.0
        return Label(action, latency_ms, len(getattr(self.policy, "searches", ())) > before)
