"""The twin's vector envs: gymnasium's ``TwinVectorEnv`` (same-step autoreset, seeds, infos) and SB3's ``TwinVecEnv``.

Gymnasium 1.4 has no checker for vector envs (``gymnasium.utils.env_checker`` takes one env), so the spaces,
shapes and dtypes are checked here, and the episode statistics against gymnasium's own ``RecordEpisodeStatistics``.
"""

import pickle
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

from mtd_ros.core.features import normalise, normalised_space
from mtd_ros.core.scenario import FEATURES, ScenarioConfig
from mtd_ros.twin.batch import TwinBatch
from mtd_ros.twin.vector import INFO_KEYS, OUTCOME_NAMES, TwinVectorEnv, make_sb3_vec_env

SHORT = ScenarioConfig(duration=4.0)  # a timeout after 4 steps: truncations come quickly


def actions_for(n: int, steps: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 3, size=(steps, n))


def run(env: TwinVectorEnv, seed: int, actions: np.ndarray) -> list:
    """Everything a run returns, step by step."""
    obs, info = env.reset(seed=seed)
    out = [(obs, info)]
    for a in actions:
        out.append(env.step(a))
    return out


def same(a, b) -> None:
    """Two nested results (arrays, dicts, tuples, object arrays) are equal, episode seconds ``t`` aside."""
    if isinstance(a, dict):
        assert sorted(a) == sorted(b)
        for key in a:
            if key != "t":
                same(a[key], b[key])
    elif isinstance(a, (tuple, list)) or (isinstance(a, np.ndarray) and a.dtype == object):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            same(x, y)
    elif a is None:
        assert b is None
    else:
        np.testing.assert_array_equal(a, b)


# --- gymnasium ------------------------------------------------------------------------------


@pytest.mark.parametrize("normalised", [False, True])
def test_spaces_shapes_and_dtypes(normalised):
    c = ScenarioConfig()
    env = TwinVectorEnv(3, normalise=normalised)
    single = normalised_space(c.vehicles_count) if normalised else gym.spaces.Box(
        -np.inf, np.inf, (c.vehicles_count, len(FEATURES)), np.float32)
    assert env.single_observation_space == single
    assert env.single_action_space == gym.spaces.Discrete(3)
    assert env.observation_space.shape == (3, *single.shape)
    assert env.action_space == gym.spaces.MultiDiscrete([3, 3, 3])
    assert env.metadata["autoreset_mode"] == gym.vector.AutoresetMode.SAME_STEP
    obs, info = env.reset(seed=0)
    assert obs.dtype == np.float32 and obs in env.observation_space
    assert sorted(info) == sorted(INFO_KEYS) and all(v.shape == (3,) for v in info.values())
    for a in actions_for(3, 12):
        obs, reward, terminated, truncated, info = env.step(a)
        assert obs.dtype == np.float32 and obs in env.observation_space
        assert reward.shape == (3,) and reward.dtype == np.float64
        assert terminated.dtype == truncated.dtype == np.bool_ and not (terminated & truncated).any()
        for row in obs:
            assert row in env.single_observation_space
        if "final_obs" in info:
            for final in info["final_obs"][info["_final_obs"]]:
                assert final.dtype == np.float32 and final in env.single_observation_space


def test_autoreset_gives_the_final_obs_and_the_next_episodes_first():
    """Each row against a plain ``TwinBatch`` row of the same seeds and actions."""
    n, steps = 3, 30
    env = TwinVectorEnv(n, tasks=["left", "straight", "right"])
    actions = actions_for(n, steps, seed=1)
    obs, _ = env.reset(seed=10)
    ref = [TwinBatch(1, task) for task in env.tasks]
    seeds = [10 + i for i in range(n)]
    for i in range(n):
        np.testing.assert_array_equal(obs[i], ref[i].reset([seeds[i]])[0])
    ends = 0
    for a in actions:
        obs, reward, terminated, _, info = env.step(a)
        for i in range(n):
            r = ref[i].step(a[i:i + 1])
            assert reward[i] == r.reward[0] and terminated[i] == r.terminated[0]
            assert info["outcome"][i] == r.outcome[0] and info["seed"][i] == seeds[i]
            if not (r.terminated[0] or r.truncated[0]):
                assert not info.get("_final_obs", np.zeros(n, bool))[i]
                np.testing.assert_array_equal(obs[i], r.obs[0])
                continue
            ends += 1
            assert info["_final_obs"][i] and info["_final_info"][i] and info["_episode"][i]
            np.testing.assert_array_equal(info["final_obs"][i], r.obs[0])
            assert OUTCOME_NAMES[info["final_info"]["outcome"][i]] in ("arrived", "crashed", "timeout")
            assert info["final_info"]["seed"][i] == seeds[i]
            seeds[i] += n  # the row's next episode: the next seed of its counter
            np.testing.assert_array_equal(obs[i], ref[i].reset([seeds[i]])[0])
        np.testing.assert_array_equal(env.seeds, seeds)
    assert ends >= n  # every row ended at least once


def test_same_seed_same_run_and_other_seed_other_run():
    actions = actions_for(4, 25, seed=2)  # every row ends (and restarts) at least once in 25 steps
    a = run(TwinVectorEnv(4, normalise=True), 7, actions)
    assert np.logical_or.reduce([info["_final_obs"] for *_, info in a[1:] if "_final_obs" in info]).all()
    b = run(TwinVectorEnv(4, normalise=True), 7, actions)
    same(a, b)
    env = TwinVectorEnv(4, normalise=True)
    same(run(env, 7, actions), a)  # again on one env: a reset forgets the old run
    c = run(TwinVectorEnv(4, normalise=True), 8, actions)
    assert not np.array_equal(a[0][0], c[0][0])


def test_seeds_per_row_and_without_a_seed():
    env = TwinVectorEnv(3)
    _, info = env.reset(seed=[5, 50, 500])
    np.testing.assert_array_equal(info["seed"], [5, 50, 500])
    env.reset(seed=3)
    first, _ = env.reset()  # no seed: drawn from np_random, which reset(seed=3) seeded
    env.reset(seed=3)
    again, _ = env.reset()
    np.testing.assert_array_equal(first, again)
    with pytest.raises(ValueError, match="2 seeds for 3 envs"):
        env.reset(seed=[1, 2])
    with pytest.raises(ValueError, match="non-negative"):
        env.reset(seed=-1)


def test_tasks_and_options():
    env = TwinVectorEnv(2, tasks="right")
    assert env.tasks == ["right", "right"]
    env.reset(seed=0, options={"tasks": ["left", "straight"]})
    assert env.tasks == ["left", "straight"]
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"reset_mask": [True, False]})
    with pytest.raises(RuntimeError, match="reset"):
        TwinVectorEnv(2).step(np.zeros(2, int))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="actions"):
        env.step(np.array([0, 3]))


def test_normalised_observations_are_the_experts():
    actions = actions_for(2, 6, seed=3)
    raw = run(TwinVectorEnv(2), 4, actions)
    norm = run(TwinVectorEnv(2, normalise=True), 4, actions)
    np.testing.assert_array_equal(norm[0][0], normalise(raw[0][0]))
    for r, m in zip(raw[1:], norm[1:]):
        np.testing.assert_array_equal(m[0], normalise(r[0]))
        np.testing.assert_array_equal(m[1], r[1])


def test_episode_statistics_match_gymnasiums_wrapper():
    actions = actions_for(3, 20, seed=4)
    ours = TwinVectorEnv(3, config=SHORT)
    theirs = gym.wrappers.vector.RecordEpisodeStatistics(TwinVectorEnv(3, config=SHORT, episode_statistics=False))
    ours.reset(seed=0)
    theirs.reset(seed=0)
    ended = 0
    for a in actions:
        *_, mine = ours.step(a)
        *_, info = theirs.step(a)
        assert ("episode" in mine) == ("episode" in info)
        if "episode" in info:
            ended += mine["_episode"].sum()
            np.testing.assert_array_equal(mine["_episode"], info["_episode"])
            np.testing.assert_allclose(mine["episode"]["r"], info["episode"]["r"])
            np.testing.assert_array_equal(mine["episode"]["l"], info["episode"]["l"])
            assert (mine["episode"]["l"][mine["_episode"]] <= 4).all()
    assert ended >= 6


# --- Stable-Baselines3 ----------------------------------------------------------------------


def test_importing_the_module_imports_neither_sb3_nor_torch():
    code = ("import sys, mtd_ros.twin.vector; "
            "assert not {'stable_baselines3', 'torch'} & set(sys.modules), 'imported SB3 or torch'")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_sb3_vec_env_steps_resets_and_truncates():
    from stable_baselines3.common.vec_env import VecEnv

    from mtd_ros.twin.vector import TwinVecEnv

    venv = make_sb3_vec_env(2, config=SHORT)
    assert isinstance(venv, VecEnv) and isinstance(venv, TwinVecEnv)
    assert pickle.loads(pickle.dumps(TwinVecEnv)) is TwinVecEnv
    assert venv.observation_space == normalised_space(SHORT.vehicles_count)
    assert venv.action_space == gym.spaces.Discrete(3)
    assert venv.seed(3) == [3, 4]
    obs = venv.reset()
    assert obs.shape == (2, SHORT.vehicles_count, 11) and obs.dtype == np.float32
    assert [i["seed"] for i in venv.reset_infos] == [3, 4]
    outcomes = set()
    for k in range(12):
        obs, rewards, dones, infos = venv.step(np.zeros(2, dtype=np.int64))  # SLOWER: a timeout at step 4
        assert obs.shape == (2, SHORT.vehicles_count, 11) and obs.dtype == np.float32
        assert rewards.shape == (2,) and rewards.dtype == np.float32
        assert dones.shape == (2,) and dones.dtype == np.bool_
        assert isinstance(infos, list) and len(infos) == 2
        for i, info in enumerate(infos):
            assert isinstance(info["TimeLimit.truncated"], bool)
            assert info["outcome"] in OUTCOME_NAMES  # a name (None while the episode runs), as highway-env's info
            if not dones[i]:
                assert "terminal_observation" not in info and info["outcome"] is None
                continue
            outcomes.add(info["outcome"])
            final = info["terminal_observation"]
            assert final.shape == obs[i].shape and final.dtype == np.float32
            assert not np.array_equal(final, obs[i])
            assert info["TimeLimit.truncated"] == (info["outcome"] == "timeout")
            assert info["is_success"] == (info["outcome"] == "arrived")
            assert info["episode"]["l"] <= 4 and isinstance(info["episode"]["r"], float)
    assert "timeout" in outcomes and outcomes <= {"arrived", "crashed", "timeout"}


def test_sb3_attributes_methods_and_wrappers():
    from stable_baselines3.common.monitor import Monitor

    venv = make_sb3_vec_env(3, tasks=["left", "straight", "right"])
    venv.seed(0)
    venv.reset()
    assert venv.get_attr("task") == ["left", "straight", "right"]
    assert venv.get_attr("task", indices=[2]) == ["right"]
    assert venv.get_attr("seed") == [0, 1, 2]
    assert venv.get_attr("normalise", indices=1) == [True]
    assert venv.get_attr("render_mode") == [None, None, None]
    assert venv.has_attr("config") and not venv.has_attr("no_such_thing") and not venv.has_attr("_np_random")
    venv.set_attr("task", "left", indices=[1, 2])
    assert venv.get_attr("task") == ["left", "left", "left"]
    with pytest.raises(AttributeError, match="only 'task'"):
        venv.set_attr("seed", 3)
    assert venv.env_method("get_wrapper_attr", "task", indices=0) == ["left"]
    with pytest.raises(AttributeError, match="not envs"):
        venv.env_method("render")
    assert venv.env_is_wrapped(Monitor) == [False, False, False]
    with pytest.raises(NotImplementedError, match="render"):
        venv.get_images()
    venv.close()


def test_ppo_learns_on_the_twin():
    from stable_baselines3 import PPO

    venv = make_sb3_vec_env(2, tasks=["left", "right"], config=SHORT)
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=64)
    assert model.num_timesteps == 64
    assert len(model.ep_info_buffer) > 0  # the episodes' "episode" infos reached SB3's logger
    action, _ = model.predict(venv.reset(), deterministic=True)
    assert action.shape == (2,)
