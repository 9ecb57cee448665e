"""``mtd dataset record``: a dataset recorded in-process, in resumable chunks, on every core.

    mtd dataset record --policy random:seed=7 --teacher expert --beta 0.85 --episodes 3000 --seed 30000 -o DIR

The in-process twin of ``mtd-launch collect`` + ``mtd dataset build`` (the same
``Episode`` either way, ``record_episodes``): for data at a scale the ROS stack
would take hours to record. The episodes are cut into chunks of ``--chunk`` per
task (chunk ``k`` plays seeds ``seed + k * chunk ..``); each chunk is written to
``DIR/chunks/`` as soon as it is done, so a killed run continues where it
stopped when started again with the same flags (``--episodes`` may grow or
shrink: chunk ``k`` is always the same episodes), and the chunks are joined
into ``DIR`` at the end.
"""

from __future__ import annotations

import argparse
import json
import shutil
from concurrent.futures import as_completed
from pathlib import Path
from typing import Any

from tqdm import tqdm

from mtd_ros.core.engines import add_engine_arguments, check_engine, executor
from mtd_ros.core.provenance import provenance
from mtd_ros.core.tasks import TASKS
from mtd_ros.data.dataset import Dataset, read_manifest

RUN_FILE = "record.json"


def _record_chunk(job: dict[str, Any]) -> list:
    """The chunk's episodes, played wherever the engine runs it; they travel back as data."""
    from mtd_ros.core.scenario import ScenarioConfig
    from mtd_ros.data.inprocess import labels_from_spec, record_episodes
    from mtd_ros.policies.base import set_torch_threads

    set_torch_threads(1)
    episodes = record_episodes(job["policy"], job["tasks"], job["episodes"], job["seed"],
                               ScenarioConfig.from_dict(job["scenario"]), job["teacher"], job["beta"],
                               labels=[labels_from_spec(spec) for spec in job.get("labels", ())],
                               backend=job.get("backend", "highway"), batch=job.get("batch"))
    where = "twin" if job.get("backend") == "twin" else "in-process"
    for e in episodes:
        e.source = f"{where} seeds {job['seed']}..{job['seed'] + job['episodes'] - 1}"
    return episodes


def _save_chunk(job: dict[str, Any], episodes: list) -> None:
    folder = Path(job["folder"])
    tmp = folder.with_name(folder.name + ".tmp")
    recorded = {k: job.get(k) for k in ("policy", "teacher", "beta", "seed", "backend")}
    if job.get("labels"):
        recorded["labels"] = job["labels"]
    Dataset.from_episodes(episodes, {"recorded": recorded}).save(tmp)
    tmp.rename(folder)


def record(run: dict[str, Any], output: Path, workers: int, progress: bool = True, engine: str = "local",
           address: str | None = None) -> Dataset:
    """Record (or finish recording) the chunks ``run`` describes, then join them into ``output``.

    The chunks run on ``engine`` (``mtd_ros.core.engines``); each comes back as data
    and is written here, so the dataset is the same on every engine.
    """
    run = json.loads(json.dumps(run))  # as record.json holds it (lists, not tuples)
    if run.get("backend") == "twin" and run.get("labels"):
        raise ValueError("state labels (counterfactual outcomes, shield labels) play on copies of highway-env's "
                         "state, which the twin does not have: record them with --backend highway")
    chunks_dir = output / "chunks"
    chunks_dir.mkdir(parents=True, exist_ok=True)
    saved = output / RUN_FILE
    if saved.exists():
        before = json.loads(saved.read_text())
        changed = sorted(k for k in run if k not in ("command", "episodes", "batch")
                         and before.get(k, "highway" if k == "backend" else None) != run[k])
        if changed:
            raise ValueError(f"{output} holds a recording started with other settings ({', '.join(changed)}): "
                             "run the same command to continue it (--episodes may change), or choose another "
                             "--output")
    saved.write_text(json.dumps(run, indent=1) + "\n")
    n_chunks = -(-run["episodes"] // run["chunk"])
    jobs, done_episodes = [], 0
    for k in range(n_chunks):
        folder = chunks_dir / f"{k:05d}"
        episodes = min(run["chunk"], run["episodes"] - k * run["chunk"])
        if (folder / "manifest.json").exists():
            if read_manifest(folder)["counts"]["episodes"] == episodes * len(run["tasks"]):
                done_episodes += episodes
                continue
            shutil.rmtree(folder)  # a last chunk cut at another --episodes
        jobs.append({**run, "seed": run["seed"] + k * run["chunk"], "episodes": episodes, "folder": str(folder)})
    per_episode = len(run["tasks"])
    bar = tqdm(total=run["episodes"] * per_episode, initial=done_episodes * per_episode, unit="ep",
               disable=not progress, desc="record", dynamic_ncols=True)
    if jobs:
        with executor(engine, workers, address) as pool:
            futures = {pool.submit(_record_chunk, {k: v for k, v in j.items() if k != "folder"}): j for j in jobs}
            for done in as_completed(futures):
                _save_chunk(futures[done], done.result())
                bar.update(futures[done]["episodes"] * per_episode)
    bar.close()
    parts = [Dataset.load(chunks_dir / f"{k:05d}") for k in range(n_chunks)]
    manifest = {"recorded": dict(run), "scenario": run["scenario"], "command": run.get("command"),
                "chunks": n_chunks, "provenance": provenance(run.get("command"))}
    data = Dataset.from_episodes([e for d in parts for e in d.iter_episodes()], manifest)
    data.save(output)
    return data


def add_record_arguments(r: argparse.ArgumentParser) -> None:
    """The flags of ``mtd dataset record`` (and of the experiments' recorders, which add theirs)."""
    r.add_argument("--policy", required=True, help="the driving policy spec, name[:key=value,...]")
    r.add_argument("--teacher", help="a policy spec that labels every visited state (e.g. expert, oracle)")
    r.add_argument("--beta", type=float, default=0.0,
                   help="chance the teacher's action is executed instead of the driver's, per step (exploration "
                        "around the teacher: --policy random --teacher expert --beta 0.85)")
    r.add_argument("--tasks", nargs="+", choices=TASKS, default=list(TASKS))
    r.add_argument("--episodes", type=int, required=True, help="episodes per task")
    r.add_argument("--seed", type=int, required=True, help="first seed (keep clear of tuning and reported seeds)")
    r.add_argument("--chunk", type=int, default=50, help="episodes per task in one resumable chunk")
    r.add_argument("--workers", type=int, default=2, help="processes (--engine local, or the cluster it starts)")
    add_engine_arguments(r)
    r.add_argument("--backend", choices=("highway", "twin"), default="highway",
                   help="highway: highway-env; twin: the array twin (mtd_ros.twin), --batch episodes at once per "
                   "process (its own traffic; a teacher or labels that read highway-env's state are refused)")
    r.add_argument("--batch", type=int, help="twin: episodes played at once per chunk (default: min(64, the chunk's))")
    r.add_argument("--scenario", nargs="*", metavar="KEY=VALUE", help="scenario overrides (ScenarioConfig)")
    r.add_argument("-o", "--output", required=True, help="dataset folder to write")
    r.add_argument("--quiet", action="store_true", help="no progress bar")


def run_from_arguments(args: argparse.Namespace, scenario: Any, command: str,
                       check: tuple[str | None, ...] = ()) -> dict[str, Any]:
    """The recording the flags describe (``record``'s ``run``), checked before any worker starts: the policy
    specs (those of the flags and ``check``) build, the counts and ``--beta`` make sense."""
    from mtd_ros.eval.twin_eval import twin_policy
    from mtd_ros.policies.base import PolicySpec
    from mtd_ros.sim.simulation import Simulation

    backend = getattr(args, "backend", "highway")
    check_engine(getattr(args, "engine", "local"), getattr(args, "address", None))
    sim = Simulation(scenario)
    for role, spec in (("policy", args.policy), ("teacher", args.teacher), *(("policy", c) for c in check)):
        if spec and backend == "twin":
            twin_policy(spec, scenario, role)  # refuses one that reads highway-env's state
        elif spec:
            PolicySpec.parse(spec).build(sim)  # a bad name or parameter fails here, not in a worker
    if args.episodes < 1 or args.chunk < 1:
        raise ValueError("--episodes and --chunk must be at least 1")
    if getattr(args, "batch", None) is not None and args.batch < 1:
        raise ValueError(f"--batch must be at least 1, got {args.batch}")
    if not 0.0 <= args.beta <= 1.0 or (args.beta and not args.teacher):
        raise ValueError("--beta is the chance the teacher drives a step: 0..1, and it needs --teacher")
    return {"policy": args.policy, "teacher": args.teacher, "beta": args.beta, "tasks": list(args.tasks),
            "episodes": args.episodes, "seed": args.seed, "chunk": args.chunk, "scenario": scenario.to_dict(),
            "command": command, "backend": backend, "batch": getattr(args, "batch", None)}
