"""``QuadAttitude-v0``: the single-env Gymnasium interface to :class:`~quad_attitude_env.task.AttitudeTask`."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .disturbances import fingerprint
from .scenarios import Scenario, make_scenario
from .task import OBS_DIM, OBS_SLICES, AttitudeTask, validate_action


class QuadAttitudeEnv(gym.Env):
    """Quadrotor attitude tracking with rotor dynamics, saturation and disturbances.

    ## Description
    A rigid-body quadrotor (the seed paper's Table 1) must track a reference attitude (φ_d, θ_d, ψ_d).
    Rotational dynamics only: ``J·ω̇ = −ω×(J·ω) + τ + τ_d``; attitude is a unit quaternion integrated
    with RK4; four rotors with first-order speed lag, thrust ``c_T·n²`` and drag ``c_M·n²``; a mixer maps
    the commanded torques at hover collective thrust to rotor speeds and saturates at the rpm limits.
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
    [s] (1). Measurements include the scenario's sensor noise and bias. Values are clipped to the bounds.

    ## Rewards
    ``alive − ‖z1‖₁/angle_scale − rate − effort − smoothness − crash`` on the *true* state; each term is
    in ``info["reward/<term>"]``. See :class:`~quad_attitude_env.scenarios.RewardConfig`.

    ## Starting State
    From the scenario: the paper's fixed state for ``seed``, else the reference plus a small random
    offset. ``reset(options={"initial_angles": [rad]*3, "initial_rates": [rad/s]*3})`` overrides it.

    ## Episode End
    Terminated when |φ| or |θ| exceeds ``max_tilt_deg`` (60° by default) or the state is not finite
    (``info["termination"]`` says which). Truncated by the time limit (``episode_seconds``, 10 s).

    ## Arguments
    ``gym.make("QuadAttitude-v0", scenario="default", **overrides)`` with the presets ``seed``, ``default``
    and ``hard`` and the overrides of :func:`~quad_attitude_env.scenarios.make_scenario`
    (``control_hz``, ``substeps``, ``episode_seconds``, ``max_tilt_deg``, ``params``, ``reference``,
    ``initial``, ``disturbances``, ``reward``); ``render_mode`` ``"rgb_array"`` or ``"human"``.

    ## Version History
    - v0: initial release.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 25}
    obs_slices = OBS_SLICES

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
        self._x: np.ndarray | None = None
        self._renderer = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._x, self._episode = self.task.sample([self.np_random], options)
        self._k = np.zeros(1, dtype=np.int64)
        self._prev_action = np.zeros((1, 3))
        self._last_info: dict[str, Any] | None = None
        obs = self.task.observe(self._x, self._episode, self._k, self._prev_action)[0]
        info = {"fingerprint": fingerprint(self._episode), "torque_scale": self.torque_scale.copy(), "time": 0.0}
        return obs, info

    def step(self, action):
        if self._x is None:
            raise RuntimeError("call reset() before step()")
        a = validate_action(action, (3,))[None, :]
        if self._k[0] >= self.task.n_steps:
            raise RuntimeError("episode is over (time limit reached); call reset()")
        res = self.task.step(self._x, a, self._prev_action, self._episode, self._k)
        self._x, self._prev_action, self._k = res.state, a, self._k + 1
        info: dict[str, Any] = {key: val[0] for key, val in res.info.items()}
        info.update({f"reward/{key}": float(val[0]) for key, val in res.terms.items()})
        terminated = bool(res.terminated[0])
        if terminated:
            info["termination"] = "nonfinite" if info["nonfinite"] else "tilt"
        truncated = bool(self._k[0] >= self.task.n_steps) and not terminated
        self._last_info = info
        if self.render_mode == "human":
            self.render()
        return res.obs[0], float(res.reward[0]), terminated, truncated, info

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        if self._renderer is None:
            from .rendering import AttitudeRenderer

            self._renderer = AttitudeRenderer(self.scenario.params, self.render_mode)
        if self._x is None:
            raise RuntimeError("call reset() before render()")
        from .dynamics import QUAT
        from .references import evaluate

        ref, _ = evaluate(self._episode.reference, self._k * self.dt)
        return self._renderer.draw(self._x[0, QUAT], ref[0], float(self._k[0] * self.dt))

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
