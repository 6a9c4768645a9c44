"""The model: spec values, the shipped YAML, and refusal of malformed model files."""
from pathlib import Path

import numpy as np
import pytest
from rrrp_dynamics.errors import ModelError
from rrrp_dynamics.model import (default_model, default_model_dict, leg_friction, load_model,
                                 model_document, model_from_dict)
import yaml

CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'paper_6rrrprr.yaml'
EXAMPLE_DRIVE = CONFIG.parent / 'example_drive_6rrrprr.yaml'
#: A valid actuator.drive section (issue 12).
DRIVE = {'screw_lead': 0.005, 'gear_ratio': 1.0, 'efficiency': 0.9, 'rotor_inertia': 2.0e-5,
         'viscous_friction': 1.0e-4, 'coulomb_friction': 0.02, 'coulomb_velocity': 0.5,
         'torque_constant': 0.1}


def test_home_values_match_the_spec():
    model = default_model()
    # Spec §2: L_home = |O_Pj − O_Bj| = 0.259669637 m for every leg; §3: q4_home.
    np.testing.assert_allclose(model.leg_length_home, 0.259669637, atol=1e-9)
    np.testing.assert_allclose(model.q_home[:, 3], 0.239669637, atol=1e-9)
    np.testing.assert_allclose(model.q_home[:, [0, 1, 2, 4, 5]],
                               np.tile([0, np.pi / 2, 0, -np.pi / 2, 0], (6, 1)), atol=1e-15)
    # Independent: the leg length from the joint-point formulas of spec §2 by hand.
    phi_b, phi_p = np.deg2rad(-48.0), np.deg2rad(-12.0)      # leg 1: k = 0, s = −1
    base = np.array([0.16 * np.cos(phi_b), 0.16 * np.sin(phi_b), 0.027])
    top = np.array([0.125 * np.cos(phi_p), 0.125 * np.sin(phi_p), 0.295 - 0.026])
    assert abs(np.linalg.norm(top - base) - 0.259669637) < 1e-9
    np.testing.assert_allclose(model.base_points[0], base, atol=1e-15)


def test_frames_are_right_handed_and_follow_the_spec():
    model = default_model()
    u = (model.home_position + model.platform_points - model.base_points)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    for frames, x_axis in ((model.base_frames, u), (model.platform_frames, -u)):
        np.testing.assert_allclose(frames[:, :, 0], x_axis, atol=1e-15)
        np.testing.assert_allclose(frames @ frames.transpose(0, 2, 1),
                                   np.tile(np.eye(3), (6, 1, 1)), atol=1e-15)
        np.testing.assert_allclose(np.linalg.det(frames), 1.0, atol=1e-15)
    # B_j: z ∥ e_z × u is horizontal.
    np.testing.assert_allclose(model.base_frames[:, 2, 2], 0.0, atol=1e-15)


def test_shipped_yaml_is_the_default_model():
    loaded, default = load_model(CONFIG), default_model()
    for name in ('base_joint_height', 'platform_joint_depth', 'home_height', 'base_radius',
                 'platform_radius', 'base_pair_angle', 'platform_pair_angle', 'base_offset',
                 'platform_offset', 'stroke', 'max_actuator_force'):
        assert getattr(loaded, name) == getattr(default, name), name
    np.testing.assert_array_equal(loaded.gravity, default.gravity)
    for name, link in default.links.items():
        assert loaded.links[name].mass == link.mass
        np.testing.assert_array_equal(loaded.links[name].com, link.com)
        np.testing.assert_array_equal(loaded.links[name].inertia, link.inertia)


def _write(tmp_path, data, text=None):
    path = tmp_path / 'model.yaml'
    path.write_text(text if text is not None else yaml.safe_dump(data))
    return path


def _edit(edit):
    data = default_model_dict()
    edit(data)
    return data


def _drive(**changes):
    """Edit the model: add the drive section DRIVE with ``changes`` (None: drop the key)."""
    def edit(data):
        section = {**DRIVE, **changes}
        data['actuator']['drive'] = {k: v for k, v in section.items() if v is not None}
    return edit


MALFORMED = [
    # (id, data edit or raw text, expected key in the message, expected words)
    ('missing section', lambda d: d.pop('links'), 'links', 'missing'),
    ('missing key', lambda d: d['geometry'].pop('base_radius'), 'geometry.base_radius',
     'missing'),
    ('typo in a key', lambda d: d['geometry'].update(base_raduis=d['geometry'].pop('base_radius')),
     'geometry.base_raduis', 'unknown key'),
    ('unknown section', lambda d: d.update(extra={}), 'extra', 'unknown key'),
    ('unknown link', lambda d: d['links'].update(L6=d['links']['L5']), 'links.L6', 'unknown'),
    ('typo in a link key', lambda d: d['links']['L2'].update(mas=d['links']['L2'].pop('mass')),
     'links.L2.mas', 'unknown key'),
    ('mass is a string', lambda d: d['links']['L1'].update(mass='heavy'), 'links.L1.mass',
     'number'),
    ('mass is a bool', lambda d: d['links']['L1'].update(mass=True), 'links.L1.mass', 'number'),
    ('zero mass', lambda d: d['links']['L4'].update(mass=0.0), 'links.L4.mass', '> 0'),
    ('negative mass', lambda d: d['links']['MP'].update(mass=-3.5), 'links.MP.mass', '> 0'),
    ('com of 2 numbers', lambda d: d['links']['L3'].update(com=[0.0, 0.1]), 'links.L3.com',
     'list of 3'),
    ('com is a scalar', lambda d: d['links']['L3'].update(com=0.1), 'links.L3.com', 'list of 3'),
    ('negative principal moment (the seed copy of L3)',
     lambda d: d['links']['L3'].update(inertia=[-8.8e-4, 8.8e-4, 3.0e-5]), 'links.L3.inertia',
     'negative'),
    ('triangle inequality broken (the seed copy of L4)',
     lambda d: d['links']['L4'].update(inertia=[1.4e-3, 1.4e-3, 3.2e-3]), 'links.L4.inertia',
     'triangle'),
    ('NaN inertia', lambda d: d['links']['L5'].update(inertia=[float('nan'), 1e-5, 1e-5]),
     'links.L5.inertia[0]', 'finite'),
    # The full tensor (issue 20): 3 or 6 elements; positive semi-definite; the triangle
    # inequality on its eigenvalues.  MP's [0.025, 0.025, 0.048] with Ixy = 0.03: the
    # eigenvalues of the xy block are 0.025 ± 0.03, one of them −0.005.
    ('inertia of 4 numbers', lambda d: d['links']['L2'].update(
        inertia=[3.2e-3, 2.1e-3, 3.2e-3, 1e-4]), 'links.L2.inertia', 'list of 3 numbers'),
    ('inertia of 5 numbers', lambda d: d['links']['L2'].update(
        inertia=[3.2e-3, 2.1e-3, 3.2e-3, 1e-4, 0.0]), 'links.L2.inertia', 'or of 6'),
    ('inertia not positive semi-definite', lambda d: d['links']['MP'].update(
        inertia=[2.5e-2, 2.5e-2, 4.8e-2, 3e-2, 0.0, 0.0]), 'links.MP.inertia',
     'not positive semi-definite: the principal moment λ1 (the smallest eigenvalue) = -0.005 '
     'is negative'),
    # L3's [8.8e-4, 8.8e-4, 3e-5] with Ixy = 1e-4: eigenvalues 7.8e-4, 9.8e-4 and 3e-5, and
    # 9.8e-4 > 7.8e-4 + 3e-5 = 8.1e-4 (by 1.7e-4), though every diagonal element passes.
    ('full tensor breaks the triangle inequality', lambda d: d['links']['L3'].update(
        inertia=[8.8e-4, 8.8e-4, 3.0e-5, 1e-4, 0.0, 0.0]), 'links.L3.inertia',
     'λ3 (the largest eigenvalue) = 0.00098 exceeds the sum of the other two (0.00081) by '
     '0.00017 kg·m² (triangle inequality broken'),
    ('product of inertia is a string', lambda d: d['links']['L1'].update(
        inertia=[2.5e-5, 2.6e-5, 2.6e-5, 'small', 0.0, 0.0]), 'links.L1.inertia[3]', 'number'),
    ('infinite product of inertia', lambda d: d['links']['L1'].update(
        inertia=[2.5e-5, 2.6e-5, 2.6e-5, 0.0, float('inf'), 0.0]), 'links.L1.inertia[4]',
     'finite'),
    # The leg friction (issue 20): one number or six, ≥ 0, the velocity > 0.
    ('negative leg viscous friction', lambda d: d['actuator'].update(leg_viscous_friction=-1.0),
     'actuator.leg_viscous_friction', 'must be ≥ 0, got -1.0'),
    ('negative Coulomb friction of one leg', lambda d: d['actuator'].update(
        leg_coulomb_friction=[1.0, 1.0, 1.0, -0.5, 1.0, 1.0]), 'actuator.leg_coulomb_friction',
     'leg 4: must be ≥ 0, got -0.5'),
    ('five leg frictions', lambda d: d['actuator'].update(leg_viscous_friction=[1.0] * 5),
     'actuator.leg_viscous_friction', 'one number or a list of 6 (one per leg), got 5'),
    ('leg friction is a string', lambda d: d['actuator'].update(leg_coulomb_friction='some'),
     'actuator.leg_coulomb_friction', 'number'),
    ('a NaN leg friction', lambda d: d['actuator'].update(
        leg_viscous_friction=[1.0, float('nan'), 1.0, 1.0, 1.0, 1.0]),
     'actuator.leg_viscous_friction[1]', 'finite'),
    ('zero Coulomb velocity', lambda d: d['actuator'].update(
        leg_coulomb_friction=2.0, leg_coulomb_velocity=0.0), 'actuator.leg_coulomb_velocity',
     'must be > 0 (m/s), got 0.0: the Coulomb term F_c·tanh(q̇4/v_c) needs a positive'),
    ('negative Coulomb velocity of one leg', lambda d: d['actuator'].update(
        leg_coulomb_velocity=[1e-3] * 5 + [-1e-3]), 'actuator.leg_coulomb_velocity',
     'leg 6: must be > 0'),
    ('typo in a leg friction key', lambda d: d['actuator'].update(leg_viscous_frictoin=1.0),
     'actuator.leg_viscous_frictoin', 'unknown key'),
    ('infinite radius', lambda d: d['geometry'].update(platform_radius=float('inf')),
     'geometry.platform_radius', 'finite'),
    ('zero radius', lambda d: d['geometry'].update(base_radius=0.0), 'geometry.base_radius',
     '> 0'),
    ('negative offset', lambda d: d['joints'].update(base_offset=-0.01), 'joints.base_offset',
     '≥ 0'),
    ('reversed stroke', lambda d: d['joints'].update(stroke=[0.28, 0.20]), 'joints.stroke',
     'reversed'),
    ('stroke excludes home', lambda d: d['joints'].update(stroke=[0.25, 0.28]), 'joints.stroke',
     'home'),
    ('gravity of 2 numbers', lambda d: d.update(gravity=[0.0, -9.8]), 'gravity', 'list of 3'),
    ('non-positive force bound', lambda d: d['actuator'].update(max_force=0), 'actuator.max_force',
     '> 0'),
    ('pair angle out of range', lambda d: d['geometry'].update(base_pair_angle=150.0),
     'geometry.base_pair_angle', '(0, 120)'),
    ('links not a mapping', lambda d: d.update(links=[1, 2]), 'links', 'mapping'),
    # actuator.drive (issue 12): every key but torque_constant required, none unknown.
    ('drive not a mapping', lambda d: d['actuator'].update(drive=0.005), 'actuator.drive',
     'mapping'),
    ('drive key missing', _drive(screw_lead=None), 'actuator.drive.screw_lead', 'missing'),
    ('drive efficiency missing', _drive(efficiency=None), 'actuator.drive.efficiency',
     'missing'),
    ('drive key unknown', _drive(pitch=0.005), 'actuator.drive.pitch', 'unknown key'),
    ('drive zero lead', _drive(screw_lead=0.0), 'actuator.drive.screw_lead', '> 0'),
    ('drive negative lead', _drive(screw_lead=-0.005), 'actuator.drive.screw_lead', '> 0'),
    ('drive zero gear ratio', _drive(gear_ratio=0), 'actuator.drive.gear_ratio', '> 0'),
    ('drive efficiency 0', _drive(efficiency=0.0), 'actuator.drive.efficiency', '(0, 1]'),
    ('drive efficiency above 1', _drive(efficiency=1.1), 'actuator.drive.efficiency',
     '(0, 1]'),
    ('drive negative inertia', _drive(rotor_inertia=-1e-5), 'actuator.drive.rotor_inertia',
     '≥ 0'),
    ('drive negative viscous friction', _drive(viscous_friction=-1e-4),
     'actuator.drive.viscous_friction', '≥ 0'),
    ('drive negative Coulomb friction', _drive(coulomb_friction=-0.02),
     'actuator.drive.coulomb_friction', '≥ 0'),
    ('drive zero Coulomb velocity', _drive(coulomb_velocity=0.0),
     'actuator.drive.coulomb_velocity', '> 0'),
    ('drive zero torque constant', _drive(torque_constant=0.0),
     'actuator.drive.torque_constant', '> 0'),
    ('drive lead is a string', _drive(screw_lead='5 mm'), 'actuator.drive.screw_lead',
     'number'),
    ('drive efficiency is a bool', _drive(efficiency=True), 'actuator.drive.efficiency',
     'number'),
    ('drive NaN inertia', _drive(rotor_inertia=float('nan')), 'actuator.drive.rotor_inertia',
     'finite'),
    ('drive infinite friction', _drive(coulomb_friction=float('inf')),
     'actuator.drive.coulomb_friction', 'finite'),
]


@pytest.mark.parametrize('edit,key,words', [m[1:] for m in MALFORMED],
                         ids=[m[0] for m in MALFORMED])
def test_malformed_model_is_refused_naming_the_key(tmp_path, edit, key, words):
    path = _write(tmp_path, _edit(edit))
    with pytest.raises(ModelError) as caught:
        load_model(path)
    message = str(caught.value)
    assert message.startswith(f'{path}: {key}: '), message
    assert words in message
    assert caught.value.key == key


@pytest.mark.parametrize('text,words', [
    ('', 'empty file'),
    ('- just\n- a list\n', 'mapping'),
    ('geometry: [unclosed\n', 'not valid YAML'),
    ('42\n', 'mapping'),
    ('!!python/object/apply:os.system ["echo unsafe"]\n', 'not valid YAML'),
], ids=['empty', 'a list', 'broken YAML', 'a scalar', 'unsafe tag'])
def test_unusable_documents_are_refused(tmp_path, text, words):
    path = _write(tmp_path, None, text)
    with pytest.raises(ModelError, match=words) as caught:
        load_model(path)
    assert str(path) in str(caught.value)


def test_missing_file_is_refused(tmp_path):
    with pytest.raises(ModelError, match='file not found'):
        load_model(tmp_path / 'nowhere.yaml')


def test_zero_moment_is_allowed():
    """A slender part (principal moment 0) is a valid rigid body (spec §4)."""
    data = _edit(lambda d: d['links']['L3'].update(inertia=[8.8e-4, 8.8e-4, 0.0]))
    assert model_from_dict(data).links['L3'].inertia[2, 2] == 0.0


def test_drive_section_is_optional_and_complete():
    """
    Read the drive section, which is optional.

    No section: no drive (the paper model); a full one: every value as given; without
    torque_constant: no motor currents.
    """
    assert default_model().drive is None and load_model(CONFIG).drive is None
    drive = model_from_dict(_edit(_drive())).drive
    assert {key: getattr(drive, key) for key in DRIVE} == DRIVE
    assert drive.ratio == 2 * np.pi / 0.005
    assert model_from_dict(_edit(_drive(torque_constant=None))).drive.torque_constant is None
    assert model_from_dict(_edit(_drive(efficiency=1, rotor_inertia=0, viscous_friction=0,
                                        coulomb_friction=0))).drive.efficiency == 1.0


def test_example_drive_model_is_the_paper_model_with_a_drive():
    """config/example_drive_6rrrprr.yaml: the paper model unchanged, plus its drive."""
    example, paper = load_model(EXAMPLE_DRIVE), load_model(CONFIG)
    for name in ('base_joint_height', 'platform_joint_depth', 'home_height', 'base_radius',
                 'platform_radius', 'base_pair_angle', 'platform_pair_angle', 'base_offset',
                 'platform_offset', 'stroke', 'max_actuator_force'):
        assert getattr(example, name) == getattr(paper, name), name
    for name, link in paper.links.items():
        assert example.links[name].mass == link.mass
        np.testing.assert_array_equal(example.links[name].inertia, link.inertia)
    drive = example.drive
    assert (drive.screw_lead, drive.gear_ratio, drive.torque_constant) == (0.005, 1.0, 0.258)
    # Rotor 0.209e-4 (catalogue) + a 16 mm × 0.30 m steel screw π·ρ·l·d⁴/32.
    assert abs(drive.rotor_inertia - (0.209e-4 + np.pi * 7850 * 0.30 * 0.016 ** 4 / 32)) < 1e-7


def _with_tensor(data, name, elements):
    data['links'][name]['inertia'] = list(elements)
    return data


def test_six_elements_with_zero_products_are_the_three_element_model():
    """[Ixx, Iyy, Izz, 0, 0, 0] is exactly [Ixx, Iyy, Izz], on every body."""
    data = default_model_dict()
    for link in data['links'].values():
        link['inertia'] = link['inertia'] + [0.0, 0.0, 0.0]
    six, three = model_from_dict(data), default_model()
    assert six == three
    for name, link in three.links.items():
        assert np.array_equal(six.links[name].inertia, link.inertia)
        principal = default_model_dict()['links'][name]['inertia']
        assert np.array_equal(link.inertia, np.diag(principal))


def test_full_tensor_is_the_symmetric_matrix_of_its_elements():
    """[Ixx, Iyy, Izz, Ixy, Ixz, Iyz] are the matrix's elements (URDF's ixy, MJCF's order)."""
    elements = [2.5e-2, 2.6e-2, 4.8e-2, 1.0e-3, -2.0e-3, 3.0e-3]
    model = model_from_dict(_with_tensor(default_model_dict(), 'MP', elements))
    np.testing.assert_array_equal(model.links['MP'].inertia,
                                  [[2.5e-2, 1.0e-3, -2.0e-3],
                                   [1.0e-3, 2.6e-2, 3.0e-3],
                                   [-2.0e-3, 3.0e-3, 4.8e-2]])


def test_a_rotated_rigid_body_is_accepted_and_its_principal_moments_kept():
    """R diag(I) Rᵀ of a valid body passes, even a slender one (an eigenvalue 0)."""
    rng = np.random.default_rng(7)
    for principal in ([8.8e-4, 8.8e-4, 0.0], [1e-3, 2e-3, 2.9e-3], [1e-3, 1e-3, 1e-3]):
        rotation = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        matrix = rotation @ np.diag(principal) @ rotation.T
        elements = [matrix[0, 0], matrix[1, 1], matrix[2, 2], matrix[0, 1], matrix[0, 2],
                    matrix[1, 2]]
        link = model_from_dict(_with_tensor(default_model_dict(), 'L3', elements)).links['L3']
        np.testing.assert_allclose(np.linalg.eigvalsh(link.inertia), sorted(principal),
                                   rtol=0, atol=1e-18)


def _random_model(rng):
    """Return a model with random full tensors, a drive, per-leg friction, odd angles."""
    data = default_model_dict()
    for name, link in data['links'].items():
        principal = rng.uniform(0.5, 1.0, 3) * np.mean(link['inertia'])
        rotation = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        m = rotation @ np.diag(principal) @ rotation.T
        link['inertia'] = [float(x) for x in (m[0, 0], m[1, 1], m[2, 2], m[0, 1], m[0, 2],
                                              m[1, 2])]
        link['mass'] = float(link['mass'] * rng.uniform(0.8, 1.2))
    data['geometry']['base_pair_angle'] = float(rng.uniform(60, 110))
    data['geometry']['platform_pair_angle'] = 24.123456789
    data['actuator']['drive'] = dict(DRIVE)
    data['actuator']['leg_viscous_friction'] = [float(x) for x in rng.uniform(0, 50, 6)]
    data['actuator']['leg_coulomb_friction'] = 3.5
    data['actuator']['leg_coulomb_velocity'] = [float(x) for x in rng.uniform(1e-3, 1e-2, 6)]
    return model_from_dict(data, 'random')


def test_model_document_round_trips():
    """model_from_dict(model_document(m)) equals m, also through YAML text."""
    rng = np.random.default_rng(3)
    assert model_document(default_model()) == default_model_dict()
    for model in (default_model(), load_model(EXAMPLE_DRIVE), _random_model(rng),
                  _random_model(rng)):
        document = model_document(model)
        again = model_from_dict(yaml.safe_load(yaml.safe_dump(document)))
        assert again == model, model.source
        for name, link in model.links.items():     # every value, not only __eq__
            assert np.array_equal(again.links[name].inertia, link.inertia)
        assert again.base_pair_angle == model.base_pair_angle
        for key in ('leg_viscous_friction', 'leg_coulomb_friction', 'leg_coulomb_velocity'):
            assert np.array_equal(getattr(again, key), getattr(model, key))
    changed = _random_model(rng)
    assert changed != default_model()
    assert model_from_dict(model_document(changed)) != default_model()
    # A full tensor is written as 6 elements, a diagonal one as 3; the paper's angles in deg.
    document = model_document(changed)
    assert len(document['links']['MP']['inertia']) == 6
    assert model_document(default_model())['geometry']['base_pair_angle'] == 96.0


def test_leg_friction_keys_default_to_none_and_take_one_or_six():
    paper = default_model()
    assert np.array_equal(paper.leg_viscous_friction, np.zeros(6))
    assert np.array_equal(paper.leg_coulomb_friction, np.zeros(6))
    assert np.array_equal(paper.leg_coulomb_velocity, np.full(6, 1e-3))   # the default v_c
    model = model_from_dict(_edit(lambda d: d['actuator'].update(
        leg_viscous_friction=12.5, leg_coulomb_friction=[1, 2, 3, 4, 5, 6],
        leg_coulomb_velocity=0.002)))
    assert np.array_equal(model.leg_viscous_friction, np.full(6, 12.5))
    assert np.array_equal(model.leg_coulomb_friction, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    assert np.array_equal(model.leg_coulomb_velocity, np.full(6, 0.002))
    assert model.leg_viscous_friction.shape == (6,)


def test_leg_friction_is_the_formula():
    """Compute F_v·q̇4 + F_c·tanh(q̇4/v_c) leg by leg, on (6,) and (N, 6), as by hand."""
    model = model_from_dict(_edit(lambda d: d['actuator'].update(
        leg_viscous_friction=[10.0, 20.0, 0.0, 0.0, 5.0, 1.0],
        leg_coulomb_friction=[0.0, 0.0, 2.0, 3.0, 1.0, 1.0],
        leg_coulomb_velocity=[1.0, 1.0, 0.01, 0.02, 0.5, 0.5])))
    qd4 = np.array([0.1, -0.2, 0.01, -0.02, 0.0, 0.5])
    by_hand = np.array([1.0, -4.0, 2.0 * np.tanh(1.0), -3.0 * np.tanh(1.0), 0.0,
                        0.5 + np.tanh(1.0)])
    np.testing.assert_allclose(leg_friction(model, qd4), by_hand, rtol=1e-15, atol=0)
    table = np.stack([qd4, -qd4, np.zeros(6)])
    np.testing.assert_allclose(leg_friction(model, table), [by_hand, -by_hand, np.zeros(6)],
                               rtol=1e-15, atol=0)
    assert not np.any(leg_friction(default_model(), table))     # the paper model: none


def test_a_modified_model_by_dataclasses_replace():
    """dataclasses.replace makes a new model; friction given as one number becomes (6,)."""
    import dataclasses
    paper = default_model()
    model = dataclasses.replace(paper, leg_viscous_friction=3.0)
    assert np.array_equal(model.leg_viscous_friction, np.full(6, 3.0)) and model != paper
    assert np.array_equal(leg_friction(model, np.ones(6)), np.full(6, 3.0))
    assert dataclasses.replace(model, leg_viscous_friction=0.0) == paper
