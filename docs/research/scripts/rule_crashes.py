"""Where rule_map's failed episodes could have been saved: a counterfactual replay on copies of the simulator.

    .venv/bin/python docs/research/scripts/rule_crashes.py straight 550 600 [--steps 8] [--policy rule_map_commit:commit_pet=1] [--cars 3]

For each seed whose episode does not arrive, prints the last ``--steps`` decisions: the action taken,
the rule's assessment (room to the line, speed, whether it can still stop, each profile's time to the
nearest predicted conflict, the lead car) and, for each of the three actions, what happens if it is
taken there and the policy drives on (on a deep copy of the env, so the traffic is the same). A step
where the taken action fails and another arrives is where the decision went wrong (docs/research/assessment.md, "A GPT
that sees the rule's assessment"). ``--cars N`` also prints, at each of those steps, the N other cars nearest the
ego as the simulator holds them (lane, speed, target speed, whether highway-env has it yielding, distance, whether
the observation holds it). Use
tuning seeds, never the reported ones. For a checked policy (``--policy imagined``), each step
also says in how many of its futures each action crashes.
"""

from __future__ import annotations

import argparse

import numpy as np

from mtd_ros.policies.base import PolicySpec
from mtd_ros.policies.rule import ASSESSMENT, MapRulePolicy
from mtd_ros.sim.simulation import Simulation


def drive_on(sim: Simulation, first: int, spec: PolicySpec) -> str:
    policy = spec.build(sim)
    policy.reset(sim.spec.task, sim.spec.seed)
    obs = sim.step(first)
    while not obs.done:
        obs = sim.step(int(policy.act(obs)))
    return str(obs.outcome)


def nearest_cars(sim: Simulation, n: int) -> list[str]:
    env = sim.env.unwrapped
    ego = env.vehicle
    others = sorted((float(np.linalg.norm(v.position - ego.position)), i, v)
                    for i, v in enumerate(env.road.vehicles) if v is not ego)
    seen = {id(v) for v in env.road.close_objects_to(ego, env.PERCEPTION_DISTANCE, count=sim.config.vehicles_count - 1,
                                                      see_behind=True, sort=True, vehicles_only=True)}
    return [f"{v.lane_index[0]}->{v.lane_index[1]} speed {v.speed:4.1f} target {v.target_speed:4.1f} "
            f"yielding {int(bool(getattr(v, 'is_yielding', False)))} at {d:5.1f} m, observed {int(id(v) in seen)}"
            for d, _, v in others[:n]]


def futures_view(policy, obs, scene) -> str:
    """For a checked policy (``sampled``, ``imagined``): in how many of its futures (of ``scene``: with a memory's
    cars) each action crashes at this state, the rule driving on (what its check weighs; also at steps where it
    does not check)."""
    check = getattr(policy, "check", None)
    if check is None:
        return ""
    return f"  crashes in its {check.futures} futures: {check.counts(obs, scene)}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("task")
    parser.add_argument("first", type=int)
    parser.add_argument("stop", type=int, help="one past the last seed")
    parser.add_argument("--steps", type=int, default=8, help="decisions shown before the end")
    parser.add_argument("--policy", default="rule_map", help="a memoryless policy spec (rule_map:...)")
    parser.add_argument("--cars", type=int, default=0, help="nearest other cars shown per step")
    args = parser.parse_args()
    spec = PolicySpec.parse(args.policy)
    view = MapRulePolicy()
    for seed in range(args.first, args.stop):
        sim = Simulation()
        policy = spec.build(sim)
        obs = sim.start(0, args.task, seed)
        policy.reset(args.task, seed)
        trace = []
        while not obs.done:
            action = int(policy.act(obs))
            trace.append((obs.step, action, dict(zip(ASSESSMENT, view.assess(obs.matrix, args.task))), sim.branch(),
                          nearest_cars(sim, args.cars), obs, getattr(getattr(policy, "check", None), "scene", None)))
            obs = sim.step(action)
        if obs.outcome == "arrived":
            continue
        ego = sim.env.unwrapped.vehicle
        hit = [v for v in sim.env.unwrapped.road.vehicles if v is not ego and v.crashed]
        other = f"; the other car on {hit[0].lane_index} at {hit[0].speed:.1f} m/s" if hit else ""
        print(f"== {args.task} {seed}: {obs.outcome} at step {obs.step}, the ego on {ego.lane_index} at "
              f"{ego.speed:.1f} m/s{other}")
        for step, action, x, branch, cars, state, scene in trace[-args.steps:]:
            outcomes = {a: drive_on(branch.branch(), a, spec) for a in range(3)}
            margins = ",".join(f"{x[f'margin_{p}'] * view.horizon:.2f}"
                               for p in ("speed_up", "cruise_then_speed_up", "slow_then_speed_up"))
            cap = int(np.argmax([x["cap_slow_down"], x["cap_cruise"], x["cap_speed_up"]]))
            print(f"  step {step:2d} action {action} room {x['room'] * 50:6.1f} m speed {x['speed'] * view.vmax:4.1f} "
                  f"can stop {int(x['can_stop'])} margins ({margins}) s lead {int(x['lead'])} gap "
                  f"{x['lead_gap'] * 50:5.1f} m cap {cap}  each action, then the policy: {outcomes}"
                  f"{futures_view(policy, state, scene)}")
            for car in cars:
                print(f"      {car}")


if __name__ == "__main__":
    main()
