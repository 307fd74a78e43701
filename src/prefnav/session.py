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
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import tempfile
import time
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import jax
import numpy as np

from prefnav import __version__, set_meta
from prefnav.config import strict_from_dict
from prefnav.features import SCALINGS, FeatureScaling, fit_scaling, identity_scaling
from prefnav.fsio import atomic_write_json
from prefnav.identify import find_gauge
from prefnav.learning import belief as belief_mod
from prefnav.learning.belief import BeliefConfig, BeliefState, make_data
from prefnav.querying import acquisition, batch
from prefnav.querying.human_time import TimeModel, pair_seconds
from prefnav.store import (
    ANSWERS,
    POOL,
    QUERIES,
    TRAJECTORIES,
    MemoryFolder,
    RunFolder,
    RunFolderError,
    history_tag,
    lock_folder,
    unlock_folder,
)
from prefnav.trajectory import TrajectorySet

__all__ = ["AnswerError", "Estimate", "PreferenceSession", "Query", "RunFolderError", "SessionConfig"]


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


class AnswerError(ValueError):
    """An answer that cannot be accepted (unknown, stale or duplicate query; bad value). Nothing was written."""


# target: the expected cosine reached stop_at; budget / fixed_count: n_queries answers; person: the person finished
# after choosing to go on past the target; exhausted: every pair was skipped
STOP_REASONS = ("target", "budget", "fixed_count", "person", "exhausted")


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

    def __post_init__(self) -> None:
        if self.n_queries < 1:
            raise ValueError("n_queries must be >= 1")
        if self.scaling not in SCALINGS:
            raise ValueError(f"unknown scaling {self.scaling!r}; choose from {SCALINGS}")
        if self.stop_at is not None and not 0 < self.stop_at < 1:
            raise ValueError(f"stop_at must be in (0, 1), got {self.stop_at}")
        if self.max_appearances < 0:
            raise ValueError("max_appearances must be >= 0")
        self.time_model()  # validates playback_speed, decision_s
        if self.optimizer not in acquisition.OPTIMIZERS:
            raise ValueError(f"unknown optimizer {self.optimizer!r}; choose from {acquisition.OPTIMIZERS}")
        if self.batch_method not in batch.BATCH_METHODS:
            raise ValueError(f"unknown batch method {self.batch_method!r}; choose from {batch.BATCH_METHODS}")
        if self.batch_size < 1:
            raise ValueError("batch_size must be >= 1")
        if self.weak and not self.delta > 0:
            raise ValueError("weak comparisons need delta > 0")
        self.belief_config()  # validates belief, beta, n_samples

    def time_model(self) -> TimeModel:
        return TimeModel(playback_speed=self.playback_speed, decision_s=self.decision_s)

    def belief_config(self) -> BeliefConfig:
        return BeliefConfig(method=self.belief, beta=self.beta, delta=self.delta if self.weak else 0.0,
                            n_samples=self.n_samples, prior_kappa=self.prior_kappa)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SessionConfig:
        return strict_from_dict(cls, d, "session config", list_known=False)


class Query(NamedTuple):
    id: int
    a: int  # trajectory index shown as A
    b: int  # trajectory index shown as B


class Estimate(NamedTuple):
    names: tuple[str, ...]
    mean: np.ndarray  # normalised posterior mean on the unit sphere (scaled-feature units)
    std: np.ndarray  # per-feature posterior std of the samples
    w_raw: np.ndarray  # mean mapped to raw-feature units (for RL: r_t = w_raw · φ_t)
    n_answers: int
    expected_cosine: float  # ‖E[w]‖: the posterior's own expectation of cos(mean, w)
    sign_probability: np.ndarray  # (d,) P(sign w_i = sign of the mean's w_i)
    implied_sign_probability: np.ndarray  # (d,) P(w_i has the sign the feature definition implies; nan if none)


class _Answer(NamedTuple):
    query_id: int
    answer: int
    seq: int  # position in answers.jsonl: the update's random key
    seconds: float | None = None  # the person's measured seconds on this query (None: not measured)


class _Skip(NamedTuple):
    query_id: int
    seq: int
    seconds: float | None = None


class PreferenceSession:
    """Use `create` or `open`; the constructor is internal."""

    def __init__(self, folder: RunFolder, trajset: TrajectorySet, config: SessionConfig, scaling: FeatureScaling,
                 lock: tuple[int, int] | None = None, pool: tuple[dict[str, Any], ...] = ()):
        self.folder = folder
        self.config = config
        self.scaling = scaling
        self._bcfg = config.belief_config()
        # scaling and gauge belong to the study's first pool: drives added later (grow) are measured in its units
        n0 = trajset.n - sum(int(r["n_added"]) for r in pool)
        self.gauge = find_gauge(scaling.apply(trajset.phi[:n0]), tuple(trajset.feature_names))
        # the belief lives on the unit sphere over the learned features (all of them without `identify`)
        self._learned = self.gauge.keep if config.identify else np.ones(trajset.d, dtype=bool)
        names = [n for n, k in zip(trajset.feature_names, self._learned, strict=True) if k]
        self._implied = set_meta.implied_signs(trajset.meta, trajset.feature_names)  # per feature: sign it must have
        self._sign = np.array([self._implied[n] for n in names], np.float32)  # the sign prior's s
        self.time_model = config.time_model()
        self._pool = list(pool)  # pool.jsonl: one record per growth of the pool
        self._grown_at = int(pool[-1].get("seq", 0)) if pool else 0  # answers.jsonl seq of the newest growth
        self._set_pool(trajset)
        self._key = jax.random.key(config.seed)
        self._asked: dict[int, Query] = {}
        self._answers: list[_Answer] = []
        self._skips: list[_Skip] = []  # "can't tell": shown, not answered, never asked again
        self._continued = False  # the person chose to go on past the stopping target
        self._finished = False  # the person finished (after going on past the target)
        self._seq = 0
        self._belief: BeliefState = self._prior()
        self._ecos: tuple[BeliefState, float] | None = None  # expected_cosine of the belief it was computed for
        self.last_select_cpu_s = float("nan")
        self.last_update_cpu_s = float("nan")
        # last: a constructor that raised must not leave a finalizer to give back a lock its caller still holds
        self._finalizer = weakref.finalize(self, unlock_folder, lock) if lock is not None else (lambda: None)

    def _set_pool(self, trajset: TrajectorySet) -> None:
        """The drives queries are drawn from, and everything computed per drive or pair."""
        self.trajset = trajset
        self._phi_scaled = self.scaling.apply(trajset.phi)
        self._phi_learn = self._phi_scaled[:, self._learned]
        self._pairs = acquisition.all_pairs(trajset.n)
        self._pair_x = acquisition.pair_differences(self._phi_learn, self._pairs)
        self._pair_s = pair_seconds(trajset, self._pairs, self.time_model)  # modelled human seconds per pair

    # ------------------------------------------------------------------ lifecycle
    @classmethod
    def create(cls, run_dir: str | Path, trajset: TrajectorySet, config: SessionConfig,
               extra_files: Callable[[PreferenceSession], dict[str, Any]] | None = None) -> PreferenceSession:
        """A new study in run_dir, made whole in a temporary folder beside it and renamed into place, so a kill
        leaves either no study or a complete one. `extra_files(session)` → {name: JSON} are written with it
        (e.g. the simulated person's study.json). A run_dir holding any study file is refused."""
        folder = RunFolder(run_dir)
        if folder.path.exists() and not folder.path.is_dir():
            raise RunFolderError(f"{folder.path} exists and is not a folder")
        held = folder.study_files() if folder.path.is_dir() else []
        if held:
            what = "a study; open it to resume" if folder.exists() else f"part of a study ({', '.join(held)})"
            raise RunFolderError(f"{folder.path} already holds {what}, or choose a new folder")
        if folder.path.is_dir() and any(folder.path.iterdir()):
            raise RunFolderError(f"{folder.path} is not empty; a study needs a new or empty folder")
        scaling = cls._checked_scaling(trajset, config)
        try:
            folder.path.parent.mkdir(parents=True, exist_ok=True)
            tmp = Path(tempfile.mkdtemp(prefix=f".{folder.path.name}.new-", dir=folder.path.parent))
        except OSError as exc:
            raise RunFolderError(f"cannot create {folder.path}: {exc.strerror or exc}") from exc
        staging = RunFolder(tmp)
        lock, session = None, None
        try:
            lock = lock_folder(tmp)  # the lock file (and the lock) move with the folder
            trajset.save(tmp / TRAJECTORIES)
            staging.write_config(cls._config_json(trajset, config, scaling))
            session = cls(staging, trajset, config, scaling, lock)
            for name, obj in (extra_files(session) if extra_files is not None else {}).items():
                atomic_write_json(tmp / name, obj)
            os.rename(tmp, folder.path)  # onto a missing or empty folder: atomic
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            if session is not None:
                session.close()
            elif lock is not None:
                unlock_folder(lock)
            raise
        session.folder = folder
        return session

    @classmethod
    def in_memory(cls, trajset: TrajectorySet, config: SessionConfig | None = None) -> PreferenceSession:
        """A study kept in memory (store.MemoryFolder): the same ask/tell/undo, belief and results as one in a run
        folder, and the same answers for the same seed, but nothing written; `write_weights` needs a path."""
        config = config if config is not None else SessionConfig()
        scaling = cls._checked_scaling(trajset, config)
        folder = MemoryFolder()
        folder.write_config(cls._config_json(trajset, config, scaling))
        return cls(folder, trajset, config, scaling)

    @staticmethod
    def _checked_scaling(trajset: TrajectorySet, config: SessionConfig) -> FeatureScaling:
        """The feature scaling a new study learns on; ValueError for a set no answer could learn from."""
        if trajset.n < 2:
            raise ValueError("a study needs at least two trajectories")
        if not np.any(np.ptp(trajset.phi, axis=0) > 0):
            raise ValueError("the trajectories do not differ in any feature: no answer could tell them apart")
        scaling = fit_scaling(trajset.phi, config.scaling) if config.scale_features else identity_scaling(trajset.d)
        if not np.all(np.isfinite(scaling.scale)):
            bad = [n for n, v in zip(trajset.feature_names, scaling.scale, strict=True) if not np.isfinite(v)]
            raise ValueError(f"features {bad} have values too large to scale (their spread overflows)")
        return scaling

    @staticmethod
    def _config_json(trajset: TrajectorySet, config: SessionConfig, scaling: FeatureScaling) -> dict[str, Any]:
        return {
            "prefnav_version": __version__,
            "kind": "preference_session",
            "session": config.to_dict(),
            "feature_names": list(trajset.feature_names),
            "n_trajectories": trajset.n,
            "trajectories_fingerprint": trajset.fingerprint(),
            "scale": scaling.scale.tolist(),
        }

    @classmethod
    def open(cls, run_dir: str | Path) -> PreferenceSession:
        folder = RunFolder(run_dir)
        cfg = folder.read_config()
        lock = lock_folder(folder.path)
        try:
            session = cls._load(folder, cfg, lock)
        except BaseException:
            unlock_folder(lock)
            raise
        try:
            session._replay()
        except BaseException:
            session.close()  # gives back this open's hold of the lock, once
            raise
        return session

    @classmethod
    def inspect(cls, run_dir: str | Path) -> tuple[PreferenceSession, dict[str, int]]:
        """Read a study without writing anything or taking its lock (for `prefnav check`): the session with its
        logs replayed and validated (belief: the prior) and the torn bytes at the end of each log."""
        folder = RunFolder(run_dir)
        session = cls._load(folder, folder.read_config(), None)
        return session, session._read_logs()

    @classmethod
    def _load(cls, folder: RunFolder, cfg: dict[str, Any], lock: tuple[int, int] | None) -> PreferenceSession:
        if cfg.get("kind") != "preference_session":
            raise RunFolderError(f"{folder.path}/config.json is not a preference session")
        try:
            # a study made before `identify` and `scaling` existed learned every weight on std-scaled features:
            # it resumes as it was made
            config = SessionConfig.from_dict({"identify": False, "scaling": "std", **cfg["session"]})
            scale = np.asarray(cfg["scale"], np.float64)
            trajset = TrajectorySet.load(folder.path / TRAJECTORIES)
        except (KeyError, TypeError, ValueError) as exc:  # TrajectoryFileError is a ValueError
            raise RunFolderError(f"{folder.path}: cannot resume: {exc}") from exc
        if trajset.fingerprint() != cfg.get("trajectories_fingerprint"):
            raise RunFolderError(f"{folder.path}: trajectories.npz does not match config.json (changed on disk?)")
        if scale.shape != (trajset.d,) or not np.all(scale > 0):
            raise RunFolderError(f"{folder.path}: feature scale in config.json does not fit {trajset.d} features")
        trajset, pool = cls._grown_pool(folder, trajset)
        return cls(folder, trajset, config, FeatureScaling(scale), lock, pool)

    @staticmethod
    def _grown_pool(folder: RunFolder, trajset: TrajectorySet) -> tuple[TrajectorySet, tuple[dict[str, Any], ...]]:
        """The first pool followed by every growth pool.jsonl records, each checked against its file."""
        records, _ = folder.events(POOL)  # a torn last record: a growth never completed, which did not happen
        for k, rec in enumerate(records, start=1):
            try:
                ok = (rec["round"] == k and rec["n_before"] == trajset.n and _is_int(rec["n_added"])
                      and _is_int(rec["budget"]) and _is_int(rec["min_answers"]) and _is_int(rec["seq"])
                      and rec["file"] == (f"round-{k:03d}.npz" if rec["n_added"] else None)
                      and rec.get("optimizer") in (None, *acquisition.OPTIMIZERS))
                if ok and not rec["n_added"]:  # the budget alone
                    continue
                added = folder.read_pool_set(rec["file"]) if ok else None
            except (KeyError, TypeError, ValueError) as exc:  # TrajectoryFileError is a ValueError
                raise RunFolderError(f"{POOL}: growth {k} ({rec}) cannot be read: {exc}") from exc
            if added is None or added.n != rec["n_added"] or added.fingerprint() != rec["fingerprint"]:
                raise RunFolderError(f"{POOL}: growth {k} ({rec}) does not fit the pool or its file (changed on "
                                     "disk?)")
            try:
                trajset = trajset.concat(added)
            except ValueError as exc:
                raise RunFolderError(f"{POOL}: growth {k}: {exc}") from exc
        return trajset, tuple(records)

    def close(self) -> None:
        """Give back the folder's writer lock (also done when the session is garbage-collected)."""
        self._finalizer()

    def _replay(self) -> None:
        self._read_logs()
        # a torn last line was never acknowledged: cut it so the next append starts cleanly
        for name in (QUERIES, ANSWERS):
            self.folder.drop_torn_tail(name, self._good_bytes[name])
        self.folder.drop_torn_tail(POOL, self.folder.events(POOL)[1])
        self._belief = self._belief_for(len(self._answers))

    def _read_logs(self) -> dict[str, int]:
        """Replay and validate queries.jsonl and answers.jsonl into this session (nothing written); returns the
        torn bytes at the end of each log (an unacknowledged last line)."""
        queries, q_good = self.folder.events(QUERIES)
        answers, a_good = self.folder.events(ANSWERS)
        self._good_bytes = {QUERIES: q_good, ANSWERS: a_good}
        for rec in queries:
            try:
                q = Query(int(rec["id"]), int(rec["a"]), int(rec["b"]))
            except (KeyError, TypeError, ValueError) as exc:
                raise RunFolderError(f"{QUERIES}: bad record {rec}: {exc}") from exc
            if not (0 <= q.a < self.trajset.n and 0 <= q.b < self.trajset.n) or q.id in self._asked:
                raise RunFolderError(f"{QUERIES}: query {rec} does not fit this study")
            self._asked[q.id] = q
        for rec in answers:
            self._replay_answer(rec)
        torn = {}
        for name, good in self._good_bytes.items():
            p = self.folder.path / name
            torn[name] = (p.stat().st_size - good) if p.is_file() else 0
        return torn

    def _replay_answer(self, rec: dict[str, Any]) -> None:
        """Apply one answers.jsonl record; a record this session could not have written is a RunFolderError."""
        kind, qid, seq = rec.get("type"), rec.get("query_id"), rec.get("seq")
        study_level = kind in ("continue", "finish")  # these name no query
        if not study_level and (not _is_int(qid) or qid not in self._asked):
            raise RunFolderError(f"{ANSWERS}: record {rec} names a query that was never asked")
        if not _is_int(seq) or seq < self._seq:
            raise RunFolderError(f"{ANSWERS}: record {rec} has no sequence number after {self._seq - 1}")
        if kind == "answer":
            answer, sec = rec.get("answer"), rec.get("seconds")
            if not _is_int(answer) or answer not in self.allowed_answers():
                raise RunFolderError(f"{ANSWERS}: record {rec}: the answer must be one of {self.allowed_answers()}")
            if any(a.query_id == qid for a in self._answers):
                raise RunFolderError(f"{ANSWERS}: record {rec} answers query {qid} a second time")
            if sec is not None and (isinstance(sec, bool) or not isinstance(sec, int | float) or not sec >= 0):
                raise RunFolderError(f"{ANSWERS}: record {rec}: seconds must be a number >= 0")
            self._answers.append(_Answer(qid, answer, seq, None if sec is None else float(sec)))
        elif kind == "skip":
            sec = rec.get("seconds")
            if qid in self._closed_ids():
                raise RunFolderError(f"{ANSWERS}: record {rec} skips query {qid}, which was answered or skipped")
            if sec is not None and (isinstance(sec, bool) or not isinstance(sec, int | float) or not sec >= 0):
                raise RunFolderError(f"{ANSWERS}: record {rec}: seconds must be a number >= 0")
            self._skips.append(_Skip(qid, seq, None if sec is None else float(sec)))
        elif kind == "undo":
            last = self._last_taken()
            if last is None or last.query_id != qid:
                raise RunFolderError(f"{ANSWERS}: undo {rec} does not match the last answer")
            self._take_back(last)
        elif kind == "continue":  # written only at the target (the belief is not replayed yet to check it)
            if self.config.stop_at is None or rec.get("n_answered") != len(self._answers):
                raise RunFolderError(f"{ANSWERS}: record {rec} does not fit the answers before it")
            self._continued = seq >= self._grown_at  # a growth after it reopened the study
        elif kind == "finish":
            if seq >= self._grown_at and (not self._continued or rec.get("n_answered") != len(self._answers)):
                raise RunFolderError(f"{ANSWERS}: record {rec} finishes a study that did not go on past its target")
            self._finished = seq >= self._grown_at
        else:
            raise RunFolderError(f"{ANSWERS}: unknown record type in {rec}")
        self._seq = seq + 1

    def _belief_for(self, n: int) -> BeliefState:
        """The belief after the first n answers: the newest matching checkpoint, then updates from there."""
        k = n
        state = None
        while k > 0:
            state = self.folder.load_belief(k, self._tag(k))
            if state is not None:
                break
            k -= 1
        if state is None:
            state = self._prior()
        for j in range(k + 1, n + 1):
            state = self._update(state, j)
        return state

    def _prior(self) -> BeliefState:
        return belief_mod.init(self.d_learned, jax.random.fold_in(self._key, 2**31 - 1), self._bcfg, self._sign)

    def _tag(self, n: int) -> str:
        return history_tag([(a.query_id, a.answer) for a in self._answers[:n]])

    def _update(self, state: BeliefState, n: int) -> BeliefState:
        x, y = self._data(n)
        t = time.process_time()
        state = belief_mod.update(state, make_data(x, y, self.d_learned, self._sign),
                                  jax.random.fold_in(self._key, self._answers[n - 1].seq), self._bcfg)
        self.last_update_cpu_s = time.process_time() - t
        self.folder.save_belief(state, self._tag(n))
        return state

    def _data(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        ans = self._answers[:n]
        a = np.array([self._asked[r.query_id].a for r in ans], int)
        b = np.array([self._asked[r.query_id].b for r in ans], int)
        x = self._phi_learn[a] - self._phi_learn[b]
        return x, np.array([r.answer for r in ans], np.float64)

    def warm_up(self) -> None:
        """Compile the belief update (every path it may take) for the next answer, so that answer is fast.

        Pure: touches neither the session nor its folder, so callers may run it outside their lock."""
        belief_mod.warm_up(self.d_learned, self.n_answered + 1, self._bcfg)

    # ------------------------------------------------------------------ state
    @property
    def run_dir(self) -> Path | None:
        """The study's run folder (None for a study in memory)."""
        return self.folder.path

    @property
    def d_learned(self) -> int:
        """How many weights the belief samples (the identifiable ones, or all d without `identify`)."""
        return int(self._learned.sum())

    def reference_samples(self, belief: BeliefState | None = None) -> np.ndarray:
        """(M, d) belief samples in the reference gauge: unit vectors, 0 on the reference features, each giving
        the same preferences as its sample (identify.Gauge.fix). With nothing to fix, the samples themselves."""
        s = (belief if belief is not None else self._belief).samples
        if not self._learned.all():  # learned on the kept features: already that gauge, and unit vectors
            return self.gauge.expand(s)
        if self.gauge.trivial:
            return s
        w = self.gauge.fix(s)
        return w / np.linalg.norm(w, axis=1, keepdims=True)

    def reference_weights(self, w_scaled: np.ndarray) -> np.ndarray:
        """A person's w (scaled units) in the reference gauge (a unit vector with the same preferences; w itself when
        there is nothing to fix)."""
        w = np.asarray(w_scaled, dtype=np.float64)
        if self.gauge.trivial:
            return w
        w = self.gauge.fix(w)
        return w / np.linalg.norm(w)

    def person_weights(self, w_scaled: np.ndarray) -> np.ndarray:
        """The w a simulated person of this study answers with: the same preferences as w_scaled, with β = 1 in
        the weights this session learns (the reference gauge with `identify`, w_scaled itself without)."""
        return self.reference_weights(w_scaled) if self.config.identify else np.asarray(w_scaled, np.float64)

    @property
    def n_answered(self) -> int:
        return len(self._answers)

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

    def grow(self, drives: TrajectorySet | None, *, budget: int, min_answers: int = 1,
             note: dict[str, Any] | None = None, optimizer: str | None = None) -> dict[str, Any]:
        """Add drives to the pool (their indices follow the pool's): queries may pair any drives from now on. The
        study reopens; it ends at `budget` answers in all, or at its target once `min_answers` answers followed
        this growth. Scaling and gauge stay the first pool's. The drives' file is written before its pool.jsonl
        record, so a kill leaves the growth whole or absent. ValueError for drives of another world.
        `drives=None` only sets the budget (more answers on the pool as it is). `optimizer`: the query optimizer
        from now on (None: the one in use)."""
        if optimizer is not None and optimizer not in acquisition.OPTIMIZERS:
            raise ValueError(f"unknown optimizer {optimizer!r}; choose from {acquisition.OPTIMIZERS}")
        if budget < self.n_answered + min_answers or min_answers < 0:
            raise ValueError(f"budget {budget} leaves fewer than min_answers {min_answers} answers after the "
                             f"{self.n_answered} given")
        grown = self.trajset.concat(drives) if drives is not None else self.trajset  # the world check first
        k = len(self._pool) + 1
        name = f"round-{k:03d}.npz" if drives is not None else None
        if drives is not None:
            self.folder.write_pool_set(name, drives)
        rec = {"round": k, "file": name, "n_before": self.trajset.n, "n_added": 0 if drives is None else drives.n,
               "fingerprint": None if drives is None else drives.fingerprint(), "budget": int(budget),
               "min_answers": int(min_answers), "n_answered": self.n_answered, "seq": self._seq, "note": note or {},
               "optimizer": optimizer, "time": time.time()}
        self.folder.append(POOL, rec)
        self._pool.append(rec)
        self._set_pool(grown)
        self._continued = self._finished = False
        self._grown_at = self._seq
        return dict(rec)

    @property
    def done(self) -> bool:
        return self.stopped_because is not None

    @property
    def stopped_because(self) -> str | None:
        """Why the study is over (STOP_REASONS), or None while it goes on."""
        stop = self.config.stop_at
        if self._finished:
            return "person"
        if self.target_met and not self._continued:
            return "target"
        if self.n_answered >= self.n_queries:
            return "fixed_count" if stop is None else "budget"
        if len(self._skipped_pairs()) >= len(self._pairs):
            return "exhausted"
        return None

    @property
    def target_met(self) -> bool:
        """Whether the stopping rule holds now: the expected cosine is at stop_at or above (False without one)."""
        stop = self.config.stop_at
        since = self.n_answered - int(self._pool[-1]["n_answered"]) if self._pool else self.n_answered
        need = int(self._pool[-1]["min_answers"]) if self._pool else 1
        return stop is not None and self.n_answered > 0 and since >= need and self.expected_cosine >= stop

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
        lo, hi = min(q.a, q.b), max(q.a, q.b)
        n = self.trajset.n
        return float(self._pair_s[lo * n - lo * (lo + 1) // 2 + hi - lo - 1])  # index of (lo, hi) in all_pairs

    def human_seconds(self) -> dict[str, float | int]:
        """Seconds the answers took: measured where the page measured them, else modelled."""
        shown = [*self._answers, *self._skips]  # a skipped query took the person's time too
        measured = [a.seconds for a in shown if a.seconds is not None]
        modelled = [self.modelled_seconds(self._asked[a.query_id]) for a in shown if a.seconds is None]
        return {"total_s": float(sum(measured) + sum(modelled)), "measured_s": float(sum(measured)),
                "n_measured": len(measured), "modelled_s": float(sum(modelled)), "n_modelled": len(modelled),
                "n_skipped": len(self._skips)}

    @property
    def belief(self) -> BeliefState:
        return self._belief

    @property
    def answers(self) -> list[tuple[Query, int]]:
        return [(self._asked[a.query_id], a.answer) for a in self._answers]

    def pending(self) -> list[Query]:
        closed = self._closed_ids()
        return [q for qid, q in sorted(self._asked.items()) if qid not in closed]

    def allowed_answers(self) -> tuple[int, ...]:
        return (1, -1, 0) if self.config.weak else (1, -1)

    @property
    def n_skipped(self) -> int:
        """Queries the person could not tell ("can't tell"): shown, never asked again, no information."""
        return len(self._skips)

    @property
    def continued(self) -> bool:
        """Whether the person chose to go on answering past the stopping target."""
        return self._continued

    def _closed_ids(self) -> set[int]:
        return {a.query_id for a in self._answers} | {k.query_id for k in self._skips}

    def _last_taken(self) -> _Answer | _Skip | None:
        """The newest answer or skip (what undo takes back)."""
        cands = self._answers[-1:] + self._skips[-1:]
        return max(cands, key=lambda x: x.seq) if cands else None

    def _take_back(self, last: _Answer | _Skip) -> None:
        (self._answers if isinstance(last, _Answer) else self._skips).pop()
        self._finished = False  # a finished study reopens

    # ------------------------------------------------------------------ ask / tell
    def ask(self) -> Query | None:
        """The next query to answer (the same one until it is answered); None when the study is done."""
        if self.done:
            return None
        pending = self.pending()
        if not pending:
            pending = self._new_round()
        return pending[0]

    def _new_round(self) -> list[Query]:
        b = min(self.config.batch_size, self.n_queries - self.n_answered)
        # pairs as (low, high) index: a query may show them in either order
        asked = self._asked.values() if not self.config.allow_repeats else self.pending()
        skipped = self._skipped_pairs()  # never asked again, repeats or not
        taken = {(min(q.a, q.b), max(q.a, q.b)) for q in asked} | skipped
        round_no = len(self._asked)
        rng = np.random.default_rng([self.config.seed, 7, round_no])
        t = time.process_time()
        available = np.ones(len(self._pairs), bool)
        if taken:
            idx = np.array([a * self.trajset.n + bb for a, bb in taken])
            flat = self._pairs[:, 0] * self.trajset.n + self._pairs[:, 1]
            available &= ~np.isin(flat, idx)
        if not available.any():  # every pair asked: allow repeats rather than stall, but never a skipped one
            available[:] = True
            if skipped:
                flat = self._pairs[:, 0] * self.trajset.n + self._pairs[:, 1]
                available &= ~np.isin(flat, [a * self.trajset.n + bb for a, bb in skipped])
        if self.config.max_appearances:
            shown = np.bincount([i for q in self._asked.values() for i in (q.a, q.b)], minlength=self.trajset.n)
            fresh = (shown < self.config.max_appearances)
            fresh_pairs = available & fresh[self._pairs[:, 0]] & fresh[self._pairs[:, 1]]
            if fresh_pairs.sum() >= b:  # else every drive has been shown enough: the bound gives way
                available = fresh_pairs
        candidates = acquisition.Candidates(self._belief.samples, self._phi_learn, self._pairs, self._pair_x,
                                            self.config.beta, self._bcfg.delta, self._pair_s)
        chosen = acquisition.OPTIMIZERS[self.optimizer].choose(candidates, b, available,
                                                                     self.config.batch_method, rng)
        pairs = [tuple(int(v) for v in self._pairs[i]) for i in chosen]
        self.last_select_cpu_s = time.process_time() - t
        out = []
        for a, bb in pairs:
            # show the pair in a seeded random order so that A is not always the lower index
            if rng.random() < 0.5:
                a, bb = bb, a
            q = Query(len(self._asked), a, bb)
            self.folder.append(QUERIES, {"id": q.id, "a": q.a, "b": q.b, "round": round_no,
                                         "time": time.time()})
            self._asked[q.id] = q
            out.append(q)
        return out

    def _skipped_pairs(self) -> set[tuple[int, int]]:
        qs = (self._asked[k.query_id] for k in self._skips)
        return {(min(q.a, q.b), max(q.a, q.b)) for q in qs}

    def _check_pending(self, query_id: Any, seconds: Any) -> Query:
        """The pending query query_id names; AnswerError if it is not one (nothing written)."""
        if isinstance(query_id, bool) or not isinstance(query_id, int | np.integer):
            raise AnswerError(f"query id must be an integer, got {query_id!r}")
        if query_id not in self._asked:
            raise AnswerError(f"query {query_id} was not asked")
        if any(a.query_id == query_id for a in self._answers):
            raise AnswerError(f"query {query_id} was already answered")
        if any(k.query_id == query_id for k in self._skips):
            raise AnswerError(f"query {query_id} was skipped")
        if seconds is not None and (isinstance(seconds, bool) or not isinstance(seconds, int | float | np.floating)
                                    or not 0 <= float(seconds) < 86400):
            raise AnswerError(f"seconds must be a number in [0, 86400), got {seconds!r}")
        if self.done:
            raise AnswerError("the study is complete")
        return self._asked[int(query_id)]

    def tell(self, query_id: int, answer: int, seconds: float | None = None) -> None:
        """Record an answer to a pending query and update the belief. AnswerError (nothing written) if invalid.

        `seconds`: how long the person took on this query, as measured by the page (stored beside the answer)."""
        if isinstance(answer, bool) or not isinstance(answer, int | np.integer) or answer not in self.allowed_answers():
            raise AnswerError(f"answer must be one of {self.allowed_answers()} (+1: A, -1: B"
                              f"{', 0: about the same' if self.config.weak else ''}), got {answer!r}")
        q = self._check_pending(query_id, seconds)
        rec = _Answer(q.id, int(answer), self._seq, None if seconds is None else float(seconds))
        record = {"type": "answer", "seq": rec.seq, "query_id": q.id, "a": q.a, "b": q.b, "answer": rec.answer,
                  "time": time.time()}
        if rec.seconds is not None:
            record["seconds"] = round(rec.seconds, 3)
        self.folder.append(ANSWERS, record)
        self._seq += 1
        self._answers.append(rec)
        self._belief = self._update(self._belief, len(self._answers))

    def skip(self, query_id: int, seconds: float | None = None) -> None:
        """"Can't tell": record that the pending query was shown and not answered. Its pair is never asked again and
        the belief learns nothing from it; it does not count toward n_queries. AnswerError (nothing written) if
        query_id is not pending."""
        q = self._check_pending(query_id, seconds)
        rec = _Skip(q.id, self._seq, None if seconds is None else float(seconds))
        record = {"type": "skip", "seq": rec.seq, "query_id": q.id, "a": q.a, "b": q.b, "time": time.time()}
        if rec.seconds is not None:
            record["seconds"] = round(rec.seconds, 3)
        self.folder.append(ANSWERS, record)
        self._seq += 1
        self._skips.append(rec)

    def undo(self) -> Query:
        """Retract the last answer or skip (an undo record is appended); its query is pending again, and a study the
        person finished reopens."""
        last = self._last_taken()
        if last is None:
            raise AnswerError("there is no answer to undo")
        self.folder.append(ANSWERS, {"type": "undo", "seq": self._seq, "query_id": last.query_id,
                                     "time": time.time()})
        self._seq += 1
        n_before = self.n_answered
        self._take_back(last)
        if self.n_answered != n_before:
            self._belief = self._belief_for(self.n_answered)
        return self._asked[last.query_id]

    def go_on(self) -> None:
        """The stopping target is met but the person wants to answer more: the target no longer ends the study (the
        budget still does; `finish` ends it when the person says). AnswerError unless the study stopped at its
        target."""
        if self.stopped_because != "target":
            raise AnswerError("going on is only possible when the study stopped at its target")
        if self.n_answered >= self.n_queries:
            raise AnswerError("the budget of answers is spent")
        self.folder.append(ANSWERS, {"type": "continue", "seq": self._seq, "n_answered": self.n_answered,
                                     "time": time.time()})
        self._seq += 1
        self._continued = True

    def finish(self) -> None:
        """The person ends a study that went on past its target (stopped_because "person")."""
        if not self._continued or self.done:
            raise AnswerError("only a study that went on past its target, and is not over, can be finished early")
        self.folder.append(ANSWERS, {"type": "finish", "seq": self._seq, "n_answered": self.n_answered,
                                     "time": time.time()})
        self._seq += 1
        self._finished = True

    # ------------------------------------------------------------------ results
    def estimate(self, n: int | None = None) -> Estimate:
        """The posterior (after the first n answers; default all) in the reference gauge: a reference feature's
        weight is 0 and its sign probabilities nan."""
        belief = self._belief if n is None or n == self.n_answered else self._belief_for(n)
        s = self.reference_samples(belief)
        m = s.mean(axis=0)
        mean = m / np.linalg.norm(m)
        names = tuple(self.trajset.feature_names)
        ref = ~self.gauge.keep if not self.gauge.trivial else np.zeros(len(names), dtype=bool)
        sign_p = np.where(ref, np.nan, np.mean(np.sign(s) == np.sign(mean), axis=0))
        implied = np.array([self._implied[name] for name in names], dtype=np.float64)
        implied_p = np.where((implied != 0) & ~ref, np.mean(s * implied > 0, axis=0), np.nan)
        return Estimate(names, mean, s.std(axis=0), self.scaling.to_raw(mean),
                        self.n_answered if n is None else n, float(np.linalg.norm(m)), sign_p, implied_p)

    def weights_json(self) -> dict[str, Any]:
        from prefnav.verdict import verdict

        est = self.estimate()
        seconds = self.human_seconds()
        return {
            "feature_names": list(est.names),
            "w_scaled": est.mean.tolist(),
            "w_scaled_std": est.std.tolist(),
            "w_raw": est.w_raw.tolist(),
            "scale": self.scaling.scale.tolist(),
            "scaling": self.config.scaling if self.config.scale_features else "none",
            "n_answers": est.n_answers,
            "n_skipped": self.n_skipped,
            "n_trajectories": self.trajset.n,
            "pool_rounds": len(self._pool),
            "complete": self.done,
            "continued_past_target": self._continued,
            "stopped_because": self.stopped_because,
            "stop_at": self.config.stop_at,
            "expected_cosine": est.expected_cosine,
            "sign_probability": [None if np.isnan(p) else float(p) for p in est.sign_probability],
            "reference_features": [n for n, k in zip(est.names, self.gauge.keep, strict=True) if not k],
            "implied_sign_probability": [None if np.isnan(p) else float(p) for p in est.implied_sign_probability],
            "human_seconds": seconds["total_s"],
            "human_seconds_detail": seconds,
            "verdict": verdict(est, self.stopped_because, self.config.stop_at,
                               wrong_sign_means=set_meta.wrong_sign_means(self.trajset.meta, est.names))._asdict(),
            "belief": self.config.belief,
            "optimizer": self.optimizer,
            "beta": self.config.beta,
            "diagnostics": self._belief.diagnostics._asdict(),
            "note": "w_scaled is a unit vector over features divided by 'scale'; reward r_t = w_raw · phi_t",
        }

    def write_weights(self, path: str | Path | None = None) -> Path:
        from prefnav.store import WEIGHTS

        if path is None and self.folder.path is None:
            raise ValueError("a study in memory has no run folder: give write_weights a path")
        path = Path(path) if path is not None else self.folder.path / WEIGHTS
        atomic_write_json(path, self.weights_json())
        return path

