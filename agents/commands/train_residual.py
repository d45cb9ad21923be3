"""Train a residual PPO agent on top of a classical controller: the command ``quad-attitude-train-residual`` and
``scripts/train_residual.py`` (logic in :mod:`agents.training`). Examples::

python scripts/train_residual.py --scenario default --timesteps 300000 --seed 0 --out runs/residual
python scripts/train_residual.py --base pid --base-preset tuned --out runs/residual_pid
python scripts/train_residual.py --out runs/residual --resume
"""

from __future__ import annotations

from .train import run

DESCRIPTION = """\
Train a residual agent: PPO learns a bounded correction beta * residual on top of a classical base controller
(applied action clip(base + beta * residual, -1, 1); the untrained agent is exactly the base). The base, its
parameters and beta come from the hyperparameter file's ResidualWrapper entry; --base and --base-preset replace
them. Writes the same run directory as train_ppo.py; with --ship also agents/pretrained/<SHIP>.*.
"""


def main() -> None:
    """``quad-attitude-train-residual`` (``scripts/train_residual.py``): train a residual agent with the options of
    ``sys.argv``."""
    run(DESCRIPTION, "train_residual.py", "agents.commands.train_residual", residual=True, hyperparams="residual",
        out="runs/residual")


if __name__ == "__main__":
    main()
