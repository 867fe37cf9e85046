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

"""The node in-process (a private rclpy Context per test), driven by a test node."""

from pathlib import Path
import time

import numpy as np
from numpy.testing import assert_allclose
import pytest

rclpy = pytest.importorskip('rclpy')
pytest.importorskip('pinocchio')

import compliance_planner.cdr as cdr  # noqa: E402, I100, I202
import compliance_planner.conversions as conv  # noqa: E402
from compliance_planner.demo import (  # noqa: E402
    PHASE_SPRINGS, realisable_stiffness, scenario_grasp, settled_outputs,
)
from compliance_planner.parameters import build_core, read_parameter_file  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from geometry_msgs.msg import Pose, PoseArray  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / 'config' / 'allegro_right.yaml'
NO_RAMP = {'planner.max_stiffness_rate': 0.0, 'planner.max_joint_stiffness_rate': 0.0}
#: No ramps and no staleness: outputs change only when an input does.
QUIET = {**NO_RAMP, 'timeouts.input': 0.0}


class Harness:
    """The node under test and a driver node in one private context."""

    def __init__(self, ctx, overrides, desired_qos=10):
        from compliance_planner.planner_node import CompliancePlannerNode
        self.values = read_parameter_file(CONFIG)
        self.values.update(overrides)
        params = [Parameter(k, value=v) for k, v in self.values.items()]
        self.node = CompliancePlannerNode(context=ctx, parameter_overrides=params,
                                          use_global_arguments=False)
        self.driver = rclpy.create_node('driver', context=ctx, use_global_arguments=False)
        self.executor = SingleThreadedExecutor(context=ctx)
        self.executor.add_node(self.node)
        self.executor.add_node(self.driver)
        core, hand, _ = build_core(self.values)
        self.core = core  # the planning core alone, for the comparison
        self.grasp = scenario_grasp(hand)
        self.fingers = self.grasp['fingers']
        self.js = self.driver.create_publisher(JointState, 'joint_states', 10)
        self.contacts = self.driver.create_publisher(PoseArray, 'contacts', 10)
        self.desired = self.driver.create_publisher(Float64MultiArray, 'desired_stiffness',
                                                    desired_qos)
        self.received: dict[str, list] = {}
        for f in self.fingers:
            for name in ('stiffness', 'joint_stiffness', 'joint_stiffness_diagonal'):
                self._keep(Float64MultiArray, f'fingers/{f}/{name}')
        self._keep(Float64MultiArray, 'compliance_planner/achieved_stiffness')
        self._keep(DiagnosticArray, '/diagnostics')
        self._keep(MarkerArray, 'compliance_planner/markers')

    def _keep(self, msg_type, topic):
        self.received[topic] = []
        self.driver.create_subscription(msg_type, topic, self.received[topic].append, 50)

    def spin(self, seconds, until=None):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)
            if until is not None and until():
                return True
        return until is None

    def wait_connected(self):
        assert self.spin(10.0, lambda: self.desired.get_subscription_count() > 0
                         and self.contacts.get_subscription_count() > 0
                         and self.js.get_subscription_count() > 0)

    def contacts_msg(self, stamp_ns=1, release=None):
        msg = PoseArray()
        msg.header.frame_id = 'palm_link'
        conv.set_stamp(msg.header.stamp, stamp_ns)
        conv.fill_poses(msg.poses, Pose, self.grasp['positions'], self.grasp['quaternions'],
                        released=release)
        return msg

    def send_grasp(self, K, *, stamp_ns=1, desired_first=False):
        js = JointState(name=self.grasp['joint_names'], position=self.grasp['joint_positions'])
        self.js.publish(js)
        self.spin(0.05)
        msg = Float64MultiArray()
        msg.data = conv.to_double_array(K)
        if desired_first:
            self.desired.publish(msg)
            self.spin(0.05)
            self.contacts.publish(self.contacts_msg(stamp_ns))
        else:
            self.contacts.publish(self.contacts_msg(stamp_ns))
            self.spin(0.05)
            self.desired.publish(msg)

    def latest(self, topic):
        msgs = self.received[topic]
        return msgs[-1] if msgs else None

    def expected(self, K, release=None):
        P = np.array(self.grasp['positions'])
        if release is not None:
            P[release] = np.nan
        out, self.t_core = settled_outputs(self.core, self.grasp, P, K,
                                           getattr(self, 't_core', 0.0) + 100.0)
        assert all(f.target_reached for f in out.fingers)
        return out

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.driver.destroy_node()


@pytest.fixture
def harness_factory(ros_domain_id):
    made = []
    ctx = Context()
    rclpy.init(context=ctx)

    def make(desired_qos=10, connect=True, **overrides):
        h = Harness(ctx, overrides, desired_qos)
        made.append(h)
        if connect:
            h.wait_connected()
        return h

    make.context = ctx

    yield make
    for h in made:
        h.close()
    rclpy.shutdown(context=ctx)


def finger_values(h, f):
    return [conv.float64_array_values(h.latest(f'fingers/{f}/{name}'))
            for name in ('stiffness', 'joint_stiffness', 'joint_stiffness_diagonal')]


def all_fingers_received(h):
    return all(h.latest(f'fingers/{f}/{n}') is not None for f in h.fingers
               for n in ('stiffness', 'joint_stiffness', 'joint_stiffness_diagonal'))


def statuses(h):
    out = []
    for msg in h.received['/diagnostics']:
        out.extend(msg.status)
    return out


def test_outputs_equal_the_core(harness_factory):
    h = harness_factory(**QUIET)
    K = realisable_stiffness(h.grasp, PHASE_SPRINGS[0], h.core.config.default_center)
    h.send_grasp(K)
    assert h.spin(5.0, lambda: all_fingers_received(h)
                  and h.latest('compliance_planner/achieved_stiffness') is not None)
    h.spin(0.2)
    expected = h.expected(K)
    for fo in expected.fingers:
        k, kt, d = finger_values(h, fo.finger)
        assert_allclose(k, fo.stiffness.reshape(-1), rtol=1e-12, atol=1e-12)
        assert_allclose(kt, fo.joint_stiffness.reshape(-1), rtol=1e-12, atol=1e-12)
        assert_allclose(d, fo.joint_stiffness_diagonal, rtol=1e-12, atol=1e-12)
        msg = h.latest(f'fingers/{fo.finger}/joint_stiffness')
        labels = ','.join(fo.joint_names)
        assert [(x.label, x.size, x.stride) for x in msg.layout.dim] == [
            (labels, 4, 16), (labels, 4, 4)]
    achieved = conv.float64_array_values(h.latest('compliance_planner/achieved_stiffness'))
    assert_allclose(achieved.reshape(6, 6), K, rtol=1e-6, atol=1e-6)
    assert_allclose(achieved, expected.achieved_stiffness.reshape(-1), rtol=1e-12, atol=1e-12)


def test_released_finger_and_rate_limited_ramp(harness_factory):
    h = harness_factory(**{'planner.max_stiffness_rate': 500.0,
                           'planner.max_joint_stiffness_rate': 5.0})
    # the node-clock time of each step that published: the rate limit is per node-clock
    # second, so a watchdog firing late on a loaded machine takes a larger step, never faster
    stepped_at = []
    core, step = h.node._core, h.node._core.step

    def stepped(now, **kwargs):
        out = step(now, **kwargs)
        if out is not None:
            stepped_at.append(now)
        return out
    core.step = stepped
    K = realisable_stiffness(h.grasp, PHASE_SPRINGS[0], h.core.config.default_center)
    h.send_grasp(K)
    expected = h.expected(K)
    target = expected.fingers[2].stiffness.reshape(-1)

    def ring_at(values):
        msg = h.latest('fingers/ring/stiffness')
        return msg is not None and np.allclose(conv.float64_array_values(msg), values,
                                               atol=1e-9)

    # ramps up from the free-space gains to the plan (watchdog keeps the ramp going)
    assert h.spin(5.0, lambda: ring_at(target))
    series = [conv.float64_array_values(m) for m in h.received['fingers/ring/stiffness']]
    assert len(series) > 3  # it took several steps (about 64 N/m at 500 N/m/s)
    assert_allclose(series[0], 50.0 * np.eye(3).reshape(-1), atol=1e-9)
    steps = np.array([np.max(np.abs(b - a)) for a, b in zip(series, series[1:])])
    dt = np.diff(stepped_at[:len(series)])
    assert np.all(steps <= 500.0 * dt * (1 + 1e-9) + 1e-9), (steps, dt)  # no jump
    # release the ring finger: it goes to its free-space gains
    h.contacts.publish(h.contacts_msg(release=2))
    assert h.spin(5.0, lambda: ring_at(50.0 * np.eye(3).reshape(-1)))


@pytest.mark.parametrize('kind, expected_field', [
    ('size', 'desired_stiffness.data: expected 36 values'),
    ('nan', 'desired_stiffness.data[3]'),
    ('frame', "unknown frame 'world'"),
])
def test_bad_message_gives_error_and_no_output(harness_factory, kind, expected_field):
    h = harness_factory(**QUIET)
    K = realisable_stiffness(h.grasp, PHASE_SPRINGS[0], h.core.config.default_center)
    h.send_grasp(K)
    assert h.spin(5.0, lambda: all_fingers_received(h))
    h.spin(0.2)
    before = {t: len(v) for t, v in h.received.items() if t.startswith('fingers/')}
    if kind == 'frame':
        msg = h.contacts_msg()
        msg.header.frame_id = 'world'
        h.contacts.publish(msg)
    else:
        bad = Float64MultiArray()
        bad.data = [1.0] * 10 if kind == 'size' else [0.0, 0.0, 0.0, float('nan')] + [0.0] * 32
        h.desired.publish(bad)

    def error_seen():
        return any(s.level == b'\x02' and expected_field in s.message for s in statuses(h))

    assert h.spin(5.0, error_seen), [s.message for s in statuses(h)]
    h.spin(0.2)
    after = {t: len(v) for t, v in h.received.items() if t.startswith('fingers/')}
    assert after == before  # nothing was published from the bad message
    # still running: a good message is planned and published
    h.send_grasp(K * 1.5)
    assert h.spin(5.0, lambda: len(h.received['fingers/index/stiffness'])
                  > before['fingers/index/stiffness'])


def test_a_rejected_joint_states_message_is_an_error_at_once(harness_factory):
    """
    A bad joint_states message: an ERROR naming the field at once, not at the periodic rate.

    docs/node.md: a rejected message goes out on /diagnostics at once (unless one of the same
    input went out less than 0.1 s before); the periodic /diagnostics and the watchdog
    step here come once in 100 s.
    """
    h = harness_factory(**QUIET, **{'publish.diagnostics_rate': 0.01,
                                    'publish.watchdog_rate': 0.01})
    K = realisable_stiffness(h.grasp, PHASE_SPRINGS[0], h.core.config.default_center)
    h.send_grasp(K)
    assert h.spin(5.0, lambda: all_fingers_received(h))
    h.spin(0.3)
    q = list(h.grasp['joint_positions'])
    q[1] = float('nan')
    h.js.publish(JointState(name=h.grasp['joint_names'], position=q))

    def error_seen():
        return any(s.level == b'\x02' and 'joint_states.position[1]' in s.message
                   for s in statuses(h))

    assert h.spin(3.0, error_seen), [s.message for s in statuses(h)]


def test_inputs_arrive_as_bytes_and_decode_like_rclpy_messages(harness_factory):
    from rclpy.serialization import serialize_message
    h = harness_factory(**QUIET)
    node = h.node
    subs = {sub.topic_name: sub for sub in node.subscriptions}
    assert all(subs[t].raw for t in ('/joint_states', '/contacts', '/desired_stiffness',
                                     '/desired_stiffness_weights', '/compliance_frame'))
    K = realisable_stiffness(h.grasp, PHASE_SPRINGS[0], h.core.config.default_center)
    js = JointState(name=h.grasp['joint_names'], position=h.grasp['joint_positions'])
    conv.set_stamp(js.header.stamp, 123_000_000_456)
    desired = Float64MultiArray()
    desired.data = conv.to_double_array(K)
    # the callbacks get bytes, as a raw subscription delivers them
    subs['/joint_states'].callback(serialize_message(js))
    subs['/contacts'].callback(serialize_message(h.contacts_msg(stamp_ns=77)))
    subs['/desired_stiffness'].callback(serialize_message(desired))
    core = node.core
    assert core._joint_positions == dict(zip(js.name, js.position))
    assert core._stamps['contacts'][0] == 77
    assert np.array_equal(core._desired, K)
    expected = h.expected(K)
    assert h.spin(5.0, lambda: all_fingers_received(h))
    for fo in expected.fingers:
        got = finger_values(h, fo.finger)
        assert np.array_equal(got[0], fo.stiffness.reshape(-1))
        assert np.array_equal(got[2], fo.joint_stiffness_diagonal)
    # bytes neither the CDR decoder nor rclpy can read: an ERROR naming the input, no output
    before = len(h.received['fingers/index/stiffness'])
    logged = []  # a rejection, not a callback that failed (its status is logged as such)
    h.node.get_logger().error = lambda text, **kw: logged.append(text)
    subs['/desired_stiffness'].callback(b'\x00\x01\x00\x00\xff\xff')
    assert not any('failed' in t for t in logged), logged

    def error_seen():
        return any(s.level == b'\x02' and 'desired_stiffness' in s.message
                   for s in statuses(h))

    assert h.spin(5.0, error_seen), [s.message for s in statuses(h)]
    assert len(h.received['fingers/index/stiffness']) == before
    assert np.array_equal(core._desired, K)  # the last good one kept
    # the reason is the one the offline replay gives for the same bytes in a bag
    from compliance_planner.bag_io import UndecodableMessage
    from compliance_planner.replay import OfflineNode
    offline = OfflineNode(CONFIG)
    try:
        cdr.decode('std_msgs/msg/Float64MultiArray', b'\x00\x01\x00\x00\xff\xff')
    except cdr.CdrError as exc:
        reason = str(exc)
    offline.feed('/desired_stiffness', UndecodableMessage(reason), 1)
    want = offline.core.diagnostics(1e-9)[0].message
    assert 'desired_stiffness: message does not decode: ' in want
    assert want in [s.message for s in statuses(h)]


def test_big_endian_cdr_inputs_are_read_through_rclpy(harness_factory):
    """
    Big-endian CDR, which the node's own decoder does not read, is decoded by rclpy instead.

    CDR carries its byte order in the encapsulation header (``00 00``: big-endian), and
    any ROS 2 reader takes both: the message is planned as it is, not rejected.
    """
    import struct
    h = harness_factory(**QUIET)
    subs = {sub.topic_name: sub for sub in h.node.subscriptions}
    K = realisable_stiffness(h.grasp, PHASE_SPRINGS[0], h.core.config.default_center)
    # header, layout.dim (0 dims), data_offset, data length; the doubles 8-aligned after
    # the 4-byte header
    data = (b'\x00\x00\x00\x00' + struct.pack('>III', 0, 0, 36) + b'\x00' * 4
            + struct.pack('>36d', *K.reshape(-1)))
    subs['/desired_stiffness'].callback(data)
    assert np.array_equal(h.node.core._desired, K)
    assert h.node.core.rejected_count == 0


def test_marker_scale_set_at_run_time_scales_the_ellipsoids(harness_factory):
    """publish.marker_scale (not read-only): semi-axes = scale x principal stiffness."""
    h = harness_factory(**QUIET)
    K = realisable_stiffness(h.grasp, PHASE_SPRINGS[0], h.core.config.default_center)
    h.send_grasp(K)
    assert h.spin(5.0, lambda: all_fingers_received(h))
    scale = 5.0e-5
    assert h.node.set_parameters([Parameter('publish.marker_scale', value=scale)])[0].successful
    desired = next(m for m in h.node.markers(h.node._last_output).markers if m.ns == 'desired')
    # the principal stiffnesses of the translational block (any frame: eigenvalues)
    radii = np.maximum(scale * np.linalg.eigvalsh(K[:3, :3]), 0.001)
    assert_allclose(sorted([desired.scale.x, desired.scale.y, desired.scale.z]),
                    sorted(2.0 * radii), rtol=1e-9)


def test_parameters_rejected_and_changed_at_run_time(harness_factory):
    h = harness_factory(**QUIET)
    node = h.node
    r = node.set_parameters([Parameter('limits.index.joint_stiffness_max',
                                       value=[1.0, 2.0])])[0]
    assert not r.successful and 'limits.index.joint_stiffness_max' in r.reason
    assert '4 values' in r.reason and '[1, 2]' in r.reason
    r = node.set_parameters([Parameter('planner.spring_max', value=-5.0)])[0]
    assert not r.successful and 'planner.spring_max' in r.reason and '-5' in r.reason
    r = node.set_parameters([Parameter('timeouts.on_stale', value='panic')])[0]
    assert not r.successful and "'hold'" in r.reason and 'panic' in r.reason
    r = node.set_parameters([Parameter('hand.base_frame', value='world')])[0]
    assert not r.successful and 'read-only' in r.reason
    r = node.set_parameters([Parameter('planner.spring_min', value=3000.0)])[0]
    assert not r.successful and 'spring_min' in r.reason
    # descriptors carry description and range
    d = node.describe_parameter('planner.spring_max')
    assert 'N/m' in d.description and d.floating_point_range[0].to_value == 1.0e6
    # a run-time bound change replans with the new bound
    K = realisable_stiffness(h.grasp, PHASE_SPRINGS[1], h.core.config.default_center)
    h.send_grasp(K)
    assert h.spin(5.0, lambda: all_fingers_received(h))
    assert node.set_parameters([Parameter('planner.spring_max', value=20.0)])[0].successful

    def capped():
        return all(np.max(np.linalg.eigvalsh(
            conv.float64_array_values(h.latest(f'fingers/{f}/stiffness')).reshape(3, 3)))
            <= 20.0 + 1e-6 for f in h.fingers)

    assert h.spin(5.0, capped)
    assert node.core.config.spring_max == 20.0


def test_markers_and_stamps(harness_factory):
    h = harness_factory(**QUIET, **{'publish.markers_rate': 20.0})
    K = realisable_stiffness(h.grasp, PHASE_SPRINGS[0], h.core.config.default_center)
    stamp = 1_234_000_000_567
    h.send_grasp(K, stamp_ns=stamp, desired_first=True)  # contacts cause the last plan
    assert h.spin(5.0, lambda: h.latest('compliance_planner/markers') is not None)
    markers = h.latest('compliance_planner/markers').markers
    assert {(m.ns, m.id) for m in markers} == {('desired', 0), ('achieved', 0)} | {
        ('fingertips', i) for i in range(4)}
    for m in markers:
        assert m.header.frame_id == 'palm_link'
        assert conv.stamp_to_ns(m.header.stamp) == stamp
        assert min(m.scale.x, m.scale.y, m.scale.z) > 0.0
    tip = next(m for m in markers if m.ns == 'fingertips' and m.id == 1)
    assert_allclose([tip.pose.position.x, tip.pose.position.y, tip.pose.position.z],
                    h.grasp['positions'][1])
    assert h.spin(3.0, lambda: any(conv.stamp_to_ns(m.header.stamp) == stamp
                                   for m in h.received['/diagnostics']))


def test_a_compliance_frame_message_moves_the_frame_and_stamps_the_outputs(harness_factory):
    """
    compliance_frame (PoseStamped, base frame): position, quaternion (x, y, z, w), stamp.

    The achieved stiffness is the planning core's for the same frame given as numbers; the
    markers and /diagnostics carry the message's header stamp (docs/node.md, Stamps).
    """
    from geometry_msgs.msg import PoseStamped
    h = harness_factory(**QUIET, **{'publish.markers_rate': 20.0})
    pub = h.driver.create_publisher(PoseStamped, 'compliance_frame', 10)
    K = realisable_stiffness(h.grasp, PHASE_SPRINGS[0], h.core.config.default_center)
    h.send_grasp(K)
    assert h.spin(5.0, lambda: all_fingers_received(h))
    assert h.spin(5.0, lambda: pub.get_subscription_count() > 0)
    centre = h.core.config.default_center.position + [0.01, -0.005, 0.02]
    q = np.array([0.1, 0.2, 0.3, 0.9]) / np.linalg.norm([0.1, 0.2, 0.3, 0.9])  # x, y, z, w
    stamp = 2_345_000_000_678
    msg = PoseStamped()
    msg.header.frame_id = 'palm_link'
    conv.set_stamp(msg.header.stamp, stamp)
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = map(float, centre)
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = map(float, q)
    assert h.core.on_compliance_frame(centre, q, frame_id='palm_link', stamp_ns=stamp, now=0.0)
    want = h.expected(K).achieved_stiffness
    pub.publish(msg)

    def achieved():
        got = h.latest('compliance_planner/achieved_stiffness')
        return got is not None and np.allclose(conv.float64_array_values(got).reshape(6, 6),
                                               want, rtol=1e-9, atol=1e-9)

    assert h.spin(5.0, achieved)
    assert h.spin(5.0, lambda: any(conv.stamp_to_ns(m.header.stamp) == stamp
                                   for a in h.received['compliance_planner/markers']
                                   for m in a.markers))
    assert h.spin(3.0, lambda: any(conv.stamp_to_ns(m.header.stamp) == stamp
                                   for m in h.received['/diagnostics']))


def test_markers_go_out_only_when_something_changed(harness_factory):
    """docs/node.md: ~/markers at publish.markers_rate when something changed, not every tick."""
    h = harness_factory(**QUIET, **{'publish.markers_rate': 50.0})
    K = realisable_stiffness(h.grasp, PHASE_SPRINGS[0], h.core.config.default_center)
    h.send_grasp(K)
    assert h.spin(5.0, lambda: h.latest('compliance_planner/markers') is not None)
    h.spin(0.3)
    before = len(h.received['compliance_planner/markers'])
    h.spin(0.5)  # 25 ticks, no input, no ramp: nothing changed
    assert len(h.received['compliance_planner/markers']) == before


def test_a_desired_stiffness_stamps_its_outputs_with_its_receive_time(harness_factory):
    """docs/node.md: desired_stiffness has no header: its plan is stamped when it came."""
    h = harness_factory(**QUIET, **{'publish.markers_rate': 20.0})
    K = realisable_stiffness(h.grasp, PHASE_SPRINGS[0], h.core.config.default_center)
    sent = time.time_ns()
    h.send_grasp(K, stamp_ns=1)  # the desired stiffness comes last: it causes the plan
    assert h.spin(5.0, lambda: h.latest('compliance_planner/markers') is not None)
    stamp = conv.stamp_to_ns(h.latest('compliance_planner/markers').markers[0].header.stamp)
    assert sent <= stamp <= time.time_ns(), (sent, stamp)


def test_joint_states_out_of_order_by_their_header_stamps_are_a_warning(harness_factory):
    """docs/node.md: a joint_states stamp older than the one before is a WARN (still used)."""
    h = harness_factory(**QUIET)
    K = realisable_stiffness(h.grasp, PHASE_SPRINGS[0], h.core.config.default_center)
    h.send_grasp(K)
    assert h.spin(5.0, lambda: all_fingers_received(h))
    for stamp in (20_000_000_000, 10_000_000_000):  # the second is older
        js = JointState(name=h.grasp['joint_names'], position=h.grasp['joint_positions'])
        conv.set_stamp(js.header.stamp, stamp)
        h.js.publish(js)
        h.spin(0.1)

    def warned():
        return any(s.level == b'\x01' and 'joint_states' in s.message
                   and 'out of order' in s.message for s in statuses(h))

    assert h.spin(3.0, warned), [s.message for s in statuses(h)][-5:]


def test_stale_inputs_warn_and_ramp_to_free_space(harness_factory):
    h = harness_factory(**NO_RAMP, **{'timeouts.input': 0.3,
                                      'timeouts.on_stale': 'ramp_to_free_space'})
    K = realisable_stiffness(h.grasp, PHASE_SPRINGS[0], h.core.config.default_center)
    h.send_grasp(K)
    assert h.spin(5.0, lambda: all_fingers_received(h))

    def stale_warned():
        return any(s.level == b'\x01' and 'stale input' in s.message for s in statuses(h))

    assert h.spin(5.0, stale_warned)

    def all_free():
        return all(np.allclose(finger_values(h, f)[0], 50.0 * np.eye(3).reshape(-1))
                   for f in h.fingers)

    assert h.spin(5.0, all_free)


def test_an_unexpected_exception_in_a_callback_keeps_the_node_up(harness_factory):
    """A bug inside an input callback becomes an ERROR naming the input, not a dead node."""
    h = harness_factory(**QUIET)
    K = realisable_stiffness(h.grasp, PHASE_SPRINGS[0], h.core.config.default_center)
    h.send_grasp(K)
    assert h.spin(5.0, lambda: all_fingers_received(h))
    before = len(h.received['fingers/index/stiffness'])
    real = h.node._core.on_desired

    def broken(*args, **kwargs):
        raise RuntimeError('injected failure')

    h.node._core.on_desired = broken
    msg = Float64MultiArray()
    msg.data = conv.to_double_array(K)
    h.desired.publish(msg)
    assert h.spin(5.0, lambda: any(
        s.level == DiagnosticStatus.ERROR and 'desired_stiffness' in s.message
        and 'injected failure' in s.message for s in statuses(h)))
    assert len(h.received['fingers/index/stiffness']) == before  # nothing from that message
    h.node._core.on_desired = real  # the node still runs and plans again
    h.desired.publish(msg)
    assert h.spin(5.0, lambda: len(h.received['fingers/index/stiffness']) > before)


def test_node_time_is_its_clock_system_or_simulated(harness_factory):
    h = harness_factory()
    ns, s = h.node._now()
    assert abs(ns - h.node.get_clock().now().nanoseconds) < 50_000_000  # same clock, 50 ms
    assert s == ns * 1e-9
    h.node.set_parameters([Parameter('use_sim_time', value=True)])  # no /clock yet: time 0
    assert h.node.get_clock().ros_time_is_active
    assert h.node._now() == (h.node.get_clock().now().nanoseconds, 0.0)


def _planner_status(h):
    for msg in reversed(h.received['/diagnostics']):
        for s in msg.status:
            if s.name == 'compliance_planner: planner':
                return s
    return None


@pytest.mark.parametrize('mode, timeout', [('on_input', 0.0), ('timer', 0.0),
                                           ('on_input', 0.5), ('timer', 0.5)])
def test_sim_time_without_a_clock_plans_nothing_and_says_so(harness_factory, mode, timeout):
    """
    use_sim_time and no /clock: no setpoint at node time 0, a WARN naming /clock.

    Once the clock runs, the inputs kept are planned, also with ``timeouts.input`` on: they
    count as received at the clock's start (before, received at 0 they were stale at once
    and the fingers got free-space gains; found by the review of the fix). Also in timer
    mode, where no step runs at node time 0 (before, clock_started was never called there).
    """
    from rosgraph_msgs.msg import Clock as ClockMsg
    h = harness_factory(**NO_RAMP, use_sim_time=True,
                        **{'publish.mode': mode, 'timeouts.input': timeout})
    K = realisable_stiffness(h.grasp, PHASE_SPRINGS[0], h.core.config.default_center)
    h.send_grasp(K)

    def waiting():
        s = _planner_status(h)
        return s is not None and s.message.startswith('waiting for /clock (use_sim_time is '
                                                      'true)')

    assert h.spin(5.0, waiting)
    assert _planner_status(h).level == DiagnosticStatus.WARN
    n = len(h.received['/diagnostics'])
    h.spin(2.6)  # publish.diagnostics_rate 1 Hz, on a steady clock meanwhile
    assert len(h.received['/diagnostics']) >= n + 2 and waiting()
    assert not h.received['compliance_planner/achieved_stiffness']
    assert not any(h.received[f'fingers/{f}/{name}'] for f in h.fingers
                   for name in ('stiffness', 'joint_stiffness', 'joint_stiffness_diagonal'))
    # the clock comes: the inputs kept are planned, as without sim time
    clock_pub = h.driver.create_publisher(ClockMsg, '/clock', 10)
    t = [1000.0]

    def tick():
        t[0] += 0.01
        msg = ClockMsg()
        conv.set_stamp(msg.clock, int(t[0] * 1e9))
        clock_pub.publish(msg)
        return all_fingers_received(h) and not waiting()

    end = time.monotonic() + 10.0
    while not tick() and time.monotonic() < end:
        h.spin(0.01)
    assert all_fingers_received(h) and not waiting()
    h.spin(0.2)
    expected = h.expected(K)
    for fo in expected.fingers:
        k, kt, d = finger_values(h, fo.finger)
        assert_allclose(k, fo.stiffness.reshape(-1), rtol=1e-12, atol=1e-12)
        first = conv.float64_array_values(h.received[f'fingers/{fo.finger}/stiffness'][0])
        assert_allclose(first, fo.stiffness.reshape(-1), rtol=1e-12, atol=1e-12)


def test_held_diagnostics_go_out_on_a_steady_timer_only_while_the_clock_stands(
        harness_factory):
    """
    The steady backstop publishes a held /diagnostics only when the node clock stood still.

    On a clock that runs the next step publishes it, as the offline replay does; before, a
    watchdog slower than the backstop (or a slow sim clock) made the node publish one the
    replay could not (found by the review of the pacing).
    """
    import time as _time
    h = harness_factory(**QUIET)
    node = h.node
    h.spin(0.3)
    n = node._published[node._diag_topic]
    now = node._now()[1]
    node._pace.pending = True
    node._held_since = (_time.monotonic() - 5.0, now - 1.0)  # the clock ran since
    node._flush_status_log()
    assert node._published[node._diag_topic] == n and node._pace.pending
    node._held_since = (_time.monotonic() - 5.0, node._now()[1])
    t_still = node._held_since[1]
    node._now = lambda: (int(t_still * 1e9), t_still)  # stood still
    node._flush_status_log()
    assert node._published[node._diag_topic] == n + 1 and not node._pace.pending
    # the clock moved a little after the hold (one /clock tick, less than the pacing's 0.1 s:
    # no step publishes it), then stood still, or went back and stood: it goes out once the
    # clock stood still for a tick of the steady timer (before: never, the clock was not at
    # the time of the hold)
    for moved in (0.05, -3.0):
        node._pace.pending = True
        t_hold = node._now()[1]
        node._held_since = (_time.monotonic() - 5.0, t_hold)
        node._now = lambda t=t_hold + moved: (int(t * 1e9), t)
        node._flush_status_log()  # the clock moved since the hold: not yet
        assert node._published[node._diag_topic] == n + 1 and node._pace.pending
        node._flush_status_log()  # it stood still since the last tick
        assert node._published[node._diag_topic] == n + 2 and not node._pace.pending
        n += 1


def test_sync_reports_the_clock_and_the_inputs_handled(harness_factory):
    import json
    from std_srvs.srv import Trigger
    h = harness_factory(**QUIET)
    client = h.driver.create_client(Trigger, '/compliance_planner/sync')
    assert h.spin(10.0, client.service_is_ready)

    def state():
        future = client.call_async(Trigger.Request())
        assert h.spin(5.0, future.done)
        reply = future.result()
        assert reply.success
        return json.loads(reply.message)

    first = state()
    assert set(first['handled']) == {
        '/contacts', '/desired_stiffness', '/desired_stiffness_weights', '/compliance_frame',
        '/joint_states'}
    assert all(n == 0 for n in first['handled'].values())
    assert abs(first['clock_ns'] - h.node.get_clock().now().nanoseconds) < 5e9
    js = JointState(name=h.grasp['joint_names'], position=h.grasp['joint_positions'])
    h.js.publish(js)
    bad = Float64MultiArray()
    bad.data = [1.0, 2.0]  # rejected: still handled
    h.desired.publish(bad)
    assert h.spin(5.0, lambda: state()['handled']['/joint_states'] == 1
                  and state()['handled']['/desired_stiffness'] == 1)
    assert state()['handled']['/contacts'] == 0
    assert 'executor' not in first  # the harness spins it, not main()
    # the outputs published, per topic: what the harness's subscriptions receive (the live
    # replay's lockstep waits for exactly these)
    K = realisable_stiffness(h.grasp, PHASE_SPRINGS[0], h.core.config.default_center)
    h.send_grasp(K)
    assert h.spin(5.0, lambda: all_fingers_received(h)
                  and h.latest('compliance_planner/achieved_stiffness') is not None)
    h.spin(0.3)
    published = state()['published']
    kept = {'/' + t if not t.startswith('/') else t: msgs for t, msgs in h.received.items()}
    assert set(kept) <= set(published), (set(kept) - set(published))
    for f in h.fingers:
        for name in ('damping', 'joint_damping', 'joint_damping_diagonal'):
            assert f'/fingers/{f}/{name}' in published
    # /diagnostics goes out from the start, before the harness's subscription may match
    diagnostics = len(kept.pop('/diagnostics'))
    assert published['/diagnostics'] >= diagnostics > 0
    assert {t: published[t] for t in kept} == {t: len(m) for t, m in kept.items()}
    assert published['/compliance_planner/achieved_stiffness'] >= 1
    # the planner status's counts: one bad message, then plans of a realisable (feasible)
    # target, none of them infeasible
    counts = state()['counts']
    assert counts['rejected_messages'] == 1, counts
    assert counts['plans'] >= 1 and counts['infeasible_plans'] == 0, counts


def test_rates_too_low_for_rcl_get_the_longest_timer_period(harness_factory):
    import compliance_planner.replay as replay
    from compliance_planner.parameters import MAX_TIMER_PERIOD_S
    rates = {'publish.watchdog_rate': 1e-300, 'publish.diagnostics_rate': 5e-324,
             'publish.markers_rate': 1e-12}
    h = harness_factory(**QUIET, **rates)
    with pytest.raises(OverflowError):  # what these rates (the schema's > 0) did uncapped
        h.driver.create_timer(1.0 / rates['publish.watchdog_rate'], lambda: None)
    longest = int(MAX_TIMER_PERIOD_S * 1e9)
    assert sorted(t.timer_period_ns for t in h.node.timers)[-3:] == [longest] * 3
    assert replay.timer_periods({'publish.mode': 'on_input', 'publish.rate': 100.0,
                                 **rates}) == [longest] * 3  # the offline timer model too
    K = realisable_stiffness(h.grasp, PHASE_SPRINGS[0], h.core.config.default_center)
    h.send_grasp(K)  # and the node plans as usual
    assert h.spin(5.0, lambda: all_fingers_received(h))


def test_timer_mode_and_ramp_timers_get_the_longest_period_too(harness_factory):
    from compliance_planner.parameters import MAX_TIMER_PERIOD_S, timer_period_s
    h = harness_factory(**QUIET, **{
        'publish.mode': 'timer', 'publish.rate': 1e-300, 'output.ramp_rate': 1e-300,
        'output.adapter': ['ros2_control'], 'output.ros2_control.initial_stiffness': 0.0,
        'output.ros2_control.initial_damping': 0.0})
    periods = [t.timer_period_ns for t in h.node.timers]
    # the publish timer and ros2_control's ramp timer
    assert periods.count(int(MAX_TIMER_PERIOD_S * 1e9)) == 2
    for bad in (0.0, -1.0, float('nan')):
        with pytest.raises(ValueError):
            timer_period_s(bad)


def test_every_parameter_reads_over_get_parameters(harness_factory):
    """
    Every declared name reads over GetParameters at once; the empty arrays read as [].

    Arrays whose default is empty were left not set, and rclpy's service then answers
    nothing at all for a request that names one: `ros2 param dump` got no value.
    """
    from rcl_interfaces.msg import ParameterType
    from rclpy.parameter_client import AsyncParameterClient
    h = harness_factory(**QUIET)
    names = sorted(h.node._specs)
    client = AsyncParameterClient(h.driver, h.node.get_fully_qualified_name())
    assert h.spin(10.0, lambda: client.services_are_ready())
    future = client.get_parameters(names)
    assert h.spin(10.0, future.done)
    values = future.result().values
    assert len(values) == len(names)
    by_name = dict(zip(names, values))
    weights = by_name['planner.weights']
    assert weights.type == ParameterType.PARAMETER_DOUBLE_ARRAY
    assert list(weights.double_array_value) == []
    assert all(v.type != ParameterType.PARAMETER_NOT_SET for v in values), [
        n for n, v in by_name.items() if v.type == ParameterType.PARAMETER_NOT_SET]


def test_limits_set_at_run_time_reach_the_adapters_bounds(harness_factory):
    """limits.<finger>.joint_stiffness_max set on the node bounds its adapter's ramps too."""
    h = harness_factory(**QUIET, **{
        'output.adapter': ['ros2_control'], 'output.ros2_control.initial_stiffness': 0.0,
        'output.ros2_control.initial_damping': 0.0,
        'output.safety.index.stiffness_min': [0.2]})  # (read-only)
    (adapter,) = h.node.adapters
    ramps = adapter._ramps
    before = ramps.ramp('index').bounds.stiffness_max.copy()
    ring = ramps.ramp('ring').bounds.stiffness_max.copy()
    r = h.node.set_parameters([Parameter('limits.index.joint_stiffness_max',
                                         value=[0.25, 0.5, 0.75, 1.0])])[0]
    assert r.successful, r.reason
    assert_allclose(ramps.ramp('index').bounds.stiffness_max, [0.25, 0.5, 0.75, 1.0])
    assert not np.allclose(before, [0.25, 0.5, 0.75, 1.0])
    assert_allclose(ramps.ramp('ring').bounds.stiffness_max, ring)  # the others keep theirs
    # a limit below output.safety.index.stiffness_min gives the adapter no bounds: refused
    # (before: accepted, then update_limits raised in the post-set callback, which skipped
    # the rest of it on this and every later change: the marker scale, damping, the replan)
    r = h.node.set_parameters([Parameter('limits.index.joint_stiffness_max',
                                         value=[0.1] * 4)])[0]
    assert not r.successful
    assert 'adapter ros2_control, finger index: ' in r.reason, r.reason
    assert_allclose(ramps.ramp('index').bounds.stiffness_max, [0.25, 0.5, 0.75, 1.0])
    r = h.node.set_parameters([Parameter('publish.marker_scale', value=3e-4)])[0]
    assert r.successful, r.reason
    assert h.node._marker_scale == 3e-4


def qos_warned(h, topic, policy, hint):
    """Return whether the latest diagnostics WARN of a QoS the input cannot take, with hint."""
    d = h.latest('/diagnostics')
    return d is not None and any(
        f'{topic}: a publisher offers a QoS this subscription cannot take ({policy})'
        in s.message and hint in s.message and s.level == DiagnosticStatus.WARN
        for s in d.status)


def test_a_publisher_with_an_incompatible_qos_is_named_in_the_diagnostics(harness_factory):
    """joint_states at the sensor-data QoS (best effort) to reliable inputs: WARN, what to do."""
    from rclpy.qos import qos_profile_sensor_data
    h = harness_factory()
    best_effort = h.driver.create_publisher(JointState, 'joint_states', qos_profile_sensor_data)

    def warned():
        return qos_warned(h, 'joint_states', 'RELIABILITY', 'qos.reliability: best_effort')
    assert h.spin(10.0, warned), h.latest('/diagnostics')
    # a message from a publisher that matches clears it
    h.js.publish(JointState(name=h.grasp['joint_names'], position=h.grasp['joint_positions']))
    assert h.spin(10.0, lambda: not warned())
    h.driver.destroy_publisher(best_effort)


def test_another_publisher_on_a_finger_topic_is_a_warning_naming_it(harness_factory):
    """
    Another node on a finger output topic: a ``compliance_planner: outputs`` WARN naming it.

    Two hands' planners told apart only by ``-r __node:=`` publish on the same finger topics:
    a controller got both hands' gains interleaved, every status OK (found by an audit of a
    two-hand setup). The WARN goes once the other publisher is gone.
    """
    from std_msgs.msg import Float64MultiArray as F64
    h = harness_factory(**QUIET, **{'publish.diagnostics_rate': 5.0})

    def outputs_status():
        for msg in h.received['/diagnostics'][-1:]:
            for st in msg.status:
                if st.name == 'compliance_planner: outputs':
                    return st
        return None
    h.spin(0.5)
    assert h.received['/diagnostics'] and outputs_status() is None
    other = h.driver.create_publisher(F64, 'fingers/ring/joint_stiffness', 1)
    assert h.spin(10.0, lambda: outputs_status() is not None)
    st = outputs_status()
    assert st.level == DiagnosticStatus.WARN, st
    assert st.message.startswith('another node publishes on /fingers/ring/joint_stiffness: '), st
    assert {v.key: v.value for v in st.values}['topics'] == (
        '/fingers/ring/joint_stiffness')
    h.driver.destroy_publisher(other)
    assert h.spin(10.0, lambda: h.received['/diagnostics'] and outputs_status() is None)


LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


def test_a_latched_desired_stiffness_from_before_the_start_is_planned_with(harness_factory):
    """
    qos.durability: transient_local: a setpoint latched before the node started is received.

    The hand stack publishes the desired stiffness once, latched, and the node starts later:
    with the default (volatile) it would wait for a desired stiffness forever.
    """
    K = np.diag([300.0, 300.0, 300.0, 3.0, 3.0, 3.0])
    stack = rclpy.create_node('hand_stack', context=harness_factory.context,
                              use_global_arguments=False)
    latched = stack.create_publisher(Float64MultiArray, 'desired_stiffness', LATCHED)
    latched.publish(Float64MultiArray(data=conv.to_double_array(K)))
    try:
        h = harness_factory(desired_qos=LATCHED, **QUIET, **{'qos.durability': 'transient_local'})
        h.js.publish(JointState(name=h.grasp['joint_names'],
                                position=h.grasp['joint_positions']))
        h.spin(0.05)
        h.contacts.publish(h.contacts_msg())
        assert h.spin(10.0, lambda: all_fingers_received(h)), statuses(h)[-4:]
        expected = h.expected(K)
        for out in expected.fingers:
            np.testing.assert_allclose(finger_values(h, out.finger)[0],
                                       np.asarray(out.stiffness).reshape(-1), atol=1e-9)
    finally:
        stack.destroy_node()


def test_the_topics_qos_is_the_documented_one(harness_factory):
    """
    Each topic's QoS is what docs/node.md gives for qos.*.

    The inputs take qos.reliability; qos.durability applies to the setpoints only (contacts
    and joint_states stay volatile); joint_states has its own depth; the outputs are
    reliable with qos.output_depth.
    """
    h = harness_factory(connect=False, **QUIET, **{
        'qos.reliability': 'best_effort', 'qos.durability': 'transient_local', 'qos.depth': 3,
        'qos.joint_states_depth': 7, 'qos.output_depth': 4})
    subs = {sub.topic_name: sub.qos_profile for sub in h.node.subscriptions}
    latched = ('/desired_stiffness', '/desired_stiffness_weights', '/compliance_frame')
    for topic in (*latched, '/contacts', '/joint_states'):
        qos = subs[topic]
        assert qos.reliability == ReliabilityPolicy.BEST_EFFORT, topic
        assert qos.durability == (DurabilityPolicy.TRANSIENT_LOCAL if topic in latched
                                  else DurabilityPolicy.VOLATILE), topic
        assert qos.depth == (7 if topic == '/joint_states' else 3), topic
    pubs = {pub.topic_name: pub.qos_profile for pub in h.node.publishers}
    for f in h.fingers:
        for name in ('stiffness', 'joint_stiffness', 'joint_stiffness_diagonal', 'damping',
                     'joint_damping', 'joint_damping_diagonal'):
            qos = pubs[f'/fingers/{f}/{name}']
            assert qos.reliability == ReliabilityPolicy.RELIABLE and qos.depth == 4, name
    qos = pubs['/compliance_planner/achieved_stiffness']
    assert qos.reliability == ReliabilityPolicy.RELIABLE and qos.depth == 4


def test_joint_stiffness_max_lowered_at_run_time_bounds_the_diagonal(harness_factory):
    """
    limits.<finger>.joint_stiffness_max at run time: the diagonal stays within it.

    The node replans on the change itself (docs/node.md), not at the next watchdog step: the
    watchdog runs once in 100 s here.
    """
    h = harness_factory(**QUIET, **{'publish.watchdog_rate': 0.01})
    K = realisable_stiffness(h.grasp, PHASE_SPRINGS[0], h.core.config.default_center)
    h.send_grasp(K)
    assert h.spin(5.0, lambda: all_fingers_received(h))
    diagonal = finger_values(h, 'index')[2]
    cap = 0.5 * float(np.max(diagonal))
    n = len(h.values['hand.index.joints'])
    assert h.node.set_parameters([Parameter('limits.index.joint_stiffness_max',
                                            value=[cap] * n)])[0].successful

    def within():
        stiffness, joint, diag = finger_values(h, 'index')
        return (np.all(diag <= cap * (1 + 1e-9))
                and np.all(np.diag(joint.reshape(n, n)) <= cap * (1 + 1e-9)))

    assert h.spin(5.0, within), finger_values(h, 'index')[2]


def test_a_volatile_publisher_of_latched_setpoints_is_named_with_what_to_do(harness_factory):
    """qos.durability: transient_local and a volatile publisher: WARN naming the parameter."""
    h = harness_factory(connect=False, **{'qos.durability': 'transient_local'})

    assert h.spin(10.0, lambda: qos_warned(h, 'desired_stiffness', 'DURABILITY',
                                           'qos.durability: volatile')), h.latest('/diagnostics')


@pytest.mark.parametrize('how', ['-p', 'file'])
def test_an_empty_compliance_centre_is_the_documented_default_not_an_error(
        how, tmp_path, ros_domain_id):
    """
    ``planner.compliance_frame.position: []`` (the centroid of the active contacts) is taken.

    rcl hands an empty list over as "not set" (it cannot tell its type): the node refused
    it at start-up, "expected a list of double values, got None".
    """
    import yaml
    from compliance_planner.planner_node import CompliancePlannerNode
    args = ['--ros-args', '--params-file', str(CONFIG)]
    if how == '-p':
        args += ['-p', 'planner.compliance_frame.position:=[]']
    else:
        data = yaml.safe_load(CONFIG.read_text())
        data['compliance_planner']['ros__parameters']['planner']['compliance_frame'][
            'position'] = []
        path = tmp_path / 'centroid.yaml'
        path.write_text(yaml.safe_dump(data))
        args = ['--ros-args', '--params-file', str(path)]
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        node = CompliancePlannerNode(context=ctx, cli_args=args, use_global_arguments=False)
        try:
            assert node._values()['planner.compliance_frame.position'] == []
            assert node._core.config.default_center is None  # the contacts' centroid
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


def test_a_callback_that_fails_as_the_node_shuts_down_raises_nothing(ros_domain_id):
    """
    Ctrl-C mid-callback: the publish fails on the invalid context, and so does the log.

    The guard's own log raised ("Failed to publish log message to rosout: publisher's
    context is invalid"), out of the callback: a [FATAL] traceback at every such shutdown.
    Now a failure after shutdown is not logged, and a log that fails is let go.
    """
    from compliance_planner.planner_node import CompliancePlannerNode
    ctx = Context()
    rclpy.init(context=ctx)
    node = CompliancePlannerNode(context=ctx, cli_args=['--ros-args', '--params-file',
                                                        str(CONFIG)],
                                 use_global_arguments=False)
    logged = []

    class FailingLogger:
        def error(self, message, **kwargs):
            logged.append(message)
            raise RuntimeError('Failed to publish log message to rosout')

    def publish():
        raise RuntimeError("publisher's context is invalid")
    try:
        node.get_logger = FailingLogger
        guarded = node._guard(publish)
        assert guarded() is None  # the log failed: nothing escapes
        assert len(logged) == 1
        rclpy.shutdown(context=ctx)
        assert guarded() is None and len(logged) == 1  # after shutdown: not even logged

        def interrupted():
            raise KeyboardInterrupt
        assert node._guard(interrupted)() is None  # Ctrl-C mid-callback, at shutdown
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_status_names_carry_the_nodes_name_so_two_hands_stay_apart():
    """The core's 'compliance_planner: ...' names take the node's full name (audit)."""
    from compliance_planner import outputs
    from compliance_planner.node_logic import Status
    statuses = [Status(0, 'compliance_planner: planner', 'ok', ()),
                Status(0, 'compliance_planner: finger index', 'ok', ()),
                Status(0, 'other: thing', 'ok', ())]
    for node, label in (('/compliance_planner', 'compliance_planner'),
                        ('/right_hand/compliance_planner', 'right_hand/compliance_planner'),
                        ('/left_planner', 'left_planner')):
        msg = outputs.diagnostics_message(outputs.rclpy_kit(), statuses, 1,
                                          hardware_id='palm_link',
                                          label=outputs.status_label(node))
        assert [s.name for s in msg.status] == [
            f'{label}: planner', f'{label}: finger index', 'other: thing']


def test_a_namespaced_node_names_its_statuses_with_its_namespace(ros_domain_id):
    """Started in /right_hand: its /diagnostics say right_hand/compliance_planner: planner."""
    from compliance_planner.planner_node import CompliancePlannerNode
    ctx = Context()
    rclpy.init(context=ctx, args=['--ros-args', '-r', '__ns:=/right_hand'])
    try:
        params = [Parameter(k, value=v) for k, v in read_parameter_file(CONFIG).items()]
        node = CompliancePlannerNode(context=ctx, parameter_overrides=params)
        driver = rclpy.create_node('driver', context=ctx, use_global_arguments=False)
        got = []
        driver.create_subscription(DiagnosticArray, '/diagnostics', got.append, 10)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        ex.add_node(driver)
        end = time.monotonic() + 10.0
        while not got and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        assert got, 'no /diagnostics'
        names = [s.name for s in got[-1].status]
        assert 'right_hand/compliance_planner: planner' in names, names
        ex.shutdown()
        node.destroy_node()
        driver.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


def test_an_unknown_parameter_set_at_run_time_is_named(harness_factory):
    """An unknown name gets its name and the closest one (rclpy's answer had no name)."""
    from rcl_interfaces.srv import SetParameters
    h = harness_factory()
    result = h.node.set_parameters_atomically([Parameter('planner.spring_maxx', value=3.0)])
    assert not result.successful
    assert result.reason == ("unknown parameters, not set: 'planner.spring_maxx' (did you mean "
                             "'planner.spring_max'?)")
    # through the parameter service, as a hand stack's tool would set it
    client = h.driver.create_client(SetParameters, '/compliance_planner/set_parameters')
    assert client.wait_for_service(timeout_sec=10.0)
    request = SetParameters.Request()
    request.parameters = [Parameter('planner.spring_maxx', value=3.0).to_parameter_msg(),
                          Parameter('planner.spring_max', value=1500.0).to_parameter_msg()]
    future = client.call_async(request)
    assert h.spin(10.0, future.done)
    bad, good = future.result().results
    assert not bad.successful and "'planner.spring_maxx' (did you mean" in bad.reason
    assert good.successful and h.node.get_parameter('planner.spring_max').value == 1500.0


def test_a_value_of_another_type_at_run_time_gets_the_start_up_reason(harness_factory):
    """An integer for a double (ros2 param set ... 100) is refused by name, as at start-up."""
    from rcl_interfaces.srv import SetParameters, SetParametersAtomically
    h = harness_factory(**QUIET)
    node = h.node
    before = node.get_parameter('timeouts.input').value
    r = node.set_parameters([Parameter('timeouts.input', value=1)])[0]
    assert not r.successful
    assert r.reason == ("parameter 'timeouts.input': expected a double, got 1 (an integer: "
                        'write 1.0)')
    assert node.get_parameter('timeouts.input').value == before
    assert node.describe_parameter('timeouts.input').type == Parameter.Type.DOUBLE.value
    r = node.set_parameters([Parameter('planner.max_stiffness_rate', value='abc')])[0]
    assert not r.successful and r.reason == (
        "parameter 'planner.max_stiffness_rate': expected a double, got 'abc'")
    r = node.set_parameters([Parameter('limits.index.joint_stiffness_max', value=[1, 2, 3, 4])])[0]
    assert not r.successful and 'element 0 is an integer: write 1.0' in r.reason
    # the other refusals as before: range, read-only (whatever the type), rules between values
    r = node.set_parameters([Parameter('planner.spring_max', value=-5.0)])[0]
    assert not r.successful and 'planner.spring_max' in r.reason and '-5' in r.reason
    r = node.set_parameters([Parameter('publish.rate', value=10)])[0]
    assert not r.successful and 'read-only' in r.reason
    r = node.set_parameters([Parameter('qos.depth', value=5)])[0]
    assert not r.successful and 'read-only' in r.reason
    # an empty list is the declared type's, whatever type the sender guessed
    r = node.set_parameters([Parameter('planner.compliance_frame.position',
                                       Parameter.Type.STRING_ARRAY, [])])[0]
    position = node.get_parameter('planner.compliance_frame.position')
    assert r.successful and list(position.value) == []
    assert position.type_ == Parameter.Type.DOUBLE_ARRAY
    # through the services, as ros2 param set sends it; atomically: none of them is set
    client = h.driver.create_client(SetParameters, '/compliance_planner/set_parameters')
    atomic = h.driver.create_client(SetParametersAtomically,
                                    '/compliance_planner/set_parameters_atomically')
    assert client.wait_for_service(timeout_sec=10.0) and atomic.wait_for_service(timeout_sec=10.0)
    request = SetParameters.Request()
    request.parameters = [Parameter('planner.max_stiffness_rate', value=100).to_parameter_msg(),
                          Parameter('planner.spring_max', value=1500.0).to_parameter_msg()]
    future = client.call_async(request)
    assert h.spin(10.0, future.done)
    bad, good = future.result().results
    assert not bad.successful and bad.reason == (
        "parameter 'planner.max_stiffness_rate': expected a double, got 100 (an integer: "
        'write 100.0)')
    assert good.successful and node.get_parameter('planner.spring_max').value == 1500.0
    request = SetParametersAtomically.Request()
    request.parameters = [Parameter('planner.spring_max', value=1000.0).to_parameter_msg(),
                          Parameter('timeouts.input', value=2).to_parameter_msg()]
    future = atomic.call_async(request)
    assert h.spin(10.0, future.done)
    result = future.result().result
    assert not result.successful and "'timeouts.input': expected a double, got 2" in result.reason
    assert node.get_parameter('planner.spring_max').value == 1500.0
    assert node.get_parameter('timeouts.input').value == before
    assert node.set_parameters([Parameter('timeouts.input', value=1.0)])[0].successful


def test_the_events_executor_falls_back_where_stderr_has_no_descriptor(
        monkeypatch, ros_domain_id):
    """
    ``make_executor('events')`` where ``sys.stderr`` is not a file: the single-threaded one.

    rclpy's EventsExecutor calls ``faulthandler.enable()``, which raises
    ``io.UnsupportedOperation`` for a stderr without a file descriptor (pytest's ``capsys``,
    a Jupyter kernel): the replay driver, which takes it, failed there before.
    """
    import io
    import sys
    import tempfile
    from compliance_planner.planner_node import executor_kind, make_executor
    monkeypatch.delenv('COMPLIANCE_PLANNER_EXECUTOR', raising=False)
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        with tempfile.TemporaryFile('w') as real:  # a stderr with a descriptor, whatever
            monkeypatch.setattr(sys, 'stderr', real)  # pytest's --capture mode
            events = make_executor('events', context=ctx)
            assert executor_kind(events) == 'events'
            events.shutdown()
            monkeypatch.setenv('COMPLIANCE_PLANNER_EXECUTOR', 'single_threaded')
            chosen = make_executor('events', context=ctx)
            assert executor_kind(chosen) == 'single_threaded'  # the node's override
            chosen.shutdown()
            driver = make_executor('events', context=ctx, environ=False)  # the driver's
            assert executor_kind(driver) == 'events'
            driver.shutdown()
            monkeypatch.delenv('COMPLIANCE_PLANNER_EXECUTOR')
        monkeypatch.setattr(sys, 'stderr', io.StringIO())
        fallback = make_executor('events', context=ctx)
        assert isinstance(fallback, SingleThreadedExecutor)
        fallback.shutdown()
        with pytest.raises(Exception, match='events.*single_threaded'):
            make_executor('threads', context=ctx)
    finally:
        rclpy.try_shutdown(context=ctx)


def test_an_adapter_whose_push_raises_is_an_error_in_the_diagnostics(harness_factory):
    """
    While an adapter's push raises, its status is ERROR with the reason, until one works.

    Before, the node only logged the exception (throttled): ``/diagnostics`` kept the
    adapter's own "waiting for the first plan" at OK while no gain reached the controller.
    """
    from compliance_planner.errors import InputError
    h = harness_factory(**QUIET, **{
        'output.adapter': ['ros2_control'], 'output.ros2_control.initial_stiffness': 0.0,
        'output.ros2_control.initial_damping': 0.0})
    (adapter,) = h.node.adapters
    push = adapter.push

    def broken(commands, now):
        raise InputError('frame', "unknown frame 'no_such_link'")

    def adapter_status():
        for msg in reversed(h.received['/diagnostics']):
            for st in msg.status:
                if st.name == 'compliance_planner: adapter ros2_control':
                    return st
        return None

    adapter.push = broken
    K = realisable_stiffness(h.grasp, PHASE_SPRINGS[0], h.core.config.default_center)
    h.send_grasp(K)
    assert h.spin(5.0, lambda: (st := adapter_status()) is not None
                  and st.level == DiagnosticStatus.ERROR), adapter_status()
    st = adapter_status()
    assert st.message == ('push failed, these gains were not sent: frame: unknown frame '
                          "'no_such_link'"), st.message
    adapter.push = push  # the next plan's push goes out: the error is gone
    h.send_grasp(2.0 * K, stamp_ns=2)
    assert h.spin(5.0, lambda: (st := adapter_status()) is not None
                  and st.level != DiagnosticStatus.ERROR), adapter_status()
    assert 'push failed' not in adapter_status().message
