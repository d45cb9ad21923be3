"""Disturbance models and the per-episode draw of every exogenous input.

At reset, :func:`sample_episodes` draws from the env's ``np_random`` only the *per-episode constants* —
reference coefficients, initial state, plant parameters, sinusoid amplitudes/frequencies/phases, sensor
biases — and the 64-bit *episode key*. The per-step noise (disturbance white noise, gust drive, sensor noise)
is a pure function of (key, step, channel), computed inside the kernel by the counter-based generator of
:mod:`quad_attitude_env.noise`; the gust's Gauss–Markov state advances in the kernel. So a policy can never
change the random stream, and two policies reset with the same seed see exactly the same exogenous inputs
(see :func:`fingerprint`).

Each model has an ``enabled`` switch and strength parameters; ``DisturbanceConfig`` groups them.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, NamedTuple

import numpy as np

from .dynamics import Plant, plant_from_params
from .params import QuadParams, replace_validated
from .references import Reference, ReferenceConfig
from .references import evaluate as evaluate_reference


def _check_nonneg(name: str, values: Any) -> None:
    arr = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ValueError(f"{name} must be finite and >= 0, got {values!r}")


@dataclass(frozen=True)
class SinusoidNoiseTorque:
    """The paper's "sinusoidal signals and random noise": ``τ_d,j = A_j·sin(ω_j·t + φ_j) + w_j``,
    ``w_j ~ N(0, noise_std_j²)`` white, one value per control step.

    With ``randomize=False`` amplitude, frequency and phase are exactly ``amplitude``, ``frequency`` and
    ``phase``; with ``randomize=True`` the amplitude is uniform in [0, amplitude], the frequency uniform in
    [0.5, 1.5]·frequency and the phase uniform.
    """

    enabled: bool = True
    amplitude: tuple[float, float, float] = (0.01, 0.01, 0.004)
    """Sinusoid amplitude per axis [N·m]."""
    frequency: tuple[float, float, float] = (1.0, 1.3, 0.7)
    """Sinusoid angular frequency per axis [rad/s]."""
    phase: tuple[float, float, float] = (0.0, 0.5, 1.0)
    """Sinusoid phase per axis [rad] (used when not randomized)."""
    noise_std: tuple[float, float, float] = (0.002, 0.002, 0.001)
    """White-noise standard deviation per axis and control step [N·m]."""
    randomize: bool = True

    def __post_init__(self) -> None:
        for name in ("amplitude", "frequency", "noise_std"):
            _check_nonneg(f"sinusoid_noise.{name}", getattr(self, name))


@dataclass(frozen=True)
class GustTorque:
    """Wind-gust torque: a first-order Gauss–Markov process per axis (the low-frequency part of a Dryden
    spectrum seen as torque) with stationary standard deviation ``std`` and correlation time ``tau``."""

    enabled: bool = True
    std: tuple[float, float, float] = (0.01, 0.01, 0.004)
    """Stationary standard deviation per axis [N·m]."""
    tau: float = 0.5
    """Correlation time [s]."""

    def __post_init__(self) -> None:
        _check_nonneg("gust.std", self.std)
        if not self.tau > 0:
            raise ValueError(f"gust.tau must be > 0, got {self.tau!r}")


@dataclass(frozen=True)
class ParameterRandomization:
    """Per-episode multiplicative perturbation of the true plant, each factor uniform in [1 − f, 1 + f].
    The controllers' mixer keeps using the nominal parameters."""

    enabled: bool = True
    inertia: float = 0.1
    """Relative spread of each of Jx, Jy, Jz."""
    thrust_coef: float = 0.05
    """Relative spread of c_T (common to all rotors)."""
    drag_coef: float = 0.1
    """Relative spread of c_M (common to all rotors)."""
    motor_tau: float = 0.2
    """Relative spread of the rotor time constant."""

    def __post_init__(self) -> None:
        for name in ("inertia", "thrust_coef", "drag_coef", "motor_tau"):
            value = getattr(self, name)
            if not 0 <= value < 1:
                raise ValueError(f"parameter_randomization.{name} must be in [0, 1), got {value!r}")


@dataclass(frozen=True)
class SensorNoise:
    """Measured angles and rates = truth + constant bias + white noise. Biases are uniform in ±bias."""

    enabled: bool = True
    angle_std: float = 0.003
    """Attitude estimate noise [rad] per control step."""
    rate_std: float = 0.01
    """Gyro noise [rad/s] per control step."""
    angle_bias: float = 0.005
    """Largest attitude estimate bias [rad]."""
    rate_bias: float = 0.005
    """Largest gyro bias [rad/s]."""

    def __post_init__(self) -> None:
        for name in ("angle_std", "rate_std", "angle_bias", "rate_bias"):
            _check_nonneg(f"sensor_noise.{name}", getattr(self, name))


@dataclass(frozen=True)
class RotorFailure:
    """Loss of effectiveness: with ``probability`` per episode one rotor (uniformly chosen) keeps only a
    fraction, uniform in ``effectiveness``, of its thrust and drag for the whole episode."""

    enabled: bool = False
    probability: float = 1.0
    effectiveness: tuple[float, float] = (0.7, 0.9)
    """Range of the remaining fraction of thrust and drag torque."""

    def __post_init__(self) -> None:
        if not 0 <= self.probability <= 1:
            raise ValueError(f"rotor_failure.probability must be in [0, 1], got {self.probability!r}")
        lo, hi = self.effectiveness
        if not 0 < lo <= hi <= 1:
            raise ValueError(
                f"rotor_failure.effectiveness must satisfy 0 < low <= high <= 1, got {self.effectiveness!r}"
            )


_MODELS = {
    "sinusoid_noise": SinusoidNoiseTorque,
    "gust": GustTorque,
    "parameter_randomization": ParameterRandomization,
    "sensor_noise": SensorNoise,
    "rotor_failure": RotorFailure,
}


@dataclass(frozen=True)
class DisturbanceConfig:
    """All disturbance models of a scenario."""

    sinusoid_noise: SinusoidNoiseTorque = field(default_factory=SinusoidNoiseTorque)
    gust: GustTorque = field(default_factory=GustTorque)
    parameter_randomization: ParameterRandomization = field(default_factory=ParameterRandomization)
    sensor_noise: SensorNoise = field(default_factory=SensorNoise)
    rotor_failure: RotorFailure = field(default_factory=RotorFailure)

    def __post_init__(self) -> None:
        for name, cls in _MODELS.items():
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"disturbances.{name} must be a {cls.__name__}")

    def updated(self, overrides: dict[str, Any] | None) -> DisturbanceConfig:
        """A copy with overrides, e.g. ``{"gust": {"std": (0.02, 0.02, 0.01)}, "sensor_noise": False}``.
        ``False``/``True`` switch a model off/on; dicts update its fields; unknown names raise."""
        if not overrides:
            return self
        changes = {}
        for name, value in overrides.items():
            if name not in _MODELS:
                raise ValueError(f"unknown disturbance model {name!r}; valid: {sorted(_MODELS)}")
            current = getattr(self, name)
            if isinstance(value, bool):
                value = {"enabled": value}
            if isinstance(value, dict):
                value = replace_validated(current, value, f"disturbances.{name}")
            changes[name] = value
        return replace_validated(self, changes, "disturbances")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class InitialStateConfig:
    """Initial attitude and rates. ``kind="fixed"`` uses ``angles_deg``/``rates`` exactly;
    ``kind="random"`` starts at the reference plus a uniform offset in ±``angle_offset_deg`` and rates
    uniform in ±``rate_range``."""

    kind: str = "random"
    angles_deg: tuple[float, float, float] = (1.635, 4.874, 6.359)
    """Fixed initial (φ, θ, ψ) [deg] (fixed kind; default = the paper's)."""
    rates: tuple[float, float, float] = (0.010, 0.020, 0.015)
    """Fixed initial (p, q, r) [rad/s] (fixed kind; default = the paper's)."""
    angle_offset_deg: float = 3.0
    """Largest initial angle offset from the reference per axis [deg] (random kind)."""
    rate_range: float = 0.1
    """Largest initial body rate per axis [rad/s] (random kind)."""

    def __post_init__(self) -> None:
        if self.kind not in ("fixed", "random"):
            raise ValueError(f"initial kind must be 'fixed' or 'random', got {self.kind!r}")
        _check_nonneg("initial.angle_offset_deg", self.angle_offset_deg)
        _check_nonneg("initial.rate_range", self.rate_range)


class Episode(NamedTuple):
    """The per-episode constants of a batch of N episodes (the per-step noise follows from ``key``)."""

    reference: Reference
    initial_euler: np.ndarray
    """(N, 3) [rad]."""
    initial_rates: np.ndarray
    """(N, 3) [rad/s]."""
    plant: Plant
    key: np.ndarray
    """(N,) uint64 episode key of the counter-based noise streams (:mod:`quad_attitude_env.noise`)."""
    sinusoid: np.ndarray
    """(N, 9) sinusoid torque amplitude [N·m] (3), angular frequency [rad/s] (3), phase [rad] (3); zero
    amplitude when the model is off."""
    sensor_bias: np.ndarray
    """(N, 6) constant error on measured (φ, θ, ψ) [rad] and (p, q, r) [rad/s]."""


EPISODE_UNIFORMS = 24
"""Uniforms each env draws in one call after its reference (the same count whatever is enabled, so switching
a model on or off never shifts another model's draws): initial offset (6), sinusoid amplitude, frequency and
phase (9), parameter factors (6: Jx, Jy, Jz, c_T, c_M, τ_m), rotor failure (3: hit, rotor, effectiveness)."""
SENSOR_UNIFORMS = 6
"""Sensor-bias uniforms, drawn in a second call (kept apart so the list above can grow without moving them)."""


def sample_episodes(
    rngs: Sequence[np.random.Generator],
    ref_cfg: ReferenceConfig,
    init_cfg: InitialStateConfig,
    dist: DisturbanceConfig,
    params: QuadParams,
) -> Episode:
    """Draw the per-episode constants of one episode per generator (env i draws only from ``rngs[i]``).

    Env i's draws, in order (the order is part of the reproducibility contract): its reference
    (:meth:`ReferenceConfig.sample`), the episode key (one uint64), :data:`EPISODE_UNIFORMS` uniforms, then
    :data:`SENSOR_UNIFORMS` uniforms. Everything after the draws is vectorized over the N rows."""
    n = len(rngs)
    refs, keys = [], np.empty(n, dtype=np.uint64)
    u = np.empty((n, EPISODE_UNIFORMS + SENSOR_UNIFORMS))
    for j, rng in enumerate(rngs):
        refs.append(ref_cfg.sample(rng))
        keys[j] = rng.integers(0, 2**64, dtype=np.uint64)
        u[j, :EPISODE_UNIFORMS] = rng.random(EPISODE_UNIFORMS)
        u[j, EPISODE_UNIFORMS:] = rng.random(SENSOR_UNIFORMS)
    reference = Reference(*(np.stack(parts) for parts in zip(*refs)))
    signed = 2.0 * u - 1.0  # uniform in (-1, 1)

    if init_cfg.kind == "fixed":
        euler0 = np.broadcast_to(np.deg2rad(init_cfg.angles_deg), (n, 3)).copy()
        rates0 = np.broadcast_to(np.asarray(init_cfg.rates, dtype=float), (n, 3)).copy()
    else:
        ref0 = evaluate_reference(reference, 0.0)[0]
        euler0 = ref0 + np.deg2rad(init_cfg.angle_offset_deg) * signed[:, 0:3]
        rates0 = init_cfg.rate_range * signed[:, 3:6]

    sn = dist.sinusoid_noise
    amp = np.broadcast_to(np.asarray(sn.amplitude, dtype=float), (n, 3))
    freq = np.broadcast_to(np.asarray(sn.frequency, dtype=float), (n, 3))
    phase = np.broadcast_to(np.asarray(sn.phase, dtype=float), (n, 3))
    if sn.randomize:
        amp, freq, phase = amp * u[:, 6:9], freq * (0.5 + u[:, 9:12]), np.pi * signed[:, 12:15]
    sinusoid = np.concatenate((amp * float(sn.enabled), freq, phase), axis=1)

    pr = dist.parameter_randomization
    spreads = np.array([pr.inertia] * 3 + [pr.thrust_coef, pr.drag_coef, pr.motor_tau]) * float(pr.enabled)
    factors = 1.0 + spreads * signed[:, 15:21]
    effectiveness = np.ones((n, 4))
    rf = dist.rotor_failure
    if rf.enabled:
        lo, hi = rf.effectiveness
        hit = u[:, 21] < rf.probability
        rotor = np.minimum((u[:, 22] * 4).astype(np.int64), 3)
        effectiveness[hit, rotor[hit]] = lo + (hi - lo) * u[hit, 23]
    nominal = plant_from_params(params, n)
    plant = nominal._replace(
        inertia=np.asarray(params.inertia, dtype=float) * factors[:, 0:3],
        motor_tau=params.motor_tau * factors[:, 5],
        thrust_coef=params.thrust_coef * factors[:, 3:4] * effectiveness,
        drag_coef=params.drag_coef * factors[:, 4:5] * effectiveness,
    )

    sns = dist.sensor_noise
    bias_scale = np.array([sns.angle_bias] * 3 + [sns.rate_bias] * 3) * float(sns.enabled)
    sensor_bias = bias_scale * signed[:, EPISODE_UNIFORMS:]
    return Episode(reference, euler0, rates0, plant, keys, sinusoid, sensor_bias)


def noise_constants(dist: DisturbanceConfig, dt: float) -> dict[str, Any]:
    """The scenario's per-step noise strengths, for the kernel: white torque noise std [N·m] (3), gust
    stationary std [N·m] (3), the gust's one-step decay ``a = exp(−dt/τ)`` and drive gain ``√(1 − a²)``,
    sensor noise std (3 angles [rad], 3 rates [rad/s])."""
    sn, gust, sns = dist.sinusoid_noise, dist.gust, dist.sensor_noise
    a = float(np.exp(-dt / gust.tau))
    return {
        "torque_noise_std": np.asarray(sn.noise_std, dtype=float) * float(sn.enabled),
        "gust_std": np.asarray(gust.std, dtype=float) * float(gust.enabled),
        "gust_decay": a,
        "gust_drive": float(np.sqrt(1.0 - a * a)),
        "sensor_std": np.array([sns.angle_std] * 3 + [sns.rate_std] * 3) * float(sns.enabled),
    }


def fingerprint(episode: Episode, index: int = 0) -> str:
    """Short SHA-256 of env ``index``'s exogenous inputs; equal fingerprints mean identical episodes.

    It hashes the episode key (which fixes every per-step noise value, :mod:`quad_attitude_env.noise`) and
    every per-episode constant: reference coefficients, initial state, plant draw, sinusoid torque and sensor
    biases. The scenario's noise strengths are not hashed: compare fingerprints within one scenario."""
    h = hashlib.sha256()
    pl = episode.plant
    arrays = (
        episode.key, *episode.reference, episode.initial_euler, episode.initial_rates, pl.inertia, pl.motor_tau,
        pl.thrust_coef, pl.drag_coef, episode.sinusoid, episode.sensor_bias,
    )  # fmt: skip
    for arr in arrays:
        h.update(np.ascontiguousarray(arr[index]).tobytes())
    return h.hexdigest()[:16]
