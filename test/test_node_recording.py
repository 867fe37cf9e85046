# Copyright 2026 compliance_planner maintainers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""record.path: the node in-process records its inputs and outputs; read back two ways."""

from collections import Counter
from pathlib import Path

import numpy as np
from numpy.testing import assert_array_equal
import pytest

rclpy = pytest.importorskip('rclpy')
pytest.importorskip('pinocchio')
pytest.importorskip('mcap_ros2')

from compliance_planner import bag_io  # noqa: E402, I100, I202
import compliance_planner.conversions as conv  # noqa: E402
from compliance_planner.demo import PHASE_SPRINGS, realisable_stiffness  # noqa: E402
from diagnostic_msgs.msg import DiagnosticStatus  # noqa: E402
from rclpy.context import Context  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from test_planner_node import all_fingers_received, Harness, QUIET  # noqa: E402

pytestmark = pytest.mark.ros


@pytest.fixture
def recorded(ros_domain_id, tmp_path):
    """Run the node with record.path, feed one grasp, shut down; return (path, harness)."""
    path = tmp_path / 'run.mcap'
    ctx = Context()
    rclpy.init(context=ctx)
    h = Harness(ctx, {**QUIET, 'record.path': str(path), 'publish.markers_rate': 20.0})
    try:
        h._keep(Float64MultiArray, 'fingers/index/joint_damping')
        h.wait_connected()
        assert h.spin(10.0, lambda: h.node._damping_pubs['index'].publishers[1]
                      .get_subscription_count() > 0)
        assert h.node.recorder is not None and h.node.recorder.path == str(path)
        K = realisable_stiffness(h.grasp, PHASE_SPRINGS[0], h.core.config.default_center)
        h.send_grasp(K)
        assert h.spin(5.0, lambda: all_fingers_received(h)
                      and h.latest('fingers/index/joint_damping') is not None
                      and h.latest('compliance_planner/markers') is not None)
        h.spin(0.3)
    finally:
        h.close()  # destroy_node closes the recording
        rclpy.shutdown(context=ctx)
    return path, h


def test_recording_reads_back_with_bag_io(recorded):
    path, h = recorded
    msgs = list(bag_io.read_messages(path))
    counts = Counter(m.topic for m in msgs)
    # inputs as received, under their resolved names (one of each was sent)
    assert counts['/joint_states'] == 1 and counts['/contacts'] == 1
    assert counts['/desired_stiffness'] == 1
    # outputs as published, resolved names; the test's subscriber got every one of them
    for f in h.fingers:
        for name in ('stiffness', 'joint_stiffness', 'joint_stiffness_diagonal'):
            assert counts[f'/fingers/{f}/{name}'] == len(h.received[f'fingers/{f}/{name}'])
        for name in ('damping', 'joint_damping', 'joint_damping_diagonal'):
            assert counts[f'/fingers/{f}/{name}'] >= 1
    achieved = '/compliance_planner/achieved_stiffness'
    assert counts[achieved] == len(h.received['compliance_planner/achieved_stiffness']) >= 1
    assert counts['/diagnostics'] >= 1 and counts['/compliance_planner/markers'] >= 1
    assert counts['/fingers/index/joint_damping'] == len(
        h.received['fingers/index/joint_damping'])
    assert '/rosout' not in counts and '/parameter_events' not in counts
    # a recorded output equals what the subscriber received, bit for bit
    last = [m for m in msgs if m.topic == achieved][-1]
    received = conv.float64_array_values(h.latest('compliance_planner/achieved_stiffness'))
    assert_array_equal(np.asarray(last.message.data), received)
    rec_d = [m for m in msgs if m.topic == '/fingers/index/joint_damping'][-1]
    assert_array_equal(np.asarray(rec_d.message.data),
                       conv.float64_array_values(h.latest('fingers/index/joint_damping')))
    assert [d.label for d in rec_d.message.layout.dim] == [','.join(
        h.values['hand.index.joints'])] * 2
    # the recorded input is the message sent
    js = next(m for m in msgs if m.topic == '/joint_states').message
    assert list(js.name) == list(h.grasp['joint_names'])
    assert_array_equal(js.position, h.grasp['joint_positions'])
    # log times: inputs before the outputs they caused
    t_in = max(m.log_time for m in msgs if m.topic == '/desired_stiffness')
    t_out = max(m.log_time for m in msgs if m.topic == achieved)
    assert t_in <= t_out


def test_recording_reads_back_with_rosbags(recorded):
    highlevel = pytest.importorskip('rosbags.highlevel')
    path, h = recorded
    seen = Counter()
    last = {}
    types = {}
    with highlevel.AnyReader([path]) as reader:
        for conn, _, raw in reader.messages(connections=reader.connections):
            seen[conn.topic] += 1
            types[conn.topic] = conn.msgtype
            last[conn.topic] = reader.deserialize(raw, conn.msgtype)
    assert types['/contacts'] == 'geometry_msgs/msg/PoseArray'
    assert types['/joint_states'] == 'sensor_msgs/msg/JointState'
    assert types['/diagnostics'] == 'diagnostic_msgs/msg/DiagnosticArray'
    assert types['/fingers/thumb/damping'] == 'std_msgs/msg/Float64MultiArray'
    assert seen['/contacts'] == 1
    assert seen['/fingers/ring/stiffness'] == len(h.received['fingers/ring/stiffness'])
    assert_array_equal(last['/fingers/ring/stiffness'].data,
                       conv.float64_array_values(h.latest('fingers/ring/stiffness')))
    received = conv.float64_array_values(h.latest('compliance_planner/achieved_stiffness'))
    assert_array_equal(last['/compliance_planner/achieved_stiffness'].data, received)
    assert last['/contacts'].header.frame_id == 'palm_link'


def test_serialized_bytes_are_trimmed_to_the_cdr_content():
    """rmw_fastrtps pads an empty float64 sequence's estimate; rosbags rejects the excess."""
    import io
    from compliance_planner.node_recording import serialize_exact
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    msg = JointState(name=['joint_0.0', 'joint_1.0'], position=[0.1, 0.2])  # no vel, effort
    buf = io.BytesIO()
    with bag_io.BagRecorder(buf) as rec:
        rec.write('/joint_states', msg, 1)  # encoded by mcap-ros2-support: the exact size
    (ref,) = list(bag_io.read_messages(buf))
    data = serialize_exact(msg, 'sensor_msgs/msg/JointState')
    assert len(data) == len(ref.data) <= len(serialize_message(msg))
    assert data == serialize_message(msg)[:len(data)]
    d = Float64MultiArray(data=[1.0, 2.0])
    assert serialize_exact(d, 'std_msgs/msg/Float64MultiArray') == serialize_message(d)


def test_trimmed_bytes_are_mcap_ros2s_for_non_ascii_names_and_labelled_layouts():
    """
    The exact CDR size counts a string's UTF-8 bytes and every dimension of a layout.

    mcap-ros2-support's encoder's size is the reference: a size from the characters of a name, or
    a dimension's size and stride counted short, cut the message's last bytes off.
    """
    from compliance_planner.node_recording import serialize_exact
    from mcap_ros2._dynamic import serialize_dynamic
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import MultiArrayDimension

    def reference(type_name, msg):
        encode = serialize_dynamic(type_name, bag_io.load_schema_text(type_name))[type_name]
        return encode(msg)
    js = JointState(name=['gelenk_\u00e4', '\u5173\u8282_1'], position=[0.1, 0.2])
    js.header.frame_id = 'handfl\u00e4che_' + '\u00e4' * 8
    expected = reference('sensor_msgs/msg/JointState', {
        'header': {'stamp': {'sec': 0, 'nanosec': 0}, 'frame_id': js.header.frame_id},
        'name': list(js.name), 'position': [0.1, 0.2], 'velocity': [], 'effort': []})
    data = serialize_exact(js, 'sensor_msgs/msg/JointState')
    assert len(data) == len(expected)  # (rclpy leaves its padding bytes as they were)
    dims = [('rows', 2, 4), ('cols', 2, 2)]
    d = Float64MultiArray(data=[1.0, 2.0, 3.0, 4.0])
    d.layout.dim = [MultiArrayDimension(label=a, size=b, stride=c) for a, b, c in dims]
    for values in ([1.0, 2.0, 3.0, 4.0], []):
        d.data = values
        expected = reference('std_msgs/msg/Float64MultiArray', {
            'layout': {'dim': [{'label': a, 'size': b, 'stride': c} for a, b, c in dims],
                       'data_offset': 0}, 'data': values})
        data = serialize_exact(d, 'std_msgs/msg/Float64MultiArray')
        assert len(data) == len(expected) <= len(serialize_message(d))


def _harness(tmp_path, path):
    ctx = Context()
    rclpy.init(context=ctx)
    return ctx, Harness(ctx, {**QUIET, 'record.path': str(path)})


def test_an_existing_file_is_not_overwritten(ros_domain_id, tmp_path):
    """
    record.path names a file that is there: the node records beside it, run.1.mcap.

    Before, it was truncated without a word: a node respawned with the same record.path lost
    the recording of the run that failed, and a replay's own IN given as record.path was gone.
    """
    path = tmp_path / 'run.mcap'
    path.write_bytes(b'the run that failed')
    (tmp_path / 'run.1.mcap').write_bytes(b'and the one before')
    ctx, h = _harness(tmp_path, path)
    try:
        assert h.node.recorder.path == str(tmp_path / 'run.2.mcap')
    finally:
        h.close()
        rclpy.shutdown(context=ctx)
    assert path.read_bytes() == b'the run that failed'
    assert (tmp_path / 'run.1.mcap').read_bytes() == b'and the one before'
    assert bag_io.read_metadata(tmp_path / 'run.2.mcap')['compliance_planner']['node'] == (
        '/compliance_planner')


def test_a_write_error_is_an_error_status_and_the_node_shuts_down(ros_domain_id, tmp_path):
    """
    The disk fills: a ``compliance_planner: recording`` ERROR on /diagnostics; the node goes on.

    At shutdown too (the last chunk and the summary are written then): logged, not raised.
    Before, the only sign was one log line, and an error while closing raised out of
    destroy_node with a traceback, the node exiting 1 (found by an audit of recording).
    """
    ctx, h = _harness(tmp_path, tmp_path / 'run.mcap')
    try:
        h.wait_connected()
        rec = h.node.recorder

        def full(*args, **kwargs):
            raise OSError(28, 'No space left on device')
        rec._recorder.write = full
        K = realisable_stiffness(h.grasp, PHASE_SPRINGS[0], h.core.config.default_center)
        h.send_grasp(K)

        def status():
            for msg in h.received['/diagnostics']:
                for st in msg.status:
                    if st.name == 'compliance_planner: recording':
                        return st
        assert h.spin(5.0, lambda: status() is not None and all_fingers_received(h))
        st = status()
        assert st.level == DiagnosticStatus.ERROR and 'No space left on device' in st.message
        assert f'recording to {rec.path} stopped' in st.message
    finally:
        h.close()
        rclpy.shutdown(context=ctx)
    # at shutdown: the writer's last chunk and summary fail
    ctx, h = _harness(tmp_path, tmp_path / 'second.mcap')
    try:
        rec = h.node.recorder
        rec._recorder._writer.finish = full
    finally:
        h.close()  # raised OSError before
        rclpy.shutdown(context=ctx)
    assert 'while closing' in rec.stopped and rec._recorder is None


def test_a_file_created_between_the_look_and_the_open_is_not_taken(
        ros_domain_id, tmp_path, monkeypatch):
    """
    Two nodes started at once with one record.path: the second does not truncate the first's.

    ``free_path`` looks, then the file is created exclusively (``O_EXCL``): a file another
    process created in between makes the node take the next free name (found by the review).
    """
    import compliance_planner.node_recording as nr
    real = nr.free_path
    calls = []

    def racing(path):
        got = real(path)
        if not calls:  # another node creates it first
            Path(got).write_bytes(b'the other node')
        calls.append(got)
        return got
    monkeypatch.setattr(nr, 'free_path', racing)
    ctx, h = _harness(tmp_path, tmp_path / 'run.mcap')
    try:
        assert h.node.recorder.path == str(tmp_path / 'run.1.mcap') == calls[-1]
    finally:
        h.close()
        rclpy.shutdown(context=ctx)
    assert (tmp_path / 'run.mcap').read_bytes() == b'the other node'


def test_what_comes_while_waiting_for_the_clock_is_logged_at_its_first_time(
        ros_domain_id, tmp_path):
    """
    use_sim_time, no /clock yet: the inputs are logged at the clock's first time, not at 0.

    The node plans them as received then; before, they were logged at 0, and a replay of the
    file planned them at 0 (56 years before the rest), where the node had planned nothing.
    """
    from rosgraph_msgs.msg import Clock as ClockMsg
    import time
    path = tmp_path / 'run.mcap'
    ctx = Context()
    rclpy.init(context=ctx)
    h = Harness(ctx, {**QUIET, 'record.path': str(path), 'use_sim_time': True})
    t0_ns = 1000 * 10**9
    try:
        h.wait_connected()
        K = realisable_stiffness(h.grasp, PHASE_SPRINGS[0], h.core.config.default_center)
        h.send_grasp(K)
        h.spin(0.5)  # taken while the node clock reads 0
        assert not h.received['fingers/index/stiffness']
        clock_pub = h.driver.create_publisher(ClockMsg, '/clock', 10)
        t = [t0_ns]
        end = time.monotonic() + 10.0
        while not all_fingers_received(h) and time.monotonic() < end:
            t[0] += 10_000_000
            msg = ClockMsg()
            conv.set_stamp(msg.clock, t[0])
            clock_pub.publish(msg)
            h.spin(0.01)
        assert all_fingers_received(h)
    finally:
        h.close()
        rclpy.shutdown(context=ctx)
    messages = list(bag_io.read_messages(path))
    inputs = [m for m in messages if m.topic in ('/contacts', '/joint_states',
                                                 '/desired_stiffness')]
    outputs = [m for m in messages if m.topic.startswith('/fingers/')]
    assert len(inputs) >= 3 and outputs
    assert min(m.log_time for m in messages) > t0_ns, sorted({m.log_time for m in messages})
    assert max(m.log_time for m in inputs[:3]) <= min(m.log_time for m in outputs)


def test_what_is_held_for_the_clock_is_bounded(ros_domain_id, tmp_path, monkeypatch):
    """
    Past HELD_MAX messages while waiting for /clock, they are written at 0: memory stays bounded.

    Before, a clock that never came (or a sim paused at 0) held every message in memory, and
    nothing reached the file (200 s of 1 kHz joint states: +139 MiB; found by a review).
    """
    import compliance_planner.node_recording as node_recording
    monkeypatch.setattr(node_recording, 'HELD_MAX', 5)
    path = tmp_path / 'run.mcap'
    ctx = Context()
    rclpy.init(context=ctx)
    h = Harness(ctx, {**QUIET, 'record.path': str(path), 'use_sim_time': True})
    try:
        h.wait_connected()
        K = realisable_stiffness(h.grasp, PHASE_SPRINGS[0], h.core.config.default_center)
        for _ in range(4):
            h.send_grasp(K)
        rec = h.node.recorder
        assert h.spin(5.0, lambda: rec.message_count >= 5)
        assert len(rec._held) < 5
    finally:
        h.close()
        rclpy.shutdown(context=ctx)
    times = [m.log_time for m in bag_io.read_messages(path)]
    assert len(times) >= 12 and set(times) == {0}


def test_every_output_is_recorded_without_a_subscriber(ros_domain_id, tmp_path):
    """
    docs/node.md: the recording publishes and records every output, read or not.

    No subscription matches a finger topic or the achieved stiffness (nor any damping topic,
    which on_demand would then not compute): the recording has them all the same.
    """
    path = tmp_path / 'run.mcap'
    ctx = Context()
    rclpy.init(context=ctx)
    h = Harness(ctx, {**QUIET, 'record.path': str(path)})
    try:
        for sub in list(h.driver.subscriptions):
            if sub.msg_type is Float64MultiArray:
                h.driver.destroy_subscription(sub)
        h.wait_connected()
        node = h.node
        pubs = [p for fp in (*node._finger_pubs.values(), *node._damping_pubs.values())
                for p in fp.publishers] + [node._achieved_pub]
        assert h.spin(10.0, lambda: all(p.get_subscription_count() == 0 for p in pubs))
        K = realisable_stiffness(h.grasp, PHASE_SPRINGS[0], h.core.config.default_center)
        h.send_grasp(K)
        assert h.spin(5.0, lambda: node.core.plan_count >= 1)
        h.spin(0.3)
    finally:
        h.close()
        rclpy.shutdown(context=ctx)
    counts = Counter(m.topic for m in bag_io.read_messages(path))
    for f in h.fingers:
        for name in ('stiffness', 'joint_stiffness', 'joint_stiffness_diagonal', 'damping',
                     'joint_damping', 'joint_damping_diagonal'):
            assert counts[f'/fingers/{f}/{name}'] >= 1, (f, name, counts)
    assert counts['/compliance_planner/achieved_stiffness'] >= 1, counts
