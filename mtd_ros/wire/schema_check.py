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

The schema becomes the source of one Python function (``source(schema)`` shows
it), straight-line checks and loops with no call per field: jsonschema's
validator took ~1.5 ms per observation, this takes a few tens of µs.
"""

from __future__ import annotations

import re
from itertools import chain
from typing import Any, Callable

Check = Callable[[Any], bool]

ANNOTATIONS = frozenset({"$schema", "$id", "title", "description"})
SUPPORTED = ANNOTATIONS | {"type", "const", "enum", "minimum", "maximum", "minLength", "pattern", "minItems",
                           "uniqueItems", "items", "properties", "required", "additionalProperties", "oneOf",
                           "if", "then"}
TYPES: dict[str, tuple[type, ...]] = {"string": (str,), "integer": (int,), "number": (int, float),
                                      "boolean": (bool,), "null": (type(None),), "object": (dict,),
                                      "array": (list,)}
JSON_TYPES = frozenset({str, int, float, bool, type(None), dict, list})
NUMBERS = frozenset({int, float})
SCALARS = (str, int, bool, type(None))
NUMBER_ROW = {"type": "number"}
MATRIX = {"type": "array", "items": NUMBER_ROW}


def finite(value: Any) -> bool:
    """No float in ``value`` (a JSON value: nested lists, tuples and dicts) is NaN or infinite.

    Tuples count as arrays only here, where the schema leaves a value free (a start
    event's ``scenario`` holds some): jsonschema takes anything there.
    """
    t = type(value)
    if t is float:
        return value - value == 0.0
    if t is list or t is tuple:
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


def _python_types(node: dict) -> frozenset[type] | None:
    """The Python types a schema admits, as far as its own keywords say (None: any)."""
    if "type" in node:
        names = [node["type"]] if isinstance(node["type"], str) else node["type"]
        return frozenset(t for name in names for t in TYPES[name])
    values = [node["const"]] if "const" in node else node.get("enum")
    if values is None:
        return None
    return frozenset(t for x in values for t in ((int, float) if type(x) in (int, float) else (type(x),)))


class _Writer:
    """The function's source, line by line, and the constants it names."""

    def __init__(self) -> None:
        self.lines: list[str] = []
        self.names: dict[str, Any] = {"finite": finite, "finite_numbers": finite_numbers,
                                      "finite_matrix": finite_matrix, "NUMBERS": NUMBERS, "JSON_TYPES": JSON_TYPES,
                                      "SCALARS": SCALARS, "NoneType": type(None)}
        self.count = 0

    def const(self, value: Any) -> str:
        name = f"C{len(self.names)}"
        self.names[name] = value
        return name

    def var(self) -> str:
        self.count += 1
        return f"v{self.count}"

    def fail_if(self, pad: str, condition: str) -> None:
        self.lines.append(f"{pad}if {condition}:")
        self.lines.append(f"{pad}    return False")


def _node(w: _Writer, node: dict, v: str, pad: str) -> None:
    """Statements that ``return False`` unless ``v`` is valid for ``node`` and finite."""
    if not isinstance(node, dict):
        raise ValueError(f"a schema must be an object, got {node!r}")
    unknown = set(node) - SUPPORTED
    if unknown:
        raise ValueError(f"schema keywords {sorted(unknown)} are not compiled")
    kinds = _python_types(node)
    if "type" in node:
        allowed = sorted(kinds, key=lambda t: t.__name__)
        w.fail_if(pad, f"type({v}) is not {allowed[0].__name__}" if len(allowed) == 1
                  else f"type({v}) not in {w.const(frozenset(allowed))}")
    else:
        w.fail_if(pad, f"type({v}) not in JSON_TYPES")
    if kinds is None or float in kinds:
        w.fail_if(pad, f"type({v}) is float and {v} - {v} != 0.0")
    if "const" in node or "enum" in node:
        values = [node["const"]] if "const" in node else node["enum"]
        if not all(type(x) in SCALARS for x in values):
            raise ValueError(f"const / enum of {values!r}: only strings, integers, booleans and null are compiled")
        members = w.const(frozenset((type(x), x) for x in values))
        w.fail_if(pad, f"type({v}) not in SCALARS or (type({v}), {v}) not in {members}")
    if "minimum" in node:
        w.fail_if(pad, f"type({v}) in NUMBERS and {v} < {w.const(node['minimum'])}")
    if "maximum" in node:
        w.fail_if(pad, f"type({v}) in NUMBERS and {v} > {w.const(node['maximum'])}")
    if "minLength" in node:
        w.fail_if(pad, f"type({v}) is str and len({v}) < {int(node['minLength'])}")
    if "pattern" in node:
        w.fail_if(pad, f"type({v}) is str and {w.const(re.compile(node['pattern']))}.search({v}) is None")
    if kinds is None or list in kinds:
        _array(w, node, v, pad, guard=kinds != {list})
    if kinds is None or dict in kinds:
        _object(w, node, v, pad, guard=kinds != {dict})
    elif {"properties", "required", "additionalProperties"} & set(node):
        raise ValueError("object keywords in a schema whose type is not object")
    if "oneOf" in node:
        _one_of(w, node["oneOf"], v, pad)
    if "if" in node:
        _if_then(w, node, v, pad)
    elif "then" in node:
        raise ValueError("then without if")


def _array(w: _Writer, node: dict, v: str, pad: str, guard: bool) -> None:
    """``guard``: ``v`` may be other than a list (the checks apply to lists only)."""
    inner = pad + "    " if guard else pad
    if guard:
        w.lines.append(f"{pad}if type({v}) is list:")
    if "minItems" in node:
        w.fail_if(inner, f"len({v}) < {int(node['minItems'])}")
    items = node.get("items")
    if items == NUMBER_ROW:
        w.fail_if(inner, f"not finite_numbers({v})")
    elif items == MATRIX:
        w.fail_if(inner, f"not finite_matrix({v})")
    elif items is not None:
        x = w.var()
        w.lines.append(f"{inner}for {x} in {v}:")
        _node(w, items, x, inner + "    ")
    else:
        w.fail_if(inner, f"not finite({v})")
    if node.get("uniqueItems"):
        w.fail_if(inner, f"not all(type(x) is str for x in {v}) or len(set({v})) != len({v})")


def _object(w: _Writer, node: dict, v: str, pad: str, guard: bool) -> None:
    props = node.get("properties", {})
    required = node.get("required", [])
    extra = node.get("additionalProperties", True)
    inner = pad + "    " if guard else pad
    if guard:
        w.lines.append(f"{pad}if type({v}) is dict:")
    if extra is False:
        w.fail_if(inner, f"not {v}.keys() <= {w.const(frozenset(props))}")
    if required:
        w.fail_if(inner, f"not {w.const(frozenset(required))} <= {v}.keys()")
    for key, sub in props.items():
        x = w.var()
        w.lines.append(f"{inner}if {key!r} in {v}:")
        w.lines.append(f"{inner}    {x} = {v}[{key!r}]")
        _node(w, sub, x, inner + "    ")
    if extra is not False:
        key, x = w.var(), w.var()
        w.lines.append(f"{inner}for {key}, {x} in {v}.items():")
        w.lines.append(f"{inner}    if {key} in {w.const(frozenset(props))}:")
        w.lines.append(f"{inner}        continue")
        if extra is True:
            w.fail_if(inner + "    ", f"not finite({x})")
        else:
            _node(w, extra, x, inner + "    ")


def _one_of(w: _Writer, branches: list[dict], v: str, pad: str) -> None:
    """Branches of disjoint types: the one whose types admit ``v`` must hold, and no other can."""
    kinds = [_python_types(b) for b in branches]
    if None in kinds or sum(map(len, kinds)) != len(frozenset().union(*kinds)):
        raise ValueError("oneOf: only branches of distinct JSON types are compiled (so at most one can match)")
    for i, (branch, types) in enumerate(zip(branches, kinds)):
        w.lines.append(f"{pad}{'if' if i == 0 else 'elif'} type({v}) in {w.const(types)}:")
        _node(w, branch, v, pad + "    ")
    w.lines.append(f"{pad}else:")
    w.lines.append(f"{pad}    return False")


def _if_then(w: _Writer, node: dict, v: str, pad: str) -> None:
    """``if: {properties: {key: {const: "text"}}}, then: ...``: the one form of ``if`` decided exactly here."""
    cond = node["if"]
    props = cond.get("properties") if set(cond) == {"properties"} else None
    if not props or not all(set(p) == {"const"} and isinstance(p["const"], str) for p in props.values()):
        raise ValueError(f"if {cond!r}: only properties with string consts are compiled")
    holds = " and ".join(f"({key!r} not in {v} or {v}[{key!r}] == {p['const']!r})" for key, p in props.items())
    w.lines.append(f"{pad}if type({v}) is not dict or ({holds}):")
    _node(w, node["then"], v, pad + "    ")


def source(schema: dict) -> tuple[str, dict[str, Any]]:
    """The Python source of the predicate of ``schema``, and the constants it names."""
    w = _Writer()
    w.lines.append("def check(v0):")
    _node(w, schema, "v0", "    ")
    w.lines.append("    return True")
    return "\n".join(w.lines) + "\n", w.names


def compile_schema(schema: dict) -> Check:
    """The predicate of ``schema`` (a JSON Schema object); ``ValueError`` for what it cannot compile exactly."""
    text, names = source(schema)
    namespace = dict(names)
    exec(compile(text, f"<schema {schema.get('$id', '')}>", "exec"), namespace)
    return namespace["check"]
