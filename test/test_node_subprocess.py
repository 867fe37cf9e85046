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
The console script in its own process, with the parameter file, driven by a test node.

Runs ``compliance_planner_node`` when it is installed in the venv, else its entry point
(read from setup.py) with the same python, and checks
that the outputs equal the planning core's for the same inputs.
"""

import os
from pathlib import Path
import re
import shutil
import signal
import subprocess
import sys
import time

from compliance_planner.node_process import stop_process
from conftest import ros_env
import numpy as np
from numpy.testing import assert_allclose
import pytest

rclpy = pytest.importorskip('rclpy')
pytest.importorskip('pinocchio')

pytestmark = [pytest.mark.ros, pytest.mark.slow]

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / 'config' / 'allegro_right.yaml'


def node_command() -> list[str]:
    """Return the console script, or its entry point run with this python."""
    setup = (ROOT / 'setup.py').read_text()
    m = re.search(r"'compliance_planner_node\s*=\s*([\w.]+):(\w+)'", setup)
    assert m, 'console script compliance_planner_node missing from setup.py'
    script = shutil.which('compliance_planner_node', path=str(Path(sys.executable).parent))
    args = ['--ros-args', '--params-file', str(CONFIG)]
    if script:
        return [script, *args]
    module, func = m.groups()
    return [sys.executable, '-c', f'import sys; from {module} import {func}; sys.exit({func}())',
            *args]


@pytest.fixture
def node_process(ros_domain_id):
    env = ros_env(ros_domain_id)
    env['PYTHONPATH'] = str(ROOT) + os.pathsep + env.get('PYTHONPATH', '')
    proc = subprocess.Popen(node_command(), env=env, cwd=str(ROOT), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    yield proc
    stop_process(proc)


def test_subprocess_outputs_equal_core(node_process):
    from compliance_planner.demo import PHASE_SPRINGS, realisable_stiffness, scenario_grasp
    import compliance_planner.conversions as conv
    from compliance_planner.parameters import build_core, read_parameter_file
    from geometry_msgs.msg import Pose, PoseArray
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    core, hand, _ = build_core(read_parameter_file(CONFIG))
    grasp = scenario_grasp(hand)
    K = realisable_stiffness(grasp, PHASE_SPRINGS[1], core.config.default_center)
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node('subprocess_driver', context=ctx, use_global_arguments=False)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        latest = {}
        for f in grasp['fingers']:
            for n in ('stiffness', 'joint_stiffness', 'joint_stiffness_diagonal'):
                topic = f'fingers/{f}/{n}'
                node.create_subscription(
                    Float64MultiArray, topic,
                    lambda m, t=topic: latest.__setitem__(t, conv.float64_array_values(m)), 10)
        pub_js = node.create_publisher(JointState, 'joint_states', 10)
        pub_c = node.create_publisher(PoseArray, 'contacts', 1)
        pub_d = node.create_publisher(Float64MultiArray, 'desired_stiffness', 1)

        def spin_until(cond, seconds):
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                ex.spin_once(timeout_sec=0.02)
                if cond():
                    return True
                assert node_process.poll() is None, node_process.stdout.read()
            return False

        assert spin_until(lambda: pub_d.get_subscription_count() > 0
                          and pub_c.get_subscription_count() > 0, 20.0)
        contacts = PoseArray()
        contacts.header.frame_id = 'palm_link'
        conv.fill_poses(contacts.poses, Pose, grasp['positions'], grasp['quaternions'])
        desired = Float64MultiArray()
        desired.data = conv.to_double_array(K)
        js = JointState(name=grasp['joint_names'], position=grasp['joint_positions'])

        # the same inputs through the core, long after any ramp
        expected = None
        for now in (0.0, 50.0, 100.0):
            core.on_joint_states(js.name, list(js.position), stamp_ns=1, now=now)
            core.on_contacts(grasp['positions'], grasp['quaternions'], frame_id='palm_link',
                             stamp_ns=1, now=now)
            core.on_desired(K.reshape(-1), stamp_ns=1, now=now)
            expected = core.step(now) or expected

        def matches():
            for fo in expected.fingers:
                for n, v in (('stiffness', fo.stiffness), ('joint_stiffness', fo.joint_stiffness),
                             ('joint_stiffness_diagonal', fo.joint_stiffness_diagonal)):
                    got = latest.get(f'fingers/{fo.finger}/{n}')
                    if got is None or got.shape != v.reshape(-1).shape or not np.allclose(
                            got, v.reshape(-1), rtol=1e-12, atol=1e-12):
                        return False
            return True

        end = time.monotonic() + 15.0
        ok = False
        while time.monotonic() < end and not ok:  # keep inputs fresh while the ramp runs
            pub_js.publish(js)
            pub_c.publish(contacts)
            pub_d.publish(desired)
            ok = spin_until(matches, 0.05)
        assert ok, f'outputs never matched the core; got {sorted(latest)}'
        for fo in expected.fingers:
            assert_allclose(latest[f'fingers/{fo.finger}/stiffness'], fo.stiffness.reshape(-1),
                            rtol=1e-12, atol=1e-12)
        node.destroy_node()
        ex.shutdown()
    finally:
        rclpy.try_shutdown(context=ctx)
    # a clean shutdown on SIGINT
    node_process.send_signal(signal.SIGINT)
    assert node_process.wait(timeout=10) == 0


def test_ctrl_c_shuts_the_node_down_without_a_keyboard_interrupt(monkeypatch):
    """
    While the node runs, SIGINT shuts rclpy down; it raises no KeyboardInterrupt.

    Python's default handler raised it wherever the signal landed: inside a callback (even
    on its first line, outside any try) rclpy's executor logged it as a FATAL with a
    traceback, in 2 of 6 Ctrl-C of a busy node. main() puts the handler back when it ends.
    """
    import compliance_planner.planner_node as pn
    seen, shutdowns, uninstalled = [], [], []

    class Stop(Exception):
        pass

    def init(args=None):
        seen.append(signal.getsignal(signal.SIGINT))
        raise Stop  # the handler main() runs the node with, then out

    monkeypatch.setattr(pn.rclpy, 'init', init)
    monkeypatch.setattr(pn.rclpy, 'try_shutdown', lambda *a, **k: shutdowns.append(1))
    monkeypatch.setattr(pn, 'uninstall_signal_handlers', lambda: uninstalled.append(1))
    command = ['compliance_planner_node', '--ros-args', '--params-file',
               str(ROOT / 'config' / 'allegro_right.yaml')]
    before = signal.getsignal(signal.SIGINT)
    for installed in (pn.SignalHandlerOptions.NO, pn.SignalHandlerOptions.ALL):
        monkeypatch.setattr(pn, 'get_current_signal_handlers_options', lambda: installed)
        with pytest.raises(Stop):
            pn.main(command)
        assert signal.getsignal(signal.SIGINT) is before
    ours, theirs = seen
    assert ours is not signal.default_int_handler and callable(ours)
    ours(signal.SIGINT, None)  # no KeyboardInterrupt
    assert shutdowns
    with pytest.raises(KeyboardInterrupt):  # a second Ctrl-C: out of a stuck callback
        ours(signal.SIGINT, None)
    # rclpy's handlers, installed by main()'s init on top of ours, are taken off after it
    # (else they kept ours: Ctrl-C reached no later rclpy in the process); where rclpy's
    # handlers were there before main(), it leaves signals alone
    assert uninstalled == [1] and theirs is before


@pytest.mark.parametrize('executor', ['events', 'single_threaded'])
def test_node_stops_on_sigterm_with_either_executor(ros_domain_id, executor):
    env = ros_env(ros_domain_id)
    env['PYTHONPATH'] = str(ROOT) + os.pathsep + env.get('PYTHONPATH', '')
    env.pop('COMPLIANCE_PLANNER_EXECUTOR', None)
    proc = subprocess.Popen(node_command() + ['-p', f'publish.executor:={executor}'], env=env,
                            cwd=str(ROOT), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    try:
        for line in proc.stdout:  # up: it logs its fingers once spinning is next
            if 'planning for fingers' in line:
                break
        time.sleep(0.5)
        assert proc.poll() is None
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=5) == 0
        assert time.monotonic() - t0 < 2.0
    finally:
        stop_process(proc)


def test_timer_mode_publishes_at_its_rate_under_the_events_executor(ros_domain_id):
    """The publish timer fires under the default executor (spin_once loop): about 50 Hz."""
    from compliance_planner.demo import PHASE_SPRINGS, realisable_stiffness, scenario_grasp
    import compliance_planner.conversions as conv
    from compliance_planner.parameters import build_core, read_parameter_file
    from geometry_msgs.msg import Pose, PoseArray
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    env = ros_env(ros_domain_id)
    env['PYTHONPATH'] = str(ROOT) + os.pathsep + env.get('PYTHONPATH', '')
    env.pop('COMPLIANCE_PLANNER_EXECUTOR', None)
    proc = subprocess.Popen(node_command() + ['-p', 'publish.mode:=timer', '-p',
                                              'publish.rate:=50.0', '-p', 'timeouts.input:=0.0'],
                            env=env, cwd=str(ROOT), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    core, hand, _ = build_core(read_parameter_file(CONFIG))
    grasp = scenario_grasp(hand)
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node('timer_driver', context=ctx, use_global_arguments=False)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        count = [0]
        node.create_subscription(Float64MultiArray, 'compliance_planner/achieved_stiffness',
                                 lambda _m: count.__setitem__(0, count[0] + 1), 10)
        pub_js = node.create_publisher(JointState, 'joint_states', 10)
        pub_c = node.create_publisher(PoseArray, 'contacts', 1)
        pub_d = node.create_publisher(Float64MultiArray, 'desired_stiffness', 1)

        def spin(seconds):
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                ex.spin_once(timeout_sec=0.01)

        end = time.monotonic() + 20.0
        while pub_d.get_subscription_count() == 0 and time.monotonic() < end:
            spin(0.05)
        contacts = PoseArray()
        contacts.header.frame_id = 'palm_link'
        conv.fill_poses(contacts.poses, Pose, grasp['positions'], grasp['quaternions'])
        desired = Float64MultiArray()
        desired.data = conv.to_double_array(
            realisable_stiffness(grasp, PHASE_SPRINGS[0], core.config.default_center))
        js = JointState(name=grasp['joint_names'], position=grasp['joint_positions'])
        end = time.monotonic() + 10.0
        while count[0] == 0 and time.monotonic() < end:
            pub_js.publish(js)
            pub_c.publish(contacts)
            pub_d.publish(desired)
            spin(0.1)
        assert count[0] > 0, 'no output in timer mode'
        start, t0 = count[0], time.monotonic()
        spin(2.0)
        rate = (count[0] - start) / (time.monotonic() - t0)
        # publish.rate 50 Hz with unchanged inputs: the timer fires steadily, never faster (a wide
        # lower bound: the machines are shared)
        assert 20.0 <= rate <= 60.0, rate
        node.destroy_node()
        ex.shutdown()
    finally:
        rclpy.try_shutdown(context=ctx)
        stop_process(proc)


def test_help_and_missing_parameter_file(ros_domain_id):
    """``--help`` prints the usage without starting ROS; no parameter file is a clear error."""
    env = ros_env(ros_domain_id)
    env['PYTHONPATH'] = str(ROOT) + os.pathsep + env.get('PYTHONPATH', '')
    command = node_command()[:-3]  # without --ros-args --params-file CONFIG
    shown = subprocess.run([*command, '--help'], env=env, cwd=str(ROOT), capture_output=True,
                           text=True, timeout=60)
    assert shown.returncode == 0, shown.stderr
    assert shown.stdout.startswith('usage: compliance_planner_node --ros-args --params-file')
    assert 'docs/node.md' in shown.stdout and not shown.stderr
    for bare_command in (command, [sys.executable, '-m', 'compliance_planner.node_entry']):
        # (python -m of the entry point module runs it too; it did nothing, exit 0)
        bare = subprocess.run(bare_command, env=env, cwd=str(ROOT), capture_output=True,
                              text=True, timeout=60)
        assert bare.returncode == 1, bare_command
        assert 'hand.fingers is not set: start the node with a parameter file' in bare.stderr
        assert 'Traceback' not in bare.stderr + bare.stdout
    # in a namespace the file's key compliance_planner: no longer names the node: said how
    spaced = subprocess.run([*node_command(), '-r', '__ns:=/hand'], env=env, cwd=str(ROOT),
                            capture_output=True, text=True, timeout=60)
    assert spaced.returncode == 1
    assert (f'compliance_planner_node: /hand/compliance_planner: parameter file {CONFIG} has '
            'no key for this node (/hand/compliance_planner): its keys are '
            "'compliance_planner'; a bare compliance_planner: applies only to the node at the "
            'root; write /hand/compliance_planner: or /**:') in spaced.stderr, spaced.stderr
    # values out of range or of another type: every reason at once, without a traceback
    for overrides, words in (
            (['timeouts.input:=-5.0'], ('timeouts.input', '3600', '-5')),
            (['timeouts.input:=abc'], ('timeouts.input', 'expected a double', 'abc')),
            (['planner.spring_max:=-5.0', 'limits.max_deflection:=0.0'],
             ("'planner.spring_max': must be within [0, 1e+06]; got -5",
              "'limits.max_deflection': must be > 0; got 0"))):
        bad = subprocess.run([*node_command(), *(a for o in overrides for a in ('-p', o))],
                             env=env, cwd=str(ROOT), capture_output=True, text=True,
                             timeout=60)
        assert bad.returncode == 1, bad.stderr
        assert 'Traceback' not in bad.stderr + bad.stdout, bad.stderr
        assert 'compliance_planner_node: /compliance_planner: invalid parameter' in bad.stderr
        assert all(w in bad.stderr for w in words), bad.stderr
    # a parameter file that is not there, and valid values that do not go together
    command = node_command()
    missing = subprocess.run([*command[:-1], str(ROOT / 'config' / 'allegro_rigth.yaml')],
                             env=env, cwd=str(ROOT), capture_output=True, text=True, timeout=60)
    assert missing.returncode == 1
    assert missing.stderr.strip() == ('compliance_planner_node: cannot read the parameter file '
                                      f"{ROOT / 'config' / 'allegro_rigth.yaml'}: no such file")
    crossed = subprocess.run([*command, '-p', 'planner.spring_min:=2500.0'], env=env,
                             cwd=str(ROOT), capture_output=True, text=True, timeout=60)
    assert crossed.returncode == 1
    assert 'Traceback' not in crossed.stderr + crossed.stdout, crossed.stderr
    assert ("parameter 'planner.spring_min' must be <= planner.spring_max (2000); got 2500"
            in crossed.stderr), crossed.stderr


def test_arguments_outside_ros_args_and_repeated_keys_are_refused(ros_domain_id, tmp_path):
    """A --params-file before --ros-args, a stray argument, a repeated key: a clear error."""
    env = ros_env(ros_domain_id)
    env['PYTHONPATH'] = str(ROOT) + os.pathsep + env.get('PYTHONPATH', '')
    command = node_command()[:-3]  # without --ros-args --params-file CONFIG
    for stray in (['--params-file', str(CONFIG)], ['--foo', *node_command()[-3:]]):
        run = subprocess.run([*command, *stray], env=env, cwd=str(ROOT), capture_output=True,
                             text=True, timeout=60)
        assert run.returncode == 1, run.stderr
        assert 'Traceback' not in run.stderr + run.stdout, run.stderr
        assert f'unrecognized arguments: {stray[0]}' in run.stderr, run.stderr
        assert 'go after --ros-args' in run.stderr
    # rcl's parser would keep the second base_frame silently
    text = CONFIG.read_text()
    line = next(x for x in text.splitlines() if x.strip().startswith('base_frame:'))
    twice = tmp_path / 'twice.yaml'
    twice.write_text(text.replace(line + '\n', line + '\n' + line + '\n', 1))
    run = subprocess.run([*command, '--ros-args', '--params-file', str(twice)], env=env,
                         cwd=str(ROOT), capture_output=True, text=True, timeout=60)
    assert run.returncode == 1, run.stderr
    assert f'parameter file {twice}: ' in run.stderr and "duplicate key 'base_frame'" in (
        run.stderr), run.stderr


@pytest.mark.parametrize('delay', [0.05, 0.3, 0.8, 1.5])
def test_ctrl_c_during_start_up_ends_quietly(ros_domain_id, delay):
    """SIGINT while the node imports, initializes or builds: exit 0 without a traceback."""
    env = ros_env(ros_domain_id)
    env['PYTHONPATH'] = str(ROOT) + os.pathsep + env.get('PYTHONPATH', '')
    proc = subprocess.Popen(node_command(), env=env, cwd=str(ROOT), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        out = proc.communicate(timeout=60)[0]
    finally:
        stop_process(proc)
    if 'Traceback' in out and not any(f'{os.sep}compliance_planner{os.sep}{m}' in out
                                      for m in ('node_entry.py', 'planner_node.py')):
        # the interpreter itself was still starting (its site imports, the ROS wheels'
        # bootstrapper): no code of the package had run, nothing of ours to test
        pytest.skip('SIGINT arrived before the entry point ran')
    assert 'Traceback' not in out and 'Error' not in out, out
    assert proc.returncode == 0, out


def test_misspelt_parameter_is_warned_about_at_start(ros_domain_id):
    """A misspelt name is ignored by rclpy (undeclared): the node warns about it."""
    env = ros_env(ros_domain_id)
    env['PYTHONPATH'] = str(ROOT) + os.pathsep + env.get('PYTHONPATH', '')
    proc = subprocess.Popen([*node_command(), '-p', 'gains.null_space_stifness:=0.1'], env=env,
                            cwd=str(ROOT), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    lines = []
    try:
        end = time.monotonic() + 60.0
        while time.monotonic() < end:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            if 'planning for fingers' in line:
                break
    finally:
        stop_process(proc)
    text = ''.join(lines)
    assert 'planning for fingers' in text, text  # it starts all the same
    assert ('[WARN]' in text and 'unknown parameters, ignored (their defaults are used): '
            "'gains.null_space_stifness' (did you mean 'gains.null_space_stiffness'?)"
            in text), text


def test_demo_with_a_bad_config_stops_before_starting_the_node(tmp_path, monkeypatch, capsys):
    """``demo --config`` of a missing or invalid file: a one-line error, exit 2, no node."""
    from compliance_planner import demo

    def no_node(*args, **kwargs):
        raise AssertionError('the demo started the node')
    monkeypatch.setattr(demo.subprocess, 'Popen', no_node)
    bad = tmp_path / 'bad.yaml'
    bad.write_text('compliance_planner:\n  ros__parameters:\n    hand:\n      fingers: [index]\n')
    for config in (tmp_path / 'nope.yaml', bad):
        assert demo.main(['--config', str(config), '--domain-id', '9']) == 2
        err = capsys.readouterr().err
        assert err.startswith('compliance_planner demo: error: ') and err.count('\n') == 1, err
        assert str(config) in err or 'parameter' in err, err


@pytest.mark.parametrize('sim_time', [False, True])
def test_the_console_shows_a_rejected_input(ros_domain_id, sim_time):
    """
    A contacts message in an unknown frame: an ERROR line on the node's console, once.

    It was on /diagnostics only, which a node started by hand without ros2cli does not show.
    Then good contacts: the planner's status changes level, logged too (from one call site
    for all levels, rclpy's logger raised at the second line, and the node rejected the
    good message: "Logger severity cannot be changed between calls"). On a simulated clock
    that does not run (no /clock), too: the second counts on the console's clock (on the
    node's, the first line held every later change back), and a change held back is logged
    by a steady-clock timer (the diagnostics timer does not run on a paused clock).
    """
    from geometry_msgs.msg import Pose, PoseArray
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    env = ros_env(ros_domain_id)
    env['PYTHONPATH'] = str(ROOT) + os.pathsep + env.get('PYTHONPATH', '')
    proc = subprocess.Popen(node_command() + ['-p', f'use_sim_time:={str(sim_time).lower()}'],
                            env=env, cwd=str(ROOT), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        for line in proc.stdout:  # up: it logs its fingers once spinning is next
            if 'planning for fingers' in line:
                break
        node = rclpy.create_node('console_driver', context=ctx, use_global_arguments=False)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        pub = node.create_publisher(PoseArray, 'contacts', 1)
        end = time.monotonic() + 20.0
        while pub.get_subscription_count() == 0 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        msg = PoseArray()
        msg.header.frame_id = 'base_link'
        msg.poses = [Pose() for _ in range(4)]
        for _ in range(5):
            pub.publish(msg)
            ex.spin_once(timeout_sec=0.1)
        time.sleep(0.3)  # within the second: held back, then logged by the steady timer
        msg.header.frame_id = 'palm_link'
        for p in msg.poses:
            p.position.x = 0.05
        for _ in range(3):
            pub.publish(msg)
            ex.spin_once(timeout_sec=0.1)
        time.sleep(2.5)
        node.destroy_node()
        ex.shutdown()
    finally:
        rclpy.try_shutdown(context=ctx)
        proc.send_signal(signal.SIGINT)
        out = proc.communicate(timeout=10)[0]
        stop_process(proc)
    lines = out.splitlines()
    errors = [ln for ln in lines if "unknown frame 'base_link'" in ln]
    assert len(errors) == 1, out
    assert '[ERROR]' in errors[0] and 'compliance_planner: planner: ' in errors[0], errors
    assert 'Logger severity' not in out and 'failed' not in out, out
    after = lines[lines.index(errors[0]) + 1:]
    assert any('compliance_planner: planner: ' in ln and '[ERROR]' not in ln
               for ln in after), out


#: A fake planner_node (SOURCE), imported by the entry point's main().
_FAKE_IMPORT = """
import importlib.abc, importlib.util, sys
class Finder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    def find_spec(self, name, path, target=None):
        if name == 'compliance_planner.planner_node':
            return importlib.util.spec_from_loader(name, self)
    def create_module(self, spec):
        return None
    def exec_module(self, module):
        exec(SOURCE, module.__dict__)
sys.meta_path.insert(0, Finder())
from compliance_planner.node_entry import main
sys.exit(main())
"""

#: A planner_node whose import is hit by a Ctrl-C, which the import turns into an ImportError
#: (as numpy's C import of datetime does).
_INTERRUPTED_IMPORT = """
import os, signal
try:
    os.kill(os.getpid(), signal.SIGINT)
    for _ in range(100000):
        pass
except KeyboardInterrupt as exc:
    raise ImportError('PyCapsule_Import could not import module "datetime"') from exc
def main():
    return 5
"""


def _fake_entry(source: str) -> list[str]:
    """Return the command running node_entry.main() over a planner_node of ``source``."""
    return [sys.executable, '-c', f'SOURCE = {source!r}\n' + _FAKE_IMPORT]


def test_ctrl_c_inside_an_extensions_import_ends_quietly():
    """
    A Ctrl-C that a C extension's import turns into an ImportError: exit 0, no traceback.

    make test once saw it at 0.05 s: numpy's import of datetime, interrupted, raised
    "PyCapsule_Import could not import module datetime", which the entry point did not take
    for a Ctrl-C. It now holds the Ctrl-C back until the imports are done.
    """
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get('PYTHONPATH', ''))
    run = subprocess.run(_fake_entry(_INTERRUPTED_IMPORT), env=env, cwd=str(ROOT),
                         capture_output=True, text=True, timeout=60)
    assert 'Traceback' not in run.stderr, run.stderr
    assert run.returncode == 0, run.stderr


def test_a_second_ctrl_c_gets_through_an_import_that_hangs():
    """The first Ctrl-C in the imports is held back; a second ends the process (quietly)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get('PYTHONPATH', ''))
    proc = subprocess.Popen(_fake_entry('import time\ntime.sleep(60)\n'), env=env,
                            cwd=str(ROOT), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        time.sleep(1.5)
        proc.send_signal(signal.SIGINT)
        time.sleep(0.5)
        assert proc.poll() is None  # held back
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=20)
        assert time.monotonic() - t0 < 10.0
        assert proc.returncode == 0 and 'Traceback' not in err, err
    finally:
        stop_process(proc)


def test_the_entry_point_off_the_main_thread_or_after_rclpy_leaves_signals_alone(
        monkeypatch):
    """In a thread, signal.signal raises; where rclpy is imported, its handlers may be in."""
    import threading
    import compliance_planner.node_entry as entry
    import compliance_planner.planner_node as planner_node
    monkeypatch.setattr(planner_node, 'main', lambda: 7)
    results = []
    with monkeypatch.context() as m:  # as the console script: rclpy not imported yet
        m.delitem(sys.modules, 'rclpy')
        thread = threading.Thread(target=lambda: results.append(entry.main()))
        thread.start()
        thread.join(10)
    assert results == [7]  # (signal.signal raised ValueError there)
    before = signal.getsignal(signal.SIGINT)
    calls = []
    monkeypatch.setattr(signal, 'signal', lambda *a: calls.append(a))
    assert entry.main() == 7 and calls == [] and signal.getsignal(signal.SIGINT) is before


def test_a_parameter_file_with_no_key_for_the_node_stops_it_naming_the_file(
        ros_domain_id, tmp_path):
    """
    A preset keyed for the node at the root, given to the node in a namespace: refused.

    rcl drops such a file without a word. Before, the left hand's node (the hand file keyed
    /**, the bundled left preset after it with its bare key) ran on the right hand's URDF:
    joint gains up to 71 % off with the status OK (found by an audit of a two-hand setup).
    Start-up errors name the node (two hands started together).
    """
    env = ros_env(ros_domain_id)
    env['PYTHONPATH'] = str(ROOT) + os.pathsep + env.get('PYTHONPATH', '')
    hand = tmp_path / 'hand.yaml'
    hand.write_text(CONFIG.read_text().replace('\ncompliance_planner:\n', '\n/**:\n', 1))
    preset = ROOT / 'config' / 'presets' / 'allegro_left.yaml'
    rec = tmp_path / 'rec.mcap'  # refused before anything is made: no recording file
    command = [*node_command()[:-1], str(hand), '--params-file', str(preset),
               '-r', '__ns:=/left_hand', '-p', f'record.path:={rec}']
    run = subprocess.run(command, env=env, cwd=str(ROOT), capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 1, run.stderr
    assert 'Traceback' not in run.stderr + run.stdout, run.stderr
    assert (f'compliance_planner_node: /left_hand/compliance_planner: parameter file {preset} '
            'has no key for this node (/left_hand/compliance_planner): its keys are '
            "'compliance_planner'; a bare compliance_planner: applies only to the node at the "
            'root') in run.stderr, run.stderr
    assert not rec.exists()
    # an error of the node's own (the URDF is not there) names it too
    urdf = subprocess.run([*node_command(), '-r', '__ns:=/right_hand', '--params-file',
                           str(hand), '-p', 'hand.urdf_path:=/nope.urdf'], env=env,
                          cwd=str(ROOT), capture_output=True, text=True, timeout=60)
    assert urdf.returncode == 1
    assert 'compliance_planner_node: /right_hand/compliance_planner: ' in urdf.stderr, \
        urdf.stderr
    # an empty file sets nothing: no error (the node runs; stopped once it plans)
    empty_file = tmp_path / 'empty.yaml'
    empty_file.write_text('# nothing here\n')
    proc = subprocess.Popen([*node_command(), '--params-file', str(empty_file)], env=env,
                            cwd=str(ROOT), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    try:
        line = ''
        end = time.monotonic() + 60.0
        while time.monotonic() < end and 'planning for fingers' not in line:
            line = proc.stdout.readline()
            if not line:
                break
        assert 'planning for fingers' in line, line
    finally:
        stop_process(proc)
    # a bad remap rule is no empty -p value: no hint about one
    remap = subprocess.run([*node_command(), '-r', 'joint_states:='], env=env, cwd=str(ROOT),
                           capture_output=True, text=True, timeout=60)
    assert remap.returncode == 1 and 'invalid ROS arguments' in remap.stderr, remap.stderr
    assert 'empty value' not in remap.stderr and 'Traceback' not in remap.stderr
    # an empty value (rcl cannot parse name:=): said so, not a traceback
    empty = subprocess.run([*node_command(), '-p', 'record.path:='], env=env, cwd=str(ROOT),
                           capture_output=True, text=True, timeout=60)
    assert empty.returncode == 1 and 'Traceback' not in empty.stderr, empty.stderr
    assert ('compliance_planner_node: invalid ROS arguments: Failed to parse ROS arguments: '
            "Couldn't parse parameter override rule: '-p record.path:=' (an empty value is "
            "written name:='')") in empty.stderr, empty.stderr
