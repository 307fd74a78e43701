"""The query planner: which pairs of drives a study may still ask, and the round of queries it asks next.

Pairs are (low, high) drive indices in `acquisition.all_pairs(n)` order; a query may show a pair either way round.
A pair already asked is not asked again unless `allow_repeats` (then only a pending one is excluded), until every
pair has been asked: then repeats are allowed rather than stall, but a skipped pair is never asked again.
`max_appearances` keeps each drive to that many queries while enough fresh pairs remain. A round of b pairs draws
from `round_rng(seed, round_no)`: first the optimizer's choice, then one A/B flip per pair, in order.

Attention checks (`check_every` K > 0): query ids K−1, 2K−1, … (every K-th query) are **check pairs** not yet asked
while one remains (`check_pairs`: pairs of one designed route group whose better drive every reward with the set's
declared signs agrees on). A round holding such a slot first draws its check pairs from the round's generator, then
the optimizer chooses the rest among the other available pairs; the A/B flips follow in id order. A round without a
check slot draws exactly as it does with checks off.

A pool of more than `PlannerSettings.exact_below` pairs is never held as all its pairs: `plan_large_round` applies
the same rules with the optimizer's choice made by `candidates.choose_pairs` over a fixed-size candidate set.
"""

from __future__ import annotations

from collections.abc import Collection, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from prefnav.querying import acquisition, batch, candidates
from prefnav.study_log import Query, Skip

__all__ = ["AttentionChecks", "PlannerSettings", "Round", "all_pairs_fit", "appearances", "available_pairs",
           "check_pairs", "check_results", "check_slots", "new_round", "pair_index", "plan_large_round",
           "plan_round", "round_rng", "round_size", "shown_in_random_order", "skipped_pairs", "taken_pairs",
           "within_appearances"]

Pair = tuple[int, int]


@dataclass(frozen=True)
class PlannerSettings:
    """How a study chooses its queries: the seed of its rounds, b per round and how the batch is picked, whether an
    answered pair may be asked again, and the most queries one drive appears in (0: no bound)."""

    seed: int
    batch_size: int = 1
    batch_method: str = "greedy"
    allow_repeats: bool = False
    max_appearances: int = 0
    check_every: int = 0  # every K-th query is an attention check while check pairs remain (0: none)
    # a pool of at most this many pairs is held as all its pairs (plan_round); a larger one is never (plan_large_round)
    exact_below: int = candidates.EXACT_BELOW

    def __post_init__(self) -> None:
        if self.batch_size < 1:
            raise ValueError("batch_size must be >= 1")
        if self.batch_method not in batch.BATCH_METHODS:
            raise ValueError(f"unknown batch method {self.batch_method!r}; choose from {batch.BATCH_METHODS}")
        if self.max_appearances < 0:
            raise ValueError("max_appearances must be >= 0")
        if isinstance(self.check_every, bool) or not isinstance(self.check_every, int) or self.check_every < 0:
            raise ValueError(f"check_every must be a whole number >= 0, got {self.check_every!r}")
        if isinstance(self.exact_below, bool) or not isinstance(self.exact_below, int) or self.exact_below < 0:
            raise ValueError(f"exact_below must be a whole number >= 0, got {self.exact_below!r}")

    def all_pairs_fit(self, n: int) -> bool:
        """Whether a pool of n drives is held as all its pairs (C(n, 2) <= exact_below)."""
        return all_pairs_fit(n, self.exact_below)


def all_pairs_fit(n: int, exact_below: int = candidates.EXACT_BELOW) -> bool:
    """Whether a pool of n drives is small enough to hold all its C(n, 2) pairs: at most exact_below of them."""
    return candidates.n_pairs(n) <= exact_below


def _low_high(q: Query) -> Pair:
    return (min(q.a, q.b), max(q.a, q.b))


def pair_index(a: int, b: int, n: int) -> int:
    """The index of the pair {a, b} (either order, a ≠ b) in all_pairs(n)."""
    lo, hi = min(a, b), max(a, b)
    return lo * n - lo * (lo + 1) // 2 + hi - lo - 1


def skipped_pairs(asked: Mapping[int, Query], skips: Iterable[Skip]) -> set[Pair]:
    """The pairs of the skipped queries: never asked again."""
    return {_low_high(asked[k.query_id]) for k in skips}


def taken_pairs(excluded: Iterable[Query], skipped: set[Pair]) -> set[Pair]:
    """The pairs a new round leaves out: those of the excluded queries, and the skipped ones."""
    return {_low_high(q) for q in excluded} | skipped


def _flat(pairs: np.ndarray, n: int) -> np.ndarray:
    return pairs[:, 0] * n + pairs[:, 1]


def available_pairs(pairs: np.ndarray, n: int, taken: Collection[Pair], skipped: Collection[Pair]) -> np.ndarray:
    """(Q,) bool over pairs (all_pairs(n)): those not taken; when every pair is taken, all but the skipped ones."""
    available = np.ones(len(pairs), bool)
    if taken:
        available &= ~np.isin(_flat(pairs, n), np.array([a * n + b for a, b in taken]))
    if not available.any():  # every pair asked: allow repeats rather than stall, but never a skipped one
        available[:] = True
        if skipped:
            available &= ~np.isin(_flat(pairs, n), [a * n + b for a, b in skipped])
    return available


def appearances(asked: Iterable[Query], n: int) -> np.ndarray:
    """(n,) how many asked queries showed each drive."""
    return np.bincount([i for q in asked for i in (q.a, q.b)], minlength=n)


def within_appearances(available: np.ndarray, pairs: np.ndarray, shown: np.ndarray, max_appearances: int,
                       b: int) -> np.ndarray:
    """The available pairs whose drives were both shown fewer than max_appearances times, while at least b such
    pairs remain; else (every drive shown enough) all the available ones: the bound gives way."""
    fresh = shown < max_appearances
    fresh_pairs = available & fresh[pairs[:, 0]] & fresh[pairs[:, 1]]
    return fresh_pairs if fresh_pairs.sum() >= b else available


def round_size(batch_size: int, budget: int, n_answered: int) -> int:
    """How many queries a new round asks: a batch, or the answers left of the budget if fewer."""
    return min(batch_size, budget - n_answered)


def round_rng(seed: int, round_no: int) -> np.random.Generator:
    """The random stream of the round begun after round_no queries."""
    return np.random.default_rng([seed, 7, round_no])


def shown_in_random_order(pairs: Sequence[Pair], rng: np.random.Generator, first_id: int) -> list[Query]:
    """The chosen pairs as queries first_id, first_id + 1, …, each shown in a seeded random order so that A is not
    always the lower index (one draw per pair, in order)."""
    out = []
    for a, b in pairs:
        if rng.random() < 0.5:
            a, b = b, a
        out.append(Query(first_id + len(out), a, b))
    return out


CHECK_TOL = 1e-6  # a feature difference within CHECK_TOL × max(1, the feature's largest |Φ|) counts as zero


def _same_place(meta: Mapping[str, Any], i: int, j: int) -> bool:
    """Whether drives i and j share start and goal wherever the set records them (group numbers may repeat across
    the pools a study grew from, so the group alone is not enough)."""
    for key in ("start_xy", "goal_xy", "start", "goal"):
        seq = meta.get(key)
        if isinstance(seq, list) and i < len(seq) and j < len(seq) and seq[i] is not None and seq[j] is not None:
            a, b = np.asarray(seq[i], np.float64), np.asarray(seq[j], np.float64)
            if a.shape != b.shape or not np.allclose(a, b, rtol=0.0, atol=1e-6):
                return False
    return True


def check_pairs(phi: np.ndarray, signs: Sequence[int], meta: Mapping[str, Any]) -> dict[Pair, int]:
    """The set's check pairs: {(low, high): the better drive}. A pair is one when both drives belong to one designed
    route group (meta `group` ≥ 0, the same start and goal) and one of them dominates the other under the declared
    signs (`signs`, per feature: set_meta.implied_signs; 0: none): for every feature with a sign s the difference
    s·(Φ_i − Φ_j) is ≥ 0 (within CHECK_TOL), at least one of them is > 0, and every feature without a sign is equal
    (within CHECK_TOL; a set declares no feature irrelevant, so an unsigned difference leaves the pair open). Then
    every reward w with the declared signs prefers i (or is indifferent): a person who chooses j slipped.

    An arrival against a crash of the same route is a check pair only when the arrival also spent no more
    km/h·steps outside the speed band: velocity carries a declared sign too, and a long arrival often has more."""
    phi = np.asarray(phi, np.float64)
    signs = np.asarray(signs, np.float64)
    groups = meta.get("group")
    if not isinstance(groups, list) or len(groups) != len(phi):
        return {}
    tol = CHECK_TOL * np.maximum(1.0, np.abs(phi).max(axis=0)) if len(phi) else np.zeros(len(signs))
    signed = signs != 0
    members: dict[int, list[int]] = {}
    for i, g in enumerate(groups):
        if isinstance(g, int) and not isinstance(g, bool) and g >= 0:
            members.setdefault(g, []).append(i)
    out: dict[Pair, int] = {}
    for idx in members.values():
        for k, i in enumerate(idx):
            for j in idx[k + 1:]:
                diff = phi[i] - phi[j]
                if np.any(np.abs(diff[~signed]) > tol[~signed]) or not _same_place(meta, i, j):
                    continue
                s_diff = np.where(np.abs(diff) <= tol, 0.0, diff * signs)[signed]
                if not s_diff.any():
                    continue
                if np.all(s_diff >= 0):
                    out[(min(i, j), max(i, j))] = i
                elif np.all(s_diff <= 0):
                    out[(min(i, j), max(i, j))] = j
    return out


def check_slots(check_every: int, first_id: int, b: int) -> list[int]:
    """The positions (0..b−1) in a round of b queries from first_id whose query is an attention check: the ids
    K−1, 2K−1, … (none when check_every is 0)."""
    if not check_every:
        return []
    return [k for k in range(b) if (first_id + k + 1) % check_every == 0]


class Round(NamedTuple):
    queries: list[Query]
    checks: frozenset[int]  # the ids of its queries that are attention checks


def new_round(candidates: acquisition.Candidates, optimizer: str, settings: PlannerSettings,
              asked: Mapping[int, Query], pending: Sequence[Query], skips: Sequence[Skip], b: int,
              checks: Mapping[Pair, int] | None = None) -> list[Query]:
    """The b queries of the next round (plan_round's, without which are checks)."""
    return plan_round(candidates, optimizer, settings, asked, pending, skips, b, checks).queries


def plan_round(candidates: acquisition.Candidates, optimizer: str, settings: PlannerSettings,
               asked: Mapping[int, Query], pending: Sequence[Query], skips: Sequence[Skip], b: int,
               checks: Mapping[Pair, int] | None = None, own_asked: int | None = None) -> Round:
    """The b queries of the next round (ids following the asked ones), chosen by `optimizer` among the available
    pairs of candidates.pairs (all_pairs of the pool's n drives), and which of them are attention checks: with
    settings.check_every, each check slot (check_slots) holds a check pair (`checks`, check_pairs) never asked
    before, drawn with the round's generator, while one remains; `own_asked` (a study of several people): how many
    queries the participant it is for was asked before, whose own every K-th query is then the check. Nothing is
    written."""
    n = len(candidates.phi)
    skipped = skipped_pairs(asked, skips)  # never asked again, repeats or not
    taken = taken_pairs(asked.values() if not settings.allow_repeats else pending, skipped)
    round_no = len(asked)
    rng = round_rng(settings.seed, round_no)
    slots, chosen_checks = _round_checks(settings, asked, skipped, b, checks, rng, own_asked)
    available = available_pairs(candidates.pairs, n, taken | set(chosen_checks), skipped)
    if settings.max_appearances:
        available = within_appearances(available, candidates.pairs, appearances(asked.values(), n),
                                       settings.max_appearances, b - len(chosen_checks))
    rest: list[Pair] = []
    if b > len(chosen_checks):
        chosen = acquisition.OPTIMIZERS[optimizer].choose(candidates, b - len(chosen_checks), available,
                                                          settings.batch_method, rng)
        rest = [(int(candidates.pairs[i][0]), int(candidates.pairs[i][1])) for i in chosen]
    return _in_slots(chosen_checks, rest, slots, rng, round_no)


def plan_large_round(phi: np.ndarray, w: np.ndarray, beta: float | np.ndarray, delta: float,
                     lapse: np.ndarray | None, cost_fn: candidates.CostFn | None, optimizer: str,
                     settings: PlannerSettings, asked: Mapping[int, Query], pending: Sequence[Query],
                     skips: Sequence[Skip], b: int, checks: Mapping[Pair, int] | None = None,
                     own_asked: int | None = None) -> Round:
    """plan_round for a pool too large to hold all its pairs (settings.all_pairs_fit false): the same rules — the
    round's generator, check slots first, a pair asked (or pending, with repeats) or skipped left out, a skipped
    one never asked again, max_appearances, one A/B flip per pair — with the optimizer's choice made by
    candidates.choose_pairs over a fixed-size candidate set. Nothing of size C(N, 2) is built: the pairs left out
    are sets of the pairs asked, and cost_fn ((K, 2) pairs → (K,) seconds, for the rate optimizers) is asked only
    for the candidates. phi (N, d) the drives in learning units, w (M, d) the belief's samples, beta one number or
    (M,), lapse None or (M,)."""
    n = len(phi)
    skipped = skipped_pairs(asked, skips)
    taken = taken_pairs(asked.values() if not settings.allow_repeats else pending, skipped)
    round_no = len(asked)
    rng = round_rng(settings.seed, round_no)
    slots, chosen_checks = _round_checks(settings, asked, skipped, b, checks, rng, own_asked)
    rest: list[Pair] = []
    if b > len(chosen_checks):
        shown = appearances(asked.values(), n) if settings.max_appearances else None
        chosen = candidates.choose_pairs(optimizer, w, phi, beta, delta, b - len(chosen_checks), rng, lapse=lapse,
                                         excluded=taken | set(chosen_checks), skipped=skipped | set(chosen_checks),
                                         cost_fn=cost_fn,
                                         batch_method=settings.batch_method, shown=shown,
                                         max_appearances=settings.max_appearances or None,
                                         config=candidates.CandidateConfig(exact_below=settings.exact_below))
        rest = [(int(i), int(j)) for i, j in chosen]
    return _in_slots(chosen_checks, rest, slots, rng, round_no)


def _round_checks(settings: PlannerSettings, asked: Mapping[int, Query], skipped: set[Pair], b: int,
                  checks: Mapping[Pair, int] | None, rng: np.random.Generator, own_asked: int | None = None
                  ) -> tuple[list[int], list[Pair]]:
    """(the check slots that hold a check, the check pairs drawn for them): a check pair never asked or skipped,
    drawn with the round's generator while one remains. The slots count the study's queries, or with `own_asked`
    the participant's own."""
    slots = check_slots(settings.check_every, len(asked) if own_asked is None else own_asked, b)
    chosen_checks: list[Pair] = []
    if slots and checks:
        ever = {_low_high(q) for q in asked.values()} | skipped  # a check is never a repeat
        left = [p for p in sorted(checks) if p not in ever]
        if left:
            picks = rng.choice(len(left), size=min(len(slots), len(left)), replace=False)
            chosen_checks = [left[int(k)] for k in picks]
    return slots[:len(chosen_checks)], chosen_checks


def _in_slots(chosen_checks: list[Pair], rest: list[Pair], slots: list[int], rng: np.random.Generator,
              round_no: int) -> Round:
    """The round's queries: the checks in their slots, the optimizer's pairs in the others, each shown in a seeded
    random order."""
    pairs: list[Pair] = []
    it_checks, it_rest = iter(chosen_checks), iter(rest)
    for k in range(len(chosen_checks) + len(rest)):
        nxt = next(it_checks) if k in slots else next(it_rest, None)
        if nxt is None:  # fewer optimizer pairs than asked for: the round is shorter
            break
        pairs.append(nxt)
    queries = shown_in_random_order(pairs, rng, first_id=round_no)
    check_ids = frozenset(q.id for q, k in zip(queries, range(len(queries)), strict=True) if k in slots)
    return Round(queries, check_ids)


class AttentionChecks(NamedTuple):
    """A study's attention checks by query id: asked, answered (a skip is not), passed (the better drive chosen),
    failed (the worse one; "about the same" is neither)."""

    asked: tuple[int, ...]
    answered: tuple[int, ...]
    passed: tuple[int, ...]
    failed: tuple[int, ...]


def check_results(check_ids: Collection[int], asked: Mapping[int, Query], answers: Iterable[tuple[int, int]],
                  better: Mapping[Pair, int]) -> AttentionChecks:
    """The attention checks among `answers` ((query id, answer) standing) of the queries `check_ids` marks; better:
    check_pairs' better drive per pair."""
    ids = tuple(sorted(check_ids))
    given = {qid: a for qid, a in answers if qid in check_ids}
    passed, failed = [], []
    for qid in ids:
        if qid not in given or given[qid] == 0:
            continue
        q = asked[qid]
        chose = q.a if given[qid] > 0 else q.b
        (passed if chose == better.get(_low_high(q)) else failed).append(qid)
    return AttentionChecks(ids, tuple(q for q in ids if q in given), tuple(passed), tuple(failed))
