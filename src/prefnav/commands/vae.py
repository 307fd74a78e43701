"""`prefnav vae`: gather camera frames in the town and train the convolutional VAE."""

from __future__ import annotations

import argparse

from prefnav.errors import CliError

HELP = "train the camera VAE (frames from random and goal-seeking drives); writes vae.pt, recon.png, metrics"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="run folder")
    parser.add_argument("--preset", default="cpu", choices=("smoke", "cpu", "paper"), help="VAE sizes")
    parser.add_argument("--frames", type=int, help="number of camera frames to gather")
    parser.add_argument("--latent-dim", type=int, help="latent size (default: the preset's)")
    parser.add_argument("--image-size", type=int, help="camera side in pixels (the town renders this size)")
    parser.add_argument("--epochs", type=int, help="training epochs (default: the preset's)")
    parser.add_argument("--batch-size", type=int, help="batch size (default: the preset's)")
    parser.add_argument("--lr", type=float, help="learning rate (default: the preset's)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the data and the model")
    parser.add_argument("--force", action="store_true", help="overwrite an existing vae.pt")


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace
    from pathlib import Path

    from rich.progress import Progress

    from prefnav.rl.presets import get_preset  # torch, SB3: off prefnav --help
    from prefnav.rl.vae_run import vae_run  # torch: off prefnav --help

    preset = get_preset(args.preset)
    overrides = {"n_frames": args.frames, "latent_dim": args.latent_dim, "image_size": args.image_size,
                 "epochs": args.epochs, "batch_size": args.batch_size, "lr": args.lr}
    try:
        config = replace(preset.vae, **{k: v for k, v in overrides.items() if v is not None})
    except ValueError as exc:
        raise CliError(str(exc)) from exc
    out = Path(args.out)
    if (out / "vae.pt").exists() and not args.force:
        raise CliError(f"{out / 'vae.pt'} exists; pass --force to overwrite")
    town = {**preset.town, "camera_hw": (config.image_size, config.image_size)}
    with Progress() as bar:
        collect = bar.add_task("gathering frames", total=config.n_frames)
        fit = bar.add_task("training", total=None)
        metrics = vae_run(config, out, args.seed, town=town,
                          collect_progress=lambda n: bar.update(collect, completed=n),
                          train_progress=lambda k, total, loss: bar.update(
                              fit, completed=k, total=total, description=f"training (loss {loss:.1f})"))
    print(f"validation loss {metrics['val_loss']:.3f} per frame ({metrics['n_val']} frames); "
          f"wrote {out / 'vae.pt'} and {out / 'recon.png'}")
    return 0
