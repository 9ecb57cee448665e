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

Why NumPy: at batch 1 and d = 128 a step is ~100 tiny operations, and their
dispatch, not their arithmetic, is the cost. NumPy's matrix products and views cost
a microsecond or two each where a torch op costs several. The LayerNorm gains and
biases and the attention scale are folded into the linear maps that follow them
(once, in float64), and GELU's erf is a polynomial accurate to float32 rounding, so
the logits match ``GPT.forward`` to ~1e-6. Runs on the CPU whatever device the
model is on.
"""

from __future__ import annotations

import numpy as np
import torch

from mtd_ros.gpt.model import GPT

# erf by Abramowitz & Stegun 7.1.26 (absolute error <= 1.5e-7, float32's own rounding): GELU within 5e-7 of torch's
_ERF = tuple(np.float32(a) for a in (0.254829592, -0.284496736, 1.421413741, -1.453152027, 1.061405429))
_ERF_P, _SQRT_HALF = np.float32(0.3275911), np.float32(np.sqrt(0.5))


def gelu(x: np.ndarray) -> np.ndarray:
    """GELU, x * Phi(x), as torch's exact (erf) form: one polynomial and one exp, in place where it can be."""
    z = np.abs(x)
    z *= _SQRT_HALF
    t = _ERF_P * z
    t += 1.0
    np.reciprocal(t, out=t)
    a1, a2, a3, a4, a5 = _ERF
    p = t * a5
    for a in (a4, a3, a2, a1):
        p += a
        p *= t
    np.square(z, out=z)
    np.negative(z, out=z)
    np.exp(z, out=z)
    p *= z  # erfc(|x| / sqrt 2)
    p *= -0.5
    p += 0.5  # erf(|x| / sqrt 2) / 2 = Phi(|x|) - 1/2
    np.copysign(p, x, out=p)  # Phi(x) - 1/2 has the sign of x
    p += 0.5
    return x * p


def _np(p: torch.Tensor | None) -> np.ndarray | None:
    return None if p is None else p.detach().to("cpu", torch.float64).numpy()


def _folded(linear: torch.nn.Linear, ln: torch.nn.LayerNorm | None = None, scale: np.ndarray | None = None) -> tuple:
    """``linear(ln(x))`` as ``normalised(x) @ w + b`` (``linear(x)`` as ``x @ w + b`` without ``ln``): the
    LayerNorm's gain and bias, and ``scale`` (per output), folded into the map (in float64, stored as float32)."""
    w = _np(linear.weight).T
    b = np.zeros(w.shape[1]) if linear.bias is None else _np(linear.bias)
    if ln is not None:
        b = b + (0.0 if ln.bias is None else _np(ln.bias) @ w)
        w = w * _np(ln.weight)[:, None]
    if scale is not None:
        w, b = w * scale, b * scale
    return np.ascontiguousarray(w, np.float32), np.asarray(b, np.float32)


class FastDecoder:
    def __init__(self, model: GPT) -> None:
        c = model.config
        self.config = c
        self.d, self.n_head = c.n_embd, c.n_head
        self.hd = c.n_embd // c.n_head
        self.eps = np.float32(model.ln_f.eps)
        self.mean = np.full(c.n_embd, 1.0 / c.n_embd, np.float32)
        q_scale = np.concatenate([np.full(c.n_embd, 1.0 / np.sqrt(self.hd)), np.ones(2 * c.n_embd)])

        # per layer: (LN 1 + qkv with the attention scale), the attention output, (LN 2 + MLP in), MLP out
        self.layers = [(*_folded(b.attn.c_attn, b.ln_1, q_scale), *_folded(b.attn.c_proj),
                        *_folded(b.mlp.c_fc, b.ln_2), *_folded(b.mlp.c_proj)) for b in model.h]
        heads = [_folded(head, model.ln_f) for head in model.output_heads()]
        self.out = (np.concatenate([w for w, _ in heads], axis=1), np.concatenate([b for _, b in heads]))
        self.max_tokens = c.context * c.tokens_per_step
        self.kv = np.zeros((len(self.layers), 2, self.n_head, self.max_tokens, self.hd), np.float32)
        self.n = 0  # tokens in the cache

    def reset(self) -> None:
        self.n = 0

    def extend(self, x: np.ndarray) -> np.ndarray:
        """Append ``x`` (n, d) after the cached tokens; logits (every output head's, concatenated) of the last one."""
        if self.n + x.shape[0] > self.max_tokens:
            raise ValueError(f"the cache holds {self.max_tokens} tokens; recompute the window instead")
        return self._forward(x, self.n)

    def recompute(self, x: np.ndarray) -> np.ndarray:
        """Forget the cache and run the whole window ``x`` (N, d); logits (every output head's, concatenated) of its last token."""
        return self._forward(x, 0)

    def _normalised(self, x: np.ndarray) -> np.ndarray:
        """LayerNorm without its gain and bias (those are folded into the next linear map)."""
        if x.shape[0] == 1:  # the cached step: scalars cost less than (1,) arrays
            xc = x - float(x[0] @ self.mean)
            xc *= 1.0 / np.sqrt(float(xc[0] @ xc[0]) / self.d + self.eps)
            return xc
        xc = x - (x @ self.mean)[:, None]
        return xc * ((xc * xc) @ self.mean + self.eps)[:, None] ** -0.5

    def _forward(self, x: np.ndarray, p: int) -> np.ndarray:
        x = np.asarray(x, np.float32)
        n, d, H, hd = x.shape[0], self.d, self.n_head, self.hd
        end = p + n
        # query i (at position p + i) sees keys 0 .. p + i
        hidden = None if n == 1 else np.arange(end)[None, :] > (p + np.arange(n))[:, None]
        last = len(self.layers) - 1
        for i, (wa, ba, wp, bp, wf, bf, wf2, bf2) in enumerate(self.layers):
            qkv = self._normalised(x) @ wa
            qkv += ba
            qkv = qkv.reshape(n, 3, H, hd).transpose(1, 2, 0, 3)  # (3, H, n, hd)
            self.kv[i, :, :, p:end] = qkv[1:]
            q = qkv[0]
            if i == last and n > 1:
                q, x = q[:, -1:], x[-1:]
                hidden = None
            scores = q @ self.kv[i, 0, :, :end].transpose(0, 2, 1)  # (H, n, end), already scaled by 1 / sqrt(hd)
            if hidden is not None:
                scores[:, hidden] = -np.inf
            scores -= scores.max(-1, keepdims=True)
            np.exp(scores, out=scores)
            scores /= scores.sum(-1, keepdims=True)
            x = x + (scores @ self.kv[i, 1, :, :end]).transpose(1, 0, 2).reshape(-1, d) @ wp
            x += bp
            h = self._normalised(x) @ wf
            h += bf
            x += gelu(h) @ wf2
            x += bf2
        self.n = end
        w, b = self.out
        return self._normalised(x[-1:])[0] @ w + b
