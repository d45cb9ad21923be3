"""Shipping a trained agent: copy a finished run into ``agents/pretrained/`` with its evaluation on identical
seeds against the classical baselines (paired bootstrap intervals) and its learning-curve figure.

It lives in the evaluation because it evaluates (agents never import the evaluation); ``scripts/train_ppo.py``
and ``scripts/train_residual.py`` call :func:`ship` after training when ``--ship`` is given.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from ..provenance import atomic_write
from ..scenarios import REPORT_SCENARIOS
from . import statistics as S
from .registry import make_policy, pretrained_dir
from .run import evaluate


def _write_json(path: Path, data: dict[str, Any]) -> None:
    atomic_write(path, json.dumps(data, indent=2, default=str))


def ship(
    run_dir: str | Path,
    name: str,
    episodes: int = 20,
    dest: Path | None = None,
    baselines: tuple[str, ...] | None = None,
    scenarios: tuple[str, ...] = (),
    study: dict[str, Any] | None = None,
) -> Path:
    """Copy a finished run into ``dest`` as ``<name>.zip``, ``<name>_vecnormalize.pkl``, ``<name>.json`` (its
    meta plus an evaluation on seeds ``0..episodes-1`` of its training scenario — and of ``scenarios`` — against
    the ``baselines`` that are available, with paired bootstrap intervals of the mean 3-axis RMSE) and
    ``<name>_learning_curve.png`` (the last two only for a run with learning-curve evaluations; an earlier
    agent's of the same name are removed). ``dest`` defaults to ``agents/pretrained/``. With the ``study`` the run was
    picked from (:func:`quad_attitude_env.evaluation.study.evaluate_study`), the JSON also records it
    (:func:`study_record`)."""
    run_dir = Path(run_dir)
    dest = pretrained_dir() if dest is None else Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    meta = json.loads((run_dir / "meta.json").read_text())
    shutil.copyfile(run_dir / "model.zip", dest / f"{name}.zip")
    if (run_dir / "vecnormalize.pkl").exists():
        shutil.copyfile(run_dir / "vecnormalize.pkl", dest / f"{name}_vecnormalize.pkl")
    curve = run_dir / "learning_curve.csv"
    has_curve = curve.exists() and len(curve.read_text().splitlines()) > 1  # a header only: --eval-freq 0
    for suffix in ("_learning_curve.csv", "_learning_curve.png"):  # an earlier agent's curve is not this one's
        (dest / f"{name}{suffix}").unlink(missing_ok=True)
    if has_curve:
        shutil.copyfile(curve, dest / f"{name}_learning_curve.csv")
    meta["eval"] = {}
    if study is not None:
        meta["study"] = study_record(study)
    _write_json(dest / f"{name}.json", meta)  # load_agent reads the wrappers from it
    meta["eval"] = _evaluations(meta, dest / f"{name}.zip", name, scenarios, episodes, baselines)
    _write_json(dest / f"{name}.json", meta)
    if has_curve:
        first = next(iter(meta["eval"].values()))  # the training scenario's
        plot_learning_curve(curve, dest / f"{name}_learning_curve.png", first, name)
    return dest / f"{name}.zip"


def study_record(study: dict[str, Any]) -> dict[str, Any]:
    """What a shipped agent keeps of its training-seed study: the seeds, the rule that picked it, the picked seed
    and per seed its validation scores and its evaluation on each scenario (mean RMSE, paired difference to the
    reference, crashes)."""
    per_seed = {}
    for run in study["runs"].values():
        entry = {"validation_rmse_deg": run["validation_rmse_deg"], "wall_time_s": run["wall_time_s"],
                 "steps": run["steps"], "scenarios": run["scenarios"]}  # fmt: skip
        if "validation_delay" in run:
            entry["validation_delay"] = run["validation_delay"]
        per_seed[str(run["seed"])] = entry
    return {"training_seeds": [run["seed"] for run in study["runs"].values()], "reference": study["reference"],
            "selection_rule": study["selection_rule"], "selected_seed": study["selected_seed"],
            "evaluation_seeds": study["evaluation_seeds"], "per_seed": per_seed,
            "aggregate": study["aggregate"]}  # fmt: skip


def reevaluate(
    name: str, scenarios: tuple[str, ...] = REPORT_SCENARIOS, episodes: int = 20, dest: Path | None = None
) -> dict:
    """Replace the ``eval`` entries of the shipped agent ``name`` (``dest/<name>.json``) by a fresh
    :func:`compare` on its training scenario and ``scenarios`` against today's baselines (run after the kernel or
    the baselines' gains change; the model itself is untouched). Returns the new ``eval``."""
    dest = pretrained_dir() if dest is None else Path(dest)
    path = dest / f"{name}.json"
    meta = json.loads(path.read_text())
    meta["eval"] = _evaluations(meta, dest / f"{name}.zip", name, scenarios, episodes)
    _write_json(path, meta)
    return meta["eval"]


def _evaluations(
    meta: dict,
    agent_path: Path,
    name: str,
    scenarios: tuple[str, ...],
    episodes: int,
    baselines: tuple[str, ...] | None = None,
) -> dict:
    """``{scenario: compare(...)}`` on the run's training scenario (first) and ``scenarios``, with the run's env
    overrides; default baselines: pid, ppn_pi_tuned, ppn_pi (and ppo for a residual agent)."""
    if baselines is None:
        baselines = ("pid", "ppn_pi_tuned", "ppn_pi") + (("ppo",) if meta["kind"] == "residual" else ())
    env_kwargs = {k: v for k, v in meta["env_kwargs"].items() if k != "reward"}
    train_scenario = env_kwargs.pop("scenario", "default")
    return {
        scenario: compare(agent_path, name, scenario, episodes, baselines, **env_kwargs)
        for scenario in dict.fromkeys((train_scenario, *scenarios))
    }


FINAL_EPISODES = 8
"""Episodes (seeds 0..7) of the evaluation printed at the end of a training run."""


def final_evaluation(run_dir: str | Path, episodes: int = FINAL_EPISODES, baseline: str = "pid") -> str:
    """The line a training script prints at the end of a run: the trained agent of ``run_dir`` (its
    ``meta.json`` gives the training scenario and env overrides) and ``baseline`` on seeds ``0..episodes-1``
    (:func:`compare`): mean 3-axis RMSE [deg] with its 95 % bootstrap interval, crashes, and the paired
    difference agent − baseline."""
    run_dir = Path(run_dir)
    meta = json.loads((run_dir / "meta.json").read_text())
    env_kwargs = {k: v for k, v in meta.get("env_kwargs", {}).items() if k != "reward"}
    scenario = env_kwargs.pop("scenario", "default")
    result = compare(run_dir, "trained", scenario, episodes, (baseline,), **env_kwargs)

    def one(name: str) -> str:
        p = result["policies"][name]
        lo, hi = p["ci"]
        return f"{name} {p['rmse_mean_deg']:.3f}° [{lo:.3f}, {hi:.3f}], {p['terminations']}/{episodes} crashed"

    parts = [one(n) for n in result["policies"]]
    for pair, d in result["paired"].items():
        parts.append(f"{pair.replace(' - ', ' − ')} {d['mean_diff']:+.3f}° [{d['ci'][0]:+.3f}, {d['ci'][1]:+.3f}]")
    return f"final evaluation on {scenario} (seeds 0..{episodes - 1}, mean 3-axis RMSE): " + "; ".join(parts)


def compare(
    agent_path: str | Path,
    name: str,
    scenario: str,
    episodes: int = 20,
    baselines: tuple[str, ...] = ("pid", "ppn_pi_tuned", "ppn_pi", "ppo"),
    **env_kwargs: Any,
) -> dict:
    """Evaluate ``agent_path`` and the available ``baselines`` on seeds ``0..episodes-1`` of ``scenario``
    (:func:`~.run.evaluate`); mean 3-axis RMSE per policy and paired differences agent − baseline."""
    from ..env import QuadAttitudeEnv

    env = QuadAttitudeEnv(scenario, **env_kwargs)  # the baselines' gains and torque scale: the run's airframe
    policies: dict[str, Any] = {name: make_policy(str(agent_path), env)}
    skipped = {}
    for b in baselines:
        if b == name:
            continue
        try:
            policies[b] = make_policy(b, env)
        except ValueError as exc:
            skipped[b] = str(exc)
    res = evaluate(policies, scenario=scenario, seeds=range(episodes), keep_trajectories=False, **env_kwargs)
    axes = ("roll", "pitch", "yaw")
    rmse = {n: np.mean([res.column(f"rmse_{a}_deg", n) for a in axes], axis=0) for n in res.policies}
    out: dict[str, Any] = {
        "scenario": scenario,
        "seeds": list(range(episodes)),
        "env_overrides": env_kwargs,
        "metric": "rmse_mean_deg = mean over roll/pitch/yaw of the per-episode RMSE [deg]",
        "skipped": skipped,
        "policies": {},
        "paired": {},
    }
    for n in res.policies:
        m, lo, hi = S.bootstrap_ci(rmse[n], S.mean, n_boot=10_000, seed=0)
        out["policies"][n] = {
            "rmse_mean_deg": m,
            "ci": [lo, hi],
            **{f"rmse_{a}_deg": float(res.column(f"rmse_{a}_deg", n).mean()) for a in axes},
            "terminations": int(res.column("terminated", n).sum()),
            "envelope_violation_angle": float(np.nanmean(res.column("envelope_violation_angle", n))),
            "envelope_violation_rate": float(np.nanmean(res.column("envelope_violation_rate", n))),
            "effort": float(res.column("effort", n).mean()),
            "per_episode_rmse_mean_deg": [round(float(x), 5) for x in rmse[n]],
        }
    for b in res.policies[1:]:
        d = rmse[name] - rmse[b]
        m, lo, hi = S.bootstrap_ci(d, S.mean, n_boot=10_000, seed=0)
        out["paired"][f"{name} - {b}"] = {
            "mean_diff": m,
            "ci": [lo, hi],
            "relative": m / float(rmse[b].mean()),
            "fraction_a_better": float(np.mean(d < 0)),
        }
    return out


def plot_learning_curve(csv_path: Path, png_path: Path, summary: dict | None = None, name: str = "agent") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = np.atleast_1d(np.genfromtxt(csv_path, delimiter=",", names=True))
    rmse = data["rmse_mean_deg"] if "rmse_mean_deg" in data.dtype.names else data["rmse_deg"]  # older runs
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=100)
    ax.plot(data["timesteps"], rmse, "o-", label=f"{name} (deterministic, seeds 10000+)")
    for b, style in (("pid", "--"), ("ppn_pi_tuned", ":"), ("ppo", "-.")):
        if summary and b in summary.get("policies", {}) and b != name:
            ax.axhline(
                summary["policies"][b]["rmse_mean_deg"], ls=style, color="k", lw=1, label=f"{b} (20 eval episodes)"
            )
    ax.set_yscale("log")
    ax.set_xlabel("training steps")
    ax.set_ylabel("RMSE over all axes [deg]")
    if np.all(np.diff(data["wall_s"]) > 0) and np.all(np.diff(data["timesteps"]) > 0):
        top = ax.secondary_xaxis(
            "top",
            functions=(
                lambda x: np.interp(x, data["timesteps"], data["wall_s"]),
                lambda w: np.interp(w, data["wall_s"], data["timesteps"]),
            ),
        )
        top.set_xlabel("training wall time [s]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(png_path)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """``python -m quad_attitude_env.evaluation.shipping NAME ... [--scenarios S ...]``: :func:`reevaluate`."""
    import argparse

    parser = argparse.ArgumentParser(description="Re-evaluate shipped agents against today's baselines.")
    parser.add_argument("names", nargs="+", help="shipped agents (agents/pretrained/<name>.json)")
    parser.add_argument("--scenarios", nargs="+", default=list(REPORT_SCENARIOS), help="besides the training one")
    parser.add_argument("--episodes", type=int, default=20, help="seeds 0..episodes-1")
    args = parser.parse_args(argv)
    for name in args.names:
        if not (pretrained_dir() / f"{name}.json").exists():
            parser.error(f"no shipped agent {name!r} in {pretrained_dir()}")
    for name in args.names:
        ev = reevaluate(name, tuple(args.scenarios), args.episodes)
        for scenario, e in ev.items():
            pol = e["policies"]
            line = ", ".join(f"{n} {v['rmse_mean_deg']:.3f}° ({v['terminations']} crashed)" for n, v in pol.items())
            print(f"{name} on {scenario}: {line}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
