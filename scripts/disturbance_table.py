"""One disturbance model at a time: mean RMSE [deg] and crashes of policies on ``default``'s references with every
disturbance model off but one.

    .venv/bin/python scripts/disturbance_table.py --policies pid ppo residual_pid indi --out results/one_at_a_time

Conditions: every model off; gusts only; ``default``'s latency only; sensor noise only; everything (``default``).
Episode k uses seed OFFSET + k (default 60000: fresh seeds, disjoint from every tuning, training and evaluation
range). Writes OUT/one_at_a_time.json and OUT/one_at_a_time.md and prints the Markdown.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

from quad_attitude_env.evaluation.registry import check_spec, make_policy
from quad_attitude_env.metrics import episode_metrics
from quad_attitude_env.provenance import atomic_write
from quad_attitude_env.rollout import METRICS, rollout_batch
from quad_attitude_env.scenarios import make_scenario

CONDITIONS = {
    "every disturbance off": (),
    "gusts only": ("gust",),
    "`default`'s small latency only": ("latency",),
    "sensor noise only": ("sensor_noise",),
    "everything (`default`)": None,
}
"""Condition → the disturbance models left on (None: all of ``default``'s)."""


def _scenario(kept):
    base = make_scenario("default")
    if kept is None:
        return base
    models = [f.name for f in dataclasses.fields(base.disturbances) if f.name != "models"]  # plug-ins are off anyway
    off = {name: False for name in models if name not in kept}
    return make_scenario("default", disturbances=off)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policies", nargs="+", default=["pid", "ppo", "residual_pid"], metavar="POLICY")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed-offset", type=int, default=60_000)
    p.add_argument("--out", default=None, help="output directory (default: print only)")
    args = p.parse_args(argv)
    for name in args.policies:
        check_spec(name)
    seeds = list(range(args.seed_offset, args.seed_offset + args.episodes))
    data: dict = {"seeds": seeds, "rmse_mean_deg": {}, "crashes": {}}
    for name in args.policies:
        policy = make_policy(name)
        for cond, kept in CONDITIONS.items():
            rows = [episode_metrics(t) for t in rollout_batch(policy, None, seeds, scenario=_scenario(kept),
                                                              fingerprints=False, record=METRICS)]  # fmt: skip
            data["rmse_mean_deg"].setdefault(cond, {})[name] = float(np.mean([r["rmse_mean_deg"] for r in rows]))
            data["crashes"].setdefault(cond, {})[name] = int(sum(bool(r["terminated"]) for r in rows))
    head = "| condition | " + " | ".join(f"`{n}`" for n in args.policies) + " |"
    lines = [head, "|---" * (len(args.policies) + 1) + "|"]
    for cond in CONDITIONS:
        cells = []
        for n in args.policies:
            crash = data["crashes"][cond][n]
            cells.append(f"{data['rmse_mean_deg'][cond][n]:.3f}°" + (f" ({crash} crashed)" if crash else ""))
        lines.append(f"| {cond} | " + " | ".join(cells) + " |")
    md = "\n".join(lines) + "\n"
    print(md)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        atomic_write(out / "one_at_a_time.json", json.dumps(data, indent=1) + "\n")
        atomic_write(out / "one_at_a_time.md", md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
