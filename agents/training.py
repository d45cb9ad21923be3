"""PPO training shared by the plain agent and the residual agent (the residual is the same training with a
:class:`~agents.residual.ResidualWrapper` in the hyperparameter file's ``env_wrapper``).

Run layout under ``out``::

    model.zip, vecnormalize.pkl, meta.json       final model, its observation statistics, provenance
    checkpoints/step_<n>/{model.zip, vecnormalize.pkl, state.json}   every ``checkpoint_freq`` steps
    checkpoints/latest.json                       pointer to the newest complete checkpoint (atomic rename)
    tb/                                           TensorBoard logs
    monitor/                                      per-env episode CSVs (Monitor)
    learning_curve.csv                            periodic deterministic evaluation (RMSE on fixed seeds)

A killed run restarted with ``resume=True`` continues from the newest checkpoint with the step count kept
(``reset_num_timesteps=False``), so at most one checkpoint interval is lost; its monitor logs and learning curve
are first cut back to where the checkpoint was (:func:`rewind_logs`) and then appended to, so no row is
repeated and no episode finished before the checkpoint is lost.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from quad_attitude_env.provenance import atomic_write, git_state
from quad_attitude_env.scenarios import make_scenario

from .config import (
    ENV_ID,
    VEC_BACKENDS,
    Hyperparams,
    TrainConfig,
    algo_class,
    env_wrappers,
    import_by_name,
    mix_counts,
    read_hyperparams,
    resolve,
)

LEARNING_CURVE_HEADER = "timesteps,wall_s,rmse_mean_deg,return,terminations\n"
"""Columns of ``learning_curve.csv``: steps, training wall time [s], and over the curve's seeds the mean of
``episodes.csv``'s ``rmse_mean_deg`` [deg], the mean return and the number of crashes."""
CURVE_SEED = 10_000
"""First seed of the learning curve's episodes (validation seeds, disjoint from the evaluation seeds 0..)."""


# ---- envs ----------------------------------------------------------------------------------------------------
class EnvFactory:
    """Picklable env constructor (for SubprocVecEnv): ``gym.make(ENV_ID, **env_kwargs)`` + wrappers + Monitor."""

    def __init__(
        self,
        env_kwargs: dict[str, Any],
        wrappers: list[tuple[str, dict[str, Any]]],
        monitor_path: str | None = None,
        monitor_start: float | None = None,
    ):
        self.env_kwargs = dict(env_kwargs)
        self.wrappers = list(wrappers)
        self.monitor_path = monitor_path
        self.monitor_start = monitor_start
        """Resumed run: the existing monitor log's ``t_start``; rows are appended to it (times keep counting)."""

    def __call__(self) -> gym.Env:
        from stable_baselines3.common.monitor import Monitor

        import quad_attitude_env  # noqa: F401  (registers the id in subprocesses)

        env = gym.make(ENV_ID, **self.env_kwargs)
        env = Monitor(env, self.monitor_path, override_existing=self.monitor_start is None)
        if self.monitor_start is not None:
            env.t_start = self.monitor_start
        return wrap_env(env, self.wrappers)


def build_transforms(wrappers: list[tuple[str, dict[str, Any]]], scenario) -> list:
    """The :class:`~agents.transform.Transform` of each ``env_wrapper`` entry, built for ``scenario``."""
    from .transform import Transform

    out = []
    for name, kwargs in wrappers:
        cls = import_by_name(name)
        if not (isinstance(cls, type) and issubclass(cls, Transform)):
            raise ValueError(f"env_wrapper {name} is not a batched Transform (agents.transform); it has no VecEnv form")
        out.append(cls(scenario, **kwargs))
    return out


def wrap_env(env: gym.Env, wrappers: list[tuple[str, dict[str, Any]]]) -> gym.Env:
    """``env`` with the ``env_wrapper`` entries applied in order: consecutive batched transforms as one
    :class:`~agents.transform.TransformEnv`, any other name as the gymnasium wrapper it names."""
    from .transform import Transform, TransformEnv

    pending: list = []
    for name, kwargs in wrappers:
        cls = import_by_name(name)
        if isinstance(cls, type) and issubclass(cls, Transform):
            pending.append(cls(env.unwrapped.scenario, **kwargs))
            continue
        if pending:
            env, pending = TransformEnv(env, pending), []
        env = cls(env, **kwargs)
    return TransformEnv(env, pending) if pending else env


def env_kwargs_for(hp: Hyperparams, cfg: TrainConfig) -> dict[str, Any]:
    kwargs = dict(hp.env_kwargs)
    kwargs["scenario"] = cfg.scenario or kwargs.get("scenario") or "default"
    kwargs.update(cfg.env_overrides)
    if cfg.airframe is not None:
        kwargs["airframe"] = cfg.airframe
    return kwargs


def block_kwargs(env_kwargs: dict[str, Any], cfg: TrainConfig, k: int, scenario: str) -> dict[str, Any]:
    """The env keyword arguments of block ``k`` of a ``--mix`` run: the run's, on ``scenario``, and for the mix
    blocks (k ≥ 1) their ``--mix-kwargs`` entry (or the one entry for all) on top."""
    extra = {}
    if k and cfg.mix_overrides:
        extra = cfg.mix_overrides[k - 1] if len(cfg.mix_overrides) > 1 else cfg.mix_overrides[0]
    return {**env_kwargs, "scenario": scenario, **extra}


def make_vec_env(hp: Hyperparams, cfg: TrainConfig, n_envs: int, monitor_dir: Path | None, append: bool = False):
    """The run's VecEnv with its monitor logs in ``monitor_dir``; ``append`` (a resumed run) continues existing
    logs instead of starting them afresh."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    cfg = resolve(cfg, hp)
    env_kwargs = env_kwargs_for(hp, cfg)
    if cfg.vec == "native":
        from quad_attitude_env.sb3_vec import QuadAttitudeSB3VecEnv, ScenarioMixVecEnv

        from .transform import TransformVecEnv, vec_scenario

        blocks = mix_counts(cfg, n_envs)
        if len(blocks) == 1:
            venv = QuadAttitudeSB3VecEnv(n_envs, **env_kwargs)
        else:
            venv = ScenarioMixVecEnv(
                [QuadAttitudeSB3VecEnv(n, **block_kwargs(env_kwargs, cfg, k, s)) for k, (s, n) in enumerate(blocks)]
            )
        start = _monitor_start(monitor_dir / "vec.monitor.csv") if (append and monitor_dir) else None
        venv = VecMonitor(venv, str(monitor_dir / "vec") if monitor_dir and start is None else None)
        if start is not None:
            from stable_baselines3.common.monitor import ResultsWriter

            venv.t_start = start
            venv.results_writer = ResultsWriter(str(monitor_dir / "vec"), override_existing=False)
        if hp.env_wrapper:
            venv = TransformVecEnv(venv, build_transforms(hp.env_wrapper, vec_scenario(venv)))
        return venv
    if monitor_dir is not None:
        monitor_dir.mkdir(parents=True, exist_ok=True)
    paths = [monitor_dir / str(i) if monitor_dir else None for i in range(n_envs)]
    fns = [
        EnvFactory(env_kwargs, hp.env_wrapper, path and str(path),
                   _monitor_start(path.with_suffix(".monitor.csv")) if (append and path) else None)
        for path in paths
    ]  # fmt: skip
    if cfg.vec == "dummy":
        return DummyVecEnv(fns)
    if cfg.vec == "subproc":
        return SubprocVecEnv(fns, start_method="fork" if sys.platform.startswith("linux") else None)
    raise ValueError(f"vec must be one of {VEC_BACKENDS}, got {cfg.vec!r}")


# ---- monitor logs and the learning curve on resume -----------------------------------------------------------
def _monitor_start(path: Path) -> float | None:
    """``t_start`` of an existing monitor log (its JSON header line), None if there is none to continue."""
    try:
        with open(path) as f:
            return float(json.loads(f.readline().lstrip("#"))["t_start"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _log_sizes(out: Path) -> dict[str, int]:
    """Sizes [bytes] of the run's monitor logs (every row is flushed as it is written)."""
    return {str(p.relative_to(out)): p.stat().st_size for p in sorted((out / "monitor").glob("*.monitor.csv"))}


def rewind_logs(out: Path, state: dict[str, Any]) -> None:
    """Put the logs of a run back where its checkpoint ``state`` was: each monitor log cut to its size at the
    checkpoint (the episodes finished after it are run again) and ``learning_curve.csv`` to its rows up to the
    checkpoint's step, so the resumed run neither repeats nor loses a row."""
    for name, size in state.get("log_bytes", {}).items():
        path = out / name
        if path.exists() and path.stat().st_size > size:
            with open(path, "r+b") as f:
                f.truncate(size)
    curve = out / "learning_curve.csv"
    if curve.exists():
        steps = int(state["num_timesteps"])
        lines = curve.read_text().splitlines(keepends=True)
        kept = lines[:1] + [line for line in lines[1:] if line.split(",", 1)[0].isdigit()
                            and int(line.split(",", 1)[0]) <= steps]  # fmt: skip
        if kept != lines:
            atomic_write(curve, "".join(kept))


# ---- checkpoints ---------------------------------------------------------------------------------------------
def _write_json_atomic(path: Path, data: dict[str, Any]) -> None:
    atomic_write(path, json.dumps(data, indent=2, default=str))


def save_checkpoint(model, out: Path, wall_s: float | None = None, keep: int = 2) -> Path:
    """Write model + VecNormalize + step count into a fresh directory, then point ``latest.json`` at it."""
    ckdir = out / "checkpoints"
    ckdir.mkdir(parents=True, exist_ok=True)
    steps = int(model.num_timesteps)
    final = ckdir / f"step_{steps:010d}"
    tmp = ckdir / f".tmp_step_{steps:010d}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    model.save(tmp / "model.zip")
    vn = model.get_vec_normalize_env()
    if vn is not None:
        vn.save(str(tmp / "vecnormalize.pkl"))
    state = {"num_timesteps": steps, "time": time.time(), "wall_s": wall_s, "log_bytes": _log_sizes(out)}
    _write_json_atomic(tmp / "state.json", state)
    shutil.rmtree(final, ignore_errors=True)
    os.replace(tmp, final)
    _write_json_atomic(ckdir / "latest.json", {"dir": final.name, "num_timesteps": steps})
    old = sorted(p for p in ckdir.glob("step_*") if p.is_dir())
    for p in old[:-keep]:
        shutil.rmtree(p, ignore_errors=True)
    return final


def latest_checkpoint(out: Path) -> Path | None:
    pointer = Path(out) / "checkpoints" / "latest.json"
    if not pointer.exists():
        return None
    d = pointer.parent / json.loads(pointer.read_text())["dir"]
    return d if (d / "model.zip").exists() else None


def _callbacks(
    cfg: TrainConfig, out: Path, start_wall: float, wall_offset: float, curve_meta: dict[str, Any], selection=None
):
    """Checkpoints, the learning curve (the agent :func:`agents.loading.agent_from` builds from ``curve_meta``,
    :func:`run_meta`), the wall-clock stop and, with a ``selection`` rule, the margin-aware selection."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Checkpoint(BaseCallback):
        def __init__(self):
            super().__init__()
            self.last = None

        def _on_training_start(self) -> None:
            self.last = self.num_timesteps

        def _on_step(self) -> bool:
            if cfg.checkpoint_freq and self.num_timesteps - self.last >= cfg.checkpoint_freq:
                save_checkpoint(self.model, out, wall_offset + time.time() - start_wall)
                self.last = self.num_timesteps
            return True

    class Curve(BaseCallback):
        """Deterministic evaluation every ``eval_freq`` steps → ``learning_curve.csv`` and TensorBoard."""

        def __init__(self):
            super().__init__()
            self.last = None
            self.path = out / "learning_curve.csv"

        def _on_training_start(self) -> None:
            self.last = self.num_timesteps
            if not self.path.exists():
                self.path.write_text(LEARNING_CURVE_HEADER)

        def _on_step(self) -> bool:
            if cfg.eval_freq and self.num_timesteps - self.last >= cfg.eval_freq:
                self.last = self.num_timesteps
                self.evaluate()
            return True

        def evaluate(self) -> None:
            from quad_attitude_env.metrics import episode_metrics
            from quad_attitude_env.rollout import rollout_batch

            from .loading import agent_from

            agent = agent_from(self.model, self.model.get_vec_normalize_env(), curve_meta)
            env_kwargs = dict(curve_meta["env_kwargs"])
            scenario = env_kwargs.pop("scenario")
            seeds = range(CURVE_SEED, CURVE_SEED + cfg.eval_episodes)
            trajs = rollout_batch(agent, None, seeds, scenario=scenario, name="agent", **env_kwargs)
            rows = [episode_metrics(t) for t in trajs]
            rmse = float(np.mean([r["rmse_mean_deg"] for r in rows]))
            ret = float(np.mean([r["return"] for r in rows]))
            crashes = sum(r["terminated"] for r in rows)
            wall = wall_offset + time.time() - start_wall
            with open(self.path, "a") as f:
                f.write(f"{self.num_timesteps},{wall:.1f},{rmse:.5f},{ret:.3f},{crashes}\n")
            self.logger.record("eval/rmse_mean_deg", rmse)
            self.logger.record("eval/return", ret)

    class WallClock(BaseCallback):
        """Stops training once the run's training wall time reaches ``max_wall_s``."""

        def _on_step(self) -> bool:
            return cfg.max_wall_s is None or wall_offset + time.time() - start_wall < cfg.max_wall_s

    class Select(BaseCallback):
        """Margin-aware selection (:mod:`agents.selection`) every ``select.every`` steps, whatever ``eval_freq``."""

        def __init__(self):
            super().__init__()
            self.selector, self.last = None, None

        def _on_training_start(self) -> None:
            self.last = self.num_timesteps
            if selection is not None and self.selector is None:
                self.selector = selection_state(out, selection, curve_meta)
                if not self.selector.history:  # the starting policy (a residual's base, an imitation) competes too
                    self.evaluate()

        def _on_step(self) -> bool:
            if self.selector is not None and self.num_timesteps - self.last >= self.selector.rule.every:
                self.last = self.num_timesteps
                self.evaluate()
            return True

        def evaluate(self) -> None:
            from .loading import agent_from

            vecnorm = self.model.get_vec_normalize_env()
            agent = agent_from(self.model, vecnorm, curve_meta)
            if self.selector.score(agent, self.num_timesteps):
                keep = out / "selected"
                keep.mkdir(exist_ok=True)
                self.model.save(keep / "model.zip")
                if vecnorm is not None:
                    vecnorm.save(str(keep / "vecnormalize.pkl"))
            _write_json_atomic(out / "selection.json", self.selector.record())

    callbacks = [Checkpoint(), Curve(), WallClock(), Select()]
    if cfg.progress:
        callbacks.append(progress_bar())
    return callbacks


def steps_to_run(asked: int, n_envs: int, n_steps: int = 1) -> int:
    """The environment steps ``learn(asked)`` runs: SB3 stops only after a whole rollout, so ``asked`` rounded up to
    whole ``n_steps`` × ``n_envs`` batches (on-policy: PPO's ``n_steps``; off-policy algorithms step ``n_envs`` at a
    time, ``n_steps=1``). E.g. 1,500,000 asked of PPO with 2048 × 16: 1,507,328."""
    batch = max(1, int(n_steps)) * max(1, int(n_envs))
    return -(-int(asked) // batch) * batch


def progress_bar():
    """The training progress bar (SB3's ``progress_bar=True`` bar, which counts past its total by up to a rollout):
    its total is :func:`steps_to_run` and its label says so when that is more than asked, and its count stops at the
    total (a run stopped early by ``--max-wall-s`` ends short of it)."""
    import warnings

    from stable_baselines3.common.callbacks import BaseCallback

    class ProgressBar(BaseCallback):
        def __init__(self):
            super().__init__()
            self.pbar, self.total, self.count = None, 0, 0

        def _on_training_start(self) -> None:
            from tqdm import TqdmExperimentalWarning
            from tqdm.rich import tqdm

            asked = self.locals["total_timesteps"] - self.model.num_timesteps
            n_steps = getattr(self.model, "n_steps", 1)
            self.total = steps_to_run(asked, self.training_env.num_envs, n_steps)
            label = "steps"
            if self.total != asked:
                label = f"steps ({asked:,} asked, whole {n_steps * self.training_env.num_envs:,}-step rollouts)"
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", TqdmExperimentalWarning)
                self.pbar = tqdm(total=self.total, desc=label)

        def _on_step(self) -> bool:
            step = min(self.training_env.num_envs, self.total - self.count)
            self.count += step
            self.pbar.update(step)
            return True

        def _on_training_end(self) -> None:
            self.pbar.refresh()
            self.pbar.close()

    return ProgressBar()


def selection_state(out: Path, rule: Any, curve_meta: dict[str, Any]):
    """A :class:`agents.selection.Selector` for the run's scenario, with the evaluations of an earlier part of the
    run (``OUT/selection.json``, kept when it resumes)."""
    from .selection import Selector

    env_kwargs = dict(curve_meta["env_kwargs"])
    scenario = make_scenario(env_kwargs.pop("scenario"), **env_kwargs)
    selector = Selector(rule, scenario)
    path = out / "selection.json"
    if path.exists() and (out / "selected" / "model.zip").exists():
        saved = json.loads(path.read_text())
        selector.history = saved.get("history", [])
        chosen = saved.get("chosen")
        selector.best = next((h for h in selector.history if h["step"] == chosen), None)
    return selector


# ---- provenance ----------------------------------------------------------------------------------------------
def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (str, int, float, bool)) or x is None:
        return x
    return repr(x)


# ---- train ---------------------------------------------------------------------------------------------------
def train(cfg: TrainConfig) -> Path:
    """Train (or resume) a run; returns the path of the final ``model.zip``."""
    import torch
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecNormalize

    cfg = dataclasses.replace(cfg, torch_threads=cfg.torch_threads or os.cpu_count() or 1)  # recorded in meta
    torch.set_num_threads(cfg.torch_threads)
    hp = read_hyperparams(cfg.hyperparams)
    cfg = resolve(cfg, hp)
    algo = algo_class(cfg.algo)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    hp = dataclasses.replace(hp, env_wrapper=env_wrappers(hp, cfg))
    total = int(cfg.timesteps if cfg.timesteps is not None else hp.n_timesteps)
    n_envs = int(cfg.n_envs or hp.n_envs)
    algo_kwargs = dict(hp.algo_kwargs)
    policy = algo_kwargs.pop("policy", "MlpPolicy")
    if isinstance(policy, str) and "." in policy:
        policy = import_by_name(policy)

    ckpt = latest_checkpoint(out) if cfg.resume else None
    if ckpt is not None:
        state = json.loads((ckpt / "state.json").read_text())
        rewind_logs(out, state)
    set_random_seed(cfg.seed)
    venv = make_vec_env(hp, cfg, n_envs, out / "monitor", append=ckpt is not None)
    wall_offset = 0.0
    if ckpt is not None:
        if (ckpt / "vecnormalize.pkl").exists():
            venv = VecNormalize.load(str(ckpt / "vecnormalize.pkl"), venv)
        wall_offset = float(state.get("wall_s") or 0.0)  # training wall time up to the checkpoint
        venv.seed(cfg.seed + int(state["num_timesteps"]))
        model = algo.load(ckpt / "model.zip", env=venv, device="cpu", tensorboard_log=str(out / "tb"))
        print(f"resuming from {ckpt} at {model.num_timesteps} steps", flush=True)
    else:
        if hp.normalize is not None:
            venv = VecNormalize(venv, **hp.normalize)
        model = algo(
            policy,
            venv,
            seed=cfg.seed,
            device="cpu",
            tensorboard_log=str(out / "tb"),
            verbose=cfg.verbose,
            **algo_kwargs,
        )
        if cfg.init_from is not None:
            from .warm_start import warm_start

            warm = warm_start(model, cfg.init_from, hp.env_wrapper)
            _write_json_atomic(out / "init_from.json", warm)
        if cfg.imitate is not None:
            from .imitation import imitate

            record = imitate(model, cfg.imitate, "tuned", steps=cfg.imitate_steps, seed=cfg.seed, **hp.imitation)
            _write_json_atomic(out / "imitation.json", _jsonable(record))
            wall_offset = record["wall_s"]  # counted in the run's training wall time
            print(f"imitated {cfg.imitate}: action MSE per round {record['action_mse']}, {record['wall_s']} s")

    commands = [cfg.command]
    if ckpt is not None and (out / "commands.json").exists():
        commands = [*json.loads((out / "commands.json").read_text())["commands"], cfg.command]
    _write_json_atomic(out / "commands.json", {"commands": commands})
    remaining = max(0, total - int(model.num_timesteps))
    core = run_meta(hp, cfg, algo.__name__)
    start = time.time()
    from .selection import SelectionRule

    selection = SelectionRule.from_dict(hp.select)
    callbacks = _callbacks(cfg, out, start, wall_offset, core, selection)
    try:
        if remaining > 0:
            model.learn(
                remaining,
                callback=callbacks,
                reset_num_timesteps=ckpt is None,
                tb_log_name=algo.__name__,
            )
    finally:
        wall = wall_offset + time.time() - start
    save_checkpoint(model, out, wall)
    if cfg.eval_freq and remaining > 0 and callbacks[1].last != model.num_timesteps:
        callbacks[1].evaluate()
    chosen = None
    if selection is not None:
        select = callbacks[3]
        if select.selector is None:  # nothing left to train: the earlier part's selection
            select.selector = selection_state(out, selection, core)
        if not select.selector.history or select.selector.history[-1]["step"] != model.num_timesteps:
            select.num_timesteps = model.num_timesteps
            select.model = model
            select.evaluate()
        chosen = select.selector.record()

    meta = {
        **core,
        "command": commands[0],
        "commands": commands,
        "config": _jsonable(dataclasses.asdict(cfg)),
        "hyperparams": _jsonable(hp.raw),
        "env_id": ENV_ID,
        "seed": cfg.seed,
        "num_timesteps": int(model.num_timesteps),
        "n_envs": n_envs,
        "vec": cfg.vec,
        "wall_time_s": round(wall, 1),
        "git": git_state(),
        "versions": _versions(),
    }
    if (out / "imitation.json").exists():
        meta["imitation"] = json.loads((out / "imitation.json").read_text())
    if (out / "init_from.json").exists():
        meta["init_from"] = json.loads((out / "init_from.json").read_text())
    if chosen is not None:
        meta["selection"] = chosen
    model.save(out / "model.zip")
    vn = model.get_vec_normalize_env()
    if vn is not None:
        vn.save(str(out / "vecnormalize.pkl"))
    if chosen is not None and chosen["chosen"] != int(model.num_timesteps):  # the selected policy is the result
        for name in ("model.zip", "vecnormalize.pkl"):
            if (out / "selected" / name).exists():
                shutil.copyfile(out / "selected" / name, out / f".{name}.tmp")
                os.replace(out / f".{name}.tmp", out / name)
    _write_json_atomic(out / "meta.json", meta)
    venv.close()
    return out / "model.zip"


def run_meta(hp: Hyperparams, cfg: TrainConfig, algo: str) -> dict[str, Any]:
    """What :func:`agents.loading.agent_from` needs of a run (``kind``, ``algo``, ``env_kwargs``,
    ``env_wrapper``, and a residual's resolved base): the core of ``meta.json``."""
    residual = any(name.endswith("ResidualWrapper") for name, _ in hp.env_wrapper)
    meta = {
        "kind": "residual" if residual else "ppo",
        "algo": algo,
        "env_kwargs": _jsonable(env_kwargs_for(hp, cfg)),
        "env_wrapper": _jsonable(hp.env_wrapper),
    }
    if residual:
        meta["residual"] = describe_residual(hp, cfg)
    return meta


def describe_residual(hp: Hyperparams, cfg: TrainConfig) -> dict[str, Any]:
    """The resolved residual configuration (base controller class and exact parameters, β)."""
    from .residual import ResidualWrapper

    env = gym.make(ENV_ID, **env_kwargs_for(hp, cfg))
    try:
        scenario = env.unwrapped.scenario
    finally:
        env.close()
    w = next(t for t in build_transforms(hp.env_wrapper, scenario) if isinstance(t, ResidualWrapper))
    return {
        "base": w.base_name,
        "base_class": type(w.base).__name__,
        "base_params": w.base_params,
        "beta": w.beta,
        "include_base_action": w.include_base_action,
    }


def _versions() -> dict[str, str]:
    import stable_baselines3
    import torch

    import quad_attitude_env

    return {
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "torch": torch.__version__,
        "stable_baselines3": stable_baselines3.__version__,
        "gymnasium": gym.__version__,
        "quad_attitude_env": quad_attitude_env.__version__,
    }
