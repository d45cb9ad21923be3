"""Margin-aware checkpoint selection: during training, keep the policy with the best worst case over the delay
cells, on validation seeds, relative to the cascade PID on the same seeds.

The cells (:data:`DELAY_CELLS`) are the training scenario with its actuation latency range shifted by +0, +10 and
+20 ms, and shifted by +10 ms on both the actuation and the sensing side. A policy's *delay score* is the largest
over the cells of its mean RMSE divided by the PID's (``math.inf`` if an episode crashes), so 1.0 means "no worse
than the PID anywhere"; the lowest score seen is kept. A recipe turns it on with its ``select`` key::

    select: {every: 500000, episodes: 8}

and it runs whatever the learning-curve settings are (``--eval-freq 0`` included). The run's final ``model.zip``
is then the selected policy; ``meta.json`` records the rule, every evaluation and the chosen step.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from quad_attitude_env.metrics import rmse_deg
from quad_attitude_env.rollout import METRICS, rollout_batch
from quad_attitude_env.scenarios import Scenario, make_scenario

VALIDATION_SEED = 10000
"""First validation seed of the selection (the evaluation seeds 0.. and fresh seeds 60000.. are never used)."""
DELAY_CELLS = {"nominal": (0.0, 0.0), "+10 ms": (0.010, 0.0), "+20 ms": (0.020, 0.0), "10 + 10 ms": (0.010, 0.010)}
"""Cell name → (extra actuation, extra sensing latency) [s] on top of the scenario's own ranges."""


@dataclasses.dataclass(frozen=True)
class SelectionRule:
    """A recipe's ``select`` entry: evaluate every ``every`` env steps on ``episodes`` validation seeds."""

    every: int = 500_000
    episodes: int = 8

    def __post_init__(self) -> None:
        for name in ("every", "episodes"):
            value = getattr(self, name)
            if int(value) != value or value < 1:
                raise ValueError(f"select.{name} must be an integer >= 1, got {value!r}")

    @classmethod
    def from_dict(cls, data: Mapping[str, Any] | None) -> SelectionRule | None:
        if data is None:
            return None
        unknown = sorted(set(data) - {f.name for f in dataclasses.fields(cls)})
        if unknown:
            raise ValueError(f"unknown select field(s) {unknown}; valid fields: ['episodes', 'every']")
        return cls(**{k: int(v) for k, v in data.items()})


def delay_cells(scenario: Scenario) -> dict[str, Scenario]:
    """The :data:`DELAY_CELLS` of ``scenario``: its latency ranges shifted (enabled if it was off)."""
    latency = scenario.disturbances.latency
    (a_lo, a_hi), (s_lo, s_hi) = latency.ranges()
    out = {}
    for name, (da, ds) in DELAY_CELLS.items():
        if not (da or ds):
            out[name] = scenario
            continue
        shifted = {"enabled": True, "actuation_s": (a_lo + da, a_hi + da), "sensing_s": (s_lo + ds, s_hi + ds)}
        out[name] = dataclasses.replace(make_scenario(scenario, disturbances={"latency": shifted}),
                                        name=f"{scenario.name}/{name}")  # fmt: skip
    return out


def cell_rmse(policy: Any, cells: Mapping[str, Scenario], seeds: Sequence[int]) -> dict[str, float]:
    """Mean RMSE [deg] of ``policy`` per cell over ``seeds`` (``math.inf`` for a cell with a crash)."""
    out = {}
    for name, scenario in cells.items():
        trajs = rollout_batch(policy, None, list(seeds), scenario=scenario, record=METRICS)
        crashed = any(t.terminated for t in trajs)
        out[name] = math.inf if crashed else float(np.mean([np.mean(rmse_deg(t.angle_error)) for t in trajs]))
    return out


def delay_score(rmse: Mapping[str, float], reference: Mapping[str, float]) -> float:
    """The worst ratio over the cells of ``rmse`` to ``reference`` (the PID's)."""
    return max(rmse[c] / reference[c] for c in reference)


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
        self.reference = cell_rmse(CascadePID.from_env(env), self.cells, self.seeds)
        env.close()
        self.history: list[dict[str, Any]] = []
        self.best: dict[str, Any] | None = None

    def score(self, policy: Any, step: int) -> bool:
        """Evaluate ``policy`` at training step ``step``; True if it is the best so far."""
        rmse = cell_rmse(policy, self.cells, self.seeds)
        entry = {"step": int(step), "score": delay_score(rmse, self.reference), "rmse_mean_deg": rmse}
        self.history.append(entry)
        if self.best is None or entry["score"] < self.best["score"]:
            self.best = entry
            return True
        return False

    def record(self) -> dict[str, Any]:
        """The selection's provenance: the rule, the PID's cell RMSEs, every evaluation and the chosen step."""
        return {"rule": "lowest worst-cell RMSE ratio to the PID over the delay cells, validation seeds",
                "every": self.rule.every, "seeds": self.seeds, "cells": {k: list(v) for k, v in DELAY_CELLS.items()},
                "reference_rmse_mean_deg": self.reference, "history": self.history,
                "chosen": None if self.best is None else self.best["step"]}  # fmt: skip
