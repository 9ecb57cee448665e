"""How a checked policy decides, step by step: at each step its check runs, in how many futures each plan crashes.

    .venv/bin/python docs/research/scripts/check_trace.py left 563 [--policy imagined:horizon=10]

For one episode of ``--policy`` (``imagined`` with any of its parameters, or ``imagined_variants`` with the variants'), prints at every step where
the check runs: the ego's position against its stop line and its speed, the rule's proposal, the
action taken, and in how many of the step's futures (the ones the check plays) each action crashes
with the rule driving on (slow / cruise / speed up), and each of slow down and speed up held
throughout. Use tuning seeds, never the reported ones.
"""

from __future__ import annotations

import argparse

from mtd_ros.policies.base import PolicySpec
from mtd_ros.sim.simulation import Simulation


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("task")
    parser.add_argument("seed", type=int)
    parser.add_argument("--policy", default="imagined", help="a checked policy spec: imagined[:key=value,...] or imagined_variants[:...]")
    args = parser.parse_args()
    sim = Simulation()
    policy = PolicySpec.parse(args.policy).build(sim)
    rule, check = policy.rule, policy.check
    obs = sim.start(0, args.task, args.seed)
    policy.reset(args.task, args.seed)
    while not obs.done:
        s0, v0 = rule._ego_state(obs.matrix, args.task)
        proposal, checked = int(rule.act(obs)), check.checked
        action = int(policy.act(obs))
        if check.checked > checked:
            then_rule = check.counts(obs, check.scene)  # the check's scene: with a memory's cars
            held = check.counts(obs, check.scene, hold=True)[::2]
            print(f"step {obs.step:2d}: {s0 - rule.route.stop_line:+5.1f} m from the line at {v0:4.1f} m/s, "
                  f"proposal {proposal}, took {action}; crashes of {check.futures}, the rule driving on after "
                  f"slow/cruise/speed up {then_rule}, slow/speed up held {held}", flush=True)
        obs = sim.step(action)
    print(f"{args.task} {args.seed}: {obs.outcome} after {obs.step} steps")


if __name__ == "__main__":
    main()
