"""Batch-invariant deterministic inference: the mean action of an SB3 MLP actor-critic policy in float64.

A torch forward pass in float32 gives a row a result that depends on how many rows are in the batch (BLAS picks
different kernels and blockings by shape), by ~1e-7; a closed loop amplifies that to visibly different episodes.
:class:`MlpMeanAction` computes SB3's deterministic action row by row in a compiled loop whose arithmetic is the
same for every row: each output is ``b_i + Σ_j W_ij · x_j`` summed in the order ``j = 0, 1, …`` in float64, then
the activation. A row's result therefore depends only on that row, bit for bit, whatever the batch size.

It covers the policy SB3's ``MlpPolicy`` builds for a 1-D ``Box`` observation and a ``Box`` action:

- the features extractor is ``FlattenExtractor`` (the observation as float, flattened);
- ``mlp_extractor.policy_net`` is a sequence of ``Linear`` layers and ``Tanh``/``ReLU`` activations;
- ``action_net`` is a ``Linear`` layer giving the Gaussian mean (``DiagGaussianDistribution``, no squashing);
- the action is clipped to the action space's bounds, as SB3's ``predict`` does.

:meth:`MlpMeanAction.from_model` returns None for anything else (other extractors, activations, distributions,
squashed outputs, non-SB3 models); the caller then uses the model's own (torch) ``predict``.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np

ACTIVATIONS = {"Identity": 0, "Tanh": 1, "ReLU": 2}
"""The torch activation modules covered, by class name, and the code the compiled loop uses for each."""


def _forward_rows(x, params, dims, acts, out):  # pragma: no cover - compiled by _compiled()
    """``out[r] = f_L(… f_1(x[r]))`` for each row ``r``; layer ``l`` maps ``dims[l]`` inputs to ``dims[l + 1]``
    outputs with ``W`` stored input-major (``dims[l] × dims[l + 1]``) then ``b`` in ``params``; ``acts[l]`` is
    its activation code (see :data:`ACTIVATIONS`)."""
    width = 0
    for d in dims:
        width = max(width, d)
    a = np.empty(width)
    h = np.empty(width)
    n_layers = dims.shape[0] - 1
    for r in range(x.shape[0]):
        for j in range(dims[0]):
            a[j] = x[r, j]
        off = 0
        for layer in range(n_layers):
            d_in, d_out = dims[layer], dims[layer + 1]
            bias = off + d_in * d_out
            for i in range(d_out):
                h[i] = params[bias + i]
            acc = h[:d_out]
            for j in range(d_in):
                aj = a[j]
                w = params[off + j * d_out : off + (j + 1) * d_out]
                for i in range(d_out):  # independent outputs: vectorized, each summed over j in order
                    acc[i] += w[i] * aj
            off = bias + d_out
            act = acts[layer]
            if act == 1:
                for i in range(d_out):
                    a[i] = math.tanh(h[i])
            elif act == 2:
                for i in range(d_out):
                    a[i] = h[i] if h[i] > 0.0 else 0.0
            else:
                for i in range(d_out):
                    a[i] = h[i]
        for i in range(dims[n_layers]):
            out[r, i] = a[i]


@functools.cache
def _compiled():
    """:func:`_forward_rows` compiled with numba (imported on first use; the machine code is cached on disk)."""
    import numba

    return numba.njit(cache=True)(_forward_rows)


class MlpMeanAction:
    """The deterministic action of an SB3 ``ActorCriticPolicy`` MLP, row by row in float64 (see the module).

    ``layers`` are ``(W, b, activation)`` with ``W`` of shape (out, in) as torch stores it and ``activation`` a
    key of :data:`ACTIVATIONS`; ``low``/``high`` the action bounds the result is clipped to.
    ``__call__(obs)`` maps a batch ``(n, obs_dim)`` of (already normalized) observations to ``(n, act_dim)``
    float64 actions. The observation is first rounded to float32, as SB3 feeds it to torch.
    """

    def __init__(self, layers: list[tuple[np.ndarray, np.ndarray, str]], low: np.ndarray, high: np.ndarray):
        if not layers:
            raise ValueError("layers must not be empty")
        dims = [int(np.shape(layers[0][0])[1])]
        params, acts = [], []
        for k, (w, b, activation) in enumerate(layers):
            w, b = np.asarray(w, dtype=np.float64), np.asarray(b, dtype=np.float64)
            if w.ndim != 2 or w.shape[1] != dims[-1] or b.shape != (w.shape[0],):
                raise ValueError(f"layers[{k}]: weight {w.shape} and bias {b.shape} do not chain from {dims[-1]}")
            if activation not in ACTIVATIONS:
                raise ValueError(f"layers[{k}]: activation must be one of {sorted(ACTIVATIONS)}, got {activation!r}")
            params += [w.T.ravel(), b]
            acts.append(ACTIVATIONS[activation])
            dims.append(w.shape[0])
        self.obs_dim, self.act_dim = dims[0], dims[-1]
        self.low = np.broadcast_to(np.asarray(low, dtype=np.float64), (self.act_dim,)).copy()
        self.high = np.broadcast_to(np.asarray(high, dtype=np.float64), (self.act_dim,)).copy()
        self._params = np.ascontiguousarray(np.concatenate(params))
        self._dims = np.asarray(dims, dtype=np.int64)
        self._acts = np.asarray(acts, dtype=np.int64)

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
        if not isinstance(policy, ActorCriticPolicy) or policy.squash_output:
            return None
        obs_space, act_space = policy.observation_space, policy.action_space
        if not (isinstance(obs_space, spaces.Box) and len(obs_space.shape) == 1):
            return None
        if not (isinstance(act_space, spaces.Box) and len(act_space.shape) == 1):
            return None
        if type(policy.action_dist) is not DiagGaussianDistribution:
            return None
        if type(policy.pi_features_extractor) is not FlattenExtractor:
            return None
        modules = [*policy.mlp_extractor.policy_net, policy.action_net]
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
        return cls(layers, act_space.low, act_space.high)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float32)
        if x.ndim != 2 or x.shape[1] != self.obs_dim:
            raise ValueError(f"obs must have shape (n, {self.obs_dim}), got {x.shape}")
        x = np.ascontiguousarray(x, dtype=np.float64)
        out = np.empty((x.shape[0], self.act_dim))
        _compiled()(x, self._params, self._dims, self._acts, out)
        return np.clip(out, self.low, self.high)

    def __repr__(self) -> str:
        dims = " → ".join(str(d) for d in self._dims)
        return f"MlpMeanAction({dims})"
