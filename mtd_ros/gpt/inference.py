"""Exact, fast decoding for one episode at a time: the GPT's blocks as plain tensor ops with a key/value cache.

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
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from mtd_ros.gpt.model import GPT


class FastDecoder:
    def __init__(self, model: GPT) -> None:
        c = model.config
        self.config = c
        self.d, self.n_head = c.n_embd, c.n_head
        self.hd = c.n_embd // c.n_head

        def t(p: torch.Tensor | None) -> torch.Tensor | None:
            return None if p is None else p.detach().clone()

        self.layers = [
            (t(b.ln_1.weight), t(b.ln_1.bias), t(b.attn.c_attn.weight), t(b.attn.c_attn.bias),
             t(b.attn.c_proj.weight), t(b.attn.c_proj.bias), t(b.ln_2.weight), t(b.ln_2.bias),
             t(b.mlp.c_fc.weight), t(b.mlp.c_fc.bias), t(b.mlp.c_proj.weight), t(b.mlp.c_proj.bias))
            for b in model.h
        ]
        self.ln_f = (t(model.ln_f.weight), t(model.ln_f.bias))
        self.head = t(model.head.weight)
        self.value = (t(model.value.weight), t(model.value.bias)) if c.value_head else None
        device = self.head.device
        self.max_tokens = c.context * c.tokens_per_step
        self.kv = torch.zeros(len(self.layers), 2, self.n_head, self.max_tokens, self.hd, device=device,
                              dtype=self.head.dtype)
        self.n = 0  # tokens in the cache

    def reset(self) -> None:
        self.n = 0

    def extend(self, x: torch.Tensor) -> torch.Tensor:
        """Append ``x`` (n, d) after the cached tokens; logits (``config.outputs``,) of the last one."""
        if self.n + x.shape[0] > self.max_tokens:
            raise ValueError(f"the cache holds {self.max_tokens} tokens; recompute the window instead")
        return self._forward(x, self.n)

    def recompute(self, x: torch.Tensor) -> torch.Tensor:
        """Forget the cache and run the whole window ``x`` (N, d); logits (``config.outputs``,) of its last token."""
        return self._forward(x, 0)

    def _forward(self, x: torch.Tensor, p: int) -> torch.Tensor:
        n, d, H, hd = x.shape[0], self.d, self.n_head, self.hd
        end = p + n
        mask = None
        causal = False
        if n > 1 and p == 0:
            causal = True
        elif n > 1:
            mask = torch.ones(n, end, dtype=torch.bool, device=x.device).tril(diagonal=p)
        last = len(self.layers) - 1
        for i, (w1, b1, wa, ba, wp, bp, w2, b2, wf, bf, wf2, bf2) in enumerate(self.layers):
            h = F.layer_norm(x, (d,), w1, b1)
            qkv = F.linear(h, wa, ba).view(n, 3, H, hd).permute(1, 2, 0, 3)
            self.kv[i, :, :, p:end] = qkv[1:]
            q = qkv[0]
            if i == last and n > 1:
                q, x = q[:, -1:], x[-1:]
                mask = None if causal else mask[-1:]
                causal = False
            y = F.scaled_dot_product_attention(q, self.kv[i, 0, :, :end], self.kv[i, 1, :, :end], attn_mask=mask,
                                               is_causal=causal)
            x = x + F.linear(y.transpose(0, 1).reshape(-1, d), wp, bp)
            x = x + F.linear(F.gelu(F.linear(F.layer_norm(x, (d,), w2, b2), wf, bf)), wf2, bf2)
        self.n = end
        h = F.layer_norm(x[-1], (d,), *self.ln_f)
        if self.value is None:
            return F.linear(h, self.head)
        return torch.cat([F.linear(h, self.head), F.linear(h, *self.value)])
