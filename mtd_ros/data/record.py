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

import json
import shutil
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

from tqdm import tqdm

from mtd_ros.core.provenance import provenance
from mtd_ros.data.dataset import Dataset, read_manifest

RUN_FILE = "record.json"


def _record_chunk(job: dict[str, Any]) -> str:
    from mtd_ros.data.inprocess import record_episodes
    from mtd_ros.policies.base import set_torch_threads
    from mtd_ros.sim.env import ScenarioConfig

    set_torch_threads(1)
    episodes = record_episodes(job["policy"], job["tasks"], job["episodes"], job["seed"],
                               ScenarioConfig.from_dict(job["scenario"]), job["teacher"], job["beta"],
                               counterfactual=job.get("counterfactual"), shield=job.get("shield"),
                               shielded=bool(job.get("shielded")))
    for e in episodes:
        e.source = f"in-process seeds {job['seed']}..{job['seed'] + job['episodes'] - 1}"
    folder = Path(job["folder"])
    tmp = folder.with_name(folder.name + ".tmp")
    Dataset.from_episodes(episodes, {"recorded": {k: job.get(k) for k in ("policy", "teacher", "beta", "seed",
                                                                          "counterfactual", "shield",
                                                                          "shielded")}}).save(tmp)
    tmp.rename(folder)
    return str(folder)


def record(run: dict[str, Any], output: Path, workers: int, progress: bool = True) -> Dataset:
    """Record (or finish recording) the chunks ``run`` describes, then join them into ``output``."""
    run = json.loads(json.dumps(run))  # as record.json holds it (lists, not tuples)
    chunks_dir = output / "chunks"
    chunks_dir.mkdir(parents=True, exist_ok=True)
    saved = output / RUN_FILE
    if saved.exists():
        before = json.loads(saved.read_text())
        changed = sorted(k for k in run if k not in ("command", "episodes") and before.get(k) != run[k])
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
        with ProcessPoolExecutor(max_workers=max(1, workers)) as pool:
            futures = {pool.submit(_record_chunk, j): j for j in jobs}
            for done in as_completed(futures):
                done.result()
                bar.update(futures[done]["episodes"] * per_episode)
    bar.close()
    parts = [Dataset.load(chunks_dir / f"{k:05d}") for k in range(n_chunks)]
    manifest = {"recorded": dict(run), "scenario": run["scenario"], "command": run.get("command"),
                "chunks": n_chunks, "provenance": provenance(run.get("command"))}
    data = Dataset.from_episodes([e for d in parts for e in d.iter_episodes()], manifest)
    data.save(output)
    return data
