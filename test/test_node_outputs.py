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

"""The node's damping topics and adapters, in-process (private Context, own ROS domain)."""

from pathlib import Path
import time

import numpy as np
from numpy.testing import assert_allclose
import pytest
import yaml

rclpy = pytest.importorskip('rclpy')
pytest.importorskip('pinocchio')

import compliance_planner.conversions as conv  # noqa: E402, I100, I202
from compliance_planner.damping import finger_damping  # noqa: E402
from compliance_planner.damping_outputs import (  # noqa: E402
    DAMPING_IDLE, damping_settings, DampingOutputs,
)
from compliance_planner.demo import PHASE_SPRINGS, realisable_stiffness  # noqa: E402
from compliance_planner.finger_kinematics import flatten_parameters  # noqa: E402
from compliance_planner.node_logic import FingerOutput  # noqa: E402
from compliance_planner.parameters import parameter_specs, with_defaults  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from test_planner_node import (  # noqa: E402
    all_fingers_received, CONFIG, Harness, NO_RAMP, QUIET, statuses,
)
from visualization_msgs.msg import MarkerArray  # noqa: E402

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parent.parent
DAMPING_TOPICS = ('damping', 'joint_damping', 'joint_damping_diagonal')


def _preset(name):
    data = yaml.safe_load((ROOT / 'config' / 'presets' / f'{name}.yaml').read_text())
    return flatten_parameters(data['compliance_planner']['ros__parameters'])


@pytest.fixture
def make(ros_domain_id):
    """Yield a factory of harnesses (overrides as keywords); more nodes may join them."""
    made = []
    ctx = Context()
    rclpy.init(context=ctx)

    def factory(*, damping_subscribers=True, **overrides):
        h = Harness(ctx, overrides)
        h.ctx = ctx
        made.append(h)
        if not damping_subscribers:
            h.wait_connected()
            return h
        for f in h.fingers:
            for name in DAMPING_TOPICS:
                h._keep(Float64MultiArray, f'fingers/{f}/{name}')
        h.wait_connected()
        pubs = h.node._damping_pubs
        assert h.spin(10.0, lambda: all(pub.get_subscription_count() > 0
                                        for p in pubs.values() for pub in p.publishers))
        return h

    yield factory
    for h in made:
        h.close()
    rclpy.shutdown(context=ctx)


def _values(h, topic):
    msg = h.latest(topic)
    return None if msg is None else conv.float64_array_values(msg)


def _damping_received(h):
    return all(h.latest(f'fingers/{f}/{n}') is not None for f in h.fingers
               for n in DAMPING_TOPICS)


def _finger_status(h, finger):
    for msg in reversed(h.received['/diagnostics']):
        for s in msg.status:
            if s.name == f'compliance_planner: finger {finger}':
                return s
    return None


# --- damping topics ------------------------------------------------------------------------

def test_damping_topics_beside_the_stiffness(make):
    h = make(**QUIET)
    K = realisable_stiffness(h.grasp, PHASE_SPRINGS[0], h.core.config.default_center)
    h.send_grasp(K)
    assert h.spin(5.0, lambda: all_fingers_received(h) and _damping_received(h))
    h.spin(0.2)
    expected = h.expected(K)
    hand = h.core._hand  # at the grasp's configuration (the core just planned there)
    for fo in expected.fingers:
        f = fo.finger
        n = len(fo.joint_names)
        ref = finger_damping(
            finger=f, joints=fo.joint_names, J=hand.contact_jacobian(f, fo.position),
            M=hand.joint_inertia(f), K_theta=fo.joint_stiffness, K_f=fo.stiffness,
            joint_stiffness_diagonal=fo.joint_stiffness_diagonal, zeta=1.0, method='modal',
            singular_value_min=h.values['gains.singular_value_min'])
        D_t = _values(h, f'fingers/{f}/joint_damping').reshape(n, n)
        D_f = _values(h, f'fingers/{f}/damping').reshape(3, 3)
        d = _values(h, f'fingers/{f}/joint_damping_diagonal')
        assert_allclose(D_t, ref.joint_damping, rtol=1e-9, atol=1e-12)
        assert_allclose(D_f, ref.fingertip_damping, rtol=1e-9, atol=1e-12)
        assert_allclose(d, ref.joint_damping_diagonal, rtol=1e-9, atol=1e-12)
        for D in (D_t, D_f):  # the guard: symmetric PSD, finite
            assert np.array_equal(D, D.T)
            assert np.min(np.linalg.eigvalsh(D)) >= 0.0
        assert np.all(d >= 0.0) and np.any(d > 0.0)
        # layouts as the stiffness topics
        labels = ','.join(fo.joint_names)
        msg = h.latest(f'fingers/{f}/joint_damping')
        assert [(x.label, x.size, x.stride) for x in msg.layout.dim] == [
            (labels, n, n * n), (labels, n, n)]
        msg = h.latest(f'fingers/{f}/joint_damping_diagonal')
        assert [(x.label, x.size, x.stride) for x in msg.layout.dim] == [(labels, n, n)]
        msg = h.latest(f'fingers/{f}/damping')
        assert [(x.label, x.size, x.stride) for x in msg.layout.dim] == [
            ('x,y,z', 3, 9), ('x,y,z', 3, 3)]
    # one damping message per stiffness message
    for f in h.fingers:
        assert len(h.received[f'fingers/{f}/joint_damping']) == len(
            h.received[f'fingers/{f}/joint_stiffness'])

    # diagnostics: the diagonal projection's error and the modal ratio range, per finger
    def reported():
        s = _finger_status(h, 'index')
        return s is not None and 'fingertip_damping_error' in {kv.key for kv in s.values}

    assert h.spin(3.0, reported)
    for f in h.fingers:
        values = {kv.key: kv.value for kv in _finger_status(h, f).values}
        ref_lo = float(values['diagonal_damping_ratio_min'])
        ref_hi = float(values['diagonal_damping_ratio_max'])
        assert 0.0 < ref_lo <= ref_hi
        assert float(values['fingertip_damping_error']) >= 0.0
        assert len(values['joint_damping_diagonal'].split()) == 4


def test_damping_parameters_at_run_time(make):
    h = make(**QUIET)
    K = realisable_stiffness(h.grasp, PHASE_SPRINGS[0], h.core.config.default_center)
    h.send_grasp(K)
    assert h.spin(5.0, lambda: _damping_received(h))
    h.spin(0.2)
    before = _values(h, 'fingers/index/joint_damping')
    node = h.node
    r = node.set_parameters([Parameter('damping.method', value='critical')])[0]
    assert not r.successful and 'damping.method' in r.reason and 'critical' in r.reason
    r = node.set_parameters([Parameter('damping.ratio', value=-1.0)])[0]
    assert not r.successful and 'damping.ratio' in r.reason
    r = node.set_parameters([Parameter('damping.index.armature', value=[0.1, 0.2])])[0]
    assert not r.successful and '4 values' in r.reason
    d = node.describe_parameter('damping.ratio')
    assert d.floating_point_range[0].to_value == 10.0
    assert node.describe_parameter('output.adapter').read_only
    assert node.describe_parameter('record.path').read_only
    # a modal D is linear in zeta (K_theta has full rank: null-space stiffness)
    before_diag = _values(h, 'fingers/index/joint_damping_diagonal')
    assert node.set_parameters([Parameter('damping.ratio', value=0.5)])[0].successful
    assert h.spin(3.0, lambda: np.allclose(_values(h, 'fingers/index/joint_damping'),
                                           0.5 * before, rtol=1e-9, atol=1e-12)
                  and np.allclose(_values(h, 'fingers/index/joint_damping_diagonal'),
                                  0.5 * before_diag, rtol=1e-9, atol=1e-12))
    # armature adds inertia: more damping for the same ratio
    half = _values(h, 'fingers/index/joint_damping_diagonal')
    assert node.set_parameters([Parameter('damping.index.armature',
                                          value=[1e-3] * 4)])[0].successful
    assert h.spin(3.0, lambda: not np.allclose(
        _values(h, 'fingers/index/joint_damping_diagonal'), half))
    assert np.all(_values(h, 'fingers/index/joint_damping_diagonal') > half)


def _damping_keys(h, finger):
    s = _finger_status(h, finger)
    return None if s is None else {kv.key: kv.value for kv in s.values}


def test_damping_on_demand_only_while_something_consumes_it(make):
    h = make(damping_subscribers=False, **QUIET)  # the stiffness topics only
    K = realisable_stiffness(h.grasp, PHASE_SPRINGS[0], h.core.config.default_center)
    h.send_grasp(K)
    assert h.spin(5.0, lambda: all_fingers_received(h) and (_damping_keys(h, 'index') or {})
                  .get('damping') == DAMPING_IDLE[1])
    assert all(h.node._damping.last(f) is None for f in h.fingers)  # never computed
    for f in h.fingers:
        keys = _damping_keys(h, f)
        assert keys['damping'] == DAMPING_IDLE[1] and 'joint_damping_diagonal' not in keys
    # one damping subscriber: the next step computes every finger's damping again
    for f in h.fingers:
        h._keep(Float64MultiArray, f'fingers/{f}/joint_damping_diagonal')
    pubs = h.node._damping_pubs
    assert h.spin(10.0, lambda: all(p.publishers[2].get_subscription_count() > 0
                                    for p in pubs.values()))
    msg = Float64MultiArray()
    msg.data = conv.to_double_array(1.1 * K)
    h.desired.publish(msg)
    assert h.spin(5.0, lambda: all(h.latest(f'fingers/{f}/joint_damping_diagonal') is not None
                                   for f in h.fingers))
    assert h.spin(3.0, lambda: 'joint_damping_diagonal' in (_damping_keys(h, 'ring') or {}))
    assert 'damping' not in _damping_keys(h, 'ring')
    assert all(h.node._damping.last(f) is not None for f in h.fingers)


def _count_publishes(pub, counts, key):
    publish = pub.publish

    def counted(data):
        counts[key] = counts.get(key, 0) + 1
        return publish(data)
    pub.publish = counted


def test_outputs_published_only_while_subscribed(make):
    """A topic nobody subscribes to is not published (nor encoded); one subscribed again is."""
    h = make(damping_subscribers=False, **QUIET, **{'publish.markers_rate': 20.0})
    K = realisable_stiffness(h.grasp, PHASE_SPRINGS[0], h.core.config.default_center)
    h.send_grasp(K)
    assert h.spin(5.0, lambda: all_fingers_received(h)
                  and h.latest('compliance_planner/markers') is not None)
    gone = {'/fingers/index/joint_stiffness', '/compliance_planner/markers'}
    for sub in list(h.driver.subscriptions):
        if sub.topic_name in gone:
            h.driver.destroy_subscription(sub)
    index_joint = h.node._finger_pubs['index'].publishers[1]
    assert h.spin(10.0, lambda: index_joint.get_subscription_count() == 0
                  and h.node._markers_pub.get_subscription_count() == 0)
    counts = {}
    for f, pubs in h.node._finger_pubs.items():
        for name, pub in zip(('stiffness', 'joint_stiffness', 'diagonal'), pubs.publishers):
            _count_publishes(pub, counts, (f, name))
    _count_publishes(h.node._markers_pub, counts, 'markers')
    n0 = len(h.received['compliance_planner/achieved_stiffness'])
    for scale in (1.05, 1.1):
        msg = Float64MultiArray()
        msg.data = conv.to_double_array(scale * K)
        h.desired.publish(msg)
        assert h.spin(5.0, lambda: len(h.received['compliance_planner/achieved_stiffness'])
                      > n0)
        n0 = len(h.received['compliance_planner/achieved_stiffness'])
    h.spin(0.3)  # markers are due at 20 Hz and dirty
    assert ('index', 'joint_stiffness') not in counts and 'markers' not in counts
    for f in h.fingers:
        assert counts[(f, 'stiffness')] == 2 and counts[(f, 'diagonal')] == 2
        if f != 'index':
            assert counts[(f, 'joint_stiffness')] == 2
    # subscribed again: it gets the setpoint in force at once (not through the publisher's
    # publish, which the recording hooks), the next plan publishes it, and the markers follow
    h._keep(Float64MultiArray, 'fingers/index/joint_stiffness')
    h._keep(MarkerArray, 'compliance_planner/markers')
    assert h.spin(10.0, lambda: index_joint.get_subscription_count() == 1
                  and h.node._markers_pub.get_subscription_count() == 1)
    assert h.spin(5.0, lambda: h.latest('fingers/index/joint_stiffness') is not None)
    assert_allclose(conv.float64_array_values(h.latest('fingers/index/joint_stiffness')),
                    h.node._last_output.fingers[0].joint_stiffness.reshape(-1), rtol=0, atol=0)
    assert ('index', 'joint_stiffness') not in counts
    h.received['fingers/index/joint_stiffness'].clear()
    msg = Float64MultiArray()
    msg.data = conv.to_double_array(1.2 * K)
    h.desired.publish(msg)
    assert h.spin(5.0, lambda: h.latest('fingers/index/joint_stiffness') is not None
                  and h.latest('compliance_planner/markers') is not None)
    assert counts[('index', 'joint_stiffness')] == 1 and counts['markers'] >= 1
    sent = conv.float64_array_values(h.latest('fingers/index/joint_stiffness'))
    assert_allclose(sent, h.node._last_output.fingers[0].joint_stiffness.reshape(-1),
                    rtol=0, atol=0)


def _modal_damping_of(h, fo):
    """Return the modal damping (zeta 1) of a finger output ``fo`` at the node's hand state."""
    return finger_damping(
        finger=fo.finger, joints=fo.joint_names,
        J=h.node._hand.contact_jacobian(fo.finger, fo.position),
        M=h.node._hand.joint_inertia(fo.finger), K_theta=fo.joint_stiffness, K_f=fo.stiffness,
        joint_stiffness_diagonal=fo.joint_stiffness_diagonal, zeta=1.0, method='modal',
        singular_value_min=h.values['gains.singular_value_min'])


def test_a_late_subscriber_gets_the_setpoint_in_force(make, tmp_path):
    """A controller that subscribes after the plan gets its topics' last values, unrecorded."""
    h = make(damping_subscribers=False, **QUIET, **{'record.path': str(tmp_path / 'r.mcap')})
    K = realisable_stiffness(h.grasp, PHASE_SPRINGS[0], h.core.config.default_center)
    h.send_grasp(K)
    assert h.spin(5.0, lambda: all_fingers_received(h))
    h.spin(0.3)
    out, plans = h.node._last_output, h.node.core.plan_count
    recorder, written = h.node.recorder, []
    write = recorder._write
    recorder._write = lambda topic, data: (written.append(topic), write(topic, data))
    late = rclpy.create_node('controller', context=h.ctx, use_global_arguments=False)
    h.executor.add_node(late)
    got = {}
    topics = ['fingers/ring/joint_stiffness_diagonal', 'fingers/ring/stiffness',
              'fingers/ring/joint_damping_diagonal', 'compliance_planner/achieved_stiffness']
    for topic in topics:
        late.create_subscription(Float64MultiArray, topic,
                                 lambda m, t=topic: got.setdefault(t, []).append(m), 10)
    assert h.spin(10.0, lambda: len(got) == len(topics)), sorted(got)
    h.spin(0.5)
    ring = next(f for f in out.fingers if f.finger == 'ring')
    dampings = h.node._last_dampings
    for topic, want in zip(topics, (ring.joint_stiffness_diagonal, ring.stiffness,
                                    dampings['ring'].joint_damping_diagonal,
                                    out.achieved_stiffness)):
        assert len(got[topic]) == 1, topic  # once, nothing changed meanwhile
        assert_allclose(conv.float64_array_values(got[topic][0]), np.ravel(want),
                        rtol=0, atol=0)
    # nothing planned, nothing recorded: the offline replay cannot know of subscribers
    assert h.node.core.plan_count == plans and h.node._last_output is out
    # (the recording goes on meanwhile: a periodic /diagnostics comes within its 1 s; the
    # window above can be shorter, and the test failed once in CI waiting for none)
    assert h.spin(2.0, lambda: '/diagnostics' in written), set(written)
    assert set(written) == {'/diagnostics'}, set(written)
    h.executor.remove_node(late)
    late.destroy_node()


def test_a_late_damping_subscriber_gets_a_damping_computed_for_it(make):
    """Nothing consumed the damping when the node planned: the first reader gets one."""
    h = make(damping_subscribers=False, **QUIET)
    K = realisable_stiffness(h.grasp, PHASE_SPRINGS[0], h.core.config.default_center)
    h.send_grasp(K)
    assert h.spin(5.0, lambda: all_fingers_received(h))
    h.spin(0.3)
    assert not h.node._damping_active and h.node._damping.last('index') is None
    h._keep(Float64MultiArray, 'fingers/index/joint_damping_diagonal')
    assert h.spin(10.0, lambda: h.latest('fingers/index/joint_damping_diagonal') is not None)
    fo = h.node._last_output.fingers[0]
    ref = _modal_damping_of(h, fo)
    assert_allclose(_values(h, 'fingers/index/joint_damping_diagonal'),
                    ref.joint_damping_diagonal, rtol=1e-9, atol=1e-12)
    assert h.node._damping_active


def test_a_damping_subscriber_back_after_a_replan_gets_the_damping_in_force(make):
    """
    A damping reader back after a replan gets the damping of the stiffness in force.

    The reader left, the node replanned without computing damping, a reader came back: it
    gets the damping computed for the setpoint in force, not the one sent before.
    """
    h = make(damping_subscribers=False, **QUIET)
    topic = 'fingers/index/joint_damping_diagonal'
    h._keep(Float64MultiArray, topic)
    pub = h.node._damping_pubs['index'].publishers[2]
    assert h.spin(10.0, lambda: pub.get_subscription_count() == 1)
    K0 = realisable_stiffness(h.grasp, PHASE_SPRINGS[0], h.core.config.default_center)
    h.send_grasp(K0)
    assert h.spin(5.0, lambda: all_fingers_received(h) and h.latest(topic) is not None)
    first = _values(h, topic)
    for sub in [s for s in h.driver.subscriptions if s.topic_name == '/' + topic]:
        h.driver.destroy_subscription(sub)
    assert h.spin(10.0, lambda: pub.get_subscription_count() == 0)
    K1 = realisable_stiffness(h.grasp, PHASE_SPRINGS[1], h.core.config.default_center)
    msg = Float64MultiArray()
    msg.data = conv.to_double_array(K1)
    plans = h.node.core.plan_count
    h.desired.publish(msg)
    assert h.spin(5.0, lambda: h.node.core.plan_count > plans)
    h.spin(0.3)
    h._keep(Float64MultiArray, topic)
    assert h.spin(10.0, lambda: h.latest(topic) is not None)
    fo = next(f for f in h.node._last_output.fingers if f.finger == 'index')
    ref = _modal_damping_of(h, fo)
    assert not np.allclose(ref.joint_damping_diagonal, first)  # the two plans differ
    assert_allclose(_values(h, topic), ref.joint_damping_diagonal, rtol=1e-9, atol=1e-12)


def test_damping_always_computes_without_subscribers(make):
    h = make(damping_subscribers=False, **QUIET, **{'damping.compute': 'always'})
    assert h.node.describe_parameter('damping.compute').read_only
    K = realisable_stiffness(h.grasp, PHASE_SPRINGS[0], h.core.config.default_center)
    h.send_grasp(K)
    assert h.spin(5.0, lambda: 'joint_damping_diagonal' in (_damping_keys(h, 'index') or {}))
    assert all(h.node._damping.last(f) is not None for f in h.fingers)


# --- the damping cache and guard (no ROS) --------------------------------------------------

class _CountingHand:
    """A hand model stand-in: fixed J and M, counts the inertia computations."""

    def __init__(self, M):
        self.M = np.asarray(M, float)
        self.q = np.zeros(4)
        self.inertia_calls = 0

    def joint_inertia(self, finger):
        self.inertia_calls += 1
        return self.M

    def contact_jacobian(self, finger, point=None):
        return np.array([[0.05, 0.04, 0.02, 0.01], [0.0, 0.03, 0.02, 0.01],
                         [0.01, 0.0, 0.01, 0.02]])


def _settings():
    values = yaml.safe_load(CONFIG.read_text())['compliance_planner']['ros__parameters']
    flat = flatten_parameters(values)
    return damping_settings(with_defaults(flat, parameter_specs(flat['hand.fingers'])))


def _output(scale=1.0):
    J = _CountingHand(np.eye(4)).contact_jacobian('index')
    K_f = scale * np.diag([300.0, 200.0, 100.0])
    K_t = J.T @ K_f @ J + scale * 0.05 * np.eye(4)  # all of it scales: D by sqrt(scale)
    return FingerOutput('index', ('a', 'b', 'c', 'd'), True, K_f, K_t, np.diag(K_t).copy(),
                        np.zeros(3))


def test_damping_is_cached_per_stiffness_and_inertia_per_configuration():
    hand = _CountingHand(np.diag([2e-4, 1.5e-4, 1e-4, 5e-5]))
    outs = DampingOutputs(hand, _settings())
    a = outs.compute(_output())
    assert outs.compute(_output()) is a and outs.computed == 1  # unchanged stiffness
    b = outs.compute(_output(2.0))
    assert outs.computed == 2 and hand.inertia_calls == 1  # same q: inertia reused
    assert_allclose(b.joint_damping, np.sqrt(2.0) * a.joint_damping, rtol=1e-9)
    hand.q = np.ones(4)  # new joint states
    outs.compute(_output(2.0))
    assert outs.computed == 3 and hand.inertia_calls == 2
    outs.configure(_settings())  # a damping parameter changed: recompute
    outs.compute(_output(2.0))
    assert outs.computed == 4 and hand.inertia_calls == 2


def test_damping_guard_keeps_the_last_safe_damping():
    hand = _CountingHand(np.diag([2e-4, 1.5e-4, 1e-4, 5e-5]))
    outs = DampingOutputs(hand, _settings())
    good = outs.compute(_output())
    assert outs.errors() == {}
    hand.M = np.diag([2e-4, np.nan, 1e-4, 5e-5])  # a broken inertia: no damping from it
    hand.q = np.ones(4)
    kept = outs.compute(_output(2.0))
    assert kept is good
    assert 'damping withheld' in outs.errors()['index']
    assert dict(outs.status_values('index'))['fingertip_damping_error'] == (
        f'{good.report.fingertip_damping_error:.6g}')
    hand.M = np.diag([2e-4, 1.5e-4, 1e-4, 5e-5])
    hand.q = np.zeros(4)
    assert outs.compute(_output(2.0)) is not good and outs.errors() == {}


# --- adapters through the node -------------------------------------------------------------

class StandInAllegroDriver:
    """The Allegro ROS 2 driver's 32 gain parameters; records every set (node clock)."""

    def __init__(self, node, initial_p, initial_d):
        self.node = node
        self.received = []
        for f, label in enumerate(('Thumb', 'Index', 'Middle', 'Ring')):
            for j in range(4):
                node.declare_parameter(f'p_gain/{label}/ah_joint{f}{j}', initial_p)
                node.declare_parameter(f'd_gain/{label}/ah_joint{f}{j}', initial_d)
        node.add_on_set_parameters_callback(self._on_set)

    def _on_set(self, params):
        from rcl_interfaces.msg import SetParametersResult
        self.received.extend((p.name, p.value) for p in params)
        return SetParametersResult(successful=True)

    def value(self, name):
        return self.node.get_parameter(name).value


def _adapter_status(h, name):
    for msg in reversed(h.received['/diagnostics']):
        for s in msg.status:
            if s.name == f'compliance_planner: adapter {name}':
                return s
    return None


def test_allegro_adapter_through_the_node(make, ros_domain_id):
    driver_node = None
    overrides = {**QUIET, **_preset('allegro_ros2_naming'),
                 'output.adapter': ['allegro_ros2'],
                 'output.allegro_ros2.stiffness_scale': 100.0,
                 'output.allegro_ros2.damping_scale': 1000.0,
                 'output.allegro_ros2.rate': 20.0,
                 'output.safety.stiffness_rate_max': 1.0,
                 'output.safety.damping_rate_max': 1.0}
    h = make(**overrides)
    driver_node = rclpy.create_node('dev_ah_v4', context=h.ctx, use_global_arguments=False)
    driver = StandInAllegroDriver(driver_node, 50.0, 5.0)
    h.executor.add_node(driver_node)
    try:
        K = realisable_stiffness(h.grasp, PHASE_SPRINGS[0], h.core.config.default_center)
        h.send_grasp(K)
        assert h.spin(5.0, lambda: _damping_received(h))
        k_plan = _values(h, 'fingers/index/joint_stiffness_diagonal')
        d_plan = _values(h, 'fingers/index/joint_damping_diagonal')

        def arrived():
            return np.allclose([driver.value(f'p_gain/Index/ah_joint1{j}') for j in range(4)],
                               100.0 * k_plan, rtol=1e-9) and np.allclose(
                [driver.value(f'd_gain/Index/ah_joint1{j}') for j in range(4)],
                1000.0 * d_plan, rtol=1e-9)

        assert h.spin(10.0, arrived), (driver.received[-4:], 100.0 * k_plan)
        # ramped from the gains in force (50 driver units = 0.5 N*m/rad): no step
        seq = [v for n, v in driver.received if n == 'p_gain/Index/ah_joint10']
        steps = np.abs(np.diff([50.0] + seq))
        assert len(seq) >= 3 and np.max(steps) <= 100.0 * 1.0 * 0.3, seq
        # one status per adapter in /diagnostics
        assert h.spin(3.0, lambda: _adapter_status(h, 'allegro_ros2') is not None
                      and _adapter_status(h, 'allegro_ros2').message == 'gains set')
        st = _adapter_status(h, 'allegro_ros2')
        assert st.level == b'\x00' and st.hardware_id == 'palm_link'
        assert {kv.key: kv.value for kv in st.values}['driver node'] == '/dev_ah_v4'
    finally:
        h.executor.remove_node(driver_node)
        driver_node.destroy_node()


def _stamped_recorder(node, topic, qos=10):
    got = []
    node.create_subscription(Float64MultiArray, topic,
                             lambda m: got.append((time.monotonic(), np.array(m.data))), qos)
    return got


def test_gain_ramp_on_activation_and_replan(make):
    from rclpy.qos import DurabilityPolicy, QoSProfile
    rate = 2.0  # N*m/rad/s
    h = make(**NO_RAMP, **{'timeouts.input': 0.0, 'output.adapter': ['ros2_control', 'leap'],
                           'output.ros2_control.layout': 'stiffness',
                           'output.ros2_control.initial_stiffness': 0.2,
                           'output.ros2_control.initial_damping': 0.0,
                           'output.safety.stiffness_rate_max': rate,
                           'output.ramp_rate': 50.0})
    got = _stamped_recorder(h.driver, 'joint_gain_controller/commands')
    leap = _stamped_recorder(h.driver, 'leap/recommended_gains',
                             QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    pub = next(iter(h.node.adapters[0]._pubs.values()))[0]  # the one (whole hand) topic
    assert h.spin(10.0, lambda: pub.get_subscription_count() > 0)
    # the node-clock time of each command (the ramp's advance that sent it): the limit is per
    # node-clock second, so a ramp timer firing late on a loaded machine takes a larger step
    sent_at = []
    ramps = h.node.adapters[0]._ramps
    advance = ramps.advance

    def advanced(now):
        gains = advance(now)
        if gains:  # ros2_control publishes every advance that moves a finger
            sent_at.append(now)
        return gains
    ramps.advance = advanced

    def within_rate(first):
        values = np.array([v for _, v in got[first:]])
        t = np.array(sent_at[first:len(got)])
        steps = np.max(np.abs(np.diff(values, axis=0)), axis=1)
        return values, steps, rate * np.diff(t) * (1 + 1e-9) + 1e-12

    K = realisable_stiffness(h.grasp, PHASE_SPRINGS[0], h.core.config.default_center)
    h.send_grasp(K)
    assert h.spin(5.0, lambda: all_fingers_received(h))

    def planned():
        return np.concatenate([_values(h, f'fingers/{f}/joint_stiffness_diagonal')
                               for f in h.fingers])  # planner joint order = the map's order

    def at(target):
        return lambda: got and np.allclose(got[-1][1], target, atol=1e-9)

    target = planned()
    assert h.spin(10.0, at(target))
    h.spin(0.1)  # every command sent so far received
    assert len(sent_at) >= len(got)
    series, steps, allowed = within_rate(0)
    # activation: the first command is exactly the gains in force, then no step
    assert_allclose(series[0], 0.2, atol=0.0)
    assert np.all(steps <= allowed), np.max(steps - allowed)  # rate * node-clock dt at most
    assert len(series) > 5  # the ramp took many messages (timer between plans)
    # a re-plan mid-way changes only the target: the output stays continuous
    n0 = len(got)
    h.send_grasp(0.3 * K)
    new_target = np.concatenate([fo.joint_stiffness_diagonal
                                 for fo in h.expected(0.3 * K).fingers])
    assert not np.allclose(new_target, target)
    assert h.spin(10.0, at(new_target))
    h.spin(0.1)
    series, steps, allowed = within_rate(n0 - 1)
    assert np.max(np.abs(new_target - target)) > rate * 0.2  # so a jump would show
    assert len(series) >= 3 and np.all(steps <= allowed), np.max(steps - allowed)
    # the leap adapter published its recommendation; one status per adapter
    assert h.spin(3.0, lambda: leap)
    assert leap[-1][1].shape == (4,)
    assert h.spin(3.0, lambda: _adapter_status(h, 'ros2_control') is not None
                  and _adapter_status(h, 'leap') is not None)
    names = [s.name for s in h.received['/diagnostics'][-1].status]
    assert names.count('compliance_planner: adapter ros2_control') == 1
    assert names.count('compliance_planner: adapter leap') == 1
    assert len([s for s in statuses(h) if s.name.startswith('compliance_planner: adapter')]) >= 2


def _table_rows(path: Path) -> dict[str, str]:
    """Return first cell -> row of a markdown file's tables whose rows start with code."""
    return {line.split('|')[1].strip(): line.replace('](docs/node.md#', '](#')
            for line in path.read_text().splitlines() if line.startswith('| `')}


def test_the_readmes_topic_tables_are_docs_node_mds():
    """
    The README repeats the node's topic tables of docs/node.md: row for row, the same text.

    They had drifted: the compliance_frame's 10 m limit, a joint named twice, the achieved
    stiffness at its last contacts were each in one of the two only.
    """
    root = Path(__file__).resolve().parent.parent
    readme, node = _table_rows(root / 'README.md'), _table_rows(root / 'docs' / 'node.md')
    assert '`contacts`' in readme and '`/diagnostics`' in readme and len(readme) >= 10
    for first, row in readme.items():
        assert row == node.get(first), first
    # and every topic of node.md's tables is in the README's (parameters have dotted names)
    topics = [first for first in node if '.' not in first.split('`')[1]]
    assert len(topics) >= 14 and set(topics) <= set(readme), set(topics) - set(readme)


def test_a_subscriber_that_matched_while_the_sim_clock_was_reset_gets_the_setpoint(make):
    """
    A controller that subscribes while a /clock reset to 0 waits gets the setpoint when it runs.

    Nothing is sent at node time 0 (a reset), but the setpoint in force must reach it once the
    clock runs again: the outputs go out only on change, so before, a controller restarted
    with the simulation got nothing while the hand was still (found by the review of the
    fix that stopped the re-sends while waiting).
    """
    from rosgraph_msgs.msg import Clock as ClockMsg
    h = make(damping_subscribers=False, **QUIET, use_sim_time=True)
    clock_pub = h.driver.create_publisher(ClockMsg, '/clock', 10)

    def clock(t):
        msg = ClockMsg()
        conv.set_stamp(msg.clock, int(t * 1e9))
        clock_pub.publish(msg)

    assert h.spin(10.0, lambda: clock(1000.0) or h.node._now()[1] > 999.0)
    K = realisable_stiffness(h.grasp, PHASE_SPRINGS[0], h.core.config.default_center)
    h.send_grasp(K)
    assert h.spin(5.0, lambda: all_fingers_received(h))
    h.spin(0.3)
    assert h.spin(5.0, lambda: clock(0.0) or h.node._waiting_for_clock())  # a reset
    late = rclpy.create_node('controller', context=h.ctx, use_global_arguments=False)
    h.executor.add_node(late)
    got = []
    late.create_subscription(Float64MultiArray, 'fingers/ring/stiffness', got.append, 10)
    assert h.spin(10.0, lambda: h.node._finger_pubs['ring'].publishers[0]
                  .get_subscription_count() > 1)
    h.spin(0.5)
    assert not got  # nothing at node time 0
    t = [0.0]

    def tick():
        t[0] += 0.01
        clock(t[0])
        return bool(got)

    assert h.spin(5.0, tick)
    ring = next(f for f in h.node._last_output.fingers if f.finger == 'ring')
    assert_allclose(conv.float64_array_values(got[-1]), np.ravel(ring.stiffness), rtol=0, atol=0)
    h.executor.remove_node(late)
    late.destroy_node()
