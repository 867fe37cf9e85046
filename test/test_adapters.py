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

"""Each adapter against a stand-in node written here (private rclpy Context per test)."""

import dataclasses
import math
from pathlib import Path
import time

from compliance_planner.adapters import (
    adapter_names, allegro_digits, FingerCommand, joint_bounds_from_parameters, JointMap,
    WAITING,
)
from compliance_planner.errors import InputError
from compliance_planner.finger_kinematics import flatten_parameters
import numpy as np
from numpy.testing import assert_allclose
import pytest
import yaml

rclpy = pytest.importorskip('rclpy')

ROOT = Path(__file__).resolve().parent.parent
PRESETS = ROOT / 'config' / 'presets'


def _params(*files) -> dict:
    out = {}
    for f in files:
        data = yaml.safe_load(Path(f).read_text())
        out.update(flatten_parameters(data['compliance_planner']['ros__parameters']))
    return out


ALLEGRO = _params(ROOT / 'config' / 'allegro_right.yaml')
FINGERS = {f: tuple(ALLEGRO[f'hand.{f}.joints']) for f in ALLEGRO['hand.fingers']}


#: The gains in force before the first command, which the topic adapters require.
INITIAL_GAINS = {f'output.{a}.initial_{g}': 0.0 for a in ('ros2_control', 'cartesian')
                 for g in ('stiffness', 'damping')}


def _command(finger, k_diag, d_diag, *, K_f=None, D_f=None):
    n = len(FINGERS[finger])
    k = np.broadcast_to(np.asarray(k_diag, float), (n,)).copy()
    d = np.broadcast_to(np.asarray(d_diag, float), (n,)).copy()
    return FingerCommand(finger=finger, joints=FINGERS[finger], joint_stiffness=np.diag(k),
                         joint_damping=np.diag(d), joint_stiffness_diagonal=k,
                         joint_damping_diagonal=d,
                         fingertip_stiffness=np.eye(3) * 100.0 if K_f is None else K_f,
                         fingertip_damping=np.eye(3) * 0.5 if D_f is None else D_f)


def _stiffness_layout(stiffness_rate_max=None):
    """Return ros2_control's stiffness layout from 0.5 N*m/rad, no damping (and a rate)."""
    values = {**ALLEGRO, 'output.ros2_control.layout': 'stiffness',
              'output.ros2_control.initial_stiffness': 0.5,
              'output.ros2_control.initial_damping': 0.0}
    if stiffness_rate_max is not None:
        values['output.safety.stiffness_rate_max'] = stiffness_rate_max
    return values


@pytest.fixture
def ros(ros_domain_id):
    """Yield (context, executor, make_node); everything is torn down afterwards."""
    from rclpy.executors import SingleThreadedExecutor
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    nodes = []

    def make_node(name, **kwargs):
        node = rclpy.create_node(name, context=ctx, **kwargs)
        ex.add_node(node)
        nodes.append(node)
        return node

    try:
        yield ctx, ex, make_node
    finally:
        for n in nodes:
            ex.remove_node(n)
            n.destroy_node()
        ex.shutdown()
        rclpy.try_shutdown(context=ctx)


def _spin_until(ex, cond, timeout=5.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.02)
        if cond():
            return True
    return False


def _wait_matched(ex, node, *topics):
    """Spin until node's publishers of these topics are matched to a subscription each."""
    names = {'/' + t.lstrip('/') for t in topics}

    def matched():
        pubs = [p for p in node.publishers if p.topic_name in names]
        return len(pubs) >= len(names) and all(p.get_subscription_count() for p in pubs)
    assert _spin_until(ex, matched), topics


def _recorder(node, topic, qos=10):
    from std_msgs.msg import Float64MultiArray
    got = []
    node.create_subscription(Float64MultiArray, topic, lambda m: got.append(list(m.data)), qos)
    return got


# --- shared pieces (no ROS) ---------------------------------------------------------------

def test_presets_map_every_allegro_joint():
    hand_joints = [j for js in FINGERS.values() for j in js]
    for name in ('allegro_ros1_naming', 'allegro_ros2_naming'):
        m = JointMap.from_parameters(_params(PRESETS / f'{name}.yaml'), hand_joints)
        assert sorted(m.planner) == sorted(hand_joints), name
    m = JointMap.from_parameters(_params(PRESETS / 'allegro_ros2_naming.yaml'), hand_joints)
    # ROS 2 naming: finger digit 0 thumb, 1 index, 2 middle, 3 ring; joint digit base to tip
    for finger, digit in (('thumb', 0), ('index', 1), ('middle', 2), ('ring', 3)):
        for i, j in enumerate(FINGERS[finger]):
            assert allegro_digits(m.to_driver(j)) == (digit, i), (finger, j)
    assert m.driver[0] == 'ah_joint00'  # thumb first
    left = _params(ROOT / 'config' / 'allegro_right.yaml', PRESETS / 'allegro_left.yaml')
    assert left['hand.urdf_path'].endswith('allegro_left_hand.urdf')
    assert left['hand.index.joints'] == ALLEGRO['hand.index.joints']


def test_left_preset_loads_as_a_hand():
    pytest.importorskip('pinocchio')
    from compliance_planner.finger_kinematics import load_hand
    params = _params(ROOT / 'config' / 'allegro_right.yaml', PRESETS / 'allegro_left.yaml')
    hand = load_hand(params)
    assert hand.finger_names == ('index', 'middle', 'ring', 'thumb')


def test_joint_map_and_names_are_checked():
    with pytest.raises(InputError, match='twice'):
        JointMap(('a', 'b'), ('x', 'x'))
    with pytest.raises(InputError, match='not finger joints'):
        JointMap.from_parameters({'output.joint_map.planner': ['nope'],
                                  'output.joint_map.driver': ['x']}, ['a'])
    with pytest.raises(InputError, match='not an Allegro'):
        allegro_digits('joint_0.0')
    with pytest.raises(InputError, match='unknown adapter'):
        adapter_names({'output.adapter': ['ros2_control', 'shadow']})
    b = joint_bounds_from_parameters(ALLEGRO, 'thumb', 4)
    assert_allclose(b.stiffness_max, 12.0)  # from limits.thumb.joint_stiffness_max


def test_the_default_safety_parameters_ramp_from_the_gains_in_force():
    """With the schema's defaults, no adapter sends a step on activation or on a new plan."""
    from compliance_planner.adapters.cartesian import _rate
    from compliance_planner.gain_safety import GainRamp
    from compliance_planner.parameters import parameter_specs, with_defaults
    values = with_defaults(dict(ALLEGRO), parameter_specs(ALLEGRO['hand.fingers']))
    b = joint_bounds_from_parameters(values, 'index', 4)
    for rates in (b.stiffness_rate_max, b.damping_rate_max):
        assert np.all(np.isfinite(rates)) and np.all(rates > 0.0)
    ramp = GainRamp(b)
    ramp.activate(np.full(4, 0.5), np.full(4, 0.01), now=0.0)  # the gains in force
    target_k, target_d = np.asarray(ALLEGRO['limits.index.joint_stiffness_max']), np.full(4, 0.4)
    prev, now = ramp.current, 0.0
    for _ in range(3):  # a step target, pushed at 50 Hz: moved by rate x dt each time
        now += 0.02
        g = ramp.step(target_k, target_d, now=now)
        assert np.all(np.abs(g.stiffness - prev[0]) <= b.stiffness_rate_max * 0.02 * (1 + 1e-12))
        assert np.all(np.abs(g.damping - prev[1]) <= b.damping_rate_max * 0.02 * (1 + 1e-12))
        assert np.all(g.stiffness < target_k) and np.all(g.damping < target_d)  # not there yet
        prev = (g.stiffness, g.damping)
    for name in ('stiffness_rate_max', 'damping_rate_max'):  # the Cartesian adapter's too
        assert np.isfinite(_rate(values, f'output.cartesian.{name}'))


# --- ros2_control -------------------------------------------------------------------------

def test_ros2_control_whole_hand_in_the_controller_order(ros):
    from compliance_planner.adapters.ros2_control import Ros2ControlAdapter
    _, ex, make_node = ros
    values = {**ALLEGRO, **_params(PRESETS / 'allegro_ros2_naming.yaml'),
              'output.ros2_control.layout': 'interleaved',
              'output.ros2_control.stiffness_scale': 2.0,
              'output.ros2_control.initial_stiffness': 1.0,
              'output.ros2_control.initial_damping': 0.01,
              'output.safety.stiffness_rate_max': 1000.0}  # large: reach in one push
    planner = make_node('compliance_planner')
    controller = make_node('stand_in_controller')
    got = _recorder(controller, 'joint_gain_controller/commands')
    adapter = Ros2ControlAdapter(planner, values, FINGERS)
    assert adapter.status().message == WAITING  # nothing published yet: not 'gains published'
    _wait_matched(ex, planner, 'joint_gain_controller/commands')
    gains = {'index': 3.0, 'middle': 4.0, 'ring': 5.0, 'thumb': 6.0}
    cmds = [_command(f, k, 0.02) for f, k in gains.items()]
    adapter.push(cmds, now=0.0)   # activation: the gains in force
    adapter.push(cmds, now=1.0)   # 1 s later: at the target
    assert _spin_until(ex, lambda: len(got) >= 2)
    first, last = np.array(got[0]), np.array(got[-1])
    assert first.size == last.size == 32
    # first message = the configured gains in force, scaled; no step
    assert_allclose(first[0::2], 2.0 * 1.0)
    assert_allclose(first[1::2], 0.01)
    # controller order is thumb, index, middle, ring (ah_joint00 ... ah_joint33)
    assert_allclose(last[0::2], 2.0 * np.repeat([6.0, 3.0, 4.0, 5.0], 4))
    assert_allclose(last[1::2], 0.02)
    assert adapter.status().level == 0
    assert adapter.status().message == 'gains published'
    adapter.close()


@pytest.mark.parametrize('form', ['diagonal', 'matrix'])
def test_ros2_control_whole_hand_keeps_the_gains_in_force_of_a_finger_not_commanded(ros, form):
    # a finger with no command yet (its damping withheld since the start: modal damping of
    # links without <inertial>) was sent K = D = 0 in the whole-hand message, a step to a limp
    # finger on activation, for as long as it got none (found by a review)
    from compliance_planner.adapters.ros2_control import Ros2ControlAdapter
    _, ex, make_node = ros
    values = {**ALLEGRO, 'output.ros2_control.gains': form,
              'output.ros2_control.initial_stiffness': 3.0,
              'output.ros2_control.initial_damping': 0.1,
              'output.safety.stiffness_rate_max': 1000.0,
              'output.safety.damping_rate_max': 1000.0}
    planner = make_node('compliance_planner')
    controller = make_node('stand_in_controller')
    got = _recorder(controller, 'joint_gain_controller/commands')
    adapter = Ros2ControlAdapter(planner, values, FINGERS)
    _wait_matched(ex, planner, 'joint_gain_controller/commands')
    cmds = [_command(f, 5.0, 0.2) for f in ('index', 'middle', 'ring')]  # no thumb
    adapter.push(cmds, now=0.0)
    adapter.push(cmds, now=1.0)
    assert _spin_until(ex, lambda: len(got) >= 2)
    thumb = [i for i, (_, f, _) in enumerate(adapter._slots) if f == 'thumb']
    n = len(adapter._slots)
    for msg in got:
        data = np.array(msg)  # stiffness_damping: K then D
        if form == 'diagonal':
            K, D = data[:n], data[n:]
        else:
            K, D = data[:n * n].reshape(n, n), data[n * n:].reshape(n, n)
            assert_allclose(K[np.ix_(thumb, thumb)], 3.0 * np.eye(len(thumb)))
            assert_allclose(D[np.ix_(thumb, thumb)], 0.1 * np.eye(len(thumb)))
            K, D = np.diag(K), np.diag(D)
        assert_allclose(K[thumb], 3.0)
        assert_allclose(D[thumb], 0.1)
    others = [i for i in range(n) if i not in thumb]
    last = np.array(got[-1])
    assert_allclose((last[:n] if form == 'diagonal' else np.diag(
        last[:n * n].reshape(n, n)))[others], 5.0)
    adapter.close()


def test_ros2_control_ramp_starts_when_a_controller_subscribes(ros):
    # a controller spawned after the planner (the usual bring-up order) got the ramp's end
    # as its first message, 8.0 against the 0.5 in force (found by a review); now its first
    # message is the gains in force, sent by the ramp timer as soon as it listens, and the
    # ramp starts then
    from compliance_planner.adapters.ros2_control import Ros2ControlAdapter
    _, ex, make_node = ros
    values = _stiffness_layout(1.0)  # at most 1.0 per s
    planner = make_node('compliance_planner')
    adapter = Ros2ControlAdapter(planner, values, FINGERS)
    topic = 'joint_gain_controller/commands'
    cmds = [_command(f, 8.0, 0.0) for f in FINGERS]

    def now():
        return planner.get_clock().now().nanoseconds * 1e-9

    for _ in range(20):  # plans, no controller
        adapter.push(cmds, now=now())
        ex.spin_once(timeout_sec=0.01)
    st = adapter.status()
    assert st.level == 1 and topic in st.message, st
    controller = make_node('stand_in_controller')
    got = _recorder(controller, topic)
    _wait_matched(ex, planner, topic)
    assert _spin_until(ex, lambda: got)  # the timer, no new plan
    assert_allclose(got[0], 0.5)  # the gains in force
    assert adapter.status().level == 0
    for _ in range(10):
        adapter.push(cmds, now=now())
        ex.spin_once(timeout_sec=0.01)
    assert _spin_until(ex, lambda: len(got) >= 5)
    steps = np.abs(np.diff(np.array(got), axis=0))
    assert steps.max() <= 1.0 * 0.02 * (1 + 1e-6), steps.max()  # rate x ramp timer period
    assert np.array(got)[-1].min() > 0.5
    adapter.close()


@pytest.mark.parametrize('mode', ['whole_hand', 'per_finger'])
def test_ros2_control_separate_feeds_two_forward_command_controllers(ros, mode):
    """Layout separate: the stiffness and the damping each on its own topic, n values each."""
    from compliance_planner.adapters.ros2_control import Ros2ControlAdapter
    _, ex, make_node = ros
    values = {**ALLEGRO, **INITIAL_GAINS, 'output.ros2_control.layout': 'separate',
              'output.ros2_control.mode': mode,
              'output.safety.stiffness_rate_max': 0.0, 'output.safety.damping_rate_max': 0.0}
    planner = make_node('compliance_planner')
    controller = make_node('stand_in_controllers')
    prefix = 'joint' if mode == 'whole_hand' else 'index'
    got_k = _recorder(controller, f'{prefix}_stiffness_controller/commands')
    got_d = _recorder(controller, f'{prefix}_damping_controller/commands')
    adapter = Ros2ControlAdapter(planner, values, FINGERS)
    _wait_matched(ex, planner, f'{prefix}_stiffness_controller/commands',
                  f'{prefix}_damping_controller/commands')
    gains = {'index': 3.0, 'middle': 4.0, 'ring': 5.0, 'thumb': 6.0}
    cmds = [_command(f, k, 0.01 * k) for f, k in gains.items()]
    adapter.push(cmds, now=0.0)  # activation: the gains in force (0 here)
    adapter.push(cmds, now=1.0)
    assert _spin_until(ex, lambda: len(got_k) >= 2 and len(got_d) >= 2)
    assert_allclose(got_k[0], 0.0)
    assert_allclose(got_d[0], 0.0)
    if mode == 'whole_hand':  # the joint map's order: index, middle, ring, thumb
        want = np.repeat([3.0, 4.0, 5.0, 6.0], 4)
    else:
        want = np.full(4, 3.0)
    assert_allclose(got_k[-1], want)
    assert_allclose(got_d[-1], 0.01 * want)
    adapter.close()


def test_ros2_control_per_finger_matrix_ramps_without_step(ros):
    from compliance_planner.adapters.ros2_control import Ros2ControlAdapter
    _, ex, make_node = ros
    values = {**ALLEGRO, 'output.ros2_control.mode': 'per_finger',
              'output.ros2_control.gains': 'matrix',
              'output.ros2_control.layout': 'stiffness',
              'output.ros2_control.initial_stiffness': 0.0,
              'output.ros2_control.initial_damping': 0.0,
              'output.safety.stiffness_rate_max': 10.0, 'output.ramp_rate': 10.0}
    planner = make_node('compliance_planner')  # (pushes every 0.1 s stand in for its timer)
    controller = make_node('stand_in_controller')
    got = _recorder(controller, 'index_gain_controller/commands')
    adapter = Ros2ControlAdapter(planner, values, FINGERS)
    _wait_matched(ex, planner, 'index_gain_controller/commands')
    K = np.array([[4.0, 1.0, 0.0, 0.0], [1.0, 3.0, 0.5, 0.0],
                  [0.0, 0.5, 2.0, 0.2], [0.0, 0.0, 0.2, 1.0]])
    cmd = FingerCommand('index', FINGERS['index'], K, 0.01 * K, np.diag(K).copy(),
                        0.01 * np.diag(K), np.eye(3), np.eye(3))
    for i in range(6):  # step target at t = 0; pushes every 0.1 s
        adapter.push([cmd], now=0.1 * i)
    assert _spin_until(ex, lambda: len(got) >= 6)
    seq = [np.array(m).reshape(4, 4) for m in got[:6]]
    assert_allclose(seq[0], 0.0)  # initial_stiffness 0: the gains in force
    for a, b in zip(seq, seq[1:]):
        assert np.max(np.abs(b - a)) <= 10.0 * 0.1 + 1e-9  # rate x dt
        assert np.linalg.eigvalsh(b)[0] >= -1e-12
    # on the straight line to K: the largest element (4.0) moves 1.0 per 0.1 s, so after
    # k pushes the output is K * min(k / 4, 1)
    for i in range(6):
        assert_allclose(seq[i], K * min(i / 4.0, 1.0), rtol=1e-12, atol=1e-12)
    # at rest at K; a new target 3 s later ramps from K again: one timer period's move, not
    # the rate times the 3 s pause
    adapter.push([dataclasses.replace(cmd, joint_stiffness=2.0 * K)], now=3.5)
    assert _spin_until(ex, lambda: len(got) >= 7)
    assert_allclose(np.array(got[6]).reshape(4, 4), K * (1.0 + 10.0 * 0.1 / 4.0), rtol=1e-12)
    adapter.close()


# --- allegro_ros2 -------------------------------------------------------------------------

class StandInAllegroDriver:
    """Declare the driver's p_gain/d_gain parameters and record what is set."""

    def __init__(self, node, names, initial_p, initial_d, reject=()):
        self.node = node
        self.received = []
        self.reject = set(reject)
        for n in names:
            node.declare_parameter(n, initial_p if n.startswith('p_gain') else initial_d)
        node.add_on_set_parameters_callback(self._on_set)

    def _on_set(self, params):
        from rcl_interfaces.msg import SetParametersResult
        if any(p.name in self.reject for p in params):
            return SetParametersResult(successful=False, reason='above the driver limit')
        # SetParameters (not atomic) calls this once per parameter
        self.received.extend((p.name, p.value) for p in params)
        return SetParametersResult(successful=True)


def _pusher(adapter, planner):
    """Return a condition that pushes a plan (2 and 0.2 per joint) and says if it failed."""
    cmds = [_command(f, 2.0, 0.2) for f in FINGERS]

    def pushed_and_failed():
        adapter.push(cmds, now=planner.get_clock().now().nanoseconds * 1e-9)
        return adapter.status().level == 2
    return pushed_and_failed


def _allegro_names():
    out = []
    for f, label in enumerate(('Thumb', 'Index', 'Middle', 'Ring')):
        for j in range(4):
            out += [f'p_gain/{label}/ah_joint{f}{j}', f'd_gain/{label}/ah_joint{f}{j}']
    return out


def test_allegro_ros2_reads_gains_in_force_then_ramps_through_set_parameters(ros):
    from compliance_planner.adapters.allegro_ros2 import AllegroRos2Adapter
    _, ex, make_node = ros
    values = {**ALLEGRO, **_params(PRESETS / 'allegro_ros2_naming.yaml'),
              'output.allegro_ros2.node': '/dev_ah_v4',
              'output.allegro_ros2.stiffness_scale': 100.0,  # driver units per N*m/rad
              'output.allegro_ros2.damping_scale': 1000.0,
              'output.allegro_ros2.rate': 20.0,
              'output.safety.stiffness_rate_max': 2.0, 'output.safety.damping_rate_max': 1.0}
    driver_node = make_node('dev_ah_v4')
    driver = StandInAllegroDriver(driver_node, _allegro_names(), 50.0, 5.0)
    planner = make_node('compliance_planner')
    adapter = AllegroRos2Adapter(planner, values, FINGERS)
    names = adapter.parameter_names
    assert names['index'][0] == ('p_gain/Index/ah_joint10', 'd_gain/Index/ah_joint10')
    assert names['thumb'][3] == ('p_gain/Thumb/ah_joint03', 'd_gain/Thumb/ah_joint03')
    target = {'index': 3.0, 'middle': 4.0, 'ring': 5.0, 'thumb': 6.0}
    cmds = [_command(f, k, 0.02) for f, k in target.items()]
    # the node-clock time and values of each call the adapter sends: its limits are per
    # node-clock second, so a loop stalled on a loaded machine sends a larger step, not a faster
    sends = []
    send = adapter._send

    def recorded(client, req, names, done, now):
        sends.append((client is adapter._set, now, dict(names)))
        return send(client, req, names, done, now)
    adapter._send = recorded
    t0 = time.monotonic()
    while time.monotonic() - t0 < 4.0:  # the planner publishes at 50 Hz for 4 s
        adapter.push(cmds, now=planner.get_clock().now().nanoseconds * 1e-9)
        ex.spin_once(timeout_sec=0.02)
    assert driver.received, adapter.status()
    # rate limit: one GetParameters, then at most rate x time SetParameters calls
    calls = int(dict(adapter.status().values)['calls'])
    assert 2 <= calls <= 1 + 20.0 * 4.0 + 1, calls
    # ramp from the gains in force (50 / 100 = 0.5 N*m/rad), read before the first set: each
    # set moves at most rate x the node-clock time since the call before, in driver units
    seq = [v for n, v in driver.received if n == 'p_gain/Thumb/ah_joint00']
    name = 'p_gain/Thumb/ah_joint00'
    t_read = next(now for is_set, now, _ in sends if not is_set)
    sets = [(now, values[name]) for is_set, now, values in sends if is_set and name in values]
    assert [v for _, v in sets] == seq  # what the driver received, in order
    times = np.array([t_read] + [now for now, _ in sets])
    values = np.array([50.0] + seq)
    assert 50.0 < seq[0]
    assert np.all(np.diff(values) <= 100.0 * 2.0 * np.diff(times) * (1 + 1e-9) + 1e-9)
    # no step backwards: the sequence is monotone
    assert all(b >= a for a, b in zip(seq, seq[1:]))
    # the thumb (0.5 -> 6.0 N*m/rad at 2 N*m/rad/s) took 2.75 s: many small steps
    assert len(seq) >= 10, seq
    # after 4 s every joint has arrived, in driver units
    current = {n: driver_node.get_parameter(n).value for n in _allegro_names()}
    assert_allclose(current['p_gain/Index/ah_joint13'], 300.0)
    assert_allclose(current['p_gain/Thumb/ah_joint00'], 600.0)
    # damping 5 / 1000 = 0.005 -> 0.02 N*s*m/rad: arrived, in driver units
    assert_allclose(current['d_gain/Ring/ah_joint32'], 20.0)
    st = adapter.status()
    assert st.level == 0, st
    adapter.close()


def test_allegro_ros2_timer_runs_once_per_timeout_at_a_lower_rate(ros):
    from compliance_planner.adapters.allegro_ros2 import AllegroRos2Adapter
    from compliance_planner.parameters import MAX_TIMER_PERIOD_S
    _, _, make_node = ros
    base = {**ALLEGRO, **_params(PRESETS / 'allegro_ros2_naming.yaml'),
            'output.allegro_ros2.timeout': 0.3}
    planner = make_node('compliance_planner')
    for rate, period_s in ((20.0, 0.05), (1.0, 0.3), (1e-300, 0.3)):
        adapter = AllegroRos2Adapter(planner, {**base, 'output.allegro_ros2.rate': rate},
                                     FINGERS)
        # the calls stay throttled to the rate (capped at the longest timer period); the
        # timer also checks for an unanswered call, so it runs at least once per timeout
        assert adapter._period == min(1.0 / rate, MAX_TIMER_PERIOD_S)
        assert adapter._timer.timer_period_ns == int(period_s * 1e9), rate
        adapter.close()


def test_allegro_ros2_reports_a_rejected_parameter(ros):
    from compliance_planner.adapters.allegro_ros2 import AllegroRos2Adapter
    _, ex, make_node = ros
    values = {**ALLEGRO, **_params(PRESETS / 'allegro_ros2_naming.yaml'),
              'output.allegro_ros2.rate': 50.0}
    driver_node = make_node('dev_ah_v4')
    StandInAllegroDriver(driver_node, _allegro_names(), 1.0, 0.1,
                         reject={'p_gain/Middle/ah_joint21'})
    planner = make_node('compliance_planner')
    adapter = AllegroRos2Adapter(planner, values, FINGERS)
    pushed_and_failed = _pusher(adapter, planner)

    assert _spin_until(ex, pushed_and_failed)
    st = adapter.status()
    assert 'p_gain/Middle/ah_joint21' in st.message and 'above the driver limit' in st.message
    adapter.close()


def test_allegro_ros2_reports_missing_parameters_and_waits_for_the_driver(ros):
    from compliance_planner.adapters.allegro_ros2 import AllegroRos2Adapter
    _, ex, make_node = ros
    values = {**ALLEGRO, **_params(PRESETS / 'allegro_ros2_naming.yaml'),
              'output.allegro_ros2.p_gain_name': '0_p_gain/{finger}/{joint}'}
    planner = make_node('compliance_planner')
    adapter = AllegroRos2Adapter(planner, values, FINGERS)
    cmds = [_command(f, 2.0, 0.2) for f in FINGERS]
    adapter.push(cmds, now=0.0)
    assert adapter.status().level == 1  # no driver yet: a warning, not a block
    driver_node = make_node('dev_ah_v4')
    StandInAllegroDriver(driver_node, _allegro_names(), 1.0, 0.1)
    assert _spin_until(ex, lambda: adapter.status().level == 2)
    msg = adapter.status().message
    assert 'does not declare' in msg and "'0_p_gain/" in msg, msg
    adapter.close()


def test_allegro_ros2_moves_one_call_period_of_ramp_after_a_long_pause(ros):
    """
    A first set long after the gains in force were read moves them by rate x call period.

    The ramp advances on the node clock: without a cap on the step, the call sent 8 s after
    the read jumped from the driver's 3.0 to the planned 0.5 N*m/rad at once (1.0/s at 5 Hz
    allows 0.2 per call).
    """
    from compliance_planner.adapters.allegro_ros2 import AllegroRos2Adapter
    _, ex, make_node = ros
    values = {**ALLEGRO, **_params(PRESETS / 'allegro_ros2_naming.yaml'),
              'output.allegro_ros2.rate': 5.0, 'output.safety.stiffness_rate_max': 1.0}
    driver_node = make_node('dev_ah_v4')
    driver = StandInAllegroDriver(driver_node, _allegro_names(), 3.0, 0.1)
    planner = make_node('compliance_planner')
    adapter = AllegroRos2Adapter(planner, values, FINGERS)
    cmds = [_command(f, 0.5, 0.1) for f in FINGERS]
    t0 = planner.get_clock().now().nanoseconds * 1e-9
    adapter.push(cmds, now=t0)  # reads the gains in force
    assert _spin_until(ex, lambda: adapter.status().message != 'reading the gains in force')
    assert not driver.received
    adapter.push(cmds, now=t0 + 8.0)
    assert _spin_until(ex, lambda: driver.received)
    first = dict(driver.received)
    steps = [3.0 - v for n, v in first.items() if n.startswith('p_gain')]
    assert len(steps) == 16 and max(steps) <= 1.0 * 0.2 * (1 + 1e-9), steps
    adapter.close()


class _FakeAllegroNode:
    """A node stand-in for allegro_ros2 with no ROS graph: its clock is set by the test."""

    def __init__(self):
        self.t, self.sets, self.values = 100.0, [], {}
        self.ready, self.accept = True, True  # the driver is there, and takes what it gets
        self.short = False  # True: it answers a set with one result too few, taking nothing
        self.hang = False  # True: it never answers (the calls stay in flight)
        node = self

        class Clock:
            def now(self):
                return type('Time', (), {'nanoseconds': int(node.t * 1e9)})()

        self._clock = Clock()

    def get_clock(self):
        return self._clock

    def create_timer(self, period, callback):
        return None  # the test calls push; no timer runs on the real clock beside it

    def create_client(self, srv, name):
        from rcl_interfaces.msg import ParameterType, ParameterValue, SetParametersResult
        node, kind = self, 'get' if 'get_' in name else 'set'

        class Future:
            def __init__(self, result):
                self._result = result

            def done(self):
                return True

            def cancelled(self):
                return False

            def exception(self):
                return None

            def result(self):
                return self._result

            def cancel(self):
                pass

            def add_done_callback(self, callback):
                callback(self)  # answered at once

        class Unanswered(Future):
            def done(self):
                return False

            def add_done_callback(self, callback):
                pass

        class Client:
            def service_is_ready(self):
                return node.ready

            def call_async(self, req):
                if node.hang:
                    return Unanswered(None)
                if kind == 'get':  # the gains it holds (1.0 before any set)
                    values = [ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                             double_value=node.values.get(n, 1.0))
                              for n in req.names]
                    return Future(type('R', (), {'values': values})())
                node.sets.append((node.t, len(req.parameters)))
                if node.accept and not node.short:
                    node.values.update((p.name, p.value.double_value) for p in req.parameters)
                ok = [SetParametersResult(successful=node.accept) for _ in req.parameters]
                ok = ok[:-1] if node.short else ok
                return Future(type('R', (), {'results': ok})())

        return Client()

    def destroy_client(self, client):
        pass

    def destroy_timer(self, timer):
        pass


def _index_pusher(node, adapter, *, damping: float):
    """Return push(k=9.0, steps=1): index commands of gain k, one per 0.2 s of node time."""
    joints = ('joint00', 'joint01', 'joint02', 'joint03')

    def push(k=9.0, steps=1):
        for _ in range(steps):
            node.t += 0.2
            adapter.push([FingerCommand('index', joints, np.diag(np.full(4, k)),
                                        np.diag(np.full(4, damping)), np.full(4, k),
                                        np.full(4, damping), np.eye(3), np.eye(3))], node.t)
    return push


def test_allegro_ros2_keeps_sending_after_the_clock_goes_back():
    """
    A sim-time reset (the node clock 100 s back) does not stop the calls, nor does jitter.

    Before, a call waited until the clock passed the time of the last call before the reset
    again, and the status said OK meanwhile (0 calls in 10 s of new plans).
    """
    from compliance_planner.adapters.allegro_ros2 import AllegroRos2Adapter
    node = _FakeAllegroNode()
    joints = {'index': ['joint00', 'joint01', 'joint02', 'joint03']}
    values = {'limits.index.joint_stiffness_max': [10.0] * 4, 'output.allegro_ros2.rate': 5.0}
    adapter = AllegroRos2Adapter(node, values, joints)

    def push(k):
        adapter.push([FingerCommand('index', tuple(joints['index']), np.diag(np.full(4, k)),
                                    np.diag(np.full(4, 0.1)), np.full(4, k), np.full(4, 0.1),
                                    np.eye(3), np.eye(3))], node.t)
    push(2.0)  # reads the gains in force
    for _ in range(10):
        node.t += 0.2
        push(2.0)
    assert node.sets
    before = len(node.sets)
    node.t = 0.0  # the reset
    for i in range(50):
        node.t += 0.2
        push(3.0 + 0.01 * i)
    after = [t for t, _ in node.sets[before:]]
    assert len(after) >= 48, after  # one call per period (0.2 s) of the reset clock
    assert max(after) < 100.0
    assert adapter.status().level == 0, adapter.status().message
    # ticks of the call period that jitter by up to 10 % of it: every one calls (about half
    # were skipped when each had to be a whole period after the one before)
    rng = np.random.default_rng(0)
    start, before = node.t, len(node.sets)
    for k in range(1, 51):
        node.t = start + 0.2 * k + rng.uniform(0.0, 0.02)
        push(4.0 + 0.01 * k)
    assert len(node.sets) - before == 50
    # after a pause of under a period past the schedule: one call, not two in a row (the
    # next was due one period after the missed one, 0.05 s after this)
    node.t += 0.35
    push(5.0)
    node.t += 0.06
    push(5.1)
    calls = [t for t, _ in node.sets[before:]]  # (since the reset: the clock runs on)
    assert min(b - a for a, b in zip(calls, calls[1:])) >= 0.5 * 0.2 - 1e-9


@pytest.mark.parametrize('outage', ['gone', 'rejects', 'malformed', 'restarted'])
def test_allegro_ros2_ramps_from_the_drivers_gains_after_calls_that_did_not_get_through(outage):
    """
    The ramp starts again from the gains the driver holds, read again, after an outage.

    Before, the ramp went on while the driver was gone or rejected the calls: the first call
    that got through sent the ramp's whole way so far (1.4 -> 5.8 N*m/rad at 0.4 per call),
    and a driver restarted with its own gains after the plan was reached got no call at all
    (only changes are sent). Found by a review.
    """
    from compliance_planner.adapters.allegro_ros2 import AllegroRos2Adapter
    node = _FakeAllegroNode()
    joints = {'index': ['joint00', 'joint01', 'joint02', 'joint03']}
    values = {'limits.index.joint_stiffness_max': [10.0] * 4, 'output.allegro_ros2.rate': 5.0,
              'output.safety.stiffness_rate_max': 2.0}  # 0.4 per call
    adapter = AllegroRos2Adapter(node, values, joints)
    p_name = adapter.parameter_names['index'][0][0]

    push = _index_pusher(node, adapter, damping=0.1)

    push(steps=3 if outage != 'restarted' else 40)  # read 1.0, then 1.4, 1.8 (or at 9.0)
    held = node.values[p_name]
    if outage == 'restarted':
        assert held == 9.0
    if outage == 'rejects':
        node.accept = False
    elif outage == 'malformed':  # an answer that does not match the request
        node.short = True
    else:
        node.ready = False
    push(steps=10)
    if outage == 'restarted':
        node.values.clear()  # back with its own gains (1.0)
        held = 1.0
    node.ready, node.accept, node.short = True, True, False
    sent = len(node.sets)
    for _ in range(5):  # a read of the gains in force, then a set
        push()
        if len(node.sets) > sent:
            break
    assert len(node.sets) > sent, 'no call after the outage'
    assert abs(node.values[p_name] - held) <= 0.4 + 1e-9, (held, node.values[p_name])
    push(steps=40)
    assert node.values[p_name] == 9.0 and adapter.status().level == 0


def test_allegro_ros2_error_of_an_unanswered_call_clears_once_the_driver_answers():
    """
    A call with no answer is an ERROR until the driver answers in full again, not for good.

    Before, a timeout followed by a good read of the gains in force (with nothing to set
    after it: the plan is what the driver holds) stayed an ERROR until the next set. A set
    the driver refuses stays an ERROR after a good read: only a set it takes clears it.
    """
    from compliance_planner.adapters.allegro_ros2 import AllegroRos2Adapter
    node = _FakeAllegroNode()
    joints = {'index': ['joint00', 'joint01', 'joint02', 'joint03']}
    values = {'limits.index.joint_stiffness_max': [10.0] * 4, 'output.allegro_ros2.rate': 5.0,
              'output.allegro_ros2.timeout': 1.0}
    adapter = AllegroRos2Adapter(node, values, joints)

    push = _index_pusher(node, adapter, damping=1.0)

    push(1.0, steps=3)  # reads 1.0 (what the driver holds): nothing to set
    assert adapter.status().level == 0 and not node.sets, adapter.status()
    node.hang = True
    push(1.2, steps=10)  # a set in flight, never answered: dropped after 1 s
    status = adapter.status()
    assert status.level == 2 and 'no answer within' in status.message, status
    node.hang = False
    push(1.0, steps=3)  # read again (1.0, the set never got there): nothing to set
    assert not node.sets, node.sets
    assert adapter.status().level == 0, adapter.status()
    # a refused set stays an ERROR through the read that follows it
    node.accept = False
    push(1.4, steps=3)
    assert adapter.status().level == 2 and 'rejected' in adapter.status().message
    push(1.0, steps=3)  # read again; nothing to set: the refusal is not over
    assert adapter.status().level == 2 and 'rejected' in adapter.status().message
    node.accept = True
    push(1.4, steps=3)
    assert adapter.status().level == 0, adapter.status()


def test_allegro_ros2_follows_limits_set_at_run_time():
    """
    limits.<finger>.joint_stiffness_max changed at run time bounds the next calls.

    Before, the adapter kept the bounds it was made with: a raised limit went on clipping the
    plan (10 sent for 15) and a lowered one was not applied by the adapter.
    """
    from compliance_planner.adapters.allegro_ros2 import AllegroRos2Adapter
    node = _FakeAllegroNode()
    joints = {'index': ['joint00', 'joint01', 'joint02', 'joint03']}
    values = {'limits.index.joint_stiffness_max': [10.0] * 4, 'output.allegro_ros2.rate': 5.0}
    adapter = AllegroRos2Adapter(node, values, joints)

    def push(k):
        node.t += 0.2
        adapter.push([FingerCommand('index', tuple(joints['index']), np.diag(np.full(4, k)),
                                    np.diag(np.full(4, 0.1)), np.full(4, k), np.full(4, 0.1),
                                    np.eye(3), np.eye(3))], node.t)

    def p_gains():
        return sorted(v for n, v in node.values.items() if n.startswith('p_gain'))
    push(15.0)  # reads the gains in force (1.0)
    push(15.0)
    assert p_gains() == [10.0] * 4  # clipped to the limit
    adapter.update_limits(dict(values, **{'limits.index.joint_stiffness_max': [20.0] * 4}))
    push(15.0)
    assert p_gains() == [15.0] * 4
    adapter.update_limits(dict(values, **{'limits.index.joint_stiffness_max': [5.0] * 4}))
    push(15.0)
    assert p_gains() == [5.0] * 4


def test_limits_that_give_an_adapter_no_valid_bounds_are_named_before_they_are_set():
    """
    limits_problem: a joint_stiffness_max below output.safety.<finger>.stiffness_min.

    update_limits raises for these values (it cannot make the bounds), so the node asks
    limits_problem in its on-set callback and refuses them with its reason.
    """
    from compliance_planner.adapters.allegro_ros2 import AllegroRos2Adapter
    from compliance_planner.errors import InputError
    joints = {'index': ['joint00', 'joint01', 'joint02', 'joint03']}
    values = {'limits.index.joint_stiffness_max': [10.0] * 4, 'output.allegro_ros2.rate': 5.0,
              'output.safety.index.stiffness_min': [1.0]}
    adapter = AllegroRos2Adapter(_FakeAllegroNode(), values, joints)
    assert adapter.limits_problem(values) is None
    lowered = dict(values, **{'limits.index.joint_stiffness_max': [0.5] * 4})
    problem = adapter.limits_problem(lowered)
    assert problem is not None and problem.startswith('adapter allegro_ros2, finger index: ')
    assert 'stiffness_min: must be <= stiffness_max' in problem  # the bounds' own reason
    with pytest.raises(InputError):
        adapter.update_limits(lowered)  # what the node no longer gets to call


def test_allegro_ros2_gains_in_force_that_are_not_finite_are_an_error_not_a_crash(ros):
    """
    A driver holding a NaN gain: the adapter says so (ERROR, the name) and sends nothing.

    Before, the ramp's own check raised inside the GetParameters future's callback, which
    the EventsExecutor turns into a segmentation fault of the node.
    """
    from compliance_planner.adapters.allegro_ros2 import AllegroRos2Adapter
    from rclpy.parameter import Parameter
    _, ex, make_node = ros
    values = {**ALLEGRO, **_params(PRESETS / 'allegro_ros2_naming.yaml'),
              'output.allegro_ros2.rate': 20.0}
    driver_node = make_node('dev_ah_v4')
    driver = StandInAllegroDriver(driver_node, _allegro_names(), 1.0, 0.1)
    driver_node.set_parameters([Parameter('p_gain/Index/ah_joint12', value=float('nan'))])
    driver.received.clear()
    planner = make_node('compliance_planner')
    adapter = AllegroRos2Adapter(planner, values, FINGERS)
    pushed_and_failed = _pusher(adapter, planner)

    assert _spin_until(ex, pushed_and_failed)
    msg = adapter.status().message
    assert 'not finite' in msg and 'p_gain/Index/ah_joint12 = nan' in msg, msg
    assert not driver.received
    # the driver's gain mended: the adapter reads again and ramps from it
    driver_node.set_parameters([Parameter('p_gain/Index/ah_joint12', value=1.0)])
    driver.received.clear()
    assert _spin_until(ex, lambda: pushed_and_failed() is False and driver.received), \
        adapter.status()
    adapter.close()


def test_an_exception_in_an_adapter_callback_is_its_error_status():
    """``contained``: the callback's exception becomes the reason, nothing escapes."""
    from compliance_planner.adapters import contained
    reasons = []

    def boom(x):
        raise ValueError(f'bad {x}')
    contained(boom, reasons.append)(3)
    assert reasons == ['ValueError: bad 3']


# --- leap ---------------------------------------------------------------------------------

def test_leap_publishes_the_closest_scalar_gains(ros):
    from compliance_planner.adapters.leap import closest_scalar, DEFAULT_JOINT_FACTORS
    from compliance_planner.adapters.leap import LeapAdapter
    from rclpy.qos import DurabilityPolicy, QoSProfile
    _, ex, make_node = ros
    planner = make_node('compliance_planner')
    listener = make_node('stand_in_leap')
    qos = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    got = _recorder(listener, 'leap/recommended_gains', qos)
    adapter = LeapAdapter(planner, {**ALLEGRO, 'output.leap.stiffness_scale': 100.0}, FINGERS)
    # gains the LEAP node can express exactly: c_i * s
    c = np.array(DEFAULT_JOINT_FACTORS)
    joints = [j for js in FINGERS.values() for j in js]
    k = dict(zip(joints, 2.0 * c))
    cmds = [FingerCommand(f, js, np.eye(4), np.eye(4), np.array([k[j] for j in js]),
                          np.array([0.1 * k[j] for j in js]), np.eye(3), np.eye(3))
            for f, js in FINGERS.items()]
    adapter.push(cmds[:2], now=0.0)
    assert adapter.recommendation is None  # not every joint planned yet
    adapter.push(cmds[2:], now=0.0)
    assert _spin_until(ex, lambda: got)
    kp, kd, ek, ed = got[-1]
    assert_allclose([kp, kd], [200.0, 0.2], rtol=1e-12)
    assert_allclose([ek, ed], 0.0, atol=1e-12)
    # a plan it cannot express: the least-squares scalar and its error
    s, e = closest_scalar(np.array([1.0, 3.0]), np.array([1.0, 1.0]))
    assert_allclose([s, e], [2.0, np.sqrt(2.0) / np.sqrt(10.0)])
    adapter.close()


def test_leap_refuses_a_command_it_must_not_fit(ros):
    """A NaN, negative or wrongly sized diagonal from the API keeps the last recommendation."""
    from compliance_planner.adapters.leap import LeapAdapter
    _, ex, make_node = ros
    planner = make_node('compliance_planner')
    adapter = LeapAdapter(planner, dict(ALLEGRO), FINGERS)

    def cmds(k, d=0.1):
        return [FingerCommand(f, js, np.eye(4), np.eye(4), np.full(4, k), np.full(4, d),
                              np.eye(3), np.eye(3)) for f, js in FINGERS.items()]
    adapter.push(cmds(-1.0), now=0.0)
    assert adapter.recommendation is None
    status = adapter.status()
    assert status.level == 1 and 'negative gain (-1)' in status.message, status
    adapter.push(cmds(2.0), now=0.0)
    good = adapter.recommendation
    assert good is not None and good[0] > 0.0 and adapter.status().level == 0
    bad = cmds(2.0)
    bad[1] = FingerCommand(bad[1].finger, bad[1].joints, np.eye(4), np.eye(4),
                           np.array([3.0, -5.0, 3.0, 3.0]), np.full(4, 0.1),
                           np.eye(3), np.eye(3))
    bad[2] = FingerCommand(bad[2].finger, bad[2].joints, np.eye(4), np.eye(4),
                           np.full(4, 2.0), np.array([0.1, np.nan, 0.1, 0.1]),
                           np.eye(3), np.eye(3))
    bad[3] = FingerCommand(bad[3].finger, bad[3].joints, np.eye(4), np.eye(4),
                           np.full(3, 9.0), np.full(4, 0.1), np.eye(3), np.eye(3))
    adapter.push(bad, now=0.0)
    assert adapter.recommendation == good  # fingers 1-3 keep their gains, finger 0 unchanged
    status = adapter.status()
    assert status.level == 1, status
    for text in ('negative gain (-5)', 'joint_damping_diagonal is not finite',
                 'has shape (3,), expected (4,)'):
        assert text in status.message, status.message
    # gains whose fit overflows: not published
    adapter.push(cmds(1.7e308), now=0.0)
    assert adapter.recommendation == good
    assert 'overflows' in adapter.status().message
    adapter.push(cmds(2.0), now=0.0)
    assert adapter.recommendation == good and adapter.status().level == 0
    adapter.close()


# --- cartesian ----------------------------------------------------------------------------

def _cartesian_sent(ros, values, K_f, D_f, **adapter_kwargs):
    """
    Send the index finger's K_f, D_f through a CartesianAdapter to a stand-in controller.

    Pushed twice (at 0 s and 1 s: no rate limit configured, at the target after the gains in
    force); return the adapter and the stiffness and damping messages the controller got.
    """
    from compliance_planner.adapters.cartesian import CartesianAdapter
    _, ex, make_node = ros
    planner = make_node('compliance_planner')
    ctrl = make_node('stand_in_cartesian')
    got_k = _recorder(ctrl, 'index_cartesian_impedance/stiffness')
    got_d = _recorder(ctrl, 'index_cartesian_impedance/damping')
    adapter = CartesianAdapter(planner, values, FINGERS, **adapter_kwargs)
    _wait_matched(ex, planner, 'index_cartesian_impedance/stiffness',
                  'index_cartesian_impedance/damping')
    cmd = _command('index', 1.0, 0.01, K_f=K_f, D_f=D_f)
    adapter.push([cmd], now=0.0)
    adapter.push([cmd], now=1.0)
    assert _spin_until(ex, lambda: len(got_k) >= 2 and len(got_d) >= 2)
    return adapter, got_k, got_d


@pytest.mark.parametrize('fmt', ['matrix', 'diagonal'])
def test_cartesian_rotates_into_the_controller_frame(ros, fmt):
    from compliance_planner.adapters.cartesian import CartesianAdapter
    _, ex, make_node = ros
    values = {**ALLEGRO, 'output.cartesian.format': fmt,
              'output.cartesian.frame': 'link_3.0_tip',
              'output.cartesian.rotational_stiffness': 0.3, **INITIAL_GAINS}
    planner = make_node('compliance_planner')
    ctrl = make_node('stand_in_cartesian')
    got_k = _recorder(ctrl, 'index_cartesian_impedance/stiffness')
    got_d = _recorder(ctrl, 'index_cartesian_impedance/damping')
    Rz = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # 90 deg about z
    adapter = CartesianAdapter(planner, values, FINGERS, frame_rotation=lambda f: Rz)
    assert adapter.frame == 'link_3.0_tip'
    assert adapter.status().message == WAITING
    _wait_matched(ex, planner, 'index_cartesian_impedance/stiffness',
                  'index_cartesian_impedance/damping')
    K_f = np.diag([100.0, 200.0, 300.0])
    K_f[0, 1] = K_f[1, 0] = 10.0
    D_f = np.diag([1.0, 2.0, 3.0])
    cmd = _command('index', 1.0, 0.01, K_f=K_f, D_f=D_f)
    adapter.push([cmd], now=0.0)
    adapter.push([cmd], now=1.0)  # no rate limit configured: at the target
    assert _spin_until(ex, lambda: len(got_k) >= 2 and len(got_d) >= 2)
    K_c = Rz.T @ K_f @ Rz  # x_ctrl = y_base: diag (200, 100, 300), coupling -10
    if fmt == 'matrix':
        assert len(got_k[-1]) == 9
        assert_allclose(np.reshape(got_k[-1], (3, 3)), K_c)
        assert_allclose(np.reshape(got_d[-1], (3, 3)), np.diag([2.0, 1.0, 3.0]))
    else:
        assert len(got_k[-1]) == 6
        assert_allclose(got_k[-1], [200.0, 100.0, 300.0, 0.3, 0.3, 0.3])
        assert_allclose(got_d[-1], [2.0, 1.0, 3.0, 0.0, 0.0, 0.0])
        assert any(k.startswith('diagonal error') for k, _ in adapter.status().values)
    assert adapter.status().message == 'gains published'
    assert_allclose(got_k[0][:1], 0.0)  # first message: the initial (in force) gains
    adapter.close()


def test_cartesian_ramp_starts_when_a_controller_subscribes(ros):
    # as for ros2_control: a controller that comes after the planner gets the gains in
    # force first, then the ramp (before: the ramp's end at once)
    from compliance_planner.adapters.cartesian import CartesianAdapter
    _, ex, make_node = ros
    values = {**ALLEGRO, 'output.cartesian.format': 'matrix',
              'output.cartesian.initial_stiffness': 50.0,
              'output.cartesian.initial_damping': 0.5,
              'output.cartesian.stiffness_rate_max': 100.0}  # 10 N/m per 0.1 s
    planner = make_node('compliance_planner')
    adapter = CartesianAdapter(planner, values, FINGERS)
    cmd = _command('index', 1.0, 0.01, K_f=np.eye(3) * 400.0, D_f=np.eye(3) * 0.5)
    for i in range(20):
        adapter.push([cmd], now=0.1 * i)
    st = adapter.status()
    assert st.level == 1 and 'index_cartesian_impedance/stiffness' in st.message, st
    ctrl = make_node('stand_in_cartesian')
    got_k = _recorder(ctrl, 'index_cartesian_impedance/stiffness')
    _recorder(ctrl, 'index_cartesian_impedance/damping')
    _wait_matched(ex, planner, 'index_cartesian_impedance/stiffness',
                  'index_cartesian_impedance/damping')
    for i in range(5):
        adapter.push([cmd], now=2.0 + 0.1 * i)
    assert _spin_until(ex, lambda: len(got_k) >= 5)
    assert_allclose(np.reshape(got_k[0], (3, 3)), 50.0 * np.eye(3))
    assert np.abs(np.diff(np.array(got_k), axis=0)).max() <= 10.0 * (1 + 1e-9)
    adapter.close()


def test_cartesian_needs_the_rotation_of_a_frame_other_than_the_base(ros):
    from compliance_planner.adapters.cartesian import CartesianAdapter
    _, _, make_node = ros
    planner = make_node('compliance_planner')
    with pytest.raises(InputError, match='frame_rotation'):
        CartesianAdapter(planner, {**ALLEGRO, 'output.cartesian.frame': 'link_3.0_tip',
                                   **INITIAL_GAINS}, FINGERS)


def test_cartesian_refuses_a_frame_the_hand_does_not_have(ros):
    """
    An ``output.cartesian.frame`` that is not a frame of the hand: refused at start, named.

    The frame is read-only. Before, the adapter started, every push raised (the node only
    logged it) and its status stayed "waiting for the first plan".
    """
    from compliance_planner.adapters.cartesian import CartesianAdapter

    def frame_rotation(frame):  # as HandModel.frame_placement(frame).rotation
        if frame != 'link_3.0_tip':
            raise InputError('frame', f'unknown frame {frame!r}')
        return np.eye(3)

    _, _, make_node = ros
    planner = make_node('compliance_planner')
    values = {**ALLEGRO, 'output.cartesian.frame': 'no_such_link', **INITIAL_GAINS}
    with pytest.raises(InputError, match="output.cartesian.frame: 'no_such_link' is not a "
                                         'frame of the hand model'):
        CartesianAdapter(planner, values, FINGERS, frame_rotation=frame_rotation)
    with pytest.raises(InputError, match=r'output.cartesian.frame: .*shape \(2, 2\)'):
        CartesianAdapter(planner, values, FINGERS, frame_rotation=lambda f: np.eye(2))
    CartesianAdapter(planner, {**values, 'output.cartesian.frame': 'link_3.0_tip'}, FINGERS,
                     frame_rotation=frame_rotation).close()


@pytest.mark.parametrize('adapter', ['ros2_control', 'cartesian'])
def test_topic_adapters_refuse_to_start_without_the_gains_in_force(ros, adapter):
    """initial_* not set (-1, the default): refused, naming both (a 0 default sent K = 0)."""
    from compliance_planner.adapters.cartesian import CartesianAdapter
    from compliance_planner.adapters.ros2_control import Ros2ControlAdapter
    from compliance_planner.parameters import parameter_specs, with_defaults
    _, _, make_node = ros
    planner = make_node('compliance_planner')
    make = Ros2ControlAdapter if adapter == 'ros2_control' else CartesianAdapter
    defaults = with_defaults(dict(ALLEGRO), parameter_specs(ALLEGRO['hand.fingers']))
    assert defaults[f'output.{adapter}.initial_stiffness'] == -1.0
    for values in (defaults, {k: v for k, v in defaults.items() if 'initial' not in k},
                   {**defaults, f'output.{adapter}.initial_stiffness': 0.5}):
        with pytest.raises(InputError, match=f'required with the {adapter} adapter') as info:
            make(planner, values, FINGERS)
        named = [n for n in ('initial_stiffness', 'initial_damping') if n in str(info.value)]
        given = values.get(f'output.{adapter}.initial_stiffness') == 0.5
        assert named == (['initial_damping'] if given else
                         ['initial_stiffness', 'initial_damping'])
    make(planner, {**defaults, f'output.{adapter}.initial_stiffness': 0.5,
                   f'output.{adapter}.initial_damping': 0.0}, FINGERS).close()


def test_make_adapters_builds_several_at_once(ros):
    from compliance_planner.adapters import make_adapters
    _, _, make_node = ros
    planner = make_node('compliance_planner')
    values = {**ALLEGRO, **_params(PRESETS / 'allegro_ros2_naming.yaml'),
              'output.adapter': ['ros2_control', 'allegro_ros2', 'leap', 'cartesian'],
              **INITIAL_GAINS}
    adapters = make_adapters(planner, values, FINGERS)
    assert [a.name for a in adapters] == ['ros2_control', 'allegro_ros2', 'leap', 'cartesian']
    for a in adapters:
        a.push([_command(f, 1.0, 0.01) for f in FINGERS], now=0.0)
        assert a.status().name == a.name
        a.close()


@pytest.mark.parametrize('adapter', ['leap', 'cartesian', 'ros2_control', 'allegro_ros2'])
@pytest.mark.parametrize('scale', [0.0, -2.0, math.nan])
def test_every_adapter_refuses_a_unit_scale_that_is_not_positive(ros, adapter, scale):
    """The schema refuses them; an adapter built in code did too, except leap and cartesian."""
    from compliance_planner.adapters.allegro_ros2 import AllegroRos2Adapter
    from compliance_planner.adapters.cartesian import CartesianAdapter
    from compliance_planner.adapters.leap import LeapAdapter
    from compliance_planner.adapters.ros2_control import Ros2ControlAdapter
    make = {'leap': LeapAdapter, 'cartesian': CartesianAdapter,
            'ros2_control': Ros2ControlAdapter, 'allegro_ros2': AllegroRos2Adapter}[adapter]
    _, _, make_node = ros
    planner = make_node('compliance_planner')
    for which in ('stiffness_scale', 'damping_scale'):
        values = {**ALLEGRO, **INITIAL_GAINS, f'output.{adapter}.{which}': scale}
        with pytest.raises(InputError, match=rf'output\.{adapter}\.{which}: must be finite '
                                             r'and > 0'):
            make(planner, values, FINGERS)


@pytest.mark.parametrize('name', ['rotational_stiffness', 'rotational_damping'])
def test_cartesian_refuses_a_negative_rotational_gain(ros, name):
    """The schema bounds them to [0, 1e6]; an adapter built in code published -5."""
    from compliance_planner.adapters.cartesian import CartesianAdapter
    _, _, make_node = ros
    planner = make_node('compliance_planner')
    with pytest.raises(InputError, match=rf'output\.cartesian\.{name}: must be finite and '
                                         r'>= 0, got -5'):
        CartesianAdapter(planner, {**ALLEGRO, **INITIAL_GAINS, f'output.cartesian.{name}': -5.0},
                         FINGERS)
    CartesianAdapter(planner, {**ALLEGRO, **INITIAL_GAINS, f'output.cartesian.{name}': 0.0},
                     FINGERS).close()


@pytest.mark.parametrize('adapter_name', ['ros2_control', 'cartesian'])
def test_topic_adapter_ramps_again_from_the_gains_in_force_when_its_controller_restarts(
        ros, adapter_name):
    # a controller that went away (its subscription gone: a restart, a respawn) comes back
    # with its configured gains; the ramp went on and the restarted controller's first
    # message was the ramp's position, a step from those (found by an audit), while the
    # status said 'gains published'; now the ramp restarts from the gains in force
    from std_msgs.msg import Float64MultiArray
    _, ex, make_node = ros
    if adapter_name == 'ros2_control':
        from compliance_planner.adapters.ros2_control import Ros2ControlAdapter
        values = _stiffness_layout(10.0)
        topic, k0, k1, rate = 'joint_gain_controller/commands', 0.5, 3.0, 10.0
        cmds = [_command(f, k1, 0.0) for f in FINGERS]
    else:
        from compliance_planner.adapters.cartesian import CartesianAdapter
        values = {**ALLEGRO, 'output.cartesian.initial_stiffness': 50.0,
                  'output.cartesian.initial_damping': 0.5,
                  'output.cartesian.damping_topic': '',
                  'output.cartesian.stiffness_rate_max': 1000.0}
        topic, k0, k1, rate = 'index_cartesian_impedance/stiffness', 50.0, 100.0, 1000.0
        cmds = [_command('index', 1.0, 0.01, K_f=np.eye(3) * k1, D_f=np.eye(3) * 0.5)]
    planner = make_node('compliance_planner')
    adapter = (Ros2ControlAdapter(planner, values, FINGERS) if adapter_name == 'ros2_control'
               else CartesianAdapter(planner, values, FINGERS))
    ctrl = make_node('stand_in_controller')
    got = []
    sub = ctrl.create_subscription(Float64MultiArray, topic,
                                   lambda m: got.append(list(m.data)), 10)
    _wait_matched(ex, planner, topic)

    def now():
        return planner.get_clock().now().nanoseconds * 1e-9

    adapter.push(cmds, now=now())
    assert _spin_until(ex, lambda: got and abs(got[-1][0] - k1) < 1e-9)
    ctrl.destroy_subscription(sub)  # the controller goes away
    pub = next(p for p in planner.publishers if p.topic_name == '/' + topic)
    assert _spin_until(ex, lambda: pub.get_subscription_count() == 0)
    assert _spin_until(ex, lambda: adapter.status().level == 1)
    assert topic in adapter.status().message
    again = []
    ctrl.create_subscription(Float64MultiArray, topic, lambda m: again.append(list(m.data)), 10)
    _wait_matched(ex, planner, topic)
    assert _spin_until(ex, lambda: again)  # the timer, no new plan
    assert_allclose(again[0][0], k0)  # the gains in force of the restarted controller
    for _ in range(10):
        adapter.push(cmds, now=now())
        ex.spin_once(timeout_sec=0.01)
    assert _spin_until(ex, lambda: abs(again[-1][0] - k1) < 1e-9)
    steps = np.abs(np.diff(np.array(again), axis=0))
    assert steps.max() <= rate * 0.02 * (1 + 1e-6), steps.max()
    assert adapter.status().level == 0
    adapter.close()


def _ros2_control_commands(ros, values):
    """
    Return (planner, adapter, got): a ros2_control adapter matched with a stand-in controller.

    ``got`` collects the Float64MultiArray commands the controller receives on
    ``joint_gain_controller/commands``.
    """
    from compliance_planner.adapters.ros2_control import Ros2ControlAdapter
    _, ex, make_node = ros
    planner = make_node('compliance_planner')
    topic = 'joint_gain_controller/commands'
    got = _recorder(make_node('stand_in_controller'), topic)
    adapter = Ros2ControlAdapter(planner, values, FINGERS)
    _wait_matched(ex, planner, topic)
    return planner, adapter, got


def test_ros2_control_sends_a_lowered_limit_without_a_new_plan(ros):
    # limits.<finger>.joint_stiffness_max lowered at run time while the node publishes
    # nothing new (timeouts.on_stale hold, stale inputs): the ramp's gains dropped to the new
    # limit, but the ramp was at rest, so nothing went out and the controller kept the old,
    # higher gains (found by an audit; allegro_ros2's timer sends them)
    _, ex, make_node = ros
    values = _stiffness_layout(1000.0)
    planner, adapter, got = _ros2_control_commands(ros, values)

    def now():
        return planner.get_clock().now().nanoseconds * 1e-9

    adapter.push([_command(f, 3.0, 0.0) for f in FINGERS], now=now())
    assert _spin_until(ex, lambda: got and np.allclose(got[-1], 3.0))
    assert not adapter._ramps.ramping
    lowered = {**values, **{f'limits.{f}.joint_stiffness_max': [1.0] * len(js)
                            for f, js in FINGERS.items()}}
    adapter.update_limits(lowered)  # no push follows
    assert _spin_until(ex, lambda: np.allclose(got[-1], 1.0), timeout=2.0), got[-1]
    adapter.close()


def test_cartesian_names_the_damping_topic_it_refuses(ros):
    # a damping_topic without {finger} was reported as output.cartesian.stiffness_topic
    from compliance_planner.adapters.cartesian import CartesianAdapter
    _, _, make_node = ros
    planner = make_node('compliance_planner')
    values = {**ALLEGRO, **INITIAL_GAINS, 'output.cartesian.damping_topic': 'tip/damping'}
    with pytest.raises(InputError, match='output.cartesian.damping_topic'):
        CartesianAdapter(planner, values, FINGERS)


def test_ros2_control_separate_a_damping_controller_restart_does_not_step_the_stiffness(ros):
    # layout separate: restarting the ramp for a damping controller that came back would
    # send the stiffness controller, which never went away, the gains in force (a step down)
    from std_msgs.msg import Float64MultiArray
    from compliance_planner.adapters.ros2_control import Ros2ControlAdapter
    _, ex, make_node = ros
    values = {**ALLEGRO, 'output.ros2_control.layout': 'separate',
              'output.ros2_control.initial_stiffness': 0.5,
              'output.ros2_control.initial_damping': 0.0,
              'output.safety.stiffness_rate_max': 1000.0,
              'output.safety.damping_rate_max': 1000.0}
    planner = make_node('compliance_planner')
    ctrl = make_node('stand_in_controller')
    k_topic = 'joint_stiffness_controller/commands'
    d_topic = 'joint_damping_controller/commands'
    got_k = _recorder(ctrl, k_topic)
    sub = ctrl.create_subscription(Float64MultiArray, d_topic, lambda m: None, 10)
    adapter = Ros2ControlAdapter(planner, values, FINGERS)
    _wait_matched(ex, planner, k_topic, d_topic)

    def now():
        return planner.get_clock().now().nanoseconds * 1e-9

    cmds = [_command(f, 3.0, 0.1) for f in FINGERS]
    adapter.push(cmds, now=now())
    assert _spin_until(ex, lambda: got_k and np.allclose(got_k[-1], 3.0))
    n0 = len(got_k)
    ctrl.destroy_subscription(sub)
    pub = next(p for p in planner.publishers if p.topic_name == '/' + d_topic)
    assert _spin_until(ex, lambda: pub.get_subscription_count() == 0)
    ctrl.create_subscription(Float64MultiArray, d_topic, lambda m: None, 10)
    _wait_matched(ex, planner, d_topic)
    for _ in range(10):
        adapter.push(cmds, now=now())
        ex.spin_once(timeout_sec=0.01)
    _spin_until(ex, lambda: False, timeout=0.3)
    assert len(got_k) > n0
    assert np.min(np.array(got_k[n0:])) >= 3.0 - 1e-9  # no step down
    adapter.close()


@pytest.mark.parametrize('kind', ['ros2_control', 'cartesian'])
def test_an_adapter_error_clears_once_its_cause_is_gone(ros, kind):
    # one ramp-timer tick that raised, or gains withheld as not finite, left the adapter at
    # ERROR for good, after later messages went out (found by an audit of the adapters)
    from compliance_planner.adapters.cartesian import CartesianAdapter
    from compliance_planner.adapters.ros2_control import NON_FINITE, Ros2ControlAdapter
    _, ex, make_node = ros
    planner = make_node('compliance_planner')
    if kind == 'ros2_control':
        values = _stiffness_layout()
        adapter = Ros2ControlAdapter(planner, values, FINGERS)
    else:
        adapter = CartesianAdapter(planner, {**ALLEGRO, **INITIAL_GAINS}, FINGERS)
    adapter._fail('a transient failure')
    assert adapter.status().level == 2
    adapter._on_timer()
    assert adapter.status().level < 2, adapter.status()
    if kind == 'ros2_control':  # withheld once, then finite gains go out
        topic = 'joint_gain_controller/commands'
        got = _recorder(make_node('stand_in_controller'), topic)
        _wait_matched(ex, planner, topic)
        adapter._error = NON_FINITE
        adapter.push([_command(f, 1.0, 0.0) for f in FINGERS],
                     now=planner.get_clock().now().nanoseconds * 1e-9)
        assert _spin_until(ex, lambda: bool(got))
        assert adapter.status().level < 2, adapter.status()
    adapter.close()


# --- what reaches a controller, joint by joint (a mutation audit of the output side) -------

NAMING = _params(PRESETS / 'allegro_ros2_naming.yaml')


def _joint_number(planner_joint):
    """Return m of the URDF name ``joint_<m>.0`` (0..15, hand order)."""
    return int(planner_joint.split('_')[1].split('.')[0])


def _distinct_command(finger, *, coupling=0.0):
    """
    Return a command whose every joint has its own gains: k = 1 + 0.5 m, d = 0.01 (m + 1).

    ``m`` is the joint's URDF number; K_theta and D_theta have diagonals other than the
    diagonal gains (1 more), so that a diagonal adapter sending diag(K_theta) shows, and
    ``coupling`` (m_i + m_j) between joints i != j (symmetric, diagonally dominant).
    """
    m = np.array([_joint_number(j) for j in FINGERS[finger]], dtype=float)
    k, d = 1.0 + 0.5 * m, 0.01 * (m + 1.0)
    C = coupling * (m[:, None] + m[None, :])
    np.fill_diagonal(C, 0.0)
    return FingerCommand(finger, FINGERS[finger], np.diag(k + 1.0) + C,
                         np.diag(d + 0.1) + 0.01 * C, k, d, np.eye(3), np.eye(3))


def _controller_order():
    """Return the driver's joint names shuffled across and within fingers (fixed seed)."""
    driver = list(NAMING['output.joint_map.driver'])
    order = [str(j) for j in np.random.default_rng(7).permutation(driver)]
    assert order != driver and order[:4] != driver[:4]
    return order


def _planner_joint(driver_joint):
    """Return the URDF joint the naming preset maps a driver joint to."""
    return NAMING['output.joint_map.planner'][NAMING['output.joint_map.driver'].index(
        driver_joint)]


def test_ros2_control_sends_each_joints_own_diagonal_gain_in_the_controllers_order(ros):
    """
    ``output.ros2_control.joints`` in an order of its own: each value is its joint's gain.

    Every joint has another gain (the tests above give a finger one gain for all its joints,
    so a value taken from the wrong joint of the finger, or the map's order sent in place of
    the controller's, passed); the diagonal gains are sent, not diag(K_theta); and the
    per-finger bounds of ``output.safety`` clip the fingers they name.
    """
    _, ex, make_node = ros
    order = _controller_order()
    values = {**ALLEGRO, **NAMING, **INITIAL_GAINS,
              'output.ros2_control.joints': order,
              'output.ros2_control.layout': 'stiffness_damping',
              'output.safety.stiffness_rate_max': 0.0, 'output.safety.damping_rate_max': 0.0,
              'output.safety.index.stiffness_max': [1.5],
              'output.safety.thumb.damping_max': [0.05]}
    planner, adapter, got = _ros2_control_commands(ros, values)
    cmds = [_distinct_command(f) for f in FINGERS]
    adapter.push(cmds, now=0.0)
    adapter.push(cmds, now=1.0)
    assert _spin_until(ex, lambda: len(got) >= 2)
    owner = {j: f for f, js in FINGERS.items() for j in js}
    want_k, want_d = [], []
    for dj in order:
        pj = _planner_joint(dj)
        m = _joint_number(pj)
        k, d = 1.0 + 0.5 * m, 0.01 * (m + 1.0)
        want_k.append(min(k, 1.5) if owner[pj] == 'index' else k)
        want_d.append(min(d, 0.05) if owner[pj] == 'thumb' else d)
    last = np.array(got[-1])
    assert last.size == 32
    assert_allclose(last[:16], want_k, rtol=1e-12)
    assert_allclose(last[16:], want_d, rtol=1e-12)
    adapter.close()


def test_ros2_control_matrix_gains_are_block_diagonal_in_the_controllers_order(ros):
    """
    ``gains: matrix``, whole hand: entry (a, b) is K_theta of a's finger at (a, b), else 0.

    Zero between two fingers (the module's docstring); in the controller's joint order.
    """
    _, ex, make_node = ros
    order = _controller_order()
    values = {**ALLEGRO, **NAMING, **INITIAL_GAINS,
              'output.ros2_control.joints': order, 'output.ros2_control.gains': 'matrix',
              'output.ros2_control.layout': 'stiffness_damping',
              'output.safety.stiffness_rate_max': 0.0, 'output.safety.damping_rate_max': 0.0}
    planner, adapter, got = _ros2_control_commands(ros, values)
    cmds = {f: _distinct_command(f, coupling=0.01) for f in FINGERS}
    adapter.push(list(cmds.values()), now=0.0)
    adapter.push(list(cmds.values()), now=1.0)
    assert _spin_until(ex, lambda: len(got) >= 2)
    owner = {j: f for f, js in FINGERS.items() for j in js}
    n = len(order)
    want_k, want_d = np.zeros((n, n)), np.zeros((n, n))
    for a, da in enumerate(order):
        for b, db in enumerate(order):
            pa, pb = _planner_joint(da), _planner_joint(db)
            if owner[pa] != owner[pb]:
                continue  # between fingers: no coupling
            c = cmds[owner[pa]]
            ia, ib = c.joints.index(pa), c.joints.index(pb)
            want_k[a, b] = c.joint_stiffness[ia, ib]
            want_d[a, b] = c.joint_damping[ia, ib]
    last = np.array(got[-1])
    assert last.size == 2 * n * n
    assert_allclose(last[:n * n].reshape(n, n), want_k, rtol=1e-12, atol=0.0)
    assert_allclose(last[n * n:].reshape(n, n), want_d, rtol=1e-12, atol=0.0)
    adapter.close()


def test_ros2_control_refuses_a_controller_joint_and_a_per_finger_topic_it_cannot_serve(ros):
    """A joint the map does not name, and a per-finger topic without ``{finger}``: refused."""
    from compliance_planner.adapters.ros2_control import Ros2ControlAdapter
    _, _, make_node = ros
    planner = make_node('compliance_planner')
    base = {**ALLEGRO, **NAMING, **INITIAL_GAINS}
    with pytest.raises(InputError, match=r"output.ros2_control.joints: .*\['ah_joint44'\]"):
        Ros2ControlAdapter(planner, {**base, 'output.ros2_control.joints': [
            'ah_joint00', 'ah_joint44']}, FINGERS)
    for param in ('topic', 'damping_topic'):
        with pytest.raises(InputError, match=f'output.ros2_control.{param}: per_finger'):
            Ros2ControlAdapter(planner, {**base, 'output.ros2_control.mode': 'per_finger',
                                         'output.ros2_control.layout': 'separate',
                                         f'output.ros2_control.{param}': 'gains'}, FINGERS)


def test_an_adapter_named_twice_is_refused():
    with pytest.raises(InputError, match='twice'):
        adapter_names({'output.adapter': ['ros2_control', 'ros2_control']})
    assert adapter_names({'output.adapter': ['leap', 'cartesian']}) == ('leap', 'cartesian')


def _rotation(axis, angle):
    """Return the rotation about a unit axis by an angle (Rodrigues' formula)."""
    u = np.asarray(axis, float) / np.linalg.norm(axis)
    U = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
    return np.eye(3) + np.sin(angle) * U + (1.0 - np.cos(angle)) * U @ U


@pytest.mark.parametrize('fmt', ['matrix', 'diagonal'])
def test_cartesian_gains_in_a_frame_turned_about_no_axis_of_the_base(ros, fmt):
    """
    A controller frame turned about an oblique axis: what is sent is R^T K_f R, scaled.

    The test above turns 90 deg about z, for which R^T K R and R K R^T agree on its K_f (the
    wrong direction passed). Here R_base_ctrl is oblique and K_f, D_f are full: the sent
    matrix gives the same energy as K_f for every displacement (x_ctrl^T K_c x_ctrl =
    (R x_ctrl)^T K_f (R x_ctrl)), stiffness and damping each with its own scale, and the
    diagonal format appends each gain's own rotational value, scaled, and reports the
    coupling it drops.
    """
    values = {**ALLEGRO, **INITIAL_GAINS, 'output.cartesian.format': fmt,
              'output.cartesian.frame': 'link_3.0_tip',
              'output.cartesian.stiffness_scale': 2.0, 'output.cartesian.damping_scale': 3.0,
              'output.cartesian.rotational_stiffness': 0.3,
              'output.cartesian.rotational_damping': 0.02}
    R = _rotation([1.0, 2.0, 3.0], 0.7)
    A = np.array([[3.0, 1.0, 0.5], [0.0, 2.0, -1.0], [0.2, 0.0, 1.5]])
    K_f = 40.0 * A @ A.T + 50.0 * np.eye(3)
    D_f = 0.1 * A.T @ A + 0.05 * np.eye(3)
    adapter, got_k, got_d = _cartesian_sent(ros, values, K_f, D_f, frame_rotation=lambda f: R)
    rng = np.random.default_rng(3)
    if fmt == 'matrix':
        K_c = np.reshape(got_k[-1], (3, 3)) / 2.0
        D_c = np.reshape(got_d[-1], (3, 3)) / 3.0
        for x in rng.normal(size=(5, 3)):  # the same energy in both frames
            assert_allclose(x @ K_c @ x, (R @ x) @ K_f @ (R @ x), rtol=1e-12)
            assert_allclose(x @ D_c @ x, (R @ x) @ D_f @ (R @ x), rtol=1e-12)
        # and the same force: f_ctrl = R^T f_base for x_base = R x_ctrl
        x = rng.normal(size=3)
        assert_allclose(K_c @ x, R.T @ (K_f @ (R @ x)), rtol=1e-12, atol=1e-12)
        assert_allclose(D_c @ x, R.T @ (D_f @ (R @ x)), rtol=1e-12, atol=1e-12)
    else:
        # the diagonal in the controller's frame: the energy along each of its axes
        k_axes = [(R[:, i] @ K_f @ R[:, i]) for i in range(3)]
        d_axes = [(R[:, i] @ D_f @ R[:, i]) for i in range(3)]
        assert_allclose(got_k[-1], 2.0 * np.array(k_axes + [0.3] * 3), rtol=1e-12)
        assert_allclose(got_d[-1], 3.0 * np.array(d_axes + [0.02] * 3), rtol=1e-12)
        # the coupling dropped: ||K_c - diag|| / ||K_c|| (a rotation keeps ||K||)
        off = np.sqrt(np.sum(K_f ** 2) - np.sum(np.square(k_axes)))
        want = f'{100 * off / np.linalg.norm(K_f):.1f} %'
        assert dict(adapter.status().values)['diagonal error index'] == want
        assert want != '0.0 %'
    adapter.close()


@pytest.mark.parametrize('fmt', ['matrix', 'diagonal'])
def test_cartesian_bounds_each_axis_of_what_it_sends(ros, fmt):
    """
    ``output.cartesian.stiffness_max`` / ``damping_max`` bound every axis sent (in SI).

    A diagonal is clipped; a matrix whose diagonal exceeds the bound is scaled down to it
    and stays positive semi-definite; axes below the bound are kept.
    """
    values = {**ALLEGRO, **INITIAL_GAINS, 'output.cartesian.format': fmt,
              'output.cartesian.stiffness_max': 150.0, 'output.cartesian.damping_max': 1.5}
    K_f = np.diag([100.0, 200.0, 300.0])
    K_f[0, 1] = K_f[1, 0] = 20.0
    D_f = np.diag([1.0, 2.0, 3.0])
    adapter, got_k, got_d = _cartesian_sent(ros, values, K_f, D_f)  # the base frame
    if fmt == 'diagonal':
        assert_allclose(got_k[-1][:3], [100.0, 150.0, 150.0])
        assert_allclose(got_d[-1][:3], [1.0, 1.5, 1.5])
    else:
        K, D = np.reshape(got_k[-1], (3, 3)), np.reshape(got_d[-1], (3, 3))
        assert_allclose(np.diag(K), [100.0, 150.0, 150.0])
        assert_allclose(np.diag(D), [1.0, 1.5, 1.5])
        assert np.linalg.eigvalsh(K)[0] >= 0.0 and np.linalg.eigvalsh(D)[0] >= 0.0
        assert_allclose(K, K.T)
    adapter.close()


def test_allegro_ros2_does_not_ramp_from_a_gain_in_force_that_is_not_a_double(ros):
    """
    A gain the driver declares as an integer: an ERROR naming it, and nothing is sent.

    Read as a double it would be 0.0 (the ParameterValue's unset field): the ramp would
    start there, far from the driver's gain, and step the joint to it.
    """
    from compliance_planner.adapters.allegro_ros2 import AllegroRos2Adapter
    _, ex, make_node = ros
    values = {**ALLEGRO, **NAMING, 'output.allegro_ros2.rate': 20.0}
    driver_node = make_node('dev_ah_v4')
    odd = 'p_gain/Ring/ah_joint31'
    driver = StandInAllegroDriver(driver_node, [n for n in _allegro_names() if n != odd],
                                  1.0, 0.1)
    driver_node.declare_parameter(odd, 2)  # an integer parameter
    driver.received.clear()
    planner = make_node('compliance_planner')
    adapter = AllegroRos2Adapter(planner, values, FINGERS)
    pushed_and_failed = _pusher(adapter, planner)
    assert _spin_until(ex, pushed_and_failed)
    msg = adapter.status().message
    assert 'no double parameter' in msg and repr(odd) in msg, msg
    _spin_until(ex, lambda: pushed_and_failed() and False, timeout=0.5)
    assert not driver.received
    adapter.close()


@pytest.mark.filterwarnings('ignore:overflow encountered:RuntimeWarning')  # the overflow itself
def test_ros2_control_withholds_gains_that_its_scale_makes_infinite(ros):
    """
    A scale that overflows the gains (1e308 x 5 N*m/rad): nothing is published, ERROR.

    The ramp lets out finite SI gains only; the scale is applied after it, so the adapter's
    own check is the last one before the controller.
    """
    from compliance_planner.adapters.ros2_control import NON_FINITE
    _, ex, make_node = ros
    values = {**_stiffness_layout(), 'output.ros2_control.stiffness_scale': 1e308,
              'output.ros2_control.initial_stiffness': 0.0}
    planner, adapter, got = _ros2_control_commands(ros, values)
    cmds = [_command(f, 5.0, 0.0) for f in FINGERS]
    adapter.push(cmds, now=0.0)  # activation: 0 in force, finite once scaled
    assert _spin_until(ex, lambda: len(got) >= 1)
    for t in (1.0, 2.0):
        adapter.push(cmds, now=t)
    _spin_until(ex, lambda: False, timeout=0.3)
    assert all(np.all(np.isfinite(m)) for m in got), got
    st = adapter.status()
    assert st.level == 2 and st.message == NON_FINITE, st
    adapter.close()


def test_allegro_ros2_names_a_finger_digit_without_a_label(ros):
    from compliance_planner.adapters.allegro_ros2 import AllegroRos2Adapter
    _, _, make_node = ros
    planner = make_node('compliance_planner')
    values = {**ALLEGRO, **NAMING, 'output.allegro_ros2.finger_labels': ['Thumb', 'Index']}
    with pytest.raises(InputError,
                       match=r'finger_labels: no label for finger digit 2 of .ah_joint2\d.'):
        AllegroRos2Adapter(planner, values, FINGERS)
