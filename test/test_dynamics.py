"""
Inverse dynamics against independent truths.

The spec's home value, the virtual-power reference (test/reference_dynamics.py), power
balance, the closed-form Stewart platform, the other solver and the other formulation.
"""
from numba import njit
import numpy as np
import pytest
import reference_dynamics as ref
from rrrp_dynamics import newton_euler
from rrrp_dynamics.dynamics import InverseDynamics, JOINT_NUMBERS
from rrrp_dynamics.errors import InputError, KinematicsError, SolverError
from rrrp_dynamics.model import default_model_dict, leg_friction, model_from_dict
from rrrp_dynamics.rotation import rpy_to_matrix
from rrrp_dynamics.trajectory import (paper_condition, paper_state, PAPER_TIMES,
                                      SinusoidalMotion)
import scipy.sparse.linalg as spla

HOME = [0.0, 0.0, 0.295]
ZERO = np.zeros(6)


def model_with(edit):
    data = default_model_dict()
    edit(data)
    return model_from_dict(data)


def reference_forces(state, wrench, gravity, params=None):
    return ref.reference_actuator_forces(params or ref.spec_parameters(), state.position,
                                         state.rotation, state.twist[:3], state.twist[3:],
                                         state.accel[:3], state.accel[3:], wrench, gravity)


def assert_forces_close(actual, expected, rel):
    """|Δf| ≤ rel · max|f| + 1e-9 N, as the acceptance bound (with rel = 1e-6) has it."""
    bound = rel * np.max(np.abs(expected)) + 1e-9
    error = np.max(np.abs(actual - expected))
    assert error <= bound, f'max |Δf| = {error:.3g} N > {bound:.3g} N'


@pytest.mark.parametrize('formulation', ['exact', 'paper'])
@pytest.mark.parametrize('solver', ['gmres', 'direct'])
def test_standing_still_at_home_under_gravity(formulation, solver):
    result = InverseDynamics(formulation=formulation, solver=solver).solve(
        HOME, [0, 0, 0, 1], ZERO, ZERO)
    np.testing.assert_allclose(result.actuator_forces, 16.99994, atol=5e-6)   # spec §5
    assert result.residual <= 1e-10


def test_applied_force_sign_at_home():
    """A downward push ON the platform of 6 N adds 1/u_z N to every (symmetric) leg."""
    dyn = InverseDynamics(solver='direct')
    base = dyn.solve(HOME, [0, 0, 0, 1], ZERO, ZERO).actuator_forces
    pushed = dyn.solve(HOME, [0, 0, 0, 1], ZERO, ZERO, [0, 0, -6.0, 0, 0, 0]).actuator_forces
    u_z = (0.295 - 0.026 - 0.027) / 0.259669637
    np.testing.assert_allclose(pushed - base, 1 / u_z, atol=1e-7)


@pytest.mark.parametrize('condition', [1, 2, 3])
def test_paper_conditions_against_the_virtual_power_reference(condition):
    times = [0.0, 0.7, 1.5, 2.3, 3.0]
    dyn = {s: InverseDynamics(solver=s) for s in ('gmres', 'direct')}
    for t, state, gravity, wrench in paper_condition(condition, times):
        expected = reference_forces(state, wrench, gravity)
        for solver in dyn.values():
            result = solver.solve(state.position, state.rotation, state.twist, state.accel,
                                  wrench, gravity)
            # The reference is accurate to ~1e-11 of max|f|; condition 1 has |f| < 0.08 N.
            assert_forces_close(result.actuator_forces, expected, 1e-8)


TILTED = np.array([1.2, -0.8, -9.65])


@pytest.mark.parametrize('seed,gravity,loaded', [
    (11, (0, 0, -9.8), False), (12, (0, 0, 0), False), (13, tuple(TILTED), True),
    (14, (0, 0, -9.8), True), (15, (0, 0, 0), True)])
def test_unseen_smooth_motions_against_the_virtual_power_reference(seed, gravity, loaded):
    rng = np.random.default_rng(seed)
    motion = SinusoidalMotion.random(rng)
    wrench = rng.uniform(-20, 20, 6) * [1, 1, 1, 0.1, 0.1, 0.1] if loaded else ZERO
    dyn = InverseDynamics(gravity=gravity)
    for t in rng.uniform(0, 3, 3):
        state = motion.state(t)
        result = dyn.solve(state.position, state.rotation, state.twist, state.accel, wrench)
        assert_forces_close(result.actuator_forces,
                            reference_forces(state, wrench, np.array(gravity, float)), 1e-8)


def _power_terms(dyn, result, state, wrench, gravity):
    """
    Return (power into the bodies, rate of kinetic energy) of every body.

    The power of the actuators less that lost in the legs' friction, of gravity and of the
    applied wrench.  The friction power is the one Python formula's (model.leg_friction).
    """
    motion = result.motion
    model = dyn.model
    qd4 = motion.qd[:, 3]
    supplied = float(np.sum((result.actuator_forces - leg_friction(model, qd4)) * qd4))
    kinetic_rate = 0.0
    for i, name in enumerate(('L1', 'L2', 'L3', 'L4', 'L5')):
        link = model.links[name]
        v_c, a_c = motion.com_velocity[:, i], motion.com_acceleration[:, i]
        w, wd, rot = motion.omega[:, i], motion.omega_dot[:, i], motion.rotation[:, i]
        inertia = rot @ link.inertia @ np.swapaxes(rot, 1, 2)
        supplied += link.mass * float(np.sum(v_c @ gravity))
        kinetic_rate += link.mass * float(np.sum(a_c * v_c))
        kinetic_rate += float(np.sum(w * (inertia @ wd[..., None])[..., 0]))
    mp = model.links['MP']
    v, w, a, alpha = state.twist[:3], state.twist[3:], state.accel[:3], state.accel[3:]
    c = state.rotation @ mp.com
    v_c = v + np.cross(w, c)
    a_c = a + np.cross(alpha, c) + np.cross(w, np.cross(w, c))
    inertia = state.rotation @ mp.inertia @ state.rotation.T
    supplied += mp.mass * v_c @ gravity + wrench[:3] @ v + wrench[3:] @ w
    kinetic_rate += mp.mass * a_c @ v_c + w @ inertia @ alpha
    return supplied, kinetic_rate


def random_tensor(rng, scale, slender=False):
    """
    Return a random rigid body's inertia matrix: R diag(principal) Rᵀ, R a random rotation.

    Principal moments of the size ``scale``, obeying the triangle inequality; ``slender``:
    diag(a, a, 0), a thin rod along z (no moment about z, ω × Iω without a z component).
    """
    if slender:
        return np.diag([scale * rng.uniform(0.5, 1.0)] * 2 + [0.0])
    rotation = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    a, b = rng.uniform(0.4, 1.0, 2) * scale
    principal = [a, b, rng.uniform(abs(a - b), a + b)]
    return rotation @ np.diag(principal) @ rotation.T


def elements(matrix):
    """[Ixx, Iyy, Izz, Ixy, Ixz, Iyz] of a matrix (the model file's order)."""
    return [float(matrix[i, j]) for i, j in ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))]


FRICTION = {'leg_viscous_friction': [10.0, 25.0, 0.0, 40.0, 5.0, 60.0],
            'leg_coulomb_friction': [2.0, 0.0, 3.5, 1.0, 4.0, 0.5],
            'leg_coulomb_velocity': [0.005, 0.001, 0.002, 0.01, 0.003, 0.004]}


def random_full_model(seed, friction=None, paper=False):
    """
    Return (model, the reference's parameters) with a random full tensor on every body.

    ``paper``: L3 a thin rod diag(a, a, 0) with its centre of mass on its axis, where the
    paper formulation (no axial moment balance of L3) is exact: L3's moment then has no
    component along its axis.
    ``friction``: the actuator section's leg friction keys.
    """
    rng = np.random.default_rng(seed)
    data, params = default_model_dict(), ref.spec_parameters()
    for name, link in data['links'].items():
        matrix = random_tensor(rng, np.mean(link['inertia']), slender=paper and name == 'L3')
        link['inertia'] = params['links'][name]['inertia'] = elements(matrix)
        shift = rng.uniform(-0.01, 0.01, 3) * ([0, 0, 1] if paper and name == 'L3' else 1)
        link['com'] = params['links'][name]['com'] = [
            float(x) for x in np.asarray(link['com']) + shift]
    data['actuator'].update(friction or {})
    params.update(friction or {})
    return model_from_dict(data, f'random {seed}'), params


@pytest.mark.parametrize('formulation', ['exact', 'paper'])
@pytest.mark.parametrize('seed', [61, 62])
def test_full_tensors_against_the_virtual_power_reference(seed, formulation):
    """
    A random full tensor (and centre of mass) on every body, with the leg friction.

    For the paper formulation L3 is a thin rod (random_full_model), the others full.
    """
    model, params = random_full_model(seed, FRICTION, paper=formulation == 'paper')
    assert all(np.count_nonzero(link.inertia - np.diag(np.diagonal(link.inertia)))
               for name, link in model.links.items() if formulation == 'exact' or name != 'L3')
    rng = np.random.default_rng(seed + 100)
    motion = SinusoidalMotion.random(rng, frequency_range=(1.0, 3.0))
    wrench = rng.uniform(-20, 20, 6) * [1, 1, 1, 0.1, 0.1, 0.1]
    gravity = np.array([0.5, -0.3, -9.8])
    for solver in ('gmres', 'direct'):
        dyn = InverseDynamics(model, formulation=formulation, solver=solver, gravity=gravity)
        for t in (0.4, 1.9):
            state = motion.state(t)
            result = dyn.solve(state.position, state.rotation, state.twist, state.accel,
                               wrench)
            assert_forces_close(result.actuator_forces,
                                reference_forces(state, wrench, gravity, params), 1e-8)


def test_full_tensors_change_the_forces_as_the_reference_does():
    """The off-diagonal elements matter: the diagonal alone is off by far more."""
    model, params = random_full_model(63)
    diagonal = ref.copy.deepcopy(params)
    for link in diagonal['links'].values():
        link['inertia'] = link['inertia'][:3]
    state = SinusoidalMotion.random(np.random.default_rng(5), frequency_range=(2.0, 3.0)
                                    ).state(0.7)
    gravity = np.array([0.0, 0.0, -9.8])
    forces = InverseDynamics(model).solve(state.position, state.rotation, state.twist,
                                          state.accel).actuator_forces
    full = reference_forces(state, ZERO, gravity, params)
    assert_forces_close(forces, full, 1e-8)
    assert np.max(np.abs(full - reference_forces(state, ZERO, gravity, diagonal))) > 1e3 * (
        1e-8 * np.max(np.abs(full)) + 1e-9)


@pytest.mark.parametrize('solver', ['gmres', 'direct', 'block'])
@pytest.mark.parametrize('seed', [21, 22, 23])
@pytest.mark.parametrize('full', [False, True], ids=['paper model', 'full tensors, friction'])
def test_power_balance(seed, solver, full):
    """
    Ideal joints do no work: actuator + gravity + external power = dT/dt (exact model).

    With full tensors and the leg friction, the actuators' power less the friction's.
    """
    rng = np.random.default_rng(seed)
    motion = SinusoidalMotion.random(rng, frequency_range=(1.0, 3.0))
    wrench = rng.uniform(-20, 20, 6) * [1, 1, 1, 0.1, 0.1, 0.1]
    gravity = np.array([0.5, -0.3, -9.8])
    model = random_full_model(seed, FRICTION)[0] if full else None
    dyn = InverseDynamics(model, gravity=gravity, solver=solver)
    for t in rng.uniform(0, 3, 4):
        state = motion.state(t)
        result = dyn.solve(state.position, state.rotation, state.twist, state.accel, wrench)
        supplied, kinetic_rate = _power_terms(dyn, result, state, wrench, gravity)
        scale = np.sum(np.abs(result.actuator_forces * result.motion.qd[:, 3])) + abs(kinetic_rate)
        assert abs(supplied - kinetic_rate) <= 1e-10 * scale, (supplied, kinetic_rate)
        if full:      # the friction's power is there: without it the balance fails
            lost = float(np.sum(leg_friction(dyn.model, result.motion.qd[:, 3])
                                * result.motion.qd[:, 3]))
            assert lost > 1e4 * 1e-10 * scale


def test_power_balance_fails_for_the_paper_formulation():
    """
    The paper's system neglects L3's axial inertia: its power balance is off.

    The paper's system neglects L3's axial inertia: its power balance is off (sanity check
    that the balance above can fail).
    """
    motion = SinusoidalMotion.random(np.random.default_rng(21), frequency_range=(1.0, 3.0))
    state = motion.state(0.4)
    gravity = np.array([0.0, 0.0, -9.8])
    dyn = InverseDynamics(formulation='paper')
    result = dyn.solve(state.position, state.rotation, state.twist, state.accel)
    supplied, kinetic_rate = _power_terms(dyn, result, state, ZERO, gravity)
    assert abs(supplied - kinetic_rate) > 1e-6


def stewart_closed_form(model, state, wrench, gravity):
    """
    Actuator forces of a Stewart platform with massless legs and point joints.

    Massless legs with point joints: Σ f_j s_j = m(a_C − g) − F, Σ f_j r_j × s_j =
    Iα + ω × Iω + c × m(a_C − g) − M (about O_P): f = J⁻ᵀ·w.
    """
    p, rot = state.position, state.rotation
    w, a, alpha = state.twist[3:], state.accel[:3], state.accel[3:]
    r = model.platform_points @ rot.T                          # O_P → O_Pj, in B
    legs = p + r - model.base_points
    s = legs / np.linalg.norm(legs, axis=1, keepdims=True)
    mp = model.links['MP']
    c = rot @ mp.com
    a_c = a + np.cross(alpha, c) + np.cross(w, np.cross(w, c))
    inertia = rot @ mp.inertia @ rot.T
    newton = mp.mass * (a_c - gravity) - wrench[:3]
    euler = inertia @ alpha + np.cross(w, inertia @ w) + np.cross(c, mp.mass * (a_c - gravity))
    jacobian_t = np.vstack([s.T, np.cross(r, s).T])          # 6 × 6
    return np.linalg.solve(jacobian_t, np.concatenate([newton, euler - wrench[3:]]))


@pytest.mark.parametrize('formulation', ['exact', 'paper'])
@pytest.mark.parametrize('solver', ['gmres', 'direct', 'block'])
def test_stewart_special_case_matches_the_closed_form(solver, formulation):
    def stewart(d):
        d['joints'].update(base_offset=0.0, platform_offset=0.0)
        for name in ('L1', 'L2', 'L3', 'L4', 'L5'):
            d['links'][name].update(mass=1e-12, inertia=[0.0, 0.0, 0.0])
    model = model_with(stewart)
    rng = np.random.default_rng(5)
    motion = SinusoidalMotion.random(rng, frequency_range=(1.0, 3.0))
    wrench = rng.uniform(-20, 20, 6) * [1, 1, 1, 0.1, 0.1, 0.1]
    gravity = np.array([0.0, 0.0, -9.8])
    dyn = InverseDynamics(model, solver=solver, formulation=formulation)
    for t in (0.1, 0.9, 2.2):
        state = motion.state(t)
        result = dyn.solve(state.position, state.rotation, state.twist, state.accel, wrench)
        # The legs' 1e-12 kg give at most ~1e-10 N.
        assert_forces_close(result.actuator_forces,
                            stewart_closed_form(model, state, wrench, gravity), 1e-10)


@pytest.mark.parametrize('formulation', ['exact', 'paper'])
def test_gmres_equals_direct_along_a_stream(formulation):
    gmres = InverseDynamics(formulation=formulation, solver='gmres')
    direct = InverseDynamics(formulation=formulation, solver='direct')
    iterations = []
    for t in np.arange(0, 3, 0.01):                      # warm starts in use, as in streaming
        state = paper_state(t)
        wrench = np.array([3 * np.sin(t), 0, -5, 0.1, 0, 0])
        a = gmres.solve(state.position, state.rotation, state.twist, state.accel, wrench)
        b = direct.solve(state.position, state.rotation, state.twist, state.accel, wrench)
        np.testing.assert_allclose(a.actuator_forces, b.actuator_forces, rtol=0, atol=1e-10)
        np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-9 * np.max(np.abs(b.x)))
        iterations.append(a.solver_iterations)
    assert max(iterations) <= 20


def test_exact_and_paper_formulations():
    zero_izz = model_with(lambda d: d['links']['L3'].update(inertia=[8.8e-4, 8.8e-4, 0.0]))
    largest = {}
    for name, model in (('default', None), ('L3 Izz = 0', zero_izz)):
        exact = InverseDynamics(model, formulation='exact', solver='direct')
        paper = InverseDynamics(model, formulation='paper', solver='direct')
        differences = []
        for _, state, gravity, wrench in paper_condition(3):
            a = exact.solve(state.position, state.rotation, state.twist, state.accel, wrench,
                            gravity)
            b = paper.solve(state.position, state.rotation, state.twist, state.accel, wrench,
                            gravity)
            differences.append(np.max(np.abs(a.actuator_forces - b.actuator_forces)))
        largest[name] = max(differences)
    assert largest['L3 Izz = 0'] <= 1e-11                     # the same physics
    assert 3e-5 <= largest['default'] <= 1e-4                 # spec §5: about 5e-5 N
    assert InverseDynamics(formulation='exact').size == 156
    assert InverseDynamics(formulation='paper').size == 150


def test_zero_izz_model_paper_formulation_against_the_reference():
    zero_izz = model_with(lambda d: d['links']['L3'].update(inertia=[8.8e-4, 8.8e-4, 0.0]))
    params = ref.spec_parameters()
    params['links']['L3']['inertia'] = [8.8e-4, 8.8e-4, 0.0]
    motion = SinusoidalMotion.random(np.random.default_rng(31), frequency_range=(1.5, 3.0))
    gravity = np.array([0.0, 0.0, -9.8])
    for formulation in ('paper', 'exact'):
        state = motion.state(1.1)
        result = InverseDynamics(zero_izz, formulation=formulation).solve(
            state.position, state.rotation, state.twist, state.accel)
        assert_forces_close(result.actuator_forces,
                            reference_forces(state, ZERO, gravity, params), 1e-8)


def test_joint_wrenches_in_their_frames():
    state = paper_state(1.3)
    result = InverseDynamics().solve(state.position, state.rotation, state.twist, state.accel)
    joint4 = JOINT_NUMBERS.index(4)
    # The screw's feed force is the actuator force (force z in F_4j).
    np.testing.assert_allclose(result.joint_wrenches[:, joint4, 2], result.actuator_forces,
                               atol=1e-12)
    rot = result.motion.rotation[:, [0, 1, 3, 4, 5]]
    back = (rot @ result.joint_wrenches[..., :3, None])[..., 0]
    np.testing.assert_allclose(back, result.joint_forces, atol=1e-12)
    # Revolute joints pass no moment about their own axis (τ = τx X + τy Y).
    for k in (0, 1, 3, 4):
        np.testing.assert_allclose(result.joint_wrenches[:, k, 5], 0.0, atol=1e-12)
    # At rest the base joints carry the weight of the whole machine.
    total_mass = 3.5 + 6 * (0.155 + 2.0 + 0.43 + 0.8 + 0.155)
    at_rest = InverseDynamics().solve(HOME, [0, 0, 0, 1], ZERO, ZERO)
    np.testing.assert_allclose(np.sum(at_rest.joint_forces[:, 0], axis=0),
                               [0, 0, total_mass * 9.8], atol=1e-9)


def test_solver_failure_is_reported_not_returned():
    dyn = InverseDynamics(solver='direct', rtol=1e-30)
    with pytest.raises(SolverError) as caught:
        dyn.solve(HOME, [0, 0, 0, 1], ZERO, ZERO)
    assert caught.value.reason == 'solver_not_converged'


@pytest.mark.parametrize('solver', ['gmres', 'direct', 'block'])
def test_rtol_and_force_bound_can_be_changed_between_setpoints(solver):
    """The node sets them at run time: the kernels must use the new values at once."""
    dyn = InverseDynamics(solver=solver)
    dyn.solve(HOME, [0, 0, 0, 1], ZERO, ZERO)
    dyn.rtol = 1e-30
    with pytest.raises(SolverError) as caught:
        dyn.solve(HOME, [0, 0, 0, 1], ZERO, ZERO)
    assert caught.value.reason == 'solver_not_converged' and dyn.rtol == 1e-30
    dyn.rtol = 1e-10
    dyn.max_actuator_force = 10.0
    with pytest.raises(SolverError) as caught:
        dyn.solve(HOME, [0, 0, 0, 1], ZERO, ZERO)
    assert caught.value.reason == 'force_limit' and '±10 N' in str(caught.value)
    dyn.max_actuator_force = 1000.0
    result = dyn.solve(HOME, [0, 0, 0, 1], ZERO, ZERO)
    np.testing.assert_allclose(result.actuator_forces, 16.99994, atol=5e-6)


def test_force_beyond_the_plausibility_bound_is_refused():
    with pytest.raises(SolverError) as caught:
        InverseDynamics(max_actuator_force=10.0).solve(HOME, [0, 0, 0, 1], ZERO, ZERO)
    assert caught.value.reason == 'force_limit'
    assert 'leg' in str(caught.value)


@pytest.mark.parametrize('args,reason', [
    ((HOME, [0, 0, 0, 0], ZERO, ZERO), 'bad_quaternion'),
    ((HOME, [0, 0, 0, 1.01], ZERO, ZERO), 'bad_quaternion'),
    ((HOME, [0, 0, float('nan'), 1], ZERO, ZERO), 'non_finite'),
    ((HOME, [0, 0, 0, 1], [0, 0, 0, float('inf'), 0, 0], ZERO), 'non_finite'),
    ((HOME, [0, 0, 0, 1], ZERO, [0, 0, 0, 0, 0, float('nan')]), 'non_finite'),
    ((HOME, [0, 0, 0, 1], ZERO, ZERO, [0, 0, 0, 0, float('nan'), 0]), 'non_finite'),
    ((HOME, [0, 0, 0, 1], ZERO[:5], ZERO), 'bad_input'),
    (([0, 0.295], [0, 0, 0, 1], ZERO, ZERO), 'bad_input'),
    ((HOME, 2 * np.eye(3), ZERO, ZERO), 'bad_rotation'),
    ((HOME, -np.eye(3), ZERO, ZERO), 'bad_rotation'),
    ((HOME, np.full((3, 3), np.nan), ZERO, ZERO), 'non_finite'),
    ((HOME, [0, 0, 0, 1], ZERO, ZERO, None, [0, 0, float('inf')]), 'non_finite'),
])
def test_bad_setpoints_are_typed_errors(args, reason):
    with pytest.raises(InputError) as caught:
        InverseDynamics().solve(*args)
    assert caught.value.reason == reason


def test_a_failed_setpoint_does_not_spoil_the_next():
    dyn = InverseDynamics()
    state = paper_state(0.5)
    good = dyn.solve(state.position, state.rotation, state.twist, state.accel).actuator_forces
    with pytest.raises(Exception):
        dyn.solve([0, 0, 0.4], [0, 0, 0, 1], ZERO, ZERO)
    again = dyn.solve(state.position, state.rotation, state.twist, state.accel).actuator_forces
    np.testing.assert_allclose(again, good, atol=1e-10)


def test_rotation_matrix_and_quaternion_inputs_agree():
    from rrrp_dynamics.rotation import matrix_to_quaternion
    rot = rpy_to_matrix(0.02, -0.03, 0.05)
    a = InverseDynamics().solve(HOME, rot, ZERO, ZERO).actuator_forces
    b = InverseDynamics().solve(HOME, matrix_to_quaternion(rot), ZERO, ZERO).actuator_forces
    np.testing.assert_allclose(a, b, atol=1e-12)


def test_paper_times_are_the_papers():
    assert len(PAPER_TIMES) == 31 and PAPER_TIMES[0] == 0.0 and PAPER_TIMES[-1] == 3.0


@pytest.mark.parametrize('formulation', ['exact', 'paper'])
def test_block_elimination_equals_sparse_lu(formulation):
    block = InverseDynamics(formulation=formulation, solver='block')
    direct = InverseDynamics(formulation=formulation, solver='direct')
    motion = SinusoidalMotion.random(np.random.default_rng(41), frequency_range=(1.0, 3.0))
    for t in np.linspace(0, 2, 9):
        state = motion.state(t)
        wrench = np.array([5.0, -3.0, 2.0, 0.2, -0.1, 0.3])
        a = block.solve(state.position, state.rotation, state.twist, state.accel, wrench)
        b = direct.solve(state.position, state.rotation, state.twist, state.accel, wrench)
        np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-11 * np.max(np.abs(b.x)))
        assert a.residual <= 1e-13


def _stack(states, wrench):
    from rrrp_dynamics.rotation import matrix_to_quaternion
    return (np.array([s.position for s in states]),
            np.array([matrix_to_quaternion(s.rotation) for s in states]),
            np.array([s.twist for s in states]), np.array([s.accel for s in states]),
            np.tile(wrench, (len(states), 1)))


@pytest.mark.parametrize('solver', ['block', 'gmres', 'direct'])
def test_a_batch_equals_one_setpoint_at_a_time(solver):
    states = [paper_state(t) for t in np.linspace(0, 3, 40)]
    wrench = np.array([1.0, 2.0, -4.0, 0.1, 0.0, -0.2])
    batch = InverseDynamics(solver=solver).solve_batch(*_stack(states, wrench))
    single = InverseDynamics(solver='direct')
    for k, s in enumerate(states):
        expected = single.solve(s.position, s.rotation, s.twist, s.accel, wrench)
        np.testing.assert_allclose(batch.actuator_forces[k], expected.actuator_forces,
                                   rtol=0, atol=1e-9)
        np.testing.assert_allclose(batch.q[k], expected.q, rtol=0, atol=1e-11)
    assert np.max(batch.residual) <= 1e-10


def test_batch_against_the_virtual_power_reference():
    motion = SinusoidalMotion.random(np.random.default_rng(43))
    states = [motion.state(t) for t in (0.2, 1.4)]
    wrench = np.array([-6.0, 4.0, 9.0, 0.3, 0.2, -0.1])
    batch = InverseDynamics(solver='block', gravity=TILTED).solve_batch(*_stack(states, wrench))
    for k, s in enumerate(states):
        assert_forces_close(batch.actuator_forces[k], reference_forces(s, wrench, TILTED), 1e-8)


def test_batch_refuses_bad_rows():
    states = [paper_state(t) for t in (0.0, 0.5, 1.0)]
    p, q, tw, ac, w = _stack(states, ZERO)
    dyn = InverseDynamics(solver='block')
    bad = tw.copy()
    bad[1, 4] = np.nan
    with pytest.raises(InputError) as caught:
        dyn.solve_batch(p, q, bad, ac, w)
    assert caught.value.reason == 'non_finite'
    bad = q.copy()
    bad[2] *= 1.1
    with pytest.raises(InputError) as caught:
        dyn.solve_batch(p, bad, tw, ac, w)
    assert caught.value.reason == 'bad_quaternion'
    far = p.copy()
    far[0, 2] = 0.5
    with pytest.raises(KinematicsError):
        dyn.solve_batch(far, q, tw, ac, w)
    with pytest.raises(InputError, match='shape'):
        dyn.solve_batch(p, q, tw[:2], ac, w)


def _linear_system(state, wrench=ZERO):
    """(dynamics whose preconditioner is factorised at this state, A, b) of one setpoint."""
    dyn = InverseDynamics()
    dyn.solve(state.position, state.rotation, state.twist, state.accel, wrench)
    return (dyn,) + dyn.linear_system()


@njit
def _call_gmres(indptr, indices, data, rhs, x0, joint_origins, joint_axes, leg_lu, leg_pivots,
                leg_n, platform_lu, platform_pivots, exact, rtol, max_iterations, x):
    """Call the core's GMRES from a kernel: it has no Python wrapper of its own."""
    return newton_euler.gmres(indptr, indices, data, rhs, x0, joint_origins, joint_axes, leg_lu,
                              leg_pivots, leg_n, platform_lu, platform_pivots, exact, rtol,
                              max_iterations, x)


def _gmres(matrix, rhs, x0, preconditioner_of, max_iterations):
    x = np.empty_like(rhs)
    iterations, converged = _call_gmres(
        matrix.indptr.astype(np.int64), matrix.indices.astype(np.int64), matrix.data, rhs, x0,
        *preconditioner_of._preconditioner,
        True, 1e-13, max_iterations, x)
    return x, iterations, converged


def test_compiled_gmres_converges_with_a_stale_preconditioner_and_reports_failure():
    """
    The core's compiled GMRES on the real system.

    The core's compiled GMRES on the real system: with the exact block elimination of
    this A as preconditioner one iteration reaches the direct solution (from a wild x0,
    which it replaces by 0); with the elimination of another configuration it needs more
    iterations and still gets there; capped at one iteration it says it did not converge,
    but the residual has fallen.
    """
    motion = SinusoidalMotion.random(np.random.default_rng(51), frequency_range=(1.0, 3.0))
    wrench = np.array([4.0, -2.0, 7.0, 0.1, 0.3, -0.2])
    here, matrix, rhs = _linear_system(motion.state(1.3), wrench)
    elsewhere, *_ = _linear_system(motion.state(0.2))
    truth = spla.spsolve(matrix.tocsc(), rhs)
    x, iterations, converged = _gmres(matrix, rhs, 1e6 * np.ones(len(rhs)), here, 60)
    assert converged and iterations == 1
    np.testing.assert_allclose(x, truth, rtol=0, atol=1e-11 * np.max(np.abs(truth)))
    x, iterations, converged = _gmres(matrix, rhs, np.zeros(len(rhs)), elsewhere, 60)
    assert converged and 2 <= iterations < 60
    np.testing.assert_allclose(x, truth, rtol=0, atol=1e-10 * np.max(np.abs(truth)))
    x, iterations, converged = _gmres(matrix, rhs, np.zeros(len(rhs)), elsewhere, 1)
    assert not converged and iterations == 1
    assert np.linalg.norm(matrix @ x - rhs) < 0.1 * np.linalg.norm(rhs)   # but it improved


@pytest.mark.parametrize('formulation', ['exact', 'paper'])
def test_gmres_on_a_1khz_stream_needs_about_one_iteration(formulation):
    """
    GMRES stays at about one iteration a setpoint on the 1 kHz spiral.

    The streaming design: warm starts plus a lagged preconditioner refactorised only when
    it has aged keep GMRES at ~1 iteration a setpoint on the paper's 1 kHz spiral,
    refactorising rarely (iteration counts are deterministic: no timing here).
    """
    dyn = InverseDynamics(formulation=formulation)
    iterations = []
    for k in range(600):
        state = paper_state(k * 1e-3)
        iterations.append(dyn.solve(state.position, state.rotation, state.twist,
                                    state.accel).solver_iterations)
    assert np.mean(iterations[3:]) < 1.3, np.bincount(iterations)
    assert dyn.preconditioner_factorisations <= 20, dyn.preconditioner_factorisations


# ----- the legs' friction at the actuator joints (issue 20) --------------------------------
@njit
def _kernel_friction(viscous, coulomb, velocity, qd4, out):
    """Call the kernels' twin of model.leg_friction on every element of qd4."""
    for k in range(len(qd4)):
        out[k] = newton_euler.leg_friction(viscous, coulomb, velocity, qd4[k])


def test_the_kernels_friction_is_the_python_formula():
    """newton_euler.leg_friction equals model.leg_friction (one formula, two twins)."""
    import dataclasses
    qd4 = np.concatenate([np.linspace(-0.5, 0.5, 201), [0.0, 1e-9, -1e-9, 30.0, -30.0]])
    for viscous, coulomb, velocity in ((12.5, 3.0, 0.004), (0.0, 2.0, 1e-3), (7.0, 0.0, 1.0)):
        model = dataclasses.replace(model_with(lambda d: None), leg_viscous_friction=viscous,
                                    leg_coulomb_friction=coulomb, leg_coulomb_velocity=velocity)
        out = np.empty(len(qd4))
        _kernel_friction(viscous, coulomb, velocity, qd4, out)
        expected = leg_friction(model, np.tile(qd4[:, None], (1, 6)))[:, 0]
        np.testing.assert_allclose(out, expected, rtol=1e-15, atol=1e-300)
        # By hand at q̇4 = v_c: F_v·v_c + F_c·tanh(1).
        _kernel_friction(viscous, coulomb, velocity, np.array([velocity]), out[:1])
        assert abs(out[0] - (viscous * velocity + coulomb * 0.7615941559557649)) <= 1e-15 * (
            viscous * velocity + coulomb)


def _without_friction(model):
    import dataclasses
    return dataclasses.replace(model, leg_viscous_friction=0.0, leg_coulomb_friction=0.0)


@pytest.mark.parametrize('solver', ['gmres', 'direct', 'block'])
def test_friction_adds_the_formula_to_the_forces_not_to_the_joint_wrenches(solver):
    """Forces with friction − forces without = F_v·q̇4 + F_c·tanh(q̇4/v_c); x unchanged."""
    model = random_full_model(64, FRICTION)[0]
    rigid = _without_friction(model)
    assert np.any(model.leg_coulomb_friction) and not np.any(rigid.leg_coulomb_friction)
    motion = SinusoidalMotion.random(np.random.default_rng(65), frequency_range=(1.0, 3.0))
    wrench = np.array([5.0, -3.0, 2.0, 0.2, -0.1, 0.3])
    with_friction = InverseDynamics(model, solver=solver)
    without = InverseDynamics(rigid, solver='direct')
    for t in np.linspace(0.1, 2.9, 6):
        state = motion.state(t)
        a = with_friction.solve(state.position, state.rotation, state.twist, state.accel, wrench)
        b = without.solve(state.position, state.rotation, state.twist, state.accel, wrench)
        friction = leg_friction(model, b.motion.qd[:, 3])
        assert np.min(np.abs(friction)) > 1e-3                   # every leg: real friction
        np.testing.assert_allclose(a.actuator_forces - b.actuator_forces, friction,
                                   rtol=0, atol=1e-9)
        np.testing.assert_allclose(a.joint_wrenches, b.joint_wrenches, rtol=0,
                                   atol=1e-9 * np.max(np.abs(b.joint_wrenches)))
        joint4 = JOINT_NUMBERS.index(4)          # the screw's feed force: the rigid one
        np.testing.assert_allclose(a.joint_wrenches[:, joint4, 2], b.actuator_forces,
                                   rtol=0, atol=1e-9)


@pytest.mark.parametrize('solver', ['gmres', 'block', 'direct'])
def test_a_batch_carries_the_friction(solver):
    """solve_batch in threads (several chunks) equals solve, friction included."""
    model = random_full_model(66, FRICTION)[0]
    motion = SinusoidalMotion.random(np.random.default_rng(67), frequency_range=(1.0, 3.0))
    count = 600 if solver != 'direct' else 12
    states = [motion.state(t) for t in np.linspace(0, 3, count)]
    wrench = np.array([1.0, 2.0, -4.0, 0.1, 0.0, -0.2])
    batch = InverseDynamics(model, solver=solver).solve_batch(*_stack(states, wrench),
                                                              threads=2)
    rigid = InverseDynamics(_without_friction(model), solver='direct')
    for k in range(0, count, max(1, count // 12)):
        s = states[k]
        expected = rigid.solve(s.position, s.rotation, s.twist, s.accel, wrench)
        np.testing.assert_allclose(batch.actuator_forces[k] - expected.actuator_forces,
                                   leg_friction(model, expected.motion.qd[:, 3]),
                                   rtol=0, atol=1e-9)


def test_the_force_bound_applies_to_the_total_force():
    """max_actuator_force bounds rigid + friction: between the two, refused with friction."""
    model = model_with(lambda d: d['actuator'].update(leg_viscous_friction=400.0))
    state = SinusoidalMotion.random(np.random.default_rng(68), frequency_range=(2.0, 3.0)
                                    ).state(0.9)
    args = (state.position, state.rotation, state.twist, state.accel)
    rigid = InverseDynamics(_without_friction(model)).solve(*args)
    total = InverseDynamics(model).solve(*args).actuator_forces
    bound = 0.5 * (np.max(np.abs(rigid.actuator_forces)) + np.max(np.abs(total)))
    assert np.max(np.abs(rigid.actuator_forces)) < bound < np.max(np.abs(total))
    InverseDynamics(_without_friction(model), max_actuator_force=bound).solve(*args)
    with pytest.raises(SolverError) as caught:
        InverseDynamics(model, max_actuator_force=bound).solve(*args)
    leg = int(np.argmax(np.abs(total) > bound))
    assert caught.value.reason == 'force_limit'
    assert f'leg {leg + 1}: actuator force {total[leg]:.6g} N' in str(caught.value)


def test_the_drive_is_given_the_total_force():
    """The drive law's input is the actuator force with the friction, in solve and batch."""
    from rrrp_dynamics.drive import motor_outputs
    from test_model import DRIVE
    model = model_with(lambda d: d['actuator'].update(
        drive=dict(DRIVE), leg_viscous_friction=30.0, leg_coulomb_friction=2.0))
    motion = SinusoidalMotion.random(np.random.default_rng(69), frequency_range=(1.0, 3.0))
    states = [motion.state(t) for t in (0.3, 1.2, 2.4)]
    batch = InverseDynamics(model).solve_batch(*_stack(states, ZERO))
    rigid = InverseDynamics(_without_friction(model))
    for k, s in enumerate(states):
        result = InverseDynamics(model).solve(s.position, s.rotation, s.twist, s.accel)
        expected = rigid.solve(s.position, s.rotation, s.twist, s.accel)
        motion_k = expected.motion
        total = expected.actuator_forces + leg_friction(model, motion_k.qd[:, 3])
        want = motor_outputs(model.drive, total, motion_k.q[:, 3], motion_k.qd[:, 3],
                             motion_k.qdd[:, 3])
        for got in (result.motor, batch.motor):
            torque = got.torque if got is result.motor else got.torque[k]
            np.testing.assert_allclose(torque, want.torque, rtol=0, atol=1e-10)
        assert np.min(np.abs(want.torque - expected.motor.torque)) > 1e-4


def test_offline_replay_carries_the_friction(tmp_path):
    """The node's path without ROS (SetpointStream, the encoder) gives the total force."""
    pytest.importorskip('rosbags')
    from rrrp_dynamics import cli, replay, rosbag_io
    from rrrp_dynamics.rotation import matrix_to_quaternion
    assert cli.main(['make-bag', '--condition', '3', '--out', str(tmp_path / 'in')]) == 0
    model = random_full_model(70, FRICTION)[0]
    replay.replay_offline(tmp_path / 'in', tmp_path / 'out', InverseDynamics(model))
    forces = rosbag_io.read_forces(tmp_path / 'out')
    rigid = InverseDynamics(_without_friction(model), solver='direct')
    assert len(forces) == len(PAPER_TIMES)
    for t, state, gravity, wrench in paper_condition(3):
        expected = rigid.solve(state.position, matrix_to_quaternion(state.rotation),
                               state.twist, state.accel, wrench, gravity)
        np.testing.assert_allclose(forces[rosbag_io.stamp_of_time(t)] - expected.actuator_forces,
                                   leg_friction(model, expected.motion.qd[:, 3]),
                                   rtol=0, atol=1e-9)
