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
