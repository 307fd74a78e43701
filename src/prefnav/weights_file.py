"""weights.json, a study's result: its schema, record, builder, writer and reader, and RL's reward weights."""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from prefnav.features import FEATURE_NAMES, SCALINGS
from prefnav.fsio import atomic_write_json
from prefnav.named_weights import PRESETS, align, check_names
from prefnav.verdict import Verdict, verdict

SCHEMA_VERSION = 1  # what `schema_version` says; a file without it (written before it) reads as version 0
DEFAULT = "default"  # `train --weights default`: the env's own reward
NOTE = "w_scaled is a unit vector over features divided by 'scale'; reward r_t = w_raw · phi_t"

# every field of a weights.json record, in the order the record is built, and what it means
FIELDS: dict[str, str] = {
    "schema_version": "the record's schema (SCHEMA_VERSION); absent in a file from before it (version 0)",
    "feature_names": "the features, in the order of every per-feature list below",
    "w_scaled": "the posterior mean, a unit vector over the scaled features (each divided by its `scale`)",
    "w_scaled_std": "the posterior std of each scaled weight",
    "w_raw": "the weights on the raw features, w_scaled / scale: RL's reward r_t = w_raw · φ_t",
    "scale": "the divisor of each feature (features.fit_scaling)",
    "scaling": "how `scale` was fitted: one of features.SCALINGS, or 'none'",
    "n_answers": "the answers the estimate is learned from",
    "n_skipped": "the queries the person could not tell (shown, never answered)",
    "n_trajectories": "the drives in the study's pool (it grows in the closed loop)",
    "pool_rounds": "how many times the pool grew",
    "complete": "whether the study is over",
    "continued_past_target": "whether the person chose to go on past the stopping target",
    "stopped_because": "why the study is over (target, budget, fixed_count, person, exhausted), null while it goes on",
    "stop_at": "the stopping rule's expected cosine, null without one",
    "expected_cosine": "the posterior's own expectation of cos(w_scaled, w)",
    "sign_probability": "per feature, P(the weight has the sign of w_scaled); null for a reference feature",
    "reference_features": "the features whose weight is 0 by convention (identify.py's gauge)",
    "implied_sign_probability": "per feature, P(the weight has the sign its definition implies); null where none",
    "human_seconds": "the person's seconds for the answers and skips, measured or modelled",
    "human_seconds_detail": "total_s, measured_s, n_measured, modelled_s, n_modelled, n_skipped; where the page "
                            "measured seconds, also the person's fitted pace pace_playback_speed and "
                            "pace_decision_s (querying.human_time.fit_time_model)",
    "verdict": "the verdict (verdict.Verdict): trustworthy, determined, undetermined, warnings, lines",
    "belief": "the belief that learned the weights (learning.belief.BELIEFS)",
    "optimizer": "the query optimizer in use (querying.acquisition.OPTIMIZERS)",
    "beta": "the answer model's rationality: the study's fixed β, or (person_model inferred) the posterior mean of the "
            "person's β",
    "person_model": "how the person's answers were modelled: fixed (β as given, no lapses) or inferred (β and the "
                    "lapse rate learned with the weights, learning.person); absent in a file from before it: fixed",
    "beta_90": "the person's β, 90% posterior interval [low, high]; null for the fixed model",
    "lapse": "the person's lapse rate (share of answers that are coin flips), posterior mean; null for the fixed model",
    "lapse_90": "the lapse rate's 90% posterior interval [low, high]; null for the fixed model",
    "attention_checks": "the attention checks (session check_every K > 0: every K-th query a pair the set's declared "
                        "signs decide, query_planner.check_pairs): every (K), the query ids asked, answered, passed "
                        "and failed, and one phrase per failure; null with checks off, absent in a file from before "
                        "them",
    "diagnostics": "the last belief update's method, ess, rhat, divergences, acceptance, grad_evals, fallback",
    "note": "how w_scaled and w_raw relate (NOTE)",
    "participants": "a study of several people: one object per participant (name, n_answered, beta, beta_90, lapse, "
                    "lapse_90, agreement with the pooled reward, flags, excluded: whether the pooled weights above "
                    "leave their answers out; w_own_scaled, w_own_raw: their own reward, learned from their answers "
                    "alone); the person fields above are then null (each person has their own). "
                    "Absent for a study of one person",
}
# fields only some records have (a study of several people)
OPTIONAL_FIELDS: tuple[str, ...] = ("participants",)
# the fields of the first weights.json: every version has them; a version-0 file may lack the others
ORIGINAL_FIELDS: tuple[str, ...] = ("feature_names", "w_scaled", "w_scaled_std", "w_raw", "scale", "n_answers",
                                    "complete", "belief", "optimizer", "beta", "diagnostics", "note")
# fields added within schema_version 1: a file written before them lacks them (read as fixed / null)
PERSON_FIELDS: tuple[str, ...] = ("person_model", "beta_90", "lapse", "lapse_90")
PERSON_MODELS: tuple[str, ...] = ("fixed", "inferred")  # learning.types.PERSON_MODELS
SECONDS_KEYS: tuple[str, ...] = ("total_s", "measured_s", "n_measured", "modelled_s", "n_modelled")
PACE_KEYS: tuple[str, ...] = ("pace_playback_speed", "pace_decision_s")  # in human_seconds_detail, both or neither
DIAGNOSTICS_KEYS: tuple[str, ...] = ("method", "ess", "rhat", "divergences", "acceptance", "grad_evals", "fallback")


class WeightsFileError(ValueError):
    """A weights.json that cannot be read or does not hold a valid record; the message is one line naming the file."""


@dataclass(frozen=True)
class WeightsRecord:
    """A weights.json as read and checked (FIELDS says what each field means). None: a field a version-0 file
    from before it lacks; numbers are as written."""

    schema_version: int
    feature_names: tuple[str, ...]
    w_scaled: tuple[float, ...]
    w_scaled_std: tuple[float, ...]
    w_raw: tuple[float, ...]
    scale: tuple[float, ...]
    scaling: str | None
    n_answers: int
    n_skipped: int | None
    n_trajectories: int | None
    pool_rounds: int | None
    complete: bool
    continued_past_target: bool | None
    stopped_because: str | None
    stop_at: float | None
    expected_cosine: float | None
    sign_probability: tuple[float | None, ...] | None
    reference_features: tuple[str, ...] | None
    implied_sign_probability: tuple[float | None, ...] | None
    human_seconds: float | None
    human_seconds_detail: dict[str, float | int] | None
    verdict: Verdict | None
    belief: str
    optimizer: str
    beta: float
    diagnostics: dict[str, Any]
    note: str
    person_model: str = "fixed"
    beta_90: tuple[float, float] | None = None
    lapse: float | None = None
    lapse_90: tuple[float, float] | None = None
    attention_checks: dict[str, Any] | None = None
    participants: tuple[dict[str, Any], ...] | None = None


def _probabilities(p: Any) -> list[float | None]:
    return [None if np.isnan(x) else float(x) for x in p]


def weights_json(est: Any, *, scale: Sequence[float], scaling: str, n_skipped: int, n_trajectories: int,
                 pool_rounds: int, complete: bool, continued_past_target: bool, stopped_because: str | None,
                 stop_at: float | None, reference_features: Sequence[str], human_seconds: Mapping[str, float | int],
                 wrong_sign_means: Mapping[str, str], belief: str, optimizer: str, beta: float,
                 diagnostics: Mapping[str, Any], person_model: str = "fixed",
                 attention_checks: Mapping[str, Any] | None = None,
                 participants: Sequence[Mapping[str, Any]] | None = None) -> dict[str, Any]:
    """The weights.json record of a study whose estimate is `est` (a session.Estimate), in FIELDS' order: the
    study's facts as given, the verdict computed from `est` (wrong_sign_means: the set's, set_meta). With
    person_model "inferred", beta is est.person's posterior mean and the person's intervals and lapse rate follow;
    attention_checks (the session's, or None with checks off) is written as given and read by the verdict;
    participants (a study of several people: study_status.participant_rows) is written as given, and the person
    fields are then null."""
    person = getattr(est, "person", None) if person_model == "inferred" and participants is None else None
    if person_model == "inferred" and person is None and participants is None:
        raise ValueError("person_model 'inferred' needs an estimate with the person's β and lapse rate (est.person)")
    record = {
        "schema_version": SCHEMA_VERSION,
        "feature_names": list(est.names),
        "w_scaled": np.asarray(est.mean).tolist(),
        "w_scaled_std": np.asarray(est.std).tolist(),
        "w_raw": np.asarray(est.w_raw).tolist(),
        "scale": np.asarray(scale).tolist(),
        "scaling": scaling,
        "n_answers": est.n_answers,
        "n_skipped": n_skipped,
        "n_trajectories": n_trajectories,
        "pool_rounds": pool_rounds,
        "complete": complete,
        "continued_past_target": continued_past_target,
        "stopped_because": stopped_because,
        "stop_at": stop_at,
        "expected_cosine": est.expected_cosine,
        "sign_probability": _probabilities(est.sign_probability),
        "reference_features": list(reference_features),
        "implied_sign_probability": _probabilities(est.implied_sign_probability),
        "human_seconds": human_seconds["total_s"],
        "human_seconds_detail": dict(human_seconds),
        "verdict": verdict(est, stopped_because, stop_at, wrong_sign_means=wrong_sign_means,
                           attention_checks=attention_checks)._asdict(),
        "belief": belief,
        "optimizer": optimizer,
        "beta": beta if person is None else float(person.beta),
        "person_model": person_model,
        "beta_90": None if person is None else [float(v) for v in person.beta_90],
        "lapse": None if person is None else float(person.lapse),
        "lapse_90": None if person is None else [float(v) for v in person.lapse_90],
        "attention_checks": None if attention_checks is None else dict(attention_checks),
        "diagnostics": dict(diagnostics),
        "note": NOTE,
    }
    if participants is not None:
        record["participants"] = [dict(p) for p in participants]
    return record


def write_weights_json(path: str | Path, record: Mapping[str, Any]) -> Path:
    """Write a weights.json record atomically, checked first as the reader checks it (WeightsFileError: nothing is
    written). A record without schema_version gets the current one; a record of another version is refused."""
    path = Path(path)
    out = {"schema_version": SCHEMA_VERSION, **record}
    if out["schema_version"] != SCHEMA_VERSION:
        raise WeightsFileError(f"{path}: only schema_version {SCHEMA_VERSION} is written, got "
                               f"{_shown(out['schema_version'])}")
    parse_weights_json(out, str(path))
    atomic_write_json(path, out)
    return path


def read_weights_json(path: str | Path) -> WeightsRecord:
    """The record of the weights.json at `path`, every field checked; WeightsFileError (one line naming the file)
    when it cannot be read, is not JSON, or a field is missing or malformed."""
    try:
        text = Path(path).read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise WeightsFileError(f"{path}: cannot be read: {exc}") from exc
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise WeightsFileError(f"{path}: not JSON: {exc}") from exc
    return parse_weights_json(data, str(path))


class _Invalid(Exception):
    """A field's value is not what it must be; the message says what it must be."""


def _shown(value: Any, limit: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _count(v: Any) -> int:
    if not _is_int(v) or v < 0:
        raise _Invalid("a whole number >= 0")
    return v


def _flag(v: Any) -> bool:
    if not isinstance(v, bool):
        raise _Invalid("true or false")
    return v


def _text(v: Any) -> str:
    if not isinstance(v, str) or not v:
        raise _Invalid("a non-empty string")
    return v


def _string(v: Any) -> str:
    if not isinstance(v, str):
        raise _Invalid("a string")
    return v


def _finite(v: Any) -> float:
    if not _is_number(v) or not math.isfinite(v):
        raise _Invalid("a finite number")
    return v


def _nullable(check: Callable[[Any], Any], what: str) -> Callable[[Any], Any]:
    def read(v: Any) -> Any:
        if v is None:
            return None
        try:
            return check(v)
        except _Invalid:
            raise _Invalid(f"{what} or null") from None
    return read


def _names(v: Any) -> tuple[str, ...]:
    if not isinstance(v, list) or not v or not all(isinstance(n, str) and n for n in v) or len(set(v)) < len(v):
        raise _Invalid("a list of distinct non-empty feature names")
    return tuple(v)


def _vector(d: int, positive: bool = False) -> Callable[[Any], tuple[float, ...]]:
    def read(v: Any) -> tuple[float, ...]:
        if (not isinstance(v, list) or len(v) != d
                or not all(_is_number(x) and math.isfinite(x) and (x > 0 or not positive) for x in v)):
            raise _Invalid(f"a list of {d} finite{' positive' if positive else ''} numbers, one per feature")
        return tuple(v)
    return read


def _probability_list(d: int) -> Callable[[Any], tuple[float | None, ...]]:
    def read(v: Any) -> tuple[float | None, ...]:
        if not isinstance(v, list) or len(v) != d or not all(x is None or (_is_number(x) and 0 <= x <= 1) for x in v):
            raise _Invalid(f"a list of {d} probabilities (or null), one per feature")
        return tuple(v)
    return read


def _subset_of(names: tuple[str, ...]) -> Callable[[Any], tuple[str, ...]]:
    def read(v: Any) -> tuple[str, ...]:
        if not isinstance(v, list) or not all(isinstance(n, str) and n in names for n in v):
            raise _Invalid("a list of names from feature_names")
        return tuple(v)
    return read


def _scaling(v: Any) -> str:
    if v not in (*SCALINGS, "none"):
        raise _Invalid(f"one of {', '.join((*SCALINGS, 'none'))}")
    return v


def _seconds_total(v: Any) -> float:
    if not _is_number(v) or not math.isfinite(v) or v < 0:
        raise _Invalid("a number of seconds >= 0")
    return v


def _seconds_detail(version: int) -> Callable[[Any], dict[str, float | int]]:
    keys = (*SECONDS_KEYS, "n_skipped") if version >= 1 else SECONDS_KEYS

    def read(v: Any) -> dict[str, float | int]:
        if (not isinstance(v, dict) or not all(k in v for k in keys)
                or not all(_is_number(x) and math.isfinite(x) and x >= 0 for x in v.values())):
            raise _Invalid(f"an object of seconds and counts >= 0 with {', '.join(keys)}")
        pace = [k for k in PACE_KEYS if k in v]
        if pace and (len(pace) < len(PACE_KEYS) or not v["pace_playback_speed"] > 0):
            raise _Invalid(f"an object whose pace has both {' and '.join(PACE_KEYS)} (playback speed > 0)")
        return dict(v)
    return read


def _verdict(v: Any) -> Verdict:
    lists = ("determined", "undetermined", "warnings", "lines")
    if (not isinstance(v, dict) or not isinstance(v.get("trustworthy"), bool)
            or not all(isinstance(v.get(k), list) and all(isinstance(s, str) for s in v[k]) for k in lists)):
        raise _Invalid("an object with trustworthy (true or false) and lists of strings " + ", ".join(lists))
    return Verdict(v["trustworthy"], *(list(v[k]) for k in lists))


def _person_model(v: Any) -> str:
    if v not in PERSON_MODELS:
        raise _Invalid(f"one of {', '.join(PERSON_MODELS)}")
    return v


def _probability(v: Any) -> float:
    if not _is_number(v) or not 0 <= v <= 1:
        raise _Invalid("a probability")
    return v


def _interval(positive: bool) -> Callable[[Any], tuple[float, float]]:
    def read(v: Any) -> tuple[float, float]:
        ok = (isinstance(v, list) and len(v) == 2 and all(_is_number(x) and math.isfinite(x) for x in v)
              and v[0] <= v[1] and (v[0] > 0 if positive else 0 <= v[0] and v[1] <= 1))
        if not ok:
            raise _Invalid(f"[low, high] with {'0 < low' if positive else '0 <= low'} <= high"
                           f"{'' if positive else ' <= 1'}")
        return (v[0], v[1])
    return read


OUTCOME_WORDS: dict[str, str] = {"success": "arriving", "collision": "crashing", "timeout": "stopping short",
                                 "long_time": "running out of time"}
CHECK_LISTS: tuple[str, ...] = ("asked", "answered", "passed", "failed")


def check_failure(chosen: str, over: str, query_id: int) -> str:
    """One failed attention check in words, from the outcomes of the drive chosen and the better one: "crashing over
    arriving in query 12"; "the worse drive in query 12" where the outcomes do not tell them apart."""
    a, b = OUTCOME_WORDS.get(chosen), OUTCOME_WORDS.get(over)
    what = f"{a} over {b}" if a and b and a != b else "the worse drive"
    return f"{what} in query {query_id}"


def _attention_checks(v: Any) -> dict[str, Any]:
    ids = {k: v.get(k) for k in CHECK_LISTS} if isinstance(v, dict) else {}
    ok = (isinstance(v, dict) and _is_int(v.get("every")) and v["every"] >= 1
          and all(isinstance(x, list) and all(_is_int(i) and i >= 0 for i in x) and len(set(x)) == len(x)
                  for x in ids.values()) and len(ids) == len(CHECK_LISTS)
          and set(ids["answered"]) <= set(ids["asked"]) and set(ids["passed"]) | set(ids["failed"]) <= set(
              ids["answered"]) and not set(ids["passed"]) & set(ids["failed"])
          and isinstance(v.get("failures"), list) and all(isinstance(x, str) for x in v["failures"])
          and len(v["failures"]) == len(ids["failed"]))
    if not ok:
        raise _Invalid("an object with every (>= 1), lists of distinct query ids asked ⊇ answered ⊇ passed, failed "
                       "(disjoint), and failures (one string per failed check)")
    return dict(v)


PARTICIPANT_KEYS: tuple[str, ...] = ("name", "n_answered", "beta", "beta_90", "lapse", "lapse_90", "agreement",
                                     "flags", "excluded")


def _participants(v: Any) -> tuple[dict[str, Any], ...]:
    def one(p: Any) -> bool:
        return (isinstance(p, dict) and all(k in p for k in PARTICIPANT_KEYS) and isinstance(p["name"], str)
                and bool(p["name"]) and _is_int(p["n_answered"]) and p["n_answered"] >= 0
                and all(p[k] is None or _is_number(p[k]) for k in ("beta", "lapse"))
                and all(p[k] is None or (isinstance(p[k], list) and len(p[k]) == 2 and all(map(_is_number, p[k])))
                        for k in ("beta_90", "lapse_90"))
                and isinstance(p["agreement"], dict) and isinstance(p["flags"], list)
                and all(f in ("random", "differs") for f in p["flags"]) and isinstance(p["excluded"], bool))

    if not isinstance(v, list) or not all(one(p) for p in v) or len({p["name"] for p in v}) != len(v):
        raise _Invalid(f"a list of objects with {', '.join(PARTICIPANT_KEYS)} (distinct names; flags among random, "
                       "differs)")
    return tuple(dict(p) for p in v)


def _diagnostics(v: Any) -> dict[str, Any]:
    ok = (isinstance(v, dict) and all(k in v for k in DIAGNOSTICS_KEYS) and isinstance(v["method"], str)
          and all(_is_number(v[k]) for k in ("ess", "rhat", "acceptance"))
          and all(_is_int(v[k]) for k in ("divergences", "grad_evals")) and isinstance(v["fallback"], bool))
    if not ok:
        raise _Invalid("an object with method (a string), ess, rhat, acceptance (numbers), divergences, grad_evals "
                       "(whole numbers) and fallback (true or false)")
    return dict(v)


def parse_weights_json(data: Any, source: str = "weights.json") -> WeightsRecord:
    """The record a weights.json's parsed JSON holds, every field checked (WeightsFileError naming `source` and the
    field otherwise). A version-0 file may lack the fields added after ORIGINAL_FIELDS; fields no record has are
    ignored."""
    if not isinstance(data, dict):
        raise WeightsFileError(f"{source}: expected a JSON object, got {_shown(data)}")
    version = data.get("schema_version", 0)
    if not _is_int(version) or not 0 <= version <= SCHEMA_VERSION:
        raise WeightsFileError(f"{source}: schema_version must be a whole number from 0 to {SCHEMA_VERSION} (this "
                               f"prefnav reads no later one), got {_shown(version)}")

    def field(name: str, check: Callable[[Any], Any]) -> Any:
        if name not in data:
            if version == 0 and name not in ORIGINAL_FIELDS:
                return None
            raise WeightsFileError(f"{source}: no {name!r} field")
        try:
            return check(data[name])
        except _Invalid as exc:
            raise WeightsFileError(f"{source}: {name} must be {exc}, got {_shown(data[name])}") from None

    def person_field(name: str, check: Callable[[Any], Any], absent: Any) -> Any:
        return field(name, check) if name in data else absent  # PERSON_FIELDS: absent before they existed

    names = field("feature_names", _names)
    d = len(names)
    person_model = person_field("person_model", _person_model, "fixed")
    person = {"person_model": person_model,
              "beta_90": person_field("beta_90", _nullable(_interval(True), "[low, high]"), None),
              "lapse": person_field("lapse", _nullable(_probability, "a probability"), None),
              "lapse_90": person_field("lapse_90", _nullable(_interval(False), "[low, high]"), None)}
    given = [k for k in PERSON_FIELDS[1:] if person[k] is not None]
    several = person_field("participants", _participants, None)
    if several is not None and given:
        raise WeightsFileError(f"{source}: a study of several people has each one's β and lapse rate under "
                               f"participants, but {', '.join(given)} are given (must be null)")
    if person_model == "inferred" and several is None and len(given) < len(PERSON_FIELDS) - 1:
        raise WeightsFileError(f"{source}: person_model is inferred but "
                               f"{', '.join(k for k in PERSON_FIELDS[1:] if k not in given)} are null or missing")
    if person_model == "fixed" and given:
        raise WeightsFileError(f"{source}: person_model is fixed but {', '.join(given)} are given (must be null)")
    return WeightsRecord(
        schema_version=version,
        feature_names=names,
        w_scaled=field("w_scaled", _vector(d)),
        w_scaled_std=field("w_scaled_std", _vector(d)),
        w_raw=field("w_raw", _vector(d)),
        scale=field("scale", _vector(d, positive=True)),
        scaling=field("scaling", _scaling),
        n_answers=field("n_answers", _count),
        n_skipped=field("n_skipped", _count),
        n_trajectories=field("n_trajectories", _count),
        pool_rounds=field("pool_rounds", _count),
        complete=field("complete", _flag),
        continued_past_target=field("continued_past_target", _flag),
        stopped_because=field("stopped_because", _nullable(_text, "a non-empty string")),
        stop_at=field("stop_at", _nullable(_finite, "a finite number")),
        expected_cosine=field("expected_cosine", _finite),
        sign_probability=field("sign_probability", _probability_list(d)),
        reference_features=field("reference_features", _subset_of(names)),
        implied_sign_probability=field("implied_sign_probability", _probability_list(d)),
        human_seconds=field("human_seconds", _seconds_total),
        human_seconds_detail=field("human_seconds_detail", _seconds_detail(version)),
        verdict=field("verdict", _verdict),
        belief=field("belief", _text),
        optimizer=field("optimizer", _text),
        beta=field("beta", _finite),
        diagnostics=field("diagnostics", _diagnostics),
        note=field("note", _string),
        attention_checks=person_field("attention_checks", _nullable(_attention_checks, "an object"), None),
        participants=several,
        **person,
    )


# ---------------------------------------------------------------------------------------------- reward weights


@dataclass(frozen=True)
class RewardWeights:
    """w_raw applied to the raw step features φ_t named `feature_names`; `source` says where they came from."""

    w_raw: tuple[float, ...]
    source: str = ""
    feature_names: tuple[str, ...] = FEATURE_NAMES

    def __post_init__(self) -> None:
        names = check_names(self.feature_names)
        object.__setattr__(self, "feature_names", names)
        w = np.asarray(self.w_raw, dtype=np.float64)
        if w.shape != (len(names),):
            raise ValueError(f"{w.size} weights for the {len(names)} features {list(names)}")
        if not np.all(np.isfinite(w)):
            raise ValueError(f"weights must be finite, got {list(self.w_raw)}")
        if not np.any(w):
            raise ValueError("weights are all zero: the reward would be 0 for everything")
        object.__setattr__(self, "w_raw", tuple(float(x) for x in w))

    @property
    def array(self) -> np.ndarray:
        return np.asarray(self.w_raw, dtype=np.float64)

    def aligned(self, feature_names: Sequence[str]) -> RewardWeights:
        """The same weights in the order of `feature_names`; ValueError naming missing / extra features."""
        w = align(self.w_raw, self.feature_names, tuple(feature_names), what=f"the weights ({self.source})")
        return RewardWeights(tuple(w), self.source, tuple(feature_names))

    def to_json(self) -> dict:
        return {"feature_names": list(self.feature_names), "w_raw": list(self.w_raw), "source": self.source}


def weights_from_record(record: dict) -> RewardWeights | None:
    """The reward weights a training folder's config.json holds (None: the env's own reward); ValueError / KeyError /
    TypeError when they are unusable. A record from before feature_names is over FEATURE_NAMES."""
    if record["w_raw"] is None:
        return None
    return RewardWeights(tuple(record["w_raw"]), source=str(record.get("weights_source") or "config.json"),
                         feature_names=tuple(record.get("feature_names") or FEATURE_NAMES))


def load_weights(spec: str | Path, allow_incomplete: bool = False,
                 feature_names: Sequence[str] | None = None) -> RewardWeights:
    """`spec` is a preset name (named_weights.PRESETS) or the path of a weights.json (only its w_raw, feature_names
    and whether the study is complete are read: a hand-written file of those is enough); with `feature_names`, the
    weights are matched to them by name. Raises ValueError on a bad file, on names that do not match, and on a
    study that is not complete (`complete` false or no answers) unless allow_incomplete."""
    weights = _read_reward_weights(spec, allow_incomplete)
    return weights if feature_names is None else weights.aligned(feature_names)


def _read_reward_weights(spec: str | Path, allow_incomplete: bool) -> RewardWeights:
    spec_s = str(spec)
    if spec_s in PRESETS:
        p = PRESETS[spec_s]
        return RewardWeights(p.values, source=spec_s, feature_names=p.feature_names)
    if spec_s == DEFAULT:
        raise ValueError("'default' is the env's own reward, not a weight vector")
    path = Path(spec)
    if not path.is_file():
        raise ValueError(f"weights: {spec_s!r} is neither a preset ({', '.join(sorted(PRESETS))}) nor an existing "
                         "file")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not JSON: {exc}") from exc
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a JSON object")
    if "w_raw" not in data:
        raise ValueError(f"{path}: no 'w_raw' field")
    names, raw = data.get("feature_names"), data["w_raw"]
    if not isinstance(names, list):
        raise ValueError(f"{path}: feature_names must be a list of names, got {names!r}")
    if not isinstance(raw, list) or not all(isinstance(x, int | float) and not isinstance(x, bool) for x in raw):
        raise ValueError(f"{path}: w_raw must be a list of {len(names)} numbers, one per feature of feature_names, "
                         f"got {raw!r}")
    if not allow_incomplete and (data.get("complete") is False or data.get("n_answers") == 0):
        raise ValueError(f"{path}: the study is not complete ({data.get('n_answers')} answers): finish it, or "
                         "pass --allow-incomplete to train on its current estimate")
    try:
        return RewardWeights(tuple(float(x) for x in raw), source=str(path), feature_names=tuple(names))
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from exc
