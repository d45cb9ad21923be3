"""The seed paper's prescribed-performance nonlinear PI cascade (PPN-PI), exactly as written, plus options.

Law (per axis j; i = 1 angles, i = 2 rates; t = the observation's ``time``)::

    ρ_ij(t) = (ρ0_ij − ρ∞_ij)·exp(−l_ij·t) + ρ∞_ij
    Υ_ij    = z_ij / ρ_ij(t)
    Γ(Υ)    = Υ + Υ³/3 + Υ⁵/5                       (5th-order Taylor polynomial of artanh)
    outer:  α1 = Λ_P·Γ1 + Λ_I·∫Γ1 dt,   z1 = Y_d − X1 (the observation's wrapped ``angle_error``)
    inner:  U  = K_P·Γ2 + K_I·∫Γ2 dt,   z2 = α1 − (p, q, r)

Discretization: the integrals are left-rectangle sums (``∫_0^{t_k} ≈ Σ_{i<k} Γ_i·dt``, so they are 0 at t = 0);
``Γ`` is evaluated on Υ clipped to ±1e6 only to keep a diverging run finite. The paper's defaults
(:meth:`PPNPIParams.paper`): angles ρ0 = 0.1 rad, ρ∞ = 0.03 rad, l = 1; rates ρ0 = 1 rad/s, ρ∞ = 0.03 rad/s,
l = 4; Λ_P = diag(5, 5, 1.5), Λ_I = diag(0.01, 0.01, 0.01), K_P = diag(1.5, 1.5, 5), K_I = diag(1.5, 1.5, 5).

Note Γ is a truncated series: it removes the singularity of artanh at |Υ| = 1 and with it the barrier, so
nothing in the law keeps |Υ| < 1; the paper's envelope guarantee must be measured (the normalized errors
Υ1, Υ2 of every step are kept in the returned state, see :meth:`PPNPICascade.normalized_errors`).

Units of U (option ``units``; the paper calls U "moments" but gives no unit for its gains):

- ``"torque"``: U is the body moment [N·m]. With Table 1's inertia the inner loop's small-error gain is
  K_P/(ρ2∞·J) ≈ 1.5/(0.03·6.23e-3) ≈ 8·10³ s⁻¹ (roll, pitch) and 5/(0.03·1.12e-3) ≈ 1.5·10⁵ s⁻¹ (yaw): no
  discrete-time loop below ~100 kHz, let alone one behind a 30 ms rotor lag, can follow that. Diverges.
- ``"accel"`` (default): U is an angular-acceleration command [rad/s²], torque = J·U with the nominal
  inertia J. This is the only reading under which the paper's gains can run at all, hence the default.
  The inner loop's small-error gain is then K_P/ρ2∞ = 50 s⁻¹ (roll, pitch), 167 s⁻¹ (yaw).

What we measured with the paper's gains (``PPNPIParams.paper()``; the commands are in the docs' Findings page):

- Our realistic plant (rotor lag motor_tau = 0.03 s, 100 Hz control), ``seed``: diverges under both unit
  readings — tilt > 60° after 0.70 s (accel) and 0.51 s (torque). The outer loop's small-error gain
  Λ_P/ρ1∞ = 5/0.03 ≈ 167 s⁻¹ exceeds the inner loop's (K_P/ρ2∞ = 50 s⁻¹ in accel units), so the cascade is
  inverted, and the rotor lag does the rest. On ``default`` 19 of 20 episodes crash.
- Idealized rotor and a fast loop (``gym.make("QuadAttitude-v0", scenario="seed", control_hz=500,
  params={"motor_tau": 0.003})``), accel units: RMSE (0.094, 0.094, 0.697)°, max |error| (0.68, 0.67, 1.82)°
  (Table 2: RMSE 0.12/0.10/0.15°, MAE 0.30/0.28/0.35°) — roll/pitch as the paper, yaw ≈ 5× worse; |Υ1| ≤ 0.46
  (no angle-envelope violation), but |Υ2| ≥ 1 on 3 % of steps. Torque units still diverge there (2.4 s).

The fix is offered as parameters, not hidden in the law, in two presets of ``controllers/tuned_gains.json``
written by ``scripts/tune_controllers.py`` (same method and budget as the cascade PID; the entries carry their
provenance and measurements): the four gain matrices, a scale on each loop's envelope (ρ0 and ρ∞ together)
and the Υ clip ``upsilon_max``, with anti-windup and feedforward on.

- :meth:`PPNPIParams.tuned` (``"tuned"``, name ``ppn_pi_tuned``): robust — tuned on ``default`` under the
  simulation criterion (:mod:`controllers.tuning`), the same as the cascade PID's.
- :meth:`PPNPIParams.margins` (``"margins"``, name ``ppn_pi_margins``): tuned on ``default`` (with its
  randomized latency) under stability-margin constraints at zero error on every axis.
- :meth:`PPNPIParams.nominal` (``"nominal"``, name ``ppn_pi_nominal``): tuned for RMSE alone on the earlier,
  latency-free ``default``; linearly unstable at zero error, it runs as a limit cycle bounded by the Υ clip.

:meth:`PPNPICascade.from_env` uses the paper's parameters unless told otherwise, so "ppn_pi" always means the
paper (and, at 100 Hz on our plant, a crash).

Options (all off in the paper preset):

- ``anti_windup``: conditional integration — an axis whose action is saturated stops integrating the
  inner (and outer) Γ in the direction that would deepen the saturation.
- ``feedforward``: the reference Euler-angle rates mapped to body rates
  (:func:`quad_attitude_env.dynamics.euler_rates_to_body_rates`) are added to α1. The paper's law has none,
  although ψ_d moves at up to 0.7 rad/s.
- ``upsilon_max``: Γ is evaluated on Υ clipped to ±upsilon_max (paper: inf). The quintic's gain
  Γ'(Υ) = 1 + Υ² + Υ⁴ grows without bound, so outside the envelope the paper's law is effectively bang-bang;
  with Table 1's yaw authority (≈ 1128 rad/s² per unit action) and a 30 ms rotor lag that becomes a yaw
  limit cycle of tens of rad/s which saturates the mixer and tips the vehicle over. A clip bounds the gain.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from quad_attitude_env.metrics import rho as performance_bound
from quad_attitude_env.task import OBS_SLICES

from . import onnx_ops as ox
from .base import (
    ERR_COL,
    RATE_COL,
    T_COL,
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

_RATE, _ERR, _TIME = OBS_SLICES["rates"], OBS_SLICES["angle_error"], OBS_SLICES["time"]
UPSILON_CLIP = 1e6


def _rho(ops, t, rho0, rho_inf, decay):
    return performance_bound(t, rho0, rho_inf, decay, exp=ops.exp)


def _gamma(y):
    y2 = y * y
    return y * (1.0 + y2 * (1.0 / 3.0 + y2 / 5.0))


def rho(t, rho0, rho_inf, decay):
    """Performance function ρ(t) = (ρ0 − ρ∞)·exp(−l·t) + ρ∞ (broadcasting; :func:`quad_attitude_env.metrics.rho`)."""
    f = lambda v: np.asarray(v, dtype=float)  # noqa: E731
    return performance_bound(f(t), f(rho0), f(rho_inf), f(decay))


def gamma(upsilon):
    """Γ(Υ) = Υ + Υ³/3 + Υ⁵/5, the paper's 5th-order truncation of artanh(Υ)."""
    return _gamma(np.asarray(upsilon, dtype=float))


@dataclass(frozen=True)
class PPNPIParams(ParamsMixin):
    """Parameters of :class:`PPNPICascade`. Per-axis fields are (roll, pitch, yaw); a scalar broadcasts."""

    VECTOR_FIELDS: ClassVar[tuple[str, ...]] = (
        "rho1_0", "rho1_inf", "l1", "rho2_0", "rho2_inf", "l2", "lambda_p", "lambda_i", "k_p", "k_i",
    )  # fmt: skip

    rho1_0: Any = (0.1, 0.1, 0.1)
    """Initial angle-error bound ρ0 [rad]."""
    rho1_inf: Any = (0.03, 0.03, 0.03)
    """Steady-state angle-error bound ρ∞ [rad]."""
    l1: Any = (1.0, 1.0, 1.0)
    """Decay rate of the angle envelope [1/s]."""
    rho2_0: Any = (1.0, 1.0, 1.0)
    """Initial rate-error bound ρ0 [rad/s]."""
    rho2_inf: Any = (0.03, 0.03, 0.03)
    """Steady-state rate-error bound ρ∞ [rad/s]."""
    l2: Any = (4.0, 4.0, 4.0)
    """Decay rate of the rate envelope [1/s]."""
    lambda_p: Any = (5.0, 5.0, 1.5)
    """Outer proportional gain Λ_P [rad/s] (α1 per unit Γ1)."""
    lambda_i: Any = (0.01, 0.01, 0.01)
    """Outer integral gain Λ_I [rad/s²] (α1 per unit ∫Γ1 dt [s])."""
    k_p: Any = (1.5, 1.5, 5.0)
    """Inner proportional gain K_P [rad/s² ("accel") or N·m ("torque") per unit Γ2]."""
    k_i: Any = (1.5, 1.5, 5.0)
    """Inner integral gain K_I [rad/s³ or N·m/s per unit Γ2]."""
    units: str = "accel"
    """"accel" (torque = J·U, J the nominal inertia) or "torque" (U in N·m). See the module docstring."""
    anti_windup: bool = False
    """Stop integrating in the saturated direction (off in the paper)."""
    feedforward: bool = False
    """Add the reference Euler rates, mapped to body rates, to α1 (off in the paper)."""
    upsilon_max: float = float("inf")
    """Γ is evaluated on Υ clipped to ±upsilon_max (inf in the paper: no clip). A finite value bounds the
    quintic's gain, Γ'(Υ) = 1 + Υ² + Υ⁴, so a large error no longer turns the law into bang-bang."""

    def __post_init__(self) -> None:
        self._normalize_vectors()
        for i in (1, 2):
            r0, rinf = getattr(self, f"rho{i}_0"), getattr(self, f"rho{i}_inf")
            check_positive(f"rho{i}_inf", rinf)
            if any(a <= b for a, b in zip(r0, rinf)):
                raise ValueError(f"rho{i}_0 must be > rho{i}_inf per axis, got rho{i}_0={r0!r}, rho{i}_inf={rinf!r}")
            check_positive(f"l{i}", getattr(self, f"l{i}"))
        for name in ("lambda_p", "lambda_i", "k_p", "k_i"):
            check_nonneg(name, getattr(self, name))
        self._check_units()
        if not self.upsilon_max > 0:  # also rejects NaN
            raise ValueError(f"upsilon_max must be > 0 (inf for no clip), got {self.upsilon_max!r}")
        object.__setattr__(self, "upsilon_max", float(self.upsilon_max))
        for name in ("anti_windup", "feedforward"):
            if not isinstance(getattr(self, name), bool | np.bool_):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")

    @classmethod
    def paper(cls, **overrides: Any) -> PPNPIParams:
        """The paper's parameters (all options off), accel units."""
        return cls().replace(**overrides)

    @classmethod
    def tuned(cls, path=None, **overrides: Any) -> PPNPIParams:
        """Robust parameters: retuned on ``default`` under the simulation criterion (``scripts/tune_controllers.py``,
        :mod:`controllers.tuning`; entry ``ppn_pi_tuned`` of ``controllers/tuned_gains.json``)."""
        return cls.from_dict(load_tuned("ppn_pi_tuned", path)).replace(**overrides)

    @classmethod
    def margins(cls, path=None, **overrides: Any) -> PPNPIParams:
        """Parameters retuned on ``default`` under stability-margin constraints at zero error
        (``scripts/tune_controllers.py --criterion margins``; entry ``ppn_pi_margins``)."""
        return cls.from_dict(load_tuned("ppn_pi_margins", path)).replace(**overrides)

    @classmethod
    def nominal(cls, path=None, **overrides: Any) -> PPNPIParams:
        """Nominal-only parameters: retuned for RMSE alone on the latency-free plant, no margin constraint
        (entry ``ppn_pi_nominal`` of ``controllers/tuned_gains.json``)."""
        return cls.from_dict(load_tuned("ppn_pi_nominal", path)).replace(**overrides)


PRESETS = {
    "paper": PPNPIParams.paper,
    "tuned": PPNPIParams.tuned,
    "margins": PPNPIParams.margins,
    "nominal": PPNPIParams.nominal,
}


class PPNPICascade(BatchController):
    """The PPN-PI cascade as an SB3 ``PolicyPredictor`` (see :mod:`controllers.base` for the protocol).

    State columns (per env): ∫Γ1 dt (3), ∫Γ2 dt (3), last Υ1 (3), last Υ2 (3).
    """

    state_dim = 12
    GAINS = (*PPNPIParams.VECTOR_FIELDS, "upsilon_max")
    PARAMS, PRESETS, DEFAULT_PRESET, LABEL = PPNPIParams, PRESETS, "paper", "PPN-PI"
    TUNED_ENTRIES = {p: f"ppn_pi_{p}" for p in ("tuned", "margins", "nominal")}
    """``from_env`` presets: "paper" (default), "tuned" (the simulation criterion, the shipped robust set),
    "margins" (margin constraints at zero error) or "nominal" (nominal-only)."""

    def __init__(self, params: PPNPIParams | None = None, *, dt: float, torque_scale, inertia=None):
        self.params = params if params is not None else PPNPIParams.paper()
        if not isinstance(self.params, PPNPIParams):
            raise TypeError(f"params must be a PPNPIParams, got {type(self.params).__name__}")
        super().__init__(dt, torque_scale, inertia, self.params.units)
        p = self.params
        self._gains = {k: np.asarray(getattr(p, k), dtype=float) for k in PPNPIParams.VECTOR_FIELDS}
        self._gains["upsilon_max"] = np.full(3, min(UPSILON_CLIP, p.upsilon_max))
        self._anti_windup, self._feedforward = bool(p.anti_windup), bool(p.feedforward)
        self._pack()

    def _options(self) -> tuple:
        return (*super()._options(), self.params.anti_windup, self.params.feedforward)

    def _law(self, ops, t, z1, w, ff, i1, i2, g):
        """The PPN-PI law, elementwise (see the module docstring): angle error ``z1``, measured rate ``w``,
        feedforward ``ff`` (or None), integrators ``i1`` = ∫Γ1 dt, ``i2`` = ∫Γ2 dt, gains ``g`` (``GAINS`` +
        the output scale). Returns the unclipped normalized action, the new integrators, Υ1 and Υ2."""
        rho1_0, rho1_inf, l1, rho2_0, rho2_inf, l2, lambda_p, lambda_i, k_p, k_i, clip, scale = g
        y1 = z1 / _rho(ops, t, rho1_0, rho1_inf, l1)
        g1 = _gamma(ops.clip(y1, -clip, clip))
        alpha = lambda_p * g1 + lambda_i * i1
        if ff is not None:
            alpha = alpha + ff
        y2 = (alpha - w) / _rho(ops, t, rho2_0, rho2_inf, l2)
        g2 = _gamma(ops.clip(y2, -clip, clip))
        action = (k_p * g2 + k_i * i2) * scale
        if self._anti_windup:
            g1 = ops.where(pushes_saturation(action, g1), 0.0, g1)
            g2 = ops.where(pushes_saturation(action, g2), 0.0, g2)
        dt = self.dt
        return action, i1 + g1 * dt, i2 + g2 * dt, y1, y2

    def _law_rows(self, obs: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ff = feedforward_rows(obs) if self._feedforward else None
        out = self._law(ArrayOps, obs[:, _TIME], obs[:, _ERR], obs[:, _RATE], ff, state[:, 0:3], state[:, 3:6], self._g)
        return out[0], np.concatenate(out[1:], axis=1)

    def _law_one(self, o: list[float], mem: list[float]) -> tuple[list[float], list[float]]:
        ff = feedforward_one(o) if self._feedforward else (None, None, None)
        t, law = o[T_COL], self._law
        cols = [
            law(FloatOps, t, o[ERR_COL + j], o[RATE_COL + j], ff[j], mem[j], mem[3 + j], g)
            for j, g in enumerate(self._g_axes)
        ]
        action, i1, i2, y1, y2 = zip(*cols)
        return action, [*i1, *i2, *y1, *y2]

    def desired_rates(self, observation, state) -> np.ndarray:
        """The desired body rates α1 [rad/s] (n, 3) of the :meth:`predict` call that took ``observation``
        (n, obs_dim) and returned ``state``: ``α1 = Υ2·ρ2(t) + ω`` with the measured rates ω and the
        observation's time t, since the law defines Υ2 = (α1 − ω)/ρ2(t) (exact up to rounding)."""
        obs = np.atleast_2d(np.asarray(observation, dtype=float))
        _, y2 = self.normalized_errors(state)
        g = self._gains  # per axis (3,), or per row (n, 3) for stacked controllers
        return y2 * performance_bound(obs[:, _TIME], g["rho2_0"], g["rho2_inf"], g["l2"]) + obs[:, _RATE]

    def normalized_errors(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(Υ1, Υ2), each (n_envs, 3): the normalized angle and rate errors computed from the observation
        passed to the :meth:`predict` call that returned ``state``. |Υ| ≥ 1 is an envelope violation."""
        state = np.atleast_2d(np.asarray(state, dtype=float))
        return state[:, 6:9].copy(), state[:, 9:12].copy()


# ---- its forms for export and margins, and its registration ----------------------------------------------
def _decay_groups(decay: np.ndarray) -> list[int]:
    """For each axis, the first axis with the same decay rate (one ``expf`` per distinct rate)."""
    return [next(k for k in range(3) if decay[k] == decay[j]) for j in range(3)]


def c_block(ctrl: PPNPICascade, prefix: str) -> CBlock:
    """The law in C99 (:mod:`controllers.c_source`): constants, state and ``<prefix>_step``."""
    g, p = per_axis(ctrl), prefix.upper()
    consts = ""
    for i in (1, 2):
        consts += c_array(f"{p}_RHO{i}_SPAN", g[f"rho{i}_0"] - g[f"rho{i}_inf"])  # ρ0 − ρ∞, in float64
        consts += c_array(f"{p}_RHO{i}_INF", g[f"rho{i}_inf"])
    for k in ("lambda_p", "lambda_i", "k_p", "k_i", "upsilon_max"):
        consts += c_array(f"{p}_{k.upper()}", g[k])
    consts += c_array(f"{p}_OUT_SCALE", ctrl._out_scale)
    consts += f"static const float {p}_DT = {c_float(ctrl.dt)};\n"
    exps = []
    for i in (1, 2):
        decay = g[f"l{i}"]
        groups = _decay_groups(decay)
        for j in range(3):
            if groups[j] == j:
                exps.append(f"    const float e{i}_{j} = expf(-{c_float(decay[j])} * t);")
        exps.append(f"    const float e{i}[3] = {{{', '.join(f'e{i}_{k}' for k in groups)}}};")
    ff, aw = ctrl._feedforward, ctrl._anti_windup
    fn = f"""\
static float {prefix}_gamma(float y) {{
    const float y2 = y * y;
    return y * (1.0f + y2 * (1.0f / 3.0f + y2 / 5.0f));
}}

/* PPN-PI cascade (controllers.ppn_pi.PPNPICascade): normalized errors on the decaying envelopes, the quintic
   Gamma, nonlinear PI outer (angle) and inner (rate) loops. Writes the action clipped to [-1, 1]. */
static void {prefix}_step({prefix}_state_t *s, int fresh, const float *obs, float action[3]) {{
    const float t = obs[QA_TIME];
    float ff[3] = {{0.0f, 0.0f, 0.0f}};
    (void)fresh;
{"    qa_feedforward(obs, ff);" if ff else "    (void)ff;"}
{chr(10).join(exps)}
    for (int j = 0; j < 3; ++j) {{
        const float clip = {p}_UPSILON_MAX[j];
        const float y1 = obs[QA_ANGLE_ERROR + j] / ({p}_RHO1_SPAN[j] * e1[j] + {p}_RHO1_INF[j]);
        float g1 = {prefix}_gamma(qa_clip(y1, -clip, clip));
        const float alpha = {p}_LAMBDA_P[j] * g1 + {p}_LAMBDA_I[j] * s->i1[j]{" + ff[j]" if ff else ""};
        const float y2 = (alpha - obs[QA_RATES + j]) / ({p}_RHO2_SPAN[j] * e2[j] + {p}_RHO2_INF[j]);
        float g2 = {prefix}_gamma(qa_clip(y2, -clip, clip));
        const float u = ({p}_K_P[j] * g2 + {p}_K_I[j] * s->i2[j]) * {p}_OUT_SCALE[j];
{
        '''        if ((u >= 1.0f && g1 > 0.0f) || (u <= -1.0f && g1 < 0.0f)) g1 = 0.0f;
        if ((u >= 1.0f && g2 > 0.0f) || (u <= -1.0f && g2 < 0.0f)) g2 = 0.0f;'''
        if aw
        else ""
    }
        s->i1[j] += g1 * {p}_DT;
        s->i2[j] += g2 * {p}_DT;
        action[j] = qa_clip(u, -1.0f, 1.0f);
    }}
}}
"""
    desc = [
        f"{prefix}: PPN-PI cascade, params {ctrl.params.to_dict()}",
        f"  dt {ctrl.dt} s, Upsilon clip {list(g['upsilon_max'])}, output scale {list(ctrl._out_scale)}",
    ]
    return CBlock(prefix, consts, "    float i1[3];\n    float i2[3];\n", fn, desc)


def _onnx_gamma(g: ox.Graph, y: str) -> str:
    y2 = g.op("Mul", y, y)
    inner = g.bin("Add", g.bin("Div", y2, np.float32(5.0)), np.float32(1.0 / 3.0))
    return g.op("Mul", y, g.bin("Add", g.op("Mul", y2, inner), np.float32(1.0)))


def onnx_law(g: ox.Graph, ctrl: PPNPICascade, obs: str, st: ox.State, fresh: str) -> str:
    """The law as ONNX nodes on ``g`` (:mod:`controllers.onnx_ops`); returns the clipped action."""
    k = {n: np.asarray(v, np.float64) for n, v in ctrl._gains.items()}
    i1, i2 = st.take(3, fresh), st.take(3, fresh)
    t = g.cols(obs, ox.COL["time"], ox.COL["time"] + 1)

    def rho(i: int) -> str:
        e = g.op("Exp", g.bin("Mul", t, -k[f"l{i}"]))
        return g.bin("Add", g.bin("Mul", e, k[f"rho{i}_0"] - k[f"rho{i}_inf"]), k[f"rho{i}_inf"])

    c = k["upsilon_max"]
    g1 = _onnx_gamma(g, g.clip(g.op("Div", ox.block(g, obs, "angle_error"), rho(1)), -c, c))
    alpha = g.op("Add", g.bin("Mul", g1, k["lambda_p"]), g.bin("Mul", i1, k["lambda_i"]))
    if ctrl._feedforward:
        alpha = g.op("Add", alpha, ox.feedforward(g, obs))
    g2 = _onnx_gamma(g, g.clip(g.op("Div", g.op("Sub", alpha, ox.block(g, obs, "rates")), rho(2)), -c, c))
    u = g.bin("Mul", g.op("Add", g.bin("Mul", g2, k["k_p"]), g.bin("Mul", i2, k["k_i"])), ctrl._out_scale)
    if ctrl._anti_windup:
        zero = g.const(0.0)
        g1 = g.op("Where", ox.pushes(g, u, g1), zero, g1)
        g2 = g.op("Where", ox.pushes(g, u, g2), zero, g2)
    st.put(g.op("Add", i1, g.bin("Mul", g1, np.float32(ctrl.dt))))
    st.put(g.op("Add", i2, g.bin("Mul", g2, np.float32(ctrl.dt))))
    return g.clip(u, -1.0, 1.0)


def linear_row(controller: PPNPICascade, axis: int):
    """Axis ``axis`` linearized at zero error as a 1×2 discrete system on (θ, ω) (:mod:`controllers.margins`):
    Γ'(0) = 1 and ρ = ρ∞, so ``C_ω = (K_P + K_I·dt/(z − 1))/ρ2∞`` and ``C_θ = C_ω·(Λ_P + Λ_I·dt/(z − 1))/ρ1∞``."""
    import control

    from .margins import discrete_pi, fed_by

    dt, p = controller.dt, controller.params
    inner = discrete_pi(p.k_p[axis] / p.rho2_inf[axis], p.k_i[axis] / p.rho2_inf[axis], dt)
    outer = discrete_pi(p.lambda_p[axis] / p.rho1_inf[axis], p.lambda_i[axis] / p.rho1_inf[axis], dt)
    # α − ω with α = −outer·θ (zero reference); u = inner·(α − ω) = −inner·(outer·θ + ω)
    rate_error = control.parallel(fed_by(outer, (1.0, 0.0)), control.ss([], [], [], [[0.0, 1.0]], dt))
    return control.series(rate_error, inner)


def operating_point(controller: PPNPICascade, scenario, seeds):
    """Its loops as they fly (:func:`controllers.margins.operating_point`)."""
    from .margins import operating_point as measure

    return measure(controller, scenario, seeds)


LAW = register(
    Law(
        name="ppn_pi",
        cls=PPNPICascade,
        policies={"ppn_pi": "paper", "ppn_pi_tuned": "tuned", "ppn_pi_nominal": "nominal", "ppn_pi_margins": "margins"},
        space=SearchSpace(
            controller=PPNPICascade,
            start=PPNPIParams.paper(upsilon_max=2.0),
            dims=(
                *(
                    (f, ax)
                    for f in ("lambda_p", "lambda_i", "k_p", "k_i", "rho1_scale", "rho2_scale")
                    for ax in (RP, YAW)
                ),
                ("upsilon_max", None),
            ),
            fixed={"anti_windup": True, "feedforward": True, "units": "accel"},
        ),
        c_block=c_block,
        onnx_law=onnx_law,
        linear_row=linear_row,
        operating_point=operating_point,
    )
)
"""The PPN-PI cascade in the law registry (:mod:`controllers.laws`)."""
