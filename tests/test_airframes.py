"""Airframes: presets against known quantities, per-field validation, the paper vehicle left bit for bit as it
was, scenarios that scale with the vehicle, and the airframe through the env, the controllers and the export."""

from __future__ import annotations

import dataclasses
import json
import math
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import quad_attitude_env  # noqa: F401  (registers QuadAttitude-v0)
from quad_attitude_env.airframes import (
    PRESETS,
    AirframeWarning,
    consistency,
    consistency_table,
    disturbance_scale,
    load_airframe,
)
from quad_attitude_env.env import QuadAttitudeEnv
from quad_attitude_env.params import QuadParams
from quad_attitude_env.scenarios import make_scenario

G = 9.81
RAD = 2 * math.pi / 60


def test_presets_and_paper_is_table_1():
    assert set(PRESETS) >= {"paper", "crazyflie21", "fpv5", "x500"}
    assert load_airframe("paper").params == QuadParams()
    for name in PRESETS:
        af = load_airframe(name)
        assert af.sources, name  # every preset cites where its values come from
        for field in ("mass", "inertia", "arm", "frame", "motor_tau"):
            assert any(field in k or k == "all" for k in af.sources), (name, field)


@pytest.mark.parametrize(
    ("name", "mass", "k_rad", "rad_max"),
    [("crazyflie21", 0.030, 2.3e-8, 2500.0), ("x500", 2.0, 8.54858e-6, 1000.0), ("fpv5", 0.752, 1.562522e-6, 2332.0)],
)
def test_hover_rpm_and_thrust_to_weight_from_the_sources(name, mass, k_rad, rad_max):
    p = load_airframe(name).params
    hover_rad_s = math.sqrt(mass * G / (4 * k_rad))  # four rotors carry the weight: 4 k w^2 = m g
    assert p.hover_rpm == pytest.approx(hover_rad_s / RAD, rel=1e-12)
    assert p.rpm_max == pytest.approx(rad_max / RAD, rel=1e-12)
    assert 4 * p.thrust_coef * p.rpm_max**2 / (mass * G) == pytest.approx(4 * k_rad * rad_max**2 / (mass * G))
    assert p.frame == "x"
    assert consistency(name) == []  # physical vehicles pass the consistency check


def test_crazyflie_hover_is_known():
    # 30 g on 2.3e-8 N/(rad/s)^2: 1789 rad/s, 72 % of the 2500 rad/s maximum
    p = load_airframe("crazyflie21").params
    assert p.hover_rpm * RAD == pytest.approx(1788.6, abs=0.1)


def test_paper_consistency_names_the_yaw_findings():
    found = " ".join(consistency("paper"))
    assert "Jz/(Jx+Jy)" in found and "c_M/c_T = 0.112 m" in found and "yaw" in found and "650 W" in found
    table = consistency_table()
    assert all(f"`{n}`" in table for n in PRESETS)
    with pytest.warns(AirframeWarning, match="Jz"):
        from quad_attitude_env import airframes

        airframes._WARNED.clear()
        make_scenario("default", airframe="paper")


def test_the_reference_page_shows_the_consistency_table_as_the_code_computes_it():
    page = (Path(__file__).resolve().parents[1] / "docs" / "reference" / "airframes.md").read_text()
    assert consistency_table().strip() in page, "paste quad_attitude_env.airframes.consistency_table() into the page"


def test_paper_leaves_every_scenario_as_it_was():
    for name in ("seed", "seed_ideal", "default", "hard", "train"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", AirframeWarning)
            assert make_scenario(name, airframe="paper") == make_scenario(name)
        assert "airframe" not in make_scenario(name).to_dict()
    assert np.all(disturbance_scale(QuadParams()) == 1.0)
    a, b = QuadAttitudeEnv("default"), QuadAttitudeEnv("default", airframe="crazyflie21")
    fa, fb = a.reset(seed=3)[1]["fingerprint"], b.reset(seed=3)[1]["fingerprint"]
    from quad_attitude_env.task import fingerprint

    assert fa == fingerprint(a._arrays, 0)  # the paper vehicle's fingerprint hashes what it hashed before
    assert fa != fb


def test_disturbances_scale_with_torque_authority_and_overrides_stay_in_newton_metres():
    paper, cf = make_scenario("hard"), make_scenario("hard", airframe="crazyflie21")
    scale = cf.params.torque_limits / paper.params.torque_limits
    np.testing.assert_allclose(cf.disturbances.gust.std, scale * np.asarray(paper.disturbances.gust.std))
    np.testing.assert_allclose(cf.disturbances.sinusoid_noise.amplitude,
                               scale * np.asarray(paper.disturbances.sinusoid_noise.amplitude))  # fmt: skip
    given = make_scenario("hard", airframe="crazyflie21", disturbances={"gust": {"std": [1e-4, 1e-4, 2e-5]}})
    assert tuple(given.disturbances.gust.std) == (1e-4, 1e-4, 2e-5)
    assert cf.airframe == "crazyflie21" and cf.to_dict()["airframe"] == "crazyflie21"
    # what a preset changes itself is kept on the new vehicle
    assert make_scenario("seed_ideal", airframe="x500").params.motor_tau == 0.003


def test_unknown_name_is_one_line_listing_the_presets():
    with pytest.raises(ValueError) as exc:
        gym.make("QuadAttitude-v0", airframe="crazyfly")
    msg = str(exc.value)
    assert "\n" not in msg and all(n in msg for n in PRESETS)


@pytest.mark.parametrize(
    ("fields", "named"),
    [
        ({"mass": -1.0}, "mass"),
        ({"mass": 0}, "mass"),
        ({"mass": "heavy"}, "mass"),
        ({"inertia": [1e-3, -1e-3, 2e-3]}, "inertia"),
        ({"inertia": [[1e-3, 2e-3, 0], [2e-3, 1e-3, 0], [0, 0, 2e-3]]}, "inertia"),
        ({"inertia": [1e-3, 1e-3]}, "inertia"),
        ({"rpm_min": 9000.0, "rpm_max": 8000.0}, "rpm_min"),
        ({"rad_s_max": -5.0}, "rad_s_max"),
        ({"thrust_coef": 1e-7, "thrust_coef_rad_s": 1e-5}, "thrust_coef"),
        ({"frame": "h"}, "frame"),
        ({"motor_tau": float("nan")}, "motor_tau"),
        ({"masss": 1.0}, "masss"),
        ({"name": "paper"}, "name"),
    ],
)
def test_nonsense_is_refused_in_one_line_naming_the_field(tmp_path, fields, named):
    path = tmp_path / "bad.yaml"
    path.write_text(json.dumps(fields))  # JSON is YAML
    with pytest.raises(ValueError) as exc:
        QuadAttitudeEnv("default", airframe=str(path))
    msg = str(exc.value)
    assert named in msg and "\n" not in msg and "bad.yaml" in msg


def test_partial_file_is_a_base_plus_overrides_in_either_unit(tmp_path):
    rpm = tmp_path / "mine.json"
    rpm.write_text(json.dumps({"base": "x500", "mass": 2.2, "thrust_coef": 8.54858e-6 * RAD**2}))
    rad = tmp_path / "mine2.yaml"
    rad.write_text("name: mine2\nbase: x500\nmass: 2.2\nthrust_coef_rad_s: 8.54858e-6\n")
    a, b, x500 = load_airframe(str(rpm)), load_airframe(str(rad)), load_airframe("x500")
    assert a.name == "mine" and b.name == "mine2"
    assert a.params.thrust_coef == pytest.approx(b.params.thrust_coef, rel=1e-15)
    assert dataclasses.replace(a.params, mass=2.0) == dataclasses.replace(x500.params, thrust_coef=a.params.thrust_coef)
    env = gym.make("QuadAttitude-v0", airframe=str(rad))
    assert env.unwrapped.scenario.airframe == "mine2" and env.unwrapped.scenario.params.mass == 2.2


@pytest.mark.parametrize("name", ["crazyflie21", "fpv5", "x500"])
def test_presets_pass_both_env_checkers(name):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make("QuadAttitude-v0", airframe=name)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(env.unwrapped)
        sb3_check_env(QuadAttitudeEnv("default", airframe=name))
    obs, _ = env.reset(seed=0)
    for _ in range(50):
        obs, reward, term, trunc, _ = env.step(env.action_space.sample())
        assert np.all(np.isfinite(obs)) and np.isfinite(reward)
        if term or trunc:
            obs, _ = env.reset()


def test_export_header_names_the_airframe_and_its_torque_scale(tmp_path):
    from agents.export.writer import export
    from controllers import CascadePID

    af = load_airframe("x500")
    env = QuadAttitudeEnv("default", airframe="x500")
    pid = CascadePID.from_env(env, "hand")
    paths = export(pid, "pid_x500", "c", tmp_path, airframe=af)
    header = next(p for p in paths if p.suffix == ".h").read_text()
    assert '#define QA_AIRFRAME "x500"' in header
    assert f"QA_TORQUE_SCALE_ROLL {float(af.params.torque_limits[0]):.9g}f" in header


def test_controllers_take_the_airframes_gains_or_say_how_to_tune_them(tmp_path, monkeypatch):
    import controllers.base as base
    from controllers import CascadePID
    from quad_attitude_env.evaluation import make_policy

    shipped = json.loads(base.TUNED_GAINS_PATH.read_text())
    mine = {**shipped, "airframes": {"x500": {"pid_tuned": {"params": {**shipped["controllers"]["pid_tuned"]["params"],
                                                                         "att_p": [1.0, 2.0, 3.0]}}}}}  # fmt: skip
    path = tmp_path / "gains.json"
    path.write_text(json.dumps(mine))
    monkeypatch.setattr(base, "TUNED_GAINS_PATH", path)
    x500 = make_policy("pid", QuadAttitudeEnv("default", airframe="x500"))
    assert isinstance(x500, CascadePID) and list(x500.params.att_p) == [1.0, 2.0, 3.0]
    paper = make_policy("pid", QuadAttitudeEnv("default"))
    assert list(paper.params.att_p) == list(shipped["controllers"]["pid_tuned"]["params"]["att_p"])
    with pytest.raises(ValueError, match="tune_controllers.py --controller pid --airframe fpv5"):
        make_policy("pid", QuadAttitudeEnv("default", airframe="fpv5"))
    # the paper's PPN-PI gains are model-free: they fly on any airframe
    assert make_policy("ppn_pi", QuadAttitudeEnv("default", airframe="fpv5")) is not None


def test_an_agent_flown_on_another_airframe_warns_naming_both():
    from quad_attitude_env.evaluation.registry import warn_airframe

    class Agent:
        meta = {"env_kwargs": {"scenario": "default", "airframe": "fpv5"}}

    with pytest.warns(UserWarning, match="trained on airframe 'fpv5' and is flown on airframe 'x500'"):
        warn_airframe(Agent(), "mine", QuadAttitudeEnv("default", airframe="x500"))
    with pytest.warns(UserWarning, match="trained on airframe 'paper' and is flown on airframe 'x500'"):
        warn_airframe(type("Old", (), {"meta": {}})(), "old", QuadAttitudeEnv("default", airframe="x500"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warn_airframe(Agent(), "mine", QuadAttitudeEnv("default", airframe="fpv5"))
