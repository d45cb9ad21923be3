"""``QuadAttitude-v0``: the single-env Gymnasium interface to :class:`~quad_attitude_env.task.AttitudeTask`."""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.envs.registration import EnvSpec

from .kernel import OUT, REWARD_TERMS, UNIFORMS
from .scenarios import Scenario, make_scenario
from .task import INFO_KEYS, OBS_DIM, OBS_SLICES, AttitudeTask, fingerprint, termination_reason, validate_action

_INFO_SLICES = tuple((key, OUT.slice(key)) for key in INFO_KEYS)
_AT = OUT.at
_SCALARS = ("time", "nonfinite", "tilted", "spinning", *(f"reward_{term}" for term in REWARD_TERMS), "reward",
            "terminated")  # fmt: skip
_TAIL = min(getattr(_AT, f) for f in _SCALARS)
"""Start of the output row's scalar fields (read at once as Python floats, ``out[_TAIL:].tolist()``)."""
_TERMS = tuple((f"reward/{term}", getattr(_AT, f"reward_{term}") - _TAIL) for term in REWARD_TERMS)
_NONFINITE, _TILTED, _SPINNING, _TERMINATED, _REWARD = (
    getattr(_AT, f) - _TAIL for f in ("nonfinite", "tilted", "spinning", "terminated", "reward")
)
_BOOL = (np.False_, np.True_)


class QuadAttitudeEnv(gym.Env):
    """Quadrotor attitude tracking with rotor dynamics, saturation and disturbances.

    ## Description
    A rigid-body quadrotor (the seed paper's Table 1) must track a reference attitude (φ_d, θ_d, ψ_d).
    Rotational dynamics only: ``J·ω̇ = −ω×(J·ω) + τ + τ_d``; attitude is a unit quaternion integrated
    with RK4; four rotors with first-order speed lag, thrust ``c_T·n²`` and drag ``c_M·n²``; a mixer maps
    the commanded torques at hover collective thrust to rotor speeds and saturates at the rpm limits; the
    scenario's actuation latency delays those commands before they reach the rotors.
    Euler angles are ZYX, FRD body frame (see :mod:`quad_attitude_env.params`).

    ## Action Space
    ``Box(-1, 1, (3,), float32)``: normalized body torques. Action ``a`` commands ``a · torque_scale``
    [N·m], where ``torque_scale`` (attribute, also ``info["torque_scale"]`` at reset) is each axis' largest
    torque at hover thrust within the rpm limits. Out-of-range actions are clipped to [−1, 1]; NaN/inf or
    a shape other than (3,) raise ``ValueError``.

    ## Observation Space
    ``Box(low, high, (19,), float32)``, layout in :data:`OBS_SLICES` (also ``env.obs_slices``): measured
    angles [rad] (3), measured body rates [rad/s] (3), reference angles [rad] (3), reference Euler-angle
    rates [rad/s] (3), wrapped angle error ref − measured [rad] (3), previous action (3), elapsed time
    [s] (1). Measurements include the scenario's sensor noise, bias and sensing latency (the angle error is
    formed from the delayed measured angles and the current reference). Values are clipped to the bounds.

    ## Rewards
    ``alive − ‖z1‖₁/angle_scale − rate − effort − smoothness − crash`` on the *true* state; each term is
    in ``info["reward/<term>"]``. See :class:`~quad_attitude_env.scenarios.RewardConfig`.

    ## Starting State
    From the scenario: the paper's fixed state for ``seed``, else the reference plus a small random
    offset. ``reset(options={"initial_angles": [rad]*3, "initial_rates": [rad/s]*3})`` overrides it.

    ## Episode End
    Terminated when |φ| or |θ| exceeds ``max_tilt_deg`` (60° by default, ``"tilt"``) or the true body-rate norm
    exceeds :data:`~quad_attitude_env.task.SPIN_LIMIT` (50 rad/s, ``"spin"``); ``"nonfinite"`` remains as a guard
    should the state ever stop being finite (``info["termination"]`` says which; ``info["tilted"]`` and
    ``info["spinning"]`` flag the conditions). The reward of every step, the terminal one included, is the sum
    of its ``info["reward/<term>"]`` terms. Truncated by the time limit (``episode_seconds``, 10 s): the env
    truncates by itself after ``episode_seconds · control_hz`` steps, and its ``spec.max_episode_steps`` reports
    that length for whatever scenario and overrides it was made with (a spec assigned without one, as
    ``gym.make`` does, gets it filled in), so ``gymnasium.wrappers.TimeAwareObservation`` works on it.
    ``gym.make(..., max_episode_steps=n)`` adds a ``TimeLimit`` of ``n`` steps on top (the shorter limit wins).

    ## Arguments
    ``gym.make("QuadAttitude-v0", scenario="default", **overrides)`` with the presets ``seed``, ``default``
    and ``hard`` and the overrides of :func:`~quad_attitude_env.scenarios.make_scenario`
    (``control_hz``, ``substeps``, ``episode_seconds``, ``max_tilt_deg``, ``params``, ``reference``,
    ``initial``, ``disturbances``, ``reward``, and ``airframe``: a preset name of
    :mod:`quad_attitude_env.airframes` or a YAML/JSON file; default ``"paper"``, Table 1); ``render_mode``
    ``"rgb_array"`` or ``"human"``.

    ## Version History
    - v0: initial release.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 25}
    obs_slices = OBS_SLICES
    _spec: EnvSpec | None = None

    @property
    def spec(self) -> EnvSpec | None:
        """The ``EnvSpec`` (set by ``gym.make``), with ``max_episode_steps`` = this env's episode length [steps]
        when the assigned spec had none."""
        return self._spec

    @spec.setter
    def spec(self, value: EnvSpec | None) -> None:
        if value is not None and value.max_episode_steps is None:
            value = dataclasses.replace(value, max_episode_steps=int(self.scenario.n_steps))
        self._spec = value

    def __init__(self, scenario: str | Scenario = "default", render_mode: str | None = None, **overrides: Any):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.scenario = make_scenario(scenario, **overrides)
        self.task = AttitudeTask(self.scenario)
        self.torque_scale = self.task.torque_scale
        self.dt = self.task.dt
        self.render_mode = render_mode
        self.action_space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        self.observation_space = spaces.Box(self.task.obs_low, self.task.obs_high, shape=(OBS_DIM,), dtype=np.float32)
        self._arrays = self.task.arrays(1)
        self._uniforms = np.empty((1, UNIFORMS))
        self._action = np.zeros((1, 3))
        self._x = self._arrays.x
        self._k = self._arrays.k
        self._steps = 0  # == self._k[0], kept as a Python int for the hot path
        self._step_arguments = self.task.step_arguments(self.task.rows(1), self._arrays, self._action)
        self._started = False
        self._renderer = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        task = self.task
        obs = np.empty((1, OBS_DIM), dtype=np.float32)
        task.start(self._arrays, task.rows(1), [self.np_random], self._uniforms, options, obs)
        self._started = True
        self._steps = 0
        info = {"fingerprint": fingerprint(self._arrays, 0, self.scenario.airframe),
                "torque_scale": self.torque_scale.copy(), "time": 0.0}  # fmt: skip
        return obs[0], info

    def step(self, action):
        # The hot path: one fused kernel call (AttitudeTask.step_packed) and cheap views for the info.
        if not self._started:
            raise RuntimeError("call reset() before step()")
        act = self._action
        if getattr(action, "shape", None) == (3,):
            act[0] = action
        else:
            a = np.asarray(action, dtype=np.float64)
            if a.shape != (3,):
                validate_action(action, (3,))  # raises, naming the shape
            act[0] = a
        task = self.task
        if self._steps >= task.n_steps:
            validate_action(action, (3,))
            raise RuntimeError("episode is over (time limit reached); call reset()")
        out = np.empty((1, OUT.width))
        obs = np.empty((1, OBS_DIM), dtype=np.float32)
        if not task.kernels.step(*self._step_arguments, out, obs):  # task.step_packed, arguments bound once
            validate_action(action, (3,))  # raises, naming the non-finite action
        self._steps = steps = self._steps + 1
        o = out[0]
        vals = o[_TAIL:].tolist()
        info: dict[str, Any] = {key: o[sl] for key, sl in _INFO_SLICES}
        info["time"] = o[_AT.time]
        info["nonfinite"] = nonfinite = _BOOL[vals[_NONFINITE] != 0.0]
        info["tilted"] = tilted = _BOOL[vals[_TILTED] != 0.0]
        info["spinning"] = _BOOL[vals[_SPINNING] != 0.0]
        for key, j in _TERMS:
            info[key] = vals[j]
        terminated = vals[_TERMINATED] != 0.0
        if terminated:
            info["termination"] = termination_reason(nonfinite, tilted)
        truncated = not terminated and steps >= task.n_steps
        if self.render_mode == "human":
            self.render()
        return obs[0], vals[_REWARD], terminated, truncated, info

    @property
    def _episode(self):
        """The current episode's constants (:class:`~quad_attitude_env.task.Episode`)."""
        return self.task.episode(self._arrays, 0)

    def episode_constants(self):
        """The current episode's constants (:class:`~quad_attitude_env.task.Episode`: true plant, latencies,
        sensor biases, ...): privileged information, e.g. for an asymmetric critic."""
        return self._episode

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        if self._renderer is None:
            from .rendering import AttitudeRenderer

            self._renderer = AttitudeRenderer(self.scenario.params, self.render_mode)
        if not self._started:
            raise RuntimeError("call reset() before render()")
        from .dynamics import QUAT
        from .references import evaluate_rows

        ref, _ = evaluate_rows(self._episode.reference, self._k * self.dt)
        return self._renderer.draw(self._x[0, QUAT], ref[0], float(self._k[0] * self.dt))

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
