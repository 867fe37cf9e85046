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

"""
bag_io: the recorder and reader, and interop with mcap's own reader, rosbags and rclpy.

Bags are built in memory (or in tmp_path where a reader needs a path) from the committed
schemas, as mcap-ros2-support's own tests do.
"""

import io
from types import SimpleNamespace

import compliance_planner.bag_io as bag_io
from mcap.reader import make_reader
from mcap.writer import Writer as McapWriter
from mcap_ros2.decoder import DecoderFactory
from mcap_ros2.writer import Writer as Ros2Writer
import numpy as np
import pytest

FINGERS = ('index', 'thumb')


def _write_sample_bag(out) -> None:
    """Write one message on every input and output topic, in several input forms."""
    with bag_io.BagRecorder(out, metadata={'scenario': 'unit'}) as rec:
        rec.write('/joint_states', {'header': {'stamp': {'sec': 1, 'nanosec': 5},
                                               'frame_id': ''},
                                    'name': ['j0', 'j1'], 'position': np.array([0.1, -0.2]),
                                    'velocity': [], 'effort': []}, 1_000)
        pose = SimpleNamespace(position=SimpleNamespace(x=0.01, y=0.02, z=0.03),
                               orientation=SimpleNamespace(x=0.0, y=0.0, z=0.0, w=1.0))
        header = SimpleNamespace(stamp=SimpleNamespace(sec=1, nanosec=0), frame_id='palm')
        rec.write('/contacts', SimpleNamespace(header=header, poses=[pose]), 2_000)
        rec.write('/compliance_frame', {'header': {'frame_id': 'palm'},
                                        'pose': {'orientation': {'w': 1.0}}}, 3_000)
        rec.write('/desired_stiffness', np.eye(6) * 100.0, 4_000)
        rec.write('/desired_stiffness_weights', np.ones(21), 4_500)
        for i, finger in enumerate(FINGERS):
            rec.write(f'/fingers/{finger}/stiffness', [1.0 + i, 2.0, 3.0], 5_000 + i)
            rec.write(f'/fingers/{finger}/joint_stiffness', np.eye(4), 6_000 + i)
            rec.write(f'/fingers/{finger}/joint_stiffness_diagonal', np.ones(4), 7_000 + i)
        for i, finger in enumerate(FINGERS):  # damping after every finger's stiffness
            rec.write(f'/fingers/{finger}/damping', 0.1 * np.eye(3), 7_500 + i)
            rec.write(f'/fingers/{finger}/joint_damping', 0.01 * np.eye(4), 7_600 + i)
            rec.write(f'/fingers/{finger}/joint_damping_diagonal', np.full(4, 0.01), 7_700 + i)
        rec.write('/compliance_planner/achieved_stiffness', np.eye(6), 8_000)
        rec.write('/diagnostics', {'status': [{'level': 1, 'name': 'planner',
                                               'message': 'ok', 'values': [
                                                   {'key': 'plans', 'value': '1'}]}]}, 9_000)
        rec.write('/compliance_planner/markers', {'markers': [
            {'ns': 'springs', 'id': 1, 'points': [{'x': 1.0}, {'y': 1.0}]}]}, 10_000)


@pytest.fixture
def sample_bag() -> io.BytesIO:
    """Return an in-memory bag with every topic once."""
    buf = io.BytesIO()
    _write_sample_bag(buf)
    return buf


def test_recorder_writes_every_topic_with_its_type(sample_bag):
    """Each topic gets the node's type and the schema from msg_schemas/."""
    topics = {t.topic: t for t in bag_io.list_topics(sample_bag)}
    expected = dict(bag_io.INPUT_TOPICS)
    expected.update(bag_io.output_topics(FINGERS))
    assert {t: i.type_name for t, i in topics.items()} == expected
    assert all(i.readable and i.message_count == 1 for i in topics.values())
    reader = make_reader(sample_bag)
    for schema in reader.get_summary().schemas.values():
        assert schema.encoding == 'ros2msg'
        assert schema.data.decode() == bag_io.load_schema_text(schema.name)
    assert reader.get_header().profile == 'ros2'


def test_output_topics_are_the_nodes():
    """The damping topics are the node's outputs too, typed like the stiffness ones."""
    import compliance_planner.outputs as outputs
    assert bag_io.FINGER_OUTPUTS == outputs.FINGER_OUTPUTS
    assert bag_io.DAMPING_OUTPUTS == outputs.DAMPING_OUTPUTS
    topics = bag_io.output_topics(['index'])
    for name in outputs.FINGER_OUTPUTS + outputs.DAMPING_OUTPUTS:
        topic = outputs.resolve_topic(outputs.finger_topic('index', name), bag_io.NODE_NAME)
        assert topics[topic] == bag_io.FLOAT64_MULTI_ARRAY
        assert bag_io.known_topic_type(topic) == bag_io.FLOAT64_MULTI_ARRAY
        assert bag_io.known_topic_type(topic.replace('index', 'pinky_2')) == (
            bag_io.FLOAT64_MULTI_ARRAY)
    assert bag_io.known_topic_type('/fingers/index/damping_ratio') is None
    assert bag_io.known_topic_type('/compliance_planner/achieved_stiffness') == (
        bag_io.FLOAT64_MULTI_ARRAY)


def test_read_messages_decodes_in_log_time_order(sample_bag):
    """Values come back as written, ordered by log time."""
    msgs = list(bag_io.read_messages(sample_bag))
    assert [m.log_time for m in msgs] == sorted(m.log_time for m in msgs)
    by_topic = {m.topic: m.message for m in msgs}
    assert list(by_topic['/joint_states'].position) == [0.1, -0.2]
    assert by_topic['/contacts'].poses[0].position.z == 0.03
    np.testing.assert_array_equal(by_topic['/desired_stiffness'].data,
                                  (np.eye(6) * 100.0).reshape(-1))
    assert by_topic['/diagnostics'].status[0].values[0].value == '1'
    assert by_topic['/compliance_planner/markers'].markers[0].points[1].y == 1.0
    only = list(bag_io.read_messages(sample_bag, topics=['/contacts'], decode=False))
    assert [m.topic for m in only] == ['/contacts'] and only[0].message is None


def test_mcap_own_reader_decodes_the_bag(sample_bag):
    """Read it with mcap's reader and the ROS 2 decoder factory (not the deprecated helper)."""
    sample_bag.seek(0)
    reader = make_reader(sample_bag, decoder_factories=[DecoderFactory()])
    topics = [c.topic for _, c, _, _ in reader.iter_decoded_messages()]
    assert len(topics) == 5 + 6 * len(FINGERS) + 3


def test_messages_deserialize_into_rclpy_classes(sample_bag):
    """Every message's CDR deserializes into the rclpy class of its schema."""
    pytest.importorskip('rclpy')
    import importlib
    from rclpy.serialization import deserialize_message
    for m in bag_io.read_messages(sample_bag):
        pkg, _, name = m.type_name.split('/')
        msg = deserialize_message(m.data, getattr(importlib.import_module(f'{pkg}.msg'), name))
        if m.topic == '/joint_states':
            assert list(msg.name) == ['j0', 'j1'] and msg.header.stamp.nanosec == 5
        if m.topic == '/fingers/thumb/stiffness':
            assert list(msg.data) == [2.0, 2.0, 3.0]


def test_rclpy_messages_and_cdr_bytes_record_alike():
    """An rclpy message and its serialize_message bytes give the same decoded message."""
    pytest.importorskip('rclpy')
    from geometry_msgs.msg import Pose, PoseArray
    from rclpy.serialization import serialize_message
    msg = PoseArray()
    msg.header.frame_id = 'palm'
    msg.poses = [Pose(), Pose()]
    msg.poses[0].position.x = float('nan')  # a finger out of contact
    buf = io.BytesIO()
    with bag_io.BagRecorder(buf) as rec:
        data = serialize_message(msg)
        rec.write('/contacts', msg, 1)
        rec.write('/contacts', data, 2)
    a, b = list(bag_io.read_messages(buf))
    assert str(a.message) == str(b.message)
    assert np.isnan(a.message.poses[0].position.x)
    assert b.data == data  # bytes are passed through untouched


def test_rosbags_reads_the_bag(tmp_path):
    """Read and deserialize a bare .mcap with rosbags (an independent implementation)."""
    highlevel = pytest.importorskip('rosbags.highlevel')
    path = tmp_path / 'sample.mcap'
    _write_sample_bag(path)
    with highlevel.AnyReader([path]) as reader:
        seen = {}
        for conn, _, raw in reader.messages(connections=reader.connections):
            seen[conn.topic] = (conn.msgtype, reader.deserialize(raw, conn.msgtype))
    assert seen['/contacts'][0] == 'geometry_msgs/msg/PoseArray'
    assert seen['/contacts'][1].poses[0].position.y == 0.02
    np.testing.assert_array_equal(seen['/fingers/index/joint_stiffness'][1].data,
                                  np.eye(4).reshape(-1))
    assert seen['/diagnostics'][1].status[0].name == 'planner'
    assert len(seen) == 5 + 6 * len(FINGERS) + 3


def test_reader_accepts_short_type_names_and_skips_foreign_channels():
    """A bag from another recorder: pkg/Type schema names, plus a JSON channel to skip."""
    buf = io.BytesIO()
    writer = Ros2Writer(buf)
    schema = writer.register_msgdef('std_msgs/Float64MultiArray',
                                    bag_io.load_schema_text('std_msgs/msg/Float64MultiArray'))
    writer.write_message('/desired_stiffness', schema, {'data': [1.0, 2.0]}, log_time=10)
    raw = writer._writer
    json_schema = raw.register_schema('Note', 'jsonschema', b'{}')
    channel = raw.register_channel('/notes', 'json', json_schema)
    raw.add_message(channel, log_time=5, publish_time=5, data=b'{}', sequence=0)
    writer.finish()
    msgs = list(bag_io.read_messages(buf))
    assert [(m.topic, m.type_name, m.schema_name) for m in msgs] == [
        ('/desired_stiffness', 'std_msgs/msg/Float64MultiArray', 'std_msgs/Float64MultiArray')]
    infos = {i.topic: i for i in bag_io.list_topics(buf)}
    assert not infos['/notes'].readable and infos['/desired_stiffness'].readable


def test_bag_of_a_killed_recorder_is_read_up_to_its_last_chunk():
    """A recording that was never closed (no summary, no footer) still lists and reads."""
    buf = io.BytesIO()
    rec = bag_io.BagRecorder(buf, chunk_size=64, compression='none')
    for i in range(5):
        rec.write('/desired_stiffness', [float(i)] * 36, 1_000 + i)
    # no close(): the last chunk may be incomplete, the summary is missing
    infos = bag_io.list_topics(buf)
    assert [i.topic for i in infos] == ['/desired_stiffness']
    values = [m.message.data[0] for m in bag_io.read_messages(buf)]
    assert values == [float(i) for i in range(len(values))] and len(values) >= 4


@pytest.mark.parametrize('name, expected', [
    ('std_msgs/msg/Float64MultiArray', 'std_msgs/msg/Float64MultiArray'),
    ('std_msgs/Float64MultiArray', 'std_msgs/msg/Float64MultiArray'),  # ROS 1 style / others
    (' geometry_msgs/PoseArray ', 'geometry_msgs/msg/PoseArray'),
])
def test_normalize_type_name(name, expected):
    """Both schema name forms normalize to pkg/msg/Type."""
    assert bag_io.normalize_type_name(name) == expected


@pytest.mark.parametrize('bad', ['Float64MultiArray', 'a/b/c/d', 'std_msgs/srv/Empty', ''])
def test_normalize_type_name_rejects(bad):
    """Anything else is an InputError naming the value."""
    with pytest.raises(bag_io.InputError):
        bag_io.normalize_type_name(bad)


def test_recorder_errors():
    """Unknown topics need register(); writes after close fail; bad messages are BagErrors."""
    buf = io.BytesIO()
    rec = bag_io.BagRecorder(buf)
    with pytest.raises(bag_io.BagError, match='unknown topic'):
        rec.write('/tf', {}, 1)
    rec.register('/other_stiffness', 'std_msgs/Float64MultiArray')
    rec.write('/other_stiffness', [1.0], 1)
    with pytest.raises(bag_io.BagError, match='cannot encode'):
        rec.write('/joint_states', {'name': 'not-a-list'}, 2)
    rec.close()
    rec.close()  # idempotent
    with pytest.raises(bag_io.BagError, match='after close'):
        rec.write('/other_stiffness', [1.0], 3)


@pytest.mark.parametrize('stamp, ns', [
    (5, 5), (1.5, 1_500_000_000), (SimpleNamespace(sec=2, nanosec=7), 2_000_000_007),
    (SimpleNamespace(nanoseconds=42), 42),  # rclpy.time.Time
    # seconds to the nearest ns: 1.5e-8 * 1e9 is 14.999999999999998 in floats
    (1.5e-08, 15), (3e-08, 30), (6e-08, 60),
])
def test_to_nanoseconds(stamp, ns):
    """Log times may be given in ns, s, or as a Time."""
    assert bag_io.to_nanoseconds(stamp) == ns


def test_recorder_refuses_a_fifo_at_once(tmp_path):
    """
    A FIFO as the path: a clear BagError, not an open that waits for a reader for ever.

    Before, a node given ``record.path`` of a named pipe hung at start-up, saying nothing
    (found by the review of the recording fixes).
    """
    import os
    import subprocess
    import sys
    fifo = tmp_path / 'pipe.mcap'
    os.mkfifo(fifo)
    code = ('import compliance_planner.bag_io as b\n'
            'try:\n'
            f'    b.BagRecorder({str(fifo)!r})\n'
            'except b.BagError as exc:\n'
            '    print(exc)\n')
    done = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          timeout=20, env={**os.environ, 'PYTHONPATH': os.pathsep.join(sys.path)})
    assert 'a FIFO (named pipe)' in done.stdout, (done.stdout, done.stderr)


def test_publish_and_log_times_and_statistics_read_back_with_mcaps_reader():
    """
    Publish and log times are written as given, the statistics span the earliest to latest.

    Whatever the order of writing. mcap's own reader is the reference: a recorder that
    wrote the two times the other way round, or took the first message's log time for
    the start, wrote another bag than asked.
    """
    buf = io.BytesIO()
    written = [(5_000, 4_000, [1.0]), (3_000, 2_500, [2.0]), (9_000, 8_000, [3.0])]
    with bag_io.BagRecorder(buf, compression='none') as rec:
        for log_time, publish_time, values in written:
            rec.write('/fingers/index/stiffness', values, log_time, publish_time=publish_time)
        rec.write('/fingers/index/damping', [4.0], 7_000)  # publish time: the log time
    reader = make_reader(io.BytesIO(buf.getvalue()))
    times = [(m.log_time, m.publish_time) for _, _, m in reader.iter_messages(
        log_time_order=False)]
    assert times == [(lt, pt) for lt, pt, _ in written] + [(7_000, 7_000)]
    stats = make_reader(io.BytesIO(buf.getvalue())).get_summary().statistics
    assert (stats.message_start_time, stats.message_end_time) == (3_000, 9_000)
    assert stats.message_count == 4
    assert sorted(stats.channel_message_counts.values()) == [1, 3]
    read = [(m.log_time, m.publish_time) for m in bag_io.read_messages(
        io.BytesIO(buf.getvalue()), decode=False)]
    assert read == sorted(times)


def test_a_channel_is_readable_where_mcaps_ros2_decoder_decodes_it():
    """
    TopicInfo.readable: CDR messages with a ros2msg schema, no other pairing.

    mcap-ros2-support's DecoderFactory is the reference: it gives a decoder for exactly
    those channels (a CDR channel with a ros2idl schema or none, or a JSON one with a ros2msg
    schema, it leaves alone).
    """
    buf = io.BytesIO()
    writer = McapWriter(buf)
    writer.start(profile='ros2')
    name = 'std_msgs/msg/Float64MultiArray'
    text = bag_io.load_schema_text(name).encode()
    msg = writer.register_schema(name, 'ros2msg', text)
    idl = writer.register_schema(name, 'ros2idl', b'module std_msgs {};')
    json = writer.register_schema('Note', 'jsonschema', b'{}')
    channels = {'/cdr_msg': ('cdr', msg), '/cdr_idl': ('cdr', idl), '/json_msg': ('json', msg),
                '/cdr_none': ('cdr', 0), '/json_json': ('json', json)}
    for i, (topic, (encoding, schema_id)) in enumerate(channels.items()):
        cid = writer.register_channel(topic, encoding, schema_id)
        writer.add_message(cid, log_time=i, data=b'\x00\x01\x00\x00', publish_time=i)
    writer.finish()
    summary = make_reader(io.BytesIO(buf.getvalue())).get_summary()
    decodes = {c.topic: DecoderFactory().decoder_for(c.message_encoding,
                                                     summary.schemas.get(c.schema_id))
               is not None for c in summary.channels.values()}
    assert decodes == {'/cdr_msg': True, '/cdr_idl': False, '/json_msg': False,
                       '/cdr_none': False, '/json_json': False}
    assert {i.topic: i.readable for i in bag_io.list_topics(buf)} == decodes


def test_the_files_of_a_split_bag_join_in_log_time_order(tmp_path):
    """
    join_bags: messages of files that overlap in time come out in log-time order.

    Ties keep the order of the files; sequence numbers count each channel in that order. The
    order is read with mcap's reader in file order (not sorted by it).
    """
    parts = [[('/fingers/index/stiffness', 10, 1.0), ('/fingers/index/stiffness', 30, 3.0),
              ('/fingers/index/stiffness', 50, 5.0)],
             [('/fingers/thumb/stiffness', 5, 0.5), ('/fingers/index/stiffness', 20, 2.0),
              ('/fingers/index/stiffness', 30, 3.5), ('/fingers/index/stiffness', 40, 4.0)]]
    files = []
    for k, part in enumerate(parts):
        files.append(tmp_path / f'part_{k}.mcap')
        with open(files[-1], 'wb') as f, bag_io.BagRecorder(f, compression='none') as rec:
            for topic, log_time, value in part:
                rec.write(topic, [value], log_time)
    joined = bag_io.join_bags(files)
    got = [(c.topic, m.log_time, m.sequence, DecoderFactory().decoder_for(
        c.message_encoding, s)(m.data).data[0]) for s, c, m in make_reader(
        io.BytesIO(joined)).iter_messages(log_time_order=False)]
    i, t = '/fingers/index/stiffness', '/fingers/thumb/stiffness'
    assert got == [(t, 5, 0, 0.5), (i, 10, 0, 1.0), (i, 20, 1, 2.0), (i, 30, 2, 3.0),
                   (i, 30, 3, 3.5), (i, 40, 4, 4.0), (i, 50, 5, 5.0)]


def test_big_endian_messages_read_by_the_fallback_decoder_when_read_fast():
    """
    Big-endian CDR, which the fast decoder leaves to mcap-ros2-support, reads as written.

    The bytes are rosbags' big-endian serialization of messages built here; read fast (the
    replay's way) and not, they give back the values they were made of.
    """
    pytest.importorskip('rosbags.typesys')
    from rosbags.typesys import get_typestore, Stores
    store = get_typestore(Stores.ROS2_JAZZY)
    T = store.types
    stamp = T['builtin_interfaces/msg/Time'](sec=7, nanosec=5)
    joints = T['sensor_msgs/msg/JointState'](
        header=T['std_msgs/msg/Header'](stamp=stamp, frame_id='palm'), name=['j0', 'j1'],
        position=np.array([0.25, -1.5]), velocity=np.array([], dtype=float),
        effort=np.array([], dtype=float))
    array = T['std_msgs/msg/Float64MultiArray'](
        layout=T['std_msgs/msg/MultiArrayLayout'](dim=[T['std_msgs/msg/MultiArrayDimension'](
            label='rows', size=1, stride=3)], data_offset=0),
        data=np.array([1.5, -2.0, 3.25]))
    buf = io.BytesIO()
    writer = McapWriter(buf)
    writer.start(profile='ros2')
    for topic, type_name, msg in (('/joint_states', 'sensor_msgs/msg/JointState', joints),
                                  ('/desired_stiffness', bag_io.FLOAT64_MULTI_ARRAY, array)):
        data = bytes(store.serialize_cdr(msg, type_name, little_endian=False))
        assert data[:2] == b'\x00\x00'  # CDR_BE
        sid = writer.register_schema(type_name, 'ros2msg',
                                     bag_io.load_schema_text(type_name).encode())
        writer.add_message(writer.register_channel(topic, 'cdr', sid), log_time=len(topic),
                           data=data, publish_time=0)
    writer.finish()
    for fast in (True, False):
        got = {m.topic: m.message for m in bag_io.read_messages(
            io.BytesIO(buf.getvalue()), fast=fast, undecodable='keep')}
        js, arr = got['/joint_states'], got['/desired_stiffness']
        assert not isinstance(js, bag_io.UndecodableMessage), (fast, js)
        assert not isinstance(arr, bag_io.UndecodableMessage), (fast, arr)
        assert list(js.name) == ['j0', 'j1'] and list(js.position) == [0.25, -1.5]
        assert (js.header.stamp.sec, js.header.stamp.nanosec) == (7, 5)
        assert js.header.frame_id == 'palm'
        assert list(arr.data) == [1.5, -2.0, 3.25]
        assert [(d.label, d.size, d.stride) for d in arr.layout.dim] == [('rows', 1, 3)]


@pytest.mark.parametrize('statistics', [True, False])
def test_a_channel_without_messages_or_statistics_lists_with_count_0(statistics):
    """
    list_topics: a channel with no message counts 0, as every channel of a bag without statistics.

    mcap's reader is the reference for the counts the statistics give (a channel they leave
    out has none); without statistics the docstring's 0.
    """
    buf = io.BytesIO()
    writer = McapWriter(buf, use_statistics=statistics)
    writer.start(profile='ros2')
    name = bag_io.FLOAT64_MULTI_ARRAY
    sid = writer.register_schema(name, 'ros2msg', bag_io.load_schema_text(name).encode())
    busy = writer.register_channel('/desired_stiffness', 'cdr', sid)
    writer.register_channel('/desired_stiffness_weights', 'cdr', sid)  # no message
    for t in (1, 2):
        writer.add_message(busy, log_time=t, data=b'\x00\x01\x00\x00' + bytes(12),
                           publish_time=t)
    writer.finish()
    summary = make_reader(io.BytesIO(buf.getvalue())).get_summary()
    assert (summary.statistics is not None) == statistics
    expected = {c.topic: summary.statistics.channel_message_counts.get(cid, 0) if statistics
                else 0 for cid, c in summary.channels.items()}
    assert expected == {'/desired_stiffness': 2 if statistics else 0,
                        '/desired_stiffness_weights': 0}
    assert {i.topic: i.message_count for i in bag_io.list_topics(buf)} == expected
