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
from . import kernel as kern
from .disturbances import Episode, sample_episodes
from .jit import BACKENDS, default_backend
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
"""Array-valued step-info keys (fields of the kernel's output layout :data:`~quad_attitude_env.kernel.OUT`)."""


def split_outputs(out: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray]]:
    """``(reward, terminated, terms, info)`` views of a batch of kernel output rows ``out`` (N, OUT.width)."""
    v = kern.OUT.views(out)
    info: dict[str, np.ndarray] = {key: v[key] for key in INFO_KEYS}
    info["time"] = v["time"]
    info["nonfinite"] = v["nonfinite"] != 0.0
    info["tilted"] = v["tilted"] != 0.0
    terms = {key: v[f"reward_{key}"] for key in kern.REWARD_TERMS}
    return v["reward"], v["terminated"] != 0.0, terms, info


def _check_steps(k: np.ndarray, last: int) -> None:
    """The compiled kernel does not bounds-check: refuse step indices outside the episode's draws."""
    if k.size and (k.min() < 0 or k.max() > last):
        raise ValueError(f"step index k must be in [0, {last}] for this episode, got [{k.min()}, {k.max()}]")


class AttitudeTask:
    """Scenario constants plus the batched task functions.

    The per-step work runs in one fused kernel (:func:`quad_attitude_env.kernel.env_step`) on packed arrays;
    :meth:`step` and :meth:`observe` take the :class:`Episode` form, the envs keep the packed form between
    resets (:meth:`model`, :meth:`step_packed`, :meth:`observe_packed`). ``backend`` is ``"numpy"`` or
    ``"numba"`` (default :func:`quad_attitude_env.jit.default_backend`); it may be reassigned.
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
        """Scenario constants of the kernel (layout :data:`~quad_attitude_env.kernel.CONST`)."""
        self.backend = default_backend() if backend is None else backend
        self._rows_cache = np.arange(1, dtype=np.int64)

    @property
    def backend(self) -> str:
        return self._backend

    @backend.setter
    def backend(self, name: str) -> None:
        if name not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {name!r}")
        self._backend = name
        self._kernels: tuple | None = None

    @property
    def kernels(self) -> tuple:
        """``(step_rows, observe_rows)`` of the backend (numba compiles or loads its cache on first use)."""
        if self._kernels is None:
            self._kernels = kern.kernels(self._backend)
        return self._kernels

    def _constants(self) -> np.ndarray:
        s, p, r = self.scenario, self.scenario.params, self.scenario.reward
        c = kern.CONST.pack(
            1,
            torque_scale=self.torque_scale,
            allocation_inverse=np.asarray(p.allocation_inverse, dtype=float).ravel(),
            thrust=p.hover_thrust,
            n2_min=p.rpm_min**2,
            n2_max=p.rpm_max**2,
            physics_dt=s.physics_dt,
            substeps=s.substeps,
            dt=s.dt,
            rotor_geometry=np.concatenate(p.rotor_geometry),
            alive=r.alive,
            angle_scale=r.angle_scale,
            rate_weight=r.rate_weight,
            effort_weight=r.effort_weight,
            smoothness_weight=r.smoothness_weight,
            crash_penalty=r.crash_penalty,
            max_tilt=self._tilt,
            obs_low=self.obs_low,
            obs_high=self.obs_high,
            ref_components=self.n_components,
        )[0]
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
        """Packed per-env plant and reference (N, REFERENCE + 9K) float64 (layout
        :data:`~quad_attitude_env.kernel.MODEL`)."""
        pl, ref = episode.plant, episode.reference
        n = pl.inertia.shape[0]
        if ref.amplitude.shape[2] != self.n_components:
            raise ValueError(f"episode has {ref.amplitude.shape[2]} reference components, task {self.n_components}")
        plant = kern.MODEL.pack(
            n, inertia=pl.inertia, motor_tau=pl.motor_tau, thrust_coef=pl.thrust_coef, drag_coef=pl.drag_coef
        )
        coefficients = (ref.amplitude.reshape(n, -1), ref.omega.reshape(n, -1), ref.phase.reshape(n, -1))
        return np.ascontiguousarray(np.concatenate((plant, *coefficients), axis=1, dtype=np.float64))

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
        out = np.empty((n, kern.OUT.width))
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
        and ``k`` (N,) are updated, ``out[rows]`` (N, OUT.width) gets the outputs (:func:`split_outputs`) and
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
