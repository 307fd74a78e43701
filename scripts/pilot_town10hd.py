"""Pilot toward a `cpu-town10hd` preset: the cpu-town preset moved onto the embedded Town10HD, with its whole draw at
0.5 m, a step limit the modular driver needs there, a curriculum sized by Town10HD's route lengths and a longer
training: one run of the `cpu-town10hd` preset (prefnav.rl.presets), trained and resumed by rerunning.

Resumable: rerun the same command; a run folder that holds this run continues from its last checkpoint (only
--steps may differ on a resume), a finished one is reported and left alone unless --steps is larger (it then trains
on from its last checkpoint to the new budget).

    nice -n 19 .venv/bin/python scripts/pilot_town10hd.py --weights runs/pilot-town10hd-study/study/weights.json \
        --out runs/pilot-town10hd-sac-s11 --algo sac --seed 11 --steps 400000

Route lengths of Town10HD's draw (the modular route, the 16,794 ordered spawn pairs >= 40 m apart; measured with
`rl.wrappers.route_lengths`): p5 139 m, p10 200, p25 315, p50 437, p75 565, p90 689, p95 766, p99 914, max 1,207;
202 pairs <= 70 m, 626 <= 120 m, 1,678 <= 200 m, 3,786 <= 300 m, 8,829 <= 450 m, 13,494 <= 600 m (cpu-town's
town: p10 / p50 / p90 = 93 / 190 / 283 m). So the stages start where Town10HD has a few hundred pairs and move
through its quartiles.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

from prefnav.commands.common import int_tuple
from prefnav.rl.presets import get_preset


def pilot_config(algo: str = "sac", seed: int = 11, steps: int | None = None, ranges: int | None = None,
                 transformer: tuple[int, int, int] | None = None, select: tuple[int, int] | None = None,
                 skip_newest_frame: bool = False, route_ahead_m: tuple[float, ...] | None = None):
    """One run of the cpu-town10hd preset (rl.presets) with its town: the TrainConfig the pilot trains (`ranges`:
    that many range beams in the state instead of the preset's; `transformer`: DRLNDT's (n_heads, head_dim,
    mlp_dim) instead of the preset's; `select`: (keep_candidates, select_episodes), the model chosen on validation
    episodes, rl.select; `skip_newest_frame`: DRLNDT's SAC networks also read the newest frame; `route_ahead_m`:
    route guidance at these distances in the state, rl.route_guidance)."""
    preset = get_preset("cpu-town10hd")
    agent = replace(preset.train.agent, algo=algo, seed=seed, steps=preset.train.agent.steps if steps is None
                    else steps)
    if transformer is not None:
        heads, head_dim, mlp = transformer
        agent = replace(agent, transformer=replace(agent.transformer, n_heads=heads, head_dim=head_dim, mlp_dim=mlp))
    if skip_newest_frame:
        agent = replace(agent, transformer=replace(agent.transformer, skip_newest_frame=True))
    env = replace(preset.train.env, town=dict(preset.town))
    ev = preset.train.eval if select is None else replace(preset.train.eval, keep_candidates=select[0],
                                                          select_episodes=select[1])
    if ranges is not None:
        env = replace(env, ranges=ranges)
    if route_ahead_m is not None:
        env = replace(env, route_ahead_m=route_ahead_m)
    return replace(preset.train, agent=agent, env=env, eval=ev)


def _distances(text: str) -> tuple[float, ...]:
    from prefnav.rl.route_guidance import check_ahead_m

    try:
        return check_ahead_m(float(x) for x in text.split(","))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--weights", required=True, help="a weights.json (prefnav learn) or a preset name (hand, ...)")
    p.add_argument("--out", required=True, help="run folder (rerun to resume)")
    p.add_argument("--algo", default="sac", choices=("sac", "drlndt"))
    p.add_argument("--seed", type=int, default=11)
    p.add_argument("--steps", type=int, default=None, help="default: the preset's")
    p.add_argument("--ranges", type=int, default=None, help="range beams in the state (default: the preset's)")
    p.add_argument("--transformer", type=int_tuple("HEADS,HEAD_DIM,MLP_DIM", 1),
                   help="DRLNDT's HEADS,HEAD_DIM,MLP_DIM (default: the preset's, 2,16,64)")
    p.add_argument("--skip-newest-frame", action="store_true",
                   help="DRLNDT: the newest frame beside the transformer's features, into the SAC networks")
    p.add_argument("--select", type=int_tuple("KEEP,EPISODES", 0),
                   help="KEEP,EPISODES: keep the KEEP best periodic snapshots and choose best_model.zip "
                   "among them and the final model on EPISODES validation episodes (default: the preset's choice)")
    p.add_argument("--route-ahead-m", type=_distances, default=None,
                   help="D1,D2,...: route guidance in the state, the route's points this many metres ahead")
    p.add_argument("--print-config", action="store_true", help="print the TrainConfig as JSON and exit")
    args = p.parse_args(argv)
    if args.ranges is not None and args.ranges < 0:
        p.error("--ranges must be >= 0")

    config = pilot_config(args.algo, args.seed, args.steps, args.ranges, args.transformer, args.select,
                          args.skip_newest_frame, args.route_ahead_m)
    if args.print_config:
        print(json.dumps(config.to_dict(), indent=1))
        return 0

    from prefnav.xla_threads import use_one_thread

    use_one_thread()
    import cv2

    cv2.setNumThreads(1)
    from prefnav.features import FEATURE_NAMES
    from prefnav.rl.train import train
    from prefnav.weights_file import load_weights

    out = Path(args.out)
    if (out / "final.json").is_file() and \
            json.loads((out / "final.json").read_text())["num_timesteps"] >= config.agent.steps:
        print(f"{out} is finished (a larger --steps continues it): {(out / 'final.json').read_text()}")
        return 0
    weights = load_weights(args.weights, feature_names=FEATURE_NAMES)
    t0, last = time.perf_counter(), [0.0]

    def progress(n: int, total: int) -> None:
        now = time.perf_counter()
        if now - last[0] >= 60:
            last[0] = now
            print(f"{time.strftime('%H:%M:%S')} {n}/{total} steps ({now - t0:.0f} s)", flush=True)

    result = train(config, weights, out, resume=(out / "config.json").is_file(), weights_source=weights.source,
                   progress=progress)
    print(json.dumps({"out": result.out, "num_timesteps": result.num_timesteps, "wall_s": result.wall_s,
                      "steps_per_s": result.steps_per_s, "episodes": result.episodes,
                      "resumed_from": result.resumed_from, "final": dict(result.final)}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
