"""The name registry: the names :func:`make_policy` turns into policy objects, and what the evaluation records
about a policy (:func:`policy_config`). The only module that imports ``controllers`` and ``agents`` (lazily,
when a name is resolved).

Any object with SB3's ``predict(observation, state, episode_start, deterministic) -> (action, state)`` is a
policy (classical controllers, PPO models, residual agents).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..env import QuadAttitudeEnv
from ..serialization import jsonable

CONTROLLER_PRESETS = {
    "ppn_pi": ("PPNPICascade", "paper"),
    "ppn_pi_tuned": ("PPNPICascade", "tuned"),
    "ppn_pi_nominal": ("PPNPICascade", "nominal"),
    "ppn_pi_margins": ("PPNPICascade", "margins"),
    "pid": ("CascadePID", "tuned"),
    "pid_nominal": ("CascadePID", "nominal"),
    "pid_margins": ("CascadePID", "margins"),
}
"""Built-in controller names → (class in ``controllers``, ``from_env`` preset): the paper's PPN-PI, the robust
tuned gains (``tuned``, tuned under the simulation criterion of :mod:`controllers.tuning`), the gains tuned under
linear-margin constraints at zero error (``margins``) and the nominal-only tuned gains (``nominal``)."""
CONTROLLER_POLICIES = tuple(CONTROLLER_PRESETS)
"""Built-in names that build a classical controller from ``controllers``."""
LEARNED_POLICIES = ("ppo", "residual", "residual_pid", "ppo_dagger", "residual_dagger")
"""Built-in names that load a shipped agent."""
BUILTIN_POLICIES = CONTROLLER_POLICIES + LEARNED_POLICIES
"""Names :func:`make_policy` resolves: ``ppo`` (PPO from scratch), ``residual`` (a zero-initialized correction of
bounded authority on the tuned PPN-PI), ``residual_pid`` (the same on the tuned PID), ``ppo_dagger`` and
``residual_dagger`` (warm-started by imitating the PID; the latter a full-authority correction on the tuned PPN-PI)
load the shipped agents via ``agents.load_agent``."""


class ZeroPolicy:
    """Open-loop baseline: always commands zero torque (the ``zero`` policy). Shows what the disturbances alone
    do and calibrates the metrics."""

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        obs = np.asarray(observation)
        shape = (3,) if obs.ndim == 1 else (obs.shape[0], 3)
        return np.zeros(shape, dtype=np.float32), state

    def to_dict(self) -> dict[str, Any]:
        return {}


def _import_spec(spec: str, env: QuadAttitudeEnv) -> Any:
    import importlib

    module_name, _, attr = spec.partition(":")
    try:
        obj = getattr(importlib.import_module(module_name), attr)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"policy {spec!r}: cannot import {attr!r} from {module_name!r} ({exc})") from exc
    if hasattr(obj, "from_env"):
        return obj.from_env(env)
    if isinstance(obj, type):
        return obj()
    if callable(obj) and not hasattr(obj, "predict"):
        return obj(env)
    return obj


def _unknown(name: str) -> ValueError:
    import difflib

    valid = [*BUILTIN_POLICIES, "zero"]
    close = difflib.get_close_matches(name, valid, n=1)
    hint = f" Did you mean {close[0]!r}?" if close else ""
    return ValueError(
        f"unknown policy {name!r}.{hint} Built-in policies: classical {', '.join(CONTROLLER_POLICIES)}; learned "
        f"{', '.join(LEARNED_POLICIES)}; zero. Or a saved agent (run directory or .zip) or package.module:attr."
    )


def check_spec(name: str) -> None:
    """``ValueError`` listing every built-in name (with a did-you-mean) unless ``name`` is a built-in, an
    existing path or a ``package.module:attr`` spec. Cheap: imports nothing."""
    if name in BUILTIN_POLICIES or name == "zero" or os.path.exists(name):
        return
    if ":" in name and not name.startswith(("/", ".")):
        return
    raise _unknown(name)


def make_policy(name: str, env: QuadAttitudeEnv | None = None) -> Any:
    """Resolve a policy spec to a policy object.

    - ``ppn_pi``: :class:`controllers.PPNPICascade` with the paper's parameters (``from_env(env, "paper")``);
    - ``ppn_pi_tuned``: the PPN-PI cascade with the robust retuned gains (``from_env(env, "tuned")``, from
      ``controllers/tuned_gains.json``); ``ppn_pi_margins``, ``ppn_pi_nominal``: its margin-tuned and
      nominal-only gains (presets ``"margins"``, ``"nominal"``);
    - ``pid``: :class:`controllers.CascadePID` with its robust tuned gains (``from_env(env)``, preset
      ``"tuned"``); ``pid_margins``, ``pid_nominal``: its margin-tuned and nominal-only gains;
    - ``ppo``, ``residual``, ``residual_pid`` or a path to a saved agent (run directory or ``.zip``):
      ``agents.load_agent``;
    - ``zero``: :class:`ZeroPolicy` (open-loop baseline);
    - ``package.module:attr``: an importable policy — a class with ``from_env(env)``, a class built with no
      arguments, a factory called with the env, or a policy object.

    Imports happen here, lazily, so a missing piece raises a ``ValueError`` naming it instead of breaking
    the import of this module. Any other name raises a ``ValueError`` listing every built-in name.
    """
    env = env if env is not None else QuadAttitudeEnv("default")
    if name == "zero":
        return ZeroPolicy()
    is_path = os.path.exists(name)
    if ":" in name and not is_path and not name.startswith(("/", ".")):
        return _import_spec(name, env)
    if name in CONTROLLER_POLICIES:
        import controllers

        cls, preset = CONTROLLER_PRESETS[name]
        try:
            return getattr(controllers, cls).from_env(env, preset)
        except (FileNotFoundError, KeyError) as exc:
            raise ValueError(f"policy {name!r} is not available: {exc}") from exc
    check_spec(name)
    from agents import load_agent

    try:
        agent = load_agent(name)
    except (FileNotFoundError, KeyError) as exc:
        raise ValueError(f"policy {name!r}: no saved agent found ({exc})") from exc
    warn_airframe(agent, name, env)
    return agent


def trained_airframe(policy: Any) -> str:
    """The airframe a learned policy was trained on (its ``meta.json`` env keyword arguments; ``paper`` if none)."""
    meta = getattr(policy, "meta", None) or {}
    value = (meta.get("env_kwargs") or {}).get("airframe") if isinstance(meta, Mapping) else None
    if value is None:
        return "paper"
    from ..airframes import load_airframe

    try:
        return load_airframe(value).name
    except ValueError:
        return os.path.splitext(os.path.basename(str(value)))[0]


def warn_airframe(policy: Any, name: str, env: QuadAttitudeEnv) -> None:
    """Warn when a learned policy trained on one airframe is flown on another, naming both."""
    import warnings

    trained, flown = trained_airframe(policy), env.unwrapped.scenario.airframe
    if trained != flown:
        warnings.warn(f"policy {name!r} was trained on airframe {trained!r} and is flown on airframe {flown!r}",
                      UserWarning, stacklevel=3)  # fmt: skip


def margin_tools():
    """The margin instruments of the controllers layer, imported on first use: ``(controllers.linear,
    controllers.empirical_margins, controllers.margins)`` (python-control and scipy take ~1 s to import)."""
    from controllers import empirical_margins, linear, margins

    return linear, empirical_margins, margins


def ppn_pi_operating_point(policy: Any, scenario: Any, seeds) -> dict[str, Any] | None:
    """For a PPN-PI cascade (the policy itself, not a residual's base): its loops as they fly on ``scenario`` over
    ``seeds`` (:func:`controllers.margins.operating_point`: linear-regime fractions, describing-function gains and
    the margins at that operating point). ``None`` for any other policy."""
    from controllers import PPNPICascade
    from controllers.margins import operating_point

    return operating_point(policy, scenario, seeds) if isinstance(policy, PPNPICascade) else None


def pretrained_dir():
    """The folder of the shipped agents (``agents.PRETRAINED_DIR``)."""
    from agents import PRETRAINED_DIR

    return PRETRAINED_DIR


def available_policies(skipped: dict[str, str] | None = None) -> list[str]:
    """The built-in names that resolve on this install (learned agents only if their shipped models load).
    If ``skipped`` is a dict, the reason each other built-in is unavailable is stored in it."""
    out = []
    env = QuadAttitudeEnv("default", episode_seconds=0.1)
    for name in BUILTIN_POLICIES:
        if name in LEARNED_POLICIES and _agent_path(name) is None:  # skip the seconds-long SB3 import
            if skipped is not None:
                skipped[name] = "no shipped model in agents/pretrained/"
            continue
        try:
            make_policy(name, env)
        except Exception as exc:  # noqa: BLE001 - anything that fails to resolve is simply not available
            if skipped is not None:
                skipped[name] = f"{type(exc).__name__}: {exc}"
            continue
        out.append(name)
    return out


def policy_config(policy: Any, spec: Any = None) -> dict[str, Any]:
    """What to record about a policy: its class, spec (name or path) and ``to_dict()`` if it has one."""
    cfg: dict[str, Any] = {"class": f"{type(policy).__module__}.{type(policy).__qualname__}"}
    if isinstance(spec, str | os.PathLike):
        cfg["spec"] = os.fspath(spec)
    params = getattr(policy, "params", None)
    for fn in (getattr(policy, "to_dict", None), getattr(policy, "config", None), getattr(params, "to_dict", None)):
        if callable(fn):
            try:
                cfg["params"] = jsonable(fn())
                break
            except Exception:  # noqa: BLE001
                pass
    if "params" not in cfg and params is not None:
        cfg["params"] = jsonable(params)
    for attr in ("dt", "torque_scale", "units"):
        if hasattr(policy, attr) and not callable(getattr(policy, attr)):
            cfg[attr] = jsonable(getattr(policy, attr))
    for attr in ("path", "model_path", "agent_path"):
        value = getattr(policy, attr, None)
        if isinstance(value, str | os.PathLike):
            cfg["path"] = os.fspath(value)
    meta = getattr(policy, "meta", None)
    if isinstance(meta, Mapping) and meta:
        cfg["meta"] = jsonable(meta)
    base = getattr(policy, "base", None)
    if base is not None:
        cfg["base"] = policy_config(base)
        if hasattr(policy, "beta"):
            cfg["beta"] = jsonable(policy.beta)
    if "path" not in cfg and isinstance(spec, str | os.PathLike) and spec not in CONTROLLER_POLICIES:
        path = _agent_path(os.fspath(spec))
        if path is not None:
            cfg["path"] = path
            cfg["sha256"] = _sha256(path)
    return cfg


def _agent_path(spec: str) -> str | None:
    """The model file a saved-agent spec refers to (built-in names via ``agents.policy``), if it exists."""
    try:
        from agents import policy as agents_policy

        builtin = getattr(agents_policy, "BUILTIN", {})
        if spec in builtin:
            path = os.path.join(os.fspath(agents_policy.PRETRAINED_DIR), f"{builtin[spec]}.zip")
            return path if os.path.exists(path) else None
    except ImportError:
        pass
    if os.path.isdir(spec) and os.path.exists(os.path.join(spec, "model.zip")):
        return os.path.abspath(os.path.join(spec, "model.zip"))
    if os.path.isfile(spec):
        return os.path.abspath(spec)
    return None


def _sha256(path: str) -> str:
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()
