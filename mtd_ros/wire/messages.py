"""Encode, decode and validate the JSON documents carried on the stack's topics.

The schemas in ``msgs_json/`` are the single source of truth for the wire format.
Every document names its schema and version (``"schema": "mtd_ros/Observation/1"``);
``decode`` refuses unknown schemas or versions, non-finite numbers, and matrices
whose shape does not match their feature names, with a message that names the field.

What a node takes from a topic may come from anyone on the DDS domain, so
``decode`` bounds it before parsing: at most ``MAX_DOCUMENT_SIZE`` characters and
``MAX_DEPTH`` levels of nesting (a cheap pre-scan; deeply nested JSON would
otherwise exhaust the parser's recursion), then at most ``MAX_ROWS`` matrix rows
and ``MAX_FEATURES`` features before the schema is checked. Every refusal is a
``MessageError`` whose ``kind`` says which check refused it, for counting.
"""

from __future__ import annotations

import itertools
import json
import math
import re
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from typing import TYPE_CHECKING, Any

import numpy as np

from mtd_ros.wire.schema_check import Check, compile_schema

if TYPE_CHECKING:
    import jsonschema

OBSERVATION = "mtd_ros/Observation/1"
ACTION = "mtd_ros/Action/1"
EPISODE_EVENT = "mtd_ros/EpisodeEvent/1"
TEACHER = "mtd_ros/Teacher/1"
POLICY_INFO = "mtd_ros/PolicyInfo/1"
SWAP = "mtd_ros/Swap/1"
SCHEMAS: tuple[str, ...] = (OBSERVATION, ACTION, EPISODE_EVENT, TEACHER, POLICY_INFO, SWAP)

MAX_DOCUMENT_SIZE = 64 * 1024
"""characters (bytes, for bytes) of one document; an observation of 10 vehicles is ~1.2 KB"""
MAX_DEPTH = 8
"""levels of nesting of arrays and objects; the schemas need 3 (document, matrix, row)"""
MAX_ROWS = 256
"""rows of an observation matrix (vehicles)"""
MAX_FEATURES = 64
"""columns of an observation matrix"""
_MAX_REASON = 300
"""characters of a refusal's text: a field's value is quoted in it, and may be huge"""

_STRING = re.compile(r'"(?:[^"\\]|\\.)*"')
_NOT_BRACKET = re.compile(r"[^\[\]{}]+")
_NOT_BRACKET_OR_QUOTE = bytes(c for c in range(256) if c not in b'[]{}"')


class MessageError(ValueError):
    """A document that is not valid for its schema; the text says which field and why.

    ``kind`` names the check that refused it: ``size``, ``depth``, ``json``,
    ``non_finite``, ``schema``, ``limit`` (rows, features) or ``shape``.
    """

    def __init__(self, message: str, kind: str = "schema") -> None:
        if len(message) > _MAX_REASON:
            message = message[:_MAX_REASON] + f"... ({len(message)} characters)"
        super().__init__(message)
        self.kind = kind


def _too_deep(text: str | bytes, limit: int) -> bool:
    """Whether ``text`` nests arrays / objects deeper than ``limit``, scanned without parsing it.

    Brackets inside strings do not count. A document with few brackets is passed at
    once; otherwise the brackets alone are kept and the innermost pairs removed
    ``limit`` times: whatever pair remains was nested deeper (C-level passes, a few
    microseconds for an observation).
    """
    if isinstance(text, str):
        if text.count("[") + text.count("{") <= limit:
            return False
        data = text.encode("utf-8", errors="surrogatepass")
    else:
        if text.count(b"[") + text.count(b"{") <= limit:
            return False
        data = text
    brackets = _brackets(data)
    if brackets is None:  # a string holds a bracket: the regex strips strings properly
        text = data.decode("utf-8", errors="replace")
        brackets = _NOT_BRACKET.sub("", _STRING.sub("", text)).encode()
    for _ in range(limit):
        shorter = brackets.replace(b"[]", b"").replace(b"{}", b"")
        if len(shorter) == len(brackets):
            return False  # no pair left: balanced within the limit, or malformed (the parser says how)
        brackets = shorter
    return b"[]" in brackets or b"{}" in brackets


def _brackets(data: bytes) -> bytes | None:
    """The brackets of ``data`` outside strings, or None when a string holds one (or a quote is unpaired).

    Escaped backslashes, then escaped quotes, are dropped (left to right, as JSON
    reads them); then everything but brackets and quotes; then every empty string
    ``""``. A quote left over means a string held a bracket: a bracket inside a
    string has an odd number of quotes before it, and dropping pairs keeps that odd.
    """
    kept = data.replace(b"\\\\", b"").replace(b'\\"', b"").translate(None, _NOT_BRACKET_OR_QUOTE)
    kept = kept.replace(b'""', b"")
    return None if b'"' in kept else kept


@lru_cache(maxsize=None)
def _schema(schema_id: str) -> dict:
    name = schema_id.split("/")[1]
    return json.loads(resources.files("mtd_ros.msgs_json").joinpath(f"{name}.json").read_text())


@lru_cache(maxsize=None)
def _validator(schema_id: str) -> jsonschema.protocols.Validator:
    """jsonschema's validator: the reference, and the one that says why a document is refused."""
    import jsonschema

    schema = _schema(schema_id)
    cls = jsonschema.validators.validator_for(schema)
    cls.check_schema(schema)
    return cls(schema)


@lru_cache(maxsize=None)
def _fast_check(schema_id: str) -> Check:
    """The schema compiled once (``mtd_ros.wire.schema_check``): True only for what jsonschema accepts."""
    return compile_schema(_schema(schema_id))


def schema_path(schema_id: str) -> str:
    """Path of the JSON Schema file for ``schema_id`` (for docs and tools)."""
    name = schema_id.split("/")[1]
    return str(resources.files("mtd_ros.msgs_json").joinpath(f"{name}.json"))


def _where(error: jsonschema.ValidationError) -> str:
    path = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in error.absolute_path)
    return path.lstrip(".") or "(document)"


def _reject_constant(name: str) -> float:
    raise MessageError(f"non-finite number {name} is not allowed (JSON has no NaN or Infinity)", "non_finite")


_ENCODER = json.JSONEncoder(allow_nan=False, separators=(",", ":"))
_DECODER = json.JSONDecoder(parse_constant=_reject_constant)
"""made once: ``json.dumps`` / ``json.loads`` with options build a new one per call"""


def _parse(text: str | bytes) -> Any:
    """``json.loads(text, parse_constant=_reject_constant)``, bytes decoded as ``json.loads`` decodes them."""
    if isinstance(text, (bytes, bytearray)):
        text = text.decode(json.detect_encoding(text), "surrogatepass")
    return _DECODER.decode(text)


def _check_finite(value: Any, path: str = "") -> None:
    if isinstance(value, float) and not math.isfinite(value):
        raise MessageError(f"{path or '(document)'}: non-finite number {value} is not allowed", "non_finite")
    if isinstance(value, dict):
        for k, v in value.items():
            _check_finite(v, f"{path}.{k}" if path else k)
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _check_finite(v, f"{path}[{i}]")


def validate(doc: Any, expected: str | None = None) -> dict:
    """Check ``doc`` against the schema it names (and that it is ``expected``, if given)."""
    if not isinstance(doc, dict):
        raise MessageError(f"a message must be a JSON object, got {type(doc).__name__}")
    schema_id = doc.get("schema")
    if schema_id not in SCHEMAS:
        known = ", ".join(SCHEMAS)
        raise MessageError(f"schema: unknown schema or version {schema_id!r}; known: {known}")
    if expected is not None and schema_id != expected:
        raise MessageError(f"schema: expected {expected!r}, got {schema_id!r}")
    if schema_id == OBSERVATION:
        for key, limit in (("matrix", MAX_ROWS), ("features", MAX_FEATURES)):
            value = doc.get(key)
            if isinstance(value, list) and len(value) > limit:
                raise MessageError(f"{key}: {len(value)} entries, at most {limit} are accepted", "limit")
    if not _fast_check(schema_id)(doc):  # not shown valid: the reference checks say why
        _check_finite(doc)
        # the first few errors suffice (a huge wrong array has one per item); sorted, the report is stable
        errors = sorted(itertools.islice(_validator(schema_id).iter_errors(doc), 16),
                        key=lambda e: [(isinstance(p, str), p) for p in e.absolute_path])
        if errors:
            e = errors[0]
            raise MessageError(f"{_where(e)}: {e.message}")
    if schema_id == OBSERVATION:
        width = len(doc["features"])
        for i, row in enumerate(doc["matrix"]):
            if len(row) != width:
                raise MessageError(f"matrix[{i}]: has {len(row)} values but there are {width} features", "shape")
    return doc


def encode(doc: dict) -> str:
    """Validate and serialise a document to the JSON text put in ``std_msgs/String.data``."""
    validate(doc)
    return _ENCODER.encode(doc)


def decode(text: str | bytes, expected: str | None = None) -> dict:
    """Parse and validate a document; raise ``MessageError`` saying what is wrong.

    The size and nesting bounds are checked before the text is parsed.
    """
    if len(text) > MAX_DOCUMENT_SIZE:
        raise MessageError(f"document of {len(text)} characters, at most {MAX_DOCUMENT_SIZE} are accepted", "size")
    if _too_deep(text, MAX_DEPTH):
        raise MessageError(f"nested deeper than {MAX_DEPTH} levels", "depth")
    try:
        doc = _parse(text)
    except MessageError:
        raise
    except (ValueError, RecursionError) as exc:  # JSONDecodeError, UnicodeDecodeError, an int of > 4300 digits
        raise MessageError(f"not valid JSON: {exc}", "json") from None
    return validate(doc, expected)


def run_id_of(text: str | bytes) -> str | None:
    """The ``run_id`` a document names, read within the decoder's bounds and without validating it.

    None: it names none, or it is not a document at all (the recorder keeps such junk, as a bag should).
    """
    if len(text) > MAX_DOCUMENT_SIZE or _too_deep(text, MAX_DEPTH):
        return None
    try:
        doc = json.loads(text)
    except (ValueError, RecursionError):
        return None
    run = doc.get("run_id") if isinstance(doc, dict) else None
    return run if isinstance(run, str) else None


@dataclass(frozen=True)
class Observation:
    """One decision step as a policy sees it: physical values, ego in row 0."""

    episode: int
    step: int
    task: str
    seed: int
    features: tuple[str, ...]
    matrix: np.ndarray
    reward: float = 0.0
    done: bool = False
    outcome: str | None = None
    stamp: float = 0.0
    executed: int | None = None
    """the action executed on the step that led here (None at step 0)"""
    fallback: bool = False
    """that action was the realtime fallback, not a decision"""

    def column(self, name: str) -> np.ndarray:
        return self.matrix[:, self.features.index(name)]

    def to_doc(self) -> dict:
        return {
            "schema": OBSERVATION,
            "episode": int(self.episode),
            "step": int(self.step),
            "task": self.task,
            "seed": int(self.seed),
            "stamp": float(self.stamp),
            "features": list(self.features),
            "matrix": np.asarray(self.matrix, dtype=float).tolist(),
            "reward": float(self.reward),
            "done": bool(self.done),
            "outcome": self.outcome,
            "executed": None if self.executed is None else int(self.executed),
            "fallback": bool(self.fallback),
        }

    @classmethod
    def from_doc(cls, doc: dict) -> "Observation":
        return cls._from_valid(validate(doc, OBSERVATION))

    @classmethod
    def _from_valid(cls, doc: dict) -> "Observation":
        return cls(
            episode=doc["episode"],
            step=doc["step"],
            task=doc["task"],
            seed=doc["seed"],
            features=tuple(doc["features"]),
            matrix=np.asarray(doc["matrix"], dtype=np.float64),
            reward=float(doc["reward"]),
            done=doc["done"],
            outcome=doc["outcome"],
            stamp=float(doc["stamp"]),
            executed=doc.get("executed"),
            fallback=bool(doc.get("fallback", False)),
        )


def decode_observation(text: str | bytes) -> tuple[dict, Observation]:
    """``decode`` an Observation document and build the ``Observation``, validating it once."""
    doc = decode(text, OBSERVATION)
    return doc, Observation._from_valid(doc)


def action_doc(episode: int, step: int, action: int, policy: str, latency_ms: float, run_id: str | None = None) -> dict:
    """``run_id``: the run of the observation answered, if it named one."""
    from mtd_ros.core.tasks import ACTIONS

    doc = {
        "schema": ACTION,
        "episode": int(episode),
        "step": int(step),
        "action": int(action),
        "action_name": ACTIONS[int(action)],
        "policy": policy,
        "latency_ms": max(0.0, float(latency_ms)),
    }
    if run_id:
        doc["run_id"] = run_id
    return doc


def teacher_doc(episode: int, step: int, action: int, teacher: str, latency_ms: float, searched: bool) -> dict:
    from mtd_ros.core.tasks import ACTIONS

    return {
        "schema": TEACHER,
        "episode": int(episode),
        "step": int(step),
        "action": int(action),
        "action_name": ACTIONS[int(action)],
        "teacher": teacher,
        "latency_ms": max(0.0, float(latency_ms)),
        "searched": bool(searched),
    }


def swap_doc(episode: int, step: int, old: tuple[str, str], new: tuple[str, str]) -> dict:
    """The simulator follows ``new`` instead of ``old`` from ``step`` on; each is (node name, action topic)."""
    return {"schema": SWAP, "episode": int(episode), "step": int(step), "from": old[0], "to": new[0],
            "from_topic": old[1], "to_topic": new[1]}


def episode_event_doc(event: str, episode: int, task: str, seed: int, **end: Any) -> dict:
    """``end`` takes outcome, return, length (and fallbacks) for an ``end`` event."""
    doc = {"schema": EPISODE_EVENT, "event": event, "episode": int(episode), "task": task, "seed": int(seed)}
    doc.update(end)
    return doc
