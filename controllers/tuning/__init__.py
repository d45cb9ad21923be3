"""Robust gain tuning on Optuna: ONE method and ONE budget for the cascade PID and the PPN-PI cascade.

- **Search space** (:data:`SPACES`): log-scaled gains, roll and pitch sharing one value (the airframe is
  symmetric), yaw its own. PID (8): attitude P, rate P, rate I, rate D. PPN-PI (13): Λ_P, Λ_I, K_P, K_I, a
  scale on each loop's envelope (ρ0 and ρ∞ together; ρ0/ρ∞ and l stay the paper's) and the Υ clip
  ``upsilon_max``, with anti-windup and feedforward on, accel units (the paper's 4 gains alone, on the paper's
  envelopes, find nothing that survives ``default``; see ``scripts/tune_controllers.py``). Each dimension
  spans a factor :data:`SPAN` either side of the start gains (PX4-derived hand gains; the paper's gains with
  the Υ clip at 2), so the start is the centre of the box; CMA-ES's default σ0 (a sixth of the log range,
  ln(SPAN²)/6 ≈ ln 3.1) is then the spread the former CEM tuner started with.
- **Samplers** (seeded): ``"cmaes"`` (:class:`optuna.samplers.CmaEsSampler`) or ``"tpe"``
  (:class:`optuna.samplers.TPESampler`, multivariate). The start gains are the study's first trial.
- **Criterion** (``TuningConfig.criterion``), the same for every controller:

  - ``"simulation"`` (default; the shipped ``*_tuned`` sets): every trial flies every cell of
    :data:`TUNING_CELLS` (nominal ``default``; actuation latency +10/+20 ms; inertia ×0.7/×1.3; one rotor
    at 80 %; gusts ×4; steps; 4 combined cells drawn like the stress suite within the inner half of each
    range) on the same ``episodes`` seeds from :data:`TUNING_SEED_BASE` (30000+: disjoint from evaluation
    0..19, validation 10000+ and held-out 20000+). Feasible: no crash in any cell and, in each cell that
    only perturbs the plant (latency, inertia, rotor loss), mean RMSE ≤ ``k`` × the controller's own
    nominal RMSE (k = 3). Objective: the geometric mean of the nominal and steps cells' mean RMSE [deg].
    An infeasible trial costs ``INFEASIBLE_COST + Σ violations`` (crash terms, RMSE-ratio excesses:
    :func:`criterion_scores`), so the sampler is led toward the feasible set. The zero-error margins are
    recorded on every trial as a diagnostic; ``prefilter`` rejects closed-loop-unstable linearizations
    before any rollout (the shipped sets: ``prefilter``, ``start="margins"``, see :class:`TuningConfig`).
  - ``"margins"`` (the ``*_margins`` sets): every axis (:func:`margin_violations`) phase margin ≥ 45°, gain
    margin ≥ 6 dB, delay margin ≥ 15 ms (the margins of :func:`controllers.margins.analytic_margins`, whose
    loop already holds the scenario's nominal latency, so the 15 ms come on top of it), closed loop stable.
    TPE takes them as Optuna trial constraints (``Trial.set_constraint``); CMA-ES cannot, so for both
    samplers an infeasible trial's objective is the documented penalty ``INFEASIBLE_COST + Σ normalized
    violations`` (unstable loops graded by their closed-loop spectral radius); infeasible trials are not
    rolled out. Objective of a feasible trial: mean over ``episodes`` episodes of the tuning scenario of the
    per-episode mean over the axes of the RMSE of the true angle error [deg]; a terminated episode costs
    ``crash_penalty · (2 − survived fraction)`` instead (any crash costs more than any survivor).
- **Storage** by URL: an SQLite file (embedded) or ``postgresql://…``, where processes on many machines join
  one study (``load_if_exists``). Batches of trials are asked together and rolled out as one batch.

Every trial of a study uses the same seeds (common random numbers). Layers: this module uses the env core
(its cells come from :mod:`quad_attitude_env.perturbations`, which the suites read too) and the controllers
only. Episodes run through the env core's one
episode loop (:func:`quad_attitude_env.rollout.rollout_batch`) and are scored by its one metrics definition
(:func:`quad_attitude_env.metrics.episode_metrics`); the crash penalty is the tuner's cost on top of those
rows (:func:`rollout_costs`, swappable in :func:`run_trials`).

The package, one module per concern: :mod:`.criterion` (margin constraints, the simulation criterion's cells and
scores, the rollouts), :mod:`.spaces` (the registered laws' search spaces), :mod:`.study` (configuration, sampler,
storage, the ask/roll-out/tell loop), :mod:`.workers` (heartbeats, reaping, the shared trial target) and
:mod:`.export` (select, validate, write the chosen trial). Every name is also importable from here.

The modules that need Optuna (:mod:`.study`, :mod:`.workers`, :mod:`.export`) are imported on first use of one of
their names (:data:`_LAZY`), so the light ones (:mod:`.criterion`, :mod:`.spaces`: the choices a command line
lists) import without the ``[tune]`` extra.
"""

import importlib

from ..space import RP, SCALES, SPAN, YAW, SearchSpace  # noqa: F401
from .criterion import (  # noqa: F401
    CHUNK_ROWS,
    CONSTRAINT_NAMES,
    CRITERIA,
    EXPORT_BACK_OFF,
    GRACE_PERIOD_S,
    HEARTBEAT_INTERVAL_S,
    INFEASIBLE_COST,
    SAMPLERS,
    SELECTION_SEED_BASE,
    TUNING_CELLS,
    TUNING_SEED_BASE,
    TUNING_STRESS_SEED,
    MarginConstraints,
    _cell,
    cell_role,
    controller_args,
    criterion_constraint_names,
    criterion_scores,
    margin_violations,
    rollout_costs,
    run_criterion,
)
from .spaces import (  # noqa: F401
    SPACES,
    STARTS,
    search_space,
)

_LAZY = {
    "_builder": "export",
    "_entry": "export",
    "_ratios_within": "export",
    "_redact": "export",
    "export_best": "export",
    "select": "export",
    "validate": "export",
    "write": "export",
    "TuningConfig": "study",
    "_flat_margins": "study",
    "_run_batch": "study",
    "_violated": "study",
    "code_commit": "study",
    "convergence": "study",
    "feasible_trials": "study",
    "make_sampler": "study",
    "make_storage": "study",
    "open_study": "study",
    "progress_line": "study",
    "run_trials": "study",
    "MAX_RETRY": "workers",
    "Heartbeat": "workers",
    "_dead_here": "workers",
    "_Retry": "workers",
    "ask": "workers",
    "grace_period": "workers",
    "heartbeat_interval": "workers",
    "heartbeat_storage": "workers",
    "reap": "workers",
    "room": "workers",
    "tell": "workers",
    "worker_id": "workers",
}
"""Name -> the submodule that defines it, for the names imported on first use (the Optuna side)."""


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})
