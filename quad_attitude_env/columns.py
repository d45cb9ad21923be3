"""The columns of ``episodes.csv``: their order, their documentation, and which of them the summary aggregates."""

from __future__ import annotations

COLUMN_DOCS: dict[str, str] = {
    "policy": "policy name",
    "episode": "episode index k (0-based); episode k of every policy uses the same reset seed",
    "seed": "reset seed of the episode (seed offset + k)",
    "fingerprint": "hash of the episode's exogenous inputs (reference, initial state, plant, disturbance, noise)",
    "rmse_roll_deg": "RMS of the true roll error φ_d − φ over the episode [deg]",
    "rmse_pitch_deg": "RMS of the true pitch error θ_d − θ [deg]",
    "rmse_yaw_deg": "RMS of the true (wrapped) yaw error ψ_d − ψ [deg]",
    "rmse_mean_deg": "mean of the three per-axis RMSEs above [deg] (the single tracking figure the comparisons use)",
    "maxerr_roll_deg": "maximum absolute roll error [deg] (the paper's 'MAE')",
    "maxerr_pitch_deg": "maximum absolute pitch error [deg]",
    "maxerr_yaw_deg": "maximum absolute yaw error [deg]",
    "settling_time_s": "earliest time after which all three angle errors stay inside the settling band (default "
    "ρ∞ = 0.03 rad = 1.72°; settling_band_rad in summary.json) to the end of the episode, for at least the last "
    "1 s [s]; the episode length if never settled (see 'settled')",
    "settled": "1 if the errors settled as above, else 0 (settling_time_s is then censored at the episode length)",
    "effort": "RMS over the episode of the commanded torque norm ‖τ_cmd‖ [N·m] (the paper's norm is unspecified)",
    "energy": "∫‖τ_cmd‖² dt over the episode [N²·m²·s]",
    "envelope_violation_angle": "fraction of steps with any |z1_j| ≥ ρ1(t) (ρ0 = 0.1 rad, ρ∞ = 0.03 rad, l = 1)",
    "envelope_violation_rate": "fraction of steps with any |α1_j − ω_j| ≥ ρ2(t) "
    "(ρ0 = 1 rad/s, ρ∞ = 0.03 rad/s, l = 4); α1 is the policy's own desired rate when it exposes one, "
    "else the reference body rate (see rate_reference)",
    "rate_reference": "'alpha1' (the policy's desired rates) or 'reference' "
    "(reference Euler rates mapped to body rates)",
    "return": "sum of the env's rewards over the episode",
    "terminated": "1 if the episode ended by a crash (tilt beyond the limit, body rate beyond the spin limit, or "
    "non-finite state), else 0",
    "steps": "number of control steps taken",
}
for _axis in ("roll", "pitch", "yaw"):
    COLUMN_DOCS.update(
        {
            f"step_overshoot_{_axis}_pct": f"{_axis}: overshoot beyond the new level [% of the step], mean over the "
            "episode's reference steps (NaN without steps; quad_attitude_env.step_response)",
            f"step_rise_{_axis}_s": f"{_axis}: 10–90 % rise time [s], mean over the steps that reached 90 %",
            f"step_settling_{_axis}_s": f"{_axis}: 2 % settling time [s], mean over the steps that settled within "
            "their hold",
            f"step_count_{_axis}": f"{_axis}: number of reference steps in the episode",
            f"step_unreached_{_axis}": f"{_axis}: steps whose response never reached 90 % within the hold",
            f"step_unsettled_{_axis}": f"{_axis}: steps that did not settle into the 2 % band within the hold",
        }
    )
"""Documentation of every ``episodes.csv`` column, in column order (written to summary.md and summary.json)."""

EPISODE_COLUMNS: tuple[str, ...] = tuple(COLUMN_DOCS)
"""Columns of ``episodes.csv`` in order (wall time is not among them: it would break byte-identical reruns)."""

_NOT_AGGREGATED = ("policy", "episode", "seed", "fingerprint", "settled", "rate_reference", "steps") + tuple(
    f"step_{kind}_{axis}" for kind in ("count", "unreached", "unsettled") for axis in ("roll", "pitch", "yaw")
)
"""Identity, flag and count columns the summary does not take means of (``settled`` gets a fraction instead)."""

METRIC_COLUMNS: tuple[str, ...] = tuple(c for c in EPISODE_COLUMNS if c not in _NOT_AGGREGATED)
"""Numeric per-episode metrics that the summary aggregates."""
