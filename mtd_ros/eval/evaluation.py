"""Run policies on the intersection tasks in-process and summarise the outcomes."""

from __future__ import annotations

import json
import math
import os
from concurrent.futures import as_completed
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Iterable

from tqdm import tqdm

from mtd_ros.core.engines import check_engine, executor
from mtd_ros.core.scenario import ScenarioConfig
from mtd_ros.core.tasks import OUTCOMES, TASKS
from mtd_ros.policies.base import Policy, PolicySpec, set_torch_threads
from mtd_ros.sim.simulation import EpisodeSpec, Simulation, episode_plan
from mtd_ros.wire.messages import Observation


@dataclass(frozen=True)
class EpisodeResult:
    episode: int
    task: str
    seed: int
    outcome: str
    ret: float
    length: int
    actions: tuple[int, ...] = ()
    background_crashes: int = 0


def run_episode(policy: Policy, sim: Simulation, spec: EpisodeSpec,
                observations: list[Observation] | None = None) -> EpisodeResult:
    """One episode; ``observations``, if given, gets every observation, the final one included."""
    keep = observations.append if observations is not None else (lambda _: None)
    policy.reset(spec.task, spec.seed)
    obs = sim.start(spec.episode, spec.task, spec.seed)
    keep(obs)
    actions = []
    while not obs.done:
        action = int(policy.act(obs))
        actions.append(action)
        obs = sim.step(action)
        keep(obs)
    return EpisodeResult(spec.episode, spec.task, spec.seed, str(obs.outcome), sim.ret, sim.step_index,
                         tuple(actions), sim.background_crashes)


_WORKER: dict[str, tuple[Policy, Simulation]] = {}
"""per worker process: the policy and simulation of a job, built once (loading a checkpoint per chunk would
repeat it), by the job's key"""


def _run_chunk(policy_spec: PolicySpec, config: ScenarioConfig, threads: int,
               specs: list[EpisodeSpec]) -> list[EpisodeResult]:
    """A chunk of episodes, wherever the engine runs it (a local process, a Dask or Ray worker)."""
    key = json.dumps([repr(policy_spec), config.to_dict(), threads], sort_keys=True, default=str)
    if key not in _WORKER:
        _WORKER.clear()
        set_torch_threads(threads)
        sim = Simulation(config)
        _WORKER[key] = (policy_spec.build(sim), sim)
    policy, sim = _WORKER[key]
    return [run_episode(policy, sim, spec) for spec in specs]


def evaluate(
    policy: PolicySpec | str,
    tasks: Iterable[str] = TASKS,
    episodes: int = 100,
    seed: int = 0,
    config: ScenarioConfig | None = None,
    workers: int = 1,
    progress: bool = True,
    threads: int = 1,
    backend: str = "highway",
    batch: int | None = None,
    engine: str = "local",
    address: str | None = None,
) -> list[EpisodeResult]:
    """Episodes ``seed .. seed+episodes-1`` of every task; same outcomes for any ``workers``.

    ``threads``: torch threads per worker process (the policy's own ``threads``
    parameter, where it has one, wins). ``backend="twin"`` plays the plan on the twin
    (``mtd_ros.eval.twin_eval``), ``batch`` episodes at once (default ``min(64, episodes in the plan)``)
    in one process; ``workers`` is then unused, and the outcomes are the same for any ``batch``.
    ``engine`` (``mtd_ros.core.engines``): where the chunks run, with the same outcomes on each.
    """
    policy = PolicySpec.parse(policy) if isinstance(policy, str) else policy
    config = config or ScenarioConfig()
    check_engine(engine, address)
    plan = episode_plan(tuple(tasks), episodes, seed)
    if backend != "highway":
        return _evaluate_twin(policy, plan, config, backend, batch, progress, threads)
    sim = Simulation(config)
    set_torch_threads(threads)
    built = policy.build(sim)  # fails fast on a bad name or parameter, before any worker starts
    bar = tqdm(total=len(plan), desc=policy.label, unit="ep", disable=not progress, leave=False)
    results: list[EpisodeResult] = []
    if workers <= 1 and engine == "local":
        for spec in plan:
            results.append(run_episode(built, sim, spec))
            bar.update()
    else:
        chunks = [plan[i::workers * 4] for i in range(workers * 4)]
        with executor(engine, workers, address) as pool:
            futures = [pool.submit(_run_chunk, policy, config, threads, c) for c in chunks if c]
            for done in as_completed(futures):
                chunk = done.result()
                results.extend(chunk)
                bar.update(len(chunk))
    bar.close()
    return sorted(results, key=lambda r: r.episode)


def _evaluate_twin(policy: PolicySpec, plan: list[EpisodeSpec], config: ScenarioConfig, backend: str,
                   batch: int | None, progress: bool, threads: int) -> list[EpisodeResult]:
    from mtd_ros.eval.twin_eval import Evaluated, batch_size, check_backend, play, twin_policy

    check_backend(backend)
    set_torch_threads(threads)
    players = [Evaluated(twin_policy(policy, config), EpisodeResult) for _ in range(batch_size(batch, len(plan)))]
    bar = tqdm(total=len(plan), desc=f"{policy.label} (twin)", unit="ep", disable=not progress, leave=False)
    results = play(plan, players, config, done=bar.update)
    bar.close()
    return results


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a rate (well behaved at 0 and 1, unlike the normal one)."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, centre - half), min(1.0, centre + half))


def summarise(results: list[EpisodeResult]) -> dict[str, dict[str, Any]]:
    """Per task: n, rate and 95 % interval of each outcome, mean return and length."""
    summary: dict[str, dict[str, Any]] = {}
    for task in [t for t in TASKS if any(r.task == t for r in results)]:
        rs = [r for r in results if r.task == task]
        n = len(rs)
        row: dict[str, Any] = {"n": n}
        for outcome in OUTCOMES:
            k = sum(r.outcome == outcome for r in rs)
            row[outcome] = {"rate": k / n, "ci95": list(wilson_interval(k, n)), "count": k}
        row["mean_return"] = sum(r.ret for r in rs) / n
        row["mean_length"] = sum(r.length for r in rs) / n
        row["background_crashes"] = sum(r.background_crashes for r in rs)
        summary[task] = row
    return summary


def format_table(summaries: dict[str, dict[str, dict[str, Any]]], ceiling: str | None = None) -> str:
    """One row per (policy, task); ``ceiling`` names the policy whose rows are the task's ceiling."""
    header = f"{'policy':<28} {'task':<9} {'n':>4}  {'success % [95% CI]':<20} {'crash %':>7} {'timeout %':>9} {'return':>7} {'length':>6}"
    lines = [header, "-" * len(header)]
    for label, summary in summaries.items():
        shown = f"{label} (ceiling)" if label == ceiling else label
        for task, row in summary.items():
            s = row["arrived"]
            ci = f"{100 * s['rate']:5.1f} [{100 * s['ci95'][0]:4.1f}, {100 * s['ci95'][1]:5.1f}]"
            timeouts = row["timeout"]["rate"] + row["decision_timeout"]["rate"]
            lines.append(
                f"{shown:<28} {task:<9} {row['n']:>4}  {ci:<20} {100 * row['crashed']['rate']:7.1f} "
                f"{100 * timeouts:9.1f} {row['mean_return']:7.2f} {row['mean_length']:6.1f}"
            )
    return "\n".join(lines)


def results_to_json(results: list[EpisodeResult]) -> list[dict[str, Any]]:
    return [asdict(r) for r in results]


def read_results(path: str | Path, part: str = "summary") -> dict[str, Any]:
    """A ``mtd evaluate --json`` document whose ``part`` (``summary`` or ``episodes_detail``) holds policies;
    anything else raises ``ValueError`` saying what the file is not."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: cannot read it as JSON ({exc})") from None
    if not isinstance(doc, dict) or not isinstance(doc.get(part), dict) or not doc[part]:
        raise ValueError(f"{path}: no {part!r} of policies; write the file with `mtd evaluate --json FILE`")
    return doc


def default_workers() -> int:
    return max(1, min(2, os.cpu_count() or 1))
