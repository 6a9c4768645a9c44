"""
The leg controller of the closed loop: one PD law on q4 per leg, plus a feedforward.

The one implementation of the law, for the offline loop (``simulate``) and the example
controller node over ROS (``sim_controller``), so that both command the same forces:

    f = k_p·(q4_ref − q4) + k_d·(q̇4_ref − q̇4) + f_ff

with the gains from a bandwidth ω = 2π·f and the leg's reflected mass m_r
(``leg_gains``): k_p = m_r·ω², k_d = 2ζ·m_r·ω, ζ = 1.

Core (no ROS): imports ``model``.
"""
from __future__ import annotations

import math

import numpy as np

from .model import Model, N_LEGS

BANDWIDTH = 20.0          # Hz, of the leg PD
DAMPING_RATIO = 1.0


class ControlError(ValueError):
    """A controller setting that cannot be used: the message says why."""


def reflected_mass(model: Model) -> float:
    """
    Return the mass a leg's actuator moves along its axis (kg), for the PD gains.

    The push rod L4, the platform cross L5 and a sixth of the platform: what moves with
    q4 when the other legs hold still, to first order (the rotor's inertia, with a drive,
    is not in the MJCF).
    """
    return model.link('L4').mass + model.link('L5').mass + model.link('MP').mass / 6


def leg_gains(model: Model, bandwidth: float = BANDWIDTH) -> tuple[float, float]:
    """Return (k_p N/m, k_d N·s/m) of the leg PD: m_r·ω², 2ζ·m_r·ω with ω = 2π·bandwidth."""
    if not (math.isfinite(bandwidth) and bandwidth > 0):
        raise ControlError(f'--bandwidth must be a positive number of Hz, got {bandwidth!r}')
    omega, mass = 2 * math.pi * bandwidth, reflected_mass(model)
    return mass * omega ** 2, 2 * DAMPING_RATIO * mass * omega


def leg_command(gains: tuple[float, float], q4_ref, qd4_ref, q4, qd4, feedforward=None,
                feedback: bool = True) -> np.ndarray:
    """
    Return the six leg forces (N) of the law above.

    ``q4_ref``, ``qd4_ref``: the leg IK of the setpoint (q4 m, q̇4 m/s, legs 1..6); ``q4``,
    ``qd4``: what the encoders measure; ``feedforward``: the actuator forces of the
    setpoint (None: none); ``feedback`` False leaves the PD out (the feedforward alone).
    """
    kp, kd = gains
    force = np.zeros(N_LEGS)
    if feedback:
        force += kp * (np.asarray(q4_ref) - q4) + kd * (np.asarray(qd4_ref) - qd4)
    if feedforward is not None:
        force += feedforward
    return force
