"""``imagined``'s check played on the twin (``mtd_ros.planning.imagine_twin``): its scenes are ``imagine``'s car for
car, its counts highway-env's where the spawns cannot differ, and ``gpt:check=imagined,check_backend=twin`` drives."""

from dataclasses import fields

import numpy as np
import pytest

from mtd_ros.core.scenario import ScenarioConfig
from mtd_ros.core.tasks import OUTCOMES
from mtd_ros.planning import imagine_twin
from mtd_ros.planning.imagine import imagine
from mtd_ros.planning.imagine_twin import TwinFuturesCheck, imagine_futures
from mtd_ros.planning.sampled import TEACHER, imagined_check, template
from mtd_ros.policies.base import PolicyError
from mtd_ros.policies.rule import MapRulePolicy
from mtd_ros.sim.simulation import Simulation
from mtd_ros.twin.export import export_state


def committed(task: str, seed: int, config: ScenarioConfig, count: int) -> list:
    """The first ``count`` (observation, proposal) pairs where the rule's proposal is checked, the rule driving."""
    sim, rule = Simulation(config), MapRulePolicy(**TEACHER, scenario=config)
    check = imagined_check(config)
    rule.reset(task, seed)
    check.reset(task, seed)
    obs, found = sim.start(0, task, seed), []
    while not obs.done and len(found) < count:
        action = int(rule.act(obs))
        if check._matters(obs, action):
            found.append((obs, action))
        obs = sim.step(action)
    assert len(found) == count
    return found


def test_the_twin_scene_is_imagines_scene_car_for_car():
    config = ScenarioConfig()
    sim, rule = Simulation(config), MapRulePolicy(**TEACHER, scenario=config)
    rule.reset("left", 600)
    obs = sim.start(0, "left", 600)
    for _ in range(8):
        seeds = [[600, obs.step, m] for m in range(3)]
        futures, spawns = imagine_futures(obs, seeds, config, slots=24)
        present = np.flatnonzero(obs.matrix[:, 0] >= 0.5)
        for slot, row in enumerate(present):  # the observed cars where the observation says
            x, y, vx, vy, heading = obs.matrix[row, 1:]
            assert np.all(futures.alive[:, slot])
            assert np.all(futures.x[:, slot] == x) and np.all(futures.y[:, slot] == y)
            assert np.all(futures.heading[:, slot] == heading)
            assert np.all(futures.speed[:, slot] == np.hypot(vx, vy))
        assert not futures.alive[:, len(present):].any()
        for k, seed in enumerate(seeds):  # and everything else as imagine builds it from the same seed
            highway = export_state(imagine(obs, seed, template("left", config), config).env, 24)
            for f in fields(highway):
                if f.name != "steps":  # the template's frame counter; the twin row counts decisions
                    assert np.allclose(getattr(highway, f.name)[0], getattr(futures, f.name)[k], equal_nan=True), f.name
        assert len(set(spawns.tolist())) == len(seeds)
        obs = sim.step(int(rule.act(obs)))


@pytest.mark.parametrize("frequency", [5, 15])
def test_without_spawns_the_twin_counts_what_highway_counts(frequency):
    config = ScenarioConfig(spawn_probability=0.0)
    highway = imagined_check(config, futures=4, frequency=frequency, accept=0)
    twin = imagined_check(config, futures=4, frequency=frequency, accept=0, backend="twin")
    assert isinstance(twin, TwinFuturesCheck)
    for check in (highway, twin):
        check.reset("straight", 508)
    counts = []
    for i, (obs, _) in enumerate(committed("straight", 508, config, 3)):
        counts.append(twin.counts(obs))
        assert counts[-1] == highway.counts(obs)
        if i == 0:
            assert twin.counts(obs, hold=True) == highway.counts(obs, hold=True)
    assert len({n for c in counts for n in c}) > 1  # the scenes are neither all crash-free nor all lost


@pytest.mark.slow
def test_the_same_seed_gives_the_same_decision():
    config = ScenarioConfig()
    (obs, proposal), = committed("straight", 508, config, 1)
    decisions = []
    for _ in range(2):
        check = imagined_check(config, futures=64, backend="twin")
        check.reset("straight", 508)
        decisions.append((check(obs, proposal), check.counts(obs), check.checked, check.played))
    assert decisions[0] == decisions[1]
    assert decisions[0][2] == 1 and decisions[0][3] == 64 * 3 + 64 * 3  # every plan, then counts' three actions


def test_the_backend_is_checked():
    with pytest.raises(PolicyError, match="backend is one of highway, twin"):
        imagined_check(None, backend="gpu")
    with pytest.raises(PolicyError, match="workers=1"):
        imagined_check(None, backend="twin", workers=2)


@pytest.mark.slow
def test_gpt_drives_with_its_check_on_the_twin(monkeypatch):
    from mtd_ros.eval.evaluation import evaluate

    played = []
    play = imagine_twin.TwinFuturesCheck.play

    def counted(self, scene, seeds, plans):
        played.append(len(seeds) * len(plans))
        return play(self, scene, seeds, plans)

    monkeypatch.setattr(imagine_twin.TwinFuturesCheck, "play", counted)
    results = evaluate("gpt:check=imagined,check_backend=twin,check_futures=64", ["straight"], episodes=2, seed=900,
                       progress=False)
    assert len(results) == 2 and all(r.outcome in OUTCOMES for r in results)
    assert played and all(n == 64 * 3 for n in played)  # it checked, every plan on 64 futures
