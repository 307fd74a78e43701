"""Convolutional VAE on camera frames: the model, training on frames, saving, and the frozen encoder mean as state.

Gathering the frames in a simulator and the run folder are rl/vae_run.py's."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from prefnav.fsio import atomic_write_bytes


@dataclass(frozen=True)
class VaeConfig:
    """VAE sizes and training settings (paper, Table 1: 640×640 input, latent 256, 65,536 frames, batch 16)."""

    image_size: int = 64
    latent_dim: int = 32
    n_frames: int = 4096
    batch_size: int = 64
    lr: float = 1e-3
    epochs: int = 4
    beta: float = 1.0
    val_fraction: float = 0.1
    max_channels: int = 256

    def __post_init__(self) -> None:
        n_down = n_downsamplings(self.image_size)
        if self.image_size % (2 ** n_down):
            raise ValueError(f"image_size {self.image_size} must be divisible by 2**{n_down}")
        for name in ("latent_dim", "n_frames", "batch_size", "epochs", "max_channels"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not 0 < self.val_fraction < 1:
            raise ValueError(f"val_fraction must be in (0, 1), got {self.val_fraction}")
        if not self.lr > 0 or not self.beta >= 0:
            raise ValueError("need lr > 0 and beta >= 0")
        if self.n_frames < 2 * self.batch_size:
            raise ValueError(f"n_frames ({self.n_frames}) must be at least 2 batches ({self.batch_size})")


def n_downsamplings(image_size: int) -> int:
    """Stride-2 convolutions until the feature map is at most 8 pixels wide (at least 4 of them)."""
    if image_size < 16:
        raise ValueError(f"image_size must be >= 16, got {image_size}")
    return max(4, math.ceil(math.log2(image_size / 8)))


class ConvVAE(nn.Module):
    """Encoder: stride-2 4×4 convolutions → (μ, log σ²); decoder mirrors it with transposed convolutions."""

    def __init__(self, image_size: int = 64, latent_dim: int = 32, max_channels: int = 256):
        super().__init__()
        self.image_size, self.latent_dim = image_size, latent_dim
        n = n_downsamplings(image_size)
        chans = [3] + [min(32 * 2**k, max_channels) for k in range(n)]
        self.side = image_size // 2**n
        enc: list[nn.Module] = []
        for c_in, c_out in zip(chans[:-1], chans[1:], strict=True):
            enc += [nn.Conv2d(c_in, c_out, 4, stride=2, padding=1), nn.ReLU()]
        self.encoder = nn.Sequential(*enc, nn.Flatten())
        flat = chans[-1] * self.side * self.side
        self.mu = nn.Linear(flat, latent_dim)
        self.logvar = nn.Linear(flat, latent_dim)
        self.expand = nn.Linear(latent_dim, flat)
        dec: list[nn.Module] = []
        rev = chans[::-1]
        for k, (c_in, c_out) in enumerate(zip(rev[:-1], rev[1:], strict=True)):
            dec.append(nn.ConvTranspose2d(c_in, c_out, 4, stride=2, padding=1))
            if k < len(rev) - 2:
                dec.append(nn.ReLU())
        self.decoder = nn.Sequential(*dec)
        self._top = chans[-1]

    def encode(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.encoder(x)
        return self.mu(h), self.logvar(h)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        h = self.expand(z).view(-1, self._top, self.side, self.side)
        return torch.sigmoid(self.decoder(F.relu(h)))

    def forward(self, x: torch.Tensor, generator: torch.Generator | None = None):
        mu, logvar = self.encode(x)
        eps = torch.randn(mu.shape, generator=generator, dtype=mu.dtype)
        z = mu + eps * torch.exp(0.5 * logvar)
        return self.decode(z), mu, logvar


def to_tensor(frames: np.ndarray) -> torch.Tensor:
    """uint8 (N, H, W, 3) → float (N, 3, H, W) in [0, 1]."""
    return torch.from_numpy(np.ascontiguousarray(frames)).permute(0, 3, 1, 2).float().div_(255.0)


def vae_loss(recon: torch.Tensor, x: torch.Tensor, mu: torch.Tensor, logvar: torch.Tensor,
             beta: float) -> torch.Tensor:
    """Per-frame loss: summed squared error + β·KL(q(z|x) ‖ N(0, I))."""
    rec = F.mse_loss(recon, x, reduction="sum") / x.shape[0]
    kl = -0.5 * torch.sum(1 + logvar - mu.pow(2) - logvar.exp()) / x.shape[0]
    return rec + beta * kl


def train_vae(frames: np.ndarray, config: VaeConfig, seed: int,
              progress: Callable[[int, int, float], None] | None = None) -> tuple[ConvVAE, dict]:
    """Adam on a train split; returns the model (eval mode) and {"val_loss", "train_loss", "history"}."""
    gen = torch.Generator().manual_seed(seed)
    rng = np.random.default_rng(seed)
    with torch.random.fork_rng(devices=[]):  # the initial weights from the seed, the caller's torch RNG untouched
        torch.manual_seed(seed)
        model = ConvVAE(config.image_size, config.latent_dim, config.max_channels)
    order = rng.permutation(len(frames))
    n_val = max(1, int(round(config.val_fraction * len(frames))))
    val_x, train_idx = to_tensor(frames[order[:n_val]]), order[n_val:]
    opt = torch.optim.Adam(model.parameters(), lr=config.lr)
    n_batches = max(1, len(train_idx) // config.batch_size)
    total, done = config.epochs * n_batches, 0
    history = []
    train_loss = float("nan")
    for epoch in range(config.epochs):
        model.train()
        perm = rng.permutation(train_idx)
        losses = []
        for b in range(n_batches):
            x = to_tensor(frames[perm[b * config.batch_size:(b + 1) * config.batch_size]])
            recon, mu, logvar = model(x, generator=gen)
            loss = vae_loss(recon, x, mu, logvar, config.beta)
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(loss.item())
            done += 1
            if progress is not None:
                progress(done, total, loss.item())
        train_loss = float(np.mean(losses))
        val_loss = evaluate_vae(model, val_x, config.beta, seed)
        history.append({"epoch": epoch + 1, "train_loss": train_loss, "val_loss": val_loss})
    model.eval()
    return model, {"val_loss": history[-1]["val_loss"], "train_loss": train_loss, "history": history,
                   "n_train": int(len(train_idx)), "n_val": int(n_val)}


@torch.no_grad()
def evaluate_vae(model: ConvVAE, x: torch.Tensor, beta: float, seed: int, batch: int = 256) -> float:
    model.eval()
    gen = torch.Generator().manual_seed(seed)
    total = 0.0
    for k in range(0, len(x), batch):
        xb = x[k:k + batch]
        recon, mu, logvar = model(xb, generator=gen)
        total += float(vae_loss(recon, xb, mu, logvar, beta)) * len(xb)
    model.train()
    return total / len(x)


@torch.no_grad()
def reconstruction_grid(model: ConvVAE, frames: np.ndarray) -> np.ndarray:
    """Two rows (originals over reconstructions from μ) as one uint8 image."""
    x = to_tensor(frames)
    recon = model.decode(model.encode(x)[0])
    top = np.concatenate(list(frames), axis=1)
    bottom = np.concatenate(list((recon.permute(0, 2, 3, 1).numpy() * 255).round().astype(np.uint8)), axis=1)
    return np.concatenate([top, bottom], axis=0)


def save_vae(path: Path, model: ConvVAE, config: VaeConfig) -> None:
    import io

    buf = io.BytesIO()
    torch.save({"config": asdict(config), "state_dict": model.state_dict()}, buf)
    atomic_write_bytes(Path(path), buf.getvalue())


def load_vae(path: Path) -> tuple[ConvVAE, VaeConfig]:
    data = torch.load(Path(path), map_location="cpu", weights_only=True)
    config = VaeConfig(**data["config"])
    model = ConvVAE(config.image_size, config.latent_dim, config.max_channels)
    model.load_state_dict(data["state_dict"])
    model.eval()
    for p in model.parameters():
        p.requires_grad_(False)
    return model, config


class FrozenEncoder:
    """Callable uint8 (H, W, 3) camera frame → float32 latent mean μ (no gradients, eval mode)."""

    def __init__(self, model: ConvVAE):
        self.model = model.eval()
        self.latent_dim = model.latent_dim

    @torch.no_grad()
    def __call__(self, frame: np.ndarray) -> np.ndarray:
        x = to_tensor(np.asarray(frame, dtype=np.uint8)[None])
        return self.model.encode(x)[0][0].numpy()
