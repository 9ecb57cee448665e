"""How much the current observation alone tells about the shield labels: a small MLP probe.

    .venv/bin/python docs/research/scripts/shield_probe.py --train runs/data/ds_shield0/chunks/0000{0..9} \
        --test runs/data/ds_shield0/chunks/0001{0,1}

An MLP (two hidden layers of 256, dropout 0.2, AdamW) learns the four shield labels (go; stop after slow down,
cruise, speed up) from the normalised observation (and --history earlier ones) and the task of the --train datasets, and prints every 10 epochs
the Brier score of each label on the --test datasets beside the score of predicting the test base rate. A probe
that barely beats the base rate says the labels are not in the observation at this data size (docs/research/shield.md,
"A learned shield").
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
from torch import nn

from mtd_ros.core.features import normalise
from mtd_ros.data.dataset import Dataset


def labelled(folders: list[str], history: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Inputs (the observation, ``history`` earlier ones of the same episode, zeros before its start, and the
    task) and the four labels of every step with shield labels."""
    xs, ys = [], []
    for folder in folders:
        d = Dataset.load(folder)
        known, a = d.shield_steps(), d.arrays
        task = np.repeat(a["episode_task"], a["episode_length"])
        obs = normalise(a["obs"]).reshape(d.steps, -1)
        t = a["timesteps"].astype(np.int64)
        past = [np.where((t >= k)[:, None], np.roll(obs, k, axis=0), 0.0) for k in range(1, history + 1)]
        x = np.concatenate([obs, *past, np.eye(3)[task]], axis=1)
        xs.append(x[known].astype(np.float32))
        ys.append(np.concatenate([a["go_outcomes"][known, 2:], a["stop_outcomes"][known]], 1).astype(np.float32))
    return torch.from_numpy(np.concatenate(xs)), torch.from_numpy(np.concatenate(ys))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--train", nargs="+", required=True, help="datasets with shield labels to learn from")
    parser.add_argument("--test", nargs="+", required=True, help="datasets with shield labels to score on")
    parser.add_argument("--epochs", type=int, default=60)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--history", type=int, default=0, help="also give it this many earlier observations")
    args = parser.parse_args()
    torch.manual_seed(args.seed)
    torch.set_num_threads(1)
    np.set_printoptions(suppress=True)
    xt, yt = labelled(args.train, args.history)
    xv, yv = labelled(args.test, args.history)
    model = nn.Sequential(nn.Linear(xt.shape[1], 256), nn.ReLU(), nn.Dropout(0.2), nn.Linear(256, 256), nn.ReLU(),
                          nn.Dropout(0.2), nn.Linear(256, yt.shape[1]))
    opt = torch.optim.AdamW(model.parameters(), 1e-3, weight_decay=1e-2)
    base = ((yv.mean(0) - yv) ** 2).mean(0)
    print(f"{len(xt)} training states, {len(xv)} test states; labels: go, stop after slow down / cruise / speed up")
    print(f"base rate Brier: {base.numpy().round(4)}")
    for epoch in range(args.epochs):
        model.train()
        order = torch.randperm(len(xt))
        for i in range(0, len(xt), 128):
            b = order[i:i + 128]
            loss = nn.functional.binary_cross_entropy_with_logits(model(xt[b]), yt[b])
            opt.zero_grad()
            loss.backward()
            opt.step()
        if (epoch + 1) % 10 == 0:
            model.eval()
            with torch.no_grad():
                brier = ((torch.sigmoid(model(xv)) - yv) ** 2).mean(0)
            print(f"epoch {epoch + 1}: Brier {brier.numpy().round(4)}")


if __name__ == "__main__":
    main()
