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

"""The parameter schema: every leaf documented, the Allegro config valid, bad values rejected."""

from pathlib import Path
import re

from compliance_planner.parameters import (
    core_config, descriptor_fields, parameter_specs, read_parameter_file, validate_parameters,
    validate_value, with_defaults,
)
import numpy as np
import pytest
import yaml

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / 'config' / 'allegro_right.yaml'
FINGERS = ['index', 'middle', 'ring', 'thumb']
UNITS = re.compile(r'(N/m|N\*m|m/rad|\bm\b|\bs\b|Hz|rad|frame|quaternion|N\*m/rad)')


@pytest.fixture(scope='module')
def specs():
    return parameter_specs(FINGERS)


@pytest.fixture(scope='module')
def values(specs):
    return with_defaults(read_parameter_file(CONFIG), specs)


def test_every_leaf_is_documented(specs):
    assert len(specs) > 40
    for spec in specs.values():
        assert spec.description.endswith('.'), spec.name
        if spec.param_type in ('double', 'double_array') and 'weights' not in spec.name:
            assert UNITS.search(spec.description), f'{spec.name}: no unit or frame'


def test_structural_parameters_are_read_only(specs):
    for name in ('hand.urdf_path', 'hand.robot_description', 'hand.base_frame',
                 'hand.fingers', 'hand.index.joints', 'hand.thumb.tip_link'):
        assert specs[name].read_only, name
    for name in ('planner.weights', 'planner.spring_max', 'limits.index.joint_stiffness_max',
                 'limits.max_deflection', 'planner.max_stiffness_rate'):
        assert not specs[name].read_only, name  # run-time changeable


def test_mapped_groups_expand_per_finger(specs):
    for f in FINGERS:
        assert f'hand.{f}.joints' in specs and f'limits.{f}.joint_stiffness_max' in specs
    assert parameter_specs([]).keys().isdisjoint({'hand.index.joints'})


def test_allegro_config_is_valid(specs, values):
    assert validate_parameters(values, specs) == []
    cfg = core_config(values)
    assert cfg.fingers == tuple(FINGERS) and cfg.base_frame == 'palm_link'
    assert cfg.joints['thumb'] == ('joint_12.0', 'joint_13.0', 'joint_14.0', 'joint_15.0')
    assert np.allclose(cfg.default_center.rotation, np.eye(3))


REJECTED = [
    # (parameter, bad value, text that the reason must contain: bounds or rule)
    ('planner.spring_max', -1.0, '[0, 1e+06]'),
    ('planner.spring_max', float('nan'), 'finite'),
    ('planner.spring_max', 100, 'expected a double'),  # an int is not a double (rclpy too)
    ('planner.spring_max', 100, 'got 100 (an integer: write 100.0)'),
    ('limits.fingertip_stiffness_max', 1, 'write 1.0'),
    ('planner.weights', [1] * 21, 'got [1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, '
                                  '1, 1, 1] (element 0 is an integer: write 1.0)'),
    ('planner.weights', [1.0, 2], '(element 1 is an integer: write 2.0)'),  # 1.0 prints 1
    ('limits.index.joint_stiffness_max', [1.0, 2.0, -1.0, 3.0], '> 0 (element 2 is -1)'),
    ('planner.weights', [1.0] * 4 + [-1.0] + [1.0] * 16, '>= 0 (element 4 is -1)'),
    ('planner.compliance_frame.position', [0.0, 20.0, 0.0], '[-10, 10] (element 1 is 20)'),
    ('limits.max_deflection', 0.0, '> 0'),
    ('publish.rate', 5000.0, '<= 2000'),
    ('timeouts.on_stale', 'explode', "one of ['hold', 'ramp_to_free_space']"),
    ('timeouts.watched_inputs', ['contacts', 'tf'], 'every element must be one of'),
    ('planner.compliance_frame.orientation', [0.0, 0.0, 0.0, 2.0], 'unit quaternion'),
    ('planner.compliance_frame.position', [0.0, 0.0], 'exactly 3 values'),
    ('planner.weights', [1.0] * 10, '21 or 36'),
    ('planner.weights', [-1.0] * 21, '>= 0'),
    # asymmetric 6x6
    ('planner.weights', list(np.triu(np.ones((6, 6))).reshape(-1)),
     'symmetric 6x6 (matrix is not symmetric: [0][1]=1 but [1][0]=0)'),
    ('limits.index.joint_stiffness_max', [1.0, 2.0], '4 values, one per joint'),
    ('limits.index.joint_stiffness_max', [1.0, -2.0, 1.0, 1.0], '> 0'),
    # a 0 limit leaves the finger no spring: refused at run time as when the hand loads
    ('limits.index.joint_stiffness_max', [1.0, 2.0, 0.0, 3.0], '> 0'),
    ('limits.index.joint_torque_max', [0.7, 0.0, 0.7, 0.7], '> 0'),
    ('hand.fingers', ['index', 'index'], 'repeat'),
    # a finger name names its topics (fingers/<finger>/stiffness): the node's publishers raised
    ('hand.fingers', ['index', 'thumb-1'], 'ROS name token (letters, digits and _, not first '
                                           "a digit: it names topics); not 'thumb-1'"),
    ('hand.fingers', ['my thumb'], "not 'my thumb'"),
    ('hand.fingers', ['1', '2'], "not '1'"),
    ('hand.fingers', ['index', ''], "not ''"),  # (rclpy takes fingers//stiffness)
    ('qos.depth', 0, '[1, 1000]'),
    # above the upper end of bounds<> and below the lower end of element_bounds<> (the ranges
    # of docs/node.md: spring_max [0, 1e6], qos.depth [1, 1000], a position in [-10, 10] m)
    ('planner.spring_max', 2.0e6, '[0, 1e+06]'),
    ('qos.depth', 1001, '[1, 1000]'),
    ('planner.compliance_frame.position', [0.0, 0.0, -20.0], '[-10, 10] (element 2 is -20)'),
    ('contacts.index.link_offset', [-1.5, 0.0, 0.0], '[-1, 1] (element 0 is -1.5)'),
]


@pytest.mark.parametrize('name, value, expected', REJECTED)
def test_bad_values_are_rejected_with_reason(specs, values, name, value, expected):
    reason = validate_value(specs[name], value, values.get)
    assert reason is not None, f'{name}={value!r} accepted'
    assert name in reason  # names the parameter
    assert expected in reason  # the bounds or the rule
    assert 'got' in reason  # and the value


@pytest.mark.parametrize('name, value', [
    ('planner.weights', []),
    ('planner.weights', [1.0] * 21),
    ('planner.spring_max', 0.0),
    ('limits.index.joint_torque_max', []),  # empty = URDF effort limits
    ('timeouts.watched_inputs', ['desired_stiffness']),
    ('hand.fingers', ['index', '_aux', 'f1', 'Thumb_2']),
])
def test_good_values_are_accepted(specs, values, name, value):
    assert validate_value(specs[name], value, values.get) is None


def test_descriptor_ranges(specs):
    d = descriptor_fields(specs['planner.spring_max'])
    assert d['range'] == (0.0, 1.0e6) and not d['read_only']
    assert 'bounds<>' in d['additional_constraints']
    assert descriptor_fields(specs['qos.depth'])['range'] == (1, 1000)
    assert descriptor_fields(specs['hand.fingers'])['range'] is None


def test_missing_required_parameter_is_reported(specs, values):
    v = dict(values)
    del v['limits.ring.joint_stiffness_max']
    reasons = validate_parameters(v, specs)
    assert any('limits.ring.joint_stiffness_max' in r and 'required' in r for r in reasons)


@pytest.mark.parametrize('text, expected', [
    ('compliance_planner:\n  ros__parameters:\n    hand:\n      5: x\n',
     'hand.5: a parameter name must be a string'),
    ('compliance_planner:\n  ros__parameters:\n    7: x\n', 'a parameter name must be a string'),
])
def test_parameter_files_with_keys_that_are_not_names(tmp_path, text, expected):
    from compliance_planner.errors import InputError
    path = tmp_path / 'p.yaml'
    path.write_text(text)
    with pytest.raises(InputError, match=expected) as info:
        read_parameter_file(path)
    assert str(path) in str(info.value)


@pytest.mark.parametrize('top, expected', [
    ('compliance_planer', 'no parameters for the node compliance_planner: its top-level key '
                          'must be compliance_planner: or /\\*\\*: .*the file has '
                          "'compliance_planer'"),
    ('/a/compliance_planner\n/b/compliance_planner', '2 namespaced keys for compliance_planner '
                                                     "\\('/a/compliance_planner', "
                                                     "'/b/compliance_planner'\\): keep one"),
])
def test_a_file_without_the_nodes_key_names_the_keys_it_has(tmp_path, top, expected):
    """A misspelt node key (or two namespaces) is named, not reported as missing values."""
    from compliance_planner.errors import InputError
    body = CONFIG.read_text().split('\ncompliance_planner:\n', 1)[1]  # ros__parameters: ...
    path = tmp_path / 'p.yaml'
    path.write_text(''.join(f'{key}:\n{body}' for key in top.split('\n')))
    with pytest.raises(InputError, match=expected) as info:
        read_parameter_file(path)
    assert str(path) in str(info.value)


def test_a_node_key_without_ros__parameters_is_named(tmp_path):
    """``ros_parameters:`` for ``ros__parameters:``: the key and what is under it."""
    from compliance_planner.errors import InputError
    path = tmp_path / 'p.yaml'
    path.write_text(CONFIG.read_text().replace('ros__parameters:', 'ros_parameters:', 1))
    with pytest.raises(InputError, match="'compliance_planner' needs a ros__parameters: "
                                         "mapping under it; it has 'ros_parameters'"):
        read_parameter_file(path)


def test_a_namespaced_key_is_read_as_the_node_in_that_namespace_reads_it(tmp_path):
    """``/hand/compliance_planner:`` alone gives the same values as the bare key."""
    path = tmp_path / 'p.yaml'
    text = CONFIG.read_text()
    assert '\ncompliance_planner:\n' in text
    path.write_text(text.replace('\ncompliance_planner:\n', '\n/hand/compliance_planner:\n'))
    assert read_parameter_file(path) == read_parameter_file(CONFIG)


def test_parameters_of_the_wrong_kind_are_reasons_not_exceptions():
    from compliance_planner.errors import InputError
    for fingers in (5, 'index', [1, 2], True):
        with pytest.raises(InputError, match='hand.fingers: expected a list of finger names'):
            parameter_specs(fingers)
    specs = parameter_specs(['index'])
    depth = validate_value(specs['qos.depth'], 10 ** 400)
    assert depth is not None and 'must be finite (and fit a double)' in depth
    values = with_defaults(read_parameter_file(CONFIG), parameter_specs(
        read_parameter_file(CONFIG)['hand.fingers']))
    values['hand.index.joints'] = 5  # not a list: its own type check says so, no TypeError
    reasons = validate_parameters(values, parameter_specs(values['hand.fingers']))
    assert any("'hand.index.joints'" in r for r in reasons), reasons


def test_spring_min_above_spring_max_is_rejected_wherever_the_file_is_read(specs, values):
    from compliance_planner.errors import InputError
    from compliance_planner.parameters import build_core, cross_check
    assert validate_parameters(values, specs) == []
    bad = dict(values, **{'planner.spring_min': 2500.0, 'planner.spring_max': 2000.0})
    expected = ("parameter 'planner.spring_min' must be <= planner.spring_max (2000); "
                'got 2500')
    assert cross_check(bad) == [expected]
    assert validate_parameters(bad, specs) == [expected]
    # the start of the node, the offline replay and the demo build the core through this
    with pytest.raises(InputError, match=re.escape(expected)):
        build_core(bad)
    assert cross_check(dict(bad, **{'planner.spring_min': 2000.0})) == []  # equal is fine


def test_unknown_parameters_are_named_with_the_closest_known_name(specs, tmp_path):
    from compliance_planner.parameters import (
        parameter_file_warning, unknown_parameters, unknown_parameters_warning,
    )
    names = ['gains.null_space_stifness', 'use_sim_time', 'planner.spring_max',
             'qos_overrides./parameter_events.publisher.depth', 'completely.else']
    assert unknown_parameters(names, specs) == [
        "'completely.else'",
        "'gains.null_space_stifness' (did you mean 'gains.null_space_stiffness'?)"]
    assert unknown_parameters_warning(['planner.spring_max', 'use_sim_time'], specs) is None
    assert parameter_file_warning(CONFIG) is None  # the bundled file has no stray names
    typo = tmp_path / 'typo.yaml'
    typo.write_text(CONFIG.read_text().replace('null_space_stiffness:', 'null_space_stifness:'))
    assert parameter_file_warning(typo) == (
        'unknown parameters, ignored (their defaults are used): '
        "'gains.null_space_stifness' (did you mean 'gains.null_space_stiffness'?)")
    assert parameter_file_warning(tmp_path / 'missing.yaml') is None  # the reader says why
    # a group left empty (its one line deleted) is named as a group, not as a typo
    assert unknown_parameters(['limits.thumb'], specs) == [
        "'limits.thumb' (a group with no parameters under it: give them, e.g. "
        "'limits.thumb.joint_stiffness_max')"]


def test_the_hand_loader_reads_the_node_keys_as_the_node_does(tmp_path):
    """
    ``/**`` and the node's key are merged for the hand too, a later key's values winning.

    The hand group under ``/**`` and the rest under ``compliance_planner``: rcl gives the node
    both, and so do the command line's readers (the hand loader took one key before).
    """
    import dataclasses

    from compliance_planner.finger_kinematics import load_hand_config
    import yaml
    tree = yaml.safe_load(CONFIG.read_text())['compliance_planner']['ros__parameters']
    shared = {'hand': tree.pop('hand'), 'limits': dict(tree['limits'])}
    shared['limits']['fingertip_stiffness_max'] = 2.0 * float(
        tree['limits']['fingertip_stiffness_max'])  # the node key's value wins
    path = tmp_path / 'split.yaml'
    path.write_text(yaml.safe_dump({'/**': {'ros__parameters': shared},
                                    'compliance_planner': {'ros__parameters': tree}}))
    assert read_parameter_file(path) == read_parameter_file(CONFIG)
    ours, theirs = (dataclasses.asdict(load_hand_config(p)) for p in (path, CONFIG))
    for fields in (ours, theirs):  # where each file is: its own folder
        fields.pop('source'), fields.pop('base_dir')
    assert repr(ours) == repr(theirs)


def test_a_compliance_frame_quaternion_typed_to_four_decimals_is_taken_as_on_the_topic(specs):
    """
    [0, 0.7071, 0, 0.7071] (norm 0.99999) is a valid orientation; norm 1.002 is refused.

    A grasp file and the compliance_frame topic take a norm within 1e-3 of 1 and renormalize
    it (README). The parameter refused it (norm off by more than 1e-6): a node whose file held
    what the grasp file and the topic take did not start.
    """
    from compliance_planner.spatial import rotation_from_quaternion
    spec = specs['planner.compliance_frame.orientation']
    typed = [0.0, 0.7071, 0.0, 0.7071]
    assert validate_value(spec, typed) is None
    values = with_defaults(read_parameter_file(CONFIG), specs)
    values['planner.compliance_frame.position'] = [0.0, 0.0, 0.0]
    values['planner.compliance_frame.orientation'] = typed
    assert validate_parameters(values, specs) == []
    R = core_config(values).default_center.rotation
    half = 0.5 ** 0.5  # a quarter turn about y: x goes to -z, z to x
    assert np.allclose(R, [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]], atol=1e-12)
    assert np.allclose(R, rotation_from_quaternion('q', [0.0, half, 0.0, half]), atol=1e-12)
    for bad in ([0.0, 0.0, 0.0, 1.002], [0.0, 0.0, 0.0, 0.998]):
        reason = validate_value(spec, bad)
        assert reason is not None and 'unit quaternion' in reason, bad


def test_size_gt_wants_strictly_more_values_than_its_argument(specs):
    """size_gt<> [2] (gpl's rsl::size_gt: the array size is greater than 2): 2 are too few."""
    from dataclasses import replace
    spec = replace(specs['contacts.index.link_offset'], validation={'size_gt<>': [2]})
    for n in (0, 1, 2):
        reason = validate_value(spec, [0.5] * n)
        assert reason is not None and 'more than 2 values' in reason, n
    for n in (3, 7):
        assert validate_value(spec, [0.5] * n) is None, n


def test_a_long_contact_normal_is_its_direction(specs):
    """
    contacts.<finger>.normal [1e200, 1e200, 0]: accepted, and the unit normal is its direction.

    Its squared norm overflows: the check passed it (inf > 0) and the division by the norm
    (inf) gave a zero normal, which stopped planning at the next step.
    """
    from compliance_planner.parameters import contact_settings
    values = with_defaults(read_parameter_file(CONFIG), specs)
    values['contacts.source'] = 'fingertips'
    values['contacts.index.normal'] = [1e200, 1e200, 0.0]
    assert validate_value(specs['contacts.index.normal'], [1e200, 1e200, 0.0]) is None
    assert validate_value(specs['contacts.index.normal'], [0.0, 0.0, 0.0]) is not None
    _, normal = contact_settings(values)['tip_contacts']['index']
    assert np.allclose(normal, [2 ** -0.5, 2 ** -0.5, 0.0])


def test_absurd_limits_and_inertias_are_refused(specs):
    """1e300 as an armature (damping 1.8e150 went out with an OK status) or a limit: refused."""
    from compliance_planner.parameters import cross_check
    for name in ('damping.index.armature', 'limits.index.joint_stiffness_max',
                 'limits.index.joint_torque_max', 'damping.index.joint_damping_max'):
        reason = validate_value(specs[name], [1e300] * 4)
        assert reason is not None and name in reason and 'within' in reason, (name, reason)
        assert validate_value(specs[name], [1.0] * 4) is None, name
    values = with_defaults(read_parameter_file(CONFIG), specs)
    values.update({'planner.spring_min': 3000.0, 'planner.spring_max': 4000.0})
    reasons = cross_check(values)  # above the cap on every spring (2000 N/m): no plan
    assert reasons and 'limits.fingertip_stiffness_max (2000)' in reasons[0], reasons


#: Parameter files whose node keys overlap, in several orders (name -> top-level mapping).
_LAYERS = {
    'wild_then_node': {'/**': {'x': 1}, 'compliance_planner': {'x': 10, 'y': 10}},
    'wild': {'/**': {'x': 2, 'y': 2}},
    'node_then_wild': {'compliance_planner': {'x': 10}, '/**': {'x': 1}},
    'both_spellings': {'compliance_planner': {'x': 3}, '/compliance_planner': {'z': 4},
                       '/**': {'x': 5, 'z': 6}},
    'wild_z': {'/**': {'z': 7}, 'compliance_planner': {'x': 8}},
    'spellings_apart': {'compliance_planner': {'x': 1}, '/**': {'x': 2},
                        '/compliance_planner': {'x': 3}},
    'slash_then_wild': {'/compliance_planner': {'x': 2}, '/**': {'x': 5}},
    'node': {'compliance_planner': {'x': 6}},
    'spaced': {'/right_hand/compliance_planner': {'x': 20, 'z': 20}},
    'wild_then_spaced': {'/**': {'y': 9, 'z': 9}, '/right_hand/compliance_planner': {'x': 21}},
}


@pytest.mark.parametrize('names', [
    ['wild_then_node', 'wild'], ['wild', 'wild_then_node'], ['node_then_wild'],
    ['both_spellings'], ['wild_then_node', 'node_then_wild'], ['wild_z', 'both_spellings'],
    ['both_spellings', 'wild_z'], ['spellings_apart'], ['slash_then_wild', 'node'],
    # a namespaced node's files (the node is then started in /right_hand), /** beside them
    ['spaced', 'wild'], ['wild', 'spaced'], ['wild_then_spaced'], ['wild_then_spaced', 'wild']])
def test_parameter_files_merge_as_rclpy_merges_them(names, tmp_path, ros_domain_id):
    """
    Several --params-file, node keys in any order: the values rclpy gives the node.

    rcl keeps one entry per node key, in the order the keys first appear across the files;
    the tools had merged file by file, each file's keys in a fixed order (``/**`` first):
    ``compliance_planner: {x: 10}`` then ``/**: {x: 1}`` gave 10, where the node has 1. A
    namespaced node's file with ``/**`` in it, or beside a ``/**`` file, was refused or lost
    its namespaced key.
    """
    rclpy = pytest.importorskip('rclpy')
    from compliance_planner.parameters import read_parameter_files
    from rclpy.context import Context
    paths = []
    for name in names:
        path = tmp_path / f'{name}.yaml'
        path.write_text(yaml.safe_dump({k: {'ros__parameters': v}
                                        for k, v in _LAYERS[name].items()}, sort_keys=False))
        paths.append(path)
    ctx = Context()
    rclpy.init(context=ctx, args=['--ros-args', *(a for p in paths
                                                  for a in ('--params-file', str(p)))])
    try:
        spaced = any(k.startswith('/right_hand/') for n in names for k in _LAYERS[n])
        node = rclpy.create_node('compliance_planner', context=ctx,
                                 namespace='/right_hand' if spaced else None,
                                 automatically_declare_parameters_from_overrides=True)
        theirs = {n: node.get_parameter(n).value for n in ('x', 'y', 'z')
                  if node.has_parameter(n)}
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    assert read_parameter_files(paths) == theirs


def test_a_namespaced_nodes_file_among_root_ones_is_refused(tmp_path):
    """The node at the root ignores a ``/right_hand/compliance_planner:`` file: not merged."""
    from compliance_planner.errors import InputError
    from compliance_planner.parameters import read_parameter_files
    root, spaced, other = tmp_path / 'root.yaml', tmp_path / 'ns.yaml', tmp_path / 'ns2.yaml'
    root.write_text(yaml.safe_dump({'compliance_planner': {'ros__parameters': {'x': 10}}}))
    spaced.write_text(yaml.safe_dump({'/right_hand/compliance_planner': {
        'ros__parameters': {'x': 2}}}))
    other.write_text(yaml.safe_dump({'/left_hand/compliance_planner': {
        'ros__parameters': {'y': 2}}}))
    with pytest.raises(InputError, match='the key of a namespaced node') as info:
        read_parameter_files([root, spaced])
    assert info.value.field == str(spaced)
    assert read_parameter_files([spaced]) == {'x': 2}  # alone: as that node reads it
    with pytest.raises(InputError, match='another namespace'):
        read_parameter_files([spaced, other])


@pytest.mark.parametrize('asymmetry', [1e-12, 1e-6])
def test_weights_are_symmetric_by_the_topics_test(specs, values, asymmetry):
    # relative to the largest entry, as desired_stiffness_weights: W[0][1] = 1e-12, W[1][0] = 0
    # was refused as a parameter (numpy's allclose, entry by entry) and taken on the topic
    from compliance_planner.node_logic import parse_stiffness_values
    W = np.ones((6, 6))
    W[0, 1], W[1, 0] = asymmetry, 0.0
    reason = validate_value(specs['planner.weights'], list(W.reshape(-1)), values.get)
    try:
        parse_stiffness_values('desired_stiffness_weights.data', W.reshape(-1))
    except ValueError:
        assert reason is not None and 'not symmetric' in reason
    else:
        assert reason is None
    assert (reason is None) == (asymmetry < 1e-9)


@pytest.mark.parametrize('finger', ['index', '_aux', 'f1', 'Thumb_2', 'a__b', 'thumb-1',
                                    'my thumb', '1', '2f', 'a.b', 'ü'])
def test_finger_names_are_refused_where_rclpy_refuses_their_topics(specs, values, finger):
    """The name_tokens<> rule agrees with rclpy's own check of fingers/<finger>/stiffness."""
    from rclpy.exceptions import InvalidTopicNameException
    from rclpy.validate_topic_name import validate_topic_name
    try:
        validate_topic_name(f'fingers/{finger}/stiffness')
        rclpy_ok = True
    except InvalidTopicNameException:
        rclpy_ok = False
    reason = validate_value(specs['hand.fingers'], [finger], values.get)
    assert (reason is None) == rclpy_ok, reason


#: Top-level keys of every form: each names one parameter, p<index>.
_KEY_FORMS = ['/**', '/**/compliance_planner', '/right_hand/compliance_planner',
              'right_hand/compliance_planner', '/right_hand/*', '/*/compliance_planner',
              '/**/right_hand/compliance_planner', 'compliance_planner', '/compliance_planner',
              '/left_hand/compliance_planner', '/*', '/left_hand/*', '/a/b/compliance_planner']


@pytest.mark.parametrize('namespace', ['/right_hand', '/'])
def test_the_keys_of_a_named_node_are_those_rclpy_gives_it(tmp_path, namespace,
                                                           ros_domain_id):
    """
    ``full_name``: the keys rcl gives the node so named, wildcards and all, and no other.

    (``key_matches``, which the node uses to refuse a file with no key for it, too.)

    Before, the tools had no way to read a file for a given namespace: a namespaced node's
    reader took the file's one namespaced key whatever its namespace (the left hand's for the
    right one) and refused a file with a key for each hand.
    """
    rclpy = pytest.importorskip('rclpy')
    from compliance_planner.parameters import read_parameter_files
    from rclpy.context import Context
    path = tmp_path / 'keys.yaml'
    path.write_text(yaml.safe_dump({k: {'ros__parameters': {f'p{i}': i}}
                                    for i, k in enumerate(_KEY_FORMS)}, sort_keys=False))
    ctx = Context()
    rclpy.init(context=ctx, args=['--ros-args', '--params-file', str(path)])
    try:
        node = rclpy.create_node('compliance_planner', context=ctx, namespace=namespace,
                                 automatically_declare_parameters_from_overrides=True)
        theirs = {f'p{i}': i for i in range(len(_KEY_FORMS)) if node.has_parameter(f'p{i}')}
        full_name = node.get_fully_qualified_name()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    assert read_parameter_files(path, full_name=full_name) == theirs
    # a node name with its namespace (--node-name right_hand/compliance_planner): the same
    assert read_parameter_files(path, node_name=full_name.lstrip('/')) == theirs


def test_two_namespaced_keys_say_how_to_choose_one(tmp_path):
    """Keys for two hands and no node named: the error says which --node-name picks one."""
    from compliance_planner.errors import InputError
    from compliance_planner.parameters import read_parameter_files
    path = tmp_path / 'two.yaml'
    path.write_text(yaml.safe_dump({f'/{s}_hand/compliance_planner': {
        'ros__parameters': {'x': i}} for i, s in enumerate(('left', 'right'))}))
    with pytest.raises(InputError, match='--node-name left_hand/compliance_planner'):
        read_parameter_files(path)
    assert read_parameter_files(path, node_name='right_hand/compliance_planner') == {'x': 1}
