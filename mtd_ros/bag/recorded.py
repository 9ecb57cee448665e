"""One episode of a bag, as the recorder wrote it: observations, actions, teacher and shadow actions.

Topics are found by the last part of their name, so namespaced stacks
(``/car1/mtd/observation``) and extra decision nodes work without configuration:

- ``.../observation``: the simulator's observations (one frame per step);
- ``.../action``: the action topic beside the observation topic (same prefix) is the
  one that drove the car; every other action topic (e.g. ``/shadow/gpt/mtd/action``)
  holds a shadow node's actions, recorded but never executed;
- ``.../teacher``: the privileged teacher's action per state (any document with
  ``episode``, ``step`` and ``action``);
- ``.../episode``: start / end events (outcome, return).

Documents that do not parse are skipped: a picture of what is there beats no picture.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

from mtd_ros.bag import BagError, read_messages, topic_names
from mtd_ros.core.tasks import ACTIONS


class EpisodeNotFound(BagError):
    """The episode id is not in the bag; ``present`` lists the ids that are."""

    def __init__(self, path: str | os.PathLike, episode: int, present: list[int]) -> None:
        self.present = present
        listed = id_ranges(present) if present else "none"
        super().__init__(f"episode {episode} is not in {path}; episodes present: {listed} "
                         f"(choose one with --episode N; `mtd bag info {path}` lists them by task)")


def id_ranges(ids: list[int]) -> str:
    """``[0, 1, 2, 5, 7, 8]`` as ``0-2, 5, 7-8``."""
    parts: list[str] = []
    ordered = sorted(set(ids))
    start = prev = ordered[0] if ordered else 0
    for value in ordered[1:] + [None]:
        if value is not None and value == prev + 1:
            prev = value
            continue
        parts.append(str(start) if start == prev else f"{start}-{prev}")
        if value is not None:
            start = prev = value
    return ", ".join(parts) if ordered else ""


@dataclass
class RecordedEpisode:
    bag: Path
    episode: int
    observation_topic: str
    observations: list[dict]
    """one document per recorded step, in step order"""
    actions: dict[int, dict] = field(default_factory=dict)
    """step -> the driving node's action document answering that step"""
    teacher: dict[int, int] = field(default_factory=dict)
    """step -> the teacher's action index"""
    teacher_name: str = ""
    """the teacher's policy, where its documents name it (``Teacher.teacher``)"""
    shadows: dict[str, dict[int, int]] = field(default_factory=dict)
    """shadow label (its policy name, else its topic) -> step -> action index"""
    end: dict | None = None
    """the episode's end event, if recorded"""

    @property
    def task(self) -> str:
        return self.observations[0]["task"]

    @property
    def seed(self) -> int:
        return int(self.observations[0].get("seed", 0))

    @property
    def outcome(self) -> str | None:
        if self.end and self.end.get("outcome"):
            return self.end["outcome"]
        return self.observations[-1].get("outcome")

    def executed(self, index: int) -> int | None:
        """The action the car executed after observation ``index``, as the next observation records it."""
        if index + 1 < len(self.observations):
            return action_index(self.observations[index + 1].get("executed"))
        return None

    @property
    def policy(self) -> str | None:
        return next((a.get("policy") for a in self.actions.values() if a.get("policy")), None)


def documents(path: str | os.PathLike, topics: list[str]) -> Iterator[tuple[str, dict]]:
    """(topic, document) of every message on ``topics`` that parses as a JSON object naming an integer episode."""
    for msg in read_messages(path, topics) if topics else ():
        try:
            doc = json.loads(msg.text())
        except (ValueError, BagError):
            continue
        if isinstance(doc, dict) and isinstance(doc.get("episode"), int):
            yield msg.topic, doc


def action_index(value: object) -> int | None:
    """An action given as its index or its name; None if it is neither."""
    if isinstance(value, bool):
        return None
    if isinstance(value, int) and 0 <= value < len(ACTIONS):
        return value
    if isinstance(value, str) and value in ACTIONS:
        return ACTIONS.index(value)
    return None


def topics_ending(names: list[str], last: str) -> list[str]:
    """The topics whose last name part is ``last``."""
    return [t for t in names if t.rsplit("/", 1)[-1] == last]


def choose_observation_topic(path: str | os.PathLike, topic: str | None = None) -> str:
    """The bag's observation topic: ``topic`` if given (it must be there), else the only one."""
    found = topics_ending(topic_names(path), "observation")
    if topic is not None:
        if topic not in found:
            raise BagError(f"{path} has no observation topic {topic}; it has {', '.join(found) or 'none'}")
        return topic
    if not found:
        raise BagError(f"{path} has no observation topic (a topic ending in /observation); "
                       "was it recorded by mtd-record or mtd-launch?")
    if len(found) > 1:
        raise BagError(f"{path} has several observation topics ({', '.join(found)}); choose one with --topic")
    return found[0]


def load_episode(path: str | os.PathLike, episode: int, observation_topic: str | None = None) -> RecordedEpisode:
    """Everything the bag holds about ``episode``; ``EpisodeNotFound`` lists the ids present if it is not there."""
    obs_topic = choose_observation_topic(path, observation_topic)
    prefix = obs_topic[: -len("observation")]
    names = topic_names(path)
    action_topics = topics_ending(names, "action")
    driving = prefix + "action" if prefix + "action" in action_topics else (
        action_topics[0] if len(action_topics) == 1 else None)
    teacher_topics = topics_ending(names, "teacher")
    episode_topics = [prefix + "episode"] if prefix + "episode" in names else topics_ending(names, "episode")

    observations: dict[int, dict] = {}
    present: set[int] = set()
    result = RecordedEpisode(Path(path), episode, obs_topic, [])
    by_topic: dict[str, dict[int, int]] = {}
    shadow_policy: dict[str, str] = {}
    wanted = [obs_topic, *action_topics, *teacher_topics, *episode_topics]
    for topic, doc in documents(path, wanted):
        if topic == obs_topic:
            present.add(doc["episode"])
        if doc["episode"] != episode:
            continue
        step = doc.get("step")
        if topic == obs_topic:
            if isinstance(step, int) and "matrix" in doc and "features" in doc:
                observations.setdefault(step, doc)
        elif topic in episode_topics:
            if doc.get("event") == "end":
                result.end = doc
        elif not isinstance(step, int) or action_index(doc.get("action")) is None:
            continue
        elif topic == driving:
            result.actions.setdefault(step, doc)
        elif topic in teacher_topics:
            result.teacher.setdefault(step, action_index(doc["action"]))
            result.teacher_name = result.teacher_name or str(doc.get("teacher") or "")
        else:
            shadow_policy.setdefault(topic, str(doc.get("policy") or topic))
            by_topic.setdefault(topic, {}).setdefault(step, action_index(doc["action"]))
    if not observations:
        raise EpisodeNotFound(path, episode, sorted(present))
    result.observations = [observations[s] for s in sorted(observations)]
    labels = list(shadow_policy.values())
    for topic, steps in by_topic.items():  # the policy name, unless two shadow nodes share it
        label = shadow_policy[topic]
        result.shadows[label if labels.count(label) == 1 else topic] = steps
    return result
