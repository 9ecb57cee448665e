"""PPO on the twin: it learns, a killed run resumes to the same weights, and its expert loads as every expert."""

import csv

import numpy as np
import pytest
import torch

from mtd_ros.core.scenario import ScenarioConfig
from mtd_ros.experts.twin_ppo import PPOConfig, train_twin_ppo

SMALL = {"task": "right", "envs": 16, "rollout": 16, "epochs": 2, "minibatch": 128, "checkpoint_every": 1, "seed": 3}


def weights(folder):
    return torch.load(folder / "checkpoint.pt", weights_only=True)["policy"]


@pytest.mark.slow
def test_a_stopped_run_resumes_to_the_same_weights_and_log(tmp_path):
    cfg = PPOConfig(steps=3 * 16 * 16, **SMALL)
    whole, parts = tmp_path / "whole", tmp_path / "parts"
    train_twin_ppo(cfg, whole, progress=False)
    first = train_twin_ppo(cfg, parts, progress=False, stop_after=1)
    assert first["env_steps_done"] == 256 and "stopped after 1 of 3" in first["status"]
    train_twin_ppo(cfg, parts, progress=False, stop_after=1)
    last = train_twin_ppo(cfg, parts, progress=False)
    assert last["status"] == "done" and last["env_steps_done"] == 3 * 256
    a, b = weights(whole), weights(parts)
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    read = lambda f: [row[:6] for row in csv.reader((f / "curve.csv").open())]
    assert read(whole) == read(parts)


def test_a_resume_with_another_config_is_refused(tmp_path):
    train_twin_ppo(PPOConfig(steps=512, **SMALL), tmp_path, progress=False)
    with pytest.raises(ValueError, match="another config"):
        train_twin_ppo(PPOConfig(steps=512, **{**SMALL, "ent_coef": 0.02}), tmp_path, progress=False)
    with pytest.raises(ValueError, match="another config"):
        train_twin_ppo(PPOConfig(steps=256, **SMALL), tmp_path, progress=False)


@pytest.mark.slow
def test_a_finished_run_given_more_steps_goes_on_as_the_longer_run(tmp_path):
    longer, extended = tmp_path / "longer", tmp_path / "extended"
    train_twin_ppo(PPOConfig(steps=2 * 256, **SMALL), longer, progress=False)
    train_twin_ppo(PPOConfig(steps=256, **SMALL), extended, progress=False)
    doc = train_twin_ppo(PPOConfig(steps=2 * 256, **SMALL), extended, progress=False)
    assert doc["status"] == "done" and doc["env_steps_done"] == 2 * 256
    a, b = weights(longer), weights(extended)
    assert all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.slow
def test_a_short_run_lowers_the_value_loss_and_raises_the_return(tmp_path):
    cfg = PPOConfig(steps=40 * 32 * 32, task="right", envs=32, rollout=32, epochs=4, minibatch=256,
                    checkpoint_every=20, seed=0, learning_rate=1e-3)
    train_twin_ppo(cfg, tmp_path, ScenarioConfig(), progress=False)
    updates = list(csv.DictReader((tmp_path / "updates.csv").open()))
    value_loss = [float(u["value_loss"]) for u in updates]
    assert np.mean(value_loss[-5:]) < np.mean(value_loss[:5])
    curve = list(csv.DictReader((tmp_path / "curve.csv").open()))
    returns = [float(r["return"]) for r in curve]
    third = len(returns) // 3
    assert np.mean(returns[-third:]) > np.mean(returns[:third])


def test_the_expert_and_each_snapshot_load_through_the_expert_policy(tmp_path):
    from mtd_ros.policies.base import make_policy
    from mtd_ros.sim.simulation import Simulation

    train_twin_ppo(PPOConfig(steps=512, **SMALL), tmp_path, progress=False)
    snapshots = sorted(p.name for p in (tmp_path / "checkpoints").glob("*.json"))
    assert snapshots == ["step_256.json", "step_512.json"]
    sim = Simulation()
    obs = sim.start(0, "right", 1)
    probs = []
    for path in (tmp_path / "expert.json", tmp_path / "checkpoints" / "step_512.json"):
        policy = make_policy("expert", right=str(path), tasks="right")
        policy.reset("right", 1)
        assert policy.act(obs) in (0, 1, 2)
        probs.append(policy.action_probs("right", obs.matrix[None]))
    assert np.array_equal(probs[0], probs[1])  # the last snapshot is the exported expert
