"""
Base parameters: which combinations of π the actuator forces determine (issue 20, item 2).

On a rich excitation (``excitation``: a smooth random motion inside the workspace, a few
thousand setpoints) the regressor Y's columns, each scaled to unit norm, go through a QR
decomposition with column pivoting (scipy.linalg.qr).  Its numerical rank r counts the
|R_kk| above ``tolerance`` (default RANK_TOLERANCE: the columns are unit vectors, so this
is the relative size of the part of a column that the earlier ones do not explain; the
forces are exact to ~1e-15 relative, far below it, and a real dependency sits there, while
the weakest identifiable combination of the paper model stands orders above it).
The first r pivot columns are the base columns (pivoting takes, each step, the column
least explained by those before it: a better conditioned choice than the first independent
ones in the order of the names, by a factor of 300 on the paper model's payload and links);
every other column is, to that tolerance, a combination of them, Y_dep = Y_base·K, so that

    Y·π = Y_base·π_base,   π_base = π_independent + K·π_dependent   (= ``matrix``·π).

A column of norm below the tolerance (times the largest column norm) is a parameter that
moves no force at all: ``unidentifiable``.  The combinations are printed by name, e.g.
``L4.mz + 0.5*L3.m``, and the condition number is that of the base columns scaled to unit
norm (the identification's figure of merit; doc/regressor.md).

Core (no ROS): imports ``inertial_parameters``, ``model``, ``rotation``, ``trajectory``;
numpy and scipy.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import Model
from .rotation import matrix_to_quaternion
from .trajectory import state_from_rpy

#: |R_kk| of a unit-norm column below this: the column depends on the earlier ones.
RANK_TOLERANCE = 1e-8
#: A coefficient of a combination below this (relative to the largest) is not printed.
COEFFICIENT_TOLERANCE = 1e-9
#: The excitation: each of x, y, z, roll, pitch, yaw a sum of this many sinusoids, their
#: amplitudes (m, rad; the sum within the paper model's workspace) and frequencies (Hz).
EXCITATION_TERMS = 3
EXCITATION_AMPLITUDE = (0.006, 0.006, 0.004, 0.02, 0.02, 0.03)
EXCITATION_FREQUENCIES = (0.2, 2.5)
EXCITATION_DURATION = 20.0


@dataclass(frozen=True)
class BaseParameters:
    """The identifiable combinations of a regressor's parameters (module docstring)."""

    names: tuple                # every parameter (p,)
    rank: int                   # r, the number of base parameters
    independent: tuple          # the base columns' indices into names (r,)
    combinations: tuple         # each base parameter as text, e.g. 'L4.mz + 0.5*L3.m' (r,)
    unidentifiable: tuple       # the names whose columns are zero (they move no force)
    dependent: tuple            # the other names that only appear within combinations
    condition_number: float     # of the base columns scaled to unit norm
    matrix: np.ndarray          # (r, p): π_base = matrix·π
    tolerance: float

    @property
    def base_names(self) -> tuple:
        """Return the names of the base columns (the lead parameter of each combination)."""
        return tuple(self.names[k] for k in self.independent)

    def base_columns(self, regressor_matrix) -> np.ndarray:
        """Return Y_base (…, r) of a regressor matrix of these parameters."""
        return np.asarray(regressor_matrix)[:, list(self.independent)]

    def base_values(self, values) -> np.ndarray:
        """Return π_base of the parameter values π."""
        return self.matrix @ np.asarray(values, dtype=float)


def base_parameters(matrix, names, tolerance: float | None = None) -> BaseParameters:
    """Return the base parameters of a regressor matrix Y (M, p) with the names of its columns."""
    from scipy.linalg import qr, solve_triangular
    matrix = np.asarray(matrix, dtype=float)
    names = tuple(names)
    if matrix.ndim != 2 or matrix.shape[1] != len(names):
        raise ValueError(f'a matrix of {len(names)} columns (one a name) expected, got shape '
                         f'{matrix.shape}')
    if not np.all(np.isfinite(matrix)):
        raise ValueError('the regressor matrix has non-finite values')
    tolerance = RANK_TOLERANCE if tolerance is None else float(tolerance)
    if not 0 < tolerance < 1:
        raise ValueError(f'tolerance must be in (0, 1), got {tolerance!r}')
    norms = np.linalg.norm(matrix, axis=0)
    largest = norms.max() if norms.size else 0.0
    if not largest > 0:
        raise ValueError('the regressor matrix is zero: nothing is excited')
    moving = np.flatnonzero(norms > tolerance * largest)
    zero = [k for k in range(len(names)) if k not in set(moving)]
    scaled = matrix[:, moving] / norms[moving]
    triangle, pivots = qr(scaled, mode='r', pivoting=True)
    diagonal = np.abs(np.diagonal(triangle))
    rank = int(np.count_nonzero(diagonal > tolerance * diagonal[0]))
    lead = np.sort(pivots[:rank])                  # the base columns, in the names' order
    rest = np.setdiff1d(np.arange(len(moving)), lead)
    basis, upper = qr(scaled[:, lead], mode='economic')
    k_scaled = solve_triangular(upper, basis.T @ scaled[:, rest])   # Y_rest = Y_lead·K
    lead, rest = moving[lead], moving[rest]
    coefficients = k_scaled * norms[rest][None, :] / norms[lead][:, None]
    reduction = np.zeros((rank, len(names)))
    reduction[np.arange(rank), lead] = 1.0
    reduction[:, rest] = coefficients
    combinations = tuple(_combination(names, lead[i], rest, coefficients[i])
                         for i in range(rank))
    singular = np.linalg.svd(matrix[:, lead] / norms[lead], compute_uv=False)
    return BaseParameters(names=names, rank=rank, independent=tuple(int(k) for k in lead),
                          combinations=combinations,
                          unidentifiable=tuple(names[k] for k in zero),
                          dependent=tuple(names[k] for k in sorted(rest)),
                          condition_number=float(singular[0] / singular[-1]),
                          matrix=reduction, tolerance=tolerance)


def _combination(names, lead, rest, coefficients) -> str:
    """Return 'lead + c*name − …' of one base parameter (the tiny coefficients left out)."""
    text = names[lead]
    scale = max(1.0, np.abs(coefficients).max(initial=0.0))
    for k in np.argsort(-np.abs(coefficients)):
        value = coefficients[k]
        if abs(value) <= COEFFICIENT_TOLERANCE * scale:
            continue
        sign = '-' if value < 0 else '+'
        magnitude = abs(value)
        factor = '' if np.isclose(magnitude, 1.0, rtol=1e-9, atol=0) else f'{magnitude:.6g}*'
        text += f' {sign} {factor}{names[rest[k]]}'
    return text


def excitation(model: Model, count: int = 4000, seed: int = 0,
               duration: float = EXCITATION_DURATION):
    """
    Return a smooth random motion about home as solve_batch's arguments (no wrench).

    (positions, quaternions (x, y, z, w), twists, accels, wrenches) of ``count`` setpoints
    over ``duration`` s: each of x, y, z, roll, pitch, yaw a sum of EXCITATION_TERMS
    sinusoids of random frequency in EXCITATION_FREQUENCIES and phase, amplitudes within
    EXCITATION_AMPLITUDE; the twists and accelerations are its exact derivatives.
    """
    if count < 1:
        raise ValueError(f'count must be ≥ 1, got {count!r}')
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, duration, count)
    frequency = 2 * np.pi * rng.uniform(*EXCITATION_FREQUENCIES, (6, EXCITATION_TERMS))
    phase = rng.uniform(0.0, 2 * np.pi, (6, EXCITATION_TERMS))
    amplitude = (rng.uniform(0.5, 1.0, (6, EXCITATION_TERMS)) / EXCITATION_TERMS
                 * np.asarray(EXCITATION_AMPLITUDE)[:, None])
    angle = frequency[None] * t[:, None, None] + phase[None]
    value = np.sum(amplitude * np.sin(angle), axis=2)
    rate = np.sum(amplitude * frequency * np.cos(angle), axis=2)
    acc = -np.sum(amplitude * frequency ** 2 * np.sin(angle), axis=2)
    positions, quaternions = np.empty((count, 3)), np.empty((count, 4))
    twists, accels = np.empty((count, 6)), np.empty((count, 6))
    for i in range(count):
        state = state_from_rpy(value[i, :3] + model.home_position, rate[i, :3], acc[i, :3],
                               value[i, 3:], rate[i, 3:], acc[i, 3:])
        positions[i], quaternions[i] = state.position, matrix_to_quaternion(state.rotation)
        twists[i], accels[i] = state.twist, state.accel
    return positions, quaternions, twists, accels, np.zeros((count, 6))
