"""
What InverseDynamics gives: one setpoint's ``DynamicsResult``, a batch's ``BatchResult``.

Joints are ordered 1, 2, 4, 5, 6 (``system_layout.JOINT_NUMBERS``); the joint wrenches are
read from the solution x by the system's layout when first asked for.

Core (no ROS): imports ``drive``, ``kinematics``, ``model``, ``system_layout``; numpy.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .drive import MotorOutputs
from .kinematics import LegMotion
from .model import N_LEGS
from .system_layout import (ACTUATOR_BLOCK, AXIAL_COLUMNS, FORCE_COLUMNS, JOINT_BLOCKS,
                            JOINT_FRAMES, MOMENT_COLUMNS, ROW_FORCES, ROW_ITERATIONS, ROW_Q,
                            ROW_QD, ROW_QDD, ROW_RESIDUAL)


class _MotorResult:
    """The motor outputs of a result with a drive in the model; None without one."""

    @property
    def motor_torques(self):
        """τ_m (N·m), legs last."""
        return None if self.motor is None else self.motor.torque

    @property
    def motor_currents(self):
        """i_m (A), legs last; None without a drive or its torque_constant."""
        return None if self.motor is None else self.motor.current


@dataclass(frozen=True)
class DynamicsResult(_MotorResult):
    """
    Everything one setpoint gives.

    Everything one setpoint gives; joints are ordered 1, 2, 4, 5, 6 (JOINT_NUMBERS).
    The joint wrenches are computed from x when first asked for.
    """

    actuator_forces: np.ndarray   # (6,) f_4j·Z_4j + leg friction (N), + pushes the platform out
    motion: LegMotion             # joint values, rates, link motion
    x: np.ndarray                 # the raw solution of A·x = b (system_layout's columns)
    solver_iterations: int
    residual: float               # ‖A·x − b‖ / ‖b‖
    motor: MotorOutputs | None = None  # (6,) θ_m, ω_m, τ_m, … with a drive in the model

    @property
    def q(self):
        return self.motion.q

    @cached_property
    def joint_forces(self) -> np.ndarray:
        """(6, 5, 3) f_ij on L_ij by L_(i−1)j at O_ij, in B (N)."""
        forces = self.x[FORCE_COLUMNS:MOMENT_COLUMNS]
        return forces.reshape(JOINT_BLOCKS, N_LEGS, 3).transpose(1, 0, 2)

    @cached_property
    def joint_moments(self) -> np.ndarray:
        """(6, 5, 3) τ_ij about O_ij, in B (N·m): τx X + τy Y (+ τ_4jz Z_4j, exact)."""
        components = self.x[MOMENT_COLUMNS:AXIAL_COLUMNS]
        components = components.reshape(JOINT_BLOCKS, N_LEGS, 2).transpose(1, 0, 2)
        axes = self.motion.rotation[:, JOINT_FRAMES]
        moments = (axes[..., :2] @ components[..., None])[..., 0]
        if len(self.x) > AXIAL_COLUMNS:
            moments[:, ACTUATOR_BLOCK] += (self.x[AXIAL_COLUMNS:, None]
                                           * axes[:, ACTUATOR_BLOCK, :, 2])
        return moments

    @cached_property
    def joint_wrenches(self) -> np.ndarray:
        """(6, 5, 6) (force, moment) of each joint in its own frame F_ij: Rᵀf, Rᵀτ."""
        axes = self.motion.rotation[:, JOINT_FRAMES]
        return np.concatenate([(self.joint_forces[..., None, :] @ axes)[..., 0, :],
                               (self.joint_moments[..., None, :] @ axes)[..., 0, :]], axis=2)


@dataclass(frozen=True)
class BatchResult(_MotorResult):
    """Actuator forces of N setpoints (``InverseDynamics.solve_batch``)."""

    actuator_forces: np.ndarray   # (N, 6) N
    q: np.ndarray                 # (N, 6, 6) joint values
    solver_iterations: np.ndarray  # (N,)
    residual: np.ndarray          # (N,) ‖A·x − b‖ / ‖b‖
    qd: np.ndarray                # (N, 6, 6) joint rates
    qdd: np.ndarray               # (N, 6, 6) joint accelerations
    motor: MotorOutputs | None = None  # (N, 6) θ_m, ω_m, τ_m, … with a drive in the model


def batch_fields(rows):
    """Return (forces, q, q̇, q̈, iterations, residual) of a batch's rows (ROW_LAYOUT)."""
    count = rows.shape[0]
    forces = np.ascontiguousarray(rows[:, ROW_FORCES:ROW_Q])
    q, qd, qdd = (np.ascontiguousarray(rows[:, start:stop]).reshape(count, N_LEGS, 6)
                  for start, stop in ((ROW_Q, ROW_QD), (ROW_QD, ROW_QDD),
                                      (ROW_QDD, ROW_ITERATIONS)))
    iterations = rows[:, ROW_ITERATIONS].astype(np.int64)
    residual = np.ascontiguousarray(rows[:, ROW_RESIDUAL])
    return forces, q, qd, qdd, iterations, residual
