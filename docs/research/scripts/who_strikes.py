"""Where the check's proposal really crashes, which car strikes the ego: one the ego observes at the decision,
one it does not observe, or one not yet spawned.

    .venv/bin/python docs/research/scripts/who_strikes.py --task left --episodes 12 --seed 700

``imagined`` (``--drive``, as ``docs/research/scripts/imagined_fidelity.py`` drives) drives the episodes. At every step where its
check runs, the rule's proposal is played once on a copy of the simulator as it is (the truth, as in
``imagined_fidelity.py``), the rule driving on for the check's horizon; where it crashes, the car nearest the
ego at the crash is traced back to the decision's step. Each such crash is then played again on a copy without
the cars the ego does not observe (everything else as it is): does it still crash? Seeds: tuning (500-999).
"""

from __future__ import annotations

from collections import Counter

import numpy as np
from imagined_fidelity import drive_parser, drive_policy

from mtd_ros.research.sampled_switches import observed_branch, observed_cars
from mtd_ros.sim.simulation import Simulation


def play(sim: Simulation, action: int, check) -> object:
    """``action``, then the check's rule for its horizon, on ``sim``: the last observation."""
    played = sim.step(action)
    for _ in range(check.horizon):
        if played.done:
            break
        played = sim.step(int(check.rule.act(played)))
    return played


def main() -> None:
    parser = drive_parser(__doc__)
    args = parser.parse_args()
    kinds: Counter[str] = Counter()
    states = remains = 0
    for seed in range(args.seed, args.seed + args.episodes):
        sim = Simulation()
        policy = drive_policy(args.drive, sim)
        check = policy.check
        obs = sim.start(0, args.task, seed)
        policy.reset(args.task, seed)
        while not obs.done:
            proposal = int(policy.rule.act(obs))
            if check._matters(obs, proposal):
                states += 1
                seen = {id(v) for v in observed_cars(sim.env.road.vehicles, obs.matrix)}
                truth = sim.branch()
                origin = {id(copy): id(v) for v, copy in zip(sim.env.road.vehicles, truth.env.road.vehicles)}
                played = play(truth, proposal, check)
                if played.outcome == "crashed":
                    remains += play(observed_branch(sim, obs.matrix), proposal, check).outcome == "crashed"
                    ego = truth.env.vehicle
                    car = min((v for v in truth.env.road.vehicles if v is not ego),
                              key=lambda v: float(np.linalg.norm(v.position - ego.position)))
                    was = origin.get(id(car))
                    kind = "not yet spawned" if was is None else "observed" if was in seen else "not observed"
                    kinds[kind] += 1
                    print(f"seed {seed} step {obs.step}: struck by a car {kind} at the decision, on "
                          f"{car.lane_index[0]} -> {car.lane_index[1]} at the crash", flush=True)
            obs = sim.step(policy.act(obs))
    crashes = sum(kinds.values())
    print(f"{states} checked states; the proposal really crashes at {crashes}: "
          + ", ".join(f"{n} by a car {kind}" for kind, n in kinds.most_common()))
    print(f"without the cars the ego does not observe, it still crashes at {remains} of the {crashes}")


if __name__ == "__main__":
    main()
