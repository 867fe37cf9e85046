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
Shared test set-up: DDS confined to loopback, a fresh ROS domain per test, seeded randomness.

Every process that may start rclpy in these tests (this one and the subprocesses it starts)
runs with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, the loopback plus shared-memory Fast DDS
profile kept in config/, and its own ROS_DOMAIN_ID, so that tests neither leave the machine nor
hear each other.
"""

import itertools
import os
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
FASTDDS_PROFILE = ROOT / 'config' / 'fastdds_loopback.xml'

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ['FASTDDS_DEFAULT_PROFILES_FILE'] = str(FASTDDS_PROFILE)
os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(FASTDDS_PROFILE)
os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
os.environ['ROS_PYTHON_CHECK_FIELDS'] = '1'

#: Set to 'A-B' (or one id) to give the tests these ROS domain ids, e.g. on a machine shared
#: with other ROS users or test runs; by default a block of 5 derived from the pid.
DOMAINS_VARIABLE = 'COMPLIANCE_PLANNER_TEST_DOMAINS'


def domain_block(text: str | None, pid: int) -> range:
    """
    Return the ROS domain ids of a pytest process: ``text`` ('A-B' or 'A'), else 5 from the pid.

    :raises pytest.UsageError: for text that is not one id or a range of ids in [0, 232] (the
        ids Fast DDS can map to ports).
    """
    if not text:
        base = 1 + (pid % 20) * 5
        return range(base, base + 5)
    first, dash, last = text.partition('-')
    try:
        lo, hi = int(first), int(last if dash else first)
    except ValueError:
        lo = hi = -1
    if not 0 <= lo <= hi <= 232:
        raise pytest.UsageError(f'{DOMAINS_VARIABLE}={text!r}: expected one ROS domain id or a '
                                'range A-B of them, within [0, 232]')
    return range(lo, hi + 1)


# Domain ids for this pytest process, cycled per test.
_domains = itertools.cycle(domain_block(os.environ.get(DOMAINS_VARIABLE), os.getpid()))


def ros_env(domain_id: int | None = None) -> dict:
    """Return an environment for a child process that keeps DDS on loopback."""
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(next(_domains) if domain_id is None else domain_id)
    return env


@pytest.fixture
def ros_domain_id(monkeypatch) -> int:
    """Give the test its own ROS_DOMAIN_ID (set in os.environ for in-process contexts)."""
    domain = next(_domains)
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain))
    return domain


@pytest.fixture
def rng() -> np.random.Generator:
    """Return a seeded random generator."""
    return np.random.default_rng(20261213)
