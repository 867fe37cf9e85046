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

"""Damping synthesis: every mode gets the requested ratio, checked on the state matrix."""

from pathlib import Path

from compliance_planner import damping as dm
from compliance_planner.errors import InputError, ShapeError
import numpy as np
from numpy.testing import assert_allclose
import pytest
import scipy.linalg

ROOT = Path(__file__).resolve().parent.parent
ALLEGRO = ROOT / 'config' / 'allegro_right.yaml'


def _spd(rng, n, scale=1.0):
    A = rng.normal(size=(n, n))
    return scale * (A @ A.T + n * np.eye(n))


def _psd(rng, n, rank):
    A = rng.normal(size=(n, rank))
    return A @ A.T


def _state_eigenvalues(M, D, K):
    return np.linalg.eigvals(dm.state_matrix(M, D, K))


@pytest.mark.parametrize('zeta', [0.05, 0.3, 0.7, 0.99])
def test_modal_damping_gives_every_mode_the_ratio(rng, zeta):
    n = 4
    M = _spd(rng, n, 1e-3)  # finger-like inertia, kg*m^2
    K = _spd(rng, n, 1.0)
    res = dm.modal_damping(K, M, zeta=zeta)
    lam = _state_eigenvalues(M, res.damping, K)
    # under-damped: n complex pairs, each with -Re/|lambda| = zeta
    assert np.count_nonzero(lam.imag > 0) == n, lam
    ratios = -lam[lam.imag > 0].real / np.abs(lam[lam.imag > 0])
    assert_allclose(ratios, zeta, rtol=1e-9, atol=1e-9, err_msg=str(lam))
    # the |lambda| are the natural frequencies of K v = w^2 M v
    assert_allclose(np.sort(np.abs(lam[lam.imag > 0])), res.natural_frequencies, rtol=1e-9)
    assert_allclose(dm.damping_ratios(M, res.damping, K), zeta, rtol=1e-9)
    assert_allclose(dm.modal_damping_ratios(M, res.damping, K), zeta, rtol=1e-9)
    assert_allclose(res.damping, res.damping.T, atol=0)
    assert np.linalg.eigvalsh(res.damping)[0] > 0.0


def test_critical_damping_is_the_default_and_has_ratio_one(rng):
    M = _spd(rng, 4, 1e-3)
    K = _spd(rng, 4)
    res = dm.modal_damping(K, M)
    assert res.zeta == 1.0
    ratios = dm.damping_ratios(M, res.damping, K)
    assert ratios.size == 4  # every critically damped mode found (repeated real root)
    assert_allclose(ratios, 1.0, atol=1e-6)


def test_over_damped_modes_have_real_roots_and_modal_ratio(rng):
    M = _spd(rng, 3, 1e-3)
    K = _spd(rng, 3)
    res = dm.modal_damping(K, M, zeta=2.0)
    lam = _state_eigenvalues(M, res.damping, K)
    assert np.all(np.abs(lam.imag) < 1e-6 * np.abs(lam).max())
    # each mode: s^2 + 2 zeta w s + w^2 -> roots -w (zeta +- sqrt(zeta^2 - 1))
    w = res.natural_frequencies
    expected = np.sort(np.concatenate([-w * (2.0 + np.sqrt(3.0)), -w * (2.0 - np.sqrt(3.0))]))
    assert_allclose(np.sort(lam.real), expected, rtol=1e-8)
    assert_allclose(dm.modal_damping_ratios(M, res.damping, K), 2.0, rtol=1e-9)


@pytest.mark.parametrize('floor', [0.0, 3.0])
def test_zero_stiffness_modes_get_the_floor(rng, floor):
    n = 4
    M = _spd(rng, n, 1e-3)
    K = _psd(rng, n, 2)  # two modes without stiffness
    res = dm.modal_damping(K, M, zeta=0.5, zero_mode_damping=floor)
    assert res.zero_stiffness_modes == 2
    assert res.negative_stiffness_modes == 0
    lam = _state_eigenvalues(M, res.damping, K)
    tol = 1e-6 * np.abs(lam).max()  # the defective 0 and -floor roots split numerically
    pairs = lam[lam.imag > tol]
    assert pairs.size == 2, lam
    assert_allclose(-pairs.real / np.abs(pairs), 0.5, rtol=1e-9)
    real = np.sort(lam[np.abs(lam.imag) <= tol].real)
    # each zero mode: eta'' + floor eta' = 0 -> roots 0 and -floor
    expected = np.sort([0.0, 0.0, -floor, -floor])
    assert_allclose(real, expected, atol=1e-6 * max(floor, 1.0))
    # the floor acts along the zero modes only: D v0 = floor M v0
    w2, V = scipy.linalg.eigh(K, M)
    V0 = V[:, :2]
    assert_allclose(res.damping @ V0, floor * M @ V0, atol=1e-9 * np.abs(M).max())


def test_indefinite_stiffness_is_reported(rng):
    M = np.eye(3)
    K = np.diag([-1.0, 2.0, 3.0])  # a force term can make K_theta indefinite
    res = dm.modal_damping(K, M)
    assert res.negative_stiffness_modes == 1
    assert res.zero_stiffness_modes == 1


def test_unit_mass_rule_is_2_zeta_sqrtm_k(rng):
    K = _spd(rng, 4)
    res = dm.unit_mass_damping(K, zeta=0.8)
    assert_allclose(res.damping, 2 * 0.8 * np.real(scipy.linalg.sqrtm(K)), rtol=1e-9)
    # equal to the modal method when M = I ...
    assert_allclose(dm.modal_damping(K, np.eye(4), zeta=0.8).damping, res.damping, rtol=1e-9)
    # ... and not the requested ratio for a real finger inertia
    M = _spd(rng, 4, 1e-3)
    ratios = dm.modal_damping_ratios(M, res.damping, K)
    assert np.all(ratios > 5.0), ratios


def test_unit_mass_rule_gives_a_negative_stiffness_mode_no_damping(rng):
    """D = 2 zeta sqrtm(K) takes negative eigenvalues as 0: D^2 = 4 zeta^2 K_+ (eq. D3)."""
    Q = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    lam = np.array([4.0, -9.0, 1.0])  # an indefinite K (a force term larger than the springs)
    K = Q @ np.diag(lam) @ Q.T
    K = 0.5 * (K + K.T)
    D = dm.unit_mass_damping(K, zeta=0.5).damping
    K_plus = Q @ np.diag(np.maximum(lam, 0.0)) @ Q.T
    assert_allclose(D @ D, 4 * 0.5 ** 2 * K_plus, atol=1e-12)
    assert_allclose(D @ Q[:, 1], np.zeros(3), atol=1e-12)  # the negative mode is not damped


def test_damping_for_selects_the_method_and_checks_inputs(rng):
    K = _spd(rng, 3)
    M = _spd(rng, 3, 1e-3)
    assert dm.damping_for(K, M).method == 'modal'
    assert dm.damping_for(K, None, method='unit_mass').method == 'unit_mass'
    with pytest.raises(InputError, match='needs the inertia'):
        dm.damping_for(K, None)
    with pytest.raises(InputError, match='method'):
        dm.damping_for(K, M, method='spring')
    with pytest.raises(InputError, match='zeta'):
        dm.modal_damping(K, M, zeta=-0.1)
    with pytest.raises(InputError, match='positive definite'):
        dm.modal_damping(K, np.diag([1.0, 0.0, 1.0]))
    with pytest.raises(ShapeError):
        dm.modal_damping(K, np.eye(2))


def test_fingertip_damping_gives_the_ratio_with_the_fingertip_inertia(rng):
    J = rng.normal(size=(3, 4)) * 0.05
    M = _spd(rng, 4, 1e-4)
    K_f = np.diag([150.0, 100.0, 50.0])
    D_f, Lam = dm.fingertip_damping(K_f, J, M, zeta=0.6)
    assert_allclose(Lam, np.linalg.inv(J @ np.linalg.solve(M, J.T)), rtol=1e-8)
    ratios = dm.damping_ratios(Lam, D_f, K_f)
    assert_allclose(ratios, 0.6, rtol=1e-8)


def test_fingertip_damping_of_a_singular_finger_stays_on_the_controlled_directions(rng):
    J = np.zeros((3, 2))
    J[0, 0] = 0.05
    J[1, 1] = 0.04  # z is lost
    M = _spd(rng, 2, 1e-4)
    D_f, Lam = dm.fingertip_damping(np.eye(3) * 100.0, J, M, singular_value_min=1e-3)
    assert_allclose(D_f[2], 0.0, atol=0)
    assert_allclose(Lam[:, 2], 0.0, atol=0)
    assert np.all(np.isfinite(D_f))


def test_an_exactly_lost_direction_gets_no_damping_even_with_a_threshold_of_zero(rng):
    """
    A 2-joint or fully stretched finger loses a direction exactly: lost whatever the threshold.

    With the default ``singular_value_min = 0`` the fingertip inertia inverted a singular
    matrix (numpy's LinAlgError); the node withheld the damping of such a finger. The rule:
    the result of any positive threshold below the finger's nonzero singular values.
    """
    U, _, Vt = np.linalg.svd(rng.normal(size=(3, 4)), full_matrices=False)
    stretched = U @ np.diag([0.1, 0.0, 0.0]) @ Vt
    for J in (rng.normal(size=(3, 2)) * 0.05, stretched):
        n = J.shape[1]
        M = _spd(rng, n, 1e-4)
        K_f = np.diag([150.0, 100.0, 50.0])
        want = dm.fingertip_damping(K_f, J, M, singular_value_min=1e-6)
        got = dm.fingertip_damping(K_f, J, M)
        for a, b in zip(got, want):
            assert np.all(np.isfinite(a))
            assert_allclose(a, b, rtol=1e-12, atol=0.0)
        K = J.T @ K_f @ J + 0.05 * np.eye(n)
        args = {'finger': 'f', 'joints': tuple('abcd'[:n]), 'J': J, 'M': M, 'K_theta': K,
                'K_f': K_f}
        fd0 = dm.finger_damping(**args)
        fd = dm.finger_damping(**args, singular_value_min=1e-6)
        assert_allclose(fd0.fingertip_damping, fd.fingertip_damping, rtol=1e-12, atol=0.0)
        assert_allclose(fd0.fingertip_damping_from_diagonal, fd.fingertip_damping_from_diagonal,
                        rtol=1e-12, atol=0.0)


@pytest.mark.filterwarnings('ignore::RuntimeWarning')  # the overflows themselves
def test_inputs_at_the_limits_of_a_double_get_a_named_error_not_a_non_finite_damping(rng):
    """
    Finite, valid-looking K, M or zeta whose damping cannot be computed, or overflows.

    K ~ 1e307 and a subnormal M gave scipy's raw LinAlgError; zeta = 1e308 returned an inf
    or NaN damping without an error.
    """
    M = np.diag([1e-4, 2e-4, 3e-4])
    K = np.diag([1.0, 2.0, 3.0])
    for K_, M_ in ((K * 1e307, M), (K, np.eye(3) * 1e-320)):
        with pytest.raises(InputError, match='^K: the eigenproblem'):
            dm.modal_damping(K_, M_)
    for method in dm.DAMPING_METHODS:
        with pytest.raises(InputError, match='^damping: is not finite'):
            dm.damping_for(K, M, zeta=1e308, method=method)
        # the same inputs with a usual zeta: a finite damping, as before
        assert np.all(np.isfinite(dm.damping_for(K, M, zeta=0.7, method=method).damping))
    J = rng.normal(size=(3, 3)) * 0.05
    with pytest.raises(InputError, match='joint_stiffness_diagonal: must be finite'):
        dm.finger_damping(finger='f', joints=('a', 'b', 'c'), J=J, M=M, K_theta=K,
                          K_f=np.eye(3), joint_stiffness_diagonal=[1.0, np.nan, 1.0])


def test_finger_damping_report(rng):
    J = rng.normal(size=(3, 4)) * 0.05
    M = _spd(rng, 4, 1e-4)
    K_f = np.diag([150.0, 100.0, 50.0])
    K = J.T @ K_f @ J + 0.05 * np.eye(4)
    fd = dm.finger_damping(finger='index', joints=('a', 'b', 'c', 'd'), J=J, M=M, K_theta=K,
                           K_f=K_f, zeta=0.7, joint_damping_max=np.full(4, 1e-3))
    assert_allclose(dm.damping_ratios(M, fd.joint_damping, K), 0.7, rtol=1e-8)
    assert np.all(fd.joint_damping_diagonal <= 1e-3)
    assert_allclose(fd.joint_damping_diagonal, np.minimum(np.diag(fd.joint_damping), 1e-3))
    assert fd.fingertip_damping_error >= 0.0 and np.isfinite(fd.fingertip_damping_error)
    assert fd.diagonal_damping_ratios.shape == (4,)
    assert set(fd.to_dict()) >= {'joint_damping', 'fingertip_damping_error',
                                 'diagonal_damping_ratios'}
    # armature is added to the inertia's diagonal
    fa = dm.finger_damping(finger='index', joints=('a', 'b', 'c', 'd'), J=J, M=M, K_theta=K,
                           K_f=K_f, armature=1e-3)
    assert_allclose(fa.joint_inertia, M + 1e-3 * np.eye(4))
    # a negative limit is refused, by its own name (it was published as a negative gain)
    with pytest.raises(InputError, match='joint_damping_max: must be >= 0'):
        dm.finger_damping(finger='index', joints=('a', 'b', 'c', 'd'), J=J, M=M, K_theta=K,
                          K_f=K_f, joint_damping_max=np.full(4, -1.0))


# --- with the hand model (Pinocchio) ------------------------------------------------------

@pytest.fixture(scope='module')
def allegro():
    pytest.importorskip('pinocchio')
    from compliance_planner.finger_kinematics import load_hand
    return load_hand(ALLEGRO)


def _posture(hand, value=0.4):
    return hand.configuration({j: value for f in hand.config.fingers for j in f.joints})


def test_joint_inertia_is_the_finger_block_of_the_mass_matrix(allegro):
    import pinocchio as pin
    hand = allegro
    q = _posture(hand)
    hand.update(q)
    M = hand.joint_inertia('index')
    assert M.shape == (4, 4)
    assert_allclose(M, M.T, atol=0)
    assert np.linalg.eigvalsh(M)[0] > 0.0
    # independent check with inverse dynamics: tau = M a for an acceleration of the finger
    # only, at zero velocity and without gravity
    model = pin.buildModelFromUrdf(str(__import__(
        'compliance_planner.finger_kinematics', fromlist=['x']).resolve_urdf_path(
        hand.config.urdf_path, base_dir=str(ALLEGRO.parent))))
    model.gravity.linear[:] = 0.0
    data = model.createData()
    idx = [model.joints[model.getJointId(j)].idx_v for j in hand.finger('index').joints]
    a = np.zeros(model.nv)
    a_f = np.array([1.0, -2.0, 0.5, 3.0])
    a[idx] = a_f
    tau = pin.rnea(model, data, q, np.zeros(model.nv), a)
    assert_allclose(M @ a_f, tau[idx], rtol=1e-10, atol=1e-14)


def test_joint_inertia_does_not_depend_on_other_fingers(allegro):
    hand = allegro
    q = _posture(hand, 0.3)
    hand.update(q)
    M1 = hand.joint_inertia('index')
    q2 = q.copy()
    for j in hand.finger('middle').joints:
        q2[hand.joint_names.index(j)] += 0.5  # revolute joints: idx_q follows model order
    hand.update(q2)
    assert_allclose(hand.joint_inertia('index'), M1, rtol=1e-12)
    # but it does depend on the finger's own posture
    q3 = q.copy()
    q3[hand.joint_names.index('joint_2.0')] += 0.8
    hand.update(q3)
    assert not np.allclose(hand.joint_inertia('index'), M1, rtol=1e-3)


def test_allegro_finger_modes_have_the_requested_ratio(allegro):
    from compliance_planner.joint_gains import joint_stiffness
    hand = allegro
    hand.update(_posture(hand, 0.5))
    for finger in hand.finger_names:
        M = hand.joint_inertia(finger)
        J = hand.contact_jacobian(finger)
        K_f = np.diag([150.0, 120.0, 80.0])
        K = joint_stiffness(J, K_f) + 0.05 * np.eye(4)
        fd = dm.finger_damping(finger=finger, joints=hand.finger(finger).joints, J=J, M=M,
                               K_theta=K, K_f=K_f, zeta=0.7,
                               singular_value_min=hand.config.singular_value_min)
        lam = _state_eigenvalues(M, fd.joint_damping, K)
        pairs = lam[lam.imag > 0]
        assert pairs.size == 4, (finger, lam)
        assert_allclose(-pairs.real / np.abs(pairs), 0.7, rtol=1e-7, err_msg=finger)
        # the unit-mass rule over-damps a real finger by orders of magnitude
        um = dm.unit_mass_damping(K, zeta=0.7).damping
        assert np.all(dm.modal_damping_ratios(M, um, K) > 10.0)


# --- mutation audit: the documented contracts of the inputs and of the zero modes ----------

def test_zeta_zero_is_accepted_and_gives_no_damping(rng):
    """Zeta must be >= 0 (docs), so 0 is valid: 2 zeta w = 0 on every mode, D = 0 (eq. D2, D3)."""
    M = _spd(rng, 4, 1e-3)
    K = _spd(rng, 4)
    for res in (dm.modal_damping(K, M, zeta=0.0), dm.unit_mass_damping(K, zeta=0.0),
                dm.damping_for(K, None, zeta=0.0, method='unit_mass')):
        assert res.zeta == 0.0
        assert_allclose(res.damping, np.zeros((4, 4)), atol=0.0)
    # undamped: the state matrix's roots are +-i w
    lam = _state_eigenvalues(M, dm.modal_damping(K, M, zeta=0.0).damping, K)
    w = np.sqrt(scipy.linalg.eigh(K, M, eigvals_only=True))
    assert_allclose(lam.real, 0.0, atol=1e-9 * w.max())
    assert_allclose(np.sort(lam.imag[lam.imag > 0]), w, rtol=1e-9)


def test_an_inertia_that_is_not_positive_definite_is_refused_by_its_name(rng):
    """A singular or indefinite M is an M error, not a failed eigenproblem of K (docs: M SPD)."""
    K = _spd(rng, 3)
    J = rng.normal(size=(3, 3)) * 0.05
    for M in (np.diag([1.0, 0.0, 1.0]), np.diag([1e-4, -1e-6, 2e-4])):
        with pytest.raises(InputError, match='^M: inertia matrix is not positive definite'):
            dm.modal_damping(K, M)
        with pytest.raises(InputError, match='^M: inertia matrix is not positive definite'):
            dm.fingertip_inertia(J, M)
        with pytest.raises(InputError, match='^M: inertia matrix is not positive definite'):
            dm.finger_damping(finger='f', joints=('a', 'b', 'c'), J=J, M=M, K_theta=K,
                              K_f=np.eye(3))


def test_zero_mode_threshold_is_relative_to_the_largest_magnitude():
    """
    ``w^2 <= rtol * max(|w^2|)`` is a zero mode: a dominant negative mode sets the scale.

    M = I, K = diag(-1e3, 1e-7, 1): max |w^2| = 1e3, so 1e-7 <= 1e-9 * 1e3 is a zero mode
    with the floor (0), the negative one too; only w = 1 gets 2 zeta w. The batched kernel
    has the same rule (its docstring), so both give D = diag(0, 0, 2).
    """
    from compliance_planner.damping import _modal_kernel_batch
    K = np.diag([-1e3, 1e-7, 1.0])
    res = dm.modal_damping(K, np.eye(3))
    assert res.zero_stiffness_modes == 2 and res.negative_stiffness_modes == 1
    assert_allclose(res.natural_frequencies, [0.0, 0.0, 1.0], atol=0.0)
    assert_allclose(res.damping, np.diag([0.0, 0.0, 2.0]), atol=1e-12)
    D, modal = _modal_kernel_batch(K[None], np.eye(3)[None], np.eye(3)[None], 1.0, 0.0,
                                   dm.ZERO_MODE_RTOL)
    assert_allclose(D[0], np.diag([0.0, 0.0, 2.0]), atol=1e-12)


def test_a_negative_or_non_finite_zero_mode_floor_is_refused(rng):
    """A negative floor would be a negative damping along the zero modes: refused by name."""
    M = _spd(rng, 4, 1e-3)
    K = _psd(rng, 4, 2)
    for floor in (-1.0, -1e-12, np.nan, np.inf):
        with pytest.raises(InputError, match='^zero_mode_damping: must be finite and >= 0'):
            dm.modal_damping(K, M, zero_mode_damping=floor)
        with pytest.raises(InputError, match='^zero_mode_damping: must be finite and >= 0'):
            dm.damping_for(K, M, zero_mode_damping=floor)


def test_unit_mass_counts_its_zero_modes_by_the_relative_threshold(rng):
    """
    The unit-mass rule counts zero modes as the modal one: eigenvalue <= 1e-9 of the largest.

    K = Q diag(0, 1e-14, 2, 3) Q^T: two zero-stiffness modes (0 and 1e-14 <= 3e-9), none
    negative; with M = I the modal method sees the same modes.
    """
    Q = np.linalg.qr(rng.normal(size=(4, 4)))[0]
    K = Q @ np.diag([0.0, 1e-14, 2.0, 3.0]) @ Q.T
    K = 0.5 * (K + K.T)
    for res in (dm.unit_mass_damping(K, zeta=0.7), dm.modal_damping(K, np.eye(4), zeta=0.7)):
        assert res.zero_stiffness_modes == 2, res.method
        assert res.negative_stiffness_modes == 0, res.method


def test_a_negative_armature_or_stiffness_diagonal_is_refused(rng):
    """Rotor inertia and per-joint P gains are >= 0 (docs, finger_damping's checks)."""
    J = rng.normal(size=(3, 4)) * 0.05
    M = _spd(rng, 4, 1e-4)
    K_f = np.diag([150.0, 100.0, 50.0])
    K = J.T @ K_f @ J + 0.05 * np.eye(4)
    args = {'finger': 'f', 'joints': ('a', 'b', 'c', 'd'), 'J': J, 'M': M, 'K_theta': K,
            'K_f': K_f}
    # small enough that M + diag(arm) stays positive definite: only the check refuses it
    with pytest.raises(InputError, match='^armature: must be finite and >= 0'):
        dm.finger_damping(**args, armature=[0.0, -1e-9, 0.0, 0.0])
    with pytest.raises(InputError, match='^joint_stiffness_diagonal: must be finite and >= 0'):
        dm.finger_damping(**args, joint_stiffness_diagonal=[1.0, -0.1, 1.0, 1.0])
