"""CVaR, the one-sided paired bootstrap p-value and the Holm–Bonferroni correction of the evaluation's statistics."""

from __future__ import annotations

import numpy as np
import pytest

from quad_attitude_env.evaluation import statistics as S


def test_cvar_is_the_mean_of_the_worst_tail():
    x = np.arange(1.0, 21.0)  # 1..20: the worst 10 % are 19 and 20
    assert S.cvar(x) == pytest.approx(19.5)
    assert S.cvar(x, 0.25) == pytest.approx(np.mean([16, 17, 18, 19, 20]))  # ceil(0.25 * 20) = 5
    assert S.cvar(np.arange(1.0, 12.0)) == pytest.approx(np.mean([10.0, 11.0]))  # ceil(1.1) = 2 of 11
    assert S.cvar([np.nan, 3.0, 1.0]) == 3.0 and np.isnan(S.cvar([np.nan]))
    assert S.cvar(x, 1.0) == pytest.approx(x.mean())
    with pytest.raises(ValueError, match="fraction"):
        S.cvar(x, 0.0)


def test_holm_matches_the_step_down_by_hand():
    # m = 5, alpha = 0.05: thresholds 0.01, 0.0125, 0.0167, 0.025, 0.05 on the sorted p-values
    p = [0.04, 0.001, 0.012, 0.03, 0.2]
    assert S.holm(p, alpha=0.05).tolist() == [False, True, True, False, False]  # 0.03 > 0.0167 stops the descent
    # the same p-values with 0.016 instead of 0.03: 0.016 <= 0.0167 and then 0.04 > 0.025 stops
    assert S.holm([0.04, 0.001, 0.012, 0.016, 0.2], alpha=0.05).tolist() == [False, True, True, True, False]
    assert S.holm([0.011, 0.001], alpha=0.05).tolist() == [True, True]  # 0.001 <= 0.025, then 0.011 <= 0.05
    assert S.holm([0.03, np.nan], alpha=0.05).tolist() == [False, False]  # NaN counts in m: 0.03 > 0.025
    assert S.holm([], alpha=0.05).tolist() == []
    with pytest.raises(ValueError, match="alpha"):
        S.holm([0.1], alpha=1.5)


def test_holm_is_never_more_permissive_than_bonferroni_free_testing():
    rng = np.random.default_rng(0)
    for _ in range(50):
        p = rng.uniform(0, 0.1, size=rng.integers(1, 12))
        reject = S.holm(p)
        assert np.all(p[reject] <= S.holm.__defaults__[0])  # every rejection passes the uncorrected test
        assert reject.sum() >= np.sum(p <= S.holm.__defaults__[0] / p.size)  # and Bonferroni's rejections


def test_paired_p_value_agrees_with_the_paired_interval():
    rng = np.random.default_rng(1)
    a = rng.normal(1.0, 0.1, 20)
    worse = S.paired_difference(a + 0.5, a, seed=0)  # clearly worse: every resample above 0
    assert worse["ci"][0] > 0 and worse["p_greater"] == 0.0
    tie = S.paired_difference(a + rng.normal(0, 0.1, 20), a, seed=0)
    assert tie["ci"][0] < 0 < tie["ci"][1] and 0.025 < tie["p_greater"] < 0.975
    better = S.paired_difference(a - 0.5, a, seed=0)
    assert better["p_greater"] == 1.0
    assert np.isnan(S.paired_difference([1.0], [0.0])["p_greater"])
