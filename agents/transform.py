"""Training wrappers written once, over batches, and the two generic adapters that run them.

A :class:`Transform` is a small object of pure functions on arrays with a leading env axis ``n``: it maps the
agent's action to the env's (:meth:`~Transform.action`), and the env's observation and reward to the agent's at
the start of an episode (:meth:`~Transform.start`) and after a step (:meth:`~Transform.step`). Its per-env
memory (a dict of arrays with the env axis first, ``{}`` if it has none) goes in and comes out, never hidden in
the object. It is built from the :class:`~quad_attitude_env.scenarios.Scenario` of the envs it will wrap (dt,
rotor lag, plant constants) and its parameters, e.g. ``HistoryFeatures(scenario, integral_tau=0.5)``; the names
in a hyperparameter file's ``env_wrapper`` list are these classes. Called with a gym env in place of the scenario
(``HistoryFeatures(env, integral_tau=0.5)``, how rl-zoo3 applies ``env_wrapper``) a class gives its gym form.

One adapter runs a pipeline of transforms (innermost first) on each form of env:

- :class:`TransformEnv`: a gymnasium ``Wrapper`` of one env (``n = 1``); ``Transform.wrap(env, **params)`` is
  the one-transform shortcut.
- :class:`TransformVecEnv`: an SB3 ``VecEnvWrapper``. After a step, the rows whose episode ended are first
  stepped on their ``terminal_observation`` (which is replaced by the result, as the gym form would return it),
  then started on the next episode's first observation.

What a transform may read of the envs besides the observation is a :class:`EnvReadout`: the step info of the
last step as arrays, and the current episodes' constants. Consumers read a pipeline's state through
:meth:`TransformVecEnv.find` and :meth:`TransformVecEnv.memory` and a transform's documented accessors.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnvWrapper

from quad_attitude_env.scenarios import Scenario

Memory = dict[str, np.ndarray]
"""Per-env memory of a transform: arrays with the env axis first (``{}``: none)."""


class EnvReadout(Protocol):
    """What a transform may read of the envs besides their observation and reward."""

    def step_info(self, key: str) -> np.ndarray:
        """Step-info ``key`` of the last step, ``(n, ...)``; an env whose episode ended in that step gives the
        value of the step that ended it."""
        ...

    def episode_constants(self, rows: np.ndarray):
        """The current episodes' constants of the envs ``rows`` (:class:`~quad_attitude_env.task.Episode`, one
        row per entry of ``rows``)."""
        ...


class Transform:
    """Base of a training wrapper over a batch of ``n`` envs. Subclasses override what they change; the
    defaults pass everything through and keep no memory.

    Every method is a function of its arguments (and the transform's constant parameters): per-env memory is
    passed in and returned. ``info`` dicts returned map keys to ``(n, ...)`` arrays; :class:`TransformEnv` adds
    them to the gym ``info`` (the VecEnv form leaves the per-env infos alone, for speed)."""

    def __new__(cls, scenario: Any = None, *args: Any, **params: Any):
        """Called with a gym env instead of a scenario (as rl-zoo3 applies a file's ``env_wrapper``), a transform
        class returns its gym form, ``cls.wrap(env, ...)``."""
        if isinstance(scenario, gym.Env):
            return cls.wrap(scenario, *args, **params)
        return super().__new__(cls)

    def __init__(self, scenario: Scenario):
        if not isinstance(scenario, Scenario):
            raise TypeError(
                f"{type(self).__name__} is built from a Scenario (or, for its gym form, a gym env), got "
                f"{type(scenario).__name__}; for a VecEnv use {type(self).__name__}.wrap_vec(venv, ...)"
            )
        self.scenario = scenario

    # ---- spaces ----------------------------------------------------------------------------------------------
    def observation_space(self, space: spaces.Box) -> spaces.Box:
        """The agent-side observation space given the env-side one."""
        return space

    def action_space(self, space: spaces.Box) -> spaces.Box:
        """The agent-side action space given the env-side one."""
        return space

    # ---- batched transforms ----------------------------------------------------------------------------------
    def action(self, action: np.ndarray, memory: Memory) -> np.ndarray:
        """Agent action ``(n, ·)`` → env action ``(n, ·)``."""
        return action

    def start(self, obs: np.ndarray, env: EnvReadout, rows: np.ndarray) -> tuple[np.ndarray, Memory, dict]:
        """First observations ``obs`` of new episodes in the env rows ``rows`` (index array into the batch that
        ``env`` reads) → (agent observations, fresh memory of those rows, info)."""
        return obs, {}, {}

    def step(
        self, obs: np.ndarray, reward: np.ndarray, memory: Memory, action: np.ndarray, env: EnvReadout
    ) -> tuple[np.ndarray, np.ndarray, Memory, dict]:
        """After a step: env observations ``obs`` (an ended episode's last one), rewards ``reward`` (n,), the
        memory before the step and the agent-side ``action`` this transform received → (agent observations,
        agent rewards, memory, info)."""
        return obs, reward, memory, {}

    # ---- the adapters ----------------------------------------------------------------------------------------
    @classmethod
    def wrap(cls, env: gym.Env, *args: Any, **params: Any) -> TransformEnv:
        """This transform, built for ``env``'s scenario, as a gymnasium wrapper of ``env``."""
        return TransformEnv(env, [cls(env.unwrapped.scenario, *args, **params)])

    @classmethod
    def wrap_vec(cls, venv, *args: Any, **params: Any) -> TransformVecEnv:
        """This transform, built for ``venv``'s scenario, as a VecEnv wrapper of ``venv``."""
        return TransformVecEnv(venv, [cls(vec_scenario(venv), *args, **params)])


def vec_scenario(venv) -> Scenario:
    """The :class:`~quad_attitude_env.scenarios.Scenario` of a VecEnv (of its first env; the envs of a
    native VecEnv share one)."""
    return venv.get_attr("scenario", [0])[0]


def _spaces(transforms: Sequence[Transform], obs_space, act_space):
    for t in transforms:
        obs_space, act_space = t.observation_space(obs_space), t.action_space(act_space)
    return obs_space, act_space


def _act(transforms: Sequence[Transform], memories: list[Memory], action: np.ndarray) -> list[np.ndarray]:
    """The action each transform receives, innermost first, and last the env's."""
    seen = []
    for t, m in zip(reversed(transforms), reversed(memories)):
        seen.append(action)
        action = t.action(action, m)
    return [*reversed(seen), action]


class _GymReadout:
    def __init__(self, env: gym.Env, info: dict):
        self._env, self._info = env, info

    def step_info(self, key: str) -> np.ndarray:
        return np.asarray(self._info[key])[None]

    def episode_constants(self, rows: np.ndarray):
        return self._env.unwrapped.episode_constants()  # the one env: rows is [0]


class TransformEnv(gym.Wrapper):
    """A pipeline of :class:`Transform` objects (innermost first) as a gymnasium wrapper of one env."""

    def __init__(self, env: gym.Env, transforms: Sequence[Transform]):
        super().__init__(env)
        self.transforms = tuple(transforms)
        """The pipeline, innermost first."""
        self.observation_space, self.action_space = _spaces(self.transforms, env.observation_space, env.action_space)
        self._memories: list[Memory] = [{} for _ in self.transforms]

    def memory(self, transform: Transform) -> Memory:
        """The current memory (rows of this one env) of ``transform``, one of :attr:`transforms`."""
        return self._memories[self.transforms.index(transform)]

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        obs, env, rows = obs[None], _GymReadout(self.env, info), np.zeros(1, dtype=np.intp)
        for k, t in enumerate(self.transforms):
            obs, self._memories[k], extra = t.start(obs, env, rows)
            info.update({key: v[0] for key, v in extra.items()})
        return obs[0], info

    def step(self, action):
        acts = _act(self.transforms, self._memories, np.asarray(action)[None])
        obs, reward, terminated, truncated, info = self.env.step(acts[-1][0])
        obs, rew, env = obs[None], np.array([reward], dtype=np.float64), _GymReadout(self.env, info)
        for k, t in enumerate(self.transforms):
            obs, rew, self._memories[k], extra = t.step(obs, rew, self._memories[k], acts[k], env)
            info.update({key: v[0] for key, v in extra.items()})
        return obs[0], float(rew[0]), terminated, truncated, info


class _VecReadout:
    def __init__(self, venv, infos: list[dict]):
        self._venv, self._infos = venv, infos

    def step_info(self, key: str) -> np.ndarray:
        step_info = getattr(self._venv, "step_info", None)  # the native adapter's arrays, if below
        if step_info is not None:
            return step_info(key)
        return np.stack([np.asarray(info[key]) for info in self._infos])

    def episode_constants(self, rows: np.ndarray):
        return self._venv.episode_constants(rows)  # the native adapter's, or a mixture's


def _set_rows(memory: Memory, rows: np.ndarray, fresh: Memory) -> Memory:
    """``memory`` (all envs) with the rows ``rows`` replaced by ``fresh`` (copies: a memory handed out is never
    changed afterwards)."""
    out = {}
    for key, value in memory.items():
        out[key] = np.array(value, copy=True)
        out[key][rows] = fresh[key]
    return out


class TransformVecEnv(VecEnvWrapper):
    """A pipeline of :class:`Transform` objects (innermost first) as an SB3 ``VecEnvWrapper``."""

    def __init__(self, venv, transforms: Sequence[Transform]):
        self.transforms = tuple(transforms)
        """The pipeline, innermost first."""
        obs_space, act_space = _spaces(self.transforms, venv.observation_space, venv.action_space)
        super().__init__(venv, observation_space=obs_space, action_space=act_space)
        self._memories: list[Memory] = [{} for _ in self.transforms]
        self._acts: list[np.ndarray] | None = None

    def find(self, kind: type) -> Transform | None:
        """The first transform of the pipeline that is a ``kind``, or None."""
        return next((t for t in self.transforms if isinstance(t, kind)), None)

    def memory(self, transform: Transform) -> Memory:
        """The current memory (all envs) of ``transform``, one of :attr:`transforms`."""
        return self._memories[self.transforms.index(transform)]

    def _start(self, obs: np.ndarray, env, rows: np.ndarray) -> np.ndarray:
        for k, t in enumerate(self.transforms):
            obs, fresh, _ = t.start(obs, env, rows)
            self._memories[k] = fresh if len(rows) == self.num_envs else _set_rows(self._memories[k], rows, fresh)
        return obs

    def reset(self):
        obs = self.venv.reset()
        return self._start(obs, _VecReadout(self.venv, []), np.arange(self.num_envs))

    def step_async(self, actions):
        self._acts = _act(self.transforms, self._memories, np.asarray(actions))
        self.venv.step_async(self._acts[-1])

    def step_wait(self):
        obs, rew, dones, infos = self.venv.step_wait()
        env = _VecReadout(self.venv, infos)
        ended = np.flatnonzero(dones)
        last = obs
        if len(ended):
            last = np.array(obs, copy=True)
            last[ended] = np.stack([infos[i]["terminal_observation"] for i in ended])
        for k, t in enumerate(self.transforms):
            last, rew, self._memories[k], _ = t.step(last, rew, self._memories[k], self._acts[k], env)
        if not len(ended):
            return last, rew, dones, infos
        for i in ended:
            infos[i]["terminal_observation"] = last[i]
        out = np.array(last, copy=True)
        out[ended] = self._start(obs[ended], env, ended)
        return out, rew, dones, infos
