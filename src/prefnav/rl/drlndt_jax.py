"""DRLNDT on the sbx backend: the history transformer of `drlndt.py` in Flax, layer for layer (pre-norm blocks,
padding masked out of attention, the last block attending for the newest frame only, exact GELU, LayerNorm
eps 1e-5), and SBX SAC's actor and twin critic reading the window through it.

As in SB3's SAC, the actor and the critic each have their own transformer; the critic's one transformer feeds both
Q-networks and has a target copy (soft-updated with them). Initial weights follow Flax's default initialisers.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from functools import partial
from typing import Any

import flax.linen as nn
import jax.numpy as jnp
from sbx.common.policies import SquashedGaussianActor, VectorCritic

from prefnav.rl.drlndt import TransformerConfig
from prefnav.rl.sbx_sac import SACPolicy

LAYER_NORM_EPS = 1e-5  # torch.nn.LayerNorm's


class Block(nn.Module):
    """Pre-norm transformer block; with `last_only` the queries (and output) are the newest frame alone."""

    d_model: int
    n_heads: int
    mlp_dim: int
    last_only: bool

    @nn.compact
    def __call__(self, x: jnp.ndarray, valid: jnp.ndarray) -> jnp.ndarray:
        h = nn.LayerNorm(epsilon=LAYER_NORM_EPS)(x)
        q = h[:, -1:] if self.last_only else h
        x = x[:, -1:] if self.last_only else x
        mask = nn.make_attention_mask(jnp.ones(q.shape[:2], dtype=bool), valid)
        x = x + nn.MultiHeadDotProductAttention(num_heads=self.n_heads, qkv_features=self.d_model,
                                                out_features=self.d_model)(q, h, h, mask=mask)
        y = nn.Dense(self.mlp_dim)(nn.LayerNorm(epsilon=LAYER_NORM_EPS)(x))
        return x + nn.Dense(self.d_model)(nn.gelu(y, approximate=False))


class HistoryTransformer(nn.Module):
    """(B, n, d_frame) window [state, previous action, valid] → (B, d_model) features of the newest frame; with
    `skip_newest_frame`, followed by the newest frame without its valid flag."""

    n_heads: int = 2
    head_dim: int = 32
    mlp_dim: int = 128
    n_layers: int = 1
    skip_newest_frame: bool = False

    @nn.compact
    def __call__(self, observations: jnp.ndarray) -> jnp.ndarray:
        frames, valid = observations[..., :-1], observations[..., -1] >= 0.5
        valid = valid.at[:, -1].set(True)  # the newest frame is always real; keeps attention defined
        d_model = self.n_heads * self.head_dim
        pos = self.param("pos", nn.initializers.normal(stddev=0.02), (1, observations.shape[1], d_model))
        x = nn.Dense(d_model)(frames) + pos
        for k in range(self.n_layers):
            x = Block(d_model, self.n_heads, self.mlp_dim, last_only=k == self.n_layers - 1)(x, valid)
        features = nn.LayerNorm(epsilon=LAYER_NORM_EPS)(x[:, -1])
        return jnp.concatenate([features, frames[:, -1]], axis=-1) if self.skip_newest_frame else features


class HistoryActor(nn.Module):
    """Transformer features → SBX's squashed-Gaussian MLP actor."""

    net_arch: Sequence[int]
    action_dim: int
    n_heads: int = 2
    head_dim: int = 32
    mlp_dim: int = 128
    n_layers: int = 1
    skip_newest_frame: bool = False
    activation_fn: Callable[[jnp.ndarray], jnp.ndarray] = nn.relu

    @nn.compact
    def __call__(self, observations: jnp.ndarray):
        features = HistoryTransformer(self.n_heads, self.head_dim, self.mlp_dim, self.n_layers,
                                      self.skip_newest_frame)(observations)
        return SquashedGaussianActor(net_arch=self.net_arch, action_dim=self.action_dim,
                                     activation_fn=self.activation_fn)(features)


class HistoryCritic(nn.Module):
    """Transformer features (one transformer for the critics) → SBX's vmapped twin Q-networks."""

    net_arch: Sequence[int]
    n_critics: int = 2
    dropout_rate: float | None = None
    use_layer_norm: bool = False
    n_heads: int = 2
    head_dim: int = 32
    mlp_dim: int = 128
    n_layers: int = 1
    skip_newest_frame: bool = False
    activation_fn: Callable[[jnp.ndarray], jnp.ndarray] = nn.relu

    @nn.compact
    def __call__(self, observations: jnp.ndarray, actions: jnp.ndarray) -> jnp.ndarray:
        features = HistoryTransformer(self.n_heads, self.head_dim, self.mlp_dim, self.n_layers,
                                      self.skip_newest_frame)(observations)
        return VectorCritic(net_arch=self.net_arch, n_critics=self.n_critics, dropout_rate=self.dropout_rate,
                            use_layer_norm=self.use_layer_norm, activation_fn=self.activation_fn)(features, actions)


class DrlndtPolicy(SACPolicy):
    """SAC policy whose actor and critic read the history window through their own HistoryTransformer."""

    def __init__(self, *args: Any, transformer: Mapping[str, int] | None = None, **kwargs: Any):
        t = dict(transformer or {})
        super().__init__(*args, actor_class=partial(HistoryActor, **t), vector_critic_class=partial(HistoryCritic, **t),
                         **kwargs)


def policy_kwargs(config: TransformerConfig, net_arch: list[int]) -> dict[str, Any]:
    """sbx SAC policy_kwargs for DRLNDT (with `DrlndtPolicy` as the policy class)."""
    if config.dropout:
        raise ValueError("the sbx DRLNDT has no dropout: use dropout 0 or the sb3 backend")
    return {"net_arch": list(net_arch), "transformer": {"n_heads": config.n_heads, "head_dim": config.head_dim,
                                                        "mlp_dim": config.mlp_dim, "n_layers": config.n_layers,
                                                        "skip_newest_frame": config.skip_newest_frame}}
