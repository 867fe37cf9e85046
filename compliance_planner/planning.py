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
Plannability and planning: classify the rows of B, solve K_oo = B K_ff with bounded K_ff.

Symbols: ``B`` (n_e, n_k) the mapping of the planned springs (eq. 10/11); ``K_ff`` (n_k,) the
planned spring stiffnesses; ``K_oo`` (n_e,) the unique elements of K_o. Passive contacts (the
pen's saddle, a virtual finger) and the preload term of eq. 4 are a fixed contribution
``K_fixed`` that is subtracted from the target first, so ``K_oo = B K_ff + K_fixed_oo``.

Rows of B mix units (N/m, N/rad, N*m/rad). They are compared and solved after scaling by
``s_e = L^-(number of rotational axes in element e)`` with L the grasp length (1, 1/L, 1/L^2),
which makes the rows dimensionally alike (condition number about 30 instead of 5e3).

Solve (docs/theory.md, "Solving"): weighted bounded least squares
``min || W^1/2 S (B K_ff - b) ||^2`` s.t. ``lower <= K_ff <= upper``; among the solutions of
equal residual it prefers the one of least norm, measured per column in units of that column's
contribution (the most even springs), by a small proximal term followed by an exact polish on
the free springs. Feasibility is decided on the residual with a tolerance, never with exact
equalities (an exact equality LP calls about 1 in 64 truly feasible random grasps infeasible).
"""

from dataclasses import dataclass, field
import math
from types import MappingProxyType
from typing import Mapping, Sequence

from compliance_planner.errors import InputError, ShapeError
from compliance_planner.grasp import Grasp, grasp_length, grasp_map, spring_axes
from compliance_planner.spatial import (
    element_names, elements_to_symmetric, FloatArray, Pose, symmetric_to_elements,
)
from compliance_planner.stiffness_mapping import (
    fingertip_stiffness, passive_stiffness, preload_stiffness, stiffness_mapping_matrix,
)
import numpy as np
from scipy.optimize import linprog, nnls

CLASSES = ('zero', 'positive', 'negative', 'free')

#: An entry of the scaled B smaller than this times the largest entry counts as zero.
CLASSIFICATION_RTOL = 1e-9
#: A plan is feasible when its weighted scaled residual is below this times the target's size.
FEASIBILITY_RTOL = 1e-8
#: Relative size of the proximal term that selects the most even springs.
PROXIMAL_RTOL = 1e-4


def _row_scale(space: str, L: float) -> FloatArray:
    """Return s_e = L^-(number of rotational axes in element e), one per element."""
    rotational = {'rx', 'ry', 'rz', 'phi'}
    return np.array([L ** -sum(a in rotational for a in name.split('_'))
                     for name in element_names(space)])


def classify_rows(B_scaled: FloatArray, *, rtol: float = CLASSIFICATION_RTOL) -> list[str]:
    """
    Classify each element from the signs of its row of B (sections 3 and 4 of the paper).

    A row that is all zero forces the element to zero; a row whose nonzero entries share one
    sign makes it sign-fixed (``positive`` or ``negative``); mixed signs make it ``free``.

    :param B_scaled: B with rows scaled to common units, shape (n_e, n_k).
    :param rtol: entries below rtol times the largest magnitude count as zero.
    :return: one class per row.
    """
    if B_scaled.size == 0:
        return ['zero'] * B_scaled.shape[0]
    tol = rtol * float(np.max(np.abs(B_scaled)))
    pos = np.any(B_scaled > tol, axis=1)
    neg = np.any(B_scaled < -tol, axis=1)
    return ['free' if p and n else 'positive' if p else 'negative' if n else 'zero'
            for p, n in zip(pos, neg)]


def _rank(M: FloatArray) -> int:
    """Return the numerical rank of M with a tolerance relative to its largest singular value."""
    if M.size == 0:
        return 0
    s = np.linalg.svd(M, compute_uv=False)
    return int(np.sum(s > 1e-10 * s[0])) if s[0] > 0 else 0


@dataclass(frozen=True)
class Analysis:
    """
    Structure of a grasp: B, the class of every element and the rank.

    :ivar space: ``'spatial'`` or ``'planar'``.
    :ivar axes: operational axes, linear first.
    :ivar elements: element names (rows of B).
    :ivar columns: planned spring names (columns of B).
    :ivar B: stiffness mapping matrix of the planned springs, shape (n_e, n_k).
    :ivar classification: element -> ``zero``, ``positive``, ``negative`` or ``free``.
    :ivar rank: numerical rank of the scaled B.
    :ivar length_scale: L used to scale rows, m.
    :ivar passive_columns: springs of passive contacts (not planned).
    """

    space: str
    axes: tuple[str, ...]
    elements: tuple[str, ...]
    columns: tuple[str, ...]
    B: FloatArray
    classification: Mapping[str, str]
    rank: int
    length_scale: float
    passive_columns: tuple[str, ...] = ()
    row_scale: FloatArray = field(default=None, repr=False, compare=False)

    def to_dict(self) -> dict:
        """Return the JSON fields of ``compliance-planner analyze``."""
        return {'space': self.space, 'axes': list(self.axes), 'elements': list(self.elements),
                'columns': list(self.columns), 'B': self.B.tolist(),
                'classification': dict(self.classification), 'rank': self.rank,
                'passive_columns': list(self.passive_columns),
                'length_scale': self.length_scale}


def analyze_grasp(grasp: Grasp) -> Analysis:
    """
    Build B for the planned springs and classify every element (eq. 10/11).

    :param grasp: the grasp.
    :return: the analysis.
    """
    G = grasp_map(grasp, passive=False)
    B = stiffness_mapping_matrix(G)
    L = grasp_length(grasp)
    s = _row_scale(grasp.space, L)
    Bs = B * s[:, None]
    names = element_names(grasp.space)
    classes = classify_rows(Bs)
    return Analysis(space=grasp.space, axes=grasp.axes, elements=names,
                    columns=grasp.spring_names(passive=False), B=B,
                    classification=MappingProxyType(dict(zip(names, classes))),
                    rank=_rank(Bs), length_scale=L,
                    passive_columns=grasp.spring_names(passive=True), row_scale=s)


def _bounds(grasp: Grasp, lower: FloatArray | None = None, upper: FloatArray | None = None
            ) -> tuple[FloatArray, FloatArray]:
    """Return per-spring bounds of the planned springs (default [0, inf))."""
    lo, hi = [], []
    for c in grasp.contacts:
        if c.passive:
            continue
        n = len(spring_axes(grasp.space, c.model))
        lo.append(np.zeros(n) if c.lower is None else np.asarray(c.lower, dtype=float))
        hi.append(np.full(n, np.inf) if c.upper is None else np.asarray(c.upper, dtype=float))
    lo_v = np.concatenate(lo) if lo else np.zeros(0)
    hi_v = np.concatenate(hi) if hi else np.zeros(0)
    if lower is not None:
        lo_v = np.maximum(lo_v, np.asarray(lower, dtype=float))
    if upper is not None:
        hi_v = np.minimum(hi_v, np.asarray(upper, dtype=float))
    if np.any(lo_v < 0) or np.any(hi_v < lo_v) or np.any(np.isnan(lo_v)) or np.any(
            np.isnan(hi_v)):
        bad = int(np.argmax((lo_v < 0) | (hi_v < lo_v) | np.isnan(lo_v) | np.isnan(hi_v)))
        name = grasp.spring_names(passive=False)[bad]
        raise InputError(f'bounds of {name}',
                         f'need 0 <= min <= max, got [{lo_v[bad]}, {hi_v[bad]}]')
    return lo_v, hi_v


def _box_lsq(A: FloatArray, y: FloatArray, lo: FloatArray, hi: FloatArray,
             reg: FloatArray | None) -> FloatArray:
    """
    Solve min ||A k - y||^2 + ||reg * k||^2 subject to lo <= k <= hi.

    NNLS on the shifted variable when there are no upper bounds, else a box-constrained active
    set on the normal equations (daqp, falling back to scipy's BVLS).
    """
    n = A.shape[1]
    if reg is not None:
        A = np.vstack([A, np.diag(reg)])
        y = np.concatenate([y, np.zeros(n)])
    if not np.any(np.isfinite(hi)):
        z, _ = nnls(A, y - A @ lo, maxiter=50 * max(n, 1))
        return lo + z
    try:
        import daqp
        H = A.T @ A
        H = 0.5 * (H + H.T)
        f = -(A.T @ y)
        x, _, flag, _ = daqp.solve(H, f, np.zeros((0, n)), np.where(np.isfinite(hi), hi, 1e30),
                                   lo.copy(), np.zeros(n, dtype=np.int32))
        if flag == 1:
            return np.clip(np.asarray(x, dtype=float), lo, hi)
    except ImportError:  # pragma: no cover - daqp is a declared dependency
        pass
    from scipy.optimize import lsq_linear
    res = lsq_linear(A, y, bounds=(lo, np.where(np.isfinite(hi), hi, np.inf)), method='bvls')
    return np.clip(res.x, lo, hi)


def solve_springs(A: FloatArray, y: FloatArray, lo: FloatArray, hi: FloatArray) -> FloatArray:
    """
    Return the bounded least-squares springs of A k = y, the most even among equal residuals.

    :param A: weighted, row-scaled B, shape (n_e, n_k).
    :param y: weighted, row-scaled target, shape (n_e,).
    :param lo: lower bounds, shape (n_k,).
    :param hi: upper bounds, shape (n_k,), inf for none.
    :return: springs, shape (n_k,), within the bounds.
    """
    n = A.shape[1]
    if n == 0:
        return np.zeros(0)
    col = np.linalg.norm(A, axis=0)
    col = np.where(col > 0, col, 1.0)
    sigma = float(np.max(col))
    # proximal term: least norm in units of each column's contribution (most even springs)
    k_reg = _box_lsq(A, y, lo, hi, PROXIMAL_RTOL * sigma * col / sigma)
    candidates = [k_reg]
    # exact polish on the springs strictly inside their bounds: min-norm least squares
    span = np.maximum(np.abs(k_reg), 1.0)
    free = (k_reg > lo + 1e-12 * span) & (k_reg < hi - 1e-12 * span)
    if np.any(free):
        k_pol = k_reg.copy()
        k_pol[~free] = np.where(np.abs(k_reg[~free] - lo[~free]) <= np.abs(
            k_reg[~free] - hi[~free]), lo[~free], hi[~free])
        rhs = y - A[:, ~free] @ k_pol[~free]
        z, *_ = np.linalg.lstsq(A[:, free] / col[free], rhs, rcond=1e-12)
        k_pol[free] = z / col[free]
        slack = 1e-9 * np.maximum(np.abs(k_pol), 1.0)
        if np.all(k_pol >= lo - slack) and np.all(k_pol <= hi + slack):
            candidates.insert(0, np.clip(k_pol, lo, hi))
    residuals = [float(np.linalg.norm(A @ k - y)) for k in candidates]
    best = min(residuals)
    scale = float(np.linalg.norm(y)) + sigma * float(np.max(np.abs(k_reg), initial=0.0))
    if residuals[0] <= best + 1e-12 * max(scale, 1e-300):
        return candidates[0]
    # the polish left the bounds and the proximal term costs residual: take the exact optimum
    k_exact = _box_lsq(A, y, lo, hi, None)
    return k_exact if np.linalg.norm(A @ k_exact - y) < best else candidates[int(
        np.argmin(residuals))]


@dataclass(frozen=True)
class Culprit:
    """
    An element that the plan could not reach, with the reason.

    :ivar element: element name.
    :ivar desired: asked value.
    :ivar achieved: value of the nearest plan.
    :ivar classification: class of the element.
    :ivar reason: a sentence for a person.
    """

    element: str
    desired: float
    achieved: float
    classification: str
    reason: str

    def to_dict(self) -> dict:
        """Return the JSON form."""
        return {'element': self.element, 'desired': self.desired, 'achieved': self.achieved,
                'classification': self.classification, 'reason': self.reason}


@dataclass(frozen=True)
class PlanResult:
    """
    A plan: springs for a desired K_o, what it achieves and, when infeasible, why.

    The attributes carry the names of the JSON fields of ``compliance-planner plan``.

    :ivar analysis: the grasp's :class:`Analysis` (its fields are also attributes here).
    :ivar feasible: True when the weighted residual is within tolerance.
    :ivar springs: planned spring name -> stiffness, N/m (N*m/rad for ``tz``).
    :ivar spring_vector: the same, shape (n_k,), in column order.
    :ivar fingertip_stiffness: contact -> {'compliance_frame': 3x3, 'contact_frame': 3x3}.
    :ivar desired_stiffness: K_o asked, shape (n, n).
    :ivar weights: element weights used, shape (n, n).
    :ivar achieved_stiffness: K_o achieved (passive and preload included), shape (n, n).
    :ivar fixed_stiffness: the passive plus preload contribution, shape (n, n).
    :ivar residual: element -> achieved - desired.
    :ivar culprits: elements not reached, with reasons (empty when feasible).
    :ivar requested_rank: rank of the rows of B with nonzero weight that are not forced zero.
    :ivar missing_springs: independent springs missing to set the requested elements freely.
    :ivar ranges: element -> (min, max) when asked for, else None.
    """

    analysis: Analysis
    feasible: bool
    springs: Mapping[str, float]
    spring_vector: FloatArray
    fingertip_stiffness: Mapping[str, Mapping[str, FloatArray]]
    desired_stiffness: FloatArray
    weights: FloatArray
    achieved_stiffness: FloatArray
    fixed_stiffness: FloatArray
    residual: Mapping[str, float]
    culprits: tuple[Culprit, ...]
    requested_rank: int
    missing_springs: int
    ranges: Mapping[str, tuple[float, float]] | None = None

    def __getattr__(self, name: str):
        """Expose the analysis fields (space, elements, B, ...) as attributes."""
        if name != 'analysis' and name in Analysis.__dataclass_fields__:
            return getattr(self.analysis, name)
        raise AttributeError(name)

    def to_dict(self) -> dict:
        """Return the JSON fields of ``compliance-planner plan``."""
        out = self.analysis.to_dict()
        out.update({
            'feasible': self.feasible,
            'springs': dict(self.springs),
            'fingertip_stiffness': {
                name: {frame: m.tolist() for frame, m in frames.items()}
                for name, frames in self.fingertip_stiffness.items()},
            'desired_stiffness': self.desired_stiffness.tolist(),
            'achieved_stiffness': self.achieved_stiffness.tolist(),
            'residual': dict(self.residual),
            'culprits': [c.to_dict() for c in self.culprits],
            'requested_rank': self.requested_rank,
            'missing_springs': self.missing_springs,
        })
        if self.ranges is not None:
            out['ranges'] = {k: [_json_float(v[0]), _json_float(v[1])]
                             for k, v in self.ranges.items()}
        return out


def _json_float(v: float) -> float | None:
    """Return v, or None for an infinite bound (JSON has no inf)."""
    return float(v) if math.isfinite(v) else None


def _check_matrix(field_name: str, K, n: int, *, symmetric: bool = True) -> FloatArray:
    """Return K as an (n, n) float array, checking shape, finiteness and symmetry."""
    from compliance_planner.spatial import check_finite, check_symmetric
    K = check_finite(field_name, K)
    if K.shape != (n, n):
        raise ShapeError(field_name, f'({n}, {n})', str(K.shape))
    return check_symmetric(field_name, K) if symmetric else K


def _fixed_stiffness(grasp: Grasp) -> FloatArray:
    """Return the passive plus (symmetric part of the) preload contribution to K_o."""
    K_geo = preload_stiffness(grasp)
    return passive_stiffness(grasp) + 0.5 * (K_geo + K_geo.T)


def plan_grasp(grasp: Grasp, desired: FloatArray | None = None,
               weights: FloatArray | None = None, *, lower: FloatArray | None = None,
               upper: FloatArray | None = None, with_ranges: bool = False,
               analysis: Analysis | None = None) -> PlanResult:
    """
    Plan K_ff >= 0 (within bounds) so that B K_ff + K_fixed matches the desired K_o (eq. 10).

    :param grasp: the grasp.
    :param desired: desired K_o, shape (n, n), symmetric, compliance frame; default the grasp's.
    :param weights: element weights, shape (n, n) symmetric, >= 0, 0 = don't care; default the
        grasp's, else all 1.
    :param lower: extra lower bounds per planned spring (combined with the contacts' own).
    :param upper: extra upper bounds per planned spring, e.g. from joint limits.
    :param with_ranges: also compute every element's achievable range.
    :param analysis: a precomputed :func:`analyze_grasp` of this grasp.
    :return: the plan.
    :raises InputError: when no desired stiffness is given or an input is invalid.
    """
    n = grasp.dim
    if desired is None:
        desired = grasp.desired_stiffness
    if desired is None:
        raise InputError('desired_stiffness', 'plan needs a desired stiffness')
    K_des = _check_matrix('desired_stiffness', desired, n)
    if weights is None:
        weights = grasp.weights
    W = np.ones((n, n)) if weights is None else _check_matrix('weights', weights, n)
    if np.any(W < 0):
        raise InputError('weights', 'weights must be >= 0')
    an = analysis if analysis is not None else analyze_grasp(grasp)
    lo, hi = _bounds(grasp, lower, upper)
    K_fixed = _fixed_stiffness(grasp)
    b_des = symmetric_to_elements(K_des)
    b_fixed = symmetric_to_elements(K_fixed)
    w = symmetric_to_elements(W)
    sw = np.sqrt(w) * an.row_scale
    A = an.B * sw[:, None]
    y = sw * (b_des - b_fixed)
    k = solve_springs(A, y, lo, hi)
    achieved = an.B @ k + b_fixed
    residual = achieved - b_des
    size = float(np.linalg.norm(sw * b_des)) + float(np.linalg.norm(sw * b_fixed))
    size = max(size, float(np.linalg.norm(A, ord=2) * np.max(np.abs(k), initial=0.0)))
    tol = FEASIBILITY_RTOL * size + 1e-300
    feasible = bool(np.linalg.norm(sw * residual) <= tol)
    requested = w > 0
    nonzero_rows = requested & np.array([an.classification[e] != 'zero' for e in an.elements])
    requested_rank = _rank(A[nonzero_rows]) if np.any(nonzero_rows) else 0
    missing = max(0, int(np.sum(nonzero_rows)) - requested_rank)
    culprits: list[Culprit] = []
    if not feasible:
        culprits = _culprits(an, b_des, achieved, residual, sw, tol, lo, hi, b_fixed,
                             int(np.sum(nonzero_rows)), requested_rank, missing)
    springs = dict(zip(an.columns, (float(v) for v in k)))
    all_springs = _all_springs(grasp, k)
    ranges = None
    if with_ranges:
        ranges = element_ranges(grasp, analysis=an, lower=lower, upper=upper)
    return PlanResult(
        analysis=an, feasible=feasible, springs=MappingProxyType(springs), spring_vector=k,
        fingertip_stiffness=MappingProxyType(fingertip_stiffness(grasp, all_springs)),
        desired_stiffness=K_des, weights=W,
        achieved_stiffness=elements_to_symmetric(achieved, n), fixed_stiffness=K_fixed,
        residual=MappingProxyType(dict(zip(an.elements, (float(v) for v in residual)))),
        culprits=tuple(culprits), requested_rank=requested_rank, missing_springs=missing,
        ranges=None if ranges is None else MappingProxyType(ranges))


def _all_springs(grasp: Grasp, k: FloatArray) -> FloatArray:
    """Return every spring (planned and passive) in the grasp's column order."""
    out = []
    i = 0
    for c in grasp.contacts:
        size = len(spring_axes(grasp.space, c.model))
        if c.passive:
            out.append(np.asarray(c.stiffness, dtype=float))
        else:
            out.append(k[i:i + size])
            i += size
    return np.concatenate(out) if out else np.zeros(0)


def _fmt(v: float) -> str:
    """Format a stiffness value for a sentence."""
    return f'{v:.6g}'


def _culprits(an: Analysis, b_des, achieved, residual, sw, tol, lo, hi, b_fixed,
              n_requested: int, requested_rank: int, missing: int) -> list[Culprit]:
    """Name the elements that the nearest plan misses, each with a reason."""
    out = []
    weighted = np.abs(sw * residual)
    threshold = max(tol, 1e-6 * float(np.max(weighted, initial=0.0)))
    for i in np.argsort(-weighted):
        if weighted[i] <= threshold:
            break
        e = an.elements[i]
        cls = an.classification[e]
        v = float(b_des[i])
        fixed = float(b_fixed[i])
        if cls == 'zero' and abs(v - fixed) > 0:
            if fixed == 0.0:
                reason = f'{e} is forced to zero with these contacts; {_fmt(v)} was asked'
            else:
                reason = (f'{e} is fixed at {_fmt(fixed)} by the passive contacts and preloads; '
                          f'{_fmt(v)} was asked')
        elif cls == 'positive' and v < fixed:
            reason = f'{e} can only be positive with these contacts; {_fmt(v)} was asked'
            if fixed != 0.0:
                reason = (f'{e} can only be at least {_fmt(fixed)} with these contacts; '
                          f'{_fmt(v)} was asked')
        elif cls == 'negative' and v > fixed:
            reason = f'{e} can only be negative with these contacts; {_fmt(v)} was asked'
            if fixed != 0.0:
                reason = (f'{e} can only be at most {_fmt(fixed)} with these contacts; '
                          f'{_fmt(v)} was asked')
        else:
            low = float(_element_extreme(an.B[i], lo, hi, +1)) + fixed
            high = float(-_element_extreme(an.B[i], lo, hi, -1)) + fixed
            if v < low - 1e-9 * max(abs(low), 1.0) or v > high + 1e-9 * max(abs(high), 1.0):
                reason = (f'{e} can only reach [{_fmt(low)}, {_fmt(high)}] within the spring '
                          f'bounds; {_fmt(v)} was asked')
            elif missing > 0:
                reason = (f'{e} cannot be set independently of the other requested elements: '
                          f'{n_requested} requested elements need {n_requested} independent '
                          f'springs, these contacts give {requested_rank} ({missing} missing); '
                          f'{_fmt(v)} was asked, {_fmt(float(achieved[i]))} is the nearest')
            else:
                reason = (f'{e} conflicts with the other requested elements under '
                          f'K_ff >= 0 and the spring bounds; {_fmt(v)} was asked, '
                          f'{_fmt(float(achieved[i]))} is the nearest')
        out.append(Culprit(e, v, float(achieved[i]), cls, reason))
    return out


def _element_extreme(row: FloatArray, lo: FloatArray, hi: FloatArray, sign: int) -> float:
    """Return min over the box of sign * row . k (separable: each k at a bound)."""
    c = sign * row
    pos, neg = c > 0, c < 0
    return float(np.sum(c[pos] * lo[pos]) + np.sum(c[neg] * hi[neg]))


def element_ranges(grasp: Grasp, *, analysis: Analysis | None = None,
                   lower: FloatArray | None = None, upper: FloatArray | None = None,
                   hold: Mapping[str, float] | None = None,
                   elements: Sequence[str] | None = None) -> dict[str, tuple[float, float]]:
    """
    Return the achievable [min, max] of elements over springs within their bounds.

    :param grasp: the grasp.
    :param analysis: a precomputed analysis.
    :param lower: extra lower bounds per planned spring.
    :param upper: extra upper bounds per planned spring.
    :param hold: other elements held at these values (element -> value) while one varies;
        held elements are matched to a relative tolerance of 1e-9 of the grasp's scale.
    :param elements: which elements (default all).
    :return: element -> (min, max); +-inf where unbounded, nan where the held values are
        infeasible.
    """
    an = analysis if analysis is not None else analyze_grasp(grasp)
    lo, hi = _bounds(grasp, lower, upper)
    b_fixed = symmetric_to_elements(_fixed_stiffness(grasp))
    names = list(an.elements if elements is None else elements)
    index = {e: i for i, e in enumerate(an.elements)}
    for e in list(names) + list(hold or {}):
        if e not in index:
            raise InputError('element', f'unknown element {e!r}; known: {", ".join(an.elements)}')
    out: dict[str, tuple[float, float]] = {}
    if not hold:
        for e in names:
            i = index[e]
            out[e] = (_element_extreme(an.B[i], lo, hi, +1) + b_fixed[i],
                      -_element_extreme(an.B[i], lo, hi, -1) + b_fixed[i])
        return out
    s = an.row_scale
    held = [index[e] for e in hold]
    target = np.array([hold[an.elements[j]] - b_fixed[j] for j in held])
    A_eq = an.B[held] * s[held, None]
    b_eq = target * s[held]
    scale = max(float(np.max(np.abs(b_eq), initial=0.0)), 1.0)
    tol = 1e-9 * scale
    A_ub = np.vstack([A_eq, -A_eq])
    b_ub = np.concatenate([b_eq + tol, -(b_eq - tol)])
    bounds = list(zip(lo, [None if not math.isfinite(h) else h for h in hi]))
    for e in names:
        i = index[e]
        if i in held:
            out[e] = (hold[e], hold[e])
            continue
        vals = []
        for sign in (+1, -1):
            res = linprog(sign * an.B[i], A_ub=A_ub, b_ub=b_ub, bounds=bounds, method='highs')
            if res.status == 3:
                vals.append(-sign * math.inf)
            elif res.status != 0:
                vals.append(math.nan)
            else:
                vals.append(sign * res.fun + b_fixed[i])
        out[e] = (vals[0], vals[1])
    return out


@dataclass(frozen=True)
class CenterCandidate:
    """
    One candidate compliance centre of a scan.

    :ivar position: centre position in the grasp's reference frame, m.
    :ivar feasible: whether the desired stiffness is plannable about this centre.
    :ivar culprits: elements that are not.
    :ivar classification: element -> class about this centre.
    """

    position: FloatArray
    feasible: bool
    culprits: tuple[Culprit, ...]
    classification: Mapping[str, str]

    def to_dict(self) -> dict:
        """Return the JSON form."""
        return {'position': self.position.tolist(), 'feasible': self.feasible,
                'culprits': [c.to_dict() for c in self.culprits],
                'classification': dict(self.classification)}


def scan_centers(grasp: Grasp, positions: FloatArray, desired: FloatArray | None = None,
                 weights: FloatArray | None = None) -> list[CenterCandidate]:
    """
    Plan the same desired K_o about each candidate centre (the paper's O_0 versus O_1).

    The desired stiffness is read in each candidate's frame, which keeps the grasp's
    compliance-frame orientation; only the position moves.

    :param grasp: the grasp.
    :param positions: candidate centres, shape (n_candidates, 3) (planar: (n, 2)), m, in the
        grasp's reference frame (a line or grid the user gives).
    :param desired: desired K_o (default the grasp's).
    :param weights: element weights (default the grasp's).
    :return: one entry per candidate, in order.
    """
    P = np.atleast_2d(np.asarray(positions, dtype=float))
    out = []
    for p in P:
        pos = np.zeros(3)
        pos[:p.size] = p
        g = grasp.with_center(Pose(pos, grasp.center.rotation))
        result = plan_grasp(g, desired, weights)
        out.append(CenterCandidate(pos[:p.size].copy(), result.feasible, result.culprits,
                                   result.classification))
    return out
