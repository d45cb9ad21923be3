"""Stable-Baselines3 ``VecEnv`` over the native vector env (SB3 cannot take a gymnasium ``VectorEnv``).

::

    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor
    from quad_attitude_env.sb3_vec import QuadAttitudeSB3VecEnv

    venv = VecMonitor(QuadAttitudeSB3VecEnv(8, scenario="default"))
    venv.seed(0)
    PPO("MlpPolicy", venv).learn(100_000)

It behaves like ``DummyVecEnv([lambda: gym.make("QuadAttitude-v0", ...)] * n)`` with the same seeds: the same
observations, rewards and dones; on a done the next episode's first observation is returned and the last one
is in ``infos[i]["terminal_observation"]`` with ``infos[i]["TimeLimit.truncated"]``. To stay fast the
per-env info dicts carry only those two keys (on done envs), plus the step-info keys listed in ``info_keys``
(or all of them with ``info_keys="all"``). :meth:`QuadAttitudeSB3VecEnv.step_info` gives any step-info key of
the last step as one array over the envs, without building per-env dicts (what the batched wrappers read).
Episode statistics come from SB3's ``VecMonitor``.

All N envs share one scenario, so attributes and methods are the vector env's: ``get_attr`` returns its
attribute once per index, ``set_attr`` sets it (all envs at once only), ``env_method`` calls it once and
returns its result per index, ``env_is_wrapped`` is False (the envs have no gymnasium wrappers).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from .dynamics import Plant
from .task import Episode
from .vector_env import QuadAttitudeVectorEnv

PER_ROW_PLANT_FIELDS = tuple(f for f in Plant._fields if not f.startswith("rotor_"))
"""The :class:`~quad_attitude_env.dynamics.Plant` fields with one row per env (the rotor geometry is shared)."""


class QuadAttitudeSB3VecEnv(VecEnv):
    """SB3 ``VecEnv`` of ``num_envs`` QuadAttitude envs.

    Args:
        num_envs: number of envs, or an existing :class:`QuadAttitudeVectorEnv` in SAME_STEP autoreset mode.
        info_keys: step-info keys copied into each env's info dict every step (``"all"``: every key of the
            single env's info). Default none: fastest.
        **kwargs: passed to :class:`QuadAttitudeVectorEnv` (``scenario``, ``max_episode_steps``, ``backend``,
            scenario overrides).
    """

    def __init__(
        self,
        num_envs: int | QuadAttitudeVectorEnv,
        info_keys: Sequence[str] | str = (),
        **kwargs: Any,
    ):
        if isinstance(num_envs, QuadAttitudeVectorEnv):
            if kwargs:
                raise ValueError("pass either an existing vector env or constructor arguments, not both")
            venv = num_envs
            if venv.autoreset_mode is not AutoresetMode.SAME_STEP:
                raise ValueError("the SB3 adapter needs a vector env with autoreset_mode=SAME_STEP")
        else:
            venv = QuadAttitudeVectorEnv(num_envs, autoreset_mode=AutoresetMode.SAME_STEP, **kwargs)
        self.venv = venv
        self.info_keys = info_keys
        self._actions: np.ndarray | None = None
        self._infos: dict[str, Any] = {}
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)

    def episode_constants(self, rows=None):
        """The current episodes' constants of the envs ``rows`` (default all;
        :meth:`QuadAttitudeVectorEnv.episode_constants`)."""
        return self.venv.episode_constants(rows)

    def step_info(self, key: str) -> np.ndarray:
        """Step-info ``key`` of the last step for every env, ``(num_envs, ...)``: on an env whose episode ended
        in that step, the value of the step that ended it (not of the new episode's first observation)."""
        infos = self._infos
        if key not in infos:
            raise KeyError(f"no step-info key {key!r} (has {sorted(k for k in infos if not k.startswith('_'))})")
        value = np.asarray(infos[key])
        final = infos.get("final_info", {})
        if key in final:
            done = np.asarray(infos["_final_info"])
            value = np.where(done.reshape(-1, *[1] * (value.ndim - 1)), np.asarray(final[key]), value)
        return value

    # ---- core API ----------------------------------------------------------------------------------------
    def reset(self):
        n = self.num_envs
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        options = self._options[0] if self._options else {}
        if any(o != options for o in self._options):
            raise ValueError("per-env reset options differ; this adapter applies one options dict to all envs")
        obs, infos = self.venv.reset(seed=seeds, options=options or None)
        fp = infos.get("fingerprint", np.full(n, None))
        self.reset_infos = [{"fingerprint": fp[i]} if fp[i] is not None else {} for i in range(n)]
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        obs, rew, term, trunc, infos = self.venv.step(self._actions)
        self._infos = infos
        dones = term | trunc
        n = self.num_envs
        keys = self.info_keys
        if keys == "all":
            keys = [k for k in infos if not k.startswith("_") and k not in ("final_obs", "final_info", "fingerprint")]
        if keys:
            src = infos
            final = infos.get("final_info", {})
            out = []
            for i in range(n):
                d = final if dones[i] else src
                out.append({k: d[k][i] for k in keys if k in d and d[f"_{k}"][i]})
        else:
            out = [{} for _ in range(n)]
        if dones.any():
            final_obs = infos["final_obs"]
            time_limit = trunc & ~term
            fp = infos.get("fingerprint")
            for i in np.flatnonzero(dones):
                out[i]["terminal_observation"] = final_obs[i]
                out[i]["TimeLimit.truncated"] = bool(time_limit[i])
                self.reset_infos[i] = {} if fp is None else {"fingerprint": fp[i]}
        return obs, rew.astype(np.float32), dones, out

    def close(self) -> None:
        self.venv.close()

    # ---- attributes and methods (shared by all envs) -----------------------------------------------------
    def _target(self, name: str):
        for obj in (self.venv, self.venv.unwrapped):
            if hasattr(obj, name):
                return obj
        raise AttributeError(f"QuadAttitudeVectorEnv has no attribute {name!r}")

    def has_attr(self, attr_name: str) -> bool:
        return hasattr(self.venv, attr_name)

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        value = getattr(self._target(attr_name), attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        if sorted(self._get_indices(indices)) != list(range(self.num_envs)):
            raise ValueError("the envs share their attributes; set_attr only works on all envs at once")
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        result = getattr(self._target(method_name), method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        raise NotImplementedError("QuadAttitudeSB3VecEnv does not render; use the single env for rendering")


class ScenarioMixVecEnv(VecEnv):
    """SB3 ``VecEnv`` that concatenates :class:`QuadAttitudeSB3VecEnv` blocks of different scenarios (a training
    mixture, e.g. 4 envs of ``default`` beside 4 of ``train``): env ``i`` of the mix is env ``i − offset_k`` of
    block ``k``. ``seed(s)`` gives env ``i`` the seed ``s + i``, as for a single block.

    The blocks must agree on what a policy and its wrappers build from the env: observation and action spaces,
    control step, nominal plant parameters. Attributes (``get_attr("scenario")``, ...) are the first block's,
    which is the primary scenario; ``env_method`` runs on the block that holds the requested indices.
    """

    def __init__(self, blocks: Sequence[QuadAttitudeSB3VecEnv]):
        if not blocks:
            raise ValueError("blocks must hold at least one QuadAttitudeSB3VecEnv")
        first = blocks[0]
        for b in blocks[1:]:
            for what, mine, theirs in (
                ("observation_space", first.observation_space, b.observation_space),
                ("action_space", first.action_space, b.action_space),
                ("scenario.dt", first.venv.scenario.dt, b.venv.scenario.dt),
                ("scenario.params", first.venv.scenario.params, b.venv.scenario.params),
            ):
                if mine != theirs:
                    raise ValueError(f"blocks: {what} differs ({mine!r} vs {theirs!r})")
        self.blocks = list(blocks)
        self.offsets = np.cumsum([0] + [b.num_envs for b in blocks])
        super().__init__(int(self.offsets[-1]), first.observation_space, first.action_space)

    def step_info(self, key: str) -> np.ndarray:
        """:meth:`QuadAttitudeSB3VecEnv.step_info` of every block, concatenated in env order."""
        return np.concatenate([b.step_info(key) for b in self.blocks])

    def episode_constants(self, rows=None) -> Episode:
        """The current episodes' constants of the envs ``rows`` of the mix (default all), one row per entry of
        ``rows``, each decoded by its own block (the rotor geometry, equal in every block, once). Blocks whose
        references differ in kind pack them in rows of different widths: ``reference`` holds each row padded with
        NaN to the widest of the rows asked for (decode a row with its own block's scenario)."""
        rows = np.arange(self.num_envs) if rows is None else np.asarray(rows, dtype=np.int64)
        block = np.searchsorted(self.offsets, rows, side="right") - 1
        order = np.argsort(block, kind="stable")  # the rows grouped by block
        grouped, of = rows[order], block[order]
        parts = [b.episode_constants(grouped[of == k] - self.offsets[k]) for k, b in enumerate(self.blocks) if k in of]
        parts = parts or [self.blocks[0].episode_constants(rows)]  # no rows: an empty episode
        back = np.argsort(order, kind="stable")  # grouped by block -> the order of ``rows``
        width = max(p.reference.shape[1] for p in parts)
        references = [np.pad(p.reference, ((0, 0), (0, width - p.reference.shape[1])), constant_values=np.nan)
                      for p in parts]  # fmt: skip
        plant = parts[0].plant._replace(
            **{f: np.concatenate([getattr(p.plant, f) for p in parts])[back] for f in PER_ROW_PLANT_FIELDS}
        )
        rest = [f for f in Episode._fields if f not in ("plant", "reference")]
        joined = {f: np.concatenate([getattr(p, f) for p in parts])[back] for f in rest}
        return Episode(plant=plant, reference=np.concatenate(references)[back], **joined)

    def _split(self, values: Sequence[Any]) -> list[Any]:
        """``values`` (per env of the mix) cut into one slice per block."""
        return [values[a:b] for a, b in zip(self.offsets[:-1], self.offsets[1:])]

    def reset(self):
        for block, seeds, options in zip(self.blocks, self._split(self._seeds), self._split(self._options)):
            block._seeds, block._options = list(seeds), list(options)
        obs = np.concatenate([b.reset() for b in self.blocks])
        self.reset_infos = [info for b in self.blocks for info in b.reset_infos]
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        for block, part in zip(self.blocks, self._split(actions)):
            block.step_async(part)

    def step_wait(self) -> VecEnvStepReturn:
        parts = [b.step_wait() for b in self.blocks]
        self.reset_infos = [info for b in self.blocks for info in b.reset_infos]
        return (
            np.concatenate([p[0] for p in parts]),
            np.concatenate([p[1] for p in parts]),
            np.concatenate([p[2] for p in parts]),
            [info for p in parts for info in p[3]],
        )

    def close(self) -> None:
        for b in self.blocks:
            b.close()

    def _block(self, indices: VecEnvIndices) -> tuple[QuadAttitudeSB3VecEnv, list[int]]:
        idx = list(self._get_indices(indices))
        k = {int(np.searchsorted(self.offsets, i, side="right")) - 1 for i in idx}
        if len(k) != 1:
            raise ValueError("ScenarioMixVecEnv: these indices span several scenario blocks; ask each block")
        (k,) = k
        return self.blocks[k], [i - int(self.offsets[k]) for i in idx]

    def has_attr(self, attr_name: str) -> bool:
        return self.blocks[0].has_attr(attr_name)

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        value = self.blocks[0].get_attr(attr_name, [0])[0]
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        if sorted(self._get_indices(indices)) != list(range(self.num_envs)):
            raise ValueError("the blocks share their attributes; set_attr only works on all envs at once")
        for b in self.blocks:
            b.set_attr(attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        block, idx = self._block(indices)
        return block.env_method(method_name, *method_args, indices=idx, **method_kwargs)

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        raise NotImplementedError("ScenarioMixVecEnv does not render; use the single env for rendering")
