"""Shadow against driver, from a bag alone: how often they agree, where they do not, whom the teacher backs.

Topics are found beside the observation topic ``<p>observation`` (as in
``mtd_ros.bag.recorded``): ``<p>action`` is the primary decision node's,
``<p>shadow/<name>/mtd/action`` shadow NAME's (``mtd-launch drive --shadow``),
``<p>teacher`` the teacher's labels and ``<p>swap`` the simulator's hot swaps; the
nodes are named as the simulator names them (its start events, its swaps), else
by the primary's policy and the shadows' namespaces. The
car follows the primary until a ``Swap`` document hands it to another node from its
(episode, step) on, so which node is the driver and which are shadows is decided
step by step.

At every decision step each node that is not driving is compared with the driver's
answer to that step (not with the executed action: a realtime fallback is nobody's
decision); where they differ, the teacher's label, if recorded, sides with the
driver, the shadow or neither. Each compared step keeps the ego's speed and its
distance to the stop line along the task's route (positive before the line), so
disagreements can be placed along the approach.
"""

from __future__ import annotations

import os
from collections import defaultdict
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from mtd_ros.bag import BagError, topic_names
from mtd_ros.bag.recorded import (
    action_index,
    choose_observation_topic,
    documents,
    topics_ending,
)
from mtd_ros.core.tasks import ACTIONS, TASKS

BIN = 10.0
"""width of the distance bins along the approach [m]"""


@dataclass(frozen=True)
class Compared:
    """One decision step of one shadow, set against the driver of that step."""

    episode: int
    task: str
    step: int
    speed: float
    """the ego's speed [m/s]"""
    distance: float
    """to the stop line along the route [m], negative past it"""
    shadow: str
    driver: str
    shadow_action: int
    driver_action: int
    teacher: int | None

    @property
    def agree(self) -> bool:
        return self.shadow_action == self.driver_action

    @property
    def pair(self) -> str:
        return f"{self.shadow} vs {self.driver}"


@dataclass
class Comparison:
    bag: Path
    nodes: dict[str, str]
    """label -> action topic, the primary first"""
    swaps: list[dict]
    episodes: int
    decision_steps: int
    steps: list[Compared] = field(default_factory=list)
    unanswered: dict[str, int] = field(default_factory=dict)
    """pair -> decision steps the shadow did not answer"""
    driverless: int = 0
    """decision steps without the driver's answer (the fallback drove)"""

    @property
    def teacher(self) -> bool:
        return any(c.teacher is not None for c in self.steps)

    def pairs(self) -> list[str]:
        return list(dict.fromkeys(c.pair for c in self.steps))

    def counts(self) -> dict[str, dict[str, dict[str, int]]]:
        """pair -> task (and ``all``) -> steps, agree, and the teacher's side on the disagreements."""
        out: dict[str, dict[str, dict[str, int]]] = {}
        for c in self.steps:
            for key in (c.task, "all"):
                row = out.setdefault(c.pair, {}).setdefault(key, dict.fromkeys(
                    ("steps", "agree", "teacher_driver", "teacher_shadow", "teacher_neither"), 0))
                row["steps"] += 1
                row["agree"] += c.agree
                if not c.agree and c.teacher is not None:
                    side = ("driver" if c.teacher == c.driver_action else
                            "shadow" if c.teacher == c.shadow_action else "neither")
                    row[f"teacher_{side}"] += 1
        return {pair: {k: rows[k] for k in (*TASKS, "all") if k in rows} for pair, rows in out.items()}

    def along(self) -> dict[str, dict[str, dict[float, tuple[int, int]]]]:
        """pair -> task -> distance bin start [m] -> (agree, steps)."""
        out: dict = defaultdict(lambda: defaultdict(lambda: defaultdict(lambda: [0, 0])))
        for c in self.steps:
            cell = out[c.pair][c.task][float(np.floor(c.distance / BIN) * BIN)]
            cell[0] += c.agree
            cell[1] += 1
        return {pair: {task: {b: tuple(v) for b, v in sorted(bins.items(), reverse=True)}
                       for task, bins in tasks.items()} for pair, tasks in out.items()}

    def to_json(self) -> dict:
        return {"bag": str(self.bag), "nodes": self.nodes, "swaps": self.swaps, "episodes": self.episodes,
                "decision_steps": self.decision_steps, "counts": self.counts(), "unanswered": self.unanswered,
                "driverless": self.driverless,
                "along": {p: {t: {str(b): v for b, v in bins.items()} for t, bins in tasks.items()}
                          for p, tasks in self.along().items()},
                "disagreements": [asdict(c) for c in self.steps if not c.agree]}


def decision_topics(names: list[str], prefix: str) -> dict[str, str]:
    """Action topic -> label: the primary beside the observations, each shadow by its name (else its topic)."""
    shadow_prefix = prefix.removesuffix("mtd/") + "shadow/"
    out = {}
    for topic in topics_ending(names, "action"):
        if topic == prefix + "action":
            out[topic] = "primary"
        elif topic.startswith(shadow_prefix) and topic.endswith("/mtd/action"):
            out[topic] = topic[len(shadow_prefix): -len("/mtd/action")]
        else:
            out[topic] = topic
    return out


def compare(path: str | os.PathLike, observation_topic: str | None = None) -> Comparison:
    """Read the bag and set every shadow's answers against the driver's; ``BagError`` if there is nothing to compare."""
    from mtd_ros.sim.env import FEATURES, ego_route

    obs_topic = choose_observation_topic(path, observation_topic)
    prefix = obs_topic[: -len("observation")]
    names = topic_names(path)
    labels = decision_topics(names, prefix)
    primary = prefix + "action"
    if len(labels) < 2 or primary not in labels:
        raise BagError(f"{path} holds no shadow decision node's actions beside {primary} (record some with "
                       "`mtd-launch drive --policy rule --shadow gpt`)")
    observations: dict[tuple[int, int], dict] = {}
    answers: dict[str, dict[tuple[int, int], int]] = defaultdict(dict)
    teacher: dict[tuple[int, int], int] = {}
    swaps: list[dict] = []
    primary_policy = None
    named_by_simulator: dict[str, str] = {}
    for topic, doc in documents(path, [obs_topic, *labels, prefix + "teacher", prefix + "swap", prefix + "episode"]):
        if topic == prefix + "episode":
            named = doc.get("decision_nodes")
            if isinstance(named, dict) and not named_by_simulator:
                named_by_simulator = {t: n for n, t in named.items() if t in labels}
            continue
        step = doc.get("step")
        if not isinstance(step, int):
            continue
        key = (doc["episode"], step)
        if topic == obs_topic:
            if "matrix" in doc and doc.get("task") in TASKS:
                observations.setdefault(key, doc)
        elif topic == prefix + "swap":
            if doc.get("to_topic") in labels and doc.get("from_topic") in labels:
                swaps.append(doc)
        elif action_index(doc.get("action")) is not None:
            if topic == prefix + "teacher":
                teacher.setdefault(key, action_index(doc["action"]))
            else:
                answers[topic].setdefault(key, action_index(doc["action"]))
                if topic == primary and primary_policy is None:
                    primary_policy = doc.get("policy")
    for doc in swaps:  # the simulator's names, from its swaps and its start events
        for end in ("from", "to"):
            named_by_simulator.setdefault(doc[f"{end}_topic"], doc[end])
    labels.update(named_by_simulator)
    if labels[primary] == "primary" and primary_policy:
        labels[primary] = str(primary_policy)
    swaps.sort(key=lambda d: (d["episode"], d["step"]))

    result = Comparison(Path(path), {labels[t]: t for t in [primary, *(t for t in labels if t != primary)]},
                        [{k: d[k] for k in ("episode", "step", "from", "to")} for d in swaps],
                        len({e for e, _ in observations}), 0)
    unanswered: dict[str, int] = defaultdict(int)
    ix = {name: FEATURES.index(name) for name in ("x", "y", "vx", "vy")}
    driver, pending = swaps[0]["from_topic"] if swaps else primary, list(swaps)
    for key in sorted(observations):
        while pending and (pending[0]["episode"], pending[0]["step"]) <= key:
            driver = pending.pop(0)["to_topic"]
        doc = observations[key]
        if doc.get("done"):
            continue
        result.decision_steps += 1
        said = answers[driver].get(key)
        if said is None:
            result.driverless += 1
            continue
        ego = np.asarray(doc["matrix"][0], dtype=float)
        route = ego_route(doc["task"])
        speed = float(np.hypot(ego[ix["vx"]], ego[ix["vy"]]))
        distance = route.stop_line - route.locate(ego[[ix["x"], ix["y"]]])
        for topic, label in labels.items():
            if topic == driver:
                continue
            action = answers[topic].get(key)
            if action is None:
                unanswered[f"{label} vs {labels[driver]}"] += 1
                continue
            result.steps.append(Compared(key[0], doc["task"], key[1], round(speed, 2), round(distance, 1), label,
                                         labels[driver], action, said, teacher.get(key)))
    result.unanswered = dict(unanswered)
    return result


def format_comparison(c: Comparison, listed: int = 10) -> str:
    """The report ``mtd bag compare`` prints: per pair and task, along the approach, the first disagreements."""
    nodes = ", ".join(f"{label} ({topic})" for label, topic in c.nodes.items())
    lines = [f"{c.bag}: {c.episodes} episodes, {c.decision_steps} decision steps; decision nodes {nodes}"]
    swaps = "; ".join(f"episode {s['episode']} step {s['step']}: {s['from']} -> {s['to']}" for s in c.swaps)
    lines.append(f"driver: {next(iter(c.nodes))}" + (f", swaps: {swaps}" if swaps else ", no swap"))
    if c.driverless:
        lines.append(f"{c.driverless} decision steps without the driver's answer (fallback) are not compared")
    teacher = c.teacher
    for pair, rows in c.counts().items():
        shadow, driver = pair.split(" vs ")
        lines += ["", f"{shadow} (shadow) against {driver} (driving)"]
        head = f"  {'task':<9} {'steps':>6} {'agree':>6} {'agree %':>8}"
        lines.append(head + ("   disagreements the teacher sides with: driver / shadow / neither" if teacher else ""))
        for task, r in rows.items():
            line = f"  {task:<9} {r['steps']:>6} {r['agree']:>6} {100 * r['agree'] / r['steps']:>8.1f}"
            if teacher:
                line += f"   {r['teacher_driver']:>37} / {r['teacher_shadow']:>6} / {r['teacher_neither']:>7}"
            lines.append(line)
        if c.unanswered.get(pair):
            lines.append(f"  ({c.unanswered[pair]} steps {shadow} did not answer)")
        along = c.along()[pair]
        tasks = [t for t in TASKS if t in along]
        lines.append("  agree % (steps) along the approach, by distance to the stop line [m]:")
        lines.append(f"  {'distance':<11} {'  '.join(f'{t:>11}' for t in tasks)}")
        for b in sorted({b for t in tasks for b in along[t]}, reverse=True):
            cells = [f"{100 * along[t][b][0] / along[t][b][1]:5.0f} ({along[t][b][1]:>3})" if b in along[t]
                     else f"{'-':>11}" for t in tasks]
            lines.append(f"  {f'{b + BIN:+.0f}..{b:+.0f}':<11} {'  '.join(cells)}")
    wrong = [s for s in c.steps if not s.agree]
    if wrong and listed:
        lines += ["", f"where they disagree (first {min(listed, len(wrong))} of {len(wrong)}):",
                  f"  {'episode':>7} {'step':>4} {'task':<8} {'speed':>6} {'to line':>7}  {'driver':<20} "
                  f"{'shadow':<20}" + (" teacher" if teacher else "")]
        for s in wrong[:listed]:
            lines.append(f"  {s.episode:>7} {s.step:>4} {s.task:<8} {s.speed:>6.1f} {s.distance:>7.1f}  "
                         f"{f'{s.driver}: {ACTIONS[s.driver_action]}':<20} {f'{s.shadow}: {ACTIONS[s.shadow_action]}':<20}"
                         + (f" {ACTIONS[s.teacher]}" if s.teacher is not None else ""))
    return "\n".join(line.rstrip() for line in lines)


def plot_agreement(c: Comparison, path: str | Path) -> Path:
    """Agreement % along the approach (distance to the stop line, far to near), one panel per pair, a line per task."""
    from mtd_ros.views.plots import legend_outside, plt, save_figure

    along = c.along()
    fig, axes = plt.subplots(1, len(along), figsize=(5.5 * len(along), 3.8), squeeze=False, sharex=True,
                             sharey=True, layout="constrained")
    for ax, (pair, tasks) in zip(axes[0], along.items()):
        for task in TASKS:
            if task not in tasks:
                continue
            bins = tasks[task]
            starts = np.arange(min(bins), max(bins) + BIN, BIN)  # a bin without steps breaks the line
            y = [100 * bins[b][0] / bins[b][1] if b in bins else np.nan for b in starts]
            ax.plot(starts + BIN / 2, y, marker="o", label=task)
        ax.axvline(0, color="grey", lw=1, ls="--")
        ax.set_title(pair)
        ax.set_xlabel("distance to the stop line [m]")
        ax.set_ylim(-5, 105)
    axes[0][0].invert_xaxis()  # shared: the approach runs left to right in every panel
    axes[0][0].set_ylabel("agreement with the driver [%]")
    legend_outside(fig, list(axes[0]), ncol=3)
    return save_figure(fig, path, f"{c.bag.name}: shadow agreement along the approach")
