"""Learned attitude controllers: PPO agents and residual RL on a classical base, behind the controllers'
``predict(observation, state=None, episode_start=None, deterministic=False) -> (action, state)``.

- :func:`load_agent` — ``"ppo"`` / ``"residual"`` (the models shipped in ``agents/pretrained/``), a run
  directory or a ``.zip``; observation normalization is applied inside ``predict``.
- :mod:`agents.training` — the training loop shared by ``scripts/train_ppo.py`` and ``scripts/train_residual.py``
  (hyperparameters in rl-zoo3's format in ``agents/hyperparams/``).
- :mod:`agents.residual` — :class:`~agents.residual.ResidualWrapper`, :class:`~agents.residual.ResidualPolicy`.
"""

from .loading import load_agent
from .policy import BUILTIN, PRETRAINED_DIR, LearnedAgent

__all__ = ["BUILTIN", "PRETRAINED_DIR", "LearnedAgent", "load_agent"]
