"""The compiled schema check accepts only what jsonschema (and the finite-number rule) accepts."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest

from mtd_ros.wire import messages as m
from mtd_ros.wire.fuzz import Fuzzer, template
from mtd_ros.wire.schema_check import (
    compile_schema,
    finite,
    finite_matrix,
    finite_numbers,
)


def reference_valid(doc, schema_id: str) -> bool:
    """jsonschema's verdict plus the decoder's finite-number rule: what ``validate`` accepted before."""
    try:
        m._check_finite(doc)
    except m.MessageError:
        return False
    return not any(True for _ in m._validator(schema_id).iter_errors(doc))


def policy_info() -> dict:
    return {"schema": m.POLICY_INFO, "node": "/decision", "policy": "rule", "spec": "rule", "params": {"a": [1.5]},
            "checkpoints": {"model.safetensors": "0" * 64}, "code": {"git_commit": None}}


def teacher() -> dict:
    return m.teacher_doc(2, 3, 1, "oracle", 0.5, True)


def start_event() -> dict:
    return m.episode_event_doc("start", 0, "left", 1, scenario={"w_c": 1.0, "style_weights": (0.3, 0.4)},
                               code={"git_commit": "abc", "extra": [1.0]}, schemas=list(m.SCHEMAS),
                               mode="lockstep", teacher=None)


TEMPLATES = {
    "observation": (m.OBSERVATION, lambda: template(m.OBSERVATION)),
    "action": (m.ACTION, lambda: template(m.ACTION)),
    "end_event": (m.EPISODE_EVENT, lambda: template(m.EPISODE_EVENT)),
    "start_event": (m.EPISODE_EVENT, start_event),
    "teacher": (m.TEACHER, teacher),
    "policy_info": (m.POLICY_INFO, policy_info),
}
VALUES = [None, True, False, 0, 1, -1, 2, 3, 1.0, -0.0, 0.5, -3.5, 1e308, 10**400, math.nan, math.inf, -math.inf,
          "", "x", "left", "end", "arrived", "slow_down", "mtd_ros/Action/1", [], [1], [1.0, "x"], ["a", "a"],
          {}, {"a": 1}, {"a": math.nan}, [[math.inf]], np.float64(1.0), np.int64(1), "0" * 64, (1, 2), (math.nan,)]


@pytest.mark.parametrize("name", sorted(TEMPLATES))
def test_templates_take_the_fast_path(name):
    schema_id, make = TEMPLATES[name]
    assert m._fast_check(schema_id)(make())
    assert reference_valid(make(), schema_id)


@pytest.mark.parametrize("name", sorted(TEMPLATES))
def test_no_mutation_is_accepted_that_jsonschema_refuses(name):
    """Every field of every template set to every value of VALUES, then removed; plus an extra field."""
    schema_id, make = TEMPLATES[name]
    check = m._fast_check(schema_id)
    keys = list(make()) + ["extra", "run_id"]
    accepted = 0
    for key, value in itertools.product(keys, VALUES):
        doc = make()
        doc[key] = value
        if check(doc):
            accepted += 1
            assert reference_valid(doc, schema_id), (key, value)
    for key in keys:
        doc = make()
        doc.pop(key, None)
        if check(doc):
            assert reference_valid(doc, schema_id), key
    assert accepted > 0


def test_matrix_cells_and_nested_values():
    schema_id = m.OBSERVATION
    check = m._fast_check(schema_id)
    for value in VALUES:
        for path in (("matrix", 1, 2), ("matrix", 0), ("features", 0)):
            doc = template(schema_id)
            target = doc
            for key in path[:-1]:
                target = target[key]
            target[path[-1]] = value
            if check(doc):
                assert reference_valid(doc, schema_id), (path, value)


@pytest.mark.parametrize("schema_id", [m.OBSERVATION, m.ACTION, m.EPISODE_EVENT])
def test_the_fuzzers_documents(schema_id):
    """Every case of the fuzzer that parses: fast-accepted ones are valid, and valid ones are mostly fast."""
    fuzzer = Fuzzer(seed=11)
    fast = valid = 0
    for _ in range(1500):
        text = fuzzer.case(schema_id, (3, 5)).text
        if len(text) > m.MAX_DOCUMENT_SIZE or m._too_deep(text, m.MAX_DEPTH):
            continue  # refused before any schema check
        try:
            doc = json.loads(text)
        except ValueError:
            continue
        if not isinstance(doc, dict) or doc.get("schema") != schema_id:
            continue
        ok = reference_valid(doc, schema_id)
        valid += ok
        if m._fast_check(schema_id)(doc):
            fast += 1
            assert ok, text[:300]
    assert fast == valid > 0


def test_finite_helpers():
    assert finite({"a": [1, 2.5, {"b": None}]}) and not finite({"a": [1, {"b": math.nan}]})
    assert finite_numbers([1, 2.5, -0.0]) and not finite_numbers([1.0, math.inf])
    assert not finite_numbers([1.0, True]) and not finite_numbers([10**400, 1.0]) and not finite_numbers("ab")
    assert finite_matrix([[1, 2.0], []]) and not finite_matrix([[1.0], [math.nan]]) and not finite_matrix([1.0])
    assert not finite_matrix([[1e308], [1e308]])  # an overflow of finite values: not shown finite, the slow path decides


@pytest.mark.parametrize("schema", [
    {"type": "string", "format": "date"},
    {"anyOf": [{"type": "string"}]},
    {"oneOf": [{"type": "integer"}, {"type": "number"}]},
    {"oneOf": [{"type": "null"}, {"minimum": 0}]},
    {"if": {"required": ["a"]}, "then": {"required": ["b"]}},
    {"type": "integer", "properties": {"a": {}}},
])
def test_what_it_cannot_decide_exactly_does_not_compile(schema):
    with pytest.raises(ValueError):
        compile_schema(schema)


def test_every_message_schema_compiles():
    for schema_id in m.SCHEMAS:
        assert callable(m._fast_check(schema_id))
