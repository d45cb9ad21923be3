"""Statistics over episodes used to compare policies: NaN-ignoring mean, interquartile mean, percentile-bootstrap
intervals and paired per-seed differences. Pure NumPy functions; the bootstrap generator is seeded, so every
result is deterministic."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

CI_LEVEL = 0.95
"""Level of every bootstrap interval in the summaries."""


def _finite(x: np.ndarray) -> np.ndarray:
    """The finite values of ``x``, flattened, as floats."""
    v = np.asarray(x, dtype=float).ravel()
    return v[np.isfinite(v)]


def _trimmed_mean_sorted(s: np.ndarray) -> np.ndarray | float:
    """Mean of the middle 50 % along the last axis of already sorted values (drops ``floor(n/4)`` at each end)."""
    n = s.shape[-1]
    cut = int(0.25 * n)
    return s[..., cut : n - cut].mean(axis=-1)


def iqm(x: np.ndarray) -> float:
    """Interquartile mean: the mean of the middle 50 % (drop ``floor(n/4)`` values at each end, as
    ``scipy.stats.trim_mean(x, 0.25)``/rliable). NaNs are ignored."""
    v = np.sort(_finite(x))
    if v.size == 0:
        return float("nan")
    return float(_trimmed_mean_sorted(v))


def mean(x: np.ndarray) -> float:
    """Mean ignoring NaNs (NaN if nothing finite)."""
    v = _finite(x)
    return float(np.mean(v)) if v.size else float("nan")


def bootstrap_ci(
    x: np.ndarray,
    stat: Callable[[np.ndarray], float] = mean,
    n_boot: int = 2000,
    level: float = CI_LEVEL,
    seed: int = 0,
) -> tuple[float, float, float]:
    """``(stat(x), low, high)``: percentile bootstrap interval of ``stat`` over the values ``x``.

    Resamples with replacement ``n_boot`` times from a generator seeded with ``seed`` (deterministic output).
    For paired comparisons pass the per-seed differences. NaNs are dropped first; fewer than two values give
    ``(stat, nan, nan)``.
    """
    v = _finite(x)
    point = stat(v) if v.size else float("nan")
    if v.size < 2:
        return float(point), float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, v.size, size=(n_boot, v.size))
    samples = v[idx]
    if stat is mean:
        boots = samples.mean(axis=1)
    elif stat is iqm:
        boots = _trimmed_mean_sorted(np.sort(samples, axis=1))
    else:
        boots = np.array([stat(row) for row in samples])
    alpha = (1.0 - level) / 2.0
    low, high = np.quantile(boots, [alpha, 1.0 - alpha])
    return float(point), float(low), float(high)


def describe(x: np.ndarray, n_boot: int = 2000, seed: int = 0) -> dict[str, Any]:
    """Mean and IQM of one metric over episodes, each with its bootstrap interval, plus median and count of
    finite values: ``{"mean", "mean_ci", "iqm", "iqm_ci", "median", "n"}``."""
    x = np.asarray(x, dtype=float)
    m, mlo, mhi = bootstrap_ci(x, mean, n_boot=n_boot, seed=seed)
    q, qlo, qhi = bootstrap_ci(x, iqm, n_boot=n_boot, seed=seed)
    return {
        "mean": m,
        "mean_ci": [mlo, mhi],
        "iqm": q,
        "iqm_ci": [qlo, qhi],
        "median": float(np.nanmedian(x)) if np.isfinite(x).any() else float("nan"),
        "n": int(np.isfinite(x).sum()),
    }


def paired_difference(a: np.ndarray, b: np.ndarray, n_boot: int = 2000, seed: int = 0) -> dict[str, Any]:
    """Paired comparison of two policies' values of one metric on the same seeds: the mean of ``a − b`` with its
    bootstrap interval and ``p_a_less``, the fraction of (finite) episodes with ``a < b``:
    ``{"mean_diff", "ci", "p_a_less", "n"}``."""
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    m, lo, hi = bootstrap_ci(d, mean, n_boot=n_boot, seed=seed)
    finite = d[np.isfinite(d)]
    return {
        "mean_diff": m,
        "ci": [lo, hi],
        "p_a_less": float(np.mean(finite < 0)) if finite.size else float("nan"),
        "n": int(finite.size),
    }
