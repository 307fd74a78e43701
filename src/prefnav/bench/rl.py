"""`prefnav bench rl`: policy response time at the paper's sizes, and training throughput (env steps per CPU-second
with updates) of SAC and DRLNDT on both backends, sb3 (torch) and sbx (JAX), in one process."""

from __future__ import annotations

import argparse
from typing import Any

from prefnav.commands.common import int_tuple
from prefnav.features import PAPER_LEARNED_WEIGHTS
from prefnav.fsio import atomic_write_json
from prefnav.rl import drlndt
from prefnav.rl.drlndt import TransformerConfig
from prefnav.rl.envs import make_vec_env
from prefnav.rl.evaluate import response_time
from prefnav.rl.experiment import POLICIES
from prefnav.rl.models import build_model, goal_layout
from prefnav.rl.presets import PRESETS, get_preset
from prefnav.rl.train_config import BACKENDS
from prefnav.rl.vae import ConvVAE, FrozenEncoder, save_vae
from prefnav.sim.env import EGO_NAMES
from prefnav.xla_threads import use_one_thread

HELP = ("RL: response_time of SAC and DRLNDT (paper: n=50, 6 heads x 64, MLP 512) and training throughput on the sb3 "
        "and sbx backends")

SIZES = {
    # name: (latent_dim, history_len, n_heads, head_dim, mlp_dim, net_arch)
    "paper": (256, 50, 6, 64, 512, (256, 256)),
    "smoke": (8, 4, 2, 8, 16, (16, 16)),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--preset", default="paper", choices=("paper", "smoke"),
                        help="network sizes for response time; smoke also shortens the throughput runs")
    parser.add_argument("--throughput-preset", default=None,
                        choices=sorted(PRESETS),
                        help="training sizes and env for throughput (default: cpu, or smoke with --preset smoke)")
    parser.add_argument("--transformer", type=int_tuple("HEADS,HEAD_DIM,MLP_DIM", 1),
                        metavar="HEADS,HEAD_DIM,MLP_DIM",
                        help="also time DRLNDT with this transformer instead of the preset's, and the ratio")
    parser.add_argument("--steps", type=int, help="env steps per timed throughput run (default 500; smoke 60)")
    parser.add_argument("--repeats", type=int, help="timed runs per algorithm and backend, median reported "
                                                    "(default 5; smoke 1)")
    parser.add_argument("--decisions", type=int, default=300, help="timed model.predict calls")
    parser.add_argument("--out", help="write the results here as JSON")


def _spaces_env(obs_shape: tuple[int, ...]):
    import gymnasium as gym
    import numpy as np

    class Spaces(gym.Env):
        observation_space = gym.spaces.Box(-np.inf, np.inf, shape=obs_shape, dtype=np.float32)
        action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            return np.zeros(obs_shape, dtype=np.float32), {}

        def step(self, action):
            return np.zeros(obs_shape, dtype=np.float32), 0.0, False, False, {}

    return Spaces()


def response_times(size: str, decisions: int) -> dict[str, float]:
    import numpy as np
    from stable_baselines3 import SAC

    latent, n, heads, head_dim, mlp, arch = SIZES[size]
    d_state = latent + len(EGO_NAMES)
    rng = np.random.default_rng(0)
    out = {}
    sac = SAC("MlpPolicy", _spaces_env((d_state,)), policy_kwargs={"net_arch": list(arch)}, buffer_size=1,
              device="cpu", seed=0)
    out["sac_response_time_s"] = response_time(sac, rng.standard_normal(d_state).astype(np.float32), decisions)
    cfg = TransformerConfig(history_len=n, n_heads=heads, head_dim=head_dim, mlp_dim=mlp)
    env = _spaces_env((n, d_state + 3))
    model = SAC("MlpPolicy", env, policy_kwargs=drlndt.policy_kwargs(cfg, list(arch)), buffer_size=1,
                device="cpu", seed=0)
    window = rng.standard_normal((n, d_state + 3)).astype(np.float32)
    window[:, -1] = 1.0
    out["drlndt_response_time_s"] = response_time(model, window, decisions)
    return out


def encode_time(image_size: int, latent_dim: int, n: int = 50) -> float:
    """Median seconds to encode one camera frame with the frozen VAE encoder (one thread)."""
    import time

    import numpy as np

    enc = FrozenEncoder(ConvVAE(image_size, latent_dim))
    frame = np.zeros((image_size, image_size, 3), dtype=np.uint8)
    enc(frame)
    times = []
    for _ in range(n):
        t = time.perf_counter()
        enc(frame)
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def throughput(preset_name: str, steps: int, repeats: int, folder,
               transformer: tuple[int, int, int] | None = None) -> dict[str, Any]:
    """Env steps per CPU-second with updates for SAC and DRLNDT on both backends, at a preset's sizes and state
    (`transformer`: also DRLNDT with that (n_heads, head_dim, mlp_dim), as `drlndt_wide`).

    One model per (network, backend), all in this process: each first learns past learning_starts (100 steps of
    random actions, then updates: the JIT compiles there), then they take turns, `repeats` times, learning
    `steps` more steps (time.process_time, so another job on the machine does not count). The median run is
    reported, with the ratio sbx / sb3 per network and, with `transformer`, drlndt_wide / drlndt per backend."""
    import time
    from dataclasses import replace
    from pathlib import Path

    import numpy as np

    preset = get_preset(preset_name)
    vae_path = None
    if preset.vae is not None:
        vae_path = Path(folder) / "vae.pt"
        save_vae(vae_path, ConvVAE(preset.vae.image_size, preset.vae.latent_dim), preset.vae)
    networks = [("sac", POLICIES[2], None), ("drlndt", POLICIES[0], None)]
    if transformer is not None:
        networks.append(("drlndt_wide", POLICIES[0], transformer))
    runs: dict[tuple[str, str], tuple[Any, Any]] = {}
    try:
        for name, policy, size in networks:
            for backend in BACKENDS:
                config = preset.train_config(policy, 0, str(vae_path) if vae_path else None)
                agent = replace(config.agent, backend=backend, learning_starts=min(100, steps))
                if size is not None:
                    agent = replace(agent, transformer=replace(agent.transformer, n_heads=size[0], head_dim=size[1],
                                                               mlp_dim=size[2]))
                spec = replace(config, agent=agent).env_spec(PAPER_LEARNED_WEIGHTS)
                env = make_vec_env(spec, 1)
                model = build_model(agent, env, goal_layout=goal_layout(spec, env.observation_space)
                                    if agent.relabel else None)
                model.learn(agent.learning_starts + max(10, steps // 10))  # warm-up: buffer, first updates, JIT
                runs[name, backend] = model, env
        rates: dict[tuple[str, str], list[float]] = {key: [] for key in runs}
        for _ in range(repeats):
            for key, (model, _) in runs.items():
                t0 = time.process_time()
                model.learn(steps, reset_num_timesteps=False)
                rates[key].append(steps / (time.process_time() - t0))
    finally:
        for _, env in runs.values():
            env.close()
    out: dict[str, Any] = {}
    for (algo, backend), values in rates.items():
        out[f"{algo}_{backend}_steps_per_cpu_s"] = round(float(np.median(values)), 1)
        out[f"{algo}_{backend}_steps_per_cpu_s_runs"] = [round(v, 1) for v in values]
    for name, _, _ in networks:
        out[f"{name}_sbx_over_sb3"] = round(out[f"{name}_sbx_steps_per_cpu_s"] / out[f"{name}_sb3_steps_per_cpu_s"], 2)
    if transformer is not None:
        out["drlndt_wide_transformer"] = list(transformer)
        for backend in BACKENDS:
            out[f"drlndt_wide_over_drlndt_{backend}"] = round(out[f"drlndt_wide_{backend}_steps_per_cpu_s"]
                                                              / out[f"drlndt_{backend}_steps_per_cpu_s"], 2)
    return out


def run(args: argparse.Namespace) -> int:
    import json
    import os
    import platform
    import tempfile

    use_one_thread()  # before JAX starts its CPU backend
    import torch

    torch.set_num_threads(1)
    smoke = args.preset == "smoke"
    tp_preset = args.throughput_preset or ("smoke" if smoke else "cpu")
    steps = args.steps or (60 if smoke else 500)
    repeats = args.repeats or (1 if smoke else 5)
    latent = SIZES[args.preset][0]
    result = {"preset": args.preset, "cpu": platform.processor() or platform.machine(), "torch_threads": 1,
              "xla_flags": os.environ.get("XLA_FLAGS", ""), "pjrt_nproc": os.environ.get("PJRT_NPROC", ""),
              **response_times(args.preset, args.decisions),
              "vae_encode_s": encode_time(640 if not smoke else 32, latent, n=10 if not smoke else 3)}
    with tempfile.TemporaryDirectory() as tmp:
        result.update({"throughput_preset": tp_preset, "throughput_steps": steps, "throughput_repeats": repeats,
                       **throughput(tp_preset, steps, repeats, tmp, args.transformer)})
    print(f"response_time (median per decision, 1 thread): SAC {result['sac_response_time_s'] * 1e3:.3f} ms, "
          f"DRLNDT {result['drlndt_response_time_s'] * 1e3:.3f} ms at {args.preset} size "
          f"(targets 1 ms and 5 ms at paper size)")
    print(f"VAE encode of one {'640x640' if not smoke else '32x32'} frame: {result['vae_encode_s'] * 1e3:.2f} ms")
    print(f"training throughput, env steps per CPU-second with updates ({tp_preset} preset, median of {repeats} x "
          f"{steps} steps, one thread):")
    rows = [("sac", "SAC"), ("drlndt", "DRLNDT")]
    if args.transformer is not None:
        rows.append(("drlndt_wide", "DRLNDT " + "x".join(map(str, args.transformer))))
    for algo, label in rows:
        print(f"  {label:6s}  sb3 {result[f'{algo}_sb3_steps_per_cpu_s']:7.1f}  sbx "
              f"{result[f'{algo}_sbx_steps_per_cpu_s']:7.1f}  sbx/sb3 {result[f'{algo}_sbx_over_sb3']:.2f}x")
    if args.transformer is not None:
        print("  the wider DRLNDT against the preset's: " + ", ".join(
            f"{b} {result[f'drlndt_wide_over_drlndt_{b}']:.2f}x" for b in BACKENDS))
    if args.out:
        atomic_write_json(args.out, result)
    print(json.dumps(result, sort_keys=True))
    return 0
