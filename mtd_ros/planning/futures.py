"""``FuturesCheck``: a proposal checked on sampled futures, whatever builds the futures (``sampled``: copies of the
simulator; ``imagine``: scenes rebuilt from the observation; ``imagine_twin``: rows of the twin). The checks
themselves and their docstring are in ``mtd_ros.planning.sampled``.
"""

from __future__ import annotations

import time
from typing import Any, Callable

from mtd_ros.core.tasks import SLOW_DOWN
from mtd_ros.policies.base import PolicyError
from mtd_ros.policies.rule import MapRulePolicy
from mtd_ros.wire.messages import Observation

TEACHER: dict[str, float] = {"merge_pet": 1.0, "lead_angle": 60.0, "waiting_gap": 25.0}
"""the rule the planner checks: the shipped GPT's teacher"""

Plan = tuple[int, bool]
"""an action to weigh, and whether it is held throughout the horizon (else the rule drives on after it)"""


class FuturesCheck:
    """A proposal checked on sampled futures (the module docstring): ``check(obs, proposal) -> action``.

    ``make_future`` builds one future of the step, a ``Simulation``, from the observation and a seed: a redrawn
    copy of the live simulator (``sampled``) or the scene rebuilt from the observation (``imagined``); ``on_exit``
    says whether the ego is on its exit lane already. After the first action the rule drives every future on.
    A subclass changes what is checked through the hooks ``_scene``, ``seeds``, ``_tolerance``, ``_to_beat``,
    ``_plans`` and ``_failed``.
    """

    def __init__(self, make_future: Callable[[Observation, list[int]], Any], on_exit: Callable[[Observation], bool],
                 futures: int = 3, horizon: int = 6, frequency: int = 15, accept: int = 0,
                 scenario: Any = None, name: str = "sampled", pool: Any = None) -> None:
        if int(futures) < 1 or int(horizon) < 0 or int(frequency) < 1:
            raise PolicyError(f"{name}: futures >= 1, horizon >= 0 and frequency >= 1, got {futures}, {horizon}, "
                              f"{frequency}")
        if not 0 <= int(accept) < int(futures):
            raise PolicyError(f"{name}: accept is how many of the {futures} futures the proposal may crash in and "
                              f"still be taken: 0..{int(futures) - 1}, got {accept}")
        per_decision = getattr(scenario, "policy_frequency", 1)
        if int(frequency) % per_decision:
            raise PolicyError(f"{name}: frequency must be a multiple of the scenario's policy_frequency "
                              f"({per_decision}), got {frequency}")
        self.make_future, self.on_exit, self.pool = make_future, on_exit, pool
        self.shared: Any = None
        """what this step's futures are drawn with beyond the scene and the seed, handed to the pool's processes
        with each future (None here; a subclass sets it in ``_scene``)"""
        self.futures, self.horizon, self.frequency = int(futures), int(horizon), int(frequency)
        self.accept = int(accept)
        self.rule = MapRulePolicy(**TEACHER, scenario=scenario)
        self.seed = 0
        self.checked = self.overruled = 0
        self.late = False
        """set by a realtime decision node while the answer is late already: then the proposal goes unchecked"""
        self.deadline: float | None = None
        """set by a realtime decision node: when the answer is due (``time.time()``). A failed proposal's
        alternatives are played only while what the proposal's count took still fits before it; if none was,
        the answer is slow down, the simulator's own fallback"""
        self.cut = 0
        """checks whose alternatives the deadline cut short, over the check's life (a node logs it)"""
        self.scene: Observation | None = None
        """the latest step's scene: the observation (with a subclass's tracked cars, where it keeps them)"""

    def reset(self, task: str, seed: int) -> None:
        self.rule.reset(task, seed)
        if self.pool is not None and self.pool.pool is None:
            self.pool.start(task)
        self.seed = int(seed)
        self.checked = self.overruled = 0

    def __call__(self, obs: Observation, proposal: int) -> int:
        scene = self.scene = self._scene(obs)  # every step: a subclass may track the cars
        if self.late or not self._matters(obs, proposal):
            return proposal
        self.checked += 1
        seeds = self.seeds(obs)
        futures = self.build(scene, seeds) if self.pool is None else []

        def count(action: int, stop_at: int | None = None, hold: bool = False) -> int:
            if self.pool is not None:
                return self.pool.crashes(scene, seeds, action, stop_at, hold, self.shared)
            return self._crashes(futures, action, stop_at, hold)

        started = time.time()
        crashes = count(proposal)
        if crashes <= self._tolerance(obs):
            return proposal
        spent = time.time() - started
        best = (self._to_beat(crashes), 0, -proposal)  # another action beats it by crashing in fewer than that
        for action, hold in self._plans(obs, proposal):
            if self.deadline is not None and time.time() + spent > self.deadline:
                self.cut += 1
                if best[2] == -proposal:  # nothing better found in time
                    best = (best[0], 0, -SLOW_DOWN)
                break
            best = min(best, (count(action, stop_at=best[0], hold=hold), 1, -action))  # fewer crashes beat it
        action = -best[2]
        self.overruled += action != proposal
        return action

    def _scene(self, obs: Observation) -> Observation:
        """The scene the step's futures are built from, called every step: the observation."""
        return obs

    def _tolerance(self, obs: Observation) -> int:
        """In how many futures the proposal may crash and still be taken: ``accept``."""
        return self.accept

    def _to_beat(self, crashes: int) -> int:
        """The count another plan must come under to replace a proposal that crashed in ``crashes``."""
        return crashes

    def _plans(self, obs: Observation, proposal: int) -> list[Plan]:
        """What is weighed against a failed proposal: each other action, the faster first, the rule driving on."""
        return [(action, False) for action in sorted({0, 1, 2} - {proposal}, reverse=True)]

    def _failed(self, obs: Observation) -> bool:
        """Whether a future that ends at ``obs`` counts against the action played on it: the ego crashed."""
        return obs.outcome == "crashed"

    def seeds(self, obs: Observation) -> list[list[int]]:
        """The seed of each of the step's futures: from the episode's seed and the step, so a rerun decides the
        same."""
        return [[self.seed, obs.step, m] for m in range(self.futures)]

    def counts(self, obs: Observation, scene: Observation | None = None, hold: bool = False) -> list[int]:
        """In how many of the step's futures each action (slow down, cruise, speed up) crashes, the rule driving on
        (``hold``: the action held throughout): what the check weighs at ``obs``, on ``scene`` (default: ``obs``;
        a tracker's scene holds its kept cars). For tools that show a decision; the check itself stops counting
        where a count no longer matters."""
        futures = self.build(obs if scene is None else scene, self.seeds(obs))
        return [self._crashes(futures, action, hold=hold) for action in (0, 1, 2)]

    def build(self, scene: Observation, seeds: list[list[int]]) -> list[Any]:
        """The futures of ``scene``, one per seed, simulated at the check's frequency."""
        futures = [self.make_future(scene, seed) for seed in seeds]
        for future in futures:
            future.env.unwrapped.config["simulation_frequency"] = self.frequency
        return futures

    def _matters(self, obs: Observation, proposal: int) -> bool:
        """Where the proposal commits the ego or it is committed: after the proposal it could no longer stop
        before its line (the rule keeps it able to stop until it accepts a gap), and it is not yet on its exit."""
        if self.on_exit(obs):
            return False
        return not self.rule.stays_able_to_stop(obs.matrix, obs.task, proposal)

    def _crashes(self, futures: list[Any], action: int, stop_at: int | None = None, hold: bool = False) -> int:
        """In how many of ``futures`` the ego crashes after ``action``, the rule driving on for ``horizon``
        (``hold``: ``action`` held throughout instead; counted up to ``stop_at``, where the count stops
        mattering)."""
        crashes = 0
        for future in futures:
            if stop_at is not None and crashes >= stop_at:
                break
            branch = future.branch()
            obs = branch.step(action)
            for _ in range(self.horizon):
                if obs.done:
                    break
                obs = branch.step(action if hold else int(self.rule.act(obs)))
            crashes += self._failed(obs)
        return crashes
