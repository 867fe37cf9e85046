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
Property-based fuzzing of the planning core (hypothesis).

Grasps are random, degenerate ones on purpose: coincident contacts, contacts at the centre,
collinear and coplanar contacts, pairs of nearly coincident contacts, length scales from
1e-9 m to 1e6 m, every contact model, passive contacts, preloads, per-contact and per-call
spring bounds (some invalid). Desired stiffnesses are reachable, random symmetric
(indefinite too), PSD, zero, asymmetric, NaN, inf, of the wrong shape, with magnitudes up
to 1e12. Weights are random, some invalid.

Properties checked on every example (:func:`check_plan_case`):

1. ``plan_grasp`` either returns or raises one of the documented errors
   (:class:`~compliance_planner.errors.CompliancePlannerError` and subclasses); an invalid
   input (NaN, inf, asymmetry, wrong shape, negative weight, bad bound) must raise, a valid
   one must not raise ``InputError``/``ShapeError``.
2. Every returned spring is finite and within the combined bounds (contact's and call's).
3. The achieved K_o is finite and symmetric; it is PSD (to rounding, after the unit scaling
   diag(1, 1/L) that makes its blocks comparable) when no contact has a preload force. With
   preloads, the term of eq. 4 may legitimately make K_o indefinite: only symmetry is claimed.
4. The achieved K_o equals G^T K_f G + sym(K_geo) recomputed here from the springs with an
   independent grasp map; the reported residual equals achieved - desired.
5. A plan reported feasible reproduces the target on every weighted element (to 1e-6 of the
   magnitudes summed in that element); a target built from springs inside the bounds is
   reported feasible when B is well conditioned on its range.

Inputs that hit a known bug (``KNOWN_BUGS``) are kept out of these properties and pinned by a
strict xfail test (remove the xfail and the exclusion when fixed). The ``test_bug_*`` tests
without xfail pin bugs that this fuzzing found and that are fixed (regression tests).

``make test`` runs a bounded, derandomized number of examples; ``bench/fuzz_long.py`` runs the
same properties for >= 1e5 examples.
"""

import copy
import math

from compliance_planner import planning
from compliance_planner.errors import (
    CompliancePlannerError, GraspFileError, InputError, ShapeError,
)
from compliance_planner.grasp import Contact, Grasp, spring_axes
from compliance_planner.grasp_file import grasp_from_dict
from compliance_planner.planning import analyze_grasp, plan_grasp
from compliance_planner.spatial import (
    element_names, elements_to_symmetric, Pose, quaternion_to_rotation, rotation_about_z,
    rotation_exp, symmetric_to_elements,
)
from compliance_planner.stiffness_mapping import preload_stiffness
from hypothesis import given, HealthCheck, settings, strategies as st
import numpy as np
from numpy.testing import assert_allclose
import pytest

#: Examples per property in ``make test``: bounded and derandomized (reproducible CI).
CI_SETTINGS = settings(max_examples=200, deadline=None, derandomize=True, database=None,
                       suppress_health_check=list(HealthCheck))

SCALES = (1e-9, 1e-6, 1e-3, 0.05, 1.0, 1e3, 1e6)
MAGNITUDES = (0.0, 1e-6, 1.0, 300.0, 1e4, 1e8, 1e12)
LAYOUTS = ('random', 'coincident', 'at_center', 'collinear', 'coplanar', 'nearly_coincident')
MODELS = {'spatial': ('point_with_friction', 'frictionless', 'soft_finger'),
          'planar': ('point_with_friction', 'frictionless')}
DESIRED_KINDS = ('reachable', 'reachable', 'reachable', 'random_symmetric', 'random_symmetric',
                 'psd', 'zero', 'asymmetric', 'nan', 'inf', 'wrong_shape')
WEIGHT_KINDS = ('none',) * 6 + ('ones', 'random', 'random', 'negative', 'nan', 'asymmetric')
BOUND_KINDS = ('none',) * 4 + ('valid', 'valid', 'negative', 'nan', 'crossed')
INVALID_DESIRED = {'asymmetric', 'nan', 'inf', 'wrong_shape'}
INVALID_WEIGHTS = {'negative', 'nan', 'asymmetric'}
# a negative extra lower bound is combined with the contact's own (max), so it is valid
INVALID_BOUNDS = {'nan', 'crossed'}


class PropertyFailure(AssertionError):
    """A property of the planning core does not hold for one example."""


def _require(ok: bool, message: str) -> None:
    if not ok:
        raise PropertyFailure(message)


def _unit_quaternion(v) -> np.ndarray:
    q = np.asarray(v, dtype=float)
    norm = float(np.linalg.norm(q))
    return np.array([0.0, 0.0, 0.0, 1.0]) if norm < 1e-3 else q / norm


_unit = st.floats(-1.0, 1.0, allow_nan=False)


@st.composite
def grasps(draw, *, allow_forces: bool = True) -> Grasp:
    """Draw a finite, possibly degenerate grasp with at least one planned contact."""
    space = draw(st.sampled_from(('spatial', 'spatial', 'planar')))
    n = draw(st.integers(1, 6))
    scale = draw(st.sampled_from(SCALES))
    layout = draw(st.sampled_from(LAYOUTS))
    centre = np.array(draw(st.lists(_unit, min_size=3, max_size=3))) * scale
    if space == 'planar':
        centre[2] = 0.0
    direction = np.array(draw(st.lists(_unit, min_size=3, max_size=3))) + [1e-3, 0.0, 0.0]
    direction /= np.linalg.norm(direction)
    # pairs of contacts this gap (times the scale) apart: full rank, cond(B) 1e3-1e9 (bug 14)
    gap = draw(st.sampled_from((1e-7, 1e-6, 1e-5, 1e-4))) if layout == 'nearly_coincident' else 0
    points = []
    for i in range(n):
        raw = np.array(draw(st.lists(_unit, min_size=3, max_size=3)))
        if layout == 'nearly_coincident':
            p = points[-1] + scale * gap * raw if i % 2 else centre + scale * raw
        elif layout == 'coincident':
            p = centre + scale * np.array([0.3, -0.2, 0.1])
        elif layout == 'at_center':
            p = centre.copy()
        elif layout == 'collinear':
            p = centre + scale * raw[0] * direction
        elif layout == 'coplanar':
            p = centre + scale * np.array([raw[0], raw[1], 0.0])
        else:
            p = centre + scale * raw
        if space == 'planar':
            p[2] = 0.0
        points.append(p)
    planned_index = draw(st.integers(0, n - 1))
    with_forces = allow_forces and draw(st.booleans()) and draw(st.booleans())
    contacts = []
    for i, p in enumerate(points):
        model = draw(st.sampled_from(MODELS[space]))
        k = len(spring_axes(space, model))
        if space == 'planar':
            rotation = rotation_about_z(draw(st.floats(-math.pi, math.pi)))
        elif draw(st.booleans()):
            rotation = np.eye(3)
        else:
            rotation = quaternion_to_rotation(_unit_quaternion(
                draw(st.lists(_unit, min_size=4, max_size=4))))
        passive = i != planned_index and draw(st.integers(0, 4)) == 0
        stiffness = lower = upper = None
        if passive:
            stiffness = np.array(draw(st.lists(st.sampled_from(MAGNITUDES), min_size=k,
                                               max_size=k)))
        elif draw(st.booleans()):
            lower = np.array(draw(st.lists(st.sampled_from((0.0, 0.0, 1.0, 100.0)),
                                           min_size=k, max_size=k)))
            upper = lower + np.array(draw(st.lists(
                st.sampled_from((0.0, 10.0, 1e3, 1e6, math.inf)), min_size=k, max_size=k)))
        force = None
        if with_forces:
            size = 2 if space == 'planar' else 3
            force = np.array(draw(st.lists(st.floats(-50.0, 50.0), min_size=size,
                                           max_size=size)))
        contacts.append(Contact(f'c{i}', Pose(p, rotation), model, stiffness=stiffness,
                                lower=lower, upper=upper, force=force))
    if space == 'planar':
        centre_rotation = rotation_about_z(draw(st.floats(-math.pi, math.pi)))
    else:
        centre_rotation = quaternion_to_rotation(_unit_quaternion(
            draw(st.lists(_unit, min_size=4, max_size=4))))
    return Grasp(space, Pose(centre, centre_rotation), tuple(contacts))


def grasp_map_reference(grasp: Grasp, *, passive: bool | None = None) -> np.ndarray:
    """Return G one spring at a time from its definition (independent of grasp.py's code)."""
    R_c = grasp.center.rotation
    rows = []
    for c in grasp.contacts:
        if passive is not None and c.passive != passive:
            continue
        R = R_c.T @ c.pose.rotation
        r = R_c.T @ (c.pose.position - grasp.center.position)
        for axis in spring_axes(grasp.space, c.model):
            d = R[:, 2 if axis == 'tz' else 'xyz'.index(axis)]
            if grasp.space == 'planar':
                rows.append([d[0], d[1], r[0] * d[1] - r[1] * d[0]])
            elif axis == 'tz':
                rows.append([0.0, 0.0, 0.0, *d])
            else:
                rows.append([*d, *np.cross(r, d)])
    return np.array(rows, dtype=float).reshape(-1, grasp.dim)


def combined_bounds(grasp: Grasp, lower, upper) -> tuple[np.ndarray, np.ndarray]:
    """Return the planned springs' bounds: the contacts' own combined with the call's."""
    lo, hi = [], []
    for c in grasp.contacts:
        if c.passive:
            continue
        k = len(spring_axes(grasp.space, c.model))
        lo.append(np.zeros(k) if c.lower is None else np.asarray(c.lower, dtype=float))
        hi.append(np.full(k, math.inf) if c.upper is None else np.asarray(c.upper, dtype=float))
    lo_v, hi_v = np.concatenate(lo), np.concatenate(hi)
    if lower is not None:
        lo_v = np.maximum(lo_v, lower)
    if upper is not None:
        hi_v = np.minimum(hi_v, upper)
    return lo_v, hi_v


def _length(grasp: Grasp) -> float:
    r = np.array([c.pose.position - grasp.center.position for c in grasp.contacts])
    L = float(np.sqrt((r * r).sum(axis=1).max()))
    return L if L > 1e-12 else 1.0


def _unit_scaling(grasp: Grasp) -> np.ndarray:
    """Return diag(1, 1/L) of the grasp's space (linear axes 1, rotational 1/L)."""
    L = _length(grasp)
    n_lin = 2 if grasp.space == 'planar' else 3
    return np.array([1.0] * n_lin + [1.0 / L] * (grasp.dim - n_lin))


@st.composite
def plan_cases(draw, *, allow_forces: bool = True) -> dict:
    """Draw a grasp and everything a plan call takes (desired, weights, bounds)."""
    grasp = draw(grasps(allow_forces=allow_forces))
    n = grasp.dim
    G = grasp_map_reference(grasp, passive=False)
    n_k = G.shape[0]
    D = _unit_scaling(grasp)
    magnitude = draw(st.sampled_from(MAGNITUDES[1:]))
    kind = draw(st.sampled_from(DESIRED_KINDS))
    rng = np.random.default_rng(draw(st.integers(0, 2 ** 32 - 1)))
    bound_kind = draw(st.sampled_from(BOUND_KINDS))
    lower = upper = None
    if bound_kind == 'valid':
        lower = rng.choice([0.0, 0.0, 1.0, 50.0], n_k)
        upper = lower + rng.choice([0.0, 1e3, 1e6, math.inf], n_k)
        if draw(st.booleans()):
            lower = None
    elif bound_kind == 'negative':
        lower = rng.uniform(-10.0, 10.0, n_k)
        lower[rng.integers(n_k)] = -1.0
    elif bound_kind == 'nan':
        upper = np.full(n_k, 1e3)
        upper[rng.integers(n_k)] = math.nan
    elif bound_kind == 'crossed':
        lower = np.full(n_k, 10.0)
        upper = np.full(n_k, 1e3)
        upper[rng.integers(n_k)] = 1.0
    reachable, springs = False, None
    if kind == 'reachable' and bound_kind not in INVALID_BOUNDS:
        lo, hi = combined_bounds(grasp, lower, upper)
        if np.all(lo <= hi):
            # springs of one size, or spread over many decades (bug 19)
            spread = draw(st.sampled_from([0.0, 0.0, 6.0, 10.0]))
            x = (10.0 ** rng.uniform(-spread, 0.0, n_k) if spread
                 else rng.uniform(0.0, 1.0, n_k)) * magnitude
            x[rng.random(n_k) < 0.2] = 0.0
            x = np.clip(x, lo, hi)
            K_spring = (G.T * x) @ G
            K_geo = preload_stiffness(grasp)
            K_p = grasp_map_reference(grasp, passive=True)
            k_p = np.concatenate([c.stiffness for c in grasp.contacts if c.passive] or
                                 [np.zeros(0)])
            desired = K_spring + (K_p.T * k_p) @ K_p + 0.5 * (K_geo + K_geo.T)
            desired = 0.5 * (desired + desired.T)
            reachable, springs = True, x
        else:
            desired = np.eye(n) * magnitude
    elif kind in ('reachable', 'random_symmetric'):
        A = rng.normal(size=(n, n)) * magnitude
        desired = (A + A.T) / (2 * D[:, None] * D[None, :])
    elif kind == 'psd':
        A = rng.normal(size=(n, n))
        desired = (A @ A.T) * magnitude / (D[:, None] * D[None, :])
    elif kind == 'zero':
        desired = np.zeros((n, n))
    elif kind == 'asymmetric':
        desired = np.eye(n) * magnitude
        desired[0, n - 1] = magnitude + 1.0
    elif kind in ('nan', 'inf'):
        desired = np.eye(n) * magnitude
        i, j = rng.integers(n, size=2)
        desired[i, j] = desired[j, i] = math.nan if kind == 'nan' else -math.inf
    else:
        desired = np.eye(n + draw(st.sampled_from((-1, 1)))) * magnitude
    weight_kind = draw(st.sampled_from(WEIGHT_KINDS))
    weights = None
    if weight_kind == 'ones':
        weights = np.ones((n, n))
    elif weight_kind == 'random':
        w = rng.choice([0.0, 0.5, 1.0, 2.0, 1e6], (n, n))
        weights = np.triu(w) + np.triu(w, 1).T
    elif weight_kind == 'negative':
        weights = np.ones((n, n))
        weights[0, 0] = -1.0
    elif weight_kind == 'nan':
        weights = np.ones((n, n))
        weights[n - 1, n - 1] = math.nan
    elif weight_kind == 'asymmetric':
        weights = np.ones((n, n))
        weights[0, 1] = 3.0
    invalid = (kind in INVALID_DESIRED or weight_kind in INVALID_WEIGHTS
               or bound_kind in INVALID_BOUNDS)
    if bound_kind not in INVALID_BOUNDS:  # the call's bounds may cross the contact's own
        lo, hi = combined_bounds(grasp, lower, upper)
        invalid = invalid or bool(np.any(lo > hi))
    return {'grasp': grasp, 'desired': desired, 'weights': weights, 'lower': lower,
            'upper': upper, 'invalid': invalid, 'reachable': reachable, 'kind': kind,
            'springs': springs}


def _condition_scaled(grasp: Grasp, weights, springs=None) -> float:
    """
    Return cond of the row-scaled, weighted B of the planned springs (inf when singular).

    With ``springs`` (those the target was made from), cond on B's range instead: singular
    values below 1e-12 of the largest are B's null space (more springs than independent
    elements, or the trace x_rx + y_ry + z_rz that no spring breaks) when the target
    ``B springs`` has nothing beyond 1e-10 of its norm along them; else inf (springs spread
    over many decades can put a target there, bug 19 was on grasps of such a null space).
    """
    an = analyze_grasp(grasp)
    A = an.B * an.row_scale[:, None]
    if weights is not None:
        A = A * np.sqrt(symmetric_to_elements(weights))[:, None]
    keep = np.abs(A).max(axis=1) > 0 if A.size else np.zeros(A.shape[0], dtype=bool)
    A = A[keep]
    if A.size == 0:
        return math.inf
    if springs is None:
        if A.shape[0] < A.shape[1]:
            return math.inf
        s = np.linalg.svd(A, compute_uv=False)
        return float(s[0] / s[-1]) if s[-1] > 0 else math.inf
    U, s, _ = np.linalg.svd(A, full_matrices=False)
    ranged = s > 1e-12 * s[0]
    y = A @ np.asarray(springs, dtype=float)
    U_r = U[:, ranged]
    outside = float(np.linalg.norm(y - U_r @ (U_r.T @ y)))
    if not ranged.any() or not outside <= 1e-10 * float(np.linalg.norm(y)):
        return math.inf
    return float(s[0] / s[ranged][-1])


#: Known bugs (each pinned by a strict xfail test below): name -> test on (case, failure).
#: Empty now: bvls_fixed_spring, tolerance_false_feasible, infeasible_without_culprit and
#: reachable_reported_infeasible were fixed; their pins (test_bug_*) are regression tests.
#: An example that fails a property only through one of them counts as ``known:<name>``.
KNOWN_BUGS: dict = {}


def _known_label(name: str, case: dict) -> str:
    """Return ``known:<bug>`` with a hint of the inputs involved (for the long run's counts)."""
    grasp = case['grasp']
    hints = []
    if any(c.model == 'soft_finger' for c in grasp.contacts):
        hints.append('soft_finger')
    scale = float(np.abs(np.asarray(case['desired'], dtype=float)).max(initial=0.0))
    if scale < 1.0:
        hints.append('target_below_1')
    L = _length(grasp)
    if L < 1e-3 or L > 10.0:
        hints.append('extreme_length')
    return f'known:{name}[{",".join(hints) or "other"}]'


def check_plan_case(case: dict) -> str:
    """
    Check properties 1-5 on one case; return the outcome.

    :return: ``rejected`` (an invalid input raised InputError/ShapeError),
        ``documented_error``, ``feasible``, ``infeasible`` or ``known:<bug>``.
    :raises PropertyFailure: when a property does not hold (other than by a known bug).
    """
    try:
        return _check_plan_case(case)
    except PropertyFailure as exc:
        for name, matches in KNOWN_BUGS.items():
            if matches(case, str(exc)):
                return _known_label(name, case)
        raise


def _check_plan_case(case: dict) -> str:
    grasp = case['grasp']
    desired, weights = case['desired'], case['weights']
    try:
        result = plan_grasp(grasp, desired, weights, lower=case['lower'], upper=case['upper'])
    except (InputError, ShapeError) as exc:
        _require(case['invalid'], f'valid input rejected: {type(exc).__name__}: {exc}')
        return 'rejected'
    except CompliancePlannerError:
        return 'documented_error'
    except Exception as exc:  # noqa: B902 - the property is precisely "nothing else"
        raise PropertyFailure(f'undocumented exception {type(exc).__name__}: {exc}') from exc
    _require(not case['invalid'], 'invalid input was accepted: '
             f'desired kind {case["kind"]}, weights {weights}, bounds {case["lower"]}, '
             f'{case["upper"]}')
    n = grasp.dim
    lo, hi = combined_bounds(grasp, case['lower'], case['upper'])
    k = np.asarray(result.spring_vector, dtype=float)
    _require(k.shape == lo.shape, f'spring vector shape {k.shape}, expected {lo.shape}')
    _require(bool(np.isfinite(k).all()), f'non-finite spring: {k}')
    _require(bool(np.all(k >= lo) and np.all(k <= hi)),
             f'spring out of bounds: k={k}, lo={lo}, hi={hi}')
    _require(list(result.springs.values()) == k.tolist(), 'springs dict != spring_vector')
    K = np.asarray(result.achieved_stiffness)
    _require(K.shape == (n, n) and bool(np.isfinite(K).all()), f'achieved not finite: {K}')
    _require(bool(np.array_equal(K, K.T)), 'achieved K_o is not symmetric')
    # recompute the achieved stiffness from the springs with an independent grasp map
    G = grasp_map_reference(grasp, passive=False)
    G_p = grasp_map_reference(grasp, passive=True)
    k_p = np.concatenate([np.asarray(c.stiffness, dtype=float) for c in grasp.contacts
                          if c.passive] or [np.zeros(0)])
    K_geo = preload_stiffness(grasp)
    K_spring = (G.T * k) @ G + (G_p.T * k_p) @ G_p
    K_ref = K_spring + 0.5 * (K_geo + K_geo.T)
    D = _unit_scaling(grasp)
    outer = D[:, None] * D[None, :]
    # in units of a power of 2 near its largest entry (1/L^2 for a grasp of L = 1 nm): every
    # comparison below is between quantities scaled alike, and a K_o of 1e293 times 1e18
    # would overflow (the scaled K_o's eigenvalues were NaN)
    outer = np.ldexp(outer, -math.frexp(float(outer.max()))[1])
    # rounding bound on each element: sum of |terms| that make it (scaled to common units)
    terms = ((np.abs(G).T * k) @ np.abs(G) + (np.abs(G_p).T * k_p) @ np.abs(G_p)
             + np.abs(K_geo) + np.abs(K_geo.T)) * outer
    size = max(float(terms.max(initial=0.0)), 1e-300)
    err = np.abs(K - K_ref) * outer
    _require(bool((err <= 1e-9 * size + 1e-12 * terms).all()),
             f'achieved != G^T K_f G + sym(K_geo): max scaled error {err.max():.3g} of '
             f'{size:.3g}')
    # reported residual = achieved - desired, element by element
    names = element_names(grasp.space)
    _require(tuple(result.residual) == names, 'residual names differ')
    recomputed = symmetric_to_elements(K) - symmetric_to_elements(np.asarray(desired, float))
    reported = np.array(list(result.residual.values()))
    _require(bool(np.allclose(reported, recomputed, rtol=1e-12, atol=0.0)),
             f'reported residual {reported} != achieved - desired {recomputed}')
    # PSD when no preload forces (only then: K_geo may legitimately be indefinite)
    if all(c.force is None for c in grasp.contacts):
        eig = np.linalg.eigvalsh(K * outer)
        _require(float(eig.min()) >= -1e-9 * size,
                 f'achieved K_o not PSD without preloads: min eig {eig.min():.3g} '
                 f'(scaled size {size:.3g})')
    # feasible plans reproduce the target on the weighted elements
    w = np.ones(len(names)) if weights is None else symmetric_to_elements(weights)
    s = symmetric_to_elements(outer)
    b_des = symmetric_to_elements(np.asarray(desired, dtype=float))
    magnitude = s * (np.abs(b_des) + symmetric_to_elements(terms / outer))
    if result.feasible:
        miss = np.sqrt(w) * s * np.abs(recomputed)
        _require(bool(np.all(miss <= 1e-6 * (np.sqrt(w) * magnitude).max() + 1e-300)),
                 f'feasible but the target is missed: weighted scaled miss {miss.max():.3g}')
        _require(result.culprits == (), 'feasible with culprits')
        return 'feasible'
    _require(len(result.culprits) > 0, 'infeasible without a culprit')
    if (case['reachable'] and _condition_scaled(grasp, weights, case.get('springs')) < 1e6
            and not _asks_rounding_of_a_zero_row(result, G, s, w, b_des)):
        raise PropertyFailure('a target made from springs within the bounds was reported '
                              f'infeasible: {[c.reason for c in result.culprits]}')
    return 'infeasible'


def _asks_rounding_of_a_zero_row(result, G, s, w, b_des) -> bool:
    """
    Return True when the target's only misses are rounding asked of rows of B that are zero.

    An element whose row of B stays below ``CLASSIFICATION_RTOL`` (1e-9) of B's largest entry
    is forced to zero (documented): a contact normal along x to rounding (an angle of
    pi - 1e-16) leaves 5.7e-16 in x_y, so a target made from its spring asks 5.7e-14 there,
    and with x_x don't-care that is all the weights see. Such a target is reachable only
    through rounding. Decided without the planner's classification: from the independent
    grasp map G (B's column of spring j is G_j^T G_j in element order), scaled by ``s``, each
    culprit's row must be within 2e-9 of B's largest entry and weighted, and its asked
    (scaled) value within 2e-9 of the largest asked.
    """
    n = G.shape[1]
    pairs = [(a, b) for a in range(n) for b in range(a, n)]
    B = np.abs(np.array([G[:, a] * G[:, b] for a, b in pairs])) * s[:, None]  # (n_e, n_k)
    asked = np.abs(s * b_des)
    row_limit = 2e-9 * float(B.max(initial=0.0))
    asked_limit = 2e-9 * float(asked.max(initial=0.0))
    names = list(result.residual)
    for c in result.culprits:
        i = names.index(c.element)
        if not (w[i] > 0 and float(B[i].max(initial=0.0)) <= row_limit
                and asked[i] <= asked_limit):
            return False
    return True


@CI_SETTINGS
@given(plan_cases())
def test_plan_properties(case):
    check_plan_case(case)


@CI_SETTINGS
@given(plan_cases(allow_forces=False))
def test_plan_properties_without_preloads(case):
    check_plan_case(case)


# ---------------------------------------------------------------------------------------------
# grasp files: a valid file with one field broken must raise GraspFileError, never anything else

JUNK = (None, True, 'x', '', [], {}, [1.0], [math.nan] * 3, [math.inf] * 4, [[1.0]], -1.0,
        0.0, 1e308, math.nan, [0.0, 0.0, 0.0, 0.0], [1.0, 2.0, 3.0, 4.0], ['a', 'b', 'c'],
        [[0.0] * 6] * 6, {'min': [0.0]}, {'min': [5.0] * 3, 'max': [1.0] * 3}, 'soft_finger',
        [1, 2, 3])
TOP_FIELDS = ('space', 'compliance_center', 'contacts', 'desired_stiffness', 'weights',
              'unknown_key')
CONTACT_FIELDS = ('name', 'hand', 'position', 'orientation', 'model', 'stiffness', 'bounds',
                  'force', 'finger', 'bogus')


def _valid_file(n_contacts: int, planar: bool) -> dict:
    n = 3 if planar else 6
    contacts = []
    for i in range(n_contacts):
        angle = 2 * math.pi * i / n_contacts
        xy = [0.05 * math.cos(angle), 0.05 * math.sin(angle)]
        if planar:
            contacts.append({'name': f'c{i}', 'position': xy, 'orientation': angle + math.pi})
        else:
            contacts.append({'name': f'c{i}', 'position': xy + [0.01 * i],
                             'orientation': [0.0, 0.0, 0.0, 1.0]})
    return {'space': 'planar' if planar else 'spatial', 'contacts': contacts,
            'desired_stiffness': (np.eye(n) * 300.0).tolist()}


@CI_SETTINGS
@given(st.integers(1, 4), st.booleans(), st.lists(st.tuples(
    st.sampled_from(TOP_FIELDS + CONTACT_FIELDS), st.integers(0, 3), st.sampled_from(JUNK)),
    min_size=1, max_size=3))
def test_grasp_file_errors_are_documented(n_contacts, planar, edits):
    data = _valid_file(n_contacts, planar)
    for field_name, index, value in edits:
        if field_name in CONTACT_FIELDS:
            contacts = data['contacts']
            if isinstance(contacts, list) and contacts and isinstance(contacts[0], dict):
                contacts[index % len(contacts)][field_name] = copy.deepcopy(value)
        else:
            data[field_name] = copy.deepcopy(value)
    try:
        grasp = grasp_from_dict(data)
    except GraspFileError:
        return
    except Exception as exc:  # noqa: B902
        raise PropertyFailure(f'grasp_from_dict raised {type(exc).__name__}: {exc}') from exc
    try:
        plan_grasp(grasp)
    except CompliancePlannerError:
        return
    except Exception as exc:  # noqa: B902
        raise PropertyFailure(f'plan of a loaded grasp raised {type(exc).__name__}: '
                              f'{exc}') from exc


_json = st.recursive(
    st.none() | st.booleans() | st.floats() | st.integers(-10, 10) | st.text(max_size=4),
    lambda children: st.lists(children, max_size=7) | st.dictionaries(
        st.sampled_from(TOP_FIELDS + CONTACT_FIELDS + ('min', 'max')), children, max_size=4),
    max_leaves=30)


@CI_SETTINGS
@given(_json)
def test_arbitrary_grasp_data_raises_grasp_file_error(data):
    try:
        grasp_from_dict(data)
    except GraspFileError:
        pass
    except Exception as exc:  # noqa: B902
        raise PropertyFailure(f'grasp_from_dict raised {type(exc).__name__}: {exc}') from exc


# ---------------------------------------------------------------------------------------------
# the spatial helpers on hostile input

@CI_SETTINGS
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=0, max_size=6))
def test_quaternion_errors_are_documented(q):
    try:
        R = quaternion_to_rotation(q)
    except (InputError, ShapeError):
        return
    assert np.isfinite(R).all()
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-5)
    assert np.linalg.det(R) > 0


def test_zero_quaternion_is_rejected():
    with pytest.raises(InputError, match='unit norm'):
        quaternion_to_rotation([0.0, 0.0, 0.0, 0.0])


@CI_SETTINGS
@given(st.sampled_from((3, 6)), st.lists(st.floats(-1e12, 1e12), min_size=0, max_size=25))
def test_elements_round_trip_or_shape_error(n, values):
    try:
        K = elements_to_symmetric(np.array(values), n)
    except ShapeError:
        assert len(values) != n * (n + 1) // 2
        return
    assert np.array_equal(K, K.T)
    assert symmetric_to_elements(K).tolist() == [float(v) for v in values]


# ---------------------------------------------------------------------------------------------
# bugs found by the fuzzing: fixed ones as regression tests, open ones as strict xfails

def _three_fingers(**contact) -> Grasp:
    points = ([0.05, 0.0, 0.0], [0.0, 0.05, 0.0], [0.0, 0.0, 0.05])
    return Grasp('spatial', Pose.identity(), tuple(
        Contact(f'c{i}', Pose(np.array(p), np.eye(3)), **contact) for i, p in enumerate(points)))


K_300 = np.diag([300.0, 300.0, 300.0, 1.0, 1.0, 1.0])


@pytest.mark.parametrize('kwarg', ['lower', 'upper'])
def test_bug_wrong_length_call_bounds_raise_shape_error(kwarg):
    try:
        plan_grasp(_three_fingers(), K_300, **{kwarg: np.ones(4)})
    except ShapeError:
        return
    except Exception as exc:  # noqa: B902
        raise PropertyFailure(f'{type(exc).__name__}: {exc}') from exc
    raise PropertyFailure('accepted')


def test_bug_infinite_lower_bound_raises_input_error():
    try:
        plan_grasp(_three_fingers(), K_300, lower=np.full(9, math.inf))
    except InputError:
        return
    except Exception as exc:  # noqa: B902
        raise PropertyFailure(f'{type(exc).__name__}: {exc}') from exc
    raise PropertyFailure('accepted')


@pytest.mark.parametrize('contacts', ['none', 'passive_only'])
def test_bug_grasp_without_planned_springs(contacts):
    passive = (Contact('p', Pose(np.array([0.05, 0.0, 0.0]), np.eye(3)),
                       stiffness=np.ones(3)),)
    grasp = Grasp('spatial', Pose.identity(), () if contacts == 'none' else passive)
    try:
        plan_grasp(grasp, K_300)
    except CompliancePlannerError:
        return
    except Exception as exc:  # noqa: B902
        raise PropertyFailure(f'{type(exc).__name__}: {exc}') from exc


@pytest.mark.parametrize('bad', ['position_nan', 'position_inf', 'force_nan',
                                 'passive_stiffness_nan'])
def test_bug_non_finite_grasp_raises_input_error(bad):
    good = _three_fingers()
    c0 = good.contacts[0]
    if bad.startswith('position'):
        value = math.nan if bad == 'position_nan' else math.inf
        c0 = Contact('c0', Pose(np.array([value, 0.0, 0.0]), np.eye(3)))
    elif bad == 'force_nan':
        c0 = Contact('c0', c0.pose, force=np.array([math.nan, 0.0, 1.0]))
    else:
        c0 = Contact('c0', c0.pose, stiffness=np.array([math.nan, 1.0, 1.0]))
    grasp = Grasp('spatial', Pose.identity(), (c0,) + good.contacts[1:])
    try:
        result = plan_grasp(grasp, K_300)
    except InputError:
        return
    except Exception as exc:  # noqa: B902
        raise PropertyFailure(f'{type(exc).__name__}: {exc}') from exc
    raise PropertyFailure(f'accepted; springs {result.spring_vector}')


def test_bug_fixed_spring_in_bvls_fallback():
    z, eye = np.zeros(3), np.eye(3)
    grasp = Grasp('spatial', Pose.identity(), (
        Contact('c0', Pose(z, eye)),
        Contact('c1', Pose(np.array([0.0, 0.0, 1e-9]), eye), 'soft_finger',
                upper=np.zeros(4))))
    try:
        plan_grasp(grasp, np.diag([1.0, 1.0, 1.0, 0.0, 0.0, 0.0]))
    except CompliancePlannerError:
        return
    except Exception as exc:  # noqa: B902
        raise PropertyFailure(f'{type(exc).__name__}: {exc}') from exc


def test_bug_soft_finger_small_grasp_false_feasible():
    z, eye = np.zeros(3), np.eye(3)
    grasp = Grasp('spatial', Pose.identity(), (
        Contact('c0', Pose(z, eye)), Contact('c1', Pose(z, eye), 'frictionless'),
        Contact('c2', Pose(np.array([0.0, 0.0, 1.953125e-06]), eye), 'soft_finger')))
    desired = np.zeros((6, 6))
    desired[0, 0], desired[1, 1], desired[2, 2] = 1.53357090e-07, 1.07585351e-06, 2.0
    desired[1, 3] = desired[3, 1] = -1.70618348e-12
    desired[3, 3] = 3.33238961e-18
    lower = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0])
    upper = np.array([math.inf, 1e3, 1001.0, 0.0, 0.0, 1e3, 1001.0, 0.0])
    result = plan_grasp(grasp, desired, lower=lower, upper=upper)
    miss = max(abs(v) for k, v in result.residual.items() if k in ('x_x', 'y_y', 'z_z'))
    if result.feasible and miss > 1e-3:
        raise PropertyFailure(f'feasible with a miss of {miss:.6g} N/m')


def test_bug_infeasible_plan_names_a_culprit():
    pts = ([0.05, 0.0, 0.0], [-0.025, 0.04, 0.0], [-0.025, -0.04, 0.0])
    grasp = Grasp('spatial', Pose.identity(), tuple(
        Contact(f'c{i}', Pose(np.array(p), np.eye(3))) for i, p in enumerate(pts)))
    an = analyze_grasp(grasp)
    names = element_names('spatial')
    reached = an.B @ np.full(9, 1000.0)
    for eps in np.geomspace(1e-9, 1e-3, 60):  # forced-zero elements asked a little off zero
        b = reached.copy()
        for e, cls in an.classification.items():
            if cls == 'zero':
                b[names.index(e)] = eps
        result = plan_grasp(grasp, elements_to_symmetric(b, 6))
        if not result.feasible and not result.culprits:
            raise PropertyFailure(f'infeasible without a culprit at eps={eps:.6g}')


def test_bug_reachable_tiny_target_reported_infeasible():
    z, eye = np.zeros(3), np.eye(3)
    grasp = Grasp('spatial', Pose.identity(), (
        Contact('c0', Pose(np.array([0.0, 500.0, 0.0]), eye), 'soft_finger'),
        Contact('c1', Pose(z, eye), 'frictionless', lower=np.zeros(1), upper=np.zeros(1))))
    k = np.array([6.36961687e-07, 2.69786714e-07, 4.09735239e-08, 1.6125e-08, 0.0])
    G = grasp_map_reference(grasp)
    desired = (G.T * k) @ G
    result = plan_grasp(grasp, 0.5 * (desired + desired.T))
    if not result.feasible:
        raise PropertyFailure(f'reported infeasible; springs {result.spring_vector}')


def test_bug_soft_finger_reachable_target_infeasible():
    R = np.array([[-1.0, -2.0, 2.0], [2.0, 1.0, 2.0], [-2.0, 2.0, 1.0]]) / 3.0
    grasp = Grasp('spatial', Pose.identity(), (
        Contact('c0', Pose(np.array([0.0, 0.0, 1e-3]), R), 'soft_finger',
                lower=np.zeros(4), upper=np.array([0.0, 0.0, 10.0, 10.0])),))
    G = grasp_map_reference(grasp)
    desired = (G.T * np.array([0.0, 0.0, 1.0, 1.0])) @ G
    result = plan_grasp(grasp, 0.5 * (desired + desired.T))
    if not result.feasible:
        raise PropertyFailure(f'reported infeasible; springs {result.spring_vector}')


def test_bug_tiny_preload_reported_feasible():
    # planar, one contact 1 nm from the centre with a preload of 1.5e-298 N (K_geo ~ 1.5e-307,
    # 1e-289 in the planner's scaled units; the target 0): a plan missing it was feasible, the
    # squares of the miss having underflowed in the residual's norm (0 <= tol)
    grasp = Grasp('planar', Pose.identity(), (
        Contact('c0', Pose(np.array([1e-9, 0.0, 0.0]), np.eye(3)), 'point_with_friction',
                force=np.array([1.46538777e-298, 0.0])),))
    result = plan_grasp(grasp, np.zeros((3, 3)))
    fixed = np.abs(result.fixed_stiffness).max()
    miss = max(abs(v) for v in result.residual.values())
    if fixed == 0.0 or (result.feasible and miss > 1e-6 * fixed):
        raise PropertyFailure(f'feasible with a miss of {miss:.6g} (fixed part {fixed:.6g})')


def _planar_contact(name, xy, angle, model='point_with_friction', **bounds):
    return Contact(name, Pose(np.array([xy[0], xy[1], 0.0]), rotation_about_z(angle)), model,
                   **{k: None if v is None else np.asarray(v, dtype=float)
                      for k, v in bounds.items()})


def _made_from(grasp, k):
    G = grasp_map_reference(grasp)
    desired = (G.T * np.asarray(k, dtype=float)) @ G
    return 0.5 * (desired + desired.T)


@pytest.mark.parametrize('center, contacts, k', [
    # two contacts 0.35 um apart (scaled cond(B) 9.6e5): daqp split the springs along the
    # nearly null direction (a 2e-7 miss on x_y and x_phi)
    (((0.0, 0.0), 0.0),
     (('c0', (0.05, 0.0), math.pi, {'upper': [10.0, 10.0]}),
      ('c1', (0.05, 3.5e-7), math.pi - 0.3, {'upper': [10.0, 10.0]})),
     [0.5e-6, 0.2e-6, 0.7e-6, 0.1e-6]),
    # two contacts 0.33 um apart (cond 9.3e5), every spring inside its bounds: daqp left
    # c1.y at 0
    (((0.0, 0.0), 0.0),
     (('c0', (-0.04829728329078046, -0.011997809738777378), -3.12530251518666,
       {'upper': [10.0, 10.0]}),
      ('c1', (-0.0482971671092259, -0.011998126302961928), -3.0819098265123146,
       {'upper': [10.0, 10.0]})),
     [7.060957727053007e-07, 1.9258445820028447e-09, 9.784401340319866e-07,
      1.712247175122472e-08]),
    # contacts 9 pm apart (cond 9.2e5) with c1.x at its lower bound 0: daqp gave c0.x and
    # c1.x half each (found by a fuzz search)
    (((5e-07, 3.2332231193813497e-07), 0.4047379003333207),
     (('c0', (5e-07, 3.2332231193813497e-07), 0.0,
       {'lower': [1.0, 1.0], 'upper': [1000001.0, 11.0]}),
      ('c1', (5.000086678980258e-07, 3.2332149384640644e-07), 0.0,
       {'lower': [0.0, 1.0], 'upper': [math.inf, 1.0]}),
      ('c2', (7.772865392660356e-07, 2.9715151210496037e-07), math.pi / 2,
       {'lower': [100.0], 'upper': [1100.0], 'model': 'frictionless'})),
     [5481.59, 1.0, 0.0, 1.0, 100.0]),
])
def test_bug_nearly_coincident_contacts_reachable_reported_infeasible(center, contacts, k):
    # bug 14: a full-rank problem of cond(B) above about 3e5 has an eigenvalue of daqp's
    # normal equations below its zero tolerance, so daqp solved it as if it were singular
    built = []
    for name, xy, angle, opts in contacts:
        opts = dict(opts)
        built.append(_planar_contact(name, xy, angle, opts.pop('model', 'point_with_friction'),
                                     **opts))
    (cx, cy), angle = center
    grasp = Grasp('planar', Pose(np.array([cx, cy, 0.0]), rotation_about_z(angle)),
                  tuple(built))
    assert _condition_scaled(grasp, None) < 1e6  # property 5 holds it to feasibility
    result = plan_grasp(grasp, _made_from(grasp, k))
    if not result.feasible:
        raise PropertyFailure('a target made from springs within the bounds was reported '
                              f'infeasible; springs {result.spring_vector}, made from {k}')


def test_bug_tiny_column_gives_an_infinite_spring():
    # bug 15: contacts 1e-82 m and 1e-9 m from the centre, x_x and y_y don't-care: c1.x
    # reaches the weighted elements only through entries of about 1e-270 of the others, and
    # daqp's infinity (1e30) in units of its column norm, or the polish's least-norm step,
    # was an infinite spring
    y = -1.3961542094516148e-101
    grasp = Grasp('planar', Pose(np.array([2.811401277871089e-82, y, 0.0]),
                                 rotation_about_z(1.6992002795e-313)), (
        _planar_contact('c0', (2.811401277871089e-82, y), 3.141592653589793e-300,
                        lower=[0.0, 0.0], upper=[0.0, 1e6]),
        _planar_contact('c1', (8.542968782722833e-10, y), 0.0),
        _planar_contact('c2', (-5.058620310498884e-10, y), 1.397419848571289,
                        lower=[0.0, 0.0], upper=[1000.0, 1e6]),
        _planar_contact('c3', (-5.453069999928858e-10, y), 2.6790242254401395),
        _planar_contact('c4', (8.344524979420505e-10, y), 1.6124584615926807, 'frictionless',
                        lower=[1.0], upper=[1001.0])))
    desired = np.array([[994413436370.8096, -35492781469.626114, 19.354455424526314],
                        [-35492781469.626114, 599964260003.497, 369.44487538366275],
                        [19.354455424526314, 369.44487538366275, 3.936505165053635e-07]])
    weights = np.array([[0.0, 2.0, 1.0], [2.0, 0.0, 1.0], [1.0, 1.0, 1e6]])
    result = plan_grasp(grasp, desired, weights)
    k = np.asarray(result.spring_vector)
    if not np.isfinite(k).all():
        raise PropertyFailure(f'non-finite spring: {k}')
    _check_plan_case({'grasp': grasp, 'desired': desired, 'weights': weights, 'lower': None,
                      'upper': None, 'invalid': False, 'reachable': False, 'kind': 'random'})


def test_bug_unbounded_spring_of_a_subnormal_column_is_finite():
    # bug 15 in the solver itself (the input above reaches only the polish's part of it): an
    # unbounded spring whose column is 1e-300 of the others, asked 1e10 through it; daqp's
    # infinity (1e30) in units of that column's norm was a spring of inf
    A = np.array([[1.0, 0.0, 3e-300], [0.0, 1.0, 0.0], [0.5, 0.2, 1e-300]])
    y = np.array([3e10, 1.0, 1e10])
    lo, hi = np.zeros(3), np.array([10.0, 10.0, np.inf])
    for k in (planning._box_lsq(A, y, lo, hi, None),
              planning.solve_springs(A, y, lo, hi, full_column_rank=True),
              planning.solve_springs(A, y, lo, hi)):
        if not (np.isfinite(k).all() and (k >= lo).all() and (k <= hi).all()):
            raise PropertyFailure(f'spring not finite or out of bounds: {k}')


def _torsions_at_the_centre(*more):
    """Two soft fingers at the centre of a frame turned by 1e-293 about y, then ``more``."""
    eps = 1e-293
    rotation = np.array([[1.0, 0.0, eps], [0.0, 1.0, 0.0], [-eps, 0.0, 1.0]])
    return Grasp('spatial', Pose(np.zeros(3), rotation), tuple(
        Contact(f'c{i}', Pose(np.zeros(3), np.eye(3)), 'soft_finger') for i in range(2)) + more)


@pytest.mark.filterwarnings('error::RuntimeWarning')
@pytest.mark.parametrize('asked, feasible', [(-1.5e15, True), (-3e15, False)])
def test_bug_springs_of_dont_care_elements_overflow_k_o(asked, feasible):
    # bug 16 (found by the long run): two soft fingers at the centre, the compliance frame
    # turned by 1e-293 about y, rz_rz don't-care: the torsion springs reach the weighted
    # rx_rz only through entries of 1e-293, so asking -3e15 there takes two springs of
    # 1.5e308, finite each, whose sum on rz_rz was an achieved K_o of inf; half of it fits
    grasp = _torsions_at_the_centre()
    weights = np.ones((6, 6))
    weights[5, 5] = 0.0
    desired = np.eye(6)
    desired[3, 5] = desired[5, 3] = asked
    result = plan_grasp(grasp, desired, weights)
    K = np.asarray(result.achieved_stiffness)
    if not np.isfinite(K).all():
        raise PropertyFailure(f'achieved not finite: {K}')
    assert result.feasible == feasible
    assert _check_plan_case({'grasp': grasp, 'desired': desired, 'weights': weights,
                             'lower': None, 'upper': None, 'invalid': False,
                             'reachable': False, 'kind': 'random'}) == (
        'feasible' if feasible else 'infeasible')


@pytest.mark.filterwarnings('error::RuntimeWarning')
@pytest.mark.parametrize('model', ['point_with_friction', 'soft_finger'])
@pytest.mark.parametrize('scale', [1.0, 1e6])
def test_bug_one_huge_spring_lets_a_worse_polish_through(model, scale):
    # bug 17 (found by the review of fix 16): bug 16's two soft fingers at the centre with
    # rz_rz don't-care, plus a contact off the centre; the target is made from k = scale on
    # every spring but the torsions. The proximal plan gives the torsions (columns of 1e-293)
    # springs of 1e289, and the polish's acceptance test, at 1e-12 of sigma max|k|, let
    # through a polish that left every other spring at 0: infeasible, the whole target missed
    grasp = _torsions_at_the_centre(
        Contact('p', Pose(np.array([0.05, 0.02, 0.03]), np.eye(3)), model))
    n_k = len(analyze_grasp(grasp).columns)
    k = np.full(n_k, scale)
    k[[3, 7]] = 0.0  # the torsions of c0 and c1
    desired = _made_from(grasp, k)
    weights = np.ones((6, 6))
    weights[5, 5] = 0.0
    result = plan_grasp(grasp, desired, weights)
    if not result.feasible:
        raise PropertyFailure('a target made from springs within the bounds was reported '
                              f'infeasible; springs {result.spring_vector}, made from {k}')
    assert _check_plan_case({'grasp': grasp, 'desired': desired, 'weights': weights,
                             'lower': None, 'upper': None, 'invalid': False,
                             'reachable': True, 'kind': 'reachable'}) == 'feasible'


@pytest.mark.filterwarnings('error::RuntimeWarning')
@pytest.mark.parametrize('upper', [None, 1.5e308])
def test_bug_lower_bounds_that_overflow_k_o_raise_input_error(upper):
    # bug 18 (found by the review of fix 16): lower bounds of 1e308 on two point contacts are
    # valid bounds whose springs alone overflow K_o; nnls raised a bare ValueError (no upper
    # bound), and the daqp path (with one) gave springs whose K_o was inf
    grasp = Grasp('spatial', Pose(np.zeros(3), np.eye(3)), tuple(
        Contact(f'c{i}', Pose(np.array([0.05 * i, 0.02, 0.0]), np.eye(3))) for i in range(2)))
    with pytest.raises(InputError, match='lower bounds of the springs'):
        plan_grasp(grasp, np.eye(6), lower=np.full(6, 1e308),
                   upper=None if upper is None else np.full(6, upper))


def test_rounding_asked_of_a_forced_zero_element_is_not_held_reachable():
    # one frictionless contact at the centre turned by pi - 1e-16 (normal along -x to
    # rounding: x_y of B is -5.7e-16, forced to zero), x_x don't-care, x_y and y_y weighted:
    # the target made from k = 100 asks x_y = -5.7e-14, which the planner named as forced to
    # zero (found by a fuzz search); the property must not call that reachable-infeasible.
    # Since the weighted target (all of it below 1e-13) is solved in its own units, the
    # planner reaches it: the spring gives that rounding too
    grasp = Grasp('planar', Pose(np.array([0.025, -0.023142783352274356, 0.0]), np.eye(3)), (
        _planar_contact('c0', (0.025, -0.023142783352274356), 3.1415926535897927,
                        'frictionless', lower=[100.0], upper=[1100.0]),))
    weights = np.array([[0.0, 0.5, 1e6], [0.5, 0.5, 1.0], [1e6, 1.0, 2.0]])
    desired = _made_from(grasp, [100.0])
    result = plan_grasp(grasp, desired, weights)
    assert result.feasible and result.classification['x_y'] == 'zero'
    assert_allclose(result.spring_vector, [100.0], rtol=1e-9)
    case = {'grasp': grasp, 'desired': desired, 'weights': weights, 'lower': None,
            'upper': None, 'invalid': False, 'reachable': True, 'kind': 'reachable'}
    assert _check_plan_case(case) == 'feasible'
    # the same target asked 1e-6 of its size off zero there is a real miss
    far = desired.copy()
    far[0, 1] = far[1, 0] = -1e-4
    with pytest.raises(PropertyFailure, match='reported infeasible'):
        _check_plan_case({**case, 'desired': far})


@pytest.mark.parametrize('scale', [1e-7, 1e-4, 1.0])
@pytest.mark.parametrize('seed', range(4))
def test_bug_tiny_target_with_an_upper_bound_reported_infeasible(scale, seed):
    # bug 20 (the long run after fix 19): three point contacts at the centre, one spring
    # bounded above (daqp's path), a target made from springs of 1e-12 to 3e-7: daqp's
    # absolute tolerances stopped 2e-6 (relative) short of it; a target below 1e-3 is now
    # solved in its own units. The same grasp at springs of 1 must plan alike
    rng = np.random.default_rng(seed)
    grasp = Grasp('spatial', Pose(np.zeros(3), np.eye(3)), tuple(
        Contact(f'c{i}', Pose(np.zeros(3), rotation_exp(rng.normal(size=3))),
                upper=np.array([0.0, 0.0, 10.0]) if i == 0 else None) for i in range(3)))
    k = np.concatenate([[0.0, 0.0, 0.0], 10.0 ** rng.uniform(-5.0, 0.0, 6)]) * scale
    result = plan_grasp(grasp, _made_from(grasp, k))
    if not result.feasible:
        raise PropertyFailure('a target made from springs within the bounds was reported '
                              f'infeasible; springs {result.spring_vector}, made from {k}')


def test_bug_tiny_target_in_its_own_units_keeps_a_subnormal_column_finite():
    # the review of fix 20: a target of 1e-10 solved in its own units needs 1e-10 / 1e-310
    # times 2^34 from a subnormal column, beyond the float range (nnls gave inf, then NaN);
    # such a solve is now dropped for the one in A's units, where the spring is 1e300
    import compliance_planner.planning as planning
    A = np.array([[1.0, 0.0], [0.0, 1e-310]])
    k = planning._box_lsq(A, np.array([1e-10, 1e-10]), np.zeros(2), np.full(2, np.inf), None)
    assert np.isfinite(k).all()
    assert_allclose(k, [1e-10, 1e300], rtol=1e-9)


def test_bug_tiny_target_in_its_own_units_keeps_a_capped_spring_out():
    # the review of fix 20: daqp caps an unbounded spring at 1e300 in the units it solves
    # in, so the scaled solve of a subnormal column (one spring bounded above: daqp) gave a
    # finite but capped spring, 0.71 of the target short; such a solve is dropped too
    import compliance_planner.planning as planning
    A = np.array([[1.0, 0.0], [0.0, 1e-310]])
    y = np.array([1e-10, 1e-10])
    k = planning._box_lsq(A, y, np.zeros(2), np.array([10.0, np.inf]), None)
    assert np.linalg.norm(A @ k - y) <= 1e-12 * np.linalg.norm(y)
