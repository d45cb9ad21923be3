"""The project's commands, installed with the package as console entry points (``[project.scripts]`` in
``pyproject.toml``): each module holds one command's options and its ``main``; ``scripts/<name>.py`` in a checkout
only calls that ``main``.

- :mod:`agents.commands.evaluate` — ``quad-attitude-evaluate`` (``scripts/evaluate.py``);
- :mod:`agents.commands.train` — ``quad-attitude-train`` (``scripts/train_ppo.py``);
- :mod:`agents.commands.train_residual` — ``quad-attitude-train-residual`` (``scripts/train_residual.py``);
- :mod:`agents.commands.tune` — ``quad-attitude-tune`` (``scripts/tune_controllers.py``);
- :mod:`agents.commands.export` — ``quad-attitude-export`` (``scripts/export.py``).

In the layer rules (:mod:`quad_attitude_env.evaluation.imports`) this package is the ``scripts`` layer: it may
import every other layer, and nothing in the package imports it.
"""
