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

from . import onnx_ops as ox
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
from .c_source import CBlock, c_array, c_float, per_axis
from .laws import Law, register
from .space import RP, YAW, SearchSpace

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


# ---- its forms for export and margins, and its registration ----------------------------------------------
def c_block(ctrl: CascadePID, prefix: str) -> CBlock:
    """The law in C99 (:mod:`controllers.c_source`): constants, state and ``<prefix>_step``."""
    g, p = per_axis(ctrl), prefix.upper()
    consts = "".join(c_array(f"{p}_{k.upper()}", g[k]) for k in CascadePID.GAINS)
    consts += c_array(f"{p}_OUT_SCALE", ctrl._out_scale)
    consts += f"static const float {p}_LPF = {c_float(ctrl._lpf)};\nstatic const float {p}_DT = {c_float(ctrl.dt)};\n"
    ff = ctrl._feedforward
    fn = f"""\
/* Cascade PID (controllers.pid.CascadePID): attitude P -> rate setpoint, rate PID with D on the low-passed
   measured rate, conditional integration and a clamped integrator. Writes the action clipped to [-1, 1]. */
static void {prefix}_step({prefix}_state_t *s, int fresh, const float *obs, float action[3]) {{
    float ff[3] = {{0.0f, 0.0f, 0.0f}};
{"    qa_feedforward(obs, ff);" if ff else "    (void)ff;"}
    for (int j = 0; j < 3; ++j) {{
        const float z1 = obs[QA_ANGLE_ERROR + j], w = obs[QA_RATES + j];
        const float sp = qa_clip({p}_ATT_P[j] * z1{" + ff[j]" if ff else ""}, -{p}_RATE_MAX[j], {p}_RATE_MAX[j]);
        const float wf_prev = fresh ? w : s->wf[j];
        const float wf = wf_prev + {p}_LPF * (w - wf_prev);
        const float err = sp - w;
        const float d = {p}_RATE_D[j] * (wf - wf_prev) / {p}_DT;
        const float u = ({p}_RATE_P[j] * err + s->integ[j] - d) * {p}_OUT_SCALE[j];
        const int pushes = (u >= 1.0f && err > 0.0f) || (u <= -1.0f && err < 0.0f);
        const float step = pushes ? 0.0f : {p}_RATE_I[j] * err * {p}_DT;
        s->integ[j] = qa_clip(s->integ[j] + step, -{p}_I_LIMIT[j], {p}_I_LIMIT[j]);
        s->wf[j] = wf;
        action[j] = qa_clip(u, -1.0f, 1.0f);
    }}
}}
"""
    desc = [
        f"{prefix}: cascade PID, params {ctrl.params.to_dict()}",
        f"  dt {ctrl.dt} s, D low-pass coefficient {ctrl._lpf!r}, output scale {list(ctrl._out_scale)}",
    ]
    return CBlock(prefix, consts, "    float integ[3];\n    float wf[3];\n", fn, desc)


def onnx_law(g: ox.Graph, ctrl: CascadePID, obs: str, st: ox.State, fresh: str) -> str:
    """The law as ONNX nodes on ``g`` (:mod:`controllers.onnx_ops`); returns the clipped action."""
    k = {n: np.asarray(v, np.float64) for n, v in ctrl._gains.items()}
    integ, wf_old = st.take(3, fresh), st.take(3, fresh)
    z1, w = ox.block(g, obs, "angle_error"), ox.block(g, obs, "rates")
    sp = g.bin("Mul", z1, k["att_p"])
    if ctrl._feedforward:
        sp = g.op("Add", sp, ox.feedforward(g, obs))
    sp = g.clip(sp, -k["rate_max"], k["rate_max"])
    wf_prev = g.op("Where", fresh, w, wf_old)
    wf = g.op("Add", wf_prev, g.bin("Mul", g.op("Sub", w, wf_prev), np.float32(ctrl._lpf)))
    err = g.op("Sub", sp, w)
    d = g.bin("Div", g.bin("Mul", g.op("Sub", wf, wf_prev), k["rate_d"]), np.float32(ctrl.dt))
    u = g.bin("Mul", g.op("Sub", g.op("Add", g.bin("Mul", err, k["rate_p"]), integ), d), ctrl._out_scale)
    step = g.op(
        "Where", ox.pushes(g, u, err), g.const(0.0), g.bin("Mul", g.bin("Mul", err, k["rate_i"]), np.float32(ctrl.dt))
    )
    st.put(g.clip(g.op("Add", integ, step), -k["i_limit"], k["i_limit"]))
    st.put(wf)
    return g.clip(u, -1.0, 1.0)


def linear_row(controller: CascadePID, axis: int):
    """Axis ``axis`` linearized at zero error as a 1×2 discrete system on (θ, ω) (:mod:`controllers.margins`):
    ``C_ω = K_p + K_i·dt/(z − 1) + K_d·a·(z − 1)/(dt·(z − (1 − a)))`` and ``C_θ = K_att·(K_p + K_i·dt/(z − 1))``."""
    import control

    from .margins import discrete_pi, fed_by

    dt, p = controller.dt, controller.params
    a, kd = controller._lpf, p.rate_d[axis]
    # D on the filtered measurement: wf⁺ = wf + a·(ω − wf); D = kd·(wf_k − wf_{k−1})/dt, state wf_{k−1}
    d_term = control.ss([[1.0 - a]], [[a]], [[-kd * a / dt]], [[kd * a / dt]], dt)
    pi = discrete_pi(p.rate_p[axis], p.rate_i[axis], dt)
    return control.parallel(fed_by(pi, (p.att_p[axis], 1.0)), fed_by(d_term, (0.0, 1.0)))


LAW = register(
    Law(
        name="pid",
        cls=CascadePID,
        policies={"pid": "tuned", "pid_nominal": "nominal", "pid_margins": "margins"},
        space=SearchSpace(
            controller=CascadePID,
            start=PIDParams(rate_d=(0.7, 0.7, 0.05)),  # yaw D 0 -> 0.05 so that its log exists
            dims=tuple((f, ax) for f in ("att_p", "rate_p", "rate_i", "rate_d") for ax in (RP, YAW)),
        ),
        c_block=c_block,
        onnx_law=onnx_law,
        linear_row=linear_row,
    )
)
"""The cascade PID in the law registry (:mod:`controllers.laws`)."""
