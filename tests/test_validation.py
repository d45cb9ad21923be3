"""Every field of every config is type- and range-checked before any work, naming the field, for ``gym.make``
and the scripts alike."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from script_runs import run_script

import quad_attitude_env  # noqa: F401  (registers QuadAttitude-v0)
from quad_attitude_env.scenarios import make_scenario

CUSTOM = {"kind": "custom", "time": [0.0, 1.0]}

REFUSED = [
    # a bool is not a number, a string is not a bool, a numeric string is not a number
    ({"disturbances": {"latency": {"actuation_s": True}}}, "disturbances.latency.actuation_s"),
    ({"disturbances": {"gust": {"enabled": "no"}}}, "disturbances.gust.enabled"),
    ({"disturbances": {"sensor_noise": {"enabled": 0}}}, "disturbances.sensor_noise.enabled"),
    ({"control_hz": "abc"}, "control_hz"),
    ({"episode_seconds": "10"}, "episode_seconds"),
    ({"substeps": True}, "substeps"),
    ({"substeps": 2.5}, "substeps"),
    ({"max_tilt_deg": "60"}, "max_tilt_deg"),
    ({"reward": {"alive": True}}, "reward.alive"),
    ({"params": {"frame": 4}}, "params.frame"),
    ({"params": {"mass": None}}, "params.mass"),
    ({"reference": {"components": "3"}}, "reference.components"),
    ({"reference": {**CUSTOM, "time": ["a", "b"], "angles": [[0, 0, 0], [0, 0, 0]]}}, "reference.time"),
    ({"reference": {"kind": 7}}, "reference.kind"),
    ({"initial": {"angle_offset_deg": [1, 2]}}, "initial.angle_offset_deg"),
    # shapes
    ({"disturbances": {"gust": {"std": "x"}}}, "disturbances.gust.std"),
    ({"disturbances": {"gust": {"std": [0.01, 0.01]}}}, "disturbances.gust.std"),
    ({"disturbances": {"sinusoid_noise": {"amplitude": [0.01] * 4}}}, "disturbances.sinusoid_noise.amplitude"),
    ({"disturbances": {"rotor_failure": {"effectiveness": 0.7}}}, "disturbances.rotor_failure.effectiveness"),
    # physical ranges
    ({"disturbances": {"latency": {"actuation_s": 100.0}}}, "disturbances.latency.actuation_s"),
    ({"disturbances": {"latency": {"sensing_s": [0.0, 11.0]}}}, "disturbances.latency.sensing_s"),
    ({"reference": {**CUSTOM, "angles": [[1e300, 0, 0], [0, 0, 0]]}}, "reference.angles"),
    ({"reference": {**CUSTOM, "angles": [[0, 0, 0], [0, 0, 1e300]]}}, "reference.angles"),
    ({"reference": {"amplitude_deg": [70.0, 15.0, 30.0]}}, "reference.amplitude_deg"),
    ({"reference": {"kind": "chirp", "chirp_hz": [0.1, 1e6]}}, "reference.chirp_hz"),
    ({"reference": {"kind": "random", "frequency_hz": [0.1, 60.0]}}, "reference.frequency_hz"),
    ({"control_hz": 0.15}, "control_hz"),
    ({"control_hz": 20, "substeps": 1}, "control_hz"),
    ({"episode_seconds": 0.006}, "episode_seconds"),
    ({"initial": {"kind": "fixed", "rates": [0.0, 0.0, 100.0]}}, "initial.rates"),
    ({"initial": {"kind": "fixed", "angles_deg": [70.0, 0.0, 0.0]}}, "initial.angles_deg"),
    ({"initial": {"rate_range": 40.0}}, "initial.rate_range"),
]


@pytest.mark.parametrize("kwargs, field", REFUSED)
def test_nonsense_is_refused_naming_the_field(kwargs, field):
    with pytest.raises(ValueError) as err:
        gym.make("QuadAttitude-v0", **kwargs)
    assert field in str(err.value), str(err.value)


def test_sensible_values_of_every_kind_are_accepted():
    scenario = make_scenario(
        "default",
        control_hz=np.float64(200.0),
        substeps=np.int64(2),
        episode_seconds=1,
        reference={**CUSTOM, "angles": np.zeros((2, 3))},
        disturbances={"gust": {"std": np.array([0.01, 0.02, 0.0]), "enabled": np.True_},
                      "latency": {"actuation_s": 0.004, "sensing_s": [0.0, 0.01]}},
        initial={"rates": [0.1, 0.2, 0.3]},
    )  # fmt: skip
    assert scenario.n_steps == 200 and scenario.disturbances.gust.enabled
    gym.make("QuadAttitude-v0", scenario="seed_ideal").reset(seed=0)
    gym.make("QuadAttitude-v0", scenario="train").reset(seed=0)


def test_the_evaluate_script_refuses_a_bad_gust_std_before_any_work(tmp_path):
    for std in ('"x"', "[0.01, 0.01]"):
        out = tmp_path / "out"
        proc = run_script("evaluate.py", "--policies", "zero", "--episodes", "1", "--out", str(out),
                          "--disturbances", f'{{"gust": {{"std": {std}}}}}')  # fmt: skip
        assert proc.returncode == 2 and proc.stdout == "", proc.stderr
        assert proc.stderr.startswith("evaluate.py: error: disturbances.gust.std must be")
        assert proc.stderr.count("\n") == 1
        assert not out.exists()  # no empty --out left behind


def test_the_training_script_checks_env_kwargs_before_any_work(tmp_path):
    out = tmp_path / "run"
    proc = run_script("train_ppo.py", "--env-kwargs", '{"control_hz": "abc"}', "--out", str(out))
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert "--env-kwargs: control_hz must be a finite number, got 'abc'" in proc.stderr
    assert not out.exists()
