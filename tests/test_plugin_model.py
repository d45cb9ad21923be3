"""A disturbance model declared in this file, without editing the package: registered in one line, it runs in
the single and the vector env, on the numpy and numba backends, and shifts no other model's draws."""

from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import pytest

import quad_attitude_env  # noqa: F401  (registers QuadAttitude-v0)
from quad_attitude_env import jit, models
from quad_attitude_env.jit import select
from quad_attitude_env.layout import Layout
from quad_attitude_env.noise import stream_uniform
from quad_attitude_env.vector_env import QuadAttitudeVectorEnv


@dataclass(frozen=True)
class ToyKick:
    """A constant torque per episode, uniform in ±amplitude per axis, that doubles after ``double_after``
    control steps (to use a per-env state)."""

    enabled: bool = True
    amplitude: tuple[float, float, float] = (0.01, 0.02, 0.005)
    """Largest torque per axis [N·m]."""
    double_after: int = 20
    """Control steps before the torque doubles."""


CONSTANTS = Layout("ToyConst", [("amplitude", 3), ("double_after", 1)])
DRAWS = Layout("ToyDraws", [("level", 3)])
EPISODE = Layout("ToyEpisode", [("level", 3)])
STATE = Layout("ToyState", [("steps", 1)])
_C, _D, _E, _S = CONSTANTS.at, DRAWS.at, EPISODE.at, STATE.at


def toy_pack(cfg, dt):
    return {"amplitude": np.asarray(cfg.amplitude) * cfg.enabled, "double_after": cfg.double_after}


def toy_start(i, stream, c, model, z, co, mo, zo):
    for j in range(3):
        model[i, mo + _E.level + j] = c[co + _C.amplitude + j] * (2.0 * stream_uniform(stream, _D.level + j) - 1.0)
    z[i, zo + _S.steps] = 0.0


def toy_torque(i, stream, kk, t, c, model, z, co, mo, zo):
    gain = select(z[i, zo + _S.steps] >= c[co + _C.double_after], 2.0, 1.0)
    z[i, zo + _S.steps] = z[i, zo + _S.steps] + 1.0
    return gain * model[i, mo + _E.level], gain * model[i, mo + _E.level + 1], gain * model[i, mo + _E.level + 2]


TOY = models.Model("toy_kick", ToyKick, toy_pack, toy_start, toy_torque, CONSTANTS, DRAWS, EPISODE, STATE)
BACKENDS = ["numpy", "numba"] if jit.numba_available() else ["numpy"]
ACTIONS = np.random.default_rng(4).uniform(-0.3, 0.3, (40, 3))


ON = {"disturbances": {"toy_kick": True}}
"""The scenario override that turns the plug-in on (a registered plug-in is off unless a scenario configures it)."""


def _single(backend, **overrides):
    env = gym.make("QuadAttitude-v0", scenario="default", **overrides).unwrapped
    env.task.backend = backend
    obs, _ = env.reset(seed=7)
    rows = [(obs, 0.0, np.zeros(3))]
    for a in ACTIONS:
        obs, r, _, _, info = env.step(a)
        rows.append((obs, r, info["disturbance_torque"]))
    return env, rows


def test_a_model_defined_outside_the_package_runs_everywhere_and_moves_no_other_draw():
    plain = {b: _single(b) for b in BACKENDS}
    with models.registered(TOY):  # the one registration line (a module would write `register(Model(...))`)
        toy = {b: _single(b, **ON) for b in BACKENDS}
        venv = QuadAttitudeVectorEnv(3, scenario="default", backend=BACKENDS[-1], **ON)
        vobs, _ = venv.reset(seed=[5, 7, 9])
        vrows = [vobs[1]]
        for a in ACTIONS:
            vobs, _, _, _, vinfo = venv.step(np.stack([a, a, a]))
            vrows.append((vobs[1].copy(), vinfo["disturbance_torque"][1].copy()))
    assert "toy_kick" not in models.REGISTRY
    for b in BACKENDS:
        env, rows = toy[b]
        assert TOY in env.task.models
        level = env.task.episode(env._arrays, 0)  # the other models' episode constants are unchanged
        np.testing.assert_array_equal(level.sinusoid, plain[b][0].task.episode(plain[b][0]._arrays, 0).sinusoid)
        np.testing.assert_array_equal(rows[0][0], plain[b][1][0][0])  # same reference and initial state
        at = env.task.model_offsets["toy_kick"]
        kick = env._arrays.model[0, at : at + 3]
        assert np.all(np.abs(kick) <= TOY.config().amplitude) and np.any(kick != 0)
        for t in (1, 10, 30):  # the toy torque adds to the others, and doubles after 20 steps
            extra = rows[t][2] - plain[b][1][t][2]
            np.testing.assert_allclose(extra, kick * (2.0 if t > 20 else 1.0), atol=1e-12)
        assert not np.array_equal(rows[-1][0], plain[b][1][-1][0])  # it moves the quadrotor
    if len(BACKENDS) == 2:
        for (o1, _, d1), (o2, _, d2) in zip(toy["numpy"][1], toy["numba"][1]):
            np.testing.assert_allclose(o1, o2, rtol=1e-5, atol=1e-6)
            np.testing.assert_allclose(d1, d2, rtol=1e-9, atol=1e-12)
    single = toy[BACKENDS[-1]][1]  # the vector env's row of seed 7 is the single env seeded 7
    np.testing.assert_array_equal(vrows[0], single[0][0])
    for (o, d), (so, _, sd) in zip(vrows[1:], single[1:]):
        np.testing.assert_array_equal(o, so)
        np.testing.assert_array_equal(d, sd)


def test_model_declarations_are_checked():
    with pytest.raises(ValueError, match="name"):
        models.Model("not a name", ToyKick, toy_pack, toy_start, toy_torque)
    with pytest.raises(ValueError, match="enabled"):
        models.Model("toy", tuple, toy_pack, toy_start, toy_torque)
    with pytest.raises(ValueError, match="already registered"):
        models.register(models.Model("gust", ToyKick, toy_pack, toy_start, toy_torque))


def test_a_registered_plug_in_is_off_unless_a_scenario_turns_it_on():
    from quad_attitude_env.scenarios import make_scenario

    backend = BACKENDS[-1]
    plain = _single(backend)[1]
    with models.registered(TOY):
        off = _single(backend)[1]  # registered, not configured: off
        for (o, _, d), (po, _, pd) in zip(off, plain):
            np.testing.assert_array_equal(o, po)
            np.testing.assert_array_equal(d, pd)
        seed = make_scenario("seed")
        assert models.config_of(seed.disturbances, TOY).enabled is False  # off in `seed` too
        on = make_scenario("default", disturbances={"toy_kick": {"enabled": True, "amplitude": (0.0, 0.0, 0.01)}})
        cfg = models.config_of(on.disturbances, TOY)
        assert cfg.enabled and cfg.amplitude == (0.0, 0.0, 0.01) and on.disturbances.plugin("toy_kick") == cfg
        assert "models" in on.to_dict()["disturbances"] and "models" not in seed.to_dict()["disturbances"]
    with pytest.raises(ValueError, match="unknown disturbance model 'toy_kick'"):
        make_scenario("default", disturbances={"toy_kick": True})  # not registered any more
