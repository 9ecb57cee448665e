"""MTD-GPT: model, checkpoints, training, the policy's rolling context and its fast exact inference."""

from __future__ import annotations

import csv
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from mtd_ros.core.scenario import FEATURES
from mtd_ros.core.tasks import TASKS
from mtd_ros.data.dataset import Dataset
from mtd_ros.data.inprocess import record_episodes
from mtd_ros.gpt import checkpoint
from mtd_ros.gpt.inputs import StateEncoder, state_dim
from mtd_ros.gpt.model import GPT, LAYOUTS, PAPER_PARAMS, PRESETS, START, preset
from mtd_ros.gpt.policy import GPTPolicy
from mtd_ros.gpt.train import TrainConfig, train
from mtd_ros.policies import PolicyError, known_policies, make_policy
from mtd_ros.sim.simulation import Simulation
from mtd_ros.wire.messages import Observation

TINY = dict(n_layer=2, n_embd=32, n_head=2, context=5, dropout=0.0)
V = 10


@pytest.fixture(scope="module")
def dataset_dir(tmp_path_factory) -> Path:
    episodes = record_episodes("constant:action=1", episodes=2, seed=0, teacher="constant:action=2")
    episodes += record_episodes("constant:action=2", episodes=1, seed=3)
    return Dataset.from_episodes(episodes).save(tmp_path_factory.mktemp("data") / "d")


def tiny_checkpoint(path: Path, layout: str = "step", seed: int = 0, **over) -> Path:
    torch.manual_seed(seed)
    dim = state_dim(over.get("inputs", "observation"), V)
    model = GPT(preset("600K", **{**TINY, **over}, layout=layout, state_dim=dim)).eval()
    return checkpoint.save(model, path, preset="600K", vehicles_count=V,
                           meta={"target_returns": {t: 10.0 for t in TASKS},
                                 "return_stats": {t: {"max": 11.0, "p90": 10.5} for t in TASKS}})


def observations(n: int, episode: int = 0, task: str = "left", seed: int = 0) -> list[Observation]:
    rng = np.random.default_rng(seed)
    out = []
    for t in range(n):
        m = rng.normal(size=(V, len(FEATURES))) * [1, 30, 30, 5, 5, 2]
        m[:, 0] = rng.random(V) < 0.8
        m[0, 0] = 1
        out.append(Observation(episode, t, task, seed, FEATURES, m, reward=0.0 if t == 0 else float(rng.normal()),
                               done=False))
    return out


def test_preset_parameter_counts_are_the_papers():
    for name in PRESETS:
        for layout in LAYOUTS:
            n = GPT(preset(name, layout=layout)).num_params()
            assert abs(n / PAPER_PARAMS[name] - 1) < 0.10, (name, layout, n)


@pytest.mark.parametrize("layout", LAYOUTS)
def test_a_later_step_changes_no_earlier_prediction(layout):
    torch.manual_seed(0)
    model = GPT(preset("600K", **{**TINY, "context": 8}, layout=layout)).eval()
    T = 8
    args = [torch.randn(2, T, 110), torch.randn(2, T) * 10, torch.randint(0, 4, (2, T)), torch.arange(T).repeat(2, 1),
            torch.tensor([0, 2])]
    base, _ = model(*args)
    changed = [a.clone() for a in args]
    changed[0][:, 5] += 1.0
    changed[1][:, 5] += 3.0
    changed[2][:, 5] = (changed[2][:, 5] + 1) % 3
    after, _ = model(*changed)
    assert torch.equal(base[:, :5], after[:, :5])
    assert not torch.allclose(base[:, 5:], after[:, 5:])


def test_the_task_input_can_be_switched_off():
    for task_input in (True, False):
        torch.manual_seed(0)
        model = GPT(preset("600K", **TINY, task_input=task_input)).eval()
        args = [torch.randn(1, 4, 110), torch.randn(1, 4), torch.tensor([[START, 0, 1, 2]]), torch.arange(4)[None]]
        a, _ = model(*args, torch.tensor([0]))
        b, _ = model(*args, torch.tensor([2]))
        assert torch.equal(a, b) != task_input


def test_the_previous_action_input_can_be_switched_off(tmp_path):
    for action_input in (True, False):
        torch.manual_seed(0)
        model = GPT(preset("600K", **TINY, action_input=action_input)).eval()
        args = [torch.randn(1, 4, 110), torch.randn(1, 4)]
        a, _ = model(*args, torch.tensor([[START, 0, 1, 2]]), torch.arange(4)[None], torch.tensor([0]))
        b, _ = model(*args, torch.tensor([[START, 2, 2, 0]]), torch.arange(4)[None], torch.tensor([0]))
        assert torch.equal(a, b) != action_input
    with pytest.raises(ValueError, match="step layout"):
        preset("600K", layout="interleaved", action_input=False)
    path = tiny_checkpoint(tmp_path / "gpt.json", action_input=False)
    fast, slow = GPTPolicy(checkpoint=str(path)), GPTPolicy(checkpoint=str(path), fast=False)
    for o in observations(8, seed=3):
        assert fast.act(o) == slow.act(o)
        assert torch.allclose(fast.last_logits, slow.last_logits, atol=1e-5, rtol=0), o.step


@pytest.mark.parametrize("layout", LAYOUTS)
def test_the_timestep_input_can_be_switched_off(tmp_path, layout):
    for time_input in (True, False):
        torch.manual_seed(0)
        model = GPT(preset("600K", **TINY, layout=layout, time_input=time_input)).eval()
        args = [torch.randn(1, 4, 110), torch.randn(1, 4), torch.tensor([[START, 0, 1, 2]])]
        a, _ = model(*args, torch.arange(4)[None], torch.tensor([0]))
        b, _ = model(*args, torch.arange(4)[None] + 7, torch.tensor([0]))
        assert torch.equal(a, b) != time_input
    path = tiny_checkpoint(tmp_path / "gpt.json", layout, time_input=False)
    fast, slow = GPTPolicy(checkpoint=str(path)), GPTPolicy(checkpoint=str(path), fast=False)
    for o in observations(8, seed=4):
        assert fast.act(o) == slow.act(o)
        assert torch.allclose(fast.last_logits, slow.last_logits, atol=1e-5, rtol=0), o.step


def fast_equals_full(fast: GPTPolicy, slow: GPTPolicy) -> None:
    for episode in range(2):
        obs = observations(13, episode=episode, task=TASKS[episode], seed=episode)
        fast.reset(obs[0].task, 0), slow.reset(obs[0].task, 0)
        for o in obs:  # K = 5: steps 5..12 are after the slide
            assert fast.act(o) == slow.act(o)
            assert torch.allclose(fast.last_logits, slow.last_logits, atol=1e-5, rtol=0), o.step
            if episode:  # as mtd-decide does: the slid window's keys and values prepared after each answer
                fast.prepare()
                if o.step % 3 == 0:  # and a fallback action executed now and then
                    fast.observe_executed(0), slow.observe_executed(0)


@pytest.mark.parametrize("layout", LAYOUTS)
def test_fast_path_equals_full_recompute_across_the_slide(tmp_path, layout):
    path = tiny_checkpoint(tmp_path / "gpt.json", layout)
    fast_equals_full(GPTPolicy(checkpoint=str(path)), GPTPolicy(checkpoint=str(path), fast=False))


def test_a_model_that_sees_rule_maps_assessment_decides_from_it_exactly_on_the_fast_path(tmp_path):
    from mtd_ros.policies.rule import ASSESSMENT, MapRulePolicy

    path = tiny_checkpoint(tmp_path / "gpt.json", inputs="observation+rule_map")
    fast, slow = GPTPolicy(checkpoint=str(path)), GPTPolicy(checkpoint=str(path), fast=False)
    sim = Simulation()
    o = sim.start(0, "left", 7)
    for _ in range(8):  # K = 5: across the slide
        assert fast.act(o) == slow.act(o)
        assert torch.allclose(fast.last_logits, slow.last_logits, atol=1e-5, rtol=0)
        last, o = o, sim.step(fast.prev_action)
    state = fast.window[-1][0]
    assert state.shape == (V * 11 + len(ASSESSMENT),)
    assert np.array_equal(state[V * 11:], MapRulePolicy().assess(last.matrix, "left"))
    assert np.array_equal(StateEncoder("observation")(last.matrix, "left"), state[:V * 11])


def test_inputs_name_the_rule_parameters_that_assess_each_step():
    """``observation+rule_map:K=V`` assesses with that rule_map; a parameter it does not take is refused."""
    from mtd_ros.gpt.inputs import rule_params
    from mtd_ros.policies.rule import MapRulePolicy

    sim = Simulation()
    o = sim.start(0, "right", 636)
    for _ in range(6):
        o = sim.step(2)
    tuned = StateEncoder("observation+rule_map:merge_pet=1,lead_angle=60")(o.matrix, "right")
    assert np.array_equal(tuned[V * 11:], MapRulePolicy(merge_pet=1, lead_angle=60).assess(o.matrix, "right"))
    assert not np.array_equal(tuned, StateEncoder("observation+rule_map")(o.matrix, "right"))  # a merge is near
    assert rule_params("observation+rule_map") == {} and rule_params("observation") is None
    assert state_dim("observation+rule_map:merge_pet=1", V) == state_dim("observation+rule_map", V)
    with pytest.raises(ValueError, match="unexpected keyword argument 'speed'"):
        StateEncoder("observation+rule_map:speed=3")
    with pytest.raises(ValueError, match="unknown inputs 'observation:pet=1'"):
        StateEncoder("observation:pet=1")


@pytest.mark.parametrize("layout", LAYOUTS)
def test_a_context_of_one_step_is_exact_too(tmp_path, layout):
    path = tiny_checkpoint(tmp_path / "gpt.json", layout)
    fast, slow = GPTPolicy(checkpoint=str(path), context=1), GPTPolicy(checkpoint=str(path), context=1, fast=False)
    for o in observations(6, seed=5):
        assert fast.act(o) == slow.act(o)
        assert torch.allclose(fast.last_logits, slow.last_logits, atol=1e-5, rtol=0), o.step
        fast.prepare()


def test_the_context_rolls_at_k_resets_per_episode_and_holds_rtg_and_executed_actions(tmp_path):
    policy = GPTPolicy(checkpoint=str(tiny_checkpoint(tmp_path / "gpt.json")), target_left=12.0)
    obs = observations(8)
    policy.reset("left", 0)
    answered, rewards = [], []
    for t, o in enumerate(obs):
        answered.append(policy.act(o))
        rewards.append(o.reward)
        if t == 3:
            policy.observe_executed(0)  # a fallback replaced the answer
            answered[-1] = 0
        states, rtg, prev, steps = zip(*policy.window)
        assert len(policy.window) == min(t + 1, 5)
        assert steps == tuple(range(max(0, t - 4), t + 1))
        assert rtg[-1] == pytest.approx(12.0 - sum(rewards))
        assert prev[-1] == (START if t == 0 else answered[-2])
    assert list(prev) == answered[2:7]
    policy.act(observations(1, episode=1, task="straight")[0])  # a new episode id starts a new context
    assert len(policy.window) == 1 and policy.window[0][1] == 10.0 and policy.window[0][2] == START


def test_targets_come_from_the_checkpoint_or_the_parameters(tmp_path):
    path = str(tiny_checkpoint(tmp_path / "gpt.json"))
    assert GPTPolicy(checkpoint=path).targets == {t: 10.0 for t in TASKS}
    assert GPTPolicy(checkpoint=path, target="max", target_right=3).targets == {"left": 11.0, "straight": 11.0,
                                                                                 "right": 3.0}
    with pytest.raises(PolicyError, match="return statistics"):
        GPTPolicy(checkpoint=path, target="p99")
    with pytest.raises(PolicyError, match="context must be"):
        GPTPolicy(checkpoint=path, context=6)


def test_checkpoint_round_trip_gives_identical_actions(tmp_path):
    path = tiny_checkpoint(tmp_path / "a" / "gpt.json")
    loaded = checkpoint.load(path)
    again = checkpoint.save(loaded.model, tmp_path / "b" / "gpt.json", preset="600K", vehicles_count=V,
                            meta={"target_returns": loaded.target_returns})
    a, b = GPTPolicy(checkpoint=str(path)), GPTPolicy(checkpoint=str(again))
    for o in observations(9):
        assert a.act(o) == b.act(o)
        assert torch.equal(a.last_logits, b.last_logits)


def _corrupt(tmp_path: Path, how: str) -> Path:
    path = tiny_checkpoint(tmp_path / how / "gpt.json")
    weights = path.with_suffix(".safetensors")
    doc = json.loads(path.read_text())
    if how == "truncated":
        weights.write_bytes(weights.read_bytes()[:1000])
    elif how == "not-safetensors":
        weights.write_bytes(b"\x80\x04 a pickle, say" * 10)
    elif how == "bad-json":
        path.write_text(path.read_text()[:50])
    elif how == "unknown-preset":
        doc["preset"] = "9B"
    elif how == "normalisation":
        doc["observation"]["normalisation"] = "raw-v0"
    elif how == "shapes":
        doc["config"]["n_embd"] = 64
    elif how == "unknown-field":
        doc["config"]["flash"] = True
    elif how == "inputs":
        doc["config"]["inputs"] = "observation+rule_map"
    if how in ("unknown-preset", "normalisation", "shapes", "unknown-field", "inputs"):
        path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize("how, words", [
    ("truncated", "not a readable safetensors file"), ("not-safetensors", "not a readable safetensors file"),
    ("bad-json", "not a JSON GPT checkpoint"), ("unknown-preset", "unknown preset '9B'"),
    ("normalisation", "normalisation 'raw-v0'"), ("shapes", "do not fit the model"),
    ("unknown-field", "unknown to this code"), ("inputs", "does not fit inputs 'observation\\+rule_map'"),
])
def test_a_corrupt_or_mismatched_checkpoint_fails_clearly(tmp_path, how, words):
    path = _corrupt(tmp_path, how)
    with pytest.raises(checkpoint.CheckpointError, match=words):
        checkpoint.load(path)
    with pytest.raises(PolicyError, match=words):
        make_policy("gpt", checkpoint=str(path))


def test_a_checkpoint_of_other_vehicles_count_fails_clearly(tmp_path):
    path = tiny_checkpoint(tmp_path / "gpt.json")
    with pytest.raises(checkpoint.CheckpointError, match="vehicles_count=10.*gives 15"):
        checkpoint.load(path, vehicles_count=15)
    policy = GPTPolicy(checkpoint=str(path))
    o = observations(1)[0]
    with pytest.raises(PolicyError, match="vehicles_count=10"):
        policy.act(replace(o, matrix=np.zeros((15, len(FEATURES)))))
    with pytest.raises(checkpoint.CheckpointError, match="no GPT checkpoint"):
        checkpoint.load(tmp_path / "missing.json")


def _config(data: Path, out: Path, **over) -> TrainConfig:
    base = dict(data=[str(data)], output=str(out), preset="600K", n_layer=1, n_embd=32, n_head=2, context=8,
                batch_size=16, steps=40, log_every=10, eval_every=0, checkpoint_every=10, threads=1, device="cpu")
    return TrainConfig(**{**base, **over})


def _log(out: Path) -> list[dict]:
    with open(out / "log.csv") as f:
        return list(csv.DictReader(f))


def test_a_short_training_run_lowers_the_loss_and_writes_a_loadable_checkpoint(dataset_dir, tmp_path):
    run = train(_config(dataset_dir, tmp_path / "run", lr=3e-3), progress=False)
    rows = _log(tmp_path / "run")
    assert [int(r["step"]) for r in rows] == [10, 20, 30, 40]
    assert float(rows[-1]["loss"]) < float(rows[0]["loss"])
    assert rows[0]["action_error"] != ""  # one held-out episode of the nine
    meta = json.loads((tmp_path / "run" / "gpt.json").read_text())
    assert meta["train"]["labels"] == "executed" and meta["data"][0]["manifest_sha256"]
    assert meta["provenance"]["torch_version"] == torch.__version__
    assert set(meta["target_returns"]) == set(TASKS)
    assert run["steps"] == 40
    policy = make_policy("gpt", checkpoint=str(tmp_path / "run"))
    assert policy.config.n_embd == 32


def test_training_with_rule_maps_assessment_records_the_inputs_in_the_checkpoint(dataset_dir, tmp_path):
    train(_config(dataset_dir, tmp_path / "run", inputs="observation+rule_map", steps=10), progress=False)
    loaded = checkpoint.load(tmp_path / "run")
    assert loaded.model.config.inputs == "observation+rule_map"
    assert loaded.model.config.state_dim == state_dim("observation+rule_map", V)
    with pytest.raises(ValueError, match="unknown inputs 'pixels'"):
        TrainConfig(data=[str(dataset_dir)], inputs="pixels")


def test_one_model_per_task_trains_on_its_task_only_and_refuses_the_others(dataset_dir, tmp_path):
    from mtd_ros.gpt.train import Windows

    config = _config(dataset_dir, tmp_path / "right", steps=4, log_every=4, tasks=["right"])
    windows = Windows(Dataset.load(dataset_dir), config)
    episodes = np.concatenate([windows.train_episodes, windows.holdout_episodes])
    assert len(episodes) == 3 and set(windows.task[episodes]) == {TASKS.index("right")}
    train(config, progress=False)
    policy = GPTPolicy(checkpoint=str(tmp_path / "right"))
    assert policy.act(observations(1, task="right")[0]) in (0, 1, 2)
    with pytest.raises(PolicyError, match="trained on the right task.* only, not left: run it with --tasks right"):
        policy.act(observations(1, episode=1, task="left")[0])
    with pytest.raises(ValueError, match="--tasks: give one or more of left, straight, right, got north"):
        _config(dataset_dir, tmp_path / "x", tasks=["north"])


def test_teacher_labels_and_success_only(dataset_dir, tmp_path):
    train(_config(dataset_dir, tmp_path / "t", steps=5, log_every=5, labels="teacher", success_only=True),
          progress=False)
    assert len(_log(tmp_path / "t")) == 1


def test_resume_after_a_stop_continues_the_same_run(dataset_dir, tmp_path):
    train(_config(dataset_dir, tmp_path / "straight", steps=12, checkpoint_every=4, log_every=4), progress=False)
    config = _config(dataset_dir, tmp_path / "resumed", steps=12, checkpoint_every=4, log_every=4)
    assert train(config, progress=False, stop_at=6) == {"stopped_at": 6}
    with pytest.raises(ValueError, match="--resume"):
        train(config, progress=False)
    train(replace(config, resume=True), progress=False)
    a = load_file(str(tmp_path / "straight" / "gpt.safetensors"))
    b = load_file(str(tmp_path / "resumed" / "gpt.safetensors"))
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert [r["loss"] for r in _log(tmp_path / "straight")] == [r["loss"] for r in _log(tmp_path / "resumed")]
    with pytest.raises(ValueError, match="other settings \\(lr\\)"):
        train(replace(config, resume=True, lr=1e-3), progress=False)


def test_resume_accepts_a_moved_run_a_linked_data_folder_and_settings_it_predates(dataset_dir, tmp_path):
    from dataclasses import asdict

    from mtd_ros.gpt.train import resume_changes

    now = {k: v for k, v in asdict(_config(dataset_dir, tmp_path / "a")).items() if k != "resume"}
    (tmp_path / "link").symlink_to(dataset_dir)
    saved = {**now, "output": str(tmp_path / "b"), "data": [str(tmp_path / "link")]}
    del saved["snapshot_every"]  # a run saved before the setting existed: its default
    assert resume_changes(saved, now) == []
    assert resume_changes({**saved, "snapshot_every": 5, "steps": 3}, now) == ["snapshot_every", "steps"]
    retired = {**saved, "value_head": False, "threshold": 0.9}  # an experiment's settings, off: a plain run
    assert resume_changes(retired, now) == []
    assert resume_changes({**retired, "value_head": True}, now) == ["value_head"]


def test_init_starts_from_a_checkpoint_and_refuses_one_of_another_shape(dataset_dir, tmp_path):
    train(_config(dataset_dir, tmp_path / "a", steps=6, log_every=6, lr=3e-3), progress=False)
    frozen = _config(dataset_dir, tmp_path / "b", steps=2, log_every=2, lr=0.0, min_lr=0.0,
                     init=str(tmp_path / "a" / "gpt.json"))
    train(frozen, progress=False)
    a = load_file(str(tmp_path / "a" / "gpt.safetensors"))
    b = load_file(str(tmp_path / "b" / "gpt.safetensors"))
    assert all(torch.equal(a[k], b[k]) for k in a)  # learning rate 0: the start is the init checkpoint itself
    meta = json.loads((tmp_path / "b" / "gpt.json").read_text())
    assert meta["init"]["weights_sha256"] == json.loads((tmp_path / "a" / "gpt.json").read_text())["weights_sha256"]
    with pytest.raises(ValueError, match="--init .*n_embd: 32 there, 16 here"):
        train(replace(frozen, output=str(tmp_path / "c"), n_embd=16), progress=False)


def test_mtd_evaluate_drives_the_gpt(tmp_path, capsys):
    from mtd_ros.cli import main

    path = tiny_checkpoint(tmp_path / "gpt.json")
    assert main(["evaluate", "--policy", f"gpt:checkpoint={path}", "--tasks", "right", "--episodes", "1",
                 "--quiet"]) == 0
    assert "gpt" in capsys.readouterr().out


def test_the_registry_finds_policies_through_entry_points(monkeypatch):
    from importlib.metadata import EntryPoint

    from mtd_ros.policies import base

    assert {"constant", "random", "rule", "oracle", "expert", "gpt"} <= set(known_policies())
    eps = {**base._entry_points(), "third_party": EntryPoint("third_party", "mtd_ros.policies.simple:RandomPolicy",
                                                             base.ENTRY_POINT_GROUP),
           "broken": EntryPoint("broken", "no_such_module_here:Policy", base.ENTRY_POINT_GROUP)}
    monkeypatch.setattr(base, "_entry_points", lambda: eps)
    monkeypatch.setattr(base, "_REGISTRY", dict(base._REGISTRY))
    assert make_policy("third_party", seed=1).act(observations(1)[0]) in (0, 1, 2)
    with pytest.raises(PolicyError, match="no_such_module_here.*failed to import"):
        make_policy("broken")
    with pytest.raises(PolicyError, match="unknown policy 'nope'; known policies: .*gpt"):
        make_policy("nope")


def test_ship_copies_a_checkpoint_with_its_provenance(dataset_dir, tmp_path):
    from mtd_ros.gpt.ship import ship

    train(_config(dataset_dir, tmp_path / "run", steps=3, log_every=3), progress=False, command="mtd train-gpt x")
    shipped = ship(tmp_path / "run", dest=tmp_path / "shipped")
    text = (tmp_path / "shipped" / "PROVENANCE.md").read_text()
    assert "`mtd train-gpt x`" in text and "manifest sha256" in text and "seed 0" in text
    assert make_policy("gpt", checkpoint=str(shipped)).config.n_embd == 32
    assert "the action head (argmax)" in text


@pytest.mark.slow
def test_check_imagined_overrules_the_model_where_an_imagined_future_crashes_and_the_context_holds_it():
    from mtd_ros.sim.simulation import Simulation

    policy = make_policy("gpt", check="imagined")
    sim = Simulation()
    obs = sim.start(0, "left", 604)
    overruled = 0
    while not obs.done:
        action = policy.act(obs)
        overruled += action != int(policy.last_logits[:3].argmax())
        assert policy.prev_action == action  # the context's previous action is the checked one
        obs = sim.step(action)
    assert policy.check.checked > 0 and overruled == policy.check.overruled > 0  # left 604: 8 checks, 1 overrule
    with pytest.raises(PolicyError, match="check must be one of none, imagined"):
        make_policy("gpt", check="sampled")
    for setting in ({"check_workers": 2}, {"check_wait": True}, {"check_styles": False}):
        with pytest.raises(PolicyError, match="settings of a check; give them with check=imagined"):
            make_policy("gpt", **setting)
    with pytest.raises(PolicyError, match="no parameter check_futurs; the check takes check_futures"):
        make_policy("gpt", check="imagined", check_futurs=12)
    with pytest.raises(PolicyError, match="no parameter futures"):
        make_policy("gpt", check="imagined", futures=12)
    assert make_policy("gpt", check="imagined", check_workers=2).check.pool.workers == 2
    tuned = make_policy("gpt", check="imagined", check_futures=12, check_accept=2).check
    assert (tuned.futures, tuned.accept, tuned.horizon) == (12, 2, 6)
    policy.deadline = 12.5  # what a realtime decision node sets: the check's
    assert policy.check.deadline == 12.5
    plain = make_policy("gpt")
    plain.deadline = 12.5
    assert plain.deadline is None  # nothing to cut short
