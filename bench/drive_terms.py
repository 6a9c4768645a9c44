"""
Figures of the drive on the paper's trajectory: what the motor torque is made of.

    python bench/drive_terms.py [--model config/example_drive_6rrrprr.yaml] [--condition 3]

Prints, over t = 0 … 3 s (step 0.01 s) and all six legs: the peak and RMS of the motor
torque τ_m and of its three parts (load τ_f, rotor inertia J_m·α_m, friction), and the size
of what the drive law neglects:

- the rotor's gyroscopic moment J_m·ω_m·(ω_2 × Z_3): the spinning rotor (axis Z_3, speed
  ω_m relative to the housing L2) turned with the housing; its bearings put it on L2.  Its
  effect on the actuator forces is measured by adding it to the Euler rows of L_s = {L2, L3}
  and solving again;
- the rotor's axial reaction to the leg's own spin, J_m·ω̇_3·Z_3;
- the leg's spin rate q̇3 beside ω_m (a motor whose stator is on L2 and whose nut is on L4
  turns the screw relative to the nut by gear·q̇3 more or less than ω_m, as mounted).

Last, the cost of the drive: ``InverseDynamics.solve`` of one setpoint without and with the
drive, measured side by side (best of 5 × 300), and the drive law alone.
"""
import argparse
import timeit

import numpy as np
from rrrp_dynamics.dynamics import InverseDynamics
from rrrp_dynamics.kinematics import ACTUATED_JOINT
from rrrp_dynamics.model import default_model, load_model
from rrrp_dynamics.system_layout import ACTUATOR_BLOCK, euler_row, force_column
from rrrp_dynamics.trajectory import paper_condition
import scipy.sparse.linalg as spla

#: The leg body of L_s = {L2, L3} (bodies 0…3: L1, L_s, L4, L5).
L_S_BODY = 1


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--model', default='config/example_drive_6rrrprr.yaml')
    parser.add_argument('--condition', type=int, default=3)
    args = parser.parse_args()
    model = load_model(args.model)
    drive = model.drive
    if drive is None:
        parser.error(f'{args.model} has no actuator.drive section')
    dyn = InverseDynamics(model, solver='direct')
    rows = {name: [] for name in ('force', 'torque', 'load', 'inertia', 'friction', 'omega',
                                  'gyro', 'axial', 'force_change', 'spin')}
    for t, state, gravity, wrench in paper_condition(args.condition, np.arange(301) * 0.01):
        result = dyn.solve(state.position, state.rotation, state.twist, state.accel, wrench,
                           gravity)
        motion, motor = result.motion, result.motor
        z3 = motion.rotation[:, 2, :, 2]
        gyro = drive.rotor_inertia * motor.velocity[:, None] * np.cross(motion.omega[:, 1], z3)
        matrix, rhs = dyn.linear_system()
        for j in range(6):
            for c in range(3):
                rhs[euler_row(L_S_BODY, j, c)] += gyro[j, c]
        x = spla.spsolve(matrix, rhs)
        z4 = motion.rotation[:, ACTUATED_JOINT, :, 2]
        with_gyro = np.array([sum(x[force_column(ACTUATOR_BLOCK, j, c)] * z4[j, c]
                                  for c in range(3)) for j in range(6)])
        rows['force'].append(result.actuator_forces)
        rows['torque'].append(motor.torque)
        rows['load'].append(motor.load_torque)
        rows['inertia'].append(motor.inertia_torque)
        rows['friction'].append(motor.friction_torque)
        rows['omega'].append(motor.velocity)
        rows['gyro'].append(np.linalg.norm(gyro, axis=1))
        rows['axial'].append(drive.rotor_inertia * np.einsum('jc,jc->j',
                                                             motion.omega_dot[:, 2], z3))
        rows['force_change'].append(with_gyro - result.actuator_forces)
        rows['spin'].append(drive.gear_ratio * motion.qd[:, 2])
    data = {name: np.abs(np.array(values)) for name, values in rows.items()}
    rms = {name: float(np.sqrt(np.mean(values ** 2))) for name, values in data.items()}
    peak = {name: float(values.max()) for name, values in data.items()}
    print(f'model {args.model}, condition {args.condition}, t = 0 … 3 s step 0.01 s, 6 legs; '
          f'k = {drive.ratio:.6g} rad/m')
    print(f'{"":38s} {"peak":>11s} {"RMS":>11s}  RMS / RMS of τ_m (or as said)')
    print(f'{"actuator force f (N)":38s} {peak["force"]:11.5g} {rms["force"]:11.5g}')
    print(f'{"motor speed ω_m (rad/s)":38s} {peak["omega"]:11.5g} {rms["omega"]:11.5g}')
    for name, label in (('torque', 'motor torque τ_m (N·m)'), ('load', '  load τ_f (N·m)'),
                        ('inertia', '  rotor inertia J_m·α_m (N·m)'),
                        ('friction', '  friction b_m·ω_m + τ_c·tanh (N·m)')):
        print(f'{label:38s} {peak[name]:11.5g} {rms[name]:11.5g}  '
              f'{rms[name] / rms["torque"]:6.1%}')
    print('neglected:')
    print(f'{"  gyroscopic J_m·ω_m·|ω_2 × Z_3| (N·m)":38s} {peak["gyro"]:11.5g} '
          f'{rms["gyro"]:11.5g}  {rms["gyro"] / rms["torque"]:.2g} of τ_m RMS')
    print(f'{"  its change of f (N)":38s} {peak["force_change"]:11.5g} '
          f'{rms["force_change"]:11.5g}  {peak["force_change"] / peak["force"]:.2g} of peak f')
    print(f'{"  axial J_m·ω̇_3·Z_3 (N·m)":38s} {peak["axial"]:11.5g} {rms["axial"]:11.5g}  '
          f'{rms["axial"] / rms["torque"]:.2g} of τ_m RMS')
    print(f'{"  leg spin gear·q̇3 (rad/s)":38s} {peak["spin"]:11.5g} {rms["spin"]:11.5g}  '
          f'{rms["spin"] / rms["omega"]:.2g} of ω_m RMS')
    print_cost(model)


def print_cost(model):
    """Print the time of a solve without and with the drive, and of the drive law alone."""
    _, state, gravity, wrench = next(paper_condition(3, [1.0]))
    times = {}
    for name, dyn in (('without the drive', InverseDynamics(default_model())),
                      ('with the drive', InverseDynamics(model))):
        def solve(dyn=dyn):
            return dyn.solve(state.position, state.rotation, state.twist, state.accel, wrench,
                             gravity)
        for _ in range(200):                # warm starts settled
            result = solve()
        times[name] = min(timeit.repeat(solve, number=300, repeat=5)) / 300
    motion = result.motion
    law = min(timeit.repeat(lambda: dyn._motor(result.actuator_forces, motion.q, motion.qd,
                                               motion.qdd), number=3000, repeat=5)) / 3000
    print('cost: solve ' + ', '.join(f'{name} {t * 1e6:.0f} µs' for name, t in times.items())
          + f'; the drive law (and its torque check) {law * 1e6:.1f} µs a setpoint')


if __name__ == '__main__':
    main()
