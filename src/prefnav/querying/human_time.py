"""A person's time per query: watching both drives as the page plays them, plus a decision time.

The page plays the two drives of a query side by side on one clock at `playback_speed` × real time; while every
drive still playing stands still or crawls (below `crawl_speed_kmh`; a drive that has ended counts as still),
the clock runs `fast_forward` times faster and the page says so. A pair's modelled cost is

    seconds(a, b) = Σ_{t < max(T_a, T_b)} dt_s / playback_speed × (1 / fast_forward if crawl_a[t] ∧ crawl_b[t])
                    + decision_s

computed for all pairs at once from one matrix product of the per-step crawl masks. fit_time_model fits the
person's own playback speed and decision time to the seconds the page measured (shrunk toward the default).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from prefnav.states import speed_kmh, step_dt
from prefnav.trajectory import TrajectorySet


@dataclass(frozen=True)
class TimeModel:
    """How the page plays a query and how long a person takes to decide after watching it."""

    playback_speed: float = 2.0  # simulated seconds per wall second (the page's default speed)
    decision_s: float = 4.0
    crawl_speed_kmh: float = 5.0  # steps below this speed are fast-forwarded when both drives crawl
    fast_forward: float = 8.0  # extra speed-up of such stretches

    def __post_init__(self) -> None:
        for name in ("playback_speed", "fast_forward"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v}")
        if not (np.isfinite(self.decision_s) and self.decision_s >= 0):
            raise ValueError(f"decision_s must be >= 0, got {self.decision_s}")
        if not (np.isfinite(self.crawl_speed_kmh) and self.crawl_speed_kmh >= 0):
            raise ValueError(f"crawl_speed_kmh must be >= 0, got {self.crawl_speed_kmh}")


def crawl_masks(ts: TrajectorySet, model: TimeModel) -> list[np.ndarray] | None:
    """Per drive, a bool (T_i,) mask of the steps below the crawl speed; None when the set has no speeds."""
    out = []
    for i in range(ts.n):
        v = speed_kmh(ts, i)
        if v is None:
            return None
        out.append(np.asarray(v) < model.crawl_speed_kmh)
    return out


def pair_seconds(ts: TrajectorySet, pairs: np.ndarray, model: TimeModel = TimeModel()) -> np.ndarray:
    """(Q,) modelled seconds a person spends on each pair (a, b) of `pairs` (Q, 2): watching plus deciding.

    A set without per-step records costs decision_s per pair (every pair equal)."""
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    return seconds_of_watch(pair_watch_seconds(ts, pairs, model), model, len(pairs))


def seconds_of_watch(watch_s: np.ndarray | None, model: TimeModel, n_pairs: int) -> np.ndarray:
    """(Q,) pair seconds under `model` from the pairs' simulated clip seconds (pair_watch_seconds; None: a set
    without per-step records, where every pair costs decision_s)."""
    if watch_s is None:
        return np.full(n_pairs, model.decision_s)
    return watch_s / model.playback_speed + model.decision_s


def pair_watch_seconds(ts: TrajectorySet, pairs: np.ndarray, model: TimeModel = TimeModel()) -> np.ndarray | None:
    """(Q,) simulated seconds the page plays for each pair, fast-forwarded stretches shortened (pair_seconds before
    the playback speed and the decision time); None when the set has no per-step speeds."""
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    masks = crawl_masks(ts, model)
    if masks is None:
        return None
    lengths = np.array([len(m) for m in masks], dtype=np.int64)
    t_max = int(lengths.max(initial=0))
    crawl = np.ones((ts.n, t_max), dtype=np.float32)  # after its end a drive stands still
    for i, m in enumerate(masks):
        crawl[i, : len(m)] = m
    both = crawl @ crawl.T  # (N, N): steps < t_max where both crawl
    a, b = pairs[:, 0], pairs[:, 1]
    span = np.maximum(lengths[a], lengths[b])
    both_slow = both[a, b] - (t_max - span)  # drop the padded tail past the longer drive
    fast = span - both_slow
    return step_dt(ts) * (fast + both_slow / model.fast_forward)



@dataclass(frozen=True)
class CrawlBits:
    """A pool's crawl masks packed 8 steps a byte, for the watch seconds of any pairs without an (N, N) product
    (a pool too large to hold all its pairs): row i is drive i's mask, padded with crawling steps to the pool's
    longest drive, as pair_watch_seconds pads it."""

    bits: np.ndarray  # (N, ceil(t_max / 8)) uint8
    lengths: np.ndarray  # (N,) int64 steps per drive
    t_max: int
    dt_s: float

    @classmethod
    def of(cls, ts: TrajectorySet, model: TimeModel) -> CrawlBits | None:
        """The packed masks of ts's drives under model's crawl speed; None when the set has no speeds."""
        masks = crawl_masks(ts, model)
        if masks is None:
            return None
        lengths = np.array([len(m) for m in masks], dtype=np.int64)
        t_max = int(lengths.max(initial=0))
        bits = np.zeros((ts.n, -(-t_max // 8)), dtype=np.uint8)
        row = np.ones(t_max, dtype=bool)
        for i, m in enumerate(masks):
            row[:] = True
            row[: len(m)] = m
            bits[i] = np.packbits(row)
        return cls(bits, lengths, t_max, float(step_dt(ts)))

    def watch_seconds(self, pairs: np.ndarray, model: TimeModel) -> np.ndarray:
        """(K,) pair_watch_seconds of the (K, 2) pairs: the same numbers, in O(K · t_max / 8)."""
        pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        a, b = pairs[:, 0], pairs[:, 1]
        both = np.bitwise_count(self.bits[a] & self.bits[b]).sum(axis=1, dtype=np.int64)
        span = np.maximum(self.lengths[a], self.lengths[b])
        both_slow = both - (self.t_max - span)
        fast = span - both_slow
        return self.dt_s * (fast + both_slow / model.fast_forward)

# the paces a fitted person may have: the page's slowest to fastest playback, and up to two minutes to decide
PLAYBACK_BOUNDS: tuple[float, float] = (0.25, 16.0)
DECISION_BOUNDS_S: tuple[float, float] = (0.0, 120.0)
PRIOR_ANSWERS = 8.0  # the pseudo-observations of the default person that the fit is shrunk toward


def fit_time_model(watch_s: np.ndarray | None, seconds: np.ndarray, prior: TimeModel, ref_watch_s: float,
                   prior_n: float = PRIOR_ANSWERS) -> TimeModel:
    """The person's TimeModel fitted to the seconds the page measured on the queries they answered.

    The model is pair_seconds' own form, linear in c = decision_s and k = 1 / playback_speed:

        seconds_i ≈ c + k · s_i,   s_i = pair_watch_seconds of query i's pair (crawl_speed_kmh, fast_forward: the
                                         prior's, which are the page's, not the person's)

    fitted by weighted least squares over the box c ∈ DECISION_BOUNDS_S, k ∈ 1 / PLAYBACK_BOUNDS (the exact box
    minimum: the unconstrained solution when inside, else the best of the four edges' clipped minimisers). The
    prior enters as `prior_n` pseudo-observations of the default person, one half for each component: prior_n / 2
    answers of its decision time on a pair with nothing to watch (1 · c ≈ prior.decision_s), and prior_n / 2 of
    its watching time, with no decision, on a typical pair of the pool (ref_watch_s · k ≈ ref_watch_s /
    prior.playback_speed). That is a ridge toward the prior, (c − c0)² and ((k − k0) · ref_watch_s)² in seconds²,
    each weighted prior_n / 2: 1–3 answers move the model only part of the way toward the person, and a person
    whose answers fit the prior's playback speed is not pulled away from it by the prior's decision time.

    A measured time is first clipped to [0, the most the box can model for its pair] (an answer left open for
    minutes does not drag the fit past its bounds). Without watch seconds (watch_s None: a set without speeds)
    only decision_s is fitted (the shrunk, clipped mean). No data: the prior itself. Deterministic: a function of
    its arguments alone."""
    y = np.asarray(seconds, dtype=np.float64).reshape(-1)
    if len(y) == 0:
        return prior
    k_lo, k_hi = 1.0 / PLAYBACK_BOUNDS[1], 1.0 / PLAYBACK_BOUNDS[0]
    c_lo, c_hi = DECISION_BOUNDS_S
    k0 = 1.0 / prior.playback_speed
    c0 = float(np.clip(prior.decision_s, c_lo, c_hi))
    k0 = float(np.clip(k0, k_lo, k_hi))
    s = np.zeros_like(y) if watch_s is None else np.asarray(watch_s, dtype=np.float64).reshape(-1)
    ref = float(ref_watch_s) if watch_s is not None and np.isfinite(ref_watch_s) and ref_watch_s > 0 else 0.0
    y = np.clip(y, 0.0, c_hi + k_hi * s)
    # rows (x_c, x_k) · (c, k) ≈ y: the data (weight 1 each), then the prior's two halves, one per component
    x_c = np.concatenate([np.ones_like(y), [1.0, 0.0]])
    x_k = np.concatenate([s, [0.0, ref]])
    y_all = np.concatenate([y, [c0, k0 * ref]])
    w_all = np.concatenate([np.ones_like(y), [prior_n / 2.0, prior_n / 2.0]])
    sw, ss, sss = (w_all * x_c * x_c).sum(), (w_all * x_c * x_k).sum(), (w_all * x_k * x_k).sum()
    sy, ssy = (w_all * x_c * y_all).sum(), (w_all * x_k * y_all).sum()

    def loss(c: float, k: float) -> float:  # Σ w (y − c x_c − k x_k)² up to its constant
        return c * c * sw + 2 * c * k * ss + k * k * sss - 2 * c * sy - 2 * k * ssy

    det = sw * sss - ss * ss
    if ref == 0.0 or not det > 1e-12 * max(sw * sss, 1e-300):  # nothing to watch: the slope is the prior's
        c = float(np.clip((sy - k0 * ss) / sw, c_lo, c_hi))
        return TimeModel(playback_speed=1.0 / k0, decision_s=c, crawl_speed_kmh=prior.crawl_speed_kmh,
                         fast_forward=prior.fast_forward)
    c_u, k_u = (sy * sss - ss * ssy) / det, (sw * ssy - ss * sy) / det
    if c_lo <= c_u <= c_hi and k_lo <= k_u <= k_hi:
        c, k = c_u, k_u
    else:  # the box minimum lies on an edge: each edge's 1-D minimiser, clipped, and the best of them
        cands = [(float(np.clip((sy - kb * ss) / sw, c_lo, c_hi)), kb) for kb in (k_lo, k_hi)]
        cands += [(cb, float(np.clip((ssy - cb * ss) / sss, k_lo, k_hi))) for cb in (c_lo, c_hi)]
        c, k = min(cands, key=lambda ck: loss(*ck))
    return TimeModel(playback_speed=float(1.0 / k), decision_s=float(c), crawl_speed_kmh=prior.crawl_speed_kmh,
                     fast_forward=prior.fast_forward)


def crawl_intervals_s(mask: np.ndarray, dt_s: float) -> list[list[float]]:
    """[[t0, t1], ...] simulated-second intervals where a drive crawls (what the page fast-forwards)."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    d = np.diff(m.astype(np.int8))
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    return [[round(float(s) * dt_s, 3), round(float(e) * dt_s, 3)] for s, e in zip(starts, ends, strict=True)]
