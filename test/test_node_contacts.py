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
Contacts from the finger kinematics in the node (issue 9): ``contacts.frame`` and ``.source``.

The independent references are Pinocchio itself (``forwardKinematics`` +
``updateFramePlacements`` and ``computeFrameJacobian`` on a model built here from the URDF),
not the package's ``HandModel``.
"""

from pathlib import Path
import time

from compliance_planner.demo import GRASP_POSTURE, realisable_stiffness
from compliance_planner.finger_kinematics import resolve_urdf_path
from compliance_planner.grasp import grasp_map
from compliance_planner.node_logic import OK
from compliance_planner.parameters import (
    build_core, core_config, parameter_specs, read_parameter_file, validate_value, with_defaults,
)
from compliance_planner.spatial import Pose, rotation_to_quaternion
import numpy as np
from numpy.testing import assert_allclose
import pytest

pin = pytest.importorskip('pinocchio')

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / 'config' / 'allegro_right.yaml'
FINGERS = ('index', 'middle', 'ring', 'thumb')
QUIET = {'planner.max_stiffness_rate': 0.0, 'planner.max_joint_stiffness_rate': 0.0,
         'timeouts.input': 0.0}
#: A posture away from the demo's, all fingers flexed differently.
POSTURE = {**GRASP_POSTURE, 'joint_0.0': 0.1, 'joint_1.0': 0.7, 'joint_2.0': 0.4,
           'joint_3.0': 0.6, 'joint_5.0': 0.8, 'joint_6.0': 0.3, 'joint_9.0': 0.6,
           'joint_13.0': 0.5, 'joint_14.0': 0.9}
SPRINGS = (60.0, 50.0, 120.0)


@pytest.fixture(scope='module')
def params():
    return read_parameter_file(CONFIG)


@pytest.fixture(scope='module')
def fk(params):
    """Independent forward kinematics: T_base_link and link Jacobians with Pinocchio."""
    model = pin.buildModelFromUrdf(str(resolve_urdf_path(params['hand.urdf_path'])))
    data = model.createData()

    def q_of(joints):
        q = pin.neutral(model)
        for name, v in joints.items():
            q[model.joints[model.getJointId(name)].idx_q] = v
        return q

    def placement(joints, link):
        q = q_of(joints)
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        oMb = data.oMf[model.getFrameId(params['hand.base_frame'])]
        return oMb.actInv(data.oMf[model.getFrameId(link)])

    def velocities(joints, link, point_base, joint):
        """Return (contact point velocity, link angular velocity), base frame, per rad."""
        q = q_of(joints)
        fid = model.getFrameId(link)
        J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)
        pin.updateFramePlacements(model, data)
        R_bw = data.oMf[model.getFrameId(params['hand.base_frame'])].rotation.T
        col = model.joints[model.getJointId(joint)].idx_v
        omega = R_bw @ J[3:, col]
        T = placement(joints, link)
        v = R_bw @ J[:3, col] + np.cross(omega, point_base - T.translation)
        return v, omega

    return placement, velocities


def make_core(params, **overrides):
    values = dict(params)
    values.update(QUIET)
    values.update(overrides)
    core, hand, gains = build_core(values)
    return core, hand, with_defaults(values, parameter_specs(FINGERS))


def tip_link(values, f):
    return values[f'hand.{f}.tip_link']


def fingertip_pose(values, placement, joints, f):
    """Return the configured fingertip contact of finger f in the base frame, by hand."""
    T = placement(joints, tip_link(values, f))
    n = np.asarray(values[f'contacts.{f}.normal'], dtype=float)
    z = T.rotation @ (n / np.linalg.norm(n))
    x = T.rotation[:, 0] - (T.rotation[:, 0] @ z) * z  # contact_frame_on_link's x rule
    x /= np.linalg.norm(x)
    p = T.translation + T.rotation @ np.asarray(values[f'contacts.{f}.link_offset'])
    return p, np.column_stack([x, np.cross(z, x), z])


def feed_joints(core, joints, *, stamp, now):
    assert core.on_joint_states(list(joints), list(joints.values()), stamp_ns=stamp, now=now)


def desired(points, rotations, center):
    """Return a K_o the grasp can realise: the same springs at every contact."""
    grasp = {'positions': points, 'rotations': rotations}
    return realisable_stiffness(grasp, SPRINGS, center)


def assert_same_outputs(a, b, rtol=1e-7, atol=1e-9):
    assert [f.in_contact for f in a.fingers] == [f.in_contact for f in b.fingers]
    for fa, fb in zip(a.fingers, b.fingers):
        assert_allclose(fa.stiffness, fb.stiffness, rtol=rtol, atol=atol)
        assert_allclose(fa.joint_stiffness, fb.joint_stiffness, rtol=rtol, atol=atol)
        assert_allclose(fa.joint_stiffness_diagonal, fb.joint_stiffness_diagonal, rtol=rtol,
                        atol=atol)
        if fa.position is not None or fb.position is not None:
            assert_allclose(fa.position, fb.position, atol=1e-12)
    assert_allclose(a.achieved_stiffness, b.achieved_stiffness, rtol=rtol, atol=1e-6)


# --- parameters --------------------------------------------------------------------------


def test_contact_parameters_in_schema_and_config(params):
    specs = parameter_specs(FINGERS)
    for name in ('contacts.frame', 'contacts.source'):
        assert specs[name].read_only
    for name in ('contacts.refresh_rate', 'contacts.thumb.in_contact',
                 'contacts.index.link_offset', 'contacts.index.normal'):
        assert not specs[name].read_only, name  # run-time changeable
    assert specs['contacts.ring.in_contact'].param_type == 'bool'
    values = with_defaults(params, specs)
    assert values['contacts.frame'] == 'base' and values['contacts.source'] == 'topic'
    for f in FINGERS:  # the Allegro fingertip spheres (radius 0.012 m at the tip origin)
        p = np.asarray(values[f'contacts.{f}.link_offset'])
        n = np.asarray(values[f'contacts.{f}.normal'])
        assert np.linalg.norm(p) == pytest.approx(0.012, abs=1e-6)
        assert_allclose(p / np.linalg.norm(p), n / np.linalg.norm(n), atol=1e-6)
    bad = [('contacts.frame', 'world', "one of ['base', 'tip']"),
           ('contacts.source', 'tactile', "one of ['topic', 'fingertips']"),
           ('contacts.index.normal', [0.0, 0.0, 0.0], 'nonzero'),
           ('contacts.index.link_offset', [0.0, 0.0], 'exactly 3 values'),
           ('contacts.refresh_rate', -1.0, '[0, 2000]'),
           ('planner.compliance_frame.position', [0.0], 'exactly 3 values (or none)')]
    for name, value, expected in bad:
        reason = validate_value(specs[name], value, values.get)
        assert reason is not None and name in reason and expected in reason, (name, reason)
    assert validate_value(specs['planner.compliance_frame.position'], [], values.get) is None
    assert specs['planner.compliance_frame.position'].default == []
    # an explicit default centre stays what it was; none given = centroid (None in the config)
    assert core_config(values).default_center is not None
    del values['planner.compliance_frame.position']
    assert core_config(with_defaults(values, specs)).default_center is None


# --- contacts.frame tip --------------------------------------------------------------------


def test_tip_frame_contacts_plan_like_the_same_contacts_in_the_base_frame(params, fk, rng):
    placement, _ = fk
    base, _, values = make_core(params)
    tip, _, _ = make_core(params, **{'contacts.frame': 'tip'})
    # contact points off the tip origins and tilted frames, in the base frame
    P, Rs = [], []
    for f in FINGERS:
        T = placement(POSTURE, tip_link(values, f))
        p = T.translation + T.rotation @ (np.array([0.006, 0.0, 0.008]) + rng.normal(size=3)
                                          * 0.002)
        axis = rng.normal(size=3)
        R = T.rotation @ pin.exp3(0.4 * axis / np.linalg.norm(axis))
        P.append(p)
        Rs.append(R)
    P = np.array(P)
    # the same contacts in each finger's tip-link frame, by composing T_base_tip^-1 here
    P_tip, Q_tip = [], []
    for f, p, R in zip(FINGERS, P, Rs):
        T = placement(POSTURE, tip_link(values, f))
        P_tip.append(T.rotation.T @ (p - T.translation))
        Q_tip.append(rotation_to_quaternion(T.rotation.T @ R))
    Q = np.array([rotation_to_quaternion(R) for R in Rs])
    K = desired(P, Rs, base.config.default_center)
    for release in (None, 2):
        Pb, Pt = P.copy(), np.array(P_tip)
        if release is not None:
            Pb[release] = np.nan
            Pt[release] = np.nan
        now = 10.0 if release is None else 20.0
        for core, pos, quat, frame in ((base, Pb, Q, 'palm_link'), (tip, Pt, Q_tip, '')):
            feed_joints(core, POSTURE, stamp=5, now=now)
            assert core.on_contacts(pos, quat, frame_id=frame, stamp_ns=7, now=now)
            assert core.on_desired(K.reshape(-1), stamp_ns=7, now=now)
        a, b = base.step(now), tip.step(now)
        assert a.planned and b.planned
        assert_same_outputs(a, b)
        assert_allclose(grasp_map(base.grasp), grasp_map(tip.grasp), atol=1e-12)
        assert_allclose(base.last_result.spring_vector, tip.last_result.spring_vector,
                        rtol=1e-7, atol=1e-6)
        assert b.stamp_ns == 7
    # a tip-frame message must not claim the base frame (no tf look-ups)
    assert not tip.on_contacts(P_tip, Q_tip, frame_id='palm_link', stamp_ns=8, now=30.0)
    planner = tip.diagnostics(30.0)[0]
    assert 'contacts.header.frame_id' in planner.message and 'tip' in planner.message
    assert dict(planner.values)['contacts'].startswith('contacts topic, pose i in the tip link')


def test_tip_frame_contacts_follow_the_joint_states_at_the_refresh_rate(params, fk):
    placement, _ = fk
    core, _, values = make_core(params, **{'contacts.frame': 'tip',
                                           'contacts.refresh_rate': 10.0})
    offset = np.array([0.005, 0.001, 0.007])
    P_tip = np.tile(offset, (4, 1))
    Q_tip = np.tile([0.0, 0.0, 0.0, 1.0], (4, 1))
    feed_joints(core, POSTURE, stamp=1, now=0.0)
    core.on_contacts(P_tip, Q_tip, frame_id='', stamp_ns=2, now=0.0)
    P0 = np.array([placement(POSTURE, tip_link(values, f)).act(offset) for f in FINGERS])
    core.on_desired(desired(P0, [np.eye(3)] * 4, core.config.default_center).reshape(-1),
                    stamp_ns=3, now=0.0)
    out = core.step(0.0)
    assert out.planned and core.plan_count == 1
    moved = dict(POSTURE, **{'joint_2.0': 0.55})
    feed_joints(core, moved, stamp=11, now=0.001)
    assert core.plan_pending  # the first joint-state refresh is due at once
    out = core.step(0.001)
    assert out.planned and out.stamp_ns == 11  # outputs carry the joint states' stamp
    assert_allclose(out.fingers[0].position,
                    placement(moved, tip_link(values, 'index')).act(offset), atol=1e-12)
    for k, now in enumerate((0.02, 0.05)):  # within 1 / 10 Hz of the last refresh
        latest = dict(POSTURE, **{'joint_2.0': 0.6 + 0.05 * k})
        feed_joints(core, latest, stamp=12 + k, now=now)
        assert not core.plan_pending
        core.step(now)
        assert core.plan_count == 2
    out = core.step(0.1015)  # the watchdog picks the latest joint states up when due
    assert out.planned and core.plan_count == 3 and out.stamp_ns == 13
    assert_allclose(out.fingers[0].position,
                    placement(latest, tip_link(values, 'index')).act(offset), atol=1e-12)
    # a sim-time reset (the clock 100 s back): the refresh is due at once, not when the
    # clock is back at the last one (the grasp stopped following the joints until then)
    back = dict(POSTURE, **{'joint_2.0': 0.7})
    feed_joints(core, back, stamp=20, now=0.2 - 100.0)
    assert core.plan_pending
    out = core.step(0.2 - 100.0)
    assert out.planned and core.plan_count == 4 and out.stamp_ns == 20
    # base-frame contacts (the default): joint states do not replan by themselves
    base, _, _ = make_core(params)
    feed_joints(base, POSTURE, stamp=1, now=0.0)
    base.on_contacts(P0, Q_tip, frame_id='palm_link', stamp_ns=2, now=0.0)
    base.on_desired(np.eye(6).reshape(-1) * 10.0, stamp_ns=3, now=0.0)
    assert base.step(0.0).planned
    feed_joints(base, moved, stamp=4, now=1.0)
    assert not base.plan_pending and base.step(1.0) is None


# --- contacts.source fingertips ------------------------------------------------------------


def test_fingertips_mode_matches_an_independent_forward_kinematics(params, fk):
    placement, _ = fk
    overrides = {'contacts.source': 'fingertips', 'planner.compliance_frame.position': []}
    core, _, values = make_core(params, **overrides)
    poses = [fingertip_pose(values, placement, POSTURE, f) for f in FINGERS]
    P = np.array([p for p, _ in poses])
    Rs = [R for _, R in poses]
    centroid = Pose(P.mean(axis=0), np.eye(3))
    K = desired(P, Rs, centroid)
    core.on_desired(K.reshape(-1), stamp_ns=2, now=1.0)
    assert core.step(1.0) is None  # waiting for the joint states of the fingers in contact
    feed_joints(core, POSTURE, stamp=9, now=1.0)
    out = core.step(1.0)
    assert out.planned and out.feasible
    for f, p, R, o in zip(FINGERS, P, Rs, out.fingers):
        assert o.in_contact
        assert_allclose(o.position, p, atol=1e-12)
    for c, R in zip(core.grasp.contacts, Rs):
        assert_allclose(c.pose.rotation, R, atol=1e-12)
    # the default centre: the centroid of the active contacts, base-frame axes, said so
    assert_allclose(out.center.position, centroid.position, atol=1e-12)
    assert_allclose(out.center.rotation, np.eye(3), atol=0.0)
    planner = core.diagnostics(1.0)[0]
    assert planner.level == OK
    info = dict(planner.values)
    assert 'centroid of the active contacts (index, middle, ring, thumb)' in (
        info['compliance_frame'])
    assert info['contacts'].startswith('fingertips')
    # the same contacts given as base-frame poses plan the same
    base, _, _ = make_core(params, **{'planner.compliance_frame.position': []})
    feed_joints(base, POSTURE, stamp=9, now=1.0)
    base.on_contacts(P, [rotation_to_quaternion(R) for R in Rs], frame_id='palm_link',
                     stamp_ns=9, now=1.0)
    base.on_desired(K.reshape(-1), stamp_ns=2, now=1.0)
    assert_same_outputs(base.step(1.0), out)
    # a finger taken out of contact at run time gets its free-space gains; centroid of 3
    values['contacts.ring.in_contact'] = False
    core.configure(core_config(values))
    assert core.plan_pending
    out = core.step(2.0)
    ring = out.fingers[FINGERS.index('ring')]
    assert not ring.in_contact and ring.position is None
    assert_allclose(ring.joint_stiffness, 0.5 * np.eye(4), atol=0.0)
    assert_allclose(out.center.position, P[[0, 1, 3]].mean(axis=0), atol=1e-12)
    assert 'ring' not in dict(core.diagnostics(2.0)[0].values)['compliance_frame']
    # an explicit default centre is kept (existing behaviour)
    explicit, _, ev = make_core(params, **{'contacts.source': 'fingertips'})
    feed_joints(explicit, POSTURE, stamp=9, now=1.0)
    explicit.on_desired(K.reshape(-1), stamp_ns=2, now=1.0)
    out = explicit.step(1.0)
    assert_allclose(out.center.position, ev['planner.compliance_frame.position'])
    assert 'compliance_frame' not in dict(explicit.diagnostics(1.0)[0].values)
    # no contact input in this mode: a contacts message (e.g. replayed) is rejected
    assert not explicit.on_contacts(P, np.tile([0, 0, 0, 1.0], (4, 1)), frame_id='palm_link',
                                    stamp_ns=1, now=3.0)
    assert 'contacts.source is fingertips' in explicit.diagnostics(3.0)[0].message


def test_moving_a_joint_moves_the_grasp_map_as_finite_differences_predict(params, fk):
    """dG/dtheta from Pinocchio's link Jacobians against central differences of the core's G."""
    placement, velocities = fk
    core, _, values = make_core(params, **{'contacts.source': 'fingertips',
                                           'contacts.refresh_rate': 0.0})
    center = core.config.default_center.position
    assert_allclose(core.config.default_center.rotation, np.eye(3))
    core.on_desired(np.diag([300.0, 300.0, 300.0, 1.0, 1.0, 1.0]).reshape(-1), stamp_ns=1,
                    now=0.0)
    clock = [0.0]

    def G_at(joints):
        clock[0] += 1.0
        feed_joints(core, joints, stamp=int(clock[0]), now=clock[0])
        assert core.plan_pending
        assert core.step(clock[0]).planned
        return grasp_map(core.grasp)

    h = 1e-6
    for f in ('middle', 'thumb'):
        k = FINGERS.index(f)
        rows = slice(3 * k, 3 * k + 3)
        p, R = fingertip_pose(values, placement, POSTURE, f)
        r = p - center
        for joint in values[f'hand.{f}.joints']:
            v, omega = velocities(POSTURE, tip_link(values, f), p, joint)
            predicted = []
            for axis in range(3):
                d = R[:, axis]
                d_dot = np.cross(omega, d)
                predicted.append(np.concatenate([d_dot, np.cross(v, d) + np.cross(r, d_dot)]))
            plus = dict(POSTURE, **{joint: POSTURE[joint] + h})
            minus = dict(POSTURE, **{joint: POSTURE[joint] - h})
            fd = (G_at(plus)[rows] - G_at(minus)[rows]) / (2 * h)
            assert_allclose(fd, np.array(predicted), atol=1e-6, err_msg=f'{f} {joint}')
            assert np.abs(fd).max() > 1e-3  # the joint does move this contact
        # another finger's joint leaves this finger's rows alone
        other = values['hand.index.joints'][1]
        plus = dict(POSTURE, **{other: POSTURE[other] + h})
        minus = dict(POSTURE, **{other: POSTURE[other] - h})
        assert_allclose((G_at(plus)[rows] - G_at(minus)[rows]) / (2 * h), 0.0, atol=1e-6)


# --- the node ------------------------------------------------------------------------------


@pytest.mark.ros
def test_node_fingertips_mode_follows_joint_states_and_in_contact(ros_domain_id, params):
    rclpy = pytest.importorskip('rclpy')
    import compliance_planner.conversions as conv
    from compliance_planner.planner_node import CompliancePlannerNode
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from visualization_msgs.msg import MarkerArray

    values = dict(params)
    values.update(QUIET)
    values.update({'contacts.source': 'fingertips', 'publish.markers_rate': 20.0})
    del values['planner.compliance_frame.position']  # not set: centroid of the contacts
    ctx = Context()
    rclpy.init(context=ctx)
    node = driver = executor = None
    try:
        node = CompliancePlannerNode(
            context=ctx, use_global_arguments=False,
            parameter_overrides=[Parameter(k, value=v) for k, v in values.items()])
        driver = rclpy.create_node('driver', context=ctx, use_global_arguments=False)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        executor.add_node(driver)
        received = {}
        topics = [(Float64MultiArray, f'fingers/{f}/joint_stiffness') for f in FINGERS]
        topics += [(MarkerArray, 'compliance_planner/markers'),
                   (DiagnosticArray, '/diagnostics')]
        for msg_type, topic in topics:
            received[topic] = []
            driver.create_subscription(msg_type, topic, received[topic].append, 50)
        js = driver.create_publisher(JointState, 'joint_states', 10)
        des = driver.create_publisher(Float64MultiArray, 'desired_stiffness', 10)

        def spin(seconds, until):
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                executor.spin_once(timeout_sec=0.01)
                if until():
                    return True
            return False

        assert spin(10.0, lambda: js.get_subscription_count() > 0
                    and des.get_subscription_count() > 0)
        assert node.count_subscribers('contacts') == 0  # no contact input in this mode

        def send_joints(joints, stamp_ns):
            msg = JointState(name=list(joints), position=list(joints.values()))
            conv.set_stamp(msg.header.stamp, stamp_ns)
            js.publish(msg)

        send_joints(POSTURE, 1_000_000_001)
        spin(0.1, lambda: False)
        K = Float64MultiArray()
        K.data = conv.to_double_array(np.diag([200.0, 200.0, 200.0, 0.5, 0.5, 0.5]))
        des.publish(K)
        assert spin(5.0, lambda: all(received[f'fingers/{f}/joint_stiffness']
                                     for f in FINGERS))
        # a joint state replans (refresh) and the markers carry its stamp
        count = node.core.plan_count
        send_joints(dict(POSTURE, **{'joint_6.0': 0.45}), 2_000_000_002)
        assert spin(5.0, lambda: node.core.plan_count > count)

        def marker_stamp_is(ns):
            m = received['compliance_planner/markers']
            return bool(m) and m[-1].markers[0].header.stamp.sec == ns // 10**9 and (
                m[-1].markers[0].header.stamp.nanosec == ns % 10**9)

        assert spin(5.0, lambda: marker_stamp_is(2_000_000_002))
        # the in-contact flag is a run-time parameter; contacts.source is read-only
        r = node.set_parameters([Parameter('contacts.source', value='topic')])[0]
        assert not r.successful
        assert node.set_parameters([Parameter('contacts.thumb.in_contact',
                                              value=False)])[0].successful

        def thumb_free():
            m = received['fingers/thumb/joint_stiffness']
            return bool(m) and np.allclose(conv.float64_array_values(m[-1]),
                                           0.5 * np.eye(4).reshape(-1))

        assert spin(5.0, thumb_free)

        def says_centroid():
            for msg in received['/diagnostics']:
                for st in msg.status:
                    kv = {v.key: v.value for v in st.values}
                    if 'compliance_frame' in kv and '(index, middle, ring)' in kv[
                            'compliance_frame']:
                        return True
            return False

        assert spin(5.0, says_centroid)
    finally:
        if executor is not None:
            executor.shutdown()
        for n in (node, driver):
            if n is not None:
                n.destroy_node()
        rclpy.shutdown(context=ctx)


def test_fingertips_mode_never_calls_the_contacts_stale(params):
    """
    docs/node.md: with ``contacts.source`` fingertips, ``contacts`` in watched_inputs is ignored.

    There is no contact input to go stale: with joint states and the desired stiffness fresh,
    nothing is stale seconds after start and the fingers stay in contact (not ramped to free
    space); joint_states is what goes stale.
    """
    core, _, _ = make_core(params, **{'contacts.source': 'fingertips', 'timeouts.input': 0.5,
                                      'timeouts.watched_inputs': ['contacts', 'joint_states'],
                                      'timeouts.on_stale': 'ramp_to_free_space'})
    K = np.diag([300.0, 300.0, 300.0, 1.0, 1.0, 1.0])
    out = None
    for k in range(31):  # 3 s
        now = 0.1 * k
        feed_joints(core, POSTURE, stamp=k + 1, now=now)
        core.on_desired(K.reshape(-1), stamp_ns=k + 1, now=now)
        out = core.step(now) or out
        assert core.stale_inputs(now) == (), now
    assert all(f.in_contact for f in out.fingers)
    assert core.stale_inputs(4.0) == ('joint_states',)
