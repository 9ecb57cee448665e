"""How many cars the approach lanes of the other three arms hold, and how fast they drive: the density that
``imagined_variants:unseen`` draws its unseen cars at (``mtd_ros.research.unseen.UNSEEN_DENSITY``, ``UNSEEN_SPEED``).

    .venv/bin/python docs/research/scripts/approach_density.py --task left --episodes 12 --seed 900

The rule with the map (the check's teacher) drives the episodes; at every step, each of the arms 1-3 counts the
cars on its approach lane from 5 m after its start (where highway-env spawns them) to 80 m. Also prints the
share of those cars the ego does not observe. Seeds: tuning (500-999).
"""

from __future__ import annotations

import argparse

import numpy as np

from mtd_ros.planning.sampled import TEACHER
from mtd_ros.policies import make_policy
from mtd_ros.research.sampled_switches import observed_cars
from mtd_ros.sim.simulation import Simulation

FROM, TO = 5.0, 80.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="left")
    parser.add_argument("--episodes", type=int, default=12)
    parser.add_argument("--seed", type=int, default=900)
    args = parser.parse_args()
    counts: list[int] = []
    speeds: list[float] = []
    unseen: list[bool] = []
    for seed in range(args.seed, args.seed + args.episodes):
        sim = Simulation()
        rule = make_policy("rule_map", **TEACHER)
        obs = sim.start(0, args.task, seed)
        rule.reset(args.task, seed)
        while not obs.done:
            env, ego = sim.env, sim.env.vehicle
            seen = {id(v) for v in observed_cars(env.road.vehicles, obs.matrix)}
            for k in (1, 2, 3):
                on = [v for v in env.road.vehicles if v is not ego and v.lane_index[:2] == (f"o{k}", f"ir{k}")]
                on = [v for v in on if FROM <= v.lane.local_coordinates(v.position)[0] <= TO]
                counts.append(len(on))
                speeds += [float(v.speed) for v in on]
                unseen += [id(v) not in seen for v in on]
            obs = sim.step(int(rule.act(obs)))
    print(f"cars on an approach lane ({FROM:g}-{TO:g} m): {np.mean(counts):.2f} an arm, "
          f"{np.mean(counts) / (TO - FROM):.4f} per metre; speed {np.mean(speeds):.2f} +- {np.std(speeds):.2f} m/s; "
          f"not observed: {np.mean(unseen):.3f}")


if __name__ == "__main__":
    main()
