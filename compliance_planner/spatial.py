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
Conventions, stated once for the whole package, and the small frame helpers that use them.

Conventions
-----------
- Units are SI: m, rad, N, N*m; translational stiffness N/m, rotational N*m/rad, couplings
  between a translation and a rotation N/rad (= N*m/m).
- Operational displacements and wrenches are ordered linear first: ``x, y, z, rx, ry, rz`` in
  space (rx, ry, rz the small rotations about x, y, z; the paper's gamma, beta, alpha) and
  ``x, y, phi`` in the plane. This is the order of geometry_msgs, Pinocchio's Motion/Force and
  REP 103 covariances.
- A 6x6 (3x3) matrix is flattened row-major. The unique elements of a symmetric stiffness
  (the paper's K_oo) are its upper triangle in row-major order, named ``a_b``:
  ``x_x, x_y, x_z, x_rx, x_ry, x_rz, y_y, ..., rz_rz`` (21) and
  ``x_x, x_y, x_phi, y_y, y_phi, phi_phi`` (6).
- Quaternions are ``(x, y, z, w)``, as in geometry_msgs.
- Frames go in names: ``T_a_b`` is the pose of frame b in frame a (Pinocchio's ``aMb``),
  ``R_a_b`` its rotation (columns are b's axes expressed in a) and ``p_a_b`` its origin in a;
  a ``_<frame>`` suffix says in which frame a vector is expressed (``r_obj``, ``f_contact``).
- Matrices in files and JSON are lists of rows.
"""

from dataclasses import dataclass
from functools import lru_cache
import math

from compliance_planner.errors import InputError, ShapeError
import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

SPATIAL_AXES = ('x', 'y', 'z', 'rx', 'ry', 'rz')
PLANAR_AXES = ('x', 'y', 'phi')

#: Relative tolerance on a quaternion's norm before it is rejected as not unit.
QUATERNION_NORM_TOLERANCE = 1e-6
#: A quaternion given by a person or a message whose norm is off by less than this is
#: renormalized (:func:`rotation_from_quaternion`: four decimals, a float32), else rejected.
QUATERNION_ACCEPT_TOLERANCE = 1e-3
#: The least roundoff allowance below zero for an eigenvalue of a matrix checked to be PSD:
#: 1024 units of the smallest subnormal, where a relative one (``1e-6 * scale``) of a
#: subnormal matrix underflows to 0.
PSD_FLOOR = 1024 * float(np.finfo(float).smallest_subnormal)


def axes_for(space: str) -> tuple[str, ...]:
    """
    Return the operational axis names of a space.

    :param space: ``'spatial'`` or ``'planar'``.
    :return: the axis names, linear first.
    :raises InputError: for any other space.
    """
    if space == 'spatial':
        return SPATIAL_AXES
    if space == 'planar':
        return PLANAR_AXES
    raise InputError('space', f"expected 'spatial' or 'planar', got {space!r}")


@lru_cache(maxsize=None)
def upper_triangle_indices(n: int) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    """
    Return row and column indices of the upper triangle of an n x n matrix, row-major.

    The arrays are cached per n and read-only.

    :param n: matrix size.
    :return: (rows, cols), each of length n (n + 1) / 2.
    """
    rows, cols = np.triu_indices(n)
    rows.flags.writeable = False
    cols.flags.writeable = False
    return rows, cols


@lru_cache(maxsize=None)
def element_names(space: str) -> tuple[str, ...]:
    """
    Return the names of the unique stiffness elements (K_oo) of a space, in order.

    :param space: ``'spatial'`` (21 names) or ``'planar'`` (6 names).
    :return: names ``a_b`` over the upper triangle in row-major order.
    """
    axes = axes_for(space)
    rows, cols = upper_triangle_indices(len(axes))
    return tuple(f'{axes[i]}_{axes[j]}' for i, j in zip(rows, cols))


def negative_weight(W: FloatArray, space: str) -> str | None:
    """
    Return why element weights are not all >= 0, naming the first negative one, or None.

    :param W: weights, shape (n, n), the axes of ``space`` (checked finite).
    :param space: ``'spatial'`` or ``'planar'``.
    :return: e.g. ``'weights must be >= 0; x_rx is -1'``.
    """
    W = np.asarray(W, dtype=float)
    bad = np.argwhere(W < 0)
    if not bad.size:
        return None
    axes = axes_for(space)
    i, j = sorted(bad[0].tolist())
    return f'weights must be >= 0; {axes[i]}_{axes[j]} is {W[i, j]:.6g}'


def symmetric_to_elements(K: FloatArray) -> FloatArray:
    """
    Flatten a symmetric matrix into its unique elements (upper triangle, row-major).

    :param K: square matrix, shape (n, n).
    :return: vector, shape (n (n + 1) / 2,).
    """
    K = np.asarray(K, dtype=float)
    if K.ndim == 2 and K.shape[0] == K.shape[1]:
        return K.take(upper_triangle_flat_index(K.shape[0]))  # one gather, same values
    rows, cols = upper_triangle_indices(K.shape[0])
    return K[rows, cols]


@lru_cache(maxsize=None)
def upper_triangle_flat_index(n: int) -> npt.NDArray[np.intp]:
    """
    Return the row-major flat indices of the upper triangle of an n x n matrix.

    ``K.take(upper_triangle_flat_index(n))`` equals ``K[rows, cols]`` of
    :func:`upper_triangle_indices`. Cached per n and read-only.

    :param n: matrix size.
    :return: indices, shape (n (n + 1) / 2,).
    """
    rows, cols = upper_triangle_indices(n)
    flat = rows * n + cols
    flat.flags.writeable = False
    return flat


def elements_to_symmetric(k: FloatArray, n: int) -> FloatArray:
    """
    Build the symmetric n x n matrix whose upper triangle (row-major) is ``k``.

    :param k: unique elements, shape (n (n + 1) / 2,).
    :param n: matrix size (6 spatial, 3 planar).
    :return: symmetric matrix, shape (n, n).
    :raises ShapeError: if k has the wrong length.
    """
    k = np.asarray(k, dtype=float).reshape(-1)
    expected = n * (n + 1) // 2
    if k.size != expected:
        raise ShapeError('stiffness elements', f'({expected},)', f'({k.size},)')
    return k[symmetric_gather_index(n)].reshape(n, n)


@lru_cache(maxsize=None)
def symmetric_gather_index(n: int) -> npt.NDArray[np.intp]:
    """
    Return, for each entry of an n x n matrix (row-major), the index of its unique element.

    ``k[symmetric_gather_index(n)].reshape(n, n)`` is the symmetric matrix of the elements ``k``
    (one gather instead of two scatters). Cached per n and read-only.

    :param n: matrix size.
    :return: indices, shape (n * n,).
    """
    rows, cols = upper_triangle_indices(n)
    index = np.zeros((n, n), dtype=np.intp)
    index[rows, cols] = np.arange(rows.size)
    index[cols, rows] = np.arange(rows.size)
    index = index.reshape(-1)
    index.flags.writeable = False
    return index


def skew(v: FloatArray) -> FloatArray:
    """
    Return the cross-product matrix [v]x of a 3-vector v (so [v]x w = v x w).

    :param v: vector, shape (3,).
    :return: matrix, shape (3, 3).
    """
    x, y, z = np.asarray(v, dtype=float).reshape(3)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def _norm_of_finite(q: FloatArray) -> float:
    """
    Return the 2-norm of a finite vector: the bits of numpy.linalg.norm, without its warning.

    A norm that overflows (entries above about 1e154) is inf, which no unit-norm check takes;
    numpy.vdot does not raise the overflow warning that a library caller running with
    warnings as errors would get from numpy.linalg.norm. As numpy.linalg.norm, it takes the
    products of a contiguous copy of a strided view (their sum may differ in the last bit).
    """
    q = q.ravel(order='K')
    return math.sqrt(float(np.vdot(q, q)))


def quaternion_to_rotation(q_xyzw: FloatArray, *, field: str = 'orientation') -> FloatArray:
    """
    Convert a unit quaternion (x, y, z, w) to a rotation matrix.

    :param q_xyzw: quaternion, shape (4,), order (x, y, z, w).
    :param field: name used in error messages.
    :return: rotation matrix, shape (3, 3).
    :raises ShapeError: if q has not 4 values.
    :raises InputError: if q is not finite or not of unit norm.
    """
    q = np.asarray(q_xyzw, dtype=float).reshape(-1)
    if q.size != 4:
        raise ShapeError(field, '4 values (x, y, z, w)', f'{q.size} values')
    if not np.all(np.isfinite(q)):
        raise InputError(field, 'quaternion has a non-finite value')
    norm = _norm_of_finite(q)
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise InputError(field, f'quaternion is not of unit norm (norm {norm:.6g})')
    x, y, z, w = q / norm
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def rotation_from_quaternion(field_name: str, q: FloatArray) -> FloatArray:
    """
    Return the rotation of a quaternion (x, y, z, w), renormalizing small norm errors.

    Inputs (messages, grasp files) take quaternions whose norm is within
    :data:`QUATERNION_ACCEPT_TOLERANCE` of 1, e.g. ``[0, 0.7071, 0, 0.7071]``.

    :param field_name: field named in errors.
    :param q: shape (4,).
    :raises ShapeError: if q has not 4 values.
    :raises InputError: for a non-finite or clearly non-unit quaternion.
    """
    q = np.asarray(q, dtype=float)
    if q.size != 4:
        raise ShapeError(field_name, '4 values (x, y, z, w)', f'{q.size} values')
    if not np.all(np.isfinite(q)):
        raise InputError(field_name, 'quaternion has a non-finite value')
    norm = _norm_of_finite(q)
    if abs(norm - 1.0) > QUATERNION_ACCEPT_TOLERANCE:
        raise InputError(field_name, f'quaternion is not of unit norm (norm {norm:.6g})')
    q = q / norm
    assert abs(float(np.linalg.norm(q)) - 1.0) <= QUATERNION_NORM_TOLERANCE
    return quaternion_to_rotation(q, field=field_name)


def _rotation_terms() -> tuple[FloatArray, FloatArray]:
    """
    Return C (16, 9), c (9,): row-major R = vec(q q^T) @ C + c for a unit q (x, y, z, w).

    The terms of :func:`quaternion_to_rotation`, e.g. R00 = 1 - 2 (y y + z z) and
    R01 = 2 (x y - z w), as one linear map of the products q_a q_b (a <= b).
    """
    x, y, z, w = range(4)
    terms = {  # (row, column): [(coefficient, a, b)], and the constant 1 on the diagonal
        (0, 0): [(-2, y, y), (-2, z, z)], (0, 1): [(2, x, y), (-2, z, w)],
        (0, 2): [(2, x, z), (2, y, w)], (1, 0): [(2, x, y), (2, z, w)],
        (1, 1): [(-2, x, x), (-2, z, z)], (1, 2): [(2, y, z), (-2, x, w)],
        (2, 0): [(2, x, z), (-2, y, w)], (2, 1): [(2, y, z), (2, x, w)],
        (2, 2): [(-2, x, x), (-2, y, y)]}
    C = np.zeros((16, 9))
    for (i, j), products in terms.items():
        for coefficient, a, b in products:
            C[4 * a + b, 3 * i + j] = coefficient
    return C, np.eye(3).reshape(9)


_ROTATION_OF_QQ, _ROTATION_ONE = _rotation_terms()


def quaternions_to_rotations(q_xyzw: FloatArray) -> FloatArray:
    """
    Return the rotations of unit quaternions (x, y, z, w), all at once, unchecked.

    The stacked form of :func:`quaternion_to_rotation` (its terms to roundoff) for callers
    that have checked the quaternions and normalized them; a row that is not finite gives a
    rotation that is not.

    :param q_xyzw: shape (n, 4), unit norm.
    :return: shape (n, 3, 3).
    """
    q = np.asarray(q_xyzw, dtype=float).reshape(-1, 4)
    R = (q[:, :, None] * q[:, None, :]).reshape(-1, 16) @ _ROTATION_OF_QQ + _ROTATION_ONE
    return R.reshape(-1, 3, 3)


def rotation_to_quaternion(R: FloatArray) -> FloatArray:
    """
    Convert a rotation matrix to a unit quaternion (x, y, z, w) with w >= 0.

    :param R: rotation matrix, shape (3, 3).
    :return: quaternion, shape (4,).
    """
    R = np.asarray(R, dtype=float)
    trace = np.trace(R)
    if trace > 0.0:
        s = 2.0 * np.sqrt(trace + 1.0)
        q = np.array([(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s,
                      (R[1, 0] - R[0, 1]) / s, 0.25 * s])
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = np.zeros(4)
        q[i] = 0.25 * s
        q[j] = (R[j, i] + R[i, j]) / s
        q[k] = (R[k, i] + R[i, k]) / s
        q[3] = (R[k, j] - R[j, k]) / s
    q /= np.linalg.norm(q)
    return q if q[3] >= 0.0 else -q


def rotation_about_z(angle: float) -> FloatArray:
    """
    Return the rotation matrix of a rotation by ``angle`` rad about z.

    :param angle: rad.
    :return: rotation matrix, shape (3, 3).
    """
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_exp(theta: FloatArray) -> FloatArray:
    """
    Return exp([theta]x), the rotation by |theta| about theta / |theta| (Rodrigues).

    :param theta: rotation vector, shape (3,), rad.
    :return: rotation matrix, shape (3, 3).
    """
    theta = np.asarray(theta, dtype=float).reshape(3)
    angle = float(np.linalg.norm(theta))
    W = skew(theta)
    if angle < 1e-12:
        return np.eye(3) + W
    return (np.eye(3) + np.sin(angle) / angle * W
            + (1.0 - np.cos(angle)) / angle ** 2 * W @ W)


@dataclass(frozen=True)
class Pose:
    """
    A rigid pose T_a_b: frame b's origin and axes expressed in frame a.

    :ivar position: p_a_b, shape (3,), m.
    :ivar rotation: R_a_b, shape (3, 3); columns are b's axes in a.
    """

    position: FloatArray
    rotation: FloatArray

    @staticmethod
    def identity() -> 'Pose':
        """Return the identity pose."""
        return Pose(np.zeros(3), np.eye(3))

    def inverse(self) -> 'Pose':
        """Return T_b_a for this T_a_b."""
        R_t = self.rotation.T
        return Pose(-R_t @ self.position, R_t)

    def compose(self, other: 'Pose') -> 'Pose':
        """Return T_a_c = T_a_b * T_b_c for this T_a_b and other = T_b_c."""
        return Pose(self.position + self.rotation @ other.position,
                    self.rotation @ other.rotation)

    def quaternion(self) -> FloatArray:
        """Return the rotation as a unit quaternion, order (x, y, z, w)."""
        return rotation_to_quaternion(self.rotation)


def displacement_transform(T_old_new: Pose) -> FloatArray:
    """
    Return the 6x6 map from a small object displacement at one frame to the same at another.

    A rigid body displaced by u_old = (d, theta) at frame ``old`` (both in old's axes) is
    displaced at frame ``new`` (origin p, axes R in old) by
    ``u_new = [[R^T, -R^T [p]x], [0, R^T]] u_old``.
    Stiffness then transforms as ``K_new = A K_old A^T`` with ``A = inv(X)^T`` (see
    :func:`stiffness_frame_change`), since wrenches satisfy ``w_old = X^T w_new``.

    :param T_old_new: pose of the new frame in the old one.
    :return: X, shape (6, 6).
    """
    R_t = T_old_new.rotation.T
    X = np.zeros((6, 6))
    X[:3, :3] = R_t
    X[:3, 3:] = -R_t @ skew(T_old_new.position)
    X[3:, 3:] = R_t
    return X


def stiffness_frame_change(K_old: FloatArray, T_old_new: Pose) -> FloatArray:
    """
    Express a 6x6 stiffness about another compliance frame: K_new = A K_old A^T.

    Exact for the spring part G^T K_f G (eq. 5); the force-dependent term of eq. 4 also
    depends on the preload and is recomputed rather than transformed.

    :param K_old: stiffness about the old frame, shape (6, 6).
    :param T_old_new: pose of the new frame in the old one.
    :return: stiffness about the new frame, shape (6, 6).
    """
    A = np.linalg.inv(displacement_transform(T_old_new)).T
    return A @ np.asarray(K_old, dtype=float) @ A.T


#: Above this largest entry, :func:`symmetric_eigh` scales the matrix first.
_EIGH_SCALE_ABOVE = 1e150


def symmetric_eigh(K: FloatArray) -> tuple[FloatArray, FloatArray]:
    """
    Return ``np.linalg.eigh`` of the symmetric part of a finite square matrix.

    Entries near the float limit would overflow ``K + K.T`` (and LAPACK's own sums: "did not
    converge"): such a matrix is divided by its largest entry first, and its eigenvalues may
    then be inf. Below :data:`_EIGH_SCALE_ABOVE` it is ``eigh(0.5 * (K + K.T))``, bit for bit.

    :param K: shape (n, n), finite.
    :return: (eigenvalues ascending (n,), eigenvectors as columns (n, n)).
    """
    K = np.asarray(K, dtype=float)
    scale = float(np.max(np.abs(K), initial=0.0))
    if not scale > _EIGH_SCALE_ABOVE:
        return np.linalg.eigh(0.5 * (K + K.T))
    S = K / scale
    w, V = np.linalg.eigh(0.5 * (S + S.T))
    with np.errstate(over='ignore'):
        return w * scale, V


def float_array(field: str, value) -> FloatArray:
    """
    Return value as a float64 array, or raise InputError naming it when it is not numbers.

    Strings, None and ragged rows are refused, and so are complex numbers (numpy would drop
    their imaginary parts with a warning); NaN and inf are kept (see :func:`check_finite`).

    :param field: name used in the error message.
    :param value: any array-like.
    :raises InputError: for a value that is not a real number.
    """
    try:
        complex_ = bool(np.iscomplexobj(value))
        arr = None if complex_ else np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:  # strings, None, ragged rows
        raise InputError(field, f'holds a value that is not a number ({exc})') from None
    if complex_:
        raise InputError(field, 'holds complex numbers')
    return arr


def check_finite(field: str, value: FloatArray) -> FloatArray:
    """
    Return value as a float array, or raise if it holds a NaN or an inf.

    :param field: name used in the error message.
    :param value: any array-like.
    :return: the array, dtype float64.
    :raises InputError: if a value is not finite.
    """
    arr = np.asarray(value, dtype=float)
    if not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(arr))
        raise InputError(field, f'non-finite value at index {bad[0].tolist()}')
    return arr


def check_symmetric(field: str, K: FloatArray, *, rtol: float = 1e-9) -> FloatArray:
    """
    Return K, or raise if it is not square and symmetric to a relative tolerance.

    :param field: name used in the error message.
    :param K: matrix, shape (n, n).
    :param rtol: tolerance relative to the largest magnitude in K.
    :return: the symmetrized matrix K / 2 + K^T / 2 (which does not overflow).
    :raises ShapeError: if K is not square.
    :raises InputError: if K is not finite or not symmetric.
    """
    K = check_finite(field, K)
    if K.ndim != 2 or K.shape[0] != K.shape[1]:
        raise ShapeError(field, 'a square matrix', str(K.shape))
    if not K.size:
        return K.copy()
    diff = K - K.T
    scale = max(float(np.abs(K).max()), 1e-300)
    asym = float(np.abs(diff).max())
    if asym > rtol * scale:
        i, j = np.unravel_index(int(np.argmax(np.abs(K - K.T))), K.shape)
        raise InputError(field, f'matrix is not symmetric: [{i}][{j}]={K[i, j]:.6g} but '
                                f'[{j}][{i}]={K[j, i]:.6g}')
    return 0.5 * K + 0.5 * K.T  # (K + K^T) / 2 overflows for entries beyond 9e307
