"""Query selection for pools of any size: candidate pairs where the belief disagrees, scored exactly, never C(N, 2)."""

from __future__ import annotations

from collections.abc import Callable, Collection
from dataclasses import dataclass

import numpy as np

from prefnav.querying import acquisition

Pair = tuple[int, int]
# per-pair cost: (K, 2) drive index pairs (i < j) → (K,) > 0 modelled seconds (information_rate's cost)
CostFn = Callable[[np.ndarray], np.ndarray]

EXACT_BELOW = 20_000  # pairs: a 200-drive pool (19,900 pairs) is scored over all of its pairs
RATE_OPTIMIZERS = ("information_rate", "sign_information_rate")


@dataclass(frozen=True)
class CandidateConfig:
    """How large pools are searched: the candidate set's parts (counts per selection) and where it takes over."""

    split_directions: int = 14  # directions w_a − w_b of random pairs of belief samples
    principal_directions: int = 4  # the belief samples' principal axes (largest variance first)
    sample_directions: int = 4  # belief samples w_m themselves
    feature_axes: bool = True  # each feature's own axis as a direction
    extremes: int = 20  # k: the k highest and k lowest drives along each direction, all k² cross pairs
    neighbour_directions: int = 4  # sorted orders: the posterior mean's reward and (the rest) samples' rewards
    neighbour_offsets: tuple[int, ...] = (1, 2, 3, 5, 8, 13)  # rank distances of the neighbour pairs
    neighbours_per_offset: int = 96  # random positions in each order, per offset
    neighbour_pool: int = 8192  # the sorted orders are of a uniform subset of at most this many drives
    random_pairs: int = 2048  # uniform pairs
    exact_below: int = EXACT_BELOW  # pools with at most this many pairs are scored over all of them
    block: int = 4096  # the candidate set is padded to a multiple of this (one compiled score per feature count)

    def __post_init__(self) -> None:
        counts = ("split_directions", "principal_directions", "sample_directions", "neighbour_directions",
                  "neighbours_per_offset", "neighbour_pool", "random_pairs", "exact_below")
        for name in counts:
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 0:
                raise ValueError(f"{name} must be an integer >= 0, got {getattr(self, name)!r}")
        if not isinstance(self.extremes, int) or self.extremes < 1:
            raise ValueError(f"extremes must be an integer >= 1, got {self.extremes!r}")
        if not isinstance(self.block, int) or self.block < 64:
            raise ValueError(f"block must be an integer >= 64, got {self.block!r}")
        if any(not isinstance(g, int) or g < 1 for g in self.neighbour_offsets):
            raise ValueError(f"neighbour_offsets must be integers >= 1, got {self.neighbour_offsets!r}")
        if self.random_pairs < 1:
            raise ValueError("random_pairs must be >= 1 (the random optimizer and the fallback draw from them)")

    def n_directions(self, d: int) -> int:
        """L: the directions whose extremes pair up, for d features."""
        return (self.split_directions + min(self.principal_directions, d) + self.sample_directions
                + (d if self.feature_axes else 0))

    def capacity(self, d: int) -> int:
        """K: the rows every candidate selection scores (at least as many as it can draw), for d features."""
        most = (self.n_directions(d) * self.extremes ** 2 + self.random_pairs
                + self.neighbour_directions * len(self.neighbour_offsets) * self.neighbours_per_offset)
        return -(-most // self.block) * self.block


DEFAULT = CandidateConfig()


def n_pairs(n: int) -> int:
    """C(n, 2)."""
    return n * (n - 1) // 2


def pair_keys(pairs: np.ndarray, n: int) -> np.ndarray:
    """(K,) int64 key lo · n + hi of each pair (either order)."""
    pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
    lo, hi = pairs.min(axis=1), pairs.max(axis=1)
    return lo * n + hi


def _keys_of(pairs: Collection[Pair], n: int) -> np.ndarray:
    if not pairs:
        return np.zeros(0, np.int64)
    return pair_keys(np.array(list(pairs), np.int64), n)


def pairs_of_keys(keys: np.ndarray, n: int) -> np.ndarray:
    """(K, 2) int64 pairs (i < j) of keys i · n + j."""
    keys = np.asarray(keys, np.int64)
    return np.stack([keys // n, keys % n], axis=1)


def _unit_rows(a: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(a, axis=1, keepdims=True)
    return a / np.where(norm > 0, norm, 1.0)


def directions(w: np.ndarray, rng: np.random.Generator, config: CandidateConfig = DEFAULT) -> np.ndarray:
    """(L, d) unit directions along which drives' extremes make informative pairs: w_a − w_b of random sample pairs,
    the samples' principal axes, single samples and the feature axes (config.n_directions(d) rows; a degenerate
    direction, as w_a − w_b of equal samples, is a zero row)."""
    w = np.asarray(w, np.float64)
    m, d = w.shape
    parts = []
    if config.split_directions:
        a = rng.integers(m, size=config.split_directions)
        b = (a + 1 + rng.integers(max(m - 1, 1), size=config.split_directions)) % m
        parts.append(w[a] - w[b])
    k = min(config.principal_directions, d) if m > 1 else 0
    if k:
        _, vecs = np.linalg.eigh(np.cov(w, rowvar=False).reshape(d, d))  # ascending eigenvalues
        parts.append(vecs[:, ::-1][:, :k].T)
    if config.sample_directions:
        parts.append(w[rng.integers(m, size=config.sample_directions)])
    if config.feature_axes:
        parts.append(np.eye(d))
    return _unit_rows(np.concatenate(parts, axis=0)) if parts else np.zeros((0, d))


def extreme_pairs(phi: np.ndarray, dirs: np.ndarray, k: int) -> np.ndarray:
    """(L · k², 2) pairs (top drive, bottom drive) of the k highest and k lowest drives along each direction
    (self pairs, possible when 2k > N, are kept; dedupe_pairs removes them)."""
    n = len(phi)
    k = min(k, n)
    if len(dirs) == 0:
        return np.zeros((0, 2), np.int64)
    proj = np.asarray(dirs, np.float32) @ np.asarray(phi, np.float32).T  # (L, N)
    if k < n:  # the k-th value by a partition of the values (twice as fast as argpartition), then the drives up to it
        bottom = np.stack([_lowest(row, k) for row in proj])
        np.negative(proj, out=proj)
        top = np.stack([_lowest(row, k) for row in proj])
    else:
        top = bottom = np.broadcast_to(np.arange(n), proj.shape)
    grid = np.stack([np.repeat(top, k, axis=1), np.tile(bottom, (1, k))], axis=-1)  # (L, k², 2)
    return grid.reshape(-1, 2).astype(np.int64)


def _lowest(values: np.ndarray, k: int) -> np.ndarray:
    """Indices of k lowest values (k < len(values); among ties at the k-th value, the first ones)."""
    kth = np.partition(values, k - 1)[k - 1]
    below = np.flatnonzero(values < kth)
    return np.concatenate([below, np.flatnonzero(values == kth)[:k - len(below)]])


def neighbour_pairs(phi: np.ndarray, w: np.ndarray, rng: np.random.Generator, config: CandidateConfig = DEFAULT
                    ) -> np.ndarray:
    """Pairs near-adjacent in the sorted reward, under the posterior mean (first) and random samples, of a uniform
    subset of at most config.neighbour_pool drives (near ties in the subset are near ties in the pool):
    config.neighbours_per_offset random positions per offset in config.neighbour_offsets, per order."""
    n = len(phi)
    w = np.asarray(w, np.float64)
    if config.neighbour_directions == 0 or n < 2:
        return np.zeros((0, 2), np.int64)
    pool = np.arange(n) if n <= config.neighbour_pool else np.sort(rng.choice(n, config.neighbour_pool,
                                                                                replace=False))
    dirs = np.concatenate([w.mean(axis=0, keepdims=True), w[rng.integers(len(w), size=config.neighbour_directions
                                                                          - 1)]])
    orders = pool[np.argsort(np.asarray(dirs, np.float32) @ np.asarray(phi[pool], np.float32).T, axis=1)]
    out = []
    m = len(pool)
    for order in orders:
        for g in config.neighbour_offsets:
            if g >= m:
                continue
            pos = rng.integers(m - g, size=config.neighbours_per_offset)
            out.append(np.stack([order[pos], order[pos + g]], axis=1))
    return np.concatenate(out, axis=0).astype(np.int64) if out else np.zeros((0, 2), np.int64)


def random_pairs(n: int, count: int, rng: np.random.Generator) -> np.ndarray:
    """(count, 2) uniform pairs of distinct drives (each unordered pair equally likely)."""
    i = rng.integers(n, size=count)
    j = (i + 1 + rng.integers(n - 1, size=count)) % n
    return np.stack([i, j], axis=1).astype(np.int64)


def dedupe_pairs(pairs: np.ndarray, n: int) -> np.ndarray:
    """The distinct pairs (i < j; self pairs dropped), in key order."""
    keys = np.unique(pair_keys(pairs, n))
    keys = keys[keys // n != keys % n]
    return pairs_of_keys(keys, n)


def candidate_pairs(optimizer: str, w: np.ndarray, phi: np.ndarray, rng: np.random.Generator,
                    config: CandidateConfig = DEFAULT) -> np.ndarray:
    """The distinct candidate pairs (at most config.capacity(d), i < j) a selection over a large pool scores, built
    in O(N·L + K): extreme_pairs along `directions` (large differences that split the belief: what MI and expected
    cosine favour), neighbour_pairs (near ties under the mean: volume removal's best) and uniform random_pairs
    (exploration); only uniform pairs for the random optimizer."""
    n = len(phi)
    if optimizer == "random":
        return dedupe_pairs(random_pairs(n, config.capacity(phi.shape[1]), rng), n)
    parts = [extreme_pairs(phi, directions(w, rng, config), config.extremes),
             neighbour_pairs(phi, w, rng, config),
             random_pairs(n, config.random_pairs, rng)]
    return dedupe_pairs(np.concatenate(parts, axis=0), n)


def open_pairs(keys: np.ndarray, excluded: np.ndarray, skipped: np.ndarray) -> np.ndarray:
    """(K,) bool over pair keys: not excluded; when none is left, all but the skipped ones (repeats rather than a
    stall, never a skipped pair) — the rule a study's planner applies over all pairs."""
    available = ~np.isin(keys, excluded) if len(excluded) else np.ones(len(keys), bool)
    if not available.any():
        available = ~np.isin(keys, skipped) if len(skipped) else np.ones(len(keys), bool)
    return available


def under_appearances(available: np.ndarray, pairs: np.ndarray, shown: np.ndarray | None,
                      max_appearances: int | None, b: int) -> np.ndarray:
    """The available pairs whose drives were both shown fewer than max_appearances times, while at least b such
    pairs remain; else all the available ones (the bound gives way). shown: (N,) appearances per drive."""
    if shown is None or not max_appearances:
        return available
    fresh = np.asarray(shown) < max_appearances
    fresh_pairs = available & fresh[pairs[:, 0]] & fresh[pairs[:, 1]]
    return fresh_pairs if fresh_pairs.sum() >= b else available


def _pad(a: np.ndarray, rows: int, value: float) -> np.ndarray:
    out = np.full((rows,) + a.shape[1:], value, dtype=a.dtype)
    out[:len(a)] = a
    return out


def thompson_pairs(w: np.ndarray, phi: np.ndarray, b: int, rng: np.random.Generator, unavailable: set[Pair],
                   tries: int = 16) -> np.ndarray:
    """(≤ b, 2) Thompson pairs over a pool of any size: the argmax drives under two independent samples (the
    second best under the second sample if they coincide), an unavailable or repeated pair redrawn up to `tries`
    times, then a uniform available pair (by rejection, never by enumerating pairs)."""
    n = len(phi)
    w = np.asarray(w, np.float64)
    taken = set(unavailable)
    chosen: list[Pair] = []
    budget = n_pairs(n) - len(taken)
    for _ in range(min(b, max(budget, 0))):
        pair = None
        for _ in range(tries):
            i, j = rng.choice(len(w), size=2, replace=False)
            a = int(np.argmax(phi @ w[i]))
            rb = phi @ w[j]
            top2 = np.argpartition(-rb, 1)[:2] if n > 2 else np.argsort(-rb)[:2]
            top2 = top2[np.argsort(-rb[top2])]
            c = int(top2[0] if top2[0] != a else top2[1])
            p = (min(a, c), max(a, c))
            if p not in taken:
                pair = p
                break
        for _ in range(64 * tries):
            if pair is not None:
                break
            i, j = (int(v) for v in random_pairs(n, 1, rng)[0])
            p = (min(i, j), max(i, j))
            pair = p if p not in taken else None
        if pair is None:
            break
        taken.add(pair)
        chosen.append(pair)
    return np.array(chosen, np.int64).reshape(-1, 2)


def _checked(optimizer: str, w: np.ndarray, phi: np.ndarray, b: int) -> None:
    if optimizer not in acquisition.OPTIMIZERS:
        raise ValueError(f"unknown optimizer {optimizer!r}; choose from {acquisition.OPTIMIZERS}")
    if np.ndim(w) != 2 or np.ndim(phi) != 2 or np.shape(w)[1] != np.shape(phi)[1]:
        raise ValueError(f"w (M, d) and phi (N, d) must share d, got {np.shape(w)} and {np.shape(phi)}")
    if len(phi) < 2:
        raise ValueError("a pool needs at least 2 drives")
    if b < 1:
        raise ValueError(f"b must be >= 1, got {b}")


def choose_pairs(optimizer: str, w: np.ndarray, phi: np.ndarray, beta: float | np.ndarray, delta: float, b: int,
                 rng: np.random.Generator, *, lapse: np.ndarray | None = None,
                 excluded: Collection[Pair] = frozenset(), skipped: Collection[Pair] = frozenset(),
                 cost_fn: CostFn | None = None, batch_method: str = "greedy", shown: np.ndarray | None = None,
                 max_appearances: int | None = None, config: CandidateConfig = DEFAULT) -> np.ndarray:
    """(≤ b, 2) int64 pairs (i < j) of drives to ask next, the batch method's best first.

    optimizer: a name in OPTIMIZERS; w (M, d) belief samples (all of them: the score thins them as a study does);
    phi (N, d) drives in learning units; beta one number or (M,) per sample, lapse None or (M,); delta the weak
    threshold. excluded: pairs not to ask (asked or pending; either order), skipped: pairs never to ask again —
    when every pair is excluded, the skipped ones alone are. shown (N,) appearances per drive with max_appearances:
    pairs of drives shown that often are left out while b others remain. cost_fn: (K, 2) pairs → (K,) seconds, for
    information_rate and sign_information_rate (None: bits per query). A pool of at most config.exact_below pairs
    is scored over all its pairs (OPTIMIZERS[optimizer].choose); a larger one over candidate_pairs."""
    _checked(optimizer, w, phi, b)
    phi = np.asarray(phi)
    n = len(phi)
    opt = acquisition.OPTIMIZERS[optimizer]
    skipped_keys = _keys_of(skipped, n)
    excluded_keys = np.union1d(_keys_of(excluded, n), skipped_keys)
    rate = cost_fn if optimizer in RATE_OPTIMIZERS else None
    if n_pairs(n) <= config.exact_below:
        pairs = acquisition.all_pairs(n)
        available = open_pairs(pair_keys(pairs, n), excluded_keys, skipped_keys)
        available = under_appearances(available, pairs, shown, max_appearances, b)
        cost_s = None if rate is None else np.asarray(rate(pairs), np.float64)
        c = acquisition.Candidates(w, phi, pairs, acquisition.pair_differences(phi, pairs), beta, delta, cost_s,
                                   lapse)
        return pairs[opt.choose(c, b, available, batch_method, rng)].astype(np.int64).reshape(-1, 2)
    if isinstance(opt, acquisition.Thompson):
        unavailable = {tuple(p) for p in pairs_of_keys(excluded_keys, n).tolist()}
        if shown is not None and max_appearances:
            worn = set(np.flatnonzero(np.asarray(shown) >= max_appearances).tolist())
            return _thompson_within(w, phi, b, rng, unavailable, worn)
        return thompson_pairs(w, phi, b, rng, unavailable)
    pairs = candidate_pairs(optimizer, w, phi, rng, config)
    available = open_pairs(pair_keys(pairs, n), excluded_keys, skipped_keys)
    available = under_appearances(available, pairs, shown, max_appearances, b)
    rows = config.capacity(phi.shape[1])
    x = _pad(acquisition.pair_differences(phi, pairs), rows, 0.0)
    cost_s = None if rate is None else _pad(np.asarray(rate(pairs), np.float64), rows, 1.0)
    c = acquisition.Candidates(w, phi, _pad(pairs, rows, 0), x, beta, delta, cost_s, lapse)
    chosen = opt.choose(c, b, _pad(available, rows, False), batch_method, rng)
    return pairs[np.asarray(chosen, np.int64)].reshape(-1, 2)


def _thompson_within(w: np.ndarray, phi: np.ndarray, b: int, rng: np.random.Generator, unavailable: set[Pair],
                     worn: set[int]) -> np.ndarray:
    """Thompson pairs avoiding drives shown max_appearances times (a pair with a worn drive counts as unavailable
    for the draws); the bound gives way (plain thompson_pairs) when fewer than two drives are fresh."""
    if len(phi) - len(worn) < 2:
        return thompson_pairs(w, phi, b, rng, unavailable)
    fresh = np.setdiff1d(np.arange(len(phi)), np.fromiter(worn, np.int64, len(worn)))
    local = {(int(np.searchsorted(fresh, i)), int(np.searchsorted(fresh, j))) for i, j in unavailable
             if i not in worn and j not in worn}
    return fresh[thompson_pairs(w, phi[fresh], b, rng, local)].reshape(-1, 2)
