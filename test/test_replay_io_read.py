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
The replay's reader: ``read_messages(fast=True)`` reads the chunks itself, as mcap's reader.

The same messages in the same order as mcap's ``iter_messages(log_time_order=True)`` -- by
log time, ties by chunk then record -- for the committed bags and for bags whose messages
are out of order within and across chunks, with every compression; bags it does not read
with certainty (no chunk index) go to mcap's reader.
"""

import io
from pathlib import Path
import random

import compliance_planner.bag_io as bag_io
import compliance_planner.replay as replay
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
import pytest
from test_cdr import _plain  # a decoded message as nested dicts, floats as their bits

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / 'test' / 'data'
PARAMS = ROOT / 'config' / 'allegro_right.yaml'


def _rows(source, **kwargs):
    """Return the messages read as (topic, types, times, CDR bytes, decoded values)."""
    return [(m.topic, m.type_name, m.schema_name, m.log_time, m.publish_time, m.data,
             _plain(m.message)) for m in bag_io.read_messages(source, **kwargs)]


def _mcap_order(data: bytes):
    return [(c.topic, m.log_time, m.publish_time, m.sequence, m.data) for _, c, m in
            make_reader(io.BytesIO(data)).iter_messages(log_time_order=True)]


def _fast_order(data: bytes):
    stream = io.BytesIO(data)
    summary = bag_io._summary_or_none(stream)
    rows = bag_io._chunked_messages(stream, summary)
    return None if rows is None else [(summary.channels[c].topic, t, p, d)
                                      for t, c, p, d in rows]


@pytest.mark.parametrize('name', sorted(p.stem for p in DATA.glob('*.mcap')))
def test_fast_reader_reads_the_goldens_as_mcap(name):
    """Every committed bag: the same messages, order and decoded values as the slow path."""
    path = DATA / f'{name}.mcap'
    slow = _rows(path, fast=False)
    fast = _rows(path, fast=True)
    assert fast == slow  # decoded alike too, float bits included
    data = path.read_bytes()
    assert _fast_order(data) == [(t, lt, pt, d) for t, lt, pt, _, d in _mcap_order(data)]


def _shuffled_bag(compression: CompressionType, chunk_size: int, seed: int) -> bytes:
    """Return a bag with log times out of order in and across chunks, ties, three channels."""
    rng = random.Random(seed)
    out = io.BytesIO()
    writer = Writer(out, chunk_size=chunk_size, compression=compression)
    writer.start(profile='ros2', library='test')
    schema = writer.register_schema(bag_io.FLOAT64_MULTI_ARRAY, 'ros2msg',
                                    bag_io.load_schema_text(bag_io.FLOAT64_MULTI_ARRAY).encode())
    channels = [writer.register_channel(topic, 'cdr', schema) for topic in
                ('/desired_stiffness', '/desired_stiffness_weights', '/fingers/index/stiffness')]
    for k in range(400):
        t = rng.choice([rng.randrange(0, 50), 25, 100 + k // 4, rng.randrange(0, 400)])
        data = bag_io.cdr.encode(bag_io.FLOAT64_MULTI_ARRAY,
                                 bag_io.float64_multi_array([float(k)]))
        writer.add_message(rng.choice(channels), log_time=t, data=data,
                           publish_time=t + 1, sequence=k)
    writer.finish()
    return out.getvalue()


@pytest.mark.parametrize('compression', [CompressionType.ZSTD, CompressionType.LZ4,
                                         CompressionType.NONE])
@pytest.mark.parametrize('chunk_size', [64, 1000, 1024 * 1024])
def test_fast_reader_orders_as_mcap_out_of_order_bags(compression, chunk_size):
    """Out-of-order log times, ties across chunks: mcap's log-time order, tie for tie."""
    for seed in range(3):
        data = _shuffled_bag(compression, chunk_size, seed)
        expected = _mcap_order(data)
        in_file = [m.log_time for _, _, m in
                   make_reader(io.BytesIO(data)).iter_messages(log_time_order=False)]
        assert in_file != sorted(in_file)  # out of order in the file
        assert _fast_order(data) == [(t, lt, pt, d) for t, lt, pt, _, d in expected]
        slow, fast = _rows(io.BytesIO(data)), _rows(io.BytesIO(data), fast=True)
        assert fast == slow


def test_bags_without_chunk_indexes_go_to_mcaps_reader():
    """No chunks (or no summary): not read here; read_messages(fast=True) still reads them."""
    out = io.BytesIO()
    writer = Writer(out, use_chunking=False)
    writer.start(profile='ros2', library='test')
    schema = writer.register_schema(bag_io.FLOAT64_MULTI_ARRAY, 'ros2msg',
                                    bag_io.load_schema_text(bag_io.FLOAT64_MULTI_ARRAY).encode())
    channel = writer.register_channel('/desired_stiffness', 'cdr', schema)
    for t in (30, 10, 20):
        writer.add_message(channel, log_time=t, publish_time=t, sequence=0,
                           data=bag_io.cdr.encode(bag_io.FLOAT64_MULTI_ARRAY,
                                                  bag_io.float64_multi_array([float(t)])))
    writer.finish()
    data = out.getvalue()
    assert _fast_order(data) is None
    assert _rows(io.BytesIO(data), fast=True) == _rows(io.BytesIO(data))
    # a killed recorder: no summary at all
    buf = io.BytesIO()
    rec = bag_io.BagRecorder(buf, chunk_size=64, compression='none')
    for i in range(5):
        rec.write('/desired_stiffness', [float(i)] * 36, 1_000 + i)
    assert bag_io._summary_or_none(io.BytesIO(buf.getvalue())) is None
    values = [m.message.data[0] for m in bag_io.read_messages(buf, fast=True)]
    assert values == [float(i) for i in range(len(values))] and len(values) >= 4


def test_damaged_chunks_go_to_mcaps_reader():
    """A chunk record cut short: not read here, so mcap's reader has its say."""
    data = (DATA / 'nan_message.mcap').read_bytes()
    summary = bag_io._summary_or_none(io.BytesIO(data))
    index = summary.chunk_indexes[0]
    assert index.compression == 'zstd'
    # the chunk record: opcode, length, start and end time, uncompressed size, CRC, the
    # compression name (length-prefixed), then the length of the compressed records
    at = index.chunk_start_offset + 9 + 28 + 4 + len('zstd')
    assert int.from_bytes(data[at:at + 8], 'little') == index.compressed_size
    for length in (2 ** 40, index.compressed_size - 1):  # past the file; a cut zstd frame
        damaged = bytearray(data)
        damaged[at:at + 8] = length.to_bytes(8, 'little')
        assert _fast_order(bytes(damaged)) is None


def test_read_inputs_keeps_the_collector_state():
    """Reading pauses the cyclic garbage collector and restores it, on or off."""
    import gc
    assert gc.isenabled()
    summary, inputs, _ = replay.read_inputs(DATA / 'nan_message.mcap')
    assert gc.isenabled() and inputs
    gc.disable()
    try:
        replay.read_inputs(DATA / 'nan_message.mcap')
        assert not gc.isenabled()
    finally:
        gc.enable()


def test_replay_frees_fed_inputs_but_keeps_its_results():
    """The offline replay lets fed inputs go: its counts are those of feeding a kept list."""
    summary = replay.replay_offline(DATA / 'stale_gap.mcap', None, params_file=PARAMS)
    _, inputs, _ = replay.read_inputs(DATA / 'stale_gap.mcap')
    node = replay.OfflineNode(PARAMS)
    produced = node.run(inputs)
    assert summary.messages_in == len(inputs) and all(m is not None for m in inputs)
    assert summary.messages_out == len(produced) == summary.compared > 0
    assert (summary.plans, summary.rejected, summary.infeasible) == (
        node.core.plan_count, node.core.rejected_count, node.core.infeasible_count)
    assert summary.bag_duration_s == (inputs[-1].log_time - inputs[0].log_time) / 1e9
