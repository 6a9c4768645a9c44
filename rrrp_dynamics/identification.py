"""
Identification: the chosen parameter sets of a model fitted to measured actuator forces.

The Newton–Euler equations are linear in the inertial parameters, so the measured forces
are y = Y·π + f_0 + noise with the regressor Y and offset f_0 of the base model
(``InverseDynamics.regressor``; row 6·i + j = sample i, leg j).  ``fit``:

1. which parameters can be identified at all: the base parameters
   (``base_parameters.base_parameters``) of the regressor of a rich reference motion
   (``base_parameters.excitation``: a fixed random six-axis motion about home); the
   parameters outside the independent columns are kept at the base model's values (their
   share goes into the offset), so an independent column's estimate is its base
   combination less the kept parameters' share;
2. whether the data excite them: the independent columns of the data's regressor, scaled
   to unit norm, must have full rank and a condition number below NO_EXCITATION; else the
   fit is refused naming the parameters least excited (a constant pose, too little motion);
3. weighted least squares on the samples before the held-out part (the last ``validate``
   fraction in time, never fitted): an ordinary fit first, then each leg weighted by the
   inverse variance of its residuals in that fit (legs differ in load and sensor noise);
   each parameter's standard deviation from the covariance (AᵀWA)⁻¹ scaled by the weighted
   residual variance;
4. the result's physical consistency (``inertial_parameters.physical_problems``: mass ≤ 0,
   inertia not positive definite, the triangle inequality, friction < 0): a fit with
   problems is not a model (``Fit.problems``; ``cli_identify`` writes nothing then).

The predictions on every sample are Y·π + f_0 of the fitted π, which equals ``solve`` of the
fitted model (the regressor's own test).  ``report_lines`` and ``plot_fit`` make the report.

A tool below ``cli``: imports the core (``dynamics``, ``inertial_parameters``,
``base_parameters``, ``model``, ``trajectory``, ``rotation``) and ``plot`` (its message for
a missing matplotlib); matplotlib when it draws.  No rclpy.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import os
from pathlib import Path
import tempfile

import numpy as np
import yaml

from . import inertial_parameters
from .base_parameters import base_parameters, excitation
from .dynamics import InverseDynamics
from .model import model_document, N_LEGS
from .plot import MATPLOTLIB_MISSING, PlotError

#: The parameter sets ``--params`` may name (the regressor's).
PARAMETER_SETS = ('payload', 'friction', 'links', 'drive')
#: A scaled condition number of the data's identifiable columns beyond this: not excited.
NO_EXCITATION = 1e8
#: Setpoints of the reference motion (base_parameters.excitation) of the structure.
REFERENCE_SAMPLES = 1000


class IdentificationError(ValueError):
    """A fit that cannot be made: the message says why (and what to change)."""


@dataclass
class Fit:
    """A fit of the chosen parameter sets, with everything the report needs."""

    params: tuple                 # the sets, e.g. ('payload', 'friction')
    names: tuple                  # every parameter of the sets
    values: np.ndarray            # fitted (identified) or kept (the base model's)
    sigma: np.ndarray             # standard deviation (NaN: kept, not fitted)
    base_values: np.ndarray       # the base model's
    identified: np.ndarray        # bool: fitted
    combinations: tuple           # (p,) the base combination an identified one carries, or ''
    unidentifiable: tuple         # names that move no force at all (kept)
    condition_number: float       # of the identified columns (weighted, unit norm)
    t: np.ndarray                 # (N,) s
    measured: np.ndarray          # (N, 6)
    predicted: np.ndarray         # (N, 6) by the fitted parameters
    predicted_base: np.ndarray    # (N, 6) by the base model
    fitted_samples: int           # the first fitted_samples are fitted, the rest held out
    quantity: str                 # 'force' (N) or 'current' (A)
    problems: list = field(default_factory=list)   # physical_problems of the result
    model: object = None          # the fitted Model (None with problems)

    @property
    def unit(self) -> str:
        return 'A' if self.quantity == 'current' else 'N'

    def rms(self, predicted=None, part: str = 'fit') -> np.ndarray:
        """Residual RMS per leg, measured − predicted, on the fitted or the held-out part."""
        rows = (slice(0, self.fitted_samples) if part == 'fit'
                else slice(self.fitted_samples, None))
        residual = (self.measured - (self.predicted if predicted is None else predicted))[rows]
        if not len(residual):
            return np.full(N_LEGS, np.nan)
        return np.sqrt(np.mean(residual ** 2, axis=0))


def parse_params(text: str) -> tuple:
    """Return the sets of ``--params payload[,friction,…]`` (ValueError naming a bad one)."""
    names = tuple(dict.fromkeys(name.strip() for name in text.split(',') if name.strip()))
    unknown = [name for name in names if name not in PARAMETER_SETS]
    if unknown or not names:
        raise ValueError(f'{text!r}: a comma-separated list of {", ".join(PARAMETER_SETS)}')
    return names


def regressor_of(dynamics: InverseDynamics, table: np.ndarray, params: tuple, forces=None):
    """
    Return the regressor of a setpoint table in solve's columns (t first), model gravity.

    ``forces`` (N, 6): with the drive set, the measured forces that fix the power flow's
    direction (None: the model's).
    """
    return dynamics.regressor((table[:, 1:4], table[:, 4:8], table[:, 8:14], table[:, 14:20],
                               table[:, 20:26], dynamics.gravity), params, forces=forces)


def structure(dynamics: InverseDynamics, params: tuple):
    """Return the base parameters of ``params`` on the reference motion (BaseParameters)."""
    reference = excitation(dynamics.model, REFERENCE_SAMPLES)
    regressor = dynamics.regressor((*reference, dynamics.gravity), params)
    return base_parameters(regressor.matrix, regressor.names)


def _scaled(matrix: np.ndarray):
    norms = np.linalg.norm(matrix, axis=0)
    return matrix / np.where(norms == 0, 1.0, norms), norms


def _triangle(matrix: np.ndarray, rhs: np.ndarray | None = None):
    """
    Return the SVD (u, s, vt) of R of A's columns scaled to unit norm, their norms, Qᵀb.

    One QR (R only) of the tall [A | b]: the singular values of R are A's, so nothing of
    the size of A but the QR itself is computed.
    """
    scaled, norms = _scaled(matrix)
    columns = matrix.shape[1]
    tall = scaled if rhs is None else np.column_stack([scaled, rhs])
    triangle = np.linalg.qr(tall, mode='r')
    u, s, vt = np.linalg.svd(triangle[:columns, :columns])
    return u, s, vt, norms, None if rhs is None else triangle[:columns, columns]


def _least_squares(triangle):
    """Return (solution, covariance factor (AᵀA)⁻¹, condition number) of min ‖A·x − b‖."""
    u, s, vt, norms, projected = triangle
    norms = np.where(norms == 0, 1.0, norms)
    solution = vt.T @ ((u.T @ projected) / s) / norms
    inverse = (vt.T / s ** 2) @ vt / np.outer(norms, norms)
    return solution, inverse, float(s[0] / s[-1])


def _check_excitation(triangle, names, samples: int):
    """Refuse data whose identifiable columns are (nearly) dependent: no excitation."""
    _, s, vt, norms, _ = triangle
    zero = norms == 0
    condition = np.inf if s[-1] == 0 or zero.any() else s[0] / s[-1]
    if condition <= NO_EXCITATION:
        return
    rank = int(np.sum(s > s[0] / NO_EXCITATION))
    if zero.any():
        weakest = [names[k] for k in np.flatnonzero(zero)]
    else:
        direction = np.abs(vt[-1])
        weakest = [names[k] for k in np.argsort(direction)[::-1] if direction[k] > 0.3]
    more = len(weakest) - 8
    listed = ', '.join(weakest[:8]) + (f' and {more} more' if more > 0 else '')
    raise IdentificationError(
        f'no excitation: the {samples} fitted samples do not excite {listed} (the '
        f'regressor of the {len(names)} identifiable parameters has rank {rank}, condition '
        f'number {condition:.3g} beyond {NO_EXCITATION:g}: a constant pose or too little '
        'motion; record a richer motion, e.g. rrrp-dynamics excite)')


def fit(model, data, params: tuple, validate: float = 0.2) -> Fit:
    """
    Fit the parameter sets ``params`` of ``model`` to ``data`` (identify_input's).

    ``validate``: the last fraction of the samples in time is held out (not fitted).
    Raises IdentificationError when the data cannot identify them.
    """
    if not 0 <= validate < 1:
        raise IdentificationError(f'--validate must be in [0, 1), got {validate!r}')
    dynamics = InverseDynamics(model)
    base = structure(dynamics, params)
    names = tuple(inertial_parameters.parameter_names(params))
    base_values = np.asarray(inertial_parameters.parameter_vector(model, params), float)
    identified = np.zeros(len(names), bool)
    identified[list(base.independent)] = True
    regressor = regressor_of(dynamics, data.table, params,
                             data.forces if 'drive' in params else None)
    quantity = regressor.measured
    measured = data.currents if quantity == 'current' else data.forces
    if measured is None:
        raise IdentificationError(f'the fit needs the measured {quantity}s (columns '
                                  + ('i1…i6 (A)' if quantity == 'current' else 'f1…f6 (N)')
                                  + ')')
    samples = len(data)
    fitted = samples - int(round(validate * samples))
    columns = np.flatnonzero(identified)
    if fitted * N_LEGS < 2 * len(columns) or fitted < 2:
        raise IdentificationError(f'too few samples: {fitted} fitted (of {samples}) for '
                                  f'{len(columns)} parameters')
    matrix = np.asarray(regressor.matrix)
    offset = np.asarray(regressor.offset) + matrix[:, ~identified] @ base_values[~identified]
    rows = slice(0, fitted * N_LEGS)
    a, b = matrix[rows][:, columns], measured.reshape(-1)[rows] - offset[rows]
    ordinary = _triangle(a, b)
    _check_excitation(ordinary, [names[k] for k in columns], fitted)
    # An ordinary fit, then each leg weighted by 1/σ_j² of its residuals.
    solution = _least_squares(ordinary)[0]
    legs = np.tile(np.arange(N_LEGS), fitted)
    dof = max(fitted * N_LEGS - len(columns), 1)
    sigma_leg = _leg_sigma(b - a @ solution, legs, dof)
    weights = 1.0 / sigma_leg[legs]
    solution, inverse, condition = _least_squares(_triangle(a * weights[:, None],
                                                            b * weights))
    residual = (b - a @ solution) * weights
    scale = float(residual @ residual) / dof
    values, sigma = base_values.copy(), np.full(len(names), np.nan)
    values[columns] = solution
    sigma[columns] = np.sqrt(np.diag(inverse) * scale)
    predicted = (matrix @ values + regressor.offset).reshape(samples, N_LEGS)
    predicted_base = (matrix @ base_values + regressor.offset).reshape(samples, N_LEGS)
    problems = list(inertial_parameters.physical_problems(params, values))
    combination = dict(zip(base.independent, base.combinations))
    combinations = tuple(combination.get(k, '') for k in range(len(names)))
    result = Fit(params, names, values, sigma, base_values, identified, combinations,
                 tuple(base.unidentifiable), condition, data.t, measured, predicted,
                 predicted_base, fitted, quantity, problems)
    if not problems:
        result.model = inertial_parameters.model_with_parameters(model, params, values)
    return result


def _leg_sigma(residual: np.ndarray, legs: np.ndarray, dof: int) -> np.ndarray:
    """Return the standard deviation of each leg's residuals (degrees of freedom shared)."""
    squares = np.bincount(legs, residual ** 2, N_LEGS)
    sigma = np.sqrt(squares / (dof / N_LEGS))
    floor = max(float(sigma.max()) * 1e-6, 1e-300)
    return np.maximum(sigma, floor)


# ----- the fitted model ------------------------------------------------------------------
def write_model(fit_result: Fit, path: Path, header: str = ''):
    """Write the fitted model (model_document, yaml.safe_dump) atomically, ``header`` first."""
    path = Path(path)
    text = yaml.safe_dump(model_document(fit_result.model), sort_keys=False)
    comment = ''.join(f'# {line}\n' if line else '#\n' for line in header.splitlines())
    handle, temporary = tempfile.mkstemp(prefix=f'.{path.name}.', suffix='.partial',
                                         dir=path.parent if str(path.parent) else '.')
    try:
        with os.fdopen(handle, 'w', encoding='utf-8') as stream:
            stream.write(comment + text)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(temporary, 0o666 & ~umask)
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


# ----- the report ------------------------------------------------------------------------
def parameter_lines(fit_result: Fit) -> list:
    """Return a line a parameter: name, fitted value ± σ (or kept), the base model's."""
    lines = [f'{"parameter":<14} {"fitted":>14} {"± σ":>11} {"base model":>14}']
    for k, name in enumerate(fit_result.names):
        base = fit_result.base_values[k]
        if fit_result.identified[k]:
            text = fit_result.combinations[k]
            note = f'  (base parameter {text})' if text and text != name else ''
            lines.append(f'{name:<14} {fit_result.values[k]:14.6g} {fit_result.sigma[k]:11.3g} '
                         f'{base:14.6g}{note}')
        else:
            why = ('moves no force' if name in fit_result.unidentifiable
                   else 'only within a base parameter')
            lines.append(f'{name:<14} {fit_result.values[k]:14.6g} {"kept":>11} {base:14.6g}'
                         f"  ({why}: the base model's)")
    return lines


def report_lines(fit_result: Fit, data) -> list:
    """Return the text report: input, parameters ± σ, residual RMS per leg, condition."""
    f = fit_result
    held = len(f.t) - f.fitted_samples
    lines = [f'identify: {data.source} ({data.form}): {len(f.t)} samples, t '
             f'{f.t[0]:.6g} … {f.t[-1]:.6g} s; fitted the first {f.fitted_samples}, held out '
             f'the last {held}']
    lines += [f'  {note}' for note in data.notes]
    lines.append(f'parameters {", ".join(f.params)}: {int(f.identified.sum())} identified of '
                 f'{len(f.names)}; condition number {f.condition_number:.4g} (identified '
                 'columns, weighted, unit norm)')
    lines += parameter_lines(f)
    legs = ' '.join(f'{f"leg {j}":>9}' for j in range(1, N_LEGS + 1))
    lines.append(f'residual RMS ({f.unit})   {legs}')
    for label, predicted, part in (('fitted, fit', None, 'fit'),
                                   ('fitted, held-out', None, 'held'),
                                   ('base model, fit', f.predicted_base, 'fit'),
                                   ('base model, held-out', f.predicted_base, 'held')):
        if part == 'held' and not held:
            continue
        rms = f.rms(predicted, part)
        lines.append(f'{label:<22}' + ' '.join(f'{value:9.4g}' for value in rms))
    if f.problems:
        advice = ('too little excitation for these parameters: record a richer motion '
                  '(rrrp-dynamics excite), or fit fewer sets')
        lines.append('NOT PHYSICALLY CONSISTENT (no model written): '
                     + '; '.join(f.problems) + f' — {advice}')
    return lines


def plot_fit(fit_result: Fit, path: Path, title: str = ''):
    """Measured against predicted per leg, the held-out part shaded (PNG)."""
    try:
        from matplotlib.figure import Figure
    except ImportError:
        raise PlotError(MATPLOTLIB_MISSING) from None
    f = fit_result
    figure = Figure(figsize=(11, 9), layout='constrained')
    axes = figure.subplots(3, 2, sharex=True).ravel()
    held = f.t[f.fitted_samples] if f.fitted_samples < len(f.t) else None
    for leg, ax in enumerate(axes):
        ax.plot(f.t, f.measured[:, leg], color='0.55', linewidth=1.6, label='measured')
        ax.plot(f.t, f.predicted[:, leg], color='C0', linewidth=0.7, label='fitted model')
        ax.plot(f.t, f.predicted_base[:, leg], color='C3', linewidth=0.7, linestyle='--',
                label='base model')
        if held is not None:
            ax.axvspan(held, f.t[-1], color='C2', alpha=0.12,
                       label='held out' if leg == 0 else None)
        ax.set(title=f'leg {leg + 1}', ylabel=f'{f.quantity} ({f.unit})')
        ax.grid(alpha=0.3)
    for ax in axes[-2:]:
        ax.set_xlabel('t (s)')
    axes[0].legend(fontsize='small', ncol=2)
    figure.suptitle(title or 'identify: measured against predicted')
    figure.savefig(path, dpi=100)
