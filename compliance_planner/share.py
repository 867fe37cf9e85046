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
Where the package's installed data is: ``config/``, ``msg_schemas/``, ``package.xml``.

The source tree first (a clone, or ``pytest`` in the repo), then the ``share/compliance_planner``
folder that came with the installed package, wherever it was installed: found from the
distribution's own file list (a venv, ``pip install --prefix`` or ``--user``), the ament
index (a colcon workspace), ``AMENT_PREFIX_PATH``, and last ``sys.prefix``.
"""

import functools
import importlib.metadata
import os
from pathlib import Path
import sys

PACKAGE = 'compliance_planner'
_SOURCE_TREE = Path(__file__).resolve().parent.parent


@functools.lru_cache(maxsize=1)
def share_directories() -> tuple[Path, ...]:
    """Return the folders that may hold the package's data, most specific first (existing)."""
    found: list[Path] = []
    if (_SOURCE_TREE / 'package.xml').is_file() and (_SOURCE_TREE / PACKAGE).is_dir():
        found.append(_SOURCE_TREE)
    try:  # the distribution this module was installed with: its share/ files, recorded
        dist = importlib.metadata.distribution(PACKAGE)
        for f in dist.files or ():
            if f.name == 'package.xml' and f.parent.name == PACKAGE \
                    and f.parent.parent.name == 'share':
                found.append(Path(str(dist.locate_file(f))).resolve().parent)
    except importlib.metadata.PackageNotFoundError:
        pass
    try:  # a colcon workspace, sourced
        from ament_index_python.packages import get_package_share_directory
        found.append(Path(get_package_share_directory(PACKAGE)))
    except Exception:  # noqa: B902 - not installed, or not in the index
        pass
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            found.append(Path(prefix) / 'share' / PACKAGE)
    found.append(Path(sys.prefix) / 'share' / PACKAGE)
    out: list[Path] = []
    for d in found:
        if d.is_dir() and d not in out:
            out.append(d)
    return tuple(out)


def share_file(relative: str) -> Path | None:
    """Return the first existing ``<share directory>/<relative>``, or None."""
    for d in share_directories():
        if (d / relative).exists():
            return d / relative
    return None


def installed_share_directory() -> Path:
    """Return where an installed copy's data is (for messages): the first non-source one."""
    for d in share_directories():
        if d != _SOURCE_TREE:
            return d
    return Path(sys.prefix) / 'share' / PACKAGE


__all__ = ['installed_share_directory', 'PACKAGE', 'share_directories', 'share_file']
