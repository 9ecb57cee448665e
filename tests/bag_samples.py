"""Small, deterministic bags recorded in-process: ``Simulation`` + a policy + ``BagWriter``.

The bag has the recorder's layout and topics (``/mtd/observation``, ``/mtd/action``,
``/mtd/episode``), optionally a teacher topic and a shadow decision node's actions,
with log times 1 s apart per step as a lockstep run at 1 Hz would give. With
``swap_at=(episode, step)`` the car follows the shadow from that step on, after a
``Swap`` document on ``/mtd/swap``, as the simulator's hot swap does.
"""

from __future__ import annotations

import json
from pathlib import Path

from mtd_ros import bag
from mtd_ros.sim.simulation import Simulation, episode_plan
from mtd_ros.wire.messages import action_doc, encode, episode_event_doc, swap_doc

T0 = 1_700_000_000 * 10**9


def record(folder: Path, tasks=("left",), episodes: int = 1, seed: int = 0, policy: str = "rule",
           teacher: bool = False, shadow: str | None = None, scene: bool = False,
           swap_at: tuple[int, int] | None = None) -> Path:
    """Drive the plan with ``policy`` and write what the recorder would; returns the bag folder."""
    from mtd_ros.policies.base import PolicySpec
    from mtd_ros.views.foxglove import SceneRecorder

    sim = Simulation()
    driver = PolicySpec.parse(policy).build(sim)
    other = PolicySpec.parse(shadow).build(sim) if shadow else None
    shadow_topic = f"/shadow/{shadow.split(':')[0]}/mtd/action" if shadow else ""
    swapped = False
    clock = {"step": 0, "offset": 0}
    with bag.BagWriter(folder) as writer:
        scenes = SceneRecorder(writer) if scene else None

        def put(topic: str, doc: dict) -> None:
            t = T0 + clock["step"] * 10**9 + clock["offset"]
            clock["offset"] += 1000
            data = bag.cdr_string(encode(doc) if "schema" in doc else json.dumps(doc))
            writer.write(topic, data, t)
            if scenes is not None and topic == "/mtd/observation":
                scenes.observe(data, t)

        for spec in episode_plan(list(tasks), episodes, seed):
            put("/mtd/episode", episode_event_doc("start", spec.episode, spec.task, spec.seed))
            driver.reset(spec.task, spec.seed)
            if other:
                other.reset(spec.task, spec.seed)
            obs = sim.start(spec.episode, spec.task, spec.seed)
            while True:
                if (obs.episode, obs.step) == swap_at:
                    swapped = True
                    put("/mtd/swap", swap_doc(obs.episode, obs.step, (policy.split(":")[0], "/mtd/action"),
                                              (shadow.split(":")[0], shadow_topic)))
                put("/mtd/observation", obs.to_doc())
                if obs.done:
                    break
                action = driver.act(obs)
                put("/mtd/action", action_doc(obs.episode, obs.step, action, getattr(driver, "name", policy), 0.1))
                if teacher:
                    put("/mtd/teacher", {"episode": obs.episode, "step": obs.step, "action": (action + 1) % 3})
                if other:
                    answer = other.act(obs)
                    put(shadow_topic, action_doc(obs.episode, obs.step, answer, getattr(other, "name", shadow), 0.1))
                    action = answer if swapped else action
                clock["step"], clock["offset"] = clock["step"] + 1, 0
                obs = sim.step(action)
            put("/mtd/episode", episode_event_doc("end", spec.episode, spec.task, spec.seed, outcome=sim.outcome,
                                                  **{"return": sim.ret, "length": sim.step_index}))
            clock["step"] += 1
    return folder
