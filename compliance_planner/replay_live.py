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
``compliance-planner replay --live``: a bag's inputs to a running node over loopback DDS.

The inputs are published in recorded order (their recorded CDR bytes, unchanged) to the node
``/<node_name>`` -- one already running, or one started here with ``--start-node`` -- and
everything it publishes is recorded.

``rate='fast'`` (default), lockstep: each input is published, then the node's ``~/sync``
service (std_srvs/Trigger: the node clock and the messages handled per input topic, as JSON)
is asked until the node has handled every input sent, and the next input is sent only then:
the outputs received up to that point (and the plan topics still on their way, see
:meth:`_Driver.barrier`) are the node's *response* to that input. DDS orders nothing across
topics, so a reply alone proves nothing: under load a ``get_parameters`` round trip, which
is what a node without ``~/sync`` still gets, could overtake the input. This takes the
ordering races out (a joint state overtaken by the contacts that follow it) at a round trip
or two per message. ``wait_for_all_acked`` is not used: with Fast DDS's
default heartbeat period an acknowledgement takes up to 3 s. ``rate='recorded'``: inputs at
their recorded offsets, no barrier (a gap over ``replay.CLOCK_JUMP_NS`` is not waited for);
each step's plan outputs (matched per topic in order, :func:`_step_sets`) answer the inputs
at whose log times the recording holds outputs, in order (:func:`recorded_rate_responses`).

Without ``clock`` the node runs on its own clock, so its receive times are the wall clock,
not the recorded ones: rate-limited ramps and staleness play out in wall time and the node's
watchdog and diagnostics timers tick in wall time. Comparable with the recorded outputs is
then each plan's response: for every input that produced a step's outputs, the last message
per plan topic (finger stiffness, joint stiffness, diagonal, the three damping topics,
achieved stiffness) in its response, against the last recorded messages at that input's log
time (several inputs at one log time take the last recorded sets in order). Equal to 1e-9
when the node's outputs for a plan do not depend on timing (no ramp in progress).

``clock=True`` (``--clock``, lockstep only) runs the node on the bag's clock, as ``ros2 bag
play --clock`` does: the node (started here with ``use_sim_time:=true`` and the
single-threaded executor, or a freshly started one with ``use_sim_time``) gets
``rosgraph_msgs/Clock`` ticks at every input's log time and at every time one of its timers
is due (:func:`compliance_planner.replay.timer_due_times`, the offline replay's timer model:
every timer fires at the first input's time, then at the multiples of its period, as rcl
times them from a clock that started at 0), each tick followed by ``~/sync`` calls until the
node's clock is at the tick (sent again while it is not: ``/clock`` is best effort) and,
when a timer is due, a barrier for the timers it made ready; the inputs follow their tick.
Receive times, ramps, staleness and timers are then the offline replay's, so everything the
node publishes -- every plan, ramp, damping, marker and diagnostics message -- is compared
message by message with the recorded outputs, as the offline replay compares
(:func:`compliance_planner.replay.compare_outputs`): the committed goldens are reproduced
live. A closing tick at the next diagnostics time after the last input makes the node report
its final counts; what it publishes then is not recorded.
See test/test_replay_live.py.
"""

from collections import Counter
from dataclasses import dataclass, field
import json
import os
from pathlib import Path
import subprocess
import tempfile
import time
from typing import BinaryIO, Iterable, Sequence

import compliance_planner.bag_io as bag_io
from compliance_planner.errors import CompliancePlannerError
from compliance_planner.node_process import loopback_env, node_command, stop_process
import compliance_planner.outputs as outputs
from compliance_planner.replay import (
    answers_in_order, CLOCK_JUMP_NS, CUT_SHORT, last_recorded_ns, read_inputs, ReplaySummary,
    skip_unsubscribed, unsubscribed_topics, write_out,
)
import numpy as np


class LiveReplayError(CompliancePlannerError):
    """Raised when the node cannot be reached or stops answering."""


@dataclass
class LiveResponse:
    """
    The plan outputs the node published in response to one input (lockstep mode).

    :ivar index: the input's index in the replayed inputs.
    :ivar topic: the input's topic.
    :ivar log_time: the input's recorded log time, ns.
    :ivar values: plan topic -> the last values received on it in the response.
    :ivar feasible: the planner status's ``feasible`` value after the response (None unknown).
    """

    index: int
    topic: str
    log_time: int
    values: dict[str, np.ndarray]
    feasible: bool | None = None


@dataclass
class LiveSummary(ReplaySummary):
    """
    A live replay's summary; :attr:`responses` per input that produced plan outputs.

    :attr:`dropped`: input topic -> the messages sent that the node never handled (at the
    recorded rate a node that falls behind keeps only the latest of its input queues), from
    its ``~/sync`` counts.
    """

    responses: list[LiveResponse] = field(default_factory=list)
    rate: str = 'fast'
    clock: bool = False
    dropped: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict:
        """Return the JSON form: the offline replay's, and the inputs the node did not take."""
        out = super().to_dict()
        out['dropped'] = dict(self.dropped)
        return out


#: Longest wait for the rest of a plan's outputs once one has arrived, s.
PLAN_SETTLE_S = 0.5

#: At the recorded rate, the node is done when nothing arrived for this long, s.
QUIET_S = 0.3
#: s without an answer after which a ``~/sync`` request is sent again (it only reads).
SYNC_RETRY_S = 2.0

#: s without a message that end the re-sends of a node that published before (its setpoints
#: in force, sent again when the driver's subscriptions match), before the first input.
RESEND_QUIET_S = 0.3


def _plan_topics(values: dict, node_name: str) -> tuple[list[str], str]:
    fingers = list(values.get('hand.fingers') or [])
    finger_topics = [outputs.resolve_topic(outputs.finger_topic(f, n), node_name)
                     for f in fingers
                     for n in outputs.FINGER_OUTPUTS + outputs.DAMPING_OUTPUTS]
    return finger_topics, outputs.resolve_topic(outputs.ACHIEVED_TOPIC, node_name)


def _planner_status(msg, label: str) -> dict[str, str] | None:
    """Return the values of the planner status of the node labelled ``label``, or None."""
    for st in msg.status:
        if st.name == f'{label}: planner':
            return {kv.key: kv.value for kv in st.values}
    return None


def _own_statuses(msg, label: str) -> bool | None:
    """
    Keep in a DiagnosticArray only the statuses of the node labelled ``label``.

    A node's status names start with its label (:func:`outputs.status_label` of its full
    name) and ``': '``; ``/diagnostics`` also carries other nodes' (another hand's planner,
    a driver's).

    :return: True if every status is the node's (``msg`` unchanged), False if some are (the
        others removed from ``msg``, and the node's ``outputs`` status,
        :data:`outputs.GRAPH_STATUS`), None if none is.
    """
    prefix = f'{label}: '
    graph = prefix + outputs.GRAPH_STATUS  # (the DDS graph's: neither replay compares it)
    own = [st for st in msg.status if st.name.startswith(prefix)]
    if not own:
        return None
    if any(st.name == graph for st in own):
        msg.status = [st for st in own if st.name != graph]
        return False if msg.status else None
    if len(own) == len(msg.status):
        return True
    msg.status = own
    return False


class _Driver:
    """The replaying rclpy node: input publishers, output recorders, the barrier."""

    def __init__(self, node_name: str, values: dict, timeout: float) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.event_handler import PublisherEventCallbacks
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        from rcl_interfaces.srv import GetParameters
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseArray, PoseStamped
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray
        from visualization_msgs.msg import MarkerArray
        self._rclpy = rclpy
        self.timeout = float(timeout)
        self.ctx = Context()
        rclpy.init(context=self.ctx, args=[])
        self.node = rclpy.create_node('compliance_planner_replay', context=self.ctx,
                                      use_global_arguments=False,
                                      start_parameter_services=False)
        # the node's default executor: a round trip of the lockstep (input, ~/sync, outputs)
        # costs the driver's dispatch several times, 135-210 us each with the
        # SingleThreadedExecutor (docs/bags.md); not COMPLIANCE_PLANNER_EXECUTOR's choice,
        # which is the node's (a node started here inherits this environment)
        from compliance_planner.planner_node import make_executor
        self.executor = make_executor('events', context=self.ctx, environ=False)
        self.executor.add_node(self.node)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                         reliability=ReliabilityPolicy.RELIABLE)
        types = {bag_io.JOINT_STATE: JointState, bag_io.POSE_ARRAY: PoseArray,
                 bag_io.POSE_STAMPED: PoseStamped, bag_io.FLOAT64_MULTI_ARRAY: Float64MultiArray}
        # the inputs transient local: what a volatile subscription takes and what a node with
        # qos.durability: transient_local requests for its setpoints. It changes nothing for a
        # volatile one (no history is sent to it), and a transient local one gets no history
        # either: connect() waits for every subscription before the first input goes out.
        qos_in = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                            reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.TRANSIENT_LOCAL)
        #: input topic -> the QoS policy a subscription requested and the driver does not offer
        self.incompatible: dict[str, str] = {}
        self.publishers = {t: self.node.create_publisher(
            types[k], t, qos_in, event_callbacks=PublisherEventCallbacks(
                incompatible_qos=lambda info, t=t: self._incompatible_qos(t, info)))
            for t, k in bag_io.INPUT_TOPICS.items()}
        #: the node's contacts.source (from the node once connected; the file's before)
        self.contact_source = str(values.get('contacts.source'))
        self.clock_ns = 0  # the last clock tick (clock mode)
        self.recording = True
        self._clock_pub = None
        self.finger_topics, self.achieved_topic = _plan_topics(values, node_name)
        #: what the node's status names start with: its full name is /<node_name>, the name
        #: its services answer under (a namespace in node_name: right_hand/compliance_planner)
        self.status_label = outputs.status_label(f'/{node_name}')
        self.plan_topics = set(self.finger_topics) | {self.achieved_topic}
        self.received: list[tuple[str, int, bytes, int]] = []  # topic, wall ns, CDR, input
        self.current = -1
        self.window: dict[str, bytes] = {}
        #: recorded rate: (latest input sent, planner status) when each step's achieved
        #: stiffness arrived
        self.steps: list[tuple[int, dict | None]] | None = None
        self.planner: dict[str, str] | None = None
        self.diagnostics_seen = 0
        #: lockstep rounds (an input or a clock tick each, :meth:`publish`, :meth:`tick`): the
        #: round of each achieved stiffness (one per node step) and of the latest planner status
        self.round = 0
        self.step_rounds: list[int] = []
        self.planner_round = -1
        # in the node's publish order, the achieved stiffness last (the order need not hold
        # on arrival: DDS orders nothing across topics; the barrier waits for the outputs
        # the node's ~/sync counts)
        out_types = {t: Float64MultiArray for t in self.finger_topics + [self.achieved_topic]}
        out_types['/diagnostics'] = DiagnosticArray
        out_types[outputs.resolve_topic(outputs.MARKERS_TOPIC, node_name)] = MarkerArray
        self._diag_type = DiagnosticArray
        self.output_topics = frozenset(out_types)
        self._subscriptions = {topic: self.node.create_subscription(
            kind, topic, lambda data, t=topic: self._on(t, data), qos, raw=True)
            for topic, kind in out_types.items()}
        self.client = self.node.create_client(GetParameters, f'/{node_name}/get_parameters')
        self._request = GetParameters.Request(names=['publish.mode'])
        from std_srvs.srv import Trigger
        self._sync = self.node.create_client(Trigger, f'/{node_name}/sync')
        self._sync_request = Trigger.Request()
        self.use_sync = False  # set by connect() when the node offers ~/sync
        #: the executor spinning the node, from ~/sync (None: not said, e.g. an older node)
        self.node_executor: str | None = None
        #: the node's messages published per output topic (finger, achieved stiffness,
        #: diagnostics, markers), from the latest ~/sync (None: not said), and at connect
        self.node_published: dict[str, int] | None = None
        #: the planner's counts (plans, infeasible_plans, rejected_messages) from the latest
        #: ~/sync (None: not said, an older node)
        self.node_counts: dict[str, int] | None = None
        self.published0: dict[str, int] = {}
        self.arrived: dict[str, int] = {}  # output topic -> messages received
        self.sent: dict[str, int] = {}  # input topic -> messages published
        self.sent0: dict[str, int] = {}  # of which: what the node had handled at connect

    def _on(self, topic: str, data: bytes) -> None:
        status = None
        if topic == '/diagnostics':  # the node's statuses only: not another node's
            from rclpy.serialization import deserialize_message, serialize_message
            msg = deserialize_message(data, self._diag_type)
            whole = _own_statuses(msg, self.status_label)
            if whole is None:
                return  # another node's array: not counted, not recorded
            if whole is False:
                data = serialize_message(msg)
            status = _planner_status(msg, self.status_label)
        self.arrived[topic] = self.arrived.get(topic, 0) + 1
        if topic == self.achieved_topic:
            self.step_rounds.append(self.round)
        if self.recording:
            self.received.append((topic, time.time_ns(), data, self.current, self.clock_ns))
            if topic in self.plan_topics:
                self.window[topic] = data
                if self.steps is not None and topic == self.achieved_topic:
                    self.steps.append((self.current, self.planner))
        if status is not None:
            self.planner = status
            self.planner_round = self.round
            self.diagnostics_seen += 1

    def _incompatible_qos(self, topic: str, info) -> None:
        """Note a subscription to an input that requests a QoS its publisher does not offer."""
        from rclpy.qos import qos_policy_name_from_kind
        self.incompatible[topic] = qos_policy_name_from_kind(info.last_policy_kind)

    def spin_until(self, cond, seconds: float) -> bool:
        end = time.monotonic() + seconds
        while not cond():
            left = end - time.monotonic()
            if left <= 0:
                return False
            self.executor.spin_once(timeout_sec=min(left, 0.05))
        return True

    def spin_until_quiet(self, quiet: float, seconds: float) -> bool:
        """Spin until nothing arrived for ``quiet`` s (at most ``seconds``); True if so."""
        end = time.monotonic() + seconds
        while True:
            n = len(self.received)
            if self.spin_until(lambda: len(self.received) > n, quiet) is False:
                return True
            if time.monotonic() > end:
                return False

    def connect(self, proc: subprocess.Popen | None) -> None:
        """
        Wait for the node's parameter service and its subscriptions to the inputs.

        The topics that a node may not subscribe to (:func:`unsubscribed_topics`: contacts
        with ``contacts.source`` ``fingertips``) are waited for once the node's own
        ``contacts.source`` is known (a ``-p`` in ``--node-arg`` or a running node's can
        differ from the parameter file's); those it does not take are not published.
        """
        deadline = time.monotonic() + self.timeout
        optional = set(unsubscribed_topics('fingertips'))

        def ready(topics):
            if proc is not None and proc.poll() is not None:
                raise LiveReplayError(f'the node exited with code {proc.returncode}')
            return self.client.service_is_ready() and all(
                self.publishers[t].get_subscription_count() > 0 for t in topics)
        required = [t for t in self.publishers if t not in optional]
        if self.spin_until(lambda: ready(required), self.timeout):
            source = self.node_parameter('contacts.source')  # None: an older node
            if source is not None:
                self.contact_source = str(source)
            for topic in unsubscribed_topics(self.contact_source):
                self.node.destroy_publisher(self.publishers.pop(topic))
            required = list(self.publishers)
        if not self.spin_until(lambda: ready(required),
                               max(0.0, deadline - time.monotonic())):
            missing = [t for t in required if self.publishers[t].get_subscription_count() == 0]
            started = 'the node started here' if proc is not None else 'a running node'
            if not self.client.service_is_ready():
                hint = (f'{started} is not there under that name: --node-name, or a remap or '
                        'namespace in --node-arg' if proc is not None
                        else 'start one, or use --start-node; or give its --node-name')
                raise LiveReplayError(f'no node answered on {self.client.srv_name} within '
                                      f'{self.timeout:g} s ({hint})')
            qos = [f'{t} ({self.incompatible[t]})' for t in missing if t in self.incompatible]
            if qos:
                why = ('a subscription requests a QoS that the replay publishers '
                       '(reliable, transient local, depth 1000) do not offer: '
                       + ', '.join(qos))
            else:
                why = ('a remap or namespace on its inputs, a QoS its subscriptions request '
                       'that the replay publishers (reliable, transient local, depth 1000) '
                       'do not offer, or a slow start: --timeout')
            raise LiveReplayError(
                f'{started} answers on {self.client.srv_name} but does not subscribe to '
                f'{", ".join(missing)} within {self.timeout:g} s ({why})')
        # ~/sync (this version of the node): a lockstep that does not rely on DDS ordering
        # across topics; without it (an older node) the parameter service round trip is used
        self.use_sync = self.spin_until(self._sync.service_is_ready, 1.0)
        if self.use_sync:
            # the node's counts: a node that ran before has handled messages already
            self.sent = dict(self._node_state()[1])
            if any((self.node_published or {}).get(t) for t in self.plan_topics):
                self._drain_resends()
            self.sent0 = dict(self.sent)
            self.published0 = dict(self.node_published or {})
            self.arrived = {}

    def _drain_resends(self) -> None:
        """
        Let a node that published before send its setpoints in force again, and forget them.

        The node sends its last outputs again to each subscription that matches (a controller
        started after it; planner_node's ``_resend_*``): to the driver's too, here, before the
        first input. They answer no input: taken in, left out of what is compared, and out of
        the counts (the node's ``published``, read again after them).
        """
        subs = [self._subscriptions[t] for t in self.plan_topics]
        self.spin_until(lambda: all(s.get_publisher_count() > 0 for s in subs),
                        min(self.timeout, 2.0))
        self.spin_until_quiet(RESEND_QUIET_S, min(self.timeout, 2.0))
        self.received = [r for r in self.received if r[0] not in self.plan_topics]
        self.window.clear()
        self.step_rounds.clear()
        self.sent = dict(self._node_state()[1])

    @property
    def published(self) -> dict[str, int]:
        """Return input topic -> messages this replay published."""
        return {t: n - self.sent0.get(t, 0) for t, n in self.sent.items()}

    def publish(self, topic: str, data: bytes) -> None:
        """Publish an input's CDR bytes, counted for :meth:`barrier`."""
        self.round += 1
        self.publishers[topic].publish(data)
        self.sent[topic] = self.sent.get(topic, 0) + 1

    def _call(self, client, request):
        """
        Return a service's response to a request that only reads.

        The request is sent again after each :data:`SYNC_RETRY_S` without an answer: a
        service's first request or response can be lost while DDS is still matching the
        client's endpoints (one clean-clone run waited its 20 s for an answer).
        """
        deadline = time.monotonic() + self.timeout
        while True:
            future = client.call_async(request)
            left = deadline - time.monotonic()
            if self.spin_until(future.done, max(0.0, min(SYNC_RETRY_S, left))):
                return future.result()
            client.remove_pending_request(future)
            if time.monotonic() >= deadline:
                raise LiveReplayError(f'the node did not answer on {client.srv_name} '
                                      f'within {self.timeout:g} s')

    def _node_state(self) -> tuple[int, dict[str, int]]:
        """Return the node's clock (ns) and the messages it has handled per input topic."""
        state = json.loads(self._call(self._sync, self._sync_request).message)
        self.node_executor = state.get('executor')
        self.node_published = state.get('published')
        self.node_counts = state.get('counts')
        return int(state['clock_ns']), state['handled']

    def _wait_handled(self, clock_ns: int | None = None) -> None:
        """Return once the node has handled every input sent (and its clock reached a tick)."""
        deadline = time.monotonic() + self.timeout
        while True:
            now_ns, handled = self._node_state()
            inputs_done = all(handled.get(t, 0) >= n for t, n in self.sent.items())
            clock_done = clock_ns is None or now_ns >= clock_ns
            if inputs_done and clock_done:
                return
            if time.monotonic() > deadline:
                raise LiveReplayError(
                    f'the node did not handle the inputs sent within {self.timeout:g} s '
                    f'(sent {self.sent}, handled {handled}; clock {now_ns} ns, tick '
                    f'{clock_ns} ns)')
            if not clock_done:  # /clock is best effort: the tick may have been dropped
                self._clock_pub.publish(self._clock_msg)
            self.executor.spin_once(timeout_sec=0.001)

    def use_clock(self) -> None:
        """Publish ``/clock`` (as rclpy's TimeSource subscribes to it: best effort, depth 1)."""
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        self._clock_msg = Clock()
        self._clock_pub = self.node.create_publisher(
            Clock, '/clock', QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))

    def node_parameter(self, name: str):
        """Return a parameter value of the node (None when it has no such parameter)."""
        from rclpy.parameter import parameter_value_to_python
        from rcl_interfaces.srv import GetParameters
        values = self._call(self.client, GetParameters.Request(names=[name])).values
        return parameter_value_to_python(values[0]) if values else None

    def tick(self, t_ns: int, *, timers: bool) -> None:
        """Set the node's clock to ``t_ns``; return once it (and any timer due) has run."""
        self.round += 1
        self.clock_ns = int(t_ns)
        self._clock_msg.clock.sec, self._clock_msg.clock.nanosec = divmod(int(t_ns), 10 ** 9)
        self.window = {}
        self._clock_pub.publish(self._clock_msg)
        if self.use_sync:  # the node's clock is at the tick: its timers due are ready
            self._wait_handled(clock_ns=self.clock_ns)
            if timers:
                self.barrier()
            return
        self.barrier()
        if timers:
            self.barrier()

    def barrier(self, *, every_input: bool = True) -> None:
        """
        Return once the node has handled everything published before (see module doc).

        :param every_input: wait for every input sent to be handled (lockstep); False for
            inputs sent at the recorded timing, which the node's latest-only inputs may drop.
        """
        if self.use_sync and every_input:
            self._wait_handled()
        else:
            future = self.client.call_async(self._request)
            if not self.spin_until(future.done, self.timeout):
                raise LiveReplayError(f'the node did not answer within {self.timeout:g} s')
        # DDS orders nothing across topics: the reply can overtake some of a plan's outputs.
        deadline = time.monotonic() + PLAN_SETTLE_S
        if self.use_sync and every_input and self.node_published is not None:
            # the node said how many it published: wait for those (at most PLAN_SETTLE_S: a
            # depth-1 output queue may have let one go), not for topics it did not publish
            # now (a wall-clock timer step that began before the input had some of its
            # outputs in the window before: 0.5 s lost waiting for the rest)
            published = {t: n for t, n in self.node_published.items() if t in self.output_topics}
            while (any(self.arrived.get(t, 0) < n - self.published0.get(t, 0)
                       for t, n in published.items()) and time.monotonic() < deadline):
                self.executor.spin_once(timeout_sec=0.005)
            # what did not come by then is not waited for again; what came beyond the count
            # (published after the reply) the next count includes
            for t, n in published.items():
                self.published0[t] = max(self.published0.get(t, 0), n - self.arrived.get(t, 0))
            return
        for _ in range(3):  # outputs published before the reply, still in our queues
            self.executor.spin_once(timeout_sec=0.0)
        # Once one of them is here, wait (at most PLAN_SETTLE_S) until all of them are.
        while (self.window and not self.plan_topics <= self.window.keys()
               and time.monotonic() < deadline):
            self.executor.spin_once(timeout_sec=0.005)

    def close(self) -> None:
        try:
            self.node.destroy_node()
            self.executor.shutdown()
        finally:
            self._rclpy.try_shutdown(context=self.ctx)


def _tail(log, lines: int = 12) -> str:
    """Return the last lines a node we started wrote (its log file), indented."""
    log.flush()
    log.seek(0)
    text = log.read().decode('utf-8', 'replace').rstrip().splitlines()[-lines:]
    return '\n'.join('  ' + line for line in text) if text else '  (nothing)'


def _start_node(params_file, node_args, log, *, clock: bool = False) -> subprocess.Popen:
    # loopback-only DDS unless the user's environment says otherwise (they may run the node)
    env = loopback_env(keep_existing=True)
    if clock:  # the executor is CLOCK_NODE_ARGS's: the variable would override the parameter
        env.pop('COMPLIANCE_PLANNER_EXECUTOR', None)
    root = str(Path(__file__).resolve().parent.parent)
    env['PYTHONPATH'] = root + os.pathsep + env.get('PYTHONPATH', '')
    return subprocess.Popen(node_command(params_file, node_args), env=env, stdout=log,
                            stderr=subprocess.STDOUT)


def _response(index: int, m, window: dict[str, bytes], planner: dict | None) -> LiveResponse:
    """Return the response to input ``m`` (its ``index``) from a window of plan outputs."""
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Float64MultiArray
    vals = {t: np.asarray(deserialize_message(d, Float64MultiArray).data, dtype=float)
            for t, d in window.items()}
    feasible = None
    if planner is not None and 'feasible' in planner:
        feasible = planner['feasible'] == 'True'
    return LiveResponse(index, m.topic, m.log_time, vals, feasible)


def _step_sets(received: list, steps: list, plan_topics: set[str]) -> list:
    """
    Return (latest input sent, plan topic -> CDR bytes, planner status) of each node step.

    DDS keeps each topic's order, not the order across topics (a node that fell behind
    delivers one topic's backlog before another's): the k-th step is the k-th achieved
    stiffness and, on every plan topic with as many messages (the damping topics miss the
    steps whose damping is withheld), the k-th message.
    """
    by_topic: dict[str, list[bytes]] = {}
    for topic, _, data, *_ in received:
        if topic in plan_topics:
            by_topic.setdefault(topic, []).append(data)
    aligned = [t for t, msgs in by_topic.items() if len(msgs) == len(steps)]
    return [(current, {t: by_topic[t][k] for t in aligned}, planner)
            for k, (current, planner) in enumerate(steps)]


def recorded_rate_responses(inputs: list, sets: list, recorded_times: Iterable[int]
                            ) -> list[LiveResponse]:
    """
    Return the responses of a replay at the recorded rate: each set to the input it answers.

    Sent at the recorded timing, an input's outputs arrive after later inputs were sent (a
    plan takes longer than a joint state's millisecond), and the node's steps come in input
    order. So the sets are matched in order to the inputs at whose log times the recording
    holds outputs: each set answers the first such input after the one the previous set
    answered, if that input was sent before the set arrived; a set that arrives before it is
    one of the node's own steps in between (a ramp or watchdog step on its wall clock) and is
    not compared. With no recorded outputs, each set answers the input sent last.

    :param inputs: the replayed inputs (BagMessages), in order.
    :param sets: (index of the latest input sent, plan topic -> CDR bytes, planner status).
    :param recorded_times: the log times of the recorded achieved stiffness messages, ns
        (one per recorded set).
    """
    # n sets recorded at a log time: answers to the last n inputs at that time
    left = Counter(recorded_times)
    if not left:  # nothing to match: each set answers the input sent last
        return [_response(current, inputs[current], window, planner)
                for current, window, planner in sets if current >= 0]
    answered = []
    for i in range(len(inputs) - 1, -1, -1):
        t = inputs[i].log_time
        if left.get(t, 0) > 0:
            left[t] -= 1
            answered.append(i)
    answered.reverse()
    pairs = answers_in_order([current for current, _, _ in sets], answered)
    return [_response(answered[j], inputs[answered[j]], sets[k][1], sets[k][2])
            for k, j in pairs]


def compare_responses(recorded: dict[str, list], responses: list[LiveResponse],
                      summary: ReplaySummary, *, cut_ns: int | None = None) -> None:
    """
    Compare each plan response with the recorded outputs at its input's log time.

    :param recorded: topic -> recorded BagMessages (log-time order).
    :param responses: the live responses, input order.
    :param cut_ns: for a bag cut short (:data:`~compliance_planner.replay.CUT_SHORT`), the
        log time of its last recorded output: a response from then on that has no recorded
        output was cut off the recording, not left out by the node (not compared).
    """
    from compliance_planner.replay import _values_deviation
    at: dict[tuple[str, int], list] = {}
    for topic, msgs in recorded.items():
        for m in msgs:
            at.setdefault((topic, m.log_time), []).append(m.message)
    by_time: dict[int, list[LiveResponse]] = {}
    for r in responses:
        by_time.setdefault(r.log_time, []).append(r)
    worst = 0.0
    for t, group in by_time.items():
        for k, r in enumerate(group):
            back = len(group) - k  # the k-th of n responses at t <-> the n-k-th set from the end
            for topic, values in r.values.items():
                msgs = at.get((topic, t), [])
                if len(msgs) < back:
                    if cut_ns is not None and t >= cut_ns:
                        continue  # the cut took it
                    summary.mismatches.append(f'{topic}: no recorded output for the response '
                                              f'to input {r.index} ({r.topic}, t={t})')
                    continue
                data = getattr(msgs[-back], 'data', None)
                if data is None:  # a recorded output that does not decode
                    summary.mismatches.append(f'{topic}: the recorded output for the response '
                                              f'to input {r.index} does not decode')
                    continue
                ref = np.asarray(data, dtype=float).reshape(-1)
                d = _values_deviation(ref, values)
                summary.compared += 1
                summary.deviation_by_topic[topic] = max(summary.deviation_by_topic.get(
                    topic, 0.0), d)
                worst = max(worst, d)
    if summary.compared:
        summary.max_deviation = worst


def closing_counts(before: dict | None, steps_after: int, closing: dict | None,
                   closing_steps: int) -> tuple[dict | None, str | None]:
    """
    Return the planner status with the node's counts as of its last input, and a note or None.

    For a node whose ``~/sync`` does not give its counts (an older node; this one's does,
    exactly, after the last input). The closing tick (clock mode) goes to the next
    diagnostics time after the last input, for a status with the final counts. The node's
    timers due by then fire too, before its diagnostics timer (created after them): a step of
    the publish timer (``publish.mode: timer``) or the watchdog may plan what the last inputs
    left pending, a plan the offline replay, which ends at the last input, does not make
    (counted: 30 plans for its 29). So
    when the closing tick stepped, the counts are those of the last status before it if the
    node made no step since (a plan publishes a step's outputs), or if its plan count did not
    change; if every step since then planned, the closing tick's one included, that plan is
    taken off (infeasible by the status's ``feasible``, the last plan's). Otherwise which of
    the steps planned is not known: the closing tick's counts, and a note.

    :param before: the last planner status before the closing tick (None: none came).
    :param steps_after: the node's steps (achieved stiffness messages) after that status,
        up to the last input.
    :param closing: the planner status published at the closing tick (None: none came).
    :param closing_steps: the node's steps at the closing tick.
    """
    if closing is None:
        return before, None
    if closing_steps == 0:
        return closing, None
    if before is not None:
        def plans(status):
            return int(status.get('plans', 0))
        if steps_after == 0 or plans(closing) == plans(before):
            out = dict(closing)
            out.update({k: before[k] for k in ('plans', 'infeasible_plans') if k in before})
            return out, None
        if closing_steps == 1 and plans(closing) - plans(before) == steps_after + 1 and (
                'feasible' in closing or 'infeasible_plans' not in closing):
            out = dict(closing, plans=str(plans(closing) - 1))
            if 'infeasible_plans' in closing:
                out['infeasible_plans'] = str(int(closing['infeasible_plans'])
                                              - (closing['feasible'] == 'False'))
            return out, None
    return closing, (f'the counts may include plans of the {closing_steps} step(s) the node '
                     'made at the closing tick after the last input (its timers due by the '
                     'next diagnostics time), which the offline replay does not make')


def node_overrides(node_args: Sequence[str]) -> list[str]:
    """
    Return the parameters a started node's arguments set, as ros2 writes them.

    ``-p NAME:=VALUE`` (or ``--param``) each, and a ``--params-file`` by its file name, in
    order: OUT's metadata ``params`` names them after the ``--params`` files.
    """
    out = []
    args = list(node_args)
    for flag, value in zip(args, args[1:] + [None]):
        if value is None:
            continue
        if flag in ('-p', '--param'):
            out.append(f'-p {value}')
        elif flag == '--params-file':
            out.append(Path(value).name)
    return out


#: Node arguments added in clock mode when the node is started here.
CLOCK_NODE_ARGS = ('-p', 'use_sim_time:=true', '-p', 'publish.executor:=single_threaded')


def replay_live(source: str | Path | BinaryIO, out: str | Path | BinaryIO | None, *,
                params_file: str | Path | Sequence[str | Path], rate: str = 'fast',
                node_name: str = bag_io.NODE_NAME, timeout: float = 10.0,
                start_node: bool = False, node_args: Sequence[str] = (),
                final_diagnostics: bool = True, clock: bool = False,
                remap: dict[str, str] | None = None) -> LiveSummary:
    """
    Publish a bag's inputs to the node over loopback DDS, record and compare its outputs.

    :param source: IN.mcap.
    :param out: OUT.mcap (the inputs at their log times, then the outputs), or None.
    :param params_file: the node's parameter file (its fingers name the output topics; the
        node started with ``start_node`` uses it).
    :param rate: ``'fast'`` (lockstep) or ``'recorded'``.
    :param node_name: the node's name.
    :param timeout: seconds to wait for the node to appear and for each reply.
    :param start_node: start the node as a subprocess (stopped with SIGINT at the end).
    :param node_args: more arguments for the started node, after ``--ros-args
        --params-file PARAMS`` (e.g. ``['-p', 'timeouts.input:=0.0']``).
    :param final_diagnostics: wait (up to one diagnostics period + 0.5 s) for a
        ``/diagnostics`` published after the last input, for exact plan and rejection counts
        (clock mode: after the closing tick).
    :param clock: run the node on the bag's clock (see the module docstring); needs
        ``rate='fast'`` and a node with ``use_sim_time`` (``start_node`` starts one so).
    :param remap: a bag's topic -> the node's topic it is published to (``--remap``).
    :return: the summary (plans and rejections from the node's planner status, relative to
        the first status seen when connecting to a node already running).
    :raises LiveReplayError: when the node does not appear or stops answering.
    """
    import compliance_planner.parameters as prm
    from compliance_planner.replay import (
        clock_jumps, compare_recorded, node_recording, params_label, recording_label,
        timer_due_times, timer_period_ns,
    )
    if rate not in ('fast', 'recorded'):
        raise ValueError(f"rate must be 'fast' or 'recorded', got {rate!r}")
    if clock and rate != 'fast':
        raise ValueError("clock=True needs rate='fast' (lockstep)")
    loopback_env(env=os.environ, keep_existing=True)
    if start_node and 'ROS_DOMAIN_ID' not in os.environ:
        # the node we start and this driver get a domain of their own, not the shared 0
        loopback_env(env=os.environ, keep_existing=True, domain_id=os.getpid() % 100 + 1)
    base, inputs, recorded = read_inputs(source, node_name=node_name, remap=remap)
    summary = LiveSummary(skipped=base.skipped, skip_reasons=base.skip_reasons,
                          rate=rate, clock=bool(clock), notes=list(base.notes))
    values = prm.read_parameter_files(params_file, node_name=node_name)
    values = prm.with_defaults(values, prm.parameter_specs(values.get('hand.fingers') or ()))
    # the wait for a diagnostics array: one period of it, but no longer than the timeout
    diag_period = min(prm.timer_period_s(values['publish.diagnostics_rate']), timeout)
    log = tempfile.TemporaryFile() if start_node else None
    if clock and start_node:
        node_args = list(node_args) + list(CLOCK_NODE_ARGS)
    proc = _start_node(params_file, node_args, log, clock=clock) if start_node else None
    driver = None
    try:
        driver = _Driver(node_name, values, timeout)
        driver.connect(proc)
        # the inputs the node takes, by its own contacts.source
        inputs = skip_unsubscribed(inputs, driver.contact_source, summary)
        t_first = inputs[0].log_time if inputs else 0
        due = timer_due_times(values, [m.log_time for m in inputs]) if clock else {}
        if clock:
            if driver.node_parameter('use_sim_time') is not True:
                raise LiveReplayError('--clock needs the node started with use_sim_time:=true '
                                      '(--start-node does that)')
            executor = driver.node_parameter('publish.executor')
            if executor not in (None, 'single_threaded'):
                raise LiveReplayError(
                    f'--clock needs the node started with publish.executor:=single_threaded '
                    f'(it has {executor!r}: with it, timers on the bag clock do not fire in '
                    'lockstep with the ticks; --start-node does that)')
            if driver.node_executor not in (None, 'single_threaded'):
                raise LiveReplayError(
                    f'--clock needs the node spun by the single-threaded executor (its '
                    f'~/sync says {driver.node_executor!r}, though publish.executor is '
                    f'{executor!r}: COMPLIANCE_PLANNER_EXECUTOR in its environment overrides '
                    'the parameter; --start-node clears it)')
            if any(driver.sent0.values()):
                summary.notes.append(
                    f'the node had handled {sum(driver.sent0.values())} inputs before this '
                    'replay: its counts and timers include them (on the bag clock, start it '
                    'fresh: --start-node)')
            driver.use_clock()
        handled0 = driver._node_state()[1] if driver.use_sync else {}
        baseline = {'plans': 0, 'infeasible_plans': 0, 'rejected_messages': 0}
        if not start_node and not clock:  # counters of a node that ran before
            driver.spin_until(lambda: driver.planner is not None, diag_period + 0.5)
            if driver.planner is not None:
                baseline = {k: int(driver.planner.get(k, 0)) for k in baseline}
        start = time.perf_counter()
        wall0 = time.monotonic()
        wall0_ns = time.time_ns()
        ticks = iter(sorted(due))
        next_tick = next(ticks, None)
        if rate == 'recorded':
            driver.steps = []
        skipped_ns = 0  # recorded rate: the clock jumps, not waited for
        latest = t_first
        for i, m in enumerate(inputs):
            while next_tick is not None and next_tick <= m.log_time:  # the clock, the timers
                driver.tick(next_tick, timers=bool(due[next_tick]))
                next_tick = next(ticks, None)
            if rate == 'recorded':
                if m.log_time - latest > CLOCK_JUMP_NS:
                    skipped_ns += m.log_time - latest
                latest = max(latest, m.log_time)
                at = wall0 + (m.log_time - t_first - skipped_ns) / 1e9
                wait = max(0.0, at - time.monotonic())
                driver.spin_until(lambda: False, wait)  # handles outputs while waiting
                driver.current = i
                driver.publish(m.topic, m.data)
                driver.executor.spin_once(timeout_sec=0.0)
                continue
            driver.window = {}
            driver.current = i
            driver.publish(m.topic, m.data)
            driver.barrier()
            if m.topic == '/joint_states' and not driver.use_sync:
                driver.barrier()  # no output confirms it: a second round trip
            if driver.achieved_topic in driver.window:
                summary.responses.append(_response(i, m, driver.window, driver.planner))
        driver.barrier(every_input=rate == 'fast')
        summary.wall_time_s = time.perf_counter() - start
        if rate == 'recorded':  # a node that fell behind still publishes: until it is quiet
            driver.spin_until_quiet(QUIET_S, timeout)
            if driver.use_sync:
                summary.dropped = _dropped(driver.published, handled0,
                                           driver._node_state()[1])
        # the counts as of the last input, as the node's ~/sync gave them after it (exact)
        counts = driver.node_counts if driver.use_sync else None
        if clock and inputs:  # the closing tick: the node's final counts, not recorded
            driver.recording = False
            before = driver.planner
            steps_after = sum(1 for r in driver.step_rounds if r > driver.planner_round)
            driver.planner = None
            period = timer_period_ns(float(values['publish.diagnostics_rate']))
            driver.tick((inputs[-1].log_time // period + 1) * period, timers=True)
            closing_round = driver.round
        if final_diagnostics:
            seen = driver.diagnostics_seen
            driver.spin_until(lambda: driver.diagnostics_seen > seen, diag_period + 0.5)
        if clock and inputs and counts is not None:
            # the counts at the last input, not after the closing tick's steps (with the
            # closing status, or the last before it if that one did not come)
            status = driver.planner if driver.planner is not None else before
            driver.planner = dict(status or {}, **{k: str(v) for k, v in counts.items()})
        elif clock and inputs:  # an older node: the counts worked out from its statuses
            driver.planner, note = closing_counts(
                before, steps_after, driver.planner,
                sum(1 for r in driver.step_rounds if r >= closing_round))
            if note is not None:
                summary.notes.append(note)
        if driver.planner is not None:
            summary.plans = int(driver.planner.get('plans', 0)) - baseline['plans']
            summary.rejected = (int(driver.planner.get('rejected_messages', 0))
                                - baseline['rejected_messages'])
        if driver.planner is not None and 'infeasible_plans' in driver.planner:
            # the node's count of infeasible plans (ramp and watchdog steps are not plans)
            summary.infeasible = (int(driver.planner['infeasible_plans'])
                                  - baseline['infeasible_plans'])
        else:  # an older node: the responses after which its status said feasible: False
            summary.infeasible = sum(1 for r in summary.responses if r.feasible is False)
        received = list(driver.received)
        if rate == 'recorded':
            summary.responses = recorded_rate_responses(
                inputs, _step_sets(received, driver.steps, driver.plan_topics),
                [m.log_time for m in recorded.get(driver.achieved_topic, ())])
    except LiveReplayError as exc:
        if proc is not None and proc.poll() is not None:  # the node we started: say why
            raise LiveReplayError(f'{exc}; its output ended with:\n{_tail(log)}') from exc
        raise
    finally:
        if driver is not None:
            driver.close()
        if proc is not None:
            stop_process(proc)
            log.close()
    summary.messages_in = len(inputs)
    summary.input_topics = frozenset(m.topic for m in inputs)
    summary.messages_out = len(received)
    summary.clock_jumps = clock_jumps(m.log_time for m in inputs)
    if inputs:
        summary.bag_duration_s = (inputs[-1].log_time - inputs[0].log_time) / 1e9
    produced = []
    for topic, wall_ns, data, index, clock_ns in received:
        if clock:
            t = clock_ns  # the node's clock when it published
        elif rate == 'fast':
            t = inputs[index].log_time if index >= 0 else t_first
        else:  # on the recorded timeline: the wall time since the replay started
            t = t_first + max(wall_ns - wall0_ns, 0)
            if index >= 0:  # after the input it followed (a clock jump not waited for)
                t = max(t, inputs[index].log_time)
        produced.append((topic, t, data))
    metadata = {'replay': f'live ({rate}{", clock" if clock else ""})',
                'params': ', '.join([params_label(params_file, names=True)]
                                    + (node_overrides(node_args) if start_node else []))}
    if out is not None:
        write_out(out, inputs, produced, node_name=node_name, metadata=metadata)
    if clock and recorded:  # everything, message by message, as the offline replay compares
        # a live node runs its adapters: their statuses compare too
        compare_recorded(recorded, produced, summary, node_name=node_name,
                         end_ns=inputs[-1].log_time if inputs and node_recording(source)
                         else None, recorded_label=recording_label(source, node_name),
                         adapters=True)
        return summary
    plan_recorded = {t: ms for t, ms in recorded.items() if t in driver.plan_topics}
    if summary.dropped:
        summary.notes.append(_dropped_note(summary.dropped, driver.published,
                                           bool(plan_recorded)))
        if any(t != '/joint_states' for t in summary.dropped):
            if plan_recorded:  # which input each plan answers is not known: not compared
                summary.not_compared = ('the node did not take every input sent at the '
                                        'recorded rate (see the note)')
            return summary
    if plan_recorded:
        cut_ns = last_recorded_ns(recorded) if CUT_SHORT in summary.notes else None
        compare_responses(plan_recorded, summary.responses, summary, cut_ns=cut_ns)
    return summary


def _dropped(sent: dict[str, int], before: dict[str, int], after: dict[str, int]
             ) -> dict[str, int]:
    """
    Return topic -> messages sent that the node did not handle (its ``~/sync`` counts).

    :param sent: topic -> messages this replay published.
    :param before: topic -> messages the node had handled before the first of them.
    :param after: topic -> messages the node had handled after the last.
    """
    out = {}
    for topic, n in sent.items():
        taken = int(after.get(topic, 0)) - int(before.get(topic, 0))
        if taken < n:
            out[topic] = n - max(taken, 0)
    return out


def _dropped_note(dropped: dict[str, int], sent: dict[str, int], compared: bool) -> str:
    """Return the summary's note on the inputs a node at the recorded rate did not take."""
    what = ', '.join(f'{t} {sent[t] - n} of {sent[t]}' for t, n in sorted(dropped.items()))
    note = (f'the node did not take every input sent at the recorded rate (it took {what}): '
            'it fell behind, and its input queues keep only the latest (qos.depth, '
            'qos.joint_states_depth)')
    if not compared:
        return note
    if any(t != '/joint_states' for t in dropped):
        return (note + '; its plans are not compared with the recorded ones, as which input '
                'each answers is not known: --rate fast takes every input in lockstep')
    return note + '; its joint-space outputs used other joint positions than recorded'


__all__ = ['closing_counts', 'compare_responses', 'LiveReplayError', 'LiveResponse', 'LiveSummary',
           'node_overrides', 'replay_live']
