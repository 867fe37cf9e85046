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
The package as a colcon workspace builds, installs and tests it (colcon-ros's ament_python).

The first test needs no colcon: it reads setup.py as colcon-core does. The second builds a copy
of the package in a scratch workspace when colcon, colcon-ros and colcon-python-setup-py are
installed (they are not in requirements.txt: skipped without them).
"""

import json
import os
from pathlib import Path
import shutil
import subprocess
import sys
import sysconfig
import xml.etree.ElementTree as ET

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = 'compliance_planner'

READ_SETUP = r"""
import json, runpy, setuptools
kwargs = {}
setuptools.setup = lambda **kw: kwargs.update(kw)  # the arguments setup.py passes, no build
runpy.run_path('setup.py', run_name='__main__')
print(json.dumps({'tests_require': list(kwargs.get('tests_require') or []),
                  'extras_require': {k: list(v) for k, v in
                                     (kwargs.get('extras_require') or {}).items()}}))
"""


def _names(requirements) -> set[str]:
    """Return the distribution names of requirement strings (``pytest>=7`` -> ``pytest``)."""
    out = set()
    for r in requirements:
        for sep in ' <>=!~;[':
            r = r.split(sep)[0]
        out.add(r.strip().lower())
    return out


def test_setup_py_declares_pytest_as_a_test_dependency():
    """
    ``colcon test`` runs pytest for this package, not unittest.

    colcon-core picks its pytest step only when pytest is among the package's test
    dependencies (``tests_require``, or ``extras_require`` under ``test``, ``tests`` or
    ``testing``); otherwise it runs ``python -m unittest``, which collects none of these
    pytest-style tests and reports success.
    """
    run = subprocess.run([sys.executable, '-c', READ_SETUP], cwd=str(ROOT),
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr[-2000:]
    setup = json.loads(run.stdout.strip().splitlines()[-1])
    test_deps = set(_names(setup['tests_require']))
    for extra in ('test', 'tests', 'testing'):
        test_deps |= _names(setup['extras_require'].get(extra, []))
    assert 'pytest' in test_deps, setup


#: package.xml keys that rosdep resolves for Jazzy, as checked by hand: ROS packages of Jazzy's
#: distribution.yaml, and keys of rosdep's base.yaml / python.yaml (the apt names on Debian and
#: Ubuntu). A key missing there makes ``rosdep install --from-paths src`` fail for the whole
#: workspace. Before adding one, look it up (``rosdep resolve <key>``); a need without a key
#: (mcap, lz4, zstandard, example-robot-data, daqp, rosbags) stays in requirements.txt only.
ROSDEP_KEYS = frozenset({
    # ROS 2 Jazzy packages
    'rclpy', 'std_msgs', 'std_srvs', 'geometry_msgs', 'sensor_msgs', 'diagnostic_msgs',
    'visualization_msgs', 'rcl_interfaces', 'rosgraph_msgs', 'builtin_interfaces',
    'ament_index_python', 'pinocchio', 'ament_flake8', 'ament_pep257', 'ament_xmllint',
    # rosdep base.yaml / python.yaml
    'python3-numpy', 'python3-scipy', 'python3-yaml', 'python3-matplotlib', 'python3-pil',
    'python3-pytest', 'python3-hypothesis', 'libxml2-utils',
})

DEPEND_TAGS = ('depend', 'build_depend', 'build_export_depend', 'buildtool_depend',
               'buildtool_export_depend', 'exec_depend', 'test_depend', 'doc_depend')


def test_package_xml_names_only_keys_that_rosdep_resolves():
    """Every dependency of package.xml is a rosdep key checked for Jazzy (``ROSDEP_KEYS``)."""
    root = ET.parse(ROOT / 'package.xml').getroot()
    keys = [(el.tag, (el.text or '').strip()) for tag in DEPEND_TAGS for el in root.iter(tag)]
    assert keys, 'package.xml declares no dependency'
    unknown = [f'<{tag}>{key}' for tag, key in keys if key not in ROSDEP_KEYS]
    assert not unknown, ('no rosdep key known for ' + ', '.join(unknown)
                         + ' (keep PyPI-only needs in requirements.txt)')


def _colcon(*args: str, cwd: Path, env: dict, timeout: float = 600) -> subprocess.CompletedProcess:
    """Run colcon with this interpreter (the one whose site-packages hold colcon)."""
    return subprocess.run(
        [sys.executable, '-c', 'import sys; from colcon_core.command import main; '
         'sys.exit(main())', *args],
        cwd=str(cwd), env=env, capture_output=True, text=True, timeout=timeout)


@pytest.mark.slow
def test_colcon_build_installs_the_ament_layout_and_colcon_test_runs_pytest(tmp_path):
    """
    ``colcon build`` then ``colcon test`` in a scratch workspace, as a ROS 2 team does.

    The layout is what ``ros2 run`` and ``ros2 pkg`` look up (colcon-ros's ament_python, the
    default isolated install): the console scripts in ``lib/<package>/``, the data files of
    setup.py under ``share/<package>/``, the ament index marker; the CLI from that install
    finds its share folder from another directory; ``colcon test`` runs pytest (a junit file
    with at least one test case).
    """
    for module in ('colcon_core', 'colcon_ros', 'colcon_python_setup_py'):
        pytest.importorskip(module, reason='colcon (colcon-common-extensions) is not installed')
    ws = tmp_path / 'ws'
    src = ws / 'src' / PACKAGE
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
        '.venv*', '.git', 'build', 'install', 'log', '*.egg-info', '__pycache__',
        '.pytest_cache', '.hypothesis', 'bench', 'docs'))
    env = {k: v for k, v in os.environ.items() if k not in ('PYTHONPATH', 'COLCON_HOME')}
    env['COLCON_HOME'] = str(tmp_path / 'colcon_home')  # no user defaults or mixins
    build = _colcon('build', cwd=ws, env=env)
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]

    prefix = ws / 'install' / PACKAGE
    share = prefix / 'share' / PACKAGE
    for script in ('compliance_planner_node', 'compliance-planner'):
        path = prefix / 'lib' / PACKAGE / script
        assert path.is_file() and os.access(path, os.X_OK), path
    marker = prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / PACKAGE
    assert marker.is_file()
    assert ET.parse(share / 'package.xml').getroot().findtext('name') == PACKAGE
    for relative in ('config/allegro_right.yaml', 'config/fastdds_loopback.xml'):
        assert (share / relative).is_file(), relative
    schemas = sorted(p.name for p in (ROOT / 'msg_schemas').glob('*.msg'))
    assert schemas and sorted(p.name for p in (share / 'msg_schemas').glob('*.msg')) == schemas
    site = Path(sysconfig.get_path('purelib', vars={'base': str(prefix)}))
    assert (site / PACKAGE / 'parameters.yaml').is_file()
    assert (ws / 'install' / 'local_setup.sh').is_file()
    assert (share / 'package.sh').is_file()

    # the installed CLI, run elsewhere, on the environment that install/setup.sh gives
    run_env = dict(env)
    run_env['PYTHONPATH'] = str(site)
    run_env['AMENT_PREFIX_PATH'] = os.pathsep.join(
        [str(prefix)] + [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
                         if p])
    elsewhere = tmp_path / 'elsewhere'
    elsewhere.mkdir()
    bag = elsewhere / 'box_grasp.mcap'
    shutil.copy(ROOT / 'test' / 'data' / 'box_grasp.mcap', bag)
    shutil.rmtree(src)  # nothing may come from the source tree any more
    probe = subprocess.run(
        [sys.executable, '-c', 'import compliance_planner.share as s; '
         'print(s.share_directories()[0])'],
        cwd=str(elsewhere), env=run_env, capture_output=True, text=True, timeout=60)
    assert probe.returncode == 0, probe.stderr[-2000:]
    assert Path(probe.stdout.strip()).resolve() == share.resolve()
    replay = subprocess.run(
        [str(prefix / 'lib' / PACKAGE / 'compliance-planner'), 'replay', str(bag),
         '--params', str(share / 'config' / 'allegro_right.yaml'), '--json'],
        cwd=str(elsewhere), env=run_env, capture_output=True, text=True, timeout=300)
    assert replay.returncode == 0, replay.stderr[-2000:]
    summary = json.loads(replay.stdout)
    # the goldens' tolerance: 0 on the machine that made them, to rounding on another CPU
    assert summary['compared'] > 0 and summary['max_deviation'] <= 1e-9, summary

    # colcon test: the source again (it runs in the source folder), one cheap test file
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
        '.venv*', '.git', 'build', 'install', 'log', '*.egg-info', '__pycache__',
        '.pytest_cache', '.hypothesis', 'bench', 'docs', 'data'))
    test = _colcon('test', '--packages-select', PACKAGE, '--pytest-args',
                   'test/test_copyright.py', cwd=ws, env=env)
    assert test.returncode == 0, test.stdout[-3000:] + test.stderr[-3000:]
    junit = ws / 'build' / PACKAGE / 'pytest.xml'
    assert junit.is_file(), 'colcon test did not run pytest:\n' + test.stdout[-2000:]
    root = ET.parse(junit).getroot()
    suites = [root] if root.tag == 'testsuite' else list(root.iter('testsuite'))
    assert sum(int(s.get('tests', 0)) for s in suites) >= 1, ET.tostring(root)[:500]


if __name__ == '__main__':
    sys.exit(pytest.main([__file__]))
