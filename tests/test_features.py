"""The observation normalisation, compiled (``mtd_ros.core.features.normalise``), gives the numbers of the array
code it replaced (kept here as it was) bit for bit: one matrix or a batch, float64 or float32, absent rows,
values past the clip, NaN. So does the compiled angle wrap (``mtd_ros.core.compiled.wrap_to_pi``), against the
remainder it stands for, on random angles and on every edge of its short cuts."""

from __future__ import annotations

import numpy as np
import pytest

from mtd_ros.core.compiled import wrap_to_pi
from mtd_ros.core.features import CLIP, NORM_FEATURES, POSITION_SCALE, VELOCITY_SCALE, normalise
from mtd_ros.core.scenario import FEATURES

_I = {name: FEATURES.index(name) for name in FEATURES}


def array_normalise(matrix: np.ndarray) -> np.ndarray:
    m = np.asarray(matrix, dtype=np.float64)
    presence = (m[..., _I["presence"]] > 0.5).astype(np.float64)
    pos = m[..., [_I["x"], _I["y"]]]
    vel = m[..., [_I["vx"], _I["vy"]]]
    heading = m[..., _I["heading"]]
    out = np.concatenate([presence[..., None], pos / POSITION_SCALE, (pos - pos[..., :1, :]) / POSITION_SCALE,
                          vel / VELOCITY_SCALE, (vel - vel[..., :1, :]) / VELOCITY_SCALE,
                          np.cos(heading)[..., None], np.sin(heading)[..., None]], axis=-1)
    return (np.clip(out, -CLIP, CLIP) * presence[..., None]).astype(np.float32)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_normalise_equals_the_array_code_bit_for_bit(dtype):
    rng = np.random.default_rng(11)
    m = rng.normal(size=(400, 10, len(FEATURES))) * [1, 150, 150, 30, 30, 4]  # past the clip too
    m[..., _I["presence"]] = rng.uniform(0, 1, (400, 10))
    m[3, 2, _I["x"]] = np.nan
    m = m.astype(dtype)
    with np.errstate(invalid="ignore"):
        for got, want in ((normalise(m), array_normalise(m)), (normalise(m[7]), array_normalise(m[7])),
                          (normalise(m[:6].reshape(2, 3, 10, -1)), array_normalise(m[:6].reshape(2, 3, 10, -1)))):
            assert got.dtype == np.float32 and got.shape[-1] == len(NORM_FEATURES)
            np.testing.assert_array_equal(got, want)
            assert np.array_equal(np.signbit(got), np.signbit(want))


def test_normalise_refuses_a_matrix_of_other_features():
    with pytest.raises(ValueError, match="features per vehicle"):
        normalise(np.zeros((10, 5)))


def test_the_compiled_wrap_is_the_remainder_it_stands_for():
    rng = np.random.default_rng(12)
    edges = []
    for k in range(-4, 6):
        for base in (k * 2 * np.pi - np.pi, k * 2 * np.pi):
            up = down = base
            for _ in range(4):
                edges += [up, down]
                up, down = np.nextafter(up, np.inf), np.nextafter(down, -np.inf)
    x = np.concatenate([rng.uniform(-20, 20, 20_000), rng.uniform(-7, 7, 20_000), edges,
                        -np.pi - rng.exponential(1e-15, 100), [0.0, -0.0, 1e-300, -1e-300, np.nan]])
    want = ((x + np.pi) % (2 * np.pi)) - np.pi
    got = np.array([wrap_to_pi(v) for v in x])
    np.testing.assert_array_equal(got, want)
    assert np.array_equal(np.signbit(got), np.signbit(want))
