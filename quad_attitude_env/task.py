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


INFO_KEYS = (
    "euler",
    "rates",
    "quaternion",
    "reference",
    "reference_rates",
    "angle_error",
    "torque",
    "torque_cmd",
    "rotor_rpm",
    "rotor_rpm_cmd",
    "disturbance_torque",
)
"""Array-valued step-info keys, in :data:`~quad_attitude_env.dynamics.OUT_LAYOUT` order."""
FLAG_KEYS = ("nonfinite", "tilted")


def split_outputs(out: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray]]:
    """``(reward, terminated, terms, info)`` views of a batch of kernel output rows ``out`` (N, OUT_SIZE)."""
    lay = dyn.OUT_LAYOUT
    info: dict[str, np.ndarray] = {key: out[:, lay[key][0] : lay[key][1]] for key in INFO_KEYS}
    info["time"] = out[:, lay["time"][0]]
    info["nonfinite"] = out[:, lay["nonfinite"][0]] != 0.0
    info["tilted"] = out[:, lay["tilted"][0]] != 0.0
    terms = {key: out[:, lay[f"reward/{key}"][0]] for key in dyn.REWARD_TERMS}
    return out[:, lay["reward"][0]], out[:, lay["terminated"][0]] != 0.0, terms, info


def _check_steps(k: np.ndarray, last: int) -> None:
    """The compiled kernel does not bounds-check: refuse step indices outside the episode's draws."""
    if k.size and (k.min() < 0 or k.max() > last):
        raise ValueError(f"step index k must be in [0, {last}] for this episode, got [{k.min()}, {k.max()}]")


class AttitudeTask:
    """Scenario constants plus the batched task functions.

    The per-step work runs in one fused kernel (:func:`quad_attitude_env.dynamics.env_step`) on packed arrays;
    :meth:`step` and :meth:`observe` take the :class:`Episode` form, the envs keep the packed form between
    resets (:meth:`model`, :meth:`step_packed`, :meth:`observe_packed`). ``backend`` is ``"numpy"`` or
    ``"numba"`` (default :func:`quad_attitude_env.dynamics.default_backend`); it may be reassigned.
    """

    def __init__(self, scenario: Scenario, backend: str | None = None):
        self.scenario = scenario
        p = scenario.params
        self.torque_scale = p.torque_limits
        """Torque [N·m] per unit of normalized action, (τx, τy, τz)."""
        self.n_steps = scenario.n_steps
        self.dt = scenario.dt
        self.obs_low, self.obs_high = observation_bounds(scenario.episode_seconds)
        self._tilt = np.deg2rad(scenario.max_tilt_deg)
        self.n_components = scenario.reference.n_components
        self.constants = self._constants()
        """Scenario constants of the kernel (layout ``dynamics.C_*``)."""
        self.backend = dyn.default_backend() if backend is None else backend
        self._rows_cache = np.arange(1, dtype=np.int64)

    @property
    def backend(self) -> str:
        return self._backend

    @backend.setter
    def backend(self, name: str) -> None:
        if name not in dyn.BACKENDS:
            raise ValueError(f"backend must be one of {dyn.BACKENDS}, got {name!r}")
        self._backend = name
        self._kernels: tuple | None = None

    @property
    def kernels(self) -> tuple:
        """``(step_rows, observe_rows)`` of the backend (numba compiles or loads its cache on first use)."""
        if self._kernels is None:
            self._kernels = dyn.kernels(self._backend)
        return self._kernels

    def _constants(self) -> np.ndarray:
        s, p, r = self.scenario, self.scenario.params, self.scenario.reward
        c = np.zeros(dyn.C_SIZE)
        c[dyn.C_TSCALE : dyn.C_TSCALE + 3] = self.torque_scale
        c[dyn.C_AINV : dyn.C_AINV + 16] = np.asarray(p.allocation_inverse, dtype=float).ravel()
        c[dyn.C_THRUST] = p.hover_thrust
        c[dyn.C_N2MIN], c[dyn.C_N2MAX] = p.rpm_min**2, p.rpm_max**2
        c[dyn.C_PDT], c[dyn.C_SUBSTEPS], c[dyn.C_DT] = s.physics_dt, s.substeps, s.dt
        c[dyn.C_GEO : dyn.C_GEO + 12] = np.concatenate(p.rotor_geometry)
        c[dyn.C_ALIVE], c[dyn.C_ANGLE_SCALE], c[dyn.C_RATE_W] = r.alive, r.angle_scale, r.rate_weight
        c[dyn.C_EFFORT_W], c[dyn.C_SMOOTH_W], c[dyn.C_CRASH] = r.effort_weight, r.smoothness_weight, r.crash_penalty
        c[dyn.C_TILT] = self._tilt
        c[dyn.C_OBS_LOW : dyn.C_OBS_LOW + OBS_DIM] = self.obs_low
        c[dyn.C_OBS_HIGH : dyn.C_OBS_HIGH + OBS_DIM] = self.obs_high
        c[dyn.C_K] = self.n_components
        return c

    def rows(self, n: int) -> np.ndarray:
        """``arange(n)`` (int64), cached."""
        if self._rows_cache.shape[0] != n:
            self._rows_cache = np.arange(n, dtype=np.int64)
        return self._rows_cache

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

    def model(self, episode: Episode) -> np.ndarray:
        """Packed per-env plant and reference (N, 12 + 9K) float64 (layout ``dynamics.M_PLANT``)."""
        pl, ref = episode.plant, episode.reference
        n = pl.inertia.shape[0]
        if ref.amplitude.shape[2] != self.n_components:
            raise ValueError(f"episode has {ref.amplitude.shape[2]} reference components, task {self.n_components}")
        return np.ascontiguousarray(
            np.concatenate(
                (
                    pl.inertia,
                    np.reshape(pl.motor_tau, (n, 1)),
                    pl.thrust_coef,
                    pl.drag_coef,
                    ref.amplitude.reshape(n, -1),
                    ref.omega.reshape(n, -1),
                    ref.phase.reshape(n, -1),
                ),
                axis=1,
                dtype=np.float64,
            )
        )

    # ---- observation ------------------------------------------------------------------------------------
    def observe(self, x: np.ndarray, episode: Episode, k: np.ndarray, prev_action: np.ndarray) -> np.ndarray:
        """Observation (N, OBS_DIM) float32 after ``k`` (N,) control steps."""
        n = x.shape[0]
        k = np.ascontiguousarray(np.broadcast_to(k, (n,)), dtype=np.int64)
        _check_steps(k, episode.sensor.shape[1] - 1)
        obs = np.empty((n, OBS_DIM), dtype=np.float32)
        self.observe_packed(
            self.rows(n),
            np.ascontiguousarray(x, dtype=np.float64),
            np.ascontiguousarray(np.broadcast_to(prev_action, (n, 3)), dtype=np.float64),
            k,
            self.model(episode),
            np.ascontiguousarray(episode.sensor, dtype=np.float32),
            obs,
        )
        return obs

    def observe_packed(self, rows, x, prev_action, k, model, sensor, obs) -> None:
        """Write the observations of env rows ``rows`` into ``obs[rows]`` (packed arrays, see :meth:`model`)."""
        self.kernels[1](rows, x, prev_action, k, model, sensor, self.constants, obs)

    # ---- step -------------------------------------------------------------------------------------------
    def step(
        self, x: np.ndarray, action: np.ndarray, prev_action: np.ndarray, episode: Episode, k: np.ndarray
    ) -> StepResult:
        """Apply normalized ``action`` (N, 3), already validated and clipped, for one control step from
        step index ``k`` (N,). Returns the new state, the observation at ``k + 1`` and reward terms.
        The inputs are not modified."""
        n = x.shape[0]
        x = np.array(x, dtype=np.float64, order="C")
        prev = np.array(np.broadcast_to(prev_action, (n, 3)), dtype=np.float64, order="C")
        k = np.array(np.broadcast_to(k, (n,)), dtype=np.int64)
        _check_steps(k, episode.sensor.shape[1] - 2)
        out = np.empty((n, dyn.OUT_SIZE))
        obs = np.empty((n, OBS_DIM), dtype=np.float32)
        act = np.ascontiguousarray(action, dtype=np.float64)
        torque = np.ascontiguousarray(episode.torque, dtype=np.float32)
        sensor = np.ascontiguousarray(episode.sensor, dtype=np.float32)
        if not self.step_packed(self.rows(n), x, prev, act, k, self.model(episode), torque, sensor, out, obs):
            raise ValueError(f"action must be finite, got {action!r}")
        reward, terminated, terms, info = split_outputs(out)
        return StepResult(x, obs, reward, terminated, terms, info)

    def step_packed(self, rows, x, prev_action, action, k, model, torque, sensor, out, obs) -> bool:
        """Step env rows ``rows`` (int64) in place on packed arrays: ``x`` (N, 11), ``prev_action`` (N, 3)
        and ``k`` (N,) are updated, ``out[rows]`` (N, OUT_SIZE) gets the outputs (:func:`split_outputs`) and
        ``obs[rows]`` the new observations. ``action`` (N, 3) float64 is clipped to [−1, 1] here. Returns
        False, changing nothing, if an action of those rows is not finite."""
        return self.kernels[0](rows, x, prev_action, action, k, model, torque, sensor, self.constants, out, obs)


def validate_action(action, shape: tuple[int, ...]) -> np.ndarray:
    """Float64 copy of ``action`` clipped to [−1, 1]; raises ``ValueError`` on wrong shape or NaN/inf."""
    arr = np.asarray(action, dtype=np.float64)
    if arr.shape != shape:
        raise ValueError(f"action must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"action must be finite, got {arr!r}")
    return np.clip(arr, -1.0, 1.0)
