"""
The ball-screw drive law (issue 12) against independent truths.

Power balance with rates from finite differences of the IK, the ideal drive τ_m = f/k, the
rotor inertia alone against a finite-difference q̈4, the efficiency branch of a lifted and of
a lowered load, the smooth Coulomb term through ω_m = 0, solve and solve_batch alike, and the
torque_limit rejection.
"""
import math

import numpy as np
import pytest
from rrrp_dynamics.drive import Drive, motor_outputs
from rrrp_dynamics.dynamics import InverseDynamics
from rrrp_dynamics.errors import KinematicsError, SolverError
from rrrp_dynamics.model import default_model_dict, model_from_dict
from rrrp_dynamics.trajectory import (paper_condition, paper_state, PAPER_TIMES,
                                      paper_wrench_on_platform, SinusoidalMotion)
from test_model import DRIVE

HOME = np.array([0.0, 0.0, 0.295])
IDENTITY = np.eye(3)


def drive_model(**changes):
    """Build the paper model with the drive DRIVE (test_model) changed by ``changes``."""
    data = default_model_dict()
    section = {**DRIVE, **changes}
    data['actuator']['drive'] = {k: v for k, v in section.items() if v is not None}
    return model_from_dict(data, '<drive model>')


def motor_rate(times, positions):
    """Central differences of an array of samples at times t−h, t, t+h (axis 0)."""
    h = times[2] - times[1]
    return (positions[2] - positions[0]) / (2 * h), (
        positions[2] - 2 * positions[1] + positions[0]) / h ** 2


def solve_state(dyn, state, wrench=None, gravity=None):
    return dyn.solve(state.position, state.rotation, state.twist, state.accel, wrench, gravity)


def sampled(dyn, state_at, t, h):
    """Results at t − h, t, t + h of a trajectory state_at(t) -> (state, wrench, gravity)."""
    results = []
    for time in (t - h, t, t + h):
        state, wrench, gravity = state_at(time)
        results.append(solve_state(dyn, state, wrench, gravity))
    return results


def paper_state_at(t):
    state = paper_state(t)
    return state, paper_wrench_on_platform(t, state.rotation), np.array([0.0, 0.0, -9.8])


def check_power_balance(drive, results, h):
    """
    Check the motor's power balance at the middle of three results at t − h, t, t + h.

    τ_m·ω_m = f·q̇4/η (or ·η back-driven) + J_m·α_m·ω_m + b_m·ω_m² + τ_c·tanh(ω_m/ω_c)·ω_m,
    with q̇4 and ω_m, α_m from finite differences of q4 and θ_m.
    """
    k = 2 * math.pi * drive.gear_ratio / drive.screw_lead
    mid = results[1]
    q4 = np.array([r.motion.q[:, 3] for r in results])
    angle = np.array([r.motor.angle for r in results])
    np.testing.assert_allclose(angle, k * q4, rtol=1e-15, atol=0)
    q4_rate, _ = motor_rate([0, h, 2 * h], q4)
    omega, alpha = motor_rate([0, h, 2 * h], angle)
    f = mid.actuator_forces
    load_power = f * q4_rate
    efficiency = np.where(load_power >= 0, 1 / drive.efficiency, drive.efficiency)
    expected = (load_power * efficiency + drive.rotor_inertia * alpha * omega
                + drive.viscous_friction * omega ** 2
                + drive.coulomb_friction * np.tanh(omega / drive.coulomb_velocity) * omega)
    power = mid.motor_torques * omega
    # Finite differences of an IK solved to 1e-12 m: rates good to ~1e-7 relative.
    scale = (np.abs(load_power) + np.abs(drive.rotor_inertia * alpha * omega)
             + np.abs(drive.viscous_friction * omega ** 2 + drive.coulomb_friction * omega))
    np.testing.assert_allclose(power, expected, rtol=0, atol=1e-5 * np.max(scale))
    return power


@pytest.mark.parametrize('efficiency', [0.9, 0.6])
def test_power_balance_on_the_paper_trajectory(efficiency):
    drive_changes = {'efficiency': efficiency, 'rotor_inertia': 3.6e-5}
    model = drive_model(**drive_changes)
    dyn = InverseDynamics(model)
    h = 1e-3
    branches = set()
    for t in PAPER_TIMES[1:-1]:
        results = sampled(dyn, paper_state_at, float(t), h)
        check_power_balance(model.drive, results, h)
        mid = results[1]
        branches |= set(np.sign(mid.actuator_forces * mid.motion.qd[:, 3]).tolist())
    assert branches == {-1.0, 1.0}, 'both efficiency branches must be exercised'


@pytest.mark.parametrize('seed', [3, 17, 29])
def test_power_balance_on_random_motions(seed):
    rng = np.random.default_rng(seed)
    motion = SinusoidalMotion.random(rng, frequency_range=(1.0, 3.0))
    wrench = rng.normal(0, 20, 6)
    model = drive_model(efficiency=rng.uniform(0.5, 1.0), rotor_inertia=rng.uniform(0, 1e-4),
                        viscous_friction=rng.uniform(0, 1e-3),
                        coulomb_friction=rng.uniform(0, 0.1),
                        coulomb_velocity=rng.uniform(0.1, 5.0), gear_ratio=rng.uniform(0.5, 3))
    dyn = InverseDynamics(model)
    h = 1e-4              # up to 3 Hz: truncation (2π·3·h)²/6 ≈ 6e-7 relative
    for t in rng.uniform(0, 2, 8):
        results = sampled(dyn, lambda time: (motion.state(time), wrench, None), float(t), h)
        check_power_balance(model.drive, results, h)


def test_ideal_drive_is_force_over_ratio():
    """η = 1, J_m = b_m = τ_c = 0: τ_m = f/k, k = 2π·gear/lead, on solve and solve_batch."""
    model = drive_model(screw_lead=0.004, gear_ratio=2.5, efficiency=1.0, rotor_inertia=0.0,
                        viscous_friction=0.0, coulomb_friction=0.0, torque_constant=0.2)
    k = 2 * math.pi * 2.5 / 0.004
    dyn = InverseDynamics(model)
    states = list(paper_condition(3))
    for _, state, gravity, wrench in states:
        result = solve_state(dyn, state, wrench, gravity)
        np.testing.assert_allclose(result.motor_torques, result.actuator_forces / k, rtol=0,
                                   atol=1e-12)
        np.testing.assert_allclose(result.motor_currents, result.actuator_forces / k / 0.2,
                                   rtol=0, atol=1e-12)
        np.testing.assert_allclose(result.motor.velocity, k * result.motion.qd[:, 3],
                                   rtol=1e-15, atol=0)
    batch = InverseDynamics(model, gravity=[0, 0, -9.8]).solve_batch(
        [s.position for _, s, _, _ in states], [s.rotation for _, s, _, _ in states],
        [s.twist for _, s, _, _ in states], [s.accel for _, s, _, _ in states],
        [w for _, _, _, w in states])
    assert batch.motor_torques.shape == (len(states), 6)
    np.testing.assert_allclose(batch.motor_torques, batch.actuator_forces / k, rtol=0,
                               atol=1e-12)


def test_rotor_inertia_alone_against_finite_differences_of_the_ik():
    """
    Rotor inertia alone (η = 1, no friction): τ_m − f/k = J_m·k·q̈4.

    q̈4 is the second difference of q4 from solve at t − h, t, t + h (f/k is the ideal
    drive, tested above).
    """
    inertia = 5e-5
    model = drive_model(efficiency=1.0, rotor_inertia=inertia, viscous_friction=0.0,
                        coulomb_friction=0.0)
    k = model.drive.ratio
    dyn = InverseDynamics(model)
    motion = SinusoidalMotion.random(np.random.default_rng(5), frequency_range=(1.0, 3.0))
    # h: truncation (ω·h)²/12 against rounding ε·q4/h² (the paper's q̈4 is ~5e-3 m/s²).
    for state_at, h in ((paper_state_at, 1e-3),
                        (lambda time: (motion.state(time), None, None), 2e-4)):
        for t in (0.35, 1.0, 2.2):
            results = sampled(dyn, state_at, t, h)
            q4 = np.array([r.motion.q[:, 3] for r in results])
            _, q4_acceleration = motor_rate([0, h, 2 * h], q4)
            mid = results[1]
            inertia_torque = mid.motor_torques - mid.actuator_forces / k
            np.testing.assert_allclose(inertia_torque, mid.motor.inertia_torque, rtol=0,
                                       atol=1e-15)
            scale = np.max(np.abs(q4_acceleration))
            assert scale > 1e-4
            np.testing.assert_allclose(inertia_torque, inertia * k * q4_acceleration, rtol=0,
                                       atol=1e-5 * inertia * k * scale)


def test_lifted_and_lowered_static_load_pick_their_efficiency():
    """
    Lift and lower a static load: each picks its efficiency.

    The platform moving slowly up (legs lengthen, f > 0 against gravity: the motor lifts the
    load, τ_f = f/(kη)) and down (f > 0, q̇4 < 0: the load back-drives, τ_f = f·η/k).
    """
    eta = 0.8
    model = drive_model(efficiency=eta, rotor_inertia=0.0, viscous_friction=0.0,
                        coulomb_friction=0.0)
    k = model.drive.ratio
    dyn = InverseDynamics(model)
    for speed, factor in ((1e-3, 1 / eta), (-1e-3, eta)):
        result = dyn.solve(HOME, IDENTITY, [0, 0, speed, 0, 0, 0], np.zeros(6))
        f, qd4 = result.actuator_forces, result.motion.qd[:, 3]
        assert np.all(f > 10) and np.all(np.sign(qd4) == np.sign(speed))
        np.testing.assert_allclose(result.motor_torques, f * factor / k, rtol=1e-14)
        # The motor delivers power lifting, takes it back lowering.
        assert np.all(np.sign(result.motor_torques * result.motor.velocity) == np.sign(speed))
    # At rest: the driving branch (f·q̇4 = 0 ≥ 0).
    rest = dyn.solve(HOME, IDENTITY, np.zeros(6), np.zeros(6))
    np.testing.assert_allclose(rest.motor_torques, rest.actuator_forces / (k * eta),
                               rtol=1e-14)


def test_coulomb_smoothing_is_continuous_through_zero_speed():
    """
    Sweep q̇4 through 0 with f = 0: the friction torque is smooth.

    τ_m is continuous (odd, 0 at 0) with slope b_m + τ_c/ω_c in ω_m, and τ_c·sign(ω_m) +
    b_m·ω_m far from 0.
    """
    drive = Drive(**DRIVE)
    k = drive.ratio
    qd4 = np.linspace(-1e-6, 1e-6, 2001)
    out = motor_outputs(drive, np.zeros_like(qd4), np.zeros_like(qd4), qd4, np.zeros_like(qd4))
    assert out.torque[1000] == 0.0
    slope = drive.viscous_friction + drive.coulomb_friction / drive.coulomb_velocity
    assert np.max(np.abs(np.diff(out.torque))) <= 1.0001 * slope * k * (qd4[1] - qd4[0])
    np.testing.assert_allclose(out.torque, -out.torque[::-1], atol=1e-18)
    np.testing.assert_allclose(out.torque[1000:1003], slope * k * qd4[1000:1003],
                               rtol=1e-9)
    fast = motor_outputs(drive, 0.0, 0.0, np.array([-0.1, 0.1]), 0.0)
    np.testing.assert_allclose(fast.friction_torque,
                               drive.coulomb_friction * np.array([-1, 1])
                               + drive.viscous_friction * k * np.array([-0.1, 0.1]),
                               rtol=1e-12)


def test_without_a_drive_there_are_no_motor_outputs():
    dyn = InverseDynamics()
    result = dyn.solve(HOME, IDENTITY, np.zeros(6), np.zeros(6))
    assert result.motor is None and result.motor_torques is None
    assert result.motor_currents is None
    batch = dyn.solve_batch([HOME], [IDENTITY], np.zeros((1, 6)), np.zeros((1, 6)))
    assert batch.motor is None and batch.motor_torques is None
    no_current = InverseDynamics(drive_model(torque_constant=None)).solve(
        HOME, IDENTITY, np.zeros(6), np.zeros(6))
    assert no_current.motor_torques is not None and no_current.motor_currents is None


def test_torque_limit_rejects_a_setpoint_beyond_it():
    """
    Reject a setpoint beyond max_motor_torque (torque_limit), compute one within it.

    The bound needs a drive, and 0 is no bound.
    """
    model = drive_model()
    at_rest = InverseDynamics(model).solve(HOME, IDENTITY, np.zeros(6), np.zeros(6))
    largest = float(np.max(np.abs(at_rest.motor_torques)))
    within = InverseDynamics(model, max_motor_torque=1.01 * largest)
    within.solve(HOME, IDENTITY, np.zeros(6), np.zeros(6))
    beyond = InverseDynamics(model, max_motor_torque=0.99 * largest)
    with pytest.raises(SolverError, match='motor torque .* beyond max_motor_torque') as caught:
        beyond.solve(HOME, IDENTITY, np.zeros(6), np.zeros(6))
    assert caught.value.reason == 'torque_limit'
    with pytest.raises(SolverError) as caught:
        beyond.solve_batch([HOME], [IDENTITY], np.zeros((1, 6)), np.zeros((1, 6)))
    assert caught.value.reason == 'torque_limit'
    assert InverseDynamics(model, max_motor_torque=0).max_motor_torque is None
    with pytest.raises(ValueError, match='no actuator.drive'):
        InverseDynamics(max_motor_torque=1.0)
    with pytest.raises(ValueError, match='max_motor_torque'):
        InverseDynamics(model, max_motor_torque=-1.0)


def test_a_batch_with_a_torque_bound_names_its_first_bad_row():
    """The first bad row's own reason and index: a stroke limit at row 0, the bound at row 2."""
    model = drive_model()
    at_rest = InverseDynamics(model).solve(HOME, IDENTITY, np.zeros(6), np.zeros(6))
    bound = 1.5 * float(np.max(np.abs(at_rest.motor_torques)))
    dyn = InverseDynamics(model, max_motor_torque=bound)
    out_of_stroke = (0.0, 0.0, 0.5)
    with pytest.raises(KinematicsError) as caught:
        dyn.solve_batch([out_of_stroke, HOME], [IDENTITY] * 2, np.zeros((2, 6)),
                        np.zeros((2, 6)))
    assert caught.value.reason == 'stroke_limit' and caught.value.row == 0
    heave = np.zeros((4, 6))
    heave[2:, 2] = 30.0                          # 30 m/s² up from row 2 on: beyond the bound
    with pytest.raises(SolverError) as caught:
        dyn.solve_batch([HOME] * 4, [IDENTITY] * 4, np.zeros((4, 6)), heave)
    assert caught.value.reason == 'torque_limit' and caught.value.row == 2
