"""
The node's CDR decoders and pre-serialised outputs against rclpy's own serialisation.

Decoding: ≥ 10,000 messages serialised by rclpy (random values with NaN payloads, ±Inf,
huge and subnormal numbers, −0.0; frame ids and joint names of odd lengths, UTF-8 and not;
trajectories of 0–6 points with 0–2 transforms, velocities and accelerations each) decode to
exactly what ``rclpy.serialization.deserialize_message`` gives (bit for bit); truncated and
corrupted buffers are refused with CdrError or, when still well-formed, decode to rclpy's
reading too — never another exception.  Encoding: the node's output bytes deserialise to the
intended message and equal the bytes rclpy sends for it except the alignment padding (zero
here, whatever was in rclpy's buffer there) — of the message rclpy publishes, taken off the
wire by a raw subscription (``serialize_message`` is 4 bytes longer for an empty float64[]
at the end).  The fallback: big-endian CDR of every input type gives the node the outputs
of little endian, with one warning; malformed bytes of another encapsulation are still
refused.
"""
from __future__ import annotations

import math
import os
import struct

from geometry_msgs.msg import (AccelStamped, PoseStamped, Transform, Twist, TwistStamped,
                               WrenchStamped)
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
import ros_helpers as rh
from rrrp_dynamics import cdr, cdr_fallback, contract
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import (JointTrajectory, MultiDOFJointTrajectory,
                                 MultiDOFJointTrajectoryPoint)

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
rclpy = pytest.importorskip('rclpy')

SEC = 1_000_000_000
#: Special doubles: NaNs with payloads and signs, infinities, extremes, subnormals, −0.
SPECIAL = [struct.unpack('<d', struct.pack('<Q', bits))[0] for bits in (
    0x7FF8000000000000, 0xFFF8000000000001, 0x7FF0000000000001, 0x7FF4DEADBEEF0000,
    0x7FF0000000000000, 0xFFF0000000000000, 0x7FEFFFFFFFFFFFFF, 0x0000000000000001,
    0x8000000000000000, 0x000FFFFFFFFFFFFF)]
TEXTS = ['', 'b', 'ba', 'bas', 'base', 'base_', 'platform', 'bäse', '基座', 'x' * 31, 'y' * 300,
         'tab\tand space', 'emoji 🤖']


def _number(rng):
    pick = rng.integers(4)
    if pick == 0:
        return SPECIAL[rng.integers(len(SPECIAL))]
    if pick == 1:
        return float(rng.normal() * 10.0 ** rng.integers(-300, 300))
    return float(rng.normal())


def _text(rng):
    return TEXTS[rng.integers(len(TEXTS))] if rng.random() < 0.7 else ''.join(
        chr(c) for c in rng.integers(32, 0x2FF, rng.integers(0, 40)))


def _stamp(msg, rng):
    msg.header.stamp.sec = int(rng.integers(-2**31, 2**31))
    msg.header.stamp.nanosec = int(rng.integers(0, 2**32))
    msg.header.frame_id = _text(rng)


def _vector(vec, rng, names='xyz'):
    for name in names:
        setattr(vec, name, _number(rng))


def random_stamped(kind, rng):
    msg = kind()
    _stamp(msg, rng)
    if kind is PoseStamped:
        _vector(msg.pose.position, rng)
        _vector(msg.pose.orientation, rng, 'xyzw')
    else:
        body = {TwistStamped: 'twist', AccelStamped: 'accel', WrenchStamped: 'wrench'}[kind]
        first, second = ('force', 'torque') if kind is WrenchStamped else ('linear', 'angular')
        _vector(getattr(getattr(msg, body), first), rng)
        _vector(getattr(getattr(msg, body), second), rng)
    return msg


def random_twist(rng):
    twist = Twist()
    _vector(twist.linear, rng)
    _vector(twist.angular, rng)
    return twist


def random_trajectory(rng):
    msg = MultiDOFJointTrajectory()
    _stamp(msg, rng)
    msg.joint_names = [_text(rng) for _ in range(rng.integers(0, 3))]
    regular = rng.random() < 0.4               # every point 1/1/1: the array fast path
    for _ in range(rng.integers(0, 7)):
        point = MultiDOFJointTrajectoryPoint()
        counts = (1, 1, 1) if regular else rng.integers(0, 3, 3)
        transforms = []
        for _ in range(counts[0]):
            transform = Transform()
            _vector(transform.translation, rng)
            _vector(transform.rotation, rng, 'xyzw')
            transforms.append(transform)
        point.transforms = transforms
        point.velocities = [random_twist(rng) for _ in range(counts[1])]
        point.accelerations = [random_twist(rng) for _ in range(counts[2])]
        point.time_from_start.sec = int(rng.integers(-2**31, 2**31))
        point.time_from_start.nanosec = int(rng.integers(0, 2**32))
        msg.points.append(point)
    return msg


DECODERS = {PoseStamped: (cdr.pose_stamped, cdr_fallback.pose_input),
            TwistStamped: (cdr.twist_stamped, cdr_fallback.twist_input),
            AccelStamped: (cdr.accel_stamped, cdr_fallback.accel_input),
            WrenchStamped: (cdr.wrench_stamped, cdr_fallback.wrench_input),
            MultiDOFJointTrajectory: (cdr.multi_dof_joint_trajectory,
                                      cdr_fallback.multi_dof_input)}


def _bits(values):
    return np.asarray(values, float).view(np.uint64)


def assert_same(decoded, expected):
    """Two Inputs / MultiDOFInputs are equal, floats bit for bit (NaN payloads too)."""
    assert type(decoded) is type(expected)
    assert decoded.stamp == expected.stamp
    assert decoded.frame_id == expected.frame_id
    if isinstance(expected, cdr.Input):
        np.testing.assert_array_equal(_bits(decoded.values), _bits(expected.values))
        return
    assert decoded.joint_names == expected.joint_names
    for name in ('counts', 'times'):
        np.testing.assert_array_equal(getattr(decoded, name), getattr(expected, name))
    for name in ('transforms', 'velocities', 'accelerations'):
        got, want = getattr(decoded, name), getattr(expected, name)
        assert got.shape == want.shape, name
        np.testing.assert_array_equal(_bits(got), _bits(want), err_msg=name)


def _check_buffer(data, kind):
    """Decode data (maybe damaged): CdrError, or rclpy's reading of it."""
    decode, convert = DECODERS[kind]
    try:
        decoded = decode(data)
    except cdr.CdrError:
        return False
    assert_same(decoded, convert(deserialize_message(data, kind)))
    return True


@pytest.mark.parametrize('kind', list(DECODERS))
def test_decoding_equals_rclpy_on_fuzzed_messages(kind):
    rng = np.random.default_rng(hash(kind.__name__) % 2**32)
    decode, convert = DECODERS[kind]
    count = 4000 if kind is MultiDOFJointTrajectory else 1600     # 10,400 in all
    for _ in range(count):
        msg = random_trajectory(rng) if kind is MultiDOFJointTrajectory \
            else random_stamped(kind, rng)
        data = serialize_message(msg)
        decoded = decode(data)
        assert_same(decoded, convert(deserialize_message(data, kind)))
        assert_same(decoded, convert(msg))   # rclpy's message as sent, read the same way


@pytest.mark.parametrize('kind', list(DECODERS))
def test_truncated_and_corrupted_buffers_are_refused_or_read_as_rclpy_does(kind):
    rng = np.random.default_rng(7)
    accepted = refused = 0
    for _ in range(60):
        msg = random_trajectory(rng) if kind is MultiDOFJointTrajectory \
            else random_stamped(kind, rng)
        data = serialize_message(msg)
        for cut in sorted(set(rng.integers(0, len(data), 12).tolist()) | {0, 3, 4, 15}):
            assert not _check_buffer(data[:cut], kind), cut     # every prefix lacks a field
            refused += 1
        for _ in range(12):
            damaged = bytearray(data)
            for at in rng.integers(0, len(data), rng.integers(1, 4)):
                damaged[at] = int(rng.integers(256))
            if _check_buffer(bytes(damaged), kind):
                accepted += 1
            else:
                refused += 1
    assert refused and accepted                 # both branches exercised


def test_odd_strings_read_as_rclpy_does():
    """A frame_id without its NUL, with one inside, or of invalid UTF-8."""
    good = serialize_message(PoseStamped())
    for raw in (b'base', b'ba\0se\0', b'\xff\xfebase\0', b'\0', b'base\0\0\0'):
        body = struct.pack('<I', len(raw)) + raw
        head = good[:12] + body
        data = head + bytes((-(len(head) - 4)) % 8) + bytes(56)
        assert _check_buffer(data, PoseStamped), raw


def test_a_huge_count_is_refused_without_allocating():
    msg = MultiDOFJointTrajectory()
    msg.joint_names = ['platform']
    data = bytearray(serialize_message(msg))
    data[-4:] = struct.pack('<I', 2**32 - 1)          # points: 4 billion in a few bytes
    with pytest.raises(cdr.CdrError, match='cannot fit'):
        cdr.multi_dof_joint_trajectory(bytes(data))


def test_a_long_regular_trajectory_decodes_through_the_array_path():
    rng = np.random.default_rng(1)
    msg = MultiDOFJointTrajectory()
    msg.header.frame_id = 'base'
    msg.joint_names = ['platform']
    for k in range(2000):
        point = MultiDOFJointTrajectoryPoint()
        transform = Transform()
        _vector(transform.translation, rng)
        _vector(transform.rotation, rng, 'xyzw')
        point.transforms = [transform]
        point.velocities, point.accelerations = [random_twist(rng)], [random_twist(rng)]
        point.time_from_start.nanosec = k
        msg.points.append(point)
    msg.points[1500].accelerations = []               # one irregular point in the middle
    data = serialize_message(msg)
    assert_same(cdr.multi_dof_joint_trajectory(data), cdr_fallback.multi_dof_input(msg))


# ----- encoding ------------------------------------------------------------------------------
DOMAIN_ID = rh.module_domain(49)


@pytest.fixture(scope='module')
def wire():
    """
    Take the bytes rclpy sends for a message off the wire.

    Publish a message through rclpy and take its bytes off the wire (a raw subscription
    in the same process): what rclpy sends.
    """
    from rclpy.executors import SingleThreadedExecutor
    with rh.ros_context(DOMAIN_ID) as ctx:
        node = rclpy.create_node('cdr_wire', namespace='/cdr_wire', context=ctx)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        links = {}

        def sent(msg) -> bytes:
            kind = type(msg)
            if kind not in links:
                got = []
                topic = f'wire_{kind.__name__}'
                sub = node.create_subscription(kind, topic, got.append, 10, raw=True)
                pub = node.create_publisher(kind, topic, 10)
                rh.wait_until(lambda: (executor.spin_once(timeout_sec=0.01)
                                       or pub.get_subscription_count() > 0), 'the wire link')
                links[kind] = pub, got, sub
            pub, got, _ = links[kind]
            pub.publish(msg)
            rh.wait_until(lambda: executor.spin_once(timeout_sec=0.01) or got, 'the message')
            return got.pop()
        yield sent
        executor.shutdown()
        node.destroy_node()


def assert_rclpy_bytes(data: bytes, msg, wire):
    """Check data is msg as rclpy sends it: the same bytes, padding aside."""
    expected = wire(msg)
    assert len(data) == len(expected)
    differ = [k for k in range(len(data)) if data[k] != expected[k]]
    assert all(data[k] == 0 for k in differ), differ      # only rclpy's unset padding


def test_joint_state_and_float64_multi_array_are_rclpy_messages(wire):
    rng = np.random.default_rng(2)
    names = contract.JOINT_STATE_NAMES
    states = cdr.joint_state(names, effort=False)
    efforts = cdr.joint_state(contract.ACTUATOR_NAMES)
    forces = cdr.float64_multi_array('leg', 6)
    for stamp in (0, 1_797_202_155_220_568_695, 2**31 * SEC - 1):
        values = [_number(rng) for _ in range(6 * 36 + 18)]
        states.arrays['position'][:] = values[:36]
        states.arrays['velocity'][:] = values[36:72]
        data = states.serialized(stamp)
        msg = JointState(name=list(names), position=values[:36], velocity=values[36:72])
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, SEC)
        assert_rclpy_bytes(data, msg, wire)
        back = deserialize_message(data, JointState)
        np.testing.assert_array_equal(_bits(back.velocity), _bits(values[36:72]))
        for name, chunk in zip(('position', 'velocity', 'effort'), (0, 1, 2)):
            efforts.arrays[name][:] = values[72 + 6 * chunk:78 + 6 * chunk]
        msg = JointState(name=list(contract.ACTUATOR_NAMES), position=values[72:78],
                         velocity=values[78:84], effort=values[84:90])
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, SEC)
        assert_rclpy_bytes(efforts.serialized(stamp), msg, wire)
        forces.arrays['data'][:] = values[90:96]
        data = forces.serialized()
        back = deserialize_message(data, Float64MultiArray)
        assert [(d.label, d.size, d.stride) for d in back.layout.dim] == [('leg', 6, 6)]
        assert back.layout.data_offset == 0
        np.testing.assert_array_equal(_bits(back.data), _bits(values[90:96]))
        assert_rclpy_bytes(data, back, wire)


@pytest.mark.parametrize('points', [0, 1, 2, 1000])
def test_feedforward_trajectory_is_an_rclpy_message(points, wire):
    rng = np.random.default_rng(points)
    message = cdr.JointTrajectoryMessage(contract.ACTUATOR_NAMES)
    arrays = [rng.normal(size=(points, 6)) for _ in range(4)]
    arrays[3][:min(points, 1)] = SPECIAL[:6][:1] * 6 if points else arrays[3][:0]
    times = np.stack([rng.integers(-5, 5, points), rng.integers(0, SEC, points)], axis=1)
    data = message.serialized(1_700_000_000_123_456_789, *arrays, times)
    back = deserialize_message(data, JointTrajectory)
    assert list(back.joint_names) == list(contract.ACTUATOR_NAMES)
    assert (back.header.stamp.sec, back.header.stamp.nanosec) == (1_700_000_000, 123_456_789)
    assert back.header.frame_id == ''
    assert len(back.points) == points
    for k, point in enumerate(back.points):
        for name, values in zip(('positions', 'velocities', 'accelerations', 'effort'), arrays):
            np.testing.assert_array_equal(_bits(getattr(point, name)), _bits(values[k]))
        assert (point.time_from_start.sec, point.time_from_start.nanosec) == tuple(times[k])
    assert_rclpy_bytes(data, back, wire)


def test_one_trajectory_template_serves_trajectories_of_any_length_in_turn(wire):
    # its buffer is kept between calls: a shorter message after a longer one, and a longer
    # one after that (the buffer grows), each the bytes rclpy makes of the same message
    message = cdr.JointTrajectoryMessage(contract.ACTUATOR_NAMES)
    rng = np.random.default_rng(19)
    for points in (300, 2, 0, 70, 1000):
        arrays = [rng.normal(size=(points, 6)) for _ in range(4)]
        times = np.stack([rng.integers(0, 9, points), rng.integers(0, SEC, points)], axis=1)
        data = message.serialized(points * SEC + 1, *arrays, times)
        back = deserialize_message(data, JointTrajectory)
        assert len(back.points) == points
        assert (back.header.stamp.sec, back.header.stamp.nanosec) == (points, 1)
        for k, point in enumerate(back.points):
            np.testing.assert_array_equal(point.effort, arrays[3][k])
            assert (point.time_from_start.sec, point.time_from_start.nanosec) == tuple(times[k])
        assert_rclpy_bytes(data, back, wire)


def test_wrench_stamped_messages_are_rclpy_messages(wire):
    frames = [f'leg{j}_joint{i}' for j in range(1, 7) for i in (1, 2, 4, 5, 6)]
    messages = cdr.WrenchStampedMessages(frames)
    wrenches = np.random.default_rng(4).normal(size=(30, 6))
    wrenches[0] = [math.nan, -0.0, math.inf, 5e-324, 1e308, -1e-308]
    for data, frame, row in zip(messages.serialized(12 * SEC + 34, wrenches), frames, wrenches):
        back = deserialize_message(data, WrenchStamped)
        assert back.header.frame_id == frame
        assert (back.header.stamp.sec, back.header.stamp.nanosec) == (12, 34)
        got = [back.wrench.force.x, back.wrench.force.y, back.wrench.force.z,
               back.wrench.torque.x, back.wrench.torque.y, back.wrench.torque.z]
        np.testing.assert_array_equal(_bits(got), _bits(row))
        assert_rclpy_bytes(data, back, wire)


# ----- the fallback: CDR the fast decoders do not take -------------------------------------
def big_endian(msg) -> bytes:
    """Return the big-endian CDR of an rclpy message (rclpy writes little endian only)."""
    from rrrp_dynamics import rosbag_io
    typename = f'{type(msg).__module__.split(".")[0]}/msg/{type(msg).__name__}'
    store = rosbag_io.typestore()
    data = store.serialize_cdr(store.deserialize_cdr(serialize_message(msg), typename),
                               typename, little_endian=False)
    assert bytes(data[:2]) == b'\0\0'
    return bytes(data)


def test_the_node_reads_big_endian_cdr_as_little_endian(monkeypatch):
    """Every input type, big endian: the node's outputs equal those of little endian."""
    from node_rig import HOME, IDENTITY, NodeRig
    from rrrp_dynamics import node as node_module
    warnings = []
    monkeypatch.setattr(node_module.CDR_FALLBACK, 'warn', warnings.append)
    monkeypatch.setattr(node_module.CDR_FALLBACK, 'used', 0)
    twist, accel = (0.01, -0.02, 0.005, 0.1, 0.05, -0.2), (0.3, 0.1, -0.2, 1.0, -0.5, 0.25)
    wrench = (1.0, -2.0, 3.0, 0.1, 0.2, -0.3)
    with rh.ros_context(DOMAIN_ID) as ctx:
        rig = NodeRig(ctx)
        try:
            setpoint_pub = rig.probe.node.create_publisher(
                MultiDOFJointTrajectory, f'{rig.namespace}/setpoint', 10)
            rh.wait_until(lambda: setpoint_pub.get_subscription_count() > 0, 'setpoint link')
            counters = rig.node.counters
            outputs = {}
            for endian in ('little', 'big'):
                for form in ('four', 'setpoint'):
                    rig.stamp += rh.SEC
                    stamp = rig.stamp
                    if form == 'four':
                        sends = [('twist', rh.twist_msg(stamp, 'base', twist)),
                                 ('accel', rh.accel_msg(stamp, 'base', accel)),
                                 ('wrench', rh.wrench_msg(stamp, 'base', wrench)),
                                 ('pose', rh.pose_msg(stamp, 'base', HOME, IDENTITY))]
                    else:
                        sends = [('wrench', rh.wrench_msg(stamp, 'base', wrench)),
                                 ('setpoint', rh.setpoint_msg(
                                     stamp, 'base', [(HOME, IDENTITY, twist, accel, 0)]))]
                    for key, msg in sends:
                        data = msg if endian == 'little' else big_endian(msg)
                        before = counters()[f'received.{key}']
                        (setpoint_pub if key == 'setpoint' else rig.probe.pubs[key]).publish(data)
                        rh.wait_until(lambda k=key, n=before: counters()[f'received.{k}'] > n,
                                      f'the node to receive the {endian}-endian {key}')
                    msg = rig.probe.wait(lambda s=stamp: next(
                        (m for m in rig.probe.efforts if rh.stamp_ns(m.header.stamp) == s),
                        None), f'the efforts of the {endian}-endian {form} setpoint')
                    outputs[endian, form] = _bits([*msg.position, *msg.velocity, *msg.effort])
            assert counters()['computed'] == 4 and counters()['rejected'] == 0
            assert not any(n for key, n in counters().items() if key.startswith('malformed.'))
        finally:
            rig.close()
    first = outputs['little', 'four']
    assert np.abs(first.view(float)[12:]).max() > 1.0            # real forces, not zeros
    for key, values in outputs.items():
        np.testing.assert_array_equal(values, first, err_msg=str(key))
    assert node_module.CDR_FALLBACK.used == 6                    # 4 + 2 big-endian messages
    assert len(warnings) == 1 and 'CDR_BE' in warnings[0], warnings


def test_the_nodes_decoder_still_refuses_malformed_cdr_of_other_encapsulations():
    """A truncated big-endian pose and buffers of no CDR encapsulation: CdrError."""
    from rrrp_dynamics import node as node_module
    _, decode, _ = node_module.INPUTS['pose']
    data = big_endian(rh.pose_msg(5 * SEC, 'base', (0.0, 0.0, 0.3), (0.0, 0.0, 0.0, 1.0)))
    assert decode(data).values == (0.0, 0.0, 0.3, 0.0, 0.0, 0.0, 1.0)
    for bad in (data[:40], b'\x00\x05' + data[2:], b'\x01\x00' + data[2:]):
        with pytest.raises(cdr.CdrError):
            decode(bad)
