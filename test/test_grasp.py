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


"""Contact models, spring names and the grasp map G, checked by finite differences."""

import math

from compliance_planner.errors import InputError
from compliance_planner.grasp import (
    Contact, Grasp, grasp_length, grasp_map, planar_pose, spring_axes,
)
from compliance_planner.spatial import Pose, rotation_about_z, rotation_exp
import numpy as np
from numpy.testing import assert_allclose
import pytest

SPATIAL_MODELS = {'point_with_friction': 'xyz', 'frictionless': 'z', 'soft_finger': 'xyzT'}
PLANAR_MODELS = {'point_with_friction': 'xy', 'frictionless': 'x'}


def random_spatial_grasp(rng, models, *, passive=()):
    """Return a spatial grasp with random contact poses and a random compliance frame."""
    contacts = []
    for i, model in enumerate(models):
        pose = Pose(rng.normal(size=3) * 0.05, rotation_exp(rng.normal(size=3)))
        stiffness = np.ones(len(spring_axes('spatial', model))) if i in passive else None
        contacts.append(Contact(f'c{i}', pose, model, stiffness=stiffness))
    center = Pose(rng.normal(size=3) * 0.02, rotation_exp(rng.normal(size=3)))
    return Grasp('spatial', center, tuple(contacts))


def spatial_stretches(grasp, u_c):
    """
    Return every spring's stretch after a finite object motion, computed in the reference frame.

    u_c = (d, theta) is given in the compliance frame about the compliance centre; the object
    moves by x -> p_c + R_ref_c d + R_w (x - p_c), with R_w = R_ref_c exp([theta]x) R_ref_c^T.
    A translational spring along the contact axis a (reference frame) sees the contact point's
    displacement along a; a torsion spring sees the rotation about the normal n, read from
    the rotation matrix as n . vee(R_w - R_w^T) / 2.
    """
    R_rc, p_c = grasp.center.rotation, grasp.center.position
    R_w = R_rc @ rotation_exp(u_c[3:]) @ R_rc.T
    out = []
    for c in grasp.contacts:
        p = c.pose.position
        moved = p_c + R_rc @ u_c[:3] + R_w @ (p - p_c) - p
        for axis in spring_axes('spatial', c.model):
            if axis == 'tz':
                A = 0.5 * (R_w - R_w.T)
                out.append(c.pose.rotation[:, 2] @ np.array([A[2, 1], A[0, 2], A[1, 0]]))
            else:
                out.append(c.pose.rotation[:, 'xyz'.index(axis)] @ moved)
    return np.array(out)


def numeric_jacobian(f, n, h=1e-6):
    """Return the central-difference Jacobian of f at 0."""
    cols = []
    for i in range(n):
        e = np.zeros(n)
        e[i] = h
        cols.append((f(e) - f(-e)) / (2 * h))
    return np.array(cols).T


@pytest.mark.parametrize('model, axes', [
    ('point_with_friction', ('x', 'y', 'z')),
    ('frictionless', ('z',)),
    ('soft_finger', ('x', 'y', 'z', 'tz')),  # tz: torsion about the normal
])
def test_spring_names(model, axes):
    grasp = Grasp('spatial', Pose.identity(),
                  (Contact('thumb', Pose.identity(), model),
                   Contact('index', Pose.identity(), 'frictionless', stiffness=np.ones(1))))
    assert spring_axes('spatial', model) == axes
    assert grasp.spring_names() == tuple(f'thumb.{a}' for a in axes) + ('index.z',)
    assert grasp.spring_names(passive=False) == tuple(f'thumb.{a}' for a in axes)
    assert grasp.spring_names(passive=True) == ('index.z',)


def test_planar_spring_names_and_unknown_models():
    g = Grasp('planar', planar_pose([0, 0], 0.0),
              (Contact('a', planar_pose([1, 0], 0.0)),
               Contact('b', planar_pose([0, 1], 0.0), 'frictionless')))
    assert g.spring_names() == ('a.x', 'a.y', 'b.x')
    with pytest.raises(InputError, match="'soft_finger' is not a planar contact model"):
        spring_axes('planar', 'soft_finger')
    with pytest.raises(InputError, match='space'):
        spring_axes('conformal', 'frictionless')


@pytest.mark.parametrize('seed', range(6))
@pytest.mark.parametrize('models', [
    ('point_with_friction',) * 3,
    ('frictionless',) * 4,
    ('soft_finger', 'soft_finger'),
    ('point_with_friction', 'frictionless', 'soft_finger'),
])
def test_grasp_map_is_the_derivative_of_the_stretch(seed, models):
    rng = np.random.default_rng(seed)
    grasp = random_spatial_grasp(rng, models, passive=(1,))
    G = grasp_map(grasp)
    J = numeric_jacobian(lambda u: spatial_stretches(grasp, u), 6)
    assert G.shape == (sum(len(spring_axes('spatial', m)) for m in models), 6)
    assert_allclose(G, J, rtol=0, atol=1e-8, err_msg=f'G=\n{G}\nfinite differences=\n{J}')
    # the planned and passive selections are the matching rows
    planned = np.array([not n.startswith('c1.') for n in grasp.spring_names()])
    assert_allclose(grasp_map(grasp, passive=False), G[planned], atol=0)
    assert_allclose(grasp_map(grasp, passive=True), G[~planned], atol=0)


@pytest.mark.parametrize('seed', range(6))
@pytest.mark.parametrize('models', [
    ('point_with_friction', 'point_with_friction'),
    ('frictionless', 'frictionless', 'frictionless'),
    ('point_with_friction', 'frictionless'),
])
def test_planar_grasp_map_is_the_derivative_of_the_stretch(seed, models):
    rng = np.random.default_rng(100 + seed)
    contacts = tuple(Contact(f'c{i}', planar_pose(rng.normal(size=2) * 0.05,
                                                  rng.uniform(-math.pi, math.pi)), m)
                     for i, m in enumerate(models))
    c_pos, c_angle = rng.normal(size=2) * 0.02, rng.uniform(-math.pi, math.pi)
    grasp = Grasp('planar', planar_pose(c_pos, c_angle), contacts)

    def stretches(u):
        # (dx, dy) in the compliance frame, phi about the centre; all in the reference frame
        R_c = rotation_about_z(c_angle)[:2, :2]
        R_phi = rotation_about_z(u[2])[:2, :2]
        out = []
        for c in contacts:
            p = c.pose.position[:2]
            moved = c_pos + R_c @ u[:2] + R_phi @ (p - c_pos) - p
            for axis in spring_axes('planar', c.model):
                out.append(c.pose.rotation[:2, 'xy'.index(axis)] @ moved)
        return np.array(out)

    G = grasp_map(grasp)
    assert_allclose(G, numeric_jacobian(stretches, 3), rtol=0, atol=1e-8)


def test_grasp_map_rows_are_d_and_r_cross_d():
    # the g = [d, r x d] rule by hand: a contact at r = (0.1, 0.2, 0.3) with identity frame
    grasp = Grasp('spatial', Pose.identity(),
                  (Contact('c', Pose(np.array([0.1, 0.2, 0.3]), np.eye(3))),))
    r = np.array([0.1, 0.2, 0.3])
    expected = [np.concatenate([d, np.cross(r, d)]) for d in np.eye(3)]
    assert_allclose(grasp_map(grasp), expected, atol=1e-15)


def test_grasp_length():
    grasp = Grasp('spatial', Pose(np.array([1.0, 0.0, 0.0]), np.eye(3)),
                  (Contact('a', Pose(np.array([1.0, 0.03, 0.04]), np.eye(3))),
                   Contact('b', Pose(np.array([1.0, 0.0, 0.01]), np.eye(3)))))
    assert grasp_length(grasp) == pytest.approx(0.05)
    at_center = Grasp('spatial', Pose.identity(), (Contact('a', Pose.identity()),))
    assert grasp_length(at_center) == 1.0  # all contacts at the centre: 1 m


def test_a_grasp_built_in_code_is_checked_like_a_grasp_file():
    """
    Duplicate names, shears and reflections, and poses of the wrong shape are refused by name.

    A duplicate name dropped springs from PlanResult.springs, ``2 R`` planned a quarter of
    the springs (the grasp map scales with R), and a 2-value position gave numpy's bare
    "inhomogeneous shape" ValueError. Every bundled example still plans.
    """
    from pathlib import Path
    import dataclasses
    from compliance_planner.api import analyze, load_grasp, plan
    from compliance_planner.errors import ShapeError
    examples = sorted((Path(__file__).resolve().parent.parent / 'config' / 'examples')
                      .rglob('*.yaml'))
    g0 = load_grasp(examples[0])
    for path in examples:
        try:
            g = load_grasp(path)
        except Exception:  # (not a grasp file: e.g. a hand's)
            continue
        analyze(g)  # passes the checks
    cs = list(g0.contacts)
    dup = dataclasses.replace(cs[1], name=cs[0].name)
    with pytest.raises(InputError, match=r'^contacts\[1\]\.name: duplicate contact name'):
        plan(dataclasses.replace(g0, contacts=(cs[0], dup) + tuple(cs[2:])))
    for name in ('f.1', '', 7):  # a.b.x would name a spring ambiguously; a grasp file refuses
        odd = dataclasses.replace(cs[1], name=name)
        with pytest.raises(InputError, match=r'^contacts\[1\]\.name: must be a non-empty '
                                             r"string without '\.'"):
            plan(dataclasses.replace(g0, contacts=(cs[0], odd) + tuple(cs[2:])))
    c = cs[0]
    for R, problem in ((2.0 * c.pose.rotation, 'is not orthonormal'),
                       (c.pose.rotation @ np.diag([1.0, 1.0, -1.0]), 'is a reflection')):
        bad = dataclasses.replace(c, pose=Pose(c.pose.position, R))
        with pytest.raises(InputError, match=r'^contacts\[0\]\.rotation .*' + problem):
            plan(dataclasses.replace(g0, contacts=(bad,) + tuple(cs[1:])))
    with pytest.raises(InputError, match=r'^compliance_center\.rotation: is not orthonormal'):
        plan(g0.with_center(Pose(g0.center.position, 1.01 * g0.center.rotation)))
    # a 0.5 % stretch (its springs scaled by 1 %), more than a quaternion's rounding
    with pytest.raises(InputError, match=r'^compliance_center\.rotation: is not orthonormal'):
        plan(g0.with_center(Pose(g0.center.position, 1.005 * g0.center.rotation)))
    stretched = dataclasses.replace(c, pose=Pose(c.pose.position,
                                                 c.pose.rotation @ np.diag([1.005, 1.0, 1.0])))
    with pytest.raises(InputError, match=r'^contacts\[0\]\.rotation .*is not orthonormal'):
        plan(dataclasses.replace(g0, contacts=(stretched,) + tuple(cs[1:])))
    # a rotation with an inf entry is not finite (det -inf read as a reflection before)
    R = c.pose.rotation.copy()
    R[0, 0] = np.inf
    bad = dataclasses.replace(c, pose=Pose(c.pose.position, R))
    with pytest.raises(InputError, match=r'^contacts\[0\]\.rotation: non-finite value inf'):
        analyze(dataclasses.replace(g0, contacts=(bad,) + tuple(cs[1:])))
    # ... on a passive contact too, whose rotation never enters B: forward gave inf
    from compliance_planner.api import forward
    springs = load_grasp(Path(__file__).resolve().parent.parent / 'config' / 'examples'
                         / 'forward' / 'l_peg_3d_springs.yaml')
    c = springs.contacts[0]
    bad = dataclasses.replace(c, pose=Pose(c.pose.position, R))
    with pytest.raises(InputError, match=r'^contacts\[0\]\.rotation: non-finite value inf'):
        forward(dataclasses.replace(springs, contacts=(bad,) + tuple(springs.contacts[1:])))
    # within the tolerance of a quaternion a grasp file accepts: planned as given
    near = dataclasses.replace(c, pose=Pose(c.pose.position, (1 + 5e-4) * c.pose.rotation))
    plan(dataclasses.replace(g0, contacts=(near,) + tuple(cs[1:])))
    for pose, field in ((Pose(np.zeros(2), np.eye(3)), 'position'),
                        (Pose(np.zeros(3), np.eye(2)), 'rotation')):
        bad = dataclasses.replace(c, pose=pose)
        with pytest.raises(ShapeError, match=rf'^contacts\[0\]\.{field}: expected'):
            plan(dataclasses.replace(g0, contacts=(bad,) + tuple(cs[1:])))


@pytest.mark.parametrize('field, value, message', [
    ('upper', [1.0, math.nan, 1.0], r'^contacts\[1\]\.upper: NaN bound'),
    ('lower', [0.0, math.inf, 0.0], r'^contacts\[1\]\.lower: non-finite value inf at index '
                                    r"\[1\] \(contact 'b'\)"),
    ('lower', [math.nan, 0.0, 0.0], r'^contacts\[1\]\.lower: non-finite value nan'),
])
def test_check_grasp_finite_names_a_bound_that_is_not_a_number(field, value, message):
    """check_grasp_finite: a lower bound must be finite; an upper one may be inf, not NaN."""
    from compliance_planner.grasp import check_grasp_finite
    a = Contact('a', Pose(np.array([0.05, 0.0, 0.0]), np.eye(3)))
    b = Contact('b', Pose(np.array([-0.05, 0.0, 0.0]), np.eye(3)),
                **{field: np.array(value)})
    with pytest.raises(InputError, match=message):
        check_grasp_finite(Grasp('spatial', Pose.identity(), (a, b)))
    fine = Contact('b', Pose(np.array([-0.05, 0.0, 0.0]), np.eye(3)),
                   upper=np.array([1.0, math.inf, 1.0]))
    check_grasp_finite(Grasp('spatial', Pose.identity(), (a, fine)))


def test_a_compliance_centre_of_the_wrong_shape_is_named():
    """contact_geometry names a centre whose position or rotation has the wrong shape."""
    from compliance_planner.errors import ShapeError
    a = Contact('a', Pose(np.array([0.05, 0.0, 0.0]), np.eye(3)))
    for center, field in ((Pose(np.zeros(2), np.eye(3)), 'position'),
                          (Pose(np.zeros(3), np.eye(2)), 'rotation')):
        with pytest.raises(ShapeError, match=rf'^compliance_center\.{field}'):
            grasp_map(Grasp('spatial', center, (a,)))


def test_one_tuple_of_contacts_in_a_planar_and_a_spatial_grasp_gets_each_its_springs():
    """The spring names of a grasp are those of its space, for the same contacts object too."""
    contacts = (Contact('a', planar_pose([0.05, 0.0], 0.0)),
                Contact('b', planar_pose([-0.05, 0.0], math.pi)))
    spatial = Grasp('spatial', Pose.identity(), contacts)
    planar = Grasp('planar', Pose.identity(), contacts)
    for _ in range(2):
        assert spatial.spring_names() == ('a.x', 'a.y', 'a.z', 'b.x', 'b.y', 'b.z')
        assert planar.spring_names() == ('a.x', 'a.y', 'b.x', 'b.y')
        assert grasp_map(planar).shape == (4, 3) and grasp_map(spatial).shape == (6, 6)
