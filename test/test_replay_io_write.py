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
bag_io's MCAP writer and the replay's OUT.mcap, byte for byte against mcap-ros2-support.

The reference is mcap-ros2-support's ``Writer`` (over mcap's ``Writer``) doing what the
recorder did before it had a writer of its own: a schema registered at the first message of
its type, a channel at the first message of its topic, CDR bytes added as they are, every
other message encoded by mcap-ros2-support's encoder. Same records, chunks, indexes,
statistics and summary: the same bytes, for every compression and for chunks small enough
that registrations and chunk ends fall anywhere.
"""

import io
from pathlib import Path
from types import SimpleNamespace

import compliance_planner.bag_io as bag_io
import compliance_planner.cdr as cdr
import compliance_planner.outputs as outputs
import compliance_planner.replay as replay
from mcap.reader import make_reader
from mcap.writer import CompressionType
from mcap_ros2.writer import Writer as Ros2Writer
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / 'test' / 'data'
PARAMS = ROOT / 'config' / 'allegro_right.yaml'
FINGERS = ('index', 'thumb')
KINDS = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
         'none': CompressionType.NONE}


def _general_form(type_name, msg):
    """Return what mcap-ros2-support's encoder is given for a message (bag_io's conversion)."""
    if type(msg) is cdr.SerializedArray:
        msg = {'layout': {'dim': [{'label': d.label, 'size': d.size, 'stride': d.stride}
                                  for d in msg.layout.dim],
                          'data_offset': msg.layout.data_offset},
               'data': list(msg.data)}
    if type_name == bag_io.FLOAT64_MULTI_ARRAY and isinstance(msg, (np.ndarray, list, tuple)):
        msg = bag_io.float64_multi_array(msg)
    return bag_io._plain(msg)


def _reference(items, *, compression='zstd', chunk_size=1024 * 1024, metadata=None,
               topic_types=None) -> bytes:
    """Write (topic, message, log time) with mcap-ros2-support's writer, the general way."""
    out = io.BytesIO()
    writer = Ros2Writer(out, chunk_size=chunk_size, compression=KINDS[compression])
    if metadata:
        writer.add_metadata('compliance_planner', dict(metadata))
    schemas, channels, sequence = {}, {}, {}
    for topic, msg, t in items:
        type_name = (topic_types or {}).get(topic) or bag_io.known_topic_type(topic)
        if type_name not in schemas:
            schemas[type_name] = writer.register_msgdef(type_name,
                                                        bag_io.load_schema_text(type_name))
        schema = schemas[type_name]
        seq = sequence.get(topic, 0)
        sequence[topic] = seq + 1
        if isinstance(msg, bytes):
            if topic not in channels:
                channels[topic] = writer._writer.register_channel(topic, 'cdr', schema.id)
                writer._channel_ids[topic] = channels[topic]
            writer._writer.add_message(channels[topic], log_time=t, publish_time=t,
                                       sequence=seq, data=msg)
        else:
            writer.write_message(topic, schema, _general_form(type_name, msg), log_time=t,
                                 publish_time=t, sequence=seq)
            channels[topic] = writer._channel_ids[topic]
    writer.finish()
    return out.getvalue()


def _ours(items, *, many=False, **kwargs) -> bytes:
    out = io.BytesIO()
    types = kwargs.pop('topic_types', None)
    with bag_io.BagRecorder(out, **kwargs) as rec:
        for topic, type_name in (types or {}).items():
            rec.register(topic, type_name)
        if many:
            rec.write_many([(topic, t, msg) for topic, msg, t in items])
        else:
            for topic, msg, t in items:
                rec.write(topic, msg, t)
        assert rec.message_count == len(items)
    return out.getvalue()


def _marker(ns, i):
    m = outputs.plain_kit().marker()
    m.header.frame_id, m.ns, m.id, m.type = 'palm', ns, i, 2
    m.pose.position.x, m.scale.x, m.color.a = 0.01 * i, 0.002, 0.5
    return outputs.PlainMessage(markers=[m, m])


def _sample_items():
    """Every topic, in every form the recorder takes, over a few log times (ties too)."""
    kit = outputs.plain_kit()
    js = {'header': {'stamp': {'sec': 1, 'nanosec': 5}, 'frame_id': ''},
          'name': ['j0', 'j1'], 'position': np.array([0.1, -0.2]), 'velocity': [],
          'effort': []}  # (no fast JointState encoder: the general path)
    template = outputs.matrix_message(kit, 3, 3, row_label='x,y,z', col_label='x,y,z')
    encoder = outputs.Float64ArrayEncoder(template, 9, outputs.plain_serialize)
    diag = kit.diagnostic_array()
    diag.status = [kit.diagnostic_status()]
    diag.status[0].name, diag.status[0].values = 'planner', [kit.key_value(key='k', value='v')]
    items = []
    for k in range(40):
        t = 1_000 + 10 * (k // 3)
        items.append(('/joint_states', dict(js, position=np.array([0.1 * k, -0.2])), t))
        items.append((f'/fingers/{FINGERS[k % 2]}/stiffness',
                      encoder.message(np.arange(9.0) + k), t))
        items.append((f'/fingers/{FINGERS[k % 2]}/joint_stiffness', np.eye(4) * k, t))
        items.append(('/fingers/index/joint_damping_diagonal',
                      cdr.encode(cdr.FLOAT64_MULTI_ARRAY,
                                 bag_io.float64_multi_array([0.5, k])), t + 1))
        if k % 7 == 0:
            items.append(('/diagnostics', diag, t + 2))
            items.append(('/compliance_planner/markers', _marker('achieved', k), t + 2))
            items.append(('/compliance_planner/markers',  # not the node's: general path
                          {'markers': [{'ns': 'springs', 'points': [{'x': 1.0}]}]}, t + 2))
            items.append(('/other_stiffness', [float(k)], t + 3))
        if k % 11 == 0:
            items.append(('/contacts', SimpleNamespace(
                header=SimpleNamespace(stamp=SimpleNamespace(sec=1, nanosec=0),
                                       frame_id='palm'),
                poses=[SimpleNamespace(position=SimpleNamespace(x=0.01, y=0.02, z=k),
                                       orientation=SimpleNamespace(x=0.0, y=0.0, z=0.0,
                                                                   w=1.0))]), t))
    return items


EXTRA = {'/other_stiffness': 'std_msgs/msg/Float64MultiArray'}


@pytest.mark.parametrize('compression', ['zstd', 'lz4', 'none'])
@pytest.mark.parametrize('chunk_size', [1024 * 1024, 700, 1])
def test_recorder_writes_mcap_ros2s_bytes(compression, chunk_size):
    """The recorder's file is mcap-ros2-support's, byte for byte; write_many is write's."""
    items = _sample_items()
    kwargs = {'compression': compression, 'chunk_size': chunk_size,
              'metadata': {'scenario': 'unit', 'x': 'ÿ'}, 'topic_types': EXTRA}
    expected = _reference(items, **kwargs)
    assert _ours(items, **kwargs) == expected
    assert _ours(items, many=True, **kwargs) == expected


def test_recorder_without_messages_or_metadata():
    """An empty recording is mcap-ros2-support's empty file too."""
    assert _ours([]) == _reference([])
    assert _ours([], compression='none', metadata={'a': 'b'}) == _reference(
        [], compression='none', metadata={'a': 'b'})


def test_write_many_keeps_sequences_and_counts_with_write():
    """Interleaved write and write_many: one sequence per topic, one message count."""
    items = _sample_items()
    half = len(items) // 2
    out = io.BytesIO()
    with bag_io.BagRecorder(out, topic_types=EXTRA) as rec:
        for topic, msg, t in items[:half // 2]:
            rec.write(topic, msg, t)
        rec.write_many([(topic, t, msg) for topic, msg, t in items[half // 2:half]])
        for topic, msg, t in items[half:]:
            rec.write(topic, msg, t)
        assert rec.message_count == len(items)
    assert out.getvalue() == _reference(items, topic_types=EXTRA)
    seqs = {}
    for _, channel, m in make_reader(io.BytesIO(out.getvalue())).iter_messages(
            log_time_order=False):
        assert m.sequence == seqs.get(channel.topic, 0)
        seqs[channel.topic] = m.sequence + 1


def test_write_many_errors_as_write():
    """An unknown topic is a BagError after the messages before it; after close too."""
    rec = bag_io.BagRecorder(io.BytesIO())
    with pytest.raises(bag_io.BagError, match='unknown topic'):
        rec.write_many([('/fingers/index/stiffness', 1, [1.0]), ('/tf', 2, b'')])
    assert rec.message_count == 1
    rec.close()
    with pytest.raises(bag_io.BagError, match='after close'):
        rec.write_many([])


def test_write_out_orders_inputs_first_at_equal_times():
    """write_out: log-time order; at a tie the inputs, then the outputs, each in order."""
    raw = cdr.encode(cdr.FLOAT64_MULTI_ARRAY, bag_io.float64_multi_array([1.0]))
    inputs = [SimpleNamespace(topic='/desired_stiffness', log_time=t, data=raw)
              for t in (5, 10, 10, 20)]
    produced = [('/compliance_planner/achieved_stiffness', t, raw) for t in (0, 10, 10, 15, 20)]
    out = io.BytesIO()
    replay.write_out(out, inputs, produced, node_name=bag_io.NODE_NAME, metadata={})
    got = [(c.topic, m.log_time) for _, c, m in
           make_reader(io.BytesIO(out.getvalue())).iter_messages(log_time_order=False)]
    merged = [(m.log_time, 0, i, m.topic) for i, m in enumerate(inputs)]
    merged += [(t, 1, i, topic) for i, (topic, t, _) in enumerate(produced)]
    assert got == [(topic, t) for t, _, _, topic in sorted(merged)]
    out = io.BytesIO()  # copy_inputs=False writes the outputs only
    replay.write_out(out, inputs, produced, node_name=bag_io.NODE_NAME, metadata={},
                     copy_inputs=False)
    assert [m.log_time for m in bag_io.read_messages(out)] == [0, 10, 10, 15, 20]


@pytest.mark.parametrize('name', ['nan_message', 'contact_loss'])
def test_replay_out_is_what_mcap_ros2_writes(name, tmp_path):
    """OUT.mcap of an offline replay: mcap-ros2-support's bytes for the same messages."""
    path = tmp_path / 'out.mcap'
    node = replay.OfflineNode(PARAMS)
    summary = replay.replay_offline(DATA / f'{name}.mcap', path, params_file=PARAMS)
    _, inputs, _ = replay.read_inputs(DATA / f'{name}.mcap')
    produced = node.run(inputs)
    assert len(produced) == summary.messages_out
    assert any(type(msg) is cdr.SerializedArray for _, _, msg in produced)
    merged = [(m.log_time, 0, i, m.topic, m.data) for i, m in enumerate(inputs)]
    merged += [(t, 1, i, topic, msg) for i, (topic, t, msg) in enumerate(produced)]
    merged.sort(key=lambda x: x[:3])
    expected = _reference([(topic, msg, t) for t, _, _, topic, msg in merged],
                          metadata={'replay': 'offline', 'params': PARAMS.name})
    assert path.read_bytes() == expected
    assert summary.read_time_s > 0 and summary.write_time_s > 0
    assert 'read_time_s' not in summary.to_dict()


def test_replay_out_reads_with_rosbags(tmp_path):
    """The rosbags reader (independent of mcap) reads OUT.mcap: every topic, the values."""
    highlevel = pytest.importorskip('rosbags.highlevel')
    path = tmp_path / 'out.mcap'
    summary = replay.replay_offline(DATA / 'sphere_grasp.mcap', path, params_file=PARAMS)
    produced = {m.topic: m.message for m in bag_io.read_messages(path)}
    counts = {}
    with highlevel.AnyReader([path]) as reader:
        for conn, _, raw in reader.messages(connections=reader.connections):
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            last = reader.deserialize(raw, conn.msgtype)
            if conn.topic == '/fingers/index/stiffness':
                stiffness = last
    assert sum(counts.values()) == summary.messages_out + summary.messages_in
    assert set(counts) == {i.topic for i in bag_io.list_topics(path)}
    np.testing.assert_array_equal(stiffness.data,
                                  np.asarray(produced['/fingers/index/stiffness'].data))
