"""Airframes: the physical vehicle of a scenario, as a named preset or a YAML/JSON file.

An airframe gives every field of :class:`~quad_attitude_env.params.QuadParams` that describes the vehicle (mass,
inertia, arm, frame, rotor coefficients, rotor time constant, rotor-speed range), in SI units, with a source for
each value. The presets are the files beside this module (``paper.yaml``, ``crazyflie21.yaml``, ``fpv5.yaml``,
``x500.yaml``); ``paper`` is the default and is Table 1 of the seed paper exactly.

A file may be partial: ``base`` names the preset (or file) it starts from (default ``paper``) and every other
field overrides it. Rotor coefficients and speeds are given per rpm or per rad/s, the field name says which:

- ``thrust_coef`` [N/rpm²] or ``thrust_coef_rad_s`` [N/(rad/s)²];
- ``drag_coef`` [N·m/rpm²] or ``drag_coef_rad_s`` [N·m/(rad/s)²];
- ``rpm_min``/``rpm_max`` [rpm] or ``rad_s_min``/``rad_s_max`` [rad/s].

Every field given is validated before anything else is done with the file (``ValueError`` naming the field and
the file); then the :func:`consistency` check warns on implausible values (yaw inertia against Jx + Jy,
thrust-to-weight, c_M/c_T) without refusing them.

>>> load_airframe("crazyflie21").params.mass
0.03
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import warnings
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from ..params import FRAMES, QuadParams

PRESET_DIR = Path(__file__).parent
"""Where the preset files live (one ``<name>.yaml`` per preset)."""
DEFAULT = "paper"
"""The default airframe: the seed paper's Table 1 (every seed result and fingerprint is this vehicle's)."""
PRESETS: tuple[str, ...] = tuple(sorted(p.stem for p in PRESET_DIR.glob("*.yaml")))
"""The preset names."""

RAD_S_PER_RPM = 2.0 * math.pi / 60.0
"""Rotor speed conversion: 1 rpm = 2π/60 rad/s."""

JZ_RANGE = (0.7, 1.5)
"""Plausible Jz / (Jx + Jy): a flat '+' or 'x' frame has Jz ≈ Jx + Jy (perpendicular-axis theorem)."""
THRUST_TO_WEIGHT_RANGE = (1.5, 8.0)
"""Plausible thrust-to-weight ratio at full rotor speed."""
CM_CT_RANGE = (0.005, 0.05)
"""Plausible c_M / c_T [m] (common propellers: 0.01-0.03 m)."""

_NUMBER_FIELDS = {
    # field: (unit, lower bound kind)  "pos": > 0, "nonneg": >= 0
    "mass": ("kg", "pos"),
    "gravity": ("m/s²", "pos"),
    "arm": ("m", "pos"),
    "thrust_coef": ("N/rpm²", "pos"),
    "thrust_coef_rad_s": ("N/(rad/s)²", "pos"),
    "drag_coef": ("N·m/rpm²", "pos"),
    "drag_coef_rad_s": ("N·m/(rad/s)²", "pos"),
    "motor_tau": ("s", "pos"),
    "rpm_min": ("rpm", "nonneg"),
    "rpm_max": ("rpm", "pos"),
    "rad_s_min": ("rad/s", "nonneg"),
    "rad_s_max": ("rad/s", "pos"),
}
_TEXT_FIELDS = ("name", "base", "description", "frame")
FIELDS = (*_TEXT_FIELDS, "inertia", "sources", *_NUMBER_FIELDS)
"""Every field an airframe file may give."""
_ALTERNATIVES = (("thrust_coef", "thrust_coef_rad_s"), ("drag_coef", "drag_coef_rad_s"), ("rpm_min", "rad_s_min"),
                 ("rpm_max", "rad_s_max"))  # fmt: skip


@dataclass(frozen=True)
class Airframe:
    """A vehicle: its name, its :class:`QuadParams` and where each value comes from."""

    name: str
    params: QuadParams
    description: str = ""
    sources: dict[str, str] = field(default_factory=dict)
    path: str | None = None
    """The file it was read from."""

    @property
    def is_default(self) -> bool:
        """True for the ``paper`` preset (scale factors exactly 1, fingerprints unchanged)."""
        return self.name == DEFAULT

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "description": self.description, "path": self.path,
                "params": self.params.to_dict(), "sources": dict(self.sources)}  # fmt: skip


def _fail(where: str, name: str, message: str) -> ValueError:
    return ValueError(f"airframe {where}: {name} {message}")


def _read(path: Path) -> dict[str, Any]:
    text = path.read_text(encoding="utf-8")
    if path.suffix.lower() == ".json":
        raw = json.loads(text)
    else:
        import yaml

        raw = yaml.safe_load(text)
    if not isinstance(raw, dict):
        raise ValueError(f"airframe {path}: must be a mapping of fields, got {type(raw).__name__}")
    return raw


def _check_number(where: str, name: str, value: Any) -> float:
    unit, kind = _NUMBER_FIELDS[name]
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise _fail(where, name, f"must be a finite number [{unit}], got {value!r}")
    if kind == "pos" and value <= 0:
        raise _fail(where, name, f"must be > 0 [{unit}], got {value!r}")
    if kind == "nonneg" and value < 0:
        raise _fail(where, name, f"must be >= 0 [{unit}], got {value!r}")
    return float(value)


def _check_inertia(where: str, value: Any) -> tuple[float, float, float]:
    """Principal moments (Jx, Jy, Jz) from 3 numbers or a 3×3 matrix; refuses what is not positive definite and
    products of inertia (the model has principal axes only). The triangle inequality of a rigid body is not
    enforced: identified values break it within their error (RotorPy's Crazyflie: Jz = 1.01 (Jx + Jy))."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        what = f"must be 3 numbers (Jx, Jy, Jz) [kg·m²] or a 3x3 matrix, got {value!r}"
        raise _fail(where, "inertia", what) from None
    if arr.shape == (3, 3):
        if not np.all(np.isfinite(arr)) or not np.allclose(arr, arr.T, rtol=1e-9, atol=0.0):
            raise _fail(where, "inertia", f"matrix must be finite and symmetric, got {value!r}")
        if np.min(np.linalg.eigvalsh(arr)) <= 0:
            raise _fail(where, "inertia", f"must be positive definite, got eigenvalues {np.linalg.eigvalsh(arr)}")
        off = arr - np.diag(np.diag(arr))
        if np.max(np.abs(off)) > 1e-6 * np.max(np.diag(arr)):
            raise _fail(where, "inertia", "has products of inertia; give the principal moments (Jx, Jy, Jz) "
                        "(the model's body axes are principal)")  # fmt: skip
        arr = np.diag(arr)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise _fail(where, "inertia", f"must be 3 finite numbers (Jx, Jy, Jz) [kg·m²], got {value!r}")
    if np.min(arr) <= 0:
        raise _fail(where, "inertia", f"must be positive definite (every principal moment > 0), got {value!r}")
    return tuple(float(v) for v in arr)


def validate_fields(raw: dict[str, Any], where: str) -> dict[str, Any]:
    """The fields of one file, each checked on its own (``ValueError`` naming the field), converted to
    :class:`QuadParams` names and units (per rpm). ``where`` names the file in messages."""
    unknown = sorted(set(raw) - set(FIELDS))
    if unknown:
        raise ValueError(f"airframe {where}: unknown field(s) {unknown}; valid fields: {sorted(FIELDS)}")
    for a, b in _ALTERNATIVES:
        if a in raw and b in raw:
            raise _fail(where, a, f"and {b} are the same quantity in two units; give one of them")
    out: dict[str, Any] = {}
    for name in _TEXT_FIELDS:
        if name in raw and not isinstance(raw[name], str):
            raise _fail(where, name, f"must be a string, got {raw[name]!r}")
    if "frame" in raw and raw["frame"] not in FRAMES:
        raise _fail(where, "frame", f"must be one of {FRAMES}, got {raw['frame']!r}")
    if "sources" in raw and not (isinstance(raw["sources"], dict)
                                 and all(isinstance(v, str) for v in raw["sources"].values())):  # fmt: skip
        raise _fail(where, "sources", "must map field names to citations (strings)")
    numbers = {name: _check_number(where, name, raw[name]) for name in _NUMBER_FIELDS if name in raw}
    if "inertia" in raw:
        out["inertia"] = _check_inertia(where, raw["inertia"])
    if "frame" in raw:
        out["frame"] = raw["frame"]
    for name, value in numbers.items():
        if name.endswith("coef_rad_s"):
            out[name[: -len("_rad_s")]] = value * RAD_S_PER_RPM**2  # N/(rad/s)² → N/rpm²
        elif name.startswith("rad_s_"):
            out["rpm_" + name[len("rad_s_"):]] = value / RAD_S_PER_RPM
        else:
            out[name] = value
    return out


def _is_file(value: str) -> bool:
    return value.lower().endswith((".yaml", ".yml", ".json")) or os.sep in value or os.path.isfile(value)


def unknown_message(value: str) -> str:
    """The one-line error of an unknown airframe name."""
    return (f"unknown airframe {value!r}; presets: {', '.join(PRESETS)} "
            "(or a path to a .yaml/.json airframe file)")  # fmt: skip


@lru_cache(maxsize=64)
def _load_cached(value: str, mtime: float | None) -> Airframe:
    return _load(value, ())


def _load(value: str, chain: tuple[str, ...]) -> Airframe:
    if value in PRESETS:
        path, where = PRESET_DIR / f"{value}.yaml", value
    elif _is_file(value):
        path, where = Path(value), value
        if not path.is_file():
            raise ValueError(f"airframe file {value!r} not found; presets: {', '.join(PRESETS)}")
    else:
        raise ValueError(unknown_message(value))
    if str(path.resolve()) in chain:
        raise ValueError(f"airframe {where}: base chain loops ({' -> '.join(chain)})")
    try:
        raw = _read(path)
    except (OSError, ValueError) as exc:
        if isinstance(exc, ValueError) and str(exc).startswith("airframe "):
            raise
        raise ValueError(f"airframe {where}: cannot read it ({type(exc).__name__}: {exc})") from None
    given = validate_fields(raw, where)  # every field first, before the base is read or anything is built
    name = raw.get("name", path.stem if value not in PRESETS else value)
    if value not in PRESETS and name in PRESETS:
        raise _fail(where, "name", f"{name!r} is a preset's name; give the file a name of its own")
    base_name = raw.get("base")
    if value in PRESETS and base_name is None:
        base_params = QuadParams()  # a preset without a base gives its fields over the QuadParams defaults
        base_sources: dict[str, str] = {}
        if value != DEFAULT:
            missing = [f for f in ("mass", "inertia", "arm", "frame", "thrust_coef", "drag_coef", "motor_tau",
                                   "rpm_min", "rpm_max") if f not in given]  # fmt: skip
            if missing:
                raise ValueError(f"airframe preset {value}: missing field(s) {missing}")
    else:
        base_value = DEFAULT if base_name is None else base_name
        if base_value not in PRESETS and not os.path.isabs(base_value):
            base_value = str(path.parent / base_value)
        base = _load(base_value, (*chain, str(path.resolve())))
        base_params, base_sources = base.params, dict(base.sources)
    try:
        params = dataclasses.replace(base_params, **given)
    except ValueError as exc:
        raise ValueError(f"airframe {where}: {exc}") from None
    sources = {**base_sources, **raw.get("sources", {})}
    return Airframe(name=name, params=params, description=raw.get("description", ""), sources=sources,
                    path=str(path))  # fmt: skip


def load_airframe(value: str | os.PathLike | Airframe | None = None) -> Airframe:
    """The airframe of a preset name or a YAML/JSON file path (``None``: ``paper``). ``ValueError`` (one line)
    for an unknown name, a missing file or a field out of range, naming the field."""
    if isinstance(value, Airframe):
        return value
    value = DEFAULT if value is None else os.fspath(value)
    if not isinstance(value, str) or not value:
        raise ValueError(f"airframe must be a preset name or a file path, got {value!r}")
    mtime = None if value in PRESETS else (os.path.getmtime(value) if os.path.isfile(value) else None)
    return _load_cached(value, mtime)


# ---- derived quantities and the consistency check -------------------------------------------------------------
def thrust_to_weight(p: QuadParams) -> float:
    """Total thrust at ``rpm_max`` over the weight."""
    return 4.0 * p.thrust_coef * p.rpm_max**2 / p.hover_thrust


def hover_power(p: QuadParams) -> float:
    """Shaft power at hover [W]: four rotors, each drag torque ``c_M·n_h²`` times its speed."""
    return 4.0 * p.drag_coef * p.hover_rpm**2 * p.hover_rpm * RAD_S_PER_RPM


def authority(p: QuadParams) -> np.ndarray:
    """Angular-acceleration authority per axis [rad/s²]: :attr:`QuadParams.torque_limits` over the inertia."""
    return np.asarray(p.torque_limits) / np.asarray(p.inertia)


def quantities(p: QuadParams) -> dict[str, float]:
    """The numbers of the consistency check and the consistency table."""
    jx, jy, jz = p.inertia
    acc = authority(p)
    return {
        "mass_kg": p.mass,
        "jz_ratio": jz / (jx + jy),
        "thrust_to_weight": thrust_to_weight(p),
        "cm_ct_m": p.drag_coef / p.thrust_coef,
        "hover_rpm": p.hover_rpm,
        "hover_fraction": p.hover_rpm / p.rpm_max,
        "hover_power_w": hover_power(p),
        "hover_power_w_per_kg": hover_power(p) / p.mass,
        "roll_authority": float(acc[0]),
        "pitch_authority": float(acc[1]),
        "yaw_authority": float(acc[2]),
    }


def consistency(airframe: str | Airframe | None = None) -> list[str]:
    """The implausible values of an airframe, one sentence each (empty when all are plausible): Jz outside
    :data:`JZ_RANGE` × (Jx + Jy), thrust-to-weight outside :data:`THRUST_TO_WEIGHT_RANGE`, c_M/c_T outside
    :data:`CM_CT_RANGE`. Nonsense (mass ≤ 0, inertia not positive definite, rpm_min ≥ rpm_max) never gets
    here: loading refuses it."""
    af = load_airframe(airframe)
    q = quantities(af.params)
    found = []
    lo, hi = JZ_RANGE
    if not lo <= q["jz_ratio"] <= hi:
        found.append(f"Jz/(Jx+Jy) = {q['jz_ratio']:.3g} outside {lo}-{hi} (a flat frame has Jz ≈ Jx + Jy, the "
                     "perpendicular-axis theorem)")  # fmt: skip
    lo, hi = THRUST_TO_WEIGHT_RANGE
    if not lo <= q["thrust_to_weight"] <= hi:
        found.append(f"thrust-to-weight = {q['thrust_to_weight']:.3g} outside {lo}-{hi}")
    lo, hi = CM_CT_RANGE
    if not lo <= q["cm_ct_m"] <= hi:
        found.append(f"c_M/c_T = {q['cm_ct_m']:.3g} m outside {lo}-{hi} m (common propellers: 0.01-0.03 m)")
    if found and q["yaw_authority"] > q["roll_authority"]:
        found.append(f"so yaw has {q['yaw_authority']:.0f} rad/s² of authority against {q['roll_authority']:.0f} "
                     "for roll, where real quadrotors have yaw as the weak axis")  # fmt: skip
    if found:
        found.append(f"hover shaft power {q['hover_power_w']:.0f} W ({q['hover_power_w_per_kg']:.0f} W/kg)")
    return found


_WARNED: set[str] = set()


class AirframeWarning(UserWarning):
    """An airframe has implausible (not impossible) values."""


def warn_implausible(af: Airframe) -> None:
    """Warn (once per airframe and process) when :func:`consistency` finds implausible values."""
    key = f"{af.name}:{af.path}"
    if key in _WARNED:
        return
    _WARNED.add(key)
    found = consistency(af)
    if found:
        warnings.warn(f"airframe {af.name!r} is implausible: " + "; ".join(found), AirframeWarning, stacklevel=3)


def disturbance_scale(params: QuadParams) -> np.ndarray:
    """Per-axis factor of a scenario's disturbance torques on this vehicle: its torque authority
    (:attr:`QuadParams.torque_limits`) over the ``paper`` vehicle's, so a disturbance takes the same share of
    what the vehicle can counter on every airframe. Exactly 1 for ``paper``."""
    return np.asarray(params.torque_limits) / np.asarray(QuadParams().torque_limits)


def consistency_table(names: tuple[str, ...] = PRESETS) -> str:
    """The consistency table (Markdown) of the airframes ``names``."""
    rows = [
        "| airframe | mass [kg] | Jz/(Jx+Jy) | thrust/weight | c_M/c_T [m] | hover [rpm] (of max) | hover power [W] "
        "(W/kg) | authority roll / pitch / yaw [rad/s²] | findings |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for n in names:
        af = load_airframe(n)
        q = quantities(af.params)
        found = consistency(af)
        rows.append(
            f"| `{af.name}` | {q['mass_kg']:.3g} | {q['jz_ratio']:.2f} | {q['thrust_to_weight']:.2f} | "
            f"{q['cm_ct_m']:.4f} | {q['hover_rpm']:.0f} ({100 * q['hover_fraction']:.0f} %) | "
            f"{q['hover_power_w']:.3g} ({q['hover_power_w_per_kg']:.0f}) | {q['roll_authority']:.0f} / "
            f"{q['pitch_authority']:.0f} / {q['yaw_authority']:.0f} | "
            f"{'; '.join(found[:-1]) if found else 'plausible'} |"
        )
    return "\n".join(rows) + "\n"


__all__ = ["DEFAULT", "PRESETS", "Airframe", "AirframeWarning", "consistency", "consistency_table",
           "disturbance_scale", "load_airframe", "quantities", "validate_fields"]  # fmt: skip
