"""Stability margins of attitude loops: the margins of a discrete loop, the plant model, and the analytic loops
of the classical laws.

:func:`controllers.linear.stability_margins` takes any policy (linearized at its hover operating point by its own
Jacobians or, as a black box, by finite differences) and builds its loop from the plant and the margins defined
here. The analytic loops below are the reference that generic path is tested against (:func:`analytic_margins`,
relative difference ≤ 1e-3), and the tuner's fast path.

Per axis (roll, pitch, yaw) the loop is broken at the actuator (the plant input, the standard place for a
cascade) and its discrete loop transfer function ``L(z) = C_θ(z)·P_θ(z) + C_ω(z)·P_ω(z)`` is formed (python-control
state-space models; the controller realized with the law's own states, so no mode is duplicated):

- **Controller** ``u = −C_θ(z)·θ − C_ω(z)·ω`` (reference and feedforward set to zero: they do not enter the
  loop), the exact difference equations of the code at the control step ``dt``:

  - :class:`~controllers.pid.CascadePID`: ``C_ω = K_p + K_i·dt/(z − 1) + K_d·a·(z − 1)/(dt·(z − (1 − a)))``
    (left-rectangle integrator; D on the measurement through the first-order low-pass ``a``), and
    ``C_θ = K_att·(K_p + K_i·dt/(z − 1))``. Rate limit, integrator clamp and anti-windup are inactive.
  - :class:`~controllers.ppn_pi.PPNPICascade`: Γ'(0) = 1 and ρ = ρ∞ (t → ∞), so each loop is a PI on the
    normalized error: ``C_ω = (K_P + K_I·dt/(z − 1))/ρ2∞``, ``C_θ = C_ω·(Λ_P + Λ_I·dt/(z − 1))/ρ1∞``. The Υ clip
    and anti-windup are inactive.

- **Plant** per axis, from the law's output u to the measured angle θ and rate ω: the torque J·u (or u for
  "torque" units; exactly ``action scale × env torque_scale``) passes the rotor lag ``1/(τ_m·s + 1)``, then the
  rigid body ``1/(J·s)`` and ``1/s``. The rotor lag is first order in rotor speed n, and torque is linear in
  n² (``τ = B·n²``); linearized around hover (``δ(n²) = 2·n_h·δn``) the mixer's n² → n map and the rotor map
  cancel, so the small-signal torque-command → torque path is the lag itself (tested against the kernel's
  mixer and derivative). Gyroscopic coupling ``(J_y − J_z)·q·r`` vanishes at zero rate. Nominal τ_m and J
  come from the scenario's :class:`~quad_attitude_env.params.QuadParams`.
- **Zero-order hold and latency**: the plant is discretized exactly (ZOH at ``dt``) with the loop's pure delay
  ``τ_d`` (the scenario's nominal actuation + sensing latency, if its disturbances have a ``latency`` model;
  a ``(low, high)`` range counts as its midpoint) folded in exactly, fractional part included
  (Åström & Wittenmark, *Computer-Controlled Systems*, §2.3): ``x⁺ = Φ·x + Γ0·u[k − m] + Γ1·u[k − m − 1]``
  with ``τ_d = m·dt + τ'``.

**Margins** (all crossings of L's exact frequency response, see :func:`loop_margins`):

- ``gain_margin_db``: the factor closest to 1, up or down, by which the loop gain can change before the closed
  loop goes unstable (crossings of the negative real axis, z = −1 included), as |20·log10| [dB] (a cascade
  with integrators is conditionally stable: too little gain destabilizes it too).
- ``phase_margin_deg``: the smallest phase margin over the gain crossings [deg].
- ``delay_margin_s``: the extra loop delay that destabilizes: min over the gain crossings ω_i of
  ``PM_i/ω_i`` [s] (PM_i in [0, 2π); frequencies in rad/s on ``z = exp(jω·dt)``, so an extra delay of
  k control steps multiplies L by ``z^−k = exp(−jω·k·dt)`` exactly, and the loop goes unstable at the first
  k·dt above this value).
- ``crossover_rad_s``: the gain crossover frequency of the smallest phase margin [rad/s].
- ``closed_loop_stable``: whether ``1/(1 + L)`` has all poles inside the unit circle. If not, the margins are
  meaningless and reported as ``gain_margin_db = −|…|``, the raw phase margin, ``delay_margin_s = 0``.
- ``spectral_radius``: the largest closed-loop pole magnitude |z| (< 1 stable): how far an unstable loop is
  from stability (the tuner's constraint grades unstable candidates by it).
"""

from __future__ import annotations

from typing import Any

import control
import numpy as np

from quad_attitude_env.loops.plant import (  # noqa: F401  (re-exported: the plant and the margins live in the core)
    AXES,
    MARGIN_KEYS,
    N_GRID,
    W_MIN,
    _crossings,
    _plant_of,
    attitude_plant,
    frequency_response,
    loop_margins,
    nominal_latency_s,
    zoh_with_delay,
)
from quad_attitude_env.scenarios import Scenario

from .laws import law_of


# ---- controllers ------------------------------------------------------------------------------------------
def discrete_pi(kp: float, ki: float, dt: float) -> control.StateSpace:
    """``kp + ki·dt/(z − 1)``: a PI with the controllers' left-rectangle integrator (state: the integral)."""
    return control.ss([[1.0]], [[dt]], [[ki]], [[kp]], dt)


def fed_by(system: control.StateSpace, weights: tuple[float, float]) -> control.StateSpace:
    """``system`` fed by ``weights[0]·θ + weights[1]·ω``: a 1×2 system on (θ, ω) with ``system``'s states."""
    w = np.array([weights], dtype=float)
    return control.ss(system.A, system.B @ w, system.C, system.D @ w, system.dt)


def controller_row(controller, axis: int) -> control.StateSpace:
    """The law of one axis linearized at zero error as a 1×2 discrete system K with ``u = −K·(θ, ω)`` (see the
    module docstring), realized with the law's own states (no duplicated integrator): its law's ``linear_row``
    (:mod:`controllers.laws`); a law without one gets its margins from :mod:`controllers.linear`
    (:func:`analytic_margins`)."""
    law = law_of(controller)
    if law is None:
        raise TypeError(f"controller_row needs a registered classical law, got {type(controller).__name__}")
    if law.linear_row is None:
        raise TypeError(f"law {law.name!r} has no analytic loop (its margins come from controllers.linear)")
    return law.linear_row(controller, axis)


def loop_transfer(controller, env, axis: int, extra_delay_s: float = 0.0) -> control.StateSpace:
    """The discrete loop transfer function L(z) of ``axis`` (0 roll, 1 pitch, 2 yaw), broken at the actuator,
    with the scenario's nominal latency plus ``extra_delay_s`` [s] in the loop."""
    scenario, torque_scale = _plant_of(env)
    if abs(scenario.dt - controller.dt) > 1e-12:
        raise ValueError(f"controller dt {controller.dt} differs from the env's control step {scenario.dt}")
    params = scenario.params
    torque_per_u = float(controller._out_scale[axis] * torque_scale[axis])
    delay = nominal_latency_s(scenario) + extra_delay_s
    plant = attitude_plant(params.inertia[axis], params.motor_tau, torque_per_u, scenario.dt, delay)
    return control.series(plant, controller_row(controller, axis))


def analytic_margins(controller, env) -> dict[str, dict[str, Any]]:
    """Per axis ("roll", "pitch", "yaw"): ``{gain_margin_db, phase_margin_deg, delay_margin_s, crossover_rad_s,
    closed_loop_stable, spectral_radius}`` of a classical ``controller`` on ``env`` (a gym env, vector env or
    :class:`Scenario`: nominal plant, control rate and latency), from the law's analytic loop at zero error
    (:func:`loop_transfer`); a law without an analytic loop (``Law.linear_row`` None) is linearized by
    :func:`controllers.linear.stability_margins` (its Jacobians, or finite differences of its ``predict``)."""
    law = law_of(controller)
    if law is not None and law.linear_row is None:
        from .linear import stability_margins

        return stability_margins(controller, env)
    return {name: loop_margins(loop_transfer(controller, env, j)) for j, name in enumerate(AXES)}


# ---- PPN-PI at its operating point ------------------------------------------------------------------------
LOOPS = ("outer", "inner")
"""PPN-PI's loops: ``outer`` (angles, Υ1 = z1/ρ1) and ``inner`` (rates, Υ2 = z2/ρ2)."""
REPRESENTATIVE_FRACTION = 0.5
"""Below this fraction of steps in its linear regime (|Υ| ≤ 1), a PPN-PI loop's zero-error margins are marked
"not representative" (it spends most of its flight where Γ is not its linearization)."""


def describing_gain(amplitude: float, upsilon_max: float, n: int = 512) -> float:
    """The sinusoidal-input describing function of the law's nonlinearity Γ(clip(Υ, ±upsilon_max)) at
    ``amplitude`` A: ``N(A) = (1/(π·A))·∫₀^{2π} Γ(clip(A·sin θ))·sin θ dθ`` (midpoint rule on ``n`` points), the
    equivalent linear gain a sinusoid of amplitude A sees (N → Γ'(0) = 1 as A → 0; below 1/A·Γ(clip) far past
    the clip)."""
    if not amplitude > 0:
        return 1.0
    theta = (np.arange(n) + 0.5) * (2.0 * np.pi / n)
    s = np.sin(theta)
    y = np.clip(amplitude * s, -upsilon_max, upsilon_max)
    g = y * (1.0 + y * y * (1.0 / 3.0 + y * y / 5.0))
    return float(np.mean(g * s) * 2.0 / amplitude)


class _UpsilonProbe:
    """A PPN-PI cascade that also keeps (Υ1, Υ2) of every ``predict`` call (its state's last normalized errors)."""

    def __init__(self, controller: Any):
        self.controller = controller
        self.upsilon: list[np.ndarray] = []

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        action, state = self.controller.predict(observation, state, episode_start, deterministic)
        self.upsilon.append(np.stack(self.controller.normalized_errors(state)))  # (2, n, 3)
        return action, state


def operating_point(controller: Any, scenario: Scenario, seeds) -> dict[str, Any]:
    """PPN-PI's loops as they fly: ``controller`` on one episode of ``scenario`` per seed (the env core's
    ``rollout_batch``), Υ1 and Υ2 of every step until each episode ends. Per loop (:data:`LOOPS`) and axis:

    - ``linear_fraction``: the fraction of steps with |Υ| ≤ 1 (where Γ is near its linearization Γ'(0) = 1);
    - ``clip_fraction``: the fraction at the Υ clip (|Υ| ≥ ``upsilon_max``; 0 without a clip);
    - ``rms``: the RMS of Υ, and ``gain``: the describing-function gain N(√2·rms) (:func:`describing_gain`) a
      sinusoid of that RMS sees;

    and ``margins``: per axis the margins of the loop with each PI scaled by its loop's ``gain``
    (:func:`stability_margins` of that effective-gain linearization, same plant and nominal latency), next to
    which the zero-error margins can be read; ``representative``: per loop and axis whether
    ``linear_fraction ≥`` :data:`REPRESENTATIVE_FRACTION`."""
    from quad_attitude_env.rollout import METRICS, rollout_batch

    if not callable(getattr(controller, "normalized_errors", None)):
        raise TypeError(f"operating_point needs a PPN-PI cascade (normalized errors), got {type(controller).__name__}")
    seeds = [int(s) for s in seeds]
    probe = _UpsilonProbe(controller)
    trajectories = rollout_batch(probe, None, seeds, scenario=scenario, fingerprints=False, record=METRICS)
    ups = np.stack(probe.upsilon)  # (T, 2, n, 3)
    clip = min(float(controller.params.upsilon_max), 1e6)
    per_loop: dict[str, dict[str, list[float]]] = {}
    for li, loop in enumerate(LOOPS):
        rows = np.concatenate([ups[: len(t.time), li, i, :] for i, t in enumerate(trajectories)])  # (steps, 3)
        mag = np.abs(rows)
        rms = np.sqrt(np.mean(rows**2, axis=0))
        per_loop[loop] = {
            "linear_fraction": np.mean(mag <= 1.0, axis=0).tolist(),
            "clip_fraction": (np.mean(mag >= clip * (1 - 1e-9), axis=0) if clip < 1e6 else np.zeros(3)).tolist(),
            "rms": rms.tolist(),
            "gain": [describing_gain(float(np.sqrt(2.0) * r), clip) for r in rms],
        }
    p = controller.params
    n1, n2 = np.asarray(per_loop["outer"]["gain"]), np.asarray(per_loop["inner"]["gain"])
    scaled = p.replace(
        lambda_p=tuple(np.asarray(p.lambda_p) * n1), lambda_i=tuple(np.asarray(p.lambda_i) * n1),
        k_p=tuple(np.asarray(p.k_p) * n2), k_i=tuple(np.asarray(p.k_i) * n2),
    )  # fmt: skip
    effective = type(controller)(scaled, dt=controller.dt, torque_scale=controller.torque_scale,
                             inertia=controller.inertia)  # fmt: skip
    return {
        "loops": per_loop,
        "representative": {
            loop: [f >= REPRESENTATIVE_FRACTION for f in per_loop[loop]["linear_fraction"]] for loop in LOOPS
        },
        "margins": analytic_margins(effective, scenario),
        "seeds": seeds,
        "steps": int(sum(len(t.time) for t in trajectories)),
    }
