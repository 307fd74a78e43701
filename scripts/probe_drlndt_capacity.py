"""Can DRLNDT's network, at a preset's transformer size, represent a policy that drives Town10HD? A diagnostic.

A trained SAC run (the teacher) drives seeded episodes with its stochastic actions (for varied states); every
step is labelled with its deterministic action. Imitators are fitted to those labels by mean squared error:
SAC's own shape (an MLP on the newest frame's state) and DRLNDT's (the history transformer over the window, then
the same MLP) at several transformer sizes. Each imitator is scored on held-out episodes (MSE) and then drives
fresh episodes itself (success, collision), as does the teacher. If the preset's transformer drives as well as
the MLP, its size does not limit DRLNDT, and its gap to SAC lies in the learning; if it drives worse, it does.

    python scripts/probe_drlndt_capacity.py --teacher runs/exp-town10hd-beams/runs/sac_aprl/seed_0 \
        --out runs/probe-drlndt-capacity
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

SIZES = {"mlp": None, "t2x16": (2, 16, 64), "t2x32": (2, 32, 128), "t2x64": (2, 64, 256)}  # (heads, head_dim, mlp)
# NAME+skip: the transformer's features and the newest frame's state, side by side, into the MLP


def collect(teacher, spec, history_len: int, episodes: int, seed: int):
    """(windows, actions, episode index) of the teacher's stochastic drives, labelled with its deterministic
    actions; the teacher reads the newest frame's state."""
    from prefnav.rl.envs import make_env

    env = make_env(replace(spec, history_len=history_len), monitor=False)
    d_state = env.observation_space.shape[1] - env.action_space.shape[0] - 1
    windows, labels, episode = [], [], []
    try:
        for k in range(episodes):
            obs, _ = env.reset(seed=seed + k)
            done = False
            while not done:
                state = obs[-1, :d_state]
                label, _ = teacher.predict(state, deterministic=True)
                act, _ = teacher.predict(state, deterministic=False)
                windows.append(obs)
                labels.append(label)
                episode.append(k)
                obs, _, terminated, truncated, _ = env.step(act)
                done = terminated or truncated
    finally:
        env.close()
    return np.asarray(windows, np.float32), np.asarray(labels, np.float32), np.asarray(episode), d_state


def imitator(size, d_state: int, net_arch=(256, 256), skip: bool = False):
    import flax.linen as nn
    import jax.numpy as jnp

    from prefnav.rl.drlndt_jax import HistoryTransformer

    class Imitator(nn.Module):
        @nn.compact
        def __call__(self, window):
            if size is None:
                x = window[:, -1, :d_state]
            else:
                heads, head_dim, mlp = size
                x = HistoryTransformer(heads, head_dim, mlp)(window)
                if skip:
                    x = jnp.concatenate([x, window[:, -1, :d_state]], axis=-1)
            for width in net_arch:
                x = nn.relu(nn.Dense(width)(x))
            return jnp.tanh(nn.Dense(2)(x))

    return Imitator()


def fit(model, windows, labels, train_idx, test_idx, seed: int, epochs: int, batch: int = 256, lr: float = 3e-4):
    """Adam on the MSE; returns (params, train MSE, held-out MSE)."""
    import jax
    import jax.numpy as jnp
    import optax

    key = jax.random.PRNGKey(seed)
    params = model.init(key, jnp.asarray(windows[:2]))
    opt = optax.adam(lr)
    state = opt.init(params)

    def loss_fn(p, x, y):
        return jnp.mean((model.apply(p, x) - y) ** 2)

    @jax.jit
    def step(p, s, x, y):
        loss, grads = jax.value_and_grad(loss_fn)(p, x, y)
        updates, s = opt.update(grads, s, p)
        return optax.apply_updates(p, updates), s, loss

    mse = jax.jit(loss_fn)
    rng = np.random.default_rng(seed)
    for _ in range(epochs):
        order = rng.permutation(train_idx)
        for i in range(0, len(order) - batch + 1, batch):
            b = order[i:i + batch]
            params, state, _ = step(params, state, windows[b], labels[b])

    def full(idx):  # the mean over all of idx, in chunks
        chunks = [idx[i:i + 4096] for i in range(0, len(idx), 4096)]
        return float(sum(float(mse(params, windows[c], labels[c])) * len(c) for c in chunks) / len(idx))

    return params, full(train_idx), full(test_idx)


def drive(act, spec, history_len: int, episodes: int, seed: int) -> dict:
    """Success and collision rates of `act(window) -> action` on episodes seed + k."""
    from prefnav.rl.envs import make_env

    env = make_env(replace(spec, history_len=history_len), monitor=False)
    outcomes = []
    try:
        for k in range(episodes):
            obs, _ = env.reset(seed=seed + k)
            done, info = False, {}
            while not done:
                obs, _, terminated, truncated, info = env.step(act(obs))
                done = terminated or truncated
            outcomes.append(info.get("outcome"))
    finally:
        env.close()
    n = len(outcomes)
    return {"success_rate": outcomes.count("success") / n, "collision_rate": outcomes.count("collision") / n}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--teacher", required=True, help="a finished SAC run folder (its best_model.zip drives)")
    p.add_argument("--out", required=True)
    p.add_argument("--history-len", type=int, default=4)
    p.add_argument("--episodes", type=int, default=200, help="teacher episodes to imitate")
    p.add_argument("--drive-episodes", type=int, default=50)
    p.add_argument("--epochs", type=int, default=30)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--sizes", default=",".join(SIZES), help="comma-separated: mlp, t2x16, t2x32, t2x64, each "
                   "transformer also as NAME+skip")
    args = p.parse_args()

    import jax

    from prefnav.rl.run_folder import read_run
    from prefnav.xla_threads import use_one_thread

    use_one_thread()
    run = read_run(Path(args.teacher))
    teacher = run.load_model(Path(args.teacher) / "best_model.zip")
    spec = run.spec
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.process_time()
    windows, labels, episode, d_state = collect(teacher, spec, args.history_len, args.episodes, 30_000 + args.seed)
    held_out = episode % 5 == 0
    train_idx, test_idx = np.flatnonzero(~held_out), np.flatnonzero(held_out)
    rows = [{"imitator": "teacher", **drive(lambda w: teacher.predict(w[-1, :d_state], deterministic=True)[0],
                                             spec, args.history_len, args.drive_episodes, 20_000)}]
    print(f"{len(labels)} labelled steps from {args.episodes} episodes; teacher: {rows[0]}", flush=True)
    for name in args.sizes.split(","):
        size = SIZES[name.removesuffix("+skip")]
        model = imitator(size, d_state, skip=name.endswith("+skip") and size is not None)
        params, train_mse, test_mse = fit(model, windows, labels, train_idx, test_idx, args.seed, args.epochs)
        apply = jax.jit(model.apply)
        row = {"imitator": name, "size": size, "train_mse": train_mse, "held_out_mse": test_mse,
               **drive(lambda w, a=apply, q=params: np.asarray(a(q, w[None]))[0], spec, args.history_len,
                       args.drive_episodes, 20_000)}
        rows.append(row)
        print(json.dumps(row), flush=True)
    record = {"teacher": args.teacher, "history_len": args.history_len, "episodes": args.episodes,
              "steps": int(len(labels)), "epochs": args.epochs, "seed": args.seed, "cpu_s": time.process_time() - t0,
              "rows": rows}
    (out / "capacity.json").write_text(json.dumps(record, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
