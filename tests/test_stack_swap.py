"""Shadow mode and hot swap over real processes: shadows recorded and never executed, a swap mid-episode,
refusals, and `mtd bag compare` counting what the bag holds."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from stack_helpers import TIMEOUT, NodeRun, Probe
from std_msgs.msg import String

from mtd_ros import bag
from mtd_ros.eval.evaluation import evaluate
from mtd_ros.policies import make_policy
from mtd_ros.wire.messages import Observation
from mtd_ros_nodes.ros_common import reliable_qos

MTD = str(Path(sys.executable).parent / "mtd")
DRIVER = "constant:action=1"
SHADOWS = ["constant:action=2", "random:seed=1"]
TASKS = ["left", "right"]


def recorded(folder, topic):
    return [json.loads(m.text()) for m in bag.read_messages(folder, [topic])]


def launch(folder: Path, *args: str) -> list[str]:
    return [sys.executable, "-m", "mtd_ros_nodes.launcher", "drive", *args, "--bag-dir", str(folder)]


@pytest.fixture(scope="module")
def shadowed(tmp_path_factory):
    """A lockstep drive of the constant cruise with two shadows: the constant speed up and a random policy."""
    work = tmp_path_factory.mktemp("shadow")
    folder = work / "bag"
    run = subprocess.run(launch(folder, "--policy", DRIVER, "--shadow", *SHADOWS, "--tasks", *TASKS,
                                "--episodes", "1", "--seed", "3"),
                         cwd=work, capture_output=True, text=True, timeout=4 * TIMEOUT)
    assert run.returncode == 0, run.stdout + run.stderr
    return run.stdout, folder


def test_shadow_actions_are_recorded_and_never_executed(shadowed):
    out, folder = shadowed
    for name in ("[shadow constant_2]", "[shadow random]", f"mtd bag compare {folder}"):
        assert name in out, name
    expected = evaluate(DRIVER, TASKS, 1, 3, progress=False)
    ends = [e for e in bag.episode_events(folder) if e["event"] == "end"]
    assert [(e["outcome"], e["length"], e["fallbacks"]) for e in ends] == [(r.outcome, r.length, 0) for r in expected]
    observations = recorded(folder, "/mtd/observation")
    decisions = [(o["episode"], o["step"]) for o in observations if not o["done"]]
    assert {o["executed"] for o in observations if o["step"]} == {1}  # only ever the driver's cruise
    assert not any(o["fallback"] for o in observations)
    driver = recorded(folder, "/mtd/action")
    fast = recorded(folder, "/shadow/constant_2/mtd/action")
    rand = recorded(folder, "/shadow/random/mtd/action")
    for answers, action in ((driver, 1), (fast, 2)):
        assert [(a["episode"], a["step"]) for a in answers] == decisions
        assert {a["action"] for a in answers} == {action}
    assert [(a["episode"], a["step"]) for a in rand] == decisions
    policy = make_policy("random", seed=1)  # the shadow answered the driver's observations
    replayed = []
    for o in observations:
        if o["step"] == 0:
            policy.reset(o["task"], o["seed"])
        if not o["done"]:
            replayed.append(policy.act(Observation.from_doc(o)))
    assert [a["action"] for a in rand] == replayed
    (info,) = recorded(folder, "/shadow/random/mtd/policy")
    assert info["spec"] == "random:seed=1" and info["node"].startswith("/shadow/random/decision_")
    run_id = out.split("[launch] run ", 1)[1].split(":", 1)[0]
    topics = [t.name for t in bag.info(folder).topics]
    assert all(d.get("run_id") == run_id for t in topics for d in recorded(folder, t)), "every message names the run"
    assert not recorded(folder, "/mtd/swap")


def test_compare_counts_match_the_bag(shadowed, tmp_path):
    _, folder = shadowed
    report = tmp_path / "compare.json"
    out = subprocess.run([MTD, "bag", "compare", str(folder), "--json", str(report), "--plot",
                          str(tmp_path / "agree.png")], capture_output=True, text=True, timeout=TIMEOUT)
    assert out.returncode == 0, out.stderr
    assert "constant_2 (shadow) against constant (driving)" in out.stdout
    counts = json.loads(report.read_text())["counts"]
    observations = recorded(folder, "/mtd/observation")
    rand = recorded(folder, "/shadow/random/mtd/action")
    for task in TASKS:
        steps = sum(1 for o in observations if o["task"] == task and not o["done"])
        cruises = sum(1 for a, o in zip(rand, (o for o in observations if not o["done"]))
                      if o["task"] == task and a["action"] == 1)
        assert counts["constant_2 vs constant"][task]["steps"] == steps
        assert counts["constant_2 vs constant"][task]["agree"] == 0
        assert counts["random vs constant"][task] == {"steps": steps, "agree": cruises, "teacher_driver": 0,
                                                      "teacher_shadow": 0, "teacher_neither": 0}
    assert (tmp_path / "agree.png").stat().st_size > 0


def test_hot_swap_mid_episode_follows_the_new_node_whose_context_is_the_cars_history(tmp_path):
    """Realtime: the car slows down (primary) until `mtd swap gpt`; the shadow GPT drives from the next step on."""
    folder = tmp_path / "bag"
    log = open(tmp_path / "launch.log", "w")
    launcher = subprocess.Popen(launch(folder, "--mode", "realtime", "--policy", "constant:action=0", "--shadow",
                                       "gpt:checkpoint=paper", "--tasks", "left", "--episodes", "1", "--seed", "0",
                                       "--policy-frequency", "3", "--duration", "30"),
                                cwd=tmp_path, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    probe = Probe("swap_probe")
    try:
        probe.subscribe("/mtd/observation")
        probe.spin_until(lambda: any(d["step"] >= 3 for d in probe.docs("/mtd/observation")),
                         "step 3 of the realtime episode", timeout=4 * TIMEOUT)
        swap = subprocess.run([MTD, "swap", "gpt"], capture_output=True, text=True, timeout=2 * TIMEOUT)
        assert swap.returncode == 0, swap.stdout + swap.stderr
        assert launcher.wait(4 * TIMEOUT) == 0, (tmp_path / "launch.log").read_text()
    finally:
        probe.close()
        if launcher.poll() is None:
            launcher.send_signal(signal.SIGINT)
            launcher.wait(TIMEOUT)
        log.close()
    (doc,) = recorded(folder, "/mtd/swap")
    k = doc["step"]
    assert (doc["episode"], doc["from"], doc["to"], doc["to_topic"]) == (0, "constant", "gpt", "/shadow/gpt/mtd/action")
    assert f"follows gpt from episode 0 step {k} on (was constant" in swap.stdout
    observations = recorded(folder, "/mtd/observation")
    primary = {a["step"]: a["action"] for a in recorded(folder, "/mtd/action")}
    gpt = {a["step"]: a["action"] for a in recorded(folder, "/shadow/gpt/mtd/action")}
    assert 3 <= k < len(observations) - 1, "the swap landed mid-episode"
    followed = [(o["step"] - 1, o["executed"]) for o in observations if o["step"] and not o["fallback"]]
    assert all(executed == (primary if step < k else gpt)[step] for step, executed in followed)
    assert any(step >= k and gpt[step] != 0 for step, _ in followed), "the GPT drove after the swap"
    (end,) = [e for e in bag.episode_events(folder) if e["event"] == "end"]
    assert end["fallbacks"] == sum(o["fallback"] for o in observations)
    # the shadow GPT was told the car's actions, so its context is what an in-process GPT fed them holds (the
    # paper's model: the default one copies a memoryless teacher, and the actions in its context hardly move it)
    told, untold = make_policy("gpt", checkpoint="paper"), make_policy("gpt", checkpoint="paper")
    told.reset("left", 0)
    untold.reset("left", 0)
    replay, own = [], []
    for o in observations[:-1]:
        obs = Observation.from_doc(o)
        if obs.executed is not None and obs.executed != (replay[-1] if replay else None):
            told.observe_executed(obs.executed)
        replay.append(told.act(obs))
        own.append(untold.act(obs))
    assert [gpt[s] for s in range(len(replay))] == replay
    assert own != replay  # a context of its own answers would not have given these


def test_a_swap_to_a_silent_or_unknown_node_is_refused_and_fallbacks_cover_a_gap(tmp_path):
    """Nodes started by hand (no run_id); `gone` stops answering, then the node swapped to dies too."""
    sim = NodeRun.node("simulator", tmp_path, {
        "tasks": ["right"], "episodes": 1, "seed": 0, "mode": "realtime", "policy_frequency": 5, "duration": 40.0,
        "shadows": ["rand", "gone"], "primary": "brake", "swap_freshness": 1.0})
    brake = NodeRun.node("decision", tmp_path, {"policy": "constant:action=0"}, name="brake")
    shadows = {name: NodeRun.node("decision", tmp_path, {"policy": policy},
                                  ["-r", f"__ns:=/shadow/{name}", "-r", "mtd/observation:=/mtd/observation"], name=name)
               for name, policy in (("rand", "random:seed=2"), ("gone", "constant:action=2"))}
    procs = (sim, brake, *shadows.values())
    probe = Probe("refusal_probe")
    seen: list[tuple[float, dict]] = []
    probe.node.create_subscription(String, "/mtd/observation",
                                   lambda m: seen.append((time.monotonic(), json.loads(m.data))), reliable_qos(1000))
    try:
        probe.subscribe("/shadow/gone/mtd/action", "/mtd/swap")
        probe.spin_until(lambda: len(probe.received["/shadow/gone/mtd/action"]) >= 3, "gone's first answers",
                         timeout=4 * TIMEOUT, procs=procs)
        shadows["gone"].kill()
        killed = time.monotonic()
        probe.spin_until(lambda: seen and seen[-1][0] - killed > 2.0, "observations 2 s after gone died",
                         procs=(sim,))
        out = subprocess.run([MTD, "swap", "gone"], capture_output=True, text=True, timeout=2 * TIMEOUT)
        lines = out.stderr.splitlines()
        assert out.returncode == 2 and len(lines) == 1, out.stdout + out.stderr
        assert lines[0].startswith("mtd swap: refused by /simulator: decision node gone (/shadow/gone/mtd/action) "
                                   "has not answered for ") and "the car keeps following brake" in lines[0]

        client = AsyncParameterClient(probe.node, "/simulator")
        assert client.wait_for_services(TIMEOUT)

        def setting(name, value):
            future = client.set_parameters([Parameter(name, value=value)])
            probe.spin_until(future.done, f"the answer to {name}:={value}", procs=(sim,))
            (result,) = future.result().results
            return result

        unknown = setting("driver", "nosuch")
        assert not unknown.successful and unknown.reason == "no decision node 'nosuch' in this run; it has " \
                                                           "brake, rand, gone"
        assert setting("episodes", 5).reason == "episodes is read once at start; only driver can change while running"
        assert setting("driver", "rand").successful
        probe.spin_until(lambda: probe.received["/mtd/swap"], "the swap to rand", procs=(sim,))
        (swap,) = probe.docs("/mtd/swap")
        assert (swap["from"], swap["to"]) == ("brake", "rand")
        shadows["rand"].kill()
        probe.spin_until(lambda: sum(d["fallback"] for _, d in seen) >= 3, "fallbacks after rand died", procs=(sim,))
        assert sim.wait(4 * TIMEOUT) == 0, sim.log()
        probe.spin_until(lambda: seen[-1][1]["done"], "the last observation", procs=(sim,))
    finally:
        for p in procs:
            p.kill()
        probe.close()
    observations = [d for _, d in seen]
    first = observations[0]["step"]
    assert [d["step"] for d in observations] == list(range(first, first + len(observations))), "every period a step"
    assert all(d["executed"] in (0, 1, 2) for d in observations[1:])
    assert f"{sum(d['fallback'] for d in observations)} fallbacks" in sim.log_path.read_text()
    assert len(probe.docs("/mtd/swap")) == 1  # gone never drove
