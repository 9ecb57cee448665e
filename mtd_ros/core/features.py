"""The observation normalisation shared by the experts and the GPT: physical matrix in, scaled ego-relative matrix out.

The env (and every ROS message) carries physical values so that bags stay policy-agnostic;
what a network wants to see is the policy's own business, so it lives here and is
recorded by name in every exported expert and GPT checkpoint (``NORMALISATION``). A network sees, per
vehicle row: presence, its position in the intersection frame (the intersection's
centre is the origin, so absolute position says which lane and how far from the
conflict zone), its position and velocity relative to the ego, its velocity, and its
heading as cos / sin (no wrap-around at +-pi). Absent rows (presence 0) are all zeros,
whatever the env left in them.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from numba import njit

from mtd_ros.core.scenario import FEATURES

NORMALISATION = "ego-relative-v1"
NORM_FEATURES: tuple[str, ...] = (
    "presence", "x", "y", "dx", "dy", "vx", "vy", "dvx", "dvy", "cos_h", "sin_h",
)
POSITION_SCALE = 100.0  # m: the approach lanes are 100 m long
VELOCITY_SCALE = 20.0  # m/s: above every speed in the scenario
CLIP = 5.0

_I = {name: FEATURES.index(name) for name in FEATURES}


def normalise(matrix: np.ndarray) -> np.ndarray:
    """``(vehicles, len(FEATURES))`` physical matrix -> ``(vehicles, len(NORM_FEATURES))`` float32.

    Row 0 is the ego (as in the env); a batch ``(..., vehicles, features)`` works too. In float64, then rounded:
    each feature scaled, clipped to +-``CLIP``, times the presence (one compiled pass, ``_normalise``).
    """
    m = np.asarray(matrix, dtype=np.float64)
    if m.shape[-1] != len(FEATURES):
        raise ValueError(f"observation has {m.shape[-1]} features per vehicle, expected {len(FEATURES)} {FEATURES}")
    rows = np.ascontiguousarray(m.reshape((-1,) + m.shape[-2:]))
    return _normalise(rows, _COLUMNS).reshape(m.shape[:-1] + (len(NORM_FEATURES),))


_COLUMNS = np.array([_I[name] for name in ("presence", "x", "y", "vx", "vy", "heading")])


def load_compiled() -> None:
    """Normalise a made-up matrix, so that the compiled pass is loaded now (a policy calls this when it is built)
    and the first decision costs what every other does."""
    normalise(np.zeros((1, len(FEATURES))))


@njit(cache=True, nogil=True, error_model="numpy")
def _normalise(m: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """``normalise`` of ``(matrices, vehicles, features)``: presence, x, y, dx, dy (to the ego, row 0), vx, vy, dvx,
    dvy over their scales, cos and sin of the heading; clipped (NaN stays NaN, as ``np.clip`` leaves it), times the
    presence, then float32."""
    out = np.empty((m.shape[0], m.shape[1], 11), np.float32)
    values = np.empty(11)
    p, x, y, vx, vy, h = cols[0], cols[1], cols[2], cols[3], cols[4], cols[5]
    for r in range(m.shape[0]):
        for v in range(m.shape[1]):
            presence = 1.0 if m[r, v, p] > 0.5 else 0.0
            values[0] = presence
            values[1], values[2] = m[r, v, x] / POSITION_SCALE, m[r, v, y] / POSITION_SCALE
            values[3] = (m[r, v, x] - m[r, 0, x]) / POSITION_SCALE
            values[4] = (m[r, v, y] - m[r, 0, y]) / POSITION_SCALE
            values[5], values[6] = m[r, v, vx] / VELOCITY_SCALE, m[r, v, vy] / VELOCITY_SCALE
            values[7] = (m[r, v, vx] - m[r, 0, vx]) / VELOCITY_SCALE
            values[8] = (m[r, v, vy] - m[r, 0, vy]) / VELOCITY_SCALE
            values[9], values[10] = math.cos(m[r, v, h]), math.sin(m[r, v, h])
            for k in range(11):
                c = values[k]
                if c < -CLIP:
                    c = -CLIP
                elif c > CLIP:
                    c = CLIP
                out[r, v, k] = c * presence
    return out


def normalised_space(vehicles_count: int) -> gym.spaces.Box:
    return gym.spaces.Box(-CLIP, CLIP, shape=(vehicles_count, len(NORM_FEATURES)), dtype=np.float32)


class NormalisedObservation(gym.ObservationWrapper):
    """Feed an SB3 learner the normalised matrix instead of the physical one."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        shape = env.observation_space.shape
        if shape is None or len(shape) != 2 or shape[1] != len(FEATURES):
            raise ValueError(f"expected a (vehicles, {len(FEATURES)}) observation, got shape {shape}")
        self.observation_space = normalised_space(shape[0])

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return normalise(observation)
