"""The plant against known solutions."""

import numpy as np
import pytest

from quad_attitude_env import QuadParams
from quad_attitude_env import dynamics as dyn

P = QuadParams()


def _state(euler=(0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0), rpm=None):
    x = np.empty((1, dyn.STATE_DIM))
    x[:, dyn.QUAT] = dyn.euler_to_quat(np.array([euler], dtype=float))
    x[:, dyn.RATES] = rates
    x[:, dyn.ROTORS] = P.hover_rpm if rpm is None else rpm
    return x


def _hover_cmd():
    return np.full((1, 4), P.hover_rpm)


def _rotation(quat):
    w, x, y, z = quat
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_hover_rotors_give_zero_torque_and_balance_weight():
    n = dyn.mix(np.zeros((1, 3)), P.hover_thrust, P.allocation_inverse, P.rpm_min, P.rpm_max)
    thrust, torque = dyn.rotor_wrench(n, dyn.plant_from_params(P))
    assert thrust[0] == pytest.approx(P.mass * P.gravity, rel=1e-12)
    np.testing.assert_allclose(torque, 0.0, atol=1e-12)
    np.testing.assert_allclose(n, P.hover_rpm, rtol=1e-12)


@pytest.mark.parametrize("frame", ["+", "x"])
def test_torque_free_rotation_conserves_energy_and_momentum(frame):
    """An asymmetric body spinning about no principal axis: energy and world-frame angular momentum stay
    constant (RK4 at 2.5 ms over 2 s: relative drift below 1e-7)."""
    params = QuadParams(frame=frame)
    plant = dyn.plant_from_params(params)._replace(inertia=np.array([[6e-3, 4e-3, 2e-3]]))
    j = plant.inertia[0]
    x = _state(euler=(0.3, -0.2, 1.0), rates=(2.0, -3.0, 5.0), rpm=params.hover_rpm)
    n_cmd = np.full((1, 4), params.hover_rpm)

    def invariants(x):
        w = x[0, dyn.RATES]
        return 0.5 * np.sum(j * w * w), _rotation(x[0, dyn.QUAT]) @ (j * w)

    e0, h0 = invariants(x)
    for _ in range(200):
        x = dyn.rk4_step(x, n_cmd, np.zeros((1, 3)), plant, 0.0025, 4)
    e1, h1 = invariants(x)
    assert e1 == pytest.approx(e0, rel=1e-7)
    np.testing.assert_allclose(h1, h0, rtol=0, atol=1e-7 * np.linalg.norm(h0))
    assert np.linalg.norm(x[0, dyn.QUAT]) == pytest.approx(1.0, abs=1e-12)


def test_quaternion_norm_stays_one_under_fast_tumbling():
    plant = dyn.plant_from_params(P)
    x = _state(rates=(20.0, -15.0, 30.0))
    for _ in range(500):
        x = dyn.rk4_step(x, _hover_cmd(), np.zeros((1, 3)), plant, 0.0025, 1)
        assert abs(np.linalg.norm(x[0, dyn.QUAT]) - 1.0) < 1e-12


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_constant_torque_from_rest_gives_tau_over_j(axis):
    """A torque about one principal axis from rest: ω̇ = τ/J exactly (no gyroscopic coupling), so after
    T seconds ω = τ·T/J and the angle is τ·T²/(2J)."""
    plant = dyn.plant_from_params(P)
    tau = np.zeros((1, 3))
    tau[0, axis] = 0.01
    x = _state()
    dx = dyn.derivative(x, _hover_cmd(), tau, plant)
    j = np.asarray(P.inertia)
    np.testing.assert_allclose(dx[0, dyn.RATES], tau[0] / j, rtol=1e-12, atol=1e-9)
    t_end = 0.1
    for _ in range(40):
        x = dyn.rk4_step(x, _hover_cmd(), tau, plant, t_end / 40, 1)
    np.testing.assert_allclose(x[0, dyn.RATES], tau[0] / j * t_end, rtol=1e-9, atol=1e-9)
    angle = dyn.quat_to_euler(x[:, dyn.QUAT])[0, axis]
    assert angle == pytest.approx(tau[0, axis] / j[axis] * t_end**2 / 2, rel=1e-6)


def test_motor_step_response_reaches_63_percent_at_time_constant():
    plant = dyn.plant_from_params(P)
    x = _state()
    step = 1500.0
    n_cmd = _hover_cmd() + step
    steps = 300
    for _ in range(steps):
        x = dyn.rk4_step(x, n_cmd, np.zeros((1, 3)), plant, P.motor_tau / steps, 1)
    np.testing.assert_allclose(x[0, dyn.ROTORS] - P.hover_rpm, step * (1 - np.exp(-1.0)), rtol=1e-8)


def test_unit_action_on_one_axis_gives_the_torque_limit_and_saturation_is_honoured():
    plant = dyn.plant_from_params(P)
    for axis in range(3):
        cmd = np.zeros((1, 3))
        cmd[0, axis] = P.torque_limits[axis]
        n = dyn.mix(cmd, P.hover_thrust, P.allocation_inverse, P.rpm_min, P.rpm_max)
        _, torque = dyn.rotor_wrench(n, plant)
        np.testing.assert_allclose(torque[0], cmd[0], atol=1e-9)
        assert np.isclose(n, P.rpm_min).any() or np.isclose(n, P.rpm_max).any()
    huge = np.array([[10.0, -10.0, 10.0]])
    n = dyn.mix(huge, P.hover_thrust, P.allocation_inverse, P.rpm_min, P.rpm_max)
    assert np.all(n >= P.rpm_min - 1e-9) and np.all(n <= P.rpm_max + 1e-9)
    _, torque = dyn.rotor_wrench(n, plant)
    assert np.all(np.abs(torque) <= np.abs(huge))


def test_rotor_speeds_never_leave_limits_in_flight():
    plant = dyn.plant_from_params(P)
    x = _state()
    rng = np.random.default_rng(0)
    for _ in range(200):
        n_cmd = dyn.mix(rng.uniform(-3, 3, (1, 3)), P.hover_thrust, P.allocation_inverse, P.rpm_min, P.rpm_max)
        x = dyn.rk4_step(x, n_cmd, np.zeros((1, 3)), plant, 0.0025, 4)
        assert P.rpm_min - 1e-6 <= x[0, dyn.ROTORS].min() and x[0, dyn.ROTORS].max() <= P.rpm_max + 1e-6


def test_passing_through_pitch_90_deg_gives_no_nan():
    plant = dyn.plant_from_params(P)
    x = _state(euler=(0.1, np.deg2rad(85.0), 0.2), rates=(0.0, 2.0, 0.0))
    pitches = []
    for _ in range(100):
        x = dyn.rk4_step(x, _hover_cmd(), np.zeros((1, 3)), plant, 0.0025, 1)
        euler = dyn.quat_to_euler(x[:, dyn.QUAT])
        assert np.all(np.isfinite(euler)) and np.all(np.isfinite(x))
        pitches.append(euler[0, 1])
    assert max(pitches) > np.deg2rad(89.0)  # it got there (and came back over the top)


def test_euler_quaternion_round_trip_and_wrap():
    rng = np.random.default_rng(1)
    euler = np.stack((rng.uniform(-3, 3, 50), rng.uniform(-1.5, 1.5, 50), rng.uniform(-3, 3, 50)), axis=1)
    np.testing.assert_allclose(dyn.quat_to_euler(dyn.euler_to_quat(euler)), euler, atol=1e-10)
    wrapped = dyn.wrap_angle(np.array([np.pi, -np.pi, 3 * np.pi, 0.5, -4.0]))
    np.testing.assert_allclose(wrapped, [np.pi, np.pi, np.pi, 0.5, -4.0 + 2 * np.pi])


def test_euler_rates_map_to_body_rates():
    """Finite-difference check of the kinematic map at a generic attitude."""
    euler = np.array([[0.3, -0.4, 1.2]])
    rates = np.array([[0.5, -0.2, 0.8]])
    body = dyn.euler_rates_to_body_rates(euler, rates)
    plant = dyn.plant_from_params(P)._replace(inertia=np.array([[1e9, 1e9, 1e9]]))  # rates stay put
    x = _state(euler=euler[0], rates=body[0])
    h = 1e-5
    x1 = dyn.rk4_step(x, _hover_cmd(), np.zeros((1, 3)), plant, h, 1)
    fd = (dyn.quat_to_euler(x1[:, dyn.QUAT]) - euler) / h
    np.testing.assert_allclose(fd, rates, atol=1e-4)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"inertia": (-1e-3, 6e-3, 1e-3)}, "Jx"),
        ({"rpm_min": 9000.0}, "rpm_min"),
        ({"motor_tau": 0.0}, "motor_tau"),
        ({"mass": float("nan")}, "mass"),
        ({"frame": "h"}, "frame"),
        ({"inertia": (1e-3, 1e-3)}, "inertia"),
        ({"mass": 10.0}, "hover"),
    ],
)
def test_invalid_params_raise_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        QuadParams(**kwargs)
