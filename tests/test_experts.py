"""RL experts: the attention extractor, export / load, the task router, mismatch errors, CLI."""

from __future__ import annotations

import csv
import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from mtd_ros.core.features import NORM_FEATURES, normalise, normalised_space
from mtd_ros.core.scenario import FEATURES, ScenarioConfig
from mtd_ros.core.tasks import TASKS
from mtd_ros.experts.attention import EgoAttentionExtractor
from mtd_ros.experts.model import ALGOS, ExpertLoadError, build_network, export, load
from mtd_ros.policies import PolicyError, make_policy
from mtd_ros.wire.messages import Observation

ROOT = Path(__file__).resolve().parents[1]

N = ScenarioConfig().vehicles_count


def physical(rng: np.random.Generator, absent: int = 3, n: int = N) -> np.ndarray:
    """A plausible physical observation matrix: ego in row 0, the last ``absent`` rows empty."""
    m = np.zeros((n, len(FEATURES)))
    m[:, 0] = 1.0
    m[:, 1:3] = rng.uniform(-60, 60, (n, 2))
    m[:, 3:5] = rng.uniform(-10, 10, (n, 2))
    m[:, 5] = rng.uniform(-np.pi, np.pi, n)
    if absent:
        m[-absent:, 0] = 0.0
    return m


def observation(task: str, matrix: np.ndarray) -> Observation:
    return Observation(episode=0, step=0, task=task, seed=0, features=FEATURES, matrix=matrix)


# --- the attention extractor -------------------------------------------------------


def test_attention_extractor_shapes():
    torch.manual_seed(0)
    ex = EgoAttentionExtractor(normalised_space(N))
    obs = torch.as_tensor(np.stack([normalise(physical(np.random.default_rng(i))) for i in range(5)]))
    out = ex(obs)
    assert out.shape == (5, 128) and ex.features_dim == 128
    assert ex.last_attention.shape == (5, 2, N)  # 2 heads, ego query over all rows
    assert torch.allclose(ex.last_attention.sum(-1), torch.ones(5, 2))
    assert sum(p.numel() for p in ex.encoder.parameters()) == len(NORM_FEATURES) * 64 + 64 + 64 * 64 + 64


def test_absent_vehicle_changes_nothing():
    """Whatever an absent row holds, the features (and its attention weight) are the same."""
    torch.manual_seed(0)
    ex = EgoAttentionExtractor(normalised_space(N))
    base = normalise(physical(np.random.default_rng(1), absent=3))
    noisy = base.copy()
    noisy[-3:, 1:] = np.random.default_rng(2).uniform(-5, 5, (3, len(NORM_FEATURES) - 1))  # presence stays 0
    a, b = ex(torch.as_tensor(base[None])), ex(torch.as_tensor(noisy[None]))
    assert torch.equal(a, b)
    assert torch.all(ex.last_attention[0, :, -3:] == 0)
    present = base.copy()
    present[1, 1] += 0.5  # a present vehicle moves: the output must change
    assert not torch.allclose(a, ex(torch.as_tensor(present[None])))


def test_normalisation_is_ego_relative_and_zeroes_absent_rows():
    m = physical(np.random.default_rng(3), absent=2)
    z = normalise(m)
    assert z.shape == (N, len(NORM_FEATURES)) and z.dtype == np.float32
    assert np.all(z[-2:] == 0)
    dx = NORM_FEATURES.index("dx")
    assert z[0, dx] == 0 and np.isclose(z[1, dx], (m[1, 1] - m[0, 1]) / 100, atol=1e-6)
    shifted = m.copy()
    shifted[-2:, 1:] += 1000.0  # junk in absent rows changes nothing
    assert np.array_equal(normalise(shifted), z)


# --- export / load -----------------------------------------------------------------


@pytest.mark.parametrize("algo", ALGOS)
def test_save_load_round_trip_gives_identical_actions(tmp_path, algo):
    torch.manual_seed(1)
    net = build_network(algo, N)
    path = export(net, tmp_path / f"{algo}.json", algo=algo, task="left")
    expert = load(path, vehicles_count=N, task="left")
    rng = np.random.default_rng(0)
    obs = [physical(rng, absent=int(rng.integers(0, N - 1))) for _ in range(40)]
    with torch.no_grad():
        before = [int(net._predict(torch.as_tensor(normalise(m))[None], deterministic=True)[0]) for m in obs]
    assert [expert.act(m) for m in obs] == before
    assert len(set(before)) > 1 or algo == "dqn"  # a random net is not trivially constant


def _fixed_action_expert(tmp_path, task: str, action: int, algo: str = "ppo-attention", **kw):
    """An exported expert that always answers ``action`` (logits biased), for routing tests."""
    net = build_network(algo, kw.pop("vehicles_count", N), **kw)
    with torch.no_grad():
        head = net.action_net if algo != "dqn" else net.q_net.q_net[-1]
        head.weight.zero_()
        head.bias.fill_(-10.0)
        head.bias[action] = 10.0
    return export(net, tmp_path / f"{task}.json", algo=algo, task=task)


def test_router_picks_the_expert_of_the_observation_task(tmp_path):
    for action, task in enumerate(TASKS):
        _fixed_action_expert(tmp_path, task, action, algo="dqn" if task == "straight" else "ppo-attention")
    policy = make_policy("expert", directory=str(tmp_path))
    m = physical(np.random.default_rng(0))
    for action, task in enumerate(TASKS):
        policy.reset(task, 0)
        assert policy.act(observation(task, m)) == action
    # routing is by each observation's task, not by the last reset
    policy.reset("left", 0)
    assert policy.act(observation("right", m)) == 2
    assert "dqn" in policy.name


def test_expert_with_only_some_tasks_refuses_the_others(tmp_path):
    path = _fixed_action_expert(tmp_path, "left", 0)
    policy = make_policy("expert", left=str(path), tasks="left")
    with pytest.raises(PolicyError, match="no expert loaded for task 'right'"):
        policy.act(observation("right", physical(np.random.default_rng(0))))


def test_mismatched_observation_shape_is_refused_clearly(tmp_path):
    path = _fixed_action_expert(tmp_path, "left", 0, vehicles_count=5)
    with pytest.raises(PolicyError, match=r"observation shape mismatch.*5 x 6.*10 x 6"):
        make_policy("expert", left=str(path), tasks="left")
    # and if the env's matrix itself differs from what the model was trained on
    expert = load(path)
    with pytest.raises(ExpertLoadError, match="trained on 5 x 6 observations, got 10 x 6"):
        expert.act(physical(np.random.default_rng(0)))


def test_mismatched_action_count_is_refused_clearly(tmp_path):
    net = build_network("ppo", N, n_actions=5)
    path = export(net, tmp_path / "left.json", algo="ppo", task="left")
    with pytest.raises(PolicyError, match="action count mismatch: the model has 5 actions, the env has 3"):
        make_policy("expert", left=str(path), tasks="left")


def test_weights_that_do_not_fit_and_wrong_task_are_refused(tmp_path):
    path = _fixed_action_expert(tmp_path, "left", 0, algo="ppo")
    other = _fixed_action_expert(tmp_path / "x", "left", 0, algo="ppo-attention")
    other.with_suffix(".safetensors").replace(path.with_suffix(".safetensors"))
    with pytest.raises(ExpertLoadError, match="weights do not fit the ppo architecture"):
        load(path)
    good = _fixed_action_expert(tmp_path / "y", "left", 0)
    with pytest.raises(PolicyError, match="expert for task 'left', given for task 'right'"):
        make_policy("expert", right=str(good), tasks="right")
    with pytest.raises(PolicyError, match="no expert at"):
        make_policy("expert", left=str(tmp_path / "nothing.json"), tasks="left")


# --- training end to end, and the curves plot -------------------------------------


def test_train_writes_a_loadable_expert_and_a_curve(tmp_path):
    from mtd_ros.experts.train import train

    out = tmp_path / "run"
    run = train("right", "ppo-attention", 32, seed=3, out=out, n_envs=1, progress=False,
                overrides={"n_steps": 32, "batch_size": 16, "n_epochs": 1})
    assert run["env_steps_done"] == 32 and run["seed"] == 3 and run["wall_s"] > 0
    for name in ("model.zip", "expert.json", "expert.safetensors", "curve.csv", "run.json"):
        assert (out / name).exists(), name
    with (out / "curve.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert rows and set(rows[0]) == {"env_step", "episode", "return", "length", "outcome", "success", "wall_s"}
    assert json.loads((out / "expert.json").read_text())["training"]["steps"] == 32
    policy = make_policy("expert", right=str(out), tasks="right")
    from mtd_ros.sim.simulation import Simulation

    obs = Simulation().start(0, "right", 7)
    assert policy.act(obs) in (0, 1, 2)


def test_plot_curves_cli(tmp_path):
    from mtd_ros.cli import main

    rng = np.random.default_rng(0)
    for algo in ALGOS:
        for task in TASKS:
            d = tmp_path / f"{algo}-{task}"
            d.mkdir()
            (d / "run.json").write_text(json.dumps({"task": task, "algo": algo, "seed": 0, "steps": 1000}))
            with (d / "curve.csv").open("w") as f:
                f.write("env_step,episode,return,length,outcome,success,wall_s\n")
                for i in range(60):
                    f.write(f"{(i + 1) * 15},{i + 1},{rng.normal():.3f},15,arrived,1,0\n")
    out = tmp_path / "fig.png"
    assert main(["plot", "curves", str(tmp_path), "-o", str(out)]) == 0
    assert out.stat().st_size > 10_000
    assert main(["plot", "curves", str(tmp_path / "empty"), "-o", str(out)]) == 2


def test_train_expert_cli_parses():
    from mtd_ros.cli import build_parser

    args = build_parser().parse_args(["train-expert", "--task", "left", "--algo", "dqn", "--steps", "10",
                                      "--seed", "4", "-o", "x", "--hp", "gamma=0.9"])
    assert (args.task, args.algo, args.steps, args.seed, args.output, args.hp) == ("left", "dqn", 10, 4, "x", ["gamma=0.9"])


def test_shipped_experts_load_route_and_carry_provenance():
    """``make_policy("expert")`` works on a fresh checkout: three PPO-Attention experts ship in the package."""
    from mtd_ros.experts.policy import SHIPPED
    from mtd_ros.sim.simulation import Simulation

    policy = make_policy("expert")
    assert policy.name == "expert" and set(policy.experts) == set(TASKS)
    for task in TASKS:
        config = json.loads((SHIPPED / f"{task}.json").read_text())
        assert config["algo"] == "ppo-attention" and config["task"] == task
        assert {"command", "seed", "env_steps_done", "wall_s", "started_utc", "scenario"} <= set(config["training"])
    assert (SHIPPED / "PROVENANCE.md").exists()
    sim = Simulation()
    obs = sim.start(0, "straight", 1000)
    policy.reset("straight", 1000)
    assert policy.act(obs) in (0, 1, 2)


@pytest.mark.slow
def test_shipped_experts_yield_where_speeding_up_crashes():
    """On report seeds where always-speed-up crashes on left and straight, the shipped experts mostly get through.

    Seeds 1000-1009: speeding up crashes in 9 of the 20 episodes, the shipped experts arrive in 6 of those;
    constant experts, such as the ones PPO finds from scratch at 20K steps, would fail this.
    """
    from mtd_ros.eval.evaluation import evaluate
    from mtd_ros.experts.policy import SHIPPED

    experts = evaluate("expert", tasks=["left", "straight"], episodes=10, seed=1000, progress=False)
    speed_up = evaluate("constant:action=2", tasks=["left", "straight"], episodes=10, seed=1000, progress=False)
    hard = [e for e, s in zip(experts, speed_up) if s.outcome == "crashed"]
    assert len(hard) >= 5
    assert sum(e.outcome == "arrived" for e in hard) > len(hard) / 2
    assert all(len(set(r.actions)) > 1 for r in experts)
    for task in TASKS:
        training = json.loads((SHIPPED / f"{task}.json").read_text())["training"]
        if training.get("trainer") == "twin_ppo":  # PPO on the twin from an earlier expert, kept beside the results
            kept = ROOT / "docs" / "results" / "rl" / "warm_start" / f"{task}.json"
            weights = kept.with_suffix(".safetensors").read_bytes()
            assert training["init"]["weights_sha256"] == hashlib.sha256(weights).hexdigest()
            training = json.loads(kept.read_text())["training"]
        assert training["warm_start"]["teacher"] == "rule"
        assert training["env_steps_total"] == training["warm_start"]["steps"] + training["env_steps_done"]
