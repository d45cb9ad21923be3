"""The export of a study's chosen trial into the tuned-gains file: select, validate, write (see
:mod:`controllers.tuning`)."""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import optuna

from quad_attitude_env.perturbations import describe_list
from quad_attitude_env.provenance import atomic_write

from ..base import TUNED_GAINS_PATH
from ..margins import analytic_margins
from .criterion import (
    EXPORT_BACK_OFF,
    SELECTION_SEED_BASE,
    TUNING_CELLS,
    cell_role,
    controller_args,
    criterion_constraint_names,
    rollout_costs,
    run_criterion,
)
from .spaces import search_space
from .study import TuningConfig, code_commit, feasible_trials


# ---- export -----------------------------------------------------------------------------------------------
def _ratios_within(trial: optuna.trial.FrozenTrial, back_off: float) -> bool:
    """Whether a feasible simulation-criterion trial keeps every bounded cell's RMSE within ``back_off · k`` ×
    its nominal RMSE on its tuning seeds: its recorded ratio constraints (:func:`criterion_scores`,
    ``RMSE/(k · nominal) − 1``) are ≤ ``back_off − 1``."""
    values = zip(criterion_constraint_names(), trial.user_attrs.get("constraints", []))
    return all(v <= back_off - 1.0 for name, v in values if name.endswith(".rmse_ratio"))


def _redact(url: str) -> str:
    """A storage URL without its password."""
    if "://" in url and "@" in url.split("://", 1)[1]:
        scheme, rest = url.split("://", 1)
        creds, host = rest.rsplit("@", 1)
        return f"{scheme}://{creds.split(':', 1)[0]}@{host}"
    return url


def export_best(
    storage: str,
    study_name: str,
    out: Path | str = TUNED_GAINS_PATH,
    preset: str = "tuned",
    validation_episodes: int = 16,
    validation_seed_base: int = 20_000,
    candidates: int = 16,
    selection_seed_base: int = SELECTION_SEED_BASE,
    rollout: Callable | None = None,
    back_off: float = EXPORT_BACK_OFF,
    selection_episodes: int = 64,
) -> dict[str, Any]:
    """Write the chosen feasible trial of a study as entry ``<controller>_<preset>`` of the tuned-gains JSON
    ``out`` (other entries kept; an entry ``<controller>_tuned`` not made by this exporter is first kept as
    ``<controller>_nominal``; a ``<controller>_tuned`` made under the other criterion is first kept as
    ``<controller>_<its criterion>``, e.g. ``pid_margins``), with provenance: study, storage, sampler, trial
    counts, budget, seeds, margins, held-out validation (and the criterion's cells), git commit.

    Three steps: :func:`select` the trial, :func:`validate` it on held-out seeds, :func:`write` its entry.
    Chosen: under the margins criterion the best feasible trial. Under the simulation criterion the best
    feasible trials sit on the constraints of 6 tuning episodes, so the best of those that also meet the
    backed-off bound ``back_off · k`` on the tuning seeds (:data:`EXPORT_BACK_OFF`; 1: no back-off) are scored
    again by the criterion with that bound on ``selection_episodes`` selection seeds from ``selection_seed_base``
    (10000+; more than the check's ``validation_episodes``: a bounded cell's mean can rest on a few of its
    episodes), ``candidates`` at a time down the ranking until a pool holds one feasible there, and the one with
    the lowest objective among those feasible is chosen (the best tuning trial if no trial is); the held-out
    seeds (``validation_seed_base``, 20000+) check the choice against ``k`` itself. ``rollout``: as in
    :func:`run_trials` (default :func:`rollout_costs`).
    Returns the entry. ``ValueError`` if the study has no feasible trial, ``back_off`` is not in (0, 1] or
    ``selection_episodes`` < 1."""
    if not 0 < back_off <= 1:
        raise ValueError(f"back_off must be in (0, 1], got {back_off!r}")
    if selection_episodes < 1:
        raise ValueError(f"selection_episodes must be >= 1, got {selection_episodes!r}")
    study = optuna.load_study(storage=storage, study_name=study_name)
    config = TuningConfig.from_dict(json.loads(study.user_attrs["config"]))
    ok = feasible_trials(study)
    if not ok:
        raise ValueError(f"study {study_name!r} has no feasible trial (every trial violates a margin constraint)")
    sel_seeds = list(range(selection_seed_base, selection_seed_base + selection_episodes))
    best, selection = select(ok, config, candidates, back_off, sel_seeds, rollout)
    val_seeds = list(range(validation_seed_base, validation_seed_base + validation_episodes))
    validation = validate(best, config, val_seeds, rollout)
    entry = _entry(study, study_name, storage, config, ok, best, selection, validation)
    write(entry, out, config.controller, preset)
    return entry


def _builder(config: TuningConfig) -> Callable:
    """``build(trial)``: the controller of a trial's parameters on ``config``'s scenario."""
    space, env_args = search_space(config), controller_args(config.make_scenario())
    return lambda trial: space.controller(space.params_of(trial.params), **env_args)


def select(ok: list, config: TuningConfig, candidates: int, back_off: float, sel_seeds: list[int],
           rollout: Callable | None) -> tuple[Any, dict[str, Any] | None]:  # fmt: skip
    """The trial to export among the feasible ``ok`` (best first) and the record of how it was chosen (None
    under the margins criterion or with one candidate: the best feasible trial); see :func:`export_best`."""
    if config.criterion != "simulation" or candidates <= 1:
        return ok[0], None
    build = _builder(config)
    bound = back_off * config.k
    ranked = [t for t in ok if _ratios_within(t, back_off)] or ok
    sel_config = dataclasses.replace(config, k=bound)
    scored: list[tuple[Any, float, bool]] = []  # (trial, selection objective, feasible there), in ranked order
    for start in range(0, len(ranked), candidates):  # pool after pool until one holds a feasible candidate
        pool = ranked[start : start + candidates]
        s_obj, s_cons, _ = run_criterion([build(t) for t in pool], sel_config, sel_seeds, rollout)
        scored += [(t, float(s_obj[i]), max(s_cons[i]) <= 0) for i, t in enumerate(pool)]
        if any(f for _, _, f in scored):
            break
    feasible = [x for x in scored if x[2]]
    best = min(feasible, key=lambda x: x[1])[0] if feasible else scored[0][0]
    return best, {
        "rule": "lowest criterion objective on the selection seeds among the candidates feasible there "
        "with the ratio bound back_off x k; the candidates: the best tuning trials within that bound on the "
        "tuning seeds, scored in pools of `pool_size` down the ranking until a pool holds a feasible one (the "
        "best tuning trial if none does)",
        "back_off": back_off,
        "ratio_bound": bound,
        "pool_size": candidates,
        "seeds": sel_seeds,
        "candidates": [
            {"trial": t.number, "tuning_objective": t.value, "selection_objective": obj, "selection_feasible": f}
            for t, obj, f in scored
        ],
        "chosen_trial": best.number,
    }


def validate(best: Any, config: TuningConfig, val_seeds: list[int], rollout: Callable | None) -> dict[str, Any]:
    """The chosen trial on the held-out ``val_seeds``: its controller (``ctrl``), the rollout costs (``val``),
    the criterion's validation record under the simulation criterion (``criterion``, else empty) and its
    zero-error margins (``margins``)."""
    ctrl = _builder(config)(best)
    scenario = config.make_scenario()
    val = (rollout or rollout_costs)([ctrl], scenario, val_seeds, config.crash_penalty)
    criterion: dict[str, Any] = {}
    if config.criterion == "simulation":
        v_obj, v_cons, v_cells = run_criterion([ctrl], config, val_seeds, rollout)
        names = [c.name for c in TUNING_CELLS]
        criterion = {
            "cells": describe_list(TUNING_CELLS),
            "roles": {c.name: cell_role(c) for c in TUNING_CELLS},
            "k": config.k,
            "objective": "geometric mean of the nominal and steps cells' mean RMSE [deg]",
            "best_tuning_cell_rmse_deg": best.user_attrs.get("cell_rmse_deg"),
            "validation_objective": float(v_obj[0]),
            "validation_feasible": bool(max(v_cons[0]) <= 0),
            "validation_cell_rmse_deg": dict(zip(names, v_cells["rmse"][0].round(5).tolist())),
            "validation_cell_crashes": dict(zip(names, v_cells["crashes"][0].astype(int).tolist())),
        }
    return {"ctrl": ctrl, "seeds": val_seeds, "val": val, "criterion": criterion,
            "margins": analytic_margins(ctrl, scenario)}  # fmt: skip


def _entry(study, study_name: str, storage: str, config: TuningConfig, ok: list, best: Any,
           selection: dict[str, Any] | None, validation: dict[str, Any]) -> dict[str, Any]:  # fmt: skip
    """The tuned-gains entry of the chosen trial, with its provenance."""
    space = search_space(config)
    complete = [t for t in study.get_trials(deepcopy=False) if t.state == optuna.trial.TrialState.COMPLETE]
    val, criterion = validation["val"], validation["criterion"]
    return {
        "class": space.controller.__name__,
        "params": space.params_of(best.params).to_dict(),
        "start_params": space.start.replace(**space.fixed).to_dict(),
        "search_space": space.describe(),
        "method": f"Optuna {optuna.__version__} {config.sampler} over log-gains, "
        + ("simulation criterion (no crash in any tuning cell, RMSE <= k x nominal in plant cells)"
           if config.criterion == "simulation" else "margin constraints")
        + " (controllers/tuning/)",
        "study": {"name": study_name, "storage": _redact(storage), "git_commit": study.user_attrs.get("git_commit")},
        "config": config.to_dict(),
        "trials": {
            "total": len(study.get_trials(deepcopy=False)),
            "complete": len(complete),
            "feasible": len(ok),
            "best_number": best.number,
            "workers": sorted({t.user_attrs.get("worker", "?") for t in complete}),
        },
        "budget": {"episodes_per_trial": config.episodes, "episodes_total": len(complete) * config.episodes},
        "tuning_seeds": config.seeds,
        "validation_seeds": validation["seeds"],
        "objective": {
            "best_tuning": best.value,
            "best_tuning_rmse_deg": best.user_attrs.get("rmse_deg"),
            "best_validation": float(val["cost"].mean()),
            "best_validation_rmse_deg": val["rmse_deg"][0].mean(axis=0).round(5).tolist(),
            "best_validation_crashes": int(val["terminated"].sum()),
        },
        **({"criterion": criterion} if criterion else {}),
        **({"selection": selection} if selection else {}),
        "margins": validation["margins"],
        "git_commit": best.user_attrs.get("git_commit"),
        "exported_with_commit": code_commit(),
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def write(entry: dict[str, Any], out: Path | str, controller: str, preset: str) -> None:
    """Write ``entry`` as ``<controller>_<preset>`` of the tuned-gains JSON ``out`` (atomically), keeping the
    entries it replaces under their names (see :func:`export_best`)."""
    out = Path(out)
    data = json.loads(out.read_text()) if out.exists() else {}
    entries = data.setdefault("controllers", {})
    airframe = entry.get("config", {}).get("airframe", "paper")
    if airframe != "paper":  # another vehicle's gains: their own entries, the paper vehicle's untouched
        from quad_attitude_env.airframes import load_airframe

        entries = data.setdefault("airframes", {}).setdefault(load_airframe(airframe).name, {})
    key, nominal = f"{controller}_{preset}", f"{controller}_nominal"
    if preset == "tuned" and key in entries and "study" not in entries[key] and nominal not in entries:
        entries[nominal] = entries[key]
    old = entries.get(key, {})
    old_criterion = TuningConfig.from_dict(old["config"]).criterion if "study" in old and "config" in old else None
    if preset == "tuned" and old_criterion not in (None, entry["config"]["criterion"]):
        entries.setdefault(f"{controller}_{old_criterion}", old)  # kept under its criterion's name
    entries[key] = entry
    data["description"] = (
        "Controller gains with provenance. <controller>_tuned: the shipped robust gains; <controller>_simulation "
        "and <controller>_margins: the gains of each tuning criterion (controllers/tuning/) where exported under "
        "that name; <controller>_nominal: the earlier nominal-only gains. Load with PIDParams.tuned() / "
        "PPNPIParams.tuned() (.simulation(), .nominal()). airframes.<name>: the same entries for another airframe "
        "(quad_attitude_env.airframes), which from_env takes on an env of that airframe."
    )
    atomic_write(out, json.dumps(data, indent=2) + "\n")
