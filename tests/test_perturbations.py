"""The perturbation definitions: combined moves, the published stress list (Latin hypercube, equal strata)."""

from __future__ import annotations

import collections
import dataclasses

import numpy as np
import pytest

from quad_attitude_env.perturbations import (
    AXES_BY_NAME,
    ROBUSTNESS_AXES,
    STRESS_K,
    Perturbation,
    list_digest,
    stress_cells,
)
from quad_attitude_env.scenarios import make_scenario

BASE = make_scenario("default", episode_seconds=0.3)


def test_a_perturbation_applies_every_move_as_the_axes_do_one_at_a_time():
    p = Perturbation("two", (("actuation_latency", 10), ("gust", 4), ("reference_kind", "steps")))
    moved = p.scenario(BASE)
    expected = AXES_BY_NAME["reference_kind"].apply(
        AXES_BY_NAME["gust"].apply(AXES_BY_NAME["actuation_latency"].apply(BASE, 10), 4), "steps"
    )
    assert moved == dataclasses.replace(expected, name="default/two")
    assert p.moves_plant and not Perturbation("g", (("gust", 4),)).moves_plant
    assert Perturbation("none", (("gust", 1),)).scenario(BASE) is BASE  # only nominal levels: the base itself
    with pytest.raises(ValueError, match="unknown axis"):
        Perturbation("x", (("wind", 1.0),))
    with pytest.raises(ValueError, match="reference_kind must be one of"):
        Perturbation("x", (("reference_kind", "square"),))


def test_published_stress_list_is_fixed():
    cells = stress_cells()
    assert len(cells) == STRESS_K == 64 and cells[0].name == "stress-00" and cells[-1].name == "stress-63"
    assert list_digest(cells) == "e6c4b22845c54700"  # version 1; a change needs a new STRESS_VERSION
    assert cells[0].to_dict()["actuation_latency"] == 0.942 and cells[1].to_dict()["reference_kind"] == "steps"
    assert stress_cells() == cells  # drawn from the published seed, not from global state


def test_stress_cells_are_a_latin_hypercube_with_equal_reference_strata():
    k = 30
    cells = stress_cells(k, seed=5)
    for axis in (a for a in ROBUSTNESS_AXES if a.continuous):
        lo, hi = axis.range
        u = (np.array([c.to_dict()[axis.name] for c in cells]) - lo) / (hi - lo)
        strata = np.clip(np.floor(u * k), 0, k - 1).astype(int)  # one level per stratum (up to the rounding)
        assert len(set(strata)) >= k - 2, axis.name
    counts = collections.Counter(c.to_dict()["reference_kind"] for c in cells)
    assert sorted(counts.values()) == [10, 10, 10]
    assert sorted(collections.Counter(c.to_dict()["reference_kind"] for c in stress_cells(64)).values()) == [21, 21, 22]


def test_spread_shrinks_every_range_toward_its_nominal_level():
    for c in stress_cells(16, seed=3, spread=0.5):
        for axis, level in c.levels:
            a = AXES_BY_NAME[axis]
            if a.continuous:
                lo, hi = a.range
                nom = float(a.nominal)
                assert nom + 0.5 * (lo - nom) - 1e-3 <= level <= nom + 0.5 * (hi - nom) + 1e-3
    with pytest.raises(ValueError, match="spread"):
        stress_cells(4, spread=0)
    with pytest.raises(ValueError, match="k must"):
        stress_cells(0)
