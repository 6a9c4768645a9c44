"""
The manipulator model: parameters of spec §2–4, the YAML loader and its validation.

``default_model()`` is the spec's (paper) model without any file; ``load_model(path)`` reads a
file of the form of ``config/paper_6rrrprr.yaml`` and refuses anything it cannot use with a
``ModelError`` that names the file, the key and the reason.  Derived geometry (joint points,
the fixed frames B_j and P_j, the home joint values) is computed once per model.
``model_document(model)`` is the mapping of the file's form again (``model_from_dict`` of it
equals the model); ``leg_friction`` is the legs' friction law at the actuator joint.

Core (no ROS): imports ``errors`` and ``drive`` only (and numpy, pyyaml).
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields
from functools import cached_property
import math
from pathlib import Path

import numpy as np
import yaml

from .drive import Drive, DRIVE_KEYS, OPTIONAL_DRIVE_KEYS
from .errors import ModelError

LINK_NAMES = ('L1', 'L2', 'L3', 'L4', 'L5', 'MP')
N_LEGS = 6
E_Z = np.array([0.0, 0.0, 1.0])
#: The elements of a link's ``inertia`` in the model file: the three moments, then the three
#: products of inertia as elements of the matrix (−∫xy dm: URDF's ixy, MJCF's fullinertia).
INERTIA_ELEMENTS = ('Ixx', 'Iyy', 'Izz', 'Ixy', 'Ixz', 'Iyz')
#: (row, column) of each of INERTIA_ELEMENTS in the 3×3 matrix.
_INERTIA_INDEX = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
#: The leg friction at the actuator joint (actuator.*, per leg; issue 20): f = F_v·q̇4 +
#: F_c·tanh(q̇4/v_c) is added to the actuator force f_4jz.  Key -> default.
LEG_FRICTION_KEYS = {'leg_viscous_friction': 0.0,       # F_v (N·s/m, ≥ 0)
                     'leg_coulomb_friction': 0.0,       # F_c (N, ≥ 0)
                     'leg_coulomb_velocity': 1.0e-3}    # v_c (m/s, > 0)
#: Relative round-off allowed in the checks of an inertia matrix's principal moments.
_INERTIA_TOLERANCE = 1e-12


def _arrays_equal(a, b) -> bool:
    """Compare two dataclasses of one type field by field (arrays by value)."""
    if type(a) is not type(b):
        return NotImplemented
    for item in (item for item in fields(a) if item.compare):
        x, y = getattr(a, item.name), getattr(b, item.name)
        if not (np.array_equal(x, y) if isinstance(x, np.ndarray) else x == y):
            return False
    return True


def inertia_matrix(elements) -> np.ndarray:
    """Return the symmetric 3×3 matrix of [Ixx, Iyy, Izz] or [Ixx, Iyy, Izz, Ixy, Ixz, Iyz]."""
    matrix = np.zeros((3, 3))
    for value, (row, column) in zip(elements, _INERTIA_INDEX):
        matrix[row, column] = matrix[column, row] = value
    return matrix


def inertia_elements(matrix) -> list:
    """Return the model file's elements of an inertia matrix: 3 if it is diagonal, else 6."""
    values = [float(matrix[row, column]) for row, column in _INERTIA_INDEX]
    return values if any(values[3:]) else values[:3]


@dataclass(frozen=True, eq=False)
class LinkInertia:
    """
    A rigid body: mass, centre of mass and inertia matrix.

    Mass in kg, centre of mass in its own frame (m), the full symmetric inertia matrix about
    the centre of mass, axes parallel to that frame (kg·m², shape (3, 3); diagonal when the
    model file gives the principal moments [Ixx, Iyy, Izz]).  Equal when every value is.
    """

    mass: float
    com: np.ndarray
    inertia: np.ndarray

    __eq__ = _arrays_equal


def _per_leg(value) -> np.ndarray:
    """Return a leg parameter as a new float array (6,): one number for every leg, or six."""
    return np.array(np.broadcast_to(np.asarray(value, dtype=float), (N_LEGS,)))


@dataclass(frozen=True, eq=False)
class Model:
    """All parameters of spec §2–4 (lengths m, angles rad, masses kg)."""

    base_joint_height: float       # H_h
    platform_joint_depth: float    # H_p
    home_height: float             # H
    base_radius: float             # r_b
    platform_radius: float         # r_p
    base_pair_angle: float         # θ_b (rad)
    platform_pair_angle: float     # θ_p (rad)
    base_offset: float             # U_b (D–H a_2)
    platform_offset: float         # U_p (D–H a_6 = −U_p)
    stroke: tuple[float, float]    # limits of the actuator joint q4 (m)
    max_actuator_force: float      # plausibility bound on |f_4jz| (N)
    gravity: np.ndarray            # default g in B (m/s²)
    links: dict = field(repr=False)  # name -> LinkInertia, names LINK_NAMES
    source: str = field(default='<default model>', compare=False)   # where it was read
    drive: Drive | None = None     # actuator.drive: the legs' ball-screw drive (None: none)
    # The legs' friction at the actuator joint, arrays (6,) (LEG_FRICTION_KEYS, their
    # defaults; ``leg_friction``); distinct from the drive's motor-side friction.
    leg_viscous_friction: np.ndarray = LEG_FRICTION_KEYS['leg_viscous_friction']
    leg_coulomb_friction: np.ndarray = LEG_FRICTION_KEYS['leg_coulomb_friction']
    leg_coulomb_velocity: np.ndarray = LEG_FRICTION_KEYS['leg_coulomb_velocity']

    __eq__ = _arrays_equal      # every parameter equal (``source`` aside)

    def __post_init__(self):
        # One number or six (dataclasses.replace passes what it is given): arrays (6,).
        for key in LEG_FRICTION_KEYS:
            object.__setattr__(self, key, _per_leg(getattr(self, key)))

    # ----- derived geometry (spec §2) -------------------------------------------------
    @cached_property
    def _pair_angles(self):
        j = np.arange(N_LEGS)
        k = j // 2
        s = np.where(j % 2 == 0, -1.0, 1.0)          # s_j = −1 for odd (1-based) legs
        phi_b = np.deg2rad(120.0) * k + s * self.base_pair_angle / 2
        phi_p = np.deg2rad(120.0) * k + s * self.platform_pair_angle / 2
        return phi_b, phi_p

    @cached_property
    def base_points(self) -> np.ndarray:
        """O_Bj in B, shape (6, 3)."""
        phi_b, _ = self._pair_angles
        r = self.base_radius
        return np.stack([r * np.cos(phi_b), r * np.sin(phi_b),
                         np.full(N_LEGS, self.base_joint_height)], axis=1)

    @cached_property
    def platform_points(self) -> np.ndarray:
        """O_Pj in P, shape (6, 3)."""
        _, phi_p = self._pair_angles
        r = self.platform_radius
        return np.stack([r * np.cos(phi_p), r * np.sin(phi_p),
                         np.full(N_LEGS, -self.platform_joint_depth)], axis=1)

    @cached_property
    def home_position(self) -> np.ndarray:
        return np.array([0.0, 0.0, self.home_height])

    @cached_property
    def _home_leg_vectors(self):
        d = self.home_position + self.platform_points - self.base_points
        return d / np.linalg.norm(d, axis=1, keepdims=True), np.linalg.norm(d, axis=1)

    @cached_property
    def leg_length_home(self) -> np.ndarray:
        """L_home = |O_Pj − O_Bj| at home, per leg (m)."""
        return self._home_leg_vectors[1]

    @cached_property
    def base_frames(self) -> np.ndarray:
        """Rotation of B_j in B (columns x, y, z), shape (6, 3, 3): x = u_j, z ∥ e_z × u_j."""
        u = self._home_leg_vectors[0]
        z = np.cross(E_Z, u)
        z /= np.linalg.norm(z, axis=1, keepdims=True)
        return np.stack([u, np.cross(z, u), z], axis=2)

    @cached_property
    def platform_frames(self) -> np.ndarray:
        """Rotation of P_j in P, shape (6, 3, 3): x = −u_j, z ∥ u_j × e_z."""
        u = self._home_leg_vectors[0]
        z = np.cross(u, E_Z)
        z /= np.linalg.norm(z, axis=1, keepdims=True)
        return np.stack([-u, np.cross(z, -u), z], axis=2)

    @cached_property
    def q_home(self) -> np.ndarray:
        """Joint values at home, shape (6, 6): (0, 90°, 0, L_home − U_b − U_p, −90°, 0)."""
        q = np.tile([0.0, math.pi / 2, 0.0, 0.0, -math.pi / 2, 0.0], (N_LEGS, 1))
        q[:, 3] = self.leg_length_home - self.base_offset - self.platform_offset
        return q

    def link(self, name: str) -> LinkInertia:
        return self.links[name]


def leg_friction(model: Model, qd4) -> np.ndarray:
    """
    Return the legs' friction forces at the actuator joint (N) at the joint rates q̇4 (m/s).

    f_fric = F_v·q̇4 + F_c·tanh(q̇4/v_c) per leg (issue 20), qd4 of shape (…, 6); the
    compiled kernels add their twin of this formula to the actuator forces f_4jz.
    """
    qd4 = np.asarray(qd4, dtype=float)
    return (model.leg_viscous_friction * qd4
            + model.leg_coulomb_friction * np.tanh(qd4 / model.leg_coulomb_velocity))


# ----- the spec's model ---------------------------------------------------------------
_DEFAULT = {
    'geometry': {
        'base_joint_height': 0.027, 'platform_joint_depth': 0.026, 'home_height': 0.295,
        'base_radius': 0.160, 'platform_radius': 0.125,
        'base_pair_angle': 96.0, 'platform_pair_angle': 24.0,
    },
    'joints': {'base_offset': 0.010, 'platform_offset': 0.010, 'stroke': [0.20, 0.28]},
    'actuator': {'max_force': 1000.0},
    'gravity': [0.0, 0.0, -9.8],
    'links': {
        'L1': {'mass': 0.155, 'com': [0.005, 0.0, 0.0], 'inertia': [2.5e-5, 2.6e-5, 2.6e-5]},
        'L2': {'mass': 2.0, 'com': [0.0, -0.067, 0.0], 'inertia': [3.2e-3, 2.1e-3, 3.2e-3]},
        'L3': {'mass': 0.43, 'com': [0.0, 0.0, 0.133], 'inertia': [8.8e-4, 8.8e-4, 3.0e-5]},
        'L4': {'mass': 0.8, 'com': [0.0, 0.0, -0.066], 'inertia': [1.4e-3, 1.4e-3, 3.2e-5]},
        'L5': {'mass': 0.155, 'com': [-0.005, 0.0, 0.0], 'inertia': [2.5e-5, 2.6e-5, 2.6e-5]},
        'MP': {'mass': 3.5, 'com': [0.0, 0.0, -0.011], 'inertia': [2.5e-2, 2.5e-2, 4.8e-2]},
    },
}


def default_model_dict() -> dict:
    """Return the spec's model as a plain mapping (a fresh copy: callers may edit it)."""
    return yaml.safe_load(yaml.safe_dump(_DEFAULT))


def default_model() -> Model:
    """Return the spec's (paper) model, with no file."""
    return model_from_dict(default_model_dict(), '<default model>')


# ----- loading and validation ---------------------------------------------------------
_SCHEMA = {
    'geometry': ('base_joint_height', 'platform_joint_depth', 'home_height', 'base_radius',
                 'platform_radius', 'base_pair_angle', 'platform_pair_angle'),
    'joints': ('base_offset', 'platform_offset', 'stroke'),
    'actuator': ('max_force', 'drive', *LEG_FRICTION_KEYS),
    'gravity': None,
    'links': LINK_NAMES,
}
_LINK_KEYS = ('mass', 'com', 'inertia')
#: Keys a section may leave out, by section.
_OPTIONAL = {'actuator': ('drive', *LEG_FRICTION_KEYS), 'actuator.drive': OPTIONAL_DRIVE_KEYS}


class _UniqueKeyLoader(yaml.SafeLoader):
    """
    A yaml.SafeLoader that refuses a key given twice in one mapping.

    PyYAML keeps the last one silently: a copy-paste slip would pass unnoticed.
    """


def _unique_mapping(loader, node, deep=False):
    seen = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=True)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None, None, f'duplicate key {key!r}', key_node.start_mark)
        seen.add(key)
    return loader.construct_mapping(node, deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _unique_mapping)


def load_model(path) -> Model:
    """Read and validate a model YAML file (yaml.safe_load only)."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding='utf-8')
    except FileNotFoundError:
        raise ModelError(source, '', 'file not found') from None
    except (OSError, UnicodeDecodeError) as err:
        raise ModelError(source, '', f'cannot read the file ({err})') from None
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader)
    except yaml.YAMLError as err:
        raise ModelError(source, '', f'not valid YAML ({err})'.replace('\n', ' ')) from None
    return model_from_dict(data, source)


def model_from_dict(data, source: str = '<mapping>') -> Model:
    """Validate a mapping of the model file's form and build the Model."""
    v = _Validator(source)
    v.mapping(data, '', tuple(_SCHEMA))
    geometry = v.mapping(data['geometry'], 'geometry', _SCHEMA['geometry'])
    joints = v.mapping(data['joints'], 'joints', _SCHEMA['joints'])
    actuator = v.mapping(data['actuator'], 'actuator', _SCHEMA['actuator'],
                         _OPTIONAL['actuator'])
    links_data = v.mapping(data['links'], 'links', LINK_NAMES)

    g = {k: v.number(geometry[k], f'geometry.{k}') for k in _SCHEMA['geometry']}
    for key in ('base_radius', 'platform_radius', 'home_height'):
        v.check(g[key] > 0, f'geometry.{key}', f'must be > 0, got {g[key]!r}')
    for key in ('base_joint_height', 'platform_joint_depth'):
        v.check(g[key] >= 0, f'geometry.{key}', f'must be ≥ 0, got {g[key]!r}')
    for key in ('base_pair_angle', 'platform_pair_angle'):
        v.check(0 < g[key] < 120, f'geometry.{key}', f'must be in (0, 120) deg, got {g[key]!r}')
    offsets = {k: v.number(joints[k], f'joints.{k}') for k in ('base_offset', 'platform_offset')}
    for key, value in offsets.items():
        v.check(value >= 0, f'joints.{key}', f'offset must be ≥ 0, got {value!r}')
    stroke = v.vector(joints['stroke'], 'joints.stroke', 2)
    v.check(stroke[0] > 0, 'joints.stroke', f'minimum must be > 0, got {stroke[0]!r}')
    v.check(stroke[0] < stroke[1], 'joints.stroke',
            f'limits reversed or empty: [{stroke[0]!r}, {stroke[1]!r}] (need min < max)')
    max_force = v.number(actuator['max_force'], 'actuator.max_force')
    v.check(max_force > 0, 'actuator.max_force', f'must be > 0, got {max_force!r}')
    gravity = v.vector(data['gravity'], 'gravity', 3)
    drive = _drive(v, actuator['drive']) if 'drive' in actuator else None

    friction = {key: _leg_parameter(v, actuator, key) for key in LEG_FRICTION_KEYS}
    links = {}
    for name in LINK_NAMES:
        key = f'links.{name}'
        entry = v.mapping(links_data[name], key, _LINK_KEYS)
        mass = v.number(entry['mass'], f'{key}.mass')
        v.check(mass > 0, f'{key}.mass', f'mass must be > 0, got {mass!r}')
        com = v.vector(entry['com'], f'{key}.com', 3)
        links[name] = LinkInertia(mass, com, _inertia(v, entry['inertia'], f'{key}.inertia'))

    model = Model(
        base_joint_height=g['base_joint_height'], platform_joint_depth=g['platform_joint_depth'],
        home_height=g['home_height'], base_radius=g['base_radius'],
        platform_radius=g['platform_radius'],
        base_pair_angle=math.radians(g['base_pair_angle']),
        platform_pair_angle=math.radians(g['platform_pair_angle']),
        base_offset=offsets['base_offset'], platform_offset=offsets['platform_offset'],
        stroke=(stroke[0], stroke[1]), max_actuator_force=max_force, gravity=gravity,
        links=links, source=source, drive=drive, **friction)
    v.check(model.home_height - model.platform_joint_depth > model.base_joint_height,
            'geometry.home_height', 'the platform joints must be above the base joints at home')
    q4_home = float(model.q_home[0, 3])
    v.check(stroke[0] <= q4_home <= stroke[1], 'joints.stroke',
            f'the home pose needs q4 = {q4_home:.9g} m, outside the stroke limits')
    return model


def _inertia(v, value, key) -> np.ndarray:
    """
    Read a link's inertia: 3 principal moments or 6 elements; a rigid body's or refused.

    The matrix must be positive semi-definite and its principal moments (eigenvalues) obey
    the triangle inequality (each ≤ the sum of the other two), both to a relative round-off
    of _INERTIA_TOLERANCE of the trace.  A diagonal matrix names its moments Ixx, Iyy, Izz.
    """
    v.check(isinstance(value, list) and len(value) in (3, 6), key,
            'must be a list of 3 numbers [Ixx, Iyy, Izz] or of 6 [Ixx, Iyy, Izz, Ixy, Ixz, '
            f'Iyz], got {value!r}')
    elements = [v.number(x, f'{key}[{i}]') for i, x in enumerate(value)]
    matrix = inertia_matrix(elements)
    if not any(elements[3:]):                     # principal axes: the frame's own
        moments, names = elements[:3], INERTIA_ELEMENTS[:3]
        for axis, moment in zip(names, moments):
            v.check(moment >= 0, key, f'principal moment {axis} = {moment!r} is negative')
    else:
        moments = [float(x) for x in np.linalg.eigvalsh(matrix)]      # ascending
        names = ('λ1 (the smallest eigenvalue)', 'λ2', 'λ3 (the largest eigenvalue)')
        slack = _INERTIA_TOLERANCE * abs(float(np.trace(matrix)))
        v.check(moments[0] >= -slack, key,
                f'not positive semi-definite: the principal moment {names[0]} = '
                f'{moments[0]:.6g} is negative (eigenvalues {moments[0]:.6g}, '
                f'{moments[1]:.6g}, {moments[2]:.6g} kg·m²)')
    total = float(np.sum(moments))
    for axis, moment in zip(names, moments):
        v.check(2 * moment <= total * (1 + _INERTIA_TOLERANCE), key,
                f'principal moment {axis} = {moment:.6g} exceeds the sum of the other two '
                f'({total - moment:.6g}) by {2 * moment - total:.3g} kg·m² (triangle '
                'inequality broken: not a rigid body)')
    return matrix


def _leg_parameter(v, actuator, key) -> np.ndarray:
    """Read one of LEG_FRICTION_KEYS: one number or a list of six; its default if absent."""
    value = actuator.get(key, LEG_FRICTION_KEYS[key])
    where = f'actuator.{key}'
    if isinstance(value, list):
        v.check(len(value) == N_LEGS, where,
                f'must be one number or a list of {N_LEGS} (one per leg), got {len(value)}: '
                f'{value!r}')
        values = np.array([v.number(x, f'{where}[{j}]') for j, x in enumerate(value)])
    else:
        values = _per_leg(v.number(value, where))
    for j, x in enumerate(values):
        leg = f'leg {j + 1}: ' if isinstance(value, list) else ''
        if key == 'leg_coulomb_velocity':
            v.check(x > 0, where, f'{leg}must be > 0 (m/s), got {float(x)!r}: the Coulomb term '
                    'F_c·tanh(q̇4/v_c) needs a positive smoothing velocity (a small one '
                    'approaches the sign function)')
        else:
            v.check(x >= 0, where, f'{leg}must be ≥ 0, got {float(x)!r}')
    return values


def model_document(model: Model) -> dict:
    """
    Return the mapping of the model file's form of a model (yaml.safe_dump writes it).

    Angles in degrees as the file has them (each the value whose radians are the model's
    exactly), an inertia as 3 principal moments when the matrix is diagonal, else its 6
    elements; the drive section and the leg friction keys only where the model has them
    (a friction as one number when the six legs' are equal).  ``model_from_dict`` of it
    equals the model.
    """
    links = {name: {'mass': float(link.mass), 'com': [float(x) for x in link.com],
                    'inertia': inertia_elements(link.inertia)}
             for name, link in model.links.items()}
    actuator = {'max_force': float(model.max_actuator_force)}
    if model.drive is not None:
        actuator['drive'] = {key: float(getattr(model.drive, key)) for key in DRIVE_KEYS
                             if getattr(model.drive, key) is not None}
    for key, default in LEG_FRICTION_KEYS.items():
        values = getattr(model, key)
        if np.any(values != default):
            actuator[key] = (float(values[0]) if np.all(values == values[0])
                             else [float(x) for x in values])
    return {
        'geometry': {
            'base_joint_height': float(model.base_joint_height),
            'platform_joint_depth': float(model.platform_joint_depth),
            'home_height': float(model.home_height), 'base_radius': float(model.base_radius),
            'platform_radius': float(model.platform_radius),
            'base_pair_angle': _degrees(model.base_pair_angle),
            'platform_pair_angle': _degrees(model.platform_pair_angle)},
        'joints': {'base_offset': float(model.base_offset),
                   'platform_offset': float(model.platform_offset),
                   'stroke': [float(x) for x in model.stroke]},
        'actuator': actuator,
        'gravity': [float(x) for x in model.gravity],
        'links': links,
    }


def _degrees(angle: float) -> float:
    """Return the degrees d of an angle in rad with math.radians(d) == angle, short if can be."""
    exact = math.degrees(angle)
    candidates = [round(exact, digits) for digits in (6, 9, 12)] + [exact]
    below = above = exact
    for _ in range(4):                          # a few ulps either side
        below, above = math.nextafter(below, -math.inf), math.nextafter(above, math.inf)
        candidates += [below, above]
    return next((d for d in candidates if math.radians(d) == angle), exact)


def _drive(v, data) -> Drive:
    """Read the section actuator.drive: every key required but torque_constant."""
    section = v.mapping(data, 'actuator.drive', DRIVE_KEYS, _OPTIONAL['actuator.drive'])
    values = {k: v.number(section[k], f'actuator.drive.{k}') for k in DRIVE_KEYS
              if k in section}
    positive = ('screw_lead', 'gear_ratio', 'coulomb_velocity', 'torque_constant')
    for key in positive:
        if key in values:
            v.check(values[key] > 0, f'actuator.drive.{key}', f'must be > 0, got {values[key]!r}')
    for key in ('rotor_inertia', 'viscous_friction', 'coulomb_friction'):
        v.check(values[key] >= 0, f'actuator.drive.{key}', f'must be ≥ 0, got {values[key]!r}')
    v.check(0 < values['efficiency'] <= 1, 'actuator.drive.efficiency',
            f'must be in (0, 1], got {values["efficiency"]!r}')
    return Drive(**values)


class _Validator:
    """Checks of one source; every failure raises ModelError(source, key, reason)."""

    def __init__(self, source: str):
        self.source = source

    def check(self, ok: bool, key: str, why: str):
        if not ok:
            raise ModelError(self.source, key, why)

    def mapping(self, value, key: str, expected: tuple, optional: tuple = ()):
        name = key or 'the document'
        if value is None and not key:
            raise ModelError(self.source, '', 'empty file: expected a mapping of sections')
        self.check(isinstance(value, dict), key or '<top level>',
                   f'{name} must be a mapping, got {type(value).__name__}')
        prefix = f'{key}.' if key else ''
        unknown = [k for k in value if k not in expected]
        if unknown:
            raise ModelError(self.source, f'{prefix}{unknown[0]}',
                             f'unknown key (expected one of: {", ".join(expected)})')
        for k in expected:
            self.check(k in value or k in optional, f'{prefix}{k}', 'missing key')
        return value

    def number(self, value, key: str) -> float:
        self.check(isinstance(value, (int, float)) and not isinstance(value, bool), key,
                   f'must be a number, got {type(value).__name__} {value!r}')
        self.check(math.isfinite(value), key, f'must be finite, got {value!r}')
        return float(value)

    def vector(self, value, key: str, size: int) -> np.ndarray:
        self.check(isinstance(value, list) and len(value) == size, key,
                   f'must be a list of {size} numbers, got {value!r}')
        return np.array([self.number(x, f'{key}[{i}]') for i, x in enumerate(value)])
