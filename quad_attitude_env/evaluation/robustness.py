"""The robustness suite: every policy on a standard sweep away from a base scenario, one axis at a time.

Each *axis* moves one exogenous factor over a few *levels* while everything else stays at the base scenario
(``default``): extra actuation and sensing latency on top of the preset's own, inertia and thrust-coefficient
mismatch between the true plant and the nominal model every policy and the mixer were built with, loss of
effectiveness of one rotor, gust strength, sensor noise, reference bandwidth and reference kind. A *cell* is one
(axis, level); within a cell every policy runs the same seeds, so per-seed differences between policies are
paired. Every axis has one level equal to the base scenario; those levels share one cell, ``nominal``.

Policies are built once, on the base scenario, and reused in every cell: a controller keeps the nominal inertia
and rotor model it was built with while the true plant moves (that is what "mismatch" means here).

Cells are written atomically to ``OUT/cells/<cell>.json`` as they finish, keyed by a hash of everything that
determines their rows (policies and their parameters, seeds, the cell's scenario); a rerun with the same
arguments loads finished cells instead of running them, and a killed suite resumes at the first missing cell.
:func:`write_suite` then writes ``robustness.md`` (the leaderboard and policy × axis × level tables),
``robustness.json`` and one ``robustness_<axis>.png`` per axis.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..env import QuadAttitudeEnv
from ..provenance import atomic_write, git_state
from ..scenarios import Scenario, make_scenario
from ..serialization import json_dumps, jsonable
from .registry import make_policy, policy_config
from .run import evaluate
from .statistics import describe, paired_difference

METRIC = "rmse_mean_deg"
"""The suite's figure of merit: the mean of the three per-axis tracking RMSEs [deg] (``episodes.csv``)."""

Level = float | str


@dataclass(frozen=True)
class Axis:
    """One robustness axis: ``apply(base, level)`` is the base scenario moved to ``level`` along this axis."""

    name: str
    label: str
    """Axis title with unit, for tables and figures."""
    levels: tuple[Level, ...]
    nominal: Level
    """The level at which the scenario is the base scenario itself."""
    apply: Callable[[Scenario, Level], Scenario]
    description: str

    def scenario(self, base: Scenario, level: Level) -> Scenario:
        """The cell's scenario, named ``<base>/<axis>=<level>`` (the base itself at the nominal level)."""
        if level == self.nominal:
            return base
        return dataclasses.replace(self.apply(base, level), name=f"{base.name}/{self.name}={level}")


def _disturbances(base: Scenario, **models: Any) -> Scenario:
    return dataclasses.replace(base, disturbances=dataclasses.replace(base.disturbances, **models))


def _extra_latency(which: str) -> Callable[[Scenario, Level], Scenario]:
    def apply(base: Scenario, extra_ms: Level) -> Scenario:
        lat = base.disturbances.latency
        actuation, sensing = lat.ranges()
        shift = float(extra_ms) / 1000.0
        ranges = {"actuation_s": actuation, "sensing_s": sensing}
        lo, hi = ranges[which]
        ranges[which] = (lo + shift, hi + shift)
        return _disturbances(base, latency=dataclasses.replace(lat, enabled=True, **ranges))

    return apply


def _mismatch(field: str) -> Callable[[Scenario, Level], Scenario]:
    def apply(base: Scenario, scale: Level) -> Scenario:
        pr = base.disturbances.parameter_randomization
        return _disturbances(base, parameter_randomization=dataclasses.replace(pr, **{field: float(scale)}))

    return apply


def _rotor_loss(base: Scenario, effectiveness: Level) -> Scenario:
    e = float(effectiveness)
    rf = dataclasses.replace(base.disturbances.rotor_failure, enabled=True, probability=1.0, effectiveness=(e, e))
    return _disturbances(base, rotor_failure=rf)


def _gust(base: Scenario, factor: Level) -> Scenario:
    g = base.disturbances.gust
    f = float(factor)
    return _disturbances(base, gust=dataclasses.replace(g, enabled=f > 0, std=tuple(f * s for s in g.std)))


def _sensor_noise(base: Scenario, factor: Level) -> Scenario:
    s = base.disturbances.sensor_noise
    f = float(factor)
    scaled = {k: f * getattr(s, k) for k in ("angle_std", "rate_std", "angle_bias", "rate_bias")}
    return _disturbances(base, sensor_noise=dataclasses.replace(s, enabled=f > 0, **scaled))


def _bandwidth(base: Scenario, scale: Level) -> Scenario:
    return dataclasses.replace(base, reference=base.reference.with_bandwidth(float(scale)))


SUITE_CHIRP = {"amplitude_deg": (5.0, 5.0, 10.0), "chirp_hz": (0.1, 3.0)}
"""The chirp of the reference-kind axis: 5°/5°/10° (roll/pitch/yaw), swept logarithmically over 0.1–3 Hz in the
episode (the default amplitudes of 15°/15°/30° at several Hz would ask for rates no airframe of this size flies)."""


def _reference_kind(base: Scenario, kind: Level) -> Scenario:
    extra = SUITE_CHIRP if kind == "chirp" else {}
    return dataclasses.replace(base, reference=dataclasses.replace(base.reference, kind=str(kind), **extra))


ROBUSTNESS_AXES: tuple[Axis, ...] = (
    Axis("actuation_latency", "extra actuation latency [ms]", (0, 5, 10, 15, 20), 0, _extra_latency("actuation_s"),
         "added to both ends of the preset's actuation-latency range"),
    Axis("sensing_latency", "extra sensing latency [ms]", (0, 5, 10, 15, 20), 0, _extra_latency("sensing_s"),
         "added to both ends of the preset's sensing-latency range"),
    Axis("inertia_mismatch", "true inertia / nominal", (0.7, 0.85, 1.0, 1.15, 1.3), 1.0, _mismatch("inertia_scale"),
         "true Jx, Jy, Jz scaled (around which the preset's randomization still spreads); policies keep the nominal"),
    Axis("thrust_mismatch", "true c_T / nominal", (0.8, 0.9, 1.0, 1.1, 1.2), 1.0, _mismatch("thrust_coef_scale"),
         "true thrust coefficient of every rotor scaled; the mixer and the policies keep the nominal"),
    Axis("rotor_loss", "effectiveness of one rotor", (1.0, 0.9, 0.8, 0.7, 0.6), 1.0, _rotor_loss,
         "one random rotor keeps this fraction of its thrust and drag"),
    Axis("gust", "gust strength / preset", (0, 1, 2, 4, 8), 1, _gust, "gust torque standard deviation scaled"),
    Axis("sensor_noise", "sensor noise / preset", (0, 1, 2, 4), 1, _sensor_noise,
         "angle and gyro noise and bias scaled together"),
    Axis("reference_bandwidth", "reference bandwidth / preset", (0.5, 1.0, 1.5, 2.0, 3.0), 1.0, _bandwidth,
         "upper frequency of the reference sines scaled"),
    Axis("reference_kind", "reference kind", ("random", "steps", "chirp"), "random", _reference_kind,
         "sums of sines (the preset), steps and doublets, a log chirp (SUITE_CHIRP)"),
)  # fmt: skip
"""The standard suite, one axis at a time from the base scenario."""

SUITES = {"robustness": ROBUSTNESS_AXES}

NOMINAL = "nominal"
"""The name of the cell every axis shares at its nominal level (the base scenario)."""


def cells(axes: Sequence[Axis]) -> list[tuple[str, Axis | None, Level | None]]:
    """``(cell name, axis, level)`` in run order: the nominal cell first, then every non-nominal level."""
    out: list[tuple[str, Axis | None, Level | None]] = [(NOMINAL, None, None)]
    for axis in axes:
        out += [(f"{axis.name}={level}", axis, level) for level in axis.levels if level != axis.nominal]
    return out


def _cell_key(scenario: Scenario, seeds: Sequence[int], configs: Mapping[str, Any]) -> str:
    """Hash of everything that determines a cell's rows: its scenario, the seeds and every policy's config."""
    blob = json_dumps({"scenario": jsonable(scenario.to_dict()), "seeds": list(seeds), "policies": configs},
                      sort_keys=True)  # fmt: skip
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


def _load_cell(path: str) -> dict[str, Any] | None:
    """A cell file as written by :func:`run_suite`, or None if it is missing or not a complete cell (a file
    that does not parse, or lacks its key or rows, is run again and overwritten)."""
    try:
        with open(path, encoding="utf-8") as f:
            cell = json.load(f)
    except (OSError, ValueError):
        return None
    if not isinstance(cell, dict) or not isinstance(cell.get("rows"), list) or "key" not in cell:
        return None
    return cell


def run_suite(
    policies: Sequence[str],
    out_dir: str | os.PathLike,
    *,
    base: str | Scenario = "default",
    axes: Sequence[Axis] = ROBUSTNESS_AXES,
    seeds: Sequence[int] = range(20),
    backend: str = "vector",
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Run (or resume) the suite and return ``{cell: {"rows": [...], "key", "scenario", "wall_s", "cached"}}``.

    Policies are built once from their specs on the base scenario and reused in every cell. Each finished cell
    is written atomically to ``out_dir/cells/<cell>.json``; a cell file whose key matches is loaded, not rerun
    (one that does not parse, or whose key differs, is rerun).
    """
    base_scn = make_scenario(base)
    env = QuadAttitudeEnv(base_scn)
    built = {name: make_policy(name, env) for name in policies}
    configs = {name: jsonable(policy_config(built[name], name)) for name in policies}
    seeds = [int(s) for s in seeds]
    cell_dir = os.path.join(os.fspath(out_dir), "cells")
    os.makedirs(cell_dir, exist_ok=True)
    done: dict[str, Any] = {}
    for name, axis, level in cells(axes):
        scenario = base_scn if axis is None else axis.scenario(base_scn, level)
        key = _cell_key(scenario, seeds, configs)
        path = os.path.join(cell_dir, f"{name}.json")
        cell = _load_cell(path)
        if cell is not None and cell.get("key") == key:
            done[name] = {**cell, "cached": True}
            continue
        start = time.perf_counter()
        results = evaluate(dict(built), scenario=scenario, seeds=seeds, backend=backend, keep_trajectories=False)
        cell = {"key": key, "cell": name, "scenario": scenario.name, "wall_s": time.perf_counter() - start,
                "rows": results.rows}  # fmt: skip
        text = json_dumps(cell, indent=1) + "\n"
        atomic_write(path, text)
        done[name] = {**json.loads(text), "cached": False}  # as a later run loads it (non-finite values: null)
        if progress is not None:
            progress(f"{name}: {cell['wall_s']:.1f} s")
    return done


def _column(rows: Sequence[Mapping[str, Any]], policy: str, column: str) -> np.ndarray:
    return np.asarray([r[column] for r in rows if r["policy"] == policy], dtype=float)


def aggregate(
    done: Mapping[str, Any], policies: Sequence[str], axes: Sequence[Axis], reference: str | None, n_boot: int = 2000
) -> dict[str, Any]:
    """Per cell and policy: mean RMSE with its 95 % bootstrap interval, crash count, and the paired difference to
    ``reference`` (a policy name, or None); per policy the leaderboard line (nominal RMSE, worst cell, crashes)."""
    stats: dict[str, dict[str, Any]] = {}
    for name, cell in done.items():
        rows = cell["rows"]
        stats[name] = {}
        for p in policies:
            d = describe(_column(rows, p, METRIC), n_boot=n_boot)
            entry = {"mean": d["mean"], "ci": d["mean_ci"], "n": d["n"],
                     "crashes": int(_column(rows, p, "terminated").sum())}  # fmt: skip
            if reference is not None and p != reference:
                entry["vs_reference"] = paired_difference(
                    _column(rows, p, METRIC), _column(rows, reference, METRIC), n_boot=n_boot
                )
            stats[name][p] = entry
    leaderboard = []
    for p in policies:
        worst_cell = max(stats, key=lambda c: stats[c][p]["mean"])
        leaderboard.append(
            {
                "policy": p,
                "nominal": stats[NOMINAL][p]["mean"],
                "nominal_ci": stats[NOMINAL][p]["ci"],
                "worst": stats[worst_cell][p]["mean"],
                "worst_cell": worst_cell,
                "crashes": sum(stats[c][p]["crashes"] for c in stats),
                "episodes": sum(stats[c][p]["n"] for c in stats),
                "worse_than_reference": sorted(
                    c for c in stats if stats[c][p].get("vs_reference", {}).get("ci", [np.nan])[0] > 0
                ),
            }
        )
    axes_info = [
        {"name": a.name, "label": a.label, "levels": list(a.levels), "nominal": a.nominal, "description": a.description}
        for a in axes
    ]
    return {"metric": METRIC, "reference": reference, "axes": axes_info, "cells": stats, "leaderboard": leaderboard}


def cell_name(axis: Axis, level: Level) -> str:
    """The cell holding ``axis`` at ``level`` (the shared nominal cell at the nominal level)."""
    return NOMINAL if level == axis.nominal else f"{axis.name}={level}"


def _fmt(x: float) -> str:
    return "—" if not np.isfinite(x) else (f"{x:.3g}" if abs(x) >= 10 else f"{x:.3f}")


def leaderboard_markdown(agg: Mapping[str, Any]) -> str:
    """The leaderboard table: per policy the nominal RMSE [95 % CI], the worst cell's mean RMSE, total crashes,
    and (with a reference policy) the number of cells where it is worse than the reference (paired CI above 0)."""
    ref = agg["reference"]
    head = "| policy | nominal RMSE [°] | worst-case RMSE [°] (cell) | crashes |"
    lines = [
        head + (f" cells worse than `{ref}` (paired CI > 0) |" if ref else ""),
        "|---|---|---|---|" + "---|" * bool(ref),
    ]
    for e in agg["leaderboard"]:
        lo, hi = e["nominal_ci"]
        row = (f"| {e['policy']} | {_fmt(e['nominal'])} [{_fmt(lo)}, {_fmt(hi)}] | {_fmt(e['worst'])} "
               f"({e['worst_cell']}) | {e['crashes']}/{e['episodes']} |")  # fmt: skip
        if ref:
            row += " — |" if e["policy"] == ref else f" {len(e['worse_than_reference'])} |"
        lines.append(row)
    return "\n".join(lines)


def markdown(agg: Mapping[str, Any], axes: Sequence[Axis], policies: Sequence[str], episodes: int) -> str:
    """``robustness.md``: how to read it, the leaderboard, then one policy × level table per axis."""
    lines = [
        "# Robustness suite",
        "",
        f"Metric: `{METRIC}` (mean of the per-axis tracking RMSEs [deg]), mean over {episodes} episodes per cell "
        "with its 95 % bootstrap interval; identical seeds for every policy within a cell. ✗n = n crashed episodes "
        "(their RMSE covers the time up to the crash, so read it together with the count).",
        "",
        "## Leaderboard",
        "",
        leaderboard_markdown(agg),
    ]
    for axis in axes:
        lines += ["", f"## {axis.label}", "", f"{axis.description}.", ""]
        lines.append("| policy | " + " | ".join(str(lv) + (" (nominal)" if lv == axis.nominal else "")
                                                for lv in axis.levels) + " |")  # fmt: skip
        lines.append("|---|" + "---|" * len(axis.levels))
        for p in policies:
            cells_txt = []
            for lv in axis.levels:
                s = agg["cells"][cell_name(axis, lv)][p]
                txt = f"{_fmt(s['mean'])} [{_fmt(s['ci'][0])}, {_fmt(s['ci'][1])}]"
                cells_txt.append(txt + (f" ✗{s['crashes']}" if s["crashes"] else ""))
            lines.append(f"| {p} | " + " | ".join(cells_txt) + " |")
    return "\n".join(lines) + "\n"


def axis_figure(agg: Mapping[str, Any], axis: Axis, policies: Sequence[str]) -> bytes:
    """PNG: mean RMSE against level per policy with its 95 % CI band; crashed cells marked ✗ with their count."""
    from .plots import _colors, _plt, _png

    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    x = np.arange(len(axis.levels), dtype=float)
    colors = _colors(policies)
    for p in policies:
        color = colors[p]
        s = [agg["cells"][cell_name(axis, lv)][p] for lv in axis.levels]
        mean = np.array([c["mean"] for c in s], dtype=float)
        lo = np.array([c["ci"][0] for c in s], dtype=float)
        hi = np.array([c["ci"][1] for c in s], dtype=float)
        ax.plot(x, mean, "o-", color=color, label=p, lw=1.5, ms=4)
        ax.fill_between(x, lo, hi, color=color, alpha=0.2, lw=0)
        for xi, c, m in zip(x, s, mean):
            if c["crashes"]:
                ax.plot([xi], [m], "x", color=color, ms=10, mew=2)
                ax.annotate(f"✗{c['crashes']}", (xi, m), textcoords="offset points", xytext=(5, 5), color=color,
                            fontsize=8)  # fmt: skip
    ax.set_xticks(x, [str(lv) + ("*" if lv == axis.nominal else "") for lv in axis.levels])
    ax.set_xlabel(axis.label + "   (* = nominal)")
    ax.set_ylabel(f"{METRIC} [deg]")
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"Robustness: {axis.name} (mean, 95 % CI, ✗ crashes)")
    return _png(fig)


def write_suite(
    done: Mapping[str, Any],
    out_dir: str | os.PathLike,
    policies: Sequence[str],
    axes: Sequence[Axis],
    *,
    episodes: int,
    reference: str | None,
    configuration: Mapping[str, Any],
    plots: bool = True,
    n_boot: int = 2000,
) -> dict[str, str]:
    """Write ``robustness.md``, ``robustness.json`` and ``robustness_<axis>.png`` (each atomically)."""
    agg = aggregate(done, policies, axes, reference, n_boot=n_boot)
    out = os.fspath(out_dir)
    paths: dict[str, str] = {}

    def put(name: str, data: str | bytes) -> None:
        paths[name] = os.path.join(out, name)
        atomic_write(paths[name], data)

    put("robustness.md", markdown(agg, axes, policies, episodes))
    put("robustness.json", json_dumps({**agg, "configuration": dict(configuration)}, indent=1) + "\n")
    if plots:
        for axis in axes:
            put(f"robustness_{axis.name}.png", axis_figure(agg, axis, policies))
    return paths


def suite_configuration(policies: Sequence[str], base: str, seeds: Sequence[int], backend: str) -> dict[str, Any]:
    """What ran: policies, base scenario, seeds, backend, and the git state of the tree."""
    return {"policies": list(policies), "base": base, "seeds": list(seeds), "backend": backend, "git": git_state()}
