"""The rule's hot loops as compiled functions (Numba): one call a step for what NumPy spends ~250 small operations on.

A step of ``rule_map`` reads ten cars, a few paths each and a few dozen times along them: a few thousand numbers.
In NumPy each of its steps is an array operation of a microsecond or more whatever its size, so the assessment cost
~0.8 ms; here each is a loop over exactly the numbers it needs. Every formula is the array code's, term for term
and in the same order, in float64, so the results are the same numbers (``tests/test_rule_arrays.py`` holds both
to the one-car-at-a-time reference, ``tests/rule_reference.py``, within 1e-9):

- ``route_view``: where each car is against the ego's route; the lead car; which cars are predicted;
- ``locate``: ``LaneMap.locate_many``'s best lane per car, flagging the near ties it leaves to highway-env;
- ``map_points``: ``predict=map``'s conflict points: every car along every path it can take, at its speed profiles,
  placed as ``PathTable.place`` places it and measured against the route as ``RouteGrid.nearest`` measures it;
- ``profiles`` and ``margins``: the ego's three speed profiles and how close each comes to the points;
- ``quantities``: everything the decision and the assessment are made of, from the points and the lead car.

Compiled once per machine (``cache=True``, beside this file).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mtd_ros.core.compiled import wrap_to_pi as _wrap


@njit(cache=True, nogil=True, error_model="numpy")
def _clip(x: float, lo: float, hi: float) -> float:
    return min(max(x, lo), hi)


@njit(cache=True, nogil=True, error_model="numpy")
def route_position(x: float, y: float, route_xy: np.ndarray, route_s: np.ndarray) -> float:
    """The route position of the route sample nearest ``(x, y)`` (the first of equals, as ``np.argmin``)."""
    best, k = np.inf, 0
    for i in range(route_xy.shape[0]):
        d2 = (route_xy[i, 0] - x) ** 2 + (route_xy[i, 1] - y) ** 2
        if d2 < best:
            best, k = d2, i
    return route_s[k]


@njit(cache=True, nogil=True, error_model="numpy")
def route_view(others: np.ndarray, cols: np.ndarray, s0: float, route_xy: np.ndarray, route_heading: np.ndarray,
               route_s: np.ndarray, corridor2: float, cos_lead: float,
               offsets: np.ndarray) -> tuple[float, float, np.ndarray, np.ndarray]:
    """The lead car (route position, speed along the route; inf, 0 where none), which rows of ``others`` are cars
    to predict (present, not driving along the route), and every row's speed: ``Predictor._conflict_points`` up to
    its prediction. ``cols``: the presence, x, y, vx, vy and heading columns."""
    n = others.shape[0]
    nr = route_xy.shape[0]
    cp, cx, cy, cvx, cvy, ch = cols[0], cols[1], cols[2], cols[3], cols[4], cols[5]
    predicted = np.zeros(n, np.bool_)
    speed = np.zeros(n)
    lead_s, lead_v = np.inf, 0.0
    for c in range(n):
        if not others[c, cp] >= 0.5:
            continue
        x, y, vx, vy, h = others[c, cx], others[c, cy], others[c, cvx], others[c, cvy], others[c, ch]
        best, i0 = np.inf, 0
        for k in range(nr):
            d2 = (x - route_xy[k, 0]) ** 2 + (y - route_xy[k, 1]) ** 2
            if d2 < best:
                best, i0 = d2, k
        on_path = best < corridor2
        along = math.cos(h - route_heading[i0]) > cos_lead
        speed[c] = math.hypot(vx, vy)
        # candidates in the order a loop over the cars meets them: each car's obstacle, then itself ahead
        if speed[c] < 1.0 and not along:  # standing across the route: its nearest end is an obstacle
            dx, dy = math.cos(h), math.sin(h)
            best_e, k_e = np.inf, 0
            for o in range(offsets.shape[0]):
                ex, ey = x + offsets[o] * dx, y + offsets[o] * dy
                for k in range(nr):
                    d2 = (ex - route_xy[k, 0]) ** 2 + (ey - route_xy[k, 1]) ** 2
                    if d2 < best_e:
                        best_e, k_e = d2, k
            if best_e < corridor2 and route_s[k_e] > s0 and route_s[k_e] < lead_s:
                lead_s, lead_v = route_s[k_e], 0.0
        follows = on_path and along
        if follows and not route_s[i0] < s0:
            if route_s[i0] < lead_s:
                hr = route_heading[i0]
                lead_s, lead_v = route_s[i0], max(0.0, vx * math.cos(hr) + vy * math.sin(hr))
        predicted[c] = not follows
    return lead_s, lead_v, predicted, speed


@njit(cache=True, nogil=True, error_model="numpy")
def locate(others: np.ndarray, cols: np.ndarray, rows: np.ndarray, start: np.ndarray, axes: np.ndarray,
           heading: np.ndarray, centre: np.ndarray, arc: np.ndarray, length: np.ndarray, order: np.ndarray,
           slack: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For the rows of ``others`` where ``rows`` is set: the best lane (its number in the map), the distance along
    it, and whether another lane comes within ``slack`` of the best (a near tie, for highway-env's own costs to
    decide): ``LaneMap.locate_many``. ``cols``: as ``route_view``'s."""
    n = others.shape[0]
    ns, nc = start.shape[0], centre.shape[0]
    lane = np.zeros(n, np.int64)
    along = np.zeros(n)
    close = np.zeros(n, np.bool_)
    s = np.empty(ns + nc)
    costs = np.empty(ns + nc)
    for c in range(n):
        if not rows[c]:
            continue
        x, y, h = others[c, cols[1]], others[c, cols[2]], others[c, cols[5]]
        for i in range(ns):
            dx, dy = x - start[i, 0], y - start[i, 1]
            s[i] = dx * axes[i, 0] + dy * axes[i, 1]
            costs[i] = abs(dx * axes[i, 2] + dy * axes[i, 3]) + abs(_wrap(h - heading[i]))
        for j in range(nc):
            dx, dy = x - centre[j, 0], y - centre[j, 1]
            radius, phase, direction = arc[0, j], arc[1, j], arc[2, j]
            phi = phase + _wrap(math.atan2(dy, dx) - phase)
            a = direction * (phi - phase) * radius
            s[ns + j] = a
            lat = abs(direction * (radius - math.hypot(dx, dy)))
            costs[ns + j] = lat + abs(_wrap(h - (direction * a / radius + phase + np.pi / 2 * direction)))
        best = 0
        for i in range(ns + nc):
            costs[i] += max(s[i] - length[i], 0.0) + max(-s[i], 0.0)
            if costs[i] < costs[best]:
                best = i
        near = 0
        for i in range(ns + nc):
            if costs[i] <= costs[best] + slack:
                near += 1
        lane[c] = order[best]
        along[c] = s[best]
        close[c] = near > 1
    return lane, along, close


@njit(cache=True, nogil=True, error_model="numpy")
def _place(p: int, x: float, start: np.ndarray, size: np.ndarray, ts: np.ndarray, values: np.ndarray,
           slope: np.ndarray) -> tuple[float, float, float]:
    """x, y and heading of path ``p`` at ``x`` as ``np.interp`` gives them (held at the ends): ``PathTable.place``."""
    first = start[p]
    last = first + size[p] - 1
    x = _clip(x, ts[first], ts[last])
    lo, hi = first, last  # the last sample at or before x
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if ts[mid] <= x:
            lo = mid
        else:
            hi = mid - 1
    if lo >= last:
        return values[last, 0], values[last, 1], values[last, 2]
    d = x - ts[lo]
    return (slope[lo, 0] * d + values[lo, 0], slope[lo, 1] * d + values[lo, 1], slope[lo, 2] * d + values[lo, 2])


@njit(cache=True, nogil=True, error_model="numpy")
def _nearest(px: float, py: float, grid_lo: np.ndarray, grid_top: np.ndarray, columns: int, cells: np.ndarray,
             gx: np.ndarray, gy: np.ndarray) -> tuple[float, int]:
    """The squared distance to the nearest route sample and its index: ``RouteGrid.nearest`` (cells of 1 m)."""
    cx = min(max(int(px - grid_lo[0]), 0), grid_top[0])
    cy = min(max(int(py - grid_lo[1]), 0), grid_top[1])
    row = cells[cx * columns + cy]
    best, k = np.inf, 0
    for i in range(row.shape[0]):
        d2 = (px - gx[row[i]]) ** 2 + (py - gy[row[i]]) ** 2
        if d2 < best:
            best, k = d2, i
    return best, min(row[k], gx.shape[0] - 2)


@njit(cache=True, nogil=True, error_model="numpy")
def map_points(others: np.ndarray, cols: np.ndarray, rows: np.ndarray, speed: np.ndarray, lane: np.ndarray,
               along: np.ndarray, standing_ego: bool, ego_x: float, ego_y: float, waiting_gap: float,
               taus: np.ndarray, accel: float, accel_below: float, fast_speed: float, first: np.ndarray,
               count: np.ndarray, start: np.ndarray, size: np.ndarray, ts: np.ndarray, values: np.ndarray,
               slope: np.ndarray, reach_lo: np.ndarray, reach_hi: np.ndarray, merges: np.ndarray,
               offsets: np.ndarray, grid_lo: np.ndarray, grid_top: np.ndarray, columns: int, cells: np.ndarray,
               gx: np.ndarray, gy: np.ndarray, grid_s: np.ndarray, grid_dir: np.ndarray, corridor2: float,
               pet: float, merge_pet: float, cos_along: float) -> np.ndarray:
    """``predict=map``'s conflict points (time, route position, gap asked) of the rows of ``others`` where ``rows``
    is set (at ``speed``, on ``lane`` at ``along``): car by car, path by path, speed by speed, time by time, centre
    and both ends, as ``Predictor._conflict_points`` orders them. A car slower than ``accel_below`` (``accel`` > 0)
    is also predicted speeding up at ``accel`` to ``fast_speed``, unless it stands within ``waiting_gap`` of the
    standing ego (``Predictor._waits_for_ego``). ``merge_pet`` > 0: a path that ends on the ego's exit lane asks that
    gap, every other ``pet``; 0: every point asks ``pet`` and a point where the car drives along the route
    (direction within ``cos_along``) is none."""
    n_rows = others.shape[0]
    fast = np.zeros(n_rows, np.bool_)
    for c in range(n_rows):
        if rows[c] and accel > 0 and speed[c] < accel_below:
            waits = (standing_ego and speed[c] < 0.5
                     and math.hypot(others[c, cols[1]] - ego_x, others[c, cols[2]] - ego_y) < waiting_gap)
            fast[c] = not waits
    total = 0
    for c in range(n_rows):
        if rows[c]:
            total += count[lane[c]] * (2 if fast[c] else 1)
    out = np.empty((total * taus.shape[0] * offsets.shape[0], 3))
    n = 0
    for c in range(n_rows):
        if not rows[c]:
            continue
        v = speed[c]
        top = max(v, fast_speed)
        t_top = (top - v) / accel
        for p in range(first[lane[c]], first[lane[c]] + count[lane[c]]):
            for profile in range(2 if fast[c] else 1):
                for i in range(taus.shape[0]):
                    tau = taus[i]
                    if profile == 0:
                        s = along[c] + v * tau
                    elif tau < t_top:
                        s = along[c] + (v * tau + 0.5 * accel * tau ** 2)
                    else:
                        s = along[c] + (v * t_top + 0.5 * accel * t_top ** 2 + top * (tau - t_top))
                    if not (s >= reach_lo[p] and s <= reach_hi[p]):
                        continue
                    qx, qy, qh = _place(p, s, start, size, ts, values, slope)
                    dx, dy = math.cos(qh), math.sin(qh)
                    for o in range(offsets.shape[0]):
                        d2, k = _nearest(qx + offsets[o] * dx, qy + offsets[o] * dy, grid_lo, grid_top, columns,
                                         cells, gx, gy)
                        if not d2 < corridor2:
                            continue
                        if merge_pet > 0:
                            gap = merge_pet if merges[p] else pet
                        else:
                            gap = pet
                            if not dx * grid_dir[k, 0] + dy * grid_dir[k, 1] < cos_along:
                                continue
                        out[n, 0], out[n, 1], out[n, 2] = tau, grid_s[k], gap
                        n += 1
    return out[:n]


@njit(cache=True, nogil=True, error_model="numpy")
def profiles(s0: float, v0: float, firsts: np.ndarray, then: float, t: np.ndarray, n1: int, dt: float,
             vmax: float) -> np.ndarray:
    """Route positions ``(len(firsts), len(t))`` of the ego holding each of ``firsts`` for the first ``n1`` samples,
    then ``then``: ``ego.ego_profiles``' running sums, added in the same order."""
    n = t.shape[0]
    out = np.empty((firsts.shape[0], n))
    first = min(n1, n - 2)
    for r in range(firsts.shape[0]):
        out[r, 0] = s0
        v = v0
        pos = s0
        if n > 1:
            pos += v * dt
            out[r, 1] = pos
        run = 0.0
        for k in range(1, n - 1):  # the speed after step k, then the position it moves the ego to
            inc = firsts[r] * dt if k <= first else then * dt
            if k == 1 or k == 1 + first:
                run = _clip(v + inc, 0.0, vmax)
            else:
                run += inc
            v = _clip(run, 0.0, vmax)
            pos += v * dt
            out[r, k + 1] = pos
    return out


@njit(cache=True, nogil=True, error_model="numpy")
def margins(t: np.ndarray, rows: np.ndarray, points: np.ndarray, reach: float, pet: float, horizon: float,
            until: float = np.inf) -> np.ndarray:
    """For each profile, the smallest ``|t - t_point| - gap + pet`` where it comes within ``reach`` of the route
    position of a point up to time ``until`` (``horizon`` where it never does, at most ``horizon``):
    ``Predictor._margins``."""
    out = np.full(rows.shape[0], horizon)
    for r in range(rows.shape[0]):
        least = np.inf
        for k in range(points.shape[0]):
            if not points[k, 0] <= until:
                continue
            for i in range(t.shape[0]):
                if abs(rows[r, i] - points[k, 1]) < reach:
                    slack = abs(t[i] - points[k, 0]) - points[k, 2] + pet
                    if slack < least:
                        least = slack
        if least != np.inf:
            out[r] = min(horizon, least)
    return out


@njit(cache=True, nogil=True, error_model="numpy")
def _speed_after(v0: float, acc: float, period: float, vmax: float) -> float:
    return min(max(v0 + acc * period, 0.0), vmax)


@njit(cache=True, nogil=True, error_model="numpy")
def _braking(v: float, dt: float, acc: float) -> float:
    return v * v / (2.0 * acc) + v * dt / 2.0


QUANTITIES = ("room", "can_stop", "stops_after_speed_up", "stops_after_cruise", "reaches_line_soon",
              "margin_speed_up", "margin_cruise_then_speed_up", "margin_slow_then_speed_up", "cap")
"""what ``quantities`` returns, in order (the booleans as 0 / 1, the cap an action)"""


@njit(cache=True, nogil=True, error_model="numpy")
def quantities(s0: float, v0: float, far: np.ndarray, has_lead: bool, lead_s: float, lead_v: float, t: np.ndarray,
               n1: int, firsts: np.ndarray, acc: float, dt: float, vmax: float, period: float, frame: float,
               stop_line: float, stop_margin: float, commit_time: float, horizon: float, pet: float, reach: float,
               jam_gap: float, ego_length: float, slow_down: int, cruise: int, speed_up: int) -> np.ndarray:
    """What the rule's decision and its assessment are made of (``QUANTITIES``), from the ego's route position and
    speed, the predicted points ``far`` and the lead car: the room to the line, whether the ego can stop there now
    and after speeding up / cruising one period, whether speeding up reaches it within ``commit_time``, each of
    the profiles' margins to the points up to ``horizon``, and the following cap: the fastest action that keeps a
    stopping gap to the lead car (the ego brakes at only ``acc`` while a human driver brakes at up to 6 m/s^2, so
    the gap covers the ego's braking distance less the lead's, plus ``jam_gap`` and a short reaction time; the
    lead is predicted at constant speed for one period). ``EgoModel``'s ``_room`` and ``_stops_after`` and
    ``Predictor._margins``, term for term."""
    out = np.empty(9)
    room = stop_line - stop_margin - (s0 + ego_length / 2)
    out[0] = room
    out[1] = 1.0 if room >= _braking(v0, frame, acc) else 0.0
    for k, a in ((2, acc), (3, 0.0)):
        v1 = _speed_after(v0, a, period, vmax)
        out[k] = 1.0 if room - (v0 + v1) / 2 * period >= _braking(v1, frame, acc) else 0.0
    rows = profiles(s0, v0, firsts, acc, t, n1, dt, vmax)
    soon = 0.0
    for i in range(t.shape[0]):
        if rows[0, i] + ego_length / 2 >= stop_line:
            soon = 1.0 if t[i] <= commit_time else 0.0
            break
    out[4] = soon
    out[5:8] = margins(t, rows, far, reach, pet, horizon, horizon + 1e-9)
    cap = speed_up
    if has_lead:
        cap = slow_down
        for action, a in ((speed_up, acc), (cruise, 0.0)):
            v1 = _speed_after(v0, a, period, vmax)
            gap = (lead_s + lead_v * period) - (s0 + (v0 + v1) / 2 * period) - ego_length
            if gap >= jam_gap + 0.5 * v1 + max(0.0, v1 * v1 / 2 - lead_v * lead_v / 12):
                cap = action
                break
    out[8] = cap
    return out


@njit(cache=True, nogil=True, error_model="numpy")
def line_points(others: np.ndarray, cols: np.ndarray, rows: np.ndarray, taus: np.ndarray, offsets: np.ndarray,
                grid_lo: np.ndarray, grid_top: np.ndarray, columns: int, cells: np.ndarray, gx: np.ndarray,
                gy: np.ndarray, grid_s: np.ndarray, corridor2: float, pet: float) -> np.ndarray:
    """``predict=line``'s conflict points (time, route position, ``pet``) of the rows of ``others`` where ``rows`` is
    set: each in a straight line at its velocity, pointing along its step to the next time (its heading where it
    stands), centre and both ends, car by car, time by time (``Predictor._predict``'s line, then
    ``RouteGrid.nearest``)."""
    n_t = taus.shape[0]
    out = np.empty((others.shape[0] * n_t * offsets.shape[0], 3))
    n = 0
    for c in range(others.shape[0]):
        if not rows[c]:
            continue
        x, y, vx, vy, h = (others[c, cols[1]], others[c, cols[2]], others[c, cols[3]], others[c, cols[4]],
                           others[c, cols[5]])
        for i in range(n_t):
            qx, qy = x + taus[i] * vx, y + taus[i] * vy
            if i + 1 < n_t:
                sx = (x + taus[i + 1] * vx) - qx
                sy = (y + taus[i + 1] * vy) - qy
            elif n_t > 1:  # the last step repeats the one before it, as np.diff's appended point makes it
                px, py = x + taus[i - 1] * vx, y + taus[i - 1] * vy
                sx = (qx + (qx - px)) - qx
                sy = (qy + (qy - py)) - qy
            else:
                sx, sy = 0.0, 0.0
            norm = math.sqrt(sx * sx + sy * sy)
            if norm > 1e-6:
                dx, dy = sx / max(norm, 1e-9), sy / max(norm, 1e-9)
            else:
                dx, dy = math.cos(h), math.sin(h)
            for o in range(offsets.shape[0]):
                d2, k = _nearest(qx + offsets[o] * dx, qy + offsets[o] * dy, grid_lo, grid_top, columns, cells, gx,
                                 gy)
                if d2 < corridor2:
                    out[n, 0], out[n, 1], out[n, 2] = taus[i], grid_s[k], pet
                    n += 1
    return out[:n]
