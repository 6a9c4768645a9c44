"""
Fidelity of the MuJoCo twin against the core, for a choice of the welds' settings.

    python bench/twin_fidelity.py [--model FILE] [--states 31]

For each (tip_share, solimp impedance d, solref time constant) of the table, the twin of
the model is put at states of the core (the paper's condition 3: gravity and load, then a
random motion with gravity), the core's actuator forces and the wrench applied, and
MuJoCo's platform acceleration compared with the setpoint's: it prints the worst
‖Δa‖/(‖a‖ + g) and ‖Δα‖/(‖α‖ + g/r_p) (the target: ≤ 1e-3) and the welds' violation of
the assembled states.  doc/twin.md's table is this script's output.
"""
import argparse

import numpy as np
from rrrp_dynamics.dynamics import InverseDynamics
from rrrp_dynamics.model import default_model, load_model
from rrrp_dynamics.plant import Plant
from rrrp_dynamics.trajectory import paper_state, paper_wrench_on_platform, SinusoidalMotion

#: (tip_share, impedance d, solref time constant s)
SETTINGS = [(1e-4, 0.9999, 0.001), (1e-3, 0.9999, 0.001), (1e-2, 0.9999, 0.001),
            (1 / 24, 0.9999, 0.001), (1 / 12, 0.9999, 0.001), (1 / 8, 0.9999, 0.001),
            (0.16, 0.9999, 0.001), (1 / 12, 0.999, 0.001), (1 / 12, 0.99, 0.001),
            (1e-2, 0.99, 0.001), (1 / 12, 0.9999, 0.02)]


def states(model, count):
    for t in np.linspace(0.0, 3.0, count):
        state = paper_state(float(t), model.home_height)
        yield state, paper_wrench_on_platform(float(t), state.rotation)
    motion = SinusoidalMotion.random(np.random.default_rng(1))
    for t in np.linspace(0.0, 2.0, count):
        yield motion.state(float(t), model.home_height), np.zeros(6)


def worst(model, share, impedance, timeconst, count):
    plant = Plant(model, tip_share=share, weld_solimp=(impedance, impedance, 0.001, 0.5, 2.0),
                  weld_solref=(timeconst, 1.0))
    dynamics = InverseDynamics(model)
    g = np.linalg.norm(model.gravity)
    result = np.zeros(3)
    for state, wrench in states(model, count):
        solved = dynamics.solve(state.position, state.rotation, state.twist, state.accel,
                                wrench=wrench)
        violation = plant.assemble(solved.motion.q, solved.motion.qd, state.position,
                                   state.rotation, state.twist)
        plant.apply(solved.actuator_forces, wrench)
        plant.forward()
        error = plant.acceleration() - state.accel
        result = np.maximum(result, [
            np.linalg.norm(error[:3]) / (np.linalg.norm(state.accel[:3]) + g),
            np.linalg.norm(error[3:]) / (np.linalg.norm(state.accel[3:])
                                         + g / model.platform_radius), violation])
    return result


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--model', help='model YAML file (default: the paper model)')
    parser.add_argument('--states', type=int, default=31,
                        help='states of each motion (default 31)')
    args = parser.parse_args()
    model = load_model(args.model) if args.model else default_model()
    print(f'model {model.source}; {args.states} states of condition 3 and {args.states} of a '
          'random motion')
    print(f'{"tip_share":>10} {"d":>7} {"solref s":>9} {"ratio a":>9} {"ratio alpha":>11} '
          f'{"violation m":>12}')
    for share, impedance, timeconst in SETTINGS:
        linear, angular, violation = worst(model, share, impedance, timeconst, args.states)
        print(f'{share:>10.4g} {impedance:>7} {timeconst:>9} {linear:>9.2g} {angular:>11.2g} '
              f'{violation:>12.2g}')


if __name__ == '__main__':
    main()
