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
MCAP bags of the planner's topics: schemas, a recorder and a reader (no rclpy).

Messages are CDR-serialized (``message_encoding`` ``cdr``) with ``ros2msg`` schemas, the
profile ``ros2``, as ``ros2 bag record -s mcap`` writes them, so the files open in Foxglove and
read with ``mcap-ros2-support`` and with ``rosbags``.

Schemas
-------
The schema of every type the node reads or writes is committed under ``msg_schemas/`` as
``<pkg>__msg__<Type>.msg``: the type's ``.msg`` text followed by the text of each dependency,
each preceded by a line of 80 ``=`` and ``MSG: <pkg>/<Type>``, in the order rosbag2's
``rosbag2_storage_mcap`` builds them (dependencies sorted by name, depth first, each once).
:func:`build_schema_text` rebuilds that text from the installed interface files;
``python -m compliance_planner.bag_io write-schemas msg_schemas`` rewrites the folder.

Topics
------
Inputs under the names a hand stack publishes by default (:data:`INPUT_TOPICS`); outputs
under the node's resolved names (:func:`output_topics`), the private ones recorded as
``/<node>/<name>``, e.g. ``/compliance_planner/achieved_stiffness``.
"""

import argparse
import contextlib
from dataclasses import dataclass
from io import BufferedWriter, BytesIO, RawIOBase, StringIO
from operator import itemgetter
import os
from pathlib import Path
import re
import stat
import struct
import sys
import time
from types import SimpleNamespace
from typing import Any, BinaryIO, Callable, Iterable, Iterator, Mapping, Sequence
import zlib

import compliance_planner.cdr as cdr
from compliance_planner.errors import CompliancePlannerError, InputError
from compliance_planner.share import share_directories
from mcap.data_stream import ReadDataStream, RecordBuilder
from mcap.exceptions import McapError, UnsupportedCompressionError
from mcap.opcode import Opcode
from mcap.reader import make_reader, NonSeekingReader
from mcap.records import (
    Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, McapRecord, Metadata, MetadataIndex,
    Schema, Statistics, SummaryOffset,
)
from mcap.stream_reader import StreamReader
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import LIBRARY_IDENTIFIER as MCAP_LIBRARY_IDENTIFIER
import mcap_ros2
from mcap_ros2.decoder import DecoderFactory
from mcap_ros2.writer import McapROS2WriteError
import numpy as np

JOINT_STATE = cdr.JOINT_STATE
POSE_ARRAY = cdr.POSE_ARRAY
POSE_STAMPED = cdr.POSE_STAMPED
FLOAT64_MULTI_ARRAY = cdr.FLOAT64_MULTI_ARRAY
DIAGNOSTIC_ARRAY = cdr.DIAGNOSTIC_ARRAY
MARKER_ARRAY = cdr.MARKER_ARRAY

CLOCK = 'rosgraph_msgs/msg/Clock'
PARAMETER_EVENT = 'rcl_interfaces/msg/ParameterEvent'
LOG = 'rcl_interfaces/msg/Log'

#: The message types of the node's topics, which its recording holds.
RECORDED_TYPES = (JOINT_STATE, POSE_ARRAY, POSE_STAMPED, FLOAT64_MULTI_ARRAY, DIAGNOSTIC_ARRAY,
                  MARKER_ARRAY)

#: Every message type the node reads or writes: its topics', ``/clock``'s (read by rclpy's
#: time source with ``use_sim_time``) and those of the topics every rclpy node publishes,
#: ``/parameter_events`` and ``/rosout`` (not recorded by the node); each has a schema in
#: ``msg_schemas/``.
SCHEMA_TYPES = RECORDED_TYPES + (CLOCK, PARAMETER_EVENT, LOG)

#: The node's inputs, under the default names of a hand stack, and their types.
INPUT_TOPICS = {
    '/joint_states': JOINT_STATE,
    '/contacts': POSE_ARRAY,
    '/compliance_frame': POSE_STAMPED,
    '/desired_stiffness': FLOAT64_MULTI_ARRAY,
    '/desired_stiffness_weights': FLOAT64_MULTI_ARRAY,
}

#: The node's default name (its private topics are recorded under ``/<node>/...``).
NODE_NAME = 'compliance_planner'

#: Per-finger outputs: ``/fingers/<finger>/<name>``, all std_msgs/msg/Float64MultiArray
#: (``outputs.FINGER_OUTPUTS``; repeated here to keep this module light).
FINGER_OUTPUTS = ('stiffness', 'joint_stiffness', 'joint_stiffness_diagonal')
#: Per-finger damping outputs, published after every finger's stiffness outputs
#: (``outputs.DAMPING_OUTPUTS``).
DAMPING_OUTPUTS = ('damping', 'joint_damping', 'joint_damping_diagonal')

_FINGER_TOPIC = re.compile(r'^/fingers/([A-Za-z0-9_]+)/('
                           + '|'.join(FINGER_OUTPUTS + DAMPING_OUTPUTS) + r')$')
_TYPE_NAME = re.compile(r'^([A-Za-z][A-Za-z0-9_]*)/(?:msg/)?([A-Za-z][A-Za-z0-9_]*)$')
_MSG_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_PRIMITIVES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16', 'int32',
    'uint32', 'int64', 'uint64', 'string'))
_SEPARATOR = '=' * 80

#: Where the committed schemas live in a source tree (``write-schemas``' default).
_SOURCE_SCHEMA_DIR = Path(__file__).resolve().parent.parent / 'msg_schemas'


def _schema_dirs() -> list[Path]:
    """Return the folders of the committed schemas: the source tree's, else installed."""
    return [d / 'msg_schemas' for d in share_directories()] or [_SOURCE_SCHEMA_DIR]


class BagError(CompliancePlannerError):
    """Raised when a bag cannot be written or read as the planner's topics."""


def output_topics(finger_names: Iterable[str], *,
                  node_name: str = NODE_NAME) -> dict[str, str]:
    """
    Return the topics the node publishes, under their resolved names, with their types.

    The finger stiffness and damping topics, ``~/achieved_stiffness``, ``/diagnostics`` and
    ``~/markers``; not the adapters' topics (``output.adapter``).

    :param finger_names: the hand's fingers (parameter ``hand.finger_names``).
    :param node_name: the node's name, for its private topics (``~/achieved_stiffness``).
    :return: topic name -> type name (``pkg/msg/Type``).
    """
    topics = {}
    for finger in finger_names:
        for name in FINGER_OUTPUTS + DAMPING_OUTPUTS:
            topics[f'/fingers/{finger}/{name}'] = FLOAT64_MULTI_ARRAY
    topics[f'/{node_name}/achieved_stiffness'] = FLOAT64_MULTI_ARRAY
    topics['/diagnostics'] = DIAGNOSTIC_ARRAY
    topics[f'/{node_name}/markers'] = MARKER_ARRAY
    return topics


def known_topic_type(topic: str, *, node_name: str = NODE_NAME) -> str | None:
    """
    Return the type of one of the node's topics, or None if the name is not one of them.

    :param topic: absolute topic name.
    :param node_name: the node's name, for its private topics.
    """
    if topic in INPUT_TOPICS:
        return INPUT_TOPICS[topic]
    if _FINGER_TOPIC.match(topic):
        return FLOAT64_MULTI_ARRAY
    return output_topics((), node_name=node_name).get(topic)


def normalize_type_name(name: str) -> str:
    """
    Return a message type name as ``pkg/msg/Type``; ``pkg/Type`` is accepted too.

    :param name: ``pkg/msg/Type`` or ``pkg/Type``.
    :raises InputError: for any other form.
    """
    match = _TYPE_NAME.match(name.strip())
    if not match:
        raise InputError('message type', f"expected 'pkg/msg/Type' or 'pkg/Type', got {name!r}")
    return f'{match.group(1)}/msg/{match.group(2)}'


def schema_file_name(type_name: str) -> str:
    """Return the file name of a type's schema in ``msg_schemas/``: ``pkg__msg__Type.msg``."""
    return normalize_type_name(type_name).replace('/', '__') + '.msg'


def default_share_dirs() -> list[Path]:
    """Return the ``share`` folders searched for interface files: AMENT_PREFIX_PATH, sys.prefix."""
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    return [Path(p) / 'share' for p in prefixes]


def _read_msg_file(type_name: str, share_dirs: Sequence[Path]) -> str:
    pkg, _, msg = normalize_type_name(type_name).split('/')
    for share in share_dirs:
        path = Path(share) / pkg / 'msg' / f'{msg}.msg'
        if path.is_file():
            return path.read_text()
    raise BagError(f'no interface file for {type_name} under '
                   + ', '.join(str(s) for s in share_dirs))


def _msg_dependencies(text: str, package: str) -> list[str]:
    """Return the non-primitive field types of a .msg text as sorted ``pkg/Type`` names."""
    deps = set()
    for match in _MSG_FIELD_TYPE.finditer(text):
        field_type = match.group(1)
        if field_type in _PRIMITIVES:
            continue
        deps.add(field_type if '/' in field_type else f'{package}/{field_type}')
    return sorted(deps)


def build_schema_text(type_name: str, share_dirs: Sequence[Path] | None = None) -> str:
    """
    Concatenate a type's ``.msg`` text with its dependencies, as rosbag2 does for MCAP.

    :param type_name: ``pkg/msg/Type`` or ``pkg/Type``.
    :param share_dirs: folders holding ``<pkg>/msg/<Type>.msg``; default
        :func:`default_share_dirs`.
    :return: the ``ros2msg`` schema text.
    :raises BagError: if an interface file is missing.
    """
    share_dirs = default_share_dirs() if share_dirs is None else list(share_dirs)
    seen = set()

    def append(name: str) -> str:
        text = _read_msg_file(name, share_dirs)
        out = text
        for dep in _msg_dependencies(text, name.split('/')[0]):
            if dep not in seen:
                seen.add(dep)
                out += f'\n{_SEPARATOR}\nMSG: {dep}\n' + append(dep)
        return out

    return append(normalize_type_name(type_name))


def write_schema_files(out_dir: str | Path,
                       share_dirs: Sequence[Path] | None = None) -> list[Path]:
    """
    Write the schema of every type in :data:`SCHEMA_TYPES` to ``out_dir``.

    :return: the files written.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for type_name in SCHEMA_TYPES:
        path = out_dir / schema_file_name(type_name)
        path.write_text(build_schema_text(type_name, share_dirs))
        written.append(path)
    return written


_schema_cache: dict[str, str] = {}


def load_schema_text(type_name: str) -> str:
    """
    Return the committed schema text of a type (from ``msg_schemas/``).

    :raises BagError: if the type has no committed schema.
    """
    type_name = normalize_type_name(type_name)
    if type_name not in _schema_cache:
        folders = _schema_dirs()
        for folder in folders:
            path = folder / schema_file_name(type_name)
            if path.is_file():
                _schema_cache[type_name] = path.read_text()
                break
        else:
            raise BagError(f'no schema for {type_name} in ' + ', '.join(map(str, folders)))
    return _schema_cache[type_name]


def to_nanoseconds(stamp: Any) -> int:
    """
    Return a time as integer nanoseconds.

    :param stamp: int ns; float s; or an object with ``sec`` and ``nanosec`` (a
        builtin_interfaces Time or an rclpy Time's ``to_msg()``); or an object with
        ``nanoseconds`` (rclpy Time).
    """
    if isinstance(stamp, (int, np.integer)):
        return int(stamp)
    if isinstance(stamp, (float, np.floating)):
        return int(round(float(stamp) * 1e9))
    if hasattr(stamp, 'nanoseconds'):
        return int(stamp.nanoseconds)
    if hasattr(stamp, 'sec') and hasattr(stamp, 'nanosec'):
        return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
    raise InputError('stamp', f'expected ns, s or a Time, got {type(stamp).__name__}')


def _plain(value: Any) -> Any:
    """
    Convert a message to what mcap-ros2-support's encoder takes, recursively.

    numpy arrays and scalars become lists and Python numbers; generated (rclpy) messages
    become dicts, their ``byte`` fields (``bytes`` of length 1 in rclpy) ints.
    """
    fields = getattr(value, 'get_fields_and_field_types', None)
    if fields is not None:
        out = {}
        for name, kind in fields().items():
            item = getattr(value, name)
            if kind == 'octet':
                item = item[0] if isinstance(item, (bytes, bytearray)) else int(item)
            elif kind.startswith('sequence<octet') or kind.startswith('octet['):
                item = b''.join(item) if isinstance(item, list) else bytes(item)
            out[name] = _plain(item)
        return out
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    if isinstance(value, list):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, SimpleNamespace):
        return {k: _plain(v) for k, v in vars(value).items()}
    return value


def float64_multi_array(values: Any, *, rows: int | None = None) -> dict:
    """
    Return a std_msgs/Float64MultiArray as a dict for the encoder.

    :param values: the data, any shape; flattened row-major.
    :param rows: if given, a 2-D layout (``rows`` x ``size / rows``) is written, labelled
        ``rows`` and ``cols``; otherwise the layout is empty.
    """
    data = np.asarray(values, dtype=float).reshape(-1)
    dims = []
    if rows:
        cols = data.size // rows
        dims = [{'label': 'rows', 'size': rows, 'stride': data.size},
                {'label': 'cols', 'size': cols, 'stride': cols}]
    return {'layout': {'dim': dims, 'data_offset': 0}, 'data': data.tolist()}


# --- writing -------------------------------------------------------------------------------

_COMPRESSIONS = ('zstd', 'lz4', 'none')

_MAGIC = b'\x89MCAP0\r\n'
#: A Message record up to its data: opcode, record length, channel, sequence, log and publish
#: time.
_MESSAGE = struct.Struct('<BQHIQQ')
_MESSAGE_HEADER_SIZE = _MESSAGE.size
#: A MessageIndex record up to its entries: opcode, record length, channel, entries' length.
_MESSAGE_INDEX = struct.Struct('<BQHI')
_FOOTER_CRC_HEAD = struct.Struct('<BQQQ')
#: What the Header record names as the writer: mcap-ros2-support's writer, as before.
LIBRARY = f'{MCAP_LIBRARY_IDENTIFIER} mcap-ros2-support/{mcap_ros2.__version__}'


def _record_bytes(record: McapRecord) -> bytes:
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()


def _compressor(kind: str) -> tuple[str, Callable[[bytes], bytes] | None]:
    """Return (the chunks' compression name, the compressor) for zstd, lz4 or none."""
    if kind == 'zstd':
        try:
            import zstandard
        except ImportError:
            raise UnsupportedCompressionError('zstandard') from None
        return 'zstd', zstandard.compress
    if kind == 'lz4':
        try:
            import lz4.frame
        except ImportError:
            raise UnsupportedCompressionError('lz4') from None
        return 'lz4', lz4.frame.compress
    return '', None


class _McapWriter:
    """
    A chunked MCAP writer: the bytes ``mcap.writer.Writer`` writes as mcap-ros2-support uses it.

    The same records in the same order -- chunks of ``chunk_size`` (compressed per chunk),
    schemas and channels in the chunk where they are registered, message indexes after each
    chunk, metadata records; then a summary that repeats the schemas and channels, with the
    statistics, the chunk and metadata indexes and the summary offsets; chunk and summary
    CRCs, no data section CRC -- built by mcap's own record classes, except the Message and
    MessageIndex records, which are packed here with one ``struct`` call each: the per-message
    cost of mcap's writer (a Message object, six small writes, statistics) was most of the
    time a replay spent writing. test/test_replay_io_write.py checks the bytes against
    mcap-ros2-support's writer.
    """

    def __init__(self, stream: BinaryIO, *, chunk_size: int, compression: str) -> None:
        """Take the output stream (not closed by :meth:`finish`) and the chunk settings."""
        if isinstance(stream, RawIOBase):
            stream = BufferedWriter(stream)
        self._stream = stream
        self._chunk_size = chunk_size
        self._compression, self._compress = _compressor(compression)
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._counts: dict[int, int] = {}  # channel -> messages, in order of first message
        self._message_count = 0
        self._start_time = 0
        self._end_time = 0
        self._chunk_count = 0
        self._metadata_count = 0
        # the chunk being built: its records, their size, channel -> [log time, offset, ...]
        self._parts: list[bytes] = []
        self._size = 0
        self._indexes: dict[int, list[int]] = {}
        self._chunk_messages = 0
        self._chunk_start = 0
        self._chunk_end = 0

    def start(self, profile: str, library: str) -> None:
        """Write the magic and the Header record."""
        self._stream.write(_MAGIC)
        self._stream.write(_record_bytes(Header(profile, library)))

    def _add_record(self, record: McapRecord) -> None:
        raw = _record_bytes(record)
        self._parts.append(raw)
        self._size += len(raw)
        if self._size > self._chunk_size:
            self._finalize_chunk()

    def register_schema(self, name: str, encoding: str, data: bytes) -> Schema:
        """Add a Schema record to the chunk; return the schema (its id counts from 1)."""
        schema = Schema(id=len(self._schemas) + 1, data=data, encoding=encoding, name=name)
        self._schemas.append(schema)
        self._add_record(schema)
        return schema

    def register_channel(self, topic: str, message_encoding: str, schema_id: int) -> int:
        """Add a Channel record (no metadata) to the chunk; return its id (from 1)."""
        channel = Channel(id=len(self._channels) + 1, topic=topic,
                          message_encoding=message_encoding, schema_id=schema_id, metadata={})
        self._channels.append(channel)
        self._add_record(channel)
        return channel.id

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Write a Metadata record (outside any chunk) and index it."""
        offset = self._stream.tell()
        self._metadata_count += 1
        raw = _record_bytes(Metadata(name=name, metadata=dict(data)))
        self._stream.write(raw)
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=len(raw), name=name))

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int) -> None:
        """Add a Message record to the chunk; finish the chunk once it exceeds chunk_size."""
        if type(data) is not bytes:
            data = bytes(data)  # the record keeps it until the chunk is written
        size = len(data)
        head = _MESSAGE.pack(Opcode.MESSAGE, 22 + size, channel_id, sequence, log_time,
                             publish_time)
        if self._message_count == 0 or log_time < self._start_time:
            self._start_time = log_time
        if log_time > self._end_time:
            self._end_time = log_time
        self._counts[channel_id] = self._counts.get(channel_id, 0) + 1
        self._message_count += 1
        if self._chunk_messages == 0 or log_time < self._chunk_start:
            self._chunk_start = log_time
        if log_time > self._chunk_end:
            self._chunk_end = log_time
        index = self._indexes.get(channel_id)
        if index is None:
            index = self._indexes[channel_id] = []
        index.append(log_time)
        index.append(self._size)
        self._chunk_messages += 1
        self._parts.append(head)
        self._parts.append(data)
        self._size += _MESSAGE_HEADER_SIZE + size
        if self._size > self._chunk_size:
            self._finalize_chunk()

    def _finalize_chunk(self) -> None:
        if self._chunk_messages == 0:
            return  # (schemas and channels stay for the next chunk, as mcap's writer does)
        self._chunk_count += 1
        chunk_data = b''.join(self._parts)
        compressed = self._compress(chunk_data) if self._compress is not None else chunk_data
        chunk = Chunk(compression=self._compression, data=compressed,
                      message_start_time=self._chunk_start, message_end_time=self._chunk_end,
                      uncompressed_crc=zlib.crc32(chunk_data),
                      uncompressed_size=len(chunk_data))
        stream = self._stream
        chunk_start_offset = stream.tell()
        raw = _record_bytes(chunk)
        stream.write(raw)
        offsets = {}
        indexes = []
        length = 0
        index_start = stream.tell()
        for channel_id, entries in self._indexes.items():
            offsets[channel_id] = index_start + length
            n = len(entries)
            indexes.append(_MESSAGE_INDEX.pack(Opcode.MESSAGE_INDEX, 6 + 8 * n, channel_id,
                                               8 * n))
            indexes.append(struct.pack(f'<{n}Q', *entries))
            length += _MESSAGE_INDEX.size + 8 * n
        stream.write(b''.join(indexes))
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=chunk.message_start_time,
            message_end_time=chunk.message_end_time, chunk_start_offset=chunk_start_offset,
            chunk_length=len(raw), message_index_offsets=offsets, message_index_length=length,
            compression=chunk.compression, compressed_size=len(compressed),
            uncompressed_size=chunk.uncompressed_size))
        self._parts = []
        self._size = 0
        self._indexes = {}
        self._chunk_messages = 0
        self._chunk_start = 0
        self._chunk_end = 0

    def finish(self) -> None:
        """Write the last chunk, the data end, the summary, the footer and the magic."""
        self._finalize_chunk()
        stream = self._stream
        stream.write(_record_bytes(DataEnd(0)))
        summary_start = stream.tell()
        builder = RecordBuilder()
        groups = []
        statistics = Statistics(
            attachment_count=0, channel_count=len(self._channels),
            channel_message_counts=self._counts, chunk_count=self._chunk_count,
            message_count=self._message_count, metadata_count=self._metadata_count,
            message_start_time=self._start_time, message_end_time=self._end_time,
            schema_count=len(self._schemas))
        for opcode, records in ((Opcode.SCHEMA, self._schemas),
                                (Opcode.CHANNEL, self._channels),
                                (Opcode.STATISTICS, [statistics]),
                                (Opcode.CHUNK_INDEX, self._chunk_indexes),
                                (Opcode.ATTACHMENT_INDEX, []),
                                (Opcode.METADATA_INDEX, self._metadata_indexes)):
            group_start = builder.count
            for record in records:
                record.write(builder)
            groups.append(SummaryOffset(group_opcode=opcode,
                                        group_start=summary_start + group_start,
                                        group_length=builder.count - group_start))
        summary_offset_start = summary_start + builder.count
        for offset in groups:
            offset.write(builder)
        summary = builder.end()
        start = summary_start if summary else 0
        crc = zlib.crc32(_FOOTER_CRC_HEAD.pack(Opcode.FOOTER, 8 + 8 + 4, start,
                                               summary_offset_start), zlib.crc32(summary))
        stream.write(summary)
        stream.write(_record_bytes(Footer(summary_start=start,
                                          summary_offset_start=summary_offset_start,
                                          summary_crc=crc)))
        stream.write(_MAGIC)


class BagRecorder:
    """
    Write the planner's topics to an MCAP file (CDR, ``ros2msg`` schemas from msg_schemas/).

    Usage (the node's ``record.path`` parameter)::

        recorder = BagRecorder('run.mcap')         # or BagRecorder.open(...)
        recorder.write('/joint_states', msg, stamp_ns)
        recorder.write('/fingers/index/stiffness', k_f_values, stamp_ns)
        recorder.close()

    ``write`` takes an rclpy message, a decoded message (attribute access or dict), the bytes
    of an already CDR-serialized message (``rclpy.serialization.serialize_message(msg)``, the
    fastest path), or, for Float64MultiArray topics, the values themselves (a numpy array,
    list or tuple; written flat with an empty layout) or a
    :class:`~compliance_planner.cdr.SerializedArray`. :meth:`write_many` writes a list of
    messages at once (the offline replay's OUT.mcap). The file is what mcap-ros2-support's
    writer writes for the same messages, byte for byte (:class:`_McapWriter`).
    """

    def __init__(self, output: str | Path | BinaryIO, *,
                 topic_types: Mapping[str, str] | None = None,
                 node_name: str = NODE_NAME, chunk_size: int = 1024 * 1024,
                 compression: str = 'zstd', metadata: Mapping[str, str] | None = None,
                 exclusive: bool = False) -> None:
        """
        Open the file and write the MCAP header.

        :param output: path (created or truncated) or a writable binary stream.
        :param exclusive: create the path, never open one that exists: FileExistsError then
            (another process created it first).
        :param topic_types: extra topic -> type names beyond the node's own topics.
        :param node_name: the node's name, for resolving its private topics.
        :param chunk_size: MCAP chunk size in bytes.
        :param compression: ``'zstd'``, ``'lz4'`` or ``'none'``.
        :param metadata: optional key-value pairs written as an MCAP metadata record
            ``compliance_planner``.
        """
        if compression not in _COMPRESSIONS:
            raise InputError('compression',
                             f'expected one of {sorted(_COMPRESSIONS)}, got {compression!r}')
        self._file = None
        if isinstance(output, (str, Path)):
            try:
                if stat.S_ISFIFO(os.stat(output).st_mode):  # (open would wait for a reader)
                    raise BagError(f'{output}: cannot write: a FIFO (named pipe), whose open '
                                   'waits for a reader: a recording needs a file')
            except OSError:
                pass  # not there (created below), or refused by the open below
            try:
                mode = 'xb' if exclusive else 'wb'
                self._file = open(output, mode)  # noqa: SIM115 - closed in close()
            except FileExistsError:
                if exclusive:
                    raise
                raise BagError(f'{output}: cannot write: it exists') from None
            except OSError as exc:
                raise BagError(f'{output}: cannot write: {exc.strerror or exc}') from None
            output = self._file
        self._writer = _McapWriter(output, chunk_size=chunk_size, compression=compression)
        self._writer.start(profile='ros2', library=LIBRARY)
        self._node_name = node_name
        self._topic_types = {t: normalize_type_name(n) for t, n in (topic_types or {}).items()}
        self._schemas: dict[str, Schema] = {}
        self._channel_ids: dict[str, int] = {}
        self._encoders: dict[int, Callable[[Any], bytes]] = {}  # schema id -> mcap-ros2's
        self._routes: dict[str, tuple[str, Schema]] = {}  # topic -> (type, schema) written
        self._sequence: dict[str, int] = {}
        self.message_count = 0
        if metadata:
            self._writer.add_metadata('compliance_planner', dict(metadata))

    @classmethod
    def open(cls, output: str | Path | BinaryIO,  # noqa: A003 - the documented API
             **kwargs: Any) -> 'BagRecorder':
        """Return a new recorder writing to ``output`` (see :meth:`__init__`)."""
        return cls(output, **kwargs)

    def register(self, topic: str, type_name: str) -> None:
        """Declare the type of a topic that is not one of the node's own."""
        self._topic_types[topic] = normalize_type_name(type_name)
        self._routes.pop(topic, None)

    def topic_type(self, topic: str) -> str:
        """Return the type recorded for a topic; raise BagError if it is unknown."""
        type_name = self._topic_types.get(topic) or known_topic_type(
            topic, node_name=self._node_name)
        if type_name is None:
            raise BagError(f'unknown topic {topic!r}: register() its type first')
        return type_name

    def _schema(self, type_name: str) -> Schema:
        schema = self._schemas.get(type_name)
        if schema is None:
            schema = self._writer.register_schema(type_name, SchemaEncoding.ROS2,
                                                  load_schema_text(type_name).encode())
            self._schemas[type_name] = schema
        return schema

    def _route(self, topic: str) -> tuple[str, Schema]:
        """Return a topic's (type, schema), registering the schema on first use."""
        type_name = self.topic_type(topic)
        route = self._routes[topic] = (type_name, self._schema(type_name))
        return route

    def write(self, topic: str, msg_or_values: Any, stamp: Any = None, *,
              publish_time: Any = None) -> None:
        """
        Write one message.

        :param topic: absolute topic name (``/joint_states``, ``/fingers/index/stiffness``).
        :param msg_or_values: message, CDR bytes, or values for a Float64MultiArray topic.
        :param stamp: log time (ns, s or a Time); default now.
        :param publish_time: publish time; default the log time.
        :raises BagError: after close, for an unknown topic, or if the message does not encode.
        """
        if self._writer is None:
            raise BagError('write() after close()')
        route = self._routes.get(topic)
        type_name, schema = route if route is not None else self._route(topic)
        if type(stamp) is int:
            log_time = stamp
        else:
            log_time = time.time_ns() if stamp is None else to_nanoseconds(stamp)
        pub_time = log_time if publish_time is None else to_nanoseconds(publish_time)
        seq = self._sequence.get(topic, 0)
        self._sequence[topic] = seq + 1
        self.message_count += 1
        if isinstance(msg_or_values, (bytes, bytearray, memoryview)):
            self._write_raw(topic, schema, bytes(msg_or_values), log_time, pub_time, seq)
            return
        if type(msg_or_values) is cdr.SerializedArray and type_name == FLOAT64_MULTI_ARRAY:
            self._write_raw(topic, schema, msg_or_values.raw, log_time, pub_time, seq)
            return
        message = msg_or_values
        if type_name == FLOAT64_MULTI_ARRAY and isinstance(message, (np.ndarray, list, tuple)):
            message = float64_multi_array(message)
        if type_name in cdr.ENCODERS:  # the bulk outputs: the same bytes, without mcap-ros2
            data = cdr.encode(type_name, message)
            if data is not None:
                self._write_raw(topic, schema, data, log_time, pub_time, seq)
                return
        elif type_name == MARKER_ARRAY:
            data = cdr.encode_marker_array(message)
            if data is not None:
                self._write_raw(topic, schema, data, log_time, pub_time, seq)
                return
        if isinstance(message, (dict, SimpleNamespace)) or type_name == DIAGNOSTIC_ARRAY:
            message = _plain(message)  # rclpy's byte fields (DiagnosticStatus.level) need it
        try:
            self._write_encoded(topic, schema, message, log_time, pub_time, seq)
        except (ValueError, TypeError, AttributeError) as exc:
            raise BagError(f'{topic}: cannot encode as {type_name}: {exc}') from exc

    def write_many(self, items: Iterable[tuple[str, int, Any]]) -> None:
        """
        Write messages given as (topic, log time ns, message), as :meth:`write` each.

        The same records as ``write(topic, message, log_time)`` one by one (publish time =
        log time), with less work per message for CDR bytes (``bytes``) and
        :class:`~compliance_planner.cdr.SerializedArray` messages once their topic has a
        channel: the bulk path of the replay's OUT.mcap.

        :param items: (topic, log time as int ns, message, CDR bytes or values).
        :raises BagError: as :meth:`write`.
        """
        if self._writer is None:
            raise BagError('write() after close()')
        add = self._writer.add_message
        sequence = self._sequence
        lanes: dict[str, tuple[int, bool]] = {}  # topic -> (channel id, Float64MultiArray)
        count = 0
        try:
            for topic, log_time, msg in items:
                lane = lanes.get(topic)
                if lane is not None and type(log_time) is int:
                    kind = type(msg)
                    if kind is bytes:
                        data = msg
                    elif kind is cdr.SerializedArray and lane[1]:
                        data = msg.raw
                    else:
                        data = None
                    if data is not None:
                        seq = sequence.get(topic, 0)
                        sequence[topic] = seq + 1
                        count += 1
                        add(lane[0], log_time, data, log_time, seq)
                        continue
                self.write(topic, msg, log_time)
                if lane is None and topic in self._channel_ids and topic in self._routes:
                    lanes[topic] = (self._channel_ids[topic],
                                    self._routes[topic][0] == FLOAT64_MULTI_ARRAY)
        finally:
            self.message_count += count

    def _write_raw(self, topic, schema, data, log_time, pub_time, seq) -> None:
        channel_id = self._channel_ids.get(topic)
        if channel_id is None:
            channel_id = self._channel_ids[topic] = self._writer.register_channel(
                topic, MessageEncoding.CDR, schema.id)
        self._writer.add_message(channel_id, log_time, data, pub_time, seq)

    def _write_encoded(self, topic, schema, message, log_time, pub_time, seq) -> None:
        """Encode with mcap-ros2-support and write, as its ``Writer.write_message`` does."""
        encoder = self._encoders.get(schema.id)
        if encoder is None:
            if schema.encoding != SchemaEncoding.ROS2:
                raise McapROS2WriteError(f'can\'t parse schema with encoding "{schema.encoding}"')
            from mcap_ros2._dynamic import serialize_dynamic
            type_dict = serialize_dynamic(schema.name, schema.data.decode())
            if schema.name not in type_dict:
                raise McapROS2WriteError(f'schema parsing failed for "{schema.name}"')
            encoder = self._encoders[schema.id] = type_dict[schema.name]
        channel_id = self._channel_ids.get(topic)
        if channel_id is None:
            channel_id = self._channel_ids[topic] = self._writer.register_channel(
                topic, MessageEncoding.CDR, schema.id)
        self._writer.add_message(channel_id, log_time, encoder(message), pub_time, seq)

    def close(self) -> None:
        """Write the summary and close the file (also when writing them fails); idempotent."""
        writer, self._writer = self._writer, None
        try:
            if writer is not None:
                writer.finish()
        finally:
            f, self._file = self._file, None
            if f is not None:
                f.close()

    def __enter__(self) -> 'BagRecorder':
        """Return self."""
        return self

    def __exit__(self, *exc: Any) -> None:
        """Close the file."""
        self.close()


@dataclass(frozen=True)
class BagMessage:
    """
    One message read from a bag.

    :ivar topic: channel topic.
    :ivar type_name: schema name normalized to ``pkg/msg/Type``.
    :ivar schema_name: schema name as recorded (``pkg/msg/Type`` or ``pkg/Type``).
    :ivar log_time: ns.
    :ivar publish_time: ns.
    :ivar data: the CDR bytes.
    :ivar message: the decoded message (attribute access, as mcap-ros2-support returns it),
        or None if the reader was asked not to decode.
    """

    topic: str
    type_name: str
    schema_name: str
    log_time: int
    publish_time: int
    data: bytes
    message: Any


@dataclass(frozen=True)
class TopicInfo:
    """
    A channel of a bag.

    :ivar topic: channel topic.
    :ivar type_name: normalized type name, or the schema name as is if it does not parse.
    :ivar schema_name: schema name as recorded.
    :ivar schema_encoding: e.g. ``ros2msg``.
    :ivar message_encoding: e.g. ``cdr``.
    :ivar message_count: number of messages (0 if the bag has no statistics).
    """

    topic: str
    type_name: str
    schema_name: str
    schema_encoding: str
    message_encoding: str
    message_count: int

    @property
    def readable(self) -> bool:
        """Whether mcap-ros2-support can decode this channel (CDR with a ros2msg schema)."""
        return (self.message_encoding == MessageEncoding.CDR
                and self.schema_encoding == SchemaEncoding.ROS2)


def _normalized_or_raw(name: str) -> str:
    try:
        return normalize_type_name(name)
    except InputError:
        return name


def _open(source: str | Path | BinaryIO):
    if isinstance(source, (str, Path)):
        return open(source, 'rb'), True
    source.seek(0)
    return source, False


def _summary_or_none(stream: BinaryIO):
    """
    Return a bag's summary, or None if it has none or ends early (a killed recorder).

    :raises BagError: if the summary does not match the footer's CRC of it (the readers
        take the schemas and channels from it, and mcap's do not check it).
    """
    try:
        summary = make_reader(stream).get_summary()
    except (McapError, EOFError, ValueError, struct.error, OSError):  # OSError: a seek
        return None  # before the start of a file shorter than a footer
    if summary is not None:
        _check_summary_crc(stream)
    return summary


_FOOTER = struct.Struct('<BQQQI')  # opcode, length, summary start, offsets start, CRC


def _check_summary_crc(stream: BinaryIO) -> None:
    """Raise BagError if the summary section does not match its CRC (0: none, not checked)."""
    at = stream.tell()
    try:
        size = stream.seek(0, 2)
        footer_at = size - len(_MAGIC) - _FOOTER.size
        stream.seek(footer_at)
        opcode, _, start, _, crc = _FOOTER.unpack(stream.read(_FOOTER.size))
        if opcode != Opcode.FOOTER or crc == 0 or not 0 < start <= footer_at:
            return
        stream.seek(start)
        # from the summary's start up to and including the footer's summary offset start
        if zlib.crc32(stream.read(footer_at + _FOOTER.size - 4 - start)) != crc:
            raise BagError(f'the summary section at byte {start} does not match its CRC '
                           '(damaged MCAP data)')
    finally:
        stream.seek(at)


def closed_properly(source: str | Path | BinaryIO) -> bool:
    """
    Return whether a bag ends as a finished MCAP file does: its footer and end magic.

    A recorder that was killed, or a partial copy, leaves a file that the readers here read
    up to its last complete record (:func:`read_messages`), but whose end is missing. A split
    bag opened by :func:`open_bag` is closed properly when each of its files is.
    """
    if isinstance(source, _JoinedBag):
        return not source.cut_short
    stream, owned = _open(source)
    try:
        size = stream.seek(0, 2)
        if size < 2 * len(_MAGIC):
            return False
        stream.seek(size - len(_MAGIC))
        return stream.read(len(_MAGIC)) == _MAGIC
    except OSError:
        return False
    finally:
        if owned:
            stream.close()
        else:
            stream.seek(0)


def _iter_raw(stream: BinaryIO, topics: list[str] | None) -> Iterator[tuple]:
    """
    Yield (schema, channel, log time, publish time, data) of each message.

    In log-time order, or in file order without a summary: a bag without a summary (the
    recorder did not close it) is read front to back up to its last complete record (streamed:
    the replay sorts what it keeps, :func:`compliance_planner.replay.read_inputs`).
    """
    stream.seek(0)
    if _summary_or_none(stream) is not None:
        stream.seek(0)
        for schema, channel, m in make_reader(stream, validate_crcs=True).iter_messages(
                topics=topics, log_time_order=True):
            yield schema, channel, m.log_time, m.publish_time, m.data
        return
    size = stream.seek(0, 2)
    stream.seek(0)
    n = 0
    try:
        for schema, channel, m in NonSeekingReader(stream, validate_crcs=True).iter_messages(
                topics=topics, log_time_order=False):
            n += 1
            yield schema, channel, m.log_time, m.publish_time, m.data
    except (McapError, EOFError, struct.error) as exc:  # a record cut short: the end
        at = stream.tell()
        if at < size:  # bytes follow the record that does not parse: damage, not a cut
            raise BagError(f'a record before byte {at} of {size} does not parse '
                           f'({type(exc).__name__}: {exc})') from exc
        if n == 0 and topics is None:
            why = f'{type(exc).__name__}: {exc}' if str(exc) else type(exc).__name__
            raise BagError(f'the bag ends before its first complete message, at byte {size} '
                           f'(cut short? a recorder writes its chunks whole; {why})') from exc
        return


_CHUNK_HEAD = struct.Struct('<QQQII')  # start and end time, uncompressed size, CRC, name length
_RECORD_HEAD = struct.Struct('<BQ')
_MESSAGE_FIELDS = struct.Struct('<HIQQ')  # channel, sequence, log time, publish time
_U64 = struct.Struct('<Q')


class _NotPlain(Exception):
    """The bag is not one :func:`_chunked_messages` reads with certainty (use mcap's reader)."""


def _decompress(compression: str, data: bytes, uncompressed_size: int) -> bytes:
    """Return a chunk's records, as mcap's reader decompresses them."""
    if compression == 'zstd':
        try:
            import zstandard
        except ImportError:
            raise _NotPlain from None
        return zstandard.decompress(data, uncompressed_size)
    if compression == 'lz4':
        try:
            import lz4.frame
        except ImportError:
            raise _NotPlain from None
        return lz4.frame.decompress(data)
    return data  # '' (and, as mcap's reader takes them, unknown names)


def _chunk_records(stream: BinaryIO, index: ChunkIndex) -> bytes:
    """Return the records of the chunk an index points to, read as mcap's reader does."""
    stream.seek(index.chunk_start_offset + 1 + 8)
    head = stream.read(_CHUNK_HEAD.size)
    if len(head) != _CHUNK_HEAD.size:
        raise _NotPlain
    _, _, uncompressed_size, crc, name_length = _CHUNK_HEAD.unpack(head)
    name = stream.read(name_length)
    size = stream.read(8)
    if len(name) != name_length or len(size) != 8:
        raise _NotPlain
    (data_length,) = _U64.unpack(size)
    if data_length > index.chunk_length:  # not this chunk's records
        raise _NotPlain
    data = stream.read(data_length)
    if len(data) != data_length:
        raise _NotPlain
    try:
        records = _decompress(name.decode('utf-8'), data, uncompressed_size)
    except _NotPlain:
        raise
    except Exception as exc:  # a damaged chunk: mcap's reader raises its own error
        raise _NotPlain from exc
    if crc and zlib.crc32(records) != crc:  # (0: the writer computed none)
        kind = name.decode('utf-8', 'replace')
        if kind not in ('', 'zstd', 'lz4'):  # read as uncompressed, as mcap's reader does
            raise BagError(f'damaged MCAP data: the chunk at byte {index.chunk_start_offset} '
                           f'is compressed with {kind!r}, which MCAP does not define (zstd, '
                           'lz4 or none), and as uncompressed does not match its CRC')
        raise BagError(f'damaged MCAP data: the chunk at byte {index.chunk_start_offset} does '
                       'not match its CRC (its bytes changed after it was written)')
    return records


def _check_record(records: bytes, start: int, end: int, kind: type) -> None:
    """Parse a Schema or Channel record of a chunk, as mcap's reader does; it must fit."""
    reader = ReadDataStream(BytesIO(records[start:]))
    try:
        kind.read(reader)
    except Exception as exc:
        raise _NotPlain from exc
    if reader.count != end - start:
        raise _NotPlain


def _chunked_messages(stream: BinaryIO, summary) -> list[tuple[int, int, int, bytes]] | None:
    """
    Return a bag's messages as (log time, channel id, publish time, data), or None.

    In the order of mcap's ``iter_messages(log_time_order=True)``: by log time, ties by the
    chunk's offset then the record's place in it. Read here, a chunk at a time, when mcap's
    reader yields exactly that order: each chunk indexed once, its index's start time not
    after its first message (mcap's reader opens a chunk when the merge reaches that time).
    The records are parsed with ``struct`` instead of a record object each. Anything else --
    no chunk index, a record that runs past its chunk, an unknown channel, a missing
    decompressor -- returns None, and the caller reads with mcap's reader, which then does
    what it does with such a bag.
    """
    if summary is None or not summary.chunk_indexes:
        return None
    indexes = sorted(summary.chunk_indexes, key=lambda i: i.chunk_start_offset)
    if len({i.chunk_start_offset for i in indexes}) != len(indexes):
        return None
    channels = summary.channels
    out: list[tuple[int, int, int, bytes]] = []
    try:
        for index in indexes:
            records = _chunk_records(stream, index)
            first = len(out)
            off, n = 0, len(records)
            while off < n:
                if off + 9 > n:
                    return None
                opcode, length = _RECORD_HEAD.unpack_from(records, off)
                off += 9
                end = off + length
                if end > n:
                    return None
                if opcode == Opcode.MESSAGE:
                    if length < 22:
                        return None
                    channel_id, _, log_time, publish_time = _MESSAGE_FIELDS.unpack_from(
                        records, off)
                    if channel_id not in channels:
                        return None
                    out.append((log_time, channel_id, publish_time, records[off + 22:end]))
                elif opcode == Opcode.CHANNEL:
                    _check_record(records, off, end, Channel)
                elif opcode == Opcode.SCHEMA:
                    _check_record(records, off, end, Schema)
                off = end
            if len(out) > first and min(m[0] for m in out[first:]) < index.message_start_time:
                return None
    except _NotPlain:
        return None
    out.sort(key=itemgetter(0))  # stable: ties stay in (chunk offset, record) order
    return out


def _iter_chunked(stream: BinaryIO) -> Iterator[tuple] | None:
    """Return :func:`_iter_raw`'s tuples from :func:`_chunked_messages`, or None."""
    stream.seek(0)
    summary = _summary_or_none(stream)
    messages = _chunked_messages(stream, summary)
    if messages is None:
        return None
    channels, schemas = summary.channels, summary.schemas
    rows = {}
    for cid, channel in channels.items():
        schema = schemas.get(channel.schema_id) if channel.schema_id else None
        if channel.schema_id and schema is None:
            return None  # mcap's reader raises KeyError for it
        rows[cid] = (schema, channel)
    return ((*rows[cid], log_time, publish_time, data)
            for log_time, cid, publish_time, data in messages)


def _metadata_front_to_back(stream: BinaryIO) -> dict[str, dict[str, str]]:
    """Return the metadata records of a bag read front to back, up to its last whole record."""
    out: dict[str, dict[str, str]] = {}
    stream.seek(0)
    try:
        for record in StreamReader(stream, emit_chunks=True).records:  # chunks not opened
            if isinstance(record, Metadata):
                out.setdefault(record.name, dict(record.metadata))
    except (McapError, EOFError, ValueError, struct.error):
        pass  # a record cut short: the end of what the recorder wrote
    return out


def read_metadata(source: str | Path | BinaryIO) -> dict[str, dict[str, str]]:
    """
    Return a bag's metadata records, name -> key-value pairs.

    A bag cut short (no summary) is read front to back up to its last complete record: a
    recorder writes its metadata first (:class:`BagRecorder`), so a killed node's recording
    still names its node and namespace.
    """
    stream, owned = _open(source)
    try:
        if _summary_or_none(stream) is None:
            return _metadata_front_to_back(stream)
        stream.seek(0)
        return {m.name: dict(m.metadata) for m in make_reader(stream).iter_metadata()}
    except (McapError, EOFError, ValueError, struct.error) as exc:
        raise BagError(f'damaged MCAP metadata ({type(exc).__name__}: {exc})') from exc
    finally:
        if owned:
            stream.close()


def bag_files(path: str | Path) -> list[Path]:
    """
    Return the MCAP files of a bag given as a file or as a rosbag2 directory, in order.

    A directory (``ros2 bag record -s mcap`` writes one, split in several files with
    ``--max-bag-size`` or ``--max-bag-duration``) names its files in ``metadata.yaml``
    (``relative_file_paths``, in recording order); without it, its ``*.mcap`` files are taken
    in the order of the number their names end with (``bag_2`` before ``bag_10``).

    :raises BagError: when the path does not exist, or is a directory of another storage,
        without an MCAP file, or whose ``metadata.yaml`` names a file that is not there.
    """
    path = Path(path)
    if not path.is_dir():
        if not path.exists():
            raise BagError(f'no such bag: {path}')
        return [path]
    metadata = path / 'metadata.yaml'
    if metadata.is_file():
        from compliance_planner.yaml_file import read_yaml, YamlFileError
        try:
            info = (read_yaml(metadata) or {}).get('rosbag2_bagfile_information') or {}
            storage = str(info.get('storage_identifier') or '')
            files = info.get('relative_file_paths') or []
            if not isinstance(files, list):
                raise TypeError(f'relative_file_paths is a {type(files).__name__}, not a list')
            files = [str(f) for f in files]
        except (YamlFileError, AttributeError, TypeError) as exc:
            raise BagError(f'{metadata}: not a rosbag2 metadata file '
                           f'({getattr(exc, "reason", exc)})') from None
        if storage and storage != 'mcap':
            raise BagError(f'{path}: a rosbag2 bag stored as {storage!r}, not MCAP (convert '
                           'it: ros2 bag convert, or record with -s mcap)')
        missing = [f for f in files if not (path / f).is_file()]
        if missing:
            raise BagError(f'{path}: metadata.yaml names {missing[0]}, which is not there')
    else:
        files = sorted((f.name for f in path.glob('*.mcap')), key=_file_order)
    if not files:
        raise BagError(f'{path}: a directory without an MCAP file')
    return [path / f for f in files]


def _file_order(name: str) -> tuple:
    """Sort key of a split bag's file names: the number a name ends with, then the name."""
    match = re.search(r'(\d+)\.mcap$', name)
    return (name[:match.start()], int(match.group(1)), name) if match else (name, -1, name)


def bag_file(path: str | Path) -> Path:
    """
    Return the one MCAP file of a bag given as a file or as a rosbag2 directory.

    :raises BagError: as :func:`bag_files`, and for a split bag (several files): read it
        with :func:`open_bag` of its files.
    """
    files = bag_files(path)
    if len(files) != 1:
        names = [f.name for f in files]
        raise BagError(f'{path}: a split bag of {len(files)} files ({", ".join(names[:3])}'
                       f'{" ..." if len(files) > 3 else ""})')
    return files[0]


def open_bag(files: Sequence[Path]) -> Path | BinaryIO:
    """
    Return the files of a bag (:func:`bag_files`) as one source for the readers here.

    One file: its path. A split bag: its files joined in memory (:func:`join_bags`).

    :raises BagError: for a file that is not MCAP (bad magic).
    """
    for f in files:
        with open(f, 'rb') as stream:
            if stream.read(len(_MAGIC)) != _MAGIC:
                raise BagError(f'{f}: not an MCAP file (bad magic)')
    if len(files) == 1:
        return files[0]
    joined = _JoinedBag(join_bags(files))
    joined.cut_short = tuple(str(f) for f in files if not closed_properly(f))
    return joined


class _JoinedBag(BytesIO):
    """
    A split bag's files joined (:func:`open_bag`), which remembers the parts cut short.

    The joined file is a finished MCAP file, so :func:`closed_properly` asks this instead:
    a killed recorder leaves the last part of a split bag without its end.
    """

    cut_short: tuple[str, ...] = ()


def join_bags(files: Sequence[str | Path], *, chunk_size: int = 1024 * 1024) -> bytes:
    """
    Return one MCAP file holding the messages of several (the files of a split bag).

    Schemas and channels are taken verbatim (one of each per distinct name, encoding and
    text, or topic, encoding and schema) and the messages, with their log and publish times
    and bytes, in log-time order (files in the given order at equal times). Metadata records
    are kept, the first of each name.

    :raises BagError: for a file that does not read (named).
    """
    out = BytesIO()
    writer = _McapWriter(out, chunk_size=chunk_size, compression='none')
    writer.start(profile='ros2', library=LIBRARY)
    schema_ids: dict[tuple, int] = {}
    channel_ids: dict[tuple, int] = {}
    messages: list[tuple[int, int, int, bytes]] = []
    metadata: dict[str, dict[str, str]] = {}
    for f in files:
        try:
            file_metadata = read_metadata(f)
        except BagError as exc:
            raise BagError(f'{f}: {exc}') from exc
        for name, values in file_metadata.items():
            metadata.setdefault(name, values)
        with open(f, 'rb') as stream:
            for schema, channel, log_time, publish_time, data in _damage_as_bag_error(
                    _iter_raw(stream, None), f):
                sid = 0
                if schema is not None:
                    key = (schema.name, schema.encoding, bytes(schema.data))
                    sid = schema_ids.get(key)
                    if sid is None:
                        sid = schema_ids[key] = writer.register_schema(*key).id
                key = (channel.topic, channel.message_encoding, sid)
                cid = channel_ids.get(key)
                if cid is None:
                    cid = channel_ids[key] = writer.register_channel(*key)
                messages.append((log_time, cid, publish_time, data))
    messages.sort(key=itemgetter(0))  # stable: file order at equal times
    sequence: dict[int, int] = {}
    for log_time, cid, publish_time, data in messages:
        n = sequence[cid] = sequence.get(cid, -1) + 1
        writer.add_message(cid, log_time, data, publish_time, n)
    for name, values in metadata.items():
        writer.add_metadata(name, values)
    writer.finish()
    return out.getvalue()


def list_topics(source: str | Path | BinaryIO) -> list[TopicInfo]:
    """
    Return the channels of a bag, from its summary (or by scanning it if it has none).

    :param source: path or seekable binary stream.
    """
    stream, owned = _open(source)
    try:
        summary = _summary_or_none(stream)
        if summary is None:
            counts, channels, schemas = {}, {}, {}
            for schema, channel, *_ in _damage_as_bag_error(_iter_raw(stream, None), source):
                counts[channel.id] = counts.get(channel.id, 0) + 1
                channels[channel.id] = channel
                if schema is not None:
                    schemas[schema.id] = schema
        else:
            channels, schemas = summary.channels, summary.schemas
            counts = summary.statistics.channel_message_counts if summary.statistics else {}
        out = []
        for cid, channel in sorted(channels.items()):
            schema = schemas.get(channel.schema_id)
            name = schema.name if schema else ''
            out.append(TopicInfo(channel.topic, _normalized_or_raw(name), name,
                                 schema.encoding if schema else '', channel.message_encoding,
                                 int(counts.get(cid, 0))))
        return out
    finally:
        if owned:
            stream.close()


def _own_type(channel, schema) -> str | None:
    """
    Return the type a channel holds if it is one the node reads or writes, else None.

    By the schema's name, whatever its text: the node decodes the bytes it receives by its
    own definition of the type, and so does the replay (a recorder's schema text can be
    empty, or lack the dependencies, and the bytes still be the type's).
    """
    if channel.message_encoding != MessageEncoding.CDR or schema.encoding != SchemaEncoding.ROS2:
        return None
    type_name = _normalized_or_raw(schema.name)
    if not _NORMALIZED_TYPE_NAME.fullmatch(type_name):  # (not a path into msg_schemas/)
        return None
    try:
        load_schema_text(type_name)
    except BagError:
        return None
    return type_name


_NORMALIZED_TYPE_NAME = re.compile(r'[A-Za-z0-9_]+/msg/[A-Za-z0-9_]+')


@dataclass(frozen=True)
class UndecodableMessage:
    """
    The ``message`` of a BagMessage neither decoder reads (``read_messages(undecodable='keep')``).

    :ivar error: why, e.g. ``CdrError: ...``.
    """

    error: str


def as_received(data: bytes) -> bytes:
    """
    Return serialized data as a subscriber in another process receives it over Fast DDS.

    rmw_fastrtps sends a serialized message padded to a multiple of 4 bytes (the RTPS
    payload's alignment), so a node decodes a CDR cut to 30 bytes as 32: the padding is
    zeros here (Fast DDS leaves it as the payload buffer was; zeros on a fresh one). A
    whole message is decoded alike, the padding beyond its end.
    """
    pad = -len(data) % 4
    return data + bytes(pad) if pad else data


def read_messages(source: str | Path | BinaryIO, *, topics: Iterable[str] | None = None,
                  decode: bool = True, fast: bool = False,
                  undecodable: str = 'raise') -> Iterator[BagMessage]:
    """
    Yield the messages of a bag in log-time order (ties in file order).

    A bag without a summary (its recorder was killed) is read in file order, up to its last
    complete record (the replay sorts what it keeps).

    Channels that are not CDR with a ``ros2msg`` schema are skipped; use :func:`list_topics`
    to see them.

    :param source: path or seekable binary stream.
    :param topics: only these topics (default all).
    :param decode: decode each message with mcap-ros2-support (else ``message`` is None).
    :param fast: decode the node's types (those of ``msg_schemas/``) by the node's own
        definitions, whatever schema text the bag gives them, as the node decodes what it
        receives (:func:`as_received`): those of :data:`compliance_planner.cdr.DECODERS`
        with that fast decoder (the same values as mcap-ros2-support, as
        :class:`~compliance_planner.cdr.CdrMessage` objects), and the others, or what it
        cannot read, with mcap-ros2-support and the committed schema (the node: rclpy with
        its own type).
        Without ``topics``, the chunks are also read here rather than by mcap's reader
        (:func:`_chunked_messages`, the same messages in the same order), the whole bag
        before the first message.
    :param undecodable: a message whose CDR neither decoder reads, or whose channel's schema
        does not parse: ``'raise'`` a BagError, or ``'keep'`` it, its ``message`` an
        :class:`UndecodableMessage` (the replay rejects it as the node rejects bytes it
        cannot decode, or skips it with its topic when the planner does not know the topic).
    :raises BagError: if a schema does not parse or a message does not decode (both with
        ``'raise'``), or if the file is damaged (a chunk that does not decompress, a record
        that does not parse).
    """
    if undecodable not in ('raise', 'keep'):
        raise ValueError(f"undecodable must be 'raise' or 'keep', got {undecodable!r}")
    return _damage_as_bag_error(
        _read_messages(source, topics=topics, decode=decode, fast=fast,
                       keep_undecodable=undecodable == 'keep'), source)


def _damage_as_bag_error(items: Iterator, source) -> Iterator:
    """Yield ``items``; an error of the readers beneath (not ours) becomes a BagError."""
    name = source if isinstance(source, (str, Path)) else 'the bag'
    try:
        while True:
            try:
                item = next(items)
            except StopIteration:
                return
            except CompliancePlannerError:
                raise
            except OSError as exc:  # not there, a directory, no permission
                raise BagError(f'{name}: {exc.strerror or exc}') from exc
            except Exception as exc:  # noqa: B902 - mcap, zstd, lz4, struct, codecs: damage
                raise BagError(f'{name}: damaged MCAP data ({type(exc).__name__}: {exc})'
                               ) from exc
            yield item
    finally:
        items.close()


def _read_messages(source, *, topics, decode: bool, fast: bool, keep_undecodable: bool
                   ) -> Iterator[BagMessage]:
    """:func:`read_messages` without the translation of damage into BagError."""
    wanted = None if topics is None else set(topics)
    factory = DecoderFactory()
    stream, owned = _open(source)
    try:
        rows = _iter_chunked(stream) if fast and wanted is None else None
        if rows is None:
            rows = _iter_raw(stream, None if wanted is None else sorted(wanted))
        plans = {}  # channel id -> (decoder or None, fast type or None), or None: skipped
        type_names = {}  # schema name -> normalized
        for schema, channel, log_time, publish_time, data in rows:
            if schema is None:
                continue
            message = None
            if decode:
                plan = plans.get(channel.id, False)
                if plan is False:
                    own = _own_type(channel, schema) if fast else None
                    fast_type = own if own in cdr.DECODERS else None
                    definition = schema if own is None else Schema(  # the node's own
                        id=schema.id, name=own, encoding=SchemaEncoding.ROS2,
                        data=load_schema_text(own).encode())  # (rclpy's, in the node)
                    try:
                        # the vendored rosidl parser prints what it cannot read, then raises
                        with contextlib.redirect_stderr(StringIO()):
                            decoder = factory.decoder_for(channel.message_encoding, definition)
                    except Exception as exc:  # the vendored rosidl parser raises many kinds
                        reason = f'schema {schema.name!r} does not parse: {exc}'
                        if not keep_undecodable:
                            raise BagError(f'{channel.topic}: {reason}') from exc
                        decoder = UndecodableMessage(reason)  # every message of the channel
                    plan = plans[channel.id] = None if decoder is None else (decoder, fast_type)
                if plan is None:
                    continue
                decoder, fast_type = plan
                first = None  # the checked decoder's reason, the one the node gives
                received = as_received(data) if fast else data  # what the node would decode
                try:
                    if isinstance(decoder, UndecodableMessage):
                        message = decoder
                    elif (problem := cdr.encapsulation_problem(received)) is not None:
                        # not plain CDR: mcap-ros2-support would read XCDR2 as XCDR1
                        first = cdr.CdrEncapsulationError(problem)
                        raise first
                    elif fast_type is not None:
                        try:
                            message = cdr.decode(fast_type, received)
                        except cdr.CdrError as exc:
                            first = exc
                            message = decoder(received)
                    else:
                        message = decoder(received)
                except Exception as exc:  # noqa: B902 - mcap-ros2's decoder raises many kinds
                    if keep_undecodable:
                        message = UndecodableMessage(
                            str(first) if first is not None else f'{type(exc).__name__}: {exc}')
                    else:
                        raise BagError(f'{channel.topic}: the message at log time {log_time} '
                                       f'ns does not decode as {schema.name}: '
                                       f'{type(exc).__name__}: {exc}') from exc
            elif not (channel.message_encoding == MessageEncoding.CDR
                      and schema.encoding == SchemaEncoding.ROS2):
                continue
            type_name = type_names.get(schema.name)
            if type_name is None:
                type_name = type_names[schema.name] = _normalized_or_raw(schema.name)
            yield BagMessage(channel.topic, type_name, schema.name, log_time, publish_time, data,
                             message)
    finally:
        if owned:
            stream.close()


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``python -m compliance_planner.bag_io``: write schemas, or list a bag's topics."""
    parser = argparse.ArgumentParser(prog='python -m compliance_planner.bag_io',
                                     description=__doc__.split('\n\n')[0].strip())
    sub = parser.add_subparsers(dest='command', required=True)
    p = sub.add_parser('write-schemas', help='rebuild msg_schemas/ from the installed .msg files')
    p.add_argument('out_dir', nargs='?', default=str(_SOURCE_SCHEMA_DIR))
    p = sub.add_parser('info', help="list a bag's topics, types and message counts")
    p.add_argument('bag')
    args = parser.parse_args(argv)
    if args.command == 'write-schemas':
        for path in write_schema_files(args.out_dir):
            print(path)
        return 0
    try:
        topics = list_topics(open_bag(bag_files(args.bag)) if Path(args.bag).is_dir()
                             else args.bag)
    except (BagError, OSError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
        print(f'{parser.prog}: error: {args.bag}: {reason}', file=sys.stderr)
        return 2
    try:
        for info in topics:
            print(f'{info.topic:<48} {info.schema_name:<40} {info.message_count:>8}')
        sys.stdout.flush()
    except BrokenPipeError:  # | head: the reader has gone, which is not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 0


if __name__ == '__main__':
    sys.exit(main())
