"""What preferences can identify: directions of w along which every trajectory of a set has the same reward.

A preference only sees differences Φ(a) − Φ(b). If some combination v·Φ is the same for every trajectory, adding
λ·v to w changes no preference, so no answer can ever tell its component along v. The driving features have one
such direction: every drive ends in exactly one of success (+1), collision (−3), long_time (−1) or timeout (−1),
so Φ_success − Φ_collision/3 − Φ_long_time − Φ_timeout = 1 for every drive, and the four terminal weights are
known only up to a common shift. A Gauge drops one reference feature per such direction (long_time first: the
drive that merely ran out of steps is worth 0) and learns the rest, which determine every preference.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

# Features dropped first when the set makes some weights unidentifiable (then the last features first).
REFERENCE_ORDER: tuple[str, ...] = ("long_time", "timeout")


class Gauge(NamedTuple):
    """Which features are learned, and the unidentifiable directions (scaled units) that fix the rest."""

    keep: np.ndarray  # (d,) bool: learned features; dropped ones are the reference (weight 0)
    null: np.ndarray  # (d, k) orthonormal directions v with v·Φ_scaled the same for every trajectory

    @property
    def trivial(self) -> bool:
        return bool(self.keep.all())

    def fix(self, w: np.ndarray) -> np.ndarray:
        """The weights (..., d) with the same preferences and 0 on the dropped features: w − N (N_D)^-1 w_D."""
        w = np.asarray(w, dtype=np.float64)
        if self.trivial:
            return w
        drop = ~self.keep
        coef = np.linalg.solve(self.null[drop], np.moveaxis(w[..., drop], -1, 0))  # (k, ...)
        return w - np.moveaxis(np.tensordot(self.null, coef, axes=(1, 0)), 0, -1)

    def expand(self, w_kept: np.ndarray) -> np.ndarray:
        """Weights over the kept features (..., d_keep) → (..., d) with 0 on the dropped ones."""
        w_kept = np.asarray(w_kept, dtype=np.float64)
        out = np.zeros((*w_kept.shape[:-1], len(self.keep)))
        out[..., self.keep] = w_kept
        return out


FULL_SVD_MAX = 2000  # find_gauge: a set of more drives skips the full SVD's (N, N) left factor


def find_gauge(phi_scaled: np.ndarray, names: tuple[str, ...], rtol: float = 1e-9) -> Gauge:
    """The Gauge of a set: its centred Φ's null space and, per null direction, a dropped reference feature."""
    phi = np.asarray(phi_scaled, dtype=np.float64)
    d = phi.shape[1]
    centred = phi - phi.mean(axis=0)
    # more than FULL_SVD_MAX drives (and at least d): the reduced SVD, whose vt is still (d, d)
    _, s, vt = np.linalg.svd(centred, full_matrices=len(phi) <= max(FULL_SVD_MAX, d))
    s = np.concatenate([s, np.zeros(d - len(s))])
    rank = int(np.sum(s > rtol * max(float(s.max(initial=0.0)), 1.0)))
    null = vt[rank:].T  # (d, k)
    keep = np.ones(d, dtype=bool)
    if null.shape[1] == 0:
        return Gauge(keep, null)
    order = [names.index(n) for n in REFERENCE_ORDER if n in names]
    order += [j for j in range(d - 1, -1, -1) if j not in order]
    dropped: list[int] = []
    for j in order:
        trial = dropped + [j]
        if np.linalg.matrix_rank(null[trial], tol=1e-6) == len(trial):
            dropped = trial
            keep[j] = False
        if len(dropped) == null.shape[1]:
            break
    return Gauge(keep, null)
