"""Margin-aware checkpoint selection: during training, keep the policy with the best worst case over the delay
cells, on validation seeds, relative to the cascade PID on the same seeds.

The cells (:data:`DELAY_CELLS`) are the training scenario with its actuation latency range shifted by +0, +10 and
+20 ms, and shifted by +10 ms on both the actuation and the sensing side. A policy's *delay score* is the largest
over the cells of its mean RMSE divided by the PID's (``math.inf`` if an episode crashes), so 1.0 means "no worse
than the PID anywhere"; the lowest score seen is kept. A recipe turns it on with its ``select`` key::

    select: {every: 500000, episodes: 8}

and it runs whatever the learning-curve settings are (``--eval-freq 0`` included). The policy training starts
from is scored first (a residual's base, an imitated controller), so the result is never worse on the validation
cells than where it started. The run's final ``model.zip`` is then the selected policy; ``meta.json`` records
the rule, every evaluation and the chosen step.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

from quad_attitude_env.delay_cells import DELAY_CELLS, cell_rmse, delay_cells, delay_score
from quad_attitude_env.scenarios import Scenario, make_scenario

VALIDATION_SEED = 10000
"""First validation seed of the selection (the evaluation seeds 0.. and fresh seeds 60000.. are never used)."""


@dataclasses.dataclass(frozen=True)
class SelectionRule:
    """A recipe's ``select`` entry: evaluate every ``every`` env steps on ``episodes`` validation seeds; with
    ``margin``, the score also counts the PID's measured delay margin over the policy's as one more ratio."""

    every: int = 500_000
    episodes: int = 8
    margin: bool = False

    def __post_init__(self) -> None:
        for name in ("every", "episodes"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < 1:
                raise ValueError(f"select.{name} must be an integer >= 1, got {value!r}")
        if not isinstance(self.margin, bool):
            raise ValueError(f"select.margin must be true or false, got {self.margin!r}")

    @classmethod
    def from_dict(cls, data: Mapping[str, Any] | None) -> SelectionRule | None:
        if data is None:
            return None
        unknown = sorted(set(data) - {f.name for f in dataclasses.fields(cls)})
        if unknown:
            raise ValueError(f"unknown select field(s) {unknown}; valid fields: ['episodes', 'every', 'margin']")
        return cls(**{k: v if k == "margin" else int(v) for k, v in data.items()})


class Selector:
    """Keeps the best-scoring policy of a run (:func:`delay_score` against the PID on the same seeds)."""

    def __init__(self, rule: SelectionRule, scenario: Scenario | str):
        from controllers import CascadePID
        from quad_attitude_env.env import QuadAttitudeEnv

        self.rule = rule
        self.scenario = make_scenario(scenario) if isinstance(scenario, str) else scenario
        self.cells = delay_cells(self.scenario)
        self.seeds = list(range(VALIDATION_SEED, VALIDATION_SEED + rule.episodes))
        env = QuadAttitudeEnv(self.scenario)
        pid = CascadePID.from_env(env)
        env.close()
        self.reference = cell_rmse(pid, self.cells, self.seeds)
        self.reference_margin = self._margin(pid) if rule.margin else None
        self.history: list[dict[str, Any]] = []
        self.best: dict[str, Any] | None = None

    def score(self, policy: Any, step: int) -> bool:
        """Evaluate ``policy`` at training step ``step``; True if it is the best so far."""
        rmse = cell_rmse(policy, self.cells, self.seeds)
        entry = {"step": int(step), "score": delay_score(rmse, self.reference), "rmse_mean_deg": rmse}
        if self.rule.margin:
            margin = self._margin(policy)
            entry["measured_delay_margin_s"] = margin
            entry["score"] = max(entry["score"], self.reference_margin / margin if margin > 0 else math.inf)
        self.history.append(entry)
        if self.best is None or entry["score"] < self.best["score"]:
            self.best = entry
            return True
        return False

    def _margin(self, policy: Any) -> float:
        from controllers.empirical_margins import measured_delay_margin

        return measured_delay_margin(policy, self.scenario)

    def record(self) -> dict[str, Any]:
        """The selection's provenance: the rule, the PID's cell RMSEs, every evaluation and the chosen step."""
        rule = "lowest worst-cell RMSE ratio to the PID over the delay cells, validation seeds" + (
            "; the PID's measured delay margin over the policy's counts as one more ratio" if self.rule.margin else "")
        return {"rule": rule, "reference_measured_delay_margin_s": self.reference_margin,
                "every": self.rule.every, "seeds": self.seeds, "cells": {k: list(v) for k, v in DELAY_CELLS.items()},
                "reference_rmse_mean_deg": self.reference, "history": self.history,
                "chosen": None if self.best is None else self.best["step"]}  # fmt: skip
