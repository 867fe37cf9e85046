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
msg_schemas/ cannot drift from the interfaces installed by the ROS wheels.

Three checks: the committed text equals the concatenation rebuilt from ``.venv/share/<pkg>/msg``
(rosbag2's format); every ``MSG:`` section equals its installed ``.msg`` file; and messages
encoded with the schema deserialize into the rclpy classes (and the reverse) field for field.
"""

import importlib
from pathlib import Path
import re
import sys

import compliance_planner.bag_io as bag_io
from mcap_ros2._dynamic import generate_dynamic, serialize_dynamic
import pytest

ROOT = Path(__file__).resolve().parent.parent
SCHEMA_DIR = ROOT / 'msg_schemas'
SHARE = [Path(sys.prefix) / 'share']


def _installed(pkg: str) -> bool:
    return (SHARE[0] / pkg / 'msg').is_dir()


@pytest.mark.parametrize('type_name', bag_io.SCHEMA_TYPES)
def test_committed_schema_equals_installed_interfaces(type_name):
    """The committed file is exactly what the installed .msg files concatenate to."""
    if not _installed(type_name.split('/')[0]):
        pytest.skip(f'{type_name} is not installed under {SHARE[0]}')
    committed = (SCHEMA_DIR / bag_io.schema_file_name(type_name)).read_text()
    rebuilt = bag_io.build_schema_text(type_name, SHARE)
    assert committed == rebuilt, (
        f'msg_schemas/{bag_io.schema_file_name(type_name)} drifted from the installed '
        'interfaces; regenerate with: .venv/bin/python -m compliance_planner.bag_io '
        'write-schemas msg_schemas')


@pytest.mark.parametrize('type_name', bag_io.SCHEMA_TYPES)
def test_every_section_is_an_installed_msg_file(type_name):
    """Split on the 80 '=' separators; each MSG: section is its .msg file verbatim."""
    if not _installed(type_name.split('/')[0]):
        pytest.skip(f'{type_name} is not installed')
    text = (SCHEMA_DIR / bag_io.schema_file_name(type_name)).read_text()
    sections = text.split('\n' + '=' * 80 + '\n')
    pkg, _, msg = type_name.split('/')
    assert sections[0] == (SHARE[0] / pkg / 'msg' / f'{msg}.msg').read_text()
    names = []
    for section in sections[1:]:
        header, body = section.split('\n', 1)
        match = re.fullmatch(r'MSG: (\w+)/(\w+)', header)
        assert match, header
        names.append(match.group(0))
        assert body == (SHARE[0] / match.group(1) / 'msg' / f'{match.group(2)}.msg').read_text()
    assert len(names) == len(set(names)), 'a dependency appears twice'


def test_folder_holds_exactly_the_recorded_types():
    """No stale schema files; a README says how they are made."""
    expected = {bag_io.schema_file_name(t) for t in bag_io.SCHEMA_TYPES}
    assert {p.name for p in SCHEMA_DIR.glob('*.msg')} == expected
    assert (SCHEMA_DIR / 'README.md').is_file()


def test_load_schema_accepts_both_name_forms():
    """pkg/Type and pkg/msg/Type name the same schema."""
    assert bag_io.load_schema_text('std_msgs/Float64MultiArray') == \
        bag_io.load_schema_text('std_msgs/msg/Float64MultiArray')
    with pytest.raises(bag_io.InputError):
        bag_io.normalize_type_name('Float64MultiArray')


def _sample(type_name):
    """Return an rclpy message of the type with non-default values in every kind of field."""
    pkg, _, name = type_name.split('/')
    cls = getattr(importlib.import_module(f'{pkg}.msg'), name)
    msg = cls()
    if hasattr(msg, 'header'):
        msg.header.frame_id = 'palm'
        msg.header.stamp.sec = 12
        msg.header.stamp.nanosec = 345
    if name == 'JointState':
        msg.name = ['a', 'b']
        msg.position = [0.25, -1.5]
        msg.velocity = [1.0, 2.0]
    elif name == 'PoseArray':
        from geometry_msgs.msg import Pose
        poses = [Pose(), Pose()]
        poses[1].position.y = 0.125
        poses[1].orientation.w = 0.5
        poses[1].orientation.x = float('nan')
        msg.poses = poses
    elif name == 'PoseStamped':
        msg.pose.position.z = -0.75
        msg.pose.orientation.z = 1.0
        msg.pose.orientation.w = 0.0
    elif name == 'Clock':
        msg.clock.sec = 1_750_000_000
        msg.clock.nanosec = 999_999_999
    elif name == 'Float64MultiArray':
        from std_msgs.msg import MultiArrayDimension
        msg.layout.dim = [MultiArrayDimension(label='rows', size=2, stride=4),
                          MultiArrayDimension(label='cols', size=2, stride=2)]
        msg.data = [1.0, -2.0, 3.5, 1e-300]
    elif name == 'DiagnosticArray':
        from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
        msg.status = [DiagnosticStatus(level=DiagnosticStatus.WARN, name='planner',
                                       message='stale', hardware_id='allegro',
                                       values=[KeyValue(key='age', value='0.2')])]
    elif name == 'ParameterEvent':
        from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
        msg.stamp.sec = 7
        msg.node = '/compliance_planner'
        msg.changed_parameters = [Parameter(name='damping.ratio', value=ParameterValue(
            type=ParameterType.PARAMETER_DOUBLE, double_value=0.7))]
        msg.new_parameters = [Parameter(name='fingers', value=ParameterValue(
            type=ParameterType.PARAMETER_STRING_ARRAY, string_array_value=['index', 'thumb']))]
    elif name == 'Log':
        msg.stamp.sec = 9
        msg.level = 30
        msg.name = 'compliance_planner'
        msg.msg = 'stale inputs'
        msg.file = 'planner_node.py'
        msg.function = 'step'
        msg.line = 123
    elif name == 'MarkerArray':
        from geometry_msgs.msg import Point
        from visualization_msgs.msg import Marker
        marker = Marker(ns='springs', id=3, type=Marker.ARROW)
        marker.points = [Point(x=1.0), Point(y=2.0)]
        marker.scale.x = 0.01
        marker.color.a = 1.0
        marker.lifetime.sec = 1
        marker.text = 'index'
        msg.markers = [marker]
    return cls, msg


@pytest.mark.parametrize('type_name', bag_io.SCHEMA_TYPES)
def test_schema_round_trips_with_rclpy(type_name):
    """CDR from rclpy decodes with the schema, and CDR from the schema decodes in rclpy."""
    pytest.importorskip('rclpy')
    from rclpy.serialization import deserialize_message, serialize_message
    cls, msg = _sample(type_name)
    schema = bag_io.load_schema_text(type_name)
    decoded = generate_dynamic(type_name, schema)[type_name](serialize_message(msg))
    # Re-encode what the schema decoded; rclpy must read back the original message.
    data = serialize_dynamic(type_name, schema)[type_name](decoded)
    back = deserialize_message(data, cls)
    if type_name == bag_io.POSE_ARRAY:  # NaN != NaN: compare that field apart
        assert str(back) == str(msg)
    else:
        assert back == msg
    # Bytes are not compared: rclpy leaves CDR padding (inner and trailing) uninitialised.
