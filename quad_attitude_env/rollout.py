"""The episode loop: a policy on the env, one episode per seed, recorded as :class:`Trajectory` records.

Any object with SB3's ``predict(observation, state, episode_start, deterministic) -> (action, state)`` is a
policy (classical controllers, PPO models, residual agents). A policy that also has
``desired_rates(observation, state) -> (n, 3)`` [rad/s] (the cascades' α1, a residual's base) has them recorded.

- :func:`rollout` runs one episode on a :class:`~quad_attitude_env.env.QuadAttitudeEnv` (the reference loop);
- :func:`rollout_batch` runs one episode per seed side by side on a :class:`~quad_attitude_env.QuadAttitudeVectorEnv`
  with autoreset disabled: row ``i`` is reset with ``seeds[i]``, the policy predicts for every row at once, and a
  row that finished is masked (its records stop; it is stepped on a fresh draw that nobody reads until all rows
  are done). Both return the same :class:`Trajectory` records, so :func:`quad_attitude_env.metrics.episode_metrics`
  is the one definition of every metric for both.

The per-episode metrics of a trajectory are :func:`quad_attitude_env.metrics.episode_metrics`; evaluation of many
policies, statistics and reports sit above this, in :mod:`quad_attitude_env.evaluation`.
"""

from __future__ import annotations

import time as _time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .dynamics import euler_rates_to_body_rates
from .env import QuadAttitudeEnv
from .vector_env import QuadAttitudeVectorEnv


@dataclass(repr=False)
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

    def __repr__(self) -> str:
        return (
            f"Trajectory(policy={self.policy!r}, episode={self.episode}, seed={self.seed}, steps={len(self.time)}, "
            f"terminated={self.terminated})"
        )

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


INFO_SIGNALS = {
    "euler": "euler",
    "reference": "reference",
    "reference_rates": "reference_rates",
    "angle_error": "angle_error",
    "rates": "rates",
    "torque": "torque",
    "torque_cmd": "torque_cmd",
    "rotor_rpm": "rotor_rpm",
    "disturbance": "disturbance_torque",
}
""":class:`Trajectory` field → the per-step ``info`` key it records."""


def desired_rates_of(policy: Any, observation: np.ndarray, state: Any) -> np.ndarray | None:
    """``policy.desired_rates(observation, state)`` as an (n, 3) float array, or None if the policy has none."""
    fn = getattr(policy, "desired_rates", None)
    if not callable(fn):
        return None
    value = fn(observation, state)
    return None if value is None else np.asarray(value, dtype=float).reshape(-1, 3)


def _trajectory(
    name: str,
    episode: int,
    seed: int,
    fp: str,
    dt: float,
    horizon: float,
    torque_scale,
    rec: dict[str, list],
    alphas: list | None,
    end: tuple[bool, bool, str],
    wall: float,
) -> Trajectory:
    arr = {k: np.asarray(v, dtype=float) for k, v in rec.items()}
    terminated, truncated, termination = end
    return Trajectory(
        policy=name,
        episode=episode,
        seed=int(seed),
        fingerprint=fp,
        dt=float(dt),
        horizon=float(horizon),
        **{k: arr[k] for k in (*INFO_SIGNALS, "time", "reward", "action")},
        desired_rates=None if alphas is None else np.asarray(alphas, dtype=float),
        torque_scale=np.asarray(torque_scale, dtype=float).copy(),
        terminated=bool(terminated),
        truncated=bool(truncated),
        termination=termination,
        wall_time_s=wall,
    )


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
    rec: dict[str, list] = {k: [] for k in (*INFO_SIGNALS, "time", "reward", "action")}
    alphas: list[np.ndarray | None] = []
    state, first = None, True
    while True:
        obs_b = np.asarray(obs)[None, :]
        action, state = policy.predict(obs_b, state=state, episode_start=np.array([first]), deterministic=deterministic)
        first = False
        action = np.asarray(action, dtype=np.float64).reshape(-1, 3)[0]
        alpha = desired_rates_of(policy, obs_b, state)
        alphas.append(None if alpha is None else alpha[0])
        obs, reward, terminated, truncated, info = env.step(action)
        for field_name, key in INFO_SIGNALS.items():
            rec[field_name].append(np.asarray(info[key], dtype=float))
        rec["time"].append(float(info["time"]))
        rec["reward"].append(float(reward))
        rec["action"].append(action)
        if terminated or truncated:
            break
    termination = str(info.get("termination", "time_limit" if truncated else ""))
    have_alpha = all(a is not None for a in alphas)
    return _trajectory(
        name,
        episode,
        seed,
        fp,
        base.dt,
        base.scenario.episode_seconds,
        base.torque_scale,
        rec,
        alphas if have_alpha else None,
        (terminated, truncated, termination),
        _time.perf_counter() - start,
    )


def rollout_batch(
    policy: Any,
    env: QuadAttitudeVectorEnv | None = None,
    seeds: Sequence[int] = (),
    *,
    scenario: Any = "default",
    name: str = "",
    episodes: Sequence[int] | None = None,
    deterministic: bool = True,
    **overrides: Any,
) -> list[Trajectory]:
    """One episode of ``policy`` per seed, all as one batch; the :class:`Trajectory` of each, in seed order.

    ``env`` is a :class:`QuadAttitudeVectorEnv` with ``num_envs == len(seeds)`` and autoreset disabled; without
    one, it is built from ``scenario`` and ``overrides`` as ``QuadAttitudeVectorEnv(len(seeds), scenario,
    autoreset_mode="DISABLED", **overrides)``. ``episodes`` are the episode indices recorded (default
    ``0..n-1``). The policy gets the batch of observations ``(n, obs_dim)`` and ``episode_start`` True on the
    first call; rows keep being predicted after they finish (a policy's rows are independent), but their
    records have stopped. ``wall_time_s`` of each record is the batch's wall time divided by ``n``.
    """
    seeds = [int(s) for s in seeds]
    n = len(seeds)
    if n == 0:
        raise ValueError("seeds must not be empty")
    if env is None:
        env = QuadAttitudeVectorEnv(n, scenario, autoreset_mode="DISABLED", **overrides)
    elif overrides:
        raise ValueError(f"overrides {sorted(overrides)} apply only when no env is given")
    if env.num_envs != n:
        raise ValueError(f"env has num_envs={env.num_envs}, but {n} seeds were given")
    if env.autoreset_mode.name != "DISABLED":
        raise ValueError(f"env must have autoreset disabled, got autoreset_mode={env.autoreset_mode.name}")
    episodes = list(range(n)) if episodes is None else [int(e) for e in episodes]
    start = _time.perf_counter()
    obs, info = env.reset(seed=seeds)
    fps = [str(f) for f in info.get("fingerprint", [""] * n)]
    steps: dict[str, list[np.ndarray]] = {k: [] for k in (*INFO_SIGNALS, "time", "reward", "action")}
    alphas: list[np.ndarray] | None = []
    length = np.zeros(n, dtype=np.int64)  # steps of each row's episode, set when it ends
    ends: list[tuple[bool, bool, str]] = [(False, False, "")] * n
    live = np.ones(n, dtype=bool)
    state, first = None, np.ones(n, dtype=bool)
    while live.any():
        action, state = policy.predict(obs, state=state, episode_start=first, deterministic=deterministic)
        first = np.zeros(n, dtype=bool)
        action = np.asarray(action, dtype=np.float64).reshape(n, 3)
        alpha = desired_rates_of(policy, obs, state)
        alphas = None if alpha is None or alphas is None else [*alphas, alpha]
        obs, reward, terminated, truncated, info = env.step(action)
        for f, key in INFO_SIGNALS.items():
            steps[f].append(np.array(info[key], dtype=float))
        steps["time"].append(np.array(info["time"], dtype=float))
        steps["reward"].append(np.array(reward, dtype=float))
        steps["action"].append(action)
        done = terminated | truncated
        ended = np.flatnonzero(done & live)
        termination = info.get("termination")
        for i in ended:
            why = str(termination[i]) if termination is not None and terminated[i] else ""
            ends[i] = (bool(terminated[i]), bool(truncated[i]), why or ("time_limit" if truncated[i] else ""))
        length[ended] = len(steps["time"])
        live[ended] = False
        if live.any() and done.any():  # finished rows get a fresh draw nobody reads, so the batch can step on
            obs, _ = env.reset(options={"reset_mask": done})
    stacked = {k: np.stack(v, axis=1) for k, v in steps.items()}  # (n, T, ...)
    alpha_rows = None if alphas is None else np.stack(alphas, axis=1)
    wall = (_time.perf_counter() - start) / n
    return [
        Trajectory(
            policy=name,
            episode=episodes[i],
            seed=seeds[i],
            fingerprint=fps[i],
            dt=float(env.dt),
            horizon=float(env.scenario.episode_seconds),
            **{k: v[i, : length[i]].copy() for k, v in stacked.items()},
            desired_rates=None if alpha_rows is None else alpha_rows[i, : length[i]].copy(),
            torque_scale=np.asarray(env.torque_scale, dtype=float).copy(),
            terminated=ends[i][0],
            truncated=ends[i][1],
            termination=ends[i][2],
            wall_time_s=wall,
        )
        for i in range(n)
    ]
