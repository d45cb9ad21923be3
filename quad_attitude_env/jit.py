"""The scalar-style helper registry and the backend choice shared by every kernel module.

A helper marked :func:`jitable` is written once on scalars-or-columns: under the ``"numpy"`` backend it runs
as plain numpy on index arrays (or scalars), under ``"numba"`` it is registered with
:func:`numba.extending.register_jitable` when the compiled drivers are first built (:func:`njit`). Only
elementwise operations, no Python branches on values (use :func:`select`).

Choose the backend with the environment variable ``QUAD_ATTITUDE_BACKEND=numpy|numba`` (default: numba when
importable) or per task (``AttitudeTask(..., backend=...)``).
"""

from __future__ import annotations

import functools
import importlib.util
import os

import numpy as np

try:
    from numba import prange
except ImportError:  # the numpy backend never runs the loop drivers
    prange = range

BACKENDS = ("numpy", "numba")

JITABLE: list = []
"""Every helper marked :func:`jitable`, in definition order (registered with numba on first numba use)."""
_REGISTERED: set = set()


def jitable(fn):
    """Mark ``fn`` as a helper the numba backend compiles (registered lazily, on first numba use)."""
    JITABLE.append(fn)
    return fn


def select(cond, a, b):
    """``a`` where ``cond`` else ``b`` (``np.where``; a scalar conditional under numba)."""
    return np.where(cond, a, b)


def any_(cond) -> bool:
    """Whether ``cond`` holds for any row (``np.any``; the scalar itself under numba). Guards work that only
    some rows need: the numpy form computes it for all rows and keeps it with :func:`select`."""
    return bool(np.any(cond))


@jitable
def clamp(v, lo, hi):
    """``v`` limited to [lo, hi] (``np.clip``)."""
    return np.minimum(np.maximum(v, lo), hi)


@jitable
def wrap(angle):
    """Wrap an angle [rad] to (−π, π]."""
    return np.pi - np.mod(np.pi - angle, 2.0 * np.pi)


@functools.cache
def numba_available() -> bool:
    """Whether numba is importable (looked up once per process)."""
    return importlib.util.find_spec("numba") is not None


def default_backend() -> str:
    """``$QUAD_ATTITUDE_BACKEND`` if set, else ``"numba"`` when numba is importable, else ``"numpy"``."""
    name = os.environ.get("QUAD_ATTITUDE_BACKEND", "").strip().lower()
    if name:
        if name not in BACKENDS:
            raise ValueError(f"QUAD_ATTITUDE_BACKEND must be one of {BACKENDS}, got {name!r}")
        return name
    return "numba" if numba_available() else "numpy"


def max_threads() -> int:
    """The most threads a kernel call may use: numba's pool size (``$NUMBA_NUM_THREADS``, default the
    machine's cores) when numba is importable, else 1 (the numpy backend steps on one core)."""
    if not numba_available():
        return 1
    import numba

    return int(numba.config.NUMBA_NUM_THREADS)


_PROCESS_THREADS: list[int | None] = [None]


def use_threads(num_threads: int | None) -> None:
    """The thread count that ``num_threads=None`` means in this process from now on (None: all cores). A
    worker of a process pool calls ``use_threads(1)`` so that the pool's workers do not compete for the
    cores."""
    _PROCESS_THREADS[0] = None if num_threads is None else check_threads(num_threads)


def check_threads(num_threads: int | None) -> int:
    """``num_threads`` validated (an integer in [1, :func:`max_threads`]); None means the process default
    (:func:`use_threads`), all cores unless set."""
    top = max_threads()
    if num_threads is None:
        return top if _PROCESS_THREADS[0] is None else _PROCESS_THREADS[0]
    if isinstance(num_threads, bool) or int(num_threads) != num_threads or not 1 <= num_threads <= top:
        raise ValueError(f"num_threads must be an integer in [1, {top}] or None (all cores), got {num_threads!r}")
    return int(num_threads)


def set_threads(n: int) -> None:
    """Use ``n`` threads in the next parallel kernel call (numba's ``set_num_threads``; per calling thread)."""
    import numba

    numba.set_num_threads(n)


THREADING_LAYERS = ("tbb", "workqueue")
"""numba threading layers the parallel kernels run on, in order of preference (unless ``NUMBA_THREADING_LAYER``
is set): TBB scales the env's rows better than ``workqueue`` (docs/benchmarks.md). Never OpenMP: numba's OpenMP
runtime and torch's contend for the cores, and training processes side by side slow down several times."""


TBB_MIN_INTERFACE = 12060
"""The oldest TBB numba's layer accepts (``TBB_INTERFACE_VERSION``, TBB 2021 update 6)."""


@functools.cache
def _load_tbb() -> bool:
    """Whether numba's TBB layer can load. pip puts the ``tbb`` package's ``libtbb.so.12`` in the environment's
    ``lib/``, outside the dynamic loader's path, where numba does not find it
    (https://github.com/numba/numba/issues/7148): it is loaded here by its full path first, found through the
    package's file list. Once per process (every parallel driver's compilation asks)."""
    import ctypes
    from importlib import metadata

    try:
        files = metadata.files("tbb") or []
    except metadata.PackageNotFoundError:
        return False
    for f in files:
        if f.name == "libtbb.so.12":
            try:
                lib = ctypes.CDLL(str(f.locate()), mode=ctypes.RTLD_GLOBAL)
                lib.TBB_runtime_interface_version.restype = ctypes.c_int
                if lib.TBB_runtime_interface_version() < TBB_MIN_INTERFACE:
                    return False
                from numba.np.ufunc import tbbpool  # noqa: F401  (raises if numba was built without it)
            except (OSError, AttributeError, ImportError):
                return False
            return True
    return False


def _threading_layer() -> None:
    """Run parallel kernels on the first of :data:`THREADING_LAYERS` that loads (TBB when the ``tbb`` package is
    installed, a default dependency on Linux x86-64), unless ``NUMBA_THREADING_LAYER`` is set. Rows are
    independent, so results do not depend on the layer or the thread count (``tests/test_threads.py``)."""
    import numba

    tbb = _load_tbb()  # also where NUMBA_THREADING_LAYER names TBB, which numba could not find by itself
    if "NUMBA_THREADING_LAYER" not in os.environ:
        numba.config.THREADING_LAYER = THREADING_LAYERS[0] if tbb else THREADING_LAYERS[1]


def njit(fn, cache: bool = True, parallel: bool = False):
    """``numba.njit(cache=cache, error_model="numpy", parallel=parallel)(fn)`` after registering every
    :func:`jitable` helper defined so far (``parallel``: its ``prange`` loops run on numba's thread pool).
    With numpy's error model a float division by zero gives inf or nan, as under the numpy backend (the
    kernel reports a non-finite state), instead of raising ``ZeroDivisionError``; it also spares the divisor
    checks in the hot loop.

    numba's on-disk cache is invalidated by changes to ``fn``'s own source file only, not to the helpers it
    calls in other modules: after editing a helper, touch the driver's module or clear ``__pycache__``."""
    import numba
    from numba.extending import overload, register_jitable

    if not _REGISTERED:

        @overload(select)
        def _select_scalar(cond, a, b):
            def impl(cond, a, b):
                return a if cond else b

            return impl

        @overload(any_)
        def _any_scalar(cond):
            def impl(cond):
                return cond

            return impl

        _REGISTERED.add(select)
    for helper in JITABLE:
        if helper not in _REGISTERED:
            register_jitable(helper)
            _REGISTERED.add(helper)
    if parallel:
        _threading_layer()
    return numba.njit(cache=cache, error_model="numpy", parallel=parallel)(fn)
