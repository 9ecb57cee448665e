"""Object permanence for the imagined scenes: cars the observation no longer shows, kept and moved on.

The observation holds the ego's ``vehicles_count - 1`` nearest cars, nearest by distance
*along the ego's lane*, so a car on a crossing arm can drop out of it while it is 20 m away
and closing in (on the tuning seeds, one of the crashes of ``imagined`` came from a car
unseen for the 10 decisions before the last). ``Memory`` keeps every car it has seen on an
approach or junction lane after it drops out, for up to ``keep`` seconds, moved on (below);
once on its exit lane it is forgotten (it is leaving). Cars on exit lanes are not kept: the
env removes them near the end, so their leaving cannot be told from their dropping out.

Each step the cars it remembers are matched to the observed ones: one within ``match``
metres of where it was predicted is the same car, seen again; a car seen for the first time
on the same arm (from the same approach), not ahead of where a remembered one was predicted,
is that car, slower than predicted; what is left unmatched is appended to the observation
matrix, as rows the observation itself would have held. An observation that is not full
holds every car in range, so then nothing is remembered. It is a function of the episode's
observations only, so a decision node runs it.

Each kept car moves on as ``motion`` says: ``constant``, along its lane at its last seen speed
(on an approach lane it waits at the lane's end, where ``imagine`` draws its turn; on a junction
lane it is forgotten past the lane's end); ``simulated``, as highway-env's drivers move on
the previous step's scene rebuilt (``simulate``), so that it slows behind the cars ahead, yields,
and enters the junction on a drawn turn.

Measured (docs/scenario.md, "Object permanence", "The futures against the truth" and "A tracker
whose cars move as the drivers do"): with it, ``imagined``'s futures find half the danger where
the real future crashes (without it a third; Brier score 0.123 against 0.146), at a few more false
alarms. ``simulated`` holds more of the real cars and far fewer phantoms (on left 700-711, 86 % of
its kept cars are real against 67 %), yet neither drove better on the tuning seeds, so the memory
is off by default (tried, not shipped: ``imagined_variants:memory=T``; docs/research/imagined_variants.md).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Callable

import numpy as np

from mtd_ros.core.scenario import APPROACH_LENGTH, FEATURES, VEHICLE_LENGTH
from mtd_ros.core.tasks import CRUISE
from mtd_ros.planning.imagine import imagine
from mtd_ros.planning.sampled import template
from mtd_ros.wire.messages import Observation

_F = {name: FEATURES.index(name) for name in FEATURES}

MOTIONS = ("constant", "simulated")
"""how a kept car moves on: ``constant``, at its last seen speed along its lane; ``simulated``, as highway-env's
drivers move, on the previous step's scene (the observed cars and the kept ones) rebuilt and played one decision on
(``Memory.simulate``): it slows behind the cars ahead, yields and takes a turn at the junction"""


@dataclass
class Track:
    """A car as last seen (or predicted): its lane, where along it, how fast and since when it is unseen."""

    lane: tuple[str, str, int]
    s: float
    speed: float
    unseen: float = 0.0


class Memory:
    """``memory(obs) -> obs`` with the remembered cars appended to its matrix; ``reset()`` per episode.
    ``network_of(task)`` gives the road network of the task's map."""

    def __init__(self, network_of: Callable[[str], Any], keep: float = 10.0, match: float = VEHICLE_LENGTH,
                 motion: str = "constant", simulate: Callable[[Observation], Any] | None = None) -> None:
        if keep < 0 or match <= 0:
            raise ValueError(f"memory: keep >= 0 and match > 0 [s, m], got {keep}, {match}")
        if motion not in MOTIONS:
            raise ValueError(f"memory: motion is one of {', '.join(MOTIONS)}, got {motion!r}")
        if motion == "simulated" and simulate is None:
            raise ValueError("memory: motion=simulated needs simulate, which rebuilds a scene as a Simulation")
        self.network_of, self.keep, self.match, self.motion = network_of, float(keep), float(match), motion
        self.simulate = simulate
        self.network: Any = None
        self.tracks: list[Track] = []
        self.rows: list[int] = []
        """the row of the previous scene's matrix that each track is"""
        self.scene: Observation | None = None
        self.stamp: float | None = None

    def reset(self) -> None:
        self.tracks, self.rows, self.scene, self.stamp = [], [], None, None

    def __call__(self, obs: Observation) -> Observation:
        scene = self._update(obs)
        self.scene = scene
        return scene

    def _update(self, obs: Observation) -> Observation:
        self.network = self.network_of(obs.task)
        dt = 0.0 if self.stamp is None or obs.stamp < self.stamp else float(obs.stamp - self.stamp)
        self.stamp = float(obs.stamp)
        rows = [(i, row) for i, row in enumerate(obs.matrix) if i and row[_F["presence"]] > 0.5]
        seen = [(i, t) for i, t in ((i, self._track(row)) for i, row in rows) if t is not None]
        full = len(rows) == len(obs.matrix) - 1  # not full: every car in range is in it, no other is there
        predicted = self._predicted(dt) if full else []
        self.rows, self.tracks = [i for i, _ in seen], [t for _, t in seen]
        if not full:
            return obs
        ego = obs.matrix[0, [_F["x"], _F["y"]]]
        kept = self._unmatched(predicted, self.tracks)
        kept = [t for t in kept if t.unseen <= self.keep
                and np.linalg.norm(self._position(t) - ego) > self.match]
        self.tracks += kept
        self.rows += list(range(len(obs.matrix), len(obs.matrix) + len(kept)))
        if not kept:
            return obs
        return replace(obs, matrix=np.vstack([obs.matrix, [self._row(t) for t in kept]]).astype(obs.matrix.dtype))

    def _predicted(self, dt: float) -> list[Track]:
        """The previous step's tracks moved on by ``dt``, as ``motion`` says; those that left dropped."""
        if self.motion == "simulated" and dt > 0 and self.tracks:
            moved = self._played(dt)
        else:
            moved = [self._moved(t, dt) for t in self.tracks]
        return [t for t in moved if t is not None]

    def _played(self, dt: float) -> list[Track | None]:
        """Each track moved on by ``dt`` as the drivers of the previous scene, rebuilt (``simulate``), move in it
        over that time (the ego cruising); None where the car left the road or reached its exit lane."""
        sim = self.simulate(self.scene)
        present = [i for i, row in enumerate(self.scene.matrix) if i and row[_F["presence"]] > 0.5]
        cars = dict(zip(present, sim.env.unwrapped.road.vehicles[1:]))
        for _ in range(max(1, round(dt * sim.config.policy_frequency))):
            if sim.step(CRUISE).done:
                break
        road = sim.env.unwrapped.road.vehicles
        moved: list[Track | None] = []
        for track, row in zip(self.tracks, self.rows):
            car = cars.get(row)
            if car is None or car not in road or car.lane_index[0].startswith("il"):
                moved.append(None)
                continue
            s, _ = car.lane.local_coordinates(car.position)
            moved.append(Track(tuple(car.lane_index), float(s), float(car.speed), track.unseen + dt))
        return moved

    def _unmatched(self, predicted: list[Track], seen: list[Track]) -> list[Track]:
        """The predicted tracks that no seen car is: not within ``match`` of one, nor explained by a new car on
        their arm."""
        free = list(range(len(seen)))
        left = []
        for track in sorted(predicted, key=lambda t: t.unseen):
            here = self._position(track)
            near = [i for i in free if np.linalg.norm(self._position(seen[i]) - here) < self.match]
            if near:
                free.remove(min(near, key=lambda i: np.linalg.norm(self._position(seen[i]) - here)))
            else:
                left.append(track)
        kept = []
        for track in sorted(left, key=_progress):
            behind = [i for i in free if _arm(seen[i].lane) == _arm(track.lane)
                      and _progress(seen[i]) <= _progress(track) + self.match]
            if behind:
                free.remove(max(behind, key=lambda i: _progress(seen[i])))
            else:
                kept.append(track)
        return kept

    def _track(self, row: np.ndarray) -> Track | None:
        position = row[[_F["x"], _F["y"]]].astype(float)
        index = self.network.get_closest_lane_index(position, float(row[_F["heading"]]))
        if index is None or not (index[0].startswith("o") or index[0].startswith("ir")):
            return None
        s, _ = self.network.get_lane(index).local_coordinates(position)
        return Track(tuple(index), float(s), float(np.hypot(row[_F["vx"]], row[_F["vy"]])))

    def _moved(self, track: Track, dt: float) -> Track | None:
        length = self.network.get_lane(track.lane).length
        s = track.s + track.speed * dt
        if track.lane[0].startswith("o"):
            s = min(s, length)
        elif s > length:
            return None
        return Track(track.lane, s, track.speed, track.unseen + dt)

    def _position(self, track: Track) -> np.ndarray:
        return np.asarray(self.network.get_lane(track.lane).position(track.s, 0.0), dtype=float)

    def _row(self, track: Track) -> np.ndarray:
        heading = float(self.network.get_lane(track.lane).heading_at(track.s))
        x, y = self._position(track)
        row = np.zeros(len(FEATURES))
        row[[_F["presence"], _F["x"], _F["y"], _F["heading"]]] = 1.0, x, y, heading
        row[[_F["vx"], _F["vy"]]] = track.speed * np.cos(heading), track.speed * np.sin(heading)
        return row


def _arm(lane: tuple[str, str, int]) -> str:
    """The approach a car on ``lane`` came from: ``k`` of ``o{k} -> ir{k}`` and ``ir{k} -> il{j}``."""
    return lane[0].lstrip("oir")


def _progress(track: Track) -> float:
    """How far along its arm a car is [m]: along its approach lane, then on into the junction."""
    return track.s if track.lane[0].startswith("o") else APPROACH_LENGTH + track.s


__all__ = ["Memory", "Track"]


def tracker(config: Any, keep: float, motion: str = "constant") -> Memory:
    """A ``Memory`` on ``config``'s maps that keeps a car for ``keep`` seconds after it leaves the observation, moved
    on by ``motion`` (``MOTIONS``; ``simulated`` plays the previous scene on, rebuilt by ``imagine`` from a seed of
    the episode and step)."""
    def simulate(scene: Observation) -> Any:
        return imagine(scene, [scene.seed, scene.step, 1 << 20], template(scene.task, config), config)

    return Memory(lambda task: template(task, config).road.network, keep=keep, motion=motion, simulate=simulate)
