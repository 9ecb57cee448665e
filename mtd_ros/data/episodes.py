"""A bag's topics as whole, checked episodes: what the car saw, did and earned, step by step.

Every simulator in a bag (one per namespace: ``/pair0/mtd/observation`` ...) is
read on its own. An episode is kept only if it is whole and consistent: a start
and an end event, observations for steps ``0..T`` each exactly once and in order,
the last one ``done`` with the end event's outcome, an executed action and a
reward for every step, rewards summing to the recorded return, and no message of
it failing its schema. Anything else is refused with one of ``REASONS`` and
counted, never silently included. A file cut short by a killed recorder is read
up to its last complete chunk (as ``mtd bag recover`` would) and marked truncated.
"""

from __future__ import annotations

import json
import tempfile
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mtd_ros.bag import BagError, BagMessage, bag_files, read_messages, recover
from mtd_ros.core.scenario import FEATURES
from mtd_ros.data.dataset import NO_LABEL, Episode
from mtd_ros.wire.messages import (
    ACTION,
    EPISODE_EVENT,
    MAX_DOCUMENT_SIZE,
    OBSERVATION,
    POLICY_INFO,
    TEACHER,
    MessageError,
    decode,
)

KINDS = {"observation": OBSERVATION, "action": ACTION, "episode": EPISODE_EVENT, "teacher": TEACHER,
         "policy": POLICY_INFO}
"""topic name suffix -> the schema its documents must have"""

REASONS = ("no_start_event", "no_end_event", "missing_step", "duplicate_step", "out_of_order_step",
           "missing_action", "inconsistent_end", "inconsistent_return", "invalid_message", "no_scenario",
           "wrong_features")
RETURN_TOLERANCE = 1e-6


@dataclass
class BagEpisodes:
    """What one bag gave: its kept episodes, the refused ones by reason, and what describes them."""

    path: Path
    episodes: list[Episode] = field(default_factory=list)
    scenarios: list[dict[str, Any]] = field(default_factory=list)
    """the scenario of each kept episode (same order)"""
    refused: Counter = field(default_factory=Counter)
    invalid_messages: int = 0
    """documents that failed their schema (attributed to their episode where they name one)"""
    truncated: list[str] = field(default_factory=list)
    """files that had to be read up to their last complete chunk"""
    policies: dict[str, dict[str, Any]] = field(default_factory=dict)
    """namespace -> the PolicyInfo its decision node published"""
    code: dict[str, Any] = field(default_factory=dict)
    schemas: list[str] = field(default_factory=list)


@dataclass
class _Stream:
    """The raw documents of one episode of one simulator."""

    start: dict | None = None
    end: dict | None = None
    observations: list[dict] = field(default_factory=list)
    actions: dict[int, list[dict]] = field(default_factory=lambda: defaultdict(list))
    teacher: dict[int, int] = field(default_factory=dict)
    invalid: int = 0


def _split(topic: str) -> tuple[str, str]:
    """``/pair0/mtd/observation`` -> (``/pair0``, ``observation``)."""
    head, _, kind = topic.rpartition("/")
    namespace = head[: -len("/mtd")] if head.endswith("/mtd") else head
    return namespace, kind


def _messages(path: Path, result: BagEpisodes) -> list[BagMessage]:
    """Every message of the bag; a file without its index is read up to its last complete chunk."""
    out: list[BagMessage] = []
    for file in bag_files(path):
        try:
            out.extend(read_messages(file))
        except BagError:
            with tempfile.TemporaryDirectory() as tmp:
                fixed = Path(tmp) / "recovered.mcap"
                report = recover(file, fixed)
                if report.messages == 0 and not report.chunks:
                    raise BagError(f"{file}: not an MCAP bag, or nothing in it could be read "
                                   f"({report.stopped_at or 'no complete chunk'})") from None
                out.extend(read_messages(fixed))
            result.truncated.append(file.name)
    return out


def _lenient_episode(text: str) -> int | None:
    """The episode an invalid document names, if it names one (within the decoder's size bound)."""
    if len(text) > MAX_DOCUMENT_SIZE:
        return None
    try:
        doc = json.loads(text)
    except (ValueError, RecursionError):
        return None
    value = doc.get("episode") if isinstance(doc, dict) else None
    return value if isinstance(value, int) and not isinstance(value, bool) else None


def read_bag(path: str | Path) -> BagEpisodes:
    """Read a bag (folder or file) into checked episodes; raises ``BagError`` only if nothing is readable."""
    path = Path(path)
    result = BagEpisodes(path)
    streams: dict[tuple[str, int], _Stream] = defaultdict(_Stream)
    for msg in _messages(path, result):
        namespace, kind = _split(msg.topic)
        if kind not in KINDS:
            continue
        text = None
        try:
            text = msg.text()
            doc = decode(text, KINDS[kind])
        except (MessageError, BagError, ValueError):
            result.invalid_messages += 1
            episode = _lenient_episode(text) if text is not None else None
            if episode is not None and kind != "policy":
                streams[(namespace, episode)].invalid += 1
            continue
        if kind == "policy":
            result.policies[namespace] = doc
            continue
        s = streams[(namespace, doc["episode"])]
        if kind == "episode":
            if doc["event"] == "start":
                s.start = doc
            else:
                s.end = doc
        elif kind == "observation":
            s.observations.append(doc)
        elif kind == "action":
            s.actions[doc["step"]].append(doc)
        elif kind == "teacher":
            s.teacher[doc["step"]] = doc["action"]
    for (namespace, episode_id), s in sorted(streams.items()):
        episode, reason = _check(s, result.policies.get(namespace), f"{path.name}{namespace}")
        if reason:
            result.refused[reason] += 1
            continue
        result.episodes.append(episode)
        result.scenarios.append(s.start["scenario"])
        result.code = result.code or s.start.get("code", {})
        result.schemas = result.schemas or s.start.get("schemas", [])
    return result


def _check(s: _Stream, info: dict | None, source: str) -> tuple[Episode | None, str | None]:
    if s.invalid:
        return None, "invalid_message"
    if s.start is None:
        return None, "no_start_event"
    if s.end is None:
        return None, "no_end_event"
    if "scenario" not in s.start:
        return None, "no_scenario"
    steps = [o["step"] for o in s.observations]
    if len(steps) != len(set(steps)):
        return None, "duplicate_step"
    if steps != sorted(steps):
        return None, "out_of_order_step"
    if steps != list(range(len(steps))):
        return None, "missing_step"
    length = s.end["length"]
    last = s.observations[-1] if s.observations else None
    if last is None or not last["done"] or last["outcome"] != s.end["outcome"] or len(steps) != length + 1:
        return None, "inconsistent_end"
    if length == 0:
        return None, "inconsistent_end"
    if any(tuple(o["features"]) != FEATURES for o in s.observations):
        return None, "wrong_features"
    actions = []
    for t in range(length):
        executed = s.observations[t + 1].get("executed")
        if executed is None:  # a bag older than the executed field: the decision that answered the step
            answers = s.actions.get(t, [])
            executed = answers[0]["action"] if len(answers) == 1 else None
        if executed is None:
            return None, "missing_action"
        actions.append(executed)
    rewards = np.array([o["reward"] for o in s.observations[1:]], dtype=np.float64)
    if abs(rewards.sum() - s.end["return"]) > RETURN_TOLERANCE * max(1.0, abs(s.end["return"])):
        return None, "inconsistent_return"
    names = [a["policy"] for steps_ in s.actions.values() for a in steps_]
    policy = info["policy"] if info else (Counter(names).most_common(1)[0][0] if names else "unknown")
    teacher = None
    if s.teacher:
        teacher = np.array([s.teacher.get(t, NO_LABEL) for t in range(length)], dtype=np.int8)
    obs = np.array([o["matrix"] for o in s.observations[:-1]], dtype=np.float32)
    return Episode(s.start["task"], s.start["seed"], s.start["episode"], policy, s.end["outcome"], obs,
                   np.array(actions, dtype=np.int8), rewards.astype(np.float32), teacher, source), None
