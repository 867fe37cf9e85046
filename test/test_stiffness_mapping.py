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


"""Forward stiffness (eq. 4/5), frame changes, the preload term and the mapping matrix B."""

from compliance_planner.api import forward
from compliance_planner.errors import InputError
from compliance_planner.grasp import Contact, Grasp, grasp_map, planar_pose, spring_axes
from compliance_planner.spatial import (
    element_names, Pose, rotation_about_z, rotation_exp, stiffness_frame_change,
    symmetric_to_elements,
)
from compliance_planner.stiffness_mapping import (
    contact_wrench, fingertip_stiffness, forward_stiffness, passive_stiffness,
    preload_moment_imbalance, preload_stiffness, spring_matrix, stiffness_mapping_matrix,
)
import numpy as np
from numpy.testing import assert_allclose
import pytest

MODELS = ('point_with_friction', 'frictionless', 'soft_finger')


def random_grasp(rng, n_contacts, *, models=MODELS, forces=0.0):
    """Return a random spatial grasp (random contact frames, centre, models, preloads)."""
    contacts = []
    for i in range(n_contacts):
        model = models[i % len(models)]
        force = rng.normal(size=3) * forces if forces else None
        contacts.append(Contact(f'c{i}', Pose(rng.normal(size=3) * 0.05,
                                              rotation_exp(rng.normal(size=3))),
                                model, force=force))
    center = Pose(rng.normal(size=3) * 0.02, rotation_exp(rng.normal(size=3)))
    return Grasp('spatial', center, tuple(contacts))


def random_psd(rng, n, rank=None):
    """Return a random symmetric PSD matrix of the given rank."""
    M = rng.normal(size=(n, rank or n))
    return M @ M.T


def stretch(grasp, u):
    """Spring stretches after a finite motion u (compliance frame), from first principles."""
    R_rc, p_c = grasp.center.rotation, grasp.center.position
    R_w = R_rc @ rotation_exp(u[3:]) @ R_rc.T
    out = []
    for c in grasp.contacts:
        p = c.pose.position
        moved = p_c + R_rc @ u[:3] + R_w @ (p - p_c) - p
        for axis in spring_axes(grasp.space, c.model):
            if axis == 'tz':
                A = 0.5 * (R_w - R_w.T)
                out.append(c.pose.rotation[:, 2] @ [A[2, 1], A[0, 2], A[1, 0]])
            else:
                out.append(c.pose.rotation[:, 'xyz'.index(axis)] @ moved)
    return np.array(out)


def energy_hessian(f, n, h=1e-4):
    """Return the central-difference Hessian of a scalar f at 0."""
    H = np.zeros((n, n))
    E = np.eye(n) * h
    for i in range(n):
        for j in range(n):
            H[i, j] = (f(E[i] + E[j]) - f(E[i] - E[j]) - f(-E[i] + E[j])
                       + f(-E[i] - E[j])) / (4 * h * h)
    return H


@pytest.mark.parametrize('form', ['diagonal', 'blocks', 'coupled'])
@pytest.mark.parametrize('seed', range(4))
def test_forward_stiffness_is_the_hessian_of_the_spring_energy(form, seed):
    rng = np.random.default_rng(seed)
    grasp = random_grasp(rng, 4)
    sizes = [len(spring_axes('spatial', c.model)) for c in grasp.contacts]
    n_s = sum(sizes)
    if form == 'diagonal':
        K_f_in = rng.uniform(100, 1000, n_s)
    elif form == 'blocks':
        K_f_in = [random_psd(rng, s) * 100 for s in sizes]
    else:
        K_f_in = random_psd(rng, n_s) * 100
    K_f = spring_matrix(grasp, K_f_in)
    K_o = forward_stiffness(grasp, K_f_in, include_preload=False)
    # springs relax at zero stretch, so the Hessian of 1/2 s^T K_f s at 0 is K_o (eq. 5)
    H = energy_hessian(lambda u: 0.5 * stretch(grasp, u) @ K_f @ stretch(grasp, u), 6)
    assert_allclose(K_o, H, rtol=1e-5, atol=1e-6 * np.abs(H).max(),
                    err_msg=f'K_o=\n{K_o}\nHessian=\n{H}')
    assert_allclose(K_o, K_o.T, rtol=0, atol=1e-12 * np.abs(K_o).max())
    assert np.linalg.eigvalsh(K_o).min() >= -1e-9 * np.abs(K_o).max()


def test_spring_matrix_forms_and_shape_errors(rng):
    grasp = random_grasp(rng, 2, models=('point_with_friction', 'soft_finger'))
    blocks = [np.eye(3) * 2.0, np.eye(4) * 3.0]
    assert_allclose(spring_matrix(grasp, blocks), np.diag([2.0] * 3 + [3.0] * 4))
    assert_allclose(spring_matrix(grasp, np.arange(7.0)), np.diag(np.arange(7.0)))
    with pytest.raises(ValueError, match=r'\(7,\)'):
        spring_matrix(grasp, np.ones(6))
    with pytest.raises(ValueError, match='K_f block of c1'):
        spring_matrix(grasp, [np.eye(3), np.eye(3)])


def test_k_f_that_is_not_springs_is_refused_naming_k_f(rng):
    """
    A negative spring, a NaN or an asymmetric full K_f gave an indefinite, NaN or asymmetric K_o.

    The rule: K_f holds springs, >= 0 like a grasp file's fixed stiffness (same wording), and
    a matrix form (blocks, full) is symmetric positive semi-definite.
    """
    grasp = random_grasp(rng, 3, models=('point_with_friction',))
    k = np.full(9, 100.0)
    k[4] = -1000.0
    with pytest.raises(InputError, match='^K_f: a fixed stiffness must be >= 0'):
        forward_stiffness(grasp, k)
    with pytest.raises(InputError, match='^K_f: non-finite value'):
        forward_stiffness(grasp, [np.nan] + [1.0] * 8)
    asym = np.eye(9) * 100.0
    asym[0, 1] = 100.0
    with pytest.raises(InputError, match='^K_f: matrix is not symmetric'):
        forward_stiffness(grasp, asym)
    with pytest.raises(InputError, match='^K_f: a fixed stiffness must be >= 0'):
        forward_stiffness(grasp, np.diag(k))  # full form: an eigenvalue of -1000
    with pytest.raises(InputError, match='^K_f block of c1: a fixed stiffness must be >= 0'):
        forward_stiffness(grasp, [np.eye(3), -np.eye(3), np.eye(3)])
    coupled = np.full((9, 9), 50.0) + 100.0 * np.eye(9)  # PSD with coupling: accepted
    assert np.linalg.eigvalsh(forward_stiffness(grasp, coupled)).min() >= -1e-9 * 1e4
    with pytest.raises(InputError, match='^K_f: '):
        forward(grasp, k)


def _subnormal_psd_below_zero():
    """Return a PSD 3x3 of entries near 1e-320 whose eigvalsh rounds below zero."""
    for seed in range(100):
        R = rotation_exp(np.random.default_rng(seed).normal(size=3))
        K = (R * np.array([1.0, 0.5, 0.0])) @ R.T * 1e-320
        K = 0.5 * K + 0.5 * K.T
        if np.linalg.eigvalsh(K)[0] < 0.0:
            return K
    raise AssertionError('no such matrix')


def test_k_f_of_subnormal_springs_is_accepted():
    """Its smallest eigenvalue rounds to -4.9e-324: roundoff (PSD_FLOOR), not a negative spring."""
    grasp = random_grasp(np.random.default_rng(7), 3, models=('point_with_friction',))
    K = _subnormal_psd_below_zero()
    K_o = forward_stiffness(grasp, [K, K, K])
    assert np.all(np.isfinite(K_o))
    with pytest.raises(InputError, match='^K_f block of c1: a fixed stiffness must be >= 0'):
        forward_stiffness(grasp, [K, K - 2048 * 5e-324 * np.eye(3), K])


@pytest.mark.parametrize('seed', range(5))
def test_frame_change_matches_recomputing_about_the_moved_centre(seed):
    rng = np.random.default_rng(seed)
    grasp = random_grasp(rng, 4)
    k = rng.uniform(100, 1000, len(grasp.spring_names()))
    K_old = forward_stiffness(grasp, k)
    new_center = Pose(rng.normal(size=3) * 0.05, rotation_exp(rng.normal(size=3)))
    T_old_new = grasp.center.inverse().compose(new_center)
    K_new = forward_stiffness(grasp.with_center(new_center), k)
    assert_allclose(stiffness_frame_change(K_old, T_old_new), K_new, rtol=1e-10,
                    atol=1e-10 * np.abs(K_new).max())
    # and it differs from K_old: the test can fail
    assert np.abs(K_new - K_old).max() > 1e-3 * np.abs(K_old).max()


@pytest.mark.parametrize('seed', range(5))
def test_preload_term_matches_finite_differences_of_the_wrench(seed):
    rng = np.random.default_rng(seed)
    grasp = random_grasp(rng, 3, forces=20.0)  # large preloads, where eq. 4 matters
    k = rng.uniform(100, 1000, len(grasp.spring_names()))
    K_f = np.diag(k)
    h = 1e-6
    J = np.array([(contact_wrench(grasp, e, K_f) - contact_wrench(grasp, -e, K_f)) / (2 * h)
                  for e in np.eye(6) * h]).T
    K_eff = forward_stiffness(grasp, k, include_preload=True)
    assert_allclose(-J, K_eff, rtol=1e-6, atol=1e-6 * np.abs(K_eff).max(),
                    err_msg=f'-dw/du=\n{-J}\nK_o + K_geo=\n{K_eff}')
    assert np.abs(preload_stiffness(grasp)).max() > 1e-3  # the term is really exercised


def test_preload_term_from_the_moment_of_dead_loads(rng):
    # independent of contact_wrench: a dead load f at r, rotating with the object, has the
    # moment m(theta) = (exp([theta]x) r) x f about the centre; K_geo = -dm/dtheta
    grasp = random_grasp(rng, 3, forces=1.0)
    R_rc = grasp.center.rotation
    r_all = [R_rc.T @ (c.pose.position - grasp.center.position) for c in grasp.contacts]
    f_all = [R_rc.T @ c.pose.rotation @ c.force for c in grasp.contacts]

    def moment(theta):
        return sum(np.cross(rotation_exp(theta) @ r, f) for r, f in zip(r_all, f_all))

    h = 1e-6
    dm = np.array([(moment(e) - moment(-e)) / (2 * h) for e in np.eye(3) * h]).T
    K_geo = preload_stiffness(grasp)
    assert_allclose(K_geo[3:, 3:], -dm, atol=1e-8)
    assert_allclose(K_geo[:3, :], 0.0, atol=0)


def test_preload_term_is_symmetric_in_moment_balance(rng):
    base = random_grasp(rng, 4, models=('point_with_friction',))
    p = [c.pose.position for c in base.contacts]
    # two squeezing pairs along the lines through their contacts: sum f = 0, sum r x f = 0
    f_ref = [p[1] - p[0], p[0] - p[1], 2 * (p[3] - p[2]), 2 * (p[2] - p[3])]
    contacts = tuple(Contact(c.name, c.pose, c.model, force=c.pose.rotation.T @ f * 100)
                     for c, f in zip(base.contacts, f_ref))
    balanced = Grasp('spatial', base.center, contacts)
    K_geo = preload_stiffness(balanced)
    assert np.abs(K_geo).max() > 1e-3
    assert_allclose(K_geo, K_geo.T, atol=1e-12 * np.abs(K_geo).max())
    # without balance it is not symmetric (so the check above can fail)
    unbalanced = Grasp('spatial', base.center, tuple(
        Contact(c.name, c.pose, c.model, force=rng.normal(size=3) * 10)
        for c in base.contacts))
    K_u = preload_stiffness(unbalanced)
    assert np.abs(K_u - K_u.T).max() > 1e-6 * np.abs(K_u).max()
    # the net moment names the asymmetry: K_geo - K_geo^T = [m]x with m = sum r x f
    assert preload_moment_imbalance(balanced) is None
    m = preload_moment_imbalance(unbalanced)
    R_rc = base.center.rotation
    m_ref = sum(np.cross(R_rc.T @ (c.pose.position - base.center.position),
                         R_rc.T @ c.pose.rotation @ c.force) for c in unbalanced.contacts)
    assert_allclose(m, m_ref, atol=1e-12)
    A = K_u[3:, 3:] - K_u[3:, 3:].T
    assert_allclose(np.array([A[2, 1], A[0, 2], A[1, 0]]), m, atol=1e-9 * np.abs(m).max())
    assert preload_moment_imbalance(base) is None  # no preloads


def test_planar_preload_term(rng):
    contacts = tuple(Contact(f'c{i}', planar_pose(rng.normal(size=2) * 0.05,
                                                  rng.uniform(-3, 3)), force=rng.normal(size=2))
                     for i in range(3))
    grasp = Grasp('planar', planar_pose([0.01, -0.02], 0.4), contacts)
    R = rotation_about_z(0.4)[:2, :2]

    def moment(phi):
        total = 0.0
        for c in contacts:
            r = R.T @ (c.pose.position[:2] - [0.01, -0.02])
            f = R.T @ c.pose.rotation[:2, :2] @ c.force
            rr = rotation_about_z(phi)[:2, :2] @ r
            total += rr[0] * f[1] - rr[1] * f[0]
        return total

    h = 1e-6
    K_geo = preload_stiffness(grasp)
    assert K_geo[2, 2] == pytest.approx(-(moment(h) - moment(-h)) / (2 * h), abs=1e-8)
    assert_allclose(K_geo[:2, :], 0.0, atol=0)


@pytest.mark.parametrize('space', ['spatial', 'planar'])
def test_b_columns_are_the_upper_triangle_of_g_g_transpose(space, rng):
    n = 6 if space == 'spatial' else 3
    G = rng.normal(size=(7, n))
    B = stiffness_mapping_matrix(G)
    assert B.shape == (len(element_names(space)), 7)
    for k, g in enumerate(G):
        expected = [g[i] * g[j] for i in range(n) for j in range(i, n)]
        assert_allclose(B[:, k], expected, rtol=1e-15)


@pytest.mark.parametrize('seed', range(5))
def test_b_times_k_is_the_forward_stiffness(seed):
    rng = np.random.default_rng(seed)
    grasp = random_grasp(rng, 5)
    G = grasp_map(grasp)
    k = rng.uniform(0, 1000, G.shape[0])
    assert_allclose(stiffness_mapping_matrix(G) @ k,
                    symmetric_to_elements(forward_stiffness(grasp, k)), rtol=1e-12,
                    atol=1e-12 * np.abs(k).max())


def test_passive_stiffness_and_fingertip_blocks(rng):
    grasp = random_grasp(rng, 3)
    fixed = tuple(Contact(c.name, c.pose, c.model,
                          stiffness=np.arange(1.0, len(spring_axes('spatial', c.model)) + 1))
                  for c in grasp.contacts)
    passive = Grasp('spatial', grasp.center, fixed)
    k = np.concatenate([c.stiffness for c in fixed])
    assert_allclose(passive_stiffness(passive), forward_stiffness(grasp, k), rtol=1e-12)
    blocks = fingertip_stiffness(grasp, k)
    start = 0
    for c in grasp.contacts:
        axes = spring_axes('spatial', c.model)
        diag = np.zeros(3)
        for a, v in zip(axes, k[start:start + len(axes)]):
            if a != 'tz':
                diag['xyz'.index(a)] = v
        start += len(axes)
        R = grasp.center.rotation.T @ c.pose.rotation
        assert_allclose(blocks[c.name]['contact_frame'], np.diag(diag), atol=0)
        # the compliance-frame block is the same quadratic form: d^T K d for a unit force
        for d in np.eye(3):
            assert (R @ d) @ blocks[c.name]['compliance_frame'] @ (R @ d) == pytest.approx(
                d @ np.diag(diag) @ d)


def test_k_f_is_refused_below_zero_beyond_1e_9_of_its_largest_entry():
    """
    spring_matrix: K_f must be PSD to 1e-9 relative (rounding), not to a looser tolerance.

    [[1, c], [c, 1]] has the eigenvalues 1 + c and 1 - c: with c = 1 + 2e-7 the smaller is
    -2e-7 of the largest entry, which is refused; with c = 1 + 2e-12 it is roundoff, taken.
    """
    grasp = Grasp('spatial', Pose.identity(), (
        Contact('a', Pose(np.array([0.05, 0.0, 0.0]), np.eye(3)), 'frictionless'),
        Contact('b', Pose(np.array([-0.05, 0.0, 0.0]), np.eye(3)), 'frictionless')))
    with pytest.raises(InputError, match='^K_f: a fixed stiffness must be >= 0'):
        spring_matrix(grasp, [[1.0, 1.0 + 2e-7], [1.0 + 2e-7, 1.0]])
    K = [[1.0, 1.0 + 2e-12], [1.0 + 2e-12, 1.0]]
    assert_allclose(spring_matrix(grasp, K), K, rtol=0, atol=0)


@pytest.mark.parametrize('eps, reported', [(1e-6, True), (1e-12, False)])
def test_a_preload_moment_beyond_1e_9_of_the_preloads_is_reported(eps, reported):
    """
    preload_moment_imbalance: a net moment above 1e-9 of sum |r_i| |f_i| is not roundoff.

    Two opposed pushes at x = +-0.05 m, the second tilted by eps along y: the net moment is
    (0, 0, -0.05 eps) N*m against sum |r| |f| = 0.1 N*m.
    """
    grasp = Grasp('spatial', Pose.identity(), (
        Contact('a', Pose(np.array([0.05, 0.0, 0.0]), np.eye(3)), force=np.array([-1.0, 0, 0])),
        Contact('b', Pose(np.array([-0.05, 0.0, 0.0]), np.eye(3)),
                force=np.array([1.0, eps, 0.0]))))
    m = preload_moment_imbalance(grasp)
    if reported:
        assert m is not None
        assert_allclose(m, [0.0, 0.0, -0.05 * eps], rtol=1e-6, atol=1e-20)
    else:
        assert m is None


@pytest.mark.parametrize('k', [-0.5, -1e-300])
def test_a_negative_spring_of_a_diagonal_k_f_is_refused(k):
    """spring_matrix: a per-spring diagonal is springs, each >= 0, however little below."""
    grasp = Grasp('spatial', Pose.identity(), (
        Contact('a', Pose(np.array([0.05, 0.0, 0.0]), np.eye(3)), 'frictionless'),
        Contact('b', Pose(np.array([-0.05, 0.0, 0.0]), np.eye(3)), 'frictionless')))
    with pytest.raises(InputError, match='^K_f: a fixed stiffness must be >= 0'):
        spring_matrix(grasp, [1.0, k])


def test_forward_without_the_preload_term_is_eq_5():
    """
    forward_stiffness(include_preload=False) is G^T K_f G alone, whatever the preloads.

    Two fingers squeeze along x from x = +-0.05 m: the preload term is not zero.
    """
    grasp = Grasp('spatial', Pose.identity(), (
        Contact('a', Pose(np.array([0.05, 0.0, 0.0]), np.eye(3)), 'frictionless',
                force=np.array([-5.0, 0.0, 0.0])),
        Contact('b', Pose(np.array([-0.05, 0.0, 0.0]), np.eye(3)), 'frictionless',
                force=np.array([5.0, 0.0, 0.0]))))
    G = grasp_map(grasp)
    K_f = np.diag([100.0, 200.0])
    assert_allclose(forward_stiffness(grasp, [100.0, 200.0], include_preload=False),
                    G.T @ K_f @ G, rtol=1e-15, atol=0)
    assert np.abs(preload_stiffness(grasp)).max() > 0.1  # (the term left out is not zero)
