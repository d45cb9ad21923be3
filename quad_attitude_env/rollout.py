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
    observation at ``k·dt`` and held over the step. A signal the rollout did not record (its ``record``
    argument) is None."""

    policy: str
    episode: int
    seed: int
    fingerprint: str
    dt: float
    horizon: float
    """Full episode length [s] (the time limit), used to censor settling times."""
    time: np.ndarray
    """(T,) [s]."""
    euler: np.ndarray | None
    """(T, 3) true (φ, θ, ψ) [rad]."""
    reference: np.ndarray | None
    """(T, 3) reference angles [rad]."""
    reference_rates: np.ndarray | None
    """(T, 3) reference Euler-angle rates [rad/s]."""
    angle_error: np.ndarray | None
    """(T, 3) wrapped reference − true angles [rad]."""
    rates: np.ndarray | None
    """(T, 3) true body rates (p, q, r) [rad/s]."""
    torque: np.ndarray | None
    """(T, 3) torque produced by the rotors [N·m]."""
    torque_cmd: np.ndarray | None
    """(T, 3) commanded torque = clipped action · torque_scale [N·m]."""
    action: np.ndarray | None
    """(T, 3) normalized action returned by the policy (before the env's clipping)."""
    rotor_rpm: np.ndarray | None
    """(T, 4) rotor speeds [rpm]."""
    disturbance: np.ndarray | None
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
        if self.euler is None or self.reference_rates is None:
            raise ValueError("rate_error: no desired rates, and euler/reference_rates were not recorded")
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
SIGNALS = (*INFO_SIGNALS, "action")
"""The per-step :class:`Trajectory` fields a rollout can record (``time``, ``reward`` and the policy's
``desired_rates`` are always recorded)."""
METRIC_SIGNALS = ("angle_error", "reference", "rates", "torque_cmd")
"""The signals :func:`quad_attitude_env.metrics.episode_metrics` reads from every trajectory."""
REFERENCE_RATE_SIGNALS = ("euler", "reference_rates")
"""The signals the metrics read in addition when the policy exposes no desired rates (the rate error is then
taken against the reference body rates)."""
METRICS = "metrics"
"""``record=METRICS``: record only what the metrics need (:data:`METRIC_SIGNALS`, plus
:data:`REFERENCE_RATE_SIGNALS` for a policy without desired rates)."""


def desired_rates_of(policy: Any, observation: np.ndarray, state: Any) -> np.ndarray | None:
    """``policy.desired_rates(observation, state)`` as an (n, 3) float array, or None if the policy has none."""
    fn = getattr(policy, "desired_rates", None)
    if not callable(fn):
        return None
    value = fn(observation, state)
    return None if value is None else np.asarray(value, dtype=float).reshape(-1, 3)


def _check_record(record: Sequence[str] | str | None) -> None:
    if record is None or record == METRICS:
        return
    unknown = sorted(set(record) - set(SIGNALS)) if not isinstance(record, str) else [record]
    if unknown:
        raise ValueError(f"record: unknown signals {unknown}; valid: {list(SIGNALS)} or {METRICS!r}")


def _signals(record: Sequence[str] | str | None, has_desired_rates: bool) -> tuple[str, ...]:
    """The :data:`SIGNALS` a rollout records for ``record`` (see :func:`rollout`)."""
    if record is None:
        return SIGNALS
    if record == METRICS:
        record = METRIC_SIGNALS if has_desired_rates else (*METRIC_SIGNALS, *REFERENCE_RATE_SIGNALS)
    return tuple(f for f in SIGNALS if f in record)


class _Recorder:
    """The per-step records of ``n`` rows in float64 arrays of shape (n, capacity, ...), allocated at the first
    step from the shapes written (with ``batched``, each value has a leading row axis; else it is one row's),
    doubled in capacity when full. Row ``i``'s first ``length`` steps are :meth:`row` (views, no copies)."""

    def __init__(self, n: int, capacity: int, batched: bool):
        self.n, self.capacity, self.batched, self.steps = n, max(1, int(capacity)), batched, 0
        self.arrays: dict[str, np.ndarray] = {}

    def write(self, values: dict[str, Any]) -> None:
        """Append one step of every field; a field that is None at the first step, or at any later step, is
        not recorded (its record would be incomplete)."""
        k = self.steps
        if k == 0:
            for field_name, value in values.items():
                if value is not None:
                    shape = np.shape(value)[1:] if self.batched else np.shape(value)
                    self.arrays[field_name] = np.empty((self.n, self.capacity, *shape))
        elif k == self.capacity:
            self.arrays = {f: np.concatenate((a, np.empty_like(a)), axis=1) for f, a in self.arrays.items()}
            self.capacity *= 2
        for field_name, buf in list(self.arrays.items()):
            value = values[field_name]
            if value is None:
                del self.arrays[field_name]
            else:
                buf[:, k] = value
        self.steps = k + 1

    def row(self, i: int, length: int) -> dict[str, np.ndarray]:
        """Field → the first ``length`` steps of row ``i``."""
        return {field_name: buf[i, :length] for field_name, buf in self.arrays.items()}


def _trajectory(
    name: str,
    episode: int,
    seed: int,
    fingerprint: str,
    env: Any,
    signals: dict[str, np.ndarray],
    end: tuple[bool, bool, str],
    wall: float,
) -> Trajectory:
    """The :class:`Trajectory` of one episode from its recorded ``signals`` (unrecorded fields are None)."""
    terminated, truncated, termination = end
    return Trajectory(
        policy=name,
        episode=int(episode),
        seed=int(seed),
        fingerprint=fingerprint,
        dt=float(env.dt),
        horizon=float(env.scenario.episode_seconds),
        **{f: signals.get(f) for f in (*SIGNALS, "time", "reward", "desired_rates")},
        torque_scale=np.asarray(env.torque_scale, dtype=float).copy(),
        terminated=bool(terminated),
        truncated=bool(truncated),
        termination=termination,
        wall_time_s=wall,
    )


def _capacity(env: Any) -> int:
    """Steps of a full-length episode of ``env`` (the records' initial capacity)."""
    return int(np.ceil(env.scenario.episode_seconds / env.dt - 1e-9))


def rollout(
    policy: Any,
    env: QuadAttitudeEnv,
    seed: int,
    *,
    name: str = "",
    episode: int = 0,
    deterministic: bool = True,
    reset_options: dict | None = None,
    record: Sequence[str] | str | None = None,
) -> Trajectory:
    """Run one episode of ``policy`` on ``env`` reset with ``seed``; return its :class:`Trajectory`.

    The policy sees the SB3 vec-env convention: a batch of one observation ``(1, obs_dim)`` and
    ``episode_start = [True]`` on the first call, ``[False]`` after; its ``state`` is carried between calls.
    ``record`` names the :data:`SIGNALS` kept (default all), or is :data:`METRICS` (only what
    :func:`~quad_attitude_env.metrics.episode_metrics` reads); the others are None in the trajectory.
    """
    _check_record(record)
    start = _time.perf_counter()
    obs, info = env.reset(seed=seed, options=reset_options)
    fp = str(info.get("fingerprint", ""))
    base = env.unwrapped
    rec = _Recorder(1, _capacity(base), batched=False)
    state, signals = None, None
    while True:
        obs_b = np.asarray(obs)[None, :]
        first = np.array([signals is None])
        action, state = policy.predict(obs_b, state=state, episode_start=first, deterministic=deterministic)
        action = np.asarray(action, dtype=np.float64).reshape(-1, 3)[0]
        alpha = desired_rates_of(policy, obs_b, state)
        signals = _signals(record, alpha is not None) if signals is None else signals
        obs, reward, terminated, truncated, info = env.step(action)
        values = {f: action if f == "action" else info[INFO_SIGNALS[f]] for f in signals}
        alpha = None if alpha is None else alpha[0]
        rec.write({**values, "time": info["time"], "reward": reward, "desired_rates": alpha})
        if terminated or truncated:
            break
    termination = str(info.get("termination", "time_limit" if truncated else ""))
    end = (terminated, truncated, termination)
    return _trajectory(name, episode, seed, fp, base, rec.row(0, rec.steps), end, _time.perf_counter() - start)


def rollout_batch(
    policy: Any,
    env: QuadAttitudeVectorEnv | None = None,
    seeds: Sequence[int] = (),
    *,
    scenario: Any = "default",
    name: str = "",
    episodes: Sequence[int] | None = None,
    deterministic: bool = True,
    record: Sequence[str] | str | None = None,
    **overrides: Any,
) -> list[Trajectory]:
    """One episode of ``policy`` per seed, all as one batch; the :class:`Trajectory` of each, in seed order.

    ``env`` is a :class:`QuadAttitudeVectorEnv` with ``num_envs == len(seeds)`` and autoreset disabled; without
    one, it is built from ``scenario`` and ``overrides`` as ``QuadAttitudeVectorEnv(len(seeds), scenario,
    autoreset_mode="DISABLED", **overrides)``. ``episodes`` are the episode indices recorded (default
    ``0..n-1``); ``record`` as for :func:`rollout`. The policy gets the batch of observations ``(n, obs_dim)``
    and ``episode_start`` True on the first call; rows keep being predicted after they finish (a policy's rows
    are independent), but their records have stopped. The records are preallocated ``(n, T, ...)`` float64
    arrays (``8 · n · T`` bytes per recorded number per step) and each trajectory's arrays are views of row
    ``i``. ``wall_time_s`` of each record is the batch's wall time divided by ``n``.
    """
    seeds = [int(s) for s in seeds]
    n = len(seeds)
    if n == 0:
        raise ValueError("seeds must not be empty")
    _check_record(record)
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
    rec = _Recorder(n, _capacity(env), batched=True)
    length = np.zeros(n, dtype=np.int64)  # steps of each row's episode, set when it ends
    ends: list[tuple[bool, bool, str]] = [(False, False, "")] * n
    live = np.ones(n, dtype=bool)
    state, first, signals = None, np.ones(n, dtype=bool), None
    while True:
        action, state = policy.predict(obs, state=state, episode_start=first, deterministic=deterministic)
        first = np.zeros(n, dtype=bool)
        action = np.asarray(action, dtype=np.float64).reshape(n, 3)
        alpha = desired_rates_of(policy, obs, state)
        signals = _signals(record, alpha is not None) if signals is None else signals
        obs, reward, terminated, truncated, info = env.step(action)
        values = {f: action if f == "action" else info[INFO_SIGNALS[f]] for f in signals}
        rec.write({**values, "time": info["time"], "reward": reward, "desired_rates": alpha})
        done = terminated | truncated
        ended = np.flatnonzero(done & live)
        if ended.size:
            termination = info.get("termination")
            for i in ended:
                why = str(termination[i]) if termination is not None and terminated[i] else ""
                ends[i] = (bool(terminated[i]), bool(truncated[i]), why or ("time_limit" if truncated[i] else ""))
            length[ended] = rec.steps
            live[ended] = False
            if not live.any():
                break
        if done.any():  # finished rows get a fresh draw nobody reads, so the batch can step on
            obs, _ = env.reset(options={"reset_mask": done})
    wall = (_time.perf_counter() - start) / n
    return [
        _trajectory(name, episodes[i], seeds[i], fps[i], env, rec.row(i, length[i]), ends[i], wall) for i in range(n)
    ]
