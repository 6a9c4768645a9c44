"""
Measured leg positions → setpoints: filter, differentiate, forward kinematics.

``setpoints_from_leg_positions(model, t, q4)`` turns the actuator positions q4 of the six
legs (``leg<j>_joint4`` of joint_states: the leg length − U_b − U_p, m), sampled at a fixed
rate, into a setpoint table in ``solve``'s input columns (csv_io.INPUT_COLUMNS, no applied
wrench):

1. the time is checked: finite, strictly increasing, one fixed step (to 1e-6 of it); the
   measured q4 inside the stroke;
2. q4 is low-passed without phase (scipy.signal.sosfiltfilt, a Butterworth of
   FILTER_ORDER, cut-off ``cutoff_hz``, default DEFAULT_CUTOFF_HZ); the ends are extended
   first by a cubic fitted to the first and last EDGE_FIT_SECONDS (EDGE_PAD_SECONDS each
   side), which a smooth motion continues closely, so that the filter's start-up stays
   outside the data;
3. q̇4 and q̈4 are differences of the filtered q4: central (second order) inside, second-
   order one-sided at the two ends (numpy.gradient with edge_order=2 twice);
4. the pose by the forward kinematics of the filtered q4, along the stream from home; the
   twist J⁻¹·q̇4 and the acceleration J⁻¹·(q̈4 − q̈4⁰) (forward_kinematics).

The default cut-off, 10 Hz: an identification trajectory (``excite``: harmonics up to
excite.DEFAULT_MAX_FREQUENCY, 1 Hz) and the paper's spiral (0.16 Hz) lie far below it,
where a 4th-order Butterworth applied forward and backward changes nothing that matters
(|H|² = 1 − (f/f_c)⁸: 1e-8 at 1 Hz), while the noise of a 1 µm encoder, differentiated
twice, grows with the cut-off squared (doc/forward_kinematics.md gives the figures).

A tool of the core (no ROS): imports ``csv_io`` (the columns), ``forward_kinematics``,
``model``, ``rotation``; numpy, scipy.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .csv_io import INPUT_COLUMNS
from .forward_kinematics import ForwardKinematics, quaternions_xyzw
from .model import Model, N_LEGS

DEFAULT_CUTOFF_HZ = 10.0
FILTER_ORDER = 4
#: The ends are continued by a cubic fitted to this much of the data at each end …
EDGE_FIT_SECONDS = 0.2
#: … over this long, before filtering (the filter settles within it).
EDGE_PAD_SECONDS = 1.0
#: Samples whose time step differs from the median step by more than this (relative).
RATE_TOLERANCE = 1e-6
#: Fewer samples than this are too few to filter and differentiate.
MIN_SAMPLES = 8


class LegSignals(NamedTuple):
    """The setpoints and the filtered leg signals they came from (all (N, …))."""

    table: np.ndarray      # (N, 26) solve's input columns (csv_io.INPUT_COLUMNS)
    q4: np.ndarray         # (N, 6) filtered actuator positions (m)
    qd4: np.ndarray        # (N, 6) their rates (m/s)
    qdd4: np.ndarray       # (N, 6) their accelerations (m/s²)


class LegSignalError(ValueError):
    """Leg positions that cannot be turned into setpoints: the message says which sample."""


def check_time(t) -> float:
    """Return the fixed time step of t (finite, strictly increasing); LegSignalError if not."""
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or len(t) < MIN_SAMPLES:
        raise LegSignalError(f'time must be a vector of at least {MIN_SAMPLES} samples, got '
                             f'shape {t.shape}')
    bad = np.flatnonzero(~np.isfinite(t))
    if len(bad):
        raise LegSignalError(f'time: sample {int(bad[0])} is not finite ({t[bad[0]]})')
    steps = np.diff(t)
    bad = np.flatnonzero(~(steps > 0))
    if len(bad):
        k = int(bad[0]) + 1
        raise LegSignalError(f'time must increase strictly: sample {k} (t = {t[k]:.9g} s) '
                             f'follows t = {t[k - 1]:.9g} s')
    step = float(np.median(steps))
    bad = np.flatnonzero(np.abs(steps - step) > RATE_TOLERANCE * step)
    if len(bad):
        k = int(bad[0]) + 1
        raise LegSignalError(f'time must step at one fixed rate ({step:.9g} s, '
                             f'{1 / step:.6g} Hz): sample {k} (t = {t[k]:.9g} s) comes '
                             f'{steps[k - 1]:.9g} s after the one before')
    return step


def low_pass(values, step: float, cutoff_hz: float | None):
    """Zero-phase Butterworth low-pass of the columns of values (none: cutoff_hz None)."""
    if cutoff_hz is None:
        return np.array(values, dtype=float)
    nyquist = 0.5 / step
    if not 0 < cutoff_hz < nyquist:
        raise LegSignalError(f'cut-off {cutoff_hz!r} Hz must lie between 0 and the Nyquist '
                             f'frequency {nyquist:.6g} Hz')
    from scipy import signal           # here: its import costs every command a second
    sos = signal.butter(FILTER_ORDER, cutoff_hz, fs=1.0 / step, output='sos')
    count = len(values)
    fit = min(count, max(4, int(round(EDGE_FIT_SECONDS / step))))
    pad = max(1, int(round(EDGE_PAD_SECONDS / step)))
    k = np.arange(fit, dtype=float)
    outside = np.arange(1, pad + 1, dtype=float)
    head = np.polynomial.polynomial.polyfit(k, values[:fit], 3)
    tail = np.polynomial.polynomial.polyfit(k, values[-fit:], 3)
    extended = np.concatenate([
        np.polynomial.polynomial.polyval(-outside[::-1], head).T, values,
        np.polynomial.polynomial.polyval(fit - 1 + outside, tail).T])
    return signal.sosfiltfilt(sos, extended, axis=0, padlen=0)[pad:pad + count]


def setpoints_from_leg_positions(model: Model, t, q4, cutoff_hz: float | None = DEFAULT_CUTOFF_HZ,
                                 forward: ForwardKinematics | None = None) -> LegSignals:
    """
    Return the setpoints (solve's input columns) of leg positions q4 (N, 6) at times t (N,).

    ``cutoff_hz`` None: no filter (noise-free data).  Raises LegSignalError (time, shape,
    non-finite numbers, naming the sample) or forward_kinematics.ForwardKinematicsError (a
    pose past the workspace or near a singularity, naming the sample).
    """
    step = check_time(t)
    q4 = np.asarray(q4, dtype=float)
    if q4.shape != (len(t), N_LEGS):
        raise LegSignalError(f'q4 must have shape ({len(t)}, {N_LEGS}) (a column a leg, a row '
                             f'a sample of t), got {q4.shape}')
    bad = np.flatnonzero(~np.isfinite(q4).all(axis=1))
    if len(bad):
        raise LegSignalError(f'q4: sample {int(bad[0])} (t = {t[bad[0]]:.9g} s) is not finite: '
                             f'{q4[bad[0]].tolist()}')
    forward = forward or ForwardKinematics(model)
    forward.check_stroke(q4)                 # the measurements themselves, before the filter
    filtered = low_pass(q4, step, cutoff_hz)
    qd4 = np.gradient(filtered, step, axis=0, edge_order=2)
    qdd4 = np.gradient(qd4, step, axis=0, edge_order=2)
    positions, rotations, twists, accels = forward.motion_stream(filtered, qd4, qdd4)
    table = np.zeros((len(t), len(INPUT_COLUMNS)))
    table[:, 0] = t
    table[:, 1:4] = positions
    table[:, 4:8] = quaternions_xyzw(rotations)
    table[:, 8:14] = twists
    table[:, 14:20] = accels
    return LegSignals(table, filtered, qd4, qdd4)
