"""The classical control laws as C99 (float32, libm only, no allocation), generated from a controller object.

:func:`law_block` turns a :class:`~controllers.CascadePID` or :class:`~controllers.PPNPICascade` into a
:class:`CBlock`: its constants (the object's own gains, envelope, clamps, filter coefficient, output scale, ``dt``),
its state (integrators, filter) and a function ``<prefix>_step(state, fresh, obs, action)`` that computes the
clipped action of one observation exactly as the Python law does, in float32. :func:`program` assembles blocks
into one translation unit with the three entry points every exported policy has::

    size_t qa_state_size(void);
    void qa_reset(void *state);
    void qa_step(void *state, const float obs[19], float action[3]);

State semantics as ``predict``: :c:func:`qa_reset` starts an episode; :c:func:`qa_step` also starts fresh when the
observation's time is ≤ 0 (the first observation of an episode), like the Python policies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from quad_attitude_env.task import OBS_DIM, OBS_SLICES

from .pid import CascadePID
from .ppn_pi import PPNPICascade

ACT_DIM = 3
OBS_COLUMNS = {name: s.start for name, s in OBS_SLICES.items()}
"""Observation column of the first entry of each named block (layout :data:`quad_attitude_env.OBS_SLICES`)."""


def c_float(v: float) -> str:
    """A float32 C literal that rounds to the same float32 as ``v`` (9 significant digits round-trip)."""
    f = float(np.float32(v))
    if math.isinf(f):
        return "INFINITY" if f > 0 else "-INFINITY"
    if math.isnan(f):
        raise ValueError(f"cannot emit NaN as a constant (got {v!r})")
    text = f"{f:.9g}"
    if "e" not in text and "." not in text:
        text += ".0"
    return text + "f"


def c_array(name: str, values: Any, per_line: int = 8) -> str:
    """``static const float name[...] = {...};`` (1-D or 2-D, row-major), values rounded to float32."""
    arr = np.asarray(values, dtype=np.float64)
    dims = "".join(f"[{d}]" for d in arr.shape)

    def row(v: np.ndarray) -> str:
        flat = [c_float(x) for x in v]
        return ",\n    ".join(", ".join(flat[i : i + per_line]) for i in range(0, len(flat), per_line))

    if arr.ndim == 1:
        body = row(arr)
    elif arr.ndim == 2:
        body = ",\n    ".join("{" + row(r) + "}" for r in arr)
    else:
        raise ValueError(f"{name}: only 1-D or 2-D arrays, got shape {arr.shape}")
    return f"static const float {name}{dims} = {{\n    {body}\n}};\n"


@dataclass
class CBlock:
    """One part of a generated policy: ``constants`` and ``functions`` (C text at file scope), ``state`` (the
    members of its state struct ``<prefix>_state_t``, may be empty) and ``prefix`` (its step function is
    ``<prefix>_step``)."""

    prefix: str
    constants: str
    state: str
    functions: str
    description: list[str] = field(default_factory=list)
    """Lines for the generated file's header comment (what the block is, from which parameters)."""
    helpers: str = ""
    """File-scope helper functions the block needs (emitted once per distinct text, before every block)."""


_HELPERS = """\
static float qa_clip(float v, float lo, float hi) { return v < lo ? lo : (v > hi ? hi : v); }
"""

_FEEDFORWARD = """\
/* Reference Euler-angle rates mapped to body rates at the measured attitude [rad/s]. */
static void qa_feedforward(const float *obs, float ff[3]) {
    const float sr = sinf(obs[QA_ANGLES]), cr = cosf(obs[QA_ANGLES]);
    const float sp = sinf(obs[QA_ANGLES + 1]), cp = cosf(obs[QA_ANGLES + 1]);
    const float dr = obs[QA_REF_RATES], dp = obs[QA_REF_RATES + 1], dy = obs[QA_REF_RATES + 2];
    ff[0] = dr - sp * dy;
    ff[1] = cr * dp + sr * cp * dy;
    ff[2] = -sr * dp + cr * cp * dy;
}
"""


def _per_axis(ctrl: Any) -> dict[str, np.ndarray]:
    gains = {k: np.asarray(v, dtype=np.float64) for k, v in ctrl._gains.items()}
    if any(v.shape != (3,) for v in gains.values()):
        raise ValueError(f"{type(ctrl).__name__}: only a controller with one gain set exports (not a stacked one)")
    return gains


def _pid_block(ctrl: CascadePID, prefix: str) -> CBlock:
    g, p = _per_axis(ctrl), prefix.upper()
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


def _decay_groups(decay: np.ndarray) -> list[int]:
    """For each axis, the first axis with the same decay rate (one ``expf`` per distinct rate)."""
    return [next(k for k in range(3) if decay[k] == decay[j]) for j in range(3)]


def _ppn_pi_block(ctrl: PPNPICascade, prefix: str) -> CBlock:
    g, p = _per_axis(ctrl), prefix.upper()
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


def law_block(ctrl: Any, prefix: str = "base") -> CBlock:
    """The :class:`CBlock` of a classical controller object (its actual parameters)."""
    if isinstance(ctrl, CascadePID):
        return _pid_block(ctrl, prefix)
    if isinstance(ctrl, PPNPICascade):
        return _ppn_pi_block(ctrl, prefix)
    raise TypeError(f"no C form for {type(ctrl).__name__} (classical: CascadePID, PPNPICascade)")


def header(name: str) -> str:
    """The header of an exported policy: the three entry points and the observation layout."""
    guard = f"QA_POLICY_{name.upper()}_H".replace("-", "_").replace(".", "_")
    cols = "\n".join(f"#define QA_{k.upper()} {v}" for k, v in OBS_COLUMNS.items())
    return f"""\
/* Policy "{name}" exported from quad-attitude: float32, C99, libm only, no allocation.
   obs[19] is the env's raw observation (layout below, FRD body frame, rad, rad/s, s; docs/export.md);
   action[3] the env's normalized torque command in [-1, 1] (roll, pitch, yaw). */
#ifndef {guard}
#define {guard}

#include <stddef.h>

#define QA_OBS_DIM {OBS_DIM}
#define QA_ACT_DIM {ACT_DIM}
{cols}

#ifdef __cplusplus
extern "C" {{
#endif

/* Bytes of the policy state (fixed). The caller provides it, aligned for float. */
size_t qa_state_size(void);
/* Start an episode: clears the state. */
void qa_reset(void *state);
/* One control step: the action for observation obs (a step with obs[QA_TIME] <= 0 also starts fresh). */
void qa_step(void *state, const float obs[QA_OBS_DIM], float action[QA_ACT_DIM]);

#ifdef __cplusplus
}}
#endif

#endif
"""


def program(name: str, blocks: list[CBlock], step_body: str, notes: list[str] = ()) -> tuple[str, str]:
    """(header, source) of a policy from its blocks: file-scope helpers, each block's constants, state struct
    and functions, the state ``qa_state_t`` (a ``started`` flag and one member per block with state) and the
    three entry points; ``step_body`` is the C body of :c:func:`qa_step` after ``fresh`` is decided (it reads
    ``obs``, ``st`` and ``fresh`` and writes ``action``)."""
    parts = [_HELPERS]
    if "qa_feedforward" in "".join(b.functions for b in blocks):
        parts.append(_FEEDFORWARD)
    parts.extend(dict.fromkeys(b.helpers for b in blocks if b.helpers))
    members = ["    unsigned int started;\n"]
    for b in blocks:
        parts.append(b.constants)
        state = b.state or "    char unused; /* no memory */\n"
        parts.append(f"typedef struct {{\n{state}}} {b.prefix}_state_t;\n")
        members.append(f"    {b.prefix}_state_t {b.prefix};\n")
        parts.append(b.functions)
    lines = [f"   {line}" for b in blocks for line in b.description] + [f"   {n}" for n in notes]
    comment = "\n".join(lines).replace("*/", "* /")
    source = f"""\
/* Policy "{name}" generated by quad-attitude (scripts/export.py) from the loaded policy's parameters.
{comment}
   Arithmetic in float32 throughout (see docs/export.md for the precision). */
#include "{name}.h"

#include <math.h>
#include <string.h>

{chr(10).join(parts)}
typedef struct {{
{"".join(members)}}} qa_state_t;

size_t qa_state_size(void) {{ return sizeof(qa_state_t); }}

void qa_reset(void *state) {{ memset(state, 0, sizeof(qa_state_t)); }}

void qa_step(void *state, const float obs[QA_OBS_DIM], float action[QA_ACT_DIM]) {{
    qa_state_t *st = (qa_state_t *)state;
    const int fresh = !st->started || obs[QA_TIME] <= 0.0f;
    if (fresh) qa_reset(st);
    st->started = 1u;
{step_body}}}
"""
    return header(name), source


def controller_program(ctrl: Any, name: str) -> tuple[str, str]:
    """(header, source) of a classical controller as a policy."""
    block = law_block(ctrl, "law")
    return program(name, [block], "    law_step(&st->law, fresh, obs, action);\n")
