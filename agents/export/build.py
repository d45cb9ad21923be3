"""Building an exported C policy with the host compiler and running it from Python (:class:`CPolicy`, ctypes).

:func:`build_shared` compiles ``<name>.c`` (plus a small row-loop harness, not part of the policy) into a shared
library; :class:`CPolicy` is that library behind SB3's ``predict``, one fixed-size state per env, so the package's
own rollout and evaluation fly it like the Python policy it came from.
"""

from __future__ import annotations

import ctypes
import shutil
import subprocess
from pathlib import Path

import numpy as np

from controllers.linear import FLOAT32_STEPS
from quad_attitude_env.task import OBS_DIM

HOST_FLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-fPIC", "-shared")
"""Host build: strict C99 with warnings as errors (x86-64 SSE: no fused multiply-add, plain float32 rounding)."""

_ROWS = """\
#include <stddef.h>
#include "{name}.h"
/* Test harness: qa_step on n rows (states of qa_state_size() bytes each); rows with start[i] != 0 reset first. */
void qa_step_rows(size_t n, unsigned char *states, const float *obs, const unsigned char *start, float *action) {{
    const size_t size = qa_state_size();
    for (size_t i = 0; i < n; ++i) {{
        if (start[i]) qa_reset(states + i * size);
        qa_step(states + i * size, obs + i * QA_OBS_DIM, action + i * QA_ACT_DIM);
    }}
}}
"""


def compiler() -> str | None:
    """The host C compiler (``$CC``, ``cc`` or ``gcc``), or None."""
    import os

    for cc in (os.environ.get("CC"), "cc", "gcc"):
        if cc and shutil.which(cc):
            return cc
    return None


def write_sources(header: str, source: str, name: str, out: Path) -> tuple[Path, Path]:
    """Write ``<name>.h`` and ``<name>.c`` into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    h, c = out / f"{name}.h", out / f"{name}.c"
    h.write_text(header)
    c.write_text(source)
    return h, c


def build_shared(c_path: Path, out: Path | None = None) -> Path:
    """Compile the policy ``c_path`` (its header beside it) with the row harness into ``lib<name>.so``."""
    cc = compiler()
    if cc is None:
        raise RuntimeError("no C compiler found (set CC or install gcc)")
    c_path = Path(c_path)
    out = Path(out) if out is not None else c_path.parent
    name = c_path.stem
    rows = out / f"{name}_rows.c"
    rows.write_text(_ROWS.format(name=name))
    lib = out / f"lib{name}.so"
    cmd = [cc, *HOST_FLAGS, "-I", str(c_path.parent), str(c_path), str(rows), "-o", str(lib), "-lm"]
    run = subprocess.run(cmd, capture_output=True, text=True)
    if run.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{run.stderr}")
    return lib


class CPolicy:
    """A compiled exported policy behind ``predict`` (batch ``(n, 19)`` or one observation ``(19,)``); the state is
    an ``(n, qa_state_size())`` uint8 array, reset where ``episode_start`` is True (and by the C itself where the
    observation's time is ≤ 0). Actions are the C's float32 values."""

    finite_difference_steps = FLOAT32_STEPS
    """Its finite-difference steps for linearization (it computes in float32)."""

    def __init__(self, library: str | Path):
        self.path = Path(library)
        self._lib = ctypes.CDLL(str(self.path))
        self._lib.qa_state_size.restype = ctypes.c_size_t
        self._lib.qa_step.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
        self._lib.qa_reset.argtypes = [ctypes.c_void_p]
        self._lib.qa_step_rows.argtypes = [ctypes.c_size_t, *(ctypes.c_void_p,) * 4]
        self.state_size = int(self._lib.qa_state_size())

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        obs = np.ascontiguousarray(observation, dtype=np.float32)
        single = obs.ndim == 1
        obs = obs.reshape(-1, OBS_DIM)
        n = obs.shape[0]
        start = np.zeros(n, dtype=np.uint8)
        if state is None or np.shape(state) != (n, self.state_size):
            state = np.zeros((n, self.state_size), dtype=np.uint8)
            start[:] = 1
        else:
            state = np.array(state, dtype=np.uint8, copy=True)
        if episode_start is not None:
            start |= np.asarray(episode_start, dtype=bool).reshape(n).astype(np.uint8)
        action = np.empty((n, 3), dtype=np.float32)
        ptr = lambda a: a.ctypes.data_as(ctypes.c_void_p)  # noqa: E731
        self._lib.qa_step_rows(n, ptr(state), ptr(obs), ptr(start), ptr(action))
        return (action[0] if single else action), state

    def state_vector(self, state) -> np.ndarray:
        """The float members of one env's C state as a flat float64 vector: the 4-byte words after the
        ``started`` flag, read as float32 (every member of a generated state struct is a float, or unused
        padding that the code never reads)."""
        return np.asarray(state, dtype=np.uint8).reshape(-1)[4:].view(np.float32).astype(np.float64)

    def state_from_vector(self, vector, like):
        """The inverse of :meth:`state_vector`: ``like`` with its float words replaced (float32)."""
        out = np.array(like, dtype=np.uint8, copy=True)
        flat = out.reshape(-1)
        flat[4:] = np.asarray(vector, dtype=np.float32).view(np.uint8)
        return out

    def __repr__(self) -> str:
        return f"CPolicy({self.path.name}, state {self.state_size} B)"


_TIMING_MAIN = """\
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <time.h>
#include "{name}.h"
#include "trace.h"
static double state_buf[1024];
int main(void) {{
    float action[3];
    volatile float sink = 0.0f;
    struct timespec t0, t1;
    double best = 1e30;
    for (int round = 0; round < {rounds}; ++round) {{
        qa_reset(state_buf);
        clock_gettime(CLOCK_MONOTONIC, &t0);
        for (int k = 0; k < QA_TRACE_STEPS; ++k) {{
            qa_step(state_buf, QA_TRACE_OBS[k], action);
            sink += action[0];
        }}
        clock_gettime(CLOCK_MONOTONIC, &t1);
        const double ns = (t1.tv_sec - t0.tv_sec) * 1e9 + (t1.tv_nsec - t0.tv_nsec);
        if (ns < best) best = ns;
    }}
    printf("%.3f\\n", best / QA_TRACE_STEPS);
    return sink == 12345.0f;
}}
"""


def host_step_ns(c_path: Path, trace_obs: np.ndarray, out: Path, rounds: int = 20) -> float:
    """Nanoseconds per ``qa_step`` on this CPU: the host build (``-O2``) replaying ``trace_obs`` (steps, 19),
    best of ``rounds`` passes, timed in C (no Python or ctypes in the loop)."""
    from .mcu import write_trace

    c_path, out = Path(c_path), Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_trace(trace_obs, np.zeros((len(trace_obs), 3)), out / "trace.h")
    main = out / "timing_main.c"
    main.write_text(_TIMING_MAIN.format(name=c_path.stem, rounds=rounds))
    exe = out / f"{c_path.stem}_timing"
    cmd = [compiler() or "cc", "-std=c99", "-O2", "-I", str(c_path.parent), "-I", str(out), str(c_path), str(main),
           "-o", str(exe), "-lm"]  # fmt: skip
    run = subprocess.run(cmd, capture_output=True, text=True)
    if run.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{run.stderr}")
    return float(subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout)
