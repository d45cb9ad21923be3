"""Figures and tables of the margins study (:func:`~.margins.full_margins`): per policy a Bode and a Nyquist plot
of each axis's broken loop, linear model and measurement together, and the trade-off of nominal accuracy against
delay tolerance, every policy one point. Each figure function returns PNG bytes (written atomically by the caller).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..provenance import atomic_write
from ..serialization import json_dumps
from .plots import AXIS_LABELS, _colors, _plt, _png

AXES = ("roll", "pitch", "yaw")


def _complex(pairs: Any) -> np.ndarray:
    r = np.asarray(pairs, dtype=float).reshape(-1, 2)
    return r[:, 0] + 1j * r[:, 1]


def loop_bode(name: str, entry: dict[str, Any]) -> bytes:
    """Gain [dB] and phase [deg] of each axis's loop transfer L: the linear model at the hover point (line) and
    the loop measured by injection while flying (dots)."""
    plt = _plt()
    fig, axes = plt.subplots(2, 3, figsize=(13, 6.5), sharex=True)
    lin, emp = entry.get("linear_response"), entry["empirical"]["response"]
    for j, axis in enumerate(AXES):
        if lin is not None:
            h = _complex(lin[axis])
            axes[0, j].semilogx(lin["frequencies_rad_s"], 20 * np.log10(np.abs(h)), color="C0", label="linear (hover)")
            axes[1, j].semilogx(lin["frequencies_rad_s"], np.degrees(np.unwrap(np.angle(h))) % 360 - 360, color="C0")
        h = _complex(emp[axis]["response"])
        w = np.asarray(emp["frequencies_rad_s"])
        axes[0, j].semilogx(w, 20 * np.log10(np.abs(h)), "o", color="C3", ms=4, label="measured (flying)")
        axes[1, j].semilogx(w, np.degrees(np.angle(h)) % 360 - 360, "o", color="C3", ms=4)
        axes[0, j].axhline(0.0, color="0.4", lw=0.8)
        axes[1, j].axhline(-180.0, color="0.4", lw=0.8)
        axes[0, j].set_title(AXIS_LABELS[j])
        axes[1, j].set_xlabel("frequency [rad/s]")
        for ax in axes[:, j]:
            ax.grid(True, which="both", alpha=0.3)
    axes[0, 0].set_ylabel("|L| [dB]")
    axes[1, 0].set_ylabel("∠L [deg]")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(f"`{name}`: loop broken at the actuator, other axes closed")
    return _png(fig)


def loop_nyquist(name: str, entry: dict[str, Any]) -> bytes:
    """Each axis's loop transfer in the complex plane near the critical point −1, with the unit circle."""
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.6))
    circle = np.exp(1j * np.linspace(0, 2 * np.pi, 200))
    lin, emp = entry.get("linear_response"), entry["empirical"]["response"]
    for j, axis in enumerate(AXES):
        ax = axes[j]
        ax.plot(circle.real, circle.imag, color="0.6", lw=0.8)
        ax.plot([-1], [0], "x", color="k", ms=8)
        if lin is not None:
            h = _complex(lin[axis])
            ax.plot(h.real, h.imag, color="C0", label="linear (hover)")
        h = _complex(emp[axis]["response"])
        ax.plot(h.real, h.imag, "o-", color="C3", ms=4, lw=0.8, label="measured (flying)")
        ax.set_xlim(-3, 2)
        ax.set_ylim(-2.5, 2.5)
        ax.set_aspect("equal")
        ax.grid(True, alpha=0.3)
        ax.set_title(AXIS_LABELS[j])
        ax.set_xlabel("Re L")
    axes[0].set_ylabel("Im L")
    axes[0].legend(fontsize=8, loc="lower left")
    fig.suptitle(f"`{name}`: Nyquist plot near −1 (x)")
    return _png(fig)


def tradeoff(nominal_rmse: dict[str, float], margins: dict[str, Any], reference: str | None = "pid") -> bytes:
    """Nominal RMSE [deg] against the empirical delay tolerance [ms], every policy one point (an open marker: the
    sweep found no failure, the tolerance is a lower bound), the reference policy's tolerance as a line."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 5.2), layout="constrained")
    names = [n for n in nominal_rmse if n in margins["empirical"]]
    colors = _colors(names)
    placed: list[tuple[float, float]] = []
    for n in names:
        tol = margins["empirical"][n]["delay_tolerance"]
        x, y = 1e3 * tol["tolerance_s"], nominal_rmse[n]
        face = "none" if tol["censored"] else colors[n]
        ax.plot([x], [y], "o", ms=9, mfc=face, mec=colors[n], label=n)
        near = sum(1 for px, py in placed if px == x and abs(math.log(py / y)) < 0.08)  # stack coinciding labels
        ax.annotate(n, (x, y), textcoords="offset points", xytext=(6, 4 - 11 * near), fontsize=8)
        placed.append((x, y))
    if reference in names:
        ax.axvline(1e3 * margins["empirical"][reference]["delay_tolerance"]["tolerance_s"], color="0.5", ls=":", lw=1)
    ax.set_yscale("log")
    ax.set_xlabel("delay tolerance [ms]: extra actuation latency with mean RMSE ≤ 2× own nominal, no crash")
    ax.set_ylabel("nominal mean RMSE [deg] (log)")
    ax.grid(True, which="both", alpha=0.3)
    ax.set_title("Accuracy against delay tolerance (right and low is better)")
    return _png(fig)


def _ms(x: float) -> str:
    return "∞" if math.isinf(x) else f"{1e3 * x:.1f}"


def _deg(x: float) -> str:
    return "∞" if math.isinf(x) else f"{x:.1f}"


def tolerance_table(margins: Mapping[str, Any], nominal_rmse: Mapping[str, float] | None = None,
                    names: Sequence[str] | None = None) -> list[str]:  # fmt: skip
    """The lines of ``margins.md``'s second table: per policy (``names``, default every measured one) its nominal
    RMSE, both delay margins at the worst axis and the delay tolerance [ms]."""
    lines = [
        "| policy | nominal RMSE [°] | linear DM, worst axis [ms] | measured DM, worst axis [ms] | stable [ms] | "
        "2× RMSE [ms] |",
        "|---|---|---|---|---|---|",
    ]
    for name in margins["empirical"] if names is None else names:
        entry = margins["empirical"][name]
        tol = entry["delay_tolerance"]
        sign = "≥ " if tol["censored"] else ""
        worst = margins["worst"].get(name)
        rmse = "—" if not nominal_rmse or name not in nominal_rmse else f"{nominal_rmse[name]:.3f}"
        lines.append(
            f"| `{name}` | {rmse} | {'—' if worst is None else _ms(worst['delay_margin_s'])} | "
            f"{_ms(entry['worst']['delay_margin_s'])} | {sign}{_ms(tol['stable_s'])} | "
            f"{sign}{_ms(tol['tolerance_s'])} |"
        )
    return lines


def margins_markdown(margins: dict[str, Any], nominal_rmse: dict[str, float] | None = None) -> str:
    """``margins.md``: per policy and axis both methods side by side, the delay tolerance, the correlations."""
    lat = 1e3 * margins["nominal_latency_s"]
    lines = [
        "# Stability margins: every policy, both methods",
        "",
        f"Loop broken at one axis' actuator, the other two closed; nominal plant with {lat:.3g} ms of nominal "
        "latency. **Linear**: linearized at the hover point (`trim`, or `zero_error` where the policy has no rest "
        "point); along trajectories: median and 10th percentile over operating points sampled on "
        f"`{len(margins['seeds']['distribution'])}` validation episodes. **Measured**: a sinusoid injected at the "
        "actuator while the policy flies the scenario (its describing function at the operating amplitude). "
        "**Tolerance**: the largest extra actuation latency (2.5 ms steps) with no crash (`stable`) and with "
        "mean RMSE ≤ 2× the policy's own at zero extra latency (`2× RMSE`). DM = delay margin [ms], PM = phase "
        "margin [°]; an unstable linear loop has DM 0.",
        "",
        "| policy | axis | point | linear DM | linear PM | stable | DM along traj. (median / p10) | measured DM | "
        "measured PM | measured ωc [rad/s] |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, axes in margins["policies"].items():
        kind = margins["points"][name]["kind"]
        for axis, m in axes.items():
            dist = margins.get("distribution", {}).get(name, {}).get(axis)
            dm = None if dist is None else dist["delay_margin_s"]
            along = "—" if dm is None else f"{_ms(dm['median'])} / {_ms(dm['p10'])}"
            emp = margins["empirical"][name]["axes"][axis]
            lines.append(
                f"| `{name}` | {axis} | {kind} | {_ms(m['delay_margin_s'])} | {_deg(m['phase_margin_deg'])} | "
                f"{'yes' if m['closed_loop_stable'] else 'NO'} | {along} | {_ms(emp['delay_margin_s'])} | "
                f"{_deg(emp['phase_margin_deg'])} | {emp['crossover_rad_s']:.3g} |"
            )
    for name, why in margins.get("errors", {}).items():
        emp = margins["empirical"][name]["axes"]
        lines.append(f"| `{name}` | all | not linearized: {why} | — | — | — | — | "
                     f"{_ms(min(a['delay_margin_s'] for a in emp.values()))} | — | — |")  # fmt: skip
    lines += ["", *tolerance_table(margins, nominal_rmse)]
    corr = margins.get("correlation")
    if corr:
        names = ", ".join(f"`{n}`" for n in corr["policies"])
        lines += ["", f"Spearman's ρ against the 2× RMSE tolerance over {names}:", ""]
        labels = {"linear_hover": "linear DM at hover", "linear_trajectories": "median linear DM along trajectories",
                  "empirical_response": "measured DM"}  # fmt: skip
        for key, label in labels.items():
            c = corr[key]
            lines.append(f"- {label}: ρ = {c['rho']:.2f} (p = {c['p_value']:.2g}, n = {c['n']})")
    return "\n".join(lines) + "\n"


def write_margins(margins: Mapping[str, Any], out_dir: str, nominal_rmse: Mapping[str, float] | None = None,
                  plots: bool = True, reference: str | None = "pid") -> dict[str, str]:  # fmt: skip
    """Write a :func:`~.margins.full_margins` result into ``out_dir``, each file atomically: ``margins.json``,
    ``margins.md``, and with ``plots`` per policy ``bode_<name>.png`` and ``nyquist_<name>.png`` and
    ``margins_tradeoff.png`` (nominal RMSE against delay tolerance, needs ``nominal_rmse``)."""
    paths: dict[str, str] = {}

    def put(name: str, data: str | bytes) -> None:
        paths[name] = os.path.join(out_dir, name)
        atomic_write(paths[name], data)

    os.makedirs(out_dir, exist_ok=True)
    put("margins.json", json_dumps(margins, indent=1, ensure_ascii=False) + "\n")
    put("margins.md", margins_markdown(dict(margins), dict(nominal_rmse or {})))
    if plots:
        for name in margins["empirical"]:
            entry = {"empirical": margins["empirical"][name], "linear_response": margins["linear_response"].get(name)}
            safe = name.replace(os.sep, "_").replace(":", "_")
            put(f"bode_{safe}.png", loop_bode(name, entry))
            put(f"nyquist_{safe}.png", loop_nyquist(name, entry))
        if nominal_rmse:
            put("margins_tradeoff.png", tradeoff(dict(nominal_rmse), dict(margins), reference))
    return paths
