"""A JSON Schema compiled once into a Python predicate: the fast path of ``messages.validate``.

``compile_schema(schema)`` returns ``check(value) -> bool``. True means that ``value``
is valid for the schema *and* holds no non-finite float anywhere; False only means
"not shown valid": the caller then runs jsonschema, which says why (or accepts it
after all). The predicate is stricter than jsonschema where that is simpler (exact
Python types: ``1.0`` is no integer here, a numpy float no number; unique items only
among strings), never looser, so it can make validation faster but cannot let a
document through that jsonschema refuses (``tests/test_schema_check.py`` compares
the two on the fuzzer's cases). A keyword it does not know, or a ``oneOf`` / ``if``
it cannot decide exactly, fails the compilation: a schema that grows one must be
taught here, never checked loosely.
"""

from __future__ import annotations

import math
import re
from itertools import chain
from typing import Any, Callable

Check = Callable[[Any], bool]

ANNOTATIONS = frozenset({"$schema", "$id", "title", "description"})
TYPES: dict[str, tuple[type, ...]] = {"string": (str,), "integer": (int,), "number": (int, float),
                                      "boolean": (bool,), "null": (type(None),), "object": (dict,),
                                      "array": (list,)}
JSON_TYPES = frozenset({str, int, float, bool, type(None), dict, list})
NUMBERS = frozenset({int, float})


def finite(value: Any) -> bool:
    """No float in ``value`` (a JSON value: nested lists and dicts) is NaN or infinite."""
    t = type(value)
    if t is float:
        return value - value == 0.0
    if t is list:
        return all(map(finite, value))
    if t is dict:
        return all(map(finite, value.values()))
    return t in JSON_TYPES


def finite_numbers(values: Any) -> bool:
    """``values`` is a list of ints and finite floats (a matrix row): one C-level pass for the types, one sum.

    A NaN or infinity makes the sum non-finite; so can an overflow of finite values,
    which then only sends the row to the slow path.
    """
    if type(values) is not list or not set(map(type, values)) <= NUMBERS:
        return False
    try:
        total = sum(values)
    except OverflowError:  # an int too large for a float
        return False
    return total - total == 0


def finite_matrix(rows: Any) -> bool:
    """``rows`` is a list of lists of ints and finite floats, checked as one flat row."""
    if type(rows) is not list or not set(map(type, rows)) <= {list}:
        return False
    return finite_numbers(list(chain.from_iterable(rows)))


def _types_of(node: dict) -> frozenset[str] | None:
    """The JSON types a schema admits, as far as its own keywords say (None: any)."""
    if "type" in node:
        names = [node["type"]] if isinstance(node["type"], str) else node["type"]
        return frozenset("number" if n == "integer" else n for n in names)
    values = [node["const"]] if "const" in node else node.get("enum")
    if values is None:
        return None
    kinds = {bool: "boolean", int: "number", float: "number", str: "string", type(None): "null"}
    return frozenset(kinds[type(v)] for v in values)


def _hashable(values: list) -> frozenset:
    if not all(type(v) in (str, int, bool, type(None)) for v in values):
        raise ValueError(f"const / enum of {values!r}: only strings, integers, booleans and null are compiled")
    return frozenset((type(v), v) for v in values)


def _if_then(node: dict) -> Check:
    """``if: {properties: {key: {const: "text"}}}, then: ...``: the one form of ``if`` decided exactly here."""
    cond = node["if"]
    props = cond.get("properties") if set(cond) == {"properties"} else None
    if not props or not all(set(p) == {"const"} and isinstance(p["const"], str) for p in props.values()):
        raise ValueError(f"if {cond!r}: only properties with string consts are compiled")
    wanted = {key: p["const"] for key, p in props.items()}
    then = compile_schema(node["then"])

    def check(v: Any) -> bool:
        holds = type(v) is not dict or all(key not in v or v[key] == c for key, c in wanted.items())
        return not holds or then(v)

    return check


def _keywords(node: dict) -> list[Check]:
    checks: list[Check] = []
    kinds = _types_of(node)  # the checks of arrays and objects only where the node admits them
    if "type" in node:
        names = [node["type"]] if isinstance(node["type"], str) else node["type"]
        allowed = frozenset(t for name in names for t in TYPES[name])
        checks.append(lambda v: type(v) in allowed)
    if "const" in node or "enum" in node:
        members = _hashable([node["const"]] if "const" in node else node["enum"])
        checks.append(lambda v: type(v) in (str, int, bool, type(None)) and (type(v), v) in members)
    if "minimum" in node:
        low = node["minimum"]
        checks.append(lambda v: type(v) not in NUMBERS or v >= low)
    if "maximum" in node:
        high = node["maximum"]
        checks.append(lambda v: type(v) not in NUMBERS or v <= high)
    if "minLength" in node:
        n = node["minLength"]
        checks.append(lambda v: type(v) is not str or len(v) >= n)
    if "pattern" in node:
        rx = re.compile(node["pattern"])
        checks.append(lambda v: type(v) is not str or rx.search(v) is not None)
    if "minItems" in node:
        n = node["minItems"]
        checks.append(lambda v: type(v) is not list or len(v) >= n)
    if node.get("uniqueItems"):
        checks.append(lambda v: type(v) is not list or (all(type(x) is str for x in v) and len(set(v)) == len(v)))
    if "items" in node:
        if node["items"] == {"type": "number"}:
            checks.append(lambda v: type(v) is not list or finite_numbers(v))
        elif node["items"] == {"type": "array", "items": {"type": "number"}}:  # a matrix: rows of numbers
            checks.append(lambda v: type(v) is not list or finite_matrix(v))
        else:
            item = compile_schema(node["items"])
            checks.append(lambda v: type(v) is not list or all(map(item, v)))
    elif kinds is None or "array" in kinds:
        checks.append(lambda v: type(v) is not list or finite(v))
    if kinds is None or "object" in kinds:
        checks.append(_object(node))
    elif {"properties", "required", "additionalProperties"} & set(node):
        raise ValueError("object keywords in a schema whose type is not object")
    if "oneOf" in node:
        branches = node["oneOf"]
        kinds = [_types_of(b) for b in branches]
        if None in kinds or sum(map(len, kinds)) != len(frozenset().union(*kinds)):
            raise ValueError("oneOf: only branches of distinct JSON types are compiled (so at most one can match)")
        subs = [compile_schema(b) for b in branches]
        checks.append(lambda v: any(sub(v) for sub in subs))
    if "if" in node:
        checks.append(_if_then(node))
    elif "then" in node:
        raise ValueError("then without if")
    return checks


SCALAR_KEYWORDS = ANNOTATIONS | {"type", "const", "enum", "minimum", "maximum", "minLength"}


def _scalar(node: dict) -> Check | None:
    """One closure for a leaf (a string, number, boolean or null schema): most of a message's fields.

    None when ``node`` is not such a leaf; the general path then compiles it.
    """
    if not set(node) <= SCALAR_KEYWORDS or "type" not in node and "const" not in node and "enum" not in node:
        return None
    names = ([node["type"]] if isinstance(node["type"], str) else node["type"]) if "type" in node else None
    if names is not None and not set(names) <= {"string", "integer", "number", "boolean", "null"}:
        return None
    allowed = frozenset(t for name in names for t in TYPES[name]) if names is not None else JSON_TYPES
    members = _hashable([node["const"]] if "const" in node else node["enum"]) if "const" in node or "enum" in node \
        else None
    low, high = node.get("minimum", -math.inf), node.get("maximum", math.inf)
    length = node.get("minLength", 0)
    if members is None and float not in allowed and low == -math.inf and high == math.inf and not length:
        return lambda v: type(v) in allowed  # a boolean, null, integer without bounds or string without length

    def leaf(v: Any) -> bool:
        t = type(v)
        if t not in allowed:
            return False
        if t is float and v - v != 0.0:
            return False
        if members is not None and (t not in (str, int, bool, type(None)) or (t, v) not in members):
            return False
        if (t is int or t is float) and not low <= v <= high:
            return False
        return t is not str or len(v) >= length

    return leaf


def _object(node: dict) -> Check:
    """``properties``, ``required`` and ``additionalProperties`` (their checks apply to objects only)."""
    props = {key: compile_schema(sub) for key, sub in node.get("properties", {}).items()}
    required = tuple(node.get("required", ()))
    extra = node.get("additionalProperties", True)
    if extra is False:
        known = props.keys()

        def closed(v: Any) -> bool:
            if type(v) is not dict:
                return True
            if not v.keys() <= known:
                return False
            for key in required:
                if key not in v:
                    return False
            for key, value in v.items():
                if not props[key](value):
                    return False
            return True

        return closed
    rest: Check = finite if extra is True else compile_schema(extra)

    def open_(v: Any) -> bool:
        return type(v) is not dict or (all(key in v for key in required)
                                       and all(props.get(key, rest)(value) for key, value in v.items()))

    return open_


SUPPORTED = ANNOTATIONS | {"type", "const", "enum", "minimum", "maximum", "minLength", "pattern", "minItems",
                           "uniqueItems", "items", "properties", "required", "additionalProperties", "oneOf",
                           "if", "then"}


def compile_schema(node: dict) -> Check:
    """The predicate of ``node`` (a JSON Schema object); ``ValueError`` for what it cannot compile exactly."""
    if not isinstance(node, dict):
        raise ValueError(f"a schema must be an object, got {node!r}")
    unknown = set(node) - SUPPORTED
    if unknown:
        raise ValueError(f"schema keywords {sorted(unknown)} are not compiled")
    leaf = _scalar(node)
    if leaf is not None:
        return leaf
    checks = tuple(_keywords(node))

    def check(v: Any) -> bool:
        t = type(v)
        if t not in JSON_TYPES or (t is float and v - v != 0.0):
            return False
        for c in checks:
            if not c(v):
                return False
        return True

    return check
