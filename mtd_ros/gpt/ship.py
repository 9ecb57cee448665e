"""Copy a trained MTD-GPT into ``mtd_ros/gpt/shipped/`` (the ``gpt`` policy's default) and write its PROVENANCE.md.

    python -m mtd_ros.gpt.ship --source runs/gpt [--evaluation runs/eval/gpt.json]

``--source`` is a run folder (its ``gpt.json``), ``runs/gpt/best`` or any checkpoint
JSON. The shipped JSON keeps what training wrote (config, data manifest hashes,
TrainConfig, provenance) and gains where it was copied from and, with
``--evaluation``, the rows of an ``mtd evaluate --json`` file.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any, Callable

from mtd_ros.core.tasks import TASKS
from mtd_ros.gpt.checkpoint import load, resolve
from mtd_ros.gpt.policy import SHIPPED


def evaluation_rows(path: str | Path) -> dict[str, Any]:
    doc = json.loads(Path(path).read_text())
    label, summary = next((k, v) for k, v in doc["summary"].items() if k.startswith("gpt"))
    return {"command": doc["command"], "episodes": doc["episodes"],
            "seeds": [doc["seed"], doc["seed"] + doc["episodes"] - 1], "policy": label,
            "per_task": {t: {"success": r["arrived"]["rate"], "success_ci95": r["arrived"]["ci95"],
                             "crash": r["crashed"]["rate"],
                             "timeout": r["timeout"]["rate"] + r["decision_timeout"]["rate"]}
                         for t, r in summary.items()}}


def ship(source: str | Path, dest: Path = SHIPPED, evaluation: str | Path | None = None,
         decode: dict[str, Any] | None = None, decides_by: str = "the action head (argmax)",
         loader: Callable[[Path], Any] = load) -> Path:
    """Check that ``source`` loads (with ``loader``), copy it to ``dest/gpt.json`` (+ weights) and rewrite
    ``dest/PROVENANCE.md``. ``decode`` (the experiments' models, ``mtd_ros.research``) goes into the shipped meta:
    how its policy decodes by default, with what was chosen on tuning seeds; ``decides_by`` says it in words."""
    src = resolve(source)
    loader(src)
    meta = json.loads(src.read_text())
    if decode is not None:
        meta["decode"] = decode
    dest.mkdir(parents=True, exist_ok=True)
    weights = src.with_name(meta["weights"])
    (dest / "gpt.safetensors").write_bytes(weights.read_bytes())
    meta.update(weights="gpt.safetensors", shipped_from=str(src.resolve()))
    if evaluation:
        meta["evaluation"] = evaluation_rows(evaluation)
    (dest / "gpt.json").write_text(json.dumps(meta, indent=1) + "\n")
    (dest / "PROVENANCE.md").write_text(provenance_markdown(meta, decides_by))
    return dest / "gpt.json"


def provenance_markdown(meta: dict[str, Any], decides_by: str = "the action head (argmax)") -> str:
    t, p = meta.get("train", {}), meta.get("provenance", {})
    c = meta["config"]
    lines = ["# Shipped MTD-GPT: provenance", "",
             "Written by `python -m mtd_ros.gpt.ship` from `gpt.json` beside this file.", "",
             f"- model: preset {meta['preset']} ({c['n_layer']} layers x {c['n_embd']}, {c['n_head']} heads), "
             f"layout {c['layout']}, task input {c['task_input']}, return-to-go input {c.get('rtg_input', True)}, "
             f"outcome head {c.get('value_head', False)}, K = {c['context']}, step {meta.get('step')}",
             f"- shield head {c.get('shield_head', False)}; inputs {c.get('inputs', 'observation')}",
             "- decides by: " + decides_by,
             f"- command: `{p.get('command')}`",
             f"- seed {t.get('seed')}, labels {t.get('labels')}, success only {t.get('success_only')}, "
             f"task mix {t.get('task_mix')}, batch {t.get('batch_size')}, lr {t.get('lr')}",
             f"- code: git {p.get('git_commit')}, mtd-ros {p.get('package_version')}, torch {p.get('torch_version')}, "
             f"trained {p.get('date_utc')}",
             f"- copied from: `{meta.get('shipped_from')}`",
             "- target returns ({}): {}".format(meta.get("target_rule"), ", ".join(
                 f"{task} {meta['target_returns'][task]:.3f}" for task in TASKS)),
             "- data:"]
    lines += [f"  - `{d['path']}`: {d['episodes']} episodes, {d['steps']} steps, manifest sha256 "
              f"{d['manifest_sha256']}" for d in meta.get("data", [])]
    e = meta.get("evaluation")
    if e:
        lines.append(f"- evaluation: {e['episodes']} episodes per task, seeds {e['seeds'][0]}..{e['seeds'][1]} "
                     f"(`{e['command']}`):")
        lines += [f"  - {task}: success {100 * r['success']:.0f} % [95 % CI {100 * r['success_ci95'][0]:.0f}, "
                  f"{100 * r['success_ci95'][1]:.0f}], crash {100 * r['crash']:.0f} %, timeout "
                  f"{100 * r['timeout']:.0f} %" for task, r in e["per_task"].items()]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mtd_ros.gpt.ship", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--source", required=True, help="trained checkpoint: run folder, .../best or a gpt.json")
    parser.add_argument("--evaluation", help="an `mtd evaluate --json` file with the gpt's rows")
    parser.add_argument("--dest", default=str(SHIPPED), help="where to ship it (default: the package's)")
    args = parser.parse_args(argv)
    path = ship(args.source, Path(args.dest), args.evaluation)
    print(f"wrote {path} (+ gpt.safetensors) and {path.with_name('PROVENANCE.md')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
