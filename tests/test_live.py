"""mtd_ros.views.live in-process: a Foxglove WebSocket client gets the advertised channels and the scene of each
observation it is handed; a client that never reads does not slow ``handle`` down."""

from __future__ import annotations

import base64
import json
import socket
import time
from pathlib import Path

import pytest
from foxglove_helpers import SUBPROTOCOLS, FoxgloveClient, protobuf_decoder, vehicle_entities

from mtd_ros import bag
from mtd_ros.views.live import LiveView, episode_line
from mtd_ros.views.scene import vehicles

BAG = Path(__file__).parent / "data" / "json_scene_bag"
TOPICS = ["/mtd/observation", "/mtd/action", "/mtd/episode"]


@pytest.fixture(scope="module")
def messages():
    return [(m.topic, m.text()) for m in bag.read_messages(BAG, TOPICS)]


@pytest.fixture
def view():
    view = LiveView(TOPICS, port=0)
    yield view
    view.close()


def wait_until(condition, what: str, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"not in {timeout} s: {what}"
        time.sleep(0.01)


def test_a_client_gets_the_scene_of_every_observation(view, messages):
    assert view.url.startswith("ws://localhost:") and view.port > 0
    client = FoxgloveClient(view.url)
    try:
        client.wait_for_channels(["/mtd/scene", "/mtd/ego", "/mtd/log", "/tf", *TOPICS], 30)
        scene = client.channels["/mtd/scene"]
        decode = protobuf_decoder(scene["schemaName"], base64.b64decode(scene["schema"]))
        assert client.channels["/mtd/action"]["schemaName"] == "mtd_ros/Action"
        client.subscribe("/mtd/scene", "/mtd/log", "/tf")
        wait_until(view.watched, "the subscription reaches the server")
        for topic, text in messages:
            view.handle(topic, text)
        got = []
        while (message := client.receive(timeout=2.0)) is not None:
            got.append(message)
    finally:
        client.close()
    observations = [json.loads(text) for topic, text in messages if topic == "/mtd/observation"]
    scenes = [decode(p) for topic, _, p in got if topic == "/mtd/scene"]
    assert [len(vehicle_entities(s)) for s in scenes] == [len(vehicles(o)) for o in observations]
    assert sum(topic == "/tf" for topic, _, _ in got) == len(observations)
    logs = [p for topic, _, p in got if topic == "/mtd/log"]
    assert len(logs) == 2 and b"episode 0 (right, seed 2): arrived, return 10.28, 18 steps" in logs[1]


def test_nobody_watching_builds_no_scene(view, messages):
    for topic, text in messages:
        assert view.handle(topic, text)
    assert view.scenes == 0 and not view.handle("/mtd/other", "{}")


def test_a_client_that_never_reads_does_not_hold_up_handle(view, messages):
    """Subscribed to everything with a 4 KB receive buffer, then silent: 40 times the bag's observations still go."""
    from websockets.sync.client import connect

    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.connect(("127.0.0.1", view.port))
    ws = connect(view.url, sock=sock, subprotocols=SUBPROTOCOLS, max_queue=1, open_timeout=30).__enter__()
    try:
        channels: dict[str, int] = {}
        while "/mtd/scene" not in channels:
            channels.update({c["topic"]: c["id"] for c in json.loads(ws.recv(timeout=30)).get("channels", [])})
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": i + 1, "channelId": c}
                                                                 for i, c in enumerate(channels.values())]}))
        wait_until(view.watched, "the subscription reaches the server")
        observations = [(t, text) for t, text in messages if t == "/mtd/observation"] * 40
        for topic, text in observations:
            view.handle(topic, text)
        assert view.scenes == len(observations)  # ~20 MB of scenes, far beyond what the socket holds
    finally:
        sock.close()


def test_a_viewer_that_vanishes_leaves_the_view_serving_the_next(view, messages):
    import struct

    first = FoxgloveClient(view.url)
    first.wait_for_channels(["/mtd/scene"], 30)
    first.subscribe("/mtd/scene")
    wait_until(view.watched, "the subscription reaches the server")
    sock = first.ws.socket
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    sock.close()  # gone without a close frame: a reset
    observations = [(t, text) for t, text in messages if t == "/mtd/observation"]
    for topic, text in observations * 5:
        view.handle(topic, text)
    second = FoxgloveClient(view.url)
    try:
        second.wait_for_channels(["/mtd/scene"], 30)
        second.subscribe("/mtd/scene")
        deadline = time.monotonic() + 30
        while second.receive(timeout=0.2) is None:  # until its subscription is in: a scene comes through
            assert time.monotonic() < deadline, "the second viewer got nothing"
            view.handle(*observations[0])
        for topic, text in observations:
            view.handle(topic, text)
        got = []
        while (message := second.receive(timeout=2.0)) is not None:
            got.append(message)
        assert len(got) >= len(observations)  # (and what the loop above handed it after the first)
    finally:
        second.close()


def test_episode_lines():
    start = {"event": "start", "episode": 2, "task": "left", "seed": 7}
    assert episode_line(start) == "episode 2 (left, seed 7): start"
    end = {**start, "event": "end", "outcome": "crashed", "return": -9.5, "length": 12}
    assert episode_line(end) == "episode 2 (left, seed 7): crashed, return -9.50, 12 steps"


def test_the_layout_shows_the_scene_a_plot_of_speed_and_action_and_the_episode_log():
    layout = json.loads((Path(__file__).parents[1] / "layouts" / "mtd_live.json").read_text())
    panels = layout["configById"]
    assert {key.split("!")[0] for key in panels} == {"3D", "Plot", "RosOut"}

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(panels)
    served = {"/mtd/scene", "/mtd/ego", "/mtd/action", "/mtd/log"}
    three_d = next(v for k, v in panels.items() if k.startswith("3D!"))
    assert set(three_d["topics"]) == {"/mtd/scene"} and three_d["followTf"] == "ego"
    plot = next(v for k, v in panels.items() if k.startswith("Plot!"))
    paths = [p["value"] for p in plot["paths"] if p["enabled"]]
    assert "/mtd/ego.speed" in paths and "/mtd/ego.action" in paths
    assert {p.split(".")[0] for p in paths} <= served
    log = next(v for k, v in panels.items() if k.startswith("RosOut!"))
    assert log["topicToRender"] == "/mtd/log"


def test_the_launcher_adds_the_running_success_per_task_to_each_episode_line():
    from mtd_ros_nodes.launcher import Tally

    tally = Tally(["left", "right"], 4)
    prefix = "[INFO] [1.0] [simulator_ab12cd34]: "
    assert tally.add(prefix + "peers connected, starting") is None
    assert tally.add(prefix + "episode 0 (left, seed 0): timeout, return 0.03, 40 steps") == (
        "[launch] episode 1/4: left (seed 0) timeout in 40 steps | success so far: left 0/1, right 0/0")
    assert tally.add(prefix + "episode 1 (right, seed 0): arrived, return 10.55, 13 steps") == (
        "[launch] episode 2/4: right (seed 0) arrived in 13 steps | success so far: left 0/1, right 1/1")


def test_the_live_bench_says_what_it_does():
    import subprocess
    import sys

    out = subprocess.run([sys.executable, str(Path(__file__).parents[1] / "bench" / "live_overhead.py"), "--help"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.startswith("usage:"), out.stderr


def test_junk_on_a_stack_topic_is_refused_and_the_view_goes_on(view, messages):
    client = FoxgloveClient(view.url)
    try:
        client.wait_for_channels(["/mtd/scene"], 30)
        client.subscribe("/mtd/scene")
        wait_until(view.watched, "the subscription reaches the server")
        action = next(text for topic, text in messages if topic == "/mtd/action")
        assert not view.handle("/mtd/observation", action)  # a valid document, of the wrong kind
        assert not view.handle("/mtd/observation", "{not json")
        assert not view.handle("/mtd/episode", action)
        observation = next(text for topic, text in messages if topic == "/mtd/observation")
        assert view.handle("/mtd/observation", observation) and view.scenes == 1
    finally:
        client.close()


def test_the_server_listens_on_loopback_only(view):
    """/proc/net/tcp: the listening socket of the view's port is bound to 127.0.0.1, and no other is."""
    listening = []
    for name in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            rows = Path(name).read_text().splitlines()[1:]
        except OSError:
            continue
        for row in rows:
            local, state = row.split()[1], row.split()[3]
            address, port = local.rsplit(":", 1)
            if state == "0A" and int(port, 16) == view.port:  # 0A: LISTEN
                listening.append(address)
    assert listening == ["0100007F"]
