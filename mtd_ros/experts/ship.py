"""Copy trained experts into ``mtd_ros/experts/shipped/`` and write their PROVENANCE.md.

    python -m mtd_ros.experts.ship --task left --source runs/ship/ppo-attention-left/checkpoints/step_20000.json \
        --evaluation runs/eval/ship.json

The shipped JSON keeps the training provenance the run wrote (command, seed, steps,
hyperparameters, scenario, wall time, date, git commit) and gains where it was
copied from and, with ``--evaluation``, its task's row of an ``mtd evaluate --json``
file. PROVENANCE.md is rebuilt from the three shipped JSONs every time.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from mtd_ros.core.tasks import TASKS
from mtd_ros.experts.model import copy_expert, resolve
from mtd_ros.experts.policy import SHIPPED


def evaluation_row(path: str | Path, task: str) -> dict[str, Any]:
    doc = json.loads(Path(path).read_text())
    for label, summary in doc["summary"].items():
        if task in summary:
            row = summary[task]
            return {"command": doc["command"], "episodes": doc["episodes"], "seeds": [doc["seed"], doc["seed"] + doc["episodes"] - 1],
                    "policy": label, "success": row["arrived"]["rate"], "success_ci95": row["arrived"]["ci95"],
                    "crash": row["crashed"]["rate"], "timeout": row["timeout"]["rate"] + row["decision_timeout"]["rate"],
                    "mean_return": row["mean_return"], "mean_length": row["mean_length"]}
    raise ValueError(f"{path} has no row for task {task}")


def _evaluation_lines(e: dict[str, Any]) -> list[str]:
    return [f"- evaluation: {e['episodes']} episodes, seeds {e['seeds'][0]}..{e['seeds'][1]}: "
            f"success {100 * e['success']:.0f} % [95 % CI {100 * e['success_ci95'][0]:.0f}, "
            f"{100 * e['success_ci95'][1]:.0f}], crash {100 * e['crash']:.0f} %, "
            f"timeout {100 * e['timeout']:.0f} %, mean return {e['mean_return']:.2f}",
            f"  (`{e['command']}`)"]


def _twin_provenance(task: str, name: str, c: dict[str, Any]) -> list[str]:
    """An expert of the twin's PPO loop (``mtd_ros.experts.twin_ppo``): its config, and its warm start's origin."""
    t = c["training"]
    lines = [f"## {task}: `{name}` + `{c['weights']}`", "",
             f"- algorithm: {c['algo']} on the array twin (`mtd train-expert --backend twin`), seed {t['seed']}, "
             f"{t['env_steps_done']} env steps ({t['episodes']} episodes) in {t['wall_s']:.0f} s wall "
             f"({t['steps_per_s']} steps/s, {t['n_envs']} twin rows, {t['device']}, shared 2-core CPU), "
             f"started {t['started_utc']}",
             f"- command: `{t['command']}`",
             f"- copied from: `{c.get('shipped_from', '?')}` (run status: {t['status']})",
             f"- code: git {t['git_commit']}",
             f"- config: `{json.dumps(t['config'])}`",
             f"- scenario: `{json.dumps(t['scenario'])}`"]
    init = t.get("init")
    if init:
        lines.append(f"- warm start: `{init['path']}` (weights sha256 {init['weights_sha256'][:16]}), itself "
                     f"trained by `{init['command']}` and copied from `{init['shipped_from']}`")
    if t.get("provenance_note"):
        lines.append(f"- note: {t['provenance_note']}")
    if c.get("evaluation"):
        lines += _evaluation_lines(c["evaluation"])
    return lines


def provenance_markdown(shipped: Path = SHIPPED) -> str:
    lines = ["# Shipped RL experts: provenance", "",
             "Written by `python -m mtd_ros.experts.ship` from the JSON files beside this one; "
             "see docs/experts.md for the report.", ""]
    for task in TASKS:
        p = shipped / f"{task}.json"
        if not p.exists():
            continue
        c = json.loads(p.read_text())
        t = c["training"]
        if t.get("trainer") == "twin_ppo":
            lines += _twin_provenance(task, p.name, c) + [""]
            continue
        lines += [f"## {task}: `{p.name}` + `{c['weights']}`", "",
                  f"- algorithm: {c['algo']}, seed {t['seed']}, {t['env_steps_done']} env steps "
                  f"({t['episodes']} episodes) in {t['wall_s']:.0f} s wall ({t['steps_per_s']} steps/s, "
                  f"{t['n_envs']} env process(es), shared 2-core CPU), started {t['started_utc']}",
                  f"- command: `{t['command']}`",
                  f"- copied from: `{c.get('shipped_from', '?')}` (run status: {t['status']})",
                  f"- code: git {t['git_commit']}, env.py sha256 {t.get('env_py_sha256')}",
                  f"- hyperparameters: `{json.dumps(t['hyperparameters'])}`",
                  f"- scenario: `{json.dumps(t['scenario'])}`"]
        w = t.get("warm_start")
        if w:
            described = "; ".join(
                f"{p['steps']} steps of `{p['teacher']}`"
                + (f" labelling `{p['driver']}` (beta {p['beta']})" if p.get("driver") else "")
                + f", seeds {p['seeds'][0]}..{p['seeds'][1]}, driven success {100 * p['success']:.1f} %"
                for p in w["parts"])
            lines.append(f"- warm start: behaviour cloning ({w['clone_epochs']} epochs, accuracy "
                         f"{100 * w['accuracy']:.1f} %) of demonstrations `{w['path']}`: {described}; then the "
                         f"PPO steps above: {t['env_steps_total']} env steps in all")
        if t.get("provenance_note"):
            lines.append(f"- note: {t['provenance_note']}")
        if c.get("evaluation"):
            lines += _evaluation_lines(c["evaluation"])
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mtd_ros.experts.ship", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", choices=TASKS)
    parser.add_argument("--source", help="exported expert to ship (.json, or a run directory)")
    parser.add_argument("--evaluation", help="mtd evaluate --json file with this task's row")
    args = parser.parse_args(argv)
    if args.task and args.source:
        meta: dict[str, Any] = {"shipped_from": str(resolve(args.source))}
        if args.evaluation:
            meta["evaluation"] = evaluation_row(args.evaluation, args.task)
        print(f"wrote {copy_expert(args.source, SHIPPED / f'{args.task}.json', **meta)}")
    (SHIPPED / "PROVENANCE.md").write_text(provenance_markdown())
    print(f"wrote {SHIPPED / 'PROVENANCE.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
