"""
Benchmark: forward kinematics poses per second (issue 20's target: ≥ 20,000/s).

The paper's spiral at 1 kHz (its leg positions from the IK), solved as one stream by
ForwardKinematics.solve_stream (poses and quaternions), by motion_stream (with the twists
and accelerations from q̇4, q̈4) and, from raw leg positions with 1 µm of noise, the whole
signal path leg_signals.setpoints_from_leg_positions (filter, differences, FK).  Also one
pose at a time from home (``pose``).  Prints the figures; asserts nothing.

    PYTHONPATH=$PWD python bench/forward_kinematics.py [--seconds 10] [--repeats 3]
"""
import argparse
import time

import numpy as np

from rrrp_dynamics.forward_kinematics import ForwardKinematics
from rrrp_dynamics.kinematics import LegKinematics
from rrrp_dynamics.leg_signals import setpoints_from_leg_positions
from rrrp_dynamics.model import default_model
from rrrp_dynamics.trajectory import paper_state


def best_of(repeats, function):
    """Return the shortest of repeats timed calls (s)."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return min(times)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--seconds', type=float, default=10.0,
                        help='seconds of the spiral at 1 kHz (default 10; it climbs 2 mm/s)')
    parser.add_argument('--repeats', type=int, default=3)
    args = parser.parse_args()
    model = default_model()
    ik, fk = LegKinematics(model), ForwardKinematics(model)
    t = np.arange(0.0, args.seconds, 1e-3)
    rows = [ik.motion(s.position, s.rotation, s.twist, s.accel)
            for s in (paper_state(x) for x in t)]
    q4 = np.array([row.q[:, 3] for row in rows])
    qd4 = np.array([row.qd[:, 3] for row in rows])
    qdd4 = np.array([row.qdd[:, 3] for row in rows])
    fk.solve_stream(q4[:10])                                     # load the kernel
    count = len(t)
    poses = best_of(args.repeats, lambda: fk.solve_stream(q4))
    motion = best_of(args.repeats, lambda: fk.motion_stream(q4, qd4, qdd4))
    noisy = q4 + np.random.default_rng(0).normal(0.0, 1e-6, q4.shape)
    path = best_of(args.repeats, lambda: setpoints_from_leg_positions(model, t, noisy,
                                                                      forward=fk))
    single = q4[:: max(1, count // 500)]
    one = best_of(args.repeats, lambda: [fk.pose(row) for row in single]) / len(single)
    print(f'forward kinematics, the spiral at 1 kHz, {count} samples (best of {args.repeats})')
    print(f'  solve_stream (poses, quaternions):        {count / poses:10.0f} poses/s')
    print(f'  motion_stream (+ twists, accelerations):  {count / motion:10.0f} poses/s')
    print(f'  setpoints_from_leg_positions (whole path): {count / path:10.0f} samples/s')
    print(f'  pose, one at a time from home:             {1 / one:10.0f} poses/s')


if __name__ == '__main__':
    main()
