"""``QuadAttitudeVectorEnv``: N quadrotor attitude envs in batched arrays, stepped by one kernel call.

The vector env holds every per-env array batched (:class:`~quad_attitude_env.task.EnvArrays`: state, filter
state, previous action, step counter, episode key, the packed per-episode constants and reference; a few
hundred bytes per env, nothing per step) and calls the same :class:`AttitudeTask` code as the
single env, so env ``i`` seeded with ``s`` reproduces ``gym.make("QuadAttitude-v0").reset(seed=s)`` and its
trajectory under the same actions exactly. Each env has its own ``np.random.Generator``, used only when that
env resets; its later episodes continue that generator, as the single env's do across ``reset()`` calls.

Registered as the ``vector_entry_point`` of ``QuadAttitude-v0``::

    envs = gym.make_vec("QuadAttitude-v0", num_envs=1024, vectorization_mode="vector_entry_point")

Autoreset modes (``autoreset_mode=``, also in ``metadata["autoreset_mode"]``):

- ``NEXT_STEP`` (default, as gymnasium's): the step after an episode ends resets that env and returns its
  first observation with reward 0, ``terminated = truncated = False``; that env's action is ignored.
- ``SAME_STEP``: an env whose episode ends is reset in the same step; the returned observation is the new
  episode's first one, the last one is in ``infos["final_obs"]`` (object array) and the step's info in
  ``infos["final_info"]`` (both masked by ``infos["_final_obs"]``/``infos["_final_info"]``).
- ``DISABLED``: no autoreset; reset finished envs with ``reset(options={"reset_mask": mask})``.

``infos`` are dicts of arrays with gymnasium's ``_key`` masks: the step keys of the single env (``euler``,
``rates``, ..., ``reward/<term>``; ``termination`` as a string array when an env terminated) and, for envs
that (auto)reset, ``fingerprint`` and ``torque_scale``. Mask arrays may be shared between keys and are
read-only.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import kernel as kern
from .kernel import UNIFORMS
from .scenarios import Scenario, make_scenario
from .task import OBS_DIM, OBS_SLICES, AttitudeTask, fingerprint, split_outputs, termination_reason


def _autoreset_mode(mode: AutoresetMode | str) -> AutoresetMode:
    if isinstance(mode, AutoresetMode):
        return mode
    for m in AutoresetMode:
        if str(mode).lower().replace("_", "") in (m.value.lower(), m.name.lower().replace("_", "")):
            return m
    raise ValueError(f"autoreset_mode must be one of {[m.name for m in AutoresetMode]}, got {mode!r}")


def _readonly(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


class QuadAttitudeVectorEnv(VectorEnv):
    """``num_envs`` copies of ``QuadAttitude-v0`` (same scenario and overrides), batched.

    Args:
        num_envs: number of envs N.
        scenario: preset name or :class:`Scenario`; ``**overrides`` as for ``gym.make("QuadAttitude-v0")``.
        max_episode_steps: optional extra time limit [steps] (truncation), besides the scenario's
            ``episode_seconds``.
        autoreset_mode: :class:`gymnasium.vector.AutoresetMode` (or its name/value).
        backend: ``"numpy"`` or ``"numba"`` (default: ``$QUAD_ATTITUDE_BACKEND``, else numba if installed).
        fingerprints: put each new episode's :func:`fingerprint` in the reset infos (a SHA-256 of a few
            hundred bytes per reset).
        num_threads: threads a step (and a reset of many envs) spreads the rows over, numba backend (default
            None: all cores); the results are bit-identical whatever the count.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}
    obs_slices = OBS_SLICES

    def __init__(
        self,
        num_envs: int = 1,
        scenario: str | Scenario = "default",
        max_episode_steps: int | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        backend: str | None = None,
        fingerprints: bool = True,
        render_mode: str | None = None,
        num_threads: int | None = None,
        **overrides: Any,
    ):
        if int(num_envs) != num_envs or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if render_mode is not None:
            raise ValueError("QuadAttitudeVectorEnv does not render; use the single env for rendering")
        if max_episode_steps is not None and (int(max_episode_steps) != max_episode_steps or max_episode_steps < 1):
            raise ValueError(f"max_episode_steps must be an integer >= 1 or None, got {max_episode_steps!r}")
        self.num_envs = n = int(num_envs)
        self.scenario = make_scenario(scenario, **overrides)
        self.task = AttitudeTask(self.scenario, backend=backend, num_threads=num_threads)
        self.autoreset_mode = _autoreset_mode(autoreset_mode)
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
        self.render_mode = None
        self.fingerprints = bool(fingerprints)
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        limit = self.task.n_steps if max_episode_steps is None else min(self.task.n_steps, self.max_episode_steps)
        self._limit = limit
        self.torque_scale = self.task.torque_scale
        self.dt = self.task.dt

        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, n)
        self.single_observation_space = spaces.Box(
            self.task.obs_low, self.task.obs_high, shape=(OBS_DIM,), dtype=np.float32
        )
        self.observation_space = batch_space(self.single_observation_space, n)

        self._arrays = self.task.arrays(n)
        self._uniforms = np.empty((n, UNIFORMS))
        self._k = self._arrays.k
        self._rngs: list[np.random.Generator] | None = None
        self._fingerprints = np.full(n, "", dtype=object)
        self._done = np.zeros(n, dtype=bool)
        self._has_reset = False
        self._all = _readonly(np.ones(n, dtype=bool))

    # ---- seeding and resets ------------------------------------------------------------------------------
    @property
    def np_randoms(self) -> list[np.random.Generator]:
        """The per-env generators (env i's episodes are drawn from ``np_randoms[i]`` only)."""
        if self._rngs is None:
            self._rngs = [seeding.np_random(None)[0] for _ in range(self.num_envs)]
        return self._rngs

    def _seed(self, seed: int | Sequence[int | None] | None) -> None:
        n = self.num_envs
        if seed is None:
            self.np_randoms  # noqa: B018  (creates unseeded generators on first use)
            return
        if isinstance(seed, (int, np.integer)):
            seeds: list[int | None] = [int(seed) + i for i in range(n)]
            self._np_random, self._np_random_seed = seeding.np_random(int(seed))
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"seed list must have num_envs={n} entries, got {len(seeds)}")
        rngs = self.np_randoms
        for i, s in enumerate(seeds):
            if s is not None:
                rngs[i] = seeding.np_random(int(s))[0]

    def _reset_rows(self, idx: np.ndarray, obs: np.ndarray, options: dict | None = None) -> None:
        """Draw new episodes for env rows ``idx`` (int64) and write their first observations into ``obs``."""
        task = self.task
        rngs = self.np_randoms
        task.start(self._arrays, idx, [rngs[i] for i in idx.tolist()], self._uniforms, options, obs)
        if self.fingerprints:
            for i in idx.tolist():
                self._fingerprints[i] = fingerprint(self._arrays, i, self.scenario.airframe)

    def reset(
        self, *, seed: int | Sequence[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset all envs (or those in ``options["reset_mask"]``). ``seed``: an int seeds env i with
        ``seed + i``; a list gives one seed (or None: keep the generator) per env; None continues each env's
        generator. Other options (``initial_angles``, ``initial_rates``) apply to every env reset."""
        opts = dict(options or {})
        mask = opts.pop("reset_mask", None)
        self._seed(seed)
        n = self.num_envs
        if mask is None:
            mask = np.ones(n, dtype=bool)
        else:
            mask = np.asarray(mask, dtype=bool)
            if mask.shape != (n,):
                raise ValueError(f"reset_mask must have shape ({n},), got {mask.shape}")
            if not self._has_reset and not mask.all():
                raise RuntimeError("the first reset() must reset every env")
        idx = np.flatnonzero(mask)
        obs = np.empty((n, OBS_DIM), dtype=np.float32)
        if self._has_reset and idx.size < n:
            task = self.task
            keep = np.flatnonzero(~mask)
            task.observe_packed(keep, self._arrays, obs)
        self._reset_rows(idx, obs, opts)
        self._done[idx] = False
        self._has_reset = True
        infos = self._reset_infos(mask)
        infos["time"] = np.where(mask, 0.0, self._k * self.dt)
        infos["_time"] = _readonly(mask.copy())
        return obs, infos

    def _reset_infos(self, mask: np.ndarray) -> dict[str, Any]:
        idx = np.flatnonzero(mask)
        ts = np.zeros((self.num_envs, 3))
        ts[idx] = self.torque_scale
        m = _readonly(mask.copy())
        infos = {"torque_scale": ts, "_torque_scale": m}
        if self.fingerprints:
            fp = np.full(self.num_envs, None, dtype=object)
            fp[idx] = self._fingerprints[idx]
            infos["fingerprint"], infos["_fingerprint"] = fp, m
        return infos

    # ---- step ----------------------------------------------------------------------------------------------
    def step(self, actions):
        if not self._has_reset:
            raise RuntimeError("call reset() before step()")
        n = self.num_envs
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (n, 3):
            raise ValueError(f"actions must have shape ({n}, 3), got {a.shape}")
        a = np.ascontiguousarray(a)
        task = self.task
        mode = self.autoreset_mode
        done = self._done
        any_done = bool(done.any())
        if any_done and mode is AutoresetMode.DISABLED:
            raise RuntimeError(
                f"envs {np.flatnonzero(done).tolist()} finished their episodes; with autoreset disabled, reset them "
                'with reset(options={"reset_mask": mask}) before stepping'
            )
        next_step = any_done and mode is AutoresetMode.NEXT_STEP
        rows = np.flatnonzero(~done) if next_step else task.rows(n)
        out = np.empty((n, kern.OUT.width))
        obs = np.empty((n, OBS_DIM), dtype=np.float32)
        if not task.step_packed(rows, self._arrays, a, out, obs):
            bad = np.flatnonzero(~np.isfinite(a[rows]).all(axis=1))
            raise ValueError(f"actions must be finite; envs {rows[bad].tolist()} got {a[rows[bad]].tolist()}")
        if next_step:
            reset_idx = np.flatnonzero(done)
            out[reset_idx] = 0.0
            self._reset_rows(reset_idx, obs)
        reward, terminated, terms, info = split_outputs(out)
        reward = reward.copy()
        k = self._k
        truncated = k >= self._limit
        truncated &= ~terminated
        if self.max_episode_steps is not None and self._limit < task.n_steps:
            truncated |= k >= self._limit
        finished = terminated | truncated
        infos: dict[str, Any] = {}
        step_mask = _readonly(~done) if next_step else self._all
        for key, val in info.items():
            infos[key] = val
            infos[f"_{key}"] = step_mask
        infos["_time"] = self._all
        for key, val in terms.items():
            infos[f"reward/{key}"] = val
            infos[f"_reward/{key}"] = step_mask
        if terminated.any():
            ended = np.flatnonzero(terminated)
            termination = np.zeros(n, dtype="<U9")  # "" where the episode goes on
            termination[ended] = [
                termination_reason(f, t) for f, t in zip(info["nonfinite"][ended], info["tilted"][ended])
            ]
            infos["termination"] = termination
            infos["_termination"] = _readonly(terminated.copy())
        if next_step:
            infos.update(self._reset_infos(done))
        if mode is AutoresetMode.SAME_STEP and finished.any():
            idx = np.flatnonzero(finished)
            final_obs = np.full(n, None, dtype=object)
            for i in idx:
                final_obs[i] = obs[i].copy()
            fmask = _readonly(finished.copy())
            final_info = {}
            for key, val in infos.items():
                if not key.startswith("_"):
                    final_info[key] = val.copy() if key == "time" else val
                    final_info[f"_{key}"] = fmask if key != "termination" else infos["_termination"]
            self._reset_rows(idx, obs)
            infos["time"] = np.where(finished, 0.0, info["time"])
            live = _readonly(~finished)
            for key in list(infos):
                if key.startswith("_") and key not in ("_time", "_termination"):
                    infos[key] = live
            infos.update(self._reset_infos(finished))
            infos["final_obs"], infos["_final_obs"] = final_obs, fmask
            infos["final_info"], infos["_final_info"] = final_info, fmask
            self._done = np.zeros(n, dtype=bool)
        else:
            self._done = finished
        return obs, reward, terminated, truncated, infos

    def episode_constants(self, rows=None):
        """The current episodes' constants (:class:`~quad_attitude_env.task.Episode`, one row per env of
        ``rows``, default all: true plant, latencies, sensor biases, ...): privileged information, e.g. for an
        asymmetric critic."""
        return self.task.episode(self._arrays, np.arange(self.num_envs) if rows is None else rows)

    def close_extras(self, **kwargs: Any) -> None:
        pass

    def __repr__(self) -> str:
        return (
            f"QuadAttitudeVectorEnv(num_envs={self.num_envs}, scenario={self.scenario.name!r}, "
            f"autoreset_mode={self.autoreset_mode.name}, backend={self.task.backend!r}, "
            f"num_threads={self.task.num_threads})"
        )
