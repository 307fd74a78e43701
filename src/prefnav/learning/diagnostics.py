"""Sampler diagnostics on numpy arrays (for samplers whose diagnostics are not computed inside their jit)."""

from __future__ import annotations

import numpy as np


def ess_single_chain(draws: np.ndarray) -> float:
    """Minimum over dimensions of the initial-positive-sequence ESS of one chain of draws (S, d)."""
    x = np.asarray(draws, np.float64)
    s = x.shape[0]
    if s < 4:
        return float(s)
    x = x - x.mean(axis=0)
    var = (x**2).mean(axis=0)
    ess = []
    f = np.fft.rfft(x, n=2 * s, axis=0)
    acov = np.fft.irfft(f * np.conj(f), axis=0)[:s] / s
    for j in range(x.shape[1]):
        if var[j] <= 1e-300:
            ess.append(0.0)
            continue
        rho = acov[:, j] / acov[0, j]
        # Geyer's initial positive sequence over pairs of lags
        tau = -1.0
        for t in range(0, s - 1, 2):
            pair = rho[t] + rho[t + 1]
            if pair <= 0:
                break
            tau += 2 * pair
        ess.append(s / max(tau, 1e-12))
    return float(min(min(ess), s))
