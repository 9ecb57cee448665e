"""The variants of ``imagined``'s check tried on the tuning seeds and not shipped (docs/research/imagined.md,
imagined_variants.md, gpt_check.md): none drove better than the defaults beyond the noise.

``imagined_variants`` is ``imagined`` with, beside its own settings, the variants' (``VARIANTS``, all off by
default, when it checks as ``imagined`` does):

- ``memory=T``: the scenes keep, for up to T seconds, the cars that left a full observation (``mtd_ros.research.memory``),
  moved on as ``motion`` says (``constant`` or ``simulated``);
- ``intentions=true``: each car's style and turn drawn from a belief inferred from how it has moved so far
  (``mtd_ros.research.intentions``; instead of ``styles`` and ``stratify``);
- ``unseen=D``: cars added at D per metre where a full observation cannot vouch for the road
  (``mtd_ros.research.unseen``);
- ``stratify=true``: the approaching cars' turns stratified over the step's futures (``mtd_ros.research.stratify``);
- ``styles=true``: each car's style drawn among those its seen speed fits;
- ``stall=true``: a future in which the ego stands inside the junction at the end counts as failed;
- ``patience=T``: before the episode's second T a proposal must crash in no future and waiting (``wait``) is
  weighed; from T on ``accept`` applies and waiting is no longer weighed;
- ``wait=true``: slowing down throughout the horizon is weighed beside each action (``wait=junction``: only once
  the ego is past its line); ``rush=true``: speeding up throughout;
- ``margin=N``: another action replaces a failed proposal only if it crashes in more than N fewer futures;
- ``draw=N``: another set of futures for the same states.

As they ran, the commands were ``imagined:<variant>`` and ``gpt:check=imagined,check_<variant>``; today they are

    imagined_variants:memory=10,motion=simulated
    gpt:check=imagined_variants,check_intentions=true,check_frequency=15,check_accept=0
"""

from __future__ import annotations

import inspect
from typing import Any

import numpy as np

from mtd_ros.core.scenario import ScenarioConfig
from mtd_ros.core.tasks import SLOW_DOWN, SPEED_UP
from mtd_ros.planning.sampled import (
    IMAGINED,
    FuturePool,
    FuturesCheck,
    ImaginedFuturesPolicy,
    Plan,
    template,
)
from mtd_ros.policies.base import PolicyError, register
from mtd_ros.research.imagined_scene import imagine_variant
from mtd_ros.research.intentions import Intentions, believer
from mtd_ros.research.memory import MOTIONS, Memory, tracker
from mtd_ros.research.sampled_switches import drawn
from mtd_ros.research.unseen import UNSEEN_DENSITY
from mtd_ros.wire.messages import Observation

VARIANTS: dict[str, Any] = {"patience": 0, "wait": False, "rush": False, "margin": 0, "styles": False, "memory": 0,
                            "motion": "constant", "unseen": 0.0, "stratify": False, "intentions": False,
                            "stall": False, "draw": 0}
"""the variants' settings, each off"""


class VariantCheck(FuturesCheck):
    """``imagined``'s check with the variants (the module docstring); ``settings`` as ``FuturesCheck`` takes them."""

    def __init__(self, config: ScenarioConfig, name: str = "imagined_variants", styles: bool = False,
                 memory: float = 0, motion: str = "constant", unseen: float = 0.0, stratify: bool = False,
                 intentions: bool = False, stall: bool = False, patience: float = 0.0, wait: bool | str = False,
                 rush: bool = False, margin: int = 0, draw: int = 0, pool: FuturePool | None = None,
                 **settings: Any) -> None:
        super().__init__(self._future, lambda obs: self.rule.on_exit(obs.matrix, obs.task), **settings,
                         scenario=config, name=name, pool=pool)
        keep, unseen, patience = float(memory), float(unseen), float(patience)
        if keep < 0:
            raise PolicyError(f"{name}: memory is how many seconds an unseen car is kept, >= 0, got {keep:g}")
        if not 0 <= unseen <= 0.1:
            raise PolicyError(f"{name}: unseen is a density of cars per metre of approach lane, in [0, 0.1] "
                              f"(the scenario's traffic: {UNSEEN_DENSITY}), got {unseen:g}")
        if motion not in MOTIONS:
            raise PolicyError(f"{name}: motion is how the memory moves a car it keeps: one of {', '.join(MOTIONS)}, "
                              f"got {motion!r}")
        if intentions and (styles or stratify):
            raise PolicyError(f"{name}: intentions draws each car's style and turn from its belief; it replaces "
                              f"styles and stratify, so give one of them")
        if patience < 0:
            raise PolicyError(f"{name}: patience is the episode time [s] from which accept applies and waiting is "
                              f"no longer weighed, >= 0, got {patience}")
        if not 0 <= int(margin) < self.futures:
            raise PolicyError(f"{name}: margin: another action replaces a failed proposal if it crashes in more "
                              f"than margin fewer of the {self.futures} futures: 0..{self.futures - 1}, got {margin}")
        if wait not in (True, False, "junction"):
            raise PolicyError(f"{name}: wait is true (waiting throughout weighed beside each action), junction (the "
                              f"same, once the ego is past its line) or false, got {wait!r}")
        self.config, self.styles, self.unseen, self.stratify = config, bool(styles), unseen, bool(stratify)
        self.memory: Memory | None = tracker(config, keep, motion) if keep else None
        self.intentions: Intentions | None = believer(config) if intentions else None
        self.stall, self.patience, self.wait, self.rush = bool(stall), patience, wait, bool(rush)
        self.margin, self.draw = int(margin), int(draw)

    @property
    def beliefs(self) -> np.ndarray | None:
        """The latest step's beliefs over the observed cars' styles and turns, where the check has ``intentions``."""
        return self.shared

    @beliefs.setter
    def beliefs(self, value: np.ndarray | None) -> None:
        self.shared = value

    def reset(self, task: str, seed: int) -> None:
        super().reset(task, seed)
        if self.memory is not None:
            self.memory.reset()
        if self.intentions is not None:
            self.intentions.reset()

    def _scene(self, obs: Observation) -> Observation:
        scene = obs if self.memory is None else self.memory(obs)
        if self.intentions is not None:
            self.beliefs = self.intentions(obs)
        return scene

    def _future(self, obs: Observation, seed: list[int]) -> Any:
        stratum = (seed[2], [*seed[:2], *seed[3:]]) if self.stratify else None  # [episode seed, step, future, ...]
        return imagine_variant(obs, seed, template(obs.task, self.config), self.config, self.styles, self.unseen,
                               stratum, self.beliefs)

    def seeds(self, obs: Observation) -> list[list[int]]:
        return drawn(super().seeds(obs), self.draw)

    def _holding_out(self, obs: Observation) -> bool:
        return obs.stamp < self.patience

    def _tolerance(self, obs: Observation) -> int:
        return 0 if self._holding_out(obs) else self.accept

    def _to_beat(self, crashes: int) -> int:
        return crashes - self.margin

    def _plans(self, obs: Observation, proposal: int) -> list[Plan]:
        plans = super()._plans(obs, proposal)
        past_line = self.wait == "junction" and bool(self.rule.stands_in_junction(obs.matrix, obs.task,
                                                                                   speed=np.inf))
        waits = (self.wait is True or past_line) and (self._holding_out(obs) or not self.patience)
        return plans + [(SLOW_DOWN, True)] * waits + [(SPEED_UP, True)] * self.rush

    def _failed(self, obs: Observation) -> bool:
        return super()._failed(obs) or (self.stall and not obs.done
                                        and self.rule.stands_in_junction(obs.matrix, obs.task))


def variant_check(scenario: Any = None, name: str = "imagined_variants", **settings: Any) -> VariantCheck:
    """A ``VariantCheck``, ``settings`` as ``ImaginedVariantsPolicy.SETTINGS`` names them (unset: their defaults);
    ``workers``: how many processes play the futures (1: this one)."""
    config = scenario or ScenarioConfig()
    settings = {**IMAGINED, **VARIANTS, **settings}
    workers = int(settings.pop("workers"))
    if workers < 1:
        raise PolicyError(f"{name}: workers is how many processes play the futures, >= 1, got {workers}")
    # the processes draw the scene the check hands them, with its beliefs: their checks neither track nor infer
    played = {k: v for k, v in settings.items() if k not in ("memory", "motion", "intentions")}
    pool = FuturePool(workers, config, played, factory=variant_check) if workers > 1 else None
    return VariantCheck(config, name, **settings, pool=pool)


@register("imagined_variants", takes_scenario=True)
class ImaginedVariantsPolicy(ImaginedFuturesPolicy):
    """``imagined`` with the variants tried on it; see the module docstring."""

    name = "imagined_variants"
    SETTINGS: dict[str, Any] = {**IMAGINED, **VARIANTS}

    def __init__(self, scenario: Any = None, **settings: Any) -> None:
        wrong = sorted(set(settings) - set(self.SETTINGS))
        if wrong:
            raise PolicyError(f"{self.name}: no parameter {', '.join(wrong)}; it takes {', '.join(self.SETTINGS)}")
        self.check = self.make_check(scenario, self.name, **settings)

    @staticmethod
    def make_check(scenario: Any = None, name: str = "imagined_variants", **settings: Any) -> FuturesCheck:
        return variant_check(scenario, name, **settings)


ImaginedVariantsPolicy.__signature__ = inspect.Signature([  # type: ignore[attr-defined]
    *(inspect.Parameter(k, inspect.Parameter.KEYWORD_ONLY, default=v) for k, v in ImaginedVariantsPolicy.SETTINGS.items()),
    inspect.Parameter("scenario", inspect.Parameter.KEYWORD_ONLY, default=None)])
