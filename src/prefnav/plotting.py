"""Matplotlib (Agg) figures written to files: Fig. 6-style cosine curves (mean ± standard error)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _saved(plt, fig, path: Path) -> Path:
    """Lay the figure out, write it to path (its folder made) and close it."""
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def cosine_curves(curves: dict[str, np.ndarray], path: Path, title: str = "Cosine similarity to w*",
                  ylabel: str = "cos(mean w, w*)") -> Path:
    """curves: label -> (seeds, queries) array; draws mean ± standard error per query."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=120)
    for label, arr in curves.items():
        arr = np.atleast_2d(np.asarray(arr, np.float64))
        x = np.arange(1, arr.shape[1] + 1)
        m = np.nanmean(arr, axis=0)
        n = np.isfinite(arr).sum(axis=0)  # seeds measured at each query count (pooled runs may differ)
        se = np.nanstd(arr, axis=0, ddof=1) / np.sqrt(n) if arr.shape[0] > 1 else np.zeros_like(m)
        ax.plot(x, m, label=label)
        ax.fill_between(x, m - se, m + se, alpha=0.25)
    ax.set_xlabel("number of queries")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    return _saved(plt, fig, path)


def loglog_lines(x: np.ndarray, curves: dict[str, np.ndarray], path: Path, title: str, xlabel: str,
                 ylabel: str) -> Path:
    """curves: label -> y (same length as x), each drawn on log-log axes where it is finite and positive."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=120)
    x = np.asarray(x, np.float64)
    for label, y in curves.items():
        y = np.asarray(y, np.float64)
        ok = np.isfinite(y) & (y > 0)
        if ok.any():
            ax.loglog(x[ok], y[ok], marker="o", label=label)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3, which="both")
    ax.legend(loc="upper left")
    return _saved(plt, fig, path)
