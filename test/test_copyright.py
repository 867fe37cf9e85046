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

"""Every Python file carries the license header (ament_copyright has no wheel here)."""

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

HEADER = '# Copyright 2026 compliance_planner maintainers'
LICENSE = '# Licensed under the Apache License, Version 2.0'


@pytest.mark.linter
def test_copyright():
    """Check the first lines of every .py file of the package, tests and benchmarks."""
    missing = []
    for folder in ('compliance_planner', 'test', 'bench'):
        for path in sorted((ROOT / folder).rglob('*.py')):
            head = path.read_text().splitlines()[:4]
            if not head or not head[0].startswith(HEADER) or not any(
                    line.startswith(LICENSE) for line in head):
                missing.append(str(path.relative_to(ROOT)))
    assert not missing, 'files without the license header: ' + ', '.join(missing)
