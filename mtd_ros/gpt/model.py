"""MTD-GPT: a GPT-2 decoder over driving steps (paper Sec. IV-C), in the manner of nanoGPT's model.py.

Inputs per step t: the state s_t (the normalised observation matrix, flattened, and with
``inputs=observation+rule_map`` the map rule's assessment of it: ``mtd_ros.gpt.inputs``), the
return-to-go g_t (divided by ``rtg_scale``), the previous executed action a_{t-1}
(``START`` at t = 0) and the task. Two token layouts:

- ``step`` (the paper's): one token per step, an embedding of <s_t, a_{t-1}, g_t, task>,
  whose output predicts a_t;
- ``interleaved`` (the Decision Transformer's): tokens (g_t, s_t, a_t) per step, the task
  added to each; a_t is predicted from the s_t token's output.

One head: the logits of the three actions. Experiments with more heads (an outcome head, a
shield) subclass ``GPT`` in ``mtd_ros.research`` (``build_heads``, ``output_heads``).

Positions are told by a learned embedding of the absolute episode timestep (no
position-in-window embedding), so every token's embedding depends on that token alone:
what ``mtd_ros.gpt.inference`` relies on to cache exactly.

Parameter counts: a GPT-2 block has 12 d^2 + 13 d parameters, so 3 / 6 / 12 blocks at
d = 128 are 0.59 / 1.19 / 2.38 M and 3 / 6 blocks at d = 1024 are 37.8 / 75.5 M; the
paper's sizes are these block counts. ``num_params`` counts every parameter (embeddings
and head too), which adds 1-2 % at d = 128.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import torch
import torch.nn as nn
import torch.nn.functional as F

from mtd_ros.gpt.inputs import check_inputs

LAYOUTS: tuple[str, ...] = ("step", "interleaved")
N_ACTIONS = 3
N_TASKS = 3
START = N_ACTIONS  # the "previous action" of step 0
IGNORE = -100  # target of a step without a label (padding, or no teacher label)


@dataclass(frozen=True)
class GPTConfig:
    n_layer: int = 6
    n_head: int = 4
    n_embd: int = 128
    dropout: float = 0.1
    context: int = 30  # K: steps the model sees
    max_timestep: int = 64  # > the 40 steps of an episode
    state_dim: int = 110  # vehicles_count * len(NORM_FEATURES), plus the assessment's with inputs=observation+rule_map
    inputs: str = "observation"  # what a state is (mtd_ros.gpt.inputs.INPUTS)
    layout: str = "step"
    task_input: bool = True
    rtg_scale: float = 10.0
    bias: bool = True
    rtg_input: bool = True
    action_input: bool = True  # off: every step's previous action reads START (the copycat ablation)
    time_input: bool = True  # off: no timestep embedding; only the causal order tells positions (the ablation)

    def __post_init__(self) -> None:
        if self.layout not in LAYOUTS:
            raise ValueError(f"unknown layout {self.layout!r}; known: {', '.join(LAYOUTS)}")
        if not self.action_input and self.layout != "step":
            raise ValueError("action_input=False is for the step layout: the interleaved one has action tokens")
        check_inputs(self.inputs)
        if self.n_embd % self.n_head:
            raise ValueError(f"n_embd {self.n_embd} is not a multiple of n_head {self.n_head}")

    @property
    def tokens_per_step(self) -> int:
        return 1 if self.layout == "step" else 3

    def to_dict(self) -> dict:
        return asdict(self)


PRESETS: dict[str, dict] = {
    "600K": dict(n_layer=3, n_head=4, n_embd=128),
    "1.2M": dict(n_layer=6, n_head=4, n_embd=128),
    "2.4M": dict(n_layer=12, n_head=4, n_embd=128),
    "38M": dict(n_layer=3, n_head=4, n_embd=1024),
    "75M": dict(n_layer=6, n_head=4, n_embd=1024),
}
PAPER_PARAMS: dict[str, int] = {"600K": 600_000, "1.2M": 1_200_000, "2.4M": 2_400_000, "38M": 38_000_000,
                                "75M": 75_000_000}


def preset(name: str, **overrides) -> GPTConfig:
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; known presets: {', '.join(PRESETS)}")
    return replace(GPTConfig(**PRESETS[name]), **overrides)


class CausalSelfAttention(nn.Module):
    def __init__(self, config: GPTConfig) -> None:
        super().__init__()
        self.c_attn = nn.Linear(config.n_embd, 3 * config.n_embd, bias=config.bias)
        self.c_proj = nn.Linear(config.n_embd, config.n_embd, bias=config.bias)
        self.resid_dropout = nn.Dropout(config.dropout)
        self.n_head = config.n_head
        self.dropout = config.dropout

    def features(self, states: torch.Tensor, rtg: torch.Tensor, prev_actions: torch.Tensor,
                 timesteps: torch.Tensor, tasks: torch.Tensor) -> torch.Tensor:
        """(B, T, n_embd): the last hidden state of every step's prediction (the s_t tokens when interleaved)."""
        x = self.drop(self.embed(states, rtg, prev_actions, timesteps, tasks))
        for block in self.h:
            x = block(x)
        x = self.ln_f(x)
        return x[:, 1::3] if self.config.layout == "interleaved" else x

    def forward(self, states: torch.Tensor, rtg: torch.Tensor, prev_actions: torch.Tensor, timesteps: torch.Tensor,
                tasks: torch.Tensor, targets: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Logits (B, T, 3) for every step; with ``targets`` (IGNORE where none) also their mean cross-entropy."""
        logits = self.head(self.features(states, rtg, prev_actions, timesteps, tasks))
        loss = None
        if targets is not None:
            loss = F.cross_entropy(logits.reshape(-1, N_ACTIONS), targets.reshape(-1), ignore_index=IGNORE)
        return logits, loss

    def configure_optimizer(self, lr: float, weight_decay: float, betas: tuple[float, float] = (0.9, 0.95),
                            device_type: str = "cpu") -> torch.optim.AdamW:
        """AdamW, decaying the matrices (weights, embeddings) and not the biases or LayerNorm gains."""
        params = [p for p in self.parameters() if p.requires_grad]
        groups = [{"params": [p for p in params if p.dim() >= 2], "weight_decay": weight_decay},
                  {"params": [p for p in params if p.dim() < 2], "weight_decay": 0.0}]
        return torch.optim.AdamW(groups, lr=lr, betas=betas, fused=device_type == "cuda")
