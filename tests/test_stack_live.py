"""`mtd-launch drive --live`: a Foxglove WebSocket client sees the drive as it happens, and a viewer that never reads
holds nothing up; the drive's episodes stay those of `mtd evaluate`."""

from __future__ import annotations

import base64
import json
import re
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from foxglove_helpers import FoxgloveClient, protobuf_decoder, vehicle_entities
from stack_helpers import TIMEOUT

from mtd_ros import bag
from mtd_ros.eval.evaluation import evaluate
from mtd_ros.views.scene import vehicles

POLICY = "rule"
TASKS = ["left", "straight", "right"]
EPISODES, SEED = 1, 3
URL_LINE = re.compile(r"Foxglove WebSocket on (ws://localhost:\d+)")


class Launch:
    """``mtd-launch drive --live --live-port 0 --live-wait`` as a child process, its output collected by a thread."""

    def __init__(self, folder, *extra: str) -> None:
        cmd = [sys.executable, "-u", "-m", "mtd_ros_nodes.launcher", "drive", "--policy", POLICY, "--tasks", *TASKS,
               "--episodes", str(EPISODES), "--seed", str(SEED), "--bag-dir", str(folder), "--live",
               "--live-port", "0", "--live-wait", *extra]
        self.proc = subprocess.Popen(cmd, cwd=folder.parent, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True, bufsize=1)
        self.lines: list[str] = []
        self.url: str | None = None
        self.url_seen = threading.Event()
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line)
            if self.url is None and (match := URL_LINE.search(line)):
                self.url = match.group(1)
                self.url_seen.set()
        self.url_seen.set()

    def wait_url(self) -> str:
        assert self.url_seen.wait(4 * TIMEOUT) and self.url, "no server line in:\n" + "".join(self.lines)
        return self.url

    def finish(self) -> str:
        try:
            assert self.proc.wait(6 * TIMEOUT) == 0, "".join(self.lines)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
        self.thread.join(TIMEOUT)
        return "".join(self.lines)


def assert_episodes_match_evaluate(folder) -> None:
    expected = evaluate(POLICY, TASKS, EPISODES, SEED, progress=False)
    ends = [e for e in bag.episode_events(folder) if e["event"] == "end"]
    assert [(e["episode"], e["task"], e["seed"], e["outcome"], e["length"]) for e in ends] == [
        (r.episode, r.task, r.seed, r.outcome, r.length) for r in expected]
    for event, result in zip(ends, expected):
        assert event["return"] == pytest.approx(result.ret, abs=1e-9)


def test_a_foxglove_client_sees_the_live_drive(tmp_path):
    folder = tmp_path / "bag"
    launch = Launch(folder, "--shadow", "random:seed=2", "--teacher", "constant:action=1")
    client = FoxgloveClient(launch.wait_url())
    scenes, others = [], []
    try:
        client.wait_for_channels(["/mtd/scene", "/mtd/ego", "/mtd/action", "/mtd/episode", "/mtd/log"], TIMEOUT)
        scene = client.channels["/mtd/scene"]
        assert (scene["schemaName"], scene["encoding"], scene["schemaEncoding"]) == (
            "foxglove.SceneUpdate", "protobuf", "protobuf")
        assert client.channels["/mtd/ego"]["encoding"] == "json"
        assert client.channels["/mtd/log"]["schemaName"] == "foxglove.Log"
        decode = protobuf_decoder(scene["schemaName"], base64.b64decode(scene["schema"]))
        client.wait_for_channels(["/shadow/random/mtd/action", "/mtd/teacher"], TIMEOUT)
        client.subscribe("/mtd/scene", "/mtd/ego", "/mtd/action", "/mtd/episode", "/shadow/random/mtd/action",
                         "/mtd/teacher")  # the drive starts now
        deadline = time.monotonic() + 6 * TIMEOUT
        while not client.closed and launch.proc.poll() is None and time.monotonic() < deadline:
            got = client.receive(timeout=1.0)
            if got is not None:
                (scenes if got[0] == "/mtd/scene" else others).append(got)
        while not client.closed and (got := client.receive(timeout=1.0)) is not None:  # still on its way
            (scenes if got[0] == "/mtd/scene" else others).append(got)
    finally:
        client.close()
    out = launch.finish()
    assert_episodes_match_evaluate(folder)

    observations = {(d["episode"], d["step"]): d for d in
                    (json.loads(m.text()) for m in bag.read_messages(folder, ["/mtd/observation"]))}
    assert len(scenes) == len(observations) > 20  # --live-wait: the viewer saw every step
    for _, _, payload in scenes:
        update = decode(payload)
        cars = vehicle_entities(update)
        meta = {kv["key"]: kv["value"] for kv in cars[0]["metadata"]}
        obs = observations[int(meta["episode"]), int(meta["step"])]
        assert len(cars) == len(vehicles(obs))
    egos = [json.loads(p) for topic, _, p in others if topic == "/mtd/ego"]
    assert [(e["episode"], e["step"]) for e in egos] == list(observations)
    actions = [json.loads(p) for topic, _, p in others if topic == "/mtd/action"]
    assert len(actions) == len(observations) - len(TASKS) * EPISODES and actions[0]["schema"] == "mtd_ros/Action/1"
    shadow = [json.loads(p) for topic, _, p in others if topic == "/shadow/random/mtd/action"]
    assert [(a["episode"], a["step"]) for a in shadow] == [(a["episode"], a["step"]) for a in actions]
    assert {a["policy"] for a in shadow} == {"random"}
    teacher = [json.loads(p) for topic, _, p in others if topic == "/mtd/teacher"]
    assert len(teacher) == len(actions) and {t["action"] for t in teacher} == {1}
    events = [json.loads(p) for topic, _, p in others if topic == "/mtd/episode"]
    assert [e["event"] for e in events] == ["start", "end"] * len(TASKS) * EPISODES
    assert re.search(r"\[launch\] episode 3/3: right \(seed 3\) \w+ in \d+ steps \| success so far: left \d/1, "
                     r"straight \d/1, right \d/1", out)


def test_a_viewer_that_never_reads_holds_nothing_up(tmp_path):
    """The client subscribes to everything, then reads nothing: a 4 KB receive buffer, a websockets queue of 1."""
    from websockets.sync.client import connect

    folder = tmp_path / "bag"
    launch = Launch(folder)
    host, port = launch.wait_url().removeprefix("ws://").split(":")
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.connect(("127.0.0.1", int(port)))
    ws = connect(f"ws://{host}:{port}", sock=sock, subprotocols=["foxglove.websocket.v1", "foxglove.sdk.v1"],
                 max_queue=1, open_timeout=TIMEOUT).__enter__()
    try:
        channels: dict[str, int] = {}
        while "/mtd/scene" not in channels:
            doc = json.loads(ws.recv(timeout=TIMEOUT))
            channels.update({c["topic"]: c["id"] for c in doc.get("channels", [])})
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": i + 1, "channelId": c}
                                                                 for i, c in enumerate(channels.values())]}))
        out = launch.finish()  # and the client never reads again
    finally:
        sock.close()
    assert_episodes_match_evaluate(folder)
    assert "decision_timeout" not in out


def test_mtd_viz_serves_a_stack_started_by_hand(tmp_path):
    """mtd-viz beside mtd-play of the old bag: the client's scenes are the played observations."""
    from stack_helpers import NodeRun

    from mtd_ros.views.foxglove import SCENE_SCHEMA

    old = Path(__file__).parent / "data" / "json_scene_bag"
    viz = NodeRun.node("viz", tmp_path, {"port": 0, "wait_viewer": True})
    player = client = None
    try:
        deadline = time.monotonic() + 4 * TIMEOUT
        while not (match := URL_LINE.search(viz.log())):
            assert viz.proc.poll() is None and time.monotonic() < deadline, viz.log()
            time.sleep(0.05)
        client = FoxgloveClient(match.group(1))
        client.wait_for_channels(["/mtd/scene", "/mtd/ego", "/mtd/episode"], TIMEOUT)
        client.subscribe("/mtd/scene", "/mtd/episode")  # mtd-viz subscribes to the topics now
        player = NodeRun("player", ["-m", "mtd_ros_nodes.player", str(old), "--rate", "20", "--topics",
                                    "/mtd/observation", "/mtd/action", "/mtd/episode", "--wait-subscribers", "1"],
                         tmp_path)
        decode = protobuf_decoder(SCENE_SCHEMA.name, SCENE_SCHEMA.data)
        scenes, events = [], []
        assert player.wait() == 0, player.log()
        while (got := client.receive(timeout=5.0)) is not None:  # the player has published everything
            (scenes if got[0] == "/mtd/scene" else events).append(got[2])
    finally:
        if client is not None:
            client.close()
        for node in (player, viz):
            if node is not None:
                node.stop()
                node.kill()
    observations = [json.loads(m.text()) for m in bag.read_messages(old, ["/mtd/observation"])]
    assert [len(vehicle_entities(decode(s))) for s in scenes] == [len(vehicles(o)) for o in observations]
    assert len(events) == 2 and "served 19 observations to viewers (19 scenes)" in viz.log_path.read_text()
