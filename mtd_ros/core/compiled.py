"""What the compiled loops of several layers share (Numba): the angle wrap of highway-env, as one number.

``wrap_to_pi(x)`` is ``utils.wrap_to_pi``, ``((x + pi) % (2 pi)) - pi``, the same number without the remainder's
cost where ``x + pi`` lies in [-2 pi, 4 pi): there Python's (and NumPy's) remainder is the sum itself, less 2 pi
(exact, by Sterbenz's lemma) or plus 2 pi (rounded, as they round it). Called from other ``@njit`` functions
(``mtd_ros.policies.rule.kernels``, ``mtd_ros.twin.kernels``); ``tests/test_features.py`` checks it against the
remainder on the edges. Numba's cache keys a compiled function on its own file: after editing this one, clear the
callers' caches too (``find mtd_ros -name '*.nbi' -delete``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

_TWO_PI = 2 * np.pi


@njit(cache=True, nogil=True, error_model="numpy")
def wrap_to_pi(x: float) -> float:
    t = x + np.pi
    if 0.0 <= t < _TWO_PI:
        return t - np.pi
    if _TWO_PI <= t < 2 * _TWO_PI:
        return (t - _TWO_PI) - np.pi
    if -_TWO_PI <= t < 0.0:
        return (t + _TWO_PI) - np.pi
    return (t % _TWO_PI) - np.pi
