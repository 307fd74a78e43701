"""The belief's shared types: padded preference data (optionally each answer's person of several), sampler state
and diagnostics, BeliefConfig, Sampler."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple, Protocol

import numpy as np

if TYPE_CHECKING:  # annotations only: the types (a stored belief) load without JAX
    import jax

MIN_CAPACITY = 64
METHODS = ("nuts", "metropolis", "reference")  # the belief samplers (learning.belief.BELIEFS has one of each)
# how the person answers: "fixed" β (the paper's model), or β and a lapse rate inferred with w (learning.person)
PERSON_MODELS = ("fixed", "inferred")


class PreferenceData(NamedTuple):
    """Answers as fixed-capacity arrays (zero-padded) so that a new answer never changes a jitted shape."""

    x: np.ndarray  # (capacity, d) float32, Φ(a) − Φ(b) in scaled units
    y: np.ndarray  # (capacity,) float32 in {+1, −1, 0}
    mask: np.ndarray  # (capacity,) bool
    n: int
    sign: np.ndarray | None = None  # (d,) float32: the sign each weight is expected to have (0: none), for the prior
    # several people sharing w (learning.person): who gave each answer, 0..n_people − 1 (0 in the padding); None for
    # one person (n_people == 1), whose data and jitted calls are those of a study without people
    person: np.ndarray | None = None  # (capacity,) int32
    n_people: int = 1

    @property
    def d(self) -> int:
        return self.x.shape[1]


def capacity_for(n: int) -> int:
    """Smallest power of two ≥ max(n, MIN_CAPACITY): capacity grows by doubling."""
    cap = MIN_CAPACITY
    while cap < n:
        cap *= 2
    return cap


def make_data(x: np.ndarray, y: np.ndarray, d: int | None = None, sign: np.ndarray | None = None,
              person: np.ndarray | None = None, n_people: int | None = None) -> PreferenceData:
    """Padded data of n answers x (n, d), y (n,). `person` (n,) ints in 0..n_people − 1: who gave each answer, for a
    belief of several people (none: everyone is person 0); n_people defaults to max(person) + 1 and may be more (people
    who have not answered yet). With one person `person` is stored as None. ValueError for an index out of range or a
    length that is not n."""
    x = np.asarray(x, dtype=np.float32).reshape(-1, d if d is not None else np.shape(x)[-1])
    y = np.asarray(y, dtype=np.float32).reshape(-1)
    n = x.shape[0]
    cap = capacity_for(n)
    xp = np.zeros((cap, x.shape[1]), np.float32)
    yp = np.zeros(cap, np.float32)
    mask = np.zeros(cap, bool)
    xp[:n], yp[:n], mask[:n] = x, y, True
    sign = np.zeros(x.shape[1], np.float32) if sign is None else np.asarray(sign, np.float32).reshape(x.shape[1])
    who, n_people = _people(person, n, n_people)
    if n_people == 1:
        return PreferenceData(xp, yp, mask, n, sign)
    pp = np.zeros(cap, np.int32)
    pp[:n] = who
    return PreferenceData(xp, yp, mask, n, sign, pp, n_people)


def _people(person: np.ndarray | None, n: int, n_people: int | None) -> tuple[np.ndarray, int]:
    """The checked person index (n,) int32 and the number of people."""
    if person is None:
        who = np.zeros(n, np.int32)
    else:
        raw = np.asarray(person)
        if raw.ndim != 1 or raw.shape[0] != n:
            raise ValueError(f"person must give one index per answer: {n} answers, person has shape {raw.shape}")
        if raw.size and not (np.issubdtype(raw.dtype, np.integer) or np.all(raw == np.round(raw))):
            raise ValueError("person must hold integer indices")
        who = raw.astype(np.int64)
        if who.size and who.min() < 0:
            raise ValueError(f"person indices must be >= 0, got {int(who.min())}")
    top = int(who.max()) + 1 if who.size else 1
    if n_people is None:
        n_people = top
    if int(n_people) != n_people or n_people < 1:
        raise ValueError(f"n_people must be an integer >= 1, got {n_people}")
    if top > n_people:
        raise ValueError(f"person index {top - 1} is out of range for {n_people} people")
    return who.astype(np.int32), int(n_people)


def person_index(data: PreferenceData) -> np.ndarray:
    """Who gave each (padded) answer: data.person, or zeros for one person's data."""
    return np.zeros(data.x.shape[0], np.int32) if data.person is None else np.asarray(data.person, np.int32)


def signs_of(data: PreferenceData) -> np.ndarray:
    """The data's prior sign vector (zeros when none was given)."""
    return np.zeros(data.d, np.float32) if data.sign is None else np.asarray(data.sign, np.float32)


class Diagnostics(NamedTuple):
    method: str
    ess: float  # minimum over dimensions of w, of all draws together
    rhat: float  # maximum over dimensions (nan for a single chain)
    divergences: int
    acceptance: float
    grad_evals: int
    fallback: bool  # a full window adaptation was run because the warm-started run looked bad


class BeliefState(NamedTuple):
    samples: np.ndarray  # (M, d) unit vectors w
    z: np.ndarray  # (M, d) unnormalised positions (what the sampler moves)
    positions: np.ndarray  # (C, d) last chain states, the warm start of the next update
    step_size: float
    inv_mass: np.ndarray  # (d, d)
    diagnostics: Diagnostics
    n_data: int
    # person_model "inferred" only (None for the fixed model): per sample, the person's rationality β and lapse rate
    # ε of the same joint draw as samples[m]; z then holds (u, log β, logit ε) per draw (learning.person). With P ≥ 2
    # people sharing w, one column per person: betas and lapses (M, P), z (M, d + 2P) = (u, log β_1..P, logit ε_1..P)
    # and positions and inv_mass to match (people_of)
    betas: np.ndarray | None = None  # (M,), or (M, P) for P ≥ 2 people
    lapses: np.ndarray | None = None  # (M,), or (M, P) for P ≥ 2 people


def people_of(state: BeliefState) -> int:
    """The number of people whose β and ε a belief holds: 1 for one person's (M,) arrays or the fixed model (None)."""
    betas = state.betas
    return 1 if betas is None or np.ndim(betas) < 2 else int(np.shape(betas)[1])


@dataclass(frozen=True)
class BeliefConfig:
    """Sampler settings. Defaults: NUTS as docs/architecture.md describes, Metropolis with the settings of the
    public active-preference-learning library it is compared with."""

    method: str = "nuts"  # one of METHODS
    beta: float = 1.0
    delta: float = 0.0  # weak-comparison threshold; 0 = strict answers only
    n_samples: int = 1000
    # prior: uniform on the sphere, times Π_i σ(prior_kappa · s_i · w_i) with the data's expected signs s (0: uniform)
    prior_kappa: float = 0.0
    # the person: "fixed" answers with `beta` and never lapses; "inferred" samples β and a lapse rate ε jointly with w
    # (learning.person: log β ~ Normal(beta_prior_mean, beta_prior_sd), ε ~ Beta(lapse_prior_a, lapse_prior_b))
    person_model: str = "fixed"
    beta_prior_mean: float = 0.0
    beta_prior_sd: float = 1.5
    lapse_prior_a: float = 1.0
    lapse_prior_b: float = 19.0
    # NUTS
    n_chains: int = 16  # vmapped: 16 short chains cost less per independent draw than 4-8 long ones
    n_burnin: int = 25  # per chain, after the warm start
    target_accept: float = 0.8
    max_doublings: int = 6
    rhat_max: float = 1.05
    ess_min: float = 100.0
    fallback_steps: int = 400
    # Metropolis (a public active-preference-learning library's defaults)
    mh_sigma: float = 0.05
    mh_burnin: int = 200
    mh_thin: int = 20
    mh_samples: int = 100
    # importance-sampling reference
    ref_proposals: int = 200_000

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"unknown belief method {self.method!r}; use nuts, metropolis or reference")
        if not (self.beta > 0 and np.isfinite(self.beta)):
            raise ValueError(f"beta must be a positive number, got {self.beta}")
        if not (self.delta >= 0 and np.isfinite(self.delta)):
            raise ValueError(f"delta must be >= 0, got {self.delta}")
        if not (self.prior_kappa >= 0 and np.isfinite(self.prior_kappa)):
            raise ValueError(f"prior_kappa must be >= 0, got {self.prior_kappa}")
        for name in ("n_samples", "n_chains", "mh_samples", "mh_thin", "ref_proposals", "max_doublings"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1")
        if self.method == "nuts" and self.n_samples <= self.n_chains:  # each chain draws ceil(M / chains) >= 2
            raise ValueError(f"the nuts belief needs more samples than its {self.n_chains} chains: n_samples must be "
                             f">= {self.n_chains + 1}, got {self.n_samples}")
        if not 0 < self.target_accept < 1:
            raise ValueError("target_accept must be in (0, 1)")
        if self.person_model not in PERSON_MODELS:
            raise ValueError(f"unknown person model {self.person_model!r}; use fixed or inferred")
        if self.person_model == "inferred" and self.method == "metropolis":
            raise ValueError("the metropolis belief has the fixed person model only: use belief nuts (or reference) "
                             "to infer the person's rationality and lapses")
        for name in ("beta_prior_sd", "lapse_prior_a", "lapse_prior_b"):
            if not (getattr(self, name) > 0 and np.isfinite(getattr(self, name))):
                raise ValueError(f"{name} must be a positive number, got {getattr(self, name)}")
        if not np.isfinite(self.beta_prior_mean):
            raise ValueError(f"beta_prior_mean must be finite, got {self.beta_prior_mean}")

    @property
    def inferred(self) -> bool:
        """Whether the person's β and lapse rate are sampled with w (person_model "inferred")."""
        return self.person_model == "inferred"


class Sampler(Protocol):
    """What a belief sampler provides (the modules nuts, metropolis and reference are the implementations)."""

    def init(self, d: int, key: jax.Array, config: BeliefConfig, sign: np.ndarray | None = None) -> BeliefState:
        """The prior as this sampler's state (its number of draws and chains). The samplers of the inferred person
        model (nuts, reference) also take n_people: a trailing argument, default 1, given only for several people."""
        ...

    def update(self, state: BeliefState, data: PreferenceData, key: jax.Array, config: BeliefConfig) -> BeliefState:
        """The posterior given all of `data`, warm-started from `state` (of as many people as data.n_people, or not:
        nuts widens or cuts a state of the inferred model to the data's people)."""
        ...

    def warm_up(self, data: PreferenceData, config: BeliefConfig) -> None:
        """Compile the update for data of this capacity; nothing is returned or kept."""
        ...
