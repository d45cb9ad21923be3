"""Physical parameters of the quadrotor (the paper's Table 1 plus what it leaves out).

Rotor speeds are in rpm throughout, because the paper's coefficients are per rpm²:
thrust of one rotor ``f = c_T · n²`` [N], drag torque ``d = c_M · n²`` [N·m].

Body frame is FRD (x forward, y right, z down; PX4's convention). Rotor thrust acts along −z_body.
Positive roll (φ) lowers the right side, positive pitch (θ) raises the nose, positive yaw (ψ) turns
the nose right. Euler angles are ZYX (yaw, then pitch, then roll).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

FRAMES = ("+", "x")


def replace_validated(obj: Any, overrides: dict[str, Any] | None, what: str) -> Any:
    """``dataclasses.replace`` that rejects unknown keys with a ``ValueError`` naming them."""
    if not overrides:
        return obj
    names = {f.name for f in dataclasses.fields(obj)}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise ValueError(f"unknown {what} field(s) {unknown}; valid fields: {sorted(names)}")
    return dataclasses.replace(obj, **overrides)


def _positive(name: str, value: float) -> None:
    if not np.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")


@dataclass(frozen=True)
class QuadParams:
    """Nominal quadrotor parameters.

    Table 1 of the paper gives mass, gravity, arm, c_T, c_M and inertia. The rest are our choices for a
    1.2 kg, 0.55 m (motor-to-motor) quadrotor with 10-inch propellers (F450/F550 class):

    - ``frame="+"``: the paper's model writes roll/pitch moments as ``l·c_T·(n_i² − n_j²)`` with the arm
      length itself as moment arm, which is the "+" layout; "x" is available.
    - ``motor_tau=0.03`` s: measured first-order time constants of 10-inch propeller/motor sets are
      20–50 ms (e.g. T-Motor/DJI E-series bench data); we take the fast end of the middle.
    - ``rpm_max=8000``: hover is at 4695 rpm with Table 1's c_T, so the thrust-to-weight ratio is 2.9,
      typical of research quadrotors of this size.
    - ``rpm_min=1000``: ESC idle; motors are never stopped in flight.
    """

    mass: float = 1.2
    """Mass m [kg]."""
    gravity: float = 9.81
    """Gravitational acceleration g [m/s²]."""
    arm: float = 0.275
    """Distance from the centre of mass to each rotor axis l [m]."""
    thrust_coef: float = 1.335e-7
    """Rotor thrust coefficient c_T [N/rpm²]."""
    drag_coef: float = 1.5e-8
    """Rotor drag-torque coefficient c_M [N·m/rpm²]."""
    inertia: tuple[float, float, float] = (6.230e-3, 6.230e-3, 1.120e-3)
    """Principal moments of inertia (Jx, Jy, Jz) [kg·m²]."""
    motor_tau: float = 0.03
    """First-order rotor-speed time constant [s]."""
    rpm_min: float = 1000.0
    """Lowest commanded rotor speed [rpm]."""
    rpm_max: float = 8000.0
    """Highest commanded rotor speed [rpm]."""
    frame: str = "+"
    """Rotor layout, "+" (rotor 1 front, 2 right, 3 back, 4 left) or "x" (1 front-right, then clockwise)."""

    def __post_init__(self) -> None:
        from .validation import check_fields

        check_fields(self, "params")
        for name in ("mass", "gravity", "arm", "thrust_coef", "drag_coef", "motor_tau", "rpm_max"):
            _positive(name, getattr(self, name))
        inertia = tuple(float(v) for v in np.ravel(self.inertia))
        if len(inertia) != 3:
            raise ValueError(f"inertia must have 3 entries (Jx, Jy, Jz), got {len(inertia)}")
        for axis, value in zip("xyz", inertia):
            _positive(f"inertia (J{axis})", value)
        object.__setattr__(self, "inertia", inertia)
        if not np.isfinite(self.rpm_min) or self.rpm_min < 0:
            raise ValueError(f"rpm_min must be >= 0, got {self.rpm_min!r}")
        if self.rpm_min >= self.rpm_max:
            raise ValueError(f"rpm_min ({self.rpm_min}) must be < rpm_max ({self.rpm_max})")
        if self.frame not in FRAMES:
            raise ValueError(f"frame must be one of {FRAMES}, got {self.frame!r}")
        if not self.rpm_min < self.hover_rpm < self.rpm_max:
            raise ValueError(
                f"hover needs {self.hover_rpm:.0f} rpm, outside [rpm_min, rpm_max] = "
                f"[{self.rpm_min}, {self.rpm_max}] (check mass, thrust_coef, rpm limits)"
            )

    # ---- derived quantities -------------------------------------------------------------------------
    @property
    def hover_thrust(self) -> float:
        """Total thrust that balances weight, m·g [N]."""
        return self.mass * self.gravity

    @property
    def hover_rpm(self) -> float:
        """Rotor speed at which four rotors carry the weight [rpm]."""
        return float(np.sqrt(self.hover_thrust / (4.0 * self.thrust_coef)))

    @cached_property
    def rotor_geometry(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rotor positions x_i, y_i [m] in the body frame and yaw-torque signs s_i (reaction torque
        ``s_i·c_M·n_i²`` about +z_body). Opposite rotors spin the same way."""
        if self.frame == "+":
            angles = np.deg2rad([0.0, 90.0, 180.0, 270.0])
        else:
            angles = np.deg2rad([45.0, 135.0, 225.0, 315.0])
        x = self.arm * np.cos(angles)
        y = self.arm * np.sin(angles)
        spin = np.array([1.0, -1.0, 1.0, -1.0])
        return x, y, spin

    @cached_property
    def allocation(self) -> np.ndarray:
        """Matrix B (4×4) with ``[T, τx, τy, τz] = B · n²`` [N, N·m] for n in rpm."""
        x, y, spin = self.rotor_geometry
        ct, cm = self.thrust_coef, self.drag_coef
        return np.array([ct * np.ones(4), -y * ct, x * ct, spin * cm])

    @cached_property
    def allocation_inverse(self) -> np.ndarray:
        """B⁻¹: rotor speeds squared [rpm²] from [T, τx, τy, τz]."""
        return np.linalg.inv(self.allocation)

    @cached_property
    def torque_limits(self) -> np.ndarray:
        """Largest |τx|, |τy|, |τz| [N·m] each axis can get alone at hover thrust inside the rpm limits.

        This is the scale of the normalized action: action 1.0 on an axis commands this torque.
        """
        n2_hover = self.hover_rpm**2
        up, down = self.rpm_max**2 - n2_hover, n2_hover - self.rpm_min**2
        limits = []
        for axis in (1, 2, 3):
            col = self.allocation_inverse[:, axis]
            with np.errstate(divide="ignore"):
                bound = np.where(col > 0, up / np.abs(col), down / np.abs(col))
            limits.append(np.min(bound[np.abs(col) > 0]))
        return np.array(limits)

    def to_dict(self) -> dict[str, Any]:
        """Plain-dict form for results files."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
