"""highway-env end to end: learn the weights of its own reward terms from a simulated person, then train on them.

1. drives: 30 highway-fast-v0 drives by random policies of five styles (uniform, lane keeping, keeping right,
   speeding, slowing), each step's four named terms (collision, right lane, high speed, on road) from
   info["rewards"];
2. study: mutual-information queries and a NUTS belief (prefnav's PreferenceSession); the simulated person answers
   with highway-env's own default reward written as weights over those terms (named_weights "highway");
3. agents: DQN (highway-env's documented settings) on the learned reward and on highway-env's default reward, the
   same budget and seeds; both judged on fixed evaluation seeds by highway-env's own reward, crash rate and speed,
   beside a uniform random policy.

    .venv/bin/python examples/highway/highway_study.py --out runs/highway              # the figures of docs/highway.md
    .venv/bin/python examples/highway/highway_study.py --out /tmp/hw --size tiny       # a one-minute check

Rerunning the same command continues: finished stages are kept, a cut-off training run resumes.
Writes OUT/trajectories/, OUT/study/ (weights.json), OUT/train/{learned,default}/seed_K/, results.json, results.md.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from prefnav.fsio import atomic_write_bytes, atomic_write_json

FACTORY = "prefnav.gymenv.highway:make_highway"
# DiscreteMetaAction: 0 LANE_LEFT, 1 IDLE, 2 LANE_RIGHT, 3 FASTER, 4 SLOWER — action probabilities of each style
POLICIES = ("random", "random:1,8,1,1,1", "random:1,4,3,1,1", "random:1,3,1,4,1", "random:1,4,1,1,4")
EVAL_SEED = 50_000
AGENTS = ("learned", "default")


@dataclass(frozen=True)
class Size:
    """How big a run is: pool, study, training budget, evaluation, seeds, highway-env config."""

    drives: int
    queries: int
    samples: int
    steps: int
    eval_episodes: int
    seeds: tuple[int, ...]
    env_config: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.drives < 2 or self.queries < 1 or self.samples < 10 or self.steps < 10 or self.eval_episodes < 1:
            raise ValueError(f"bad size {self}")
        if not self.seeds:
            raise ValueError("need at least one seed")


SIZES = {
    "tiny": Size(drives=6, queries=4, samples=100, steps=120, eval_episodes=2, seeds=(0,),
                 env_config={"vehicles_count": 5, "duration": 8}),
    "full": Size(drives=30, queries=40, samples=1000, steps=15_000, eval_episodes=30, seeds=(0, 1, 2)),
}


def drives(out: Path, size: Size, seed: int):
    """The query pool (kept in OUT/trajectories/trajectories.npz)."""
    from prefnav.gymenv.rollout import GymGenerationConfig, generate_gym_set
    from prefnav.trajectory import TrajectorySet

    path = out / "trajectories" / "trajectories.npz"
    if path.is_file():
        return TrajectorySet.load(path)
    config = GymGenerationConfig(env=FACTORY, n=size.drives, policies=POLICIES,
                                 env_kwargs={"config": size.env_config})
    ts = generate_gym_set(config, seed=seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    ts.save(path)
    return ts


def study(out: Path, ts, size: Size, seed: int) -> dict[str, Any]:
    """A simulated person with highway-env's default reward answers `size.queries` MI queries; weights.json."""
    from prefnav.learning.users import SoftmaxUser
    from prefnav.named_weights import PRESETS, align
    from prefnav.session import PreferenceSession, SessionConfig
    from prefnav.simulated_person import person_w, run_simulated

    folder = out / "study"
    if (folder / "weights.json").is_file():
        return json.loads((folder / "weights.json").read_text())
    person = PRESETS["highway"]
    w_raw = align(person.values, person.feature_names, ts.feature_names, what="the person's weights")
    if (folder / "config.json").is_file():
        session = PreferenceSession.open(folder)
    else:
        session = PreferenceSession.create(folder, ts, SessionConfig(n_queries=size.queries, n_samples=size.samples,
                                                                     seed=seed))
    try:
        w_true = person_w(session, w_raw, "raw")
        rows = run_simulated(session, SoftmaxUser(w_true), seed)
        session.write_weights()
        weights = session.weights_json()
        weights["cosine_with_person"] = float(rows[-1]["cos_mean"]) if rows else float("nan")
        weights["person_w_raw"] = dict(zip(ts.feature_names, w_raw.tolist(), strict=True))
    finally:
        session.close()
    atomic_write_json(folder / "person.json", {"cosine_with_person": weights["cosine_with_person"],
                                               "person_w_raw": weights["person_w_raw"]})
    return weights


def train_config(size: Size, seed: int, reward_scale: float):
    """highway-env's documented DQN, sized to `size`."""
    from prefnav.rl.gym_presets import get_gym_preset

    steps, preset = size.steps, get_gym_preset("highway")
    return replace(preset,
                   agent=replace(preset.agent, algo="dqn", steps=steps, seed=seed, learning_starts=min(200, steps // 3),
                                 reward_scale=reward_scale),
                   env=replace(preset.env, factory=FACTORY, env_kwargs={"config": size.env_config}),
                   eval=replace(preset.eval, eval_freq=max(steps // 5, 1), eval_episodes=3 if steps >= 1000 else 1,
                                checkpoint_freq=max(steps // 5, 1)))


def agents(out: Path, size: Size, learned) -> dict[str, list[dict[str, Any]]]:
    """Train (or resume) DQN on each reward for every seed, then evaluate it; rows per agent and seed."""
    from prefnav.named_weights import PRESETS
    from prefnav.rl.train import train

    # a preference fixes a reward only up to a positive factor: the learned one gets the default weights' norm
    scale = float(np.linalg.norm(PRESETS["highway"].values) / np.linalg.norm(learned.w_raw))
    results: dict[str, list[dict[str, Any]]] = {a: [] for a in AGENTS}
    for seed in size.seeds:
        for agent, weights, reward_scale in (("learned", learned, scale), ("default", None, 1.0)):
            folder = out / "train" / agent / f"seed_{seed}"
            if not (folder / "final.json").is_file():
                print(f"training {agent} seed {seed} ({size.steps} steps)", flush=True)
                train(train_config(size, seed, reward_scale), weights, folder,
                      resume=(folder / "config.json").is_file(),
                      weights_source=learned.source if weights is not None else "default")
            results[agent].append({"seed": seed, **evaluate(folder, size)})
    return results


def evaluate(folder: Path, size: Size) -> dict[str, Any]:
    """The final model on the fixed evaluation seeds (kept in eval_final.json)."""
    from prefnav.rl.envs import make_env
    from prefnav.rl.evaluate import run_episodes, summarize
    from prefnav.rl.run_folder import read_run

    path = folder / "eval_final.json"
    if path.is_file():
        return json.loads(path.read_text())
    run = read_run(folder)
    model = run.load_model(folder / "final_model.zip")
    env = make_env(run.spec, monitor=False)
    try:
        summary = summarize(run_episodes(model, env, size.eval_episodes, EVAL_SEED, run.spec.reward_scale))
    finally:
        env.close()
    atomic_write_json(path, summary)
    return summary


class RandomAgent:
    """Uniform random actions (a seeded baseline with SB3's predict interface)."""

    def __init__(self, space, seed: int):
        self.space, self.rng = space, np.random.default_rng(seed)

    def predict(self, obs, deterministic: bool = True):
        from prefnav.policies.generic import sample_action

        return sample_action(self.space, self.rng), None


def random_baseline(size: Size) -> dict[str, Any]:
    """A uniform random policy on the same evaluation seeds and highway-env's own reward."""
    from prefnav.rl.envs import EnvConfig, EnvSpec, make_env
    from prefnav.rl.evaluate import run_episodes, summarize

    env = make_env(EnvSpec(EnvConfig(kind="gym", factory=FACTORY, env_kwargs={"config": size.env_config}), w_raw=None),
                   monitor=False)
    try:
        return summarize(run_episodes(RandomAgent(env.action_space, EVAL_SEED), env, size.eval_episodes, EVAL_SEED))
    finally:
        env.close()


KEYS = (("mean_env_return", "highway-env return"), ("collision_rate", "crash rate"),
        ("mean_speed", "mean speed (m/s)"), ("mean_length", "steps per episode"))


def report(out: Path, size: Size, weights: dict[str, Any], results: dict[str, list[dict[str, Any]]],
           rand: dict[str, Any]) -> dict[str, Any]:
    """results.json and results.md: the learned weights beside the person's, and the agents' metrics."""
    def stats(rows: list[dict[str, Any]], key: str) -> tuple[float, float]:
        v = np.array([r[key] for r in rows], dtype=np.float64)
        return float(v.mean()), float(v.std())

    table = {agent: {key: stats(rows, key) for key, _ in KEYS} for agent, rows in results.items()}
    summary = {"size": {k: (list(v) if isinstance(v, tuple) else v) for k, v in size.__dict__.items()},
               "policies": list(POLICIES), "feature_names": weights["feature_names"],
               "learned_w_raw": weights["w_raw"], "learned_w_scaled": weights["w_scaled"],
               "person_w_raw": weights["person_w_raw"], "cosine_with_person": weights["cosine_with_person"],
               "n_answers": weights["n_answers"], "expected_cosine": weights["expected_cosine"],
               "agents": table, "per_seed": results, "random": rand}
    atomic_write_json(out / "results.json", summary)
    names = weights["feature_names"]
    w_unit = np.asarray(weights["w_raw"]) / np.linalg.norm(weights["w_raw"])
    p = np.asarray([weights["person_w_raw"][n] for n in names])
    lines = ["# highway-env: DQN on the learned reward and on highway-env's default reward", "",
             f"{size.drives} drives, {weights['n_answers']} answers (cosine with the person's weights "
             f"{weights['cosine_with_person']:.3f} in the study's units), DQN {size.steps} steps, seeds "
             f"{list(size.seeds)}, {size.eval_episodes} evaluation episodes per agent (seeds {EVAL_SEED}+).", "",
             "| feature | person (highway-env's reward) | learned (raw, unit length) |", "|---|---|---|"]
    lines += [f"| {n} | {pv / np.linalg.norm(p):+.3f} | {wv:+.3f} |" for n, pv, wv in zip(names, p, w_unit,
                                                                                          strict=True)]
    lines += ["", "| agent | " + " | ".join(label for _, label in KEYS) + " |", "|---" * (len(KEYS) + 1) + "|"]
    for agent, label in (("learned", "DQN, learned reward"), ("default", "DQN, highway-env's default reward")):
        lines.append(f"| {label} | " + " | ".join(f"{table[agent][k][0]:.3f} ± {table[agent][k][1]:.3f}"
                                                   for k, _ in KEYS) + " |")
    lines.append("| uniform random | " + " | ".join(f"{rand[k]:.3f}" for k, _ in KEYS) + " |")
    lines += ["", "Mean ± std over seeds of each seed's evaluation mean."]
    atomic_write_bytes(out / "results.md", ("\n".join(lines) + "\n").encode())
    return summary


def main(argv: list[str] | None = None) -> int:
    import torch

    from prefnav.weights_file import RewardWeights

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="run folder (rerun to continue)")
    parser.add_argument("--size", choices=sorted(SIZES), default="full", help="full: docs/highway.md's figures")
    parser.add_argument("--seed", type=int, default=0, help="seed of the drives and the study")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    size = SIZES[args.size]
    args.out.mkdir(parents=True, exist_ok=True)
    ts = drives(args.out, size, args.seed)
    print(f"{ts.n} drives: {', '.join(f'{o} {ts.outcomes.count(o)}' for o in sorted(set(ts.outcomes)))}", flush=True)
    weights = study(args.out, ts, size, args.seed)
    if "person_w_raw" not in weights:
        weights.update(json.loads((args.out / "study" / "person.json").read_text()))
    print(f"learned w_raw {dict(zip(weights['feature_names'], np.round(weights['w_raw'], 4).tolist(), strict=True))}"
          f", cosine with the person {weights['cosine_with_person']:.3f}", flush=True)
    learned = RewardWeights(tuple(weights["w_raw"]), str(args.out / "study" / "weights.json"),
                            tuple(weights["feature_names"]))
    results = agents(args.out, size, learned)
    summary = report(args.out, size, weights, results, random_baseline(size))
    print((args.out / "results.md").read_text())
    print(f"wrote {args.out / 'results.json'}; learned reward beside the default: "
          f"{summary['agents']['learned']['mean_env_return'][0]:.2f} vs "
          f"{summary['agents']['default']['mean_env_return'][0]:.2f} highway-env return")
    return 0


if __name__ == "__main__":
    sys.exit(main())
