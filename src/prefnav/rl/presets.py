"""The training presets (sizes and task of a run in the town), a run of a preset's task, and the backend rule."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Protocol

from prefnav.rl.curriculum import CurriculumConfig, Stage
from prefnav.rl.drlndt import TransformerConfig
from prefnav.rl.envs import EnvConfig
from prefnav.rl.run_folder import read_run
from prefnav.rl.train_config import AgentConfig, EvalConfig, TrainConfig, seed_ranges_overlap, with_overrides
from prefnav.rl.vae import VaeConfig
from prefnav.sim.carla_env import CarlaConfig
from prefnav.sim.towns import config_keys


class PolicyWithAlgo(Protocol):
    """What a preset's run needs of an experiment's policy (rl.experiment.Policy): its algorithm."""

    algo: str


FINAL_POLICIES = ("chosen", "ensemble")


@dataclass(frozen=True)
class Preset:
    """Sizes of one experiment. `vae=None`: no VAE; the state is then the ego vector plus, when the train config
    sets `pixels`, the PixelEncoder camera grid."""

    name: str
    train: TrainConfig
    vae: VaeConfig | None = None
    final_eval_episodes: int = 20
    final_eval_seed: int = 50_000
    videos: int = 2
    town: Mapping[str, Any] = field(default_factory=dict)
    # what the final evaluation drives: "chosen" (the run's best_model.zip) or "ensemble" (its kept candidate
    # snapshots and final model together, rl.ensemble; the chosen model alone is evaluated beside it)
    final_policy: str = "chosen"

    def __post_init__(self) -> None:
        if self.final_eval_episodes < 1 or self.videos < 0:
            raise ValueError("need final_eval_episodes >= 1 and videos >= 0")
        if self.final_policy not in FINAL_POLICIES:
            raise ValueError(f"final_policy must be one of {FINAL_POLICIES}, got {self.final_policy!r}")
        if self.final_policy == "ensemble" and self.train.eval.keep_candidates < 1:
            raise ValueError("final_policy 'ensemble' needs kept snapshots: set eval.keep_candidates >= 1")
        if self.videos > self.final_eval_episodes:
            raise ValueError(f"videos ({self.videos}) cannot exceed final_eval_episodes")
        final, ev = (self.final_eval_seed, self.final_eval_episodes), self.train.eval
        chosen_on = [("periodic evaluation", (ev.eval_seed, ev.eval_episodes))]
        if ev.select_episodes:
            chosen_on.append(("validation", (ev.select_seed, ev.select_episodes)))
        for what, seeds in chosen_on:
            if seed_ranges_overlap(final, seeds):
                raise ValueError(f"the final evaluation's episodes (seeds {final[0]} + 0..{final[1] - 1}) overlap "
                                 f"the {what}'s ({seeds[0]} + 0..{seeds[1] - 1}) that chose the model")

    def train_config(self, policy: PolicyWithAlgo, seed: int, vae_path: str | None) -> TrainConfig:
        """The TrainConfig of one (policy, seed) run of the experiment, in the preset's town."""
        t = self.train
        return replace(t, agent=replace(t.agent, algo=policy.algo, seed=seed),
                       env=replace(t.env, vae_path=vae_path, town=dict(self.town)))


TOWN10HD_FACTORY = "prefnav.rl.envs:make_town10hd"

_CPU_TOWN = Preset(
    name="cpu-town",
    # The paper's task on the cpu preset's town: the town's whole start/goal draw (810 pairs >= 40 m apart,
    # routes 93 / 190 / 283 m at p10 / p50 / p90) at the paper's 0.5 m goal radius, 500 steps. State, actions
    # and reward scale as cpu. Training goes through a curriculum (rl.curriculum: routes <= 70 m at 2 m, then
    # longer routes and tighter radii, a stage left at 60% success over its last 50 episodes) and relabels
    # half of each replay batch with a goal the car reached later (rl.relabel); evaluation always measures
    # the final task. 120,000 steps on the sbx backend: a pilot (SAC, sb3) reached 0.95 periodic evaluation
    # success at 70,000 steps and its best model by 110,000; sbx halves the wall time of a run.
    train=TrainConfig(
        agent=AgentConfig(steps=120_000, learning_starts=1_000, batch_size=128, buffer_size=120_000,
                          learning_rate=3e-4, net_arch=(256, 256), train_freq=1, gradient_steps=1,
                          transformer=TransformerConfig(history_len=4, n_heads=2, head_dim=16, mlp_dim=64),
                          reward_scale=10.0, relabel=0.5, backend="sbx"),
        env=EnvConfig(pixels=12, min_throttle=-0.5, curriculum=CurriculumConfig(stages=(
            Stage(70.0, 2.0), Stage(120.0, 1.5), Stage(200.0, 1.0), Stage(None, 1.0), Stage(None, 0.5)))),
        eval=EvalConfig(eval_freq=10_000, eval_episodes=20, checkpoint_freq=10_000)),
    vae=None,
    final_eval_episodes=50, videos=1,
    town={"blocks": (2, 2), "success_radius_m": 0.5, "max_steps": 500, "camera_hw": (32, 32)},
)


PRESETS: dict[str, Preset] = {
    "smoke": Preset(
        name="smoke",
        train=TrainConfig(
            agent=AgentConfig(steps=300, learning_starts=100, batch_size=32, buffer_size=2_000, net_arch=(32, 32),
                              transformer=TransformerConfig(history_len=4, n_heads=2, head_dim=8, mlp_dim=16)),
            eval=EvalConfig(eval_freq=150, eval_episodes=1, checkpoint_freq=150, keep_candidates=1, select_episodes=1)),
        vae=VaeConfig(image_size=32, latent_dim=8, n_frames=64, batch_size=16, epochs=1),
        final_eval_episodes=2, videos=0, town={"blocks": (2, 2), "camera_hw": (32, 32), "max_steps": 60},
    ),
    "cpu": Preset(
        name="cpu",
        # Sized by measurement on the 2 shared cores (docs/benchmarks.md):
        # - state: ego + the camera as a 12x12 grayscale grid of its lower half (PixelEncoder), no VAE;
        # - task: the 2x2 town, start/goal pairs whose no-U-turn route is <= 70 m (76 of its 992 pairs;
        #   BoundedPairs), 2 m goal radius, 200 steps; applied identically to all four policies and their
        #   evaluation (the final evaluation also reports the unbounded >= 40 m draw of the town);
        # - actions: throttle_brake mapped onto [-0.5, 1] (ThrottleRange), else uniform random warm-up and a
        #   fresh policy never leave standstill (brake 7 m/s² vs throttle 3.5 m/s²);
        # - reward_scale 10 (the learned w_raw gives +1.6 for success and ~1e-3 per step: at 0.1 SAC's
        #   entropy term swamps it), the same scale for every policy.
        train=TrainConfig(
            agent=AgentConfig(steps=15_000, learning_starts=1_000, batch_size=128, buffer_size=65_536,
                              learning_rate=3e-4, net_arch=(256, 256), train_freq=1, gradient_steps=1,
                              transformer=TransformerConfig(history_len=4, n_heads=2, head_dim=16, mlp_dim=64),
                              reward_scale=10.0),
            env=EnvConfig(pixels=12, max_route_m=70.0, min_throttle=-0.5),
            eval=EvalConfig(eval_freq=2_500, eval_episodes=10, checkpoint_freq=2_500)),
        vae=None,
        final_eval_episodes=30, videos=1,
        town={"blocks": (2, 2), "success_radius_m": 2.0, "max_steps": 200, "camera_hw": (32, 32)},
    ),
    "cpu-town": _CPU_TOWN,
    # The paper's task on the paper's map: cpu-town on Town10HD's whole draw (16,794 ordered spawn pairs >= 40 m
    # apart; modular routes p10 / p50 / p90 = 200 / 437 / 689 m, the longest 1,207 m) at 0.5 m, 1,000 steps (the
    # modular driver arrives in 98.1% of 1,000 pairs within 1,000 steps; at cpu-town's 500 the long routes are
    # cut). State, actions, reward scale, relabelling and backend as cpu-town; the curriculum starts at 120 m
    # (only 202 pairs are <= 70 m) and moves through the draw's quartiles. The state adds 9 range beams over the
    # half plane ahead (sim.ranges): the camera grid misses the kerbs beside the car (`prefnav bench state`: R²
    # 0.33 to the sides, 4.9 m off at junctions; with the beams 0.82 and 1.9 m), and most crashes without them
    # were in junctions. On one paired seed (the same learned weights) SAC + APRL went from 0.84 / 0.14 success /
    # collision on 50 fresh episodes to 0.92 / 0.06 with the beams; DRLNDT + APRL did not gain (0.90 / 0.08 to
    # 0.78 / 0.22). The model is chosen on 50 validation episodes among the 3 best periodic snapshots and the final
    # model (rl.select): the periodic best is the maximum of many noisy estimates on the same 20 episodes, and on
    # three seeds' runs DRLNDT + APRL went from 0.70 mean test success with it to 0.82 with the validation choice
    # (SAC + APRL kept its periodic best on all three). DRLNDT's transformer is wider than cpu-town's (2 heads × 32,
    # MLP 128) and its SAC networks also read the newest frame (skip_newest_frame): imitating a good SAC policy,
    # cpu-town's 2 × 16 fit and drove worst of the shapes tried, below an MLP on the newest frame, and 2 × 32 with
    # the newest frame drove as 2 × 64 did (scripts/probe_drlndt_capacity.py). In RL, on two paired seeds, DRLNDT +
    # APRL went from 0.78 / 0.18 and 0.84 / 0.06 to 0.84 / 0.06 and 0.80 / 0.16 (no measurable change), at 0.87×
    # the training speed. The final evaluation drives each run's snapshot ensemble (its 3 kept snapshots and its
    # final model, each action the mean of theirs: rl.ensemble) and reports the chosen model alone beside it: on
    # 50 fresh episodes (seed 70,000, used for nothing else) DRLNDT + APRL's two seeds went from 0.86 and 0.76 alone
    # to 0.90 and 0.86, SAC + APRL's from 0.94 and 0.86 to 0.92 and 0.92; on the validation episodes the ensemble
    # scored as the best of the four candidates did, without being chosen there.
    "cpu-town10hd": replace(
        _CPU_TOWN, name="cpu-town10hd",
        train=with_overrides(
            _CPU_TOWN.train, agent={"steps": 400_000, "buffer_size": 200_000, "transformer": TransformerConfig(
                history_len=4, n_heads=2, head_dim=32, mlp_dim=128, skip_newest_frame=True)},
            env={"factory": TOWN10HD_FACTORY, "ranges": 9, "curriculum": CurriculumConfig(stages=(
                Stage(120.0, 2.0), Stage(250.0, 1.5), Stage(450.0, 1.0), Stage(None, 1.0), Stage(None, 0.5)))},
            eval={"eval_freq": 20_000, "checkpoint_freq": 20_000, "keep_candidates": 3, "select_episodes": 50}),
        town={"success_radius_m": 0.5, "max_steps": 1000, "camera_hw": (32, 32)}, final_policy="ensemble"),
    "paper": Preset(
        name="paper",
        train=TrainConfig(
            agent=AgentConfig(steps=50_000_000, learning_starts=10_000, batch_size=128, buffer_size=65_536,
                              learning_rate=1e-4, gamma=0.99, net_arch=(256, 256),
                              transformer=TransformerConfig(history_len=50, n_heads=6, head_dim=64, mlp_dim=512)),
            eval=EvalConfig(eval_freq=100_000, eval_episodes=20, checkpoint_freq=100_000)),
        vae=VaeConfig(image_size=640, latent_dim=256, n_frames=65_536, batch_size=16, lr=1e-4, epochs=10),
        final_eval_episodes=100, videos=3,
    ),
}


def get_preset(name: str) -> Preset:
    """The training preset by name (ValueError naming the known ones)."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose from {sorted(PRESETS)}")
    return PRESETS[name]


def town_run_config(preset: str, **agent: Any) -> TrainConfig:
    """One run of a preset's task in its town (the demo's and the loop's policies): the preset's TrainConfig with
    its town, agent fields changed by name (None: the preset's)."""

    task = get_preset(preset)
    return with_overrides(task.train, agent=agent, env={"town": dict(task.town)})


def run_backend(requested: str | None, folder: Path, resume: bool, default: str | None = None) -> str | None:
    """The backend a run trains with: the one asked for; else, when it resumes, the one the run in `folder` was
    trained with (its config.json); else `default` (None: the preset's). ValueError for an unreadable config.json."""
    if requested is not None or not resume or not (Path(folder) / "config.json").is_file():
        return requested if requested is not None else default

    try:
        return read_run(Path(folder)).config.agent.backend
    except (KeyError, TypeError) as exc:
        raise ValueError(f"{folder}/config.json: not a readable training config ({exc})") from exc


CARLA_FACTORY = "prefnav.sim.carla_env:make_carla"
# episode settings of an RL preset's town that mean the same on a CARLA server
CARLA_SHARED_KEYS = ("success_radius_m", "max_steps", "camera_hw", "timeout_steps", "timeout_speed_kmh")


def simulator_env_fields(sim: str, town: Mapping[str, Any], carla: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """EnvConfig fields that move a preset's task onto `sim` ("town": none; "town10hd"; "carla": a CARLA server
    with the `carla` CarlaConfig fields given over its env vars; ValueError for bad ones).

    The preset's episode settings (goal radius, step limit, camera size) carry over; the procedural town's own
    settings (blocks, town seed) do not. On Town10HD the route-length bound stays (its road graph bounds it as the
    town's does); on a CARLA server it goes (it needs a road graph the server does not give).
    """
    if sim == "town10hd":
        keys = config_keys("town10hd")
        return {"town": {k: v for k, v in town.items() if k in keys}, "factory": TOWN10HD_FACTORY}
    if sim != "carla":
        return {}

    shared = {k: v for k, v in town.items() if k in CARLA_SHARED_KEYS}
    return {"town": CarlaConfig.from_env(None, **{**shared, **(carla or {})}).to_dict(), "factory": CARLA_FACTORY,
            "max_route_m": None, "min_route_m": 0.0}
