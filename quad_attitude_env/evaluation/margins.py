"""Stability margins of every evaluated policy, classical or learned, computed here and handed to the reports.

Two instruments of the env core, policy-agnostic (:mod:`quad_attitude_env.loops`, reached through
:func:`~.registry.margin_tools`):

- **linear** (:mod:`quad_attitude_env.loops.linear`): the policy's loop linearized at its hover operating point
  (its trim, or zero error where it has none), broken at one axis' actuator with the other two closed: gain,
  phase, delay and disk margins, the crossover; and the same along trajectories (median and 10th percentile over sampled
  operating points). Fast (about a second per policy): :func:`linear_margins_of` runs with every evaluation that
  asks for margins (``evaluate(..., margins=True)``, ``scripts/evaluate.py`` by default);
- **empirical** (:mod:`quad_attitude_env.loops.empirical`): the loop transfer measured by a sinusoid injected at
  the actuator while the policy flies the scenario (its describing function at the operating amplitude), and the
  delay tolerance under added actuation latency. :func:`full_margins` runs both, with the rank correlation
  between the linear delay margin and the empirical delay tolerance (``scripts/evaluate.py --margins``).

A PPN-PI cascade also gets its operating-point analysis (from its provider,
:func:`controllers.margins.operating_point`): the share of steps it flies inside its linear regime, which flags
its zero-error margins as representative or not.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..serialization import jsonable
from .registry import margin_tools, operating_point

OPERATING_POINT_EPISODES = 20
"""Episodes (the evaluation's first seeds) over which a PPN-PI policy's operating point is measured."""
DISTRIBUTION_SEEDS = tuple(range(10000, 10004))
"""Validation seeds whose trajectories give the operating points of the linear margins' distribution."""
RESPONSE_SEEDS = tuple(range(10000, 10004))
"""Validation seeds of the loop-transfer measurement."""
TOLERANCE_SEEDS = tuple(range(10000, 10008))
"""Validation seeds of the delay-tolerance sweep."""
CORRELATION_POLICIES = ("pid", "pid_margins", "ppn_pi_tuned", "ppn_pi_margins", "ppo", "residual", "residual_pid")
"""The policies whose linear delay margins are ranked against their delay tolerance (the classical sets that
fly and the shipped learned agents)."""
RESPONSE_POINTS = 200
"""Frequencies of the linear loop's response kept for the figures (log-spaced, 1 rad/s to Nyquist)."""


def _scenario_of(env: Any) -> Any:
    base = getattr(env, "unwrapped", env)
    return getattr(base, "scenario", base)


def _worst(axes: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """The worst axis of a policy's margins: smallest delay, phase, gain and disk margins, the largest crossover,
    stable only if every axis is."""
    return {
        "delay_margin_s": min(a["delay_margin_s"] for a in axes.values()),
        "phase_margin_deg": min(a["phase_margin_deg"] for a in axes.values()),
        "gain_margin_db": min(a["gain_margin_db"] for a in axes.values()),
        "crossover_rad_s": max((a["crossover_rad_s"] for a in axes.values() if math.isfinite(a["crossover_rad_s"])),
                               default=math.nan),  # fmt: skip
        "disk_margin": min(a.get("disk_margin", math.nan) for a in axes.values()),
        "closed_loop_stable": all(a["closed_loop_stable"] for a in axes.values()),
    }


def linear_margins_of(
    policies: Mapping[str, Any], env: Any, operating_seeds: Sequence[int] = ()
) -> dict[str, Any]:
    """The linear margins of every policy object in ``policies`` on ``env``'s scenario (nominal plant, control
    rate, nominal latency): ``{"nominal_latency_s", "policies": {name: {axis: margins}}, "worst": {name: …},
    "points": {name: the operating point}, "errors": {name: why it could not be linearized}, "operating_point":
    {PPN-PI name: its operating-point analysis over ``operating_seeds``}}``."""
    linear, _, margins = margin_tools()
    scenario = _scenario_of(env)
    found, worst, points, errors, operating = {}, {}, {}, {}, {}
    for name, policy in policies.items():
        try:
            point = linear.hover_point(policy, scenario)
            axes = linear.linear_margins(policy, env, point)
        except linear.NotLinearizable as exc:
            errors[name] = str(exc)
            continue
        found[name], worst[name], points[name] = axes, _worst(axes), point.describe()
        if operating_seeds:
            op = operating_point(policy, scenario, list(operating_seeds))
            if op is not None:
                operating[name] = op
    return jsonable({"nominal_latency_s": margins.nominal_latency_s(scenario), "policies": found, "worst": worst,
                     "points": points, "errors": errors, "operating_point": operating})  # fmt: skip


def empirical_margins(
    policy: Any,
    scenario: Any,
    response_seeds: Sequence[int] = RESPONSE_SEEDS,
    tolerance_seeds: Sequence[int] = TOLERANCE_SEEDS,
    amplitude: float | None = None,
    max_latency_ms: float = 50.0,
) -> dict[str, Any]:
    """Both empirical measurements of one policy: per axis the loop transfer and the margins read off it
    (:func:`quad_attitude_env.loops.empirical.axis_margins`), and the delay tolerance."""
    _, empirical, _ = margin_tools()
    kwargs = {} if amplitude is None else {"amplitude": amplitude}
    response = empirical.loop_response(policy, scenario, response_seeds, **kwargs)
    axes = empirical.axis_margins(response)
    tolerance = empirical.delay_tolerance(policy, scenario, tolerance_seeds, max_ms=max_latency_ms)
    return {"axes": axes, "worst": {k: min(v[k] for v in axes.values())
                                    for k in ("delay_margin_s", "phase_margin_deg", "gain_margin_db")},
            "response": response, "delay_tolerance": tolerance}  # fmt: skip


def spearman(x: Sequence[float], y: Sequence[float]) -> dict[str, Any]:
    """Spearman's rank correlation of two sequences (``scipy.stats.spearmanr``; ties ranked by their mean rank),
    with its two-sided p-value and the number of pairs."""
    import scipy.stats

    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    res = scipy.stats.spearmanr(x, y)
    return {"rho": float(res.statistic), "p_value": float(res.pvalue), "n": int(x.size)}


def full_margins(
    policies: Mapping[str, Any],
    env: Any,
    operating_seeds: Sequence[int] = (),
    distribution_seeds: Sequence[int] = DISTRIBUTION_SEEDS,
    response_seeds: Sequence[int] = RESPONSE_SEEDS,
    tolerance_seeds: Sequence[int] = TOLERANCE_SEEDS,
    correlation_policies: Sequence[str] | None = None,
) -> dict[str, Any]:
    """Both methods for every policy (module docstring): the linear section of :func:`linear_margins_of` plus per
    policy the linear margins' distribution along ``distribution_seeds``' trajectories (``distribution``), the
    linear loops' frequency responses (``linear_response``) and the empirical margins (``empirical``);
    ``correlation``: Spearman's ρ between each of the linear hover delay margin, the median linear delay margin
    along trajectories and the empirical (loop-transfer) delay margin, and the empirical delay tolerance, over
    ``correlation_policies`` (default every policy)."""
    linear, _, margins = margin_tools()
    scenario = _scenario_of(env)
    out = linear_margins_of(policies, env, operating_seeds)
    out["distribution"], out["empirical"], out["linear_response"] = {}, {}, {}
    w = np.geomspace(1.0, 0.999 * np.pi / scenario.dt, RESPONSE_POINTS)
    for name, policy in policies.items():
        if name in out["policies"]:
            out["distribution"][name] = linear.margin_distribution(policy, env, scenario, list(distribution_seeds))
            loops = linear.loops(policy, env)
            out["linear_response"][name] = {"frequencies_rad_s": w.tolist(), **{
                a: np.column_stack([(h := margins.frequency_response(loop, w)).real, h.imag]).tolist()
                for a, loop in zip(linear.AXES, loops, strict=True)}}  # fmt: skip
        out["empirical"][name] = empirical_margins(policy, scenario, response_seeds, tolerance_seeds)
    names = [n for n in (correlation_policies or list(policies)) if n in out["policies"]]
    tolerance = [out["empirical"][n]["delay_tolerance"]["tolerance_s"] for n in names]
    along = [min(out["distribution"][n][a]["delay_margin_s"]["median"] for a in linear.AXES) for n in names]
    out["correlation"] = {
        "policies": names,
        "linear_hover": spearman([out["worst"][n]["delay_margin_s"] for n in names], tolerance),
        "linear_trajectories": spearman(along, tolerance),
        "empirical_response": spearman([out["empirical"][n]["worst"]["delay_margin_s"] for n in names], tolerance),
    }
    out["seeds"] = {"distribution": list(distribution_seeds), "response": list(response_seeds),
                    "tolerance": list(tolerance_seeds)}  # fmt: skip
    return jsonable(out)

