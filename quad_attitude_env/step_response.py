"""Step-response metrics of an episode whose reference has steps: overshoot, 10–90 % rise time, 2 % settling time.

Definitions, per axis, for every step found in the recorded reference ``r`` (T, 3) and true angles ``y`` (T, 3)
sampled at ``time`` (T,):

- **Step**: a jump ``|r[k] − r[k−1]| > tol`` between two holds, i.e. the sample before the jump is not itself
  the end of a jump (the reference was constant from ``k−2`` to ``k−1``, or ``k = 1``) and the reference stays
  within ``tol`` of ``r[k]`` for at least two samples. A reference that changes at every sample (sines, chirps,
  ramps) has no steps. The step goes from ``r0 = r[k−1]`` to ``r1 = r[k]``; its **hold** is the samples from ``k``
  to the next jump (or the end of the record). Times are measured from ``t_s = time[k]``, the first recorded
  instant with the new level (the instant the policy first observes it).
- **Normalized response** ``x = 1 − wrap(r1 − y) / (r1 − r0)``: 0 at the old level, 1 at the new one.
- **Overshoot** [%]: ``100 · max(0, max_hold x − 1)``.
- **Rise time** [s]: from the first instant ``x ≥ 0.1`` to the first instant ``x ≥ 0.9``, each linearly
  interpolated between samples of the hold (``t_s`` if the hold starts above the level). NaN if ``x`` never reaches 0.9
  within the hold.
- **Settling time** [s]: from ``t_s`` to the instant after which ``|x − 1| ≤ 0.02`` for the rest of the hold
  (linearly interpolated); 0 if the whole hold is inside the band. NaN if the last sample of the hold is outside
  the band (it did not settle within the hold).

Per axis the metrics are averaged over the episode's steps, ignoring NaNs (so a mean of rise or settling times
covers the steps that reached or settled; the counts of those that did not are reported alongside). Every
metric is NaN when the axis has no step.
"""

from __future__ import annotations

import numpy as np

from .jit import wrap

AXES = ("roll", "pitch", "yaw")
RISE_LOW, RISE_HIGH = 0.1, 0.9
SETTLING_BAND = 0.02


def step_metric_columns() -> tuple[str, ...]:
    """The column names :func:`step_response_metrics` returns, in order."""
    names = []
    for axis in AXES:
        names += [f"step_overshoot_{axis}_pct", f"step_rise_{axis}_s", f"step_settling_{axis}_s"]
        names += [f"step_count_{axis}", f"step_unreached_{axis}", f"step_unsettled_{axis}"]
    return tuple(names)


def find_steps(reference: np.ndarray, tol: float = 1e-9) -> list[tuple[int, int]]:
    """Steps of one axis's reference (T,) [rad]: ``(k, end)`` pairs, the step's first sample ``k`` and the end
    (exclusive) of its hold (see the module docstring)."""
    r = np.asarray(reference, dtype=float)
    jumps = np.flatnonzero(np.abs(np.diff(r)) > tol) + 1
    ends = np.append(jumps[1:], r.size)
    before_is_hold = np.ones(jumps.size, dtype=bool)
    before_is_hold[1:] = jumps[:-1] < jumps[1:] - 1
    keep = before_is_hold & (ends - jumps >= 2)
    return list(zip(jumps[keep].tolist(), ends[keep].tolist()))


def _first_crossing(t: np.ndarray, x: np.ndarray, level: float) -> float:
    """First instant at which ``x`` reaches ``level`` (linear interpolation; ``t[0]`` if it starts there); NaN
    if it never does."""
    above = np.flatnonzero(x >= level)
    if above.size == 0:
        return np.nan
    m = above[0]
    if m == 0:
        return float(t[0])
    return float(t[m - 1] + (t[m] - t[m - 1]) * (level - x[m - 1]) / (x[m] - x[m - 1]))


def step_metrics(t: np.ndarray, x: np.ndarray) -> tuple[float, float, float]:
    """(overshoot [%], rise time [s], settling time [s]) of one normalized response ``x`` over its hold, sampled at
    ``t`` [s] from the step's onset ``t[0]`` (definitions in the module docstring)."""
    overshoot = 100.0 * max(0.0, float(np.max(x)) - 1.0)
    rise = _first_crossing(t, x, RISE_HIGH) - _first_crossing(t, x, RISE_LOW)  # x reaches 0.1 before 0.9
    dev = np.abs(x - 1.0)
    outside = np.flatnonzero(dev > SETTLING_BAND)
    if outside.size == 0:
        settling = 0.0
    elif outside[-1] == x.size - 1:
        settling = np.nan
    else:
        m = outside[-1]
        frac = (dev[m] - SETTLING_BAND) / (dev[m] - dev[m + 1])
        settling = float(t[m] + (t[m + 1] - t[m]) * frac - t[0])
    return overshoot, float(rise), settling


def step_response_metrics(
    time: np.ndarray, reference: np.ndarray, angles: np.ndarray, tol: float = 1e-9
) -> dict[str, float]:
    """Per-axis step metrics of one episode, averaged over its steps: ``step_overshoot_<axis>_pct``,
    ``step_rise_<axis>_s``, ``step_settling_<axis>_s`` (NaN without steps) and the counts ``step_count_<axis>``,
    ``step_unreached_<axis>`` (never reached 90 %), ``step_unsettled_<axis>`` (not settled within the hold).

    ``time`` (T,) [s], ``reference`` and true ``angles`` (T, 3) [rad], as recorded by the evaluation; ``tol``
    [rad] is the smallest reference change counted as a jump."""
    time = np.asarray(time, dtype=float)
    reference = np.asarray(reference, dtype=float)
    angles = np.asarray(angles, dtype=float)
    if time.ndim != 1 or reference.shape != (time.size, 3) or angles.shape != (time.size, 3):
        raise ValueError(
            f"time must be (T,), reference and angles (T, 3); got {time.shape}, {reference.shape}, {angles.shape}"
        )
    out: dict[str, float] = {}
    for j, axis in enumerate(AXES):
        rows = []
        for k, end in find_steps(reference[:, j], tol):
            r0, r1 = reference[k - 1, j], reference[k, j]
            error = wrap(r1 - angles[k:end, j])
            rows.append(step_metrics(time[k:end], 1.0 - error / (r1 - r0)))
        values = np.array(rows, dtype=float).reshape(-1, 3)
        with np.errstate(invalid="ignore"):
            means = [float(np.nanmean(col)) if np.isfinite(col).any() else np.nan for col in values.T]
        out[f"step_overshoot_{axis}_pct"], out[f"step_rise_{axis}_s"], out[f"step_settling_{axis}_s"] = means
        out[f"step_count_{axis}"] = len(rows)
        out[f"step_unreached_{axis}"] = int(np.isnan(values[:, 1]).sum())
        out[f"step_unsettled_{axis}"] = int(np.isnan(values[:, 2]).sum())
    return out
