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

"""Which code a benchmark result comes from: the ``code`` field of bench/results/*.json."""

from pathlib import Path
import subprocess

ROOT = Path(__file__).resolve().parent.parent


def code_version() -> str:
    """Return ``git describe --always --dirty`` of the repo (``unknown`` outside a clone)."""
    try:
        out = subprocess.run(['git', '-C', str(ROOT), 'describe', '--always', '--dirty',
                              '--abbrev=12'], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return 'unknown'
    return out.stdout.strip() if out.returncode == 0 and out.stdout.strip() else 'unknown'
