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
(``reset_num_timesteps=False``), so at most one checkpoint interval is lost.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from quad_attitude_env.provenance import atomic_write, git_state

from .config import ENV_ID, Hyperparams, import_by_name, read_hyperparams

PRETRAINED_DIR = Path(__file__).resolve().parent / "pretrained"
VEC_BACKENDS = ("dummy", "subproc", "native")


@dataclass
class TrainConfig:
    """Everything a training run depends on (the CLI's arguments)."""

    hyperparams: str = "ppo"
    """rl-zoo3 hyperparameter file: a path or a name in ``agents/hyperparams/`` (``ppo``, ``residual``)."""
    scenario: str = "default"
    """Scenario preset of the training env (overrides ``env_kwargs.scenario`` of the file)."""
    timesteps: int | None = None
    """Total environment steps (default: the file's ``n_timesteps``)."""
    seed: int = 0
    out: str = "runs/ppo"
    resume: bool = False
    """Continue from ``out/checkpoints/latest.json`` if it exists."""
    n_envs: int | None = None
    """Parallel envs (default: the file's ``n_envs``)."""
    vec: str = "native"
    """``dummy`` (DummyVecEnv), ``subproc`` (SubprocVecEnv) or ``native`` (the batched vector env)."""
    checkpoint_freq: int = 50_000
    """Steps between checkpoints (also written at the end)."""
    eval_freq: int = 100_000
    """Steps between deterministic evaluations for the learning curve (0: none)."""
    eval_episodes: int = 4
    """Episodes per learning-curve point (seeds 10_000, 10_001, ...: disjoint from the evaluation seeds)."""
    env_overrides: dict[str, Any] = field(default_factory=dict)
    """Extra env keyword arguments (e.g. ``episode_seconds`` for quick tests)."""
    progress: bool = True
    torch_threads: int = 1
    ship: str | None = None
    """If set, copy the final model to ``agents/pretrained/<ship>.{zip,_vecnormalize.pkl,json}`` with an
    evaluation summary on 20 episodes (seeds 0..19) of the training scenario."""
    ship_scenarios: list[str] = field(default_factory=list)
    """Further scenarios evaluated into the shipped JSON (e.g. ``hard``)."""
    command: str | None = None
    """The command line (provenance)."""
    verbose: int = 0


# ---- envs ----------------------------------------------------------------------------------------------------
class EnvFactory:
    """Picklable env constructor (for SubprocVecEnv): ``gym.make(ENV_ID, **env_kwargs)`` + wrappers + Monitor."""

    def __init__(self, env_kwargs: dict[str, Any], wrappers: list[tuple[str, dict[str, Any]]],
                 monitor_path: str | None = None):
        self.env_kwargs = dict(env_kwargs)
        self.wrappers = list(wrappers)
        self.monitor_path = monitor_path

    def __call__(self) -> gym.Env:
        from stable_baselines3.common.monitor import Monitor

        import quad_attitude_env  # noqa: F401  (registers the id in subprocesses)

        env = gym.make(ENV_ID, **self.env_kwargs)
        env = Monitor(env, self.monitor_path)
        for name, kwargs in self.wrappers:
            env = import_by_name(name)(env, **kwargs)
        return env


def env_kwargs_for(hp: Hyperparams, cfg: TrainConfig) -> dict[str, Any]:
    kwargs = dict(hp.env_kwargs)
    kwargs["scenario"] = cfg.scenario
    kwargs.update(cfg.env_overrides)
    return kwargs


def make_vec_env(hp: Hyperparams, cfg: TrainConfig, n_envs: int, monitor_dir: Path | None):
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    env_kwargs = env_kwargs_for(hp, cfg)
    if cfg.vec == "native":
        from quad_attitude_env.sb3_vec import QuadAttitudeSB3VecEnv

        keys = sorted({k for name, _ in hp.env_wrapper
                       for k in getattr(getattr(import_by_name(name), "vec_wrapper", None), "info_keys", ())})
        venv = QuadAttitudeSB3VecEnv(n_envs, info_keys=tuple(keys), **env_kwargs)
        venv = VecMonitor(venv, str(monitor_dir / "vec") if monitor_dir else None)
        for name, kwargs in hp.env_wrapper:
            cls = import_by_name(name)
            vec_cls = getattr(cls, "vec_wrapper", None)
            if vec_cls is None:
                raise ValueError(f"env_wrapper {name} has no VecEnv form; use --vec dummy or subproc")
            venv = vec_cls(venv, **kwargs)
        return venv
    if monitor_dir is not None:
        monitor_dir.mkdir(parents=True, exist_ok=True)
    fns = [EnvFactory(env_kwargs, hp.env_wrapper, str(monitor_dir / str(i)) if monitor_dir else None)
           for i in range(n_envs)]
    if cfg.vec == "dummy":
        return DummyVecEnv(fns)
    if cfg.vec == "subproc":
        return SubprocVecEnv(fns, start_method="fork" if sys.platform.startswith("linux") else None)
    raise ValueError(f"vec must be one of {VEC_BACKENDS}, got {cfg.vec!r}")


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
    _write_json_atomic(tmp / "state.json", {"num_timesteps": steps, "time": time.time(), "wall_s": wall_s})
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


def _callbacks(cfg: TrainConfig, out: Path, hp: Hyperparams, start_wall: float, wall_offset: float):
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
                self.path.write_text("timesteps,wall_s,rmse_deg,return,terminations\n")

        def _on_step(self) -> bool:
            if cfg.eval_freq and self.num_timesteps - self.last >= cfg.eval_freq:
                self.last = self.num_timesteps
                self.evaluate()
            return True

        def evaluate(self) -> None:
            from .policy import LearnedAgent
            from .rollout import evaluate_seeds, summarize

            vn = self.model.get_vec_normalize_env()
            agent = LearnedAgent(self.model, vn.obs_rms if vn is not None and vn.norm_obs else None,
                                 vn.clip_obs if vn is not None else 10.0, vn.epsilon if vn is not None else 1e-8)
            factory = EnvFactory(env_kwargs_for(hp, cfg), hp.env_wrapper)
            seeds = range(10_000, 10_000 + cfg.eval_episodes)
            s = summarize(evaluate_seeds(agent, factory, seeds))
            wall = wall_offset + time.time() - start_wall
            with open(self.path, "a") as f:
                f.write(f"{self.num_timesteps},{wall:.1f},{s['rmse_deg']:.5f},{s['return']:.3f},{s['terminations']}\n")
            self.logger.record("eval/rmse_deg", s["rmse_deg"])
            self.logger.record("eval/return", s["return"])

    return [Checkpoint(), Curve()]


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
    from stable_baselines3 import PPO
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecNormalize

    torch.set_num_threads(cfg.torch_threads)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    hp = read_hyperparams(cfg.hyperparams)
    total = int(cfg.timesteps if cfg.timesteps is not None else hp.n_timesteps)
    n_envs = int(cfg.n_envs or hp.n_envs)
    algo_kwargs = dict(hp.algo_kwargs)
    policy = algo_kwargs.pop("policy", "MlpPolicy")
    if isinstance(policy, str) and "." in policy:
        policy = import_by_name(policy)

    ckpt = latest_checkpoint(out) if cfg.resume else None
    set_random_seed(cfg.seed)
    venv = make_vec_env(hp, cfg, n_envs, out / "monitor")
    wall_offset = 0.0
    if ckpt is not None:
        state = json.loads((ckpt / "state.json").read_text())
        if (ckpt / "vecnormalize.pkl").exists():
            venv = VecNormalize.load(str(ckpt / "vecnormalize.pkl"), venv)
        wall_offset = float(state.get("wall_s") or 0.0)  # training wall time up to the checkpoint
        venv.seed(cfg.seed + int(state["num_timesteps"]))
        model = PPO.load(ckpt / "model.zip", env=venv, device="cpu", tensorboard_log=str(out / "tb"))
        print(f"resuming from {ckpt} at {model.num_timesteps} steps", flush=True)
    else:
        if hp.normalize is not None:
            venv = VecNormalize(venv, **hp.normalize)
        model = PPO(policy, venv, seed=cfg.seed, device="cpu", tensorboard_log=str(out / "tb"),
                    verbose=cfg.verbose, **algo_kwargs)

    commands = [cfg.command]
    if ckpt is not None and (out / "commands.json").exists():
        commands = [*json.loads((out / "commands.json").read_text())["commands"], cfg.command]
    _write_json_atomic(out / "commands.json", {"commands": commands})
    remaining = max(0, total - int(model.num_timesteps))
    start = time.time()
    callbacks = _callbacks(cfg, out, hp, start, wall_offset)
    try:
        if remaining > 0:
            model.learn(remaining, callback=callbacks, reset_num_timesteps=ckpt is None,
                        progress_bar=cfg.progress, tb_log_name="PPO")
    finally:
        wall = wall_offset + time.time() - start
    save_checkpoint(model, out, wall)
    if cfg.eval_freq and remaining > 0 and callbacks[1].last != model.num_timesteps:
        callbacks[1].evaluate()

    meta = {
        "kind": "residual" if any(name.endswith("ResidualWrapper") for name, _ in hp.env_wrapper) else "ppo",
        "algo": "PPO",
        "command": commands[0],
        "commands": commands,
        "config": _jsonable(dataclasses.asdict(cfg)),
        "hyperparams": _jsonable(hp.raw),
        "env_id": ENV_ID,
        "env_kwargs": _jsonable(env_kwargs_for(hp, cfg)),
        "env_wrapper": _jsonable(hp.env_wrapper),
        "seed": cfg.seed,
        "num_timesteps": int(model.num_timesteps),
        "n_envs": n_envs,
        "vec": cfg.vec,
        "wall_time_s": round(wall, 1),
        "git": git_state(),
        "versions": _versions(),
    }
    if meta["kind"] == "residual":
        meta["residual"] = describe_residual(hp, cfg)
    model.save(out / "model.zip")
    vn = model.get_vec_normalize_env()
    if vn is not None:
        vn.save(str(out / "vecnormalize.pkl"))
    _write_json_atomic(out / "meta.json", meta)
    venv.close()
    if cfg.ship:
        ship(out, cfg.ship, scenarios=tuple(cfg.ship_scenarios))
    return out / "model.zip"


def describe_residual(hp: Hyperparams, cfg: TrainConfig) -> dict[str, Any]:
    """The resolved residual configuration (base controller class and exact parameters, β)."""
    env = EnvFactory(env_kwargs_for(hp, cfg), hp.env_wrapper)()
    try:
        w = env
        while not hasattr(w, "base_params"):
            w = w.env
        return {"base": w.base_name, "base_class": type(w.base).__name__, "base_params": w.base_params,
                "beta": w.beta, "include_base_action": w.include_base_action}
    finally:
        env.close()


def _versions() -> dict[str, str]:
    import stable_baselines3
    import torch

    import quad_attitude_env

    return {"python": sys.version.split()[0], "numpy": np.__version__, "torch": torch.__version__,
            "stable_baselines3": stable_baselines3.__version__, "gymnasium": gym.__version__,
            "quad_attitude_env": quad_attitude_env.__version__}


def ship(run_dir: str | Path, name: str, episodes: int = 20, dest: Path = PRETRAINED_DIR,
         baselines: tuple[str, ...] | None = None, scenarios: tuple[str, ...] = ()) -> Path:
    """Copy a finished run into ``dest`` as ``<name>.zip``, ``<name>_vecnormalize.pkl``, ``<name>.json`` (its
    meta plus an evaluation on seeds ``0..episodes-1`` of its training scenario — and of ``scenarios`` — against
    the ``baselines`` that are available, with paired bootstrap intervals of the mean 3-axis RMSE) and
    ``<name>_learning_curve.png``."""
    run_dir = Path(run_dir)
    dest.mkdir(parents=True, exist_ok=True)
    meta = json.loads((run_dir / "meta.json").read_text())
    if baselines is None:
        baselines = ("pid", "ppn_pi_tuned", "ppn_pi") + (("ppo",) if meta["kind"] == "residual" else ())
    shutil.copyfile(run_dir / "model.zip", dest / f"{name}.zip")
    if (run_dir / "vecnormalize.pkl").exists():
        shutil.copyfile(run_dir / "vecnormalize.pkl", dest / f"{name}_vecnormalize.pkl")
    if (run_dir / "learning_curve.csv").exists():
        shutil.copyfile(run_dir / "learning_curve.csv", dest / f"{name}_learning_curve.csv")
    env_kwargs = {k: v for k, v in meta["env_kwargs"].items() if k != "reward"}
    train_scenario = env_kwargs.pop("scenario", "default")
    meta["eval"] = {}
    _write_json_atomic(dest / f"{name}.json", meta)  # load_agent reads the wrappers from it
    for scenario in dict.fromkeys((train_scenario, *scenarios)):
        meta["eval"][scenario] = compare(dest / f"{name}.zip", name, scenario, episodes, baselines, **env_kwargs)
    _write_json_atomic(dest / f"{name}.json", meta)
    if (run_dir / "learning_curve.csv").exists():
        plot_learning_curve(run_dir / "learning_curve.csv", dest / f"{name}_learning_curve.png",
                            meta["eval"][train_scenario], name)
    return dest / f"{name}.zip"


def compare(agent_path: str | Path, name: str, scenario: str, episodes: int = 20,
            baselines: tuple[str, ...] = ("pid", "ppn_pi_tuned", "ppn_pi", "ppo"), **env_kwargs: Any) -> dict:
    """Evaluate ``agent_path`` and the available ``baselines`` on seeds ``0..episodes-1`` of ``scenario``
    (``quad_attitude_env.evaluation``); mean 3-axis RMSE per policy and paired differences agent − baseline."""
    from quad_attitude_env import metrics as M
    from quad_attitude_env.evaluation import evaluate, make_policy

    from .policy import load_agent

    policies: dict[str, Any] = {name: load_agent(agent_path)}
    skipped = {}
    for b in baselines:
        if b == name:
            continue
        try:
            policies[b] = make_policy(b)
        except ValueError as exc:
            skipped[b] = str(exc)
    res = evaluate(policies, scenario=scenario, seeds=range(episodes), keep_trajectories=False, **env_kwargs)
    axes = ("roll", "pitch", "yaw")
    rmse = {n: np.mean([res.column(f"rmse_{a}_deg", n) for a in axes], axis=0) for n in res.policies}
    out: dict[str, Any] = {"scenario": scenario, "seeds": list(range(episodes)), "env_overrides": env_kwargs,
                           "metric": "rmse_mean_deg = mean over roll/pitch/yaw of the per-episode RMSE [deg]",
                           "skipped": skipped, "policies": {}, "paired": {}}
    for n in res.policies:
        m, lo, hi = M.bootstrap_ci(rmse[n], M.mean, n_boot=10_000, seed=0)
        out["policies"][n] = {
            "rmse_mean_deg": m, "ci": [lo, hi],
            **{f"rmse_{a}_deg": float(res.column(f"rmse_{a}_deg", n).mean()) for a in axes},
            "terminations": int(res.column("terminated", n).sum()),
            "envelope_violation_angle": float(np.nanmean(res.column("envelope_violation_angle", n))),
            "envelope_violation_rate": float(np.nanmean(res.column("envelope_violation_rate", n))),
            "effort": float(res.column("effort", n).mean()),
            "per_episode_rmse_mean_deg": [round(float(x), 5) for x in rmse[n]],
        }
    for b in res.policies[1:]:
        d = rmse[name] - rmse[b]
        m, lo, hi = M.bootstrap_ci(d, M.mean, n_boot=10_000, seed=0)
        out["paired"][f"{name} - {b}"] = {"mean_diff": m, "ci": [lo, hi], "relative": m / float(rmse[b].mean()),
                                          "fraction_a_better": float(np.mean(d < 0))}
    return out


def plot_learning_curve(csv_path: Path, png_path: Path, summary: dict | None = None, name: str = "agent") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = np.genfromtxt(csv_path, delimiter=",", names=True)
    data = np.atleast_1d(data)
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=100)
    ax.plot(data["timesteps"], data["rmse_deg"], "o-", label=f"{name} (deterministic, seeds 10000+)")
    for b, style in (("pid", "--"), ("ppn_pi_tuned", ":"), ("ppo", "-.")):
        if summary and b in summary.get("policies", {}) and b != name:
            ax.axhline(summary["policies"][b]["rmse_mean_deg"], ls=style, color="k", lw=1,
                       label=f"{b} (20 eval episodes)")
    ax.set_yscale("log")
    ax.set_xlabel("training steps")
    ax.set_ylabel("RMSE over all axes [deg]")
    if np.all(np.diff(data["wall_s"]) > 0) and np.all(np.diff(data["timesteps"]) > 0):
        top = ax.secondary_xaxis("top", functions=(lambda x: np.interp(x, data["timesteps"], data["wall_s"]),
                                                    lambda w: np.interp(w, data["wall_s"], data["timesteps"])))
        top.set_xlabel("training wall time [s]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(png_path)
    plt.close(fig)
