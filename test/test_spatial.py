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


"""Conventions of spatial.py: element order, quaternions, frame helpers, input checks."""

import math

from compliance_planner.errors import InputError, ShapeError
from compliance_planner.spatial import (
    check_symmetric, displacement_transform, element_names, elements_to_symmetric, Pose,
    quaternion_to_rotation, quaternions_to_rotations, rotation_about_z, rotation_exp,
    rotation_from_quaternion, rotation_to_quaternion, skew,
    symmetric_eigh, symmetric_to_elements, upper_triangle_indices,
)
import numpy as np
from numpy.testing import assert_allclose
import pytest

# Written out by hand from the conventions (upper triangle, row-major, linear axes first).
SPATIAL_ELEMENTS = (
    'x_x', 'x_y', 'x_z', 'x_rx', 'x_ry', 'x_rz',
    'y_y', 'y_z', 'y_rx', 'y_ry', 'y_rz',
    'z_z', 'z_rx', 'z_ry', 'z_rz',
    'rx_rx', 'rx_ry', 'rx_rz',
    'ry_ry', 'ry_rz',
    'rz_rz',
)
PLANAR_ELEMENTS = ('x_x', 'x_y', 'x_phi', 'y_y', 'y_phi', 'phi_phi')


def random_rotation(rng) -> np.ndarray:
    """Return a random rotation matrix."""
    return rotation_exp(rng.normal(size=3))


def test_element_names_and_order():
    assert element_names('spatial') == SPATIAL_ELEMENTS
    assert element_names('planar') == PLANAR_ELEMENTS


@pytest.mark.parametrize('space, n', [('spatial', 6), ('planar', 3)])
def test_elements_follow_the_matrix_entries(space, n):
    # element a_b is the entry K[a, b]: build K with K[i, j] = 10 i + j (i <= j) and read names
    axes = ('x', 'y', 'z', 'rx', 'ry', 'rz') if n == 6 else ('x', 'y', 'phi')
    K = np.zeros((n, n))
    for i in range(n):
        for j in range(i, n):
            K[i, j] = K[j, i] = 10 * i + j
    k = symmetric_to_elements(K)
    for name, value in zip(element_names(space), k):
        a, b = name.split('_')
        assert value == 10 * axes.index(a) + axes.index(b), name
    assert_allclose(elements_to_symmetric(k, n), K, rtol=0, atol=0)


def test_upper_triangle_indices_are_read_only():
    # the indices are cached; a caller must not be able to corrupt them for everyone else
    rows, cols = upper_triangle_indices(6)
    with pytest.raises(ValueError):
        rows[0] = 5
    assert list(zip(rows[:3].tolist(), cols[:3].tolist())) == [(0, 0), (0, 1), (0, 2)]


def test_symmetric_to_elements_returns_a_copy():
    K = np.eye(3)
    k = symmetric_to_elements(K)
    k[0] = 7.0
    assert K[0, 0] == 1.0


def test_elements_to_symmetric_rejects_wrong_length():
    with pytest.raises(ShapeError, match=r'expected \(21,\)'):
        elements_to_symmetric(np.zeros(20), 6)


def test_quaternion_known_rotation():
    # (x, y, z, w) = (0, 0, sin 45deg, cos 45deg) is +90 deg about z: x -> y, y -> -x
    R = quaternion_to_rotation([0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5)])
    assert_allclose(R @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)
    assert_allclose(R @ [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], atol=1e-15)
    # w last: (0, 0, 0, 1) is the identity, (1, 0, 0, 0) is 180 deg about x
    assert_allclose(quaternion_to_rotation([0, 0, 0, 1]), np.eye(3), atol=0)
    assert_allclose(quaternion_to_rotation([1, 0, 0, 0]), np.diag([1.0, -1.0, -1.0]),
                    atol=1e-15)
    assert_allclose(rotation_to_quaternion(rotation_about_z(0.3)),
                    [0.0, 0.0, math.sin(0.15), math.cos(0.15)], atol=1e-15)


def test_quaternion_round_trips(rng):
    for _ in range(200):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        q = q if q[3] >= 0 else -q  # the inverse returns w >= 0
        R = quaternion_to_rotation(q)
        assert_allclose(R.T @ R, np.eye(3), atol=1e-14)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)
        assert_allclose(rotation_to_quaternion(R), q, atol=1e-12)
    # rotations with a trace near -1 take the other branch of the inverse
    for axis in np.eye(3):
        R = rotation_exp(axis * (math.pi - 1e-3))
        assert_allclose(quaternion_to_rotation(rotation_to_quaternion(R)), R, atol=1e-12)


def test_stacked_quaternions_give_the_rotations_one_at_a_time(rng):
    Q = rng.normal(size=(300, 4))
    Q /= np.linalg.norm(Q, axis=1)[:, None]
    R = quaternions_to_rotations(Q)
    assert R.shape == (300, 3, 3)
    for q, Ri in zip(Q, R):
        # (quaternion_to_rotation normalizes q once more: a few ulps of 1 apart)
        assert_allclose(Ri, quaternion_to_rotation(q), rtol=0, atol=4e-15)
        assert_allclose(Ri @ Ri.T, np.eye(3), rtol=0, atol=4e-15)
    # the known ones, and the conventions: w last, +90 deg about z takes x to y
    s = math.sqrt(0.5)
    known = quaternions_to_rotations([[0.0, 0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0],
                                      [0.0, 0.0, s, s]])
    assert_allclose(known[0], np.eye(3), atol=0)
    assert_allclose(known[1], np.diag([1.0, -1.0, -1.0]), atol=0)
    assert_allclose(known[2] @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)
    assert quaternions_to_rotations(np.zeros((0, 4))).shape == (0, 3, 3)


@pytest.mark.parametrize('q, error, match', [
    ([0.0, 0.0, 0.0, 2.0], InputError, 'unit norm'),
    ([0.0, 0.0, 1.0], ShapeError, '4 values'),
    ([0.0, 0.0, math.nan, 1.0], InputError, 'non-finite'),
])
def test_quaternion_rejects_bad_input(q, error, match):
    with pytest.raises(error, match=match):
        quaternion_to_rotation(q, field='contacts[0].orientation')


@pytest.mark.filterwarnings('error::RuntimeWarning')
@pytest.mark.parametrize('convert', [
    lambda q: quaternion_to_rotation(q, field='q'), lambda q: rotation_from_quaternion('q', q)])
@pytest.mark.parametrize('big', [1.35e154, 1e200, 1.7e308])
def test_a_quaternion_whose_norm_overflows_is_refused_without_a_warning(convert, big):
    # its sum of squares overflows: the norm is inf, not of unit norm; numpy.linalg.norm let
    # an overflow warning out of quaternion_to_rotation (found by the fuzz suite with
    # warnings as errors)
    with pytest.raises(InputError, match=r'^q: quaternion is not of unit norm \(norm inf\)'):
        convert([0.0, 0.0, 0.0, big])
    # below the overflow the norm is numpy.linalg.norm's to the bit (so the rotations are the
    # ones before), over magnitudes up to just under the overflow, and in strided views
    from compliance_planner.spatial import _norm_of_finite
    rng = np.random.default_rng(7)
    for scale in (1e-3, 1.0, 1e3, 1e150):
        Q = rng.normal(size=(200, 8)) * scale
        for q in (*Q[:, :4], *Q[:, ::2]):
            assert _norm_of_finite(q) == float(np.linalg.norm(q)), q


def test_an_input_quaternion_is_renormalized_only_within_its_rounding():
    """
    A quaternion off unit norm by its rounding (four decimals, a float32) is renormalized.

    One off by 0.5 % is refused: renormalizing it would hide a wrong orientation, and taken
    as it is it would scale the springs along it by 1 %.
    """
    s = 0.7071  # sqrt(0.5) to four decimals: norm 0.99998
    assert_allclose(rotation_from_quaternion('q', [0.0, s, 0.0, s]) @ [0.0, 0.0, 1.0],
                    [1.0, 0.0, 0.0], atol=1e-12)
    for norm in (1.005, 0.995, 1.002):
        with pytest.raises(InputError, match='^q: quaternion is not of unit norm'):
            rotation_from_quaternion('q', [0.0, 0.0, 0.0, norm])


def test_rotation_exp_is_a_rotation_about_its_axis(rng):
    theta = rng.normal(size=3)
    R = rotation_exp(theta)
    assert_allclose(R @ theta, theta, atol=1e-14)  # the axis is fixed
    angle = np.linalg.norm(theta)
    assert math.acos((np.trace(R) - 1) / 2) == pytest.approx(angle % (2 * math.pi))
    assert_allclose(skew([1.0, 2.0, 3.0]) @ [4.0, 5.0, 6.0], np.cross([1, 2, 3], [4, 5, 6]))


def test_pose_compose_and_inverse(rng):
    T = Pose(rng.normal(size=3), random_rotation(rng))
    S = Pose(rng.normal(size=3), random_rotation(rng))
    p = rng.normal(size=3)
    TS = T.compose(S)
    assert_allclose(TS.position + TS.rotation @ p,
                    T.position + T.rotation @ (S.position + S.rotation @ p), atol=1e-14)
    ident = T.compose(T.inverse())
    assert_allclose(ident.position, 0.0, atol=1e-14)
    assert_allclose(ident.rotation, np.eye(3), atol=1e-14)


def test_displacement_transform_moves_a_small_motion_to_another_frame(rng):
    # a small rigid motion (d, theta) at the old frame moves a point x (old coordinates) by
    # d + theta x x; the same motion seen at the new frame, in new axes, is X u_old
    T_old_new = Pose(rng.normal(size=3), random_rotation(rng))
    u_old = rng.normal(size=6)
    X = displacement_transform(T_old_new)
    u_new = X @ u_old
    for x_new in rng.normal(size=(4, 3)):
        x_old = T_old_new.position + T_old_new.rotation @ x_new
        move_old = u_old[:3] + np.cross(u_old[3:], x_old)
        move_new = u_new[:3] + np.cross(u_new[3:], x_new)
        assert_allclose(T_old_new.rotation @ move_new, move_old, atol=1e-12)


def test_check_symmetric():
    K = np.array([[1.0, 2.0], [2.0, 3.0]])
    assert_allclose(check_symmetric('K', K), K)
    with pytest.raises(InputError, match=r'not symmetric: \[0\]\[1\]=2 but \[1\]\[0\]=2.1'):
        check_symmetric('K', [[1.0, 2.0], [2.1, 3.0]])
    with pytest.raises(ShapeError):
        check_symmetric('K', np.zeros((2, 3)))
    with pytest.raises(InputError, match='non-finite'):
        check_symmetric('K', [[1.0, math.inf], [math.inf, 1.0]])


def test_symmetric_eigh_is_eigh_of_the_symmetric_part_and_scales_near_the_float_limit():
    rng = np.random.default_rng(3)
    for _ in range(20):
        A = rng.normal(size=(3, 3))
        w, V = symmetric_eigh(A)
        w0, V0 = np.linalg.eigh(0.5 * (A + A.T))
        assert np.array_equal(w, w0) and np.array_equal(V, V0)  # bit for bit below 1e150
        for scale in (1e200, 1e307):  # sums of such entries overflow; their ratios do not
            with np.errstate(over='ignore'):
                w, V = symmetric_eigh(scale * A)
            assert np.all(np.isfinite(V))
            assert_allclose(V @ np.diag(w / scale) @ V.T, 0.5 * (A + A.T), atol=1e-12)
    ones = np.full((3, 3), 1e308)  # eigenvalues 0, 0, 3e308: the largest is inf
    w, V = symmetric_eigh(ones)
    assert w[-1] == np.inf and np.all(np.abs(w[:2]) < 1e300)
    assert_allclose(np.abs(V[:, -1]), np.full(3, 1 / math.sqrt(3)), rtol=1e-12)


def test_the_strict_quaternion_check_takes_rounding_only_and_gives_a_rotation():
    """
    quaternion_to_rotation takes a norm within 1e-6 of 1 only, and still gives a rotation.

    It is the strict form (QUATERNION_NORM_TOLERANCE); only rotation_from_quaternion takes the
    four decimals of an input (QUATERNION_ACCEPT_TOLERANCE, 1e-3). Within 1e-6 the quaternion
    is normalized first: R^T R = I to rounding, where q q^T of norm 1 + 9e-7 would be off by
    about 2e-6.
    """
    for norm in (1.0 + 1e-5, 1.0 - 1e-5, 1.0005):
        with pytest.raises(InputError, match='not of unit norm'):
            quaternion_to_rotation([0.0, 0.0, 0.0, norm])
    q = np.array([0.3, -0.5, 0.1, 0.8])
    q *= (1.0 + 9e-7) / np.linalg.norm(q)
    R = quaternion_to_rotation(q)
    assert_allclose(R.T @ R, np.eye(3), rtol=0, atol=1e-14)
    assert_allclose(R, quaternion_to_rotation(q / np.linalg.norm(q)), rtol=0, atol=1e-15)


def test_check_symmetric_tolerance_is_relative_to_the_largest_entry():
    # 1e-12 of entries of 1e6 (an absolute 1e-6) is rounding: taken, and symmetrized
    big = np.array([[1e6, 1e6 * (1 + 1e-12)], [1e6, 2e6]])
    out = check_symmetric('K', big)
    assert out[0, 1] == out[1, 0]
    assert_allclose(out[0, 1], 1e6, rtol=1e-11)
    # the same relative mismatch (1 = 100 %) at 1e-12 (an absolute 1e-12) is refused
    with pytest.raises(InputError, match='not symmetric'):
        check_symmetric('K', [[1e-12, 1e-12], [0.0, 1e-12]])


def test_the_unique_elements_are_read_from_the_upper_triangle():
    # the documented layout (upper triangle, row-major) read off a matrix that is not
    # symmetric, by hand: [[0, 1, 2], [3, 4, 5], [6, 7, 8]] -> 0, 1, 2, 4, 5, 8
    K = np.arange(9.0).reshape(3, 3)
    assert symmetric_to_elements(K).tolist() == [0.0, 1.0, 2.0, 4.0, 5.0, 8.0]
    rows, cols = upper_triangle_indices(6)
    K6 = np.arange(36.0).reshape(6, 6)
    assert symmetric_to_elements(K6).tolist() == K6[rows, cols].tolist()


@pytest.mark.parametrize('angle', [1e-4, 5e-4, 1e-2])
def test_rotation_exp_of_a_small_angle_is_still_a_rotation(angle):
    # exp([theta]x) = I + W + W^2 / 2 + W^3 / 6 + ...; the series to the 6th power is exact to
    # rounding at these angles, and the result is orthonormal (a first-order I + W is not:
    # its R^T R is I + |theta|^2 off the axis)
    theta = angle * np.array([0.6, -0.8, 0.0])
    W = skew(theta)
    series, term = np.eye(3), np.eye(3)
    for p in range(1, 7):
        term = term @ W / p
        series = series + term
    R = rotation_exp(theta)
    assert_allclose(R, series, rtol=0, atol=1e-15)
    assert_allclose(R.T @ R, np.eye(3), rtol=0, atol=1e-15)
