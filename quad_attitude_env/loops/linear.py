"""Any policy's attitude loop, linearized: the policy as a local linear system, closed around the nominal plant.

A policy with memory is a discrete system: at step k it reads the observation ``o_k`` (19 columns,
:data:`~quad_attitude_env.task.OBS_SLICES`) and its memory ``m_k``, and returns the action ``a_k`` and the next
memory ``m_{k+1}``. Around an operating point (o*, m*) its small-signal model is the four Jacobians of
:class:`Jacobians`::

    δa_k     = C·δm_k + D·δo_k
    δm_{k+1} = A·δm_k + B·δo_k

A policy offers them through the :class:`Linearizable` protocol (``policy.jacobians(observation, state)``: the
learned agents implement it by the chain rule through their numpy path); any other policy is linearized as a
black box by central finite differences of its ``predict`` (:func:`finite_difference_jacobians`), with its
memory perturbed through :class:`FlatState` (``state_vector``/``state_from_vector``) or, for a plain float array
state, directly. The classical laws go through that black-box path, so one code path serves every policy.

**The loop.** The observation deviation is ``δo = E·y + F·p``: the plant output ``y = (θ, ω)`` (Euler angles
[rad] and body rates [rad/s], equal at hover) enters the ``angles``, ``rates`` and ``angle_error`` (= ref − θ)
columns, and the policy's own previous action ``p`` the ``prev_action`` columns. The loop is broken at the
actuator, downstream of the policy's record of its own action: ``prev_action`` is the policy's command, the
plant gets command + injection, and an extra actuation latency delays exactly the path through the plant. So
the controller seen from the plant is ``K``: state (m, p), input y, output a (:func:`controller_system`), and
the plant ``G`` is the three decoupled hover axes of :func:`controllers.margins.attitude_plant` (rotor lag,
rigid body, zero-order hold, the scenario's nominal latency), one normalized action unit being ``torque_scale``
N·m (:func:`plant_system`). Axis j's loop ``L_j`` runs from an injection at the plant input j to ``−a_j`` with
the other two axes closed (:func:`broken_loop`); its margins are :func:`controllers.margins.loop_margins` plus
python-control's disk margin (balanced, skew 0).

**Operating points**, all at the observation ``time`` of the episode's end (where PPN-PI's envelopes have reached
ρ∞). :func:`hover_point` is the policy's :func:`trim_point` — where it holds the vehicle at rest with a zero
reference: zero rates and action, a constant attitude (zero error for a policy with integral action), its memory
at its fixed point — or, for a policy with no rest point, the :func:`zero_error_point` (zero error, the policy's
action and memory at their joint fixed point; for a policy without integral action not an equilibrium of the
vehicle). At zero error a learned agent's ``tanh(e/s)`` features have their steepest slope, so its trim, not zero
error, is where its loop rests. Along trajectories, :func:`trajectory_points` samples (observation, memory) pairs
from episodes of a scenario.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import control
import numpy as np

from ..task import OBS_DIM, OBS_SLICES

AXES = ("roll", "pitch", "yaw")
_ANG, _RATE, _ERR, _PREV = (OBS_SLICES[k] for k in ("angles", "rates", "angle_error", "prev_action"))
_TIME = OBS_SLICES["time"].start

OBS_STEP = 1e-6
"""Central-difference step on the observation [rad, rad/s, normalized action] (small against PPN-PI's finest
envelope, ρ2∞ ≈ 3e-3 rad/s in ``tuned``, where Γ's curvature would bias a larger step)."""
STATE_STEP = 1e-6
"""Central-difference step on the memory, relative to ``max(1, |m|)`` of each entry."""
FLOAT32_STEPS = (3e-4, 1e-3)
"""``(obs_step, state_step)`` for a policy that computes in float32: a central difference's rounding error is
about ε₃₂·|value| / step (ε₃₂ ≈ 6e-8), 3e-3 of an integrator's gain at the default 1e-6, which moves a slow
closed-loop pole (|z| ≈ 0.998) across the unit circle; at these steps it is ~1e-5, and the curvature error of the
finest feature a learned agent has (tanh(e / 10 mrad)) ~(3e-4 / 1e-2)² / 3 = 3e-4."""
FIXED_POINT_STEPS = 120
"""Steps the policy is stepped on one hover observation for its memory to settle (a learned agent's slowest memory,
the rotor-lag estimate, contracts by e^(−dt/τ_m) ≈ 0.72 per step: 1e-17 after 120)."""


@dataclass(frozen=True)
class Jacobians:
    """A policy's small-signal model at one operating point (see the module docstring): ``a`` = ∂m⁺/∂m (s, s),
    ``b`` = ∂m⁺/∂o (s, 19), ``c`` = ∂a/∂m (3, s), ``d`` = ∂a/∂o (3, 19); ``s`` = the memory's flat size (0 for a
    memoryless policy). Actions are normalized ([−1, 1] = full authority); a saturated action has zero rows."""

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray

    def __post_init__(self) -> None:
        s = np.shape(self.a)[0] if np.ndim(self.a) == 2 else 0
        shapes = {"a": (s, s), "b": (s, OBS_DIM), "c": (3, s), "d": (3, OBS_DIM)}
        for name, shape in shapes.items():
            value = np.asarray(getattr(self, name), dtype=float).reshape(shape)
            if not np.all(np.isfinite(value)):
                raise ValueError(f"Jacobians.{name} must be finite")
            object.__setattr__(self, name, value)

    @property
    def state_size(self) -> int:
        return int(self.a.shape[0])


@runtime_checkable
class Linearizable(Protocol):
    """A policy that gives its own Jacobians at ``(observation (19,), state)``, ``state`` being what its
    ``predict`` returns for one env (None: fresh). The memory's order in the Jacobians is the policy's own."""

    def jacobians(self, observation: np.ndarray, state: Any) -> Jacobians: ...


@runtime_checkable
class FlatState(Protocol):
    """A policy whose one-env ``predict`` state is not a float array says how to read and write it as a flat
    float vector, so that it can be linearized by finite differences."""

    def state_vector(self, state: Any) -> np.ndarray: ...

    def state_from_vector(self, vector: np.ndarray, like: Any) -> Any: ...


class NotLinearizable(ValueError):
    """The policy cannot be linearized (the message says why); its empirical margins can still be measured."""


def _flat_state(policy: Any) -> bool:
    """Whether ``policy`` implements :class:`FlatState` (checked by attribute: a runtime protocol check costs
    ~40 µs, which finite differences would pay on every step)."""
    return callable(getattr(policy, "state_vector", None)) and callable(getattr(policy, "state_from_vector", None))


def _state_vector(policy: Any, state: Any) -> np.ndarray:
    if state is None:
        return np.zeros(0)
    if _flat_state(policy):
        return np.asarray(policy.state_vector(state), dtype=float).reshape(-1)
    if isinstance(state, np.ndarray) and state.dtype.kind == "f":
        return state.astype(float).reshape(-1)
    raise NotLinearizable(
        f"{type(policy).__name__}'s state is a {type(state).__name__} (not a float array): it cannot be perturbed "
        "for finite differences (a recurrent policy, or one without state_vector/state_from_vector)"
    )


def _state_from_vector(policy: Any, vector: np.ndarray, like: Any) -> Any:
    if _flat_state(policy):
        return policy.state_from_vector(vector, like)
    return np.asarray(vector, dtype=like.dtype).reshape(like.shape)


def _act(policy: Any, obs: np.ndarray, state: Any) -> tuple[np.ndarray, Any]:
    """One deterministic step of one env: (action (3,) float64, next state)."""
    action, new = policy.predict(obs[None, :], state=state, episode_start=np.zeros(1, bool), deterministic=True)
    return np.asarray(action, dtype=float).reshape(3), new


def finite_difference_jacobians(
    policy: Any, observation: np.ndarray, state: Any, obs_step: float = OBS_STEP, state_step: float = STATE_STEP
) -> Jacobians:
    """:class:`Jacobians` of any deterministic ``predict`` by central differences: every observation column by
    ``obs_step`` (default :data:`OBS_STEP`), every memory entry by ``state_step`` relative (default
    :data:`STATE_STEP`). The perturbed values are rounded to
    float32 and the difference is divided by the step actually taken, so a policy that computes in float32 (a
    learned agent's network input, an exported C policy) sees exactly the step the quotient assumes.
    ``NotLinearizable`` for a state that cannot be perturbed, or a policy whose deterministic action differs
    between two calls on the same input."""
    obs = np.asarray(observation, dtype=float).reshape(OBS_DIM)
    m = _state_vector(policy, state)
    s = m.size

    def step(o: np.ndarray, mv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        st = _state_from_vector(policy, mv, state) if s else state
        action, new = _act(policy, o, st)
        return action, (_state_vector(policy, new) if s else np.zeros(0))

    first, again = step(obs, m)[0], step(obs, m)[0]
    if not np.array_equal(first, again):
        raise NotLinearizable(
            f"{type(policy).__name__} is not deterministic: two calls of predict(deterministic=True) on the same "
            "observation and state gave different actions (a stochastic-only policy has no local linear model)"
        )

    def pair(x: np.ndarray, i: int, h: float) -> tuple[np.ndarray, np.ndarray, float]:
        h = max(h, 2.0 * float(np.spacing(np.float32(abs(x[i])))))  # at least one float32 step each way
        up, down = x.copy(), x.copy()
        up[i], down[i] = float(np.float32(x[i] + h)), float(np.float32(x[i] - h))
        return up, down, up[i] - down[i]

    d, b = np.zeros((3, OBS_DIM)), np.zeros((s, OBS_DIM))
    for i in range(OBS_DIM):
        up, down, width = pair(obs, i, obs_step)
        (a_up, m_up), (a_dn, m_dn) = step(up, m), step(down, m)
        d[:, i], b[:, i] = (a_up - a_dn) / width, (m_up - m_dn) / width
    c, a = np.zeros((3, s)), np.zeros((s, s))
    for i in range(s):
        up, down, width = pair(m, i, state_step * max(1.0, abs(m[i])))
        (a_up, m_up), (a_dn, m_dn) = step(obs, up), step(obs, down)
        c[:, i], a[:, i] = (a_up - a_dn) / width, (m_up - m_dn) / width
    return Jacobians(a, b, c, d)


def policy_jacobians(policy: Any, observation: np.ndarray, state: Any) -> Jacobians:
    """The policy's own :class:`Jacobians` if it is :class:`Linearizable`, else finite differences, with the
    policy's ``finite_difference_steps`` ``(obs_step, state_step)`` if it declares them (a policy that computes
    in float32 needs steps far above its rounding: :data:`FLOAT32_STEPS`)."""
    if callable(getattr(policy, "jacobians", None)):  # Linearizable
        return policy.jacobians(np.asarray(observation, dtype=float).reshape(OBS_DIM), state)
    return finite_difference_jacobians(policy, observation, state, *getattr(policy, "finite_difference_steps", ()))


# ---- operating points ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class OperatingPoint:
    """An observation (19,) and the policy's one-env state there. ``kind``: ``"trim"`` (where the policy comes to
    rest), ``"zero_error"`` or ``"trajectory"``; ``residual``: how far from a rest point [normalized action]."""

    observation: np.ndarray
    state: Any
    kind: str = "trajectory"
    residual: float = 0.0

    def describe(self) -> dict[str, Any]:
        """The point as plain numbers: kind, residual, angle error [deg] and previous action."""
        return {"kind": self.kind, "residual": float(self.residual),
                "angle_error_deg": np.rad2deg(self.observation[_ERR]).tolist(),
                "action": self.observation[_PREV].tolist()}  # fmt: skip


def quiet_scenario(scenario: Any) -> Any:
    """``scenario`` with nothing to track or reject: every disturbance model off but the latency, which is fixed at
    its nominal value (each range's midpoint), a zero reference, and a fixed start 0.01° off in each axis at rest:
    where a policy flies in its linear regime, so that its measured loop is its linear model (tested)."""
    import dataclasses

    from quad_attitude_env.scenarios import make_scenario

    lat = scenario.disturbances.latency
    (a_lo, a_hi), (s_lo, s_hi) = lat.ranges()
    names = [f.name for f in dataclasses.fields(scenario.disturbances) if f.name not in ("latency", "models")]
    names += [name for name, _ in scenario.disturbances.models]  # the plug-ins it turns on
    off = dict.fromkeys(names, False)
    quiet = make_scenario(
        scenario,
        disturbances={**off, "latency": {"enabled": lat.enabled, "actuation_s": 0.5 * (a_lo + a_hi),
                                         "sensing_s": 0.5 * (s_lo + s_hi)}},
        reference={"amplitude_deg": (0.0, 0.0, 0.0)},
        initial={"kind": "fixed", "angles_deg": (0.01, 0.01, 0.01), "rates": (0.0, 0.0, 0.0)},
    )  # fmt: skip
    return dataclasses.replace(quiet, name=f"{scenario.name}/quiet")


TRIM_TOLERANCE = 1e-5
"""A trim solved to this residual [normalized action (1e-5 of full authority), memory units] is an equilibrium;
else (a limit cycle, no rest) :func:`hover_point` falls back to the zero-error point."""


def trim_point(policy: Any, scenario: Any) -> OperatingPoint:
    """Where ``policy`` holds the vehicle at rest with a zero reference: body rates and action 0, a constant
    attitude θ* (angle error −θ*, zero for a policy with integral action) and memory m* at its fixed point, at the
    episode's last time. Solved as ``π(o(θ), m) = 0``, ``f(o(θ), m) = m`` with scipy's ``root`` (hybrid Powell,
    then Levenberg–Marquardt; the Jacobian from :func:`policy_jacobians`) from zero error with the memory settled
    there. ``residual`` = the largest |equation| left (large for a policy with no rest point)."""
    import scipy.optimize

    obs0 = np.zeros(OBS_DIM)
    obs0[_TIME] = scenario.episode_seconds
    _, state0 = _settled(policy, obs0, FIXED_POINT_STEPS)  # the memory at rest at zero error: the start
    m0 = _state_vector(policy, state0)
    s = m0.size
    time_s = float(scenario.episode_seconds)

    def point(x: np.ndarray) -> tuple[np.ndarray, Any]:
        obs = np.zeros(OBS_DIM)
        obs[_ANG], obs[_ERR], obs[_TIME] = x[:3], -x[:3], time_s
        return obs, (_state_from_vector(policy, x[3:], state0) if s else state0)

    def equations(x: np.ndarray) -> np.ndarray:
        obs, st = point(x)
        action, new = _act(policy, obs, st)
        return np.concatenate([action, (_state_vector(policy, new) - x[3:]) if s else np.zeros(0)])

    e_theta = observation_maps()[0][:, :3]

    def jacobian(x: np.ndarray) -> np.ndarray:
        jac = policy_jacobians(policy, *point(x))
        top = np.hstack([jac.d @ e_theta, jac.c])
        return np.vstack([top, np.hstack([jac.b @ e_theta, jac.a - np.eye(s)])]) if s else top

    x = np.concatenate([obs0[_ANG], m0])
    for method in ("hybr", "lm"):  # Powell's hybrid method, then Levenberg–Marquardt where it stalls
        if np.max(np.abs(equations(x))) <= TRIM_TOLERANCE:
            break
        options = {"xtol": 1e-13, **({"maxiter": 40} if method == "lm" else {})}
        sol = scipy.optimize.root(equations, x, jac=jacobian, method=method, options=options)
        x = sol.x if np.max(np.abs(equations(sol.x))) <= np.max(np.abs(equations(x))) else x
    obs, st = point(x)
    return OperatingPoint(obs, st, "trim", float(np.max(np.abs(equations(x)))))


def _settled(policy: Any, obs: np.ndarray, steps: int) -> tuple[np.ndarray, Any]:
    """The policy started fresh and stepped ``steps`` times on the same observation: (last action, state)."""
    action, state = policy.predict(obs[None, :], state=None, episode_start=np.ones(1, bool), deterministic=True)
    for _ in range(int(steps)):
        action, state = _act(policy, obs, state)
    return np.asarray(action, dtype=float).reshape(3), state


def zero_error_point(policy: Any, time_s: float, steps: int = FIXED_POINT_STEPS) -> OperatingPoint:
    """The zero-error hover point at ``time_s`` [s]: zero angles, rates, references and errors, and the action a*
    with ``a* = π(o(a*), m(a*))``, where o(a) is that observation with ``prev_action = a`` and m(a) the memory
    after ``steps`` steps on it (memory settles for a fixed previous action). Solved with scipy's ``root`` (hybrid
    Powell), so a fixed point that iterating the policy on its own action would leave is found too. For a policy
    without integral action a* need not be 0: the point is then not an equilibrium of the vehicle
    (``residual`` = max |a*|)."""
    import scipy.optimize

    if not (math.isfinite(time_s) and time_s > 0):
        raise ValueError(f"time_s must be a finite number > 0, got {time_s!r}")
    obs = np.zeros(OBS_DIM)
    obs[_TIME] = time_s

    def gap(a: np.ndarray) -> np.ndarray:
        obs[_PREV] = np.clip(a, -1.0, 1.0)
        return _settled(policy, obs, steps)[0] - a

    start = _settled(policy, obs, steps)[0]
    best = start
    if np.max(np.abs(gap(start))) > 1e-12:
        sol = scipy.optimize.root(gap, start, method="hybr", options={"xtol": 1e-10})
        best = np.clip(sol.x if np.max(np.abs(gap(sol.x))) <= np.max(np.abs(gap(start))) else start, -1.0, 1.0)
    obs[_PREV] = best
    _, state = _settled(policy, obs, steps)
    return OperatingPoint(obs.copy(), state, "zero_error", float(np.max(np.abs(best))))


def hover_point(policy: Any, scenario: Any) -> OperatingPoint:
    """The headline operating point: the policy's :func:`trim_point` when it has one (residual ≤
    :data:`TRIM_TOLERANCE`), else the :func:`zero_error_point` at the end of the episode. For a policy with
    integral action the two are the same point, zero error."""
    trim = trim_point(policy, scenario)
    if trim.residual <= TRIM_TOLERANCE:
        return trim
    return zero_error_point(policy, scenario.episode_seconds)


class _Recorder:
    """Wraps a policy and keeps, at the chosen steps of each episode, the one-env observation and state it is given."""

    def __init__(self, policy: Any, steps: Sequence[int]):
        self.policy, self.steps, self.points, self._k = policy, set(int(s) for s in steps), [], 0

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        if episode_start is not None and bool(np.asarray(episode_start).reshape(-1)[0]):
            self._k = 0
        if self._k in self.steps:
            self.points.append(OperatingPoint(np.asarray(observation, dtype=float).reshape(OBS_DIM).copy(), state))
        self._k += 1
        return self.policy.predict(observation, state=state, episode_start=episode_start, deterministic=deterministic)


def trajectory_points(policy: Any, scenario: Any, seeds: Sequence[int], per_episode: int = 8) -> list[OperatingPoint]:
    """Operating points sampled along one episode of ``scenario`` per seed: ``per_episode`` steps evenly spaced
    over the episode after its first second (the initial transient), the policy's inputs as it flew them."""
    from quad_attitude_env.env import QuadAttitudeEnv
    from quad_attitude_env.rollout import METRICS, rollout

    env = QuadAttitudeEnv(scenario)
    n = int(round(env.scenario.episode_seconds / env.scenario.dt))
    first = min(int(round(1.0 / env.scenario.dt)), n - 1)
    steps = np.unique(np.linspace(first, n - 1, int(per_episode)).astype(int))
    recorder = _Recorder(policy, steps)
    for seed in seeds:
        recorder._k = 0
        rollout(recorder, env, int(seed), record=METRICS)
    env.close()
    return recorder.points


# ---- the loop ---------------------------------------------------------------------------------------------
def observation_maps() -> tuple[np.ndarray, np.ndarray]:
    """``(E (19, 6), F (19, 3))``: how the plant output y = (θ, ω) and the previous action p enter the observation."""
    e, f = np.zeros((OBS_DIM, 6)), np.zeros((OBS_DIM, 3))
    for j in range(3):
        e[_ANG.start + j, j] = 1.0
        e[_ERR.start + j, j] = -1.0
        e[_RATE.start + j, 3 + j] = 1.0
        f[_PREV.start + j, j] = 1.0
    return e, f


def controller_system(jac: Jacobians, dt: float) -> control.StateSpace:
    """The policy seen from the plant: state (m, p), input y = (θ, ω) (6), output the action (3); ``p⁺ = a``."""
    e, f = observation_maps()
    s = jac.state_size
    a = np.block([[jac.a, jac.b @ f], [jac.c, jac.d @ f]]) if s else jac.d @ f
    b = np.vstack([jac.b @ e, jac.d @ e]) if s else jac.d @ e
    c = np.hstack([jac.c, jac.d @ f]) if s else jac.d @ f
    return control.ss(a, b, c, jac.d @ e, dt)


def plant_system(scenario: Any, torque_scale: np.ndarray, extra_delay_s: float = 0.0) -> control.StateSpace:
    """The three hover axes from the normalized action (3) to y = (θ, ω) (6): per axis
    :func:`controllers.margins.attitude_plant` with ``torque_scale[j]`` N·m per unit and the scenario's nominal
    latency plus ``extra_delay_s`` [s]."""
    from .plant import attitude_plant, nominal_latency_s

    delay = nominal_latency_s(scenario) + extra_delay_s
    p = scenario.params
    axes = [attitude_plant(p.inertia[j], p.motor_tau, float(torque_scale[j]), scenario.dt, delay) for j in range(3)]
    n = [ax.nstates for ax in axes]
    a, b, c = np.zeros((sum(n), sum(n))), np.zeros((sum(n), 3)), np.zeros((6, sum(n)))
    k = 0
    for j, ax in enumerate(axes):
        blk = slice(k, k + n[j])
        a[blk, blk], b[blk, j] = ax.A, np.asarray(ax.B)[:, 0]
        c[j, blk], c[3 + j, blk] = ax.C[0], ax.C[1]  # attitude_plant's outputs are (θ, ω)
        k += n[j]
    return control.ss(a, b, c, np.zeros((6, 3)), scenario.dt)


def broken_loop(controller: control.StateSpace, plant: control.StateSpace, axis: int) -> control.StateSpace:
    """``L_axis``: from an injection at plant input ``axis`` to ``−a_axis``, the other two axes closed (the plant
    has no feedthrough). Negative-feedback convention: the closed loop is ``1/(1 + L)``."""
    ag, bg, cg = (np.asarray(m, dtype=float) for m in (plant.A, plant.B, plant.C))
    ak, bk, ck, dk = (np.asarray(m, dtype=float) for m in (controller.A, controller.B, controller.C, controller.D))
    sel = np.eye(3)
    sel[axis, axis] = 0.0
    nk = ak.shape[0]
    a = np.block([[ag + bg @ sel @ dk @ cg, bg @ sel @ ck], [bk @ cg, ak]]) if nk else ag + bg @ sel @ dk @ cg
    b = np.vstack([bg[:, axis : axis + 1], np.zeros((nk, 1))])
    c = -np.hstack([dk[axis : axis + 1] @ cg, ck[axis : axis + 1]]) if nk else -(dk[axis : axis + 1] @ cg)
    return control.ss(a, b, c, np.zeros((1, 1)), plant.dt)


DISK_GRID = 600
"""Frequencies (log-spaced from 1e-2 rad/s to Nyquist) of the disk margin's sweep."""


def disk_margin(loop: control.StateSpace) -> dict[str, float]:
    """python-control's balanced disk margin of a stable SISO ``loop``: ``disk_margin`` (α), and the gain
    [dB] and phase [deg] variations it guarantees together (``disk_gain_margin_db``, ``disk_phase_margin_deg``)."""
    w = np.geomspace(1e-2, np.pi / float(loop.dt) * (1 - 1e-6), DISK_GRID)
    dm, dgm, dpm = control.disk_margins(loop, w, skew=0.0)
    return {"disk_margin": float(dm), "disk_gain_margin_db": float(dgm), "disk_phase_margin_deg": float(dpm)}


def _plant_of(env: Any) -> tuple[Any, np.ndarray]:
    from .plant import _plant_of

    return _plant_of(env)


def loops(policy: Any, env: Any, point: OperatingPoint | None = None, extra_delay_s: float = 0.0):
    """``[L_roll, L_pitch, L_yaw]`` of ``policy`` on ``env`` (gym env, vector env or scenario) linearized at
    ``point`` (default the hover point), with ``extra_delay_s`` [s] on top of the nominal latency."""
    scenario, torque_scale = _plant_of(env)
    if point is None:
        point = hover_point(policy, scenario)
    jac = policy_jacobians(policy, point.observation, point.state)
    ctrl = controller_system(jac, scenario.dt)
    plant = plant_system(scenario, torque_scale, extra_delay_s)
    return [broken_loop(ctrl, plant, j) for j in range(3)]


def linear_margins(
    policy: Any, env: Any, point: OperatingPoint | None = None, disk: bool = True
) -> dict[str, dict[str, Any]]:
    """Per axis (:data:`AXES`) the margins of :func:`controllers.margins.loop_margins` (gain, phase, delay,
    crossover, closed-loop stability, spectral radius) of the loop linearized at ``point`` (default: hover),
    plus with ``disk`` the disk margins of a stable loop (:func:`disk_margin`; zeros for an unstable one)."""
    from .plant import loop_margins

    out = {}
    for name, loop in zip(AXES, loops(policy, env, point), strict=True):
        m = loop_margins(loop)
        if disk:
            m.update(disk_margin(loop) if m["closed_loop_stable"] else
                     {"disk_margin": 0.0, "disk_gain_margin_db": 0.0, "disk_phase_margin_deg": 0.0})  # fmt: skip
        out[name] = m
    return out


def _rank(values: np.ndarray, q: float) -> float:
    """The ``q``-th percentile by nearest rank (no interpolation between two infinite margins, ∞ − ∞), NaN if empty."""
    return float(np.percentile(values, q, method="nearest")) if values.size else math.nan


def stability_margins(policy: Any, env: Any) -> dict[str, dict[str, Any]]:
    """Per axis ("roll", "pitch", "yaw") the margins of any ``policy`` with the ``predict`` interface on ``env``
    (a gym env, vector env or scenario): ``{gain_margin_db, phase_margin_deg, delay_margin_s, crossover_rad_s,
    closed_loop_stable, spectral_radius}`` and the disk margins, the loop linearized at the policy's hover
    operating point (:func:`linear_margins`). An unstable loop has ``closed_loop_stable`` False and
    ``delay_margin_s`` 0. :class:`NotLinearizable` for a policy that cannot be linearized."""
    return linear_margins(policy, env)


DISTRIBUTION_KEYS = ("delay_margin_s", "phase_margin_deg", "gain_margin_db", "crossover_rad_s")


def margin_distribution(
    policy: Any, env: Any, scenario: Any, seeds: Sequence[int], per_episode: int = 8
) -> dict[str, Any]:
    """The linear margins at operating points sampled along ``scenario``'s trajectories
    (:func:`trajectory_points`), on ``env``'s nominal plant: per axis and margin its median and 10th percentile
    (an unstable point counts with delay margin 0, gain margin ≤ 0), and the fraction of stable points."""
    points = trajectory_points(policy, scenario, seeds, per_episode)
    per_axis: dict[str, list[dict[str, Any]]] = {a: [] for a in AXES}
    for point in points:
        for name, m in linear_margins(policy, env, point, disk=False).items():
            per_axis[name].append(m)
    out: dict[str, Any] = {"points": len(points), "seeds": [int(s) for s in seeds]}
    for name, ms in per_axis.items():
        row = {"stable_fraction": float(np.mean([m["closed_loop_stable"] for m in ms])) if ms else math.nan}
        for key in DISTRIBUTION_KEYS:
            values = np.array([m[key] for m in ms], dtype=float)
            finite = values[np.isfinite(values)] if key == "crossover_rad_s" else np.where(np.isnan(values), 0, values)
            row[key] = {"median": _rank(finite, 50), "p10": _rank(finite, 10)}
        out[name] = row
    return out
