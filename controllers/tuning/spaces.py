"""The search spaces of the registered laws (:attr:`controllers.laws.Law.space`) and where a search starts
(see :mod:`controllers.tuning`)."""

from __future__ import annotations

import dataclasses

from ..base import load_tuned
from ..laws import LAWS, LiveView
from ..space import SearchSpace

# ---- search spaces ----------------------------------------------------------------------------------------
SPACES = LiveView(lambda: {name: law.space for name, law in LAWS.items() if law.space is not None})
"""The search space of every registered law that has one (:attr:`controllers.laws.Law.space`), by law name."""
STARTS = ("default", "margins")
"""Where a search is centred: the space's own start gains, or the controller's margin-tuned set."""


def search_space(config: TuningConfig) -> SearchSpace:  # noqa: F821  (.study's, which imports this module)
    """The search space of ``config``: :data:`SPACES` of its controller, centred (and started) on the space's
    start gains (``start="default"``) or on the controller's margin-tuned set (``"margins"``: entry
    ``<controller>_margins`` of the shipped gains file; a linear design the simulation criterion then
    robustifies, the same rule for every controller)."""
    space = SPACES[config.controller]
    if config.start == "default":
        return space
    params = space.start.from_dict(load_tuned(f"{config.controller}_{config.start}"))
    return dataclasses.replace(space, start=params)
