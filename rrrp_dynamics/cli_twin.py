"""
The command line's twin commands (issue 21): ``describe`` and ``simulate``.

    rrrp-dynamics describe --format urdf|mjcf [--model FILE] [--output FILE] [--drive]
    rrrp-dynamics simulate [--trajectory paper|FILE.csv] [--condition N] [--speed S]
                           [--controller pd,pd+ff,ff] [--rate HZ] [--delay N] [--out DIR] ...

``cli`` registers them with ``add_twin_commands``; their options become calls of the tools
``describe`` and ``simulate`` with a model (doc/twin.md).  A bad option exits with code 2,
a bad model file too (``cli.main``), a trajectory that cannot be followed with code 1.
Part of the command line (beside ``cli``, which imports it; it imports no other part of it).
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
import sys

from . import describe as describe_tool
from . import simulate as simulate_tool
from .model import default_model, load_model


def add_twin_commands(sub):
    describe = sub.add_parser('describe', help='the machine as a URDF (open tree) or an MJCF '
                                               '(MuJoCo, loops welded) from a model file')
    describe.add_argument('--format', choices=describe_tool.FORMATS, required=True)
    describe.add_argument('--model', type=Path, help='model YAML file (default: the paper '
                                                     'model)')
    describe.add_argument('--output', type=Path, help='write it here (default: stdout)')
    describe.add_argument('--drive', action='store_true',
                          help="MJCF: the model's actuator.drive on joint 4 (rotor inertia as "
                               'armature, friction as damping and frictionloss; doc/twin.md)')
    describe.set_defaults(run=run_describe)

    simulate = sub.add_parser('simulate', help='controllers of the legs driving the MuJoCo '
                                               'twin along a trajectory: the tracking errors')
    simulate.add_argument('--trajectory', default='paper', metavar='paper|FILE.csv',
                          help="the paper's spiral (default), evaluated at every control "
                               "tick, or a setpoint CSV (solve's input columns) stepping by "
                               'exactly 1/RATE')
    simulate.add_argument('--condition', type=int, choices=(1, 2, 3), default=3,
                          help="the paper's condition (default 3: gravity and load)")
    simulate.add_argument('--speed', type=_positive_float, default=1.0, metavar='S',
                          help='S times as fast: t -> t/S, twist x S, acceleration x S^2')
    simulate.add_argument('--controller', type=_controllers, default='pd,pd+ff',
                          metavar='LIST', help='comma-separated, of pd, pd+ff, ff '
                                               '(default pd,pd+ff)')
    simulate.add_argument('--rate', type=_positive_float, default=1000.0, metavar='HZ',
                          help='control rate (default 1000)')
    simulate.add_argument('--duration', type=float, default=0.0, metavar='S',
                          help='only the first S seconds of the trajectory (default: all)')
    simulate.add_argument('--delay', type=_whole_number, default=0, metavar='N',
                          help='delay the feedforward (only) by N control periods')
    simulate.add_argument('--start', choices=('trajectory', 'rest'), default='trajectory',
                          help='assembled on the trajectory (default) or at rest at the '
                               'first pose')
    simulate.add_argument('--bandwidth', type=_positive_float, default=simulate_tool.BANDWIDTH,
                          metavar='HZ', help='of the leg PD (default 20)')
    simulate.add_argument('--dt', type=_positive_float, default=describe_tool.TIMESTEP,
                          metavar='S', help="the twin's time step (default 0.0005)")
    simulate.add_argument('--integrator', choices=('implicitfast', 'RK4', 'Euler'),
                          default=describe_tool.INTEGRATOR, help="MuJoCo's integrator")
    simulate.add_argument('--model', type=Path, help='model YAML file (default: the paper '
                                                     'model)')
    simulate.add_argument('--out', type=Path, default=Path('simulate_output'),
                          help='directory for the CSV, the plot and the picture')
    simulate.add_argument('--json', type=Path, help='also write the errors as JSON here')
    simulate.add_argument('--loop', choices=('offline', 'ros'), default='offline',
                          help='offline (default: the twin and the controller in this '
                               'process) or ros: the four nodes of sim.launch.py as '
                               'processes (hexapod_sim_node, inverse_dynamics_node, the '
                               'controller, the setpoint player), compared with offline')
    simulate.add_argument('--mode', choices=('lock_step', 'real_time'), default='lock_step',
                          help="--loop ros: the sim's mode (default lock_step)")
    simulate.set_defaults(run=run_simulate)


def _positive_float(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f'must be a positive number, got {text}')
    return value


def _whole_number(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f'must be a whole number ≥ 0, got {value}')
    return value


def _controllers(text: str) -> tuple:
    names = tuple(name.strip() for name in text.split(',') if name.strip())
    unknown = [n for n in names if n not in simulate_tool.CONTROLLERS]
    if unknown or not names:
        raise argparse.ArgumentTypeError(
            f'{text!r}: a comma-separated list of {", ".join(simulate_tool.CONTROLLERS)}')
    return names


def run_describe(args) -> int:
    model = load_model(args.model) if args.model else default_model()
    problem = None
    if args.drive and model.drive is None:
        problem = (f'--drive: the model {model.source} has no actuator.drive section (see '
                   'config/example_drive_6rrrprr.yaml)')
    elif args.drive and args.format == 'urdf':
        problem = '--drive: only the MJCF holds a drive'
    if problem:
        print(f'rrrp-dynamics: error: {problem}', file=sys.stderr)
        return 2
    text = describe_tool.describe(model, args.format, args.drive)
    if args.output is None:
        sys.stdout.write(text)
        return 0
    partial = args.output.with_name(args.output.name + '.partial')
    partial.write_text(text, encoding='utf-8')
    partial.replace(args.output)
    print(f'wrote {args.output} ({args.format}, model {model.source})')
    return 0


def run_simulate(args) -> int:
    model = load_model(args.model) if args.model else default_model()
    try:
        setpoints = simulate_tool.trajectory_setpoints(model, args.trajectory, args.condition,
                                                       args.rate, args.speed, args.duration)
        what = (f"the paper's condition {args.condition}" if args.trajectory == 'paper'
                else args.trajectory)
        kp, kd = simulate_tool.leg_gains(model, args.bandwidth)
        print(f'simulate: {what} at speed {args.speed:g}, {len(setpoints.t)} ticks at '
              f'{args.rate:g} Hz; leg PD k_p {kp:.4g} N/m, k_d {kd:.4g} N s/m '
              f'({args.bandwidth:g} Hz, m_r {simulate_tool.reflected_mass(model):.4g} kg); '
              + ('started on the trajectory' if args.start == 'trajectory'
                 else 'started AT REST at the first pose (a transient)'))
        args.out.mkdir(parents=True, exist_ok=True)
        if args.loop == 'ros' and (args.delay or args.start != 'trajectory'):
            print('rrrp-dynamics: error: --loop ros: no --delay, no --start rest',
                  file=sys.stderr)
            return 2
        runs = simulate_tool.run_simulation(
            model, setpoints, args.controller, delay=args.delay, start=args.start,
            bandwidth=args.bandwidth, dt=args.dt, integrator=args.integrator,
            picture=args.out / 'twin.png' if args.loop == 'offline' else None)
        if args.loop == 'ros':
            runs = _run_over_ros(args, model, setpoints, runs)
    except (simulate_tool.SimulationError, simulate_tool.ControlError) as err:
        print(f'rrrp-dynamics: error: {err}', file=sys.stderr)
        return 1
    print('\n'.join(simulate_tool.report_lines(runs, setpoints)))
    if any(len(run.orientation_error) != len(setpoints.t) for run in runs):
        print('simulate: periods missing from the record: no CSV and no plot')
        return 0
    simulate_tool.write_csv(args.out / 'simulate.csv', runs, setpoints)
    simulate_tool.plot_errors(args.out / 'tracking_errors.png', runs, setpoints,
                              f'{what}, speed {args.speed:g}, delay {args.delay}'
                              + (f', ROS loop {args.mode}' if args.loop == 'ros' else ''))
    if args.json:
        args.json.write_text(json.dumps(simulate_tool.summaries(runs), indent=2) + '\n',
                             encoding='utf-8')
    print(f'wrote {args.out}/simulate.csv, tracking_errors.png'
          + (', twin.png' if (args.out / 'twin.png').exists() else ''))
    return 0


def _run_over_ros(args, model, setpoints, offline_runs):
    """Run the controllers through the ROS loop; print what was lost and the difference."""
    from . import sim_run

    print(f'simulate: the ROS loop, {args.mode}: hexapod_sim_node, inverse_dynamics_node, '
          f'hexapod_sim_controller, setpoint_player (logs in {args.out}/ros_logs)')
    loops = sim_run.run_over_ros(
        model, setpoints, args.controller, args.out, mode=args.mode, rate=args.rate,
        trajectory=args.trajectory, condition=args.condition, speed=args.speed,
        duration=args.duration, model_file=args.model, bandwidth=args.bandwidth, dt=args.dt,
        integrator=args.integrator)
    print('\n'.join(sim_run.loss_lines(loops) + sim_run.difference_lines(loops, offline_runs)))
    return [loop.run for loop in loops]
