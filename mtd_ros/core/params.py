"""Typed ``key=value`` parameters: the one parser of command-line values and the check of a config's field types.

Policy specs (``name:key=value,...``), ``--scenario``, ``--hp`` and the simulator
node's ``scenario`` parameter all go through ``parse_assignments``; a config
dataclass checks what it is given with ``check_fields`` against its own field
types, so an error names the field and the type it expects.
"""

from __future__ import annotations

import dataclasses
import typing
from typing import Any, Iterable


class UsageError(ValueError):
    """A command-line or parameter value that cannot be used; the text says what to fix."""


def parse_value(value: str) -> bool | int | float | str:
    """``true``/``false`` as a bool (else "False" stays a truthy string), then int, float, or the text itself."""
    if value.lower() in ("true", "false"):
        return value.lower() == "true"
    for cast in (int, float):
        try:
            return cast(value)
        except ValueError:
            pass
    return value


def parse_assignments(items: Iterable[str] | None, what: str) -> dict[str, Any]:
    """``["key=value", ...]`` as a dict of typed values; ``what`` names the source in errors."""
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise UsageError(f"{what}: {item!r} is not key=value; write {key or 'KEY'}=VALUE")
        out[key] = parse_value(value)
    return out


_TYPE_NAMES = {bool: "a boolean (true or false)", int: "an integer", float: "a number", str: "a string"}


def _coerce(name: str, value: Any, expected: Any) -> Any:
    origin = typing.get_origin(expected)
    if origin is tuple:
        items = typing.get_args(expected)
        if isinstance(value, str):
            value = [parse_value(v.strip()) for v in value.split(",")]
        if not isinstance(value, (list, tuple)) or len(value) != len(items):
            kinds = ", ".join(_TYPE_NAMES.get(t, str(t)).split(" ", 1)[1] for t in items)
            raise UsageError(f"{name}: expected {len(items)} values ({kinds}) separated by commas, got {value!r}")
        return tuple(_coerce(f"{name}[{i}]", v, t) for i, (v, t) in enumerate(zip(value, items)))
    ok = {
        bool: isinstance(value, bool),
        int: isinstance(value, int) and not isinstance(value, bool),
        float: isinstance(value, (int, float)) and not isinstance(value, bool),
        str: isinstance(value, str),
    }.get(expected, True)
    if not ok:
        raise UsageError(f"{name}: expected {_TYPE_NAMES[expected]}, got {value!r}")
    return float(value) if expected is float else value


def check_fields(cls: type, changes: dict[str, Any], what: str) -> dict[str, Any]:
    """``changes`` checked against the field types of dataclass ``cls`` (bool, int, float, str, fixed tuples).

    Ints are taken for floats and a comma-separated string for a tuple; anything
    else of the wrong type raises ``UsageError`` naming the field and the type it
    expects. ``what`` names the parameters in the error about unknown ones.
    """
    hints = typing.get_type_hints(cls)
    known = sorted(f.name for f in dataclasses.fields(cls))
    unknown = sorted(set(changes) - set(known))
    if unknown:
        raise UsageError(f"unknown {what} parameter(s) {', '.join(unknown)}; known: {', '.join(known)}")
    return {name: _coerce(name, value, hints[name]) for name, value in changes.items()}
