"""The residual policy at inference: a classical base plus a learned bounded correction behind ``predict``
(no SB3, no torch; the training wrappers are :mod:`agents.residual`).

Applied action ``a = clip(base(obs) + β · clip(residual, −1, 1), −1, 1)``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from controllers.laws import LiveView, law_named, residual_bases

BASES = LiveView(residual_bases)
"""Classical laws a residual can sit on (``Law.residual_base``, :mod:`controllers.laws`)."""
BASE_PRESETS = LiveView(lambda: {name: tuple(sorted(law.presets)) for name, law in residual_bases().items()})
"""The parameter presets of each base (``base_params`` by name)."""


def make_base(env: gym.Env, base: str = "ppn_pi", base_params: str | dict | None = "tuned"):
    """A classical controller built from ``env`` (dt, torque scale, nominal inertia): the registered law ``base``
    (``"ppn_pi"`` → :class:`controllers.PPNPICascade`, ``"pid"`` → :class:`controllers.CascadePID`, or any
    law registered as a residual base); ``base_params`` is a preset name or a dict of fields."""
    if base not in residual_bases():
        raise ValueError(f"unknown residual base {base!r}; available: {sorted(residual_bases())}")
    return law_named(base).build(env, base_params if base_params is not None else "tuned")


def mix(base_action, residual, beta: float) -> np.ndarray:
    """The applied action ``clip(base + β · clip(residual, −1, 1), −1, 1)`` (float64, any batch shape)."""
    res = np.clip(np.asarray(residual, dtype=np.float64), -1.0, 1.0)
    return np.clip(np.asarray(base_action, dtype=np.float64) + beta * res, -1.0, 1.0)


def _augment(obs: np.ndarray, base_action: np.ndarray) -> np.ndarray:
    return np.concatenate((np.asarray(obs, dtype=np.float32), np.asarray(base_action, dtype=np.float32)), axis=-1)


class ResidualPolicy:
    """``base`` controller + residual ``agent`` (a :class:`~agents.policy.LearnedAgent` trained on the
    :class:`ResidualWrapper` observation) behind ``predict``; the returned ``state`` is the base's state."""

    def __init__(self, base: Any, agent: Any, beta: float, include_base_action: bool = True):
        self.base, self.agent = base, agent
        self.beta, self.include_base_action = float(beta), bool(include_base_action)
        self.meta = getattr(agent, "meta", {})

    @classmethod
    def from_config(
        cls,
        agent: Any,
        base: str = "ppn_pi",
        base_params: str | dict | None = "tuned",
        beta: float = 0.3,
        include_base_action: bool = True,
        env_kwargs: dict[str, Any] | None = None,
    ) -> ResidualPolicy:
        import quad_attitude_env  # noqa: F401

        env = gym.make("QuadAttitude-v0", **(env_kwargs or {}))
        try:
            return cls(make_base(env, base, base_params), agent, beta, include_base_action)
        finally:
            env.close()

    @property
    def stateful_agent(self) -> bool:
        return bool(getattr(self.agent, "stateful", False))

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = False):
        """``state`` is the base's state, or ``(base_state, agent_state)`` if the agent has memory."""
        obs = np.asarray(observation, dtype=np.float32)
        base_state, agent_state = (
            (state if state is not None else (None, None)) if self.stateful_agent else (state, None)
        )
        base_action, base_state = self.base.predict(
            obs, state=base_state, episode_start=episode_start, deterministic=True
        )
        agent_obs = _augment(obs, base_action) if self.include_base_action else obs
        residual, agent_state = self.agent.predict(
            agent_obs, state=agent_state, episode_start=episode_start, deterministic=deterministic
        )
        action = mix(base_action, residual, self.beta)
        return action.astype(np.float32), ((base_state, agent_state) if self.stateful_agent else base_state)

    def split_state(self, state) -> tuple[Any, Any]:
        """``(base state, agent state)`` of a one-env ``predict`` state (the agent's is None without memory)."""
        if self.stateful_agent:
            return state if state is not None else (None, None)
        return state, None

    def state_vector(self, state) -> np.ndarray:
        """The state as one flat float vector: the base's state, then the agent's memory."""
        parts = [np.asarray(s, dtype=float).reshape(-1) for s in self.split_state(state) if s is not None]
        return np.concatenate(parts) if parts else np.zeros(0)

    def state_from_vector(self, vector, like):
        """The inverse of :meth:`state_vector`, shaped as ``like``."""
        base, agent = self.split_state(like)
        nb = 0 if base is None else np.size(base)
        new_base = None if base is None else np.asarray(vector[:nb], dtype=float).reshape(np.shape(base))
        if not self.stateful_agent:
            return new_base
        new_agent = None if agent is None else np.asarray(vector[nb:], dtype=float).reshape(np.shape(agent))
        return new_base, new_agent

    def jacobians(self, observation, state):
        """:class:`controllers.linear.Jacobians` of the applied action, memory ``[base state, agent memory]``
        (:func:`agents.linearization.residual_jacobians`)."""
        from .linearization import residual_jacobians

        return residual_jacobians(self, observation, state)

    def desired_rates(self, observation, state):
        """The base cascade's desired body rates α1 [rad/s] (n, 3), or None if the base has none."""
        fn = getattr(self.base, "desired_rates", None)
        return fn(observation, state[0] if self.stateful_agent else state) if callable(fn) else None

    def __repr__(self) -> str:
        return f"ResidualPolicy(base={type(self.base).__name__}, beta={self.beta})"


def training_env_kwargs(meta: dict[str, Any]) -> dict[str, Any]:
    """The keyword arguments of the env a run trained on (``meta["env_kwargs"]``: scenario, control rate, plant
    and every other override; the reward is left out, it does not change what a policy sees)."""
    return {k: v for k, v in meta.get("env_kwargs", {}).items() if k != "reward"}


def residual_kwargs_from_meta(meta: dict[str, Any]) -> dict[str, Any]:
    """:meth:`ResidualPolicy.from_config` arguments from a run's ``meta.json`` (the resolved base parameters
    recorded at training time take precedence over a preset name)."""
    for name, kwargs in meta.get("env_wrapper", []):
        if name.endswith("ResidualWrapper"):
            out = dict(kwargs)
            if "residual" in meta and "base_params" in meta["residual"]:
                out["base_params"] = meta["residual"]["base_params"]
            out["env_kwargs"] = training_env_kwargs(meta)
            return out
    raise ValueError("meta has no ResidualWrapper entry in env_wrapper")
