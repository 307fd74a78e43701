"""The study bench's arms and settings (StudyBenchConfig, its presets), shared by bench.study and bench.teachers:
which pool and SessionConfig each arm studies with, and seed s's simulated person as a unit w*."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from prefnav.features import PERSONAS_RAW
from prefnav.generation import GenerationConfig, generate_set
from prefnav.simulated_person import person_w
from prefnav.teachers import teacher

# the paper's person model (β = 1, no lapses) and a target of the expected cosine alone: the study as it was before
# the person model and settled signs (the arms below were measured with it)
_PAPER_PERSON = {"person_model": "fixed", "settle_signs": ()}
# arm -> (pool protocol, SessionConfig fields)
ARMS: dict[str, tuple[str, dict]] = {
    "paper": ("paper", {**_PAPER_PERSON, "optimizer": "mutual_information", "scaling": "std", "n_queries": 40,
                        "identify": False}),
    "paper_identify": ("paper", {**_PAPER_PERSON, "optimizer": "mutual_information", "scaling": "std",
                                 "n_queries": 40}),
    "paper_max_std": ("paper", {**_PAPER_PERSON, "optimizer": "mutual_information", "scaling": "terminal_max_std",
                                "n_queries": 40}),
    "designed_mi40": ("designed", {**_PAPER_PERSON, "optimizer": "mutual_information",
                                   "scaling": "terminal_max_std", "n_queries": 40}),
    "ours": ("designed", {**_PAPER_PERSON, "optimizer": "information_rate", "scaling": "terminal_max_std",
                          "n_queries": 150, "stop_at": 0.95}),
    "ours_signs": ("designed", {**_PAPER_PERSON, "optimizer": "information_rate", "scaling": "terminal_max_std",
                                "n_queries": 150, "stop_at": 0.95, "prior_kappa": 4.0}),
    "designed_rate40": ("designed", {**_PAPER_PERSON, "optimizer": "information_rate",
                                     "scaling": "terminal_max_std", "n_queries": 40}),
    "designed_signrate40": ("designed", {**_PAPER_PERSON, "optimizer": "sign_information_rate",
                                         "scaling": "terminal_max_std", "n_queries": 40}),
    # the teacher bench's arms (`--teachers`): `ours` with the paper's person model (β = 1, no lapses) and the
    # target of the expected cosine alone, and the default study: the person's β and lapse rate inferred
    # (learning.person) and the signs of arriving and a crash settled before the target counts
    "fixed": ("designed", {**_PAPER_PERSON, "optimizer": "information_rate", "scaling": "terminal_max_std",
                           "n_queries": 150, "stop_at": 0.95}),
    "inferred": ("designed", {"optimizer": "information_rate", "scaling": "terminal_max_std", "n_queries": 150,
                              "stop_at": 0.95, "person_model": "inferred"}),
    # the same with a cosine floor: the target also needs P(cos(ŵ, w) >= 0.90) >= 0.95 under the posterior
    "inferred_floor": ("designed", {"optimizer": "information_rate", "scaling": "terminal_max_std", "n_queries": 150,
                                    "stop_at": 0.95, "person_model": "inferred", "stop_floor": 0.90}),
}
# the arms StudyBenchConfig.overrides apply to
OVERRIDDEN = ("ours", "ours_signs", "fixed", "inferred", "inferred_floor")
TEACHER_ARMS = ("fixed", "inferred")


@dataclass(frozen=True)
class StudyBenchConfig:
    seeds: int = 20
    first_seed: int = 0
    n_trajectories: int = 50
    personas: tuple[str, ...] = ("navigator", "cautious", "hurried")
    arms: tuple[str, ...] = ("paper", "ours")
    beta: float = 1.0
    n_samples: int = 1000
    max_steps: int = 1000
    workers: int = 2
    overrides: dict = field(default_factory=dict)  # SessionConfig fields applied to the `ours` arms (OVERRIDDEN)
    teachers: tuple[str, ...] = ()  # the teacher bench (bench.teachers): these teachers answer, not SoftmaxUser

    def __post_init__(self) -> None:
        if self.seeds < 1 or self.first_seed < 0 or self.n_trajectories < 2 or self.workers < 1:
            raise ValueError("seeds >= 1, first_seed >= 0, n_trajectories >= 2, workers >= 1")
        if self.max_steps < 1 or self.n_samples < 10:
            raise ValueError("max_steps >= 1, n_samples >= 10")
        unknown = [a for a in self.arms if a not in ARMS]
        if unknown or not self.arms:
            raise ValueError(f"unknown arms {unknown}; choose from {sorted(ARMS)}")
        bad = [p for p in self.personas if p not in PERSONAS_RAW and p != "random"]
        if bad or not self.personas:
            raise ValueError(f"unknown personas {bad}; choose from {sorted(PERSONAS_RAW) + ['random']}")
        for name in self.teachers:
            teacher(name)  # ValueError for an unknown one


PRESETS = {
    "default": StudyBenchConfig(),
    "smoke": StudyBenchConfig(seeds=2, n_trajectories=14, n_samples=200, max_steps=150, workers=1,
                              overrides={"n_queries": 6}),
}


def session_fields(cfg: StudyBenchConfig, arm: str) -> dict:
    """The SessionConfig fields of an arm under the config's overrides."""
    fields = {**ARMS[arm][1], **(cfg.overrides if arm in OVERRIDDEN else {})}
    if "n_queries" in cfg.overrides:  # a smaller budget everywhere (smoke)
        fields["n_queries"] = min(fields["n_queries"], cfg.overrides["n_queries"])
    return fields


def true_weights(session, ts, persona: str, seed: int):
    """Seed s's person as the unit w* a simulated person answers with (simulated_person.person_w); `random`: drawn
    from the learner's own prior (uniform on its sphere)."""
    if persona == "random":
        z = np.random.default_rng([seed, 31]).standard_normal(session.d_learned)
        w_true = session.gauge.expand(z) if session.d_learned < ts.d else z
        return w_true / np.linalg.norm(w_true)
    return person_w(session, PERSONAS_RAW[persona], "raw")


def seed_pool(cfg: StudyBenchConfig, protocol: str, seed: int, pools: dict):
    """Seed s's pool of a protocol, generated once per seed (pools caches it): town seed s, pool seed s."""
    if protocol not in pools:
        gen = GenerationConfig(n=cfg.n_trajectories, protocol=protocol,
                               town={"town_seed": seed, "max_steps": cfg.max_steps})
        pools[protocol] = generate_set(gen, seed=seed)
    return pools[protocol]
