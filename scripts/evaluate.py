#!/usr/bin/env python
"""Evaluate policies on identical seeds and write episodes.csv, summary.md/json, figures (and Table 2).

Examples::

    python scripts/evaluate.py                                   # built-in policies on `default`, 20 episodes
    python scripts/evaluate.py --policies ppn_pi pid ppo --scenario default --episodes 20 --out results/default
    python scripts/evaluate.py --policies ppn_pi ppn_pi_tuned pid --scenario seed --paper-table --out results/seed

The logic lives in :mod:`quad_attitude_env.evaluation` (the rollout loop; it re-exports the policy names of
:mod:`quad_attitude_env.policies` and the summaries/files of :mod:`quad_attitude_env.reports`); this file only
parses arguments.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

DESCRIPTION = """\
Evaluate policies on identical seeds: episode k of every policy is reset with seed (seed-offset + k), so every
policy sees the same reference, initial state, plant draw, disturbance and sensor noise (checked by the
`fingerprint` column). Writes into OUT (each file atomically: temp file + rename):

  episodes.csv      one row per policy x episode: tracking RMSE / max-abs error per axis [deg], settling time [s],
                    control effort (RMS commanded torque norm [N·m]) and energy, fraction of time outside the
                    paper's prescribed envelopes (angles; rates vs the policy's α1 or the reference body rates),
                    return, crash flag. No wall times, so reruns with the same arguments are byte-identical.
  summary.md/.json  per policy mean and IQM with 95 % bootstrap intervals (fixed bootstrap seed), paired
                    per-seed differences between policies with bootstrap intervals, the exact configuration
                    (version, git commit, scenario, controller parameters, agent paths) and wall times.
  fig2..fig6_*.png  the paper's Figures 2-6 for one episode, all policies overlaid; metrics.png: per-episode
                    box/strip plots of every metric.
  paper_table.md    with --paper-table: the paper's Table 2 beside our measured means.
"""


def build_parser() -> argparse.ArgumentParser:
    from quad_attitude_env.evaluation import BUILTIN_POLICIES
    from quad_attitude_env.scenarios import SCENARIOS

    p = argparse.ArgumentParser(
        prog="evaluate.py", description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument(
        "--policies",
        nargs="+",
        metavar="POLICY",
        default=None,
        help=f"policies to evaluate: built-in names ({', '.join(BUILTIN_POLICIES)}) or paths to saved agents "
        "(a run directory or .zip). ppn_pi = the paper's gains, ppn_pi_tuned = retuned PPN-PI, pid = cascade "
        "PID, ppo / residual (on tuned PPN-PI) / residual_pid (on PID) = the shipped learned agents. Default: "
        "every built-in that is available on this install (learned agents only when their shipped models load).",
    )
    p.add_argument(
        "--scenario", default="default", choices=sorted(SCENARIOS), help="scenario preset (default: %(default)s)"
    )
    p.add_argument("--episodes", type=int, default=20, help="episodes per policy (default: %(default)s)")
    p.add_argument(
        "--seed-offset", type=int, default=0, help="episode k uses reset seed SEED_OFFSET + k (default: %(default)s)"
    )
    p.add_argument("--out", default=None, help="output directory (default: results/<scenario>)")
    p.add_argument(
        "--paper-table", action="store_true", help="also print the paper's Table 2 beside ours, write paper_table.md"
    )
    p.add_argument(
        "--jobs",
        type=int,
        default=1,
        help="worker processes for episodes (default: %(default)s: on the shared 2-core dev machine 2 processes "
        "did not pay, 60 default episodes took 9-12 s either way). Results do not depend on it.",
    )
    p.add_argument(
        "--episode-seconds", type=float, default=None, help="override the scenario's episode length [s] (smoke tests)"
    )
    p.add_argument(
        "--settling-band-deg",
        type=float,
        default=None,
        help="band of the settling time [deg]: the time after which all three angle errors stay inside it "
        "(default: the paper's steady envelope rho_inf = 0.03 rad = 1.72 deg)",
    )
    p.add_argument("--plot-episode", type=int, default=0, help="episode shown in Figures 2-6 (default: %(default)s)")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    p.add_argument("--n-boot", type=int, default=2000, help="bootstrap resamples (default: %(default)s)")
    p.add_argument(
        "--stochastic", action="store_true", help="sample actions from learned policies (default: deterministic)"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar and no summary printout")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from quad_attitude_env import evaluation as E

    if args.episodes < 1:
        raise SystemExit("--episodes must be >= 1")
    if args.jobs < 1:
        raise SystemExit("--jobs must be >= 1")
    skipped: dict[str, str] = {}
    policies = args.policies or E.available_policies(skipped)
    for name, why in skipped.items():
        print(f"note: built-in policy {name!r} not available, skipped ({why})", file=sys.stderr)
    if not policies:
        raise SystemExit("no policies available (controllers/agents not installed?)")
    out = args.out or os.path.join("results", args.scenario)
    overrides = {} if args.episode_seconds is None else {"episode_seconds": args.episode_seconds}
    start = time.perf_counter()
    try:
        results = E.evaluate(
            list(policies),
            args.scenario,
            seeds=range(args.seed_offset, args.seed_offset + args.episodes),
            deterministic=not args.stochastic,
            jobs=args.jobs,
            progress=not args.quiet,
            keep_trajectories=not args.no_plots,
            **({} if args.settling_band_deg is None else {"settling_band": math.radians(args.settling_band_deg)}),
            **overrides,
        )
    except (ValueError, E.PolicyError) as exc:
        raise SystemExit(f"error: {exc}") from exc
    full_argv = ["scripts/evaluate.py", *(sys.argv[1:] if argv is None else argv)]
    summary = E.summarize(results, n_boot=args.n_boot)
    paths = E.write_outputs(
        results,
        out,
        with_paper_table=args.paper_table,
        plots=not args.no_plots,
        plot_episode=args.plot_episode,
        argv=full_argv,
        jobs=args.jobs,
        n_boot=args.n_boot,
        summary=summary,
    )
    if args.paper_table:
        print(E.paper_table(results, summary))
    if not args.quiet:
        print(E.short_summary(results, summary))
        print(f"wrote {len(paths)} files to {out} in {time.perf_counter() - start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
