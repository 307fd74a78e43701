from dataclasses import replace

import numpy as np
import pytest
import torch
from gymnasium import spaces

from prefnav.rl.drlndt import Block, HistoryTransformer, TransformerConfig


def test_last_only_block_equals_full_block_at_the_newest_frame():
    torch.manual_seed(0)
    full = Block(16, 2, 32, 0.0, last_only=False)
    last = Block(16, 2, 32, 0.0, last_only=True)
    last.load_state_dict(full.state_dict())
    x = torch.randn(5, 7, 16)
    pad = torch.zeros(5, 7, dtype=torch.bool)
    pad[:, :3] = True
    torch.testing.assert_close(last(x, pad)[:, 0], full(x, pad)[:, -1])


def test_padding_frames_do_not_change_features():
    torch.manual_seed(0)
    space = spaces.Box(-np.inf, np.inf, shape=(6, 5), dtype=np.float32)
    net = HistoryTransformer(space, n_heads=2, head_dim=4, mlp_dim=8, n_layers=2)
    obs = torch.randn(3, 6, 5)
    obs[..., -1] = 1.0
    obs[:, :2, -1] = 0.0  # two padding frames
    noisy = obs.clone()
    noisy[:, :2, :-1] = torch.randn(3, 2, 4) * 10
    a, b = net(obs), net(noisy)
    assert a.shape == (3, 8)
    torch.testing.assert_close(a, b)
    changed = obs.clone()
    changed[:, 3, 0] += 5.0  # a real frame matters
    assert not torch.allclose(net(changed), a)


def test_config_validation():
    assert TransformerConfig(n_heads=6, head_dim=64).d_model == 384
    with pytest.raises(ValueError, match="history_len"):
        TransformerConfig(history_len=0)


@pytest.mark.parametrize("backend", ["sb3", "sbx"])
def test_the_newest_frame_beside_the_features_reaches_actor_and_critic(tiny_config, backend):
    import jax

    from prefnav.features import PAPER_LEARNED_WEIGHTS
    from prefnav.rl.envs import make_vec_env
    from prefnav.rl.models import build_model
    from prefnav.rl.train_config import with_overrides

    inputs = {}
    for skip in (False, True):
        config = with_overrides(tiny_config, agent={"algo": "drlndt", "backend": backend, "transformer": replace(
            tiny_config.agent.transformer, skip_newest_frame=skip)})
        env = make_vec_env(config.env_spec(PAPER_LEARNED_WEIGHTS), 1)
        try:
            model = build_model(config.agent, env)
            d_frame = env.observation_space.shape[1]
            if backend == "sb3":
                inputs[skip] = (model.actor.latent_pi[0].in_features, model.critic.qf0[0].in_features - 2)
            else:
                actor = model.policy.actor_state.params["params"]["SquashedGaussianActor_0"]["Dense_0"]["kernel"]
                critic = model.policy.qf_state.params["params"]["VectorCritic_0"]
                # the twin Q-networks' first kernel (n_critics, features + action, width), first in key order
                first = [leaf.shape for leaf in jax.tree_util.tree_leaves(critic) if leaf.ndim == 3][0]
                inputs[skip] = (actor.shape[0], first[1] - 2)
        finally:
            env.close()
    d_model = tiny_config.agent.transformer.d_model
    assert inputs[False] == (d_model, d_model) and inputs[True] == (d_model + d_frame - 1,) * 2
    with pytest.raises(ValueError, match="skip_newest_frame must be true or false"):
        TransformerConfig(skip_newest_frame="yes")
