"""RecurrentPPO (sb3-contrib, LSTM policy) behind the same ``predict`` as :class:`~agents.policy.LearnedAgent`."""

from __future__ import annotations

from typing import Any

import numpy as np

from .policy import LearnedAgent


class _LstmCall:
    """The model seen by :meth:`LearnedAgent.predict`: a ``predict(obs, deterministic)`` that runs the LSTM
    policy from the agent's current hidden state and keeps the new one."""

    def __init__(self, model: Any):
        self.model = model
        self.observation_space, self.action_space = model.observation_space, model.action_space
        self.hidden: tuple[np.ndarray, np.ndarray] | None = None
        self.starts: np.ndarray | None = None

    def predict(self, observation, deterministic: bool = False):
        action, self.hidden = self.model.predict(
            observation, state=self.hidden, episode_start=self.starts, deterministic=deterministic
        )
        return action, self.hidden


class RecurrentAgent(LearnedAgent):
    """:class:`~agents.policy.LearnedAgent` of a ``RecurrentPPO`` model. ``state`` is ``(history memory,
    (h, c))``: the training wrappers' memory and the LSTM's hidden and cell states (each (layers, n, units)),
    per row; rows with ``episode_start`` True (or a ``None`` state) start from zero."""

    def __init__(self, model: Any, *args, **kwargs):
        super().__init__(_LstmCall(model), *args, **kwargs)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = False):
        n = 1 if np.ndim(observation) == 1 else len(observation)
        memory, hidden = (None, None) if state is None else state
        starts = np.ones(n, bool) if hidden is None else np.zeros(n, bool)
        if episode_start is not None:
            starts = starts | np.asarray(episode_start, dtype=bool).reshape(n)
        call = self.model
        call.hidden, call.starts = hidden, starts
        action, memory = super().predict(observation, memory, episode_start, deterministic)
        return action, (memory, call.hidden)

    def jacobians(self, observation, state):
        """A recurrent policy is not linearized here: its LSTM state is not an input this package differentiates."""
        from controllers.linear import NotLinearizable

        raise NotLinearizable(
            "a RecurrentPPO (LSTM) policy is not linearized: its hidden state is not differentiated here; "
            "its empirical margins (controllers.empirical_margins) still apply"
        )
