"""Fuzz the env as a hostile user would: every scenario and a set of overrides, under actions no controller sends.

    python scripts/fuzz.py                                   # >= 10 M env steps (a few minutes)
    python scripts/fuzz.py --steps 200000 --out fuzz.md      # a short run, the table also written to fuzz.md

Each (configuration, action mode) pair runs ``QuadAttitudeVectorEnv(--num-envs)`` with autoreset for an equal
share of ``--steps`` env steps. Every step is checked: the observation, the reward and every float array of the
step info must be finite, and the reward must equal the sum of its ``info["reward/<term>"]`` terms (exactly, in
the kernel's order of addition); an exception of a step is counted and the pair moves on. Every episode that
ends is counted by how it ended: ``truncated`` (time limit), ``tilt``, ``spin`` or ``nonfinite``.

Configurations (:data:`CONFIGS`): the five presets and nine overrides at the edges of the valid ranges (largest
latencies, 8x gusts, a rotor at 50 %, inertia and thrust mismatch with 4x sensor noise, every reference kind
including a 20 Hz chirp and a custom table at ±55°, 50 Hz and 400 Hz control). Action modes
(:data:`ACTION_MODES`): zero; uniform in [-1, 1]; bang-bang (±1 per axis at random); yaw saturated at +1 and at
-1 with roll and pitch zero; huge values (±1e9, clipped by the env); a sweep (per env and axis a sine of random
frequency up to the control Nyquist frequency); the cascade PID in closed loop with ±0.3 of uniform noise (long
episodes). The table goes to stdout and, with ``--out``, atomically to that
file. Exit status 1 if any exception, non-finite value, reward mismatch or ``nonfinite`` end was found.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from quad_attitude_env.kernel import REWARD_TERMS
from quad_attitude_env.provenance import atomic_write
from quad_attitude_env.vector_env import QuadAttitudeVectorEnv

CONFIGS: dict[str, tuple[str, dict]] = {
    "seed": ("seed", {}),
    "seed_ideal": ("seed_ideal", {}),
    "default": ("default", {}),
    "hard": ("hard", {}),
    "train": ("train", {}),
    "default, latency 50+50 ms": ("default", {"disturbances": {"latency": {"actuation_s": 0.05, "sensing_s": 0.05}}}),
    "hard, gusts x8": ("hard", {"disturbances": {"gust": {"std": [0.32, 0.32, 0.12]}}}),
    "default, rotor at 50 %": (
        "default",
        {"disturbances": {"rotor_failure": {"enabled": True, "probability": 1.0, "effectiveness": [0.5, 0.5]}}},
    ),
    "hard, mismatch + noise x4": (
        "hard",
        {"disturbances": {"parameter_randomization": {"inertia_scale": 0.5, "thrust_coef_scale": 1.5},
                          "sensor_noise": {"angle_std": 0.024, "rate_std": 0.08, "angle_bias": 0.04,
                                           "rate_bias": 0.04}}},
    ),  # fmt: skip
    "default, steps": ("default", {"reference": {"kind": "steps"}}),
    "default, chirp to 20 Hz": ("default", {"reference": {"kind": "chirp", "chirp_hz": [0.1, 20.0]}}),
    "default, custom ±55°": (
        "default",
        {"reference": {"kind": "custom", "time": [0.0, 2.0, 4.0, 6.0],
                       "angles": [[0.0, 0.0, 0.0], [0.96, -0.96, 3.0], [-0.96, 0.96, -6.0], [0.0, 0.0, 0.0]]}},
    ),  # fmt: skip
    "hard, 50 Hz x 8 substeps": ("hard", {"control_hz": 50.0, "substeps": 8}),
    "default, 400 Hz x 1 substep": ("default", {"control_hz": 400.0, "substeps": 1}),
}
"""Configuration name → (preset, ``gym.make`` overrides)."""


Action = Callable[[int, np.ndarray, np.ndarray], np.ndarray]
"""``action(step, obs, episode_start) -> (num_envs, 3)``."""


def _sweep(rng: np.random.Generator, env: QuadAttitudeVectorEnv) -> Action:
    dt = env.task.dt
    omega = 2 * np.pi * rng.uniform(0.05, 0.5 / dt, size=(env.num_envs, 3))
    phase = rng.uniform(0, 2 * np.pi, size=(env.num_envs, 3))
    return lambda k, obs, start: np.sin(omega * k * dt + phase)


def _constant(action: tuple[float, float, float]) -> Callable[[np.random.Generator, QuadAttitudeVectorEnv], Action]:
    def make(rng: np.random.Generator, env: QuadAttitudeVectorEnv) -> Action:
        a = np.tile(np.asarray(action, dtype=float), (env.num_envs, 1))
        return lambda k, obs, start: a

    return make


def _random(values: Callable[[np.random.Generator, int], np.ndarray]) -> Callable:
    def make(rng: np.random.Generator, env: QuadAttitudeVectorEnv) -> Action:
        return lambda k, obs, start: values(rng, env.num_envs)

    return make


def _noisy_pid(rng: np.random.Generator, env: QuadAttitudeVectorEnv) -> Action:
    """The cascade PID in closed loop with uniform noise of ±0.3 on every axis: long episodes near and beyond
    the controller's limits."""
    from controllers import CascadePID

    pid, state = CascadePID.from_env(env), [None]

    def act(k: int, obs: np.ndarray, start: np.ndarray) -> np.ndarray:
        a, state[0] = pid.predict(obs, state[0], start, deterministic=True)
        return a + rng.uniform(-0.3, 0.3, size=a.shape)

    return act


ACTION_MODES: dict[str, Callable[[np.random.Generator, QuadAttitudeVectorEnv], Action]] = {
    "zero": _constant((0.0, 0.0, 0.0)),
    "uniform": _random(lambda rng, n: rng.uniform(-1.0, 1.0, size=(n, 3))),
    "bang-bang": _random(lambda rng, n: rng.choice([-1.0, 1.0], size=(n, 3))),
    "yaw +1": _constant((0.0, 0.0, 1.0)),
    "yaw -1": _constant((0.0, 0.0, -1.0)),
    "huge ±1e9": _random(lambda rng, n: rng.choice([-1e9, 1e9], size=(n, 3))),
    "sweep": _sweep,
    "noisy PID": _noisy_pid,
}
"""Action mode → ``make(rng, env)`` returning its :data:`Action`."""

ENDS = ("truncated", "tilt", "spin", "nonfinite")


@dataclass
class Cell:
    """What one (configuration, action mode) pair found."""

    config: str
    mode: str
    steps: int = 0
    ends: dict[str, int] = field(default_factory=lambda: dict.fromkeys(ENDS, 0))
    exceptions: int = 0
    nonfinite_values: int = 0
    reward_mismatches: int = 0
    first_error: str = ""

    @property
    def clean(self) -> bool:
        return not (self.exceptions or self.nonfinite_values or self.reward_mismatches or self.ends["nonfinite"])


def _count_nonfinite(*arrays) -> int:
    return sum(int(np.size(a) - np.count_nonzero(np.isfinite(a))) for a in arrays)


def fuzz_cell(config: str, mode: str, num_envs: int, vector_steps: int, seed: int, airframe: str | None = None) -> Cell:
    """Run one pair for ``vector_steps`` steps of ``num_envs`` envs (on ``airframe``, default the paper's)."""
    cell = Cell(config, mode)
    preset, overrides = CONFIGS[config]
    if airframe is not None:
        overrides = {**overrides, "airframe": airframe}
    try:
        env = QuadAttitudeVectorEnv(num_envs, preset, **overrides)
        rng = np.random.default_rng(seed)
        action = ACTION_MODES[mode](rng, env)
        obs, _ = env.reset(seed=seed)
        start, done = np.ones(num_envs, dtype=bool), np.zeros(num_envs, dtype=bool)
        for k in range(vector_steps):
            obs, reward, terminated, truncated, info = env.step(action(k, obs, start))
            start, done = done, terminated | truncated  # the step after an end is the autoreset
            cell.steps += num_envs
            floats = [v for v in info.values() if isinstance(v, np.ndarray) and v.dtype.kind == "f"]
            cell.nonfinite_values += _count_nonfinite(obs, reward, *floats)
            total = 0.0
            for term in REWARD_TERMS:
                total = total + info[f"reward/{term}"]
            cell.reward_mismatches += int(np.count_nonzero(reward != total))
            cell.ends["truncated"] += int(np.count_nonzero(truncated))
            if terminated.any():
                for why in info["termination"][terminated]:
                    cell.ends[str(why)] += 1
    except Exception as exc:  # a fuzzer reports, it does not stop
        cell.exceptions += 1
        cell.first_error = f"{type(exc).__name__}: {exc}"
    return cell


def fuzz(total_steps: int, num_envs: int = 64, seed: int = 0, configs=None, modes=None,
         progress: Callable[[Cell], None] | None = None, airframe: str | None = None) -> list[Cell]:  # fmt: skip
    """Every pair of ``configs`` × ``modes`` (default: all) for an equal share of ``total_steps`` env steps."""
    configs = list(configs or CONFIGS)
    modes = list(modes or ACTION_MODES)
    vector_steps = max(1, math.ceil(total_steps / (len(configs) * len(modes) * num_envs)))
    cells = []
    for i, config in enumerate(configs):
        for j, mode in enumerate(modes):
            cells.append(fuzz_cell(config, mode, num_envs, vector_steps, seed + 1000 * i + j, airframe))
            if progress is not None:
                progress(cells[-1])
    return cells


def table(cells: list[Cell], wall_s: float | None = None) -> str:
    """Markdown: the totals, then one row per action mode, then one row per pair."""
    def row(name: str, group: list[Cell]) -> str:
        ends = {e: sum(c.ends[e] for c in group) for e in ENDS}
        numbers = [sum(c.steps for c in group), sum(ends.values()), *ends.values(),
                   sum(c.exceptions for c in group), sum(c.nonfinite_values for c in group),
                   sum(c.reward_mismatches for c in group)]  # fmt: skip
        return f"| {name} | " + " | ".join(f"{v:,}" for v in numbers) + " |"

    head = ("| {} | env steps | episodes ended | truncated | tilt | spin | nonfinite | exceptions | non-finite values "
            "| reward ≠ Σ terms |")  # fmt: skip
    rule = "|---" * 10 + "|"
    configs = list(dict.fromkeys(c.config for c in cells))
    modes = list(dict.fromkeys(c.mode for c in cells))
    lines = [
        "# Fuzz",
        "",
        f"{sum(c.steps for c in cells):,} env steps over {len(configs)} configurations × {len(modes)} action modes "
        f"({', '.join(modes)})" + (f" in {wall_s:.0f} s" if wall_s is not None else "") + ".",
        "",
        head.format("all"), rule, row("all", cells),
        "",
        head.format("action mode"), rule, *(row(m, [c for c in cells if c.mode == m]) for m in modes),
        "",
        head.format("configuration"), rule, *(row(n, [c for c in cells if c.config == n]) for n in configs),
        "",
        head.format("configuration / action mode"), rule, *(row(f"{c.config} / {c.mode}", [c]) for c in cells),
    ]  # fmt: skip
    errors = [f"- {c.config} / {c.mode}: {c.first_error}" for c in cells if c.first_error]
    if errors:
        lines += ["", "## Exceptions", "", *errors]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="fuzz.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=10_500_000, help="env steps in all (default 10.5 M)")
    parser.add_argument("--num-envs", type=int, default=64, help="envs of each vector env")
    parser.add_argument("--seed", type=int, default=0, help="first reset seed (each pair adds its index)")
    parser.add_argument("--out", default=None, help="also write the table to this file (atomically)")
    parser.add_argument("--airframe", default=None,
                        help="the vehicle: an airframe preset or a YAML/JSON file (default: paper)")  # fmt: skip
    args = parser.parse_args(argv)
    if args.steps < 1 or args.num_envs < 1:
        parser.error("--steps and --num-envs must be >= 1")
    if args.airframe is not None:
        from quad_attitude_env.airframes import load_airframe

        try:
            load_airframe(args.airframe)
        except ValueError as exc:
            parser.error(str(exc))
    start = time.perf_counter()
    cells = fuzz(args.steps, args.num_envs, args.seed,
                 progress=lambda c: print(f"  {c.config} / {c.mode}: {c.steps:,} steps, {c.ends}", file=sys.stderr,
                                          flush=True), airframe=args.airframe)  # fmt: skip
    text = table(cells, time.perf_counter() - start)
    print(text)
    if args.out:
        atomic_write(args.out, text)
    return 0 if all(c.clean for c in cells) else 1


if __name__ == "__main__":
    sys.exit(main())
