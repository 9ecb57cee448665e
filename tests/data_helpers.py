"""Bags written from in-process runs, message for message as the stack's nodes write them.

The same documents the simulator, decision node and teacher publish, through
``BagWriter`` (small chunks, so a truncated file still holds complete ones):
fast and deterministic fixtures for the data stage, and bags that can be
damaged on purpose.
"""

from __future__ import annotations

import json
from pathlib import Path

from mtd_ros.bag import BagWriter, WriterOptions, cdr_string
from mtd_ros.core.scenario import ScenarioConfig
from mtd_ros.policies.base import PolicySpec
from mtd_ros.policies.teacher import Teacher
from mtd_ros.sim.simulation import Simulation, episode_plan, start_event
from mtd_ros.wire.messages import action_doc, episode_event_doc, teacher_doc

OBS, ACT, EPI, TEA = "/mtd/observation", "/mtd/action", "/mtd/episode", "/mtd/teacher"


def run_documents(policy: str, tasks: list[str], episodes: int, seed: int, teacher: str | None = None,
                  config: ScenarioConfig | None = None) -> list[tuple[str, dict]]:
    """(topic, document) in the order the stack publishes them."""
    config = config or ScenarioConfig()
    sim = Simulation(config)
    driver = PolicySpec.parse(policy).build(sim)
    labeller = Teacher(teacher, sim) if teacher else None
    out: list[tuple[str, dict]] = []
    for spec in episode_plan(tasks, episodes, seed):
        out.append((EPI, start_event(spec, config, "lockstep", labeller.name if labeller else None)))
        driver.reset(spec.task, spec.seed)
        if labeller:
            labeller.reset(spec.task, spec.seed)
        obs = sim.start(spec.episode, spec.task, spec.seed)
        while True:
            out.append((OBS, obs.to_doc()))
            if obs.done:
                break
            if labeller:
                label = labeller.label(obs)
                out.append((TEA, teacher_doc(obs.episode, obs.step, label.action, labeller.name, 0.0, label.searched)))
            action = int(driver.act(obs))
            out.append((ACT, action_doc(obs.episode, obs.step, action, driver.name, 0.0)))
            obs = sim.step(action)
        out.append((EPI, episode_event_doc("end", spec.episode, spec.task, spec.seed, outcome=obs.outcome,
                                           **{"return": sim.ret}, length=sim.step_index, fallbacks=0)))
    return out


def write_bag(folder: Path, documents: list[tuple[str, dict | str]], chunk_size: int = 4096) -> Path:
    """Write documents (or raw texts) as std_msgs/String CDR messages, one nanosecond apart."""
    with BagWriter(folder, WriterOptions(chunk_size=chunk_size)) as writer:
        for topic in (OBS, ACT, EPI, TEA):
            writer.add_topic(topic)
        for i, (topic, doc) in enumerate(documents):
            text = doc if isinstance(doc, str) else json.dumps(doc, separators=(",", ":"))
            writer.write(topic, cdr_string(text), 1_000_000_000 + i)
    return folder
