"""
Base parameters of the paper model (base_parameters) and the command that prints them.

What is asserted follows from the mechanism or from linear algebra, not from the QR itself:
the base columns reproduce Y·π for any π on another motion than the one they were found on
and stay independent there (so the rank is the mechanism's, not the excitation's); every
dependent column lies in their span; L1 turns about a fixed axis through a fixed point (Z_1
at O_Bj), so only its moment about that axis (Izz) and its first moments across it (mx, my,
with gravity) reach the actuators; L4 and L5 share their frame origin (O_4 = O_5, at joint
5), so a point mass there belongs to either; a point mass at a platform joint point O_Pj
belongs to the platform or to that leg's L5 (its O_6 = −U_p·X_5); a free body (the
platform alone) has all ten parameters identifiable.
"""
import numpy as np
import pytest
from rrrp_dynamics import InverseDynamics
from rrrp_dynamics.base_parameters import base_parameters, excitation, RANK_TOLERANCE
from rrrp_dynamics.cli import main
from rrrp_dynamics.inertial_parameters import INERTIA_INDEX
from rrrp_dynamics.model import default_model

MODEL = default_model()
PARAMS = ('payload', 'links', 'friction')
L1_UNIDENTIFIABLE = ('L1.m', 'L1.mz', 'L1.Ixx', 'L1.Iyy', 'L1.Ixy', 'L1.Ixz', 'L1.Iyz')


@pytest.fixture(scope='module', params=['exact', 'paper'])
def found(request):
    dynamics = InverseDynamics(MODEL, formulation=request.param)
    regressor = dynamics.regressor(excitation(MODEL, 3000), PARAMS)
    other = dynamics.regressor(excitation(MODEL, 1000, seed=1), PARAMS)
    return base_parameters(regressor.matrix, regressor.names), regressor, other


def test_the_base_columns_reproduce_every_force_on_another_motion(found):
    base, regressor, other = found
    rng = np.random.default_rng(0)
    for _ in range(3):
        values = rng.normal(0.0, 1.0, len(regressor.names))
        forces = other.matrix @ values
        reproduced = base.base_columns(other.matrix) @ base.base_values(values)
        assert np.max(np.abs(reproduced - forces)) <= 1e-9 * np.abs(forces).max()
    columns = base.base_columns(other.matrix)
    singular = np.linalg.svd(columns / np.linalg.norm(columns, axis=0), compute_uv=False)
    assert singular[-1] / singular[0] > 1e3 * RANK_TOLERANCE     # still independent there
    assert base.rank == len(base.independent) == len(base.combinations)
    assert base.rank + len(base.dependent) + len(base.unidentifiable) == len(regressor.names)


def test_the_dependent_columns_lie_in_the_span_of_the_base_columns(found):
    base, regressor, _ = found
    columns = base.base_columns(regressor.matrix)
    for name in base.dependent:
        column = regressor.matrix[:, regressor.names.index(name)]
        coefficients = np.linalg.lstsq(columns, column, rcond=None)[0]
        assert np.linalg.norm(columns @ coefficients - column) <= 1e-9 * np.linalg.norm(
            column), name
    for name in base.unidentifiable:
        assert np.linalg.norm(regressor.matrix[:, regressor.names.index(name)]) <= 1e-9 * (
            np.linalg.norm(regressor.matrix, axis=0).max()), name


def test_l1_turns_about_a_fixed_axis(found):
    base, _, _ = found
    assert base.unidentifiable == L1_UNIDENTIFIABLE
    assert {'L1.mx', 'L1.my', 'L1.Izz'} <= set(base.base_names + base.dependent)


def test_point_masses_at_shared_points(found):
    """L4 and L5 at their common origin; the platform and L5 at the platform joints."""
    base, regressor, other = found
    names, matrix = regressor.names, other.matrix
    column = matrix[:, names.index('L4.m')]
    assert np.max(np.abs(column - matrix[:, names.index('L5.m')])) <= 1e-12 * np.abs(
        column).max()
    platform, leg = np.zeros(len(names)), np.zeros(len(names))
    points = MODEL.platform_points                 # a unit mass at each O_Pj, in P
    platform[names.index('MP.m')] = len(points)
    for axis, name in enumerate(('MP.mx', 'MP.my', 'MP.mz')):
        platform[names.index(name)] = points[:, axis].sum()
    inertia = sum(p @ p * np.eye(3) - np.outer(p, p) for p in points)
    for name, (row, col) in zip(('Ixx', 'Iyy', 'Izz', 'Ixy', 'Ixz', 'Iyz'), INERTIA_INDEX):
        platform[names.index(f'MP.{name}')] = inertia[row, col]
    offset = MODEL.platform_offset                 # … or at (−U_p, 0, 0) in each L5
    leg[names.index('L5.m')], leg[names.index('L5.mx')] = 1.0, -offset
    leg[names.index('L5.Iyy')] = leg[names.index('L5.Izz')] = offset ** 2
    assert np.max(np.abs(matrix @ platform - matrix @ leg)) <= 1e-12 * np.abs(
        matrix @ platform).max()
    assert np.allclose(base.base_values(platform), base.base_values(leg), rtol=0,
                       atol=1e-9 * np.abs(base.base_values(platform)).max())   # cannot tell


@pytest.mark.parametrize('params, rank', [(('payload',), 10), (('friction',), 12)])
def test_a_free_body_and_the_friction_are_identifiable(params, rank):
    regressor = InverseDynamics(MODEL).regressor(excitation(MODEL, 1000), params)
    base = base_parameters(regressor.matrix, regressor.names)
    assert base.rank == rank and not base.unidentifiable and not base.dependent
    assert base.combinations == regressor.names
    assert np.allclose(base.matrix, np.eye(rank))
    assert base.condition_number < 100


def test_the_combinations_are_the_matrix_by_name(found):
    base, regressor, _ = found
    for row, text in zip(base.matrix, base.combinations):
        lead = text.split(' ')[0]
        assert row[regressor.names.index(lead)] == 1.0
        for k in np.flatnonzero(row):
            if regressor.names[k] != lead and abs(row[k]) > 1e-9 * np.abs(row).max():
                assert regressor.names[k] in text, (text, regressor.names[k])


def test_bad_matrices_are_clear_errors():
    with pytest.raises(ValueError, match='3 columns'):
        base_parameters(np.zeros((5, 2)), ('a', 'b', 'c'))
    with pytest.raises(ValueError, match='non-finite'):
        base_parameters(np.full((5, 1), np.nan), ('a',))
    with pytest.raises(ValueError, match='nothing is excited'):
        base_parameters(np.zeros((5, 2)), ('a', 'b'))
    with pytest.raises(ValueError, match='tolerance'):
        base_parameters(np.ones((5, 1)), ('a',), tolerance=2.0)
    with pytest.raises(ValueError, match='count'):
        excitation(MODEL, 0)


def test_the_command_prints_them(capsys):
    assert main(['base-parameters', '--params', 'payload', '--samples', '500']) == 0
    out = capsys.readouterr().out
    assert 'rank 10 of 10' in out and 'MP.Iyz' in out and 'unidentifiable: none' in out
    assert main(['base-parameters', '--params', 'links', '--samples', '500']) == 0
    out = capsys.readouterr().out
    assert 'unidentifiable: ' + ', '.join(L1_UNIDENTIFIABLE) in out
    with pytest.raises(SystemExit) as stopped:
        main(['base-parameters', '--params', 'payload,wheels'])
    assert stopped.value.code == 2
    assert "unknown parameter set 'wheels'" in capsys.readouterr().err
    assert main(['base-parameters', '--params', 'drive', '--samples', '50']) == 2
    assert 'needs a drive' in capsys.readouterr().err
