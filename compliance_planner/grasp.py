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
Contacts, grasps and the grasp map G = G_o^f (eq. 1, 3 and 11).

Symbols (shapes for n_s springs in all, n = 6 spatial or 3 planar):

- ``G``: the grasp Jacobian from object to fingertip space, shape (n_s, n); row k maps a small
  object displacement u_o (compliance frame, linear first) to the stretch of spring k:
  ``u_f = G u_o`` (eq. 3). For a spring along the unit direction d at the contact point r
  (both in the compliance frame, r measured from the compliance centre) the row is
  ``g = [d, r x d]`` in space and ``[d_x, d_y, r_x d_y - r_y d_x]`` in the plane
  (docs/theory.md); a soft finger's torsion spring about the normal n has ``g = [0, n]``.

Contact models and their springs (the contact frame's z axis is the inward normal):

- ``point_with_friction``: springs along the contact frame's x, y, z (planar: x, y).
- ``frictionless``: the normal spring only, z (planar: x, the planar contact frame's x axis is
  its inward normal, since a planar contact frame is given by the angle of its x axis).
- ``soft_finger``: x, y, z and the torsion ``tz`` about z (spatial only).
"""

from dataclasses import dataclass, field
import math

from compliance_planner.errors import InputError, ShapeError
from compliance_planner.spatial import (
    axes_for, FloatArray, Pose, QUATERNION_ACCEPT_TOLERANCE, rotation_about_z,
)
import numpy as np
import numpy.typing as npt

CONTACT_MODELS = ('point_with_friction', 'frictionless', 'soft_finger')

_SPRING_AXES = {
    ('spatial', 'point_with_friction'): ('x', 'y', 'z'),
    ('spatial', 'frictionless'): ('z',),
    ('spatial', 'soft_finger'): ('x', 'y', 'z', 'tz'),
    ('planar', 'point_with_friction'): ('x', 'y'),
    ('planar', 'frictionless'): ('x',),
}


def spring_axes(space: str, model: str) -> tuple[str, ...]:
    """
    Return the spring axes of a contact model, in column order.

    :param space: ``'spatial'`` or ``'planar'``.
    :param model: one of :data:`CONTACT_MODELS`.
    :return: axis names (``x``, ``y``, ``z`` of the contact frame, ``tz`` for torsion).
    :raises InputError: for an unknown model or one that does not exist in that space.
    """
    axes_for(space)
    try:
        return _SPRING_AXES[(space, model)]
    except KeyError:
        known = [m for (s, m) in _SPRING_AXES if s == space]
        raise InputError('model', f'{model!r} is not a {space} contact model; '
                                  f'known: {", ".join(known)}') from None


@dataclass(frozen=True)
class Contact:
    """
    One fingertip contact.

    :ivar name: unique name; its springs are named ``<name>.<axis>``.
    :ivar pose: T_ref_contact, the contact frame in the grasp's reference frame (position =
        contact point, z = inward normal; planar grasps use the xy plane and the rotation about
        z).
    :ivar model: contact model, one of :data:`CONTACT_MODELS`.
    :ivar hand: optional hand this contact belongs to (B = [B_1 B_2 ...], eq. 20).
    :ivar stiffness: fixed springs (passive contact) in spring order, N/m (N*m/rad for tz), or
        None for a planned contact.
    :ivar lower: lower bound per spring, N/m.
    :ivar upper: upper bound per spring, N/m (inf for none).
    :ivar force: preload force applied by the finger on the object, contact frame, N, shape (3,)
        (planar: (2,)), or None.
    """

    name: str
    pose: Pose
    model: str = 'point_with_friction'
    hand: str | None = None
    stiffness: FloatArray | None = None
    lower: FloatArray | None = None
    upper: FloatArray | None = None
    force: FloatArray | None = None

    @property
    def passive(self) -> bool:
        """Return True when the contact's springs are fixed rather than planned."""
        return self.stiffness is not None


@dataclass(frozen=True)
class Grasp:
    """
    A grasp: contacts about a compliance centre, with an optional desired stiffness.

    :ivar space: ``'spatial'`` or ``'planar'``.
    :ivar center: T_ref_c, the compliance frame in the reference frame.
    :ivar contacts: the contacts, in column order of B.
    :ivar desired_stiffness: desired K_o, compliance frame, shape (n, n), or None.
    :ivar weights: element weights, shape (n, n), 0 = don't care, or None (all 1).
    """

    space: str
    center: Pose
    contacts: tuple[Contact, ...]
    desired_stiffness: FloatArray | None = None
    weights: FloatArray | None = None
    source: str = field(default='<memory>', compare=False)

    @property
    def axes(self) -> tuple[str, ...]:
        """Return the operational axis names."""
        return axes_for(self.space)

    @property
    def dim(self) -> int:
        """Return n, the size of K_o (6 spatial, 3 planar)."""
        return len(self.axes)

    def spring_names(self, *, passive: bool | None = None) -> tuple[str, ...]:
        """
        Return the spring names ``<contact>.<axis>`` in column order.

        :param passive: None for all springs, True for passive ones only, False for planned.
        """
        st = grasp_structure(self)
        if passive is None:
            return st.names
        return st.passive_names if passive else st.planned_names

    def with_center(self, center: Pose) -> 'Grasp':
        """Return the same grasp about another compliance centre."""
        return Grasp(self.space, center, self.contacts, self.desired_stiffness, self.weights,
                     self.source)


def planar_pose(position: FloatArray, angle: float) -> Pose:
    """
    Return a planar pose as a spatial Pose in the xy plane.

    :param position: (x, y), m.
    :param angle: rotation about z, rad.
    """
    p = np.asarray(position, dtype=float).reshape(-1)
    if p.size != 2:
        raise ShapeError('position', '2 values (x, y)', f'{p.size} values')
    return Pose(np.array([p[0], p[1], 0.0]), rotation_about_z(float(angle)))


def contact_lever_arms(grasp: Grasp, contacts: tuple[Contact, ...] | None = None) -> FloatArray:
    """
    Return each contact point relative to the compliance centre, in the compliance frame.

    :param grasp: the grasp.
    :param contacts: a subset of its contacts (default all).
    :return: r_c, shape (n_contacts, 3), m.
    """
    contacts = grasp.contacts if contacts is None else contacts
    R_ref_c = grasp.center.rotation
    if not contacts:
        return np.zeros((0, 3))
    p = np.array([c.pose.position for c in contacts]) - grasp.center.position
    return p @ R_ref_c


@dataclass(frozen=True)
class GraspStructure:
    """
    The parts of a grasp that depend only on its contacts' names, models and passivity.

    Cached per structure, so that planning at a high rate does not rebuild names and index
    arrays. Spring arrays run over all springs in column order; ``planned``/``passive`` select.

    :ivar names: all spring names ``<contact>.<axis>``.
    :ivar planned_names: names of the planned springs.
    :ivar passive_names: names of the passive springs.
    :ivar spring_contact: contact index of each spring, shape (n_s,).
    :ivar spring_axis: contact-frame axis index of each spring (0, 1, 2; tz uses 2), (n_s,).
    :ivar torsion: True for a soft finger's torsion spring, shape (n_s,).
    :ivar planned: True for springs of planned contacts, shape (n_s,).
    :ivar sizes: spring count of each contact.
    :ivar planned_index: (contact, axis, torsion) arrays of the planned springs only.
    :ivar any_torsion: some spring is a torsion spring (``torsion.any()``, kept as a bool).
    :ivar any_planned_torsion: some planned spring is a torsion spring.
    :ivar planned_rows: row ``3 contact + axis`` of each planned spring among the rows of all
        contact axes (see :func:`grasp_map_from_geometry`), or None when that is every row in
        order (every contact planned, with springs along x, y, z: point contacts with friction).
    """

    names: tuple[str, ...]
    planned_names: tuple[str, ...]
    passive_names: tuple[str, ...]
    spring_contact: npt.NDArray[np.intp]
    spring_axis: npt.NDArray[np.intp]
    torsion: npt.NDArray[np.bool_]
    planned: npt.NDArray[np.bool_]
    sizes: tuple[int, ...]
    planned_index: tuple[npt.NDArray[np.intp], npt.NDArray[np.intp], npt.NDArray[np.bool_]]
    any_torsion: bool = False
    any_planned_torsion: bool = False
    planned_rows: npt.NDArray[np.intp] | None = None


_STRUCTURES: dict = {}
#: (space, contacts, structure) of the last call: a node re-plans one grasp's contacts many
#: times, and a structure depends only on its frozen contacts' names, models and passivity
_LAST_STRUCTURE: list = [None, None, None]


def grasp_structure(grasp: Grasp) -> GraspStructure:
    """
    Return the (cached) spring names and index arrays of a grasp.

    :param grasp: the grasp.
    :return: its structure.
    :raises InputError: for a contact model that does not exist in the grasp's space.
    """
    last = _LAST_STRUCTURE
    if grasp.contacts is last[1] and grasp.space == last[0]:
        return last[2]
    key = (grasp.space,) + tuple((c.name, c.model, c.stiffness is None) for c in grasp.contacts)
    st = _STRUCTURES.get(key)
    if st is not None:
        last[:] = grasp.space, grasp.contacts, st
        return st
    names, contact, axis, torsion, planned, sizes = [], [], [], [], [], []
    seen = set()
    for i, c in enumerate(grasp.contacts):
        if c.name in seen:  # (a grasp file refuses it too) its springs' names would collide
            raise InputError(f'contacts[{i}].name', f'duplicate contact name {c.name!r}')
        if not isinstance(c.name, str) or not c.name or '.' in c.name:  # (as a grasp file)
            raise InputError(f'contacts[{i}].name', "must be a non-empty string without '.' "
                             f'(the springs are named <contact>.<axis>), got {c.name!r}')
        seen.add(c.name)
        axes = spring_axes(grasp.space, c.model)
        sizes.append(len(axes))
        for a in axes:
            names.append(f'{c.name}.{a}')
            contact.append(i)
            axis.append(2 if a == 'tz' else 'xyz'.index(a))
            torsion.append(a == 'tz')
            planned.append(not c.passive)
    arrays = [np.array(v, dtype=t).reshape(-1) for v, t in
              ((contact, np.intp), (axis, np.intp), (torsion, bool), (planned, bool))]
    planned_arr = arrays[3]
    arrays += [arrays[0][planned_arr], arrays[1][planned_arr], arrays[2][planned_arr]]
    for arr in arrays:
        arr.flags.writeable = False
    rows = 3 * arrays[4] + arrays[5]
    rows.flags.writeable = False
    every_row = rows.size == 3 * len(grasp.contacts) and bool(
        (rows == np.arange(rows.size)).all())
    st = GraspStructure(
        names=tuple(names),
        planned_names=tuple(n for n, p in zip(names, planned) if p),
        passive_names=tuple(n for n, p in zip(names, planned) if not p),
        spring_contact=arrays[0], spring_axis=arrays[1], torsion=arrays[2], planned=arrays[3],
        sizes=tuple(sizes), planned_index=(arrays[4], arrays[5], arrays[6]),
        any_torsion=bool(arrays[2].any()), any_planned_torsion=bool(arrays[6].any()),
        planned_rows=None if every_row else rows)
    if len(_STRUCTURES) > 1024:  # bound the cache; grasps of a running node repeat
        _STRUCTURES.clear()
    _STRUCTURES[key] = st
    last[:] = grasp.space, grasp.contacts, st
    return st


def contact_geometry(grasp: Grasp) -> tuple[FloatArray, FloatArray]:
    """
    Return every contact's frame and lever arm in the compliance frame.

    :param grasp: the grasp.
    :return: (R_c_contact, shape (n_contacts, 3, 3), columns the contact axes in the compliance
        frame; r_c, shape (n_contacts, 3), contact points from the compliance centre, m).
    :raises ShapeError: for a position that is not 3 values or a rotation that is not 3x3.
    :raises InputError: for a rotation that is not orthonormal (:func:`check_rotations`).
    """
    contacts = grasp.contacts
    if not contacts:
        return np.zeros((0, 3, 3)), np.zeros((0, 3))
    R_ref_c = grasp.center.rotation
    try:
        R_c = np.array([c.pose.rotation for c in contacts], dtype=float)
        p_c = np.array([c.pose.position for c in contacts], dtype=float)
    except (TypeError, ValueError):  # ragged: a contact's pose of another shape
        R_c = p_c = None
    if (R_c is None or R_c.shape[1:] != (3, 3) or p_c.shape[1:] != (3,)
            or np.shape(R_ref_c) != (3, 3) or np.shape(grasp.center.position) != (3,)):
        _check_pose_shapes(grasp)
    check_rotations(grasp, R_c)
    R_all = R_ref_c.T @ R_c
    r_all = (p_c - grasp.center.position) @ R_ref_c
    return R_all, r_all


#: A rotation R of a grasp is orthonormal when ``max |R^T R - I| <=`` this: its columns'
#: norms within about 1e-3 of 1, as grasp files and messages accept a quaternion's
#: (:data:`~compliance_planner.spatial.QUATERNION_ACCEPT_TOLERANCE`; the rotations they
#: build are orthonormal to roundoff).
ROTATION_TOLERANCE = 2.0 * QUATERNION_ACCEPT_TOLERANCE


def _check_pose_shapes(grasp: Grasp) -> None:
    """Raise ShapeError naming the first pose of the grasp whose position or rotation is off."""
    poses = [('compliance_center', grasp.center)]
    poses += [(f'contacts[{i}]', c.pose) for i, c in enumerate(grasp.contacts)]
    for name, pose in poses:
        for what, value, shape in (('position', pose.position, (3,)),
                                   ('rotation', pose.rotation, (3, 3))):
            try:
                got = np.asarray(value, dtype=float).shape
            except (TypeError, ValueError):
                got = 'not an array of numbers'
            if got != shape:
                raise ShapeError(f'{name}.{what}', str(shape), str(got))


def check_rotations(grasp: Grasp, R_contacts: FloatArray | None = None) -> None:
    """
    Raise InputError naming the first rotation of the grasp that is not a proper rotation.

    A grasp built in code is not read from quaternions: a rotation whose ``R^T R`` differs from
    I by more than :data:`ROTATION_TOLERANCE` (``2 R``, a shear), or a reflection
    (``det R < 0``), would silently scale or mirror its springs. A rotation that is not finite
    is named by :func:`check_grasp_finite`.

    :param grasp: the grasp.
    :param R_contacts: its contacts' rotations, stacked (n_contacts, 3, 3), if already built.
    """
    R_c = (np.array([c.pose.rotation for c in grasp.contacts], dtype=float).reshape(-1, 3, 3)
           if R_contacts is None else R_contacts)
    R = np.concatenate((np.asarray(grasp.center.rotation, dtype=float)[None], R_c))
    finite = np.isfinite(R).all(axis=(1, 2))
    if not finite.all():  # named as not finite (a passive contact's never reaches B's check)
        check_grasp_finite(grasp)
    with np.errstate(invalid='ignore', over='ignore'):
        err = np.abs(R.transpose(0, 2, 1) @ R - np.eye(3)).max(axis=(1, 2))
    bad = (err > ROTATION_TOLERANCE) & finite
    if not bad.any():
        with np.errstate(invalid='ignore', over='ignore'):
            bad = (np.linalg.det(R) < 0.0) & finite
        if not bad.any():
            return
        problem = 'is a reflection (det < 0), not a rotation'
    else:
        problem = None
    i = int(np.argmax(bad))
    name = 'compliance_center.rotation' if i == 0 else (
        f'contacts[{i - 1}].rotation (contact {grasp.contacts[i - 1].name!r})')
    raise InputError(name, problem or f'is not orthonormal: max |R^T R - I| = {err[i]:.6g} > '
                                      f'{ROTATION_TOLERANCE:g}')


def grasp_map_from_geometry(space: str, st: GraspStructure, R_all: FloatArray,
                            r_all: FloatArray, select: npt.NDArray[np.bool_] | None = None
                            ) -> FloatArray:
    """
    Return the rows of G for the selected springs from :func:`contact_geometry` (vectorized).

    :param space: ``'spatial'`` or ``'planar'``.
    :param st: the grasp's structure.
    :param R_all: contact frames in the compliance frame, shape (n_contacts, 3, 3).
    :param r_all: lever arms, shape (n_contacts, 3), m.
    :param select: springs to keep, shape (n_s,), default all.
    :return: G, shape (n_selected, n).
    """
    if select is st.planned:
        ci, ai, tz = st.planned_index
        any_torsion = st.any_planned_torsion
    else:
        ci, ai, tz = st.spring_contact, st.spring_axis, st.torsion
        any_torsion = st.any_torsion
        if select is not None:
            ci, ai, tz = ci[select], ai[select], tz[select]
            any_torsion = any_torsion and bool(tz.any())
    if space == 'planar':
        d = R_all[ci, :, ai]  # spring directions, (m, 3)
        r = r_all[ci]
        G = np.empty((d.shape[0], 3))
        G[:, :2] = d[:, :2]
        G[:, 2] = r[:, 0] * d[:, 1] - r[:, 1] * d[:, 0]
        return G
    # [d, r x d] for all three axes of every contact at once, as rows (contact, axis) of
    # ``axes`` (n_contacts * 3, 6); the planned springs are then one row gather, or none when
    # they are every row (np.cross and per-spring 2-D gathers cost more). Per column d of R_c:
    # r x d = r_next * d_prev - r_prev * d_next, the same products and difference as the
    # per-spring form, so G is the same to the bit
    d_t = R_all.transpose(0, 2, 1)  # (n_contacts, axis, component)
    products = d_t.take(_D_ROLL, axis=2) * r_all.take(_R_ROLL, axis=1)[:, None, :]
    axes = np.concatenate((d_t, products[:, :, :3] - products[:, :, 3:]), axis=2).reshape(-1, 6)
    if select is st.planned:
        G = axes if st.planned_rows is None else axes.take(st.planned_rows, axis=0)
    else:
        G = axes.take(3 * ci + ai, axis=0)
    if any_torsion:  # torsion about the normal n: g = [0, n]
        G[tz, 3:] = G[tz, :3]
        G[tz, :3] = 0.0
    return G


#: Components gathered per axis d for the cross products: d_prev = d[[2, 0, 1]], then
#: d_next = d[[1, 2, 0]].
_D_ROLL = np.array([2, 0, 1, 1, 2, 0])
#: and r_next = r[[1, 2, 0]], r_prev = r[[2, 0, 1]].
_R_ROLL = np.array([1, 2, 0, 2, 0, 1])


def grasp_map(grasp: Grasp, *, passive: bool | None = None) -> FloatArray:
    """
    Return G = G_o^f, one row per spring (eq. 3 and 11, rows g = [d, r x d]).

    :param grasp: the grasp; all vectors are taken into its compliance frame.
    :param passive: None for all springs, True for passive ones only, False for planned.
    :return: G, shape (n_springs, n) with n = 6 (spatial) or 3 (planar).
    """
    st = grasp_structure(grasp)
    R_all, r_all = contact_geometry(grasp)
    select = None if passive is None else (~st.planned if passive else st.planned)
    return grasp_map_from_geometry(grasp.space, st, R_all, r_all, select)


def check_grasp_finite(grasp: Grasp) -> None:
    """
    Raise if a number of the grasp is NaN or infinite (a grasp built in code is not checked).

    Checks the compliance centre's pose and every contact's pose, fixed stiffness, preload force
    and lower bound; an upper bound may be inf (none) but not NaN.

    :param grasp: the grasp.
    :raises InputError: naming the first contact and field that is not finite.
    """
    values = [('compliance_center.position', grasp.center.position),
              ('compliance_center.rotation', grasp.center.rotation)]
    owners = [''] * len(values)
    for i, c in enumerate(grasp.contacts):
        values += [(f'contacts[{i}].position', c.pose.position),
                   (f'contacts[{i}].rotation', c.pose.rotation),
                   (f'contacts[{i}].stiffness', c.stiffness),
                   (f'contacts[{i}].force', c.force),
                   (f'contacts[{i}].lower', c.lower)]
        owners += [f' (contact {c.name!r})'] * 5
    for (name, value), owner in zip(values, owners):
        if value is None:
            continue
        arr = np.asarray(value, dtype=float)
        if not np.isfinite(arr).all():
            bad = np.argwhere(~np.isfinite(arr))[0].tolist()
            raise InputError(name, f'non-finite value {arr[tuple(bad)]} at index {bad}{owner}')
    for i, c in enumerate(grasp.contacts):
        if c.upper is not None and np.isnan(np.asarray(c.upper, dtype=float)).any():
            raise InputError(f'contacts[{i}].upper',
                             f'NaN bound (use inf for none) (contact {c.name!r})')


def grasp_length(grasp: Grasp, r_all: FloatArray | None = None) -> float:
    """
    Return a characteristic length L of the grasp: the largest contact distance from the centre.

    Used to scale rows of B (1, 1/L, 1/L^2) so that their mixed units compare; 1 m when all
    contacts sit at the centre.

    :param grasp: the grasp.
    :param r_all: its lever arms (:func:`contact_lever_arms`), if already computed.
    :return: L, m.
    """
    r = contact_lever_arms(grasp) if r_all is None else r_all
    # squared distances in Python floats: for the few contacts of a grasp this is cheaper
    # than a numpy row reduction, and (x*x + y*y) + z*z is the same sum numpy's forms
    L = math.sqrt(max(x * x + y * y + z * z for x, y, z in r.tolist())) if len(r) else 0.0
    return L if L > 1e-12 else 1.0
