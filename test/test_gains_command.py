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

"""``compliance-planner gains`` on the Allegro hand: JSON contract, limits, errors."""

import json
from pathlib import Path

from compliance_planner.cli import EXIT_BAD_INPUT, EXIT_OK, main
from compliance_planner.joint_gains import spring_directions, spring_upper_bounds
from compliance_planner.spatial import quaternion_to_rotation, rotation_exp, rotation_to_quaternion
import numpy as np
from numpy.testing import assert_allclose
import pytest
import yaml

load_hand = pytest.importorskip('compliance_planner.finger_kinematics').load_hand

ROOT = Path(__file__).resolve().parent.parent
HAND = str(ROOT / 'config' / 'allegro_right.yaml')
FINGER_KEYS = {'joints', 'fingertip_stiffness', 'joint_stiffness', 'joint_stiffness_diagonal',
               'fingertip_stiffness_from_diagonal', 'singular_values'}


@pytest.fixture(scope='module')
def hand():
    return load_hand(HAND)


def grasp_posture(hand):
    """Return joint name -> rad of a tip grasp (fingers half closed, thumb opposed)."""
    q = {}
    for f in hand.config.fingers:
        vals = [0.9, 0.6, 0.4, 0.4] if f.name == 'thumb' else [0.0, 0.6, 0.5, 0.4]
        q.update(dict(zip(f.joints, vals)))
    return q


def write_case(tmp_path, hand, *, desired=None, stiffness=None, fingers=('index', 'thumb'),
               force=None):
    """Write a grasp at the fingertips (normals toward their centroid) and its posture."""
    q = grasp_posture(hand)
    hand.update(hand.configuration(q))
    pts = {f: hand.tip_position(f) for f in fingers}
    c = np.mean(list(pts.values()), axis=0)
    contacts = []
    for f, p in pts.items():
        z = (c - p) / np.linalg.norm(c - p)
        x = np.cross(z, [0.0, 0.0, 1.0])
        x /= np.linalg.norm(x)
        R = np.column_stack([x, np.cross(z, x), z])
        entry = {'name': f, 'position': p.tolist(),
                 'orientation': rotation_to_quaternion(R).tolist()}
        if stiffness is not None:
            entry['stiffness'] = list(stiffness)
        if force is not None:
            entry['force'] = list(force)
        contacts.append(entry)
    g = {'compliance_center': {'position': c.tolist()}, 'contacts': contacts}
    if desired is not None:
        g['desired_stiffness'] = desired
        W = np.zeros((6, 6))
        W[:3, :3] = 1.0
        g['weights'] = W.tolist()
    grasp_file = tmp_path / 'grasp.yaml'
    grasp_file.write_text(yaml.safe_dump(g))
    q_file = tmp_path / 'q.json'
    q_file.write_text(json.dumps(q))
    return str(grasp_file), str(q_file), g


def run(capsys, *argv):
    rc = main(['gains', *argv])
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_fixed_springs_json_contract(tmp_path, capsys, hand):
    grasp_file, q_file, g = write_case(tmp_path, hand, stiffness=[150.0, 150.0, 300.0])
    rc, out, _ = run(capsys, grasp_file, '--hand', HAND, '--joint-positions', q_file, '--json')
    assert rc == EXIT_OK
    data = json.loads(out)
    assert set(data['fingers']) == {'index', 'thumb'}
    assert set(data['free_fingers']) == {'middle', 'ring'}
    hand.update(hand.configuration(grasp_posture(hand)))
    for c in g['contacts']:
        entry = data['fingers'][c['name']]
        assert FINGER_KEYS <= set(entry)
        R = quaternion_to_rotation(c['orientation'])
        # K_f = R diag(k) R^T, checked through its eigenvectors (the contact axes)
        K_f = np.array(entry['fingertip_stiffness'])
        for a, k in enumerate([150.0, 150.0, 300.0]):
            assert_allclose(K_f @ R[:, a], k * R[:, a], atol=1e-8)
        K = np.array(entry['joint_stiffness'])
        assert K.shape == (4, 4)
        assert_allclose(K, K.T, atol=1e-12)
        assert np.min(np.linalg.eigvalsh(K)) > -1e-12
        J = hand.contact_jacobian(c['name'], np.array(c['position']))
        # K_theta - J^T K_f J is the null-space term only: it leaves the tip still
        V0 = np.linalg.svd(J)[2][3:].T
        assert_allclose((K - J.T @ K_f @ J) @ V0, 0.05 * V0, atol=1e-9)
        d = np.array(entry['joint_stiffness_diagonal'])
        assert_allclose(d, np.diag(K))
        K_d = np.linalg.inv(J @ np.diag(1.0 / d) @ J.T)
        assert_allclose(np.array(entry['fingertip_stiffness_from_diagonal']), K_d, rtol=1e-6)
        assert_allclose(entry['singular_values'], np.linalg.svd(J, compute_uv=False))
        assert entry['redundant'] and entry['null_space_dimension'] == 1
    assert data['springs_source'] == 'contacts'


def test_a_soft_fingers_torsion_spring_reaches_the_joint_gains(tmp_path, capsys, hand):
    """
    soft_finger with k_tz: K_theta realises K_f and k_tz, w = dphi_n/dtheta (finite differences).

    w is the rotation of the tip link about the contact normal per radian of each joint,
    taken from Pinocchio's forward kinematics alone (no Jacobian). In the task coordinates
    ``[J; w^T]`` (the tip's displacement and its rotation about n) K_theta is exactly
    ``blockdiag(K_f, k_tz)``: a soft finger on four joints has no null space left. Before,
    the torsion spring was planned and dropped; then the null-space term of the point
    contact's V_0 (which turns the tip about n) stayed and stiffened the finger: 299, 421
    and 132 N/m for 100 planned, and 0.62 N*m/rad of torsion for 0.002.
    """
    from scipy.spatial.transform import Rotation
    k = [150.0, 150.0, 300.0]
    k_tz = 0.04
    grasp_file, q_file, g = write_case(tmp_path, hand, stiffness=k)
    rc, out, _ = run(capsys, grasp_file, '--hand', HAND, '--joint-positions', q_file, '--json')
    assert rc == EXIT_OK
    point = json.loads(out)['fingers']
    for c in g['contacts']:
        c['model'] = 'soft_finger'
        c['stiffness'] = k + [k_tz]
    soft_file = tmp_path / 'soft.yaml'
    soft_file.write_text(yaml.safe_dump(g))
    rc, out, err = run(capsys, str(soft_file), '--hand', HAND, '--joint-positions', q_file,
                       '--json')
    assert rc == EXIT_OK, err
    soft = json.loads(out)['fingers']
    q = grasp_posture(hand)
    h = 1e-6
    for c in g['contacts']:
        f = c['name']
        finger = hand.finger(f)
        n = quaternion_to_rotation(c['orientation'])[:, 2]
        hand.update(hand.configuration(q))
        R0 = hand.frame_placement(finger.tip_link).rotation
        w = []
        for j in finger.joints:
            hand.update(hand.configuration({**q, j: q[j] + h}))
            R1 = hand.frame_placement(finger.tip_link).rotation
            w.append(n @ Rotation.from_matrix(R1 @ R0.T).as_rotvec() / h)
        w = np.array(w)
        assert np.linalg.norm(w) > 0.5  # the tip turns about its normal: a real term
        hand.update(hand.configuration(q))
        J = hand.contact_jacobian(f, np.array(c['position']))
        task = np.vstack([J, w[None, :]])  # (4, 4): the finger's four constrained motions
        K = np.array(soft[f]['joint_stiffness'])
        T = np.linalg.inv(task)
        K_task = T.T @ K @ T
        K_f = np.array(soft[f]['fingertip_stiffness'])
        expected = np.zeros((4, 4))
        expected[:3, :3], expected[3, 3] = K_f, k_tz
        assert_allclose(K_task, expected, atol=1e-5 * np.abs(K_f).max())
        assert not soft[f]['redundant'] and soft[f]['null_space_dimension'] == 0
        assert point[f]['redundant'] and point[f]['null_space_dimension'] == 1
    hand.update(hand.configuration(q))


def test_planned_springs_respect_the_hand_limits(tmp_path, capsys, hand):
    # ask for far more than the joints allow: the plan is infeasible but stays within limits
    desired = np.zeros((6, 6))
    desired[:3, :3] = np.diag([5000.0, 5000.0, 5000.0])
    grasp_file, q_file, _ = write_case(tmp_path, hand, desired=desired.tolist(),
                                       fingers=('index', 'middle', 'thumb'))
    rc, out, _ = run(capsys, grasp_file, '--hand', HAND, '--joint-positions', q_file, '--json')
    data = json.loads(out)
    assert rc in (EXIT_OK, 1)
    assert {'feasible', 'springs', 'achieved_stiffness', 'B'} <= set(data)  # plan fields
    assert data['springs_source'] == 'plan'
    for name, entry in data['fingers'].items():
        k_max = hand.finger(name).joint_stiffness_max
        assert np.all(np.diag(entry['joint_stiffness']) <= k_max * (1 + 1e-9))
        assert entry['within_limits']
        for axis, u in entry['spring_upper_bounds'].items():
            assert data['springs'][f'{name}.{axis}'] <= u * (1 + 1e-9)
        assert any(data['springs'][f'{name}.{axis}'] >= 0.99 * u
                   for axis, u in entry['spring_upper_bounds'].items())  # bounds bind


def test_plan_within_reach_is_feasible(tmp_path, capsys, hand):
    desired = np.zeros((6, 6))
    desired[:3, :3] = np.diag([150.0, 100.0, 100.0])
    grasp_file, q_file, _ = write_case(tmp_path, hand, desired=desired.tolist(),
                                       fingers=('index', 'middle', 'ring', 'thumb'))
    rc, out, _ = run(capsys, grasp_file, '--hand', HAND, '--joint-positions', q_file, '--json')
    data = json.loads(out)
    assert rc == EXIT_OK and data['feasible']
    assert_allclose(np.array(data['achieved_stiffness'])[:3, :3], desired[:3, :3], atol=1e-4)


def test_weights_that_are_all_zero_are_a_warning(tmp_path, capsys, hand):
    """As plan says it: no element is asked for, so any springs meet it."""
    grasp_file, q_file, g = write_case(tmp_path, hand, desired=np.eye(6).tolist())
    g['weights'] = np.zeros((6, 6)).tolist()
    Path(grasp_file).write_text(yaml.safe_dump(g))
    _, _, err = run(capsys, grasp_file, '--hand', HAND, '--joint-positions', q_file)
    assert f'compliance-planner: warning: {grasp_file}: weights: every weight is 0' in err


def test_text_output(tmp_path, capsys, hand):
    grasp_file, q_file, _ = write_case(tmp_path, hand, stiffness=[150.0, 150.0, 300.0],
                                       force=[0.0, 0.0, 1.0])
    rc, out, _ = run(capsys, grasp_file, '--hand', HAND, '--joint-positions', q_file)
    assert rc == EXIT_OK
    assert 'index: redundant' in out and 'middle: no contact' in out


@pytest.mark.parametrize('case, message', [
    ('unknown_finger', 'no finger of that name'),
    ('missing_joint', 'joint_15.0'),
    ('bad_hand', 'joint_99.0'),
    ('no_springs', 'stiffness'),
])
def test_bad_input_exits_2(tmp_path, capsys, hand, case, message):
    grasp_file, q_file, g = write_case(tmp_path, hand, stiffness=[150.0, 150.0, 300.0])
    hand_file = HAND
    if case == 'unknown_finger':
        g['contacts'][0]['name'] = 'pinky'
        Path(grasp_file).write_text(yaml.safe_dump(g))
    elif case == 'missing_joint':
        q = json.loads(Path(q_file).read_text())
        del q['joint_15.0']
        Path(q_file).write_text(json.dumps(q))
    elif case == 'bad_hand':
        cfg = yaml.safe_load(Path(HAND).read_text())
        cfg['compliance_planner']['ros__parameters']['hand']['index']['joints'][3] = 'joint_99.0'
        cfg['compliance_planner']['ros__parameters']['hand']['urdf_path'] = str(
            load_hand(HAND).config.urdf_path)
        hand_file = str(tmp_path / 'hand.yaml')
        Path(hand_file).write_text(yaml.safe_dump(cfg))
    elif case == 'no_springs':
        for c in g['contacts']:
            del c['stiffness']
        Path(grasp_file).write_text(yaml.safe_dump(g))
    rc, _, err = run(capsys, grasp_file, '--hand', hand_file, '--joint-positions', q_file)
    assert rc == EXIT_BAD_INPUT
    assert message in err
    # which of the three files: the hand's or the joint positions' (the grasp file's own
    # errors name their field in it)
    named = {'missing_joint': q_file, 'bad_hand': hand_file}.get(case)
    if named is not None:
        assert err.startswith(f'compliance-planner: error: {named}: '), err


def test_bundled_allegro_example_runs_as_the_readme_says(capsys):
    # README and docs/hands.md: the one `gains` example a new user can run as written
    ex = ROOT / 'config' / 'examples' / 'allegro'
    rc, out, err = run(capsys, str(ex / 'tip_grasp.yaml'), '--hand', HAND,
                       '--joint-positions', str(ex / 'tip_grasp_q.yaml'), '--json')
    assert rc == EXIT_OK, err
    data = json.loads(out)
    assert data['feasible'] and data['springs_source'] == 'plan'
    assert set(data['fingers']) == {'index', 'middle', 'ring', 'thumb'}
    assert all(entry['within_limits'] for entry in data['fingers'].values())
    assert_allclose(np.array(data['achieved_stiffness'])[:3, :3], 300.0 * np.eye(3), atol=1e-6)
    # the contacts sit at the tip links' origins at that posture (how the file was made)
    hand = load_hand(HAND)
    q = yaml.safe_load((ex / 'tip_grasp_q.yaml').read_text())
    hand.update(hand.configuration(q))
    g = yaml.safe_load((ex / 'tip_grasp.yaml').read_text())
    for c in g['contacts']:
        assert_allclose(c['position'], hand.tip_position(c['name']), atol=1e-6)


def test_fixed_springs_beyond_the_joint_limits_exit_1_naming_the_finger(
        tmp_path, capsys, hand):
    grasp_file, q_file, _ = write_case(tmp_path, hand, stiffness=[5000.0, 5000.0, 5000.0])
    rc, out, err = run(capsys, grasp_file, '--hand', HAND, '--joint-positions', q_file,
                       '--json')
    data = json.loads(out)  # still printed in full
    assert not data['fingers']['index']['within_limits']
    assert rc == 1
    assert 'joint stiffness of index exceeds limits.index.joint_stiffness_max' in err
    # within the limits: 0, and nothing on stderr
    grasp_file, q_file, _ = write_case(tmp_path, hand, stiffness=[50.0, 50.0, 50.0])
    rc, _, err = run(capsys, grasp_file, '--hand', HAND, '--joint-positions', q_file)
    assert rc == EXIT_OK and not err


def _hand_file(tmp_path, edit) -> str:
    cfg = yaml.safe_load(Path(HAND).read_text())
    params = cfg['compliance_planner']['ros__parameters']
    params['hand']['urdf_path'] = str(load_hand(HAND).config.urdf_path)
    edit(params)
    path = tmp_path / 'hand.yaml'
    path.write_text(yaml.safe_dump(cfg))
    return str(path)


def test_hand_file_is_checked_as_the_node_checks_it(tmp_path, capsys, hand):
    grasp_file, q_file, _ = write_case(tmp_path, hand, stiffness=[150.0, 150.0, 300.0])

    def deflection(p):  # the node rejects it (range (0, 1] m) at start
        p['limits']['max_deflection'] = 5.0

    def springs(p):
        p['planner']['spring_min'] = 3000.0

    for edit, words in ((deflection, ('limits.max_deflection', 'must be <= 1', 'got 5')),
                        (springs, ('planner.spring_min', 'must be <= planner.spring_max'))):
        hand_file = _hand_file(tmp_path, edit)
        rc, _, err = run(capsys, grasp_file, '--hand', hand_file, '--joint-positions', q_file)
        assert rc == EXIT_BAD_INPUT, err
        assert hand_file in err and all(w in err for w in words), err


def test_misspelt_hand_parameter_is_warned_about(tmp_path, capsys, hand):
    grasp_file, q_file, _ = write_case(tmp_path, hand, stiffness=[150.0, 150.0, 300.0])

    def typo(p):
        p['gains']['null_space_stifness'] = p['gains'].pop('null_space_stiffness')

    hand_file = _hand_file(tmp_path, typo)
    rc, _, err = run(capsys, grasp_file, '--hand', hand_file, '--joint-positions', q_file)
    assert rc == EXIT_OK
    assert ('unknown parameters, ignored (their defaults are used): '
            "'gains.null_space_stifness' (did you mean 'gains.null_space_stiffness'?)") in err

    def required_typo(p):  # a required name misspelt: reported missing, and the typo named
        p['limits']['index']['joint_stiffnes_max'] = p['limits']['index'].pop(
            'joint_stiffness_max')

    hand_file = _hand_file(tmp_path, required_typo)
    rc, _, err = run(capsys, grasp_file, '--hand', hand_file, '--joint-positions', q_file)
    assert rc == EXIT_BAD_INPUT
    warning, error = err.splitlines()[:2]
    assert "'limits.index.joint_stiffnes_max' (did you mean " in warning
    assert "'limits.index.joint_stiffness_max' is required" in error


def test_allegro_limits_leave_room_for_150_n_per_m(hand, rng):
    # ordinary postures: the middle 60 % of every joint's range; any contact orientation
    m = hand._model
    lo, hi = m.lowerPositionLimit, m.upperPositionLimit
    cfg = hand.config
    for _ in range(100):
        hand.update(lo + (hi - lo) * (0.2 + 0.6 * rng.random(hand.nq)))
        R = rotation_exp(rng.normal(size=3) * 2.0)
        for name in hand.finger_names:
            J = hand.contact_jacobian(name)
            u = spring_upper_bounds(
                J, spring_directions(R), joint_stiffness_max=hand.finger(name).joint_stiffness_max,
                joint_torque_max=hand.joint_torque_max(name), max_deflection=cfg.max_deflection,
                fingertip_stiffness_max=cfg.fingertip_stiffness_max,
                reserved_stiffness=np.full(4, cfg.null_space_stiffness))
            assert np.all(u >= 150.0), (name, u)


def test_joint_positions_in_degrees_are_warned_about(tmp_path, capsys, hand):
    grasp_file, q_file, _ = write_case(tmp_path, hand, stiffness=[150.0, 150.0, 300.0])
    q = json.loads(Path(q_file).read_text())
    q['joint_15.0'] = 40.0  # degrees (or a typo): far beyond its range
    Path(q_file).write_text(json.dumps(q))
    _, _, err = run(capsys, grasp_file, '--hand', HAND, '--joint-positions', q_file)
    assert (f'compliance-planner: warning: {q_file}: joint_15.0 = 40 rad is outside its URDF '
            'range') in err
    assert err.count('outside its URDF range') == 1  # the other joints are in range


def test_fixed_springs_beyond_the_torque_limits_exit_1_naming_the_finger(
        tmp_path, capsys, hand):
    """Within the joint stiffness limits but not the torque limits (audit): exit 1, said."""
    hand_file = _hand_file(tmp_path, lambda p: p['limits'].update(
        {'index': {**p['limits']['index'], 'joint_torque_max': [0.02] * 4}}))
    grasp_file, q_file, _ = write_case(tmp_path, hand, stiffness=[100.0, 100.0, 100.0])
    rc, out, err = run(capsys, grasp_file, '--hand', hand_file, '--joint-positions', q_file,
                       '--json')
    data = json.loads(out)
    index = data['fingers']['index']
    assert index['within_stiffness_limits'] and not index['within_torque_limits']
    assert not index['within_limits'] and data['fingers']['thumb']['within_limits']
    assert rc == 1
    assert 'springs of index need more joint torque than limits.index.joint_torque_max' in err


def test_spring_torque_is_the_largest_over_the_deflection_box(tmp_path, hand):
    """sum_a k_a |J^T d_a| delta is the largest |J^T K_f dx| over the box's corners."""
    from compliance_planner.gains_command import _contact_kinematics, spring_torque
    from compliance_planner.grasp_file import grasp_from_dict
    import itertools
    g = grasp_from_dict(write_case(tmp_path, hand)[2])
    rng = np.random.default_rng(8)
    for ck in _contact_kinematics(g, hand):
        k = rng.uniform(10.0, 500.0, size=3)
        K_f = ck.D @ np.diag(k) @ ck.D.T
        corners = [0.01 * (ck.D @ np.array(signs))
                   for signs in itertools.product((-1.0, 1.0), repeat=3)]
        brute = np.max([np.abs(ck.J.T @ K_f @ dx) for dx in corners], axis=0)
        assert_allclose(spring_torque(ck, k, 0.01), brute, rtol=1e-12)


def test_planned_springs_keep_the_torque_limits(tmp_path, capsys, hand):
    """A plan within the spring bounds is within the torque limits too (the rule's promise)."""
    grasp_file, q_file, _ = write_case(tmp_path, hand, desired=(np.eye(6) * 5000.0).tolist())
    rc, out, _ = run(capsys, grasp_file, '--hand', HAND, '--joint-positions', q_file, '--json')
    data = json.loads(out)
    assert all(f['within_torque_limits'] and f['within_stiffness_limits']
               for f in data['fingers'].values()), data['fingers']
    assert data['realizable'] and not any(f['rigid_directions'] for f in data['fingers'].values())


def test_a_two_joint_finger_makes_the_plan_not_realizable(tmp_path, capsys):
    """Springs on a finger that cannot move across its plane (audit): exit 1, named."""
    from test_finger_kinematics import FINGER3_URDF
    urdf = tmp_path / 'finger.urdf'
    urdf.write_text(FINGER3_URDF)
    # the two pitch joints only: the tip moves in the plane normal to their common axis
    params = {'hand': {'urdf_path': str(urdf), 'base_frame': 'l0', 'fingers': ['f'],
                       'f': {'joints': ['pitch1', 'pitch2'], 'tip_link': 'tip'}},
              'limits': {'f': {'joint_stiffness_max': [5.0, 5.0]}}}
    hand_file = tmp_path / 'hand.yaml'
    hand_file.write_text(yaml.safe_dump({'compliance_planner': {'ros__parameters': params}}))
    q_file = tmp_path / 'q.json'
    q_file.write_text(json.dumps({'pitch1': 0.4, 'pitch2': 0.7}))
    grasp = {'compliance_center': {'position': [0.0, 0.0, 0.05]},
             'contacts': [{'finger': 'f', 'link_offset': [0.0, 0.0, 0.0],
                           'normal': [-1.0, 0.0, 0.0]}],
             'desired_stiffness': (np.eye(6) * 10.0).tolist(),
             'weights': np.diag([1.0, 0, 1.0, 0, 0, 0]).tolist()}
    grasp_file = tmp_path / 'grasp.yaml'
    grasp_file.write_text(yaml.safe_dump(grasp))
    args = [str(grasp_file), '--hand', str(hand_file), '--joint-positions', str(q_file)]
    for command in ('gains', 'plan'):
        rc = main([command, *args, '--json'])
        out = capsys.readouterr()
        data = json.loads(out.out)
        assert rc == 1, out.err
        assert data['realizable'] is False
        dirs = (data['fingers']['f']['rigid_directions'] if command == 'gains'
                else data['rigid_directions']['f'])
        assert len(dirs) == 1
        # the pitch axis (y of l0, the base frame here)
        assert_allclose(np.abs(dirs[0]), [0.0, 1.0, 0.0], atol=1e-9)
        assert 'f cannot move its contact point along' in out.err
        assert 'it has 2 joints' in out.err and 'not realizable' in out.err


def test_joint_positions_of_other_joints_are_ignored_with_a_warning(tmp_path, capsys, hand):
    """A Q file dumped from a whole robot: extra names are ignored, as the node ignores them."""
    grasp_file, q_file, _ = write_case(tmp_path, hand, stiffness=[50.0, 50.0, 50.0])
    q = json.loads(Path(q_file).read_text())
    rc_clean, out_clean, _ = run(capsys, grasp_file, '--hand', HAND, '--joint-positions', q_file,
                                 '--json')
    Path(q_file).write_text(json.dumps({**q, 'wrist_x': 0.2, 'joint_1.0 ': 0.3}))
    rc, out, err = run(capsys, grasp_file, '--hand', HAND, '--joint-positions', q_file,
                       '--json')
    assert rc == rc_clean == EXIT_OK
    assert json.loads(out) == json.loads(out_clean)  # the same gains
    assert ("not joints of the hand, ignored: 'wrist_x', 'joint_1.0 ' (did you mean "
            "'joint_1.0'?)") in err


def test_a_hand_file_keyed_for_a_namespaced_node_is_read(tmp_path, capsys, hand):
    """/right_hand/compliance_planner: as the node in that namespace reads it: the same gains."""
    grasp_file, q_file, _ = write_case(tmp_path, hand, stiffness=[50.0, 50.0, 50.0])
    rc, out, _ = run(capsys, grasp_file, '--hand', HAND, '--joint-positions', q_file, '--json')
    spaced = tmp_path / 'spaced.yaml'
    text = Path(HAND).read_text().replace('\ncompliance_planner:\n',
                                          '\n/right_hand/compliance_planner:\n')
    spaced.write_text(text)
    rc2, out2, err = run(capsys, grasp_file, '--hand', str(spaced), '--joint-positions', q_file,
                         '--json')
    assert rc2 == rc == EXIT_OK, err
    assert json.loads(out2) == json.loads(out)


def test_contacts_away_from_their_fingers_are_warned(tmp_path, capsys):
    """
    The tip grasp at an open posture: each contact 0.1-0.17 m from its fingertip, warned.

    gains printed joint gains for it without a word, as if the contacts were on the fingers.
    """
    grasp = ROOT / 'config' / 'examples' / 'allegro' / 'tip_grasp.yaml'
    posture = ROOT / 'config' / 'examples' / 'allegro' / 'tip_grasp_q.yaml'
    assert main(['gains', str(grasp), '--hand', HAND, '--joint-positions', str(posture)]) == 0
    assert 'not on the finger' not in capsys.readouterr().err
    names = load_hand(HAND).joint_names
    open_q = tmp_path / 'open.yaml'
    open_q.write_text(yaml.safe_dump(dict.fromkeys(names, 0.0)))
    main(['gains', str(grasp), '--hand', HAND, '--joint-positions', str(open_q)])
    err = capsys.readouterr().err
    model = load_hand(HAND)
    model.update(model.configuration(dict.fromkeys(names, 0.0)))
    contacts = yaml.safe_load(grasp.read_text())['contacts']
    for i, c in enumerate(contacts):
        last = model.frame_placement(model.finger(c['name']).joints[-1]).position
        d = np.linalg.norm(np.asarray(c['position']) - last)
        assert d > 0.07
        assert (f"contacts[{i}] ({c['name']!r}) is {d:.3g} m from the last joint of finger "
                f"{c['name']!r} at these joint positions") in err, err
    assert err.count('not on the finger') == len(contacts)


def test_a_planar_grasp_with_a_hand_gets_its_error_and_no_reach_warning(tmp_path, capsys):
    """The reach check measured a planar contact at z = 0 before the real error."""
    path = tmp_path / 'planar.yaml'
    path.write_text(yaml.safe_dump({
        'space': 'planar', 'compliance_center': {'position': [0.0, 0.0]},
        'contacts': [{'name': 'index', 'position': [0.08, 0.05], 'orientation': 0.0,
                      'stiffness': [100.0, 100.0]}]}))
    posture = ROOT / 'config' / 'examples' / 'allegro' / 'tip_grasp_q.yaml'
    assert main(['gains', str(path), '--hand', HAND, '--joint-positions', str(posture)]) == (
        EXIT_BAD_INPUT)
    err = capsys.readouterr().err
    assert 'joint gains need a spatial grasp' in err and 'not on the finger' not in err, err


def test_a_stretched_finger_with_a_threshold_of_zero_is_reported_not_a_traceback(
        tmp_path, capsys, hand):
    """
    gains.singular_value_min = 0 (the schema allows [0, 1]) and the index straight (s = 0).

    This printed numpy's LinAlgError traceback: the exactly lost directions were inverted.
    They are lost whatever the threshold, so the answer is the default threshold's: rigid
    along them, not realizable (exit 1, said on stderr).
    """
    grasp_file = tmp_path / 'grasp.yaml'
    grasp_file.write_text(yaml.safe_dump({
        'compliance_center': {'position': [0.08, 0.0, 0.1]},
        'contacts': [{'finger': 'index', 'link_offset': [0.0, 0.0, 0.0267],
                      'normal': [1.0, 0.0, 0.0], 'stiffness': [100.0, 100.0, 100.0]}]}))
    q_file = tmp_path / 'q.json'
    q_file.write_text(json.dumps({j: 0.0 for f in hand.config.fingers for j in f.joints}))
    answers = []
    for svmin in (0.0, 0.005):
        hand_file = _hand_file(tmp_path, lambda p: p['gains'].update(singular_value_min=svmin))
        rc, out, err = run(capsys, str(grasp_file), '--hand', hand_file, '--joint-positions',
                           str(q_file), '--json')
        assert rc == 1, err
        assert 'index cannot move its contact point' in err
        answers.append(json.loads(out)['fingers']['index'])
    assert answers[0]['lost_directions'] == answers[1]['lost_directions']
    assert_allclose(answers[0]['fingertip_stiffness_from_diagonal'],
                    answers[1]['fingertip_stiffness_from_diagonal'], rtol=1e-12, atol=0.0)


PRESET_LEFT = str(ROOT / 'config' / 'presets' / 'allegro_left.yaml')
RIGHT_URDF = 'example-robot-data:robots/allegro_hand_description/urdf/allegro_right_hand.urdf'
LEFT_URDF = 'example-robot-data:robots/allegro_hand_description/urdf/allegro_left_hand.urdf'


def _left_hand_file(tmp_path):
    """Write the right-hand file with the left URDF and centre: the left preset over it."""
    text = Path(HAND).read_text()
    right_centre = 'position: [0.079, 0.002, 0.068]'
    assert text.count(RIGHT_URDF) == 1 and text.count(right_centre) == 1
    tree = yaml.safe_load(Path(PRESET_LEFT).read_text())['compliance_planner']
    centre = tree['ros__parameters']['planner']['compliance_frame']['position']
    assert tree == {'ros__parameters': {'hand': {'urdf_path': LEFT_URDF}, 'planner': {
        'compliance_frame': {'position': centre}}}}  # the URDF and the centre alone
    path = tmp_path / 'left.yaml'
    path.write_text(text.replace(RIGHT_URDF, LEFT_URDF).replace(
        right_centre, f'position: {centre}'))
    return path


def _finger_case(tmp_path, hand):
    """Write a grasp on the fingers (link offsets, normals): where it is depends on the hand."""
    q_file = tmp_path / 'q.json'
    q_file.write_text(json.dumps(grasp_posture(hand)))
    W = np.zeros((6, 6))
    W[:3, :3] = 1.0
    grasp = {'compliance_center': {'position': [0.08, 0.0, 0.07]},
             'contacts': [{'finger': f, 'link_offset': [0.0084853, 0.0, 0.0084853],
                           'normal': [0.7071068, 0.0, 0.7071068]}
                          for f in ('index', 'middle', 'thumb')],
             'desired_stiffness': (np.eye(6) * 40.0).tolist(), 'weights': W.tolist()}
    grasp_file = tmp_path / 'grasp.yaml'
    grasp_file.write_text(yaml.safe_dump(grasp))
    return str(grasp_file), str(q_file)


@pytest.mark.parametrize('command', ['gains', 'plan'])
def test_hand_files_given_twice_are_layered_in_order(tmp_path, capsys, command):
    """
    ``--hand config/allegro_right.yaml --hand config/presets/allegro_left.yaml``: the left hand.

    Layered as the node layers its --params-file (the preset's URDF over the right-hand
    file). Before, the last --hand alone was read: the preset, without a base_frame (exit 2).
    """
    left_file = _left_hand_file(tmp_path)
    grasp_file, q_file = _finger_case(tmp_path, load_hand(left_file))
    tail = ['--joint-positions', q_file, '--json']
    rc, out = main([command, grasp_file, '--hand', str(left_file), *tail]), capsys.readouterr()
    assert rc == EXIT_OK, out.err
    expected = json.loads(out.out)
    rc, out = main([command, grasp_file, '--hand', HAND, '--hand', PRESET_LEFT, *tail]), \
        capsys.readouterr()
    assert rc == EXIT_OK, out.err
    assert json.loads(out.out) == expected
    rc, out = main([command, grasp_file, '--hand', HAND, *tail]), capsys.readouterr()
    assert json.loads(out.out) != expected  # the right hand's: the preset did apply


def _two_hand_file(tmp_path, spaced):
    """``/**:`` with the right-hand file, then ``<ns>/compliance_planner:`` URDF overrides."""
    text = Path(HAND).read_text()
    assert text.count('\ncompliance_planner:\n') == 1
    text = text.replace('\ncompliance_planner:\n', '\n/**:\n')
    for ns, urdf in spaced.items():
        text += (f'{ns}/compliance_planner:\n  ros__parameters:\n    hand:\n'
                 f'      urdf_path: "{urdf}"\n')
    path = tmp_path / 'two_hands.yaml'
    path.write_text(text)
    return path


@pytest.mark.parametrize('command', ['gains', 'plan'])
def test_a_two_hand_file_is_read_for_the_node_named(tmp_path, capsys, command):
    """
    Keys for /left_hand and /right_hand: ``--node-name`` picks one; without it, an error says so.

    Before, there was no way to choose (no ``--node-name``): '2 namespaced keys ... keep one'.
    """
    left_file = _left_hand_file(tmp_path)
    grasp_file, q_file = _finger_case(tmp_path, load_hand(left_file))
    tail = ['--joint-positions', q_file, '--json']
    expected = {}
    for side, path in (('left', left_file), ('right', HAND)):
        assert main([command, grasp_file, '--hand', str(path), *tail]) == EXIT_OK
        expected[side] = json.loads(capsys.readouterr().out)
    assert expected['left'] != expected['right']
    both = _two_hand_file(tmp_path, {'/left_hand': LEFT_URDF, '/right_hand': RIGHT_URDF})
    for side in ('left', 'right'):
        rc = main([command, grasp_file, '--hand', str(both), *tail,
                   '--node-name', f'{side}_hand/compliance_planner'])
        out = capsys.readouterr()
        assert rc == EXIT_OK, out.err
        assert json.loads(out.out) == expected[side], side
    assert main([command, grasp_file, '--hand', str(both), *tail]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert '--node-name left_hand/compliance_planner' in err and str(both) in err


def test_a_wildcard_file_with_one_hands_key_says_which_node_it_read(tmp_path, capsys):
    """
    ``/**:`` and ``/left_hand/compliance_planner:``: the left node's values, with a warning.

    The right node reads ``/**`` alone (``--node-name right_hand/compliance_planner``); before,
    nothing said that the left hand's key was read, nor how to read the other.
    """
    left_file = _left_hand_file(tmp_path)
    grasp_file, q_file, _ = write_case(tmp_path, load_hand(left_file),
                                       stiffness=[50.0, 50.0, 50.0])
    tail = ['--joint-positions', q_file, '--json']
    expected = {}
    for side, path in (('left', left_file), ('right', HAND)):
        expected[side] = json.loads(run(capsys, grasp_file, '--hand', str(path), *tail)[1])
    assert expected['left'] != expected['right']
    wild = _two_hand_file(tmp_path, {'/left_hand': LEFT_URDF})
    rc, out, err = run(capsys, grasp_file, '--hand', str(wild), *tail)
    assert rc == EXIT_OK and json.loads(out) == expected['left']
    assert "read '/**' and '/left_hand/compliance_planner'" in err and '--node-name' in err
    rc, out, err = run(capsys, grasp_file, '--hand', str(wild), *tail,
                       '--node-name', 'right_hand/compliance_planner')
    assert rc == EXIT_OK and json.loads(out) == expected['right']
    assert "read '/**'" not in err


@pytest.mark.parametrize('command', ['gains', 'plan'])
def test_the_two_keys_in_layered_files_say_which_node_was_read(tmp_path, capsys, command):
    """
    ``--hand A --hand B``, ``/**:`` in A and ``/left_hand/compliance_planner:`` in B.

    The left node's values, as with the two keys in one file, and the same warning, naming
    each key's file. Before, the layered files gave the left hand's gains without a word.
    """
    left_file = _left_hand_file(tmp_path)
    grasp_file, q_file = _finger_case(tmp_path, load_hand(left_file))
    tail = ['--joint-positions', q_file, '--json']
    assert main([command, grasp_file, '--hand', str(left_file), *tail]) == EXIT_OK
    expected = json.loads(capsys.readouterr().out)
    star = _two_hand_file(tmp_path, {})
    left_key = tmp_path / 'left_key.yaml'
    left_key.write_text(f'/left_hand/compliance_planner:\n  ros__parameters:\n    hand:\n'
                        f'      urdf_path: "{LEFT_URDF}"\n')
    rc = main([command, grasp_file, '--hand', str(star), '--hand', str(left_key), *tail])
    out = capsys.readouterr()
    assert rc == EXIT_OK, out.err
    assert json.loads(out.out) == expected
    assert (f"read '/**' ({star}) and '/left_hand/compliance_planner' ({left_key}), the keys "
            'of the node /left_hand/compliance_planner') in out.err, out.err
    assert '--node-name NAMESPACE/compliance_planner' in out.err
    rc = main([command, grasp_file, '--hand', str(star), *tail])  # /** alone: no warning
    assert rc == EXIT_OK and 'the keys of the node' not in capsys.readouterr().err


# --- the limit checks at the limit (a mutation audit of the output side) -------------------

def _index_kinematics(hand, g):
    """Return (J, R) of the index contact of a write_case grasp, the hand at its posture."""
    hand.update(hand.configuration(grasp_posture(hand)))
    c = next(c for c in g['contacts'] if c['name'] == 'index')
    return (hand.contact_jacobian('index', np.array(c['position'])),
            quaternion_to_rotation(c['orientation']))


@pytest.mark.parametrize('ratio', [1.05, 0.95])
def test_joint_stiffness_just_beyond_its_limit_is_beyond_it(tmp_path, capsys, hand, ratio):
    """
    A joint stiffness at 1.05 (0.95) times limits.index.joint_stiffness_max is (not) beyond.

    Isotropic springs k: K_theta = k J^T J + 0.05 V0 V0^T (V0 the null space), so k is chosen
    for its largest diagonal entry to be that ratio of the limit.
    """
    _, _, g = write_case(tmp_path, hand, stiffness=[1.0, 1.0, 1.0])
    J, _ = _index_kinematics(hand, g)
    V0 = np.linalg.svd(J)[2][3:].T
    a, b = np.diag(J.T @ J), 0.05 * np.sum(V0 ** 2, axis=1)
    limit = 10.0  # config/allegro_right.yaml, limits.index.joint_stiffness_max
    k = float(np.min((ratio * limit - b) / a))  # the largest diagonal entry: ratio x limit
    grasp_file, q_file, _ = write_case(tmp_path, hand, stiffness=[k, k, k])
    rc, out, err = run(capsys, grasp_file, '--hand', HAND, '--joint-positions', q_file,
                       '--json')
    index = json.loads(out)['fingers']['index']
    assert_allclose(np.max(np.diag(np.array(index['joint_stiffness']))), ratio * limit,
                    rtol=1e-9)
    assert index['within_stiffness_limits'] is (ratio < 1.0)
    assert ('joint stiffness of index exceeds' in err) is (ratio > 1.0)
    if ratio > 1.0:
        assert rc == 1


@pytest.mark.parametrize('ratio', [1.05, 0.95])
@pytest.mark.parametrize('force', [None, [0.0, 0.0, 1.5]])
@pytest.mark.parametrize('joint', range(4))
def test_joint_torque_just_beyond_its_limit_is_beyond_it(tmp_path, capsys, hand, ratio, force,
                                                         joint):
    """
    A joint torque at 1.05 (0.95) times limits.index.joint_torque_max is (not) beyond.

    The torque: its largest over the deflection box, by brute force over the box's corners,
    plus the contact force's |J^T f| (the force given in the contact frame); the other
    joints' limits far above theirs.
    """
    import itertools
    k = 100.0
    _, _, g = write_case(tmp_path, hand, stiffness=[k, k, k], force=force)
    J, R = _index_kinematics(hand, g)
    delta = hand.config.max_deflection
    corners = [delta * (R @ np.array(s)) for s in itertools.product((-1.0, 1.0), repeat=3)]
    tau = np.max([np.abs(J.T @ (k * dx)) for dx in corners], axis=0)
    if force is not None:
        tau = tau + np.abs(J.T @ (R @ np.array(force)))  # the force in the base frame
    limit = 10.0 * tau
    limit[joint] = tau[joint] / ratio
    hand_file = _hand_file(tmp_path, lambda p: p['limits'].update(
        {'index': {**p['limits']['index'], 'joint_torque_max': limit.tolist()}}))
    grasp_file, q_file, _ = write_case(tmp_path, hand, stiffness=[k, k, k], force=force)
    rc, out, err = run(capsys, grasp_file, '--hand', hand_file, '--joint-positions', q_file,
                       '--json')
    index = json.loads(out)['fingers']['index']
    assert index['within_torque_limits'] is (ratio < 1.0)
    assert ('springs of index need more joint torque' in err) is (ratio > 1.0)


def test_planned_springs_keep_the_torque_limits_with_a_contact_force(tmp_path, capsys, hand):
    """The bound rule leaves room for the preload: a saturated plan stays within the limits."""
    grasp_file, q_file, _ = write_case(tmp_path, hand, desired=(np.eye(6) * 5000.0).tolist(),
                                       force=[0.0, 0.0, 3.0])
    rc, out, _ = run(capsys, grasp_file, '--hand', HAND, '--joint-positions', q_file, '--json')
    data = json.loads(out)
    for name, f in data['fingers'].items():
        assert f['within_torque_limits'], name
        assert max(f['spring_upper_bounds'].values()) < 5000.0  # the bounds were in force


def test_fingers_without_contact_get_the_free_space_gains(tmp_path, capsys, hand):
    grasp_file, q_file, _ = write_case(tmp_path, hand, stiffness=[100.0, 100.0, 100.0])
    rc, out, _ = run(capsys, grasp_file, '--hand', HAND, '--joint-positions', q_file, '--json')
    free = json.loads(out)['free_fingers']
    cfg = yaml.safe_load(Path(HAND).read_text())['compliance_planner']['ros__parameters']
    want = cfg['gains']['free_space_joint_stiffness']
    assert want != cfg['gains']['null_space_stiffness']
    for f in ('middle', 'ring'):
        assert free[f]['joint_stiffness_diagonal'] == [want] * 4
        assert free[f]['joints'] == cfg['hand'][f]['joints']


def test_a_joint_position_that_is_not_a_number_is_refused(tmp_path):
    from compliance_planner.errors import InputError
    from compliance_planner.gains_command import load_joint_positions
    path = tmp_path / 'q.yaml'
    for bad in ('true', '"0.5"', '[0.5]'):
        path.write_text(f'joint_0.0: {bad}\n')
        with pytest.raises(InputError, match='expected joint name: radians'):
            load_joint_positions(path)
    path.write_text('joint_0.0: 1\n')
    assert load_joint_positions(path) == {'joint_0.0': 1.0}


def test_an_infeasible_plan_exits_1_and_still_prints_the_nearest_plans_gains(
        tmp_path, capsys, hand):
    """docs/hands.md: exit 1 for an infeasible plan, the gains of the nearest plan printed."""
    desired = np.zeros((6, 6))
    desired[:3, :3] = np.diag([-150.0, 100.0, 100.0])  # x_x < 0: no springs >= 0 give it
    grasp_file, q_file, _ = write_case(tmp_path, hand, desired=desired.tolist())
    rc, out, _ = run(capsys, grasp_file, '--hand', HAND, '--joint-positions', q_file, '--json')
    data = json.loads(out)
    assert rc == 1  # README: 1 infeasible
    assert data['feasible'] is False and 'x_x' in [c['element'] for c in data['culprits']]
    assert set(data['fingers']) == {'index', 'thumb'} and data['springs_source'] == 'plan'
    rc, out, _ = run(capsys, grasp_file, '--hand', HAND, '--joint-positions', q_file)
    assert rc == 1  # README: 1 infeasible
    assert out.startswith('feasible: no (nearest plan below)') and '\nindex: ' in out


def test_gains_json_is_strict_json_with_an_unbounded_torsion_spring(tmp_path, capsys, hand):
    """A soft finger's tz has no bound from the limits (inf): JSON null, never Infinity."""
    grasp_file, q_file, g = write_case(tmp_path, hand)
    for c in g['contacts']:
        c['model'] = 'soft_finger'
        c['stiffness'] = [150.0, 150.0, 300.0, 0.04]
    Path(grasp_file).write_text(yaml.safe_dump(g))
    rc, out, err = run(capsys, grasp_file, '--hand', HAND, '--joint-positions', q_file,
                       '--json')
    assert rc == EXIT_OK, err

    def refuse(name):
        raise AssertionError(f'{name} in the JSON output')
    data = json.loads(out, parse_constant=refuse)
    for f in ('index', 'thumb'):
        bounds = data['fingers'][f]['spring_upper_bounds']
        assert set(bounds) == {'x', 'y', 'z', 'tz'}
        assert bounds['tz'] is None
        assert all(isinstance(bounds[a], float) and bounds[a] > 0.0 for a in 'xyz')


def test_fingertip_stiffness_error_is_the_relative_frobenius_distance(tmp_path, capsys, hand):
    """docs/hands.md: ||K_diag - P K_f P||_F / ||K_f||_F, a fraction (P = I: not singular)."""
    grasp_file, q_file, _ = write_case(tmp_path, hand, stiffness=[150.0, 150.0, 300.0])
    rc, out, _ = run(capsys, grasp_file, '--hand', HAND, '--joint-positions', q_file, '--json')
    assert rc == 0
    for f, entry in json.loads(out)['fingers'].items():
        assert not entry['near_singular'] and entry['lost_directions'] == []
        K_f = np.array(entry['fingertip_stiffness'])
        K_d = np.array(entry['fingertip_stiffness_from_diagonal'])
        expected = np.linalg.norm(K_d - K_f) / np.linalg.norm(K_f)
        assert entry['fingertip_stiffness_error'] == pytest.approx(expected, rel=1e-6)


def test_diagonal_gains_beyond_the_limit_are_clipped_to_it(tmp_path, capsys, hand):
    """docs/hands.md: joint_stiffness_diagonal = clip(diag(K_theta), 0, K_max)."""
    grasp_file, q_file, _ = write_case(tmp_path, hand, stiffness=[5000.0, 5000.0, 5000.0])
    rc, out, _ = run(capsys, grasp_file, '--hand', HAND, '--joint-positions', q_file, '--json')
    assert rc == 1
    clipped = 0
    for f, entry in json.loads(out)['fingers'].items():
        k_max = np.broadcast_to(hand.finger(f).joint_stiffness_max, (len(entry['joints']),))
        diag = np.diag(np.array(entry['joint_stiffness']))
        assert_allclose(entry['joint_stiffness_diagonal'], np.clip(diag, 0.0, k_max))
        clipped += int(np.sum(diag > k_max))
    assert clipped  # the case checks a clipped gain
