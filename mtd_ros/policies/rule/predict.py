"""The rule's predictor: every other car of the observation predicted over a short horizon, as the points (time,
route position, gap asked) where it will be on the ego's route, and the lead car; a straight line at constant
velocity (``predict=line``) or along every path the map leaves it (``predict=map``, ``mtd_ros.policies.paths``)."""

from __future__ import annotations

import numpy as np

from mtd_ros.policies.rule.ego import _H, _P, _VX, _VY, _X, _Y, EGO_LENGTH


def sq_dist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Squared distances between every point of ``a`` (N, 2) and of ``b`` (M, 2), as (N, M): the sum of the two
    squared differences, what ``np.sum(..., axis=2)`` gives bit for bit, without its slow reduction over pairs."""
    return (a[:, None, 0] - b[None, :, 0]) ** 2 + (a[:, None, 1] - b[None, :, 1]) ** 2


class Predictor:
    """The part of ``RulePolicy`` that predicts the other cars (``pet``, ``reach``, ``corridor``, ``horizon``,
    ``predict``, ``accel``, ``fast_speed``, ``accel_below``, ``merge_pet``, ``lead_angle``, ``waiting_gap``,
    ``lanes``, ``route``) and measures a speed profile against the prediction."""

    def _within_horizon(self, points: np.ndarray) -> np.ndarray:
        return points[points[:, 0] <= self.horizon + 1e-9]

    def _conflict_points(self, others: np.ndarray, s0: float) -> tuple[np.ndarray, tuple[float, float] | None]:
        """Rows (time, route position) where a crossing vehicle is predicted on the ego's path,
        and the lead car (route position, speed along the route) if one drives ahead on it."""
        route = self.route
        taus = np.arange(0.0, self._lookahead() + 1e-9, 0.25)
        rows = []
        xy, s_route, heading = route.xy[::4], route.s[::4], route.heading[::4]
        heading_vectors = np.stack([np.cos(heading), np.sin(heading)], axis=-1)
        offsets = (0.0, EGO_LENGTH / 2, -EGO_LENGTH / 2)  # the car's centre and both ends
        lead: tuple[float, float] | None = None
        for row in others:
            if row[_P] < 0.5:
                continue
            p0 = row[[_X, _Y]]
            vel = row[[_VX, _VY]]
            d2 = sq_dist(p0[None, :], route.xy)[0]
            i0 = int(np.argmin(d2))
            on_path = d2[i0] < self.corridor ** 2
            along = np.cos(row[_H] - route.heading[i0]) > np.cos(np.radians(self.lead_angle))
            speed = float(np.hypot(*vel))
            if speed < 1.0 and not along:
                # a car standing across the route ahead is an obstacle to stop behind
                ends = p0[None, :] + np.outer(offsets, [np.cos(row[_H]), np.sin(row[_H])])
                e2 = sq_dist(ends, route.xy)
                k = np.unravel_index(int(np.argmin(e2)), e2.shape)[1]
                if e2.min() < self.corridor ** 2 and route.s[k] > s0 and (lead is None or route.s[k] < lead[0]):
                    lead = (float(route.s[k]), 0.0)
            if on_path and along:
                if route.s[i0] < s0:
                    continue  # behind the ego on its path: it follows the ego
                if lead is None or route.s[i0] < lead[0]:
                    lead = (float(route.s[i0]), float(max(0.0, vel @ [np.cos(route.heading[i0]), np.sin(route.heading[i0])])))
                continue
            # every prediction, its centre and both ends, at every tau, against the route at once
            predictions = self._predictions(row, taus)
            pts = np.concatenate([pred + end * direction for pred, direction, _ in predictions for end in offsets])
            directions = np.concatenate([direction for _, direction, _ in predictions for _ in offsets])
            dist2 = sq_dist(pts, xy)
            nearest = np.argmin(dist2, axis=1)
            hit = dist2[np.arange(len(pts)), nearest] < self.corridor ** 2
            gap = np.full(len(pts), self.pet)
            if self.predict == "map" and self.merge_pet > 0:  # a path that ends on the ego's exit lane merges in
                gap[np.repeat([merge for _, _, merge in predictions], len(offsets) * len(taus))] = self.merge_pet
            elif self.predict == "map":  # where it drives along the route it is a car to follow, not a crossing
                hit &= np.sum(directions * heading_vectors[nearest], axis=1) < np.cos(np.radians(30))
            times = np.tile(taus, len(predictions) * len(offsets))
            rows.append(np.stack([times[hit], s_route[nearest[hit]], gap[hit]], axis=1))
        return np.concatenate(rows).reshape(-1, 3) if rows else np.zeros((0, 3)), lead

    def _predictions(self, row: np.ndarray, taus: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, bool]]:
        """Predicted positions of a car at ``taus``, its unit direction there and whether its path ends on the ego's
        exit lane (a merge), one triple per prediction.

        ``line``: constant velocity in a straight line. ``map``: along every path the map leaves the car
        (``mtd_ros.policies.paths``), at its speed and, if slower than ``accel_below``, also speeding up at
        ``accel`` to ``fast_speed``.
        """
        p0, vel = row[[_X, _Y]], row[[_VX, _VY]]
        if self.predict == "line":
            pred = p0[None, :] + taus[:, None] * vel[None, :]
            step = np.diff(pred, axis=0, append=pred[-1:] + (pred[-1:] - pred[-2:-1] if len(pred) > 1 else 0))
            norm = np.linalg.norm(step, axis=1, keepdims=True)
            fallback = np.array([[np.cos(row[_H]), np.sin(row[_H])]])
            return [(pred, np.where(norm > 1e-6, step / np.maximum(norm, 1e-9), fallback), False)]
        speed = float(np.hypot(*vel))
        index, s0 = self.lanes.locate(p0, float(row[_H]))
        profiles = [s0 + speed * taus]
        if self.accel > 0 and speed < self.accel_below and not self._waits_for_ego(p0, speed):
            top = max(speed, self.fast_speed)
            t_top = (top - speed) / self.accel
            fast = np.where(taus < t_top, speed * taus + 0.5 * self.accel * taus ** 2,
                            speed * t_top + 0.5 * self.accel * t_top ** 2 + top * (taus - t_top))
            profiles.append(s0 + fast)
        out = []
        for path in self.lanes.paths(index):
            merge = self.route is not None and path.lanes[-1] == self.route.lanes[-1]
            for s in profiles:
                pos, heading = path.at(s)
                out.append((pos, np.stack([np.cos(heading), np.sin(heading)], axis=-1), merge))
        return out

    def _waits_for_ego(self, p0: np.ndarray, speed: float) -> bool:
        """Whether a car standing at ``p0`` is one that waits for the standing ego: both stand, within
        ``waiting_gap`` (``_view`` keeps the ego's position while it stands). highway-env's drivers hold back for a
        car they predict a conflict with or see ahead on a connected lane, so such a car moves off only after the
        ego does; predicting it speeding up would have them wait for each other until the episode times out."""
        return (self._standing_ego is not None and speed < 0.5
                and float(np.hypot(*(p0 - self._standing_ego))) < self.waiting_gap)

    def _lookahead(self) -> float:
        """How far ahead [s] the other cars are predicted: the horizon (a subclass may look further at the
        commitment than it decides on elsewhere)."""
        return self.horizon

    def _conflicts(self, t: np.ndarray, s: np.ndarray, points: np.ndarray) -> bool:
        return self._margin(t, s, points) < self.pet

    def _margin(self, t: np.ndarray, s: np.ndarray, points: np.ndarray) -> float:
        """The smallest time between the ego and a predicted car within ``reach`` of the same route position
        (``horizon`` where there is none), less what that point's gap asks beyond ``pet`` (``merge_pet`` where the
        car merges along the route): the profile conflicts where it is under ``pet``."""
        near_space = np.abs(s[None, :] - points[:, 1:2]) < self.reach
        if not near_space.any():
            return self.horizon
        slack = np.abs(t[None, :] - points[:, :1]) - points[:, 2:3] + self.pet
        return float(min(self.horizon, slack[near_space].min()))
