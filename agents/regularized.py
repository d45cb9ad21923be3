"""An actor whose feedback gain is penalized while PPO trains it: the spatial smoothness term of CAPS (Mysore et
al., ICRA 2021) in its gain form.

The penalty is ``gain_penalty · E‖μ(s + δ) − μ(s)‖² / gain_sigma²`` with ``δ ~ N(0, gain_sigma² I)`` on the
(normalized) observations of each PPO minibatch, a Monte-Carlo estimate of the squared Frobenius norm of the mean
action's Jacobian ``‖∂μ/∂s‖²_F``: the policy's loop gain, which is what sets its delay margin (agents with large
gains win nominally and lose under delay). Its gradient is added to the PPO loss's just before every optimizer
step, after SB3's gradient clipping. The actor is the plain MLP, so export, linearization and loading are those
of any PPO agent. A recipe selects it by class path::

    policy: 'agents.regularized.GainPenaltyPolicy'
    policy_kwargs: "dict(gain_penalty=0.01, gain_sigma=0.05, net_arch=...)"
"""

from __future__ import annotations

from typing import Any

import torch as th
from stable_baselines3.common.policies import ActorCriticPolicy

from .residual import ZeroInitMlpPolicy


class GainPenaltyPolicy(ActorCriticPolicy):
    """SB3's actor-critic MLP policy with the CAPS spatial gain penalty on its mean action.

    ``gain_penalty`` (≥ 0, dimensionless) weighs the penalty; ``gain_sigma`` (> 0, in normalized observation
    units) is the perturbation's standard deviation; ``gain_samples`` (≥ 1) caps how many observations of a
    minibatch it is estimated on.
    """

    def __init__(
        self, *args: Any, gain_penalty: float = 0.0, gain_sigma: float = 0.05, gain_samples: int = 1024, **kwargs
    ):
        if not gain_penalty >= 0:
            raise ValueError(f"gain_penalty must be >= 0, got {gain_penalty!r}")
        if not gain_sigma > 0:
            raise ValueError(f"gain_sigma must be > 0, got {gain_sigma!r}")
        if int(gain_samples) != gain_samples or gain_samples < 1:
            raise ValueError(f"gain_samples must be an integer >= 1, got {gain_samples!r}")
        self.gain_penalty, self.gain_sigma, self.gain_samples = (
            float(gain_penalty),
            float(gain_sigma),
            int(gain_samples),
        )
        self._batch_obs: th.Tensor | None = None
        self.last_gain_penalty = 0.0
        """The penalty's value [dimensionless, before ``gain_penalty``] at the last optimizer step."""
        super().__init__(*args, **kwargs)
        self.optimizer.register_step_pre_hook(self._add_gain_gradient)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(gain_penalty=self.gain_penalty, gain_sigma=self.gain_sigma, gain_samples=self.gain_samples)
        return data

    def evaluate_actions(self, obs: th.Tensor, actions: th.Tensor):
        self._batch_obs = obs
        return super().evaluate_actions(obs, actions)

    def mean_action(self, obs: th.Tensor) -> th.Tensor:
        """The actor's mean action μ(s) for a batch of (normalized) observations."""
        latent_pi = self.mlp_extractor.forward_actor(self.extract_features(obs, self.pi_features_extractor))
        return self.action_net(latent_pi)

    def gain_estimate(self, obs: th.Tensor) -> th.Tensor:
        """The Monte-Carlo estimate of ``E‖∂μ/∂s‖²_F`` over ``obs`` (one perturbation per observation)."""
        obs = obs[: self.gain_samples]
        delta = th.randn_like(obs) * self.gain_sigma
        change = self.mean_action(obs + delta) - self.mean_action(obs)
        return (change**2).sum(dim=-1).mean() / self.gain_sigma**2

    def _add_gain_gradient(self, optimizer, args, kwargs) -> None:
        if self.gain_penalty == 0.0 or self._batch_obs is None or not self.training:
            return
        with th.enable_grad():
            penalty = self.gain_estimate(self._batch_obs.detach())
            (self.gain_penalty * penalty).backward()
        self.last_gain_penalty = float(penalty.detach())
        self._batch_obs = None


class ZeroInitGainPenaltyPolicy(GainPenaltyPolicy, ZeroInitMlpPolicy):
    """:class:`GainPenaltyPolicy` whose action mean starts at exactly zero, for a residual: the untrained agent is
    its base, and the correction's feedback gain is priced from the first update."""
