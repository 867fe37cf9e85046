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
The node's output messages built by hand from their definitions (ROS-free kit, and rclpy's).

Layouts as docs/node.md and REP 103 covariances (row-major, ``x,y,z`` then ``rx,ry,rz``),
publish order, diagnostic levels and names, and the markers: each ellipsoid's axes are the
principal axes of its stiffness in the base frame, checked through the energy along each
axis, not through the code's own eigen decomposition.
"""

from types import SimpleNamespace

import compliance_planner.cdr as cdr
from compliance_planner.node_logic import ERROR, FingerOutput, OK, STALE, Status, StepOutput, WARN
import compliance_planner.outputs as outputs
from compliance_planner.spatial import Pose
import numpy as np
from numpy.testing import assert_allclose, assert_array_equal
import pytest

JOINTS = {'index': ('i0', 'i1', 'i2', 'i3'), 'thumb': ('t0', 't1', 't2')}


def _rotation(axis, angle):
    """Return the rotation about a unit axis by an angle (Rodrigues' formula)."""
    u = np.asarray(axis, float) / np.linalg.norm(axis)
    U = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
    return np.eye(3) + np.sin(angle) * U + (1.0 - np.cos(angle)) * U @ U


def _quaternion_matrix(q):
    """Return the rotation of a unit quaternion (x, y, z, w)."""
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _dims(msg):
    return [(d.label, d.size, d.stride) for d in msg.layout.dim]


def _step(*, stamp_ns=1_234_000_000_007, center=None, desired=None, positions=None,
          in_contact=(True, False)):
    """Return a StepOutput of two fingers whose every value is its own (nothing repeats)."""
    fingers = []
    base = 1.0
    for (f, js), contact in zip(JOINTS.items(), in_contact):
        n = len(js)
        fingers.append(FingerOutput(
            finger=f, joint_names=js, in_contact=contact,
            stiffness=base + np.arange(9.0).reshape(3, 3),  # (row-major is checked, any K)
            joint_stiffness=base + 10.0 + np.arange(n * n, dtype=float).reshape(n, n),
            joint_stiffness_diagonal=base + 100.0 + np.arange(n, dtype=float),
            position=None if positions is None else positions.get(f)))
        base += 1000.0
    return StepOutput(
        stamp_ns=stamp_ns, fingers=tuple(fingers),
        achieved_stiffness=np.arange(36.0).reshape(6, 6),
        desired_stiffness=desired, center=Pose.identity() if center is None else center,
        planned=True, feasible=True, reason='plan')


def _damping(f, offset):
    n = len(JOINTS[f])
    return SimpleNamespace(
        fingertip_damping=offset + np.arange(9.0).reshape(3, 3),
        joint_damping=offset + 10.0 + np.arange(n * n, dtype=float).reshape(n, n),
        joint_damping_diagonal=offset + 100.0 + np.arange(n, dtype=float))


# --- layouts, values, order ----------------------------------------------------------------

def test_layouts_label_the_cartesian_joint_and_object_axes():
    msgs = outputs.StepMessages(outputs.plain_kit(), JOINTS)
    idx = msgs.fingers['index']
    assert _dims(idx.stiffness) == [('x,y,z', 3, 9), ('x,y,z', 3, 3)]
    assert _dims(idx.joint_stiffness) == [('i0,i1,i2,i3', 4, 16), ('i0,i1,i2,i3', 4, 4)]
    assert _dims(idx.diagonal) == [('i0,i1,i2,i3', 4, 4)]
    # K_o: the linear block first, as the 6x6 inputs and REP 103 covariances
    assert _dims(msgs.achieved) == [('x,y,z,rx,ry,rz', 6, 36), ('x,y,z,rx,ry,rz', 6, 6)]
    assert all(m.layout.data_offset == 0 for m in (idx.stiffness, msgs.achieved))


@pytest.mark.parametrize('serialized', [False, True])
def test_a_steps_messages_in_publish_order_row_major(serialized):
    """
    Stiffness of each finger, then the damping of each that has one, then K_o: row-major.

    The values are not symmetric here, so a transposed matrix shows; the serialized
    messages (the replay's) must carry the same values under the same topics.
    """
    msgs = outputs.StepMessages(outputs.plain_kit(), JOINTS)
    out = _step()
    dampings = {'index': None, 'thumb': _damping('thumb', 5000.0)}
    items = (msgs.serialized(out, dampings=dampings) if serialized
             else msgs.messages(out, fresh=True, dampings=dampings))
    want = []
    for f in out.fingers:
        want += [(f'fingers/{f.finger}/stiffness', f.stiffness),
                 (f'fingers/{f.finger}/joint_stiffness', f.joint_stiffness),
                 (f'fingers/{f.finger}/joint_stiffness_diagonal', f.joint_stiffness_diagonal)]
    d = dampings['thumb']
    want += [('fingers/thumb/damping', d.fingertip_damping),
             ('fingers/thumb/joint_damping', d.joint_damping),
             ('fingers/thumb/joint_damping_diagonal', d.joint_damping_diagonal),
             ('~/achieved_stiffness', out.achieved_stiffness)]
    assert [t for t, _ in items] == [t for t, _ in want]
    for (topic, msg), (_, values) in zip(items, want):
        if serialized:
            assert isinstance(msg, cdr.SerializedArray), topic
        flat = [v for row in np.atleast_2d(values) for v in row]  # row by row, by hand
        assert list(msg.data) == flat, topic
        dims = msg.layout.dim
        assert int(np.prod([dd.size for dd in dims])) == len(flat), topic


def test_the_encoder_refuses_a_serializer_that_writes_other_values():
    """A serialization whose bytes end with other values than the data is refused."""
    serialization = pytest.importorskip('rclpy.serialization')
    kit = outputs.rclpy_kit()

    def reversed_values(msg):
        raw = serialization.serialize_message(msg)
        n = len(msg.data)
        head, data = raw[:-8 * n], np.frombuffer(raw[-8 * n:])
        return head + data[::-1].tobytes()

    with pytest.raises(ValueError, match='does not end with its data'):
        outputs.Float64ArrayEncoder(outputs.achieved_message(kit), 36, reversed_values)


# --- diagnostics ---------------------------------------------------------------------------

def test_diagnostic_levels_names_and_stamp():
    diagnostic_msgs = pytest.importorskip('diagnostic_msgs.msg')
    S = diagnostic_msgs.DiagnosticStatus
    statuses = [Status(OK, 'compliance_planner: planner', 'ok'),
                Status(WARN, 'compliance_planner: finger index', 'w', (('k', 'v'),)),
                Status(ERROR, 'compliance_planner: inputs', 'e'),
                Status(STALE, 'compliance_planner: joint_states', 's')]
    for kit, levels in ((outputs.rclpy_kit(), (S.OK, S.WARN, S.ERROR, S.STALE)),
                        (outputs.plain_kit(), (0, 1, 2, 3))):
        msg = outputs.diagnostics_message(kit, statuses, 5_000_000_123, hardware_id='palm',
                                          label='right_hand/compliance_planner')
        assert [s.level for s in msg.status] == list(levels)
        assert [s.name for s in msg.status] == [
            'right_hand/compliance_planner: planner',
            'right_hand/compliance_planner: finger index',
            'right_hand/compliance_planner: inputs',
            'right_hand/compliance_planner: joint_states']
        assert {s.hardware_id for s in msg.status} == {'palm'}
        assert [(kv.key, kv.value) for kv in msg.status[1].values] == [('k', 'v')]
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (5, 123)
    assert (S.OK, S.WARN, S.ERROR, S.STALE) == (b'\x00', b'\x01', b'\x02', b'\x03')
    assert outputs.status_label('/right_hand/compliance_planner') == (
        'right_hand/compliance_planner')
    assert outputs.status_label('/compliance_planner') == 'compliance_planner'


def test_diagnostics_are_stamped_with_the_last_step_else_now():
    assert outputs.diagnostics_stamp_ns(None, 77) == 77
    assert outputs.diagnostics_stamp_ns(_step(stamp_ns=42), 77) == 42
    assert outputs.diagnostics_stamp_ns(_step(stamp_ns=0), 77) == 77  # unstamped input


def test_topics_resolve_as_the_node_resolves_them():
    assert outputs.resolve_topic('~/markers', 'compliance_planner') == (
        '/compliance_planner/markers')
    assert outputs.resolve_topic('fingers/index/stiffness', 'x') == '/fingers/index/stiffness'
    assert outputs.resolve_topic('/diagnostics', 'x') == '/diagnostics'


# --- markers -------------------------------------------------------------------------------

def _check_ellipsoid(m, K_base, scale):
    """Check the marker's axes are K_base's principal axes, diameters 2 scale k (>= 2 mm)."""
    Q = _quaternion_matrix([m.pose.orientation.x, m.pose.orientation.y,
                            m.pose.orientation.z, m.pose.orientation.w])
    assert_allclose(Q.T @ Q, np.eye(3), atol=1e-12)
    diameters = np.array([m.scale.x, m.scale.y, m.scale.z])
    for i in range(3):
        k = Q[:, i] @ K_base @ Q[:, i]  # the energy along the marker's axis i
        assert_allclose(K_base @ Q[:, i], k * Q[:, i], atol=1e-9 * np.abs(K_base).max())
        assert_allclose(diameters[i], 2.0 * max(scale * k, outputs.MIN_MARKER_RADIUS),
                        rtol=1e-9)


def test_markers_are_the_stiffness_ellipsoids_in_the_base_frame():
    R = _rotation([1.0, -2.0, 0.5], 0.9)  # the compliance frame in the base frame
    center = Pose(np.array([0.1, -0.2, 0.3]), R)
    A = np.array([[1.0, 0.3, 0.0], [0.0, 2.0, 0.5], [0.4, 0.0, 3.0]])
    K_des = np.zeros((6, 6))
    K_des[:3, :3] = 100.0 * A @ A.T  # compliance frame
    K_ach = np.zeros((6, 6))
    K_ach[:3, :3] = np.diag([50.0, 200.0, 0.0])  # a zero axis: still drawn, 1 mm
    K_tip = np.array([[300.0, 40.0, 0.0], [40.0, 100.0, 10.0], [0.0, 10.0, 60.0]])
    out = _step(center=center, desired=K_des,
                positions={'index': np.array([0.05, 0.01, 0.02])}, in_contact=(True, False))
    out = StepOutput(**{**out.__dict__, 'achieved_stiffness': K_ach, 'fingers': tuple(
        FingerOutput(**{**f.__dict__, 'stiffness': K_tip * (1 + i)})
        for i, f in enumerate(out.fingers))})
    tips = {'thumb': np.array([-0.03, 0.04, 0.0])}
    scale = 1e-4
    msg = outputs.markers_message(outputs.plain_kit(), out, frame_id='palm_link',
                                  marker_scale=scale, tip_positions=lambda: tips)
    by_key = {(m.ns, m.id): m for m in msg.markers}
    assert set(by_key) == {('desired', 0), ('achieved', 0), ('fingertips', 0),
                           ('fingertips', 1)}
    for m in msg.markers:
        assert m.header.frame_id == 'palm_link'
        assert (m.header.stamp.sec, m.header.stamp.nanosec) == (1234, 7)
        assert (m.type, m.action) == (2, 0)  # SPHERE, ADD
    # desired and achieved: the compliance frame's K turned into the base frame, K_b = R K R^T
    _check_ellipsoid(by_key['desired', 0], R @ K_des[:3, :3] @ R.T, scale)
    _check_ellipsoid(by_key['achieved', 0], R @ K_ach[:3, :3] @ R.T, scale)
    for key in (('desired', 0), ('achieved', 0)):
        p = by_key[key].pose.position
        assert_allclose([p.x, p.y, p.z], center.position)
    a = by_key['achieved', 0].scale
    assert min(a.x, a.y, a.z) == pytest.approx(2.0 * outputs.MIN_MARKER_RADIUS)  # the zero axis
    # fingertips (base frame already): in contact orange at the contact, free grey at its tip
    for i, (f, color, p) in enumerate((('index', outputs.COLOR_IN_CONTACT, [0.05, 0.01, 0.02]),
                                       ('thumb', outputs.COLOR_FREE, tips['thumb']))):
        m = by_key['fingertips', i]
        _check_ellipsoid(m, K_tip * (1 + i), scale)
        assert (m.color.r, m.color.g, m.color.b, m.color.a) == color
        assert_allclose([m.pose.position.x, m.pose.position.y, m.pose.position.z], p)
    assert outputs.COLOR_IN_CONTACT != outputs.COLOR_FREE


def test_row_major_values_are_the_rows_in_order():
    """A matrix goes out row after row (dim 0 the rows), as the layout's strides say."""
    kit = outputs.plain_kit()
    fm = outputs.FingerMessages(kit, ('a', 'b'))
    J = np.array([[1.0, 2.0], [3.0, 4.0]])
    _, joint, _ = fm.fill_values(np.eye(3), J, np.array([5.0, 6.0]))
    d0, d1 = joint.layout.dim
    got = np.array(joint.data)
    for r in range(2):
        for c in range(2):
            assert got[joint.layout.data_offset + r * d1.stride + c] == J[r, c]
    assert d0.stride == 4
    assert_array_equal(np.array(fm.fill_values(np.eye(3), J, [5.0, 6.0])[2].data), [5.0, 6.0])
