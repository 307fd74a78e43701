"""Modular-driver success over seeded random spawn pairs, with the failure reasons counted (a measurement script,
not a test module).

    python tests/policies/modular_success.py --env town10hd --episodes 400 --seed 0
    python tests/policies/modular_success.py --env town --episodes 400 --seed 0

Episode k resets the env with seed `seed + k` (the env draws a start/goal pair at least min_start_goal_dist_m apart)
and drives it with the modular driver; a pair without a route counts as `no_route`. Prints one JSON line."""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter

import numpy as np


def make_env(name: str):
    """The camera-less env of a name: town (prefnav/Town-v0, town seed 0) or town10hd."""
    if name == "town":
        from prefnav.sim.env import TownEnv

        return TownEnv(camera=False)
    from prefnav.sim.town10hd import Town10HDEnv

    return Town10HDEnv(camera=False)


def measure(env, episodes: int, seed: int) -> dict:
    """Outcome counts of `episodes` seeded modular episodes (no_route where the driver finds no route)."""
    from prefnav.policies import make_policy, run_episode
    from prefnav.policies.modular import route_edges

    policy = make_policy("modular", np.random.default_rng(seed))
    counts: Counter = Counter()
    failed = []
    for k in range(episodes):
        env.reset(seed=seed + k)
        pair = {"start": int(env.start_index), "goal": int(env.goal_index)}
        if route_edges(env.town, pair["start"], pair["goal"]) == []:
            counts["no_route"] += 1
            failed.append((pair["start"], pair["goal"], "no_route"))
            continue
        outcome = run_episode(env, policy, seed=seed + k, options=pair)[2]
        counts[outcome] += 1
        if outcome != "success":
            failed.append((pair["start"], pair["goal"], outcome))
    return {"episodes": episodes, "success": counts["success"] / max(episodes, 1), "counts": dict(counts),
            "failed": failed}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", choices=("town", "town10hd"), default="town10hd")
    ap.add_argument("--episodes", type=int, default=400)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    t0 = time.process_time()
    out = measure(make_env(args.env), args.episodes, args.seed)
    out = {"env": args.env, "seed": args.seed, **out, "cpu_s": round(time.process_time() - t0, 1)}
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
