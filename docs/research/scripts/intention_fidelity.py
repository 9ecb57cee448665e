"""How well ``mtd_ros.research.intentions`` tells each car's style and turn, against the real ones.

    .venv/bin/python docs/research/scripts/intention_fidelity.py --task left --episodes 12 --seed 700

``imagined`` (``--drive``) drives the episodes on the real simulator; an ``Intentions`` runs beside it on every
observation. At each step every observed car is matched (by position) to the real car, whose style and destination
the simulator knows. Printed, by how many consecutive steps the belief has seen the car: the mean probability the
belief gives the real style, and (for the cars still on their approach lane) the real turn, beside what the prior
gives them, and how often the belief's most likely style and turn are the real ones. Seeds: tuning (500-999).
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np
from imagined_fidelity import drive_parser, drive_policy

from mtd_ros.core.scenario import FEATURES, STYLES
from mtd_ros.research.intentions import believer, prior
from mtd_ros.sim.simulation import Simulation

X, Y = FEATURES.index("x"), FEATURES.index("y")


def real_turn(car) -> int | None:
    """The turn (0..2: to arm origin + 1 + turn) of a real car on its approach lane, from its route."""
    origin = int(car.lane_index[0][1:])
    destination = next((int(lane[1][1:]) for lane in reversed(car.route or []) if lane[1].startswith("o")), None)
    return None if destination is None else (destination - origin - 1) % 4


def main() -> None:
    parser = drive_parser(__doc__)
    parser.add_argument("--speed-noise", type=float, default=0.3)
    parser.add_argument("--position-noise", type=float, default=0.5)
    args = parser.parse_args()
    style_p: dict[int, list[tuple[float, float, bool]]] = defaultdict(list)
    turn_p: dict[int, list[tuple[float, float, bool]]] = defaultdict(list)
    for seed in range(args.seed, args.seed + args.episodes):
        sim = Simulation()
        policy = drive_policy(args.drive, sim)
        intentions = believer(sim.config, speed_noise=args.speed_noise, position_noise=args.position_noise)
        base = prior(sim.config.style_weights)
        obs = sim.start(0, args.task, seed)
        policy.reset(args.task, seed)
        seen: dict[int, int] = {}
        while not obs.done:
            beliefs = intentions(obs)
            vehicles = sim.env.road.vehicles
            now: dict[int, int] = {}
            for r in range(1, len(obs.matrix)):
                if obs.matrix[r, 0] < 0.5:
                    continue
                car = min(vehicles[1:], key=lambda v: float(np.linalg.norm(v.position - obs.matrix[r, [X, Y]])))
                if np.linalg.norm(car.position - obs.matrix[r, [X, Y]]) > 1e-3:
                    continue
                steps = now[id(car)] = seen.get(id(car), 0) + 1
                style = list(STYLES).index(car.style)
                marginal = beliefs[r].sum(axis=1)
                style_p[min(steps, 6)].append((marginal[style], base.sum(axis=1)[style],
                                               int(np.argmax(marginal)) == style))
                if car.lane_index[0].startswith("o") and (turn := real_turn(car)) is not None:
                    turns = beliefs[r].sum(axis=0)
                    turn_p[min(steps, 6)].append((turns[turn], base.sum(axis=0)[turn], int(np.argmax(turns)) == turn))
            seen = now
            obs = sim.step(policy.act(obs))
    print(f"intentions speed_noise={args.speed_noise:g},position_noise={args.position_noise:g}: {args.episodes} "
          f"{args.task} episodes from seed {args.seed}, driven by imagined:{args.drive}")
    for name, table in (("style", style_p), ("turn (on the approach lane)", turn_p)):
        print(f"  {name}: steps seen, cars, p(real) belief / prior, most likely is real")
        for steps in sorted(table):
            values = np.array(table[steps], dtype=float)
            print(f"    {steps}{'+' if steps == 6 else ' '}  {len(values):5d}  {values[:, 0].mean():.3f} / "
                  f"{values[:, 1].mean():.3f}  {values[:, 2].mean():.2f}")


if __name__ == "__main__":
    main()
