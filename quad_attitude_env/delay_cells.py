"""The delay cells: a scenario with extra loop delay on top of its own latency model, and a policy's worst-case
RMSE ratio to a reference over them (the delay score that margin-aware selection and the delay trade-off use).

The cells (:data:`DELAY_CELLS`) are the scenario with its actuation latency range shifted by +0, +10 and +20 ms,
and shifted by +10 ms on both the actuation and the sensing side.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .metrics import control_effort, rmse_deg
from .rollout import METRICS, rollout_batch
from .scenarios import Scenario, make_scenario

DELAY_CELLS = {"nominal": (0.0, 0.0), "+10 ms": (0.010, 0.0), "+20 ms": (0.020, 0.0), "10 + 10 ms": (0.010, 0.010)}
"""Cell name → (extra actuation, extra sensing latency) [s] on top of the scenario's own ranges."""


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


def cell_episodes(policy: Any, cells: Mapping[str, Scenario], seeds: Sequence[int]) -> dict[str, dict[str, list]]:
    """Per cell: per-episode RMSE [deg], RMS commanded torque [N·m] and crash flags of ``policy`` over ``seeds``."""
    out = {}
    for name, scenario in cells.items():
        trajs = rollout_batch(policy, None, list(seeds), scenario=scenario, record=METRICS)
        out[name] = {
            "rmse_deg": [float(np.mean(rmse_deg(t.angle_error))) for t in trajs],
            "effort": [control_effort(t.torque_cmd, t.dt) for t in trajs],
            "crashed": [int(t.terminated) for t in trajs],
        }
    return out


def cell_rmse(policy: Any, cells: Mapping[str, Scenario], seeds: Sequence[int]) -> dict[str, float]:
    """Mean RMSE [deg] of ``policy`` per cell over ``seeds`` (``math.inf`` for a cell with a crash)."""
    episodes = cell_episodes(policy, cells, seeds)
    return {name: math.inf if any(e["crashed"]) else float(np.mean(e["rmse_deg"])) for name, e in episodes.items()}


def delay_score(rmse: Mapping[str, float], reference: Mapping[str, float]) -> float:
    """The worst ratio over the cells of ``rmse`` to ``reference`` (the PID's)."""
    return max(rmse[c] / reference[c] for c in reference)
