"""Tune the cascade PID or the PPN-PI cascade on Optuna with margin constraints, from one process to many machines.

The method (search space, samplers, constraints, objective) is :mod:`controllers.tuning`; this script is its
command line. Why PPN-PI searches more than its 4 gains (measured with the former CEM tuner, same budget each):
on the paper's envelopes (ρ∞ = 0.03 rad, 0.03 rad/s) every episode of ``default`` crashes for every candidate
(beyond |Υ| ≈ 1 the quintic Γ turns the law into bang-bang, a yaw limit cycle behind the 30 ms rotor lag);
adding one scale per loop envelope leaves 2 of 20 evaluation episodes crashing (yaw runaway); the Υ clip
``upsilon_max`` removes the crashes.

The command ``quad-attitude-tune`` and ``scripts/tune_controllers.py`` (both call :func:`main`). Usage::

    # one process; storage defaults to an SQLite file in --out
    .venv/bin/python scripts/tune_controllers.py --controller pid --n-trials 200 --episodes 16 --out runs/tune-pid
    # many processes or machines: the same command with one PostgreSQL URL (give each worker its own --seed);
    # --total-trials is the study's target over every worker: a killed worker's trials run again, and a rerun
    # of the same command stops at exactly 200 COMPLETE trials
    .venv/bin/python scripts/tune_controllers.py --controller pid --storage postgresql://user@host/db \\
        --study-name pid-robust --n-trials 100 --total-trials 200 --seed 1 --out runs/tune-pid
    # the best feasible trial as runs/tune-pid/tuned_gains.json (the shipped gains with entry pid_tuned replaced,
    # with its provenance); add --install to also replace controllers/tuned_gains.json
    .venv/bin/python scripts/tune_controllers.py --export --out runs/tune-pid
    # the robust/nominal trade-off of every preset: margins, RMSE on seeds 0..19 with +0/+10/+20 ms actuation delay
    .venv/bin/python scripts/tune_controllers.py --trade-off --episodes 20 --out runs/trade-off
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from controllers.base import TUNED_GAINS_PATH
from controllers.tuning import (  # the names a command line lists: no Optuna (that comes lazily, with the study)
    CRITERIA,
    EXPORT_BACK_OFF,
    GRACE_PERIOD_S,
    HEARTBEAT_INTERVAL_S,
    SAMPLERS,
    SPACES,
    STARTS,
    TUNING_SEED_BASE,
)
from quad_attitude_env.evaluation.outputs import OutputInUse, OutputMismatch, claim, default_out
from quad_attitude_env.evaluation.reports import margins_markdown
from quad_attitude_env.extras import require_extra
from quad_attitude_env.provenance import atomic_write
from quad_attitude_env.scenarios import SCENARIOS
from quad_attitude_env.serialization import json_dumps

if TYPE_CHECKING:
    import optuna

    from controllers.tuning import TuningConfig


@dataclass
class Args:
    controller: str = field(default="pid", metadata={"help": "Controller to tune."})
    storage: str = field(
        default="",
        metadata={"help": "Optuna storage URL (sqlite:///… or postgresql://…); default: sqlite:///<out>/optuna.db."},
    )
    study_name: str = field(
        default="", metadata={"help": "Study name; default <controller>-<criterion>-<scenario>-<sampler>."}
    )
    n_trials: int = field(
        default=200, metadata={"help": "Trials this process runs (every worker of a study adds its own)."}
    )
    total_trials: int = field(
        default=0,
        metadata={
            "help": "Target of the whole study: stop once it has this many COMPLETE trials over every worker "
            "(0: no target). A rerun after a kill then finishes exactly this many."
        },
    )
    heartbeat_interval: int = field(
        default=HEARTBEAT_INTERVAL_S, metadata={"help": "Seconds between heartbeats of the trials in flight."}
    )
    grace_period: int = field(
        default=GRACE_PERIOD_S,
        metadata={"help": "Seconds without heartbeat after which a RUNNING trial fails and runs again."},
    )
    episodes: int = field(
        default=6,
        metadata={"help": "Tuning episodes per trial and cell (seeds seed_base … seed_base + episodes − 1)."},
    )
    episode_seconds: float = field(default=10.0, metadata={"help": "Length of a tuning episode [s]."})
    criterion: str = field(
        default="simulation",
        metadata={"help": "What a trial measures: the simulation criterion (controllers.tuning.TUNING_CELLS; the "
                  "shipped *_tuned presets: --prefilter --start margins) or linear margins (the *_margins presets: "
                  "--seed-base 10000 --episodes 16 --episode-seconds 10)."},
    )  # fmt: skip
    k: float = field(
        default=3.0, metadata={"help": "Simulation criterion: RMSE bound in plant-perturbing cells, x nominal."}
    )
    start: str = field(
        default="default",
        metadata={"help": "Centre of the search: the space's start gains, or the controller's margin-tuned set "
                  "(entry <controller>_margins of controllers/tuned_gains.json)."},
    )  # fmt: skip
    prefilter: bool = field(
        default=False,
        metadata={"help": "Simulation criterion: reject a closed-loop-unstable linearization before rolling out."},
    )
    out: Path | None = field(
        default=None,
        metadata={"help": "Output directory (the default SQLite storage lives here). Default: follows from the "
                  "configuration: runs/tune for the default study, else runs/tune-<what differs>-<hash>; "
                  "runs/trade-off... for --trade-off."},
    )  # fmt: skip
    force: bool = field(
        default=False, metadata={"help": "Write into an --out that holds results of a different configuration."}
    )
    sampler: str = field(default="cmaes", metadata={"help": "Optuna sampler."})
    seed: int = field(default=0, metadata={"help": "Sampler seed (give each worker of one study its own)."})
    scenario: str = field(default="default", metadata={"help": "Tuning scenario."})
    airframe: str = field(
        default="paper",
        metadata={"help": "The vehicle: an airframe preset (quad_attitude_env.airframes) or a YAML/JSON file; "
                  "--export writes its gains under airframes.<name> of the gains file."},
    )  # fmt: skip
    seed_base: int = field(
        default=TUNING_SEED_BASE,
        metadata={"help": "First tuning seed (evaluation 0..19, validation 10000+, held-out 20000+)."},
    )
    batch: int = field(default=8, metadata={"help": "Trials asked together and rolled out as one batch."})
    export: bool = field(
        default=False,
        metadata={"help": "Instead of tuning: write the study's best feasible trial as OUT/tuned_gains.json (the "
                  "shipped gains file with that entry replaced); the shipped file is untouched unless --install."},
    )  # fmt: skip
    install: bool = field(
        default=False,
        metadata={"help": f"With --export: also replace the shipped {TUNED_GAINS_PATH.name} "
                  "(controllers/tuned_gains.json) with it."},
    )  # fmt: skip
    preset: str = field(default="tuned", metadata={"help": "Entry written by --export: <controller>_<preset>."})
    candidates: int = field(
        default=16,
        metadata={"help": "With --export under the simulation criterion: the best feasible trials scored again on "
                  "selection seeds 10000+, this many at a time down the ranking until one is feasible there; the best "
                  "feasible there is exported (1: the best tuning trial)."},
    )  # fmt: skip
    back_off: float = field(
        default=EXPORT_BACK_OFF,
        metadata={"help": "With --export under the simulation criterion: candidates must keep their RMSE ratios "
                  "within back_off x k on the tuning and the selection seeds (1: no back-off); the held-out "
                  "check uses k."},
    )  # fmt: skip
    selection_episodes: int = field(
        default=64,
        metadata={"help": "With --export under the simulation criterion: selection episodes (seeds 10000+) per "
                  "candidate; the held-out check uses 16 (seeds 20000+)."},
    )  # fmt: skip
    convergence: bool = field(
        default=False,
        metadata={"help": "Instead of tuning: write convergence.csv/.png (best feasible value vs trial) of the "
                  "study to --out."},
    )  # fmt: skip
    trade_off: bool = field(
        default=False,
        metadata={
            "help": "Instead of tuning: margins of every preset and its RMSE on --scenario (seeds 0 … episodes − 1) "
            "with the preset's actuation latency shifted by +0/+10/+20 ms; writes trade_off.md/.json to --out."
        },
    )


CHOICES = {
    "controller": sorted(SPACES),
    "sampler": list(SAMPLERS),
    "scenario": sorted(SCENARIOS),
    "criterion": list(CRITERIA),
    "start": list(STARTS),
}


def parse_args(argv=None) -> Args:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    for f in dataclasses.fields(Args):
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        flag = f"--{f.name.replace('_', '-')}"
        doc = f.metadata["help"]
        if isinstance(default, bool):
            parser.add_argument(flag, action="store_true", help=doc)
        else:
            kind = Path if isinstance(default, Path) or f.name == "out" else type(default)
            parser.add_argument(flag, type=kind, default=default, choices=CHOICES.get(f.name), help=doc)
    args = Args(**vars(parser.parse_args(argv)))
    counts = ("n_trials", "episodes", "batch", "heartbeat_interval", "candidates", "selection_episodes")
    if any(getattr(args, name) < 1 for name in counts):
        parser.error(f"{', '.join('--' + n.replace('_', '-') for n in counts)} must be >= 1")
    if args.total_trials < 0:
        parser.error(f"--total-trials must be >= 0, got {args.total_trials}")
    if args.grace_period <= args.heartbeat_interval:
        parser.error(f"--grace-period must be > --heartbeat-interval ({args.heartbeat_interval}), "
                     f"got {args.grace_period}")
    if not args.episode_seconds > 0 or not args.k >= 1:
        parser.error("--episode-seconds must be > 0 and --k >= 1")
    if not 0 < args.back_off <= 1:
        parser.error(f"--back-off must be in (0, 1], got {args.back_off}")
    if args.install and not args.export:
        parser.error("--install goes with --export (it installs the exported gains)")
    if args.out is None:
        base, config, defaults = _out_configuration(args)
        args.out = Path(default_out(base, config, defaults))
    return args


def _tuning_config(args: Args) -> TuningConfig:
    from controllers.tuning import TuningConfig

    return TuningConfig(
        controller=args.controller, scenario=args.scenario, episodes=args.episodes, seed_base=args.seed_base,
        episode_seconds=args.episode_seconds, sampler=args.sampler, criterion=args.criterion, k=args.k,
        prefilter=args.prefilter, start=args.start,
        airframe="paper" if _airframe_name(args.airframe) == "paper" else args.airframe,
    )  # fmt: skip


def _airframe_name(value: str) -> str:
    """The airframe's name (a file's own name), after checking it loads (one line naming the field if not)."""
    from quad_attitude_env.airframes import load_airframe

    try:
        return load_airframe(value).name
    except ValueError as exc:
        sys.exit(f"tune_controllers.py: error: {exc}")


def _study_name(args: Args) -> str:
    airframe = "" if args.airframe == "paper" else f"-{_airframe_name(args.airframe)}"
    return args.study_name or f"{args.controller}-{args.criterion}-{args.scenario}-{args.sampler}{airframe}"


def study_configuration(config: TuningConfig, study_name: str) -> dict:
    """What a tuning ``--out`` holds: one study (its name and objective). Its export and convergence files
    belong to it."""
    return {"command": "tune", "study": study_name, **config.to_dict()}


def _out_configuration(args: Args) -> tuple[str, dict, dict]:
    """(default directory, configuration, the default run's configuration) of this invocation's --out."""
    if args.trade_off:
        return "runs/trade-off", trade_off_configuration(args), trade_off_configuration(Args())
    defaults = Args()
    return ("runs/tune", study_configuration(_tuning_config(args), _study_name(args)),
            study_configuration(_tuning_config(defaults), _study_name(defaults)))  # fmt: skip


def trade_off_configuration(args: Args) -> dict:
    return {"command": "trade-off", "scenario": args.scenario, "episodes": args.episodes}


def trade_off_policies() -> dict[str, Any]:
    """Every preset of every registered law (:mod:`controllers.laws`): its built-in policy name, or
    ``(law name, preset)`` for a preset that has no built-in name (``<law>_<preset>``)."""
    from controllers.laws import LAWS

    out: dict[str, Any] = {}
    for law in LAWS.values():
        named = {preset: name for name, preset in law.policies.items()}
        for preset in (*law.policies.values(), *(p for p in law.presets if p not in named)):
            out[named.get(preset, f"{law.name}_{preset}")] = named.get(preset, (law.name, preset))
    return out


EXTRA_ACTUATION_S = (0.0, 0.010, 0.020)


def trade_off(scenario: str, episodes: int) -> tuple[str, dict]:
    """Margins (nominal latency) and mean RMSE [deg] / crashes on seeds 0 … episodes − 1 of every preset of
    :func:`trade_off_policies`, with the scenario's actuation latency (a range) shifted by each
    :data:`EXTRA_ACTUATION_S`. Returns (Markdown, data)."""
    from controllers.laws import law_named
    from quad_attitude_env.env import QuadAttitudeEnv
    from quad_attitude_env.evaluation import evaluate

    env = QuadAttitudeEnv(scenario)
    latency = env.scenario.disturbances.latency
    base = latency.actuation_s if isinstance(latency.actuation_s, tuple) else (latency.actuation_s,) * 2
    policies = {
        name: spec if isinstance(spec, str) else law_named(spec[0]).build(env, spec[1])
        for name, spec in trade_off_policies().items()
    }
    runs = {}
    for extra in EXTRA_ACTUATION_S:
        shifted = {"latency": {"actuation_s": (base[0] + extra, base[1] + extra)}}
        res = evaluate(policies, scenario, range(episodes), backend="vector", disturbances=shifted)
        runs[extra] = {
            n: {
                "rmse_mean_deg": float(np.mean(res.column("rmse_mean_deg", n))),
                "crashes": int(np.sum(res.column("terminated", n))),
            }
            for n in policies
        }
    from quad_attitude_env.evaluation import make_policy
    from quad_attitude_env.evaluation.margins import OPERATING_POINT_EPISODES, linear_margins_of

    resolved = {n: make_policy(p, env) if isinstance(p, str) else p for n, p in policies.items()}
    margins = linear_margins_of(resolved, env, range(OPERATING_POINT_EPISODES))
    lines = [
        f"Margins on `{scenario}` (nominal latency {1e3 * margins['nominal_latency_s']:.3g} ms; min over the axes) and "
        f"mean RMSE [deg] over seeds 0..{episodes - 1} with the actuation latency {base[0] * 1e3:g}-{base[1] * 1e3:g} "
        "ms shifted by +0/+10/+20 ms (crashes in parentheses)",
        "",
        "| preset | PM [°] | GM [dB] | DM [ms] | RMSE | +10 ms | +20 ms |",
        "|---|---|---|---|---|---|---|",
    ]
    for n in policies:
        m = margins["policies"][n]
        worst = {k: min(a[k] for a in m.values()) for k in ("phase_margin_deg", "gain_margin_db", "delay_margin_s")}
        stable = all(a["closed_loop_stable"] for a in m.values())
        cells = [f"{runs[e][n]['rmse_mean_deg']:.3f} ({runs[e][n]['crashes']})" for e in EXTRA_ACTUATION_S]
        lines.append(
            f"| `{n}` | {worst['phase_margin_deg']:.1f} | {worst['gain_margin_db']:.1f} | "
            f"{1e3 * worst['delay_margin_s']:.1f}{'' if stable else ' (unstable)'} | " + " | ".join(cells) + " |"
        )
    lines += ["", *margins_markdown(margins)]
    return "\n".join(lines) + "\n", {"margins": margins, "rmse": {str(e): r for e, r in runs.items()}}


def write_convergence(history: dict, title: str, out: Path) -> None:
    """``convergence.csv`` (trial number, value, best feasible so far) and ``convergence.png`` (the best feasible
    value against the trial, the last quarter shaded) in ``out``, each written atomically."""
    from quad_attitude_env.evaluation.plots import _plt, _png
    from quad_attitude_env.provenance import atomic_write

    rows = history["trials"]
    csv = "number,value,best_feasible\n" + "".join(
        f"{r['number']},{r['value']:.6g},{r['best_feasible']:.6g}\n" for r in rows
    )
    atomic_write(out / "convergence.csv", csv)
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    x = np.arange(1, len(rows) + 1)
    ax.plot(x, [r["best_feasible"] for r in rows], "-", lw=1.8, label="best feasible")
    feasible = [(i + 1, r["value"]) for i, r in enumerate(rows) if r["value"] < 1000]
    if feasible:
        ax.plot(*zip(*feasible), ".", ms=2, alpha=0.4, label="feasible trials")
    ax.axvspan(0.75 * len(rows), len(rows), color="0.9", zorder=0, label="last quarter")
    ax.set_yscale("log")
    ax.set_xlabel("trial")
    ax.set_ylabel("objective [deg]")
    change = history["last_quarter_change"]
    ax.set_title(f"{title}: {history['feasible']} feasible of {len(rows)}, last-quarter change {100 * change:.2f} %",
                 fontsize=9)  # fmt: skip
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    atomic_write(out / "convergence.png", _png(fig))


def main(argv=None) -> int:
    if not {"-h", "--help"} & set(sys.argv[1:] if argv is None else argv):
        require_extra("tune", "tuning", command=True)
    args = parse_args(argv)
    import optuna

    from controllers.tuning import TuningConfig

    config = _tuning_config(args)
    storage = args.storage or f"sqlite:///{(args.out / 'optuna.db').resolve()}"
    study_name = _study_name(args)
    try:
        if args.export or args.convergence:
            if study_name not in optuna.get_all_study_names(storage):
                sys.exit(f"tune_controllers.py: error: no study {study_name!r} in {storage}; studies: "
                         f"{optuna.get_all_study_names(storage)}")  # fmt: skip
            study = optuna.load_study(storage=storage, study_name=study_name)
            recorded = TuningConfig.from_dict(json.loads(study.user_attrs["config"]))
            with claim(args.out, config=study_configuration(recorded, study_name), force=args.force):
                return export(args, storage, study_name) if args.export else convergence_files(args, study)
        if args.trade_off:
            with claim(args.out, config=trade_off_configuration(args), force=args.force):
                text, data = trade_off(args.scenario, args.episodes)
                atomic_write(args.out / "trade_off.md", text)
                atomic_write(args.out / "trade_off.json", json_dumps(data, indent=1) + "\n")
            print(text)
            return 0
        # the SQLite file lives in --out; with a shared --storage, many workers write one study and no --out
        hold = claim(args.out, config=study_configuration(config, study_name), force=args.force)
        with hold if not args.storage else contextlib.nullcontext():
            tune(args, config, storage, study_name)
    except (OutputInUse, OutputMismatch) as e:
        sys.exit(f"tune_controllers.py: error: {e}")
    return 0


def export(args: Args, storage: str, study_name: str) -> int:
    """``--export``: ``OUT/tuned_gains.json`` = the shipped gains file with the study's best feasible trial as
    entry ``<controller>_<preset>``; with ``--install`` the shipped file is replaced by it."""
    from controllers.tuning import export_best

    gains = args.out / TUNED_GAINS_PATH.name
    if not gains.exists() and TUNED_GAINS_PATH.exists():
        atomic_write(gains, TUNED_GAINS_PATH.read_text())  # start from the shipped entries
    try:
        entry = export_best(storage, study_name, out=gains, preset=args.preset, candidates=args.candidates,
                            back_off=args.back_off, selection_episodes=args.selection_episodes)
    except ValueError as e:
        sys.exit(f"tune_controllers.py: error: {e}")
    name = f"{entry['config']['controller']}_{args.preset}"
    print(json.dumps({k: entry[k] for k in ("trials", "objective", "margins")}, indent=1))
    print(f"wrote {gains} entry {name}")
    if args.install:
        atomic_write(TUNED_GAINS_PATH, gains.read_text())
        print(f"installed {gains} as {TUNED_GAINS_PATH} (entry {name})")
    else:
        print(f"the shipped {TUNED_GAINS_PATH} is unchanged; add --install to replace it with this file")
    return 0


def convergence_files(args: Args, study: optuna.Study) -> int:
    """``--convergence``: ``OUT/convergence.csv``/``.png`` of the study."""
    from controllers.tuning import convergence

    history = convergence(study)
    if not history["trials"]:
        sys.exit(f"tune_controllers.py: error: study {study.study_name!r} has no complete trial")
    write_convergence(history, study.study_name, args.out)
    best = history["trials"][-1]["best_feasible"]
    print(f"{study.study_name}: {history['n']} trials, {history['feasible']} feasible, "
          + (f"best feasible {best:.4f}" if np.isfinite(best) else "no feasible trial")
          + f", change over the last quarter {100 * history['last_quarter_change']:.2f} %; "
          f"wrote {args.out}/convergence.csv/.png")  # fmt: skip
    return 0


def tune(args: Args, config: TuningConfig, storage: str, study_name: str) -> None:
    """Open (or join, or repair) the study and run this worker's trials."""
    import optuna

    from controllers.tuning import make_storage, open_study, run_trials

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        heartbeat = {"heartbeat_interval": args.heartbeat_interval, "grace_period": args.grace_period}
        study = open_study(make_storage(storage, **heartbeat), study_name, config, seed=args.seed)
    except ValueError as e:
        sys.exit(f"tune_controllers.py: error: {e}")
    run_trials(
        study, config, args.n_trials, batch=args.batch, log=lambda msg: print(msg, flush=True),
        total_trials=args.total_trials or None,
    )  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())
