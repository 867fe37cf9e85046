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
The node's output messages, built from :class:`~compliance_planner.node_logic.StepOutput`.

One translation for the node (``planner_node``, rclpy messages) and the MCAP replay
(``replay``, ROS-free messages): what a step, a diagnostics update and a markers update
publish -- layouts and labels, data, levels, stamps, marker geometry -- is decided here only.

The functions take a :class:`MessageKit`, the message constructors to fill:
:func:`rclpy_kit` (the generated rclpy classes; imports them on first use) or
:func:`plain_kit` (:class:`PlainMessage` objects holding only the fields set here, which
:class:`~compliance_planner.bag_io.BagRecorder` encodes, the other fields taking their
defaults). A step's Float64MultiArrays also come serialized (:meth:`StepMessages.serialized`,
:class:`Float64ArrayEncoder`): the replay's messages are their CDR bytes. This module imports
no rclpy itself.

Topics (relative, as the node creates them): :func:`finger_topic` of :data:`FINGER_OUTPUTS`
and :data:`DAMPING_OUTPUTS`, :data:`ACHIEVED_TOPIC`, :data:`DIAGNOSTICS_TOPIC`,
:data:`MARKERS_TOPIC`; :func:`resolve_topic` gives the names the node's topics resolve to
without a namespace (what a recorder records). The damping values and errors the node adds to
its diagnostics: :func:`~compliance_planner.damping_outputs.damping_statuses`.
"""

from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any, Callable, Iterable, Mapping, Sequence

import compliance_planner.cdr as cdr
import compliance_planner.conversions as conv
from compliance_planner.node_logic import (
    ERROR, FingerOutput, OK, STALE, Status, STATUS_PREFIX, StepOutput, stiffness_ellipsoid,
    WARN,
)
from compliance_planner.spatial import rotation_to_quaternion
import numpy as np

#: Per-finger outputs, in publish order: ``fingers/<finger>/<name>``.
FINGER_OUTPUTS = ('stiffness', 'joint_stiffness', 'joint_stiffness_diagonal')
#: Per-finger damping outputs, in publish order: ``fingers/<finger>/<name>``; layouts as the
#: stiffness outputs of the same position (3x3 fingertip, n x n joint, n-vector).
DAMPING_OUTPUTS = ('damping', 'joint_damping', 'joint_damping_diagonal')
ACHIEVED_TOPIC = '~/achieved_stiffness'
DIAGNOSTICS_TOPIC = '/diagnostics'
#: The node's status (``<label>: outputs``) of another node publishing on its finger topics:
#: it comes from the DDS graph, which no replay reproduces, so replays do not compare it.
GRAPH_STATUS = 'outputs'
MARKERS_TOPIC = '~/markers'

#: Labels of the two dims of a fingertip stiffness (base frame) and of K_o.
CARTESIAN_LABEL = 'x,y,z'
OBJECT_LABEL = 'x,y,z,rx,ry,rz'

#: Smallest ellipsoid semi-axis of a marker, m (a zero stiffness stays visible).
MIN_MARKER_RADIUS = 0.001

#: PlannerCore level -> diagnostic_msgs/DiagnosticStatus level (OK 0, WARN 1, ERROR 2, STALE 3).
LEVELS = {OK: 0, WARN: 1, ERROR: 2, STALE: 3}

#: Marker colours (r, g, b, a) by namespace; a finger out of contact is grey.
COLOR_DESIRED = (0.2, 0.4, 1.0, 0.35)
COLOR_ACHIEVED = (0.1, 0.9, 0.2, 0.5)
COLOR_IN_CONTACT = (1.0, 0.5, 0.0, 0.7)
COLOR_FREE = (0.6, 0.6, 0.6, 0.5)


def finger_topic(finger: str, name: str) -> str:
    """Return the relative topic of a finger output, e.g. ``fingers/index/stiffness``."""
    return f'fingers/{finger}/{name}'


def resolve_topic(topic: str, node_name: str) -> str:
    """Return a relative or private topic as the node (no namespace) resolves it."""
    if topic.startswith('~/'):
        return f'/{node_name}/{topic[2:]}'
    return topic if topic.startswith('/') else '/' + topic


@dataclass(frozen=True)
class MessageKit:
    """
    The message constructors the builders fill (rclpy classes or ROS-free stand-ins).

    :ivar float64_multi_array: std_msgs/Float64MultiArray.
    :ivar dimension: std_msgs/MultiArrayDimension.
    :ivar diagnostic_array: diagnostic_msgs/DiagnosticArray.
    :ivar diagnostic_status: diagnostic_msgs/DiagnosticStatus.
    :ivar key_value: diagnostic_msgs/KeyValue, called with ``key=`` and ``value=``.
    :ivar marker_array: visualization_msgs/MarkerArray.
    :ivar marker: visualization_msgs/Marker.
    :ivar time: builtin_interfaces/Time.
    :ivar levels: DiagnosticStatus level (0..3) -> the value the ``level`` field takes.
    :ivar sphere: ``Marker.SPHERE``.
    :ivar add: ``Marker.ADD``.
    """

    float64_multi_array: Callable[[], Any]
    dimension: Callable[[], Any]
    diagnostic_array: Callable[[], Any]
    diagnostic_status: Callable[[], Any]
    key_value: Callable[..., Any]
    marker_array: Callable[[], Any]
    marker: Callable[[], Any]
    time: Callable[[], Any]
    levels: Mapping[int, Any]
    sphere: int = 2
    add: int = 0


_RCLPY_KIT: MessageKit | None = None


def rclpy_kit() -> MessageKit:
    """Return the kit of the generated rclpy message classes (imported on first call)."""
    global _RCLPY_KIT
    if _RCLPY_KIT is None:
        from builtin_interfaces.msg import Time
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
        from std_msgs.msg import Float64MultiArray, MultiArrayDimension
        from visualization_msgs.msg import Marker, MarkerArray
        _RCLPY_KIT = MessageKit(
            Float64MultiArray, MultiArrayDimension, DiagnosticArray, DiagnosticStatus,
            KeyValue, MarkerArray, Marker, Time,
            {0: DiagnosticStatus.OK, 1: DiagnosticStatus.WARN, 2: DiagnosticStatus.ERROR,
             3: DiagnosticStatus.STALE},
            int(Marker.SPHERE), int(Marker.ADD))
    return _RCLPY_KIT


class PlainMessage(SimpleNamespace):
    """
    A ROS-free message: its fields as attributes (nested messages are PlainMessages too).

    Fields left out take the type's defaults when :class:`~compliance_planner.bag_io.
    BagRecorder` encodes it (mcap-ros2-support fills them from the schema).
    """


def _stamp() -> PlainMessage:
    return PlainMessage(sec=0, nanosec=0)


def _header() -> PlainMessage:
    return PlainMessage(stamp=_stamp(), frame_id='')


def _plain_marker() -> PlainMessage:
    return PlainMessage(
        header=_header(), ns='', id=0, type=0, action=0,
        pose=PlainMessage(position=PlainMessage(x=0.0, y=0.0, z=0.0),
                          orientation=PlainMessage(x=0.0, y=0.0, z=0.0, w=1.0)),
        scale=PlainMessage(x=0.0, y=0.0, z=0.0),
        color=PlainMessage(r=0.0, g=0.0, b=0.0, a=0.0))


_PLAIN_KIT = MessageKit(
    float64_multi_array=lambda: PlainMessage(
        layout=PlainMessage(dim=[], data_offset=0), data=[]),
    dimension=lambda: PlainMessage(label='', size=0, stride=0),
    diagnostic_array=lambda: PlainMessage(header=_header(), status=[]),
    diagnostic_status=lambda: PlainMessage(level=0, name='', message='', hardware_id='',
                                           values=[]),
    key_value=lambda key='', value='': PlainMessage(key=key, value=value),
    marker_array=lambda: PlainMessage(markers=[]),
    marker=_plain_marker,
    time=_stamp,
    levels={0: 0, 1: 1, 2: 2, 3: 3})


def plain_kit() -> MessageKit:
    """Return the kit of ROS-free :class:`PlainMessage` constructors (for the replay)."""
    return _PLAIN_KIT


def plain_serialize(msg: Any) -> bytes:
    """
    Return a :class:`PlainMessage` Float64MultiArray's CDR bytes, as BagRecorder writes it.

    The serializer of :class:`Float64ArrayEncoder` for the :func:`plain_kit` messages
    (:func:`compliance_planner.cdr.encode`, mcap-ros2-support's bytes).

    :raises ValueError: if the message is not one the fast encoder handles.
    """
    raw = cdr.encode(cdr.FLOAT64_MULTI_ARRAY, msg)
    if raw is None:
        raise ValueError('not a Float64MultiArray that compliance_planner.cdr encodes')
    return raw


def matrix_message(kit: MessageKit, rows: int, cols: int, *, row_label: str,
                   col_label: str) -> Any:
    """Return a Float64MultiArray with a row-major ``rows`` x ``cols`` layout, no data yet."""
    msg = kit.float64_multi_array()
    conv.set_matrix_layout(msg.layout, kit.dimension, rows, cols, row_label=row_label,
                           col_label=col_label)
    return msg


def vector_message(kit: MessageKit, size: int, *, label: str) -> Any:
    """Return a Float64MultiArray with a 1-dim layout of ``size``, no data yet."""
    msg = kit.float64_multi_array()
    conv.set_vector_layout(msg.layout, kit.dimension, size, label=label)
    return msg


class FingerMessages:
    """
    The three output messages of one finger, layouts set once (as the node preallocates).

    :meth:`fill` sets their data from a :class:`FingerOutput` and returns them, in publish
    order (``stiffness``, ``joint_stiffness``, ``joint_stiffness_diagonal``);
    :meth:`fill_damping` from a finger's damping (``damping``, ``joint_damping``,
    ``joint_damping_diagonal``: the same layouts). With ``fresh=True`` they return new
    messages sharing the preallocated layouts instead (for a caller that keeps them, like the
    replay). One instance holds one triple: use one for the stiffness and another for the
    damping when the preallocated messages are returned.
    """

    def __init__(self, kit: MessageKit, joints: Sequence[str]) -> None:
        """
        Build the messages of a finger.

        :param kit: message constructors.
        :param joints: the finger's joints, order of K_theta (they label its dims).
        """
        n = len(joints)
        label = ','.join(joints)
        self._kit = kit
        self.stiffness = matrix_message(kit, 3, 3, row_label=CARTESIAN_LABEL,
                                        col_label=CARTESIAN_LABEL)
        self.joint_stiffness = matrix_message(kit, n, n, row_label=label, col_label=label)
        self.diagonal = vector_message(kit, n, label=label)

    def _new(self, template: Any) -> Any:
        msg = self._kit.float64_multi_array()
        msg.layout = template.layout
        return msg

    def fill_values(self, cartesian: Any, joint: Any, diagonal: Any, *,
                    fresh: bool = False) -> tuple[Any, Any, Any]:
        """
        Set the data of the finger's messages from three arrays.

        :param cartesian: the 3x3 fingertip matrix (stiffness or damping), base frame.
        :param joint: the n x n joint matrix.
        :param diagonal: the n per-joint gains.
        :param fresh: return new messages (sharing the layouts) instead of the preallocated.
        :return: the (3x3, n x n, n) messages.
        """
        msgs = (self.stiffness, self.joint_stiffness, self.diagonal)
        if fresh:
            msgs = tuple(self._new(m) for m in msgs)
        msgs[0].data = conv.to_double_array(cartesian)
        msgs[1].data = conv.to_double_array(joint)
        msgs[2].data = conv.to_double_array(diagonal)
        return msgs

    def fill(self, out: FingerOutput, *, fresh: bool = False) -> tuple[Any, Any, Any]:
        """
        Set the data of the finger's messages from its stiffness output.

        :param out: the finger's output of a step.
        :param fresh: return new messages (sharing the layouts) instead of the preallocated.
        :return: (stiffness, joint_stiffness, joint_stiffness_diagonal) messages.
        """
        return self.fill_values(out.stiffness, out.joint_stiffness,
                                out.joint_stiffness_diagonal, fresh=fresh)

    def fill_damping(self, damping: Any, *, fresh: bool = False) -> tuple[Any, Any, Any]:
        """
        Set the data of the finger's messages from its damping.

        :param damping: a :class:`~compliance_planner.damping_outputs.FingerDampingOutput`.
        :param fresh: return new messages (sharing the layouts) instead of the preallocated.
        :return: (damping, joint_damping, joint_damping_diagonal) messages.
        """
        return self.fill_values(damping.fingertip_damping, damping.joint_damping,
                                damping.joint_damping_diagonal, fresh=fresh)


def _padding(labels: Sequence[str]) -> tuple[list[tuple[int, int]], int]:
    """
    Return the alignment padding spans of a Float64MultiArray's bytes and where its data starts.

    XCDR1 offsets after the 4-byte encapsulation header: the dim count, each dim (string
    label with its NUL, padded to 4; size; stride), data_offset, the data length, then 0 or
    4 bytes so that the float64 values start on a multiple of 8. rclpy's serializer leaves
    padding bytes uninitialised; the encoder writes zeros there.
    """
    spans = []
    off = 4
    for label in labels:
        off += 4 + len(label.encode()) + 1
        spans.append((4 + off, 4 + off + (-off % 4)))
        off += -off % 4 + 8
    off += 8  # data_offset and the data length
    spans.append((4 + off, 4 + off + (-off % 8)))
    return [(a, b) for a, b in spans if b > a], 4 + off + (-off % 8)


class Float64ArrayEncoder:
    """
    The serialized form (CDR) of a Float64MultiArray whose layout and size never change.

    A publisher that sends bytes skips rclpy's message conversion, about 10 us of the 16 us a
    ``publish()`` costs on this machine (docs/node.md). The bytes are the template message's
    serialization up to its data (alignment padding zeroed, :func:`_padding`), then the values
    as native float64: ``data`` is the last field, its length is in the prefix. The
    constructor checks that with two serializations, so a layout this does not hold for
    raises instead of encoding wrongly.

    :ivar size: the number of values.
    :ivar layout: the template's layout (what :meth:`message` hands out).
    :ivar data_start: offset of the first value in the bytes.
    """

    def __init__(self, template: Any, size: int, serialize: Callable[[Any], bytes]) -> None:
        """
        Serialize the template twice to find the prefix.

        :param template: the message with its layout set (its data is overwritten).
        :param size: the number of values every message has.
        :param serialize: message -> CDR bytes (``rclpy.serialization.serialize_message``).
        :raises ValueError: if the serialization does not end with the data.
        """
        self.size = int(size)
        self.layout = template.layout
        spans, data_start = _padding([d.label for d in template.layout.dim])
        self.data_start = data_start
        probe = np.arange(1.0, self.size + 1.0)
        for values in (probe, np.zeros(self.size)):
            template.data = conv.to_double_array(values)
            raw = serialize(template)
            if len(raw) != data_start + 8 * self.size or raw[data_start:] != values.tobytes():
                raise ValueError('Float64MultiArray serialization does not end with its data')
            prefix = bytearray(raw[:data_start])
            for a, b in spans:
                prefix[a:b] = bytes(b - a)
            prefix = bytes(prefix)
            if values is not probe and prefix != self._prefix:
                raise ValueError('Float64MultiArray serialization prefix depends on the data')
            self._prefix = prefix

    def encode(self, values: Any) -> bytes:
        """
        Return the serialized message with these values as its data.

        :param values: ``size`` floats (any array shape, taken row-major).
        :raises ValueError: for another number of values.
        """
        a = np.ascontiguousarray(values, dtype=np.float64)
        if a.size != self.size:
            raise ValueError(f'expected {self.size} values, got {a.size}')
        return self._prefix + a.tobytes()

    def message(self, values: Any) -> cdr.SerializedArray:
        """
        Return the serialized message with these values, with its layout and data readable.

        :param values: ``size`` floats (any array shape, taken row-major).
        :raises ValueError: for another number of values.
        """
        return cdr.SerializedArray(self.encode(values), self.layout, self.data_start)


class FingerEncoders:
    """
    The three serialized outputs of one finger (stiffness or damping: the same layouts).

    Layouts as :class:`FingerMessages`: a 3x3 ``x,y,z`` matrix, the n x n joint matrix and the
    n-vector, dims labelled with the joint names.
    """

    def __init__(self, kit: MessageKit, joints: Sequence[str],
                 serialize: Callable[[Any], bytes]) -> None:
        """
        Build the encoders of a finger.

        :param kit: message constructors (rclpy's: the serializer takes them).
        :param joints: the finger's joints, order of K_theta.
        :param serialize: message -> CDR bytes.
        """
        n = len(joints)
        msgs = FingerMessages(kit, joints)
        self.cartesian = Float64ArrayEncoder(msgs.stiffness, 9, serialize)
        self.joint = Float64ArrayEncoder(msgs.joint_stiffness, n * n, serialize)
        self.diagonal = Float64ArrayEncoder(msgs.diagonal, n, serialize)

    def encode(self, cartesian: Any, joint: Any, diagonal: Any) -> tuple[bytes, bytes, bytes]:
        """Return the three messages' bytes, in publish order."""
        return (self.cartesian.encode(cartesian), self.joint.encode(joint),
                self.diagonal.encode(diagonal))

    def messages(self, cartesian: Any, joint: Any, diagonal: Any
                 ) -> tuple[cdr.SerializedArray, cdr.SerializedArray, cdr.SerializedArray]:
        """
        Return the three messages serialized (:meth:`Float64ArrayEncoder.message`), in order.

        :raises ValueError: if an array has another number of values than its layout.
        """
        return (self.cartesian.message(cartesian), self.joint.message(joint),
                self.diagonal.message(diagonal))


def achieved_message(kit: MessageKit) -> Any:
    """Return the ``~/achieved_stiffness`` message (6x6 layout, no data yet)."""
    return matrix_message(kit, 6, 6, row_label=OBJECT_LABEL, col_label=OBJECT_LABEL)


def fill_achieved(msg: Any, out: StepOutput) -> Any:
    """Set the data of an ``~/achieved_stiffness`` message from a step; return it."""
    msg.data = conv.to_double_array(out.achieved_stiffness)
    return msg


def published_dampings(dampings: Mapping[str, Any] | None) -> list[tuple[str, Any]]:
    """
    Return the (finger, damping) a step publishes, in publish order.

    :param dampings: :meth:`~compliance_planner.damping_outputs.DampingOutputs.compute_step`
        of the step (finger -> damping or None, in finger order), or None for no damping.
    :return: the fingers that have a damping (None: nothing published for it), in order.
    """
    if not dampings:
        return []
    return [(f, d) for f, d in dampings.items() if d is not None]


class StepMessages:
    """
    Every message one step publishes, under the node's relative topic names.

    The node publishes the fingers' three stiffness messages finger by finger, then the three
    damping messages of every finger that has a damping (:func:`published_dampings`), then
    ``~/achieved_stiffness``; :meth:`messages` returns them in that order, :meth:`serialized`
    too, each message serialized already.
    """

    def __init__(self, kit: MessageKit, joints: Mapping[str, Sequence[str]], *,
                 serialize: Callable[[Any], bytes] = plain_serialize) -> None:
        """
        Build the messages of every finger.

        :param kit: message constructors.
        :param joints: finger -> its joints, in finger order.
        :param serialize: message of the kit -> CDR bytes, for :meth:`serialized` (default
            :func:`plain_serialize`, for the :func:`plain_kit`).
        """
        self._kit = kit
        self._joints = {f: tuple(j) for f, j in joints.items()}
        self._serialize = serialize
        self._encoders: dict[str, FingerEncoders | None] | None = None  # built on first use
        self._achieved_encoder: Float64ArrayEncoder | None = None
        self.fingers = {f: FingerMessages(kit, j) for f, j in joints.items()}
        self.topics = {f: tuple(finger_topic(f, n) for n in FINGER_OUTPUTS) for f in joints}
        self.damping = {f: FingerMessages(kit, j) for f, j in joints.items()}
        self.damping_topics = {f: tuple(finger_topic(f, n) for n in DAMPING_OUTPUTS)
                               for f in joints}
        self.achieved = achieved_message(kit)

    def messages(self, out: StepOutput, *, fresh: bool = False,
                 dampings: Mapping[str, Any] | None = None) -> list[tuple[str, Any]]:
        """
        Return (relative topic, message) for a step, in publish order.

        :param out: the step.
        :param fresh: new messages (sharing the layouts) instead of the preallocated.
        :param dampings: the step's dampings (:meth:`~compliance_planner.damping_outputs.
            DampingOutputs.compute_step` of ``out.fingers``), or None for no damping topics.
        """
        items = []
        for f in out.fingers:
            items += zip(self.topics[f.finger], self.fingers[f.finger].fill(f, fresh=fresh))
        for finger, d in published_dampings(dampings):
            items += zip(self.damping_topics[finger],
                         self.damping[finger].fill_damping(d, fresh=fresh))
        msg = self.achieved
        if fresh:
            msg = self._kit.float64_multi_array()
            msg.layout = self.achieved.layout
        items.append((ACHIEVED_TOPIC, fill_achieved(msg, out)))
        return items

    def _build_encoders(self) -> dict[str, 'FingerEncoders | None']:
        """Return finger -> its encoders (None where a layout does not serialize as expected)."""
        encoders = {}
        for f, joints in self._joints.items():
            try:
                encoders[f] = FingerEncoders(self._kit, joints, self._serialize)
            except (ValueError, TypeError):
                encoders[f] = None
        try:
            self._achieved_encoder = Float64ArrayEncoder(achieved_message(self._kit), 36,
                                                         self._serialize)
        except (ValueError, TypeError):
            self._achieved_encoder = None
        return encoders

    def serialized(self, out: StepOutput, *,
                   dampings: Mapping[str, Any] | None = None) -> list[tuple[str, Any]]:
        """
        Return (relative topic, message) for a step as :meth:`messages` with ``fresh=True``.

        The same topics, order, layouts and values, each message serialized already: a
        :class:`~compliance_planner.cdr.SerializedArray` holding the bytes
        :class:`~compliance_planner.bag_io.BagRecorder` writes for the message
        :meth:`messages` returns (:class:`FingerEncoders`). A finger whose arrays do not have
        their layout's sizes gets the messages of :meth:`messages` instead.

        :param out: the step.
        :param dampings: the step's dampings, as for :meth:`messages`.
        """
        encoders = self._encoders
        if encoders is None:
            encoders = self._encoders = self._build_encoders()
        items = []
        for f in out.fingers:
            finger = f.finger
            items += zip(self.topics[finger], self._triple(
                encoders.get(finger), self.fingers[finger], f.stiffness, f.joint_stiffness,
                f.joint_stiffness_diagonal))
        for finger, d in published_dampings(dampings):
            items += zip(self.damping_topics[finger], self._triple(
                encoders.get(finger), self.damping[finger], d.fingertip_damping,
                d.joint_damping, d.joint_damping_diagonal))
        msg = None
        if self._achieved_encoder is not None:
            try:
                msg = self._achieved_encoder.message(out.achieved_stiffness)
            except ValueError:
                msg = None
        if msg is None:
            msg = self._kit.float64_multi_array()
            msg.layout = self.achieved.layout
            fill_achieved(msg, out)
        items.append((ACHIEVED_TOPIC, msg))
        return items

    @staticmethod
    def _triple(encoders: 'FingerEncoders | None', messages: FingerMessages, cartesian: Any,
                joint: Any, diagonal: Any) -> tuple[Any, Any, Any]:
        if encoders is not None:
            try:
                return encoders.messages(cartesian, joint, diagonal)
            except ValueError:
                pass
        return messages.fill_values(cartesian, joint, diagonal, fresh=True)


def diagnostics_stamp_ns(last_output: StepOutput | None, now_ns: int) -> int:
    """Return the stamp of ``/diagnostics``: the latest published step's, else now."""
    stamp = last_output.stamp_ns if last_output is not None else now_ns
    return int(stamp if stamp > 0 else now_ns)


def status_label(node_name: str) -> str:
    """
    Return the label of a node's status names: its full name without the leading slash.

    ``/compliance_planner`` gives ``compliance_planner`` (the core's own prefix, unchanged);
    a node in a namespace or renamed, ``right_hand/compliance_planner``: two hands' statuses
    stay apart on ``/diagnostics`` and in an aggregator.
    """
    return node_name.lstrip('/') or STATUS_PREFIX


def status_name(name: str, label: str) -> str:
    """Return a core status's name as the node publishes it (:func:`status_label`)."""
    if label != STATUS_PREFIX and name.startswith(STATUS_PREFIX + ':'):
        return label + name[len(STATUS_PREFIX):]
    return name


def diagnostics_message(kit: MessageKit, statuses: Iterable[Status], stamp_ns: int, *,
                        hardware_id: str, label: str = STATUS_PREFIX) -> Any:
    """
    Return the ``/diagnostics`` DiagnosticArray of the core's statuses.

    :param kit: message constructors.
    :param statuses: :meth:`PlannerCore.diagnostics`.
    :param stamp_ns: header stamp (:func:`diagnostics_stamp_ns`).
    :param hardware_id: the hand's base frame.
    :param label: what the status names start with (:func:`status_label` of the node), in
        place of the core's ``compliance_planner``.
    """
    msg = kit.diagnostic_array()
    conv.set_stamp(msg.header.stamp, stamp_ns)
    out = []
    for s in statuses:
        st = kit.diagnostic_status()
        st.level = kit.levels[LEVELS[s.level]]
        st.name = status_name(s.name, label)
        st.message = s.message
        st.hardware_id = hardware_id
        st.values = [kit.key_value(key=k, value=v) for k, v in s.values]
        out.append(st)
    msg.status = out
    return msg


def markers_message(kit: MessageKit, out: StepOutput, *, frame_id: str, marker_scale: float,
                    tip_positions: Callable[[], Mapping[str, Any]]) -> Any:
    """
    Return the stiffness ellipsoids of a step: desired and achieved, one per fingertip.

    Semi-axes are ``marker_scale`` times the principal stiffnesses (translational block), at
    least :data:`MIN_MARKER_RADIUS`, along the principal axes: ns ``desired`` and
    ``achieved`` at the compliance centre, ns ``fingertips`` id i at each contact point (a
    finger out of contact at its default tip point, from ``tip_positions()``, grey).

    :param kit: message constructors.
    :param out: the step.
    :param frame_id: the base frame.
    :param marker_scale: ``publish.marker_scale``, m/(N/m).
    :param tip_positions: returns finger -> default tip point (called only when needed).
    """
    arr = kit.marker_array()
    center = out.center
    items = []
    R = center.rotation  # translational blocks into the base frame
    with np.errstate(over='ignore', invalid='ignore'):  # overflow: left out below
        K_des = (None if out.desired_stiffness is None
                 else R @ out.desired_stiffness[:3, :3] @ R.T)
        K_ach = R @ out.achieved_stiffness[:3, :3] @ R.T
    if K_des is not None:
        items.append(('desired', 0, K_des, center.position, COLOR_DESIRED))
    items.append(('achieved', 0, K_ach, center.position, COLOR_ACHIEVED))
    tips = None
    for i, f in enumerate(out.fingers):
        p = f.position
        if p is None:
            tips = tip_positions() if tips is None else tips
            p = tips.get(f.finger)
        if p is None:
            continue
        color = COLOR_IN_CONTACT if f.in_contact else COLOR_FREE
        items.append(('fingertips', i, f.stiffness, p, color))
    markers = []
    for ns, mid, K, p, color in items:
        if not (np.all(np.isfinite(K)) and np.all(np.isfinite(p))):
            continue  # e.g. a desired stiffness near the float limit, rotated: nothing to draw
        try:
            w, V = stiffness_ellipsoid(K)
        except np.linalg.LinAlgError:  # (not seen since symmetric_eigh scales): not drawn
            continue
        with np.errstate(over='ignore'):
            radii = np.maximum(marker_scale * w, MIN_MARKER_RADIUS)
            diameters = 2.0 * radii
        if not np.all(np.isfinite(diameters)):  # the scale published: overflows, not drawn
            continue
        m = kit.marker()
        m.header.frame_id = frame_id
        conv.set_stamp(m.header.stamp, out.stamp_ns)
        m.ns, m.id = ns, int(mid)
        m.type, m.action = kit.sphere, kit.add
        conv.fill_point(m.pose.position, p)
        conv.fill_quaternion(m.pose.orientation, rotation_to_quaternion(V))
        conv.fill_point(m.scale, diameters)
        m.color.r, m.color.g, m.color.b, m.color.a = (float(c) for c in color)
        markers.append(m)
    arr.markers = markers
    return arr


__all__ = ['ACHIEVED_TOPIC', 'achieved_message', 'DAMPING_OUTPUTS', 'diagnostics_message',
           'diagnostics_stamp_ns', 'DIAGNOSTICS_TOPIC', 'fill_achieved', 'finger_topic',
           'FINGER_OUTPUTS', 'FingerEncoders', 'FingerMessages', 'Float64ArrayEncoder',
           'LEVELS', 'markers_message', 'MARKERS_TOPIC', 'MessageKit', 'MIN_MARKER_RADIUS',
           'plain_kit', 'plain_serialize', 'PlainMessage', 'published_dampings', 'rclpy_kit',
           'resolve_topic', 'StepMessages']
