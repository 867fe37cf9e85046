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

"""package.xml is well formed and valid against the package format 3 schema when available."""

from pathlib import Path
import shutil
import subprocess

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.linter
def test_xmllint():
    """Run xmllint on package.xml (well-formedness; the schema needs the network, skipped)."""
    if shutil.which('xmllint') is None:
        pytest.skip('xmllint is not installed (Debian package libxml2-utils)')
    result = subprocess.run(['xmllint', '--noout', str(ROOT / 'package.xml')],
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stderr


@pytest.mark.linter
def test_package_xml_fields():
    """Check the package.xml fields that colcon and rosdep rely on, with the standard parser."""
    import xml.etree.ElementTree as ET
    root = ET.parse(ROOT / 'package.xml').getroot()
    assert root.tag == 'package' and root.get('format') == '3'
    assert root.findtext('name') == 'compliance_planner'
    assert root.find('export/build_type').text == 'ament_python'
    version = root.findtext('version')
    setup_text = (ROOT / 'setup.py').read_text()
    assert f"version='{version}'" in setup_text, 'setup.py and package.xml versions differ'
