"""Shared machinery of the classical controllers: SB3 ``PolicyPredictor`` batching, per-env state, params.

A controller is a pure control law ``law(obs, state) -> (action, new_state)`` on batches; this module
wraps it into SB3's protocol

    predict(observation, state=None, episode_start=None, deterministic=False) -> (action, state)

- ``observation`` is one observation ``(19,)`` or a batch ``(n_envs, 19)`` (layout
  :data:`quad_attitude_env.OBS_SLICES`); the action has the matching shape ``(3,)`` / ``(n_envs, 3)``,
  float32, clipped to [−1, 1].
- ``state`` is a float64 array ``(n_envs, state_dim)`` holding each env's memory (integrators, filters, the
  last normalized errors); pass back what the previous call returned. ``None`` (or a state of the wrong
  shape) starts every row fresh.
- Rows with ``episode_start`` True start fresh, and so does any row whose observed ``time`` is 0 (the first
  observation of an episode), so a loop that forgets ``episode_start`` still resets correctly. Resetting a
  row is just overwriting it with the initial row: cheap and idempotent, as SB3's ``evaluate_policy``
  needs (it keeps ``episode_start`` True for envs that have finished their share of episodes).
- The input ``state`` is never modified; a new array is returned.

Speed: each law is written once, elementwise, and runs on two kinds of operands — numpy arrays for a batch
(all rows and axes at once) and, for one observation, Python floats axis by axis (:class:`FloatOps`; numpy
costs ~1 µs per operation on a 3-element array). Both give bit-identical results (tested); measured on the
shared 2-core machine (``scripts/benchmark.py`` section 3), one env: PPN-PI (paper) 39 → 7 µs per call,
PID 43 → 8 µs; N = 1024: ≈ 0.24 µs per env, unchanged.

Controllers read only the observation and their constructor arguments: control step ``dt`` [s], action
scale ``torque_scale`` [N·m per unit action] (``env.unwrapped.torque_scale``) and, for the "accel" units
option, the nominal inertia ``inertia`` [kg·m²] (``env.unwrapped.scenario.params.inertia``).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from quad_attitude_env.dynamics import _euler_rates_to_body, euler_rates_to_body_rates
from quad_attitude_env.task import OBS_DIM, OBS_SLICES

UNITS = ("accel", "torque")
"""Meaning of a control law's output: "accel" — angular-acceleration command [rad/s²], torque = J·u with the
nominal inertia J; "torque" — body moment [N·m]."""

TUNED_GAINS_PATH = Path(__file__).with_name("tuned_gains.json")
"""Where :mod:`scripts.tune_controllers` writes the tuned gains (committed with provenance)."""

_T = slice(OBS_SLICES["time"].start, OBS_SLICES["time"].stop)
_ANG, _REF_RATE = OBS_SLICES["angles"], OBS_SLICES["ref_rates"]
T_COL = OBS_SLICES["time"].start
"""Observation columns for the one-env path: time, and the first (roll) column of the per-axis blocks."""
ANG_COL, RATE_COL = OBS_SLICES["angles"].start, OBS_SLICES["rates"].start
REF_RATE_COL, ERR_COL = OBS_SLICES["ref_rates"].start, OBS_SLICES["angle_error"].start
_ONE_ROW = ((OBS_DIM,), (1, OBS_DIM))


# ---- elementwise operations: one control law, two kinds of operands ---------------------------------------
class ArrayOps:
    """The law's non-arithmetic operations on numpy arrays: the batched path (rows × axes at once)."""

    exp = staticmethod(np.exp)
    clip = staticmethod(np.clip)
    where = staticmethod(np.where)


_EXP_CACHE: dict[float, float] = {}
_EXP_CACHE_SIZE = 8192


class FloatOps:
    """The same operations on Python floats: the one-env path calls the law once per axis with floats (numpy
    on 1-element arrays costs ~1 µs per operation, a float operation ~30 ns). Rounding matches
    :class:`ArrayOps` bit for bit: ``exp`` is numpy's (``math.exp`` differs in the last bit for ~5 % of
    inputs), memoized (the controllers' exponents are −l·t on the episode's time grid, so they repeat every
    episode); ``clip`` returns ``v`` unless it is outside [lo, hi], like ``np.clip`` (NaN passes through)."""

    @staticmethod
    def exp(x: float) -> float:
        y = _EXP_CACHE.get(x)
        if y is None:
            if len(_EXP_CACHE) >= _EXP_CACHE_SIZE:
                _EXP_CACHE.clear()
            y = _EXP_CACHE[x] = float(np.exp(x))
        return y

    @staticmethod
    def clip(v: float, lo: float, hi: float) -> float:
        return lo if v < lo else hi if v > hi else v

    @staticmethod
    def where(cond: bool, a: float, b: float) -> float:
        return a if cond else b


def feedforward_rows(obs: np.ndarray) -> np.ndarray:
    """Reference Euler rates of a batch of observations mapped to body rates, (n, 3)."""
    return euler_rates_to_body_rates(obs[:, _ANG], obs[:, _REF_RATE])


def feedforward_one(o: list[float]) -> list[float]:
    """The same for one observation as a list of floats (the same kinematics function, on floats)."""
    r = REF_RATE_COL
    return [float(v) for v in _euler_rates_to_body(o[ANG_COL], o[ANG_COL + 1], o[r], o[r + 1], o[r + 2])]


def pushes_saturation(action, signal):
    """True where ``action`` is saturated (|a| ≥ 1) and ``signal`` pushes it further (same sign): the
    conditional-integration test of the anti-windup (arrays or floats)."""
    return (action >= 1.0) & (signal > 0) | (action <= -1.0) & (signal < 0)


def _start_flag(episode_start) -> bool | None:
    """``episode_start`` of one env as a bool, or None if it is not one env's flag (the general path decides)."""
    if episode_start is None:
        return False
    if type(episode_start) is np.ndarray:
        return bool(episode_start.item()) if episode_start.size == 1 else None
    if isinstance(episode_start, bool | np.bool_):
        return bool(episode_start)
    return None


# ---- parameter validation ---------------------------------------------------------------------------------
def as_vec3(name: str, value: Any) -> tuple[float, float, float]:
    """A per-axis parameter as a tuple of 3 finite floats; a scalar is broadcast. ``ValueError`` names ``name``."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(3, float(arr))
    if arr.shape != (3,):
        raise ValueError(f"{name} must be a scalar or have 3 entries (roll, pitch, yaw), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return tuple(float(v) for v in arr)


def check_nonneg(name: str, vec: tuple[float, ...]) -> None:
    if any(v < 0 for v in vec):
        raise ValueError(f"{name} must be >= 0, got {vec!r}")


def check_positive(name: str, vec: tuple[float, ...]) -> None:
    if any(v <= 0 for v in vec):
        raise ValueError(f"{name} must be > 0, got {vec!r}")


class ParamsMixin:
    """``to_dict``/``from_dict``/``replace`` for the frozen params dataclasses; per-axis fields are listed in
    ``VECTOR_FIELDS`` and normalized to 3-tuples by :func:`as_vec3` in ``__post_init__``."""

    VECTOR_FIELDS: ClassVar[tuple[str, ...]] = ()

    def _normalize_vectors(self) -> None:
        for name in self.VECTOR_FIELDS:
            object.__setattr__(self, name, as_vec3(name, getattr(self, name)))

    def _check_units(self) -> None:
        if self.units not in UNITS:
            raise ValueError(f"units must be one of {UNITS}, got {self.units!r}")

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (lists for per-axis fields) — JSON-serializable, exactly what ran."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]):
        """Inverse of :meth:`to_dict`; unknown keys raise ``ValueError`` naming them."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"unknown {cls.__name__} field(s) {unknown}; valid fields: {sorted(names)}")
        return cls(**data)

    def replace(self, **changes: Any):
        """Copy with ``changes``; unknown keys raise ``ValueError`` naming them."""
        names = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(changes) - names)
        if unknown:
            raise ValueError(f"unknown {type(self).__name__} field(s) {unknown}; valid fields: {sorted(names)}")
        return dataclasses.replace(self, **changes)


def load_tuned(key: str, path: Path | str | None = None, airframe: str = "paper") -> dict[str, Any]:
    """The ``params`` dict of entry ``key`` of the tuned-gains JSON (see ``scripts/tune_controllers.py``); for an
    ``airframe`` other than ``"paper"``, of its entry under ``airframes.<airframe>``."""
    path = Path(path) if path is not None else TUNED_GAINS_PATH
    if not path.exists():
        raise FileNotFoundError(f"{path} not found; run `python scripts/tune_controllers.py` to create it")
    data = json.loads(path.read_text())
    if airframe != "paper":
        entries = data.get("airframes", {}).get(airframe, {})
        if key not in entries:
            controller = key.rsplit("_", 1)[0]
            raise KeyError(f"{path} has no gains {key!r} for airframe {airframe!r} (has {sorted(entries)}); tune "
                           f"them: scripts/tune_controllers.py --controller {controller} --airframe {airframe}, "
                           "then --export --install")  # fmt: skip
        return entries[key]["params"]
    if key not in data.get("controllers", {}):
        raise KeyError(f"{path} has no entry {key!r} (has {sorted(data.get('controllers', {}))})")
    return data["controllers"][key]["params"]


# ---- the PolicyPredictor wrapper ---------------------------------------------------------------------------
class BatchController:
    """Base of the classical controllers: SB3 ``predict`` over a pure batched control law.

    Subclasses set ``state_dim`` and ``GAINS``, fill ``self._gains`` (dict of per-axis gain arrays, shape (3,)
    — or (n_envs, 3) for the tuner's stacked controllers, see :meth:`stack`), call :meth:`_pack`, and write
    the law ONCE, elementwise (``_law(ops, ...)`` on :class:`ArrayOps` or :class:`FloatOps` operands), plus
    two thin adapters that feed it: :meth:`_law_rows` (a batch; (n, 3) operands, all axes at once) and
    :meth:`_law_one` (one env; the law called per axis on floats — ``predict``'s fast path, same rounding).
    """

    state_dim: ClassVar[int] = 0
    GAINS: ClassVar[tuple[str, ...]] = ()
    PARAMS: ClassVar[type]
    """The parameters dataclass (``from_dict``, ``replace``)."""
    PRESETS: ClassVar[dict[str, Any]] = {}
    """Preset name -> function returning the parameters."""
    DEFAULT_PRESET: ClassVar[str] = ""
    TUNED_ENTRIES: ClassVar[dict[str, str]] = {}
    """Preset name -> entry of the gains file: on an env whose airframe is not ``paper``, :meth:`from_env` takes
    these presets from that airframe's entries (``airframes.<name>.<entry>``)."""
    LABEL: ClassVar[str] = ""
    """Name of the controller in messages."""
    """Keys of ``_gains`` in the order the law unpacks them (``_out_scale`` is appended as the last one)."""
    params: Any

    def __init__(self, dt: float, torque_scale, inertia=None, units: str = "accel"):
        if not np.isfinite(dt) or dt <= 0:
            raise ValueError(f"dt must be a finite number > 0, got {dt!r}")
        self.dt = float(dt)
        self.torque_scale = np.asarray(as_vec3("torque_scale", torque_scale))
        check_positive("torque_scale", tuple(self.torque_scale))
        if units not in UNITS:
            raise ValueError(f"units must be one of {UNITS}, got {units!r}")
        if units == "accel" and inertia is None:
            raise ValueError("inertia (nominal Jx, Jy, Jz [kg·m²]) is required for units='accel'")
        self.inertia = None if inertia is None else np.asarray(as_vec3("inertia", inertia))
        if self.inertia is not None:
            check_positive("inertia", tuple(self.inertia))
        self.units = units
        # output u of the law -> normalized action: a = u * out_scale
        scale = self.inertia if units == "accel" else np.ones(3)
        self._out_scale = scale / self.torque_scale
        self._gains: dict[str, np.ndarray] = {}
        self._g: tuple = ()
        self._g_axes: list[tuple[float, ...]] | None = None

    def _pack(self) -> None:
        """Gains as the law takes them: ``_g`` a tuple of arrays (rows path) and, unless the gains differ per
        row (stacked), ``_g_axes`` one tuple of floats per axis (one-env path). Call after changing ``_gains``."""
        self._g = (*(self._gains[k] for k in self.GAINS), self._out_scale)
        if all(np.ndim(v) == 1 for v in self._g):
            self._g_axes = [tuple(float(v[j]) for v in self._g) for j in range(3)]
        else:
            self._g_axes = None

    @classmethod
    def from_env(cls, env, params: Any = None, **overrides: Any):
        """From an env (reads ``dt``, ``torque_scale`` and the nominal inertia). ``params`` is a parameters
        object, a dict of fields, or a name of :attr:`PRESETS` (default :attr:`DEFAULT_PRESET`); ``overrides``
        replace single fields, e.g. ``from_env(env, units="torque")``."""
        params = cls.DEFAULT_PRESET if params is None else params
        airframe = getattr(getattr(env.unwrapped, "scenario", None), "airframe", "paper")
        if isinstance(params, str) and airframe != "paper" and params in cls.TUNED_ENTRIES:
            params = cls.PARAMS.from_dict(load_tuned(cls.TUNED_ENTRIES[params], airframe=airframe))
        elif isinstance(params, str):
            if params not in cls.PRESETS:
                raise ValueError(f"unknown {cls.LABEL} preset {params!r}; available: {sorted(cls.PRESETS)}")
            params = cls.PRESETS[params]()
        elif isinstance(params, dict):
            params = cls.PARAMS.from_dict(params)
        return cls(params.replace(**overrides), **cls._env_args(env))

    @staticmethod
    def _env_args(env) -> dict[str, Any]:
        base = env.unwrapped
        return {
            "dt": float(base.dt),
            "torque_scale": np.asarray(base.torque_scale, dtype=float),
            "inertia": tuple(base.scenario.params.inertia),
        }

    # -- state --------------------------------------------------------------------------------------------
    def initial_state(self, n_envs: int = 1) -> np.ndarray:
        """Fresh memory for ``n_envs`` envs, (n_envs, state_dim) float64 (all zeros)."""
        return np.zeros((n_envs, self.state_dim))

    def reset(self, state: np.ndarray | None = None, mask=None) -> np.ndarray:
        """A copy of ``state`` with the rows in ``mask`` (all if None) fresh. Idempotent."""
        if state is None:
            return self.initial_state(1)
        state = np.array(state, dtype=float, copy=True)
        if mask is None:
            state[:] = 0.0
        else:
            state[np.asarray(mask, dtype=bool).reshape(-1)] = 0.0
        return state

    # -- SB3 protocol -------------------------------------------------------------------------------------
    def predict(self, observation, state=None, episode_start=None, deterministic: bool = False):
        """SB3 ``PolicyPredictor.predict``; see the module docstring. ``deterministic`` is ignored (the
        controllers are deterministic). One observation (a ``(19,)`` or ``(1, 19)`` ndarray) takes the float
        path (:meth:`_predict_one`); batches and stacked controllers the array path."""
        if self._g_axes is not None and type(observation) is np.ndarray and observation.shape in _ONE_ROW:
            start = _start_flag(episode_start)
            if start is not None:
                return self._predict_one(observation, state, start)
        return self._predict_rows(observation, state, episode_start)

    __call__ = predict

    def _predict_rows(self, observation, state, episode_start):
        obs = np.asarray(observation, dtype=np.float64)
        single = obs.ndim == 1
        obs = obs.reshape(-1, obs.shape[-1]) if obs.ndim else obs
        if obs.ndim != 2 or obs.shape[1] != OBS_DIM:
            raise ValueError(
                f"observation must have shape ({OBS_DIM},) or (n_envs, {OBS_DIM}), got {np.shape(observation)}"
            )
        n = obs.shape[0]
        if state is None or np.shape(state) != (n, self.state_dim):
            state = self.initial_state(n)
        else:
            state = np.array(state, dtype=np.float64, copy=True)
        fresh = obs[:, _T][:, 0] <= 0.0
        if episode_start is not None:
            fresh |= np.asarray(episode_start, dtype=bool).reshape(-1)
        state[fresh] = 0.0
        action, state = self._law_rows(obs, state)
        action = np.clip(action, -1.0, 1.0).astype(np.float32)
        return (action[0] if single else action), state

    def _predict_one(self, observation: np.ndarray, state, start: bool):
        """``predict`` for one env on Python floats: the same law and state semantics as the array path."""
        o = observation.tolist()
        if observation.ndim == 2:
            o = o[0]
        sd = self.state_dim
        mem = None
        if not start and not o[T_COL] <= 0.0 and state is not None:
            st = state if type(state) is np.ndarray else np.asarray(state)
            if st.shape == (1, sd):
                mem = (st if st.dtype == np.float64 else st.astype(np.float64)).tolist()[0]
        if mem is None:
            mem = [0.0] * sd
        action, new = self._law_one(o, mem)
        action = np.array([-1.0 if a < -1.0 else 1.0 if a > 1.0 else a for a in action], dtype=np.float32)
        return (action if observation.ndim == 1 else action.reshape(1, 3)), np.array([new])

    def _law_rows(self, obs: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unclipped normalized action (n, 3) and the new state (n, state_dim) of a batch (obs float64)."""
        raise NotImplementedError

    def _law_one(self, o: list[float], mem: list[float]) -> tuple[list[float], list[float]]:
        """The same for one env: observation and state row as lists of floats -> (3 actions, new state row)."""
        raise NotImplementedError

    # -- stacking, for the tuner -------------------------------------------------------------
    @classmethod
    def stack(cls, controllers, repeats: int = 1):
        """One controller whose row ``i·repeats + m`` uses ``controllers[i]``'s gains (m < repeats): the tuner
        rolls out many candidates in one batch through the same law. All must share options, dt and scales;
        ``params`` of the result is the first controller's (its gains are per row in ``_gains``)."""
        first = controllers[0]
        out = object.__new__(type(first))
        out.__dict__.update(first.__dict__)
        for c in controllers[1:]:
            if type(c) is not type(first) or c._options() != first._options():
                raise ValueError("stack() needs controllers of one class with identical options")
        out._gains = {k: np.repeat(np.stack([c._gains[k] for c in controllers]), repeats, axis=0) for k in first._gains}
        out._pack()
        return out

    def _options(self) -> tuple:
        return (self.dt, tuple(self.torque_scale), self.units, None if self.inertia is None else tuple(self.inertia))

    def __repr__(self) -> str:
        return f"{type(self).__name__}(params={self.params!r}, dt={self.dt}, units={self.units!r})"
