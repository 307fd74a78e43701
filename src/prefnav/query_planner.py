"""The query planner: which pairs of drives a study may still ask, and the round of queries it asks next.

Pairs are (low, high) drive indices in `acquisition.all_pairs(n)` order; a query may show a pair either way round.
A pair already asked is not asked again unless `allow_repeats` (then only a pending one is excluded), until every
pair has been asked: then repeats are allowed rather than stall, but a skipped pair is never asked again.
`max_appearances` keeps each drive to that many queries while enough fresh pairs remain. A round of b pairs draws
from `round_rng(seed, round_no)`: first the optimizer's choice, then one A/B flip per pair, in order.
"""

from __future__ import annotations

from collections.abc import Collection, Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from prefnav.querying import acquisition, batch
from prefnav.study_log import Query, Skip

__all__ = ["PlannerSettings", "appearances", "available_pairs", "new_round", "pair_index", "round_rng",
           "round_size", "shown_in_random_order", "skipped_pairs", "taken_pairs", "within_appearances"]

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

    def __post_init__(self) -> None:
        if self.batch_size < 1:
            raise ValueError("batch_size must be >= 1")
        if self.batch_method not in batch.BATCH_METHODS:
            raise ValueError(f"unknown batch method {self.batch_method!r}; choose from {batch.BATCH_METHODS}")
        if self.max_appearances < 0:
            raise ValueError("max_appearances must be >= 0")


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


def new_round(candidates: acquisition.Candidates, optimizer: str, settings: PlannerSettings,
              asked: Mapping[int, Query], pending: Sequence[Query], skips: Sequence[Skip], b: int) -> list[Query]:
    """The b queries of the next round (ids following the asked ones), chosen by `optimizer` among the available
    pairs of candidates.pairs (all_pairs of the pool's n drives). Nothing is written."""
    n = len(candidates.phi)
    skipped = skipped_pairs(asked, skips)  # never asked again, repeats or not
    taken = taken_pairs(asked.values() if not settings.allow_repeats else pending, skipped)
    round_no = len(asked)
    rng = round_rng(settings.seed, round_no)
    available = available_pairs(candidates.pairs, n, taken, skipped)
    if settings.max_appearances:
        available = within_appearances(available, candidates.pairs, appearances(asked.values(), n),
                                       settings.max_appearances, b)
    chosen = acquisition.OPTIMIZERS[optimizer].choose(candidates, b, available, settings.batch_method, rng)
    pairs = [(int(candidates.pairs[i][0]), int(candidates.pairs[i][1])) for i in chosen]
    return shown_in_random_order(pairs, rng, first_id=round_no)
