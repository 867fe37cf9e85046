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
The offline replay's damping topics and damped diagnostics, as the node publishes them.

The damping messages of every step are checked against
:func:`compliance_planner.damping.finger_damping` computed independently from the stiffness
messages the replay wrote for that step (and the hand's J and M at that moment); the damping
values in ``/diagnostics`` against the damping messages written before them.
"""

from pathlib import Path

from compliance_planner.damping import finger_damping
from compliance_planner.damping_outputs import damping_status_key, damping_statuses
from compliance_planner.node_logic import ERROR, OK, reason_key, Status, WARN
import compliance_planner.outputs as outputs
import compliance_planner.replay as replay
import numpy as np
from numpy.testing import assert_allclose
import pytest

pytest.importorskip('pinocchio')

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / 'test' / 'data'
PARAMS = ROOT / 'config' / 'allegro_right.yaml'
DAMPING_KEYS = {'joint_damping_diagonal', 'fingertip_damping_error',
                'diagonal_damping_ratio_min', 'diagonal_damping_ratio_max'}


class _Recording(replay.OfflineNode):
    """An OfflineNode that keeps, per published step, J and M as the damping saw them."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.published = []  # (step output, finger -> (J, M), the step's messages)

    def _publish(self, out, t_ns):
        hand = self.hand
        state = {f.finger: (np.array(hand.contact_jacobian(f.finger, f.position)),
                            np.array(hand.joint_inertia(f.finger))) for f in out.fingers}
        start = len(self._out)
        super()._publish(out, t_ns)
        self.published.append((out, state, self._out[start:]))


def _run(name):
    node = _Recording(PARAMS)
    replay.replay_offline(DATA / f'{name}.mcap', None, params_file=PARAMS, node=node)
    return node


def _data(msg):
    return np.asarray(msg.data, dtype=float)


def _dims(msg):
    return [(d.label, d.size, d.stride) for d in msg.layout.dim], msg.layout.data_offset


@pytest.mark.parametrize('name', ['sphere_grasp', 'contact_loss'])
def test_offline_damping_is_the_damping_of_the_replayed_stiffness(name):
    """Every step: finger_damping of the written stiffness messages, to 1e-9 of its norm."""
    node = _run(name)
    s = node.damping.settings
    fingers = node.fingers
    assert node.published
    for out, state, sent in node.published:
        topics = [t for t, _, _ in sent]
        # the node's publish order: every stiffness triple, every damping triple, achieved
        assert topics == ([f'/fingers/{f}/{n}' for f in fingers for n in outputs.FINGER_OUTPUTS]
                          + [f'/fingers/{f}/{n}' for f in fingers
                             for n in outputs.DAMPING_OUTPUTS]
                          + ['/compliance_planner/achieved_stiffness'])
        msgs = {t: m for t, _, m in sent}
        for fo in out.fingers:
            f = fo.finger
            n = len(fo.joint_names)
            J, M = state[f]
            K_f = _data(msgs[f'/fingers/{f}/stiffness']).reshape(3, 3)
            K_t = _data(msgs[f'/fingers/{f}/joint_stiffness']).reshape(n, n)
            k = _data(msgs[f'/fingers/{f}/joint_stiffness_diagonal'])
            ref = finger_damping(
                finger=f, joints=tuple(fo.joint_names), J=J, M=M, K_theta=K_t, K_f=K_f,
                joint_stiffness_diagonal=k, zeta=s.zeta, method=s.method,
                zero_mode_damping=s.zero_mode_damping, armature=s.armature[f],
                joint_damping_max=s.joint_damping_max[f],
                singular_value_min=s.singular_value_min)
            for topic, expected, shape in (
                    ('damping', ref.fingertip_damping, (3, 3)),
                    ('joint_damping', ref.joint_damping, (n, n)),
                    ('joint_damping_diagonal', ref.joint_damping_diagonal, (n,))):
                got = _data(msgs[f'/fingers/{f}/{topic}']).reshape(shape)
                scale = max(float(np.max(np.abs(expected))), 1e-300)
                assert_allclose(got, expected, rtol=0, atol=1e-9 * scale, err_msg=topic)
            for a, b in zip(outputs.FINGER_OUTPUTS, outputs.DAMPING_OUTPUTS):
                # the damping layouts are the stiffness ones
                assert _dims(msgs[f'/fingers/{f}/{b}']) == _dims(msgs[f'/fingers/{f}/{a}'])


def test_goldens_hold_the_damping_topics_and_damped_diagnostics():
    """One damping message per stiffness message; finger statuses carry the damping report."""
    summary, inputs, recorded = replay.read_inputs(DATA / 'sphere_grasp.mcap')
    for f in ('index', 'middle', 'ring', 'thumb'):
        counts = {len(recorded[f'/fingers/{f}/{n}'])
                  for n in outputs.FINGER_OUTPUTS + outputs.DAMPING_OUTPUTS}
        assert len(counts) == 1 and counts.pop() > 0
        for a, b in zip(outputs.FINGER_OUTPUTS, outputs.DAMPING_OUTPUTS):
            assert _dims(recorded[f'/fingers/{f}/{b}'][0].message) == _dims(
                recorded[f'/fingers/{f}/{a}'][0].message)
    last = recorded['/diagnostics'][-1].message
    fingers = [st for st in last.status if ': finger ' in st.name]
    assert len(fingers) == 4
    for st in fingers:
        assert DAMPING_KEYS <= {kv.key for kv in st.values}, st.name


@pytest.mark.parametrize('name', ['nan_message', 'contact_loss'])
def test_offline_diagnostics_carry_the_published_damping(name):
    """Each finger status of /diagnostics names the damping diagonal last written for it."""
    node = _Recording(PARAMS)
    summary, inputs, _ = replay.read_inputs(DATA / f'{name}.mcap')
    produced = node.run(inputs)
    last_diagonal = {}
    checked = 0
    for topic, _, msg in produced:
        if topic.endswith('/joint_damping_diagonal'):
            last_diagonal[topic.split('/')[2]] = _data(msg)
        elif topic == '/diagnostics':
            for st in msg.status:
                if ': finger ' not in st.name or st.name.split()[-1] not in last_diagonal:
                    continue
                values = {kv.key: kv.value for kv in st.values}
                assert DAMPING_KEYS <= set(values), st.name
                shown = np.array([float(v) for v in values['joint_damping_diagonal'].split()])
                d = last_diagonal[st.name.split()[-1]]
                assert_allclose(shown, d, rtol=1e-5, atol=1e-12)  # printed with 6 digits
                checked += 1
    assert checked >= 4


class _Damping:
    """A DampingOutputs stand-in: fixed errors and status values."""

    def __init__(self, errors):
        self._errors = errors

    def errors(self):
        return dict(self._errors)

    def status_values(self, finger):
        return (('joint_damping_diagonal', '0.1 0.2'),)


def test_damping_statuses_add_values_and_errors():
    """Values appended to finger statuses only; a withheld damping makes the finger ERROR."""
    statuses = [Status(OK, 'compliance_planner: planner', 'ok', (('plans', '1'),)),
                Status(OK, 'compliance_planner: finger index', 'ok'),
                Status(WARN, 'compliance_planner: finger ring', 'out of contact'),
                Status(ERROR, 'compliance_planner: finger thumb', 'singular')]
    damping = _Damping({'ring': 'damping withheld, last safe damping kept: x',
                        'thumb': 'damping withheld, last safe damping kept: y'})
    out = damping_statuses(statuses, damping)
    assert out[0] == statuses[0]
    assert out[1] == Status(OK, statuses[1].name, 'ok', (('joint_damping_diagonal', '0.1 0.2'),))
    assert out[2].level == ERROR and out[2].message == damping.errors()['ring']
    assert out[3].level == ERROR and out[3].message == (
        'singular; damping withheld, last safe damping kept: y')
    assert damping_status_key(damping) == tuple(
        (f, reason_key(v)) for f, v in sorted(damping.errors().items()))
    assert damping_status_key(_Damping({})) == ()


def test_the_idle_damping_has_a_status_key_of_its_own():
    """Idle and active without errors differ, so a switch publishes /diagnostics at once."""
    assert damping_status_key(_Damping({}), active=False) != damping_status_key(_Damping({}))
