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
Proof that DDS stays on loopback: capture every non-loopback interface while nodes talk.

tcpdump (Debian's package; `.ci/run` installs it where it can) records each interface that is up
except ``lo`` while a publisher process and a subscriber process exchange messages with this
repo's DDS settings. The test asserts that no RTPS packet (DDS's wire protocol, magic bytes
``RTPS``) appears on any of them. So that it can fail, the same capture on ``lo`` must see RTPS
packets, which proves the capture ran while DDS was talking.
"""

import contextlib
import os
from pathlib import Path
import shutil
import signal
import struct
import subprocess
import sys
import time

from conftest import ros_env
import pytest

#: Publishes for argv[1] s once the listener is matched (waiting up to argv[2] s for it): a
#: loaded machine may take seconds to start both processes and discover each other.
TALKER = r"""
import sys, time
import rclpy
from std_msgs.msg import Float64MultiArray
rclpy.init()
node = rclpy.create_node('loopback_talker')
pub = node.create_publisher(Float64MultiArray, 'loopback_probe', 10)
wait_until = time.monotonic() + float(sys.argv[2])
while pub.get_subscription_count() == 0 and time.monotonic() < wait_until:
    rclpy.spin_once(node, timeout_sec=0.05)
deadline = time.monotonic() + float(sys.argv[1])
while time.monotonic() < deadline:
    pub.publish(Float64MultiArray(data=[1.0] * 36))
    rclpy.spin_once(node, timeout_sec=0.02)
node.destroy_node()
rclpy.shutdown()
"""

#: Counts messages until it has argv[2] of them or argv[1] s have passed; prints the count.
LISTENER = r"""
import sys, time
import rclpy
from std_msgs.msg import Float64MultiArray
rclpy.init()
node = rclpy.create_node('loopback_listener')
count = [0]
node.create_subscription(Float64MultiArray, 'loopback_probe',
                         lambda m: count.__setitem__(0, count[0] + 1), 10)
deadline = time.monotonic() + float(sys.argv[1])
while time.monotonic() < deadline and count[0] < int(sys.argv[2]):
    rclpy.spin_once(node, timeout_sec=0.05)
print(count[0])
node.destroy_node()
rclpy.shutdown()
"""


def _interfaces() -> list[str]:
    """Return the capturable interfaces that are up, loopback excluded."""
    out = []
    for path in sorted(Path('/sys/class/net').iterdir()):
        if path.name == 'lo':
            continue
        state = (path / 'operstate').read_text().strip() if (path / 'operstate').exists() else ''
        if state in ('up', 'unknown'):
            out.append(path.name)
    return out


def _rtps_packets(pcap: Path) -> int:
    """Count the packets of a pcap file whose bytes contain the RTPS magic."""
    data = pcap.read_bytes() if pcap.exists() else b''
    if len(data) < 24:
        return 0
    endian = '<' if data[:4] in (b'\xd4\xc3\xb2\xa1', b'\x4d\x3c\xb2\xa1') else '>'
    offset, count = 24, 0
    while offset + 16 <= len(data):
        incl_len = struct.unpack(endian + 'IIII', data[offset:offset + 16])[2]
        packet = data[offset + 16:offset + 16 + incl_len]
        count += b'RTPS' in packet
        offset += 16 + incl_len
    return count


def _start_capture(interface: str, pcap: Path) -> subprocess.Popen:
    """Start tcpdump on one interface and wait until it listens."""
    proc = subprocess.Popen(['tcpdump', '-i', interface, '-U', '-n', '-s', '256', '-w',
                             str(pcap), 'udp or tcp'],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 5.0
    line = ''
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if 'listening on' in line or proc.poll() is not None:
            break
    if proc.poll() is not None:
        pytest.skip(f'tcpdump cannot capture on {interface}: {line.strip()}')
    return proc


@contextlib.contextmanager
def rtps_capture(folder: Path):
    """
    Capture every non-loopback interface, and lo as the control, around a block.

    Skips the test where tcpdump is missing or cannot capture. After the block, call the
    yielded ``check(talked)``: it asserts that the processes talked, that lo saw RTPS (the
    capture works) and that no other interface saw a single RTPS packet.
    """
    if shutil.which('tcpdump') is None:
        pytest.skip('tcpdump is not installed (Debian package tcpdump)')
    if os.geteuid() != 0:
        pytest.skip('capturing needs root')
    interfaces = _interfaces()
    captures = {name: _start_capture(name, folder / f'{name}.pcap')
                for name in interfaces + ['lo']}

    def check(talked: bool) -> None:
        assert talked, 'the processes did not talk: the capture proves nothing'
        assert _rtps_packets(folder / 'lo.pcap') > 0, 'no RTPS seen on lo: capture not working'
        leaked = {name: _rtps_packets(folder / f'{name}.pcap') for name in interfaces}
        assert not any(leaked.values()), f'RTPS packets left loopback: {leaked}'

    try:
        yield check
    finally:
        time.sleep(0.3)
        for proc in captures.values():
            proc.send_signal(signal.SIGINT)
        for proc in captures.values():
            proc.wait(timeout=10)


@pytest.mark.ros
def test_no_dds_packet_leaves_loopback(tmp_path):
    """Capture on every non-loopback interface (and lo, as the control) while nodes talk."""
    env = ros_env()
    with rtps_capture(tmp_path) as check:
        listener = subprocess.Popen([sys.executable, '-c', LISTENER, '40', '20'], env=env,
                                    stdout=subprocess.PIPE, text=True)
        time.sleep(0.5)
        talker = subprocess.run([sys.executable, '-c', TALKER, '2.0', '30'], env=env,
                                timeout=60)
        received = int(listener.communicate(timeout=60)[0].strip() or 0)
    assert talker.returncode == 0
    check(received > 0)


def test_the_demo_and_benchmarks_take_a_domain_of_their_own_not_the_shells():
    """loopback_env (the demo, bench_node) does not join an exported ROS_DOMAIN_ID=0."""
    from compliance_planner.node_process import fastdds_profile, loopback_env
    shell = {'ROS_DOMAIN_ID': '0', 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'}
    env = loopback_env(env=dict(shell))
    assert env['ROS_DOMAIN_ID'] == str(os.getpid() % 100 + 1) != '0'
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert env['FASTDDS_DEFAULT_PROFILES_FILE'] == str(fastdds_profile())
    assert loopback_env(7, env=dict(shell))['ROS_DOMAIN_ID'] == '7'  # --domain-id
    # a tool that talks to a node the user started keeps the user's settings
    kept = loopback_env(env=dict(shell), keep_existing=True)
    assert kept['ROS_DOMAIN_ID'] == '0' and kept['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SUBNET'


def test_make_gives_the_demo_and_tests_a_domain_of_their_own():
    """The Makefile overrides an exported ROS_DOMAIN_ID; a command-line one is taken."""
    root = Path(__file__).resolve().parent.parent
    make = shutil.which('make')
    if make is None:
        pytest.skip('make is not installed')

    def domain(*args, **env):
        out = subprocess.run([make, '-s', '-p', '-n', '-C', str(root), 'clean', *args],
                             env={**os.environ, **env}, capture_output=True, text=True,
                             timeout=60).stdout
        return next(line.split(':=')[1].strip() for line in out.splitlines()
                    if line.startswith('ROS_DOMAIN_ID :='))
    assert domain(ROS_DOMAIN_ID='0') != '0'
    assert domain('ROS_DOMAIN_ID=42', ROS_DOMAIN_ID='0') == '42'

    def commands(*args):
        return subprocess.run([make, '-n', '-C', str(root), *args], capture_output=True,
                              text=True, timeout=60, env={**os.environ, 'ROS_DOMAIN_ID': '0'}
                              ).stdout
    # the demo is given the Makefile's domain (it picks its own from the pid otherwise)
    assert 'compliance_planner.demo --domain-id 42' in commands('demo', 'ROS_DOMAIN_ID=42')
    # plain make is the set-up, not the tests
    assert 'pytest' not in commands() and 'pytest' in commands('test')


def test_the_tests_domains_can_be_chosen_from_outside():
    """COMPLIANCE_PLANNER_TEST_DOMAINS 'A-B' or 'A' gives the tests those ids; a bad one stops."""
    from conftest import domain_block
    assert list(domain_block('227-229', 1)) == [227, 228, 229]
    assert list(domain_block('42', 1)) == [42]
    assert list(domain_block('0-232', 1)) == list(range(233))
    for pid in (1, 7, 12345):  # unset: a block of 5 from the pid, inside [1, 100]
        block = domain_block(None, pid)
        assert len(block) == 5 and 1 <= block[0] and block[-1] <= 100
        assert block == domain_block('', pid)
    for bad in ('233', '9-3', 'x', '5-', '-3', '1-2-3', '227..229'):
        with pytest.raises(pytest.UsageError, match='COMPLIANCE_PLANNER_TEST_DOMAINS'):
            domain_block(bad, 1)
    # the variable reaches the ids the tests are given (conftest imported as pytest does)
    root = Path(__file__).resolve().parent.parent
    code = ('import sys; sys.path.insert(0, sys.argv[1]); import conftest; '
            'print(*(next(conftest._domains) for _ in range(3)))')
    for value, expected in (('219-220', '219 220 219'), ('', None)):
        run = subprocess.run([sys.executable, '-c', code, str(root / 'test')],
                             capture_output=True, text=True, timeout=60,
                             env={**os.environ, 'COMPLIANCE_PLANNER_TEST_DOMAINS': value})
        assert run.returncode == 0, run.stderr[-2000:]
        if expected is not None:
            assert run.stdout.split() == expected.split()
    run = subprocess.run([sys.executable, '-c', code, str(root / 'test')], capture_output=True,
                         text=True, timeout=60,
                         env={**os.environ, 'COMPLIANCE_PLANNER_TEST_DOMAINS': '300'})
    assert run.returncode != 0 and 'expected one ROS domain id' in run.stderr
