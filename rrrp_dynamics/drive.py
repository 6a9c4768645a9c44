"""
The ball-screw drive of a leg: actuator force and motion → motor angle, speed, torque, current.

The model file's optional section ``actuator.drive`` (all legs alike) gives a ``Drive``;
``motor_outputs`` applies the drive law of issue 12 to the actuator force f = f_4jz and the
actuator joint's q4, q̇4, q̈4.  With k = 2π·gear_ratio/screw_lead (motor rad per m of q4;
positive motor rotation extends the leg)::

    θ_m = k·q4,  ω_m = k·q̇4,  α_m = k·q̈4
    τ_f = f/(k·η)   when f·q̇4 ≥ 0 (the motor drives the load, or stands still)
    τ_f = f·η/k     when f·q̇4 < 0 (the load back-drives the screw)
    τ_m = τ_f + J_m·α_m + b_m·ω_m + τ_c·tanh(ω_m/ω_c),   i_m = τ_m/K_t (with K_t)

The rotor's gyroscopic coupling with the leg's rotation (J_m·ω_m·(ω_leg × Z_3) on the motor
housing) is neglected.  This is plain numpy on six numbers a setpoint, not a compiled kernel:
there is one implementation, used by the solver, the node and the offline tools alike.

Core (no ROS): imports ``errors`` only (and numpy).
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from .errors import SolverError

#: The keys of the model file's ``actuator.drive`` section, in the order of ``Drive``.
DRIVE_KEYS = ('screw_lead', 'gear_ratio', 'efficiency', 'rotor_inertia', 'viscous_friction',
              'coulomb_friction', 'coulomb_velocity', 'torque_constant')
#: The one optional key of the section.
OPTIONAL_DRIVE_KEYS = ('torque_constant',)


@dataclass(frozen=True)
class Drive:
    """Ball screw, gear and motor of every leg (SI units at the motor shaft)."""

    screw_lead: float                     # m of q4 per screw revolution, > 0
    gear_ratio: float                     # motor revolutions per screw revolution, > 0
    efficiency: float                     # η in (0, 1]
    rotor_inertia: float                  # J_m (kg·m²), rotor, coupling and screw reflected
    viscous_friction: float               # b_m (N·m·s/rad)
    coulomb_friction: float               # τ_c (N·m)
    coulomb_velocity: float               # ω_c (rad/s), > 0
    torque_constant: float | None = None  # K_t (N·m/A), None: no motor currents

    @property
    def ratio(self) -> float:
        """Motor rad per m of q4: k = 2π·gear_ratio/screw_lead."""
        return 2.0 * math.pi * self.gear_ratio / self.screw_lead


@dataclass(frozen=True)
class MotorOutputs:
    """The motors of N setpoints × 6 legs (or of one setpoint: shape (6,))."""

    angle: np.ndarray               # θ_m = k·q4 (rad, from q4 = 0)
    velocity: np.ndarray            # ω_m = k·q̇4 (rad/s)
    acceleration: np.ndarray        # α_m = k·q̈4 (rad/s²)
    load_torque: np.ndarray         # τ_f (N·m): the screw's load through the efficiency
    inertia_torque: np.ndarray      # J_m·α_m (N·m)
    friction_torque: np.ndarray     # b_m·ω_m + τ_c·tanh(ω_m/ω_c) (N·m)
    torque: np.ndarray              # τ_m, the sum of the three (N·m)
    current: np.ndarray | None      # i_m = τ_m/K_t (A), None without K_t


def motor_outputs(drive: Drive, force, q4, qd4, qdd4) -> MotorOutputs:
    """
    Apply the drive law to f_4jz (N), q4 (m), q̇4 (m/s) and q̈4 (m/s²).

    The arrays have one shape: legs, or setpoints × legs.
    """
    k, eta = drive.ratio, drive.efficiency
    force = np.asarray(force, dtype=float)
    velocity = k * np.asarray(qd4, dtype=float)
    acceleration = k * np.asarray(qdd4, dtype=float)
    driving = force * velocity >= 0.0          # the motor drives the load (or stands still)
    load = np.where(driving, force / (k * eta), force * (eta / k))
    inertia = drive.rotor_inertia * acceleration
    friction = (drive.viscous_friction * velocity
                + drive.coulomb_friction * np.tanh(velocity / drive.coulomb_velocity))
    torque = load + inertia + friction
    current = None if drive.torque_constant is None else torque / drive.torque_constant
    return MotorOutputs(k * np.asarray(q4, dtype=float), velocity, acceleration, load,
                        inertia, friction, torque, current)


def check_torque_limit(outputs: MotorOutputs, limit: float | None):
    """
    Refuse motor torques beyond ±limit (None: no bound).

    Raises SolverError ``torque_limit`` naming the leg and the torque: the first leg beyond,
    the largest torque of a batch.
    """
    torque = outputs.torque
    if limit is None or torque.size == 0:       # no bound, or no setpoint (a batch of none)
        return
    if not np.abs(torque).max() <= limit:
        leg = int(np.argmax(~(np.abs(torque) <= limit))) % torque.shape[-1]
        value = torque.reshape(-1, torque.shape[-1])[:, leg]
        value = value[np.argmax(np.abs(value))]
        raise SolverError(f'leg {leg + 1}: motor torque {value:.6g} N·m beyond '
                          f'max_motor_torque ±{limit:g} N·m', 'torque_limit')
