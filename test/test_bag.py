"""
Tests of the bag tools (issue 4): make-bag, offline and live replay, compare, plot.

Bags are read back with the rosbags reader and the Jazzy type store, and with rclpy's own
deserialisation (what the standard rosbag2 tools use).  The live tests run the installed
``inverse_dynamics_node`` in a subprocess in this module's own domain (43), with DDS kept on
this machine; waits are wait-for-condition loops with generous timeouts.
"""
from __future__ import annotations

import csv
import os
from pathlib import Path
import signal
import subprocess
import sys

from domains import module_domain
import installed
import numpy as np
import pytest

pytest.importorskip('rosbags', reason=installed.ROSBAGS_MISSING)

from rosbags.rosbag2 import Reader  # noqa: E402
from rosbags.typesys import get_typestore, Stores  # noqa: E402
from rrrp_dynamics import (cli, compare, csv_io, live_replay, plot,  # noqa: E402
                           readiness, replay, rosbag_io, setpoints)
from rrrp_dynamics.dynamics import InverseDynamics, JOINT_NUMBERS  # noqa: E402
from rrrp_dynamics.rotation import matrix_to_quaternion, quaternion_to_matrix  # noqa: E402
from rrrp_dynamics.trajectory import paper_condition, PAPER_TIMES  # noqa: E402
import yaml  # noqa: E402

DOMAIN_ID = module_domain(43)
ROS_ENV = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'ROS_DOMAIN_ID': str(DOMAIN_ID)}
TIMEOUT = 60.0
JAZZY = get_typestore(Stores.ROS2_JAZZY)


def run_cli(*argv) -> int:
    return cli.main([str(a) for a in argv])


def paper_rows(condition, times=PAPER_TIMES):
    """(t, position, quaternion, twist, accel, wrench) of the paper's trajectory."""
    return [(t, s.position, matrix_to_quaternion(s.rotation), s.twist, s.accel, w)
            for t, s, _, w in paper_condition(condition, times)]


def core_forces(condition, times=PAPER_TIMES):
    """Run the core directly (one instance, in order): {t: (forces, joint wrenches)}."""
    dynamics = InverseDynamics()
    out = {}
    for t, state, gravity, wrench in paper_condition(condition, times):
        result = dynamics.solve(state.position, matrix_to_quaternion(state.rotation),
                                state.twist, state.accel, wrench, gravity)
        out[round(t, 9)] = (result.actuator_forces, result.joint_wrenches)
    return out


# ----- the input messages as rosbags builds them (independent of the package's templates) -----
def message(msgtype: str, **fields):
    return JAZZY.types[msgtype](**fields)


def header(stamp: int, frame_id: str):
    return message('std_msgs/msg/Header', frame_id=frame_id, stamp=message(
        'builtin_interfaces/msg/Time', sec=stamp // 10**9, nanosec=stamp % 10**9))


def vector3(values):
    x, y, z = (float(v) for v in values)
    return message('geometry_msgs/msg/Vector3', x=x, y=y, z=z)


def reference_messages(sp: rosbag_io.Setpoint, frame_id='base', form='four'):
    """Return a setpoint's input messages as rosbags messages: [(topic, message)]."""
    head = header(sp.stamp, frame_id)
    x, y, z = (float(v) for v in sp.position)
    qx, qy, qz, qw = (float(v) for v in sp.orientation)
    orientation = message('geometry_msgs/msg/Quaternion', x=qx, y=qy, z=qz, w=qw)
    twist = message('geometry_msgs/msg/Twist', linear=vector3(sp.twist[:3]),
                    angular=vector3(sp.twist[3:]))
    accel = message('geometry_msgs/msg/Twist', linear=vector3(sp.accel[:3]),
                    angular=vector3(sp.accel[3:]))
    wrench = (rosbag_io.WRENCH_TOPIC, message(
        'geometry_msgs/msg/WrenchStamped', header=head, wrench=message(
            'geometry_msgs/msg/Wrench', force=vector3(sp.wrench[:3]),
            torque=vector3(sp.wrench[3:]))))
    if form == 'setpoint':
        point = message('trajectory_msgs/msg/MultiDOFJointTrajectoryPoint',
                        transforms=[message('geometry_msgs/msg/Transform',
                                            translation=vector3(sp.position),
                                            rotation=orientation)],
                        velocities=[twist], accelerations=[accel],
                        time_from_start=message('builtin_interfaces/msg/Duration', sec=0,
                                                nanosec=0))
        return [wrench, (rosbag_io.SETPOINT_TOPIC, message(
            'trajectory_msgs/msg/MultiDOFJointTrajectory', header=head,
            joint_names=['platform'], points=[point]))]
    return [
        (rosbag_io.TWIST_TOPIC, message('geometry_msgs/msg/TwistStamped', header=head,
                                        twist=twist)),
        (rosbag_io.ACCEL_TOPIC, message('geometry_msgs/msg/AccelStamped', header=head,
                                        accel=message('geometry_msgs/msg/Accel',
                                                      linear=accel.linear,
                                                      angular=accel.angular))),
        wrench,
        (rosbag_io.POSE_TOPIC, message('geometry_msgs/msg/PoseStamped', header=head, pose=message(
            'geometry_msgs/msg/Pose', position=message('geometry_msgs/msg/Point', x=x, y=y, z=z),
            orientation=orientation)))]


@pytest.fixture(scope='module')
def condition3_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('bags') / 'condition3'
    assert run_cli('make-bag', '--condition', 3, '--out', path) == 0
    return path


@pytest.fixture(scope='module')
def offline3(condition3_bag):
    path = condition3_bag.parent / 'offline3'
    assert run_cli('replay', condition3_bag, '--out', path, '--offline') == 0
    return path


# ----- make-bag -------------------------------------------------------------------------------
@pytest.mark.parametrize('storage', rosbag_io.STORAGES)
def test_make_bag_reads_back_with_rosbags_and_rclpy(tmp_path, storage):
    import geometry_msgs.msg as geometry
    from rclpy.serialization import deserialize_message

    out = tmp_path / 'in'
    assert run_cli('make-bag', '--condition', 3, '--out', out, '--storage', storage) == 0
    expected = [rosbag_io.Setpoint(rosbag_io.STAMP_EPOCH_NS + round(t * 1e9), *rest)
                for t, *rest in paper_rows(3)]
    with Reader(out) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == rosbag_io.INPUT_TOPICS
        assert all(c.msgcount == 31 for c in reader.connections)
        assert {c.digest for c in reader.connections} == {
            JAZZY.hash_rihs01(t) for t in rosbag_io.INPUT_TOPICS.values()}
        read = [(c.topic, timestamp, bytes(raw)) for c, timestamp, raw in reader.messages()]
    written = {(topic, sp.stamp): msg for sp in expected for topic, msg in reference_messages(sp)}
    assert len(read) == len(written) == 4 * 31
    for topic, timestamp, raw in read:
        msg = JAZZY.deserialize_cdr(raw, rosbag_io.INPUT_TOPICS[topic])
        assert msg == written[topic, timestamp]
        # the package's templates write the bytes rosbags writes for the same message
        assert raw == bytes(JAZZY.serialize_cdr(msg, rosbag_io.INPUT_TOPICS[topic]))
        assert rosbag_io.stamp_of_header(msg.header) == timestamp and msg.header.frame_id == 'base'
    # rclpy's type support (the standard rosbag2 tools) reads the same values
    ros_type = {'/pose_setpoint': geometry.PoseStamped, '/twist_setpoint': geometry.TwistStamped,
                '/accel_setpoint': geometry.AccelStamped,
                '/external_wrench': geometry.WrenchStamped}
    for topic, timestamp, raw in read[:8]:
        ros = deserialize_message(raw, ros_type[topic])
        assert ros.header.stamp.sec * 10**9 + ros.header.stamp.nanosec == timestamp
        if topic == '/pose_setpoint':
            ours = written[topic, timestamp].pose
            assert (ros.pose.position.x, ros.pose.orientation.w) == (ours.position.x,
                                                                     ours.orientation.w)
    info = yaml.safe_load((out / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == rosbag_io.BAG_VERSION == 9
    assert info['storage_identifier'] == storage
    assert info['custom_data'][rosbag_io.CUSTOM_GRAVITY] == '0.0 0.0 -9.8'
    suffix = 'db3' if storage == 'sqlite3' else 'mcap'
    assert {p.name for p in out.iterdir()} == {'metadata.yaml', f'in.{suffix}'}
    assert not list(tmp_path.glob('.in.*')), 'the staging directory was left behind'


def test_make_bag_resamples_with_exact_integer_stamps(tmp_path):
    out = tmp_path / 'rate'
    assert run_cli('make-bag', '--condition', 2, '--rate', 100, '--out', out) == 0
    stamps = [t for topic, t, _ in rosbag_io.read_bag(out, {'/pose_setpoint'})]
    assert stamps == [rosbag_io.STAMP_EPOCH_NS + k * 10_000_000 for k in range(301)]
    wrenches = [rosbag_io.deserialize(raw, 'geometry_msgs/msg/WrenchStamped').wrench.force.x
                for _, _, raw in rosbag_io.read_bag(out, {'/external_wrench'})]
    assert wrenches == [0.0] * 301                  # condition 2: no load


def write_setpoint_csv(path, rows):
    with open(path, 'w', newline='') as stream:
        writer = csv.writer(stream)
        writer.writerow(csv_io.INPUT_COLUMNS)
        for t, position, quaternion, twist, accel, wrench in rows:
            writer.writerow([repr(float(v)) for v in (t, *position, *quaternion, *twist,
                                                      *accel, *wrench)])


def test_make_bag_from_csv_and_its_errors(tmp_path, capsys):
    rows = paper_rows(3)[:5]
    write_setpoint_csv(tmp_path / 'traj.csv', rows)
    out = tmp_path / 'csv_bag'
    assert run_cli('make-bag', '--input', tmp_path / 'traj.csv', '--out', out,
                   '--storage', 'mcap') == 0
    poses = [rosbag_io.deserialize(raw, 'geometry_msgs/msg/PoseStamped')
             for _, _, raw in rosbag_io.read_bag(out, {'/pose_setpoint'})]
    wrenches = [rosbag_io.deserialize(raw, 'geometry_msgs/msg/WrenchStamped')
                for _, _, raw in rosbag_io.read_bag(out, {'/external_wrench'})]
    for (t, position, _, _, _, wrench), pose, load in zip(rows, poses, wrenches, strict=True):
        assert rosbag_io.stamp_of_header(pose.header) == rosbag_io.stamp_of_time(t)
        assert [pose.pose.position.x, pose.pose.position.y, pose.pose.position.z] == list(position)
        assert load.header.frame_id == 'base' and load.wrench.torque.z == wrench[5]
    assert rosbag_io.CUSTOM_GRAVITY not in rosbag_io.bag_custom_data(out)

    write_setpoint_csv(tmp_path / 'back.csv', [rows[1], rows[0]])
    assert run_cli('make-bag', '--input', tmp_path / 'back.csv', '--out', tmp_path / 'x') == 1
    assert 'back.csv:3: t = 0 does not increase (previous 0.1)' in capsys.readouterr().err
    assert not (tmp_path / 'x').exists()
    assert run_cli('make-bag', '--condition', 3, '--out', out) == 1      # exists already
    assert 'exists already' in capsys.readouterr().err


# ----- offline replay -------------------------------------------------------------------------
def test_offline_replay_equals_the_core(offline3):
    core = core_forces(3)
    forces = rosbag_io.read_forces(offline3)
    assert sorted(forces) == [rosbag_io.stamp_of_time(t) for t in PAPER_TIMES]
    outputs = compare.read_outputs(offline3)
    assert len(outputs.joint_wrenches) == 30
    for stamp, values in forces.items():
        expected, wrenches = core[round(rosbag_io.time_of_stamp(stamp), 9)]
        np.testing.assert_allclose(values, expected, rtol=0, atol=1e-9)
        for j in range(6):
            for k, i in enumerate(JOINT_NUMBERS):
                np.testing.assert_allclose(
                    outputs.joint_wrenches[rosbag_io.joint_wrench_topic(j + 1, i)][stamp],
                    wrenches[j, k], rtol=0, atol=1e-9)
    efforts = [rosbag_io.deserialize(raw, 'sensor_msgs/msg/JointState')
               for _, _, raw in rosbag_io.read_bag(offline3, {'/actuator_efforts'})]
    assert efforts[0].name == [f'leg{j}_actuator' for j in range(1, 7)]
    assert [list(m.effort) for m in efforts] == [list(forces[s]) for s in sorted(forces)]


def test_offline_replay_takes_the_bag_gravity_and_gravity_option(tmp_path):
    assert run_cli('make-bag', '--condition', 1, '--out', tmp_path / 'c1') == 0
    assert rosbag_io.bag_custom_data(tmp_path / 'c1')[rosbag_io.CUSTOM_GRAVITY] == '0.0 0.0 0.0'
    assert run_cli('replay', tmp_path / 'c1', '--out', tmp_path / 'r1') == 0
    core1 = core_forces(1)
    for stamp, values in rosbag_io.read_forces(tmp_path / 'r1').items():
        np.testing.assert_allclose(values, core1[round(rosbag_io.time_of_stamp(stamp), 9)][0],
                                   atol=1e-9)
    assert run_cli('replay', tmp_path / 'c1', '--out', tmp_path / 'r2',
                   '--gravity', 0, 0, -9.8) == 0
    core2 = core_forces(2)                          # condition 1 + gravity = condition 2
    for stamp, values in rosbag_io.read_forces(tmp_path / 'r2').items():
        np.testing.assert_allclose(values, core2[round(rosbag_io.time_of_stamp(stamp), 9)][0],
                                   atol=1e-9)


def test_offline_replay_follows_the_node_rules():
    """
    Sync policies, input_timeout, frames and stamp order, as inverse_dynamics_node.

    The offline replay and the node share the decoders (cdr.decode) and
    rrrp_dynamics.setpoints.SetpointStream.
    """
    (t0, p, q, v, a, w), (t1, *second) = paper_rows(3)[:2]
    first = rosbag_io.Setpoint(rosbag_io.stamp_of_time(t0), p, q, v, a, w)
    later = rosbag_io.Setpoint(rosbag_io.stamp_of_time(t1), *second)
    messages = dict(reference_messages(first))

    def computed(outcomes):
        return [o for o in outcomes if isinstance(o, setpoints.Computed)]

    def feed(stream, topic, msg):                   # a bag holds the serialised message
        return replay.feed(stream, topic, rosbag_io.serialize(msg))

    latest = setpoints.SetpointStream(InverseDynamics())
    assert computed(feed(latest, '/pose_setpoint', messages['/pose_setpoint'])) == []
    assert latest.counters.rejected == {'missing_motion': 1}
    for topic in ('/twist_setpoint', '/accel_setpoint'):
        assert feed(latest, topic, messages[topic]) == []
    # no wrench yet: computed without load; the same stamp again is fine under latest
    unloaded, = computed(feed(latest, '/pose_setpoint', messages['/pose_setpoint']))
    platform_wrench = message('geometry_msgs/msg/WrenchStamped', header=header(
        first.stamp, 'platform'), wrench=messages['/external_wrench'].wrench)
    feed(latest, '/external_wrench', platform_wrench)
    loaded, = computed(feed(latest, '/pose_setpoint', messages['/pose_setpoint']))
    direct = InverseDynamics().solve(p, q, v, a, (quaternion_to_matrix(q) @ np.reshape(
        w, (2, 3)).T).T.ravel())
    np.testing.assert_allclose(loaded.result.actuator_forces, direct.actuator_forces,
                               atol=1e-9)
    assert not np.allclose(loaded.result.actuator_forces, unloaded.result.actuator_forces)
    # a pose 0.2 s after the newest twist/accel (input_timeout 0.1 s) is stale
    late = dict(reference_messages(rosbag_io.Setpoint(first.stamp + 200_000_000, p, q, v, a, w)))
    rejected, = feed(latest, '/pose_setpoint', late['/pose_setpoint'])
    assert rejected.reason == 'stale_motion' and latest.counters.rejected['stale_motion'] == 1

    exact = setpoints.SetpointStream(InverseDynamics(), 'exact')
    second_messages = dict(reference_messages(later))
    assert feed(exact, '/pose_setpoint', second_messages['/pose_setpoint']) == []
    assert feed(exact, '/twist_setpoint', messages['/twist_setpoint']) == []  # other stamp
    assert feed(exact, '/twist_setpoint', second_messages['/twist_setpoint']) == []
    done, = feed(exact, '/accel_setpoint', second_messages['/accel_setpoint'])
    assert isinstance(done, setpoints.Computed) and done.stamp == later.stamp
    rejected, = feed(exact, '/pose_setpoint', messages['/pose_setpoint'])
    assert exact.counters.rejected == {'stamp_regression': 1}


# ----- compare and plot -----------------------------------------------------------------------
def copy_with_change(source: Path, target: Path, topic: str, stamp: int, delta: float):
    """Copy an output bag, with ``delta`` added to the first number of one message."""
    with rosbag_io.BagWriter(target, rosbag_io.OUTPUT_TOPICS) as writer:
        for name, timestamp, raw in rosbag_io.read_bag(source):
            if name == topic and timestamp == stamp:
                msg = rosbag_io.deserialize(raw, rosbag_io.OUTPUT_TOPICS[name])
                if name == rosbag_io.FORCES_TOPIC:
                    msg.data = msg.data + np.eye(6)[0] * delta
                else:
                    msg.wrench.force.x += delta
                raw = rosbag_io.serialize(msg)
            writer.write(name, timestamp, raw)


def test_compare_passes_identical_and_finds_planted_differences(offline3, tmp_path, capsys):
    assert run_cli('compare', offline3, offline3, '--tol', 0) == 0
    assert 'SAME' in capsys.readouterr().out
    stamp = rosbag_io.stamp_of_time(1.2)
    copy_with_change(offline3, tmp_path / 'forces', rosbag_io.FORCES_TOPIC, stamp, 1e-6)
    assert run_cli('compare', offline3, tmp_path / 'forces', '--tol', 1e-7) == 1
    out = capsys.readouterr().out
    assert 'actuator forces: 31 messages, largest |A − B| = 1e-06 N (leg 1, t = 1.2 s)' in out
    assert 'DIFFERENT' in out
    assert run_cli('compare', offline3, tmp_path / 'forces', '--tol', 1e-5) == 0
    capsys.readouterr()

    topic = rosbag_io.joint_wrench_topic(4, 5)
    copy_with_change(offline3, tmp_path / 'wrench', topic, stamp, 1e-3)
    assert run_cli('compare', offline3, tmp_path / 'wrench') == 1
    assert 'joint forces: 930 messages, largest |A − B| = 0.001 N (leg4 joint5 x, t = 1.2 s)' \
        in capsys.readouterr().out

    # a missing stamp
    with rosbag_io.BagWriter(tmp_path / 'short', rosbag_io.OUTPUT_TOPICS) as writer:
        for name, timestamp, raw in rosbag_io.read_bag(offline3):
            if timestamp != stamp:
                writer.write(name, timestamp, raw)
    assert run_cli('compare', offline3, tmp_path / 'short') == 1
    assert '/actuator_forces: 1 stamps only in A, 0 only in B' in capsys.readouterr().out
    assert run_cli('compare', offline3, tmp_path / 'nothing') == 2
    assert 'no such bag' in capsys.readouterr().err


def test_plot_of_bag_csv_and_comparison(offline3, tmp_path, monkeypatch, capsys):
    png = b'\x89PNG\r\n\x1a\n'
    assert run_cli('plot', offline3, '--out', tmp_path / 'bag.png') == 0
    assert (tmp_path / 'bag.png').read_bytes().startswith(png)
    rows = [(rosbag_io.time_of_stamp(s), *f)
            for s, f in sorted(rosbag_io.read_forces(offline3).items())]
    csv_io.write_forces_csv(tmp_path / 'forces.csv', rows)
    assert run_cli('plot', tmp_path / 'forces.csv', '--out', tmp_path / 'csv.png',
                   '--compare', offline3) == 0
    assert (tmp_path / 'csv.png').read_bytes().startswith(png)
    monkeypatch.setitem(sys.modules, 'matplotlib.figure', None)      # matplotlib missing
    capsys.readouterr()
    assert run_cli('plot', offline3, '--out', tmp_path / 'none.png') == 1
    assert plot.MATPLOTLIB_MISSING in capsys.readouterr().err
    assert not (tmp_path / 'none.png').exists()


# ----- live replay ----------------------------------------------------------------------------
@pytest.fixture(scope='module')
def ros_environment():
    """Set this module's domain, DDS on localhost, for the duration (then restored)."""
    saved = {key: os.environ.get(key) for key in ROS_ENV}
    os.environ.update(ROS_ENV)
    yield
    for key, value in saved.items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value


@pytest.fixture
def live_node(ros_environment, tmp_path_factory):
    """
    Start a fresh inverse_dynamics_node (sync_policy exact) in a subprocess.

    A node refuses stamps older than the last it computed; stopped with SIGINT.
    """
    script = installed.script('inverse_dynamics_node')
    log = tmp_path_factory.mktemp('node') / 'node.log'
    with open(log, 'wb') as stream:
        process = subprocess.Popen([str(script), '--ros-args', '-p', 'sync_policy:=exact'],
                                   stdout=stream, stderr=subprocess.STDOUT,
                                   env={**os.environ, **ROS_ENV})
    try:                        # its own readiness first (a first start compiles), then DDS
        readiness.wait_for_ready_line(log, process, readiness.READY_TIMEOUT)
    except BaseException:
        process.kill()
        process.wait()
        raise
    yield process
    process.send_signal(signal.SIGINT)
    try:
        assert process.wait(timeout=TIMEOUT) == 0, log.read_text()
    finally:
        if process.poll() is None:
            process.kill()


def test_live_replay_without_a_node_fails_clearly(ros_environment, tmp_path, condition3_bag):
    with pytest.raises(rosbag_io.BagError, match='no inverse-dynamics node found within 1 s'):
        live_replay.replay_live(condition3_bag, tmp_path / 'out', namespace='/nobody_here',
                                discovery_timeout=1.0)
    assert not (tmp_path / 'out').exists()


def test_live_replay_equals_offline(live_node, condition3_bag, offline3, tmp_path, capsys):
    out = tmp_path / 'live'
    assert run_cli('replay', condition3_bag, '--out', out, '--live') == 0
    printed = capsys.readouterr().out
    assert 'replay (live): 31 inputs, 31 outputs, 0 rejects; latency p50' in printed
    assert live_node.poll() is None
    # one output per input on every output topic, at the input stamps
    with Reader(out) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts == dict.fromkeys(set(rosbag_io.OUTPUT_TOPICS) - set(rosbag_io.MOTOR_TOPICS), 31)
    assert run_cli('compare', offline3, out, '--tol', 1e-9) == 0, capsys.readouterr().out
    # replay = node, byte for byte: the offline replay writes what the node publishes
    live_bytes = {(topic, stamp): raw for topic, stamp, raw in rosbag_io.read_bag(out)}
    offline_bytes = {(topic, stamp): raw for topic, stamp, raw in rosbag_io.read_bag(offline3)}
    assert len(live_bytes) == 31 * 33
    assert live_bytes == offline_bytes
    live, offline = compare.read_outputs(out), compare.read_outputs(offline3)
    assert live.forces.keys() == offline.forces.keys()
    for stamp in offline.forces:
        np.testing.assert_allclose(live.forces[stamp], offline.forces[stamp], rtol=0,
                                   atol=1e-9)
    # the other messages as the node publishes them: names, frames, joint values
    for topic in ('/actuator_efforts', '/joint_states', rosbag_io.joint_wrench_topic(6, 6)):
        pairs = zip(rosbag_io.read_bag(offline3, {topic}), rosbag_io.read_bag(out, {topic}),
                    strict=True)
        for (_, t_a, raw_a), (_, t_b, raw_b) in pairs:
            a, b = (rosbag_io.deserialize(raw, rosbag_io.OUTPUT_TOPICS[topic])
                    for raw in (raw_a, raw_b))
            assert t_a == t_b and a.header == b.header
            if topic.startswith('/joint_wrenches'):
                assert a.wrench.force.x == pytest.approx(b.wrench.force.x, abs=1e-9)
            else:
                assert a.name == b.name
                np.testing.assert_allclose(a.position, b.position, atol=1e-12)
                np.testing.assert_allclose(a.velocity, b.velocity, atol=1e-12)
                assert len(a.effort) == len(b.effort)


def test_live_replay_following_the_recorded_timing(live_node, tmp_path, capsys):
    """
    --rate-scale: the bag's timing, here twice as fast.

    Condition 1: no load, so the order of the wrench and the pose does not matter; the
    node's gravity is not the condition's, which the replay points out.
    """
    assert run_cli('make-bag', '--condition', 1, '--out', tmp_path / 'c1') == 0
    assert run_cli('replay', tmp_path / 'c1', '--out', tmp_path / 'live', '--live',
                   '--gravity', 0, 0, 0) == 1
    assert '--gravity: --offline only' in capsys.readouterr().err
    summary = live_replay.replay_live(tmp_path / 'c1', tmp_path / 'live', rate_scale=2.0,
                                      storage='mcap', timeout=TIMEOUT)
    assert 'the bag was made for gravity [0.0, 0.0, 0.0], the node uses [0.0, 0.0, -9.8]' \
        in capsys.readouterr().err
    assert (summary.inputs, summary.outputs, summary.rejects) == (31, 31, 0)
    assert len(summary.latencies) == 31 and min(summary.latencies) > 0
    assert run_cli('replay', tmp_path / 'c1', '--out', tmp_path / 'off',
                   '--gravity', 0, 0, -9.8) == 0
    assert run_cli('compare', tmp_path / 'off', tmp_path / 'live', '--tol', 1e-9) == 0
