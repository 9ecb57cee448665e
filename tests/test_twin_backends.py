"""The twin as a backend: ``mtd evaluate --backend twin`` and ``mtd dataset record --backend twin``."""

import json

import numpy as np
import pytest

from mtd_ros.cli import main
from mtd_ros.core.scenario import FEATURES, ScenarioConfig
from mtd_ros.core.tasks import ACTIONS, OUTCOMES
from mtd_ros.data.dataset import Dataset
from mtd_ros.data.inprocess import record_episodes
from mtd_ros.data.record import record
from mtd_ros.eval.evaluation import EpisodeResult, evaluate, format_table, summarise
from mtd_ros.eval.twin_eval import play
from mtd_ros.policies.base import PolicyError
from mtd_ros.sim.simulation import Simulation, episode_plan
from mtd_ros.wire.messages import Observation


@pytest.fixture(scope="module")
def rule_on_twin() -> list[EpisodeResult]:
    return evaluate("rule", ["left", "right"], episodes=3, seed=100, backend="twin", batch=6, progress=False)


@pytest.mark.slow
def test_twin_results_do_not_depend_on_the_batch(rule_on_twin):
    for batch in (1, 4):
        assert evaluate("rule", ["left", "right"], episodes=3, seed=100, backend="twin", batch=batch,
                        progress=False) == rule_on_twin
    random = [evaluate("random:seed=2", ["straight"], episodes=3, seed=7, backend="twin", batch=b, progress=False)
              for b in (1, 3)]
    assert random[0] == random[1]


def test_twin_results_are_well_formed_records(rule_on_twin):
    plan = episode_plan(("left", "right"), 3, 100)
    assert [(r.episode, r.task, r.seed) for r in rule_on_twin] == [(s.episode, s.task, s.seed) for s in plan]
    for r in rule_on_twin:
        assert r.outcome in OUTCOMES and r.outcome != "decision_timeout"
        assert r.length == len(r.actions) >= 1 and all(0 <= a < len(ACTIONS) for a in r.actions)
        assert np.isfinite(r.ret) and r.background_crashes >= 0
    table = format_table({"rule": summarise(rule_on_twin)})
    assert "left" in table and "right" in table


def test_the_policy_sees_the_observations_highway_gives():
    seen: list[Observation] = []

    class Keep:
        def __init__(self) -> None:
            self.ret = 0.0

        def start(self, spec) -> None:
            self.ret = 0.0

        def act(self, obs: Observation) -> int:
            seen.append(obs)
            self.ret += obs.reward
            return 2

        def finish(self, obs: Observation, background_crashes: int) -> Observation:
            seen.append(obs)
            return obs

    config = ScenarioConfig()
    last = play(episode_plan(("left",), 1, 3), [Keep()], config)[0]
    assert [o.step for o in seen] == list(range(len(seen))) and seen[-1] is last
    assert last.done and last.outcome in OUTCOMES and not any(o.done for o in seen[:-1])
    assert seen[0].executed is None and all(o.executed == 2 for o in seen[1:])
    assert all(o.features == FEATURES and o.matrix.shape == (config.vehicles_count, len(FEATURES))
               and o.matrix.dtype == np.float64 and o.task == "left" and o.seed == 3 for o in seen)
    assert [o.stamp for o in seen] == pytest.approx([o.step / config.policy_frequency for o in seen])
    Observation.from_doc(seen[1].to_doc())  # a valid message
    first = Simulation(config).start(0, "left", 3)  # highway-env's first observation of the episode
    fields = ("episode", "step", "task", "seed", "features", "reward", "done", "outcome", "stamp", "executed",
              "fallback")
    assert [getattr(seen[0], f) for f in fields] == [getattr(first, f) for f in fields]
    assert seen[0].matrix.shape == first.matrix.shape and np.allclose(seen[0].matrix[0], first.matrix[0], atol=1e-5)


def test_the_oracle_is_refused_on_the_twin_with_a_clear_message(capsys):
    with pytest.raises(PolicyError, match="'oracle' reads highway-env's state.*--backend highway"):
        evaluate("oracle", ["left"], episodes=1, backend="twin", progress=False)
    with pytest.raises(PolicyError, match="teacher 'oracle'"):
        record_episodes("rule", ["left"], 1, 0, teacher="oracle", backend="twin")
    assert main(["evaluate", "--backend", "twin", "--policy", "rule", "oracle", "--episodes", "1", "--quiet"]) == 2
    captured = capsys.readouterr()
    assert "'oracle' reads highway-env's state" in captured.err and "policy" not in captured.out
    with pytest.raises(ValueError, match="unknown backend"):
        evaluate("rule", ["left"], episodes=1, backend="carla", progress=False)


def test_state_labels_are_refused_on_the_twin(tmp_path):
    with pytest.raises(ValueError, match="state labels .* --backend highway"):
        record_episodes("rule", ["left"], 1, 0, labels=[lambda sim: None], backend="twin")
    run = {"policy": "rule", "teacher": None, "beta": 0.0, "tasks": ["left"], "episodes": 1, "seed": 0, "chunk": 1,
           "scenario": ScenarioConfig().to_dict(), "command": "test", "backend": "twin",
           "labels": [{"factory": "mtd_ros.research.shield:shield_labels"}]}
    with pytest.raises(ValueError, match="state labels"):
        record(run, tmp_path / "rec", workers=1, progress=False)
    assert not (tmp_path / "rec").exists()


def test_dataset_record_on_the_twin_writes_a_dataset_the_loader_reads(tmp_path):
    run = {"policy": "random:seed=3", "teacher": "rule", "beta": 0.5, "tasks": ["left", "right"], "episodes": 3,
           "seed": 40, "chunk": 2, "scenario": ScenarioConfig().to_dict(), "command": "test", "backend": "twin",
           "batch": 3}
    out = tmp_path / "rec"
    data = record(run, out, workers=1, progress=False)
    loaded = Dataset.load(out)
    assert loaded.episodes == data.episodes == 6 and loaded.manifest["recorded"]["backend"] == "twin"
    want = record_episodes("random:seed=3", ["left", "right"], 3, 40, teacher="rule", beta=0.5, backend="twin",
                           batch=1)  # one chunk, one row: the same episodes
    got = sorted(loaded.iter_episodes(), key=lambda e: (e.seed, e.task))
    for e, ref in zip(got, sorted(want, key=lambda e: (e.seed, e.task))):
        assert (e.task, e.seed, e.outcome, e.policy) == (ref.task, ref.seed, ref.outcome, ref.policy)
        assert np.array_equal(e.actions, ref.actions) and np.array_equal(e.teacher, ref.teacher)
        assert np.array_equal(e.obs, ref.obs) and np.array_equal(e.rewards, ref.rewards)
        assert e.obs.shape[1:] == (ScenarioConfig().vehicles_count, len(FEATURES)) and len(e.obs) == e.length
        assert e.source.startswith("twin seeds")
    with pytest.raises(ValueError, match="other settings \\(backend\\)"):
        record({**run, "backend": "highway"}, out, workers=1, progress=False)
    evaluated = evaluate("random:seed=3", ["left"], episodes=1, seed=40, backend="twin", progress=False)[0]
    driven = record_episodes("random:seed=3", ["left"], 1, 40, backend="twin")[0]
    assert (driven.outcome, tuple(driven.actions.tolist())) == (evaluated.outcome, evaluated.actions)
    assert driven.ret == pytest.approx(evaluated.ret, abs=1e-4)


def test_mtd_evaluate_on_the_twin_prints_the_table_and_records_the_backend(tmp_path, capsys):
    path = tmp_path / "eval.json"
    assert main(["evaluate", "--backend", "twin", "--policy", "constant:action=1", "--episodes", "2", "--tasks",
                 "left", "--quiet", "--json", str(path)]) == 0
    out = capsys.readouterr().out
    assert "success % [95% CI]" in out and "constant:action=1" in out and " left " in out
    doc = json.loads(path.read_text())
    assert doc["backend"] == "twin" and len(doc["episodes_detail"]["constant:action=1"]) == 2
    assert doc["summary"]["constant:action=1"]["left"]["n"] == 2
