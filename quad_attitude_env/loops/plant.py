"""The attitude plant of one axis and the margins of a discrete loop around it (policy-agnostic).

:mod:`quad_attitude_env.loops.linear` linearizes any policy and closes it around :func:`attitude_plant`;
:func:`loop_margins` reads gain, phase and delay margins off a loop transfer function. The plant model and the
margins' definitions are documented in :mod:`controllers.margins` (which re-exports these names with the classical
laws' analytic loops).
"""

from __future__ import annotations

import math
from typing import Any

import control
import numpy as np
import scipy.linalg
import scipy.optimize

from ..scenarios import Scenario
from ..task import AttitudeTask

AXES = ("roll", "pitch", "yaw")
MARGIN_KEYS = ("gain_margin_db", "phase_margin_deg", "delay_margin_s", "crossover_rad_s")


# ---- plant ------------------------------------------------------------------------------------------------
def zoh_with_delay(a: np.ndarray, b: np.ndarray, c: np.ndarray, dt: float, delay_s: float = 0.0) -> control.StateSpace:
    """Exact zero-order-hold discretization at ``dt`` [s] of ``ẋ = A·x + B·u(t − delay_s)``, ``y = C·x`` (SISO
    input). With ``delay_s = m·dt + τ'`` (0 ≤ τ' < dt) the input history ``u[k−1] … u[k−m−1]`` joins the state:
    ``x⁺ = Φ·x + Γ0·u[k − m] + Γ1·u[k − m − 1]``, Φ = e^{A·dt}, Γ0 = ∫_0^{dt−τ'} e^{A·s} ds·B,
    Γ1 = e^{A·(dt−τ')}·∫_0^{τ'} e^{A·s} ds·B."""
    if not math.isfinite(delay_s) or delay_s < 0:
        raise ValueError(f"delay_s must be a finite number >= 0, got {delay_s!r}")
    a, b, c = np.atleast_2d(a).astype(float), np.reshape(b, (-1, 1)).astype(float), np.atleast_2d(c).astype(float)
    n = a.shape[0]
    m = int(math.floor(delay_s / dt + 1e-12))
    frac = max(delay_s - m * dt, 0.0)

    def phi_gamma(h: float) -> tuple[np.ndarray, np.ndarray]:
        blk = np.zeros((n + 1, n + 1))
        blk[:n, :n], blk[:n, n:] = a * h, b * h
        e = scipy.linalg.expm(blk)
        return e[:n, :n], e[:n, n:]

    phi, _ = phi_gamma(dt)
    phi_rest, gamma0 = phi_gamma(dt - frac)
    _, gamma_frac = phi_gamma(frac)
    gamma1 = phi_rest @ gamma_frac
    # state: x (n), then the input history u[k-1], ..., u[k-m-1] (m + 1 values)
    h = m + 1
    ad = np.zeros((n + h, n + h))
    bd = np.zeros((n + h, 1))
    ad[:n, :n] = phi
    taps = {m: gamma0, m + 1: gamma1}  # input delayed by j steps enters through taps[j]
    for j, g in taps.items():
        if j == 0:
            bd[:n] += g
        else:
            ad[:n, n + j - 1 : n + j] += g
    bd[n, 0] = 1.0
    for j in range(1, h):
        ad[n + j, n + j - 1] = 1.0
    cd = np.hstack((c, np.zeros((c.shape[0], h))))
    return control.ss(ad, bd, cd, np.zeros((c.shape[0], 1)), dt)


def attitude_plant(
    inertia: float, motor_tau: float, torque_per_u: float, dt: float, delay_s: float = 0.0
) -> control.StateSpace:
    """One axis's discrete plant from the law's output u to (θ [rad], ω [rad/s]): torque ``torque_per_u·u``
    [N·m] through the rotor lag ``1/(τ_m·s + 1)``, the body ``1/(J·s)`` and ``1/s``, ZOH at ``dt`` with the
    loop delay ``delay_s`` [s] (:func:`zoh_with_delay`). States (τ, ω, θ)."""
    a = np.array([[-1.0 / motor_tau, 0.0, 0.0], [1.0 / inertia, 0.0, 0.0], [0.0, 1.0, 0.0]])
    b = np.array([torque_per_u / motor_tau, 0.0, 0.0])
    c = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
    return zoh_with_delay(a, b, c, dt, delay_s)


def nominal_latency_s(scenario: Scenario) -> float:
    """The scenario's nominal loop latency [s]: actuation + sensing of its ``latency`` disturbance model if it
    has one and it is enabled (a ``(low, high)`` range counts as its midpoint), else 0."""
    latency = getattr(scenario.disturbances, "latency", None)
    if latency is None or not getattr(latency, "enabled", True):
        return 0.0
    total = 0.0
    for name in ("actuation_s", "sensing_s"):
        v = getattr(latency, name, 0.0)
        total += float(np.mean(v)) if np.ndim(v) else float(v)
    return total


# ---- margins ----------------------------------------------------------------------------------------------
N_GRID = 4000
"""Log-spaced frequencies from :data:`W_MIN` to the Nyquist frequency on which crossings are bracketed."""
W_MIN = 1e-3
"""Lowest frequency searched for crossings [rad/s]."""


def _crossings(f, w: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Roots of the scalar function ``f`` bracketed by the sign changes of ``values = f(w)`` (refined by Brent)."""
    idx = np.nonzero(np.sign(values[:-1]) * np.sign(values[1:]) < 0)[0]
    return np.array([scipy.optimize.brentq(f, w[i], w[i + 1], xtol=1e-12, rtol=1e-13) for i in idx])


def frequency_response(loop: control.StateSpace, w: np.ndarray) -> np.ndarray:
    """``L(exp(jω·dt))`` of a discrete SISO state-space ``loop`` at frequencies ``w`` [rad/s], exactly
    (``C·(zI − A)⁻¹·B + D``, one batched solve; python-control's evaluation solves one frequency at a time)."""
    z = np.exp(1j * np.asarray(w, dtype=float).reshape(-1) * float(loop.dt))
    a, b, c, d = (np.asarray(m, dtype=float) for m in (loop.A, loop.B, loop.C, loop.D))
    resolvent = z[:, None, None] * np.eye(a.shape[0]) - a
    x = np.linalg.solve(resolvent, np.broadcast_to(b.astype(complex), (z.size, *b.shape)))
    return (c @ x)[:, 0, 0] + d[0, 0]


def loop_margins(loop: control.StateSpace) -> dict[str, Any]:
    """Margins of a discrete SISO loop ``loop`` (negative feedback ``1/(1 + L)``); keys :data:`MARGIN_KEYS`
    plus ``closed_loop_stable`` (definitions in the module docstring).

    The crossings are found on the exact frequency response ``L(exp(jω·dt))`` of the state-space model
    (bracketed on a log grid, refined by Brent's method), not by ``control.stability_margins``: python-control
    0.10.2 loses or misplaces crossings on these loops once a fractional delay is in (its polynomial method
    finds no gain crossing with 12.3 ms and a phase margin of −9.6° instead of 12.1° with 20 ms; its FRD
    method interpolates), while it agrees with the exact response to 1e-3° without delay."""
    dt = float(loop.dt)
    response = lambda x: complex(frequency_response(loop, np.array([x]))[0])  # noqa: E731
    w = np.geomspace(W_MIN, np.pi / dt * (1.0 - 1e-9), N_GRID)
    h = frequency_response(loop, w)
    w_gain = _crossings(lambda x: abs(response(x)) - 1.0, w, np.abs(h) - 1.0)
    w_phase = _crossings(lambda x: response(x).imag, w, h.imag)
    at_phase = np.array([response(x) for x in w_phase])
    gains = list(-1.0 / at_phase[at_phase.real < 0].real)  # critical gain factors on the negative real axis
    at_nyquist = frequency_response(loop, np.array([np.pi / dt]))[
        0
    ].real  # z = −1 is real: a crossing exactly at the Nyquist frequency
    if at_nyquist < 0:
        gains.append(-1.0 / at_nyquist)
    gain_margin = float(np.min(np.abs(20.0 * np.log10(gains)))) if gains else math.inf
    if w_gain.size:
        pm = np.array([180.0 + math.degrees(np.angle(response(x))) for x in w_gain])  # in (0, 360]
        i = int(np.argmin(np.where(pm > 180.0, pm - 360.0, pm)))
        phase_margin, crossover = float(pm[i] - 360.0 if pm[i] > 180.0 else pm[i]), float(w_gain[i])
        delay_margin = float(np.min(np.deg2rad(np.mod(pm, 360.0)) / w_gain))
    else:
        phase_margin, crossover, delay_margin = math.inf, math.nan, math.inf
    closed = control.feedback(loop, 1)
    radius = float(np.abs(closed.poles()).max())
    stable = radius < 1.0
    if not stable:
        gain_margin, delay_margin = -gain_margin, 0.0
    return {
        "gain_margin_db": gain_margin,
        "phase_margin_deg": phase_margin,
        "delay_margin_s": delay_margin,
        "crossover_rad_s": crossover,
        "closed_loop_stable": stable,
        "spectral_radius": radius,
    }


def _plant_of(env) -> tuple[Scenario, np.ndarray]:
    """(scenario, env torque scale [N·m per unit action]) of a gym env, a vector env or a :class:`Scenario`."""
    if isinstance(env, Scenario):
        return env, np.asarray(AttitudeTask(env).torque_scale, dtype=float)
    base = getattr(env, "unwrapped", env)
    return base.scenario, np.asarray(base.torque_scale, dtype=float)
