"""The GPT's one-token decoding step as one compiled function (Numba): ``FastDecoder``'s step without a Python call
per operation.

At batch 1 and d = 128 a step is ~1.1 M multiply-adds, a few tens of microseconds of arithmetic; in NumPy its
~150 operations cost a microsecond or more each to dispatch. Here the whole step is one call: the matrix-vector
products as row-by-row sums that the compiler vectorises, the LayerNorms, the softmax over the cached keys and GELU
in place. It reads ``FastDecoder``'s folded maps (every bias the last row of its map, the LayerNorm gains and the
attention scale folded in) and writes each token's q, k, v into the same cache. float32 throughout, as the NumPy
step; it equals it to float rounding (``tests/test_gpt.py``). Compiled once per machine (``cache=True``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, fastmath=True)
def _affine(u: np.ndarray, w: np.ndarray, out: np.ndarray) -> None:
    """``out = [u, 1] @ w``: ``w``'s last row is the bias."""
    n = u.shape[0]
    m = out.shape[0]
    for j in range(m):
        out[j] = w[n, j]
    for i in range(n):
        ui = u[i]
        for j in range(m):
            out[j] += ui * w[i, j]


@njit(cache=True, nogil=True, fastmath=True)
def _normalise(x: np.ndarray, eps: float, out: np.ndarray) -> None:
    """LayerNorm of ``x`` without its gain and bias (folded into the next map)."""
    d = x.shape[0]
    mean = np.float32(0.0)
    for i in range(d):
        mean += x[i]
    mean /= d
    var = np.float32(0.0)
    for i in range(d):
        c = x[i] - mean
        out[i] = c
        var += c * c
    scale = np.float32(1.0 / math.sqrt(var / d + eps))
    for i in range(d):
        out[i] *= scale


@njit(cache=True, nogil=True, fastmath=True)
def step(token: np.ndarray, p: int, wa: np.ndarray, wp: np.ndarray, wf: np.ndarray, wf2: np.ndarray,
         w_out: np.ndarray, cache: np.ndarray, n_head: int, eps: float) -> np.ndarray:
    """The logits of ``token`` (d,) after the ``p`` cached tokens; its q, k, v written to row ``p`` of each layer's
    ``cache`` (layers, tokens, 3 d). Maps per layer: ``wa`` (d + 1, 3 d), ``wp`` (d + 1, d), ``wf`` (d + 1, 4 d),
    ``wf2`` (4 d + 1, d, GELU's 1/2 folded in); ``w_out`` (d + 1, logits)."""
    d = token.shape[0]
    hd = d // n_head
    end = p + 1
    x = token.copy()
    u = np.empty(d, np.float32)
    y = np.empty(d, np.float32)
    r = np.empty(d, np.float32)
    h = np.empty(wf.shape[2], np.float32)
    scores = np.empty(end, np.float32)
    sqrt_half = np.float32(math.sqrt(0.5))
    for layer in range(wa.shape[0]):
        rows = cache[layer]
        _normalise(x, eps, u)
        _affine(u, wa[layer], rows[p])
        for head in range(n_head):
            lo = head * hd
            top = np.float32(-np.inf)
            for t in range(end):
                s = np.float32(0.0)
                for i in range(lo, lo + hd):
                    s += rows[p, i] * rows[t, d + i]
                scores[t] = s
                if s > top:
                    top = s
            total = np.float32(0.0)
            for t in range(end):
                e = np.float32(math.exp(scores[t] - top))
                scores[t] = e
                total += e
            for i in range(lo, lo + hd):
                y[i] = 0.0
            for t in range(end):
                a = scores[t] / total
                for i in range(lo, lo + hd):
                    y[i] += a * rows[t, 2 * d + i]
        _affine(y, wp[layer], r)
        for i in range(d):
            x[i] += r[i]
        _normalise(x, eps, u)
        _affine(u, wf[layer], h)
        for j in range(h.shape[0]):
            h[j] = h[j] * (np.float32(1.0) + np.float32(math.erf(h[j] * sqrt_half)))  # 2 GELU(h)
        _affine(h, wf2[layer], r)
        for i in range(d):
            x[i] += r[i]
    _normalise(x, eps, u)
    out = np.empty(w_out.shape[1], np.float32)
    _affine(u, w_out, out)
    return out
