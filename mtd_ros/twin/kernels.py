"""The frame's heaviest steps as compiled loops (Numba): where each car is on every lane, whom it follows, the road
rules' predictions and conflicts, and the collisions' separating axes.

At B = 1024 these were about four fifths of a frame in NumPy: the (cars, 20 lanes) table of coordinates with the
closest lane, the leader search over the connected lanes, the (pairs, times) predictions of the ``RegulatedRoad``
and the (pairs, 8 axes, 4 corners) projections of the collision check, whose intermediates are memory traffic, not
arithmetic. Here each is one pass over exactly the numbers it needs, with the array code's formulas term for term,
so a frame gives the same numbers (``tests/test_twin_kernels.py`` keeps the array code and holds both equal).
Compiled once per machine (``cache=True``, beside this file).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mtd_ros.core.compiled import wrap_to_pi as _wrap

STRAIGHT = 0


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


@njit(cache=True, nogil=True, error_model="numpy")
def predict(m: np.ndarray, s: np.ndarray, lane: np.ndarray, speed: np.ndarray, route: np.ndarray, leg: np.ndarray,
            times: np.ndarray, kind: np.ndarray, origin: np.ndarray, axes: np.ndarray, radius: np.ndarray,
            phase: np.ndarray, turn: np.ndarray, length: np.ndarray,
            lane_heading: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``predict_trajectory_constant_speed`` of the cars ``m``: (x, y, heading) at ``times`` along each one's
    route from its lane, (len(m), len(times)) each (``dynamics.predict``'s array code, term for term)."""
    px = np.empty((m.shape[0], times.shape[0]))
    py = np.empty_like(px)
    ph = np.empty_like(px)
    for f in range(m.shape[0]):
        c = m[f]
        for k in range(times.shape[0]):
            along = s[c, lane[c]] + speed[c] * times[k]
            at = leg[c]
            for _ in range(2):
                here = route[c, at]
                nxt = route[c, min(at + 1, 2)]
                if at < 2 and nxt >= 0 and along > length[here]:
                    along = along - length[here]
                    at += 1
            i = route[c, at]
            if kind[i] == STRAIGHT:
                px[f, k] = origin[i, 0] + along * axes[i, 0] + 0.0 * axes[i, 2]
                py[f, k] = origin[i, 1] + along * axes[i, 1] + 0.0 * axes[i, 3]
                ph[f, k] = lane_heading[i]
            else:
                phi = turn[i] * along / radius[i] + phase[i]
                r = radius[i] - 0.0 * turn[i]
                px[f, k] = origin[i, 0] + r * math.cos(phi)
                py[f, k] = origin[i, 1] + r * math.sin(phi)
                ph[f, k] = turn[i] * along / radius[i] + phase[i] + np.pi / 2 * turn[i]
    return px, py, ph


@njit(cache=True, nogil=True, error_model="numpy")
def _corner_inside(ax: float, ay: float, ah: float, bx: float, by: float, bh: float, length: float,
                   width: float) -> bool:
    """``has_corner_inside(a, b)``: a corner, a side's midpoint or the centre of rectangle a inside rectangle b
    (highway-env rotates by +angle)."""
    hl, hw = length / 2, width / 2
    ca, sa = math.cos(ah), math.sin(ah)
    cb, sb = math.cos(bh), math.sin(bh)
    for q in range(9):
        lx = (-hl, -hl, hl, hl, 0.0, -hl, hl, 0.0, 0.0)[q]
        ly = (-hw, hw, hw, -hw, 0.0, 0.0, 0.0, -hw, hw)[q]
        dx = (ca * lx - sa * ly + ax) - bx
        dy = (sa * lx + ca * ly + ay) - by
        u, w = cb * dx - sb * dy, sb * dx + cb * dy
        if -length / 2 <= u <= length / 2 and -width / 2 <= w <= width / 2:
            return True
    return False


@njit(cache=True, nogil=True, error_model="numpy")
def conflicts(i: np.ndarray, j: np.ndarray, px: np.ndarray, py: np.ndarray, ph: np.ndarray, near: float,
              length: float, width: float) -> np.ndarray:
    """Which pairs (rows ``i[p]``, ``j[p]`` of the predictions) come into conflict at some time: centres within
    ``near`` and a corner of one inside the other (both sized ``length`` x ``width``), as ``RegulatedRoad``
    checks them."""
    out = np.zeros(i.shape[0], np.bool_)
    for p in range(i.shape[0]):
        a, b = i[p], j[p]
        for k in range(px.shape[1]):
            if not math.hypot(px[b, k] - px[a, k], py[b, k] - py[a, k]) <= near:
                continue
            if (_corner_inside(px[a, k], py[a, k], ph[a, k], px[b, k], py[b, k], ph[b, k], length, width)
                    or _corner_inside(px[b, k], py[b, k], ph[b, k], px[a, k], py[a, k], ph[a, k], length, width)):
                out[p] = True
                break
    return out


@njit(cache=True, nogil=True, error_model="numpy")
def _rectangle(x: float, y: float, heading: float, hl: float, hw: float) -> tuple[np.ndarray, np.ndarray]:
    """The 4 corners of a car (``utils.rect_corners`` order)."""
    c, s = math.cos(heading), math.sin(heading)
    px, py = np.empty(4), np.empty(4)
    for q in range(4):
        lx = (-hl, -hl, hl, hl)[q]
        ly = (-hw, hw, hw, -hw)[q]
        px[q] = c * lx - s * ly + x
        py[q] = s * lx + c * ly + y
    return px, py


@njit(cache=True, nogil=True, error_model="numpy")
def _interval(lo_a: float, hi_a: float, lo_b: float, hi_b: float) -> float:
    return lo_b - hi_a if lo_a < lo_b else lo_a - hi_b


@njit(cache=True, nogil=True, error_model="numpy")
def separating_axes(i: np.ndarray, j: np.ndarray, x: np.ndarray, y: np.ndarray, heading: np.ndarray,
                    speed: np.ndarray, dt: float, length: float,
                    width: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``utils.are_polygons_intersecting`` of the cars ``i[p]`` and ``j[p]`` with this frame's displacement:
    whether they touch, whether they will, and the translation that separates them, (P,), (P,), (P, 2)."""
    n = i.shape[0]
    touching = np.zeros(n, np.bool_)
    will = np.zeros(n, np.bool_)
    translation = np.zeros((n, 2))
    nx, ny = np.empty(8), np.empty(8)
    distance = np.empty(8)
    for p in range(n):
        a, b = i[p], j[p]
        ax, ay = _rectangle(x[a], y[a], heading[a], length / 2, width / 2)
        bx, by = _rectangle(x[b], y[b], heading[b], length / 2, width / 2)
        d0 = speed[a] * math.cos(heading[a]) * dt - speed[b] * math.cos(heading[b]) * dt
        d1 = speed[a] * math.sin(heading[a]) * dt - speed[b] * math.sin(heading[b]) * dt
        for side in range(8):
            qx, qy = (ax, ay) if side < 4 else (bx, by)
            k, k1 = side % 4, (side + 1) % 4
            ex, ey = -qy[k1] + qy[k], qx[k1] - qx[k]
            norm = math.hypot(ex, ey)
            nx[side], ny[side] = ex / norm, ey / norm
        inter, wil = True, True
        for side in range(8):
            min_a, max_a, min_b, max_b = np.inf, -np.inf, np.inf, -np.inf
            for q in range(4):
                pa = nx[side] * ax[q] + ny[side] * ay[q]
                pb = nx[side] * bx[q] + ny[side] * by[q]
                min_a, max_a = min(min_a, pa), max(max_a, pa)
                min_b, max_b = min(min_b, pb), max(max_b, pb)
            if _interval(min_a, max_a, min_b, max_b) > 0:
                inter = False
            projection = nx[side] * d0 + ny[side] * d1
            if projection < 0:
                min_a = min_a + projection
            else:
                max_a = max_a + projection
            distance[side] = _interval(min_a, max_a, min_b, max_b)
            if distance[side] > 0:
                wil = False
        k = 0
        for side in range(1, 8):
            if abs(distance[side]) < abs(distance[k]):
                k = side
        cx = (((ax[0] + ax[1]) + ax[2]) + ax[3]) / 4 - (((bx[0] + bx[1]) + bx[2]) + bx[3]) / 4
        cy = (((ay[0] + ay[1]) + ay[2]) + ay[3]) / 4 - (((by[0] + by[1]) + by[2]) + by[3]) / 4
        sign = 1.0 if cx * nx[k] + cy * ny[k] > 0 else -1.0
        magnitude = abs(distance[k])
        touching[p], will[p] = inter, wil
        translation[p, 0], translation[p, 1] = magnitude * sign * nx[k], magnitude * sign * ny[k]
    return touching, will, translation
