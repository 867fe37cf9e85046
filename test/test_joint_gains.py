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
joint_gains (numpy only): K_theta = J^T K_f J, force term, limits, diagonal gains.

Jacobians come from a small analytic spatial finger (yaw, then pitch joints) whose forward
kinematics is written out here; J and H are checked against finite differences of it.
"""

from compliance_planner.errors import InputError, ShapeError
from compliance_planner.joint_gains import (
    controlled_directions, diagonal_approximation, finger_gains, fingertip_stiffness_base,
    fingertip_stiffness_from_joint, force_stiffness, joint_stiffness, null_space_basis,
    null_space_term, rigid_directions, spring_directions, spring_upper_bounds,
)
from compliance_planner.spatial import rotation_exp
import numpy as np
from numpy.testing import assert_allclose
import pytest

LINKS = (0.05, 0.04, 0.03)  # m


def _rot_y(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def fk(theta, links=LINKS):
    """Return the tip position of a finger: yaw about z, then pitch joints about y."""
    R = _rot_z(theta[0])
    p = np.zeros(3)
    for a, length in zip(theta[1:], links):
        R = R @ _rot_y(a)
        p = p + R @ np.array([0.0, 0.0, length])
    return p


def fd_jacobian(theta, h=1e-6, links=LINKS):
    """Return the Jacobian of fk by central differences."""
    cols = []
    for i in range(len(theta)):
        e = np.zeros(len(theta))
        e[i] = h
        cols.append((fk(theta + e, links) - fk(theta - e, links)) / (2 * h))
    return np.array(cols).T


def analytic_jacobian(theta, links=LINKS):
    """Return J and H of the finger by the revolute-chain formulas (z_i x (p - o_i))."""
    n = len(theta)
    axes, origins = [], []
    R = _rot_z(theta[0])
    axes.append(np.array([0.0, 0.0, 1.0]))
    origins.append(np.zeros(3))
    p = np.zeros(3)
    for k, (a, length) in enumerate(zip(theta[1:], links)):
        R = R @ _rot_y(a)
        axes.append(R[:, 1].copy())
        origins.append(p.copy())
        p = p + R @ np.array([0.0, 0.0, length])
    J = np.array([np.cross(axes[j], p - origins[j]) for j in range(n)]).T
    H = np.zeros((3, n, n))
    for j in range(n):
        for i in range(n):
            if i <= j:  # joint i moves axis j, origin j and p rigidly
                H[:, j, i] = np.cross(axes[i], J[:, j])
            else:  # joint i moves only p
                H[:, j, i] = np.cross(axes[j], np.cross(axes[i], p - origins[i]))
    return J, H


def random_rotation(rng):
    """Return a random rotation matrix."""
    return rotation_exp(rng.normal(size=3) * 2.0)


THETA3 = np.array([0.2, 0.5, 0.7])          # yaw + 2 pitch: non-redundant, spatial
THETA4 = np.array([0.1, 0.6, 0.5, 0.4])     # yaw + 3 pitch: redundant (Allegro-like)


def test_analytic_jacobian_matches_finite_differences():
    for theta in (THETA3, THETA4):
        J, _ = analytic_jacobian(theta)
        assert_allclose(J, fd_jacobian(theta), atol=1e-9)


def test_fingertip_stiffness_rotation(rng):
    # R diag(k) R^T: each contact axis (column of R) is an eigenvector with its spring
    k = np.array([100.0, 200.0, 400.0])
    R = random_rotation(rng)
    K = fingertip_stiffness_base(k, R)
    for a in range(3):
        assert_allclose(K @ R[:, a], k[a] * R[:, a], atol=1e-9)
    # a contact frame turned 90 deg about z swaps the x and y springs in the base frame
    K90 = fingertip_stiffness_base(k, _rot_z(np.pi / 2))
    assert_allclose(np.diag(K90), [200.0, 100.0, 400.0], atol=1e-9)
    # frictionless: only the normal (z) spring
    Kn = fingertip_stiffness_base([300.0], R, ('z',))
    assert_allclose(Kn, 300.0 * np.outer(R[:, 2], R[:, 2]), atol=1e-9)
    # soft finger: the torsion spring does not enter the translational 3x3
    Ks = fingertip_stiffness_base([100.0, 200.0, 400.0, 7.0], R, ('x', 'y', 'z', 'tz'))
    assert_allclose(Ks, K, atol=1e-9)


def test_joint_stiffness_symmetric_psd(rng):
    for _ in range(50):
        J = rng.normal(size=(3, int(rng.integers(1, 6)))) * 0.05
        K_f = fingertip_stiffness_base(rng.uniform(0.0, 1000.0, 3), random_rotation(rng))
        K = joint_stiffness(J, K_f)
        assert_allclose(K, K.T, atol=1e-12)
        assert np.min(np.linalg.eigvalsh(K)) >= -1e-9 * max(1.0, np.max(np.abs(K)))


def test_non_redundant_finger_recovers_fingertip_stiffness(rng):
    J, _ = analytic_jacobian(THETA3)
    K_f = fingertip_stiffness_base([150.0, 300.0, 600.0], random_rotation(rng))
    K = joint_stiffness(J, K_f)
    J_inv = np.linalg.inv(J)
    assert_allclose(J_inv.T @ K @ J_inv, K_f, rtol=1e-9, atol=1e-7)
    assert_allclose(fingertip_stiffness_from_joint(J, K), K_f, rtol=1e-7, atol=1e-6)


def test_force_term_matches_finite_differences_of_joint_torque():
    # K_force = -d(J(theta)^T f)/dtheta, independently by differences of the FD Jacobian
    f = np.array([0.3, -1.2, 2.0])
    for theta in (THETA3, THETA4):
        _, H = analytic_jacobian(theta)
        K = force_stiffness(H, f)
        h = 1e-5
        fd = np.zeros_like(K)
        for i in range(len(theta)):
            e = np.zeros(len(theta))
            e[i] = h
            tau_p = analytic_jacobian(theta + e)[0].T @ f
            tau_m = analytic_jacobian(theta - e)[0].T @ f
            fd[:, i] = (tau_p - tau_m) / (2 * h)
        assert_allclose(K, -fd, atol=1e-8)
        assert np.max(np.abs(K)) > 1e-3  # not trivially zero


def test_exact_diagonal_gains_give_k_f_back_at_the_fingertip_with_a_force():
    """
    When J^T K_f J + K_force is diagonal, the diagonal gains give K_f back (eq. 7).

    K_f is built from a diagonal D0 as ``J^-T (D0 - K_force) J^-1``; the fingertip stiffness
    of the diagonal gains, with the force term taken out as it was put in, must be K_f and
    the reported error zero.
    """
    J, H = analytic_jacobian(THETA3)
    f = np.array([0.3, -1.2, 2.0])
    K_force = force_stiffness(H, f)
    assert_allclose(K_force, K_force.T, atol=1e-12)  # a Hessian of f . x(theta)
    assert np.max(np.abs(K_force)) > 1e-3
    D0 = np.diag([0.6, 0.4, 0.3]) + np.abs(K_force).sum() * np.eye(3)  # D0 - K_force > 0
    J_inv = np.linalg.inv(J)
    K_f = J_inv.T @ (D0 - 0.5 * (K_force + K_force.T)) @ J_inv
    K_f = 0.5 * (K_f + K_f.T)
    g = finger_gains(finger='f', joints=('a', 'b', 'c'), J=J, K_f=K_f, directions=np.eye(3),
                     H=H, force_base=f)
    assert_allclose(g.joint_stiffness, D0, atol=1e-9 * np.abs(D0).max())
    assert_allclose(g.joint_stiffness_diagonal, np.diag(D0), rtol=1e-9)
    assert_allclose(g.fingertip_stiffness_from_diagonal, K_f, atol=1e-7 * np.abs(K_f).max())
    assert g.fingertip_stiffness_error < 1e-7


def _pinned_tip_force(theta0, K_theta, f, dx):
    """
    Return the force on the object of a finger whose tip is held at fk(theta0) + dx.

    The joint controller holds ``tau = J(theta0)^T f - K_theta (theta - theta0)``; the
    finger is in static balance, ``tau = J(theta)^T F``, F the force it applies on the object.
    theta is found by Newton's method on the forward kinematics (3 joints: J is square).
    """
    target = fk(theta0) + dx
    theta = theta0.copy()
    for _ in range(50):
        step = np.linalg.solve(fd_jacobian(theta, h=1e-7), target - fk(theta))
        theta = theta + step
        if np.max(np.abs(step)) < 1e-15:
            break
    tau = analytic_jacobian(theta0)[0].T @ f - K_theta @ (theta - theta0)
    return np.linalg.solve(analytic_jacobian(theta)[0].T, tau)


@pytest.mark.parametrize('f', [(0.0, 0.0, 3.0), (1.5, -2.0, 0.5)])
def test_gains_with_a_force_keep_the_fingertip_stiffness_in_static_balance(rng, f):
    # The physics, not the formula: hold the tip a little off and read the force on the
    # object; -dF/dx must be K_f. With the force term's sign flipped it is off by 2 K_force.
    f = np.array(f)
    J, H = analytic_jacobian(THETA3)
    K_f = fingertip_stiffness_base([150.0, 300.0, 600.0], random_rotation(rng))
    gains = finger_gains(finger='f', joints=('j0', 'j1', 'j2'), J=J, K_f=K_f,
                         directions=spring_directions(np.eye(3)), H=H, force_base=f)
    J_inv = np.linalg.inv(J)  # the force term matters here: it is worth > 10 N/m at the tip
    assert np.max(np.abs(J_inv.T @ gains.force_stiffness @ J_inv)) > 10.0
    d = 1e-5
    K_eff = np.column_stack([
        -(_pinned_tip_force(THETA3, gains.joint_stiffness, f, d * e)
          - _pinned_tip_force(THETA3, gains.joint_stiffness, f, -d * e)) / (2 * d)
        for e in np.eye(3)])
    assert_allclose(_pinned_tip_force(THETA3, gains.joint_stiffness, f, np.zeros(3)), f,
                    atol=1e-9)
    assert_allclose(K_eff, K_f, rtol=1e-4, atol=1e-3)


def test_redundant_finger_null_space_stiffness(rng):
    J, _ = analytic_jacobian(THETA4)
    R = random_rotation(rng)
    D = spring_directions(R)
    K_f = fingertip_stiffness_base([150.0, 250.0, 400.0], R)
    g = finger_gains(finger='f', joints=('a', 'b', 'c', 'd'), J=J, K_f=K_f, directions=D,
                     null_space_stiffness=0.3)
    assert g.redundant and g.null_space_dimension == 1
    V0 = null_space_basis(J, D)
    assert_allclose(J @ V0, 0.0, atol=1e-12)          # motions that leave the tip still
    assert_allclose(g.joint_stiffness @ V0, 0.3 * V0, atol=1e-9)
    # the null-space term changes no fingertip stiffness
    assert_allclose(fingertip_stiffness_from_joint(J, g.joint_stiffness), K_f, rtol=1e-6,
                    atol=1e-5)
    # a frictionless contact constrains one direction: 3 - 1 = 2 null directions
    g1 = finger_gains(finger='f', joints=('a', 'b', 'c'), J=analytic_jacobian(THETA3)[0],
                      K_f=fingertip_stiffness_base([300.0], R, ('z',)),
                      directions=spring_directions(R, ('z',)), null_space_stiffness=0.3)
    assert g1.redundant and g1.null_space_dimension == 2
    g3 = finger_gains(finger='f', joints=('a', 'b', 'c'), J=analytic_jacobian(THETA3)[0],
                      K_f=K_f, directions=D, null_space_stiffness=0.3)
    assert not g3.redundant and g3.null_space_dimension == 0
    assert g3.null_space_stiffness == 0.0


def test_the_null_space_share_of_k_theta_is_capped_to_the_joint_limits(rng):
    """
    null_space_stiffness above what joint_stiffness_max leaves: scaled down to fit, named.

    Before, K_theta's diagonal passed the limits by the null-space term (60 against 10 N*m/rad
    on an Allegro finger at null_space_stiffness 100), the diagonal gains clipped beside it.
    """
    J, _ = analytic_jacobian(THETA4)
    R = random_rotation(rng)
    D = spring_directions(R)
    V0 = null_space_basis(J, D)
    k_max = np.array([10.0, 10.0, 10.0, 10.0])
    share = np.diag(V0 @ V0.T)
    k = 3.0 * float(np.min(k_max / share))  # three times what the tightest joint takes
    g = finger_gains(finger='f', joints=('a', 'b', 'c', 'd'), J=J, K_f=np.zeros((3, 3)),
                     directions=D, null_space_stiffness=k, joint_stiffness_max=k_max)
    assert np.all(np.diag(g.joint_stiffness) <= k_max * (1 + 1e-12))
    assert np.isclose(np.max(np.diag(g.joint_stiffness) / k_max), 1.0, rtol=1e-12)
    assert g.null_space_stiffness == pytest.approx(k / 3.0, rel=1e-12)
    assert_allclose(g.joint_stiffness, (k / 3.0) * (V0 @ V0.T), rtol=1e-12, atol=1e-12)
    # with a preload: the null space gets what the force term leaves of each joint's limit
    # (before, K_theta's diagonal passed the limit by the force term's diagonal)
    J4, H4 = analytic_jacobian(THETA4)
    f = np.array([0.0, 0.0, 3.0])
    K_force = force_stiffness(H4, f)
    assert np.max(np.diag(K_force)) > 0.0
    pre = finger_gains(finger='f', joints=('a', 'b', 'c', 'd'), J=J4, K_f=np.zeros((3, 3)),
                       directions=D, null_space_stiffness=k, joint_stiffness_max=k_max,
                       H=H4, force_base=f)
    diag = np.diag(pre.joint_stiffness)
    assert np.all(diag <= np.maximum(k_max, np.diag(K_force)) * (1 + 1e-12)), diag
    assert pre.null_space_stiffness < g.null_space_stiffness
    # within the limits: as given, bit for bit (no limits: as given too)
    small = finger_gains(finger='f', joints=('a', 'b', 'c', 'd'), J=J, K_f=np.zeros((3, 3)),
                         directions=D, null_space_stiffness=k / 4.0, joint_stiffness_max=k_max)
    assert small.null_space_stiffness == k / 4.0
    assert np.array_equal(small.joint_stiffness, (k / 4.0) * (V0 @ V0.T))


@pytest.mark.parametrize('theta', [THETA3, THETA4])
def test_spring_upper_bounds_keep_joint_limits(rng, theta):
    J, _ = analytic_jacobian(theta)
    n = J.shape[1]
    k_max = rng.uniform(0.5, 3.0, n)
    tau_max = rng.uniform(0.2, 1.0, n)
    delta = 0.01
    for _ in range(200):
        R = random_rotation(rng)
        D = spring_directions(R)
        reserved = rng.uniform(0.0, 0.2, n)
        u = spring_upper_bounds(J, D, joint_stiffness_max=k_max, joint_torque_max=tau_max,
                                max_deflection=delta, reserved_stiffness=reserved)
        assert np.all(u >= 0) and np.all(np.isfinite(u))
        # the corner k = u is the worst case for the diagonal; also random points in the box
        for k in (u, u * rng.uniform(0.0, 1.0, 3)):
            K = joint_stiffness(J, fingertip_stiffness_base(k, R))
            assert np.all(np.diag(K) + reserved <= k_max * (1 + 1e-9))
            # every entry, by PSD
            assert np.all(np.abs(K) <= np.sqrt(np.outer(k_max, k_max)) * (1 + 1e-9))
            dx = rng.normal(size=3)
            dx *= delta / np.linalg.norm(dx)
            tau = J.T @ fingertip_stiffness_base(k, R) @ dx
            assert np.all(np.abs(tau) <= tau_max * (1 + 1e-9))


def test_spring_upper_bounds_rule_is_tight_and_capped():
    # one joint, a spring along its lever: u = min(K_max / (m j^2), tau_max / (m delta j))
    J = np.array([[0.1], [0.0], [0.0]])
    D = np.eye(3)
    u = spring_upper_bounds(J, D, joint_stiffness_max=[3.0], joint_torque_max=[10.0],
                            max_deflection=0.01)
    assert u[0] == pytest.approx(3.0 / (3 * 0.01))
    assert np.isinf(u[1]) and np.isinf(u[2])  # springs the joint does not feel
    u = spring_upper_bounds(J, D, joint_stiffness_max=[30.0], joint_torque_max=[0.6],
                            max_deflection=0.01, fingertip_stiffness_max=500.0)
    assert u[0] == pytest.approx(0.6 / (3 * 0.01 * 0.1))
    assert u[1] == 500.0
    # a spent torque budget leaves nothing
    u = spring_upper_bounds(J, D, joint_stiffness_max=[3.0], joint_torque_max=[0.6],
                            max_deflection=0.01, reserved_torque=[0.7])
    assert u[0] == 0.0


def test_spring_upper_bounds_keep_the_torque_limit_for_a_reserved_torque_of_either_sign(rng):
    """
    |tau_i| <= |tau_res_i| + sum_a u_a |j_a[i]| delta <= tau_max_i, whatever the preload's sign.

    The preload torque J^T f takes its share of the budget as |J^T f|: a joint the preload
    turns backwards (a negative torque) has no more room than one it turns forwards.
    """
    for _ in range(10):
        J = rng.normal(scale=0.05, size=(3, 4))
        D = np.linalg.qr(rng.normal(size=(3, 3)))[0][:, :1]  # one spring (frictionless)
        tau_max = rng.uniform(0.5, 2.0, size=4)
        tau_res = rng.uniform(-0.4, 0.4, size=4)
        kw = {'joint_stiffness_max': np.full(4, 1e12), 'joint_torque_max': tau_max,
              'max_deflection': 0.01}
        u = spring_upper_bounds(J, D, reserved_torque=tau_res, **kw)
        worst = np.abs(tau_res) + (u[:, None] * np.abs(D.T @ J)).sum(axis=0) * 0.01
        assert np.all(worst <= tau_max * (1 + 1e-12)), (worst, tau_max)
        assert np.any(worst >= tau_max * (1 - 1e-9))  # the torque limit binds (one spring)
        assert_allclose(spring_upper_bounds(J, D, reserved_torque=-tau_res, **kw), u)


def test_diagonal_approximation_is_frobenius_optimal(rng):
    for _ in range(20):
        A = rng.normal(size=(4, 4))
        K = A @ A.T
        d = diagonal_approximation(K)
        best = np.linalg.norm(K - np.diag(d))
        for _ in range(20):
            other = d + rng.normal(size=4) * 0.1
            assert np.linalg.norm(K - np.diag(other)) >= best
    K = np.diag([1.0, 5.0, -0.5])
    assert_allclose(diagonal_approximation(K, joint_stiffness_max=[2.0, 2.0, 2.0]),
                    [1.0, 2.0, 0.0])


def test_fingertip_stiffness_from_diagonal_gains(rng):
    J, _ = analytic_jacobian(THETA4)
    d = np.array([0.8, 1.5, 0.6, 0.2])
    expected = np.linalg.inv(J @ np.diag(1.0 / d) @ J.T)   # eq. 7 directly
    assert_allclose(fingertip_stiffness_from_joint(J, np.diag(d)), expected, rtol=1e-9)
    R = random_rotation(rng)
    K_f = fingertip_stiffness_base([150.0, 150.0, 300.0], R)
    g = finger_gains(finger='f', joints=('a', 'b', 'c', 'd'), J=J, K_f=K_f,
                     directions=spring_directions(R), null_space_stiffness=0.05)
    Kd = np.linalg.inv(J @ np.diag(1.0 / g.joint_stiffness_diagonal) @ J.T)
    assert_allclose(g.fingertip_stiffness_from_diagonal, Kd, rtol=1e-7)
    assert g.fingertip_stiffness_error == pytest.approx(
        np.linalg.norm(Kd - K_f) / np.linalg.norm(K_f), rel=1e-6)


def test_near_singular_finger_reports_without_blow_up():
    # stretched finger, tilted by the first pitch: the tip cannot move along the finger
    theta = np.array([0.0, 0.8, 1e-7, 0.0])
    J, _ = analytic_jacobian(theta)
    s, U_r, U_lost = controlled_directions(J, 0.005)
    assert U_lost.shape == (3, 1)
    along = np.array([np.sin(0.8), 0.0, np.cos(0.8)])
    assert abs(U_lost[:, 0] @ along) == pytest.approx(1.0, abs=1e-6)
    K_f = np.diag([150.0, 150.0, 150.0])
    g = finger_gains(finger='f', joints=('a', 'b', 'c', 'd'), J=J, K_f=K_f,
                     directions=np.eye(3), null_space_stiffness=0.05, singular_value_min=0.005)
    assert g.near_singular
    assert np.all(np.isfinite(g.joint_stiffness))
    assert np.all(np.isfinite(g.fingertip_stiffness_from_diagonal))
    # nothing beyond what diagonal gains of this size can give over the controlled directions
    assert np.max(np.abs(g.fingertip_stiffness_from_diagonal)) < 1e5
    assert_allclose(g.fingertip_stiffness_from_diagonal @ U_lost, 0.0, atol=1e-6)
    assert np.isfinite(g.fingertip_stiffness_error)


def test_a_frictionless_contact_leaves_every_joint_motion_off_its_normal_free():
    """One spring: V_0 spans the n - 1 joint motions that do not move the point along n."""
    rng = np.random.default_rng(13)
    for theta in (THETA3, THETA4):
        J, _ = analytic_jacobian(theta)
        n = J.shape[1]
        normal = random_rotation(rng)[:, 2]
        V0 = null_space_basis(J, normal[:, None])
        assert V0.shape == (n, n - 1)
        assert_allclose(V0.T @ V0, np.eye(n - 1), atol=1e-12)
        assert_allclose(normal @ J @ V0, 0.0, atol=1e-12)


def test_a_spent_budget_leaves_no_null_space_stiffness_and_no_negative_bound(rng):
    """Reserved stiffness past the limit: c = 0 (not negative), every spring bound 0."""
    J, _ = analytic_jacobian(THETA4)
    D = spring_directions(random_rotation(rng))
    V0 = null_space_basis(J, D)
    k_max = np.full(4, 2.0)
    K, c = null_space_term(V0, 5.0, k_max, reserved=np.full(4, 3.0))
    assert float(c) == 0.0
    assert np.all(np.linalg.eigvalsh(K) >= -1e-15)
    u = spring_upper_bounds(J, D, joint_stiffness_max=k_max, joint_torque_max=np.full(4, 1.0),
                            max_deflection=0.01, reserved_stiffness=np.full(4, 3.0))
    assert_allclose(u, 0.0, atol=0.0)


@pytest.mark.parametrize('sign', [1.0, -1.0])
def test_the_null_space_share_is_what_the_preload_leaves_of_each_joints_limit(rng, sign):
    """The share is c = min(1, min_i (K_max_i - max(K_force_ii, 0)) / (k (V_0 V_0^T)_ii))."""
    J, H = analytic_jacobian(THETA4)
    D = spring_directions(random_rotation(rng))
    V0 = null_space_basis(J, D)
    f = sign * np.array([0.5, -1.0, 3.0])
    K_force = force_stiffness(H, f)
    assert np.all(sign * np.diag(K_force) > 0.0)  # a preload that stiffens, and one that softens
    k_max = np.array([3.0, 1.0, 4.0, 2.0])  # uneven: the tightest joint decides
    share = np.diag(V0 @ V0.T)
    k = 50.0
    c = min(1.0, float(np.min((k_max - np.maximum(np.diag(K_force), 0.0)) / (k * share))))
    assert 0.0 < c < 1.0
    g = finger_gains(finger='f', joints=('a', 'b', 'c', 'd'), J=J, K_f=np.zeros((3, 3)),
                     directions=D, null_space_stiffness=k, joint_stiffness_max=k_max,
                     H=H, force_base=f)
    assert g.null_space_stiffness == pytest.approx(c * k, rel=1e-12)
    assert_allclose(g.joint_stiffness, c * k * (V0 @ V0.T) + K_force, rtol=1e-12, atol=1e-12)
    # without a preload, only the limits: a k below the largest limit is cut all the same
    k_max = np.where(share == np.max(share), 0.2, 10.0)
    k = 5.0
    c = min(1.0, float(np.min(k_max / (k * share))))
    assert c < 1.0
    g = finger_gains(finger='f', joints=('a', 'b', 'c', 'd'), J=J, K_f=np.zeros((3, 3)),
                     directions=D, null_space_stiffness=k, joint_stiffness_max=k_max)
    assert np.all(np.diag(g.joint_stiffness) <= k_max * (1 + 1e-12))
    assert g.null_space_stiffness == pytest.approx(c * k, rel=1e-12)


def test_fingertip_stiffness_from_joint_regularises_as_documented():
    """Eigenvalues of K_theta below 1e-9 of the largest (negative ones too) are raised to it."""
    J, _ = analytic_jacobian(THETA3)
    J_inv = np.linalg.inv(J)
    V = np.linalg.qr(np.random.default_rng(14).normal(size=(3, 3)))[0]
    for w in ([1e-4, 1.0, 3.0], [-2.0, 1.0, 3.0]):
        K_theta = V @ np.diag(w) @ V.T
        w_reg = np.maximum(w, 1e-9 * np.max(np.abs(w)))
        want = J_inv.T @ V @ np.diag(w_reg) @ V.T @ J_inv
        assert_allclose(fingertip_stiffness_from_joint(J, K_theta), want, rtol=1e-6)


def test_the_fingertip_error_of_a_near_singular_finger_is_over_the_controlled_directions():
    """fingertip_stiffness_error = ||K_diag - P K_f P||_F / ||K_f||_F, P onto U_r."""
    theta = np.array([0.0, 0.8, 1e-7, 0.0])
    J, _ = analytic_jacobian(theta)
    K_f = np.diag([150.0, 250.0, 400.0])
    g = finger_gains(finger='f', joints=('a', 'b', 'c', 'd'), J=J, K_f=K_f,
                     directions=np.eye(3), singular_value_min=0.005)
    U, s, _ = np.linalg.svd(J)
    U_r = U[:, s >= 0.005]
    assert U_r.shape == (3, 2)
    P = U_r @ U_r.T
    K_tip = g.fingertip_stiffness_from_diagonal
    want = np.linalg.norm(K_tip - P @ K_f @ P) / np.linalg.norm(K_f)
    assert g.fingertip_stiffness_error == pytest.approx(want, rel=1e-9)
    assert abs(want - np.linalg.norm(K_tip - K_f) / np.linalg.norm(K_f)) > 0.1


def test_a_zero_force_needs_no_jacobian_derivative(rng):
    """K_force = -d(J^T f)/dtheta is zero for f = 0, whatever H: none is needed."""
    J, _ = analytic_jacobian(THETA4)
    R = random_rotation(rng)
    g = finger_gains(finger='f', joints=('a', 'b', 'c', 'd'), J=J,
                     K_f=fingertip_stiffness_base([100.0, 200.0, 300.0], R),
                     directions=spring_directions(R), force_base=np.zeros(3))
    assert_allclose(g.force_stiffness, 0.0, atol=0.0)


def test_a_spring_a_joint_hardly_feels_gets_the_rules_bound_not_infinity():
    J = np.array([[1e-7], [0.0], [0.0]])  # 0.1 um per rad along x
    u = spring_upper_bounds(J, np.eye(3), joint_stiffness_max=[3.0], joint_torque_max=[10.0],
                            max_deflection=0.01)
    assert u[0] == pytest.approx(min(3.0 / (3 * 1e-14), 10.0 / (3 * 0.01 * 1e-7)))
    assert np.isinf(u[1]) and np.isinf(u[2])


def test_bad_shapes_raise():
    with pytest.raises(ShapeError):
        joint_stiffness(np.zeros((2, 3)), np.eye(3))
    with pytest.raises(ShapeError):
        joint_stiffness(np.zeros((3, 3)), np.eye(2))
    with pytest.raises(ShapeError):
        fingertip_stiffness_base([1.0, 2.0], np.eye(3))
    with pytest.raises(ShapeError):
        force_stiffness(np.zeros((3, 2, 3)), np.zeros(3))
    with pytest.raises(InputError):
        joint_stiffness(np.full((3, 2), np.nan), np.eye(3))
    with pytest.raises(InputError):
        finger_gains(finger='f', joints=('a', 'b', 'c'), J=np.eye(3), K_f=np.eye(3),
                     directions=np.eye(3), force_base=np.ones(3))


def _same_line(u, v):
    """Assert that two unit vectors span the same line (either sign)."""
    assert abs(abs(float(np.dot(u, v))) - 1.0) < 1e-9, (u, v)


def test_a_two_joint_finger_is_rigid_across_its_plane():
    """Two joints: the contact point cannot move along the normal of the plane of J's columns."""
    rng = np.random.default_rng(4)
    J = rng.normal(size=(3, 2)) * 0.05
    normal = np.cross(J[:, 0], J[:, 1])
    normal /= np.linalg.norm(normal)
    dirs = rigid_directions(J, np.eye(3))  # point contact with friction: pushes every way
    assert dirs.shape == (1, 3)
    _same_line(dirs[0], normal)
    # a frictionless contact pushes along its normal only: rigid only when that normal is
    # not in the plane the finger can move in
    in_plane = J[:, 0] / np.linalg.norm(J[:, 0])
    assert rigid_directions(J, in_plane[:, None]).shape == (0, 3)
    tilted = (in_plane + normal) / np.sqrt(2.0)
    dirs = rigid_directions(J, tilted[:, None])
    assert dirs.shape == (1, 3)
    _same_line(dirs[0], normal)  # the part of the lost direction the contact sees


def test_the_singular_value_thresholds_are_where_the_docs_put_them():
    """
    Lost below ``singular_value_min`` (not at it); exactly lost at or below 1e-9 of the largest.

    docs/hands.md: singular values of J below the threshold count as lost directions, and one
    at or below 1e-9 of the largest is lost even at 0.
    """
    rng = np.random.default_rng(11)
    U = random_rotation(rng)
    V = np.linalg.qr(rng.normal(size=(4, 4)))[0]

    def jacobian(s3):
        return U @ np.diag([0.05, 0.03, s3]) @ V[:3]

    s, U_r, U_lost = controlled_directions(jacobian(0.005), 0.005)  # at the threshold
    assert s[2] == pytest.approx(0.005, rel=1e-12)
    s_at = float(s[2])
    _, U_r, U_lost = controlled_directions(jacobian(0.005), s_at)
    assert (U_r.shape[1], U_lost.shape[1]) == (3, 0)
    _, U_r, U_lost = controlled_directions(jacobian(0.005), np.nextafter(s_at, 1.0))
    assert (U_r.shape[1], U_lost.shape[1]) == (2, 1)
    # 2e-7 of the largest: small, not exactly lost (the finger still moves there)
    tiny = jacobian(1e-8)
    assert rigid_directions(tiny, np.eye(3)).shape == (0, 3)
    _, U_r, U_lost = controlled_directions(tiny, 0.0)
    assert (U_r.shape[1], U_lost.shape[1]) == (3, 0)
    # 5e-10 of the largest: exactly lost, with any threshold
    dead = jacobian(2.5e-11)
    assert rigid_directions(dead, np.eye(3)).shape == (1, 3)
    _, U_r, U_lost = controlled_directions(dead, 0.0)
    assert (U_r.shape[1], U_lost.shape[1]) == (2, 1)


def test_a_frictionless_normal_nearly_across_a_lost_direction_still_sees_it():
    """Rigid along the lost direction's part a frictionless normal sees, however small."""
    rng = np.random.default_rng(12)
    J = rng.normal(size=(3, 2)) * 0.05
    lost = np.cross(J[:, 0], J[:, 1])
    lost /= np.linalg.norm(lost)
    in_plane = J[:, 0] / np.linalg.norm(J[:, 0])
    for angle in (80.0, 89.0):  # between the normal and the lost direction
        a = np.radians(angle)
        normal = np.cos(a) * lost + np.sin(a) * in_plane
        dirs = rigid_directions(J, normal[:, None])
        assert dirs.shape == (1, 3)
        _same_line(dirs[0], lost)


def test_full_rank_and_near_singular_fingers_are_not_rigid():
    """Three independent columns, however small one is, move the point every way."""
    rng = np.random.default_rng(5)
    J = rng.normal(size=(3, 4)) * 0.05
    assert rigid_directions(J, np.eye(3)).shape == (0, 3)
    U, _, Vt = np.linalg.svd(J, full_matrices=False)
    near = U @ np.diag([0.05, 0.03, 1e-6]) @ Vt  # near singular: stiff, not rigid
    assert rigid_directions(near, np.eye(3)).shape == (0, 3)
    exact = U @ np.diag([0.05, 0.03, 0.0]) @ Vt  # a fully stretched finger
    dirs = rigid_directions(exact, np.eye(3))
    assert dirs.shape == (1, 3)
    _same_line(dirs[0], U[:, 2])
    assert rigid_directions(np.zeros((3, 2)), np.eye(3)).shape == (3, 3)  # no lever at all


def test_limits_and_null_space_stiffness_are_checked_and_named(rng):
    # a NaN or negative limit gave a NaN or negative gain (the docstring promises [0, K_max]),
    # a limit of the wrong size numpy's broadcast error, a negative null-space stiffness a
    # K_theta with an eigenvalue of -10
    K = np.diag([1.0, 2.0, 3.0, 4.0])
    for bad in ([np.nan, 5.0, 5.0, 5.0], [-1.0, 5.0, 5.0, 5.0]):
        with pytest.raises(InputError, match='joint_stiffness_max: must be >= 0'):
            diagonal_approximation(K, joint_stiffness_max=bad)
    with pytest.raises(ShapeError, match=r'joint_stiffness_max: expected \(4,\), got \(2,\)'):
        diagonal_approximation(K, joint_stiffness_max=[5.0, 5.0])
    assert_allclose(diagonal_approximation(K, joint_stiffness_max=[np.inf, 1.5, 0.0, 9.0]),
                    [1.0, 1.5, 0.0, 4.0])
    J, _ = analytic_jacobian(THETA4)
    R = random_rotation(rng)
    args = {'finger': 'f', 'joints': ('a', 'b', 'c', 'd'), 'J': J,
            'directions': spring_directions(R),
            'K_f': fingertip_stiffness_base([150.0, 250.0, 400.0], R)}
    for bad in (-10.0, np.nan, np.inf):
        with pytest.raises(InputError, match='null_space_stiffness: must be finite and >= 0'):
            finger_gains(**args, null_space_stiffness=bad)
    with pytest.raises(InputError, match='joint_stiffness_max'):
        finger_gains(**args, joint_stiffness_max=np.full(4, np.nan))


def test_an_exactly_lost_direction_is_lost_even_with_a_threshold_of_zero():
    """
    A singular value of exactly 0 (stretched finger, fewer than 3 joints) is always lost.

    With ``singular_value_min = 0`` (the default, and allowed by the node's schema) the
    fingertip terms inverted a singular matrix: numpy's LinAlgError. The rule: such a finger
    gives the result of any positive threshold below its nonzero singular values.
    """
    straight = np.zeros(4)  # the Allegro finger straight: singular values (s, 0, 0)
    J, _ = analytic_jacobian(straight)
    s = np.linalg.svd(J, compute_uv=False)
    assert s[1] <= 1e-12 * s[0]
    two_joints = np.random.default_rng(6).normal(size=(3, 2)) * 0.05
    for J in (J, two_joints, analytic_jacobian(np.array([0.0, 0.8, 0.0, 0.0]))[0]):
        n = J.shape[1]
        joints = tuple('abcd'[:n])
        positive = 1e-6  # below every nonzero singular value of these fingers
        K_theta = np.diag(np.arange(1.0, n + 1.0))
        want = fingertip_stiffness_from_joint(J, K_theta, singular_value_min=positive)
        got = fingertip_stiffness_from_joint(J, K_theta, singular_value_min=0.0)
        assert np.all(np.isfinite(got))
        assert_allclose(got, want, rtol=1e-12, atol=0.0)
        _, U_r0, U_lost0 = controlled_directions(J, 0.0)
        _, U_r, U_lost = controlled_directions(J, positive)
        assert U_lost0.shape == U_lost.shape and U_lost.shape[1] >= 1
        args = {'finger': 'f', 'joints': joints, 'J': J, 'K_f': np.diag([100.0, 200.0, 300.0]),
                'directions': np.eye(3), 'null_space_stiffness': 0.05}
        g0 = finger_gains(**args)  # default threshold 0
        g = finger_gains(**args, singular_value_min=positive)
        assert g0.near_singular and g.near_singular
        assert_allclose(g0.fingertip_stiffness_from_diagonal,
                        g.fingertip_stiffness_from_diagonal, rtol=1e-12, atol=0.0)
        assert g0.fingertip_stiffness_error == pytest.approx(g.fingertip_stiffness_error,
                                                             rel=1e-12)
    # no motion at all: every direction lost, no fingertip stiffness
    assert_allclose(fingertip_stiffness_from_joint(np.zeros((3, 2)), np.eye(2)), 0.0)


def test_a_subnormal_fingertip_stiffness_is_accepted():
    """PSD to roundoff at 1e-320 (eigvalsh below zero by a unit): not a negative spring."""
    from test_stiffness_mapping import _subnormal_psd_below_zero
    K = _subnormal_psd_below_zero()
    J = np.array([[0.05, 0.0, 0.01], [0.0, 0.04, 0.0], [0.0, 0.01, 0.03]])
    fg = finger_gains(finger='f', joints=('a', 'b', 'c'), J=J, K_f=K, directions=np.eye(3))
    assert np.all(np.isfinite(fg.joint_stiffness))
    with pytest.raises(InputError, match='^K_f: must be positive semi-definite'):
        finger_gains(finger='f', joints=('a', 'b', 'c'), J=J,
                     K_f=K - 2048 * 5e-324 * np.eye(3), directions=np.eye(3))


def test_non_finite_and_negative_gains_are_refused_by_name(rng):
    """
    Bad input is normal: a named error, never a non-finite or negative gain returned.

    Each of these returned inf, NaN or a negative-definite K_theta without an error (or,
    for the directions and H, numpy's LinAlgError and broadcast ValueError).
    """
    J, _ = analytic_jacobian(THETA4)
    joints = ('a', 'b', 'c', 'd')
    args = {'finger': 'f', 'joints': joints, 'J': J, 'directions': np.eye(3)}
    with pytest.raises(InputError, match='K_theta: J\\^T K_f J is not finite'):
        with np.errstate(over='ignore', invalid='ignore'):  # (the hot path sets none)
            joint_stiffness(J * 1e200, np.eye(3))
    with pytest.raises(InputError, match='K_theta: has a non-finite diagonal'):
        diagonal_approximation(np.diag([np.nan, 1.0]))
    with pytest.raises(InputError, match='K_theta: has a non-finite diagonal'):
        diagonal_approximation(np.diag([np.inf, 1.0]), joint_stiffness_max=[1.0, 1.0])
    for K_f in (-100.0 * np.eye(3), np.diag([100.0, 100.0, -1.0])):
        with pytest.raises(InputError, match='K_f: must be positive semi-definite'):
            finger_gains(**args, K_f=K_f)
    asym = np.eye(3) * 100.0
    asym[0, 1] = 50.0
    with pytest.raises(InputError, match='K_f: matrix is not symmetric'):
        finger_gains(**args, K_f=asym)
    for springs in ([-1.0, 1.0, 1.0], [1.0, np.nan, 1.0], [1.0, 1.0, np.inf]):
        with pytest.raises(InputError, match='springs: '):
            fingertip_stiffness_base(springs, np.eye(3))
    with pytest.raises(InputError, match='directions: has a non-finite value'):
        finger_gains(**{**args, 'directions': np.full((3, 3), np.nan)}, K_f=np.eye(3))
    with pytest.raises(ShapeError, match='directions'):
        null_space_basis(J, np.eye(4))
    with pytest.raises(ShapeError, match=r'H: expected \(3, 4, 4\)'):
        finger_gains(**args, K_f=np.eye(3), H=np.zeros((3, 3, 3)), force_base=[1.0, 0.0, 0.0])
    with pytest.raises(InputError, match='H: has a non-finite value'):
        force_stiffness(np.full((3, 4, 4), np.nan), [1.0, 0.0, 0.0])
    with pytest.raises(InputError, match='K_force: is not finite'):
        force_stiffness(np.full((3, 4, 4), 1e308), [1e10, 0.0, 0.0])
    limits = {'joint_stiffness_max': [1.0] * 4, 'joint_torque_max': [1.0] * 4}
    for field, kw in (('max_deflection', {'max_deflection': np.nan}),
                      ('fingertip_stiffness_max', {'fingertip_stiffness_max': np.nan}),
                      ('fingertip_stiffness_max', {'fingertip_stiffness_max': -1.0}),
                      ('reserved_stiffness', {'reserved_stiffness': [np.nan] * 4}),
                      ('reserved_torque', {'reserved_torque': [0.0, np.inf, 0.0, 0.0]})):
        kw = {'max_deflection': 0.01, **kw}
        with pytest.raises(InputError, match=f'^{field}: '):
            spring_upper_bounds(J, np.eye(3), **limits, **kw)
    # valid limits: finite bounds >= 0, as before
    u = spring_upper_bounds(J, np.eye(3), **limits, max_deflection=0.01)
    assert np.all(np.isfinite(u)) and np.all(u >= 0.0)
