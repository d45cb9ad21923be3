"""The tuning criterion: margin constraints, the simulation criterion's cells and scores, and the rollouts
that score candidates (see :mod:`controllers.tuning`)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from quad_attitude_env.metrics import episode_metrics
from quad_attitude_env.perturbations import AXES_BY_NAME, Perturbation, stress_cells
from quad_attitude_env.rollout import METRICS, rollout_batch
from quad_attitude_env.scenarios import Scenario
from quad_attitude_env.task import AttitudeTask

from ..margins import AXES

INFEASIBLE_COST = 1000.0
"""Objective floor of an infeasible trial (a margin violation, or under the simulation criterion a crash or an
RMSE ratio above k in any cell; a crash under the margin criterion costs at most 2·crash_penalty)."""
SAMPLERS = ("cmaes", "tpe")
CRITERIA = ("simulation", "margins")
"""What a trial measures: the simulation criterion (:data:`TUNING_CELLS`) or linear margins
(:class:`MarginConstraints`)."""


# ---- constraints ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MarginConstraints:
    """Lower bounds on every axis's margins (``analytic_margins``; the delay margin is on top of the nominal
    latency already in the loop)."""

    phase_margin_deg: float = 45.0
    gain_margin_db: float = 6.0
    delay_margin_s: float = 0.015


def margin_violations(margins: dict[str, dict[str, Any]], bounds: MarginConstraints) -> list[float]:
    """Normalized constraint values, Optuna's convention (≤ 0 feasible): per axis and bound,
    ``(bound − margin)/bound`` clipped to [−1, 1]. An unstable closed loop counts ``1 + min(r − 1, 1)`` on each,
    r its spectral radius (``margins[axis]["spectral_radius"]``, 1 if absent): above every stable value, equal
    to the value of a zero margin at the stability boundary, and decreasing toward it, so a sampler that starts
    among unstable loops is led to stable ones instead of seeing a flat penalty."""
    out = []
    for axis in AXES:
        m = margins[axis]
        for key in ("phase_margin_deg", "gain_margin_db", "delay_margin_s"):
            bound = getattr(bounds, key)
            if m["closed_loop_stable"]:
                out.append(float(np.clip((bound - m[key]) / bound, -1.0, 1.0)))  # an infinite margin gives -1
            else:
                out.append(1.0 + float(np.clip(m.get("spectral_radius", 1.0) - 1.0, 0.0, 1.0)))
    return out


CONSTRAINT_NAMES = tuple(
    f"{axis}.{key}" for axis in AXES for key in ("phase_margin_deg", "gain_margin_db", "delay_margin_s")
)
"""Names of the values of :func:`margin_violations`, in order."""


# ---- the simulation criterion -----------------------------------------------------------------------------
TUNING_SEED_BASE = 30_000
"""First tuning seed of the simulation criterion: tuning uses 30000+, disjoint from the evaluation (0..19), the
validation (10000+) and the held-out check (20000+)."""
SELECTION_SEED_BASE = 10_000
"""First selection seed: the export re-scores the best tuning trials on seeds 10000+ (the validation range) and
checks its choice on the held-out 20000+."""
TUNING_STRESS_SEED = 30_000
"""Seed of the tuner's own stress cells (a different draw from the published stress list)."""
EXPORT_BACK_OFF = 0.9
"""The export's back-off on the ratio bound: a candidate is chosen only if its RMSE ratios stay within
``EXPORT_BACK_OFF · k`` on the tuning and the selection seeds: a search's optimum sits on the bound of its 6
tuning episodes, and the margin is what lets it meet ``k`` itself on seeds it was not chosen on (the held-out
check)."""

# ---- the workers' liveness (defined here, beside the other numbers a command line shows, as this module needs no
# Optuna; :mod:`.workers` uses them) -------------------------------------------------------------------------------
HEARTBEAT_INTERVAL_S = 10
"""Seconds between two heartbeats of a trial in flight (Optuna takes whole seconds)."""
GRACE_PERIOD_S = 60
"""Seconds without a heartbeat after which a RUNNING trial's worker counts as dead."""


def _cell(name: str, **levels: Any) -> Perturbation:
    return Perturbation(name, tuple(levels.items()))


TUNING_CELLS: tuple[Perturbation, ...] = (
    _cell("nominal"),
    _cell("actuation_latency=10", actuation_latency=10),
    _cell("actuation_latency=20", actuation_latency=20),
    _cell("inertia_mismatch=0.7", inertia_mismatch=0.7),
    _cell("inertia_mismatch=1.3", inertia_mismatch=1.3),
    _cell("rotor_loss=0.8", rotor_loss=0.8),
    _cell("gust=4", gust=4),
    _cell("reference_kind=steps", reference_kind="steps"),
    *stress_cells(4, seed=TUNING_STRESS_SEED, spread=0.5, prefix="tune-stress"),
)
"""The cells of the simulation criterion, every one on the tuning scenario (``default``): nominal; actuation
latency +10/+20 ms; inertia ×0.7/×1.3; one rotor at 80 %; gusts ×4; steps; and 4 combinations of every axis
drawn like the stress suite but within the inner half of each range (:func:`stress_cells` with
``spread=0.5``, seed :data:`TUNING_STRESS_SEED`; not the published stress list)."""


def cell_role(cell: Perturbation) -> str:
    """``"nominal"`` (no move), ``"bounded"`` (only plant moves: no crash and RMSE ≤ k × nominal),
    ``"objective"`` (only reference moves: no crash, and counted in the objective) or ``"survive"`` (anything
    else, e.g. gusts or a combination: no crash)."""
    moved = [AXES_BY_NAME[a] for a, lv in cell.levels if lv != AXES_BY_NAME[a].nominal]
    if not moved:
        return "nominal"
    if all(a.moves_plant for a in moved):
        return "bounded"
    if all(a.name.startswith("reference_") for a in moved):
        return "objective"
    return "survive"


def criterion_scores(
    results: dict[str, dict[str, np.ndarray]], k: float
) -> tuple[np.ndarray, list[list[float]], dict[str, np.ndarray]]:
    """Score controllers under the simulation criterion from per-cell rollouts (``results[cell name]`` as
    returned by :func:`rollout_costs`, one row per controller, cells of :data:`TUNING_CELLS`).

    Per controller: the objective [deg] (the geometric mean over the nominal and reference-only cells of the
    cell's mean RMSE, so that a relative improvement counts the same in each: the steps' RMSE is 10-20× the
    nominal one and would outweigh it in an arithmetic mean), its constraint values (Optuna's convention,
    ≤ 0 feasible: per cell the mean over episodes of ``terminated · (2 − survived fraction)``, then per
    bounded cell ``RMSE/(k · nominal RMSE) − 1``), and the per-cell mean RMSE [deg] and crash counts.
    Returns (objective, constraints, {"rmse", "crashes"} with one column per cell)."""
    roles = {c.name: cell_role(c) for c in TUNING_CELLS if c.name in results}
    names = list(roles)
    rmse = np.stack([results[n]["rmse_deg"].mean(axis=(1, 2)) for n in names], axis=1)
    crashes = np.stack([results[n]["terminated"].sum(axis=1) for n in names], axis=1)
    crash_term = np.stack(
        [
            np.mean(results[n]["terminated"] * (2.0 - results[n].get("survived", 1.0 - results[n]["terminated"])),
                    axis=1)
            for n in names
        ],
        axis=1,
    )  # fmt: skip
    nominal = rmse[:, names.index("nominal")]
    scored = [i for i, n in enumerate(names) if roles[n] in ("nominal", "objective")]
    objective = np.exp(np.log(np.maximum(rmse[:, scored], 1e-9)).mean(axis=1))
    bounded = [i for i, n in enumerate(names) if roles[n] == "bounded"]
    constraints = []
    for row in range(rmse.shape[0]):
        ratio = rmse[row, bounded] / (k * max(nominal[row], 1e-9)) - 1.0
        constraints.append([float(v) for v in (*crash_term[row], *ratio)])
    return objective, constraints, {"rmse": rmse, "crashes": crashes}


def criterion_constraint_names() -> list[str]:
    """Names of the values of :func:`criterion_scores`' constraints, in order."""
    names = [f"{c.name}.crash" for c in TUNING_CELLS]
    return names + [f"{c.name}.rmse_ratio" for c in TUNING_CELLS if cell_role(c) == "bounded"]


def run_criterion(
    controllers: Sequence, config: TuningConfig, seeds: Sequence[int], rollout: Callable | None = None  # noqa: F821
) -> tuple[np.ndarray, list[list[float]], dict[str, np.ndarray]]:
    """Every controller in every cell of :data:`TUNING_CELLS` on ``seeds`` (``rollout``, default
    :func:`rollout_costs`), scored by :func:`criterion_scores` with ``config.k``."""
    rollout = rollout or rollout_costs
    base = config.make_scenario()
    results = {c.name: rollout(controllers, c.scenario(base), seeds, config.crash_penalty) for c in TUNING_CELLS}
    return criterion_scores(results, config.k)


# ---- rollouts ---------------------------------------------------------------------------------------------
def controller_args(scenario: Scenario) -> dict[str, Any]:
    """The keyword arguments a search space's controller is built with on ``scenario``: control period ``dt``
    [s], ``torque_scale`` [N·m per unit action] and the nominal ``inertia`` [kg·m²]."""
    return {"dt": scenario.dt, "torque_scale": AttitudeTask(scenario).torque_scale, "inertia": scenario.params.inertia}


CHUNK_ROWS = 256
"""Episodes rolled out side by side in one :func:`~quad_attitude_env.rollout.rollout_batch` call (a trajectory
of a 10 s episode at 100 Hz holds ~0.25 MB, so a chunk stays near 60 MB)."""


def rollout_costs(
    controllers: Sequence, scenario: Scenario, seeds: Sequence[int], crash_penalty: float
) -> dict[str, np.ndarray]:
    """Every controller on every seed through the env core's one episode loop
    (:func:`~quad_attitude_env.rollout.rollout_batch`, rows of :func:`~quad_attitude_env.metrics.episode_metrics`),
    in chunks of at most :data:`CHUNK_ROWS` episodes; row ``i·len(seeds) + m`` runs controller i on seed m.

    Returns per (controller, seed): ``rmse_deg`` (…, 3) [deg] (the ``rmse_<axis>_deg`` columns), ``terminated``,
    ``survived`` (fraction of the episode flown) and ``cost`` [deg] — the margin criterion's objective on top
    of the rows: ``rmse_mean_deg`` for an episode that ran to its time limit, ``crash_penalty · (2 −
    steps/n_steps)`` for a terminated one (any crash costs more than any survivor)."""
    n_c, n_s = len(controllers), len(seeds)
    pairs = [(c, int(s)) for c in controllers for s in seeds]
    rows = []
    for lo in range(0, len(pairs), CHUNK_ROWS):
        chunk = pairs[lo : lo + CHUNK_ROWS]
        policy = type(chunk[0][0]).stack([c for c, _ in chunk])
        trajectories = rollout_batch(
            policy, None, [s for _, s in chunk], scenario=scenario, fingerprints=False, record=METRICS
        )
        rows += [episode_metrics(t) for t in trajectories]
    rmse = np.array([[r[f"rmse_{axis}_deg"] for axis in AXES] for r in rows])
    terminated = np.array([bool(r["terminated"]) for r in rows])
    survived = np.array([r["steps"] for r in rows]) / scenario.n_steps
    cost = np.where(terminated, crash_penalty * (2.0 - survived), [r["rmse_mean_deg"] for r in rows])
    return {
        "cost": cost.reshape(n_c, n_s),
        "rmse_deg": rmse.reshape(n_c, n_s, 3),
        "terminated": terminated.reshape(n_c, n_s),
        "survived": survived.reshape(n_c, n_s),
    }
