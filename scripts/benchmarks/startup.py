"""Section 5. start-up in a fresh interpreter, numba cache warm and cold (see ``scripts/benchmark.py``)."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile

import quad_attitude_env  # noqa: F401  (registers QuadAttitude-v0)

from .common import record


# ---- 5. start-up ---------------------------------------------------------------------------------------------------
def startup() -> None:
    print("\n== 5. start-up: fresh interpreter, import + make + reset + first step ==")
    code = (
        "import time; t=time.perf_counter(); import gymnasium as gym, numpy as np, quad_attitude_env; "
        "e=gym.make('QuadAttitude-v0'); e.reset(seed=0); e.step(np.zeros(3)); "
        "from quad_attitude_env.vector_env import QuadAttitudeVectorEnv; v=QuadAttitudeVectorEnv(4); v.reset(seed=0); "
        "v.step(np.zeros((4, 3))); print(time.perf_counter()-t)"
    )
    warm = float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout)
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        cold = float(
            subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env).stdout
        )
    env = {**os.environ, "QUAD_ATTITUDE_BACKEND": "numpy"}
    numpy_only = float(
        subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env).stdout
    )
    record("startup_warm_s", warm, f"numba cache warm: {warm:5.2f} s")
    record("startup_cold_s", cold, f"numba cache cold (compiles the kernels): {cold:5.2f} s")
    record("startup_numpy_s", numpy_only, f"numpy backend (no numba import): {numpy_only:5.2f} s")
