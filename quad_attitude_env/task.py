"""The attitude-tracking task on a batch of envs: reset, step, observation, reward, termination.

:class:`AttitudeTask` is stateless apart from the constants of its scenario; the envs own the arrays
(state, episode draws, step counters) and pass them in. Both :class:`~quad_attitude_env.env.QuadAttitudeEnv`
(N = 1) and the vector env call these methods, so the task exists once.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from . import dynamics as dyn
from .disturbances import Episode, sample_episodes
from .references import evaluate as evaluate_reference
from .scenarios import Scenario

RATE_BOUND = 30.0
"""Bound of observed body and reference rates [rad/s]; observations are clipped to it."""

OBS_SLICES: dict[str, slice] = {
    "angles": slice(0, 3),
    "rates": slice(3, 6),
    "ref_angles": slice(6, 9),
    "ref_rates": slice(9, 12),
    "angle_error": slice(12, 15),
    "prev_action": slice(15, 18),
    "time": slice(18, 19),
}
"""Named slices of the observation vector. ``angles`` measured (φ, θ, ψ) [rad]; ``rates`` measured
(p, q, r) [rad/s]; ``ref_angles`` reference Euler angles [rad]; ``ref_rates`` reference Euler-angle rates
[rad/s]; ``angle_error`` = ref − measured, wrapped to (−π, π] [rad]; ``prev_action`` the last applied
(clipped) normalized action; ``time`` elapsed time in the episode [s]."""
OBS_DIM = 19


def observation_bounds(episode_seconds: float) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds of the observation (float32)."""
    high = np.empty(OBS_DIM, dtype=np.float32)
    high[OBS_SLICES["angles"]] = np.pi
    high[OBS_SLICES["rates"]] = RATE_BOUND
    high[OBS_SLICES["ref_angles"]] = np.pi
    high[OBS_SLICES["ref_rates"]] = RATE_BOUND
    high[OBS_SLICES["angle_error"]] = np.pi
    high[OBS_SLICES["prev_action"]] = 1.0
    low = -high
    low[OBS_SLICES["time"]], high[OBS_SLICES["time"]] = 0.0, episode_seconds
    return low, high


class StepResult(NamedTuple):
    state: np.ndarray
    obs: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    terms: dict[str, np.ndarray]
    info: dict[str, np.ndarray]


class AttitudeTask:
    """Scenario constants plus the batched task functions."""

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        p = scenario.params
        self.torque_scale = p.torque_limits
        """Torque [N·m] per unit of normalized action, (τx, τy, τz)."""
        self.n_steps = scenario.n_steps
        self.dt = scenario.dt
        self.obs_low, self.obs_high = observation_bounds(scenario.episode_seconds)
        self._tilt = np.deg2rad(scenario.max_tilt_deg)

    # ---- reset ------------------------------------------------------------------------------------------
    def sample(self, rngs: Sequence[np.random.Generator], overrides: dict | None = None) -> tuple[np.ndarray, Episode]:
        """Draw episodes and their initial states. ``overrides`` may set ``initial_angles`` [rad] and
        ``initial_rates`` [rad/s] (each broadcast to (N, 3)) after the draw (the random stream is unchanged)."""
        s = self.scenario
        episode = sample_episodes(rngs, s.reference, s.initial, s.disturbances, s.params, self.n_steps + 1, self.dt)
        n = len(rngs)
        if overrides:
            unknown = set(overrides) - {"initial_angles", "initial_rates"}
            if unknown:
                raise ValueError(f"unknown reset option(s) {sorted(unknown)}; valid: initial_angles, initial_rates")
            if "initial_angles" in overrides:
                angles = np.broadcast_to(np.asarray(overrides["initial_angles"], dtype=float), (n, 3)).copy()
                episode = episode._replace(initial_euler=angles)
            if "initial_rates" in overrides:
                rates = np.broadcast_to(np.asarray(overrides["initial_rates"], dtype=float), (n, 3)).copy()
                episode = episode._replace(initial_rates=rates)
        x = np.empty((n, dyn.STATE_DIM))
        x[:, dyn.QUAT] = dyn.euler_to_quat(episode.initial_euler)
        x[:, dyn.RATES] = episode.initial_rates
        x[:, dyn.ROTORS] = s.params.hover_rpm
        return x, episode

    # ---- observation ------------------------------------------------------------------------------------
    def observe(self, x: np.ndarray, episode: Episode, k: np.ndarray, prev_action: np.ndarray) -> np.ndarray:
        """Observation (N, OBS_DIM) float32 after ``k`` (N,) control steps."""
        rows = np.arange(x.shape[0])
        noise = episode.sensor[rows, k]
        angles = dyn.wrap_angle(dyn.quat_to_euler(x[:, dyn.QUAT]) + noise[:, :3])
        rates = x[:, dyn.RATES] + noise[:, 3:]
        ref, ref_rate = evaluate_reference(episode.reference, k * self.dt)
        error = dyn.wrap_angle(ref - angles)
        time = (k * self.dt)[:, None]
        obs = np.concatenate((angles, rates, dyn.wrap_angle(ref), ref_rate, error, prev_action, time), axis=1)
        return np.clip(obs, self.obs_low, self.obs_high).astype(np.float32)

    # ---- step -------------------------------------------------------------------------------------------
    def step(
        self, x: np.ndarray, action: np.ndarray, prev_action: np.ndarray, episode: Episode, k: np.ndarray
    ) -> StepResult:
        """Apply normalized ``action`` (N, 3), already validated and clipped, for one control step from
        step index ``k`` (N,). Returns the new state, the observation at ``k + 1`` and reward terms."""
        s, p = self.scenario, self.scenario.params
        rows = np.arange(x.shape[0])
        torque_cmd = action * self.torque_scale
        n_cmd = dyn.mix(torque_cmd, p.hover_thrust, p.allocation_inverse, p.rpm_min, p.rpm_max)
        tau_d = episode.torque[rows, k].astype(float)
        x = dyn.rk4_step(x, n_cmd, tau_d, episode.plant, s.physics_dt, s.substeps)
        k1 = k + 1

        euler = dyn.quat_to_euler(x[:, dyn.QUAT])
        ref, ref_rate = evaluate_reference(episode.reference, k1 * self.dt)
        err = dyn.wrap_angle(ref - euler)
        rate_err = dyn.euler_rates_to_body_rates(euler, ref_rate) - x[:, dyn.RATES]
        finite = np.all(np.isfinite(x), axis=1)
        tilted = np.any(np.abs(euler[:, :2]) > self._tilt, axis=1)
        terminated = ~finite | tilted

        r = s.reward
        terms = {
            "alive": np.full(x.shape[0], r.alive),
            "tracking": -np.abs(err).sum(axis=1) / r.angle_scale,
            "rate": -r.rate_weight * np.abs(rate_err).sum(axis=1),
            "effort": -r.effort_weight * (action * action).sum(axis=1),
            "smoothness": -r.smoothness_weight * ((action - prev_action) ** 2).sum(axis=1),
            "crash": np.where(terminated, -r.crash_penalty, 0.0),
        }
        reward = sum(terms.values())
        reward = np.where(finite, reward, -r.crash_penalty)
        if not finite.all():  # keep the arrays finite for the observation; the episode is over anyway
            x = np.where(finite[:, None], x, 0.0)
            x[~finite, 0] = 1.0
            euler = np.where(finite[:, None], euler, 0.0)
        obs = self.observe(x, episode, k1, action)
        _, torque = dyn.rotor_wrench(x[:, dyn.ROTORS], episode.plant)
        info = {
            "euler": euler,
            "rates": x[:, dyn.RATES].copy(),
            "quaternion": x[:, dyn.QUAT].copy(),
            "reference": ref,
            "reference_rates": ref_rate,
            "angle_error": err,
            "torque": torque,
            "torque_cmd": torque_cmd,
            "rotor_rpm": x[:, dyn.ROTORS].copy(),
            "rotor_rpm_cmd": n_cmd,
            "disturbance_torque": tau_d,
            "time": k1 * self.dt,
            "nonfinite": ~finite,
            "tilted": tilted,
        }
        return StepResult(x, obs, reward, terminated, terms, info)


def validate_action(action, shape: tuple[int, ...]) -> np.ndarray:
    """Float64 copy of ``action`` clipped to [−1, 1]; raises ``ValueError`` on wrong shape or NaN/inf."""
    arr = np.asarray(action, dtype=np.float64)
    if arr.shape != shape:
        raise ValueError(f"action must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"action must be finite, got {arr!r}")
    return np.clip(arr, -1.0, 1.0)
