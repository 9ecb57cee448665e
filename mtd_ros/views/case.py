"""One situation driven by several policies, step by step: the paper's case analysis.

``drive_case(task, seed, policies)`` runs each policy on the same episode with the
evaluator's own loop (``mtd_ros.eval.evaluation.run_episode``, episode spec as
``mtd evaluate`` makes it), so every outcome is the one ``mtd evaluate`` gives for
that task and seed, and the traffic is the same for every policy until the egos'
actions differ. Each step keeps the ego's speed, its distance to the stop line along
the task's route (positive before the line), the action chosen there and whether the
ego is inside the junction: its centre past the stop line and not yet on the exit
lane (the route's middle lane, ``ir0 -> il*``).

``plot_case`` draws speed, distance and action against the step, ``draw_frames``
the top-down pictures (``mtd_ros.views.render``) of the key steps: where the policies
first disagree, where each enters the junction, where each ends.
``failed_seeds`` picks from a ``mtd evaluate --json`` file the episodes a policy
failed, to be driven again as cases.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mtd_ros.core.scenario import FEATURES, ScenarioConfig
from mtd_ros.core.tasks import ACTIONS, check_task
from mtd_ros.eval.evaluation import run_episode
from mtd_ros.policies.base import PolicySpec, set_torch_threads
from mtd_ros.sim.simulation import EpisodeSpec, Simulation
from mtd_ros.wire.messages import Observation

FAILURES = ("crashed", "timeout", "decision_timeout")
_X, _Y, _VX, _VY = (FEATURES.index(name) for name in ("x", "y", "vx", "vy"))


class CaseError(ValueError):
    """A case that cannot be driven or picked as asked; the text says what to fix."""


@dataclass(frozen=True)
class CaseStep:
    step: int
    t: float
    """simulated time [s]"""
    x: float
    y: float
    speed: float
    """the ego's speed [m/s]"""
    distance: float
    """to the stop line along the route [m], negative past it"""
    in_junction: bool
    action: int | None
    """chosen at this step; None at the final observation"""


@dataclass
class PolicyRun:
    """One policy's drive through the case."""

    label: str
    outcome: str
    ret: float
    steps: list[CaseStep]
    observations: list[Observation] = field(repr=False, default_factory=list)

    @property
    def actions(self) -> list[int]:
        return [s.action for s in self.steps if s.action is not None]

    @property
    def junction_step(self) -> int | None:
        """The first step the ego is inside the junction, None if it never gets there."""
        return next((s.step for s in self.steps if s.in_junction), None)

    @property
    def end_step(self) -> int:
        return self.steps[-1].step

    def to_json(self) -> dict[str, Any]:
        return {"outcome": self.outcome, "return": self.ret, "length": len(self.actions),
                "junction_step": self.junction_step, "end_step": self.end_step,
                "steps": [asdict(s) for s in self.steps]}


@dataclass
class Case:
    task: str
    seed: int
    scenario: ScenarioConfig
    runs: list[PolicyRun]

    @property
    def outcomes(self) -> dict[str, str]:
        return {run.label: run.outcome for run in self.runs}

    @property
    def first_disagreement(self) -> int | None:
        """The first step at which not every policy still driving chose the same action."""
        for step in range(max(len(run.actions) for run in self.runs)):
            chosen = {run.actions[step] for run in self.runs if step < len(run.actions)}
            if len(chosen) > 1:
                return step
        return None

    def to_json(self, command: str = "") -> dict[str, Any]:
        return {"command": command, "task": self.task, "seed": self.seed, "scenario": self.scenario.to_dict(),
                "policies": [run.label for run in self.runs], "outcomes": self.outcomes,
                "first_disagreement": self.first_disagreement, "actions": list(ACTIONS),
                "runs": {run.label: run.to_json() for run in self.runs}}


def case_steps(observations: list[Observation], actions: tuple[int, ...] | list[int]) -> list[CaseStep]:
    """The per-step record of one drive: ``observations`` from the start to the final one, ``actions`` between."""
    from mtd_ros.sim.env import ego_route

    route = ego_route(observations[0].task)
    exit_start = route.starts[2]
    out = []
    for i, obs in enumerate(observations):
        ego = obs.matrix[0]
        s = route.locate(ego[[_X, _Y]])
        out.append(CaseStep(obs.step, round(obs.stamp, 3), round(float(ego[_X]), 2), round(float(ego[_Y]), 2),
                            round(float(np.hypot(ego[_VX], ego[_VY])), 3), round(route.stop_line - s, 2),
                            bool(route.stop_line <= s < exit_start), actions[i] if i < len(actions) else None))
    return out


def parse_policies(policies: list[str] | list[PolicySpec]) -> list[PolicySpec]:
    """The policy specs of a case, each once."""
    specs = [PolicySpec.parse(p) if isinstance(p, str) else p for p in policies]
    labels = [spec.label for spec in specs]
    repeated = sorted({label for label in labels if labels.count(label) > 1})
    if repeated:
        raise CaseError(f"policy {', '.join(repeated)} is given twice; give each policy once")
    if not specs:
        raise CaseError("give at least one policy")
    return specs


def drive_case(task: str, seed: int, policies: list[str] | list[PolicySpec],
               config: ScenarioConfig | None = None) -> Case:
    """Every policy on episode (``task``, ``seed``), one simulation each; all are built before any drives,
    so a bad policy fails at once."""
    check_task(task)
    if seed < 0:
        raise CaseError(f"the seed must be non-negative, got {seed}")
    config = config or ScenarioConfig()
    specs = parse_policies(policies)
    set_torch_threads(1)
    built = []
    for spec in specs:
        sim = Simulation(config)
        built.append((spec, spec.build(sim), sim))
    runs = []
    for spec, policy, sim in built:
        observations: list[Observation] = []
        result = run_episode(policy, sim, EpisodeSpec(0, task, seed), observations)
        runs.append(PolicyRun(spec.label, result.outcome, result.ret, case_steps(observations, result.actions),
                              observations))
    return Case(task, seed, config, runs)


def write_case(case: Case, folder: str | Path, command: str = "") -> list[Path]:
    """``case.json``, ``case.png`` and ``frames.png`` in ``folder``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    data = folder / "case.json"
    data.write_text(json.dumps(case.to_json(command), indent=1) + "\n")
    return [data, plot_case(case, folder / "case.png"), draw_frames(case, folder / "frames.png")]


# --- pictures ------------------------------------------------------------------------


def run_legend(run: PolicyRun) -> str:
    entered = "never enters the junction" if run.junction_step is None else f"junction at step {run.junction_step}"
    return f"{run.label}: {run.outcome} at step {run.end_step} ({entered})"


def plot_case(case: Case, path: str | Path) -> Path:
    """Speed, distance to the stop line and action against the step, one line per policy; a dotted line where
    each enters the junction, a grey band where the policies first disagree."""
    from matplotlib.ticker import MaxNLocator

    from mtd_ros.views.plots import legend_outside, plt, save_figure

    fig, axes = plt.subplots(3, 1, figsize=(8.0, 7.5), sharex=True, layout="constrained",
                             gridspec_kw={"height_ratios": (3, 3, 2)})
    speed, distance, action = axes
    spread = 0.08
    for i, run in enumerate(case.runs):
        steps = [s.step for s in run.steps]
        (line,) = speed.plot(steps, [s.speed for s in run.steps], marker=".", label=run_legend(run))
        colour = line.get_color()
        distance.plot(steps, [s.distance for s in run.steps], marker=".", color=colour)
        offset = (i - (len(case.runs) - 1) / 2) * spread
        chosen = run.actions + run.actions[-1:]
        action.step(steps[: len(chosen)], np.asarray(chosen) + offset, where="post", color=colour)
        if run.junction_step is not None:
            for ax in axes:
                ax.axvline(run.junction_step, color=colour, ls=":", lw=1.5)
    if case.first_disagreement is not None:
        for ax in axes:
            ax.axvspan(case.first_disagreement - 0.5, case.first_disagreement + 0.5, color="grey", alpha=0.15,
                       lw=0, label="first disagreement" if ax is speed else None)
    speed.plot([], [], color="black", ls=":", label="enters the junction")
    speed.set_ylabel("speed [m/s]")
    distance.axhline(0.0, color="grey", lw=1)
    distance.set_ylabel("to the stop line [m]")
    action.set_yticks(range(len(ACTIONS)), [a.replace("_", " ") for a in ACTIONS])
    action.set_ylim(-0.5, len(ACTIONS) - 0.5)
    action.set_ylabel("action")
    action.set_xlabel(f"decision step ({1 / case.scenario.policy_frequency:g} s)")
    action.xaxis.set_major_locator(MaxNLocator(integer=True))
    legend_outside(fig, [speed], ncol=1)
    return save_figure(fig, path, f"{case.task}, seed {case.seed}")


def recorded_episode(run: PolicyRun, task: str, seed: int):
    """``run`` as the renderer reads a bag's episode (``mtd_ros.bag.recorded.RecordedEpisode``)."""
    from mtd_ros.bag.recorded import RecordedEpisode

    docs = [obs.to_doc() for obs in run.observations]
    actions = {s.step: {"action": s.action, "policy": run.label} for s in run.steps if s.action is not None}
    return RecordedEpisode(Path(f"{task}-{seed}"), 0, "observation", docs, actions,
                           end={"outcome": run.outcome, "return": run.ret})


def key_steps(case: Case, run: PolicyRun) -> dict[str, int | None]:
    """Column title -> the step of ``run`` drawn there (None: that moment never comes)."""
    columns: dict[str, int | None] = {}
    if case.first_disagreement is not None:
        columns["first disagreement"] = case.first_disagreement if case.first_disagreement <= run.end_step else None
    columns["enters the junction"] = run.junction_step
    columns["end"] = run.end_step
    return columns


def draw_frames(case: Case, path: str | Path, width: int = 360) -> Path:
    """A grid of top-down frames: one row per policy, one column per key step (``key_steps``)."""
    from mtd_ros.views.plots import plt, save_figure
    from mtd_ros.views.render import EpisodeRenderer

    rows = [(run, key_steps(case, run)) for run in case.runs]
    titles = list(rows[0][1])
    tiles = {}
    for run, columns in rows:
        renderer = EpisodeRenderer(recorded_episode(run, case.task, case.seed), width)
        tiles[run.label] = [None if step is None else renderer.frame(step) for step in columns.values()]
    height, tile_width = next(t for ts in tiles.values() for t in ts if t is not None).shape[:2]
    fig, axes = plt.subplots(len(rows), len(titles), squeeze=False, layout="constrained",
                             figsize=(len(titles) * tile_width / 110, len(rows) * (height / 110 + 0.3)))
    for (run, columns), ax_row in zip(rows, axes):
        for ax, (title, step), tile in zip(ax_row, columns.items(), tiles[run.label]):
            ax.set_axis_off()
            shown = title if title != "end" else run.outcome
            if tile is None:
                note = "never enters the junction" if title == "enters the junction" else (
                    f"ended at step {run.end_step}, before it")
                ax.text(0.5, 0.5, f"{run.label}: {title}\n{note}", ha="center", va="center", transform=ax.transAxes)
                continue
            ax.imshow(tile)
            ax.set_title(f"{run.label}: {shown} (step {step})", fontsize=9)
    return save_figure(fig, path, f"{case.task}, seed {case.seed}: key steps")


# --- failures of an evaluation -------------------------------------------------------


def read_results(path: str | Path) -> dict[str, Any]:
    """A ``mtd evaluate --json`` document, with its ``episodes_detail``."""
    from mtd_ros.eval import evaluation

    try:
        return evaluation.read_results(path, "episodes_detail")
    except ValueError as exc:
        raise CaseError(str(exc)) from None


def failed_seeds(results: dict[str, Any], policy: str, task: str,
                 source: str = "the results file") -> list[tuple[int, str]]:
    """(seed, outcome) of the episodes of ``task`` that ``policy`` (a label of the file) failed, by seed."""
    check_task(task)
    label = PolicySpec.parse(policy).label
    detail = results["episodes_detail"]
    if label not in detail:
        raise CaseError(f"{source} has no policy {label!r}; it has {', '.join(detail) or 'none'}")
    episodes = [e for e in detail[label] if e.get("task") == task]
    if not episodes:
        held = sorted({e.get("task") for e in detail[label]})
        raise CaseError(f"{source} has no {task} episodes of {label}; its tasks: {', '.join(held) or 'none'}")
    return sorted((int(e["seed"]), str(e["outcome"])) for e in episodes if e["outcome"] in FAILURES)
