"""Model-free margins of any policy, measured in the simulator: break the loop at the actuator, and add delay.

Two measurements, neither of which looks inside the policy:

- **Loop transfer** (:func:`loop_response`), the break-the-loop measurement of a real flight controller's
  frequency-response tools: while the policy flies a scenario, a small sinusoid ``d = A·sin(ω·t)`` is added to
  one axis' action at the actuator. The plant gets ``u = a + d``; the policy's ``prev_action`` still shows its own
  command ``a`` (the same break point as the linear model of :mod:`controllers.linear`). The loop transfer across
  the injection is ``L(jω) = −A_a(ω)/A_u(ω)``, the ratio of the Fourier coefficients of ``a`` and ``u`` at ω over
  the episode after its first :data:`SETTLE_S` seconds, summed over seeds. For a nonlinear policy this is its
  describing function at the amplitude it flies at, with the other two axes closed. :func:`response_margins`
  reads the gain, phase and delay margins off it (crossings interpolated between the measured frequencies,
  log-magnitude and unwrapped phase linear in log ω).
- **Delay tolerance** (:func:`delay_tolerance`): the policy on episodes of the scenario with its actuation latency
  shifted by 0, 2.5, 5, … ms (the env's latency model, the physics substep's resolution at 100 Hz): the largest
  shift before the first one at which an episode crashes (``stable_s``) and before the first one at which an
  episode crashes or the mean RMSE exceeds twice the policy's own at zero shift (``tolerance_s``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..metrics import rmse_deg
from ..perturbations import ROBUSTNESS_AXES
from ..rollout import METRICS, rollout_batch
from ..scenarios import Scenario, make_scenario
from ..task import OBS_SLICES

_PREV = OBS_SLICES["prev_action"]
AXES = ("roll", "pitch", "yaw")

SETTLE_S = 2.0
"""Seconds at the start of each episode left out of the loop-transfer estimate (the initial transient)."""
AMPLITUDE = 0.02
"""Default injection amplitude [normalized action] (2 % of the torque authority)."""
N_FREQUENCIES = 24
"""Default number of injection frequencies (log-spaced on the analysis window's Fourier grid)."""
LATENCY_STEP_MS = 2.5
"""Resolution of the delay-tolerance sweep [ms]: the physics substep at 100 Hz with 4 substeps."""


def frequency_grid(scenario: Scenario, n: int = N_FREQUENCIES, low: float = 3.0, high: float = 300.0) -> np.ndarray:
    """``n`` injection frequencies [rad/s] from ``low`` to ``high`` (below Nyquist), log-spaced and rounded to the
    Fourier grid of the analysis window (a whole number of periods in it, so neighbours do not leak)."""
    steps = int(round(scenario.episode_seconds / scenario.dt)) - int(round(SETTLE_S / scenario.dt))
    if steps < 16:
        raise ValueError(f"episode_seconds must leave at least 16 steps after {SETTLE_S} s, got {steps}")
    base = 2 * np.pi / (steps * scenario.dt)
    nyquist = np.pi / scenario.dt
    k = np.unique(np.round(np.geomspace(low, min(high, 0.95 * nyquist), n) / base).astype(int))
    return k[k >= 1] * base


class _Injector:
    """The policy with a sinusoid added to its action: row ``i`` injects ``amplitude·sin(w[i]·t)`` on
    ``axis[i]``, and sees its own last command (not command + injection) as ``prev_action``."""

    def __init__(self, policy: Any, axis: np.ndarray, w: np.ndarray, amplitude: float, dt: float):
        self.policy, self.axis, self.w, self.amplitude, self.dt = policy, axis, w, float(amplitude), float(dt)
        self.commands: list[np.ndarray] = []
        self._k, self._last = 0, None

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.array(observation, dtype=np.float32, copy=True)
        if self._last is not None:
            obs[:, _PREV] = self._last
        action, state = self.policy.predict(obs, state=state, episode_start=episode_start, deterministic=True)
        action = np.asarray(action, dtype=np.float64).reshape(-1, 3)
        self._last = action.astype(np.float32)
        self.commands.append(action.copy())
        d = np.zeros_like(action)
        d[np.arange(len(action)), self.axis] = self.amplitude * np.sin(self.w * self._k * self.dt)
        self._k += 1
        return action + d, state


def loop_response(
    policy: Any,
    scenario: str | Scenario = "default",
    seeds: Sequence[int] = range(10000, 10004),
    frequencies: Sequence[float] | None = None,
    amplitude: float = AMPLITUDE,
) -> dict[str, Any]:
    """The measured loop transfer per axis (module docstring): ``{"frequencies_rad_s", "amplitude", "seeds",
    axis: {"response": [[re, im] per frequency], "crashed": episodes with a crash, per frequency}}``; a frequency
    at which every episode crashed has a NaN response."""
    scn = make_scenario(scenario) if isinstance(scenario, str) else scenario
    if not (math.isfinite(amplitude) and 0 < amplitude <= 0.5):
        raise ValueError(f"amplitude must be in (0, 0.5] (normalized action), got {amplitude!r}")
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("seeds must not be empty")
    w = frequency_grid(scn) if frequencies is None else np.asarray(frequencies, dtype=float)
    rows = [(j, wi, s) for j in range(3) for wi in w for s in seeds]
    axis = np.array([r[0] for r in rows])
    omega = np.array([r[1] for r in rows])
    injector = _Injector(policy, axis, omega, amplitude, scn.dt)
    trajectories = rollout_batch(injector, None, [r[2] for r in rows], scenario=scn, record=["action"])
    commands = np.stack(injector.commands, axis=1)  # (rows, T, 3)
    first = int(round(SETTLE_S / scn.dt))
    out: dict[str, Any] = {"frequencies_rad_s": [float(x) for x in w], "amplitude": float(amplitude), "seeds": seeds}
    for j, name in enumerate(AXES):
        response, crashed = [], []
        for wi in w:
            num = den = 0j
            crashes = 0
            for i, (ax, wr, _) in enumerate(rows):
                if ax != j or wr != wi:
                    continue
                traj = trajectories[i]
                if traj.terminated:
                    crashes += 1
                    continue
                t = np.arange(first, len(traj.time))
                phasor = np.exp(-1j * wi * t * scn.dt)
                num += np.sum(commands[i, t, j] * phasor)
                den += np.sum(np.asarray(traj.action)[t, j] * phasor)
            value = -num / den if den != 0 else complex(np.nan, np.nan)
            response.append([float(value.real), float(value.imag)])
            crashed.append(crashes)
        out[name] = {"response": response, "crashed": crashed}
    return out


def response_margins(frequencies: Sequence[float], response: Sequence[complex]) -> dict[str, Any]:
    """Gain, phase and delay margins and the crossover read off a measured loop transfer ``response`` (complex, or
    ``[re, im]`` pairs) at ``frequencies`` [rad/s], with the definitions of :func:`controllers.margins.loop_margins`
    (the smallest phase margin over the gain crossings, the delay margin min PM_i/ω_i, the gain margin closest to
    1 over the phase crossings). A loop whose gain never crosses 1 in the band has infinite phase and delay
    margins; NaN responses are left out."""
    w = np.asarray(frequencies, dtype=float)
    h = np.asarray(response)
    h = h[:, 0] + 1j * h[:, 1] if h.ndim == 2 else h.astype(complex)
    h = h.astype(complex)
    keep = np.isfinite(h) & (np.abs(h) > 0)
    w, h = w[keep], h[keep]
    out = {"gain_margin_db": math.inf, "phase_margin_deg": math.inf, "delay_margin_s": math.inf,
           "crossover_rad_s": math.nan}  # fmt: skip
    if w.size < 2:
        return out
    lw, mag, phase = np.log(w), np.log(np.abs(h)), np.unwrap(np.angle(h))
    pms, wcs = [], []
    for i in np.nonzero(np.sign(mag[:-1]) * np.sign(mag[1:]) < 0)[0]:
        f = mag[i] / (mag[i] - mag[i + 1])
        wc = math.exp(lw[i] + f * (lw[i + 1] - lw[i]))
        ph = phase[i] + f * (phase[i + 1] - phase[i])
        pms.append(math.degrees((ph + np.pi) % (2 * np.pi)))  # in [0, 360)
        wcs.append(wc)
    if pms:
        pm = np.array(pms)
        signed = np.where(pm > 180.0, pm - 360.0, pm)
        i = int(np.argmin(signed))
        out["phase_margin_deg"], out["crossover_rad_s"] = float(signed[i]), float(wcs[i])
        out["delay_margin_s"] = float(np.min(np.deg2rad(pm) / np.array(wcs)))
    gains = []
    wrapped = phase % (2 * np.pi) - np.pi  # the phase's distance from −180° (mod 360°), in [−π, π)
    for i in np.nonzero((np.sign(wrapped[:-1]) != np.sign(wrapped[1:])) & (np.abs(np.diff(wrapped)) < np.pi))[0]:
        f = wrapped[i] / (wrapped[i] - wrapped[i + 1])
        g = math.exp(mag[i] + f * (mag[i + 1] - mag[i]))
        gains.append(abs(20.0 * math.log10(1.0 / g)))
    if gains:
        out["gain_margin_db"] = float(min(gains))
    return out


def axis_margins(response: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Per axis the margins read off a :func:`loop_response` (:func:`response_margins`) with ``crashed``, the count
    of its crashed injection episodes; all zero where more than half of them crashed (the loop does not survive
    the measurement)."""
    w = response["frequencies_rad_s"]
    out = {}
    for axis in AXES:
        crashed = sum(response[axis]["crashed"])
        if crashed > len(w) * len(response["seeds"]) / 2:
            out[axis] = {"gain_margin_db": 0.0, "phase_margin_deg": 0.0, "delay_margin_s": 0.0,
                         "crossover_rad_s": math.nan, "crashed": crashed}  # fmt: skip
        else:
            out[axis] = {**response_margins(w, response[axis]["response"]), "crashed": crashed}
    return out


def measured_delay_margin(
    policy: Any, scenario: str | Scenario = "default", seeds: Sequence[int] = range(10000, 10004)
) -> float:
    """The worst axis' delay margin [s] of the loop :func:`loop_response` measures (:func:`axis_margins`)."""
    return float(min(m["delay_margin_s"] for m in axis_margins(loop_response(policy, scenario, seeds)).values()))


def latency_scenario(base: Scenario, extra_ms: float) -> Scenario:
    """``base`` with its actuation-latency range shifted by ``extra_ms`` [ms] (the robustness suite's axis)."""
    axis = next(a for a in ROBUSTNESS_AXES if a.name == "actuation_latency")
    return axis.scenario(base, float(extra_ms)) if extra_ms else base


def delay_tolerance(
    policy: Any,
    scenario: str | Scenario = "default",
    seeds: Sequence[int] = range(10000, 10008),
    max_ms: float = 50.0,
    ratio: float = 2.0,
) -> dict[str, Any]:
    """The empirical delay tolerance (module docstring) over extra actuation latency 0, 2.5, …, ``max_ms``:
    ``stable_s`` and ``tolerance_s`` [s] (``censored`` when no shift up to ``max_ms`` failed: the values are
    then lower bounds), and per shift the mean RMSE [deg] and the crashed episodes."""
    scn = make_scenario(scenario) if isinstance(scenario, str) else scenario
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("seeds must not be empty")
    if not (math.isfinite(max_ms) and max_ms >= LATENCY_STEP_MS):
        raise ValueError(f"max_ms must be a finite number >= {LATENCY_STEP_MS}, got {max_ms!r}")
    if not ratio > 1:
        raise ValueError(f"ratio must be > 1, got {ratio!r}")
    levels = np.arange(0.0, max_ms + 1e-9, LATENCY_STEP_MS)
    rmse, crashed = [], []
    stable = tolerance = None
    for i, ms in enumerate(levels):
        trajs = rollout_batch(policy, None, seeds, scenario=latency_scenario(scn, ms), record=METRICS)
        errors = [float(np.mean(rmse_deg(t.angle_error))) for t in trajs]
        rmse.append(float(np.mean(errors)))
        crashed.append(int(sum(t.terminated for t in trajs)))
        previous = float(levels[i - 1]) / 1e3 if i else 0.0
        if stable is None and crashed[-1]:
            stable = previous
        if tolerance is None and (crashed[-1] or rmse[-1] > ratio * rmse[0]):
            tolerance = previous
        if stable is not None and tolerance is not None:
            break
    censored = stable is None or tolerance is None
    top = float(levels[len(rmse) - 1]) / 1e3
    return {
        "stable_s": top if stable is None else stable,
        "tolerance_s": top if tolerance is None else tolerance,
        "censored": bool(censored),
        "extra_ms": [float(x) for x in levels[: len(rmse)]],
        "rmse_mean_deg": rmse,
        "crashed": crashed,
        "ratio": float(ratio),
        "seeds": seeds,
    }
