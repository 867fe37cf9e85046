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


"""Grasp files: every bad field is rejected with a message naming it; good files round trip."""

import copy
import math
from pathlib import Path
import re

from compliance_planner.errors import GraspFileError
from compliance_planner.grasp_file import grasp_from_dict, grasp_to_dict, load_grasp
import numpy as np
from numpy.testing import assert_allclose
import pytest
import yaml

ROOT = Path(__file__).resolve().parent.parent

GOOD = {
    'space': 'spatial',
    'compliance_center': {'position': [0.0, 0.0, 0.0], 'orientation': [0.0, 0.0, 0.0, 1.0]},
    'contacts': [
        {'name': 'thumb', 'position': [0.03, 0.0, 0.02], 'orientation': [0.0, 0.0, 0.0, 1.0],
         'model': 'point_with_friction', 'bounds': {'min': [0.0] * 3, 'max': [900.0] * 3},
         'force': [0.0, 0.0, 2.0]},
        {'name': 'index', 'position': [-0.03, 0.01, 0.02],
         'orientation': [0.0, 0.0, 0.7071067811865476, 0.7071067811865476],
         'model': 'soft_finger'},
        {'name': 'saddle', 'position': [0.0, -0.02, 0.0], 'model': 'frictionless',
         'stiffness': [150.0]},
    ],
    'desired_stiffness': np.diag([500.0, 500.0, 500.0, 2.0, 2.0, 2.0]).tolist(),
}


def with_change(path, value):
    """Return GOOD with the item at path (a list of keys/indices) set or, for ..., removed."""
    data = copy.deepcopy(GOOD)
    node = data
    for key in path[:-1]:
        node = node[key]
    if value is Ellipsis:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return data


def asymmetric():
    K = np.eye(6)
    K[0, 4] = 1.0
    return K.tolist()


# (change, field named in the error, problem named in the error)
BAD = [
    (['colour'], 'red', 'colour', 'unknown key'),
    (['contacts', 0, 'nmae'], 'x', 'contacts[0].nmae', 'unknown key'),
    (['contacts', 0, 'position'], [0.0, 1.0], 'contacts[0].position', 'expected 3 values'),
    (['contacts', 1, 'orientation'], [0.0, 0.0, 0.0, 2.0], 'contacts[1].orientation',
     'unit norm'),
    (['contacts', 1, 'orientation'], [0.0, 0.7, 0.0, 0.7], 'contacts[1].orientation',
     'unit norm (norm 0.989949)'),
    (['contacts', 1, 'name'], 'thumb', 'contacts[1].name', 'duplicate'),
    (['contacts', 0, 'force'], [0.0, math.nan, 1.0], 'contacts[0].force', 'NaN or inf'),
    (['contacts', 0, 'position'], [0.0, math.inf, 1.0], 'contacts[0].position', 'NaN or inf'),
    (['desired_stiffness'], asymmetric(), 'desired_stiffness', 'not symmetric'),
    (['desired_stiffness'], np.eye(3).tolist(), 'desired_stiffness',
     'expected 6 rows of 6 numbers, got 3 rows of 3, 3, 3'),
    (['contacts', 2, 'stiffness'], [-1.0], 'contacts[2].stiffness', '>= 0'),
    (['contacts', 2, 'stiffness'], [1.0, 2.0], 'contacts[2].stiffness',
     'expected 1 value, got 2'),
    (['contacts', 0, 'name'], 12, 'contacts[0].name', 'the number 12: quote it'),
    (['contacts', 0, 'name'], 'f.1', 'contacts[0].name', "must not contain '.'"),
    (['contacts', 0, 'model'], 'magnetic', 'contacts[0].model', 'unknown model'),
    (['contacts', 0, 'bounds', 'max'], [1.0, 1.0, -1.0], 'contacts[0].bounds.max',
     'max must be >= min'),
    (['contacts', 0, 'bounds', 'min'], [-1.0, 0.0, 0.0], 'contacts[0].bounds.min', '>= 0'),
    (['contacts', 0, 'bounds', 'min'], [math.inf, 0.0, 0.0], 'contacts[0].bounds.min',
     'NaN or inf'),
    (['contacts', 0, 'bounds', 'max'], [math.nan, 1.0, 1.0], 'contacts[0].bounds.max',
     'NaN or -inf'),
    (['contacts', 0, 'bounds', 'max'], [-math.inf, 1.0, 1.0], 'contacts[0].bounds.max',
     'NaN or -inf'),
    (['contacts', 0, 'name'], Ellipsis, 'contacts[0].name', 'is required'),
    (['contacts', 0, 'position'], 'up', 'contacts[0].position', 'expected a list'),
    (['contacts', 0, 'position'], [True, False, 0.0], 'contacts[0].position',
     'expected a list of 3 numbers'),
    (['desired_stiffness'], [[True] + [0.0] * 5] + [[0.0] * 6] * 5, 'desired_stiffness',
     'a boolean'),  # (read as 1.0 before)
    (['weights'], [[1.0] * 5 + [False]] + [[1.0] * 6] * 5, 'weights', 'a boolean'),
    (['space'], 'conformal', 'space', "expected 'spatial' or 'planar'"),
    (['contacts'], [], 'contacts', 'non-empty list'),
    (['weights'], (-np.ones((6, 6))).tolist(), 'weights', '>= 0'),
    (['weights'], [[1.0] * 6] * 3 + [[1.0, 1.0, 1.0, 1.0, -2.0, 1.0],
                                     [1.0, 1.0, 1.0, -2.0, 1.0, 1.0], [1.0] * 6],
     'weights', 'weights must be >= 0; rx_ry is -2'),
    # a planar grasp reads the spatial centre position as a wrong length
    (['space'], 'planar', 'compliance_center.position', 'expected 2 values'),
    (['contacts', 1, 'orientation'], [0.0, 0.0, 1.0], 'contacts[1].orientation',
     'expected a quaternion x, y, z, w (4 values), got 3 values'),
    # a user's mistakes that the message must spell out (it said 'got ()' and 'got 36 rows
    # of float, float, ...'), and which spring breaks max >= min, with both values
    (['contacts', 0, 'bounds', 'min'], 0.0, 'contacts[0].bounds.min',
     'expected a list of 3 values, got the single number 0.0'),
    (['contacts', 0, 'position'], [[0.0, 0.0, 0.0]], 'contacts[0].position',
     'expected 3 values, got a 1 x 3 array'),
    (['desired_stiffness'], np.eye(6).ravel().tolist(), 'desired_stiffness',
     'a flat list of 36 numbers: write the 6x6 matrix as 6 rows of 6'),
    (['desired_stiffness'], np.eye(6)[np.triu_indices(6)].tolist(), 'desired_stiffness',
     'a flat list of 21 numbers: write the 6x6 matrix as 6 rows of 6 (a grasp file has no '
     'upper-triangle layout'),
    (['contacts', 0, 'bounds', 'max'], [1.0, 1.0, -1.0], 'contacts[0].bounds.max',
     'max must be >= min: max[2] is -1, min[2] is 0'),
    (['weights'], [1.0], 'weights', 'got a flat list of 1 number: write the 6x6'),
    # an inf inside a matrix (symmetric, so only the finiteness check can refuse it) or a
    # fixed stiffness
    (['desired_stiffness'], np.diag([math.inf] + [500.0] * 5).tolist(), 'desired_stiffness',
     'NaN or inf'),
    (['weights'], (np.ones((6, 6)) + np.diag([0.0] * 5 + [math.inf])).tolist(), 'weights',
     'NaN or inf'),
    (['contacts', 2, 'stiffness'], [math.inf], 'contacts[2].stiffness', 'NaN or inf'),
    # a max below the given min though still >= 0
    (['contacts', 0, 'bounds'], {'min': [100.0, 0.0, 0.0], 'max': [50.0, 900.0, 900.0]},
     'contacts[0].bounds.max', 'max must be >= min: max[0] is 50, min[0] is 100'),
]


@pytest.mark.parametrize('path, value, field, problem', BAD,
                         ids=[f'{b[2]}:{b[3]}' for b in BAD])
def test_bad_fields_are_rejected(path, value, field, problem):
    with pytest.raises(GraspFileError) as info:
        grasp_from_dict(with_change(path, value))
    assert info.value.field == field
    assert problem in info.value.problem
    assert str(info.value).startswith(f'{field}: ')


@pytest.mark.parametrize('value, shape', [
    ([tuple(r) for r in np.eye(6).tolist()], '6 rows of tuple'),  # (a Python caller's rows)
    (list(np.eye(6)), '6 rows of ndarray'),
    ([{'k': 500.0}], '1 rows of dict'),
    (['stiff'] * 36, '36 rows of str'),
])
def test_a_list_of_other_things_than_numbers_is_not_called_a_flat_list_of_numbers(value, shape):
    """Only numbers (or strings that read as one, as YAML 1.1 gives 1e-1) are a flat list."""
    with pytest.raises(GraspFileError) as info:
        grasp_from_dict(with_change(['desired_stiffness'], value))
    assert 'flat list' not in info.value.problem
    assert info.value.problem.startswith(f'expected 6 rows of 6 numbers, got {shape}')


def test_a_planar_flat_stiffness_is_not_sent_to_the_node_layouts():
    """The node's upper-triangle layout has 21 values of a 6x6: 6 values of a 3x3 are not it."""
    data = {'space': 'planar', 'desired_stiffness': [500.0] * 6,
            'contacts': [{'name': 'a', 'position': [0.01, 0.0], 'model': 'point_with_friction'}]}
    with pytest.raises(GraspFileError) as info:
        grasp_from_dict(data)
    assert info.value.problem == ('expected 3 rows of 3 numbers, got a flat list of 6 numbers: '
                                  'write the 3x3 matrix as 3 rows of 3')


@pytest.mark.parametrize('low, high', [(1.00000001, 1.0), (0.30000000000000004, 0.3)])
def test_max_below_min_shows_two_different_values(low, high):
    """Each bound is shown as the number it is: a max that %g rounds to its min is not equal."""
    bounds = {'min': [low, 0.0, 0.0], 'max': [high, 900.0, 900.0]}
    with pytest.raises(GraspFileError) as info:
        grasp_from_dict(with_change(['contacts', 0, 'bounds'], bounds))
    shown = re.fullmatch(r'max must be >= min: max\[0\] is (\S+), min\[0\] is (\S+)',
                         info.value.problem)
    assert shown is not None, info.value.problem
    assert (float(shown[1]), float(shown[2])) == (high, low)  # each reads back as itself


def test_a_boolean_where_a_list_goes_is_not_a_number():
    """YAML true for a position is refused as what it is, not as 'the single number True'."""
    with pytest.raises(GraspFileError) as info:
        grasp_from_dict(with_change(['contacts', 0, 'position'], True))
    assert info.value.problem == 'expected a list of 3 numbers, got True'


def test_a_quaternion_typed_to_four_decimals_is_renormalized_as_the_node_does():
    """[0, 0.7071, 0, 0.7071] (norm 0.99999): taken, its rotation as the exact one's."""
    from compliance_planner.spatial import rotation_from_quaternion
    exact = grasp_from_dict(with_change(['contacts', 1, 'orientation'],
                                        [0.0, math.sqrt(0.5), 0.0, math.sqrt(0.5)]))
    typed = grasp_from_dict(with_change(['contacts', 1, 'orientation'],
                                        [0.0, 0.7071, 0.0, 0.7071]))
    R = typed.contacts[1].pose.rotation
    assert np.allclose(R, exact.contacts[1].pose.rotation, atol=1e-12)
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-15)
    assert np.array_equal(R, rotation_from_quaternion('q', [0.0, 0.7071, 0.0, 0.7071]))


def test_an_infinite_upper_bound_leaves_that_spring_unbounded(tmp_path):
    """bounds.max may hold .inf (no bound), as the default upper bound is; it round-trips."""
    from compliance_planner.planning import plan_grasp
    data = with_change(['contacts', 0, 'bounds', 'max'], [900.0, 900.0, math.inf])
    path = tmp_path / 'grasp.yaml'
    path.write_text(yaml.safe_dump(data))
    assert '.inf' in path.read_text()
    grasp = load_grasp(path)
    assert grasp.contacts[0].upper.tolist() == [900.0, 900.0, math.inf]
    assert grasp_from_dict(grasp_to_dict(grasp)).contacts[0].upper.tolist() == [
        900.0, 900.0, math.inf]
    K = 10.0 * plan_grasp(grasp, np.eye(6)).achieved_stiffness  # beyond what 900 N/m give
    bounded = plan_grasp(grasp_from_dict(GOOD), K)
    free = plan_grasp(grasp, K)
    assert free.springs['thumb.z'] > 900.0 >= bounded.springs['thumb.z']


def test_yaml_1_1_number_strings_read_as_numbers_alone_and_in_lists(tmp_path):
    """YAML 1.1 reads 1e-1 (no dot) as a string: a number, alone as in lists."""
    text = (ROOT / 'config' / 'examples' / 'straight_peg_o1.yaml').read_text()
    path = tmp_path / 'peg.yaml'
    path.write_text(text.replace('orientation: 0.0\ncontacts', 'orientation: 1e-1\ncontacts', 1)
                    .replace('position: [-0.01, 0.02]', 'position: [-1e-2, 2e-2]', 1))
    assert yaml.safe_load(path.read_text())['compliance_center']['orientation'] == '1e-1'
    grasp = load_grasp(path)
    assert_allclose(grasp.center.rotation[:2, 0], [math.cos(0.1), math.sin(0.1)], atol=1e-15)
    assert_allclose(grasp.contacts[0].pose.position[:2], [-0.01, 0.02], atol=0)
    path.write_text(text.replace('orientation: 0.0\ncontacts', 'orientation: west\ncontacts', 1))
    with pytest.raises(GraspFileError, match='compliance_center.orientation: expected a number'):
        load_grasp(path)


def test_good_file_loads_and_round_trips(tmp_path):
    path = tmp_path / 'grasp.yaml'
    path.write_text(yaml.safe_dump(GOOD))
    grasp = load_grasp(path)
    assert grasp.source == str(path)
    assert [c.name for c in grasp.contacts] == ['thumb', 'index', 'saddle']
    assert grasp.contacts[2].passive and not grasp.contacts[0].passive
    assert_allclose(grasp.contacts[1].pose.rotation @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0],
                    atol=1e-15)
    assert grasp.spring_names() == ('thumb.x', 'thumb.y', 'thumb.z', 'index.x', 'index.y',
                                    'index.z', 'index.tz', 'saddle.z')
    again = grasp_from_dict(grasp_to_dict(grasp))
    for a, b in zip(grasp.contacts, again.contacts):
        assert a.name == b.name and a.model == b.model
        assert_allclose(a.pose.position, b.pose.position)
        assert_allclose(a.pose.rotation, b.pose.rotation, atol=1e-15)
    assert_allclose(again.desired_stiffness, grasp.desired_stiffness)


def test_unreadable_files_name_the_path(tmp_path):
    with pytest.raises(GraspFileError, match='cannot read'):
        load_grasp(tmp_path / 'missing.yaml')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('contacts: [\n')
    with pytest.raises(GraspFileError, match='not valid YAML') as info:
        load_grasp(bad)
    assert info.value.field == str(bad)
    # bytes that are not UTF-8 text, and nesting deeper than the parser's recursion
    binary = tmp_path / 'binary.yaml'
    binary.write_bytes(b'space: planar\ncontacts: \xff\xfe\x00\n')
    with pytest.raises(GraspFileError, match='not UTF-8 text'):
        load_grasp(binary)
    deep = tmp_path / 'deep.yaml'
    deep.write_text('contacts: ' + '[' * 5000 + ']' * 5000 + '\n')
    with pytest.raises(GraspFileError, match='nested too deeply'):
        load_grasp(deep)


def test_every_yaml_loader_reports_unreadable_files(tmp_path):
    """The grasp, hand, joint-position and parameter files share one reader."""
    from compliance_planner.errors import CompliancePlannerError
    from compliance_planner.finger_kinematics import load_hand_config
    from compliance_planner.gains_command import load_joint_positions
    from compliance_planner.parameters import read_parameter_file
    binary = tmp_path / 'binary.yaml'
    binary.write_bytes(b'\xff\xfe\x00garbage')
    for load in (load_grasp, load_hand_config, load_joint_positions, read_parameter_file):
        with pytest.raises(CompliancePlannerError, match='not UTF-8 text'):
            load(binary)
    # a repeated key (PyYAML would keep the last one silently), nested or not; merges may
    # still be overridden
    repeated = tmp_path / 'repeated.yaml'
    repeated.write_text('a:\n  b: 1\n  c: 2\n  b: 3\n')
    for load in (load_grasp, load_hand_config, load_joint_positions, read_parameter_file):
        with pytest.raises(CompliancePlannerError, match=r"duplicate key 'b' \(first on line 2"):
            load(repeated)
    from compliance_planner.yaml_file import read_yaml, YamlFileError
    repeated.write_text('a: {b: 1, b: 2}\n')  # on one line too
    with pytest.raises(YamlFileError, match=r"duplicate key 'b' \(first on line 1"):
        read_yaml(repeated)
    merged = tmp_path / 'merged.yaml'
    merged.write_text('base: &b {x: 1, y: 2}\nd:\n  <<: *b\n  x: 5\n')
    assert read_yaml(merged)['d'] == {'x': 5, 'y': 2}


def test_contacts_of_several_hands_are_taken_hand_by_hand():
    """B = [B_1 B_2 ...] (eq. 20) also when the file interleaves the hands' contacts."""
    from compliance_planner.planning import analyze_grasp
    data = copy.deepcopy(GOOD)
    hands = ['left', 'right', 'left']
    for c, h in zip(data['contacts'], hands):
        c['hand'] = h
    grasp = grasp_from_dict(data)
    assert [c.hand for c in grasp.contacts] == ['left', 'left', 'right']
    names = [c['name'] for c in data['contacts']]
    assert [c.name for c in grasp.contacts] == [names[0], names[2], names[1]]
    grouped = copy.deepcopy(data)
    grouped['contacts'] = [data['contacts'][i] for i in (0, 2, 1)]
    a, b = analyze_grasp(grasp), analyze_grasp(grasp_from_dict(grouped))
    assert a.columns == b.columns and np.array_equal(a.B, b.B)


def test_a_planar_grasp_without_space_is_told_to_say_it():
    """``compliance_center.position: expected 3 values, got 2`` named no ``space``."""
    data = with_change(['space'], 'planar')
    data['compliance_center'] = {'position': [0.0, 0.0], 'orientation': 0.0}
    for c in data['contacts']:
        c['position'], c['orientation'] = c['position'][:2], 0.0
        c.pop('force', None), c.pop('bounds', None)
    data['contacts'][1]['model'] = 'point_with_friction'
    data['desired_stiffness'] = np.eye(3).tolist()
    grasp_from_dict(data)  # planar, as written
    del data['space']
    with pytest.raises(GraspFileError) as info:
        grasp_from_dict(data)
    assert info.value.field == 'compliance_center.position'
    assert info.value.problem == ('expected 3 values, got 2 (space is not given, so the grasp '
                                  'is spatial: a planar grasp says space: planar)')
    del data['compliance_center']
    with pytest.raises(GraspFileError, match=r'contacts\[0\]\.position: expected 3 values, '
                                             r'got 2 \(space is not given'):
        grasp_from_dict(data)


def test_frames_left_to_their_defaults_are_noted_and_warned(tmp_path, capsys):
    """
    A contact without orientation, a grasp without compliance_center: legal, and noted.

    Leaving a contact's orientation out turned its frame to the reference axes and changed
    the plan without a word; the commands now warn, naming the field.
    """
    from compliance_planner.cli import main
    notes = []
    grasp_from_dict(GOOD, notes=notes)  # the saddle has no orientation
    assert notes == ["contacts[2].orientation (contact 'saddle') is not given: the contact "
                     'frame has the axes of the reference frame (inward normal z along the '
                     'reference z)']
    data = copy.deepcopy(GOOD)
    data['contacts'][2]['orientation'] = [0.0, 0.0, 0.0, 1.0]
    notes = []
    grasp_from_dict(data, notes=notes)
    assert notes == []
    del data['compliance_center']
    grasp_from_dict(data, notes=notes)
    assert len(notes) == 1 and notes[0].startswith('compliance_center is not given')
    path = tmp_path / 'g.yaml'
    path.write_text(yaml.safe_dump(GOOD))
    for command in ('analyze', 'plan', 'forward'):
        main([command, str(path)])
        err = capsys.readouterr().err
        assert f"warning: {path}: contacts[2].orientation (contact 'saddle') is not given" in err
    planar = yaml.safe_load((ROOT / 'config' / 'examples' / 'straight_peg_o1.yaml').read_text())
    notes = []
    grasp_from_dict(planar, notes=notes)
    assert notes == []
    del planar['contacts'][1]['orientation']
    grasp_from_dict(planar, notes=notes)
    assert notes == ["contacts[1].orientation (contact 'f2') is not given: the contact frame "
                     'has the axes of the reference frame (angle 0: inward normal x along the '
                     'reference x)']
