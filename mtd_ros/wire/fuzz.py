"""Adversarial documents for the stack's topics: what a broken or hostile peer on the DDS domain could send.

``Fuzzer(seed).case(schema, context)`` draws one ``Case``: the text to publish in a
``std_msgs/String`` and its kind. Most kinds are invalid for any reader (bad JSON,
wrong types, NaN / Infinity, huge numbers, deep nesting, huge arrays, oversized
strings and documents, unknown schemas or versions, missing or extra fields, values
out of range, ragged matrices); ``decode`` must refuse each with a ``MessageError``.
Three kinds are well-formed but do not belong to the episode being driven, given
as ``context`` (episode, step): ``stale`` (a step already answered), ``future`` (a
step far ahead) and ``other_episode``; the simulator must ignore such actions, and
the decision node either drops such observations or answers them with an action
the simulator ignores. Seeded: the same seed gives the same cases.

``mtd_ros_nodes.fuzz`` publishes them at a running stack.
"""

from __future__ import annotations

import json
import random
from dataclasses import dataclass

import numpy as np

from mtd_ros.core.scenario import FEATURES
from mtd_ros.wire.messages import (
    ACTION,
    EPISODE_EVENT,
    OBSERVATION,
    Observation,
    action_doc,
    episode_event_doc,
)

SEMANTIC = ("stale", "future", "other_episode")
"""well-formed kinds: valid documents of the wrong (episode, step)"""
OTHER_EPISODE = 1_000_000
"""episode ids from here on are never driven: a stray document's episode"""


@dataclass(frozen=True)
class Case:
    kind: str
    text: str

    @property
    def well_formed(self) -> bool:
        return self.kind in SEMANTIC


def template(schema: str, episode: int = 0, step: int = 1) -> dict:
    """A valid document of ``schema`` (the fuzzer mutates copies of it)."""
    if schema == OBSERVATION:
        matrix = np.zeros((10, len(FEATURES)))
        matrix[:4] = [[1.0, 1.5 * i, -60.0 + 7 * i, 0.3, 8.0 - i, 1.57] for i in range(4)]
        return Observation(episode, step, "left", 0, FEATURES, matrix, stamp=float(step)).to_doc()
    if schema == ACTION:
        return action_doc(episode, step, 1, "fuzz", 0.5)
    if schema == EPISODE_EVENT:
        return episode_event_doc("end", episode, "left", 0, outcome="arrived", length=step, **{"return": 1.0})
    raise ValueError(f"unknown schema {schema!r}")


class Fuzzer:
    """A seeded stream of adversarial cases; ``weights`` says how often each kind comes."""

    WEIGHTS: dict[str, float] = {
        "not_json": 6, "truncated": 6, "empty": 1, "top_level": 3, "deep_array": 4, "deep_object": 3,
        "deep_in_field": 4, "huge_array": 3, "oversized_string": 2, "oversized_document": 0.5,
        "non_finite": 6, "huge_number": 4, "wrong_type": 10, "missing_field": 6, "extra_field": 4,
        "unknown_schema": 6, "out_of_range": 8, "ragged": 4, "control_characters": 2,
        "stale": 6, "future": 6, "other_episode": 6,
    }

    def __init__(self, seed: int = 0, weights: dict[str, float] | None = None) -> None:
        self.rng = random.Random(seed)
        self.weights = dict(weights or self.WEIGHTS)
        self.kinds = list(self.weights)

    def case(self, schema: str, context: tuple[int, int] = (0, 1), kind: str | None = None) -> Case:
        """One case; ``kind`` forces its kind (a run sends every kind once first, so none is left to chance)."""
        kind = kind or self.rng.choices(self.kinds, weights=[self.weights[k] for k in self.kinds])[0]
        if kind == "ragged" and schema != OBSERVATION:
            kind = "wrong_type"
        return Case(kind, getattr(self, f"_{kind}")(schema, *context))

    # ---- helpers -----------------------------------------------------------

    def _doc(self, schema: str, episode: int, step: int) -> dict:
        return template(schema, episode, step)

    def _text(self, doc: dict) -> str:
        return json.dumps(doc, separators=(",", ":"))

    def _field(self, doc: dict) -> str:
        return self.rng.choice([k for k in doc if k != "schema"])

    def _deep(self, depth: int) -> str:
        return "[" * depth + "]" * depth if self.rng.random() < 0.5 else '{"a":' * depth + "0" + "}" * depth

    # ---- invalid kinds -----------------------------------------------------

    def _not_json(self, schema: str, episode: int, step: int) -> str:
        choices = ["{this is not json", "nope{", "{'single': 'quotes'}", '{"a":1,}', "[1, 2", "\x00\x01\x02",
                   "{" + "".join(self.rng.choice("{}[]:,\"ab01") for _ in range(self.rng.randint(1, 200)))]
        return self.rng.choice(choices)

    def _truncated(self, schema: str, episode: int, step: int) -> str:
        text = self._text(self._doc(schema, episode, step))
        return text[: self.rng.randint(1, len(text) - 1)]

    def _empty(self, schema: str, episode: int, step: int) -> str:
        return self.rng.choice(["", " ", "\n"])

    def _top_level(self, schema: str, episode: int, step: int) -> str:
        return self.rng.choice(["[1, 2]", "42", '"observation"', "null", "true", "[]", "{}"])

    def _deep_array(self, schema: str, episode: int, step: int) -> str:
        depth = self.rng.choice([9, 50, 1000, 3000, 20000])
        return "[" * depth + "]" * depth

    def _deep_object(self, schema: str, episode: int, step: int) -> str:
        depth = self.rng.choice([9, 50, 1000, 3000, 10000])
        return '{"a":' * depth + "1" + "}" * depth

    def _deep_in_field(self, schema: str, episode: int, step: int) -> str:
        doc = self._doc(schema, episode, step)
        key = self._field(doc)
        doc[key] = "@DEEP@"
        return self._text(doc).replace('"@DEEP@"', self._deep(self.rng.choice([6, 100, 2500, 12000])))

    def _huge_array(self, schema: str, episode: int, step: int) -> str:
        doc = self._doc(schema, episode, step)
        rows = self.rng.choice([300, 2000, 30000])
        if schema == OBSERVATION:
            doc["matrix"] = [[0.0] * len(FEATURES)] * rows
        else:
            doc[self._field(doc)] = [0] * rows * 6
        return self._text(doc)

    def _oversized_string(self, schema: str, episode: int, step: int) -> str:
        doc = self._doc(schema, episode, step)
        key = self.rng.choice(["task", "features"] if schema == OBSERVATION else
                              ["policy", "action_name"] if schema == ACTION else ["task", "event"])
        blob = "x" * self.rng.choice([70_000, 300_000])
        doc[key] = [blob] if key == "features" else blob
        return self._text(doc)

    def _oversized_document(self, schema: str, episode: int, step: int) -> str:
        """A valid document padded past every limit: ~1.2 MB (over the recorder's 1 MiB) and 300 KB, in turn."""
        text = self._text(self._doc(schema, episode, step))
        self._oversized = getattr(self, "_oversized", 0) + 1
        return text[:-1] + " " * (1_200_000 if self._oversized % 2 else 300_000) + "}"

    def _non_finite(self, schema: str, episode: int, step: int) -> str:
        doc = self._doc(schema, episode, step)
        key = {"mtd_ros/Observation/1": "reward", "mtd_ros/Action/1": "latency_ms"}.get(schema, "return")
        doc[key] = "@X@"
        literal = self.rng.choice(["NaN", "Infinity", "-Infinity", "1e999", "-1e400"])
        if schema == OBSERVATION and self.rng.random() < 0.5:
            doc[key] = 0.0
            doc["matrix"][0][1] = "@X@"
        return self._text(doc).replace('"@X@"', literal)

    def _huge_number(self, schema: str, episode: int, step: int) -> str:
        doc = self._doc(schema, episode, step)
        doc["episode"] = "@N@"
        digits = self.rng.choice([5000, 20000])
        return self._text(doc).replace('"@N@"', "9" * digits)

    def _wrong_type(self, schema: str, episode: int, step: int) -> str:
        doc = self._doc(schema, episode, step)
        key = self._field(doc)
        wrong = [None, True, "3", [1], {"a": 1}, 1.5]  # (-0.0 would be a valid integer)
        doc[key] = self.rng.choice([w for w in wrong if type(w) is not type(doc[key])])
        if key == "outcome" and doc[key] is None:
            doc[key] = 7
        return self._text(doc)

    def _missing_field(self, schema: str, episode: int, step: int) -> str:
        doc = self._doc(schema, episode, step)
        required = [k for k in doc if k not in ("outcome", "return", "length", "fallbacks")]
        del doc[self.rng.choice(required)]
        return self._text(doc)

    def _extra_field(self, schema: str, episode: int, step: int) -> str:
        doc = self._doc(schema, episode, step)
        doc[self.rng.choice(["extra", "__proto__", "eval", "run"])] = self.rng.choice([1, "x", [1, 2]])
        return self._text(doc)

    def _unknown_schema(self, schema: str, episode: int, step: int) -> str:
        doc = self._doc(schema, episode, step)
        name = schema.rsplit("/", 1)[0]
        others = [s for s in (OBSERVATION, ACTION, EPISODE_EVENT) if s != schema]
        doc["schema"] = self.rng.choice([f"{name}/2", f"{name}/0", "mtd_ros/Unknown/1", name, "", 1, None,
                                         *others])
        return self._text(doc)

    def _out_of_range(self, schema: str, episode: int, step: int) -> str:
        doc = self._doc(schema, episode, step)
        changes = [("episode", -1), ("step", -3)]
        if schema == OBSERVATION:
            changes += [("task", "up"), ("stamp", -1.0), ("features", []), ("matrix", []),
                        ("outcome", "exploded"), ("features", ["x", "x", "y", "vx", "vy", "heading"])]
        elif schema == ACTION:
            changes += [("action", 3), ("action", -1), ("action_name", "turn_left"), ("latency_ms", -5.0),
                        ("policy", "")]
        else:
            changes += [("event", "middle"), ("task", "up"), ("outcome", "exploded"), ("length", -1)]
        key, value = self.rng.choice(changes)
        doc[key] = value
        return self._text(doc)

    def _ragged(self, schema: str, episode: int, step: int) -> str:
        doc = self._doc(schema, episode, step)
        row = self.rng.randrange(len(doc["matrix"]))
        doc["matrix"][row] = doc["matrix"][row][: self.rng.choice([0, 2, 5])] or [0.0] * 9
        return self._text(doc)

    def _control_characters(self, schema: str, episode: int, step: int) -> str:
        doc = self._doc(schema, episode, step)
        key = "task" if schema != ACTION else "action_name"
        doc[key] = self.rng.choice(["left\u0000", "\ud800", "ле\u202eft", "left\n", "\\"])
        return json.dumps(doc)

    # ---- well-formed, wrong (episode, step) ---------------------------------

    def _stale(self, schema: str, episode: int, step: int) -> str:
        if step < 2:
            return self._future(schema, episode, step)
        return self._text(self._doc(schema, episode, self.rng.randint(1, step - 1)))

    def _future(self, schema: str, episode: int, step: int) -> str:
        return self._text(self._doc(schema, episode, step + 1000 + self.rng.randrange(1000)))

    def _other_episode(self, schema: str, episode: int, step: int) -> str:
        return self._text(self._doc(schema, OTHER_EPISODE + self.rng.randrange(1000), step))
