"""Belief over reward weights w on the unit sphere: the BELIEFS registry and init / update / warm_up through it.

The model is w = z/‖z‖ with z ~ N(0, I) (uniform on the sphere) and the likelihood of `likelihood.py`; with the
inferred person model, each of n_people people who share w answers with their own β and lapse rate (learning.person).
A belief is explicit state: `update(state, data, key, config) -> state`, never a mutable object. The types
(PreferenceData, BeliefState, BeliefConfig, ...) live in `learning.types` and are re-exported here.
"""

from __future__ import annotations

import threading

import jax
import numpy as np

from prefnav.learning import metropolis, nuts, reference
from prefnav.learning.registry import Registry
from prefnav.learning.types import (
    METHODS,
    MIN_CAPACITY,
    BeliefConfig,
    BeliefState,
    Diagnostics,
    PreferenceData,
    Sampler,
    capacity_for,
    make_data,
    people_of,
    signs_of,
)

__all__ = ["BELIEFS", "METHODS", "MIN_CAPACITY", "BeliefConfig", "BeliefState", "Diagnostics", "PreferenceData",
           "Sampler", "capacity_for", "init", "make_data", "people_of", "signs_of", "update",
           "warm_up"]

# name → sampler module (init / update / warm_up); BeliefConfig.method is one of these names
BELIEFS: Registry[Sampler] = Registry("belief method", {"nuts": nuts, "metropolis": metropolis,
                                                       "reference": reference})
if BELIEFS.names != METHODS:  # BeliefConfig validates against METHODS (learning.types cannot import the samplers)
    raise ImportError(f"learning.types.METHODS {METHODS} != the samplers of BELIEFS {BELIEFS.names}")

# JAX's tracing is not safe from two threads at once (a server compiles the next update while it answers): the
# samplers run one at a time in a process. Reentrant: update calls init.
_SAMPLING = threading.RLock()


def init(d: int, key: jax.Array, config: BeliefConfig, sign: np.ndarray | None = None,
         n_people: int = 1) -> BeliefState:
    """The prior: exact draws uniform on the sphere (with the sign prior of config.prior_kappa and `sign`, by
    rejection: a uniform draw w is kept with probability Π_i σ(κ s_i w_i)); with the inferred person model, each of
    n_people people's β and ε from their priors (the fixed model ignores n_people)."""
    if n_people < 1:
        raise ValueError(f"n_people must be >= 1, got {n_people}")
    with _SAMPLING:
        if n_people == 1 or not config.inferred:  # one person: the call as it always was
            return BELIEFS.lookup(config.method).init(d, key, config, sign)
        return BELIEFS.lookup(config.method).init(d, key, config, sign, n_people)


def update(state: BeliefState, data: PreferenceData, key: jax.Array, config: BeliefConfig) -> BeliefState:
    """The posterior given all of `data` (not only the newest answer), warm-started from `state`."""
    with _SAMPLING:
        if data.n == 0:
            return init(data.d, key, config, data.sign, data.n_people)
        return BELIEFS.lookup(config.method).update(state, data, key, config)


def warm_up(d: int, n: int, config: BeliefConfig, n_people: int = 1) -> None:
    """Compile the update for data of n answers (its padded capacity) of n_people people ahead of time; nothing is
    returned or kept."""
    x = np.zeros((max(n, 1), d))
    x[:, 0] = 1.0
    if n_people == 1:
        data = make_data(x, np.ones(max(n, 1)), d)
    else:
        data = make_data(x, np.ones(max(n, 1)), d, person=np.zeros(max(n, 1), np.int32), n_people=n_people)
    with _SAMPLING:
        BELIEFS.lookup(config.method).warm_up(data, config)

