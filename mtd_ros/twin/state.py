"""The state of B intersection episodes at once: one row per episode, one slot per vehicle.

Slot 0 of every row is the ego; slots 1.. hold the human drivers, ``alive`` says which are on
the road. ``rank`` is a vehicle's place in highway-env's ``road.vehicles`` list (the order it
entered the road), which decides the few things that depend on order there: ties in the
observation's sort and in the leader search, and which of two impacts on one car wins.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

EGO = 0
ROW_FIELDS = frozenset({"command", "road_steps", "steps", "time", "task", "next_rank", "background_crashes",
                        "background_gridlocks", "dropped_spawns"})
"""the fields of one value per row; every other field has one value per slot"""


@dataclass
class TwinState:
    alive: np.ndarray  # (B, N) bool
    x: np.ndarray  # (B, N) position [m]
    y: np.ndarray
    heading: np.ndarray  # [rad], unwrapped as in highway-env
    speed: np.ndarray  # [m/s]
    lane: np.ndarray  # (B, N) lane number: highway-env's lane_index
    route: np.ndarray  # (B, N, 3) lane numbers of the route; the target lane is route[leg]
    leg: np.ndarray  # (B, N)
    crashed: np.ndarray  # (B, N) bool
    impact: np.ndarray  # (B, N, 2) a pending impact (applied at the next move)
    has_impact: np.ndarray  # (B, N) bool
    target_speed: np.ndarray  # (B, N) IDM target [m/s]
    delta: np.ndarray  # IDM exponent
    time_wanted: np.ndarray
    distance_wanted: np.ndarray
    comfort_acc_max: np.ndarray
    comfort_acc_min: np.ndarray
    yielding: np.ndarray  # (B, N) bool: stopped by the RegulatedRoad
    style: np.ndarray  # (B, N) index into STYLES
    rank: np.ndarray  # (B, N) place in road.vehicles
    last_x: np.ndarray  # (B, N) position at the last decision step (nan: none yet)
    last_y: np.ndarray
    stop_time: np.ndarray  # (B, N) time stood still inside the junction [s]
    command: np.ndarray  # (B,) the ego's held acceleration [m/s^2]
    road_steps: np.ndarray  # (B,) frames since the road was made (the regulation's clock)
    steps: np.ndarray  # (B,) decision steps since reset
    time: np.ndarray  # (B,) [s]
    task: np.ndarray  # (B,) index into TASKS
    next_rank: np.ndarray  # (B,)
    background_crashes: np.ndarray  # (B,)
    background_gridlocks: np.ndarray  # (B,)
    dropped_spawns: np.ndarray  # (B,) spawns lost for want of a free slot

    @classmethod
    def empty(cls, batch: int, slots: int) -> TwinState:
        b, n = batch, slots
        f, i, z = (lambda *s: np.zeros(s)), (lambda *s: np.zeros(s, dtype=np.int64)), (lambda *s: np.zeros(s, bool))
        return cls(
            alive=z(b, n), x=f(b, n), y=f(b, n), heading=f(b, n), speed=f(b, n), lane=i(b, n),
            route=np.full((b, n, 3), -1), leg=i(b, n), crashed=z(b, n), impact=f(b, n, 2), has_impact=z(b, n),
            target_speed=f(b, n), delta=np.full((b, n), 4.0), time_wanted=f(b, n), distance_wanted=f(b, n),
            comfort_acc_max=f(b, n), comfort_acc_min=f(b, n), yielding=z(b, n), style=i(b, n), rank=i(b, n),
            last_x=np.full((b, n), np.nan), last_y=np.full((b, n), np.nan), stop_time=f(b, n), command=f(b),
            road_steps=i(b), steps=i(b), time=f(b), task=i(b), next_rank=i(b), background_crashes=i(b),
            background_gridlocks=i(b), dropped_spawns=i(b),
        )

    @property
    def batch(self) -> int:
        return self.alive.shape[0]

    @property
    def slots(self) -> int:
        return self.alive.shape[1]

    @property
    def target(self) -> np.ndarray:
        return np.take_along_axis(self.route, self.leg[..., None], axis=-1)[..., 0]

    def take(self, rows: np.ndarray) -> TwinState:
        """A copy of ``rows``."""
        return TwinState(**{f.name: getattr(self, f.name)[rows].copy() for f in fields(self)})

    def put(self, rows: np.ndarray, other: TwinState) -> None:
        """Write ``other`` (one row per entry of ``rows``) into ``rows``."""
        for f in fields(self):
            getattr(self, f.name)[rows] = getattr(other, f.name)

    def repeat(self, times: int) -> TwinState:
        """Each row ``times`` times in a row (row r becomes rows r*times .. r*times + times - 1): futures of a state."""
        return TwinState(**{f.name: np.repeat(getattr(self, f.name), times, axis=0) for f in fields(self)})

    def used_slots(self) -> int:
        """One past the last slot on the road in any row: the frames of a step need look no further."""
        used = np.flatnonzero(self.alive.any(axis=0))
        return int(used[-1]) + 1 if len(used) else 1

    def head(self, n: int) -> TwinState:
        """The first ``n`` slots of every row, as views (a frame rebinds fields: ``set_head`` writes them back)."""
        return TwinState(**{f.name: getattr(self, f.name) if f.name in ROW_FIELDS else getattr(self, f.name)[:, :n]
                            for f in fields(self)})

    def set_head(self, head: TwinState) -> None:
        n = head.slots
        for f in fields(self):
            if f.name in ROW_FIELDS:
                setattr(self, f.name, getattr(head, f.name))
            else:
                getattr(self, f.name)[:, :n] = getattr(head, f.name)

    def free_slot(self) -> np.ndarray:
        """(B,) the first free human slot of each row, -1 where none is free."""
        free = ~self.alive
        free[:, EGO] = False
        first = np.argmax(free, axis=1)
        return np.where(free.any(axis=1), first, -1)
