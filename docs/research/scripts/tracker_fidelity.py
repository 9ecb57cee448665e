"""How well a tracker (``mtd_ros.research.memory``) holds the cars that left the observation, against the real ones.

    .venv/bin/python docs/research/scripts/tracker_fidelity.py --task left --episodes 12 --seed 700

``imagined`` (``--drive``) drives the episodes on the real simulator; a ``Memory`` (``--memory`` seconds,
``--motion``) runs beside it on every observation. At each step where the observation is full, the cars that a
perfect tracker would hold are those observed earlier in the episode, not in this observation, on an approach or
junction lane (``o*`` or ``ir*``) and still on the road. Each kept car is matched to the nearest of them within
``--within`` metres. Printed: how many of the real ones the tracker holds (recall), how many of its cars are real
(the rest are phantoms, by the lane they are kept on), and the matched cars' errors in position and speed.
Seeds: tuning (500-999).
"""

from __future__ import annotations

from collections import Counter

import numpy as np
from imagined_fidelity import drive_parser, drive_policy

from mtd_ros.core.scenario import FEATURES
from mtd_ros.research.memory import MOTIONS, tracker
from mtd_ros.research.sampled_switches import observed_cars
from mtd_ros.sim.simulation import Simulation

X, Y, VX, VY = (FEATURES.index(name) for name in ("x", "y", "vx", "vy"))


def main() -> None:
    parser = drive_parser(__doc__)
    parser.add_argument("--memory", type=float, default=10.0, help="seconds the tracker keeps a car")
    parser.add_argument("--motion", default="constant", choices=MOTIONS, help="how the tracker moves its cars")
    parser.add_argument("--within", type=float, default=5.0, help="[m] a kept car this near a real one is it")
    args = parser.parse_args()
    real = held = kept = 0
    phantoms: Counter[str] = Counter()
    errors: list[tuple[float, float]] = []
    for seed in range(args.seed, args.seed + args.episodes):
        sim = Simulation()
        policy = drive_policy(args.drive, sim)
        memory = tracker(sim.config, args.memory, args.motion)
        memory.reset()
        sighted: dict[int, object] = {}
        obs = sim.start(0, args.task, seed)
        policy.reset(args.task, seed)
        while not obs.done:
            scene = memory(obs)
            vehicles = sim.env.road.vehicles
            seen = observed_cars(vehicles, obs.matrix)
            if obs.matrix[:, 0].min() > 0.5:
                ids = {id(v) for v in seen}
                truth = [v for v in vehicles if id(v) in sighted and id(v) not in ids
                         and v.lane_index[0].startswith(("o", "ir"))]
                rows = scene.matrix[len(obs.matrix):]
                real, kept = real + len(truth), kept + len(rows)
                free = list(truth)
                for row in rows:
                    near = [v for v in free if np.linalg.norm(v.position - row[[X, Y]]) < args.within]
                    if not near:
                        lane = sim.env.road.network.get_closest_lane_index(row[[X, Y]].astype(float))
                        phantoms[f"{lane[0]} -> {lane[1]}"[:9]] += 1
                        continue
                    car = min(near, key=lambda v: float(np.linalg.norm(v.position - row[[X, Y]])))
                    free.remove(car)
                    held += 1
                    errors.append((float(np.linalg.norm(car.position - row[[X, Y]])),
                                   float(np.hypot(row[VX], row[VY]) - car.speed)))
            sighted.update((id(v), v) for v in seen)
            obs = sim.step(policy.act(obs))
    error = np.array(errors).reshape(-1, 2)
    print(f"tracker memory={args.memory:g},motion={args.motion}: over the full observations of {args.episodes} "
          f"{args.task} episodes from seed {args.seed}")
    print(f"  real cars a perfect tracker holds: {real}; the tracker holds {held} ({held / max(real, 1):.2f})")
    print(f"  cars the tracker keeps: {kept}; real {held} ({held / max(kept, 1):.2f}), phantoms {kept - held}: "
          + ", ".join(f"{n} on {lane}" for lane, n in phantoms.most_common()))
    if len(error):
        print(f"  matched: position error {error[:, 0].mean():.2f} m (mean), speed error "
              f"{error[:, 1].mean():+.2f} m/s (mean, kept - real), {np.abs(error[:, 1]).mean():.2f} (mean |.|)")


if __name__ == "__main__":
    main()
