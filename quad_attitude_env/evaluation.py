"""Evaluate policies on identical seeds: one rollout loop for every policy, per-episode metrics, results.

Any object with SB3's ``predict(observation, state, episode_start, deterministic) -> (action, state)`` is a
policy (classical controllers, PPO models, residual agents). Episode ``k`` of every policy is reset with the same
seed, so it sees the same reference, initial state, plant draw, disturbance and sensor noise (all drawn at reset,
independent of the actions); the reset ``info["fingerprint"]`` hashes those inputs and is kept per episode so
this can be checked.

>>> from quad_attitude_env.evaluation import evaluate
>>> results = evaluate({"pid": "pid", "ppn_pi": "ppn_pi"}, scenario="seed", seeds=range(5))  # doctest: +SKIP
>>> results.column("rmse_roll_deg", policy="pid")  # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import os
import time as _time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import metrics as M
from .dynamics import euler_rates_to_body_rates
from .env import QuadAttitudeEnv
from .task import OBS_SLICES

BUILTIN_POLICIES = ("ppn_pi", "ppn_pi_tuned", "pid", "ppo", "residual", "residual_pid")
"""Names :func:`make_policy` resolves (``ppo``, ``residual`` — on the tuned PPN-PI — and ``residual_pid`` — on the
tuned PID — load the shipped agents via ``agents.load_agent``)."""
LEARNED_POLICIES = ("ppo", "residual", "residual_pid")

EPISODE_COLUMNS = (
    "policy",
    "episode",
    "seed",
    "fingerprint",
    "rmse_roll_deg",
    "rmse_pitch_deg",
    "rmse_yaw_deg",
    "maxerr_roll_deg",
    "maxerr_pitch_deg",
    "maxerr_yaw_deg",
    "settling_time_s",
    "settled",
    "effort",
    "energy",
    "envelope_violation_angle",
    "envelope_violation_rate",
    "rate_reference",
    "return",
    "terminated",
    "steps",
)
"""Columns of ``episodes.csv`` in order (wall time is not among them: it would break byte-identical reruns)."""

METRIC_COLUMNS = (
    "rmse_roll_deg",
    "rmse_pitch_deg",
    "rmse_yaw_deg",
    "maxerr_roll_deg",
    "maxerr_pitch_deg",
    "maxerr_yaw_deg",
    "settling_time_s",
    "effort",
    "energy",
    "envelope_violation_angle",
    "envelope_violation_rate",
    "return",
    "terminated",
)
"""Numeric per-episode metrics that the summary aggregates."""

COLUMN_DOCS: dict[str, str] = {
    "policy": "policy name",
    "episode": "episode index k (0-based); episode k of every policy uses the same reset seed",
    "seed": "reset seed of the episode (seed offset + k)",
    "fingerprint": "hash of the episode's exogenous inputs (reference, initial state, plant, disturbance, noise)",
    "rmse_roll_deg": "RMS of the true roll error φ_d − φ over the episode [deg]",
    "rmse_pitch_deg": "RMS of the true pitch error θ_d − θ [deg]",
    "rmse_yaw_deg": "RMS of the true (wrapped) yaw error ψ_d − ψ [deg]",
    "maxerr_roll_deg": "maximum absolute roll error [deg] (the paper's 'MAE')",
    "maxerr_pitch_deg": "maximum absolute pitch error [deg]",
    "maxerr_yaw_deg": "maximum absolute yaw error [deg]",
    "settling_time_s": "earliest time after which all three angle errors stay inside the settling band (default "
    "ρ∞ = 0.03 rad = 1.72°; settling_band_rad in summary.json) to the end of the episode, for at least the last "
    "1 s [s]; the episode length if never settled (see 'settled')",
    "settled": "1 if the errors settled as above, else 0 (settling_time_s is then censored at the episode length)",
    "effort": "RMS over the episode of the commanded torque norm ‖τ_cmd‖ [N·m] (the paper's norm is unspecified)",
    "energy": "∫‖τ_cmd‖² dt over the episode [N²·m²·s]",
    "envelope_violation_angle": "fraction of steps with any |z1_j| ≥ ρ1(t) (ρ0 = 0.1 rad, ρ∞ = 0.03 rad, l = 1)",
    "envelope_violation_rate": "fraction of steps with any |α1_j − ω_j| ≥ ρ2(t) "
    "(ρ0 = 1 rad/s, ρ∞ = 0.03 rad/s, l = 4); α1 is the policy's own desired rate when it exposes one, "
    "else the reference body rate (see rate_reference)",
    "rate_reference": "'alpha1' (the policy's desired rates) or 'reference' "
    "(reference Euler rates mapped to body rates)",
    "return": "sum of the env's rewards over the episode",
    "terminated": "1 if the episode ended by a crash (tilt beyond the limit or non-finite state), else 0",
    "steps": "number of control steps taken",
}


# ---- trajectories ----------------------------------------------------------------------------------------
@dataclass
class Trajectory:
    """Per-step record of one episode. Row ``k`` of each array is the true state after step ``k + 1``
    (``time[k] = (k + 1)·dt``), except ``action`` and ``desired_rates`` which were computed from the
    observation at ``k·dt`` and held over the step."""

    policy: str
    episode: int
    seed: int
    fingerprint: str
    dt: float
    horizon: float
    """Full episode length [s] (the time limit), used to censor settling times."""
    time: np.ndarray
    """(T,) [s]."""
    euler: np.ndarray
    """(T, 3) true (φ, θ, ψ) [rad]."""
    reference: np.ndarray
    """(T, 3) reference angles [rad]."""
    reference_rates: np.ndarray
    """(T, 3) reference Euler-angle rates [rad/s]."""
    angle_error: np.ndarray
    """(T, 3) wrapped reference − true angles [rad]."""
    rates: np.ndarray
    """(T, 3) true body rates (p, q, r) [rad/s]."""
    torque: np.ndarray
    """(T, 3) torque produced by the rotors [N·m]."""
    torque_cmd: np.ndarray
    """(T, 3) commanded torque = clipped action · torque_scale [N·m]."""
    action: np.ndarray
    """(T, 3) normalized action returned by the policy (before the env's clipping)."""
    rotor_rpm: np.ndarray
    """(T, 4) rotor speeds [rpm]."""
    disturbance: np.ndarray
    """(T, 3) disturbance torque [N·m]."""
    reward: np.ndarray
    """(T,) reward of each step."""
    desired_rates: np.ndarray | None = None
    """(T, 3) the policy's desired body rates α1 [rad/s] at the start of each step, when it exposes them."""
    torque_scale: np.ndarray | None = None
    """(3,) torque per unit action [N·m] (the saturation limit of the commands)."""
    terminated: bool = False
    truncated: bool = False
    termination: str = ""
    wall_time_s: float = 0.0

    @property
    def reference_body_rates(self) -> np.ndarray:
        """(T, 3) reference Euler rates mapped to body rates at the true attitude [rad/s]."""
        return euler_rates_to_body_rates(self.euler, self.reference_rates)

    def rate_error(self) -> tuple[np.ndarray, np.ndarray, str]:
        """``(time, α1 − ω, which)``: body-rate tracking error [rad/s] against the policy's desired rates
        (``which = "alpha1"``) or, if it exposes none, against the reference body rates (``"reference"``).

        α1 computed at step k (time k·dt) is compared with the true rates at the same time, i.e. the state
        after step k − 1, so the first sample is at time dt."""
        if self.desired_rates is not None and len(self.time) > 1:
            return self.time[:-1], self.desired_rates[1:] - self.rates[:-1], "alpha1"
        if self.desired_rates is not None:
            return self.time[:0], self.rates[:0], "alpha1"
        return self.time, self.reference_body_rates - self.rates, "reference"


def episode_metrics(traj: Trajectory, settling_band: float = M.SETTLING_BAND) -> dict[str, Any]:
    """One ``episodes.csv`` row (without wall time) for a trajectory; see :data:`COLUMN_DOCS`."""
    rmse = M.rmse_deg(traj.angle_error)
    maxerr = M.max_abs_deg(traj.angle_error)
    t_s, settled = M.settling_time(traj.angle_error, traj.time, band=settling_band, horizon=traj.horizon)
    rate_t, rate_err, which = traj.rate_error()
    row: dict[str, Any] = {
        "policy": traj.policy,
        "episode": traj.episode,
        "seed": traj.seed,
        "fingerprint": traj.fingerprint,
    }
    for j, axis in enumerate(M.AXES):
        row[f"rmse_{axis}_deg"] = float(rmse[j])
    for j, axis in enumerate(M.AXES):
        row[f"maxerr_{axis}_deg"] = float(maxerr[j])
    row.update(
        settling_time_s=t_s,
        settled=int(settled),
        effort=M.control_effort(traj.torque_cmd, traj.dt),
        energy=M.control_energy(traj.torque_cmd, traj.dt),
        envelope_violation_angle=M.envelope_violation(traj.angle_error, traj.time, M.ANGLE_ENVELOPE),
        envelope_violation_rate=M.envelope_violation(rate_err, rate_t, M.RATE_ENVELOPE),
        rate_reference=which,
        steps=len(traj.time),
    )
    row["return"] = float(np.sum(traj.reward))
    row["terminated"] = int(traj.terminated)
    return row


# ---- policies ---------------------------------------------------------------------------------------------
def desired_rates(policy: Any, observation: np.ndarray, state: Any) -> np.ndarray | None:
    """The desired body rates α1 [rad/s] (3,) a cascade policy computed in the ``predict`` call that took
    ``observation`` (1, obs_dim) and returned ``state``; None if the policy does not expose them.

    Looked up, in order:

    1. ``policy.desired_rates(observation, state)`` → (1, 3) or (3,);
    2. PPN-PI style: ``policy.normalized_errors(state) -> (Υ1, Υ2)`` with ``policy.params.rho2_0/rho2_inf/l2``:
       α1 = Υ2·ρ2(t) + ω_measured, since the controller defines Υ2 = (α1 − ω_measured)/ρ2(t) with t the
       observation's time (exact up to rounding);
    3. a residual policy with a ``base`` controller (and the base's ``state``): the base's α1;
    4. a ``desired_rates`` entry of a dict ``state``.
    """
    value = None
    obs = np.atleast_2d(np.asarray(observation, dtype=float))
    fn = getattr(policy, "desired_rates", None)
    if callable(fn):
        value = fn(obs, state)
    elif callable(getattr(policy, "normalized_errors", None)) and hasattr(getattr(policy, "params", None), "rho2_0"):
        p = policy.params
        _, y2 = policy.normalized_errors(state)
        t = obs[:, OBS_SLICES["time"]]
        r0, rinf, decay = (np.asarray(v, dtype=float) for v in (p.rho2_0, p.rho2_inf, p.l2))
        value = np.asarray(y2, dtype=float) * ((r0 - rinf) * np.exp(-decay * t) + rinf) + obs[:, OBS_SLICES["rates"]]
    elif getattr(policy, "base", None) is not None:  # residual policies: the base cascade's α1 (state = base's)
        return desired_rates(policy.base, obs, state)
    elif isinstance(state, Mapping):
        value = state.get("desired_rates")
    if value is None:
        return None
    arr = np.asarray(value, dtype=float)
    return arr.reshape(-1, 3)[0] if arr.size >= 3 else None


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


def make_policy(name: str, env: QuadAttitudeEnv | None = None) -> Any:
    """Resolve a policy spec to a policy object.

    - ``ppn_pi``: :class:`controllers.PPNPICascade` with the paper's parameters (``from_env(env, "paper")``);
    - ``ppn_pi_tuned``: the PPN-PI cascade with the retuned gains (``from_env(env, "tuned")``, from
      ``controllers/tuned_gains.json``);
    - ``pid``: :class:`controllers.CascadePID` with its tuned gains (``from_env(env)``);
    - ``ppo``, ``residual``, ``residual_pid`` or a path to a saved agent (run directory or ``.zip``):
      ``agents.load_agent``;
    - ``zero``: :class:`ZeroPolicy` (open-loop baseline);
    - ``package.module:attr``: an importable policy — a class with ``from_env(env)``, a class built with no
      arguments, a factory called with the env, or a policy object.

    Imports happen here, lazily, so a missing piece raises a ``ValueError`` naming it instead of breaking
    the import of this module.
    """
    env = env if env is not None else QuadAttitudeEnv("default")
    if name == "zero":
        return ZeroPolicy()
    if ":" in name and not os.path.exists(name) and not name.startswith(("/", ".")):
        return _import_spec(name, env)
    if name in ("ppn_pi", "ppn_pi_tuned", "pid"):
        try:
            import controllers
        except ImportError as exc:  # pragma: no cover - depends on the installed tree
            raise ValueError(f"policy {name!r} needs the controllers package: {exc}") from exc
        cls_name = "CascadePID" if name == "pid" else "PPNPICascade"
        cls = getattr(controllers, cls_name, None)
        if cls is None:
            raise ValueError(f"policy {name!r} needs controllers.{cls_name}, which is not available")
        try:
            if name == "pid":
                return cls.from_env(env)
            return cls.from_env(env, "paper" if name == "ppn_pi" else "tuned")
        except (FileNotFoundError, KeyError) as exc:
            raise ValueError(f"policy {name!r} is not available: {exc}") from exc
    try:
        import agents
    except ImportError as exc:  # pragma: no cover
        raise ValueError(f"policy {name!r} needs the agents package: {exc}") from exc
    load = getattr(agents, "load_agent", None)
    if load is None:
        raise ValueError(
            f"policy {name!r} is not a built-in controller ({', '.join(BUILTIN_POLICIES[:3])}) and "
            "agents.load_agent is not available to load it"
        )
    import inspect

    try:
        kwargs = {"env": env} if "env" in inspect.signature(load).parameters else {}
    except (TypeError, ValueError):  # pragma: no cover
        kwargs = {}
    try:
        return load(name, **kwargs)
    except (FileNotFoundError, KeyError) as exc:
        raise ValueError(f"policy {name!r}: no saved agent found ({exc})") from exc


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
                cfg["params"] = _jsonable(fn())
                break
            except Exception:  # noqa: BLE001
                pass
    if "params" not in cfg and params is not None:
        cfg["params"] = _jsonable(params)
    for attr in ("dt", "torque_scale", "units"):
        if hasattr(policy, attr) and not callable(getattr(policy, attr)):
            cfg[attr] = _jsonable(getattr(policy, attr))
    for attr in ("path", "model_path", "agent_path"):
        value = getattr(policy, attr, None)
        if isinstance(value, str | os.PathLike):
            cfg["path"] = os.fspath(value)
    meta = getattr(policy, "meta", None)
    if isinstance(meta, Mapping) and meta:
        cfg["meta"] = _jsonable(meta)
    base = getattr(policy, "base", None)
    if base is not None:
        cfg["base"] = policy_config(base)
        if hasattr(policy, "beta"):
            cfg["beta"] = _jsonable(policy.beta)
    if "path" not in cfg and isinstance(spec, str | os.PathLike) and spec not in ("ppn_pi", "ppn_pi_tuned", "pid"):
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


def _jsonable(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        value = dataclasses.asdict(value)
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, str | int | float | bool) or value is None:
        return value
    return repr(value)


# ---- the rollout ------------------------------------------------------------------------------------------
def rollout(
    policy: Any,
    env: QuadAttitudeEnv,
    seed: int,
    *,
    name: str = "",
    episode: int = 0,
    deterministic: bool = True,
    reset_options: dict | None = None,
) -> Trajectory:
    """Run one episode of ``policy`` on ``env`` reset with ``seed``; return its :class:`Trajectory`.

    The policy sees the SB3 vec-env convention: a batch of one observation ``(1, obs_dim)`` and
    ``episode_start = [True]`` on the first call, ``[False]`` after; its ``state`` is carried between calls.
    """
    start = _time.perf_counter()
    obs, info = env.reset(seed=seed, options=reset_options)
    fp = str(info.get("fingerprint", ""))
    base = env.unwrapped
    keys = ("euler", "reference", "reference_rates", "angle_error", "rates", "torque", "torque_cmd", "rotor_rpm")
    rec: dict[str, list] = {k: [] for k in (*keys, "disturbance_torque", "time", "reward", "action")}
    alphas: list[np.ndarray | None] = []
    state = None
    first = True
    terminated = truncated = False
    termination = ""
    while True:
        obs_b = np.asarray(obs)[None, :]
        action, state = policy.predict(obs_b, state=state, episode_start=np.array([first]), deterministic=deterministic)
        first = False
        action = np.asarray(action, dtype=np.float64).reshape(-1, 3)[0]
        alphas.append(desired_rates(policy, obs_b, state))
        obs, reward, terminated, truncated, info = env.step(action)
        for k in keys:
            rec[k].append(np.asarray(info[k], dtype=float))
        rec["disturbance_torque"].append(np.asarray(info["disturbance_torque"], dtype=float))
        rec["time"].append(float(info["time"]))
        rec["reward"].append(float(reward))
        rec["action"].append(action)
        if terminated or truncated:
            termination = str(info.get("termination", "time_limit" if truncated else ""))
            break
    have_alpha = all(a is not None for a in alphas)
    arr = {k: np.asarray(v, dtype=float) for k, v in rec.items()}
    return Trajectory(
        policy=name,
        episode=episode,
        seed=int(seed),
        fingerprint=fp,
        dt=float(base.dt),
        horizon=float(base.scenario.episode_seconds),
        time=arr["time"],
        euler=arr["euler"],
        reference=arr["reference"],
        reference_rates=arr["reference_rates"],
        angle_error=arr["angle_error"],
        rates=arr["rates"],
        torque=arr["torque"],
        torque_cmd=arr["torque_cmd"],
        action=arr["action"],
        rotor_rpm=arr["rotor_rpm"],
        disturbance=arr["disturbance_torque"],
        reward=arr["reward"],
        desired_rates=np.asarray(alphas, dtype=float) if have_alpha else None,
        torque_scale=np.asarray(base.torque_scale, dtype=float).copy(),
        terminated=bool(terminated),
        truncated=bool(truncated),
        termination=termination,
        wall_time_s=_time.perf_counter() - start,
    )


# ---- results ----------------------------------------------------------------------------------------------
@dataclass
class Results:
    """Output of :func:`evaluate`.

    ``rows`` holds one dict per (policy, episode), policy-major in the order the policies were given, with the
    :data:`EPISODE_COLUMNS`; ``wall_times[policy]`` the seconds per episode; ``trajectories[policy]`` the
    :class:`Trajectory` of each episode (if kept); ``config`` what ran (scenario, overrides, seeds, policies).
    """

    scenario: str
    seeds: list[int]
    policies: list[str]
    rows: list[dict[str, Any]]
    wall_times: dict[str, list[float]]
    trajectories: dict[str, list[Trajectory]] = field(default_factory=dict)
    config: dict[str, Any] = field(default_factory=dict)

    def column(self, name: str, policy: str | None = None) -> np.ndarray:
        """Values of column ``name`` in episode order, for one policy (or all rows)."""
        rows = self.rows if policy is None else [r for r in self.rows if r["policy"] == policy]
        values = [r[name] for r in rows]
        if name in ("policy", "fingerprint", "rate_reference"):
            return np.asarray(values, dtype=object)
        return np.asarray(values, dtype=float)

    def episodes(self, policy: str) -> list[dict[str, Any]]:
        return [r for r in self.rows if r["policy"] == policy]


def _worker_init() -> None:
    import sys

    torch = sys.modules.get("torch")  # only if a policy already needed it; importing torch costs seconds
    if torch is not None:
        torch.set_num_threads(1)


class PolicyError(RuntimeError):
    """A policy failed during an episode; the message names the policy and the seed."""


_POLICY_CACHE: dict[tuple[str, str, str], Any] = {}


def _run_task(task: tuple) -> tuple[int, Trajectory]:
    index, name, policy, scenario, overrides, seed, episode, deterministic = task
    env = QuadAttitudeEnv(scenario, **overrides)
    if isinstance(policy, str | os.PathLike):
        key = (name, os.fspath(policy), repr(sorted(overrides.items())) + str(scenario))
        if key not in _POLICY_CACHE:
            _POLICY_CACHE[key] = make_policy(os.fspath(policy), env)
        policy = _POLICY_CACHE[key]
    try:
        traj = rollout(policy, env, seed, name=name, episode=episode, deterministic=deterministic)
    except Exception as exc:
        raise PolicyError(
            f"policy {name!r} failed in episode {episode} (seed {seed}): {type(exc).__name__}: {exc}"
        ) from exc
    finally:
        env.close()
    return index, traj


def evaluate(
    policies: Mapping[str, Any] | Sequence[str],
    scenario: str = "default",
    seeds: Iterable[int] = range(20),
    *,
    deterministic: bool = True,
    jobs: int = 1,
    progress: bool = False,
    keep_trajectories: bool = True,
    settling_band: float = M.SETTLING_BAND,
    **env_overrides: Any,
) -> Results:
    """Evaluate every policy on the same seeds.

    ``policies`` maps names to policy objects or specs for :func:`make_policy` (a list of specs uses the specs as
    names). One episode per (policy, seed) on ``QuadAttitudeEnv(scenario, **env_overrides)`` reset with the seed.
    ``jobs > 1`` runs episodes in that many worker processes (policies are built or pickled per worker); the
    results do not depend on ``jobs``. ``progress`` shows a tqdm bar over episodes. ``settling_band`` [rad] is the
    band of the settling time (default ρ∞ = 0.03 rad).
    """
    if not isinstance(policies, Mapping):
        policies = {os.fspath(p) if not isinstance(p, str) else p: p for p in policies}
    names = list(policies)
    if not names:
        raise ValueError("no policies to evaluate")
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("no seeds to evaluate")
    scenario_name = scenario if isinstance(scenario, str) else getattr(scenario, "name", str(scenario))
    probe = QuadAttitudeEnv(scenario, **env_overrides)
    # resolve names once in this process: fails early with a clear error and records the configuration
    resolved = {
        n: (make_policy(os.fspath(p), probe) if isinstance(p, str | os.PathLike) else p) for n, p in policies.items()
    }
    config = {
        "scenario": scenario_name,
        "scenario_config": _jsonable(probe.scenario.to_dict()),
        "env_overrides": _jsonable(dict(env_overrides)),
        "seeds": seeds,
        "deterministic": deterministic,
        "settling_band_rad": settling_band,
        "policies": {n: policy_config(resolved[n], policies[n]) for n in names},
    }
    tasks = []
    for name in names:
        spec = policies[name] if (jobs > 1 and isinstance(policies[name], str | os.PathLike)) else resolved[name]
        for k, seed in enumerate(seeds):
            tasks.append((len(tasks), name, spec, scenario, dict(env_overrides), seed, k, deterministic))
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(tasks), desc=f"evaluate {scenario_name}", unit="ep")
    out: list[Trajectory | None] = [None] * len(tasks)
    if jobs > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else None
        with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_worker_init) as pool:
            for index, traj in pool.map(_run_task, tasks, chunksize=max(1, len(tasks) // (4 * jobs))):
                out[index] = traj
                if bar is not None:
                    bar.update(1)
    else:
        for task in tasks:
            index, traj = _run_task(task)
            out[index] = traj
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    rows, wall, trajs = [], {n: [] for n in names}, {n: [] for n in names}
    for traj in out:
        assert traj is not None
        rows.append(episode_metrics(traj, settling_band))
        wall[traj.policy].append(traj.wall_time_s)
        if keep_trajectories:
            trajs[traj.policy].append(traj)
    return Results(
        scenario=scenario_name,
        seeds=seeds,
        policies=names,
        rows=rows,
        wall_times=wall,
        trajectories=trajs if keep_trajectories else {},
        config=config,
    )


# ---- summaries ----------------------------------------------------------------------------------------------
PAPER_TABLE2: tuple[tuple[str, str, str, str], ...] = (
    ("RMSE for φ (deg)", "rmse_roll_deg", "0.85", "0.12"),
    ("MAE for φ (deg)", "maxerr_roll_deg", "2.10", "0.30"),
    ("RMSE for θ (deg)", "rmse_pitch_deg", "0.78", "0.10"),
    ("MAE for θ (deg)", "maxerr_pitch_deg", "1.95", "0.28"),
    ("RMSE for ψ (deg)", "rmse_yaw_deg", "1.20", "0.15"),
    ("MAE for ψ (deg)", "maxerr_yaw_deg", "3.00", "0.35"),
    ("Settling time (s)", "settling_time_s", "3.5", "1.2"),
    ("Control effort (N·m, ours: RMS ‖τ_cmd‖)", "effort", "12.5", "8.7"),
)
"""The paper's Table 2: (row label, our column, Traditional PID, Proposed PPN-PI). "MAE" is the maximum absolute
error; the paper's effort "norm" has no stated definition or unit (ours: RMS ‖τ_cmd‖ [N·m])."""


def _git_commit() -> dict[str, Any]:
    import subprocess

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    try:
        head = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10, check=True
        ).stdout.strip()
        cmd = ["git", "status", "--porcelain", "--untracked-files=no"]
        dirty = subprocess.run(cmd, cwd=root, capture_output=True, text=True, timeout=10).stdout.strip()
        return {"commit": head, "dirty": bool(dirty)}
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}


def summarize(results: Results, n_boot: int = 2000, seed: int = 0) -> dict[str, Any]:
    """Per-policy mean and IQM with 95 % percentile-bootstrap intervals for every metric, and paired
    differences ``A − B`` between every two policies (per-episode differences on identical seeds, bootstrap
    interval of their mean; ``p_a_less`` is the fraction of episodes with A < B). The bootstrap generator is
    seeded with ``seed``, so the summary is deterministic."""
    per_policy: dict[str, Any] = {}
    for name in results.policies:
        stats = {}
        for col in METRIC_COLUMNS:
            x = results.column(col, name)
            m, mlo, mhi = M.bootstrap_ci(x, M.mean, n_boot=n_boot, seed=seed)
            q, qlo, qhi = M.bootstrap_ci(x, M.iqm, n_boot=n_boot, seed=seed)
            stats[col] = {
                "mean": m,
                "mean_ci": [mlo, mhi],
                "iqm": q,
                "iqm_ci": [qlo, qhi],
                "median": float(np.nanmedian(x)) if np.isfinite(x).any() else float("nan"),
                "n": int(np.isfinite(x).sum()),
            }
        stats["settled_fraction"] = float(np.mean(results.column("settled", name)))
        stats["termination_rate"] = float(np.mean(results.column("terminated", name)))
        per_policy[name] = stats
    paired: dict[str, Any] = {}
    for i, a in enumerate(results.policies):
        for b in results.policies[i + 1 :]:
            same = list(results.column("fingerprint", a)) == list(results.column("fingerprint", b))
            entry: dict[str, Any] = {"a": a, "b": b, "identical_inputs": same, "metrics": {}}
            for col in METRIC_COLUMNS:
                d = results.column(col, a) - results.column(col, b)
                m, lo, hi = M.bootstrap_ci(d, M.mean, n_boot=n_boot, seed=seed)
                finite = d[np.isfinite(d)]
                entry["metrics"][col] = {
                    "mean_diff": m,
                    "ci": [lo, hi],
                    "p_a_less": float(np.mean(finite < 0)) if finite.size else float("nan"),
                    "n": int(finite.size),
                }
            paired[f"{a} - {b}"] = entry
    return {"per_policy": per_policy, "paired": paired, "bootstrap": {"n_boot": n_boot, "seed": seed, "level": 0.95}}


def run_configuration(results: Results, argv: Sequence[str] | None = None, jobs: int = 1) -> dict[str, Any]:
    """What ran: package version, git commit, Python/NumPy versions, command line, scenario, policies."""
    import platform

    from . import __version__

    wall = {
        n: {"mean_s": float(np.mean(v)), "total_s": float(np.sum(v)), "per_episode_s": [round(x, 4) for x in v]}
        for n, v in results.wall_times.items()
    }
    return {
        "package": "quad-attitude",
        "version": __version__,
        "git": _git_commit(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "argv": list(argv) if argv is not None else None,
        "jobs": jobs,
        **results.config,
        "wall_time": wall,
        "columns": COLUMN_DOCS,
    }


def _fmt(x: float, digits: int = 3) -> str:
    if x is None or not np.isfinite(x):
        return "—"
    ax = abs(x)
    if ax != 0 and (ax >= 1e4 or ax < 1e-3):
        return f"{x:.2e}"
    return f"{x:.{digits}g}" if ax >= 1 else f"{x:.{digits}f}".rstrip("0").rstrip(".") if ax else "0"


def _ci(stat: dict, key: str) -> str:
    lo, hi = stat[f"{key}_ci"] if f"{key}_ci" in stat else stat["ci"]
    point = stat[key] if key in stat else stat["mean_diff"]
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return _fmt(point)
    return f"{_fmt(point)} [{_fmt(lo)}, {_fmt(hi)}]"


def summary_markdown(results: Results, summary: dict[str, Any], config: dict[str, Any]) -> str:
    """The human-readable summary: per-policy mean and IQM (95 % CIs), paired differences, configuration."""
    pols = results.policies
    lines = [
        f"# Evaluation on `{results.scenario}`: {len(results.seeds)} episodes per policy",
        "",
        f"Seeds {results.seeds[0]}…{results.seeds[-1]} (episode k of every policy uses seed {results.seeds[0]} + k; "
        "identical exogenous inputs, see the `fingerprint` column of episodes.csv). Intervals: 95 % percentile "
        f"bootstrap ({summary['bootstrap']['n_boot']} resamples, seed {summary['bootstrap']['seed']}).",
        "",
        "## Mean [95 % CI]",
        "",
        "| metric | " + " | ".join(pols) + " |",
        "|---|" + "---|" * len(pols),
    ]
    pp = summary["per_policy"]
    for col in METRIC_COLUMNS:
        lines.append(f"| {col} | " + " | ".join(_ci(pp[p][col], "mean") for p in pols) + " |")
    lines.append("| settled fraction | " + " | ".join(_fmt(pp[p]["settled_fraction"]) for p in pols) + " |")
    lines += ["", "## IQM [95 % CI]", "", "| metric | " + " | ".join(pols) + " |", "|---|" + "---|" * len(pols)]
    for col in METRIC_COLUMNS:
        lines.append(f"| {col} | " + " | ".join(_ci(pp[p][col], "iqm") for p in pols) + " |")
    if summary["paired"]:
        pairs = list(summary["paired"])
        lines += [
            "",
            "## Paired differences A − B, mean over episodes [95 % CI] (negative = A lower)",
            "",
            "| metric | " + " | ".join(pairs) + " |",
            "|---|" + "---|" * len(pairs),
        ]
        for col in METRIC_COLUMNS:
            cells = [_ci(summary["paired"][k]["metrics"][col], "mean_diff") for k in pairs]
            lines.append(f"| {col} | " + " | ".join(cells) + " |")
        same = all(v["identical_inputs"] for v in summary["paired"].values())
        lines += ["", f"Identical exogenous inputs across policies (fingerprints): {'yes' if same else 'NO'}."]
    wall = config.get("wall_time", {})
    lines += [
        "",
        "## Configuration",
        "",
        f"- package {config.get('package')} {config.get('version')}, git {config.get('git', {}).get('commit')}"
        f"{' (dirty tree)' if config.get('git', {}).get('dirty') else ''}, Python {config.get('python')}, "
        f"NumPy {config.get('numpy')}",
        f"- command: `{' '.join(config['argv'])}`" if config.get("argv") else "- command: (from Python)",
        f"- scenario `{results.scenario}`, overrides {json_dumps(config.get('env_overrides', {}))}; full scenario in "
        "summary.json",
    ]
    for name in pols:
        pc = config.get("policies", {}).get(name, {})
        w = wall.get(name, {})
        lines.append(
            f"- `{name}`: {pc.get('class')}"
            + (f", path {pc['path']}" if "path" in pc else "")
            + (f", params {json_dumps(pc['params'])}" if "params" in pc else "")
            + (f"; wall time {w['mean_s']:.3f} s/episode" if w else "")
        )
    lines += ["", "## Columns", ""]
    lines += [f"- `{k}`: {v}" for k, v in COLUMN_DOCS.items()]
    return "\n".join(lines) + "\n"


def paper_table(results: Results, summary: dict[str, Any] | None = None) -> str:
    """The paper's Table 2 beside our measured means (and 95 % CIs) per policy, as Markdown."""
    summary = summary if summary is not None else summarize(results)
    pp = summary["per_policy"]
    pols = results.policies
    band = float(results.config.get("settling_band_rad", M.SETTLING_BAND))
    head = ["metric", "paper: Traditional PID", "paper: Proposed PPN-PI", *[f"ours: {p}" for p in pols]]
    lines = [
        f"Table 2 of the paper vs. our measurement on `{results.scenario}` "
        f"(mean [95 % CI] over {len(results.seeds)} episodes)",
        "",
        "| " + " | ".join(head) + " |",
        "|---|" + "---|" * (len(head) - 1),
    ]
    for label, col, pid, ppn in PAPER_TABLE2:
        lines.append(f"| {label} | {pid} | {ppn} | " + " | ".join(_ci(pp[p][col], "mean") for p in pols) + " |")
    lines.append(
        "| Crashed episodes | — | — | "
        + " | ".join(f"{int(round(pp[p]['termination_rate'] * len(results.seeds)))}/{len(results.seeds)}" for p in pols)
        + " |"
    )
    lines.append(
        "| Settled episodes | — | — | "
        + " | ".join(f"{int(round(pp[p]['settled_fraction'] * len(results.seeds)))}/{len(results.seeds)}" for p in pols)
        + " |"
    )
    lines += [
        "",
        "MAE = maximum absolute error. Settling time: earliest time after which all three angle errors stay below "
        f"{band:.4g} rad ({np.rad2deg(band):.3g}°) to the end, for at least 1 s; episodes that never settle count "
        "as the episode length. "
        "Control effort: RMS of the commanded torque norm [N·m] (the paper's 'norm' is unspecified, so its "
        "values are not comparable in scale). Crashed episodes' metrics cover the time until the crash.",
    ]
    return "\n".join(lines) + "\n"


def short_summary(results: Results, summary: dict[str, Any]) -> str:
    """A compact plain-text table of the headline means for the terminal."""
    cols = ("rmse_roll_deg", "rmse_pitch_deg", "rmse_yaw_deg", "settling_time_s", "effort", "return")
    heads = ("RMSE φ°", "RMSE θ°", "RMSE ψ°", "settle s", "effort N·m", "return", "crashed")
    width = max(12, *(len(p) for p in results.policies))
    lines = [f"{'policy':<{width}} " + " ".join(f"{h:>10}" for h in heads)]
    for p in results.policies:
        st = summary["per_policy"][p]
        cells = [f"{_fmt(st[c]['mean']):>10}" for c in cols] + [f"{st['termination_rate']:>10.0%}"]
        lines.append(f"{p:<{width}} " + " ".join(cells))
    return "\n".join(lines)


def json_dumps(value: Any, **kwargs: Any) -> str:
    """JSON with NaN/inf written as null (strict JSON)."""
    import json

    def clean(v: Any) -> Any:
        if isinstance(v, float):
            return v if np.isfinite(v) else None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [clean(x) for x in v]
        return v

    return json.dumps(clean(_jsonable(value)), **kwargs)


# ---- files (atomic) -----------------------------------------------------------------------------------------
def atomic_write(path: str | os.PathLike, data: str | bytes) -> None:
    """Write ``data`` to a temporary file in the target directory, flush and fsync it, then ``os.replace``
    it over ``path``: readers see the old file or the complete new one, never a partial file."""
    import tempfile

    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{os.path.basename(path)}.", suffix=".tmp", dir=directory)
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.fchmod(fd, 0o666 & ~umask)  # mkstemp creates 0600; give the file the usual permissions
        with os.fdopen(fd, "wb") as f:
            f.write(data.encode("utf-8") if isinstance(data, str) else data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def _csv_value(v: Any) -> str:
    if isinstance(v, bool | np.bool_):
        return str(int(v))
    if isinstance(v, float | np.floating):
        return repr(float(v)) if np.isfinite(v) else "nan"
    return str(v)


def episodes_csv(results: Results) -> str:
    """``episodes.csv`` text: a header of :data:`EPISODE_COLUMNS`, one row per (policy, episode), floats in
    shortest round-trip form (``repr``), so identical runs give byte-identical files."""
    import csv
    import io

    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(EPISODE_COLUMNS)
    for row in results.rows:
        writer.writerow([_csv_value(row[c]) for c in EPISODE_COLUMNS])
    return buf.getvalue()


def write_outputs(
    results: Results,
    out_dir: str | os.PathLike,
    *,
    with_paper_table: bool = False,
    plots: bool = True,
    plot_episode: int = 0,
    argv: Sequence[str] | None = None,
    jobs: int = 1,
    n_boot: int = 2000,
    summary: dict[str, Any] | None = None,
) -> dict[str, str]:
    """Write ``episodes.csv``, ``summary.json``, ``summary.md``, the figures and (optionally)
    ``paper_table.md`` into ``out_dir``, each atomically. Returns {name: path}."""
    out = os.fspath(out_dir)
    os.makedirs(out, exist_ok=True)
    paths: dict[str, str] = {}
    summary = summary if summary is not None else summarize(results, n_boot=n_boot)
    config = run_configuration(results, argv=argv, jobs=jobs)

    def put(name: str, data: str | bytes) -> None:
        path = os.path.join(out, name)
        atomic_write(path, data)
        paths[name] = path

    put("episodes.csv", episodes_csv(results))
    put("summary.json", json_dumps({"summary": summary, "configuration": config}, indent=2, ensure_ascii=False) + "\n")
    put("summary.md", summary_markdown(results, summary, config))
    if with_paper_table:
        put("paper_table.md", paper_table(results, summary))
    if plots:
        from . import plots as P

        for name, data in P.all_figures(results, episode=plot_episode).items():
            put(name, data)
    return paths
