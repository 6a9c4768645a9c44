"""
The kernels' state by name: the model's arrays and a stream's arrays as named tuples.

A kernel takes the model (``ModelArrays``, with its legs' ``LegGeometry``) and a stream of
setpoints (``StreamState``) as one argument each and reads their fields by name: two arrays
of one type cannot be swapped by their order.  Each field's annotation is its numba type;
the entry kernels' signatures are numba.typeof of prototypes (``signature``,
``prototype``), and ``checked`` names the field of a value that has another type.  The
classes are defined at module level so that numba's cache pickles their types by reference.

Python hands an entry kernel a state as its ``fields`` (a plain tuple in the class's own
order: numba types a plain tuple of arrays at a call at the cost of separate arguments, a
named one at several times that), and the kernel makes the named tuple of them again
(``model_arrays``, ``stream_state``, ``leg_geometry``) before it reads anything.

Core (no ROS): imports ``kernel_cache`` (numba's options); numba.
"""
from typing import NamedTuple

import numba
from numba import njit, types
from numba.np.numpy_support import as_dtype
import numpy as np

from .kernel_cache import INNER_OPTIONS

F1, F2, F3, F4 = (types.Array(types.float64, ndim, 'C') for ndim in (1, 2, 3, 4))
I1, I2 = (types.Array(types.int64, ndim, 'C') for ndim in (1, 2))


class LegGeometry(NamedTuple):
    """The model's arrays of the leg kinematics (``kinematics.LegKinematics.geometry``)."""

    base_frames: F3         # (6, 3, 3) B_j in B
    base_points: F2         # (6, 3) O_Bj in B
    platform_frames: F3     # (6, 3, 3) P_j in P
    platform_points: F2     # (6, 3) O_Pj in P
    q_home: F2              # (6, 6) the home configuration, IK's first start
    com_local: F2           # (5, 3) centres of mass of L1…L5 in their frames
    jacobian_scale: F2      # (6, 6) D_r J D_c: the leg Jacobian made dimensionless
    inverse_scale: F2       # (6, 6) D_c⁻¹ J⁻¹ D_r⁻¹: its inverse likewise
    twist_scale: F1         # (6,) the actuator Jacobian's columns likewise
    lengths: F1             # (4,) U_b, U_p, stroke min, stroke max


class ModelArrays(NamedTuple):
    """The model's arrays of the whole setpoint (``dynamics.InverseDynamics``)."""

    legs: LegGeometry
    mass: F1                # (5,) m of L1…L5
    inertia: F3             # (5, 3, 3) their inertia matrices about the centre of mass,
    #                         each in the link's own frame
    platform_mass: types.float64
    platform_com: F1        # (3,) the platform's centre of mass in P
    platform_inertia: F2    # (3, 3) its inertia matrix about the centre of mass, in P
    leg_viscous_friction: F1    # (6,) F_v of each leg (model.leg_friction)
    leg_coulomb_friction: F1    # (6,) F_c
    leg_coulomb_velocity: F1    # (6,) v_c
    src: I1                 # A's sparsity pattern (system_layout.sparsity_pattern)
    sign: F1
    indices: I1
    indptr: I1
    settings: F1            # rtol, max_actuator_force (settable between setpoints)
    solver: types.int64     # newton_euler.GMRES, DIRECT or BLOCK
    exact: types.boolean    # the formulation: exact (156 unknowns) or paper (150)


class StreamState(NamedTuple):
    """A stream's state (warm starts) and work arrays; the kernel fills them in place."""

    q_warm: F2              # (6, 6) the last IK solution
    inverse_warm: F3        # (6, 6, 6) its inverse leg Jacobians
    q_history: F2           # (3, 36) the last IK solutions, flat
    counters: I1            # newton_euler.COUNTERS (HISTORY, PRECONDITIONED, …)
    history: F2             # (3, size) the last solutions x
    joint_origins: F3       # (6, 5, 3) the preconditioner: r_k of the joint blocks,
    joint_axes: F4          # (6, 5, 3, 3) R_k,
    leg_lu: F3              # (6, 5, 5) the LU of each leg's reduced system,
    leg_pivots: I2          # (6, 5) its pivots,
    leg_n: F2               # (6, 5) n = R⁻¹ e_5,
    platform_lu: F2         # (6, 6) the LU of the platform's system,
    platform_pivots: I1     # (6,) its pivots
    data: F1                # A's values (CSC, in the pattern's order)
    rhs: F1                 # b

    @property
    def preconditioner(self) -> tuple:
        """Return the preconditioner's arrays in the order of newton_euler.block_factor's."""
        return (self.joint_origins, self.joint_axes, self.leg_lu, self.leg_pivots,
                self.leg_n, self.platform_lu, self.platform_pivots)


def prototype(cls):
    """Return an instance of a state class with empty arrays of every field's type."""
    values = {}
    for name in cls._fields:
        kind = cls.__annotations__[name]
        if isinstance(kind, type) and issubclass(kind, tuple):
            values[name] = prototype(kind)
        elif isinstance(kind, types.Array):
            values[name] = np.empty((0,) * kind.ndim, dtype=as_dtype(kind.dtype))
        else:                                    # a scalar: numba's type of its zero
            values[name] = as_dtype(kind).type(0).item()
    return cls(**values)


_KERNEL_TYPES = {}


def kernel_type(cls):
    """Return numba's type of a state class (numba.typeof of its prototype)."""
    if cls not in _KERNEL_TYPES:
        _KERNEL_TYPES[cls] = numba.typeof(prototype(cls))
    return _KERNEL_TYPES[cls]


def signature(return_type, *prototypes):
    """Return the kernel signature return_type(numba.typeof(p) for each prototype p)."""
    return return_type(*(numba.typeof(value) for value in prototypes))


def checked(value):
    """Return value, a state tuple whose every field has the kernels' type; else TypeError."""
    if numba.typeof(value) != kernel_type(type(value)):
        for name in value._fields:
            field, kind = getattr(value, name), type(value).__annotations__[name]
            if isinstance(kind, type) and issubclass(kind, tuple):
                checked(field)
            elif numba.typeof(field) != kind:
                raise TypeError(f'{type(value).__name__}.{name} must be {kind}, got '
                                f'{numba.typeof(field)}')
    return value


def fields(state) -> tuple:
    """Return a state's fields as a plain tuple in its class's order (nested states too)."""
    return tuple(fields(value) if isinstance(value, tuple) else value for value in state)


@njit(**INNER_OPTIONS)
def leg_geometry(legs_fields):
    """Return the LegGeometry of its ``fields``, inside a kernel."""
    return LegGeometry(*legs_fields)


@njit(**INNER_OPTIONS)
def model_arrays(model_fields):
    """Return the ModelArrays of its ``fields``, inside a kernel."""
    return ModelArrays(LegGeometry(*model_fields[0]), *model_fields[1:])


@njit(**INNER_OPTIONS)
def stream_state(stream_fields):
    """Return the StreamState of its ``fields``, inside a kernel."""
    return StreamState(*stream_fields)
