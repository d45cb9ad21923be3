"""A training-seed study: the seeds of one recipe (``scripts/train_ppo.py --seeds 0-4 --out DIR``) evaluated
against a reference policy on identical evaluation seeds, aggregated over training seeds.

``DIR/study.json`` and ``DIR/study.md`` hold, per training seed, the paired comparison with the reference on each
scenario (evaluation seeds ``0..episodes-1``), its crashes, wall time and steps; over the training seeds, the
interquartile mean (IQM) of the per-episode RMSE with a 95 % stratified-bootstrap interval and the probability of
improvement over the reference (``rliable``: Agarwal et al., NeurIPS 2021; the runs are resampled within each
evaluation episode). ``DIR/learning_curves.csv`` and ``.png`` give the seeds' learning curves (validation RMSE,
seeds 10000+) against training wall clock and steps, median with the interquartile band and the range.

The seed picked to ship is fixed before training by :data:`SELECTION_RULE`: the median training seed by its RMSE on
validation episodes ``10000..`` of the training scenario, never by the evaluation seeds reported.
"""

from __future__ import annotations

import json
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..provenance import atomic_write
from ..scenarios import REPORT_SCENARIOS
from . import statistics as S
from .run import evaluate

VALIDATION_SEED = 10_000
"""First validation seed (the learning curve's and the shipping rule's); evaluation seeds start at 0."""
SELECTION_RULE = (
    "the training seed with the median mean RMSE on validation episodes 10000..10019 of its training scenario "
    "(the lower median for an even count)"
)
DELAY_SELECTION_RULE = (
    "the training seed with the lowest delay score (its worst ratio of mean RMSE to the reference over the delay "
    "cells nominal, +10 ms, +20 ms and 10 + 10 ms; a crash counts as infinite) on validation episodes "
    "10000..10019 of its training scenario, ties to the lower nominal RMSE; for recipes with margin-aware selection"
)
BOOTSTRAP_REPS = 2000


def _meta(run: Path) -> dict[str, Any]:
    return json.loads((run / "meta.json").read_text())


def iqm_interval(scores: np.ndarray, reps: int = BOOTSTRAP_REPS, seed: int = 0) -> tuple[float, float, float]:
    """IQM of ``scores`` (runs × episodes) with rliable's 95 % stratified-bootstrap interval (runs resampled
    within each episode): ``(iqm, low, high)``."""
    from rliable import library as rly
    from rliable import metrics

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)  # arch's notice about rliable's random_state argument
        point, ci = rly.get_interval_estimates(
            {"x": np.asarray(scores, dtype=float)},
            lambda x: np.array([metrics.aggregate_iqm(x)]),
            reps=reps,
            random_state=np.random.RandomState(seed),
        )
    return float(point["x"][0]), float(ci["x"][0, 0]), float(ci["x"][1, 0])


def probability_of_improvement(scores: np.ndarray, reference: np.ndarray) -> float:
    """rliable's probability that a random run of ``scores`` has a lower value than one of ``reference`` on the
    same episode (runs × episodes each; lower is better), averaged over episodes."""
    from rliable import metrics

    return float(metrics.probability_of_improvement(-np.asarray(scores, float), -np.asarray(reference, float)))


def select_seed(validation: dict[int, float]) -> int:
    """The training seed :data:`SELECTION_RULE` picks from ``{seed: validation RMSE}``."""
    ranked = sorted(validation, key=lambda s: (validation[s], s))
    return ranked[(len(ranked) - 1) // 2]


def delay_scores(runs: Sequence[Path], reference: str, scenario: str, episodes: int) -> dict[str, Any]:
    """Per run (and the reference) the delay cells' mean RMSE on validation episodes and the delay score."""
    from ..delay_cells import cell_rmse, delay_cells, delay_score
    from ..scenarios import make_scenario
    from .registry import make_policy

    cells = delay_cells(make_scenario(scenario))
    seeds = range(VALIDATION_SEED, VALIDATION_SEED + episodes)
    ref = cell_rmse(make_policy(reference), cells, seeds)
    out: dict[str, Any] = {"reference_rmse_mean_deg": ref, "runs": {}}
    for r in runs:
        rmse = cell_rmse(make_policy(str(r)), cells, seeds)
        out["runs"][str(r)] = {"rmse_mean_deg": rmse, "score": delay_score(rmse, ref)}
    return out


def select_by_delay(scores: dict[int, dict[str, Any]]) -> int:
    """The training seed :data:`DELAY_SELECTION_RULE` picks from ``{seed: {"score", "rmse_mean_deg"}}``."""
    return min(scores, key=lambda s: (scores[s]["score"], scores[s]["rmse_mean_deg"]["nominal"], s))


def evaluate_study(
    runs: Sequence[Path],
    reference: str = "pid",
    scenarios: Sequence[str] = REPORT_SCENARIOS,
    episodes: int = 20,
    validation_episodes: int = 20,
) -> dict[str, Any]:
    """The study of the trained ``runs`` (one run directory per training seed) against ``reference``."""
    runs = [Path(r) for r in runs]
    metas = {r: _meta(r) for r in runs}
    seeds = {r: int(metas[r]["seed"]) for r in runs}
    names = {r: f"seed_{seeds[r]}" for r in runs}
    train_scenario = next(iter(metas.values()))["env_kwargs"]["scenario"]
    out: dict[str, Any] = {
        "reference": reference,
        "training_scenario": train_scenario,
        "evaluation_seeds": list(range(episodes)),
        "selection_rule": SELECTION_RULE,
        "runs": {},
        "aggregate": {},
    }
    per_run = {
        names[r]: {
            "seed": seeds[r],
            "dir": str(r),
            "wall_time_s": metas[r]["wall_time_s"],
            "steps": metas[r]["num_timesteps"],
            "scenarios": {},
        }
        for r in runs
    }
    policies = {names[r]: str(r) for r in runs}
    val = evaluate(
        {**policies, reference: reference},
        scenario=train_scenario,
        seeds=range(VALIDATION_SEED, VALIDATION_SEED + validation_episodes),
        keep_trajectories=False,
    )
    validation = {seeds[r]: S.mean(val.column("rmse_mean_deg", names[r])) for r in runs}
    for r in runs:
        per_run[names[r]]["validation_rmse_deg"] = validation[seeds[r]]
    out["reference_validation_rmse_deg"] = S.mean(val.column("rmse_mean_deg", reference))
    for scenario in scenarios:
        res = evaluate(
            {**policies, reference: reference}, scenario=scenario, seeds=range(episodes), keep_trajectories=False
        )
        ref = res.column("rmse_mean_deg", reference)
        scores = np.stack([res.column("rmse_mean_deg", names[r]) for r in runs])
        for r, row in zip(runs, scores):
            d = S.paired_difference(row, ref)
            per_run[names[r]]["scenarios"][scenario] = {
                "rmse_mean_deg": S.mean(row),
                f"minus_{reference}": d,
                "beats_reference": bool(d["ci"][1] < 0),
                "crashes": int(res.column("terminated", names[r]).sum()),
            }
        iqm, lo, hi = iqm_interval(scores)
        out["aggregate"][scenario] = {
            "iqm_rmse_deg": iqm,
            "iqm_ci": [lo, hi],
            "probability_of_improvement": probability_of_improvement(scores, ref[None]),
            f"{reference}_rmse_deg": S.mean(ref),
            f"{reference}_crashes": int(res.column("terminated", reference).sum()),
            "seeds_beating_reference": sum(v["scenarios"][scenario]["beats_reference"] for v in per_run.values()),
            "seeds_without_crash": sum(v["scenarios"][scenario]["crashes"] == 0 for v in per_run.values()),
            "n_seeds": len(runs),
        }
    out["runs"] = per_run
    out["selected_seed"] = select_seed(validation)
    if all("selection" in m for m in metas.values()):  # margin-aware recipes: shipped by their delay score
        delay = delay_scores(runs, reference, train_scenario, validation_episodes)
        by_seed = {seeds[r]: delay["runs"][str(r)] for r in runs}
        for r in runs:
            per_run[names[r]]["validation_delay"] = by_seed[seeds[r]]
        out["reference_validation_delay_rmse_deg"] = delay["reference_rmse_mean_deg"]
        out["selection_rule"] = DELAY_SELECTION_RULE
        out["selected_seed"] = select_by_delay(by_seed)
    walls = [v["wall_time_s"] for v in per_run.values()]
    steps = [v["steps"] for v in per_run.values()]
    out["aggregate"]["wall_time_s"] = {"median": float(np.median(walls)), "min": min(walls), "max": max(walls)}
    out["aggregate"]["steps"] = {"median": float(np.median(steps)), "min": min(steps), "max": max(steps)}
    return out


# ---- learning curves ------------------------------------------------------------------------------------------
def learning_curves(runs: Sequence[Path], points: int = 50) -> dict[str, np.ndarray]:
    """The runs' ``learning_curve.csv`` on common grids of wall time [s] and steps (linear interpolation inside each
    run's range, NaN outside): ``{"wall_s": grid, "wall_rmse": (runs, points), "steps": grid, "steps_rmse": ...}``."""
    curves = []
    for r in runs:
        path = Path(r) / "learning_curve.csv"
        data = np.atleast_1d(np.genfromtxt(path, delimiter=",", names=True)) if path.exists() else None
        if data is not None and data.size:
            curves.append(data)
    out: dict[str, np.ndarray] = {}
    for x in ("wall_s", "timesteps"):
        if not curves:
            out[x], out[f"{x}_rmse"] = np.zeros(0), np.zeros((0, 0))
            continue
        top = max(float(c[x][-1]) for c in curves)
        grid = np.linspace(0.0, top, points)
        rows = [np.interp(grid, c[x], c["rmse_mean_deg"], left=np.nan, right=np.nan) for c in curves]
        out[x], out[f"{x}_rmse"] = grid, np.stack(rows)
    return out


def _bands(values: np.ndarray) -> dict[str, np.ndarray]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns past the shorter runs' ends
        return {
            "median": np.nanmedian(values, axis=0),
            "q25": np.nanpercentile(values, 25, axis=0),
            "q75": np.nanpercentile(values, 75, axis=0),
            "min": np.nanmin(values, axis=0),
            "max": np.nanmax(values, axis=0),
        }


def curves_csv(curves: dict[str, np.ndarray]) -> str:
    """Long-format CSV of :func:`learning_curves`' bands: ``axis,x,median,q25,q75,min,max,n``."""
    lines = ["axis,x,median_rmse_deg,q25,q75,min,max,n_seeds"]
    for x in ("wall_s", "timesteps"):
        if curves[x].size == 0:
            continue
        b = _bands(curves[f"{x}_rmse"])
        n = np.isfinite(curves[f"{x}_rmse"]).sum(axis=0)
        for k, g in enumerate(curves[x]):
            vals = ",".join(f"{b[key][k]:.5g}" for key in ("median", "q25", "q75", "min", "max"))
            lines.append(f"{x},{g:.6g},{vals},{int(n[k])}")
    return "\n".join(lines) + "\n"


def curves_figure(curves: dict[str, np.ndarray], reference: dict[str, float], title: str) -> bytes:
    """PNG: validation RMSE against training wall clock (left) and steps (right), median line, interquartile band,
    range band; the reference policies' RMSE on the same validation seeds as horizontal lines."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), dpi=110, sharey=True)
    for ax, x, label in ((axes[0], "wall_s", "training wall clock [s]"), (axes[1], "timesteps", "env steps")):
        if curves[x].size:
            b = _bands(curves[f"{x}_rmse"])
            g = curves[x]
            ax.fill_between(g, b["min"], b["max"], alpha=0.15, color="C0", lw=0, label="range over seeds")
            ax.fill_between(g, b["q25"], b["q75"], alpha=0.35, color="C0", lw=0, label="interquartile")
            ax.plot(g, b["median"], color="C0", lw=1.8, label="median")
        for (name, value), style in zip(reference.items(), ("--", ":", "-.")):
            ax.axhline(value, color="k", ls=style, lw=1, label=name)
        ax.set_xlabel(label)
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("validation RMSE [deg]")
    axes[1].legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()


# ---- report -------------------------------------------------------------------------------------------------
def _f(x: float) -> str:
    return f"{x:.3f}"


def markdown(study: dict[str, Any]) -> str:
    ref = study["reference"]
    lines = [f"# Training-seed study ({len(study['runs'])} seeds, trained on `{study['training_scenario']}`)", ""]
    lines += [
        f"Evaluation seeds 0..{len(study['evaluation_seeds']) - 1}, paired with `{ref}`; RMSE over all axes [deg].",
        "",
        "## Over training seeds",
        "",
        f"| scenario | IQM RMSE [95 % CI] | `{ref}` | P(seed better than `{ref}`) | seeds beating `{ref}` | "
        "seeds without a crash |",
        "|---|---|---|---|---|---|",
    ]
    for scenario, a in study["aggregate"].items():
        if "iqm_rmse_deg" not in a:
            continue
        lines.append(
            f"| {scenario} | {_f(a['iqm_rmse_deg'])} [{_f(a['iqm_ci'][0])}, {_f(a['iqm_ci'][1])}] | "
            f"{_f(a[f'{ref}_rmse_deg'])} | {a['probability_of_improvement']:.2f} | "
            f"{a['seeds_beating_reference']}/{a['n_seeds']} | {a['seeds_without_crash']}/{a['n_seeds']} |"
        )
    w, s = study["aggregate"]["wall_time_s"], study["aggregate"]["steps"]
    lines += [
        "",
        f"Training wall time per seed: median {w['median']:.0f} s ({w['min']:.0f}–{w['max']:.0f}); "
        f"steps: median {s['median']:,.0f}.",
        "",
        "## Per training seed",
        "",
    ]
    scen = [k for k, v in study["aggregate"].items() if "iqm_rmse_deg" in v]
    head = " | ".join(f"{k}: RMSE, − {ref} [95 % CI], crashes" for k in scen)
    delay = all("validation_delay" in v for v in study["runs"].values())
    dhead = " validation delay score |" if delay else ""
    lines += [f"| seed | validation RMSE |{dhead} {head} | wall [s] | steps |",
              "|---" * (4 + len(scen) + delay) + "|"]  # fmt: skip
    for v in study["runs"].values():
        cells = []
        for k in scen:
            e = v["scenarios"][k]
            d = e[f"minus_{ref}"]
            cells.append(
                f"{_f(e['rmse_mean_deg'])}, {d['mean_diff']:+.3f} [{d['ci'][0]:+.3f}, {d['ci'][1]:+.3f}], "
                f"{e['crashes']}"
            )
        mark = " (selected)" if v["seed"] == study["selected_seed"] else ""
        lines.append(
            f"| {v['seed']}{mark} | {_f(v['validation_rmse_deg'])} | "
            + (f"{v['validation_delay']['score']:.3f} | " if delay else "")
            + f"{' | '.join(cells)} | "
            f"{v['wall_time_s']:.0f} | {v['steps']:,} |"
        )
    lines += ["", f"Selected to ship: seed {study['selected_seed']} ({study['selection_rule']}).", ""]
    return "\n".join(lines)


def write_study(
    out: str | Path,
    runs: Sequence[Path],
    reference: str = "pid",
    scenarios: Sequence[str] = REPORT_SCENARIOS,
    episodes: int = 20,
) -> dict[str, Any]:
    """Evaluate the study and write ``study.json``, ``study.md``, ``learning_curves.csv`` and ``.png`` into
    ``out`` (each atomically); returns the study."""
    out = Path(out)
    study = evaluate_study(runs, reference, scenarios, episodes)
    curves = learning_curves(runs)
    refs = {f"{reference} (same validation seeds)": study["reference_validation_rmse_deg"]}
    atomic_write(out / "study.json", json.dumps(study, indent=2, default=float))
    atomic_write(out / "study.md", markdown(study))
    atomic_write(out / "learning_curves.csv", curves_csv(curves))
    title = f"{len(runs)} training seeds on {study['training_scenario']}"
    atomic_write(out / "learning_curves.png", curves_figure(curves, refs, title))
    return study


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m quad_attitude_env.evaluation.study DIR ...``: (re)write the report of each study directory from
    its trained ``seed_*`` runs (e.g. after the reference policy changed); the models are untouched."""
    import argparse

    from ..extras import require_extra

    if not {"-h", "--help"} & set(sys.argv[1:] if argv is None else argv):
        require_extra("train", "a training-seed study's report", ("rliable", "pandas"), command=True)
    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("dirs", nargs="+", help="study directories (holding seed_*/meta.json)")
    parser.add_argument("--reference", default="pid", help="reference policy (default pid)")
    parser.add_argument("--scenarios", nargs="+", default=list(REPORT_SCENARIOS))
    parser.add_argument("--episodes", type=int, default=20)
    args = parser.parse_args(argv)
    for d in args.dirs:
        runs = sorted(Path(d).glob("seed_*/meta.json"), key=lambda p: int(p.parent.name.split("_")[1]))
        if not runs:
            parser.error(f"{d}: no seed_*/meta.json")
        write_study(d, [p.parent for p in runs], args.reference, tuple(args.scenarios), args.episodes)
        print((Path(d) / "study.md").read_text())


if __name__ == "__main__":
    main()
