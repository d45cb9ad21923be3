"""Evaluation: many policies on identical seeds, their statistics, reports, figures, and the name registry.

It sits above the env core, the controllers and the agents: the episode loop and the per-episode metrics it
uses are :mod:`quad_attitude_env.rollout` and :mod:`quad_attitude_env.metrics`.

- :mod:`.run` — :func:`evaluate` → :class:`Results` (``episodes.csv`` rows, trajectories, configuration);
- :mod:`.registry` — :func:`make_policy` (built-in names, saved agents, ``module:attr`` specs), asking the
  policy providers that ``controllers`` and ``agents`` register (:mod:`quad_attitude_env.providers`): the
  evaluation imports neither;
- :mod:`.statistics`, :mod:`.reports`, :mod:`.plots` — bootstrap and IQM, the summary and its files, figures;
- :mod:`.shipping` — a trained agent's evaluation against the baselines, written beside the shipped model;
- :mod:`.imports` — the import graph and the layer rules (``python -m quad_attitude_env.evaluation.imports``).

>>> from quad_attitude_env.evaluation import evaluate
>>> results = evaluate(["pid", "ppn_pi"], scenario="seed", seeds=range(5))  # doctest: +SKIP
>>> results.column("rmse_roll_deg", policy="pid")  # doctest: +SKIP
"""

from ..rollout import Trajectory, rollout, rollout_batch
from .registry import available_policies, make_policy
from .run import BACKENDS, PolicyError, Results, evaluate

__all__ = [
    "BACKENDS",
    "BUILTIN_POLICIES",
    "PolicyError",
    "Results",
    "Trajectory",
    "available_policies",
    "evaluate",
    "make_policy",
    "rollout",
    "rollout_batch",
]


def __getattr__(name: str):
    """``BUILTIN_POLICIES``: every built-in policy name, asked of the providers on access."""
    if name == "BUILTIN_POLICIES":
        from . import registry

        return registry.BUILTIN_POLICIES
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
