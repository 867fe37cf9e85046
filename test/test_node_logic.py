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

"""PlannerCore without ROS: planning against the core, bad inputs, staleness, rate limits."""

import dataclasses
from pathlib import Path
import warnings

from compliance_planner.grasp import Contact, Grasp
from compliance_planner.joint_gains import finger_gains, spring_directions
import compliance_planner.node_logic as nl
from compliance_planner.node_logic import (
    ERROR, FingerJointGains, guard_diagonal, guard_gain, OK, parse_stiffness_values,
    PlannerCore, WARN,
)
from compliance_planner.planning import plan_grasp
from compliance_planner.spatial import Pose
import numpy as np
from numpy.testing import assert_allclose
import pytest

pytest.importorskip('pinocchio')

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / 'config' / 'allegro_right.yaml'
NO_RAMP_CORE = {'planner.max_stiffness_rate': 0.0, 'planner.max_joint_stiffness_rate': 0.0,
                'timeouts.input': 0.0}


@pytest.fixture(scope='module')
def params():
    from compliance_planner.parameters import read_parameter_file
    return read_parameter_file(CONFIG)


def make_core(params, **overrides):
    """Return (core, hand, gains, grasp) for the Allegro config with parameter overrides."""
    from compliance_planner.demo import scenario_grasp
    from compliance_planner.parameters import build_core
    values = dict(params)
    values.update(overrides)
    core, hand, gains = build_core(values)
    return core, hand, gains, scenario_grasp(hand)


def feed(core, grasp, K, now, *, positions=None, stamp=1):
    """Feed joint states, contacts and a desired stiffness at time now."""
    assert core.on_joint_states(grasp['joint_names'], grasp['joint_positions'], stamp_ns=stamp,
                                now=now)
    P = grasp['positions'] if positions is None else positions
    assert core.on_contacts(P, grasp['quaternions'], frame_id='palm_link', stamp_ns=stamp,
                            now=now)
    assert core.on_desired(np.asarray(K).reshape(-1), stamp_ns=stamp, now=now)


def desired_a(core, grasp):
    from compliance_planner.demo import PHASE_SPRINGS, realisable_stiffness
    return realisable_stiffness(grasp, PHASE_SPRINGS[0], core.config.default_center)


def expected_plan(core, hand, gains, grasp, K, in_contact=None):
    """Compute the plan independently: plan_grasp + joint_gains.finger_gains per finger."""
    cfg = core.config
    lim = gains.limits
    fingers = cfg.fingers
    in_contact = in_contact or [True] * len(fingers)
    hand.update(hand.configuration(dict(zip(grasp['joint_names'], grasp['joint_positions']))))
    contacts, uppers, Js = [], [], {}
    for i, f in enumerate(fingers):
        if not in_contact[i]:
            continue
        p, R = grasp['positions'][i], grasp['rotations'][i]
        J = hand.contact_jacobian(f, p)
        Js[f] = J
        D = spring_directions(R)
        fg0 = finger_gains(finger=f, joints=lim.joints[f], J=J, K_f=np.zeros((3, 3)),
                           directions=D, null_space_stiffness=lim.null_space_stiffness)
        reserved = np.diag(fg0.joint_stiffness)
        from compliance_planner.joint_gains import spring_upper_bounds
        u = spring_upper_bounds(J, D, joint_stiffness_max=lim.joint_stiffness_max[f],
                                joint_torque_max=lim.joint_torque_max[f],
                                max_deflection=lim.max_deflection,
                                fingertip_stiffness_max=lim.fingertip_stiffness_max,
                                reserved_stiffness=reserved)
        uppers.append(np.minimum(u, cfg.spring_max))
        contacts.append(Contact(f, Pose(p, R)))
    grasp_obj = Grasp('spatial', cfg.default_center, tuple(contacts))
    result = plan_grasp(grasp_obj, K, None, upper=np.concatenate(uppers))
    out = {}
    for i, f in enumerate(fingers):
        if f not in Js:
            continue
        R = grasp['rotations'][i]
        k = np.array([result.springs[f'{f}.{a}'] for a in 'xyz'])
        K_f = (R * k) @ R.T
        fg = finger_gains(finger=f, joints=lim.joints[f], J=Js[f], K_f=K_f,
                          directions=spring_directions(R),
                          null_space_stiffness=lim.null_space_stiffness,
                          joint_stiffness_max=lim.joint_stiffness_max[f],
                          singular_value_min=lim.singular_value_min)
        out[f] = (K_f, fg.joint_stiffness, fg.joint_stiffness_diagonal)
    return result, out


def assert_safe(out):
    """Every published gain is finite, symmetric PSD, diagonals >= 0."""
    for f in out.fingers:
        for K in (f.stiffness, f.joint_stiffness):
            assert np.all(np.isfinite(K))
            assert_allclose(K, K.T, atol=0.0)
            assert np.linalg.eigvalsh(K)[0] >= -1e-12 * max(1.0, np.abs(K).max())
        assert np.all(f.joint_stiffness_diagonal >= 0.0)


def test_plan_matches_core_and_joint_gains(params):
    core, hand, gains, grasp = make_core(params, **{'planner.max_stiffness_rate': 0.0,
                                                    'planner.max_joint_stiffness_rate': 0.0})
    K = desired_a(core, grasp)
    feed(core, grasp, K, 0.0, stamp=42)
    out = core.step(0.0)
    assert out is not None and out.planned and out.feasible
    assert out.stamp_ns == 42
    result, expected = expected_plan(core, hand, gains, grasp, K)
    assert result.feasible
    for f in out.fingers:
        K_f, K_t, d = expected[f.finger]
        assert f.in_contact
        assert_allclose(f.stiffness, K_f, rtol=1e-9, atol=1e-9)
        assert_allclose(f.joint_stiffness, K_t, rtol=1e-9, atol=1e-12)
        assert_allclose(f.joint_stiffness_diagonal, d, rtol=1e-9, atol=1e-12)
    # the achieved stiffness of the published K_f equals the plan's and the desired one
    assert_allclose(out.achieved_stiffness, result.achieved_stiffness, rtol=1e-9, atol=1e-9)
    assert_allclose(out.achieved_stiffness, K, rtol=1e-6, atol=1e-6)
    assert_safe(out)
    assert all(s.level == OK for s in core.diagnostics(0.0))


def ring_released(params, **overrides):
    """Plan the Allegro grasp with the ring finger out of contact, no rate limits."""
    core, hand, gains, grasp = make_core(params, **{'planner.max_stiffness_rate': 0.0,
                                                    'planner.max_joint_stiffness_rate': 0.0,
                                                    **overrides})
    K = desired_a(core, grasp)
    P = grasp['positions'].copy()
    P[2] = np.nan  # ring out of contact
    feed(core, grasp, K, 0.0, positions=P)
    out = core.step(0.0)
    ring = out.fingers[2]
    assert ring.finger == 'ring' and not ring.in_contact
    return core, hand, gains, grasp, K, P, out


def test_released_finger_gets_free_space_gains(params):
    core, hand, gains, grasp, K, P, out = ring_released(params)
    ring = out.fingers[2]
    assert_allclose(ring.stiffness, 50.0 * np.eye(3))
    assert_allclose(ring.joint_stiffness, 0.5 * np.eye(4))
    assert_allclose(ring.joint_stiffness_diagonal, np.full(4, 0.5))
    result, expected = expected_plan(core, hand, gains, grasp, K, [True, True, False, True])
    for f in out.fingers:
        if f.finger in expected:
            assert_allclose(f.stiffness, expected[f.finger][0], rtol=1e-9, atol=1e-9)
    if not result.feasible:
        planner = core.diagnostics(0.0)[0]
        assert planner.level == WARN and 'infeasible' in planner.message
        assert result.culprits[0].element in planner.message


def test_free_space_gains_stay_within_the_limits_in_force(params):
    """
    ``gains.free_space_joint_stiffness`` above a finger's joint limit is clipped to it.

    At the first output (every finger starts at free space), for a released finger and after
    a run-time change of the limits: every published diagonal within
    ``limits.<finger>.joint_stiffness_max`` and every fingertip stiffness within
    ``limits.fingertip_stiffness_max`` (before, the free-space 0.5 N*m/rad went out above a
    0.2 limit with an OK status).
    """
    import dataclasses
    ring_max = [0.2, 0.3, 0.6, 0.1]
    core, _, gains, grasp, K, P, out = ring_released(params, **{
        'limits.ring.joint_stiffness_max': ring_max, 'limits.fingertip_stiffness_max': 40.0})
    ring = out.fingers[2]
    assert_allclose(ring.joint_stiffness_diagonal, np.minimum(0.5, ring_max))
    assert_allclose(ring.joint_stiffness, np.diag(np.minimum(0.5, ring_max)))
    assert_allclose(ring.stiffness, 40.0 * np.eye(3))  # 50 N/m asked, 40 the limit
    for f in out.fingers:
        k_max = gains.limits.joint_stiffness_max[f.finger]
        assert np.all(np.asarray(f.joint_stiffness_diagonal) <= k_max + 1e-12), f.finger
    lower = {**gains.limits.joint_stiffness_max, 'ring': np.full(4, 0.05)}
    gains.set_limits(dataclasses.replace(gains.limits, joint_stiffness_max=lower))
    feed(core, grasp, 1.01 * K, 1.0, positions=P)
    out = core.step(1.0)
    assert_allclose(out.fingers[2].joint_stiffness_diagonal, np.full(4, 0.05))


def test_infeasible_target_warns_naming_culprits(params):
    core, _, _, grasp = make_core(params)
    K = np.diag([300.0, 300.0, 300.0, 1.0, 1.0, 1.0])  # 21 elements, 12 springs
    feed(core, grasp, K, 0.0)
    out = core.step(0.0)
    assert out is not None and not out.feasible
    assert_safe(out)
    planner = core.diagnostics(0.0)[0]
    assert planner.level == WARN
    culprits = core.last_result.culprits
    assert culprits and culprits[0].reason in planner.message
    assert any(k.startswith('culprit ') for k, _ in planner.values)


def test_infeasible_plans_are_counted_once_per_plan_not_per_ramp_step(params):
    core, _, _, grasp = make_core(params)  # rate limits on: each plan ramps over many steps
    infeasible = np.diag([300.0, 300.0, 300.0, 1.0, 1.0, 1.0])
    feasible = desired_a(core, grasp)

    def value(key):
        return dict(core.diagnostics(now)[0].values)[key]
    outputs = []
    now = 0.0
    for K, n_steps in ((infeasible, 30), (feasible, 30), (infeasible * 1.1, 30)):
        feed(core, grasp, K, now)
        for _ in range(n_steps):
            out = core.step(now)
            if out is not None:
                outputs.append(out)
            now += 0.02
    plans = [o for o in outputs if o.planned]
    ramps = [o for o in outputs if not o.planned]
    assert len(plans) == core.plan_count == 3 and ramps  # the ramp steps carry no plan
    assert [o.feasible for o in plans] == [False, True, False]
    assert any(not o.feasible for o in ramps)  # a ramp after an infeasible plan says so too
    assert core.infeasible_count == 2
    assert (value('plans'), value('infeasible_plans')) == ('3', '2')


def test_joint_limits_below_spring_min_are_named_per_finger(params):
    """Springs whose joint-limit bound is below planner.spring_min: lowered, and named."""
    from compliance_planner.joint_gains import spring_directions, spring_upper_bounds
    spring_min = 340.0  # between the Allegro bounds of this grasp (about 320 to 480 N/m)
    core, hand, gains, grasp = make_core(params, **{'planner.spring_min': spring_min})
    feed(core, grasp, desired_a(core, grasp), 0.0)
    assert core.step(0.0) is not None
    lim = gains.limits
    named = 0
    for i, f in enumerate(core.config.fingers):
        # the bound independently: joint_gains.spring_upper_bounds with the null-space
        # stiffness of the finger reserved (the Allegro fingers have 4 joints, 3 springs)
        J = core._jacobians[f]
        R = core._contacts_in_base().rotations[i]
        D = spring_directions(R)
        V0 = np.linalg.svd(D.T @ J)[2][3:].T
        K_null = lim.null_space_stiffness * V0 @ V0.T
        hi = np.minimum(spring_upper_bounds(
            J, D, joint_stiffness_max=lim.joint_stiffness_max[f],
            joint_torque_max=lim.joint_torque_max[f], max_deflection=lim.max_deflection,
            fingertip_stiffness_max=lim.fingertip_stiffness_max,
            reserved_stiffness=np.diag(K_null)), 2000.0)
        status = next(st for st in core.diagnostics(0.0) if st.name.endswith(f'finger {f}'))
        low = [a for a, v in zip('xyz', hi) if v < spring_min]
        if low:
            named += 1
            assert status.level == WARN
            assert 'joint limits cap springs below planner.spring_min' in status.message
            for a, v in zip('xyz', hi):
                assert (f'{f}.{a} <= {v:.6g} N/m' in status.message) == (a in low), (
                    f, a, status.message)
        else:
            assert 'planner.spring_min' not in status.message
        # the plan's springs keep the lowered bound: min(spring_min, hi) <= k <= hi
        k = np.array([core.last_result.springs[f'{f}.{a}'] for a in 'xyz'])
        assert np.all(k <= hi * (1 + 1e-9)) and np.all(k >= np.minimum(spring_min, hi) - 1e-6)
    assert 0 < named < 4


def test_joint_states_with_a_name_twice_take_its_last_value(params):
    core, _, _, grasp = make_core(params)
    names, q = list(grasp['joint_names']), list(grasp['joint_positions'])
    j = names[0]
    assert core.on_joint_states(names + [j], q + [q[0] + 0.1], stamp_ns=1, now=0.0)
    assert core._joint_positions[j] == q[0] + 0.1  # the last of the two
    # and said (it was taken without a word)
    assert (f'joint_states.name names {j!r} more than once: its last position is used'
            in ' '.join(s.message for s in core.diagnostics(0.0)))
    assert all(core._joint_positions[n] == v for n, v in zip(names[1:], q[1:]))
    version = core._kin_version
    core._update_kinematics()
    refreshed = core._kin_version
    assert refreshed > version
    # the same message again changes nothing: the kinematics are not refreshed
    assert core.on_joint_states(names + [j], q + [q[0] + 0.1], stamp_ns=2, now=0.01)
    core._update_kinematics()
    assert core._kin_version == refreshed
    # a non-finite value is rejected wherever the name appears, naming its index
    assert not core.on_joint_states([j, j] + names[1:], [np.nan, q[0]] + q[1:], stamp_ns=3,
                                    now=0.02)
    assert f'joint_states.position[0] ({j})' in core.diagnostics(0.02)[0].message
    assert core._joint_positions[j] == q[0] + 0.1  # nothing taken from that message


BAD_INPUTS = [
    # (method, kwargs builder, field named in the ERROR)
    ('on_desired', lambda g: {'values': np.ones(10)}, 'desired_stiffness.data'),
    ('on_desired', lambda g: {'values': np.r_[np.nan, np.zeros(20)]},
     'desired_stiffness.data[0]'),
    ('on_desired', lambda g: {'values': np.r_[np.zeros(35), np.inf]},
     'desired_stiffness.data[35]'),
    # asymmetric full matrix
    ('on_desired', lambda g: {'values': np.triu(np.ones((6, 6))).reshape(-1)},
     'not symmetric'),
    ('on_weights', lambda g: {'values': -np.ones(21)}, 'weights must be >= 0'),
    # one negative off-diagonal weight (x_y) among ones
    ('on_weights', lambda g: {'values': np.where(np.arange(21) == 1, -1.0, 1.0)},
     'desired_stiffness_weights.data[1]: weights must be >= 0'),
    ('on_contacts', lambda g: {'positions': g['positions'], 'quaternions': g['quaternions'],
                               'frame_id': 'world'}, 'unknown frame'),
    ('on_contacts', lambda g: {'positions': g['positions'][:3],
                               'quaternions': g['quaternions'][:3],
                               'frame_id': 'palm_link'}, 'contacts.poses'),
    # an infinite position is an error (NaN would mean "out of contact")
    ('on_contacts', lambda g: {'positions': np.where(np.arange(12).reshape(4, 3) == 4,
                                                     np.inf, g['positions']),
                               'quaternions': g['quaternions'], 'frame_id': 'palm_link'},
     'contacts.poses[1].position'),
    ('on_contacts', lambda g: {'positions': g['positions'],
                               'quaternions': g['quaternions'] * 2.0,
                               'frame_id': 'palm_link'}, 'not of unit norm'),
    # a norm off by 5e-3, beyond the 1e-3 that is renormalized
    ('on_contacts', lambda g: {'positions': g['positions'],
                               'quaternions': g['quaternions'] * 1.005,
                               'frame_id': 'palm_link'}, 'not of unit norm'),
    ('on_joint_states', lambda g: {'names': ['joint_1.0'], 'positions': [np.nan]},
     'joint_states.position[0] (joint_1.0)'),
    ('on_joint_states', lambda g: {'names': ['joint_1.0', 'joint_2.0'], 'positions': [0.1]},
     'joint_states.position'),
    ('on_compliance_frame', lambda g: {'position': np.zeros(3),
                                       'quaternion': np.array([0.0, 0.0, 0.0, 1.0]),
                                       'frame_id': 'base'}, 'unknown frame'),
    ('on_compliance_frame', lambda g: {'position': np.array([np.nan, 0.0, 0.0]),
                                       'quaternion': np.array([0.0, 0.0, 0.0, 1.0]),
                                       'frame_id': 'palm_link'}, 'compliance_frame.pose'),
    # as planner.compliance_frame.position: within 10 m (1e155 overflowed the grasp map, and
    # the plan's error blamed the contacts)
    ('on_compliance_frame', lambda g: {'position': np.array([0.0, 1e155, 0.0]),
                                       'quaternion': np.array([0.0, 0.0, 0.0, 1.0]),
                                       'frame_id': 'palm_link'},
     'compliance_frame.pose.position: 1e+155 m from the base frame'),
]


@pytest.mark.parametrize('method, build, field', BAD_INPUTS)
def test_bad_message_is_rejected_with_error_and_nothing_published(
        params, method, build, field):
    core, _, _, grasp = make_core(params, **{'planner.max_stiffness_rate': 0.0,
                                             'planner.max_joint_stiffness_rate': 0.0})
    K = desired_a(core, grasp)
    feed(core, grasp, K, 0.0)
    first = core.step(0.0)
    assert first is not None
    plans = core.plan_count
    accepted = getattr(core, method)(**build(grasp), stamp_ns=7, now=0.01)
    assert accepted is False
    assert core.step(0.01) is None  # nothing from that message
    assert core.plan_count == plans
    planner = core.diagnostics(0.01)[0]
    assert planner.level == ERROR
    assert field in planner.message, planner.message
    # the core keeps running: a good message on that input clears the error and plans again
    good = {'on_weights': {'values': np.ones(21)},
            'on_compliance_frame': {'position': np.array([0.079, 0.002, 0.068]),
                                    'quaternion': np.array([0.0, 0.0, 0.0, 1.0]),
                                    'frame_id': 'palm_link'}}
    if method in good:
        assert getattr(core, method)(**good[method], stamp_ns=8, now=0.02)
    feed(core, grasp, K * 1.01, 0.02)
    assert core.step(0.02) is not None
    assert core.diagnostics(0.02)[0].level != ERROR


def test_latest_only_inputs(params):
    core, hand, gains, grasp = make_core(params, **{'planner.max_stiffness_rate': 0.0,
                                                    'planner.max_joint_stiffness_rate': 0.0})
    K = desired_a(core, grasp)
    feed(core, grasp, K * 3.0, 0.0, stamp=1)
    feed(core, grasp, K * 2.0, 0.0, stamp=2)
    feed(core, grasp, K, 0.0, stamp=3)
    out = core.step(0.0)
    assert core.plan_count == 1  # one plan for three queued updates, with the latest
    assert out.stamp_ns == 3
    assert_allclose(out.achieved_stiffness, K, rtol=1e-6, atol=1e-6)
    assert core.step(0.001) is None  # nothing new


@pytest.mark.parametrize('rate, joint_rate', [(2000.0, 20.0), (0.0, 20.0), (2000.0, 0.0)])
def test_rate_limit_bounds_every_step_and_converges(params, rate, joint_rate):
    """Each limit bounds its own outputs (0 = unlimited), the other one's too (one alpha)."""
    core, hand, gains, grasp = make_core(params, **{'planner.max_stiffness_rate': rate,
                                                    'planner.max_joint_stiffness_rate':
                                                        joint_rate})
    K = desired_a(core, grasp)
    feed(core, grasp, K, 0.0)
    prev = core.step(0.0)  # starts from the free-space gains (dt = 0: no move yet)
    assert_allclose(prev.fingers[0].stiffness, 50.0 * np.eye(3))
    _, expected = expected_plan(core, hand, gains, grasp, K)
    dt = 0.002
    reached = False
    for k in range(1, 400):
        now = k * dt
        out = core.step(now)
        if out is None:
            reached = True
            break
        assert_safe(out)
        for a, b in zip(prev.fingers, out.fingers):
            if rate > 0.0:
                assert np.max(np.abs(b.stiffness - a.stiffness)) <= rate * dt * (1 + 1e-9)
            if joint_rate > 0.0:
                assert np.max(np.abs(b.joint_stiffness - a.joint_stiffness)) <= (
                    joint_rate * dt * (1 + 1e-9))
        prev = out
        steps = k
    assert reached, 'the ramp never reached the target'
    assert steps > 10  # it ramped: either limit alone takes many steps
    for f in prev.fingers:
        assert f.target_reached
        assert_allclose(f.stiffness, expected[f.finger][0], rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize('action', ['hold', 'ramp_to_free_space'])
def test_stale_inputs(params, action):
    core, _, _, grasp = make_core(params, **{'timeouts.on_stale': action,
                                             'timeouts.input': 0.5,
                                             'planner.max_stiffness_rate': 1000.0,
                                             'planner.max_joint_stiffness_rate': 0.0})
    K = desired_a(core, grasp)
    feed(core, grasp, K, 0.0)
    core.step(0.0)
    for k in range(1, 40):  # settle on the plan while inputs are fresh
        assert core.on_desired(K.reshape(-1), stamp_ns=1, now=k * 0.01)
        core.on_joint_states(grasp['joint_names'], grasp['joint_positions'], stamp_ns=1,
                             now=k * 0.01)
        core.on_contacts(grasp['positions'], grasp['quaternions'], frame_id='palm_link',
                         stamp_ns=1, now=k * 0.01)
        core.step(k * 0.01)
    assert core.stale_inputs(0.4) == ()
    assert set(core.stale_inputs(1.0)) == {'contacts', 'joint_states'}
    out = core.step(1.0)
    planner = core.diagnostics(1.0)[0]
    assert planner.level == WARN and 'stale input' in planner.message
    if action == 'hold':
        assert out is None
        return
    assert out is not None and out.reason == 'stale'
    last = out
    for k in range(1, 200):
        out = core.step(1.0 + k * 0.01)
        if out is None:
            break
        assert np.max(np.abs(out.fingers[0].stiffness - last.fingers[0].stiffness)) <= (
            1000.0 * 0.01 * (1 + 1e-9))
        last = out
    for f in last.fingers:
        assert_allclose(f.stiffness, 50.0 * np.eye(3), atol=1e-9)
        assert not f.in_contact
    # the achieved K_o is that of the springs on the wire at the last contact points (eq. 5,
    # G_i = [I, -[r_i]x] of each point about the centre): not zero while they still hold it
    c = core.config.default_center.position if core.config.default_center else None
    c = np.mean(grasp['positions'], axis=0) if c is None else c
    K_o = np.zeros((6, 6))
    for f, p in zip(last.fingers, grasp['positions']):
        assert_allclose(f.position, p)
        r = np.asarray(p) - c
        S = np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])
        G = np.hstack([np.eye(3), -S])
        K_o += G.T @ f.stiffness @ G
    assert_allclose(last.achieved_stiffness, K_o, atol=1e-9)
    assert np.abs(last.achieved_stiffness).max() > 1.0


@pytest.mark.parametrize('cause', ['new_target', 'stale', 'fresh_again'])
def test_a_pause_is_not_banked_for_one_jump(params, cause):
    """
    After a pause the setpoints ramp from the ones in force, watchdog tick by tick.

    The watchdog steps the core at 50 Hz while nothing moves; a change after the pause (a
    new desired stiffness, inputs going stale, inputs fresh again) moves at most rate x the
    time since the step before, not rate x the pause since the last output.
    """
    rate, tick = 1000.0, 0.02
    core, _, _, grasp = make_core(params, **{'timeouts.on_stale': 'ramp_to_free_space',
                                             'timeouts.input': 0.0 if cause == 'new_target'
                                             else 0.5,
                                             'planner.max_stiffness_rate': rate,
                                             'planner.max_joint_stiffness_rate': 0.0})
    K = desired_a(core, grasp)
    now = 0.0
    feed(core, grasp, K, now)
    core.step(now)
    while not all(f.target_reached for f in core.step(now, always=True).fingers):
        now += tick  # inputs fresh: the ramp to the plan ends
        feed(core, grasp, K, now)
        assert now < 5.0
    last = core.step(now, always=True)
    for _ in range(150):  # 3 s of watchdog ticks: the inputs stop (stale when watched)
        now += tick
        out = core.step(now)
        if out is not None:
            assert cause != 'new_target'
            break
    if cause == 'new_target':
        feed(core, grasp, 3.0 * K, now + 0.005)
        out = core.step(now + 0.005)
        allowed = rate * 0.005
    else:
        assert out is not None and out.reason == 'stale'
        allowed = rate * tick
        if cause == 'fresh_again':
            while core.step(now + tick) is not None:  # ramp down to free space
                now += tick
            last = core.step(now, always=True)
            for _ in range(150):
                now += tick
                assert core.step(now) is None  # held at free space
            feed(core, grasp, K, now + 0.005)
            out = core.step(now + 0.005)
            allowed = rate * 0.005
    assert out is not None
    moved = max(float(np.max(np.abs(b.stiffness - a.stiffness)))
                for a, b in zip(last.fingers, out.fingers))
    assert 0.0 < moved <= allowed * (1 + 1e-9)
    assert not all(f.target_reached for f in out.fingers)  # it ramps on from there


def test_a_joint_state_of_efforts_only_is_taken_and_changes_nothing(params):
    """A JointState may have no positions: no ERROR, no replan, no fresher joints."""
    core, _, _, grasp = make_core(params, **{'timeouts.input': 0.5})
    K = desired_a(core, grasp)
    feed(core, grasp, K, 0.0)
    assert core.step(0.0) is not None
    plans = core.plan_count
    assert core.on_joint_states(grasp['joint_names'], [], stamp_ns=2, now=0.4)
    assert core.diagnostics(0.4)[0].level != ERROR
    out = core.step(0.4)
    assert out is None or not out.planned
    assert core.plan_count == plans
    assert 'joint_states' in core.stale_inputs(0.6)  # its receive time is not refreshed


def test_runtime_bounds_change_replans(params):
    from compliance_planner.parameters import core_config, parameter_specs, with_defaults
    core, _, _, grasp = make_core(params, **{'planner.max_stiffness_rate': 0.0,
                                             'planner.max_joint_stiffness_rate': 0.0})
    K = desired_a(core, grasp)
    feed(core, grasp, K, 0.0)
    out = core.step(0.0)
    k_max = max(float(np.max(np.linalg.eigvalsh(f.stiffness))) for f in out.fingers)
    values = with_defaults(dict(params), parameter_specs(params['hand.fingers']))
    values['planner.spring_max'] = 0.5 * k_max
    core.configure(core_config(values))
    out = core.step(0.01)
    assert out is not None and out.planned
    springs = core.last_result.spring_vector
    assert np.max(springs) <= 0.5 * k_max * (1 + 1e-9)


class _BrokenGains:
    """A gain model that returns NaN joint stiffness for one finger."""

    def __init__(self, inner, finger):
        self.inner, self.finger = inner, finger

    def spring_upper_bounds(self, finger, J, R):
        return self.inner.spring_upper_bounds(finger, J, R)

    def joint_gains(self, finger, J, K_f, R):
        g = self.inner.joint_gains(finger, J, K_f, R)
        if finger == self.finger:
            return FingerJointGains(np.full_like(g.stiffness, np.nan), g.diagonal)
        return g


def test_guard_withholds_non_finite_output(params):
    core, hand, gains, grasp = make_core(params, **{'planner.max_stiffness_rate': 0.0,
                                                    'planner.max_joint_stiffness_rate': 0.0})
    broken = PlannerCore(core.config, hand, _BrokenGains(gains, 'thumb'))
    K = desired_a(core, grasp)
    feed(broken, grasp, K, 0.0)
    out = broken.step(0.0)
    thumb = out.fingers[3]
    # last safe output = free-space gains; never the NaN
    assert_allclose(thumb.joint_stiffness, 0.5 * np.eye(4))
    assert_safe(out)
    status = broken.diagnostics(0.0)[4]
    assert status.level == ERROR and 'non-finite' in status.message


@pytest.mark.parametrize('K, ok', [
    (np.diag([1.0, 2.0, 3.0]), True),
    (np.diag([1.0, 0.0, 0.0]), True),
    (np.array([[1.0, 2.0], [2.0, 1.0]]), False),  # eigenvalue -1
    (np.array([[1.0, 0.1], [0.0, 1.0]]), False),  # asymmetric
    (np.array([[np.nan, 0.0], [0.0, 1.0]]), False),
    (np.array([[1.0, 1.0], [1.0, 1.0 - 1e-13]]), True),  # PSD up to roundoff: projected
])
def test_guard_gain(K, ok):
    safe, reason = guard_gain('K', K)
    assert (safe is not None) == ok, reason
    if ok:
        assert_allclose(safe, safe.T, atol=0.0)
        assert np.linalg.eigvalsh(safe)[0] >= 0.0 or abs(np.linalg.eigvalsh(safe)[0]) < 1e-15


def test_guard_takes_a_subnormal_matrix_rounded_below_zero(params):
    """1e-6 * scale of a subnormal matrix underflows: PSD_FLOOR is the roundoff allowance."""
    tiny = float(np.finfo(float).smallest_subnormal)
    for M in (np.array([[4 * tiny, 5 * tiny], [5 * tiny, 4 * tiny]]),
              np.array([[tiny, 2 * tiny], [2 * tiny, tiny]])):
        assert np.linalg.eigvalsh(M)[0] < 0.0  # a few units of the last place below zero
        safe, reason = guard_gain('K', M)
        assert reason is None and safe is not None
        assert np.linalg.eigvalsh(safe)[0] >= 0.0
        assert nl.guard_gains(['K'], [M])[0][1] is None
    # a matrix clearly not PSD at the subnormal scale is still refused
    assert guard_gain('K', np.array([[tiny, 2048 * tiny], [2048 * tiny, tiny]]))[0] is None
    # through the core: a valid rank-1 target of 5e-324 everywhere plans without an ERROR
    core, hand, gains, grasp = make_core(params, **{'planner.max_stiffness_rate': 0.0,
                                                    'planner.max_joint_stiffness_rate': 0.0})
    feed(core, grasp, np.full((6, 6), tiny), 0.0)
    out = core.step(0.0)
    assert out is not None
    assert_safe(out)
    assert not [st.message for st in core.diagnostics(0.0) if st.level == ERROR]


def test_guard_diagonal():
    assert guard_diagonal('d', np.array([1.0, -1.0]))[0] is None
    assert guard_diagonal('d', np.array([1.0, np.inf]))[0] is None
    safe, _ = guard_diagonal('d', np.array([1.0, -1e-12]))
    assert np.all(safe >= 0.0)


@pytest.mark.parametrize('lam, ok', [(-1e-4, False), (-1e-5, False), (-1e-8, True)])
def test_guards_refuse_an_eigenvalue_beyond_roundoff_and_clip_roundoff(lam, ok):
    """
    An eigenvalue below -1e-6 of the largest magnitude is refused, not clipped and published.

    Within that allowance (roundoff) the guard returns an exactly symmetric, PSD matrix.
    """
    Q = np.linalg.qr(np.random.default_rng(3).normal(size=(3, 3)))[0]
    K = Q @ np.diag([2.0, 1.0, lam]) @ Q.T
    K = 0.5 * (K + K.T)
    scale = np.abs(K).max()
    for safe, reason in (guard_gain('K', K), nl.guard_gains(['K'], [K])[0]):
        assert (safe is not None) == ok, reason
        if ok:
            assert_allclose(safe, safe.T, atol=0.0)
            assert np.linalg.eigvalsh(safe)[0] >= -1e-14 * scale
            assert_allclose(safe, K, atol=1e-7)
        else:
            assert 'not positive semi-definite' in reason


def test_parse_stiffness_layouts():
    K = np.arange(36.0).reshape(6, 6)
    K = K + K.T
    from compliance_planner.spatial import symmetric_to_elements
    assert_allclose(parse_stiffness_values('f', K.reshape(-1)), K)
    assert_allclose(parse_stiffness_values('f', symmetric_to_elements(K)), K)


def test_config_is_frozen_dataclass(params):
    core, _, _, _ = make_core(params)
    with pytest.raises(dataclasses.FrozenInstanceError):
        core.config.spring_max = 1.0


def test_out_of_order_and_future_stamps_warn(params):
    core, _, _, grasp = make_core(params, **NO_RAMP_CORE)
    K = desired_a(core, grasp)
    feed(core, grasp, K, 10.0, stamp=5_000_000_000)
    core.step(10.0)
    # 2 s older than the previous contacts: used (latest received wins) but named
    assert core.on_contacts(grasp['positions'], grasp['quaternions'], frame_id='palm_link',
                            stamp_ns=3_000_000_000, now=10.01)
    planner = core.diagnostics(10.01)[0]
    assert planner.level == WARN and 'contacts.header.stamp' in planner.message
    assert 'older than the previous' in planner.message
    # a stamp that advanced 100 s while the receive clock advanced 10 ms
    assert core.on_contacts(grasp['positions'], grasp['quaternions'], frame_id='palm_link',
                            stamp_ns=103_000_000_000, now=10.02)
    assert 'ahead of the receive clock' in core.diagnostics(10.02)[0].message
    # in step again: the warning goes
    assert core.on_contacts(grasp['positions'], grasp['quaternions'], frame_id='palm_link',
                            stamp_ns=103_010_000_000, now=10.03)
    assert core.diagnostics(10.03)[0].level == OK
    # ten stamps stepping back 0.1 s each, then the sender's clock again: out of order, and
    # then nothing (the next was said to run 1.08 s ahead, measured from the last one back)
    t, stamp = 10.03, 103_010_000_000
    for k in range(1, 11):
        t += 0.01
        assert core.on_contacts(grasp['positions'], grasp['quaternions'],
                                frame_id='palm_link', stamp_ns=stamp - k * 100_000_000, now=t)
        assert 'out of order' in core.diagnostics(t)[0].message
    t += 0.01
    assert core.on_contacts(grasp['positions'], grasp['quaternions'], frame_id='palm_link',
                            stamp_ns=stamp + int((t - 10.03) * 1e9), now=t)
    assert core.diagnostics(t)[0].level == OK, core.diagnostics(t)[0].message


def test_joint_states_without_finger_joints_warn(params):
    core, _, _, grasp = make_core(params, **NO_RAMP_CORE)
    assert core.on_joint_states(['arm_joint_1', 'arm_joint_2'], [0.1, 0.2], stamp_ns=1, now=0.0)
    planner = core.diagnostics(0.0)[0]
    assert planner.level == WARN and 'arm_joint_1' in planner.message
    # a mixed message (arm + finger joints) is fine: the others are ignored
    assert core.on_joint_states(['arm_joint_1', *grasp['joint_names']],
                                [0.1, *grasp['joint_positions']], stamp_ns=2, now=0.01)
    assert 'arm_joint_1' not in core.diagnostics(0.01)[0].message


def _random_gain(rng, n, kind):
    C = rng.normal(size=(n, n))
    K = C @ C.T * 10.0 ** rng.uniform(-2, 3)
    if kind == 'rank_deficient':  # J^T K_f J of a 4-joint finger: roundoff eigenvalues ~0
        J = rng.normal(size=(min(n - 1, 3), n))
        K = J.T @ np.diag(rng.random(J.shape[0])) @ J * 100.0
    elif kind == 'nan':
        K[0, -1] = np.nan
    elif kind == 'inf':
        K[-1, -1] = np.inf
    elif kind == 'asymmetric':
        K[0, -1] += 1e-3 * np.abs(K).max()
    elif kind == 'roundoff':
        K[-1, 0] += 1e-14 * np.abs(K).max()
    elif kind == 'indefinite':
        K -= (np.linalg.eigvalsh(K)[-1] * (rng.random() + 0.1)) * np.eye(n)
    elif kind == 'slightly_negative':  # below zero by more than roundoff: rejected
        w, V = np.linalg.eigh(K)
        w[0] = -1e-5 * abs(w[-1])
        K = (V * w) @ V.T
    elif kind == 'zero':
        K = np.zeros((n, n))
    elif kind == 'wrong_shape':
        K = K[:, :-1]
    return K


@pytest.mark.parametrize('seed', range(4))
def test_batched_guard_equals_guard_gain_of_each_matrix(seed):
    rng = np.random.default_rng(seed)
    kinds = ['ok', 'rank_deficient', 'nan', 'inf', 'asymmetric', 'roundoff', 'indefinite',
             'slightly_negative', 'zero', 'wrong_shape']
    Ks = [_random_gain(rng, int(rng.choice([2, 3, 4])), str(rng.choice(kinds)))
          for _ in range(60)]
    names = [f'm{i}' for i in range(len(Ks))]
    batched = nl.guard_gains(names, Ks)
    clipped = 0
    for name, K, (S, reason) in zip(names, Ks, batched):
        S1, reason1 = guard_gain(name, K)
        assert reason == reason1
        assert (S is None) == (S1 is None)
        if S is not None:
            assert_allclose(S, S1, rtol=0, atol=1e-14 * max(np.abs(S1).max(), 1e-300))
            assert_allclose(S, S.T, atol=0)
            clipped += float(np.linalg.eigvalsh(0.5 * (K + K.T))[0]) < 0.0
    assert clipped > 0  # the roundoff branch ran


def test_batched_diagonal_guard_equals_guard_diagonal():
    cases = [np.array([1.0, 0.0, 2.5]), np.array([-0.0, 1.0]), np.array([np.nan, 1.0]),
             np.array([1.0, -1e-12]), np.array([1.0, -1.0]), np.array([np.inf]), np.zeros(0)]
    for (d, r), case in zip(nl.guard_diagonals(['d'] * len(cases), cases), cases):
        d1, r1 = guard_diagonal('d', case)
        assert r == r1
        assert (d is None) == (d1 is None)
        if d is not None:
            assert d.tobytes() == d1.tobytes()


def test_object_stiffness_is_eq5_of_the_grasp_map():
    from compliance_planner.spatial import quaternion_to_rotation
    from compliance_planner.stiffness_mapping import forward_stiffness
    rng = np.random.default_rng(11)
    for n_contacts in (0, 1, 3, 5):
        q = rng.normal(size=4)
        center = Pose(rng.normal(size=3) * 0.05, quaternion_to_rotation(q / np.linalg.norm(q)))
        points, K_base, contacts, blocks = [], [], [], []
        for i in range(n_contacts):
            p = rng.normal(size=3) * 0.05
            qc = rng.normal(size=4)
            R = quaternion_to_rotation(qc / np.linalg.norm(qc))
            A = rng.normal(size=(3, 3))
            K = A @ A.T * 300.0
            points.append(p)
            K_base.append(K)
            contacts.append(Contact(f'c{i}', Pose(p, R), 'point_with_friction'))
            blocks.append(R.T @ K @ R)  # the same springs in the contact frame
        K_o = nl.object_stiffness(center, points, K_base)
        T = nl.object_stiffness_map(center, points)
        assert T.shape == (36, 9 * n_contacts)
        if not n_contacts:
            assert not K_o.any()
            continue
        expected = forward_stiffness(Grasp('spatial', center, tuple(contacts)), blocks,
                                     include_preload=False)
        assert_allclose(K_o, expected, rtol=1e-12, atol=1e-12 * np.abs(expected).max())
        assert_allclose(K_o, K_o.T, atol=0)
        # the linear map of the same springs (what PlannerCore._achieved keeps per geometry)
        K_map = (T @ np.concatenate([K.reshape(-1) for K in K_base])).reshape(6, 6)
        assert_allclose(K_map, expected, rtol=1e-12, atol=1e-12 * np.abs(expected).max())


def test_cholesky_certificate_only_for_clearly_positive_blocks():
    rng = np.random.default_rng(5)
    n = 4

    def block_diag(eig_f, eig_t):
        B = np.zeros((1, 3 + n, 3 + n))
        for sl, eig in ((slice(0, 3), eig_f), (slice(3, 3 + n), eig_t)):
            Q = np.linalg.qr(rng.normal(size=(len(eig), len(eig))))[0]
            B[0, sl, sl] = (Q * np.asarray(eig)) @ Q.T
        B = 0.5 * (B + B.transpose(0, 2, 1))
        A = np.abs(B)
        return B, A[:, :3, :3].max(axis=(1, 2)), A[:, 3:, 3:].max(axis=(1, 2))

    cases = {  # eigenvalues of K_f, of K_theta -> certified
        'well conditioned': (([300.0, 200.0, 100.0], [2.0, 1.0, 0.5, 0.05]), True),
        'a spring at zero': (([300.0, 200.0, 0.0], [2.0, 1.0, 0.5, 0.05]), False),
        'roundoff below zero': (([300.0, 200.0, -1e-13], [2.0, 1.0, 0.5, 0.05]), False),
        'under the margin': (([300.0, 200.0, 1e-10], [2.0, 1.0, 0.5, 0.05]), False),
        'K_theta singular': (([300.0, 200.0, 100.0], [2.0, 1.0, 0.5, 0.0]), False),
    }
    for name, ((ef, et), certified) in cases.items():
        B, s_f, s_t = block_diag(ef, et)
        assert nl._certainly_positive(B, s_f, s_t) is certified, name
        if certified:  # what the certificate stands for: eigvalsh finds no negative value
            assert np.linalg.eigvalsh(B)[:, 0].min() >= nl.PD_MARGIN * 0.5 * 0.05


@pytest.mark.parametrize('seed', range(6))
def test_clearly_safe_setpoints_are_what_the_guards_return(seed):
    rng = np.random.default_rng(seed)
    kinds = ['ok'] * 8 + ['rank_deficient', 'roundoff', 'zero', 'nan', 'asymmetric',
                          'indefinite']
    hits = clipped = zeros = 0
    for _ in range(200):
        n = int(rng.choice([3, 4]))
        sps = []
        for _ in range(4):
            A = rng.normal(size=(3, 3))
            d = np.abs(rng.normal(size=n)) * float(rng.choice([1.0, 1.0, 1.0, -1.0]))
            sps.append(nl._Setpoint(A @ A.T, _random_gain(rng, n, str(rng.choice(kinds))), d))
        clear = nl._clearly_safe(sps)
        full = [(guard_gain('k', s.stiffness), guard_gain('t', s.joint_stiffness),
                 guard_diagonal('d', s.diagonal)) for s in sps]
        if clear is None:  # only for a matrix the guard rejects (a zero one is taken too)
            assert any(r for pair in full for _, r in pair)
            continue
        hits += 1
        for c, s, ((K_f, r1), (K_t, r2), (d, r3)) in zip(clear, sps, full):
            assert r1 is None and r2 is None and r3 is None
            for got, K, ref in ((c.stiffness, s.stiffness, K_f),
                                (c.joint_stiffness, s.joint_stiffness, K_t)):
                if np.linalg.eigh(0.5 * (K + K.T))[0][0] < 0.0:  # guard_gain clipped it
                    clipped += 1  # the stacked clip: guard_gain's terms, to roundoff
                    assert_allclose(got, ref, rtol=0, atol=1e-14 * np.abs(ref).max())
                    assert np.array_equal(got, got.T)
                else:
                    assert got.tobytes() == ref.tobytes()
                    zeros += not np.any(K)  # guard_gain's zeros, +0.0 included
            assert c.diagonal.tobytes() == d.tobytes()
    assert hits > 0 and clipped > 0 and zeros > 0


@pytest.mark.parametrize('seed', range(4))
def test_certified_blocks_are_what_the_guards_return(seed):
    """The planner's stacked guard: the guards' own results (bit for bit unless clipped)."""
    rng = np.random.default_rng(100 + seed)
    kinds = ['ok'] * 6 + ['rank_deficient', 'zero', 'nan', 'inf', 'indefinite']
    certified = rejected = clipped = zeros = 0
    for _ in range(200):
        n = int(rng.choice([3, 4]))
        K_f, K_t = [], []
        for _ in range(4):
            A = rng.normal(size=(3, 3))
            K_f.append(A @ A.T if rng.random() < 0.8 else (A * [1.0, 1.0, 0.0]) @ A.T)
            K = _random_gain(rng, n, str(rng.choice(kinds)))
            K_t.append(0.5 * (K + K.T))  # exactly symmetric, as PlannerCore._mapped_gains
        K_f, K_t = np.array(K_f), np.array(K_t)
        K_f = 0.5 * (K_f + K_f.transpose(0, 2, 1))
        K_f[rng.random(4) < 0.1] *= -0.0  # a finger with every spring at 0: -0.0 too
        d = np.abs(np.diagonal(K_t, axis1=1, axis2=2)).copy()
        if rng.random() < 0.05:
            d[0, -1] = -1.0  # a negative gain: guard_diagonal rejects it
        B = np.zeros((4, 3 + n, 3 + n))
        B[:, :3, :3], B[:, 3:, 3:] = K_f, K_t
        inputs = [a.copy() for a in (B, d)]
        safe = nl._certified_blocks(B, d)
        for a, b in zip(inputs, (B, d)):
            assert a.tobytes() == b.tobytes()  # the inputs are left as they were
        full = [(guard_gain('k', a), guard_gain('t', b), guard_diagonal('d', c))
                for a, b, c in zip(K_f, K_t, d)]
        by_eigh = nl._certified_blocks(B, d, certify=False)  # no Cholesky: the same
        assert (by_eigh is None) == (safe is None)
        if safe is not None:
            assert all(a.tobytes() == b.tobytes() for a, b in zip(safe, by_eigh))
        if safe is None:  # only when the guard rejects a matrix
            rejected += 1
            assert any(r for pair in full for _, r in pair)
            continue
        certified += 1
        for i, ((a, r1), (b, r2), (c, r3)) in enumerate(full):
            assert r1 is None and r2 is None and r3 is None
            for got, K, ref in ((safe[0][i], K_f[i], a), (safe[1][i], K_t[i], b)):
                if np.linalg.eigh(K)[0][0] < 0.0:  # guard_gain clipped it: to roundoff
                    clipped += 1
                    assert_allclose(got, ref, rtol=0, atol=1e-14 * np.abs(ref).max())
                    assert np.array_equal(got, got.T)
                else:
                    assert got.tobytes() == ref.tobytes()
                    zeros += not np.any(K)  # guard_gain's zeros, +0.0
            assert safe[2][i].tobytes() == c.tobytes()
    assert certified > 0 and rejected > 0 and clipped > 0 and zeros > 0
    # no joint block, or diagonals of another shape: left to the guard
    assert nl._certified_blocks(np.eye(3)[None], np.zeros((1, 0))) is None
    assert nl._certified_blocks(np.eye(7)[None], np.ones((1, 3))) is None


def test_a_feasible_plan_takes_the_certified_blocks_not_the_guard(params, monkeypatch):
    """The demo's plan: every finger certified at once, no per-matrix guard (and the same)."""
    core, hand, gains, grasp = make_core(params, **NO_RAMP_CORE)
    calls = []
    monkeypatch.setattr(nl, '_clearly_safe', lambda sps: calls.append(sps) or None)
    feed(core, grasp, desired_a(core, grasp), 0.0)
    out = core.step(0.0)
    assert out is not None and out.feasible and not calls
    assert_safe(out)
    # the same setpoints as the guard itself gives for these gains
    for f in out.fingers:
        for K, name in ((f.stiffness, 'k'), (f.joint_stiffness, 't')):
            assert guard_gain(name, K)[0].tobytes() == K.tobytes()
    assert all(f not in core._guard_errors for f in core.config.fingers)


def test_gain_terms_prepared_together_equal_one_finger_at_a_time():
    from compliance_planner.node_logic import GainLimits, HandGains
    from compliance_planner.spatial import quaternion_to_rotation
    rng = np.random.default_rng(3)
    for n, model in ((4, 'point_with_friction'), (3, 'point_with_friction'),
                     (2, 'point_with_friction'), (4, 'frictionless'), (4, 'soft_finger')):
        fingers = ('a', 'b', 'c')
        limits = GainLimits(
            joints={f: tuple(f'{f}{j}' for j in range(n)) for f in fingers},
            joint_stiffness_max={f: rng.uniform(2.0, 20.0, n) for f in fingers},
            joint_torque_max={f: rng.uniform(0.2, 1.0, n) for f in fingers},
            max_deflection=0.01, fingertip_stiffness_max=2000.0, null_space_stiffness=0.3,
            singular_value_min=0.02, contact_model=model)
        items = []
        for k, f in enumerate(fingers):
            J = rng.normal(size=(3, n)) * 0.05
            if k == 1:  # near-singular finger: a lost direction and its note
                U, s, Vt = np.linalg.svd(J)
                s[-1] = 1e-4
                J = (U[:, :s.size] * s) @ Vt[:s.size]
            q = rng.normal(size=4)
            items.append((f, J, quaternion_to_rotation(q / np.linalg.norm(q))))
        together, alone = HandGains(limits), HandGains(limits)
        together.prepare(items)
        assert set(together._cache) == set(fingers)
        for f, J, R in items:
            a = together._prepared(f, J, R)  # from the cache filled by prepare
            b = alone._prepared(f, J, R)  # computed by the checked functions
            assert a['notes'] == b['notes'] and a['singular'] == b['singular']
            # two joints cannot move the point across their plane: rigid there, said; a
            # near-singular finger of 3 or 4 joints is only stiff there
            rigid = any('cannot move along some of them at all (2 joints)' in t
                        for t in a['notes'])
            assert rigid == (n == 2), a['notes']
            assert_allclose(a['upper'], b['upper'], rtol=1e-12, atol=0)
            assert_allclose(a['K_null'], b['K_null'], rtol=0, atol=1e-15)
            assert_allclose(a['k_max'], b['k_max'], rtol=0, atol=0)
        assert any(together._prepared(f, J, R)['singular'] for f, J, R in items)


def test_a_finger_dropped_from_joint_states_is_named_in_the_stale_reason(params):
    """The thumb's joints stop coming while the others arrive: the reason says which."""
    core, hand, gains, grasp = make_core(params, **{'timeouts.input': 0.5,
                                                    'timeouts.watched_inputs': ['joint_states']})
    K = desired_a(core, grasp)
    feed(core, grasp, K, 0.0)
    assert core.step(0.0) is not None
    names, q = grasp['joint_names'], np.asarray(grasp['joint_positions'])
    keep = [i for i, n in enumerate(names) if n not in hand.finger('thumb').joints]
    for k in range(1, 11):  # 1 s of joint states without the thumb
        core.on_joint_states([names[i] for i in keep], q[keep], stamp_ns=1, now=0.1 * k)
    core.step(1.0)
    message = core.diagnostics(1.0)[0].message
    thumb = ', '.join(hand.finger('thumb').joints)
    assert message.startswith('stale input: joint_states older than 0.5 s'), message
    assert f'(no position of {thumb} (thumb) for 0.5 s, while the other joints arrive)' in (
        message), message
    # the fingers' statuses say what they get now, not only the plan's note
    fingers = core.diagnostics(1.0)[1:]
    assert all(s.message.endswith('; inputs stale: ramping to free-space gains')
               for s in fingers), [s.message for s in fingers]
    # all joints old: the topic itself is stale, said as before
    core.step(3.0)
    assert 'while the other joints arrive' not in core.diagnostics(3.0)[0].message


def test_reason_key_ignores_numbers_but_not_the_kind_of_reason():
    a = 'infeasible target, nearest plan published; x_x: 300 was asked, 475.26 is the nearest'
    b = 'infeasible target, nearest plan published; x_x: 300 was asked, 475.271 is the nearest'
    c = 'infeasible target, nearest plan published; y_y: 300 was asked, 475.26 is the nearest'
    assert nl.reason_key(a) == nl.reason_key(b)
    assert nl.reason_key(a) != nl.reason_key(c)
    assert nl.reason_key('no finger in contact') != nl.reason_key('feasible plan')
    # signs and exponents of {:.6g} are numbers too
    assert nl.reason_key('x_y: 0 was asked, -1.2e-07 is the nearest') == nl.reason_key(
        'x_y: 0 was asked, 3.4e+07 is the nearest')


def test_status_key_changes_with_the_kind_of_an_input_warning(params):
    core, _, _, grasp = make_core(params, **NO_RAMP_CORE)
    feed(core, grasp, desired_a(core, grasp), 10.0, stamp=10_000_000_000)
    core.step(10.0)
    late = core.on_contacts(grasp['positions'], grasp['quaternions'], frame_id='palm_link',
                            stamp_ns=9_000_000_000, now=10.1)  # older than the last
    key_old = core.status_key(10.1)
    ahead = core.on_contacts(grasp['positions'], grasp['quaternions'], frame_id='palm_link',
                             stamp_ns=60_000_000_000, now=10.2)  # far ahead of the clock
    assert late and ahead
    assert core.status_key(10.2) != key_old


def test_status_key_ignores_the_ranking_of_culprits_that_move(params):
    # the demo's target, realisable only at the demo's grasp, with contacts that move by up
    # to 0.1 mm (a hand stack streaming its contacts): every plan misses all 21 elements by
    # similar amounts, and the three the message names change places from plan to plan;
    # /diagnostics must not go out at the plan rate for that
    core, _, _, grasp = make_core(params, **NO_RAMP_CORE)
    feed(core, grasp, desired_a(core, grasp), 0.0)
    core.step(0.0)
    assert core.last_result.feasible
    key_feasible = core.status_key(0.0)
    # per set of culprits (a culprit that comes or goes is a new reason: the key may change)
    keys, named, messages = {}, {}, {}
    for i in range(1, 12):
        moved = grasp['positions'] + 1e-4 * np.array(
            [[np.sin(i + j), np.cos(i + 2 * j), 0.0] for j in range(4)])
        assert core.on_contacts(moved, grasp['quaternions'], frame_id='palm_link',
                                stamp_ns=1 + i, now=0.01 * i)
        core.step(0.01 * i)
        result = core.last_result
        assert not result.feasible
        culprits = frozenset(c.element for c in result.culprits)
        named.setdefault(culprits, set()).add(tuple(c.element for c in result.culprits[:3]))
        messages.setdefault(culprits, set()).add(core.diagnostics(0.01 * i)[0].message)
        keys.setdefault(culprits, set()).add(core.status_key(0.01 * i))
    # the ranking moved within one set of culprits, and the message with it
    assert any(len(named[c]) > 1 and len(messages[c]) > 1 for c in named)
    assert all(len(k) == 1 and key_feasible not in k for k in keys.values())
    core.on_contacts(grasp['positions'], grasp['quaternions'], frame_id='palm_link',
                     stamp_ns=20, now=0.2)
    core.step(0.2)
    assert core.last_result.feasible and core.status_key(0.2) == key_feasible


def test_an_infeasible_plan_writes_its_reasons_only_for_its_diagnostics(params):
    # the status key of an infeasible plan reads the culprits' kinds, not their sentences
    # (Culprit.reason is written when first read); the diagnostics write them, and the key
    # stays what it was
    core, _, _, grasp = make_core(params, **NO_RAMP_CORE)
    feed(core, grasp, desired_a(core, grasp), 0.0)
    core.step(0.0)
    moved = grasp['positions'] + 1e-4 * np.array(
        [[np.sin(1 + j), np.cos(1 + 2 * j), 0.0] for j in range(4)])
    assert core.on_contacts(moved, grasp['quaternions'], frame_id='palm_link', stamp_ns=2,
                            now=0.01)
    core.step(0.01)
    culprits = core.last_result.culprits
    assert not core.last_result.feasible and len(culprits) > 3
    key = core.status_key(0.01)
    assert not any('reason' in vars(c) for c in culprits)
    status = core.diagnostics(0.01)[0]
    reasons = [c.reason for c in culprits]
    assert status.level == WARN
    assert status.message == ('infeasible target, nearest plan published; '
                              + ' | '.join(reasons[:3]) + f' (+{len(reasons) - 3} more)')
    values = dict(status.values)
    assert all(values[f'culprit {c.element}'] == c.reason for c in culprits)
    assert core.status_key(0.01) == key
    assert core.diagnostics(0.01)[0].message == status.message


def _same_outputs(a, b):
    assert a is not None and b is not None
    for fa, fb in zip(a.fingers, b.fingers):
        for x, y in ((fa.stiffness, fb.stiffness), (fa.joint_stiffness, fb.joint_stiffness),
                     (fa.joint_stiffness_diagonal, fb.joint_stiffness_diagonal)):
            assert_allclose(x, y, rtol=1e-12, atol=1e-12)
    assert_allclose(a.achieved_stiffness, b.achieved_stiffness, rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize('change', ['limits', 'config', 'joints'])
def test_cached_plan_terms_follow_every_run_time_change(params, change):
    """After set_limits, configure or new joint states a core plans as a fresh one does."""
    from compliance_planner.node_logic import gain_limits
    from compliance_planner.parameters import core_config, parameter_specs, with_defaults
    core, hand, gains, grasp = make_core(params, **NO_RAMP_CORE)
    K = desired_a(core, grasp)
    feed(core, grasp, K, 0.0)
    core.step(0.0)
    values = with_defaults({**params, **NO_RAMP_CORE}, parameter_specs(params['hand.fingers']))
    positions = np.asarray(grasp['joint_positions'], dtype=float)
    now = 0.01
    if change == 'limits':  # caps springs through the gain model's bounds only
        values['limits.fingertip_stiffness_max'] = 90.0
        values['gains.null_space_stiffness'] = 0.05
        gains.set_limits(gain_limits(values, hand.joint_torque_max))
    elif change == 'config':  # caps springs through the core's own bound only
        values['planner.spring_max'] = 90.0
        core.configure(core_config(values))
    else:
        positions = positions + 0.02
        assert core.on_joint_states(grasp['joint_names'], positions, stamp_ns=2, now=now)
    assert core.on_desired(np.asarray(K).reshape(-1) * 1.1, stamp_ns=2, now=now)
    out = core.step(now)
    fresh, _, _, _ = make_core(values)
    feed(fresh, {**grasp, 'joint_positions': positions}, np.asarray(K) * 1.1, now, stamp=2)
    _same_outputs(out, fresh.step(now))
    if change != 'joints':
        assert np.max(core.last_result.spring_vector) <= 90.0 * (1 + 1e-9)


class _LimitlessGains:
    """A gain model with only the protocol's two methods; its bounds change at will."""

    def __init__(self, inner):
        self.inner, self.cap = inner, None

    def spring_upper_bounds(self, finger, J, R):
        u = self.inner.spring_upper_bounds(finger, J, R)
        return u if self.cap is None else np.minimum(u, self.cap)

    def joint_gains(self, finger, J, K_f, R):
        return self.inner.joint_gains(finger, J, K_f, R)


def _limitless_core(params):
    """Return (core, its _LimitlessGains model, K) after a first plan of desired_a."""
    core, hand, gains, grasp = make_core(params, **NO_RAMP_CORE)
    model = _LimitlessGains(gains)
    core = PlannerCore(core.config, hand, model)
    K = desired_a(core, grasp)
    feed(core, grasp, K, 0.0)
    assert core.step(0.0) is not None
    return core, model, K


def test_a_gain_model_without_limits_is_asked_at_every_plan(params):
    core, model, K = _limitless_core(params)
    model.cap = 10.0
    assert core.on_desired(np.asarray(K).reshape(-1) * 1.01, stamp_ns=2, now=0.01)
    assert core.step(0.01) is not None
    assert np.max(core.last_result.spring_vector) <= 10.0 * (1 + 1e-9)


def test_a_gain_model_whose_bounds_differ_in_size_fails_the_plan_naming_the_finger(params):
    """Spring bounds are one per spring of the contact model: a finger with fewer is named."""
    core, model, K = _limitless_core(params)
    inner = model.spring_upper_bounds
    model.spring_upper_bounds = lambda f, J, R: inner(f, J, R)[:2] if f == 'ring' else (
        inner(f, J, R))
    assert core.on_desired(np.asarray(K).reshape(-1) * 1.01, stamp_ns=2, now=0.01)
    assert core.step(0.01) is None  # nothing published from that plan
    planner = core.diagnostics(0.01)[0]
    assert planner.level == ERROR
    assert 'planning failed: spring upper bounds of ring' in planner.message
    assert '3 values (as index)' in planner.message and 'got 2 values' in planner.message
    model.spring_upper_bounds = inner  # the core keeps running and plans again
    assert core.on_desired(np.asarray(K).reshape(-1) * 1.02, stamp_ns=3, now=0.02)
    assert core.step(0.02) is not None


class _NoTermsGains:
    """HandGains through the protocol's two methods only: the core's per-finger path."""

    def __init__(self, inner):
        self.inner = inner
        self.limits = inner.limits

    def spring_upper_bounds(self, finger, J, R):
        return self.inner.spring_upper_bounds(finger, J, R)

    def joint_gains(self, finger, J, K_f, R):
        return self.inner.joint_gains(finger, J, K_f, R)


@pytest.mark.parametrize('model', ['point_with_friction', 'frictionless'])
@pytest.mark.parametrize('released', [None, 'ring'])
def test_spring_maps_give_the_gains_of_the_per_finger_path(params, model, released):
    """K_f, K_theta and the diagonal from the linear spring maps = J^T K_f J per finger."""
    core, hand, gains, grasp = make_core(params, **NO_RAMP_CORE,
                                         **{'planner.contact_model': model})
    other = PlannerCore(core.config, hand, _NoTermsGains(gains))
    K = desired_a(core, grasp)
    P = np.array(grasp['positions'], dtype=float)
    if released:
        P[list(grasp['fingers']).index(released)] = np.nan
    for c in (core, other):
        feed(c, grasp, K, 0.0, positions=P)
    a, b = core.step(0.0), other.step(0.0)
    assert core._geometry.maps is not None and other._geometry.maps is None
    _same_outputs(a, b)
    assert core.diagnostics(0.0) == other.diagnostics(0.0)


@pytest.mark.parametrize('limit, null_space', [([0.01, 10.0, 0.001, 10.0], 0.05),
                                               ([10.0] * 4, 100.0)])
def test_the_null_space_share_is_capped_to_the_joint_limits_on_both_paths(
        params, limit, null_space):
    """
    A joint limit below the null-space stiffness's share: capped, named, on both paths.

    K_theta's diagonal (the matrix published, not only its clipped diagonal) stays within
    ``limits.<finger>.joint_stiffness_max``, and the diagonal topic is diag(K_theta). Before,
    ``gains.null_space_stiffness`` 100 gave the index finger a K_theta diagonal of 60
    N*m/rad against a limit of 10 (the diagonal topic clipped to 10: the two outputs six
    times apart), and any parameter set at run time then dropped the finger's gains in one
    step as if a limit had been lowered (found by a chaos test of the node).
    """
    core, hand, gains, grasp = make_core(params, **NO_RAMP_CORE,
                                         **{'limits.index.joint_stiffness_max': limit,
                                            'gains.null_space_stiffness': null_space})
    other = PlannerCore(core.config, hand, _NoTermsGains(gains))
    K = desired_a(core, grasp)
    for c in (core, other):
        feed(c, grasp, K, 0.0)
    a, b = core.step(0.0), other.step(0.0)
    assert core._geometry.maps is not None and other._geometry.maps is None
    _same_outputs(a, b)
    assert core.diagnostics(0.0) == other.diagnostics(0.0)
    index = next(f for f in a.fingers if f.finger == 'index')
    raw = np.diag(index.joint_stiffness)
    assert np.all(raw <= np.array(limit) * (1.0 + 1e-12)), (raw, limit)
    assert_allclose(index.joint_stiffness_diagonal, np.maximum(raw, 0.0), rtol=1e-12, atol=1e-12)
    # the null space still gets what the limits allow: one joint at its limit
    from compliance_planner.joint_gains import null_space_basis
    hand.update(hand.configuration(dict(zip(grasp['joint_names'], grasp['joint_positions']))))
    i = core.config.fingers.index('index')
    J = hand.contact_jacobian('index', grasp['positions'][i])
    V0 = null_space_basis(J, spring_directions(grasp['rotations'][i]))
    K_null = null_space * (V0 @ V0.T)
    c = min(1.0, float(np.min(np.array(limit) / np.diag(K_null))))
    assert c < 1.0
    # the per-finger path on its own (a gain model of its own: the core's cache holds the
    # stacked path's), the same capped term as the stacked one
    alone = nl.HandGains(gains.limits)._prepared('index', J, grasp['rotations'][i])
    assert np.all(np.diag(alone['K_null']) <= np.array(limit) * (1.0 + 1e-12))
    assert_allclose(alone['K_null'], c * K_null, rtol=1e-9, atol=1e-15)
    assert_allclose(alone['K_null'], gains._cache['index'][1]['K_null'], rtol=1e-9,
                    atol=1e-15)
    status = next(st for st in core.diagnostics(0.0) if st.name.endswith('finger index'))
    assert status.level == WARN
    assert f'null-space stiffness capped to {null_space * c:.6g} of' in status.message
    assert 'clamped' not in status.message


# --- inputs at the edges of floating point (found by an adversarial fuzzing round) ----------

@pytest.mark.filterwarnings('ignore:overflow:RuntimeWarning')
@pytest.mark.parametrize('i, j', [(0, 1), (3, 3)])
def test_desired_near_the_float_limit_is_symmetrized_finite_and_planned_or_named(params, i, j):
    """
    Entries near the float limit: taken finite; the plan is infeasible or fails, named.

    x_y = 1.7e308 is out of reach (an infeasible plan naming it); rx_rx = 1.7e308 overflows
    when weighted by the rotational scale (the plan fails naming desired_stiffness, and the
    last outputs hold). Nothing non-finite is published either way.
    """
    core, _, _, grasp = make_core(params)
    feed(core, grasp, desired_a(core, grasp), 0.9)
    assert core.step(0.9) is not None
    K = np.eye(6)
    K[i, j], K[j, i] = 1.7e308, np.nextafter(1.7e308, 0.0)  # finite, symmetric to 1e-16
    assert not np.isfinite(0.5 * (K + K.T)).all()  # what a plain symmetrization gives
    assert core.on_desired(K.reshape(-1), stamp_ns=1, now=1.0)  # K / 2 + K^T / 2: finite
    out = core.step(1.0)
    planner = core.diagnostics(1.0)[0]
    if (i, j) == (0, 1):
        assert out is not None and out.planned and not out.feasible
        assert planner.level == WARN and 'x_y' in planner.message
    else:
        assert out is None  # the plan fails: nothing new, the last outputs hold
        assert planner.level == ERROR
        assert 'desired_stiffness: the planning problem is not finite' in planner.message
    out = core.step(1.02, always=True)
    assert out is not None
    for f in out.fingers:
        assert np.isfinite(f.stiffness).all() and np.isfinite(f.joint_stiffness).all()
    # an ordinary asymmetric-by-roundoff matrix is still accepted, symmetrized
    K = desired_a(core, grasp)
    K2 = K.copy()
    K2[0, 1] += 1e-12 * abs(K[0, 1]) + 1e-300
    assert core.on_desired(K2.reshape(-1), stamp_ns=2, now=1.1)


def test_achieved_stays_finite_when_the_lever_arms_overflow(params):
    core, _, _, grasp = make_core(params)
    feed(core, grasp, desired_a(core, grasp), 10.0)
    first = core.step(10.0)
    assert first is not None and np.isfinite(first.achieved_stiffness).all()
    P = np.asarray(grasp['positions'], dtype=float)
    far = P + 1e160  # (a compliance_frame that far is refused on arrival: beyond 10 m)
    assert core.on_contacts(far, grasp['quaternions'], frame_id='palm_link', stamp_ns=2,
                            now=10.01)
    core.step(10.01)
    assert core.diagnostics(10.01)[0].level == nl.ERROR  # planning failed for that geometry
    out = core.step(10.02, always=True)  # a timer step still publishes the fingers' gains
    assert out is not None and np.isfinite(out.achieved_stiffness).all()
    assert np.array_equal(out.achieved_stiffness, first.achieved_stiffness)  # the last finite
    for f in out.fingers:
        assert np.isfinite(f.stiffness).all() and np.isfinite(f.joint_stiffness).all()
    # every finger released (K_o = 0 published), then back in contact as far away: the last
    # K_o published is 0, not the earlier grasp's
    assert core.on_contacts(np.full_like(P, np.nan), grasp['quaternions'],
                            frame_id='palm_link', stamp_ns=3, now=10.03)
    released = core.step(10.03, always=True)
    assert released is not None and not released.achieved_stiffness.any()
    assert core.on_contacts(far, grasp['quaternions'], frame_id='palm_link', stamp_ns=4,
                            now=10.04)
    core.step(10.04)
    again = core.step(10.05, always=True)
    assert again is not None and not again.achieved_stiffness.any()


def test_inputs_are_stale_after_the_clock_goes_back(params):
    core, _, _, grasp = make_core(params, **{'timeouts.input': 0.5})
    feed(core, grasp, desired_a(core, grasp), 1000.0)
    assert core.step(1000.0) is not None and core.stale_inputs(1000.2) == ()
    # a sim-time reset: the inputs' age is unknown, so they are stale, as if old
    assert 'contacts' in core.stale_inputs(0.0) and 'joint_states' in core.stale_inputs(0.0)
    assert 'contacts' in core.stale_inputs(999.0)  # more than a timeout back
    assert core.stale_inputs(999.7) == ()  # within a timeout either way: fresh


def test_misshaped_poses_are_rejected_not_raised(params):
    core, _, _, grasp = make_core(params)
    P = np.asarray(grasp['positions'], dtype=float)
    Q = np.asarray(grasp['quaternions'], dtype=float)
    assert not core.on_contacts(np.append(P, 0.0), Q, frame_id='palm_link', stamp_ns=1,
                                now=1.0)  # 13 values
    assert 'contacts.poses.position' in ' '.join(s.message for s in core.diagnostics(1.0))
    assert not core.on_contacts(P, Q.reshape(-1)[:14], frame_id='palm_link', stamp_ns=1,
                                now=1.0)  # 14 of 16 values
    for position in ([0.0] * 4, []):
        assert not core.on_compliance_frame(position, [0.0, 0.0, 0.0, 1.0],
                                            frame_id='palm_link', stamp_ns=1, now=1.0)
    assert core.on_contacts(P, Q, frame_id='palm_link', stamp_ns=1, now=1.0)


def test_contact_rotations_at_once_are_the_checked_ones():
    """The stacked quaternion path gives the rotations of the row-by-row one, or defers."""
    from compliance_planner.spatial import quaternion_to_rotation
    rng = np.random.default_rng(20261223)
    fingers = ['a', 'b', 'c', 'd']
    for trial in range(200):
        Q = rng.normal(size=(4, 4))
        Q /= np.linalg.norm(Q, axis=1)[:, None]
        Q *= 1.0 + rng.uniform(-9e-4, 9e-4, size=(4, 1))  # within the accepted norm error
        P = rng.normal(size=(4, 3)) * 0.05
        off = trial % 5
        if off < 4:
            P[off, trial % 3] = np.nan  # out of contact: its quaternion is not looked at
            Q[off] = [np.nan, np.inf, 0.0, 0.0] if trial % 2 else 0.0
        fast = nl._contact_rotations(P, Q)
        assert fast is not None
        checked = nl._checked_contact_rotations(fingers, P, Q)
        assert fast[0] == checked[0] == [i != off for i in range(4)]
        for i, (R, R_checked) in enumerate(zip(fast[1], checked[1])):
            if i == off:
                assert R is None and R_checked is None
                continue
            assert_allclose(R, R_checked, rtol=0.0, atol=1e-14)
            assert_allclose(R, quaternion_to_rotation(Q[i] / np.linalg.norm(Q[i])),
                            rtol=0.0, atol=1e-14)
            assert_allclose(R @ R.T, np.eye(3), rtol=0.0, atol=1e-14)
            assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)
    # a row the checked path rejects is left to it, which names the field
    P = np.zeros((4, 3))
    Q = np.tile([0.0, 0.0, 0.0, 1.0], (4, 1))
    for bad_P, bad_Q in ((None, [0.0, 0.0, 0.0, 1.01]), (None, [np.nan, 0.0, 0.0, 1.0]),
                         (None, [1e200, 0.0, 0.0, 1.0]), ([np.inf, 0.0, 0.0], None)):
        P2, Q2 = P.copy(), Q.copy()
        if bad_P is not None:
            P2[2] = bad_P
        if bad_Q is not None:
            Q2[2] = bad_Q
        assert nl._contact_rotations(P2, Q2) is None
        with pytest.raises(nl.CompliancePlannerError, match=r'contacts\.poses\[2\]'):
            nl._checked_contact_rotations(fingers, P2, Q2)


def test_markers_leave_out_ellipsoids_that_overflow(params):
    import compliance_planner.outputs as outputs
    from compliance_planner.spatial import quaternion_to_rotation
    core, _, _, grasp = make_core(params)
    feed(core, grasp, desired_a(core, grasp), 1.0)
    out = core.step(1.0)
    s = np.sqrt(0.5)
    turned = Pose(out.center.position, quaternion_to_rotation([s, 0.0, 0.0, s]))
    huge = dataclasses.replace(out, desired_stiffness=1e308 * np.eye(6), center=turned)

    def markers(step):  # 1 m per N/m, the largest scale allowed: 2e308 m across overflows
        return outputs.markers_message(outputs.plain_kit(), step, frame_id='palm_link',
                                       marker_scale=1.0, tip_positions=core.tip_positions)
    kept = markers(huge).markers
    assert [m.ns for m in kept] == [m.ns for m in markers(out).markers if m.ns != 'desired']
    for m in kept:
        assert np.isfinite([m.scale.x, m.scale.y, m.scale.z, m.pose.orientation.w]).all()


@pytest.mark.parametrize('block', ['all', 'translational'])
def test_markers_of_a_finite_stiffness_whose_sums_overflow_are_left_out(params, block):
    """
    Entries of 1e308 (finite, symmetric: a desired stiffness the node accepts) overflow K + K.T.

    Before, eigh raised LinAlgError in the markers timer (the offline replay died with a
    traceback, the node's timer callback raised). Now that ellipsoid is not drawn.
    """
    import compliance_planner.outputs as outputs
    core, _, _, grasp = make_core(params)
    feed(core, grasp, desired_a(core, grasp), 1.0)
    out = core.step(1.0)
    K = np.full((6, 6), 1e308) if block == 'all' else np.diag([3.0] * 6)
    K[:3, :3] = 9e307
    huge = dataclasses.replace(out, desired_stiffness=K)

    def markers(step):
        return outputs.markers_message(outputs.plain_kit(), step, frame_id='palm_link',
                                       marker_scale=2e-5, tip_positions=core.tip_positions)
    kept = markers(huge).markers
    assert [m.ns for m in kept] == [m.ns for m in markers(out).markers if m.ns != 'desired']


def test_markers_leave_out_an_ellipsoid_whose_eigen_decomposition_fails(params, monkeypatch):
    import compliance_planner.outputs as outputs
    core, _, _, grasp = make_core(params)
    feed(core, grasp, desired_a(core, grasp), 1.0)
    out = core.step(1.0)
    before = outputs.markers_message(outputs.plain_kit(), out, frame_id='palm_link',
                                     marker_scale=2e-5, tip_positions=core.tip_positions)

    def fails(K):
        raise np.linalg.LinAlgError('Eigenvalues did not converge')
    monkeypatch.setattr(outputs, 'stiffness_ellipsoid', fails)
    after = outputs.markers_message(outputs.plain_kit(), out, frame_id='palm_link',
                                    marker_scale=2e-5, tip_positions=core.tip_positions)
    assert before.markers and not after.markers


def test_joint_positions_outside_the_urdf_range_warn_in_the_diagnostics(params):
    # degrees for radians: planned all the same, but the planner status says which joint
    core, _, _, grasp = make_core(params, **NO_RAMP_CORE)
    K = desired_a(core, grasp)
    feed(core, grasp, K, 0.0)
    assert core.step(0.0) is not None
    planner = core.diagnostics(0.0)[0]
    assert 'URDF range' not in planner.message
    degrees = list(np.degrees(grasp['joint_positions']))
    names = grasp['joint_names']
    assert core.on_joint_states(names, degrees, stamp_ns=2, now=0.1)
    assert core.on_desired(K.reshape(-1), stamp_ns=2, now=0.1)
    assert core.step(0.1) is not None
    planner = core.diagnostics(0.1)[0]
    assert planner.level == WARN
    i = names.index('joint_1.0')  # 0.5 rad = 28.6 deg, range [-0.196, 1.61] rad
    assert planner.message.startswith(
        f'joint_states: joint_1.0 = {degrees[i]:.6g} rad is outside its URDF range '
        '[-0.196, 1.61] rad (radians expected); '), planner.message
    # the first three, then a count (13 of the 16 joints: the 0.0 rad ones stay in range)
    assert planner.message.count('outside its URDF range') == 3
    assert '; and 10 more joints outside their range' in planner.message
    assert core.on_joint_states(names, grasp['joint_positions'], stamp_ns=3, now=0.2)
    assert core.on_desired(K.reshape(-1), stamp_ns=3, now=0.2)
    assert core.step(0.2) is not None
    assert 'URDF range' not in core.diagnostics(0.2)[0].message  # cleared once in range


@pytest.mark.parametrize('threshold', [None, 0.0])
def test_an_infeasible_plan_with_a_singular_finger_names_the_finger(params, threshold):
    """
    The culprits' reasons speak of springs; the planner status names the singular finger.

    With ``gains.singular_value_min`` 0 too: a direction the straight finger has lost exactly
    is lost whatever the threshold (before, the stacked path left its note out).
    """
    extra = {} if threshold is None else {'gains.singular_value_min': threshold}
    core, hand, gains, grasp = make_core(params, **NO_RAMP_CORE, **extra)
    names = list(grasp['joint_names'])
    q = np.array(grasp['joint_positions'], dtype=float)
    for j in hand.finger('index').joints:  # the index finger straight: a singular Jacobian
        q[names.index(j)] = 0.0
    K = 50.0 * np.asarray(desired_a(core, grasp))  # beyond what the springs can give
    hand.update(hand.configuration(dict(zip(names, q))))
    P = np.array(grasp['positions'], dtype=float)
    P[list(hand.finger_names).index('index')] = hand.tip_position('index')  # its tip now
    feed(core, grasp, K, 0.0, positions=P)
    core.on_joint_states(names, q, stamp_ns=1, now=0.0)
    out = core.step(0.0)
    assert out is not None and not out.feasible
    planner, index = core.diagnostics(0.0)[0], core.diagnostics(0.0)[1]
    assert index.name.endswith('finger index') and 'singular finger' in index.message
    assert planner.message.startswith('infeasible target, nearest plan published; ')
    assert planner.message.endswith('; singular finger index: along lost directions the joint '
                                    'gains cannot set what the springs plan (see the finger '
                                    'status)'), planner.message
    # the same target with the finger bent: no such sentence
    core, hand, gains, grasp = make_core(params, **NO_RAMP_CORE)
    feed(core, grasp, K, 0.0)
    out = core.step(0.0)
    assert out is not None and not out.feasible
    assert 'singular finger' not in core.diagnostics(0.0)[0].message


def test_a_target_near_the_range_of_a_double_plans_without_runtime_warnings(params):
    """1e300 * I: infeasible and said so, with no numpy or scipy warning on stderr."""
    import warnings
    core, _, _, grasp = make_core(params)
    with warnings.catch_warnings():
        warnings.simplefilter('error')  # a RuntimeWarning fails the test
        feed(core, grasp, np.eye(6) * 1e300, 0.0)
        out = core.step(0.0)
    assert out is not None and not out.feasible
    assert_safe(out)
    assert 'infeasible target' in core.diagnostics(0.0)[0].message


def _settle(core, grasp, K, t0, *, steps=60, dt=0.01):
    """Feed the grasp and K at every step from t0; return (the last output, its time)."""
    out, t = None, t0
    for k in range(steps):
        t = t0 + k * dt
        feed(core, grasp, K, t)
        out = core.step(t) or out
    return out, t


def test_an_arm_sharing_joint_states_leaves_the_status_alone(params):
    """
    Another device's joints on the hand's joint_states: a WARN only until the hand's came.

    Before, every arm message set a WARN ("names no finger joint") and the hand's next message
    cleared it: the status flipped at the input rate, and so did /diagnostics (110 arrays/s
    with two 100 Hz drivers; found by an audit of the node in a hand stack).
    """
    arm = [f'ur5e_joint_{i}' for i in range(6)]
    core, _, _, grasp = make_core(params)
    assert core.on_joint_states(arm, np.zeros(6), stamp_ns=1, now=0.0)
    assert core.diagnostics(0.0)[0].level == WARN  # nothing of the hand yet: a wrong topic?
    assert 'names no finger joint' in core.diagnostics(0.0)[0].message
    out, t = _settle(core, grasp, desired_a(core, grasp), 0.0, steps=5)
    assert core.diagnostics(t)[0].level == OK
    keys = set()
    for k in range(20):
        t += 0.005
        if k % 2:
            assert core.on_joint_states(arm, np.full(6, np.nan if k == 5 else 0.1 * k),
                                        stamp_ns=10 + k, now=t)
        else:
            feed(core, grasp, desired_a(core, grasp), t, stamp=10 + k)
        core.step(t)
        keys.add(core.status_key(t))
        assert core.diagnostics(t)[0].level == OK, core.diagnostics(t)[0].message
    assert len(keys) == 1
    assert core.rejected_count == 0


def test_inputs_from_the_clock_s_future_are_not_called_older(params):
    """
    The clock went back (a sim-time reset): the stale inputs came in its future, said so.

    Before: "stale input: contacts, joint_states older than 0.5 s", which
    they are not (found by an audit of the node in a hand stack).
    """
    core, _, _, grasp = make_core(params)
    out, t = _settle(core, grasp, desired_a(core, grasp), 100.0, steps=5)
    core.step(10.0)
    message = core.diagnostics(10.0)[0].message
    assert ('stale input: contacts, joint_states received more than 0.5 s '
            "in the node clock's future (the clock went back: their age is unknown)"
            in message), message
    assert 'older than' not in message
    t += 5.0  # and forward again, past the timeout: old
    core.step(t)
    assert 'stale input: contacts, joint_states older than 0.5 s' in (
        core.diagnostics(t)[0].message)


def test_a_clock_that_goes_back_keeps_the_setpoints_following_the_plan(params):
    """
    A sim-time reset (the clock 100 s back): the next target is followed from there.

    Before, the ramps counted from the latest time ever seen: every setpoint stayed frozen
    until the clock reached it again, while the statuses said OK.
    """
    core, _, _, grasp = make_core(params, **{'planner.max_stiffness_rate': 1000.0,
                                             'timeouts.input': 0.0})
    K = desired_a(core, grasp)
    first, t = _settle(core, grasp, K, 100.0)
    assert all(f.target_reached for f in first.fingers)
    out, _ = _settle(core, grasp, 1.5 * K, 0.0, steps=200)  # 2 s from t = 0
    assert all(f.target_reached for f in out.fingers)
    assert not np.allclose(out.fingers[0].stiffness, first.fingers[0].stiffness)


def test_a_clock_that_jumps_ahead_starts_a_ramp_not_a_step(params):
    """
    The clock 5 s ahead between two steps: one step moves by the rate over two watchdog periods.

    Before, the whole 5 s counted: the node's own outputs stepped to the target at once.
    """
    rate = 1000.0
    core, _, _, grasp = make_core(params, **{'planner.max_stiffness_rate': rate,
                                             'planner.max_joint_stiffness_rate': 0.0,
                                             'timeouts.input': 0.0})
    K = desired_a(core, grasp)
    before, t = _settle(core, grasp, K, 0.0)
    feed(core, grasp, 3.0 * K, t + 5.0)
    after = core.step(t + 5.0)
    cap = rate * core.config.max_step_dt
    assert core.config.max_step_dt == pytest.approx(2.0 / 50.0)  # publish.watchdog_rate
    for a, b in zip(before.fingers, after.fingers):
        assert np.max(np.abs(b.stiffness - a.stiffness)) <= cap * (1 + 1e-9)
    assert not all(f.target_reached for f in after.fingers)


def _settled_at_slow_rates(params):
    """Return (core, gains, grasp, K, out, t): desired_a reached under slow rate limits."""
    core, _, gains, grasp = make_core(params, **{'planner.max_stiffness_rate': 100.0,
                                                 'planner.max_joint_stiffness_rate': 1.0,
                                                 'timeouts.input': 0.0})
    K = desired_a(core, grasp)
    out, t = _settle(core, grasp, K, 0.0, steps=400)
    assert all(f.target_reached for f in out.fingers)
    return core, gains, grasp, K, out, t


def test_limits_lowered_at_run_time_hold_at_once(params):
    """
    ``limits.*`` lowered while a plan is in force: the next output is within them.

    Before, the setpoints ramped down by the rate limits, above the new limits meanwhile
    (for 0.3 s at the default rates, 1.8 s at slow ones).
    """
    import dataclasses
    core, gains, grasp, K, out, t = _settled_at_slow_rates(params)
    k_tip = min(float(np.linalg.eigvalsh(f.stiffness)[-1]) for f in out.fingers) / 2.0
    k_joint = {f.finger: np.asarray(f.joint_stiffness_diagonal) / 2.0 for f in out.fingers}
    gains.set_limits(dataclasses.replace(gains.limits, fingertip_stiffness_max=k_tip,
                                         joint_stiffness_max=k_joint))
    core.configure(core.config)  # as the node does after a parameter change: replan
    feed(core, grasp, K, t + 0.01)
    out = core.step(t + 0.01)
    for f in out.fingers:
        assert float(np.linalg.eigvalsh(f.stiffness)[-1]) <= k_tip * (1 + 1e-9), f.finger
        assert np.all(np.asarray(f.joint_stiffness_diagonal)
                      <= k_joint[f.finger] * (1 + 1e-9)), f.finger


def test_limits_set_again_as_they_were_leave_the_ramp_alone(params):
    """
    New limits objects with the bounds in force (any parameter set): no drop, the ramp goes on.

    Before, the node's new limits object at every parameter set (a marker scale, a weight)
    counted as limits lowered: a finger above them dropped at once to within them instead of
    ramping down at the rate limits (found by a chaos test; the finger was above them by the
    null-space term, capped since). Here the setpoint in force is put above the limits.
    """
    import dataclasses
    rate = 1.0
    core, _, gains, grasp = make_core(params, **{'planner.max_stiffness_rate': 100.0,
                                                 'planner.max_joint_stiffness_rate': rate,
                                                 'timeouts.input': 0.0})
    K = desired_a(core, grasp)
    out, t = _settle(core, grasp, K, 0.0, steps=400)
    k_max = np.asarray(gains.limits.joint_stiffness_max['thumb'], dtype=float)
    sp = core._published['thumb']
    scale = 1.5 * float(np.max(k_max / np.maximum(sp.diagonal, 1e-300)))
    high = nl._Setpoint(sp.stiffness * scale, sp.joint_stiffness * scale, sp.diagonal * scale)
    assert np.any(high.diagonal > k_max)
    core._published['thumb'] = high
    gains.set_limits(dataclasses.replace(gains.limits))  # the same bounds, a new object
    core.configure(core.config)
    feed(core, grasp, K, t + 0.01)
    step = core.step(t + 0.01)
    thumb = next(f for f in step.fingers if f.finger == 'thumb')
    change = np.max(np.abs(np.asarray(thumb.joint_stiffness_diagonal) - high.diagonal))
    assert change <= rate * 0.01 * (1 + 1e-9), change  # a ramp step, not a drop


def test_limits_lowered_while_holding_stale_inputs_hold_at_once(params):
    """
    ``timeouts.on_stale: hold`` holds the last output; limits lowered then hold as well.

    The fingers above them drop within them in one output, the others keep theirs, and the
    node holds again. Before, the output above the new limits stayed until the inputs came
    back (found by an audit of the adapters: 0.788 N*m/rad kept against a limit of 0.474).
    """
    import dataclasses
    core, _, gains, grasp = make_core(params, **{'planner.max_stiffness_rate': 0.0,
                                                 'planner.max_joint_stiffness_rate': 0.0,
                                                 'timeouts.on_stale': 'hold'})
    K = desired_a(core, grasp)
    out, t = _settle(core, grasp, K, 0.0, steps=5)
    t += 1.0
    assert core.step(t) is None and 'holding the last output' in core.diagnostics(t)[0].message
    index = next(f for f in out.fingers if f.finger == 'index')
    limit = np.asarray(index.joint_stiffness_diagonal) / 2.0
    gains.set_limits(dataclasses.replace(gains.limits, joint_stiffness_max={
        **gains.limits.joint_stiffness_max, 'index': limit}))
    core.configure(core.config)  # as the node does after a parameter change
    t += 0.02
    held = core.step(t)
    assert held is not None and not held.planned
    for f, before in zip(held.fingers, out.fingers):
        if f.finger == 'index':
            assert np.all(np.asarray(f.joint_stiffness_diagonal) <= limit * (1 + 1e-9))
            assert np.all(np.diag(f.joint_stiffness) <= limit * (1 + 1e-9))
            ratio = np.asarray(f.stiffness) / np.asarray(before.stiffness)
            assert np.allclose(ratio[np.isfinite(ratio)], 0.5)  # one factor for all: 1/2
        else:
            assert_allclose(f.joint_stiffness, before.joint_stiffness, rtol=0, atol=0)
    assert core.step(t + 0.02) is None  # holding again
    assert 'holding the last output' in core.diagnostics(t + 0.02)[0].message


def test_limits_lowered_mid_ramp_drop_what_is_above_them_and_raise_nothing_at_once(params):
    """
    One joint's limit lowered below a ramping setpoint: that finger drops, nothing steps up.

    Before, the finger's setpoint jumped to its target (planned within the new limits), so
    its other gains, still ramping up from free space, stepped up with it: +1.5 N*m/rad on
    one joint in one output where the rate allows 0.01, and K_f's largest eigenvalue from 97
    to 290 N/m (found by an audit of the node in a hand stack).
    """
    import dataclasses
    rate = 0.5
    core, _, gains, grasp = make_core(params, **{'planner.max_joint_stiffness_rate': rate,
                                                 'timeouts.input': 0.0})
    K = desired_a(core, grasp)
    feed(core, grasp, K, 0.0)
    out, t = core.step(0.0), 0.0
    for _ in range(5):  # into the ramp up from the free-space gains
        t += 0.02
        out = core.step(t) or out
    index = next(f for f in out.fingers if f.finger == 'index')
    target = core._targets['index']
    assert not index.target_reached
    before = np.asarray(index.joint_stiffness_diagonal)
    limit = np.full(4, 10.0)
    limit[3] = 0.8 * before[3]  # below the setpoint in force, on one joint
    assert np.any(np.asarray(target.diagonal)[:3] > before[:3] + 0.1)  # the rest goes up
    gains.set_limits(dataclasses.replace(
        gains.limits, joint_stiffness_max={**gains.limits.joint_stiffness_max,
                                           'index': limit}))
    core.configure(core.config)  # as the node does after a parameter change: replan
    t += 0.02
    feed(core, grasp, K, t)
    after = next(f for f in core.step(t).fingers if f.finger == 'index')
    step = rate * 0.02 * (1 + 1e-9)
    for a, b in ((index.joint_stiffness_diagonal, after.joint_stiffness_diagonal),
                 (index.joint_stiffness, after.joint_stiffness)):
        assert np.all(np.asarray(b) - np.asarray(a) <= step), (a, b)
    assert np.all(np.asarray(after.joint_stiffness_diagonal) <= limit * (1 + 1e-9))
    assert np.all(np.diag(after.joint_stiffness) <= limit * (1 + 1e-9))
    top = (float(np.linalg.eigvalsh(index.stiffness)[-1]),
           float(np.linalg.eigvalsh(after.stiffness)[-1]))
    assert top[1] <= top[0] * (1 + 1e-9)


@pytest.mark.parametrize('where', ['below the ramp', 'between the ramp and the targets'])
def test_limits_lowered_then_a_failed_plan_keep_every_output_within_them(params, where):
    """
    ``limits.*`` lowered mid-ramp and the replan fails: no output above the new limits.

    Before, the step after the failure took the target in force as the setpoint at once (the
    jump meant for a target planned within the new limits), and that target was the plan
    under the old limits: 120 N/m went out in one step against a limit of 55 N/m.
    """
    import dataclasses
    core, _, gains, grasp = make_core(params, **{'planner.max_stiffness_rate': 100.0,
                                                 'planner.max_joint_stiffness_rate': 1.0,
                                                 'timeouts.input': 0.0})
    K = desired_a(core, grasp)
    feed(core, grasp, K, 0.0)
    out, t = core.step(0.0), 0.0
    for _ in range(5):  # mid-ramp toward the plan
        t += 0.02
        out = core.step(t) or out
    top = {f: float(np.linalg.eigvalsh(sp.stiffness)[-1]) for f, sp in core._targets.items()}
    now = {f.finger: float(np.linalg.eigvalsh(f.stiffness)[-1]) for f in out.fingers}
    if where == 'below the ramp':  # the setpoints in force are beyond the new limits
        k_tip = 0.9 * min(now.values())
    else:  # only the targets are: a ramp would go on above the limits
        k_tip = 0.5 * (max(now.values()) + min(top.values()))
    assert min(top.values()) > k_tip
    gains.set_limits(dataclasses.replace(gains.limits, fingertip_stiffness_max=k_tip))
    core.configure(core.config)
    bad = np.array(grasp['positions'], dtype=float)
    bad[0] = [1e200, 0.0, 0.0]  # the grasp map overflows: the plan raises
    core.on_contacts(bad, grasp['quaternions'], frame_id='palm_link', stamp_ns=3, now=t)
    t += 0.02
    assert core.step(t) is None
    assert 'planning failed' in core.diagnostics(t)[0].message
    free = float(np.linalg.eigvalsh(core._free[core.config.fingers[0]].stiffness)[-1])
    for _ in range(100):
        t += 0.02
        step = core.step(t)
        if step is None:
            continue
        for f in step.fingers:
            assert float(np.linalg.eigvalsh(f.stiffness)[-1]) <= k_tip * (1 + 1e-9), f.finger
    assert free <= k_tip


def test_timer_mode_replans_after_a_joint_moves_even_when_the_markers_ran_between(params):
    """
    The markers' tip positions update the kinematics; the next timer step still replans.

    Before, tip_positions() cleared the flag that is timer mode's only trigger for a replan
    after joint motion: K_theta stayed that of the old posture (17 of 28 moves at 5 Hz).
    """
    core, _, _, grasp = make_core(params, **NO_RAMP_CORE)
    K = desired_a(core, grasp)
    feed(core, grasp, K, 0.0)
    assert core.step(0.0, always=True) is not None
    q = np.array(grasp['joint_positions'], dtype=float)
    for k in range(1, 4):
        q[1] += 0.01  # one joint of the index finger
        assert core.on_joint_states(grasp['joint_names'], q.tolist(), stamp_ns=1 + k,
                                    now=0.1 * k)
        plans = core.plan_count
        core.tip_positions()  # the markers timer, between the joint state and the step
        out = core.step(0.1 * k, always=True)
        assert core.plan_count == plans + 1 and out.reason == 'plan', k


def test_the_console_log_tells_each_change_of_a_status_once():
    """
    StatusLog: a status that turns WARN or ERROR, changes kind, or is OK again is logged.

    Not when only its numbers move (an infeasible target's nearest values at every plan),
    nor an OK note that changes; a status that flaps is told at most once a second, and what
    it was held back for is told at a later call.
    """
    log = nl.StatusLog()
    planner, finger = 'compliance_planner: planner', 'compliance_planner: finger index'

    def at(now, *statuses):
        return [(st.level, f'{st.name}: {st.message}') for st in log.changes(
            now, [nl.Status(level, name, message) for level, name, message in statuses])]

    assert at(0.0, (nl.OK, planner, 'no plan yet'), (nl.OK, finger, 'no plan yet')) == []
    assert at(0.1, (nl.OK, planner, 'planned')) == []  # an OK note changing
    bad = "contacts.header.frame_id: unknown frame 'base_link'; expected 'palm_link'"
    assert at(0.2, (nl.ERROR, planner, bad)) == [(nl.ERROR, f'{planner}: {bad}')]
    assert at(0.3, (nl.ERROR, planner, bad)) == []  # the same reason again
    far = 'infeasible: x_y is -3 (nearest 0.5)'
    assert at(1.3, (nl.WARN, planner, far)) == [(nl.WARN, f'{planner}: {far}')]
    # only the numbers move: the same kind of reason, not logged again
    assert at(2.5, (nl.WARN, planner, 'infeasible: x_y is -4 (nearest 0.25)')) == []
    assert at(2.6, (nl.WARN, finger, 'target not reached')) == [
        (nl.WARN, f'{finger}: target not reached')]  # each status on its own
    # OK again within the second after a line: held back, then told at a later call
    assert at(2.7, (nl.OK, planner, 'planned'), (nl.OK, finger, 'planned')) == [
        (nl.OK, f'{planner}: planned')]
    assert log.pending == {finger}  # the node's steady timer calls again while one is
    assert at(3.7, (nl.OK, finger, 'planned')) == [(nl.OK, f'{finger}: planned')]
    assert log.pending == set()
    assert at(3.8, (nl.WARN, finger, 'stale')) == [] and log.pending == {finger}
    assert at(3.9, (nl.OK, finger, 'planned')) == [] and log.pending == set()  # back: moot
    # a clock that went back (a sim-time reset) does not hold a change back
    assert at(0.0, (nl.STALE, finger, 'stale')) == [(nl.STALE, f'{finger}: stale')]


def test_the_demo_shortens_a_long_status_at_a_word():
    """The demo's summary cut a WARN mid-word (``...holds for any sprin...``)."""
    from compliance_planner.demo import shortened
    text = ('compliance_planner: planner: infeasible target, nearest plan published; rz_rz '
            'cannot be set independently (x_rx + y_ry + z_rz = 0 holds for any springs)')
    assert shortened(text, len(text)) == text
    for width in range(30, len(text)):  # (a first word longer than width is cut)
        short = shortened(text, width)
        assert len(short) <= width and short.endswith(' ...'), (width, short)
        kept = short[:-4]
        assert text.startswith(kept) and text[len(kept)] in ' ;,|', (width, short)


def test_contacts_off_their_fingers_are_warned_on_the_finger_status(params):
    """
    The demo grasp moved 0.1 m along the base x: each finger says how far off it is.

    Contacts in another frame than the base (with the base's frame_id) were planned as
    points fixed 0.1 m off the tip links without a word. The distance is checked against
    one computed from Pinocchio's joint placement here; the grasp as it is gets no note,
    nor does it with a tip link that is the distal link itself (its origin at the last joint,
    which a reach measured from the tip-link origin took for a 2 cm link).
    """
    import pinocchio as pin
    from compliance_planner.finger_kinematics import resolve_urdf_path
    core, hand, gains, grasp = make_core(params, **{'planner.max_stiffness_rate': 0.0,
                                                    'planner.max_joint_stiffness_rate': 0.0})
    K = desired_a(core, grasp)
    feed(core, grasp, K, 0.0)
    assert core.step(0.0) is not None
    assert not any('from the tip link' in s.message for s in core.diagnostics(0.0))
    shifted = np.asarray(grasp['positions']) + [0.1, 0.0, 0.0]
    feed(core, grasp, K, 0.1, positions=shifted, stamp=2)
    assert core.step(0.1) is not None  # planned all the same
    model = pin.buildModelFromUrdf(str(resolve_urdf_path(params['hand.urdf_path'])))
    data = model.createData()
    q = pin.neutral(model)
    for name, v in zip(grasp['joint_names'], grasp['joint_positions']):
        q[model.joints[model.getJointId(name)].idx_q] = v
    pin.framesForwardKinematics(model, data, q)
    base = data.oMf[model.getFrameId(params['hand.base_frame'])]
    statuses = {s.name.rsplit(' ', 1)[-1]: s for s in core.diagnostics(0.1)}
    for i, f in enumerate(core.config.fingers):
        last = model.getJointId(params[f'hand.{f}.joints'][-1])
        d = np.linalg.norm(shifted[i] - base.actInv(data.oMi[last]).translation)
        assert statuses[f].level == WARN, statuses[f]
        assert statuses[f].message.startswith(
            f'contact {d:.3g} m from the last joint of the finger, farther than its last '
            'link reaches'), statuses[f].message
    core, hand, gains, grasp = make_core(params, **{'hand.index.tip_link': 'link_3.0'})
    feed(core, grasp, desired_a(core, grasp), 0.0)
    assert core.step(0.0) is not None
    assert not any('last joint' in s.message for s in core.diagnostics(0.0))


@pytest.mark.parametrize('standing', ['warning', 'error', 'both'])
def test_a_standing_input_warning_or_error_does_not_hide_stale_inputs(params, standing):
    # joint positions in degrees (a WARN) and a rejected message (an ERROR) stay in the
    # planner status, in that order after the error; the contacts going stale was left out
    # of it, though the fingers ramped away, and an error hid the warning
    core, _, _, grasp = make_core(params, **{**NO_RAMP_CORE, 'timeouts.input': 0.5,
                                             'timeouts.on_stale': 'ramp_to_free_space'})
    K = desired_a(core, grasp)
    names = grasp['joint_names']
    q = list(np.degrees(grasp['joint_positions'])) if standing != 'error' else None
    feed(core, grasp, K, 0.0)
    if q is not None:
        assert core.on_joint_states(names, q, stamp_ns=2, now=0.0)
    if standing != 'warning':
        core.reject_message('compliance_frame', ValueError('unknown frame'))
    assert core.step(0.0) is not None
    head = core.diagnostics(0.0)[0].message
    assert 'stale' not in head
    # joint states and the desired stiffness keep coming; the contacts stop
    assert core.on_joint_states(names, q or grasp['joint_positions'], stamp_ns=3, now=1.0)
    assert core.on_desired(K.reshape(-1), stamp_ns=3, now=1.0)
    out = core.step(1.0)
    assert out is not None and out.reason == 'stale'
    planner = core.diagnostics(1.0)[0]
    assert planner.level == (WARN if standing == 'warning' else ERROR)
    stale = 'stale input: contacts older than 0.5 s; ramping to free-space gains'
    rejected = 'rejected compliance_frame message: unknown frame'
    degrees = 'rad is outside its URDF range'
    assert planner.message.endswith(stale), planner.message
    assert (rejected in planner.message) == (standing != 'warning')
    assert (degrees in planner.message) == (standing != 'error')
    if standing == 'both':
        assert planner.message.startswith(rejected + '; joint_states: '), planner.message


def test_outputs_cannot_change_what_the_core_keeps(params):
    # the outputs hand out the core's own arrays (its setpoints, the free-space cache, the
    # desired stiffness): a caller that scaled one in place had the next step publish it
    core, _, _, grasp = make_core(params, **NO_RAMP_CORE)
    K = desired_a(core, grasp)
    feed(core, grasp, K, 0.0)
    out = core.step(0.0)
    arrays = [out.desired_stiffness, out.achieved_stiffness]
    for f in out.fingers:
        arrays += [f.stiffness, f.joint_stiffness, f.joint_stiffness_diagonal]
    for a in arrays:
        with pytest.raises(ValueError, match='read-only'):
            a *= -1.0
    again = core.step(0.1, always=True)
    assert_allclose(again.desired_stiffness, K)
    for f, g in zip(out.fingers, again.fingers):
        assert (np.diag(g.stiffness) >= 0.0).all() and (g.joint_stiffness_diagonal >= 0).all()


def _cholesky_certifies(B, s_f, s_t):
    """Return :func:`nl._certainly_positive` as it was: the Cholesky factorization decides."""
    F, N = B.shape[:2]
    C = B.copy()
    diag = C.reshape(F, N * N)[:, ::N + 1]
    diag[:, :3] -= nl.PD_MARGIN * s_f[:, None]
    diag[:, 3:] -= nl.PD_MARGIN * s_t[:, None]
    try:
        np.linalg.cholesky(C)
    except np.linalg.LinAlgError:
        return False
    return True


@pytest.mark.parametrize('seed', range(4))
def test_certificate_skips_only_factorizations_that_fail(seed):
    # a diagonal entry <= 0 (a zero block: a finger with every spring at 0) decides without
    # the factorization; the decision is the factorization's in every case
    rng = np.random.default_rng(seed)
    kinds = ['ok', 'ok', 'rank_deficient', 'roundoff', 'zero', 'indefinite',
             'slightly_negative']
    decided = set()
    for _ in range(300):
        n = int(rng.choice([3, 4]))
        B = np.zeros((4, 3 + n, 3 + n))
        unusual = rng.random() < 0.5  # else every block positive definite
        for i in range(4):
            B[i, :3, :3] = _random_gain(rng, 3, str(rng.choice(kinds)) if unusual else 'ok')
            B[i, 3:, 3:] = _random_gain(rng, n, str(rng.choice(kinds)) if unusual else 'ok')
            if unusual and rng.random() < 0.1:  # a diagonal entry at 0 or below, block nonzero
                j = int(rng.integers(3 + n))
                B[i, j, j] = -float(rng.choice([0.0, 1e-300, 1.0]))
        B = 0.5 * (B + B.transpose(0, 2, 1))
        A = np.abs(B)
        s_f, s_t = A[:, :3, :3].max(axis=(1, 2)), A[:, 3:, 3:].max(axis=(1, 2))
        got = nl._certainly_positive(B, s_f, s_t)
        assert got is _cholesky_certifies(B, s_f, s_t)
        decided.add(got)
    assert decided == {True, False}


def _setpoint(rng, n, kind):
    """Return a random guarded-looking setpoint of n joints (kind: how it is unusual)."""
    A = rng.normal(size=(3, 3)) * 10.0 ** rng.uniform(-1, 2)
    sp = [A @ A.T, _random_gain(rng, n, 'ok'), np.abs(rng.normal(size=n))]
    if kind == 'nan':
        sp[int(rng.integers(3))].flat[0] = np.nan
    elif kind == 'inf':
        sp[int(rng.integers(3))].flat[-1] = np.inf
    elif kind == 'zero':
        sp = [np.zeros_like(a) for a in sp]
    elif kind == 'wrong_shape':
        sp[1], sp[2] = _random_gain(rng, n + 1, 'ok'), np.ones(n + 1)
    return nl._Setpoint(*sp)


@pytest.mark.parametrize('rates', [(5000.0, 50.0), (5000.0, 0.0), (0.0, 50.0), (0.0, 0.0),
                                   (1e-300, 1e9)])
def test_stacked_rate_limits_are_each_fingers_rate_limit(params, rates):
    # PlannerCore._rate_limits limits the fingers together: bit for bit what _rate_limit
    # gives each alone (NaN, inf, a zero setpoint, shapes that differ, no time at all)
    core, _, _, _ = make_core(params, **{'planner.max_stiffness_rate': rates[0],
                                         'planner.max_joint_stiffness_rate': rates[1]})
    rng = np.random.default_rng(7)
    kinds = ['ok'] * 6 + ['nan', 'inf', 'zero', 'wrong_shape']
    ramped = 0
    for _ in range(300):
        n = int(rng.choice([3, 4]))
        F = int(rng.integers(1, 5))
        pairs = []
        for _ in range(F):
            prev = _setpoint(rng, n, str(rng.choice(kinds)))
            target = prev if rng.random() < 0.1 else _setpoint(rng, n, str(rng.choice(kinds)))
            pairs.append((prev, target))
        dt = float(rng.choice([0.0, 1e-3, 1e-2, 10.0]))
        with np.errstate(all='ignore'):
            got = core._rate_limits(pairs, dt)
            want = [core._rate_limit(prev, target, dt) for prev, target in pairs]
        assert len(got) == len(want)
        for (g, g_reached), (w, w_reached), (_, target) in zip(got, want, pairs):
            assert g_reached is w_reached
            assert (g is target) is (w is target)
            ramped += g is not target
            for a, b in ((g.stiffness, w.stiffness), (g.joint_stiffness, w.joint_stiffness),
                         (g.diagonal, w.diagonal)):
                assert a.shape == b.shape and a.tobytes() == b.tobytes()
                assert not a.flags.writeable
    assert ramped > 0 or rates == (0.0, 0.0)


def test_certificate_refuses_a_factor_that_is_not_finite():
    # OpenBLAS's Cholesky fails a pivot only when it is <= 0: a NaN pivot (inf - inf inside
    # the factorization of a matrix near the float limit) went through, and this clearly
    # indefinite K_theta was certified, published as it is (found by a review)
    S = 1e300
    m = nl.PD_MARGIN * S  # what the certificate takes off the diagonal
    K = np.zeros((4, 4))
    K[0, 0] = K[1, 1] = m + 4.0 * (np.nextafter(m, np.inf) - m)  # just above the margin
    K[2, 2] = S
    K[2, 0] = K[0, 2] = K[2, 1] = K[1, 2] = 1e285
    K[3, 0] = K[0, 3] = S
    K[3, 1] = K[1, 3] = -S
    K[3, 3] = 4.0 * m  # every diagonal entry above the margin
    assert np.linalg.eigvalsh(K)[0] < -1e299
    B = np.zeros((1, 7, 7))
    B[0, :3, :3], B[0, 3:, 3:] = np.eye(3), K
    assert not nl._certainly_positive(B, np.array([1.0]), np.array([S]))
    assert nl._clearly_safe([nl._Setpoint(np.eye(3), K, np.zeros(4))]) is None
    assert 'not positive semi-definite' in nl.guard_gain('K', K)[1]


def test_stacked_rate_limits_compute_only_the_changes_each_finger_does(params):
    # with no stiffness rate, _rate_limit never subtracts the K_f: two guarded K_f whose
    # difference overflows gave a RuntimeWarning the finger alone does not (found by a review)
    core, _, _, _ = make_core(params, **{'planner.max_stiffness_rate': 0.0,
                                         'planner.max_joint_stiffness_rate': 10.0})
    c = 1e308

    def K_f(sign):
        return np.array([[c, sign * c, 0.0], [sign * c, c, 0.0], [0.0, 0.0, 1.0]])

    pairs = [(nl._Setpoint(K_f(-1.0), np.eye(4), np.ones(4)),
              nl._Setpoint(K_f(1.0), np.eye(4), np.ones(4)))] * 2
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        got = core._rate_limits(pairs, 0.1)
        want = [core._rate_limit(prev, target, 0.1) for prev, target in pairs]
    for (new, reached), (w, w_reached), (_, target) in zip(got, want, pairs):
        assert new is target and w is target and reached and w_reached


def test_joints_that_never_come_in_joint_states_are_a_warning(params):
    """
    Waiting for a finger joint is OK at start-up, a WARN once joint states have come without it.

    Before, the planner said OK "waiting for joint_states of ..." for ever (a name the
    driver does not publish: a typo, a mimic joint), and nothing reached the console.
    """
    core, hand, gains, grasp = make_core(params)
    names = list(grasp['joint_names'])
    q = list(grasp['joint_positions'])
    missing = names.pop(5)
    q.pop(5)
    K = desired_a(core, grasp)
    timeout = max(core.config.input_timeout, nl.JOINTS_MISSING_S)
    for now in (0.0, 0.5 * timeout, 0.9 * timeout, timeout + 0.5):
        assert core.on_joint_states(names, q, stamp_ns=int(now * 1e9) + 1, now=now)
        assert core.on_contacts(grasp['positions'], grasp['quaternions'], frame_id='palm_link',
                                stamp_ns=int(now * 1e9) + 1, now=now)
        assert core.on_desired(np.asarray(K).reshape(-1), stamp_ns=int(now * 1e9) + 1, now=now)
        assert core.step(now) is None
        planner = core.diagnostics(now)[0]
        assert f'waiting for joint_states of {missing}' in planner.message
        if now <= timeout:
            assert planner.level == OK, planner
        else:
            assert planner.level == nl.WARN, planner
            assert f'joint_states have come for longer than {timeout:g} s' in planner.message
    names.append(missing)
    q.append(grasp['joint_positions'][5])
    now = timeout + 0.6
    assert core.on_joint_states(names, q, stamp_ns=int(now * 1e9) + 1, now=now)
    assert core.step(now) is not None
    assert core.diagnostics(now)[0].level == OK


def test_joints_that_never_come_name_a_publisher_whose_qos_did_not_match(params):
    """
    One finger's driver publishes best effort to a reliable subscription; the others match.

    Their messages clear the QoS WARN (a message of that input came), and the wait for the
    thumb's joints then said "names the driver does not publish? a mimic joint?": the QoS
    is named again there (found by an audit of the node in a hand stack).
    """
    core, _, _, grasp = make_core(params)
    names, q = list(grasp['joint_names']), list(grasp['joint_positions'])
    link = ('joint_states: a publisher offers a QoS this subscription cannot take '
            '(RELIABILITY): its messages are not received')
    core.on_link_warning('joint_states', link)
    timeout = max(core.config.input_timeout, nl.JOINTS_MISSING_S)
    for now in (0.0, timeout + 0.5):
        assert core.on_joint_states(names[:12], q[:12], stamp_ns=int(now * 1e9) + 1, now=now)
        core.on_contacts(grasp['positions'], grasp['quaternions'], frame_id='palm_link',
                         stamp_ns=int(now * 1e9) + 1, now=now)
        core.on_desired(np.asarray(desired_a(core, grasp)).reshape(-1),
                        stamp_ns=int(now * 1e9) + 1, now=now)
        core.step(now)
    planner = core.diagnostics(now)[0]
    assert planner.level == nl.WARN
    assert f'earlier, {link}: is theirs that publisher?' in planner.message, planner.message


@pytest.mark.parametrize('normal_along, singular', [(0, False), (1, True)])
def test_a_lost_direction_no_spring_pushes_along_is_not_a_singular_finger(params, normal_along,
                                                                          singular):
    """
    Frictionless contacts: the one spring is along the normal.

    The straight index finger (rank 1) loses two fingertip directions exactly. With its
    normal along the direction it keeps, no planned stiffness reaches the lost ones: no
    singular-finger note (before, a WARN said it was rigid where its contact pushes). With
    the normal along a lost direction, the note stays.
    """
    from compliance_planner.spatial import rotation_to_quaternion
    core, hand, gains, grasp = make_core(params, **NO_RAMP_CORE,
                                         **{'planner.contact_model': 'frictionless'})
    names = list(grasp['joint_names'])
    q = np.array(grasp['joint_positions'], dtype=float)
    for j in hand.finger('index').joints:  # straight: a singular Jacobian
        q[names.index(j)] = 0.0
    hand.update(hand.configuration(dict(zip(names, q))))
    i = list(hand.finger_names).index('index')
    P = np.array(grasp['positions'], dtype=float)
    P[i] = hand.tip_position('index')
    U, s, _ = np.linalg.svd(hand.contact_jacobian('index', P[i]))
    assert s[1] <= 1e-9 * s[0]  # two directions lost exactly
    n = U[:, normal_along]
    R = np.column_stack([U[:, (normal_along + 1) % 3], U[:, (normal_along + 2) % 3], n])
    R[:, 0] *= np.sign(np.linalg.det(R))  # a proper rotation, z along the normal
    Q = np.array(grasp['quaternions'], dtype=float)
    Q[i] = rotation_to_quaternion(R)
    assert core.on_joint_states(names, q, stamp_ns=1, now=0.0)
    assert core.on_contacts(P, Q, frame_id='palm_link', stamp_ns=1, now=0.0)
    assert core.on_desired(np.asarray(desired_a(core, grasp)).reshape(-1), stamp_ns=1, now=0.0)
    assert core.step(0.0) is not None
    index = core.diagnostics(0.0)[1 + i]
    assert index.name.endswith('finger index')
    assert ('singular finger' in index.message) == singular, index.message


class _InfiniteDiagonalGains(_BrokenGains):
    """A gain model whose diagonal gains of one finger have an infinite entry (K_theta fine)."""

    def joint_gains(self, finger, J, K_f, R):
        g = self.inner.joint_gains(finger, J, K_f, R)
        if finger == self.finger:
            d = np.array(g.diagonal, dtype=float)
            d[0] = np.inf
            return FingerJointGains(g.stiffness, d)
        return g


def test_guard_withholds_an_infinite_diagonal_gain_beside_finite_matrices(params):
    """
    An infinite per-joint gain with finite, PSD K_f and K_theta is withheld all the same.

    docs/node.md, output guard: nothing non-finite is ever published; the finger keeps its
    last safe setpoint (here the free-space gains, nothing having gone out before) with an
    ERROR. (A stacked check that tested only signs and symmetry let the inf through.)
    """
    core, hand, gains, grasp = make_core(params, **NO_RAMP_CORE)
    broken = PlannerCore(core.config, hand, _InfiniteDiagonalGains(gains, 'thumb'))
    feed(broken, grasp, desired_a(core, grasp), 0.0)
    out = broken.step(0.0)
    assert_safe(out)
    thumb = out.fingers[3]
    assert np.all(np.isfinite(thumb.joint_stiffness_diagonal))
    assert_allclose(thumb.joint_stiffness_diagonal, np.full(4, 0.5))  # free space
    status = broken.diagnostics(0.0)[4]
    assert status.level == ERROR and 'joint_stiffness_diagonal' in status.message


def test_a_small_matrix_asymmetric_beyond_its_own_roundoff_is_not_cleared_by_a_large_one():
    """
    The stacked check measures asymmetry against each matrix's scale, as guard_gain does.

    A K_theta of magnitude 1 off symmetric by 1e-6 (beyond ``GUARD_RTOL`` of itself) beside a
    K_f of 1e6 N/m: guard_gain rejects it as not symmetric, so the stacked check must not
    pass it (within 1e-9 of the larger matrix it would).
    """
    K_f = 1e6 * np.eye(3)
    K_t = np.eye(4)
    K_t[0, 1] += 1e-6
    sp = nl._Setpoint(K_f, K_t, np.ones(4))
    assert guard_gain('t', K_t)[1] is not None and guard_gain('k', K_f)[1] is None
    assert nl._clearly_safe([sp]) is None
    assert nl._clearly_safe([nl._Setpoint(K_f, np.eye(4), np.ones(4)), sp]) is None


class _SwitchableGains:
    """
    HandGains with a NaN K_theta for the fingers in ``broken``; ``maps`` False hides ``terms``.

    Without ``terms`` the core takes its per-finger path (every target through the guard);
    with it, the spring maps (certified targets).
    """

    def __init__(self, inner):
        self.inner, self.broken, self.maps = inner, set(), False

    @property
    def limits(self):
        return self.inner.limits

    @property
    def terms(self):
        if not self.maps:
            raise AttributeError('terms')
        return self.inner.terms

    def clamp_notes(self, finger, raw, d):
        return self.inner.clamp_notes(finger, raw, d)

    def spring_upper_bounds(self, finger, J, R):
        return self.inner.spring_upper_bounds(finger, J, R)

    def joint_gains(self, finger, J, K_f, R):
        g = self.inner.joint_gains(finger, J, K_f, R)
        if finger in self.broken:
            return FingerJointGains(np.full_like(g.stiffness, np.nan), g.diagonal)
        return g


def test_a_withheld_output_keeps_the_last_safe_setpoint_and_its_error_clears_when_safe(
        params):
    """
    The output guard keeps a finger's last published setpoint; its ERROR lasts while withheld.

    docs/node.md: anything that fails the guard withholds that finger's outputs, keeps its
    last safe setpoint (the plan published before, not the free-space gains) and raises an
    ERROR on the finger's status; a later plan that passes publishes again, and the status is
    no longer the guard's ERROR, on every path a plan takes (another finger withheld in the
    same plan, every finger safe, the certified spring maps).
    """
    core, hand, gains, grasp = make_core(params, **NO_RAMP_CORE)
    model = _SwitchableGains(gains)
    c = PlannerCore(core.config, hand, model)
    K = desired_a(core, grasp)
    index, thumb = 0, 3
    assert c.config.fingers[index] == 'index'
    now = [0.0]

    def plan(broken, maps=False, scale=1.0):
        model.broken, model.maps = set(broken), maps
        now[0] += 0.01
        c.configure(c.config)  # the gain model changed: recompute the plan geometry
        feed(c, grasp, scale * K, now[0])
        out = c.step(now[0])
        assert out is not None and out.planned
        assert_safe(out)
        return out, c.diagnostics(now[0])

    good, _ = plan([])
    key = c.status_key(now[0])
    out, st = plan(['thumb'], scale=1.01)
    assert st[1 + thumb].level == ERROR and 'withheld' in st[1 + thumb].message
    assert c.status_key(now[0]) != key  # a level changed: /diagnostics go out at once
    assert_allclose(out.fingers[thumb].joint_stiffness, good.fingers[thumb].joint_stiffness,
                    rtol=0, atol=0)  # the last safe output, not free space
    assert_allclose(out.fingers[thumb].stiffness, good.fingers[thumb].stiffness, rtol=0, atol=0)
    out, st = plan(['index'], scale=1.02)  # thumb safe again beside a withheld index
    assert st[1 + thumb].level != ERROR and st[1 + index].level == ERROR
    out, st = plan([], scale=1.03)  # every finger safe
    assert all(s.level != ERROR for s in st[1:])
    plan(['index'], scale=1.04)
    out, st = plan([], maps=True, scale=1.05)  # certified by the spring maps
    assert all(s.level != ERROR for s in st[1:])


class _SingularWithoutNotesGains(_NoTermsGains):
    """Gains that call one finger singular without a note (the protocol allows it)."""

    def joint_gains(self, finger, J, K_f, R):
        g = self.inner.joint_gains(finger, J, K_f, R)
        return dataclasses.replace(g, singular=finger == 'thumb', notes=())


def test_a_singular_finger_is_a_warning_even_without_notes(params):
    """docs/node.md: a singular finger is one of the WARN reasons of its status."""
    core, hand, gains, grasp = make_core(params, **NO_RAMP_CORE)
    c = PlannerCore(core.config, hand, _SingularWithoutNotesGains(gains))
    feed(c, grasp, desired_a(core, grasp), 0.0)
    assert c.step(0.0) is not None
    st = c.diagnostics(0.0)
    assert st[4].name.endswith('finger thumb')
    assert st[4].level == WARN and 'singular' in st[4].message
    assert st[1].level == OK


@pytest.mark.parametrize('factor', [2.0, 1.02])
def test_limits_lowered_a_little_hold_at_once_too(params, factor):
    """
    Limits lowered a few per cent below the gains in force bound the next output as well.

    ``limits.*`` bound every gain published (docs/node.md: to 1e-9 of them); a setpoint 2 %
    above new limits drops to within them at once, like one twice above them.
    """
    core, gains, grasp, K, out, t = _settled_at_slow_rates(params)
    k_joint = {f.finger: np.asarray(f.joint_stiffness_diagonal) / factor for f in out.fingers}
    gains.set_limits(dataclasses.replace(gains.limits, joint_stiffness_max=k_joint))
    core.configure(core.config)
    feed(core, grasp, K, t + 0.01)
    out = core.step(t + 0.01)
    for f in out.fingers:
        assert np.all(np.asarray(f.joint_stiffness_diagonal)
                      <= k_joint[f.finger] * (1 + 1e-9)), f.finger
        assert np.all(np.diag(f.joint_stiffness) <= k_joint[f.finger] * (1 + 1e-9)), f.finger


def test_beyond_limits_bounds_k_theta_s_diagonal_as_well_as_the_diagonal_gains(params):
    """
    ``_beyond_limits``: K_theta's diagonal above joint_stiffness_max is beyond the limits.

    docs/node.md: joint_stiffness's diagonal is within ``limits.<finger>.joint_stiffness_max``
    as the diagonal gains are; a setpoint whose diagonal gains are within the limits but whose
    K_theta is not exceeds them (and is scaled by ``_scaled_within_limits`` to be within).
    """
    _, _, gains, _ = make_core(params)
    limits = gains.limits
    k_max = np.asarray(limits.joint_stiffness_max['thumb'], dtype=float)
    K_t = np.diag(2.0 * k_max)
    sp = nl._Setpoint(np.eye(3), K_t, 0.5 * k_max)
    assert nl._beyond_limits(sp, 'thumb', limits)
    scaled = nl._scaled_within_limits(sp, 'thumb', limits)
    assert np.all(np.diag(scaled.joint_stiffness) <= k_max * (1 + 1e-12))
    assert not nl._beyond_limits(nl._Setpoint(np.eye(3), np.diag(0.5 * k_max), 0.5 * k_max),
                                 'thumb', limits)


def test_hand_gains_clip_the_diagonal_gains_to_the_joint_limits(params):
    """
    docs/node.md: joint_stiffness_diagonal is diag(K_theta) clipped to [0, joint_stiffness_max].

    A fingertip stiffness far above what the joints take: K_theta = J^T K_f J + K_null as it
    is, its diagonal clipped to the limits, each clamped joint named in a note.
    """
    core, hand, gains, grasp = make_core(params)
    hand.update(hand.configuration(dict(zip(grasp['joint_names'], grasp['joint_positions']))))
    i = list(core.config.fingers).index('thumb')
    p, R = grasp['positions'][i], grasp['rotations'][i]
    J = hand.contact_jacobian('thumb', p)
    K_f = 1e5 * np.eye(3)
    g = gains.joint_gains('thumb', J, K_f, R)
    k_max = np.asarray(gains.limits.joint_stiffness_max['thumb'], dtype=float)
    raw = np.diag(g.stiffness)
    assert np.any(raw > k_max)
    assert_allclose(g.stiffness, J.T @ K_f @ J + gains.terms('thumb', J, R)['K_null'],
                    rtol=1e-12, atol=1e-12)
    assert_allclose(g.diagonal, np.clip(raw, 0.0, k_max), rtol=0, atol=0)
    assert sum('clamped' in n for n in g.notes) == int(np.sum(raw > k_max))


def test_joint_states_fresh_again_bring_the_plan_back_without_a_new_target(params):
    """
    Stale joint_states ramp to free space; fresh again, the fingers go back to the plan.

    docs/node.md: inputs going stale or fresh again start a ramp. Joint states alone do not
    trigger a plan, so the plan in force must be taken up again when they come back (with the
    same positions, the same plan): the outputs end where they were before the staleness.
    """
    core, _, _, grasp = make_core(params, **{'timeouts.on_stale': 'ramp_to_free_space',
                                             'timeouts.input': 0.5,
                                             'timeouts.watched_inputs': ['joint_states'],
                                             'planner.max_stiffness_rate': 0.0,
                                             'planner.max_joint_stiffness_rate': 0.0})
    feed(core, grasp, desired_a(core, grasp), 0.0)
    planned = core.step(0.0)
    assert planned is not None and planned.planned
    stale = core.step(1.0)  # 1 s without joint states: free space
    assert core.stale_inputs(1.0) == ('joint_states',) and stale.reason == 'stale'
    for f in stale.fingers:
        assert_allclose(f.stiffness, 50.0 * np.eye(3))
    assert core.on_joint_states(grasp['joint_names'], grasp['joint_positions'], stamp_ns=2,
                                now=1.01)
    back = core.step(1.01)
    assert back is not None and core.stale_inputs(1.01) == ()
    for a, b in zip(planned.fingers, back.fingers):
        assert b.in_contact
        assert_allclose(b.stiffness, a.stiffness, rtol=1e-12, atol=1e-9)
        assert_allclose(b.joint_stiffness_diagonal, a.joint_stiffness_diagonal,
                        rtol=1e-12, atol=1e-12)


def test_the_first_output_is_the_free_space_gains_even_after_steps_that_waited(params):
    """
    The first output is the free-space gains (dt = 0), then the rate limits ramp from them.

    docs/node.md: at start the setpoints ramp up from the free-space gains. Steps made while
    the core still waits for inputs (the watchdog ticks from start-up) bank no time for a
    first jump towards the plan.
    """
    core, _, _, grasp = make_core(params, **{'planner.max_stiffness_rate': 100.0,
                                             'planner.max_joint_stiffness_rate': 1.0,
                                             'timeouts.input': 0.0})
    for k in range(50):  # 1 s of watchdog ticks with nothing to plan
        assert core.step(k * 0.02) is None
    feed(core, grasp, desired_a(core, grasp), 1.0)
    out = core.step(1.0)
    assert out is not None and out.planned
    for f in out.fingers:
        assert_allclose(f.stiffness, 50.0 * np.eye(3), rtol=0, atol=1e-12)
        assert_allclose(f.joint_stiffness_diagonal, np.full(len(f.joint_names), 0.5),
                        rtol=0, atol=1e-12)
        assert not f.target_reached


class _NanBoundGains(_NoTermsGains):
    """Gains whose spring upper bounds of the thumb are unknown (NaN)."""

    def spring_upper_bounds(self, finger, J, R):
        u = np.array(self.inner.spring_upper_bounds(finger, J, R), dtype=float)
        return np.full_like(u, np.nan) if finger == 'thumb' else u


def test_an_unknown_spring_bound_plans_that_spring_at_zero(params):
    """
    A NaN spring upper bound allows no stiffness: the thumb's springs are planned at 0.

    An unknown bound must not let a spring be stiffer than the joints can take: the safe
    reading is 0 N/m (the thumb's fingertip stiffness is zero, its K_theta the null-space
    term alone), and the other fingers are planned as usual, everything finite.
    """
    core, hand, gains, grasp = make_core(params, **NO_RAMP_CORE)
    c = PlannerCore(core.config, hand, _NanBoundGains(gains))
    feed(c, grasp, desired_a(core, grasp), 0.0)
    out = c.step(0.0)
    assert out is not None and out.planned
    assert_safe(out)
    thumb = out.fingers[3]
    assert thumb.finger == 'thumb' and thumb.in_contact
    assert_allclose(thumb.stiffness, np.zeros((3, 3)), atol=1e-9)
    assert any(np.abs(f.stiffness).max() > 1.0 for f in out.fingers[:3])
    assert c.diagnostics(0.0)[0].level != ERROR


def test_a_new_compliance_frame_replans_about_it(params):
    """
    A compliance_frame message after a plan gives the plan of that centre (docs/node.md).

    The same inputs planned with the frame given first, or given after a plan about the
    default centre, end in the same outputs and the same grasp centre.
    """
    frame = (np.array([0.05, 0.01, 0.07]), np.array([0.0, 0.0, 0.0, 1.0]))
    cores = []
    for first in (True, False):
        core, _, _, grasp = make_core(params, **NO_RAMP_CORE)
        K = desired_a(core, grasp)
        if first:
            assert core.on_compliance_frame(*frame, frame_id='palm_link', stamp_ns=1, now=0.0)
        feed(core, grasp, K, 0.0)
        out = core.step(0.0)
        if not first:
            assert core.on_compliance_frame(*frame, frame_id='palm_link', stamp_ns=2,
                                            now=0.01)
            out = core.step(0.01)
        assert out is not None and out.planned
        assert_allclose(core.grasp.center.position, frame[0], atol=0)
        cores.append(out)
    a, b = cores
    for fa, fb in zip(a.fingers, b.fingers):
        assert_allclose(fb.stiffness, fa.stiffness, rtol=1e-9, atol=1e-9)
    assert_allclose(b.achieved_stiffness, a.achieved_stiffness, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize('extra', [1, -1])
def test_a_quaternion_count_other_than_the_fingers_is_a_wrong_pose_count(params, extra):
    """
    docs/node.md: a wrong pose count rejects the contacts message, orientations included.

    Positions of the four fingers with five (or three) orientations are no PoseArray of four
    poses: rejected with an ERROR naming ``contacts.poses``, nothing taken from it.
    """
    core, _, _, grasp = make_core(params)
    P = np.asarray(grasp['positions'], dtype=float)
    Q = np.asarray(grasp['quaternions'], dtype=float)
    Q = np.vstack([Q, Q[:1]]) if extra > 0 else Q[:-1]
    assert not core.on_contacts(P, Q, frame_id='palm_link', stamp_ns=1, now=1.0)
    planner = core.diagnostics(1.0)[0]
    assert planner.level == ERROR and 'contacts.poses' in planner.message
    assert core.rejected_count == 1


def test_a_compliance_frame_beyond_10_m_is_rejected(params):
    """docs/node.md: the compliance_frame pose must be within 10 m of the base frame per axis."""
    core, _, _, _ = make_core(params)
    q = [0.0, 0.0, 0.0, 1.0]
    assert core.on_compliance_frame([9.99, -9.99, 0.0], q, frame_id='palm_link', stamp_ns=1,
                                    now=0.0)
    for p in ([10.01, 0.0, 0.0], [0.0, 0.0, -50.0]):
        assert not core.on_compliance_frame(p, q, frame_id='palm_link', stamp_ns=1, now=0.0)
        planner = core.diagnostics(0.0)[0]
        assert planner.level == ERROR and 'compliance_frame.pose.position' in planner.message


def test_a_plan_needs_the_joints_of_the_fingers_in_contact_only(params):
    """
    docs/node.md: a plan needs the joints of every finger in contact, not of a released one.

    The ring finger out of contact and its joints never published: the plan goes out (the
    ring at its free-space gains), and the ring's missing joints never make joint_states
    stale.
    """
    core, _, _, grasp = make_core(params, **{'timeouts.input': 0.5,
                                             'planner.max_stiffness_rate': 0.0,
                                             'planner.max_joint_stiffness_rate': 0.0})
    ring = list(core.config.joints['ring'])
    names = [n for n in grasp['joint_names'] if n not in ring]
    q = [v for n, v in zip(grasp['joint_names'], grasp['joint_positions']) if n not in ring]
    P = np.array(grasp['positions'], dtype=float)
    P[2] = np.nan
    assert core.on_joint_states(names, q, stamp_ns=1, now=0.0)
    assert core.on_contacts(P, grasp['quaternions'], frame_id='palm_link', stamp_ns=1, now=0.0)
    assert core.on_desired(desired_a(core, grasp).reshape(-1), stamp_ns=1, now=0.0)
    out = core.step(0.0)
    assert out is not None and out.planned
    assert not out.fingers[2].in_contact and all(f.in_contact for i, f in
                                                 enumerate(out.fingers) if i != 2)
    assert core.stale_inputs(0.3) == ()


def test_diagnostics_pace_publishes_at_once_after_the_clock_went_back():
    """
    ``DiagnosticsPace``: a clock that went back publishes at once (node_logic docstring).

    Within 0.1 s of the last ``/diagnostics`` an event is held back; one at a time before it
    (a sim-time reset) is not "less than 0.1 s after" it and goes out, for a status change and
    for a rejected message alike.
    """
    pace = nl.DiagnosticsPace()
    assert pace.event(5.0)
    pace.published(5.0)
    assert not pace.event(5.05) and pace.pending
    assert pace.event(1.0)  # the clock went back 4 s
    pace.published(1.0)
    assert pace.event(2.0, rejected='contacts')
    assert not pace.event(2.05, rejected='contacts')
    assert pace.event(0.5, rejected='contacts')


def test_a_compliance_frame_at_10_m_and_an_infinite_one(params):
    """
    docs/node.md: within 10 m of the base frame in each axis (as the parameter's [-10, 10]).

    10 m itself is within; an infinite coordinate is not a position (rejected by name).
    """
    core, _, _, _ = make_core(params)
    q = [0.0, 0.0, 0.0, 1.0]
    assert core.on_compliance_frame([10.0, -10.0, 10.0], q, frame_id='palm_link', stamp_ns=1,
                                    now=0.0)
    assert core.diagnostics(0.0)[0].level != ERROR
    for bad in (np.inf, -np.inf):
        assert not core.on_compliance_frame([0.0, bad, 0.0], q, frame_id='palm_link',
                                            stamp_ns=1, now=0.0)
        planner = core.diagnostics(0.0)[0]
        assert planner.level == ERROR
        assert 'compliance_frame.pose.position: non-finite value' in planner.message


def test_a_stamp_1_5_s_ahead_warns_and_stamp_0_is_not_checked(params):
    """
    docs/node.md: a stamp that jumped more than 1 s ahead of the receive clock is a WARN.

    1.5 s ahead is more than 1 s. A stamp of 0 (unset) is compared with nothing: not out of
    order after a set one.
    """
    core, _, _, grasp = make_core(params, **NO_RAMP_CORE)
    feed(core, grasp, desired_a(core, grasp), 10.0, stamp=5_000_000_000)
    core.step(10.0)

    def contacts(stamp, now):
        assert core.on_contacts(grasp['positions'], grasp['quaternions'],
                                frame_id='palm_link', stamp_ns=stamp, now=now)
        return core.diagnostics(now)[0]
    planner = contacts(0, 10.01)
    assert planner.level == OK, planner.message
    planner = contacts(5_000_000_000 + 20_000_000 + 1_500_000_000, 10.02)
    assert planner.level == WARN and 'ran 1.5 s ahead of the receive clock' in planner.message


def test_an_input_exactly_the_timeout_old_is_not_stale(params):
    """
    docs/node.md: a watched input *older than* ``timeouts.input`` is stale; 0 = never stale.

    Received at 0 s with a timeout of 0.5 s: fresh at 0.5 s, stale just after. The desired
    stiffness is not watched by default (``[contacts, joint_states]``).
    """
    core, _, _, grasp = make_core(params, **{'timeouts.input': 0.5})
    feed(core, grasp, desired_a(core, grasp), 0.0)
    assert core.stale_inputs(0.5) == ()
    assert set(core.stale_inputs(0.5 + 1e-6)) == {'contacts', 'joint_states'}
    assert set(core.stale_inputs(100.0)) == {'contacts', 'joint_states'}
    never, _, _, _ = make_core(params, **{'timeouts.input': 0.0})
    feed(never, grasp, desired_a(never, grasp), 0.0)
    assert never.stale_inputs(1e6) == () and never.stale_inputs(-1e6) == ()


def _index_at_the_grasp(params):
    """Return (core, hand, gains, grasp, i, J): the index finger's Jacobian at the grasp."""
    core, hand, gains, grasp = make_core(params)
    hand.update(hand.configuration(dict(zip(grasp['joint_names'], grasp['joint_positions']))))
    i = core.config.fingers.index('index')
    return core, hand, gains, grasp, i, hand.contact_jacobian('index', grasp['positions'][i])


def test_hand_gains_spring_bounds_follow_the_contact_frame(params):
    """
    HandGains: the spring bounds are those of the contact frame given, not of the last one.

    The same Jacobian with the contact frame turned (springs along other directions) gives
    the bounds a fresh model gives for that frame (joint_gains.spring_upper_bounds, eq. 5).
    """
    core, hand, gains, grasp, i, J = _index_at_the_grasp(params)
    f = 'index'
    R1 = grasp['rotations'][i]
    c, s = np.cos(0.7), np.sin(0.7)
    R2 = R1 @ np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    u1 = gains.spring_upper_bounds(f, J, R1)
    u2 = gains.spring_upper_bounds(f, J, R2)
    fresh = nl.HandGains(gains.limits)
    assert_allclose(u2, fresh.spring_upper_bounds(f, J, R2), rtol=1e-12)
    assert not np.allclose(u1, u2, rtol=1e-3)


@pytest.mark.parametrize('action', ['hold', 'ramp_to_free_space'])
def test_finger_statuses_say_what_stale_inputs_do(params, action):
    """
    Stale inputs: the finger statuses say they ramp to free space only when they do.

    With ``timeouts.on_stale: hold`` nothing new is published (docs/node.md): a finger
    status saying it ramps would be wrong.
    """
    core, _, _, grasp = make_core(params, **{**NO_RAMP_CORE, 'timeouts.input': 0.5,
                                             'timeouts.on_stale': action})
    feed(core, grasp, desired_a(core, grasp), 0.0)
    assert core.step(0.0) is not None
    out = core.step(1.0)
    assert (out is None) == (action == 'hold')
    fingers = core.diagnostics(1.0)[1:]
    assert fingers
    for status in fingers:
        assert ('ramping to free-space gains' in status.message) == (action != 'hold'), (
            status.message)


@pytest.mark.parametrize('n', [3, 4])
def test_the_planner_message_counts_the_culprits_beyond_the_first_three(params, n):
    """
    docs/node.md: the infeasible target's WARN names three culprits, then ``(+k more)``.

    Weights on the first n diagonal elements only, each asked -100 (they can only be
    positive): n culprits, so three are named and ``(+1 more)`` follows for n = 4, nothing
    for n = 3.
    """
    core, _, _, grasp = make_core(params)
    W = np.zeros((6, 6))
    W[range(n), range(n)] = 1.0
    assert core.on_weights(W.reshape(-1), stamp_ns=1, now=0.0)
    feed(core, grasp, -100.0 * W, 0.0)
    assert core.step(0.0) is not None
    culprits = core.last_result.culprits
    assert len(culprits) == n
    message = core.diagnostics(0.0)[0].message
    assert all(c.reason in message for c in culprits[:3])
    assert message.endswith(' was asked' + ('' if n == 3 else ' (+1 more)')), message


def test_hand_gains_diagonal_is_clipped_to_zero_from_below(params):
    """
    HandGains.joint_gains: the diagonal gains are diag(K_theta) clipped to [0, K_max].

    A fingertip stiffness that is not PSD (-100 I N/m) makes diag(J^T K_f J) negative: the
    per-joint gains are 0 there, never negative.
    """
    core, hand, gains, grasp, i, J = _index_at_the_grasp(params)
    f = 'index'
    out = gains.joint_gains(f, J, -100.0 * np.eye(3), grasp['rotations'][i])
    raw = np.diag(J.T @ (-100.0 * np.eye(3)) @ J) + np.diag(
        gains.terms(f, J, grasp['rotations'][i])['K_null'])
    assert (raw < 0.0).any()
    assert_allclose(out.diagonal,
                    np.clip(raw, 0.0, gains.limits.joint_stiffness_max[f]), rtol=1e-12, atol=0)


def test_hand_gains_name_only_the_joints_clamped_below_their_gain(params):
    """
    HandGains: a clamp note names each joint whose diagonal gain was lowered to K_max.

    K_f = diag(-1e5, 1e5, -1e5) N/m gives the index finger's joint_0.0 a diagonal far above
    its 10 N*m/rad and the others negative ones, raised to 0: one note, for joint_0.0.
    """
    core, hand, gains, grasp, i, J = _index_at_the_grasp(params)
    f = 'index'
    K_f = np.diag([-1e5, 1e5, -1e5])
    raw = np.diag(J.T @ K_f @ J)
    assert raw[0] > 10.0 and (raw[1:] < 0.0).all()
    notes = gains.joint_gains(f, J, K_f, grasp['rotations'][i]).notes
    assert [n.split(' ')[0] for n in notes if 'clamped' in n] == ['joint_0.0']


def test_hand_gains_prepared_together_use_limits_set_at_run_time(params):
    """
    HandGains.set_limits: the fingers prepared together use the new limits, as one alone does.

    joint_stiffness_max lowered tenfold: the stacked path's spring bounds are those of a
    fresh model with the new limits, finger by finger (eq. 5 bounds).
    """
    core, hand, gains, grasp = make_core(params)
    hand.update(hand.configuration(dict(zip(grasp['joint_names'], grasp['joint_positions']))))
    items = [(f, hand.contact_jacobian(f, grasp['positions'][i]), grasp['rotations'][i])
             for i, f in enumerate(core.config.fingers)]
    gains.prepare(items)
    lower = dataclasses.replace(gains.limits, joint_stiffness_max={
        f: 0.1 * np.asarray(k) for f, k in gains.limits.joint_stiffness_max.items()})
    gains.set_limits(lower)
    gains.prepare(items)
    fresh = nl.HandGains(lower)
    for f, J, R in items:
        assert_allclose(gains.spring_upper_bounds(f, J, R), fresh.spring_upper_bounds(f, J, R),
                        rtol=1e-9)


def test_hand_gains_note_a_null_space_stiffness_capped_by_a_little(params):
    """
    docs/node.md: a null-space share above the joint limit is scaled down, with a note.

    The finger WARN ``null-space stiffness capped to ...`` comes for a cap by 1e-4 too.
    """
    core, hand, gains, grasp, i, J = _index_at_the_grasp(params)
    f = 'index'
    R = grasp['rotations'][i]
    share = np.diag(gains.terms(f, J, R)['K_null'])
    assert not any('capped' in n for n in gains.terms(f, J, R)['notes'])
    k_max = np.array(gains.limits.joint_stiffness_max[f], dtype=float)
    j = int(np.argmax(share))
    k_max[j] = share[j] * (1.0 - 1e-4)
    limits = dataclasses.replace(gains.limits, joint_stiffness_max={
        **gains.limits.joint_stiffness_max, f: k_max})
    notes = nl.HandGains(limits).terms(f, J, R)['notes']
    assert any(n.startswith('null-space stiffness capped to') for n in notes), notes
