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

from quad_attitude_env.task import OBS_DIM, OBS_SLICES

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

    def __repr__(self) -> str:
        return f"CPolicy({self.path.name}, state {self.state_size} B)"


TIME_COL = OBS_SLICES["time"].start
