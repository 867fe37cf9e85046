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
Bags as other recorders (or damage) leave them: the offline replay reads them as it should.

Each bag is the committed ``sphere_grasp`` inputs rewritten with mcap's own Writer: in
another file order, without a summary, with a schema that lacks its fields, with a second
channel of one topic, or with bytes of its summary changed. The replay of a bag the node's
own recorder would have written is the reference.
"""

import io
from pathlib import Path

import compliance_planner.bag_io as bag_io
from compliance_planner.cli import EXIT_BAD_INPUT, main
import compliance_planner.replay as replay
from mcap.reader import make_reader
from mcap.writer import IndexType, Writer
import pytest

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / 'test' / 'data'
PARAMS = ROOT / 'config' / 'allegro_right.yaml'


def _inputs(*, outputs=False):
    """Return (schema name -> text, [(topic, schema name, log time, publish time, CDR)])."""
    schemas, rows = {}, []
    with open(DATA / 'sphere_grasp.mcap', 'rb') as f:
        for schema, channel, m in make_reader(f).iter_messages(log_time_order=True):
            if outputs or channel.topic in bag_io.INPUT_TOPICS:
                schemas[schema.name] = schema.data
                rows.append((channel.topic, schema.name, m.log_time, m.publish_time, m.data))
    return schemas, rows


def _write(path, rows, schemas, *, summary=True, before=None, after=None):
    """Write rows with mcap's Writer; ``before(writer)`` and ``after(writer)`` add more."""
    with open(path, 'wb') as f:
        w = Writer(f, chunk_size=4096,  # many chunks: a cut keeps most of them
                   index_types=IndexType.ALL if summary else IndexType.NONE,
                   use_statistics=summary, use_summary_offsets=summary,
                   repeat_channels=summary, repeat_schemas=summary)
        w.start(profile='ros2', library='test')
        if before is not None:
            before(w)
        ids, channels = {}, {}
        for topic, name, log_time, publish_time, data in rows:
            if topic not in channels:
                if name not in ids:
                    ids[name] = w.register_schema(name, 'ros2msg', schemas[name])
                channels[topic] = w.register_channel(topic, 'cdr', ids[name])
            w.add_message(channels[topic], log_time=log_time, data=data,
                          publish_time=publish_time)
        if after is not None:
            after(w)
        w.finish()
    return path


def _replay(path):
    """Return the summary and OUT's messages, (topic, log time, CDR) in order."""
    summary, out = replay.replay_bytes(Path(path).read_bytes(), params_file=PARAMS)
    return summary, [(m.topic, m.log_time, bytes(m.data))
                     for m in bag_io.read_messages(io.BytesIO(out), decode=False)]


@pytest.mark.parametrize('summary', [True, False], ids=['summary', 'no_summary'])
def test_a_bag_written_topic_by_topic_replays_in_log_time_order(tmp_path, summary):
    """
    MCAP does not require time order in the file: the replay feeds log-time order.

    Before, a bag without a summary (a recorder that wrote none, a partial copy) was fed in
    file order: every joint state, then every contact, ... gave 0 plans instead of 61.
    """
    schemas, rows = _inputs()
    by_topic = sorted(rows, key=lambda r: sorted(bag_io.INPUT_TOPICS).index(r[0]))
    assert by_topic != rows
    in_order = sorted(by_topic, key=lambda r: r[2])  # (stable: its ties in its file order)
    reference, out_reference = _replay(_write(tmp_path / 'ref.mcap', in_order, schemas))
    path = _write(tmp_path / 'by_topic.mcap', by_topic, schemas, summary=summary)
    assert bag_io.closed_properly(path)
    got, out = _replay(path)
    assert reference.plans > 0
    assert (got.plans, got.messages_out, got.rejected) == (
        reference.plans, reference.messages_out, reference.rejected)
    assert out == out_reference
    cut = tmp_path / 'cut.mcap'  # a partial copy of it: the summary is gone
    cut.write_bytes(path.read_bytes()[:len(path.read_bytes()) * 95 // 100])
    partial, _ = _replay(cut)
    assert replay.CUT_SHORT in partial.notes
    assert partial.plans > 0


@pytest.mark.parametrize('text', [b'', b'float64[ data\n', b'int8 data\n'],
                         ids=['empty', 'does_not_parse', 'other_fields'])
def test_an_input_is_decoded_by_the_nodes_definition_whatever_the_schema_text(tmp_path, text):
    """
    The node decodes the bytes it receives by its own type; so does the offline replay.

    Before, an empty schema decoded every message to an object without fields (the replay
    died with ``AttributeError: 'Float64MultiArray' object has no attribute 'data'``), one
    that does not parse had its messages rejected, and the live node planned from them all.
    """
    schemas, rows = _inputs()
    reference, out_reference = _replay(_write(tmp_path / 'ref.mcap', rows, schemas))
    schemas = dict(schemas)
    schemas[bag_io.FLOAT64_MULTI_ARRAY] = text
    got, out = _replay(_write(tmp_path / 'schema.mcap', rows, schemas))
    assert reference.plans > 0
    assert (got.plans, got.rejected, got.skipped) == (reference.plans, reference.rejected, {})
    assert out == out_reference


def test_bytes_that_are_not_the_types_are_rejected_whatever_the_recorded_schema_reads(
        tmp_path, capsys):
    """
    Not the type's bytes, under a schema that reads anything: rejected as the node does.

    The node's reason (``message does not decode``), not an object without fields: before,
    the replay died with ``AttributeError``.
    """
    schemas, rows = _inputs()
    schemas = dict(schemas)
    schemas[bag_io.FLOAT64_MULTI_ARRAY] = b''
    rows = [r if r[0] != '/desired_stiffness' else r[:4] + (b'\x00\x01\x00\x00\xff',)
            for r in rows]
    desired = sum(1 for r in rows if r[0] == '/desired_stiffness')
    path = _write(tmp_path / 'empty_schema.mcap', rows, schemas)
    assert main(['replay', str(path), '--params', str(PARAMS), '--out',
                 str(tmp_path / 'out.mcap')]) == 0
    assert f'rejected:     {desired}' in capsys.readouterr().out
    diagnostics = [m.message for m in bag_io.read_messages(tmp_path / 'out.mcap',
                                                           topics=['/diagnostics'])]
    messages = [s.message for d in diagnostics for s in d.status]
    assert any('desired_stiffness: message does not decode' in m for m in messages), messages
    assert not any('recorded schema' in m for m in messages), messages  # the node's reason


@pytest.mark.parametrize('encapsulation', [b'\x00\x07', b'\x00\x06', b'\x00\x03'])
def test_an_input_in_another_encapsulation_than_plain_cdr_is_rejected_naming_it(
        tmp_path, encapsulation):
    """
    XCDR2 (``00 07``) or parameter-list CDR: rejected offline, naming the encapsulation.

    Before, mcap-ros2-support's reader, which looks only at the endianness bit, read the
    bytes as XCDR1: a true XCDR2 message (8-byte values aligned to 4) was rejected as "not
    little-endian plain CDR" and XCDR1 bytes under an XCDR2 header were planned, where the
    node (rclpy) reads them as XCDR2 (found by an audit of foreign bags). Big-endian CDR
    (``00 00``) replays as little-endian does.
    """
    schemas, rows = _inputs()
    desired = sum(1 for r in rows if r[0] == '/desired_stiffness')
    other = [r if r[0] != '/desired_stiffness' else r[:4] + (encapsulation + r[4][2:],)
             for r in rows]
    path = _write(tmp_path / 'xcdr2.mcap', other, schemas)
    summary, out = replay.replay_bytes(path.read_bytes(), params_file=PARAMS)
    assert summary.rejected == desired and summary.plans == 0
    messages = [s.message for m in bag_io.read_messages(io.BytesIO(out), topics=['/diagnostics'])
                for s in m.message.status]
    kind = f'0x{encapsulation[0] << 8 | encapsulation[1]:04x}'
    assert any(f'CDR encapsulation {kind}' in m for m in messages), messages


@pytest.mark.parametrize('text', [b'', b'int8 data\n'], ids=['empty', 'other_fields'])
def test_recorded_outputs_are_decoded_by_the_nodes_definitions_too(tmp_path, text):
    """The node's diagnostics under a schema text of another recorder still compare."""
    schemas, rows = _inputs(outputs=True)
    schemas = dict(schemas)
    schemas[bag_io.DIAGNOSTIC_ARRAY] = text
    summary, _ = _replay(_write(tmp_path / 'outputs.mcap', rows, schemas))
    assert summary.compared > 0 and not summary.mismatches, summary.mismatches
    assert summary.max_deviation <= 1e-9


def test_an_input_whose_callback_raises_is_rejected_as_the_nodes_guard_does(monkeypatch):
    """An unexpected error in the core: that input is rejected, the replay goes on."""
    import compliance_planner.node_logic as node_logic
    schemas, rows = _inputs()

    def fails(self, *args, **kwargs):
        raise RuntimeError('unexpected')
    monkeypatch.setattr(node_logic.PlannerCore, 'on_compliance_frame', fails, raising=True)
    summary, out = _replay(DATA / 'sphere_grasp.mcap')
    frames = sum(1 for r in rows if r[0] == '/compliance_frame')
    assert frames > 0 and summary.rejected == frames
    from rclpy.serialization import deserialize_message
    from diagnostic_msgs.msg import DiagnosticArray
    texts = [s.message for topic, _, data in out if topic == '/diagnostics'
             for s in deserialize_message(data, DiagnosticArray).status]
    assert any('compliance_frame' in t and 'unexpected' in t for t in texts), texts


def test_a_bag_whose_writer_computed_no_crcs_reads(tmp_path):
    """A summary CRC of 0 means none (mcap's Writer with enable_crcs=False, rosbags)."""
    schemas, rows = _inputs()
    path = tmp_path / 'no_crcs.mcap'
    with open(path, 'wb') as f:
        w = Writer(f, enable_crcs=False)
        w.start(profile='ros2', library='test')
        ids, channels = {}, {}
        for topic, name, log_time, publish_time, data in rows:
            if topic not in channels:
                ids.setdefault(name, w.register_schema(name, 'ros2msg', schemas[name]))
                channels[topic] = w.register_channel(topic, 'cdr', ids[name])
            w.add_message(channels[topic], log_time=log_time, data=data,
                          publish_time=publish_time)
        w.finish()
    data = path.read_bytes()
    assert data[-8 - 4:-8] == b'\x00' * 4  # the footer's summary CRC: none
    reference, out_reference = _replay(_write(tmp_path / 'ref.mcap', rows, schemas))
    got, out = _replay(path)
    assert (got.plans, out) == (reference.plans, out_reference)


def test_a_damaged_summary_is_a_clear_error(tmp_path, capsys):
    """
    The schemas and channels are read from the summary, which mcap's readers do not check.

    One bit of a schema text in the summary changed: exit 2 naming the summary (before, a
    traceback: that schema no longer gave its messages a ``data`` field).
    """
    data = bytearray((DATA / 'sphere_grasp.mcap').read_bytes())
    at = data.rindex(b'=' * 80)  # a schema's separator, in the summary (its last copy)
    data[at + 40] ^= 0x20
    path = tmp_path / 'damaged.mcap'
    path.write_bytes(bytes(data))
    with pytest.raises(bag_io.BagError, match='the summary section at byte .* does not '
                                              'match its CRC'):
        list(bag_io.read_messages(path))
    assert main(['replay', str(path), '--params', str(PARAMS)]) == EXIT_BAD_INPUT
    assert 'does not match its CRC' in capsys.readouterr().err
    # the undamaged bag reads, and so does one whose writer computed no summary CRC (0)
    assert list(bag_io.read_messages(DATA / 'sphere_grasp.mcap'))


@pytest.mark.parametrize('first', [True, False], ids=['json_first', 'json_last'])
def test_an_unreadable_second_channel_of_an_input_is_said_to_be_skipped(tmp_path, first):
    """
    /desired_stiffness on a CDR channel and on a JSON one: the JSON message is skipped, said.

    Before, the skip was said only when the JSON channel came last (the channels were kept
    by topic, the last one winning).
    """
    schemas, rows = _inputs()
    last = rows[-1][2]
    channel = []

    def register(w):
        schema = w.register_schema(bag_io.FLOAT64_MULTI_ARRAY, 'jsonschema', b'{}')
        channel.append(w.register_channel('/desired_stiffness', 'json', schema))

    def add(w):
        if not channel:
            register(w)
        w.add_message(channel[0], log_time=last, data=b'{"data": [1]}', publish_time=last)
    path = _write(tmp_path / 'mixed.mcap', rows, schemas,
                  before=register if first else None, after=add)
    with open(path, 'rb') as f:  # the channel order asked for
        kinds = [c.message_encoding for c in make_reader(f).get_summary().channels.values()
                 if c.topic == '/desired_stiffness']
    assert kinds == (['json', 'cdr'] if first else ['cdr', 'json'])
    summary, _ = _replay(path)
    assert summary.skipped.get('/desired_stiffness') == (bag_io.FLOAT64_MULTI_ARRAY, 1)
    assert 'json messages with jsonschema schema' in summary.skip_reasons['/desired_stiffness']
    assert summary.plans > 0


def test_an_unknown_chunk_compression_is_named(tmp_path, capsys):
    """A chunk compressed by a name MCAP does not define: said so, not 'does not match'."""
    data = bytearray((DATA / 'sphere_grasp.mcap').read_bytes())
    at = data.index(b'zstd')
    data[at:at + 4] = b'zstX'
    path = tmp_path / 'zstx.mcap'
    path.write_bytes(bytes(data))
    assert main(['replay', str(path), '--params', str(PARAMS)]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "is compressed with 'zstX', which MCAP does not define" in err, err


def test_a_rosbag2_metadata_whose_file_list_is_not_a_list_is_said_so(tmp_path):
    bag = tmp_path / 'bag'
    bag.mkdir()
    (bag / 'bag_0.mcap').write_bytes((DATA / 'sphere_grasp.mcap').read_bytes())
    (bag / 'metadata.yaml').write_text(
        'rosbag2_bagfile_information:\n  storage_identifier: mcap\n'
        '  relative_file_paths: bag_0.mcap\n')
    with pytest.raises(bag_io.BagError, match='relative_file_paths is a str, not a list'):
        bag_io.bag_files(bag)


def test_a_damaged_summary_in_a_split_bag_names_its_file(tmp_path, capsys):
    bag = tmp_path / 'bag'
    bag.mkdir()
    data = bytearray((DATA / 'sphere_grasp.mcap').read_bytes())
    (bag / 'bag_0.mcap').write_bytes(bytes(data))
    data[data.rindex(b'=' * 80) + 40] ^= 0x20
    (bag / 'bag_1.mcap').write_bytes(bytes(data))
    assert main(['replay', str(bag), '--params', str(PARAMS)]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert f'{bag / "bag_1.mcap"}: the summary section at byte' in err, err


def test_a_timer_callback_that_raises_is_noted_and_the_replay_goes_on(monkeypatch):
    """As the node's guard: logged (here: a note), and the other timers and inputs go on."""
    import compliance_planner.outputs as outputs
    reference, out_reference = _replay(DATA / 'sphere_grasp.mcap')
    assert any(topic.endswith('/markers') for topic, _, _ in out_reference)

    def fails(*args, **kwargs):
        raise RuntimeError('markers broke')
    monkeypatch.setattr(outputs, 'markers_message', fails)
    summary, out = _replay(DATA / 'sphere_grasp.mcap')
    assert (summary.plans, summary.rejected) == (reference.plans, reference.rejected)
    notes = [n for n in summary.notes if 'a timer callback of the node raised' in n]
    assert len(notes) == 1 and '_on_markers at log time' in notes[0], summary.notes
    assert "RuntimeError('markers broke')" in notes[0]
    assert not any(topic.endswith('/markers') for topic, _, _ in out)


def test_an_input_stamp_past_what_a_time_holds_stamps_the_outputs_at_its_end():
    """
    ``nanosec`` is a uint32 on the wire: sec 2**31 - 1 with nanosec 2**32 - 1 is legal bytes.

    The outputs stamped with it are stamped with the latest time a Time holds. Before, their
    sec was 2147483651: the replay died writing OUT (struct.error), and the node's rclpy
    messages would not serialize (field checks) or wrapped to 1901.
    """
    from compliance_planner import scenarios
    from compliance_planner.conversions import STAMP_MAX_NS
    # the last contacts before the periodic /diagnostics at 1 s: that array carries the stamp
    # (the event-driven ones after a plan are paced, DiagnosticsPace)
    sc = scenarios.build_scenario('sphere_grasp', PARAMS, duration_ms=1010)
    last = max(t for topic, t, _ in sc.messages
               if topic == '/contacts' and t < scenarios.T0_NS + 10 ** 9)
    msgs, changed = [], 0
    for topic, t, m in sc.messages:
        if topic == '/contacts' and t == last:
            m = dict(m, header={'stamp': {'sec': 2 ** 31 - 1, 'nanosec': 2 ** 32 - 1},
                                'frame_id': m['header']['frame_id']})
            changed += 1
        msgs.append((topic, t, m))
    assert changed == 1
    buf = io.BytesIO()
    scenarios.write_scenario(scenarios.Scenario('x', 'x', tuple(msgs)), buf)
    summary, out = replay.replay_bytes(buf.getvalue(), params_file=PARAMS)
    assert summary.plans > 0
    stamps = [m.message.header.stamp for m in bag_io.read_messages(
        io.BytesIO(out), topics=['/diagnostics'])]
    latest = max(s.sec * 10 ** 9 + s.nanosec for s in stamps)
    assert latest == STAMP_MAX_NS
    assert all(0 <= s.nanosec < 10 ** 9 and s.sec < 2 ** 31 for s in stamps)
