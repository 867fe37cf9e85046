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
Start and stop the node as a child process with DDS confined to this machine (no rclpy here).

Used by the demo, the live replay, the benchmarks and the tests, so that every process that
starts rclpy gets the same loopback settings: ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, the
loopback plus shared-memory Fast DDS profile kept in ``config/`` (installed under
``share/compliance_planner/config/``) and its own ``ROS_DOMAIN_ID``.
"""

import os
from pathlib import Path
import signal
import subprocess
import sys
from typing import Sequence

_PROFILE = 'config/fastdds_loopback.xml'


def fastdds_profile() -> Path:
    """Return the loopback plus shared-memory Fast DDS profile (the repo's, else installed)."""
    from compliance_planner.share import installed_share_directory, share_file
    found = share_file(_PROFILE)
    return found if found is not None else installed_share_directory() / _PROFILE


def loopback_env(domain_id: int | None = None, *, env: dict | None = None,
                 keep_existing: bool = False) -> dict:
    """
    Return an environment with DDS confined to loopback and a domain of its own.

    :param domain_id: ROS_DOMAIN_ID (default: with ``keep_existing`` the environment's, else
        one of its own from the pid, whatever the environment has: the demo and benchmarks do
        not join a hand stack's domain).
    :param env: the environment to change in place (default: a copy of os.environ).
    :param keep_existing: keep DDS settings the environment already has (a tool that talks to
        a node the user started) instead of overriding them (the demo, tests, benchmarks).
    :return: the environment.
    """
    env = dict(os.environ) if env is None else env
    settings = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
                'FASTDDS_DEFAULT_PROFILES_FILE': str(fastdds_profile()),
                'FASTRTPS_DEFAULT_PROFILES_FILE': str(fastdds_profile())}
    for key, value in settings.items():
        if keep_existing:
            env.setdefault(key, value)
        else:
            env[key] = value
    env.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(domain_id)
    elif not keep_existing:
        # 1-100: ROS's advice for Linux (higher domains reach the ephemeral port range)
        env['ROS_DOMAIN_ID'] = str(os.getpid() % 100 + 1)
    return env


def node_command(params_file: str | Path | Sequence[str | Path],
                 node_args: Sequence[str] = ()) -> list[str]:
    """
    Return the command that starts the node with a parameter file, with this python.

    The same interpreter matters: the ROS wheels' bootstrapper re-executes python with its
    library path, and a child of another venv would skip that set-up.

    :param params_file: a ``ros__parameters`` YAML file, or files layered in order (one
        ``--params-file`` each).
    :param node_args: more ``--ros-args`` arguments, e.g. ``['-p', 'name:=value']``.
    """
    files = [params_file] if isinstance(params_file, (str, Path)) else list(params_file)
    return [sys.executable, '-m', 'compliance_planner.planner_node', '--ros-args',
            *(a for f in files for a in ('--params-file', str(f))), *node_args]


def stop_process(proc: subprocess.Popen, timeout: float = 10.0) -> int | None:
    """
    Stop a child node: SIGINT (a clean rclpy shutdown), then SIGKILL after ``timeout`` s.

    :param proc: the child process.
    :param timeout: seconds to wait for the clean exit.
    :return: its exit status.
    """
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode
