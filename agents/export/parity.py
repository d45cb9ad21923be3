"""Closed-loop verification of an exported C policy against the Python policy it was generated from.

Each side flies its own closed loop on identical seeds (:func:`quad_attitude_env.rollout.rollout_batch`); the
Python run's observations are then replayed through the C (one state per episode, in step order) and the
actions compared step by step up to each episode's end. Because a closed loop can amplify any rounding, the
Python policy is also flown with its actions scaled by ``1 + 1e-7`` (about one float32 ulp): how far that moves
its own RMSE is the loop's sensitivity, the floor below which no float32 implementation can agree.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from quad_attitude_env.metrics import episode_metrics
from quad_attitude_env.rollout import METRIC_SIGNALS, REFERENCE_RATE_SIGNALS, rollout_batch

RMSE_TOL_DEG = 1e-3
"""Closed-loop agreement of the mean RMSE [deg]."""
REPLAY_TOL = 1e-4
"""Per-step agreement of the actions on the Python run's observations (normalized action units)."""
CRASH_STEP_TOL = 5
"""Steps by which the two sides' crashes of one episode may differ."""
PERTURBATION = 1e-7
"""Relative action perturbation of the sensitivity run (≈ one float32 ulp)."""
_RECORD = (*METRIC_SIGNALS, *REFERENCE_RATE_SIGNALS, "action")


class _Recording:
    """A policy that records the observation batches it is given and the actions it returns."""

    def __init__(self, policy: Any):
        self.policy, self.obs, self.actions, self.starts = policy, [], [], []

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        action, state = self.policy.predict(observation, state, episode_start, deterministic)
        self.obs.append(np.array(observation, dtype=np.float32))
        self.actions.append(np.array(action, dtype=np.float64).reshape(-1, 3))
        self.starts.append(np.array(episode_start, dtype=bool).reshape(-1))
        return action, state


class _Perturbed:
    """A policy whose actions are scaled by ``1 + eps`` (the sensitivity probe)."""

    def __init__(self, policy: Any, eps: float):
        self.policy, self.factor = policy, 1.0 + eps

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        action, state = self.policy.predict(observation, state, episode_start, deterministic)
        return np.asarray(action, dtype=np.float64) * self.factor, state


@dataclass
class Parity:
    """One policy × scenario: what each side did over the seeds, and whether the C passes."""

    policy: str
    scenario: str
    seeds: int
    python_rmse_deg: float
    """Mean over seeds of the episode's mean-axis RMSE, Python policy [deg]."""
    c_rmse_deg: float
    sensitivity_deg: float
    """|mean RMSE of the Python policy with its actions × (1 + 1e-7) − its own| [deg]."""
    python_crashes: int
    c_crashes: int
    crash_step_gap: int
    """Largest difference of the crash step of an episode both sides crashed in."""
    closed_loop_action_diff: float
    """Max |action difference| over the steps both closed loops flew."""
    replay_action_diff: float
    """Max |C action − Python action| on the Python run's observations."""

    @property
    def rmse_gap_deg(self) -> float:
        return abs(self.c_rmse_deg - self.python_rmse_deg)

    @property
    def chaotic(self) -> bool:
        """The Python loop itself moves by more than the tolerance under a one-ulp perturbation."""
        return self.sensitivity_deg > RMSE_TOL_DEG

    @property
    def passed(self) -> bool:
        same_crashes = self.python_crashes == self.c_crashes and self.crash_step_gap <= CRASH_STEP_TOL
        rmse_ok = self.rmse_gap_deg <= RMSE_TOL_DEG or self.chaotic
        return same_crashes and rmse_ok and self.replay_action_diff <= REPLAY_TOL

    def row(self) -> dict[str, Any]:
        return {**asdict(self), "rmse_gap_deg": self.rmse_gap_deg, "chaotic": self.chaotic, "passed": self.passed}


def _rmse_and_crashes(trajs) -> tuple[float, np.ndarray]:
    rmse = float(np.mean([episode_metrics(t)["rmse_mean_deg"] for t in trajs]))
    crash = np.array([len(t.time) if t.terminated else -1 for t in trajs])
    return rmse, crash


def replay(cpolicy: Any, rec: _Recording, lengths: Sequence[int]) -> float:
    """Max |C − Python| action over the recorded observation batches, each row up to its episode's length."""
    state, worst = None, 0.0
    for k, (obs, action, start) in enumerate(zip(rec.obs, rec.actions, rec.starts)):
        c_action, state = cpolicy.predict(obs, state, start)
        live = np.asarray(lengths) > k
        if live.any():
            worst = max(worst, float(np.abs(np.asarray(c_action, np.float64)[live] - action[live]).max()))
    return worst


def check(
    policy: Any, cpolicy: Any, scenario: str, seeds: Sequence[int], name: str = "", sensitivity: bool = True
) -> Parity:
    """Fly ``policy`` and its compiled C ``cpolicy`` on ``scenario`` for ``seeds``; compare (see the module)."""
    seeds = list(seeds)
    rec = _Recording(policy)
    py = rollout_batch(rec, seeds=seeds, scenario=scenario, record=_RECORD)
    c = rollout_batch(cpolicy, seeds=seeds, scenario=scenario, record=_RECORD)
    py_rmse, py_crash = _rmse_and_crashes(py)
    c_rmse, c_crash = _rmse_and_crashes(c)
    both = (py_crash >= 0) & (c_crash >= 0)
    gap = int(np.abs(py_crash[both] - c_crash[both]).max()) if both.any() else 0
    diff = 0.0
    for a, b in zip(py, c):
        n = min(len(a.action), len(b.action))
        if n:
            diff = max(diff, float(np.abs(a.action[:n] - b.action[:n]).max()))
    sens = 0.0
    if sensitivity:
        pert = rollout_batch(_Perturbed(policy, PERTURBATION), seeds=seeds, scenario=scenario, record="metrics")
        sens = abs(_rmse_and_crashes(pert)[0] - py_rmse)
    return Parity(
        policy=name,
        scenario=scenario,
        seeds=len(seeds),
        python_rmse_deg=py_rmse,
        c_rmse_deg=c_rmse,
        sensitivity_deg=sens,
        python_crashes=int((py_crash >= 0).sum()),
        c_crashes=int((c_crash >= 0).sum()),
        crash_step_gap=gap,
        closed_loop_action_diff=diff,
        replay_action_diff=replay(cpolicy, rec, [len(t.time) for t in py]),
    )
