"""``sampled``'s measurement switches (tried as measurements, not shipped: docs/research/sampled.md,
imagined_variants.md, gpt_check.md): what its futures know, against the truth.

``sampled_switches`` is ``sampled`` with:

- ``observed=true``: its copies hold only the cars the observation holds (what a perfect tracker would not add);
- ``remembered=true``: and every car observed earlier in the episode, where it really is (a perfect tracker);
- ``redraw=false``: nothing drawn again, every future the real one (the check against the truth); ``redraw=turns``
  or ``redraw=styles``: only the cars' turns or only their styles drawn again;
- ``draw=N``: another set of futures for the same states (how often a decision repeats).

As they ran, the commands were ``sampled:<switch>``; today they are, for example,

    sampled_switches:futures=1,redraw=false
    mtd dataset relabel --teacher sampled_switches:frequency=5,draw=1 ...
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mtd_ros.planning.sampled import FuturesCheck, SampledFuturesPolicy, redraw_hidden
from mtd_ros.policies.base import PolicyError, register
from mtd_ros.wire.messages import Observation

REDRAWS: dict[Any, dict[str, bool]] = {True: {}, "turns": {"styles": False}, "styles": {"turns": False}, False: {}}
"""``redraw``: what the futures draw again (``redraw_hidden``'s switches); False: nothing"""


def drawn(seeds: list[list[int]], draw: int) -> list[list[int]]:
    """A step's future seeds for draw ``draw`` (0: the seeds themselves, the futures the shipped check plays)."""
    return [[*seed, draw] for seed in seeds] if draw else seeds


def observed_cars(vehicles: list[Any], matrix: np.ndarray, tolerance: float = 1e-3) -> list[Any]:
    """The cars among ``vehicles`` that ``matrix`` (an observation: rows of presence, x, y, ...) holds, matched by
    position. Not the road's nearest cars now: highway-env observes before it removes the cars leaving and spawns
    new ones, and a car spawned far out on a crossing arm can be nearer along the ego's lane than one observed."""
    rows = matrix[1:][matrix[1:, 0] > 0.5, 1:3]
    if not len(rows):
        return []
    return [v for v in vehicles if np.abs(rows - v.position).max(axis=1).min() < tolerance]


def observed_branch(sim: Any, matrix: np.ndarray, also: Any = ()) -> Any:
    """A copy of ``sim`` (``Simulation.branch``) holding only the ego and the cars the observation ``matrix`` holds,
    everything else as it is: the real scene without what a tracker would have to add. ``also``: the ``id`` of
    more cars to keep (those observed earlier: what a perfect tracker would add)."""
    branch = sim.branch()
    env = sim.env.unwrapped
    seen = {id(v) for v in observed_cars(env.road.vehicles, matrix)} | set(also)
    branch.env.unwrapped.road.vehicles = [c for v, c in zip(env.road.vehicles, branch.env.unwrapped.road.vehicles)
                                          if v is env.vehicle or id(v) in seen]
    return branch


class DrawnCheck(FuturesCheck):
    """A ``FuturesCheck`` whose futures are draw ``draw`` of the step's (``drawn``)."""

    def __init__(self, *args: Any, draw: int = 0, **settings: Any) -> None:
        super().__init__(*args, **settings)
        self.draw = int(draw)

    def seeds(self, obs: Observation) -> list[list[int]]:
        return drawn(super().seeds(obs), self.draw)


@register("sampled_switches", needs_simulator=True, takes_scenario=True)
class SampledSwitchesPolicy(SampledFuturesPolicy):
    """``sampled`` with the measurement switches; see the module docstring."""

    name = "sampled_switches"

    def __init__(self, simulator: Any, futures: int = 3, horizon: int = 6, frequency: int = 15, draw: int = 0,
                 accept: int = 0, observed: bool = False, remembered: bool = False, redraw: bool | str = True,
                 scenario: Any = None) -> None:
        if remembered and not observed:
            raise PolicyError(f"{self.name}: remembered=true keeps, beside the observed cars, those observed earlier "
                              f"in the episode; it needs observed=true (without it every car is kept)")
        if redraw not in REDRAWS:
            raise PolicyError(f"{self.name}: redraw is what the futures draw again: true (the turns and styles), "
                              f"turns, styles or false (nothing: the real future), got {redraw!r}")
        self.simulator, self.observed, self.remembered = simulator, bool(observed), bool(remembered)
        self.redraw = redraw if isinstance(redraw, str) else bool(redraw)
        self.sighted: dict[int, Any] = {}
        """the cars observed so far this episode, by ``id`` (held, so that no new car takes an old one's id)"""
        self.check = DrawnCheck(self._future, self._on_exit, futures=futures, horizon=horizon, frequency=frequency,
                                draw=draw, accept=accept, scenario=scenario, name=self.name)

    def reset(self, task: str, seed: int) -> None:
        super().reset(task, seed)
        self.sighted = {}

    def act(self, obs: Observation) -> int:
        if self.remembered:
            self.sighted.update((id(v), v) for v in observed_cars(self.simulator.env.unwrapped.road.vehicles,
                                                                   obs.matrix))
        return super().act(obs)

    def _future(self, obs: Observation, seed: list[int]) -> Any:
        """A redrawn copy of the simulator; ``observed``: holding only the cars the ego observes, to measure what
        the unseen cars are worth against the rest of the real state; ``remembered``: and those it observed earlier
        in the episode, where they are now (a perfect tracker); ``redraw=false``: nothing drawn again, every future
        the real one (the check's rule against the truth)."""
        branch = observed_branch(self.simulator, obs.matrix, also=self.sighted) if self.observed else \
            self.simulator.branch()
        return redraw_hidden(branch, seed, **REDRAWS[self.redraw]) if self.redraw is not False else branch

