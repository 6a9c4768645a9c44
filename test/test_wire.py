"""
One contract, one wire path: the node's names and reasons, and replay = node by bytes.

- Every reject reason the package's code can emit (the literals, found in its source) is in
  the contract's lists, and every listed one is emitted somewhere.
- The offline replay decodes a bag's raw messages with the node's own decoders (the
  functions ``node.INPUTS`` subscribes with give the same items), and writes the bytes that
  an independent serialiser (rosbags) writes for the same messages.
- CDR that the fast decoders do not take (big endian) gives the same outcome through the
  fallback, offline, with one warning; malformed bytes are still rejected and counted.
  (The node's fallback is tested in test_cdr.py, the live node's bytes in test_bag.py.)
"""
from __future__ import annotations

import ast
from pathlib import Path
import re

import installed
import numpy as np
import pytest

pytest.importorskip('rosbags', reason=installed.ROSBAGS_MISSING)

from rrrp_dynamics import cdr, cdr_fallback, cli, contract, replay, rosbag_io  # noqa: E402
from rrrp_dynamics.dynamics import InverseDynamics, JOINT_NUMBERS  # noqa: E402

PACKAGE = Path(__file__).resolve().parent.parent / 'rrrp_dynamics'
#: Error classes whose ``reason`` is not a setpoint's (start-up, the base class, measured
#: leg positions without a pose: forward_kinematics, which the node never runs).
NOT_SETPOINT_ERRORS = {'RrrpError', 'ModelError', 'ForwardKinematicsError'}
#: Calls whose first string argument (after a stamp) is a reason: the stream's and the
#: node's, and the counters' (counters.StreamCounters).
REJECT_CALLS = {'_reject', '_reject_trajectory', '_note_rejected', 'reject',
                'reject_trajectory'}


def _literal(node):
    """Return a reason-like string literal (snake_case, no spaces), else None."""
    text = node.value if isinstance(node, ast.Constant) else None
    if isinstance(node, ast.Name) and node.id.isupper():     # a reason named in the contract
        text = getattr(contract, node.id, None)
    return text if isinstance(text, str) and re.fullmatch(r'[a-z]+(_[a-z]+)*', text) else None


def emitted_reasons() -> dict:
    """Return {reason: 'file:line'} of every reason literal in the package's code."""
    found = {}
    for path in sorted(PACKAGE.glob('*.py')):
        tree = ast.parse(path.read_text(encoding='utf-8'))
        for node in ast.walk(tree):
            texts = []
            if isinstance(node, ast.ClassDef) and node.name not in NOT_SETPOINT_ERRORS:
                texts += [_literal(item.value) for item in node.body
                          if isinstance(item, ast.Assign)
                          and any(getattr(t, 'id', None) == 'reason' for t in item.targets)]
            elif isinstance(node, ast.Call):
                name = getattr(node.func, 'id', None) or getattr(node.func, 'attr', None)
                if name and name.endswith('Error') and name not in NOT_SETPOINT_ERRORS:
                    texts += [_literal(arg) for arg in node.args[1:]]
                    texts += [_literal(k.value) for k in node.keywords if k.arg == 'reason']
                elif name in REJECT_CALLS:
                    texts += [_literal(arg) for arg in node.args[:2]]
            elif (isinstance(node, ast.Subscript) and isinstance(node.value, ast.Attribute)
                  and node.value.attr in ('rejected', 'trajectory_rejected')):
                texts.append(_literal(node.slice))
            for text in texts:
                if text is not None:
                    found.setdefault(text, f'{path.name}:{node.lineno}')
    return found


def test_every_reason_the_code_can_emit_is_in_the_contract():
    emitted = emitted_reasons()
    assert {'bad_rotation', 'platform_singularity', 'malformed_message', 'internal_error',
            'non_finite_result', 'unordered_time', 'torque_limit'} <= emitted.keys()
    unlisted = {r: where for r, where in emitted.items()
                if r not in contract.TRAJECTORY_REJECT_REASONS}
    assert not unlisted, f'reasons missing from contract: {unlisted}'
    # every listed reason is emitted somewhere (no stale entry)
    assert set(contract.TRAJECTORY_REJECT_REASONS) <= emitted.keys(), \
        set(contract.TRAJECTORY_REJECT_REASONS) - emitted.keys()
    lists = (contract.STREAM_REASONS, contract.CORE_REASONS, contract.NODE_REASONS,
             contract.TRAJECTORY_REASONS, contract.WORKER_REASONS)
    assert sum(map(len, lists)) == len(set().union(*lists))       # each in one list


def test_the_contract_is_the_only_list_of_names():
    assert contract.WRENCH_JOINT_NUMBERS == JOINT_NUMBERS
    assert len(contract.JOINT_WRENCHES) == 30 and len(set(contract.WRENCH_FRAMES)) == 30
    assert contract.JOINT_WRENCHES[7].name == 'joint_wrenches/leg2/joint4'
    assert contract.WRENCH_FRAMES[7] == 'leg2_joint4'
    assert rosbag_io.OUTPUT_TOPICS['/joint_wrenches/leg2/joint4'] == contract.WRENCH_STAMPED
    assert list(rosbag_io.ALL_INPUT_TOPICS) == [f'/{t.name}' for t in contract.INPUTS.values()]
    assert list(rosbag_io.INPUT_TOPICS)[-1] == '/pose_setpoint'
    # the layouts name only arrays the encoder knows (a trajectory's of a BatchResult)
    from rrrp_dynamics import outputs
    for topic, fields in contract.LAYOUTS.items():
        known = (outputs._TRAJECTORY_ARRAYS if topic == contract.TRAJECTORY.name
                 else outputs._SETPOINT_ARRAYS)
        assert fields and set(fields.values()) <= known.keys(), topic
    # no package module but the contract spells a topic, a message type or the names
    spelled = ("'accel_setpoint'", "'external_wrench'", "'actuator_efforts'", "'/diagnostics'",
               "'geometry_msgs/msg/PoseStamped'", "_actuator'", "'leg{j}_joint{i}'")
    for path in PACKAGE.glob('*.py'):
        if path.stem != 'contract':
            text = path.read_text(encoding='utf-8')
            assert not [s for s in spelled if s in text], path.name


# ----- replay = node, by construction ----------------------------------------------------------
@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    """Condition 3 in both forms, and the offline replays of each."""
    root = tmp_path_factory.mktemp('wire')
    for form in ('four', 'setpoint'):
        assert cli.main(['make-bag', '--condition', '3', '--format', form,
                         '--out', str(root / form)]) == 0
        replay.replay_offline(root / form, root / f'{form}.out', InverseDynamics())
    return root


def assert_same(a, b):
    assert type(a) is type(b) and a.stamp == b.stamp and a.frame_id == b.frame_id
    if isinstance(a, cdr.Input):
        assert np.array(a.values).tobytes() == np.array(b.values).tobytes()
    else:
        assert a.joint_names == b.joint_names
        for name in ('counts', 'transforms', 'velocities', 'accelerations', 'times'):
            assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), name


def test_replay_decodes_with_the_nodes_decoders(bags):
    node = pytest.importorskip('rrrp_dynamics.node')
    count = 0
    for form in ('four', 'setpoint'):
        for topic, _, raw in rosbag_io.read_bag(bags / form):
            kind = rosbag_io.INPUT_KINDS[topic]
            _, node_decode, _ = node.INPUTS[kind]
            item = replay.decode(topic, raw)
            assert_same(node_decode(raw), item)
            # and both read what rosbags reads (an independent deserialiser)
            msg = rosbag_io.deserialize(raw, rosbag_io.ALL_INPUT_TOPICS[topic])
            assert_same(cdr_fallback.READERS[kind](msg), item)
            count += 1
    assert count == 31 * 4 + 31 * 2


def test_replay_writes_the_bytes_of_an_independent_serialiser(bags):
    """Every output message equals rosbags' serialisation of the same message (31 × 33)."""
    dynamics = InverseDynamics()
    core = {}
    written = list(rosbag_io.read_bag(bags / 'four.out'))
    assert len(written) == 31 * 33          # forces, efforts, joint_states, 30 wrenches
    for topic, stamp, raw in written:
        msgtype = rosbag_io.OUTPUT_TOPICS[topic]
        assert raw == rosbag_io.serialize(rosbag_io.deserialize(raw, msgtype)), (topic, stamp)
    # and the values are the core's, in the contract's layout
    from rrrp_dynamics.rotation import matrix_to_quaternion
    from rrrp_dynamics.trajectory import paper_condition, PAPER_TIMES
    for t, state, gravity, wrench in paper_condition(3, PAPER_TIMES):
        core[rosbag_io.stamp_of_time(t)] = dynamics.solve(
            state.position, matrix_to_quaternion(state.rotation), state.twist, state.accel,
            wrench, gravity)
    for topic, stamp, raw in written:
        msg = rosbag_io.deserialize(raw, rosbag_io.OUTPUT_TOPICS[topic])
        result = core[stamp]
        if topic == '/actuator_efforts':
            assert list(msg.name) == list(contract.ACTUATOR_NAMES)
            np.testing.assert_array_equal(msg.effort, result.actuator_forces)
            np.testing.assert_array_equal(msg.position, result.motion.q[:, 3])
        elif topic == '/joint_states':
            np.testing.assert_array_equal(msg.velocity, result.motion.qd.ravel())
            assert len(msg.effort) == 0
        elif topic == '/joint_wrenches/leg3/joint5':
            assert msg.header.frame_id == 'leg3_joint5'
            np.testing.assert_array_equal(msg.wrench.torque.z, result.joint_wrenches[2, 3, 5])


def test_both_forms_give_the_same_bytes(bags):
    four = list(rosbag_io.read_bag(bags / 'four.out'))
    setpoint = list(rosbag_io.read_bag(bags / 'setpoint.out'))
    assert sorted(four) == sorted(setpoint)


# ----- the fallback offline -----------------------------------------------------------------
def rewrite_bag(source: Path, target: Path, change):
    """Copy an input bag with every message's bytes replaced by change(topic, raw)."""
    types = rosbag_io.bag_topics(source)
    with rosbag_io.BagWriter(target, types) as writer:
        for topic, stamp, raw in rosbag_io.read_bag(source):
            writer.write(topic, stamp, change(topic, raw))


def big_endian(topic, raw):
    msgtype = rosbag_io.ALL_INPUT_TOPICS[topic]
    msg = rosbag_io.deserialize(raw, msgtype)
    data = bytes(rosbag_io.typestore().serialize_cdr(msg, msgtype, little_endian=False))
    assert data[:2] == b'\x00\x00' and data != raw
    return data


@pytest.mark.parametrize('form', ['four', 'setpoint'])
def test_big_endian_bags_replay_to_the_same_bytes_with_one_warning(
        bags, tmp_path, form, capsys, monkeypatch):
    monkeypatch.setattr(replay.FALLBACK, 'used', 0)
    rewrite_bag(bags / form, tmp_path / 'be', big_endian)
    capsys.readouterr()
    summary = replay.replay_offline(tmp_path / 'be', tmp_path / 'be.out', InverseDynamics())
    assert (summary.inputs, summary.outputs) == (31, 31)
    assert sorted(rosbag_io.read_bag(tmp_path / 'be.out')) == \
        sorted(rosbag_io.read_bag(bags / f'{form}.out'))
    err = capsys.readouterr().err
    assert err.count('warning') == 1 and 'CDR_BE encapsulation' in err, err
    assert replay.FALLBACK.used == 31 * len(rosbag_io.BAG_FORMATS[form])


def test_malformed_messages_are_still_rejected_and_counted_offline(bags, tmp_path):
    def damage(topic, raw):
        header = rosbag_io.deserialize(raw, rosbag_io.ALL_INPUT_TOPICS[topic]).header
        t = round(rosbag_io.time_of_stamp(rosbag_io.stamp_of_header(header)), 6)
        if topic == '/pose_setpoint' and t in (0.5, 2.5):
            return raw[:20]                                    # LE, truncated
        if topic == '/pose_setpoint' and t in (1.0, 1.2):
            return big_endian(topic, raw)[:30]                 # BE, truncated
        if topic == '/twist_setpoint' and t in (0.3, 0.7):
            return b'\x00\x05' + raw[2:]                       # no CDR encapsulation
        return raw
    rewrite_bag(bags / 'four', tmp_path / 'bad', damage)
    stream_before = replay.FALLBACK.used
    summary = replay.replay_offline(tmp_path / 'bad', tmp_path / 'bad.out', InverseDynamics())
    assert summary.inputs == 31 and summary.reject_reasons['malformed_message'] == 4
    assert summary.outputs + 4 + summary.reject_reasons['stale_motion'] == 31
    assert replay.FALLBACK.used == stream_before         # the truncated BE pose was refused


def test_decode_without_a_fallback_refuses_other_encapsulations():
    le = rosbag_io.Setpoint(rosbag_io.stamp_of_time(0.0), np.zeros(3), np.array([0, 0, 0, 1.]),
                            np.zeros(6), np.zeros(6), np.zeros(6)).messages()[-1][1]
    be = bytes(rosbag_io.typestore().serialize_cdr(
        rosbag_io.deserialize(le, contract.POSE_STAMPED), contract.POSE_STAMPED,
        little_endian=False))
    with pytest.raises(cdr.CdrError, match='not little-endian plain CDR'):
        cdr.decode('pose', be)
    seen = []
    fallback = cdr_fallback.Fallback(
        lambda kind, raw: rosbag_io.deserialize(raw, contract.INPUTS[kind].msgtype), seen.append)
    for _ in range(3):
        assert cdr.decode('pose', be, fallback) == cdr.decode('pose', le)
    assert len(seen) == 1 and fallback.used == 3
    with pytest.raises(cdr.CdrError, match='CDR2_LE message not readable'):
        cdr.decode('pose', b'\x00\x07' + be[2:], fallback)   # rosbags reads no XCDR2
    with pytest.raises(cdr.CdrError, match='nor another CDR'):
        cdr.decode('pose', b'\x01\x00' + be[2:], fallback)


def test_the_trajectory_output_carries_its_layout():
    """feedforward_trajectory of a BatchResult: rosbags' bytes, the contract's arrays."""
    from rrrp_dynamics.outputs import OutputMessages
    from rrrp_dynamics.trajectory import paper_condition
    states = [state for _, state, _, _ in paper_condition(3, [0.0, 0.5, 1.0])]
    result = InverseDynamics().solve_batch(
        np.array([s.position for s in states]), np.array([s.rotation for s in states]),
        np.array([s.twist for s in states]), np.array([s.accel for s in states]), None)
    times = np.array([[0, 0], [0, 500_000_000], [1, 0]])
    raw = OutputMessages().trajectory(1_700_000_000_000_000_007, result, times)
    msg = rosbag_io.deserialize(raw, contract.JOINT_TRAJECTORY)
    assert raw == rosbag_io.serialize(msg)
    assert list(msg.joint_names) == list(contract.ACTUATOR_NAMES) and msg.header.frame_id == ''
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1_700_000_000, 7)
    for k, point in enumerate(msg.points):
        np.testing.assert_array_equal(point.positions, result.q[k, :, 3])
        np.testing.assert_array_equal(point.accelerations, result.qdd[k, :, 3])
        np.testing.assert_array_equal(point.effort, result.actuator_forces[k])
        assert (point.time_from_start.sec, point.time_from_start.nanosec) == tuple(times[k])
