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

"""Message <-> numpy conversions: attribute access on fakes, and real messages when importable."""

import array
from types import SimpleNamespace as NS

import compliance_planner.conversions as conv
from compliance_planner.errors import InputError, ShapeError
import numpy as np
from numpy.testing import assert_array_equal
import pytest


def fake_pose(p, q):
    return NS(position=NS(x=p[0], y=p[1], z=p[2]),
              orientation=NS(x=q[0], y=q[1], z=q[2], w=q[3]))


def fake_header(frame='palm_link', sec=3, nanosec=5):
    return NS(frame_id=frame, stamp=NS(sec=sec, nanosec=nanosec))


def test_pose_array_from_fake_keeps_nan_rows():
    msg = NS(header=fake_header(), poses=[fake_pose((1, 2, 3), (0, 0, 0, 1)),
                                          fake_pose((np.nan, 0, 0), (0, 0, 1, 0))])
    d = conv.pose_array_to_numpy(msg)
    assert d.frame_id == 'palm_link' and d.stamp_ns == 3_000_000_005
    assert_array_equal(d.positions[0], [1.0, 2.0, 3.0])
    assert np.isnan(d.positions[1, 0])
    assert_array_equal(d.quaternions[1], [0.0, 0.0, 1.0, 0.0])


def test_pose_stamped_reads_position_xyz_and_quaternion_xyzw():
    msg = NS(header=fake_header(frame='palm_link', sec=2, nanosec=7),
             pose=fake_pose((0.1, 0.2, 0.3), (0.5, 0.5, 0.1, 0.7)))
    d = conv.pose_stamped_to_numpy(msg)
    assert d.frame_id == 'palm_link' and d.stamp_ns == 2_000_000_007
    assert_array_equal(d.position, [0.1, 0.2, 0.3])
    assert_array_equal(d.quaternion, [0.5, 0.5, 0.1, 0.7])  # (x, y, z, w)
    # no frame is no frame (the node rejects it): not read as the base frame
    msg.header.frame_id = ''
    assert conv.pose_stamped_to_numpy(msg).frame_id == ''


def test_joint_state_lists_and_size_check():
    msg = NS(header=fake_header(), name=['a', 'b'], position=[0.1, 0.2], velocity=[])
    d = conv.joint_state_to_numpy(msg)
    assert d.names == ('a', 'b') and d.stamp_ns == 3_000_000_005
    assert_array_equal(d.positions, [0.1, 0.2])
    with pytest.raises(ShapeError, match='joint_states.position'):
        conv.joint_state_to_numpy(NS(header=fake_header(), name=['a', 'b'], position=[0.1]))
    # efforts only: JointState allows an empty position ("same size, or empty")
    d = conv.joint_state_to_numpy(NS(header=fake_header(), name=['a', 'b'], position=[]))
    assert d.names == ('a', 'b') and d.positions.size == 0


def test_float64_values_from_list_and_array():
    assert_array_equal(conv.float64_array_values(NS(data=[1, 2, 3])), [1.0, 2.0, 3.0])
    a = array.array('d', [4.0, 5.0])
    assert_array_equal(conv.float64_array_values(NS(data=a)), [4.0, 5.0])


def test_stamp_round_trip():
    s = NS(sec=0, nanosec=0)
    conv.set_stamp(s, 12_345_678_901)
    assert (s.sec, s.nanosec) == (12, 345_678_901)
    assert isinstance(s.sec, int) and conv.stamp_to_ns(s) == 12_345_678_901


def test_to_double_array_is_row_major_doubles():
    K = np.arange(9).reshape(3, 3)  # ints in: doubles out (the int-into-float64 trap)
    out = conv.to_double_array(K)
    assert out.typecode == 'd' and list(out) == [float(v) for v in range(9)]
    assert list(conv.to_double_array(K.T)) == [0.0, 3.0, 6.0, 1.0, 4.0, 7.0, 2.0, 5.0, 8.0]


def test_matrix_layout_on_fakes():
    layout = NS(dim=[], data_offset=7)
    conv.set_matrix_layout(layout, lambda: NS(label='', size=0, stride=0), 2, 3,
                           row_label='r', col_label='c')
    assert [(d.label, d.size, d.stride) for d in layout.dim] == [('r', 2, 6), ('c', 3, 3)]
    assert layout.data_offset == 0
    msg = NS(layout=layout, data=list(range(6)))
    assert_array_equal(conv.matrix_from_layout(msg), np.arange(6.0).reshape(2, 3))
    with pytest.raises(ShapeError):
        conv.matrix_from_layout(NS(layout=layout, data=[1.0]))


def test_require_helpers():
    conv.require_size('f', np.zeros(21), (21, 36))
    with pytest.raises(ShapeError, match='21 or 36'):
        conv.require_size('f', np.zeros(5), (21, 36))
    with pytest.raises(InputError, match="unknown frame 'world'"):
        conv.require_frame('contacts.header.frame_id', 'world', 'palm_link')
    # an empty frame_id is no frame: not taken for the base frame
    with pytest.raises(InputError, match="unknown frame ''"):
        conv.require_frame('contacts.header.frame_id', '', 'palm_link')


def test_real_messages_round_trip(monkeypatch):
    geometry_msgs = pytest.importorskip('geometry_msgs.msg')
    std_msgs = pytest.importorskip('std_msgs.msg')
    sensor_msgs = pytest.importorskip('sensor_msgs.msg')
    from rclpy.serialization import deserialize_message, serialize_message
    msg = geometry_msgs.PoseArray()
    msg.header.frame_id = 'palm_link'
    conv.set_stamp(msg.header.stamp, 5_000_000_001)
    for p in ([1, 2, 3], [np.nan, 0.0, 0.0]):  # ints in: float() at the boundary
        pose = geometry_msgs.Pose()
        conv.fill_point(pose.position, p)
        conv.fill_quaternion(pose.orientation, [0, 0, 0, 1])
        msg.poses.append(pose)
    back = deserialize_message(serialize_message(msg), geometry_msgs.PoseArray)
    d = conv.pose_array_to_numpy(back)
    assert d.stamp_ns == 5_000_000_001
    assert_array_equal(d.positions[0], [1.0, 2.0, 3.0]) and np.isnan(d.positions[1, 0])

    arr = std_msgs.Float64MultiArray()
    conv.set_matrix_layout(arr.layout, std_msgs.MultiArrayDimension, 4, 4,
                           row_label='j0,j1,j2,j3', col_label='j0,j1,j2,j3')
    conv.fill_float64_array(arr, np.eye(4))
    back = deserialize_message(serialize_message(arr), std_msgs.Float64MultiArray)
    assert_array_equal(conv.matrix_from_layout(back), np.eye(4))
    assert back.layout.dim[0].label == 'j0,j1,j2,j3' and back.layout.dim[0].stride == 16

    js = sensor_msgs.JointState(name=['a'], position=[0.5])
    assert conv.joint_state_to_numpy(js).positions[0] == 0.5


def test_fill_poses_writes_each_contact_and_nan_for_a_released_finger():
    geometry_msgs = pytest.importorskip('geometry_msgs.msg')
    positions = np.array([[0.01, 0.02, 0.03], [0.04, 0.05, 0.06], [0.07, 0.08, 0.09]])
    quaternions = np.array([[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.6, 0.8], [0.6, 0.0, 0.0, 0.8]])
    msg = geometry_msgs.PoseArray()
    msg.header.frame_id = 'palm_link'
    conv.fill_poses(msg.poses, geometry_msgs.Pose, positions, quaternions, released=1)
    d = conv.pose_array_to_numpy(msg)
    assert len(msg.poses) == 3
    assert_array_equal(d.positions[[0, 2]], positions[[0, 2]])
    assert np.isnan(d.positions[1]).all()
    assert_array_equal(d.quaternions, quaternions)


def test_set_stamp_writes_a_time_it_cannot_hold_as_the_nearest_it_holds():
    from compliance_planner.conversions import set_stamp, STAMP_MAX_NS, STAMP_MIN_NS
    from types import SimpleNamespace
    for ns, expected in ((1_750_000_000_123_456_789, (1_750_000_000, 123_456_789)),
                         (-1, (-1, 999_999_999)),
                         ((2 ** 31 - 1) * 10 ** 9 + 2 ** 32 - 1, (2 ** 31 - 1, 999_999_999)),
                         (STAMP_MAX_NS + 1, (2 ** 31 - 1, 999_999_999)),
                         (STAMP_MIN_NS - 5, (-2 ** 31, 0))):
        stamp = SimpleNamespace(sec=0, nanosec=0)
        set_stamp(stamp, ns)
        assert (stamp.sec, stamp.nanosec) == expected, ns
