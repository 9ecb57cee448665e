"""The batch itself: episodes that depend on their seed only, resets by row, clear errors, no highway-env."""

import subprocess
import sys

import numpy as np
import pytest

from mtd_ros.core.scenario import ScenarioConfig
from mtd_ros.twin.batch import OUTCOME_NAMES, TwinBatch


def play(batch: TwinBatch, rows: list[int], actions_seed: int = 0, steps: int = 12) -> list[np.ndarray]:
    rng = np.random.default_rng(actions_seed)
    out = []
    for _ in range(steps):
        result = batch.step(rng.integers(0, 3, batch.batch))
        out.append(result.obs[rows].copy())
    return out


def test_an_episode_depends_on_its_seed_not_on_its_batch():
    alone = TwinBatch(1, "left")
    alone.reset([42])
    crowd = TwinBatch(5, ["right", "left", "straight", "left", "right"])
    crowd.reset([1, 42, 3, 4, 5])
    rng = np.random.default_rng(9)
    for _ in range(15):
        a = int(rng.integers(3))
        mine = alone.step([a])
        actions = rng.integers(0, 3, 5)
        actions[1] = a
        theirs = crowd.step(actions)
        assert np.array_equal(mine.obs[0], theirs.obs[1])
        assert mine.reward[0] == theirs.reward[1] and mine.outcome[0] == theirs.outcome[1]


def test_resetting_some_rows_leaves_the_others_running():
    batch = TwinBatch(3, "straight")
    batch.reset([10, 11, 12])
    batch.step([1, 1, 1])
    before = batch.state.take(np.array([0, 2]))
    first = batch.reset([99], rows=[1])
    after = batch.state.take(np.array([0, 2]))
    assert np.array_equal(before.x, after.x) and np.array_equal(before.speed, after.speed)
    fresh = TwinBatch(1, "straight")
    assert np.array_equal(first, fresh.reset([99]))


def test_every_episode_ends_with_an_outcome_and_a_bounded_length():
    config = ScenarioConfig(duration=20.0)
    batch = TwinBatch(16, "left", config)
    batch.reset(np.arange(16))
    rng = np.random.default_rng(1)
    for _ in range(20):
        batch.step(rng.integers(0, 3, 16))
    assert {OUTCOME_NAMES[o] for o in batch.outcome} <= {"arrived", "crashed", "timeout"}
    assert (batch.outcome > 0).all()


def test_observation_has_highway_envs_layout():
    batch = TwinBatch(2, "left")
    obs = batch.reset([0, 1])
    assert obs.shape == (2, 10, 6) and obs.dtype == np.float32
    assert (obs[:, 0, 0] == 1).all()
    assert np.allclose(obs[:, 0, 1:3], [[2.0, 71.0]] * 2)  # the ego 60 m before the stop line (y = 11 m)
    present = obs[..., 0] > 0
    assert (obs[~present] == 0).all()


def test_bad_arguments_say_what_to_fix():
    with pytest.raises(ValueError, match="unknown task"):
        TwinBatch(1, "uturn")
    with pytest.raises(ValueError, match="2 tasks for a batch of 3"):
        TwinBatch(3, ["left", "right"])
    batch = TwinBatch(2, "left")
    batch.reset([0, 1])
    with pytest.raises(ValueError, match="actions must be 2 integers"):
        batch.step([0, 3])
    with pytest.raises(ValueError, match="seeds for"):
        batch.reset([1, 2, 3])
    with pytest.raises(ValueError, match="slots"):
        TwinBatch(1, "left", ScenarioConfig(initial_vehicles=40)).reset([0])


def test_the_twin_runs_without_highway_env():
    code = ("import sys, numpy as np; from mtd_ros.twin.batch import TwinBatch; b = TwinBatch(2, 'left'); "
            "b.reset([0, 1]); b.step([1, 2]); assert 'highway_env' not in sys.modules, 'highway_env imported'")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_a_prepared_episode_is_the_episode_set_up_alone():
    alone = TwinBatch(2, "right")
    first = alone.reset([5, 6])
    ahead = TwinBatch(2, "right")
    ahead.prepare([6, 5, 7], [2, 2, 2])
    assert ahead.is_prepared(2, 7) and ahead.is_prepared(2, 5)
    assert np.array_equal(ahead.reset([5, 6]), first)
    assert not ahead.is_prepared(2, 5) and ahead.is_prepared(2, 7)
    rng = np.random.default_rng(3)
    for _ in range(12):
        actions = rng.integers(0, 3, 2)
        assert np.array_equal(alone.step(actions).obs, ahead.step(actions).obs)
