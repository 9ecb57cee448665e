"""The paper's ego-attention policy network as an SB3 features extractor.

Per-vehicle MLP encoder (2 x 64), then one multi-head attention layer (2 heads,
feature size 128) in which the ego's embedding is the only query and every present
vehicle (the ego included) is a key / value; absent vehicles (presence 0) are
masked out of the softmax, so nothing in an absent row can change the output.
The "MLP decoder" of the paper is SB3's ``net_arch`` on top of these features, and
PPO's value network gets its own copy of the extractor on the same inputs
(``share_features_extractor=False``). The design follows Leurent & Mercat,
"Social attention for autonomous decision-making in dense traffic" (rl-agents).
"""

from __future__ import annotations

import math

import gymnasium as gym
import torch
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn


class EgoAttentionExtractor(BaseFeaturesExtractor):
    """``(batch, vehicles, features)`` with presence in feature 0 -> ``(batch, feature_size)``."""

    def __init__(
        self,
        observation_space: gym.spaces.Box,
        encoder_size: int = 64,
        heads: int = 2,
        feature_size: int = 128,
    ) -> None:
        super().__init__(observation_space, features_dim=feature_size)
        if observation_space.shape is None or len(observation_space.shape) != 2:
            raise ValueError(f"EgoAttentionExtractor needs a (vehicles, features) observation, got {observation_space.shape}")
        if feature_size % heads:
            raise ValueError(f"feature_size {feature_size} is not a multiple of heads {heads}")
        n_features = observation_space.shape[1]
        self.heads = heads
        self.head_size = feature_size // heads
        self.encoder = nn.Sequential(
            nn.Linear(n_features, encoder_size), nn.ReLU(),
            nn.Linear(encoder_size, encoder_size), nn.ReLU(),
        )
        self.query = nn.Linear(encoder_size, feature_size, bias=False)
        self.key = nn.Linear(encoder_size, feature_size, bias=False)
        self.value = nn.Linear(encoder_size, feature_size, bias=False)
        self.combine = nn.Linear(feature_size, feature_size)
        self.last_attention: torch.Tensor | None = None  # (batch, heads, vehicles), for inspection

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        batch, vehicles, _ = observations.shape
        present = observations[..., 0] > 0.5
        present = present.clone()
        present[:, 0] = True  # the ego always attends to itself: no empty softmax
        embedded = self.encoder(observations)  # (B, N, E)

        def split(x: torch.Tensor) -> torch.Tensor:  # (B, n, F) -> (B, H, n, F/H)
            return x.view(batch, -1, self.heads, self.head_size).transpose(1, 2)

        q = split(self.query(embedded[:, :1]))  # (B, H, 1, d)
        k = split(self.key(embedded))  # (B, H, N, d)
        v = split(self.value(embedded))
        scores = q @ k.transpose(-1, -2) / math.sqrt(self.head_size)  # (B, H, 1, N)
        scores = scores.masked_fill(~present[:, None, None, :], float("-inf"))
        weights = torch.softmax(scores, dim=-1)
        self.last_attention = weights[:, :, 0].detach()
        attended = (weights @ v).transpose(1, 2).reshape(batch, self.heads * self.head_size)
        return torch.relu(self.combine(attended))
