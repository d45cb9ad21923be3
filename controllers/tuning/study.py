"""The Optuna study: its configuration, sampler and storage, and the batched ask/roll-out/tell loop of its
workers (see :mod:`controllers.tuning`; the heartbeats and the reaping are :mod:`.workers`)."""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import optuna

from quad_attitude_env.provenance import git_state
from quad_attitude_env.scenarios import Scenario, make_scenario

from ..margins import AXES, analytic_margins
from .criterion import (
    CONSTRAINT_NAMES,
    CRITERIA,
    INFEASIBLE_COST,
    SAMPLERS,
    TUNING_CELLS,
    TUNING_SEED_BASE,
    MarginConstraints,
    controller_args,
    criterion_constraint_names,
    margin_violations,
    rollout_costs,
    run_criterion,
)
from .spaces import SPACES, STARTS, search_space
from .workers import (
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
