"""Perturbations of a scenario: the robustness axes, their combinations, and the published stress-cell list.

An :class:`Axis` moves one exogenous factor of a base scenario over a few *levels* (extra actuation and sensing
latency, inertia and thrust-coefficient mismatch between the true plant and the nominal model every policy and
the mixer were built with, loss of one rotor, gust strength, sensor noise, reference bandwidth and kind). A
:class:`Perturbation` sets several axes at once, each at a level of its own; the robustness suite's cells
move one axis, the stress cells (:func:`stress_cells`) move every axis together, and the tuner's criterion
(``controllers.tuning``) reads both. They live in the env core so that every layer above sees one definition.

The stress list is drawn by a Latin hypercube (``scipy.stats.qmc.LatinHypercube``) over the range of every
continuous axis (from its smallest to its largest level), with the reference kind as a categorical stratum of
equal counts (cell i gets kind ``i mod 3``; when ``K`` is not a multiple of 3 the first kinds get one cell
more). The published list is ``stress_cells()``: :data:`STRESS_SEED`, :data:`STRESS_K`, version
:data:`STRESS_VERSION`; it was fixed before any controller was tuned against it and changes only with a new
version.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .scenarios import Scenario

Level = float | str


@dataclass(frozen=True)
class Axis:
    """One robustness axis: ``apply(base, level)`` is the base scenario moved to ``level`` along this axis."""

    name: str
    label: str
    """Axis title with unit, for tables and figures."""
    levels: tuple[Level, ...]
    nominal: Level
    """The level at which the scenario is the base scenario itself."""
    apply: Callable[[Scenario, Level], Scenario]
    description: str
    moves_plant: bool = True
    """Whether the axis changes the loop the controller closes (latency, plant mismatch, rotor loss) rather
    than what it is asked to track or rejects (reference, gusts, sensor noise)."""

    def scenario(self, base: Scenario, level: Level) -> Scenario:
        """The cell's scenario, named ``<base>/<axis>=<level>`` (the base itself at the nominal level)."""
        if level == self.nominal:
            return base
        return dataclasses.replace(self.apply(base, level), name=f"{base.name}/{self.name}={level}")

    @property
    def continuous(self) -> bool:
        """Numeric levels (a range to draw from) rather than categories."""
        return all(isinstance(v, int | float) for v in self.levels)

    @property
    def range(self) -> tuple[float, float]:
        """(smallest, largest) level of a continuous axis."""
        return float(min(self.levels)), float(max(self.levels))  # type: ignore[type-var]


def _disturbances(base: Scenario, **models: Any) -> Scenario:
    return dataclasses.replace(base, disturbances=dataclasses.replace(base.disturbances, **models))


def _extra_latency(which: str) -> Callable[[Scenario, Level], Scenario]:
    def apply(base: Scenario, extra_ms: Level) -> Scenario:
        lat = base.disturbances.latency
        actuation, sensing = lat.ranges()
        shift = float(extra_ms) / 1000.0
        ranges = {"actuation_s": actuation, "sensing_s": sensing}
        lo, hi = ranges[which]
        ranges[which] = (lo + shift, hi + shift)
        return _disturbances(base, latency=dataclasses.replace(lat, enabled=True, **ranges))

    return apply


def _mismatch(field: str) -> Callable[[Scenario, Level], Scenario]:
    def apply(base: Scenario, scale: Level) -> Scenario:
        pr = base.disturbances.parameter_randomization
        return _disturbances(base, parameter_randomization=dataclasses.replace(pr, **{field: float(scale)}))

    return apply


def _rotor_loss(base: Scenario, effectiveness: Level) -> Scenario:
    e = float(effectiveness)
    rf = dataclasses.replace(base.disturbances.rotor_failure, enabled=True, probability=1.0, effectiveness=(e, e))
    return _disturbances(base, rotor_failure=rf)


def _gust(base: Scenario, factor: Level) -> Scenario:
    g = base.disturbances.gust
    f = float(factor)
    return _disturbances(base, gust=dataclasses.replace(g, enabled=f > 0, std=tuple(f * s for s in g.std)))


def _sensor_noise(base: Scenario, factor: Level) -> Scenario:
    s = base.disturbances.sensor_noise
    f = float(factor)
    scaled = {k: f * getattr(s, k) for k in ("angle_std", "rate_std", "angle_bias", "rate_bias")}
    return _disturbances(base, sensor_noise=dataclasses.replace(s, enabled=f > 0, **scaled))


def _bandwidth(base: Scenario, scale: Level) -> Scenario:
    return dataclasses.replace(base, reference=base.reference.with_bandwidth(float(scale)))


SUITE_CHIRP = {"amplitude_deg": (5.0, 5.0, 10.0), "chirp_hz": (0.1, 3.0)}
"""The chirp of the reference-kind axis: 5°/5°/10° (roll/pitch/yaw), swept logarithmically over 0.1–3 Hz in the
episode (the default amplitudes of 15°/15°/30° at several Hz would ask for rates no airframe of this size flies)."""


def _reference_kind(base: Scenario, kind: Level) -> Scenario:
    extra = SUITE_CHIRP if kind == "chirp" else {}
    return dataclasses.replace(base, reference=dataclasses.replace(base.reference, kind=str(kind), **extra))


ROBUSTNESS_AXES: tuple[Axis, ...] = (
    Axis("actuation_latency", "extra actuation latency [ms]", (0, 5, 10, 15, 20), 0, _extra_latency("actuation_s"),
         "added to both ends of the preset's actuation-latency range"),
    Axis("sensing_latency", "extra sensing latency [ms]", (0, 5, 10, 15, 20), 0, _extra_latency("sensing_s"),
         "added to both ends of the preset's sensing-latency range"),
    Axis("inertia_mismatch", "true inertia / nominal", (0.7, 0.85, 1.0, 1.15, 1.3), 1.0, _mismatch("inertia_scale"),
         "true Jx, Jy, Jz scaled (around which the preset's randomization still spreads); policies keep the nominal"),
    Axis("thrust_mismatch", "true c_T / nominal", (0.8, 0.9, 1.0, 1.1, 1.2), 1.0, _mismatch("thrust_coef_scale"),
         "true thrust coefficient of every rotor scaled; the mixer and the policies keep the nominal"),
    Axis("rotor_loss", "effectiveness of one rotor", (1.0, 0.9, 0.8, 0.7, 0.6), 1.0, _rotor_loss,
         "one random rotor keeps this fraction of its thrust and drag"),
    Axis("gust", "gust strength / preset", (0, 1, 2, 4, 8), 1, _gust, "gust torque standard deviation scaled",
         moves_plant=False),
    Axis("sensor_noise", "sensor noise / preset", (0, 1, 2, 4), 1, _sensor_noise,
         "angle and gyro noise and bias scaled together", moves_plant=False),
    Axis("reference_bandwidth", "reference bandwidth / preset", (0.5, 1.0, 1.5, 2.0, 3.0), 1.0, _bandwidth,
         "upper frequency of the reference sines scaled", moves_plant=False),
    Axis("reference_kind", "reference kind", ("random", "steps", "chirp"), "random", _reference_kind,
         "sums of sines (the preset), steps and doublets, a log chirp (SUITE_CHIRP)", moves_plant=False),
)  # fmt: skip
"""The standard axes, each with one level equal to the base scenario (``default``)."""

AXES_BY_NAME: dict[str, Axis] = {a.name: a for a in ROBUSTNESS_AXES}


@dataclass(frozen=True)
class Perturbation:
    """A named set of ``(axis name, level)`` moves applied together to a base scenario (axes at their nominal
    level are left out)."""

    name: str
    levels: tuple[tuple[str, Level], ...]

    def __post_init__(self) -> None:
        for axis, level in self.levels:
            if axis not in AXES_BY_NAME:
                raise ValueError(f"perturbation {self.name!r}: unknown axis {axis!r}; axes: {sorted(AXES_BY_NAME)}")
            a = AXES_BY_NAME[axis]
            if a.continuous and not isinstance(level, int | float):
                raise ValueError(f"perturbation {self.name!r}: level of {axis} must be a number, got {level!r}")
            if not a.continuous and level not in a.levels:
                raise ValueError(f"perturbation {self.name!r}: {axis} must be one of {a.levels}, got {level!r}")

    @property
    def moves_plant(self) -> bool:
        """Whether any of its axes changes the loop (:attr:`Axis.moves_plant`) away from its nominal level."""
        return any(AXES_BY_NAME[a].moves_plant and lv != AXES_BY_NAME[a].nominal for a, lv in self.levels)

    def scenario(self, base: Scenario) -> Scenario:
        """``base`` with every move applied in :data:`ROBUSTNESS_AXES` order, named ``<base>/<name>`` (the base
        itself when nothing moves)."""
        moves = dict(self.levels)
        out = base
        for axis in ROBUSTNESS_AXES:
            if axis.name in moves and moves[axis.name] != axis.nominal:
                out = axis.apply(out, moves[axis.name])
        return out if out is base else dataclasses.replace(out, name=f"{base.name}/{self.name}")

    def to_dict(self) -> dict[str, Level]:
        return dict(self.levels)


STRESS_VERSION = 1
"""Version of the published stress list (bumped whenever the draw below would change)."""
STRESS_SEED = 19
"""Seed of the Latin hypercube of the published stress list."""
STRESS_K = 64
"""Cells of the published stress list."""


def stress_cells(
    k: int = STRESS_K, seed: int = STRESS_SEED, spread: float = 1.0, prefix: str = "stress"
) -> tuple[Perturbation, ...]:
    """``k`` combinations of every axis of :data:`ROBUSTNESS_AXES`: continuous levels from a Latin hypercube
    (``scipy.stats.qmc.LatinHypercube(d, rng=seed)``, one stratum per cell on every axis) over each axis's range
    shrunk toward its nominal level by ``spread`` (1: the full range of the robustness suite), rounded to 4
    significant digits; the reference kind cycles through its levels (equal counts). Names
    ``<prefix>-00`` … The default arguments give the published list (version :data:`STRESS_VERSION`)."""
    if int(k) != k or k < 1:
        raise ValueError(f"k must be an integer >= 1, got {k!r}")
    if not 0 < spread <= 1:
        raise ValueError(f"spread must be in (0, 1], got {spread!r}")
    from scipy.stats import qmc

    continuous = [a for a in ROBUSTNESS_AXES if a.continuous]
    categorical = [a for a in ROBUSTNESS_AXES if not a.continuous]
    unit = qmc.LatinHypercube(d=len(continuous), rng=np.random.default_rng(seed)).random(int(k))
    width = max(2, len(str(int(k) - 1)))
    out = []
    for i, row in enumerate(unit):
        levels: list[tuple[str, Level]] = []
        for axis, u in zip(continuous, row):
            lo, hi = axis.range
            nom = float(axis.nominal)
            lo, hi = nom + spread * (lo - nom), nom + spread * (hi - nom)
            levels.append((axis.name, float(f"{lo + u * (hi - lo):.4g}")))
        levels += [(axis.name, axis.levels[i % len(axis.levels)]) for axis in categorical]
        out.append(Perturbation(f"{prefix}-{i:0{width}d}", tuple(levels)))
    return tuple(out)


def list_digest(perturbations: Sequence[Perturbation]) -> str:
    """A short hash of a perturbation list (names and levels), to record which list a result used."""
    blob = json.dumps([[p.name, list(map(list, p.levels))] for p in perturbations], sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def describe_list(perturbations: Sequence[Perturbation]) -> list[Mapping[str, Any]]:
    """The list as plain data: ``[{"name", "levels": {axis: level}}, …]``."""
    return [{"name": p.name, "levels": p.to_dict()} for p in perturbations]
