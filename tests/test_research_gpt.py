"""The GPT and data experiments of mtd_ros.research (tried, not shipped: docs/research/): each builds, plugs in
through the registry and the ``mtd research`` commands, and does what its log says it did. Moved from test_gpt.py,
test_dataset.py and test_policies.py with their assertions."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from test_gpt import V, fast_equals_full, observations, tiny_checkpoint

from mtd_ros.core.scenario import FEATURES
from mtd_ros.core.tasks import TASKS
from mtd_ros.data.dataset import Dataset, DatasetError, Episode
from mtd_ros.data.inprocess import record_episodes
from mtd_ros.gpt import checkpoint
from mtd_ros.gpt.config import TrainConfig
from mtd_ros.gpt.model import GPT, preset
from mtd_ros.gpt.policy import GPTPolicy
from mtd_ros.policies import PolicyError, known_policies, make_policy
from mtd_ros.research.heads import HeadsConfig, HeadsGPT, load
from mtd_ros.research.outcome_head import OutcomeHeadConfig, train_outcome_head
from mtd_ros.research.soft_labels import SoftLabelsConfig, train_soft_labels
from mtd_ros.sim.simulation import Simulation
from mtd_ros.wire.messages import Observation

pytestmark = pytest.mark.research

RESEARCH_POLICIES = ("explore", "gpt_value", "gpt_shield")
TINY = dict(n_layer=2, n_embd=32, n_head=2, context=5, dropout=0.0)


@pytest.fixture(scope="module")
def dataset_dir(tmp_path_factory) -> Path:
    episodes = record_episodes("constant:action=1", episodes=2, seed=0, teacher="constant:action=2")
    episodes += record_episodes("constant:action=2", episodes=1, seed=3)
    return Dataset.from_episodes(episodes).save(tmp_path_factory.mktemp("data") / "d")


def heads_checkpoint(path: Path, layout: str = "step", seed: int = 0, **over) -> Path:
    """A tiny ``HeadsGPT`` checkpoint (``value_head`` / ``shield_head`` in ``over``)."""
    torch.manual_seed(seed)
    model = HeadsGPT(HeadsConfig(**{**preset("600K", **TINY, layout=layout).to_dict(), **over})).eval()
    return checkpoint.save(model, path, preset="600K", vehicles_count=V,
                           meta={"target_returns": {t: 10.0 for t in TASKS},
                                 "return_stats": {t: {"max": 11.0, "p90": 10.5} for t in TASKS}})


def _config(data: Path, out: Path, cls: type = TrainConfig, **over) -> TrainConfig:
    base = dict(data=[str(data)], output=str(out), preset="600K", n_layer=1, n_embd=32, n_head=2, context=8,
                batch_size=16, steps=40, log_every=10, eval_every=0, checkpoint_every=10, threads=1, device="cpu")
    return cls(**{**base, **over})


def _episode(task: str, length: int, outcome: str = "arrived", seed: int = 0) -> Episode:
    rng = np.random.default_rng(seed)
    return Episode(task, seed, seed, "expert", outcome, rng.normal(size=(length, 10, 6)).astype(np.float32),
                   rng.integers(0, 3, length), rng.normal(size=length).astype(np.float32), None, "bag_a")


# ---- every research plugin builds --------------------------------------------


def test_every_research_policy_is_registered_and_builds(tmp_path):
    assert set(RESEARCH_POLICIES) <= set(known_policies())
    built = {"explore": make_policy("explore", base="constant"),
             "gpt_value": make_policy("gpt_value", checkpoint=str(heads_checkpoint(
                 tmp_path / "v.json", value_head=True, rtg_input=False))),
             "gpt_shield": make_policy("gpt_shield", checkpoint=str(heads_checkpoint(
                 tmp_path / "s.json", shield_head=True)))}
    o = observations(1, task="right")[0]
    for name in RESEARCH_POLICIES:
        assert built[name].act(o) in (0, 1, 2), name


def test_the_research_commands_hook_into_mtd(capsys):
    from mtd_ros.cli import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command")
    research = sub.choices["research"]
    commands = next(a for a in research._actions if a.dest == "research_command").choices
    assert {"record", "labels", "train-outcome-head", "train-counterfactual", "train-shield", "train-soft-labels",
            "shield-check", "ship-outcome-head", "ship-shield"} <= set(commands)


def test_a_research_recording_without_its_labels_fails_before_any_worker(tmp_path):
    bad = subprocess.run([sys.executable, "-m", "mtd_ros.cli", "research", "record", "--policy", "rule", "--shielded",
                          "--episodes", "1", "--seed", "0", "-o", str(tmp_path / "y")], capture_output=True, text=True)
    assert bad.returncode == 2 and "--shielded" in bad.stderr and not (tmp_path / "y").exists()


def test_a_heads_checkpoint_with_its_heads_off_loads_in_the_core_and_drives_the_same(tmp_path):
    """Older checkpoints hold value_head / shield_head false: the core drops them and builds the same model."""
    path = heads_checkpoint(tmp_path / "h.json")
    assert json.loads(path.read_text())["config"]["value_head"] is False
    core, research = GPTPolicy(checkpoint=str(path)), make_policy("gpt", checkpoint=str(path))
    assert type(core.model) is GPT and core.config == research.config
    plain = GPT(preset("600K", **TINY))
    assert set(plain.state_dict()) == set(load(path).model.state_dict())


@pytest.mark.parametrize("layout, value_head, shield_head",
                         [("step", True, False), ("step", True, True), ("interleaved", False, True)])
def test_fast_path_equals_full_recompute_with_the_extra_heads(tmp_path, layout, value_head, shield_head):
    path = heads_checkpoint(tmp_path / "gpt.json", layout, value_head=value_head, rtg_input=not value_head,
                            shield_head=shield_head)
    name = "gpt_value" if value_head else "gpt_shield"
    fast_equals_full(make_policy(name, checkpoint=str(path)), make_policy(name, checkpoint=str(path), fast=False))


# ---- the outcome head, counterfactual targets, the shield, soft labels (from test_gpt.py) ----


@pytest.mark.slow
def test_the_outcome_head_learns_which_action_arrives_and_decides_by_it(tmp_path):
    """Episodes that speed up arrive and episodes that slow down time out: the head must learn to tell them."""
    episodes = record_episodes("constant:action=2", tasks=["right"], episodes=4, seed=2)
    episodes += record_episodes("constant:action=0", tasks=["right"], episodes=4, seed=2)
    assert {e.outcome for e in episodes[:4]} == {"arrived"} and "arrived" not in {e.outcome for e in episodes[4:]}
    data = Dataset.from_episodes(episodes).save(tmp_path / "d")
    with pytest.raises(ValueError, match="--no-rtg-input"):
        _config(data, tmp_path / "bad", cls=OutcomeHeadConfig)
    train_outcome_head(_config(data, tmp_path / "v", cls=OutcomeHeadConfig, steps=60, lr=3e-3, holdout=0.0,
                               rtg_input=False, margin=0.1, snapshot_every=30), progress=False)
    assert sorted(p.name for p in (tmp_path / "v" / "steps").iterdir()) == ["30", "60"]
    assert load(tmp_path / "v" / "steps" / "30").meta["step"] == 30
    meta = json.loads((tmp_path / "v" / "gpt.json").read_text())
    assert meta["decode"] == {"rule": "value", "margin": 0.1} and meta["config"]["value_head"]
    policy = make_policy("gpt_value", checkpoint=str(tmp_path / "v"))
    assert (policy.decode, policy.margin) == ("value", 0.1)
    obs = record_episodes("constant:action=1", tasks=["right"], episodes=1, seed=50)[0]
    o = Observation(0, 0, "right", 50, FEATURES, obs.obs[0].astype(np.float64), reward=0.0, done=False)
    policy.act(o)
    arrive = torch.sigmoid(policy.last_logits[3:])
    assert arrive[2] > arrive[0] + 0.3  # speeding up arrives, slowing down does not
    assert make_policy("gpt_value", checkpoint=str(tmp_path / "v"), decode="policy").decode == "policy"
    product = make_policy("gpt_value", checkpoint=str(tmp_path / "v"), decode="product")
    chosen, logits = product.act(o), product.last_logits
    assert chosen == int((torch.softmax(logits[:3], 0) * torch.sigmoid(logits[3:])).argmax())
    # the action head alone picks 0, the outcome head alone 1, their product 2
    assert product._choose(np.array([2.0, 0.0, 1.5, -3.0, 3.0, 2.0], np.float32)) == 2
    with pytest.raises(PolicyError, match="outcome head"):
        make_policy("gpt_value", checkpoint=str(tiny_checkpoint(tmp_path / "plain.json")), decode="value")
    with pytest.raises(PolicyError, match="decode"):
        make_policy("gpt_value", checkpoint=str(tmp_path / "v"), decode="greedy")
    with pytest.raises(PolicyError, match="the outcome head: drive it with `gpt_value.*research.outcome_head"):
        make_policy("gpt", checkpoint=str(tmp_path / "v"))  # the core refuses it, naming the experiment


def test_the_outcome_head_learns_counterfactual_outcomes_the_episodes_never_showed(tmp_path):
    """Every episode speeds up and arrives; only the counterfactual rows say that slowing down would not have (and
    that cruising would have): the head trained on them must tell the actions apart."""
    from mtd_ros.gpt.model import IGNORE
    from mtd_ros.research.counterfactual import (
        CounterfactualConfig,
        CounterfactualWindows,
        train_counterfactual,
        value_targets,
    )

    episodes = record_episodes("constant:action=2", tasks=["right"], episodes=4, seed=2)
    assert {e.outcome for e in episodes} == {"arrived"}
    for e in episodes:
        e.action_outcomes = np.tile(np.array([0, 1, 1], np.int8), (e.length, 1))
    data = Dataset.from_episodes(episodes + [replace(episodes[0], action_outcomes=None)])
    targets = value_targets(data, "both")
    n = episodes[0].length
    assert targets[:n].tolist() == [[0, 1, 1]] * n
    assert targets[-n:].tolist() == [[-1, -1, 1]] * n  # the last episode has no rows: its own outcome only
    assert (value_targets(data, "counterfactual")[-n:] == -1).all()
    assert (value_targets(data, "outcome")[:n] == [-1, -1, 1]).all()
    with pytest.raises(ValueError, match="no action_outcomes"):
        value_targets(Dataset.from_episodes([replace(episodes[0], action_outcomes=None)]), "counterfactual")
    folder = data.save(tmp_path / "d")
    windows = CounterfactualWindows(data, _config(folder, tmp_path / "w", cls=CounterfactualConfig, rtg_input=False,
                                                  holdout=0.0, counterfactual_share=1.0),
                                    step_targets={"value_targets": targets})
    batch = windows.sample(np.random.default_rng(0), 16)
    assert ((batch["value_targets"] >= 0).all(-1) | (batch["targets"] == IGNORE)).all()  # every window from a row
    o = Observation(0, 0, "right", 2, FEATURES, episodes[0].obs[0].astype(np.float64), reward=0.0, done=False)
    train_counterfactual(_config(folder, tmp_path / "v", cls=CounterfactualConfig, steps=60, lr=3e-3, holdout=0.0,
                                 rtg_input=False, value_targets="counterfactual", counterfactual_share=0.5),
                         progress=False)
    policy = make_policy("gpt_value", checkpoint=str(tmp_path / "v"))
    policy.act(o)
    arrive = torch.sigmoid(policy.last_logits[3:])
    assert arrive[1] > arrive[0] + 0.3 and arrive[2] > arrive[0] + 0.3


def test_the_shield_head_learns_go_and_stop_chances_and_decodes_by_them(tmp_path):
    """Labels that depend on the state: in the first half of each episode going arrives and stopping is hit, in
    the second half the reverse. The head must learn it from the labels alone (every episode executes cruise),
    and decode=shield must act on it."""
    from mtd_ros.core.tasks import CRUISE, SLOW_DOWN, SPEED_UP
    from mtd_ros.research.shield import ShieldConfig, train_shield

    episodes = record_episodes("constant:action=1", tasks=["right"], episodes=4, seed=2)
    for e in episodes:
        early = (np.arange(e.length) < e.length // 2)[:, None].astype(np.int8)
        e.go_outcomes = np.concatenate([np.full((e.length, 2), -1, np.int8), early], axis=1)
        e.stop_outcomes = np.tile(1 - early, (1, 3))
    data = Dataset.from_episodes(episodes).save(tmp_path / "d")
    plain = Dataset.from_episodes([replace(e, go_outcomes=None, stop_outcomes=None) for e in episodes])
    with pytest.raises(ValueError, match="no shield labels"):
        train_shield(_config(plain.save(tmp_path / "plain"), tmp_path / "bad", cls=ShieldConfig), progress=False)
    train_shield(_config(data, tmp_path / "s", cls=ShieldConfig, steps=80, lr=3e-3, holdout=0.0, threshold=0.8),
                 progress=False)
    meta = json.loads((tmp_path / "s" / "gpt.json").read_text())
    assert meta["decode"] == {"rule": "shield", "threshold": 0.8} and meta["config"]["shield_head"]
    policy = make_policy("gpt_shield", checkpoint=str(tmp_path / "s"))
    assert (policy.threshold, policy.take_gaps) == (0.8, True)
    e = episodes[0]
    probs = []
    for t in range(e.length):
        o = Observation(0, t, "right", 2, FEATURES, e.obs[t].astype(np.float64),
                        reward=0.0 if t == 0 else float(e.rewards[t - 1]), done=False)
        chosen = policy.act(o)
        policy.observe_executed(int(e.actions[t]))  # the recorded drive stays in the context
        p = torch.sigmoid(policy.last_logits[3:7]).numpy()  # go, then the three stops
        probs.append(p)
        if p[0] >= 0.8:
            assert chosen == SPEED_UP  # a gap the shield trusts is taken
        elif p[1 + int(policy.last_logits[:3].argmax())] < 0.8 and (p[1:] >= 0.8).any():
            assert chosen == SLOW_DOWN or p[1 + chosen] >= 0.8
    probs = np.array(probs)
    half = e.length // 2
    assert probs[:half - 1, 0].mean() > probs[half + 1:, 0].mean() + 0.3
    assert probs[half + 1:, 1:].mean() > probs[:half - 1, 1:].mean() + 0.3
    from mtd_ros.research.shield_check import (
        format_reliability,
        reliability,
        shield_predictions,
    )

    half = e.length // 2

    predicted, labels = shield_predictions(policy, Dataset.load(data))
    n = sum(x.length for x in episodes)
    assert predicted.shape == labels.shape == (n, 4)
    assert labels[: e.length, 0].tolist() == (np.arange(e.length) < half).tolist()
    assert np.allclose(predicted[: e.length], probs, atol=1e-5)  # the replay is the policy, step by step
    assert sum(r["count"] for r in reliability(predicted[:, 0], labels[:, 0])) == n
    assert "stop after cruise" in format_reliability("d", predicted, labels)
    assert "Brier score" in format_reliability("d", predicted, labels)
    with pytest.raises(ValueError, match="no shield head"):
        shield_predictions(make_policy("gpt", checkpoint=str(tiny_checkpoint(tmp_path / "p.json"))),
                           Dataset.load(data))
    veto = make_policy("gpt_shield", checkpoint=str(tmp_path / "s"), take_gaps=False)
    logits = np.array([0, 5, 0, 5, 5, 5, 5], np.float32)  # the head says cruise; going and every stop are safe
    assert veto.take_gaps is False and veto._choose(logits) == CRUISE
    assert policy._choose(logits) == SPEED_UP
    assert policy._choose(np.array([0, 0, 5, -5, 5, -5, -5], np.float32)) == SLOW_DOWN  # speeding up: no way out
    with pytest.raises(PolicyError, match="shield head"):
        make_policy("gpt_shield", checkpoint=str(tiny_checkpoint(tmp_path / "plain.json")))
    with pytest.raises(PolicyError, match="threshold"):
        make_policy("gpt_shield", checkpoint=str(tmp_path / "s"), threshold=1.5)
    with pytest.raises(PolicyError, match="a shield head: drive it with `gpt_shield"):
        make_policy("gpt", checkpoint=str(tmp_path / "s"))
    from mtd_ros.research.shield import ship_shield

    shipped = ship_shield(tmp_path / "s", dest=tmp_path / "shipped", threshold=0.95)
    assert make_policy("gpt_shield", checkpoint=str(shipped)).threshold == 0.95
    assert "the shield (threshold 0.95)" in (tmp_path / "shipped" / "PROVENANCE.md").read_text()


def test_soft_labels_learn_the_teachers_probabilities(dataset_dir, tmp_path):
    probs = np.array([0.7, 0.2, 0.1], np.float32)
    episodes = [replace(e, teacher=np.zeros(e.length, np.int8), teacher_probs=np.tile(probs, (e.length, 1)))
                for e in Dataset.load(dataset_dir).iter_episodes()]
    Dataset.from_episodes(episodes).save(tmp_path / "d")
    train_soft_labels(_config(tmp_path / "d", tmp_path / "run", cls=SoftLabelsConfig, steps=80, log_every=40,
                              lr=3e-3, labels="teacher"), progress=False)
    policy = GPTPolicy(checkpoint=str(tmp_path / "run"))
    policy.act(observations(1)[0])
    assert np.allclose(torch.softmax(policy.last_logits[:3], 0).numpy(), probs, atol=0.08)
    with pytest.raises(ValueError, match="no teacher action probabilities"):
        train_soft_labels(_config(dataset_dir, tmp_path / "x", cls=SoftLabelsConfig, labels="teacher"), progress=False)
    with pytest.raises(ValueError, match="--labels teacher"):
        train_soft_labels(_config(tmp_path / "d", tmp_path / "y", cls=SoftLabelsConfig), progress=False)


# ---- the labels on copies of the simulator (from test_dataset.py), explore (from test_policies.py) ----


@pytest.mark.slow
def test_counterfactual_outcomes_branch_on_copies_and_agree_with_the_episode(tmp_path):
    """The driver is also the continuation, so the executed action's counterfactual outcome is the episode's own;
    branching never touches the live episode; the array round-trips and mixes with data that lacks it."""
    from mtd_ros.data.dataset import NO_OUTCOME
    from mtd_ros.data.inprocess import labels_from_spec, record_episodes
    from mtd_ros.research.counterfactual import counterfactual_labels

    plain = record_episodes("rule", ["right"], 1, 7)[0]
    got = record_episodes("rule", ["right"], 1, 7, labels=[labels_from_spec(counterfactual_labels("rule"))])[0]
    assert np.array_equal(got.obs, plain.obs) and np.array_equal(got.actions, plain.actions)
    assert got.action_outcomes.shape == (got.length, 3)
    assert (got.action_outcomes[np.arange(got.length), got.actions] == (got.outcome == "arrived")).all()
    data = Dataset.from_episodes([got, _episode("left", 4)])
    assert data.counts()["counterfactual_steps"] == got.length
    data.save(tmp_path / "d")
    back = Dataset.load(tmp_path / "d")
    assert np.array_equal(back.episode(0).action_outcomes, got.action_outcomes)
    assert back.episode(1).action_outcomes is None
    assert (back.arrays["action_outcomes"][got.length:] == NO_OUTCOME).all()
    assert "action_outcomes" not in Dataset.from_episodes([_episode("left", 4)]).arrays
    back.arrays["action_outcomes"][0, 0] = 5
    with pytest.raises(DatasetError, match="action_outcomes"):
        back.check()


def test_counterfactual_summary_counts_where_the_action_matters_and_who_chose_a_losing_one():
    from mtd_ros.research.counterfactual import (
        counterfactual_summary,
        format_counterfactual,
    )

    e = _episode("left", 4)
    e.actions = np.array([0, 0, 0, 2], np.int8)
    e.teacher = np.array([1, 1, 0, 2], np.int8)
    e.action_outcomes = np.array([[1, 1, 1], [0, 0, 0], [0, 1, 1], [1, 0, 0]], np.int8)
    table = counterfactual_summary(Dataset.from_episodes([e, _episode("right", 3)]))
    assert list(table) == ["left"]  # the right episode has no outcomes
    assert table["left"] == {"steps": 4, "all_arrive": 0.25, "none_arrives": 0.25, "action_matters": 0.5,
                             "executed_fails": 0.5, "teacher_fails": 0.5}
    assert "left" in format_counterfactual("d", table)


def test_shield_labels_are_what_the_live_episode_would_do_and_leave_it_untouched(tmp_path):
    """The go outcome of speed up is the outcome of speeding up throughout from there, on the live episode
    itself; every branch leaves the live episode as it was; the arrays round-trip and are checked."""
    from mtd_ros.core.tasks import SLOW_DOWN, SPEED_UP
    from mtd_ros.data.inprocess import labels_from_spec, record_episodes
    from mtd_ros.research.shield import shield_labels, shield_outcomes

    sim = Simulation()
    obs = sim.start(0, "left", 11)
    for _ in range(3):
        obs = sim.step(1)
    before = (sim.step_index, sim.ret, obs.matrix.copy())
    go, stop = shield_outcomes(sim)
    assert (sim.step_index, sim.ret) == before[:2] and sim.outcome is None
    assert stop[SLOW_DOWN] == 1  # slowing down from the approach stops before the line: never hit
    while not (o := sim.step(SPEED_UP)).done:
        pass
    assert go[SPEED_UP] == (o.outcome == "arrived")

    got = record_episodes("constant:action=1", ["right"], 1, 7, labels=[labels_from_spec(shield_labels(4))])[0]
    plain = record_episodes("constant:action=1", ["right"], 1, 7)[0]
    assert np.array_equal(got.actions, plain.actions)
    assert got.go_outcomes.shape == got.stop_outcomes.shape == (got.length, 3)
    data = Dataset.from_episodes([got, _episode("left", 4)])
    assert data.counts()["shield_steps"] == got.length
    back = Dataset.load(data.save(tmp_path / "d"))
    assert np.array_equal(back.episode(0).go_outcomes, got.go_outcomes) and back.episode(1).stop_outcomes is None
    back.arrays["stop_outcomes"][0, 1] = 3
    with pytest.raises(DatasetError, match="stop_outcomes"):
        back.check()


@pytest.mark.slow
def test_a_shielded_recording_executes_only_actions_that_keep_a_way_out():
    from mtd_ros.data.inprocess import labels_from_spec, record_episodes
    from mtd_ros.research.shield import ShieldLabels, shield_labels

    with pytest.raises(ValueError, match="stop horizon"):
        ShieldLabels(Simulation(), horizon=0)
    raw = record_episodes("constant:action=2", ["left"], 3, 20, labels=[labels_from_spec(shield_labels(8))])
    shielded = record_episodes("constant:action=2", ["left"], 3, 20, labels=[labels_from_spec(shield_labels(8, True))])
    for e in shielded:
        idx = np.arange(e.length)
        safe = (e.go_outcomes[idx, e.actions] == 1) | (e.stop_outcomes[idx, e.actions] == 1)
        some = ((e.go_outcomes == 1) | (e.stop_outcomes == 1)).any(1)
        assert (safe | ~some).all()
    assert sum(e.outcome == "crashed" for e in shielded) <= sum(e.outcome == "crashed" for e in raw)


def test_safe_action_takes_gaps_keeps_a_way_out_and_falls_back_to_the_best_chance():
    from mtd_ros.research.shield import safe_action

    g = np.array
    assert safe_action(1, g([0, 0, 1]), g([1, 1, 0])) == 2  # a gap: taken
    assert safe_action(1, g([0, 0, 1]), g([1, 1, 0]), take_gaps=False) == 1  # cruise can still stop
    assert safe_action(2, g([0, 0, 0]), g([1, 1, 0])) == 0  # speeding up is unsafe: the slowest safe stop
    assert safe_action(0, g([0, 1, 0]), g([0, 0, 0])) == 1  # committed: the one action that arrives
    assert safe_action(0, g([0.2, 0.5, 0.4]), g([0.1, 0.3, 0.6]), threshold=0.9) == 2  # none clears: best chance
    assert safe_action(1, g([0.95, 0.95, 0.8]), g([0, 0, 0]), threshold=0.9) == 1
    assert safe_action(1, g([-1, -1, 0]), g([0, 0, 0])) == 2  # unknown go entries never count
    assert safe_action(1, g([np.nan, np.nan, 0.2]), g([0.3, 0.1, 0.0]), threshold=0.9) == 0


def test_shield_summary_counts_states_without_a_way_out_and_unsafe_choices():
    from mtd_ros.research.shield import format_shield, shield_summary

    e = _episode("left", 4)
    e.actions = np.array([2, 2, 0, 2], np.int8)
    e.teacher = np.array([2, 0, 0, 1], np.int8)
    e.go_outcomes = np.array([[-1, -1, 1], [-1, -1, 0], [-1, -1, 0], [-1, -1, 1]], np.int8)
    e.stop_outcomes = np.array([[1, 1, 0], [1, 0, 0], [0, 0, 0], [0, 0, 0]], np.int8)
    table = shield_summary(Dataset.from_episodes([e, _episode("right", 3)]))
    assert list(table) == ["left"]
    assert table["left"] == {"steps": 4, "no_way_out": 0.25, "go_now_arrives": 0.5, "executed_unsafe": 0.25,
                             "teacher_unsafe": 0.25}
    assert "no way out" in format_shield("d", table)


def test_explore_holds_another_action_now_and_then_and_is_seeded_per_episode():
    sim = Simulation()
    runs = []
    for _ in range(2):
        policy = make_policy("explore", base="constant", epsilon=0.3, hold=3, seed=1)
        policy.reset("left", 7)
        obs = sim.start(0, "left", 7)
        actions = []
        for _ in range(30):
            actions.append(policy.act(obs))
            assert 0 <= policy.left <= 2  # a deviation holds 1..3 steps
        runs.append(actions)
    assert runs[0] == runs[1]
    assert 2 in runs[0] and set(runs[0]) - {2}  # the base's speed up, and deviations from it
    never = make_policy("explore", base="constant", epsilon=0.0)
    assert all(never.act(obs) == 2 for _ in range(10))
    with pytest.raises(PolicyError, match="deployable"):
        make_policy("explore", base="oracle")
