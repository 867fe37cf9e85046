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
ROS message <-> numpy conversions, by attribute access only.

The readers accept any object with the message's attribute names: rclpy messages, messages
decoded from an MCAP file by ``mcap_ros2`` or ``rosbags``, or ``types.SimpleNamespace`` fakes.
Sequences may be ``array.array``, lists, tuples or numpy arrays. The readers check sizes and
finiteness and raise :class:`~compliance_planner.errors.InputError` naming the message field.

The writers fill message objects that the caller constructed (so this module never imports
rclpy); every double goes through ``float()`` or an ``array.array('d')``, never an int (with
the Jazzy wheels' field checks off, an int in a float64 field serializes to garbage).

Layout of an n x m matrix in a ``std_msgs/Float64MultiArray`` (row-major, as REP 103
covariances): ``layout.dim[0] = {label: row_label, size: n, stride: n * m}``,
``layout.dim[1] = {label: col_label, size: m, stride: m}``, ``data_offset = 0``. The joint
stiffness of a finger labels both dims with its joint names joined by ``,``.
"""

import array
from dataclasses import dataclass

from compliance_planner.errors import InputError, ShapeError
from compliance_planner.spatial import FloatArray
import numpy as np


@dataclass(frozen=True)
class PoseArrayData:
    """
    A decoded geometry_msgs/PoseArray.

    :ivar frame_id: ``header.frame_id``.
    :ivar stamp_ns: ``header.stamp`` in ns.
    :ivar positions: shape (n, 3), m; NaN rows are kept (a finger out of contact).
    :ivar quaternions: shape (n, 4), order (x, y, z, w).
    """

    frame_id: str
    stamp_ns: int
    positions: FloatArray
    quaternions: FloatArray


@dataclass(frozen=True)
class PoseStampedData:
    """
    A decoded geometry_msgs/PoseStamped.

    :ivar frame_id: ``header.frame_id``.
    :ivar stamp_ns: ``header.stamp`` in ns.
    :ivar position: shape (3,), m.
    :ivar quaternion: shape (4,), order (x, y, z, w).
    """

    frame_id: str
    stamp_ns: int
    position: FloatArray
    quaternion: FloatArray


@dataclass(frozen=True)
class JointStateData:
    """
    A decoded sensor_msgs/JointState (positions only).

    :ivar stamp_ns: ``header.stamp`` in ns.
    :ivar names: joint names.
    :ivar positions: shape (len(names),), rad (m for prismatic joints).
    """

    stamp_ns: int
    names: tuple[str, ...]
    positions: FloatArray


def type_name(msg_type) -> str:
    """Return ``pkg/msg/Type`` of an rclpy message class."""
    return f'{msg_type.__module__.split(".")[0]}/msg/{msg_type.__name__}'


def stamp_to_ns(stamp) -> int:
    """
    Return a builtin_interfaces/Time (``sec``, ``nanosec``) as integer nanoseconds.

    :param stamp: any object with ``sec`` and ``nanosec``.
    """
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


#: The times a builtin_interfaces/Time holds (int32 seconds, nanosec below 1e9), ns.
STAMP_MIN_NS = -2 ** 31 * 10 ** 9
STAMP_MAX_NS = (2 ** 31 - 1) * 10 ** 9 + 999_999_999


def set_stamp(stamp, ns: int) -> None:
    """
    Write integer nanoseconds into a builtin_interfaces/Time in place.

    A time the message cannot hold is written as the nearest it holds: an input stamp can
    be past it (``nanosec`` is a uint32 on the wire, up to 4.29 s), and an output stamped
    with it would not serialize, or would wrap to 1901.

    :param stamp: the message's ``header.stamp`` (has ``sec`` and ``nanosec``).
    :param ns: time in ns.
    """
    ns = min(max(int(ns), STAMP_MIN_NS), STAMP_MAX_NS)
    sec, nanosec = divmod(ns, 1_000_000_000)
    stamp.sec = int(sec)
    stamp.nanosec = int(nanosec)


def float64_array_values(msg) -> FloatArray:
    """
    Return the ``data`` of a std_msgs/Float64MultiArray as a float array (no copy if possible).

    ``layout`` is ignored: the inputs are defined by their size (36 or 21). Checked by the
    caller (:func:`~compliance_planner.node_logic.parse_stiffness_values`).

    :param msg: the message (``data`` a sequence of doubles).
    :return: shape (len(data),).
    """
    return np.asarray(msg.data, dtype=float).reshape(-1)


def pose_to_numpy(pose) -> tuple[FloatArray, FloatArray]:
    """
    Return a geometry_msgs/Pose as (position (3,), quaternion (x, y, z, w) (4,)).

    :param pose: any object with ``position.{x,y,z}`` and ``orientation.{x,y,z,w}``.
    """
    p, o = pose.position, pose.orientation
    return (np.array([p.x, p.y, p.z], dtype=float),
            np.array([o.x, o.y, o.z, o.w], dtype=float))


def pose_array_to_numpy(msg) -> PoseArrayData:
    """
    Decode a geometry_msgs/PoseArray.

    :param msg: the message.
    :return: frame, stamp, positions (n, 3) and quaternions (n, 4).
    """
    n = len(msg.poses)
    positions = np.empty((n, 3))
    quaternions = np.empty((n, 4))
    for i, pose in enumerate(msg.poses):
        p, o = pose.position, pose.orientation
        positions[i] = (p.x, p.y, p.z)
        quaternions[i] = (o.x, o.y, o.z, o.w)
    return PoseArrayData(str(msg.header.frame_id), stamp_to_ns(msg.header.stamp), positions,
                         quaternions)


def pose_stamped_to_numpy(msg) -> PoseStampedData:
    """
    Decode a geometry_msgs/PoseStamped.

    :param msg: the message.
    :return: frame, stamp, position (3,) and quaternion (4,).
    """
    p, q = pose_to_numpy(msg.pose)
    return PoseStampedData(str(msg.header.frame_id), stamp_to_ns(msg.header.stamp), p, q)


def joint_state_to_numpy(msg) -> JointStateData:
    """
    Decode the names and positions of a sensor_msgs/JointState.

    :param msg: the message.
    :return: stamp, names and positions (none for a message of velocities or efforts only).
    :raises ShapeError: if ``position`` is neither empty nor as long as ``name``.
    """
    names = tuple(msg.name)  # str in rclpy, mcap-ros2 and cdr messages alike
    positions = np.asarray(msg.position, dtype=float).reshape(-1)
    if positions.size and positions.size != len(names):
        raise ShapeError('joint_states.position', f'{len(names)} values (one per name)',
                         f'{positions.size} values')
    return JointStateData(stamp_to_ns(msg.header.stamp), names, positions)


def to_double_array(values: FloatArray) -> array.array:
    """
    Return values as an ``array.array('d')``, the fast path of rclpy's sequence setters.

    :param values: any float array (flattened row-major).
    """
    out = array.array('d')
    out.frombytes(np.ascontiguousarray(values, dtype=np.float64).tobytes())
    return out


def fill_float64_array(msg, values: FloatArray) -> None:
    """
    Set the ``data`` of a std_msgs/Float64MultiArray in place (row-major).

    :param msg: the message.
    :param values: any float array.
    """
    msg.data = to_double_array(values)


def set_matrix_layout(layout, dim_factory, rows: int, cols: int, *, row_label: str = 'rows',
                      col_label: str = 'cols') -> None:
    """
    Fill a std_msgs/MultiArrayLayout for a row-major rows x cols matrix.

    :param layout: the message's ``layout``.
    :param dim_factory: callable returning a new std_msgs/MultiArrayDimension.
    :param rows: number of rows.
    :param cols: number of columns.
    :param row_label: label of dim 0.
    :param col_label: label of dim 1.
    """
    d0, d1 = dim_factory(), dim_factory()
    d0.label, d0.size, d0.stride = str(row_label), int(rows), int(rows * cols)
    d1.label, d1.size, d1.stride = str(col_label), int(cols), int(cols)
    layout.dim = [d0, d1]
    layout.data_offset = 0


def set_vector_layout(layout, dim_factory, size: int, *, label: str = 'values') -> None:
    """
    Fill a std_msgs/MultiArrayLayout for a vector.

    :param layout: the message's ``layout``.
    :param dim_factory: callable returning a new std_msgs/MultiArrayDimension.
    :param size: number of values.
    :param label: label of dim 0.
    """
    d0 = dim_factory()
    d0.label, d0.size, d0.stride = str(label), int(size), int(size)
    layout.dim = [d0]
    layout.data_offset = 0


def matrix_from_layout(msg) -> FloatArray:
    """
    Return a Float64MultiArray with a 2-dim layout as a (rows, cols) matrix.

    :param msg: the message; a layout without dims is read as a square matrix.
    :raises ShapeError: when the data size does not match the layout.
    """
    data = float64_array_values(msg)
    dims = list(msg.layout.dim)
    if len(dims) >= 2:
        rows, cols = int(dims[0].size), int(dims[1].size)
    else:
        rows = cols = int(round(np.sqrt(data.size)))
    offset = int(msg.layout.data_offset)
    if data.size - offset != rows * cols:
        raise ShapeError('data', f'{rows} x {cols} values', f'{data.size - offset} values')
    return data[offset:].reshape(rows, cols)


def fill_point(point, xyz: FloatArray) -> None:
    """
    Set a geometry_msgs/Point (or Vector3) in place.

    :param point: the message.
    :param xyz: shape (3,).
    """
    point.x, point.y, point.z = float(xyz[0]), float(xyz[1]), float(xyz[2])


def fill_quaternion(quaternion, q_xyzw: FloatArray) -> None:
    """
    Set a geometry_msgs/Quaternion in place.

    :param quaternion: the message.
    :param q_xyzw: shape (4,), order (x, y, z, w).
    """
    quaternion.x, quaternion.y = float(q_xyzw[0]), float(q_xyzw[1])
    quaternion.z, quaternion.w = float(q_xyzw[2]), float(q_xyzw[3])


def fill_poses(poses: list, pose_factory, positions: FloatArray, quaternions: FloatArray,
               *, released: int | None = None) -> None:
    """
    Append one geometry_msgs/Pose per contact to a PoseArray's ``poses``.

    :param poses: the message's ``poses`` list.
    :param pose_factory: the Pose class (rclpy's, or a stand-in).
    :param positions: contact points, shape (n, 3), m.
    :param quaternions: contact frames, shape (n, 4), order (x, y, z, w).
    :param released: index of a finger out of contact: its position is written as NaN.
    """
    for i, (p, q) in enumerate(zip(positions, quaternions)):
        pose = pose_factory()
        fill_point(pose.position, np.full(3, np.nan) if i == released else p)
        fill_quaternion(pose.orientation, q)
        poses.append(pose)


def require_size(field: str, values: FloatArray, sizes: tuple[int, ...]) -> None:
    """
    Raise unless values has one of the given sizes.

    :param field: message field named in the error.
    :param values: the values.
    :param sizes: accepted sizes.
    :raises ShapeError: otherwise.
    """
    if values.size not in sizes:
        expected = ' or '.join(str(s) for s in sizes) + ' values'
        raise ShapeError(field, expected, f'{values.size} values')


def require_frame(field: str, frame_id: str, expected: str) -> None:
    """
    Raise unless a header's frame_id is the expected frame.

    :param field: message field named in the error.
    :param frame_id: the frame given.
    :param expected: the only known frame (no tf2 look-ups here).
    :raises InputError: otherwise.
    """
    if frame_id != expected:
        raise InputError(field, f'unknown frame {frame_id!r}; expected {expected!r} '
                                '(no tf look-ups: give inputs in the base frame)')
