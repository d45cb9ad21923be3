"""Learned attitude controllers: PPO agents and residual RL on a classical base, behind the controllers'
``predict(observation, state=None, episode_start=None, deterministic=False) -> (action, state)``.

- :func:`load_agent` — ``"ppo"`` / ``"residual"`` (the models shipped in ``agents/pretrained/``), a run
  directory, a ``.zip`` or an exported ``.npz``; observation normalization is applied inside ``predict``. A shipped
  agent loads from the plain weights beside its zip, without torch (:mod:`agents.export`).
- :mod:`agents.training` — the training loop shared by ``scripts/train_ppo.py`` and ``scripts/train_residual.py``
  (hyperparameters in rl-zoo3's format in ``agents/hyperparams/``).
- :mod:`agents.residual` — :class:`~agents.residual.ResidualWrapper`, :class:`~agents.residual.ResidualPolicy`.
"""

from .loading import load_agent
from .policy import BUILTIN, PRETRAINED_DIR, LearnedAgent

__all__ = ["BUILTIN", "PRETRAINED_DIR", "LearnedAgent", "load_agent"]
