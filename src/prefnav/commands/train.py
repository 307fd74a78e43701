"""`prefnav train`: SAC, DRLNDT or DQN on the w_raw·φ reward of a weights.json (or a preset, or the env's own), in
the town, on CARLA or in any Gymnasium env that names its reward terms (`--env MODULE:FACTORY`)."""

from __future__ import annotations

import argparse

from prefnav.commands.simargs import (
    add_env_arguments,
    add_sim_arguments,
    env_kwargs,
    refuse_town_flags,
    rl_env_overrides,
)
from prefnav.errors import CliError
from prefnav.features import FEATURE_NAMES
from prefnav.gymenv.factory import make_gym_env
from prefnav.gymenv.features import probe_feature_names
from prefnav.rl import TOWN_PRESET_NAMES
from prefnav.weights_file import DEFAULT, load_weights
from prefnav.xla_threads import use_one_thread

HELP = "train SAC, DRLNDT or DQN on a weights.json reward (resumable; metrics CSV, TensorBoard, best model)"

TOWN_PRESETS = TOWN_PRESET_NAMES
GYM_PRESET_NAMES = ("smoke", "default", "highway")
BACKEND_NAMES = ("sb3", "sbx")  # prefnav.rl.train_config.BACKENDS (not imported: building the parser stays light)
# town / CARLA flags and their defaults: refused with --env
TOWN_ONLY = {"vae": None, "sim": "town", "carla_host": None, "carla_port": None, "carla_town": None,
             "carla_timeout_s": None, "success_radius_m": None, "unbounded": False, "curriculum": None,
             "relabel": None}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--algo", choices=("auto", "sac", "drlndt", "dqn"), default="auto",
                        help="auto (default): SAC for continuous actions (the town), DQN for discrete ones "
                             "(highway-env); DRLNDT is SAC with a transformer over the last states (town only)")
    parser.add_argument("--weights", required=True,
                        help="a weights.json (its feature_names must be the env's reward terms), a preset (hand, "
                             "paper, navigator, cautious, hurried, highway) or default (the env's own reward)")
    parser.add_argument("--allow-incomplete", action="store_true",
                        help="train on the weights of a study that is not complete (its current estimate)")
    parser.add_argument("--steps", type=int, help="total env steps (default: the preset's)")
    parser.add_argument("--out", required=True, help="run folder")
    parser.add_argument("--seed", type=int, default=0, help="seed of the agent and the episodes")
    parser.add_argument("--preset", default=None, choices=sorted({*TOWN_PRESETS, *GYM_PRESET_NAMES}),
                        help="sizes (and town): smoke, cpu (the town's default: routes <= 70 m, 2 m), cpu-town "
                             "(the town's whole draw at 0.5 m, with a curriculum and relabelling), cpu-town10hd "
                             "(the same task on Town10HD's whole draw, 1,000 steps), paper; with --env "
                             "smoke, default (its default) or highway (highway-env's documented DQN settings)")
    parser.add_argument("--backend", choices=BACKEND_NAMES, default=None,
                        help="sb3 (Stable-Baselines3 on torch) or sbx (SBX on JAX: the same SAC / DRLNDT and "
                             "hyperparameters, about twice the env steps per CPU-second; not dqn); default sb3, "
                             "with --resume the run's own")
    parser.add_argument("--n-envs", type=int, default=1, help="parallel envs (SubprocVecEnv when > 1)")
    parser.add_argument("--reward-scale", type=float, default=None,
                        help="multiply the reward by this while training (default: the preset's)")
    parser.add_argument("--vae", help="vae.pt from `prefnav vae`; without it the state is the ego vector alone")
    parser.add_argument("--resume", action="store_true", help="continue the run in --out from its checkpoint")
    parser.add_argument("--eval-freq", type=int, help="evaluate every N steps (default: the preset's)")
    parser.add_argument("--checkpoint-freq", type=int, help="checkpoint every N steps (default: the preset's)")
    add_task_arguments(parser)
    add_sim_arguments(parser)
    add_env_arguments(parser)


def add_task_arguments(parser: argparse.ArgumentParser) -> None:
    """The task and how it is learned (town / CARLA): goal radius, the route bound, a curriculum, relabelling."""
    g = parser.add_argument_group("the navigation task (town)")
    g.add_argument("--success-radius-m", type=float, default=None,
                   help="goal radius for success in training and evaluation (default: the preset's)")
    g.add_argument("--unbounded", action="store_true",
                   help="the town's whole start/goal draw instead of the preset's route bound")
    g.add_argument("--curriculum", metavar="STAGES", default=None,
                   help="train through stages BOUND_M:RADIUS_M,... (BOUND_M 'all': the whole draw), e.g. "
                        "'70:2,120:1,all:0.5'; a stage is left at 60%% success over its last 50 episodes; "
                        "'none' turns a preset's off. Evaluation always measures the final task")
    g.add_argument("--relabel", type=float, default=None, metavar="FRACTION",
                   help="share of each replay batch shown with a goal the car reached later in its episode "
                        "(hindsight relabelling; 0 turns it off; default: the preset's)")


def task_overrides(args: argparse.Namespace, config):
    """The TrainConfig with --success-radius-m, --unbounded, --curriculum and --relabel applied (CliError)."""
    from dataclasses import replace

    from prefnav.rl.curriculum import CurriculumConfig, parse_stages  # cv2 (wrappers: the modular driver): off --help

    env, agent = config.env, config.agent
    if args.success_radius_m is not None:
        if not args.success_radius_m > 0:
            raise CliError("--success-radius-m must be > 0")
        env = replace(env, town={**env.town, "success_radius_m": args.success_radius_m})
    if args.unbounded:
        env = replace(env, max_route_m=None, min_route_m=0.0)
    if args.curriculum is not None:
        try:
            cur = None if args.curriculum == "none" else CurriculumConfig(stages=parse_stages(args.curriculum))
        except ValueError as exc:
            raise CliError(f"--curriculum {args.curriculum!r}: {exc}") from exc
        env = replace(env, curriculum=cur, max_route_m=None if cur is not None else env.max_route_m)
    if args.relabel is not None:
        agent = replace(agent, relabel=args.relabel)
    try:
        return replace(config, env=env, agent=agent)
    except ValueError as exc:
        raise CliError(str(exc)) from exc


def backend(args: argparse.Namespace) -> str | None:
    """--backend; with --resume and no --backend the backend the run in --out was trained with (None: the
    preset's)."""
    from pathlib import Path

    from prefnav.rl.presets import run_backend  # torch, SB3: off prefnav --help

    return run_backend(args.backend, Path(args.out), resume=args.resume)


def town_config(args: argparse.Namespace):
    """(TrainConfig, RewardWeights) for the town or CARLA."""
    from dataclasses import replace

    from prefnav.rl.presets import get_preset  # torch, SB3: off prefnav --help
    from prefnav.rl.train_config import with_overrides  # torch, SB3: off prefnav --help

    if args.env_kwargs is not None:
        raise CliError("--env-kwargs are the keyword arguments of --env's factory: give --env")
    preset_name = args.preset or "cpu"
    if preset_name not in TOWN_PRESETS:
        raise CliError(f"--preset {preset_name} is for a Gymnasium env (--env); the town's are {TOWN_PRESETS}")
    if args.algo == "dqn":
        raise CliError("DQN needs a discrete action space; the town's is continuous: use --algo sac or drlndt")
    spec = "hand" if args.weights == DEFAULT else args.weights  # the town's own reward is the hand weights
    weights = load_weights(spec, allow_incomplete=args.allow_incomplete, feature_names=FEATURE_NAMES)
    preset = get_preset(preset_name)
    config = with_overrides(
        preset.train,
        agent={"algo": "sac" if args.algo == "auto" else args.algo, "backend": backend(args), "steps": args.steps,
               "seed": args.seed, "n_envs": args.n_envs, "reward_scale": args.reward_scale},
        env={"vae_path": args.vae, "town": dict(preset.town), "pixels": 0 if args.vae else None},
        eval={"eval_freq": args.eval_freq, "checkpoint_freq": args.checkpoint_freq})
    carla = rl_env_overrides(args, dict(preset.town))  # its None values clear town-only settings
    config = replace(config, env=replace(config.env, **carla)) if carla else config
    return task_overrides(args, config), weights


def gym_config(args: argparse.Namespace):
    """(TrainConfig, RewardWeights or None: the env's own reward) for --env, after one look at the env."""
    from prefnav.rl.gym_presets import get_gym_preset  # torch, SB3: off prefnav --help
    from prefnav.rl.models import auto_algo  # torch, SB3, sbx: off prefnav --help
    from prefnav.rl.train_config import with_overrides  # torch, SB3: off prefnav --help

    refuse_town_flags(args, TOWN_ONLY, tuple(TOWN_ONLY))
    kwargs = env_kwargs(args)
    preset_name = args.preset or "default"
    if preset_name not in GYM_PRESET_NAMES:
        raise CliError(f"--preset {preset_name} is the town's; with --env use one of {GYM_PRESET_NAMES}")
    try:
        probe = make_gym_env(args.env, kwargs)
    except (ValueError, TypeError, ImportError) as exc:
        raise CliError(f"--env {args.env}: {exc}") from exc
    try:
        names = probe_feature_names(probe, seed=args.seed)
        algo = auto_algo(probe.action_space) if args.algo == "auto" else args.algo
    finally:
        probe.close()
    weights = None if args.weights == DEFAULT else load_weights(args.weights, allow_incomplete=args.allow_incomplete,
                                                                feature_names=names)
    config = with_overrides(get_gym_preset(preset_name),
                            agent={"algo": algo, "backend": backend(args), "steps": args.steps, "seed": args.seed,
                                   "n_envs": args.n_envs, "reward_scale": args.reward_scale},
                            env={"factory": args.env, "env_kwargs": kwargs},
                            eval={"eval_freq": args.eval_freq, "checkpoint_freq": args.checkpoint_freq})
    return config, weights


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    use_one_thread()  # the sbx backend's JAX on one thread, as torch is in training
    from prefnav.rl.train import train  # torch, SB3, sbx: off prefnav --help

    try:
        config, weights = gym_config(args) if args.env is not None else town_config(args)
    except ValueError as exc:
        raise CliError(str(exc)) from exc
    if args.vae is not None and not Path(args.vae).is_file():
        raise CliError(f"--vae {args.vae}: no such file")
    out = Path(args.out)
    source = "default (the env's own reward)" if weights is None else weights.source
    columns = (TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
               TimeRemainingColumn())
    try:
        with Progress(*columns) as bar:
            task = bar.add_task(f"{config.agent.algo} ({config.agent.backend}) steps", total=config.agent.steps)
            result = train(config, weights, out, resume=args.resume, weights_source=source,
                           progress=lambda n, total: bar.update(task, completed=n))
    except (FileExistsError, ValueError) as exc:
        raise CliError(str(exc)) from exc
    f = result.final
    print(f"{result.num_timesteps} steps in {result.wall_s:.1f} s: {result.steps_per_s:.1f} env steps/s with updates"
          + (f" (resumed from {result.resumed_from})" if result.resumed_from else ""))
    print(f"training: {result.episodes} episodes, mean_length {f['mean_length']:.1f}, mean_reward "
          f"{f['mean_reward']:.2f}, success_rate {f['success_rate']:.3f}; best eval reward "
          f"{result.best_eval_reward:.2f}; run folder {out}")
    print(f"next: prefnav evaluate --model {out / 'best_model.zip'}")
    return 0
