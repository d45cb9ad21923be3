"""What the tuner searches for one classical law: log-gains around a start set (:class:`SearchSpace`).

A law declares its space in its own module (``Law.space``, :mod:`controllers.laws`); the tuner
(:mod:`controllers.tuning`) reads it from the registry. Roll and pitch share one value (:data:`RP`), yaw has its
own (:data:`YAW`); :data:`SCALES` are pseudo-fields that scale both ends of a PPN-PI envelope.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

AXES = ("roll", "pitch", "yaw")
RP, YAW = (0, 1), (2,)
"""Axis groups of a per-axis gain: roll and pitch together (the airframe is symmetric), yaw alone."""
SCALES = {"rho1_scale": ("rho1_0", "rho1_inf"), "rho2_scale": ("rho2_0", "rho2_inf")}
"""Pseudo-fields: a factor on both ρ0 and ρ∞ of a PPN-PI loop."""
SPAN = 30.0
"""Each log-gain ranges over [start/SPAN, start·SPAN]."""


@dataclass(frozen=True)
class SearchSpace:
    """What is tuned for one controller: log-gains ``dims`` (field, axes; axes None for a scalar field) around
    ``start``, with ``fixed`` fields set on every candidate."""

    controller: type
    start: Any
    dims: tuple[tuple[str, tuple[int, ...] | None], ...]
    fixed: dict[str, Any] = dataclasses.field(default_factory=dict)

    @staticmethod
    def param_name(field: str, axes: tuple[int, ...] | None) -> str:
        return field if axes is None else f"{field}_{'rp' if axes == RP else 'yaw'}"

    def start_value(self, field: str, axes: tuple[int, ...] | None) -> float:
        if field in SCALES:
            return 1.0
        value = getattr(self.start, field)
        return float(value if axes is None else value[axes[0]])

    def distributions(self) -> dict[str, Any]:
        """Optuna distributions: log-uniform over a factor :data:`SPAN` either side of the start."""
        import optuna

        return {
            self.param_name(f, ax): optuna.distributions.FloatDistribution(
                self.start_value(f, ax) / SPAN, self.start_value(f, ax) * SPAN, log=True
            )
            for f, ax in self.dims
        }

    def start_values(self) -> dict[str, float]:
        return {self.param_name(f, ax): self.start_value(f, ax) for f, ax in self.dims}

    def params_of(self, values: dict[str, float]):
        """The controller's params for Optuna's ``values`` (a dict of :meth:`param_name` → value)."""
        changes: dict[str, Any] = {}
        for f, ax in self.dims:
            value = float(values[self.param_name(f, ax)])
            if ax is None:
                changes[f] = value
                continue
            for name in SCALES.get(f, (f,)):
                vec = changes.setdefault(name, list(getattr(self.start, name)))
                for a in ax:
                    vec[a] = value * vec[a] if f in SCALES else value
        return self.start.replace(**changes, **self.fixed)

    def describe(self) -> list[dict[str, Any]]:
        return [
            {"param": self.param_name(f, ax), "field": f, "axes": "all" if ax is None else [AXES[a] for a in ax]}
            for f, ax in self.dims
        ]
