"""The Flax history transformer (sbx backend) computes what the torch one does, given the same weights."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import torch
from gymnasium import spaces

from prefnav.rl import drlndt_jax
from prefnav.rl.drlndt import HistoryTransformer, TransformerConfig


def _np(t: torch.Tensor) -> np.ndarray:
    return t.detach().numpy().astype(np.float32)


def flax_params(net: HistoryTransformer, n_heads: int, head_dim: int) -> dict:
    """The torch transformer's weights in the Flax module's parameter tree."""
    d = n_heads * head_dim

    def dense(layer):
        return {"kernel": _np(layer.weight).T, "bias": _np(layer.bias)}

    def norm(layer):
        return {"scale": _np(layer.weight), "bias": _np(layer.bias)}

    params = {"Dense_0": dense(net.embed), "pos": _np(net.pos), "LayerNorm_0": norm(net.norm)}
    for k, block in enumerate(net.blocks):
        w, b = _np(block.attn.in_proj_weight), _np(block.attn.in_proj_bias)
        attn = {name: {"kernel": w[i * d:(i + 1) * d].T.reshape(d, n_heads, head_dim),
                       "bias": b[i * d:(i + 1) * d].reshape(n_heads, head_dim)}
                for i, name in enumerate(("query", "key", "value"))}
        attn["out"] = {"kernel": _np(block.attn.out_proj.weight).T.reshape(n_heads, head_dim, d),
                       "bias": _np(block.attn.out_proj.bias)}
        params[f"Block_{k}"] = {"LayerNorm_0": norm(block.norm1), "MultiHeadDotProductAttention_0": attn,
                                "LayerNorm_1": norm(block.norm2), "Dense_0": dense(block.mlp[0]),
                                "Dense_1": dense(block.mlp[2])}
    return {"params": params}


@pytest.mark.parametrize("n_layers,skip", [(1, False), (2, False), (1, True)])
def test_flax_transformer_equals_the_torch_one(n_layers, skip):
    torch.manual_seed(0)
    n, d_frame, heads, head_dim, mlp = 6, 5, 2, 4, 8
    net = HistoryTransformer(spaces.Box(-np.inf, np.inf, shape=(n, d_frame), dtype=np.float32), n_heads=heads,
                             head_dim=head_dim, mlp_dim=mlp, n_layers=n_layers, skip_newest_frame=skip).eval()
    obs = torch.randn(3, n, d_frame)
    obs[..., -1] = 1.0
    obs[:, :2, -1] = 0.0  # two padding frames
    obs[1, :5, -1] = 0.0  # only the newest frame is real
    flax_net = drlndt_jax.HistoryTransformer(heads, head_dim, mlp, n_layers, skip)
    got = jax.jit(flax_net.apply)(flax_params(net, heads, head_dim), jnp.asarray(obs.numpy()))
    np.testing.assert_allclose(np.asarray(got), _np(net(obs)), rtol=1e-5, atol=1e-5)
    d_model = heads * head_dim
    assert net.features_dim == got.shape[1] == d_model + (d_frame - 1 if skip else 0)
    if skip:  # the newest frame, without its valid flag, after the features
        np.testing.assert_array_equal(np.asarray(got)[:, d_model:], obs[:, -1, :-1].numpy())


def test_actor_and_critic_read_the_window_and_dropout_is_refused():
    window, actions, key = jnp.ones((4, 3, 6)), jnp.zeros((4, 2)), jax.random.PRNGKey(0)
    actor = drlndt_jax.HistoryActor(net_arch=(8,), action_dim=2, n_heads=2, head_dim=4, mlp_dim=8)
    mode = jax.eval_shape(lambda: actor.apply(actor.init(key, window), window).mode())  # shapes only: no compile
    assert mode.shape == (4, 2)
    critic = drlndt_jax.HistoryCritic(net_arch=(8,), n_heads=2, head_dim=4, mlp_dim=8)
    params = jax.eval_shape(critic.init, key, window, actions)
    assert jax.eval_shape(critic.apply, params, window, actions).shape == (2, 4, 1)  # twin Q-networks
    assert {"HistoryTransformer_0", "VectorCritic_0"} <= set(params["params"])  # one transformer for both
    with pytest.raises(ValueError, match="no dropout"):
        drlndt_jax.policy_kwargs(TransformerConfig(dropout=0.1), [8])
