"""A Foxglove 3D scene of the intersection, written into the bag beside the ROS topics.

Each observation becomes one ``foxglove.SceneUpdate`` message on the scene topic
(default ``/mtd/scene``): MCAP message encoding ``json``, schema encoding
``jsonschema`` with Foxglove's SceneUpdate schema (``mtd_ros.views.foxglove_schema``).
Foxglove opens the bag and its 3D panel draws, in frame ``map``:

- entity ``map``: the road surface (grey triangles) and the lane borders;
- entity ``route``: the ego's route for the episode's task (orange);
- entity ``vehicles``: every present vehicle as a 5 x 2 x 1.5 m cube (the ego red),
  and a label over the ego with the task, step and speed.

Every message carries all three entities, so a seek in Foxglove (which shows the
latest message of each topic) always has the whole picture; zstd chunks store
the repeated map almost for free.

highway-env's y axis points south, Foxglove's (right-handed, z up) north: y and the
heading are mirrored, so a left turn is a left turn in both.
"""

from __future__ import annotations

import json
import math
import os
from functools import lru_cache

import numpy as np

from mtd_ros.bag import BagWriter, TopicType, info, read_messages, string_from_cdr
from mtd_ros.views.foxglove_schema import SCHEMA_NAME, scene_update_schema
from mtd_ros.views.scene import (
    CONTINUOUS,
    STRIPED,
    VEHICLE_LENGTH,
    VEHICLE_WIDTH,
    lanes,
    vehicles,
)
from mtd_ros.wire.messages import OBSERVATION, MessageError, decode

SCENE_TOPIC = "/mtd/scene"
FRAME = "map"
VEHICLE_HEIGHT = 1.5
SCENE_KIND = TopicType(name=SCHEMA_NAME, message_encoding="json", schema_encoding="jsonschema",
                       schema_text=json.dumps(scene_update_schema()).encode())
"""how the scene topic is stored in the MCAP file"""

EGO_RGBA = (0.84, 0.16, 0.16, 1.0)
OTHER_RGBA = (0.24, 0.35, 0.50, 1.0)
ROUTE_RGBA = (0.96, 0.64, 0.38, 0.9)
ROAD_RGBA = (0.74, 0.74, 0.74, 1.0)
LINE_RGBA = (0.25, 0.25, 0.25, 1.0)
STRIPE_RGBA = (1.0, 1.0, 1.0, 1.0)


def _color(rgba: tuple[float, float, float, float]) -> dict:
    return dict(zip("rgba", rgba))


def _point(x: float, y: float, z: float = 0.0) -> dict:
    # highway-env y (south) -> Foxglove y (north); centimetres are plenty and keep the JSON small
    return {"x": round(float(x), 2), "y": round(-float(y), 2), "z": round(float(z), 2)}


def _pose(x: float = 0.0, y: float = 0.0, z: float = 0.0, heading: float = 0.0) -> dict:
    yaw = -heading
    return {"position": _point(x, y, z), "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2),
                                                         "w": math.cos(yaw / 2)}}


def _stamp(ns: int) -> dict:
    sec, nsec = divmod(int(ns), 10**9)
    return {"sec": sec, "nsec": nsec}


def _line(points: np.ndarray, rgba: tuple, thickness: float, kind: int = 0, z: float = 0.02) -> dict:
    return {"type": kind, "pose": _pose(), "thickness": thickness, "scale_invariant": False,
            "points": [_point(x, y, z) for x, y in points], "color": _color(rgba), "colors": [], "indices": []}


def _dashes(border: np.ndarray, dash: float = 3.0) -> np.ndarray:
    """Segment end points (for LINE_LIST) of a dashed line along ``border``: ``dash`` m on, ``dash`` m off."""
    seg = np.linalg.norm(np.diff(border, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    marks = np.arange(0.0, s[-1] - dash, 2 * dash)
    starts = np.column_stack([np.interp(marks, s, border[:, i]) for i in (0, 1)])
    ends = np.column_stack([np.interp(marks + dash, s, border[:, i]) for i in (0, 1)])
    return np.stack([starts, ends], axis=1).reshape(-1, 2)


def entity(entity_id: str, stamp_ns: int, **primitives: list) -> dict:
    """A ``foxglove.SceneEntity`` in frame ``map`` that lives until replaced; unnamed primitive lists stay empty."""
    doc = {"timestamp": _stamp(stamp_ns), "frame_id": FRAME, "id": entity_id, "lifetime": {"sec": 0, "nsec": 0},
           "frame_locked": False, "metadata": []}
    for name in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models"):
        doc[name] = primitives.get(name, [])
    return doc


def map_entity(stamp_ns: int = 0) -> dict:
    """The intersection: road surface and lane borders."""
    surface, borders, stripes = [], [], []
    for lane in lanes(spacing=2.0):
        left, right = lane.borders
        for i in range(len(left) - 1):  # two triangles per quad between the borders
            a, b, c, d = left[i], left[i + 1], right[i + 1], right[i]
            surface += [_point(*a), _point(*b), _point(*c), _point(*a), _point(*c), _point(*d)]
        for border, kind in zip(lane.borders, lane.line_types):
            if kind >= CONTINUOUS:
                borders.append(_line(border, LINE_RGBA, 0.15))
            elif kind == STRIPED:
                stripes.append(border)
    lines = borders + [_line(np.vstack([_dashes(b) for b in stripes]), STRIPE_RGBA, 0.15, kind=2)]
    road = {"pose": _pose(), "points": surface, "color": _color(ROAD_RGBA), "colors": [], "indices": []}
    return entity("map", stamp_ns, triangles=[road], lines=lines)


@lru_cache(maxsize=1)
def _map() -> dict:
    return map_entity(0)


@lru_cache(maxsize=3)
def _route_line(task: str) -> dict:
    from mtd_ros.sim.env import ego_route

    return _line(ego_route(task, spacing=2.0).xy, ROUTE_RGBA, 0.6, z=0.05)


def scene_update(doc: dict, stamp_ns: int) -> dict:
    """The ``foxglove.SceneUpdate`` of one observation document (map, route and vehicles)."""
    cubes, texts = [], []
    for v in vehicles(doc):
        cubes.append({"pose": _pose(v.x, v.y, VEHICLE_HEIGHT / 2, v.heading),
                      "size": {"x": VEHICLE_LENGTH, "y": VEHICLE_WIDTH, "z": VEHICLE_HEIGHT},
                      "color": _color(EGO_RGBA if v.ego else OTHER_RGBA)})
        if v.ego:
            label = f"{doc['task']} | step {doc['step']} | {v.speed:.1f} m/s"
            if doc.get("outcome"):
                label += f" | {doc['outcome']}"
            texts.append({"pose": _pose(v.x, v.y, VEHICLE_HEIGHT + 2.0), "billboard": True, "font_size": 14.0,
                          "scale_invariant": True, "color": _color((0.1, 0.1, 0.1, 1.0)), "text": label})
    return {"deletions": [], "entities": [
        {**_map(), "timestamp": _stamp(stamp_ns)},
        entity("route", stamp_ns, lines=[_route_line(doc["task"])]),
        entity("vehicles", stamp_ns, cubes=cubes, texts=texts),
    ]}


def scene_json(doc: dict, stamp_ns: int) -> str:
    """``scene_update`` as compact JSON text."""
    return json.dumps(scene_update(doc, stamp_ns), separators=(",", ":"), allow_nan=False)


class SceneRecorder:
    """Adds the scene topic to a ``BagWriter`` and writes one SceneUpdate per observation handed to it."""

    def __init__(self, writer: BagWriter, topic: str = SCENE_TOPIC) -> None:
        self.writer, self.topic = writer, topic
        writer.add_topic(topic, kind=SCENE_KIND)
        self.written = 0
        self.skipped = 0
        """observations that were not valid documents (nothing is drawn for them)"""

    def observe(self, data: bytes | str, log_time: int) -> bool:
        """Write the scene of one observation (its CDR ``std_msgs/String`` bytes or its JSON text)."""
        try:
            doc = decode(data if isinstance(data, str) else string_from_cdr(data), OBSERVATION)
            text = scene_json(doc, log_time)
        except (MessageError, ValueError):
            self.skipped += 1
            return False
        self.writer.write(self.topic, text.encode("utf-8"), log_time)
        self.written += 1
        return True


def add_scene(source: str | os.PathLike, output: str | os.PathLike, observation_topic: str | None = None) -> int:
    """Copy the ROS topics of bag ``source`` into a new bag ``output`` with a scene topic; returns scenes written.

    The scene topic sits beside the observation topic (``/car1/mtd/observation`` ->
    ``/car1/mtd/scene``); a scene already in ``source`` is not copied.
    """
    from mtd_ros.bag.recorded import choose_observation_topic

    obs_topic = choose_observation_topic(source, observation_topic)
    ros_topics = [t for t in info(source).topics if t.serialization == "cdr"]
    with BagWriter(output) as writer:
        for t in ros_topics:
            writer.add_topic(t.name, t.type_name)
        scenes = SceneRecorder(writer, obs_topic[: -len("observation")] + "scene")
        for msg in read_messages(source, [t.name for t in ros_topics]):
            writer.write(msg.topic, msg.data, msg.log_time, msg.publish_time)
            if msg.topic == obs_topic:
                scenes.observe(msg.data, msg.log_time)
    return scenes.written
