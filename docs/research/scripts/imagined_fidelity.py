"""What `imagined` loses against `sampled`: the rule's proposal, played on futures built six ways, at the same states.

    .venv/bin/python docs/research/scripts/imagined_fidelity.py --task left --episodes 12 --seed 700

`imagined` (``--drive``, by default with 3 futures and accept 0) drives the episodes. At
every step where its check runs (the proposal commits the ego), the proposal is played on
``--futures`` futures of each kind, the rule driving on for 6 decisions at 5 Hz, as the
check plays them:

- ``sampled``: a copy of the simulator, its hidden parts drawn again (`redraw_hidden`);
- ``unseen_removed``: the same, without the cars the observation does not hold;
- ``turns_redrawn``: the same, every car on its approach lane given a new destination,
  also those whose turn highway-env has already set;
- ``both``: both changes;
- ``imagined``: the scene rebuilt from the observation (`mtd_ros.planning.imagine`);
- ``remembered``: the same, with the cars that left the observation kept for ``--memory``
  seconds (`mtd_ros.research.memory`; its memory follows every step of the drive);
- ``styled``: ``imagined``'s scene, each car's style drawn among those its seen speed fits
  (``imagined:styles=true``);
- ``unseen``: ``imagined``'s scene with cars drawn where a full observation cannot vouch for the road, at
  ``--unseen`` cars per metre (``imagined_variants:unseen=...``, ``mtd_ros.research.unseen.add_unseen``);
- ``stratified``: ``imagined``'s scene, the approaching cars' turns stratified over the futures
  (``imagined_variants:stratify=true``, ``mtd_ros.research.stratify.stratified_turns``).

Beside them, once per state, the proposal is played on a copy of the simulator as it is
(``truth``: what would happen, every hidden part as it is, at the live 15 Hz).

Prints, per kind, the share of futures the proposal crashes in and the share of states
where it crashes in at least one; the kind's mean crash share at the states where the truth
crashes and where it does not, and its Brier score against the truth (lower: closer); and, over every step of the drives, how often the
observation matrix is full (every row a car: there may be more it does not hold) and how far
its farthest car is then; and, for each ``accept``, how often a check that fails the proposal where it crashes
in more than ``accept`` of the futures fails it where the truth crashes and where it arrives. Seeds: tuning (500-999).
"""

from __future__ import annotations

import argparse

import numpy as np

from mtd_ros.planning.imagine import draw_turn, empty_template
from mtd_ros.planning.sampled import redraw_hidden
from mtd_ros.policies.base import PolicySpec
from mtd_ros.research.imagined_scene import imagine_variant
from mtd_ros.research.memory import MOTIONS, tracker
from mtd_ros.research.sampled_switches import observed_branch
from mtd_ros.research.unseen import UNSEEN_DENSITY
from mtd_ros.sim.simulation import Simulation

KINDS = ("sampled", "unseen_removed", "turns_redrawn", "both", "imagined", "remembered", "styled", "unseen", "stratified")
IMAGINED = ("imagined", "remembered", "styled", "unseen", "stratified")


def drive_parser(doc: str, seed: int = 700) -> argparse.ArgumentParser:
    """The arguments of the tools that drive ``imagined`` and look at its checks: the task, episodes, first seed and
    ``--drive``, imagined's parameters."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("--task", default="left")
    parser.add_argument("--episodes", type=int, default=12)
    parser.add_argument("--seed", type=int, default=seed)
    parser.add_argument("--drive", default="futures=3,accept=0", help="imagined's parameters for the drives")
    return parser


def drive_policy(drive: str, sim: Simulation):
    """``imagined`` with the ``--drive`` parameters (``key=value,...``, its variants' too: ``imagined_variants``, which
    with none set decides as ``imagined``), the policy that drives the episodes."""
    return PolicySpec.parse(f"imagined_variants:{drive}").build(sim)


def future(sim: Simulation, seed: list[int], kind: str, matrix: np.ndarray) -> Simulation:
    branch = redraw_hidden(observed_branch(sim, matrix) if kind in ("unseen_removed", "both") else sim.branch(), seed)
    if kind in ("turns_redrawn", "both"):
        rng = np.random.default_rng([*seed, 99])
        for v in branch.env.road.vehicles:
            if v is not branch.env.vehicle and v.lane_index[0].startswith("o"):
                v.target_lane_index = v.lane_index
                draw_turn(v, rng)
    return branch


def main() -> None:
    parser = drive_parser(__doc__)
    parser.add_argument("--futures", type=int, default=6, help="futures of each kind per state")
    parser.add_argument("--memory", type=float, default=10.0, help="seconds the remembered kind keeps a car")
    parser.add_argument("--motion", default="constant", choices=MOTIONS, help="how the remembered kind's memory "
                        "moves a car it keeps")
    parser.add_argument("--unseen", type=float, default=UNSEEN_DENSITY,
                        help="cars per metre the unseen kind draws where the observation cannot vouch for the road")
    parser.add_argument("--kinds", nargs="+", choices=KINDS, default=list(KINDS), help="the kinds of future to play")
    args = parser.parse_args()
    counts: dict[str, list[int]] = {k: [] for k in args.kinds}
    truth: list[bool] = []
    full: list[bool] = []
    added: list[int] = []
    farthest: list[float] = []
    for seed in range(args.seed, args.seed + args.episodes):
        sim = Simulation()
        policy = drive_policy(args.drive, sim)
        check = policy.check
        template = empty_template(args.task, sim.config)
        memory = tracker(sim.config, args.memory, args.motion)
        obs = sim.start(0, args.task, seed)
        policy.reset(args.task, seed)
        while not obs.done:
            scene = memory(obs)
            m = obs.matrix
            full.append(bool(m[:, 0].min() > 0.5))
            if full[-1]:
                farthest.append(float(np.hypot(*(m[-1, 1:3] - m[0, 1:3]))))
            proposal = int(policy.rule.act(obs))
            if check._matters(obs, proposal):
                added.append(len(scene.matrix) - len(obs.matrix))
                truth.append(check._crashes([sim.branch()], proposal) > 0)
                for kind in args.kinds:
                    futures = [imagine_variant(scene if kind == "remembered" else obs, s, template, sim.config,
                                               fit_styles=kind == "styled", unseen=args.unseen if kind == "unseen" else 0.0,
                                               stratum=(s[2], [s[0], s[1], s[3]]) if kind == "stratified" else None)
                               if kind in IMAGINED else future(sim, s, kind, obs.matrix)
                               for s in ([seed, obs.step, m, 7] for m in range(args.futures))]
                    for f in futures:
                        f.env.config["simulation_frequency"] = check.frequency
                    counts[kind].append(check._crashes(futures, proposal))
            obs = sim.step(policy.act(obs))
        print(f"seed {seed}: {obs.outcome}", flush=True)
    crashed = np.array(truth)
    print(f"truth           states {len(crashed)}  the proposal crashes at {crashed.mean():.3f} of them")
    for kind in args.kinds:
        c = np.array(counts[kind])
        share = c / args.futures
        print(f"{kind:15s} states {len(c)}  crash share {share.mean():.3f}  any crash {np.mean(c > 0):.3f}  "
              f"share where the truth crashes {share[crashed].mean():.3f} / arrives {share[~crashed].mean():.3f}  "
              f"Brier {np.mean((share - crashed) ** 2):.4f}")
    print("a check that fails the proposal where it crashes in more than `accept` futures: the share of the "
          "states it fails where the truth crashes / where the truth arrives")
    for kind in args.kinds:
        c = np.array(counts[kind])
        print(f"{kind:15s} " + "  ".join(f"accept={a}: {np.mean(c[crashed] > a):.2f} / {np.mean(c[~crashed] > a):.2f}"
                                         for a in range(min(args.futures, 5))))
    print(f"the memory adds cars at {np.mean(np.array(added) > 0):.3f} of the states, {np.mean(added):.2f} a state")
    print(f"observation full on {np.mean(full):.3f} of {len(full)} steps; its farthest car then at a median "
          f"{np.median(farthest):.1f} m")


if __name__ == "__main__":
    main()
