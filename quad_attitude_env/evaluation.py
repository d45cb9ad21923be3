"""Evaluate policies on identical seeds: one rollout loop for every policy, per-episode metrics, results.

Any object with SB3's ``predict(observation, state, episode_start, deterministic) -> (action, state)`` is a
policy (classical controllers, PPO models, residual agents). Episode ``k`` of every policy is reset with the same
seed, so it sees the same reference, initial state, plant draw, disturbance and sensor noise (all drawn at reset,
independent of the actions); the reset ``info["fingerprint"]`` hashes those inputs and is kept per episode so
this can be checked.

This module is the core loop (:func:`rollout` → :class:`Trajectory` → :func:`episode_metrics` rows →
:class:`Results`); the pieces around it live in :mod:`.policies` (name → policy), :mod:`.columns` (the
``episodes.csv`` columns), :mod:`.statistics` (bootstrap, IQM, paired differences) and :mod:`.reports` (summary,
tables, atomic files), and are re-exported here.

>>> from quad_attitude_env.evaluation import evaluate
>>> results = evaluate({"pid": "pid", "ppn_pi": "ppn_pi"}, scenario="seed", seeds=range(5))  # doctest: +SKIP
>>> results.column("rmse_roll_deg", policy="pid")  # doctest: +SKIP
"""

from __future__ import annotations

import os
import time as _time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import metrics as M
from .columns import COLUMN_DOCS, EPISODE_COLUMNS, METRIC_COLUMNS
from .dynamics import euler_rates_to_body_rates
from .env import QuadAttitudeEnv
from .policies import (
    BUILTIN_POLICIES,
    CONTROLLER_POLICIES,
    LEARNED_POLICIES,
    ZeroPolicy,
    available_policies,
    desired_rates,
    make_policy,
    policy_config,
)
from .reports import (
    PAPER_TABLE2,
    atomic_write,
    episodes_csv,
    paper_table,
    run_configuration,
    short_summary,
    summarize,
    summary_markdown,
    write_outputs,
)
from .serialization import json_dumps, jsonable

__all__ = [  # the core loop, and (re-exported) the names that lived here before the split
    "BUILTIN_POLICIES",
    "COLUMN_DOCS",
    "CONTROLLER_POLICIES",
    "EPISODE_COLUMNS",
    "LEARNED_POLICIES",
    "METRIC_COLUMNS",
    "PAPER_TABLE2",
    "PolicyError",
    "Results",
    "Trajectory",
    "ZeroPolicy",
    "atomic_write",
    "available_policies",
    "desired_rates",
    "episode_metrics",
    "episodes_csv",
    "evaluate",
    "json_dumps",
    "make_policy",
    "paper_table",
    "policy_config",
    "rollout",
    "run_configuration",
    "short_summary",
    "summarize",
    "summary_markdown",
    "write_outputs",
]


# ---- trajectories ----------------------------------------------------------------------------------------
@dataclass
class Trajectory:
    """Per-step record of one episode. Row ``k`` of each array is the true state after step ``k + 1``
    (``time[k] = (k + 1)·dt``), except ``action`` and ``desired_rates`` which were computed from the
    observation at ``k·dt`` and held over the step."""

    policy: str
    episode: int
    seed: int
    fingerprint: str
    dt: float
    horizon: float
    """Full episode length [s] (the time limit), used to censor settling times."""
    time: np.ndarray
    """(T,) [s]."""
    euler: np.ndarray
    """(T, 3) true (φ, θ, ψ) [rad]."""
    reference: np.ndarray
    """(T, 3) reference angles [rad]."""
    reference_rates: np.ndarray
    """(T, 3) reference Euler-angle rates [rad/s]."""
    angle_error: np.ndarray
    """(T, 3) wrapped reference − true angles [rad]."""
    rates: np.ndarray
    """(T, 3) true body rates (p, q, r) [rad/s]."""
    torque: np.ndarray
    """(T, 3) torque produced by the rotors [N·m]."""
    torque_cmd: np.ndarray
    """(T, 3) commanded torque = clipped action · torque_scale [N·m]."""
    action: np.ndarray
    """(T, 3) normalized action returned by the policy (before the env's clipping)."""
    rotor_rpm: np.ndarray
    """(T, 4) rotor speeds [rpm]."""
    disturbance: np.ndarray
    """(T, 3) disturbance torque [N·m]."""
    reward: np.ndarray
    """(T,) reward of each step."""
    desired_rates: np.ndarray | None = None
    """(T, 3) the policy's desired body rates α1 [rad/s] at the start of each step, when it exposes them."""
    torque_scale: np.ndarray | None = None
    """(3,) torque per unit action [N·m] (the saturation limit of the commands)."""
    terminated: bool = False
    truncated: bool = False
    termination: str = ""
    wall_time_s: float = 0.0

    @property
    def reference_body_rates(self) -> np.ndarray:
        """(T, 3) reference Euler rates mapped to body rates at the true attitude [rad/s]."""
        return euler_rates_to_body_rates(self.euler, self.reference_rates)

    def rate_error(self) -> tuple[np.ndarray, np.ndarray, str]:
        """``(time, α1 − ω, which)``: body-rate tracking error [rad/s] against the policy's desired rates
        (``which = "alpha1"``) or, if it exposes none, against the reference body rates (``"reference"``).

        α1 computed at step k (time k·dt) is compared with the true rates at the same time, i.e. the state
        after step k − 1, so the first sample is at time dt."""
        if self.desired_rates is not None and len(self.time) > 1:
            return self.time[:-1], self.desired_rates[1:] - self.rates[:-1], "alpha1"
        if self.desired_rates is not None:
            return self.time[:0], self.rates[:0], "alpha1"
        return self.time, self.reference_body_rates - self.rates, "reference"


def episode_metrics(traj: Trajectory, settling_band: float = M.SETTLING_BAND) -> dict[str, Any]:
    """One ``episodes.csv`` row (without wall time) for a trajectory; see :data:`COLUMN_DOCS`."""
    rmse = M.rmse_deg(traj.angle_error)
    maxerr = M.max_abs_deg(traj.angle_error)
    t_s, settled = M.settling_time(traj.angle_error, traj.time, band=settling_band, horizon=traj.horizon)
    rate_t, rate_err, which = traj.rate_error()
    row: dict[str, Any] = {
        "policy": traj.policy,
        "episode": traj.episode,
        "seed": traj.seed,
        "fingerprint": traj.fingerprint,
    }
    for j, axis in enumerate(M.AXES):
        row[f"rmse_{axis}_deg"] = float(rmse[j])
    row["rmse_mean_deg"] = float(np.mean(rmse))
    for j, axis in enumerate(M.AXES):
        row[f"maxerr_{axis}_deg"] = float(maxerr[j])
    row.update(
        settling_time_s=t_s,
        settled=int(settled),
        effort=M.control_effort(traj.torque_cmd, traj.dt),
        energy=M.control_energy(traj.torque_cmd, traj.dt),
        envelope_violation_angle=M.envelope_violation(traj.angle_error, traj.time, M.ANGLE_ENVELOPE),
        envelope_violation_rate=M.envelope_violation(rate_err, rate_t, M.RATE_ENVELOPE),
        rate_reference=which,
        steps=len(traj.time),
    )
    row["return"] = float(np.sum(traj.reward))
    row["terminated"] = int(traj.terminated)
    return row


# ---- the rollout ------------------------------------------------------------------------------------------
_INFO_SIGNALS = (
    "euler",
    "reference",
    "reference_rates",
    "angle_error",
    "rates",
    "torque",
    "torque_cmd",
    "rotor_rpm",
    "disturbance_torque",
)
"""The per-step ``info`` arrays a rollout records (see :class:`Trajectory`)."""


def rollout(
    policy: Any,
    env: QuadAttitudeEnv,
    seed: int,
    *,
    name: str = "",
    episode: int = 0,
    deterministic: bool = True,
    reset_options: dict | None = None,
) -> Trajectory:
    """Run one episode of ``policy`` on ``env`` reset with ``seed``; return its :class:`Trajectory`.

    The policy sees the SB3 vec-env convention: a batch of one observation ``(1, obs_dim)`` and
    ``episode_start = [True]`` on the first call, ``[False]`` after; its ``state`` is carried between calls.
    """
    start = _time.perf_counter()
    obs, info = env.reset(seed=seed, options=reset_options)
    fp = str(info.get("fingerprint", ""))
    base = env.unwrapped
    rec: dict[str, list] = {k: [] for k in (*_INFO_SIGNALS, "time", "reward", "action")}
    alphas: list[np.ndarray | None] = []
    state = None
    first = True
    terminated = truncated = False
    termination = ""
    while True:
        obs_b = np.asarray(obs)[None, :]
        action, state = policy.predict(obs_b, state=state, episode_start=np.array([first]), deterministic=deterministic)
        first = False
        action = np.asarray(action, dtype=np.float64).reshape(-1, 3)[0]
        alphas.append(desired_rates(policy, obs_b, state))
        obs, reward, terminated, truncated, info = env.step(action)
        for k in _INFO_SIGNALS:
            rec[k].append(np.asarray(info[k], dtype=float))
        rec["time"].append(float(info["time"]))
        rec["reward"].append(float(reward))
        rec["action"].append(action)
        if terminated or truncated:
            termination = str(info.get("termination", "time_limit" if truncated else ""))
            break
    have_alpha = all(a is not None for a in alphas)
    arr = {k: np.asarray(v, dtype=float) for k, v in rec.items()}
    return Trajectory(
        policy=name,
        episode=episode,
        seed=int(seed),
        fingerprint=fp,
        dt=float(base.dt),
        horizon=float(base.scenario.episode_seconds),
        time=arr["time"],
        euler=arr["euler"],
        reference=arr["reference"],
        reference_rates=arr["reference_rates"],
        angle_error=arr["angle_error"],
        rates=arr["rates"],
        torque=arr["torque"],
        torque_cmd=arr["torque_cmd"],
        action=arr["action"],
        rotor_rpm=arr["rotor_rpm"],
        disturbance=arr["disturbance_torque"],
        reward=arr["reward"],
        desired_rates=np.asarray(alphas, dtype=float) if have_alpha else None,
        torque_scale=np.asarray(base.torque_scale, dtype=float).copy(),
        terminated=bool(terminated),
        truncated=bool(truncated),
        termination=termination,
        wall_time_s=_time.perf_counter() - start,
    )


# ---- results ----------------------------------------------------------------------------------------------
@dataclass
class Results:
    """Output of :func:`evaluate`.

    ``rows`` holds one dict per (policy, episode), policy-major in the order the policies were given, with the
    :data:`EPISODE_COLUMNS`; ``wall_times[policy]`` the seconds per episode; ``trajectories[policy]`` the
    :class:`Trajectory` of each episode (if kept); ``config`` what ran (scenario, overrides, seeds, policies).
    """

    scenario: str
    seeds: list[int]
    policies: list[str]
    rows: list[dict[str, Any]]
    wall_times: dict[str, list[float]]
    trajectories: dict[str, list[Trajectory]] = field(default_factory=dict)
    config: dict[str, Any] = field(default_factory=dict)

    def column(self, name: str, policy: str | None = None) -> np.ndarray:
        """Values of column ``name`` in episode order, for one policy (or all rows)."""
        rows = self.rows if policy is None else [r for r in self.rows if r["policy"] == policy]
        values = [r[name] for r in rows]
        if name in ("policy", "fingerprint", "rate_reference"):
            return np.asarray(values, dtype=object)
        return np.asarray(values, dtype=float)

    def episodes(self, policy: str) -> list[dict[str, Any]]:
        return [r for r in self.rows if r["policy"] == policy]


def _worker_init() -> None:
    import sys

    torch = sys.modules.get("torch")  # only if a policy already needed it; importing torch costs seconds
    if torch is not None:
        torch.set_num_threads(1)


class PolicyError(RuntimeError):
    """A policy failed during an episode; the message names the policy and the seed."""


_POLICY_CACHE: dict[tuple[str, str, str], Any] = {}


def _run_task(task: tuple) -> tuple[int, Trajectory]:
    index, name, policy, scenario, overrides, seed, episode, deterministic = task
    env = QuadAttitudeEnv(scenario, **overrides)
    if isinstance(policy, str | os.PathLike):
        key = (name, os.fspath(policy), repr(sorted(overrides.items())) + str(scenario))
        if key not in _POLICY_CACHE:
            _POLICY_CACHE[key] = make_policy(os.fspath(policy), env)
        policy = _POLICY_CACHE[key]
    try:
        traj = rollout(policy, env, seed, name=name, episode=episode, deterministic=deterministic)
    except Exception as exc:
        raise PolicyError(
            f"policy {name!r} failed in episode {episode} (seed {seed}): {type(exc).__name__}: {exc}"
        ) from exc
    finally:
        env.close()
    return index, traj


def evaluate(
    policies: Mapping[str, Any] | Sequence[str],
    scenario: str = "default",
    seeds: Iterable[int] = range(20),
    *,
    deterministic: bool = True,
    jobs: int = 1,
    progress: bool = False,
    keep_trajectories: bool = True,
    settling_band: float = M.SETTLING_BAND,
    **env_overrides: Any,
) -> Results:
    """Evaluate every policy on the same seeds.

    ``policies`` maps names to policy objects or specs for :func:`make_policy` (a list of specs uses the specs as
    names). One episode per (policy, seed) on ``QuadAttitudeEnv(scenario, **env_overrides)`` reset with the seed.
    ``jobs > 1`` runs episodes in that many worker processes (policies are built or pickled per worker); the
    results do not depend on ``jobs``. ``progress`` shows a tqdm bar over episodes. ``settling_band`` [rad] is the
    band of the settling time (default ρ∞ = 0.03 rad).
    """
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
        for k, seed in enumerate(seeds):
            tasks.append((len(tasks), name, spec, scenario, dict(env_overrides), seed, k, deterministic))
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(tasks), desc=f"evaluate {scenario_name}", unit="ep")
    out: list[Trajectory | None] = [None] * len(tasks)
    if jobs > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else None
        with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_worker_init) as pool:
            for index, traj in pool.map(_run_task, tasks, chunksize=max(1, len(tasks) // (4 * jobs))):
                out[index] = traj
                if bar is not None:
                    bar.update(1)
    else:
        for task in tasks:
            index, traj = _run_task(task)
            out[index] = traj
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    rows, wall, trajs = [], {n: [] for n in names}, {n: [] for n in names}
    for traj in out:
        assert traj is not None
        rows.append(episode_metrics(traj, settling_band))
        wall[traj.policy].append(traj.wall_time_s)
        if keep_trajectories:
            trajs[traj.policy].append(traj)
    return Results(
        scenario=scenario_name,
        seeds=seeds,
        policies=names,
        rows=rows,
        wall_times=wall,
        trajectories=trajs if keep_trajectories else {},
        config=config,
    )
