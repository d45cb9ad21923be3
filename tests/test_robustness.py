"""The robustness suite: what each axis changes, identical seeds per cell, atomic cells and resumption."""

import dataclasses
import json
import os

import numpy as np
import pytest

from quad_attitude_env.evaluation import robustness as S
from quad_attitude_env.scenarios import make_scenario

BASE = make_scenario("default", episode_seconds=0.3)
AXES = {a.name: a for a in S.ROBUSTNESS_AXES}


def test_every_axis_is_the_base_at_its_nominal_level_and_moves_one_factor():
    for axis in S.ROBUSTNESS_AXES:
        assert axis.nominal in axis.levels
        assert axis.scenario(BASE, axis.nominal) is BASE
    d = BASE.disturbances
    (a_lo, a_hi), (s_lo, s_hi) = d.latency.ranges()
    moved = AXES["actuation_latency"].scenario(BASE, 10).disturbances.latency.ranges()
    assert moved[0] == pytest.approx((a_lo + 0.01, a_hi + 0.01)) and moved[1] == (s_lo, s_hi)
    moved = AXES["sensing_latency"].scenario(BASE, 5).disturbances.latency.ranges()
    assert moved[0] == (a_lo, a_hi) and moved[1] == pytest.approx((s_lo + 0.005, s_hi + 0.005))
    assert AXES["inertia_mismatch"].scenario(BASE, 1.3).disturbances.parameter_randomization.inertia_scale == 1.3
    assert AXES["thrust_mismatch"].scenario(BASE, 0.8).disturbances.parameter_randomization.thrust_coef_scale == 0.8
    rf = AXES["rotor_loss"].scenario(BASE, 0.7).disturbances.rotor_failure
    assert rf.enabled and rf.probability == 1.0 and rf.effectiveness == (0.7, 0.7)
    assert AXES["gust"].scenario(BASE, 4).disturbances.gust.std == tuple(4 * s for s in d.gust.std)
    assert not AXES["gust"].scenario(BASE, 0).disturbances.gust.enabled
    sn = AXES["sensor_noise"].scenario(BASE, 2).disturbances.sensor_noise
    assert (sn.angle_std, sn.rate_bias) == (2 * d.sensor_noise.angle_std, 2 * d.sensor_noise.rate_bias)
    ref = AXES["reference_bandwidth"].scenario(BASE, 2.0).reference
    assert ref.frequency_hz[1] == 2 * BASE.reference.frequency_hz[1]
    assert AXES["reference_kind"].scenario(BASE, "chirp").reference.chirp_hz == S.SUITE_CHIRP["chirp_hz"]
    for axis in S.ROBUSTNESS_AXES:  # only the axis' own model differs from the base
        for level in axis.levels:
            moved = axis.scenario(BASE, level)
            changed = [
                f.name for f in dataclasses.fields(d) if getattr(moved.disturbances, f.name) != getattr(d, f.name)
            ]
            assert len(changed) + (moved.reference != BASE.reference) <= 1, (axis.name, level, changed)


def test_cells_share_one_nominal_cell():
    names = [c[0] for c in S.cells(S.ROBUSTNESS_AXES)]
    assert names[0] == S.NOMINAL and len(names) == len(set(names))
    assert len(names) == 1 + sum(len(a.levels) - 1 for a in S.ROBUSTNESS_AXES)


def _run(out, seeds=(0, 1), axes=(AXES["gust"], AXES["reference_kind"])):
    return S.run_suite(["zero", "pid"], out, base=BASE, axes=axes, seeds=seeds)


def test_suite_runs_identical_seeds_per_cell_writes_atomically_and_resumes(tmp_path):
    out = tmp_path / "suite"
    done = _run(out)
    assert not any(c["cached"] for c in done.values())
    for cell in done.values():  # within a cell every policy saw the same exogenous inputs
        fps = {p: [r["fingerprint"] for r in cell["rows"] if r["policy"] == p] for p in ("zero", "pid")}
        assert fps["zero"] == fps["pid"] and len(fps["pid"]) == 2
    files = sorted(os.listdir(out / "cells"))
    assert files == sorted(f"{name}.json" for name in done) and not any(f.endswith(".tmp") for f in files)

    again = _run(out)  # same arguments: every cell loaded, same rows
    assert all(c["cached"] for c in again.values())
    assert [c["rows"] for c in again.values()] == [c["rows"] for c in done.values()]

    os.remove(out / "cells" / "gust=4.json")  # a killed suite: the missing cell alone is run
    resumed = _run(out)
    assert [n for n, c in resumed.items() if not c["cached"]] == ["gust=4"]

    other = _run(out, seeds=(0, 2))  # other arguments: stale cells are rerun, not reused
    assert not any(c["cached"] for c in other.values())


def test_suite_in_worker_processes_gives_the_same_rows(tmp_path, monkeypatch):
    """jobs=2: the suite's batches (here one cell each) run in two forked workers, with the same rows."""
    alone = _run(tmp_path / "one")
    one_cell_each = S.cell_groups
    monkeypatch.setattr(S, "cell_groups", lambda cells, rows_per_cell: one_cell_each(cells, rows_per_cell, 1))
    forked = S.run_suite(["zero", "pid"], tmp_path / "two", base=BASE, axes=(AXES["gust"], AXES["reference_kind"]),
                         seeds=(0, 1), jobs=2)  # fmt: skip
    assert list(forked) == list(alone) and not any(c["cached"] for c in forked.values())
    assert [c["rows"] for c in forked.values()] == [c["rows"] for c in alone.values()]
    with pytest.raises(ValueError, match="jobs"):
        S.run_suite(["zero"], tmp_path / "bad", base=BASE, axes=(AXES["gust"],), jobs=0)


def test_write_suite_tables_json_and_figures(tmp_path):
    axes = (AXES["gust"],)
    done = _run(tmp_path, axes=axes)
    paths = S.write_suite(done, tmp_path, ["zero", "pid"], axes, episodes=2, reference="pid", configuration={})
    assert set(paths) == {"robustness.md", "robustness.json", "robustness_gust.png"}
    data = json.loads((tmp_path / "robustness.json").read_text())
    board = {e["policy"]: e for e in data["leaderboard"]}
    zero_rmse = [np.mean([r["rmse_mean_deg"] for r in c["rows"] if r["policy"] == "zero"]) for c in done.values()]
    assert board["zero"]["worst"] == pytest.approx(max(zero_rmse))
    assert board["zero"]["nominal"] == pytest.approx(zero_rmse[0])
    assert "vs_reference" in data["cells"]["gust=8"]["zero"] and "vs_reference" not in data["cells"]["gust=8"]["pid"]
    md = (tmp_path / "robustness.md").read_text()
    assert "## Leaderboard" in md and "| zero |" in md and "gust strength" in md
    assert (tmp_path / "robustness_gust.png").read_bytes()[:4] == b"\x89PNG"


def test_stress_suite_runs_combined_cells_writes_its_files_and_resumes(tmp_path):
    combos = S.stress_cells(2, seed=1)
    done = S.run_suite(["zero", "pid"], tmp_path, base=BASE, seeds=(0, 1), combinations=combos)
    assert list(done) == [S.NOMINAL, "stress-00", "stress-01"]
    assert done["stress-00"]["scenario"] == "default/stress-00"
    again = S.run_suite(["zero", "pid"], tmp_path, base=BASE, seeds=(0, 1), combinations=combos)
    assert all(c["cached"] for c in again.values())
    paths = S.write_suite(done, tmp_path, ["zero", "pid"], (), episodes=2, reference="pid", configuration={},
                          combinations=combos)  # fmt: skip
    assert set(paths) == {"stress.md", "stress.json", "stress.png"}
    data = json.loads((tmp_path / "stress.json").read_text())
    assert [c["name"] for c in data["stress_cells"]] == ["stress-00", "stress-01"]
    zero = {e["policy"]: e for e in data["leaderboard"]}["zero"]
    assert set(zero["worse_than_reference_holm"]) <= set(zero["worse_than_reference"])
    rmse = np.concatenate([[r["rmse_mean_deg"] for r in c["rows"] if r["policy"] == "zero"] for c in done.values()])
    assert zero["cvar10"] == pytest.approx(np.sort(rmse)[-1])  # ceil(0.1 * 6) = 1: the worst episode
    md = (tmp_path / "stress.md").read_text()
    assert "## Cells" in md and "| stress-01 |" in md and "Holm" in md


def test_holm_count_never_exceeds_the_uncorrected_one(tmp_path):
    done = _run(tmp_path)
    agg = S.aggregate(done, ["zero", "pid"], (AXES["gust"], AXES["reference_kind"]), "pid", n_boot=200)
    zero = {e["policy"]: e for e in agg["leaderboard"]}["zero"]
    assert set(zero["worse_than_reference_holm"]) <= set(zero["worse_than_reference"])
    assert all("p_greater" in agg["cells"][c]["zero"]["vs_reference"] for c in agg["cells"])
