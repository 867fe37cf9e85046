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

"""The package installed elsewhere than the venv finds its own data (config, schemas)."""

import json
import os
from pathlib import Path
import shutil
import subprocess
import sys
import sysconfig

import pytest

ROOT = Path(__file__).resolve().parent.parent

PROBE = r"""
import json, sys
import compliance_planner
from compliance_planner import bag_io
from compliance_planner.demo import default_config
from compliance_planner.node_process import fastdds_profile
from compliance_planner.replay import replay_offline
summary = replay_offline(sys.argv[1], None, params_file=default_config())
print(json.dumps({'module': compliance_planner.__file__, 'config': str(default_config()),
                  'profile': str(fastdds_profile()),
                  'schema': len(bag_io.load_schema_text('geometry_msgs/msg/PoseStamped')),
                  'compared': summary.compared, 'deviation': summary.max_deviation}))
"""


def test_a_prefix_install_reads_its_own_share_folder(tmp_path):
    """
    ``pip install --prefix P`` (as a colcon workspace or ``--user`` places it) run from P.

    Its config, Fast DDS profile and message schemas are under ``P/share/compliance_planner``,
    not under ``sys.prefix``: the demo's config and replay's schemas were looked up there only.
    """
    prefix = tmp_path / 'prefix'
    source = tmp_path / 'source'  # pip builds in the tree: a copy, not the repo itself
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(
        '.venv', '.git', 'build', '*.egg-info', '__pycache__', 'data', 'bench', 'docs'))
    subprocess.run([sys.executable, '-m', 'pip', 'install', '-q', '--no-deps',
                    '--no-build-isolation', '--ignore-installed', '--prefix', str(prefix),
                    str(source)], check=True, cwd=str(tmp_path), capture_output=True)
    site = Path(sysconfig.get_path('purelib', vars={'base': str(prefix)}))
    assert (site / 'compliance_planner').is_dir()
    env = {k: v for k, v in os.environ.items() if k not in ('PYTHONPATH', 'AMENT_PREFIX_PATH')}
    env['PYTHONPATH'] = str(site)
    bag = ROOT / 'test' / 'data' / 'box_grasp.mcap'
    run = subprocess.run([sys.executable, '-c', PROBE, str(bag)],
                         cwd=str(tmp_path), env=env, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr[-2000:]
    found = json.loads(run.stdout.strip().splitlines()[-1])
    share = (prefix / 'share' / 'compliance_planner').resolve()
    assert Path(found['module']).resolve().is_relative_to(site.resolve())
    assert Path(found['config']).resolve() == share / 'config' / 'allegro_right.yaml'
    assert Path(found['profile']).resolve() == share / 'config' / 'fastdds_loopback.xml'
    assert found['schema'] > 0
    # the goldens' tolerance: 0 on the machine that made them, to rounding on another CPU
    assert found['compared'] > 0 and found['deviation'] <= 1e-9, found


if __name__ == '__main__':
    sys.exit(pytest.main([__file__]))
