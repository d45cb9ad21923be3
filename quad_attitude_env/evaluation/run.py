"""Evaluate policies on identical seeds: one rollout loop for every policy, per-episode metrics, results.

Any object with SB3's ``predict(observation, state, episode_start, deterministic) -> (action, state)`` is a
policy (classical controllers, PPO models, residual agents). Episode ``k`` of every policy is reset with the same
seed, so it sees the same reference, initial state, plant draw, disturbance and sensor noise (all drawn at reset,
independent of the actions); the reset ``info["fingerprint"]`` hashes those inputs and is kept per episode so
this can be checked.

The episodes run through the one loop of :mod:`quad_attitude_env.rollout` (``backend="vector"``, the default:
the seeds of a policy as batches of :func:`~quad_attitude_env.rollout.rollout_batch`; ``backend="serial"``: one
:func:`~quad_attitude_env.rollout.rollout` per episode, the reference), each trajectory becomes an
``episodes.csv`` row through :func:`quad_attitude_env.metrics.episode_metrics`, and the rows are kept in
:class:`Results`.

>>> from quad_attitude_env.evaluation import evaluate
>>> results = evaluate({"pid": "pid", "ppn_pi": "ppn_pi"}, scenario="seed", seeds=range(5))  # doctest: +SKIP
>>> results.column("rmse_roll_deg", policy="pid")  # doctest: +SKIP
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import metrics as M
from ..env import QuadAttitudeEnv
from ..rollout import METRICS, Trajectory, rollout, rollout_batch
from ..serialization import jsonable
from .registry import make_policy, policy_config


# ---- results ----------------------------------------------------------------------------------------------
@dataclass(repr=False)
class Results:
    """What :func:`evaluate` returns: every episode of every policy, as rows and (optionally) trajectories.

    Attributes:
        scenario: the scenario's name (``"default"``, or a custom :class:`~quad_attitude_env.scenarios.Scenario`'s).
        seeds: the reset seeds; episode ``k`` of every policy used ``seeds[k]``.
        policies: the policy names, in the order given (the order of ``rows``, figures and tables).
        rows: one dict per (policy, episode), policy-major, with the
            :data:`~quad_attitude_env.columns.EPISODE_COLUMNS` (``policy``, ``episode``, ``seed``,
            ``fingerprint``, the metrics: RMSE and max error per axis [deg], settling time [s], effort [N·m],
            envelope violations, return, crash flag; documented in
            :data:`~quad_attitude_env.columns.COLUMN_DOCS`) — the rows of ``episodes.csv``.
        wall_times: ``{policy: [seconds per episode]}`` (a batch's wall time shared by its rows).
        trajectories: ``{policy: [Trajectory per episode]}`` (:class:`~quad_attitude_env.rollout.Trajectory`:
            time, true and reference angles, rates, torques, ...), empty with ``keep_trajectories=False``.
        config: what ran: ``scenario``, ``scenario_config`` (the full scenario), ``env_overrides``, ``seeds``,
            ``deterministic``, ``settling_band_rad`` and per policy its class, spec and parameters
            (:func:`~.registry.policy_config`).
        margins: with ``evaluate(..., margins=True)``, every policy's linear stability margins on the evaluated
            scenario (:func:`~.margins.linear_margins_of`), else empty.

    Example:
        ```python
        res = evaluate(["pid", "ppo"], scenario="default", seeds=range(4))
        res.column("rmse_mean_deg", policy="pid")  # (4,) floats, episode order
        res.episodes("ppo")[0]["fingerprint"] == res.episodes("pid")[0]["fingerprint"]  # True: same inputs
        from quad_attitude_env.evaluation.reports import summarize, write_outputs
        summary = summarize(res, reference="pid")  # means, IQMs, CIs, paired differences
        write_outputs(res, "results/mine")  # episodes.csv, summary.md/.json, figures
        ```
    """

    scenario: str
    seeds: list[int]
    policies: list[str]
    rows: list[dict[str, Any]]
    wall_times: dict[str, list[float]]
    trajectories: dict[str, list[Trajectory]] = field(default_factory=dict)
    config: dict[str, Any] = field(default_factory=dict)
    margins: dict[str, Any] = field(default_factory=dict)

    def __repr__(self) -> str:
        kept = sum(len(v) for v in self.trajectories.values())
        return (
            f"Results(scenario={self.scenario!r}, policies={self.policies}, episodes={len(self.seeds)}, "
            f"rows={len(self.rows)}, trajectories={kept})"
        )

    def column(self, name: str, policy: str | None = None) -> np.ndarray:
        """Values of column ``name`` (one of :data:`~quad_attitude_env.columns.EPISODE_COLUMNS`) in episode
        order, for one ``policy`` or, by default, every row (policy-major). Text columns (``policy``,
        ``fingerprint``, ``rate_reference``) come as an object array, the others as floats (flags as 0/1, a
        missing value as NaN). ``KeyError`` for an unknown column."""
        rows = self.rows if policy is None else [r for r in self.rows if r["policy"] == policy]
        values = [r[name] for r in rows]
        if name in ("policy", "fingerprint", "rate_reference"):
            return np.asarray(values, dtype=object)
        return np.asarray(values, dtype=float)

    def episodes(self, policy: str) -> list[dict[str, Any]]:
        """The rows of ``policy``, in episode order (each a dict of the ``episodes.csv`` columns; empty for a name
        that was not evaluated)."""
        return [r for r in self.rows if r["policy"] == policy]


BACKENDS = ("vector", "serial")
"""How :func:`evaluate` runs episodes: the seeds of a policy as batches on the vector env, or one at a time."""
BATCH_SIZE = 256
"""Default largest batch of the vector backend [rows] (bounds the memory of the records)."""


CAN_FORK = "fork" in multiprocessing.get_all_start_methods()
"""Whether worker processes can be forked here (then they inherit the parent's loaded modules and objects)."""


def worker_pool(jobs: int):
    """A pool of ``jobs`` evaluation worker processes (forked where :data:`CAN_FORK`), each stepping its batches
    (numba) and running its networks (torch) on one thread: the pool's processes share the cores."""
    from concurrent.futures import ProcessPoolExecutor

    ctx = multiprocessing.get_context("fork") if CAN_FORK else None
    return ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_worker_init)


def _worker_init() -> None:
    import sys

    from ..jit import use_threads

    use_threads(1)  # the pool's processes share the cores; each steps its batches on one thread
    torch = sys.modules.get("torch")  # only if a policy already needed it; importing torch costs seconds
    if torch is not None:
        torch.set_num_threads(1)


class PolicyError(RuntimeError):
    """A policy failed during an episode; the message names the policy and the seed."""


_POLICY_CACHE: dict[tuple[str, str, str], Any] = {}


def _resolve_in_worker(name: str, policy: Any, scenario: Any, overrides: dict, env: Any) -> Any:
    if isinstance(policy, str | os.PathLike):
        key = (name, os.fspath(policy), repr(sorted(overrides.items())) + str(scenario))
        if key not in _POLICY_CACHE:
            _POLICY_CACHE[key] = make_policy(os.fspath(policy), env)
        policy = _POLICY_CACHE[key]
    return policy


def _run_task(task: tuple) -> tuple[int, list[dict[str, Any]], list[Trajectory]]:
    """One task: ``seeds`` of one policy, serially (one env) or as one batch (the vector env); returns the
    task's index, the ``episodes.csv`` rows and, if kept, the trajectories (else only the metrics' signals
    were recorded, and dropped here)."""
    index, name, policy, scenario, overrides, seeds, episodes, deterministic, backend, keep, band = task
    env = QuadAttitudeEnv(scenario, **overrides)
    policy = _resolve_in_worker(name, policy, scenario, overrides, env)
    record = None if keep else METRICS
    try:
        if backend == "vector":
            trajs = rollout_batch(
                policy,
                None,
                seeds,
                scenario=scenario,
                name=name,
                episodes=episodes,
                deterministic=deterministic,
                record=record,
                **overrides,
            )
        else:
            trajs = [
                rollout(policy, env, seed, name=name, episode=episode, deterministic=deterministic, record=record)
                for seed, episode in zip(seeds, episodes)
            ]
    except Exception as exc:
        one = len(seeds) == 1
        where = f"episode {episodes[0]} (seed {seeds[0]})" if one else f"episodes {episodes[0]}..{episodes[-1]}"
        raise PolicyError(f"policy {name!r} failed in {where}: {type(exc).__name__}: {exc}") from exc
    finally:
        env.close()
    rows = []
    for traj in trajs:
        rows.append(M.episode_metrics(traj, band))
        rows[-1]["wall_time_s"] = traj.wall_time_s
    return index, rows, (trajs if keep else [])


def _run_tasks(
    tasks: list[tuple], jobs: int, progress: str | None, total: int
) -> tuple[list[dict[str, Any]], list[Trajectory]]:
    """The rows and kept trajectories of every task in task order, in ``jobs`` processes, with a tqdm bar
    titled ``progress``."""
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=total, desc=progress, unit="ep")
    out: list[tuple[list, list]] = [([], []) for _ in tasks]

    def collect(results) -> None:
        for index, rows, trajs in results:
            out[index] = (rows, trajs)
            if bar is not None:
                bar.update(len(rows))

    if jobs > 1:
        with worker_pool(jobs) as pool:
            collect(pool.map(_run_task, tasks, chunksize=max(1, len(tasks) // (4 * jobs))))
    else:
        collect(map(_run_task, tasks))
    if bar is not None:
        bar.close()
    return [r for rows, _ in out for r in rows], [t for _, trajs in out for t in trajs]


def evaluate(
    policies: Mapping[str, Any] | Sequence[str],
    scenario: str = "default",
    seeds: Iterable[int] = range(20),
    *,
    deterministic: bool = True,
    backend: str = "vector",
    jobs: int = 1,
    progress: bool = False,
    keep_trajectories: bool = True,
    settling_band: float = M.SETTLING_BAND,
    batch_size: int = BATCH_SIZE,
    margins: bool = False,
    **env_overrides: Any,
) -> Results:
    """Evaluate every policy on the same seeds.

    ``policies`` maps names to policy objects or specs for :func:`~.registry.make_policy` (a list of specs uses
    the specs as names). One episode per (policy, seed) on ``QuadAttitudeEnv(scenario, **env_overrides)`` reset
    with the seed. ``backend`` is one of :data:`BACKENDS`: ``"vector"`` (the default) runs the seeds of a policy
    as batches of at most ``batch_size`` rows on the vector env, ``"serial"`` one episode at a time (the
    reference loop); both give the same rows. ``jobs > 1`` runs the work in that many worker processes (serial:
    one task per episode; vector: one per batch; policies are built or pickled per worker); the results do not
    depend on ``jobs`` or ``batch_size``. ``progress`` shows a tqdm bar over episodes. ``keep_trajectories=False``
    records only the signals the metrics need and drops them once a batch's rows are computed.
    ``settling_band`` [rad] is the band of the settling time (default ρ∞ = 0.03 rad). ``margins=True`` also
    computes every policy's linear stability margins (:attr:`Results.margins`; about a second per policy).
    """
    if int(batch_size) != batch_size or batch_size < 1:
        raise ValueError(f"batch_size must be an integer >= 1, got {batch_size!r}")
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if not isinstance(policies, Mapping):
        policies = {os.fspath(p) if not isinstance(p, str) else p: p for p in policies}
    names = list(policies)
    if not names:
        raise ValueError("no policies to evaluate")
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("no seeds to evaluate")
    scenario_name = scenario if isinstance(scenario, str) else getattr(scenario, "name", str(scenario))
    probe = QuadAttitudeEnv(scenario, **env_overrides)
    # resolve names once in this process: fails early with a clear error and records the configuration
    resolved = {
        n: (make_policy(os.fspath(p), probe) if isinstance(p, str | os.PathLike) else p) for n, p in policies.items()
    }
    config = {
        "scenario": scenario_name,
        "scenario_config": jsonable(probe.scenario.to_dict()),
        "env_overrides": jsonable(dict(env_overrides)),
        "seeds": seeds,
        "deterministic": deterministic,
        "settling_band_rad": settling_band,
        "policies": {n: policy_config(resolved[n], policies[n]) for n in names},
    }
    tasks = []
    for name in names:
        spec = policies[name] if (jobs > 1 and isinstance(policies[name], str | os.PathLike)) else resolved[name]
        width = int(batch_size) if backend == "vector" else 1
        chunks = [list(range(k, min(k + width, len(seeds)))) for k in range(0, len(seeds), width)]
        for ks in chunks:
            task = (len(tasks), name, spec, scenario, dict(env_overrides), [seeds[k] for k in ks], ks, deterministic)
            tasks.append((*task, backend, keep_trajectories, settling_band))
    label = f"evaluate {scenario_name}" if progress else None
    rows, trajs = _run_tasks(tasks, jobs, label, total=len(names) * len(seeds))
    wall, kept = {n: [] for n in names}, {n: [] for n in names}
    for row in rows:
        wall[row["policy"]].append(row.pop("wall_time_s"))
    for traj in trajs:
        kept[traj.policy].append(traj)
    found = {}
    if margins:
        from .margins import OPERATING_POINT_EPISODES, linear_margins_of

        found = linear_margins_of(resolved, probe, seeds[:OPERATING_POINT_EPISODES])
    return Results(
        scenario=scenario_name,
        seeds=seeds,
        policies=names,
        rows=rows,
        wall_times=wall,
        trajectories=kept if keep_trajectories else {},
        config=config,
        margins=found,
    )
