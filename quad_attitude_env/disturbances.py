"""Disturbance models and the per-episode draw of every exogenous input.

At reset, each env draws from its ``np_random`` only its reference coefficients, the 64-bit *episode key* and a
fixed number of uniforms (:data:`quad_attitude_env.kernel.UNIFORMS`), which the kernel maps through the
scenario's ranges (:func:`episode_ranges`) to the *per-episode constants*: initial state, plant parameters,
sensor biases, latencies; the torque models (:mod:`quad_attitude_env.models`: the sinusoid, the gust) draw
theirs from their own streams of the key. The per-step noise (disturbance white
noise, gust drive, sensor noise) is a pure function of (key, step, channel), computed inside the kernel by
the counter-based generator of :mod:`quad_attitude_env.noise`; the gust's Gauss–Markov state advances in the
kernel. So a policy can never change the random stream, and two policies reset with the same seed see
exactly the same exogenous inputs (see :func:`quad_attitude_env.task.fingerprint`).

Each model has an ``enabled`` switch and strength parameters; ``DisturbanceConfig`` groups them.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from .models import check_nonneg as _check_nonneg
from .models.gust import GustTorque
from .models.sinusoid_noise import SinusoidNoiseTorque
from .params import QuadParams, replace_validated
from .validation import check_fields


@dataclass(frozen=True)
class ParameterRandomization:
    """Per-episode multiplicative perturbation of the true plant, each factor uniform in [1 − f, 1 + f], around
    a systematic mismatch ``inertia_scale``/``thrust_coef_scale`` (true = nominal · scale · factor). The mixer and
    every policy built from the scenario keep using the nominal parameters."""

    enabled: bool = True
    inertia: float = 0.1
    """Relative spread of each of Jx, Jy, Jz."""
    thrust_coef: float = 0.05
    """Relative spread of c_T (common to all rotors)."""
    drag_coef: float = 0.1
    """Relative spread of c_M (common to all rotors)."""
    motor_tau: float = 0.2
    """Relative spread of the rotor time constant."""
    inertia_scale: float = 1.0
    """True inertia (Jx, Jy, Jz) over the nominal, before the spread: a model mismatch (robustness suite)."""
    thrust_coef_scale: float = 1.0
    """True c_T of every rotor over the nominal, before the spread: a model mismatch (robustness suite)."""

    def __post_init__(self) -> None:
        check_fields(self, "disturbances.parameter_randomization")
        for name in ("inertia", "thrust_coef", "drag_coef", "motor_tau"):
            value = getattr(self, name)
            if not 0 <= value < 1:
                raise ValueError(f"parameter_randomization.{name} must be in [0, 1), got {value!r}")
        for name in ("inertia_scale", "thrust_coef_scale"):
            value = getattr(self, name)
            if not (np.isfinite(value) and 0.1 <= value <= 10):
                raise ValueError(f"parameter_randomization.{name} must be in [0.1, 10], got {value!r}")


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
        check_fields(self, "disturbances.sensor_noise")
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
        check_fields(self, "disturbances.rotor_failure")
        if not 0 <= self.probability <= 1:
            raise ValueError(f"rotor_failure.probability must be in [0, 1], got {self.probability!r}")
        lo, hi = self.effectiveness
        if not 0 < lo <= hi <= 1:
            raise ValueError(
                f"rotor_failure.effectiveness must satisfy 0 < low <= high <= 1, got {self.effectiveness!r}"
            )


def _latency_range(name: str, value: Any) -> tuple[float, float]:
    """``(low, high)`` [s] of a latency given as a number or a range; raises naming the field."""
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        arr = np.array([np.nan])
    if arr.size == 1:
        arr = np.array([arr[0], arr[0]])
    if arr.size != 2 or not np.all(np.isfinite(arr)) or arr[0] < 0 or arr[1] < arr[0]:
        raise ValueError(f"disturbances.latency.{name} must be a number >= 0 or a range (low, high) with "
                         f"0 <= low <= high [s], got {value!r}")  # fmt: skip
    return float(arr[0]), float(arr[1])


@dataclass(frozen=True)
class Latency:
    """Transport delays of the loop, drawn per episode (uniform in the range, rounded to the physics substep).

    - ``actuation_s`` delays the rotor-speed command between the mixer and the rotors (the rotor lag acts on
      the delayed command): flight-controller output scheduling, the ESC protocol and the ESC's processing.
      Typical values: one PWM frame at 400 Hz is 2.5 ms, OneShot125 ≤ 0.25 ms, DShot600 ~27 µs per frame
      (PX4 user guide, "ESC protocols"); ESC firmware and the motor's electrical response add about 1 ms.
    - ``sensing_s`` delays the measurement (angles and rates, noise included) before the observation: the
      gyro's on-chip and software low-pass filters and the attitude estimator. The group delay of PX4's
      default 2nd-order 30 Hz gyro filter for medium/large airframes (``IMU_GYRO_CUTOFF``, PX4 PR #11950) is
      √2/(2π·30 Hz) ≈ 7.5 ms at low frequency; an MPU-9250's on-chip DLPF adds 1-6 ms (3.9 ms at 92 Hz,
      InvenSense register map); PX4's guide "MC Filter Tuning & Control Latency" lists these contributions.

    Each is a number [s] or a ``(low, high)`` range [s]. Resolution: the physics substep (2.5 ms at 100 Hz and
    4 substeps); see :func:`quad_attitude_env.kernel.env_step` for the exact semantics."""

    enabled: bool = True
    actuation_s: float | tuple[float, float] = (0.001, 0.005)
    """Actuation delay [s] (default: 1-5 ms, PWM/OneShot-class ESC links and ESC processing)."""
    sensing_s: float | tuple[float, float] = (0.002, 0.006)
    """Sensing delay [s] (default: 2-6 ms, on-chip plus software gyro filtering and estimation; a total of
    3-11 ms with the actuation delay)."""

    def __post_init__(self) -> None:
        check_fields(self, "disturbances.latency")
        _latency_range("actuation_s", self.actuation_s)
        _latency_range("sensing_s", self.sensing_s)

    def ranges(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """``((low, high) actuation, (low, high) sensing)`` [s]; zeros when disabled."""
        if not self.enabled:
            return (0.0, 0.0), (0.0, 0.0)
        return _latency_range("actuation_s", self.actuation_s), _latency_range("sensing_s", self.sensing_s)


_MODELS = {
    "sinusoid_noise": SinusoidNoiseTorque,
    "gust": GustTorque,
    "parameter_randomization": ParameterRandomization,
    "sensor_noise": SensorNoise,
    "rotor_failure": RotorFailure,
    "latency": Latency,
}


@dataclass(frozen=True)
class DisturbanceConfig:
    """All disturbance models of a scenario."""

    sinusoid_noise: SinusoidNoiseTorque = field(default_factory=SinusoidNoiseTorque)
    gust: GustTorque = field(default_factory=GustTorque)
    parameter_randomization: ParameterRandomization = field(default_factory=ParameterRandomization)
    sensor_noise: SensorNoise = field(default_factory=SensorNoise)
    rotor_failure: RotorFailure = field(default_factory=RotorFailure)
    latency: Latency = field(default_factory=Latency)
    models: tuple = ()
    """Plug-in torque models (:mod:`quad_attitude_env.models` registered from outside the package) that this
    scenario configures: ``((name, config), ...)``. A registered plug-in not named here is off."""

    def __post_init__(self) -> None:
        check_fields(self, "disturbances")
        for name, cls in _MODELS.items():
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"disturbances.{name} must be a {cls.__name__}")
        for entry in self.models:
            if not (isinstance(entry, tuple) and len(entry) == 2 and isinstance(entry[0], str)):
                raise ValueError(f"disturbances.models must hold (name, config) pairs, got {entry!r}")

    def plugin(self, name: str) -> Any:
        """The config of plug-in model ``name`` in this scenario (None if it does not configure it)."""
        return dict(self.models).get(name)

    def updated(self, overrides: dict[str, Any] | None) -> DisturbanceConfig:
        """A copy with overrides, e.g. ``{"gust": {"std": (0.02, 0.02, 0.01)}, "sensor_noise": False}``.
        ``False``/``True`` switch a model off/on; dicts update its fields; unknown names raise."""
        if not overrides:
            return self
        from .models import REGISTRY, plugin_default

        changes: dict[str, Any] = {}
        plugins = dict(self.models)
        for name, value in overrides.items():
            if name not in _MODELS and name in REGISTRY:  # a plug-in: off unless configured
                current = plugins.get(name) or plugin_default(REGISTRY[name])
                if isinstance(value, bool):
                    value = {"enabled": value}
                plugins[name] = replace_validated(current, value, f"disturbances.{name}") if isinstance(value, dict) \
                    else value  # fmt: skip
                changes["models"] = tuple(plugins.items())
                continue
            if name not in _MODELS:
                valid = sorted({*_MODELS, *(n for n in REGISTRY if n not in _MODELS)})
                raise ValueError(f"unknown disturbance model {name!r}; valid: {valid}")
            current = getattr(self, name)
            if isinstance(value, bool):
                value = {"enabled": value}
            if isinstance(value, dict):
                value = replace_validated(current, value, f"disturbances.{name}")
            changes[name] = value
        return replace_validated(self, changes, "disturbances")

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        if not self.models:  # as before plug-ins were configured: the same records and suite cell keys
            del out["models"]
        return out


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
        check_fields(self, "initial")
        if self.kind not in ("fixed", "random"):
            raise ValueError(f"initial kind must be 'fixed' or 'random', got {self.kind!r}")
        _check_nonneg("initial.angle_offset_deg", self.angle_offset_deg)
        _check_nonneg("initial.rate_range", self.rate_range)


def noise_constants(dist: DisturbanceConfig, dt: float) -> dict[str, Any]:
    """The scenario's per-step sensor noise std (3 angles [rad], 3 rates [rad/s]), for the kernel (the torque
    models pack their own constants, :mod:`quad_attitude_env.models`)."""
    sns = dist.sensor_noise
    return {"sensor_std": np.array([sns.angle_std] * 3 + [sns.rate_std] * 3) * float(sns.enabled)}


def episode_ranges(dist: DisturbanceConfig, init: InitialStateConfig, params: QuadParams, substep_s: float) -> dict:
    """The scenario's per-episode draw ranges, for the kernel's episode start
    (:func:`quad_attitude_env.kernel.start_episode`, which maps each env's uniforms through them)."""
    pr, rf, sns = dist.parameter_randomization, dist.rotor_failure, dist.sensor_noise
    (a_lo, a_hi), (s_lo, s_hi) = dist.latency.ranges()
    return {
        "nominal_inertia": np.asarray(params.inertia, dtype=float) * (pr.inertia_scale if pr.enabled else 1.0),
        "nominal_motor_tau": params.motor_tau,
        "nominal_thrust_coef": params.thrust_coef * (pr.thrust_coef_scale if pr.enabled else 1.0),
        "nominal_drag_coef": params.drag_coef,
        "parameter_spread": np.array([pr.inertia] * 3 + [pr.thrust_coef, pr.drag_coef, pr.motor_tau]) * pr.enabled,
        "failure_probability": rf.probability if rf.enabled else 0.0,
        "failure_effectiveness": np.asarray(rf.effectiveness, dtype=float),
        "sensor_bias_scale": np.array([sns.angle_bias] * 3 + [sns.rate_bias] * 3) * sns.enabled,
        "initial_random": float(init.kind == "random"),
        "initial_angles": np.deg2rad(init.angles_deg),
        "initial_rates": np.asarray(init.rates, dtype=float),
        "initial_angle_offset": np.deg2rad(init.angle_offset_deg),
        "initial_rate_range": init.rate_range,
        "hover_rpm": params.hover_rpm,
        "actuation_latency": np.array([a_lo, a_hi]) / substep_s,
        "sensing_latency": np.array([s_lo, s_hi]) / substep_s,
    }
