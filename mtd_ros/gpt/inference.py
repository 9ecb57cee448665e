"""Exact, fast decoding for one episode at a time: the GPT's blocks as NumPy matrix products with a key/value cache.

Every token embedding depends on its own step only (``GPT.embed``), and a token's
keys and values in a layer depend on the tokens before it in the window. So while
the window still starts at the episode's first step, the keys and values of the
earlier tokens stay valid and each new step costs one token (``extend``). Once the
window slides (step >= K) every retained token has lost a predecessor, its hidden
states change in every layer above the first, and the window is recomputed from
the stored embeddings (``recompute``). In both, the last layer runs its attention
output and MLP for the last token only, the one whose logits are asked for.
Dropout is off: this is the eval-mode forward of ``GPT``, checked against it in
``tests/test_gpt.py``.

The one-token step (``_step``, the decision's latency) is one compiled call (``mtd_ros.gpt.kernel``: at batch 1
and d = 128 NumPy's dispatch of ~150 tiny operations, not their arithmetic, was the cost); the window's recompute
(``_forward``, off the decision's latency: ``GPTPolicy.prepare``) stays NumPy matrix products. Both read the same
maps, made once: the LayerNorm gains and biases and the attention scale folded into the linear maps that follow
them (in float64, stored as float32), every bias the last row of its map (the input carries a trailing 1), GELU's
factor 1/2 folded into the map after it; each token's q, k and v are one row of the cache. The logits match
``GPT.forward`` to ~1e-6. Runs on the CPU whatever device the model is on.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from mtd_ros.gpt import kernel
from mtd_ros.gpt.model import GPT

_SQRT_HALF = np.float32(math.sqrt(0.5))


def _np(p: torch.Tensor | None) -> np.ndarray | None:
    return None if p is None else p.detach().to("cpu", torch.float64).numpy()


def _folded(linear: torch.nn.Linear, ln: torch.nn.LayerNorm | None = None, scale: np.ndarray | float = 1.0,
            gain: float = 1.0) -> np.ndarray:
    """``linear(ln(x))`` as ``[normalised(x), 1] @ w`` (``linear(gain * x)`` as ``[x, 1] @ w`` without ``ln``): the
    LayerNorm's gain and bias, ``scale`` (per output) and ``gain`` folded into the map, the bias its last row, in
    float64, stored as float32."""
    w = _np(linear.weight).T
    b = np.zeros(w.shape[1]) if linear.bias is None else _np(linear.bias)
    if ln is not None:
        b = b + (0.0 if ln.bias is None else _np(ln.bias) @ w)
        w = w * _np(ln.weight)[:, None]
    return np.ascontiguousarray(np.concatenate([w * gain * scale, (b * scale)[None]]), np.float32)


def _with_ones(x: np.ndarray) -> np.ndarray:
    """``x`` (n, k) with a column of ones after it, (n, k + 1): the input of a map whose last row is its bias."""
    out = np.empty((x.shape[0], x.shape[1] + 1), np.float32)
    out[:, :-1] = x
    out[:, -1] = 1.0
    return out


class FastDecoder:
    def __init__(self, model: GPT) -> None:
        c = model.config
        self.config = c
        d = self.d = c.n_embd
        H = self.n_head = c.n_head
        hd = self.hd = d // H
        self.eps = float(model.ln_f.eps)
        self.mean = np.full(d, 1.0 / d, np.float32)
        q_scale = np.concatenate([np.full(d, 1.0 / np.sqrt(hd)), np.ones(2 * d)])

        # per layer: (LN 1 + qkv with the attention scale), the attention output, (LN 2 + MLP in), MLP out (with
        # GELU's 1/2)
        layers = [(_folded(b.attn.c_attn, b.ln_1, q_scale), _folded(b.attn.c_proj),
                   _folded(b.mlp.c_fc, b.ln_2), _folded(b.mlp.c_proj, gain=0.5)) for b in model.h]
        # stacked over the layers, (L, k + 1, m) each: the compiled step reads them whole, the recompute layer by layer
        self._wa, self._wp, self._wf, self._wf2 = (np.ascontiguousarray(np.stack(maps)) for maps in zip(*layers))
        self.out = np.concatenate([_folded(head, model.ln_f) for head in model.output_heads()], axis=1)
        self.max_tokens = c.context * c.tokens_per_step
        # each token's q, k, v (the query kept too, so that the product writes the row in one go)
        self.cache = np.zeros((len(layers), self.max_tokens, 3 * d), np.float32)
        self.n = 0  # tokens in the cache

    def reset(self) -> None:
        self.n = 0

    def extend(self, x: np.ndarray) -> np.ndarray:
        """Append ``x`` (n, d) after the cached tokens; logits (every output head's, concatenated) of the last one."""
        if self.n + x.shape[0] > self.max_tokens:
            raise ValueError(f"the cache holds {self.max_tokens} tokens; recompute the window instead")
        if x.shape[0] == 1:
            return self._step(x[0])
        return self._forward(x, self.n)

    def recompute(self, x: np.ndarray) -> np.ndarray:
        """Forget the cache and run the whole window ``x`` (N, d); logits (every output head's, concatenated) of its last token."""
        return self._forward(x, 0)

    def _step(self, token: np.ndarray) -> np.ndarray:
        """One token after the ``n`` cached ones: its logits, its q, k, v left in the cache (``kernel.step``)."""
        logits = kernel.step(np.asarray(token, np.float32), self.n, self._wa, self._wp, self._wf, self._wf2, self.out,
                             self.cache, self.n_head, self.eps)
        self.n += 1
        return logits

    def _forward(self, x: np.ndarray, p: int) -> np.ndarray:
        """Tokens ``x`` (n, d) from position ``p`` on, as ``_step`` computes one."""
        x = np.array(x, np.float32)
        n, d, H, hd = x.shape[0], self.d, self.n_head, self.hd
        end = p + n
        # query i (at position p + i) sees keys 0 .. p + i
        hidden = None if n == 1 else np.arange(end)[None, :] > (p + np.arange(n))[:, None]
        last = len(self._wa) - 1
        for i, (wa, wp, wf, wf2) in enumerate(zip(self._wa, self._wp, self._wf, self._wf2)):
            rows = self.cache[i]
            rows[p:end] = _with_ones(self._normalised_rows(x)) @ wa
            q = rows[p:end, :d].reshape(n, H, hd).transpose(1, 0, 2)
            if i == last and n > 1:
                q, x = q[:, -1:], x[-1:]
                hidden = None
            keys = rows[:end, d:2 * d].reshape(end, H, hd).transpose(1, 2, 0)
            scores = q @ keys  # (H, n, end)
            if hidden is not None:
                scores[:, hidden] = -np.inf
            scores -= scores.max(-1, keepdims=True)
            np.exp(scores, out=scores)
            scores /= scores.sum(-1, keepdims=True)
            values = rows[:end, 2 * d:].reshape(end, H, hd).transpose(1, 0, 2)
            x = x + _with_ones((scores @ values).transpose(1, 0, 2).reshape(-1, d)) @ wp
            h = _with_ones(self._normalised_rows(x)) @ wf
            erf = h * _SQRT_HALF
            torch.from_numpy(erf).erf_()
            erf += 1.0
            erf *= h
            x += _with_ones(erf) @ wf2
        self.n = end
        return (_with_ones(self._normalised_rows(x[-1:])) @ self.out)[0]

    def _normalised_rows(self, x: np.ndarray) -> np.ndarray:
        xc = x - (x @ self.mean)[:, None]
        return xc * ((xc * xc) @ self.mean + np.float32(self.eps))[:, None] ** -0.5
