"""A check at the commitment (tried, not shipped: docs/research/rule_map.md, "A check at the commitment").

``rule_map_commit`` is ``rule_map`` that, at the one decision that commits the ego (speeding up after which it
could no longer stop before its line), also asks that speeding up throughout stay ``commit_pet`` clear of every
car predicted up to ``commit_horizon`` seconds ahead. Neither is set by default, and then it drives as
``rule_map``. A longer look removed the crashes and made a third to a half of the episodes time out.

    rule_map_commit:commit_horizon=7,commit_pet=1     (as it ran: rule_map:commit_horizon=7,commit_pet=1)
"""

from __future__ import annotations

import inspect
from typing import Any

import numpy as np

from mtd_ros.policies.base import register
from mtd_ros.policies.rule import ACC, MapRulePolicy, ego_profile


@register("rule_map_commit", takes_scenario=True)
class CommitCheckRule(MapRulePolicy):
    """``rule_map`` with a check at the commitment; see the module docstring."""

    name = "rule_map_commit"

    def __init__(self, commit_horizon: float = 0.0, commit_pet: float = 0.0, **params: Any) -> None:
        super().__init__(**params)
        self.commit_horizon, self.commit_pet = max(float(commit_horizon), self.horizon), float(commit_pet)

    def _lookahead(self) -> float:
        return self.commit_horizon

    def _clear_to_commit(self, s0: float, v0: float, far: np.ndarray) -> bool:
        """Speeding up throughout stays ``commit_pet`` clear of every car predicted up to ``commit_horizon`` (no
        check where neither is set)."""
        if self.commit_pet <= 0.0 and self.commit_horizon <= self.horizon:
            return True
        t, s = ego_profile(s0, v0, ACC, ACC, self.commit_horizon, self.dt, self.vmax, self.period)
        return self._margin(t, s, far) >= max(self.commit_pet, self.pet)


CommitCheckRule.__signature__ = inspect.signature(MapRulePolicy).replace(parameters=[  # type: ignore[attr-defined]
    *(inspect.Parameter(n, inspect.Parameter.KEYWORD_ONLY, default=0.0, annotation=float)
      for n in ("commit_horizon", "commit_pet")),
    *(p.replace(kind=inspect.Parameter.KEYWORD_ONLY) for p in inspect.signature(MapRulePolicy).parameters.values())])
