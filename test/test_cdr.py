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
The fast CDR codec against mcap-ros2-support and rclpy.serialization, on random messages.

Decoding: bytes written by mcap-ros2-support's encoder and by rclpy (whose padding bytes are
not zeroed) decode to the values mcap-ros2-support's decoder returns, float bits included.
Encoding: the bytes are mcap-ros2-support's, byte for byte; messages the encoder does not
handle with certainty give None.
"""

import array
import math
import struct
from types import SimpleNamespace

import compliance_planner.bag_io as bag_io
import compliance_planner.cdr as cdr
from compliance_planner.outputs import PlainMessage
from hypothesis import given, settings, strategies as st
from mcap_ros2._dynamic import generate_dynamic, serialize_dynamic
import numpy as np
import pytest

TYPES = (cdr.JOINT_STATE, cdr.POSE_ARRAY, cdr.POSE_STAMPED, cdr.FLOAT64_MULTI_ARRAY,
         cdr.DIAGNOSTIC_ARRAY)


def _codec(type_name):
    text = bag_io.load_schema_text(type_name)
    return (serialize_dynamic(type_name, text)[type_name],
            generate_dynamic(type_name, text)[type_name])


CODECS = {t: _codec(t) for t in TYPES}


def _reference_encode(type_name, msg) -> bytes:
    """Return mcap-ros2-support's bytes, through bag_io's conversion as BagRecorder does."""
    return CODECS[type_name][0](bag_io._plain(msg))


def _reference_decode(type_name, data):
    return CODECS[type_name][1](data)


def _plain(v):
    """Return a decoded message as nested dicts and lists, floats as their bits."""
    if isinstance(v, float):
        return ('f', struct.pack('<d', v))
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    slots = getattr(type(v), '__slots__', None)
    if slots and not isinstance(v, (str, bytes)):
        return {k: _plain(getattr(v, k)) for k in slots}
    if isinstance(v, SimpleNamespace):
        return {k: _plain(x) for k, x in vars(v).items()}
    return v


# --- strategies ----------------------------------------------------------------------------

floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
text = st.text(alphabet=st.characters(blacklist_categories=('Cs',), blacklist_characters='\0'),
               max_size=12)
uint32 = st.integers(0, 2 ** 32 - 1)
stamps = st.fixed_dictionaries({'sec': st.integers(-2 ** 31, 2 ** 31 - 1), 'nanosec': uint32})
headers = st.fixed_dictionaries({'stamp': stamps, 'frame_id': text})
points = st.fixed_dictionaries({'x': floats, 'y': floats, 'z': floats})
quaternions = st.fixed_dictionaries({'x': floats, 'y': floats, 'z': floats, 'w': floats})
poses = st.fixed_dictionaries({'position': points, 'orientation': quaternions})
float_lists = st.lists(floats, max_size=9)

MESSAGES = {
    cdr.JOINT_STATE: st.fixed_dictionaries({
        'header': headers, 'name': st.lists(text, max_size=5), 'position': float_lists,
        'velocity': float_lists, 'effort': float_lists}),
    cdr.POSE_ARRAY: st.fixed_dictionaries({'header': headers,
                                           'poses': st.lists(poses, max_size=4)}),
    cdr.POSE_STAMPED: st.fixed_dictionaries({'header': headers, 'pose': poses}),
    cdr.FLOAT64_MULTI_ARRAY: st.fixed_dictionaries({
        'layout': st.fixed_dictionaries({
            'dim': st.lists(st.fixed_dictionaries({'label': text, 'size': uint32,
                                                   'stride': uint32}), max_size=3),
            'data_offset': uint32}),
        'data': float_lists}),
    cdr.DIAGNOSTIC_ARRAY: st.fixed_dictionaries({
        'header': headers,
        'status': st.lists(st.fixed_dictionaries({
            'level': st.integers(0, 255), 'name': text, 'message': text, 'hardware_id': text,
            'values': st.lists(st.fixed_dictionaries({'key': text, 'value': text}),
                               max_size=3)}), max_size=3)}),
}


def _namespace(v):
    """Return a dict message as nested PlainMessages (what the replay builds)."""
    if isinstance(v, dict):
        return PlainMessage(**{k: _namespace(x) for k, x in v.items()})
    if isinstance(v, list):
        return [_namespace(x) for x in v]
    return v


# --- decoding ------------------------------------------------------------------------------


@pytest.mark.parametrize('type_name', sorted(cdr.DECODERS))
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_decode_matches_mcap_ros2(type_name, data):
    """Every value (float bits included) as mcap-ros2-support's decoder returns it."""
    msg = data.draw(MESSAGES[type_name])
    raw = _reference_encode(type_name, msg)
    assert _plain(cdr.decode(type_name, raw)) == _plain(_reference_decode(type_name, raw))


def _rclpy_class(namespaces, name):
    import importlib
    return getattr(importlib.import_module('.'.join(namespaces)), name)


def _fill(out, msg: dict):
    """Set an rclpy message's fields from a dict message, nested messages included."""
    for (field, _), slot in zip(out.get_fields_and_field_types().items(), out.SLOT_TYPES):
        value = msg[field]
        if isinstance(value, dict):
            _fill(getattr(out, field), value)
        elif isinstance(value, list) and value and isinstance(value[0], dict):
            cls = _rclpy_class(slot.value_type.namespaces, slot.value_type.name)
            setattr(out, field, [_fill(cls(), v) for v in value])
        else:
            setattr(out, field, value)
    return out


def _rclpy_message(type_name, msg):
    """Build the rclpy message of a dict message."""
    pkg, _, name = type_name.split('/')
    return _fill(_rclpy_class([pkg, 'msg'], name)(), msg)


@pytest.mark.parametrize('type_name', sorted(cdr.DECODERS))
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_decode_reads_rclpy_serialization(type_name, data):
    """Bytes from rclpy (uninitialised padding) decode as mcap-ros2-support decodes them."""
    from rclpy.serialization import serialize_message
    msg = data.draw(MESSAGES[type_name])
    raw = serialize_message(_rclpy_message(type_name, msg))
    assert _plain(cdr.decode(type_name, raw)) == _plain(_reference_decode(type_name, raw))


def test_decode_refuses_what_it_cannot_read():
    """Short data, big-endian CDR and other types raise CdrError (the caller falls back)."""
    raw = _reference_encode(cdr.JOINT_STATE, {
        'header': {'stamp': {'sec': 1, 'nanosec': 2}, 'frame_id': 'f'}, 'name': ['a', 'b'],
        'position': [1.0, 2.0], 'velocity': [], 'effort': []})
    for cut in range(len(raw) - 1):
        with pytest.raises(cdr.CdrError):
            cdr.decode(cdr.JOINT_STATE, raw[:cut])
    with pytest.raises(cdr.CdrError):
        cdr.decode(cdr.JOINT_STATE, b'\x00\x00\x00\x00' + raw[4:])
    with pytest.raises(cdr.CdrError):
        cdr.decode(bag_io.MARKER_ARRAY, raw)


def test_repeated_joint_names_are_decoded_again_when_they_change():
    """The name cache of joint states holds only while the bytes are the same."""
    def raw(names, frame=''):
        return _reference_encode(cdr.JOINT_STATE, {
            'header': {'stamp': {'sec': 1, 'nanosec': 2}, 'frame_id': frame}, 'name': names,
            'position': [0.5] * len(names), 'velocity': [], 'effort': []})
    a = cdr.decode(cdr.JOINT_STATE, raw(['j0', 'j1']))
    a.name.append('mutated')  # the caller's list: the cache is not affected
    for names, frame in ((['j0', 'j1'], ''), (['j0', 'j2'], ''), (['j0', 'j1'], 'abcd'),
                         (['j0', 'j1', 'j3'], ''), ([], '')):
        msg = cdr.decode(cdr.JOINT_STATE, raw(names, frame))
        assert msg.name == names and msg.header.frame_id == frame
        assert msg.position == [0.5] * len(names)


# --- encoding ------------------------------------------------------------------------------


@pytest.mark.parametrize('type_name', sorted(cdr.ENCODERS))
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_encode_matches_mcap_ros2_bytes(type_name, data):
    """Dicts and PlainMessages encode to mcap-ros2-support's bytes exactly."""
    msg = data.draw(MESSAGES[type_name])
    expected = _reference_encode(type_name, msg)
    assert cdr.encode(type_name, msg) == expected
    assert cdr.encode(type_name, _namespace(msg)) == expected


@settings(max_examples=100, deadline=None)
@given(values=st.lists(floats, max_size=9),
       form=st.sampled_from(['list', 'tuple', 'ndarray', 'array_d', 'float32', 'ints']))
def test_encode_float64_data_in_every_form(values, form):
    """list, tuple, numpy and array.array data encode as the general path does."""
    if form == 'float32':
        with np.errstate(over='ignore'):
            values = [float(np.float32(v)) for v in values]
    if form == 'ints':
        values = [int(v) if math.isfinite(v) and abs(v) < 2 ** 62 else 7 for v in values]
    data = {'list': list, 'tuple': tuple, 'ndarray': np.array, 'ints': list,
            'array_d': lambda v: array.array('d', v),
            'float32': lambda v: array.array('f', v)}[form](values)
    msg = PlainMessage(layout=PlainMessage(dim=[], data_offset=0), data=data)
    encoded = cdr.encode(cdr.FLOAT64_MULTI_ARRAY, msg)
    assert encoded is not None
    assert encoded == _reference_encode(cdr.FLOAT64_MULTI_ARRAY, msg)


def test_encode_leaves_the_doubtful_to_the_general_path():
    """Missing fields, non-str strings, floats as ints, bytes data, other types: None."""
    good = {'layout': {'dim': [{'label': 'x', 'size': 1, 'stride': 1}], 'data_offset': 0},
            'data': [1.0]}
    assert cdr.encode(cdr.FLOAT64_MULTI_ARRAY, good) is not None
    bad = [
        {'layout': good['layout']},
        {'layout': {'dim': [{'label': 3, 'size': 1, 'stride': 1}], 'data_offset': 0},
         'data': [1.0]},
        {'layout': {'dim': [{'label': 'x', 'size': 1.5, 'stride': 1}], 'data_offset': 0},
         'data': [1.0]},
        {'layout': {'dim': [], 'data_offset': 2 ** 32}, 'data': [1.0]},
        {'layout': good['layout'], 'data': b'\x00' * 8},
        {'layout': good['layout'], 'data': ['1.0']},
        {'layout': good['layout'], 'data': [None]},
        {'layout': good['layout'], 'data': np.zeros((2, 2))},
        {'layout': good['layout'], 'data': array.array('B', [1])},
    ]
    for msg in bad:
        assert cdr.encode(cdr.FLOAT64_MULTI_ARRAY, msg) is None, msg
    assert cdr.encode(bag_io.MARKER_ARRAY, {'markers': []}) is None
    assert cdr.encode(cdr.JOINT_STATE, {}) is None
    assert cdr.encode(cdr.FLOAT64_MULTI_ARRAY, object()) is None


def test_recorder_writes_the_same_bag_with_and_without_the_fast_encoder(monkeypatch):
    """A BagRecorder's file is byte-identical when every message takes the general path."""
    import io
    msgs = [
        ('/fingers/index/stiffness', _namespace({
            'layout': {'dim': [{'label': 'x,y,z', 'size': 3, 'stride': 9},
                               {'label': 'x,y,z', 'size': 3, 'stride': 3}], 'data_offset': 0},
            'data': array.array('d', np.arange(9.0))})),
        ('/fingers/index/joint_stiffness_diagonal', np.array([1.0, 2.0, 3.0])),
        ('/diagnostics', _namespace({
            'header': {'stamp': {'sec': 3, 'nanosec': 4}, 'frame_id': ''},
            'status': [{'level': 1, 'name': 'n', 'message': 'm', 'hardware_id': 'h',
                        'values': [{'key': 'k', 'value': 'v'}]}]})),
    ]

    def write() -> bytes:
        out = io.BytesIO()
        with bag_io.BagRecorder(out, compression='none') as rec:
            for t, (topic, msg) in enumerate(msgs):
                rec.write(topic, msg, 1000 + t)
        return out.getvalue()

    fast = write()
    monkeypatch.setattr(cdr, 'encode', lambda type_name, msg: None)
    assert write() == fast


def test_serialized_array_bytes_are_only_a_float64_multi_arrays():
    """
    A SerializedArray is its bytes as a Float64MultiArray and nothing else.

    For another type :func:`cdr.encode` returns None (the general path then refuses it), never
    the array's bytes under another type's schema.
    """
    raw = _reference_encode(cdr.FLOAT64_MULTI_ARRAY, {
        'layout': {'dim': [], 'data_offset': 0}, 'data': [1.0, 2.0]})
    msg = cdr.SerializedArray(raw, SimpleNamespace(dim=[], data_offset=0), len(raw) - 16)
    assert list(msg.data) == [1.0, 2.0]
    assert cdr.encode(cdr.FLOAT64_MULTI_ARRAY, msg) == raw
    for type_name in (cdr.DIAGNOSTIC_ARRAY, cdr.MARKER_ARRAY, cdr.JOINT_STATE):
        assert cdr.encode(type_name, msg) is None, type_name
