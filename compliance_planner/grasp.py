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
  (NOTES.md); a soft finger's torsion spring about the normal n has ``g = [0, n]``.

Contact models and their springs (the contact frame's z axis is the inward normal):

- ``point_with_friction``: springs along the contact frame's x, y, z (planar: x, y).
- ``frictionless``: the normal spring only, z (planar: x, the planar contact frame's x axis is
  its inward normal, since a planar contact frame is given by the angle of its x axis).
- ``soft_finger``: x, y, z and the torsion ``tz`` about z (spatial only).
"""

from dataclasses import dataclass, field

from compliance_planner.errors import InputError, ShapeError
from compliance_planner.spatial import (
    axes_for, cross2, FloatArray, Pose, rotation_about_z,
)
import numpy as np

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
        return tuple(f'{c.name}.{a}' for c in self.contacts
                     if passive is None or c.passive == passive
                     for a in spring_axes(self.space, c.model))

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


def grasp_map(grasp: Grasp, *, passive: bool | None = None) -> FloatArray:
    """
    Return G = G_o^f, one row per spring (eq. 3 and 11, rows g = [d, r x d]).

    :param grasp: the grasp; all vectors are taken into its compliance frame.
    :param passive: None for all springs, True for passive ones only, False for planned.
    :return: G, shape (n_springs, n) with n = 6 (spatial) or 3 (planar).
    """
    contacts = tuple(c for c in grasp.contacts if passive is None or c.passive == passive)
    R_ref_c = grasp.center.rotation
    r_all = contact_lever_arms(grasp, contacts)
    rows = []
    for c, r in zip(contacts, r_all):
        R_c_contact = R_ref_c.T @ c.pose.rotation  # contact axes in the compliance frame
        for axis in spring_axes(grasp.space, c.model):
            if grasp.space == 'planar':
                d = R_c_contact[:2, 'xy'.index(axis)]
                rows.append([d[0], d[1], cross2(r[:2], d)])
            elif axis == 'tz':
                rows.append(np.concatenate([np.zeros(3), R_c_contact[:, 2]]))
            else:
                d = R_c_contact[:, 'xyz'.index(axis)]
                rows.append(np.concatenate([d, np.cross(r, d)]))
    return np.array(rows, dtype=float).reshape(len(rows), grasp.dim)


def grasp_length(grasp: Grasp) -> float:
    """
    Return a characteristic length L of the grasp: the largest contact distance from the centre.

    Used to scale rows of B (1, 1/L, 1/L^2) so that their mixed units compare; 1 m when all
    contacts sit at the centre.

    :param grasp: the grasp.
    :return: L, m.
    """
    r = contact_lever_arms(grasp)
    L = float(np.max(np.linalg.norm(r, axis=1))) if len(r) else 0.0
    return L if L > 1e-12 else 1.0
