"""The command line of the training scripts: :class:`~agents.training.TrainConfig` as flags
(:mod:`quad_attitude_env.cli`), with each script's own description and defaults."""

from __future__ import annotations

import dataclasses
import shlex
import sys
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass
from pathlib import Path

from quad_attitude_env.cli import option, parse

from .config import TrainConfig, check_config
from .residual_policy import BASE_PRESETS, BASES
from .training import train

PRESET_NAMES = tuple(sorted({p for presets in BASE_PRESETS.values() for p in presets}))


@dataclass
class ResidualTrainConfig(TrainConfig):
    """:class:`TrainConfig` with the residual's base controller as flags."""

    base: str | None = option(None, "base controller (default: the hyperparameter file's)", choices=BASES)
    base_preset: str | None = option(
        None,
        "parameter preset of the base: "
        + "; ".join(f"{b}: {', '.join(p)}" for b, p in BASE_PRESETS.items())
        + " (default: the file's base_params)",
        choices=PRESET_NAMES,
    )


def parse_args(
    argv: Sequence[str] | None, description: str, prog: str, residual: bool = False, **defaults
) -> TrainConfig:
    """The training configuration from ``argv``, checked before any work (one-line errors)."""
    cls = ResidualTrainConfig if residual else TrainConfig
    cfg = parse(cls, argv, description, prog=prog, checks=[check_config], defaults=defaults)
    cfg.command = shlex.join(["python", f"scripts/{prog}", *(sys.argv[1:] if argv is None else argv)])
    return TrainConfig(**{f.name: getattr(cfg, f.name) for f in dataclasses.fields(TrainConfig)})


def main(
    argv: Sequence[str] | None,
    description: str,
    prog: str,
    residual: bool = False,
    after: Callable[[TrainConfig, Path], None] | None = None,
    after_study: Callable[[TrainConfig, list[Path]], None] | None = None,
    hold: Callable[[str, str], AbstractContextManager] | None = None,
    seed_command: Sequence[str] | None = None,
    **defaults,
) -> Path:
    """Parse, train, then ``after(cfg, model_path)`` (the commands pass the shipping step); returns the model path.
    With ``--seeds``: train each seed in its own process, ``seed_command`` with the seed's flags
    (:mod:`agents.study`; the commands pass ``python -m <their module>``), then ``after_study(cfg, run_dirs)`` (the
    commands pass the study's evaluation); returns the study directory. ``hold(out, command)`` (the commands pass
    the evaluation layer's output lock) is held on ``--out`` while the run trains."""
    cfg = parse_args(argv, description, prog, residual, **defaults)
    with hold(cfg.out, cfg.command) if hold is not None else nullcontext():
        if cfg.seeds is not None:
            from .study import parse_seeds, train_seeds

            if seed_command is None:
                raise ValueError("a study (--seeds) needs the command that trains one seed (seed_command)")
            argv = list(sys.argv[1:] if argv is None else argv)
            runs = train_seeds(seed_command, argv, cfg.out, parse_seeds(cfg.seeds), cfg.jobs)
            if after_study is not None:
                after_study(cfg, runs)
            return Path(cfg.out)
        path = train(cfg)
    print(f"saved {path}")
    if after is not None:
        after(cfg, path)
    return path
