"""Every research plugin builds: each registered research policy, each research command, each research module."""

import importlib
import pkgutil
from importlib.metadata import entry_points

import pytest

import mtd_ros.research
from mtd_ros.cli.main import PLUGIN_GROUP, build_parser
from mtd_ros.policies.base import PolicySpec
from mtd_ros.sim.simulation import Simulation

pytestmark = pytest.mark.research

RESEARCH_POLICIES = sorted(ep.name for ep in entry_points(group="mtd_ros.policies")
                           if ep.value.startswith("mtd_ros.research."))


def test_every_research_module_imports():
    names = [m.name for m in pkgutil.walk_packages(mtd_ros.research.__path__, "mtd_ros.research.")]
    assert names
    for name in names:
        importlib.import_module(name)


def test_research_registers_policies():
    assert RESEARCH_POLICIES, "no policy of mtd_ros.research is registered (pyproject.toml, mtd_ros.policies)"


HEADS = {"gpt_value": dict(value_head=True, rtg_input=False), "gpt_shield": dict(shield_head=True)}
"""The GPT experiments' policies: they need a model with their head (none is shipped), here a tiny one."""


@pytest.mark.parametrize("name", RESEARCH_POLICIES)
def test_every_research_policy_builds_and_decides(name, tmp_path):
    params = {}
    if name in HEADS:
        from test_research_gpt import heads_checkpoint

        params["checkpoint"] = str(heads_checkpoint(tmp_path / "gpt.json", **HEADS[name]))
    sim = Simulation()
    policy = PolicySpec(name, params).build(sim)
    policy.reset("left", 0)
    obs = sim.start(0, "left", 0)
    assert policy.act(obs) in (0, 1, 2)


def test_every_research_command_has_its_help(capsys):
    commands = [ep.name for ep in entry_points(group=PLUGIN_GROUP) if ep.value.startswith("mtd_ros.research.")]
    parser = build_parser()
    for ep in entry_points(group=PLUGIN_GROUP):
        if ep.value.startswith("mtd_ros.research."):
            with pytest.raises(SystemExit) as exit_:
                parser.parse_args([ep.name, "--help"])
            assert exit_.value.code == 0
    assert all(name in capsys.readouterr().out for name in commands)


FIGURES = [  # a research policy as docs/research/ gives its command today -> the committed results it made then
    ("sampled_switches:futures=1,redraw=false", "docs/results/sampled/tuning/sampled_truth_500.json"),
    ("imagined_variants:memory=10,motion=simulated", "docs/results/sampled/tuning/imagined_memory_simulated_500.json"),
    ("rule_map_commit:commit_pet=1", "docs/results/rule/tuning/commit_pet_1.json"),
]


@pytest.mark.slow
@pytest.mark.parametrize("spec,results", FIGURES, ids=[spec for spec, _ in FIGURES])
def test_a_research_figure_reproduces_episode_by_episode(spec, results):
    """The first episode of each task in the committed results, driven again by the research plugin."""
    import json
    from pathlib import Path

    from mtd_ros.eval.evaluation import evaluate

    doc = json.loads((Path(__file__).resolve().parents[1] / results).read_text())
    (episodes,) = doc["episodes_detail"].values()
    first = [e for e in episodes if e["seed"] == doc["seed"]]
    got = evaluate(spec, [e["task"] for e in first], episodes=1, seed=doc["seed"], progress=False)
    assert [(r.task, r.outcome, list(r.actions)) for r in got] == [(e["task"], e["outcome"], e["actions"])
                                                                  for e in first]
