"""Asymmetric actor–critic: the critic sees privileged information, the actor only the observation.

:class:`PrivilegedObservation` (training only) appends :data:`N_PRIVILEGED` dims to the (history-featured)
observation: the true angle error, true body rates and disturbance torque of the last step, and the episode's
draw — the true plant relative to the nominal one (inertia, per-rotor c_T with a failed rotor's effectiveness,
rotor lag), the latencies and the sensor biases. :class:`AsymmetricActorCriticPolicy` gives the critic all of
it and the actor a copy of the observation with the privileged dims zeroed (:class:`MaskedFlatten`), so the
actor's output depends on the observation alone and a loaded agent runs on the env's observation
(:class:`~agents.policy.LearnedAgent` pads the privileged dims with zeros).
"""

from __future__ import annotations

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

from quad_attitude_env.scenarios import Scenario
from quad_attitude_env.task import OBS_SLICES, RATE_BOUND

from .residual import ZeroInitMlpPolicy
from .transform import Transform

STEP_KEYS = ("angle_error", "rates", "disturbance_torque")
"""Step-info keys in the privileged features: true wrapped angle error [rad], true body rates [rad/s],
disturbance torque [N·m] (3 each)."""
TORQUE_BOUND = 2.0
"""Clip of the privileged disturbance torque [N·m] (the env's full roll authority is ~1.5 N·m)."""
N_PRIVILEGED = 9 + 3 + 4 + 1 + 2 + 6
"""Privileged dims: the step keys (9), inertia / nominal (3), per-rotor c_T / nominal (4), rotor lag / nominal
(1), actuation and sensing latency [s] (2), sensor biases of angles [rad] and rates [rad/s] (6)."""


def episode_features(episode, scenario: Scenario) -> np.ndarray:
    """(N, 16) per-episode privileged dims of a :class:`~quad_attitude_env.task.Episode` (see
    :data:`N_PRIVILEGED`; the nominal values are the scenario's ``params``)."""
    p, plant = scenario.params, episode.plant
    return np.concatenate(
        [
            np.asarray(plant.inertia) / np.asarray(p.inertia, dtype=float),
            np.asarray(plant.thrust_coef) / p.thrust_coef,
            (np.asarray(plant.motor_tau) / p.motor_tau).reshape(-1, 1),
            np.asarray(episode.latency),
            np.asarray(episode.sensor_bias),
        ],
        axis=1,
    )


def step_features(values: dict[str, np.ndarray] | None, obs: np.ndarray) -> np.ndarray:
    """(N, 9) step privileged dims from the step info's :data:`STEP_KEYS` (each (N, 3)); without them (the
    first observation of an episode) the measured angle error and rates of ``obs`` and zero torque stand in."""
    if values is None:
        n = obs.shape[0]
        out = np.concatenate([obs[:, OBS_SLICES["angle_error"]], obs[:, OBS_SLICES["rates"]], np.zeros((n, 3))], 1)
    else:
        out = np.concatenate([np.asarray(values[key], dtype=np.float64) for key in STEP_KEYS], axis=1)
    # a diverging state's true rates and torques grow without bound: clip to the observation's rate bound
    bound = np.repeat([np.pi, RATE_BOUND, TORQUE_BOUND], 3)
    return np.clip(np.nan_to_num(out, nan=0.0), -bound, bound)


def _box(box: spaces.Box) -> spaces.Box:
    high = np.concatenate([box.high, np.full(N_PRIVILEGED, np.inf, np.float32)])
    low = np.concatenate([box.low, np.full(N_PRIVILEGED, -np.inf, np.float32)])
    return spaces.Box(low, high, dtype=np.float32)


class PrivilegedObservation(Transform):
    """Append :data:`N_PRIVILEGED` privileged dims to the observation (training only: a critic's input).
    Must be the outermost observation wrapper; the step dims are the step info's :data:`STEP_KEYS`, the
    episode dims come from the envs' ``episode_constants(rows)``. An ended episode's ``terminal_observation`` gets
    the constants of the episode that ended. Memory: ``{"episode": (n, 16)}``, the episode dims."""

    def observation_space(self, space: spaces.Box) -> spaces.Box:
        return _box(space)

    def start(self, obs, env, rows):
        episode = episode_features(env.episode_constants(rows), self.scenario)
        out = np.concatenate([obs, step_features(None, obs), episode], axis=1).astype(np.float32)
        return out, {"episode": episode}, {}

    def step(self, obs, reward, memory, action, env):
        step = step_features({key: env.step_info(key) for key in STEP_KEYS}, obs)
        out = np.concatenate([obs, step, memory["episode"]], axis=1).astype(np.float32)
        return out, reward, memory, {}


class MaskedFlatten(BaseFeaturesExtractor):
    """The flattened observation with its last ``masked`` dims set to zero (the actor's view)."""

    def __init__(self, observation_space: spaces.Box, masked: int = N_PRIVILEGED):
        dim = int(np.prod(observation_space.shape))
        super().__init__(observation_space, dim)
        if not 0 <= masked < dim:
            raise ValueError(f"masked must be in [0, {dim}), got {masked!r}")
        mask = th.ones(dim)
        mask[dim - masked :] = 0.0
        self.register_buffer("mask", mask)

    def forward(self, observations: th.Tensor) -> th.Tensor:
        return th.flatten(observations, start_dim=1) * self.mask


class AsymmetricActorCriticPolicy(ZeroInitMlpPolicy):
    """:class:`~agents.residual.ZeroInitMlpPolicy` with separate extractors: the critic's sees the whole
    observation, the actor's (:class:`MaskedFlatten`) not its last ``privileged_dims`` dims."""

    def __init__(self, *args, privileged_dims: int = N_PRIVILEGED, **kwargs):
        kwargs["share_features_extractor"] = False
        super().__init__(*args, **kwargs)
        self.privileged_dims = int(privileged_dims)
        self.pi_features_extractor = MaskedFlatten(self.observation_space, self.privileged_dims)
        self.features_extractor = self.pi_features_extractor

    def _get_constructor_parameters(self) -> dict:
        data = super()._get_constructor_parameters()
        data["privileged_dims"] = self.privileged_dims
        return data
