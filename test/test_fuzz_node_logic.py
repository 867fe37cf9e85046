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
Property-based fuzzing of the node's ROS-free core (:class:`PlannerCore`), Allegro right hand.

Hypothesis draws sequences of inputs, each valid or broken in one way (wrong sizes, NaN, inf,
zero and non-unit quaternions, unknown and missing joints, foreign frame ids, stamps out of
order or from the future, asymmetric, indefinite and huge stiffnesses, negative weights),
interleaved with parameter changes (bounds, limits, rates, weights, timeouts), clock jumps
and steps. After every call (:func:`check_invariants`):

- no ``on_*`` method raises (the node's callbacks call them unguarded: an exception there
  would take the node down); ``step`` raises nothing;
- a rejected input turns the planner status to ERROR with a message that names the topic;
- every published K_f and K_theta is finite, exactly symmetric and PSD; each K_f's eigenvalues
  stay within [0, max(spring_max, free-space stiffness)] and the diagonal gains within
  [0, max(joint_stiffness_max, free-space joint stiffness)]; the achieved K_o is finite,
  symmetric and PSD (the node plans no preloads).
"""

from dataclasses import replace
import math
from pathlib import Path

from compliance_planner.node_logic import ERROR, LEVEL_NAMES, PlannerCore
from compliance_planner.parameters import weights_matrix
from compliance_planner.replay import build_core
from compliance_planner.scenarios import build_scenario
from compliance_planner.spatial import Pose
from hypothesis import given, HealthCheck, settings, strategies as st
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
PARAMS = ROOT / 'config' / 'allegro_right.yaml'
CI_SETTINGS = settings(max_examples=150, deadline=None, derandomize=True, database=None,
                       suppress_health_check=list(HealthCheck))


class Baseline:
    """Valid inputs of the sphere grasp at t = 0 (numpy), and the hand's core template."""

    def __init__(self) -> None:
        self.template, self.values = build_core(PARAMS)
        msgs = {topic: msg for topic, _, msg in
                build_scenario('sphere_grasp', PARAMS, duration_ms=0).messages}
        self.frame = self.template.config.base_frame
        c = msgs['/contacts']
        self.positions = np.array([[p['position'][a] for a in 'xyz'] for p in c['poses']])
        self.quaternions = np.array([[p['orientation'][a] for a in 'xyzw']
                                     for p in c['poses']])
        js = msgs['/joint_states']
        self.joint_names = list(js['name'])
        self.joint_positions = np.array(js['position'], dtype=float)
        self.desired = np.array(msgs['/desired_stiffness']['data'], dtype=float)
        pose = msgs['/compliance_frame']['pose']
        self.center = np.array([pose['position'][a] for a in 'xyz'])
        self.stamp_ns = 1_750_000_000 * 10 ** 9
        self.k_joint_max = max(max(self.values[f'limits.{f}.joint_stiffness_max'])
                               for f in self.template.config.fingers)

    def core(self) -> PlannerCore:
        """Return a fresh core sharing the (stateless between plans) hand and gain models."""
        t = self.template
        return PlannerCore(t.config, t._hand, t._gains)

    def feed_valid(self, core: PlannerCore, now: float) -> None:
        """Give the core one valid message of every input."""
        assert core.on_joint_states(self.joint_names, self.joint_positions,
                                    stamp_ns=self.stamp_ns, now=now)
        assert core.on_contacts(self.positions, self.quaternions, frame_id=self.frame,
                                stamp_ns=self.stamp_ns, now=now)
        assert core.on_desired(self.desired, stamp_ns=self.stamp_ns, now=now)
        assert core.on_compliance_frame(self.center, [0.0, 0.0, 0.0, 1.0], frame_id=self.frame,
                                        stamp_ns=self.stamp_ns, now=now)


@pytest.fixture(scope='module')
def baseline() -> Baseline:
    return Baseline()


_BASE: list[Baseline] = []


def _baseline() -> Baseline:
    if not _BASE:
        _BASE.append(Baseline())
    return _BASE[0]


# --- the faults -------------------------------------------------------------------------------

#: fault name -> (topic whose rejection it must cause, or None when the input is valid)
CONTACT_FAULTS = {
    'valid': None, 'finger_out_of_contact': None, 'all_out_of_contact': None,
    'too_few_poses': 'contacts', 'too_many_poses': 'contacts', 'inf_position': 'contacts',
    'zero_quaternion': 'contacts', 'nan_quaternion': 'contacts',
    'non_unit_quaternion': 'contacts', 'slightly_non_unit_quaternion': None,
    'foreign_frame': 'contacts', 'empty_frame': 'contacts', 'old_stamp': None,
    'future_stamp': None, 'moved': None,
}
JOINT_FAULTS = {
    'valid': None, 'missing_finger': None, 'unknown_names_only': None, 'extra_unknown': None,
    'nan_position': 'joint_states', 'inf_position': 'joint_states',
    'length_mismatch': 'joint_states', 'empty': None, 'shuffled': None, 'huge_angles': None,
}
DESIRED_FAULTS = {
    'valid': None, 'upper_triangle': None, 'indefinite': None, 'huge_1e12': None,
    'huge_1e300': None, 'zero': None, 'negative_definite': None,
    'asymmetric': 'desired_stiffness', 'nan': 'desired_stiffness', 'inf': 'desired_stiffness',
    'wrong_size_35': 'desired_stiffness', 'empty': 'desired_stiffness',
    'wrong_size_100': 'desired_stiffness',
}
WEIGHT_FAULTS = {
    'valid': None, 'zeros_some': None, 'negative': 'desired_stiffness_weights',
    'nan': 'desired_stiffness_weights', 'wrong_size': 'desired_stiffness_weights',
}
FRAME_FAULTS = {
    'valid': None, 'moved': None, 'nan_position': 'compliance_frame',
    'zero_quaternion': 'compliance_frame', 'foreign_frame': 'compliance_frame',
}
CONFIG_CHANGES = ('spring_max_low', 'spring_max_zero', 'spring_min_high', 'rates_off',
                  'rates_tiny', 'free_space_zero', 'weights_diag', 'timeout_tiny',
                  'timeout_off', 'on_stale_hold', 'watch_desired', 'restore')

#: Every fault injected by the node and soak tests too (names are shared with them).
ALL_FAULTS = ([f'contacts:{k}' for k in CONTACT_FAULTS] + [f'joint_states:{k}' for k in
                                                           JOINT_FAULTS]
              + [f'desired_stiffness:{k}' for k in DESIRED_FAULTS]
              + [f'desired_stiffness_weights:{k}' for k in WEIGHT_FAULTS]
              + [f'compliance_frame:{k}' for k in FRAME_FAULTS]
              + [f'config:{k}' for k in CONFIG_CHANGES])


def contact_message(base: Baseline, fault: str, rng: np.random.Generator):
    """Return (positions, quaternions, frame_id, stamp_ns) of a contacts message with a fault."""
    P, Q = base.positions.copy(), base.quaternions.copy()
    frame, stamp = base.frame, base.stamp_ns
    i = int(rng.integers(len(P)))
    if fault == 'finger_out_of_contact':
        P[i] = math.nan
        Q[i] = math.nan
    elif fault == 'all_out_of_contact':
        P[:] = math.nan
    elif fault == 'too_few_poses':
        P, Q = P[:-1], Q[:-1]
    elif fault == 'too_many_poses':
        P, Q = np.vstack([P, P[:1]]), np.vstack([Q, Q[:1]])
    elif fault == 'inf_position':
        P[i, int(rng.integers(3))] = math.inf
    elif fault == 'zero_quaternion':
        Q[i] = 0.0
    elif fault == 'nan_quaternion':
        Q[i, 3] = math.nan
    elif fault == 'non_unit_quaternion':
        Q[i] *= 2.0
    elif fault == 'slightly_non_unit_quaternion':
        Q[i] *= 1.0 + 5e-4
    elif fault == 'foreign_frame':
        frame = 'world'
    elif fault == 'empty_frame':
        frame = ''
    elif fault == 'old_stamp':
        stamp -= 10 ** 12
    elif fault == 'future_stamp':
        stamp += 10 ** 15
    elif fault == 'moved':
        P = P + rng.normal(scale=0.002, size=P.shape)
    return P, Q, frame, stamp


def joint_message(base: Baseline, fault: str, rng: np.random.Generator):
    """Return (names, positions) of a joint-states message with a fault."""
    names, pos = list(base.joint_names), base.joint_positions.copy()
    if fault == 'missing_finger':
        k = int(rng.integers(4)) * 4
        names, pos = names[:k] + names[k + 4:], np.concatenate([pos[:k], pos[k + 4:]])
    elif fault == 'unknown_names_only':
        names = [f'bogus_{n}' for n in names]
    elif fault == 'extra_unknown':
        names, pos = names + ['wrist', 'joint_99.0'], np.concatenate([pos, [1.0, 2.0]])
    elif fault == 'nan_position':
        pos[int(rng.integers(pos.size))] = math.nan
    elif fault == 'inf_position':
        pos[int(rng.integers(pos.size))] = -math.inf
    elif fault == 'length_mismatch':
        pos = pos[:-1]
    elif fault == 'empty':
        names, pos = [], np.zeros(0)
    elif fault == 'shuffled':
        order = rng.permutation(len(names))
        names, pos = [names[j] for j in order], pos[order]
    elif fault == 'huge_angles':
        pos = pos + rng.choice([-100.0, 100.0, 1e6], pos.size)
    return names, pos


def desired_values(base: Baseline, fault: str, rng: np.random.Generator) -> np.ndarray:
    """Return the data of a desired-stiffness message with a fault."""
    K = base.desired.reshape(6, 6) * rng.uniform(0.2, 5.0)
    if fault == 'upper_triangle':
        return K[np.triu_indices(6)]
    if fault == 'indefinite':
        A = rng.normal(size=(6, 6)) * 300.0
        K = A + A.T
    elif fault == 'huge_1e12':
        K = K * 1e12
    elif fault == 'huge_1e300':
        K = K * 1e300
    elif fault == 'zero':
        K = np.zeros((6, 6))
    elif fault == 'negative_definite':
        K = -K
    elif fault == 'asymmetric':
        K[0, 1] += 50.0
    elif fault == 'nan':
        K[2, 2] = math.nan
    elif fault == 'inf':
        K[4, 1] = K[1, 4] = math.inf
    elif fault == 'wrong_size_35':
        return K.reshape(-1)[:35]
    elif fault == 'empty':
        return np.zeros(0)
    elif fault == 'wrong_size_100':
        return np.zeros(100)
    return K.reshape(-1)


def weight_values(fault: str, rng: np.random.Generator) -> np.ndarray:
    """Return the data of a weights message with a fault."""
    W = np.ones((6, 6))
    if fault == 'zeros_some':
        W[3:, 3:] = 0.0
    elif fault == 'negative':
        W[1, 1] = -1.0
    elif fault == 'nan':
        W[0, 5] = W[5, 0] = math.nan
    elif fault == 'wrong_size':
        return np.ones(7)
    return W.reshape(-1)


def frame_message(base: Baseline, fault: str, rng: np.random.Generator):
    """Return (position, quaternion, frame_id) of a compliance-frame message with a fault."""
    p, q, frame = base.center.copy(), np.array([0.0, 0.0, 0.0, 1.0]), base.frame
    if fault == 'moved':
        p = p + rng.normal(scale=0.01, size=3)
    elif fault == 'nan_position':
        p[1] = math.nan
    elif fault == 'zero_quaternion':
        q = np.zeros(4)
    elif fault == 'foreign_frame':
        frame = 'odom'
    return p, q, frame


def changed_config(base: Baseline, change: str):
    """Return the core's configuration after one run-time parameter change."""
    c = base.template.config
    return {
        'spring_max_low': replace(c, spring_max=40.0),
        'spring_max_zero': replace(c, spring_max=0.0, spring_min=0.0),
        'spring_min_high': replace(c, spring_min=500.0),
        'rates_off': replace(c, max_stiffness_rate=0.0, max_joint_stiffness_rate=0.0),
        'rates_tiny': replace(c, max_stiffness_rate=1.0, max_joint_stiffness_rate=0.01),
        'free_space_zero': replace(c, free_space_stiffness=0.0, free_space_joint_stiffness=0.0),
        'weights_diag': replace(c, default_weights=weights_matrix(
            list(np.eye(6).reshape(-1) + 0.01))),
        'timeout_tiny': replace(c, input_timeout=1e-3),
        'timeout_off': replace(c, input_timeout=0.0),
        'on_stale_hold': replace(c, on_stale='hold'),
        'watch_desired': replace(c, watched_inputs=('contacts', 'joint_states',
                                                    'desired_stiffness')),
        'restore': c,
    }[change]


# --- the invariants ---------------------------------------------------------------------------

def assert_safe_gain(name: str, K: np.ndarray, *, upper: float | None = None) -> None:
    """Assert K finite, exactly symmetric, PSD (to rounding) and, if given, eig <= upper."""
    K = np.asarray(K, dtype=float)
    assert K.ndim == 2 and K.shape[0] == K.shape[1], f'{name}: shape {K.shape}'
    assert np.isfinite(K).all(), f'{name}: non-finite {K}'
    assert np.array_equal(K, K.T), f'{name}: not symmetric'
    w = np.linalg.eigvalsh(K)
    scale = max(float(np.abs(K).max(initial=0.0)), 1e-300)
    assert w.min(initial=0.0) >= -1e-9 * scale, f'{name}: not PSD, min eigenvalue {w.min()}'
    if upper is not None:
        assert w.max(initial=0.0) <= upper * (1 + 1e-9) + 1e-9, \
            f'{name}: eigenvalue {w.max()} above the limit {upper}'


def check_output(out, *, k_max: float, kj_max: float) -> None:
    """Assert the invariants of one StepOutput."""
    if out is None:
        return
    assert np.isfinite(out.achieved_stiffness).all()
    assert_safe_gain('achieved_stiffness', out.achieved_stiffness)
    for f in out.fingers:
        assert_safe_gain(f'{f.finger}/stiffness', f.stiffness, upper=k_max)
        assert_safe_gain(f'{f.finger}/joint_stiffness', f.joint_stiffness)
        d = np.asarray(f.joint_stiffness_diagonal)
        assert d.shape == (len(f.joint_names),)
        assert np.isfinite(d).all() and (d >= 0).all(), f'{f.finger} diagonal {d}'
        assert (d <= kj_max * (1 + 1e-9)).all(), f'{f.finger} diagonal {d} above {kj_max}'


def check_diagnostics(core: PlannerCore, now: float, rejected_topic: str | None) -> None:
    """Assert the statuses are well formed and name a rejected input."""
    statuses = core.diagnostics(now)
    assert statuses and all(s.level in LEVEL_NAMES for s in statuses)
    assert len(statuses) == 1 + len(core.config.fingers)
    planner = statuses[0]
    if rejected_topic is not None:
        assert planner.level == ERROR, planner
        assert f'rejected {rejected_topic} message' in planner.message, planner.message
    for s in statuses:
        assert isinstance(s.message, str) and s.message


_action = st.one_of(
    st.tuples(st.just('contacts'), st.sampled_from(sorted(CONTACT_FAULTS))),
    st.tuples(st.just('joint_states'), st.sampled_from(sorted(JOINT_FAULTS))),
    st.tuples(st.just('desired_stiffness'), st.sampled_from(sorted(DESIRED_FAULTS))),
    st.tuples(st.just('desired_stiffness_weights'), st.sampled_from(sorted(WEIGHT_FAULTS))),
    st.tuples(st.just('compliance_frame'), st.sampled_from(sorted(FRAME_FAULTS))),
    st.tuples(st.just('config'), st.sampled_from(CONFIG_CHANGES)),
    st.tuples(st.just('clock'), st.sampled_from(('1ms', '10ms', '0.6s', '10s', 'back'))),
    st.tuples(st.just('step'), st.booleans()),
)


def apply_action(core: PlannerCore, base: Baseline, action: tuple, now: float,
                 rng: np.random.Generator) -> tuple[float, str | None]:
    """Apply one action; return the new time and the topic that must be rejected (or None)."""
    kind, what = action
    stamp = base.stamp_ns + int(now * 1e9)
    if kind == 'contacts':
        P, Q, frame, s = contact_message(base, what, rng)
        ok = core.on_contacts(P, Q, frame_id=frame, stamp_ns=s + int(now * 1e9), now=now)
        expect = CONTACT_FAULTS[what]
    elif kind == 'joint_states':
        names, pos = joint_message(base, what, rng)
        ok = core.on_joint_states(names, pos, stamp_ns=stamp, now=now)
        expect = JOINT_FAULTS[what]
    elif kind == 'desired_stiffness':
        ok = core.on_desired(desired_values(base, what, rng), stamp_ns=stamp, now=now)
        expect = DESIRED_FAULTS[what]
    elif kind == 'desired_stiffness_weights':
        ok = core.on_weights(weight_values(what, rng), stamp_ns=stamp, now=now)
        expect = WEIGHT_FAULTS[what]
    elif kind == 'compliance_frame':
        p, q, frame = frame_message(base, what, rng)
        ok = core.on_compliance_frame(p, q, frame_id=frame, stamp_ns=stamp, now=now)
        expect = FRAME_FAULTS[what]
    elif kind == 'config':
        core.configure(changed_config(base, what))
        return now, None
    elif kind == 'clock':
        return now + {'1ms': 1e-3, '10ms': 1e-2, '0.6s': 0.6, '10s': 10.0,
                      'back': -0.05}[what], None
    else:
        return now, None
    assert isinstance(ok, bool)
    assert ok == (expect is None), f'{kind}:{what} accepted={ok}'
    return now, expect


@CI_SETTINGS
@given(st.lists(_action, min_size=1, max_size=25), st.integers(0, 2 ** 32 - 1),
       st.booleans())
def test_core_survives_any_input_sequence(actions, seed, start_valid):
    base = _baseline()
    core = base.core()
    rng = np.random.default_rng(seed)
    now = 100.0
    if start_valid:
        base.feed_valid(core, now)
    k_max = max(base.template.config.spring_max, base.template.config.free_space_stiffness)
    kj_max = max(base.k_joint_max, base.template.config.free_space_joint_stiffness)
    for action in actions:
        now, rejected = apply_action(core, base, action, now, rng)
        if rejected is not None:
            check_diagnostics(core, now, rejected)
        if action[0] in ('step', 'config') or action[0] != 'clock' and rng.random() < 0.5:
            out = core.step(now, always=bool(action[1]) if action[0] == 'step' else False)
            check_output(out, k_max=k_max, kj_max=kj_max)
        check_diagnostics(core, now, None)
    check_output(core.step(now + 1e-3, always=True), k_max=k_max, kj_max=kj_max)


# --- one test per fault, on a core that is planning ------------------------------------------

@pytest.mark.parametrize('fault', ALL_FAULTS)
def test_each_fault_on_a_planning_core(baseline, fault):
    """Inject one fault into a core that has a plan; check rejection, diagnostics, outputs."""
    core = baseline.core()
    now = 10.0
    baseline.feed_valid(core, now)
    first = core.step(now)
    assert first is not None and first.planned
    k_max = max(baseline.template.config.spring_max, 50.0)
    kj_max = baseline.k_joint_max
    rng = np.random.default_rng(3)
    topic, what = fault.split(':')
    now += 1e-3
    now, rejected = apply_action(core, baseline, (topic, what), now, rng)
    check_diagnostics(core, now, rejected)
    out = core.step(now)
    check_output(out, k_max=k_max, kj_max=kj_max)
    if rejected is not None:
        # the last good plan stands: a rejected input does not replan
        assert out is None or not out.planned
        names = {'contacts': 'contacts', 'joint_states': 'joint_states',
                 'desired_stiffness': 'desired_stiffness.data',
                 'desired_stiffness_weights': 'desired_stiffness_weights.data',
                 'compliance_frame': 'compliance_frame'}
        assert names[rejected] in core.diagnostics(now)[0].message
    # a valid message afterwards recovers: the ERROR clears and planning resumes
    now += 1e-3
    baseline.feed_valid(core, now)
    core.configure(baseline.template.config)
    core.on_compliance_frame(baseline.center, [0.0, 0.0, 0.0, 1.0], frame_id=baseline.frame,
                             stamp_ns=baseline.stamp_ns, now=now)
    core.on_weights(np.ones(36), stamp_ns=baseline.stamp_ns, now=now)
    again = core.step(now)
    check_output(again, k_max=k_max, kj_max=kj_max)
    assert core.diagnostics(now)[0].level != ERROR, core.diagnostics(now)[0]


def test_missing_finger_joint_states_are_named(baseline):
    core = baseline.core()
    names, pos = joint_message(baseline, 'missing_finger', np.random.default_rng(0))
    core.on_joint_states(names, pos, stamp_ns=baseline.stamp_ns, now=1.0)
    core.on_contacts(baseline.positions, baseline.quaternions, frame_id=baseline.frame,
                     stamp_ns=baseline.stamp_ns, now=1.0)
    core.on_desired(baseline.desired, stamp_ns=baseline.stamp_ns, now=1.0)
    assert core.step(1.0) is None
    missing = sorted(set(baseline.joint_names) - set(names))
    message = core.diagnostics(1.0)[0].message
    assert message.startswith('waiting for joint_states of'), message
    assert all(j in message for j in missing), message


def test_a_misspelt_joint_name_is_suggested_in_the_waiting_reason(baseline):
    """'joint_3.0 ' (a trailing space) for joint_3.0: the reason names the likely typo."""
    core = baseline.core()
    names = list(baseline.joint_names)
    k = names.index('joint_3.0')
    names[k] = 'joint_3.0 '
    core.on_joint_states(names, baseline.joint_positions, stamp_ns=baseline.stamp_ns, now=1.0)
    core.on_contacts(baseline.positions, baseline.quaternions, frame_id=baseline.frame,
                     stamp_ns=baseline.stamp_ns, now=1.0)
    core.on_desired(baseline.desired, stamp_ns=baseline.stamp_ns, now=1.0)
    assert core.step(1.0) is None
    message = core.diagnostics(1.0)[0].message
    assert message == ('waiting for joint_states of joint_3.0 (joint_states has names that are '
                       "no joint of the hand: 'joint_3.0 ' for 'joint_3.0'?)"), message
    # names far from every joint (an arm's) give no hint
    core = baseline.core()
    core.on_joint_states([*names[:k], 'elbow', *names[k + 1:]], baseline.joint_positions,
                         stamp_ns=baseline.stamp_ns, now=1.0)
    core.on_contacts(baseline.positions, baseline.quaternions, frame_id=baseline.frame,
                     stamp_ns=baseline.stamp_ns, now=1.0)
    core.on_desired(baseline.desired, stamp_ns=baseline.stamp_ns, now=1.0)
    assert core.step(1.0) is None
    assert core.diagnostics(1.0)[0].message == 'waiting for joint_states of joint_3.0'


def test_contacts_without_joint_states_wait_and_say_so(baseline):
    core = baseline.core()
    core.on_contacts(baseline.positions, baseline.quaternions, frame_id=baseline.frame,
                     stamp_ns=baseline.stamp_ns, now=1.0)
    core.on_desired(baseline.desired, stamp_ns=baseline.stamp_ns, now=1.0)
    assert core.step(1.0) is None
    assert 'waiting for joint_states of joint_0.0' in core.diagnostics(1.0)[0].message


def test_center_far_away_still_gives_safe_gains(baseline):
    core = baseline.core()
    baseline.feed_valid(core, 1.0)
    core.on_compliance_frame([1e6, -1e6, 1e6], [0.0, 0.0, 0.0, 1.0], frame_id=baseline.frame,
                             stamp_ns=0, now=1.0)
    check_output(core.step(1.0), k_max=2000.0, kj_max=baseline.k_joint_max)
    core.configure(replace(baseline.template.config,
                           default_center=Pose(np.full(3, 1e-9), np.eye(3))))
    check_output(core.step(1.0), k_max=2000.0, kj_max=baseline.k_joint_max)


@pytest.mark.parametrize('fault', ['old_stamp', 'future_stamp'])
def test_bug_stamps_out_of_order_or_from_the_future_are_diagnosed(baseline, fault):
    core = baseline.core()
    baseline.feed_valid(core, 10.0)
    core.step(10.0)
    P, Q, frame, stamp = contact_message(baseline, fault, np.random.default_rng(0))
    core.on_contacts(P, Q, frame_id=frame, stamp_ns=stamp, now=10.001)
    core.step(10.001)
    text = ' '.join(s.message for s in core.diagnostics(10.001)).lower()
    assert 'stamp' in text, text


@pytest.mark.parametrize('fault', ['old_stamp', 'future_stamp'])
def test_joint_state_stamps_out_of_order_or_from_the_future_are_diagnosed(baseline, fault):
    """
    Joint states stamped 1000 s before the previous ones, or 1e6 s ahead: a WARN naming it.

    Before, only contacts and compliance frames were checked (docs/reliability.md, bug 9,
    named joint states too). The stamps are compared per name list: two publishers that
    split the joints, each on its own clock, are not out of order.
    """
    core = baseline.core()
    baseline.feed_valid(core, 10.0)
    core.step(10.0)
    names, q = list(baseline.joint_names), list(baseline.joint_positions)
    half = len(names) // 2
    # split across two publishers whose clocks are 0.3 s apart, interleaved: no warning
    for k in range(4):
        t = 10.001 + 0.001 * k
        for part, offset in ((slice(0, half), 0), (slice(half, None), -300_000_000)):
            assert core.on_joint_states(names[part], q[part], now=t,
                                        stamp_ns=baseline.stamp_ns + 1_000_000 * (k + 1)
                                        + offset)
            assert 'stamp' not in ' '.join(s.message for s in core.diagnostics(t)), k
    shift = -1000 * 10 ** 9 if fault == 'old_stamp' else 10 ** 15
    assert core.on_joint_states(names, q, stamp_ns=baseline.stamp_ns + shift, now=10.01)
    core.step(10.01)
    text = ' '.join(s.message for s in core.diagnostics(10.01))
    word = 'out of order' if fault == 'old_stamp' else 'ahead of the receive clock'
    assert 'joint_states.header.stamp' in text and word in text, text


def test_bug_unknown_joint_names_are_named(baseline):
    core = baseline.core()
    core.on_joint_states(['bogus_joint'], [0.1], stamp_ns=0, now=1.0)
    text = ' '.join(s.message for s in core.diagnostics(1.0))
    assert 'bogus_joint' in text, text
