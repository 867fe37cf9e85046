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
Fault injection on the running node (DDS, Allegro right hand, config/allegro_right.yaml).

The node runs in this process with a private rclpy Context on its own ROS_DOMAIN_ID, spun by
a SingleThreadedExecutor in a thread (an EventsExecutor spun in a thread keeps the GIL and
starves the publishing test thread); a client node in the same context publishes the inputs
and records every output. One node serves the module's fault tests: each test first brings
it to a planning state with valid inputs, injects one fault, then checks that

- the node is up (the executor thread alive, no callback raised) and recovers: a valid input
  afterwards clears the ERROR and produces new outputs;
- ``/diagnostics`` names the problem (the field or the topic);
- every value published on ``fingers/*/{stiffness, joint_stiffness,
  joint_stiffness_diagonal}`` and ``~/achieved_stiffness`` since the node started is finite,
  the matrices exactly symmetric and PSD, the diagonal gains >= 0.

Also here: a publisher process killed mid-stream (SIGKILL), the 10 kHz flood (10 s in CI,
``slow``, as with ``bench/soak.py --flood``), parameter changes while planning, and the
loopback proof with the node (tcpdump on every non-loopback interface while the node process
and a client exchange messages).
"""

import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time

from builtin_interfaces.msg import Time
from compliance_planner.node_process import node_command, stop_process
from conftest import ros_env
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Point, Pose, PoseArray, PoseStamped, Quaternion
import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from test_fuzz_node_logic import (
    Baseline, contact_message, desired_values, frame_message, joint_message, weight_values,
)


ROOT = Path(__file__).resolve().parent.parent
PARAMS = ROOT / 'config' / 'allegro_right.yaml'
NODE = 'compliance_planner'
#: Every gain topic of a finger, the damping ones too (subscribed: the node computes them).
OUTPUT_KINDS = ('stiffness', 'joint_stiffness', 'joint_stiffness_diagonal', 'damping',
                'joint_damping', 'joint_damping_diagonal')


# --- messages from the numpy baseline ----------------------------------------------------------

def stamp_msg(ns: int) -> Time:
    sec, nanosec = divmod(int(ns), 10 ** 9)
    return Time(sec=int(sec), nanosec=int(nanosec))


def contacts_msg(P, Q, frame: str, stamp_ns: int) -> PoseArray:
    msg = PoseArray()
    msg.header.frame_id = frame
    msg.header.stamp = stamp_msg(stamp_ns)
    for p, q in zip(P, Q):
        msg.poses.append(Pose(position=Point(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                              orientation=Quaternion(x=float(q[0]), y=float(q[1]),
                                                     z=float(q[2]), w=float(q[3]))))
    return msg


def joints_msg(names, positions, stamp_ns: int) -> JointState:
    msg = JointState()
    msg.header.stamp = stamp_msg(stamp_ns)
    msg.name = [str(n) for n in names]
    msg.position = [float(v) for v in positions]
    return msg


def array_msg(values) -> Float64MultiArray:
    return Float64MultiArray(data=[float(v) for v in np.asarray(values).reshape(-1)])


def frame_msg(p, q, frame: str, stamp_ns: int) -> PoseStamped:
    msg = PoseStamped()
    msg.header.frame_id = frame
    msg.header.stamp = stamp_msg(stamp_ns)
    msg.pose.position = Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))
    msg.pose.orientation = Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]),
                                      w=float(q[3]))
    return msg


# --- the harness --------------------------------------------------------------------------------

def check_matrix_message(topic: str, data, *, square: bool = True) -> str | None:
    """Return why a published gain is unsafe, or None (finite, symmetric, PSD / >= 0)."""
    v = np.asarray(data, dtype=float)
    if not np.isfinite(v).all():
        return f'{topic}: non-finite value'
    if not square:
        return None if (v >= 0).all() else f'{topic}: negative gain {v.min()}'
    n = int(round(np.sqrt(v.size)))
    if n * n != v.size:
        return f'{topic}: {v.size} values is not a square matrix'
    K = v.reshape(n, n)
    if not np.array_equal(K, K.T):
        return f'{topic}: not symmetric'
    scale = max(float(np.abs(K).max(initial=0.0)), 1e-300)
    w = float(np.linalg.eigvalsh(K).min(initial=0.0))
    return None if w >= -1e-9 * scale else f'{topic}: not PSD (eigenvalue {w})'


class Harness:
    """The node and a client in one private context, spun in a thread."""

    def __init__(self, *, overrides: list | None = None) -> None:
        from compliance_planner.planner_node import CompliancePlannerNode
        from rclpy.executors import SingleThreadedExecutor
        self.base = Baseline()
        self.domain = int(ros_env()['ROS_DOMAIN_ID'])
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=self.domain)
        self.node = CompliancePlannerNode(
            context=self.context, cli_args=['--ros-args', '--params-file', str(PARAMS)],
            parameter_overrides=overrides or [])
        self.client = rclpy.create_node('reliability_client', context=self.context)
        self.lock = threading.Lock()
        self.counts: dict[str, int] = {}
        self.unsafe: list[str] = []
        self.diagnostics: list[tuple[float, int, str, str]] = []
        self.achieved = 0
        c = self.client
        self.pub = {
            'contacts': c.create_publisher(PoseArray, '/contacts', 10),
            'joint_states': c.create_publisher(JointState, '/joint_states', 10),
            'desired_stiffness': c.create_publisher(Float64MultiArray,
                                                    '/desired_stiffness', 10),
            'desired_stiffness_weights': c.create_publisher(
                Float64MultiArray, '/desired_stiffness_weights', 10),
            'compliance_frame': c.create_publisher(PoseStamped, '/compliance_frame',
                                                   10),
        }
        self.fingers = tuple(self.node.core.config.fingers)
        for f in self.fingers:
            for kind in OUTPUT_KINDS:
                topic = f'fingers/{f}/{kind}'
                c.create_subscription(Float64MultiArray, f'/{topic}',
                                      self._output_cb(topic, not kind.endswith('_diagonal')),
                                      10)
        c.create_subscription(Float64MultiArray, f'/{NODE}/achieved_stiffness',
                              self._output_cb('achieved_stiffness', True), 10)
        c.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 50)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.client)
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()
        self._wait_matched()

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except BaseException as exc:  # noqa: B902 - recorded: the node fell over
            if self.context.ok():
                self.error = exc

    def _wait_matched(self, timeout: float = 5.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if all(p.get_subscription_count() > 0 for p in self.pub.values()):
                return
            time.sleep(0.01)
        raise AssertionError('the node did not subscribe to its inputs')

    def _output_cb(self, topic: str, square: bool):
        def cb(msg):
            reason = check_matrix_message(topic, msg.data, square=square)
            with self.lock:
                self.counts[topic] = self.counts.get(topic, 0) + 1
                if reason:
                    self.unsafe.append(reason)
        return cb

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        t = time.monotonic()
        with self.lock:
            for s in msg.status:
                self.diagnostics.append((t, int.from_bytes(s.level, 'little')
                                         if isinstance(s.level, bytes) else int(s.level),
                                         s.name, s.message))

    def outputs(self) -> int:
        with self.lock:
            return sum(self.counts.values())

    def publish(self, topic: str, msg) -> None:
        self.pub[topic].publish(msg)

    def publish_valid(self) -> None:
        b, ns = self.base, time.time_ns()
        self.publish('joint_states', joints_msg(b.joint_names, b.joint_positions, ns))
        self.publish('compliance_frame', frame_msg(b.center, [0.0, 0.0, 0.0, 1.0], b.frame, ns))
        self.publish('desired_stiffness', array_msg(b.desired))
        self.publish('desired_stiffness_weights', array_msg(np.ones(36)))
        self.publish('contacts', contacts_msg(b.positions, b.quaternions, b.frame, ns))

    def wait_for(self, predicate, timeout: float = 3.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            time.sleep(0.005)
        return predicate()

    def diagnostics_since(self, t0: float) -> list[tuple[float, int, str, str]]:
        with self.lock:
            return [d for d in self.diagnostics if d[0] >= t0]

    def assert_up_and_safe(self) -> None:
        assert self.error is None, f'the node fell over: {self.error!r}'
        assert self.thread.is_alive(), 'the executor thread ended'
        assert self.context.ok()
        with self.lock:
            assert not self.unsafe, self.unsafe[:5]

    def recover(self) -> None:
        """Publish valid inputs until the planner status is no longer ERROR and outputs flow."""
        t0 = time.monotonic()
        before = self.outputs()
        for _ in range(20):
            self.publish_valid()
            if self.wait_for(lambda: self.outputs() > before and self._planner_ok_since(t0),
                             timeout=0.25):
                break
        self.assert_up_and_safe()
        assert self.outputs() > before, 'no output after valid inputs'
        level = self.node.core.diagnostics(self.node.get_clock().now().nanoseconds * 1e-9)[0]
        assert level.level != 2, level

    def _planner_ok_since(self, t0: float) -> bool:
        d = [x for x in self.diagnostics_since(t0) if x[2].endswith(': planner')]
        return bool(d) and d[-1][1] != 2

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=self.context)
        self.thread.join(timeout=5.0)
        self.node.destroy_node()
        self.client.destroy_node()


@pytest.fixture(scope='module')
def harness():
    os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    h = Harness()
    h.publish_valid()
    assert h.wait_for(lambda: h.outputs() > 0, timeout=5.0), 'the node published nothing'
    yield h
    h.assert_up_and_safe()
    h.close()


# --- one test per message fault -------------------------------------------------------------

def _fault_message(h: Harness, fault: str, rng):
    """Return (topic, message, text the planner diagnostic must contain or None)."""
    b = h.base
    topic, what = fault.split(':')
    ns = time.time_ns()
    if topic == 'contacts':
        P, Q, frame, s = contact_message(b, what, rng)
        msg = contacts_msg(P, Q, frame, s - b.stamp_ns + ns)
    elif topic == 'joint_states':
        names, pos = joint_message(b, what, rng)
        msg = JointState()
        msg.header.stamp = stamp_msg(ns)
        msg.name = [str(n) for n in names]
        msg.position = [float(v) for v in pos]
    elif topic == 'desired_stiffness':
        msg = array_msg(desired_values(b, what, rng))
    elif topic == 'desired_stiffness_weights':
        msg = array_msg(weight_values(what, rng))
    else:
        p, q, frame = frame_message(b, what, rng)
        msg = frame_msg(p, q, frame, ns)
    return topic, msg


#: fault -> text that the planner's diagnostic message must contain
MESSAGE_FAULTS = {
    'contacts:too_few_poses': 'contacts.poses: expected 4 poses',
    'contacts:too_many_poses': 'contacts.poses: expected 4 poses',
    'contacts:inf_position': 'infinite value',
    'contacts:zero_quaternion': 'quaternion is not of unit norm (norm 0)',
    'contacts:nan_quaternion': 'quaternion has a non-finite value',
    'contacts:non_unit_quaternion': 'quaternion is not of unit norm',
    'contacts:foreign_frame': "unknown frame 'world'; expected 'palm_link'",
    'contacts:empty_frame': "unknown frame ''",
    'joint_states:nan_position': 'non-finite value nan',
    'joint_states:inf_position': 'non-finite value -inf',
    'joint_states:length_mismatch': 'joint_states.position: expected 16 values',
    'desired_stiffness:asymmetric': 'matrix is not symmetric',
    'desired_stiffness:nan': 'non-finite value nan',
    'desired_stiffness:inf': 'non-finite value inf',
    'desired_stiffness:wrong_size_35': 'got 35 values',
    'desired_stiffness:empty': 'got 0 values',
    'desired_stiffness_weights:negative': 'weights must be >= 0',
    'desired_stiffness_weights:nan': 'non-finite value nan',
    'compliance_frame:nan_position': 'compliance_frame.pose.position: non-finite value',
    'compliance_frame:zero_quaternion': 'quaternion is not of unit norm (norm 0)',
    'compliance_frame:foreign_frame': "unknown frame 'odom'",
    # taken, with a WARN naming the problem (WARNED below)
    'contacts:old_stamp': 'is older than the previous message',
    'contacts:future_stamp': 's ahead of the receive',
    # (taken without a word once the hand's joint states came: an arm on a shared topic)
    'joint_states:unknown_names_only': None,
    # accepted inputs that must still plan safely
    'contacts:finger_out_of_contact': None,
    'contacts:all_out_of_contact': 'no finger in contact',
    'joint_states:extra_unknown': None,
    'joint_states:huge_angles': None,
    'desired_stiffness:indefinite': None,
    'desired_stiffness:huge_1e12': None,
    'desired_stiffness:huge_1e300': None,
    'desired_stiffness:negative_definite': None,
}


#: faults whose message is taken with a WARN (not rejected with an ERROR)
WARNED = ('contacts:old_stamp', 'contacts:future_stamp', 'contacts:all_out_of_contact')


@pytest.mark.ros
@pytest.mark.parametrize('fault', sorted(MESSAGE_FAULTS))
def test_node_survives_fault(harness, fault):
    h = harness
    h.recover()
    rng = np.random.default_rng(7)
    topic, msg = _fault_message(h, fault, rng)
    t0 = time.monotonic()
    expected = MESSAGE_FAULTS[fault]
    h.publish(topic, msg)
    if expected is not None:
        assert h.wait_for(lambda: any(expected in d[3] for d in h.diagnostics_since(t0)
                                      if d[2].endswith(': planner'))), (
            f'no diagnostic names the problem ({expected!r}); got '
            f'{[d[3] for d in h.diagnostics_since(t0)][-3:]}')
        planner = [d for d in h.diagnostics_since(t0) if expected in d[3]][-1]
        assert planner[1] == (1 if fault in WARNED else 2), planner  # WARN or ERROR
    else:
        time.sleep(0.1)
    if expected is None or fault in WARNED:  # taken: no callback raised (the node's guard
        # would turn an exception into a rejection of the message)
        rejected = [d[3] for d in h.diagnostics_since(t0) if 'rejected' in d[3]]
        assert not rejected, rejected
    h.assert_up_and_safe()
    h.recover()


@pytest.mark.ros
def test_contacts_without_joint_states():
    """A fresh node given contacts and a target but no joint states waits and says why."""
    h = Harness()
    try:
        b = h.base
        t0 = time.monotonic()
        h.publish('desired_stiffness', array_msg(b.desired))
        h.publish('contacts', contacts_msg(b.positions, b.quaternions, b.frame, time.time_ns()))
        names, pos = joint_message(b, 'missing_finger', np.random.default_rng(0))
        assert h.wait_for(lambda: any('waiting for joint_states of' in d[3]
                                      for d in h.diagnostics_since(t0)))
        h.publish('joint_states', joints_msg(names, pos, time.time_ns()))
        missing = sorted(set(b.joint_names) - set(names))
        assert h.wait_for(lambda: any(all(j in d[3] for j in missing) and 'waiting' in d[3]
                                      for d in h.diagnostics_since(t0))), \
            [d[3] for d in h.diagnostics_since(t0)]
        assert h.outputs() == 0
        h.assert_up_and_safe()
        h.recover()
    finally:
        h.close()


@pytest.mark.ros
def test_parameter_changes_while_planning(harness):
    """Change bounds, rates and limits from another thread while inputs stream at 1 kHz."""
    h = harness
    h.recover()
    stop = threading.Event()

    def stream():
        rng = np.random.default_rng(1)
        while not stop.is_set():
            b = h.base
            P, Q, frame, _ = contact_message(b, 'moved', rng)
            h.publish('contacts', contacts_msg(P, Q, frame, time.time_ns()))
            h.publish('joint_states', joints_msg(b.joint_names, b.joint_positions,
                                                 time.time_ns()))
            time.sleep(0.001)

    t = threading.Thread(target=stream, daemon=True)
    t.start()
    try:
        changes = [
            [Parameter('planner.spring_max', value=100.0)],
            [Parameter('planner.max_stiffness_rate', value=0.0)],
            [Parameter('planner.spring_min', value=10.0), Parameter('planner.spring_max',
                                                                    value=1500.0)],
            [Parameter('planner.free_space_stiffness', value=0.0)],
            [Parameter('limits.index.joint_stiffness_max', value=[1.0, 1.0, 1.0, 1.0])],
            [Parameter('planner.max_joint_stiffness_rate', value=5.0)],
        ]
        before = h.outputs()
        for params in changes:
            results = h.node.set_parameters(params)
            assert all(r.successful for r in results), [r.reason for r in results]
            time.sleep(0.05)
        # an invalid change is refused with a reason and changes nothing
        bad = h.node.set_parameters([Parameter('planner.spring_min', value=5000.0)])
        assert not bad[0].successful and 'spring_min' in bad[0].reason, bad[0].reason
        bad = h.node.set_parameters([Parameter('planner.spring_max', value=float('nan'))])
        assert not bad[0].successful, 'NaN spring_max accepted'
        # a finger the hand does not have: refused, named (as the parameter services do)
        bad = h.node.set_parameters_atomically([Parameter('contacts.pinky.in_contact',
                                                          value=True)])
        assert not bad.successful and 'contacts.pinky.in_contact' in bad.reason, bad.reason
        assert h.outputs() > before
    finally:
        stop.set()
        t.join(timeout=2.0)
        h.node.set_parameters([
            Parameter('planner.spring_min', value=0.0),
            Parameter('planner.spring_max', value=2000.0),
            Parameter('planner.max_stiffness_rate', value=5000.0),
            Parameter('planner.max_joint_stiffness_rate', value=50.0),
            Parameter('planner.free_space_stiffness', value=50.0),
            Parameter('limits.index.joint_stiffness_max', value=[10.0, 10.0, 10.0, 10.0])])
    h.assert_up_and_safe()
    h.recover()


DYING_PUBLISHER = r"""
import sys, time, math
import rclpy
from geometry_msgs.msg import PoseArray, Pose
from sensor_msgs.msg import JointState
rclpy.init()
node = rclpy.create_node('dying_publisher')
names = sys.argv[1].split(',')
positions = [float(v) for v in sys.argv[2].split(',')]
js_pub = node.create_publisher(JointState, '/joint_states', 10)
print('ready', flush=True)
while True:
    msg = JointState()
    t = time.time_ns()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t, 10 ** 9)
    msg.name = names
    msg.position = positions
    js_pub.publish(msg)
    time.sleep(0.001)
"""


@pytest.mark.ros
def test_publisher_dies_mid_stream(harness):
    """A joint-state publisher process is SIGKILLed mid-stream: the node reports it stale."""
    h = harness
    h.recover()
    b = h.base
    env = ros_env(h.domain)
    proc = subprocess.Popen([sys.executable, '-c', DYING_PUBLISHER, ','.join(b.joint_names),
                             ','.join(repr(float(v)) for v in b.joint_positions)],
                            env=env, stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == 'ready'
        h.publish('contacts', contacts_msg(b.positions, b.quaternions, b.frame,
                                           time.time_ns()))
        time.sleep(0.5)
        # contacts keep coming from the client; joint states only from the dying process
        stop = threading.Event()

        def contacts():
            while not stop.is_set():
                h.publish('contacts', contacts_msg(b.positions, b.quaternions, b.frame,
                                                   time.time_ns()))
                time.sleep(0.01)

        t = threading.Thread(target=contacts, daemon=True)
        t.start()
        time.sleep(0.3)
        t0 = time.monotonic()
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=5)
        assert h.wait_for(lambda: any('stale input: joint_states' in d[3]
                                      for d in h.diagnostics_since(t0)), timeout=3.0), \
            [d[3] for d in h.diagnostics_since(t0)][-3:]
        stop.set()
        t.join(timeout=2.0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5)
    h.assert_up_and_safe()
    h.recover()


def flood(h: Harness, seconds: float, rate_hz: float, *, invalid_every: int = 10,
          at_least: int = 0, longest: float = 30.0) -> dict:
    """
    Publish joint states and contacts (every ``invalid_every``-th one broken) at rate_hz.

    For ``seconds``, and on until ``at_least`` messages are out (a loaded machine sends
    slower), but never longer than ``longest`` seconds.
    """
    b = h.base
    rng = np.random.default_rng(5)
    bad = ['contacts:zero_quaternion', 'joint_states:nan_position', 'desired_stiffness:nan',
           'contacts:foreign_frame']
    period = 1.0 / rate_hz
    start = time.monotonic()
    sent = 0
    next_t = start
    js = joints_msg(b.joint_names, b.joint_positions, time.time_ns())
    while ((time.monotonic() - start < seconds or sent < at_least)
           and time.monotonic() - start < longest):
        if sent % invalid_every == invalid_every - 1:
            topic, msg = _fault_message(h, bad[(sent // invalid_every) % len(bad)], rng)
            h.publish(topic, msg)
        elif sent % 2:
            h.publish('contacts', contacts_msg(b.positions, b.quaternions, b.frame,
                                               time.time_ns()))
        else:
            js.header.stamp = stamp_msg(time.time_ns())
            h.publish('joint_states', js)
        sent += 1
        next_t += period
        delay = next_t - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    seconds = time.monotonic() - start
    # let the flood's last messages in: one still in flight after a recovery rejects again
    # (the planner ERROR a recovery then finds); drained when the node's plan and rejected
    # counts stay the same for 0.3 s
    core, counts, since = h.node.core, None, time.monotonic()
    end = since + 10.0
    while time.monotonic() < end:
        now_counts = (core.plan_count, core.rejected_count)
        if now_counts != counts:
            counts, since = now_counts, time.monotonic()
        elif time.monotonic() - since >= 0.3:
            break
        time.sleep(0.02)
    return {'sent': sent, 'seconds': seconds}


@pytest.mark.ros
@pytest.mark.slow
def test_flood_10khz_for_10s(harness):
    """10 kHz of mixed valid and invalid inputs asked for 10 s (issue 6's flood)."""
    h = harness
    h.recover()
    before = h.outputs()
    stats = flood(h, 10.0, 10_000.0, at_least=25_000)
    assert stats['sent'] >= 25_000, stats  # the client could not keep up at all otherwise
    h.assert_up_and_safe()
    assert h.outputs() > before
    h.recover()


# --- loopback proof with the node -----------------------------------------------------------

@pytest.mark.ros
def test_node_traffic_stays_on_loopback(tmp_path):
    """Capture every non-loopback interface while the node process and a client talk."""
    import test_dds_loopback as lb
    with lb.rtps_capture(tmp_path) as check:
        env = ros_env()
        env.setdefault('AMENT_PREFIX_PATH', sys.prefix)
        node = subprocess.Popen(node_command(PARAMS), env=env,
                                cwd=str(ROOT), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                text=True)
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=int(env['ROS_DOMAIN_ID']))
        client = rclpy.create_node('loopback_client', context=context)
        from rclpy.executors import SingleThreadedExecutor
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(client)
        received = [0]
        try:
            base = Baseline()
            subs = [client.create_subscription(
                Float64MultiArray, f'/fingers/{f}/stiffness',
                lambda m: received.__setitem__(0, received[0] + 1), 10)
                for f in base.template.config.fingers]
            pubs = {
                'joint_states': client.create_publisher(JointState, '/joint_states', 10),
                'contacts': client.create_publisher(PoseArray, '/contacts', 10),
                'desired_stiffness': client.create_publisher(Float64MultiArray,
                                                             '/desired_stiffness', 10),
                'compliance_frame': client.create_publisher(PoseStamped,
                                                            '/compliance_frame', 10),
            }
            deadline = time.monotonic() + 20.0
            while time.monotonic() < deadline and received[0] < 12:
                ns = time.time_ns()
                pubs['joint_states'].publish(joints_msg(base.joint_names, base.joint_positions,
                                                        ns))
                pubs['compliance_frame'].publish(frame_msg(base.center, [0.0, 0.0, 0.0, 1.0],
                                                           base.frame, ns))
                pubs['desired_stiffness'].publish(array_msg(base.desired * (1.0 + 0.1 * (
                    received[0] % 3))))
                pubs['contacts'].publish(contacts_msg(base.positions, base.quaternions,
                                                      base.frame, ns))
                executor.spin_once(timeout_sec=0.02)
                assert node.poll() is None, node.stderr.read()
            del subs
        finally:
            executor.shutdown(timeout_sec=1.0)
            client.destroy_node()
            rclpy.try_shutdown(context=context)
            stop_process(node)
    check(received[0] > 0)
