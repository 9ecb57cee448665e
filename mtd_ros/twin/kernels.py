"""The frame's two lane searches as compiled loops (Numba): where each car is on every lane, and whom it follows.

At B = 1024 these were about two thirds of a frame in NumPy: the (cars, 20 lanes) table of coordinates with the
closest lane, and the leader search over the connected lanes, whose (followers, slots, lanes) intermediates are
memory traffic, not arithmetic. Here each is one pass over exactly the numbers it needs, with the array code's
formulas term for term (``Road.coordinates``, ``dynamics.closest_lanes``, ``dynamics.leaders``), so a frame gives
the same numbers (``tests/test_twin_kernels.py``). Compiled once per machine (``cache=True``, beside this file).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

STRAIGHT = 0


@njit(cache=True, nogil=True, error_model="numpy")
def _wrap(x: float) -> float:
    return ((x + np.pi) % (2 * np.pi)) - np.pi


@njit(cache=True, nogil=True, error_model="numpy")
def coordinates(x: np.ndarray, y: np.ndarray, heading: np.ndarray, kind: np.ndarray, origin: np.ndarray,
                axes: np.ndarray, radius: np.ndarray, phase: np.ndarray, turn: np.ndarray, length: np.ndarray,
                lane_heading: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each point's (longitudinal, lateral) coordinates on every lane, (n, L) each, and its closest lane (by
    position and ``heading``, as ``RoadNetwork.get_closest_lane_index``)."""
    n, lanes = x.shape[0], kind.shape[0]
    s = np.empty((n, lanes))
    lat = np.empty((n, lanes))
    closest = np.empty(n, np.int64)
    for c in range(n):
        best, k = np.inf, 0
        for i in range(lanes):
            dx, dy = x[c] - origin[i, 0], y[c] - origin[i, 1]
            if kind[i] == STRAIGHT:
                si = dx * axes[i, 0] + dy * axes[i, 1]
                lat[c, i] = dx * axes[i, 2] + dy * axes[i, 3]
                psi = lane_heading[i]
            else:
                phi = phase[i] + _wrap(math.atan2(dy, dx) - phase[i])
                si = turn[i] * (phi - phase[i]) * radius[i]
                lat[c, i] = turn[i] * (radius[i] - math.hypot(dx, dy))
                psi = turn[i] * si / radius[i] + phase[i] + np.pi / 2 * turn[i]
            s[c, i] = si
            d = (abs(lat[c, i]) + max(si - length[i], 0.0) + max(0.0 - si, 0.0)
                 + 1.0 * abs(_wrap(heading[c] - psi)))
            if d < best:
                best, k = d, i
        closest[c] = k
    return s, lat, closest


@njit(cache=True, nogil=True, error_model="numpy")
def leaders(m: np.ndarray, lanes: np.ndarray, row: np.ndarray, slot: np.ndarray, index: np.ndarray,
            rank: np.ndarray, s: np.ndarray, lat: np.ndarray, search: np.ndarray, search_offset: np.ndarray,
            on_lane_end: np.ndarray, half_width: float, vehicle_length: float) -> np.ndarray:
    """The front vehicle (an entry, or -1) of each car ``m[f]`` searched on ``lanes[f]`` and its connected lanes:
    every other car of its row seen at its coordinate on the first searched lane (the lane, its next, its previous
    ones, each with its offset) that it is on, the nearest one at or ahead of the follower; on a tie the later one
    in road order (the higher ``rank``)."""
    out = np.full(m.shape[0], -1)
    for f in range(m.shape[0]):
        me, lane = m[f], lanes[f]
        r = row[me]
        s_i = s[me, lane]
        nearest, front, front_rank = np.inf, -1, -1
        for n in range(index.shape[1]):
            c = index[r, n]
            if c < 0 or n == slot[me]:
                continue
            seen = np.inf
            for k in range(search.shape[1]):
                searched = search[lane, k]
                if searched < 0:
                    break
                si = s[c, searched]
                if abs(lat[c, searched]) <= half_width and si >= -vehicle_length and si < on_lane_end[searched]:
                    seen = si + search_offset[lane, k]
                    break
            if not s_i <= seen or seen == np.inf:
                continue
            if seen < nearest or (seen == nearest and rank[r, n] > front_rank):
                nearest, front, front_rank = seen, c, rank[r, n]
        out[f] = front
    return out
