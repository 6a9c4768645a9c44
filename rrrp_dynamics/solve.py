"""
Offline solving: actuator forces of a setpoint CSV (``solve``) and of the paper (``paper``).

A setpoint table is solved by one ``solve_batch`` call: the compiled kernel runs over
contiguous parts of the rows in parallel threads (all cores by default; ``jobs`` threads,
never more than NUMBA_NUM_THREADS), each part warm-started along its rows; the first row
that fails is reported as ``InputFileError`` ``FILE:LINE: reason``.  With ``drive``, the rows
also carry the motor torques (and, with a torque constant, the motor currents) of the
model's actuator.drive after the forces.  Imports the core (``dynamics``, ``errors``,
``trajectory``) and ``csv_io``; no rclpy.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .csv_io import InputFileError, output_columns, read_setpoint_table, write_forces_csv
from .dynamics import InverseDynamics
from .errors import SetpointError
from .trajectory import paper_condition, PAPER_TIMES


def result_columns(result, drive: bool = False) -> np.ndarray:
    """Return f1..f6 of a result (one or a batch), with ``drive`` then τ_m (and i_m)."""
    if not drive:
        return result.actuator_forces
    return np.concatenate([result.actuator_forces, result.motor_torques]
                          + ([] if result.motor_currents is None else [result.motor_currents]),
                          axis=-1)


def result_header(dynamics: InverseDynamics, drive: bool = False) -> tuple:
    """Return the CSV header (t, f1..f6[, tau1.., i1..]) of rows of ``result_columns``."""
    return output_columns(drive, drive and dynamics.model.drive.torque_constant is not None)


def paper_forces(dynamics: InverseDynamics, condition: int, drive: bool = False) -> list[tuple]:
    """Rows (t, f1..f6[, τ, i]) of the paper's trajectory (spec §6) under ``condition``."""
    rows = []
    for t, state, gravity, wrench in paper_condition(condition, PAPER_TIMES,
                                                     dynamics.model.home_height,
                                                     dynamics.model.gravity):
        result = dynamics.solve(state.position, state.rotation, state.twist, state.accel,
                                wrench, gravity)
        rows.append((t, *result_columns(result, drive)))
    return rows


def solve_file(dynamics: InverseDynamics, input_path: Path, output_path: Path,
               jobs: int | None = None, drive: bool = False) -> int:
    """
    Solve every setpoint of the CSV ``input_path`` into the forces CSV ``output_path``.

    ``jobs`` threads (None: all, NUMBA_NUM_THREADS) solve contiguous parts; returns the
    number of setpoints.  ``drive``: the motor columns too (the model must have a drive).
    """
    table, lines = read_setpoint_table(input_path)
    forces = solve_table(dynamics, table, lines, input_path, drive, jobs)
    write_forces_csv(output_path, np.column_stack([table[:, 0], forces]),
                     result_header(dynamics, drive))
    return len(table)


def solve_table(dynamics: InverseDynamics, table, lines, path, drive: bool = False,
                jobs: int | None = None) -> np.ndarray:
    """
    Actuator forces (N, 6) of the rows of a setpoint table, in ``jobs`` threads.

    With ``drive``: (N, 12) or (N, 18), the motor torques (and currents) after the forces.
    InputFileError ``FILE:LINE: reason`` for the first row that fails, in file order.
    """
    try:
        return result_columns(dynamics.solve_batch(
            table[:, 1:4], table[:, 4:8], table[:, 8:14], table[:, 14:20], table[:, 20:26],
            threads=jobs), drive)
    except SetpointError as err:
        raise InputFileError(f'{path}:{lines[err.row]}: {err}') from None
