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


"""Planning: round trips, infeasible targets and their culprits, ranges, centre scans."""

import math

from compliance_planner.api import plan
from compliance_planner.errors import InputError, ShapeError
from compliance_planner.grasp import Contact, Grasp, grasp_map, planar_pose, spring_axes
from compliance_planner.planning import (
    analyze_grasp, classify_rows, element_ranges, plan_grasp, scan_centers, solve_springs,
)
from compliance_planner.spatial import (
    element_names, elements_to_symmetric, Pose, rotation_exp, symmetric_to_elements,
)
from compliance_planner.stiffness_mapping import preload_stiffness
import numpy as np
from numpy.testing import assert_allclose
import pytest
from scipy.optimize import linprog

MODELS = ('point_with_friction', 'frictionless', 'soft_finger')


def random_grasp(rng, n_contacts, *, models=('point_with_friction',), passive=(), bounds=None,
                 forces=0.0):
    """Return a random spatial grasp; passive contacts get random fixed springs."""
    contacts = []
    for i in range(n_contacts):
        model = models[i % len(models)]
        n = len(spring_axes('spatial', model))
        contacts.append(Contact(
            f'f{i}', Pose(rng.normal(size=3) * 0.05, rotation_exp(rng.normal(size=3))), model,
            stiffness=rng.uniform(50, 500, n) if i in passive else None,
            upper=None if bounds is None else np.full(n, bounds),
            force=rng.normal(size=3) * forces if forces else None))
    center = Pose(rng.normal(size=3) * 0.01, rotation_exp(rng.normal(size=3)))
    return Grasp('spatial', center, tuple(contacts))


def mapping(grasp):
    """Return B of the planned springs from the grasp map, independently of analyze_grasp."""
    G = grasp_map(grasp, passive=False)
    return np.array([[g[i] * g[j] for g in G] for i in range(6) for j in range(i, 6)])


def fixed_part(grasp):
    """Return the passive springs' G^T K G plus the symmetric part of the preload term."""
    K = np.zeros((6, 6))
    for c in grasp.contacts:
        if c.passive:
            one = Grasp('spatial', grasp.center, (c,))
            G = grasp_map(one)
            K += G.T @ np.diag(c.stiffness) @ G
    K_geo = preload_stiffness(grasp)
    return K + 0.5 * (K_geo + K_geo.T)


def assert_reproduces(result, K_des, rtol=1e-9):
    """Assert feasibility and that the achieved stiffness matches to rtol of its size."""
    assert result.feasible, [c.reason for c in result.culprits]
    assert result.culprits == ()
    scale = np.abs(K_des).max()
    assert_allclose(result.achieved_stiffness, K_des, rtol=0, atol=rtol * scale,
                    err_msg=f'achieved=\n{result.achieved_stiffness}\ndesired=\n{K_des}')


@pytest.mark.parametrize('n_contacts', [3, 4, 5])
@pytest.mark.parametrize('seed', range(8))
def test_round_trip(n_contacts, seed):
    rng = np.random.default_rng(seed)
    grasp = random_grasp(rng, n_contacts, models=MODELS if seed % 2 else ('point_with_friction',))
    B = mapping(grasp)
    x = rng.uniform(0, 1000, B.shape[1])
    x[rng.random(x.size) < 0.2] = 0.0  # some springs exactly at the bound
    K_des = elements_to_symmetric(B @ x, 6)
    result = plan_grasp(grasp, K_des)
    assert_reproduces(result, K_des)
    k = result.spring_vector
    assert (k >= 0).all()
    # the springs themselves reproduce the target through an independent B
    assert_allclose(B @ k, B @ x, rtol=0, atol=1e-9 * np.abs(B @ x).max())
    assert list(result.springs) == list(grasp.spring_names(passive=False))
    assert set(result.residual) == set(element_names('spatial'))
    assert max(abs(v) for v in result.residual.values()) <= 1e-9 * np.abs(K_des).max()


@pytest.mark.parametrize('seed', range(4))
def test_round_trip_rank_deficient(seed):
    # 10 fingers: 30 springs for 21 elements, a null space; the most even springs are chosen
    rng = np.random.default_rng(seed)
    grasp = random_grasp(rng, 10)
    B = mapping(grasp)
    x = rng.uniform(100, 1000, B.shape[1])
    K_des = elements_to_symmetric(B @ x, 6)
    result = plan_grasp(grasp, K_des)
    assert_reproduces(result, K_des)
    # 20, not 21: every spring has d . (r x d) = 0, so x_rx + y_ry + z_rz = 0 for all columns
    assert result.rank == 20
    assert (result.spring_vector >= 0).all()


@pytest.mark.parametrize('seed', range(12))
def test_round_trip_rank_deficient_springs_over_many_decades(seed):
    # 7 to 9 fingers, springs from 1e-3 to 1e7 N/m (some 0): reachable, and planned so. The
    # polish of the proximal solution never frees a spring it fixed at 0, and stopped 1e-7
    # from the target; such plans were called infeasible (36 % of these) with false culprits
    rng = np.random.default_rng(seed)
    grasp = random_grasp(rng, int(rng.integers(7, 10)))
    B = mapping(grasp)
    x = 10.0 ** rng.uniform(-3, 7, B.shape[1])
    x[rng.random(x.size) < 0.2] = 0.0
    K_des = elements_to_symmetric(B @ x, 6)
    result = plan_grasp(grasp, K_des)
    assert result.rank < B.shape[1]  # the proximal + polish path
    assert_reproduces(result, K_des)
    assert (result.spring_vector >= 0).all()


def test_coupling_trace_is_zero_for_every_spring():
    rng = np.random.default_rng(7)
    B = mapping(random_grasp(rng, 6, models=MODELS))
    names = element_names('spatial')
    trace = B[names.index('x_rx')] + B[names.index('y_ry')] + B[names.index('z_rz')]
    assert_allclose(trace, 0.0, atol=1e-15)
    assert np.abs(B[names.index('x_rx')]).max() > 1e-3  # the elements themselves are not 0


@pytest.mark.parametrize('seed', range(4))
def test_round_trip_with_bounds(seed):
    rng = np.random.default_rng(seed)
    grasp = random_grasp(rng, 5, bounds=800.0)
    B = mapping(grasp)
    x = rng.uniform(0, 800, B.shape[1])
    x[:3] = 800.0  # springs at the upper bound
    K_des = elements_to_symmetric(B @ x, 6)
    result = plan_grasp(grasp, K_des)
    assert_reproduces(result, K_des)
    assert (result.spring_vector <= 800.0 + 1e-9).all()
    # the extra per-call bounds also apply: a target needing 800 cannot be met below 700
    lower_cap = plan_grasp(grasp, K_des, upper=np.full(B.shape[1], 700.0))
    assert not lower_cap.feasible
    assert (lower_cap.spring_vector <= 700.0).all()


@pytest.mark.parametrize('seed', range(4))
def test_round_trip_with_passive_contacts(seed):
    rng = np.random.default_rng(seed)
    grasp = random_grasp(rng, 5, models=MODELS, passive=(1,))
    B = mapping(grasp)
    x = rng.uniform(0, 1000, B.shape[1])
    K_des = elements_to_symmetric(B @ x, 6) + fixed_part(grasp)
    result = plan_grasp(grasp, K_des)
    assert_reproduces(result, K_des)
    assert result.passive_columns == tuple(n for n in grasp.spring_names() if
                                           n.startswith('f1.'))
    assert_allclose(result.fixed_stiffness, fixed_part(grasp), rtol=1e-12)
    # every contact, passive ones included, has its fingertip stiffness
    assert set(result.fingertip_stiffness) == {c.name for c in grasp.contacts}


@pytest.mark.parametrize('seed', range(4))
def test_round_trip_with_preloads(seed):
    rng = np.random.default_rng(seed)
    grasp = random_grasp(rng, 4, forces=10.0)
    B = mapping(grasp)
    x = rng.uniform(0, 1000, B.shape[1])
    K_des = elements_to_symmetric(B @ x, 6) + fixed_part(grasp)
    assert np.abs(fixed_part(grasp)).max() > 1e-3
    assert_reproduces(plan_grasp(grasp, K_des), K_des)
    # ignoring the preload would miss: the same target without it is off by K_geo
    no_preload = Grasp('spatial', grasp.center, tuple(
        Contact(c.name, c.pose, c.model) for c in grasp.contacts))
    assert not np.allclose(plan_grasp(no_preload, K_des).spring_vector,
                           plan_grasp(grasp, K_des).spring_vector, rtol=1e-6)


def aligned_grasp(positions, *, upper=None, model='point_with_friction'):
    """Return contacts with frames aligned to the compliance frame at the given points."""
    contacts = []
    for i, p in enumerate(positions):
        n = len(spring_axes('spatial', model))
        contacts.append(Contact(f'f{i}', Pose(np.asarray(p, dtype=float), np.eye(3)), model,
                                upper=None if upper is None else np.full(n, upper)))
    return Grasp('spatial', Pose.identity(), tuple(contacts))


# all contacts above the centre (z > 0) with aligned frames: the x springs give x_ry = r_z > 0
# and no other spring touches x_ry, so x_ry is sign-fixed positive
ABOVE = [(0.05, 0.0, 0.02), (-0.03, 0.04, 0.03), (-0.02, -0.05, 0.01)]


def test_sign_fixed_element_asked_with_the_wrong_sign():
    grasp = aligned_grasp(ABOVE)
    assert analyze_grasp(grasp).classification['x_ry'] == 'positive'
    K = np.diag([1000.0, 1000.0, 1000.0, 2.0, 2.0, 2.0])
    K[0, 4] = K[4, 0] = -3.0
    result = plan_grasp(grasp, K)
    assert not result.feasible
    culprits = {c.element: c for c in result.culprits}
    assert 'x_ry' in culprits
    assert culprits['x_ry'].reason == \
        'x_ry can only be positive with these contacts; -3 was asked'
    assert culprits['x_ry'].achieved >= 0.0
    # the same grasp plans the positive value (so the failure is the sign, not the grasp)
    x = np.full(9, 300.0)
    ok = elements_to_symmetric(mapping(grasp) @ x, 6)
    assert plan_grasp(grasp, ok).feasible


def _central_frictionless_grasp():
    """Return six frictionless contacts whose normals pass through the centre (no moment)."""
    contacts = []
    for i, n in enumerate(np.eye(3).tolist() + (-np.eye(3)).tolist()):
        n = np.array(n)
        z = -n  # inward normal points at the centre
        x = np.cross(z, [1.0, 2.0, 3.0])
        x /= np.linalg.norm(x)
        contacts.append(Contact(f'f{i}', Pose(0.05 * n, np.column_stack([x, np.cross(z, x), z])),
                                'frictionless'))
    return Grasp('spatial', Pose.identity(), tuple(contacts))


def test_zero_class_element_asked_nonzero():
    grasp = _central_frictionless_grasp()
    an = analyze_grasp(grasp)
    assert all(an.classification[e] == 'zero' for e in element_names('spatial') if 'r' in e)
    K = np.diag([500.0, 500.0, 500.0, 4.0, 0.0, 0.0])
    result = plan_grasp(grasp, K)
    assert not result.feasible
    assert [c.element for c in result.culprits] == ['rx_rx']
    assert result.culprits[0].reason == 'rx_rx is forced to zero with these contacts; 4 was asked'
    # weight 0 on the impossible element: ignored, and the rest is met
    W = np.ones((6, 6))
    W[3, 3] = 0.0
    weighted = plan_grasp(grasp, K, W)
    assert weighted.feasible
    assert weighted.residual['rx_rx'] == pytest.approx(-4.0)
    assert_allclose(weighted.achieved_stiffness[:3, :3], K[:3, :3], rtol=1e-9)


def test_upper_bound_too_low():
    grasp = aligned_grasp(ABOVE, upper=500.0)
    K = np.diag([3000.0, 600.0, 600.0, 0.0, 0.0, 0.0])
    result = plan_grasp(grasp, K, weights=_only([(0, 0)]))
    assert not result.feasible
    culprit = {c.element: c for c in result.culprits}['x_x']
    # x_x is the sum of the three x springs: at most 3 * 500
    assert culprit.reason == ('x_x can only reach [0, 1500] within the spring bounds; '
                              '3000 was asked')
    assert culprit.achieved == pytest.approx(1500.0)


def _only(entries):
    """Return weights that keep only the given (i, j) entries."""
    W = np.zeros((6, 6))
    for i, j in entries:
        W[i, j] = W[j, i] = 1.0
    return W


def test_missing_springs_are_reported():
    # two point contacts give 6 springs for 21 requested elements
    grasp = aligned_grasp([(0.05, 0.01, 0.02), (-0.04, 0.03, -0.02)])
    rng = np.random.default_rng(3)
    K = rng.normal(size=(6, 6))
    K = K @ K.T * 100
    result = plan_grasp(grasp, K)
    assert not result.feasible
    assert result.requested_rank == 6
    n_nonzero = sum(v != 'zero' for v in result.classification.values())
    # x_rx + y_ry + z_rz = 0 holds for any springs: asking all three costs one equation that no
    # extra spring could give, so it is not counted as a missing spring
    trace_asked = all(result.classification[e] != 'zero' for e in ('x_rx', 'y_ry', 'z_rz'))
    assert result.missing_springs == n_nonzero - int(trace_asked) - 6


def test_seven_fingers_miss_no_spring_but_cannot_break_the_trace_identity():
    # 7 point contacts give 21 springs; B has rank 20 because of the trace identity alone
    rng = np.random.default_rng(11)
    grasp = random_grasp(rng, 7)
    K = rng.normal(size=(6, 6))
    K = K @ K.T * 100
    result = plan_grasp(grasp, K)
    assert result.rank == 20
    assert result.missing_springs == 0
    assert not result.feasible  # a random K has x_rx + y_ry + z_rz != 0
    trace = K[0, 3] + K[1, 4] + K[2, 5]
    assert abs(trace) > 1.0
    reasons = {c.element: c.reason for c in result.culprits}
    assert any('x_rx + y_ry + z_rz is zero for any springs' in r for r in reasons.values()), (
        reasons)
    # the same K with its coupling trace removed lies in the span of the seven fingers' B
    # (springs of either sign): the trace identity is the only structural gap
    K_ok = K.copy()
    for i in range(3):
        K_ok[i, i + 3] = K_ok[i + 3, i] = K[i, i + 3] - trace / 3
    B = mapping(grasp)
    b = np.array([K_ok[i, j] for i in range(6) for j in range(i, 6)])
    x = np.linalg.lstsq(B, b, rcond=None)[0]
    assert_allclose(B @ x, b, atol=1e-8 * np.abs(b).max())
    b_bad = np.array([K[i, j] for i in range(6) for j in range(i, 6)])
    x = np.linalg.lstsq(B, b_bad, rcond=None)[0]
    assert np.abs(B @ x - b_bad).max() > 1e-3 * abs(trace)


def test_a_trace_element_whose_row_is_zero_is_named_forced_to_zero():
    """l_peg_3d's x_rx row of B is zero: asking it is not fixed by the other trace terms."""
    from pathlib import Path
    from compliance_planner.grasp_file import load_grasp
    grasp = load_grasp(Path(__file__).resolve().parent.parent / 'config' / 'examples'
                       / 'l_peg_3d.yaml')
    result = plan_grasp(grasp, grasp.desired_stiffness)
    row = mapping(grasp)[result.elements.index('x_rx')]
    assert result.classification['x_rx'] == 'zero' and np.abs(row).max() < 1e-16  # roundoff
    K = grasp.desired_stiffness.copy()
    K[0, 3] = K[3, 0] = 5.0
    culprits = {c.element: c.reason for c in plan_grasp(grasp, K).culprits}
    assert culprits['x_rx'] == 'x_rx is forced to zero with these contacts; 5 was asked'


def brute_force_range(B_row, lo, hi, fixed=0.0):
    """Return min and max of B_row . k over the box by linear programming."""
    bounds = [(a, None if math.isinf(b) else b) for a, b in zip(lo, hi)]
    out = []
    for sign in (1, -1):
        res = linprog(sign * B_row, bounds=bounds, method='highs')
        out.append(-sign * math.inf if res.status == 3 else sign * res.fun + fixed)
    return tuple(out)


@pytest.mark.parametrize('seed', range(3))
def test_element_ranges_match_linear_programs(seed):
    rng = np.random.default_rng(seed)
    grasp = random_grasp(rng, 4, models=MODELS, bounds=500.0, passive=(2,))
    B = mapping(grasp)
    n_k = B.shape[1]
    fixed = symmetric_to_elements(fixed_part(grasp))
    ranges = element_ranges(grasp)
    for i, e in enumerate(element_names('spatial')):
        expected = brute_force_range(B[i], np.zeros(n_k), np.full(n_k, 500.0), fixed[i])
        assert ranges[e] == pytest.approx(expected, rel=1e-9, abs=1e-9), e
    # no box corner goes beyond the ranges
    corners = rng.integers(0, 2, size=(200, n_k)) * 500.0
    values = corners @ B.T + fixed
    lows = np.array([ranges[e][0] for e in element_names('spatial')])
    highs = np.array([ranges[e][1] for e in element_names('spatial')])
    assert (values >= lows - 1e-9).all() and (values <= highs + 1e-9).all()
    # with x_x held, the range of y_y is that of the LP with the equality
    hold_value = 0.5 * (ranges['x_x'][0] + ranges['x_x'][1])
    held = element_ranges(grasp, hold={'x_x': hold_value}, elements=['y_y'])
    i_x, i_y = 0, element_names('spatial').index('y_y')
    bounds = [(0.0, 500.0)] * n_k
    lp = [linprog(s * B[i_y], A_eq=B[[i_x]], b_eq=[hold_value - fixed[i_x]], bounds=bounds,
                  method='highs') for s in (1, -1)]
    assert held['y_y'] == pytest.approx((lp[0].fun + fixed[i_y], -lp[1].fun + fixed[i_y]),
                                        rel=1e-7)


def test_unbounded_ranges_are_infinite():
    grasp = aligned_grasp(ABOVE)
    ranges = element_ranges(grasp)
    assert ranges['x_x'] == (0.0, math.inf)
    assert ranges['x_ry'][0] == 0.0 and ranges['x_ry'][1] == math.inf
    assert ranges['x_y'] == (0.0, 0.0)  # aligned frames never couple x and y


def planar_lp_feasible(grasp, K):
    """Decide K_oo = B k, k >= 0 for a planar grasp by an equality LP (independent)."""
    G = grasp_map(grasp)
    B = np.array([[g[i] * g[j] for g in G] for i in range(3) for j in range(i, 3)])
    res = linprog(np.zeros(B.shape[1]), A_eq=B, b_eq=symmetric_to_elements(K),
                  bounds=[(0, None)] * B.shape[1], method='highs')
    return res.status == 0


def test_scan_centers_refuses_positions_of_the_wrong_width():
    """Width 4 gave numpy's broadcast error; width 2 in a spatial grasp planned about z = 0."""
    rng = np.random.default_rng(3)
    grasp = random_grasp(rng, 3)
    for width in (2, 4):
        with pytest.raises(ShapeError, match=r'^positions: expected \(n_candidates, 3\)'):
            scan_centers(grasp, np.zeros((1, width)))
    with pytest.raises(ShapeError, match='^positions: '):
        scan_centers(grasp, np.zeros((1, 1, 3)))
    planar = Grasp('planar', planar_pose([0.0, 0.0], 0.0),
                   tuple(Contact(f'f{i}', planar_pose(p, 0.0))
                         for i, p in enumerate([(0.1, 0.05), (-0.1, 0.05), (0.0, -0.05)])))
    with pytest.raises(ShapeError, match=r'^positions: expected \(n_candidates, 2\) or '
                                         r'\(n_candidates, 3\)'):
        scan_centers(planar, np.zeros((1, 4)), np.eye(3))
    # a planar grasp takes rows of 3 too (Pose.position: its contacts' points, its centre),
    # the same plans as their x, y
    points = [c.pose.position for c in planar.contacts] + [planar.center.position]
    three, two = (scan_centers(planar, P, np.eye(3)) for P in (points, np.array(points)[:, :2]))
    assert [c.feasible for c in three] == [c.feasible for c in two]
    assert len(scan_centers(grasp, np.zeros(3), np.eye(6))) == 1  # one centre, as before
    assert scan_centers(grasp, [], np.eye(6)) == []  # no candidate


def test_call_bounds_that_are_not_numbers_are_refused_by_name():
    """api.plan(g, lower='a') gave numpy's bare ValueError (could not convert string)."""
    grasp = random_grasp(np.random.default_rng(4), 3)
    for field in ('lower', 'upper'):
        with pytest.raises(InputError, match=f'^{field}: holds a value that is not a number'):
            plan(grasp, np.eye(6), **{field: 'a'})
    K = np.eye(6) * 100.0
    assert_allclose(plan(grasp, K, lower=[0.0] * 9).spring_vector,
                    plan_grasp(grasp, K, lower=[0.0] * 9).spring_vector, rtol=0, atol=0)


def test_scan_centers_finds_the_plannable_centres():
    # three planar point contacts; about O_0 = (0, 0) the contacts lie on both sides in x and
    # y, so x_phi and y_phi are free and a diagonal K_o is plannable; about O_1 = (0, 0.2)
    # every contact lies below, x_phi (= -sum k_x r_y) can only be positive and the diagonal
    # target is not plannable (the paper's O_0 versus O_1)
    contacts = tuple(Contact(f'f{i}', planar_pose(p, 0.0))
                     for i, p in enumerate([(0.1, 0.05), (-0.1, 0.05), (0.0, -0.05)]))
    grasp = Grasp('planar', planar_pose([0.0, 0.0], 0.0), contacts)
    K = np.diag([1000.0, 1000.0, 5.0])
    line = np.column_stack([np.zeros(9), np.linspace(-0.2, 0.2, 9)])
    scan = scan_centers(grasp, line, K)
    assert len(scan) == 9
    for cand, p in zip(scan, line):
        assert_allclose(cand.position, p)
        lp = planar_lp_feasible(grasp.with_center(planar_pose(p, 0.0)), K)
        assert cand.feasible == lp, p
    by_y = {round(float(c.position[1]), 3): c for c in scan}
    assert by_y[0.0].feasible
    assert not by_y[0.2].feasible
    assert by_y[0.2].classification['x_phi'] == 'positive'
    assert 'x_phi' in [c.element for c in by_y[0.2].culprits]


def test_solve_springs_prefers_the_most_even_springs():
    # two identical columns: any split of the sum is optimal; the even split is chosen
    A = np.array([[1.0, 1.0], [0.0, 0.0]])
    k = solve_springs(A, np.array([2.0, 0.0]), np.zeros(2), np.full(2, np.inf))
    assert_allclose(k, [1.0, 1.0], rtol=1e-6)


def test_plan_rejects_bad_inputs():
    grasp = aligned_grasp(ABOVE)
    with pytest.raises(ValueError, match='desired_stiffness'):
        plan_grasp(grasp)
    asym = np.eye(6)
    asym[0, 1] = 1.0
    with pytest.raises(ValueError, match='not symmetric'):
        plan_grasp(grasp, asym)
    with pytest.raises(ValueError, match='weights must be >= 0; x_x is -1'):
        plan_grasp(grasp, np.eye(6), -np.ones((6, 6)))
    W = np.ones((6, 6))
    W[5, 2] = W[2, 5] = -0.5
    with pytest.raises(ValueError, match='weights must be >= 0; z_rz is -0.5'):
        plan_grasp(grasp, np.eye(6), W)
    with pytest.raises(ValueError, match=r'expected \(6, 6\)'):
        plan_grasp(grasp, np.eye(3))


def test_plan_with_a_given_analysis_and_unit_weights_agree():
    rng = np.random.default_rng(11)
    grasp = random_grasp(rng, 5, models=MODELS)
    B = mapping(grasp)
    K = elements_to_symmetric(B @ rng.uniform(0, 1000, B.shape[1]), 6)
    a = plan_grasp(grasp, K)
    b = plan_grasp(grasp, K, np.ones((6, 6)), analysis=analyze_grasp(grasp))
    c = plan_grasp(grasp, K, np.full((6, 6), 2.0))
    for other in (b, c):
        assert other.feasible
        assert_allclose(other.achieved_stiffness, a.achieved_stiffness, rtol=1e-9,
                        atol=1e-9 * np.abs(K).max())
    assert a.rank == b.rank == c.rank


def test_ranges_of_elements_forced_zero_by_rounding():
    # a contact frame turned by pi about x leaves +-1e-17 (cos(pi) rounding) in rows that are
    # structurally zero; their range must still be (0, 0), not (-inf, inf)
    R = rotation_exp([np.pi, 0.0, 0.0])
    grasp = Grasp('spatial', Pose.identity(), tuple(
        Contact(f'f{i}', Pose(np.asarray(p, dtype=float), R), 'frictionless')
        for i, p in enumerate([(0.0, 0.0, 0.05), (0.0, 0.0, -0.05)])))
    an = analyze_grasp(grasp)
    rounding = [e for e, c in an.classification.items()
                if c == 'zero' and np.abs(an.B[element_names('spatial').index(e)]).max() > 0]
    assert rounding, 'the case should hold rounding-level entries'
    ranges = element_ranges(grasp)
    for e, c in an.classification.items():
        if c == 'zero':
            assert ranges[e] == (0.0, 0.0), e


# ---------------------------------------------------------------------------------------------
# regressions of the fuzzing findings (test/test_fuzz_core.py)

def three_fingers(**contact):
    """Return three point contacts on the axes, 5 cm from the centre."""
    points = ([0.05, 0.0, 0.0], [0.0, 0.05, 0.0], [0.0, 0.0, 0.05])
    return Grasp('spatial', Pose.identity(), tuple(
        Contact(f'c{i}', Pose(np.array(p), np.eye(3)), **contact)
        for i, p in enumerate(points)))


K_300 = np.diag([300.0, 300.0, 300.0, 1.0, 1.0, 1.0])


@pytest.mark.parametrize('kwarg', ['lower', 'upper'])
def test_bounds_of_the_wrong_length_raise_shape_error(kwarg):
    from compliance_planner.errors import ShapeError
    with pytest.raises(ShapeError, match=kwarg):
        plan_grasp(three_fingers(), K_300, **{kwarg: np.ones(4)})
    with pytest.raises(ShapeError, match=f'contacts\\[0\\].{kwarg}'):
        plan_grasp(three_fingers(**{kwarg: np.ones(2)}), K_300)
    # a scalar applies to every spring
    result = plan_grasp(three_fingers(), K_300, **{kwarg: 100.0})
    assert result.spring_vector.shape == (9,)


def test_infinite_lower_bound_is_rejected():
    from compliance_planner.errors import InputError
    with pytest.raises(InputError, match='finite min'):
        plan_grasp(three_fingers(), K_300, lower=np.full(9, math.inf))


@pytest.mark.parametrize('space', ['spatial', 'planar'])
def test_grasp_without_contacts_plans_no_springs(space):
    grasp = Grasp(space, Pose.identity(), ())
    n = grasp.dim
    result = plan_grasp(grasp, np.eye(n), with_ranges=True)
    assert result.spring_vector.shape == (0,) and dict(result.springs) == {}
    assert not result.feasible and result.culprits
    assert all(c.classification == 'zero' for c in result.culprits)
    assert_allclose(result.achieved_stiffness, 0.0)
    assert result.rank == 0 and result.requested_rank == 0
    assert plan_grasp(grasp, np.zeros((n, n))).feasible


def test_grasp_with_only_passive_contacts_achieves_the_fixed_part():
    from compliance_planner.stiffness_mapping import passive_stiffness
    grasp = Grasp('spatial', Pose.identity(), (
        Contact('p', Pose(np.array([0.05, 0.0, 0.0]), np.eye(3)), stiffness=np.ones(3)),))
    K_fixed = passive_stiffness(grasp)
    result = plan_grasp(grasp, K_fixed)
    assert result.feasible and result.culprits == ()
    assert_allclose(result.achieved_stiffness, K_fixed)
    assert result.spring_vector.shape == (0,)
    other = plan_grasp(grasp, K_300)
    assert not other.feasible
    assert {c.element for c in other.culprits} >= {'x_x', 'y_y', 'z_z'}
    assert_allclose(other.achieved_stiffness, K_fixed)


@pytest.mark.parametrize('bad, field', [
    ('position_nan', 'contacts[0].position'), ('position_inf', 'contacts[0].position'),
    ('rotation_nan', 'contacts[0].rotation'), ('force_nan', 'contacts[0].force'),
    ('passive_stiffness_nan', 'contacts[0].stiffness'),
    ('passive_position_nan', 'contacts[0].position'),
    ('center_nan', 'compliance_center.position')])
def test_non_finite_grasp_raises_input_error_naming_the_field(bad, field):
    from compliance_planner.errors import InputError
    good = three_fingers()
    c0, center = good.contacts[0], good.center
    nan_position = np.array([math.nan, 0.0, 0.0])
    if bad == 'position_nan':
        c0 = Contact('c0', Pose(nan_position, np.eye(3)))
    elif bad == 'position_inf':
        c0 = Contact('c0', Pose(np.array([math.inf, 0.0, 0.0]), np.eye(3)))
    elif bad == 'rotation_nan':
        c0 = Contact('c0', Pose(c0.pose.position, np.full((3, 3), math.nan)))
    elif bad == 'force_nan':
        c0 = Contact('c0', c0.pose, force=np.array([math.nan, 0.0, 1.0]))
    elif bad == 'passive_stiffness_nan':
        c0 = Contact('c0', c0.pose, stiffness=np.array([math.nan, 1.0, 1.0]))
    elif bad == 'passive_position_nan':
        c0 = Contact('c0', Pose(nan_position, np.eye(3)), stiffness=np.ones(3))
    else:
        center = Pose(nan_position, np.eye(3))
    grasp = Grasp('spatial', center, (c0,) + good.contacts[1:])
    with np.errstate(all='ignore'), pytest.raises(InputError) as info:
        plan_grasp(grasp, K_300)
    assert info.value.field == field
    if field.startswith('contacts'):
        assert "(contact 'c0')" in str(info.value)  # and the contact's name in the reason


@pytest.mark.parametrize('value', [math.inf, -math.inf, math.nan])
def test_non_finite_desired_raises_input_error_without_a_warning(value):
    import warnings
    from compliance_planner.errors import InputError
    K = K_300.copy()
    K[0, 4] = K[4, 0] = value  # symmetric: K - K^T has inf - inf (NaN) where it is inf
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        with pytest.raises(InputError) as info:
            plan_grasp(three_fingers(), K)
    assert 'non-finite' in str(info.value) and '[0, 4]' in str(info.value)


@pytest.mark.parametrize('scale', [1e155, 1e200, 1e300])
@pytest.mark.parametrize('seed', [0, 1])
def test_huge_targets_plan_to_scale_without_a_warning(seed, scale):
    # a library caller with warnings as errors got numpy's overflow warning from the
    # residual norms (v @ v) of targets above about 1e154; the plan itself was right. B is
    # linear and the default bounds [0, inf) are a cone, so the plan of s * K is s times the
    # plan of K: the same springs in units of the scale
    import warnings
    rng = np.random.default_rng(seed)
    grasp = random_grasp(rng, 3)
    A = rng.normal(size=(6, 6))
    K = A @ A.T * 300.0  # a random target, most likely not reachable
    reference = plan_grasp(grasp, K)
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        result = plan_grasp(grasp, K * scale)
    assert result.feasible == reference.feasible
    assert_allclose(np.asarray(result.spring_vector) / scale, reference.spring_vector,
                    rtol=1e-9, atol=1e-9 * np.max(reference.spring_vector))
    assert np.isfinite(result.achieved_stiffness).all()


def test_bvls_fallback_handles_fixed_springs(monkeypatch):
    # daqp failing sends the box problem to scipy's BVLS, which rejects lower == upper
    import daqp
    monkeypatch.setattr(daqp, 'solve', lambda H, f, *args: (np.zeros(len(f)), 0.0, -5, {}))
    rng = np.random.default_rng(3)
    grasp = random_grasp(rng, 4)
    B = mapping(grasp)
    lo, hi = np.zeros(12), np.full(12, 1000.0)
    lo[[1, 5]] = hi[[1, 5]] = [0.0, 200.0]  # two springs fixed by their bounds
    x = np.clip(rng.uniform(0, 1000, 12), lo, hi)
    K = elements_to_symmetric(B @ x, 6)
    result = plan_grasp(grasp, K, lower=lo, upper=hi)
    assert_reproduces(result, K)
    assert result.spring_vector[1] == 0.0 and result.spring_vector[5] == 200.0


def soft_finger_in_a_tiny_grasp():
    """Return the fuzz case: a soft finger 2 um from two contacts at the centre, and bounds."""
    z, eye = np.zeros(3), np.eye(3)
    grasp = Grasp('spatial', Pose.identity(), (
        Contact('c0', Pose(z, eye)), Contact('c1', Pose(z, eye), 'frictionless'),
        Contact('c2', Pose(np.array([0.0, 0.0, 1.953125e-06]), eye), 'soft_finger')))
    lower = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0])
    upper = np.array([math.inf, 1e3, 1001.0, 0.0, 0.0, 1e3, 1001.0, 0.0])
    return grasp, lower, upper


def test_feasibility_tolerance_ignores_a_large_unused_column():
    # the torsion column (1/L^2 = 2.6e11) made the tolerance 1e-8 * ||A||_F * max(k) = 2.6e6:
    # a plan missing y_y by 1381 N/m was feasible. The target is reachable exactly.
    grasp, lower, upper = soft_finger_in_a_tiny_grasp()
    desired = np.zeros((6, 6))
    desired[0, 0], desired[1, 1], desired[2, 2] = 1.53357090e-07, 1.07585351e-06, 2.0
    desired[1, 3] = desired[3, 1] = -1.70618348e-12
    desired[3, 3] = 3.33238961e-18
    result = plan_grasp(grasp, desired, lower=lower, upper=upper)
    assert result.feasible
    assert max(abs(v) for v in result.residual.values()) <= 1e-9 * 2.0
    # and a miss of 1381 N/m in y_y is one: infeasible, y_y named
    far = desired.copy()
    far[1, 1] += 1381.0
    other = plan_grasp(grasp, far, lower=lower, upper=upper)
    assert not other.feasible
    assert other.culprits[0].element == 'y_y'


@pytest.mark.parametrize('delta', [1e-14, -1e-14, 0.0])
def test_culprits_whose_residuals_differ_by_rounding_rank_in_element_order(delta):
    """
    Residuals equal to 1e-9 of the largest rank as equal: in element order, whatever the BLAS.

    Before, a sort on the raw residuals let their last bits decide, and the order of two
    mirrored culprits (y_ry and z_rz, when x_rx is met) changed from one machine to another.
    """
    grasp = _central_frictionless_grasp()
    K = np.diag([500.0, 500.0, 500.0, 4.0, 4.0 * (1 + delta), 4.0 * (1 - delta)])
    result = plan_grasp(grasp, K)
    assert [c.element for c in result.culprits] == ['rx_rx', 'ry_ry', 'rz_rz']
    # a residual larger beyond rounding still ranks first
    K[5, 5] = 4.0 * (1 + 1e-6)
    assert [c.element for c in plan_grasp(grasp, K).culprits] == ['rz_rz', 'rx_rx', 'ry_ry']


@pytest.mark.parametrize('seed', range(10))
def test_springs_at_a_bound_are_exactly_there(seed):
    """
    A spring the exact plan puts at its bound comes out at the bound, not 1e-14 beside it.

    K_o = B k with three of the springs 0 (B from the grasp map, independently): the plan
    reproduces k, and the zero springs are exactly 0.0 (the solvers' rounding left 1e-15 to
    1e-13 of the largest spring there, which differed from one BLAS to another and reached the
    damping through a square root). The other springs keep their values to 1e-9.
    """
    rng = np.random.default_rng(seed)
    grasp = random_grasp(rng, 4)
    B = mapping(grasp)
    k = rng.uniform(50, 500, B.shape[1])
    zero = rng.choice(B.shape[1], 3, replace=False)
    k[zero] = 0.0
    result = plan_grasp(grasp, elements_to_symmetric(B @ k, 6))
    assert result.feasible
    assert np.all(result.spring_vector[zero] == 0.0), result.spring_vector[zero]
    assert_allclose(result.spring_vector, k, rtol=0, atol=1e-9 * k.max())
    # the largest spring capped at its value and 1.5 times the target (daqp's box path): the
    # nearest plan wants it at the cap, and it is exactly there (1e-16 below it before)
    top = int(np.argmax(k))
    upper = np.where(np.arange(k.size) == top, k, np.inf)
    boxed = plan_grasp(grasp, elements_to_symmetric(B @ k, 6) * 1.5, upper=upper)
    assert boxed.spring_vector[top] == k[top]


def test_infeasible_plan_always_names_a_culprit():
    # a residual spread thinly over the forced-zero elements: each below tol, the norm above
    pts = ([0.05, 0.0, 0.0], [-0.025, 0.04, 0.0], [-0.025, -0.04, 0.0])
    grasp = Grasp('spatial', Pose.identity(), tuple(
        Contact(f'c{i}', Pose(np.array(p), np.eye(3))) for i, p in enumerate(pts)))
    an = analyze_grasp(grasp)
    names = element_names('spatial')
    zero = [names.index(e) for e, c in an.classification.items() if c == 'zero']
    reached = an.B @ np.full(9, 1000.0)
    found_spread = False
    for eps in np.geomspace(1e-9, 1e-3, 60):
        b = reached.copy()
        b[zero] = eps
        result = plan_grasp(grasp, elements_to_symmetric(b, 6))
        if result.feasible:
            continue
        assert result.culprits
        assert {c.element for c in result.culprits} <= {names[i] for i in zero}
        found_spread = found_spread or len(result.culprits) > 1
    assert found_spread


def test_tiny_reachable_target_is_polished():
    # springs of 1e-7 N/m: an absolute 1 N/m floor in the polish left the proximal bias
    z, eye = np.zeros(3), np.eye(3)
    grasp = Grasp('spatial', Pose.identity(), (
        Contact('c0', Pose(np.array([0.0, 500.0, 0.0]), eye), 'soft_finger'),
        Contact('c1', Pose(z, eye), 'frictionless', lower=np.zeros(1), upper=np.zeros(1))))
    k = np.array([6.36961687e-07, 2.69786714e-07, 4.09735239e-08, 1.6125e-08, 0.0])
    G = grasp_map(grasp)
    desired = (G.T * k) @ G
    result = plan_grasp(grasp, 0.5 * (desired + desired.T))
    assert result.feasible, [c.reason for c in result.culprits]


@pytest.mark.parametrize('scale', [1e-9, 1e-4, 1e4])
def test_rank_deficient_plan_is_scale_invariant(scale):
    # 10 fingers: proximal + polish; scaling the target scales the springs, whatever the units
    rng = np.random.default_rng(5)
    grasp = random_grasp(rng, 10, models=MODELS)
    B = mapping(grasp)
    x = rng.uniform(0, 1000, B.shape[1])
    x[rng.random(x.size) < 0.3] = 0.0
    K = elements_to_symmetric(B @ x, 6)
    base = plan_grasp(grasp, K)
    scaled = plan_grasp(grasp, K * scale)
    assert base.feasible and scaled.feasible
    assert_allclose(scaled.spring_vector, base.spring_vector * scale, rtol=0,
                    atol=1e-6 * scale * base.spring_vector.max())


@pytest.mark.parametrize('seed', range(24))
def test_rank_deficient_round_trip_with_upper_bounds(seed):
    # springs at their upper bounds: the polish of the proximal solution leaves the box, and
    # the proximal bias (1e-8 relative) used to be returned: reachable, reported infeasible
    rng = np.random.default_rng(seed)
    contacts = []
    for i in range(10):
        model = MODELS[i % 3]
        n = len(spring_axes('spatial', model))
        contacts.append(Contact(
            f'f{i}', Pose(rng.normal(size=3) * 0.05, rotation_exp(rng.normal(size=3))), model,
            upper=rng.choice([300.0, 1000.0, np.inf], n)))
    grasp = Grasp('spatial', Pose.identity(), tuple(contacts))
    B = mapping(grasp)
    hi = np.concatenate([c.upper for c in contacts])
    x = np.minimum(rng.uniform(0, 1000, B.shape[1]), hi)
    x[rng.random(x.size) < 0.2] = 0.0
    K = elements_to_symmetric(B @ x, 6)
    result = plan_grasp(grasp, K)
    assert_reproduces(result, K)
    assert np.all(result.spring_vector <= hi)


def test_tiny_column_with_upper_bounds_is_solved():
    # one soft finger 500 m away: its torsion column is 4e-6 of the others; daqp's absolute
    # tolerances left the torsion at its bound (1.6e-6 relative miss) before column scaling
    grasp = Grasp('spatial', Pose.identity(), (Contact(
        'c0', Pose(np.array([-400.0, -250.0, 150.0]), rotation_exp([0.3, -0.2, 0.5])),
        'soft_finger', lower=np.array([1.0, 50.0, 0.0, 0.0]),
        upper=np.array([1e6, 1050.0, 0.0, 1e6])),))
    k = np.array([9340.0, 849.0, 0.0, 7755.0])
    G = grasp_map(grasp)
    K = (G.T * k) @ G
    result = plan_grasp(grasp, 0.5 * (K + K.T))
    assert result.feasible, [c.reason for c in result.culprits]
    assert_allclose(result.spring_vector, k, rtol=1e-6)


@pytest.mark.parametrize('upper', [[0.0, 0.0, 10.0, 10.0], [10.0] * 4, None])
def test_soft_finger_near_the_centre_with_upper_bounds(upper):
    # r = 1 mm: the torsion column (1/L^2 = 1e6) swamped the normal spring in daqp's normal
    # equations (k_z = 1.7e-6 instead of 1, reported infeasible) before column scaling
    R = np.array([[-1.0, -2.0, 2.0], [2.0, 1.0, 2.0], [-2.0, 2.0, 1.0]]) / 3.0
    grasp = Grasp('spatial', Pose.identity(), (
        Contact('c0', Pose(np.array([0.0, 0.0, 1e-3]), R), 'soft_finger', lower=np.zeros(4),
                upper=None if upper is None else np.array(upper)),))
    G = grasp_map(grasp)
    K = (G.T * np.array([0.0, 0.0, 1.0, 1.0])) @ G
    result = plan_grasp(grasp, 0.5 * (K + K.T))
    assert result.feasible, [c.reason for c in result.culprits]
    assert_allclose(result.spring_vector, [0.0, 0.0, 1.0, 1.0], rtol=0, atol=1e-9)


@pytest.mark.parametrize('scale', [1e155, 1e200, 1e300])
def test_targets_so_large_that_their_squares_overflow_are_not_feasible(scale):
    # found in review: the residual norm and the tolerance both overflowed to inf, and
    # inf <= inf reported an unreachable target as feasible
    rng = np.random.default_rng(5)
    grasp = random_grasp(rng, 4)
    result = plan_grasp(grasp, np.eye(6) * scale)
    assert not result.feasible
    assert result.culprits
    assert np.isfinite(result.spring_vector).all()


def _scaled_plan_cases():
    """Return (grasp, weights or None, target): infeasible, near-feasible and reachable."""
    rng = np.random.default_rng(11)
    grasp = random_grasp(rng, 3)
    G = grasp_map(grasp)
    reachable = (G.T * rng.uniform(10.0, 1000.0, G.shape[0])) @ G
    reachable = 0.5 * (reachable + reachable.T)
    near = reachable.copy()
    near[0, 0] *= 1.0 + 1e-3  # misses by about 2e-4 of the target: infeasible at any scale
    W = rng.choice([0.5, 1.0, 2.0], (6, 6))
    W = np.triu(W) + np.triu(W, 1).T
    infeasible = np.diag([1000.0, 1000.0, 1000.0, 1.0, 1.0, 1.0])
    return [(grasp, w, K) for w in (None, W) for K in (infeasible, near, reachable)]


@pytest.mark.parametrize('c', [1e-200, 1e-100, 4.0, 1e6, 1e200])
@pytest.mark.parametrize('scale', [1e-300, 1e-150, 1.0, 1e150, 1e300])
def test_plans_scale_with_the_target_and_not_with_the_weights(c, scale):
    # found by the long fuzz run and its review: squares of weighted residuals below about
    # 1e-150 underflowed to 0 (feasible with every spring at 0), weights of 1e200 overflowed
    # (not finite), and an absolute tolerance floor of 1e-300 planned a target of 1e-300 that
    # misses by 2e-4 as feasible
    for grasp, W, K in _scaled_plan_cases():
        ref = plan_grasp(grasp, K, W)
        result = plan_grasp(grasp, K * scale, None if W is None else W * c)
        assert result.feasible == ref.feasible
        assert [x.element for x in result.culprits] == [x.element for x in ref.culprits]
        assert_allclose(result.spring_vector / scale, ref.spring_vector, rtol=1e-9,
                        atol=1e-9 * float(np.max(ref.spring_vector)))


@pytest.mark.parametrize('angle', [1e-20, 1e-86, 1e-150])
def test_target_reachable_through_a_column_of_tiny_entries_is_feasible(angle):
    # found in review: a frictionless contact turned by 1e-86 rad reaches y_y with an entry of
    # B of 1e-172; with only y_y weighted that column is the whole problem, and nnls' and
    # daqp's absolute tolerances (and the column norms' squares) left its spring at 0
    grasp = Grasp('planar', planar_pose(np.zeros(2), 0.0), (
        Contact('c0', planar_pose(np.array([1.0, 0.0]), angle), 'frictionless'),))
    G = grasp_map(grasp)
    W = np.zeros((3, 3))
    W[1, 1] = 1.0
    result = plan_grasp(grasp, G.T @ G, W)
    assert result.feasible, [c.reason for c in result.culprits]
    assert_allclose(result.spring_vector, [1.0], rtol=1e-9)


# --- caches of the geometry-only parts (exactly invalidated) ------------------------------


def _clear_plan_caches():
    import compliance_planner.planning as planning
    planning._PREPARED.clear()
    planning._BOX_EXTREMES.clear()


def _same_plan(a, b):
    """Return True when two plans agree bit for bit (springs, achieved, culprits)."""
    return (a.feasible == b.feasible
            and a.spring_vector.tobytes() == b.spring_vector.tobytes()
            and a.achieved_stiffness.tobytes() == b.achieved_stiffness.tobytes()
            and [c.to_dict() for c in a.culprits] == [c.to_dict() for c in b.culprits]
            and (a.requested_rank, a.missing_springs) == (b.requested_rank, b.missing_springs))


@pytest.mark.parametrize('seed', range(6))
def test_cached_plans_equal_plans_computed_afresh(seed):
    """Geometries and bounds that come back (as on a periodic motion) plan as a cold cache."""
    rng = np.random.default_rng(100 + seed)
    grasps = [random_grasp(rng, 4, models=MODELS[:2] if seed % 2 else MODELS[:1])
              for _ in range(3)]
    analyses = [analyze_grasp(g) for g in grasps]
    K = np.diag([300.0, 300.0, 300.0, 3.0, 3.0, 3.0])  # infeasible for four fingers
    uppers = [None, 80.0, 400.0]
    sequence = [(int(rng.integers(3)), uppers[int(rng.integers(3))]) for _ in range(12)]
    for i, upper in sequence:
        n_k = len(analyses[i].columns)
        kwargs = {} if upper is None else {'upper': np.full(n_k, upper),
                                           'lower': np.zeros(n_k)}
        warm = plan_grasp(grasps[i], K, analysis=analyses[i], **kwargs)
        _clear_plan_caches()
        cold = plan_grasp(grasps[i], K, analysis=analyses[i], **kwargs)
        fresh = plan_grasp(grasps[i], K, **kwargs)  # its own analysis: no cache involved
        assert not warm.feasible and warm.culprits
        assert _same_plan(warm, cold)
        assert [c.element for c in warm.culprits] == [c.element for c in fresh.culprits]
        assert_allclose(warm.spring_vector, fresh.spring_vector, rtol=1e-9,
                        atol=1e-9 * max(1.0, float(np.abs(fresh.spring_vector).max())))


def test_cache_follows_an_analysis_changed_in_place():
    """A B written in place (same Analysis object) is planned with its new values."""
    import dataclasses
    rng = np.random.default_rng(7)
    g1, g2 = random_grasp(rng, 4), random_grasp(rng, 4)
    a1, a2 = analyze_grasp(g1), analyze_grasp(g2)
    K = np.diag([300.0, 300.0, 300.0, 3.0, 3.0, 3.0])
    before = plan_grasp(g1, K, analysis=a1)
    an = dataclasses.replace(a1, B=a1.B.copy())
    plan_grasp(g1, K, analysis=an)  # cached under a1's bytes
    an.B[...] = a2.B
    object.__setattr__(an, 'classification', a2.classification)
    object.__setattr__(an, 'row_scale', a2.row_scale)
    changed = plan_grasp(g2, K, analysis=an)
    _clear_plan_caches()
    assert _same_plan(changed, plan_grasp(g2, K, analysis=an))
    assert not _same_plan(changed, before)


@pytest.mark.parametrize('seed', range(4))
def test_box_extremes_cache_equals_the_element_ranges(seed):
    """The cached ranges of the culprits are element_ranges' (uncached), bounds by bounds."""
    import compliance_planner.planning as planning
    rng = np.random.default_rng(200 + seed)
    grasp = random_grasp(rng, 4, models=MODELS)
    an = analyze_grasp(grasp)
    n_k = len(an.columns)
    bounds = [(np.zeros(n_k), np.full(n_k, np.inf)),
              (rng.uniform(0, 50, n_k), rng.uniform(60, 500, n_k)),
              (np.zeros(n_k), np.where(rng.uniform(size=n_k) < 0.5, np.inf, 100.0))]
    for k in [0, 1, 2, 1, 0, 2, 2]:
        lo, hi = bounds[k]
        low, high = planning._box_extremes(an, lo, hi)
        ranges = element_ranges(grasp, analysis=an, lower=lo, upper=hi)
        assert [ranges[e] for e in an.elements] == list(zip(low, high))


def test_reasons_of_an_infeasible_plan_follow_the_bounds_of_each_plan():
    """Same contacts, other bounds: the culprit's reachable range is that of the new bounds."""
    grasp = aligned_grasp(ABOVE)
    an = analyze_grasp(grasp)
    n_k = len(an.columns)
    K = np.diag([3000.0, 600.0, 600.0, 0.0, 0.0, 0.0])
    for upper in (500.0, 200.0, 500.0, 900.0):
        result = plan_grasp(grasp, K, weights=_only([(0, 0)]), analysis=an,
                            lower=np.zeros(n_k), upper=np.full(n_k, upper))
        culprit = {c.element: c for c in result.culprits}['x_x']
        assert culprit.reason == (f'x_x can only reach [0, {3 * upper:g}] within the spring '
                                  'bounds; 3000 was asked')


def test_plan_bounds_follow_the_grasp_and_the_bound_values():
    import compliance_planner.planning as pl
    from compliance_planner.grasp import Contact, Grasp
    from compliance_planner.spatial import Pose
    eye = np.eye(3)
    pts = ([0.05, 0, 0], [-0.05, 0.02, 0], [0, -0.05, 0.01])
    grasp = Grasp('spatial', Pose.identity(), tuple(
        Contact(f'c{i}', Pose(np.array(p, float), eye), 'point_with_friction')
        for i, p in enumerate(pts)))
    n_k = 9
    desired = np.diag([300.0, 300, 300, 1, 1, 1])
    hi_a, hi_b = np.full(n_k, 80.0), np.full(n_k, 40.0)
    k_a = pl.plan_grasp(grasp, desired, upper=hi_a).spring_vector
    k_b = pl.plan_grasp(grasp, desired, upper=hi_b).spring_vector  # new values: new bounds
    assert np.max(k_a) <= 80.0 + 1e-9 and np.max(k_b) <= 40.0 + 1e-9 and np.max(k_a) > 40.0
    hi_b[:] = 80.0  # the same array object, new values
    assert np.max(pl.plan_grasp(grasp, desired, upper=hi_b).spring_vector) > 40.0
    lo, hi = pl._bounds_of_plan(grasp, None, np.full(n_k, 80.0), n_k)
    want_lo, want_hi = pl._bounds(grasp, None, np.full(n_k, 80.0), n_k)
    assert np.array_equal(lo, want_lo) and np.array_equal(hi, want_hi)
    assert not hi.flags.writeable
    other = Grasp('spatial', Pose.identity(), tuple(
        Contact(c.name, c.pose, c.model, upper=np.full(3, 10.0)) for c in grasp.contacts))
    assert np.max(pl._bounds_of_plan(other, None, np.full(n_k, 80.0), n_k)[1]) == 10.0


def test_culprit_reasons_are_written_when_first_read():
    import copy
    import dataclasses
    import pickle

    from compliance_planner.planning import _REASONS, Culprit
    grasp = aligned_grasp(ABOVE)
    K = np.diag([1000.0, 1000.0, 1000.0, 2.0, 2.0, 2.0])
    K[0, 4] = K[4, 0] = -3.0
    text = 'x_ry can only be positive with these contacts; -3 was asked'

    def culprit():
        return {c.element: c for c in plan_grasp(grasp, K).culprits}['x_ry']

    c = culprit()
    assert 'reason' not in vars(c) and c.reason_kind == 'positive'
    assert c.reason == text and vars(c)['reason'] is c.reason  # written once, then kept
    # the same value as a culprit made with that sentence, however it is copied
    made = Culprit(c.element, c.desired, c.achieved, c.classification, text)
    assert made.reason_kind == text  # a culprit made by hand: its kind is its reason
    for other in (culprit(), pickle.loads(pickle.dumps(culprit())), copy.deepcopy(culprit()),
                  dataclasses.replace(culprit()), copy.copy(culprit())):
        assert other == made and hash(other) == hash(made) and repr(other) == repr(made)
        assert other.to_dict() == made.to_dict()
    with pytest.raises(AttributeError):
        c.no_such_field
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.reason = 'another'
    assert len(_REASONS) == 11


def test_reason_kinds_tell_the_sentences_apart_not_their_numbers():
    # a culprit's kind (the node's diagnostics key) must be the same for two culprits of an
    # element exactly when their reasons differ in numbers only: what reason_key (the node's
    # key of any text: the reason without its digits, signs, points and exponents) says of
    # the sentences themselves; random grasps, some with their contacts at the centre (no
    # moment arms: rows forced to zero), passive contacts, bounds, weights and negative targets
    from compliance_planner.node_logic import reason_key
    from compliance_planner.planning import _REASONS
    rng = np.random.default_rng(20261224)
    pairs = set()
    for trial in range(300):
        n = int(rng.integers(1, 5))
        grasp = random_grasp(rng, n, models=tuple(rng.choice(MODELS, size=n)),
                             passive=(0,) if n > 1 and trial % 4 == 1 else (),
                             bounds=float(rng.uniform(100, 2000)) if trial % 2 else None)
        if trial % 3 == 0:
            grasp = Grasp('spatial', grasp.center, tuple(
                c if c.passive else Contact(c.name, Pose(grasp.center.position.copy(),
                                                         c.pose.rotation), c.model,
                                            upper=c.upper)
                for c in grasp.contacts))
        A = rng.normal(size=(6, 6))
        K = A @ A.T * rng.uniform(10, 1000) * (-1.0 if trial % 5 == 4 else 1.0)
        W = None
        if trial % 7 == 3:
            W = (rng.random((6, 6)) < 0.5).astype(float)
            W = np.maximum(W, W.T)
        for c in plan_grasp(grasp, K, W).culprits:
            pairs.add(((c.element, c.reason_kind), (c.element, reason_key(c.reason))))
    kinds = {k for k, _ in pairs}
    texts = {t for _, t in pairs}
    assert len(pairs) == len(kinds) == len(texts)  # one to one
    assert {kind for _, kind in kinds} == set(_REASONS)  # every sentence was met


def test_a_plan_result_owns_read_only_arrays():
    """
    Writing into a result's springs is refused, so its fingertip stiffness cannot change.

    The fingertip stiffness is computed on first access from the buffer that spring_vector
    is: before, zeroing spring_vector gave zero fingertip stiffnesses afterwards.
    """
    from pathlib import Path
    import compliance_planner as cp
    grasp = cp.load_grasp(Path(__file__).resolve().parent.parent / 'config' / 'examples'
                          / 'l_peg_3d.yaml')
    result = cp.plan(grasp)
    springs = result.spring_vector.copy()
    for array in (result.spring_vector, result.achieved_stiffness):
        with pytest.raises(ValueError, match='read-only'):
            array[...] = 0.0
    assert_allclose(result.spring_vector, springs)
    K_f = result.fingertip_stiffness['f1']['contact_frame']
    axes = spring_axes(grasp.space, grasp.contacts[0].model)
    assert_allclose(np.diag(K_f), [result.springs[f'f1.{a}'] for a in axes])


def test_the_api_names_a_target_that_is_not_numbers():
    """api.plan and api.forward: InputError naming the argument, not numpy's bare ValueError."""
    from compliance_planner.api import forward, plan
    from compliance_planner.errors import InputError
    grasp = _central_frictionless_grasp()
    with pytest.raises(InputError, match='desired: holds a value that is not a number'):
        plan(grasp, desired=[['a'] * 6] * 6)
    with pytest.raises(InputError, match='weights: holds a value that is not a number'):
        plan(grasp, desired=np.eye(6), weights=[[1.0] * 6] * 5 + [[1.0] * 5])  # ragged
    with pytest.raises(InputError, match='^desired: holds complex numbers$'):
        plan(grasp, desired=np.eye(6) * (1 + 1j))
    with pytest.raises(InputError, match='K_f: holds a value that is not a number'):
        forward(grasp, 'abc')
    # complex K_f, as an array, a list and per-contact blocks: refused, not cast with a warning
    n_s = len(grasp.spring_names())
    for K_f in (np.full(n_s, 100 + 5j), [100 + 5j] * n_s):
        with pytest.raises(InputError, match='^K_f: holds complex numbers$'):
            forward(grasp, K_f)
    blocks = [np.eye(len(spring_axes(grasp.space, c.model))) * (1 + 1j) for c in grasp.contacts]
    with pytest.raises(InputError, match='holds complex numbers$'):
        forward(grasp, blocks)
    with pytest.raises(InputError, match='^K_f: holds a value that is not a number'):
        forward(grasp, [[[1.0, 0.0], [0.0]]] * len(grasp.contacts))  # ragged blocks


@pytest.mark.parametrize('seed', range(6))
def test_classify_rows_is_the_analysis_classification(seed):
    # the public function (docs/paper_cases.md) and the planner's cached classes agree
    rng = np.random.default_rng(seed)
    grasp = random_grasp(rng, int(rng.integers(1, 5)), models=MODELS)
    an = analyze_grasp(grasp)
    classes = classify_rows(an.B * an.row_scale[:, None])
    assert classes == list(an.classification.values())
    # and follow the signs of an independent B's rows
    B = mapping(grasp) * an.row_scale[:, None]
    tol = 1e-9 * np.abs(B).max()
    for row, c in zip(B, classes):
        pos, neg = bool((row > tol).any()), bool((row < -tol).any())
        assert c == {(False, False): 'zero', (True, False): 'positive',
                     (False, True): 'negative', (True, True): 'free'}[(pos, neg)]


@pytest.mark.parametrize('seed', range(6))
def test_an_infeasible_plan_is_solved_once_when_its_springs_are_optimal(seed, monkeypatch):
    # the bug 19 fix solved every infeasible plan of a grasp of rank below its spring count
    # a second time, exactly (2-4x slower; a node plans at up to 1 kHz); far from the target,
    # springs that meet the optimality conditions are kept, and they are the optimum
    import compliance_planner.planning as planning
    rng = np.random.default_rng(100 + seed)
    grasp = random_grasp(rng, 4)
    W = np.zeros((6, 6))
    W[:3, :3] = 1.0  # 6 elements for 12 springs
    upper = rng.uniform(100.0, 2000.0, 12)
    M = rng.normal(size=(6, 6))
    K = M @ M.T * 1e4
    exact = []
    box_lsq = planning._box_lsq

    def counting(A, y, lo, hi, reg):
        exact.append(reg is None)
        return box_lsq(A, y, lo, hi, reg)
    monkeypatch.setattr(planning, '_box_lsq', counting)
    result = plan_grasp(grasp, K, W, upper=upper)
    assert not result.feasible and not any(exact)
    # the bounded least-squares optimum of the same problem, by scipy's BVLS
    from scipy.optimize import lsq_linear
    an = analyze_grasp(grasp)
    rows = symmetric_to_elements(W) > 0
    A = (an.B * an.row_scale[:, None])[rows]
    y = (symmetric_to_elements(K) * an.row_scale)[rows]
    best = lsq_linear(A, y, bounds=(np.zeros(12), upper), method='bvls', tol=1e-14)
    r_plan = np.linalg.norm(A @ result.spring_vector - y)
    assert r_plan <= np.linalg.norm(A @ best.x - y) * (1 + 1e-9) + 1e-12 * np.linalg.norm(y)


@pytest.mark.parametrize('s, t', [(1e-10, 1e-4), (1e-10, 1.5e-5), (1e-13, 1e-4)])
@pytest.mark.parametrize('bounded', [False, True])
def test_a_target_reached_only_by_cancelling_springs_is_not_kept_short(s, t, bounded):
    # the review of the optimality gate: a direction A barely sees (a singular value of s)
    # is reached only by large springs that cancel; the gradient along it is s |r|, under
    # the gate's tolerance, and the plan was kept 7e-5 short of a target BVLS reaches
    from scipy.optimize import lsq_linear
    A = np.array([[1.0, -1.0, 0.0], [0.0, s, 0.0], [0.0, 0.0, 1.0]])
    y = np.array([1.0, t, 1.0])
    lo, hi = np.zeros(3), np.array([np.inf, np.inf, 5.0 if bounded else np.inf])
    k = solve_springs(A, y, lo, hi)
    best = lsq_linear(A, y, bounds=(lo, hi), method='bvls').x
    assert np.linalg.norm(A @ k - y) <= max(np.linalg.norm(A @ best - y), 1e-9)


def test_the_optimality_gate_measures_a_bound_in_contributions():
    # a spring 1e-13 above its bound with a column of 1e12 contributes 0.1: not on its bound
    import compliance_planner.planning as planning
    A = np.array([[1.0, 0.0], [0.0, 1e12]])
    y = np.array([1.0, -1.0])
    k = np.array([1.0, 1e-13])
    col = np.array([1.0, 1e12])
    assert not planning._clearly_optimal(A, y, np.zeros(2), np.full(2, np.inf), k, col,
                                         float(np.linalg.norm(A @ k - y)))
    k = np.array([1.0, 0.0])  # on it: the optimum
    assert planning._clearly_optimal(A, y, np.zeros(2), np.full(2, np.inf), k, col,
                                     float(np.linalg.norm(A @ k - y)))


def test_classify_rows_of_an_all_zero_matrix_forces_every_element_to_zero():
    # docs/theory.md: an all-zero row forces its element to zero, also when every row is
    assert classify_rows(np.zeros((6, 3))) == ['zero'] * 6
    assert classify_rows(np.array([[0.0, 0.0], [1.0, -1.0], [0.0, 2.0], [-1e-12, -3.0]])) == [
        'zero', 'free', 'positive', 'negative']


def _planar_one_contact(r_y, L=0.04):
    """Return a planar grasp of one contact at (L, r_y) whose springs act along x and y."""
    return Grasp('planar', Pose.identity(),
                 (Contact('f', planar_pose([L, r_y], 0.0), 'point_with_friction'),))


def test_a_small_lever_arm_fixes_the_sign_of_its_coupling_and_no_pattern_is_shared():
    # the x spring (d = (1, 0)) at r = (L, r_y) has g = [1, 0, -r_y], the y spring
    # g = [0, 1, L]: the x_phi row is (-r_y, 0), 1e-7 of the others after scaling by 1/L, far
    # above the classification threshold (1e-9); r_y = 0 makes it a zero row. phi_phi's
    # (r_y^2, L^2) is 1e-14 and 1 after scaling: its x-spring entry counts as zero
    L = 0.04
    expected = {0.0: 'zero', 1e-7 * L: 'negative', -1e-7 * L: 'positive'}
    for r_y in (0.0, 1e-7 * L, 0.0, -1e-7 * L, 1e-7 * L):
        an = analyze_grasp(_planar_one_contact(r_y, L))
        assert an.classification['x_phi'] == expected[r_y], r_y
        assert an.classification['phi_phi'] == 'positive'
        assert an.classification['x_y'] == 'zero'
    # the planner can set that small coupling with its sign: x_x = 100, x_phi = -100 r_y
    r_y = 1e-7 * L
    K = np.array([[100.0, 0.0, -100.0 * r_y], [0.0, 200.0, 200.0 * L],
                  [-100.0 * r_y, 200.0 * L, 100.0 * r_y ** 2 + 200.0 * L ** 2]])
    result = plan_grasp(_planar_one_contact(r_y, L), K)
    assert result.feasible
    assert_allclose(result.spring_vector, [100.0, 200.0], rtol=1e-9)


def test_ranges_follow_the_classification_of_a_small_lever_arm():
    # x_phi's row (-r_y, 0) is 1e-8 of the others after the row scaling (1/L), so x_phi is
    # negative: over springs in [0, inf) its range is (-inf, 0] (docs/theory.md), even though
    # r_y itself (4e-10 m) is below 1e-9 of the unscaled B's largest entry (1)
    L = 0.04
    grasp = _planar_one_contact(1e-8 * L, L)
    an = analyze_grasp(grasp)
    assert an.classification['x_phi'] == 'negative'
    ranges = element_ranges(grasp)
    assert ranges['x_phi'] == (-math.inf, 0.0)
    assert ranges['x_y'] == (0.0, 0.0)
    assert ranges['y_phi'] == (0.0, math.inf)


def _normals_in_the_yz_plane(rng, n):
    """Return a spatial grasp of n frictionless contacts whose normals have no x component."""
    contacts = tuple(
        Contact(f'f{i}', Pose(rng.normal(size=3) * 0.05,
                              rotation_exp([rng.uniform(-3.0, 3.0), 0.0, 0.0])),
                'frictionless') for i in range(n))
    return Grasp('spatial', Pose.identity(), contacts)


@pytest.mark.parametrize('weighted', [False, True])
def test_missing_springs_count_the_trace_identity_only_when_all_three_are_requested(weighted):
    # springs with d_x = 0: every x_* row of B is zero, x_rx among them, while y_ry and z_rz
    # are not (d_y (r x d)_y = -d_y d_z r_x). docs/theory.md: only when x_rx, y_ry and z_rz
    # are all requested is one equation structural; here missing = n_requested - rank
    rng = np.random.default_rng(5)
    grasp = _normals_in_the_yz_plane(rng, 3)
    B = mapping(grasp)
    names = element_names('spatial')
    assert not B[names.index('x_rx')].any()
    assert np.abs(B[names.index('y_ry')]).max() > 1e-6
    L = max(np.linalg.norm(c.pose.position) for c in grasp.contacts)
    s = np.array([L ** -sum(a in ('rx', 'ry', 'rz') for a in e.split('_')) for e in names])
    Bs = B * s[:, None]
    requested = np.abs(Bs).max(axis=1) > 1e-9 * np.abs(Bs).max()
    rank = np.linalg.matrix_rank(Bs[requested], tol=1e-10 * np.linalg.norm(Bs[requested], 2))
    assert rank == 3
    W = np.ones((6, 6))
    if weighted:
        W[0, 0] = 0.0  # (x_x is forced zero anyway: the weighted path, the same request)
    K = np.diag([0.0, 100.0, 100.0, 1.0, 1.0, 1.0])
    for analysis in (None, analyze_grasp(grasp)):  # (a node passes its analysis)
        result = plan_grasp(grasp, K, W, analysis=analysis)
        assert result.requested_rank == rank
        assert result.missing_springs == int(np.count_nonzero(requested)) - rank
        kinds = {c.reason_kind for c in result.culprits}
        assert 'dependent' in kinds and 'dependent_trace' not in kinds


def test_the_rank_counts_singular_values_down_to_1e_10_of_the_largest():
    # two contacts 0.1 um apart and a third: 5 springs, cond(scaled B) about 4e6, beyond the
    # Cholesky certificate (1e6), so the rank comes from the singular values: all five are
    # above the rank threshold of 1e-10 of the largest (docs/theory.md: the numerical rank of
    # the scaled B); the six planar elements then lack one spring
    grasp = Grasp('planar', Pose.identity(), (
        Contact('c0', planar_pose([0.05, 0.0], math.pi), 'point_with_friction'),
        Contact('c1', planar_pose([0.05, 1e-7], math.pi - 0.3), 'point_with_friction'),
        Contact('c2', planar_pose([-0.03, 0.02], 1.0), 'frictionless')))
    an = analyze_grasp(grasp)
    s = np.linalg.svd(an.B * an.row_scale[:, None], compute_uv=False)
    assert 1e-10 < s[-1] / s[0] < 1e-6
    assert an.rank == 5
    G = grasp_map(grasp)
    k = np.array([10.0, 20.0, 30.0, 40.0, 50.0])
    K = G.T @ np.diag(k) @ G
    result = plan_grasp(grasp, 0.5 * (K + K.T))
    assert (result.requested_rank, result.missing_springs) == (5, 1)
    assert_reproduces(result, K)


@pytest.mark.parametrize('space', ['planar', 'spatial'])
def test_rows_are_scaled_by_the_grasp_length_per_rotational_axis(space):
    # docs/theory.md: s_e = L^-(number of rotational axes of e), phi being the planar one;
    # L is the largest contact distance from the centre (here 0.05 m)
    if space == 'planar':
        contacts = (Contact('a', planar_pose([0.05, 0.0], 0.3), 'point_with_friction'),
                    Contact('b', planar_pose([0.0, -0.02], 2.0), 'point_with_friction'))
    else:
        contacts = (Contact('a', Pose(np.array([0.0, 0.03, 0.04]), rotation_exp([0.3, 0.2, 0])),
                            'point_with_friction'),
                    Contact('b', Pose(np.array([0.01, 0.0, 0.0]), np.eye(3)), 'soft_finger'))
    an = analyze_grasp(Grasp(space, Pose.identity(), contacts))
    assert an.length_scale == pytest.approx(0.05, rel=1e-15)
    rotational = {'phi', 'rx', 'ry', 'rz'}
    expected = [0.05 ** -sum(a in rotational for a in e.split('_')) for e in an.elements]
    assert_allclose(an.row_scale, expected, rtol=1e-15)
    if space == 'planar':
        assert_allclose(an.row_scale, [1, 1, 20, 1, 20, 400], rtol=1e-15)


def test_scan_centers_keeps_the_orientation_of_the_compliance_frame():
    # the contacts of the scan above about O_1 = (0, 0.2), with the compliance frame turned
    # by 90 deg: its x axis is the reference y, its y axis the reference -x. So x_phi is the
    # reference y_phi (sum k_y r_x, contacts at x = 0.1, -0.1, 0: free) and y_phi is minus the
    # reference x_phi (-sum k_x r_y, every contact below O_1: positive), i.e. negative
    contacts = tuple(Contact(f'f{i}', planar_pose(p, 0.0))
                     for i, p in enumerate([(0.1, 0.05), (-0.1, 0.05), (0.0, -0.05)]))
    grasp = Grasp('planar', planar_pose([0.0, 0.0], math.pi / 2), contacts)
    K = np.diag([1000.0, 1000.0, 5.0])
    (cand,) = scan_centers(grasp, [[0.0, 0.2]], K)
    assert cand.classification['x_phi'] == 'free'
    assert cand.classification['y_phi'] == 'negative'
    assert not cand.feasible and 'y_phi' in [c.element for c in cand.culprits]


def _near_pair(delta):
    """Return a planar grasp of 5 springs, two contacts delta apart (cond(B) about 40 / delta)."""
    return Grasp('planar', Pose.identity(), (
        Contact('c0', planar_pose([0.05, 0.0], math.pi), 'point_with_friction'),
        Contact('c1', planar_pose([0.05, delta], math.pi - 0.3), 'point_with_friction'),
        Contact('c2', planar_pose([-0.03, 0.02], 1.0), 'frictionless')))


def test_unique_springs_are_recovered_to_the_accuracy_of_the_condition_number():
    # B has full column rank (5 springs, rank 5), so the springs that make a target are
    # unique; at cond(scaled B) about 4e3 (the fast path's normal equations, certified below
    # 1e4) they come back to about cond * eps = 1e-12 of the largest, as a QR solve gives
    # (the module text: cond^2 eps^2 + cond eps after one refinement step; without it,
    # cond^2 eps = 2e-9)
    grasp = _near_pair(1e-4)
    an = analyze_grasp(grasp)
    s = np.linalg.svd(an.B * an.row_scale[:, None], compute_uv=False)
    assert 2e3 < s[0] / s[-1] < 1e4
    G = grasp_map(grasp)
    for seed in range(10):
        k = np.random.default_rng(seed).uniform(1.0, 100.0, 5)
        K = G.T @ np.diag(k) @ G
        result = plan_grasp(grasp, 0.5 * (K + K.T))
        assert result.feasible
        assert_allclose(result.spring_vector, k, rtol=0, atol=2e-11 * k.max())


def test_snapping_leaves_springs_that_the_problem_does_not_see():
    # planning._snap_to_bounds: a spring whose column's squares underflow (entries 1e-170)
    # is left as it is, however near its bound it looks in units of that column; the others
    # within SNAP_RTOL of a bound move there
    from compliance_planner.planning import _snap_to_bounds
    A = np.array([[1.0, 1e-170, 0.0], [0.0, 1e-170, 1.0]])
    k = np.array([3.0, 5.0, 1e-14])
    out = _snap_to_bounds(A, k, np.zeros(3), np.full(3, np.inf))
    assert out.tolist() == [3.0, 5.0, 0.0]


def test_positive_weights_that_are_not_all_one_weigh_the_nearest_plan():
    # one frictionless contact (a spring along x) at r = (L, r_y): its column of B is
    # x_x 1, x_phi -r_y, phi_phi r_y^2 (g = [1, 0, -r_y]). Asking x_x = 100 with x_phi = 0 and
    # phi_phi = 0 conflicts; the nearest plan minimizes sum_e w_e s_e^2 (B_e k - b_e)^2
    # (docs/theory.md, s_e = 1, 1/L, 1/L^2), a least squares in one unknown
    L, r_y = 0.05, 0.03
    grasp = Grasp('planar', Pose.identity(),
                  (Contact('f', planar_pose([0.04, r_y], 0.0), 'frictionless'),))
    K = np.diag([100.0, 0.0, 0.0])
    col = np.array([1.0, -r_y, r_y ** 2])
    s = np.array([1.0, 1.0 / L, 1.0 / L ** 2])
    for w_xphi in (1.0, 5.0):
        W = np.ones((3, 3))
        W[0, 2] = W[2, 0] = w_xphi
        w = np.array([1.0, w_xphi, 1.0])
        expected = np.sum(w * s ** 2 * col * [100.0, 0.0, 0.0]) / np.sum(w * s ** 2 * col ** 2)
        result = plan_grasp(grasp, K, W)
        assert not result.feasible
        assert result.spring_vector[0] == pytest.approx(expected, rel=1e-12), w_xphi


def _seven_fingers_trace_free_target():
    """Return the 7-finger grasp above and a target whose coupling trace is zero."""
    rng = np.random.default_rng(11)
    grasp = random_grasp(rng, 7)
    K = rng.normal(size=(6, 6))
    K = K @ K.T * 100
    trace = K[0, 3] + K[1, 4] + K[2, 5]
    for i in range(3):
        K[i, i + 3] = K[i + 3, i] = K[i, i + 3] - trace / 3
    return grasp, K


@pytest.mark.parametrize('gap, blamed', [(1e-6, False), (3e-5, True), (1e-3, True)])
def test_a_trace_gap_is_named_only_when_it_is_not_negligible_beside_the_miss(gap, blamed):
    # springs capped at 5 miss this target by hundreds of N/m; a coupling trace of 1e-6 of
    # the target's size (above the feasibility tolerance, about 1e-7 of the miss) is not
    # why x_rx, y_ry and z_rz are missed; one of 1e-3 is named (docs/theory.md: a coupling
    # trace that is not zero is never feasible, and the culprit says so)
    grasp, K = _seven_fingers_trace_free_target()
    K[0, 3] = K[3, 0] = K[0, 3] + gap * np.abs(K).max()
    result = plan_grasp(grasp, K, upper=5.0)
    assert not result.feasible
    kinds = {c.element: c.reason_kind for c in result.culprits}
    assert {kinds[e] == 'trace' for e in ('x_rx', 'y_ry', 'z_rz')} == {blamed}, kinds


@pytest.mark.parametrize('rel, feasible', [(1e-10, True), (1e-7, False)])
def test_feasibility_is_a_residual_within_1e_8_of_the_target(rel, feasible):
    # docs/theory.md: feasible when the weighted scaled residual is below 1e-8 of the
    # target's size. One contact at (L, 0) with springs along x and y: x_y is forced to zero;
    # asking it at rel times the target's scaled norm leaves exactly that residual
    L = 0.04
    grasp = _planar_one_contact(0.0, L)
    K = np.array([[100.0, 0.0, 0.0], [0.0, 200.0, 200.0 * L], [0.0, 200.0 * L, 200.0 * L ** 2]])
    s = np.array([1.0, 1.0, 1.0 / L, 1.0, 1.0 / L, 1.0 / L ** 2])
    size = np.linalg.norm(s * symmetric_to_elements(K))
    K[0, 1] = K[1, 0] = rel * size
    result = plan_grasp(grasp, K)
    assert result.feasible == feasible
    assert_allclose(result.spring_vector, [100.0, 200.0], rtol=1e-12)
    if not feasible:
        assert [c.element for c in result.culprits] == ['x_y']
        assert result.culprits[0].reason_kind == 'zero'


@pytest.mark.parametrize('angle', [0.0, 0.1, -0.2])
def test_an_off_diagonal_asked_alone_is_met_to_the_rounding_of_the_springs(angle):
    # only x_phi is weighted (every diagonal don't-care), asked 0, with both springs at least
    # 1e3: x_phi = -a k_a + b k_b (g_x g_phi of a spring along +-x at (0.04, a), (-0.03, -b))
    # is met exactly by k_b = 1e3, k_a = 1e3 b / a (equal contributions, the most even), and
    # B k leaves a rounding of the springs' contributions (1e-15 of 30 N/rad): feasible
    # (docs/theory.md; the module text: with weights, the size includes |A| K_ff)
    a, b = 0.013, 0.029
    grasp = Grasp('planar', Pose.identity(), (
        Contact('a', planar_pose([0.04, a], angle), 'frictionless', lower=[1e3]),
        Contact('b', planar_pose([-0.03, -b], math.pi + angle), 'frictionless', lower=[1e3])))
    W = np.zeros((3, 3))
    W[0, 2] = W[2, 0] = 1.0
    result = plan_grasp(grasp, np.zeros((3, 3)), W)
    assert result.feasible, [c.reason for c in result.culprits]
    assert abs(result.achieved_stiffness[0, 2]) < 1e-12 * 1e3 * b
    if angle == 0.0:
        assert_allclose(result.spring_vector, [1e3 * b / a, 1e3], rtol=1e-12)


@pytest.mark.parametrize('sign', [1.0, -1.0])
def test_a_sign_fixed_element_below_its_fixed_part_names_the_fixed_part(sign):
    # planned contact at (0.04, -0.01 sign), passive one at (-0.03, -0.02 sign) with springs
    # of 100 along x and y: x_phi = -r_y k_x, so x_phi is positive (sign 1) or negative (-1)
    # and the passive springs fix 0.02 * 100 = 2 of it (times sign). Asking 1 (times sign),
    # the element's sign but short of the fixed part, is "can only be at least 2" (at most -2)
    grasp = Grasp('planar', Pose.identity(), (
        Contact('a', planar_pose([0.04, -0.01 * sign], 0.0), 'point_with_friction'),
        Contact('p', planar_pose([-0.03, -0.02 * sign], 0.0), 'point_with_friction',
                stiffness=np.array([100.0, 100.0]))))
    K = np.diag([300.0, 300.0, 1.0])
    K[0, 2] = K[2, 0] = sign
    result = plan_grasp(grasp, K)
    assert result.classification['x_phi'] == ('positive' if sign > 0 else 'negative')
    assert result.fixed_stiffness[0, 2] == pytest.approx(2.0 * sign, rel=1e-12)
    (culprit,) = [c for c in result.culprits if c.element == 'x_phi']
    bound = 'at least 2' if sign > 0 else 'at most -2'
    assert culprit.reason == (f'x_phi can only be {bound} with these contacts; '
                              f'{sign:.6g} was asked')


def test_missing_springs_with_the_trace_identity_say_so():
    # three random point contacts: 9 springs of rank 9 for 21 requested elements, all three
    # trace rows among them, so 20 independent springs are needed (one equation structural)
    # and 11 are missing (docs/theory.md)
    rng = np.random.default_rng(2)
    grasp = random_grasp(rng, 3)
    K = rng.normal(size=(6, 6))
    K = K @ K.T * 100
    result = plan_grasp(grasp, K)
    assert (result.requested_rank, result.missing_springs) == (9, 11)
    dependent = [c for c in result.culprits if c.reason_kind.startswith('dependent')]
    assert dependent and {c.reason_kind for c in dependent} == {'dependent_trace'}
    assert ('21 requested elements need 20 independent springs (x_rx + y_ry + z_rz = 0 holds '
            'for any springs), these contacts give 9 (11 missing)') in dependent[0].reason


def test_coincident_contacts_share_the_springs_evenly_when_many_elements_are_asked():
    # two identical contacts at (0.04, 0.01): B's columns come in equal pairs (rank 2 of 4
    # springs) while five elements are requested; any split of each pair is optimal and the
    # most even one (docs/theory.md) halves it
    pose = planar_pose([0.04, 0.01], 0.0)
    grasp = Grasp('planar', Pose.identity(), (Contact('a', pose), Contact('b', pose)))
    G = grasp_map(grasp)
    K = G.T @ np.diag([100.0, 200.0, 100.0, 200.0]) @ G
    result = plan_grasp(grasp, 0.5 * (K + K.T))
    assert result.requested_rank == 2
    assert_reproduces(result, K)
    assert_allclose(result.spring_vector, [100.0, 200.0, 100.0, 200.0], rtol=1e-6)


def test_a_forced_zero_element_asked_zero_names_its_fixed_part():
    # planned springs along x and y at (0.04, 0): x_y's row is zero. A passive contact whose
    # springs 100 and 50 are turned by 0.3 rad fixes x_y = (100 - 50) cos 0.3 sin 0.3
    # (sum k d_x d_y); asking 0 there is "fixed at ... by the passive contacts"
    fixed = 50.0 * math.cos(0.3) * math.sin(0.3)
    grasp = Grasp('planar', Pose.identity(), (
        Contact('a', planar_pose([0.04, 0.0], 0.0), 'point_with_friction'),
        Contact('p', planar_pose([-0.03, 0.0], 0.3), 'point_with_friction',
                stiffness=np.array([100.0, 50.0]))))
    result = plan_grasp(grasp, np.diag([300.0, 300.0, 1.0]))
    assert result.classification['x_y'] == 'zero'
    assert result.fixed_stiffness[0, 1] == pytest.approx(fixed, rel=1e-12)
    (culprit,) = [c for c in result.culprits if c.element == 'x_y']
    assert culprit.reason == (f'x_y is fixed at {fixed:.6g} by the passive contacts and '
                              'preloads; 0 was asked')


def test_ranges_with_held_elements_are_infinite_where_unbounded_and_nan_where_infeasible():
    # springs along x and y at (0.04, 0): x_x = k_x, y_y = k_y, y_phi = 0.04 k_y. Holding
    # x_x = 100 leaves k_y free in [0, inf): y_y in [0, inf), y_phi in [0, inf); holding
    # x_x = -1 is infeasible: nan (element_ranges' docstring)
    grasp = _planar_one_contact(0.0)
    ranges = element_ranges(grasp, hold={'x_x': 100.0}, elements=['y_y', 'y_phi', 'x_x'])
    assert ranges['x_x'] == (100.0, 100.0)
    for e in ('y_y', 'y_phi'):
        assert ranges[e][0] == pytest.approx(0.0, abs=1e-9) and ranges[e][1] == math.inf, e
    bad = element_ranges(grasp, hold={'x_x': -1.0}, elements=['y_y'])
    assert all(math.isnan(v) for v in bad['y_y'])


# ---------------------------------------------------------------------------------------------
# the solver's guards, each by a direct case (the fuzz suite found them, minutes in)

def test_lower_bounds_of_the_call_and_of_the_contacts_combine_by_their_maximum():
    """
    plan_grasp's ``lower`` is combined with each contact's own: the larger of the two holds.

    Three point contacts on the axes, frames aligned: every row of B is one-signed, so each
    element's size grows with every spring and a zero target is nearest with every spring at
    its lower bound. The same grasp object plans with the call's bounds of each call.
    """
    grasp = three_fingers(lower=np.full(3, 100.0))
    zero = np.zeros((6, 6))
    for lower, expected in ((10.0, 100.0), (200.0, 200.0), (None, 100.0),
                            (np.array([0.0] * 8 + [300.0]), [100.0] * 8 + [300.0])):
        result = plan_grasp(grasp, zero, lower=lower)
        assert not result.feasible
        assert_allclose(result.spring_vector, np.broadcast_to(expected, (9,)), rtol=1e-9)


def test_nnls_shifts_by_the_lower_bounds():
    """
    No upper bounds (NNLS on k - lower): min ||k - y|| s.t. k >= lower is max(y, lower).

    A = I separates the springs: y = (3, 1) with lower bounds 2 gives (3, 2).
    """
    k = solve_springs(np.eye(2), np.array([3.0, 1.0]), np.full(2, 2.0), np.full(2, np.inf),
                      full_column_rank=True)
    assert_allclose(k, [3.0, 2.0], rtol=1e-12)


def test_box_solver_scales_the_lower_bounds_with_the_columns():
    """
    Upper bounds (daqp in units of each column's norm): the lower bounds scale like the springs.

    A = diag(2, 0.5) separates the springs, k_i = clip(y_i / a_i, lower, upper): y = (6, 0.5)
    in [2, 10] gives (3, 2).
    """
    k = solve_springs(np.diag([2.0, 0.5]), np.array([6.0, 0.5]), np.full(2, 2.0),
                      np.full(2, 10.0), full_column_rank=True)
    assert_allclose(k, [3.0, 2.0], rtol=1e-12)


@pytest.mark.parametrize('scale', [1.0, 1e-9])
def test_box_solver_reaches_a_tiny_reachable_target(scale):
    """
    A target 1e-9 of the matrix's units, reachable within the box, is reached (to 1e-8).

    y = A k* with k* inside [0, 10]: the bounded least-squares residual is 0, and the plan
    must be feasible however small y is (the solvers' tolerances are absolute).
    """
    rng = np.random.default_rng(5)
    A = rng.normal(size=(3, 5))
    y = A @ rng.uniform(0.0, 1.0, 5) * scale
    k = solve_springs(A, y, np.zeros(5), np.full(5, 10.0))
    assert np.all(k >= 0.0) and np.all(k <= 10.0)
    assert np.linalg.norm(A @ k - y) <= 1e-8 * np.linalg.norm(y)


def test_box_solver_reaches_a_target_of_two_nearly_coincident_springs():
    """
    Two columns 1e-6 apart (cond about 1e6) and a spring at its bound: the target is reached.

    y = A k* with k* in [0, 10] and k*_3 = 0 at its lower bound: the residual must be within
    the feasibility tolerance, 1e-8 of y. The normal equations alone (cond^2 eps) miss it by
    about 1e-7; one refinement step and the solve on A itself (BVLS) do not.
    """
    rng = np.random.default_rng(5)
    A = rng.normal(size=(6, 4))
    A[:, 1] = A[:, 0] + 1e-6 * rng.normal(size=6)
    k_star = rng.uniform(0.0, 1.0, 4)
    k_star[3] = 0.0
    y = A @ k_star
    assert np.linalg.cond(A) > 1e5
    k = solve_springs(A, y, np.zeros(4), np.full(4, 10.0), full_column_rank=True)
    assert np.all(k >= 0.0) and np.all(k <= 10.0)
    assert np.linalg.norm(A @ k - y) <= 1e-8 * np.linalg.norm(y)
