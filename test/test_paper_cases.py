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
The paper's examples (eq. 12-28): our B and classifications against the printed matrices.

How the paper's coefficients map to our geometry
------------------------------------------------
The paper writes B with "kinematic influence coefficients" x_i, y_i, z_i, the magnitudes of the
offsets between contact i and the task point, all positive, with signs read off its figures.
Our rows are derived right-handed: a spring along the unit d at the contact point r, measured
*from the compliance centre*, has g = [d, r x d] (planar [d_x, d_y, r_x d_y - r_y d_x]) and
its column of B is the upper triangle of g g^T. A column does not change when d flips sign, so
only the axis of each spring matters. So each test below

1. reads off the printed column of every spring which operational axis the spring acts along
   (e.g. eq. 15: finger i's x spring has its 1 in the y_y row, so it acts along y);
2. solves the printed mixed entries for r (e.g. an x spring's x_phi entry is d_x (r_x d_y -
   r_y d_x) = -r_y, so a printed -y_1 means r_1y = +y_1);
3. checks that one r per finger reproduces *every* printed entry of that finger (for eq. 12, 15,
   17 and 21 it does: none of those printed signs contradicts a right-handed derivation), builds
   the grasp from random positive x_i, y_i, z_i and that r, and compares B entry by entry.

The expected matrices are transcribed from the paper (with the eq. 21 erratum), not
computed with the package. Where the paper's reading and the physics differ (T-peg at O_2, pen
at O_c2, the pen's count of independent elements) the test says why and checks the physics.
"""

import json
import math
from pathlib import Path
import subprocess
import sys

from compliance_planner.grasp import Contact, Grasp, planar_pose
from compliance_planner.grasp_file import load_grasp
from compliance_planner.planning import analyze_grasp, element_ranges, plan_grasp
from compliance_planner.spatial import element_names, Pose
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / 'config' / 'examples'
SEEDS = [11, 12, 13, 14, 15]  # several draws of the random coefficients
PLANAR = element_names('planar')  # x_x, x_y, x_phi, y_y, y_phi, phi_phi
SPATIAL = element_names('spatial')  # 21 elements, rows of eq. 21 in order

# contact frame turned +90 deg about y: its x axis along -z, y along y, z (normal) along +x
R_Y90 = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])


def coefficients(seed: int, n: int) -> np.ndarray:
    """Return n positive influence coefficients, 5 to 60 mm, from a seeded generator."""
    return np.random.default_rng(seed).uniform(0.005, 0.06, size=n)


def planar_grasp(r, angles, center=(0.0, 0.0), hands=None) -> Grasp:
    """
    Return a planar grasp with contacts at center + r_i and contact frames at angles_i.

    The reference frame is offset from the compliance centre on purpose, so that the lever arms
    are computed, not given.
    """
    c = np.asarray(center, dtype=float)
    hands = hands or [None] * len(r)
    contacts = tuple(
        Contact(f'f{i + 1}' if h is None else f'{h}{i + 1}', planar_pose(c + np.asarray(ri), a),
                hand=h)
        for i, (ri, a, h) in enumerate(zip(r, angles, hands)))
    return Grasp('planar', planar_pose(c, 0.0), contacts)


def random_faces(seed: int, n: int) -> np.ndarray:
    """Return n contact-frame angles, each either of two opposite ones (+-pi/2)."""
    return np.random.default_rng(seed + 100).choice([-math.pi / 2, math.pi / 2], size=n)


# --- printed matrices (transcribed; one column per spring, finger by finger) ------------------

def eq12(x, y, sign_y=(-1, -1, +1), sign_x=(-1, +1, +1)) -> np.ndarray:
    """
    Return eq. 12 as printed (straight peg, O_1), rows x_x, x_y, x_phi, y_y, y_phi, phi_phi.

    Columns 1K_fxx, 1K_fyy, 2K_fxx, ... The signs of the x_phi row (-y_1, -y_2, +y_3) and the
    y_phi row (-x_1, +x_2, +x_3) are parameters so that the O_0 case (eq. 14: "the signs of y_1
    and y_2 in the third row are changed") reuses the same transcription.
    """
    B = np.zeros((6, 6))
    for i in range(3):
        cx, cy = 2 * i, 2 * i + 1
        B[0, cx] = 1.0
        B[2, cx] = sign_y[i] * y[i]
        B[3, cy] = 1.0
        B[4, cy] = sign_x[i] * x[i]
        B[5, cx], B[5, cy] = y[i] ** 2, x[i] ** 2
    return B


def eq15_17(x, y, y_sign) -> np.ndarray:
    """
    Return eq. 15 (y_sign = -1, left-angled peg) or eq. 17 (y_sign = +1, right-angled) as printed.

    Rows: x_x (0, 1), x_y 0, x_phi (0, -x_i), y_y (1, 0), y_phi (y_sign y_i, 0),
    phi_phi (y_i^2, x_i^2) per finger (K_fxx, K_fyy).
    """
    B = np.zeros((6, 6))
    for i in range(3):
        cx, cy = 2 * i, 2 * i + 1
        B[0, cy] = 1.0
        B[2, cy] = -x[i]
        B[3, cx] = 1.0
        B[4, cx] = y_sign * y[i]
        B[5, cx], B[5, cy] = y[i] ** 2, x[i] ** 2
    return B


S5 = (+1, -1, +1, -1, +1)  # eq. 21's alternating signs of y_i (fingers 1, 3, 5 versus 2, 4)


def eq21(x, y, z, *, erratum: bool = True) -> np.ndarray:
    """
    Return eq. 21 as printed, 21 rows (our element order) x 15 columns (K_fxx, K_fyy, K_fzz).

    Transcribed row by row; (a, b, c) is finger i's entries under its x, y and z spring:
      1 x_x (0, 0, 1)          5 x_ry (0, 0, x_i)        6 x_rz (0, 0, -+y_i)
      7 y_y (0, 1, 0)          9 y_rx (0, -x_i, 0)      11 y_rz (0, -z_i, 0)
     12 z_z (1, 0, 0)         13 z_rx (+-y_i, 0, 0)     14 z_ry (z_i, 0, 0)
     16 rx_rx (y_i^2, x_i^2, 0)       17 rx_ry (+-y_i z_i, 0, 0)   18 rx_rz (0, x_i z_i, 0)
     19 ry_ry (z_i^2, 0, x_i^2)       20 ry_rz (0, 0, -+x_i y_i)   21 rz_rz (0, z_i^2, y_i^2)
    rows 2, 3, 4, 8, 10, 15 all zero; +- is (+, -, +, -, +) over fingers 1-5.
    The extraction prints finger 5 in row 16 as (y_5^2, 0, x_5^2); the erratum corrects it to
    (y_5^2, x_5^2, 0), the pattern of fingers 1-4. ``erratum=False`` returns the misprint.
    """
    B = np.zeros((21, 15))
    for i in range(5):
        s = S5[i]
        X, Y, Z = 3 * i, 3 * i + 1, 3 * i + 2  # columns of finger i's x, y, z springs
        B[0, Z] = 1.0
        B[4, Z] = x[i]
        B[5, Z] = -s * y[i]
        B[6, Y] = 1.0
        B[8, Y] = -x[i]
        B[10, Y] = -z[i]
        B[11, X] = 1.0
        B[12, X] = s * y[i]
        B[13, X] = z[i]
        B[15, X], B[15, Y] = y[i] ** 2, x[i] ** 2
        B[16, X] = s * y[i] * z[i]
        B[17, Y] = x[i] * z[i]
        B[18, X], B[18, Z] = z[i] ** 2, x[i] ** 2
        B[19, Z] = -s * x[i] * y[i]
        B[20, Y], B[20, Z] = z[i] ** 2, y[i] ** 2
    if not erratum:
        B[15, 13], B[15, 14] = 0.0, x[4] ** 2
    return B


def assert_B(B, expected):
    """Compare B entry by entry, to rounding."""
    assert B.shape == expected.shape
    np.testing.assert_allclose(B, expected, rtol=1e-9, atol=1e-12)


# --- grasps whose coefficients are given x_i, y_i, z_i ----------------------------------------

def straight_peg(x, y, center=(0.0, 0.0)) -> Grasp:
    """
    Straight peg about O_1 (eq. 12).

    Eq. 12's x springs have their 1 in x_x, so they act along x; an x spring's x_phi entry is
    -r_y, its phi_phi entry r_y^2; a y spring's y_phi entry is +r_x. Printed -y_1, -y_2, +y_3
    and -x_1, +x_2, +x_3 give r_1 = (-x_1, y_1), r_2 = (x_2, y_2), r_3 = (x_3, -y_3): finger 1
    on the peg's -x side (inward normal +x, angle 0), fingers 2 and 3 on the +x side (angle pi).
    """
    r = [(-x[0], y[0]), (x[1], y[1]), (x[2], -y[2])]
    return planar_grasp(r, [0.0, math.pi, math.pi], center)


def l_peg(x, y, y_sign, seed, center=(0.0, 0.0)) -> Grasp:
    """
    L-peg (eq. 15 left, y_sign = -1; eq. 17 right, y_sign = +1).

    The x springs' 1 is in y_y: they act along y (contact frames at +-pi/2, the normal along
    y; which of the two faces each finger presses is drawn at random, it must not matter). An
    x spring (along y) then has y_phi = +r_x; a y spring (along x) has x_phi = -r_y. Printed
    y_sign y_i and -x_i give r_i = (y_sign y_i, x_i).
    """
    r = [(y_sign * y[i], x[i]) for i in range(3)]
    return planar_grasp(r, random_faces(seed, 3), center)


def l_peg_3d(x, y, z, right: bool = False) -> Grasp:
    """
    3D L-peg with five fingers (eq. 21; Fig. 5b with right=True).

    Columns of eq. 21: x springs in z_z (act along z), y springs in y_y, z springs in x_x
    (along x): contact frame R_Y90. With g = [d, r x d]: along x, g = [e_x, (0, r_z, -r_y)];
    along y, [e_y, (-r_z, 0, r_x)]; along z, [e_z, (r_y, -r_x, 0)]. Printed x_ry = x_i gives
    r_z = x_i; x_rz = -+y_i gives r_y = +-y_i; y_rz = -z_i gives r_x = -z_i; the other 12
    nonzero entries then follow and agree. Right-angled peg: "the signs of all z_i are changed",
    r_x = +z_i.
    """
    contacts = tuple(
        Contact(f'f{i + 1}', Pose(np.array([(1.0 if right else -1.0) * z[i], S5[i] * y[i], x[i]]),
                                  R_Y90))
        for i in range(5))
    return Grasp('spatial', Pose.identity(), contacts)


# --- eq. 12-14: straight peg ------------------------------------------------------------------

@pytest.mark.parametrize('seed', SEEDS)
def test_eq12_straight_peg_at_o1(seed):
    x, y = coefficients(seed, 3), coefficients(seed + 1, 3)
    a = analyze_grasp(straight_peg(x, y, center=(0.3, -0.2)))
    assert a.elements == PLANAR
    assert a.columns == ('f1.x', 'f1.y', 'f2.x', 'f2.y', 'f3.x', 'f3.y')
    assert_B(a.B, eq12(x, y))
    # eq. 13: x_y forced zero ("second row ... calculated as zero"), both couplings free
    assert dict(a.classification) == {'x_x': 'positive', 'x_y': 'zero', 'x_phi': 'free',
                                      'y_y': 'positive', 'y_phi': 'free',
                                      'phi_phi': 'positive'}


@pytest.mark.parametrize('seed', SEEDS)
def test_eq14_straight_peg_at_o0(seed):
    # O_0 lies beyond fingers 1 and 2 along +y: moving the centre by c > max(y_1, y_2) leaves
    # r_x and changes r_y to r_y - c, so the O_0 coefficients are y_1' = c - y_1,
    # y_2' = c - y_2, y_3' = y_3 + c and the x_phi row becomes (+y_1', +y_2', +y_3').
    x, y = coefficients(seed, 3), coefficients(seed + 1, 3)
    c = max(y[0], y[1]) + 0.01
    a = analyze_grasp(straight_peg(x, y).with_center(planar_pose((0.0, c), 0.0)))
    y0 = np.array([c - y[0], c - y[1], y[2] + c])
    assert_B(a.B, eq12(x, y0, sign_y=(+1, +1, +1)))
    assert a.classification['x_phi'] == 'positive'  # eq. 14: "always ... a positive value"
    assert a.classification['y_phi'] == 'free'
    assert a.classification['x_y'] == 'zero'


# --- eq. 15-18: L-pegs ------------------------------------------------------------------------

@pytest.mark.parametrize('seed', SEEDS)
def test_eq15_l_peg_left(seed):
    x, y = coefficients(seed, 3), coefficients(seed + 1, 3)
    a = analyze_grasp(l_peg(x, y, -1, seed, center=(-0.1, 0.4)))
    assert_B(a.B, eq15_17(x, y, -1))
    # eq. 16: "the signs of K_xphi and K_yphi ... are always negative"
    assert a.classification['x_phi'] == 'negative'
    assert a.classification['y_phi'] == 'negative'
    assert a.classification['x_y'] == 'zero'


@pytest.mark.parametrize('seed', SEEDS)
def test_eq17_l_peg_right(seed):
    x, y = coefficients(seed, 3), coefficients(seed + 1, 3)
    a = analyze_grasp(l_peg(x, y, +1, seed, center=(0.2, 0.1)))
    assert_B(a.B, eq15_17(x, y, +1))
    # eq. 18: K_yphi always positive, K_xphi still negative
    assert a.classification['y_phi'] == 'positive'
    assert a.classification['x_phi'] == 'negative'
    assert a.classification['x_y'] == 'zero'


# --- eq. 19, 20: T-peg with two hands ---------------------------------------------------------

def t_peg(x, y, flip_left=(), flip_right=()) -> Grasp:
    """
    Two hands: left as eq. 15 (r = (-y_i, x_i)), right as eq. 17 (r = (+y_i, x_i)).

    flip_left / flip_right: fingers (0-based) whose y_i "changes into negative" (r_x flips).
    """
    r = [(-y[i] * (-1 if i in flip_left else 1), x[i]) for i in range(3)]
    r += [(y[i + 3] * (-1 if i in flip_right else 1), x[i + 3]) for i in range(3)]
    return planar_grasp(r, [-math.pi / 2, math.pi / 2, -math.pi / 2] * 2,
                        hands=['left'] * 3 + ['right'] * 3)


@pytest.mark.parametrize('seed', SEEDS)
def test_eq20_t_peg_at_o1(seed):
    x, y = coefficients(seed, 6), coefficients(seed + 1, 6)
    a = analyze_grasp(t_peg(x, y))
    # eq. 20: B = [B_1 B_2], the left hand's eq. 15 next to the right hand's eq. 17
    expected = np.hstack([eq15_17(x[:3], y[:3], -1), eq15_17(x[3:], y[3:], +1)])
    assert_B(a.B, expected)
    # "K_yphi can be arbitrarily specified, but K_xphi cannot be arbitrarily planned"
    assert a.classification['y_phi'] == 'free'
    assert a.classification['x_phi'] == 'negative'


@pytest.mark.parametrize('seed', SEEDS)
def test_eq20_t_peg_at_o2(seed):
    # The paper's O_2: "the sign of y_1 in (15) changes into negative and the sign of y_2 in
    # (17) changes into negative". With the hands on opposite arms no single centre flips both
    # (it needs a right-hand finger left of a left-hand finger), so this builds the sign
    # pattern as stated; the bundled t_peg_o2.yaml flips y_1 of the left hand only (a real
    # centre). Either way: K_yphi free, K_xphi still sign-fixed negative.
    x, y = coefficients(seed, 6), coefficients(seed + 1, 6)
    a = analyze_grasp(t_peg(x, y, flip_left=(0,), flip_right=(1,)))
    left, right = eq15_17(x[:3], y[:3], -1), eq15_17(x[3:], y[3:], +1)
    left[4, 0] *= -1.0  # y_1 of (15) negative: -y_1 -> +y_1
    right[4, 2] *= -1.0  # y_2 of (17) negative: +y_2 -> -y_2
    assert_B(a.B, np.hstack([left, right]))
    assert a.classification['y_phi'] == 'free'
    assert a.classification['x_phi'] == 'negative'


def test_t_peg_centre_moved_left_flips_left_finger_1():
    # A real centre for O_2: moved along -x past the left hand's nearest finger only.
    x, y = np.array([0.05, 0.03, 0.05] * 2), np.array([0.03, 0.04, 0.05] * 2)
    g = t_peg(x, y).with_center(planar_pose((-0.035, 0.0), 0.0))
    a = analyze_grasp(g)
    left = eq15_17(x[:3], np.array([-0.005, 0.005, 0.015]), -1)  # y_1' = -0.005: flipped
    right = eq15_17(x[3:], y[3:] + 0.035, +1)
    assert_B(a.B, np.hstack([left, right]))
    assert a.classification['y_phi'] == 'free'
    assert a.classification['x_phi'] == 'negative'


# --- eq. 21, 22: 3D L-peg with five fingers ---------------------------------------------------

# eq. 22 and the sentence after eq. 21: rows 5, 9, 11, 14, 18 keep one sign; 6, 13, 17, 20 free;
# the zeros of eq. 22 are the all-zero rows 2, 3, 4, 8, 10, 15; diagonals positive.
EQ22 = {
    'x_x': 'positive', 'x_y': 'zero', 'x_z': 'zero', 'x_rx': 'zero', 'x_ry': 'positive',
    'x_rz': 'free', 'y_y': 'positive', 'y_z': 'zero', 'y_rx': 'negative', 'y_ry': 'zero',
    'y_rz': 'negative', 'z_z': 'positive', 'z_rx': 'free', 'z_ry': 'positive', 'z_rz': 'zero',
    'rx_rx': 'positive', 'rx_ry': 'free', 'rx_rz': 'positive', 'ry_ry': 'positive',
    'ry_rz': 'free', 'rz_rz': 'positive',
}


@pytest.mark.parametrize('seed', SEEDS)
def test_eq21_l_peg_3d(seed):
    x, y, z = coefficients(seed, 5), coefficients(seed + 1, 5), coefficients(seed + 2, 5)
    a = analyze_grasp(l_peg_3d(x, y, z))
    assert a.elements == SPATIAL
    assert a.columns == tuple(f'f{i}.{s}' for i in range(1, 6) for s in 'xyz')
    assert_B(a.B, eq21(x, y, z))
    # the extraction's finger-5 entry in the rx_rx row is a misprint (erratum): g g^T of the y
    # spring (along y, g_rx = -r_z = -x_5) puts x_5^2 there, and the z spring (along x) has
    # g_rx = 0
    assert not np.allclose(a.B, eq21(x, y, z, erratum=False))
    assert np.isclose(a.B[15, 13], x[4] ** 2) and a.B[15, 14] == 0.0
    assert dict(a.classification) == EQ22
    fixed = [i + 1 for i, e in enumerate(SPATIAL) if EQ22[e] in ('positive', 'negative')
             and e.split('_')[0] != e.split('_')[1]]
    assert fixed == [5, 9, 11, 14, 18]  # the paper's [B]_5, _9, _11, _14, _18
    assert a.rank == 15  # 15 nonzero rows, 15 springs: a 6-d.o.f. plan needs five fingers


@pytest.mark.parametrize('seed', SEEDS)
def test_eq21_right_angled_peg_3d(seed):
    # Fig. 5b: "the signs of all z_i are changed"; K_yrz, K_zry and K_rxrz (rows 11, 14, 18)
    # stay sign-fixed and change sign; nothing else changes class.
    x, y, z = coefficients(seed, 5), coefficients(seed + 1, 5), coefficients(seed + 2, 5)
    a = analyze_grasp(l_peg_3d(x, y, z, right=True))
    assert_B(a.B, eq21(x, y, -z))
    flipped = {'y_rz': 'positive', 'z_ry': 'negative', 'rx_rz': 'negative'}
    assert dict(a.classification) == {**EQ22, **flipped}


# --- eq. 23-28: the pen and the saddle --------------------------------------------------------

def pen(z, center_z, *, saddle_planned: bool = False, k_saddle: float = 300.0) -> Grasp:
    """
    Thumb, index, middle finger and the saddle (finger 4), contact frames parallel to the pen's.

    The pen's axis is z; contact i sits at r_z = s_i z_i from the centre, where the signs s_i
    are those printed in eq. 24-27 (center_z = 'c1': all -, O_c1; 'c2': fingers +, saddle -).
    A spring along x has K_xry = r_z K_xx, along y K_yrx = -r_z K_yy (from g = [d, r x d]), so
    eq. 24 (-z_i) and 25 (+z_i) give r_z = -z_i at O_c1, eq. 26/27 r_z = +z_i (i = 1-3) and
    r_z = -z_4 at O_c2. The saddle slides along z: fixed springs (k, k, 0) unless planned.
    """
    signs = (-1, -1, -1, -1) if center_z == 'c1' else (+1, +1, +1, -1)
    xy = [(-0.003, 0.003), (0.003, 0.003), (0.003, -0.003), (-0.003, -0.003)]
    contacts = []
    for i, name in enumerate(('thumb', 'index', 'middle', 'saddle')):
        p = np.array([xy[i][0], xy[i][1], signs[i] * z[i]])
        stiffness = None
        if name == 'saddle' and not saddle_planned:
            stiffness = np.array([k_saddle, k_saddle, 0.0])
        contacts.append(Contact(name, Pose(p, np.eye(3)), stiffness=stiffness))
    return Grasp('spatial', Pose.identity(), tuple(contacts))


def pen_rows(a, z_signed):
    """Return the x_ry and y_rx rows of B and the expected eq. 24-27 coefficients."""
    i_xry, i_yrx = SPATIAL.index('x_ry'), SPATIAL.index('y_rx')
    n = len(a.columns)
    exp_xry, exp_yrx = np.zeros(n), np.zeros(n)
    for k, zk in enumerate(z_signed):
        exp_xry[3 * k] = zk  # K_xry = sum (+-z_i) iK_fxx
        exp_yrx[3 * k + 1] = -zk  # K_yrx = sum (-+z_i) iK_fyy
    return a.B[i_xry], a.B[i_yrx], exp_xry, exp_yrx


@pytest.mark.parametrize('seed', SEEDS)
def test_eq24_25_pen_at_oc1(seed):
    z = coefficients(seed, 4)
    g = pen(z, 'c1')
    a = analyze_grasp(g)
    assert a.columns == tuple(f'{f}.{s}' for f in ('thumb', 'index', 'middle') for s in 'xyz')
    assert a.passive_columns == ('saddle.x', 'saddle.y', 'saddle.z')
    b_xry, b_yrx, e_xry, e_yrx = pen_rows(a, -z[:3])
    np.testing.assert_allclose(b_xry, e_xry, atol=1e-15)  # eq. 24: -z_1, -z_2, -z_3
    np.testing.assert_allclose(b_yrx, e_yrx, atol=1e-15)  # eq. 25: +z_1, +z_2, +z_3
    # "K_xbeta and K_ygamma should always be specified as negative and positive values"
    assert a.classification['x_ry'] == 'negative'
    assert a.classification['y_rx'] == 'positive'
    # the saddle's fixed part: -z_4 4K_fxx and +z_4 4K_fyy; the ranges stay one-signed
    r = element_ranges(g, elements=['x_ry', 'y_rx'])
    assert r['x_ry'] == (-math.inf, pytest.approx(-z[3] * 300.0))
    assert r['y_rx'] == (pytest.approx(z[3] * 300.0), math.inf)


@pytest.mark.parametrize('seed', SEEDS)
def test_eq26_27_pen_at_oc2(seed):
    z = coefficients(seed, 4)
    g = pen(z, 'c2')
    a = analyze_grasp(g)
    b_xry, b_yrx, e_xry, e_yrx = pen_rows(a, z[:3])
    np.testing.assert_allclose(b_xry, e_xry, atol=1e-15)  # eq. 26: +z_1, +z_2, +z_3 ...
    np.testing.assert_allclose(b_yrx, e_yrx, atol=1e-15)  # eq. 27: -z_1, -z_2, -z_3 ...
    # ... and -z_4 4K_fxx, +z_4 4K_fyy from the saddle. The paper calls the elements free
    # (eq. 28) because of that last term; but the saddle's stiffness is not planned (passive),
    # so the planned rows keep one sign: positive / negative, shifted by the saddle's fixed
    # part. What eq. 28 needs, K_xry = K_yrx = 0, is inside the reachable range.
    assert a.classification['x_ry'] == 'positive'
    assert a.classification['y_rx'] == 'negative'
    r = element_ranges(g, elements=['x_ry', 'y_rx'])
    assert r['x_ry'] == (pytest.approx(-z[3] * 300.0), math.inf)
    assert r['y_rx'] == (-math.inf, pytest.approx(z[3] * 300.0))
    assert r['x_ry'][0] < 0.0 < r['y_rx'][1]
    # The paper's own reading, the saddle's springs planned too: then the rows mix, both free.
    b = analyze_grasp(pen(z, 'c2', saddle_planned=True))
    assert b.classification['x_ry'] == 'free'
    assert b.classification['y_rx'] == 'free'


@pytest.mark.parametrize('seed', SEEDS)
def test_pen_eight_elements_are_not_independent(seed):
    # "at least eight independent stiffness elements need to be controlled": z_z, rx_rx, ry_ry,
    # x_ry, y_rx, z_rx, z_ry, rx_ry. Of those, z_z, z_rx, z_ry and rx_ry are set by the three
    # axial (z) springs alone (g = [e_z, (r_y, -r_x, 0)]; the saddle slides, no z spring):
    # four elements, three springs. The grasp lacks one independent spring, whatever the
    # positions; the paper's count of stiffness elements overlooks it.
    z = coefficients(seed, 4)
    g = pen(z, 'c2')
    W = np.zeros((6, 6))
    for e in ('z_z', 'rx_rx', 'ry_ry', 'x_ry', 'y_rx', 'z_rx', 'z_ry', 'rx_ry'):
        i, j = (['x', 'y', 'z', 'rx', 'ry', 'rz'].index(s) for s in e.split('_'))
        W[i, j] = W[j, i] = 1.0
    p = plan_grasp(g, np.diag([0.0, 0.0, 300.0, 1.0, 1.0, 0.0]), W)
    assert p.requested_rank == 7
    assert p.missing_springs == 1


# --- the bundled grasp files ------------------------------------------------------------------

# file -> (classification the paper states, as far as the file reproduces it)
FILE_CLASSES = {
    'straight_peg_o1.yaml': {'x_y': 'zero', 'x_phi': 'free', 'y_phi': 'free'},
    'straight_peg_o0.yaml': {'x_y': 'zero', 'x_phi': 'positive', 'y_phi': 'free'},
    'l_peg_left.yaml': {'x_y': 'zero', 'x_phi': 'negative', 'y_phi': 'negative'},
    'l_peg_right.yaml': {'x_y': 'zero', 'x_phi': 'negative', 'y_phi': 'positive'},
    't_peg_o1.yaml': {'x_y': 'zero', 'x_phi': 'negative', 'y_phi': 'free'},
    't_peg_o2.yaml': {'x_y': 'zero', 'x_phi': 'negative', 'y_phi': 'free'},
    'l_peg_3d.yaml': EQ22,
    'pen_oc1.yaml': {'x_ry': 'negative', 'y_rx': 'positive'},
    # the paper: free; ours: sign-fixed over the planned springs (see test_eq26_27_pen_at_oc2)
    'pen_oc2.yaml': {'x_ry': 'positive', 'y_rx': 'negative'},
}
INFEASIBLE = {'straight_peg_o0.yaml': 'x_phi'}  # on purpose, with that culprit


def run_cli(*args):
    """Run the CLI in a subprocess; return (exit status, parsed JSON)."""
    env = {'PATH': '/usr/bin:/bin', 'PYTHONPATH': str(ROOT)}
    proc = subprocess.run([sys.executable, '-m', 'compliance_planner.cli', *args],
                          capture_output=True, text=True, cwd=ROOT, env=env, timeout=120)
    assert proc.returncode in (0, 1), proc.stderr
    return proc.returncode, json.loads(proc.stdout)


def test_every_paper_case_has_a_file():
    assert sorted(p.name for p in EXAMPLES.glob('*.yaml')) == sorted(FILE_CLASSES)


@pytest.mark.parametrize('name', sorted(FILE_CLASSES))
def test_example_file_analyze_json(name):
    rc, out = run_cli('analyze', str(EXAMPLES / name), '--json')
    assert rc == 0
    for key in ('space', 'axes', 'elements', 'columns', 'B', 'classification', 'rank'):
        assert key in out
    B = np.array(out['B'])
    assert B.shape == (len(out['elements']), len(out['columns']))
    assert out['elements'] == list(PLANAR if out['space'] == 'planar' else SPATIAL)
    expected = FILE_CLASSES[name]
    assert {e: out['classification'][e] for e in expected} == expected
    # header comment: every file says which equation it reproduces
    head = (EXAMPLES / name).read_text().split('\nspace:', 1)[0]
    assert head.startswith('#') and 'eq.' in head


# coefficients stated in the files' headers -> the printed matrices
FILE_B = {
    'straight_peg_o1.yaml': eq12([0.01, 0.01, 0.01], [0.02, 0.03, 0.02]),
    'straight_peg_o0.yaml': eq12([0.01, 0.01, 0.01], [0.03, 0.02, 0.07], sign_y=(1, 1, 1)),
    'l_peg_left.yaml': eq15_17([0.05, 0.03, 0.05], [0.03, 0.04, 0.05], -1),
    'l_peg_right.yaml': eq15_17([0.05, 0.03, 0.05], [0.03, 0.04, 0.05], +1),
    't_peg_o1.yaml': np.hstack([eq15_17([0.05, 0.03, 0.05], [0.03, 0.04, 0.05], -1),
                                eq15_17([0.05, 0.03, 0.05], [0.03, 0.04, 0.05], +1)]),
    'l_peg_3d.yaml': eq21([0.05, 0.04, 0.06, 0.05, 0.07], [0.02, 0.02, 0.01, 0.01, 0.015],
                          [0.03, 0.03, 0.04, 0.04, 0.05]),
}


@pytest.mark.parametrize('name', sorted(FILE_B))
def test_example_file_B_is_the_printed_matrix(name):
    _, out = run_cli('analyze', str(EXAMPLES / name), '--json')
    assert_B(np.array(out['B']), FILE_B[name])


@pytest.mark.parametrize('name', sorted(FILE_CLASSES))
def test_example_file_plan(name):
    rc, out = run_cli('plan', str(EXAMPLES / name), '--json')
    if name in INFEASIBLE:
        assert rc == 1 and out['feasible'] is False
        culprit = out['culprits'][0]
        assert culprit['element'] == INFEASIBLE[name]
        assert culprit['classification'] == 'positive'
        assert 'can only be positive' in culprit['reason']
    else:
        assert rc == 0 and out['feasible'] is True
        assert out['culprits'] == []
        assert all(v >= 0.0 for v in out['springs'].values())


def test_pen_files_passive_saddle():
    for name in ('pen_oc1.yaml', 'pen_oc2.yaml'):
        g = load_grasp(EXAMPLES / name)
        a = analyze_grasp(g)
        assert a.passive_columns == ('saddle.x', 'saddle.y', 'saddle.z')
        assert len(a.columns) == 9


# Rows that classify_rows calls `zero` can hold +-1e-16 from rounding (cos(pi), quaternions);
# element_ranges must ignore those entries as the classification does, else (-inf, inf).
@pytest.mark.parametrize('name', ['straight_peg_o1.yaml', 'l_peg_3d.yaml'])
def test_forced_zero_elements_have_zero_range(name):
    g = load_grasp(EXAMPLES / name)
    a = analyze_grasp(g)
    r = element_ranges(g)
    zero = [e for e in a.elements if a.classification[e] == 'zero']
    assert zero
    for e in zero:
        assert r[e] == (pytest.approx(0.0), pytest.approx(0.0)), e
