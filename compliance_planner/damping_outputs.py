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
:class:`DampingOutputs` runs :func:`compliance_planner.damping.finger_damping` on the
published K_theta and K_f with the finger's joint inertia
(:meth:`~compliance_planner.finger_kinematics.HandModel.joint_inertia`) and the contact
Jacobian at the output's contact point (the default tip point out of contact).

Cost: the inertia (one CRBA of the hand) is computed once per finger per configuration of the
hand model (it changes only when the planner takes new joint states); the damping is computed
again only when the finger's published stiffness, contact point or configuration changed, or
a ``damping.*`` parameter did. A ramp changes the stiffness at every step, so it recomputes at
every step. A recomputation checks the inputs once and runs the unchecked kernels of
:mod:`compliance_planner.damping` (the same operations, bit for bit, as the checked public
functions, which it falls back to for any input they would reject or another method); the
contact Jacobian and the inertia terms (M with armature, U_r, Lambda_r) are kept while q and
the contact point are unchanged. Measured on the Allegro at the demo grasp (2 vCPU): about
0.065 ms per finger when it recomputes (D_theta, its diagonal, D_f; 0.28 ms by the checked
functions, in the same process), about 10 us when cached; the report
(:attr:`FingerDampingOutput.report`: diagonal projection error, modal ratios) is computed
only when the diagnostics ask for it.

The output guard of the stiffnesses applies: nothing non-finite and no matrix that is not
symmetric PSD is let out (roundoff removed, as for the stiffness); a damping that fails keeps
the finger's last safe damping and is reported (:meth:`DampingOutputs.errors`).
"""

from dataclasses import dataclass
from functools import cached_property
import math
import sys
from typing import Mapping

from compliance_planner.damping import (
    _eigenvalues, _modal_kernel, _positive_definite, _symmetric_part, damping_for,
    finger_damping, FingerDamping, fingertip_damping, ZERO_MODE_RTOL,
)
from compliance_planner.errors import CompliancePlannerError
from compliance_planner.joint_gains import diagonal_approximation
from compliance_planner.node_logic import (
    FingerOutput, guard_diagonal, guard_gain, GUARD_RTOL,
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

    @cached_property
    def report(self) -> FingerDamping:
        """
        Return the full synthesis of finger_damping: diagonal projection error, modal ratios.

        Computed on first use (diagnostics), not on the publish path: it costs about as much
        again as the damping itself.
        """
        return finger_damping(**self.inputs)


@dataclass(frozen=True)
class _Geometry:
    """The checked inertia terms of a finger at one J, q and armature."""

    M: FloatArray  # joint inertia with armature, symmetrized, positive definite
    U_r: FloatArray  # controlled directions, (3, r)
    Lam: FloatArray  # Lambda_r, (r, r), symmetric positive definite


def _geometry(J: FloatArray, M: FloatArray, arm: FloatArray, singular_value_min: float
              ) -> _Geometry | None:
    """
    Return the inertia terms, or None when a check of the damping functions would fail.

    :func:`~compliance_planner.damping.fingertip_inertia` (with ``controlled_directions``)
    on ``M + diag(arm)``, by the same operations, and the checks of the modal damping.
    """
    n = M.shape[0]
    if n == 0 or J.shape != (3, n) or not math.isfinite(float(_sum(np.abs(J), axis=None))):
        return None
    M_a = _positive_definite(M + np.diag(arm), n)
    if M_a is None:
        return None
    U, sv, _ = np.linalg.svd(J, full_matrices=True)
    s_full = np.zeros(3)
    s_full[:sv.size] = sv
    U_r = U[:, s_full >= singular_value_min].copy()
    r = U_r.shape[1]
    if r == 0:
        return _Geometry(M_a, U_r, np.zeros((0, 0)))
    JU = U_r.T @ J  # (r, n)
    try:
        C = JU @ np.linalg.solve(M_a, JU.T)
        Lam = np.linalg.inv(0.5 * (C + C.T))
    except np.linalg.LinAlgError:
        return None
    Lam = _positive_definite(0.5 * (Lam + Lam.T), r)
    if Lam is None:
        return None
    return _Geometry(M_a, U_r, Lam)


def _published_terms(out: FingerOutput, J: FloatArray, M: FloatArray, arm: FloatArray,
                     s: DampingSettings) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Return D_theta, its diagonal and D_f, by the checked functions of finger_damping."""
    M_a = M + np.diag(arm)
    opts = {'zeta': s.zeta, 'method': s.method, 'zero_mode_damping': s.zero_mode_damping}
    D_joint = damping_for(out.joint_stiffness, M_a, **opts).damping
    d = diagonal_approximation(D_joint, joint_stiffness_max=s.joint_damping_max.get(out.finger))
    D_tip, _ = fingertip_damping(out.stiffness, J, M_a,
                                 singular_value_min=s.singular_value_min, **opts)
    return D_joint, d, D_tip


def _guard_gain(field_name: str, K: FloatArray) -> tuple[FloatArray | None, str | None]:
    """
    Return ``guard_gain(field_name, K)`` for a float matrix of the synthesis, faster.

    The common case (finite, nonzero, symmetric to roundoff, no eigenvalue below 0) by the
    same operations as the guard; anything else by the guard itself.
    """
    A = np.abs(K)
    if K.ndim == 2 and K.shape[0] == K.shape[1] and math.isfinite(float(_sum(A, axis=None))):
        scale = float(_max(A, axis=None))
        if scale > 0.0 and float(_max(np.abs(K - K.T), axis=None)) <= GUARD_RTOL * scale:
            S = 0.5 * (K + K.T)
            if float(_eigenvalues(S)[0]) >= 0.0:  # False for NaN: the guard decides
                return S, None
    return guard_gain(field_name, K)


def _guard_diagonal(field_name: str, d: FloatArray) -> tuple[FloatArray | None, str | None]:
    """Return ``guard_diagonal(field_name, d)``: finite gains >= 0 directly, else by it."""
    d = np.asarray(d, dtype=float).reshape(-1)
    if all(0.0 <= v <= _FLOAT_MAX for v in d.tolist()):  # False for NaN
        return np.maximum(d, 0.0), None
    return guard_diagonal(field_name, d)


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
        M = np.asarray(self._hand.joint_inertia(finger), dtype=float)
        self._inertia[finger] = (q_key, M)
        return M

    def compute(self, out: FingerOutput) -> FingerDampingOutput | None:
        """
        Return the damping to publish beside a finger output.

        :param out: the finger output just published.
        :return: the damping, or the finger's last safe damping when this one fails the
            guard (the reason is in :meth:`errors`), or None when there is none yet.
        """
        f = out.finger
        q_key = np.asarray(self._hand.q).tobytes()
        p = out.position
        key = (q_key, b'' if p is None else np.asarray(p, float).tobytes(),
               np.asarray(out.stiffness).tobytes(), np.asarray(out.joint_stiffness).tobytes(),
               np.asarray(out.joint_stiffness_diagonal).tobytes())
        cached = self._cache.get(f)
        if cached is not None and cached[0] == key:
            return cached[1] if cached[1] is not None else self._safe.get(f)
        result, reason = self._synthesize(out, q_key, key[1])
        if reason:
            self._errors[f] = 'damping withheld, last safe damping kept: ' + reason
        else:
            self._errors.pop(f, None)
            self._safe[f] = result
        self._cache[f] = (key, result)
        return result if result is not None else self._safe.get(f)

    def _contact_jacobian(self, finger: str, position: FloatArray | None, q_key: bytes,
                          p_key: bytes) -> FloatArray:
        entry = self._jacobian.get(finger)
        if entry is not None and entry[0] == (q_key, p_key):
            return entry[1]
        J = np.asarray(self._hand.contact_jacobian(finger, position), dtype=float)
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

    def _synthesize(self, out: FingerOutput, q_key: bytes, p_key: bytes
                    ) -> tuple[FingerDampingOutput | None, str | None]:
        s = self._settings
        f = out.finger
        try:
            J = self._contact_jacobian(f, out.position, q_key, p_key)
            M = self._joint_inertia(f, q_key)
            inputs = {
                'finger': f, 'joints': tuple(out.joint_names), 'J': J, 'M': M,
                'K_theta': out.joint_stiffness, 'K_f': out.stiffness,
                'joint_stiffness_diagonal': out.joint_stiffness_diagonal, 'zeta': s.zeta,
                'method': s.method, 'zero_mode_damping': s.zero_mode_damping,
                'armature': s.armature.get(f, 0.0),
                'joint_damping_max': s.joint_damping_max.get(f),
                'singular_value_min': s.singular_value_min}
            # the terms of finger_damping that are published (its report waits for the
            # diagnostics): D_theta, its diagonal and D_f
            arm = self._armature(f, M.shape[0])
            terms = self._fast_terms(out, J, M, arm, q_key) if self._fast else None
            if terms is None:  # other method, or an input the checks reject: they raise
                terms = _published_terms(out, J, M, arm, s)
            D_joint, d, D_tip = terms
        except (CompliancePlannerError, ValueError, np.linalg.LinAlgError) as exc:
            return None, f'damping synthesis failed: {exc}'
        self.computed += 1
        D_t, r1 = _guard_gain(f'fingers/{f}/joint_damping', D_joint)
        D_f, r2 = _guard_gain(f'fingers/{f}/damping', D_tip)
        diag, r3 = _guard_diagonal(f'fingers/{f}/joint_damping_diagonal', d)
        reasons = [r for r in (r1, r2, r3) if r]
        if reasons:
            return None, '; '.join(reasons)
        return FingerDampingOutput(f, D_t, diag, D_f, tuple(out.joint_names), inputs), None

    def _finger_geometry(self, finger: str, J: FloatArray, M: FloatArray, arm: FloatArray,
                         q_key: bytes) -> _Geometry | None:
        key = (q_key, J.shape, J.tobytes(), arm.tobytes(), self._settings.singular_value_min)
        entry = self._geometry.get(finger)
        if entry is not None and entry[0] == key:
            return entry[1]
        geometry = _geometry(J, M, arm, self._settings.singular_value_min)
        self._geometry[finger] = (key, geometry)
        return geometry

    def _fast_terms(self, out: FingerOutput, J: FloatArray, M: FloatArray, arm: FloatArray,
                    q_key: bytes) -> tuple[FloatArray, FloatArray, FloatArray] | None:
        """
        Return the terms of :func:`_published_terms` for the modal method, or None.

        The same computation, bit for bit, with the inputs checked once: the inertia terms
        (M with armature, U_r, Lambda_r) are kept while J, q and the armature are unchanged,
        and the stiffnesses get the checks of ``check_symmetric`` without its error paths.
        None when a check fails (the caller then runs the checked functions, which raise).
        """
        geometry = self._finger_geometry(out.finger, J, M, arm, q_key)
        if geometry is None:
            return None
        s = self._settings
        n = M.shape[0]
        K = _symmetric_part(out.joint_stiffness, (n, n))
        K_f = _symmetric_part(out.stiffness, (3, 3))
        if K is None or K_f is None:
            return None
        zeta, floor = float(s.zeta), float(s.zero_mode_damping)
        D_joint = _modal_kernel(K, geometry.M, zeta, floor, ZERO_MODE_RTOL)[0]
        d = np.maximum(D_joint.diagonal(), 0.0)  # diagonal_approximation, D_joint (n, n)
        d_max = s.joint_damping_max.get(out.finger)
        if d_max is not None:
            d = np.minimum(d, np.asarray(d_max, dtype=float).reshape(-1))
        U_r = geometry.U_r
        r = U_r.shape[1]
        if r == 0:
            return D_joint, d, np.zeros((3, 3))
        K_r = _symmetric_part(U_r.T @ K_f @ U_r, (r, r))
        if K_r is None:
            return None
        D_r = _modal_kernel(K_r, geometry.Lam, zeta, floor, ZERO_MODE_RTOL)[0]
        return D_joint, d, U_r @ D_r @ U_r.T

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


__all__ = ['damping_settings', 'DampingOutputs', 'DampingSettings', 'FingerDampingOutput']
