"""Warm starts: teacher demonstrations, behaviour cloning, and --warm-start in training."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mtd_ros.core.scenario import FEATURES, ScenarioConfig
from mtd_ros.eval.evaluation import evaluate
from mtd_ros.experts.imitation import Demonstrations, clone, collect, concatenate
from mtd_ros.experts.model import build_network

N = ScenarioConfig().vehicles_count


@pytest.fixture(scope="module")
def demos() -> Demonstrations:
    return collect("constant:action=2", "right", episodes=3, seed=40, progress=False)


def test_collect_keeps_every_step_of_the_teacher(demos: Demonstrations) -> None:
    results = evaluate("constant:action=2", tasks=["right"], episodes=3, seed=40, progress=False)
    assert demos.episode_ends.tolist() == np.cumsum([r.length for r in results]).tolist()
    assert demos.obs.shape == (demos.steps, N, len(FEATURES))
    assert set(demos.actions.tolist()) == {2}
    starts = [0, *demos.episode_ends[:-1]]
    for r, start, end in zip(results, starts, demos.episode_ends):
        assert demos.rewards[start:end].sum() == pytest.approx(r.ret)
    assert demos.meta["success"] == sum(r.outcome == "arrived" for r in results) / 3
    assert demos.meta["seeds"] == [40, 42] and demos.meta["teacher"] == "constant:action=2"


def test_returns_are_discounted_within_each_episode() -> None:
    d = Demonstrations(np.zeros((4, N, len(FEATURES)), np.float32), np.zeros(4, np.int64),
                       np.array([1.0, 2.0, 3.0, 4.0]), np.array([2, 4]), {})
    np.testing.assert_allclose(d.returns(0.5), [1 + 0.5 * 2, 2, 3 + 0.5 * 4, 4])


def test_save_load_round_trip_and_bad_files(demos: Demonstrations, tmp_path) -> None:
    path = demos.save(tmp_path / "d.npz")
    back = Demonstrations.load(path)
    np.testing.assert_array_equal(back.obs, demos.obs)
    np.testing.assert_array_equal(back.actions, demos.actions)
    assert back.meta == json.loads(json.dumps(demos.meta))
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="not a demonstrations file"):
        Demonstrations.load(tmp_path / "junk.npz")


def test_clone_fits_actor_and_critic() -> None:
    import torch

    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    obs = np.zeros((64, N, len(FEATURES)), np.float32)
    obs[:, :, 0] = 1.0
    obs[:, 0, 3] = rng.uniform(0, 12, 64)  # ego speed decides the teacher's action
    actions = (obs[:, 0, 3] > 6).astype(np.int64) * 2
    d = Demonstrations(obs, actions, np.where(actions == 2, 1.0, -1.0), np.arange(1, 65), {})
    policy = build_network("ppo-attention", N)
    stats = clone(policy, d, gamma=0.9, epochs=200, batch_size=64, learning_rate=3e-3, progress=False)
    assert stats["accuracy"] >= 0.95
    assert stats["critic_loss"] < 0.2


def test_warm_start_in_training(demos: Demonstrations, tmp_path) -> None:
    from mtd_ros.experts.train import train

    path = demos.save(tmp_path / "d.npz")
    run = train("right", "ppo-attention", 32, seed=1, out=tmp_path / "run", n_envs=1, progress=False,
                overrides={"n_steps": 32, "batch_size": 16, "n_epochs": 1}, warm_start=path, clone_epochs=3,
                checkpoint_every=32)
    assert run["warm_start"]["steps"] == demos.steps and run["warm_start"]["teacher"] == "constant:action=2"
    assert run["env_steps_total"] == demos.steps + run["env_steps_done"]
    assert [part["steps"] for part in run["warm_start"]["parts"]] == [demos.steps]
    assert (tmp_path / "run" / "checkpoints" / "step_0.json").exists()  # the cloned policy, before PPO
    assert json.loads((tmp_path / "run" / "expert.json").read_text())["training"]["warm_start"]["clone_epochs"] == 3
    with pytest.raises(ValueError, match="not dqn"):
        train("right", "dqn", 32, seed=1, out=tmp_path / "x", n_envs=1, progress=False, warm_start=path)
    with pytest.raises(ValueError, match="task 'right', training 'left'"):
        train("left", "ppo-attention", 32, seed=1, out=tmp_path / "y", n_envs=1, progress=False, warm_start=path)


def test_dagger_round_labels_the_students_states(tmp_path) -> None:
    # the student always slows down, the teacher always speeds up: every label is the teacher's,
    # every step driven is the student's (so the ego never arrives and every episode times out)
    d = collect("constant:action=2", "right", episodes=1, seed=5, student="constant:action=0", beta=0.0,
                progress=False)
    assert set(d.actions.tolist()) == {2}
    assert d.meta["outcomes"] == {"timeout": 1} and d.meta["driver"] == "constant:action=0"
    teacher = collect("constant:action=2", "right", episodes=1, seed=5, progress=False)
    both = concatenate([teacher, d])
    assert both.steps == teacher.steps + d.steps
    assert both.episode_ends.tolist() == [teacher.steps, teacher.steps + d.steps]
    np.testing.assert_array_equal(both.obs[teacher.steps:], d.obs)
    with pytest.raises(ValueError, match="different tasks"):
        concatenate([d, collect("constant:action=2", "left", episodes=1, seed=5, progress=False)])
