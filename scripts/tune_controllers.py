"""Tune the cascade PID and the PPN-PI cascade by ONE method with ONE budget; write controllers/tuned_gains.json.

Method — the cross-entropy method (CEM) over log-gains, identical for both controllers:

- Search space: log-gains, roll and pitch sharing a value (the airframe is symmetric) and yaw separate.
  PID (8): attitude P, rate P, rate I, rate D. PPN-PI (13): Λ_P, Λ_I, K_P, K_I, one scale factor on each
  loop's envelope (ρ0 and ρ∞ together; the shape ρ0/ρ∞ and l stay the paper's) and the Υ clip
  ``upsilon_max`` (one value), with anti-windup and feedforward on, accel units. Every other parameter stays
  at its default. Why the PPN-PI needs more than its 4 gains, as measured (each with this budget):

  - paper envelopes (ρ∞ = 0.03 rad, 0.03 rad/s), 8 gains: every episode of ``default`` crashes, for every
    candidate (also a grid over Λ_P ∈ [0.05, 2], K_P ∈ [0.1, 3]). Beyond |Υ| ≈ 1 the quintic Γ (gain
    Γ'(Υ) = 1 + Υ² + Υ⁴) turns the law into bang-bang; with Table 1's yaw authority (1128 rad/s² per unit
    action) and the 30 ms rotor lag that is a yaw limit cycle of tens of rad/s that starves roll/pitch.
  - + envelope scales (12 dims): objective 1.67° on the tuning seeds, but 1/16 validation and 2/20 evaluation
    episodes crash (the same yaw runaway).
  - + envelope shapes ρ0/ρ∞ (16 dims): 4.04°, worse on this budget.
  - + Υ clip (13 dims, the result): 0.42°, no crash on tuning, validation or evaluation seeds.
- Start: the controller's published gains — PX4-derived hand defaults for the PID (yaw D 0 → 0.05 so its log
  exists), the paper's gains and envelopes for PPN-PI (with the Υ clip starting at 2). Initial spread
  σ = ln 3 per log-gain (a factor 3).
- Each generation evaluates ``candidates`` gain vectors — the current mean plus ``candidates − 1`` Gaussian
  samples (seeded by ``search_seed``) — on the SAME ``episodes`` episodes of the tuning scenario (seeds
  ``seed_base .. seed_base + episodes − 1``, common random numbers; disjoint from the evaluation seeds 0..19
  and from the validation seeds). The best ``elite_frac`` set the new mean and (smoothed) spread.
- Objective per episode: mean over the 3 axes of the RMSE of the true wrapped angle error [deg]; a terminated
  episode (tilt > 60°, non-finite) costs ``penalty · (2 − survived fraction)`` instead, so any crash costs
  more than any survivor and surviving longer is better. Objective = mean over the episodes.
- Result: the best candidate seen (lowest objective). It is also scored on ``validation_episodes`` held-out
  seeds ``validation_seed_base ..`` to show the over-fit.

Budget (both): ``generations × candidates × episodes`` episodes of ``episode_seconds`` each
(defaults 30 × 24 × 16 = 11 520 ten-second episodes per controller; ≈ 30 s each on one core with the numba
kernel).

Rollouts run all candidates × episodes of one generation as one batch: one
:class:`quad_attitude_env.vector_env.QuadAttitudeVectorEnv` (autoreset disabled, ``reset(seed=[...])``, one
episode per env; env i seeded with s is exactly ``gym.make("QuadAttitude-v0").reset(seed=s)``'s episode) driven
by the controllers' own batched ``predict`` — the same rollout code every user of the vector env runs.

Reproducibility: a run is deterministic for a given code version, but the PPN-PI search is sensitive to the
plant's last-bit rounding. The committed ``tuned_gains.json`` is reproduced exactly by its recorded commit
(59c7d2f); with later kernels (most likely 8b9d6ef, reciprocals instead of divisions) ulp-level differences grow in
marginal candidates' episodes (best cost of generation 5: 0.949554466584 vs 0.949554463043), flip the elite
ranking from generation 7 on, and the search ends at different but equally good gains (tuning 0.4217 →
0.4198, validation 0.452 → 0.442, no crash either way; gains within ~10 %). The PID search ends at the same
gains (objectives equal to 1e-11). The committed file was kept (other results are built on it).

Usage::

    nice .venv/bin/python scripts/tune_controllers.py                   # both, writes controllers/tuned_gains.json
    nice .venv/bin/python scripts/tune_controllers.py --only pid --generations 2 --candidates 4 --episodes 2 \\
        --out /tmp/gains.json                                           # smoke test
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from controllers import TUNED_GAINS_PATH, CascadePID, PIDParams, PPNPICascade, PPNPIParams
from quad_attitude_env.provenance import atomic_write, git_state
from quad_attitude_env.scenarios import make_scenario
from quad_attitude_env.task import OBS_SLICES, AttitudeTask
from quad_attitude_env.vector_env import QuadAttitudeVectorEnv


@dataclass
class Args:
    only: str = "both"
    """Which controller(s) to tune: "pid", "ppn_pi" or "both"."""
    scenario: str = "default"
    """Tuning scenario."""
    generations: int = 30
    """CEM generations."""
    candidates: int = 24
    """Gain vectors evaluated per generation (the mean + samples)."""
    episodes: int = 16
    """Tuning episodes per candidate (seeds seed_base ... seed_base + episodes − 1)."""
    seed_base: int = 10_000
    """First tuning seed (evaluation uses seeds 0..19)."""
    validation_episodes: int = 16
    """Held-out episodes to score the result on."""
    validation_seed_base: int = 20_000
    """First validation seed."""
    elite_frac: float = 0.25
    """Fraction of candidates that form the elite."""
    init_sigma: float = float(np.log(3.0))
    """Initial standard deviation of each log-gain."""
    min_sigma: float = 0.03
    """Floor of the log-gain standard deviation."""
    smoothing: float = 0.7
    """Weight of the new elite statistics in the mean/σ update."""
    penalty: float = 100.0
    """Cost scale of a terminated episode [deg]."""
    episode_seconds: float = 10.0
    """Episode length [s]."""
    search_seed: int = 0
    """Seed of the CEM sampler."""
    out: Path = field(default_factory=lambda: TUNED_GAINS_PATH)
    """Output JSON (written atomically; entries of controllers not tuned now are kept)."""


# ---- search spaces: (param field, axes) for each log-gain ----------------------------------------------------
RP, YAW = (0, 1), (2,)
SPACES: dict[str, dict[str, Any]] = {
    "pid_tuned": {
        "cls": CascadePID,
        "params": PIDParams,
        "fixed": {},
        "start": PIDParams(rate_d=(0.7, 0.7, 0.05)),
        "dims": [(f, ax) for f in ("att_p", "rate_p", "rate_i", "rate_d") for ax in (RP, YAW)],
    },
    "ppn_pi_tuned": {
        "cls": PPNPICascade,
        "params": PPNPIParams,
        "fixed": {"anti_windup": True, "feedforward": True, "units": "accel"},
        "start": PPNPIParams.paper(upsilon_max=2.0),
        "dims": [
            *((f, ax) for f in ("lambda_p", "lambda_i", "k_p", "k_i", "rho1_scale", "rho2_scale") for ax in (RP, YAW)),
            ("upsilon_max", None),
        ],
    },
}


SCALES = {"rho1_scale": ("rho1_0", "rho1_inf"), "rho2_scale": ("rho2_0", "rho2_inf")}
"""Pseudo-fields: a factor on both ρ0 and ρ∞ of a loop (the envelope's shape, ρ0/ρ∞ and l, stays the paper's)."""


def theta_of(params, dims) -> np.ndarray:
    """Log-gains of ``params`` (a scale pseudo-field starts at factor 1; ``axes`` None marks a scalar field)."""
    return np.log(
        [1.0 if f in SCALES else getattr(params, f) if ax is None else getattr(params, f)[ax[0]] for f, ax in dims]
    )


def params_of(theta: np.ndarray, base, dims, fixed: dict[str, Any]):
    """``base`` with the log-gains ``theta`` applied (and ``fixed`` fields set)."""
    changes: dict[str, list[float]] = {}
    for value, (f, ax) in zip(np.exp(theta), dims):
        if ax is None:
            changes[f] = float(value)
            continue
        for name in SCALES.get(f, (f,)):
            vec = changes.setdefault(name, list(getattr(base, name)))
            for a in ax:
                vec[a] = float(value) * (vec[a] if f in SCALES else 1.0)
    return base.replace(**changes, **fixed)


# ---- batched rollouts --------------------------------------------------------------------------------------------
HOLD_P, HOLD_D = np.array([4.0, 4.0, 2.0]), 0.3


def hold_action(obs: np.ndarray) -> np.ndarray:
    """A crude PD on the observation (angle error, measured rates) that keeps an unscored row flying."""
    return np.clip(HOLD_P * obs[:, OBS_SLICES["angle_error"]] - HOLD_D * obs[:, OBS_SLICES["rates"]], -1.0, 1.0)


def rollout(controllers, scenario, seeds, penalty: float) -> dict[str, np.ndarray]:
    """Run every controller on every seed in one batch. Returns per (controller, seed): ``cost``,
    ``rmse_deg`` (3), ``terminated`` and ``survived`` (fraction of the episode).

    One :class:`QuadAttitudeVectorEnv` with autoreset disabled, env ``i·len(seeds) + m`` running controller
    ``i`` on seed ``seeds[m]``: one episode per env, stepped until every episode has ended. A row whose
    episode terminated is masked out of the statistics; the vector env refuses to step a finished env, so it
    is reset (a new episode of its generator, never scored) and flown by :func:`hold_action` from then on, so
    that it does not crash again (a reset costs ~0.3 ms per row, as much as one step of the whole batch)."""
    n_c, n_s = len(controllers), len(seeds)
    n = n_c * n_s
    venv = QuadAttitudeVectorEnv(n, scenario=scenario, autoreset_mode="disabled", fingerprints=False)
    ctrl = type(controllers[0]).stack(controllers, repeats=n_s)
    obs, _ = venv.reset(seed=[int(s) for _ in range(n_c) for s in seeds])
    n_steps = venv.task.n_steps
    state = None
    alive = np.ones(n, dtype=bool)
    sq = np.zeros((n, 3))
    steps = np.zeros(n)
    for k in range(n_steps):
        action, state = ctrl.predict(obs, state)
        if not alive.all():
            action[~alive] = hold_action(obs[~alive])
        obs, _, terminated, truncated, info = venv.step(action)
        sq += alive[:, None] * info["angle_error"] ** 2
        steps += alive
        alive &= ~terminated
        if not alive.any() or k == n_steps - 1:  # every episode ended (the last step truncates the survivors)
            break
        ended = terminated | truncated
        if ended.any():
            obs, _ = venv.reset(options={"reset_mask": ended})
    venv.close()
    rmse = np.rad2deg(np.sqrt(sq / np.maximum(steps, 1)[:, None]))
    survived = steps / n_steps
    cost = np.where(alive, rmse.mean(axis=1), penalty * (2.0 - survived))
    shape = (n_c, n_s)
    return {
        "cost": cost.reshape(shape),
        "rmse_deg": rmse.reshape(*shape, 3),
        "terminated": (~alive).reshape(shape),
        "survived": survived.reshape(shape),
    }


def cem(key: str, args: Args, scenario, log) -> dict[str, Any]:
    space = SPACES[key]
    cls, dims, fixed, start = space["cls"], space["dims"], space["fixed"], space["start"]
    env_args = {
        "dt": scenario.dt,
        "torque_scale": AttitudeTask(scenario).torque_scale,
        "inertia": scenario.params.inertia,
    }
    seeds = list(range(args.seed_base, args.seed_base + args.episodes))
    rng = np.random.default_rng(args.search_seed)
    mean = theta_of(start, dims)
    sigma = np.full(len(dims), args.init_sigma)
    n_elite = max(2, int(round(args.elite_frac * args.candidates)))
    make = lambda th: cls(params_of(th, start, dims, fixed), **env_args)  # noqa: E731
    t0 = time.time()
    best_theta, best_cost, history = mean.copy(), np.inf, []
    start_cost = None
    for gen in range(args.generations):
        thetas = np.vstack((mean, mean + sigma * rng.standard_normal((args.candidates - 1, len(dims)))))
        res = rollout([make(th) for th in thetas], scenario, seeds, args.penalty)
        costs = res["cost"].mean(axis=1)
        if gen == 0:
            start_cost = float(costs[0])
        order = np.argsort(costs)
        if costs[order[0]] < best_cost:
            best_cost, best_theta = float(costs[order[0]]), thetas[order[0]].copy()
        elite = thetas[order[:n_elite]]
        mean = args.smoothing * elite.mean(axis=0) + (1 - args.smoothing) * mean
        sigma = np.maximum(args.smoothing * elite.std(axis=0) + (1 - args.smoothing) * sigma, args.min_sigma)
        history.append(
            {
                "generation": gen,
                "mean_candidate_cost": float(costs[0]),
                "best_cost": float(costs[order[0]]),
                "median_cost": float(np.median(costs)),
                "crash_fraction": float(res["terminated"].mean()),
                "best_so_far": best_cost,
            }
        )
        log(
            f"[{key}] gen {gen:2d}: best {costs[order[0]]:8.3f}  median {np.median(costs):8.3f}  "
            f"crashed {res['terminated'].mean():.2f}  best-so-far {best_cost:.3f}  ({time.time() - t0:.0f} s)"
        )
    wall = time.time() - t0
    best = params_of(best_theta, start, dims, fixed)
    best_res = rollout([cls(best, **env_args)], scenario, seeds, args.penalty)
    val_seeds = list(range(args.validation_seed_base, args.validation_seed_base + args.validation_episodes))
    val = rollout([cls(best, **env_args)], scenario, val_seeds, args.penalty)
    start_val = rollout([cls(start.replace(**fixed), **env_args)], scenario, val_seeds, args.penalty)
    return {
        "class": cls.__name__,
        "params": best.to_dict(),
        "start_params": start.replace(**fixed).to_dict(),
        "search_space": [
            {"field": f, "axes": "all" if ax is None else ["roll", "pitch", "yaw"][ax[0] : ax[-1] + 1]}
            for f, ax in dims
        ],
        "budget": {
            "generations": args.generations,
            "candidates": args.candidates,
            "episodes_per_candidate": args.episodes,
            "episodes_total": args.generations * args.candidates * args.episodes,
            "episode_seconds": args.episode_seconds,
        },
        "tuning_seeds": seeds,
        "validation_seeds": val_seeds,
        "objective": {
            "start_tuning": start_cost,
            "best_tuning": best_cost,
            "best_tuning_rmse_deg": best_res["rmse_deg"][0].mean(axis=0).round(4).tolist(),
            "best_tuning_crashes": int(best_res["terminated"].sum()),
            "best_validation": float(val["cost"].mean()),
            "best_validation_rmse_deg": val["rmse_deg"][0].mean(axis=0).round(4).tolist(),
            "best_validation_crashes": int(val["terminated"].sum()),
            "start_validation": float(start_val["cost"].mean()),
            "start_validation_crashes": int(start_val["terminated"].sum()),
        },
        "history": history,
        "wall_time_s": round(wall, 1),
    }


def git_commit() -> str:
    """The commit of the code that ran, ``+dirty`` if the controllers or this script have uncommitted changes."""
    state = git_state(["controllers/*.py", "scripts/tune_controllers.py"])
    return "unknown" if state["commit"] is None else state["commit"] + ("+dirty" if state["dirty"] else "")


def parse_args(argv=None) -> Args:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    for f in dataclasses.fields(Args):
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        kind = type(default) if not isinstance(default, Path) else Path
        parser.add_argument(f"--{f.name.replace('_', '-')}", type=kind, default=default)
    args = Args(**vars(parser.parse_args(argv)))
    if args.only not in ("pid", "ppn_pi", "both"):
        parser.error("--only must be pid, ppn_pi or both")
    if args.candidates < 3 or args.generations < 1 or args.episodes < 1:
        parser.error("need candidates >= 3, generations >= 1, episodes >= 1")
    return args


def main(argv=None) -> dict[str, Any]:
    args = parse_args(argv)
    scenario = make_scenario(args.scenario, episode_seconds=args.episode_seconds)
    keys = {"pid": ["pid_tuned"], "ppn_pi": ["ppn_pi_tuned"], "both": ["pid_tuned", "ppn_pi_tuned"]}[args.only]
    data: dict[str, Any] = {}
    if args.out.exists():
        data = json.loads(args.out.read_text())
    data.setdefault("controllers", {})
    data["description"] = (
        "Gains tuned by scripts/tune_controllers.py (CEM over log-gains, same method and budget for each "
        "controller). Load with PIDParams.tuned() / PPNPIParams.tuned()."
    )
    commit = git_commit()  # the code that ran (the output file itself does not make it dirty)
    for key in keys:
        entry = cem(key, args, scenario, log=lambda msg: print(msg, flush=True))
        entry.update(
            {
                "method": "cross-entropy method over log-gains (see scripts/tune_controllers.py docstring)",
                "settings": {k: (str(v) if isinstance(v, Path) else v) for k, v in dataclasses.asdict(args).items()},
                "scenario": args.scenario,
                "git_commit": commit,
                "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                "command": " ".join(
                    ["python", "scripts/tune_controllers.py", *(sys.argv[1:] if argv is None else argv)]
                ),
            }
        )
        data["controllers"][key] = entry
        atomic_write(args.out, json.dumps(data, indent=1) + "\n")
        obj = entry["objective"]
        print(
            f"[{key}] start {obj['start_tuning']:.3f} -> best {obj['best_tuning']:.3f} (tuning), "
            f"validation {obj['start_validation']:.3f} -> {obj['best_validation']:.3f}; "
            f"{entry['wall_time_s']} s; wrote {args.out}",
            flush=True,
        )
    return data


if __name__ == "__main__":
    main()
