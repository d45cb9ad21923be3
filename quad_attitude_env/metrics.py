"""Per-episode metrics (pure NumPy functions) and :func:`episode_metrics`, the one ``episodes.csv`` row of a
trajectory; the statistics over episodes live in :mod:`quad_attitude_env.evaluation.statistics`.

Every function here is the definition the README and ``episodes.csv`` refer to. Signals are sampled at the
control rate: row ``k`` of a ``(T, 3)`` array is the state after control step ``k + 1`` (time ``(k + 1)·dt``),
columns are the axes (roll φ, pitch θ, yaw ψ) or (p, q, r).

Prescribed-performance envelopes use the paper's parameters: angles ``ρ0 = 0.1 rad, ρ∞ = 0.03 rad, l = 1 /s``;
rates ``ρ0 = 1 rad/s, ρ∞ = 0.03 rad/s, l = 4 /s``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .step_response import step_response_metrics

if TYPE_CHECKING:  # pragma: no cover
    from .rollout import Trajectory

__all__ = [
    "ANGLE_ENVELOPE",
    "AXES",
    "RATE_ENVELOPE",
    "SETTLING_BAND",
    "SETTLING_DWELL",
    "Envelope",
    "control_effort",
    "control_energy",
    "envelope_violation",
    "episode_metrics",
    "max_abs_deg",
    "rmse_deg",
    "settling_time",
]

AXES = ("roll", "pitch", "yaw")


@dataclass(frozen=True)
class Envelope:
    """Prescribed-performance bound ``ρ(t) = (ρ0 − ρ∞)·exp(−l·t) + ρ∞`` (the paper's performance function)."""

    rho0: float
    """Initial bound ρ0 [rad or rad/s]."""
    rho_inf: float
    """Steady-state bound ρ∞ [rad or rad/s]."""
    decay: float
    """Decay rate l [1/s]."""

    def __call__(self, t: np.ndarray | float) -> np.ndarray:
        return rho(np.asarray(t, dtype=float), self.rho0, self.rho_inf, self.decay)


def rho(t, rho0, rho_inf, decay, exp=np.exp):
    """The paper's performance function ``ρ(t) = (ρ0 − ρ∞)·exp(−l·t) + ρ∞`` [rad or rad/s] at time ``t`` [s].

    Elementwise on whatever operands it gets: numpy arrays (broadcasting per-axis bounds against times) or
    Python floats, with ``exp`` the matching exponential (the controllers pass their float-path ``exp``)."""
    return (rho0 - rho_inf) * exp(-decay * t) + rho_inf


ANGLE_ENVELOPE = Envelope(0.1, 0.03, 1.0)
"""The paper's Euler-angle envelope ρ1(t) [rad]."""
RATE_ENVELOPE = Envelope(1.0, 0.03, 4.0)
"""The paper's body-rate envelope ρ2(t) [rad/s]."""
SETTLING_BAND = ANGLE_ENVELOPE.rho_inf
"""Default settling band: the steady angle envelope ρ∞ = 0.03 rad (1.72°)."""
SETTLING_DWELL = 1.0
"""Default shortest final stretch inside the band that counts as settled [s]."""


def rmse_deg(error: np.ndarray) -> np.ndarray:
    """Root-mean-square of the angle error per axis, in degrees: ``sqrt(mean_k e_k²)``.

    ``error`` is (T, 3) [rad] (or (T,)); returns (3,) [deg]. A sinusoid of amplitude A gives A/√2 over whole
    periods. NaN for an empty signal.
    """
    e = np.asarray(error, dtype=float)
    if e.shape[0] == 0:
        return np.full(e.shape[1:], np.nan)
    return np.rad2deg(np.sqrt(np.mean(e * e, axis=0)))


def max_abs_deg(error: np.ndarray) -> np.ndarray:
    """Maximum absolute angle error per axis, in degrees: ``max_k |e_k|`` (the paper's "MAE").

    ``error`` (T, 3) [rad] → (3,) [deg]; NaN for an empty signal.
    """
    e = np.asarray(error, dtype=float)
    if e.shape[0] == 0:
        return np.full(e.shape[1:], np.nan)
    return np.rad2deg(np.max(np.abs(e), axis=0))


def settling_time(
    error: np.ndarray,
    time: np.ndarray,
    band: float = SETTLING_BAND,
    horizon: float | None = None,
    min_dwell: float = SETTLING_DWELL,
) -> tuple[float, bool]:
    """Settling time [s] and whether the error settled.

    Definition: the earliest sample time ``t_s`` such that at every sample from ``t_s`` to the end of the
    episode **all** axes satisfy ``|e_j(t)| < band`` (default ρ∞ = 0.03 rad = 1.72°), provided that this final
    stretch lasts at least ``min_dwell`` (default 1 s; a brief entry just before the end does not count). If the
    signal starts inside the band and never leaves it, ``t_s`` is the first sample time. Otherwise (never
    settled, or the episode ended by a crash) the time is censored: ``horizon`` (the full episode length;
    default the last sample time) is returned with ``settled = False``.

    ``error`` (T, 3) or (T,) [rad], ``time`` (T,) [s].
    """
    e = np.abs(np.asarray(error, dtype=float))
    t = np.asarray(time, dtype=float)
    if horizon is None:
        horizon = float(t[-1]) if t.size else float("nan")
    if e.shape[0] == 0:
        return float(horizon), False
    inside = e < band
    if inside.ndim > 1:
        inside = inside.all(axis=1)
    if not inside[-1]:
        return float(horizon), False
    outside = np.flatnonzero(~inside)
    first = 0 if outside.size == 0 else outside[-1] + 1
    if t[-1] - t[first] < min_dwell - 1e-9 or t[-1] < horizon - 1e-9:
        return float(horizon), False
    return float(t[first]), True


def control_effort(torque: np.ndarray, dt: float) -> float:
    """Control effort [N·m]: RMS over the episode of the commanded body-torque norm,
    ``sqrt((1/T)·Σ_k ‖τ_k‖²·dt)`` with ``T = n·dt`` — i.e. ``sqrt(mean_k ‖τ_k‖²)``.

    The paper's Table 2 reports "Control Effort (Norm)" without saying which norm or units; this is our
    choice. ``torque`` (T, 3) [N·m], the commanded torque ``action · torque_scale``.
    """
    tau = np.asarray(torque, dtype=float)
    if tau.shape[0] == 0:
        return float("nan")
    del dt  # the RMS does not depend on the step; kept in the signature to match control_energy
    return float(np.sqrt(np.mean(np.sum(tau * tau, axis=1))))


def control_energy(torque: np.ndarray, dt: float) -> float:
    """Integrated squared torque ``∫ ‖τ‖² dt ≈ Σ_k ‖τ_k‖²·dt`` [N²·m²·s] (a second reading of "effort")."""
    tau = np.asarray(torque, dtype=float)
    return float(np.sum(tau * tau) * dt)


def envelope_violation(error: np.ndarray, time: np.ndarray, envelope: Envelope) -> float:
    """Fraction of samples (0..1) at which **any** axis is on or outside the envelope: ``|e_j(t)| ≥ ρ(t)``.

    ``error`` (T, 3) or (T,), ``time`` (T,) [s] (episode time, so ρ starts at ρ0 at t = 0). NaN if empty.
    """
    e = np.abs(np.asarray(error, dtype=float))
    if e.shape[0] == 0:
        return float("nan")
    rho = envelope(np.asarray(time, dtype=float))
    out = e >= (rho[:, None] if e.ndim > 1 else rho)
    if out.ndim > 1:
        out = out.any(axis=1)
    return float(np.mean(out))


def episode_metrics(traj: Trajectory, settling_band: float = SETTLING_BAND) -> dict[str, Any]:
    """One ``episodes.csv`` row (without wall time) for a :class:`~quad_attitude_env.rollout.Trajectory`; the
    columns are documented in :data:`quad_attitude_env.columns.COLUMN_DOCS`. ``settling_band`` [rad]."""
    rmse = rmse_deg(traj.angle_error)
    maxerr = max_abs_deg(traj.angle_error)
    t_s, settled = settling_time(traj.angle_error, traj.time, band=settling_band, horizon=traj.horizon)
    rate_t, rate_err, which = traj.rate_error()
    row: dict[str, Any] = {
        "policy": traj.policy,
        "episode": traj.episode,
        "seed": traj.seed,
        "fingerprint": traj.fingerprint,
    }
    for j, axis in enumerate(AXES):
        row[f"rmse_{axis}_deg"] = float(rmse[j])
    row["rmse_mean_deg"] = float(np.mean(rmse))
    for j, axis in enumerate(AXES):
        row[f"maxerr_{axis}_deg"] = float(maxerr[j])
    row.update(
        settling_time_s=t_s,
        settled=int(settled),
        effort=control_effort(traj.torque_cmd, traj.dt),
        energy=control_energy(traj.torque_cmd, traj.dt),
        envelope_violation_angle=envelope_violation(traj.angle_error, traj.time, ANGLE_ENVELOPE),
        envelope_violation_rate=envelope_violation(rate_err, rate_t, RATE_ENVELOPE),
        rate_reference=which,
        steps=len(traj.time),
    )
    row["return"] = float(np.sum(traj.reward))
    row["terminated"] = int(traj.terminated)
    # the true angles as reference − error (the error is wrapped; step_response wraps again): the same in every
    # recording mode
    row.update(step_response_metrics(traj.time, traj.reference, traj.reference - traj.angle_error))
    return row
