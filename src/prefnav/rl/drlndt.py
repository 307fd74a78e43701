"""DRLNDT's state encoder: a transformer over the last n frames [latent, ego, previous action], as an SB3 extractor.

The features are the transformer's output at the newest frame (with `skip_newest_frame`, followed by the newest
frame itself, so the SAC networks also read the current state unprojected). Padding frames (valid = 0, before the
episode start) are masked out of attention. The final layer computes attention for the newest frame only (its query),
which gives the same features as a full encoder layer read at that position at a fraction of the cost.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn


@dataclass(frozen=True)
class TransformerConfig:
    """Paper (Table 1): n = 50, 6 heads × 64, MLP 512. `n_layers` is not in the paper; 1 by default."""

    history_len: int = 8
    n_heads: int = 2
    head_dim: int = 32
    mlp_dim: int = 128
    n_layers: int = 1
    dropout: float = 0.0
    skip_newest_frame: bool = False  # not in the paper: the newest frame beside the features

    def __post_init__(self) -> None:
        for name in ("history_len", "n_heads", "head_dim", "mlp_dim", "n_layers"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not 0 <= self.dropout < 1:
            raise ValueError(f"dropout must be in [0, 1), got {self.dropout}")
        if not isinstance(self.skip_newest_frame, bool):
            raise ValueError(f"skip_newest_frame must be true or false, got {self.skip_newest_frame!r}")

    @property
    def d_model(self) -> int:
        return self.n_heads * self.head_dim


class Block(nn.Module):
    """Pre-norm transformer block; with `last_only` the queries (and output) are the newest frame alone."""

    def __init__(self, d_model: int, n_heads: int, mlp_dim: int, dropout: float, last_only: bool):
        super().__init__()
        self.last_only = last_only
        self.norm1 = nn.LayerNorm(d_model)
        self.attn = nn.MultiheadAttention(d_model, n_heads, dropout=dropout, batch_first=True)
        self.norm2 = nn.LayerNorm(d_model)
        self.mlp = nn.Sequential(nn.Linear(d_model, mlp_dim), nn.GELU(), nn.Linear(mlp_dim, d_model))

    def forward(self, x: torch.Tensor, pad: torch.Tensor) -> torch.Tensor:
        h = self.norm1(x)
        q = h[:, -1:] if self.last_only else h
        x = x[:, -1:] if self.last_only else x
        x = x + self.attn(q, h, h, key_padding_mask=pad, need_weights=False)[0]
        return x + self.mlp(self.norm2(x))


class HistoryTransformer(BaseFeaturesExtractor):
    """(B, n, d_frame) window → (B, d_model) features of the newest frame; with `skip_newest_frame`,
    (B, d_model + d_frame - 1): the features, then the newest frame without its valid flag."""

    def __init__(self, observation_space: spaces.Box, n_heads: int = 2, head_dim: int = 32, mlp_dim: int = 128,
                 n_layers: int = 1, dropout: float = 0.0, skip_newest_frame: bool = False):
        n, d_frame = observation_space.shape
        d_model = n_heads * head_dim
        super().__init__(observation_space, features_dim=d_model + (d_frame - 1 if skip_newest_frame else 0))
        self.skip_newest_frame = skip_newest_frame
        self.embed = nn.Linear(d_frame - 1, d_model)
        self.pos = nn.Parameter(torch.zeros(1, n, d_model))
        nn.init.normal_(self.pos, std=0.02)
        self.blocks = nn.ModuleList(
            Block(d_model, n_heads, mlp_dim, dropout, last_only=(k == n_layers - 1)) for k in range(n_layers))
        self.norm = nn.LayerNorm(d_model)

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        frames, valid = observations[..., :-1], observations[..., -1]
        pad = valid < 0.5
        pad[:, -1] = False  # the newest frame is always real; keeps attention defined for any input
        x = self.embed(frames) + self.pos
        for block in self.blocks:
            x = block(x, pad)
        features = self.norm(x[:, -1])
        return torch.cat([features, frames[:, -1]], dim=-1) if self.skip_newest_frame else features


def policy_kwargs(config: TransformerConfig, net_arch: list[int]) -> dict:
    """SB3 SAC policy_kwargs for DRLNDT (actor and critic each get their own transformer, as SAC's default)."""
    return {
        "features_extractor_class": HistoryTransformer,
        "features_extractor_kwargs": {"n_heads": config.n_heads, "head_dim": config.head_dim,
                                      "mlp_dim": config.mlp_dim, "n_layers": config.n_layers,
                                      "dropout": config.dropout, "skip_newest_frame": config.skip_newest_frame},
        "net_arch": list(net_arch),
    }
