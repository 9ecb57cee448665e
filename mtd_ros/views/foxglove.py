"""A Foxglove 3D scene of the intersection, in the bag beside the ROS topics and on the live view.

The messages are foxglove-sdk's own types (``foxglove.messages``): each observation
becomes one ``foxglove.SceneUpdate``, protobuf-encoded, its schema the SDK's
(``SceneUpdate.get_schema()``: name ``foxglove.SceneUpdate``, encoding ``protobuf``).
Foxglove (or Lichtblick) draws, in frame ``map``:

- entity ``map``: the road surface (grey triangles) and the lane borders;
- entity ``route``: the ego's route for the episode's task (orange);
- entity ``ego`` and one entity ``vehicle/<row>`` per other present vehicle: a
  5 x 2 x 1.5 m cube (the ego red) with a label (the row, the speed; over the ego
  also the task, the step and the outcome); metadata ``episode``, ``step``, ``row``.

Each update first deletes every entity older than itself, then carries the whole
picture, so a vehicle that left the observation leaves the scene and a seek in
Foxglove (which shows the latest message of each topic) needs nothing earlier.
zstd chunks store the repeated map almost for free. ``ego_transform`` gives the
frame ``ego`` (the ego's pose in ``map``), so the 3D panel can follow the car.

highway-env's y axis points south, Foxglove's (right-handed, z up) north: y and the
heading are mirrored, so a left turn is a left turn in both.

Bags written before foxglove-sdk carry the scene as JSON (``jsonschema``); they still
open and render (the scene is not read back), and ``mtd bag scene`` rewrites one
with the current scene (``tests/data/json_scene_bag``).
"""

from __future__ import annotations

import math
import os
from functools import lru_cache

import numpy as np
from foxglove.messages import (
    Color,
    CubePrimitive,
    FrameTransform,
    KeyValuePair,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneEntityDeletion,
    SceneEntityDeletionType,
    SceneUpdate,
    TextPrimitive,
    Timestamp,
    TriangleListPrimitive,
    Vector3,
)

from mtd_ros.bag import BagWriter, TopicType, info, read_messages, string_from_cdr
from mtd_ros.views.scene import (
    CONTINUOUS,
    STRIPED,
    VEHICLE_LENGTH,
    VEHICLE_WIDTH,
    Vehicle,
    lanes,
    vehicles,
)
from mtd_ros.wire.messages import OBSERVATION, MessageError, decode

SCENE_TOPIC = "/mtd/scene"
FRAME = "map"
EGO_FRAME = "ego"
VEHICLE_HEIGHT = 1.5
SCENE_SCHEMA = SceneUpdate.get_schema()
SCHEMA_NAME = SCENE_SCHEMA.name
SCENE_KIND = TopicType(name=SCENE_SCHEMA.name, message_encoding=SCENE_SCHEMA.encoding,
                       schema_encoding=SCENE_SCHEMA.encoding, schema_text=SCENE_SCHEMA.data)
"""how the scene topic is stored in the MCAP file: the SDK's protobuf schema and encoding"""

EGO_RGBA = (0.84, 0.16, 0.16, 1.0)
OTHER_RGBA = (0.24, 0.35, 0.50, 1.0)
ROUTE_RGBA = (0.96, 0.64, 0.38, 0.9)
ROAD_RGBA = (0.74, 0.74, 0.74, 1.0)
LINE_RGBA = (0.25, 0.25, 0.25, 1.0)
STRIPE_RGBA = (1.0, 1.0, 1.0, 1.0)
TEXT_RGBA = (0.1, 0.1, 0.1, 1.0)


def _color(rgba: tuple[float, float, float, float]) -> Color:
    return Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def _point(x: float, y: float, z: float = 0.0) -> Point3:
    return Point3(x=float(x), y=-float(y), z=float(z))  # highway-env y (south) -> Foxglove y (north)


def _yaw(heading: float) -> Quaternion:
    yaw = -heading
    return Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def _pose(x: float = 0.0, y: float = 0.0, z: float = 0.0, heading: float = 0.0) -> Pose:
    return Pose(position=Vector3(x=float(x), y=-float(y), z=float(z)), orientation=_yaw(heading))


def stamp(ns: int) -> Timestamp:
    sec, nsec = divmod(int(ns), 10**9)
    return Timestamp(sec, nsec)


def _line(points: np.ndarray, rgba: tuple, thickness: float,
          kind: LinePrimitiveLineType = LinePrimitiveLineType.LineStrip, z: float = 0.02) -> LinePrimitive:
    return LinePrimitive(type=kind, pose=_pose(), thickness=thickness, points=[_point(x, y, z) for x, y in points],
                         color=_color(rgba))


def _dashes(border: np.ndarray, dash: float = 3.0) -> np.ndarray:
    """Segment end points (for LINE_LIST) of a dashed line along ``border``: ``dash`` m on, ``dash`` m off."""
    seg = np.linalg.norm(np.diff(border, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    marks = np.arange(0.0, s[-1] - dash, 2 * dash)
    starts = np.column_stack([np.interp(marks, s, border[:, i]) for i in (0, 1)])
    ends = np.column_stack([np.interp(marks + dash, s, border[:, i]) for i in (0, 1)])
    return np.stack([starts, ends], axis=1).reshape(-1, 2)


@lru_cache(maxsize=1)
def _map_primitives() -> tuple[list[TriangleListPrimitive], list[LinePrimitive]]:
    """The intersection (built once): road surface triangles and lane borders."""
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
    lines = borders + [_line(np.vstack([_dashes(b) for b in stripes]), STRIPE_RGBA, 0.15,
                             kind=LinePrimitiveLineType.LineList)]
    return [TriangleListPrimitive(pose=_pose(), points=surface, color=_color(ROAD_RGBA))], lines


@lru_cache(maxsize=3)
def _route_line(task: str) -> LinePrimitive:
    from mtd_ros.sim.env import ego_route

    return _line(ego_route(task, spacing=2.0).xy, ROUTE_RGBA, 0.6, z=0.05)


def prepare() -> None:
    """Build the map and the routes now (highway-env's road network: about a second), not at the first scene."""
    from mtd_ros.core.tasks import TASKS

    _map_primitives()
    for task in TASKS:
        _route_line(task)


def vehicle_id(v: Vehicle) -> str:
    """The scene entity id of a vehicle: ``ego`` for row 0, else ``vehicle/<row>`` (its observation row)."""
    return "ego" if v.ego else f"vehicle/{v.row}"


def vehicle_label(doc: dict, v: Vehicle) -> str:
    if not v.ego:
        return f"{v.row} | {v.speed:.1f} m/s"
    label = f"ego | {doc['task']} | step {doc['step']} | {v.speed:.1f} m/s"
    return label + (f" | {doc['outcome']}" if doc.get("outcome") else "")


def scene_update(doc: dict, stamp_ns: int, present: list[Vehicle] | None = None) -> SceneUpdate:
    """The ``foxglove.SceneUpdate`` of one observation document: map, route and one entity per vehicle.

    ``present``: ``vehicles(doc)``, where the caller has it already.
    """
    t = stamp(stamp_ns)
    triangles, lines = _map_primitives()
    entities = [SceneEntity(timestamp=t, frame_id=FRAME, id="map", triangles=triangles, lines=lines),
                SceneEntity(timestamp=t, frame_id=FRAME, id="route", lines=[_route_line(doc["task"])])]
    for v in vehicles(doc) if present is None else present:
        cube = CubePrimitive(pose=_pose(v.x, v.y, VEHICLE_HEIGHT / 2, v.heading),
                             size=Vector3(x=VEHICLE_LENGTH, y=VEHICLE_WIDTH, z=VEHICLE_HEIGHT),
                             color=_color(EGO_RGBA if v.ego else OTHER_RGBA))
        text = TextPrimitive(pose=_pose(v.x, v.y, VEHICLE_HEIGHT + 1.5), billboard=True, font_size=14.0,
                             scale_invariant=True, color=_color(TEXT_RGBA), text=vehicle_label(doc, v))
        metadata = [KeyValuePair(key="episode", value=str(doc["episode"])),
                    KeyValuePair(key="step", value=str(doc["step"])), KeyValuePair(key="row", value=str(v.row))]
        entities.append(SceneEntity(timestamp=t, frame_id=FRAME, id=vehicle_id(v), metadata=metadata,
                                    cubes=[cube], texts=[text]))
    deletion = SceneEntityDeletion(timestamp=t, type=SceneEntityDeletionType.All)
    return SceneUpdate(deletions=[deletion], entities=entities)


def scene_bytes(doc: dict, stamp_ns: int) -> bytes:
    """``scene_update`` encoded (protobuf), as the bag stores it."""
    return scene_update(doc, stamp_ns).encode()


def ego_transform(doc: dict, stamp_ns: int, present: list[Vehicle] | None = None) -> FrameTransform | None:
    """Frame ``ego`` in ``map``: the ego's pose (None when the ego is not in the observation)."""
    ego = next((v for v in (vehicles(doc) if present is None else present) if v.ego), None)
    if ego is None:
        return None
    return FrameTransform(timestamp=stamp(stamp_ns), parent_frame_id=FRAME, child_frame_id=EGO_FRAME,
                          translation=Vector3(x=ego.x, y=-ego.y, z=0.0), rotation=_yaw(ego.heading))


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
            payload = scene_bytes(doc, log_time)
        except (MessageError, ValueError):
            self.skipped += 1
            return False
        self.writer.write(self.topic, payload, log_time)
        self.written += 1
        return True


def add_scene(source: str | os.PathLike, output: str | os.PathLike, observation_topic: str | None = None) -> int:
    """Copy the ROS topics of bag ``source`` into a new bag ``output`` with a scene topic; returns scenes written.

    The scene topic sits beside the observation topic (``/car1/mtd/observation`` ->
    ``/car1/mtd/scene``); a scene already in ``source`` (of any encoding, e.g. the
    JSON of older bags) is not copied: the new one replaces it.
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
