"""
The dynamics regressor (InverseDynamics.regressor) against the solver it linearises.

Independent truths: ``solve`` with the ``direct`` solver (scipy's sparse LU of A, the model
with the parameters π) for Y·π + f_0; central finite differences of ``solve`` in each
parameter for each column; the drive law (drive.motor_outputs) for the currents; the
parameters of a model back (inertial_parameters) for the names and the vector.
"""
import dataclasses

import numpy as np
import pytest
from rrrp_dynamics import InverseDynamics
from rrrp_dynamics.drive import Drive, motor_outputs
from rrrp_dynamics.errors import InputError, KinematicsError
from rrrp_dynamics.inertial_parameters import (body_vector, model_with_parameters,
                                               parameter_names, parameter_vector,
                                               physical_problems)
from rrrp_dynamics.model import default_model, leg_friction, LinkInertia
from rrrp_dynamics.system_layout import INPUT, INPUT_SIZE
from scipy.spatial.transform import Rotation

MODEL = default_model()
BODIES = ('L1', 'L2', 'L3', 'L4', 'L5', 'MP')


def random_motion(rng, count):
    """Return solve_batch's arguments of random setpoints about home (inside the stroke)."""
    positions = MODEL.home_position + rng.uniform(-0.004, 0.004, (count, 3))
    quaternions = Rotation.from_rotvec(rng.uniform(-0.03, 0.03, (count, 3))).as_quat()
    twists = rng.normal(0.0, 0.3, (count, 6))
    accels = rng.normal(0.0, 2.0, (count, 6))
    wrenches = rng.normal(0.0, 5.0, (count, 6))
    return positions, quaternions, twists, accels, wrenches


def random_body(rng, link: LinkInertia, full: bool) -> LinkInertia:
    """Return a physically consistent body near a link: mass, centre, inertia perturbed."""
    mass = link.mass * rng.uniform(0.5, 1.5)
    com = link.com + rng.uniform(-0.03, 0.03, 3)
    scale = np.trace(link.inertia) / 2
    a, b, c = rng.uniform(0.2, 1.0, 3) * scale
    moments = np.array([b + c, a + c, a + b])            # the triangle inequality holds
    axes = Rotation.random(random_state=rng).as_matrix() if full else np.eye(3)
    return LinkInertia(mass, com, axes @ np.diag(moments) @ axes.T)


def random_model(rng, full=False, friction=True):
    """Return the paper model with random bodies (diagonal tensors unless full)."""
    links = {name: random_body(rng, MODEL.links[name], full) for name in BODIES}
    changes = {'links': links}
    if friction:
        changes.update(leg_viscous_friction=rng.uniform(0.0, 50.0, 6),
                       leg_coulomb_friction=rng.uniform(0.0, 5.0, 6),
                       leg_coulomb_velocity=rng.uniform(0.005, 0.05, 6))
    return dataclasses.replace(MODEL, **changes)


def forces_of(model, motion, formulation='exact'):
    """Return solve's actuator forces (6N,), the ``direct`` solver, one row at a time."""
    dynamics = InverseDynamics(model, formulation=formulation, solver='direct')
    return dynamics.solve_batch(*motion).actuator_forces.ravel()


def assert_close(predicted, forces, tolerance):
    scale = np.maximum(np.abs(forces), 1.0)
    error = np.max(np.abs(predicted - forces) / scale)
    assert error <= tolerance, error


@pytest.mark.parametrize('formulation', ['exact', 'paper'])
@pytest.mark.parametrize('params', [('payload',), ('links',), ('friction',),
                                    ('links', 'payload', 'friction')])
def test_y_pi_plus_f0_is_solve(formulation, params):
    """Physically consistent random bodies (full tensors) and friction, random motions."""
    rng = np.random.default_rng(len(formulation) * 7 + len(params))
    model = random_model(rng, full=True)
    motion = random_motion(rng, 40)
    regressor = InverseDynamics(model, formulation=formulation).regressor(motion, params)
    assert regressor.matrix.shape == (240, len(parameter_names(params)))
    assert regressor.names == parameter_names(params) and regressor.measured == 'force'
    pi = parameter_vector(model, params)
    assert physical_problems(params, pi) == []
    assert_close(regressor.predict(pi), forces_of(model, motion, formulation), 1e-10)
    # another π: the regressor of a model does not depend on the chosen bodies' values
    other = random_model(rng, full=True)
    other = model_with_parameters(model, params, parameter_vector(other, params))
    assert_close(regressor.predict(parameter_vector(other, params)),
                 forces_of(other, motion, formulation), 1e-10)


def test_f0_is_the_forces_of_the_rest():
    """f_0 of all bodies is the applied wrench's alone (gravity off); of none, solve's."""
    rng = np.random.default_rng(3)
    motion = random_motion(rng, 20)
    dynamics = InverseDynamics(MODEL)
    everything = dynamics.regressor(motion, ('payload', 'links', 'friction'))
    weightless = dataclasses.replace(MODEL, links={
        name: LinkInertia(1e-300, np.zeros(3), np.zeros((3, 3))) for name in BODIES})
    assert_close(everything.offset, forces_of(weightless, motion), 1e-10)
    links = dynamics.regressor(motion, ('links',))       # f_0 holds the payload's forces
    both = dynamics.regressor(motion, ('payload', 'links'))
    assert_close(links.offset, both.offset + both.matrix[:, :10]
                 @ parameter_vector(MODEL, ('payload',)), 1e-12)


def test_friction_columns():
    rng = np.random.default_rng(4)
    model = random_model(rng)
    motion = random_motion(rng, 30)
    with_friction = InverseDynamics(model).regressor(motion, ('payload', 'friction'))
    without = InverseDynamics(model).regressor(motion, ('payload',))
    qd4 = InverseDynamics(model).solve_batch(*motion).qd[:, :, 3]
    friction = leg_friction(model, qd4).ravel()
    pi = parameter_vector(model, ('friction',))
    assert with_friction.names[10:] == tuple(f'leg{j}.Fv' for j in range(1, 7)) + tuple(
        f'leg{j}.Fc' for j in range(1, 7))
    assert np.allclose(with_friction.matrix[:, 10:] @ pi, friction, rtol=0, atol=1e-12)
    assert np.allclose(without.offset - with_friction.offset, friction, rtol=0, atol=1e-12)
    rows = with_friction.matrix[:, 10:].reshape(30, 6, 12)
    for leg in range(6):                 # a leg's friction moves its own force alone
        others = [k for k in range(12) if k % 6 != leg]
        assert not np.any(rows[:, leg, others])


def _central_difference(model, params, index, motion, step, formulation):
    values = parameter_vector(model, params)
    plus, minus = values.copy(), values.copy()
    plus[index] += step
    minus[index] -= step
    return (forces_of(model_with_parameters(model, params, plus), motion, formulation)
            - forces_of(model_with_parameters(model, params, minus), motion, formulation)
            ) / (2 * step)


@pytest.mark.parametrize('formulation', ['exact', 'paper'])
def test_each_column_is_a_central_difference_of_solve(formulation):
    """Every parameter of payload, links and friction, about a model with full tensors."""
    rng = np.random.default_rng(5)
    model = random_model(rng, full=True)
    motion = random_motion(rng, 3)
    params = ('payload', 'links', 'friction')
    regressor = InverseDynamics(model, formulation=formulation).regressor(motion, params)
    values = parameter_vector(model, params)
    for index, name in enumerate(regressor.names):
        # steps of 1e-3 of the body's mass (times 1 m, 1 m² for moments), of 1e-3 of F
        mass = values[index - index % 10] if index < 60 else 1.0
        step = 1e-3 * (mass if name.split('.')[1] in ('m', 'mx', 'my', 'mz', 'Fv', 'Fc')
                       else mass * 1e-3)
        column = regressor.matrix[:, index]
        difference = _central_difference(model, params, index, motion, step, formulation)
        scale = max(np.abs(column).max(), 1.0)
        assert np.max(np.abs(difference - column)) <= 1e-6 * scale, name


def test_the_table_and_the_arguments_give_one_regressor():
    rng = np.random.default_rng(6)
    motion = random_motion(rng, 10)
    table = np.zeros((10, INPUT_SIZE))
    for name, value in zip(('position', 'quaternion', 'twist', 'acceleration', 'wrench'),
                           motion):
        table[:, INPUT[name]] = value
    table[:, INPUT['gravity']] = MODEL.gravity
    dynamics = InverseDynamics(MODEL)
    by_table = dynamics.regressor(table, ('links',))
    by_arguments = dynamics.regressor(motion, ('links',))
    matrices = Rotation.from_quat(motion[1]).as_matrix()
    by_matrices = dynamics.regressor((motion[0], matrices) + motion[2:], ('links',))
    assert np.array_equal(by_table.matrix, by_arguments.matrix)
    assert np.allclose(by_matrices.matrix, by_arguments.matrix, rtol=0, atol=1e-9)
    assert np.allclose(by_table.offset, by_arguments.offset, rtol=0, atol=1e-12)


def test_threads_do_not_change_the_regressor():
    rng = np.random.default_rng(7)
    motion = random_motion(rng, 600)
    dynamics = InverseDynamics(MODEL)
    one = dynamics.regressor(motion, ('payload', 'links'), threads=1)
    two = dynamics.regressor(motion, ('payload', 'links'), threads=2)
    assert np.allclose(one.matrix, two.matrix, rtol=0, atol=1e-9)
    assert np.allclose(one.offset, two.offset, rtol=0, atol=1e-9)


DRIVE = Drive(screw_lead=0.005, gear_ratio=1.0, efficiency=0.9, rotor_inertia=2e-5,
              viscous_friction=1e-4, coulomb_friction=0.02, coulomb_velocity=1.0,
              torque_constant=0.1)


def test_drive_currents_are_the_drive_law():
    rng = np.random.default_rng(8)
    model = dataclasses.replace(random_model(rng), drive=DRIVE)
    motion = random_motion(rng, 30)
    params = ('payload', 'drive')
    regressor = InverseDynamics(model).regressor(motion, params)
    assert regressor.measured == 'current'
    assert regressor.names[-3:] == ('drive.Jm', 'drive.bm', 'drive.tau_c')
    result = InverseDynamics(model, solver='direct').solve_batch(*motion)
    forces, qd4 = result.actuator_forces, result.qd[:, :, 3]
    currents = result.motor_currents
    assert np.allclose(currents, motor_outputs(DRIVE, forces, result.q[:, :, 3], qd4,
                                               result.qdd[:, :, 3]).current, rtol=1e-14)
    predicted = regressor.predict(parameter_vector(model, params))
    assert np.max(np.abs(predicted - currents.ravel())) <= 1e-10 * max(
        np.abs(currents).max(), 1.0)
    assert np.array_equal(regressor.driving, (forces * qd4 >= 0).ravel())
    flipped = InverseDynamics(model).regressor(motion, params, forces=-forces)
    standing = (qd4 == 0).ravel()
    assert np.array_equal(flipped.driving, ~regressor.driving | standing)


def test_parameters_of_a_model_and_back():
    rng = np.random.default_rng(9)
    model = random_model(rng, full=True)
    params = ('payload', 'links', 'friction')
    values = parameter_vector(model, params)
    back = model_with_parameters(MODEL, params, values)
    for name in BODIES:
        assert np.isclose(back.links[name].mass, model.links[name].mass, rtol=1e-14)
        assert np.allclose(back.links[name].com, model.links[name].com, rtol=0, atol=1e-15)
        assert np.allclose(back.links[name].inertia, model.links[name].inertia, rtol=0,
                           atol=1e-15)
    assert np.array_equal(back.leg_coulomb_friction, model.leg_coulomb_friction)
    link = MODEL.links['L3']                       # I_O by the parallel axis theorem
    c = link.com
    assert np.allclose(body_vector(link)[4:7], np.diagonal(link.inertia) + link.mass * (
        c @ c - c * c), rtol=1e-14)
    assert physical_problems(params, values) == []


def test_physical_problems_name_the_body():
    params = ('payload', 'links', 'friction')
    values = parameter_vector(MODEL, params)
    names = parameter_names(params)
    bad = values.copy()
    bad[names.index('L2.m')] = -1.0
    bad[names.index('MP.Izz')] = -1.0
    bad[names.index('L4.Ixx')] = 10.0                  # breaks the triangle inequality
    bad[names.index('leg3.Fc')] = -0.5
    problems = physical_problems(params, bad)
    assert len(problems) == 4, problems
    assert problems[0].startswith('MP: inertia about the centre of mass not positive')
    assert problems[1].startswith('L2: mass')
    assert problems[2].startswith('L4: triangle inequality')
    assert problems[3].startswith('leg3.Fc = -0.5 < 0')


def test_bad_input_is_a_clear_error():
    dynamics = InverseDynamics(MODEL)
    motion = random_motion(np.random.default_rng(10), 5)
    with pytest.raises(ValueError, match="unknown parameter set 'payloads'"):
        dynamics.regressor(motion, ('payloads',))
    with pytest.raises(ValueError, match="'links' given twice"):
        dynamics.regressor(motion, 'links,links')
    with pytest.raises(ValueError, match='no parameter set'):
        dynamics.regressor(motion, ())
    with pytest.raises(InputError, match=rf'\(N, {INPUT_SIZE}\) input table'):
        dynamics.regressor(np.zeros((5, 7)), ('payload',))
    with pytest.raises(InputError, match=r'twist must have shape \(5, 6\)'):
        dynamics.regressor((motion[0], motion[1], np.zeros((4, 6)), motion[3]), ('payload',))
    with pytest.raises(ValueError, match='needs a drive'):
        dynamics.regressor(motion, ('drive',))
    driven = InverseDynamics(dataclasses.replace(MODEL, drive=DRIVE))
    with pytest.raises(InputError, match=r'forces must have shape \(5, 6\)'):
        driven.regressor(motion, ('payload', 'drive'), forces=np.zeros(5))
    broken = (motion[0], motion[1], motion[2].copy(), motion[3])
    broken[2][3, 4] = np.nan
    with pytest.raises(InputError, match='twist has a non-finite value') as caught:
        dynamics.regressor(broken, ('links',))
    assert caught.value.row == 3
    far = (motion[0] + [0.0, 0.0, 0.05],) + motion[1:]
    with pytest.raises(KinematicsError, match='stroke') as caught:
        dynamics.regressor(far, ('links',))
    assert caught.value.row == 0
    with pytest.raises(ValueError, match=r'50 parameter values expected for links, got '
                                         r'shape \(30,\)'):
        model_with_parameters(MODEL, ('links',), np.zeros(30))
