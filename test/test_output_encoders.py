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

"""The node's serialized outputs: byte for byte what rclpy serializes for the same message."""

import compliance_planner.outputs as outputs
import numpy as np
from numpy.testing import assert_array_equal
import pytest

serialization = pytest.importorskip('rclpy.serialization')
std_msgs = pytest.importorskip('std_msgs.msg')


def _serialized_by_rclpy(template, values):
    msg = std_msgs.Float64MultiArray()
    msg.layout = template.layout
    msg.data = [float(v) for v in np.asarray(values).reshape(-1)]
    return serialization.serialize_message(msg)


def assert_same_message_bytes(ours, theirs):
    """
    Equal bytes, except alignment padding: zeros in ours, left unset by rclpy's serializer.

    Then two independent decoders (rclpy's and mcap-ros2-support's) read the same message from
    both.
    """
    assert len(ours) == len(theirs)
    diff = [i for i, (a, b) in enumerate(zip(ours, theirs)) if a != b]
    assert all(ours[i] == 0 for i in diff), diff
    a = serialization.deserialize_message(ours, std_msgs.Float64MultiArray)
    b = serialization.deserialize_message(theirs, std_msgs.Float64MultiArray)
    assert a == b
    decode = _mcap_decoder()
    a, b = decode(ours), decode(theirs)
    assert [(d.label, d.size, d.stride) for d in a.layout.dim] == [
        (d.label, d.size, d.stride) for d in b.layout.dim]
    assert np.asarray(a.data).tobytes() == np.asarray(b.data).tobytes()


def _mcap_decoder():
    from compliance_planner.bag_io import load_schema_text
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory
    schema = Schema(id=1, name='std_msgs/msg/Float64MultiArray', encoding='ros2msg',
                    data=load_schema_text('std_msgs/msg/Float64MultiArray').encode())
    return DecoderFactory().decoder_for('cdr', schema)


@pytest.mark.parametrize('joints', [('a',), ('j0', 'j1', 'j2', 'j3'),
                                    tuple(f'q{i}' for i in range(7))])
def test_finger_encoders_equal_rclpy_serialization(joints):
    rng = np.random.default_rng(len(joints))
    kit = outputs.rclpy_kit()
    enc = outputs.FingerEncoders(kit, joints, serialization.serialize_message)
    templates = outputs.FingerMessages(kit, joints)
    n = len(joints)
    for _ in range(20):
        values = (rng.normal(size=(3, 3)) * 1e3, rng.normal(size=(n, n)),
                  np.abs(rng.normal(size=n)))
        got = enc.encode(*values)
        for data, template, v in zip(got, (templates.stiffness, templates.joint_stiffness,
                                           templates.diagonal), values):
            assert_same_message_bytes(data, _serialized_by_rclpy(template, v))
            back = serialization.deserialize_message(data, std_msgs.Float64MultiArray)
            assert_array_equal(np.asarray(back.data), np.asarray(v).reshape(-1))
            assert [d.label for d in back.layout.dim] == [d.label for d in
                                                          template.layout.dim]


def test_achieved_encoder_and_special_values():
    kit = outputs.rclpy_kit()
    enc = outputs.Float64ArrayEncoder(outputs.achieved_message(kit), 36,
                                      serialization.serialize_message)
    values = np.arange(36.0).reshape(6, 6) - 17.5
    values[0, 0], values[1, 1] = 1e-310, -0.0  # subnormal and signed zero survive
    assert_same_message_bytes(enc.encode(values),
                              _serialized_by_rclpy(outputs.achieved_message(kit), values))
    back = serialization.deserialize_message(enc.encode(values), std_msgs.Float64MultiArray)
    assert np.asarray(back.data).tobytes() == values.tobytes()


def test_encoder_rejects_another_size():
    kit = outputs.rclpy_kit()
    enc = outputs.Float64ArrayEncoder(outputs.achieved_message(kit), 36,
                                      serialization.serialize_message)
    with pytest.raises(ValueError, match='expected 36 values, got 35'):
        enc.encode(np.zeros(35))


def test_encoder_refuses_a_serialization_that_does_not_end_with_the_data():
    kit = outputs.rclpy_kit()

    def trailing_byte(msg):
        return serialization.serialize_message(msg) + b'\0'

    with pytest.raises(ValueError, match='does not end with its data'):
        outputs.Float64ArrayEncoder(outputs.achieved_message(kit), 36, trailing_byte)
