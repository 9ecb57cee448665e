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

import gymnasium as gym
import numpy as np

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

    Row 0 is the ego (as in the env); a batch ``(..., vehicles, features)`` works too.
    """
    m = np.asarray(matrix, dtype=np.float64)
    if m.shape[-1] != len(FEATURES):
        raise ValueError(f"observation has {m.shape[-1]} features per vehicle, expected {len(FEATURES)} {FEATURES}")
    presence = (m[..., _I["presence"]] > 0.5).astype(np.float64)
    pos = m[..., [_I["x"], _I["y"]]]
    vel = m[..., [_I["vx"], _I["vy"]]]
    heading = m[..., _I["heading"]]
    ego_pos = pos[..., :1, :]
    ego_vel = vel[..., :1, :]
    out = np.concatenate(
        [
            presence[..., None],
            pos / POSITION_SCALE,
            (pos - ego_pos) / POSITION_SCALE,
            vel / VELOCITY_SCALE,
            (vel - ego_vel) / VELOCITY_SCALE,
            np.cos(heading)[..., None],
            np.sin(heading)[..., None],
        ],
        axis=-1,
    )
    out = np.clip(out, -CLIP, CLIP) * presence[..., None]
    return out.astype(np.float32)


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
