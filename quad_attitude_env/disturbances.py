"""Disturbance models and the per-episode draw of every exogenous input.

Everything random about an episode — reference, initial state, plant parameters, disturbance torque
sequence, sensor noise sequence — is drawn once, at reset, from the env's ``np_random`` by
:func:`sample_episodes`. Steps only index the drawn arrays, so a policy can never change the random
stream, and two policies reset with the same seed see exactly the same exogenous inputs (see
:func:`fingerprint`).

Each model has an ``enabled`` switch and strength parameters; ``DisturbanceConfig`` groups them.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, NamedTuple

import numpy as np

from .dynamics import Plant, gauss_markov, plant_from_params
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
    ``w_j ~ N(0, noise_std_j²)`` drawn per control step.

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
    """Everything exogenous about a batch of N episodes of ``T`` control steps."""

    reference: Reference
    initial_euler: np.ndarray
    """(N, 3) [rad]."""
    initial_rates: np.ndarray
    """(N, 3) [rad/s]."""
    plant: Plant
    torque: np.ndarray
    """(N, T, 3) disturbance torque held over each control step [N·m] (float32)."""
    sensor: np.ndarray
    """(N, T, 6) additive error on measured (φ, θ, ψ) [rad] and (p, q, r) [rad/s] (float32)."""


def _draw_one(
    rng: np.random.Generator,
    ref_cfg: ReferenceConfig,
    init_cfg: InitialStateConfig,
    dist: DisturbanceConfig,
    params: QuadParams,
    n_steps: int,
    dt: float,
) -> dict[str, np.ndarray]:
    """One env's draws, in a fixed order (the order is part of the reproducibility contract)."""
    amplitude, omega, phase = ref_cfg.sample(rng)
    t = np.arange(n_steps) * dt
    out: dict[str, np.ndarray] = {"amplitude": amplitude, "omega": omega, "phase": phase}

    if init_cfg.kind == "fixed":
        out["euler0"] = np.deg2rad(init_cfg.angles_deg)
        out["rates0"] = np.asarray(init_cfg.rates, dtype=float)
    else:
        ref0 = evaluate_reference(Reference(amplitude[None], omega[None], phase[None]), 0.0)[0][0]
        out["euler0"] = ref0 + np.deg2rad(init_cfg.angle_offset_deg) * rng.uniform(-1, 1, 3)
        out["rates0"] = init_cfg.rate_range * rng.uniform(-1, 1, 3)

    torque = np.zeros((n_steps, 3))
    sn = dist.sinusoid_noise
    if sn.enabled:
        amp, freq, ph = np.asarray(sn.amplitude), np.asarray(sn.frequency), np.asarray(sn.phase)
        if sn.randomize:
            amp = amp * rng.uniform(0, 1, 3)
            freq = freq * rng.uniform(0.5, 1.5, 3)
            ph = rng.uniform(-np.pi, np.pi, 3)
        torque += amp * np.sin(np.outer(t, freq) + ph) + np.asarray(sn.noise_std) * rng.standard_normal((n_steps, 3))
    gust = dist.gust
    out["gust_white"] = rng.standard_normal((n_steps, 3)) * np.asarray(gust.std) if gust.enabled else None

    pr = dist.parameter_randomization
    scale = rng.uniform(-1, 1, 6) if pr.enabled else np.zeros(6)
    spreads = np.array([pr.inertia] * 3 + [pr.thrust_coef, pr.drag_coef, pr.motor_tau])
    factors = 1.0 + spreads * scale
    out["inertia"] = np.asarray(params.inertia) * factors[:3]
    effectiveness = np.ones(4)
    rf = dist.rotor_failure
    if rf.enabled:
        hit, rotor, eff = rng.uniform(), rng.integers(4), rng.uniform(*rf.effectiveness)
        if hit < rf.probability:
            effectiveness[rotor] = eff
    out["thrust_coef"] = params.thrust_coef * factors[3] * effectiveness
    out["drag_coef"] = params.drag_coef * factors[4] * effectiveness
    out["motor_tau"] = np.asarray(params.motor_tau * factors[5])

    sensor = np.zeros((n_steps, 6))
    sns = dist.sensor_noise
    if sns.enabled:
        bias = np.concatenate((sns.angle_bias * rng.uniform(-1, 1, 3), sns.rate_bias * rng.uniform(-1, 1, 3)))
        std = np.array([sns.angle_std] * 3 + [sns.rate_std] * 3)
        sensor = bias + std * rng.standard_normal((n_steps, 6))
    out["torque"], out["sensor"] = torque, sensor
    return out


def sample_episodes(
    rngs: Sequence[np.random.Generator],
    ref_cfg: ReferenceConfig,
    init_cfg: InitialStateConfig,
    dist: DisturbanceConfig,
    params: QuadParams,
    n_steps: int,
    dt: float,
) -> Episode:
    """Draw the exogenous inputs of one episode per generator (env i draws only from ``rngs[i]``)."""
    draws = [_draw_one(rng, ref_cfg, init_cfg, dist, params, n_steps, dt) for rng in rngs]
    stack = lambda key: np.stack([d[key] for d in draws])  # noqa: E731
    torque = stack("torque")
    if dist.gust.enabled:
        a = np.exp(-dt / dist.gust.tau)  # first-order Gauss–Markov, stationary std = the white input's std
        torque = torque + gauss_markov(stack("gust_white"), a, np.sqrt(1.0 - a * a))
    nominal = plant_from_params(params, len(draws))
    plant = nominal._replace(
        inertia=stack("inertia"),
        motor_tau=stack("motor_tau"),
        thrust_coef=stack("thrust_coef"),
        drag_coef=stack("drag_coef"),
    )
    return Episode(
        reference=Reference(stack("amplitude"), stack("omega"), stack("phase")),
        initial_euler=stack("euler0"),
        initial_rates=stack("rates0"),
        plant=plant,
        torque=torque.astype(np.float32),
        sensor=stack("sensor").astype(np.float32),
    )


def fingerprint(episode: Episode, index: int = 0) -> str:
    """Short SHA-256 of env ``index``'s exogenous inputs; equal fingerprints mean identical episodes."""
    h = hashlib.sha256()
    arrays = [*episode.reference, episode.initial_euler, episode.initial_rates, episode.torque, episode.sensor]
    arrays += [episode.plant.inertia, episode.plant.motor_tau, episode.plant.thrust_coef, episode.plant.drag_coef]
    for arr in arrays:
        h.update(np.ascontiguousarray(arr[index]).tobytes())
    return h.hexdigest()[:16]
