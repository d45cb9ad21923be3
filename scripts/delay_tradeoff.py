"""The delay trade-off table and figure: policies and recipes (training-seed studies) on the delay cells of a
scenario, against the PID, with their delay margins and torques (quad_attitude_env.evaluation.tradeoff).

    .venv/bin/python scripts/delay_tradeoff.py --out results/tradeoff                      # the built-ins
    .venv/bin/python scripts/delay_tradeoff.py --studies runs/robust_study --policies pid ppo --out DIR
    .venv/bin/python scripts/delay_tradeoff.py --seed-offset 60000 --out results/tradeoff_fresh   # fresh seeds

Writes OUT/tradeoff.json (every per-episode value), OUT/tradeoff.md and OUT/tradeoff.png, each atomically.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from quad_attitude_env.evaluation.registry import BUILTIN_POLICIES, check_spec, make_policy
from quad_attitude_env.evaluation.tradeoff import figure, markdown, study_runs, tradeoff
from quad_attitude_env.provenance import atomic_write
from quad_attitude_env.scenarios import SCENARIOS
from quad_attitude_env.serialization import jsonable

DEFAULT_POLICIES = ("pid", "pid_margins", "ppn_pi_tuned", "ppn_pi_margins", "ppo", "residual", "residual_pid")
SHIPPED = ("ppo", "residual", "residual_pid")


def parse(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policies", nargs="+", default=list(DEFAULT_POLICIES), metavar="POLICY",
                   help="built-in names or saved agents (the reference is added if missing)")  # fmt: skip
    p.add_argument("--studies", nargs="*", default=[], metavar="DIR", help="training-seed study directories")
    p.add_argument("--reference", default="pid", help="the policy every ratio is to (default: pid)")
    p.add_argument("--scenario", default="default", choices=sorted(SCENARIOS))
    p.add_argument("--airframe", default=None, help="the vehicle: an airframe preset or a YAML/JSON file "
                   "(default: paper); the scenario's torques and the controllers' gains follow it")  # fmt: skip
    p.add_argument("--episodes", type=int, default=20, help="episodes per cell (default: 20)")
    p.add_argument("--seed-offset", type=int, default=0, help="episode k uses seed OFFSET + k (default: 0)")
    p.add_argument("--out", required=True, help="output directory")
    args = p.parse_args(argv)
    if args.episodes < 2:
        p.error(f"--episodes must be >= 2 (a paired interval needs two), got {args.episodes}")
    for name in [*args.policies, args.reference]:
        try:
            check_spec(name)
        except ValueError as exc:
            p.error(str(exc).splitlines()[0])
    for d in args.studies:
        if not study_runs(d):
            p.error(f"--studies {d}: no finished seed runs (seed_S/meta.json) there")
    return args


def load(args: argparse.Namespace) -> tuple[dict, dict]:
    """The policies and the studies' seed runs, loaded before any rollout (one line naming what fails)."""
    names = list(dict.fromkeys([args.reference, *args.policies]))
    env = None
    if args.airframe is not None:
        from quad_attitude_env.env import QuadAttitudeEnv

        env = QuadAttitudeEnv(args.scenario, airframe=args.airframe)  # the policies' gains and torque scale
    try:
        policies = {Path(n).name if n not in BUILTIN_POLICIES else n: make_policy(n, env) for n in names}
        studies = {Path(d).name: [(r.name, make_policy(str(r), env)) for r in study_runs(d)] for d in args.studies}
    except (ValueError, FileNotFoundError) as exc:
        sys.exit(f"delay_tradeoff.py: error: {str(exc).splitlines()[0]}")
    return policies, studies


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    policies, studies = load(args)
    seeds = range(args.seed_offset, args.seed_offset + args.episodes)
    result = tradeoff(policies, studies, reference=Path(args.reference).name, scenario=args.scenario, seeds=seeds,
                      hard_seeds=seeds, airframe=args.airframe)  # fmt: skip
    result["command"] = " ".join(["scripts/delay_tradeoff.py", *(argv if argv is not None else sys.argv[1:])])
    out = Path(args.out)
    shipped = [n for n in SHIPPED if n in policies]
    atomic_write(out / "tradeoff.json", json.dumps(jsonable(result), indent=1))
    table = markdown(result, shipped)
    atomic_write(out / "tradeoff.md", table)
    atomic_write(out / "tradeoff.png", figure(result, shipped))
    print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
