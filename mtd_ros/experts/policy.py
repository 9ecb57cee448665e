"""The ``expert`` policy: one trained network per task, each observation routed by its task.

``make_policy("expert")`` loads the three shipped PPO-Attention experts
(``mtd_ros/experts/shipped/``, installed with the package, so it works after
``pip install .`` as well as ``-e .``). Any of them can be replaced by a path
(``expert:left=runs/left/expert.json``) or all by a directory holding
``{task}.json`` or ``{task}/expert.json`` (``expert:directory=runs/x``).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mtd_ros.core.tasks import TASKS
from mtd_ros.policies.base import PolicyError, register
from mtd_ros.wire.messages import Observation

if TYPE_CHECKING:
    from mtd_ros.experts.model import Expert

# torch and SB3 are imported when an expert is built, not when the registry loads,
# so that making any other policy stays quick.

SHIPPED = Path(__file__).resolve().parent / "shipped"


def shipped_path(task: str) -> Path:
    return SHIPPED / f"{task}.json"


def _in_directory(directory: str | Path, task: str) -> Path:
    d = Path(directory)
    for candidate in (d / f"{task}.json", d / task / "expert.json"):
        if candidate.exists():
            return candidate
    return d / f"{task}.json"


@register("expert")
class ExpertPolicy:
    """Routes each observation to the expert of ``obs.task``; deterministic (argmax) actions."""

    def __init__(self, left: str | None = None, straight: str | None = None, right: str | None = None,
                 directory: str | None = None, tasks: str | None = None, vehicles_count: int | None = None) -> None:
        from mtd_ros.core.features import load_compiled
        from mtd_ros.core.scenario import ScenarioConfig
        from mtd_ros.experts.model import ExpertLoadError, load

        load_compiled()
        given = {"left": left, "straight": straight, "right": right}
        wanted = [t for t in (tasks.replace("+", ",").split(",") if tasks else TASKS) if t]
        unknown = [t for t in wanted if t not in TASKS]
        if unknown:
            raise PolicyError(f"expert: unknown task(s) {unknown}; known: {', '.join(TASKS)}")
        count = int(vehicles_count) if vehicles_count is not None else ScenarioConfig().vehicles_count
        self.experts: dict[str, Expert] = {}
        for task in wanted:
            path = given[task] or (_in_directory(directory, task) if directory else shipped_path(task))
            try:
                self.experts[task] = load(path, vehicles_count=count, task=task)
            except ExpertLoadError as exc:
                raise PolicyError(f"expert for task {task}: {exc}") from None
        self.checkpoints = [f for e in self.experts.values()
                            for f in (e.path, e.path.with_name(e.config.get("weights", e.path.stem + ".safetensors")))]
        algos = sorted({e.algo for e in self.experts.values()})
        self.name = "expert" if algos == ["ppo-attention"] else f"expert-{'+'.join(algos)}"

    def reset(self, task: str, seed: int) -> None:
        if task not in self.experts:
            raise PolicyError(f"expert: no expert loaded for task {task!r} (loaded: {', '.join(self.experts)})")

    def act(self, obs: Observation) -> int:
        expert = self.experts.get(obs.task)
        if expert is None:
            raise PolicyError(f"expert: no expert loaded for task {obs.task!r} (loaded: {', '.join(self.experts)})")
        from mtd_ros.experts.model import ExpertLoadError

        try:
            return expert.act(obs.matrix)
        except ExpertLoadError as exc:
            raise PolicyError(str(exc)) from None

    def action_probs(self, task: str, matrices: np.ndarray) -> np.ndarray:
        """(N, 3) the action probabilities of ``task``'s expert at each of ``matrices`` (N recorded physical
        observations); each row's argmax is what ``act`` answers there. A memoryless teacher's labels of recorded
        states, computed after the fact (``mtd dataset relabel``)."""
        from mtd_ros.experts.model import ExpertLoadError

        if task not in self.experts:
            raise PolicyError(f"expert: no expert loaded for task {task!r} (loaded: {', '.join(self.experts)})")
        try:
            return self.experts[task].probs(matrices)
        except ExpertLoadError as exc:
            raise PolicyError(str(exc)) from None
