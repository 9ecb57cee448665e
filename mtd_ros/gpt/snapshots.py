"""What a run keeps to continue or start from: OUT/last/ (model, optimiser, RNG states: ``--resume`` exactly),
and another checkpoint's weights (``--init``)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch

from mtd_ros.gpt import checkpoint
from mtd_ros.gpt.config import RETIRED, TrainConfig, defaults
from mtd_ros.gpt.model import GPT


def resume_changes(saved: dict[str, Any], now: dict[str, Any], cls: type = TrainConfig) -> list[str]:
    """The settings that differ between a saved run and the flags given to resume it. A setting the saved run
    predates counts as its default, one that moved to an experiment's trainer (``RETIRED``) as off; the output
    folder may have moved; data folders compare by where they lead."""
    known = {**RETIRED, **defaults(cls)}
    missing = object()

    def same(k: str) -> bool:
        a, b = saved.get(k, known.get(k, missing)), now.get(k, known.get(k, missing))
        if k == "data":
            return [str(Path(x).resolve()) for x in a] == [str(Path(x).resolve()) for x in b]
        return a == b

    return sorted(k for k in set(now) | set(saved) if k not in ("output", "resume") and not same(k))


def save_last(folder: Path, model: GPT, opt: torch.optim.Optimizer, state: dict[str, Any]) -> None:
    """Model, optimiser and RNG states as safetensors, the rest as JSON; written aside, then swapped in."""
    from safetensors.torch import save_file

    tmp = folder.with_name(folder.name + ".tmp")
    tmp.mkdir(parents=True, exist_ok=True)
    save_file({k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}, str(tmp / "model.safetensors"))
    sd = opt.state_dict()
    tensors = {f"state.{i}.{k}": v.detach().cpu().contiguous() for i, s in sd["state"].items() for k, v in s.items()}
    tensors["rng.torch"] = torch.get_rng_state()
    if torch.cuda.is_available():
        tensors["rng.cuda"] = torch.cuda.get_rng_state()
    save_file(tensors, str(tmp / "optimizer.safetensors"))
    (tmp / "state.json").write_text(json.dumps({**state, "param_groups": sd["param_groups"]}, indent=1) + "\n")
    if folder.exists():
        old = folder.with_name(folder.name + ".old")
        folder.rename(old)
        tmp.rename(folder)
        for f in old.iterdir():
            f.unlink()
        old.rmdir()
    else:
        tmp.rename(folder)


def load_last(folder: Path, model: GPT, opt: torch.optim.Optimizer, device: str) -> dict[str, Any]:
    from safetensors.torch import load_file

    state = json.loads((folder / "state.json").read_text())
    model.load_state_dict(load_file(str(folder / "model.safetensors"), device=device))
    tensors = load_file(str(folder / "optimizer.safetensors"))
    per_param: dict[int, dict[str, torch.Tensor]] = {}
    for key, value in tensors.items():
        if key.startswith("state."):
            _, i, name = key.split(".", 2)
            per_param.setdefault(int(i), {})[name] = value
    opt.load_state_dict({"state": per_param, "param_groups": state["param_groups"]})
    torch.set_rng_state(tensors["rng.torch"])
    if "rng.cuda" in tensors and torch.cuda.is_available():
        torch.cuda.set_rng_state(tensors["rng.cuda"])
    return state


def init_from(model: GPT, path: str) -> dict[str, Any]:
    """Copy a checkpoint's weights into ``model``; its architecture must be the one the flags describe."""
    start = checkpoint.load(path, model_class=type(model))
    ours, theirs = model.config.to_dict(), start.model.config.to_dict()
    differ = [f"{k}: {theirs.get(k)!r} there, {v!r} here" for k, v in ours.items()
              if k != "dropout" and theirs.get(k) != v]
    if differ:
        raise ValueError(f"--init {path}: that model is not the one these flags describe ({'; '.join(differ)}); "
                         "pass the flags it was trained with (its gpt.json 'train' holds them)")
    model.load_state_dict(start.model.state_dict(), strict=True)
    return {"checkpoint": str(start.path), "weights_sha256": start.meta.get("weights_sha256"),
            "step": start.meta.get("step")}
