"""
The node's motor outputs (issue 12) with real rclpy.

motor_efforts and motor_currents against the core to 1e-12, stamped with the pose's stamp;
the torque_limit rejection counted; /diagnostics saying whether the drive is on; a bound
without a drive refused at start-up with exit 2.  (Every bad actuator.drive key is refused
at start-up by test_robust_model_files, which runs test_model.MALFORMED through the node.)
"""
from __future__ import annotations

import itertools
import os
from pathlib import Path
import subprocess

import numpy as np
import pytest

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
rclpy = pytest.importorskip('rclpy')

from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rrrp_dynamics.dynamics import InverseDynamics  # noqa: E402
from rrrp_dynamics.model import load_model  # noqa: E402
from rrrp_dynamics.trajectory import PAPER_TIMES  # noqa: E402
import ros_helpers as rh  # noqa: E402, I100
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from test_node import _trajectory_msg, offline, paper_setpoints, Rig, Setpoint  # noqa: E402, I100

DOMAIN_ID = rh.module_domain(47)
REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / 'config' / 'example_drive_6rrrprr.yaml'
HOME = (0.0, 0.0, 0.295)
_namespaces = itertools.count()


@pytest.fixture(scope='module')
def context():
    with rh.ros_context(DOMAIN_ID) as ctx:
        yield ctx


def subscribe_motor_outputs(made):
    """Record motor_efforts and motor_currents of a test_node.Rig: (efforts, currents)."""
    probe, efforts, currents = made.probe, [], []
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    for kind, topic, store in ((JointState, 'motor_efforts', efforts),
                               (Float64MultiArray, 'motor_currents', currents)):
        probe.subs.append(probe.node.create_subscription(
            kind, f'{probe.namespace}/{topic}', probe._recorder(store), qos))
    probe.wait_connected()
    return efforts, currents


@pytest.fixture
def rig(context):
    rigs = []

    def make(**params):
        params.setdefault('diagnostics_period', 0.1)
        rigs.append(Rig(context, f'/drive{os.getpid()}_{next(_namespaces)}', params))
        return rigs[-1]
    yield make
    for made in rigs:
        made.close()


def test_motor_efforts_and_currents_agree_with_the_core(rig):
    """Condition 3 of the paper: θ_m, ω_m, τ_m and i_m of the core to 1e-12, the pose's stamp."""
    made = rig(model_file=str(EXAMPLE))
    motor, currents = subscribe_motor_outputs(made)
    setpoints = paper_setpoints(3, PAPER_TIMES[::3])
    for sp in setpoints:
        made.probe.send(sp)
        made.probe.wait_output(sp.stamp)
    made.probe.wait(lambda: len(motor) == len(currents) == len(setpoints), 'motor outputs')
    expected = offline(setpoints, model=load_model(EXAMPLE))
    for msg, current, result, sp in zip(motor, currents, expected, setpoints):
        assert rh.stamp_ns(msg.header.stamp) == sp.stamp
        assert list(msg.name) == [f'leg{j}_motor' for j in range(1, 7)]
        for got, want in ((msg.position, result.motor.angle),
                          (msg.velocity, result.motor.velocity),
                          (msg.effort, result.motor.torque), (current.data, result.motor.current)):
            np.testing.assert_allclose(np.array(got), want, rtol=0, atol=1e-12)
    _, _, values = made.probe.wait_counts(len(setpoints))
    assert values['drive'].startswith('on: k = 1256.64 rad/m, motor currents on')


def test_torque_limit_rejects_and_counts(rig):
    """A setpoint beyond max_motor_torque is rejected (torque_limit), one within is computed."""
    at_rest = InverseDynamics(load_model(EXAMPLE)).solve(HOME, np.eye(3), np.zeros(6),
                                                         np.zeros(6))
    bound = 1.5 * float(np.max(np.abs(at_rest.motor_torques)))
    made = rig(model_file=str(EXAMPLE), max_motor_torque=bound)
    motor, _ = subscribe_motor_outputs(made)
    heavy = (0.0, 0.0, -200.0, 0.0, 0.0, 0.0)         # 200 N down on the platform
    for k, wrench in ((1, (0.0,) * 6), (2, heavy), (3, (0.0,) * 6)):
        made.probe.send(Setpoint(stamp=k * rh.SEC, wrench=wrench))
    _, _, values = made.probe.wait_counts(2, torque_limit=1)
    assert 'torque_limit' in values['last_error'] and 'leg ' in values['last_error']
    assert f'max_motor_torque {bound:g} N·m' in values['drive']
    made.probe.wait(lambda: len(motor) == 2, 'two motor outputs')
    assert [rh.stamp_ns(m.header.stamp) for m in motor] == [1 * rh.SEC, 3 * rh.SEC]


def test_a_trajectory_point_beyond_the_torque_bound_rejects_the_trajectory(rig):
    """max_motor_torque holds for trajectory points too: the first point beyond it is named."""
    model = load_model(EXAMPLE)
    at_rest = InverseDynamics(model).solve(HOME, np.eye(3), np.zeros(6), np.zeros(6))
    bound = 1.5 * float(np.max(np.abs(at_rest.motor_torques)))
    heave = (0.0, 0.0, 30.0, 0.0, 0.0, 0.0)            # 30 m/s² up at points 4 and 6
    setpoints = [Setpoint(stamp=(k + 1) * rh.SEC // 100, accel=heave if k in (4, 6) else
                          (0.0,) * 6) for k in range(8)]
    torques = [np.max(np.abs(r.motor_torques)) for r in offline(setpoints, model=model)]
    assert [t > bound for t in torques] == [k in (4, 6) for k in range(8)]   # the premise
    made = rig(model_file=str(EXAMPLE), max_motor_torque=bound)
    made.probe.send_setpoint(setpoints[0], _trajectory_msg(setpoints))
    within = setpoints[:4]
    made.probe.send_setpoint(within[0], _trajectory_msg(within, stamp=within[0].stamp + 1))
    made.probe.wait(lambda: made.probe.trajectories, 'the trajectory within the bound')
    assert len(made.probe.trajectories) == 1 and len(made.probe.trajectories[0].points) == 4
    _, _, values = made.probe.wait_diagnostics(
        lambda lv, msg, vals: vals['trajectory_computed'] == '1', 'the trajectory counters')
    assert values['trajectory_rejected.torque_limit'] == '1'
    assert values['trajectory_last_error'].startswith('torque_limit: '), values
    assert 'point 4:' in values['trajectory_last_error'], values['trajectory_last_error']


def test_without_a_drive_there_is_no_motor_topic(rig):
    made = rig()
    names = {name for name, _ in made.node.get_publisher_names_and_types_by_node(
        made.node.get_name(), made.node.get_namespace())}
    assert f'{made.node.get_namespace()}/actuator_efforts' in names
    assert not any('motor' in name for name in names)
    made.probe.send(Setpoint(stamp=rh.SEC))
    _, _, values = made.probe.wait_counts(1)
    assert values['drive'] == 'off'


def test_a_torque_bound_without_a_drive_stops_start_up():
    proc = subprocess.run([rh.node_script(), '--ros-args', '-r', '__ns:=/drive_fail', '-p',
                           'max_motor_torque:=1.0'], capture_output=True, text=True,
                          env=rh.subprocess_env(DOMAIN_ID), timeout=rh.TIMEOUT)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith(f'{rh.NODE_NAME}: error: ')
    assert 'max_motor_torque' in lines[0] and 'no actuator.drive section' in lines[0]
