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

Fast path (the node plans at up to 1 kHz). When the requested rows of the scaled B have full
column rank the bounded least-squares minimizer is unique, so "most even" has nothing to
choose and the proximal term and polish are skipped: the same minimizer is computed directly.
Full rank is proven without an SVD by a Cholesky certificate, cond(B) <= ||R||_F ||R^-1||_F <=
1e6 with H = B^T B = R^T R (four orders of magnitude inside the rank threshold of 1e-10, so
the rank is the one the SVD would count); otherwise the rank comes from singular values as
before. With that factor, if cond <= 1e4, the unconstrained minimizer is solved on the normal
equations with one refinement step and kept when it lies within the bounds (then it is also
the bounded minimizer); else NNLS (no upper bounds) or daqp solves the box problem exactly.
Rank-deficient problems (e.g. 10 fingers, 30 springs for rank 20) keep proximal + polish. The
feasibility scale uses ||A||_F (free from H) where it used ||A||_2; they differ by at most
sqrt(rank), and only the 1e-8 tolerance depends on it.

Per-plan cost (each numpy or LAPACK call costs about a microsecond at these sizes, so the hot
path counts calls): what depends only on the sign pattern of the rows (the classification
mapping, the zero-row masks, the trace-row test) is cached per pattern (:func:`_row_classes`);
the default bounds are cached per spring count; a grasp without passive contacts, preloads or
bounds skips the fixed part (zero) and tests the box with one minimum; exactly symmetric,
finite inputs are recognized with one subtraction. These change no value: every result is
bit-for-bit the one of the straightforward computation.
"""

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
import functools
from functools import lru_cache
import math
from types import MappingProxyType
from typing import NamedTuple

from compliance_planner.errors import InputError, ShapeError
from compliance_planner.grasp import (
    contact_geometry, Grasp, grasp_length, grasp_map_from_geometry, grasp_structure,
    GraspStructure, spring_axes,
)
from compliance_planner.spatial import (
    check_finite, check_symmetric, element_names, elements_to_symmetric, FloatArray, Pose,
    symmetric_to_elements, upper_triangle_flat_index,
)
from compliance_planner.stiffness_mapping import (
    fingertip_stiffness, passive_stiffness, preload_stiffness, stiffness_mapping_matrix,
)
import numpy as np
import numpy.typing as npt
from scipy.linalg.lapack import dgesdd, dpotrf, dpotrs, dtrtri
from scipy.optimize import linprog, nnls

CLASSES = ('zero', 'positive', 'negative', 'free')

#: An entry of the scaled B smaller than this times the largest entry counts as zero.
CLASSIFICATION_RTOL = 1e-9
#: A plan is feasible when its weighted scaled residual is below this times the target's size.
FEASIBILITY_RTOL = 1e-8
#: Relative size of the proximal term that selects the most even springs.
PROXIMAL_RTOL = 1e-4


@lru_cache(maxsize=None)
def _row_exponents(space: str) -> FloatArray:
    """Return minus the number of rotational axes in each element (cached per space)."""
    rotational = {'rx', 'ry', 'rz', 'phi'}
    out = np.array([-float(sum(a in rotational for a in name.split('_')))
                    for name in element_names(space)])
    out.flags.writeable = False
    return out


def _row_scale(space: str, L: float) -> FloatArray:
    """Return s_e = L^-(number of rotational axes in element e), one per element."""
    return np.float64(L) ** _row_exponents(space)


def classify_rows(B_scaled: FloatArray, *, rtol: float = CLASSIFICATION_RTOL) -> list[str]:
    """
    Classify each element from the signs of its row of B (sections 3 and 4 of the paper).

    A row that is all zero forces the element to zero; a row whose nonzero entries share one
    sign makes it sign-fixed (``positive`` or ``negative``); mixed signs make it ``free``.

    :param B_scaled: B with rows scaled to common units, shape (n_e, n_k).
    :param rtol: entries below rtol times the largest magnitude count as zero.
    :return: one class per row.
    """
    return [CLASSES[c] for c in _class_codes(B_scaled, rtol).tolist()]


def _class_codes(B_scaled: FloatArray, rtol: float = CLASSIFICATION_RTOL
                 ) -> npt.NDArray[np.intp]:
    """Return 0 zero, 1 positive, 2 negative, 3 free per row (indices into CLASSES)."""
    if B_scaled.size == 0:
        return np.zeros(B_scaled.shape[0], dtype=np.intp)
    signs = _row_signs(B_scaled, rtol)
    n_e = B_scaled.shape[0]
    return signs[:n_e] + 2 * signs[n_e:]


def _row_signs(B_scaled: FloatArray, rtol: float = CLASSIFICATION_RTOL
               ) -> npt.NDArray[np.bool_]:
    """
    Return [positive, negative] per row, shape (2 n_e,), of a nonempty B_scaled.

    ``positive``: the row has an entry above rtol times the largest magnitude in B_scaled;
    ``negative``: it has one below minus that.
    """
    extremes = np.concatenate((B_scaled.max(axis=1), -B_scaled.min(axis=1)))
    return extremes > rtol * float(extremes.max())


class _RowClasses(NamedTuple):
    """
    Everything that follows from the class of each row alone (cached per pattern, read-only).

    A running node sees the same few patterns again and again, so the mapping of 21 names and
    the row masks are built once per pattern instead of once per plan.
    """

    classification: Mapping[str, str]
    zero_rows: npt.NDArray[np.bool_]
    any_zero: bool
    #: rows that are not forced zero, their count, and whether x_rx, y_ry, z_rz are all among
    #: them (spatial only; see :data:`_TRACE_ROWS`)
    nonzero_rows: npt.NDArray[np.bool_]
    n_nonzero: int
    trace_nonzero: bool


_ROW_CLASSES: dict = {}


def _row_classes(space: str, B_scaled: FloatArray) -> _RowClasses:
    """Return the (cached) classes of the rows of the scaled B (:func:`classify_rows`)."""
    n_e = B_scaled.shape[0]
    signs = _row_signs(B_scaled) if B_scaled.size else np.zeros(2 * n_e, dtype=bool)
    key = (space, signs.tobytes())
    rc = _ROW_CLASSES.get(key)
    if rc is not None:
        return rc
    codes = signs[:n_e] + 2 * signs[n_e:]
    zero = codes == 0
    nonzero = ~zero
    zero.flags.writeable = False
    nonzero.flags.writeable = False
    names = element_names(space)
    rc = _RowClasses(
        classification=MappingProxyType(dict(zip(names, [CLASSES[c] for c in codes.tolist()]))),
        zero_rows=zero, any_zero=bool(zero.any()), nonzero_rows=nonzero,
        n_nonzero=int(np.count_nonzero(nonzero)),
        trace_nonzero=space == 'spatial' and bool(np.all(nonzero[_TRACE_ROWS])))
    if len(_ROW_CLASSES) > 1024:  # bound the cache, as grasp_structure does
        _ROW_CLASSES.clear()
    _ROW_CLASSES[key] = rc
    return rc


def _singular_values(M: FloatArray) -> FloatArray:
    """Return the singular values of M, largest first (LAPACK gesdd, no vectors)."""
    if M.size == 0:
        return np.zeros(0)
    s, info = dgesdd(M, compute_uv=0)[1::2]
    if info != 0:  # pragma: no cover - gesdd fails only on NaN input
        return np.linalg.svd(M, compute_uv=False)
    return s


def _rank_of(s: FloatArray) -> int:
    """Return the numerical rank from singular values: those above 1e-10 of the largest."""
    if s.size == 0 or not s[0] > 0:
        return 0
    return int(np.count_nonzero(s > 1e-10 * s[0]))


def _rank(M: FloatArray) -> int:
    """Return the numerical rank of M with a tolerance relative to its largest singular value."""
    return _rank_of(_singular_values(M))


#: A Cholesky certificate of cond(M) <= this proves full column rank (the rank threshold is
#: 1e-10 of the largest singular value, four orders of magnitude away).
_CERTIFIED_COND = 1e6
#: Below this certified condition number the normal equations (plus one refinement step) are
#: accurate to about cond^2 eps^2 + cond eps, far inside the feasibility tolerance.
_NORMAL_EQUATIONS_COND = 1e4


class _Certificate(NamedTuple):
    """
    A proof that M (n_e, n_k) has full column rank, and the factor that solves with it.

    ``R`` is the upper Cholesky factor of H = M^T M. Since cond(M) = cond(R) <=
    ||R||_F ||R^-1||_F = ``cond_bound``, a bound below :data:`_CERTIFIED_COND` proves that every
    singular value of M exceeds 1e-6 of the largest, so the SVD rank test (1e-10) counts all
    n_k: the same rank, without the SVD.
    """

    R: FloatArray
    cond_bound: float
    frobenius: float


def _certify(M: FloatArray) -> _Certificate | None:
    """Return a full-column-rank certificate of M, or None when it cannot be given cheaply."""
    n_e, n_k = M.shape
    if n_k == 0 or n_k > n_e:
        return None
    H = M.T @ M
    R, info = dpotrf(H, lower=0, clean=1)
    if info != 0:
        return None
    R_inv, info = dtrtri(R, lower=0)
    if info != 0:
        return None
    frobenius_sq = float(H.trace())  # = ||M||_F^2 = ||R||_F^2
    frobenius = math.sqrt(frobenius_sq)
    r_inv = R_inv.ravel(order='K')  # a view (LAPACK returns Fortran order)
    cond_bound = math.sqrt(frobenius_sq * float(r_inv @ r_inv))
    if not cond_bound <= _CERTIFIED_COND:
        return None
    return _Certificate(R, cond_bound, frobenius)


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
    :ivar row_scale: s_e per element (1, 1/L, 1/L^2), shape (n_e,).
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
    return _analyze(grasp).analysis


class _Prepared(NamedTuple):
    """What a plan reuses from the analysis it builds (private)."""

    analysis: Analysis
    structure: GraspStructure
    R_all: FloatArray | None
    B_scaled: FloatArray
    rows: _RowClasses
    certificate: _Certificate | None
    zero_rows_negligible: bool


def _analyze(grasp: Grasp) -> _Prepared:
    """Return the analysis with the structure, geometry and scaled B it was built from."""
    st = grasp_structure(grasp)
    R_all, r_all = contact_geometry(grasp)
    G = grasp_map_from_geometry(grasp.space, st, R_all, r_all, st.planned)
    B = stiffness_mapping_matrix(G)
    L = grasp_length(grasp, r_all)
    s = _row_scale(grasp.space, L)
    Bs = B * s[:, None]
    rows = _row_classes(grasp.space, Bs)
    cert = _certify(Bs)
    rank = len(st.planned_names) if cert is not None else _rank(Bs)
    an = Analysis(space=grasp.space, axes=grasp.axes, elements=element_names(grasp.space),
                  columns=st.planned_names, B=B, classification=rows.classification,
                  rank=rank, length_scale=L, passive_columns=st.passive_names, row_scale=s)
    negligible = not rows.any_zero or _negligible_rows(Bs, rows.zero_rows)
    return _Prepared(an, st, R_all, Bs, rows, cert, negligible)


def _prepared_from(grasp: Grasp, an: Analysis) -> _Prepared:
    """Return the plan inputs for an analysis the caller computed."""
    zero = np.fromiter((v == 'zero' for v in an.classification.values()), dtype=bool,
                       count=len(an.elements))
    Bs = an.B * an.row_scale[:, None]
    negligible = _negligible_rows(Bs, zero)
    nonzero = ~zero
    rows = _RowClasses(an.classification, zero, bool(zero.any()), nonzero,
                       int(np.count_nonzero(nonzero)),
                       an.space == 'spatial' and bool(np.all(nonzero[_TRACE_ROWS])))
    return _Prepared(an, grasp_structure(grasp), None, Bs, rows,
                     _certify(Bs) if negligible else None, negligible)


def _bounds(grasp: Grasp, lower: FloatArray | None = None, upper: FloatArray | None = None,
            n_planned: int | None = None) -> tuple[FloatArray, FloatArray]:
    """Return per-spring bounds of the planned springs (default [0, inf))."""
    if lower is None and upper is None and all(
            c.lower is None and c.upper is None for c in grasp.contacts):
        n = len(grasp.spring_names(passive=False)) if n_planned is None else n_planned
        return np.zeros(n), np.full(n, np.inf)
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


@lru_cache(maxsize=64)
def _default_bounds(n_k: int) -> tuple[FloatArray, FloatArray]:
    """Return the default bounds [0, inf) of n_k springs (cached per n_k and read-only)."""
    lo, hi = np.zeros(n_k), np.full(n_k, np.inf)
    lo.flags.writeable = False
    hi.flags.writeable = False
    return lo, hi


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


def _interior_lsq(A: FloatArray, y: FloatArray, lo: FloatArray, hi: FloatArray,
                  R: FloatArray, *, default_box: bool = False) -> FloatArray | None:
    """
    Return the unconstrained least-squares k of A k = y if it lies within the bounds, else None.

    For A of full column rank the minimizer is unique, so when it is inside the box it is also
    the bounded minimizer. Solved on the normal equations with the Cholesky factor R of A^T A
    (from the rank certificate) and one step of iterative refinement; the caller uses it only
    when cond(A) <= 1e4. None sends the caller to the active-set solvers. ``default_box`` says
    that the bounds are [0, inf) (then one minimum tests them; a NaN fails it as well).
    """
    k = dpotrs(R, A.T @ y, lower=0)[0]
    k = k + dpotrs(R, A.T @ (y - A @ k), lower=0)[0]
    if default_box:
        return k if k.min() >= 0.0 else None
    if (k >= lo).all() and (k <= hi).all():
        return k
    return None


def solve_springs(A: FloatArray, y: FloatArray, lo: FloatArray, hi: FloatArray, *,
                  full_column_rank: bool = False) -> FloatArray:
    """
    Return the bounded least-squares springs of A k = y, the most even among equal residuals.

    :param A: weighted, row-scaled B, shape (n_e, n_k).
    :param y: weighted, row-scaled target, shape (n_e,).
    :param lo: lower bounds, shape (n_k,).
    :param hi: upper bounds, shape (n_k,), inf for none.
    :param full_column_rank: the caller knows that A has rank n_k (from its singular values):
        the bounded least-squares minimizer is then unique and is solved for directly, with no
        proximal term or polish.
    :return: springs, shape (n_k,), within the bounds.
    """
    n = A.shape[1]
    if n == 0:
        return np.zeros(0)
    if full_column_rank:
        return _box_lsq(A, y, lo, hi, None)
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
    K = np.asarray(K, dtype=float)
    # common case first: K - K^T is all zero exactly when K is finite (a NaN or an inf leaves a
    # NaN or an inf in it) and exactly symmetric, where (K + K^T) / 2 would return K itself
    if symmetric and K.shape == (n, n) and not (K - K.T).any():
        return K.copy()
    K = check_finite(field_name, K)
    if K.shape != (n, n):
        raise ShapeError(field_name, f'({n}, {n})', str(K.shape))
    if not symmetric:
        return K
    if (K == K.T).all():  # exactly symmetric: (K + K^T) / 2 would return K itself
        return K.copy()
    return check_symmetric(field_name, K)


def _fixed_stiffness(grasp: Grasp) -> FloatArray:
    """Return the passive plus (symmetric part of the) preload contribution to K_o."""
    if all(c.stiffness is None and c.force is None for c in grasp.contacts):
        return np.zeros((grasp.dim, grasp.dim))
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
    if weights is None:
        W = None
    else:
        W = _check_matrix('weights', weights, n)
        if (W < 0).any():
            raise InputError('weights', 'weights must be >= 0')
        if (W == 1.0).all():
            W = None  # the same as no weights; keeps the faster path
    prep = _analyze(grasp) if analysis is None else _prepared_from(grasp, analysis)
    an = prep.analysis
    n_k = len(an.columns)
    if lower is None and upper is None and all(
            c.stiffness is None and c.force is None and c.lower is None and c.upper is None
            for c in grasp.contacts):
        # the common grasp: no passive contacts, preloads or bounds (K_fixed = 0, k in [0, inf))
        default_box, has_fixed = True, False
        lo, hi = _default_bounds(n_k)
    else:
        default_box = False
        has_fixed = any(c.stiffness is not None or c.force is not None for c in grasp.contacts)
        lo, hi = _bounds(grasp, lower, upper, n_k)
    K_fixed = _fixed_stiffness(grasp) if has_fixed else np.zeros((n, n))
    # (without a fixed part b_fixed is zero: the subtractions and additions of it are skipped,
    # which changes no value)
    b_des = K_des.take(upper_triangle_flat_index(n))
    b_fixed = symmetric_to_elements(K_fixed) if has_fixed else None
    rows = prep.rows
    if W is None:
        sw = an.row_scale
        A = prep.B_scaled
        nonzero_rows = rows.nonzero_rows
        n_nonzero, trace_requested = rows.n_nonzero, rows.trace_nonzero
    else:
        w = W.take(upper_triangle_flat_index(n))
        sw = np.sqrt(w) * an.row_scale
        A = an.B * sw[:, None]
        nonzero_rows = (w > 0) & rows.nonzero_rows
        n_nonzero = int(np.count_nonzero(nonzero_rows))
        trace_requested = grasp.space == 'spatial' and bool(np.all(nonzero_rows[_TRACE_ROWS]))
    y = sw * (b_des - b_fixed) if has_fixed else sw * b_des
    # rank of the requested rows that are not forced zero: certified full by a Cholesky
    # factor when possible (the factor then also solves), else counted from singular values
    if W is None:
        negligible, cert = prep.zero_rows_negligible, prep.certificate
    else:
        negligible = not rows.any_zero or _negligible_rows(A, rows.zero_rows)
        cert = _certify(A) if negligible else None
    if cert is None and not negligible and n_nonzero:
        cert = _certify(A[nonzero_rows])
    if cert is not None:
        requested_rank, scale_A = n_k, cert.frobenius
    else:
        sv = _singular_values(A[nonzero_rows]) if n_nonzero else np.zeros(0)
        requested_rank, scale_A = _rank_of(sv), math.sqrt(float(sv @ sv))
    # springs can never break x_rx + y_ry + z_rz = 0 (eq. 11: d . (r x d) = 0 for every spring),
    # so asking all three costs one equation that no extra spring could supply
    structural = int(trace_requested)
    missing = max(0, n_nonzero - structural - requested_rank)
    unique = requested_rank == n_k
    k = None
    if negligible and cert is not None and cert.cond_bound <= _NORMAL_EQUATIONS_COND:
        k = _interior_lsq(A, y, lo, hi, cert.R, default_box=default_box)
    if k is None:
        k = solve_springs(A, y, lo, hi, full_column_rank=unique)
    achieved = an.B @ k
    if has_fixed:
        achieved += b_fixed
    residual = achieved - b_des
    if has_fixed:
        size = _norm(sw * b_des) + _norm(sw * b_fixed)
    else:
        size = _norm(y)  # y = sw * b_des here
    # every solver returns k within [lo, hi] and lo >= 0, so max |k| = max k
    k_max = float(k.max()) if n_k else 0.0
    size = max(size, scale_A * k_max)
    tol = FEASIBILITY_RTOL * size + 1e-300
    feasible = _norm(sw * residual) <= tol
    culprits: tuple[Culprit, ...] = ()
    if not feasible:
        culprits = tuple(_culprits(an, b_des, achieved, residual, sw, tol, lo, hi,
                                   np.zeros_like(b_des) if b_fixed is None else b_fixed,
                                   n_nonzero, requested_rank, missing))
    all_springs = _all_springs(grasp, k) if has_fixed else k
    ranges = None
    if with_ranges:
        ranges = MappingProxyType(element_ranges(grasp, analysis=an, lower=lower, upper=upper))
    return PlanResult(
        analysis=an, feasible=feasible, springs=MappingProxyType(dict(zip(an.columns,
                                                                          k.tolist()))),
        spring_vector=k,
        fingertip_stiffness=_LazyMapping(functools.partial(
            fingertip_stiffness, grasp, all_springs, R_all=prep.R_all,
            structure=prep.structure)),
        desired_stiffness=K_des, weights=np.ones((n, n)) if W is None else W,
        achieved_stiffness=elements_to_symmetric(achieved, n), fixed_stiffness=K_fixed,
        residual=MappingProxyType(dict(zip(an.elements, residual.tolist()))),
        culprits=culprits, requested_rank=requested_rank, missing_springs=missing,
        ranges=ranges)


class _LazyMapping(Mapping):
    """A read-only mapping built on first access (keeps per-contact 3x3s off the hot path)."""

    __slots__ = ('_build', '_data')

    def __init__(self, build) -> None:
        self._build = build
        self._data = None

    def _get(self) -> dict:
        if self._data is None:
            self._data = self._build()
            self._build = None
        return self._data

    def __getitem__(self, key):
        return self._get()[key]

    def __iter__(self):
        return iter(self._get())

    def __len__(self) -> int:
        return len(self._get())

    def __repr__(self) -> str:
        return repr(self._get())


def _norm(v: FloatArray) -> float:
    """Return the 2-norm of a vector (cheaper than numpy.linalg.norm on small vectors)."""
    return math.sqrt(float(v @ v))


def _negligible_rows(A: FloatArray, rows: npt.NDArray[np.bool_]) -> bool:
    """Return True when dropping these rows cannot move A's singular values beyond rounding."""
    if not rows.any():
        return True
    return float(np.abs(A[rows]).max()) <= 1e-13 * max(float(np.abs(A).max()), 1e-300)


def _all_springs(grasp: Grasp, k: FloatArray) -> FloatArray:
    """Return every spring (planned and passive) in the grasp's column order."""
    if all(c.stiffness is None for c in grasp.contacts):
        return k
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


#: Rows of x_rx, y_ry, z_rz among the 21 spatial elements (the trace of the coupling block).
_TRACE_ROWS = np.array([element_names('spatial').index(e) for e in ('x_rx', 'y_ry', 'z_rz')])


def _culprits(an: Analysis, b_des, achieved, residual, sw, tol, lo, hi, b_fixed,
              n_requested: int, requested_rank: int, missing: int) -> list[Culprit]:
    """Name the elements that the nearest plan misses, each with a reason."""
    out = []
    weighted = np.abs(sw * residual)
    threshold = max(tol, 1e-6 * float(np.max(weighted, initial=0.0)))
    trace_asked = trace_gap = 0.0
    if an.space == 'spatial':
        trace_asked = float(np.sum(b_des[_TRACE_ROWS]))
        trace_gap = float(np.sum(sw[_TRACE_ROWS] * (b_des - b_fixed)[_TRACE_ROWS]))
    for i in np.argsort(-weighted):
        if weighted[i] <= threshold:
            break
        e = an.elements[i]
        cls = an.classification[e]
        v = float(b_des[i])
        fixed = float(b_fixed[i])
        if i in _TRACE_ROWS and abs(trace_gap) > threshold:
            reason = (f'{e}: x_rx + y_ry + z_rz is zero for any springs (each spring acts along '
                      f'its own line, d . (r x d) = 0), but the asked values sum to '
                      f'{_fmt(trace_asked)}; {_fmt(v)} was asked, '
                      f'{_fmt(float(achieved[i]))} is the nearest')
        elif cls == 'zero' and abs(v - fixed) > 0:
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
            row = _classified_rows(an)[i]
            low = float(_element_extreme(row, lo, hi, +1)) + fixed
            high = float(-_element_extreme(row, lo, hi, -1)) + fixed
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


def _classified_rows(an: Analysis) -> FloatArray:
    """
    Return B with the entries that classification counts as zero set to exactly zero.

    Rounding leaves +-1e-16 in rows that are structurally zero (cos(pi), quaternions); over an
    unbounded box such an entry would turn an element forced to zero into (-inf, inf).
    """
    Bs = an.B * an.row_scale[:, None]
    if not Bs.size:
        return an.B
    tol = CLASSIFICATION_RTOL * float(np.abs(Bs).max())
    return np.where(np.abs(Bs) > tol, an.B, 0.0)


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
        B_clean = _classified_rows(an)
        for e in names:
            i = index[e]
            out[e] = (_element_extreme(B_clean[i], lo, hi, +1) + b_fixed[i],
                      -_element_extreme(B_clean[i], lo, hi, -1) + b_fixed[i])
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
