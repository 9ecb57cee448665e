"""Decision latency of ``imagined`` (futures rebuilt from the observation) against ``sampled``'s, side by side.

    .venv/bin/python bench/check_latency.py --episodes 5

``imagined`` drives real episodes in-process; at every step the same state is also
decided by ``sampled`` with the same settings (it branches the live simulator), by
``imagined:workers=N`` (its futures played in ``--workers`` processes, warm before the
first episode) and by the rule alone, in turn, so all see the same states and the same
load. The machine should be otherwise idle: the processes need its cores. A step
is *checked* where the rule's proposal commits the ego (there the check plays its
futures); elsewhere both cost the rule's decision. Prints p50 / p99 of the checked
steps and of all steps, wall clock, against the decision period (a decision node
must answer within it), and the ratio to ``sampled``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.common import Row, median, percentile, write_rows  # noqa: E402
from mtd_ros.core.tasks import TASKS  # noqa: E402
from mtd_ros.policies import make_policy  # noqa: E402
from mtd_ros.sim.simulation import Simulation, episode_plan  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=5, help="episodes per task")
    parser.add_argument("--seed", type=int, default=900)
    parser.add_argument("--frequency", type=int, default=5, help="Hz the futures are simulated at")
    parser.add_argument("--futures", type=int, default=6, help="futures per check")
    parser.add_argument("--accept", type=int, default=1, help="futures the proposal may crash in and be taken")
    parser.add_argument("--workers", type=int, default=2, help="processes for imagined:workers=N")
    parser.add_argument("--json", help="write the rows here")
    parser.add_argument("--quick", action="store_true", help="one episode per task")
    args = parser.parse_args()
    episodes = 1 if args.quick else args.episodes

    sim = Simulation()
    period_ms = 1000.0 / sim.config.policy_frequency
    settings = {"frequency": args.frequency, "futures": args.futures, "accept": args.accept}
    imagined = make_policy("imagined", **settings)
    sampled = make_policy("sampled", simulator=sim, **settings)
    pooled = make_policy("imagined", workers=args.workers, **settings)
    rule = imagined.rule
    policies = {"imagined": imagined, "sampled": sampled, "pooled": pooled, "rule": rule}
    times: dict[str, list[float]] = {name: [] for name in policies}
    checked: list[bool] = []
    same = same_pooled = 0
    for spec in episode_plan(TASKS, episodes, args.seed):
        obs = sim.start(spec.episode, spec.task, spec.seed)
        for policy in policies.values():
            policy.reset(spec.task, spec.seed)
        pooled.check.pool.wait()
        while not obs.done:
            before = imagined.checked
            answers = {}
            for name, policy in policies.items():
                t0 = time.perf_counter()
                answers[name] = int(policy.act(obs))
                times[name].append((time.perf_counter() - t0) * 1000.0)
            checked.append(imagined.checked > before)
            same += answers["imagined"] == answers["sampled"]
            same_pooled += answers["imagined"] == answers["pooled"]
            obs = sim.step(answers["imagined"])

    def at(name: str, only_checked: bool) -> list[float]:
        return [t for t, c in zip(times[name], checked) if c or not only_checked]

    rows = []
    for label, only in (("checked steps", True), ("all steps", False)):
        ours, base = at("imagined", only), at("sampled", only)
        for q in (50, 99):
            o, b = percentile(ours, q), percentile(base, q)
            what = f"imagined decision p{q}, {label} ({args.futures} futures at {args.frequency} Hz)"
            rows.append(Row(what, o, b, "ms", o / b,
                            f"≤ {period_ms:.0f} ms (the decision period)", o <= period_ms,
                            note=f"{len(ours)} steps; the rule alone p50 {median(at('rule', only)):.2f} ms"))
        for q in (50, 99):
            o, b = percentile(at("pooled", only), q), percentile(ours, q)
            what = f"imagined:workers={args.workers} decision p{q}, {label} (against imagined in one process)"
            rows.append(Row(what, o, b, "ms", o / b, f"≤ {period_ms:.0f} ms (the decision period)",
                            o <= period_ms, note=f"the same action as imagined on {same_pooled} of {len(checked)}"))
    write_rows(args.json, rows, {"steps": len(checked), "checked": sum(checked), "same_action": same,
                                 "same_action_pooled": same_pooled, "workers": args.workers,
                                 "episodes_per_task": episodes, "seed": args.seed})
    print(f"{sum(checked)} of {len(checked)} steps checked; imagined and sampled chose the same action on {same}, "
          f"imagined:workers={args.workers} on {same_pooled}")


if __name__ == "__main__":
    main()
