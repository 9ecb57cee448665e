"""The JSON Schema of ``foxglove.SceneUpdate``, as Foxglove publishes it (``schemas/jsonschema/SceneUpdate.json``).

Written down field by field from Foxglove's message reference (docs.foxglove.dev,
"SceneUpdate" and the primitives it contains): the same titles, property names,
types, enum values and required lists. Every sub-schema is inlined (no ``$ref``),
as in Foxglove's own generated files, because that is the form Foxglove's JSON
Schema reader is known to take. The optional provenance fields (``message_id``,
``lineage``) are left out: they are not required and this project writes none.
"""

from __future__ import annotations

from typing import Any

SCHEMA_NAME = "foxglove.SceneUpdate"


def _obj(title: str, properties: dict[str, Any], required: list[str] | None = None) -> dict[str, Any]:
    return {"title": title, "type": "object", "properties": properties,
            "required": list(properties) if required is None else required}


def _num() -> dict:
    return {"type": "number"}


def _array(items: dict) -> dict:
    return {"type": "array", "items": items}


def _time(title: str = "time", signed: bool = False) -> dict:
    sec = {"type": "integer"} if signed else {"type": "integer", "minimum": 0}
    return _obj(title, {"sec": sec, "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}, [])


def _vector3(title: str = "foxglove.Vector3") -> dict:
    return _obj(title, {"x": _num(), "y": _num(), "z": _num()})


def _quaternion() -> dict:
    return _obj("foxglove.Quaternion", {"x": _num(), "y": _num(), "z": _num(), "w": _num()})


def _pose() -> dict:
    return _obj("foxglove.Pose", {"position": _vector3(), "orientation": _quaternion()})


def _color() -> dict:
    return _obj("foxglove.Color", {"r": _num(), "g": _num(), "b": _num(), "a": _num()})


def _enum(title: str, values: list[str]) -> dict:
    return {"title": title, "oneOf": [{"title": name, "const": i} for i, name in enumerate(values)]}


def _indices() -> dict:
    return _array({"type": "integer", "minimum": 0})


def _primitives() -> dict[str, dict]:
    point3 = _vector3("foxglove.Point3")
    boolean, string = {"type": "boolean"}, {"type": "string"}
    return {
        "arrows": _obj("foxglove.ArrowPrimitive", {
            "pose": _pose(), "shaft_length": _num(), "shaft_diameter": _num(), "head_length": _num(),
            "head_diameter": _num(), "color": _color()}),
        "cubes": _obj("foxglove.CubePrimitive", {"pose": _pose(), "size": _vector3(), "color": _color()}),
        "spheres": _obj("foxglove.SpherePrimitive", {"pose": _pose(), "size": _vector3(), "color": _color()}),
        "cylinders": _obj("foxglove.CylinderPrimitive", {
            "pose": _pose(), "size": _vector3(), "bottom_scale": _num(), "top_scale": _num(), "color": _color()}),
        "lines": _obj("foxglove.LinePrimitive", {
            "type": _enum("foxglove.LineType", ["LINE_STRIP", "LINE_LOOP", "LINE_LIST"]), "pose": _pose(),
            "thickness": _num(), "scale_invariant": boolean, "points": _array(point3), "color": _color(),
            "colors": _array(_color()), "indices": _indices()}),
        "triangles": _obj("foxglove.TriangleListPrimitive", {
            "pose": _pose(), "points": _array(point3), "color": _color(), "colors": _array(_color()),
            "indices": _indices()}),
        "texts": _obj("foxglove.TextPrimitive", {
            "pose": _pose(), "billboard": boolean, "font_size": _num(), "scale_invariant": boolean,
            "color": _color(), "text": string}),
        "models": _obj("foxglove.ModelPrimitive", {
            "pose": _pose(), "scale": _vector3(), "color": _color(), "override_color": boolean, "url": string,
            "media_type": string, "data": {"type": "string", "contentEncoding": "base64"}}),
    }


def scene_update_schema() -> dict[str, Any]:
    """``foxglove.SceneUpdate``: entities to add or replace, and deletions."""
    key_value = _obj("foxglove.KeyValuePair", {"key": {"type": "string"}, "value": {"type": "string"}})
    entity = _obj("foxglove.SceneEntity", {
        "timestamp": _time(),
        "frame_id": {"type": "string"},
        "id": {"type": "string"},
        "lifetime": _time("duration", signed=True),
        "frame_locked": {"type": "boolean"},
        "metadata": _array(key_value),
        **{name: _array(item) for name, item in _primitives().items()},
    })
    deletion = _obj("foxglove.SceneEntityDeletion", {
        "timestamp": _time(),
        "type": _enum("foxglove.SceneEntityDeletionType", ["MATCHING_ID", "ALL"]),
        "id": {"type": "string"},
    })
    schema = _obj(SCHEMA_NAME, {"deletions": _array(deletion), "entities": _array(entity)})
    schema["description"] = "An update to the entities displayed in a 3D scene"
    return schema
