"""Many scenarios and many policies in one rollout: the suites' cells run side by side, not one after another.

A suite runs every policy on the same seeds in each of its cells. Run cell by cell, policy by policy, that is
``cells × policies`` rollouts of one batch each, and the time goes into the per-step Python work of each (one
``predict`` and one env step per control step), not into the episodes: two episodes per cell cost as much as
twenty. :func:`rollout_cells` runs them as one :func:`~quad_attitude_env.rollout.rollout_batch` instead:

- :class:`CellsEnv` puts one :class:`~quad_attitude_env.QuadAttitudeVectorEnv` per cell (its rows: every policy ×
  every seed) behind the interface ``rollout_batch`` uses, so each control step is one env step per cell;
- :class:`RowsPolicy` gives each policy its own rows (every cell × every seed) as one batch, so each control
  step is one ``predict`` per policy.

Each row is reset with its own seed and the policies' rows are independent, so every row is the same episode it
would be in a batch of its own (the tests compare the rows with :func:`~quad_attitude_env.evaluation.evaluate`
cell by cell). Cells whose control period differs cannot share a time axis and go into separate groups.
"""

from __future__ import annotations

import functools
import time as _time
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode

from .. import metrics as M
from ..rollout import METRIC_SIGNALS, REFERENCE_RATE_SIGNALS, desired_rates_of, rollout_batch
from ..scenarios import Scenario
from ..vector_env import QuadAttitudeVectorEnv

MAX_ROWS = 1024
"""Largest batch of :func:`rollout_cells` [rows] (cells × policies × seeds): bounds the records' memory
(≈ 0.2 MB per row for a 10 s episode at 100 Hz with the metrics' signals)."""


class _Infos(Mapping):
    """The step infos of the cells' envs as one mapping, each key concatenated over the cells when read."""

    def __init__(self, parts: Sequence[Mapping[str, Any]], sizes: Sequence[int]):
        self._parts, self._sizes, self._cache = parts, sizes, {}

    def __getitem__(self, key: str) -> Any:
        if key not in self._cache:
            if not any(key in p for p in self._parts):
                raise KeyError(key)
            if key == "termination":  # only in the infos of cells where a row terminated
                values = [p.get(key, np.zeros(n, dtype="<U9")) for p, n in zip(self._parts, self._sizes)]
            else:
                values = [p[key] for p in self._parts]
            self._cache[key] = np.concatenate(values)
        return self._cache[key]

    def __iter__(self) -> Iterator[str]:
        return iter(dict.fromkeys(k for p in self._parts for k in p))

    def __len__(self) -> int:
        return sum(1 for _ in self)


class CellsEnv:
    """The cells' vector envs (autoreset disabled) as one batch of ``sum(rows)`` rows, cell-major, for
    :func:`~quad_attitude_env.rollout.rollout_batch`. ``scenarios`` must share their control period ``dt`` [s];
    ``scenario`` is the one with the longest episode (it sizes the records; each trajectory's own horizon and
    torque scale are its cell's, see :func:`rollout_cells`)."""

    def __init__(self, scenarios: Sequence[Scenario], rows: int, on_step: Callable[[], None] | None = None):
        self.on_step = on_step
        # each cell resets its finished rows inside its next step (their fresh draws are never read), so a step
        # where rows finish costs no reset calls; to rollout_batch the batch has autoreset disabled
        self.envs = [QuadAttitudeVectorEnv(rows, s, autoreset_mode="NEXT_STEP") for s in scenarios]
        dts = {e.dt for e in self.envs}
        if len(dts) != 1:
            raise ValueError(f"cells of one batch must share their control period, got dt = {sorted(dts)} s")
        self.dt = self.envs[0].dt
        self.rows = rows
        self.num_envs = rows * len(self.envs)
        self.autoreset_mode = AutoresetMode.DISABLED
        self.scenario = max(scenarios, key=lambda s: s.episode_seconds)
        self.torque_scale = self.envs[0].torque_scale
        self._sizes = [rows] * len(self.envs)

    def _blocks(self, values: np.ndarray) -> list[np.ndarray]:
        return [values[i * self.rows : (i + 1) * self.rows] for i in range(len(self.envs))]

    def reset(self, *, seed: Sequence[int] | None = None, options: dict[str, Any] | None = None):
        """Reset every cell (``seed``: one per row). With ``options["reset_mask"]`` (rows that finished) nothing
        is drawn now: the cells reset those rows in their next step, and the last observations are returned."""
        options = dict(options or {})
        if options.pop("reset_mask", None) is not None:
            return np.concatenate(self._obs), {}
        seeds = self._blocks(np.asarray(seed, dtype=np.int64))
        parts = [env.reset(seed=s.tolist(), options=options or None) for env, s in zip(self.envs, seeds)]
        self._obs = [o for o, _ in parts]
        return np.concatenate(self._obs), _Infos([i for _, i in parts], self._sizes)

    def step(self, actions: np.ndarray):
        parts = [env.step(a) for env, a in zip(self.envs, self._blocks(np.asarray(actions)))]
        if self.on_step is not None:
            self.on_step()
        self._obs = [p[0] for p in parts]
        reward, terminated, truncated = (np.concatenate([p[i] for p in parts]) for i in (1, 2, 3))
        return np.concatenate(self._obs), reward, terminated, truncated, _Infos([p[4] for p in parts], self._sizes)

    def close(self) -> None:
        for env in self.envs:
            env.close()


class RowsPolicy:
    """Several policies as one: policy ``j`` predicts for the rows ``rows[j]`` of the batch (with its own
    recurrent ``state``), so each predicts once per step over all of its rows. ``desired_rates``: each policy's
    (:func:`~quad_attitude_env.rollout.desired_rates_of`), NaN in the rows of a policy that has none
    (``has_desired_rates[j]`` says which)."""

    def __init__(self, policies: Sequence[Any], rows: Sequence[np.ndarray], n: int):
        self.policies, self.rows, self.n = list(policies), [np.asarray(r) for r in rows], n
        self.has_desired_rates = [callable(getattr(p, "desired_rates", None)) for p in self.policies]

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        state = state if state is not None else [None] * len(self.policies)
        actions = np.empty((self.n, 3), dtype=np.float32)
        new_state = []
        for policy, idx, s in zip(self.policies, self.rows, state):
            start = None if episode_start is None else episode_start[idx]
            a, s = policy.predict(observation[idx], state=s, episode_start=start, deterministic=deterministic)
            actions[idx] = np.asarray(a, dtype=np.float32).reshape(len(idx), 3)
            new_state.append(s)
        return actions, new_state

    def desired_rates(self, observation, state):
        out = np.full((self.n, 3), np.nan)
        for j, (policy, idx, s) in enumerate(zip(self.policies, self.rows, state)):
            value = desired_rates_of(policy, observation[idx], s) if self.has_desired_rates[j] else None
            if value is None:  # none at some step: none recorded for this policy (as a batch of its own would)
                self.has_desired_rates[j] = False
            else:
                out[idx] = value
        return out


def _groups(items: Sequence[Any], width: int, key) -> list[list[Any]]:
    """``items`` in order, split into runs of at most ``width`` that share ``key(item)``."""
    groups: dict[Any, list[list[Any]]] = {}
    order: list[list[Any]] = []
    for item in items:
        runs = groups.setdefault(key(item), [])
        if not runs or len(runs[-1]) >= width:
            runs.append([])
            order.append(runs[-1])
        runs[-1].append(item)
    return order


def cell_groups(
    cells: Sequence[tuple[str, Scenario]], rows_per_cell: int, max_rows: int = MAX_ROWS
) -> list[list[tuple[str, Scenario]]]:
    """``cells`` in order, as the batches :func:`rollout_cells` runs: runs of cells that share their control
    period, each of at most ``max_rows`` rows (``rows_per_cell``: policies × seeds; at least one cell each)."""
    width = max(1, int(max_rows) // max(1, rows_per_cell))
    return _groups(cells, width, key=lambda c: c[1].dt)


def rollout_cells(
    policies: Mapping[str, Any],
    cells: Sequence[tuple[str, Scenario]],
    seeds: Sequence[int],
    *,
    deterministic: bool = True,
    settling_band: float = M.SETTLING_BAND,
    max_rows: int = MAX_ROWS,
    progress: Callable[[float], None] | None = None,
) -> Iterator[tuple[list[str], dict[str, list[dict[str, Any]]], float]]:
    """Every policy on every cell's scenario, each reset with ``seeds``; yields per group of cells (at most
    ``max_rows`` rows, one control period) ``(cell names, {cell: episodes.csv rows}, wall seconds)`` as the
    group finishes. A cell's rows are policy-major in the order of ``policies`` with episode ``k`` on
    ``seeds[k]``, exactly as :func:`~quad_attitude_env.evaluation.evaluate` gives them (without wall times).

    Policies are objects (built once by the caller). ``progress(cells)`` is called at every control step with the
    fraction of a cell it advanced (for a progress bar over cells)."""
    seeds = [int(s) for s in seeds]
    names = list(policies)
    for group in cell_groups(cells, len(names) * len(seeds), max_rows):
        start = _time.perf_counter()
        env = CellsEnv([scn for _, scn in group], len(names) * len(seeds))
        if progress is not None:
            env.on_step = functools.partial(progress, len(group) / max(scn.n_steps for _, scn in group))
        try:
            rows = _run_group(policies, names, group, env, seeds, deterministic, settling_band)
        finally:
            env.close()
        yield [cell for cell, _ in group], rows, _time.perf_counter() - start


def _run_group(policies, names, group, env, seeds, deterministic, band) -> dict[str, list[dict[str, Any]]]:
    """``{cell: rows}`` of every policy in every cell of ``group`` on ``env`` (rows cell-major, then policy,
    then seed). Every row records what the metrics of any policy need; a policy without desired rates gets NaN
    rates in the batch, and its trajectories none (so its rate error is taken against the reference rates)."""
    n_seeds, per_cell = len(seeds), len(names) * len(seeds)
    rows_of = [
        np.array([c * per_cell + j * n_seeds + k for c in range(len(group)) for k in range(n_seeds)])
        for j in range(len(names))
    ]
    policy = RowsPolicy([policies[n] for n in names], rows_of, env.num_envs)
    all_seeds = [s for _ in group for _ in names for s in seeds]
    record = (*METRIC_SIGNALS, *REFERENCE_RATE_SIGNALS)
    trajs = rollout_batch(policy, env, all_seeds, deterministic=deterministic, record=record)
    out: dict[str, list[dict[str, Any]]] = {}
    for c, (cell, _) in enumerate(group):
        cell_env = env.envs[c]
        out[cell] = []
        for j, name in enumerate(names):
            for k in range(n_seeds):
                traj = trajs[c * per_cell + j * n_seeds + k]
                traj.policy, traj.episode = name, k
                traj.horizon = float(cell_env.scenario.episode_seconds)
                traj.torque_scale = np.asarray(cell_env.torque_scale, dtype=float).copy()
                if not policy.has_desired_rates[j]:
                    traj.desired_rates = None
                out[cell].append(M.episode_metrics(traj, band))
    return out
