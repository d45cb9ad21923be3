"""Closed-loop verification of an exported C policy against the Python policy it was generated from.

Each side flies its own closed loop on identical seeds (:func:`quad_attitude_env.rollout.rollout_batch`); the
Python run's observations are then replayed through the C (one state per episode, in step order) and the
actions compared step by step up to each episode's end. Because a closed loop can amplify any rounding, the
Python policy is also flown with every action moved away from zero by the C's own error on the replay (its
largest |C − Python| action difference, at least ``1e-7``, about one float32 ulp): how far an error of the size the
C makes moves the Python policy's own episodes is the loop's sensitivity. Where it already moves an episode's RMSE
by more than the tolerance, or changes a crash, the loop is chaotic (limit cycles, saturation switching, high
gain): no float32 implementation can follow the float64 one there, and the check rests on the replayed actions.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from quad_attitude_env.metrics import episode_metrics
from quad_attitude_env.rollout import METRIC_SIGNALS, REFERENCE_RATE_SIGNALS, rollout_batch

from .writer import Recording

RMSE_TOL_DEG = 1e-3
"""Closed-loop agreement of the mean RMSE [deg]."""
REPLAY_TOL = 1e-4
"""Per-step agreement of the actions on the Python run's observations (normalized action units)."""
CRASH_STEP_TOL = 5
"""Steps by which the two sides' crashes of one episode may differ."""
PERTURBATION = 1e-7
"""Smallest action perturbation of the sensitivity run (≈ one float32 ulp of an action of order 1)."""
_RECORD = (*METRIC_SIGNALS, *REFERENCE_RATE_SIGNALS, "action")


class _Perturbed:
    """A policy whose actions are moved by ``delta`` away from zero (the sensitivity probe)."""

    def __init__(self, policy: Any, delta: float):
        self.policy, self.delta = policy, float(delta)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        action, state = self.policy.predict(observation, state, episode_start, deterministic)
        action = np.asarray(action, dtype=np.float64)
        return action + self.delta * np.sign(action), state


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
    """Max over seeds of |RMSE of the Python policy with its actions moved by the C's replay error (at least
    1e-7) − its own RMSE| [deg]."""
    sensitivity_crashes: bool
    """The perturbed Python run crashes in other episodes, or more than :data:`CRASH_STEP_TOL` steps apart."""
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
        """The Python loop itself, perturbed by an error of the C's size, moves an episode's RMSE by more than the
        tolerance or changes a crash: no float32 implementation can then match it in closed loop, and only the
        replay is checked."""
        return self.sensitivity_deg > RMSE_TOL_DEG or self.sensitivity_crashes

    @property
    def closed_loop_ok(self) -> bool:
        """Mean RMSE within :data:`RMSE_TOL_DEG` and the same crashes (within :data:`CRASH_STEP_TOL` steps)."""
        same_crashes = self.python_crashes == self.c_crashes and self.crash_step_gap <= CRASH_STEP_TOL
        return same_crashes and self.rmse_gap_deg <= RMSE_TOL_DEG

    @property
    def passed(self) -> bool:
        """Replayed actions within :data:`REPLAY_TOL`, and the closed loop agrees unless the loop is chaotic."""
        return self.replay_action_diff <= REPLAY_TOL and (self.closed_loop_ok or self.chaotic)

    def row(self) -> dict[str, Any]:
        extra = {"rmse_gap_deg": self.rmse_gap_deg, "chaotic": self.chaotic, "closed_loop_ok": self.closed_loop_ok}
        return {**asdict(self), **extra, "passed": self.passed}


def _rmse_and_crashes(trajs) -> tuple[np.ndarray, np.ndarray]:
    """Per episode: mean-axis RMSE [deg], and the crash step (−1 for no crash)."""
    rmse = np.array([episode_metrics(t)["rmse_mean_deg"] for t in trajs])
    crash = np.array([len(t.time) if t.terminated else -1 for t in trajs])
    return rmse, crash


def _crash_gap(a: np.ndarray, b: np.ndarray) -> tuple[bool, int]:
    """(same episodes crash, largest crash-step difference of the episodes both crash in)."""
    both = (a >= 0) & (b >= 0)
    return bool(np.array_equal(a >= 0, b >= 0)), int(np.abs(a[both] - b[both]).max()) if both.any() else 0


def replay(cpolicy: Any, rec: Recording, lengths: Sequence[int]) -> float:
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
    rec = Recording(policy)
    py = rollout_batch(rec, seeds=seeds, scenario=scenario, record=_RECORD)
    c = rollout_batch(cpolicy, seeds=seeds, scenario=scenario, record=_RECORD)
    py_rmse, py_crash = _rmse_and_crashes(py)
    c_rmse, c_crash = _rmse_and_crashes(c)
    _, gap = _crash_gap(py_crash, c_crash)
    diff = 0.0
    for a, b in zip(py, c):
        n = min(len(a.action), len(b.action))
        if n:
            diff = max(diff, float(np.abs(a.action[:n] - b.action[:n]).max()))
    replay_diff = replay(cpolicy, rec, [len(t.time) for t in py])
    sens, sens_crash = 0.0, False
    if sensitivity:
        probe = _Perturbed(policy, max(PERTURBATION, replay_diff))
        pert = rollout_batch(probe, seeds=seeds, scenario=scenario, record="metrics")
        pert_rmse, pert_crash = _rmse_and_crashes(pert)
        sens = float(np.abs(pert_rmse - py_rmse).max())
        same, pert_gap = _crash_gap(py_crash, pert_crash)
        sens_crash = not same or pert_gap > CRASH_STEP_TOL
    return Parity(
        policy=name,
        scenario=scenario,
        seeds=len(seeds),
        python_rmse_deg=float(py_rmse.mean()),
        c_rmse_deg=float(c_rmse.mean()),
        sensitivity_deg=sens,
        sensitivity_crashes=sens_crash,
        python_crashes=int((py_crash >= 0).sum()),
        c_crashes=int((c_crash >= 0).sum()),
        crash_step_gap=gap,
        closed_loop_action_diff=diff,
        replay_action_diff=replay_diff,
    )
