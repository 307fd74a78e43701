"""PreferenceSession: the ask/tell loop of a preference study, persisted in a run folder.

A simulated user and a person in a web page drive the same object:

    s = PreferenceSession.create(run_dir, trajset, SessionConfig())   # or PreferenceSession.open(run_dir)
    while (q := s.ask()) is not None:
        s.tell(q.id, answer)          # +1: prefers a, −1: prefers b, 0: about the same (weak studies)
        # or s.skip(q.id): "can't tell" — the pair is never asked again and tells the belief nothing

Every asked query is appended to queries.jsonl and every answer (or undo) to answers.jsonl, fsynced before
`tell` returns; belief checkpoints are written atomically. Opening the folder again replays the logs and resumes
with the same pending query. A session holds its folder's writer lock (one writing process per study, see
store.lock_folder) but no thread lock: callers on several threads must serialise calls.

The session composes three pieces: the study log (`study_log`: records, replay, staging), the stopping rule
(`stopping`) and the query planner (`query_planner`); it keeps the belief and its checkpoints.
"""

from __future__ import annotations

import dataclasses
import time
import weakref
import zlib
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import EllipsisType, MappingProxyType
from typing import Any, NamedTuple

import jax
import numpy as np

from prefnav import __version__, query_planner, set_meta, stopping, study_log, weights_file
from prefnav.config import strict_from_dict
from prefnav.features import SCALINGS, FeatureScaling, fit_scaling, identity_scaling
from prefnav.identify import Gauge, find_gauge
from prefnav.learning import belief as belief_mod
from prefnav.learning import person as person_mod
from prefnav.learning.belief import BeliefConfig, BeliefState, make_data
from prefnav.query_planner import PlannerSettings
from prefnav.querying import acquisition, batch, candidates
from prefnav.querying.human_time import CrawlBits, TimeModel, fit_time_model, pair_watch_seconds, seconds_of_watch
from prefnav.store import (
    ANSWERS,
    NPZ_ERRORS,
    POOL,
    QUERIES,
    TRAJECTORIES,
    WEIGHTS,
    MemoryFolder,
    RunFolderError,
    StudyFolder,
    StudyStore,
    belief_misfit,
    history_tag,
    lock_folder,
    read_belief,
    unlock_folder,
)
from prefnav.study_log import Answer, Query, Skip
from prefnav.trajectory import TrajectorySet
from prefnav.verdict import SIGN_CONFIDENCE

__all__ = ["AnswerError", "Estimate", "PreferenceSession", "Query", "RunFolderError", "SessionConfig"]

STOP_REASONS = stopping.STOP_REASONS  # why a study is over (see stopping)
Store = StudyStore  # where a study keeps its records and checkpoints (store.StudyStore)


REF_PAIRS = 20_000  # a large pool's typical pair: the mean watch seconds of this many pairs (fit_time_model's ref)


class AnswerError(ValueError):
    """An answer that cannot be accepted (unknown, stale or duplicate query; bad value). Nothing was written."""


@dataclass(frozen=True)
class SessionConfig:
    """A study's settings. n_queries is the fixed count of the paper, or with stop_at the budget: the study ends
    once the posterior's own expected cosine ‖E[w]‖ reaches stop_at, or after n_queries answers."""

    n_queries: int = 40
    optimizer: str = "mutual_information"  # see acquisition.OPTIMIZERS
    belief: str = "nuts"  # nuts | metropolis | reference
    batch_size: int = 1
    batch_method: str = "greedy"  # greedy | medoids
    beta: float = 1.0
    weak: bool = False  # allow "about the same" answers (threshold delta)
    delta: float = 0.5
    n_samples: int = 1000
    seed: int = 0
    scale_features: bool = True
    allow_repeats: bool = False  # ask a pair again after it was answered
    scaling: str = "terminal_max_std"  # how features are scaled for learning (features.SCALINGS)
    stop_at: float | None = None  # stop once the expected cosine ‖E[w]‖ reaches this (None: n_queries answers)
    max_appearances: int = 0  # a drive is shown in at most this many queries while other pairs remain (0: no bound)
    playback_speed: float = 2.0  # the person's time model (querying.human_time.TimeModel)
    decision_s: float = 4.0
    identify: bool = True  # learn only the weights preferences can identify (prefnav.identify); False: all d
    prior_kappa: float = 0.0  # 0: uniform on the sphere (the paper's); > 0: × Π σ(κ s_i w_i), s: the set's signs
    # "inferred": the person's β and lapse rate are sampled with w (learning.person; beta is then unused); "fixed":
    # the person answers with `beta` and never slips (the paper's model). A config.json without it reads as "fixed".
    person_model: str = "inferred"
    # every K-th query is an attention check (query_planner.check_pairs: a pair the set's declared signs decide) while
    # one remains; 0: none (the default, and the paper's protocol). A config.json without it reads as 0.
    check_every: int = 0
    # the weights whose sign the target needs settled (P >= verdict.SIGN_CONFIDENCE one way, on top of stop_at):
    # None: the set's (set_meta.settle_signs: arriving's and a crash's for the town's features); (): none. A
    # config.json without it reads as ().
    settle_signs: tuple[str, ...] | None = None
    # with stop_at, the target also needs P(cos(ŵ, w) >= stop_floor) >= verdict.SIGN_CONFIDENCE under the posterior
    # (ŵ its normalised mean): a study stops when a realised cosine below the floor is improbable, not only when the
    # mean cosine is high. None: no floor. A config.json without it reads as None.
    stop_floor: float | None = None
    # the reference belief's importance-sampling proposals (belief "reference"): fewer run faster and weigh the
    # posterior more coarsely. A config.json without it reads as 200,000.
    ref_proposals: int = BeliefConfig.ref_proposals

    def __post_init__(self) -> None:
        if self.stop_floor is not None and not 0 < self.stop_floor < 1:
            raise ValueError(f"stop_floor must be in (0, 1), got {self.stop_floor}")
        if self.settle_signs is not None:
            if isinstance(self.settle_signs, str) or not all(isinstance(n, str) and n for n in self.settle_signs):
                raise ValueError(f"settle_signs must be None or a list of feature names, got {self.settle_signs!r}")
            object.__setattr__(self, "settle_signs", tuple(self.settle_signs))
        if self.n_queries < 1:
            raise ValueError("n_queries must be >= 1")
        if self.scaling not in SCALINGS:
            raise ValueError(f"unknown scaling {self.scaling!r}; choose from {SCALINGS}")
        if self.stop_at is not None and not 0 < self.stop_at < 1:
            raise ValueError(f"stop_at must be in (0, 1), got {self.stop_at}")
        if self.max_appearances < 0:
            raise ValueError("max_appearances must be >= 0")
        self.time_model()  # validates playback_speed, decision_s
        self.planner_settings()  # validates check_every
        if self.optimizer not in acquisition.OPTIMIZERS:
            raise ValueError(f"unknown optimizer {self.optimizer!r}; choose from {acquisition.OPTIMIZERS}")
        if self.batch_method not in batch.BATCH_METHODS:
            raise ValueError(f"unknown batch method {self.batch_method!r}; choose from {batch.BATCH_METHODS}")
        if self.batch_size < 1:
            raise ValueError("batch_size must be >= 1")
        if self.weak and not self.delta > 0:
            raise ValueError("weak comparisons need delta > 0")
        self.belief_config()  # validates belief, beta, n_samples, person_model, ref_proposals

    def planner_settings(self) -> PlannerSettings:
        """How this study chooses its queries (query_planner)."""
        return PlannerSettings(seed=self.seed, batch_size=self.batch_size, batch_method=self.batch_method,
                               allow_repeats=self.allow_repeats, max_appearances=self.max_appearances,
                               check_every=self.check_every)

    def time_model(self) -> TimeModel:
        return TimeModel(playback_speed=self.playback_speed, decision_s=self.decision_s)

    def belief_config(self) -> BeliefConfig:
        return BeliefConfig(method=self.belief, beta=self.beta, delta=self.delta if self.weak else 0.0,
                            n_samples=self.n_samples, prior_kappa=self.prior_kappa, person_model=self.person_model,
                            ref_proposals=self.ref_proposals)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SessionConfig:
        return strict_from_dict(cls, d, "session config", list_known=False)


class Estimate(NamedTuple):
    names: tuple[str, ...]
    mean: np.ndarray  # normalised posterior mean on the unit sphere (scaled-feature units)
    std: np.ndarray  # per-feature posterior std of the samples
    w_raw: np.ndarray  # mean mapped to raw-feature units (for RL: r_t = w_raw · φ_t)
    n_answers: int
    expected_cosine: float  # ‖E[w]‖: the posterior's own expectation of cos(mean, w)
    sign_probability: np.ndarray  # (d,) P(sign w_i = sign of the mean's w_i)
    implied_sign_probability: np.ndarray  # (d,) P(w_i has the sign the feature definition implies; nan if none)
    # the person's rationality β and lapse rate ε (means, 90% intervals) with the inferred person model; else None
    person: person_mod.PersonEstimate | None = None


@dataclass(frozen=True)
class LearnedSpace:
    """The weights a study learns: its gauge (found on the first pool), which features the belief samples (the kept
    ones with `identify`, else all), and the sign each feature's definition implies (0: none)."""

    gauge: Gauge
    learned: np.ndarray  # (d,) bool
    implied: Mapping[str, float]  # feature name → the sign its weight must have (set_meta.implied_signs)
    names: tuple[str, ...]  # the d feature names

    def __post_init__(self) -> None:
        if self.learned.shape != (len(self.names),) or self.learned.dtype != bool:
            raise ValueError(f"learned must be a (d,) bool mask over {self.names}, got {self.learned!r}")
        if not set(self.names) <= set(self.implied):
            raise ValueError(f"the implied signs {dict(self.implied)} do not name every feature of {self.names}")

    @property
    def sign(self) -> np.ndarray:
        """The sign prior's s over the learned features."""
        return np.array([self.implied[n] for n, k in zip(self.names, self.learned, strict=True) if k], np.float32)

    def reference_samples(self, samples: np.ndarray) -> np.ndarray:
        """(M, d) samples over the learned features in the reference gauge: unit vectors, 0 on the reference
        features, each giving the same preferences as its sample (identify.Gauge.fix); else the samples."""
        if not self.learned.all():  # learned on the kept features: already that gauge, and unit vectors
            return self.gauge.expand(samples)
        if self.gauge.trivial:
            return samples
        w = self.gauge.fix(samples)
        return w / np.linalg.norm(w, axis=1, keepdims=True)

    @property
    def reference(self) -> np.ndarray:
        """(d,) bool: the reference features (weight 0 in the reference gauge, no sign); none for a trivial gauge."""
        return ~self.gauge.keep if not self.gauge.trivial else np.zeros(len(self.names), dtype=bool)

    def settle_probabilities(self, samples: np.ndarray, settle: Sequence[str]) -> np.ndarray:
        """(k,) for each of the features `settle` names but for the reference ones (weight 0, no sign): the
        posterior probability of its weight's more probable sign, from the belief's samples."""
        s = self.reference_samples(samples)
        idx = [self.names.index(n) for n in settle if not self.reference[self.names.index(n)]]
        p = np.mean(s[:, idx] > 0, axis=0)
        return np.maximum(p, 1.0 - p)

    def reference_weights(self, w_scaled: np.ndarray) -> np.ndarray:
        """A w (scaled units) in the reference gauge: a unit vector with the same preferences (w if nothing to fix)."""
        w = np.asarray(w_scaled, dtype=np.float64)
        if self.gauge.trivial:
            return w
        w = self.gauge.fix(w)
        return w / np.linalg.norm(w)

    def estimate(self, samples: np.ndarray, scaling: FeatureScaling, n_answers: int, betas: np.ndarray | None = None,
                 lapses: np.ndarray | None = None) -> Estimate:
        """The Estimate of a belief's samples (see PreferenceSession.estimate); with the inferred person model's
        per-sample betas and lapses, the person's too."""
        s = self.reference_samples(samples)
        m = s.mean(axis=0)
        mean = m / np.linalg.norm(m)
        ref = self.reference
        sign_p = np.where(ref, np.nan, np.mean(np.sign(s) == np.sign(mean), axis=0))
        implied = np.array([self.implied[name] for name in self.names], dtype=np.float64)
        implied_p = np.where((implied != 0) & ~ref, np.mean(s * implied > 0, axis=0), np.nan)
        # one person's β and ε (several people's are each their own: study_status.participant_rows)
        person = (None if betas is None or lapses is None or np.ndim(betas) != 1
                  else person_mod.estimate(betas, lapses))
        return Estimate(self.names, mean, s.std(axis=0), scaling.to_raw(mean), n_answers, float(np.linalg.norm(m)),
                        sign_p, implied_p, person)


class BeliefHistory:
    """The belief over the learned weights and its checkpoints: the prior (key fold_in(key(seed), 2^31 − 1)), one
    update per answer (key fold_in(key(seed), the answer record's seq)), each checkpointed with the answer history's
    tag, and the belief after any first n answers from the newest checkpoint that matches them."""

    def __init__(self, d: int, seed: int, config: BeliefConfig, sign: np.ndarray):
        self.d, self.config, self.sign = d, config, sign
        self.key = jax.random.key(seed)
        self.last_update_cpu_s = float("nan")  # CPU seconds of the newest update
        self._like: BeliefState | None = None  # the prior: every belief of this study has its arrays' shapes

    def prior(self) -> BeliefState:
        return belief_mod.init(self.d, jax.random.fold_in(self.key, 2**31 - 1), self.config, self.sign)

    @property
    def like(self) -> BeliefState:
        """A belief with the shapes every belief of this study has (the prior's), to check a checkpoint against."""
        if self._like is None:
            self._like = self.prior()
        return self._like

    def update(self, store: Store, state: BeliefState, answers: Sequence[Answer], data: AnswerData) -> BeliefState:
        """The belief after `answers` (data: theirs) from `state`, the one before the last of them."""
        t = time.process_time()
        state = belief_mod.update(state, make_data(data.x, data.y, self.d, self.sign, data.person, data.n_people),
                                  jax.random.fold_in(self.key, answers[-1].seq), self.config)
        self.last_update_cpu_s = time.process_time() - t
        store.save_belief(state, _tag(answers))
        return state

    def after(self, store: Store, answers: Sequence[Answer], data: AnswerData) -> BeliefState:
        """The belief after `answers` (data: theirs): the newest checkpoint k whose tag matches the first k, then
        the updates after it. A torn or foreign checkpoint is never trusted."""
        k = len(answers)
        state = None
        while k > 0:
            state = store.load_belief(k, _tag(answers[:k]), self.like)
            if state is not None:
                break
            k -= 1
        if state is None:
            state = self.prior()
        for j in range(k + 1, len(answers) + 1):
            state = self.update(store, state, answers[:j], data.first(j))
        return state

    def warm_up(self, n: int) -> None:
        """Compile the update after n answers (every path it may take)."""
        belief_mod.warm_up(self.d, n, self.config)


class _ReadOnly:
    """A study's store read without a write (`inspect`, for `prefnav check`): its records and checkpoints are read;
    a recomputed belief is not saved, and any other write is refused."""

    def __init__(self, store: Store):
        self._store = store
        self.path = store.path

    def __getattr__(self, name: str) -> Any:
        if name in ("write_config", "drop_torn_tail", "append", "write_pool_set"):
            raise AttributeError(f"a study opened to inspect it is read-only ({name})")
        return getattr(self._store, name)

    def save_belief(self, state: BeliefState, tag: str) -> bool:
        return False


def _tag(answers: Sequence[Answer]) -> str:
    return history_tag([(a.query_id, a.answer) for a in answers])


class AnswerData(NamedTuple):
    """What the belief learns from answers: per answer its pair's feature difference φ_a − φ_b and the answer, and
    who gave it (an index into `people`, the participants in the order of their first standing answer; None when
    one person gave them all)."""

    x: np.ndarray
    y: np.ndarray
    person: np.ndarray | None = None
    people: tuple[str | None, ...] = (None,)

    @property
    def n_people(self) -> int:
        return len(self.people)

    def first(self, j: int) -> AnswerData:
        """The data of the first j answers (the people among them only)."""
        if self.person is None:
            return AnswerData(self.x[:j], self.y[:j])
        idx = self.person[:j]
        n = int(idx.max()) + 1 if j else 1  # first-appearance order: the first j name people 0..n−1
        return AnswerData(self.x[:j], self.y[:j], idx if n > 1 else None, self.people[:n])


def _answer_data(phi: np.ndarray, log: study_log.StudyLog, answers: Sequence[Answer]) -> AnswerData:
    """The AnswerData of the answers (phi: per drive, in learning units)."""
    a = np.array([log.asked[r.query_id].a for r in answers], int)
    b = np.array([log.asked[r.query_id].b for r in answers], int)
    who = [log.asked_to.get(r.query_id) for r in answers]
    people = tuple(dict.fromkeys(who)) or (None,)
    x, y = phi[a] - phi[b], np.array([r.answer for r in answers], np.float64)
    if len(people) == 1:
        return AnswerData(x, y, None, people)
    order = {p: i for i, p in enumerate(people)}
    return AnswerData(x, y, np.array([order[p] for p in who], np.int32), people)


def _check_growth(n_answered: int, budget: int, min_answers: int, optimizer: str | None) -> None:
    """ValueError for a growth that names an unknown optimizer, or whose budget leaves fewer than min_answers."""
    if optimizer is not None and optimizer not in acquisition.OPTIMIZERS:
        raise ValueError(f"unknown optimizer {optimizer!r}; choose from {acquisition.OPTIMIZERS}")
    if budget < n_answered + min_answers or min_answers < 0:
        raise ValueError(f"budget {budget} leaves fewer than min_answers {min_answers} answers after the "
                         f"{n_answered} given")


def study_scaling(phi: np.ndarray, config: SessionConfig) -> FeatureScaling:
    """The feature scaling a study with `config` fits on its first pool's features `phi` (create; check compares)."""
    return fit_scaling(phi, config.scaling) if config.scale_features else identity_scaling(phi.shape[1])


def _checked_scaling(trajset: TrajectorySet, config: SessionConfig) -> FeatureScaling:
    """The feature scaling a new study learns on; ValueError for a set no answer could learn from."""
    if trajset.n < 2:
        raise ValueError("a study needs at least two trajectories")
    if not np.any(np.ptp(trajset.phi, axis=0) > 0):
        raise ValueError("the trajectories do not differ in any feature: no answer could tell them apart")
    scaling = study_scaling(trajset.phi, config)
    if not np.all(np.isfinite(scaling.scale)):
        bad = [n for n, v in zip(trajset.feature_names, scaling.scale, strict=True) if not np.isfinite(v)]
        raise ValueError(f"features {bad} have values too large to scale (their spread overflows)")
    return scaling


def _config_json(trajset: TrajectorySet, config: SessionConfig, scaling: FeatureScaling) -> dict[str, Any]:
    """config.json of a new study."""
    return {
        "prefnav_version": __version__,
        "kind": "preference_session",
        "session": config.to_dict(),
        "feature_names": list(trajset.feature_names),
        "n_trajectories": trajset.n,
        "trajectories_fingerprint": trajset.fingerprint(),
        "scale": scaling.scale.tolist(),
    }


def _study_parts(folder: StudyFolder, cfg: dict[str, Any]
                 ) -> tuple[TrajectorySet, SessionConfig, FeatureScaling, tuple[dict[str, Any], ...]]:
    """(pool, config, scaling, growth records) of the study in folder, checked against its config.json."""
    if cfg.get("kind") != "preference_session":
        raise RunFolderError(f"{folder.path}/config.json is not a preference session")
    try:
        # a study made before `identify` and `scaling` existed learned every weight on std-scaled features:
        # it resumes as it was made
        # (and one made before the person model, attention checks and settled signs resumes with none of them)
        config = SessionConfig.from_dict({"identify": False, "scaling": "std", "person_model": "fixed",
                                          "check_every": 0, "settle_signs": (), "stop_floor": None,
                                          **cfg["session"]})
        scale = np.asarray(cfg["scale"], np.float64)
    except (KeyError, TypeError, ValueError) as exc:
        raise RunFolderError(f"{folder.path}: cannot resume: {exc}") from exc
    try:
        trajset = TrajectorySet.load(folder.path / TRAJECTORIES)
    except NPZ_ERRORS as exc:  # TrajectoryFileError is a ValueError
        raise RunFolderError(f"{folder.path}: cannot resume: {TRAJECTORIES} cannot be read: "
                             f"{' '.join(str(exc).split())}") from exc
    if trajset.fingerprint() != cfg.get("trajectories_fingerprint"):
        raise RunFolderError(f"{folder.path}: trajectories.npz does not match config.json (changed on disk?)")
    if scale.shape != (trajset.d,) or not np.all(scale > 0):
        raise RunFolderError(f"{folder.path}: feature scale in config.json does not fit {trajset.d} features")
    trajset, pool = study_log.grown_pool(folder, trajset, tuple(acquisition.OPTIMIZERS))
    return trajset, config, FeatureScaling(scale), pool


class StudyState:
    """What a study says now, read from its pool, its log and its belief; nothing here writes. PreferenceSession
    adds the run folder and every change (ask, tell, skip, undo, go_on, finish, grow)."""

    def __init__(self, trajset: TrajectorySet, config: SessionConfig, scaling: FeatureScaling,
                 pool: tuple[dict[str, Any], ...] = ()):
        self.config = config
        self.scaling = scaling
        self._bcfg = config.belief_config()
        self._planner = config.planner_settings()
        # scaling and gauge belong to the study's first pool: drives added later (grow) are measured in its units
        self.first_pool_n = trajset.n - sum(int(r["n_added"]) for r in pool)  # drives before any growth
        names = tuple(trajset.feature_names)
        self.gauge = find_gauge(scaling.apply(trajset.phi[:self.first_pool_n]), names)
        # the belief lives on the unit sphere over the learned features (all of them without `identify`)
        self._space = LearnedSpace(self.gauge, self.gauge.keep if config.identify else np.ones(trajset.d, dtype=bool),
                                   set_meta.implied_signs(trajset.meta, trajset.feature_names), names)
        # the weights whose sign the target needs settled
        self.settle_names = (config.settle_signs if config.settle_signs is not None
                             else set_meta.settle_signs(trajset.meta, names))
        unknown = [n for n in self.settle_names if n not in names]
        if unknown:
            raise ValueError(f"settle_signs names {unknown}, not features of the set ({', '.join(names)})")
        self.time_model = config.time_model()
        self._pool = list(pool)  # pool.jsonl: one record per growth of the pool
        self._set_pool(trajset)
        # what the logs say: asked queries, answers, skips, seq, continue / finish (grown_at: the newest growth's seq)
        self._log = study_log.StudyLog(grown_at=int(pool[-1].get("seq", 0)) if pool else 0)
        self._beliefs = BeliefHistory(self.d_learned, config.seed, self._bcfg, self._space.sign)
        self._belief: BeliefState = self._beliefs.prior()
        self._ecos: tuple[BeliefState, float] | None = None  # expected_cosine of the belief it was computed for
        self._settled: tuple[BeliefState, bool] | None = None  # settled() of the belief it was computed for
        self._rows: tuple[Any, list[dict[str, Any]]] | None = None  # participant_rows and what they were made of

    def _set_pool(self, trajset: TrajectorySet) -> None:
        """The drives queries are drawn from, and everything computed per drive or pair."""
        self.trajset = trajset
        self._phi_scaled = self.scaling.apply(trajset.phi)
        self._phi_learn = self._phi_scaled[:, self._space.learned]
        # a large pool (more than the planner's exact_below pairs) holds nothing per pair: its pairs' seconds are
        # computed for the pairs a round scores or a log names (_watch_s), from the packed crawl masks
        large = not self._planner.all_pairs_fit(trajset.n)
        self._crawl = CrawlBits.of(trajset, self.time_model) if large else None
        self._ref_watch: float | None = None  # a large pool's typical pair's watch seconds (_ref_watch_s)
        self._pairs = None if large else acquisition.all_pairs(trajset.n)
        self._pair_x = None if large else acquisition.pair_differences(self._phi_learn, self._pairs)
        # attention checks: the pairs the declared signs decide, {(low, high): the better drive}
        self._checks = (query_planner.check_pairs(trajset.phi, [self._space.implied[n] for n in self._space.names],
                                                  trajset.meta) if self.config.check_every else {})
        # simulated clip seconds per pair
        self._pair_watch_s = None if large else pair_watch_seconds(trajset, self._pairs, self.time_model)
        # modelled human seconds per pair (the configured person)
        self._pair_s = None if large else seconds_of_watch(self._pair_watch_s, self.time_model, len(self._pairs))

    def _watch_s(self, pairs: Sequence[tuple[int, int]] | np.ndarray) -> np.ndarray | None:
        """(K,) simulated clip seconds of the (K, 2) pairs (pair_watch_seconds' numbers); None for a set without
        per-step speeds."""
        pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        if self._pairs is not None:
            if self._pair_watch_s is None:
                return None
            n = self.trajset.n
            return self._pair_watch_s[[query_planner.pair_index(int(a), int(b), n) for a, b in pairs]]
        return None if self._crawl is None else self._crawl.watch_seconds(np.sort(pairs, axis=1), self.time_model)

    def _ref_watch_s(self) -> float:
        """The watch seconds of a typical pair of the pool, fit_time_model's reference: the mean over all pairs,
        or for a large pool over REF_PAIRS pairs drawn with a fixed seed (a reopened study finds the same)."""
        if self._pairs is not None:
            watch = self._pair_watch_s
            return float(watch.mean()) if watch is not None and len(watch) else 0.0
        if self._ref_watch is None:
            sample = candidates.random_pairs(self.trajset.n, REF_PAIRS, np.random.default_rng(0))
            watch = self._watch_s(sample)
            self._ref_watch = float(watch.mean()) if watch is not None else 0.0
        return self._ref_watch

    @property
    def d_learned(self) -> int:
        """How many weights the belief samples (the identifiable ones, or all d without `identify`)."""
        return int(self._space.learned.sum())

    def reference_samples(self, belief: BeliefState | None = None) -> np.ndarray:
        """(M, d) belief samples in the reference gauge: unit vectors, 0 on the reference features, each giving
        the same preferences as its sample (identify.Gauge.fix). With nothing to fix, the samples themselves."""
        return self._space.reference_samples((belief if belief is not None else self._belief).samples)

    def reference_weights(self, w_scaled: np.ndarray) -> np.ndarray:
        """A person's w (scaled units) in the reference gauge (a unit vector with the same preferences; w itself when
        there is nothing to fix)."""
        return self._space.reference_weights(w_scaled)

    def learned_to_weights(self, w_learned: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A unit w over the learned features (answer_data's units) as (w_scaled in the reference gauge over all d
        features, w_raw): what weights.json writes."""
        w = self._space.reference_samples(np.asarray(w_learned, np.float64).reshape(1, -1))[0]
        w = w / np.linalg.norm(w)
        return w, self.scaling.to_raw(w)

    def person_weights(self, w_scaled: np.ndarray) -> np.ndarray:
        """The w a simulated person of this study answers with: the same preferences as w_scaled, with β = 1 in
        the weights this session learns (the reference gauge with `identify`, w_scaled itself without)."""
        return self.reference_weights(w_scaled) if self.config.identify else np.asarray(w_scaled, np.float64)

    @property
    def belief(self) -> BeliefState:
        return self._belief

    @property
    def n_answered(self) -> int:
        return len(self._log.answers)

    @property
    def n_queries(self) -> int:
        """The answer budget: the config's, or the newest growth's (which raised it for its new drives)."""
        return int(self._pool[-1]["budget"]) if self._pool else self.config.n_queries

    @property
    def pool_rounds(self) -> tuple[dict[str, Any], ...]:
        """One record per growth of the pool (round, n_before, n_added, budget, min_answers, n_answered, ...)."""
        return tuple(dict(r) for r in self._pool)

    @property
    def optimizer(self) -> str:
        """The query optimizer that chooses the next pairs: the newest growth's, where one named it, else the
        config's."""
        named = [r["optimizer"] for r in self._pool if r.get("optimizer")]
        return named[-1] if named else self.config.optimizer

    @property
    def stopping_rule(self) -> stopping.StoppingRule:
        """The stopping rule in force: stop_at, the budget and the newest growth's min_answers."""
        return stopping.StoppingRule.of(self.config.stop_at, self.config.n_queries, self._pool)

    @property
    def done(self) -> bool:
        return self.stopped_because is not None

    @property
    def stopped_because(self) -> str | None:
        """Why the study is over (stopping.STOP_REASONS), or None while it goes on."""
        return stopping.stopped_because(
            self.stopping_rule, self.n_answered, continued=self._log.continued, finished=self._log.finished,
            expected_cosine=lambda: self.expected_cosine, settled=self.settled,
            exhausted=lambda: (len(query_planner.skipped_pairs(self._log.asked, self._log.skips))
                               >= candidates.n_pairs(self.trajset.n)))

    @property
    def target_met(self) -> bool:
        """Whether the stopping rule holds now: the expected cosine is at stop_at or above and the signs to settle
        are settled (False without stop_at)."""
        return stopping.target_met(self.stopping_rule, self.n_answered, lambda: self.expected_cosine, self.settled)

    def settle_probabilities(self, belief: BeliefState | None = None) -> np.ndarray:
        """Per weight whose sign the target needs settled (settle_names, but a reference one), the probability of
        its more probable sign under the belief (the current one by default)."""
        return self._space.settle_probabilities((belief if belief is not None else self._belief).samples,
                                                self.settle_names)

    def signs_settled(self, belief: BeliefState | None = None) -> bool:
        """Whether every sign the target needs settled is, to verdict.SIGN_CONFIDENCE."""
        return bool(np.all(self.settle_probabilities(belief) >= SIGN_CONFIDENCE))

    def floor_probability(self, belief: BeliefState | None = None) -> float | None:
        """P(cos(ŵ, w) >= stop_floor) under the belief (ŵ its normalised mean, reference gauge); None without a
        floor."""
        if self.config.stop_floor is None:
            return None
        r = self.reference_samples(belief)
        m = r.mean(axis=0)
        cos = r @ (m / np.linalg.norm(m)) / np.linalg.norm(r, axis=1)
        return float(np.mean(cos >= self.config.stop_floor))

    def settled(self, belief: BeliefState | None = None) -> bool:
        """Whether the target's conditions beside the expected cosine hold: the signs to settle are settled and
        the cosine floor (if any) is held with probability verdict.SIGN_CONFIDENCE. Computed once per belief (done,
        ask and the page's state all read it through the stopping rule)."""
        belief = belief if belief is not None else self._belief
        cached = self._settled
        if cached is None or cached[0] is not belief:
            floor = self.floor_probability(belief)
            cached = self._settled = (belief, self.signs_settled(belief)
                                      and (floor is None or floor >= SIGN_CONFIDENCE))
        return cached[1]

    @property
    def can_continue(self) -> bool:
        """Whether the person may go on answering past the target now (`go_on`): it stopped the study, budget left."""
        return stopping.can_continue(self.stopping_rule, self.stopped_because, self.n_answered)

    @property
    def can_finish(self) -> bool:
        """Whether the person may end the study now (`finish`): they went on past its target and it is not over."""
        return stopping.can_finish(self._log.continued, self.done)

    @property
    def more_answers(self) -> int | None:
        """About how many more answers the target needs (stopping.more_answers; None without one or too early)."""
        floor = self.floor_probability()
        return stopping.more_answers(self.n_answered, self.expected_cosine, self.config.stop_at, self.n_queries,
                                     self.settle_probabilities().tolist() + ([] if floor is None else [floor]),
                                     SIGN_CONFIDENCE)

    @property
    def expected_cosine(self) -> float:
        """‖E[w]‖ over the belief samples (reference gauge): for unit w, the expected cosine of the normalised
        mean with w. Computed once per belief (done, ask and the stopping rule all read it)."""
        cached = self._ecos
        if cached is None or cached[0] is not self._belief:
            cached = self._ecos = (self._belief, float(np.linalg.norm(self.reference_samples().mean(axis=0))))
        return cached[1]

    def modelled_seconds(self, q: Query) -> float:
        """The time model's seconds for a person to watch and answer query q."""
        if self._pair_s is None:  # a large pool: this pair's seconds alone
            return float(seconds_of_watch(self._watch_s([(q.a, q.b)]), self.time_model, 1)[0])
        return float(self._pair_s[query_planner.pair_index(q.a, q.b, self.trajset.n)])

    def _timed(self) -> tuple[list[tuple[int, int]], np.ndarray]:
        """The pairs (a, b) and measured seconds of the standing answers and skips the page timed, in log order."""
        shown = [a for a in (*self._log.answers, *self._log.skips) if a.seconds is not None]
        pairs = [(self._log.asked[a.query_id].a, self._log.asked[a.query_id].b) for a in shown]
        # to the millisecond, as answers.jsonl keeps them: a reopened study fits the same numbers
        return pairs, np.array([round(a.seconds, 3) for a in shown], dtype=np.float64)

    def time_model_fitted(self) -> TimeModel:
        """The person's own pace: the time model fitted to the seconds the page measured on their answers and skips
        (human_time.fit_time_model, shrunk toward the configured model); the configured model itself while
        nothing was measured (a simulated person, the bench). A function of the logs that stand, so a reopened
        study gives the same."""
        pairs, seconds = self._timed()
        if not pairs:
            return self.time_model
        return fit_time_model(self._watch_s(pairs), seconds, self.time_model, self._ref_watch_s())

    def _rate_pair_s(self) -> np.ndarray:
        """(Q,) the seconds information_rate divides by: the fitted person's (the configured ones, unchanged, while
        nothing was measured)."""
        model = self.time_model_fitted()
        if model is self.time_model:
            return self._pair_s
        return seconds_of_watch(self._pair_watch_s, model, len(self._pairs))

    def _rate_cost(self) -> candidates.CostFn:
        """A large pool's information_rate cost: (K, 2) pairs → (K,) the fitted person's seconds (_rate_pair_s for
        the pairs a round scores)."""
        model = self.time_model_fitted()
        return lambda pairs: seconds_of_watch(self._watch_s(pairs), model, len(pairs))

    def pace_detail(self) -> dict[str, float]:
        """The fitted pace for weights.json's human_seconds_detail: {} while nothing was measured."""
        if not self._timed()[0]:
            return {}
        m = self.time_model_fitted()
        return {"pace_playback_speed": float(m.playback_speed), "pace_decision_s": float(m.decision_s)}

    def human_seconds(self) -> dict[str, float | int]:
        """Seconds the answers took: measured where the page measured them, else modelled."""
        shown = [*self._log.answers, *self._log.skips]  # a skipped query took the person's time too
        measured = [a.seconds for a in shown if a.seconds is not None]
        modelled = [self.modelled_seconds(self._log.asked[a.query_id]) for a in shown if a.seconds is None]
        return {"total_s": float(sum(measured) + sum(modelled)), "measured_s": float(sum(measured)),
                "n_measured": len(measured), "modelled_s": float(sum(modelled)), "n_modelled": len(modelled),
                "n_skipped": len(self._log.skips)}

    @property
    def answers_seq(self) -> int:
        """The next answers.jsonl sequence number: it changes with every record (a cache key for what the logs say)."""
        return self._log.seq

    def answered_by(self) -> list[str | None]:
        """Who gave each standing answer, in order (None: the one person of a study without participants)."""
        return [self._log.asked_to.get(a.query_id) for a in self._log.answers]

    def asked_to_names(self) -> list[str]:
        """Everyone a query was asked to, in the order of their first query."""
        return list(dict.fromkeys(self._log.asked_to.values()))

    def asked_to_ids(self, participant: str | None) -> list[int]:
        """The ids of the queries asked to `participant`."""
        return [qid for qid in self._log.asked if self._log.asked_to.get(qid) == participant]

    def shown_by(self, participant: str | None) -> list[Answer | Skip]:
        """`participant`'s standing answers and skips, in log order."""
        return sorted((a for a in (*self._log.answers, *self._log.skips)
                       if self._log.asked_to.get(a.query_id) == participant), key=lambda a: a.seq)

    @property
    def belief_config(self) -> BeliefConfig:
        return self._bcfg

    @property
    def learned_mask(self) -> np.ndarray:
        """(d,) bool: the features the belief samples (learning units: answer_data's x columns)."""
        return self._space.learned.copy()

    @property
    def queries(self) -> tuple[Query, ...]:
        """Every query asked, in the order asked (answered, skipped or pending)."""
        return tuple(self._log.asked.values())

    @property
    def answers(self) -> list[tuple[Query, int]]:
        return [(self._log.asked[a.query_id], a.answer) for a in self._log.answers]

    def pending(self, participant: str | None | EllipsisType = None) -> list[Query]:
        """`participant`'s pending queries (None: the one person of a study without participants; ...: everyone's)."""
        return study_log.pending(self._log, participant)

    def allowed_answers(self) -> tuple[int, ...]:
        return (1, -1, 0) if self.config.weak else (1, -1)

    def attention_checks(self) -> query_planner.AttentionChecks:
        """The attention checks so far by query id: asked, answered, passed (the better drive chosen), failed."""
        return query_planner.check_results(self._log.checks, self._log.asked,
                                           [(a.query_id, a.answer) for a in self._log.answers], self._checks)

    def _attention_record(self) -> dict[str, Any] | None:
        """weights.json's attention_checks (None with checks off), with one phrase per failed check."""
        if not self.config.check_every:
            return None
        c = self.attention_checks()
        outcomes = tuple(self.trajset.outcomes) or ("",) * self.trajset.n
        failures = []
        for qid in c.failed:
            q = self._log.asked[qid]
            better = self._checks[(min(q.a, q.b), max(q.a, q.b))]
            worse = q.a if better == q.b else q.b
            failures.append(weights_file.check_failure(outcomes[worse], outcomes[better], qid))
        return {"every": self.config.check_every, "asked": list(c.asked), "answered": list(c.answered),
                "passed": list(c.passed), "failed": list(c.failed), "failures": failures}

    @property
    def n_skipped(self) -> int:
        """Queries the person could not tell ("can't tell"): shown, never asked again, no information."""
        return len(self._log.skips)

    @property
    def continued(self) -> bool:
        """Whether the person chose to go on answering past the stopping target."""
        return self._log.continued


def _torn_tails(folder: StudyFolder, good: Mapping[str, int]) -> dict[str, bytes]:
    """The torn last line (never acknowledged) of each log, pool.jsonl included, by log name: what opening the study
    cuts. Nothing for a log that ends in a complete line."""
    torn = {}
    for name, n in {**good, POOL: folder.events(POOL)[1]}.items():
        p = folder.path / name
        if p.is_file() and p.stat().st_size > n:
            with open(p, "rb") as f:
                f.seek(n)
                torn[name] = f.read()
    return torn


class PreferenceSession(StudyState):
    """Use `create` or `open`; the constructor is internal."""

    # what `open` cut: the torn last line of each log that had one (log name → its bytes, never acknowledged)
    dropped_tails: Mapping[str, bytes] = MappingProxyType({})

    def dropped_warnings(self) -> list[str]:
        """One warning line per torn last line `open` cut (a crash mid-append, so never acknowledged): which log,
        how many bytes and how they began, and what the study holds now. Empty when nothing was cut."""
        lines = []
        for name, data in self.dropped_tails.items():
            text = data.decode(errors="replace")
            shown = text if len(text) <= 60 else text[:57] + "..."
            lines.append(f"warning: {name} ended in a torn line ({len(data)} bytes, never acknowledged: {shown!r}); "
                         f"it was dropped: the study holds {self.n_answered} answers")
        return lines

    def __init__(self, folder: Store, trajset: TrajectorySet, config: SessionConfig, scaling: FeatureScaling,
                 lock: tuple[int, int] | None = None, pool: tuple[dict[str, Any], ...] = ()):
        self.folder = folder
        super().__init__(trajset, config, scaling, pool)
        self.last_select_cpu_s = float("nan")  # CPU seconds of the newest round's choice
        # last: a constructor that raised must not leave a finalizer to give back a lock its caller still holds
        self._finalizer = weakref.finalize(self, unlock_folder, lock) if lock is not None else (lambda: None)

    @classmethod
    def create(cls, run_dir: str | Path, trajset: TrajectorySet, config: SessionConfig,
               extra_files: Callable[[PreferenceSession], dict[str, Any]] | None = None) -> PreferenceSession:
        """A new study in run_dir, made whole in a temporary folder beside it and renamed into place, so a kill
        leaves either no study or a complete one. `extra_files(session)` → {name: JSON} are written with it
        (e.g. the simulated person's study.json). A run_dir holding any study file is refused."""
        folder = StudyFolder(run_dir)
        study_log.refuse_occupied(folder)
        scaling = _checked_scaling(trajset, config)

        def build(staging: StudyFolder, lock: tuple[int, int]) -> PreferenceSession:
            trajset.save(staging.path / TRAJECTORIES)
            staging.write_config(_config_json(trajset, config, scaling))
            return cls(staging, trajset, config, scaling, lock)

        session = study_log.staged(folder, build, extra_files or (lambda _: {}), PreferenceSession.close)
        session.folder = folder
        return session

    @classmethod
    def in_memory(cls, trajset: TrajectorySet, config: SessionConfig | None = None) -> PreferenceSession:
        """A study kept in memory (store.MemoryFolder): the same ask/tell/undo, belief and results as one in a run
        folder, and the same answers for the same seed, but nothing written; `write_weights` needs a path."""
        config = config if config is not None else SessionConfig()
        scaling = _checked_scaling(trajset, config)
        folder = MemoryFolder()
        folder.write_config(_config_json(trajset, config, scaling))
        return cls(folder, trajset, config, scaling)

    @classmethod
    def open(cls, run_dir: str | Path) -> PreferenceSession:
        """The study in run_dir, its logs replayed (a torn last line cut) and its belief restored; it holds the
        folder's writer lock until `close`."""
        folder = StudyFolder(run_dir)
        cfg = folder.read_config()
        lock = lock_folder(folder.path)
        try:
            trajset, config, scaling, pool = _study_parts(folder, cfg)
            session = cls(folder, trajset, config, scaling, lock, pool)
        except BaseException:
            unlock_folder(lock)
            raise
        try:
            good = session._replay_logs()
            session._check_continues()
            session.dropped_tails = _torn_tails(folder, good)  # what the cut below drops, for the commands to say
            study_log.drop_torn_tails(folder, good)  # a torn last line was never acknowledged: cut it
            session._belief = session.belief_after(session.n_answered)
        except BaseException:
            session.close()  # gives back this open's hold of the lock, once
            raise
        return session

    @classmethod
    def inspect(cls, run_dir: str | Path) -> tuple[PreferenceSession, dict[str, int]]:
        """Read a study without writing anything or taking its lock (for `prefnav check`): the session with its
        logs replayed and validated and its belief restored (from the checkpoints that fit, the rest recomputed and
        not saved), and the torn bytes at the end of each log. The session cannot write."""
        folder = StudyFolder(run_dir)
        trajset, config, scaling, pool = _study_parts(folder, folder.read_config())
        session = cls(_ReadOnly(folder), trajset, config, scaling, None, pool)
        torn = study_log.torn_bytes(folder, session._replay_logs())
        session._check_continues()
        session._belief = session.belief_after(session.n_answered)
        return session, torn

    def _replay_logs(self) -> dict[str, int]:
        """Replay and validate the logs into this session (nothing written); the good bytes of each log."""
        self._log, good = study_log.read_logs(self.folder, self._log, self.trajset.n, self.allowed_answers(),
                                              self.config.stop_at is not None, self._pool, self.config.n_queries)
        for qid in sorted(self._log.checks):  # only a check pair is asked as an attention check
            q = self._log.asked[qid]
            if (min(q.a, q.b), max(q.a, q.b)) not in self._checks:
                raise RunFolderError(f"{QUERIES}: query {qid} is marked as an attention check, but its pair is not "
                                     f"one of this study's (check_every {self.config.check_every})")
        return good

    def _check_continues(self) -> None:
        """RunFolderError for a continue record written where the session would not write one: the study had not
        stopped at its target (the expected cosine of the belief after the answers that stood then, with the
        stopping rule of that time) or its budget was spent."""
        for seq, answers in self._log.continues:
            rule = stopping.StoppingRule.of(self.config.stop_at, self.config.n_queries,
                                            [g for g in self._pool if g["seq"] <= seq])
            n = len(answers)
            if n >= rule.budget:
                raise RunFolderError(f"{ANSWERS}: the continue record with seq {seq} goes on after the budget of "
                                     f"{rule.budget} answers was spent")
            ecos, settled = float("nan"), False
            if stopping.target_met(rule, n, lambda: 1.0):  # the rest of the rule holds: the belief's cosine
                belief = self._beliefs.after(self.folder, answers, _answer_data(self._phi_learn, self._log, answers))
                ecos = float(np.linalg.norm(self.reference_samples(belief).mean(axis=0)))
                settled = self.settled(belief)
            if not stopping.target_met(rule, n, lambda: ecos, lambda: settled):  # noqa: B023 (called here)
                raise RunFolderError(f"{ANSWERS}: the continue record with seq {seq} goes on past a target the study "
                                     f"had not met (after {n} answers: expected cosine {ecos:.4f}, stop_at "
                                     f"{rule.stop_at}, signs of {', '.join(self.settle_names) or 'none'} settled "
                                     f"and floor held: {settled}, {rule.min_answers} answer(s) needed since the "
                                     "last growth)")

    def checkpoint_problem(self, path: str | Path) -> str | None:
        """Why the checkpoint file at `path` (checkpoints/belief-NNNNN.npz) cannot be trusted by this study: it is
        unreadable, or its arrays do not have this study's shapes (store.belief_misfit); None when it can (whether
        it belongs to the answers is its tag's business)."""
        path = Path(path)
        try:
            n = int(path.name.removeprefix("belief-").removesuffix(".npz"))
            state, _ = read_belief(path)
        except NPZ_ERRORS as exc:
            return f"unreadable ({' '.join(str(exc).split())})"
        return belief_misfit(state, n, self._beliefs.like)

    def close(self) -> None:
        """Give back the folder's writer lock (also done when the session is garbage-collected)."""
        self._finalizer()

    @property
    def run_dir(self) -> Path | None:
        """The study's run folder (None for a study in memory)."""
        return self.folder.path

    def belief_after(self, n: int) -> BeliefState:
        """The belief after the first n answers: the newest checkpoint k ≤ n whose tag matches the first k answers,
        then the updates after it (each checkpointed); a torn or foreign checkpoint is never trusted. ValueError for
        an n outside 0..n_answered."""
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or not 0 <= n <= self.n_answered:
            raise ValueError(f"n must be an answer count in 0..{self.n_answered}, got {n!r}")
        answers = self._log.answers[:n]
        return self._beliefs.after(self.folder, answers, _answer_data(self._phi_learn, self._log, answers))

    def warm_up(self) -> None:
        """Compile the belief update (every path it may take) for the next answer, so that answer is fast.

        Pure: touches neither the session nor its folder, so callers may run it outside their lock."""
        self._beliefs.warm_up(self.n_answered + 1)

    @property
    def last_update_cpu_s(self) -> float:
        """CPU seconds of the newest belief update (nan before one)."""
        return self._beliefs.last_update_cpu_s

    def grow(self, drives: TrajectorySet | None, *, budget: int, min_answers: int = 1,
             note: dict[str, Any] | None = None, optimizer: str | None = None) -> dict[str, Any]:
        """Add drives to the pool (their indices follow the pool's): queries may pair any drives from now on. The
        study reopens; it ends at `budget` answers in all, or at its target once `min_answers` answers followed
        this growth. Scaling and gauge stay the first pool's. The drives' file is written before its pool.jsonl
        record, so a kill leaves the growth whole or absent. ValueError for drives of another world.
        `drives=None` only sets the budget (more answers on the pool as it is). `optimizer`: the query optimizer
        from now on (None: the one in use)."""
        _check_growth(self.n_answered, budget, min_answers, optimizer)
        pool = self.trajset.concat(drives) if drives is not None else self.trajset  # the world check first
        k = len(self._pool) + 1
        if drives is not None:
            self.folder.write_pool_set(study_log.pool_file(k), drives)
        rec = study_log.growth_record(k, drives, n_before=self.trajset.n, budget=budget, min_answers=min_answers,
                                      n_answered=self.n_answered, seq=self._log.seq, note=note, optimizer=optimizer)
        self.folder.append(POOL, rec)
        self._pool.append(rec)
        self._set_pool(pool)
        self._log = study_log.grown(self._log)
        return dict(rec)

    def ask(self, participant: str | None = None) -> Query | None:
        """The next query for `participant` to answer (the same one until it is answered; None: the one person of a
        study without participants); None when the study is done. Each participant has their own pending queries;
        a new round is chosen from the pooled belief with that person's own β and lapse rate, among the pairs no one
        has pending (query_planner: a pair asked is not asked again while others remain)."""
        if self.done:
            return None
        pending = self.pending(participant)
        if not pending:
            pending = self._new_round(participant)
        return pending[0]

    def person_model_of(self, participant: str | None, belief: BeliefState | None = None
                        ) -> tuple[float | np.ndarray, np.ndarray | None]:
        """(β, ε) the query scores use for `participant`: the fixed model's β and no lapses, or per belief sample
        the person's own β and ε (a participant with no standing answer yet: draws from the person prior, the same
        for the same name and seed)."""
        st = belief if belief is not None else self._belief
        if st.betas is None:
            return self.config.beta, st.lapses
        people = self.people
        if np.ndim(st.betas) == 1:  # one person in the belief: theirs, or before any answer the prior's
            if not people or people == (participant,):
                return st.betas, st.lapses
        elif participant in people:
            k = people.index(participant)
            return st.betas[:, k], st.lapses[:, k]
        key = jax.random.fold_in(jax.random.key(self.config.seed), zlib.crc32((participant or "").encode()) >> 1)
        extra = person_mod.draw_extra(key, len(st.samples), self._bcfg)
        return np.exp(extra[:, 0]), 1.0 / (1.0 + np.exp(-extra[:, 1]))

    @property
    def people(self) -> tuple[str | None, ...]:
        """Who gave the standing answers, in the order of their first one (the belief's person index); () before
        any."""
        return tuple(dict.fromkeys(self.answered_by()))

    def _new_round(self, participant: str | None = None) -> list[Query]:
        """The queries of a new round for `participant` (query_planner.new_round), each appended to queries.jsonl."""
        b = query_planner.round_size(self.config.batch_size, self.n_queries, self.n_answered)
        st = self._belief  # the inferred person model scores with each sample's own β and lapse rate
        beta, lapses = self.person_model_of(participant, st)
        round_no = len(self._log.asked)
        own = None if participant is None else len(self.asked_to_ids(participant))  # their own every K-th: a check
        if self._pairs is None:  # a large pool: candidates.choose_pairs, nothing per pair of the pool
            t = time.process_time()
            queries, checks = query_planner.plan_large_round(
                self._phi_learn, st.samples, beta, self._bcfg.delta, lapses, self._rate_cost(), self.optimizer,
                self._planner, self._log.asked, self.pending(...), self._log.skips, b, self._checks, own)
        else:
            pool = acquisition.Candidates(st.samples, self._phi_learn, self._pairs, self._pair_x, beta,
                                          self._bcfg.delta, self._rate_pair_s(), lapses)
            t = time.process_time()
            queries, checks = query_planner.plan_round(pool, self.optimizer, self._planner, self._log.asked,
                                                       self.pending(...), self._log.skips, b, self._checks, own)
        self.last_select_cpu_s = time.process_time() - t
        for q in queries:
            self.folder.append(QUERIES, study_log.query_record(q, round_no, q.id in checks, participant))
            self._log = study_log.with_query(self._log, q, q.id in checks, participant)
        return queries

    def _check_pending(self, query_id: Any, seconds: Any, participant: str | None) -> Query:
        """The pending query query_id names, asked to `participant`; AnswerError if it is not one (nothing
        written)."""
        refusal = study_log.pending_refusal(self._log, query_id, seconds)
        if refusal is not None:
            raise AnswerError(refusal)
        if self.done:
            raise AnswerError("the study is complete")
        owner = self._log.asked_to.get(int(query_id))
        if owner != participant:
            raise AnswerError(f"query {query_id} was asked to {owner or 'the study’s one person'}, not to "
                              f"{participant or 'the study’s one person'}")
        return self._log.asked[int(query_id)]

    def tell(self, query_id: int, answer: int, seconds: float | None = None, participant: str | None = None) -> None:
        """Record `participant`'s answer to their pending query and update the belief. AnswerError (nothing written)
        if invalid.

        `seconds`: how long the person took on this query, as measured by the page (stored beside the answer)."""
        if isinstance(answer, bool) or not isinstance(answer, int | np.integer) or answer not in self.allowed_answers():
            raise AnswerError(f"answer must be one of {self.allowed_answers()} (+1: A, -1: B"
                              f"{', 0: about the same' if self.config.weak else ''}), got {answer!r}")
        q = self._check_pending(query_id, seconds, participant)
        rec = Answer(q.id, int(answer), self._log.seq, None if seconds is None else float(seconds))
        self.folder.append(ANSWERS, study_log.answer_record(rec, q, participant))
        self._log = study_log.answered(self._log, rec)
        answers = self._log.answers
        self._belief = self._beliefs.update(self.folder, self._belief, answers,
                                            _answer_data(self._phi_learn, self._log, answers))

    def skip(self, query_id: int, seconds: float | None = None, participant: str | None = None) -> None:
        """"Can't tell": record that the pending query was shown and not answered. Its pair is never asked again and
        the belief learns nothing from it; it does not count toward n_queries. AnswerError (nothing written) if
        query_id is not `participant`'s pending query."""
        q = self._check_pending(query_id, seconds, participant)
        rec = Skip(q.id, self._log.seq, None if seconds is None else float(seconds))
        self.folder.append(ANSWERS, study_log.skip_record(rec, q, participant))
        self._log = study_log.skipped(self._log, rec)

    def undo(self, participant: str | None = None) -> Query:
        """Retract `participant`'s last answer or skip (an undo record is appended); its query is pending again, and
        a study the person finished reopens."""
        last = study_log.last_taken(self._log, participant)
        if last is None:
            raise AnswerError("there is no answer to undo")
        self.folder.append(ANSWERS, study_log.undo_record(self._log.seq, last.query_id, participant))
        n_before = self.n_answered
        self._log = study_log.undone(self._log, self._log.seq, participant)
        if self.n_answered != n_before:
            self._belief = self.belief_after(self.n_answered)
        return self._log.asked[last.query_id]

    def go_on(self, participant: str | None = None) -> None:
        """The stopping target is met but the person (participant) wants to answer more: the target no longer ends
        the study (the budget still does; `finish` ends it when the person says). AnswerError unless the study
        stopped at its target."""
        refusal = stopping.go_on_refusal(self.stopping_rule, self.stopped_because, self.n_answered)
        if refusal is not None:
            raise AnswerError(refusal)
        self.folder.append(ANSWERS, study_log.study_record("continue", self._log.seq, self.n_answered, participant))
        self._log = study_log.gone_on(self._log, self._log.seq)

    def finish(self, participant: str | None = None) -> None:
        """The person (participant) ends a study that went on past its target (stopped_because "person")."""
        refusal = stopping.finish_refusal(self._log.continued, self.done)
        if refusal is not None:
            raise AnswerError(refusal)
        self.folder.append(ANSWERS, study_log.study_record("finish", self._log.seq, self.n_answered, participant))
        self._log = study_log.person_finished(self._log, self._log.seq)

    def estimate(self, n: int | None = None, exclude: Collection[str] = ()) -> Estimate:
        """The posterior (after the first n answers; default all) in the reference gauge: a reference feature's
        weight is 0 and its sign probabilities nan. `exclude`: the pooled posterior without these participants'
        answers (computed, not saved: their answers stay in the logs and in the study's own belief)."""
        if exclude:
            if n is not None:
                raise ValueError("estimate: give n or exclude, not both")
            belief, answers = self.belief_without(exclude)
            return self._space.estimate(belief.samples, self.scaling, len(answers), belief.betas, belief.lapses)
        belief = self._belief if n is None or n == self.n_answered else self.belief_after(n)
        return self._space.estimate(belief.samples, self.scaling, self.n_answered if n is None else n,
                                    belief.betas, belief.lapses)

    def belief_without(self, exclude: Collection[str]) -> tuple[BeliefState, tuple[Answer, ...]]:
        """The pooled belief after the standing answers of everyone but the `exclude`d participants, and those
        answers (a matching checkpoint is used; nothing is saved)."""
        answers = tuple(a for a in self._log.answers if self._log.asked_to.get(a.query_id) not in set(exclude))
        return self._beliefs.after(_ReadOnly(self.folder), answers, _answer_data(self._phi_learn, self._log, answers)
                                   ), answers

    def answer_data(self, participant: str | None | EllipsisType = ...) -> AnswerData:
        """The standing answers' AnswerData: everyone's, or one participant's (x in learning units)."""
        answers = [a for a in self._log.answers
                   if participant is ... or self._log.asked_to.get(a.query_id) == participant]
        return _answer_data(self._phi_learn, self._log, answers)

    def weights_json(self, exclude: Collection[str] = (), registry: Any = None) -> dict[str, Any]:
        """The study's weights.json record (weights_file: its schema, writer and reader). A study of several people
        adds its participants (study_status.participant_rows; registry: participants.Registry, by default the run
        folder's) and the verdict's line on them; `exclude`: the pooled weights without these participants."""
        est = self.estimate(exclude=exclude) if exclude else self.estimate()
        rows = None
        if self._log.asked_to:
            from prefnav import participants, study_status

            if registry is None:
                try:
                    registry = (participants.read(self.run_dir) if self.run_dir is not None
                                else participants.Registry())
                except RunFolderError:  # a participants file that cannot be trusted: the names the logs give
                    registry = participants.Registry()
            key = (self._log.seq, registry, tuple(sorted(exclude)))
            if self._rows is None or self._rows[0] != key:
                self._rows = (key, study_status.participant_rows(self, registry, exclude))
            rows = self._rows[1]
        record = weights_file.weights_json(
            est, scale=self.scaling.scale, scaling=self.config.scaling if self.config.scale_features else "none",
            n_skipped=self.n_skipped, n_trajectories=self.trajset.n, pool_rounds=len(self._pool), complete=self.done,
            continued_past_target=self.continued, stopped_because=self.stopped_because, stop_at=self.config.stop_at,
            reference_features=[n for n, k in zip(est.names, self.gauge.keep, strict=True) if not k],
            human_seconds={**self.human_seconds(), **self.pace_detail()},
            wrong_sign_means=set_meta.wrong_sign_means(self.trajset.meta, est.names), belief=self.config.belief,
            optimizer=self.optimizer, beta=self.config.beta, diagnostics=self._belief.diagnostics._asdict(),
            person_model=self.config.person_model, attention_checks=self._attention_record(),
            participants=None if rows is None else [{k: r[k] for k in (*weights_file.PARTICIPANT_KEYS, "w_own_scaled",
                                                                         "w_own_raw")} for r in rows])
        if rows is not None:
            from prefnav.study_status import summary_line

            line = summary_line(rows)
            record["verdict"]["lines"].append(line)
            if line.startswith("Warning"):
                record["verdict"]["warnings"].append(line)
            if any("differs" in r["flags"] and not r["excluded"] for r in rows):  # the pooled reward is a compromise
                record["verdict"]["trustworthy"] = False
        return record

    def write_weights(self, path: str | Path | None = None) -> Path:
        if path is None and self.folder.path is None:
            raise ValueError("a study in memory has no run folder: give write_weights a path")
        path = Path(path) if path is not None else self.folder.path / WEIGHTS
        return weights_file.write_weights_json(path, self.weights_json())

