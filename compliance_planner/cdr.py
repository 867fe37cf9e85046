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
A fast CDR codec for the few message types the offline replay handles in bulk (no rclpy).

mcap-ros2-support decodes and encodes any ``ros2msg`` schema field by field in Python (about
40 us to decode a JointState, 25 us to encode a small Float64MultiArray, 400 us a MarkerArray
of six markers). The planner's bags hold six types, so this module has a hand-written decoder
for each input type (sensor_msgs/JointState, geometry_msgs/PoseArray and PoseStamped,
std_msgs/Float64MultiArray) and an encoder for the outputs (std_msgs/Float64MultiArray,
diagnostic_msgs/DiagnosticArray, visualization_msgs/MarkerArray), for the ROS 2 definitions
committed under ``msg_schemas/``.

Both follow mcap-ros2-support exactly, so that they can stand in for it:

* :func:`decode` reads little-endian CDR (XCDR1, encapsulation ``00 01``) as its reader does:
  alignment relative to the end of the 4-byte encapsulation header, a string of length 0 or 1
  is empty, a float64 sequence is aligned to 8 only when it is not empty. It returns
  :class:`CdrMessage` objects (fields as attributes, sequences as lists, the same Python
  values). Big-endian CDR or data that ends early raise :class:`CdrError`: callers fall back
  to mcap-ros2-support, which reads the former and raises its own error for the latter. An
  encapsulation that is not plain CDR (XCDR2), or data shorter than its 4-byte header, raise
  :class:`CdrEncapsulationError`, which the offline replay does not fall back from
  (:func:`encapsulation_problem`; the node falls back to rclpy, which reads XCDR2).
* :func:`encode` (and :func:`encode_marker_array`, for the node's markers) returns the bytes
  mcap-ros2-support's writer produces for the same message (padding zeroed), or None when
  the message is not one it handles with certainty: only dicts and ``SimpleNamespace``
  objects (e.g. :class:`~compliance_planner.outputs.PlainMessage`) read through their
  ``vars()``, as ``bag_io``'s conversion reads them, with every field present, strings as
  ``str``, integers as ints, floats as real numbers. For None the caller takes the general
  path. A :class:`SerializedArray` (a Float64MultiArray serialized already, what the replay
  publishes) is its own bytes.

test/test_cdr.py checks both byte for byte against mcap-ros2-support and rclpy.serialization
on random messages, test/test_replay_io_codec.py the MarkerArray encoder and the
:class:`SerializedArray` messages.
"""

import array
import struct
from types import SimpleNamespace
from typing import Any, Callable

import numpy as np

JOINT_STATE = 'sensor_msgs/msg/JointState'
POSE_ARRAY = 'geometry_msgs/msg/PoseArray'
POSE_STAMPED = 'geometry_msgs/msg/PoseStamped'
FLOAT64_MULTI_ARRAY = 'std_msgs/msg/Float64MultiArray'
DIAGNOSTIC_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'
MARKER_ARRAY = 'visualization_msgs/msg/MarkerArray'

#: The encapsulation header of little-endian plain CDR (what mcap-ros2-support writes).
HEADER_LE = b'\x00\x01\x00\x00'

_U32 = struct.Struct('<I')
_TIME = struct.Struct('<iI')
_POSE = struct.Struct('<7d')
_DIM_TAIL = struct.Struct('<II')
_U8 = struct.Struct('<B')
_STAMP_AND_LENGTH = struct.Struct('<iII')  # a header's stamp, its frame_id's length
_I32 = struct.Struct('<i')
_POSE_AND_SCALE = struct.Struct('<10d')
_COLOR = struct.Struct('<4f')


class CdrError(ValueError):
    """Raised when bytes are not a message this codec reads (the caller falls back)."""


class CdrEncapsulationError(CdrError):
    """Raised for an encapsulation that is not plain CDR: no decoder here reads it."""


#: CDR encapsulation identifiers (the header's first two bytes), DDS-XTypes 1.3, 7.6.3.1.2.
ENCAPSULATIONS = {
    0x0000: 'CDR_BE', 0x0001: 'CDR_LE', 0x0002: 'PL_CDR_BE', 0x0003: 'PL_CDR_LE',
    0x0006: 'CDR2_BE (XCDR2)', 0x0007: 'CDR2_LE (XCDR2)', 0x0008: 'PL_CDR2_BE (XCDR2)',
    0x0009: 'PL_CDR2_LE (XCDR2)', 0x000a: 'D_CDR2_BE (XCDR2)', 0x000b: 'D_CDR2_LE (XCDR2)',
}


def encapsulation_problem(data: bytes) -> str | None:
    """
    Return why bytes are not plain CDR (XCDR1, ``00 00`` or ``00 01``), or None when they are.

    mcap-ros2-support's reader looks only at the endianness bit, so it would read an XCDR2
    message (``00 07``: 8-byte values aligned to 4) as XCDR1, and wrong; rclpy, in the node,
    reads it right. Such bytes are refused here, by name, rather than decoded wrong.
    """
    if len(data) < 4:
        return f'{len(data)} bytes: shorter than the 4-byte CDR encapsulation header'
    kind = data[0] << 8 | data[1]
    if kind in (0x0000, 0x0001):
        return None
    name = ENCAPSULATIONS.get(kind, 'unknown')
    return (f'CDR encapsulation 0x{kind:04x} ({name}) is not plain CDR (XCDR1, 00 00 or '
            '00 01), which is all the offline decoders read (a live node decodes it with rclpy)')


class CdrMessage(SimpleNamespace):
    """A decoded message: its fields as attributes, nested messages as CdrMessages."""


class SerializedArray:
    """
    A std_msgs/Float64MultiArray held as its CDR bytes, written to a bag as they are.

    What the offline replay publishes on its Float64MultiArray topics
    (:class:`~compliance_planner.outputs.Float64ArrayEncoder`): :attr:`raw` is the whole
    serialized message (encapsulation header included), :attr:`layout` the message's layout
    (attribute access, shared by the messages of a topic), :attr:`data` its values read back
    from the bytes, an ``array.array('d')`` as ``conversions.to_double_array`` makes them.
    :class:`~compliance_planner.bag_io.BagRecorder` writes :attr:`raw` untouched.

    :ivar raw: the CDR bytes.
    :ivar layout: the layout (``dim`` with ``label``, ``size``, ``stride``; ``data_offset``).
    :ivar data_start: offset of the first value in :attr:`raw`.
    """

    __slots__ = ('raw', 'layout', 'data_start')

    def __init__(self, raw: bytes, layout: Any, data_start: int) -> None:
        """Hold the bytes of a message whose values start at ``data_start``."""
        self.raw = raw
        self.layout = layout
        self.data_start = data_start

    @property
    def data(self) -> array.array:
        """Return the values (a new ``array.array('d')``)."""
        out = array.array('d')
        out.frombytes(self.raw[self.data_start:])
        return out

    def __bytes__(self) -> bytes:
        """Return the CDR bytes."""
        return self.raw

    def __repr__(self) -> str:
        """Return the layout and values."""
        return f'SerializedArray(layout={self.layout!r}, data={list(self.data)!r})'


# --- decoding -----------------------------------------------------------------------------


def _string(data: bytes, off: int) -> tuple[str, int]:
    off += -(off - 4) % 4
    (n,) = _U32.unpack_from(data, off)
    off += 4
    if n <= 1:  # serializers differ on whether '' has length 0 or 1
        return '', off + n
    if off + n > len(data):
        raise CdrError('string runs past the end of the data')
    return data[off:off + n - 1].decode('utf-8'), off + n


def _count(data: bytes, off: int) -> tuple[int, int]:
    off += -(off - 4) % 4
    return _U32.unpack_from(data, off)[0], off + 4


def _float64s(data: bytes, off: int) -> tuple[list[float], int]:
    n, off = _count(data, off)
    if not n:
        return [], off
    off += -(off - 4) % 8
    end = off + 8 * n
    if end > len(data):
        raise CdrError('float64 sequence runs past the end of the data')
    return list(struct.unpack_from(f'<{n}d', data, off)), end


def _header(data: bytes, off: int) -> tuple[CdrMessage, int]:
    off += -(off - 4) % 4
    sec, nanosec = _TIME.unpack_from(data, off)
    frame_id, off = _string(data, off + 8)
    return CdrMessage(stamp=CdrMessage(sec=sec, nanosec=nanosec), frame_id=frame_id), off


def _pose(data: bytes, off: int) -> tuple[CdrMessage, int]:
    off += -(off - 4) % 8
    px, py, pz, ox, oy, oz, ow = _POSE.unpack_from(data, off)
    return CdrMessage(position=CdrMessage(x=px, y=py, z=pz),
                      orientation=CdrMessage(x=ox, y=oy, z=oz, w=ow)), off + 56


#: The name sequence of the latest JointState decoded: (start offset, its bytes, the names).
#: A stream of joint states repeats its names; the same bytes at the same offset decode to
#: the same names (alignment depends on the offset), so they are not decoded again.
_last_names: list = [-1, b'', ()]


def _names(data: bytes, off: int) -> tuple[list[str], int]:
    start, raw, names = _last_names
    if off == start and data.startswith(raw, off):
        return list(names), off + len(raw)
    n, end = _count(data, off)
    out = []
    for _ in range(n):
        name, end = _string(data, end)
        out.append(name)
    _last_names[:] = off, data[off:end], tuple(out)
    return out, end


def _joint_state(data: bytes) -> CdrMessage:
    # the header inline: stamp at 4, the frame_id's length at 12 (both aligned already)
    sec, nanosec, n = _STAMP_AND_LENGTH.unpack_from(data, 4)
    off = 16 + n
    if n <= 1:
        frame_id = ''
    elif off > len(data):
        raise CdrError('string runs past the end of the data')
    else:
        frame_id = data[16:off - 1].decode('utf-8')
    names, off = _names(data, off)
    position, off = _float64s(data, off)
    velocity, off = _float64s(data, off)
    effort, off = _float64s(data, off)
    return CdrMessage(header=CdrMessage(stamp=CdrMessage(sec=sec, nanosec=nanosec),
                                        frame_id=frame_id),
                      name=names, position=position, velocity=velocity, effort=effort)


def _pose_array(data: bytes) -> CdrMessage:
    header, off = _header(data, 4)
    n, off = _count(data, off)
    if 56 * n > len(data):
        raise CdrError('pose sequence runs past the end of the data')
    poses = []
    for _ in range(n):
        pose, off = _pose(data, off)
        poses.append(pose)
    return CdrMessage(header=header, poses=poses)


def _pose_stamped(data: bytes) -> CdrMessage:
    header, off = _header(data, 4)
    pose, _ = _pose(data, off)
    return CdrMessage(header=header, pose=pose)


def _float64_multi_array(data: bytes) -> CdrMessage:
    n, off = _count(data, 4)
    if 12 * n > len(data):
        raise CdrError('dimension sequence runs past the end of the data')
    dims = []
    for _ in range(n):
        label, off = _string(data, off)
        off += -(off - 4) % 4
        size, stride = _DIM_TAIL.unpack_from(data, off)
        off += 8
        dims.append(CdrMessage(label=label, size=size, stride=stride))
    data_offset, off = _count(data, off)
    values, _ = _float64s(data, off)
    return CdrMessage(layout=CdrMessage(dim=dims, data_offset=data_offset), data=values)


#: type name -> decoder of the whole serialized message (encapsulation header included).
DECODERS: dict[str, Callable[[bytes], CdrMessage]] = {
    JOINT_STATE: _joint_state,
    POSE_ARRAY: _pose_array,
    POSE_STAMPED: _pose_stamped,
    FLOAT64_MULTI_ARRAY: _float64_multi_array,
}


def decode(type_name: str, data: bytes) -> CdrMessage:
    """
    Decode a serialized message of one of the :data:`DECODERS` types.

    :param type_name: ``pkg/msg/Type``.
    :param data: the CDR bytes, encapsulation header included.
    :return: the message, as mcap-ros2-support decodes it (attribute access, lists).
    :raises CdrError: for another type, another encapsulation than little-endian plain CDR,
        or data that ends early.
    """
    decoder = DECODERS.get(type_name)
    if decoder is None:
        raise CdrError(f'no fast decoder for {type_name}')
    data = bytes(data)
    problem = encapsulation_problem(data)
    if problem is not None:
        raise CdrEncapsulationError(problem)
    if data[1] != 1:
        raise CdrError('big-endian CDR: not for this decoder (mcap-ros2-support reads it)')
    try:
        return decoder(data)
    except (struct.error, UnicodeDecodeError) as exc:
        raise CdrError(str(exc)) from exc


# --- encoding -----------------------------------------------------------------------------


class _NotHandled(Exception):
    """The message is not one the fast encoder handles with certainty."""


def _fields(obj: Any) -> dict:
    """Return the fields of a dict or SimpleNamespace, as bag_io's conversion reads them."""
    if type(obj) is dict:
        return obj
    if isinstance(obj, SimpleNamespace):
        return vars(obj)
    raise _NotHandled


def _get(fields: dict, name: str) -> Any:
    value = fields.get(name)
    if value is None:  # missing (the general path fills defaults)
        raise _NotHandled
    return value


def _put_string(out: bytearray, value: Any) -> None:
    if not isinstance(value, str):
        raise _NotHandled
    raw = value.encode('utf-8')
    out += bytes(-(len(out) - 4) % 4)
    out += _U32.pack(len(raw) + 1)
    out += raw
    out += b'\x00'


def _put_uint32(out: bytearray, value: Any) -> None:
    if not isinstance(value, (int, np.integer)):
        raise _NotHandled
    out += bytes(-(len(out) - 4) % 4)
    out += _U32.pack(int(value))


def _sequence(value: Any) -> list:
    if not isinstance(value, (list, tuple)):
        raise _NotHandled
    return value


def _put_float64s(out: bytearray, values: Any) -> None:
    if isinstance(values, array.array):
        if values.typecode not in ('d', 'f'):  # ('B' is written as bytes, or refused)
            raise _NotHandled
    elif not isinstance(values, (list, tuple, np.ndarray)):
        raise _NotHandled
    arr = np.asarray(values)
    if arr.ndim != 1 or arr.dtype.kind not in 'fiub':
        raise _NotHandled
    out += bytes(-(len(out) - 4) % 4)
    out += _U32.pack(arr.size)
    if arr.size:
        out += bytes(-(len(out) - 4) % 8)
        out += arr.astype('<f8', copy=False).tobytes()


def _put_header(out: bytearray, header: Any) -> None:
    h = _fields(header)
    stamp = _fields(_get(h, 'stamp'))
    sec, nanosec = _get(stamp, 'sec'), _get(stamp, 'nanosec')
    if not (isinstance(sec, (int, np.integer)) and isinstance(nanosec, (int, np.integer))):
        raise _NotHandled
    out += bytes(-(len(out) - 4) % 4)
    out += _TIME.pack(int(sec), int(nanosec))
    _put_string(out, _get(h, 'frame_id'))


def _encode_float64_multi_array(msg: Any) -> bytearray:
    fields = _fields(msg)
    layout = _fields(_get(fields, 'layout'))
    dims = _sequence(_get(layout, 'dim'))
    out = bytearray(HEADER_LE)
    out += _U32.pack(len(dims))
    for dim in dims:
        d = _fields(dim)
        _put_string(out, _get(d, 'label'))
        _put_uint32(out, _get(d, 'size'))
        _put_uint32(out, _get(d, 'stride'))
    _put_uint32(out, _get(layout, 'data_offset'))
    _put_float64s(out, _get(fields, 'data'))
    return out


def _encode_diagnostic_array(msg: Any) -> bytearray:
    fields = _fields(msg)
    out = bytearray(HEADER_LE)
    _put_header(out, _get(fields, 'header'))
    statuses = _sequence(_get(fields, 'status'))
    _put_uint32(out, len(statuses))
    for status in statuses:
        s = _fields(status)
        level = _get(s, 'level')
        if not isinstance(level, (int, np.integer)):
            raise _NotHandled
        out += _U8.pack(int(level))
        _put_string(out, _get(s, 'name'))
        _put_string(out, _get(s, 'message'))
        _put_string(out, _get(s, 'hardware_id'))
        values = _sequence(_get(s, 'values'))
        _put_uint32(out, len(values))
        for kv in values:
            k = _fields(kv)
            _put_string(out, _get(k, 'key'))
            _put_string(out, _get(k, 'value'))
    return out


def _put_int32(out: bytearray, value: Any) -> None:
    if not isinstance(value, (int, np.integer)):
        raise _NotHandled
    out += bytes(-(len(out) - 4) % 4)
    out += _I32.pack(int(value))


def _reals(obj: Any, names: tuple[str, ...]) -> list:
    """Return the float fields of a message, each a real number (else _NotHandled)."""
    fields = _fields(obj)
    values = [_get(fields, name) for name in names]
    for v in values:
        if not isinstance(v, (float, int, np.floating, np.integer)):
            raise _NotHandled
    return values


#: The Marker fields the node leaves at their defaults: a marker that sets any of them is
#: not handled (the general encoder fills the defaults of the absent ones from the schema).
_MARKER_DEFAULTED = ('lifetime', 'frame_locked', 'points', 'colors', 'texture_resource',
                     'texture', 'uv_coordinates', 'text', 'mesh_resource', 'mesh_file',
                     'mesh_use_embedded_materials')
_XYZ = ('x', 'y', 'z')
_XYZW = ('x', 'y', 'z', 'w')
_RGBA = ('r', 'g', 'b', 'a')


def _marker_defaults() -> bytes:
    """
    Return the bytes of the defaulted Marker fields, from a 4-aligned offset.

    They follow the colour (four float32), so they always start 4-aligned, and hold nothing
    aligned to 8: the same bytes for every marker.
    """
    out = bytearray(HEADER_LE)
    _put_int32(out, 0)  # lifetime: builtin_interfaces/Duration
    _put_uint32(out, 0)
    out += _U8.pack(0)  # frame_locked
    _put_uint32(out, 0)  # points[]
    _put_uint32(out, 0)  # colors[]
    _put_string(out, '')  # texture_resource
    _put_header(out, {'stamp': {'sec': 0, 'nanosec': 0}, 'frame_id': ''})  # texture
    _put_string(out, '')  # texture.format
    _put_uint32(out, 0)  # texture.data[]
    _put_uint32(out, 0)  # uv_coordinates[]
    _put_string(out, '')  # text
    _put_string(out, '')  # mesh_resource
    _put_string(out, '')  # mesh_file.filename
    _put_uint32(out, 0)  # mesh_file.data[]
    out += _U8.pack(0)  # mesh_use_embedded_materials
    return bytes(out[len(HEADER_LE):])


_MARKER_TAIL = _marker_defaults()


def _put_marker(out: bytearray, marker: Any) -> None:
    m = _fields(marker)
    for name in _MARKER_DEFAULTED:
        if m.get(name) is not None:
            raise _NotHandled
    _put_header(out, _get(m, 'header'))
    _put_string(out, _get(m, 'ns'))
    _put_int32(out, _get(m, 'id'))
    _put_int32(out, _get(m, 'type'))
    _put_int32(out, _get(m, 'action'))
    pose = _fields(_get(m, 'pose'))
    values = (_reals(_get(pose, 'position'), _XYZ) + _reals(_get(pose, 'orientation'), _XYZW)
              + _reals(_get(m, 'scale'), _XYZ))
    color = _reals(_get(m, 'color'), _RGBA)
    out += bytes(-(len(out) - 4) % 8)
    out += _POSE_AND_SCALE.pack(*values)  # Pose and Vector3: float64s, 8-aligned, 80 bytes
    out += _COLOR.pack(*color)
    out += _MARKER_TAIL


def _encode_marker_array(msg: Any) -> bytearray:
    fields = _fields(msg)
    markers = _sequence(_get(fields, 'markers'))
    out = bytearray(HEADER_LE)
    out += _U32.pack(len(markers))
    for marker in markers:
        _put_marker(out, marker)
    return out


#: type name -> encoder of a dict or SimpleNamespace message (raises _NotHandled).
ENCODERS: dict[str, Callable[[Any], bytearray]] = {
    FLOAT64_MULTI_ARRAY: _encode_float64_multi_array,
    DIAGNOSTIC_ARRAY: _encode_diagnostic_array,
}


def encode(type_name: str, msg: Any) -> bytes | None:
    """
    Return a message serialized as mcap-ros2-support's writer does, or None.

    :param type_name: ``pkg/msg/Type``.
    :param msg: a dict or SimpleNamespace message (nested fields alike), or a
        :class:`SerializedArray` (its bytes, for a Float64MultiArray).
    :return: the CDR bytes, or None when the type or the message is not one this encoder
        handles with certainty (then use the general encoder).
    """
    if type(msg) is SerializedArray:  # serialized already
        return msg.raw if type_name == FLOAT64_MULTI_ARRAY else None
    encoder = ENCODERS.get(type_name)
    if encoder is None:
        return None
    try:
        return bytes(encoder(msg))
    except (_NotHandled, struct.error, OverflowError, UnicodeEncodeError):
        return None


def encode_marker_array(msg: Any) -> bytes | None:
    """
    Return a visualization_msgs/MarkerArray serialized as mcap-ros2-support's writer does, or None.

    The node's markers (:func:`compliance_planner.outputs.markers_message`): every marker
    with its header, ``ns``, ``id``, ``type``, ``action``, ``pose``, ``scale`` and ``color``
    set, the other fields absent (their defaults); as :func:`encode`, only dicts and
    ``SimpleNamespace`` objects with strings as ``str``, integers as ints and floats as real
    numbers, else None. (Not one of :data:`ENCODERS`: :func:`encode` leaves MarkerArrays to
    the general encoder.)

    :param msg: a dict or SimpleNamespace MarkerArray (nested fields alike).
    :return: the CDR bytes, or None.
    """
    try:
        return bytes(_encode_marker_array(msg))
    except (_NotHandled, struct.error, OverflowError, UnicodeEncodeError):
        return None


__all__ = ['CdrError', 'CdrMessage', 'decode', 'DECODERS', 'encode', 'encode_marker_array',
           'ENCODERS', 'HEADER_LE', 'MARKER_ARRAY', 'SerializedArray']
