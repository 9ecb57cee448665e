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

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        B, T, C = x.size()
        q, k, v = self.c_attn(x).view(B, T, 3, self.n_head, C // self.n_head).permute(2, 0, 3, 1, 4)
        y = F.scaled_dot_product_attention(q, k, v, dropout_p=self.dropout if self.training else 0.0, is_causal=True)
        y = y.transpose(1, 2).reshape(B, T, C)
        return self.resid_dropout(self.c_proj(y))


class MLP(nn.Module):
    def __init__(self, config: GPTConfig) -> None:
        super().__init__()
        self.c_fc = nn.Linear(config.n_embd, 4 * config.n_embd, bias=config.bias)
        self.c_proj = nn.Linear(4 * config.n_embd, config.n_embd, bias=config.bias)
        self.dropout = nn.Dropout(config.dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.dropout(self.c_proj(F.gelu(self.c_fc(x))))


class Block(nn.Module):
    def __init__(self, config: GPTConfig) -> None:
        super().__init__()
        self.ln_1 = nn.LayerNorm(config.n_embd, bias=config.bias)
        self.attn = CausalSelfAttention(config)
        self.ln_2 = nn.LayerNorm(config.n_embd, bias=config.bias)
        self.mlp = MLP(config)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.attn(self.ln_1(x))
        return x + self.mlp(self.ln_2(x))


class GPT(nn.Module):
    config_class = GPTConfig

    def __init__(self, config: GPTConfig) -> None:
        super().__init__()
        self.config = config
        d = config.n_embd
        tasks = N_TASKS if config.task_input else 0
        if config.layout == "step":
            # one linear over [state, rtg, one-hot previous action (+ START), one-hot task]
            self.embed_step = nn.Linear(config.state_dim + 1 + N_ACTIONS + 1 + tasks, d)
        else:
            self.embed_state = nn.Linear(config.state_dim, d)
            self.embed_rtg = nn.Linear(1, d)
            self.embed_action = nn.Embedding(N_ACTIONS, d)
            if config.task_input:
                self.embed_task = nn.Embedding(N_TASKS, d)
        if config.time_input:
            self.wte_time = nn.Embedding(config.max_timestep, d)
        self.drop = nn.Dropout(config.dropout)
        self.h = nn.ModuleList([Block(config) for _ in range(config.n_layer)])
        self.ln_f = nn.LayerNorm(d, bias=config.bias)
        self.head = nn.Linear(d, N_ACTIONS, bias=False)
        self.build_heads(config)
        self.apply(self._init_weights)
        for name, p in self.named_parameters():
            if name.endswith("c_proj.weight"):
                torch.nn.init.normal_(p, mean=0.0, std=0.02 / math.sqrt(2 * config.n_layer))

    def _init_weights(self, module: nn.Module) -> None:
        if isinstance(module, (nn.Linear, nn.Embedding)):
            torch.nn.init.normal_(module.weight, mean=0.0, std=0.02)
            if getattr(module, "bias", None) is not None:
                torch.nn.init.zeros_(module.bias)

    def build_heads(self, config: GPTConfig) -> None:
        """Where a subclass adds output heads: built before the weights are initialised, in the order the
        experiments' models were built, so that one seed still gives the weights it gave them."""

    def output_heads(self) -> list[nn.Linear]:
        """The linear maps from the last hidden state to the logits, in the order of the logits."""
        return [self.head]

    def num_params(self) -> int:
        return sum(p.numel() for p in self.parameters())

    def embed(self, states: torch.Tensor, rtg: torch.Tensor, prev_actions: torch.Tensor, timesteps: torch.Tensor,
              tasks: torch.Tensor) -> torch.Tensor:
        """(B, T) steps -> (B, T * tokens_per_step, n_embd) token embeddings, each a function of its own step only.

        ``states`` (B, T, state_dim), ``rtg`` (B, T) unscaled, ``prev_actions`` (B, T) in 0..START,
        ``timesteps`` (B, T), ``tasks`` (B,).
        """
        c = self.config
        B, T = prev_actions.shape
        g = (rtg / c.rtg_scale if c.rtg_input else torch.zeros_like(rtg)).unsqueeze(-1)
        if not c.action_input:
            prev_actions = torch.full_like(prev_actions, START)
        if c.time_input:
            time = self.wte_time(timesteps.clamp(max=c.max_timestep - 1))
        else:
            time = states.new_zeros(B, T, c.n_embd)
        if c.layout == "step":
            parts = [states, g, F.one_hot(prev_actions, N_ACTIONS + 1).to(states.dtype)]
            if c.task_input:
                parts.append(F.one_hot(tasks, N_TASKS).to(states.dtype)[:, None, :].expand(B, T, N_TASKS))
            return self.embed_step(torch.cat(parts, dim=-1)) + time
        # a_t is the next step's previous action; the last step's a_t is never seen by a prediction
        actions = torch.cat([prev_actions[:, 1:], prev_actions.new_zeros(B, 1)], dim=1).clamp(max=N_ACTIONS - 1)
        tokens = torch.stack([self.embed_rtg(g), self.embed_state(states), self.embed_action(actions)], dim=2)
        tokens = tokens + time[:, :, None, :]
        if c.task_input:
            tokens = tokens + self.embed_task(tasks)[:, None, None, :]
        return tokens.reshape(B, 3 * T, c.n_embd)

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
