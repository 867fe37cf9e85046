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
from dataclasses import dataclass
import os
from pathlib import Path
import re
import sys
import time
from types import SimpleNamespace
from typing import Any, BinaryIO, Iterable, Iterator, Mapping, Sequence

import compliance_planner.cdr as cdr
from compliance_planner.errors import CompliancePlannerError, InputError
from mcap.exceptions import McapError
from mcap.reader import make_reader, NonSeekingReader
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap_ros2.decoder import DecoderFactory
from mcap_ros2.writer import Writer as Ros2Writer
import numpy as np

JOINT_STATE = cdr.JOINT_STATE
POSE_ARRAY = cdr.POSE_ARRAY
POSE_STAMPED = cdr.POSE_STAMPED
FLOAT64_MULTI_ARRAY = cdr.FLOAT64_MULTI_ARRAY
DIAGNOSTIC_ARRAY = cdr.DIAGNOSTIC_ARRAY
MARKER_ARRAY = 'visualization_msgs/msg/MarkerArray'

#: Every message type the node reads or writes; each has a schema in ``msg_schemas/``.
RECORDED_TYPES = (JOINT_STATE, POSE_ARRAY, POSE_STAMPED, FLOAT64_MULTI_ARRAY, DIAGNOSTIC_ARRAY,
                  MARKER_ARRAY)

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

#: Where the committed schemas live: beside the package in a source tree, else in share/.
_SCHEMA_DIRS = (Path(__file__).resolve().parent.parent / 'msg_schemas',
                Path(sys.prefix) / 'share' / 'compliance_planner' / 'msg_schemas')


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
    Write the schema of every type in :data:`RECORDED_TYPES` to ``out_dir``.

    :return: the files written.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for type_name in RECORDED_TYPES:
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
        for folder in _SCHEMA_DIRS:
            path = folder / schema_file_name(type_name)
            if path.is_file():
                _schema_cache[type_name] = path.read_text()
                break
        else:
            raise BagError(f'no schema for {type_name} in ' + ', '.join(map(str, _SCHEMA_DIRS)))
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
    list or tuple; written flat with an empty layout).
    """

    def __init__(self, output: str | Path | BinaryIO, *,
                 topic_types: Mapping[str, str] | None = None,
                 node_name: str = NODE_NAME, chunk_size: int = 1024 * 1024,
                 compression: str = 'zstd', metadata: Mapping[str, str] | None = None) -> None:
        """
        Open the file and write the MCAP header.

        :param output: path (created or truncated) or a writable binary stream.
        :param topic_types: extra topic -> type names beyond the node's own topics.
        :param node_name: the node's name, for resolving its private topics.
        :param chunk_size: MCAP chunk size in bytes.
        :param compression: ``'zstd'``, ``'lz4'`` or ``'none'``.
        :param metadata: optional key-value pairs written as an MCAP metadata record
            ``compliance_planner``.
        """
        from mcap.writer import CompressionType
        kinds = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
                 'none': CompressionType.NONE}
        if compression not in kinds:
            raise InputError('compression',
                             f'expected one of {sorted(kinds)}, got {compression!r}')
        self._file = None
        if isinstance(output, (str, Path)):
            self._file = open(output, 'wb')  # noqa: SIM115 - closed in close()
            output = self._file
        self._writer = Ros2Writer(output, chunk_size=chunk_size, compression=kinds[compression])
        self._node_name = node_name
        self._topic_types = {t: normalize_type_name(n) for t, n in (topic_types or {}).items()}
        self._schemas = {}
        self._channels = {}
        self._sequence = {}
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

    def topic_type(self, topic: str) -> str:
        """Return the type recorded for a topic; raise BagError if it is unknown."""
        type_name = self._topic_types.get(topic) or known_topic_type(
            topic, node_name=self._node_name)
        if type_name is None:
            raise BagError(f'unknown topic {topic!r}: register() its type first')
        return type_name

    def _schema(self, type_name: str):
        schema = self._schemas.get(type_name)
        if schema is None:
            schema = self._writer.register_msgdef(type_name, load_schema_text(type_name))
            self._schemas[type_name] = schema
        return schema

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
        type_name = self.topic_type(topic)
        schema = self._schema(type_name)
        log_time = time.time_ns() if stamp is None else to_nanoseconds(stamp)
        pub_time = log_time if publish_time is None else to_nanoseconds(publish_time)
        seq = self._sequence.get(topic, 0)
        self._sequence[topic] = seq + 1
        self.message_count += 1
        if isinstance(msg_or_values, (bytes, bytearray, memoryview)):
            self._write_raw(topic, schema, bytes(msg_or_values), log_time, pub_time, seq)
            return
        message = msg_or_values
        if type_name == FLOAT64_MULTI_ARRAY and isinstance(message, (np.ndarray, list, tuple)):
            message = float64_multi_array(message)
        if type_name in cdr.ENCODERS:  # the bulk outputs: the same bytes, without mcap-ros2
            data = cdr.encode(type_name, message)
            if data is not None:
                self._write_raw(topic, schema, data, log_time, pub_time, seq)
                return
        if isinstance(message, (dict, SimpleNamespace)) or type_name == DIAGNOSTIC_ARRAY:
            message = _plain(message)  # rclpy's byte fields (DiagnosticStatus.level) need it
        try:
            self._writer.write_message(topic, schema, message, log_time=log_time,
                                       publish_time=pub_time, sequence=seq)
        except (ValueError, TypeError, AttributeError) as exc:
            raise BagError(f'{topic}: cannot encode as {type_name}: {exc}') from exc

    def _write_raw(self, topic, schema, data, log_time, pub_time, seq) -> None:
        mcap_writer = self._writer._writer  # the underlying mcap.writer.Writer
        channel_id = self._writer._channel_ids.get(topic)
        if channel_id is None:
            channel_id = mcap_writer.register_channel(
                topic=topic, message_encoding=MessageEncoding.CDR, schema_id=schema.id)
            self._writer._channel_ids[topic] = channel_id
        mcap_writer.add_message(channel_id=channel_id, log_time=log_time,
                                publish_time=pub_time, sequence=seq, data=data)

    def close(self) -> None:
        """Write the summary and close the file; idempotent."""
        if self._writer is not None:
            self._writer.finish()
            self._writer = None
        if self._file is not None:
            self._file.close()
            self._file = None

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
    """Return a bag's summary, or None if it has none or ends early (a killed recorder)."""
    try:
        return make_reader(stream).get_summary()
    except (McapError, EOFError, ValueError):
        return None


def _iter_raw(stream: BinaryIO, topics: list[str] | None) -> Iterator[tuple]:
    """
    Yield (schema, channel, message): log-time order, or file order without a summary.

    A bag without a summary (the recorder did not close it) is read front to back up to its
    last complete record.
    """
    stream.seek(0)
    if _summary_or_none(stream) is not None:
        stream.seek(0)
        yield from make_reader(stream).iter_messages(topics=topics, log_time_order=True)
        return
    stream.seek(0)
    try:
        yield from NonSeekingReader(stream).iter_messages(topics=topics, log_time_order=False)
    except (McapError, EOFError):
        return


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
            for schema, channel, _ in _iter_raw(stream, None):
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


def _schema_lines(text: str) -> list[str]:
    """Return a ``ros2msg`` schema's lines without comments, blank lines and extra spaces."""
    lines = (line.split('#', 1)[0].split() for line in text.splitlines())
    return [' '.join(words) for words in lines if words]


def _fast_type(channel, schema) -> str | None:
    """Return the type a channel holds if :func:`cdr.decode` reads it, else None."""
    if channel.message_encoding != MessageEncoding.CDR or schema.encoding != SchemaEncoding.ROS2:
        return None
    type_name = _normalized_or_raw(schema.name)
    if type_name not in cdr.DECODERS:
        return None
    try:
        committed = load_schema_text(type_name)
        text = bytes(schema.data).decode('utf-8')
    except (BagError, UnicodeDecodeError):
        return None
    return type_name if _schema_lines(text) == _schema_lines(committed) else None


def read_messages(source: str | Path | BinaryIO, *, topics: Iterable[str] | None = None,
                  decode: bool = True, fast: bool = False) -> Iterator[BagMessage]:
    """
    Yield the messages of a bag in log-time order (ties in file order).

    A bag without a summary (its recorder was killed) is read in file order, up to its last
    complete chunk.

    Channels that are not CDR with a ``ros2msg`` schema are skipped; use :func:`list_topics`
    to see them.

    :param source: path or seekable binary stream.
    :param topics: only these topics (default all).
    :param decode: decode each message with mcap-ros2-support (else ``message`` is None).
    :param fast: decode the types of :data:`compliance_planner.cdr.DECODERS` with that fast
        decoder when the channel's schema is the committed one (comments and blank lines
        aside): the same values, as :class:`~compliance_planner.cdr.CdrMessage` objects;
        anything it cannot read goes to mcap-ros2-support as before.
    :raises BagError: if a schema does not parse.
    """
    wanted = None if topics is None else set(topics)
    factory = DecoderFactory()
    stream, owned = _open(source)
    try:
        decoders = {}
        fast_types = {}  # channel id -> type name for cdr.decode, or None
        type_names = {}  # schema name -> normalized
        for schema, channel, record in _iter_raw(
                stream, None if wanted is None else sorted(wanted)):
            if schema is None:
                continue
            message = None
            if decode:
                decoder = decoders.get(channel.id, False)
                if decoder is False:
                    try:
                        decoder = factory.decoder_for(channel.message_encoding, schema)
                    except Exception as exc:  # the vendored rosidl parser raises many kinds
                        raise BagError(f'{channel.topic}: schema {schema.name!r} does not '
                                       f'parse: {exc}') from exc
                    decoders[channel.id] = decoder
                    fast_types[channel.id] = (_fast_type(channel, schema)
                                              if fast and decoder is not None else None)
                if decoder is None:
                    continue
                fast_type = fast_types[channel.id]
                if fast_type is not None:
                    try:
                        message = cdr.decode(fast_type, record.data)
                    except cdr.CdrError:
                        message = decoder(record.data)
                else:
                    message = decoder(record.data)
            elif not (channel.message_encoding == MessageEncoding.CDR
                      and schema.encoding == SchemaEncoding.ROS2):
                continue
            type_name = type_names.get(schema.name)
            if type_name is None:
                type_name = type_names[schema.name] = _normalized_or_raw(schema.name)
            yield BagMessage(channel.topic, type_name, schema.name, record.log_time,
                             record.publish_time, record.data, message)
    finally:
        if owned:
            stream.close()


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``python -m compliance_planner.bag_io``: write schemas, or list a bag's topics."""
    parser = argparse.ArgumentParser(prog='python -m compliance_planner.bag_io',
                                     description=__doc__.split('\n\n')[0].strip())
    sub = parser.add_subparsers(dest='command', required=True)
    p = sub.add_parser('write-schemas', help='rebuild msg_schemas/ from the installed .msg files')
    p.add_argument('out_dir', nargs='?', default=str(_SCHEMA_DIRS[0]))
    p = sub.add_parser('info', help="list a bag's topics, types and message counts")
    p.add_argument('bag')
    args = parser.parse_args(argv)
    if args.command == 'write-schemas':
        for path in write_schema_files(args.out_dir):
            print(path)
        return 0
    for info in list_topics(args.bag):
        print(f'{info.topic:<48} {info.schema_name:<40} {info.message_count:>8}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
