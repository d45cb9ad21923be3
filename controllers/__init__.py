"""Classical attitude controllers behind SB3's ``PolicyPredictor`` interface.

- :class:`PPNPICascade` / :class:`PPNPIParams` — the seed paper's prescribed-performance nonlinear PI cascade
  (``PPNPIParams.paper()``, the default of ``PPNPICascade.from_env``) and its retuned fix, robust
  (``PPNPIParams.tuned()``) or nominal-only (``PPNPIParams.nominal()``); see :mod:`controllers.ppn_pi` for what
  the paper's gains do on our plant.
- :class:`CascadePID` / :class:`PIDParams` — PX4-style cascade PID, gains tuned on ``default``: robust
  (``PIDParams.tuned()``, the default of ``CascadePID.from_env``) or nominal-only (``PIDParams.nominal()``).

- :mod:`controllers.laws` — the one registry of classical laws (:class:`Law`: class, presets, policy names,
  search space, C block, ONNX law, analytic loop, residual base); every consumer reads it.
- :func:`stability_margins` — gain, phase, delay and disk margins of each axis's loop for any policy, linearized at
  its hover operating point (:mod:`controllers.linear`; the model-free measurement is
  :mod:`controllers.empirical_margins`).

Both controllers take one observation or a batch and keep per-env memory in the returned ``state``
(:mod:`controllers.base`), so ``stable_baselines3.common.evaluation.evaluate_policy`` runs them like a PPO model.
"""

from .base import TUNED_GAINS_PATH, BatchController
from .laws import LAWS, Law, law_named, law_of, register

# The laws register in import order, and the evaluation lists their policies in that order.
# isort: off
from .ppn_pi import PPNPICascade, PPNPIParams, gamma, rho
from .pid import CascadePID, PIDParams
from .indi import INDIController, INDIParams

# isort: on

__all__ = [
    "TUNED_GAINS_PATH",
    "BatchController",
    "LAWS",
    "Law",
    "law_named",
    "law_of",
    "register",
    "CascadePID",
    "PIDParams",
    "INDIController",
    "INDIParams",
    "PPNPICascade",
    "PPNPIParams",
    "gamma",
    "rho",
    "stability_margins",
]


def __getattr__(name: str):
    """``stability_margins`` is imported on first use (python-control and scipy take ~1 s to import)."""
    if name == "stability_margins":
        from .linear import stability_margins

        return stability_margins
    raise AttributeError(f"module 'controllers' has no attribute {name!r}")
