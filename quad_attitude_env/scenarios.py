"""Named scenario presets and the keyword overrides of ``gym.make("QuadAttitude-v0", ...)``."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .disturbances import (
    DisturbanceConfig,
    GustTorque,
    InitialStateConfig,
    Latency,
    ParameterRandomization,
    RotorFailure,
    SensorNoise,
    SinusoidNoiseTorque,
)
from .params import QuadParams, replace_validated
from .references import MIXABLE, ReferenceConfig
from .validation import check_fields

SPIN_LIMIT = 50.0
"""True body-rate norm ‖ω‖ [rad/s] beyond which an episode terminates as ``"spin"``.

Why 50 rad/s (2,865 °/s, 8 rev/s): above the observation's rate bound (30 rad/s, within the ±2000 °/s = 34.9
rad/s full scale of a typical MEMS gyro) the rate reading is saturated, so no policy can tell how fast it turns
and the vehicle is out of control; 50 rad/s leaves room above that bound for a recovery from a brief overshoot.
The integration is still exact there: at the default physics step h = 2.5 ms one RK4 substep turns the body by
h·‖ω‖ = 0.125 rad, where RK4's error on a rotation (~(h‖ω‖)⁵/120 per substep) is ~3e-7, while RK4 on a pure
rotation is unstable past h·‖ω‖ ≈ 2.8 (~1,100 rad/s at 2.5 ms), the divergence a yaw runaway (a failed rotor's
yaw torque, nothing to damp it) reached before this limit existed. No reference asks for such rates."""


@dataclass(frozen=True)
class RewardConfig:
    """Per-step reward ``r = alive − tracking − rate − effort − smoothness`` (each term in ``info``):

    - ``tracking = ‖z1‖₁ / angle_scale``, z1 the wrapped Euler-angle error [rad];
    - ``rate = rate_weight · ‖ė_ref − ω‖₁``, the error between reference Euler rates mapped to body rates
      and the true body rates [rad/s];
    - ``effort = effort_weight · ‖a‖²`` on the normalized action;
    - ``smoothness = smoothness_weight · ‖a − a_prev‖²``;
    - ``crash_penalty`` once on termination.
    """

    alive: float = 1.0
    angle_scale: float = 0.5
    """Angle error [rad] (summed over axes) that cancels the alive bonus. Measured with PPO: at 0.15 the
    per-step reward turns negative above 8.6° of summed error, and early policies learned to crash on purpose
    (episodes fell to ~60 steps); at 0.5 no training crashes from 150k steps."""
    rate_weight: float = 0.02
    effort_weight: float = 0.01
    smoothness_weight: float = 0.05
    crash_penalty: float = 100.0

    def __post_init__(self) -> None:
        check_fields(self, "reward")
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"reward.{f.name} must be finite and >= 0, got {value!r}")
        if self.angle_scale <= 0:
            raise ValueError(f"reward.angle_scale must be > 0, got {self.angle_scale!r}")


@dataclass(frozen=True)
class Scenario:
    """A complete task definition: plant, references, initial state, disturbances, timing, reward."""

    name: str
    params: QuadParams = field(default_factory=QuadParams)
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    initial: InitialStateConfig = field(default_factory=InitialStateConfig)
    disturbances: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    control_hz: float = 100.0
    """Rate of ``env.step`` (policy decisions) [Hz]."""
    substeps: int = 4
    """RK4 physics steps per control step (physics rate = control_hz·substeps)."""
    episode_seconds: float = 10.0
    """Episode length [s]; the time limit truncates."""
    max_tilt_deg: float = 60.0
    """Termination when |φ| or |θ| exceeds this [deg] (and when the true body rate exceeds :data:`SPIN_LIMIT`)."""
    airframe: str = "paper"
    """Name of the vehicle :attr:`params` describe (:mod:`quad_attitude_env.airframes`; set by
    :func:`make_scenario`'s ``airframe``). ``"paper"``: the seed paper's Table 1."""

    def __post_init__(self) -> None:
        check_fields(self)
        if not np.isfinite(self.control_hz) or self.control_hz <= 0:
            raise ValueError(f"control_hz must be > 0, got {self.control_hz!r}")
        if int(self.substeps) != self.substeps or self.substeps < 1:
            raise ValueError(f"substeps must be an integer >= 1, got {self.substeps!r}")
        if not np.isfinite(self.episode_seconds) or self.episode_seconds <= 0:
            raise ValueError(f"episode_seconds must be > 0, got {self.episode_seconds!r}")
        if not 0 < self.max_tilt_deg < 90:
            raise ValueError(f"max_tilt_deg must be in (0, 90), got {self.max_tilt_deg!r}")
        if self.n_steps < 1:
            raise ValueError("episode_seconds * control_hz must give at least one step")
        self._check_ranges()

    def _check_ranges(self) -> None:
        """The physical ranges that involve several fields (``ValueError`` naming the field at fault)."""
        if self.episode_seconds < self.dt * (1.0 - 1e-9):
            raise ValueError(f"episode_seconds must be at least one control step (1/control_hz = {self.dt:g} s), "
                             f"got {self.episode_seconds!r}")  # fmt: skip
        pr = self.disturbances.parameter_randomization
        tau_min = self.params.motor_tau * (1.0 - (pr.motor_tau if pr.enabled else 0.0))
        if self.physics_dt > tau_min:
            raise ValueError(
                f"control_hz = {self.control_hz:g} with {self.substeps} substeps gives a physics step of "
                f"{self.physics_dt:.3g} s, longer than the fastest rotor time constant ({tau_min:.3g} s, "
                "params.motor_tau less its randomization): raise control_hz or substeps"
            )
        for name, (_, high) in zip(("actuation_s", "sensing_s"), self.disturbances.latency.ranges()):
            if high > self.episode_seconds:
                given = getattr(self.disturbances.latency, name)
                raise ValueError(f"disturbances.latency.{name} must be at most episode_seconds = "
                                 f"{self.episode_seconds:g} s, got {given!r}")  # fmt: skip
        ref, nyquist = self.reference, 0.5 * self.control_hz
        kinds = set(ref.mix_kinds) if ref.kind == "mix" else {ref.kind}
        if "chirp" in kinds and ref.chirp_hz[1] > nyquist:
            raise ValueError(f"reference.chirp_hz must end at most at the control Nyquist frequency "
                             f"(control_hz/2 = {nyquist:g} Hz), got {ref.chirp_hz!r}")  # fmt: skip
        if "random" in kinds and ref.frequency_hz[1] > nyquist:
            raise ValueError(f"reference.frequency_hz must be at most the control Nyquist frequency "
                             f"(control_hz/2 = {nyquist:g} Hz), got {ref.frequency_hz!r}")  # fmt: skip
        if kinds & set(MIXABLE) and max(ref.amplitude_deg[:2]) > self.max_tilt_deg:
            raise ValueError(f"reference.amplitude_deg of roll and pitch must be at most max_tilt_deg = "
                             f"{self.max_tilt_deg:g}, got {ref.amplitude_deg!r}")  # fmt: skip
        tilt = np.deg2rad(self.max_tilt_deg)
        if ref.kind == "custom":
            angles = np.asarray(ref.angles, dtype=float)
            if np.max(np.abs(angles[:, :2])) > tilt:
                raise ValueError(f"reference.angles of roll and pitch must be within max_tilt_deg = "
                                 f"{self.max_tilt_deg:g}° ({tilt:.4g} rad), got up to "
                                 f"{np.max(np.abs(angles[:, :2])):.4g} rad")  # fmt: skip
            if np.max(np.abs(angles[:, 2])) > 2 * np.pi:
                raise ValueError(f"reference.angles of yaw must be within ±2π rad, got up to "
                                 f"{np.max(np.abs(angles[:, 2])):.4g} rad")  # fmt: skip
        init = self.initial
        if init.kind == "fixed" and max(abs(a) for a in init.angles_deg[:2]) > self.max_tilt_deg:
            raise ValueError(f"initial.angles_deg of roll and pitch must be within max_tilt_deg = "
                             f"{self.max_tilt_deg:g}, got {init.angles_deg!r}")  # fmt: skip
        if init.kind == "fixed" and float(np.linalg.norm(init.rates)) > SPIN_LIMIT:
            raise ValueError(f"initial.rates must have a norm of at most SPIN_LIMIT = {SPIN_LIMIT:g} rad/s, "
                             f"got {init.rates!r}")  # fmt: skip
        if init.kind == "random" and np.sqrt(3.0) * init.rate_range > SPIN_LIMIT:
            raise ValueError(f"initial.rate_range must be at most SPIN_LIMIT/√3 = {SPIN_LIMIT / np.sqrt(3):.4g} "
                             f"rad/s, got {init.rate_range!r}")  # fmt: skip

    @property
    def dt(self) -> float:
        """Control step [s]."""
        return 1.0 / self.control_hz

    @property
    def physics_dt(self) -> float:
        """RK4 step [s]."""
        return self.dt / self.substeps

    @property
    def n_steps(self) -> int:
        """Control steps per episode."""
        return int(round(self.episode_seconds * self.control_hz))

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["disturbances"] = self.disturbances.to_dict()
        if self.airframe == "paper":  # the default vehicle's records stay as they were before airframes existed
            del out["airframe"]
        return out


def _seed() -> Scenario:
    """The paper's simulation: fixed trajectory and initial state, sinusoid + noise torque only."""
    return Scenario(
        name="seed",
        reference=ReferenceConfig(kind="paper"),
        initial=InitialStateConfig(kind="fixed"),
        disturbances=DisturbanceConfig(
            sinusoid_noise=SinusoidNoiseTorque(randomize=False),
            gust=GustTorque(enabled=False),
            parameter_randomization=ParameterRandomization(enabled=False),
            sensor_noise=SensorNoise(enabled=False),
            rotor_failure=RotorFailure(enabled=False),
            latency=Latency(enabled=False),
        ),
    )


def _seed_ideal() -> Scenario:
    """The paper's simulation on an idealized actuator: rotor lag 3 ms and 500 Hz control. The paper's PPN-PI
    gains need this to run at all (on the realistic 30 ms rotor at 100 Hz they diverge; see controllers.ppn_pi)."""
    seed = _seed()
    return dataclasses.replace(
        seed, name="seed_ideal", params=replace_validated(seed.params, {"motor_tau": 0.003}, "params"), control_hz=500.0
    )


def _default() -> Scenario:
    """Randomized smooth references and initial state, every disturbance at moderate strength, 3-11 ms of
    total latency (:class:`~quad_attitude_env.disturbances.Latency`)."""
    return Scenario(name="default")


def _hard() -> Scenario:
    """Strong gusts, ±30 % inertia, a rotor at 60–80 % effectiveness, doubled sensor noise, 6-25 ms of total
    latency (a slow ESC link and heavy gyro filtering: actuation 2-10 ms, sensing 4-15 ms)."""
    return Scenario(
        name="hard",
        initial=InitialStateConfig(angle_offset_deg=5.0, rate_range=0.3),
        disturbances=DisturbanceConfig(
            sinusoid_noise=SinusoidNoiseTorque(amplitude=(0.03, 0.03, 0.01), noise_std=(0.005, 0.005, 0.002)),
            gust=GustTorque(std=(0.04, 0.04, 0.015), tau=0.3),
            parameter_randomization=ParameterRandomization(inertia=0.3, thrust_coef=0.1, drag_coef=0.2, motor_tau=0.3),
            sensor_noise=SensorNoise(angle_std=0.006, rate_std=0.02, angle_bias=0.01, rate_bias=0.01),
            rotor_failure=RotorFailure(enabled=True, probability=1.0, effectiveness=(0.6, 0.8)),
            latency=Latency(actuation_s=(0.002, 0.010), sensing_s=(0.004, 0.015)),
        ),
    )


def _train() -> Scenario:
    """Domain-randomized training preset around ``default`` (what a robust learned policy trains on):

    - references: per episode sines (0.05-1.2 Hz, twice default's band), steps or a chirp (0.1-1.5 Hz), default's
      amplitudes (15°, 15°, 30°);
    - latency: actuation 0-12 ms, sensing 0-14 ms (0-26 ms in total; default has 3-11 ms);
    - plant: inertia ±35 %, c_T ±25 %, rotor lag ±30 % around nominal (the policies keep the nominal model);
    - one rotor at 50-100 % effectiveness in half of the episodes;
    - gusts and sinusoid torques at 3× default's strength, sensor noise at 1.5× (constant: a scenario's noise
      strengths are not drawn per episode).

    Outside it (held out): sines above 1.2 Hz, chirps above 1.5 Hz, total latency above 26 ms, inertia beyond
    ±35 %, c_T beyond ±25 %, gusts above 3×, sensor noise above 1.5×, the ``paper`` and ``custom`` references."""
    base = DisturbanceConfig()
    sn, gust, noise = base.sinusoid_noise, base.gust, base.sensor_noise
    return Scenario(
        name="train",
        reference=ReferenceConfig(kind="mix", frequency_hz=(0.05, 1.2), chirp_hz=(0.1, 1.5)),
        disturbances=DisturbanceConfig(
            sinusoid_noise=dataclasses.replace(
                sn, amplitude=tuple(3 * a for a in sn.amplitude), noise_std=tuple(3 * a for a in sn.noise_std)
            ),
            gust=dataclasses.replace(gust, std=tuple(3 * a for a in gust.std)),
            parameter_randomization=ParameterRandomization(inertia=0.35, thrust_coef=0.25, motor_tau=0.3),
            sensor_noise=dataclasses.replace(
                noise, **{f: 1.5 * getattr(noise, f) for f in ("angle_std", "rate_std", "angle_bias", "rate_bias")}
            ),
            rotor_failure=RotorFailure(enabled=True, probability=0.5, effectiveness=(0.5, 1.0)),
            latency=Latency(actuation_s=(0.0, 0.012), sensing_s=(0.0, 0.014)),
        ),
    )


SCENARIOS = {"seed": _seed, "seed_ideal": _seed_ideal, "default": _default, "hard": _hard, "train": _train}
REPORT_SCENARIOS = ("default", "hard")
"""The scenarios a trained agent, a seed study and an export check are reported on (besides the training one)."""


def make_scenario(name: str = "default", airframe: Any = None, **overrides: Any) -> Scenario:
    """A preset with keyword overrides. ``params``, ``reference``, ``initial`` and ``reward`` take a dict of
    fields (or the dataclass); ``disturbances`` takes the form of :meth:`DisturbanceConfig.updated`.

    ``airframe`` (a preset name or a YAML/JSON file, :func:`~quad_attitude_env.airframes.load_airframe`) sets the
    vehicle before the overrides: its parameters replace the preset's (keeping what the preset itself changes,
    e.g. ``seed_ideal``'s rotor lag), and the preset's disturbance torques are scaled per axis by the vehicle's
    torque authority over the paper vehicle's (:func:`~quad_attitude_env.airframes.disturbance_scale`), so
    ``default`` and ``hard`` mean the same difficulty on every vehicle; torques given in ``overrides`` stay in
    N·m. ``None`` or ``"paper"`` leaves the preset exactly as it is."""
    if isinstance(name, Scenario):
        base = name
    elif name in SCENARIOS:
        base = SCENARIOS[name]()
    else:
        raise ValueError(f"unknown scenario {name!r}; available: {sorted(SCENARIOS)}")
    if airframe is not None:
        base = with_airframe(base, airframe)
    changes: dict[str, Any] = {}
    nested = {"params": QuadParams, "reference": ReferenceConfig, "initial": InitialStateConfig, "reward": RewardConfig}
    for key, value in overrides.items():
        if value is None:
            continue
        if key in nested and isinstance(value, dict):
            value = replace_validated(getattr(base, key), value, key)
        elif key == "disturbances" and not isinstance(value, DisturbanceConfig):
            value = base.disturbances.updated(value)
        changes[key] = value
    return replace_validated(base, changes, "scenario")


def with_airframe(base: Scenario, airframe: Any) -> Scenario:
    """``base`` flown by ``airframe`` (see :func:`make_scenario`); ``base`` itself for the ``paper`` preset."""
    from .airframes import load_airframe, warn_implausible

    af = load_airframe(airframe)
    warn_implausible(af)
    if af.is_default and base.airframe == "paper":
        return base
    if base.airframe != "paper":
        raise ValueError(f"airframe: scenario {base.name!r} already flies airframe {base.airframe!r}")
    nominal = QuadParams()
    kept = {f.name: getattr(base.params, f.name) for f in dataclasses.fields(QuadParams)
            if getattr(base.params, f.name) != getattr(nominal, f.name)}  # fmt: skip
    params = dataclasses.replace(af.params, **kept)
    scale = np.asarray(params.torque_limits) / np.asarray(base.params.torque_limits)
    d = base.disturbances
    sn, gust = d.sinusoid_noise, d.gust
    disturbances = dataclasses.replace(
        d,
        sinusoid_noise=dataclasses.replace(sn, amplitude=tuple(float(v) for v in scale * np.asarray(sn.amplitude)),
                                           noise_std=tuple(float(v) for v in scale * np.asarray(sn.noise_std))),
        gust=dataclasses.replace(gust, std=tuple(float(v) for v in scale * np.asarray(gust.std))),
    )  # fmt: skip
    return dataclasses.replace(base, params=params, disturbances=disturbances, airframe=af.name)
