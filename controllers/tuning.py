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
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import optuna

from quad_attitude_env.metrics import episode_metrics
from quad_attitude_env.perturbations import AXES_BY_NAME, Perturbation, describe_list, stress_cells
from quad_attitude_env.provenance import atomic_write, git_state
from quad_attitude_env.rollout import METRICS, rollout_batch
from quad_attitude_env.scenarios import Scenario, make_scenario
from quad_attitude_env.task import AttitudeTask

from .base import TUNED_GAINS_PATH, load_tuned
from .margins import AXES, analytic_margins
from .pid import CascadePID, PIDParams
from .ppn_pi import PPNPICascade, PPNPIParams
from .study_workers import (
    Heartbeat,
    ask,
    grace_period,
    heartbeat_interval,
    heartbeat_storage,
    reap,
    room,
    tell,
    worker_id,
)

SPAN = 30.0
"""Each log-gain ranges over [start/SPAN, start·SPAN]."""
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
    controllers: Sequence, config: TuningConfig, seeds: Sequence[int], rollout: Callable | None = None
) -> tuple[np.ndarray, list[list[float]], dict[str, np.ndarray]]:
    """Every controller in every cell of :data:`TUNING_CELLS` on ``seeds`` (``rollout``, default
    :func:`rollout_costs`), scored by :func:`criterion_scores` with ``config.k``."""
    rollout = rollout or rollout_costs
    base = config.make_scenario()
    results = {c.name: rollout(controllers, c.scenario(base), seeds, config.crash_penalty) for c in TUNING_CELLS}
    return criterion_scores(results, config.k)


# ---- search spaces ----------------------------------------------------------------------------------------
RP, YAW = (0, 1), (2,)
SCALES = {"rho1_scale": ("rho1_0", "rho1_inf"), "rho2_scale": ("rho2_0", "rho2_inf")}
"""Pseudo-fields: a factor on both ρ0 and ρ∞ of a PPN-PI loop."""


@dataclass(frozen=True)
class SearchSpace:
    """What is tuned for one controller: log-gains ``dims`` (field, axes; axes None for a scalar field) around
    ``start``, with ``fixed`` fields set on every candidate."""

    controller: type
    start: Any
    dims: tuple[tuple[str, tuple[int, ...] | None], ...]
    fixed: dict[str, Any] = dataclasses.field(default_factory=dict)

    @staticmethod
    def param_name(field: str, axes: tuple[int, ...] | None) -> str:
        return field if axes is None else f"{field}_{'rp' if axes == RP else 'yaw'}"

    def start_value(self, field: str, axes: tuple[int, ...] | None) -> float:
        if field in SCALES:
            return 1.0
        value = getattr(self.start, field)
        return float(value if axes is None else value[axes[0]])

    def distributions(self) -> dict[str, optuna.distributions.FloatDistribution]:
        """Optuna distributions: log-uniform over a factor :data:`SPAN` either side of the start."""
        return {
            self.param_name(f, ax): optuna.distributions.FloatDistribution(
                self.start_value(f, ax) / SPAN, self.start_value(f, ax) * SPAN, log=True
            )
            for f, ax in self.dims
        }

    def start_values(self) -> dict[str, float]:
        return {self.param_name(f, ax): self.start_value(f, ax) for f, ax in self.dims}

    def params_of(self, values: dict[str, float]):
        """The controller's params for Optuna's ``values`` (a dict of :meth:`param_name` → value)."""
        changes: dict[str, Any] = {}
        for f, ax in self.dims:
            value = float(values[self.param_name(f, ax)])
            if ax is None:
                changes[f] = value
                continue
            for name in SCALES.get(f, (f,)):
                vec = changes.setdefault(name, list(getattr(self.start, name)))
                for a in ax:
                    vec[a] = value * vec[a] if f in SCALES else value
        return self.start.replace(**changes, **self.fixed)

    def describe(self) -> list[dict[str, Any]]:
        return [
            {"param": self.param_name(f, ax), "field": f, "axes": "all" if ax is None else [AXES[a] for a in ax]}
            for f, ax in self.dims
        ]


SPACES: dict[str, SearchSpace] = {
    "pid": SearchSpace(
        controller=CascadePID,
        start=PIDParams(rate_d=(0.7, 0.7, 0.05)),  # yaw D 0 -> 0.05 so that its log exists
        dims=tuple((f, ax) for f in ("att_p", "rate_p", "rate_i", "rate_d") for ax in (RP, YAW)),
    ),
    "ppn_pi": SearchSpace(
        controller=PPNPICascade,
        start=PPNPIParams.paper(upsilon_max=2.0),
        dims=(
            *((f, ax) for f in ("lambda_p", "lambda_i", "k_p", "k_i", "rho1_scale", "rho2_scale") for ax in (RP, YAW)),
            ("upsilon_max", None),
        ),
        fixed={"anti_windup": True, "feedforward": True, "units": "accel"},
    ),
}
STARTS = ("default", "margins")
"""Where a search is centred: the space's own start gains, or the controller's margin-tuned set."""


def search_space(config: TuningConfig) -> SearchSpace:
    """The search space of ``config``: :data:`SPACES` of its controller, centred (and started) on the space's
    start gains (``start="default"``) or on the controller's margin-tuned set (``"margins"``: entry
    ``<controller>_margins`` of the shipped gains file; a linear design the simulation criterion then
    robustifies, the same rule for every controller)."""
    space = SPACES[config.controller]
    if config.start == "default":
        return space
    params = space.start.from_dict(load_tuned(f"{config.controller}_{config.start}"))
    return dataclasses.replace(space, start=params)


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


# ---- the study --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TuningConfig:
    """Everything that defines a study's objective (recorded in the study; a worker joining a study with a
    different configuration is refused).

    ``criterion="simulation"`` (default): a trial is every :data:`TUNING_CELLS` cell on ``episodes`` seeds
    from ``seed_base`` (:data:`TUNING_SEED_BASE`), scored by :func:`criterion_scores` with ratio bound ``k``;
    the margins are recorded as a diagnostic and, with ``prefilter``, a closed-loop-unstable linearization is
    rejected before any rollout. ``start`` (:data:`STARTS`): where the search is centred, the space's own
    start gains (``"default"``) or the controller's margin-tuned set (``"margins"``, see
    :func:`search_space`). ``criterion="margins"``: :class:`MarginConstraints` on the margins, then the
    mean cost of ``rollout_costs`` on the tuning scenario (the method of the ``*_margins`` presets, which used
    ``seed_base=10000``, 16 episodes of 10 s)."""

    controller: str = "pid"
    scenario: str = "default"
    episodes: int = 6
    seed_base: int = TUNING_SEED_BASE
    episode_seconds: float = 10.0
    crash_penalty: float = 100.0
    sampler: str = "cmaes"
    constraints: MarginConstraints = MarginConstraints()
    criterion: str = "simulation"
    k: float = 3.0
    prefilter: bool = False
    start: str = "default"
    airframe: str = "paper"
    """The vehicle: a preset name or an airframe file (:mod:`quad_attitude_env.airframes`); its gains are exported
    under ``airframes.<its name>`` of the gains file."""

    def __post_init__(self) -> None:
        if self.controller not in SPACES:
            raise ValueError(f"controller must be one of {sorted(SPACES)}, got {self.controller!r}")
        if self.sampler not in SAMPLERS:
            raise ValueError(f"sampler must be one of {SAMPLERS}, got {self.sampler!r}")
        if self.criterion not in CRITERIA:
            raise ValueError(f"criterion must be one of {CRITERIA}, got {self.criterion!r}")
        if self.episodes < 1:
            raise ValueError(f"episodes must be >= 1, got {self.episodes!r}")
        if self.start not in STARTS:
            raise ValueError(f"start must be one of {STARTS}, got {self.start!r}")
        if not (np.isfinite(self.k) and self.k >= 1):
            raise ValueError(f"k must be a finite number >= 1, got {self.k!r}")

    @classmethod
    def from_dict(cls, raw: dict[str, Any]) -> TuningConfig:
        """A recorded configuration; one recorded before the simulation criterion existed is a margins study."""
        raw = {"criterion": "margins", **raw}
        return cls(**{**raw, "constraints": MarginConstraints(**raw["constraints"])})

    @property
    def seeds(self) -> list[int]:
        return list(range(self.seed_base, self.seed_base + self.episodes))

    def make_scenario(self) -> Scenario:
        airframe = None if self.airframe == "paper" else self.airframe
        return make_scenario(self.scenario, airframe=airframe, episode_seconds=self.episode_seconds)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        if self.airframe == "paper":  # the paper vehicle's studies and entries read as before airframes existed
            del d["airframe"]
        return d


def make_sampler(config: TuningConfig, seed: int) -> optuna.samplers.BaseSampler:
    """The seeded sampler of ``config.sampler``."""
    if config.sampler == "cmaes":
        return optuna.samplers.CmaEsSampler(seed=seed, warn_independent_sampling=False)
    return optuna.samplers.TPESampler(seed=seed, multivariate=True)


def code_commit() -> str:
    """The commit of the code that runs, ``+dirty`` if the controllers or the env core have local changes."""
    state = git_state(["controllers/*.py", "quad_attitude_env/*.py"])
    return "unknown" if state["commit"] is None else state["commit"] + ("+dirty" if state["dirty"] else "")


def make_storage(url: str, attempts: int = 5, **heartbeat: int) -> optuna.storages.BaseStorage:
    """Optuna storage for ``url`` with heartbeats (:func:`~controllers.study_workers.heartbeat_storage`;
    ``heartbeat`` may set ``heartbeat_interval`` and ``grace_period`` [s]). Workers started together race to
    create an empty database's schema (the loser's ``CREATE TYPE``/``CREATE TABLE`` fails); a failed
    initialization is retried after a short wait, by which time the winner has created the tables."""
    for attempt in range(attempts):
        try:
            return heartbeat_storage(url, **heartbeat)
        except Exception:  # sqlalchemy's IntegrityError/ProgrammingError from the concurrent schema creation
            if attempt == attempts - 1:
                raise
            time.sleep(0.5 * (attempt + 1))
    raise AssertionError("unreachable")


def open_study(
    storage: str | optuna.storages.BaseStorage, study_name: str, config: TuningConfig, seed: int
) -> optuna.Study:
    """Create the study or join it (``load_if_exists``); the creator records ``config`` and the commit and
    enqueues the start gains as the first trial. Joining with another configuration raises ``ValueError``. A
    study found without its configuration (its creator was killed right after creating it) is repaired: the
    joiner records its own and, if the study has no trial yet, enqueues the start gains."""
    sampler = make_sampler(config, seed)
    storage = make_storage(storage) if isinstance(storage, str) else storage
    try:
        study = optuna.create_study(storage=storage, study_name=study_name, sampler=sampler, direction="minimize")
        created = True
    except optuna.exceptions.DuplicatedStudyError:
        study = optuna.load_study(storage=storage, study_name=study_name, sampler=sampler)
        created = False
    recorded = json.dumps(config.to_dict(), sort_keys=True)
    if created or "config" not in study.user_attrs:
        study.set_user_attr("config", recorded)
        study.set_user_attr("git_commit", code_commit())
        study.set_user_attr("created_utc", time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
        if created or not study.get_trials(deepcopy=False):
            study.enqueue_trial(search_space(config).start_values())
        study = optuna.load_study(storage=storage, study_name=study_name, sampler=sampler)  # a concurrent
        # creator or repairer may have recorded another configuration at the same time: the check below sees it
    if study.user_attrs.get("config") != recorded:
        raise ValueError(
            f"study {study_name!r} was created with config {study.user_attrs.get('config')}, not {recorded}"
        )
    return study


def _flat_margins(margins: dict[str, dict[str, Any]]) -> dict[str, float]:
    return {f"{axis}.{k}": float(v) for axis, m in margins.items() for k, v in m.items()}


def run_trials(
    study: optuna.Study,
    config: TuningConfig,
    n_trials: int,
    batch: int = 8,
    worker: str | None = None,
    rollout: Callable = rollout_costs,
    log: Callable[[str], None] = print,
    total_trials: int | None = None,
) -> None:
    """Run ``n_trials`` trials of ``study`` in batches of ``batch``: ask, compute the margins (the margin
    criterion's constraints, the simulation criterion's diagnostic or pre-filter), roll the candidates out
    together (``rollout``: once under the margin criterion, once per :data:`TUNING_CELLS` cell under the
    simulation criterion), tell. ``worker`` (default host:pid) is recorded on each trial. Before each
    batch the RUNNING trials of dead workers are failed and enqueued again (:func:`~.study_workers.reap`),
    and while a batch runs its trials send heartbeats. With ``total_trials`` this process stops early once
    the study's COMPLETE trials over every worker reach it (:func:`~.study_workers.room`), so a rerun after a
    kill finishes exactly ``total_trials``."""
    space = search_space(config)
    scenario = config.make_scenario()
    env_args = controller_args(scenario)
    worker = worker or worker_id()
    commit = code_commit()
    distributions = space.distributions()
    done, waited, t0 = 0, 0, time.time()
    while done < n_trials:
        want = min(batch, n_trials - done)
        if reap(study):
            log(f"[{study.study_name}] failed the RUNNING trials of a dead worker; they run again")
        if total_trials is not None:
            free, running = room(study, total_trials)
            interval = heartbeat_interval(study)
            if free == 0 and running and interval and waited < 3 * grace_period(study):
                time.sleep(interval)  # other workers' trials: they complete, or fail and run again
                waited += interval
                continue
            want, waited = min(want, free), 0
            if want == 0:
                break
        trials = ask(study, distributions, want, worker)
        with Heartbeat(study, trials):
            feasible, values = _run_batch(study, trials, space, scenario, env_args, config, worker, commit, rollout)
        done += len(trials)
        log(progress_line(study, config, trials, feasible, done, n_trials, worker, time.time() - t0))


def _violated(trial, config: TuningConfig) -> list[str]:
    """The names of the constraints ``trial`` violates (its ``constraints`` user attribute > 0)."""
    values = trial.user_attrs.get("constraints", [])
    if config.criterion == "margins":
        names = list(CONSTRAINT_NAMES)
    elif len(values) == len(AXES):  # the simulation criterion's pre-filter
        names = [f"{axis}.closed_loop_unstable" for axis in AXES]
    else:
        names = criterion_constraint_names()
    return [n for n, v in zip(names, values) if v > 0]


def progress_line(study, config: TuningConfig, trials, feasible, done: int, n_trials: int, worker: str,
                  elapsed_s: float) -> str:  # fmt: skip
    """One line after a batch: this worker's trial count, the batch's and the study's feasible counts, the
    study's best feasible objective (never the penalty of an infeasible trial) and, while nothing is feasible,
    which constraints the batch violated most often."""
    complete = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    ok = feasible_trials(study)
    line = (f"[{study.study_name}] {done}/{n_trials} trials ({worker}): {len(feasible)}/{len(trials)} feasible in "
            f"this batch, {len(ok)}/{len(complete)} in the study")  # fmt: skip
    if ok:
        line += f"; best feasible {ok[0].value:.4f} (trial {ok[0].number})"
    else:
        counts: dict[str, int] = {}
        for trial in trials:
            for name in _violated(trial, config):
                counts[name] = counts.get(name, 0) + 1
        top = sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))[:3]
        why = ", ".join(f"{name} in {n}/{len(trials)}" for name, n in top) or "none recorded"
        line += (f"; no feasible trial yet (an infeasible trial scores {INFEASIBLE_COST:g} + its violations, not "
                 f"an objective); violated most often: {why}")  # fmt: skip
    return line + f"; {elapsed_s:.0f} s"


def _run_batch(study, trials, space, scenario, env_args, config, worker, commit, rollout):
    """One batch of :func:`run_trials`: margins (the margin criterion's constraints, the simulation criterion's
    diagnostic or pre-filter), the candidates' rollouts, tell; ``(feasible trials, values)``."""
    feasible, values = [], {}
    for trial in trials:
        ctrl = space.controller(space.params_of(trial.params), **env_args)
        margins = analytic_margins(ctrl, scenario)
        trial.set_user_attr("margins", _flat_margins(margins))
        trial.set_user_attr("git_commit", commit)
        if config.criterion == "simulation":
            if config.prefilter and not all(m["closed_loop_stable"] for m in margins.values()):
                violations = [0.0 if m["closed_loop_stable"]
                              else 1.0 + float(np.clip(m.get("spectral_radius", 1.0) - 1.0, 0.0, 1.0))
                              for m in margins.values()]  # fmt: skip
                trial.set_user_attr("constraints", violations)
                values[trial.number] = INFEASIBLE_COST + 100.0 + float(np.sum(violations))
            else:
                feasible.append((trial, ctrl))
            continue
        violations = margin_violations(margins, config.constraints)
        trial.set_user_attr("constraints", violations)
        if config.sampler == "tpe":  # TPE reads Optuna's trial constraints; CMA-ES ignores them (and warns)
            for name, value in zip(CONSTRAINT_NAMES, violations):
                trial.set_constraint(name, value)
        if max(violations) <= 0:
            feasible.append((trial, ctrl))
        else:
            values[trial.number] = INFEASIBLE_COST + float(np.sum(np.maximum(violations, 0.0)))
    if feasible and config.criterion == "simulation":
        objective, constraints, cells = run_criterion([c for _, c in feasible], config, config.seeds, rollout)
        names = [c.name for c in TUNING_CELLS]
        for i, (trial, _) in enumerate(feasible):
            trial.set_user_attr("constraints", constraints[i])
            if config.sampler == "tpe":
                for name, value in zip(criterion_constraint_names(), constraints[i]):
                    trial.set_constraint(name, value)
            trial.set_user_attr("cell_rmse_deg", dict(zip(names, cells["rmse"][i].round(5).tolist())))
            trial.set_user_attr("cell_crashes", dict(zip(names, cells["crashes"][i].astype(int).tolist())))
            trial.set_user_attr("crashes", int(cells["crashes"][i].sum()))
            trial.set_user_attr("objective", float(objective[i]))
            ok = max(constraints[i]) <= 0
            values[trial.number] = float(objective[i]) if ok else INFEASIBLE_COST + float(
                np.sum(np.maximum(constraints[i], 0.0)))  # fmt: skip
    elif feasible:
        res = rollout([c for _, c in feasible], scenario, config.seeds, config.crash_penalty)
        for i, (trial, _) in enumerate(feasible):
            trial.set_user_attr("rmse_deg", res["rmse_deg"][i].mean(axis=0).round(5).tolist())
            trial.set_user_attr("crashes", int(res["terminated"][i].sum()))
            values[trial.number] = float(res["cost"][i].mean())
    feasible = [t for t, _ in feasible if values[t.number] < INFEASIBLE_COST]
    for trial in trials:
        tell(study, trial, values[trial.number])
    return feasible, values


def feasible_trials(study: optuna.Study) -> list[optuna.trial.FrozenTrial]:
    """Complete trials that satisfy every constraint, best first."""
    ok = [
        t
        for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
        if max(t.user_attrs.get("constraints", [1.0])) <= 0
    ]
    return sorted(ok, key=lambda t: t.value)


def convergence(study: optuna.Study) -> dict[str, Any]:
    """The search's history: per complete trial in trial order its ``number``, ``value`` and ``best_feasible``
    (the best feasible value so far, NaN before the first), and ``last_quarter_change``: the relative change
    of the best feasible value over the last quarter of the trials, ``(b(¾·n) − b(n))/b(n)`` (NaN without a
    feasible trial at ¾·n). A search has converged when it is below 0.02."""
    trials = sorted(study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)),
                    key=lambda t: t.number)  # fmt: skip
    best, rows = math.inf, []
    for t in trials:
        if max(t.user_attrs.get("constraints", [1.0])) <= 0:
            best = min(best, float(t.value))
        so_far = best if best < math.inf else math.nan
        rows.append({"number": t.number, "value": float(t.value), "best_feasible": so_far})
    n = len(rows)
    change = math.nan
    if n >= 4:
        at, end = rows[int(math.ceil(0.75 * n)) - 1]["best_feasible"], rows[-1]["best_feasible"]
        change = (at - end) / end if np.isfinite(at) and np.isfinite(end) else math.nan
    return {"trials": rows, "n": n, "last_quarter_change": change,
            "feasible": sum(1 for t in trials if max(t.user_attrs.get("constraints", [1.0])) <= 0)}  # fmt: skip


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

    Chosen: under the margins criterion the best feasible trial. Under the simulation criterion the best
    feasible trials sit on the constraints of 6 tuning episodes, so the ``candidates`` best of those that
    also meet the backed-off bound ``back_off · k`` on the tuning seeds (:data:`EXPORT_BACK_OFF`; 1: no
    back-off) are scored again by the criterion with that bound on ``selection_episodes`` selection seeds
    from ``selection_seed_base`` (10000+; more than the check's ``validation_episodes``: a bounded cell's mean
    can rest on a few of its episodes), and the one with the lowest objective among those feasible there is
    chosen (the best of the pool if none is); the held-out seeds (``validation_seed_base``, 20000+) check the
    choice against ``k`` itself. ``rollout``: as in :func:`run_trials` (default :func:`rollout_costs`).
    Returns the entry. ``ValueError`` if the study has no feasible trial, ``back_off`` is not in (0, 1] or
    ``selection_episodes`` < 1."""
    if not 0 < back_off <= 1:
        raise ValueError(f"back_off must be in (0, 1], got {back_off!r}")
    if selection_episodes < 1:
        raise ValueError(f"selection_episodes must be >= 1, got {selection_episodes!r}")
    study = optuna.load_study(storage=storage, study_name=study_name)
    raw = json.loads(study.user_attrs["config"])
    config = TuningConfig.from_dict(raw)
    ok = feasible_trials(study)
    if not ok:
        raise ValueError(f"study {study_name!r} has no feasible trial (every trial violates a margin constraint)")
    space = search_space(config)
    scenario = config.make_scenario()

    env_args = controller_args(scenario)

    def build(trial):
        return space.controller(space.params_of(trial.params), **env_args)

    best, selection = ok[0], None
    if config.criterion == "simulation" and candidates > 1:
        bound = back_off * config.k
        pool = [t for t in ok if _ratios_within(t, back_off)][:candidates] or ok[:candidates]
        sel_seeds = list(range(selection_seed_base, selection_seed_base + selection_episodes))
        sel_config = dataclasses.replace(config, k=bound)
        s_obj, s_cons, _ = run_criterion([build(t) for t in pool], sel_config, sel_seeds, rollout)
        s_ok = [i for i in range(len(pool)) if max(s_cons[i]) <= 0]
        pick = min(s_ok, key=lambda i: s_obj[i]) if s_ok else 0
        best = pool[pick]
        selection = {
            "rule": "lowest criterion objective on the selection seeds among the candidates feasible there "
            "with the ratio bound back_off x k (the best of the pool if none is); the pool: the best tuning "
            "trials within that bound on the tuning seeds",
            "back_off": back_off,
            "ratio_bound": bound,
            "seeds": sel_seeds,
            "candidates": [
                {"trial": t.number, "tuning_objective": t.value, "selection_objective": float(s_obj[i]),
                 "selection_feasible": i in s_ok}
                for i, t in enumerate(pool)
            ],  # fmt: skip
            "chosen_trial": best.number,
        }
    params = space.params_of(best.params)
    ctrl = build(best)
    val_seeds = list(range(validation_seed_base, validation_seed_base + validation_episodes))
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
    trials = study.get_trials(deepcopy=False)
    complete = [t for t in trials if t.state == optuna.trial.TrialState.COMPLETE]
    entry = {
        "class": space.controller.__name__,
        "params": params.to_dict(),
        "start_params": space.start.replace(**space.fixed).to_dict(),
        "search_space": space.describe(),
        "method": f"Optuna {optuna.__version__} {config.sampler} over log-gains, "
        + ("simulation criterion (no crash in any tuning cell, RMSE <= k x nominal in plant cells)"
           if config.criterion == "simulation" else "margin constraints")
        + " (controllers/tuning.py)",
        "study": {"name": study_name, "storage": _redact(storage), "git_commit": study.user_attrs.get("git_commit")},
        "config": config.to_dict(),
        "trials": {
            "total": len(trials),
            "complete": len(complete),
            "feasible": len(ok),
            "best_number": best.number,
            "workers": sorted({t.user_attrs.get("worker", "?") for t in complete}),
        },
        "budget": {"episodes_per_trial": config.episodes, "episodes_total": len(complete) * config.episodes},
        "tuning_seeds": config.seeds,
        "validation_seeds": val_seeds,
        "objective": {
            "best_tuning": best.value,
            "best_tuning_rmse_deg": best.user_attrs.get("rmse_deg"),
            "best_validation": float(val["cost"].mean()),
            "best_validation_rmse_deg": val["rmse_deg"][0].mean(axis=0).round(5).tolist(),
            "best_validation_crashes": int(val["terminated"].sum()),
        },
        **({"criterion": criterion} if criterion else {}),
        **({"selection": selection} if selection else {}),
        "margins": analytic_margins(ctrl, scenario),
        "git_commit": best.user_attrs.get("git_commit"),
        "exported_with_commit": code_commit(),
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    out = Path(out)
    data = json.loads(out.read_text()) if out.exists() else {}
    entries = data.setdefault("controllers", {})
    if config.airframe != "paper":  # another vehicle's gains: their own entries, the paper vehicle's untouched
        from quad_attitude_env.airframes import load_airframe

        entries = data.setdefault("airframes", {}).setdefault(load_airframe(config.airframe).name, {})
    key = f"{config.controller}_{preset}"
    nominal = f"{config.controller}_nominal"
    if preset == "tuned" and key in entries and "study" not in entries[key] and nominal not in entries:
        entries[nominal] = entries[key]
    old = entries.get(key, {})
    old_criterion = TuningConfig.from_dict(old["config"]).criterion if "study" in old and "config" in old else None
    if preset == "tuned" and old_criterion not in (None, config.criterion):
        entries.setdefault(f"{config.controller}_{old_criterion}", old)  # kept under its criterion's name
    entries[key] = entry
    data["description"] = (
        "Controller gains with provenance. <controller>_tuned: the shipped robust gains; <controller>_simulation "
        "and <controller>_margins: the gains of each tuning criterion (controllers/tuning.py) where exported under "
        "that name; <controller>_nominal: the earlier nominal-only gains. Load with PIDParams.tuned() / "
        "PPNPIParams.tuned() (.simulation(), .nominal()). airframes.<name>: the same entries for another airframe "
        "(quad_attitude_env.airframes), which from_env takes on an env of that airframe."
    )
    atomic_write(out, json.dumps(data, indent=2) + "\n")
    return entry
