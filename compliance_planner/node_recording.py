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
The node's own recording (``record.path``): its inputs and outputs to one MCAP file.

:class:`NodeRecorder` wraps, once the node is built, every subscription's callback and every
publisher's ``publish`` of the node whose type has a schema (:data:`bag_io.RECORDED_TYPES`),
except ``/rosout`` and ``/parameter_events``:

- an input is written as received (the node subscribes to serialized bytes; a message object
  is serialized by ``rclpy.serialization.serialize_message``), before the node handles it,
  under its resolved topic name (e.g. ``/contacts``);
- an output is serialized once, published as those bytes (``Publisher.publish`` takes
  serialized bytes) and written, under its resolved name (e.g.
  ``/compliance_planner/achieved_stiffness``). The adapters' publishers are the node's too, so
  their topics are recorded as well.

Log and publish time = the node clock at that moment, ns; what comes while a node on
``use_sim_time`` waits for ``/clock`` (its clock reads 0) is written, in its order, at the
clock's first time after it (at most :data:`HELD_MAX` of them; beyond, at 0): the node
plans those inputs as received then
(``PlannerCore.clock_started``), and a replay of the file feeds them then too (at 0 they
would be planned at 0, where the node planned nothing). :meth:`NodeRecorder.close` writes
the MCAP summary (the node calls it from ``destroy_node``); a write error stops the
recording with one ERROR log line, never the node.
"""

import os
from pathlib import Path

from compliance_planner.bag_io import BagRecorder, RECORDED_TYPES
import compliance_planner.cdr as cdr
from compliance_planner.conversions import type_name
from rclpy.serialization import serialize_message

#: Topics of every node that are not recorded.
EXCLUDED_TOPICS = ('/rosout', '/parameter_events')

#: Messages held at most while a node on use_sim_time waits for /clock (10 s of 1 kHz joint
#: states): beyond, they are logged at 0, as the clock reads (memory stays bounded).
HELD_MAX = 10_000


def _align(pos: int, n: int) -> int:
    return (pos + n - 1) // n * n


def _string(pos: int, s: str) -> int:
    return _align(pos, 4) + 4 + len(s.encode('utf-8')) + 1


def _float64_sequence(pos: int, n: int) -> int:
    pos = _align(pos, 4) + 4
    return _align(pos, 8) + 8 * n if n else pos


def _joint_state_length(msg) -> int:
    pos = _string(8, msg.header.frame_id)  # stamp: int32 sec, uint32 nanosec
    pos = _align(pos, 4) + 4
    for name in msg.name:
        pos = _string(pos, name)
    for seq in (msg.position, msg.velocity, msg.effort):
        pos = _float64_sequence(pos, len(seq))
    return 4 + pos  # + the encapsulation header


def _float64_multi_array_length(msg) -> int:
    pos = 4
    for d in msg.layout.dim:
        pos = _align(_string(pos, d.label), 4) + 8  # size, stride
    pos = _align(pos, 4) + 4  # data_offset
    return 4 + _float64_sequence(pos, len(msg.data))


#: Exact CDR size of the types whose ``serialize_message`` bytes can be longer than their
#: content: rmw_fastrtps reports its size estimate, which reserves the 8-byte alignment of an
#: empty float64 sequence, so a JointState without efforts gets trailing bytes. Decoders
#: ignore them, but rosbags rejects more than 3 (``CDR message size mismatch``).
_EXACT_LENGTH = {'sensor_msgs/msg/JointState': _joint_state_length,
                 'std_msgs/msg/Float64MultiArray': _float64_multi_array_length}


def serialize_exact(msg, type_name: str) -> bytes:
    """
    Return ``serialize_message(msg)`` without trailing bytes beyond the CDR content.

    :param msg: the message, or its serialized bytes (a raw subscription's): trimmed the same
        way, the length from their :mod:`compliance_planner.cdr` decoding (kept whole when that
        fails).
    """
    exact = _EXACT_LENGTH.get(type_name)
    if isinstance(msg, bytes):
        data = msg
        if exact is None:
            return data
        try:
            msg = cdr.decode(type_name, data)
        except cdr.CdrError:
            return data
    else:
        data = serialize_message(msg)
    if exact is not None:
        n = exact(msg)
        if n < len(data):
            data = data[:n]
    return data


class NodeRecorder:
    """Record a node's inputs and outputs (see the module docstring)."""

    def __init__(self, node, path: str | Path) -> None:
        """
        Open the file and hook the node's subscriptions and publishers.

        :param node: the node, fully built (every subscription and publisher created).
        :param path: the MCAP file; when it exists, the first free ``<stem>.<n><suffix>``
            beside it is written instead (:func:`free_path`: a respawned node keeps the
            recording of the run that failed), see :attr:`path`.
        """
        self._node = node
        #: why the recording stopped (a write error), None while it runs
        self.stopped: str | None = None
        while True:
            self._path = free_path(path)
            try:  # a new file is created, never opened: two nodes started at once each get one
                self._recorder = BagRecorder(
                    self._path, node_name=node.get_name(),
                    metadata={'node': node.get_fully_qualified_name()},
                    exclusive=_regular_or_none(self._path))
                break
            except FileExistsError:  # another process created it since the look
                continue
        self.topics: dict[str, str] = {}
        #: (topic, bytes) written while the clock waited for /clock, kept for its first time
        #: (at most HELD_MAX: then at 0, and no more held until the clock comes)
        self._held: list[tuple[str, bytes]] = []
        self._holding = True
        for sub in list(node.subscriptions):
            t = self._register(sub.topic_name, sub.msg_type)
            if t is not None:
                sub.callback = self._wrap_callback(t, self.topics[t], sub.callback)
        for pub in list(node.publishers):
            t = self._register(pub.topic_name, pub.msg_type)
            if t is not None:
                pub.publish = self._wrap_publish(t, self.topics[t], pub.publish)

    @property
    def path(self) -> str:
        """Return the file written."""
        return self._path

    @property
    def message_count(self) -> int:
        """Return how many messages were written."""
        return self._recorder.message_count

    def _register(self, topic: str, msg_type) -> str | None:
        name = type_name(msg_type)
        if topic in EXCLUDED_TOPICS or name not in RECORDED_TYPES:
            return None
        self._recorder.register(topic, name)
        self.topics[topic] = name
        return topic

    def _write(self, topic: str, data: bytes) -> None:
        rec = self._recorder
        if rec is None:
            return
        clock = self._node.get_clock()
        now = clock.now().nanoseconds
        if now:
            self._holding = True  # (a later wait for /clock, after a reset, holds again)
        elif getattr(clock, 'ros_time_is_active', False) and self._holding:
            self._held.append((topic, data))  # waiting for /clock: written at its first time
            if len(self._held) < HELD_MAX:
                return
            self._holding = False  # memory stays bounded: at 0 from here, as the clock reads
            self._node.get_logger().warning(
                f'recording: {HELD_MAX} messages came while waiting for /clock: they and the '
                'next ones until it comes are logged at time 0')
            topic = None
        try:
            if self._held:
                held, self._held = self._held, []
                for t, d in held:
                    rec.write(t, d, now)
            if topic is not None:
                rec.write(topic, data, now)
        except Exception as exc:  # noqa: B902 - a full disk must not stop the node
            self._recorder = None
            self._stop(str(exc))
            try:
                rec.close()
            except Exception:  # noqa: B902
                pass

    def _stop(self, reason: str) -> None:
        self.stopped = f'recording to {self._path} stopped: {reason}'
        self._node.get_logger().error(self.stopped)

    def _wrap_callback(self, topic: str, type_name: str, callback):
        def record_then_handle(msg):
            if self._recorder is not None:
                self._write(topic, serialize_exact(msg, type_name))
            return callback(msg)
        return record_then_handle

    def _wrap_publish(self, topic: str, type_name: str, publish):
        def publish_and_record(msg):
            if self._recorder is None:
                return publish(msg)
            data = msg if isinstance(msg, bytes) else serialize_exact(msg, type_name)
            publish(data)
            self._write(topic, data)
        return publish_and_record

    def close(self) -> None:
        """
        Write the summary and close the file; idempotent.

        A write error here (the last chunk and the summary are written now: a full disk shows
        here first) is logged as in :meth:`_write`, not raised: the node still shuts down.
        """
        rec, self._recorder = self._recorder, None
        if rec is not None:
            try:
                for t, d in self._held:  # the clock never came: at 0, as the node's clock
                    rec.write(t, d, 0)
                self._held = []
                rec.close()
            except Exception as exc:  # noqa: B902 - as _write: say so, do not stop the node
                self._stop(f'{exc} (while closing: the file is incomplete)')


def _regular_or_none(path: str) -> bool:
    """Return True unless path is there as another thing than a file (a device, a dir)."""
    return os.path.isfile(path) or not os.path.lexists(path)


def free_path(path: str | Path) -> str:
    """
    Return path, or when a file is there, the first free ``<stem>.<n><suffix>`` beside it.

    ``run.mcap`` -> ``run.1.mcap``, ``run.2.mcap``, ...: no recording is overwritten. Only a
    regular file (or a link to one) counts: a device (``/dev/null``), a directory or a
    dangling link is taken as it is (written to, or refused when the file is opened).
    """
    p = Path(path)
    if not os.path.isfile(p):
        return str(path)
    n = 1
    while True:
        candidate = p.with_name(f'{p.stem}.{n}{p.suffix}')
        if not os.path.lexists(candidate):
            return str(candidate)
        n += 1


__all__ = ['EXCLUDED_TOPICS', 'free_path', 'NodeRecorder', 'serialize_exact', 'type_name']
