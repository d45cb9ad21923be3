"""The name registry: the names :func:`make_policy` turns into policy objects, and what the evaluation records
about a policy (:func:`policy_config`).

The built-in names are not written here: each belongs to a policy provider (:mod:`quad_attitude_env.providers`)
that a package registers through an entry point (``controllers``: the classical laws; ``agents``: the shipped
agents and saved runs). The evaluation imports neither package; it asks the providers.

Any object with SB3's ``predict(observation, state, episode_start, deterministic) -> (action, state)`` is a
policy (classical controllers, PPO models, residual agents).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..env import QuadAttitudeEnv
from ..providers import builtin_names, provider_of, providers
from ..serialization import jsonable

LISTS = {"BUILTIN_POLICIES": None, "CONTROLLER_POLICIES": "classical", "LEARNED_POLICIES": "learned"}
"""Module attributes computed from the providers on access: every built-in name, the classical ones (the laws of
``controllers``), the learned ones (the shipped agents of ``agents``)."""


def __getattr__(name: str):
    if name in LISTS:
        return builtin_names(LISTS[name])
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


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

    valid = [*builtin_names(), "zero"]
    close = difflib.get_close_matches(name, valid, n=1)
    hint = f" Did you mean {close[0]!r}?" if close else ""
    return ValueError(
        f"unknown policy {name!r}.{hint} Built-in policies: "
        + "; ".join(f"{p.kind} {', '.join(p.names())}" for p in providers())
        + "; zero. Or a saved agent (run directory or .zip) or package.module:attr."
    )


def check_spec(name: str) -> None:
    """``ValueError`` listing every built-in name (with a did-you-mean) unless ``name`` is a built-in, an
    existing path or a ``package.module:attr`` spec. Cheap: the providers list names without loading policies."""
    if name == "zero" or os.path.exists(name) or provider_of(name) is not None:
        return
    if ":" in name and not name.startswith(("/", ".")):
        return
    if os.sep in name or name.endswith(".zip"):  # meant as a path: say what is missing, not "unknown policy"
        raise ValueError(f"policy {name!r}: no such file or directory (a saved agent is a run directory or a .zip)")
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
    provider = provider_of(name)
    if provider is not None:
        policy = provider.make(name, env)
        warn_airframe(policy, name, env)
        return policy
    check_spec(name)
    for provider in providers():
        load = getattr(provider, "load", None)
        if callable(load):
            policy = load(name)
            if policy is not None:
                warn_airframe(policy, name, env)
                return policy
    raise ValueError(f"policy {name!r}: no provider loads saved agents (is the agents package installed?)")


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
    """Warn when a learned policy (one with a run's ``meta``) trained on one airframe is flown on another, naming
    both."""
    import warnings

    if getattr(policy, "meta", None) is None:
        return  # a classical law: its gains are the env's airframe's (from_env)

    trained, flown = trained_airframe(policy), env.unwrapped.scenario.airframe
    if trained != flown:
        warnings.warn(f"policy {name!r} was trained on airframe {trained!r} and is flown on airframe {flown!r}",
                      UserWarning, stacklevel=3)  # fmt: skip


def margin_tools():
    """The margin instruments, imported on first use: ``(quad_attitude_env.loops.linear,
    quad_attitude_env.loops.empirical, quad_attitude_env.loops.plant)`` (python-control and scipy take ~1 s to
    import)."""
    from ..loops import empirical, linear, plant

    return linear, empirical, plant


def operating_point(policy: Any, scenario: Any, seeds) -> dict[str, Any] | None:
    """A provider's analysis of ``policy``'s loops as they fly on ``scenario`` over ``seeds`` (the classical
    provider's: a PPN-PI cascade's linear-regime fractions, describing-function gains and the margins at that
    operating point, :func:`controllers.margins.operating_point`). ``None`` if no provider has one for it."""
    for provider in providers():
        fn = getattr(provider, "operating_point", None)
        found = fn(policy, scenario, seeds) if callable(fn) else None
        if found is not None:
            return found
    return None


ppn_pi_operating_point = operating_point
"""The old name of :func:`operating_point` (it now asks the providers, so it also serves a registered law's own)."""


def pretrained_dir():
    """The folder of the shipped agents (the learned provider's ``pretrained_dir``)."""
    for provider in providers():
        if getattr(provider, "pretrained_dir", None) is not None:
            return provider.pretrained_dir
    raise ValueError("no policy provider ships pretrained agents (is the agents package installed?)")


def available_policies(skipped: dict[str, str] | None = None) -> list[str]:
    """The built-in names that resolve on this install (learned agents only if their shipped models load).
    If ``skipped`` is a dict, the reason each other built-in is unavailable is stored in it."""
    out = []
    env = QuadAttitudeEnv("default", episode_seconds=0.1)
    for name in builtin_names():
        why = getattr(provider_of(name), "unavailable", lambda _: None)(name)  # cheap: no seconds-long SB3 import
        if why is not None:
            if skipped is not None:
                skipped[name] = why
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
    if "path" not in cfg and isinstance(spec, str | os.PathLike):
        path = _agent_path(os.fspath(spec))
        if path is not None:
            cfg["path"] = path
            cfg["sha256"] = _sha256(path)
    return cfg


def _agent_path(spec: str) -> str | None:
    """The model file a saved-agent spec refers to, if it exists: a built-in name's provider says which
    (``model_path``; a classical law has none), a path is itself or its run directory's ``model.zip``."""
    provider = provider_of(spec)
    if provider is not None:
        fn = getattr(provider, "model_path", None)
        return fn(spec) if callable(fn) else None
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
