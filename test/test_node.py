"""
Tests of the ROS 2 node (issue 3) with real rclpy: no mocks of ROS.

DDS stays on this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) in a domain of this
module's own (41).  In-process tests spin the node under test in a background thread with its
own executor and talk to it through a separate probe node (own executor, own thread); the
console-script tests run the installed executable in a subprocess.  No timing assertions:
every wait is a wait-for-condition with a generous timeout.
"""
from __future__ import annotations

import dataclasses
import itertools
import json
import math
import os
from pathlib import Path
import signal
import subprocess
import time

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
import numpy as np
import pytest
from rcl_interfaces.msg import ParameterType
from rclpy.duration import Duration
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
import ros_helpers as rh
from ros_helpers import SEC, TIMEOUT, wait_until
from rrrp_dynamics.cdr import WrenchStampedMessages
from rrrp_dynamics.dynamics import InverseDynamics, JOINT_NUMBERS
from rrrp_dynamics.model import default_model_dict
from rrrp_dynamics.node import (ACTUATOR_NAMES, InverseDynamicsNode, JOINT_STATE_NAMES,
                                NODE_NAME, REJECT_REASONS, StartupError)
from rrrp_dynamics.rotation import matrix_to_quaternion, quaternion_to_matrix, rpy_to_matrix
from rrrp_dynamics.trajectory import paper_condition, PAPER_TIMES, SinusoidalMotion
from trajectory_msgs.msg import JointTrajectory, MultiDOFJointTrajectory
import yaml

# Every test module keeps DDS on this machine (the fixture's ros_context sets it as well).
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

DOMAIN_ID = rh.module_domain(41)
REPO = Path(__file__).resolve().parents[1]
NODE_CONFIG = REPO / 'config' / 'inverse_dynamics_node.yaml'
HOME = (0.0, 0.0, 0.295)
HOME_FORCE = 16.99994   # spec §5/§7: every leg at rest at home under gravity


# ----- ROS plumbing (ros_helpers) -------------------------------------------------------------
@pytest.fixture(scope='module')
def context():
    with rh.ros_context(DOMAIN_ID) as ctx:
        yield ctx


@dataclasses.dataclass
class Setpoint:
    """One setpoint as the probe sends it (vectors in the frames named)."""

    stamp: int                                # ns
    position: tuple = HOME
    quat: tuple = (0.0, 0.0, 0.0, 1.0)        # x, y, z, w
    twist: tuple | None = (0.0,) * 6
    accel: tuple | None = (0.0,) * 6
    wrench: tuple | None = (0.0,) * 6
    pose_frame: str = 'base'
    twist_frame: str = 'base'
    accel_frame: str = 'base'
    wrench_frame: str = 'base'
    twist_stamp: int | None = None            # None: the pose's stamp
    accel_stamp: int | None = None
    wrench_stamp: int | None = None

    def replace(self, **changes):
        return dataclasses.replace(self, **changes)

    def point(self, after=0):
        """Return the point of a setpoint message, time_from_start ``after`` (ns)."""
        return self.position, self.quat, self.twist, self.accel, after

    def message(self, kind):
        """
        Return the message of input ``kind``.

        The message of input ``kind``: 'pose', 'twist', 'accel', 'wrench' or 'setpoint'
        (the one-message form: pose, twist and accel of the pose's stamp and frame).
        """
        if kind == 'pose':
            return rh.pose_msg(self.stamp, self.pose_frame, self.position, self.quat)
        if kind == 'setpoint':
            return rh.setpoint_msg(self.stamp, self.pose_frame, [self.point()])
        build, stamp, frame, values = {
            'twist': (rh.twist_msg, self.twist_stamp, self.twist_frame, self.twist),
            'accel': (rh.accel_msg, self.accel_stamp, self.accel_frame, self.accel),
            'wrench': (rh.wrench_msg, self.wrench_stamp, self.wrench_frame, self.wrench),
        }[kind]
        return build(self.stamp if stamp is None else stamp, frame, values)


class SetpointProbe(rh.Probe):
    """The shared probe, sending Setpoints and waiting for the node's answers to them."""

    def __init__(self, ctx, namespace, target=None, joint_wrenches=False, name='probe'):
        super().__init__(ctx, namespace, name=name, joint_wrenches=joint_wrenches)
        self.target = target            # the node under test when in-process (or None)
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.pubs['setpoint'] = self.node.create_publisher(
            MultiDOFJointTrajectory, f'{namespace}/setpoint', qos)
        self.trajectories = []
        self.subs.append(self.node.create_subscription(
            JointTrajectory, f'{namespace}/feedforward_trajectory',
            self._recorder(self.trajectories), qos))

    # ----- sending ---------------------------------------------------------------------
    def _received(self):
        return self.target.counters()

    def publish_inputs(self, sp):
        """
        Publish the twist, accel and wrench of sp (those not None).

        Twist, accel and wrench of sp (those not None); in-process, wait until the node
        has them, so that the pose that follows is computed with them.
        """
        before = self._received() if self.target else None
        sent = {}
        for name in ('twist', 'accel', 'wrench'):
            if getattr(sp, name) is not None:
                self.publish(name, sp.message(name))
                sent[name] = 1
        if self.target is not None:
            wait_until(lambda: all(self._received()[f'received.{n}'] >= before[f'received.{n}'] + 1
                                   for n in sent), 'the node to receive the inputs')

    def publish_taken(self, name, msg):
        """
        Publish one input; in-process, wait until the node has taken it.

        Publish one input; in-process, wait until the node has taken it.  Messages ready
        in the same executor wait are taken pose last, so without this wait a pose could be
        taken after inputs published after it.
        """
        before = self._received()[f'received.{name}'] if self.target else None
        self.publish(name, msg)
        if self.target is not None:
            wait_until(lambda: self._received()[f'received.{name}'] > before,
                       f'the node to receive the {name}')

    def send(self, sp):
        self.publish_inputs(sp)
        self.publish_taken('pose', sp.message('pose'))

    def send_setpoint(self, sp, msg=None):
        """
        Send the one-message form of a setpoint.

        The one-message form: the wrench (when not None), then the setpoint message
        (``msg``: another message or raw bytes instead of sp's).
        """
        self.publish_inputs(sp.replace(twist=None, accel=None))
        name = 'trajectory' if msg is not None and not isinstance(msg, bytes) \
            and len(msg.points) != 1 else 'setpoint'
        before = self._received()[f'received.{name}'] if self.target else None
        self.publish('setpoint', sp.message('setpoint') if msg is None else msg)
        if self.target is not None:
            wait_until(lambda: self._received()[f'received.{name}'] > before,
                       f'the node to receive the {name}')

    def send_exact(self, sp, order):
        """
        Send a setpoint for sync_policy exact, in the given order.

        sync_policy exact: the wrench first (it is not part of the set), then pose,
        twist and accel in the given order (in-process: arriving in that order).
        """
        if sp.wrench is not None:
            self.publish_inputs(sp.replace(twist=None, accel=None))
        for name in order:
            self.publish_taken(name, sp.message(name))

    # ----- receiving -------------------------------------------------------------------
    def wait_output(self, stamp, timeout=TIMEOUT):
        """
        Wait for the efforts of ``stamp`` and the matching actuator_forces.

        Wait for the efforts of ``stamp`` and the matching actuator_forces; returns the
        index of that output.
        """
        def done():
            if not self.efforts or rh.stamp_ns(self.efforts[-1].header.stamp) != stamp:
                return False
            return len(self.forces) >= len(self.efforts)
        self.wait(done, f'the output of stamp {stamp / SEC:.9f} s', timeout)
        return len(self.efforts) - 1

    def output_stamps(self):
        return [rh.stamp_ns(msg.header.stamp) for msg in self.efforts]

    def wait_counts(self, computed, **rejected):
        """Diagnostics with these counters; checks that rejected = Σ rejected.<reason>."""
        total = sum(rejected.values())

        def ok(level, message, values):
            return (values['computed'] == str(computed) and values['rejected'] == str(total)
                    and all(values[f'rejected.{r}'] == str(n) for r, n in rejected.items()))
        level, message, values = self.wait_diagnostics(
            ok, f'diagnostics with computed={computed}, rejected={rejected}')
        by_reason = {k: int(v) for k, v in values.items() if k.startswith('rejected.')}
        assert sum(by_reason.values()) == int(values['rejected'])
        return level, message, values


class Rig:
    """A node under test in its own namespace and executor, plus its probe."""

    def __init__(self, ctx, namespace, params, joint_wrenches=False, spin=True):
        overrides = [Parameter(name, value=value) for name, value in params.items()]
        self.node = InverseDynamicsNode(context=ctx, namespace=namespace,
                                        parameter_overrides=overrides)
        self.spinner = rh.Spinner(ctx, self.node) if spin else None
        self.probe = SetpointProbe(ctx, namespace, self.node, joint_wrenches=joint_wrenches)
        self.probe.wait_connected()
        self.params_client = None

    def start_spinning(self):
        self.spinner = rh.Spinner(self.node.context, self.node)

    def set_parameters(self, **params):
        """Through the node's parameter service; returns the SetParametersResult list."""
        if self.params_client is None:
            self.params_client = AsyncParameterClient(self.probe.node,
                                                      self.node.get_fully_qualified_name())
            assert self.params_client.wait_for_services(timeout_sec=TIMEOUT)
        future = self.params_client.set_parameters(
            [Parameter(name, value=value) for name, value in params.items()])
        wait_until(future.done, 'the parameter service')
        return future.result().results

    def close(self):
        self.probe.close()
        if self.spinner is not None:
            self.spinner.stop()
        self.node.destroy_node()


_namespaces = itertools.count()


@pytest.fixture
def rig(context):
    rigs = []

    def make(joint_wrenches=False, spin=True, **params):
        params.setdefault('diagnostics_period', 0.1)
        made = Rig(context, f'/idn{next(_namespaces)}', params, joint_wrenches, spin)
        rigs.append(made)
        return made
    yield make
    for made in rigs:
        made.close()


# ----- reference: the core offline --------------------------------------------------------
def offline(setpoints, zero_motion=False, **options):
    """Results of a fresh core over the setpoints, converting like the node does."""
    dyn = InverseDynamics(**options)
    results = []
    for sp in setpoints:
        rotation = quaternion_to_matrix(np.array(sp.quat))
        wrench = None
        if sp.wrench is not None:
            wrench = np.array(sp.wrench, float)
            if sp.wrench_frame == 'platform':
                wrench = np.concatenate([rotation @ wrench[:3], rotation @ wrench[3:]])
        twist = np.zeros(6) if zero_motion or sp.twist is None else sp.twist
        accel = np.zeros(6) if zero_motion or sp.accel is None else sp.accel
        results.append(dyn.solve(sp.position, rotation, twist, accel, wrench))
    return results


def paper_setpoints(condition=3, times=PAPER_TIMES, wrench_frame='base', start=1000):
    """Spec §6 condition ``condition`` as setpoints stamped start + t (s)."""
    out = []
    for t, state, _, wrench in paper_condition(condition, times):
        if wrench_frame == 'platform':      # the same wrench, expressed in P
            r = state.rotation
            wrench = np.concatenate([r.T @ wrench[:3], r.T @ wrench[3:]])
        out.append(Setpoint(stamp=int(round((start + t) * SEC)),
                            position=tuple(state.position),
                            quat=tuple(matrix_to_quaternion(state.rotation)),
                            twist=tuple(state.twist), accel=tuple(state.accel),
                            wrench=tuple(wrench), wrench_frame=wrench_frame))
    return out


def assert_close(actual, expected, tol=1e-9, what=''):
    actual, expected = np.asarray(actual, float), np.asarray(expected, float)
    assert actual.shape == expected.shape, what
    err = float(np.max(np.abs(actual - expected)))
    assert err <= tol, f'{what}: max error {err:.3g} > {tol:g}'


# ----- the paper's trajectory ---------------------------------------------------------------
def test_paper_condition_3_matches_the_core(rig):
    r = rig(joint_wrenches=True)
    setpoints = paper_setpoints(3)
    for sp in setpoints:
        r.probe.send(sp)
        r.probe.wait_output(sp.stamp)
    expected = offline(setpoints)
    probe = r.probe
    wait_until(lambda: len(probe.states) == len(setpoints)
               and all(len(v) == len(setpoints) for v in probe.wrenches.values()),
               'joint states and joint wrenches of every setpoint')
    # Exactly one output per setpoint, stamped with the setpoint's stamp.
    assert probe.output_stamps() == [sp.stamp for sp in setpoints]
    assert len(probe.forces) == len(setpoints)
    assert [rh.stamp_ns(m.header.stamp) for m in probe.states] == [sp.stamp for sp in setpoints]
    for k, (sp, res) in enumerate(zip(setpoints, expected)):
        forces, efforts, states = probe.forces[k], probe.efforts[k], probe.states[k]
        assert_close(forces.data, res.actuator_forces, what=f'actuator_forces t={sp.stamp}')
        assert [d.label for d in forces.layout.dim] == ['leg']
        assert forces.layout.dim[0].size == 6
        assert list(efforts.name) == list(ACTUATOR_NAMES)
        assert_close(efforts.effort, res.actuator_forces, what='actuator_efforts.effort')
        assert_close(efforts.position, res.motion.q[:, 3], what='actuator_efforts.position')
        assert_close(efforts.velocity, res.motion.qd[:, 3], what='actuator_efforts.velocity')
        assert list(states.name) == list(JOINT_STATE_NAMES)
        assert_close(states.position, res.motion.q.ravel(), what='joint_states.position')
        assert_close(states.velocity, res.motion.qd.ravel(), what='joint_states.velocity')
        for j in range(1, 7):
            for b, i in enumerate(JOINT_NUMBERS):
                msg = probe.wrenches[j, i][k]
                assert msg.header.frame_id == f'leg{j}_joint{i}'
                assert rh.stamp_ns(msg.header.stamp) == sp.stamp
                w = msg.wrench
                got = [w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z]
                assert_close(got, res.joint_wrenches[j - 1, b], what=f'leg{j}/joint{i}')
            # Joint 4's force along its axis is the actuator force.
            assert abs(probe.wrenches[j, 4][k].wrench.force.z - efforts.effort[j - 1]) <= 1e-9
    r.probe.wait_counts(len(setpoints))


def test_a_pose_ready_together_with_its_inputs_is_computed_with_them(rig):
    # All four messages are in the node's queues before it spins, so they are ready in the
    # same executor wait, whose callbacks run in the order the subscriptions were created.
    r = rig(spin=False)
    sp = paper_setpoints(3)[5]
    for kind in ('twist', 'accel', 'wrench', 'pose'):
        r.probe.publish(kind, sp.message(kind))
    for kind, pub in r.probe.pubs.items():
        assert pub.wait_for_all_acked(Duration(seconds=TIMEOUT)), f'{kind} not acknowledged'
    r.start_spinning()
    counts = wait_until(lambda: (c := r.node.counters())['computed'] + c['rejected'] and c,
                        'the node to decide the setpoint')
    assert counts['computed'] == 1, {k: n for k, n in counts.items() if n}
    (expected,) = offline([sp])
    efforts = r.probe.efforts[r.probe.wait_output(sp.stamp)]
    assert_close(efforts.velocity, expected.motion.qd[:, 3], what='velocity')
    assert_close(efforts.effort, expected.actuator_forces, what='effort')


def test_serialized_joint_wrenches_are_the_messages_rclpy_would_serialize():
    frames = [f'leg{j}_joint{i}' for j in range(1, 7) for i in JOINT_NUMBERS]
    messages = WrenchStampedMessages(frames)
    rng = np.random.default_rng(3)
    for stamp in (0, 1_797_202_155_220_568_695, 2**31 * SEC - 1):
        wrenches = rng.normal(scale=100.0, size=(len(frames), 6))
        wrenches[0] = [-0.0, 5e-324, 1e300, -1e-300, math.pi, -2.5]
        serialized = messages.serialized(stamp, wrenches)
        assert len(serialized) == len(frames)
        for data, frame, row in zip(serialized, frames, wrenches):
            msg = WrenchStamped()
            rh.set_stamp(msg, stamp)
            msg.header.frame_id = frame
            f, t = msg.wrench.force, msg.wrench.torque
            f.x, f.y, f.z, t.x, t.y, t.z = row.tolist()
            assert data == serialize_message(msg), frame
            back = deserialize_message(data, WrenchStamped)
            assert back.header.frame_id == frame and rh.stamp_ns(back.header.stamp) == stamp
            got = [back.wrench.force.x, back.wrench.force.y, back.wrench.force.z,
                   back.wrench.torque.x, back.wrench.torque.y, back.wrench.torque.z]
            assert got == row.tolist(), frame


def test_platform_frame_wrench_gives_the_same_forces(rig):
    r = rig(publish_joint_wrenches=False)
    times = PAPER_TIMES[::3]
    in_platform = paper_setpoints(3, times, wrench_frame='platform')
    for sp in in_platform:
        r.probe.send(sp)
        r.probe.wait_output(sp.stamp)
    expected = offline(paper_setpoints(3, times, wrench_frame='base'))
    assert r.probe.output_stamps() == [sp.stamp for sp in in_platform]
    for msg, res in zip(r.probe.efforts, expected):
        assert_close(msg.effort, res.actuator_forces, what='platform-frame wrench')


def test_home_under_gravity(rig):
    r = rig()
    sp = Setpoint(stamp=5 * SEC)
    r.probe.send(sp)
    r.probe.wait_output(sp.stamp)
    assert_close(r.probe.efforts[0].effort, [HOME_FORCE] * 6, tol=1e-5)
    level, message, values = r.probe.wait_counts(1)
    assert level == DiagnosticStatus.OK
    assert {f'rejected.{reason}' for reason in REJECT_REASONS} <= set(values)
    for key in ('solver_iterations', 'solver_residual', 'ik_iterations', 'compute_time_last_ms',
                'compute_time_mean_ms', 'compute_time_max_ms', 'input_age.twist_s',
                'input_age.accel_s', 'input_age.wrench_s', 'last_error'):
        assert key in values
    assert float(values['solver_residual']) <= 1e-10
    assert float(values['input_age.twist_s']) == 0.0
    assert math.isfinite(float(values['compute_time_max_ms']))


# ----- bad input ----------------------------------------------------------------------------
NAN, INF = float('nan'), float('inf')


def _wide_model(tmp_path):
    """
    Return the paper model with a long stroke and no force bound.

    The paper model with a long stroke and no force bound: the yaw singularity is reachable.
    """
    data = default_model_dict()
    data['joints']['stroke'] = [0.01, 5.0]
    data['actuator']['max_force'] = 1e12
    path = tmp_path / 'wide.yaml'
    path.write_text(yaml.safe_dump(data))
    return {'model_file': str(path)}


SINGULAR_YAW = tuple(matrix_to_quaternion(rpy_to_matrix(0.0, 0.0, 1.60118)))

# kind -> (node parameters or a function of tmp_path, mutation of a good setpoint, reason)
BAD_INPUTS = {
    'pose_nan': ({}, lambda sp: sp.replace(position=(NAN, 0.0, 0.295)), 'non_finite'),
    'quaternion_inf': ({}, lambda sp: sp.replace(quat=(0.0, 0.0, 0.0, INF)), 'non_finite'),
    'twist_nan': ({}, lambda sp: sp.replace(twist=(0.0, 0.0, 0.0, NAN, 0.0, 0.0)),
                  'non_finite'),
    'accel_inf': ({}, lambda sp: sp.replace(accel=(-INF, 0.0, 0.0, 0.0, 0.0, 0.0)),
                  'non_finite'),
    'wrench_nan': ({}, lambda sp: sp.replace(wrench=(0.0, 0.0, NAN, 0.0, 0.0, 0.0)),
                   'non_finite'),
    'quaternion_zero': ({}, lambda sp: sp.replace(quat=(0.0, 0.0, 0.0, 0.0)),
                        'bad_quaternion'),
    'quaternion_not_unit': ({}, lambda sp: sp.replace(quat=(0.0, 0.0, 0.0, 1.0001)),
                            'bad_quaternion'),
    'pose_frame': ({}, lambda sp: sp.replace(pose_frame='world'), 'wrong_frame'),
    'pose_frame_empty': ({}, lambda sp: sp.replace(pose_frame=''), 'wrong_frame'),
    'twist_frame': ({}, lambda sp: sp.replace(twist_frame='platform'), 'wrong_frame'),
    'accel_frame': ({}, lambda sp: sp.replace(accel_frame='world'), 'wrong_frame'),
    'wrench_frame': ({}, lambda sp: sp.replace(wrench_frame='tool0'), 'wrench_frame'),
    'stamp_regression': ({}, lambda sp: sp.replace(stamp=sp.stamp - 2 * SEC),
                         'stamp_regression'),
    'stale_twist': ({}, lambda sp: sp.replace(twist_stamp=sp.stamp - SEC), 'stale_motion'),
    'future_accel': ({}, lambda sp: sp.replace(accel_stamp=sp.stamp + SEC), 'stale_motion'),
    'stroke_limit': ({}, lambda sp: sp.replace(position=(0.0, 0.0, 0.5)), 'stroke_limit'),
    'unreachable': ({}, lambda sp: sp.replace(position=(0.0, 0.0, -0.3)), 'ik_not_converged'),
    'platform_singularity': (_wide_model, lambda sp: sp.replace(quat=SINGULAR_YAW),
                             'platform_singularity'),
    'force_limit': ({'max_actuator_force': 100.0},
                    lambda sp: sp.replace(wrench=(0.0, 0.0, -2000.0, 0.0, 0.0, 0.0)),
                    'force_limit'),
}


@pytest.mark.parametrize('kind', list(BAD_INPUTS))
def test_bad_input_is_rejected_counted_and_the_node_goes_on(rig, tmp_path, kind):
    params, mutate, reason = BAD_INPUTS[kind]
    r = rig(**(params(tmp_path) if callable(params) else params))
    first, second = Setpoint(stamp=10 * SEC), Setpoint(stamp=12 * SEC)
    bad = mutate(Setpoint(stamp=11 * SEC))
    r.probe.send(first)
    r.probe.wait_output(first.stamp)
    r.probe.send(bad)
    r.probe.send(second)
    r.probe.wait_output(second.stamp)
    # Outputs of one topic arrive in order: nothing came for the bad setpoint.
    assert r.probe.output_stamps() == [first.stamp, second.stamp]
    assert len(r.probe.forces) == 2
    level, message, values = r.probe.wait_counts(2, **{reason: 1})
    assert values['last_error'].startswith(reason + ':')
    assert_close(r.probe.efforts[1].effort, [HOME_FORCE] * 6, tol=1e-5)
    for msg in r.probe.forces + r.probe.efforts:
        values_out = list(msg.data) if hasattr(msg, 'data') else list(msg.effort)
        assert all(math.isfinite(v) for v in values_out)


def test_last_rejected_setpoint_is_an_error_in_diagnostics(rig):
    r = rig()
    r.probe.send(Setpoint(stamp=SEC))
    r.probe.wait_output(SEC)
    r.probe.send(Setpoint(stamp=2 * SEC, position=(0.0, 0.0, 0.5)))
    level, message, values = r.probe.wait_counts(1, stroke_limit=1)
    assert level == DiagnosticStatus.ERROR
    assert 'stroke_limit' in message


def test_solver_not_converged_then_recovers(rig):
    r = rig()
    r.probe.send(Setpoint(stamp=SEC))
    r.probe.wait_output(SEC)
    assert all(res.successful for res in r.set_parameters(solver_rtol=1e-30))
    r.probe.send(Setpoint(stamp=2 * SEC))
    r.probe.wait_counts(1, solver_not_converged=1)
    assert all(res.successful for res in r.set_parameters(solver_rtol=1e-10))
    r.probe.send(Setpoint(stamp=3 * SEC))
    r.probe.wait_output(3 * SEC)
    assert r.probe.output_stamps() == [SEC, 3 * SEC]
    r.probe.wait_counts(2, solver_not_converged=1)


def test_missing_motion_is_rejected_until_it_arrives(rig):
    r = rig()
    r.probe.send(Setpoint(stamp=SEC, twist=None, accel=None, wrench=None))
    r.probe.wait_counts(0, missing_motion=1)
    r.probe.send(Setpoint(stamp=2 * SEC, accel=None, wrench=None))   # twist only: still no accel
    r.probe.wait_counts(0, missing_motion=2)
    good = Setpoint(stamp=3 * SEC, wrench=None)      # a missing wrench is no load
    r.probe.send(good)
    r.probe.wait_output(good.stamp)
    assert r.probe.output_stamps() == [good.stamp]
    assert_close(r.probe.efforts[0].effort, [HOME_FORCE] * 6, tol=1e-5)


def test_quaternion_within_tolerance_and_equal_stamps_are_accepted(rig):
    r = rig()
    almost = Setpoint(stamp=SEC, quat=(0.0, 0.0, 0.0, 1.0 + 5e-7))
    r.probe.send(almost)
    r.probe.wait_output(SEC)
    r.probe.send(Setpoint(stamp=SEC))      # equal stamp: allowed with sync_policy latest
    wait_until(lambda: len(r.probe.efforts) == 2, 'the second output of the same stamp')
    r.probe.wait_counts(2)


def test_every_rejection_counts_once(rig):
    """A mix of bad setpoints: Σ rejected.<reason> = rejected, computed + rejected = poses."""
    r = rig()
    kinds = ['pose_nan', 'quaternion_zero', 'pose_frame', 'stale_twist', 'stroke_limit',
             'wrench_frame', 'twist_nan']
    expected = {}
    stamp = 100 * SEC
    for kind in kinds:
        _, mutate, reason = BAD_INPUTS[kind]
        stamp += SEC
        r.probe.send(Setpoint(stamp=stamp))
        stamp += SEC
        r.probe.send(mutate(Setpoint(stamp=stamp)))
        expected[reason] = expected.get(reason, 0) + 1
    stamp += SEC
    r.probe.send(Setpoint(stamp=stamp))
    r.probe.wait_output(stamp)
    level, message, values = r.probe.wait_counts(len(kinds) + 1, **expected)
    assert int(values['computed']) + int(values['rejected']) == int(values['received.pose'])


# ----- stale inputs, missing_motion: zero, sync_policy: exact ------------------------------
def test_stale_wrench_is_dropped_with_a_warning(rig):
    r = rig(input_timeout=0.05)
    load = (5.0, -3.0, -40.0, 0.5, 0.2, -0.1)
    fresh = Setpoint(stamp=SEC, wrench=load)
    stale = Setpoint(stamp=2 * SEC, wrench=load, wrench_stamp=2 * SEC - SEC // 2)
    r.probe.send(fresh)
    r.probe.wait_output(fresh.stamp)
    r.probe.send(stale)
    r.probe.wait_output(stale.stamp)
    expected = offline([fresh, stale.replace(wrench=None)])
    assert_close(r.probe.efforts[0].effort, expected[0].actuator_forces, what='with load')
    assert_close(r.probe.efforts[1].effort, expected[1].actuator_forces, what='load dropped')
    assert abs(r.probe.efforts[0].effort[0] - r.probe.efforts[1].effort[0]) > 1.0
    level, message, values = r.probe.wait_counts(2)
    assert values['wrench_dropped'] == '1'


def test_stale_and_missing_motion_taken_as_zero(rig):
    r = rig(missing_motion='zero')
    setpoints = [sp.replace(twist=None, accel=None) for sp in paper_setpoints(2)[::5]]
    for sp in setpoints:
        r.probe.send(sp)
        r.probe.wait_output(sp.stamp)
    # A twist far from the pose's stamp is stale: also taken as zero.
    moving = paper_setpoints(2)[-1]
    stale = moving.replace(stamp=moving.stamp + 10 * SEC, twist_stamp=moving.stamp,
                           accel_stamp=moving.stamp)
    r.probe.send(stale)
    r.probe.wait_output(stale.stamp)
    expected = offline(setpoints + [stale], zero_motion=True)
    for msg, res in zip(r.probe.efforts, expected):
        assert_close(msg.effort, res.actuator_forces, what='quasi-static')
    level, message, values = r.probe.wait_counts(len(setpoints) + 1)
    assert int(values['motion_zeroed']) == len(setpoints) + 1       # once a setpoint


def test_sync_policy_exact_matches_the_core_whatever_the_arrival_order(rig):
    r = rig(sync_policy='exact', publish_joint_wrenches=False)
    setpoints = paper_setpoints(3)
    orders = list(itertools.permutations(('pose', 'twist', 'accel')))
    for k, sp in enumerate(setpoints):
        r.probe.send_exact(sp, orders[k % len(orders)])
        r.probe.wait_output(sp.stamp)
    assert r.probe.output_stamps() == [sp.stamp for sp in setpoints]
    for msg, res in zip(r.probe.efforts, offline(setpoints)):
        assert_close(msg.effort, res.actuator_forces, what='exact')
    r.probe.wait_counts(len(setpoints))


def test_sync_policy_exact_waits_for_the_matching_stamps(rig):
    r = rig(sync_policy='exact', input_timeout=100.0)
    a, b, c = Setpoint(stamp=SEC), Setpoint(stamp=2 * SEC), Setpoint(stamp=3 * SEC)
    # a: the pose and a twist of another stamp only — not complete.
    r.probe.send_exact(a.replace(wrench=None), ['pose'])
    r.probe.send_exact(b.replace(wrench=None), ['twist'])
    r.probe.send_exact(a.replace(wrench=None), ['accel'])
    # b completes first: a can no longer be computed (its output would go back in time).
    r.probe.send_exact(b.replace(wrench=None), ['accel', 'pose'])
    r.probe.wait_output(b.stamp)
    r.probe.wait_counts(1, missing_motion=1)
    # A repeated stamp is refused; the next complete set is computed.
    r.probe.send_exact(b.replace(wrench=None), ['pose'])
    r.probe.send_exact(c.replace(wrench=None), ['twist', 'accel', 'pose'])
    r.probe.wait_output(c.stamp)
    assert r.probe.output_stamps() == [b.stamp, c.stamp]
    level, message, values = r.probe.wait_counts(2, missing_motion=1, duplicate_stamp=1)
    assert values['pending_setpoints'] == '0'


def test_sync_policy_exact_never_publishes_back_in_time(rig):
    r = rig(sync_policy='exact', input_timeout=100.0)
    early, late = Setpoint(stamp=2 * SEC, wrench=None), Setpoint(stamp=3 * SEC, wrench=None)
    r.probe.send_exact(late, ['pose'])
    r.probe.send_exact(early, ['pose', 'twist'])     # older than a pending pose: waits too
    r.probe.send_exact(late, ['twist', 'accel'])     # late completes first
    r.probe.wait_output(late.stamp)
    r.probe.wait_counts(1, missing_motion=1)        # early can no longer be published
    r.probe.send_exact(early, ['accel'])             # too late: ignored
    final = Setpoint(stamp=4 * SEC, wrench=None)
    r.probe.send_exact(final, ['accel', 'twist', 'pose'])
    r.probe.wait_output(final.stamp)
    assert r.probe.output_stamps() == [late.stamp, final.stamp]
    level, message, values = r.probe.wait_counts(2, missing_motion=1)
    assert values['ignored_inputs'] == '1'


def test_sync_policy_exact_rejects_poses_whose_motion_never_comes(rig):
    r = rig(sync_policy='exact', input_timeout=0.5)
    r.probe.send_exact(Setpoint(stamp=SEC, wrench=None), ['pose', 'twist'])   # no accel
    later = Setpoint(stamp=3 * SEC, wrench=None)                              # > 0.5 s later
    r.probe.send_exact(later, ['twist', 'accel', 'pose'])
    r.probe.wait_output(later.stamp)
    r.probe.wait_counts(1, missing_motion=1)


# ----- the one-message form: setpoint (trajectory_msgs/MultiDOFJointTrajectory) ------------
def random_setpoints(seed, count=25, start=2000):
    """
    Return a random smooth motion with a random wrench as setpoints.

    A random smooth motion (rrrp_dynamics.trajectory.SinusoidalMotion) with a random
    wrench, stamped start + t (s).
    """
    rng = np.random.default_rng(seed)
    motion = SinusoidalMotion.random(rng)
    out = []
    for t in np.linspace(0.0, 2.0, count):
        state = motion.state(float(t))
        wrench = rng.uniform(-20.0, 20.0, 6) * [1, 1, 1, 0.1, 0.1, 0.1]
        out.append(Setpoint(stamp=int(round((start + t) * SEC)), position=tuple(state.position),
                            quat=tuple(matrix_to_quaternion(state.rotation)),
                            twist=tuple(state.twist), accel=tuple(state.accel),
                            wrench=tuple(wrench)))
    return out


def _outputs(probe, count):
    probe.wait(lambda: len(probe.efforts) >= count and len(probe.forces) >= count
               and len(probe.states) >= count, f'{count} outputs')
    return probe.efforts[:count], probe.forces[:count], probe.states[:count]


@pytest.mark.parametrize('motion', ['paper', 'random'])
def test_setpoint_and_four_topics_give_the_same_forces(rig, motion):
    setpoints = (paper_setpoints(3, wrench_frame='platform') if motion == 'paper'
                 else random_setpoints(5))
    four, one = rig(publish_joint_wrenches=False), rig(publish_joint_wrenches=False)
    for sp in setpoints:
        four.probe.send(sp)
        one.probe.send_setpoint(sp)
        four.probe.wait_output(sp.stamp)
        one.probe.wait_output(sp.stamp)
    expected = offline(setpoints)
    (e4, f4, s4), (e1, f1, s1) = _outputs(four.probe, len(setpoints)), _outputs(
        one.probe, len(setpoints))
    assert one.probe.output_stamps() == [sp.stamp for sp in setpoints]
    for k, res in enumerate(expected):
        assert_close(e1[k].effort, e4[k].effort, tol=1e-12, what='setpoint vs four topics')
        assert_close(f1[k].data, f4[k].data, tol=1e-12, what='actuator_forces')
        assert_close(e1[k].velocity, e4[k].velocity, tol=1e-12, what='q̇4')
        assert_close(s1[k].position, s4[k].position, tol=1e-12, what='joint_states')
        assert_close(e1[k].effort, res.actuator_forces, what='setpoint vs the core')
    _, _, values = one.probe.wait_counts(len(setpoints))
    assert values['received.setpoint'] == str(len(setpoints))
    assert values['received.pose'] == '0'


#: Reasons of the four topics that one message cannot produce: its twist and acceleration
#: have the pose's frame and stamp.
FOUR_TOPIC_ONLY = {'twist_frame', 'accel_frame', 'stale_twist', 'future_accel'}


def _bad_message(kind, sp):
    msg = sp.message('setpoint')
    if kind == 'wrong_joint':
        msg.joint_names = ['platform_link']
    elif kind == 'two_joints':
        msg.joint_names = ['platform', 'platform']
    elif kind == 'two_transforms':
        msg.points[0].transforms = list(msg.points[0].transforms) * 2
    elif kind == 'two_velocities':
        msg.points[0].velocities = list(msg.points[0].velocities) * 2
    elif kind == 'no_velocities':
        msg.points[0].velocities = []
    elif kind == 'no_accelerations':
        msg.points[0].accelerations = []
    elif kind == 'truncated':
        return serialize_message(msg)[:60]
    elif kind == 'garbage':
        return bytes(range(7, 200))
    return msg


SETPOINT_ONLY = {'wrong_joint': 'wrong_joint', 'two_joints': 'wrong_joint',
                 'two_transforms': 'mismatched_lengths', 'two_velocities': 'mismatched_lengths',
                 'no_velocities': 'missing_motion', 'no_accelerations': 'missing_motion',
                 'truncated': 'malformed_message', 'garbage': 'malformed_message'}


@pytest.mark.parametrize('kind', [k for k in BAD_INPUTS if k not in FOUR_TOPIC_ONLY]
                         + list(SETPOINT_ONLY))
def test_bad_setpoint_message_is_rejected_counted_and_the_node_goes_on(rig, tmp_path, kind):
    params, mutate, reason = BAD_INPUTS.get(kind, ({}, None, SETPOINT_ONLY.get(kind)))
    r = rig(**(params(tmp_path) if callable(params) else params))
    first, second = Setpoint(stamp=10 * SEC), Setpoint(stamp=12 * SEC)
    bad = Setpoint(stamp=11 * SEC)
    r.probe.send_setpoint(first)
    r.probe.wait_output(first.stamp)
    if mutate is not None:
        r.probe.send_setpoint(mutate(bad))
    else:
        r.probe.send_setpoint(bad, _bad_message(kind, bad))
    r.probe.send_setpoint(second)
    r.probe.wait_output(second.stamp)
    assert r.probe.output_stamps() == [first.stamp, second.stamp]
    level, message, values = r.probe.wait_counts(2, **{reason: 1})
    assert values['last_error'].startswith(reason + ':')
    assert values['received.setpoint'] == '3'
    if reason == 'malformed_message':
        assert values['malformed.setpoint'] == '1'
    assert_close(r.probe.efforts[1].effort, [HOME_FORCE] * 6, tol=1e-5)


def test_setpoint_without_motion_is_quasi_static_with_missing_motion_zero(rig):
    r = rig(missing_motion='zero')
    moving = paper_setpoints(2)[7]
    msg = moving.message('setpoint')
    msg.points[0].velocities, msg.points[0].accelerations = [], []
    r.probe.send_setpoint(moving, msg)
    r.probe.wait_output(moving.stamp)
    (expected,) = offline([moving], zero_motion=True)
    assert_close(r.probe.efforts[0].effort, expected.actuator_forces, what='quasi-static')
    _, _, values = r.probe.wait_counts(1)
    assert values['motion_zeroed'] == '1'               # one setpoint (twist and accel zeroed)


def test_setpoint_duplicate_stamp_with_sync_policy_exact(rig):
    r = rig(sync_policy='exact')
    sp = Setpoint(stamp=SEC)
    r.probe.send_setpoint(sp)
    r.probe.wait_output(sp.stamp)
    r.probe.send_setpoint(sp)                     # a complete set: computed at once, once
    later = Setpoint(stamp=2 * SEC)
    r.probe.send_setpoint(later)
    r.probe.wait_output(later.stamp)
    assert r.probe.output_stamps() == [SEC, 2 * SEC]
    r.probe.wait_counts(2, duplicate_stamp=1)


def test_a_failing_diagnostics_report_is_counted_and_logged_never_fatal(rig, monkeypatch):
    r = rig(diagnostics_period=0.05)
    counters = r.node._stream.counters

    def broken(*args, **kwargs):
        raise RuntimeError('a broken report')
    monkeypatch.setattr(r.node._report, 'make', broken)
    wait_until(lambda: counters.report_errors >= 2, 'two failed diagnostics reports')
    assert r.spinner.alive(), f'the executor died: {r.spinner.error!r}'
    monkeypatch.undo()
    seen = len(r.probe.diagnostics)
    r.probe.wait(lambda: len(r.probe.diagnostics) > seen, 'a report after the failures')
    sp = Setpoint(stamp=SEC)
    r.probe.send(sp)
    r.probe.wait_output(sp.stamp)


# ----- trajectories: a setpoint message of N > 1 points ------------------------------------
def _trajectory_msg(setpoints, stamp=None):
    """
    Return the setpoints as one trajectory message.

    The setpoints as one trajectory: header.stamp = the first stamp, time_from_start =
    each stamp − the first.
    """
    first = setpoints[0].stamp if stamp is None else stamp
    return rh.setpoint_msg(first, 'base', [sp.point(sp.stamp - first) for sp in setpoints])


def _trajectory_arrays(msg):
    names = ('positions', 'velocities', 'accelerations', 'effort')
    return {name: np.array([getattr(p, name) for p in msg.points]) for name in names}


def test_a_trajectory_of_n_points_equals_n_single_setpoints(rig):
    r = rig(publish_joint_wrenches=False)
    load = (3.0, -2.0, 5.0, 0.2, -0.1, 0.3)            # ON the platform, in P: rotates
    setpoints = [sp.replace(wrench=load, wrench_frame='platform')
                 for sp in paper_setpoints(3)]
    r.probe.publish_inputs(setpoints[0].replace(twist=None, accel=None))
    msg = _trajectory_msg(setpoints)
    r.probe.send_setpoint(setpoints[0].replace(wrench=None), msg)
    r.probe.wait(lambda: r.probe.trajectories, 'the feedforward trajectory')
    (out,) = r.probe.trajectories
    assert rh.stamp_ns(out.header.stamp) == setpoints[0].stamp
    assert list(out.joint_names) == list(ACTUATOR_NAMES)
    assert [(p.time_from_start.sec, p.time_from_start.nanosec) for p in out.points] == [
        (p.time_from_start.sec, p.time_from_start.nanosec) for p in msg.points]
    got = _trajectory_arrays(out)
    singles = offline(setpoints)
    assert_close(got['effort'], [res.actuator_forces for res in singles], what='f_4jz')
    assert_close(got['positions'], [res.motion.q[:, 3] for res in singles], tol=1e-11,
                 what='q4')
    assert_close(got['velocities'], [res.motion.qd[:, 3] for res in singles], tol=1e-11,
                 what='q̇4')
    assert_close(got['accelerations'], [res.motion.qdd[:, 3] for res in singles], tol=1e-9,
                 what='q̈4')
    # The same points as single setpoints through the node: the same answers.
    for sp in setpoints:
        r.probe.send_setpoint(sp)
        r.probe.wait_output(sp.stamp)
    assert_close(got['effort'], [m.effort for m in r.probe.efforts], what='vs single setpoints')
    _, _, values = r.probe.wait_counts(len(setpoints))
    assert values['trajectory_computed'] == '1' and values['trajectory_rejected'] == '0'
    assert values['trajectory_points_last'] == str(len(setpoints))


def test_trajectories_are_answered_in_order_while_single_setpoints_flow(rig):
    """Trajectories go to the worker one at a time, in order; setpoints are answered meanwhile."""
    r = rig(publish_joint_wrenches=False)
    setpoints = paper_setpoints(3)
    stamps = [setpoints[0].stamp + k for k in range(3)]
    for stamp in stamps:
        r.probe.send_setpoint(setpoints[0], _trajectory_msg(setpoints, stamp=stamp))
    for sp in setpoints[:10]:
        r.probe.send_setpoint(sp)
    r.probe.wait(lambda: len(r.probe.trajectories) == 3, 'three feedforward trajectories')
    assert [rh.stamp_ns(m.header.stamp) for m in r.probe.trajectories] == stamps
    first = _trajectory_arrays(r.probe.trajectories[0])['effort']
    for out in r.probe.trajectories[1:]:          # each starts afresh: the same answer
        assert_close(_trajectory_arrays(out)['effort'], first, tol=1e-9, what='f_4jz')
    r.probe.wait(lambda: len(r.probe.efforts) == 10, 'the ten single setpoints answered')
    assert [rh.stamp_ns(m.header.stamp) for m in r.probe.efforts] == [
        sp.stamp for sp in setpoints[:10]]
    _, _, values = r.probe.wait_diagnostics(
        lambda lv, msg, vals: vals['trajectory_computed'] == '3' and vals['computed'] == '10',
        'the trajectory and setpoint counters')
    assert values['trajectory_rejected'] == '0' and values['rejected'] == '0'
    assert r.node.trajectories_idle()


def _bad_trajectory(kind, setpoints):
    msg = _trajectory_msg(setpoints)
    if kind == 'empty':
        msg.points = []
    elif kind == 'mismatched':
        msg.points[3].velocities = list(msg.points[3].velocities) * 2
    elif kind == 'two_transforms':
        msg.points[2].transforms = list(msg.points[2].transforms) * 2
    elif kind == 'unordered':
        msg.points[4].time_from_start = msg.points[3].time_from_start
    elif kind == 'non_finite':
        msg.points[5].transforms[0].translation.x = NAN
    elif kind == 'bad_quaternion':
        msg.points[1].transforms[0].rotation.w = 1.1
    elif kind == 'no_accelerations':
        msg.points[6].accelerations = []
    elif kind == 'stroke_limit':
        msg.points[4].transforms[0].translation.z = 0.5
    elif kind == 'wrong_joint':
        msg.joint_names = ['base']
    elif kind == 'wrong_frame':
        msg.header.frame_id = 'world'
    return msg


#: kind -> (reason, the point named in trajectory_last_error or None)
BAD_TRAJECTORIES = {'too_many_points': ('too_many_points', None),
                    'empty': ('empty_trajectory', None),
                    'mismatched': ('mismatched_lengths', 3),
                    'two_transforms': ('mismatched_lengths', 2),
                    'unordered': ('unordered_time', 4), 'non_finite': ('non_finite', 5),
                    'bad_quaternion': ('bad_quaternion', 1),
                    'no_accelerations': ('missing_motion', 6),
                    'stroke_limit': ('stroke_limit', 4), 'wrong_joint': ('wrong_joint', None),
                    'wrong_frame': ('wrong_frame', None)}


@pytest.mark.parametrize('kind', list(BAD_TRAJECTORIES))
def test_a_bad_trajectory_is_rejected_whole_with_its_reason(rig, kind):
    reason, point = BAD_TRAJECTORIES[kind]
    r = rig(max_trajectory_points=len(PAPER_TIMES) - 1 if kind == 'too_many_points' else 100)
    setpoints = paper_setpoints(3)
    r.probe.send_setpoint(setpoints[0], _bad_trajectory(kind, setpoints))
    good = setpoints[:5]
    r.probe.send_setpoint(good[0], _trajectory_msg(good, stamp=good[0].stamp + 1))
    r.probe.wait(lambda: r.probe.trajectories, 'the good trajectory after the bad one')
    (out,) = r.probe.trajectories                   # nothing of the bad one was published
    assert len(out.points) == len(good)
    _, _, values = r.probe.wait_diagnostics(
        lambda lv, msg, vals: vals['trajectory_computed'] == '1', 'the trajectory counters')
    assert values['trajectory_rejected'] == '1'
    assert values[f'trajectory_rejected.{reason}'] == '1', values['trajectory_last_error']
    error = values['trajectory_last_error']
    assert error.startswith(reason + ':'), error
    if point is not None:
        assert f'point {point}:' in error, error
    assert values['computed'] == '0' and values['rejected'] == '0'   # no setpoint counted
    # The stream is untouched: a single setpoint at the first stamp is computed.
    r.probe.send_setpoint(setpoints[0])
    r.probe.wait_output(setpoints[0].stamp)


# ----- parameters --------------------------------------------------------------------------
def test_parameters_are_declared_with_descriptors(rig):
    r = rig()
    node = r.node
    read_only = {'model_file', 'base_frame', 'platform_frame', 'gravity', 'formulation',
                 'solver', 'max_actuator_force', 'qos_depth', 'diagnostics_period'}
    changeable = {'solver_rtol', 'input_timeout', 'sync_policy', 'missing_motion',
                  'publish_joint_wrenches', 'publish_joint_states', 'condition_warn'}
    for name in read_only | changeable:
        descriptor = node.describe_parameter(name)
        assert descriptor.description, name
        assert descriptor.read_only == (name in read_only), name
    assert node.describe_parameter('input_timeout').floating_point_range
    assert node.describe_parameter('qos_depth').integer_range
    assert node.describe_parameter('gravity').type == ParameterType.PARAMETER_DOUBLE_ARRAY
    assert node.get_parameter('model_file').value == ''
    assert list(node.get_parameter('gravity').value) == [0.0, 0.0, -9.8]


def test_bad_run_time_parameters_are_refused_with_a_reason(rig):
    r = rig()
    for name, value in (('sync_policy', 'sometimes'), ('missing_motion', 'maybe'),
                        ('solver_rtol', 0.0), ('input_timeout', -1.0),
                        ('condition_warn', 1e9), ('formulation', 'paper'),
                        ('model_file', '/tmp/other.yaml'), ('input_timeout', 'soon')):
        (result,) = r.set_parameters(**{name: value})
        assert not result.successful, (name, value)
        assert result.reason, (name, value)
    assert r.node.get_parameter('sync_policy').value == 'latest'
    (result,) = r.set_parameters(input_timeout=0.5)
    assert result.successful
    assert r.node.get_parameter('input_timeout').value == 0.5


def test_joint_wrenches_can_be_switched_on_at_run_time(rig):
    r = rig(publish_joint_wrenches=False)
    fq = r.node.get_name(), r.node.get_namespace()

    def wrench_topics():
        topics = r.node.get_publisher_names_and_types_by_node(*fq)
        return [name for name, _ in topics if '/joint_wrenches/' in name]
    assert wrench_topics() == []
    assert all(res.successful for res in r.set_parameters(publish_joint_wrenches=True))
    assert len(wait_until(lambda: len(wrench_topics()) == 30 and wrench_topics(),
                          'the 30 joint wrench publishers')) == 30
    probe = rh.Probe(r.probe.node.context, r.probe.namespace, name='wrench_probe',
                     outputs=False, joint_wrenches=True, diagnostics=False)
    try:
        wait_until(lambda: all(s.get_publisher_count() > 0 for s in probe.subs),
                   'joint wrench subscriptions to match')
        sp = Setpoint(stamp=SEC)
        r.probe.send(sp)
        r.probe.wait_output(sp.stamp)
        wait_until(lambda: all(len(v) == 1 for v in probe.wrenches.values()),
                   'one wrench per joint')
        for j in range(1, 7):
            assert abs(probe.wrenches[j, 4][0].wrench.force.z
                       - r.probe.efforts[0].effort[j - 1]) <= 1e-9
    finally:
        probe.close()


def test_condition_warning_in_diagnostics(rig):
    r = rig(condition_warn=50.0)       # home: leg condition ≈ 8.2, platform ≈ 108
    r.probe.send(Setpoint(stamp=SEC))
    r.probe.wait_output(SEC)
    level, message, values = r.probe.wait_diagnostics(
        lambda lv, msg, vals: vals['computed'] == '1' and lv == DiagnosticStatus.WARN,
        'a WARN report')
    assert 'condition' in message
    assert float(values['platform_condition']) > 50.0
    assert 1.0 < float(values['leg_condition_max']) < 50.0
    assert all(res.successful for res in r.set_parameters(condition_warn=1e3))
    r.probe.wait_diagnostics(lambda lv, msg, vals: lv == DiagnosticStatus.OK, 'an OK report')


def test_start_up_errors_name_the_parameter(context, tmp_path):
    bad_model = tmp_path / 'bad.yaml'
    data = default_model_dict()
    data['links']['L3']['inertia'] = [-8.8e-4, 8.8e-4, 3.0e-5]
    bad_model.write_text(yaml.safe_dump(data))
    cases = [({'formulation': 'fast'}, 'formulation'), ({'solver': 'qr'}, 'solver'),
             ({'sync_policy': 'never'}, 'sync_policy'), ({'qos_depth': 0}, 'qos_depth'),
             ({'gravity': [0.0, NAN, -9.8]}, 'gravity'), ({'base_frame': ''}, 'base_frame'),
             ({'platform_frame': 'base'}, 'platform_frame'),
             ({'model_file': str(tmp_path / 'missing.yaml')}, 'missing.yaml'),
             ({'model_file': str(bad_model)}, 'links.L3.inertia')]
    for params, needle in cases:
        overrides = [Parameter(k, value=v) for k, v in params.items()]
        with pytest.raises(StartupError, match=needle.replace('.', r'\.')):
            InverseDynamicsNode(context=context, namespace='/idn_startup',
                                parameter_overrides=overrides)


# ----- the console script --------------------------------------------------------------------
def _answers(context, namespace, proc):
    """
    Send home setpoints until the node in a subprocess answers.

    Send home setpoints (one twist/accel stamp, equal pose stamps) until the node in a
    subprocess answers; returns the first efforts message.
    """
    probe = SetpointProbe(context, namespace)
    try:
        wait_until(lambda: proc.poll() is not None
                   or (all(p.get_subscription_count() > 0 for p in probe.pubs.values())
                       and probe.subs[1].get_publisher_count() > 0),
                   'the subprocess node to connect')
        assert proc.poll() is None, proc.communicate()[1]
        sp = Setpoint(stamp=7 * SEC)
        deadline = time.monotonic() + TIMEOUT
        while not probe.efforts:
            assert time.monotonic() < deadline, 'the subprocess node did not answer'
            assert proc.poll() is None, proc.communicate()[1]
            probe.send(sp)
            time.sleep(0.2)
        return probe.efforts[0]
    finally:
        probe.close()


def _stop(proc, sig):
    proc.send_signal(sig)
    try:
        out, err = proc.communicate(timeout=TIMEOUT)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        raise AssertionError(f'the node did not stop on {sig!r}: {err}')
    return proc.returncode, err


@pytest.mark.parametrize('form, sig', [('-p', signal.SIGINT), ('--params-file', signal.SIGINT),
                                       ('--params-file', signal.SIGTERM)])
def test_console_script_starts_answers_and_stops_cleanly(context, tmp_path, form, sig):
    namespace = f'/idn_proc{next(_namespaces)}'
    if form == '-p':
        ros_args = ['-p', 'missing_motion:=zero', '-p', 'diagnostics_period:=0.5',
                    '-p', 'gravity:=[0.0, 0.0, -9.8]']
    else:
        override = tmp_path / 'override.yaml'
        override.write_text('/**/inverse_dynamics_node:\n  ros__parameters:\n'
                            '    missing_motion: zero\n    input_timeout: 0.25\n')
        ros_args = ['--params-file', str(NODE_CONFIG), '--params-file', str(override)]
    proc = subprocess.Popen([rh.node_script(), '--ros-args', '-r', f'__ns:={namespace}',
                             *ros_args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=rh.subprocess_env(DOMAIN_ID))
    try:
        rh.wait_ready(proc, proc.stderr)
        efforts = _answers(context, namespace, proc)
        assert_close(efforts.effort, [HOME_FORCE] * 6, tol=1e-5)
    finally:
        code, err = _stop(proc, sig)
    assert code == 0, err
    assert 'Traceback' not in err, err


#: A sitecustomize that makes the node see an rclpy of another major version.
FAKE_RCLPY_8 = """import importlib.metadata as metadata
_version = metadata.version


def _fake(name):
    return '8.0.0' if name == 'rclpy' else _version(name)


metadata.version = _fake
"""


@pytest.mark.parametrize('how', ['fake_rclpy_8', 'forced'])
def test_the_node_falls_back_to_rclpys_executor_with_one_warning(context, tmp_path, how):
    """An rclpy the fast executor was not written for, or RRRP_EXECUTOR=rclpy: still works."""
    namespace = f'/idn_fallback{next(_namespaces)}'
    env = rh.subprocess_env(DOMAIN_ID)
    env.pop('RRRP_EXECUTOR', None)
    if how == 'fake_rclpy_8':
        (tmp_path / 'sitecustomize.py').write_text(FAKE_RCLPY_8)
        env['PYTHONPATH'] = os.pathsep.join(p for p in (str(tmp_path), env.get('PYTHONPATH'))
                                            if p)
        why = 'rclpy 8.0.0, not 7.x (Jazzy)'
    else:
        env['RRRP_EXECUTOR'] = 'rclpy'
        why = 'RRRP_EXECUTOR=rclpy'
    log = tmp_path / 'node.log'
    with open(log, 'wb') as out:
        proc = subprocess.Popen([rh.node_script(), '--ros-args', '-r', f'__ns:={namespace}'],
                                stdout=out, stderr=subprocess.STDOUT, env=env)
    try:
        rh.wait_ready(proc, log)
        efforts = _answers(context, namespace, proc)
        assert_close(efforts.effort, [HOME_FORCE] * 6, tol=1e-5)
    finally:
        code, _ = _stop(proc, signal.SIGINT)
    text = log.read_text()
    warnings = [line for line in text.splitlines() if 'SingleThreadedExecutor' in line]
    assert len(warnings) == 1, text
    assert '[WARN]' in warnings[0] and warnings[0].endswith(why), warnings[0]
    assert code == 0 and 'Traceback' not in text, text


def test_the_stage_timing_hook_writes_the_nodes_stages_when_asked(context, tmp_path):
    """RRRP_NODE_PROFILE=<file>: the node times its stages and writes them when it stops."""
    namespace = f'/idn_profile{next(_namespaces)}'
    out = tmp_path / 'stages.json'
    env = {**rh.subprocess_env(DOMAIN_ID), 'RRRP_NODE_PROFILE': str(out)}
    log = tmp_path / 'node.log'
    with open(log, 'wb') as stream:
        proc = subprocess.Popen([rh.node_script(), '--ros-args', '-r', f'__ns:={namespace}'],
                                stdout=stream, stderr=subprocess.STDOUT, env=env)
    try:
        rh.wait_ready(proc, log)
        _answers(context, namespace, proc)
    finally:
        code, _ = _stop(proc, signal.SIGINT)
    assert code == 0, log.read_text()
    stages = json.loads(out.read_text())
    totals, calls = stages['totals_ns'], stages['calls']
    assert stages['counters']['computed'] >= 1
    assert calls['callbacks'] >= stages['counters']['computed']
    assert all(totals[stage] > 0 for stage in ('decode', 'core', 'publish', 'callbacks'))
    assert totals['callbacks'] >= totals['decode'] + totals['core'] + totals['publish']
    assert stages['process_ns'] >= stages['main_ns'] >= totals['callbacks']


def _broken_model(tmp_path):
    data = default_model_dict()
    data['links']['L3']['inertia'] = [-8.8e-4, 8.8e-4, 3.0e-5]
    path = tmp_path / 'broken_model.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize('case', ['broken_model', 'bad_choice', 'bad_type', 'out_of_range',
                                  'missing_params_file'])
def test_console_script_start_up_error_is_one_line_and_exit_2(tmp_path, case):
    if case == 'broken_model':
        path = _broken_model(tmp_path)
        args, needles = ['-p', f'model_file:={path}'], [str(path), 'links.L3.inertia']
    elif case == 'bad_choice':
        args, needles = ['-p', 'solver:=qr'], ['solver', 'qr']
    elif case == 'bad_type':
        args, needles = ['-p', 'qos_depth:=deep'], ['qos_depth']
    elif case == 'out_of_range':
        args, needles = ['-p', 'input_timeout:=-1.0'], ['input_timeout']
    else:
        path = tmp_path / 'no_such_params.yaml'
        args, needles = ['--params-file', str(path)], [str(path)]
    proc = subprocess.run([rh.node_script(), '--ros-args', '-r', '__ns:=/idn_fail', *args],
                          capture_output=True, text=True, env=rh.subprocess_env(DOMAIN_ID),
                          timeout=TIMEOUT)
    assert proc.returncode == 2, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith(f'{NODE_NAME}: error:'), lines[0]
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])


def test_console_script_refuses_stray_arguments_and_has_help():
    proc = subprocess.run([rh.node_script(), 'model.yaml'], capture_output=True, text=True,
                          env=rh.subprocess_env(DOMAIN_ID), timeout=TIMEOUT)
    assert proc.returncode == 2
    assert 'model.yaml' in proc.stderr and 'Traceback' not in proc.stderr
    proc = subprocess.run([rh.node_script(), '--help'], capture_output=True, text=True,
                          env=rh.subprocess_env(DOMAIN_ID), timeout=TIMEOUT)
    assert proc.returncode == 0
    assert 'model_file' in proc.stdout
    proc = subprocess.run([rh.node_script(), '--ros-args', '-p', 'use_sim_time:=1'],
                          capture_output=True, text=True, env=rh.subprocess_env(DOMAIN_ID),
                          timeout=TIMEOUT)
    assert proc.returncode == 2, proc.stderr
    assert 'use_sim_time' in proc.stderr and 'Traceback' not in proc.stderr


# ----- installed files ----------------------------------------------------------------------
def test_node_config_file_lists_every_parameter_with_its_default():
    from rrrp_dynamics.node import PARAMETERS
    data = yaml.safe_load(NODE_CONFIG.read_text())
    (key,) = data
    assert key.endswith(NODE_NAME)
    params = data[key]['ros__parameters']
    assert set(params) == set(PARAMETERS)
    for name, value in params.items():
        default = PARAMETERS[name][0]
        assert value == default, (name, value, default)


def test_launch_file_compiles_and_describes_the_node():
    """
    Check that the launch file compiles and, with launch_ros, describes the node.

    Without launch_ros (not a ROS machine) the description is skipped, but in CI's ROS run
    (RRRP_REQUIRE_ROS_TOOLS=1, .ci/ros-test) a missing launch_ros fails the test.
    """
    source = (REPO / 'launch' / 'inverse_dynamics.launch.py').read_text()
    compile(source, 'inverse_dynamics.launch.py', 'exec')
    try:
        import launch_ros  # noqa: F401
    except ImportError:
        if os.environ.get('RRRP_REQUIRE_ROS_TOOLS') == '1':
            pytest.fail('no launch_ros, and RRRP_REQUIRE_ROS_TOOLS=1 (the ROS run needs it)')
        pytest.skip('no launch_ros here (not a ROS machine): the description is not checked')
    import importlib.util
    spec = importlib.util.spec_from_file_location('idn_launch',
                                                  REPO / 'launch' / 'inverse_dynamics.launch.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.generate_launch_description().entities
