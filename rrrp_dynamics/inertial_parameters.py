"""
The parameters the dynamics is linear in: names, sets, the vector π of a model and back.

A rigid body B (L1…L5 of every leg alike, and MP, the platform with what it carries) has ten:
its mass m, its first moments m·c (c the centre of mass in B's own frame) and the elements of
its inertia matrix about the ORIGIN of that frame, in that frame::

    B.m, B.mx, B.my, B.mz, B.Ixx, B.Iyy, B.Izz, B.Ixy, B.Ixz, B.Iyz

(I_O = I_C + m·(cᵀc·1 − c·cᵀ); Ixy… are the matrix's elements, −∫xy dm, as URDF's ``ixy``).
The Newton–Euler equations are linear in these (doc/regressor.md).  The leg friction at the
actuator adds ``leg<j>.Fv`` (viscous, N·s/m) and ``leg<j>.Fc`` (Coulomb, N) per leg, and the
ball-screw drive ``drive.Jm``, ``drive.bm``, ``drive.tau_c`` (rotor inertia, viscous and
Coulomb friction at the motor).  The sets, by name (PARAMETER_SETS): ``payload`` (MP's 10),
``links`` (L1…L5's 50), ``friction`` (12), ``drive`` (3).

Core (no ROS): imports ``model`` (and ``drive`` through it); numpy.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .model import LinkInertia, Model, N_LEGS

#: The ten parameters of one body, in order.
BODY_PARAMETERS = ('m', 'mx', 'my', 'mz', 'Ixx', 'Iyy', 'Izz', 'Ixy', 'Ixz', 'Iyz')
#: (row, column) of the inertia elements Ixx, Iyy, Izz, Ixy, Ixz, Iyz in the 3×3 matrix.
INERTIA_INDEX = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
LEG_LINK_NAMES = ('L1', 'L2', 'L3', 'L4', 'L5')
PLATFORM = 'MP'
#: The drive's parameters: rotor inertia J_m, viscous b_m and Coulomb τ_c friction (motor).
DRIVE_PARAMETERS = ('Jm', 'bm', 'tau_c')
_DRIVE_FIELDS = {'Jm': 'rotor_inertia', 'bm': 'viscous_friction', 'tau_c': 'coulomb_friction'}
_FRICTION_FIELDS = {'Fv': 'leg_viscous_friction', 'Fc': 'leg_coulomb_friction'}
#: Every set's bodies (or kind), by name.
PARAMETER_SETS = {'payload': (PLATFORM,), 'links': LEG_LINK_NAMES, 'friction': (),
                  'drive': ()}


def body_names(body: str) -> tuple:
    """Return the ten parameter names of one body, e.g. ``L4.mz``."""
    return tuple(f'{body}.{name}' for name in BODY_PARAMETERS)


def set_names(name: str) -> tuple:
    """Return the parameter names of one set (PARAMETER_SETS)."""
    if name == 'friction':
        return tuple(f'leg{j + 1}.{kind}' for kind in _FRICTION_FIELDS for j in range(N_LEGS))
    if name == 'drive':
        return tuple(f'drive.{key}' for key in DRIVE_PARAMETERS)
    return tuple(n for body in PARAMETER_SETS[name] for n in body_names(body))


def parameter_sets(params) -> tuple:
    """
    Return the set names of ``params`` (a sequence of names or 'payload,friction'), checked.

    ValueError names an unknown set (and the known ones), a repeated one, or none at all.
    """
    if isinstance(params, str):
        params = [part.strip() for part in params.split(',')]
    try:
        params = tuple(params)
    except TypeError:
        raise ValueError(f'params must be parameter set names, got {params!r}') from None
    if not params:
        raise ValueError(f'params names no parameter set (known: {", ".join(PARAMETER_SETS)})')
    for name in params:
        if name not in PARAMETER_SETS:
            raise ValueError(f'unknown parameter set {name!r} (known: '
                             f'{", ".join(PARAMETER_SETS)})')
    repeated = [name for name in PARAMETER_SETS if params.count(name) > 1]
    if repeated:
        raise ValueError(f'parameter set {repeated[0]!r} given twice')
    return params


def parameter_names(params) -> tuple:
    """Return the names of the parameters of the sets ``params``, in the sets' order."""
    return tuple(name for kind in parameter_sets(params) for name in set_names(kind))


def _shift(mass: float, com) -> np.ndarray:
    """Return m·(cᵀc·1 − c·cᵀ): the parallel-axis term from the centre of mass to c = 0."""
    com = np.asarray(com, dtype=float)
    return mass * (np.dot(com, com) * np.eye(3) - np.outer(com, com))


def body_vector(link: LinkInertia) -> np.ndarray:
    """Return a body's ten parameters (m, m·c, the elements of I_O) of its LinkInertia."""
    origin = np.asarray(link.inertia, dtype=float) + _shift(link.mass, link.com)
    return np.array([link.mass, *(link.mass * np.asarray(link.com, dtype=float)),
                     *(origin[row, column] for row, column in INERTIA_INDEX)])


def body_inertia(values) -> LinkInertia:
    """
    Return the LinkInertia of ten body parameters (I_C = I_O − m·(cᵀc·1 − c·cᵀ)).

    ValueError when the mass is not positive (a body without a centre of mass).
    """
    values = np.asarray(values, dtype=float)
    mass = float(values[0])
    if not mass > 0:
        raise ValueError(f'a body of mass {mass!r} has no centre of mass (need m > 0)')
    com = values[1:4] / mass
    return LinkInertia(mass, com, _matrix_of(values[4:]) - _shift(mass, com))


def _matrix_of(elements) -> np.ndarray:
    """Return the symmetric matrix of the elements Ixx, Iyy, Izz, Ixy, Ixz, Iyz."""
    matrix = np.zeros((3, 3))
    for value, (row, column) in zip(elements, INERTIA_INDEX):
        matrix[row, column] = matrix[column, row] = value
    return matrix


def parameter_vector(model: Model, params) -> np.ndarray:
    """Return π of the sets ``params`` of a model (parameter_names' order)."""
    parts = []
    for kind in parameter_sets(params):
        if kind == 'friction':
            parts += [np.asarray(getattr(model, field), dtype=float).reshape(N_LEGS)
                      for field in _FRICTION_FIELDS.values()]
        elif kind == 'drive':
            parts.append(np.array([getattr(_drive(model), field)
                                   for field in _DRIVE_FIELDS.values()], float))
        else:
            parts += [body_vector(model.links[body]) for body in PARAMETER_SETS[kind]]
    return np.concatenate(parts)


def model_with_parameters(model: Model, params, values) -> Model:
    """Return the model with the parameters of ``params`` set to ``values`` (a new Model)."""
    kinds = parameter_sets(params)
    values = _values(kinds, values)
    changes, links, at = {}, dict(model.links), 0
    for kind in kinds:
        size = len(set_names(kind))
        part = values[at:at + size]
        at += size
        if kind == 'friction':
            for index, field in enumerate(_FRICTION_FIELDS.values()):
                changes[field] = part[index * N_LEGS:(index + 1) * N_LEGS].copy()
        elif kind == 'drive':
            changes['drive'] = dataclasses.replace(
                _drive(model), **{field: float(value)
                                  for field, value in zip(_DRIVE_FIELDS.values(), part)})
        else:
            for index, body in enumerate(PARAMETER_SETS[kind]):
                links[body] = body_inertia(part[10 * index:10 * (index + 1)])
    return dataclasses.replace(model, links=links, **changes)


def physical_problems(params, values) -> list[str]:
    """
    Return why the parameter values are not those of a physical machine ([] when they are).

    Each reason names the body (or leg, or the drive) and what is wrong: mass ≤ 0, the
    inertia about the centre of mass not positive definite, its principal moments breaking
    the triangle inequality (each ≤ the sum of the other two), a friction (or the rotor
    inertia) < 0.
    """
    kinds = parameter_sets(params)
    values = _values(kinds, values)
    names = parameter_names(kinds)
    problems, at = [], 0
    for kind in kinds:
        size = len(set_names(kind))
        part, part_names = values[at:at + size], names[at:at + size]
        at += size
        if kind in ('friction', 'drive'):
            problems += [f'{name} = {value:.6g} < 0' for name, value in zip(part_names, part)
                         if not value >= 0]
            continue
        for index, body in enumerate(PARAMETER_SETS[kind]):
            problems += _body_problems(body, part[10 * index:10 * (index + 1)])
    return problems


def _body_problems(body: str, values) -> list[str]:
    mass = float(values[0])
    if not mass > 0:
        return [f'{body}: mass {body}.m = {mass:.6g} kg ≤ 0']
    com = values[1:4] / mass
    moments = np.linalg.eigvalsh(_matrix_of(values[4:]) - _shift(mass, com))  # ascending
    if not np.all(np.isfinite(moments)):
        return [f'{body}: inertia not finite']
    if not moments[0] > 0:
        return [f'{body}: inertia about the centre of mass not positive definite '
                f'(principal moments {moments[0]:.6g}, {moments[1]:.6g}, {moments[2]:.6g} '
                'kg·m²)']
    if moments[2] > moments[0] + moments[1]:
        return [f'{body}: triangle inequality broken: the largest principal moment '
                f'{moments[2]:.6g} exceeds the sum of the other two '
                f'{moments[0] + moments[1]:.6g} kg·m² (not a rigid body)']
    return []


def _values(kinds, values) -> np.ndarray:
    values = np.asarray(values, dtype=float)
    expected = len(parameter_names(kinds))
    if values.shape != (expected,):
        raise ValueError(f'{expected} parameter values expected for {", ".join(kinds)}, got '
                         f'shape {values.shape}')
    return values


def _drive(model: Model):
    if model.drive is None:
        raise ValueError(f'the parameter set drive needs a drive: the model {model.source} '
                         'has no actuator.drive section')
    return model.drive
