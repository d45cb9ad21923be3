"""What an evaluation writes: the summary (per-policy statistics and paired differences), its Markdown and JSON
forms, the paper's Table 2 beside ours, ``episodes.csv`` — every file written atomically."""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from .. import metrics as M
from ..columns import COLUMN_DOCS, EPISODE_COLUMNS, METRIC_COLUMNS
from ..provenance import atomic_write, git_state
from ..serialization import json_dumps
from . import statistics as S

if TYPE_CHECKING:
    from .run import Results


# ---- the summary --------------------------------------------------------------------------------------------
REFERENCE_POLICY = "pid"
"""The default policy every other one is compared with in ``summary.md``."""


def summarize(
    results: Results, n_boot: int = 2000, seed: int = 0, reference: str | None = REFERENCE_POLICY
) -> dict[str, Any]:
    """Per-policy mean and IQM with 95 % percentile-bootstrap intervals for every metric, and paired
    differences ``A − B`` between every two policies (``paired``: per-episode differences on identical seeds,
    bootstrap interval of their mean; ``p_a_less`` is the fraction of episodes with A < B). ``reference`` names
    the policy the readable summary compares every other one with (``vs_reference[p]`` = the pair ``p −
    reference``; the first policy if ``reference`` was not evaluated; ``reference`` in the result says which).
    The bootstrap generator is seeded with ``seed``, so the summary is deterministic. Metrics with no finite
    value in any episode (the step-response columns without reference steps) are left out."""
    metrics = [c for c in METRIC_COLUMNS if np.isfinite(results.column(c)).any()]
    per_policy: dict[str, Any] = {}
    for name in results.policies:
        stats: dict[str, Any] = {
            col: S.describe(results.column(col, name), n_boot=n_boot, seed=seed) for col in metrics
        }
        stats["settled_fraction"] = float(np.mean(results.column("settled", name)))
        stats["termination_rate"] = float(np.mean(results.column("terminated", name)))
        per_policy[name] = stats
    paired: dict[str, Any] = {}
    for i, a in enumerate(results.policies):
        for b in results.policies[i + 1 :]:
            same = list(results.column("fingerprint", a)) == list(results.column("fingerprint", b))
            diffs = {
                col: S.paired_difference(results.column(col, a), results.column(col, b), n_boot=n_boot, seed=seed)
                for col in metrics
            }
            paired[f"{a} - {b}"] = {"a": a, "b": b, "identical_inputs": same, "metrics": diffs}
    ref = reference if reference in results.policies else results.policies[0]
    vs_reference = {}
    for p in results.policies:
        if p != ref:
            vs_reference[p] = {
                col: S.paired_difference(results.column(col, p), results.column(col, ref), n_boot=n_boot, seed=seed)
                for col in metrics
            }
    bootstrap = {"n_boot": n_boot, "seed": seed, "level": S.CI_LEVEL}
    out = {"per_policy": per_policy, "paired": paired, "reference": ref, "vs_reference": vs_reference,
           "bootstrap": bootstrap}  # fmt: skip
    if results.margins:
        out["stability_margins"] = results.margins
    return out


MARGIN_COLUMNS = (
    ("phase margin [°]", "phase_margin_deg", 1.0),
    ("gain margin [dB]", "gain_margin_db", 1.0),
    ("delay margin [ms]", "delay_margin_s", 1e3),
    ("crossover [rad/s]", "crossover_rad_s", 1.0),
)
"""Columns of the margins table: (header, key of ``stability_margins``, factor to the shown unit)."""


def margins_markdown(margins: dict[str, Any]) -> list[str]:
    """The margins section of ``summary.md``: one row per policy and axis (:func:`~.margins.linear_margins_of`)."""
    from .margins import OPERATING_POINT_EPISODES

    latency_ms = 1e3 * margins["nominal_latency_s"]
    lines = [
        "## Stability margins",
        "",
        "Each axis's loop broken at the actuator (the policy's own previous action on its side of the break), the "
        "other two axes closed, linearized at the policy's hover operating point (`point`: `trim`, where it holds "
        "the vehicle at rest; `zero_error` where it has no rest point), with the rotor lag, the zero-order hold "
        f"and the scenario's nominal latency ({latency_ms:.3g} ms: actuation + sensing, a range counted as its "
        "midpoint) in the loop; the delay margin is the extra delay the loop tolerates on top of it "
        "(`controllers.stability_margins`; disk margin: balanced, python-control).",
        "",
        *_header("policy", ["axis", *(h for h, _, _ in MARGIN_COLUMNS), "disk margin", "closed loop", "point"]),
    ]
    for name, axes in margins["policies"].items():
        op = margins.get("operating_point", {}).get(name)
        kind = margins.get("points", {}).get(name, {}).get("kind", "")
        for j, (axis, m) in enumerate(axes.items()):
            cells = [_fmt(m[key] * factor) for _, key, factor in MARGIN_COLUMNS]
            state = "stable" if m["closed_loop_stable"] else "UNSTABLE"
            if op is not None and not all(op["representative"][loop][j] for loop in op["representative"]):
                state += " — not representative"
            lines.append(_row(f"`{name}`", [axis, *cells, _fmt(m.get("disk_margin", float("nan"))), state, kind]))
    for name, why in margins.get("errors", {}).items():
        lines.append(_row(f"`{name}`", ["—", *("—" for _ in MARGIN_COLUMNS), "—", f"not linearized: {why}", "—"]))
    operating = margins.get("operating_point", {})
    if operating:
        lines += [
            "",
            "### PPN-PI at its operating point",
            "",
            "The zero-error margins above hold while |Υ| ≤ 1 (Γ'(0) = 1). Linear-regime fraction: the share of "
            "steps with |Υ| ≤ 1 in the outer (angle, Υ1) and inner (rate, Υ2) loop over the first "
            f"{OPERATING_POINT_EPISODES} episodes; at clip: the share with |Υ| at `upsilon_max`. Operating-point "
            "margins: the same loop with each PI scaled by its describing-function gain N at a sinusoid of the "
            "measured RMS of Υ (`controllers.margins.operating_point`). A row whose fraction is below one half "
            "in either loop is marked \"not representative\" above.",
            "",
            *operating_point_table(operating),
        ]
    return lines


def operating_point_table(operating: dict[str, Any], names: Sequence[str] | None = None) -> list[str]:
    """The lines of the "PPN-PI at its operating point" table (``stability_margins.operating_point`` of a summary):
    per policy (``names``, default all) and axis its loops' linear and clip fractions, their describing-function
    gains N and the margins with them."""
    lines = _header("policy", ["axis", "linear fraction outer / inner", "at clip inner", "N outer / inner",
                               *(h for h, _, _ in MARGIN_COLUMNS), "closed loop"])  # fmt: skip
    for name in operating if names is None else names:
        loops = operating[name]["loops"]
        for j, (axis, m) in enumerate(operating[name]["margins"].items()):
            frac = f"{loops['outer']['linear_fraction'][j]:.2f} / {loops['inner']['linear_fraction'][j]:.2f}"
            gains = f"{_fmt(loops['outer']['gain'][j])} / {_fmt(loops['inner']['gain'][j])}"
            cells = [_fmt(None if m[key] is None else m[key] * factor) for _, key, factor in MARGIN_COLUMNS]
            state = "stable" if m["closed_loop_stable"] else "UNSTABLE"
            clip = f"{loops['inner']['clip_fraction'][j]:.2f}"
            lines.append(_row(f"`{name}`", [axis, frac, clip, gains, *cells, state]))
    return lines


def run_configuration(results: Results, argv: Sequence[str] | None = None, jobs: int = 1) -> dict[str, Any]:
    """What ran: package version, git commit, Python/NumPy versions, command line, scenario, policies."""
    import platform

    from .. import __version__

    wall = {
        n: {"mean_s": float(np.mean(v)), "total_s": float(np.sum(v)), "per_episode_s": [round(x, 4) for x in v]}
        for n, v in results.wall_times.items()
    }
    return {
        "package": "quad-attitude",
        "version": __version__,
        "git": git_state(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "argv": list(argv) if argv is not None else None,
        "jobs": jobs,
        **results.config,
        "wall_time": wall,
        "columns": COLUMN_DOCS,
    }


def _fmt(x: float, digits: int = 3) -> str:
    if x is None or not np.isfinite(x):
        return "—"
    ax = abs(x)
    if ax != 0 and (ax >= 1e4 or ax < 1e-3):
        return f"{x:.2e}"
    return f"{x:.{digits}g}" if ax >= 1 else f"{x:.{digits}f}".rstrip("0").rstrip(".") if ax else "0"


def _ci(stat: dict, key: str) -> str:
    lo, hi = stat[f"{key}_ci"] if f"{key}_ci" in stat else stat["ci"]
    point = stat[key] if key in stat else stat["mean_diff"]
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return _fmt(point)
    return f"{_fmt(point)} [{_fmt(lo)}, {_fmt(hi)}]"


# ---- Markdown -----------------------------------------------------------------------------------------------
def _row(first: str, cells: Iterable[str]) -> str:
    """One Markdown table row: ``| first | cell | ... |``."""
    return "| " + " | ".join([first, *cells]) + " |"


def _header(first: str, columns: Sequence[str]) -> list[str]:
    """The two header lines of a Markdown table with a ``first`` column and then ``columns``."""
    return [_row(first, columns), "|---|" + "---|" * len(columns)]


PAPER_TABLE2: tuple[tuple[str, str, str, str], ...] = (
    ("RMSE for φ (deg)", "rmse_roll_deg", "0.85", "0.12"),
    ("MAE for φ (deg)", "maxerr_roll_deg", "2.10", "0.30"),
    ("RMSE for θ (deg)", "rmse_pitch_deg", "0.78", "0.10"),
    ("MAE for θ (deg)", "maxerr_pitch_deg", "1.95", "0.28"),
    ("RMSE for ψ (deg)", "rmse_yaw_deg", "1.20", "0.15"),
    ("MAE for ψ (deg)", "maxerr_yaw_deg", "3.00", "0.35"),
    ("Settling time (s)", "settling_time_s", "3.5", "1.2"),
    ("Control effort (N·m, ours: RMS ‖τ_cmd‖)", "effort", "12.5", "8.7"),
)
"""The paper's Table 2: (row label, our column, Traditional PID, Proposed PPN-PI). "MAE" is the maximum absolute
error; the paper's effort "norm" has no stated definition or unit (ours: RMS ‖τ_cmd‖ [N·m])."""


def summary_markdown(results: Results, summary: dict[str, Any], config: dict[str, Any]) -> str:
    """The human-readable summary: per-policy mean and IQM (95 % CIs), paired differences, configuration."""
    pols = results.policies
    lines = [
        f"# Evaluation on `{results.scenario}`: {len(results.seeds)} episodes per policy",
        "",
        f"Seeds {results.seeds[0]}…{results.seeds[-1]} (episode k of every policy uses seed {results.seeds[0]} + k; "
        "identical exogenous inputs, see the `fingerprint` column of episodes.csv). Intervals: 95 % percentile "
        f"bootstrap ({summary['bootstrap']['n_boot']} resamples, seed {summary['bootstrap']['seed']}).",
        "",
        "## Mean [95 % CI]",
        "",
        *_header("metric", pols),
    ]
    pp = summary["per_policy"]
    metrics = [c for c in METRIC_COLUMNS if c in pp[pols[0]]]
    boot = {"n_boot": summary["bootstrap"]["n_boot"], "seed": summary["bootstrap"]["seed"]}
    settled = {p: S.describe(settled_times(results, p), **boot) for p in pols}

    def stat(p: str, col: str) -> dict:  # the settling time over the episodes that settled
        return settled[p] if col == "settling_time_s" else pp[p][col]

    def label(col: str) -> str:
        return f"{col} (settled episodes)" if col == "settling_time_s" else col

    for col in metrics:
        lines.append(_row(label(col), (_ci(stat(p, col), "mean") for p in pols)))
    lines.append(_row("settled fraction", (_fmt(pp[p]["settled_fraction"]) for p in pols)))
    lines += ["", SETTLING_LEGEND_MD]
    lines += ["", "## IQM [95 % CI]", "", *_header("metric", pols)]
    for col in metrics:
        lines.append(_row(label(col), (_ci(stat(p, col), "iqm") for p in pols)))
    if summary.get("vs_reference"):
        ref = summary["reference"]
        others = list(summary["vs_reference"])
        lines += [
            "",
            f"## Paired differences to `{ref}`: policy − {ref}, mean over episodes [95 % CI] (negative = lower "
            f"than {ref})",
            "",
            f"Per seed, each policy's metric minus `{ref}`'s on the same episode; every other pair of policies is "
            "in summary.json (`paired`).",
            "",
            *_header("metric", [f"{p} − {ref}" for p in others]),
        ]
        for col in metrics:
            lines.append(_row(col, (_ci(summary["vs_reference"][p][col], "mean_diff") for p in others)))
    if summary["paired"]:
        same = all(v["identical_inputs"] for v in summary["paired"].values())
        lines += ["", f"Identical exogenous inputs across policies (fingerprints): {'yes' if same else 'NO'}."]
    if "stability_margins" in summary:
        lines += ["", *margins_markdown(summary["stability_margins"])]
    wall = config.get("wall_time", {})
    lines += [
        "",
        "## Configuration",
        "",
        f"- package {config.get('package')} {config.get('version')}, git {config.get('git', {}).get('commit')}"
        f"{' (dirty tree)' if config.get('git', {}).get('dirty') else ''}, Python {config.get('python')}, "
        f"NumPy {config.get('numpy')}",
        f"- command: `{' '.join(config['argv'])}`" if config.get("argv") else "- command: (from Python)",
        f"- scenario `{results.scenario}`, overrides {json_dumps(config.get('env_overrides', {}))}; full scenario in "
        "summary.json",
    ]
    for name in pols:
        pc = config.get("policies", {}).get(name, {})
        w = wall.get(name, {})
        lines.append(
            f"- `{name}`: {pc.get('class')}"
            + (f", path {pc['path']}" if "path" in pc else "")
            + (f", params {json_dumps(pc['params'])}" if "params" in pc else "")
            + (f"; wall time {w['mean_s']:.3f} s/episode" if w else "")
        )
    lines += ["", "## Columns", ""]
    lines += [f"- `{k}`: {v}" for k, v in COLUMN_DOCS.items()]
    return "\n".join(lines) + "\n"


def paper_table(results: Results, summary: dict[str, Any] | None = None) -> str:
    """The paper's Table 2 beside our measured means (and 95 % CIs) per policy, as Markdown."""
    summary = summary if summary is not None else summarize(results)
    pp = summary["per_policy"]
    pols = results.policies
    band = float(results.config.get("settling_band_rad", M.SETTLING_BAND))
    n = len(results.seeds)
    lines = [
        f"Table 2 of the paper vs. our measurement on `{results.scenario}` (mean [95 % CI] over {n} episodes)",
        "",
        *_header("metric", ["paper: Traditional PID", "paper: Proposed PPN-PI", *[f"ours: {p}" for p in pols]]),
    ]
    for label, col, pid, ppn in PAPER_TABLE2:
        lines.append(_row(label, [pid, ppn, *(_ci(pp[p][col], "mean") for p in pols)]))
    for label, key in (("Crashed episodes", "termination_rate"), ("Settled episodes", "settled_fraction")):
        lines.append(_row(label, ["—", "—", *(f"{int(round(pp[p][key] * n))}/{n}" for p in pols)]))
    lines += [
        "",
        "MAE = maximum absolute error. Settling time: earliest time after which all three angle errors stay below "
        f"{band:.4g} rad ({np.rad2deg(band):.3g}°) to the end, for at least 1 s; episodes that never settle count "
        "as the episode length. "
        "Control effort: RMS of the commanded torque norm [N·m] (the paper's 'norm' is unspecified, so its "
        "values are not comparable in scale). Crashed episodes' metrics cover the time until the crash.",
    ]
    return "\n".join(lines) + "\n"


SHORT_MARGINS = (("DM ms", "delay_margin_s", 1e3), ("PM°", "phase_margin_deg", 1.0),
                 ("GM dB", "gain_margin_db", 1.0), ("ωc rad/s", "crossover_rad_s", 1.0))  # fmt: skip
"""The margin columns of :func:`short_summary`: the worst axis's linear delay, phase and gain margins and the
largest crossover (:func:`~.margins.linear_margins_of`)."""


def settled_times(results: Results, name: str) -> np.ndarray:
    """The policy's per-episode settling times [s], NaN for an episode that never settled (episodes.csv and
    summary.json count it at the episode length, with ``settled`` 0)."""
    times = np.asarray(results.column("settling_time_s", name), dtype=float)
    return np.where(np.asarray(results.column("settled", name), dtype=bool), times, np.nan)


SETTLING_LEGEND_MD = (
    "settling_time_s: over the episodes that settled (their share: settled fraction); — = never settled within "
    "the episode. The paired differences below and summary.json count an episode that never settled at the "
    "episode length (`settled` 0 in episodes.csv). return: the sum of the env's reward over the episode."
)
"""The note under ``summary.md``'s table of means."""


def short_legend(results: Results) -> list[str]:
    """The lines under :func:`short_summary`'s table: what each column is, its unit, and what — means."""
    band = float(results.config.get("settling_band_rad", M.SETTLING_BAND))
    n = len(results.seeds)
    return [
        f"means over {n} episode{'s' if n != 1 else ''} per policy. RMSE: root mean square of the true attitude "
        "error per axis (φ roll, θ pitch, ψ yaw) [deg], mean = the mean of the three",
        f"settle s: mean settling time of the episodes that settled (all three angle errors inside "
        f"±{np.rad2deg(band):.3g}° to the end, for at least the last 1 s) [s]; — = never settled within the "
        "episode; settled: share of the episodes that did",
        "effort: RMS of the commanded torque norm [N·m]; return: the sum of the env's reward over the episode "
        "(higher is better); crashed: share of episodes ended by a crash",
    ]


def short_summary(results: Results, summary: dict[str, Any]) -> str:
    """A compact plain-text table of the headline means for the terminal, with each policy's linear margins (worst
    axis) beside its effort when the evaluation computed them, and a legend of its columns under it
    (:func:`short_legend`). Its settling time is the mean over the episodes that settled (— if none did)."""
    cols = ("rmse_roll_deg", "rmse_pitch_deg", "rmse_yaw_deg", "rmse_mean_deg")
    heads = ["RMSE φ°", "RMSE θ°", "RMSE ψ°", "RMSE mean°", "settle s", "settled", "effort N·m", "return",
             "crashed"]  # fmt: skip
    worst = summary.get("stability_margins", {}).get("worst", {})
    if worst:
        heads += [h for h, _, _ in SHORT_MARGINS]
    width = max(12, *(len(p) for p in results.policies))
    lines = [f"{'policy':<{width}} " + " ".join(f"{h:>10}" for h in heads)]
    for p in results.policies:
        st = summary["per_policy"][p]
        times = settled_times(results, p)
        settle = float(np.nanmean(times)) if np.isfinite(times).any() else None
        cells = [f"{_fmt(st[c]['mean']):>10}" for c in cols]
        cells += [f"{_fmt(settle):>10}", f"{st['settled_fraction']:>10.0%}"]
        cells += [f"{_fmt(st[c]['mean']):>10}" for c in ("effort", "return")] + [f"{st['termination_rate']:>10.0%}"]
        if worst:
            w = worst.get(p)
            cells += [f"{'—' if w is None else _fmt(w[k] * f) + ('' if w['closed_loop_stable'] else '!'):>10}"
                      for _, k, f in SHORT_MARGINS]  # fmt: skip
        lines.append(f"{p:<{width}} " + " ".join(cells))
    lines += short_legend(results)
    if worst:
        lines.append("margins: worst axis, linear at hover (! = the linearized loop is unstable; DM 0); "
                     "summary.md has every axis")
    return "\n".join(lines)


# ---- files (atomic) -----------------------------------------------------------------------------------------
def _csv_value(v: Any) -> str:
    if isinstance(v, bool | np.bool_):
        return str(int(v))
    if isinstance(v, float | np.floating):
        return repr(float(v)) if np.isfinite(v) else "nan"
    return str(v)


def episodes_csv(results: Results) -> str:
    """``episodes.csv`` text: a header of :data:`EPISODE_COLUMNS`, one row per (policy, episode), floats in
    shortest round-trip form (``repr``), so identical runs give byte-identical files."""
    import csv
    import io

    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(EPISODE_COLUMNS)
    for row in results.rows:
        writer.writerow([_csv_value(row[c]) for c in EPISODE_COLUMNS])
    return buf.getvalue()


def write_outputs(
    results: Results,
    out_dir: str | os.PathLike,
    *,
    with_paper_table: bool = False,
    plots: bool = True,
    plot_episode: int = 0,
    argv: Sequence[str] | None = None,
    jobs: int = 1,
    n_boot: int = 2000,
    summary: dict[str, Any] | None = None,
    reference: str | None = REFERENCE_POLICY,
) -> dict[str, str]:
    """Write ``episodes.csv``, ``summary.json``, ``summary.md``, the figures and (optionally)
    ``paper_table.md`` into ``out_dir``, each atomically. Returns {name: path}."""
    out = os.fspath(out_dir)
    os.makedirs(out, exist_ok=True)
    paths: dict[str, str] = {}
    summary = summary if summary is not None else summarize(results, n_boot=n_boot, reference=reference)
    config = run_configuration(results, argv=argv, jobs=jobs)

    def put(name: str, data: str | bytes) -> None:
        path = os.path.join(out, name)
        atomic_write(path, data)
        paths[name] = path

    put("episodes.csv", episodes_csv(results))
    put("summary.json", json_dumps({"summary": summary, "configuration": config}, indent=2, ensure_ascii=False) + "\n")
    put("summary.md", summary_markdown(results, summary, config))
    if with_paper_table:
        put("paper_table.md", paper_table(results, summary))
    if plots:
        from . import plots as P

        for name, data in P.all_figures(results, episode=plot_episode).items():
            put(name, data)
    return paths
