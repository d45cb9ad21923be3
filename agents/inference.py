"""Batch-invariant deterministic inference: the mean action of an SB3 MLP actor-critic policy in float64.

A torch forward pass in float32 gives a row a result that depends on how many rows are in the batch (BLAS picks
different kernels and blockings by shape), by ~1e-7; a closed loop amplifies that to visibly different episodes.
:class:`MlpMeanAction` computes SB3's deterministic action with arithmetic that is the same for every row: each
layer's output is ``b_i + Σ_j W_ij · x_j`` summed in the order ``j = 0, 1, …`` in float64 by a compiled loop over
the rows, then the activation elementwise. A row's result therefore depends only on that row, bit for bit,
whatever the batch size.

It covers the policy SB3's ``MlpPolicy`` builds for a 1-D ``Box`` observation and a ``Box`` action:

- the features extractor is ``FlattenExtractor`` (the observation as float, flattened), or the asymmetric
  actor's ``MaskedFlatten`` (:mod:`agents.asymmetric`), whose mask is folded into the first layer: the weights of
  the masked (privileged) inputs are zero, so the action does not depend on them;
- ``mlp_extractor.policy_net`` is a sequence of ``Linear`` layers and ``Tanh``/``ReLU`` activations;
- ``action_net`` is a ``Linear`` layer giving the Gaussian mean (``DiagGaussianDistribution``, no squashing);
- the action is clipped to the action space's bounds, as SB3's ``predict`` does;
- or SAC's / TQC's actor (``latent_pi`` layers, ``mu``, no gSDE): the mean squashed by ``tanh`` and mapped from
  [−1, 1] to the action bounds (``low + (a + 1)·(high − low)/2``, SB3's ``unscale_action``).

:meth:`MlpMeanAction.from_model` returns None for anything else (other extractors, activations, distributions,
squashed outputs, non-SB3 models); the caller then uses the model's own (torch) ``predict``.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

ACTIVATIONS = ("Identity", "Tanh", "ReLU")
"""The torch activation modules covered, by class name (applied elementwise with numpy's ``tanh`` and
``maximum``, whose value for an element does not depend on the array it is in)."""


def _affine_rows(x, wt, b, out):  # pragma: no cover - compiled by _compiled()
    """``out[r, i] = b[i] + Σ_j wt[j, i] · x[r, j]`` for each row ``r``, summed over ``j = 0, 1, …`` in that order
    (the outputs ``i`` of a row are independent, so the compiler vectorizes over them without reordering a
    sum); ``wt`` is the weight stored input-major, (in, out)."""
    d_in, d_out = wt.shape
    for r in range(x.shape[0]):
        acc = out[r]
        for i in range(d_out):
            acc[i] = b[i]
        for j in range(d_in):
            xj = x[r, j]
            w = wt[j]
            for i in range(d_out):
                acc[i] += w[i] * xj


@functools.cache
def _compiled():
    """:func:`_affine_rows` compiled with numba (imported on first use; the machine code is cached on disk)."""
    import numba

    return numba.njit(cache=True)(_affine_rows)


class MlpMeanAction:
    """The deterministic action of an SB3 ``ActorCriticPolicy`` MLP, row by row in float64 (see the module).

    ``layers`` are ``(W, b, activation)`` with ``W`` of shape (out, in) as torch stores it and ``activation`` a
    key of :data:`ACTIVATIONS`; ``low``/``high`` the action bounds the result is clipped to; ``squash``: the output
    goes through ``tanh`` and is mapped from [−1, 1] onto [low, high] first (SAC, TQC).
    ``__call__(obs)`` maps a batch ``(n, obs_dim)`` of (already normalized) observations to ``(n, act_dim)``
    float64 actions. The observation is first rounded to float32, as SB3 feeds it to torch.
    """

    def __init__(
        self, layers: list[tuple[np.ndarray, np.ndarray, str]], low: np.ndarray, high: np.ndarray, squash: bool = False
    ):
        if not layers:
            raise ValueError("layers must not be empty")
        self._layers: list[tuple[np.ndarray, np.ndarray, str]] = []
        width = int(np.shape(layers[0][0])[1])
        dims = [width]
        for k, (w, b, activation) in enumerate(layers):
            w, b = np.asarray(w, dtype=np.float64), np.asarray(b, dtype=np.float64)
            if w.ndim != 2 or w.shape[1] != dims[-1] or b.shape != (w.shape[0],):
                raise ValueError(f"layers[{k}]: weight {w.shape} and bias {b.shape} do not chain from {dims[-1]}")
            if activation not in ACTIVATIONS:
                raise ValueError(f"layers[{k}]: activation must be one of {list(ACTIVATIONS)}, got {activation!r}")
            self._layers.append((np.ascontiguousarray(w.T), b.copy(), activation))
            dims.append(w.shape[0])
        self.dims = tuple(dims)
        """Widths of the input, the hidden layers and the action."""
        self.obs_dim, self.act_dim = dims[0], dims[-1]
        self.low = np.broadcast_to(np.asarray(low, dtype=np.float64), (self.act_dim,)).copy()
        self.high = np.broadcast_to(np.asarray(high, dtype=np.float64), (self.act_dim,)).copy()
        self.squash = bool(squash)

    @classmethod
    def from_model(cls, model: Any) -> MlpMeanAction | None:
        """The mean action of an SB3 model's (``model.policy``) MLP, or None if the policy is not one this covers."""
        try:
            from gymnasium import spaces
            from stable_baselines3.common.distributions import DiagGaussianDistribution
            from stable_baselines3.common.policies import ActorCriticPolicy
            from stable_baselines3.common.torch_layers import FlattenExtractor
        except ImportError:
            return None
        policy = getattr(model, "policy", None)
        actor = getattr(policy, "actor", None)
        if _is_squashed_actor(actor):
            modules, extractor, squash = [*actor.latent_pi, actor.mu], actor.features_extractor, True
        elif isinstance(policy, ActorCriticPolicy) and not policy.squash_output:
            if type(policy.action_dist) is not DiagGaussianDistribution:
                return None
            modules = [*policy.mlp_extractor.policy_net, policy.action_net]
            extractor, squash = policy.pi_features_extractor, False
        else:
            return None
        obs_space, act_space = policy.observation_space, policy.action_space
        if not (isinstance(obs_space, spaces.Box) and len(obs_space.shape) == 1):
            return None
        if not (isinstance(act_space, spaces.Box) and len(act_space.shape) == 1):
            return None
        mask = None
        if type(extractor).__name__ == "MaskedFlatten" and type(extractor).__module__ == "agents.asymmetric":
            mask = extractor.mask.detach().cpu().double().numpy()
        elif type(extractor) is not FlattenExtractor:
            return None
        layers: list[tuple[np.ndarray, np.ndarray, str]] = []
        for module in modules:
            kind = type(module).__name__
            if kind == "Linear" and module.bias is not None:
                w = module.weight.detach().cpu().double().numpy()
                layers.append((w, module.bias.detach().cpu().double().numpy(), "Identity"))
            elif (
                kind in ACTIVATIONS
                and layers
                and layers[-1][2] == "Identity"
                and type(module).__module__.startswith("torch")
            ):
                layers[-1] = (*layers[-1][:2], kind)
            else:
                return None
        if layers[-1][2] != "Identity" or layers[-1][0].shape[0] != act_space.shape[0]:
            return None
        if mask is not None:
            layers[0] = (layers[0][0] * mask[None, :], *layers[0][1:])
        return cls(layers, act_space.low, act_space.high, squash)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float32)
        if x.ndim != 2 or x.shape[1] != self.obs_dim:
            raise ValueError(f"obs must have shape (n, {self.obs_dim}), got {x.shape}")
        h = np.ascontiguousarray(x, dtype=np.float64)
        affine = _compiled()
        for wt, b, activation in self._layers:
            out = np.empty((h.shape[0], wt.shape[1]))
            affine(h, wt, b, out)
            if activation == "Tanh":
                np.tanh(out, out=out)
            elif activation == "ReLU":
                np.maximum(out, 0.0, out=out)
            h = out
        if self.squash:
            h = self.low + 0.5 * (np.tanh(h) + 1.0) * (self.high - self.low)
        return np.clip(h, self.low, self.high)

    def __repr__(self) -> str:
        return f"MlpMeanAction({' → '.join(str(d) for d in self.dims)}{', tanh-squashed' if self.squash else ''})"


def _is_squashed_actor(actor: Any) -> bool:
    """SAC's or TQC's actor without gSDE (``latent_pi`` MLP, ``mu`` mean layer, ``tanh`` squashing)."""
    return (
        actor is not None
        and hasattr(actor, "latent_pi")
        and hasattr(actor, "mu")
        and not getattr(actor, "use_sde", True)
        and type(actor.mu).__name__ == "Linear"
    )
