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
Damping beside every stiffness: modal synthesis from K and the finger's inertia.

numpy and scipy only; the inertia comes from
:meth:`compliance_planner.finger_kinematics.HandModel.joint_inertia` (Pinocchio's CRBA).

Symbols, for a finger of n joints (docs/damping_and_adapters.md):

- ``M``: joint-space inertia of the finger's joints (the finger's block of the hand's mass
  matrix, other joints held), shape (n, n), kg*m^2 (revolute joints), symmetric positive
  definite; an ``armature`` (rotor inertia reflected through the gearbox, which a URDF does not
  carry) may be added to its diagonal.
- ``K``: a stiffness, shape (n, n), N*m/rad (K_theta) or (3, 3), N/m (K_f).
- ``zeta``: the damping ratio asked for every mode (1 = critical).
- Generalized eigenproblem ``K v = w^2 M v`` (eq. D1), solved by ``scipy.linalg.eigh(K, M)``,
  which returns V with ``V^T M V = I`` (M-orthonormal) and ``V^T K V = diag(w^2)``.
- Modal damping ``D = M V diag(2 zeta w) V^T M`` (eq. D2). In modal coordinates
  ``q = V eta`` the free motion ``M q'' + D q' + K q = 0`` decouples into
  ``eta_i'' + 2 zeta w_i eta_i' + w_i^2 eta_i = 0``: every mode has ratio zeta.
- Zero-stiffness modes (``w_i^2 <= rtol * max(w^2)``; also negative ones, from a force term
  K_force that makes K indefinite, which are reported): their modal damping is the configured
  floor ``zero_mode_damping`` (1/s, the rate at which the mode's velocity decays; the
  joint-space damping along that mode is ``zero_mode_damping * M``), 0 by default. Such a mode
  has no ratio (it is not oscillatory).
- Unit-mass rule ``D = 2 zeta sqrtm(K)`` (eq. D3), what impedance controllers use when they
  ignore the inertia; offered as ``method='unit_mass'``; ``sqrtm`` of the symmetric PSD K is
  taken through its eigen-decomposition (negative eigenvalues as 0).
- Fingertip (Cartesian) damping: on the directions the finger controls, U_r (shape (3, r),
  from the singular values of J), the fingertip inertia is
  ``Lambda_r = (U_r^T J M^-1 J^T U_r)^-1`` (eq. D4) and ``D_f = U_r D_r U_r^T`` with D_r from
  eq. D2 for ``(U_r^T K_f U_r, Lambda_r)`` (eq. D5). Lost directions get no damping, as they
  get no stiffness (joint_gains).
- Diagonal (one D gain per joint) controllers: ``diag(D)``, the Frobenius-nearest diagonal
  matrix (as for the P gains, eq. 6 of joint_gains), clipped to ``[0, D_max]``. Reported as in
  joint_gains: the fingertip damping the diagonal gains give,
  ``(J diag(d)^-1 J^T)^-1`` on U_r, its relative error against ``P D_f P``, and the damping
  ratios of the modes of ``(M, diag(d), diag(k))``, the system the per-joint controller builds
  (modal estimate, :func:`modal_damping_ratios`).
"""

from dataclasses import dataclass
import math

from compliance_planner.errors import InputError, ShapeError
from compliance_planner.joint_gains import (
    controlled_directions, diagonal_approximation, fingertip_stiffness_from_joint,
)
from compliance_planner.spatial import check_symmetric, FloatArray
import numpy as np
import scipy.linalg
from scipy.linalg import lapack

#: Damping methods: modal (generalized eigenproblem of K and M) or the unit-mass rule.
DAMPING_METHODS = ('modal', 'unit_mass')

#: A mode whose w^2 is below this fraction of the largest is a zero-stiffness mode.
ZERO_MODE_RTOL = 1e-9

_max_reduce = np.maximum.reduce


@dataclass(frozen=True)
class ModalDamping:
    """
    A damping matrix and the modes it was built from.

    :ivar damping: D, shape (n, n), N*m*s/rad (joint) or N*s/m (fingertip), symmetric PSD.
    :ivar natural_frequencies: w of each mode, shape (n,), rad/s, ascending (0 for
        zero-stiffness modes); all 0 for the unit-mass rule, which has no inertia.
    :ivar zero_stiffness_modes: how many modes had w^2 <= rtol * max(w^2) (these got the
        floor ``zero_mode_damping``, not 2 zeta w).
    :ivar negative_stiffness_modes: how many of those had w^2 < 0 (K indefinite, e.g. from
        a fingertip force term); they are not stabilised by damping.
    :ivar method: ``modal`` or ``unit_mass``.
    :ivar zeta: the requested damping ratio.
    """

    damping: FloatArray
    natural_frequencies: FloatArray
    zero_stiffness_modes: int
    negative_stiffness_modes: int
    method: str
    zeta: float


def _check_zeta(zeta: float) -> float:
    zeta = float(zeta)
    if not np.isfinite(zeta) or zeta < 0.0:
        raise InputError('zeta', f'damping ratio must be finite and >= 0, got {zeta}')
    return zeta


def _check_inertia(M: FloatArray, n: int) -> FloatArray:
    M = check_symmetric('M', M, rtol=1e-6)
    if M.shape != (n, n):
        raise ShapeError('M', f'({n}, {n})', str(M.shape))
    if n and float(np.linalg.eigvalsh(M)[0]) <= 0.0:
        raise InputError('M', 'inertia matrix is not positive definite')
    return M


def _symmetric_part(K: FloatArray, shape: tuple[int, int], rtol: float = 1e-6
                    ) -> FloatArray | None:
    """
    Return (K + K^T) / 2 when :func:`check_symmetric` would accept K with this shape, else None.

    The hot path's check (unchecked kernels follow it); None sends the caller to the checked
    public functions, which raise the error.
    """
    K = np.asarray(K, dtype=float)
    if K.shape != shape or not K.size:
        return None
    scale = float(_max_reduce(np.abs(K), axis=None))  # = np.abs(K).max(), no wrapper
    if not math.isfinite(scale):  # NaN or inf anywhere
        return None
    if float(_max_reduce(np.abs(K - K.T), axis=None)) > rtol * max(scale, 1e-300):
        return None
    return 0.5 * (K + K.T)


def _eigenvalues(S: FloatArray) -> FloatArray:
    """Return ``numpy.linalg.eigvalsh(S)`` of a finite symmetric matrix."""
    return np.linalg.eigvalsh(S)


def _positive_definite(M: FloatArray, n: int) -> FloatArray | None:
    """Return :func:`_check_inertia` of M when it would pass, else None."""
    M = _symmetric_part(M, (n, n))
    if M is None or not float(_eigenvalues(M)[0]) > 0.0:
        return None
    return M


def _eigh_pair(K: FloatArray, M: FloatArray) -> tuple[FloatArray, FloatArray]:
    """
    Return ``scipy.linalg.eigh(K, M)`` for finite symmetric K, M (M positive definite).

    The LAPACK driver that eigh uses for this problem (``dsygvd``, lower triangle), without
    eigh's argument checks: the same results, bit for bit.
    """
    w2, V, info = lapack.dsygvd(K, M, itype=1, jobz='V', uplo='L')
    if info != 0:
        return scipy.linalg.eigh(K, M)  # raises eigh's error
    return w2, V


def _modal_kernel(K: FloatArray, M: FloatArray, zeta: float, zero_mode_damping: float,
                  rtol: float) -> tuple[FloatArray, FloatArray, int, int]:
    """
    Return (D, w, zero modes, negative modes) of eq. D1, D2, inputs unchecked.

    The per-mode terms are taken on Python floats (n is a finger's few joints: numpy's call
    overhead would dominate); they are the same IEEE operations as the array form.

    :param K: symmetric stiffness, shape (n, n), n >= 1, finite.
    :param M: symmetric positive definite inertia, shape (n, n).
    """
    w2, V = _eigh_pair(K, M)  # eq. (D1): V^T M V = I, V^T K V = diag(w2), w2 ascending
    values = w2.tolist()
    scale = max(abs(values[0]), abs(values[-1]), 1e-300)  # = max(|w2|), w2 sorted
    limit, negative = rtol * scale, -rtol * scale
    twice_zeta = 2.0 * zeta
    w, modal = [], []
    zeros = negatives = 0
    for x in values:
        if x <= limit:  # a zero-stiffness mode: the floor
            zeros += 1
            negatives += x < negative
            w.append(0.0)
            modal.append(zero_mode_damping)
        else:
            wi = math.sqrt(x)
            w.append(wi)
            modal.append(twice_zeta * wi)
    MV = M @ V
    D = (MV * np.array(modal)) @ MV.T  # eq. (D2)
    D = 0.5 * (D + D.T)
    return D, np.array(w), zeros, negatives


def _symmetric_parts(K: FloatArray, rtol: float = 1e-6) -> tuple[FloatArray, FloatArray]:
    """
    Return ((K + K^T) / 2, accepted) for a stack K of shape (b, n, n), n >= 1.

    ``accepted[i]`` is True when :func:`_symmetric_part` would accept ``K[i]`` (finite,
    symmetric to ``rtol`` of its largest magnitude); the rows it rejects are meaningless.
    """
    b = K.shape[0]
    scale = _max_reduce(np.abs(K).reshape(b, -1), axis=1)  # NaN where K[i] has a NaN
    with np.errstate(invalid='ignore'):  # inf - inf: rejected by the scale anyway
        asym = _max_reduce(np.abs(K - K.transpose(0, 2, 1)).reshape(b, -1), axis=1)
    accepted = np.isfinite(scale) & (asym <= rtol * np.maximum(scale, 1e-300))
    return 0.5 * (K + K.transpose(0, 2, 1)), accepted


def _cholesky_factors(M: FloatArray) -> tuple[FloatArray, FloatArray] | None:
    """
    Return (L, L^-1) with ``M = L L^T`` for a symmetric positive definite M, or None.

    The factors of the batched modal kernel (:func:`_modal_kernel_batch`); None when the
    factorization fails or is not finite (the caller then uses the checked functions).
    """
    try:
        L = np.linalg.cholesky(M)
    except np.linalg.LinAlgError:
        return None
    Linv = scipy.linalg.solve_triangular(L, np.eye(L.shape[0]), lower=True)
    if not (np.all(np.isfinite(L)) and np.all(np.isfinite(Linv))):
        return None
    return L, Linv


def _modal_kernel_batch(K: FloatArray, G: FloatArray, B: FloatArray, zeta: float,
                        zero_mode_damping: float, rtol: float
                        ) -> tuple[FloatArray, FloatArray]:
    """
    Return (D, modal): the modal damping (eq. D1, D2) of a stack of problems, inputs unchecked.

    Problem i is ``K_i v = w^2 M_i v`` given through a factor of its inertia: with
    ``M_i = L_i L_i^T``, ``G_i = L_i^-1 C_i`` and ``B_i = C_i^T L_i`` for a map ``C_i`` (the
    identity for the joint space, ``U_r^T`` for the fingertip), the standard symmetric problem
    ``G_i K_i G_i^T y = w^2 y`` has the modes ``v = L_i^-T y`` and the damping
    ``C_i^T M V diag(modal) V^T M C_i = (B_i Y) diag(modal) (B_i Y)^T``. The zero-mode rule
    is :func:`_modal_kernel`'s (``w^2 <= rtol max|w^2|`` gets ``zero_mode_damping``). Agrees
    with :func:`_modal_kernel` (LAPACK's generalized driver, which makes the same reduction)
    to roundoff, not bit for bit.

    Zero padding is allowed: a problem padded with zero rows and columns of K and G (and zero
    columns of B) gets extra zero modes, which neither change ``max|w^2|`` nor reach D (B maps
    them to zero; a cluster of zero modes all get the same floor, so their mixing does not
    matter).

    :param K: symmetric stiffnesses, shape (b, m, m), finite.
    :param G: shape (b, k, m).
    :param B: shape (b, p, k).
    :param zeta: damping ratio, >= 0.
    :param zero_mode_damping: the floor, >= 0.
    :param rtol: zero-mode threshold relative to ``max|w^2|``.
    :return: D, shape (b, p, p), exactly symmetric; the modal dampings, shape (b, k), 1/s,
        ascending when ``zero_mode_damping`` is 0. A problem that overflowed has a modal
        damping that is not finite (its D is meaningless: the caller uses the checked
        functions).
    :raises numpy.linalg.LinAlgError: when an eigen-decomposition does not converge.
    """
    A = G @ K @ G.transpose(0, 2, 1)  # symmetric to roundoff; eigh reads the lower triangle
    w2, Y = np.linalg.eigh(A)  # ascending
    scale = _max_reduce(np.abs(w2), axis=1)  # NaN or inf where a problem overflowed
    zero = w2 <= (rtol * np.maximum(scale, 1e-300))[:, None]
    modal = np.sqrt(np.maximum(w2, 0.0))
    modal *= 2.0 * zeta
    modal[zero] = zero_mode_damping
    BY = B @ Y
    D = (BY * modal[:, None, :]) @ BY.transpose(0, 2, 1)
    D = D + D.transpose(0, 2, 1)
    D *= 0.5
    return D, modal


def _fingertip_inertia_kernel(J: FloatArray, M: FloatArray, singular_value_min: float
                              ) -> tuple[FloatArray, FloatArray]:
    """Return :func:`fingertip_inertia` of a checked J (3, n) and symmetric PD M (n, n)."""
    _, U_r, _ = controlled_directions(J, singular_value_min)
    if U_r.shape[1] == 0:
        return np.zeros((0, 0)), U_r
    JU = U_r.T @ J  # (r, n)
    try:
        C = JU @ np.linalg.solve(M, JU.T)
        Lam = np.linalg.inv(0.5 * (C + C.T))
    except np.linalg.LinAlgError:
        raise InputError('J', 'the fingertip inertia (J M^-1 J^T)^-1 is singular on the '
                              'controlled directions (a singular value of J too small for '
                              'singular_value_min, or M too large)') from None
    return 0.5 * (Lam + Lam.T), U_r


def _finite_damping(D: FloatArray) -> FloatArray:
    """Return D, or raise InputError when it is not finite (an overflow of finite inputs)."""
    if not np.all(np.isfinite(D)):
        raise InputError('damping', 'is not finite (it overflows: zeta, K or M too large)')
    return D


def modal_damping(K: FloatArray, M: FloatArray, *, zeta: float = 1.0,
                  zero_mode_damping: float = 0.0, rtol: float = ZERO_MODE_RTOL
                  ) -> ModalDamping:
    """
    Return D = M V diag(2 zeta w) V^T M, which gives every mode of (M, D, K) the ratio zeta.

    Solves ``K v = w^2 M v`` with ``V^T M V = I`` (eq. D1, D2). Zero-stiffness modes get the
    modal damping ``zero_mode_damping`` (1/s) instead of ``2 zeta w`` = 0.

    :param K: stiffness, shape (n, n), symmetric (its symmetric part is used).
    :param M: inertia, shape (n, n), symmetric positive definite.
    :param zeta: damping ratio, >= 0.
    :param zero_mode_damping: modal damping of zero-stiffness modes, 1/s, >= 0.
    :param rtol: w^2 <= rtol * max(|w^2|) is a zero-stiffness mode.
    :return: the damping and its modes.
    :raises ShapeError: if K and M do not conform.
    :raises InputError: for a non-finite or asymmetric K, an M not positive definite, a
        negative zeta or floor, K and M whose eigenproblem does not solve (entries near the
        limits of a double), or a damping that overflows.
    """
    zeta = _check_zeta(zeta)
    K = check_symmetric('K', K, rtol=1e-6)
    n = K.shape[0]
    M = _check_inertia(M, n)
    if not np.isfinite(zero_mode_damping) or zero_mode_damping < 0.0:
        raise InputError('zero_mode_damping', f'must be finite and >= 0, got {zero_mode_damping}')
    if n == 0:
        return ModalDamping(np.zeros((0, 0)), np.zeros(0), 0, 0, 'modal', zeta)
    try:
        D, w, zeros, negatives = _modal_kernel(K, M, zeta, float(zero_mode_damping), rtol)
    except np.linalg.LinAlgError as exc:
        raise InputError('K', f'the eigenproblem K v = w^2 M v does not solve ({exc}): K or M '
                              'has entries too large or too small (near the limits of a '
                              'double)') from None
    return ModalDamping(_finite_damping(D), w, zeros, negatives, 'modal', zeta)


def unit_mass_damping(K: FloatArray, *, zeta: float = 1.0) -> ModalDamping:
    """
    Return D = 2 zeta sqrtm(K), the unit-mass rule (eq. D3).

    It gives the ratio zeta only when M = I (in the units of K); kept as an option because
    most impedance controllers use it.

    :param K: stiffness, shape (n, n), symmetric; negative eigenvalues count as 0.
    :param zeta: damping ratio, >= 0.
    :return: the damping (natural frequencies 0: the rule knows no inertia).
    """
    zeta = _check_zeta(zeta)
    K = check_symmetric('K', K, rtol=1e-6)
    n = K.shape[0]
    if n == 0:
        return ModalDamping(np.zeros((0, 0)), np.zeros(0), 0, 0, 'unit_mass', zeta)
    lam, U = np.linalg.eigh(K)
    scale = max(float(np.max(np.abs(lam))), 1e-300)
    zero = lam <= ZERO_MODE_RTOL * scale
    D = (U * (2.0 * zeta * np.sqrt(np.maximum(lam, 0.0)))) @ U.T
    return ModalDamping(_finite_damping(0.5 * (D + D.T)), np.zeros(n),
                        int(np.count_nonzero(zero)),
                        int(np.count_nonzero(lam < -ZERO_MODE_RTOL * scale)), 'unit_mass', zeta)


def damping_for(K: FloatArray, M: FloatArray | None, *, zeta: float = 1.0,
                method: str = 'modal', zero_mode_damping: float = 0.0) -> ModalDamping:
    """
    Return the damping of K by the chosen method.

    :param K: stiffness, shape (n, n).
    :param M: inertia, shape (n, n) (ignored by ``unit_mass``; required by ``modal``).
    :param zeta: damping ratio.
    :param method: ``modal`` or ``unit_mass``.
    :param zero_mode_damping: modal damping of zero-stiffness modes, 1/s (``modal`` only).
    :return: the damping.
    :raises InputError: for an unknown method, or ``modal`` without M.
    """
    if method == 'modal':
        if M is None:
            raise InputError('M', "method 'modal' needs the inertia matrix")
        return modal_damping(K, M, zeta=zeta, zero_mode_damping=zero_mode_damping)
    if method == 'unit_mass':
        return unit_mass_damping(K, zeta=zeta)
    raise InputError('method', f"expected one of {', '.join(DAMPING_METHODS)}, got {method!r}")


def state_matrix(M: FloatArray, D: FloatArray, K: FloatArray) -> FloatArray:
    """
    Return A = [[0, I], [-M^-1 K, -M^-1 D]], the state matrix of M q'' + D q' + K q = 0.

    :param M: inertia, shape (n, n).
    :param D: damping, shape (n, n).
    :param K: stiffness, shape (n, n).
    :return: A, shape (2n, 2n).
    """
    M = np.asarray(M, dtype=float)
    n = M.shape[0]
    Minv = np.linalg.inv(M)
    A = np.zeros((2 * n, 2 * n))
    A[:n, n:] = np.eye(n)
    A[n:, :n] = -Minv @ np.asarray(K, dtype=float)
    A[n:, n:] = -Minv @ np.asarray(D, dtype=float)
    return A


def damping_ratios(M: FloatArray, D: FloatArray, K: FloatArray, *, rtol: float = 1e-6
                   ) -> FloatArray:
    """
    Return the damping ratios of the modes of (M, D, K) from the state matrix's eigenvalues.

    An under-damped mode is a complex pair lambda, with ratio ``-Re(lambda) / |lambda|``. A
    critically damped mode is a (numerically split) repeated real root: two real roots whose
    ratio is within ``1 + sqrt(rtol)`` give ``(l1 + l2) / (-2 sqrt(l1 l2))`` (about 1). The
    other real roots (over-damped modes, and the 0 and -floor roots of a zero-stiffness mode)
    are not reported: the number of ratios is then less than n.

    :param M: inertia, shape (n, n).
    :param D: damping, shape (n, n).
    :param K: stiffness, shape (n, n).
    :param rtol: |Im| and |lambda| below rtol times the largest modulus count as 0.
    :return: the ratios, ascending.
    """
    lam = np.linalg.eigvals(state_matrix(M, D, K))
    scale = max(float(np.max(np.abs(lam), initial=0.0)), 1e-300)
    out = [float(-z.real / abs(z)) for z in lam[lam.imag > rtol * scale]]
    real = np.sort(lam[np.abs(lam.imag) <= rtol * scale].real)
    real = real[np.abs(real) > rtol * scale]
    i = 0
    while i + 1 < real.size:
        a, b = real[i], real[i + 1]
        if a < 0.0 and b < 0.0 and a / b <= 1.0 + np.sqrt(rtol):
            out.append(float((a + b) / (-2.0 * np.sqrt(a * b))))
            i += 2
        else:
            i += 1
    return np.sort(np.array(out))


def modal_damping_ratios(M: FloatArray, D: FloatArray, K: FloatArray, *,
                         rtol: float = ZERO_MODE_RTOL) -> FloatArray:
    """
    Return ``v_i^T D v_i / (2 w_i)`` for every mode (w_i > 0) of ``K v = w^2 M v``.

    Exact for a damping that the modes of (K, M) decouple (eq. D2); for any other damping
    (diagonal gains) it is the usual modal estimate that neglects the coupling of the modes
    through D. Unlike :func:`damping_ratios` it reports over-damped modes too (ratio > 1).

    :param M: inertia, shape (n, n), positive definite.
    :param D: damping, shape (n, n).
    :param K: stiffness, shape (n, n).
    :param rtol: w^2 <= rtol * max(w^2) is a zero-stiffness mode (left out).
    :return: one ratio per mode with stiffness, in ascending order of w.
    """
    K = 0.5 * (np.asarray(K, float) + np.asarray(K, float).T)
    M = 0.5 * (np.asarray(M, float) + np.asarray(M, float).T)
    if K.shape[0] == 0:
        return np.zeros(0)
    w2, V = scipy.linalg.eigh(K, M)
    keep = w2 > rtol * max(float(np.max(np.abs(w2))), 1e-300)
    V = V[:, keep]
    w = np.sqrt(w2[keep])
    return np.einsum('ji,jk,ki->i', V, np.asarray(D, float), V) / (2.0 * w)


def fingertip_inertia(J: FloatArray, M: FloatArray, *, singular_value_min: float = 0.0
                      ) -> tuple[FloatArray, FloatArray]:
    """
    Return the fingertip inertia on the directions the finger controls (eq. D4).

    :param J: contact Jacobian, base frame, shape (3, n), m/rad.
    :param M: joint inertia, shape (n, n), kg*m^2.
    :param singular_value_min: singular values of J below this are lost directions, m/rad.
    :return: (Lambda_r, shape (r, r), kg; U_r, shape (3, r), base frame). The full-space
        fingertip inertia is ``U_r Lambda_r U_r^T`` (zero along lost directions).
    """
    J = np.asarray(J, dtype=float)
    if J.ndim != 2 or J.shape[0] != 3:
        raise ShapeError('J', '(3, n)', str(J.shape))
    M = _check_inertia(M, J.shape[1])
    return _fingertip_inertia_kernel(J, M, singular_value_min)


@dataclass(frozen=True)
class FingerDamping:
    """
    The damping of one finger, beside its stiffness (a companion of ``FingerGains``).

    :ivar finger: finger name.
    :ivar joints: joint names, in column order.
    :ivar method: ``modal`` or ``unit_mass``.
    :ivar zeta: requested damping ratio.
    :ivar joint_inertia: M used (with armature), shape (n, n), kg*m^2.
    :ivar joint_damping: D_theta, shape (n, n), N*m*s/rad.
    :ivar natural_frequencies: joint-space modes' w, shape (n,), rad/s.
    :ivar zero_stiffness_modes: joint-space modes without stiffness (they got the floor).
    :ivar negative_stiffness_modes: joint-space modes with negative stiffness (reported).
    :ivar joint_damping_diagonal: one D gain per joint, shape (n,), N*m*s/rad.
    :ivar fingertip_inertia: U_r Lambda_r U_r^T, shape (3, 3), base frame, kg.
    :ivar fingertip_damping: D_f, shape (3, 3), base frame, N*s/m.
    :ivar fingertip_damping_from_diagonal: what the diagonal D gains give at the fingertip,
        shape (3, 3), base frame, N*s/m.
    :ivar fingertip_damping_error: ``||D_diag_tip - P D_f P||_F / ||D_f||_F`` (0 when D_f is
        zero).
    :ivar diagonal_damping_ratios: modal damping ratios of (M, diag(d), diag(k)), the system
        per-joint controllers build (:func:`modal_damping_ratios`), in ascending order of
        frequency; compare with zeta.
    """

    finger: str
    joints: tuple[str, ...]
    method: str
    zeta: float
    joint_inertia: FloatArray
    joint_damping: FloatArray
    natural_frequencies: FloatArray
    zero_stiffness_modes: int
    negative_stiffness_modes: int
    joint_damping_diagonal: FloatArray
    fingertip_inertia: FloatArray
    fingertip_damping: FloatArray
    fingertip_damping_from_diagonal: FloatArray
    fingertip_damping_error: float
    diagonal_damping_ratios: FloatArray

    def to_dict(self) -> dict:
        """Return the JSON form (matrices as lists of rows)."""
        return {
            'joints': list(self.joints), 'method': self.method, 'zeta': self.zeta,
            'joint_inertia': self.joint_inertia.tolist(),
            'joint_damping': self.joint_damping.tolist(),
            'natural_frequencies': self.natural_frequencies.tolist(),
            'zero_stiffness_modes': self.zero_stiffness_modes,
            'negative_stiffness_modes': self.negative_stiffness_modes,
            'joint_damping_diagonal': self.joint_damping_diagonal.tolist(),
            'fingertip_inertia': self.fingertip_inertia.tolist(),
            'fingertip_damping': self.fingertip_damping.tolist(),
            'fingertip_damping_from_diagonal': self.fingertip_damping_from_diagonal.tolist(),
            'fingertip_damping_error': self.fingertip_damping_error,
            'diagonal_damping_ratios': self.diagonal_damping_ratios.tolist(),
        }


def fingertip_damping(K_f: FloatArray, J: FloatArray, M: FloatArray, *, zeta: float = 1.0,
                      method: str = 'modal', zero_mode_damping: float = 0.0,
                      singular_value_min: float = 0.0) -> tuple[FloatArray, FloatArray]:
    """
    Return the fingertip damping D_f for K_f on the controlled directions (eq. D5).

    :param K_f: fingertip stiffness, base frame, shape (3, 3), N/m.
    :param J: contact Jacobian, base frame, shape (3, n), m/rad.
    :param M: joint inertia, shape (n, n), kg*m^2.
    :param zeta: damping ratio.
    :param method: ``modal`` (with the fingertip inertia) or ``unit_mass``.
    :param zero_mode_damping: modal damping of zero-stiffness modes, 1/s.
    :param singular_value_min: singular values of J below this are lost directions, m/rad.
    :return: (D_f, shape (3, 3), N*s/m; fingertip inertia U_r Lambda_r U_r^T, (3, 3), kg),
        base frame.
    """
    K_f = check_symmetric('K_f', K_f, rtol=1e-6)
    if K_f.shape != (3, 3):
        raise ShapeError('K_f', '(3, 3)', str(K_f.shape))
    Lam, U_r = fingertip_inertia(J, M, singular_value_min=singular_value_min)
    if U_r.shape[1] == 0:
        return np.zeros((3, 3)), np.zeros((3, 3))
    K_r = U_r.T @ K_f @ U_r
    D_r = damping_for(K_r, Lam, zeta=zeta, method=method,
                      zero_mode_damping=zero_mode_damping).damping
    return U_r @ D_r @ U_r.T, U_r @ Lam @ U_r.T


def finger_damping(*, finger: str, joints: tuple[str, ...], J: FloatArray, M: FloatArray,
                   K_theta: FloatArray, K_f: FloatArray,
                   joint_stiffness_diagonal: FloatArray | None = None, zeta: float = 1.0,
                   method: str = 'modal', zero_mode_damping: float = 0.0,
                   armature: FloatArray | float = 0.0,
                   joint_damping_max: FloatArray | None = None,
                   singular_value_min: float = 0.0) -> FingerDamping:
    """
    Compute a finger's joint and fingertip damping, its diagonal projection and its report.

    :param finger: finger name.
    :param joints: joint names, shape (n,).
    :param J: contact Jacobian, base frame, shape (3, n), m/rad.
    :param M: the finger's joint inertia (``HandModel.joint_inertia``), shape (n, n), kg*m^2.
    :param K_theta: planned joint stiffness, shape (n, n), N*m/rad.
    :param K_f: planned fingertip stiffness, base frame, shape (3, 3), N/m.
    :param joint_stiffness_diagonal: the P gains actually sent to per-joint controllers,
        shape (n,), N*m/rad (default ``diag(K_theta)`` clipped at 0); used for the report.
    :param zeta: damping ratio (1 = critical).
    :param method: ``modal`` or ``unit_mass``.
    :param zero_mode_damping: modal damping of zero-stiffness modes, 1/s.
    :param armature: rotor inertia added to diag(M), scalar or shape (n,), kg*m^2.
    :param joint_damping_max: upper limit of the diagonal D gains, shape (n,), N*m*s/rad.
    :param singular_value_min: singular values of J below this are lost directions, m/rad.
    :return: the finger's damping.
    """
    J = np.asarray(J, dtype=float)
    if J.ndim != 2 or J.shape[0] != 3:
        raise ShapeError('J', '(3, n)', str(J.shape))
    n = J.shape[1]
    if len(joints) != n:
        raise ShapeError('joints', f'{n} names', f'{len(joints)} names')
    arm = np.broadcast_to(np.asarray(armature, dtype=float), (n,))
    if not np.all(np.isfinite(arm)) or np.any(arm < 0.0):
        raise InputError('armature', f'must be finite and >= 0, got {arm.tolist()}')
    M = _check_inertia(M, n) + np.diag(arm)
    joint = damping_for(K_theta, M, zeta=zeta, method=method,
                        zero_mode_damping=zero_mode_damping)
    d = diagonal_approximation(joint.damping, joint_stiffness_max=joint_damping_max,
                               limit_name='joint_damping_max')
    D_f, Lam = fingertip_damping(K_f, J, M, zeta=zeta, method=method,
                                 zero_mode_damping=zero_mode_damping,
                                 singular_value_min=singular_value_min)
    # the fingertip map of a damping is the map of a stiffness: (J D^-1 J^T)^-1 on U_r
    D_tip = fingertip_stiffness_from_joint(J, np.diag(d), singular_value_min=singular_value_min)
    _, U_r, _ = controlled_directions(J, singular_value_min)
    P = U_r @ U_r.T
    norm_f = float(np.linalg.norm(D_f))
    error = float(np.linalg.norm(D_tip - P @ D_f @ P)) / norm_f if norm_f > 0.0 else 0.0
    k = (np.maximum(np.diag(np.asarray(K_theta, dtype=float)), 0.0)
         if joint_stiffness_diagonal is None
         else np.asarray(joint_stiffness_diagonal, dtype=float).reshape(-1))
    if k.shape != (n,):
        raise ShapeError('joint_stiffness_diagonal', f'({n},)', str(k.shape))
    if not (np.all(np.isfinite(k)) and np.all(k >= 0.0)):
        raise InputError('joint_stiffness_diagonal', f'must be finite and >= 0, got {k.tolist()}')
    ratios = modal_damping_ratios(M, np.diag(d), np.diag(k))
    return FingerDamping(
        finger=finger, joints=tuple(joints), method=joint.method, zeta=joint.zeta,
        joint_inertia=M, joint_damping=joint.damping,
        natural_frequencies=joint.natural_frequencies,
        zero_stiffness_modes=joint.zero_stiffness_modes,
        negative_stiffness_modes=joint.negative_stiffness_modes, joint_damping_diagonal=d,
        fingertip_inertia=Lam, fingertip_damping=D_f, fingertip_damping_from_diagonal=D_tip,
        fingertip_damping_error=error, diagonal_damping_ratios=ratios)


__all__ = ['DAMPING_METHODS', 'damping_for', 'damping_ratios', 'finger_damping',
           'FingerDamping', 'fingertip_damping', 'fingertip_inertia', 'modal_damping',
           'modal_damping_ratios', 'ModalDamping', 'state_matrix', 'unit_mass_damping',
           'ZERO_MODE_RTOL']
