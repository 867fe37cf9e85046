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
finger_kinematics: the Allegro model and configuration, Jacobians against forward kinematics.

Every derivative is checked against central differences of the forward kinematics
(:meth:`HandModel.point_in_base` of a point fixed on the tip link).
"""

import copy
from pathlib import Path
import re

from compliance_planner.errors import InputError, KinematicsModelError, ShapeError
from compliance_planner.joint_gains import (
    fingertip_stiffness_base, fingertip_stiffness_from_joint, force_stiffness, joint_stiffness,
)
import numpy as np
from numpy.testing import assert_allclose
import pytest
import yaml

pin = pytest.importorskip('pinocchio')
fk_mod = pytest.importorskip('compliance_planner.finger_kinematics')

ROOT = Path(__file__).resolve().parent.parent
ALLEGRO_YAML = ROOT / 'config' / 'allegro_right.yaml'

# A 3-DoF spatial finger (yaw z, pitch y, pitch y) on a palm, as a robot_description string.
FINGER3_URDF = """<?xml version="1.0"?>
<robot name="finger3">
  <link name="palm"/>
  <link name="l0"/><link name="l1"/><link name="l2"/><link name="tip"/><link name="mount"/>
  <joint name="mount_fixed" type="fixed"><parent link="palm"/><child link="mount"/>
    <origin xyz="0.02 -0.01 0.03" rpy="0.3 -0.5 1.2"/></joint>
  <joint name="yaw" type="revolute"><parent link="palm"/><child link="l0"/>
    <origin xyz="0.01 0 0.02" rpy="0.1 0 0"/><axis xyz="0 0 1"/>
    <limit effort="1.0" lower="-1" upper="1" velocity="1"/></joint>
  <joint name="pitch1" type="revolute"><parent link="l0"/><child link="l1"/>
    <origin xyz="0 0 0.01"/><axis xyz="0 1 0"/>
    <limit effort="1.0" lower="-1" upper="2" velocity="1"/></joint>
  <joint name="pitch2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0 0 0.05"/><axis xyz="0 1 0"/>
    <limit effort="0.5" lower="-1" upper="2" velocity="1"/></joint>
  <joint name="tip_fixed" type="fixed"><parent link="l2"/><child link="tip"/>
    <origin xyz="0 0 0.04"/></joint>
</robot>
"""


def finger3_parameters():
    """Return flat parameters for the 3-DoF finger."""
    return {'hand.urdf_path': '', 'hand.robot_description': FINGER3_URDF,
            'hand.base_frame': 'palm', 'hand.fingers': ['f'],
            'hand.f.joints': ['yaw', 'pitch1', 'pitch2'], 'hand.f.tip_link': 'tip',
            'hand.f.contact_offset': [0.0, 0.005, 0.01],
            'limits.f.joint_stiffness_max': [2.0, 2.0, 2.0]}


def allegro_parameters():
    """Return the shipped Allegro configuration as nested ros__parameters."""
    return yaml.safe_load(ALLEGRO_YAML.read_text())['compliance_planner']['ros__parameters']


@pytest.fixture(scope='module')
def allegro():
    return fk_mod.load_hand(ALLEGRO_YAML)


def mid_posture(hand, rng, spread=0.6):
    """Return q within the middle `spread` of every joint's range."""
    m = hand._model
    lo, hi = m.lowerPositionLimit, m.upperPositionLimit
    return lo + (hi - lo) * ((1 - spread) / 2 + spread * rng.random(hand.nq))


def test_allegro_has_four_fingers_of_four_joints(allegro):
    assert allegro.finger_names == ('index', 'middle', 'ring', 'thumb')
    assert allegro.nq == 16
    expected = {'index': (0, 'link_3.0_tip'), 'middle': (4, 'link_7.0_tip'),
                'ring': (8, 'link_11.0_tip'), 'thumb': (12, 'link_15.0_tip')}
    for name, (first, tip) in expected.items():
        f = allegro.finger(name)
        assert f.joints == tuple(f'joint_{first + i}.0' for i in range(4))
        assert f.tip_link == tip
    assert allegro.base_frame == 'palm_link'
    # configured torque limits (0.7 N*m) replace the URDF's placeholder effort (15)
    assert_allclose(allegro.effort_limits('index'), 15.0)
    assert_allclose(allegro.joint_torque_max('index'), 0.7)


def test_urdf_locations_resolve():
    a = fk_mod.resolve_urdf_path(
        'example-robot-data:robots/allegro_hand_description/urdf/allegro_right_hand.urdf')
    b = fk_mod.resolve_urdf_path(
        'package://example-robot-data/robots/allegro_hand_description/urdf/'
        'allegro_right_hand.urdf')
    assert a == b and a.is_file()
    with pytest.raises(KinematicsModelError, match='not found'):
        fk_mod.resolve_urdf_path('example-robot-data:robots/nope.urdf')
    # relative to the configuration file's directory
    assert fk_mod.resolve_urdf_path(a.name, base_dir=str(a.parent)) == a


def test_flat_and_nested_parameters_give_the_same_hand():
    nested = allegro_parameters()
    flat = fk_mod.flatten_parameters(nested)
    assert 'hand.index.joints' in flat and 'limits.thumb.joint_stiffness_max' in flat
    assert fk_mod.hand_config_from_parameters(flat) == fk_mod.hand_config_from_parameters(nested)
    assert fk_mod.load_hand(flat).finger_names == ('index', 'middle', 'ring', 'thumb')


def test_robot_description_string_is_used_when_no_path():
    hand = fk_mod.load_hand(finger3_parameters())
    assert hand.finger('f').joints == ('yaw', 'pitch1', 'pitch2')
    assert_allclose(hand.joint_torque_max('f'), [1.0, 1.0, 0.5])  # URDF effort by default


def _fd_point_jacobian(hand, finger, offset, q, h=1e-6):
    f = hand.finger(finger)
    cols = []
    joint_idx = [hand._model.joints[hand._model.getJointId(j)].idx_q for j in f.joints]
    for i in joint_idx:
        e = np.zeros(hand.nq)
        e[i] = h
        hand.update(q + e)
        p_plus = hand.point_in_base(f.tip_link, offset)
        hand.update(q - e)
        p_minus = hand.point_in_base(f.tip_link, offset)
        cols.append((p_plus - p_minus) / (2 * h))
    hand.update(q)
    return np.array(cols).T


def test_a_non_finite_configuration_is_refused_and_the_last_one_kept(allegro, rng):
    q = mid_posture(allegro, rng)
    allegro.update(q)
    J = allegro.contact_jacobian('index', allegro.tip_placement('index').position)
    for bad in (np.nan, np.inf, -np.inf):
        q_bad = q.copy()
        q_bad[3] = bad
        with pytest.raises(InputError, match=r'q\[3\].*non-finite'):
            allegro.update(q_bad)
        assert_allclose(allegro.q, q, rtol=0, atol=0)
        assert_allclose(allegro.contact_jacobian('index', allegro.tip_placement('index').position),
                        J, rtol=0, atol=0)
    with np.errstate(over='ignore'):  # finite values whose sum overflows are taken too
        allegro.update(np.full(q.size, 1e308))
    allegro.update(q)


def test_contact_jacobian_matches_finite_differences(allegro, rng):
    for _ in range(5):
        q = mid_posture(allegro, rng)
        allegro.update(q)
        for finger in allegro.finger_names:
            tip = allegro.finger(finger).tip_link
            offset = rng.normal(size=3) * 0.01          # a point fixed on the distal link
            p = allegro.point_in_base(tip, offset)
            J = allegro.contact_jacobian(finger, p)
            assert J.shape == (3, 4)
            assert_allclose(J, _fd_point_jacobian(allegro, finger, offset, q), atol=1e-8)
            # not the Jacobian of the tip frame's origin
            J_origin = allegro.contact_jacobian(finger, allegro.tip_placement(finger).position)
            assert np.max(np.abs(J - J_origin)) > 1e-4


def test_queries_after_an_update_are_those_of_the_new_configuration(allegro, rng):
    # a hand that has already answered at q1 must answer at q2 as a fresh model does there
    q1, q2 = mid_posture(allegro, rng), mid_posture(allegro, rng)
    fresh = fk_mod.load_hand(ALLEGRO_YAML)
    fresh.update(q2)
    allegro.update(q1)
    for finger in allegro.finger_names:  # fill every per-configuration cache at q1
        allegro.contact_jacobian(finger)
        allegro.contact_jacobian_derivative(finger)
        allegro.joint_inertia(finger)
    allegro.update(q2)
    for finger in allegro.finger_names:
        assert_allclose(allegro.contact_jacobian(finger), fresh.contact_jacobian(finger),
                        rtol=0, atol=1e-12)
        assert_allclose(allegro.contact_jacobian_derivative(finger),
                        fresh.contact_jacobian_derivative(finger), rtol=0, atol=1e-12)
        assert_allclose(allegro.joint_inertia(finger), fresh.joint_inertia(finger),
                        rtol=0, atol=1e-12)


def test_each_finger_gets_its_own_jacobian_at_a_shared_or_default_point(allegro, rng):
    # the Jacobian cache must tell fingers apart: by default (each its contact_offset) and
    # at one base point asked of two fingers (a point fixed on each finger's own tip link)
    q = mid_posture(allegro, rng)
    allegro.update(q)
    p = allegro.tip_position('index')
    fingers = allegro.finger_names
    J_default = [allegro.contact_jacobian(finger) for finger in fingers]
    J_at_p = [allegro.contact_jacobian(finger, p) for finger in fingers]
    for finger, J, J_p in zip(fingers, J_default, J_at_p):  # (finite differences update)
        f = allegro.finger(finger)
        assert_allclose(J, _fd_point_jacobian(allegro, finger, f.contact_offset, q), atol=1e-8)
        T = allegro.tip_placement(finger)
        offset = T.rotation.T @ (p - T.position)  # p in this finger's tip-link frame
        assert_allclose(J_p, _fd_point_jacobian(allegro, finger, offset, q), atol=1e-8)


def test_pinocchio_hessian_layout_is_column_major(allegro, rng):
    # pins the binding quirk: direct indexing is wrong, the Fortran re-read is right
    model, data = allegro._model, allegro._model.createData()
    q = mid_posture(allegro, rng)
    fid = model.getFrameId('link_3.0_tip')
    pin.computeJointKinematicHessians(model, data, q)
    H = pin.getFrameKinematicHessian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
    fixed = H.ravel().reshape(H.shape, order='F')
    h = 1e-6
    fd = np.zeros(H.shape)
    d2 = model.createData()
    for i in range(model.nv):
        e = np.zeros(model.nq)
        e[i] = h
        Js = []
        for qq in (q + e, q - e):
            pin.computeJointJacobians(model, d2, qq)
            pin.updateFramePlacements(model, d2)
            Js.append(pin.getFrameJacobian(model, d2, fid, pin.LOCAL_WORLD_ALIGNED))
        fd[:, :, i] = (Js[0] - Js[1]) / (2 * h)
    assert_allclose(fixed, fd, atol=1e-7)
    assert np.max(np.abs(H - fd)) > 1e-3


def test_contact_jacobian_derivative_matches_finite_differences(allegro, rng):
    q = mid_posture(allegro, rng)
    for finger in allegro.finger_names:
        allegro.update(q)
        tip = allegro.finger(finger).tip_link
        offset = np.array([0.004, -0.003, 0.006])
        p = allegro.point_in_base(tip, offset)
        H = allegro.contact_jacobian_derivative(finger, p)
        idx = [allegro._model.joints[allegro._model.getJointId(j)].idx_q
               for j in allegro.finger(finger).joints]
        h = 1e-6
        for k, i in enumerate(idx):
            e = np.zeros(allegro.nq)
            e[i] = h
            Js = []
            for qq in (q + e, q - e):
                allegro.update(qq)
                Js.append(allegro.contact_jacobian(finger, allegro.point_in_base(tip, offset)))
            assert_allclose(H[:, :, k], (Js[0] - Js[1]) / (2 * h), atol=1e-7)


def test_force_term_matches_finite_differences_of_torque(allegro, rng):
    # K_force = -d(J(theta)^T f)/dtheta for a constant force at a point fixed on the tip link
    f = np.array([0.5, -1.0, 2.0])
    q = mid_posture(allegro, rng)
    allegro.update(q)
    tip = allegro.finger('thumb').tip_link
    offset = np.array([0.0, 0.005, 0.0])
    K = force_stiffness(allegro.contact_jacobian_derivative(
        'thumb', allegro.point_in_base(tip, offset)), f)
    idx = [allegro._model.joints[allegro._model.getJointId(j)].idx_q
           for j in allegro.finger('thumb').joints]
    h = 1e-6
    fd = np.zeros((4, 4))
    for k, i in enumerate(idx):
        e = np.zeros(allegro.nq)
        e[i] = h
        taus = []
        for qq in (q + e, q - e):
            allegro.update(qq)
            taus.append(allegro.contact_jacobian('thumb',
                                                 allegro.point_in_base(tip, offset)).T @ f)
        fd[:, k] = (taus[0] - taus[1]) / (2 * h)
    assert_allclose(K, -fd, atol=1e-7)
    assert np.max(np.abs(K)) > 1e-3


def test_non_redundant_pinocchio_finger_recovers_fingertip_stiffness(rng):
    hand = fk_mod.load_hand(finger3_parameters())
    hand.update(hand.configuration({'yaw': 0.3, 'pitch1': 0.5, 'pitch2': 0.6}))
    J = hand.contact_jacobian('f')
    assert J.shape == (3, 3)
    R = pin.utils.rotate('x', 0.4) @ pin.utils.rotate('z', 1.1)
    K_f = fingertip_stiffness_base([150.0, 200.0, 500.0], R)
    K = joint_stiffness(J, K_f)
    J_inv = np.linalg.inv(J)
    assert_allclose(J_inv.T @ K @ J_inv, K_f, rtol=1e-8, atol=1e-6)
    assert_allclose(fingertip_stiffness_from_joint(J, K), K_f, rtol=1e-6, atol=1e-5)


def test_frame_placements(allegro, rng):
    allegro.update(mid_posture(allegro, rng))
    T = allegro.frame_placements()
    assert set(T) == set(allegro.frame_names)
    assert_allclose(T['palm_link'].position, 0.0, atol=1e-12)
    assert_allclose(T['palm_link'].rotation, np.eye(3), atol=1e-12)
    tip = T['link_3.0_tip']
    assert_allclose(allegro.frame_placement('link_3.0_tip').position, tip.position)
    r = np.array([0.01, 0.0, 0.0])
    assert_allclose(allegro.point_in_base('link_3.0_tip', r), tip.position + tip.rotation @ r)
    # the distal link sits 26.7 mm along z of link_3.0 (URDF joint_3.0_tip)
    link3 = T['link_3.0']
    assert_allclose(tip.position, link3.position + link3.rotation @ [0.0, 0.0, 0.0267],
                    atol=1e-12)
    with pytest.raises(InputError):
        allegro.frame_placement('no_such_link')


def test_configuration_from_joint_names(allegro):
    names = [j for f in allegro.config.fingers for j in f.joints]
    q = allegro.configuration({n: 0.1 * i for i, n in enumerate(names)})
    assert_allclose(allegro.finger_positions('thumb', q), [1.2, 1.3, 1.4, 1.5])
    with pytest.raises(InputError, match='joint_15.0'):
        allegro.configuration(dict.fromkeys(names[:-1], 0.0))
    with pytest.raises(InputError, match='unknown joint'):
        allegro.configuration({'elbow': 0.0, **dict.fromkeys(names, 0.0)})
    allegro.configuration({'elbow': 0.0, **dict.fromkeys(names, 0.0)}, ignore_unknown=True)
    with pytest.raises(ShapeError):
        allegro.update(np.zeros(3))


def _bad(mutate):
    params = copy.deepcopy(allegro_parameters())
    mutate(params)
    return params


BAD_CONFIGS = [
    # unknown joint: the message names it
    (lambda p: p['hand']['index'].update(joints=['joint_0.0', 'joint_1.0', 'joint_2.0',
                                                 'joint_99.0']),
     'joint_99.0'),
    # unknown tip link
    (lambda p: p['hand']['ring'].update(tip_link='link_11.0_nail'), 'link_11.0_nail'),
    # unknown base frame
    (lambda p: p['hand'].update(base_frame='wrist'), 'wrist'),
    # a base frame that a finger's own joints move (link_1.0 turns with joint_0.0, joint_1.0)
    (lambda p: p['hand'].update(base_frame='link_1.0'),
     "finger 'index': joint 'joint_0.0' moves the base frame 'link_1.0'"),
    # a joint in two fingers
    (lambda p: p['hand']['middle'].update(joints=['joint_0.0', 'joint_5.0', 'joint_6.0',
                                                  'joint_7.0']), 'two fingers'),
    # the chain does not end at the tip link (index joints, middle tip)
    (lambda p: p['hand']['index'].update(tip_link='link_7.0_tip'), 'does not end at tip'),
    # a chain stopping short of the tip (joint_3.0 missing)
    (lambda p: (p['hand']['index'].update(joints=['joint_0.0', 'joint_1.0', 'joint_2.0']),
                p['limits']['index'].update(joint_stiffness_max=[1.0] * 3,
                                            joint_torque_max=[1.0] * 3)),
     'does not end at tip'),
    # the tip link is on the chain, but above its last joint (link_2.0 moves with joint_2.0)
    (lambda p: p['hand']['index'].update(tip_link='link_2.0'), 'does not end at tip'),
    # joints of one chain with one left out between them (joint_2.0 is joint_3.0's parent)
    (lambda p: (p['hand']['index'].update(joints=['joint_0.0', 'joint_1.0', 'joint_3.0']),
                p['limits']['index'].update(joint_stiffness_max=[1.0] * 3,
                                            joint_torque_max=[1.0] * 3)),
     "'joint_3.0' is not the child of 'joint_1.0'"),
    # joints of one chain, out of order
    (lambda p: p['hand']['index'].update(joints=['joint_1.0', 'joint_0.0', 'joint_2.0',
                                                 'joint_3.0']), 'not the child'),
    # a finger listed without joints
    (lambda p: p['hand'].update(fingers=['index', 'little']), 'little'),
    # limits of the wrong length
    (lambda p: p['limits']['thumb'].update(joint_stiffness_max=[1.0, 2.0]), 'thumb'),
    # no URDF at all
    (lambda p: p['hand'].update(urdf_path=''), 'robot_description'),
    # a URDF that is not there
    (lambda p: p['hand'].update(urdf_path='example-robot-data:robots/none.urdf'),
     'not found'),
]


@pytest.mark.parametrize('mutate, message', BAD_CONFIGS)
def test_bad_hand_configurations_give_clear_errors(mutate, message):
    with pytest.raises(KinematicsModelError, match=message):
        fk_mod.load_hand(_bad(mutate))


def test_bad_robot_description_is_a_model_error():
    params = finger3_parameters()
    params['hand.robot_description'] = '<robot name="x"><link name="a"/>'
    with pytest.raises(KinematicsModelError):
        fk_mod.load_hand(params)


def _palm_and_mount(params):
    """Return the hand of ``params`` with its root and with 'mount' as the base frame, at one q."""
    palm = fk_mod.load_hand(params)
    mount = fk_mod.load_hand({**params, 'hand.base_frame': 'mount'})
    q = palm.configuration({'yaw': 0.3, 'pitch1': 0.5, 'pitch2': 0.6})
    palm.update(q)
    mount.update(q)
    return palm, mount, q


def test_base_frame_other_than_the_root(rng):
    # the same finger seen from a rotated, offset base frame: J_mount = R_mount_palm J_palm
    palm, mount, q = _palm_and_mount(finger3_parameters())
    T_palm_mount = palm.frame_placement('mount')
    R_mount_palm = T_palm_mount.rotation.T
    p_palm = palm.tip_position('f')
    p_mount = mount.tip_position('f')
    assert_allclose(p_mount, R_mount_palm @ (p_palm - T_palm_mount.position), atol=1e-12)
    assert_allclose(mount.contact_jacobian('f', p_mount),
                    R_mount_palm @ palm.contact_jacobian('f', p_palm), atol=1e-12)
    assert_allclose(mount.contact_jacobian_derivative('f', p_mount),
                    np.einsum('ab,bjk->ajk', R_mount_palm,
                              palm.contact_jacobian_derivative('f', p_palm)), atol=1e-12)
    offset = mount.finger('f').contact_offset
    assert_allclose(mount.contact_jacobian('f', p_mount),
                    _fd_point_jacobian(mount, 'f', offset, q), atol=1e-8)


def test_a_base_frame_rotated_without_an_offset_is_not_taken_for_the_root(rng):
    # a base frame at the root's origin but turned: every query is the root's, rotated
    params = finger3_parameters()
    params['hand.robot_description'] = FINGER3_URDF.replace(
        '<origin xyz="0.02 -0.01 0.03" rpy="0.3 -0.5 1.2"/>', '<origin rpy="0.3 -0.5 1.2"/>')
    palm, mount, q = _palm_and_mount(params)
    T_palm_mount = palm.frame_placement('mount')
    assert_allclose(T_palm_mount.position, 0.0, atol=1e-15)
    R = T_palm_mount.rotation.T  # R_mount_palm
    assert not np.allclose(R, np.eye(3))
    p_palm = palm.tip_position('f')
    p_mount = mount.tip_position('f')
    assert_allclose(p_mount, R @ p_palm, atol=1e-12)
    placements = mount.frame_placements()
    for frame in ('tip', 'l1', 'palm'):
        T = palm.frame_placement(frame)
        for got in (mount.frame_placement(frame), placements[frame]):
            assert_allclose(got.position, R @ T.position, atol=1e-12)
            assert_allclose(got.rotation, R @ T.rotation, atol=1e-12)
    assert_allclose(mount.contact_jacobian('f', p_mount),
                    R @ palm.contact_jacobian('f', p_palm), atol=1e-12)
    assert_allclose(mount.angular_jacobian('f'), R @ palm.angular_jacobian('f'), atol=1e-12)
    assert_allclose(mount.contact_jacobian_derivative('f', p_mount),
                    np.einsum('ab,bjk->ajk', R, palm.contact_jacobian_derivative('f', p_palm)),
                    atol=1e-12)
    # the default contact point is the configured one (contact_offset), for J and H alike
    assert_allclose(mount.contact_jacobian('f'), mount.contact_jacobian('f', p_mount),
                    atol=1e-15)
    assert_allclose(mount.contact_jacobian_derivative('f'),
                    mount.contact_jacobian_derivative('f', p_mount), atol=1e-15)


def test_angular_jacobian_in_a_rotated_base_frame_matches_finite_differences():
    # omega_base = J_ang dtheta, with omega from the change of R_base_tip: the skew part of
    # R+ R-^T / 2h is [omega]x; a base frame rotated against the root must not matter
    params = finger3_parameters()
    params['hand.base_frame'] = 'mount'
    hand = fk_mod.load_hand(params)
    q = hand.configuration({'yaw': 0.3, 'pitch1': 0.5, 'pitch2': 0.6})
    h = 1e-6
    cols = []
    for j in hand.finger('f').joints:
        i = hand._model.joints[hand._model.getJointId(j)].idx_q
        e = np.zeros(hand.nq)
        e[i] = h
        hand.update(q + e)
        R_plus = hand.tip_placement('f').rotation
        hand.update(q - e)
        R_minus = hand.tip_placement('f').rotation
        A = R_plus @ R_minus.T
        W = (A - A.T) / (4 * h)
        cols.append([W[2, 1], W[0, 2], W[1, 0]])
    hand.update(q)
    assert not np.allclose(hand.frame_placement('palm').rotation, np.eye(3))
    assert_allclose(hand.angular_jacobian('f'), np.array(cols).T, atol=1e-8)


@pytest.mark.parametrize('offset, reach', [
    # FINGER3: pitch2 -> tip origin 0.04 m, pitch1 -> pitch2 0.05 m, plus the 0.02 m margin
    ([0.0, 0.005, 0.01], np.hypot(0.005, 0.05) + 0.02),  # the default point is the farthest
    ([0.0, 0.0, -0.01], 0.05 + 0.02),                    # the link before it is the longest
])
def test_contact_reach_is_measured_from_the_last_joint_in_the_base_frame(offset, reach):
    params = finger3_parameters()
    params['hand.base_frame'] = 'mount'  # rotated and offset against the root
    params['hand.f.contact_offset'] = offset
    hand = fk_mod.load_hand(params)
    hand.update(hand.configuration({'yaw': 0.3, 'pitch1': 0.5, 'pitch2': 0.6}))
    joint = hand.frame_placement('pitch2').position
    for p in (hand.tip_position('f'), joint + np.array([0.03, -0.04, 0.12])):
        distance, r = hand.contact_reach('f', p)
        assert r == pytest.approx(reach, abs=1e-12)
        assert distance == pytest.approx(np.linalg.norm(p - joint), abs=1e-12)


def test_joint_limit_violations_use_the_urdf_limits():
    # FINGER3_URDF's own <limit> tags: yaw [-1, 1], pitch1 and pitch2 [-1, 2] rad
    hand = fk_mod.load_hand(finger3_parameters())
    ranges = {'yaw': (-1.0, 1.0), 'pitch1': (-1.0, 2.0), 'pitch2': (-1.0, 2.0)}
    inside = {j: 0.5 * (lo + hi) for j, (lo, hi) in ranges.items()}
    assert hand.joint_limit_violations(hand.configuration(inside)) == []
    hand.update(hand.configuration(inside))
    assert hand.joint_limit_violations() == []  # default: the last update's q
    for j, (lo, hi) in ranges.items():
        span = hi - lo
        near = dict(inside, **{j: hi + 0.04 * span})  # within the margin: an encoder's excess
        assert hand.joint_limit_violations(hand.configuration(near)) == []
        for v in (lo - 0.06 * span, hi + 0.06 * span, np.degrees(hi)):
            q = hand.configuration(dict(inside, **{j: v}))
            assert hand.joint_limit_violations(q) == [
                f'{j} = {v:.6g} rad is outside its URDF range [{lo:.4g}, {hi:.4g}] rad '
                '(radians expected)']


def test_joint_limit_violations_skip_joints_without_a_range():
    # lower = upper = 0: how some URDFs write "no limits"; never named
    params = finger3_parameters()
    params['hand.robot_description'] = FINGER3_URDF.replace(
        'lower="-1" upper="1"', 'lower="0" upper="0"')
    hand = fk_mod.load_hand(params)
    q = hand.configuration({'yaw': 2.5, 'pitch1': 0.5, 'pitch2': 0.5})
    assert hand.joint_limit_violations(q) == []
    q = hand.configuration({'yaw': 2.5, 'pitch1': 9.0, 'pitch2': 0.5})
    assert [v.split(' = ')[0] for v in hand.joint_limit_violations(q)] == ['pitch1']


@pytest.mark.parametrize('change, shown', [
    # a continuous joint without <limit> (valid URDF): Pinocchio's effort limit is inf
    (lambda u: u.replace('<joint name="yaw" type="revolute">', '<joint name="yaw" '
                         'type="continuous">').replace(
        '<limit effort="1.0" lower="-1" upper="1" velocity="1"/>', ''), 'yaw (inf)'),
    (lambda u: u.replace('<limit effort="0.5"', '<limit effort="0"'), 'pitch2 (0)'),
])
def test_a_urdf_without_a_usable_effort_limit_needs_joint_torque_max(change, shown):
    """
    Its torque limits are refused, naming the finger, the joint and the parameter to set.

    Before: the node started, and every plan failed ("joint_torque_max: has a non-finite
    value"); an effort of 0 gave the finger zero gains in contact, status OK. The kinematics
    alone (analyze, report with --hand) need no torque limit: the hand loads.
    """
    params = finger3_parameters()
    params['hand.robot_description'] = change(FINGER3_URDF)
    assert params['hand.robot_description'] != FINGER3_URDF
    hand = fk_mod.load_hand(params)
    with pytest.raises(KinematicsModelError,
                       match="finger 'f': no usable effort limit in the URDF for "
                             + re.escape(shown) + r'.*set limits\.f\.joint_torque_max'):
        hand.joint_torque_max('f')
    from compliance_planner.parameters import build_core
    with pytest.raises(KinematicsModelError, match='no usable effort limit'):
        build_core(params)  # the node's: refused at start-up
    params['limits.f.joint_torque_max'] = [1.0, 1.0, 0.5]  # given: the URDF's is not used
    hand = fk_mod.load_hand(params)
    assert_allclose(hand.joint_torque_max('f'), [1.0, 1.0, 0.5])


def test_a_continuous_joint_before_others_keeps_the_q_and_v_indices_apart():
    # a continuous joint takes two slots of q (cos, sin) and one of v: the joints after it
    # sit at different q and v indices; the finger must read each where it is
    params = finger3_parameters()
    revolute = fk_mod.load_hand(params)
    params['hand.robot_description'] = FINGER3_URDF.replace(
        '<joint name="yaw" type="revolute">', '<joint name="yaw" type="continuous">')
    hand = fk_mod.load_hand(params)
    assert (hand.nq, revolute.nq) == (4, 3)
    theta = {'yaw': 0.3, 'pitch1': 0.5, 'pitch2': 0.6}
    q = hand.configuration(theta)
    hand.update(q)
    revolute.update(revolute.configuration(theta))
    assert_allclose(hand.tip_placement('f').position, revolute.tip_placement('f').position,
                    atol=1e-12)
    assert_allclose(hand.tip_placement('f').rotation, revolute.tip_placement('f').rotation,
                    atol=1e-12)
    assert_allclose(hand.contact_jacobian('f'), revolute.contact_jacobian('f'), atol=1e-12)
    assert_allclose(hand.finger_positions('f'), [0.3, 0.5, 0.6], atol=1e-12)
    assert_allclose(hand.finger_positions('f', hand.configuration(dict(theta, yaw=-2.5))),
                    [-2.5, 0.5, 0.6], atol=1e-12)
    assert_allclose(hand.effort_limits('f'), [1.0, 1.0, 0.5])  # the URDF's, per joint
    assert hand.joint_limit_violations(q) == []
    assert hand.joint_limit_violations(hand.configuration(dict(theta, pitch1=2.5))) == [
        'pitch1 = 2.5 rad is outside its URDF range [-1, 2] rad (radians expected)']


def _prismatic_finger3():
    """Return FINGER3's parameters with pitch2 made a prismatic joint along z, [0, 0.02] m."""
    params = finger3_parameters()
    params['hand.robot_description'] = FINGER3_URDF.replace(
        '<joint name="pitch2" type="revolute"><parent link="l1"/><child link="l2"/>\n'
        '    <origin xyz="0 0 0.05"/><axis xyz="0 1 0"/>\n'
        '    <limit effort="0.5" lower="-1" upper="2" velocity="1"/>',
        '<joint name="pitch2" type="prismatic"><parent link="l1"/><child link="l2"/>\n'
        '    <origin xyz="0 0 0.05"/><axis xyz="0 0 1"/>\n'
        '    <limit effort="0.5" lower="0" upper="0.02" velocity="1"/>')
    assert 'type="prismatic"' in params['hand.robot_description']
    return params


def test_a_prismatic_joint_is_in_metres():
    """Pinocchio names it JointModelPZ: its unit is m, and its range check says metres."""
    hand = fk_mod.load_hand(_prismatic_finger3())
    assert hand.joint_units('f') == ('rad', 'rad', 'm')
    q = hand.configuration({'yaw': 0.0, 'pitch1': 0.0, 'pitch2': 0.1})
    assert hand.joint_limit_violations(q) == [
        'pitch2 = 0.1 m is outside its URDF range [0, 0.02] m (metres expected)']
    # the Jacobian's prismatic column is the joint axis (m/m): z of l1 in the palm frame
    hand.update(hand.configuration({'yaw': 0.3, 'pitch1': 0.2, 'pitch2': 0.01}))
    J = hand.contact_jacobian('f', hand.tip_position('f'))
    axis = hand.frame_placement('l2').rotation[:, 2]
    assert_allclose(J[:, 2], axis, atol=1e-12)


def test_a_base_frame_moved_by_a_joint_outside_the_fingers_follows_it():
    # base l0 turns with yaw (in no finger): each update places it anew
    params = finger3_parameters()
    palm = fk_mod.load_hand(params)
    params['hand.base_frame'] = 'l0'
    params['hand.f.joints'] = ['pitch1', 'pitch2']
    params['limits.f.joint_stiffness_max'] = [2.0, 2.0]
    hand = fk_mod.load_hand(params)
    for yaw in (0.7, -0.4):
        q = palm.configuration({'yaw': yaw, 'pitch1': 0.5, 'pitch2': 0.6})
        palm.update(q)
        hand.update(q)
        T = palm.frame_placement('l0')
        assert_allclose(hand.tip_position('f'),
                        T.rotation.T @ (palm.tip_position('f') - T.position), atol=1e-12)
        assert_allclose(hand.contact_jacobian('f'),
                        T.rotation.T @ palm.contact_jacobian('f')[:, 1:], atol=1e-12)


def test_an_unaligned_prismatic_joint_is_in_metres():
    params = _prismatic_finger3()
    params['hand.robot_description'] = params['hand.robot_description'].replace(
        '<origin xyz="0 0 0.05"/><axis xyz="0 0 1"/>',
        '<origin xyz="0 0 0.05"/><axis xyz="0 0.6 0.8"/>')  # pitch2 only
    hand = fk_mod.load_hand(params)
    assert hand.joint_units('f') == ('rad', 'rad', 'm')
    q = hand.configuration({'yaw': 0.0, 'pitch1': 0.0, 'pitch2': 0.5})
    assert hand.joint_limit_violations(q) == [
        'pitch2 = 0.5 m is outside its URDF range [0, 0.02] m (metres expected)']


def test_configuration_mistakes_are_named():
    """A fixed joint listed, and a joint that moves a tip but is in no finger (audit)."""
    params = finger3_parameters()
    params['hand.f.joints'] = ['yaw', 'pitch1', 'pitch2', 'tip_fixed']
    params['limits.f.joint_stiffness_max'] = [2.0] * 4
    with pytest.raises(KinematicsModelError, match="'tip_fixed' is a fixed joint in the URDF: "
                                                   'list only the moving joints'):
        fk_mod.load_hand(params)
    assert fk_mod.load_hand(finger3_parameters()).configuration_warnings() == []
    params = finger3_parameters()
    params['hand.f.joints'] = ['pitch1', 'pitch2']
    params['limits.f.joint_stiffness_max'] = [2.0, 2.0]
    warnings = fk_mod.load_hand(params).configuration_warnings()
    assert len(warnings) == 1 and "finger 'f': joint 'yaw' moves its tip" in warnings[0]
    assert 'not in hand.f.joints' in warnings[0]
    params['hand.base_frame'] = 'l0'  # yaw now moves the base frame: nothing left out
    assert fk_mod.load_hand(params).configuration_warnings() == []


def test_urdf_locations_that_are_not_found_say_what_to_do(tmp_path, monkeypatch):
    """A package nowhere to be found, and a relative path, are explained; file:// is taken."""
    for var in ('AMENT_PREFIX_PATH', 'CMAKE_PREFIX_PATH', 'ROS_PACKAGE_PATH'):
        monkeypatch.delenv(var, raising=False)
    with pytest.raises(KinematicsModelError,
                       match="package 'no_such_hand_pkg' not found: not in the ament index"):
        fk_mod.resolve_urdf_path('package://no_such_hand_pkg/urdf/hand.urdf')
    monkeypatch.chdir(tmp_path)
    with pytest.raises(KinematicsModelError, match='relative path is taken from the '
                                                   "configuration file's directory"):
        fk_mod.resolve_urdf_path('hand.urdf')
    urdf = tmp_path / 'hand.urdf'
    urdf.write_text(FINGER3_URDF)
    assert fk_mod.resolve_urdf_path(f'file://{urdf}') == urdf


def test_a_massless_finger_is_warned_about_for_the_modal_damping():
    """FINGER3's links have no <inertial>: its modal damping cannot be made, said at start."""
    from compliance_planner.damping_outputs import damping_settings, DampingOutputs

    def inertia_warnings(hand, settings):
        return DampingOutputs(hand, settings).inertia_warnings()
    params = finger3_parameters()
    hand = fk_mod.load_hand(params)
    settings = damping_settings(params)
    warnings = inertia_warnings(hand, settings)
    assert len(warnings) == 1 and warnings[0].startswith("finger 'f': its joint inertia")
    assert 'damping.f.armature' in warnings[0] and 'unit_mass' in warnings[0]
    # an armature gives the joints inertia; unit_mass needs none
    assert inertia_warnings(hand, damping_settings({**params, 'damping.f.armature':
                                                    [1e-4] * 3})) == []
    assert inertia_warnings(hand, damping_settings({**params, 'damping.method':
                                                    'unit_mass'})) == []
    allegro = fk_mod.load_hand(ALLEGRO_YAML)
    flat = {'hand.fingers': list(allegro.finger_names),
            **{f'hand.{f}.joints': list(allegro.finger(f).joints) for f in allegro.finger_names}}
    assert inertia_warnings(allegro, damping_settings(flat)) == []
