"""Export policies as C99, ONNX or plain weights; verify the C in closed loop; size it for a Cortex-M4F: the command
``quad-attitude-export`` and ``scripts/export.py`` (both call :func:`main`).

Examples::

    python scripts/export.py --policy pid --format c          # exports/c-pid-<hash>/pid.c, pid.h
    python scripts/export.py --policy ppo --format onnx --out exports/ppo-onnx
    python scripts/export.py --policy all --format npz        # every learned policy, exports/npz-ppo+residual+...
    python scripts/export.py --ship                                            # npz beside the shipped zips
    python scripts/export.py --policy all --verify --seeds 20                  # the parity table
    python scripts/export.py --policy all --measure                            # the size and instruction table

See docs/export.md. The machinery lives in :mod:`agents.export`; this file resolves names through the registry.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from agents.loading import SB3_MODULES, require_sb3
from quad_attitude_env.cli import check_writable_dir, fail, option, parse
from quad_attitude_env.evaluation.outputs import OutputInUse, OutputMismatch, claim, default_out
from quad_attitude_env.evaluation.registry import BUILTIN_POLICIES, CONTROLLER_POLICIES, LEARNED_POLICIES
from quad_attitude_env.extras import require_extra
from quad_attitude_env.scenarios import REPORT_SCENARIOS

FORMATS = ("c", "onnx", "npz")
SCENARIOS = REPORT_SCENARIOS

DESCRIPTION = """\
Write a policy in one format (--format with --out), or check it (--verify: the C against the Python policy in
closed loop on --scenarios x seeds 0..SEEDS-1, the Python run's observations replayed through the C and, for
learned policies, through the ONNX graph; prints the parity table), or size it (--measure: Cortex-M4F flash,
RAM, instructions per qa_step under QEMU, and microseconds per step on this CPU next to Python predict).
--policy all means every policy the registry lists (for npz/onnx: the learned ones). --ship writes the plain
weights of the shipped agents beside their zips in agents/pretrained/, which load_agent then loads without torch.
"""


@dataclass
class ExportArgs:
    policy: list[str] | None = option(
        None,
        f"policy names ({', '.join(BUILTIN_POLICIES)}), paths to saved agents, or all",
        metavar="NAME|PATH",
    )
    format: str | None = option(None, "what to write into --out", choices=FORMATS)
    airframe: str | None = option(
        None,
        "the vehicle the exported policy flies (an airframe preset or a YAML/JSON file): controllers take its "
        "tuned gains and its torque scale, and the C header names it and defines QA_TORQUE_SCALE_* [N·m]",
    )
    out: str | None = option(
        None,
        "output directory (checked writable before any work); default with --format: exports/<format>-<policies>-"
        "<hash of the configuration>. One --out gathers any policies, formats and checks (each policy's files are "
        "named after it); an --out of another command or another --airframe is refused (see --force)",
    )
    force: bool = option(
        False, "write into an --out that another command or an export for another --airframe wrote (refused without)"
    )
    verify: bool = option(False, "closed-loop parity of the C (and ONNX) against the Python policy")
    measure: bool = option(False, "Cortex-M4F size and instructions (needs gcc-arm-none-eabi and qemu-system-arm)")
    ship: bool = option(False, "write the npz exports of the shipped agents into agents/pretrained/")
    scenarios: list[str] = option(list(SCENARIOS), "scenarios of --verify", choices=SCENARIOS)
    seeds: int = option(20, "--verify: seeds 0..SEEDS-1 per scenario")
    trace_steps: int = option(1000, "--measure: steps of the default seed-0 episode replayed on the Cortex-M4")


def _names(args: ExportArgs) -> list[str]:
    if args.policy is None:
        return []
    if "all" in args.policy:
        return [n for n in BUILTIN_POLICIES if not (args.format in ("npz", "onnx") and n in CONTROLLER_POLICIES)]
    return list(args.policy)


def _check(args: ExportArgs) -> None:
    valid = f"valid: {', '.join(BUILTIN_POLICIES)}, all, or a path to a saved agent"
    for name in args.policy or []:
        if name != "all" and name not in BUILTIN_POLICIES and not os.path.exists(name):
            raise ValueError(f"--policy: unknown policy {name!r}; {valid}")
    actions = [a for a in ("format", "verify", "measure", "ship") if getattr(args, a)]
    if not actions:
        raise ValueError(
            f"nothing to do: give --format {{{','.join(FORMATS)}}} with --out, --verify, --measure or --ship"
        )
    if (args.format or args.verify or args.measure) and not args.policy:
        raise ValueError(f"--policy is required with --format/--verify/--measure; {valid}")
    if args.format:
        if args.out is None:
            args.out = os.path.join("exports", default_out("", configuration(args), {"command": "export"}))
        if args.format in ("npz", "onnx"):
            classical = [n for n in args.policy or [] if n in CONTROLLER_POLICIES]
            if classical:
                raise ValueError(
                    f"--format {args.format} is for learned policies ({', '.join(LEARNED_POLICIES)} or a saved "
                    f"agent); {', '.join(classical)} export to --format c"
                )
    if args.airframe is not None:
        from quad_attitude_env.airframes import load_airframe

        load_airframe(args.airframe)  # an unknown name or a bad file fails here, naming the field
    if args.out is not None:
        check_writable_dir(args.out)
    if args.seeds < 1:
        raise ValueError(f"--seeds must be >= 1, got {args.seeds}")
    if args.trace_steps < 1:
        raise ValueError(f"--trace-steps must be >= 1, got {args.trace_steps}")
    _check_extras(args)


def _check_extras(args: ExportArgs) -> None:
    """The optional parts this export needs, before any work (one line naming the extra, exit 2): ONNX (the
    ``[export]`` extra) for ``--format onnx`` and for ``--verify`` of a learned policy (its ONNX replay), torch and
    SB3 (``[train]``) for ``--ship`` and for a saved agent read from its SB3 model."""
    if args.ship:
        require_extra("train", "--ship (it reads the shipped SB3 models)", SB3_MODULES, command=True)
    names = _names(args)
    if args.format == "onnx":
        require_extra("export", "ONNX export", command=True)
    if args.verify and any(n not in CONTROLLER_POLICIES for n in names):
        require_extra("export", "--verify of a learned policy (its ONNX replay)", command=True)
    for name in names:
        require_sb3(name, command=True)


def configuration(args: ExportArgs) -> dict:
    """What decides the files an ``--out`` holds: the format, the policies and the checks with their sizes."""
    config: dict = {"command": "export", "format": args.format, "policies": _names(args)}
    if args.airframe is not None:
        config["airframe"] = args.airframe
    if args.verify:
        config.update(verify=True, scenarios=list(args.scenarios), seeds=args.seeds)
    if args.measure:
        config.update(measure=True, trace_steps=args.trace_steps)
    return config


GATHERED = ("format", "policies", "verify", "scenarios", "seeds", "measure", "trace_steps")
"""The configuration keys that may differ between the exports one ``--out`` gathers: each policy's files are named
after it and each format has its own suffix, and ``--verify``/``--measure`` add ``parity.json``/``measure.json``
beside them (docs/export.md's commands all write ``exports/``). What stays refused is an ``--out`` of another
command, or of exports for another ``--airframe`` (its files would mix two vehicles' constants under one name)."""


def _load(name: str, airframe: str | None = None):
    from quad_attitude_env.evaluation.registry import make_policy

    if airframe is None:
        return make_policy(name)
    from quad_attitude_env.env import QuadAttitudeEnv

    return make_policy(name, QuadAttitudeEnv("default", airframe=airframe))


def _stem(name: str) -> str:
    return Path(name).stem if os.path.exists(name) else name


def _source(name: str) -> str | None:
    from quad_attitude_env.evaluation.registry import _agent_path

    return _agent_path(name)


def _build(policy, name: str, tmp: Path):
    from agents.export.build import CPolicy, build_shared
    from agents.export.writer import export

    c_path = [p for p in export(policy, name, "c", tmp) if p.suffix == ".c"][0]
    return c_path, CPolicy(build_shared(c_path))


def verify(names: list[str], scenarios: list[str], seeds: int, out: str | None) -> bool:
    from agents.export.onnx_graph import OnnxPolicy, onnx_model
    from agents.export.parity import REPLAY_TOL, check, replay
    from agents.export.writer import Recording, is_learned
    from quad_attitude_env.rollout import rollout_batch

    rows, ok = [], True
    print(PARITY_HEADER)
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            policy = _load(name)
            _, cpol = _build(policy, _stem(name), Path(tmp))
            onnx = OnnxPolicy(onnx_model(policy, _stem(name))) if is_learned(policy) else None
            for scenario in scenarios:
                r = check(policy, cpol, scenario, range(seeds), _stem(name))
                row = r.row()
                onnx_diff = None
                if onnx is not None:
                    rec = Recording(policy)
                    trajs = rollout_batch(rec, seeds=range(seeds), scenario=scenario, record="metrics")
                    onnx_diff = replay(onnx, rec, [len(t.time) for t in trajs])
                row["onnx_replay_action_diff"] = onnx_diff
                passed = r.passed and (onnx_diff is None or onnx_diff <= 1e-5)
                row["passed"] = passed
                ok &= passed
                rows.append(row)
                print(parity_line(row), flush=True)
    print(f"\nreplay tolerance {REPLAY_TOL}, ONNX 1e-5; closed loop: mean RMSE within 1e-3° and the same crashes "
          "(within 5 steps), unless the Python loop is chaotic: its actions moved by the C's replay error (at "
          "least 1e-7) move an episode's RMSE by more than 1e-3° or change a crash (sensitivity column: max over "
          "episodes)")  # fmt: skip
    if out is not None:
        _write_json(Path(out) / "parity.json", rows)
    return ok


def measure(names: list[str], steps: int, out: str | None) -> None:
    from agents.export.build import host_step_ns
    from agents.export.mcu import measure as mcu_measure
    from agents.export.mcu import missing_tools
    from agents.export.writer import trace

    why = missing_tools()
    if why:
        print(f"--measure skipped: {why}")
        return
    rows = []
    print(measure_header())
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            policy = _load(name)
            stem = _stem(name)
            c_path, _ = _build(policy, stem, Path(tmp))
            obs, act = trace(policy, "default", 0, steps)
            r = mcu_measure(stem, c_path, Path(tmp) / f"arm_{stem}", (obs, act))
            host_us = host_step_ns(c_path, obs, Path(tmp) / f"host_{stem}") / 1e3
            py_us = _python_us(policy, obs)
            rows.append({**r.__dict__, "ram": r.ram, "cycles": r.cycles(), "us_at_clock": r.us_at_clock(),
                         "host_c_us": host_us, "python_predict_us": py_us})  # fmt: skip
            print(measure_line(rows[-1]), flush=True)
    print(f"\ninstructions: QEMU {'mps2-an386'} -icount, replaying {steps} steps of the default seed-0 episode; "
          "cycles = instructions x CPI, the CPI of a few profiled steps under the Cortex-M4 TRM's cycle counts with "
          "zero-wait-state memory (an estimate, docs/export.md)")  # fmt: skip
    if out is not None:
        _write_json(Path(out) / "measure.json", rows)


# ---- the two tables (printed by --verify and --measure, rendered from their JSON rows by the docs) -------------

PARITY_HEADER = (
    "| policy | scenario | Python RMSE [°] | C RMSE [°] | abs diff [°] | Python loop sensitivity [°] | crashes Py/C "
    "| max action diff, closed loop | max action diff, replay | ONNX replay | pass |\n"
    "|---|---|---|---|---|---|---|---|---|---|---|"
)


def parity_line(row: dict) -> str:
    """One row of the parity table from one row of ``parity.json`` (:meth:`agents.export.parity.Parity.row`)."""
    verdict = "yes" if row["passed"] else "NO"
    if row["passed"] and not row["closed_loop_ok"]:
        verdict = "replay only (loop chaotic)"
    onnx = row.get("onnx_replay_action_diff")
    onnx_text = "—" if onnx is None else f"{onnx:.1e}"
    moved = " (crash moved)" if row["sensitivity_crashes"] else ""
    return (
        f"| {row['policy']} | {row['scenario']} | {row['python_rmse_deg']:.6f} | {row['c_rmse_deg']:.6f} "
        f"| {row['rmse_gap_deg']:.1e} | {row['sensitivity_deg']:.1e}{moved} | {row['python_crashes']}/"
        f"{row['c_crashes']} | {row['closed_loop_action_diff']:.1e} | {row['replay_action_diff']:.1e} "
        f"| {onnx_text} | {verdict} |"
    )


def parity_markdown(rows: list[dict]) -> str:
    """The parity table of ``--verify`` from the rows of its ``parity.json``."""
    return "\n".join([PARITY_HEADER, *(parity_line(r) for r in rows)])


PARITY_KEYS = ("policy", "scenario", "python_rmse_deg", "c_rmse_deg", "rmse_gap_deg", "sensitivity_deg",
               "sensitivity_crashes", "python_crashes", "c_crashes", "closed_loop_action_diff", "replay_action_diff",
               "onnx_replay_action_diff", "passed", "closed_loop_ok")  # fmt: skip
"""The keys of a ``parity.json`` row the table reads."""


def measure_header() -> str:
    """The header of the size table (its time column at :data:`agents.export.mcu.CLOCK_HZ`)."""
    from agents.export.mcu import CLOCK_HZ

    return (
        "| policy | flash, object [B] | flash, with libm [B] | RAM: state + stack + static [B] | instructions per "
        f"qa_step, mean (max) | CPI (model) | cycles | µs at {CLOCK_HZ / 1e6:.0f} MHz | share of a 1 kHz loop "
        "| ARM vs Python max action diff | host C µs/step | Python predict µs/step |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|"
    )


def measure_line(row: dict) -> str:
    """One row of the size table from one row of ``measure.json`` (an :class:`agents.export.mcu.McuReport` with
    the host timings)."""
    from dataclasses import fields

    from agents.export.mcu import McuReport

    r = McuReport(**{f.name: row[f.name] for f in fields(McuReport)})
    return (
        f"| {r.policy} | {r.object_flash} | {r.image_flash} | {r.state_bytes} + {r.stack_bytes} + {r.ram_static} "
        f"= {r.ram} | {r.mean_instructions:.0f} ({r.max_instructions:.0f}) | {r.cpi:.2f} | {r.cycles():.0f} "
        f"| {r.us_at_clock():.1f} | {r.us_at_clock() / 10:.1f} % | {r.max_action_diff:.1e} "
        f"| {row['host_c_us']:.2f} | {row['python_predict_us']:.1f} |"
    )


def measure_markdown(rows: list[dict]) -> str:
    """The size and instruction table of ``--measure`` from the rows of its ``measure.json``."""
    return "\n".join([measure_header(), *(measure_line(r) for r in rows)])


MEASURE_KEYS = ("policy", "object_flash", "image_flash", "ram_static", "state_bytes", "stack_bytes", "steps",
                "mean_instructions", "max_instructions", "max_action_diff", "cpi", "host_c_us",
                "python_predict_us")  # fmt: skip
"""The keys of a ``measure.json`` row the table reads."""


def _python_us(policy, obs, rounds: int = 3) -> float:
    """µs per ``predict`` call of one observation (state carried), best of ``rounds`` passes over ``obs``."""
    import numpy as np

    best = float("inf")
    for _ in range(rounds):
        state, start = None, np.array([True])
        t0 = time.perf_counter()
        for o in obs:
            _, state = policy.predict(o[None], state, start, True)
            start = np.array([False])
        best = min(best, (time.perf_counter() - t0) / len(obs))
    return best * 1e6


def ship() -> None:
    from agents.export import weights
    from agents.policy import BUILTIN, PRETRAINED_DIR

    for name, stem in BUILTIN.items():
        zip_path = PRETRAINED_DIR / f"{stem}.zip"
        if not zip_path.exists():
            print(f"{name}: no {zip_path.name}, skipped")
            continue
        from agents import load_agent

        policy = load_agent(name, source="zip")
        paths = weights.save(policy, PRETRAINED_DIR, stem, zip_path)
        print(f"{name}: wrote {', '.join(p.name for p in paths)}")


def _write_json(path: Path, rows: list[dict]) -> None:
    from agents.export.weights import _atomic_write

    _atomic_write(path, lambda tmp: Path(tmp).write_text(json.dumps(rows, indent=1, default=float) + "\n"))
    print(f"wrote {path}")


def main(argv: list[str] | None = None) -> int:
    args = parse(ExportArgs, argv, DESCRIPTION, prog="export.py", checks=[_check])
    names = _names(args)
    if args.ship:
        ship()
    if args.out is None:
        return _run(args, names)
    try:
        with claim(args.out, config=configuration(args), force=args.force, ignore=GATHERED):
            return _run(args, names)
    except (OutputInUse, OutputMismatch) as exc:
        fail(str(exc), "export.py")


def _run(args: ExportArgs, names: list[str]) -> int:
    """The --format, --verify and --measure work of :func:`main`."""
    if args.format:
        from agents.export.writer import export

        for name in names:
            airframe = None
            if args.airframe is not None:
                from quad_attitude_env.airframes import load_airframe

                airframe = load_airframe(args.airframe)
            paths = export(_load(name, args.airframe), _stem(name), args.format, args.out, _source(name),
                           airframe=airframe)  # fmt: skip
            print(f"{name}: wrote {', '.join(str(p) for p in paths)}")
    ok = True
    if args.verify:
        ok = verify(names, args.scenarios, args.seeds, args.out)
    if args.measure:
        measure(names, args.trace_steps, args.out)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
