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
The dependencies: requirements.txt pins, constraints.txt locks, .venv holds the lock.

``make venv`` installs requirements.txt held to constraints.txt (pip constraints), so a fresh
machine gets the set the tests ran with. These tests fail when the two files disagree, and when
the .venv they run in holds another set (a requirement added or changed without ``make lock``).
"""

from importlib import metadata
from pathlib import Path
import re
import sys

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _normalized(name):
    """Return a distribution name as PEP 503 compares it."""
    return re.sub(r'[-_.]+', '-', name).lower()


def _pins(path):
    """Return normalized name -> version of a file of ``name==version`` lines (comments aside)."""
    pins = {}
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        line = line.split('#', 1)[0].strip()
        if not line:
            continue
        match = re.fullmatch(r'([A-Za-z0-9][A-Za-z0-9._-]*)==([A-Za-z0-9.+!_-]+)', line)
        assert match, f'{path.name}:{number}: {line!r} is not name==version'
        name = _normalized(match.group(1))
        assert name not in pins, f'{path.name}:{number}: {match.group(1)} is listed twice'
        pins[name] = match.group(2)
    return pins


def test_requirements_are_pinned_and_locked_at_their_pins():
    """Every requirement is name==version, and the lock holds it at that version."""
    requirements = _pins(ROOT / 'requirements.txt')
    lock = _pins(ROOT / 'constraints.txt')
    assert requirements
    wrong = {name: (version, lock.get(name)) for name, version in requirements.items()
             if lock.get(name) != version}
    assert not wrong, f'requirements.txt pin != constraints.txt (run make lock): {wrong}'


def test_the_venv_holds_the_lock():
    """The .venv these tests run in has exactly the locked distributions and versions."""
    if Path(sys.prefix).resolve() != (ROOT / '.venv').resolve():
        pytest.skip(f'not running in {ROOT / ".venv"} (the environment make venv builds)')
    lock = _pins(ROOT / 'constraints.txt')
    installed = {_normalized(d.metadata['Name']): d.version for d in metadata.distributions()}
    installed.pop('compliance-planner', None)
    differ = {name: (lock.get(name), installed.get(name))
              for name in sorted(set(lock) | set(installed))
              if lock.get(name) != installed.get(name)}
    assert not differ, ('(locked, installed) of the distributions where .venv and '
                        f'constraints.txt differ (run make lock, or make clean venv): {differ}')
