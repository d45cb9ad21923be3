"""The classical control laws as C99 (float32, libm only, no allocation), generated from a controller object.

:func:`law_block` turns any registered classical law (its ``c_block``, :mod:`controllers.laws`) into a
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

from .laws import law_of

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


def per_axis(ctrl: Any) -> dict[str, np.ndarray]:
    gains = {k: np.asarray(v, dtype=np.float64) for k, v in ctrl._gains.items()}
    if any(v.shape != (3,) for v in gains.values()):
        raise ValueError(f"{type(ctrl).__name__}: only a controller with one gain set exports (not a stacked one)")
    return gains


def law_block(ctrl: Any, prefix: str = "base") -> CBlock:
    """The :class:`CBlock` of a classical controller object (its actual parameters): its law's ``c_block``
    (:mod:`controllers.laws`)."""
    law = law_of(ctrl)
    if law is None or law.c_block is None:
        raise TypeError(f"no C form for {type(ctrl).__name__} (a registered law with a c_block has one)")
    return law.c_block(ctrl, prefix)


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
