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
Joint-space gains per finger: K_theta = J^T K_f J, limits, and diagonal (one P gain) gains.

Pure numpy; the Jacobians come from :mod:`compliance_planner.finger_kinematics`.

Symbols, for a finger of n joints whose contact has m springs (docs/hands.md):

- ``J``: contact-point Jacobian, base frame, shape (3, n), m/rad.
- ``H``: its derivative, shape (3, n, n), ``H[a, j, i] = dJ[a, j] / dtheta_i``, m/rad^2.
- ``R``: R_base_contact, the contact frame's axes in the base frame, shape (3, 3).
- ``k``: the contact's springs along its axes, shape (m,), N/m; ``D = R[:, axes]``, shape
  (3, m), the spring directions in the base frame.
- ``K_f = R diag(k) R^T = D diag(k) D^T``: fingertip stiffness, base frame, (3, 3), N/m (eq. 1).
- ``K_theta = J^T K_f J + K_null + K_force``: joint stiffness, (n, n), N*m/rad (eq. 2), with
  ``K_null = k_null V_0 V_0^T`` on the null space V_0 of ``D^T J`` (redundant fingers: more
  joints than constrained directions; eq. 3) and ``K_force[j, i] = -sum_a f_a H[a, j, i]
  = -d(J^T f)_j / dtheta_i`` for the force f the finger applies on the object (base frame,
  N): the joint-space twin of eq. 4's ``-(T_f o H)``. The finger holds ``tau = J^T F`` with
  ``F = f - K_f dx``, so ``-dtau/dtheta = J^T K_f J - d(J^T f)/dtheta``.
- ``j_a = J^T d_a``: the joint torques per unit force along spring a, shape (n,), m.

Spring upper bounds from the hand's limits (eq. 5; docs/hands.md): with per-joint stiffness
limits K_max, torque limits tau_max, the largest fingertip deflection delta, a budget already
used by ``K_null`` and the force term (``K_res``, ``tau_res``), every spring a of the finger gets

``u_a = min(k_cap, min_i (K_max_i - K_res_i) / (m j_a[i]^2),
min_i (tau_max_i - |tau_res_i|) / (m delta |j_a[i]|))``.

Each spring takes at most 1/m of every joint's budget, so any k with ``0 <= k <= u`` keeps
``K_theta[i, i] = sum_a k_a j_a[i]^2 + K_res_i <= K_max_i`` and, for any deflection
``|dx| <= delta``, ``|tau_i| <= sum_a k_a |j_a[i]| delta + |tau_res_i| <= tau_max_i``. Since
K_theta is PSD its off-diagonal entries obey ``|K_ij| <= sqrt(K_max_i K_max_j)``.

Diagonal gains (eq. 6): ``diag(K_theta)`` is the diagonal matrix nearest to K_theta in the
Frobenius norm (and in any norm that weights the entries of K - D elementwise): the
off-diagonal error does not depend on the diagonal, the diagonal error is zero. The diagonal
gains are clipped to ``[0, K_max]``. The fingertip stiffness that diagonal gains actually give
is ``(J D^-1 J^T)^-1`` (eq. 7), restricted to the directions the finger still controls.
"""

from dataclasses import dataclass
import math

from compliance_planner.errors import InputError, ShapeError
from compliance_planner.spatial import FloatArray, PSD_FLOOR
import numpy as np

_AXES = 'xyz'


def _matrix(what: str, value, shape: tuple) -> FloatArray:
    a = np.asarray(value, dtype=float)
    if a.shape != shape:
        raise ShapeError(what, str(shape), str(a.shape))
    if not np.all(np.isfinite(a)):
        raise InputError(what, 'has a non-finite value')
    return a


def _directions(directions) -> FloatArray:
    D = np.asarray(directions, dtype=float)
    if D.ndim == 1 and D.size == 3:
        D = D.reshape(3, 1)
    if D.ndim != 2 or D.shape[0] != 3:
        raise ShapeError('directions', '(3, m)', str(D.shape))
    if not np.all(np.isfinite(D)):
        raise InputError('directions', 'has a non-finite value')
    return D


def _symmetric_psd(what: str, K: FloatArray, rtol: float = 1e-9) -> None:
    """Raise unless the finite K is symmetric and positive semi-definite to ``rtol``."""
    scale = float(np.max(np.abs(K), initial=0.0))
    if float(np.max(np.abs(K - K.T), initial=0.0)) > rtol * max(scale, 1e-300):
        raise InputError(what, 'matrix is not symmetric')
    low = float(np.linalg.eigvalsh(0.5 * K + 0.5 * K.T)[0]) if K.size else 0.0
    if low < -max(rtol * scale, PSD_FLOOR):
        raise InputError(what, f'must be positive semi-definite (springs >= 0), got an '
                               f'eigenvalue of {low:.6g}')


def _jacobian(J) -> FloatArray:
    J = np.asarray(J, dtype=float)
    if J.ndim != 2 or J.shape[0] != 3 or J.shape[1] == 0:
        raise ShapeError('J', '(3, n) with n >= 1', str(J.shape))
    if not np.all(np.isfinite(J)):
        raise InputError('J', 'has a non-finite value')
    return J


def spring_directions(R_base_contact: FloatArray, axes: tuple[str, ...] = ('x', 'y', 'z')
                      ) -> FloatArray:
    """
    Return the directions of a contact's translational springs in the base frame.

    :param R_base_contact: contact frame axes in the base frame, shape (3, 3).
    :param axes: spring axes (``x``, ``y``, ``z``; a torsion ``tz`` is skipped).
    :return: D, shape (3, m), one unit column per translational spring.
    """
    R = _matrix('R_base_contact', R_base_contact, (3, 3))
    cols = [_AXES.index(a) for a in axes if a != 'tz']
    return R[:, cols].copy()


def fingertip_stiffness_base(springs: FloatArray, R_base_contact: FloatArray,
                             axes: tuple[str, ...] = ('x', 'y', 'z')) -> FloatArray:
    """
    Return K_f = R diag(k) R^T, the fingertip stiffness in the base frame (eq. 1).

    :param springs: spring stiffness along ``axes``, shape (len(axes),), N/m (a ``tz`` entry,
        N*m/rad, is ignored: K_f is translational).
    :param R_base_contact: contact frame axes in the base frame, shape (3, 3).
    :param axes: the spring axes of the contact model.
    :return: K_f, shape (3, 3), base frame, N/m.
    :raises ShapeError: if springs and axes differ in length.
    :raises InputError: for a spring that is negative or not finite.
    """
    k = np.asarray(springs, dtype=float).reshape(-1)
    if k.size != len(axes):
        raise ShapeError('springs', f'({len(axes)},)', f'({k.size},)')
    if not np.all(np.isfinite(k)):
        raise InputError('springs', f'has a non-finite value: {k.tolist()}')
    if np.any(k < 0.0):
        raise InputError('springs', f'a stiffness must be >= 0, got {k.tolist()}')
    keep = [i for i, a in enumerate(axes) if a != 'tz']
    D = spring_directions(R_base_contact, axes)
    return (D * k[keep]) @ D.T


def joint_stiffness(J: FloatArray, K_f: FloatArray) -> FloatArray:
    """
    Return J^T K_f J, the joint stiffness of a fingertip stiffness (eq. 2).

    :param J: contact Jacobian, base frame, shape (3, n), m/rad.
    :param K_f: fingertip stiffness, base frame, shape (3, 3), N/m.
    :return: shape (n, n), N*m/rad.
    :raises InputError: for a non-finite J or K_f, or a product that overflows.
    """
    J = np.asarray(J, dtype=float)
    K_f = np.asarray(K_f, dtype=float)
    if J.ndim != 2 or J.shape[0] != 3 or K_f.shape != (3, 3):
        _jacobian(J)
        _matrix('K_f', K_f, (3, 3))
    K = J.T @ K_f @ J
    if not math.isfinite(K.sum()):  # a NaN or inf anywhere in J or K_f shows up here
        _jacobian(J)
        _matrix('K_f', K_f, (3, 3))
        if not np.all(np.isfinite(K)):  # finite inputs: the product overflowed
            raise InputError('K_theta', 'J^T K_f J is not finite (it overflows: J or K_f '
                                        'too large)')
    return K


def force_stiffness(H: FloatArray, force_base: FloatArray) -> FloatArray:
    """
    Return K_force = -d(J^T f)/dtheta for a constant fingertip force f (eq. 4).

    ``K_force[j, i] = -sum_a f_a H[a, j, i]``: symmetric for a contact point fixed on the
    link (H is then a Hessian of the point's position), not for an arbitrary H. It is
    the term the joint stiffness needs so that the fingertip, pushing on the object with f,
    keeps the fingertip stiffness K_f: the finger's torques are ``tau = J(theta)^T F`` with
    ``F = f - K_f dx``, so ``K_theta = -dtau/dtheta = J^T K_f J - d(J^T f)/dtheta``.

    :param H: Jacobian derivative, shape (3, n, n), ``H[a, j, i] = dJ[a, j]/dtheta_i``.
    :param force_base: force the finger applies on the object, base frame, shape (3,), N.
    :return: shape (n, n), N*m/rad.
    """
    H = np.asarray(H, dtype=float)
    if H.ndim != 3 or H.shape[0] != 3 or H.shape[1] != H.shape[2]:
        raise ShapeError('H', '(3, n, n)', str(H.shape))
    if not np.all(np.isfinite(H)):
        raise InputError('H', 'has a non-finite value')
    f = _matrix('force_base', np.asarray(force_base, dtype=float).reshape(-1), (3,))
    with np.errstate(over='ignore', invalid='ignore'):
        K = -np.einsum('a,aji->ji', f, H)
    if not np.all(np.isfinite(K)):
        raise InputError('K_force', 'is not finite (it overflows: H or force_base too large)')
    return K


def null_space_basis(J: FloatArray, directions: FloatArray, *,
                     torsion_weights: FloatArray | None = None) -> FloatArray:
    """
    Return an orthonormal basis of the joint motions that leave the constrained directions.

    These are the right singular vectors of ``D^T J`` beyond its m rows (eq. 3): n - m of them
    for a finger with more joints than springs, none otherwise. A soft finger also constrains
    the tip's rotation about the contact normal: with ``torsion_weights`` w (``J_ang^T n``)
    the rows are ``[D^T J; w^T]``, so a stiffness on V_0 does not stiffen that rotation.

    :param J: contact Jacobian, shape (3, n).
    :param directions: D, the spring directions, shape (3, m).
    :param torsion_weights: w, shape (n,), for a soft finger.
    :return: V_0, shape (n, max(n - m, 0)) (m counts w).
    """
    J = _jacobian(J)
    D = _directions(directions)
    A = D.T @ J
    n = J.shape[1]
    if torsion_weights is not None:
        w = np.asarray(torsion_weights, dtype=float).reshape(-1)
        if w.shape != (n,):
            raise ShapeError('torsion_weights', f'({n},)', str(w.shape))
        if not np.all(np.isfinite(w)):
            raise InputError('torsion_weights', 'has a non-finite value')
        A = np.vstack([A, w.reshape(1, -1)])
    m = A.shape[0]
    if n <= m:
        return np.zeros((n, 0))
    _, _, Vt = np.linalg.svd(A, full_matrices=True)
    return Vt[m:].T.copy()


def null_space_term(V0: FloatArray, stiffness: float,
                    joint_stiffness_max: FloatArray | None = None,
                    reserved: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
    """
    Return K_null = c k V_0 V_0^T, the stiffness on a redundant finger's null space, and c.

    ``c <= 1`` is the largest factor that keeps its diagonal within ``joint_stiffness_max``
    less ``reserved`` (1 without limits): the term is taken from each joint's budget before
    the springs (:func:`spring_upper_bounds`' ``reserved_stiffness``), so K_theta's diagonal
    stays within the limits however large ``k`` is, unless ``reserved`` alone (a preload's
    ``max(diag(K_force), 0)``) passes them. Before, ``gains.null_space_stiffness`` 100 gave
    an Allegro finger a K_theta diagonal of 60 N*m/rad against a limit of 10.

    :param V0: null-space basis, shape (..., n, d) (:func:`null_space_basis`, or a stack).
    :param stiffness: k, N*m/rad, >= 0.
    :param joint_stiffness_max: K_max, shape (..., n), N*m/rad, or None.
    :param reserved: joint stiffness already taken from the budget, shape (..., n), >= 0.
    :return: K_null, shape (..., n, n), N*m/rad, symmetric PSD; c, shape (...).
    """
    V0 = np.asarray(V0, dtype=float)
    K = stiffness * (V0 @ np.swapaxes(V0, -1, -2))
    ones = np.ones(K.shape[:-2])
    if joint_stiffness_max is None:
        return K, ones
    if reserved is not None:
        joint_stiffness_max = np.maximum(np.asarray(joint_stiffness_max, dtype=float)
                                         - np.asarray(reserved, dtype=float), 0.0)
    # (V_0's columns are orthonormal: V_0 V_0^T's diagonal is at most 1)
    if stiffness <= float(np.min(joint_stiffness_max)):
        return K, ones
    d = np.diagonal(K, axis1=-2, axis2=-1)
    k_max = np.broadcast_to(np.asarray(joint_stiffness_max, dtype=float), d.shape)
    over = d > k_max
    if not over.any():
        return K, ones
    with np.errstate(divide='ignore', invalid='ignore'):
        c = np.where(over, k_max / np.where(over, d, 1.0), 1.0).min(axis=-1)
    return K * c[..., None, None], c


def spring_upper_bounds(J: FloatArray, directions: FloatArray, *,
                        joint_stiffness_max: FloatArray, joint_torque_max: FloatArray,
                        max_deflection: float, fingertip_stiffness_max: float = np.inf,
                        reserved_stiffness: FloatArray | None = None,
                        reserved_torque: FloatArray | None = None) -> FloatArray:
    """
    Return per-spring upper bounds that keep K_theta and the torques within the limits (eq. 5).

    :param J: contact Jacobian, base frame, shape (3, n), m/rad.
    :param directions: D, the spring directions in the base frame, shape (3, m).
    :param joint_stiffness_max: K_max, shape (n,), N*m/rad.
    :param joint_torque_max: tau_max, shape (n,), N*m.
    :param max_deflection: delta, the largest fingertip deflection to allow for, m.
    :param fingertip_stiffness_max: cap on every spring, N/m.
    :param reserved_stiffness: joint stiffness already used (null space, force term), (n,).
    :param reserved_torque: joint torque already used (the preload J^T f), shape (n,), N*m.
    :return: u, shape (m,), N/m; zero when a joint's budget is already spent.
    """
    J = _jacobian(J)
    n = J.shape[1]
    D = _directions(directions)
    m = D.shape[1]
    k_max = _matrix('joint_stiffness_max', np.asarray(joint_stiffness_max, float).reshape(-1),
                    (n,))
    tau_max = _matrix('joint_torque_max', np.asarray(joint_torque_max, float).reshape(-1), (n,))
    if not max_deflection > 0.0:  # (NaN fails it too)
        raise InputError('max_deflection', f'must be > 0, got {max_deflection}')
    if not float(fingertip_stiffness_max) >= 0.0:
        raise InputError('fingertip_stiffness_max',
                         f'must be >= 0 (inf: no cap), got {fingertip_stiffness_max}')
    k_res = np.zeros(n) if reserved_stiffness is None else _matrix(
        'reserved_stiffness', np.asarray(reserved_stiffness, float).reshape(-1), (n,))
    tau_res = np.zeros(n) if reserved_torque is None else np.abs(_matrix(
        'reserved_torque', np.asarray(reserved_torque, float).reshape(-1), (n,)))
    k_avail = np.maximum(k_max - k_res, 0.0)
    tau_avail = np.maximum(tau_max - tau_res, 0.0)
    if m == 0:
        return np.zeros(0)
    return upper_bounds_kernel(D.T @ J, k_avail, tau_avail, max_deflection,
                               fingertip_stiffness_max)


def upper_bounds_kernel(DJ: FloatArray, k_avail: FloatArray, tau_avail: FloatArray,
                        max_deflection: float, fingertip_stiffness_max: float) -> FloatArray:
    """
    Return the bounds of :func:`spring_upper_bounds` from checked terms, for one or a stack.

    Spring a moves joint i by ``j_a[i] = (D^T J)[a, i]`` per metre; the m springs of a
    finger share each joint's budget equally: ``u_a = min_i min(k_avail_i / (m j_a[i]^2),
    tau_avail_i / (m delta |j_a[i]|))``, capped at ``fingertip_stiffness_max``.

    :param DJ: D^T J, shape (..., m, n), m >= 1.
    :param k_avail: joint stiffness budget, shape (..., 1, n) or (n,), >= 0.
    :param tau_avail: joint torque budget, same shape, >= 0.
    :param max_deflection: delta, > 0, m.
    :param fingertip_stiffness_max: cap on every spring, N/m.
    :return: shape (..., m), N/m.
    """
    m = DJ.shape[-2]
    jt = np.abs(DJ)  # |j_a[i]|
    moves = jt > 0.0
    with np.errstate(divide='ignore', invalid='ignore'):
        by_k = np.where(moves, k_avail / (m * jt ** 2), np.inf)
        by_tau = np.where(moves, tau_avail / (m * max_deflection * jt), np.inf)
    u = np.minimum(by_k.min(axis=-1), by_tau.min(axis=-1))
    return np.minimum(u, float(fingertip_stiffness_max))


def diagonal_approximation(K_theta: FloatArray, *, joint_stiffness_max: FloatArray | None = None,
                           limit_name: str = 'joint_stiffness_max') -> FloatArray:
    """
    Return the diagonal gains nearest to K_theta in the Frobenius norm, within [0, K_max].

    The nearest diagonal matrix to K in ``||K - D||_F`` is ``diag(K)`` (eq. 6): the
    off-diagonal entries of K - D do not depend on D. Clipping to the box is then also the
    Frobenius-nearest point of the box, as the norm separates by entry.

    :param K_theta: joint stiffness, shape (n, n), N*m/rad.
    :param joint_stiffness_max: K_max, shape (n,), or None for no upper limit.
    :param limit_name: the limit's name in errors (a damping's is ``joint_damping_max``).
    :return: one P gain per joint, shape (n,), N*m/rad.
    """
    K = np.asarray(K_theta, dtype=float)
    if K.ndim != 2 or K.shape[0] != K.shape[1]:
        raise ShapeError('K_theta', '(n, n)', str(K.shape))
    d = np.maximum(np.diag(K).copy(), 0.0)
    if not np.all(np.isfinite(d)):
        raise InputError('K_theta', f'has a non-finite diagonal: {np.diag(K).tolist()}')
    if joint_stiffness_max is not None:
        k_max = np.asarray(joint_stiffness_max, dtype=float).reshape(-1)
        if k_max.shape != d.shape:
            raise ShapeError(limit_name, f'({d.size},)', str(k_max.shape))
        if not np.all(k_max >= 0.0):  # (NaN fails it too)
            raise InputError(limit_name, f'must be >= 0 (inf: no limit), got {k_max.tolist()}')
        d = np.minimum(d, k_max)
    return d


def controlled_directions(J: FloatArray, singular_value_min: float
                          ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """
    Split the fingertip directions into those the finger controls and those it has lost.

    A direction J has lost exactly (:func:`exactly_lost`: a singular value at or below
    :data:`RIGID_RTOL` of the largest, e.g. a finger of fewer than 3 joints or a fully
    stretched one) is lost whatever the threshold, 0 included: no joint motion moves the
    fingertip along it, and the fingertip terms would invert a singular matrix.

    :param J: contact Jacobian, shape (3, n), m/rad.
    :param singular_value_min: singular values below this are lost directions, m/rad.
    :return: (singular values, shape (min(3, n),); U_r, shape (3, r), controlled;
        U_lost, shape (3, 3 - r), lost), base frame.
    """
    J = _jacobian(J)
    U, s, _ = np.linalg.svd(J, full_matrices=True)
    keep = controlled_mask(s, singular_value_min)
    return s.copy(), U[:, keep].copy(), U[:, ~keep].copy()


def controlled_mask(singular_values: FloatArray, singular_value_min: float) -> np.ndarray:
    """
    Return which of the 3 fingertip directions J controls (:func:`controlled_directions`).

    At or above the threshold and not lost exactly (:func:`exactly_lost`, 0 included); a NaN
    singular value is lost.

    :param singular_values: J's singular values, descending, at most 3 per row, shape
        (..., k) (a stack of fingers too); fewer than 3: the others are 0.
    :param singular_value_min: m/rad.
    :return: shape (..., 3), bool, in the order of the left singular vectors.
    """
    s = np.asarray(singular_values, dtype=float)
    s_full = np.zeros(s.shape[:-1] + (3,))
    s_full[..., :min(s.shape[-1], 3)] = s[..., :3]
    largest = np.max(s_full, axis=-1, keepdims=True, initial=0.0)
    return (s_full >= singular_value_min) & ~(s_full <= RIGID_RTOL * largest)


#: Singular values of J at or below this times the largest are exactly lost directions (a
#: finger of fewer than 3 joints, or an exact singularity such as a fully stretched finger).
RIGID_RTOL = 1e-9


def exactly_lost(singular_values: FloatArray, *, rtol: float = RIGID_RTOL) -> FloatArray:
    """
    Return which of the 3 fingertip directions J has lost exactly (padded: fewer than 3 joints).

    :param singular_values: J's singular values, descending, at most 3 (``np.linalg.svd``).
    :param rtol: singular values at or below ``rtol`` times the largest count as 0.
    :return: shape (3,), bool, in the order of the left singular vectors.
    """
    s = np.asarray(singular_values, dtype=float).reshape(-1)[:3]
    s_full = np.zeros(3)
    s_full[:s.size] = s
    return s_full <= rtol * float(np.max(s_full, initial=0.0))


def rigid_directions(J: FloatArray, directions: FloatArray, *, rtol: float = RIGID_RTOL
                     ) -> FloatArray:
    """
    Return the fingertip directions a finger cannot move at all and its contact pushes along.

    No joint motion moves the contact point along a direction J has lost (singular value 0:
    fewer than 3 joints, or an exact singularity), so the finger is rigid there whatever its
    gains: K_theta = J^T K_f J does not see a spring along it, and the grasp is stiffer than
    the plan along it. Only what the contact transmits matters: the part of the lost
    directions in the span of its spring directions (a frictionless contact pushes along its
    normal only).

    :param J: contact Jacobian, base frame, shape (3, n), m/rad.
    :param directions: the contact's translational spring directions, base frame, shape (3, m),
        orthonormal columns (:func:`spring_directions`).
    :param rtol: singular values at or below ``rtol`` times the largest count as 0.
    :return: unit directions, base frame, shape (k, 3) (rows; k = 0 when there are none).
    """
    J = _jacobian(J)
    D = np.asarray(directions, dtype=float).reshape(3, -1)
    U, s, _ = np.linalg.svd(J, full_matrices=True)
    dead = exactly_lost(s, rtol=rtol)
    if not dead.any() or D.shape[1] == 0:
        return np.zeros((0, 3))
    U_dead = U[:, dead]
    # the lost directions the contact transmits force along: U_dead's part that D sees
    _, t, Vt = np.linalg.svd(D.T @ U_dead, full_matrices=False)
    keep = t > 1e-6
    return (U_dead @ Vt[keep].T).T.copy()


def fingertip_stiffness_from_joint(J: FloatArray, K_theta: FloatArray, *,
                                   singular_value_min: float = 0.0) -> FloatArray:
    """
    Return the fingertip stiffness that a joint stiffness produces through J (eq. 7).

    ``K_tip = (J K_theta^-1 J^T)^-1``, the inverse of the fingertip compliance; on a
    near-singular finger only over the directions U_r it controls,
    ``K_tip = U_r (U_r^T J K_theta^-1 J^T U_r)^-1 U_r^T`` (zero along the lost directions),
    so it stays finite. A joint of zero stiffness is regularised by 1e-9 of the largest.
    For a non-redundant finger with invertible J this equals ``J^-T K_theta J^-1``.

    :param J: contact Jacobian, base frame, shape (3, n), m/rad.
    :param K_theta: joint stiffness, shape (n, n), N*m/rad; its symmetric part is used and
        eigenvalues below the regularisation are raised to it.
    :param singular_value_min: singular values of J below this are lost directions, m/rad.
    :return: shape (3, 3), base frame, N/m.
    """
    J = _jacobian(J)
    n = J.shape[1]
    K = _matrix('K_theta', K_theta, (n, n))
    K = 0.5 * (K + K.T)
    w, V = np.linalg.eigh(K)
    eps = 1e-9 * max(float(np.max(np.abs(w), initial=0.0)), 1e-300)
    w = np.maximum(w, eps)
    _, U_r, _ = controlled_directions(J, singular_value_min)
    if U_r.shape[1] == 0:
        return np.zeros((3, 3))
    JU = U_r.T @ J @ V  # (r, n)
    C_r = (JU / w) @ JU.T
    K_r = np.linalg.inv(0.5 * (C_r + C_r.T))
    K_tip = U_r @ K_r @ U_r.T
    return 0.5 * (K_tip + K_tip.T)


@dataclass(frozen=True)
class FingerGains:
    """
    The gains of one finger (the JSON fields of ``compliance-planner gains``).

    :ivar finger: finger name.
    :ivar joints: joint names, in column order.
    :ivar fingertip_stiffness: planned K_f, base frame, (3, 3), N/m.
    :ivar joint_stiffness: K_theta = J^T K_f J + K_null + K_force, (n, n), N*m/rad.
    :ivar force_stiffness: K_force, (n, n) (zero without a force), N*m/rad.
    :ivar joint_stiffness_diagonal: one P gain per joint, (n,), N*m/rad.
    :ivar fingertip_stiffness_from_diagonal: what those gains give through J, (3, 3), N/m.
    :ivar fingertip_stiffness_error: ``||K_diag - P K_f P||_F / ||K_f||_F`` with P the
        projector on the controlled directions (0 when K_f is zero).
    :ivar singular_values: singular values of J, m/rad.
    :ivar near_singular: True when a singular value is below the threshold.
    :ivar lost_directions: unit fingertip directions the finger no longer controls, base frame,
        shape (3 - r, 3) (rows).
    :ivar redundant: True when the finger has more joints than constrained directions.
    :ivar null_space_dimension: dimension of the null space that got ``null_space_stiffness``.
    :ivar null_space_stiffness: the stiffness put on it, N*m/rad.
    """

    finger: str
    joints: tuple[str, ...]
    fingertip_stiffness: FloatArray
    joint_stiffness: FloatArray
    force_stiffness: FloatArray
    joint_stiffness_diagonal: FloatArray
    fingertip_stiffness_from_diagonal: FloatArray
    fingertip_stiffness_error: float
    singular_values: FloatArray
    near_singular: bool
    lost_directions: FloatArray
    redundant: bool
    null_space_dimension: int
    null_space_stiffness: float

    def to_dict(self) -> dict:
        """Return the JSON form (matrices as lists of rows)."""
        return {
            'joints': list(self.joints),
            'fingertip_stiffness': self.fingertip_stiffness.tolist(),
            'joint_stiffness': self.joint_stiffness.tolist(),
            'joint_stiffness_diagonal': self.joint_stiffness_diagonal.tolist(),
            'fingertip_stiffness_from_diagonal': self.fingertip_stiffness_from_diagonal.tolist(),
            'fingertip_stiffness_error': self.fingertip_stiffness_error,
            'singular_values': self.singular_values.tolist(),
            'near_singular': self.near_singular,
            'lost_directions': self.lost_directions.tolist(),
            'redundant': self.redundant,
            'null_space_dimension': self.null_space_dimension,
            'null_space_stiffness': self.null_space_stiffness,
            'force_stiffness': self.force_stiffness.tolist(),
        }


def finger_gains(*, finger: str, joints: tuple[str, ...], J: FloatArray, K_f: FloatArray,
                 directions: FloatArray, null_space_stiffness: float = 0.0,
                 H: FloatArray | None = None, force_base: FloatArray | None = None,
                 joint_stiffness_max: FloatArray | None = None,
                 singular_value_min: float = 0.0,
                 torsion: tuple[float, FloatArray] | None = None) -> FingerGains:
    """
    Compute a finger's joint stiffness, its diagonal approximation and what that achieves.

    :param finger: finger name.
    :param joints: joint names, shape (n,).
    :param J: contact Jacobian, base frame, shape (3, n), m/rad.
    :param K_f: planned fingertip stiffness, base frame, shape (3, 3), N/m.
    :param directions: the contact's spring directions, base frame, shape (3, m); defines the
        constrained directions (eq. 3).
    :param null_space_stiffness: stiffness on the null space of a redundant finger, N*m/rad.
    :param H: Jacobian derivative, shape (3, n, n), needed with ``force_base``.
    :param force_base: force the finger applies on the object, base frame, shape (3,), N.
    :param joint_stiffness_max: K_max for the diagonal gains, shape (n,), N*m/rad.
    :param singular_value_min: threshold on the singular values of J, m/rad.
    :param torsion: a soft finger's torsion spring, ``(k_tz, w)``: its stiffness about the
        contact normal n, N*m/rad, and ``w = J_ang^T n``, shape (n,) (J_ang the tip link's
        angular Jacobian, base frame): it adds ``k_tz w w^T`` to K_theta, the joint stiffness
        of a spring that resists the tip's rotation about n. The fingertip comparison
        (``fingertip_stiffness_from_diagonal``) stays translational.
    :return: the finger's gains.
    """
    J = _jacobian(J)
    n = J.shape[1]
    if len(joints) != n:
        raise ShapeError('joints', f'{n} names', f'{len(joints)} names')
    K_f = _matrix('K_f', K_f, (3, 3))
    _symmetric_psd('K_f', K_f)
    if not (math.isfinite(null_space_stiffness) and null_space_stiffness >= 0.0):
        raise InputError('null_space_stiffness', f'must be finite and >= 0, got '
                                                 f'{null_space_stiffness}')
    K_spring = joint_stiffness(J, K_f)
    w = None if torsion is None else np.asarray(torsion[1], dtype=float).reshape(-1)
    if w is not None and w.shape != (n,):
        raise ShapeError('torsion', f'({n},) joint weights', f'{w.shape}')
    # (a soft finger constrains the rotation about its normal too, whatever its k_tz)
    V0 = null_space_basis(J, directions, torsion_weights=w)
    K_force = np.zeros((n, n))
    if force_base is not None and np.any(np.asarray(force_base) != 0.0):
        if H is None:
            raise InputError('H', 'a fingertip force needs the Jacobian derivative H')
        if np.shape(H) != (3, n, n):
            raise ShapeError('H', f'(3, {n}, {n})', str(np.shape(H)))
        K_force = force_stiffness(H, force_base)
    k_lim = (None if joint_stiffness_max is None
             else np.asarray(joint_stiffness_max, dtype=float).reshape(-1))
    # within what the preload leaves of the limits (a limit of another size: below)
    K_null, c = null_space_term(V0, null_space_stiffness,
                                k_lim if k_lim is not None and k_lim.shape == (n,) else None,
                                reserved=np.maximum(np.diag(K_force), 0.0))
    K_theta = K_spring + K_null + K_force
    if torsion is not None and float(torsion[0]) != 0.0:
        k_tz = float(torsion[0])
        if not (np.isfinite(k_tz) and k_tz >= 0.0 and np.all(np.isfinite(w))):
            raise InputError('torsion', f'k_tz must be finite and >= 0, got {k_tz}')
        K_theta = K_theta + k_tz * np.outer(w, w)
    if not np.all(np.isfinite(K_theta)):  # finite terms whose sum overflows
        raise InputError('K_theta', 'is not finite (its terms overflow)')
    d = diagonal_approximation(K_theta, joint_stiffness_max=joint_stiffness_max)
    s, U_r, U_lost = controlled_directions(J, singular_value_min)
    # the force term was added on top of the springs: take it out again to compare with K_f
    K_tip = fingertip_stiffness_from_joint(J, np.diag(d) - 0.5 * (K_force + K_force.T),
                                           singular_value_min=singular_value_min)
    P = U_r @ U_r.T
    norm_f = float(np.linalg.norm(K_f))
    error = float(np.linalg.norm(K_tip - P @ K_f @ P)) / norm_f if norm_f > 0.0 else 0.0
    return FingerGains(
        finger=finger, joints=tuple(joints), fingertip_stiffness=K_f.copy(),
        joint_stiffness=K_theta, force_stiffness=K_force, joint_stiffness_diagonal=d,
        fingertip_stiffness_from_diagonal=K_tip, fingertip_stiffness_error=error,
        singular_values=s, near_singular=bool(U_lost.shape[1] > 0), lost_directions=U_lost.T,
        redundant=bool(V0.shape[1] > 0), null_space_dimension=int(V0.shape[1]),
        null_space_stiffness=(float(null_space_stiffness) * float(c) if V0.shape[1]
                              else 0.0))


__all__ = ['controlled_directions', 'controlled_mask', 'diagonal_approximation', 'exactly_lost',
           'finger_gains', 'FingerGains', 'fingertip_stiffness_base',
           'fingertip_stiffness_from_joint', 'force_stiffness', 'joint_stiffness',
           'null_space_basis', 'null_space_term', 'rigid_directions', 'RIGID_RTOL',
           'spring_directions', 'spring_upper_bounds', 'upper_bounds_kernel']
