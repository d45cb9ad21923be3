"""Statistics over episodes used to compare policies: NaN-ignoring mean, interquartile mean, CVaR (the mean of the
worst tail), percentile-bootstrap intervals, paired per-seed differences with a one-sided bootstrap p-value, and
the Holm–Bonferroni correction over a family of comparisons. Pure NumPy functions; the bootstrap generator is
seeded, so every result is deterministic."""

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


def cvar(x: np.ndarray, fraction: float = 0.10) -> float:
    """Conditional value at risk of a cost: the mean of the worst (largest) ``ceil(fraction · n)`` of the ``n``
    finite values (CVaR₁₀ with the default). NaNs are ignored; NaN if nothing is finite."""
    if not 0 < fraction <= 1:
        raise ValueError(f"fraction must be in (0, 1], got {fraction!r}")
    v = np.sort(_finite(x))
    if v.size == 0:
        return float("nan")
    return float(v[-int(np.ceil(fraction * v.size)) :].mean())


def _bootstrap(v: np.ndarray, stat: Callable[[np.ndarray], float], n_boot: int, seed: int) -> np.ndarray:
    """``n_boot`` values of ``stat`` on resamples (with replacement) of the finite values ``v``."""
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, v.size, size=(n_boot, v.size))
    samples = v[idx]
    if stat is mean:
        boots = samples.mean(axis=1)
    elif stat is iqm:
        boots = _trimmed_mean_sorted(np.sort(samples, axis=1))
    else:
        boots = np.array([stat(row) for row in samples])
    return boots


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
    boots = _bootstrap(v, stat, n_boot, seed)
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
    bootstrap interval, ``p_a_less``, the fraction of (finite) episodes with ``a < b``, and ``p_greater``, the
    one-sided percentile-bootstrap p-value of ``mean(a − b) > 0``: the fraction of resampled means ≤ 0 (the
    CI at level ``1 − 2p`` just touches 0; resolved to ``1/n_boot``, so 0 means no resample at or below 0):
    ``{"mean_diff", "ci", "p_a_less", "p_greater", "n"}``."""
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    m, lo, hi = bootstrap_ci(d, mean, n_boot=n_boot, seed=seed)
    finite = d[np.isfinite(d)]
    p_greater = float(np.mean(_bootstrap(finite, mean, n_boot, seed) <= 0)) if finite.size >= 2 else float("nan")
    return {
        "mean_diff": m,
        "ci": [lo, hi],
        "p_a_less": float(np.mean(finite < 0)) if finite.size else float("nan"),
        "p_greater": p_greater,
        "n": int(finite.size),
    }


def holm(p_values: Any, alpha: float = (1.0 - CI_LEVEL) / 2.0) -> np.ndarray:
    """Holm–Bonferroni step-down over a family of ``m`` one-sided tests: sort the p-values ascending and reject
    while ``p_(i) ≤ alpha / (m − i)`` (i = 0, 1, …), stopping at the first that is not. Returns a boolean
    array (True = rejected) in the input order; NaN p-values are never rejected but count in ``m``. The
    default ``alpha`` (0.025) matches one side of the 95 % intervals, so without correction a rejection is a
    paired CI above 0. Controls the family-wise error rate at ``alpha`` under any dependence."""
    if not 0 < alpha < 1:
        raise ValueError(f"alpha must be in (0, 1), got {alpha!r}")
    p = np.asarray(p_values, dtype=float).ravel()
    m = p.size
    reject = np.zeros(m, dtype=bool)
    order = np.argsort(np.where(np.isnan(p), np.inf, p), kind="stable")
    for rank, i in enumerate(order):
        if not p[i] <= alpha / (m - rank):
            break
        reject[i] = True
    return reject
