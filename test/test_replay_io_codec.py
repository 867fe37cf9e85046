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
The replay's message encoding: serialized steps, the markers encoder, the JointState decoder.

``StepMessages.serialized`` against ``StepMessages.messages`` (the same topics, layouts and
values; the bytes ``cdr.encode`` makes of the messages), ``cdr.encode_marker_array`` against
mcap-ros2-support's encoder on random markers and on the replay's own, and the inline
JointState header of the fast decoder against mcap-ros2-support's decoder.
"""

from pathlib import Path
from types import SimpleNamespace

import compliance_planner.bag_io as bag_io
import compliance_planner.cdr as cdr
import compliance_planner.outputs as outputs
from compliance_planner.outputs import PlainMessage
import compliance_planner.replay as replay
from hypothesis import given, settings, strategies as st
from mcap_ros2._dynamic import generate_dynamic, serialize_dynamic
import numpy as np
import pytest
from test_cdr import _namespace  # a dict message as nested PlainMessages

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / 'test' / 'data'
PARAMS = ROOT / 'config' / 'allegro_right.yaml'


def _encoder(type_name):
    return serialize_dynamic(type_name, bag_io.load_schema_text(type_name))[type_name]


def _decoder(type_name):
    return generate_dynamic(type_name, bag_io.load_schema_text(type_name))[type_name]


MARKERS = _encoder(cdr.MARKER_ARRAY)


def _reference(msg) -> bytes:
    """Return mcap-ros2-support's bytes, through bag_io's conversion as BagRecorder does."""
    return MARKERS(bag_io._plain(msg))


# --- the markers encoder -------------------------------------------------------------------

floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
float32s = st.floats(allow_nan=True, allow_infinity=True, width=32)
text = st.text(alphabet=st.characters(blacklist_categories=('Cs',), blacklist_characters='\0'),
               max_size=12)
int32 = st.integers(-2 ** 31, 2 ** 31 - 1)
xyz = st.fixed_dictionaries({'x': floats, 'y': floats, 'z': floats})
markers = st.fixed_dictionaries({
    'header': st.fixed_dictionaries({
        'stamp': st.fixed_dictionaries({'sec': int32, 'nanosec': st.integers(0, 2 ** 32 - 1)}),
        'frame_id': text}),
    'ns': text, 'id': int32, 'type': int32, 'action': int32,
    'pose': st.fixed_dictionaries({
        'position': xyz,
        'orientation': st.fixed_dictionaries({'x': floats, 'y': floats, 'z': floats,
                                              'w': floats})}),
    'scale': xyz,
    'color': st.fixed_dictionaries({'r': float32s, 'g': float32s, 'b': float32s,
                                    'a': float32s}),
})
marker_arrays = st.fixed_dictionaries({'markers': st.lists(markers, max_size=5)})


@settings(max_examples=150, deadline=None)
@given(marker_arrays)
def test_marker_array_bytes_are_mcap_ros2s(msg):
    """Dicts and PlainMessages of the node's shape: mcap-ros2-support's bytes, byte for byte."""
    expected = _reference(msg)
    assert cdr.encode_marker_array(msg) == expected
    assert cdr.encode_marker_array(_namespace(msg)) == expected


def test_marker_array_takes_numpy_scalars():
    """Numpy floats and ints, as a message may hold them, encode as their Python values."""
    marker = {'header': {'stamp': {'sec': np.int64(3), 'nanosec': 4}, 'frame_id': 'palm'},
              'ns': 'achieved', 'id': np.int32(2), 'type': 2, 'action': 0,
              'pose': {'position': {'x': np.float64(0.1), 'y': 0.2, 'z': -0.0},
                       'orientation': {'x': 0.0, 'y': np.float32(0.5), 'z': 0.0, 'w': 1}},
              'scale': {'x': 1e-3, 'y': np.nan, 'z': np.inf},
              'color': {'r': 0.1, 'g': np.float64(0.2), 'b': 1.0, 'a': 0.35}}
    msg = {'markers': [marker, dict(marker, ns='ünïcode', id=-1)]}
    assert cdr.encode_marker_array(msg) == _reference(msg)


def _good_marker() -> dict:
    return {'header': {'stamp': {'sec': 1, 'nanosec': 2}, 'frame_id': 'palm'},
            'ns': 'desired', 'id': 0, 'type': 2, 'action': 0,
            'pose': {'position': {'x': 0.0, 'y': 0.0, 'z': 0.0},
                     'orientation': {'x': 0.0, 'y': 0.0, 'z': 0.0, 'w': 1.0}},
            'scale': {'x': 0.1, 'y': 0.1, 'z': 0.1},
            'color': {'r': 0.2, 'g': 0.4, 'b': 1.0, 'a': 0.35}}


@pytest.mark.parametrize('change', [
    lambda m: m.update(points=[{'x': 1.0, 'y': 0.0, 'z': 0.0}]),  # a defaulted field set
    lambda m: m.update(lifetime={'sec': 1, 'nanosec': 0}),
    lambda m: m.update(text='label'),
    lambda m: m.update(frame_locked=True),
    lambda m: m.pop('scale'),  # a field missing (the general encoder fills its default)
    lambda m: m['pose'].pop('orientation'),
    lambda m: m['pose']['orientation'].pop('w'),
    lambda m: m.update(id=1.0),  # not an int
    lambda m: m.update(ns=b'desired'),  # not a str
    lambda m: m['color'].update(r='0.2'),  # not a number
    lambda m: m['pose']['position'].update(x=None),
    lambda m: m.update(id=2 ** 31),  # out of int32
])
def test_marker_array_leaves_other_messages_to_the_general_encoder(change):
    """Anything but the node's markers returns None (BagRecorder then takes mcap-ros2)."""
    marker = _good_marker()
    assert cdr.encode_marker_array({'markers': [marker]}) == _reference({'markers': [marker]})
    change(marker)
    assert cdr.encode_marker_array({'markers': [marker]}) is None
    assert cdr.encode_marker_array({'markers': 'x'}) is None
    assert cdr.encode_marker_array({}) is None
    assert cdr.encode_marker_array(object()) is None


def test_encode_still_leaves_marker_arrays_alone():
    """encode() is not the markers' entry point: MarkerArrays stay None there."""
    assert cdr.encode(cdr.MARKER_ARRAY, {'markers': [_good_marker()]}) is None


# --- the replay's messages -----------------------------------------------------------------


class _Steps(replay.OfflineNode):
    """An OfflineNode that also builds each step's messages the old way (PlainMessages)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.pairs = []  # (serialized, messages(fresh=True)) per step

    def _publish(self, out, t_ns):
        dampings = self.damping.compute_step(out.fingers)
        plain = self._messages.messages(out, fresh=True, dampings=dampings)
        self.damping.compute_step = lambda fingers: dampings  # the same dampings again
        try:
            start = len(self._out)
            super()._publish(out, t_ns)
        finally:
            del self.damping.compute_step
        self.pairs.append((self._out[start:], plain))


def _run(name, node_class=replay.OfflineNode):
    node = node_class(PARAMS)
    summary, inputs, _ = replay.read_inputs(DATA / f'{name}.mcap')
    produced = node.run(inputs)
    return node, produced


@pytest.mark.parametrize('name', ['sphere_grasp', 'contact_loss'])
def test_serialized_steps_are_the_plain_messages_encoded(name):
    """Each step: the topics of messages(fresh=True), its layouts and values, cdr's bytes."""
    node, _ = _run(name, _Steps)
    assert node.pairs
    for sent, plain in node.pairs:
        assert [t for t, _, _ in sent] == [outputs.resolve_topic(t, node.node_name)
                                           for t, _ in plain]
        for (_, _, ours), (_, msg) in zip(sent, plain):
            assert type(ours) is cdr.SerializedArray
            assert ours.raw == cdr.encode(cdr.FLOAT64_MULTI_ARRAY, msg)
            assert bytes(ours) == ours.raw
            assert ours.data.tobytes() == msg.data.tobytes()  # array('d'), bits included
            assert ours.data.typecode == 'd'
            assert [(d.label, d.size, d.stride) for d in ours.layout.dim] == [
                (d.label, d.size, d.stride) for d in msg.layout.dim]
            assert ours.layout.data_offset == msg.layout.data_offset == 0


def test_serialized_falls_back_to_plain_messages_for_other_sizes():
    """A finger whose arrays do not have their layout's sizes gets messages(fresh=True)'s."""
    joints = {'index': ('a', 'b'), 'thumb': ('c', 'd', 'e')}
    steps = outputs.StepMessages(outputs.plain_kit(), joints)

    def finger(name, n, size):
        return SimpleNamespace(finger=name, stiffness=np.arange(9.0).reshape(3, 3),
                               joint_stiffness=np.ones((size, size)),
                               joint_stiffness_diagonal=np.ones(n))

    out = SimpleNamespace(fingers=[finger('index', 2, 2), finger('thumb', 3, 2)],
                          achieved_stiffness=np.eye(6))
    damping = SimpleNamespace(fingertip_damping=np.eye(3), joint_damping=np.eye(2),
                              joint_damping_diagonal=np.ones(2))
    got = steps.serialized(out, dampings={'index': damping, 'thumb': None})
    want = steps.messages(out, fresh=True, dampings={'index': damping, 'thumb': None})
    assert [t for t, _ in got] == [t for t, _ in want]
    kinds = [type(m) for _, m in got]
    assert kinds[:3] == [cdr.SerializedArray] * 3  # index: sizes as its layouts
    assert kinds[3:6] == [PlainMessage] * 3  # thumb: a 2x2 joint stiffness for 3 joints
    assert kinds[6:] == [cdr.SerializedArray] * 4  # index's damping, achieved
    for (_, a), (_, b) in zip(got, want):
        assert cdr.encode(cdr.FLOAT64_MULTI_ARRAY, a) == cdr.encode(cdr.FLOAT64_MULTI_ARRAY, b)


def test_the_replays_markers_are_mcap_ros2s_bytes():
    """Every MarkerArray the offline node builds (a finger out of contact too) encodes fast."""
    node, produced = _run('contact_loss')
    marker_msgs = [m for t, _, m in produced if t.endswith('/markers')]
    assert marker_msgs
    for msg in marker_msgs:
        data = cdr.encode_marker_array(msg)
        assert data is not None and data == _reference(msg)


# --- the JointState decoder ----------------------------------------------------------------


@pytest.mark.parametrize('frame_id', ['', 'a', 'palm_link', 'ünï'])
def test_joint_state_header_decodes_as_mcap_ros2(frame_id):
    """The inline header (stamp, frame_id) reads as mcap-ros2-support's decoder reads it."""
    encode, decode = _encoder(cdr.JOINT_STATE), _decoder(cdr.JOINT_STATE)
    msg = {'header': {'stamp': {'sec': -5, 'nanosec': 7}, 'frame_id': frame_id},
           'name': ['j0', 'j1'], 'position': [0.5, np.nan], 'velocity': [], 'effort': [1.0]}
    data = encode(msg)
    ours, theirs = cdr.decode(cdr.JOINT_STATE, data), decode(data)
    assert ours.header.frame_id == theirs.header.frame_id == frame_id
    assert (ours.header.stamp.sec, ours.header.stamp.nanosec) == (-5, 7)
    assert ours.name == list(theirs.name)
    assert np.asarray(ours.position).tobytes() == np.asarray(theirs.position).tobytes()
    assert ours.velocity == [] and ours.effort == [1.0]
    with pytest.raises(cdr.CdrError):
        cdr.decode(cdr.JOINT_STATE, data[:14])  # ends in the header
    if len(frame_id) > 1:
        with pytest.raises(cdr.CdrError):
            cdr.decode(cdr.JOINT_STATE, data[:17])  # ends in the frame_id
