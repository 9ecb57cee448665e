"""Episodes recorded in-process: the twin of a lockstep collect run, without ROS.

The driving policy chooses the states; a teacher (any policy spec, the oracle
included) labels each of them, exactly as the simulator node's teacher does.
With ``beta`` the teacher's own action is executed instead of the driver's with
that probability (a DAgger round's mixture). What comes out is the same
``Episode`` the bag reader makes, so every learner reads one format.
"""

from __future__ import annotations

from typing import Iterable

import numpy as np
from tqdm import tqdm

from mtd_ros.core.tasks import TASKS
from mtd_ros.data.counterfactual import action_outcomes
from mtd_ros.data.dataset import Episode
from mtd_ros.data.shield import safe_action, shield_outcomes
from mtd_ros.policies.base import PolicySpec
from mtd_ros.policies.teacher import Teacher
from mtd_ros.sim.env import ScenarioConfig
from mtd_ros.sim.simulation import Simulation, episode_plan


def record_episodes(policy: PolicySpec | str, tasks: Iterable[str] = TASKS, episodes: int = 10, seed: int = 0,
                    config: ScenarioConfig | None = None, teacher: PolicySpec | str | None = None,
                    beta: float = 0.0, progress: bool = False,
                    counterfactual: PolicySpec | str | None = None, shield: int | None = None,
                    shielded: bool = False) -> list[Episode]:
    """``episodes`` per task (seeds ``seed..``, as ``episode_plan``) driven by ``policy``, labelled by ``teacher``;
    with ``counterfactual`` every state also gets each action's outcome with that policy continuing
    (``mtd_ros.data.counterfactual``); with ``shield`` (the stop horizon) every state gets its go and stop outcomes
    (``mtd_ros.data.shield``), and with ``shielded`` those outcomes also veto what is executed (``safe_action``
    without taking gaps: the clairvoyant shield; the driver still decides when to go, so the data visit the
    states a shielded driver passes through)."""
    if not 0.0 <= beta <= 1.0:
        raise ValueError(f"beta is a probability, got {beta}")
    if beta and teacher is None:
        raise ValueError("beta mixes in the teacher's actions: give a teacher")
    if shielded and shield is None:
        raise ValueError("shielded gates the executed actions by the shield labels: give a stop horizon (shield)")
    policy = PolicySpec.parse(policy) if isinstance(policy, str) else policy
    sim = Simulation(config or ScenarioConfig())
    driver = policy.build(sim)
    labeller = Teacher(teacher, sim) if teacher is not None else None
    follower = None
    if counterfactual is not None:
        follower = (PolicySpec.parse(counterfactual) if isinstance(counterfactual, str) else counterfactual).build(sim)
    rng = np.random.default_rng(seed)
    plan = episode_plan(tuple(tasks), episodes, seed)
    label = policy.label + (f" labelled by {labeller.name}" if labeller else "")
    out: list[Episode] = []
    for spec in tqdm(plan, desc=label, unit="ep", disable=not progress):
        driver.reset(spec.task, spec.seed)
        if labeller:
            labeller.reset(spec.task, spec.seed)
        obs = sim.start(spec.episode, spec.task, spec.seed)
        rows, actions, labels, rewards, outcomes, gos, stops = [], [], [], [], [], [], []
        while not obs.done:
            rows.append(obs.matrix)
            if follower is not None:
                outcomes.append(action_outcomes(sim, follower))
            if shield is not None:
                go, stop = shield_outcomes(sim, shield)
                gos.append(go)
                stops.append(stop)
            action = int(driver.act(obs))
            if labeller:
                labels.append(labeller.label(obs).action)
                if beta and rng.random() < beta:
                    action = labels[-1]
            if shielded:
                action = safe_action(action, gos[-1], stops[-1], take_gaps=False)
            actions.append(action)
            obs = sim.step(action)
            rewards.append(obs.reward)
        out.append(Episode(spec.task, spec.seed, spec.episode, driver.name, str(obs.outcome),
                           np.asarray(rows, dtype=np.float32), np.asarray(actions, dtype=np.int8),
                           np.asarray(rewards, dtype=np.float32),
                           np.asarray(labels, dtype=np.int8) if labeller else None, "in-process",
                           np.asarray(outcomes, dtype=np.int8) if follower is not None else None,
                           go_outcomes=np.asarray(gos, dtype=np.int8) if shield is not None else None,
                           stop_outcomes=np.asarray(stops, dtype=np.int8) if shield is not None else None))
    return out
