"""Bags -> one offline multi-task dataset, with the task mix, filters and a manifest.

``build`` reads every bag (``read_bag``: checked episodes, refusals by reason),
refuses bags recorded under different scenarios unless asked, filters by outcome
and policy, mixes the tasks (one third each by default, as the paper: every task
keeps as many episodes as the rarest one has, the first ones in bag order) and
packs what is left into a ``Dataset`` whose manifest says where every part came from.
"""

from __future__ import annotations

import json
import sys
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

from tqdm import tqdm

from mtd_ros.bag import bag_files
from mtd_ros.core.provenance import file_sha256
from mtd_ros.core.tasks import OUTCOMES, TASKS
from mtd_ros.data.dataset import Dataset, DatasetError, Episode
from mtd_ros.data.episodes import REASONS, read_bag

MIXES = ("equal", "all")


@dataclass(frozen=True)
class BuildOptions:
    mix: str = "equal"
    """equal: one third per task (each task cut to the rarest one's count); all: keep every episode"""
    outcomes: tuple[str, ...] = OUTCOMES
    """keep only episodes with these outcomes (``("arrived",)``: successful ones only)"""
    policies: tuple[str, ...] = ()
    """keep only episodes driven by these policies (by name); empty: all"""
    tasks: tuple[str, ...] = TASKS
    allow_mixed_scenarios: bool = False
    command: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        if self.mix not in MIXES:
            raise ValueError(f"mix must be one of {', '.join(MIXES)}, got {self.mix!r}")
        bad = sorted(set(self.outcomes) - set(OUTCOMES)) + sorted(set(self.tasks) - set(TASKS))
        if bad:
            raise ValueError(f"unknown outcome(s) or task(s) {bad}; outcomes: {', '.join(OUTCOMES)}; "
                             f"tasks: {', '.join(TASKS)}")


def build(bags: Iterable[str | Path], options: BuildOptions = BuildOptions(), progress: bool = True) -> Dataset:
    bags = [Path(b) for b in bags]
    if not bags:
        raise DatasetError("no bag given")
    kept: list[Episode] = []
    scenarios: list[dict[str, Any]] = []
    refused: Counter = Counter()
    sources, truncated, invalid, policies_seen, code, schemas = [], [], 0, {}, {}, []
    for bag in tqdm(bags, desc="bags", unit="bag", disable=not progress or len(bags) < 2):
        files = bag_files(bag)
        sources.append({"bag": bag.name, "files": [{"name": f.name, "bytes": f.stat().st_size,
                                                     "sha256": file_sha256(f)} for f in files]})
        result = read_bag(bag)
        kept.extend(result.episodes)
        scenarios.extend(result.scenarios)
        refused.update(result.refused)
        truncated.extend(f"{bag.name}/{name}" for name in result.truncated)
        invalid += result.invalid_messages
        policies_seen.update({f"{bag.name}{ns}": info for ns, info in result.policies.items()})
        code = code or result.code
        schemas = schemas or result.schemas
    distinct = [json.loads(s) for s in sorted({json.dumps(s, sort_keys=True) for s in scenarios})]
    if len(distinct) > 1 and not options.allow_mixed_scenarios:
        keys = sorted({k for s in distinct for k in s if len({json.dumps(d.get(k)) for d in distinct}) > 1})
        raise DatasetError(f"the bags were recorded under {len(distinct)} different scenarios (they differ in "
                           f"{', '.join(keys)}); returns are not comparable across them. Build them apart, "
                           "or pass --allow-mixed-scenarios")
    read = len(kept)
    chosen = [e for e in kept if e.outcome in options.outcomes and e.task in options.tasks
              and (not options.policies or e.policy in options.policies)]
    filtered = read - len(chosen)
    if options.mix == "equal" and chosen:
        per_task = {t: [e for e in chosen if e.task == t] for t in options.tasks}
        n = min(len(v) for v in per_task.values())
        keep = {id(e) for episodes in per_task.values() for e in episodes[:n]}
        chosen = [e for e in chosen if id(e) in keep]
    manifest = {
        "sources": sources,
        "scenario": distinct[0] if len(distinct) == 1 else None,
        "scenarios": distinct if len(distinct) > 1 else None,
        "schemas": schemas,
        "code": code,
        "decision_nodes": policies_seen,
        "options": {"mix": options.mix, "outcomes": list(options.outcomes), "policies": list(options.policies),
                    "tasks": list(options.tasks), "allow_mixed_scenarios": options.allow_mixed_scenarios},
        "command": options.command or " ".join(["mtd", *sys.argv[1:]]),
        "read": {"episodes_kept_by_checks": read, "refused": {r: refused.get(r, 0) for r in REASONS},
                 "invalid_messages": invalid, "truncated_files": truncated, "filtered_out": filtered,
                 "dropped_by_mix": read - filtered - len(chosen)},
    }
    return Dataset.from_episodes(chosen, manifest)
