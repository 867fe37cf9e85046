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
The planner node's logic without ROS: inputs, planning, staleness, rate limits, output guard.

:class:`PlannerCore` is what ``planner_node`` runs; the MCAP replay tool runs the same code
without DDS. It takes decoded inputs (numpy arrays, see ``conversions``), keeps only the latest
of each, and :meth:`PlannerCore.step` returns what to publish.

Symbols (per finger of n joints; base frame = ``hand.base_frame``):

- ``K_f``: fingertip Cartesian stiffness, shape (3, 3), base frame, N/m;
  ``K_f = R diag(k) R^T`` with k the finger's three planned springs (contact frame x, y, z)
  and R = R_base_contact.
- ``J``: contact-point translational Jacobian, shape (3, n), base frame, m/rad.
- ``K_theta``: joint stiffness, shape (n, n), N*m/rad; ``K_theta = J^T K_f J`` (computed by
  the gain model, which also handles singular fingers and limits).
- ``K_o``: object stiffness about the compliance centre, shape (6, 6), compliance frame.

Time: ``now`` is in seconds (any monotonic clock, the node's clock in the node); stamps are
integer nanoseconds and are only carried through to the outputs.

Rate limiting: a finger's published setpoint moves from the last published one towards the
target by ``S + alpha (T - S)`` with one alpha in [0, 1] for K_f, K_theta and the diagonal,
the largest that keeps every element's change within ``max rate * dt``. A convex combination
of symmetric PSD matrices is symmetric PSD, so rate limiting never breaks the output guard.
"""

import dataclasses
from dataclasses import dataclass, field
import functools
import math
import sys
from typing import Callable, Mapping, Protocol, Sequence

from compliance_planner.errors import (
    closest_name, CompliancePlannerError, InputError, ShapeError,
)
from compliance_planner.grasp import Contact, Grasp, spring_axes
from compliance_planner.joint_gains import (
    controlled_directions, controlled_mask, exactly_lost, joint_stiffness, null_space_basis,
    null_space_term, spring_directions, spring_upper_bounds, upper_bounds_kernel,
)
from compliance_planner.planning import analyze_grasp, plan_grasp, PlanResult
from compliance_planner.spatial import (
    check_symmetric, elements_to_symmetric, FloatArray, Pose, PSD_FLOOR,
    QUATERNION_ACCEPT_TOLERANCE, quaternions_to_rotations, rotation_from_quaternion,
    symmetric_eigh,
)
import numpy as np

OK, WARN, ERROR, STALE = 0, 1, 2, 3
LEVEL_NAMES = {OK: 'OK', WARN: 'WARN', ERROR: 'ERROR', STALE: 'STALE'}

#: Inputs whose age can be watched (``timeouts.watched_inputs``).
WATCHABLE_INPUTS = ('contacts', 'joint_states', 'desired_stiffness')
#: What to do when a watched input is stale (``timeouts.on_stale``).
STALE_ACTIONS = ('hold', 'ramp_to_free_space')
#: The planner's note while finger joints are missing from joint_states (names follow).
_WAITING_FOR_JOINTS = 'waiting for joint_states of '
#: How long finger joints may be missing from joint_states after the first of the hand's
#: came before the planner's wait for them is a WARN, s (timeouts.input if longer).
JOINTS_MISSING_S = 5.0
#: Relative tolerance of the output guard (symmetry, PSD) against the matrix's magnitude.
GUARD_RTOL = 1e-9
#: The farthest a compliance centre may be from the base frame in any axis, m: the bound of
#: ``planner.compliance_frame.position``, which a ``compliance_frame`` message keeps too.
COMPLIANCE_CENTRE_MAX_M = 10.0
_FLOAT_MAX = sys.float_info.max
_AXIS_INDEX = {'x': 0, 'y': 1, 'z': 2}
#: Status name prefix (``<node>: planner``, ``<node>: finger <name>``).
STATUS_PREFIX = 'compliance_planner'


class HandKinematics(Protocol):
    """What the core needs from the hand model (``finger_kinematics.HandModel`` has it)."""

    base_frame: str
    finger_names: tuple[str, ...]

    def configuration(self, joint_positions: Mapping[str, float], *,
                      require_fingers: bool = True, ignore_unknown: bool = False) -> FloatArray:
        """Return q from joint name -> position."""

    def update(self, q: FloatArray) -> None:
        """Compute the kinematics at q."""

    def contact_jacobian(self, finger: str, point_base: FloatArray | None = None
                         ) -> FloatArray:
        """Return J, shape (3, n), base frame."""

    def tip_position(self, finger: str) -> FloatArray:
        """Return the default contact point, base frame."""

    def frame_placement(self, frame: str) -> Pose:
        """Return T_base_frame (contacts.frame tip)."""

    def contact_frame_on_link(self, link: str, offset_link: FloatArray,
                              normal_link: FloatArray) -> Pose:
        """Return T_base_contact of a point and inward normal on a link (fingertips)."""


@dataclass(frozen=True)
class FingerJointGains:
    """
    Joint gains of one finger for a fingertip stiffness.

    :ivar stiffness: K_theta, shape (n, n), N*m/rad.
    :ivar diagonal: gains for per-joint controllers, shape (n,), N*m/rad.
    :ivar singular: the finger's Jacobian lost rank (some K_f directions are not realizable).
    :ivar notes: sentences for the diagnostics (clamped gains, singular directions).
    """

    stiffness: FloatArray
    diagonal: FloatArray
    singular: bool = False
    notes: tuple[str, ...] = ()


class GainModel(Protocol):
    """Joint-gain maths the core needs (adapter over ``joint_gains``)."""

    def spring_upper_bounds(self, finger: str, J: FloatArray, R_base_contact: FloatArray
                            ) -> FloatArray:
        """Return the largest stiffness of each spring of the contact model, N/m."""

    def joint_gains(self, finger: str, J: FloatArray, K_f: FloatArray,
                    R_base_contact: FloatArray) -> 'FingerJointGains':
        """Return K_theta and the diagonal gains for K_f (base frame)."""


@dataclass(frozen=True)
class CoreConfig:
    """
    The node parameters the core uses (names in ``parameters.yaml``).

    :ivar fingers: finger names, the order of the contacts' poses (``hand.fingers``).
    :ivar joints: finger -> joint names (``hand.<finger>.joints``).
    :ivar base_frame: frame of every input and output (``hand.base_frame``).
    :ivar default_center: default compliance frame in the base frame
        (``planner.compliance_frame.*``).
    :ivar contact_model: model of every contact (``planner.contact_model``).
    :ivar spring_min: lower bound of every spring, N/m (``planner.spring_min``).
    :ivar spring_max: upper bound of every spring, N/m (``planner.spring_max``).
    :ivar default_weights: element weights, shape (6, 6), or None for all 1
        (``planner.weights``).
    :ivar free_space_stiffness: Cartesian stiffness of a finger without contact, N/m,
        isotropic (``planner.free_space_stiffness``).
    :ivar free_space_joint_stiffness: joint stiffness of a finger without contact, N*m/rad
        (``gains.free_space_joint_stiffness``).
    :ivar input_timeout: age after which a watched input is stale, s; 0 = never
        (``timeouts.input``).
    :ivar watched_inputs: inputs whose age is watched (``timeouts.watched_inputs``).
    :ivar on_stale: ``hold`` or ``ramp_to_free_space`` (``timeouts.on_stale``).
    :ivar max_stiffness_rate: largest change of a K_f element, N/m/s; 0 = unlimited
        (``planner.max_stiffness_rate``).
    :ivar max_joint_stiffness_rate: largest change of a K_theta element, N*m/rad/s;
        0 = unlimited (``planner.max_joint_stiffness_rate``).
    """

    fingers: tuple[str, ...]
    joints: Mapping[str, tuple[str, ...]]
    base_frame: str
    default_center: Pose = field(default_factory=Pose.identity)
    contact_model: str = 'point_with_friction'
    spring_min: float = 0.0
    spring_max: float = math.inf
    default_weights: FloatArray | None = None
    free_space_stiffness: float = 0.0
    free_space_joint_stiffness: float = 0.5
    input_timeout: float = 0.5
    watched_inputs: tuple[str, ...] = ('contacts', 'joint_states')
    on_stale: str = 'hold'
    max_stiffness_rate: float = 0.0
    max_joint_stiffness_rate: float = 0.0
    # the longest time one step's rate limits count, s: two periods of the timer that steps
    # (publish.rate in timer mode, else publish.watchdog_rate); a clock that jumps ahead
    # (sim time) or a long pause then starts a ramp, not a step
    max_step_dt: float = math.inf
    # contacts from the finger kinematics (``contacts.*``; see _contacts_in_base)
    contact_frame: str = 'base'
    contact_source: str = 'topic'
    refresh_rate: float = 0.0
    tip_links: Mapping[str, str] = field(default_factory=dict)
    in_contact: Mapping[str, bool] = field(default_factory=dict)
    tip_contacts: Mapping[str, tuple[FloatArray, FloatArray]] = field(default_factory=dict)


@dataclass(frozen=True)
class FingerOutput:
    """
    The setpoints of one finger, ready to publish.

    :ivar finger: finger name.
    :ivar joint_names: the finger's joints, order of K_theta's rows and columns.
    :ivar in_contact: False when the finger gets its free-space gains.
    :ivar stiffness: K_f, shape (3, 3), base frame, N/m.
    :ivar joint_stiffness: K_theta, shape (n, n), N*m/rad.
    :ivar joint_stiffness_diagonal: shape (n,), N*m/rad.
    :ivar position: contact point (or default tip point out of contact), base frame, m, or
        None when unknown.
    :ivar target_reached: False while rate limiting still moves it towards its target.
    """

    finger: str
    joint_names: tuple[str, ...]
    in_contact: bool
    stiffness: FloatArray
    joint_stiffness: FloatArray
    joint_stiffness_diagonal: FloatArray
    position: FloatArray | None = None
    target_reached: bool = True


@dataclass(frozen=True)
class Status:
    """
    One diagnostic status (diagnostic_msgs/DiagnosticStatus without ROS).

    :ivar level: OK, WARN, ERROR or STALE.
    :ivar name: e.g. ``compliance_planner: finger index``.
    :ivar message: a sentence; for WARN and ERROR, the reason.
    :ivar values: (key, value) pairs.
    """

    level: int
    name: str
    message: str
    values: tuple[tuple[str, str], ...] = ()


class DiagnosticsPace:
    """
    When a node publishes ``/diagnostics`` for an event: at once, at most every MIN_INTERVAL_S.

    A status that changed is published at once unless the last ``/diagnostics`` went out less
    than :data:`MIN_INTERVAL_S` ago on the node clock; then it is :attr:`pending` and goes out
    with the first step after that (an input, the watchdog or publish timer) or with the
    periodic one, whichever comes first. A rejected message is published at once unless one of
    the same input was, less than that ago: so each input's ERROR is seen, even when another
    input's came just before and a valid message clears it at once. A stream of bad messages
    or a status flipping at the input rate (two drivers of one joint, a contact flickering
    NaN) therefore makes about 10 arrays a second beside the periodic ones, not one per
    message. The node clock, not a steady one, so that the offline replay, on the bag clock,
    publishes exactly what the node did; a clock that went back publishes at once.
    """

    #: s, node clock, between two event-driven ``/diagnostics`` (of one input's rejections).
    MIN_INTERVAL_S = 0.1

    def __init__(self) -> None:
        self._last: float | None = None
        self._rejected: dict[str, float] = {}  # input -> when its rejection was published
        #: an event's ``/diagnostics`` is held back, to publish at the next step or the timer
        self.pending = False

    def _recent(self, last: float | None, now: float) -> bool:
        return last is not None and 0.0 <= now - last < self.MIN_INTERVAL_S

    def event(self, now: float, rejected: str | None = None) -> bool:
        """
        Return True when an event's ``/diagnostics`` is to go out now; else hold it back.

        :param now: node clock, s.
        :param rejected: the input whose message was rejected, for a rejection.
        """
        if rejected is not None:
            if self._recent(self._rejected.get(rejected), now):
                self.pending = True
                return False
            self._rejected[rejected] = now
            return True
        if self._recent(self._last, now):
            self.pending = True
            return False
        return True

    def published(self, now: float) -> None:
        """Note a ``/diagnostics`` published now (event-driven or periodic)."""
        self._last = now
        self.pending = False


class StatusLog:
    """
    Which statuses a node logs to its console: each change of level or reason kind.

    ``/diagnostics`` says everything; a node started by hand without ros2cli shows only its
    console, where a rejected input, an infeasible target or a stale input were silent. A
    status is logged when it becomes WARN or ERROR, when its reason changes kind while it is
    (:func:`reason_key`: not when only its numbers move), and when it is OK again; at most
    once a second per status, the change held back meanwhile logged at a later call (the
    node's diagnostics timer makes one at least every ``publish.diagnostics_rate``, and a
    steady-clock timer while :attr:`pending`). The second is the console's, a monotonic
    clock: a paused simulated clock must not hold the changes back for good.
    """

    #: s between two lines of one status.
    MIN_INTERVAL_S = 1.0

    def __init__(self) -> None:
        self._logged: dict[str, tuple[int, str]] = {}  # name -> (level, reason key) logged
        self._time: dict[str, float] = {}  # name -> when it was logged, s
        #: names of the statuses whose change was held back, to log at a later call
        self.pending: set[str] = set()

    def changes(self, now: float, statuses: Sequence[Status]) -> list[Status]:
        """
        Return the statuses to log now, and remember them as logged.

        :param now: s, a monotonic clock (one that went back logs at once).
        :param statuses: the statuses the node publishes.
        """
        lines = []
        for st in statuses:
            key = (st.level, reason_key(st.message))
            before = self._logged.get(st.name, (OK, ''))
            if key == before:
                self.pending.discard(st.name)
                continue
            if st.level == OK and before[0] == OK:  # an OK note changing: nothing to tell
                self._logged[st.name] = key
                self.pending.discard(st.name)
                continue
            t = self._time.get(st.name)
            if t is not None and 0.0 <= now - t < self.MIN_INTERVAL_S:
                self.pending.add(st.name)  # told at a later call, if it still holds then
                continue
            self._logged[st.name], self._time[st.name] = key, now
            self.pending.discard(st.name)
            lines.append(st)
        return lines


@dataclass(frozen=True)
class StepOutput:
    """
    What one :meth:`PlannerCore.step` asks the node to publish.

    :ivar stamp_ns: stamp of the input that caused these outputs, ns.
    :ivar fingers: one output per finger, in finger order.
    :ivar achieved_stiffness: K_o of the published K_f about the compliance centre, shape
        (6, 6), compliance frame.
    :ivar desired_stiffness: K_o asked, shape (6, 6), compliance frame.
    :ivar center: the compliance frame used, in the base frame.
    :ivar planned: True when a new plan was computed in this step.
    :ivar feasible: whether the latest plan met the target.
    :ivar reason: why the outputs are published: ``plan``, ``ramp``, ``stale`` or ``timer``.
    """

    stamp_ns: int
    fingers: tuple[FingerOutput, ...]
    achieved_stiffness: FloatArray
    desired_stiffness: FloatArray | None
    center: Pose
    planned: bool
    feasible: bool
    reason: str


def guard_gain(field_name: str, K: FloatArray) -> tuple[FloatArray | None, str | None]:
    """
    Return a gain matrix safe to publish, or the reason it is not.

    Rejects non-finite values, asymmetry beyond roundoff and eigenvalues clearly below zero;
    roundoff (asymmetry within ``GUARD_RTOL``, eigenvalues down to -1e-6 of the largest
    magnitude, or to ``-PSD_FLOOR`` for a subnormal matrix) is removed: the result is exactly
    symmetric and PSD, with a non-negative diagonal.

    :param field_name: named in the reason.
    :param K: the matrix, shape (n, n).
    :return: (safe matrix, None) or (None, reason).
    """
    K = np.asarray(K, dtype=float)
    if K.ndim != 2 or K.shape[0] != K.shape[1]:
        return None, f'{field_name}: not square, shape {K.shape}'
    if not math.isfinite(float(np.abs(K).sum())):  # any NaN or inf (or overflow) rejects
        return None, f'{field_name}: non-finite value'
    scale = float(np.abs(K).max(initial=0.0))
    if scale == 0.0:
        return np.zeros_like(K), None
    if float(np.abs(K - K.T).max()) > GUARD_RTOL * scale:
        return None, f'{field_name}: not symmetric'
    S = 0.5 * (K + K.T)
    w, V = np.linalg.eigh(S)  # one decomposition decides and, for roundoff, clips
    w_min = float(w[0])
    if w_min < -max(1e-6 * scale, PSD_FLOOR):
        return None, f'{field_name}: not positive semi-definite (eigenvalue {w_min:.6g})'
    if w_min < 0.0:
        S = (V * np.maximum(w, 0.0)) @ V.T
        S = 0.5 * (S + S.T)
    return S, None


def guard_diagonal(field_name: str, d: FloatArray) -> tuple[FloatArray | None, str | None]:
    """
    Return per-joint gains safe to publish (finite, >= 0), or the reason they are not.

    :param field_name: named in the reason.
    :param d: gains, shape (n,).
    :return: (gains, None) or (None, reason); roundoff below zero is set to 0.
    """
    d = np.asarray(d, dtype=float).reshape(-1)
    if not np.all(np.isfinite(d)):
        return None, f'{field_name}: non-finite value'
    scale = float(np.max(np.abs(d), initial=0.0))
    if np.any(d < -1e-6 * max(scale, 1e-300)):
        i = int(np.argmin(d))
        return None, f'{field_name}: negative gain {d[i]:.6g} at index {i}'
    return np.maximum(d, 0.0), None


_NUMBER_CHARS = str.maketrans('', '', '0123456789.+-eE')


@functools.lru_cache(maxsize=512)
def reason_key(text: str) -> str:
    """
    Return a diagnostics reason without the characters numbers are written with.

    Digits, signs, decimal points and exponent letters (``{:.6g}`` writes ``-1.2e-07``) go:
    ``infeasible target ...; 3 was asked, 1.0068 is the nearest`` and the same with -1.2e-07
    have the same key; ``no finger in contact`` has another. The key only compares reasons
    (it is not shown), so the letters e it also drops from the words do no harm.
    """
    return text.translate(_NUMBER_CHARS)


def _reasons_key(reasons: Mapping[str, str]) -> tuple:
    """Return (name, :func:`reason_key` of its reason) for each entry, sorted by name."""
    return tuple((k, reason_key(v)) for k, v in sorted(reasons.items()))


def parse_stiffness_values(field_name: str, values: FloatArray, *, n: int = 6) -> FloatArray:
    """
    Return a symmetric n x n matrix from n*n row-major values or the n(n+1)/2 upper triangle.

    :param field_name: message field named in errors (e.g. ``desired_stiffness.data``).
    :param values: the values.
    :param n: matrix size.
    :return: shape (n, n), symmetric.
    :raises ShapeError: for another size.
    :raises InputError: for a non-finite value or an asymmetric full matrix.
    """
    v = np.asarray(values, dtype=float).reshape(-1)
    n_tri = n * (n + 1) // 2
    if v.size not in (n * n, n_tri):
        raise ShapeError(field_name, f'{n * n} values ({n}x{n} row-major) or {n_tri} '
                                     '(upper triangle)', f'{v.size} values')
    if not np.all(np.isfinite(v)):
        i = int(np.argmax(~np.isfinite(v)))
        raise InputError(f'{field_name}[{i}]', f'non-finite value {v[i]}')
    if v.size == n_tri:
        return elements_to_symmetric(v, n)
    K = v.reshape(n, n)
    if not (K - K.T).any():  # exactly symmetric: check_symmetric would return K itself
        return K.copy()
    with np.errstate(over='ignore'):  # K - K^T of values near the float limit: asymmetric
        return check_symmetric(field_name, K)  # K / 2 + K^T / 2: finite


def _rows(field_name: str, values: FloatArray, width: int) -> FloatArray:
    """Return ``values`` as rows of ``width`` floats, or raise a ShapeError naming the field."""
    v = np.asarray(values, dtype=float)
    if v.size % width:
        raise ShapeError(field_name, f'{width} values per pose', f'{v.size} values')
    return v.reshape(-1, width)


def _contact_rotations(P: FloatArray, Q: FloatArray
                       ) -> tuple[list[bool], list[FloatArray | None]] | None:
    """
    Return (in contact, rotations) of contact rows P (F, 3) and Q (F, 4), all at once.

    The common case of :func:`_checked_contact_rotations` as a few array operations: every
    position finite or NaN-marked, every quaternion of a finger in contact finite and within
    ``QUATERNION_ACCEPT_TOLERANCE`` of unit norm, renormalized (the rotation of
    :func:`rotation_from_quaternion` to roundoff). None when any row is not: the checked path
    then names the field and the problem.
    """
    with np.errstate(invalid='ignore', over='ignore', divide='ignore'):
        on = ~np.isnan(P).any(axis=1)
        norm = np.sqrt((Q * Q).sum(axis=1))
        # False for NaN and inf: a non-finite quaternion or position goes the checked way
        if not (np.isfinite(P[on]).all()
                and (np.abs(norm[on] - 1.0) <= QUATERNION_ACCEPT_TOLERANCE).all()):
            return None
        R = quaternions_to_rotations(Q / norm[:, None])
    in_contact = on.tolist()
    return in_contact, [R[i] if c else None for i, c in enumerate(in_contact)]


def _checked_contact_rotations(fingers: Sequence[str], P: FloatArray, Q: FloatArray
                               ) -> tuple[list[bool], list[FloatArray | None]]:
    """
    Return (in contact, rotations) of contact rows, row by row; raise for the first bad one.

    A row with a NaN position is out of contact (no rotation); any other must have a finite
    position and a quaternion :func:`rotation_from_quaternion` takes.

    :raises InputError: naming the pose's field and finger.
    """
    in_contact: list[bool] = []
    rotations: list[FloatArray | None] = []
    for i, finger in enumerate(fingers):
        p = P[i]
        if np.any(np.isnan(p)):
            in_contact.append(False)
            rotations.append(None)
            continue
        if not np.all(np.isfinite(p)):
            raise InputError(f'contacts.poses[{i}].position ({finger})', 'infinite value')
        rotations.append(rotation_from_quaternion(
            f'contacts.poses[{i}].orientation ({finger})', Q[i]))
        in_contact.append(True)
    return in_contact, rotations


def stiffness_ellipsoid(K: FloatArray) -> tuple[FloatArray, FloatArray]:
    """
    Return the principal stiffnesses and axes of a 3x3 stiffness (for an ellipsoid marker).

    :param K: symmetric PSD, shape (3, 3), N/m.
    :return: (eigenvalues (3,) >= 0, rotation (3, 3) whose columns are the principal axes,
        right-handed).
    """
    w, V = symmetric_eigh(K)
    if np.linalg.det(V) < 0:
        V[:, 2] = -V[:, 2]
    return np.maximum(w, 0.0), V


def object_stiffness_map(center: Pose, points: Sequence[FloatArray]) -> FloatArray:
    """
    Return T, shape (36, 9 F), with ``K_o = T @ [vec K_f,1, ..., vec K_f,F]`` (eq. 5, row-major).

    :func:`object_stiffness` as one linear map of the fingertip stiffnesses for fixed contact
    points and compliance frame: with ``G_i = R H_i`` (3, 6), ``K_o = sum_i G_i^T K_f,i G_i``
    and ``vec(G^T K G) = (G^T kron G^T) vec(K)``. Symmetrize the result as
    :func:`object_stiffness` does.

    :param center: the compliance frame in the base frame.
    :param points: contact points, base frame, m.
    """
    R = center.rotation
    r = (np.asarray(points, dtype=float).reshape(-1, 3) - center.position) @ R
    F = r.shape[0]
    H = np.zeros((F, 3, 6))  # H_i = [I, -[r_i]x]: fingertip motion per object twist
    H[:, [0, 1, 2], [0, 1, 2]] = 1.0
    H[:, 0, 4], H[:, 0, 5], H[:, 1, 5] = r[:, 2], -r[:, 1], r[:, 0]
    H[:, 1, 3], H[:, 2, 3], H[:, 2, 4] = -r[:, 2], r[:, 1], -r[:, 0]
    G = R @ H  # (F, 3, 6), base-frame fingertip motion
    # T[p, q, i, j, k] = G_i[j, p] G_i[k, q]: (G^T K G)[p, q] = sum_jk G[j, p] K[j, k] G[k, q]
    return np.einsum('ijp,ikq->pqijk', G, G).reshape(36, 9 * F)


def object_stiffness(center: Pose, points: Sequence[FloatArray], K_fs: Sequence[FloatArray]
                     ) -> FloatArray:
    """
    Return the spring part of K_o for fingertip stiffnesses at contact points (eq. 5).

    A small object displacement (d, theta) at the centre (compliance axes) moves a contact at
    r (from the centre, compliance axes) by ``d + theta x r = H u`` with ``H = [I, -[r]x]``,
    so ``K_o = sum_i H_i^T (R^T K_f,i R) H_i`` with R = R_base_compliance.

    :param center: the compliance frame in the base frame.
    :param points: contact points, base frame, m.
    :param K_fs: fingertip stiffnesses, each (3, 3), base frame, N/m.
    :return: K_o, shape (6, 6), compliance frame.
    """
    K_o = np.zeros((6, 6))
    if not len(points):
        return K_o
    R = center.rotation
    r = (np.asarray(points, dtype=float).reshape(-1, 3) - center.position) @ R  # R^T (p - c)
    K = R.T @ np.asarray(K_fs, dtype=float).reshape(-1, 3, 3) @ R  # compliance axes
    S = np.zeros_like(K)  # [r]x, so H = [I, -S] and H^T K H = [[K, -K S], [S K, -S K S]]
    S[:, 0, 1], S[:, 0, 2], S[:, 1, 2] = -r[:, 2], r[:, 1], -r[:, 0]
    S[:, 1, 0], S[:, 2, 0], S[:, 2, 1] = r[:, 2], -r[:, 1], r[:, 0]
    SK = S @ K
    K_o[:3, :3] = K.sum(axis=0)
    K_o[3:, :3] = SK.sum(axis=0)
    K_o[:3, 3:] = -(K @ S).sum(axis=0)
    K_o[3:, 3:] = -(SK @ S).sum(axis=0)
    return 0.5 * (K_o + K_o.T)


@dataclass
class _Contacts:
    stamp_ns: int
    received: float
    in_contact: tuple[bool, ...]
    positions: FloatArray
    rotations: tuple[FloatArray | None, ...]
    frame: str = 'base'  # 'base', 'tip' (poses in the tip links) or 'fingertips' (config)


@dataclass
class _Setpoint:
    """
    A finger's gains; read-only arrays (the outputs hand them out, and they are cached).

    A caller that wrote into a published output's stiffness changed what the core kept, and
    the next step published it unguarded (a negative gain).
    """

    stiffness: FloatArray
    joint_stiffness: FloatArray
    diagonal: FloatArray

    def __post_init__(self) -> None:
        """Make the arrays read-only."""
        self.stiffness.flags.writeable = False
        self.joint_stiffness.flags.writeable = False
        self.diagonal.flags.writeable = False


@dataclass
class _PlanGeometry:
    """The parts of a plan that only the configuration and the contacts change."""

    key: tuple
    limits: object
    jacobians: dict[str, FloatArray]
    directions: dict[str, FloatArray]
    notes: dict[str, tuple[int, str]]
    lower: FloatArray | None
    upper: FloatArray | None
    spring_names: dict[str, list[str]]
    maps: list['_StiffnessMap'] | None = None


@dataclass
class _StiffnessMap:
    """
    The linear maps from the springs of fingers of one joint count to K_f and K_theta.

    ``K_f = sum_a k_a d_a d_a^T`` (eq. 1) and ``K_theta = sum_a k_a (J^T d_a)(J^T d_a)^T
    + K_null`` (eq. 2, 3) for the translational springs a of each finger, as one map to the
    block diagonal ``[K_f, K_theta]`` (N = 3 + n), so a plan's gains are one matrix product
    for all these fingers at once.
    """

    fingers: list[str]
    index: FloatArray  # (F, m): positions of each finger's springs in the spring vector
    PQ: FloatArray  # (F, m, N * N): blockdiag(d_a d_a^T, (J^T d_a)(J^T d_a)^T), row-major
    K_null: FloatArray  # (F, N, N): K_null in the K_theta block, zeros elsewhere
    k_max: FloatArray  # (F, n): joint_stiffness_max
    notes: list[tuple[str, ...]]
    singular: list[bool]


def psd_by_eigh(S: FloatArray, scale: FloatArray) -> np.ndarray:
    """
    Make :func:`guard_gain`'s decision for a stack of exactly symmetric matrices, in place.

    One eigh for all: a matrix whose smallest eigenvalue is >= 0 is kept as it is, one whose
    smallest is down to ``-max(1e-6 * scale, PSD_FLOOR)`` (roundoff) becomes
    ``V max(w, 0) V^T``, symmetrized;
    any other (clearly not PSD, or NaN) is left as it is and rejected.

    :param S: shape (b, n, n), each exactly symmetric (guard_gain's symmetric part); changed.
    :param scale: each matrix's largest magnitude before symmetrizing, shape (b,).
    :return: accepted, shape (b,) bool.
    :raises numpy.linalg.LinAlgError: when the eigen-decomposition does not converge.
    """
    w, V = np.linalg.eigh(S)
    w_min = w[:, 0]
    accepted = w_min >= -np.maximum(1e-6 * scale, PSD_FLOOR)
    clip = accepted & (w_min < 0.0)
    if clip.any():  # roundoff below zero: V max(w, 0) V^T, symmetrized
        Vc = V[clip]
        C = (Vc * np.maximum(w[clip], 0.0)[:, None, :]) @ Vc.transpose(0, 2, 1)
        S[clip] = 0.5 * (C + C.transpose(0, 2, 1))
    return accepted


def guard_gains(field_names: Sequence[str], Ks: Sequence[FloatArray]
                ) -> list[tuple[FloatArray | None, str | None]]:
    """
    Return :func:`guard_gain` of each matrix, the common case with stacked LAPACK calls.

    Matrices of one shape that are finite, nonzero and symmetric to roundoff are checked
    together (:func:`psd_by_eigh`: one eigh for all, with the operations of
    :func:`guard_gain`); any other is passed to it, which gives the reason.

    :param field_names: named in the reasons, one per matrix.
    :param Ks: the matrices.
    :return: (safe matrix, None) or (None, reason) per matrix, in order.
    """
    out: list = [None] * len(Ks)
    by_shape: dict[tuple, list[int]] = {}
    for i, K in enumerate(Ks):
        shape = np.shape(K)
        if len(shape) == 2 and shape[0] == shape[1] and shape[0] > 0:
            by_shape.setdefault(shape, []).append(i)
        else:
            out[i] = guard_gain(field_names[i], K)
    for idx in by_shape.values():
        K = np.array([Ks[i] for i in idx], dtype=float)
        Kt = K.transpose(0, 2, 1)
        A = np.abs(K)
        with np.errstate(invalid='ignore', over='ignore'):
            common = np.isfinite(A.sum(axis=(1, 2)))
            scale = A.max(axis=(1, 2))
            common &= (scale > 0.0) & (np.abs(K - Kt).max(axis=(1, 2)) <= GUARD_RTOL * scale)
        S = 0.5 * (K + Kt)
        rows = np.flatnonzero(common)
        if rows.size:  # guard_gain's one eigh, stacked
            sub = S[rows]
            common[rows] = psd_by_eigh(sub, scale[rows])
            S[rows] = sub
        for row, i in enumerate(idx):
            out[i] = (S[row].copy(), None) if common[row] else guard_gain(field_names[i], Ks[i])
    return out


def _clearly_safe(setpoints: Sequence[_Setpoint]) -> list[_Setpoint] | None:
    """
    Return the setpoints made safe when all of them pass the guard together, else None.

    One stacked check: same joint count, all finite, the largest asymmetry within
    ``GUARD_RTOL`` of the smallest matrix scale, no negative diagonal gain. Then every block of
    the block diagonals [K_f, K_theta] clearly positive definite (one Cholesky,
    :func:`_certainly_positive`): :func:`guard_gain` and :func:`guard_diagonal` would return
    exactly these symmetrized matrices and gains. Otherwise (a singular block: a spring at 0)
    guard_gain's own decision, stacked as :func:`guard_gains` makes it (one eigh of the K_f
    blocks and one of the K_theta blocks; roundoff below zero clipped): the same matrices as
    guard_gains. None when a check fails or a matrix is rejected: the caller's guard_gains
    then gives the reasons.
    """
    if not setpoints:
        return []
    d0 = setpoints[0].diagonal
    n = d0.shape[0] if d0.ndim == 1 else -1
    if n < 1 or any(s.stiffness.shape != (3, 3) or s.joint_stiffness.shape != (n, n)
                    or s.diagonal.shape != (n,) for s in setpoints):
        return None
    M = np.zeros((len(setpoints), 3 + n, 3 + n))
    M[:, :3, :3] = [s.stiffness for s in setpoints]
    M[:, 3:, 3:] = [s.joint_stiffness for s in setpoints]
    d = np.array([s.diagonal for s in setpoints], dtype=float)
    A = np.abs(M)
    s_f, s_t = A[:, :3, :3].max(axis=(1, 2)), A[:, 3:, 3:].max(axis=(1, 2))
    s_all = np.concatenate((s_f, s_t))
    nonzero = s_all[s_all > 0.0]  # a zero matrix (every spring of a finger at 0) is its own
    scale = float(nonzero.min()) if nonzero.size else 0.0  # case: guard_gain returns zeros
    Mt = M.transpose(0, 2, 1)
    # NaN fails every comparison; every matrix zero (scale 0) is left to guard_gain
    if not (float(A.sum()) + float(np.abs(d).sum()) < math.inf and scale > 0.0
            and float(np.abs(M - Mt).max()) <= GUARD_RTOL * scale
            and float(d.min()) >= 0.0):
        return None
    # the blocks of B are guard_gain's symmetric parts, bit for bit
    safe = _safe_blocks(0.5 * (M + Mt), s_f, s_t, d)
    if safe is None:
        return None
    K_f, K_t, d = safe
    return [_Setpoint(K_f[i], K_t[i], d[i]) for i in range(len(setpoints))]


def _safe_blocks(B: FloatArray, s_f: FloatArray, s_t: FloatArray, d: FloatArray, *,
                 certify: bool = True) -> tuple[FloatArray, FloatArray, FloatArray] | None:
    """
    Return the guard's (K_f, K_theta, d) stacks of block diagonals B = [K_f, K_theta], or None.

    B (F, 3 + n, 3 + n): exactly symmetric and finite (guard_gain's symmetric parts); s_f and
    s_t: each block's largest magnitude, shape (F,); d (F, n) finite and >= 0. Every block
    clearly positive definite (one Cholesky, :func:`_certainly_positive`): guard_gain returns
    each block as it is. Otherwise (a block singular or close to it: a spring at 0) its eigh
    decides, stacked (:func:`psd_by_eigh`: one for the K_f blocks, one for the K_theta
    blocks; roundoff below zero clipped). Zero blocks are guard_gain's zeros (+0.0), the
    diagonals guard_diagonal's ``max(d, 0)``. None when a block is rejected. Certified: views
    of B's blocks (B is not changed); otherwise new arrays. ``certify`` False: the eigh
    decides without the Cholesky being tried (a certificate only skips the eigh where it
    would keep every block as it is, so both give the same).
    """
    if certify and _certainly_positive(B, s_f, s_t):  # no zero block either
        return B[:, :3, :3], B[:, 3:, 3:], np.maximum(d, 0.0)
    K_f, K_t = B[:, :3, :3].copy(), B[:, 3:, 3:].copy()
    if not s_f.all():
        K_f[s_f == 0.0] = 0.0  # guard_gain's zeros (no -0.0)
    if not s_t.all():
        K_t[s_t == 0.0] = 0.0
    try:
        if not (psd_by_eigh(K_f, s_f).all() and psd_by_eigh(K_t, s_t).all()):
            return None  # rejected (or NaN): guard_gains names it
    except np.linalg.LinAlgError:
        return None
    return K_f, K_t, np.maximum(d, 0.0)


def _certified_blocks(B: FloatArray, d: FloatArray, *, certify: bool = True
                      ) -> tuple[FloatArray, FloatArray, FloatArray] | None:
    """
    Return the stacked setpoints made safe when all of them pass the guard together, else None.

    The planner's own gains (:meth:`PlannerCore._mapped_gains`): the block diagonals
    ``B = [K_f, K_theta]`` (F, 3 + n, 3 + n), exactly symmetric, and the diagonals d (F, n).
    When all are finite and d >= 0, :func:`_safe_blocks` gives what guard_gain and
    guard_diagonal would (one Cholesky when every block is clearly positive definite). None
    when a value is not finite, a gain is negative or a matrix is rejected: the caller's
    :meth:`PlannerCore._guard_all` then gives the reasons. The inputs are not changed.
    ``certify`` False skips the Cholesky (a caller that knows a block is singular): the same
    results, by the eigh alone.
    """
    if B.ndim != 3 or B.shape[1] <= 3 or d.shape != (B.shape[0], B.shape[1] - 3):
        return None  # no joints (or misshaped): the guard decides
    with np.errstate(over='ignore', invalid='ignore'):  # inf - inf: NaN, not finite either
        if not (math.isfinite(float(B.sum()) + float(d.sum())) and bool((d >= 0.0).all())):
            return None
    A = np.abs(B)
    return _safe_blocks(B, A[:, :3, :3].max(axis=(1, 2)), A[:, 3:, 3:].max(axis=(1, 2)), d,
                        certify=certify)


#: Margin of the Cholesky certificate of :func:`_certainly_positive`, relative to each block's
#: largest magnitude.
PD_MARGIN = 1e-9


def _certainly_positive(B: FloatArray, s_f: FloatArray, s_t: FloatArray) -> bool:
    """
    Return True when every block of the block diagonals B = [K_f, K_theta] is clearly PD.

    A Cholesky factor of ``B - PD_MARGIN * s * I`` (s = each block's largest magnitude before
    symmetrizing: ``s_f`` of the K_f blocks, ``s_t`` of the K_theta blocks, shape (F,))
    proves ``lambda_min(B) >= PD_MARGIN * s`` up to the factorization's backward error (about
    n eps s), so the eigenvalues :func:`guard_gain` computes cannot fall below zero either.
    False (a singular block: a spring at 0) leaves the decision to guard_gain's eigh,
    stacked by :func:`_safe_blocks`.
    """
    F, N = B.shape[:2]
    C = B.copy()
    diag = C.reshape(F, N * N)[:, ::N + 1]  # a view of each matrix's diagonal
    diag[:, :3] -= PD_MARGIN * s_f[:, None]
    diag[:, 3:] -= PD_MARGIN * s_t[:, None]
    # a pivot is its diagonal entry less squares (>= 0): one diagonal entry <= 0 (a zero
    # block: a finger with every spring at 0) fails the factorization, which is not tried
    if not (diag > 0.0).all():
        return False
    try:
        L = np.linalg.cholesky(C)
    except np.linalg.LinAlgError:
        return False
    # OpenBLAS's factorization fails a pivot only when it is <= 0: a NaN pivot (inf - inf
    # inside the factorization of a matrix near the float limit, which may be indefinite)
    # goes through, and its factor is not finite
    return math.isfinite(float(np.add.reduce(L, axis=None)))


def guard_diagonals(field_names: Sequence[str], ds: Sequence[FloatArray]
                    ) -> list[tuple[FloatArray | None, str | None]]:
    """Return :func:`guard_diagonal` of each gain vector (finite gains >= 0 directly)."""
    out = []
    for name, d in zip(field_names, ds):
        d = np.asarray(d, dtype=float).reshape(-1)
        if all(0.0 <= v <= _FLOAT_MAX for v in d.tolist()):  # False for NaN
            out.append((np.maximum(d, 0.0), None))
        else:
            out.append(guard_diagonal(name, d))
    return out


def _beyond_limits(sp: _Setpoint, finger: str, limits) -> bool:
    """
    Return True when a setpoint exceeds the gain limits (to 1e-9 of them).

    ``limits.<finger>.joint_stiffness_max`` bounds the diagonal and K_theta's diagonal,
    ``limits.fingertip_stiffness_max`` K_f's largest eigenvalue.
    """
    tol = 1.0 + 1e-9
    k_max = np.asarray(limits.joint_stiffness_max.get(finger, np.inf), dtype=float)
    with np.errstate(invalid='ignore'):
        joint = (np.any(np.asarray(sp.diagonal) > k_max * tol)
                 or np.any(np.diag(sp.joint_stiffness) > k_max * tol))
    return bool(joint) or float(np.linalg.eigvalsh(sp.stiffness)[-1]) > (
        float(limits.fingertip_stiffness_max) * tol)


def _same_bounds(a, b) -> bool:
    """Return whether two limits objects have the bounds of :func:`_beyond_limits` alike."""
    try:
        ka, kb = a.joint_stiffness_max, b.joint_stiffness_max
        return (float(a.fingertip_stiffness_max) == float(b.fingertip_stiffness_max)
                and ka.keys() == kb.keys()
                and all(np.array_equal(np.asarray(ka[f], dtype=float),
                                       np.asarray(kb[f], dtype=float)) for f in ka))
    except (AttributeError, TypeError, ValueError):
        return False


def _scaled_within_limits(sp: _Setpoint, finger: str, limits) -> _Setpoint:
    """
    Return a setpoint scaled down to within the gain limits: every gain by one factor <= 1.

    The largest factor that brings the diagonal, K_theta's diagonal and K_f's largest
    eigenvalue within :func:`_beyond_limits`'s bounds. One factor for all keeps the gains
    symmetric PSD and consistent with each other, and no gain goes up: a setpoint above limits
    lowered at run time drops to this at once, and then ramps to its target.
    """
    k_max = np.asarray(limits.joint_stiffness_max.get(finger, np.inf), dtype=float)
    factor = 1.0
    with np.errstate(divide='ignore', invalid='ignore'):
        for v in (np.asarray(sp.diagonal, dtype=float), np.diag(sp.joint_stiffness)):
            cap = np.broadcast_to(k_max, v.shape)
            over = v > cap
            if over.any():
                factor = min(factor, float(np.min(cap[over] / v[over])))
        top = float(np.linalg.eigvalsh(sp.stiffness)[-1])
        cap = float(limits.fingertip_stiffness_max)
        if top > cap:
            factor = min(factor, cap / top)
    if not factor < 1.0:
        return sp
    return _Setpoint(sp.stiffness * factor, sp.joint_stiffness * factor, sp.diagonal * factor)


class PlannerCore:
    """
    The planner node without ROS: latest-only inputs, planning, staleness, rate limits.

    Feed decoded messages to the ``on_*`` methods (each returns True when the message was
    accepted, False when it was rejected; the reason goes to the diagnostics), then call
    :meth:`step` to get what to publish. Nothing is queued: each input keeps only its
    latest value.

    Example::

        core = PlannerCore(config, hand, gains)
        core.on_joint_states(names, positions, stamp_ns=t, now=now)
        core.on_contacts(positions, quaternions, frame_id='palm_link', stamp_ns=t, now=now)
        core.on_desired(values, stamp_ns=t, now=now)
        out = core.step(now)          # StepOutput or None
        statuses = core.diagnostics(now)
    """

    def __init__(self, config: CoreConfig, hand: HandKinematics, gains: GainModel) -> None:
        """
        Create the core.

        :param config: the parameters.
        :param hand: the hand model (queried after each joint-state update).
        :param gains: the joint-gain model.
        """
        self._hand = hand
        self._gains = gains
        self._config = config
        self.configure(config)
        self._contacts: _Contacts | None = None
        self._desired: FloatArray | None = None
        self._desired_stamp = 0
        self._desired_received: float | None = None
        self._weights: FloatArray | None = None
        self._center = config.default_center
        self._joint_positions: dict[str, float] = {}
        self._joint_received: dict[str, float] = {}
        self._joints_since: float | None = None  # the first joint states' receive time
        #: input -> the latest warning of a publisher whose QoS it cannot take (kept)
        self._link_warnings: dict[str, str] = {}
        self._joint_index: dict[tuple, tuple] = {}
        self._stray_joint_names: tuple[str, ...] = ()
        self._joints_dirty = True  # the kinematics are behind the joint positions
        # the joints moved since the last plan (timer mode replans then): not cleared by an
        # update of the kinematics for something else (the markers' tip positions)
        self._joints_moved = True
        self._dirty = False
        self._input_errors: dict[str, str] = {}
        self._input_warnings: dict[str, str] = {}
        #: topic (or, for joint states, ('joint_states', names)) -> (latest stamp, the stamp
        #: and receive time the progression is measured from), ns, ns, s
        self._stamps: dict[str | tuple, tuple[int, int, float]] = {}
        self._grasp: Grasp | None = None
        self._grasp_key: tuple | None = None
        self._analysis = None
        self._result: PlanResult | None = None
        self._targets: dict[str, _Setpoint] = {}
        self._published: dict[str, _Setpoint] = {}
        self._last_output_time: float | None = None
        # the latest step's time: the rate limits move a setpoint by rate x the time since
        # the step before, not since the last output (a pause is not banked for one jump)
        self._step_time: float | None = None
        self._limits_seen = getattr(gains, 'limits', None)  # see _beyond_new_limits
        self._last_stamp = 0
        self._finger_notes: dict[str, tuple[int, str]] = {}
        # the planner's (level, message); None after an infeasible plan, whose message names
        # its culprits and is written when first read (_note)
        self._planner_note: tuple[int, str] | None = (OK, 'waiting for inputs')
        # that plan's culprits, their key (by element and kind of reason, whatever their
        # ranking) and its message once written
        self._infeasible: tuple[tuple, tuple, str | None] | None = None
        self._singular_fingers: tuple[str, ...] = ()  # of the latest plan
        self._achieved_map: tuple | None = None  # (points, centre) key, object_stiffness_map
        self._last_achieved = np.zeros((6, 6))  # the last finite K_o of _achieved
        self._guard_errors: dict[str, str] = {}
        self._jacobians: dict[str, FloatArray] = {}
        self._jac_cache: dict[str, tuple] = {}
        self._geometry: _PlanGeometry | None = None
        self._kin_version = 0
        self._stale: tuple[str, ...] = ()
        self.plan_count = 0
        self.infeasible_count = 0  # published plans whose target was not met
        self.rejected_count = 0
        self._init_kinematic_contacts()

    # --- configuration --------------------------------------------------------------------

    def configure(self, config: CoreConfig) -> None:
        """
        Apply new parameters (run-time changes: weights, bounds, limits, rates, timeouts).

        The fingers, joints and base frame must not change (they are read-only parameters).

        :param config: the parameters.
        """
        old = getattr(self, '_config', None)
        if old is not None and (old.fingers != config.fingers
                                or old.base_frame != config.base_frame):
            raise InputError('config', 'fingers and base frame are read-only')
        self._config = config
        self._config_version = getattr(self, '_config_version', 0) + 1
        self._free_cache = None
        if hasattr(self, '_dirty'):
            self._dirty = True
            self._grasp_key = None
            self._configure_kinematic_contacts()

    @property
    def _free(self) -> dict[str, '_Setpoint']:
        """
        Return the free-space setpoint of every finger, within the gain limits in force.

        ``gains.free_space_joint_stiffness`` on every joint and ``planner.free_space_stiffness``
        isotropic, each clipped to the finger's ``limits.<finger>.joint_stiffness_max`` and to
        ``limits.fingertip_stiffness_max`` (the limits bound every gain published, these too);
        the same objects while the parameters and the limits are.
        """
        limits = getattr(self._gains, 'limits', None)
        cached = self._free_cache
        if cached is not None and cached[0] == self._config_version and cached[1] is limits:
            return cached[2]
        cfg = self._config
        free = {}
        k_tip = float(cfg.free_space_stiffness)
        if limits is not None:
            k_tip = min(k_tip, float(limits.fingertip_stiffness_max))
        for f in cfg.fingers:
            n = len(cfg.joints[f])
            k_j = np.full(n, float(cfg.free_space_joint_stiffness))
            k_max = None if limits is None else limits.joint_stiffness_max.get(f)
            if k_max is not None and np.shape(k_max) == (n,):
                k_j = np.fmin(k_j, np.asarray(k_max, dtype=float))  # a NaN limit: no clip
            free[f] = _Setpoint(np.eye(3) * k_tip, np.diag(k_j), k_j)
        self._free_cache = (self._config_version, limits, free)
        return free

    @property
    def config(self) -> CoreConfig:
        """Return the parameters in use."""
        return self._config

    @property
    def last_result(self) -> PlanResult | None:
        """Return the latest plan (None before the first)."""
        return self._result

    @property
    def plan_pending(self) -> bool:
        """Return True when an input changed since the last plan."""
        return self._dirty

    # --- inputs ---------------------------------------------------------------------------

    def _reject(self, topic: str, exc: Exception) -> bool:
        self._input_errors[topic] = f'rejected {topic} message: {exc}'
        self.rejected_count += 1
        return False

    def reject_message(self, topic: str, exc: Exception) -> bool:
        """
        Record a message that could not even be decoded (ERROR diagnostic until a good one).

        :param topic: the input's name.
        :param exc: the reason.
        :return: False.
        """
        return self._reject(topic, exc)

    def _accept(self, topic: str) -> None:
        self._input_errors.pop(topic, None)
        self._input_warnings.pop(topic, None)

    def on_link_warning(self, topic: str, warning: str) -> None:
        """
        Note a problem of an input's connection (a publisher whose QoS does not match), WARN.

        Kept in the status until a message of that input is accepted (a publisher that does
        match then works). A wait for finger joints that never come names it again: with
        several publishers on one topic (a driver per finger), the others' messages clear it
        while the mismatched one's joints still never arrive.

        :param topic: the input's name (``joint_states``).
        :param warning: the sentence, naming the input.
        """
        self._input_warnings[topic] = warning
        self._link_warnings[topic] = warning

    def _check_stamp(self, topic: str, stamp_ns: int, now: float, key=None) -> str | None:
        """
        Return a WARN for a stamp older than the previous one, or running ahead of the clock.

        The message is still used (latest received wins). Stamps and receive times may come
        from different clocks, so only their progressions are compared: a stamp that
        advanced more than 1 s beyond the receive time is flagged. Stamp 0 (unset) is not
        checked. The progression is measured from the latest stamp in order: after a message
        out of order, the next one's is the sender's clock going on, not a jump ahead.
        ``key``: whose stamps are compared (default the topic; joint states: per name list,
        as several publishers may split the joints, each with its own clock).
        """
        stamp_ns = int(stamp_ns)
        prev = self._stamps.get(topic if key is None else key)
        if stamp_ns <= 0:
            return None
        if prev is not None and stamp_ns < prev[0]:
            return (f'{topic}.header.stamp {stamp_ns * 1e-9:.9f} s is older than the previous '
                    f'message ({prev[0] * 1e-9:.9f} s): out of order')
        warning = None
        if prev is not None:
            ahead = (stamp_ns - prev[1]) * 1e-9 - (now - prev[2])
            if ahead > 1.0:
                warning = (f'{topic}.header.stamp ran {ahead:.3g} s ahead of the receive '
                           'clock (stamp from the future?)')
        return warning

    def _note_stamp(self, topic: str, stamp_ns: int, now: float, warning: str | None,
                    key=None) -> None:
        stamp_ns = int(stamp_ns)
        if stamp_ns > 0:
            key = topic if key is None else key
            prev = self._stamps.get(key)
            if prev is not None and stamp_ns < prev[0]:  # out of order: the reference stays
                self._stamps[key] = (stamp_ns, prev[1], prev[2])
            else:
                if prev is None and len(self._stamps) > 80:  # name lists without end
                    for k in [k for k in self._stamps if isinstance(k, tuple)]:
                        del self._stamps[k]
                self._stamps[key] = (stamp_ns, stamp_ns, float(now))
        if warning:
            self._input_warnings[topic] = warning

    def on_contacts(self, positions: FloatArray, quaternions: FloatArray, *, frame_id: str,
                    stamp_ns: int, now: float) -> bool:
        """
        Take a contacts message (geometry_msgs/PoseArray decoded).

        :param positions: contact points, shape (n_fingers, 3), base frame, m; a row with a
            NaN marks a finger out of contact.
        :param quaternions: contact frames (z = inward normal), shape (n_fingers, 4), (x, y,
            z, w), base frame.
        :param frame_id: ``header.frame_id``; must be the base frame. With ``contacts.frame``
            ``tip`` it must be empty and row i of positions and quaternions is in finger i's
            tip-link frame; with ``contacts.source`` ``fingertips`` every message is rejected.
        :param stamp_ns: ``header.stamp``, ns.
        :param now: receive time, s.
        :return: True if accepted.
        """
        try:
            self._check_contacts_frame(frame_id)
            P = _rows('contacts.poses.position', positions, 3)
            Q = _rows('contacts.poses.orientation', quaternions, 4)
            n = len(self._config.fingers)
            if P.shape[0] != n or Q.shape[0] != n:
                raise ShapeError('contacts.poses', f'{n} poses (one per finger: '
                                 f'{", ".join(self._config.fingers)})', f'{P.shape[0]} poses')
            stamp_warning = self._check_stamp('contacts', stamp_ns, now)
            in_contact, rotations = (_contact_rotations(P, Q)
                                     or _checked_contact_rotations(self._config.fingers, P, Q))
        except CompliancePlannerError as exc:
            return self._reject('contacts', exc)
        self._accept('contacts')
        self._note_stamp('contacts', stamp_ns, now, stamp_warning)
        self._contacts = _Contacts(int(stamp_ns), float(now), tuple(in_contact), P.copy(),
                                   tuple(rotations), self._config.contact_frame)
        self._last_stamp = int(stamp_ns)
        self._dirty = True
        return True

    def on_desired(self, values: FloatArray, *, stamp_ns: int, now: float) -> bool:
        """
        Take a desired stiffness (std_msgs/Float64MultiArray data).

        :param values: 36 values (6x6 row-major) or 21 (upper triangle), compliance frame,
            order (x, y, z, rx, ry, rz); N/m, N/rad, N*m/rad.
        :param stamp_ns: the stamp to give the outputs (the message has no header: the
            receive time), ns.
        :param now: receive time, s.
        :return: True if accepted.
        """
        try:
            K = parse_stiffness_values('desired_stiffness.data', values)
        except CompliancePlannerError as exc:
            return self._reject('desired_stiffness', exc)
        self._accept('desired_stiffness')
        K.flags.writeable = False  # the outputs hand it out (desired_stiffness)
        self._desired = K
        self._desired_stamp = int(stamp_ns)
        self._desired_received = float(now)
        self._last_stamp = int(stamp_ns)
        self._dirty = True
        return True

    def on_weights(self, values: FloatArray, *, stamp_ns: int, now: float) -> bool:
        """
        Take element weights (std_msgs/Float64MultiArray data, same layouts as the stiffness).

        :param values: 36 or 21 values, >= 0, 0 = don't care.
        :param stamp_ns: stamp for the outputs, ns.
        :param now: receive time, s.
        :return: True if accepted.
        """
        try:
            W = parse_stiffness_values('desired_stiffness_weights.data', values)
            if np.any(W < 0):
                i = int(np.argmin(W.reshape(-1)))
                raise InputError(f'desired_stiffness_weights.data[{i}]',
                                 f'weights must be >= 0, got {W.reshape(-1)[i]:.6g}')
        except CompliancePlannerError as exc:
            return self._reject('desired_stiffness_weights', exc)
        self._accept('desired_stiffness_weights')
        self._weights = W
        self._last_stamp = int(stamp_ns)
        self._dirty = True
        return True

    def on_compliance_frame(self, position: FloatArray, quaternion: FloatArray, *,
                            frame_id: str, stamp_ns: int, now: float) -> bool:
        """
        Take the compliance frame (geometry_msgs/PoseStamped decoded).

        :param position: centre, base frame, shape (3,), m.
        :param quaternion: orientation (x, y, z, w), base frame.
        :param frame_id: ``header.frame_id``; must be the base frame.
        :param stamp_ns: ``header.stamp``, ns.
        :param now: receive time, s.
        :return: True if accepted.
        """
        try:
            if frame_id != self._config.base_frame:
                raise InputError('compliance_frame.header.frame_id',
                                 f'unknown frame {frame_id!r}; expected '
                                 f'{self._config.base_frame!r} (no tf look-ups)')
            p = _rows('compliance_frame.pose.position', position, 3).reshape(-1)
            if p.size != 3:
                raise ShapeError('compliance_frame.pose.position', '3 values', f'{p.size}')
            if not np.all(np.isfinite(p)):
                raise InputError('compliance_frame.pose.position', 'non-finite value')
            if np.max(np.abs(p)) > COMPLIANCE_CENTRE_MAX_M:
                # (as planner.compliance_frame.position: a centre 1e155 m away overflowed the
                # grasp map, and the plan's error blamed the contacts)
                raise InputError('compliance_frame.pose.position',
                                 f'{np.max(np.abs(p)):g} m from the base frame in some axis, '
                                 f'beyond {COMPLIANCE_CENTRE_MAX_M:g} m')
            R = rotation_from_quaternion('compliance_frame.pose.orientation', quaternion)
            stamp_warning = self._check_stamp('compliance_frame', stamp_ns, now)
        except CompliancePlannerError as exc:
            return self._reject('compliance_frame', exc)
        self._accept('compliance_frame')
        self._note_stamp('compliance_frame', stamp_ns, now, stamp_warning)
        self._center = Pose(p.copy(), R)
        self._center_given = True
        self._last_stamp = int(stamp_ns)
        self._dirty = True
        return True

    def on_joint_states(self, names: Sequence[str], positions: FloatArray, *, stamp_ns: int,
                        now: float) -> bool:
        """
        Take joint positions by name (sensor_msgs/JointState, possibly partial).

        Names that are not finger joints are ignored; a message with none of them is a WARN
        until the hand's joint states have come, then it is taken without a word (a topic the
        hand shares with an arm). Does not plan by itself: the Jacobians
        are refreshed at the next plan. A message without positions (velocities or efforts
        only, which JointState allows) is taken and changes nothing: it does not refresh the
        joints' receive times either.

        :param names: joint names.
        :param positions: same length (or empty), rad (m for prismatic joints).
        :param stamp_ns: ``header.stamp``, ns.
        :param now: receive time, s.
        :return: True if accepted.
        """
        try:
            pos = np.asarray(positions, dtype=float).reshape(-1)
            if not pos.size:
                return True  # no configuration in it (velocities or efforts only)
            if pos.size != len(names):
                raise ShapeError('joint_states.position', f'{len(names)} values (one per '
                                 'name)', f'{pos.size} values')
            names = tuple(names)
            index = self._joint_index.get(names)
            if index is None:  # the finger joints among these names, once per name list
                known = self._known_joints
                index = tuple((i, name) for i, name in enumerate(names) if name in known)
                if len(self._joint_index) > 64:
                    self._joint_index.clear()
                self._joint_index[names] = index
                # names that are no joint of the hand, for the waiting reason's hint (a
                # trailing space, a prefix): the latest name list that had any
                stray = tuple(n for n in names if n not in known)[:16]
                if stray:
                    self._stray_joint_names = stray
            if not index and names and self._joints_since is not None:
                # another device's joints on a shared topic (an arm's driver) while the
                # hand's come: nothing of the hand in it, and nothing to say (a WARN per
                # message flipped the status at the input rate)
                return True
            values = pos.tolist()
            # every value finite when their sum is (NaN or inf make it NaN or inf); else (or
            # when a large sum overflows) the finger joints' values are checked one by one
            finite = math.isfinite(sum(values))
            update = {}
            for i, name in index:
                v = values[i]
                if not (finite or math.isfinite(v)):
                    raise InputError(f'joint_states.position[{i}] ({name})',
                                     f'non-finite value {v}')
                update[name] = v
            stamp_key = ('joint_states', names)
            stamp_warning = self._check_stamp('joint_states', stamp_ns, now, stamp_key)
        except CompliancePlannerError as exc:
            return self._reject('joint_states', exc)
        self._accept('joint_states')
        self._note_stamp('joint_states', stamp_ns, now, stamp_warning, stamp_key)
        if len(update) < len(index):  # a finger joint named twice: its last value is taken
            listed = [name for _, name in index]
            twice = next(n for k, n in enumerate(listed) if n in listed[:k])
            self._input_warnings['joint_states'] = (
                f'joint_states.name names {twice!r} more than once: its last position is used')
        if names and not update:
            unknown = ', '.join(list(names)[:5]) + (' ...' if len(names) > 5 else '')
            self._input_warnings['joint_states'] = (
                f'joint_states names no finger joint (ignored): {unknown}')
        old = self._joint_positions
        # (the values are finite: a float equals itself, and 0.0 and -0.0 are the same)
        if not update.items() <= old.items():
            self._joints_dirty = True  # unchanged positions keep the Jacobians
            self._joints_moved = True  # timer mode: replan (kept apart from the kinematics)
            self._note_kinematic_change(stamp_ns, now)
        old.update(update)
        self._joint_received.update(dict.fromkeys(update, float(now)))
        if self._joints_since is None and update:  # (one with no hand joint: its own WARN)
            self._joints_since = float(now)
        return True

    @property
    def _known_joints(self) -> frozenset[str]:
        known = getattr(self, '_known_joint_set', None)
        if known is None:
            known = frozenset(j for f in self._config.fingers for j in self._config.joints[f])
            self._known_joint_set = known
        return known

    # --- staleness ------------------------------------------------------------------------

    def clock_started(self, now: float) -> None:
        """
        Take the inputs received at node time 0 as received now: the clock has just started.

        A node on a simulated clock (``use_sim_time``) reads 0 until the first ``/clock``; it
        keeps the inputs that came meanwhile and plans them once the clock runs. Their receive
        time 0 would make them stale at once (``now - 0`` beyond ``timeouts.input``) and the
        fingers would get free-space gains: they count from now instead, as just received.

        :param now: the first node time, s.
        """
        now = float(now)
        for name in ('_contacts', '_derived_contacts'):
            c = getattr(self, name, None)
            if c is not None and c.received == 0.0:
                setattr(self, name, dataclasses.replace(c, received=now))
        if self._desired_received == 0.0:
            self._desired_received = now
        for name, t in self._joint_received.items():
            if t == 0.0:
                self._joint_received[name] = now
        if self._joints_since == 0.0:
            self._joints_since = now
        for key, (stamp, ref, received) in list(self._stamps.items()):
            if received == 0.0:
                self._stamps[key] = (stamp, ref, now)

    def stale_inputs(self, now: float) -> tuple[str, ...]:
        """
        Return the watched inputs older than the timeout (an input never received is not stale).

        :param now: s.
        """
        timeout = self._config.input_timeout
        if timeout <= 0.0:
            return ()
        out = []
        watched = self._config.watched_inputs

        def stale(received: float) -> bool:
            # received more than a timeout in the future: the clock went back (a sim-time
            # reset, a bag played again), so the input's age is unknown: stale as well
            return abs(now - received) > timeout

        if 'contacts' in watched and self._contacts is not None and (
                self._contacts.frame != 'fingertips'):
            if stale(self._contacts.received):
                out.append('contacts')
        if 'desired_stiffness' in watched and self._desired_received is not None:
            if stale(self._desired_received):
                out.append('desired_stiffness')
        if 'joint_states' in watched and self._joint_received:
            needed = self._needed_joints()
            times = [self._joint_received[j] for j in needed if j in self._joint_received]
            if times and (now - min(times) > timeout or max(times) - now > timeout):
                out.append('joint_states')
        return tuple(out)

    def _stale_phrase(self, stale: Sequence[str], now: float) -> str:
        """
        Return which stale inputs are old and which came in the node clock's future.

        An input received more than the timeout after ``now`` means the clock went back (a
        sim-time reset, a bag played again): its age is unknown, so it is not "older than".
        """
        timeout = self._config.input_timeout
        received = {'contacts': getattr(self._contacts, 'received', None),
                    'desired_stiffness': self._desired_received,
                    'joint_states': max((self._joint_received[j] for j in self._needed_joints()
                                         if j in self._joint_received), default=None)}
        ahead = [t for t in stale
                 if received.get(t) is not None and received[t] - now > timeout]
        old = [t for t in stale if t not in ahead]
        parts = [f'{", ".join(old)} older than {timeout:g} s'] if old else []
        if ahead:
            parts.append(f'{", ".join(ahead)} received more than {timeout:g} s in the node '
                         "clock's future (the clock went back: their age is unknown)")
        return '; '.join(parts)

    def _stale_joints_detail(self, now: float) -> str:
        """
        Return which joints' positions are old when joint_states still brings the others.

        A driver that drops a finger's joints makes joint_states stale for the plan while its
        messages keep arriving: say which joints (and fingers) are missing, not only the topic.
        """
        timeout = self._config.input_timeout
        got = self._joint_received
        needed = [j for j in self._needed_joints() if j in got]
        old = [j for j in needed if abs(now - got[j]) > timeout]
        if not old or len(old) == len(needed):
            return ''
        fingers = [f for f in self._config.fingers
                   if any(j in old for j in self._config.joints[f])]
        return (f' (no position of {", ".join(old)} ({", ".join(fingers)}) for '
                f'{timeout:g} s, while the other joints arrive)')

    def _needed_joints(self) -> list[str]:
        if self._contacts is None:
            fingers = self._config.fingers
        else:
            fingers = [f for f, c in zip(self._config.fingers, self._contacts.in_contact) if c]
        return [j for f in fingers for j in self._config.joints[f]]

    # --- planning -------------------------------------------------------------------------

    def _ready(self) -> str | None:
        """Return why no plan can be made yet, or None."""
        if self._desired is None:
            return 'waiting for desired_stiffness'
        if self._contacts is None:
            return 'waiting for contacts'
        missing = [j for j in self._needed_joints() if j not in self._joint_positions]
        if missing:
            hints = []
            for j in missing if self._stray_joint_names else ():
                close = closest_name(j, self._stray_joint_names)
                if close:
                    hints.append(f'{close!r} for {j!r}?')
            return (_WAITING_FOR_JOINTS + ', '.join(missing)
                    + (' (joint_states has names that are no joint of the hand: '
                       + ' '.join(hints) + ')' if hints else ''))
        return None

    def _waiting_note(self, why: str, now: float) -> tuple[int, str]:
        """
        Return the planner's note while it waits: OK, or WARN for joints that never come.

        Joint states of the hand that have come for longer than :data:`JOINTS_MISSING_S` (or
        ``timeouts.input``, if longer) without a finger joint are not a start-up's wait (the
        drivers of several fingers coming up one after the other): a name the hand's driver
        does not publish (a typo, a mimic joint), or a driver that is not running.
        """
        if not why.startswith(_WAITING_FOR_JOINTS) or self._joints_since is None:
            return OK, why
        timeout = max(self._config.input_timeout, JOINTS_MISSING_S)
        if not now - self._joints_since > timeout:  # (a clock that went back: still waiting)
            return OK, why
        link = self._link_warnings.get('joint_states')
        guess = ('names the driver does not publish? a mimic joint?' if link is None else
                 f'earlier, {link}: is theirs that publisher?')
        return WARN, (f'{why}: joint_states have come for longer than {timeout:g} s without '
                      f'them ({guess})')

    def _update_kinematics(self) -> None:
        if not self._joints_dirty:
            return
        q = self._hand.configuration(self._joint_positions, require_fingers=False,
                                     ignore_unknown=True)
        check = getattr(self._hand, 'joint_limit_violations', None)
        problems = check(q) if check is not None else []
        if problems:  # planned all the same: the kinematics at q are defined
            more = len(problems) - 3
            self._input_warnings['joint_positions'] = 'joint_states: ' + '; '.join(
                problems[:3]) + (f'; and {more} more joints outside their range' if more > 0
                                 else '')
        else:
            self._input_warnings.pop('joint_positions', None)
        self._hand.update(q)
        self._kin_version += 1
        self._joints_dirty = False
        self._jacobians = {}

    def _plan_geometry(self, contacts: _Contacts) -> '_PlanGeometry':
        """
        Return what a plan needs that does not depend on the desired stiffness or weights.

        Jacobians, spring bounds and their notes, spring directions and the grasp: kept while
        the hand configuration, the contacts, the compliance frame, the parameters and the
        gain limits are the same objects or values (``_kin_version`` counts configurations).
        """
        cfg = self._config
        key = (self._kin_version, self._config_version, contacts.positions.tobytes(),
               contacts.in_contact,
               self._center.position.tobytes(), self._center.rotation.tobytes(),
               tuple(r.tobytes() for r in contacts.rotations if r is not None))
        # HandGains.set_limits makes a new limits object; a gain model without one may change
        # its bounds at any time, so its geometry is computed for every plan
        limits = getattr(self._gains, 'limits', None)
        geo = self._geometry
        if geo is not None and limits is not None and geo.key == key and geo.limits is limits:
            return geo
        axes = spring_axes('spatial', cfg.contact_model)
        notes: dict[str, tuple[int, str]] = {}
        jac: dict[str, FloatArray] = {}
        directions: dict[str, FloatArray] = {}
        uppers = []
        lowers = []
        grasp_contacts = []
        for i, f in enumerate(cfg.fingers):
            if not contacts.in_contact[i]:
                notes[f] = (OK, 'out of contact: free-space gains')
                continue
            p = contacts.positions[i]
            cached = self._jac_cache.get(f)
            if cached is not None and cached[0] == self._kin_version and np.array_equal(
                    cached[1], p):
                J = cached[2]
            else:
                J = self._hand.contact_jacobian(f, p)
                self._jac_cache[f] = (self._kin_version, p.copy(), J)
            jac[f] = J
        active = [(i, f) for i, f in enumerate(cfg.fingers) if f in jac]
        far = self._contacts_off_fingers(contacts, active)
        prepare = getattr(self._gains, 'prepare', None)  # all fingers at once, if it can
        if prepare is not None:
            prepare([(f, jac[f], contacts.rotations[i]) for i, f in active])
        cols = [_AXIS_INDEX[a] for a in axes if a != 'tz']
        bounds = []
        for i, f in active:
            R = contacts.rotations[i]
            directions[f] = R[:, cols]  # spring_directions(R, axes), R checked on arrival
            bounds.append(np.asarray(self._gains.spring_upper_bounds(f, jac[f], R),
                                     dtype=float).reshape(-1))
            grasp_contacts.append(Contact(f, Pose(contacts.positions[i], R), cfg.contact_model))
        if bounds:
            for (_, f), b in zip(active, bounds):  # one contact model: as many for every finger
                if b.size != bounds[0].size:
                    raise ShapeError(f'spring upper bounds of {f}', f'{bounds[0].size} values '
                                     f'(as {active[0][1]})', f'{b.size} values')
            H = np.array(bounds)  # every finger at once
            H = np.clip(np.where(np.isnan(H), 0.0, H), 0.0, cfg.spring_max)
            uppers, lowers = list(H), list(np.minimum(H, cfg.spring_min))
            capped = (H < cfg.spring_min).any(axis=1).tolist()
            for (_, f), hi, cap in zip(active, uppers, capped):
                if cap:
                    notes[f] = (WARN, 'joint limits cap springs below planner.spring_min: '
                                + ', '.join(f'{f}.{a} <= {v:.6g} N/m'
                                            for a, v in zip(axes, hi) if v < cfg.spring_min))
        for f, text in far.items():  # planned all the same: said first
            notes[f] = (WARN, text if f not in notes else f'{text}; {notes[f][1]}')
        grasp_key = key[2:]
        if grasp_contacts and grasp_key != self._grasp_key:
            self._grasp = Grasp('spatial', self._center, tuple(grasp_contacts))
            self._analysis = analyze_grasp(self._grasp)
            self._grasp_key = grasp_key
        keep = [a != 'tz' for a in axes]
        geo = _PlanGeometry(
            key, limits, jac, directions, notes,
            np.concatenate(lowers) if lowers else None,
            np.concatenate(uppers) if uppers else None,
            {f: [f'{f}.{a}' for a, k in zip(axes, keep) if k] for f in jac})
        geo.maps = self._stiffness_maps(geo, contacts)
        self._geometry = geo
        return geo

    def _contacts_off_fingers(self, contacts: _Contacts, active) -> dict[str, str]:
        """
        Return finger -> a WARN for each contact farther from its fingertip than it reaches.

        Contacts from the topic only (from the kinematics they are on the tip link): a pose
        array in another frame than the base (with the base's frame_id), or joint states of
        another posture, put them 0.1 m off the fingers, and their gains are those of a
        point fixed far off the tip link (``HandModel.contact_reach``).
        """
        reach = None if self._kinematic_contacts else getattr(self._hand, 'contact_reach', None)
        out: dict[str, str] = {}
        if reach is None:
            return out
        for i, f in active:
            d, r = reach(f, contacts.positions[i])
            if d > r:
                out[f] = (f'contact {d:.3g} m from the last joint of the finger, farther '
                          f'than its last link reaches ({r:.3g} m) at the current joint '
                          f'states: contacts in another frame than {self._config.base_frame}, '
                          'or joint states of another posture? (planned as a point fixed on '
                          f'the tip link {self._tip_link(f)} there)')
        return out

    def _stiffness_maps(self, geo: _PlanGeometry, contacts: _Contacts
                        ) -> list[_StiffnessMap] | None:
        """Return the linear spring maps of the fingers in contact, or None (per finger)."""
        terms = getattr(self._gains, 'terms', None)  # HandGains: K_null, k_max, notes
        if terms is None or self._analysis is None or not geo.jacobians:
            return None
        column = {name: i for i, name in enumerate(self._analysis.columns)}
        groups: dict[int, list[str]] = {}
        for f in self._config.fingers:
            if f in geo.jacobians:
                groups.setdefault(geo.jacobians[f].shape[1], []).append(f)
        rows = {f: i for i, f in enumerate(self._config.fingers)}
        maps = []
        for n, fingers in groups.items():
            try:
                index = np.array([[column[name] for name in geo.spring_names[f]]
                                  for f in fingers])
            except KeyError:
                return None
            D = np.array([geo.directions[f] for f in fingers])  # (F, 3, m)
            JD = np.array([geo.jacobians[f] for f in fingers]).transpose(0, 2, 1) @ D
            prepared = [terms(f, geo.jacobians[f], contacts.rotations[rows[f]])
                        for f in fingers]
            F, m = index.shape
            N = 3 + n
            PQ = np.zeros((F, m, N, N))
            PQ[:, :, :3, :3] = (D.transpose(0, 2, 1)[:, :, :, None]
                                * D.transpose(0, 2, 1)[:, :, None, :])
            PQ[:, :, 3:, 3:] = (JD.transpose(0, 2, 1)[:, :, :, None]
                                * JD.transpose(0, 2, 1)[:, :, None, :])
            K_null = np.zeros((F, N, N))
            K_null[:, 3:, 3:] = [t['K_null'] for t in prepared]
            maps.append(_StiffnessMap(
                fingers, index, PQ.reshape(F, m, N * N), K_null,
                np.array([t['k_max'] for t in prepared]),
                [t['notes'] for t in prepared], [t['singular'] for t in prepared]))
        return maps

    def _mapped_gains(self, geo: _PlanGeometry, result: PlanResult
                      ) -> dict[str, tuple[_Setpoint, tuple[str, ...], bool, bool]]:
        """
        Return finger -> (setpoint, gain notes, singular, certified) from the spring maps.

        K_f and K_theta come symmetrized, as the output guard's symmetric parts would be.
        Certified: the setpoints of the map's fingers passed :func:`_certified_blocks`
        together, so they are already what the guard returns; the others still go through
        the guard.
        """
        out = {}
        k_all = result.spring_vector
        clamp_notes = self._gains.clamp_notes
        for mp in geo.maps:
            F, N = mp.K_null.shape[:2]
            springs = k_all[mp.index]  # (F, m)
            M = (springs[:, None, :] @ mp.PQ).reshape(F, N, N) + mp.K_null
            raw = np.diagonal(M, axis1=1, axis2=2)[:, 3:]  # K_theta's diagonal
            d = np.minimum(np.maximum(raw, 0.0), mp.k_max)
            # a gain is clamped only above its limit (d >= raw below it): mostly none is
            clamped = ((raw > d + 1e-9 * np.maximum(np.abs(raw), 1.0)).any(axis=1)
                       if (raw > mp.k_max).any() else None)
            M = 0.5 * (M + M.transpose(0, 2, 1))  # the diagonal is unchanged
            # K_f's eigenvalues are its springs (orthonormal directions): with fewer than
            # three springs, or one at 0 (an infeasible plan's bound), no Cholesky can pass,
            # so the eigh decides at once
            likely_pd = springs.shape[1] == 3 and bool(
                (springs.min(axis=1) > PD_MARGIN * springs.max(axis=1)).all())
            safe = _certified_blocks(M, d, certify=likely_pd)
            certified = safe is not None
            K_f, K_t, d = safe if certified else (M[:, :3, :3], M[:, 3:, 3:], d)
            for row, f in enumerate(mp.fingers):
                notes = (clamp_notes(f, raw[row], d[row])
                         if clamped is not None and clamped[row] else [])
                notes.extend(mp.notes[row])
                out[f] = (_Setpoint(K_f[row], K_t[row], d[row]), tuple(notes),
                          mp.singular[row], certified)
        return out

    def _plan(self) -> None:
        """Plan for the latest inputs; set targets and notes."""
        cfg = self._config
        contacts = self._contacts_in_base()
        self._update_center(contacts)
        self._update_kinematics()
        geo = self._plan_geometry(contacts)
        jac = geo.jacobians
        self._jacobians = jac
        notes = dict(geo.notes)
        result = None
        if jac:
            weights = self._weights if self._weights is not None else cfg.default_weights
            result = plan_grasp(self._grasp, self._desired, weights, lower=geo.lower,
                                upper=geo.upper, analysis=self._analysis)
        self._result = result
        targets = {}
        in_contact = [(i, f) for i, f in enumerate(cfg.fingers) if f in jac]
        for f in cfg.fingers:
            if f not in jac:
                targets[f] = self._free[f]
        certified = ()
        if geo.maps is not None and result is not None:
            mapped = self._mapped_gains(geo, result)
            gains = [(f, *mapped[f][:3]) for _, f in in_contact]
            certified = {f for f, m in mapped.items() if m[3]}
        else:
            springs = result.springs if result is not None else {}
            gains = []
            for i, f in in_contact:
                D = geo.directions[f]  # K_f = R diag(k) R^T (eq. 1), translational springs
                K_f = (D * np.array([springs[name] for name in geo.spring_names[f]])) @ D.T
                K_f = 0.5 * (K_f + K_f.T)
                g = self._gains.joint_gains(f, jac[f], K_f, contacts.rotations[i])
                gains.append((f, _Setpoint(K_f, np.asarray(g.stiffness, dtype=float),
                                           np.asarray(g.diagonal, dtype=float)),
                              tuple(g.notes), bool(g.singular)))
        pending = []
        # for the planner's infeasible message: a singular finger limits what springs give
        self._singular_fingers = tuple(f for f, _, _, singular in gains if singular)
        for f, setpoint, gain_notes, singular in gains:
            level = WARN if singular or gain_notes else OK
            msg = '; '.join(gain_notes) if gain_notes else (
                'singular finger' if singular else 'in contact')
            if f in notes:
                level = max(level, notes[f][0])
                msg = notes[f][1] + '; ' + msg
            notes[f] = (level, msg)
            if f in certified:  # already what the guard returns
                self._guard_errors.pop(f, None)
                targets[f] = setpoint
            else:
                pending.append((f, setpoint))
        for f, target in self._guard_all(pending) if pending else ():
            # a target that fails the guard keeps the finger where it is (ERROR diagnostic)
            targets[f] = target if target is not None else self._published.get(
                f, self._free[f])
        self._targets = {f: targets[f] for f in cfg.fingers}
        self._finger_notes = notes
        if result is None:
            self._planner_note = (WARN, 'no finger in contact: all fingers get free-space '
                                        'gains')
        elif not result.feasible:
            self._planner_note = None
            self._infeasible = (result.culprits, tuple(sorted(
                (c.element, c.reason_kind) for c in result.culprits)), None)
        else:
            self._planner_note = (OK, 'feasible plan')
        self._dirty = False
        self.plan_count += 1

    # --- contacts from the finger kinematics (contacts.frame tip, contacts.source fingertips) -

    @property
    def grasp(self) -> Grasp | None:
        """Return the grasp of the latest plan with a finger in contact (base frame)."""
        return self._grasp

    @property
    def _kinematic_contacts(self) -> bool:
        """Return True when the contacts' base-frame poses follow the joint states."""
        cfg = self._config
        return cfg.contact_source == 'fingertips' or cfg.contact_frame == 'tip'

    def _init_kinematic_contacts(self) -> None:
        self._center_given = False  # a compliance_frame message was received
        if self._center is None:  # no default centre: the centroid, from the first plan on
            self._center = Pose.identity()
        self._derived_contacts: _Contacts | None = None
        self._kin_pending = False
        self._kin_stamp = 0
        self._last_refresh: float | None = None
        self._configure_kinematic_contacts()

    def _configure_kinematic_contacts(self) -> None:
        """With contacts.source fingertips, take the contacts from the parameters."""
        cfg = self._config
        if cfg.contact_source != 'fingertips':
            return
        flags = tuple(bool(cfg.in_contact.get(f, True)) for f in cfg.fingers)
        P = np.array([self._tip_contact(f)[0] for f in cfg.fingers], dtype=float)
        self._contacts = _Contacts(0, 0.0, flags, P.reshape(-1, 3), (None,) * len(flags),
                                   'fingertips')

    def _tip_contact(self, finger: str) -> tuple[FloatArray, FloatArray]:
        """Return (point, inward normal) of a fingertip contact, tip-link frame."""
        return self._config.tip_contacts.get(finger, (np.zeros(3), np.array([0.0, 0.0, 1.0])))

    def _tip_link(self, finger: str) -> str:
        link = self._config.tip_links.get(finger)
        return link if link else self._hand.finger(finger).tip_link

    def _check_contacts_frame(self, frame_id: str) -> None:
        """Raise InputError for a contacts header.frame_id that contacts.* does not expect."""
        cfg = self._config
        if cfg.contact_source == 'fingertips':
            raise InputError('contacts', 'contacts.source is fingertips: the contacts come '
                             'from the contacts.<finger>.* parameters, not from this topic')
        if cfg.contact_frame == 'tip':
            if frame_id != '':
                raise InputError('contacts.header.frame_id',
                                 f'unknown frame {frame_id!r}; contacts.frame is tip: pose i '
                                 "is in finger i's tip link, leave header.frame_id empty")
            return
        if frame_id != cfg.base_frame:
            raise InputError('contacts.header.frame_id',
                             f'unknown frame {frame_id!r}; expected '
                             f'{cfg.base_frame!r} (no tf look-ups)')

    def _contacts_in_base(self) -> _Contacts:
        """
        Return the latest contacts with their poses in the base frame.

        ``tip``: pose i of the message is in finger i's tip-link frame,
        ``T_base_contact = T_base_tip T_tip_contact`` at the latest joint states.
        ``fingertips``: the configured point and inward normal on each tip link in contact
        (``HandKinematics.contact_frame_on_link``). Base-frame contacts are returned as given.
        """
        c = self._contacts
        if c.frame == 'base':
            return c
        self._update_kinematics()
        P = np.full((len(self._config.fingers), 3), np.nan)
        rotations = []
        for i, f in enumerate(self._config.fingers):
            if not c.in_contact[i]:
                rotations.append(None)
                continue
            if c.frame == 'tip':
                T = self._hand.frame_placement(self._tip_link(f))
                P[i] = T.position + T.rotation @ c.positions[i]
                R = T.rotation @ c.rotations[i]
            else:
                offset, normal = self._tip_contact(f)
                T = self._hand.contact_frame_on_link(self._tip_link(f), offset, normal)
                P[i], R = T.position, T.rotation
            rotations.append(np.asarray(R, dtype=float))
        self._derived_contacts = _Contacts(c.stamp_ns, c.received, c.in_contact, P,
                                           tuple(rotations), 'base')
        return self._derived_contacts

    def _output_contacts(self) -> _Contacts | None:
        """Return the base-frame contacts the outputs show (of the latest plan when derived)."""
        c = self._contacts
        return c if c is None or c.frame == 'base' else self._derived_contacts

    def _update_center(self, contacts: _Contacts) -> None:
        """
        Set the compliance frame of a plan when no compliance_frame message was received.

        ``planner.compliance_frame.position`` given: that frame; empty: the centroid of the
        active contacts with the base frame's axes (unchanged when no finger is in contact).
        """
        if self._center_given:
            return
        if self._config.default_center is not None:
            self._center = self._config.default_center
            return
        active = [p for p, on in zip(contacts.positions, contacts.in_contact) if on]
        if active:
            self._center = Pose(np.mean(np.asarray(active, dtype=float), axis=0), np.eye(3))

    def _note_kinematic_change(self, stamp_ns: int, now: float) -> None:
        """Joint positions changed: with contacts from the kinematics, a refresh is due."""
        if not self._kinematic_contacts or self._contacts is None:
            return
        self._kin_pending = True
        self._kin_stamp = int(stamp_ns)
        self._refresh_if_due(now)

    def _refresh_if_due(self, now: float) -> None:
        """Ask for a replan on the latest joint states, at most at contacts.refresh_rate."""
        if not self._kin_pending:
            return
        rate = self._config.refresh_rate
        last = self._last_refresh
        # (a clock behind the last refresh went back, a sim-time reset: due now, or the grasp
        # would stop following the joints until the clock is back there)
        if rate > 0.0 and last is not None and 0.0 <= now - last < 1.0 / rate:
            return  # the watchdog (or the next joint states) picks it up when due
        self._kin_pending = False
        self._last_refresh = float(now)
        self._dirty = True
        self._last_stamp = self._kin_stamp  # the outputs carry the joint states' stamp

    def _contact_diagnostics(self) -> list[tuple[str, str]]:
        """Return the planner status values that say where contacts and centre come from."""
        cfg = self._config
        out = []
        shown = self._output_contacts()
        active = [] if shown is None else [f for f, on in zip(cfg.fingers, shown.in_contact)
                                           if on]
        if self._kinematic_contacts:
            if cfg.contact_source == 'fingertips':
                on = [f for f in cfg.fingers if cfg.in_contact.get(f, True)]
                what = ('fingertips: configured points on the tip links (contacts.<finger>.'
                        'link_offset, normal), in contact: ' + (', '.join(on) or 'none'))
            else:
                what = 'contacts topic, pose i in the tip link of finger i'
            rate = (f'at most {cfg.refresh_rate:g} Hz' if cfg.refresh_rate > 0.0
                    else 'on every change')
            out.append(('contacts', f'{what}; placed in {cfg.base_frame} by forward '
                                    f'kinematics, replanned from joint_states {rate}'))
        if cfg.default_center is None and not self._center_given:
            p = ', '.join(f'{v:.4f}' for v in self._center.position)
            out.append(('compliance_frame',
                        f'centroid of the active contacts ({", ".join(active) or "none yet"}) '
                        f'at [{p}] m, {cfg.base_frame} axes: no compliance frame given '
                        '(planner.compliance_frame.position empty, no compliance_frame '
                        'message)'))
        return out

    # --- stepping -------------------------------------------------------------------------

    def step(self, now: float, *, always: bool = False) -> StepOutput | None:
        """
        Plan if an input changed, apply staleness and rate limits, and return the outputs.

        :param now: s (same clock as the inputs' ``now``).
        :param always: return outputs even when nothing changed (timer publish mode).
        :return: the outputs to publish, or None when there is nothing (new) to publish:
            not ready yet, holding a stale output, or nothing changed.
        """
        cfg = self._config
        last_step = self._step_time
        if last_step is not None and now < last_step:
            # the clock went back (a sim-time reset, use_sim_time switched): the ramps count
            # from here, not from a time the clock will only reach again later
            last_step = now
        self._step_time = now
        was_stale = bool(self._stale)
        self._stale = self.stale_inputs(now)
        self._refresh_if_due(now)
        if was_stale and not self._stale:
            self._dirty = True  # fresh again: plan instead of holding or ramping down
        planned = False
        reason = 'timer' if always else 'ramp'
        dropped: set[str] = set()  # fingers held above limits lowered meanwhile
        if self._stale:
            if cfg.on_stale == 'hold':
                # limits lowered while holding hold as well: the fingers above them drop to
                # within them (scaled, as below) and go on holding there; the others hold
                dropped = self._held_beyond_new_limits()
                if not dropped:
                    return None
                reason = 'limits'
            else:
                self._targets = dict(self._free)
                reason = 'stale'
        elif self._dirty or (self._joints_moved and always and not self._kinematic_contacts):
            why = self._ready()
            if why is not None:
                self._planner_note = self._waiting_note(why, now)
                return None
            try:
                # a target or geometry near the range of a double overflows on the way and is
                # judged by the plan itself (the planner status, the guard): numpy's and
                # scipy's RuntimeWarnings would only reach the node's stderr, beside its log
                with np.errstate(all='ignore'):
                    self._joints_moved = False
                    self._plan()
            except CompliancePlannerError as exc:
                self._planner_note = (ERROR, f'planning failed: {exc}')
                self._dirty = False
                return None
            planned = True
            reason = 'plan'
        if not self._targets:
            return None
        # the setpoints move by at most rate x dt, dt the time since the step before (the
        # watchdog steps at publish.watchdog_rate while nothing moves, the inputs step too):
        # a target after a pause, a stale ramp or a resumed plan start a ramp from the
        # setpoint in force; the first output is the free-space gains (dt = 0)
        dt = (0.0 if self._last_output_time is None or last_step is None
              else min(max(0.0, now - last_step), cfg.max_step_dt))
        moved = False
        news, ramps, limited = {}, [], []
        beyond = self._beyond_new_limits() | dropped
        for f in cfg.fingers:
            target = self._targets[f]  # already guarded
            prev = self._published.get(f)
            if prev is None:
                prev = self._free[f]
                moved = True
            elif f in beyond:  # limits lowered at run time: they hold from now, no ramp down
                # (scaled down at once; raising what is below them still ramps to the target)
                prev = _scaled_within_limits(prev, f, self._gains.limits)
                moved = True
            if prev is target:
                news[f] = (target, True)
            else:
                limited.append((f, prev, target))
                moved = True
        for (f, prev, target), (new, reached) in zip(
                limited, self._rate_limits([(p, t) for _, p, t in limited], dt)):
            news[f] = (new, reached)
            if new is not target:  # an intermediate setpoint: guard it too
                ramps.append((f, new, prev))
        if ramps:
            guarded = self._guard_all([(f, new) for f, new, _ in ramps])
            for (f, _, prev), (_, safe) in zip(ramps, guarded):
                news[f] = (safe or prev, news[f][1])
        outputs = []
        contacts = self._output_contacts()
        for i, f in enumerate(cfg.fingers):
            new, reached = news[f]
            self._published[f] = new
            outputs.append(self._finger_output(i, f, new, reached, contacts))
        if not (planned or moved or always):
            return None
        self._last_output_time = now
        feasible = bool(self._result.feasible) if self._result is not None else False
        self.infeasible_count += planned and not feasible
        return StepOutput(
            stamp_ns=self._last_stamp, fingers=tuple(outputs),
            achieved_stiffness=self._achieved(outputs), desired_stiffness=self._desired,
            center=self._center, planned=planned, feasible=feasible, reason=reason)

    def _rate_limit(self, prev: _Setpoint, target: _Setpoint, dt: float
                    ) -> tuple[_Setpoint, bool]:
        cfg = self._config
        if cfg.max_stiffness_rate <= 0.0 and cfg.max_joint_stiffness_rate <= 0.0:
            return target, True  # no rate limits (what the loop below returns then)
        alpha = 1.0
        pairs = ((prev.stiffness, target.stiffness, cfg.max_stiffness_rate),
                 (prev.joint_stiffness, target.joint_stiffness, cfg.max_joint_stiffness_rate),
                 (prev.diagonal, target.diagonal, cfg.max_joint_stiffness_rate))
        for a, b, rate in pairs:
            if a.shape != b.shape:
                return target, True
            if rate > 0.0:
                change = float(np.max(np.abs(b - a), initial=0.0))
                if change > rate * dt:
                    alpha = min(alpha, rate * dt / change)
        if alpha >= 1.0:
            return target, True
        return _Setpoint(prev.stiffness + alpha * (target.stiffness - prev.stiffness),
                         prev.joint_stiffness + alpha * (target.joint_stiffness
                                                         - prev.joint_stiffness),
                         prev.diagonal + alpha * (target.diagonal - prev.diagonal)), False

    def _rate_limits(self, pairs: Sequence[tuple[_Setpoint, _Setpoint]], dt: float
                     ) -> list[tuple[_Setpoint, bool]]:
        """
        Return :meth:`_rate_limit` of each (prev, target) pair, the fingers stacked.

        Setpoints of one joint count (n >= 1) are limited together: each finger's largest
        change per array, its own alpha and ``prev + alpha (target - prev)``, the same
        element-wise operations on the same values as the finger alone. Others (shapes that
        differ) are limited one by one.
        """
        cfg = self._config
        rates = (cfg.max_stiffness_rate, cfg.max_joint_stiffness_rate,
                 cfg.max_joint_stiffness_rate)
        if len(pairs) < 2 or (rates[0] <= 0.0 and rates[1] <= 0.0):
            return [self._rate_limit(prev, target, dt) for prev, target in pairs]
        n = pairs[0][1].diagonal.shape
        shapes = ((3, 3), n * 2, n)
        if len(n) != 1 or n[0] < 1 or any(
                (s.stiffness.shape, s.joint_stiffness.shape, s.diagonal.shape) != shapes
                for pair in pairs for s in pair):
            return [self._rate_limit(prev, target, dt) for prev, target in pairs]
        F = len(pairs)
        prevs = [np.array([p.stiffness for p, _ in pairs]),
                 np.array([p.joint_stiffness for p, _ in pairs]),
                 np.array([p.diagonal for p, _ in pairs])]
        targets = [np.array([t.stiffness for _, t in pairs]),
                   np.array([t.joint_stiffness for _, t in pairs]),
                   np.array([t.diagonal for _, t in pairs])]
        alpha = [1.0] * F
        for prev, target, rate in zip(prevs, targets, rates):
            if rate > 0.0:  # (a change is computed only where _rate_limit computes it)
                limit = rate * dt
                # each finger's largest change (NaN when one is NaN, as np.max gives)
                change = np.abs(target - prev).reshape(F, -1).max(axis=1)
                for i, c in enumerate(change.tolist()):
                    if c > limit:
                        alpha[i] = min(alpha[i], limit / c)
        rows = [i for i in range(F) if alpha[i] < 1.0]
        out = [(target, True) for _, target in pairs]
        if rows:
            a = np.array([alpha[i] for i in rows])
            new = [p[rows] + a.reshape((-1,) + (1,) * (p.ndim - 1)) * (t[rows] - p[rows])
                   for p, t in zip(prevs, targets)]
            for j, i in enumerate(rows):
                out[i] = (_Setpoint(new[0][j], new[1][j], new[2][j]), False)
        return out

    def _guard_all(self, items: Sequence[tuple[str, _Setpoint]]
                   ) -> list[tuple[str, _Setpoint | None]]:
        """
        Return (finger, its setpoint made safe, or None) for each item (the output guard).

        Every matrix goes through :func:`guard_gain` (by :func:`guard_gains`, all fingers at
        once) and the diagonal through :func:`guard_diagonal`; a finger with any reason is
        withheld (None) and the reasons are kept for its diagnostics.
        """
        names = [f for f, _ in items]
        clear = _clearly_safe([s for _, s in items])
        if clear is not None:
            for f in names:
                self._guard_errors.pop(f, None)
            return list(zip(names, clear))
        K_f = guard_gains([f'fingers/{f}/stiffness' for f in names],
                          [s.stiffness for _, s in items])
        K_t = guard_gains([f'fingers/{f}/joint_stiffness' for f in names],
                          [s.joint_stiffness for _, s in items])
        d = guard_diagonals([f'fingers/{f}/joint_stiffness_diagonal' for f in names],
                            [s.diagonal for _, s in items])
        out = []
        for f, (a, r1), (b, r2), (c, r3) in zip(names, K_f, K_t, d):
            reasons = [r for r in (r1, r2, r3) if r]
            if reasons:
                self._guard_errors[f] = ('output withheld, last safe output kept: '
                                         + '; '.join(reasons))
                out.append((f, None))
            else:
                self._guard_errors.pop(f, None)
                out.append((f, _Setpoint(a, b, c)))
        return out

    def _beyond_new_limits(self) -> set[str]:
        """
        Return the fingers whose setpoint in force is beyond limits set since the last step.

        ``limits.<finger>.joint_stiffness_max`` (the diagonal and K_theta's diagonal) and
        ``limits.fingertip_stiffness_max`` (K_f's largest eigenvalue) bound every gain
        published: a setpoint above limits lowered at run time drops at once, not by the rate
        limits, to itself scaled within them (:func:`_scaled_within_limits`: no gain goes up),
        and ramps from there to its target (planned within them). A target beyond them was
        planned under the limits before (the plan since failed, or was not due): it is replaced
        by the finger's free-space setpoint, which is within them, so that neither the drop nor
        a ramp goes above the new limits (a ramp is a convex step between two setpoints within
        them). Checked once per new limits object whose bounds differ from the last one's
        (the node makes a new one at every parameter set: one that leaves the limits as they
        were changes nothing).
        """
        limits = getattr(self._gains, 'limits', None)
        if limits is None or limits is self._limits_seen:
            return set()
        seen, self._limits_seen = self._limits_seen, limits
        if seen is not None and _same_bounds(seen, limits):
            return set()
        for f, sp in self._targets.items():
            if _beyond_limits(sp, f, limits):
                self._targets[f] = self._free[f]
        return {f for f, sp in self._published.items() if _beyond_limits(sp, f, limits)}

    def _held_beyond_new_limits(self) -> set[str]:
        """
        Return the fingers held above limits lowered since the last step, their targets set.

        While ``timeouts.on_stale: hold`` holds the last output, limits set meanwhile must
        still hold (before, the node kept the gains above them until its inputs came back).
        The targets become the outputs in force, scaled within the limits for those fingers
        (:func:`_scaled_within_limits`), so the step publishes them once and holds again.
        """
        beyond = self._beyond_new_limits()
        if not beyond or any(f not in self._published for f in self._config.fingers):
            return set()
        limits = self._gains.limits
        self._targets = {f: (_scaled_within_limits(sp, f, limits) if f in beyond else sp)
                         for f, sp in self._published.items()}
        return beyond

    def _finger_output(self, i: int, f: str, s: _Setpoint, reached: bool,
                       contacts: _Contacts | None) -> FingerOutput:
        """Return finger i's output (contacts: :meth:`_output_contacts`)."""
        cfg = self._config
        touching = bool(contacts is not None and contacts.in_contact[i])
        in_contact = touching and not (self._stale and cfg.on_stale != 'hold')
        position = contacts.positions[i].copy() if touching else None
        return FingerOutput(f, tuple(cfg.joints[f]), in_contact, s.stiffness,
                            s.joint_stiffness, s.diagonal, position, reached)

    def _achieved(self, outputs: Sequence[FingerOutput]) -> FloatArray:
        """
        Return K_o of the outputs (:func:`object_stiffness`, its map kept per geometry).

        Every finger with a contact point: one in contact, and one whose inputs went stale
        while in contact (``in_contact`` False while it ramps to free space, its last contact
        point kept), whose ramping springs still hold the object there.
        """
        on = [o for o in outputs if o.position is not None]
        if not on:
            self._last_achieved = np.zeros((6, 6))
            return self._last_achieved.copy()
        c = self._center
        pts = np.array([o.position for o in on], dtype=float)
        key = (pts.tobytes(), c.position.tobytes(), c.rotation.tobytes())
        cached = self._achieved_map
        if cached is None or cached[0] != key:
            cached = self._achieved_map = (key, object_stiffness_map(c, pts))
        with np.errstate(over='ignore', invalid='ignore'):
            K_o = (cached[1] @ np.array([o.stiffness for o in on], dtype=float).reshape(-1)
                   ).reshape(6, 6)
            K_o = 0.5 * (K_o + K_o.T)
        if not np.isfinite(K_o).all():
            # lever arms so long (a centre or contact ~1e154 m away) that K_o overflows: the
            # planner is in ERROR for that geometry; keep the last finite K_o published
            return self._last_achieved.copy()
        K_o.flags.writeable = False  # kept: the output's achieved_stiffness
        self._last_achieved = K_o
        return K_o

    def tip_positions(self) -> dict[str, FloatArray]:
        """
        Return each finger's default contact point at the latest joint states (for markers).

        :return: finger -> point, base frame, m (fingers with unknown joints left out).
        """
        out = {}
        try:
            self._update_kinematics()
        except CompliancePlannerError:
            return out
        for f in self._config.fingers:
            if all(j in self._joint_positions for j in self._config.joints[f]):
                out[f] = np.asarray(self._hand.tip_position(f), dtype=float)
        return out

    # --- diagnostics ----------------------------------------------------------------------

    def _note(self) -> tuple[int, str]:
        """Return the planner's (level, message); an infeasible plan's names its first culprits."""
        note = self._planner_note
        if note is not None:
            return note
        culprits, key, message = self._infeasible
        if message is None:  # the culprits' reasons are written here (Culprit.reason)
            reasons = [c.reason for c in culprits[:3]]
            more = f' (+{len(culprits) - 3} more)' if len(culprits) > 3 else ''
            message = 'infeasible target, nearest plan published; ' + ' | '.join(reasons) + more
            singular = self._singular_fingers
            if singular:  # the reasons speak of springs; name what limits them
                message += (f'; singular finger{"s" if len(singular) > 1 else ""} '
                            f'{", ".join(singular)}: along lost directions the joint gains '
                            'cannot set what the springs plan (see the finger status)')
            self._infeasible = (culprits, key, message)
        return WARN, message

    def status_key(self, now: float) -> tuple:
        """
        Return a cheap summary of the statuses, which changes when a level or a reason does.

        It changes when a level changes or a reason appears, clears or changes kind, not when
        only the numbers in a reason do (:func:`reason_key`). The node publishes
        ``/diagnostics`` at once when this changes and otherwise at
        ``publish.diagnostics_rate``: an infeasible target whose nearest values move with
        every plan must not publish diagnostics at the plan rate. Nor must one whose culprits
        only change places: the message names the first three by their weighted miss, whose
        ranking moves with contacts that move, so an infeasible note's key is its culprits
        sorted by element, each with the kind of its reason (``Culprit.reason_kind``: which
        sentence, without its numbers), and reading it writes no reason.

        :param now: s.
        """
        note = self._planner_note
        planner = ((WARN, self._infeasible[1]) if note is None  # an infeasible plan's culprits
                   else (note[0], reason_key(note[1])))
        return (planner,
                tuple((f, note[0], reason_key(note[1]))
                      for f, note in sorted(self._finger_notes.items())),
                _reasons_key(self._input_errors), _reasons_key(self._input_warnings),
                self.stale_inputs(now), _reasons_key(self._guard_errors))

    def diagnostics(self, now: float) -> tuple[Status, ...]:
        """
        Return one status for the planner and one per finger, with reasons.

        :param now: s, for the staleness check.
        """
        cfg = self._config
        stale = self.stale_inputs(now)
        level, message = self._note()
        values = [('plans', str(self.plan_count)),
                  ('infeasible_plans', str(self.infeasible_count)),
                  ('rejected_messages', str(self.rejected_count))]
        values.extend(self._contact_diagnostics())
        # the inputs' errors, then their warnings, come first; the planner's note follows,
        # unless an input error replaces it; staleness replaces an OK or WARN note (what the
        # fingers get is not the plan) and follows an ERROR note (planning failed)
        head = [*self._input_errors.values(), *self._input_warnings.values()]
        note_level = level
        note = [] if self._input_errors else [message]
        if self._input_errors:
            level = ERROR
        elif self._input_warnings:
            level = max(level, WARN)
        if stale:
            level = max(level, WARN)
            action = ('holding the last output' if cfg.on_stale == 'hold'
                      else 'ramping to free-space gains')
            note = (note if note_level == ERROR else []) + [
                f'stale input: {self._stale_phrase(stale, now)}; '
                f'{action}' + (self._stale_joints_detail(now) if 'joint_states' in stale
                               else '')]
        message = '; '.join(head + note)
        if self._result is not None:
            values.append(('feasible', str(bool(self._result.feasible))))
            for c in self._result.culprits:
                values.append((f'culprit {c.element}', c.reason))
        statuses = [Status(level, f'{STATUS_PREFIX}: planner', message, tuple(values))]
        for f in cfg.fingers:
            lvl, msg = self._finger_notes.get(f, (OK, 'no plan yet'))
            if stale and f in self._finger_notes and cfg.on_stale != 'hold':
                # the plan's note is no longer what the finger gets
                msg = f'{msg}; inputs stale: ramping to free-space gains'
            if f in self._guard_errors:
                lvl, msg = ERROR, self._guard_errors[f]
            vals = []
            s = self._published.get(f)
            if s is not None:
                vals.append(('stiffness_diagonal', ' '.join(f'{v:.6g}'
                                                            for v in np.diag(s.stiffness))))
                vals.append(('joint_stiffness_diagonal', ' '.join(f'{v:.6g}'
                                                                  for v in s.diagonal)))
            statuses.append(Status(lvl, f'{STATUS_PREFIX}: finger {f}', msg, tuple(vals)))
        return tuple(statuses)


@dataclass(frozen=True)
class GainLimits:
    """
    The limits and gain settings of the joint-gain model (``limits.*``, ``gains.*``).

    :ivar joints: finger -> joint names.
    :ivar joint_stiffness_max: finger -> K_max, shape (n,), N*m/rad.
    :ivar joint_torque_max: finger -> tau_max, shape (n,), N*m.
    :ivar max_deflection: m.
    :ivar fingertip_stiffness_max: N/m.
    :ivar null_space_stiffness: N*m/rad.
    :ivar singular_value_min: m/rad.
    :ivar contact_model: the contact model (spring axes).
    """

    joints: Mapping[str, tuple[str, ...]]
    joint_stiffness_max: Mapping[str, FloatArray]
    joint_torque_max: Mapping[str, FloatArray]
    max_deflection: float
    fingertip_stiffness_max: float
    null_space_stiffness: float
    singular_value_min: float
    contact_model: str = 'point_with_friction'


class HandGains:
    """
    The joint-gain model of the core: an adapter over :mod:`compliance_planner.joint_gains`.

    Spring upper bounds come from ``joint_gains.spring_upper_bounds`` with the null-space
    stiffness of a redundant finger reserved from each joint's stiffness budget; K_theta and
    the diagonal gains from ``joint_stiffness``, ``null_space_basis`` and
    ``diagonal_approximation`` (the terms of ``finger_gains`` without a preload, computed once
    per Jacobian). Diagnostics notes name clamped diagonal gains and the lost directions of a
    near-singular finger.
    """

    def __init__(self, limits: GainLimits) -> None:
        """
        Create the model.

        :param limits: the limits (replace with :meth:`set_limits` at run time).
        """
        self.set_limits(limits)

    def set_limits(self, limits: GainLimits) -> None:
        """
        Use new limits from now on.

        :param limits: the limits.
        """
        self._limits = limits
        self._axes = spring_axes('spatial', limits.contact_model)
        self._cache: dict[str, tuple] = {}
        self._stacks: dict[tuple, tuple | None] = {}

    @property
    def limits(self) -> GainLimits:
        """Return the limits in use."""
        return self._limits

    def _prepared(self, finger: str, J: FloatArray, R_base_contact: FloatArray) -> dict:
        """Return the J-dependent quantities of a finger, cached until J or R changes."""
        key = (J.tobytes(), np.asarray(R_base_contact).tobytes())
        entry = self._cache.get(finger)
        if entry is not None and entry[0] == key:
            return entry[1]
        lim = self._limits
        D = spring_directions(R_base_contact, self._axes)
        V0 = null_space_basis(J, D)
        # within joint_stiffness_max (what is left of it is the springs' budget; a limit of
        # another size is _prepared_entry's error, read here once for both)
        k_max = np.asarray(lim.joint_stiffness_max[finger], dtype=float).reshape(-1)
        K_null, c = null_space_term(V0, lim.null_space_stiffness,
                                    k_max if k_max.shape == (J.shape[1],) else None)
        s, _, U_lost = controlled_directions(J, lim.singular_value_min)
        lost = ~controlled_mask(s, lim.singular_value_min)  # U_lost's columns
        keep = _pushed_along(U_lost, D)
        U_lost, rigid = U_lost[:, keep], bool(exactly_lost(s)[lost][keep].any())
        upper = spring_upper_bounds(
            J, D, joint_stiffness_max=lim.joint_stiffness_max[finger],
            joint_torque_max=lim.joint_torque_max[finger], max_deflection=lim.max_deflection,
            fingertip_stiffness_max=lim.fingertip_stiffness_max,
            reserved_stiffness=np.diag(K_null).copy())
        prepared = self._prepared_entry(finger, K_null, upper, s, U_lost, J.shape[1], k_max,
                                        rigid=rigid, null_factor=float(c))
        self._cache[finger] = (key, prepared)
        return prepared

    def prepare(self, items: Sequence[tuple[str, FloatArray, FloatArray]]) -> None:
        """
        Compute the J-dependent terms of several fingers at once (what :meth:`_prepared` keeps).

        Fingers with the same joint count share the stacked SVDs of ``D^T J`` (null space,
        eq. 3) and of J (controlled directions) and the vectorised spring bounds: the
        operations of ``null_space_basis``, ``controlled_directions`` and
        ``spring_upper_bounds``, each matrix by the same LAPACK call. A finger whose inputs
        those functions would reject is left to :meth:`_prepared`, which raises.

        :param items: (finger, J (3, n), R_base_contact (3, 3)) for the fingers in contact.
        """
        lim = self._limits
        groups: dict[int, list] = {}
        for f, J, R in items:
            J = np.asarray(J, dtype=float)
            R = np.asarray(R, dtype=float)
            key = (J.tobytes(), R.tobytes())
            entry = self._cache.get(f)
            if entry is not None and entry[0] == key:
                continue
            if J.ndim == 2 and J.shape[0] == 3 and J.shape[1] > 0 and R.shape == (3, 3):
                groups.setdefault(J.shape[1], []).append((f, J, R, key))
        cols = [_AXIS_INDEX[a] for a in self._axes if a != 'tz']
        m = len(cols)
        for n, group in groups.items():
            Js = np.array([g[1] for g in group])
            Rs = np.array([g[2] for g in group])
            if not math.isfinite(float(Js.sum()) + float(Rs.sum())):
                keep = [i for i, (_, J, R, _) in enumerate(group)
                        if math.isfinite(float(J.sum()) + float(R.sum()))]
                if not keep:
                    continue
                group, Js, Rs = [group[i] for i in keep], Js[keep], Rs[keep]
            limits = self._limit_stacks(n, tuple(g[0] for g in group))
            if limits is None or not (lim.max_deflection > 0.0 and m > 0):
                continue  # a limit of the wrong size or not finite: _prepared raises the error
            k_max, tau_max = limits
            D = Rs[:, :, cols]
            A = D.transpose(0, 2, 1) @ Js  # (F, m, n)
            if n > m:
                V0 = np.linalg.svd(A, full_matrices=True)[2][:, m:].transpose(0, 2, 1)
            else:
                V0 = np.zeros((len(group), n, 0))
            K_null, c = null_space_term(V0, lim.null_space_stiffness, k_max)
            U, sv, _ = np.linalg.svd(Js, full_matrices=True)
            k_res = np.diagonal(K_null, axis1=1, axis2=2)
            k_avail = np.maximum(k_max - k_res, 0.0)[:, None, :]
            tau_avail = np.maximum(tau_max - np.zeros(n), 0.0)[:, None, :]
            upper = upper_bounds_kernel(A, k_avail, tau_avail, lim.max_deflection,
                                        lim.fingertip_stiffness_max)
            lost = ~controlled_mask(sv, lim.singular_value_min)  # (F, 3); True for NaN
            any_lost = lost.any(axis=1).tolist()
            for i, (f, J, R, key) in enumerate(group):
                U_lost, rigid = U[i][:, :0], False
                if any_lost[i]:
                    keep = _pushed_along(U[i][:, lost[i]], D[i])
                    U_lost = U[i][:, lost[i]][:, keep]
                    rigid = bool(exactly_lost(sv[i])[lost[i]][keep].any())
                self._cache[f] = (key, self._prepared_entry(f, K_null[i].copy(), upper[i],
                                                            sv[i].copy(), U_lost, n, k_max[i],
                                                            rigid=rigid,
                                                            null_factor=float(c[i])))

    def _limit_stacks(self, n: int, fingers: tuple[str, ...]
                      ) -> tuple[FloatArray, FloatArray] | None:
        """
        Return joint_stiffness_max and joint_torque_max of fingers of n joints, stacked (F, n).

        Kept until :meth:`set_limits`; None when a limit has not n values or is not finite.
        """
        key = (n, fingers)
        if key not in self._stacks:
            lim = self._limits
            try:
                k_max = np.array([np.asarray(lim.joint_stiffness_max[f], dtype=float)
                                  .reshape(n) for f in fingers])
                tau_max = np.array([np.asarray(lim.joint_torque_max[f], dtype=float)
                                    .reshape(n) for f in fingers])
            except ValueError:
                stacks = None
            else:
                stacks = ((k_max, tau_max) if np.isfinite(k_max).all()
                          and np.isfinite(tau_max).all() else None)
            self._stacks[key] = stacks
        return self._stacks[key]

    def _prepared_entry(self, finger: str, K_null: FloatArray, upper: FloatArray,
                        s: FloatArray, U_lost: FloatArray, n: int,
                        k_max: FloatArray | None = None, *, rigid: bool = False,
                        null_factor: float = 1.0) -> dict:
        """
        Return the cache entry of a finger from its terms (notes, clamp limits).

        :param U_lost: the lost fingertip directions a spring acts along (:func:`_pushed_along`).
        :param k_max: the finger's joint_stiffness_max when already read and checked (n,)
            (:meth:`_limit_stacks`); default read from the limits here.
        :param rigid: one of U_lost is lost exactly (no joint motion moves the point there).
        :param null_factor: c of :func:`null_space_term` (< 1: the null-space stiffness was
            capped to the joint limits, a note says so).
        """
        notes = ()
        if null_factor < 1.0 - 1e-9:  # (not for roundoff of a stiffness at the limit)
            ns = self._limits.null_space_stiffness
            notes += (f'null-space stiffness capped to {ns * null_factor:.6g} of '
                      f'gains.null_space_stiffness {ns:.6g} N*m/rad: limits.{finger}.'
                      "joint_stiffness_max bounds its share of K_theta's diagonal, and it "
                      "takes a joint's whole budget: springs that move that joint are planned "
                      'at 0 (lower gains.null_space_stiffness)',)
        if U_lost.shape[1] > 0:
            lost = '; '.join('[' + ', '.join(f'{v:.3f}' for v in col) + ']' for col in U_lost.T)
            note = ('singular finger: singular values ' + ', '.join(f'{v:.3g}' for v in s)
                    + f' m/rad, lost fingertip directions (base frame) {lost}')
            if rigid:
                # no joint motion moves the point there (fewer than 3 joints, or an exact
                # singularity): rigid, not merely stiff (joint_gains.rigid_directions)
                note += ('; it cannot move along some of them at all (' + (
                    f'{n} joints' if n < 3 else 'an exact singularity') + '): where its '
                    'contact pushes along them the finger is rigid, and the grasp is stiffer '
                    'than planned')
            notes += (note,)
        if k_max is None:
            k_max = np.asarray(self._limits.joint_stiffness_max[finger],
                               dtype=float).reshape(-1)
        if k_max.shape != (n,):
            raise ShapeError(f'limits.{finger}.joint_stiffness_max', f'({n},)',
                             str(k_max.shape))
        return {'K_null': K_null, 'upper': upper, 'singular': bool(U_lost.shape[1] > 0),
                'notes': notes, 'k_max': k_max}

    def spring_upper_bounds(self, finger: str, J: FloatArray, R_base_contact: FloatArray
                            ) -> FloatArray:
        """
        Return the largest stiffness of each spring that keeps the joint limits (eq. 5).

        The null-space stiffness of a redundant finger is reserved from each joint's budget.

        :param finger: finger name.
        :param J: contact Jacobian, base frame, shape (3, n), m/rad.
        :param R_base_contact: contact frame axes, base frame, shape (3, 3).
        :return: shape (m,), N/m.
        """
        return self._prepared(finger, J, R_base_contact)['upper']

    def terms(self, finger: str, J: FloatArray, R_base_contact: FloatArray) -> dict:
        """
        Return the J-dependent gain terms of a finger (cached until J or R changes).

        ``K_null`` (n, n), ``k_max`` (n,), ``upper`` (spring bounds), ``singular`` and the
        singular-finger ``notes``: with them the core maps springs to K_theta itself.
        """
        return self._prepared(finger, J, R_base_contact)

    def clamp_notes(self, finger: str, raw: FloatArray, d: FloatArray) -> list[str]:
        """Return a note for each joint whose diagonal gain was clamped below diag(K_theta)."""
        return [f'{name} diagonal gain clamped from {r:.6g} to {v:.6g} N*m/rad '
                '(limits joint_stiffness_max)'
                for name, r, v in zip(self._limits.joints[finger], raw, d)
                if r > v + 1e-9 * max(abs(r), 1.0)]

    def joint_gains(self, finger: str, J: FloatArray, K_f: FloatArray,
                    R_base_contact: FloatArray) -> FingerJointGains:
        """
        Return K_theta = J^T K_f J + K_null, the diagonal gains and notes (eq. 2, 3, 6).

        The same terms as ``joint_gains.finger_gains`` without a preload force (the node plans
        no preloads) and without its diagnostic extras, from the module's own functions.

        :param finger: finger name.
        :param J: contact Jacobian, base frame, shape (3, n), m/rad.
        :param K_f: fingertip stiffness, base frame, shape (3, 3), N/m.
        :param R_base_contact: contact frame axes, base frame, shape (3, 3).
        """
        prepared = self._prepared(finger, J, R_base_contact)
        K_theta = joint_stiffness(J, K_f) + prepared['K_null']
        raw = K_theta.diagonal()
        # diagonal_approximation(K_theta, joint_stiffness_max=...) without its checks
        d = np.minimum(np.maximum(raw, 0.0), prepared['k_max'])
        notes = []
        if (raw > d + 1e-9 * np.maximum(np.abs(raw), 1.0)).any():
            notes = self.clamp_notes(finger, raw, d)
        notes.extend(prepared['notes'])
        return FingerJointGains(K_theta, d, prepared['singular'], tuple(notes))


#: A lost fingertip direction u is one a spring pushes along when ``|d . u|`` exceeds this
#: for one of the contact's spring directions d (unit vectors).
PUSHED_ALONG_TOL = 1e-6


def _pushed_along(U_lost: FloatArray, D: FloatArray) -> np.ndarray:
    """
    Return which lost directions (columns of U_lost) some spring of the contact acts along.

    A frictionless contact has one spring, along its normal: a direction across it that the
    finger has lost (a 2-joint finger) is one no planned stiffness reaches, so the finger is
    not singular for its plan (K_f = D diag(k) D^T has nothing along it).
    """
    return np.abs(D.T @ U_lost).max(axis=0, initial=0.0) > PUSHED_ALONG_TOL


def gain_limits(values: Mapping[str, object], effort_limits: Callable[[str], FloatArray]
                ) -> GainLimits:
    """
    Build the gain model's limits from node parameters (dotted names, defaults filled in).

    :param values: name -> value.
    :param effort_limits: finger -> URDF effort limits (used where joint_torque_max is empty).
    """
    fingers = tuple(values['hand.fingers'])
    k_max, tau_max, joints = {}, {}, {}
    for f in fingers:
        joints[f] = tuple(values[f'hand.{f}.joints'])
        k_max[f] = np.asarray(values[f'limits.{f}.joint_stiffness_max'], dtype=float)
        tau = values.get(f'limits.{f}.joint_torque_max') or []
        tau_max[f] = (np.asarray(tau, dtype=float) if len(tau)
                      else np.asarray(effort_limits(f), dtype=float))
    return GainLimits(
        joints=joints, joint_stiffness_max=k_max, joint_torque_max=tau_max,
        max_deflection=float(values['limits.max_deflection']),
        fingertip_stiffness_max=float(values['limits.fingertip_stiffness_max']),
        null_space_stiffness=float(values['gains.null_space_stiffness']),
        singular_value_min=float(values['gains.singular_value_min']),
        contact_model=str(values.get('planner.contact_model', 'point_with_friction')))
