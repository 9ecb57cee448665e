"""``sampled``: the map rule, checked at and after its commitment on futures sampled for what the car cannot see.

The clairvoyant oracle plans on exact copies of the simulator, so it knows where every
other car will turn, how it drives and which cars will spawn: labels no observation
supports. This planner keeps what the car can observe (every car's position, speed,
heading and lane) and re-draws, on each of ``futures`` copies, what it cannot: the
destination of every car still on its approach lane, every car's driving style (its
IDM parameters and target speed, drawn as the env draws them) and the random stream
that spawns new cars. It is a model-based planner that knows highway-env's driver model
and the map, not the drivers' intentions. What stays as it is, though the ego does not
observe it: the cars outside its observation, and the turn of a car in the last metres of
its approach lane (highway-env has already made the junction lane its target).

Each step the rule (``rule_map:merge_pet=1,lead_angle=60,waiting_gap=25``, the GPT's
teacher) proposes an action. Where it matters (the proposal commits the ego, so that it
could no longer stop before its line, or the ego is committed and not yet on its exit
lane: the rule keeps it able to stop until then), the proposal is played on every future,
the rule driving on for ``horizon`` decisions; if it crashes in none it is taken.
Otherwise every action is played on the same futures and the one that crashes in the
fewest is taken (ties: the rule's, then the faster).

The futures are simulated at ``frequency`` Hz (the live env at the scenario's 15): 5 Hz is a
coarser model of the same drivers that costs about 0.6 of it per episode and drove as well
on the tuning seeds (docs/scenario.md).

It reads the simulator (``needs_simulator``), so it runs in-process only: a teacher for
labels and a measure of what sampled futures buy, not a deployable policy. Seeded from the
episode seed and step, so a run is reproducible; ``draw`` picks another set of futures for the
same states (``mtd dataset relabel --teacher sampled:draw=1`` on its drives: how often a
decision repeats).

    sampled:futures=3,horizon=6,frequency=15,draw=0
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mtd_ros.messages import Observation
from mtd_ros.policies.base import PolicyError, register
from mtd_ros.policies.rule import MapRulePolicy

TEACHER: dict[str, float] = {"merge_pet": 1.0, "lead_angle": 60.0, "waiting_gap": 25.0}
"""the rule the planner checks: the shipped GPT's teacher"""


def redraw_hidden(sim: Any, seed: Any) -> Any:
    """``sim`` (a branch: a copy) with what the ego cannot observe drawn again: the destinations of the cars that
    have not yet entered the junction, every car's driving style and the stream that spawns new cars."""
    env = sim.env.unwrapped
    rng = np.random.default_rng(seed)
    env.np_random = np.random.default_rng(rng.integers(2 ** 63))
    env.road.np_random = np.random.default_rng(rng.integers(2 ** 63))
    for v in env.road.vehicles:
        if v is env.vehicle:
            continue
        # a car near the end of its approach lane already targets the junction lane of its turn: that is seen
        if v.lane_index[0].startswith("o") and tuple(v.target_lane_index[:2]) == tuple(v.lane_index[:2]):
            origin = int(v.lane_index[0][1:])
            v.plan_route_to("o" + str(rng.choice([d for d in range(4) if d != origin])))
        v.randomize_behavior()
    return sim


@register("sampled", needs_simulator=True, takes_scenario=True)
class SampledFuturesPolicy:
    """The rule, checked on sampled futures; see the module docstring."""

    name = "sampled"

    def __init__(self, simulator: Any, futures: int = 3, horizon: int = 6, frequency: int = 15, draw: int = 0,
                 scenario: Any = None) -> None:
        if int(futures) < 1 or int(horizon) < 0 or int(frequency) < 1:
            raise PolicyError(f"sampled: futures >= 1, horizon >= 0 and frequency >= 1, got {futures}, {horizon}, "
                              f"{frequency}")
        per_decision = getattr(scenario, "policy_frequency", 1)
        if int(frequency) % per_decision:
            raise PolicyError(f"sampled: frequency must be a multiple of the scenario's policy_frequency "
                              f"({per_decision}), got {frequency}")
        self.simulator = simulator
        self.futures, self.horizon, self.frequency = int(futures), int(horizon), int(frequency)
        self.draw = int(draw)
        self.rule = MapRulePolicy(**TEACHER, scenario=scenario)
        self.seed = 0
        self.checked = self.overruled = 0

    def reset(self, task: str, seed: int) -> None:
        self.rule.reset(task, seed)
        self.seed = int(seed)
        self.checked = self.overruled = 0

    def act(self, obs: Observation) -> int:
        proposal = int(self.rule.act(obs))
        if not self._matters(obs, proposal):
            return proposal
        self.checked += 1
        extra = [self.draw] if self.draw else []  # draw 0: the futures its recorded drives used
        futures = [redraw_hidden(self.simulator.branch(), [self.seed, obs.step, m, *extra])
                   for m in range(self.futures)]
        for future in futures:
            future.env.unwrapped.config["simulation_frequency"] = self.frequency
        crashes = self._crashes(futures, proposal)
        if crashes == 0:
            return proposal
        best = (crashes, 0, -proposal)
        for action in sorted({0, 1, 2} - {proposal}, reverse=True):
            best = min(best, (self._crashes(futures, action), 1, -action))
        action = -best[2]
        self.overruled += action != proposal
        return action

    def _matters(self, obs: Observation, proposal: int) -> bool:
        """Where the proposal commits the ego or it is committed: after the proposal it could no longer stop
        before its line (the rule keeps it able to stop until it accepts a gap), and it is not yet on its exit."""
        if self.simulator.env.unwrapped.vehicle.lane_index[0].startswith("il"):
            return False
        return not self.rule.stays_able_to_stop(obs.matrix, obs.task, proposal)

    def _crashes(self, futures: list[Any], action: int) -> int:
        """In how many of ``futures`` the ego crashes after ``action``, the rule driving on for ``horizon``."""
        crashes = 0
        for future in futures:
            branch = future.branch()
            obs = branch.step(action)
            for _ in range(self.horizon):
                if obs.done:
                    break
                obs = branch.step(int(self.rule.act(obs)))
            crashes += obs.outcome == "crashed"
        return crashes


__all__ = ["SampledFuturesPolicy", "redraw_hidden"]
