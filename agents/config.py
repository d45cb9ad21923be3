"""A training run's configuration: hyperparameter files in rl-zoo3's format (``agents/hyperparams/<algo>.yml``)
and :class:`TrainConfig`, the run's options (the training scripts' flags, through :mod:`quad_attitude_env.cli`).

A file holds one mapping per env id; ``QuadAttitude-v0:`` is ours. Keys that rl-zoo3's ``ExperimentManager``
consumes itself (``n_envs``, ``n_timesteps``, ``normalize``, ``env_wrapper``, ``env_kwargs``, ...) are split off;
the rest are keyword arguments of the SB3 algorithm, with rl-zoo3's conventions: ``policy_kwargs`` may be a
Python string (evaluated with ``nn`` = ``torch.nn`` in scope), ``learning_rate``/``clip_range`` may be
``"lin_<x>"`` (linear decay to zero). The same file therefore trains through ``scripts/train_ppo.py`` and through
``python -m rl_zoo3.train --algo ppo --env QuadAttitude-v0 --gym-packages quad_attitude_env -conf <file>``.
"""

from __future__ import annotations

import copy
import dataclasses
import importlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from quad_attitude_env.cli import check_writable_dir, option
from quad_attitude_env.scenarios import SCENARIOS, make_scenario

from .residual_policy import BASES

HYPERPARAMS_DIR = Path(__file__).resolve().parent / "hyperparams"
ENV_ID = "QuadAttitude-v0"

ZOO_KEYS = (
    "n_envs",
    "n_timesteps",
    "normalize",
    "env_wrapper",
    "env_kwargs",
    "frame_stack",
    "callback",
    "vec_env_wrapper",
    "monitor_kwargs",
)
PROJECT_KEYS = ("algo", "mix", "mix_kwargs", "max_wall_s", "select", "imitation")
"""Keys of a hyperparameter file that this package's training reads and removes before the algorithm sees them:
``algo`` (an :data:`ALGOS` name; ``--algo`` overrides it), ``mix`` (a list of ``SCENARIO:N``, as ``--mix``),
``mix_kwargs`` (a list of env keyword mappings, as ``--mix-kwargs``), ``max_wall_s`` (the training wall-clock
budget [s], as ``--max-wall-s``), ``select`` (margin-aware checkpoint selection, :mod:`agents.selection`) and
``imitation`` (settings of :func:`agents.imitation.imitate` for ``--imitate``: ``rounds``, ``epochs``, ``noise``,
``batch_size``, ``learning_rate``)."""


class LinearSchedule:
    """rl-zoo3's ``lin_<x>``: ``x · progress_remaining`` (picklable, unlike a lambda under plain pickle)."""

    def __init__(self, initial: float):
        self.initial = float(initial)

    def __call__(self, progress_remaining: float) -> float:
        return self.initial * progress_remaining

    def __repr__(self) -> str:
        return f"lin_{self.initial:g}"


@dataclass
class Hyperparams:
    """One env's entry of a hyperparameter file, split into rl-zoo3's own keys and the algorithm's."""

    n_envs: int = 1
    n_timesteps: int = 1_000_000
    normalize: dict[str, Any] | None = None
    """``VecNormalize`` keyword arguments, or ``None`` for no normalization."""
    env_wrapper: list[tuple[str, dict[str, Any]]] = field(default_factory=list)
    """``(dotted class name, kwargs)`` applied to each env, innermost first."""
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    algo: str | None = None
    """The file's ``algo`` (None: not given)."""
    mix: list[str] = field(default_factory=list)
    """The file's ``mix`` entries (``SCENARIO:N``)."""
    mix_kwargs: list[dict[str, Any]] = field(default_factory=list)
    """The file's ``mix_kwargs`` (one mapping for all ``mix`` blocks, or one per entry)."""
    max_wall_s: float | None = None
    """The file's training wall-clock budget [s] (None: not given)."""
    select: dict[str, Any] | None = None
    """The file's ``select`` entry (:class:`agents.selection.SelectionRule` fields), or None: no selection."""
    imitation: dict[str, Any] = field(default_factory=dict)
    """The file's ``imitation`` entry: keyword arguments of :func:`agents.imitation.imitate` (empty: its defaults)."""
    algo_kwargs: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments of the SB3 algorithm (``policy`` included), schedules and ``policy_kwargs`` built."""
    raw: dict[str, Any] = field(default_factory=dict)
    """The entry as read (for provenance)."""


def _eval_python(text: str) -> Any:
    from torch import nn  # noqa: F401  (rl-zoo3 evaluates these strings with ``nn`` in scope)

    return eval(text, {"nn": nn, "dict": dict, "list": list, "tuple": tuple})  # noqa: S307 — rl-zoo3's format


def _schedule(value: Any) -> Any:
    if isinstance(value, str):
        kind, _, initial = value.partition("_")
        if kind != "lin":
            raise ValueError(f"unknown schedule {value!r}; only 'lin_<x>' is supported")
        return LinearSchedule(float(initial))
    return float(value)


def _wrappers(spec: Any) -> list[tuple[str, dict[str, Any]]]:
    if spec is None:
        return []
    items = spec if isinstance(spec, list) else [spec]
    out = []
    for item in items:
        if isinstance(item, str):
            out.append((item, {}))
        elif isinstance(item, dict) and len(item) == 1:
            ((name, kwargs),) = item.items()
            out.append((name, dict(kwargs or {})))
        else:
            raise ValueError(f"bad env_wrapper entry {item!r}")
    return out


def import_by_name(dotted: str) -> Any:
    module, _, name = dotted.rpartition(".")
    return getattr(importlib.import_module(module), name)


def read_hyperparams(path: str | Path, env_id: str = ENV_ID) -> Hyperparams:
    """Read the ``env_id`` entry of an rl-zoo3 hyperparameter file (a path, or a bare name like ``"ppo"``
    for ``agents/hyperparams/ppo.yml``)."""
    path = Path(path)
    if not path.suffix and not path.exists():
        path = HYPERPARAMS_DIR / f"{path}.yml"
    with open(path) as f:
        data = yaml.safe_load(f)
    if env_id not in data:
        raise ValueError(f"{path} has no entry {env_id!r} (has {sorted(data)})")
    raw = copy.deepcopy(data[env_id])
    hp = dict(raw)
    unknown_zoo = {"frame_stack", "callback", "vec_env_wrapper", "monitor_kwargs"} & set(hp)
    if unknown_zoo:
        raise ValueError(f"{path}: keys {sorted(unknown_zoo)} are not supported by agents.training")
    normalize = hp.pop("normalize", False)
    if isinstance(normalize, str):
        normalize = _eval_python(normalize)
    if normalize is True:
        normalize = {}
    if normalize is False:
        normalize = None
    algo = {k: v for k, v in hp.items() if k not in ZOO_KEYS + PROJECT_KEYS}
    if isinstance(algo.get("policy_kwargs"), str):
        algo["policy_kwargs"] = _eval_python(algo["policy_kwargs"])
    for key in ("learning_rate", "clip_range", "clip_range_vf"):
        if key in algo:
            algo[key] = _schedule(algo[key])
    for key in ("n_steps", "batch_size", "n_epochs"):
        if key in algo:
            algo[key] = int(algo[key])
    if normalize is not None and "gamma" in algo:
        normalize = {**normalize, "gamma": algo["gamma"]}  # as rl-zoo3 does
    return Hyperparams(
        n_envs=int(hp.get("n_envs", 1)),
        n_timesteps=int(float(hp.get("n_timesteps", 1_000_000))),
        normalize=normalize,
        env_wrapper=_wrappers(hp.get("env_wrapper")),
        env_kwargs=dict(hp.get("env_kwargs") or {}),
        algo=_file_algo(hp.get("algo"), path),
        mix=_str_list(hp.get("mix"), "mix", path),
        mix_kwargs=_dict_list(hp.get("mix_kwargs"), "mix_kwargs", path),
        max_wall_s=_positive(hp.get("max_wall_s"), "max_wall_s", path),
        select=_select(hp.get("select"), path),
        imitation=_imitation(hp.get("imitation"), path),
        algo_kwargs=algo,
        raw=raw,
    )


def _select(value: Any, path: Path) -> dict[str, Any] | None:
    """The ``select`` entry, checked (``ValueError`` naming the file and the field)."""
    if value is None:
        return None
    from .selection import SelectionRule

    if not isinstance(value, dict):
        raise ValueError(f"{path}: select must be a mapping of SelectionRule fields, got {value!r}")
    try:
        SelectionRule.from_dict(value)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{path}: {exc}") from exc
    return dict(value)


IMITATION_KEYS = ("rounds", "epochs", "noise", "batch_size", "learning_rate")


def _imitation(value: Any, path: Path) -> dict[str, Any]:
    """The ``imitation`` entry, checked for unknown keys (``ValueError`` naming the file and the valid keys)."""
    if value is None:
        return {}
    if not isinstance(value, dict) or set(value) - set(IMITATION_KEYS):
        raise ValueError(f"{path}: imitation must be a mapping with keys from {list(IMITATION_KEYS)}, got {value!r}")
    return dict(value)


def _file_algo(value: Any, path: Path) -> str | None:
    if value is not None and value not in ALGOS:
        raise ValueError(f"{path}: algo must be one of {ALGOS}, got {value!r}")
    return value


def _positive(value: Any, key: str, path: Path) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
        raise ValueError(f"{path}: {key} must be a number > 0, got {value!r}")
    return float(value)


def _str_list(value: Any, key: str, path: Path) -> list[str]:
    items = [] if value is None else value
    if not isinstance(items, list) or not all(isinstance(v, str) for v in items):
        raise ValueError(f"{path}: {key} must be a list of strings, got {value!r}")
    return list(items)


def _dict_list(value: Any, key: str, path: Path) -> list[dict[str, Any]]:
    items = [] if value is None else value
    if not isinstance(items, list) or not all(isinstance(v, dict) for v in items):
        raise ValueError(f"{path}: {key} must be a list of mappings, got {value!r}")
    return [dict(v) for v in items]


# ---- the run configuration ------------------------------------------------------------------------------------
VEC_BACKENDS = ("dummy", "subproc", "native")
"""How a run builds its VecEnv: ``DummyVecEnv``, ``SubprocVecEnv`` or the batched native vector env."""
HYPERPARAM_NAMES = tuple(
    sorted(str(p.relative_to(HYPERPARAMS_DIR).with_suffix("")) for p in HYPERPARAMS_DIR.rglob("*.yml"))
)
"""The hyperparameter files shipped in ``agents/hyperparams/``, by the name ``--hyperparams`` takes."""


ALGOS = ("ppo", "recurrent_ppo", "sac", "tqc")
"""SB3 algorithms a run can train: PPO, RecurrentPPO (sb3-contrib), SAC, TQC (sb3-contrib)."""


def algo_class(algo: str):
    """The SB3 class of an :data:`ALGOS` name, or of a meta.json's ``algo`` class name (``"PPO"``, ...)."""
    if algo in ("ppo", "PPO"):
        from stable_baselines3 import PPO as cls
    elif algo in ("recurrent_ppo", "RecurrentPPO"):
        from sb3_contrib import RecurrentPPO as cls
    elif algo in ("sac", "SAC"):
        from stable_baselines3 import SAC as cls
    elif algo in ("tqc", "TQC"):
        from sb3_contrib import TQC as cls
    else:
        raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
    return cls


@dataclass
class TrainConfig:
    """Everything a training run depends on; each field with help text is a flag of the training scripts."""

    hyperparams: str = option("ppo", f"rl-zoo3 hyperparameter file: a path, or one of {', '.join(HYPERPARAM_NAMES)}")
    scenario: str | None = option(
        None,
        "scenario preset of the training env (default: the file's env_kwargs.scenario, else default)",
        choices=sorted(SCENARIOS),
    )
    airframe: str | None = option(
        None, "the vehicle: an airframe preset (quad_attitude_env.airframes) or a YAML/JSON file (default: paper)"
    )
    algo: str | None = option(None, "SB3 algorithm (default: the file's algo, else ppo)", choices=ALGOS)
    timesteps: int | None = option(None, "total environment steps (default: the file's n_timesteps)")
    seed: int = option(0, "random seed of the run")
    seeds: str | None = option(
        None,
        "train a study of several seeds, e.g. 0-4 or 0,2,5: each into OUT/seed_S, --jobs at once, then "
        "OUT/study.json and study.md (the evaluation against the PID over the seeds)",
    )
    jobs: int | None = option(None, "seeds trained at once with --seeds (default: the machine's cores)")
    out: str = option("runs/ppo", "run directory, checked writable before any work")
    resume: bool = option(False, "continue from OUT/checkpoints/latest.json if it exists")
    n_envs: int | None = option(None, "parallel envs (default: the file's n_envs)")
    vec: str = option(
        "native",
        "dummy (DummyVecEnv), subproc (SubprocVecEnv) or native (the batched vector env)",
        choices=VEC_BACKENDS,
    )
    init_from: str | None = option(
        None, "start from this agent's weights and VecNormalize statistics (a built-in name, run dir or .zip)"
    )
    imitate: str | None = option(
        None,
        "warm start a PPO run by imitating this classical controller (its robust 'tuned' preset; DAgger, "
        "agents.imitation) before training",
        choices=BASES,
    )
    imitate_steps: int = option(200_000, "env steps per imitation round (2 rounds)")
    max_wall_s: float | None = option(
        None, "stop training after this many seconds of training wall time (equal-wall-clock comparisons)"
    )
    checkpoint_freq: int = option(50_000, "steps between checkpoints (also written at the end)")
    eval_freq: int = option(100_000, "steps between deterministic learning-curve evaluations (0: none)")
    eval_episodes: int = option(4, "episodes per learning-curve point (seeds 10000, 10001, ...)")
    mix: list[str] = option(
        [],
        "train on a scenario mixture: SCENARIO:N runs N of the n_envs on SCENARIO (same env overrides), "
        "the rest on --scenario (which the learning curve and --ship evaluate); default: the file's mix",
        metavar="SCENARIO:N",
    )
    mix_overrides: list[dict] = option(
        [],
        "env keyword arguments of the --mix blocks only, as JSON: one object for every block, or one per --mix "
        "entry (top-level keys replace the run's); default: the file's mix_kwargs",
        flag="--mix-kwargs",
        metavar="JSON",
    )
    env_overrides: dict[str, Any] = option(
        {}, "extra env keyword arguments as JSON, e.g. '{\"episode_seconds\": 1}'", flag="--env-kwargs", metavar="JSON"
    )
    progress: bool = option(True, "hide the progress bar (shown by default)")
    torch_threads: int | None = option(
        None, "torch threads (default: every core; each seed of a --seeds study gets cores // --jobs)"
    )
    ship: str | None = option(
        None,
        "copy the result to agents/pretrained/<SHIP>.* with an evaluation summary on "
        "seeds 0..19 of the training scenario",
    )
    ship_scenarios: list[str] = option(
        [], "also evaluate these scenarios for --ship", choices=sorted(SCENARIOS), nargs="*"
    )
    verbose: int = option(0, "SB3 verbosity", choices=(0, 1, 2))
    base: str | None = None
    """Residual runs: the base controller (``ppn_pi`` or ``pid``) replacing the file's ``ResidualWrapper`` base."""
    base_preset: str | None = None
    """Residual runs: the base's parameter preset replacing the file's ``base_params``."""
    command: str | None = None
    """The command line (provenance)."""


def resolve(cfg: TrainConfig, hp: Hyperparams) -> TrainConfig:
    """``cfg`` with what its flags left unset taken from the hyperparameter file ``hp``: ``scenario`` (the file's
    ``env_kwargs.scenario``, else ``default``), ``algo`` (else ``ppo``), ``mix`` and ``mix_overrides`` (the
    file's ``mix``/``mix_kwargs``, when no ``--mix`` is given), ``max_wall_s``. An explicit flag always wins."""
    from_file = not cfg.mix
    return dataclasses.replace(
        cfg,
        scenario=cfg.scenario or hp.env_kwargs.get("scenario") or "default",
        algo=cfg.algo or hp.algo or "ppo",
        mix=list(cfg.mix) if cfg.mix else list(hp.mix),
        mix_overrides=list(cfg.mix_overrides) if (cfg.mix_overrides or not from_file) else list(hp.mix_kwargs),
        max_wall_s=cfg.max_wall_s if cfg.max_wall_s is not None else hp.max_wall_s,
    )


def check_config(cfg: TrainConfig) -> None:
    """``ValueError`` naming the flag for a configuration that cannot run (before any work)."""
    path = Path(cfg.hyperparams)
    if not path.exists() and cfg.hyperparams not in HYPERPARAM_NAMES:
        raise ValueError(f"--hyperparams {cfg.hyperparams!r}: no such file; available: {', '.join(HYPERPARAM_NAMES)}")
    hp = read_hyperparams(cfg.hyperparams)
    cfg = resolve(cfg, hp)
    for flag, value in (("--checkpoint-freq", cfg.checkpoint_freq), ("--eval-freq", cfg.eval_freq)):
        if value < 0:
            raise ValueError(f"{flag} must be >= 0, got {value}")
    positive = {
        "--timesteps": cfg.timesteps,
        "--n-envs": cfg.n_envs,
        "--torch-threads": cfg.torch_threads,
        "--eval-episodes": cfg.eval_episodes,
        "--imitate-steps": cfg.imitate_steps,
    }
    if cfg.max_wall_s is not None and not cfg.max_wall_s > 0:
        raise ValueError(f"--max-wall-s must be > 0, got {cfg.max_wall_s}")
    for flag, value in positive.items():
        if value is not None and value < 1:
            raise ValueError(f"{flag} must be >= 1, got {value}")
    if cfg.base is not None or cfg.base_preset is not None:
        from .residual_policy import BASE_PRESETS

        entry = next((kw for name, kw in hp.env_wrapper if name.endswith("ResidualWrapper")), None)
        if entry is None:
            raise ValueError(
                f"--base/--base-preset need a residual hyperparameter file; {cfg.hyperparams!r} has no ResidualWrapper"
            )
        base = cfg.base or entry.get("base", "ppn_pi")
        if cfg.base_preset is not None and cfg.base_preset not in BASE_PRESETS[base]:
            raise ValueError(
                f"--base-preset {cfg.base_preset!r} is not a preset of {base}; "
                f"available: {', '.join(BASE_PRESETS[base])}"
            )
    if cfg.seeds is not None:
        from .study import parse_seeds

        parse_seeds(cfg.seeds)
    if cfg.jobs is not None and cfg.jobs < 1:
        raise ValueError(f"--jobs must be >= 1, got {cfg.jobs}")
    if cfg.imitate is not None and cfg.init_from is not None:
        raise ValueError("--imitate and --init-from both set the starting weights; give one")
    if cfg.imitate is not None and cfg.algo != "ppo":
        raise ValueError(f"--imitate fits a PPO MLP policy; --algo {cfg.algo} has no such actor")
    mix_counts(cfg, int(cfg.n_envs or hp.n_envs))
    if cfg.mix_overrides and not cfg.mix:
        raise ValueError("--mix-kwargs applies to the --mix blocks; give --mix too")
    if len(cfg.mix_overrides) not in (0, 1, len(cfg.mix)):
        raise ValueError(
            f"--mix-kwargs takes one JSON object for all --mix blocks or one per entry ({len(cfg.mix)}), "
            f"got {len(cfg.mix_overrides)}"
        )
    if cfg.mix and cfg.vec != "native":
        raise ValueError(f"--mix needs --vec native (the batched vector env), got --vec {cfg.vec}")
    _check_env_kwargs(hp, cfg)
    check_writable_dir(cfg.out)


def _check_env_kwargs(hp: Hyperparams, cfg: TrainConfig) -> None:
    """Build the scenario of the run's env keyword arguments (the file's ``env_kwargs``, ``--scenario``,
    ``--env-kwargs``) and of each ``--mix`` block (with its ``--mix-kwargs``): a bad field fails here, named."""
    base = {**hp.env_kwargs, "scenario": cfg.scenario, **cfg.env_overrides}
    if cfg.airframe is not None:
        from quad_attitude_env.airframes import load_airframe

        try:
            load_airframe(cfg.airframe)
        except ValueError as exc:
            raise ValueError(f"--airframe: {exc}") from None
        base["airframe"] = cfg.airframe
    blocks = [("--env-kwargs", base)]
    for k, entry in enumerate(cfg.mix):
        extra = {}
        if cfg.mix_overrides:
            extra = cfg.mix_overrides[k] if len(cfg.mix_overrides) > 1 else cfg.mix_overrides[0]
        blocks.append(("--mix-kwargs", {**base, "scenario": entry.partition(":")[0], **extra}))
    for flag, kwargs in blocks:
        kwargs = {key: value for key, value in kwargs.items() if key != "render_mode"}
        try:
            make_scenario(kwargs.pop("scenario"), **kwargs)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{flag}: {exc}") from None


def mix_counts(cfg: TrainConfig, n_envs: int) -> list[tuple[str, int]]:
    """The run's ``(scenario, n_envs)`` blocks out of ``n_envs``: ``--scenario`` first with the envs ``--mix``
    leaves, then each ``--mix SCENARIO:N`` entry. ``ValueError`` naming ``--mix`` for a malformed entry or no
    envs left."""
    blocks = []
    for entry in cfg.mix:
        name, sep, count = entry.partition(":")
        if not sep or name not in SCENARIOS or not count.isdigit() or int(count) < 1:
            raise ValueError(
                f"--mix {entry!r}: expected SCENARIO:N with N >= 1 and SCENARIO one of {', '.join(sorted(SCENARIOS))}"
            )
        blocks.append((name, int(count)))
    left = n_envs - sum(n for _, n in blocks)
    if left < 1:
        raise ValueError(f"--mix takes {n_envs - left} of {n_envs} envs; leave at least one for --scenario")
    return [(cfg.scenario, left), *blocks]


def env_wrappers(hp: Hyperparams, cfg: TrainConfig) -> list[tuple[str, dict[str, Any]]]:
    """The file's ``env_wrapper`` list with ``cfg.base``/``cfg.base_preset`` applied to its ``ResidualWrapper``."""
    out = []
    for name, kwargs in hp.env_wrapper:
        if name.endswith("ResidualWrapper"):
            kwargs = dict(kwargs)
            if cfg.base is not None:
                kwargs["base"] = cfg.base
            if cfg.base_preset is not None:
                kwargs["base_params"] = cfg.base_preset
        out.append((name, kwargs))
    return out
