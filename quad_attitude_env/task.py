"""The attitude-tracking task on a batch of envs: reset, step, observation, reward, termination.

:class:`AttitudeTask` is stateless apart from the constants of its scenario; the envs own the arrays
(state, episode draws, step counters) and pass them in. Both :class:`~quad_attitude_env.env.QuadAttitudeEnv`
(N = 1) and the vector env call these methods, so the task exists once.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np

from . import dynamics as dyn
from . import kernel as kern
from . import models as mdl
from .disturbances import episode_ranges, noise_constants
from .dynamics import Plant
from .jit import BACKENDS, check_threads, default_backend, set_threads
from .scenarios import SPIN_LIMIT, Scenario

THREAD_ROWS = 64
"""Batches of at least this many rows are stepped (and started) across threads when ``num_threads > 1``;
smaller ones on the calling thread (starting the thread pool costs more than a few rows' work)."""

RATE_BOUND = 30.0
"""Bound of observed body and reference rates [rad/s]; observations are clipped to it (within the ±2000 °/s =
34.9 rad/s full scale of a typical MEMS gyro)."""

OBS_SLICES: dict[str, slice] = {name: kern.OBS.slice(name) for name in kern.OBS.names}
"""Named slices of the observation vector. ``angles`` measured (φ, θ, ψ) [rad]; ``rates`` measured
(p, q, r) [rad/s]; ``ref_angles`` reference Euler angles [rad]; ``ref_rates`` reference Euler-angle rates
[rad/s]; ``angle_error`` = ref − measured, wrapped to (−π, π] [rad]; ``prev_action`` the last applied
(clipped) normalized action; ``time`` elapsed time in the episode [s]. Declared once, as the kernel's
layout :data:`quad_attitude_env.kernel.OBS`."""
OBS_DIM = kern.OBS.width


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


@dataclass
class EnvArrays:
    """The per-env arrays of N envs: what the kernel reads and advances in place (row ``i`` is env ``i``)."""

    x: np.ndarray
    """(N, 11) physical state (quaternion, body rates [rad/s], rotor speeds [rpm])."""
    z: np.ndarray
    """(N, :attr:`AttitudeTask.filter_width`) filter state: gust and latency rings (layout
    :data:`~quad_attitude_env.kernel.FILTER`)."""
    prev: np.ndarray
    """(N, 3) previous (clipped) normalized action."""
    k: np.ndarray
    """(N,) int64 control steps taken in the episode."""
    key: np.ndarray
    """(N,) uint64 episode keys of the noise streams."""
    model: np.ndarray
    """(N, MODEL.width + reference width) per-episode constants (layout :data:`~quad_attitude_env.kernel.MODEL`)."""

    def copy(self) -> EnvArrays:
        return EnvArrays(*(np.array(getattr(self, f.name), order="C") for f in fields(self)))

    @property
    def nbytes(self) -> int:
        return sum(getattr(self, f.name).nbytes for f in fields(self))


class Episode(NamedTuple):
    """The per-episode constants of N episodes, decoded from their model rows (:meth:`AttitudeTask.episode`)."""

    reference: np.ndarray
    """(N, W) the reference's packed rows (:func:`~quad_attitude_env.references.evaluate_rows`)."""
    plant: Plant
    key: np.ndarray
    """(N,) uint64 episode key of the counter-based noise streams (:mod:`quad_attitude_env.noise`)."""
    sinusoid: np.ndarray
    """(N, 9) sinusoid torque amplitude [N·m] (3), angular frequency [rad/s] (3), phase [rad] (3) (the
    ``sinusoid_noise`` model's per-episode constants)."""
    sensor_bias: np.ndarray
    """(N, 6) constant error on measured (φ, θ, ψ) [rad] and (p, q, r) [rad/s]."""
    latency: np.ndarray
    """(N, 2) actuation and sensing delay [s] (whole physics substeps)."""


class StepResult(NamedTuple):
    state: EnvArrays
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


def termination_reason(nonfinite: bool, tilted: bool) -> str:
    """Why a terminated episode ended: ``"nonfinite"`` (a guard: the state stopped being finite), else
    ``"tilt"`` (|φ| or |θ| beyond the tilt limit), else ``"spin"`` (true body rate beyond :data:`SPIN_LIMIT`)."""
    return "nonfinite" if nonfinite else ("tilt" if tilted else "spin")


def split_outputs(out: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray]]:
    """``(reward, terminated, terms, info)`` views of a batch of kernel output rows ``out`` (N, OUT.width)."""
    v = kern.OUT.views(out)
    info: dict[str, np.ndarray] = {key: v[key] for key in INFO_KEYS}
    info["time"] = v["time"]
    info["nonfinite"] = v["nonfinite"] != 0.0
    info["tilted"] = v["tilted"] != 0.0
    info["spinning"] = v["spinning"] != 0.0
    terms = {key: v[f"reward_{key}"] for key in kern.REWARD_TERMS}
    return v["reward"], v["terminated"] != 0.0, terms, info


class AttitudeTask:
    """Scenario constants plus the batched task functions.

    The per-step work runs in one fused kernel (:func:`quad_attitude_env.kernel.env_step`) on the envs'
    :class:`EnvArrays`: :meth:`arrays` allocates them, :meth:`start` draws episodes into rows,
    :meth:`step_packed` and :meth:`observe_packed` run the kernel on rows in place; :meth:`step` is
    the same on a copy. ``backend`` is ``"numpy"`` or ``"numba"`` (default
    :func:`quad_attitude_env.jit.default_backend`); it may be reassigned. ``num_threads``: threads the numba
    backend spreads a batch of at least :data:`THREAD_ROWS` rows over (default None: all cores, see
    :func:`~quad_attitude_env.jit.max_threads`); results do not depend on it.
    """

    def __init__(self, scenario: Scenario, backend: str | None = None, num_threads: int | None = None):
        self.scenario = scenario
        p = scenario.params
        self.torque_scale = p.torque_limits
        """Torque [N·m] per unit of normalized action, (τx, τy, τz)."""
        self.n_steps = scenario.n_steps
        self.dt = scenario.dt
        self.obs_low, self.obs_high = observation_bounds(scenario.episode_seconds)
        self._tilt = np.deg2rad(scenario.max_tilt_deg)
        self.reference_width = scenario.reference.packed_width(scenario.episode_seconds)
        """Width of the reference's packed row."""
        self.constants = self._constants()
        """Scenario constants of the kernel (layout :data:`~quad_attitude_env.kernel.CONST`)."""
        self.backend = default_backend() if backend is None else backend
        self.num_threads = check_threads(num_threads)
        """Threads of a large batch's kernel call (numba backend)."""
        self._rows_cache = np.arange(1, dtype=np.int64)

    @property
    def backend(self) -> str:
        return self._backend

    @backend.setter
    def backend(self, name: str) -> None:
        if name not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {name!r}")
        self._backend = name
        self._kernels: kern.Drivers | None = None

    @property
    def kernels(self) -> kern.Drivers:
        """The backend's row drivers (numba compiles or loads its cache on first use)."""
        if self._kernels is None:
            self._kernels = mdl.drivers(self._backend, self.models)
        return self._kernels

    def _constants(self) -> np.ndarray:
        self.models: tuple[mdl.Model, ...] = tuple(mdl.REGISTRY.values())
        """The registered models this task composes (:mod:`quad_attitude_env.models`), fixed at construction."""
        s, p, r = self.scenario, self.scenario.params, self.scenario.reward
        noise = noise_constants(s.disturbances, s.dt)
        ranges = episode_ranges(s.disturbances, s.initial, p, s.physics_dt)
        max_act = int(np.floor(ranges["actuation_latency"][1] + 0.5))
        max_sense = int(np.floor(ranges["sensing_latency"][1] + 0.5))
        self.command_slots = max_act // s.substeps + 2
        """Actuation ring length [control steps]: enough for the scenario's largest actuation latency."""
        self.measurement_slots = max_sense // s.substeps + 1
        """Measurement ring length [control steps]: enough for the scenario's largest sensing latency."""
        rings = kern.FILTER.width + 4 * self.command_slots + 6 * self.measurement_slots
        self.filter_width = rings + sum(m.state.width for m in self.models)
        """Length of a filter-state row (the two rings, then the models' states)."""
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
            reward_weights=[getattr(r, name) for name in kern.REWARD_WEIGHTS],
            max_tilt=self._tilt,
            max_rate=SPIN_LIMIT,
            obs_low=self.obs_low,
            obs_high=self.obs_high,
            sensor_noise_on=float(np.any(noise["sensor_std"] != 0.0)),
            command_ring=kern.FILTER.width,
            command_slots=self.command_slots,
            measurement_ring=kern.FILTER.width + 4 * self.command_slots,
            measurement_slots=self.measurement_slots,
            **noise,
            **ranges,
        )[0]
        blocks, mo, zo = [c], kern.REFERENCE + self.reference_width, rings
        self.model_offsets: dict[str, int] = {}
        """Offset of each model's per-episode constants in a model row."""
        for m in self.models:
            blocks.append(np.concatenate(([mo, zo], m.constants_row(mdl.config_of(s.disturbances, m), s.dt))))
            self.model_offsets[m.name] = mo
            mo, zo = mo + m.episode.width, zo + m.state.width
        self._model_width = mo
        return np.concatenate(blocks)

    def rows(self, n: int) -> np.ndarray:
        """``arange(n)`` (int64), cached."""
        if self._rows_cache.shape[0] != n:
            self._rows_cache = np.arange(n, dtype=np.int64)
        return self._rows_cache

    # ---- per-env arrays and reset -----------------------------------------------------------------------
    @property
    def model_width(self) -> int:
        """Length of a model row (per-episode constants and the reference)."""
        return self._model_width

    def arrays(self, n: int) -> EnvArrays:
        """Zeroed :class:`EnvArrays` for ``n`` envs (start episodes before stepping)."""
        return EnvArrays(
            x=np.zeros((n, dyn.STATE_DIM)),
            z=np.zeros((n, self.filter_width)),
            prev=np.zeros((n, 3)),
            k=np.zeros(n, dtype=np.int64),
            key=np.zeros(n, dtype=np.uint64),
            model=np.zeros((n, self.model_width)),
        )

    def start(
        self,
        a: EnvArrays,
        rows: np.ndarray,
        rngs: Sequence[np.random.Generator],
        uniforms: np.ndarray,
        overrides: dict | None = None,
        obs: np.ndarray | None = None,
    ) -> None:
        """Start new episodes in env rows ``rows`` (int64) of ``a``, env ``rows[j]`` drawing only from
        ``rngs[j]``: its reference (:meth:`ReferenceConfig.sample_rows`), its episode key (64 raw bits of the bit
        generator) and :data:`~quad_attitude_env.kernel.UNIFORMS` uniforms (into ``uniforms[rows[j]]``, a
        scratch (N, UNIFORMS) array), in that order from each generator (the order is part of the reproducibility
        contract; the generators are distinct objects). The kernel maps them to the per-episode constants.
        ``overrides`` may set ``initial_angles`` [rad] and ``initial_rates`` [rad/s] (each broadcast to
        (len(rows), 3)) after the draw (the stream is unchanged). With ``obs`` (N, OBS_DIM) float32, the first
        observations are written to ``obs[rows]``."""
        cfg = self.scenario.reference
        r, seconds = kern.REFERENCE, self.scenario.episode_seconds
        model, key, w = a.model, a.key, self.reference_width
        rngs = list(rngs)
        if rows.shape[0] == 1:  # a single env's reset: drawn in place
            i = int(rows[0])
            cfg.sample_rows(rngs, seconds, model[i : i + 1, r : r + w], self._backend)
        else:
            model[rows, r : r + w] = cfg.sample_rows(rngs, seconds, backend=self._backend)
        for i, rng in zip(rows.tolist(), rngs):
            key[i] = rng.bit_generator.random_raw()
            rng.random(out=uniforms[i])
        d, c = self.kernels, self.constants
        if not overrides and obs is not None:
            if self._threaded(rows):
                d.begin_threads(rows, uniforms, key, c, a.x, a.z, a.prev, a.k, model, obs)
            else:
                d.begin(rows, uniforms, key, c, a.x, a.z, a.prev, a.k, model, obs)
            return
        d.start(rows, uniforms, key, c, a.x, a.z, a.prev, a.k, model)
        if overrides:
            unknown = set(overrides) - {"initial_angles", "initial_rates"}
            if unknown:
                raise ValueError(f"unknown reset option(s) {sorted(unknown)}; valid: initial_angles, initial_rates")
            n = rows.shape[0]
            if "initial_angles" in overrides:
                angles = np.broadcast_to(np.asarray(overrides["initial_angles"], dtype=float), (n, 3))
                a.x[rows, dyn.QUAT] = dyn.euler_to_quat(angles)
            if "initial_rates" in overrides:
                a.x[rows, dyn.RATES] = np.broadcast_to(np.asarray(overrides["initial_rates"], dtype=float), (n, 3))
        d.prime(rows, a.x, a.z, a.k, key, model, c)
        if obs is not None:
            d.observe(rows, a.x, a.z, a.prev, a.k, model, c, obs)

    def episode(self, a: EnvArrays, rows: np.ndarray | int) -> Episode:
        """The per-episode constants of env rows ``rows`` of ``a``, decoded from the model rows."""
        rows = np.atleast_1d(np.asarray(rows, dtype=np.int64))
        v = kern.MODEL.views(a.model[rows])
        p = self.scenario.params
        x, y, spin = p.rotor_geometry
        plant = Plant(v["inertia"], 1.0 / v["inv_motor_tau"], v["thrust_coef"], v["drag_coef"], x, y, spin)
        sinusoid = np.zeros((rows.shape[0], 9))
        if "sinusoid_noise" in self.model_offsets:
            at = self.model_offsets["sinusoid_noise"]
            sinusoid = a.model[rows, at : at + 9].copy()
        delays = np.stack((v["actuation_delay"], v["sensing_delay"]), axis=1) * self.scenario.physics_dt
        reference = a.model[rows, kern.REFERENCE : kern.REFERENCE + self.reference_width].copy()
        return Episode(reference, plant, a.key[rows].copy(), sinusoid, v["sensor_bias"], delays)

    # ---- kernel calls -----------------------------------------------------------------------------------
    def observe_packed(self, rows: np.ndarray, a: EnvArrays, obs: np.ndarray) -> None:
        """Write the observations of env rows ``rows`` (int64) into ``obs[rows]`` (float32)."""
        self.kernels.observe(rows, a.x, a.z, a.prev, a.k, a.model, self.constants, obs)

    def step_packed(self, rows: np.ndarray, a: EnvArrays, action: np.ndarray, out: np.ndarray, obs: np.ndarray) -> bool:
        """Step env rows ``rows`` (int64) of ``a`` in place: ``out[rows]`` (N, OUT.width) gets the outputs
        (:func:`split_outputs`) and ``obs[rows]`` the new observations. ``action`` (N, 3) float64 is clipped
        to [−1, 1] here. Returns False, changing nothing, if an action of those rows is not finite."""
        if self._threaded(rows):
            return self.kernels.step_threads(*self.step_arguments(rows, a, action), out, obs)
        return self.kernels.step(*self.step_arguments(rows, a, action), out, obs)

    def _threaded(self, rows: np.ndarray) -> bool:
        """Whether to spread ``rows`` over threads (and, if so, set numba's thread count for this call)."""
        if self.num_threads == 1 or rows.shape[0] < THREAD_ROWS or self._backend != "numba":
            return False
        set_threads(self.num_threads)
        return True

    def step_arguments(self, rows: np.ndarray, a: EnvArrays, action: np.ndarray) -> tuple:
        """The leading arguments of ``kernels.step`` for env rows ``rows`` of ``a`` and the action buffer
        ``action``: ``kernels.step(*args, out, obs)`` is :meth:`step_packed` (a caller stepping the same arrays
        every step builds them once)."""
        return rows, a.x, a.z, a.prev, action, a.k, a.key, a.model, self.constants

    def observe(self, a: EnvArrays) -> np.ndarray:
        """Observation (N, OBS_DIM) float32 of every env of ``a``."""
        obs = np.empty((a.x.shape[0], OBS_DIM), dtype=np.float32)
        self.observe_packed(self.rows(a.x.shape[0]), a, obs)
        return obs

    def step(self, a: EnvArrays, action: np.ndarray) -> StepResult:
        """One control step of every env of ``a`` under normalized ``action`` (N, 3); ``a`` is not modified
        (the new arrays are ``StepResult.state``)."""
        a = a.copy()
        n = a.x.shape[0]
        out = np.empty((n, kern.OUT.width))
        obs = np.empty((n, OBS_DIM), dtype=np.float32)
        act = np.ascontiguousarray(action, dtype=np.float64)
        if not self.step_packed(self.rows(n), a, act, out, obs):
            raise ValueError(f"action must be finite, got {action!r}")
        reward, terminated, terms, info = split_outputs(out)
        return StepResult(a, obs, reward, terminated, terms, info)


_SHA256 = hashlib.sha256()


def fingerprint(a: EnvArrays, i: int, airframe: str = "paper") -> str:
    """Short SHA-256 of the exogenous inputs of the episode in row ``i`` of ``a``, taken when it starts
    (``a.k[i] == 0``); equal fingerprints mean identical episodes.

    It hashes the episode key (which fixes every per-step noise value, :mod:`quad_attitude_env.noise`), the
    model row (every per-episode constant: plant draw, sinusoid torque, sensor biases, reference
    coefficients) and the initial state. The scenario's constants (noise strengths, timing) are not hashed:
    compare fingerprints within one scenario. An ``airframe`` other than ``"paper"`` is hashed too (the paper
    vehicle's fingerprints are those from before airframes existed)."""
    if a.k[i] != 0:
        raise ValueError(f"fingerprint of row {i} must be taken at the start of its episode, k = {a.k[i]}")
    h = _SHA256.copy()  # a copy of an empty hash: building one anew looks the digest up in OpenSSL each time
    h.update(a.key[i : i + 1])
    h.update(a.model[i])
    h.update(a.x[i])
    if airframe != "paper":
        h.update(airframe.encode())
    return h.hexdigest()[:16]


def validate_action(action, shape: tuple[int, ...]) -> np.ndarray:
    """Float64 copy of ``action`` clipped to [−1, 1]; raises ``ValueError`` on wrong shape or NaN/inf."""
    arr = np.asarray(action, dtype=np.float64)
    if arr.shape != shape:
        raise ValueError(f"action must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"action must be finite, got {arr!r}")
    return np.clip(arr, -1.0, 1.0)
