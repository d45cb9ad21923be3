"""Train PPO on QuadAttitude-v0: the command ``quad-attitude-train`` and ``scripts/train_ppo.py`` (logic in
:mod:`agents.training`). Examples::

python scripts/train_ppo.py --scenario default --timesteps 1000000 --seed 0 --out runs/ppo
python scripts/train_ppo.py --out runs/ppo --resume          # continue a killed run
python scripts/train_ppo.py ... --ship ppo_default           # also write agents/pretrained/ppo_default.*
python scripts/train_ppo.py --hyperparams fast --seeds 0-4 --out runs/fast   # a training-seed study
"""

from __future__ import annotations

import dataclasses
import functools
import sys
from pathlib import Path

from agents.cli import main as train_main
from agents.cli import parse_args
from agents.config import TrainConfig
from quad_attitude_env.cli import fail
from quad_attitude_env.evaluation.outputs import OutputInUse, OutputMismatch, claim, default_out
from quad_attitude_env.evaluation.preflight import StudyImportError, check_study_imports
from quad_attitude_env.extras import require_extra

DESCRIPTION = """\
Train a PPO agent on QuadAttitude-v0 with the hyperparameters of an rl-zoo3 file (agents/hyperparams/). Writes
OUT/model.zip, vecnormalize.pkl, meta.json (provenance), checkpoints/ (resumable with --resume),
learning_curve.csv (deterministic RMSE on seeds 10000+) and TensorBoard logs; with --ship also the model, its
evaluation against the classical baselines and its learning curve in agents/pretrained/. At the end it prints
the trained agent's evaluation beside the PID (seeds 0..7 of the training scenario).

Default OUT: follows from the configuration (runs/ppo, runs/residual for the default run of each script, else
runs/<that>-<what differs>-<hash>). An OUT that holds a run of a different configuration is refused; --force
writes into it anyway (--resume may extend the budget: --timesteps, --max-wall-s).
"""
NOT_CONFIGURATION = ("out", "command", "resume", "jobs", "progress", "verbose", "ship", "ship_scenarios",
                     "torch_threads")  # fmt: skip
"""Options that do not change what a run directory holds."""
BUDGET = ("timesteps", "max_wall_s")
"""Options a resumed run may change."""


def run_configuration(cfg: TrainConfig, prog: str) -> dict:
    """What decides a training run directory's contents: the script and every option but
    :data:`NOT_CONFIGURATION`."""
    fields = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg) if f.name not in NOT_CONFIGURATION}
    if fields.get("airframe") is None:  # the paper vehicle's runs keep the --out and configuration they had
        fields.pop("airframe", None)
    return {"command": prog, **fields}


def ship_after_training(cfg: TrainConfig, model: Path) -> None:
    """Print the final evaluation of the run; with ``--ship``: copy the run into ``agents/pretrained/`` with its
    evaluation (the evaluation layer)."""
    from quad_attitude_env.evaluation.shipping import final_evaluation

    print(final_evaluation(model.parent), flush=True)
    if cfg.ship:
        from quad_attitude_env.evaluation.shipping import ship

        print(f"shipped {ship(model.parent, cfg.ship, scenarios=tuple(cfg.ship_scenarios))}")


def study_after_training(cfg: TrainConfig, runs: list[Path]) -> None:
    """With ``--seeds``: ``OUT/study.json``/``study.md``/learning curves; with ``--ship`` also the selected seed."""
    from quad_attitude_env.evaluation.study import write_study

    study = write_study(cfg.out, runs)
    print(Path(cfg.out, "study.md").read_text())
    if cfg.ship:
        from quad_attitude_env.evaluation.shipping import ship

        run = Path(study["runs"][f"seed_{study['selected_seed']}"]["dir"])
        shipped = ship(run, cfg.ship, scenarios=tuple(cfg.ship_scenarios), study=study)
        print(f"shipped {shipped} (seed {study['selected_seed']})")


def run(description: str, prog: str, module: str, **defaults) -> None:
    """A training command's entry point: :func:`agents.cli.main` with the shipping and study steps and the ``--out``
    lock and configuration check (``--force``); a default ``--out`` from the configuration; a held or
    mismatched ``--out`` ends the command with one line, and so does a study whose report could not be made
    (:func:`~quad_attitude_env.evaluation.preflight.check_study_imports`, before the first seed trains) and an
    install without the ``[train]`` extra (:func:`~quad_attitude_env.extras.require_extra`, before anything but
    ``--help``). ``module`` is the command's own module: a study runs each seed as ``python -m module ...``."""
    argv = sys.argv[1:]
    force = "--force" in argv
    argv = [a for a in argv if a != "--force"]
    residual = bool(defaults.get("residual"))
    options = {k: v for k, v in defaults.items() if k != "residual"}
    if "-h" not in argv and "--help" not in argv:
        require_extra("train", "training", command=True)
        cfg = parse_args(argv, description, prog, residual, **options)
        config = run_configuration(cfg, prog)
        if not any(a == "--out" or a.startswith("--out=") for a in argv):
            default_run = run_configuration(parse_args([], description, prog, residual, **options), prog)
            argv = [*argv, "--out", default_out(options.get("out", "runs/ppo"), config, default_run)]
            config = run_configuration(parse_args(argv, description, prog, residual, **options), prog)
        hold = functools.partial(_hold, config=config, force=force, resume="--resume" in argv)
        if cfg.seeds is not None:
            try:
                check_study_imports()
            except StudyImportError as exc:
                fail(str(exc), prog)
    else:
        hold = claim
    try:
        train_main(argv, description, prog, residual=residual, after=ship_after_training,
                   after_study=study_after_training, hold=hold, seed_command=[sys.executable, "-m", module],
                   **options)  # fmt: skip
    except (OutputInUse, OutputMismatch) as exc:
        fail(str(exc), prog)


def _hold(out: str, command: str, config: dict, force: bool, resume: bool):
    return claim(out, command, config=config, force=force, ignore=BUDGET if resume else ())


def main() -> None:
    """``quad-attitude-train`` (``scripts/train_ppo.py``): train PPO with the options of ``sys.argv``."""
    run(DESCRIPTION, "train_ppo.py", "agents.commands.train", hyperparams="ppo", out="runs/ppo")


if __name__ == "__main__":
    main()
