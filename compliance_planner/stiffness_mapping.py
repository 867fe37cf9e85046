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
Forward stiffness (eq. 4 and 5) and the stiffness mapping matrix B (eq. 10 and 11).

Symbols (n_s springs, n = 6 spatial or 3 planar, n_e = n (n + 1) / 2 unique elements):

- ``K_f``: fingertip-space stiffness in spring coordinates, shape (n_s, n_s) (eq. 4).
- ``K_o``: operational stiffness about the compliance centre, shape (n, n).
- ``B``: stiffness mapping matrix, shape (n_e, n_s_planned); column k is the upper triangle
  (row-major) of ``g_k g_k^T``, so that ``K_oo = B K_ff`` for independent springs (eq. 10).
"""

from functools import lru_cache

from compliance_planner.errors import InputError, ShapeError
from compliance_planner.grasp import (
    contact_geometry, contact_lever_arms, Grasp, grasp_map, grasp_structure, GraspStructure,
    spring_axes,
)
from compliance_planner.spatial import (
    check_finite, check_symmetric, float_array, FloatArray, Pose, PSD_FLOOR, rotation_exp,
    skew, upper_triangle_indices,
)
import numpy as np
import numpy.typing as npt


def stiffness_mapping_matrix(G: FloatArray) -> FloatArray:
    """
    Return B with K_oo = B K_ff for independent springs (eq. 10 and 11).

    :param G: grasp map of the springs, shape (n_s, n).
    :return: B, shape (n (n + 1) / 2, n_s); rows in element order, columns in spring order.
    """
    G = np.asarray(G, dtype=float)
    n_e = G.shape[1] * (G.shape[1] + 1) // 2
    factors = G.T[_element_factor_rows(G.shape[1])]  # one gather: rows i, then rows j
    return factors[:n_e] * factors[n_e:]


@lru_cache(maxsize=None)
def _element_factor_rows(n: int) -> npt.NDArray[np.intp]:
    """Return the rows i then the rows j of every element a_b = (i, j) (cached, read-only)."""
    index = np.concatenate(upper_triangle_indices(n))
    index.flags.writeable = False
    return index


def spring_matrix(grasp: Grasp, K_f: FloatArray | list, *, passive: bool | None = None
                  ) -> FloatArray:
    """
    Assemble K_f in spring coordinates from any of its accepted forms.

    :param grasp: the grasp (gives the spring order).
    :param K_f: per-spring diagonal, shape (n_s,); per-contact blocks, a list with one
        (k_i, k_i) matrix per contact (k_i its spring count, e.g. 3x3 for a point contact with
        friction); or full with inter-finger coupling, shape (n_s, n_s). N/m, N*m/rad.
    :param passive: which springs (None all, True passive, False planned).
    :return: K_f, shape (n_s, n_s).
    :raises ShapeError: when the size does not match the springs.
    :raises InputError: for a non-finite value, a negative spring, or a matrix (block or full)
        that is not symmetric positive semi-definite: springs, as a grasp file's, are >= 0.
    """
    contacts = [c for c in grasp.contacts if passive is None or c.passive == passive]
    sizes = [len(spring_axes(grasp.space, c.model)) for c in contacts]
    n_s = sum(sizes)
    if isinstance(K_f, (list, tuple)) and len(K_f) == len(contacts) and all(
            _is_matrix(b) for b in K_f):
        out = np.zeros((n_s, n_s))
        start = 0
        for c, size, block in zip(contacts, sizes, K_f):
            block = float_array(f'K_f block of {c.name}', block)
            if block.shape != (size, size):
                raise ShapeError(f'K_f block of {c.name}', f'({size}, {size})', str(block.shape))
            _check_springs(f'K_f block of {c.name}', block)
            out[start:start + size, start:start + size] = block
            start += size
        return out
    K = float_array('K_f', K_f)
    if K.ndim == 1:
        if K.size != n_s:
            raise ShapeError('K_f', f'({n_s},) per-spring diagonal', str(K.shape))
        check_finite('K_f', K)
        if np.any(K < 0.0):
            raise InputError('K_f', f'a fixed stiffness must be >= 0, got {K.tolist()}')
        return np.diag(K)
    if K.shape != (n_s, n_s):
        raise ShapeError('K_f', f'({n_s}, {n_s})', str(K.shape))
    _check_springs('K_f', K)
    return K


def _check_springs(field: str, K: FloatArray) -> None:
    """Raise InputError unless the square K is finite, symmetric and PSD (to 1e-9 relative)."""
    S = check_symmetric(field, K)  # (as a grasp file's matrices: finite, symmetric)
    if not S.size:
        return
    low = float(np.linalg.eigvalsh(S)[0])
    if low < -max(1e-9 * float(np.abs(S).max()), PSD_FLOOR):
        raise InputError(field, f'a fixed stiffness must be >= 0 (positive semi-definite), '
                                f'got an eigenvalue of {low:.6g}')


def _is_matrix(value) -> bool:
    """Return True for a 2-D array-like (a per-contact block), False for anything else."""
    try:
        return np.ndim(value) == 2
    except (TypeError, ValueError):  # ragged rows: float_array names K_f for them
        return False


def spring_stiffness(G: FloatArray, K_f: FloatArray) -> FloatArray:
    """
    Return the spring part of the operational stiffness, K_o = G^T K_f G (eq. 5).

    :param G: grasp map, shape (n_s, n).
    :param K_f: fingertip-space stiffness, shape (n_s, n_s).
    :return: K_o, shape (n, n), compliance frame.
    """
    return G.T @ K_f @ G


def preload_stiffness(grasp: Grasp, forces: FloatArray | None = None) -> FloatArray:
    """
    Return the force-dependent term of eq. 4 for the contacts' preload forces.

    Physical model: finger i pushes on a point fixed on the object with a preload force f_i
    whose direction stays fixed in space while the object moves (a dead load); the object
    wrench is taken about the compliance centre as it moves with the object, in the compliance
    frame's axes (see :func:`contact_wrench`). A rotation theta moves r_i to
    ``r_i + theta x r_i``, so the moment changes by ``(theta x r_i) x f_i = [f_i]x [r_i]x
    theta`` and the term is ``K_geo = -[[0, 0], [0, sum_i [f_i]x [r_i]x]]`` (planar:
    ``K_geo[phi, phi] = sum_i r_i . f_i``). It is symmetric when the preloads are in moment
    balance (sum r_i x f_i = 0), as the paper notes below eq. 4. The effective stiffness is
    ``K'_o = G^T K_f G + K_geo`` (eq. 4 with ``-(T_f o H) = K_geo``).

    :param grasp: the grasp; each contact's ``force`` (contact frame, N) is used unless
        ``forces`` is given.
    :param forces: preloads, shape (n_contacts, 3), compliance frame, N; overrides the file.
    :return: K_geo, shape (n, n); zero when there are no preloads.
    """
    n = grasp.dim
    K_geo = np.zeros((n, n))
    f_all = contact_forces(grasp) if forces is None else np.asarray(forces, dtype=float)
    r_all = contact_lever_arms(grasp)
    for r, f in zip(r_all, f_all):
        if grasp.space == 'planar':
            K_geo[2, 2] += float(r[:2] @ f[:2])
        else:
            K_geo[3:, 3:] -= skew(f) @ skew(r)
    return K_geo


def preload_moment_imbalance(grasp: Grasp) -> FloatArray | None:
    """
    Return the net moment of the preloads about the compliance centre when it is not ~0.

    :func:`preload_stiffness` is symmetric exactly when ``sum_i r_i x f_i = 0`` (the paper,
    below eq. 4); a net moment beyond roundoff (1e-9 of ``sum_i |r_i| |f_i|``) makes K_o
    asymmetric, which a person reading it should be told.

    :param grasp: the grasp (its contacts' ``force``, contact frame, N).
    :return: the net moment, shape (3,), compliance frame, N*m; None when the preloads are in
        moment balance, absent, or the grasp is planar (its term is a scalar).
    """
    if grasp.space != 'spatial':
        return None
    f_all = contact_forces(grasp)
    r_all = contact_lever_arms(grasp)
    scale = float(np.sum(np.linalg.norm(r_all, axis=1) * np.linalg.norm(f_all, axis=1)))
    m = np.cross(r_all, f_all).sum(axis=0) if len(f_all) else np.zeros(3)
    if not scale > 0.0 or float(np.linalg.norm(m)) <= 1e-9 * scale:
        return None
    return m


def contact_forces(grasp: Grasp) -> FloatArray:
    """
    Return each contact's preload force in the compliance frame (zero when none is given).

    :param grasp: the grasp.
    :return: forces, shape (n_contacts, 3), N.
    """
    R_ref_c = grasp.center.rotation
    out = np.zeros((len(grasp.contacts), 3))
    for i, c in enumerate(grasp.contacts):
        if c.force is None:
            continue
        f = np.zeros(3)
        f[:np.size(c.force)] = c.force
        out[i] = R_ref_c.T @ c.pose.rotation @ f
    return out


def contact_wrench(grasp: Grasp, u_o: FloatArray, K_f: FloatArray) -> FloatArray:
    """
    Return the wrench on the object after a finite displacement, for the model of eq. 4.

    The model behind :func:`preload_stiffness`: the object moves by u_o = (d, theta) (compliance
    frame; the rotation is exp([theta]x) about the centre); each contact point moves with it;
    each finger pushes with its dead-load preload plus linear springs on the point's
    displacement (``K_f`` in spring coordinates, springs along the contact axes in their
    initial directions; a torsion spring resists the rotation about the normal). The wrench
    is about the displaced centre, in compliance-frame axes. Its derivative at u_o = 0 is
    ``-K'_o`` (eq. 4); tests compare the two by finite differences.

    :param grasp: the grasp (spatial).
    :param u_o: object displacement, shape (6,), (m, rad).
    :param K_f: spring stiffness, shape (n_s, n_s), all springs of the grasp.
    :return: wrench (force, moment), shape (6,), N and N*m.
    """
    if grasp.space != 'spatial':
        raise InputError('space', 'contact_wrench models spatial grasps')
    u_o = np.asarray(u_o, dtype=float).reshape(6)
    R = rotation_exp(u_o[3:])
    r_all = contact_lever_arms(grasp)
    G = grasp_map(grasp)
    f_all = contact_forces(grasp)
    # spring stretches: translational springs see the point's displacement along their axis;
    # a torsion spring sees the rotation vector's component along its normal
    stretch = np.zeros(G.shape[0])
    row = 0
    for c, r in zip(grasp.contacts, r_all):
        moved = R @ r + u_o[:3] - r
        for axis in spring_axes(grasp.space, c.model):
            g = G[row]
            stretch[row] = g[3:] @ u_o[3:] if axis == 'tz' else g[:3] @ moved
            row += 1
    spring_force = -K_f @ stretch  # along each spring's axis (or about the normal)
    wrench = np.zeros(6)
    row = 0
    for c, r, f0 in zip(grasp.contacts, r_all, f_all):
        force = f0.copy()
        moment = np.zeros(3)
        for axis in spring_axes(grasp.space, c.model):
            g = G[row]
            if axis == 'tz':
                moment += spring_force[row] * g[3:]
            else:
                force += spring_force[row] * g[:3]
            row += 1
        wrench[:3] += force
        wrench[3:] += np.cross(R @ r, force) + moment
    return wrench


def forward_stiffness(grasp: Grasp, K_f: FloatArray | list | None = None, *,
                      include_preload: bool = True) -> FloatArray:
    """
    Return K_o for given springs: G^T K_f G (eq. 5) plus the preload term of eq. 4.

    :param grasp: the grasp.
    :param K_f: fingertip stiffness of all springs in any form :func:`spring_matrix` accepts;
        default the contacts' fixed ``stiffness`` (each contact must have one).
    :param include_preload: add :func:`preload_stiffness` for the contacts' forces.
    :return: K_o, shape (n, n), compliance frame.
    :raises InputError: when K_f is omitted and a contact has no stiffness.
    """
    if K_f is None:
        missing = [(i, c.name) for i, c in enumerate(grasp.contacts) if c.stiffness is None]
        if missing:
            i, name = missing[0]
            raise InputError(f'contacts[{i}].stiffness',
                             f'contact {name!r} has none: forward needs a fixed stiffness on '
                             'every contact')
        K_f = np.concatenate([c.stiffness for c in grasp.contacts]) if grasp.contacts else []
    K = spring_matrix(grasp, K_f)
    K_o = spring_stiffness(grasp_map(grasp), K)
    if include_preload:
        K_o = K_o + preload_stiffness(grasp)
    return K_o


def passive_stiffness(grasp: Grasp) -> FloatArray:
    """
    Return the fixed contribution of passive contacts (virtual fingers), G_p^T K_p G_p.

    :param grasp: the grasp.
    :return: shape (n, n), compliance frame.
    """
    passive = [c for c in grasp.contacts if c.passive]
    if not passive:
        return np.zeros((grasp.dim, grasp.dim))
    k = np.concatenate([np.asarray(c.stiffness, dtype=float).reshape(-1) for c in passive])
    G_p = grasp_map(grasp, passive=True)
    return (G_p.T * k) @ G_p


def fingertip_stiffness(grasp: Grasp, springs: FloatArray, *,
                        R_all: FloatArray | None = None,
                        structure: GraspStructure | None = None
                        ) -> dict[str, dict[str, FloatArray]]:
    """
    Return each contact's 3x3 translational fingertip stiffness from its springs.

    ``K_contact = diag(k_x, k_y, k_z)`` in the contact frame and ``R diag(k) R^T`` in the
    compliance frame (R = R_c_contact). A soft finger's torsion spring is not part of the 3x3.

    :param grasp: the grasp (spatial or planar; planar blocks are 3x3 with z zero).
    :param springs: stiffness of every spring, in column order of :meth:`Grasp.spring_names`.
    :param R_all: the contact frames of :func:`~compliance_planner.grasp.contact_geometry`, if
        already computed.
    :param structure: :func:`~compliance_planner.grasp.grasp_structure` of the grasp, if known.
    :return: ``{contact: {'compliance_frame': 3x3, 'contact_frame': 3x3}}``.
    """
    st = grasp_structure(grasp) if structure is None else structure
    n_c = len(grasp.contacts)
    if R_all is None:
        R_all = contact_geometry(grasp)[0]
    k = np.asarray(springs, dtype=float).reshape(-1)
    if k.size != len(st.names):
        raise ShapeError('springs', f'({len(st.names)},)', f'({k.size},)')
    diag = np.zeros((n_c, 3))
    keep = ~st.torsion
    diag[st.spring_contact[keep], st.spring_axis[keep]] = k[keep]
    contact = np.zeros((n_c, 3, 3))
    contact[:, _DIAG, _DIAG] = diag
    compliance = (R_all * diag[:, None, :]) @ R_all.transpose(0, 2, 1)
    return {c.name: {'contact_frame': contact[i], 'compliance_frame': compliance[i]}
            for i, c in enumerate(grasp.contacts)}


_DIAG = np.arange(3)


__all__ = ['contact_forces', 'contact_wrench', 'fingertip_stiffness', 'forward_stiffness',
           'passive_stiffness', 'preload_stiffness', 'Pose', 'spring_matrix',
           'spring_stiffness', 'stiffness_mapping_matrix']
