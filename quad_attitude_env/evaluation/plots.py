"""Figures of an evaluation: the paper's Figures 2–6 for one episode and the per-episode distribution of every
metric. Matplotlib with the Agg backend; each function returns PNG bytes so the caller can write them atomically.

Policies that track well lie within a fraction of a degree of each other and of the reference, so the figures
keep them apart: Figure 2 puts the tracking error on its own axis (symmetric-log, so 0.1° and 40° both read)
beside the angles; Figures 3 and 6 are small multiples, one panel per policy on shared axes; every legend sits
outside the data, and ``metrics.png`` lists the policies along the y axis, where long names do not collide.
"""

from __future__ import annotations

import io
import textwrap
import warnings
from typing import TYPE_CHECKING

import numpy as np

from .. import metrics as M

if TYPE_CHECKING:  # pragma: no cover
    from ..rollout import Trajectory
    from .run import Results

AXIS_LABELS = ("roll φ", "pitch θ", "yaw ψ")
RATE_LABELS = ("p", "q", "r")
TORQUE_LABELS = ("τx (roll)", "τy (pitch)", "τz (yaw)")


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _png(fig) -> bytes:
    """The figure as PNG bytes (110 dpi). A figure with a layout engine is laid out already; the others are
    cropped to their content (``bbox_inches="tight"``, which costs a second render)."""
    buf = io.BytesIO()
    tight = None if fig.get_layout_engine() is not None else "tight"
    fig.savefig(buf, format="png", dpi=110, bbox_inches=tight)
    _plt().close(fig)
    return buf.getvalue()


def _colors(names):
    """One distinct colour per policy: tab10 for up to 10 names, tab20 (20 distinct) beyond."""
    names = list(names)
    cmap = _plt().get_cmap("tab10" if len(names) <= 10 else "tab20")
    return {n: cmap(i % cmap.N) for i, n in enumerate(names)}


def _label(traj: Trajectory) -> str:
    if traj.terminated:
        return f"{traj.policy} (crashed at {traj.time[-1]:.2f} s)"
    return traj.policy


def _limit(values: list[np.ndarray], floor: float) -> float:
    """Symmetric y-limit from the finite values of episodes that did not crash (a crash would squash the rest)."""
    finite = [np.abs(v[np.isfinite(v)]) for v in values if v.size]
    top = max((float(np.max(v)) for v in finite if v.size), default=floor)
    return 1.15 * max(top, floor)


def _grid(title: str, ylabel_unit: str, n: int = 3, labels=AXIS_LABELS):
    plt = _plt()
    fig, axes = plt.subplots(n, 1, figsize=(11, 2.3 * n + 0.6), sharex=True, layout="constrained")
    fig.suptitle(title)
    for ax, lab in zip(axes, labels):
        ax.set_ylabel(f"{lab} [{ylabel_unit}]")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    return fig, axes


def _xlim(axes, trajs) -> None:
    for ax in axes:
        ax.set_xlim(0.0, max(t.horizon for t in trajs))


def _episode(results: Results, episode: int) -> list[Trajectory]:
    trajs = []
    for name in results.policies:
        eps = results.trajectories.get(name, [])
        if episode < len(eps):
            trajs.append(eps[episode])
    if not trajs:
        raise ValueError(f"no trajectories kept for episode {episode}")
    return trajs


def _stable(trajs: list[Trajectory]) -> list[Trajectory]:
    ok = [t for t in trajs if not t.terminated]
    return ok or trajs


def _longest(trajs: list[Trajectory]) -> Trajectory:
    """The trajectory that lasted longest (its reference covers every other policy's episode)."""
    return max(trajs, key=lambda t: len(t.time))


def _envelope(trajs: list[Trajectory], envelope: M.Envelope) -> tuple[np.ndarray, np.ndarray]:
    """``(t, ρ(t))`` sampled at 500 points over the longest episode horizon."""
    tt = np.linspace(0.0, max(t.horizon for t in trajs), 500)
    return tt, envelope(tt)


def _finish(fig, axes, trajs: list[Trajectory], fontsize: int = 8, ncol: int = 1) -> bytes:
    """Legend outside the data (right of the panels), the title wrapped clear of it, the x axis over the episode,
    and the figure as PNG bytes."""
    if fig.get_suptitle():  # ~11 characters per inch of the panels' width (the legend takes the rightmost ~2 in)
        fig.suptitle(textwrap.fill(fig.get_suptitle(), width=max(40, int(11 * (fig.get_figwidth() - 2.0)))))
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside right upper", fontsize=fontsize, ncol=ncol, frameon=False)
    _xlim(axes, trajs)
    return _png(fig)


def _panels(n: int, width: float = 3.0, height: float = 2.2, ncol: int = 5):
    """A constrained grid of ``n`` panels (``ncol`` per row) sharing x and y; the unused ones hidden."""
    plt = _plt()
    ncol = min(ncol, n)
    nrow = int(np.ceil(n / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(width * ncol + 1.2, height * nrow + 0.9), sharex=True,
                             sharey=True, squeeze=False, layout="constrained")  # fmt: skip
    flat = axes.ravel()
    for ax in flat[n:]:
        ax.set_visible(False)
    return fig, flat[:n]


def _label_grid(axes, ylabel: str) -> None:
    """Label small multiples: ``ylabel`` on the first column, time [s] under the last row (and the last panel)."""
    for ax in axes:
        if ax.get_subplotspec().is_first_col():
            ax.set_ylabel(ylabel)
        if ax.get_subplotspec().is_last_row() or ax is axes[-1]:
            ax.set_xlabel("time [s]")
            ax.xaxis.set_tick_params(labelbottom=True)


def _symlog(ax, linthresh: float, lim: float) -> None:
    """Symmetric-log y axis over ±``lim``: linear within ±``linthresh``, logarithmic beyond (small and large
    errors both read), ticks at 0, ±``linthresh`` and the powers of ten above it."""
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullLocator

    ax.set_yscale("symlog", linthresh=linthresh, linscale=1.0)
    ax.set_ylim(-lim, lim)
    top = [10.0**k for k in range(-2, 4) if linthresh <= 10.0**k <= lim] or [linthresh]
    ax.yaxis.set_major_locator(FixedLocator(sorted([0.0, *top, *(-v for v in top)])))
    ax.yaxis.set_minor_locator(NullLocator())
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    ax.axhline(0.0, color="0.6", lw=0.6)


def euler_tracking(results: Results, episode: int = 0) -> bytes:
    """Figure 2: Euler angles of every policy against the reference [deg] (left) and, on its own symmetric-log
    axis, each policy's tracking error ref − angle [deg] (right), so policies that overlap on the left separate."""
    trajs = _episode(results, episode)
    colors = _colors(results.policies)
    ref = trajs[0]
    plt = _plt()
    fig, axes = plt.subplots(3, 2, figsize=(13, 7.5), sharex=True, layout="constrained",
                             gridspec_kw={"width_ratios": [1, 1]})  # fmt: skip
    fig.suptitle(f"Euler angle tracking — {results.scenario}, episode {episode} (seed {ref.seed})")
    longest = _longest(trajs)
    worst_first = sorted(trajs, key=lambda t: -float(np.mean(M.rmse_deg(t.angle_error))))  # the best drawn on top
    for j, label in enumerate(AXIS_LABELS):
        ax, err = axes[j]
        ax.plot(longest.time, np.rad2deg(longest.reference[:, j]), "k--", lw=1.6, label="reference", zorder=5)
        for t in worst_first:
            ax.plot(t.time, np.rad2deg(t.euler[:, j]), color=colors[t.policy], lw=1.0, label=_label(t))
            err.plot(t.time, np.rad2deg(t.angle_error[:, j]), color=colors[t.policy], lw=0.9)
            if t.terminated:
                ax.plot(t.time[-1], np.rad2deg(t.euler[-1, j]), "x", color=colors[t.policy], ms=8)
        lim = _limit([np.rad2deg(longest.reference[:, j])] + [np.rad2deg(t.euler[:, j]) for t in _stable(trajs)], 1.0)
        ax.set_ylim(-lim, lim)
        ax.set_ylabel(f"{label} [deg]")
        err.set_ylabel(f"error {label.split()[-1]} [deg]")
        _symlog(err, 0.5, _limit([np.rad2deg(t.angle_error[:, j]) for t in _stable(trajs)], 1.0))
        for a in (ax, err):
            a.grid(alpha=0.3, which="both")
    axes[0, 0].set_title("angle and reference", fontsize=9)
    axes[0, 1].set_title("tracking error ref − angle (linear within ±0.5°, log beyond; best on top)", fontsize=9)
    for a in axes[-1]:
        a.set_xlabel("time [s]")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    order = sorted(range(len(labels)), key=lambda i: -1 if labels[i] == "reference" else
                   results.policies.index(worst_first[i - 1].policy))  # fmt: skip
    fig.legend([handles[i] for i in order], [labels[i] for i in order], loc="outside right upper", fontsize=8,
               frameon=False)  # fmt: skip
    _xlim(axes.ravel(), trajs)
    return _png(fig)


def tracking_errors(results: Results, episode: int = 0) -> bytes:
    """Figure 3: angle tracking errors z1 = ref − angle [deg] inside the prescribed envelope ±ρ1(t), one panel
    per policy (φ, θ, ψ in each) on a shared symmetric-log axis, titled with the episode's mean RMSE."""
    trajs = _episode(results, episode)
    fig, axes = _panels(len(trajs))
    fig.suptitle(f"Angle tracking errors z1 = ref − angle and prescribed envelope ±ρ1(t) — {results.scenario}, "
                 f"episode {episode} (linear within ±0.5°, log beyond)")  # fmt: skip
    tt, rho = _envelope(trajs, M.ANGLE_ENVELOPE)
    rho = np.rad2deg(rho)
    axis_colors = ("tab:blue", "tab:orange", "tab:green")
    lim = max(_limit([np.rad2deg(t.angle_error) for t in _stable(trajs)], float(rho[0])), 1.0)
    for ax, t in zip(axes, trajs):
        ax.fill_between(tt, -rho, rho, color="0.88", lw=0, label="±ρ1(t)")
        for j, label in enumerate(AXIS_LABELS):
            ax.plot(t.time, np.rad2deg(t.angle_error[:, j]), color=axis_colors[j], lw=0.8, label=label)
        rmse = float(np.mean(M.rmse_deg(t.angle_error)))
        ax.set_title(f"{_label(t)}\nRMSE {rmse:.3g}°", fontsize=8)
        _symlog(ax, 0.5, lim)
        ax.grid(alpha=0.3, which="both")
    _label_grid(axes, "error [deg]")
    return _finish(fig, list(axes), trajs)


def body_rates(results: Results, episode: int = 0) -> bytes:
    """Figure 4: body rates (solid) against each policy's desired rates α1 (dashed, where the policy exposes
    them) and the reference body rates (black dotted) [rad/s]."""
    trajs = _episode(results, episode)
    colors = _colors(results.policies)
    fig, axes = _grid(
        f"Body rates (solid) vs desired rates α1 (dashed) — {results.scenario}, episode {episode}",
        "rad/s",
        labels=RATE_LABELS,
    )
    longest = _longest(trajs)
    ref_w = longest.reference_body_rates
    for j, ax in enumerate(axes):
        ax.plot(longest.time, ref_w[:, j], "k:", lw=1.4, label="reference body rate")
        vals = [ref_w[:, j]]
        for t in trajs:
            ax.plot(t.time, t.rates[:, j], color=colors[t.policy], lw=1.1, label=_label(t))
            if t.desired_rates is not None:
                ta = t.time - t.dt  # α1 computed at the start of each step
                ax.plot(ta, t.desired_rates[:, j], "--", color=colors[t.policy], lw=1.0, label=f"{t.policy} α1")
            if not t.terminated:
                vals.append(t.rates[:, j])
        ax.set_ylim(-_limit(vals, 0.1), _limit(vals, 0.1))
    return _finish(fig, axes, trajs, fontsize=7, ncol=3)


def rate_errors(results: Results, episode: int = 0) -> bytes:
    """Figure 5: rate tracking errors α1 − ω [rad/s] inside ±ρ2(t); policies without α1 use the reference body
    rates instead (labelled)."""
    trajs = _episode(results, episode)
    colors = _colors(results.policies)
    fig, axes = _grid(
        f"Rate tracking errors and prescribed envelope ±ρ2(t) — {results.scenario}, episode {episode}",
        "rad/s",
        labels=[f"α1,{c} − {c}" for c in RATE_LABELS],
    )
    tt, rho = _envelope(trajs, M.RATE_ENVELOPE)
    errs = {t.policy: t.rate_error() for t in trajs}
    for j, ax in enumerate(axes):
        ax.fill_between(tt, -rho, rho, color="0.85", label="±ρ2(t)")
        vals = []
        for t in trajs:
            time, err, which = errs[t.policy]
            label = _label(t) + ("" if which == "alpha1" else " (vs reference rate)")
            ax.plot(time, err[:, j], color=colors[t.policy], lw=1.0, label=label)
            if not t.terminated:
                vals.append(err[:, j])
        lim = _limit(vals, float(rho[0]))
        ax.set_ylim(-lim, lim)
    return _finish(fig, axes, trajs)


def control_inputs(results: Results, episode: int = 0) -> bytes:
    """Figure 6: commanded body torques U [N·m], one panel per policy (τx, τy, τz in each) on shared axes; the
    saturation limits (dotted) when the commands come near them."""
    trajs = _episode(results, episode)
    fig, axes = _panels(len(trajs))
    fig.suptitle(f"Control inputs (commanded torques) — {results.scenario}, episode {episode}")
    axis_colors = ("tab:blue", "tab:orange", "tab:green")
    lim = _limit([t.torque_cmd for t in _stable(trajs)], 0.01)
    scale = trajs[0].torque_scale
    near = scale is not None and lim >= 0.5 * float(np.min(scale))
    if near:
        lim = max(lim, 1.1 * float(np.max(scale)))
    for ax, t in zip(axes, trajs):
        for j, label in enumerate(TORQUE_LABELS):
            ax.plot(t.time, t.torque_cmd[:, j], color=axis_colors[j], lw=0.8, label=label)
            if near:
                ax.axhline(scale[j], color=axis_colors[j], ls=":", lw=0.8)
                ax.axhline(-scale[j], color=axis_colors[j], ls=":", lw=0.8)
        rms = float(np.sqrt(np.mean(np.sum(t.torque_cmd**2, axis=1)))) if len(t.time) else float("nan")
        ax.set_title(f"{_label(t)}\nRMS ‖τ‖ {rms:.3g} N·m", fontsize=8)
        ax.set_ylim(-lim, lim)
        ax.grid(alpha=0.3)
    if near:
        axes[0].plot([], [], "k:", lw=0.8, label="saturation (|action| = 1)")
    _label_grid(axes, "torque [N·m]")
    return _finish(fig, list(axes), trajs)


METRIC_TITLES = {
    "rmse_roll_deg": "RMSE φ [deg]",
    "rmse_pitch_deg": "RMSE θ [deg]",
    "rmse_yaw_deg": "RMSE ψ [deg]",
    "rmse_mean_deg": "RMSE, mean of φ θ ψ [deg]",
    "maxerr_roll_deg": "max |error| φ [deg]",
    "maxerr_pitch_deg": "max |error| θ [deg]",
    "maxerr_yaw_deg": "max |error| ψ [deg]",
    "settling_time_s": "settling time [s]",
    "effort": "effort: RMS ‖τ_cmd‖ [N·m]",
    "energy": "∫‖τ_cmd‖² dt [N²m²s]",
    "envelope_violation_angle": "time outside ±ρ1 (angles) [fraction]",
    "envelope_violation_rate": "time outside ±ρ2 (rates) [fraction]",
    "return": "return",
    "terminated": "crash rate [fraction of episodes]",
}


def metric_distributions(results: Results) -> bytes:
    """Box plots with every episode as a dot (deterministic jitter), one panel per metric, the policies along
    the y axis (top to bottom in evaluation order, names written once per row of panels)."""
    plt = _plt()
    cols = list(METRIC_TITLES)
    ncol = 4
    nrow = int(np.ceil(len(cols) / ncol))
    n = len(results.policies)
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.6 * ncol + 1.5, (0.28 * n + 0.9) * nrow + 0.6),
                             sharey=True, layout="constrained")  # fmt: skip
    fig.suptitle(
        f"Per-episode metrics — {results.scenario}, {len(results.seeds)} episodes per policy (identical seeds)"
    )
    colors = _colors(results.policies)
    rng = np.random.default_rng(0)
    y = np.arange(n)[::-1]  # first policy on top
    for ax, col in zip(axes.ravel(), cols):
        data = [results.column(col, p) for p in results.policies]
        clean = [d[np.isfinite(d)] for d in data]
        if col == "terminated":  # a 0/1 flag: the crash rate as bars reads better than boxes
            rates = [float(np.mean(c)) if c.size else 0.0 for c in clean]
            ax.barh(y, rates, color=[colors[p] for p in results.policies], alpha=0.8, height=0.6)
            ax.set_xlim(0, 1.05)
        else:
            ax.boxplot(
                [c if c.size else np.array([np.nan]) for c in clean],
                positions=y,
                widths=0.55,
                showfliers=False,
                medianprops={"color": "k"},
                orientation="horizontal",
            )
            for yi, p, c in zip(y, results.policies, clean):
                jitter = rng.uniform(-0.18, 0.18, size=c.size)
                ax.scatter(c, yi + jitter, s=9, color=colors[p], alpha=0.7, zorder=3)
        ax.set_yticks(y, results.policies, fontsize=8)
        ax.set_title(METRIC_TITLES[col], fontsize=9)
        ax.grid(alpha=0.3, axis="x", which="both")
        if col.startswith(("rmse", "maxerr", "energy")) and all(c.size and np.all(c > 0) for c in clean):
            span = max(float(np.max(c)) for c in clean) / max(min(float(np.min(c)) for c in clean), 1e-12)
            if span > 50:
                ax.set_xscale("log")
    for ax in axes.ravel()[len(cols) :]:
        ax.axis("off")
    return _png(fig)


FIGURES = {
    "fig2_euler_tracking.png": euler_tracking,
    "fig3_tracking_errors.png": tracking_errors,
    "fig4_body_rates.png": body_rates,
    "fig5_rate_errors.png": rate_errors,
    "fig6_control_inputs.png": control_inputs,
}


def closed_loop_bode(results: Results) -> bytes:
    """Bode-style figure of a chirp evaluation: per policy and axis the closed-loop tracking gain [dB] and phase
    [deg] of the true angle against the reference, estimated from every episode that ran the whole sweep
    (:func:`quad_attitude_env.frequency_response.chirp_frequency_response`) and averaged over them."""
    from ..frequency_response import chirp_frequency_response

    ref = results.config["scenario_config"]["reference"]
    seconds = results.config["scenario_config"]["episode_seconds"]
    plt = _plt()
    fig, axes = plt.subplots(2, 3, figsize=(13, 6.5), sharex=True)
    colors = _colors(results.policies)
    for name in results.policies:
        runs = [
            chirp_frequency_response(t.time, t.reference, t.euler, ref["chirp_hz"], seconds)
            for t in results.trajectories.get(name, [])
            if not t.terminated
        ]
        if not runs:
            continue
        with warnings.catch_warnings():  # frequencies no episode could estimate stay NaN
            warnings.simplefilter("ignore", RuntimeWarning)
            gain = np.nanmean([r.gain_db for r in runs], axis=0)
            phase = np.nanmean([r.phase_deg for r in runs], axis=0)
        for j in range(3):
            axes[0, j].semilogx(runs[0].frequency_hz, gain[:, j], color=colors[name], label=f"{name} ({len(runs)} ep.)")
            axes[1, j].semilogx(runs[0].frequency_hz, phase[:, j], color=colors[name])
    for j, label in enumerate(AXIS_LABELS):
        axes[0, j].set_title(label)
        axes[0, j].axhline(-3.0, color="0.5", lw=0.8, ls=":")
        axes[1, j].set_xlabel("frequency [Hz]")
        for ax in axes[:, j]:
            ax.grid(True, which="both", alpha=0.3)
    axes[0, 0].set_ylabel("tracking gain |θ/θ_d| [dB]")
    axes[1, 0].set_ylabel("tracking phase [deg]")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(
        f"Closed-loop tracking on a {ref['chirp_hz'][0]}–{ref['chirp_hz'][1]} Hz log chirp (mean over episodes)"
    )
    return _png(fig)


def all_figures(results: Results, episode: int = 0) -> dict[str, bytes]:
    """{file name: PNG bytes} of Figures 2–6 for ``episode`` (if trajectories were kept), ``metrics.png``, and on
    a chirp reference ``bode.png`` (:func:`closed_loop_bode`)."""
    out = {}
    kept = results.trajectories and any(results.trajectories.values())
    if kept:
        for name, fn in FIGURES.items():
            out[name] = fn(results, episode)
    out["metrics.png"] = metric_distributions(results)
    if kept and results.config.get("scenario_config", {}).get("reference", {}).get("kind") == "chirp":
        out["bode.png"] = closed_loop_bode(results)
    return out
