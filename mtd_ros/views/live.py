"""The live Foxglove view of a drive: a Foxglove WebSocket server (foxglove-sdk) fed with the stack's messages.

``LiveView.handle(topic, text)`` takes each message as the stack's nodes publish it
(the resolved ROS topic name and the JSON document) and serves, to any Foxglove or
Lichtblick app connected to ``ws://<host>:<port>`` ("Open connection"):

- ``<ns>/mtd/scene`` (``foxglove.SceneUpdate``): the road, the lanes, the ego's route
  and every vehicle as a box labelled with its row and speed
  (``mtd_ros.views.foxglove.scene_update``, the same scene the bag gets);
- ``/tf`` (``foxglove.FrameTransform``): frame ``ego`` in ``map``, to follow the car;
- ``<ns>/mtd/ego`` (JSON): per observation the ego's speed, the step's reward, the
  action executed on the step that led there, episode, step, task, outcome;
- ``<ns>/mtd/log`` (``foxglove.Log``): one line per episode start and end;
- every stack topic it is handed, as received (JSON, its ``msgs_json`` schema): the
  driver's actions, each shadow decision node's (``/shadow/<name>/mtd/action``), the
  teacher's labels, the episode events, swaps.

Nothing here waits on a viewer: the SDK queues at most ``backlog`` messages per
client and drops the oldest beyond (a viewer that stops reading loses messages, the
drive does not slow down), and with nobody subscribed to the scene it is not even
built. The server binds 127.0.0.1 unless another host is named.
"""

from __future__ import annotations

import json
import time
from functools import lru_cache
from importlib import resources
from typing import Callable

import foxglove
from foxglove.channels import FrameTransformChannel, LogChannel, SceneUpdateChannel
from foxglove.messages import Log, LogLevel

from mtd_ros.views.foxglove import ego_transform, prepare, scene_update, stamp
from mtd_ros.views.scene import vehicles
from mtd_ros.wire.messages import EPISODE_EVENT, OBSERVATION, MessageError, decode

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
BACKLOG = 256
"""messages queued per client before the oldest is dropped (a scene is ~25 KB: a few MB per slow client)"""

KINDS = {"observation": "Observation", "action": "Action", "episode": "EpisodeEvent", "teacher": "Teacher",
         "swap": "Swap", "policy": "PolicyInfo"}
"""last part of a stack topic -> its schema in msgs_json"""

EGO_SCHEMA = {
    "title": "mtd_ros live ego", "type": "object",
    "properties": {
        "episode": {"type": "integer"}, "step": {"type": "integer"}, "task": {"type": "string"},
        "speed": {"type": "number", "description": "ego speed [m/s]"},
        "reward": {"type": "number", "description": "reward of the step that led here"},
        "action": {"type": "integer", "description": "action executed on the step that led here (0 slow down, "
                                                     "1 cruise, 2 speed up; -1 on step 0)"},
        "done": {"type": "boolean"}, "outcome": {"type": "string"},
    },
}


@lru_cache(maxsize=None)
def _msgs_schema(kind: str) -> foxglove.Schema:
    data = resources.files("mtd_ros.msgs_json").joinpath(f"{kind}.json").read_bytes()
    return foxglove.Schema(name=f"mtd_ros/{kind}", encoding="jsonschema", data=data)


def episode_line(doc: dict) -> str:
    """An episode event as one log line."""
    head = f"episode {doc['episode']} ({doc['task']}, seed {doc['seed']})"
    if doc["event"] != "end":
        return f"{head}: start"
    ret = doc.get("return")
    return (f"{head}: {doc.get('outcome')}" + (f", return {ret:.2f}" if isinstance(ret, (int, float)) else "")
            + (f", {doc['length']} steps" if "length" in doc else ""))


class LiveView:
    """A Foxglove WebSocket server and its channels; ``handle`` each stack message, ``close`` at the end."""

    def __init__(self, topics: tuple[str, ...] | list[str] = (), host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
                 name: str = "mtd-ros", backlog: int = BACKLOG) -> None:
        """Serve on ``host:port`` (port 0: any free one); ``topics``: the stack topics to advertise at once (a
        viewer that connects before the first message sees them; others are advertised when they first come)."""
        prepare()  # the map, before a viewer waits for the first scene (and before a drive starts)
        self.context = foxglove.Context()
        self.server = foxglove.start_server(name=name, host=host, port=port, context=self.context,
                                            message_backlog_size=backlog)
        self.host = host
        self.channels: dict[str, object] = {}
        self.tf = FrameTransformChannel("/tf", context=self.context)
        self.scenes = self.observations = 0
        for topic in topics:
            base, _, kind = topic.rpartition("/")
            if kind in KINDS:
                self._json(topic, _msgs_schema(KINDS[kind]))
            if kind == "observation":
                self._scene(base), self._ego(base)
            elif kind == "episode":
                self._log(base)

    @property
    def port(self) -> int:
        """The port it listens on (the one asked for, or the one the OS chose for port 0)."""
        return self.server.port

    @property
    def url(self) -> str:
        return f"ws://{'localhost' if self.host == DEFAULT_HOST else self.host}:{self.port}"

    def _channel(self, topic: str, make: Callable[[], object]) -> object:
        if topic not in self.channels:
            self.channels[topic] = make()
        return self.channels[topic]

    def _json(self, topic: str, schema: foxglove.Schema | dict) -> foxglove.Channel:
        return self._channel(topic, lambda: foxglove.Channel(topic, schema=schema, message_encoding="json",
                                                             context=self.context))

    def _scene(self, base: str) -> SceneUpdateChannel:
        return self._channel(f"{base}/scene", lambda: SceneUpdateChannel(f"{base}/scene", context=self.context))

    def _ego(self, base: str) -> foxglove.Channel:
        return self._json(f"{base}/ego", EGO_SCHEMA)

    def _log(self, base: str) -> LogChannel:
        return self._channel(f"{base}/log", lambda: LogChannel(f"{base}/log", context=self.context))

    def watched(self) -> bool:
        """Whether a viewer is subscribed to a scene topic."""
        return any(isinstance(c, SceneUpdateChannel) and c.has_sinks() for c in self.channels.values())

    def handle(self, topic: str, text: str, stamp_ns: int | None = None) -> bool:
        """Serve one stack message (its resolved topic and JSON text); False: not a stack topic or not valid."""
        base, _, kind = topic.rpartition("/")
        if kind not in KINDS:
            return False
        t = time.time_ns() if stamp_ns is None else stamp_ns
        self._json(topic, _msgs_schema(KINDS[kind])).log(text, log_time=t)
        if kind == "observation":
            return self.observation(base, text, t)
        if kind == "episode":
            try:
                doc = decode(text, EPISODE_EVENT)
            except (MessageError, ValueError):
                return False
            log = self._log(base)
            level = LogLevel.Info if doc.get("outcome") in (None, "arrived") else LogLevel.Warning
            log.log(Log(timestamp=stamp(t), level=level, message=episode_line(doc), name=base or "/"), log_time=t)
        return True

    def observation(self, base: str, text: str, t: int) -> bool:
        """The scene, the ego's frame and its speed, reward and action of one observation."""
        scene, ego = self._scene(base), self._ego(base)
        if not (scene.has_sinks() or ego.has_sinks() or self.tf.has_sinks()):
            return True  # nobody is watching: nothing to build
        try:
            doc = decode(text, OBSERVATION)
        except (MessageError, ValueError):
            return False
        self.observations += 1
        present = vehicles(doc)
        if scene.has_sinks():
            scene.log(scene_update(doc, t, present), log_time=t)
            self.scenes += 1
        transform = ego_transform(doc, t, present)
        if transform is not None:
            self.tf.log(transform, log_time=t)
        speed = next((v.speed for v in present if v.ego), None)
        executed = doc.get("executed")
        ego.log(json.dumps({"episode": doc["episode"], "step": doc["step"], "task": doc["task"],
                            "speed": speed if speed is not None else 0.0, "reward": doc["reward"],
                            "action": executed if isinstance(executed, int) else -1, "done": doc["done"],
                            "outcome": doc.get("outcome") or ""}), log_time=t)
        return True

    def close(self) -> None:
        self.server.stop()
