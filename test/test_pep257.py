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

"""ament's pep257 docstring checks as a test."""

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
LINT_PATHS = [str(ROOT / p) for p in ('compliance_planner', 'test', 'bench', 'setup.py')
              if (ROOT / p).exists()]


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    """Run ament_pep257 over the package, its tests and benchmarks."""
    ament_pep257 = pytest.importorskip('ament_pep257.main')
    rc = ament_pep257.main(argv=LINT_PATHS)
    assert rc == 0, 'Found code style errors / warnings'
