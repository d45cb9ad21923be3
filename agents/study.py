"""Training several seeds of one recipe (``--seeds 0-4``): each seed is the same training command with ``--seed S
--out DIR/seed_S``, run as its own process, as many at once as ``--jobs`` (default: the machine's cores).

A study directory resumes: a seed whose ``meta.json`` exists is done and kept; a seed with a checkpoint continues
from it (``--resume``); the others start. The per-seed wall time each run records is its own training time; runs
side by side share the machine, which ``study.json`` records as ``jobs``.
"""

from __future__ import annotations

import os
import subprocess
import time
from collections.abc import Sequence
from pathlib import Path

SEED_FLAGS = ("--seeds", "--jobs", "--seed", "--out", "--ship", "--resume")
"""Flags a study sets per seed (or handles itself), removed from the command it passes on."""


def parse_seeds(spec: str) -> list[int]:
    """Training seeds from ``"A-B"`` (inclusive), ``"A,B,C"`` or a mix (``"0-2,7"``); ``ValueError`` naming
    ``--seeds`` for anything else, an empty or a repeated list."""
    seeds: list[int] = []
    for part in spec.split(","):
        lo, sep, hi = part.strip().partition("-")
        if not lo.isdigit() or (sep and not hi.isdigit()):
            raise ValueError(f"--seeds {spec!r}: expected A-B or A,B,C with integers >= 0")
        seeds += list(range(int(lo), int(hi) + 1)) if sep else [int(lo)]
    if not seeds or len(set(seeds)) != len(seeds):
        raise ValueError(f"--seeds {spec!r}: expected a non-empty list of distinct seeds")
    return seeds


def seed_dir(out: str | os.PathLike, seed: int) -> Path:
    """The run directory of ``seed`` in a study directory."""
    return Path(out) / f"seed_{seed}"


def strip_flags(argv: Sequence[str], flags: Sequence[str] = SEED_FLAGS) -> list[str]:
    """``argv`` without ``flags`` and their values (``--flag value``, ``--flag=value``; ``--resume`` has none)."""
    out, skip = [], False
    for token in argv:
        if skip:
            skip = False
            continue
        name = token.split("=", 1)[0]
        if name in flags:
            skip = "=" not in token and name != "--resume"
            continue
        out.append(token)
    return out


def train_seeds(
    command: Sequence[str], argv: Sequence[str], out: str, seeds: Sequence[int], jobs: int | None = None
) -> list[Path]:
    """Run ``command argv --seed S --out OUT/seed_S`` for each seed (``command``: the training command, e.g.
    ``[sys.executable, "-m", "agents.commands.train"]``), ``jobs`` at a time (default: the
    cores; each with ``cores // jobs`` torch threads unless ``argv`` sets ``--torch-threads``), each logging to
    ``OUT/seed_S.log`` (beside its run directory, which holds only the run's own files); returns the seeds' run
    directories. ``RuntimeError`` naming the seeds whose run failed (after the
    others have finished)."""
    base = strip_flags(argv)
    jobs = max(1, int(jobs or os.cpu_count() or 1))
    if not any(a == "--torch-threads" or a.startswith("--torch-threads=") for a in base):
        base += ["--torch-threads", str(max(1, (os.cpu_count() or 1) // jobs))]  # the seeds share the cores
    pending = list(seeds)
    running: dict[int, tuple[subprocess.Popen, object, float]] = {}
    failed: list[int] = []
    while pending or running:
        while pending and len(running) < jobs:
            seed = pending.pop(0)
            run = seed_dir(out, seed)
            if (run / "meta.json").exists():
                print(f"seed {seed}: done ({run})", flush=True)
                continue
            run.mkdir(parents=True, exist_ok=True)
            resume = ["--resume"] if (run / "checkpoints" / "latest.json").exists() else []
            cmd = [*command, *base, "--seed", str(seed), "--out", str(run), "--no-progress", *resume]
            log = open(run.with_name(f"{run.name}.log"), "a")
            running[seed] = (subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT), log, time.time())
            print(f"seed {seed}: training ({' '.join(cmd[1:])})", flush=True)
        time.sleep(0.5)
        for seed, (proc, log, start) in list(running.items()):
            if proc.poll() is None:
                continue
            log.close()
            del running[seed]
            ok = proc.returncode == 0
            status = "finished" if ok else f"FAILED (exit {proc.returncode})"
            print(f"seed {seed}: {status} in {time.time() - start:.0f} s", flush=True)
            if not ok:
                failed.append(seed)
    if failed:
        logs = ", ".join(str(seed_dir(out, s).with_name(f"seed_{s}.log")) for s in failed)
        raise RuntimeError(f"training failed for seeds {failed}; see {logs}")
    return [seed_dir(out, s) for s in seeds]
