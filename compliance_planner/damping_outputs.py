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
The damping beside each published stiffness, for the node (no ROS).

For every :class:`~compliance_planner.node_logic.FingerOutput` the node publishes,
:class:`DampingOutputs` computes the damping of
:func:`compliance_planner.damping.finger_damping` for the published K_theta and K_f with the
finger's joint inertia (:meth:`~compliance_planner.finger_kinematics.HandModel.joint_inertia`)
and the contact Jacobian at the output's contact point (the default tip point out of contact).

Cost: the inertia (one CRBA of the hand) is computed once per finger per configuration of the
hand model (it changes only when the planner takes new joint states); the damping is computed
again only when the finger's published stiffness, contact point or configuration changed, or
a ``damping.*`` parameter did. A ramp changes the stiffness at every step, so it recomputes at
every step. :meth:`DampingOutputs.compute_step` computes the fingers of a step together: the
contact Jacobian, the inertia terms (M with armature, U_r, Lambda_r) and their Cholesky
factors are kept while q and the contact point are unchanged, so that the generalized
eigenproblems of the joint space and of the fingertip, of all the fingers with the same joint
count, become one batched standard ``eigh`` (zero padded to a common size); the inputs are
checked on the stack, and so is the output guard (its eigenvalue test certified from the
modal dampings where it provably holds). The results agree with the checked functions of
:mod:`compliance_planner.damping` to roundoff (1e-14 of the norm on the Allegro; not bit for
bit), which it falls back to for another method or any input the batch does not take.
Measured on the Allegro at the demo grasp, 4 fingers whose stiffness changed at every step,
q and contacts unchanged (2 vCPU, the same process): 67 us per step (median; 62 us min),
against 296 us by the per-finger path it replaced (:meth:`DampingOutputs.compute` of each
finger, 4.4x; the batched ``eigh`` is about 15 us of it), about 3 us when nothing changed.
The report (:attr:`FingerDampingOutput.report`: diagonal projection error, modal
ratios) is computed only when the diagnostics ask for it.

The output guard of the stiffnesses applies: nothing non-finite and no matrix that is not
symmetric PSD is let out (roundoff removed, as for the stiffness); a damping that fails keeps
the finger's last safe damping and is reported (:meth:`DampingOutputs.errors`).
"""

from dataclasses import dataclass, replace as dataclass_replace
from functools import cached_property
import math
import sys
from typing import Iterable, Mapping, Sequence

from compliance_planner.damping import (
    _cholesky_factors, _modal_kernel_batch, _positive_definite, _symmetric_parts,
    damping_for, finger_damping, FingerDamping, fingertip_damping, ZERO_MODE_RTOL,
)
from compliance_planner.errors import CompliancePlannerError
from compliance_planner.joint_gains import controlled_mask, diagonal_approximation
from compliance_planner.node_logic import (
    ERROR, FingerOutput, guard_diagonal, guard_diagonals, guard_gains, psd_by_eigh, reason_key,
    Status, STATUS_PREFIX,
)
from compliance_planner.spatial import FloatArray
import numpy as np

_FLOAT_MAX = sys.float_info.max
_max, _sum = np.maximum.reduce, np.add.reduce  # ndarray.max / .sum without the wrapper


@dataclass(frozen=True)
class DampingSettings:
    """
    The ``damping.*`` parameters.

    :ivar zeta: damping ratio of every mode (``damping.ratio``).
    :ivar method: ``modal`` or ``unit_mass`` (``damping.method``).
    :ivar zero_mode_damping: modal damping of zero-stiffness modes, 1/s
        (``damping.zero_mode_damping``).
    :ivar armature: finger -> rotor inertia added to diag(M), shape (n,), kg*m^2
        (``damping.<finger>.armature``; empty = 0).
    :ivar joint_damping_max: finger -> limit of the diagonal D gains, shape (n,), N*m*s/rad, or
        None (``damping.<finger>.joint_damping_max``; empty = none).
    :ivar singular_value_min: lost directions of J, m/rad (``gains.singular_value_min``).
    """

    zeta: float
    method: str
    zero_mode_damping: float
    armature: Mapping[str, FloatArray]
    joint_damping_max: Mapping[str, FloatArray | None]
    singular_value_min: float


def damping_settings(values: Mapping[str, object]) -> DampingSettings:
    """
    Read the damping settings from node parameters (dotted names, defaults filled in).

    :param values: name -> value.
    """
    fingers = tuple(values['hand.fingers'])
    armature, d_max = {}, {}
    for f in fingers:
        n = len(values[f'hand.{f}.joints'])
        a = list(values.get(f'damping.{f}.armature') or [])
        armature[f] = np.asarray(a, dtype=float) if a else np.zeros(n)
        m = list(values.get(f'damping.{f}.joint_damping_max') or [])
        d_max[f] = np.asarray(m, dtype=float) if m else None
        for a in (armature[f], d_max[f]):  # handed out in a damping's inputs
            if a is not None:
                a.flags.writeable = False
    return DampingSettings(
        zeta=float(values.get('damping.ratio', 1.0)),
        method=str(values.get('damping.method', 'modal')),
        zero_mode_damping=float(values.get('damping.zero_mode_damping', 0.0)),
        armature=armature, joint_damping_max=d_max,
        singular_value_min=float(values.get('gains.singular_value_min', 0.0)))


@dataclass(frozen=True)
class FingerDampingOutput:
    """
    The damping of one finger, ready to publish.

    :ivar finger: finger name.
    :ivar joint_damping: D_theta, shape (n, n), N*m*s/rad, symmetric PSD.
    :ivar joint_damping_diagonal: one D gain per joint, shape (n,), N*m*s/rad, >= 0.
    :ivar fingertip_damping: D_f, shape (3, 3), base frame, N*s/m, symmetric PSD.
    :ivar joint_names: the joints, order of the rows and columns.
    :ivar inputs: the keyword arguments of :func:`~compliance_planner.damping.finger_damping`
        that gave it (for :attr:`report`).
    """

    finger: str
    joint_damping: FloatArray
    joint_damping_diagonal: FloatArray
    fingertip_damping: FloatArray
    joint_names: tuple[str, ...]
    inputs: Mapping[str, object]

    def __post_init__(self) -> None:
        """Make the arrays read-only: a damping is cached and handed out again."""
        self.joint_damping.flags.writeable = False
        self.joint_damping_diagonal.flags.writeable = False
        self.fingertip_damping.flags.writeable = False

    @cached_property
    def report(self) -> FingerDamping:
        """
        Return the full synthesis of finger_damping: diagonal projection error, modal ratios.

        Computed on first use (diagnostics), not on the publish path: it costs about as much
        again as the damping itself.
        """
        return finger_damping(**self.inputs)


#: A damping whose smallest modal damping is at least this times its largest, times the
#: condition number of its map B B^T, is positive definite far above roundoff (see _batch).
_CERTIFICATE_RTOL = 1e-8


@dataclass(frozen=True, eq=False)
class _Geometry:
    """
    The checked inertia terms of a finger at one J, q and armature, and their factors.

    The factors pose the finger's two modal problems for the batched kernel
    (:func:`~compliance_planner.damping._modal_kernel_batch`), both of size
    ``m = max(n, 3)`` (zero padded): with ``M = L L^T`` and ``Lambda_r = L_r L_r^T``, the
    joint space has ``G = L^-1``, ``B = L``, the fingertip ``G = L_r^-1 U_r^T``,
    ``B = U_r L_r`` (the padding adds modes that B maps to zero). ``cond`` is the condition
    number of ``B B^T`` of each (inf when B B^T is singular: the fingertip with r < 3).
    Compared by identity.
    """

    M: FloatArray  # joint inertia with armature, symmetrized, positive definite
    U_r: FloatArray  # controlled directions, (3, r)
    Lam: FloatArray  # Lambda_r, (r, r), symmetric positive definite
    G: FloatArray  # (2, m, m): joint, fingertip
    B: FloatArray  # (2, m, m): joint, fingertip
    cond: FloatArray  # (2,): joint, fingertip


def _condition(B: FloatArray) -> float:
    """Return the condition number of B B^T for a square B (inf when singular)."""
    sv = np.linalg.svd(B, compute_uv=False)
    if not (sv.size and np.all(np.isfinite(sv)) and sv[-1] > 0.0):
        return math.inf
    return float((sv[0] / sv[-1]) ** 2)


def _geometry(J: FloatArray, M: FloatArray, arm: FloatArray, singular_value_min: float
              ) -> _Geometry | None:
    """
    Return the inertia terms, or None when a check of the damping functions would fail.

    :func:`~compliance_planner.damping.fingertip_inertia` (with ``controlled_directions``)
    on ``M + diag(arm)``, by the same operations, the checks of the modal damping, and the
    Cholesky factors of the two inertias (None when one fails: the checked functions decide).
    """
    n = M.shape[0]
    if n == 0 or J.shape != (3, n) or not math.isfinite(float(_sum(np.abs(J), axis=None))):
        return None
    M_a = _positive_definite(M + np.diag(arm), n)
    if M_a is None:
        return None
    factors = _cholesky_factors(M_a)
    if factors is None:
        return None
    m = max(n, 3)
    G, B = np.zeros((2, m, m)), np.zeros((2, m, m))
    B[0, :n, :n], G[0, :n, :n] = factors
    cond = np.array([_condition(factors[0]), math.inf])
    U, sv, _ = np.linalg.svd(J, full_matrices=True)
    U_r = U[:, controlled_mask(sv, singular_value_min)].copy()
    r = U_r.shape[1]
    if r == 0:  # no fingertip damping: B maps every mode to zero
        return _Geometry(M_a, U_r, np.zeros((0, 0)), G, B, cond)
    JU = U_r.T @ J  # (r, n)
    try:
        C = JU @ np.linalg.solve(M_a, JU.T)
        Lam = np.linalg.inv(0.5 * (C + C.T))
    except np.linalg.LinAlgError:
        return None
    Lam = _positive_definite(0.5 * (Lam + Lam.T), r)
    if Lam is None:
        return None
    factors = _cholesky_factors(Lam)
    if factors is None:
        return None
    L_r, L_r_inv = factors
    G[1, :r, :3] = L_r_inv @ U_r.T
    B[1, :3, :r] = U_r @ L_r
    if r == 3:
        cond[1] = _condition(B[1, :3, :3])
    return _Geometry(M_a, U_r, Lam, G, B, cond)


def _exact_symmetric_parts(K: FloatArray, abs_sum: float) -> bool:
    """
    Return True when :func:`_symmetric_parts` of a stack K is K itself, every matrix accepted.

    K bitwise symmetric, with its sum of magnitudes ``abs_sum`` finite and at most
    ``_FLOAT_MAX / 2``: every element is then finite and at most that (a floating-point sum
    of magnitudes is at least each of them), so ``K + K^T`` is ``2 K`` exactly (no overflow;
    the two are the same bits, -0.0 included) and ``0.5 * (2 K)`` is K; the asymmetry is 0,
    which _symmetric_parts accepts. A False is no decision: the caller uses it.
    """
    if not abs_sum <= _FLOAT_MAX / 2.0:
        return False
    bits = K.view(np.int64)  # NaN aside (excluded above), equal bits: equal values and signs
    return bool((bits == bits.transpose(0, 2, 1)).all())


def _geometries(items: Sequence[tuple[FloatArray, FloatArray, FloatArray]],
                singular_value_min: float) -> list[_Geometry | None]:
    """
    Return :func:`_geometry` of several fingers of one joint count, stacked where it can.

    The same terms by the same reductions on stacks (one eigvalsh, Cholesky, inverse and SVD
    for all fingers; their results agree with the one-finger calls to roundoff). A finger
    with a lost fingertip direction, or any stack a check rejects, is passed to
    :func:`_geometry`, which decides and gives the same result as before.

    The checks skip work only where its result is known (the same bits as doing it): a
    symmetric part of a matrix that is exactly symmetric (:func:`_exact_symmetric_parts`),
    the selection of the rows of a full stack, a finiteness test element by element when
    the sum of the elements is finite. test/test_damping_fast_paths.py compares the result
    with the previous code's, bit for bit.

    :param items: (J (3, n), M (n, n), armature (n,)) per finger, the same n.
    :param singular_value_min: ``damping.singular_value_min``, m/rad.
    """
    def each(idx):
        return [_geometry(*items[i], singular_value_min) for i in idx]

    F = len(items)
    n = items[0][1].shape[0] if items and items[0][1].ndim == 2 else 0
    if F < 2 or n == 0 or any(J.shape != (3, n) or M.shape != (n, n) or arm.shape != (n,)
                              for J, M, arm in items):
        return each(range(F))
    J = np.array([it[0] for it in items], dtype=float)
    M_a = np.array([it[1] for it in items], dtype=float)
    diag = np.arange(n)
    M_a[:, diag, diag] += np.array([it[2] for it in items], dtype=float)
    abs_sum = float(_sum(np.abs(M_a), axis=None))
    if not (math.isfinite(float(_sum(np.abs(J), axis=None))) and math.isfinite(abs_sum)):
        return each(range(F))
    if not _exact_symmetric_parts(M_a, abs_sum):  # (the joint inertia of a HandModel is)
        M_a, accepted = _symmetric_parts(M_a)
        if not accepted.all():
            return each(range(F))
    w_M = np.linalg.eigvalsh(M_a)
    if not float(w_M[:, 0].min()) > 0.0:
        return each(range(F))
    try:
        L = np.linalg.cholesky(M_a)
    except np.linalg.LinAlgError:
        return each(range(F))
    Linv = np.linalg.inv(L)
    U, sv, _ = np.linalg.svd(J, full_matrices=True)
    if sv.shape[1] < 3:  # n < 3: the missing singular values are 0
        sv = np.concatenate((sv, np.zeros((F, 3 - sv.shape[1]))), axis=1)
    # r = 3: the stacked fingertip terms (every direction controlled: controlled_directions)
    full = controlled_mask(sv, singular_value_min).all(axis=1)
    out: list[_Geometry | None] = [None] * F
    rows = np.flatnonzero(full)
    if rows.size:
        if rows.size < F:  # (all rows: the stacks themselves, as their copies would be)
            U, J, M_a, L, Linv, w_M = U[rows], J[rows], M_a[rows], L[rows], Linv[rows], w_M[rows]
        U_T = U.transpose(0, 2, 1)
        JU = U_T @ J  # U_r^T J, (b, 3, n)
        try:
            C = JU @ np.linalg.solve(M_a, JU.transpose(0, 2, 1))
            Lam = np.linalg.inv(0.5 * (C + C.transpose(0, 2, 1)))
            Lam = 0.5 * (Lam + Lam.transpose(0, 2, 1))  # bitwise symmetric (a + b = b + a)
            lam_sum = float(_sum(np.abs(Lam), axis=None))
            if _exact_symmetric_parts(Lam, lam_sum):
                ok = np.ones(rows.size, dtype=bool)
            else:
                Lam, ok = _symmetric_parts(Lam)
            # (np.where of rows that are all kept is the same stack: LAPACK reads a copy)
            w_Lam = np.linalg.eigvalsh(
                Lam if ok.all() else np.where(ok[:, None, None], Lam, np.eye(3)))
            ok &= w_Lam[:, 0] > 0.0
            L_r = np.linalg.cholesky(
                Lam if ok.all() else np.where(ok[:, None, None], Lam, np.eye(3)))
            L_r_inv = np.linalg.inv(L_r)
        except np.linalg.LinAlgError:
            return each(range(F))
        m = max(n, 3)
        G, B = np.zeros((rows.size, 2, m, m)), np.zeros((rows.size, 2, m, m))
        B[:, 0, :n, :n], G[:, 0, :n, :n] = L, Linv
        G[:, 1, :3, :3] = L_r_inv @ U_T
        B[:, 1, :3, :3] = U @ L_r
        # cond(B B^T): B B^T is M_a for the joints and U_r Lambda_r U_r^T (U_r orthogonal)
        # at the fingertip, so the eigenvalues above give it without another SVD
        cond = np.stack((w_M[:, -1] / w_M[:, 0], w_Lam[:, -1] / w_Lam[:, 0]), axis=1)
        # a finite sum: every element finite; one that is not (an element, or an overflow of
        # the sum) gets the test element by element
        if math.isfinite(float(_sum(L, axis=None) + _sum(Linv, axis=None) + _sum(L_r, axis=None)
                               + _sum(L_r_inv, axis=None))):
            finite = ok
        else:
            finite = ok & (np.isfinite(L).all(axis=(1, 2)) & np.isfinite(Linv).all(axis=(1, 2))
                           & np.isfinite(L_r).all(axis=(1, 2))
                           & np.isfinite(L_r_inv).all(axis=(1, 2)))
        for k, i in enumerate(rows.tolist()):
            if finite[k]:  # else decided by _geometry below
                out[i] = _Geometry(M_a[k], U[k], Lam[k], G[k], B[k], cond[k])
    rest = [i for i in range(F) if out[i] is None]
    for i, g in zip(rest, each(rest)):
        out[i] = g
    return out


def _published_terms(out: FingerOutput, J: FloatArray, M: FloatArray, arm: FloatArray,
                     s: DampingSettings) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Return D_theta, its diagonal and D_f, by the checked functions of finger_damping."""
    M_a = M + np.diag(arm)
    opts = {'zeta': s.zeta, 'method': s.method, 'zero_mode_damping': s.zero_mode_damping}
    D_joint = damping_for(out.joint_stiffness, M_a, **opts).damping
    d = diagonal_approximation(D_joint, joint_stiffness_max=s.joint_damping_max.get(out.finger),
                               limit_name=f'damping.{out.finger}.joint_damping_max')
    D_tip, _ = fingertip_damping(out.stiffness, J, M_a,
                                 singular_value_min=s.singular_value_min, **opts)
    return D_joint, d, D_tip


def _output(job: '_Job', joint: tuple, tip: tuple, diag: tuple
            ) -> tuple[FingerDampingOutput | None, str | None]:
    """Return the output of a job's guarded terms, or (None, the guard's reasons)."""
    reasons = [r for r in (joint[1], tip[1], diag[1]) if r]
    if reasons:
        return None, '; '.join(reasons)
    out = job.out
    return FingerDampingOutput(out.finger, joint[0], diag[0], tip[0], tuple(out.joint_names),
                               job.inputs), None


def _guard_uncertified(D: FloatArray, modal: FloatArray, certified: FloatArray,
                       D_joint: FloatArray, D_tip: FloatArray
                       ) -> tuple[FloatArray, FloatArray] | None:
    """
    Return :meth:`DampingOutputs._guard_batch`'s matrices when it passes every one, else None.

    For a finite D whose diagonal gains pass its checks, as :meth:`DampingOutputs._batch`
    calls it. The matrices the certificate leaves uncertain (a finger whose K_theta has a
    zero mode: every 4-joint finger with point springs, rank J^T K_f J <= 3) need
    :func:`~compliance_planner.node_logic.psd_by_eigh`; this is _guard_batch's path for
    them without its bookkeeping for the matrices it sends to the guard, which it takes only
    when it would send none:

    * every job is done in _guard_batch (its modal dampings are finite: checked);
    * every matrix's sum of magnitudes is finite (checked on their total: _guard_batch sends
      one whose sum overflows to the guard, certified or not, which withholds it);
    * every matrix is at most ``_FLOAT_MAX / 4`` (checked on the same ``scale``); so a
      zero one is one of its zero matrices (zeros), and any other passes its scale test: a
      certified one is kept as it is;
    * the uncertified nonzero ones of each kind get the same ``psd_by_eigh`` on the same
      stack (the same rows, in order, of the same D: the same bits), and all are accepted
      (checked); a matrix it would reject, or an eigh that fails, returns None:
      _guard_batch decides;
    * the diagonal gains pass (the caller's check), as ``d_safe``.

    :return: (D_theta stack, D_f stack) with the uncertified matrices guarded, or None.
    """
    if not np.isfinite(modal).all():
        return None
    A = np.abs(D).reshape(D.shape[0], -1)
    if not math.isfinite(float(_sum(A, axis=None))):
        return None  # a matrix whose sum of magnitudes overflows: _guard_batch withholds it
    scale = _max(A, axis=1)
    if not bool((scale <= _FLOAT_MAX / 4.0).all()):
        return None
    nonzero = scale > 0.0
    guarded = []
    for parity, stack in ((0, D_joint), (1, D_tip)):
        rows = np.flatnonzero(~certified[parity::2] & nonzero[parity::2])
        zero = np.flatnonzero(~nonzero[parity::2])
        if rows.size:
            sub = stack[rows]  # a copy: D itself, or its roundoff clipped
            try:
                if not psd_by_eigh(sub, scale[2 * rows + parity]).all():
                    return None
            except np.linalg.LinAlgError:
                return None
        if rows.size == stack.shape[0]:
            stack = sub  # every matrix uncertified and nonzero
        elif rows.size or zero.size:
            stack = stack.copy()
            if rows.size:
                stack[rows] = sub
            stack[zero] = 0.0
        guarded.append(stack)
    return guarded[0], guarded[1]


class _Job:
    """One finger's damping synthesis within a step."""

    __slots__ = ('out', 'J', 'M', 'arm', 'inputs', 'geometry', 'K', 'K_f', 'result')

    def __init__(self, out: FingerOutput, J: FloatArray, M: FloatArray, arm: FloatArray,
                 inputs: dict) -> None:
        self.out, self.J, self.M, self.arm, self.inputs = out, J, M, arm, inputs
        self.geometry: _Geometry | None = None  # set when the batched path takes the job
        self.K: FloatArray | None = None  # K_theta as floats, (n, n)
        self.K_f: FloatArray | None = None  # K_f as floats, (3, 3)
        self.result: tuple[FingerDampingOutput | None, str | None] | None = None


class DampingOutputs:
    """Damping for each finger output, cached, guarded, with diagnostics values."""

    def __init__(self, hand, settings: DampingSettings) -> None:
        """
        Create the cache.

        :param hand: the hand model the planner uses (``contact_jacobian``,
            ``joint_inertia``, ``q``), at the configuration of the published step.
        :param settings: the ``damping.*`` parameters.
        """
        self._hand = hand
        self._inertia: dict[str, tuple[bytes, FloatArray]] = {}
        self._geometry: dict[str, tuple[tuple, _Geometry | None]] = {}
        self._jacobian: dict[str, tuple[tuple[bytes, bytes], FloatArray]] = {}
        self._safe: dict[str, FingerDampingOutput] = {}
        self._errors: dict[str, str] = {}
        self.computed = 0
        self.configure(settings)

    def configure(self, settings: DampingSettings) -> None:
        """Use new settings from now on (the next output recomputes every finger)."""
        self._settings = settings
        self._cache: dict[str, tuple[tuple, FingerDampingOutput | None]] = {}
        self._arm: dict[str, FloatArray] = {}
        self._state: dict[str, tuple] = {}  # finger -> (q, point, (J, M, armature, geometry))
        self._stacks: dict[int, tuple] = {}  # joint count -> (geometries, stacked factors)
        # the checks of damping_for that depend on the settings only, made once
        zeta, floor = settings.zeta, settings.zero_mode_damping
        self._fast = (settings.method == 'modal' and np.isfinite(zeta) and zeta >= 0.0
                      and np.isfinite(floor) and floor >= 0.0)

    @property
    def settings(self) -> DampingSettings:
        """Return the settings in use."""
        return self._settings

    def _joint_inertia(self, finger: str, q_key: bytes) -> FloatArray:
        entry = self._inertia.get(finger)
        if entry is not None and entry[0] == q_key:
            return entry[1]
        M = np.array(self._hand.joint_inertia(finger), dtype=float)
        M.flags.writeable = False  # cached, and handed out in a damping's inputs
        self._inertia[finger] = (q_key, M)
        return M

    def compute(self, out: FingerOutput) -> FingerDampingOutput | None:
        """
        Return the damping to publish beside a finger output.

        :meth:`compute_step` with this finger alone.

        :param out: the finger output just published.
        :return: the damping, or the finger's last safe damping when this one fails the
            guard (the reason is in :meth:`errors`), or None when there is none yet.
        """
        return self.compute_step((out,))[out.finger]

    def compute_step(self, outs: Sequence[FingerOutput]
                     ) -> dict[str, FingerDampingOutput | None]:
        """
        Return the damping to publish beside every finger output of a step.

        A finger whose stiffness, contact point and configuration are unchanged (and no
        ``damping.*`` parameter changed) gets its cached damping; the others are computed
        together: the joint and fingertip modal problems of all fingers with the same joint
        count in one batched eigen-decomposition, guarded together.

        :param outs: the finger outputs just published (one per finger).
        :return: finger -> the damping, or the finger's last safe damping when this one
            fails the guard (the reason is in :meth:`errors`), or None when there is none
            yet; in the order of ``outs``.
        """
        q_key = np.asarray(self._hand.q).tobytes()
        result: dict[str, FingerDampingOutput | None] = {}
        todo = []
        for out in outs:
            f = out.finger
            p = out.position
            key = (q_key, b'' if p is None else np.asarray(p, float).tobytes(),
                   np.asarray(out.stiffness).tobytes(),
                   np.asarray(out.joint_stiffness).tobytes(),
                   np.asarray(out.joint_stiffness_diagonal).tobytes())
            cached = self._cache.get(f)
            if cached is not None and cached[0] == key:
                result[f] = cached[1] if cached[1] is not None else self._safe.get(f)
            else:
                result[f] = None
                todo.append((out, key))
        if todo:
            for (out, key), (damping, reason) in zip(todo, self._synthesize(todo, q_key)):
                f = out.finger
                if reason:
                    self._errors[f] = 'damping withheld, last safe damping kept: ' + reason
                else:
                    self._errors.pop(f, None)
                    self._safe[f] = damping
                self._cache[f] = (key, damping)
                result[f] = damping if damping is not None else self._safe.get(f)
        return result

    def _contact_jacobian(self, finger: str, position: FloatArray | None, q_key: bytes,
                          p_key: bytes) -> FloatArray:
        entry = self._jacobian.get(finger)
        if entry is not None and entry[0] == (q_key, p_key):
            return entry[1]
        J = np.array(self._hand.contact_jacobian(finger, position), dtype=float)
        J.flags.writeable = False  # cached, and handed out in a damping's inputs
        self._jacobian[finger] = ((q_key, p_key), J)
        return J

    def _armature(self, finger: str, n: int) -> FloatArray:
        entry = self._arm.get(finger)
        if entry is not None and entry.shape == (n,):
            return entry
        arm = np.broadcast_to(np.asarray(self._settings.armature.get(finger, 0.0), dtype=float),
                              (n,))
        self._arm[finger] = arm
        return arm

    def _finger_state(self, finger: str, position: FloatArray | None, q_key: bytes,
                      p_key: bytes) -> tuple:
        """Return (J, M, armature, geometry or None), kept while q and the point are unchanged."""
        entry = self._state.get(finger)
        if entry is not None and entry[0] == q_key and entry[1] == p_key:
            return entry[2]
        J = self._contact_jacobian(finger, position, q_key, p_key)
        M = self._joint_inertia(finger, q_key)
        arm = self._armature(finger, M.shape[0])
        geometry = self._finger_geometry(finger, J, M, arm, q_key) if self._fast else None
        state = (J, M, arm, geometry)
        self._state[finger] = (q_key, p_key, state)
        return state

    def _prepare_states(self, todo: Sequence[tuple[FingerOutput, tuple]], q_key: bytes) -> None:
        """Fill the finger states that q or the contact point changed, geometries stacked."""
        if not self._fast:
            return
        groups: dict[int, list] = {}
        for out, key in todo:
            f = out.finger
            entry = self._state.get(f)
            if entry is not None and entry[0] == q_key and entry[1] == key[1]:
                continue
            try:
                J = self._contact_jacobian(f, out.position, q_key, key[1])
                M = self._joint_inertia(f, q_key)
            except (CompliancePlannerError, ValueError, np.linalg.LinAlgError):
                continue  # _finger_state raises it again, for the reason
            arm = self._armature(f, M.shape[0])
            groups.setdefault(M.shape[0], []).append((f, key[1], J, M, arm))
        for group in groups.values():
            if len(group) < 2:
                continue  # one finger: _finger_state's own path
            geometries = _geometries([(J, M, arm) for _, _, J, M, arm in group],
                                     self._settings.singular_value_min)
            for (f, p_key, J, M, arm), geometry in zip(group, geometries):
                key = (q_key, J.shape, J.tobytes(), arm.tobytes(),
                       self._settings.singular_value_min)
                self._geometry[f] = (key, geometry)
                self._state[f] = (q_key, p_key, (J, M, arm, geometry))

    def _finger_geometry(self, finger: str, J: FloatArray, M: FloatArray, arm: FloatArray,
                         q_key: bytes) -> _Geometry | None:
        key = (q_key, J.shape, J.tobytes(), arm.tobytes(), self._settings.singular_value_min)
        entry = self._geometry.get(finger)
        if entry is not None and entry[0] == key:
            return entry[1]
        geometry = _geometry(J, M, arm, self._settings.singular_value_min)
        self._geometry[finger] = (key, geometry)
        return geometry

    def _synthesize(self, todo: Sequence[tuple[FingerOutput, tuple]], q_key: bytes
                    ) -> list[tuple[FingerDampingOutput | None, str | None]]:
        """Return (damping, None) or (None, reason) for every (output, cache key) of todo."""
        s = self._settings
        d_max = s.joint_damping_max
        self._prepare_states(todo, q_key)
        results: list = [None] * len(todo)
        jobs: list[tuple[int, _Job]] = []
        groups: dict[int, list[_Job]] = {}  # joint count -> the jobs of the batched path
        for i, (out, key) in enumerate(todo):
            f = out.finger
            try:
                J, M, arm, geometry = self._finger_state(f, out.position, q_key, key[1])
                inputs = {
                    'finger': f, 'joints': tuple(out.joint_names), 'J': J, 'M': M,
                    'K_theta': out.joint_stiffness, 'K_f': out.stiffness,
                    'joint_stiffness_diagonal': out.joint_stiffness_diagonal, 'zeta': s.zeta,
                    'method': s.method, 'zero_mode_damping': s.zero_mode_damping,
                    'armature': s.armature.get(f, 0.0), 'joint_damping_max': d_max.get(f),
                    'singular_value_min': s.singular_value_min}
                job = _Job(out, J, M, arm, inputs)
                if geometry is not None:  # the batched path, for the inputs it takes
                    n = M.shape[0]
                    K = np.asarray(out.joint_stiffness, dtype=float)
                    K_f = np.asarray(out.stiffness, dtype=float)
                    limit = d_max.get(f)
                    if (K.shape == (n, n) and K_f.shape == (3, 3)
                            and (limit is None or np.shape(limit) == (n,))):
                        job.geometry, job.K, job.K_f = geometry, K, K_f
                        groups.setdefault(n, []).append(job)
            except (CompliancePlannerError, ValueError, np.linalg.LinAlgError) as exc:
                results[i] = (None, f'damping synthesis failed: {exc}')
                continue
            jobs.append((i, job))
        for n, group in groups.items():
            self._batch(n, group)
        for i, job in jobs:
            results[i] = job.result if job.result is not None else self._checked(job)
        return results

    def _checked(self, job: _Job) -> tuple[FingerDampingOutput | None, str | None]:
        """
        Return a job's result by the checked functions, guarded.

        For another method, or an input the batched path does not take: the checked
        functions raise for an input they reject.
        """
        f = job.out.finger
        try:
            # the terms of finger_damping that are published (its report waits for the
            # diagnostics): D_theta, its diagonal and D_f
            D_joint, d, D_tip = _published_terms(job.out, job.J, job.M, job.arm,
                                                 self._settings)
        except (CompliancePlannerError, ValueError, np.linalg.LinAlgError) as exc:
            return None, f'damping synthesis failed: {exc}'
        self.computed += 1
        joint, tip = guard_gains([f'fingers/{f}/joint_damping', f'fingers/{f}/damping'],
                                 [D_joint, D_tip])
        return _output(job, joint, tip,
                       guard_diagonals([f'fingers/{f}/joint_damping_diagonal'], [d])[0])

    def _factors(self, n: int, jobs: Sequence[_Job]) -> tuple:
        """
        Return the stacks of a group of n joints, kept while its geometries are unchanged.

        G, B (2b, m, m), the certificate margins (2b,), the modes of each problem that are not
        padding (2b, m) bool, joint_damping_max (b, n) or None, and a zero padded stiffness
        buffer (b, 2, m, m).
        """
        geometries = tuple(job.geometry for job in jobs)
        entry = self._stacks.get(n)
        if entry is not None and entry[0] == geometries:  # by identity
            return entry[1]
        m = max(n, 3)
        G = np.array([g.G for g in geometries]).reshape(-1, m, m)
        B = np.array([g.B for g in geometries]).reshape(-1, m, m)
        margin = 1.0 / (_CERTIFICATE_RTOL * np.array([g.cond for g in geometries]).reshape(-1))
        # the first mode of each problem that is not padding (modes come ascending: padding
        # sorts among the zero modes, in front of every mode with stiffness)
        first = np.array([(m - n, m - max(g.U_r.shape[1], 1)) for g in geometries]).reshape(-1)
        limits = [self._settings.joint_damping_max.get(job.out.finger) for job in jobs]
        d_max = None
        if any(v is not None for v in limits):
            d_max = np.array([np.full(n, np.inf) if v is None else np.asarray(v, dtype=float)
                              for v in limits])
        real = np.arange(m)[None, :] >= first[:, None]
        stacks = (G, B, margin, real, d_max, np.zeros((len(jobs), 2, m, m)))
        self._stacks[n] = (geometries, stacks)
        return stacks

    def _batch(self, n: int, jobs: Sequence[_Job]) -> None:
        """
        Set the results of jobs of n joints, modal method, in one batch.

        The computation of :func:`_published_terms` to roundoff (not bit for bit: a
        Cholesky-reduced batched ``eigh`` in place of LAPACK's generalized driver) and the
        guard: the joint and fingertip problems of every finger in one stack (interleaved,
        zero padded to ``m = max(n, 3)``), the stiffnesses checked as ``check_symmetric`` does,
        on the stack; the inertia factors kept while J, q and the armature are unchanged.
        A job whose input a check rejects (or whose problem overflows) keeps no result: the
        caller runs the checked functions, which raise or compute it.

        The guard's common case on the stack: D is finite, nonzero and exactly symmetric
        (S = D), and its smallest eigenvalue is not below 0. That last test needs no
        eigenvalues for a D = B Y diag(modal) Y^T B^T whose smallest modal damping is at
        least ``_CERTIFICATE_RTOL`` times the largest times cond(B B^T): its smallest
        eigenvalue is then at least that fraction of its norm, some 1e6 times what the
        roundoff of D and of ``eigvalsh`` can reach, so ``eigvalsh`` would find it >= 0. The
        other matrices (a zero mode with no floor: every 4-joint finger with point springs)
        get guard_gain's decision, one ``eigh`` per kind on the stack: by
        :func:`_guard_uncertified` when the guard passes them all, else by
        :meth:`_guard_batch`, which sends any that fails a test to the guard itself.
        """
        s = self._settings
        b, m = len(jobs), max(n, 3)
        G, B, margin, real, d_max, P = self._factors(n, jobs)
        if n == m:
            P[:, 0] = [job.K for job in jobs]
        else:
            P[:, 0, :n, :n] = [job.K for job in jobs]
        P[:, 1, :3, :3] = [job.K_f for job in jobs]
        K = P.reshape(2 * b, m, m)
        # check_symmetric on the stack: exactly symmetric and finite at once, else each
        if not ((K == K.transpose(0, 2, 1)).all() and math.isfinite(float(_sum(K, axis=None)))):
            K, accepted = _symmetric_parts(K)
            take = accepted[0::2] & accepted[1::2]
            if not take.all():  # rejected inputs may be non-finite: left out of the batch
                idx = np.flatnonzero(take)
                if not idx.size:
                    return
                rows = np.stack((2 * idx, 2 * idx + 1), axis=1).reshape(-1)
                jobs, K, G, B = [jobs[i] for i in idx], K[rows], G[rows], B[rows]
                margin, real = margin[rows], real[rows]
                d_max = None if d_max is None else d_max[idx]
                b = len(jobs)
        floor = float(s.zero_mode_damping)
        try:
            D, modal = _modal_kernel_batch(K, G, B, float(s.zeta), floor, ZERO_MODE_RTOL)
        except np.linalg.LinAlgError:
            return
        # the certificate: the smallest modal damping that reaches D (over the modes that are
        # not padding, which come first; with a floor > 0 the zero modes' floor need not be
        # the smallest) and the largest
        lo = np.where(real, modal, np.inf).min(axis=1)
        hi = modal[:, -1] if floor == 0.0 else np.maximum(_max(modal, axis=1), floor)
        certified = lo * margin > hi  # False for NaN; margin 0 when B B^T is singular
        # diagonal_approximation of D_theta (the diagonal of D is >= 0: a sum of squares
        # times modal dampings >= 0)
        d = np.maximum(D[0::2].diagonal(axis1=1, axis2=2)[:, :n], 0.0)
        if d_max is not None:
            d = np.minimum(d, d_max)
        D_joint = D[0::2] if n == m else np.ascontiguousarray(D[0::2, :n, :n])
        D_tip = D[1::2] if m == 3 else np.ascontiguousarray(D[1::2, :3, :3])
        common = (math.isfinite(float(_sum(D, axis=None)))
                  and (d_max is None or bool(((d >= 0.0) & (d <= _FLOAT_MAX)).all())))
        if common and not certified.all():
            guarded = _guard_uncertified(D, modal, certified, D_joint, D_tip)
            if guarded is None:  # a matrix the guard withholds, or too large: one by one
                self._guard_batch(jobs, D, modal, certified, d, D_joint, D_tip)
                return
            D_joint, D_tip = guarded
            d = np.maximum(d, 0.0)  # _guard_batch's d_safe (the same bits as d but for -0.0)
        if common:
            # the guard's common case for every matrix
            for k, job in enumerate(jobs):
                out = job.out
                job.result = (FingerDampingOutput(out.finger, D_joint[k], d[k], D_tip[k],
                                                  tuple(out.joint_names), job.inputs), None)
            self.computed += b
            return
        self._guard_batch(jobs, D, modal, certified, d, D_joint, D_tip)

    def _guard_batch(self, jobs: Sequence[_Job], D: FloatArray, modal: FloatArray,
                     certified: FloatArray, d: FloatArray, D_joint: FloatArray,
                     D_tip: FloatArray) -> None:
        """
        Guard the results of :meth:`_batch` one by one, when its common cases do not hold.

        The matrices the certificate leaves uncertain get :func:`guard_gain`'s own decision,
        stacked: D is exactly symmetric (so guard_gain's symmetric part is D itself), and
        :func:`~compliance_planner.node_logic.psd_by_eigh` decides for the joint matrices and
        for the fingertip ones. A matrix that fails, or that is too large for those operations
        to be exact, goes to :func:`guard_gains`, which gives the reason. A zero matrix (a
        finger whose springs are all at 0) is guard_gain's zeros.
        """
        b = len(jobs)
        done = np.isfinite(modal).all(axis=1)
        done = done[0::2] & done[1::2]
        A = np.abs(D).reshape(2 * b, -1)
        scale = _max(A, axis=1)
        finite = np.isfinite(_sum(A, axis=1))
        # finite, nonzero and small enough that 0.5 (D + D^T) is D exactly (False for NaN)
        passes = finite & (scale > 0.0) & (scale <= _FLOAT_MAX / 4.0)
        guarded: dict[int, tuple] = {}  # slot 2k (joint) or 2k + 1 (fingertip) -> guard result
        for parity, stack in ((0, D_joint), (1, D_tip)):
            rows = np.flatnonzero(passes[parity::2] & ~certified[parity::2] & done)
            if not rows.size:
                continue
            sub = stack[rows]  # a copy: D itself, or its roundoff clipped
            try:
                accepted = psd_by_eigh(sub, scale[2 * rows + parity])
            except np.linalg.LinAlgError:  # the guard decides, matrix by matrix
                passes[2 * rows + parity] = False
                continue
            passes[2 * rows[~accepted] + parity] = False
            for k, M in zip(rows[accepted].tolist(), sub[accepted]):
                guarded[2 * k + parity] = (M, None)
        for slot in np.flatnonzero(finite & (scale == 0.0)).tolist():  # guard_gain's zeros
            k, parity = divmod(slot, 2)
            guarded[slot] = (np.zeros_like(D_joint[k] if parity == 0 else D_tip[k]), None)
            passes[slot] = True
        diag_passes = ((d >= 0.0) & (d <= _FLOAT_MAX)).all(axis=1)  # False for NaN
        d_safe = np.maximum(d, 0.0)
        # the others go through guard_gain, all at once, for their reasons
        names, matrices, slots = [], [], []
        for k, job in enumerate(jobs):
            if done[k]:
                f = job.out.finger
                for j, (name, M) in enumerate(((f'fingers/{f}/joint_damping', D_joint[k]),
                                               (f'fingers/{f}/damping', D_tip[k]))):
                    if not passes[2 * k + j]:
                        names.append(name)
                        matrices.append(M)
                        slots.append(2 * k + j)
        if slots:
            guarded.update(zip(slots, guard_gains(names, matrices)))
        for k, job in enumerate(jobs):
            if not done[k]:
                continue  # overflowed: the checked functions
            self.computed += 1
            f = job.out.finger
            job.result = _output(
                job, guarded.get(2 * k, (D_joint[k], None)),
                guarded.get(2 * k + 1, (D_tip[k], None)),
                (d_safe[k], None) if diag_passes[k]
                else guard_diagonal(f'fingers/{f}/joint_damping_diagonal', d[k]))

    def inertia_warnings(self) -> list[str]:
        """
        Return, for the modal method, the fingers whose joint inertia is singular.

        At the hand's current configuration (the neutral one at start). Links without
        ``<inertial>`` give a finger no mass: its modal damping cannot be synthesized, and
        every step would withhold it. Said once at start, with what to do, instead of as a
        step error only.

        :return: one sentence per such finger (empty for ``unit_mass``).
        """
        if self._settings.method != 'modal':
            return []
        out = []
        for f in self._hand.finger_names:
            M = np.asarray(self._hand.joint_inertia(f), dtype=float)
            M = M + np.diag(self._armature(f, M.shape[0]))
            w = np.linalg.eigvalsh(0.5 * (M + M.T)) if M.size else np.zeros(1)
            if not w[0] > 1e-12 * max(float(w[-1]), 1e-300):
                out.append(f'finger {f!r}: its joint inertia (URDF link inertias plus '
                           f'damping.{f}.armature) is singular (smallest eigenvalue '
                           f'{w[0]:.3g}): links without <inertial>? The modal damping of this '
                           'finger cannot be computed and will be withheld; add <inertial> to '
                           f'its links, set damping.{f}.armature, or use damping.method: '
                           'unit_mass')
        return out

    def errors(self) -> dict[str, str]:
        """Return finger -> why its latest damping was withheld (fingers with an error)."""
        return dict(self._errors)

    def last(self, finger: str) -> FingerDampingOutput | None:
        """Return the last safe damping of a finger, or None."""
        return self._safe.get(finger)

    def status_values(self, finger: str) -> tuple[tuple[str, str], ...]:
        """
        Return the diagnostics values of a finger's last safe damping.

        ``joint_damping_diagonal`` (N*m*s/rad), ``fingertip_damping_error`` (relative error
        of the fingertip damping the diagonal D gains give, against D_f),
        ``diagonal_damping_ratio_min`` / ``_max`` (modal ratios of the per-joint P/D system
        (M, diag(d), diag(k)); compare with ``damping.ratio``).
        """
        d = self._safe.get(finger)
        if d is None:
            return ()
        try:
            report = d.report
        except (CompliancePlannerError, ValueError, np.linalg.LinAlgError) as exc:
            return (('damping_report', f'failed: {exc}'),)
        r = report.diagonal_damping_ratios
        lo, hi = (f'{float(np.min(r)):.6g}', f'{float(np.max(r)):.6g}') if r.size else (
            'n/a', 'n/a')
        return (('joint_damping_diagonal', ' '.join(f'{v:.6g}'
                                                    for v in d.joint_damping_diagonal)),
                ('fingertip_damping_error', f'{report.fingertip_damping_error:.6g}'),
                ('diagonal_damping_ratio_min', lo), ('diagonal_damping_ratio_max', hi))


#: The finger status value of a node that does not compute the damping (``damping.compute:
#: on_demand`` and nothing consumes it).
DAMPING_IDLE = ('damping', 'not computed: no subscriber to fingers/<finger>/damping, '
                'joint_damping or joint_damping_diagonal, no adapter, not recording '
                '(damping.compute: on_demand)')


def damping_statuses(statuses: Iterable[Status], damping: DampingOutputs, *,
                     active: bool = True) -> list[Status]:
    """
    Return the core's statuses with the damping values and guard errors of each finger.

    What the node publishes on ``/diagnostics`` for the planner and the fingers (the node then
    appends its adapters' statuses), and the offline replay too: each
    ``compliance_planner: finger <f>`` status gets :meth:`DampingOutputs.status_values`
    appended; a finger whose latest damping was withheld (:meth:`DampingOutputs.errors`) goes
    to ERROR, the reason as its message (after the core's when that was an ERROR already).

    :param statuses: :meth:`~compliance_planner.node_logic.PlannerCore.diagnostics`.
    :param damping: the damping outputs of the published steps.
    :param active: False when the node did not compute the damping of its latest step
        (``damping.compute: on_demand``, nothing consuming it): each finger status gets
        :data:`DAMPING_IDLE` instead of values that would be out of date, and no damping error.
    """
    errors = damping.errors() if active else {}
    prefix = f'{STATUS_PREFIX}: finger '
    out = []
    for s in statuses:
        if s.name.startswith(prefix):
            f = s.name[len(prefix):]
            extra = damping.status_values(f) if active else (DAMPING_IDLE,)
            s = dataclass_replace(s, values=tuple(s.values) + extra)
            if f in errors:
                message = errors[f] if s.level < ERROR else f'{s.message}; {errors[f]}'
                s = dataclass_replace(s, level=ERROR, message=message)
        out.append(s)
    return out


def damping_status_key(damping: DampingOutputs, *, active: bool = True) -> tuple:
    """
    Return the damping part of the node's status key: each damping error, by kind.

    A change of it (as of :meth:`~compliance_planner.node_logic.PlannerCore.status_key`)
    publishes ``/diagnostics`` at once.

    :param damping: the damping outputs of the published steps.
    :param active: as for :func:`damping_statuses` (idle has a key of its own).
    """
    if not active:
        return ('idle',)
    return tuple((f, reason_key(v)) for f, v in sorted(damping.errors().items()))


__all__ = ['DAMPING_IDLE', 'damping_settings', 'damping_status_key', 'damping_statuses',
           'DampingOutputs', 'DampingSettings', 'FingerDampingOutput']
