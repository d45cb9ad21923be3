"""Incremental nonlinear dynamic inversion (INDI) attitude controller: the classical law that estimates the
disturbance (Smeur, Chu & de Croon, JGCD 2016; Tal & Karaman, IEEE TCST 2021).

Everything about INDI lives in this module: the law (:class:`INDIController`), its parameters
(:class:`INDIParams`), presets (:data:`PRESETS`), its own Jacobians for the margins
(:meth:`INDIController.jacobians`, the :class:`controllers.linear.Linearizable` protocol), its C block
(:meth:`INDIController.c_block`, a :class:`controllers.c_source.CBlock`), its law as a float32 numpy function
(:func:`float32_law`, what the C code computes) and its one registration in :mod:`controllers.laws`
(:data:`LAW`: policy names ``indi`` and ``indi_margins``, the tuner's search space, the C block, its ONNX
form :func:`onnx_law`), through
which every consumer sees it.

Per axis j, each control step (all from the observation, normalized actions, ``G = g_scale·torque_scale/J``
the control effectiveness of the nominal airframe [rad/s² per unit action])::

    ω_sp  = clip(K_att·z1 [+ M(angles)·ẏ_d], ±rate_max)          attitude P -> body-rate setpoint (+ feedforward)
    ν     = K_ω·(ω_sp − ω) [+ (ff − ff[k−1])/dt]                   rate loop -> desired angular acceleration
    a_d   = (1 − f)·a[k−1−m] + f·a[k−2−m],  delay_s = (m + f)·dt   the command as it reaches the rotors (a[k−1] is
                                                                   the observation's prev_action)
    τ̄     = a_d + (τ − a_d)·(τ_m/dt)·(1 − e),  e = exp(−dt/τ_m)   the rotor lag's mean output over the last step
    τ⁺    = a_d + (τ − a_d)·e                                      the rotor lag's state (normalized torque)
    ω̇     = (ω − ω[k−1])/dt                                        measured angular acceleration (mean, last step)
    ω̇_f   = H(ω̇),  u_f = H(τ̄)                                      the SAME low-pass H on both
    a     = u_f + G⁻¹·(ν − ω̇_f)                                    the incremental inversion

The bracket is the reference's angular acceleration (``accel_feedforward``): the backward difference of the
feedforward body rates ``ff = M(angles)·ẏ_d`` (0 on an episode's first step), the ω̇_ref of Smeur et al.'s and
Tal & Karaman's ν. H is ``filter_order`` identical first-order sections ``y⁺ = y + α·(x − y)``,
``α = dt/(dt + 1/(2π·f_c))``
(the PID's D-filter section; a critically damped low-pass of order n). Because the same H acts on ω̇ and on
τ̄, ``ω̇_f − G·u_f`` is the filtered unmodelled acceleration (disturbance, inertia error, gyroscopic terms):
the law subtracts it, an implicit integral action with no integrator to wind up. The rotor-lag model is the
one a flight controller uses without rotor-speed feedback: the commanded (clipped) action through the known
first-order lag ``τ_m`` (the scenario's nominal ``motor_tau``), its mean over the control step, because the
rate difference measures the mean acceleration over that step. ``delay_s`` delays the modelled command
(linear interpolation between steps, at most 2·dt) to match the loop's latency. On an episode's first step
the derivative is 0 and the filters start at 0 (the vehicle starts with no commanded torque).
Saturation: the applied action is clipped, and the clipped action is what ``prev_action`` reports, so u_f
follows the saturated actuator and nothing winds up.

The inverse is diagonal: the gyroscopic term ω×Jω is not inverted, the estimate absorbs it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from quad_attitude_env.task import OBS_DIM, OBS_SLICES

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
)
from .laws import Law, register
from .pid import CascadePID
from .space import RP, YAW, SearchSpace

_RATE, _ERR, _PREV, _ANG, _REF_RATE = (
    OBS_SLICES[k] for k in ("rates", "angle_error", "prev_action", "angles", "ref_rates")
)
PREV_COL = _PREV.start
MAX_ORDER = 4
"""Highest filter order."""
MAX_DELAY_STEPS = 2
"""``delay_s`` is at most this many control steps."""


@dataclass(frozen=True)
class INDIParams(ParamsMixin):
    """Parameters of :class:`INDIController`. Per-axis fields are (roll, pitch, yaw); a scalar broadcasts."""

    VECTOR_FIELDS: ClassVar[tuple[str, ...]] = ("att_p", "rate_max", "rate_p", "g_scale", "filter_hz")

    att_p: Any = (8.0, 8.0, 5.0)
    """Attitude P gain K_att [1/s] (rate setpoint per rad of angle error)."""
    rate_max: Any = (3.8, 3.8, 3.5)
    """Rate setpoint limit [rad/s] (the PID's)."""
    rate_p: Any = (30.0, 30.0, 20.0)
    """Rate-loop gain K_ω [rad/s² per rad/s]: ν = K_ω·(ω_sp − ω); the rate loop's bandwidth [1/s]."""
    g_scale: Any = (1.0, 1.0, 1.0)
    """Factor on the nominal control effectiveness G = torque_scale/J (>1: a smaller, more cautious increment)."""
    filter_hz: Any = (15.0, 15.0, 15.0)
    """Cut-off of each first-order section of the low-pass H on ω̇ and on the modelled torque [Hz]."""
    filter_order: int = 2
    """Number of identical first-order sections of H (1..4)."""
    delay_s: float = 0.0
    """Delay of the modelled command before the rotor lag [s] (0..2·dt), to match the loop's latency."""
    rotor_tau: float = 0.03
    """Rotor time constant τ_m of the actuator model [s]; :meth:`INDIController.from_env` sets the scenario's
    nominal ``motor_tau`` unless given explicitly."""
    feedforward: bool = True
    """Add the reference Euler rates, mapped to body rates, to the rate setpoint."""
    accel_feedforward: bool = True
    """With ``feedforward``: add the reference angular acceleration (backward difference of the feedforward body
    rates) to ν."""

    def __post_init__(self) -> None:
        self._normalize_vectors()
        check_nonneg("att_p", self.att_p)
        for name in ("rate_max", "rate_p", "g_scale", "filter_hz"):
            check_positive(name, getattr(self, name))
        order = self.filter_order
        if isinstance(order, bool) or not isinstance(order, int | np.integer) or not 1 <= order <= MAX_ORDER:
            raise ValueError(f"filter_order must be an integer in 1..{MAX_ORDER}, got {order!r}")
        object.__setattr__(self, "filter_order", int(order))
        for name in ("delay_s", "rotor_tau"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float | np.floating | np.integer) or not math.isfinite(v):
                raise ValueError(f"{name} must be a finite number, got {v!r}")
            object.__setattr__(self, name, float(v))
        if self.delay_s < 0:
            raise ValueError(f"delay_s must be >= 0, got {self.delay_s!r}")
        if self.rotor_tau <= 0:
            raise ValueError(f"rotor_tau must be > 0, got {self.rotor_tau!r}")
        for name in ("feedforward", "accel_feedforward"):
            if not isinstance(getattr(self, name), bool | np.bool_):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")
            object.__setattr__(self, name, bool(getattr(self, name)))

    @property
    def units(self) -> str:
        """The law's output is an angular-acceleration increment through G⁻¹ (always "accel")."""
        return "accel"

    @classmethod
    def tuned(cls, path=None, **overrides: Any) -> INDIParams:
        """Gains tuned on ``default`` under the simulation criterion (entry ``indi_tuned`` of
        ``controllers/tuned_gains.json``)."""
        return cls.from_dict(load_tuned("indi_tuned", path)).replace(**overrides)

    @classmethod
    def margins(cls, path=None, **overrides: Any) -> INDIParams:
        """Gains tuned on ``default`` under the margin constraints at zero error (PM ≥ 45°, GM ≥ 6 dB, DM ≥ 15 ms;
        entry ``indi_margins``): the centre of the simulation criterion's search, as for the PID."""
        return cls.from_dict(load_tuned("indi_margins", path)).replace(**overrides)


def _hand(**overrides: Any) -> INDIParams:
    return INDIParams(**overrides)


PRESETS = {"tuned": INDIParams.tuned, "margins": INDIParams.margins, "hand": _hand}
"""Named parameter sets of :meth:`INDIController.from_env`: the gains tuned under the simulation criterion, under
the margin constraints, and the hand-set defaults."""


def margins_preset(env) -> INDIController:
    """``controllers.indi:margins_preset`` for ``make_policy``: INDI with its margin-tuned gains."""
    return INDIController.from_env(env, "margins")


class INDIController(BatchController):
    """INDI as an SB3 ``PolicyPredictor`` (see :mod:`controllers.base` for the protocol, this module for the law).

    State columns (per env), blocks of 3 (roll, pitch, yaw): previous measured rate, rotor-lag state τ, the
    command history a[k−2], a[k−3], ``filter_order`` sections of H on ω̇, ``filter_order`` sections of H on τ̄,
    the previous feedforward body rates; then the started flag (1).
    """

    GAINS = ("att_p", "rate_max", "rate_p", "inv_g", "lpf")
    PARAMS, PRESETS, DEFAULT_PRESET, LABEL = INDIParams, PRESETS, "tuned", "INDI"
    TUNED_ENTRIES = {p: f"indi_{p}" for p in ("tuned", "margins")}  # an airframe's own, under airframes.<name>

    def __init__(self, params: INDIParams | None = None, *, dt: float, torque_scale, inertia=None, units="accel"):
        self.params = params if params is not None else INDIParams()
        if not isinstance(self.params, INDIParams):
            raise TypeError(f"params must be an INDIParams, got {type(self.params).__name__}")
        if units != "accel":
            raise ValueError(f"units must be 'accel' for INDI (G⁻¹ maps accelerations to actions), got {units!r}")
        super().__init__(dt, torque_scale, inertia, "accel")
        p = self.params
        if p.delay_s > MAX_DELAY_STEPS * self.dt + 1e-12:
            raise ValueError(f"delay_s must be at most {MAX_DELAY_STEPS}·dt = {MAX_DELAY_STEPS * self.dt:g} s, "
                             f"got {p.delay_s!r}")  # fmt: skip
        self.order = p.filter_order
        self.state_dim = 3 * (5 + 2 * self.order) + 1
        steps = min(p.delay_s / self.dt, float(MAX_DELAY_STEPS))
        self._delay_m = min(int(math.floor(steps)), MAX_DELAY_STEPS - 1)
        self._delay_f = steps - self._delay_m
        self._e = math.exp(-self.dt / p.rotor_tau)
        self._c = p.rotor_tau / self.dt * (1.0 - self._e)
        self._feedforward = p.feedforward
        self._accel_ff = p.feedforward and p.accel_feedforward
        self._gains = {
            "att_p": np.asarray(p.att_p, dtype=float),
            "rate_max": np.asarray(p.rate_max, dtype=float),
            "rate_p": np.asarray(p.rate_p, dtype=float),
            "inv_g": np.asarray(self._out_scale / np.asarray(p.g_scale, dtype=float)),
            "lpf": self.dt / (self.dt + 1.0 / (2.0 * np.pi * np.asarray(p.filter_hz, dtype=float))),
        }
        self._pack()

    @classmethod
    def from_env(cls, env, params: Any = None, **overrides: Any):
        """From an env (``dt``, ``torque_scale``, nominal inertia and the nominal rotor time constant
        ``motor_tau``, unless ``rotor_tau`` is given). ``params``: an :class:`INDIParams`, a dict of fields or a
        name of :data:`PRESETS` (default ``"tuned"``)."""
        overrides.setdefault("rotor_tau", float(env.unwrapped.scenario.params.motor_tau))
        return super().from_env(env, params, **overrides)

    def _options(self) -> tuple:
        p = self.params
        return (*super()._options(), p.feedforward, p.accel_feedforward, p.filter_order, p.delay_s, p.rotor_tau)

    # -- the law -------------------------------------------------------------------------------------------
    def _law(self, ops, z1, w, ff, a_prev, mem, started, g):
        """INDI elementwise (module docstring): angle error ``z1``, measured rate ``w``, feedforward ``ff`` (or
        None), previous action ``a_prev``, the state blocks ``mem`` (list, :class:`INDIController`'s order),
        started flag, gains ``g`` (``GAINS`` + the output scale). Returns (unclipped action, new state blocks)."""
        att_p, rate_max, rate_p, inv_g, lpf, _ = g
        n = self.order
        w_prev, tau, h1, h2 = mem[0], mem[1], mem[2], mem[3]
        acc_sec, u_sec = mem[4 : 4 + n], mem[4 + n : 4 + 2 * n]
        nu = rate_p * (self._rate_setpoint(ops, z1, ff, att_p, rate_max) - w)
        if self._accel_ff:
            nu = nu + ops.where(started, (ff - mem[4 + 2 * n]) / self.dt, 0.0 * w)
        hist = (a_prev, h1, h2)
        m, f = self._delay_m, self._delay_f
        a_d = hist[m] if f == 0.0 else (1.0 - f) * hist[m] + f * hist[m + 1]
        tau_mean = a_d + (tau - a_d) * self._c
        tau_new = a_d + (tau - a_d) * self._e
        acc = ops.where(started, (w - w_prev) / self.dt, 0.0 * w)
        new_acc, new_u = [], []
        x, y = acc, tau_mean
        for k in range(n):
            x = acc_sec[k] + lpf * (x - acc_sec[k])
            y = u_sec[k] + lpf * (y - u_sec[k])
            new_acc.append(x)
            new_u.append(y)
        action = y + inv_g * (nu - x)
        return action, [w, tau_new, a_prev, h1, *new_acc, *new_u, ff if ff is not None else 0.0 * w]

    _rate_setpoint = staticmethod(CascadePID._rate_setpoint)
    """The outer loop, the PID's: clip(K_att·z1 + feedforward, ±rate_max) [rad/s]."""

    def desired_rates(self, observation, state=None) -> np.ndarray:
        """The rate setpoint [rad/s] (n, 3) of the outer loop for ``observation`` (n, obs_dim)."""
        obs = np.atleast_2d(np.asarray(observation, dtype=float))
        ff = feedforward_rows(obs) if self._feedforward else None
        return self._rate_setpoint(ArrayOps, obs[:, _ERR], ff, self._g[0], self._g[1])

    def _law_rows(self, obs: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ff = feedforward_rows(obs) if self._feedforward else None
        nb = 5 + 2 * self.order
        mem = [state[:, 3 * i : 3 * i + 3] for i in range(nb)]
        started = state[:, -1:] > 0
        action, new = self._law(ArrayOps, obs[:, _ERR], obs[:, _RATE], ff, obs[:, _PREV], mem, started, self._g)
        return action, np.concatenate((*new, np.ones((obs.shape[0], 1))), axis=1)

    def _law_one(self, o: list[float], mem: list[float]) -> tuple[list[float], list[float]]:
        ff = feedforward_one(o) if self._feedforward else (None, None, None)
        started, law, nb = mem[-1] > 0, self._law, 5 + 2 * self.order
        cols = [
            law(FloatOps, o[ERR_COL + j], o[RATE_COL + j], ff[j], o[PREV_COL + j],
                [mem[3 * i + j] for i in range(nb)], started, g)
            for j, g in enumerate(self._g_axes)
        ]  # fmt: skip
        action = [c[0] for c in cols]
        new = [cols[j][1][i] for i in range(nb) for j in range(3)]
        return action, [*new, 1.0]

    # -- linearization (controllers.linear.Linearizable) ---------------------------------------------------
    def jacobians(self, observation: np.ndarray, state: Any):
        """The law's exact :class:`~controllers.linear.Jacobians` at ``(observation (19,), state)`` (state as
        ``predict`` returns it for one env; None: fresh). The law is affine but for the rate-setpoint clip, the
        action clip and the feedforward's attitude dependence (differentiated by central differences of the
        kinematics, 1e-6 rad); a saturated output has a zero row. Memory order: the state columns but the
        started flag (the flag enters nothing linearly; it is held at 1 = started)."""
        from .linear import Jacobians

        obs = np.asarray(observation, dtype=float).reshape(OBS_DIM)
        st = np.zeros(self.state_dim) if state is None else np.asarray(state, dtype=float).reshape(self.state_dim)
        started = st[-1] > 0 and obs[OBS_SLICES["time"].start] > 0
        g = [np.broadcast_to(np.asarray(v, dtype=float), (3,)) for v in self._g]
        att_p, rate_max, rate_p, inv_g, lpf, _ = g
        n, nb = self.order, 5 + 2 * self.order
        s = 3 * nb + 1
        row = obs[None, :]
        action, _ = self._law_rows(row, st[None, :].copy() if started else np.zeros((1, self.state_dim)))
        action = action[0]
        ff = feedforward_rows(row)[0] if self._feedforward else np.zeros(3)
        sp_free = np.abs(att_p * obs[_ERR] + ff) < rate_max  # not clipped
        # d ff / d (angles, ref_rates)
        dff = np.zeros((3, OBS_DIM))
        if self._feedforward:
            for col in (*range(_ANG.start, _ANG.stop), *range(_REF_RATE.start, _REF_RATE.stop)):
                h = 1e-6
                up, dn = row.copy(), row.copy()
                up[0, col] += h
                dn[0, col] -= h
                dff[:, col] = (feedforward_rows(up)[0] - feedforward_rows(dn)[0]) / (2 * h)
        a_mat, b_mat = np.zeros((s, s)), np.zeros((s, OBS_DIM))
        c_mat, d_mat = np.zeros((3, s)), np.zeros((3, OBS_DIM))
        m, f = self._delay_m, self._delay_f
        for j in range(3):

            def blk(i: int, j: int = j) -> int:  # state index of block i, axis j
                return 3 * i + j

            ez1, ew, eprev = ERR_COL + j, RATE_COL + j, PREV_COL + j
            nu_o = np.zeros(OBS_DIM)
            nu_o[ew] -= rate_p[j]
            nu_m = np.zeros(s)
            if sp_free[j]:
                nu_o[ez1] += rate_p[j] * att_p[j]
                nu_o += rate_p[j] * dff[j]
            if self._accel_ff and started:
                nu_o += dff[j] / self.dt
                nu_m[blk(4 + 2 * n)] = -1.0 / self.dt
            b_mat[blk(4 + 2 * n)] = dff[j]
            # a_d over (prev, h1, h2)
            wts = np.zeros(3)
            wts[m] += 1.0 - f
            if f:
                wts[m + 1] += f
            ad_o, ad_m = np.zeros(OBS_DIM), np.zeros(s)
            ad_o[eprev] = wts[0]
            ad_m[blk(2)], ad_m[blk(3)] = wts[1], wts[2]
            tau_m_vec = np.zeros(s)
            tau_m_vec[blk(1)] = 1.0
            mean_o, mean_m = (1 - self._c) * ad_o, (1 - self._c) * ad_m + self._c * tau_m_vec
            acc_o, acc_m = np.zeros(OBS_DIM), np.zeros(s)
            if started:
                acc_o[ew] = 1.0 / self.dt
                acc_m[blk(0)] = -1.0 / self.dt
            # filter sections
            xo, xm, yo, ym = acc_o, acc_m, mean_o, mean_m
            for k in range(n):
                ia, iu = blk(4 + k), blk(4 + n + k)
                xo, xm = lpf[j] * xo, lpf[j] * xm
                xm[ia] += 1 - lpf[j]
                yo, ym = lpf[j] * yo, lpf[j] * ym
                ym[iu] += 1 - lpf[j]
                b_mat[ia], a_mat[ia] = xo, xm
                b_mat[iu], a_mat[iu] = yo, ym
            b_mat[blk(0), ew] = 1.0
            b_mat[blk(1)] = (1 - self._e) * ad_o
            a_mat[blk(1)] = (1 - self._e) * ad_m + self._e * tau_m_vec
            b_mat[blk(2), eprev] = 1.0
            a_mat[blk(3), blk(2)] = 1.0
            if abs(action[j]) < 1.0:
                d_mat[j] = yo + inv_g[j] * (nu_o - xo)
                c_mat[j] = ym + inv_g[j] * (nu_m - xm)
        a_mat[-1, -1] = 0.0  # the started flag is set to 1 whatever it was
        return Jacobians(a_mat, b_mat, c_mat, d_mat)

    # -- export --------------------------------------------------------------------------------------------
    def c_block(self, prefix: str = "law"):
        """This law as a :class:`controllers.c_source.CBlock` (float32 C99), with this object's gains."""
        from .c_source import CBlock, c_array, c_float

        g = {k: np.asarray(v, dtype=np.float64) for k, v in self._gains.items()}
        if any(v.shape != (3,) for v in g.values()):
            raise ValueError("INDIController: only a controller with one gain set exports (not a stacked one)")
        p, n = prefix.upper(), self.order
        consts = "".join(c_array(f"{p}_{k.upper()}", g[k]) for k in self.GAINS)
        consts += (f"static const float {p}_DT = {c_float(self.dt)};\n"
                   f"static const float {p}_LAG_E = {c_float(self._e)};\n"
                   f"static const float {p}_LAG_C = {c_float(self._c)};\n")  # fmt: skip
        if self._delay_f:
            consts += f"static const float {p}_DELAY_F = {c_float(self._delay_f)};\n"
        m, f = self._delay_m, self._delay_f
        hist = ("a_prev", "s->h1[j]", "s->h2[j]")
        a_d = hist[m] if f == 0.0 else f"(1.0f - {p}_DELAY_F) * {hist[m]} + {p}_DELAY_F * {hist[m + 1]}"
        ff = self._feedforward
        accel = f" + (fresh ? 0.0f : (ff[j] - s->ff_prev[j]) / {p}_DT)" if self._accel_ff else ""
        fn = f"""\
/* INDI (controllers.indi.INDIController): attitude P -> rate setpoint, nu = K_w (w_sp - w), incremental inversion
   a = u_f + G^-1 (nu - wdot_f), wdot_f and u_f (the rotor-lag model's mean torque) through the same low-pass of
   order {n}. Writes the action clipped to [-1, 1]. */
static void {prefix}_step({prefix}_state_t *s, int fresh, const float *obs, float action[3]) {{
    float ff[3] = {{0.0f, 0.0f, 0.0f}};
{"    qa_feedforward(obs, ff);" if ff else "    (void)ff;"}
    for (int j = 0; j < 3; ++j) {{
        const float z1 = obs[QA_ANGLE_ERROR + j], w = obs[QA_RATES + j], a_prev = obs[QA_PREV_ACTION + j];
        const float sp = qa_clip({p}_ATT_P[j] * z1{" + ff[j]" if ff else ""}, -{p}_RATE_MAX[j], {p}_RATE_MAX[j]);
        const float nu = {p}_RATE_P[j] * (sp - w){accel};
        s->ff_prev[j] = ff[j];
        const float a_d = {a_d};
        const float tau = s->tau[j];
        const float tau_mean = a_d + (tau - a_d) * {p}_LAG_C;
        float x = fresh ? 0.0f : (w - s->w_prev[j]) / {p}_DT, y = tau_mean;
        for (int k = 0; k < {n}; ++k) {{
            x = s->acc[k][j] + {p}_LPF[j] * (x - s->acc[k][j]);
            y = s->u[k][j] + {p}_LPF[j] * (y - s->u[k][j]);
            s->acc[k][j] = x;
            s->u[k][j] = y;
        }}
        s->tau[j] = a_d + (tau - a_d) * {p}_LAG_E;
        s->h2[j] = s->h1[j];
        s->h1[j] = a_prev;
        s->w_prev[j] = w;
        action[j] = qa_clip(y + {p}_INV_G[j] * (nu - x), -1.0f, 1.0f);
    }}
}}
"""
        state = (f"    float w_prev[3];\n    float tau[3];\n    float h1[3];\n    float h2[3];\n"
                 f"    float acc[{n}][3];\n    float u[{n}][3];\n    float ff_prev[3];\n")  # fmt: skip
        desc = [
            f"{prefix}: INDI, params {self.params.to_dict()}",
            f"  dt {self.dt} s, filter coefficient {list(g['lpf'])}, G^-1 {list(g['inv_g'])}, lag e {self._e!r}",
        ]
        return CBlock(prefix, consts, state, fn, desc)

    def c_program(self, name: str) -> tuple[str, str]:
        """(header, source) of this controller as an exported policy (:func:`controllers.c_source.program`)."""
        from .c_source import program

        return program(name, [self.c_block("law")], "    law_step(&st->law, fresh, obs, action);\n")


def float32_law(ctrl: INDIController, obs: np.ndarray, state: np.ndarray, fresh) -> tuple[np.ndarray, np.ndarray]:
    """The law in float32 numpy on a batch, state in the C block's layout order (w_prev, tau, h1, h2, acc
    sections, u sections, ff_prev; (n, 3·(5 + 2·order)) float32): what :meth:`INDIController.c_block` computes, for the
    parity checks and as the ONNX graph's reference. ``fresh`` (n,) bool: rows that start an episode (their state
    is taken as zero)."""
    f32 = np.float32
    obs = np.asarray(obs, dtype=f32).reshape(-1, OBS_DIM)
    st = np.array(state, dtype=f32).reshape(obs.shape[0], -1)
    fresh = np.asarray(fresh, dtype=bool).reshape(-1, 1) | (obs[:, OBS_SLICES["time"]] <= 0)[:, :1]
    st[fresh[:, 0]] = 0
    g = {k: np.asarray(v, dtype=f32) for k, v in ctrl._gains.items()}
    n = ctrl.order
    blocks = [st[:, 3 * i : 3 * i + 3] for i in range(5 + 2 * n)]
    w_prev, tau, h1, h2 = blocks[:4]
    z1, w, a_prev = obs[:, _ERR], obs[:, _RATE], obs[:, _PREV]
    if ctrl._feedforward:
        sr, cr = np.sin(obs[:, 0]), np.cos(obs[:, 0])
        sp_, cp = np.sin(obs[:, 1]), np.cos(obs[:, 1])
        dr, dp, dy = (obs[:, _REF_RATE.start + i] for i in range(3))
        ff = np.stack([dr - sp_ * dy, cr * dp + sr * cp * dy, -sr * dp + cr * cp * dy], axis=1).astype(f32)
        sp = np.clip(g["att_p"] * z1 + ff, -g["rate_max"], g["rate_max"])
    else:
        sp = np.clip(g["att_p"] * z1, -g["rate_max"], g["rate_max"])
    nu = g["rate_p"] * (sp - w)
    ff_now = ff if ctrl._feedforward else np.zeros_like(w)
    if ctrl._accel_ff:
        nu = nu + np.where(fresh, f32(0), (ff_now - blocks[4 + 2 * n]) / f32(ctrl.dt)).astype(f32)
    hist = (a_prev, h1, h2)
    m, df = ctrl._delay_m, f32(ctrl._delay_f)
    a_d = hist[m] if ctrl._delay_f == 0.0 else (f32(1) - df) * hist[m] + df * hist[m + 1]
    tau_mean = a_d + (tau - a_d) * f32(ctrl._c)
    x = np.where(fresh, f32(0), (w - w_prev) / f32(ctrl.dt)).astype(f32)
    y = tau_mean
    acc, u = [], []
    for k in range(n):
        x = blocks[4 + k] + g["lpf"] * (x - blocks[4 + k])
        y = blocks[4 + n + k] + g["lpf"] * (y - blocks[4 + n + k])
        acc.append(x)
        u.append(y)
    action = np.clip(y + g["inv_g"] * (nu - x), -1, 1).astype(f32)
    new = np.concatenate([w, a_d + (tau - a_d) * f32(ctrl._e), a_prev, h1, *acc, *u, ff_now], axis=1).astype(f32)
    return action, new


def onnx_law(g: ox.Graph, ctrl: INDIController, obs: str, st: ox.State, fresh: str) -> str:
    """The law as ONNX nodes on ``g`` (:mod:`controllers.onnx_ops`), what :func:`float32_law` computes, state
    in the C block's order; returns the clipped action."""
    f32, n = np.float32, ctrl.order
    k = {name: np.asarray(v, np.float64) for name, v in ctrl._gains.items()}
    w_prev, tau, h1, h2 = (st.take(3, fresh) for _ in range(4))
    acc_old = [st.take(3, fresh) for _ in range(n)]
    u_old = [st.take(3, fresh) for _ in range(n)]
    ff_prev = st.take(3, fresh)
    z1, w, a_prev = ox.block(g, obs, "angle_error"), ox.block(g, obs, "rates"), ox.block(g, obs, "prev_action")
    sp = g.bin("Mul", z1, k["att_p"])
    ff = ox.feedforward(g, obs) if ctrl._feedforward else None
    if ff is not None:
        sp = g.op("Add", sp, ff)
    nu = g.bin("Mul", g.op("Sub", g.clip(sp, -k["rate_max"], k["rate_max"]), w), k["rate_p"])
    if ctrl._accel_ff:
        ref_acc = g.bin("Div", g.op("Sub", ff, ff_prev), f32(ctrl.dt))
        nu = g.op("Add", nu, g.op("Where", fresh, g.const(np.zeros((1, 3))), ref_acc))
    hist, m, df = (a_prev, h1, h2), ctrl._delay_m, ctrl._delay_f
    if df == 0.0:
        a_d = hist[m]
    else:
        a_d = g.op("Add", g.bin("Mul", hist[m], f32(1.0 - df)), g.bin("Mul", hist[m + 1], f32(df)))
    lag = g.op("Sub", tau, a_d)
    x = g.op("Where", fresh, g.const(np.zeros((1, 3))), g.bin("Div", g.op("Sub", w, w_prev), f32(ctrl.dt)))
    y = g.op("Add", a_d, g.bin("Mul", lag, f32(ctrl._c)))
    acc, u = [], []
    for old_x, old_y in zip(acc_old, u_old):
        x = g.op("Add", old_x, g.bin("Mul", g.op("Sub", x, old_x), k["lpf"]))
        y = g.op("Add", old_y, g.bin("Mul", g.op("Sub", y, old_y), k["lpf"]))
        acc.append(x)
        u.append(y)
    for part in (w, g.op("Add", a_d, g.bin("Mul", lag, f32(ctrl._e))), a_prev, h1, *acc, *u):
        st.put(part)
    st.put(ff if ff is not None else g.bin("Mul", w, f32(0.0)))
    return g.clip(g.op("Add", y, g.bin("Mul", g.op("Sub", nu, x), k["inv_g"])), -1.0, 1.0)


class PIDDisturbanceObserver:
    """The cascade PID with INDI's disturbance estimate fed forward (a control experiment: what
    the estimate buys without the inversion's rate loop)::

        a = a_PID − d̂,   d̂ = G⁻¹·ω̇_f − u_f     (normalized action units)

    ``d̂`` is INDI's own estimate (the same ω̇_f and u_f, the same filter and rotor-lag model: an
    :class:`INDIController` with its rate loop at zero gain), ``a_PID`` the PID's action. State: the PID's state
    then the estimator's, side by side (float64, (n, 7 + estimator state))."""

    def __init__(self, pid, estimator: INDIController):
        self.pid, self.estimator = pid, estimator
        estimator._gains = {**estimator._gains, "rate_p": np.zeros_like(estimator._gains["rate_p"]),
                            "att_p": np.zeros_like(estimator._gains["att_p"])}  # fmt: skip
        estimator._pack()
        self._split = pid.state_dim

    @classmethod
    def from_env(cls, env, pid_preset: str = "tuned", indi_params: Any = "tuned", **overrides: Any):
        """The shipped PID (``pid_preset``) and the estimator of INDI's ``indi_params`` (its filter, G scale, delay)."""
        return cls(CascadePID.from_env(env, pid_preset), INDIController.from_env(env, indi_params, **overrides))

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = False):
        obs = np.asarray(observation)
        single = obs.ndim == 1
        rows = obs.reshape(-1, OBS_DIM)
        n = rows.shape[0]
        width = self._split + self.estimator.state_dim
        st = None if state is None or np.shape(state) != (n, width) else np.asarray(state)
        s_pid = None if st is None else st[:, : self._split]
        s_est = None if st is None else st[:, self._split :]
        a_pid, s_pid = self.pid.predict(rows, s_pid, episode_start)
        minus_d, s_est = self.estimator.predict(rows, s_est, episode_start)  # u_f − G⁻¹·ω̇_f, clipped to ±1
        action = np.clip(a_pid.astype(np.float64) + minus_d, -1.0, 1.0).astype(np.float32)
        return (action[0] if single else action), np.concatenate([s_pid, s_est], axis=1)

    def to_dict(self) -> dict[str, Any]:
        return {"pid": self.pid.params.to_dict(), "estimator": self.estimator.params.to_dict()}


def pid_dob(env) -> PIDDisturbanceObserver:
    """``controllers.indi:pid_dob`` for ``make_policy``: the shipped PID plus the tuned INDI's estimate."""
    return PIDDisturbanceObserver.from_env(env)


LAW = register(
    Law(
        name="indi",
        cls=INDIController,
        policies={"indi": "tuned", "indi_margins": "margins"},
        # 8 log-scaled dimensions around the hand-set start, roll and pitch sharing one value (the PID's 8, the
        # same method and budget): attitude P, rate P, G's scale and the filter cut-off; order, delay and rotor
        # lag stay fixed.
        space=SearchSpace(
            controller=INDIController,
            start=INDIParams(),
            dims=tuple((f, ax) for f in ("att_p", "rate_p", "g_scale", "filter_hz") for ax in (RP, YAW)),
        ),
        c_block=INDIController.c_block,
        onnx_law=onnx_law,
        # no linear_row: the margins come from its own Jacobians (controllers.linear, the Linearizable protocol)
    )
)
"""INDI in the law registry (:mod:`controllers.laws`)."""
