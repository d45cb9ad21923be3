"""Evaluate policies on identical seeds and write episodes.csv, summary.md/json, figures (and Table 2).

Examples::

    python scripts/evaluate.py                                   # built-in policies on `default`, 20 episodes
    python scripts/evaluate.py --policies ppn_pi pid ppo --scenario default --episodes 20 --out results/default
    python scripts/evaluate.py --policies ppn_pi ppn_pi_tuned pid --scenario seed --paper-table --out results/seed
    python scripts/evaluate.py --suite robustness --episodes 20 --out results/robustness   # the robustness suite
    python scripts/evaluate.py --suite stress --episodes 20 --out results/stress           # 64 combined cells

The command ``quad-attitude-evaluate`` (and ``scripts/evaluate.py``, which calls :func:`main`). The logic lives
in :mod:`quad_attitude_env.evaluation`; this module declares the options (:class:`EvaluateArgs`) and calls it.
"""

from __future__ import annotations

import dataclasses
import math
import os
import shlex
import sys
import time
from dataclasses import dataclass

import numpy as np

from agents.loading import require_sb3
from quad_attitude_env.airframes import PRESETS as AIRFRAMES
from quad_attitude_env.cli import check_writable_dir, fail, option, parse
from quad_attitude_env.evaluation import BACKENDS, BUILTIN_POLICIES
from quad_attitude_env.evaluation.outputs import OutputInUse, OutputMismatch, claim, default_out
from quad_attitude_env.evaluation.registry import check_spec
from quad_attitude_env.evaluation.robustness import SUITES
from quad_attitude_env.scenarios import SCENARIOS, make_scenario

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

With --suite robustness: a standard sweep from --scenario (default), one axis at a time (extra actuation and
sensing latency, inertia and thrust-coefficient mismatch, loss of one rotor, gusts, sensor noise, reference
bandwidth and kind), every policy on the same seeds in each cell. Writes robustness.md (leaderboard and
policy x axis x level tables: mean RMSE [95 % CI], crashes), robustness.json, robustness_<axis>.png, and each
finished cell to cells/<cell>.json as it finishes; a rerun with the same arguments loads finished cells, so a
killed suite resumes where it stopped.

With --suite stress: the nominal cell and K cells (--stress-k, default: the published list of 64) that move
every axis at once (a Latin hypercube over the robustness axes' ranges with a published seed, the reference kind
as an equal-count stratum; docs/suites.md). Writes stress.md (leaderboard and one row per cell), stress.json
(with the cell list), stress.png and cells/<cell>.json, resumable the same way. Both suites' leaderboards give
per policy the worst cell, crashes, CVaR10 and the cells worse than --reference-policy (paired CI above 0)
after a Holm-Bonferroni correction over the suite's cells, with the uncorrected count beside it.
"""


@dataclass
class EvaluateArgs:
    """The options of ``scripts/evaluate.py``."""

    policies: list[str] | None = option(
        None,
        f"policies to evaluate: built-in names ({', '.join(BUILTIN_POLICIES)}, zero) or paths to saved agents "
        "(a run directory or .zip). ppn_pi = the paper's gains, ppn_pi_tuned = retuned PPN-PI, pid = cascade "
        "PID, ppo / residual (on tuned PPN-PI) / residual_pid (on PID) = the shipped learned agents. Default: "
        "every built-in that is available on this install (learned agents only when their shipped models load)",
        metavar="POLICY",
    )
    scenario: str = option("default", "scenario preset", choices=sorted(SCENARIOS))
    airframe: str | None = option(
        None,
        f"the vehicle: a preset ({', '.join(AIRFRAMES)}) or a YAML/JSON airframe file (default: paper, Table 1); "
        "the scenario's disturbance torques scale with its torque authority",
    )
    episodes: int = option(20, "episodes per policy")
    seed_offset: int = option(0, "episode k uses reset seed SEED_OFFSET + k")
    out: str | None = option(
        None,
        "output directory, checked writable before any work. Default: follows from the configuration: "
        "results/<scenario> (results/<suite> with --suite) for the default run of every built-in policy on 20 "
        "episodes, else results/<scenario or suite>-<what differs>-<hash of the configuration>",
    )
    force: bool = option(False, "write into an --out that holds results of a different configuration")
    paper_table: bool = option(False, "also print the paper's Table 2 beside ours, write paper_table.md")
    backend: str = option(
        "vector",
        "vector: all seeds of a policy as one batch on the vector env; serial: one episode at a time (same rows)",
        choices=BACKENDS,
    )
    jobs: int = option(1, "worker processes (results do not depend on it)")
    episode_seconds: float | None = option(None, "override the scenario's episode length [s]")
    reference: dict | None = option(
        None,
        'override fields of the scenario\'s reference, as JSON, e.g. \'{"kind": "steps"}\' or \'{"kind": "chirp", '
        '"chirp_hz": [0.1, 5], "amplitude_deg": [3, 3, 3]}\' (kinds: paper, random, steps, chirp, custom)',
        metavar="JSON",
    )
    disturbances: dict | None = option(
        None,
        'override disturbance models, as JSON, e.g. \'{"latency": {"actuation_s": [0.011, 0.015]}}\' or '
        "'{\"gust\": false}'",
        metavar="JSON",
    )
    settling_band_deg: float | None = option(
        None,
        "band of the settling time [deg]: the time after which all three angle errors stay inside it "
        "(default: the paper's steady envelope rho_inf = 0.03 rad = 1.72 deg)",
    )
    plot_episode: int = option(0, "episode shown in Figures 2-6")
    no_plots: bool = option(False, "skip the figures")
    n_boot: int = option(2000, "bootstrap resamples")
    stochastic: bool = option(False, "sample actions from learned policies (default: deterministic)")
    quiet: bool = option(False, "no progress bar and no summary printout")
    suite: str | None = option(
        None, "run a standard sweep from --scenario instead of one scenario (backend: vector)", choices=sorted(SUITES)
    )
    reference_policy: str = option(
        "pid",
        "the policy every other one is compared with, paired per seed, in summary.md and the suites' tables "
        "(summary.json keeps every pair; skipped if not evaluated)",
    )
    stress_k: int = option(64, "with --suite stress: number of combined cells (64: the published list)")
    margins: bool = option(
        False,
        "also measure every policy's margins by both methods (linear along trajectories; the loop transfer "
        "measured by injection at the actuator; the delay tolerance under extra actuation latency, validation "
        "seeds 10000+): margins.json, margins.md, bode_/nyquist_<policy>.png, margins_tradeoff.png. The summary "
        "always has the linear margins at hover",
    )


def _overrides(a: EvaluateArgs) -> dict:
    """The scenario overrides given on the command line."""
    given = {"episode_seconds": a.episode_seconds, "reference": a.reference, "disturbances": a.disturbances,
             "airframe": a.airframe}  # fmt: skip
    return {key: value for key, value in given.items() if value is not None}


def _checks(a: EvaluateArgs) -> None:
    for flag, value in (("--episodes", a.episodes), ("--jobs", a.jobs), ("--n-boot", a.n_boot),
                        ("--stress-k", a.stress_k)):  # fmt: skip
        if value < 1:
            raise ValueError(f"{flag} must be >= 1, got {value}")
    if not 0 <= a.plot_episode < a.episodes:
        raise ValueError(f"--plot-episode must be in 0..{a.episodes - 1}, got {a.plot_episode}")
    for name in a.policies or ():
        check_spec(name)
        require_sb3(name, command=True)  # a saved SB3 model without plain weights beside it needs [train]
    if a.suite and set(_overrides(a)) - {"airframe"}:
        raise ValueError("--episode-seconds, --reference and --disturbances do not apply to --suite")
    make_scenario(a.scenario, **_overrides(a))  # a bad override fails here, naming the field
    default_run = configuration(dataclasses.replace(EvaluateArgs(), scenario=a.scenario, suite=a.suite))
    a.out = a.out or default_out(os.path.join("results", a.suite or a.scenario), configuration(a), default_run)
    check_writable_dir(a.out)


RESULT_FIELDS = ("policies", "scenario", "airframe", "episodes", "seed_offset", "episode_seconds", "reference",
                 "disturbances", "settling_band_deg", "n_boot", "stochastic", "suite", "reference_policy",
                 "paper_table", "plot_episode", "no_plots", "margins")  # fmt: skip
"""The options that decide what ``--out`` holds (not: --out, --force, --backend, --jobs, --quiet)."""

def configuration(a: EvaluateArgs) -> dict:
    """What decides the results of a run: its options of :data:`RESULT_FIELDS` (with ``--suite stress``, also
    ``--stress-k``), without those left at None/False (so a default stays a default)."""
    config = {k: getattr(a, k) for k in RESULT_FIELDS if getattr(a, k) not in (None, False)}
    if a.suite == "stress":
        config["stress_k"] = a.stress_k
    config = {k: v for k, v in config.items() if k != "scenario"}
    return {"command": "evaluate", "scenario": a.scenario, **config}


def main(argv: list[str] | None = None) -> int:
    args = parse(EvaluateArgs, argv, DESCRIPTION, prog="evaluate.py", checks=[_checks])
    from quad_attitude_env import evaluation as E

    skipped: dict[str, str] = {}
    policies = args.policies or E.available_policies(skipped)
    for name, why in skipped.items():
        print(f"note: built-in policy {name!r} not available, skipped ({why})", file=sys.stderr)
    if not policies:
        raise SystemExit("evaluate.py: error: no policies available (controllers/agents not installed?)")
    full_argv = ["scripts/evaluate.py", *(sys.argv[1:] if argv is None else argv)]
    try:
        with claim(args.out, shlex.join(full_argv), config=configuration(args), force=args.force):
            if args.suite:
                return run_suite(args, list(policies))
            return run_scenario(args, list(policies), full_argv)
    except (OutputInUse, OutputMismatch) as exc:
        fail(str(exc), "evaluate.py")


def run_scenario(args: EvaluateArgs, policies: list[str], full_argv: list[str]) -> int:
    """One scenario: evaluate, then write ``episodes.csv``, the summary and the figures into ``--out``."""
    from quad_attitude_env import evaluation as E
    from quad_attitude_env.evaluation import reports as R

    overrides = _overrides(args)
    start = time.perf_counter()
    try:
        results = E.evaluate(
            list(policies),
            args.scenario,
            seeds=range(args.seed_offset, args.seed_offset + args.episodes),
            deterministic=not args.stochastic,
            backend=args.backend,
            jobs=args.jobs,
            progress=not args.quiet,
            keep_trajectories=not args.no_plots,
            margins=True,
            **({} if args.settling_band_deg is None else {"settling_band": math.radians(args.settling_band_deg)}),
            **overrides,
        )
    except (ValueError, E.PolicyError) as exc:
        raise SystemExit(f"evaluate.py: error: {exc}") from exc
    extra = {}
    if args.margins:
        from quad_attitude_env.env import QuadAttitudeEnv
        from quad_attitude_env.evaluation import margins as MG
        from quad_attitude_env.evaluation.margin_figures import write_margins

        env = QuadAttitudeEnv(args.scenario, **overrides)
        objects = {n: E.make_policy(n, env) for n in policies}
        study = MG.full_margins(objects, env, results.seeds[: MG.OPERATING_POINT_EPISODES],
                                correlation_policies=[n for n in MG.CORRELATION_POLICIES if n in objects] or None)
        rmse = {n: float(np.mean(results.column("rmse_mean_deg", n))) for n in policies}
        extra = write_margins(study, args.out, rmse, plots=not args.no_plots, reference=args.reference_policy)
    summary = R.summarize(results, n_boot=args.n_boot, reference=args.reference_policy)
    paths = R.write_outputs(
        results,
        args.out,
        with_paper_table=args.paper_table,
        plots=not args.no_plots,
        plot_episode=args.plot_episode,
        argv=full_argv,
        jobs=args.jobs,
        n_boot=args.n_boot,
        summary=summary,
    )
    if args.paper_table:
        print(R.paper_table(results, summary))
    if not args.quiet:
        print(R.short_summary(results, summary))
        print(f"wrote {len(paths) + len(extra)} files to {args.out} in {time.perf_counter() - start:.1f} s")
    return 0


def run_suite(args: EvaluateArgs, policies: list[str]) -> int:
    """``--suite``: run (or resume) the sweep, then write its tables, JSON and figures into ``--out``."""
    from quad_attitude_env.evaluation import PolicyError
    from quad_attitude_env.evaluation import robustness as S

    suite = S.stress_suite(args.stress_k) if args.suite == "stress" else S.SUITES[args.suite]
    seeds = list(range(args.seed_offset, args.seed_offset + args.episodes))
    reference = args.reference_policy if args.reference_policy in policies else None
    start = time.perf_counter()
    try:
        base = args.scenario if args.airframe is None else make_scenario(args.scenario, airframe=args.airframe)
        done = S.run_suite(policies, args.out, base=base, axes=suite.axes, seeds=seeds,
                           progress=not args.quiet, combinations=suite.combinations, jobs=args.jobs)  # fmt: skip
    except (ValueError, PolicyError) as exc:
        raise SystemExit(f"evaluate.py: error: {exc}") from exc
    config = S.suite_configuration(policies, args.scenario, seeds, "vector")
    if args.airframe is not None:
        config["airframe"] = args.airframe
    if suite.combinations:
        config["stress"] = {"version": S.STRESS_VERSION, "seed": S.STRESS_SEED, "k": args.stress_k,
                            "digest": S.list_digest(suite.combinations)}  # fmt: skip
    paths = S.write_suite(
        done, args.out, policies, suite.axes, episodes=args.episodes, reference=reference, configuration=config,
        plots=not args.no_plots, n_boot=args.n_boot, combinations=suite.combinations,
    )  # fmt: skip
    if not args.quiet:
        cached = sum(c["cached"] for c in done.values())
        print(S.leaderboard_markdown(S.aggregate(done, policies, suite.axes, reference, n_boot=args.n_boot)))
        print(
            f"{len(done)} cells ({cached} loaded from {args.out}/cells), wrote {len(paths)} files "
            f"in {time.perf_counter() - start:.1f} s"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
