"""The delay trade-off: every policy, and every training seed of every recipe, on the delay cells of one scenario
against a reference (the PID), with its delay margin and its torque.

Per policy, on identical seeds (episode ``k`` of every policy and cell reset with ``seed_offset + k``): the
per-episode RMSE on each cell of :data:`quad_attitude_env.delay_cells.DELAY_CELLS`, its crashes, the nominal
cell's RMS commanded torque (the ``effort`` column, N·m), the paired nominal difference to the reference with its
bootstrap interval, crashes on ``hard`` and the worst axis' delay margin by both methods of the margins
instrument: the linear loop at the rest point (:func:`quad_attitude_env.evaluation.margins.linear_margins_of`) and
the loop measured by a 2 % sinusoid injected at the actuator (:mod:`controllers.empirical_margins`, validation
seeds 10000..10003). A policy *dominates* the reference when it beats it nominally (paired 95 % interval below 0),
is at most :data:`NO_WORSE` × its mean RMSE in every other cell, never crashes there nor on ``hard``, and has a
delay margin at least the reference's; the verdict is given for each margin method (a learned policy can chatter
in a small limit cycle around an equilibrium its linearization calls unstable, while the loop it closes on
signals of operating size keeps a margin). A recipe (a study directory of ``seed_S`` runs) is aggregated over its
training seeds: the IQM of the per-episode RMSE with rliable's stratified bootstrap interval, per cell, and how
many seeds dominate.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..delay_cells import DELAY_CELLS, cell_episodes, delay_cells
from ..rollout import METRICS, rollout_batch
from ..scenarios import make_scenario
from . import statistics as S

NO_WORSE = 1.1
"""A cell is "no worse" than the reference's at most this ratio of mean RMSE."""
MARGIN_RTOL = 1e-3
"""Relative tolerance of "a delay margin at least the reference's" (the same loop through two code paths, e.g. a
residual whose correction is still zero, differs from its base's in the last digits)."""
NOMINAL = "nominal"


def hard_crashes(policy: Any, seeds: Sequence[int], airframe: str | None = None) -> int:
    """Episodes of ``hard`` (on ``seeds``, flown by ``airframe``) that end in a crash."""
    hard = "hard" if airframe is None else make_scenario("hard", airframe=airframe)
    return sum(int(t.terminated) for t in rollout_batch(policy, None, list(seeds), scenario=hard, record=METRICS))


def policy_row(policy: Any, name: str, scenario: Any, seeds: Sequence[int], hard_seeds: Sequence[int],
               airframe: str | None = None) -> dict:  # fmt: skip
    """One policy's cells, torque, ``hard`` crashes and worst-axis linear margins (on ``airframe``)."""
    from ..env import QuadAttitudeEnv
    from .margins import linear_margins_of
    from .registry import margin_tools

    scenario = make_scenario(scenario) if airframe is None else make_scenario(scenario, airframe=airframe)
    env = QuadAttitudeEnv(scenario)
    margins = linear_margins_of({name: policy}, env)
    env.close()
    worst = margins["worst"].get(name)
    return {
        "cells": cell_episodes(policy, delay_cells(scenario), seeds),
        "hard_crashes": hard_crashes(policy, hard_seeds, airframe),
        "delay_margin_s": None if worst is None else (worst["delay_margin_s"] if worst["closed_loop_stable"] else 0.0),
        "measured_delay_margin_s": margin_tools()[1].measured_delay_margin(policy, scenario),
        "margins_error": margins["errors"].get(name),
    }


def verdict(row: Mapping[str, Any], reference: Mapping[str, Any]) -> dict[str, Any]:
    """Ratios of mean RMSE to the reference per cell, the paired nominal difference, and whether ``row``
    dominates ``reference`` (module docstring), with the reasons it does not."""
    ratios, why = {}, []
    for cell in DELAY_CELLS:
        ours, ref = row["cells"][cell], reference["cells"][cell]
        ratios[cell] = float(np.mean(ours["rmse_deg"]) / np.mean(ref["rmse_deg"]))
        if any(ours["crashed"]):
            why.append(f"crashes at {cell}")
        elif cell != NOMINAL and ratios[cell] > NO_WORSE:
            why.append(f"{ratios[cell]:.2f}x at {cell}")
    paired = S.paired_difference(row["cells"][NOMINAL]["rmse_deg"], reference["cells"][NOMINAL]["rmse_deg"])
    if not paired["ci"][1] < 0:
        why.append("does not beat it nominally")
    if row["hard_crashes"]:
        why.append(f"{row['hard_crashes']} crashes on hard")
    margin_why = {}
    for key, method in (("delay_margin_s", "linear"), ("measured_delay_margin_s", "measured")):
        dm, ref_dm = row[key], reference[key]
        ok = dm is not None and ref_dm is not None and dm >= ref_dm * (1.0 - MARGIN_RTOL)
        value = "unknown" if dm is None else f"{1e3 * dm:.1f} ms"
        margin_why[method] = [] if ok else [f"{method} delay margin {value} below the reference's {_ms(ref_dm)}"]
    return {"ratio": ratios, "nominal_paired": paired, "dominates": not why and not margin_why["measured"],
            "dominates_linear": not why and not margin_why["linear"],
            "why_not": why + margin_why["measured"] + margin_why["linear"]}  # fmt: skip


def study_runs(path: str | Path) -> list[Path]:
    """The finished seed runs (``seed_S/meta.json``) of a study directory, by seed."""
    runs = [p for p in Path(path).glob("seed_*") if (p / "meta.json").exists()]
    return sorted(runs, key=lambda p: int(p.name.split("_", 1)[1]))


def aggregate(rows: Sequence[Mapping[str, Any]], verdicts: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """A recipe over its training seeds: per cell the IQM of the per-episode RMSE with rliable's interval, the
    IQM of the seeds' RMS torque and delay margins, crashes, and the count of seeds that dominate."""
    from .study import iqm_interval

    out: dict[str, Any] = {"seeds": len(rows), "dominating_seeds": sum(v["dominates"] for v in verdicts),
                           "dominating_seeds_linear": sum(v["dominates_linear"] for v in verdicts), "cells": {}}
    for cell in DELAY_CELLS:
        scores = np.array([r["cells"][cell]["rmse_deg"] for r in rows])
        out["cells"][cell] = {"iqm_deg": list(iqm_interval(scores)), "crashes": int(sum(sum(r["cells"][cell]["crashed"])
                              for r in rows))}  # fmt: skip
    dms = [r["delay_margin_s"] for r in rows if r["delay_margin_s"] is not None]
    out["delay_margin_s_iqm"] = S.iqm(np.array(dms)) if dms else None
    out["measured_delay_margin_s_iqm"] = S.iqm(np.array([r["measured_delay_margin_s"] for r in rows]))
    out["effort_iqm"] = S.iqm(np.array([np.mean(r["cells"][NOMINAL]["effort"]) for r in rows]))
    out["hard_crashes"] = int(sum(r["hard_crashes"] for r in rows))
    return out


def tradeoff(
    policies: Mapping[str, Any],
    studies: Mapping[str, Sequence[tuple[str, Any]]] | None = None,
    *,
    reference: str = "pid",
    scenario: str = "default",
    seeds: Sequence[int] = range(20),
    hard_seeds: Sequence[int] = range(20),
    airframe: str | None = None,
) -> dict[str, Any]:
    """The trade-off of single ``policies`` ({name: policy}, ``reference`` among them) and recipes (``studies``:
    {recipe: [(seed run name, policy), ...]}) on the delay cells of ``scenario`` flown by ``airframe``."""
    if reference not in policies:
        raise ValueError(f"reference {reference!r} must be one of the policies, got {sorted(policies)}")
    rows = {name: policy_row(p, name, scenario, seeds, hard_seeds, airframe) for name, p in policies.items()}
    ref = rows[reference]
    out: dict[str, Any] = {"reference": reference, "scenario": scenario, "seeds": list(seeds),
                           "hard_seeds": list(hard_seeds), "cells": {k: list(v) for k, v in DELAY_CELLS.items()},
                           "no_worse": NO_WORSE, "policies": {}, "recipes": {}}  # fmt: skip
    if airframe is not None:
        out["airframe"] = airframe
    for name, row in rows.items():
        out["policies"][name] = {**row, **verdict(row, ref)}
    for recipe, runs in (studies or {}).items():
        seed_rows = {run: policy_row(p, run, scenario, seeds, hard_seeds, airframe) for run, p in runs}
        verdicts = {run: verdict(r, ref) for run, r in seed_rows.items()}
        out["recipes"][recipe] = {"runs": {run: {**seed_rows[run], **verdicts[run]} for run in seed_rows},
                                  **aggregate(list(seed_rows.values()), list(verdicts.values()))}  # fmt: skip
    return out


def _ms(s: float | None) -> str:
    return "n/a" if s is None else f"{1e3 * s:.1f}"


def _dms(row: Mapping[str, Any]) -> str:
    return f"{_ms(row['measured_delay_margin_s'])} / {_ms(row['delay_margin_s'])}"


def _yes(row: Mapping[str, Any]) -> str:
    return f"{'yes' if row['dominates'] else 'no'} / {'yes' if row['dominates_linear'] else 'no'}"


def _row_cells(row: Mapping[str, Any], ref: Mapping[str, Any]) -> list[str]:
    out = []
    for cell in DELAY_CELLS:
        c = row["cells"][cell]
        mean = float(np.mean(c["rmse_deg"]))
        crash = f", {sum(c['crashed'])} crashed" if any(c["crashed"]) else ""
        ratio = "" if row is ref else f" ({row['ratio'][cell]:.2f}x)"
        out.append(f"{mean:.3f}{ratio}{crash}")
    return out


def markdown(result: Mapping[str, Any], shipped: Sequence[str] = ()) -> str:
    """The trade-off table (single policies, then recipes as IQM over seeds with each seed below), and why each
    non-dominating policy falls short."""
    ref = result["policies"][result["reference"]]
    head = " | ".join(f"{c} [deg]" for c in DELAY_CELLS)
    lines = [f"Mean RMSE on `{result['scenario']}` and its delay cells, seeds {result['seeds'][0]}.."
             f"{result['seeds'][-1]} (ratio to `{result['reference']}`); DM = worst-axis linear delay margin; "
             f"torque = RMS commanded torque, nominal; `*` = shipped. DM = the worst axis' delay margin, measured by "
             "injection at the actuator / of the linear loop at rest; dominates = by the measured / the linear "
             "margin.", "",
             f"| policy | {head} | DM meas. / lin. [ms] | torque [N·m] | hard crashes | dominates |",
             "|---|" + "---|" * (len(DELAY_CELLS) + 4)]  # fmt: skip
    for name, row in result["policies"].items():
        mark = " *" if name in shipped else ""
        torque = float(np.mean(row["cells"][NOMINAL]["effort"]))
        dom = "reference" if row is ref else _yes(row)
        lines.append(f"| `{name}`{mark} | " + " | ".join(_row_cells(row, ref)) + f" | {_dms(row)} | {torque:.3f} | "
                     f"{row['hard_crashes']} | {dom} |")  # fmt: skip
    for recipe, agg in result["recipes"].items():
        cells = []
        for cell in DELAY_CELLS:
            iqm, lo, hi = agg["cells"][cell]["iqm_deg"]
            crash = f", {agg['cells'][cell]['crashes']} crashed" if agg["cells"][cell]["crashes"] else ""
            cells.append(f"{iqm:.3f} [{lo:.3f}, {hi:.3f}]{crash}")
        lines.append(f"| **{recipe}** (IQM, {agg['seeds']} seeds) | " + " | ".join(cells)
                     + f" | {_ms(agg['measured_delay_margin_s_iqm'])} / {_ms(agg['delay_margin_s_iqm'])} | "
                     f"{agg['effort_iqm']:.3f} | {agg['hard_crashes']} | {agg['dominating_seeds']}/{agg['seeds']} / "
                     f"{agg['dominating_seeds_linear']}/{agg['seeds']} |")  # fmt: skip
        for run, row in agg["runs"].items():
            torque = float(np.mean(row["cells"][NOMINAL]["effort"]))
            lines.append(f"| &nbsp; `{run}` | " + " | ".join(_row_cells(row, ref))
                         + f" | {_dms(row)} | {torque:.3f} | {row['hard_crashes']} | {_yes(row)} |")
    lines += ["", "Why a policy does not dominate the reference:", ""]
    for name, row in [*result["policies"].items(), *[(f"{recipe}/{r}", x) for recipe, a in result["recipes"].items()
                                                       for r, x in a["runs"].items()]]:  # fmt: skip
        if row is not ref and row["why_not"]:
            lines.append(f"- `{name}`: " + "; ".join(row["why_not"]))
    return "\n".join(lines) + "\n"


def figure(result: Mapping[str, Any], shipped: Sequence[str] = (), limits: tuple[float, float] = (0.4, 1.6)) -> bytes:
    """Two panels, both against the nominal RMSE ratio to the reference: the worst delay cell's RMSE ratio (left)
    and the measured delay margin (right). Single policies are labelled markers (a star if shipped, an x if it
    crashes in some cell), each recipe's seeds small markers around its IQM; policies outside ``limits`` (the
    ratio axes' range) are listed under the figure."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ref_cells = result["policies"][result["reference"]]["cells"]

    def worst(r):
        return max(v for c, v in r.items() if c != NOMINAL)

    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 5.2))
    outside = []
    for name, row in result["policies"].items():
        r = row["ratio"]
        x, y, dm = r[NOMINAL], worst(r), 1e3 * row["measured_delay_margin_s"]
        if not (limits[0] <= x <= limits[1] and limits[0] <= y <= limits[1]):
            outside.append(f"{name} ({x:.1f}x, {y:.1f}x)")
            continue
        crashed = any(any(row["cells"][c]["crashed"]) for c in DELAY_CELLS)
        marker = "*" if name in shipped else ("x" if crashed else "o")
        for ax, yy in ((left, y), (right, dm)):
            ax.scatter([x], [yy], marker=marker, s=110 if marker == "*" else 60, color="k", zorder=3)
            ax.annotate(name, (x, yy), textcoords="offset points", xytext=(5, 4), fontsize=8)
    for i, (recipe, agg) in enumerate(result["recipes"].items()):
        color = f"C{i}"
        pts = [(r["ratio"], 1e3 * r["measured_delay_margin_s"]) for r in agg["runs"].values()]
        left.scatter([p[NOMINAL] for p, _ in pts], [worst(p) for p, _ in pts], s=18, color=color, alpha=0.6)
        right.scatter([p[NOMINAL] for p, _ in pts], [dm for _, dm in pts], s=18, color=color, alpha=0.6)
        iqm = {c: agg["cells"][c]["iqm_deg"][0] / np.mean(ref_cells[c]["rmse_deg"]) for c in DELAY_CELLS}
        left.scatter([iqm[NOMINAL]], [worst(iqm)], s=130, color=color, edgecolor="k", zorder=2,
                     label=f"{recipe} (IQM of {agg['seeds']} seeds)")  # fmt: skip
        right.scatter([iqm[NOMINAL]], [1e3 * agg["measured_delay_margin_s_iqm"]], s=130, color=color, edgecolor="k",
                      zorder=2)  # fmt: skip
    ref_dm = 1e3 * result["policies"][result["reference"]]["measured_delay_margin_s"]
    left.axhline(NO_WORSE, color="0.6", lw=0.8, ls="--")
    right.axhline(ref_dm, color="0.6", lw=0.8, ls="--")
    for ax in (left, right):
        ax.axvline(1.0, color="0.6", lw=0.8)
        ax.set_xlim(*limits)
        ax.set_xlabel(f"nominal RMSE / {result['reference']}'s (left of the line: more accurate)")
    left.set_ylim(*limits)
    left.set_ylabel(f"worst delay cell's RMSE / {result['reference']}'s (dashed: {NO_WORSE}x)")
    right.set_ylabel(f"measured delay margin, worst axis [ms] (dashed: {result['reference']}'s)")
    left.set_title("Accuracy against delay (lower left is better)")
    right.set_title("Accuracy against margin (upper left is better)")
    if result["recipes"]:
        left.legend(fontsize=7, loc="upper left")
    if outside:
        fig.text(0.01, 0.01, "outside the ratio range: " + ", ".join(outside), fontsize=7)
    buf = io.BytesIO()
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()
