"""What each action would have led to: counterfactual outcomes from copies of the simulator.

At a state of a live episode (``mtd dataset record --counterfactual expert``),
from a deep copy of the env, each of the three actions is taken once and a
*continuation* policy drives to the end. The three outcomes share the future traffic (one copy
per action of the same state), so their difference is the action's, not luck's.

Each label reads the true hidden state (the other drivers' styles and
destinations, the spawns to come), but a model fitted to them by cross-entropy
learns ``E[arrive | what it sees, action]``, averaged over what it cannot see:
the value of each action under the continuation policy, a quantity a deployable
policy can act on (one step of policy improvement over the continuation).
"""

from __future__ import annotations

import copy

import numpy as np

from mtd_ros.simulation import Simulation
from mtd_ros.tasks import ACTIONS


def branch(sim: Simulation) -> Simulation:
    """A ``Simulation`` on a deep copy of ``sim``'s live env: stepping it leaves ``sim`` untouched."""
    assert sim.env is not None and sim.spec is not None
    clone = Simulation(sim.config)
    clone.env = copy.deepcopy(sim.env)
    clone._envs = {sim.spec.task: clone.env}
    clone.spec, clone.step_index, clone.ret = sim.spec, sim.step_index, sim.ret
    return clone


def action_outcomes(sim: Simulation, continuation) -> np.ndarray:
    """``(3,)`` int8: 1 where taking that action now and then following ``continuation`` arrives, else 0.

    ``continuation`` is reset at every branch, so a memoryless one (``expert``, ``rule``) continues exactly as it
    would have driven from there."""
    assert sim.spec is not None
    out = np.zeros(len(ACTIONS), np.int8)
    for a in range(len(ACTIONS)):
        clone = branch(sim)
        continuation.reset(sim.spec.task, sim.spec.seed)
        obs = clone.step(a)
        while not obs.done:
            obs = clone.step(int(continuation.act(obs)))
        out[a] = obs.outcome == "arrived"
    return out
