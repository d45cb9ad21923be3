"""The suites: every policy on a standard set of perturbed copies of a base scenario, identical seeds per cell.

- ``robustness``: one axis at a time. Each *axis* (:data:`~quad_attitude_env.perturbations.ROBUSTNESS_AXES`)
  moves one exogenous factor over a few *levels* while everything else stays at the base scenario
  (``default``): extra actuation and sensing latency on top of the preset's own, inertia and thrust-coefficient
  mismatch between the true plant and the nominal model every policy and the mixer were built with, loss of
  effectiveness of one rotor, gust strength, sensor noise, reference bandwidth and reference kind. A *cell* is
  one (axis, level). Every axis has one level equal to the base scenario; those levels share one cell,
  ``nominal``.
- ``stress``: the nominal cell and K combined cells, each moving every axis at once
  (:func:`~quad_attitude_env.perturbations.stress_cells`: a Latin hypercube over the axes' ranges, the
  reference kind as an equal-count stratum; the default K = 64 list is the published, versioned one).

Within a cell every policy runs the same seeds, so per-seed differences between policies are paired. A policy
is *worse* than the reference policy in a cell when the paired bootstrap CI of the difference lies above 0;
the leaderboard counts such cells uncorrected and after a Holm–Bonferroni correction over the suite's cells
(:func:`~quad_attitude_env.evaluation.statistics.holm` on the one-sided bootstrap p-values), and gives each
policy's CVaR₁₀ over all episodes of the suite.

Policies are built once, on the base scenario, and reused in every cell: a controller keeps the nominal inertia
and rotor model it was built with while the true plant moves (that is what "mismatch" means here).

Cells are written atomically to ``OUT/cells/<cell>.json`` as they finish, keyed by a hash of everything that
determines their rows (policies and their parameters, seeds, the cell's scenario); a rerun with the same
arguments loads finished cells instead of running them, and a killed suite resumes at the first missing cell.
:func:`write_suite` then writes ``robustness.md`` (the leaderboard and policy × axis × level tables),
``robustness.json`` and one ``robustness_<axis>.png`` per axis (``stress.md``, ``stress.json`` and
``stress.png`` for the stress suite).
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..env import QuadAttitudeEnv
from ..perturbations import (  # noqa: F401  (re-exported: the suite's axes)
    ROBUSTNESS_AXES,
    STRESS_K,
    STRESS_SEED,
    STRESS_VERSION,
    SUITE_CHIRP,
    Axis,
    Level,
    Perturbation,
    describe_list,
    list_digest,
    stress_cells,
)
from ..provenance import atomic_write, git_state
from ..scenarios import Scenario, make_scenario
from ..serialization import json_dumps, jsonable
from .batch import cell_groups, rollout_cells
from .registry import make_policy, policy_config
from .run import CAN_FORK, evaluate, worker_pool
from .statistics import CI_LEVEL, cvar, describe, holm, paired_difference

METRIC = "rmse_mean_deg"
"""The suite's figure of merit: the mean of the three per-axis tracking RMSEs [deg] (``episodes.csv``)."""



@dataclass(frozen=True)
class Suite:
    """A named set of cells: one per non-nominal level of each of ``axes`` (one axis at a time), or the
    ``combinations`` (each moving several axes), after the shared nominal cell."""

    name: str
    axes: tuple[Axis, ...] = ()
    combinations: tuple[Perturbation, ...] = ()


def stress_suite(k: int = STRESS_K) -> Suite:
    """The stress suite with ``k`` combined cells (:func:`stress_cells` with the published seed; the default
    ``k`` is the published list)."""
    return Suite("stress", combinations=stress_cells(k))


class _Suites(Mapping):
    """The standard suites by name, each built when first read (the stress list needs SciPy's QMC: a second)."""

    _make = {"robustness": lambda: Suite("robustness", axes=ROBUSTNESS_AXES), "stress": lambda: stress_suite()}

    def __init__(self) -> None:
        self._built: dict[str, Suite] = {}

    def __getitem__(self, name: str) -> Suite:
        if name not in self._built:
            self._built[name] = self._make[name]()
        return self._built[name]

    def __iter__(self):
        return iter(self._make)

    def __len__(self) -> int:
        return len(self._make)


SUITES: Mapping[str, Suite] = _Suites()
"""The standard suites by name (``scripts/evaluate.py --suite``)."""

NOMINAL = "nominal"
"""The name of the cell every axis shares at its nominal level (the base scenario)."""


def cells(axes: Sequence[Axis]) -> list[tuple[str, Axis | None, Level | None]]:
    """``(cell name, axis, level)`` in run order: the nominal cell first, then every non-nominal level."""
    out: list[tuple[str, Axis | None, Level | None]] = [(NOMINAL, None, None)]
    for axis in axes:
        out += [(f"{axis.name}={level}", axis, level) for level in axis.levels if level != axis.nominal]
    return out


def _cell_scenarios(
    base: Scenario, axes: Sequence[Axis], combinations: Sequence[Perturbation]
) -> list[tuple[str, Scenario]]:
    """``(cell name, scenario)`` in run order: the nominal cell, then the axes' levels or the combinations."""
    if not combinations:
        return [(name, base if axis is None else axis.scenario(base, level)) for name, axis, level in cells(axes)]
    return [(NOMINAL, base), *((p.name, p.scenario(base)) for p in combinations)]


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
    progress: bool = False,
    combinations: Sequence[Perturbation] = (),
    jobs: int = 1,
) -> dict[str, Any]:
    """Run (or resume) the suite and return ``{cell: {"rows": [...], "key", "cell", "scenario", "cached"}}`` in
    cell order. The cells are the nominal cell and every non-nominal level of ``axes``, or, given
    ``combinations``, the nominal cell and one per combination.

    Policies are built once from their specs on the base scenario and reused in every cell. The cells still to
    run go through :func:`~quad_attitude_env.evaluation.batch.rollout_cells` (``backend="vector"``: many cells
    side by side in one batch, one ``predict`` per policy and one env step per cell at each control step; the
    rows are those of :func:`evaluate` cell by cell, which ``backend="serial"`` runs). Each finished cell is
    written atomically to ``out_dir/cells/<cell>.json`` (no wall times in it: a rerun writes the same bytes); a
    cell file whose key matches is loaded, not rerun (one that does not parse, or whose key differs, is rerun).
    ``progress`` shows one tqdm bar over all cells of the suite, with its ETA. ``jobs > 1`` (vector backend)
    runs those batches in that many forked worker processes, one thread each (in this process where processes
    cannot be forked: the workers inherit the built policies); the rows do not depend on it.
    """
    if isinstance(jobs, bool) or int(jobs) != jobs or jobs < 1:
        raise ValueError(f"jobs must be an integer >= 1, got {jobs!r}")
    base_scn = make_scenario(base)
    env = QuadAttitudeEnv(base_scn)
    built = {name: make_policy(name, env) for name in policies}
    configs = {name: jsonable(policy_config(built[name], name)) for name in policies}
    seeds = [int(s) for s in seeds]
    cell_dir = os.path.join(os.fspath(out_dir), "cells")
    os.makedirs(cell_dir, exist_ok=True)
    done: dict[str, Any] = {}
    todo: list[tuple[str, Scenario]] = []
    keys: dict[str, str] = {}
    scenarios = _cell_scenarios(base_scn, axes, combinations)
    for name, scenario in scenarios:
        keys[name] = key = _cell_key(scenario, seeds, configs)
        cell = _load_cell(os.path.join(cell_dir, f"{name}.json"))
        if cell is not None and cell.get("key") == key:
            done[name] = {**cell, "cached": True}
        else:
            todo.append((name, scenario))
    bar = None
    if progress and todo:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(scenarios), initial=len(scenarios) - len(todo), desc="suite", unit="cell",
                   mininterval=0.1 if sys.stderr.isatty() else 10.0,  # a log file gets a line every 10 s
                   bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.0f}/{total} cells [{elapsed}<{remaining}]")
    try:
        if backend == "serial":  # the reference path: one evaluate() per cell
            groups = (
                ([name], {name: evaluate(dict(built), scenario=scn, seeds=seeds, backend="serial",
                                         keep_trajectories=False).rows}, None)
                for name, scn in todo
            )  # fmt: skip
        elif jobs > 1 and CAN_FORK:
            groups = _forked_groups(built, todo, seeds, int(jobs))
        else:
            groups = rollout_cells(built, todo, seeds, progress=None if bar is None else bar.update)
        for names, rows, _wall in groups:
            for name in names:
                scenario = next(scn for n, scn in todo if n == name)
                cell = {"key": keys[name], "cell": name, "scenario": scenario.name, "rows": rows[name]}
                text = json_dumps(cell, indent=1) + "\n"
                atomic_write(os.path.join(cell_dir, f"{name}.json"), text)
                done[name] = {**json.loads(text), "cached": False}  # as a later run loads it (non-finite: null)
            if bar is not None:  # exact at the end of a group (the steps' fractions are approximate)
                bar.n = len(done)
                bar.refresh()
    finally:
        if bar is not None:
            bar.close()
    return {name: done[name] for name, _ in scenarios}


_FORKED: dict[str, Any] = {}
"""The built policies and seeds a forked suite worker inherits (set before its pool starts)."""


def _run_forked_group(group: list[tuple[str, Scenario]]):
    return next(rollout_cells(_FORKED["policies"], group, _FORKED["seeds"]))


def _forked_groups(built: Mapping[str, Any], todo: Sequence[tuple[str, Scenario]], seeds: Sequence[int], jobs: int):
    """:func:`rollout_cells`'s groups of ``todo``, run in ``jobs`` forked processes (which inherit the built
    policies), yielded as each finishes."""
    from concurrent.futures import as_completed

    _FORKED.update(policies=built, seeds=list(seeds))
    try:
        with worker_pool(jobs) as pool:
            futures = [pool.submit(_run_forked_group, group) for group in cell_groups(todo, len(built) * len(seeds))]
            for future in as_completed(futures):
                yield future.result()
    finally:
        _FORKED.clear()


def _column(rows: Sequence[Mapping[str, Any]], policy: str, column: str) -> np.ndarray:
    return np.asarray([r[column] for r in rows if r["policy"] == policy], dtype=float)


ALPHA = (1.0 - CI_LEVEL) / 2.0
"""One-sided level of "worse than the reference" (a paired 95 % CI above 0), family-wise under Holm."""
CVAR_FRACTION = 0.10
"""Tail of the leaderboard's CVaR: the mean RMSE of the worst 10 % of a policy's episodes in the suite."""


def aggregate(
    done: Mapping[str, Any], policies: Sequence[str], axes: Sequence[Axis], reference: str | None, n_boot: int = 2000
) -> dict[str, Any]:
    """Per cell and policy: mean RMSE with its 95 % bootstrap interval, crash count, and the paired difference to
    ``reference`` (a policy name, or None) with its one-sided bootstrap p-value; per policy the leaderboard line:
    nominal RMSE, worst cell, CVaR₁₀ over every episode of the suite, crashes, and the cells where it is worse
    than the reference — ``worse_than_reference`` (paired CI above 0) and ``worse_than_reference_holm`` (the
    same after a Holm–Bonferroni correction over the suite's cells, :func:`holm` at :data:`ALPHA`)."""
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
    names = list(stats)
    for p in policies:
        worst_cell = max(stats, key=lambda c: stats[c][p]["mean"])
        uncorrected = [c for c in names if stats[c][p].get("vs_reference", {}).get("ci", [np.nan])[0] > 0]
        p_values = [stats[c][p].get("vs_reference", {}).get("p_greater", np.nan) for c in names]
        corrected = [c for c, r in zip(names, holm(p_values, ALPHA)) if r and c in uncorrected]
        episodes = np.concatenate([_column(done[c]["rows"], p, METRIC) for c in names])
        leaderboard.append(
            {
                "policy": p,
                "nominal": stats[NOMINAL][p]["mean"],
                "nominal_ci": stats[NOMINAL][p]["ci"],
                "worst": stats[worst_cell][p]["mean"],
                "worst_cell": worst_cell,
                "cvar10": cvar(episodes, CVAR_FRACTION),
                "crashes": sum(stats[c][p]["crashes"] for c in stats),
                "crashed_cells": sorted(c for c in stats if stats[c][p]["crashes"]),
                "episodes": sum(stats[c][p]["n"] for c in stats),
                "worse_than_reference": sorted(uncorrected),
                "worse_than_reference_holm": sorted(corrected),
            }
        )
    axes_info = [
        {"name": a.name, "label": a.label, "levels": list(a.levels), "nominal": a.nominal, "description": a.description}
        for a in axes
    ]
    return {"metric": METRIC, "reference": reference, "axes": axes_info, "cells": stats, "leaderboard": leaderboard,
            "alpha": ALPHA, "cvar_fraction": CVAR_FRACTION}  # fmt: skip


def cell_name(axis: Axis, level: Level) -> str:
    """The cell holding ``axis`` at ``level`` (the shared nominal cell at the nominal level)."""
    return NOMINAL if level == axis.nominal else f"{axis.name}={level}"


def _fmt(x: float) -> str:
    return "—" if not np.isfinite(x) else (f"{x:.3g}" if abs(x) >= 10 else f"{x:.3f}")


def leaderboard_markdown(agg: Mapping[str, Any]) -> str:
    """The leaderboard table: per policy the nominal RMSE [95 % CI], the worst cell's mean RMSE, CVaR₁₀, total
    crashes (and crashed cells), and (with a reference policy) the number of cells where it is worse than the
    reference after the Holm correction over the suite's cells, with the uncorrected count (paired CI > 0)."""
    ref = agg["reference"]
    n_cells = len(agg["cells"])
    head = "| policy | nominal RMSE [°] | worst-case RMSE [°] (cell) | CVaR₁₀ [°] | crashes (cells) |"
    lines = [
        head + (f" cells worse than `{ref}` of {n_cells}, Holm (uncorrected) |" if ref else ""),
        "|---|---|---|---|---|" + "---|" * bool(ref),
    ]
    for e in agg["leaderboard"]:
        lo, hi = e["nominal_ci"]
        row = (f"| {e['policy']} | {_fmt(e['nominal'])} [{_fmt(lo)}, {_fmt(hi)}] | {_fmt(e['worst'])} "
               f"({e['worst_cell']}) | {_fmt(e.get('cvar10', np.nan))} | {e['crashes']}/{e['episodes']} "
               f"({len(e.get('crashed_cells', []))}) |")  # fmt: skip
        if ref:
            holm_n = len(e.get("worse_than_reference_holm", []))
            row += " — |" if e["policy"] == ref else f" {holm_n} ({len(e['worse_than_reference'])}) |"
        lines.append(row)
    return "\n".join(lines)


def _cell_text(s: Mapping[str, Any], with_ci: bool = True) -> str:
    txt = f"{_fmt(s['mean'])} [{_fmt(s['ci'][0])}, {_fmt(s['ci'][1])}]" if with_ci else _fmt(s["mean"])
    return txt + (f" ✗{s['crashes']}" if s["crashes"] else "")


def markdown(
    agg: Mapping[str, Any],
    axes: Sequence[Axis],
    policies: Sequence[str],
    episodes: int,
    combinations: Sequence[Perturbation] = (),
) -> str:
    """``robustness.md`` (the leaderboard, then one policy × level table per axis) or, with ``combinations``,
    ``stress.md`` (the leaderboard, then one row per cell: its levels and every policy's mean RMSE)."""
    title = "Stress suite" if combinations else "Robustness suite"
    lines = [
        f"# {title}",
        "",
        f"Metric: `{METRIC}` (mean of the per-axis tracking RMSEs [deg]), mean over {episodes} episodes per cell "
        "with its 95 % bootstrap interval; identical seeds for every policy within a cell. ✗n = n crashed episodes "
        "(their RMSE covers the time up to the crash, so read it together with the count). CVaR₁₀: the mean RMSE "
        "of the worst 10 % of the policy's episodes over every cell. \"Worse\": the paired bootstrap CI of the "
        "difference to the reference lies above 0, counted after a Holm–Bonferroni correction over the suite's "
        "cells (one-sided bootstrap p-values, family-wise α = 0.025) and, in parentheses, uncorrected.",
        "",
        "## Leaderboard",
        "",
        leaderboard_markdown(agg),
    ]
    if combinations:
        order = ", ".join(f"{a.name} ({a.label})" for a in ROBUSTNESS_AXES)
        lines += ["", "## Cells", "", f"Levels, in order: {order}.", ""]
        lines += ["| cell | levels | " + " | ".join(policies) + " |", "|---|---|" + "---|" * len(policies)]
        levels = {p.name: " / ".join(str(v) for _, v in p.levels) for p in combinations}
        for cell in agg["cells"]:
            row = [_cell_text(agg["cells"][cell][p], with_ci=False) for p in policies]
            lines.append(f"| {cell} | {levels.get(cell, 'base scenario')} | " + " | ".join(row) + " |")
        return "\n".join(lines) + "\n"
    for axis in axes:
        lines += ["", f"## {axis.label}", "", f"{axis.description}.", ""]
        lines.append("| policy | " + " | ".join(str(lv) + (" (nominal)" if lv == axis.nominal else "")
                                                for lv in axis.levels) + " |")  # fmt: skip
        lines.append("|---|" + "---|" * len(axis.levels))
        for p in policies:
            cells_txt = [_cell_text(agg["cells"][cell_name(axis, lv)][p]) for lv in axis.levels]
            lines.append(f"| {p} | " + " | ".join(cells_txt) + " |")
    return "\n".join(lines) + "\n"


def stress_figure(agg: Mapping[str, Any], policies: Sequence[str]) -> bytes:
    """PNG: per policy its cells' mean RMSE sorted ascending (a quantile curve over the suite's cells), cells
    with a crash marked ✗."""
    from .plots import _colors, _plt, _png

    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.6, 4.0), layout="constrained")
    colors = _colors(policies)
    for p in policies:
        cells_p = sorted(agg["cells"].values(), key=lambda c: c[p]["mean"])
        mean = np.array([c[p]["mean"] for c in cells_p], dtype=float)
        x = np.arange(1, mean.size + 1) / mean.size
        ax.plot(x, mean, "-", color=colors[p], label=p, lw=1.5)
        crashed = np.array([c[p]["crashes"] > 0 for c in cells_p])
        ax.plot(x[crashed], mean[crashed], "x", color=colors[p], ms=6)
    ax.set_xlabel("fraction of cells")
    ax.set_ylabel(f"cell mean {METRIC} [deg]")
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    fig.legend(*ax.get_legend_handles_labels(), loc="outside right upper", fontsize=8, frameon=False)
    ax.set_title("Stress suite: cells sorted by mean RMSE (x = a crash in the cell)")
    return _png(fig)


def axis_figure(agg: Mapping[str, Any], axis: Axis, policies: Sequence[str]) -> bytes:
    """PNG: mean RMSE against level per policy with its 95 % CI band; crashed cells marked ✗ with their count."""
    from .plots import _colors, _plt, _png

    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.6, 4.0), layout="constrained")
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
    fig.legend(*ax.get_legend_handles_labels(), loc="outside right upper", fontsize=8, frameon=False)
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
    combinations: Sequence[Perturbation] = (),
) -> dict[str, str]:
    """Write ``robustness.md``, ``robustness.json`` and ``robustness_<axis>.png`` (each atomically); with
    ``combinations`` (the stress suite), ``stress.md``, ``stress.json`` (with the cell list) and ``stress.png``."""
    agg = aggregate(done, policies, axes, reference, n_boot=n_boot)
    out = os.fspath(out_dir)
    paths: dict[str, str] = {}
    stem = "stress" if combinations else "robustness"

    def put(name: str, data: str | bytes) -> None:
        paths[name] = os.path.join(out, name)
        atomic_write(paths[name], data)

    put(f"{stem}.md", markdown(agg, axes, policies, episodes, combinations))
    extra = {}
    if combinations:
        extra = {"stress_cells": describe_list(combinations), "stress_digest": list_digest(combinations)}
    put(f"{stem}.json", json_dumps({**agg, **extra, "configuration": dict(configuration)}, indent=1) + "\n")
    if plots and combinations:
        put("stress.png", stress_figure(agg, policies))
    elif plots:
        for axis in axes:
            put(f"robustness_{axis.name}.png", axis_figure(agg, axis, policies))
    return paths


def suite_configuration(policies: Sequence[str], base: str, seeds: Sequence[int], backend: str) -> dict[str, Any]:
    """What ran: policies, base scenario, seeds, backend, and the git state of the tree."""
    return {"policies": list(policies), "base": base, "seeds": list(seeds), "backend": backend, "git": git_state()}
