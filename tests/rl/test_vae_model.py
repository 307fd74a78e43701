import numpy as np
import pytest
import torch

from prefnav.rl.envs import make_town
from prefnav.rl.vae import ConvVAE, FrozenEncoder, VaeConfig, evaluate_vae, load_vae, to_tensor, train_vae
from prefnav.rl.vae_run import collect_frames, vae_run
from prefnav.sim.env import EGO_NAMES


def test_shapes_for_small_and_paper_sizes():
    for size, side in ((32, 2), (64, 4)):
        m = ConvVAE(size, 8)
        recon, mu, _ = m(torch.zeros(2, 3, size, size))
        assert recon.shape == (2, 3, size, size) and mu.shape == (2, 8) and m.side == side
    assert ConvVAE(640, 256).side == 5
    with pytest.raises(ValueError, match="divisible"):
        VaeConfig(image_size=100)
    with pytest.raises(ValueError, match="2 batches"):
        VaeConfig(n_frames=10, batch_size=16)


def test_training_lowers_validation_loss_and_roundtrips(tmp_path, small_town):
    frames = collect_frames(lambda: make_town({**small_town, "camera": True}), EGO_NAMES, 160, seed=0)
    assert frames.shape == (160, 32, 32, 3) and frames.dtype == np.uint8
    assert len({f.tobytes() for f in frames}) > 100  # the drivers move: frames differ
    config = VaeConfig(image_size=32, latent_dim=8, n_frames=160, batch_size=16, epochs=3, lr=2e-3)
    untrained = evaluate_vae(ConvVAE(32, 8), to_tensor(frames[:32]), 1.0, seed=0)
    model, metrics = train_vae(frames, config, seed=0)
    assert metrics["val_loss"] < 0.8 * untrained
    path = tmp_path / "vae.pt"
    from prefnav.rl.vae import save_vae

    save_vae(path, model, config)
    loaded, cfg = load_vae(path)
    assert cfg == config
    enc = FrozenEncoder(loaded)
    np.testing.assert_allclose(enc(frames[0]), model.encode(to_tensor(frames[:1]))[0][0].detach().numpy(),
                               rtol=1e-5, atol=1e-6)


def test_vae_run_writes_the_run_folder(tmp_path, small_town):
    config = VaeConfig(image_size=32, latent_dim=4, n_frames=48, batch_size=16, epochs=1)
    metrics = vae_run(config, tmp_path, seed=0, town=small_town)
    assert np.isfinite(metrics["val_loss"])
    for name in ("vae.pt", "recon.png", "metrics.json", "config.json"):
        assert (tmp_path / name).is_file()
    with pytest.raises(ValueError, match="camera"):
        vae_run(VaeConfig(image_size=64, n_frames=48, batch_size=16), tmp_path / "x", seed=0, town=small_town)


def test_the_model_module_builds_no_env():
    """rl/vae.py is the model alone: importing it loads neither the env stack nor a simulator (no import circle)."""
    import subprocess
    import sys

    code = ("import sys, prefnav.rl.vae; bad = [m for m in ('prefnav.rl.envs', 'prefnav.rl.vae_run', "
            "'prefnav.sim.env') if m in sys.modules]; print(bad); sys.exit(1 if bad else 0)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr


def test_two_trainings_in_one_process_with_one_seed_give_one_vae():
    """The initial weights come from the seed, not from torch's global generator (which the first run moved)."""
    import numpy as np
    import torch

    from prefnav.rl.vae import VaeConfig, train_vae

    frames = np.random.default_rng(0).integers(0, 255, (24, 32, 32, 3), dtype=np.uint8)
    config = VaeConfig(image_size=32, latent_dim=4, n_frames=24, batch_size=8, epochs=1)
    a, _ = train_vae(frames, config, seed=3)
    torch.rand(5)  # whatever else the process draws in between
    b, _ = train_vae(frames, config, seed=3)
    assert all(torch.equal(p, q) for p, q in zip(a.state_dict().values(), b.state_dict().values(), strict=True))
