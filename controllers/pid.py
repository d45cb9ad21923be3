"""Cascade PID attitude controller with the structure of real flight stacks (PX4 ``rate_control.cpp`` and
``mc_att_control``, Betaflight).

Per axis, each control step (all on the observation)::

    ω_sp  = clip(K_att·z1 [+ M(angles)·ẏ_d], ±rate_max)        attitude P -> body-rate setpoint (+ feedforward)
    ω_f   = ω_f + a·(ω − ω_f),  a = dt / (dt + 1/(2π·f_c))       first-order low-pass of the measured rate
    u     = K_p·(ω_sp − ω) + I − K_d·(ω_f − ω_f,prev)/dt          rate PID, D on the filtered measurement
    I     = clip(I + K_i·(ω_sp − ω)·dt, ±i_limit)                 unless the axis is saturated in that direction

z1 is the observation's wrapped Euler-angle error, M the Euler-rate → body-rate map
(:func:`quad_attitude_env.dynamics.euler_rates_to_body_rates`), used for the optional reference-rate
feedforward (on by default, as PX4 feeds the trajectory's rates forward). The derivative acts on the
measurement, not the error, so setpoint steps do not kick; on an episode's first step the filter starts at
the measurement. Anti-windup as in PX4: the integrator is frozen on an axis whose action is saturated in the
direction the rate error would push it, and is clamped to ±``i_limit`` always.

Units: like PPN-PI's "accel" option, ``u`` is an angular-acceleration command [rad/s²] and the torque is
J·u with the nominal inertia (default ``units="accel"``), so the gains are airframe-independent (rate-loop
crossover ≈ K_p [1/s]); ``units="torque"`` reads u as N·m. PX4's integrator scaling by error size
(``i_factor``) is left out.

Defaults: :class:`PIDParams` holds hand-set starting values (PX4's default gains converted to accel units for
this airframe, preset ``"hand"``). Two tuned presets come from ``scripts/tune_controllers.py`` on ``default``
(same method and budget as PPN-PI; ``controllers/tuned_gains.json`` holds them with provenance): ``"tuned"``
(:meth:`PIDParams.tuned`, the default of :meth:`CascadePID.from_env`), robust — tuned under the simulation
criterion of :mod:`controllers.tuning`; ``"margins"`` (:meth:`PIDParams.margins`), tuned under
stability-margin constraints at zero error on every axis; ``"nominal"`` (:meth:`PIDParams.nominal`), tuned for
RMSE alone on the earlier, latency-free ``default``, with almost no margin.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from quad_attitude_env.task import OBS_SLICES

from .base import (
    ERR_COL,
    RATE_COL,
    ArrayOps,
    BatchController,
    FloatOps,
    ParamsMixin,
    check_nonneg,
    check_positive,
    feedforward_one,
    feedforward_rows,
    load_tuned,
    pushes_saturation,
)

_RATE, _ERR = OBS_SLICES["rates"], OBS_SLICES["angle_error"]


@dataclass(frozen=True)
class PIDParams(ParamsMixin):
    """Parameters of :class:`CascadePID`. Per-axis fields are (roll, pitch, yaw); a scalar broadcasts.
    Gain units are for ``units="accel"`` (u in rad/s²); multiply by J for "torque"."""

    VECTOR_FIELDS: ClassVar[tuple[str, ...]] = ("att_p", "rate_max", "rate_p", "rate_i", "rate_d", "i_limit")

    att_p: Any = (6.5, 6.5, 2.8)
    """Attitude P gain K_att [1/s] (rate setpoint per rad of angle error; PX4 MC_ROLL_P/MC_YAW_P defaults)."""
    rate_max: Any = (3.8, 3.8, 3.5)
    """Rate setpoint limit [rad/s] (PX4 MC_ROLLRATE_MAX 220°/s, MC_YAWRATE_MAX 200°/s)."""
    rate_p: Any = (37.0, 37.0, 150.0)
    """Rate P gain K_p [rad/s² per rad/s]."""
    rate_i: Any = (50.0, 50.0, 100.0)
    """Rate I gain K_i [rad/s² per rad]."""
    rate_d: Any = (0.7, 0.7, 0.0)
    """Rate D gain K_d [rad/s² per rad/s²] (dimensionless)."""
    i_limit: Any = (75.0, 75.0, 340.0)
    """Integrator limit [rad/s²] (≈ 0.3 of full action, PX4 MC_RR_INT_LIM)."""
    d_cutoff_hz: float = 20.0
    """Cut-off of the D-term low-pass on the measured rate [Hz]."""
    feedforward: bool = True
    """Add the reference Euler rates, mapped to body rates, to the rate setpoint."""
    units: str = "accel"
    """"accel" (torque = J·u) or "torque" (u in N·m)."""

    def __post_init__(self) -> None:
        self._normalize_vectors()
        for name in ("att_p", "rate_p", "rate_i", "rate_d", "i_limit"):
            check_nonneg(name, getattr(self, name))
        check_positive("rate_max", self.rate_max)
        if not np.isfinite(self.d_cutoff_hz) or self.d_cutoff_hz <= 0:
            raise ValueError(f"d_cutoff_hz must be a finite number > 0, got {self.d_cutoff_hz!r}")
        object.__setattr__(self, "d_cutoff_hz", float(self.d_cutoff_hz))
        if not isinstance(self.feedforward, bool | np.bool_):
            raise ValueError(f"feedforward must be a bool, got {self.feedforward!r}")
        self._check_units()

    @classmethod
    def tuned(cls, path=None, **overrides: Any) -> PIDParams:
        """Robust gains: tuned on ``default`` under the simulation criterion (``scripts/tune_controllers.py``,
        :mod:`controllers.tuning`; entry ``pid_tuned`` of ``controllers/tuned_gains.json``)."""
        return cls.from_dict(load_tuned("pid_tuned", path)).replace(**overrides)

    @classmethod
    def margins(cls, path=None, **overrides: Any) -> PIDParams:
        """Gains tuned on ``default`` under stability-margin constraints at zero error (PM ≥ 45°, GM ≥ 6 dB,
        DM ≥ 15 ms; ``scripts/tune_controllers.py --criterion margins``; entry ``pid_margins``)."""
        return cls.from_dict(load_tuned("pid_margins", path)).replace(**overrides)

    @classmethod
    def nominal(cls, path=None, **overrides: Any) -> PIDParams:
        """Nominal-only gains: tuned for RMSE alone on the latency-free plant, no margin constraint (entry
        ``pid_nominal`` of ``controllers/tuned_gains.json``)."""
        return cls.from_dict(load_tuned("pid_nominal", path)).replace(**overrides)


PRESETS = {
    "tuned": PIDParams.tuned,
    "margins": PIDParams.margins,
    "nominal": PIDParams.nominal,
    "hand": PIDParams,
}
"""Named parameter sets of :meth:`CascadePID.from_env`: the robust tuned gains, the margin-tuned gains, the
nominal-only tuned gains and the hand-set defaults."""


class CascadePID(BatchController):
    """Cascade PID as an SB3 ``PolicyPredictor`` (see :mod:`controllers.base` for the protocol).

    State columns (per env): integrator I (3), filtered rate ω_f (3), started flag (1).
    """

    state_dim = 7
    GAINS = PIDParams.VECTOR_FIELDS
    PARAMS, PRESETS, DEFAULT_PRESET, LABEL = PIDParams, PRESETS, "tuned", "PID"
    TUNED_ENTRIES = {p: f"pid_{p}" for p in ("tuned", "margins", "nominal")}
    """``from_env`` presets: "tuned" (default; the simulation criterion's robust gains), "margins" (the
    margin-tuned gains), "nominal" (the nominal-only tuned gains) or "hand" (the hand-set defaults)."""

    def __init__(self, params: PIDParams | None = None, *, dt: float, torque_scale, inertia=None):
        self.params = params if params is not None else PIDParams()
        if not isinstance(self.params, PIDParams):
            raise TypeError(f"params must be a PIDParams, got {type(self.params).__name__}")
        super().__init__(dt, torque_scale, inertia, self.params.units)
        p = self.params
        self._gains = {k: np.asarray(getattr(p, k), dtype=float) for k in PIDParams.VECTOR_FIELDS}
        self._lpf = self.dt / (self.dt + 1.0 / (2.0 * np.pi * p.d_cutoff_hz))
        self._feedforward = bool(p.feedforward)
        self._pack()

    def _options(self) -> tuple:
        return (*super()._options(), self.params.feedforward, self.params.d_cutoff_hz)

    def _law(self, ops, z1, w, ff, integ, wf_state, started, g):
        """The cascade PID, elementwise (see the module docstring): angle error ``z1``, measured rate ``w``,
        feedforward ``ff`` (or None), integrator, filtered rate and started flag of the state, gains ``g``
        (``GAINS`` + the output scale). Returns the unclipped normalized action, new integrator, filtered rate."""
        att_p, rate_max, rate_p, rate_i, rate_d, i_limit, scale = g
        dt = self.dt
        rate_sp = self._rate_setpoint(ops, z1, ff, att_p, rate_max)
        wf_prev = ops.where(started, wf_state, w)
        wf = wf_prev + self._lpf * (w - wf_prev)
        err = rate_sp - w
        action = (rate_p * err + integ - rate_d * (wf - wf_prev) / dt) * scale
        step = ops.where(pushes_saturation(action, err), 0.0, rate_i * err * dt)
        integ = ops.clip(integ + step, -i_limit, i_limit)
        return action, integ, wf

    @staticmethod
    def _rate_setpoint(ops, z1, ff, att_p, rate_max):
        """Outer loop: rate setpoint = clip(K_att·z1 + feedforward, ±rate_max) [rad/s]."""
        rate_sp = att_p * z1 if ff is None else att_p * z1 + ff
        return ops.clip(rate_sp, -rate_max, rate_max)

    def desired_rates(self, observation, state=None) -> np.ndarray:
        """The rate setpoint [rad/s] (n, 3) the outer loop commands for ``observation`` (n, obs_dim) — the PID's
        counterpart of PPN-PI's α1 (a function of the observation alone; ``state`` is not needed)."""
        obs = np.atleast_2d(np.asarray(observation, dtype=float))
        ff = feedforward_rows(obs) if self._feedforward else None
        return self._rate_setpoint(ArrayOps, obs[:, _ERR], ff, self._g[0], self._g[1])

    def _law_rows(self, obs: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ff = feedforward_rows(obs) if self._feedforward else None
        started = state[:, 6:7] > 0
        action, integ, wf = self._law(
            ArrayOps, obs[:, _ERR], obs[:, _RATE], ff, state[:, 0:3], state[:, 3:6], started, self._g
        )
        return action, np.concatenate((integ, wf, np.ones((obs.shape[0], 1))), axis=1)

    def _law_one(self, o: list[float], mem: list[float]) -> tuple[list[float], list[float]]:
        ff = feedforward_one(o) if self._feedforward else (None, None, None)
        started, law = mem[6] > 0, self._law
        cols = [
            law(FloatOps, o[ERR_COL + j], o[RATE_COL + j], ff[j], mem[j], mem[3 + j], started, g)
            for j, g in enumerate(self._g_axes)
        ]
        action, integ, wf = zip(*cols)
        return action, [*integ, *wf, 1.0]
