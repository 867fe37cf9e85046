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

"""ament's flake8 configuration (99 columns, single quotes, google import order) as a test."""

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
LINT_PATHS = [str(ROOT / p) for p in ('compliance_planner', 'test', 'bench', 'setup.py')
              if (ROOT / p).exists()]


@pytest.mark.linter
@pytest.mark.flake8
def test_flake8():
    """Run ament_flake8 over the package, its tests and benchmarks."""
    ament_flake8 = pytest.importorskip('ament_flake8.main')
    rc, errors = ament_flake8.main_with_errors(argv=LINT_PATHS)
    assert rc == 0, 'Found %d code style errors / warnings:\n' % len(errors) + '\n'.join(errors)
