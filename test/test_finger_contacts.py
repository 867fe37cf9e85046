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

"""Contacts given on the fingers ``{finger, link_offset, normal}`` (issue 9, offline part)."""

import json
from pathlib import Path

from compliance_planner.cli import EXIT_BAD_INPUT, main
from compliance_planner.errors import GraspFileError
from compliance_planner.finger_kinematics import load_hand
from compliance_planner.gains_command import contact_resolver
from compliance_planner.grasp import grasp_map
from compliance_planner.grasp_file import grasp_from_dict
from compliance_planner.spatial import rotation_to_quaternion
import numpy as np
from numpy.testing import assert_allclose
import pytest
import yaml

ROOT = Path(__file__).resolve().parent.parent
HAND = str(ROOT / 'config' / 'allegro_right.yaml')
FINGERS = ('index', 'middle', 'ring', 'thumb')
# contact points and inward normals on each tip link (tip-link frame): off the link origin and
# tilted, so that a mistake in the offset's or the normal's frame shows
OFFSETS = {'index': [0.004, -0.003, 0.010], 'middle': [0.0, 0.005, 0.008],
           'ring': [-0.003, 0.0, 0.012], 'thumb': [0.002, 0.004, 0.015]}
NORMALS = {'index': [-1.0, 0.2, 0.1], 'middle': [-1.0, -0.1, 0.3], 'ring': [-0.8, 0.3, 0.0],
           'thumb': [0.9, 0.1, -0.2]}
DESIRED = (np.diag([300.0, 250.0, 400.0, 0.6, 0.5, 0.4])).tolist()


@pytest.fixture(scope='module')
def hand():
    h = load_hand(HAND)
    q = {}
    for f in h.config.fingers:
        q.update(zip(f.joints, [0.9, 0.6, 0.4, 0.4] if f.name == 'thumb'
                     else [0.05, 0.6, 0.5, 0.4]))
    h.update(h.configuration(q))
    h.q_by_name = q
    return h


def on_finger_file():
    return {'compliance_center': {'position': [0.04, 0.0, 0.09]},
            'contacts': [{'finger': f, 'link_offset': OFFSETS[f], 'normal': NORMALS[f]}
                         for f in FINGERS],
            'desired_stiffness': DESIRED}


def independent_pose(hand, finger):
    """Place a finger contact from the tip link's placement, by hand (not the resolver)."""
    T = hand.tip_placement(finger)
    n = np.asarray(NORMALS[finger]) / np.linalg.norm(NORMALS[finger])
    z = T.rotation @ n
    x = T.rotation[:, 0] - (T.rotation[:, 0] @ z) * z
    x /= np.linalg.norm(x)
    R = np.column_stack([x, np.cross(z, x), z])
    return T.position + T.rotation @ np.asarray(OFFSETS[finger]), R


def test_contact_frame_on_link_is_the_point_and_the_inward_normal(hand):
    for f in FINGERS:
        T = hand.contact_frame_on_link(hand.finger(f).tip_link, OFFSETS[f], NORMALS[f])
        p, R = independent_pose(hand, f)
        assert_allclose(T.position, p, atol=1e-12)
        assert_allclose(T.rotation @ T.rotation.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(T.rotation) == pytest.approx(1.0)
        assert_allclose(T.rotation[:, 2], R[:, 2], atol=1e-12)  # z = the inward normal
        assert_allclose(T.rotation, R, atol=1e-12)


def test_contacts_on_fingers_plan_like_the_same_contacts_given_as_poses(hand):
    resolver = contact_resolver(hand)
    on_finger = grasp_from_dict(on_finger_file(), contact_resolver=resolver)
    as_poses = on_finger_file()
    as_poses['contacts'] = []
    for f in FINGERS:
        p, R = independent_pose(hand, f)
        as_poses['contacts'].append({'name': f, 'position': p.tolist(),
                                     'orientation': rotation_to_quaternion(R).tolist()})
    given = grasp_from_dict(as_poses)
    assert [c.name for c in on_finger.contacts] == list(FINGERS)  # names default to fingers
    assert_allclose(grasp_map(on_finger), grasp_map(given), atol=1e-9)
    from compliance_planner.planning import plan_grasp
    a, b = plan_grasp(on_finger), plan_grasp(given)
    assert a.feasible == b.feasible
    assert_allclose(a.spring_vector, b.spring_vector, rtol=1e-6, atol=1e-6)
    assert_allclose(a.achieved_stiffness, b.achieved_stiffness, rtol=1e-6, atol=1e-6)


def test_moving_a_joint_moves_the_grasp_map_as_the_jacobians_predict(hand):
    """dG/dq from the contact-point Jacobians (Pinocchio) against finite differences of G."""
    base_q = hand.configuration(hand.q_by_name)
    data = on_finger_file()

    def G_at(q):
        hand.update(q)
        return grasp_map(grasp_from_dict(data, contact_resolver=contact_resolver(hand)))

    f = 'middle'
    joints = hand.finger(f).joints
    tip = hand.finger(f).tip_link
    rows = slice(3 * FINGERS.index(f), 3 * FINGERS.index(f) + 3)
    hand.update(base_q)
    T = hand.contact_frame_on_link(tip, OFFSETS[f], NORMALS[f])
    c = np.array(data['compliance_center']['position'])
    r = T.position - c
    # the link's angular velocity per joint from the velocities of three points on it:
    # J(p_b) - J(p_a) = omega x (p_b - p_a)
    pts = [hand.point_in_base(tip, o) for o in ([0, 0, 0], [0.02, 0, 0], [0, 0.02, 0])]
    Js = [hand.contact_jacobian(f, p) for p in pts]
    J_contact = hand.contact_jacobian(f, T.position)
    for i, name in enumerate(joints):
        col = hand.joint_names.index(name)
        A = np.vstack([-np.cross(np.eye(3), pts[k] - pts[0]) for k in (1, 2)])
        dv = np.concatenate([Js[k][:, i] - Js[0][:, i] for k in (1, 2)])
        omega = np.linalg.lstsq(A, dv, rcond=None)[0]
        predicted = []
        for axis in range(3):
            d = T.rotation[:, axis]
            d_dot = np.cross(omega, d)
            r_dot = J_contact[:, i]
            predicted.append(np.concatenate([d_dot, np.cross(r_dot, d) + np.cross(r, d_dot)]))
        h = 1e-6
        q_plus, q_minus = base_q.copy(), base_q.copy()
        q_plus[col] += h
        q_minus[col] -= h
        fd = (G_at(q_plus)[rows] - G_at(q_minus)[rows]) / (2 * h)
        assert_allclose(fd, np.array(predicted), atol=1e-6, err_msg=f'joint {name}')
    hand.update(base_q)


@pytest.mark.parametrize('change, field', [
    ({'normal': [0.0, 0.0, 0.0]}, 'contacts[0].normal'),
    ({'link_offset': [0.0, 0.0]}, 'contacts[0].link_offset'),
    ({'position': [0.0, 0.0, 0.0]}, 'contacts[0].position'),
    ({'finger': 'pinky'}, 'contacts[0].finger'),
    # named otherwise than its finger: the hand's commands would not find the finger
    ({'name': 'tip_contact'}, 'contacts[0].name'),
])
def test_bad_finger_contacts_name_the_field(hand, change, field):
    data = on_finger_file()
    data['contacts'][0].update(change)
    with pytest.raises(GraspFileError) as exc:
        grasp_from_dict(data, contact_resolver=contact_resolver(hand))
    assert exc.value.field == field
    if field.endswith('.name'):
        assert 'named after it' in exc.value.problem and 'leave name out' in exc.value.problem
    data = on_finger_file()
    data['contacts'][0]['name'] = data['contacts'][0]['finger']  # repeating it is fine
    grasp_from_dict(data, contact_resolver=contact_resolver(hand))


def test_cli_plan_with_a_hand(tmp_path, capsys, hand):
    grasp_file = tmp_path / 'grasp.yaml'
    grasp_file.write_text(yaml.safe_dump(on_finger_file()))
    q_file = tmp_path / 'q.json'
    q_file.write_text(json.dumps(hand.q_by_name))
    rc = main(['plan', str(grasp_file), '--hand', HAND, '--joint-positions', str(q_file),
               '--json'])
    out = json.loads(capsys.readouterr().out)
    assert rc in (0, 1)
    assert set(out['springs']) == {f'{f}.{a}' for f in FINGERS for a in 'xyz'}
    # the hand's limits bound the planned springs
    from compliance_planner.gains_command import spring_bounds
    bounds = spring_bounds(grasp_from_dict(on_finger_file(),
                                           contact_resolver=contact_resolver(hand)), hand)
    assert all(out['springs'][s] <= bounds[s] * (1 + 1e-9) for s in bounds)
    # without the hand the same file is bad input, said clearly
    assert main(['plan', str(grasp_file)]) == EXIT_BAD_INPUT
    assert 'need a hand model' in capsys.readouterr().err
    assert main(['plan', str(grasp_file), '--hand', HAND]) == EXIT_BAD_INPUT


def test_every_grasp_subcommand_takes_a_hand(tmp_path, capsys, hand):
    """analyze, forward, scan and report read finger contacts as plan does: same as poses."""
    q_file = tmp_path / 'q.json'
    q_file.write_text(json.dumps(hand.q_by_name))
    on_finger, as_poses = on_finger_file(), on_finger_file()
    as_poses['contacts'] = []
    for c in on_finger['contacts']:
        c['stiffness'] = [200.0, 300.0, 500.0]  # for forward
        p, R = independent_pose(hand, c['finger'])
        as_poses['contacts'].append({'name': c['finger'], 'position': p.tolist(),
                                     'orientation': rotation_to_quaternion(R).tolist(),
                                     'stiffness': c['stiffness']})
    finger_file, pose_file = tmp_path / 'finger.yaml', tmp_path / 'poses.yaml'
    finger_file.write_text(yaml.safe_dump(on_finger))
    pose_file.write_text(yaml.safe_dump(as_poses))
    with_hand = ['--hand', HAND, '--joint-positions', str(q_file)]

    def run(*args):
        rc = main(list(args))
        return rc, capsys.readouterr()
    for extra in (['analyze', '--json'], ['forward', '--json'],
                  ['scan', '--json', '--point', '0.04', '0.0', '0.09', '0.05', '0.0', '0.08']):
        rc, got = run(extra[0], str(finger_file), *extra[1:], *with_hand)
        rc_poses, want = run(extra[0], str(pose_file), *extra[1:])
        assert rc == rc_poses, got.err
        a, b = json.loads(got.out), json.loads(want.out)
        assert a.keys() == b.keys()
        for key in a:
            if isinstance(a[key], list) and a[key] and isinstance(a[key][0], list):
                assert_allclose(a[key], b[key], rtol=1e-6, atol=1e-6, err_msg=key)
        if extra[0] == 'scan':
            assert [c['feasible'] for c in a['candidates']] == [
                c['feasible'] for c in b['candidates']]
        # without the hand the same file is bad input, naming the options
        rc, got = run(extra[0], str(finger_file), *extra[1:])
        assert rc == EXIT_BAD_INPUT and '--hand and --joint-positions' in got.err
        rc, got = run(extra[0], str(finger_file), *extra[1:], '--hand', HAND)
        assert rc == EXIT_BAD_INPUT and 'go together' in got.err
    png = tmp_path / 'r.png'
    rc, got = run('report', str(finger_file), '--out', str(png), *with_hand)
    assert rc == 0 and png.stat().st_size > 0, got.err
