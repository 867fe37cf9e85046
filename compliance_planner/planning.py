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

Feasibility tolerance: a plan is feasible when ``||W^1/2 S r|| <= 1e-8 * max(||W^1/2 S b_des||,
||W^1/2 S b_achieved||, ||W^1/2 S b_fixed||)`` (plus 1e-300), all in the same weighted, scaled
units; with weights also ``|| |A| K_ff ||`` (the springs' contributions before they cancel,
which the diagonals bound when every weight is 1). It never uses a norm of A: one large column
(a soft finger's torsion, scaled by 1/L^2 in a small grasp) would inflate it. An infeasible
plan names its culprits in order of weighted residual (to 1e-9 of the largest; ties in element
order), at least enough of them for the rest to be within the tolerance (never none).

Rounding at the bounds: a spring that the solver leaves within rounding of a bound (its
contribution within :data:`SNAP_RTOL` of the largest spring's) is put at that bound, so that
springs the plan puts at a bound are exactly there on any machine's BLAS.

Box solves: springs fixed by their bounds (lo == hi) are substituted out; daqp solves in units
of each column's norm, with one step of iterative refinement (it works on the normal
equations); the polish of the proximal solution counts a spring as free relative to the
problem's spring scale, and when its step leaves the bounds walks to them instead of giving up.

Inputs: a grasp built in code is checked for NaN and inf where it costs nothing on the hot path
(B and the fixed part are tested; :func:`~compliance_planner.grasp.check_grasp_finite` then
names the field). Bounds must be 0 <= min <= max with a finite min, of one per planned spring
(or a scalar). A grasp without planned springs (no contacts, or only passive ones) plans no
springs: achieved = the fixed part, feasible when that is the desired stiffness, culprits
otherwise.

Fast path (the node plans at up to 1 kHz). When the requested rows of the scaled B have full
column rank the bounded least-squares minimizer is unique, so "most even" has nothing to
choose and the proximal term and polish are skipped: the same minimizer is computed directly.
Full rank is proven without an SVD by a Cholesky certificate, cond(B) <= ||R||_F ||R^-1||_F <=
1e6 with H = B^T B = R^T R (four orders of magnitude inside the rank threshold of 1e-10, so
the rank is the one the SVD would count); otherwise the rank comes from singular values as
before. With that factor, if cond <= 1e4, the unconstrained minimizer is solved on the normal
equations with one refinement step and kept when it lies within the bounds (then it is also
the bounded minimizer); else NNLS (no upper bounds) or daqp solves the box problem exactly.
Rank-deficient problems (e.g. 10 fingers, 30 springs for rank 20) keep proximal + polish.

Per-plan cost (each numpy or LAPACK call costs about a microsecond at these sizes, so the hot
path counts calls): what depends only on the sign pattern of the rows (the classification
mapping, the zero-row masks, the trace-row test) is cached per pattern (:func:`_row_classes`);
the default bounds are cached per spring count; a grasp without passive contacts, preloads or
bounds skips the fixed part (zero) and tests the box with one minimum; exactly symmetric,
finite inputs are recognized with one subtraction. The row classes are looked up by the
entries' sign pattern (two comparisons, no row reductions); G is built for all contact axes at
once; the frozen results are filled without their generated ``__init__`` (:func:`_construct`)
and the per-element residual mapping is built on first access. These change no value: every
result is bit-for-bit the one of the straightforward computation.
"""

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
import functools
from functools import lru_cache
import math
from types import MappingProxyType
from typing import NamedTuple, ParamSpec, TypeVar

from compliance_planner.errors import InputError, ShapeError
from compliance_planner.grasp import (
    check_grasp_finite, contact_geometry, Grasp, grasp_length, grasp_map_from_geometry,
    grasp_structure, GraspStructure, spring_axes,
)
from compliance_planner.spatial import (
    check_finite, check_symmetric, element_names, float_array, FloatArray, negative_weight, Pose,
    symmetric_gather_index, symmetric_to_elements, upper_triangle_flat_index,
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
#: A plan is feasible when its weighted scaled residual is below this times the largest of the
#: target's, the achieved and the fixed stiffness's sizes (same units; see the module text).
FEASIBILITY_RTOL = 1e-8
#: Relative size of the proximal term that selects the most even springs.
PROXIMAL_RTOL = 1e-4
#: A spring whose contribution (its column norm times its distance to a bound) is below this
#: times the largest spring's contribution is put at that bound: the rounding that nnls and
#: daqp leave on springs at a bound (1e-14 of the largest), which would otherwise differ from
#: one machine's BLAS to another's and reach the damping through a square root (1e-7 of it).
SNAP_RTOL = 1e-12


_P = ParamSpec('_P')
_R = TypeVar('_R')


def _quiet_floats(fn: Callable[_P, _R]) -> Callable[_P, _R]:
    """
    Run a public planning function with numpy's floating-point warnings off.

    A target, bound or geometry near the range of a double overflows on the way (a residual's
    sum of squares, a spring of 1e308 summed into K_o); the function judges its own results
    (non-finite values are an InputError or an infeasible plan), so the warnings would only
    reach a library caller's log, or fail one that runs with warnings as errors. The node and
    the command-line tool silence them the same way.
    """
    @functools.wraps(fn)
    def quiet(*args: _P.args, **kwargs: _P.kwargs) -> _R:
        with np.errstate(all='ignore'):
            return fn(*args, **kwargs)
    return quiet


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


def _row_classes(space: str, B_scaled: FloatArray) -> _RowClasses | None:
    """
    Return the (cached) classes of the rows of the scaled B (:func:`classify_rows`).

    None when B_scaled holds a NaN or an inf (its largest magnitude, which the classes need
    anyway, is then not finite): the caller names the input.
    """
    n_e = B_scaled.shape[0]
    if B_scaled.size:
        # the largest magnitude (= the largest of the row extremes that _row_signs compares);
        # the cache key is the entries' sign pattern (above / below +-rtol * peak), from which
        # the row signs follow on a miss: two comparisons instead of two row reductions
        peak = float(np.abs(B_scaled).max())
        if not math.isfinite(peak):
            return None
        threshold = CLASSIFICATION_RTOL * peak
        above = B_scaled > threshold
        below = B_scaled < -threshold
        key = (space, B_scaled.shape, above.tobytes(), below.tobytes())
        rc = _ROW_CLASSES.get(key)
        if rc is not None:
            return rc
        signs = np.concatenate((above.any(axis=1), below.any(axis=1)))  # = _row_signs
    else:
        signs = np.zeros(2 * n_e, dtype=bool)
        key = (space, B_scaled.shape)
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
    #: the squared column norms of M (the diagonal of H), as Python floats
    column_squares: list[float]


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
    squares = H.diagonal().tolist()  # the squared column norms, which sum to ||M||_F^2
    r_inv = R_inv.ravel(order='K')  # a view (LAPACK returns Fortran order)
    cond_bound = math.sqrt(sum(squares) * float(r_inv @ r_inv))
    if not cond_bound <= _CERTIFIED_COND:
        return None
    return _Certificate(R, cond_bound, squares)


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


def _construct(cls, **fields):
    """
    Return the frozen dataclass ``cls(**fields)`` without its generated ``__init__``.

    That ``__init__`` sets each field through ``object.__setattr__`` (about 1.5 us for a
    PlanResult, on a hot path of about 60 us); this fills the instance's ``__dict__`` at once.
    Every field must be given (defaults included), but a :class:`Culprit`'s reason, which is
    written on first access from its ``_why``; the classes have no ``__post_init__``.
    """
    obj = object.__new__(cls)
    obj.__dict__.update(fields)
    return obj


@_quiet_floats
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
    if rows is None:  # a NaN or an inf in B: name the input (a grasp built in code)
        check_grasp_finite(grasp)
        raise InputError('contacts', 'the grasp map is not finite (lever arms overflow)')
    cert = _certify(Bs)
    rank = len(st.planned_names) if cert is not None else _rank(Bs)
    an = _construct(Analysis, space=grasp.space, axes=grasp.axes,
                    elements=element_names(grasp.space), columns=st.planned_names, B=B,
                    classification=rows.classification, rank=rank, length_scale=L,
                    passive_columns=st.passive_names, row_scale=s)
    negligible = not rows.any_zero or _negligible_rows(Bs, rows.zero_rows)
    return _Prepared(an, st, R_all, Bs, rows, cert, negligible)


#: What :func:`_prepared_from` derives from an analysis, keyed on the analysis' contents.
_PREPARED: dict = {}


def _prepared_from(grasp: Grasp, an: Analysis) -> _Prepared:
    """
    Return the plan inputs for an analysis the caller computed.

    The scaled B, the row classes and the rank certificate depend on the analysis alone
    (a node passes the same one for every plan until the contacts move), so they are cached,
    keyed on the bytes of everything they are computed from: B, the row scale, the space and
    the classification. The cached arrays are read-only.
    """
    B, s = an.B, an.row_scale
    key = (an.space, B.shape, B.tobytes(), s.tobytes(), tuple(an.classification.values()))
    derived = _PREPARED.get(key)
    if derived is None:
        derived = _derive_prepared(an)
        if len(_PREPARED) >= 256:  # bound the cache, as _row_classes does
            _PREPARED.clear()
        _PREPARED[key] = derived
    Bs, rows, cert, negligible = derived
    return _Prepared(an, grasp_structure(grasp), None, Bs, rows, cert, negligible)


def _derive_prepared(an: Analysis) -> tuple:
    """Return (scaled B, row classes, certificate or None, negligible) of an analysis."""
    zero = np.fromiter((v == 'zero' for v in an.classification.values()), dtype=bool,
                       count=len(an.elements))
    Bs = an.B * an.row_scale[:, None]
    negligible = _negligible_rows(Bs, zero)
    nonzero = ~zero
    rows = _RowClasses(an.classification, zero, bool(zero.any()), nonzero,
                       int(np.count_nonzero(nonzero)),
                       an.space == 'spatial' and bool(np.all(nonzero[_TRACE_ROWS])))
    cert = _certify(Bs) if negligible else None
    for arr in (Bs, zero, nonzero) + (() if cert is None else (cert.R,)):
        arr.flags.writeable = False
    return Bs, rows, cert, negligible


def _bounds(grasp: Grasp, lower: FloatArray | None = None, upper: FloatArray | None = None,
            n_planned: int | None = None) -> tuple[FloatArray, FloatArray]:
    """
    Return per-spring bounds of the planned springs (default [0, inf)).

    :raises ShapeError: when a contact's bounds or the call's (a scalar or one per planned
        spring) have the wrong size.
    :raises InputError: unless 0 <= min <= max, min finite, max not NaN, for every spring.
    """
    if all(c.lower is None and c.upper is None for c in grasp.contacts):
        n = len(grasp.spring_names(passive=False)) if n_planned is None else n_planned
        lo_v, hi_v = np.zeros(n), np.full(n, np.inf)  # no contact bounds its own springs
        if lower is None and upper is None:
            return lo_v, hi_v
    else:
        lo, hi = [], []
        for i, c in enumerate(grasp.contacts):
            if c.passive:
                continue
            n = len(spring_axes(grasp.space, c.model))
            lo.append(np.zeros(n) if c.lower is None else _bound_array(
                f'contacts[{i}].lower', c.lower, n))
            hi.append(np.full(n, np.inf) if c.upper is None else _bound_array(
                f'contacts[{i}].upper', c.upper, n))
        lo_v = np.concatenate(lo) if lo else np.zeros(0)
        hi_v = np.concatenate(hi) if hi else np.zeros(0)
    if lower is not None:
        lo_v = np.maximum(lo_v, _bound_array('lower', lower, lo_v.size, scalar=True))
    if upper is not None:
        hi_v = np.minimum(hi_v, _bound_array('upper', upper, hi_v.size, scalar=True))
    # (NaN fails every comparison, so "not (0 <= lo <= hi)" also catches a NaN)
    bad_mask = ~((lo_v >= 0) & (hi_v >= lo_v)) | np.isinf(lo_v)
    if bad_mask.any():
        bad = int(np.argmax(bad_mask))
        name = grasp.spring_names(passive=False)[bad]
        raise InputError(f'bounds of {name}',
                         f'need 0 <= min <= max with a finite min, got [{lo_v[bad]}, '
                         f'{hi_v[bad]}]')
    return lo_v, hi_v


_LAST_BOUNDS: list = [None]  # (grasp, (lower, upper bytes, n_k), (lo, hi)) of the last plan


def _bounds_of_plan(grasp: Grasp, lower: FloatArray | None, upper: FloatArray | None,
                    n_k: int) -> tuple[FloatArray, FloatArray]:
    """
    Return :func:`_bounds` for a plan, the last result again for the same grasp and bounds.

    A node plans with one grasp and one set of bounds until the contacts or the limits
    change: the combination of the contacts' bounds with the call's is kept (read-only) for
    the same grasp object and the same bytes of ``lower`` and ``upper``.
    """
    key = (None if lower is None else np.asarray(lower, dtype=float).tobytes(),
           None if upper is None else np.asarray(upper, dtype=float).tobytes(), n_k)
    last = _LAST_BOUNDS[0]
    if last is not None and last[0] is grasp and last[1] == key:
        return last[2]
    lo, hi = _bounds(grasp, lower, upper, n_k)
    lo.flags.writeable = False
    hi.flags.writeable = False
    _LAST_BOUNDS[0] = (grasp, key, (lo, hi))
    return lo, hi


def _bound_array(field_name: str, value, n: int, *, scalar: bool = False) -> FloatArray:
    """Return bounds as a float array of shape (n,) (a scalar too when allowed)."""
    arr = np.asarray(value, dtype=float)
    if arr.shape == (n,) or (scalar and arr.ndim == 0):
        return arr
    raise ShapeError(field_name, f'({n},) one per planned spring' + (' or a scalar' if scalar
                                                                     else ''), str(arr.shape))


@lru_cache(maxsize=None)
def _ones(n: int) -> FloatArray:
    """Return a read-only n x n array of ones (copying it is cheaper than numpy.ones)."""
    out = np.ones((n, n))
    out.flags.writeable = False
    return out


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
    set on the normal equations (daqp, falling back to scipy's BVLS). Springs fixed by their
    bounds (lo == hi) are substituted out first: BVLS rejects them, and their columns (which
    may be huge, e.g. a torsion spring scaled by 1/L^2) would only spoil the conditioning of
    the normal equations that daqp works on.
    """
    n = A.shape[1]
    if not (np.isfinite(A).all() and np.isfinite(y).all()):  # nnls and BVLS would raise
        raise InputError('contacts', 'the planning problem is not finite (preload forces or '
                                     'targets overflow)')
    unit = _unit_exponent(float(np.max(np.abs(A), initial=0.0)), 64)
    if unit:
        # entries beyond about 1e-19 or 1e19 (a column of rounding, 1e-172, weighted alone):
        # nnls' and daqp's tolerances are absolute and the squares of the normal equations
        # underflow, so the problem is solved in units of a power of 2 near its largest entry
        # (exact; the same springs minimize it)
        A, y = np.ldexp(A, unit), np.ldexp(y, unit)
        reg = None if reg is None else np.ldexp(reg, unit)
    e = math.frexp(float(np.max(np.abs(y), initial=0.0)))[1]  # max|y| in [2^(e-1), 2^e)
    if e < -9:
        # a target below about 1e-3 of A's units: nnls', daqp's and the refinement's
        # tolerances are absolute, and daqp stopped 2e-6 short of a reachable target of
        # 1e-7; the springs are solved in units of 2^e of it (exact: the same springs, the
        # bounds scaled alike; the proximal term scales with the residual). Kept when they
        # are finite in those units: a column of 1e-300 of the others (bug 15) can need a
        # spring beyond the float range there, and it is then solved in A's units below
        lo_e, hi_e = np.ldexp(lo, 1 - e), np.ldexp(hi, 1 - e)
        if np.isfinite(lo_e).all() and np.array_equal(np.isfinite(hi_e), np.isfinite(hi)):
            k = _box_lsq(A, np.ldexp(y, 1 - e), lo_e, hi_e, reg)
            # (daqp caps an unbounded spring at 1e300, and its contribution at 1e30, in the
            # units it solves in: a capped spring is not the same spring scaled)
            unbounded = ~np.isfinite(hi)
            with np.errstate(over='ignore', invalid='ignore'):
                capped = unbounded & ((k >= 0.5 * _SPRING_MAX) | (_column_norms(A) * k >= 1e29))
            if np.isfinite(k).all() and not capped.any():
                return np.ldexp(k, e - 1)
    if not np.any(np.isfinite(hi)):
        if reg is not None:
            A = np.vstack([A, np.diag(reg)])
            y = np.concatenate([y, np.zeros(n)])
        r = y - A @ lo
        if not np.isfinite(r).all():  # (nnls would raise a bare ValueError)
            raise _lower_bounds_overflow()
        z, _ = nnls(A, r, maxiter=50 * max(n, 1))
        return lo + z
    fixed = lo == hi
    if fixed.any():
        k = np.array(lo, dtype=float)
        free = ~fixed
        if free.any():
            k[free] = _box_lsq(A[:, free], y - A[:, fixed] @ k[fixed], k[free], hi[free],
                               None if reg is None else reg[free])
        return k
    if reg is not None:
        A = np.vstack([A, np.diag(reg)])
        y = np.concatenate([y, np.zeros(n)])
    try:
        import daqp
        # in units of each column's norm (unit diagonal of H): daqp's tolerances are absolute,
        # so a spring whose column is 1e-6 of the others' (a soft finger's torsion at 1/L^2 in
        # a large grasp) would otherwise be left at its bound
        d = _column_norms(A)
        d = np.where(d > 0, d, 1.0)
        A_d = A / d
        H = A_d.T @ A_d
        H = 0.5 * (H + H.T)
        f = -(A_d.T @ y)
        # no upper bound: daqp's infinity (1e30), or less where a column is so small (below
        # 1e-270) that the spring would leave the floating-point range (k = u / d <= 1e300)
        with np.errstate(over='ignore'):
            upper = np.where(np.isfinite(hi), hi * d, np.minimum(1e30, _SPRING_MAX * d))
        lower = lo * d
        sense = np.zeros(n, dtype=np.int32)
        u, _, flag, _ = daqp.solve(H, f, np.zeros((0, n)), upper, lower.copy(), sense)
        if flag == 1:
            u = np.clip(np.asarray(u, dtype=float), lower, upper)
            # one step of iterative refinement: daqp works on the normal equations, whose
            # rounding (cond(A)^2 eps relative to the target) can leave a residual of 1e-8 of
            # a reachable target and springs of 1e-9 of the largest at the wrong bound; the
            # same QP on the residual, in the box around u, has that error relative to the
            # residual instead. Kept when it lowers the residual.
            r = y - A_d @ u
            k = np.clip(u / d, lo, hi)
            r_norm = _norm(r)
            if r_norm <= 1e-12 * _norm(y):  # exact to rounding already
                return k
            res = _norm(A @ k - y)
            du, _, flag, _ = daqp.solve(H, -(A_d.T @ r), np.zeros((0, n)), upper - u,
                                        lower - u, sense)
            if flag == 1:
                k2 = np.clip((u + np.asarray(du, dtype=float)) / d, lo, hi)
                res2 = _norm(A @ k2 - y)
                if res2 < res:
                    k, res = k2, res2
            if reg is not None:  # H has the proximal term: eigenvalues >= about 1e-8
                return k
            return _polish_ill_conditioned(A, A_d, H, y, (lower, upper), d, (lo, hi), k, res)
    except ImportError:  # pragma: no cover - daqp is a declared dependency
        pass
    from scipy.optimize import lsq_linear
    res = lsq_linear(A, y, bounds=(lo, np.where(np.isfinite(hi), hi, np.inf)), method='bvls')
    return np.clip(res.x, lo, hi)


#: The largest spring an unbounded spring is given (N/m or its units; the float range is
#: about 1.8e308): a column so small (below 1e-270 of the target's units) that more would be
#: asked is capped here. Such a spring contributes nothing measurable to any element; it comes
#: back at up to 1e300 (the node's springs are bounded by ``planner.spring_max``).
_SPRING_MAX = 1e300


#: Below this smallest eigenvalue of daqp's H (unit diagonal; cond(A_d) above 1e4) daqp's
#: normal equations lose the accuracy that the feasibility test asks for.
_NORMAL_EQUATIONS_EIG_MIN = 1e-8


def _polish_ill_conditioned(A: FloatArray, A_d: FloatArray, H: FloatArray, y: FloatArray,
                            box_d: tuple[FloatArray, FloatArray], d: FloatArray,
                            box: tuple[FloatArray, FloatArray], k: FloatArray,
                            res: float) -> FloatArray:
    """
    Return daqp's springs k, or BVLS's on A_d when H is ill-conditioned and that is better.

    daqp solves the normal equations H = A_d^T A_d (A_d = A / d, in units of each column's
    norm d, bounds ``box_d``; no proximal term): their rounding is cond(A_d)^2 eps, and once
    H's smallest eigenvalue is below daqp's zero tolerance (1e-11, cond(A_d) above about
    3e5) daqp treats H as singular and splits the springs along the nearly null direction as
    if it were one (two nearly coincident contacts: a reachable target missed by 1e-7 of its
    size, or a spring left at its bound, bug 14). For cond(A_d) above 1e4 the bounded least
    squares is solved again by scipy's BVLS, which works on A_d itself (``lstsq``, an SVD:
    cond(A_d), not its square); kept, within ``box``, when it lowers the residual ``res``
    of k.
    """
    try:
        if float(np.linalg.eigvalsh(H)[0]) >= _NORMAL_EQUATIONS_EIG_MIN:
            return k
    except np.linalg.LinAlgError:  # pragma: no cover - the eigensolver did not converge
        pass
    lower, upper = box_d
    if not np.all(lower < upper):  # bounds that the scaling made equal: k stands
        return k
    from scipy.optimize import lsq_linear
    try:
        z = lsq_linear(A_d, y, bounds=(lower, upper), method='bvls').x
    except (ValueError, np.linalg.LinAlgError):  # pragma: no cover - k stands
        return k
    with np.errstate(over='ignore', invalid='ignore'):
        k_b = np.clip(np.asarray(z, dtype=float) / d, box[0], box[1])
        if not np.isfinite(k_b).all():
            return k
        return k_b if _norm(A @ k_b - y) < res else k


def _springs_in_range(B: FloatArray, A: FloatArray, y: FloatArray, lo: FloatArray,
                      hi: FloatArray, unique: bool) -> tuple[FloatArray, FloatArray]:
    """
    Solve again with each spring capped where its contribution to K_o could overflow.

    A spring that the weighted problem A barely sees (its column 1e-300 of the others: it
    acts on don't-care elements, which the weights take out of A, and reaches the weighted
    ones only through rounding) may be given a spring of 1e307 by the least-norm step, which
    is in units of its column in A; through B the don't-care elements then overflow (an
    achieved K_o of inf, bug 16). Capping every spring at 1e300 / (n_k |B_j|_max) (or its
    lower bound, if higher) bounds each element of B k by 1e300 beyond what the lower bounds
    force, and the plan is the best within those caps (called only when B k overflowed, so
    ordinary plans never see the caps). The nearest plan is not continuous across that
    threshold: a weighted element reached only through such springs gets what the caps
    allow, often nothing (it is then a culprit).

    :return: the springs and B k.
    :raises InputError: when the lower bounds alone make K_o overflow.
    """
    n_k = B.shape[1]
    with np.errstate(divide='ignore'):
        cap = _SPRING_MAX / (n_k * np.max(np.abs(B), axis=0, initial=0.0))
    k = solve_springs(A, y, lo, np.minimum(hi, np.maximum(cap, lo)), full_column_rank=unique)
    with np.errstate(over='ignore', invalid='ignore'):
        achieved = B @ k
    if np.isfinite(achieved).all():
        return k, achieved
    raise _lower_bounds_overflow()


def _snap_to_bounds(A: FloatArray, k: FloatArray, lo: FloatArray, hi: FloatArray, *,
                    squares: list[float] | None = None, default_box: bool = False
                    ) -> FloatArray:
    """
    Return k with the springs that rounding keeps off their bounds put at them.

    A spring moves to its nearer bound when its column norm in A times its distance to that
    bound is at most :data:`SNAP_RTOL` times the largest ``|A_j| |k_j|``: the residual
    changes by no more than that (far below :data:`FEASIBILITY_RTOL`). A spring that A does
    not see (a zero column, or one whose squares underflow: it acts on don't-care elements
    only) is left as it is, and so is every spring when a contribution overflows. On the hot
    path (the node plans at up to 1 kHz), so on Python floats: a plan has a few dozen springs,
    where numpy's per-call cost would dominate. ``squares``: the squared column norms of A
    when the caller has them (a certificate's, :attr:`_Certificate.column_squares`);
    ``default_box``: the bounds are [0, inf), where no spring moves when the smallest
    contribution is above the tolerance (one test instead of the loop).
    """
    if squares is None:
        with np.errstate(over='ignore'):
            squares = np.einsum('ij,ij->j', A, A).tolist()
    sqrt = math.sqrt
    ks = k.tolist()
    # |A_j| |k_j| (a column norm that overflowed is inf, and so is its product)
    contributions = [sqrt(c) * abs(x) for c, x in zip(squares, ks)]
    scale = max(contributions, default=0.0)
    if not 0.0 < scale < math.inf:
        return k
    tol = SNAP_RTOL * scale
    if default_box and min(contributions) > tol:
        return k  # on [0, inf) a spring's distance to its bound is |k_j| or less: none moves
    cols = [sqrt(c) for c in squares]
    moved = None
    for j, (c, x, a, b) in enumerate(zip(cols, ks, lo.tolist(), hi.tolist())):
        d = min(x - a, b - x)  # the distance to the nearer bound (b may be inf)
        if d > 0.0 and c > 0.0 and c * d <= tol:
            if moved is None:
                moved = k.copy()
            moved[j] = a if x - a <= b - x else b
    return k if moved is None else moved


def _lower_bounds_overflow() -> InputError:
    """Return the error of lower bounds (the call's or the contacts') that overflow K_o."""
    return InputError('lower', 'the lower bounds of the springs (of the call or of the '
                               'contacts) alone make the operational stiffness overflow')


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
    k = dpotrs(R, A.T @ y)[0]  # (upper factor: LAPACK's default, lower=0, as R is)
    k = k + dpotrs(R, A.T @ (y - A @ k))[0]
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
    col = _column_norms(A)
    col = np.where(col > 0, col, 1.0)
    sigma = float(np.max(col))
    # proximal term: least norm in units of each column's contribution (most even springs)
    k_reg = _box_lsq(A, y, lo, hi, PROXIMAL_RTOL * sigma * col / sigma)
    candidates = [k_reg]
    # the problem's spring scale: the largest spring, or the springs that the target takes
    k_scale = max(float(np.max(np.abs(k_reg))), _norm(y) / sigma, 1e-300)
    k_pol = _polish(A, y, lo, hi, k_reg, col, k_scale)
    if k_pol is not None:
        candidates.insert(0, k_pol)
    residuals = [_norm(A @ k - y) for k in candidates]
    best = min(residuals)
    # the rounding of A k: the springs' contributions before they cancel (not sigma max|k|,
    # which one huge spring of a tiny column inflates until any candidate passes)
    rounding = 1e-12 * max(_norm(y) + _norm(np.abs(A) @ np.abs(k_reg)), 1e-300)
    if residuals[0] <= best + rounding and residuals[0] <= rounding:
        return candidates[0]  # the target reached: the most even springs that reach it
    if residuals[0] <= best + rounding and _clearly_optimal(A, y, lo, hi, candidates[0], col,
                                                            residuals[0]):
        return candidates[0]  # far from the target, and no spring would bring it nearer
    # The target is not reached, or the polish left the bounds and the proximal term costs
    # residual. The polish never frees a spring it fixed at a bound, so its residual may be
    # above the optimum (reachable targets were planned infeasible when springs span many
    # decades): the exact optimum decides, and its polish, the most even springs of that
    # residual.
    k_exact = _box_lsq(A, y, lo, hi, None)
    r_exact = _norm(A @ k_exact - y)
    if r_exact < best - rounding:
        k_even = _polish(A, y, lo, hi, k_exact, col, k_scale)
        if k_even is not None and _norm(A @ k_even - y) <= r_exact + rounding:
            return k_even
        return k_exact
    if residuals[0] <= best + rounding:
        return candidates[0]
    return k_exact if r_exact < best else candidates[int(np.argmin(residuals))]


def _clearly_optimal(A: FloatArray, y: FloatArray, lo: FloatArray, hi: FloatArray,
                     k: FloatArray, col: FloatArray, residual: float) -> bool:
    """
    Return True when k, far from the target, minimizes ||A k - y|| over the box (KKT).

    The gradient ``g = A^T (A k - y)``, per unit of each column's contribution, must vanish on
    the springs inside the bounds and point out of the box at those on a bound (a spring whose
    contribution is within 1e-12 of the problem's size of its bound is on it: solvers stop a
    rounding short), to ``tol`` = 1e-14 of the size. A k within ``tol`` of that can still be
    off the optimum: by convexity ``||r||^2 - ||r*||^2 <= 2 tol sum_j |A_j| |k*_j - k_j|``.
    That is about 1e-12 of the size squared, a residual of 1e-6 of the size above a
    reachable target, only while the optimum's contributions are of the problem's size: not
    when A, in units of its columns, barely sees a direction (a singular value between 1e-15
    and 1e-4 of the largest), which only large cancelling springs reach (a target 1e-4 off
    such a direction was kept 7e-5 short). So the test is taken only for a residual above
    1e-5 of the size (an infeasible plan, whose verdict it cannot change) and such a
    spectrum; the others get the exact optimum.
    """
    size = max(_norm(y), _norm(np.abs(A) @ np.abs(k)), 1e-300)
    if not residual > 1e-5 * size:
        return False
    g = (A.T @ (A @ k - y)) / col
    tol = 1e-14 * size
    with np.errstate(invalid='ignore'):  # (inf - inf for a spring bounded by inf: not on it)
        at_lo = col * (k - lo) <= 1e-12 * size
        at_hi = col * (hi - k) <= 1e-12 * size
    inside = ~(at_lo | at_hi)
    if not (np.all(np.abs(g[inside]) <= tol) and np.all(g[at_lo & ~at_hi] >= -tol)
            and np.all(g[at_hi & ~at_lo] <= tol)):
        return False
    s = np.linalg.svd(A / col, compute_uv=False)
    s = s / max(float(s[0]), 1e-300)
    return not bool(np.any((s > 1e-15) & (s < 1e-4)))


def _polish(A: FloatArray, y: FloatArray, lo: FloatArray, hi: FloatArray, k0: FloatArray,
            col: FloatArray, k_scale: float) -> FloatArray | None:
    """
    Return k0 polished: the min-norm least squares on its springs strictly inside the bounds.

    "Inside" is relative to the problem's spring scale ``k_scale`` (an absolute floor would
    call every spring of a tiny target "at its bound" and leave the proximal bias). The
    min-norm step (in units of each column's contribution) is taken whole when it stays within
    the bounds (to 1e-9); otherwise only as far as the bounds allow, the springs it stops at
    are fixed there and the step is solved again on the rest (an active-set walk: the residual
    never grows along it, so the proximal bias is still removed when the step leaves the box).

    :return: the polished springs within [lo, hi], or None when no spring is inside.
    """
    span = np.maximum(np.abs(k0), k_scale)
    free = (k0 > lo + 1e-12 * span) & (k0 < hi - 1e-12 * span)
    if not np.any(free):
        return None
    k = k0.copy()
    k[~free] = np.where(np.abs(k0[~free] - lo[~free]) <= np.abs(k0[~free] - hi[~free]),
                        lo[~free], hi[~free])
    for _ in range(k.size):
        rhs = y - A[:, ~free] @ k[~free]
        z, *_ = np.linalg.lstsq(A[:, free] / col[free], rhs, rcond=1e-12)
        target = k.copy()
        with np.errstate(over='ignore', invalid='ignore'):
            target[free] = z / col[free]
        if not np.isfinite(target).all():
            # a column so small (1e-268 of the others) that its least-norm spring leaves the
            # floating-point range: no polish (bug 15)
            return None
        slack = 1e-9 * np.maximum(np.abs(target), k_scale)
        if np.all(target >= lo - slack) and np.all(target <= hi + slack):
            return np.clip(target, lo, hi)
        # walk toward the target until the first spring reaches a bound; fix it there
        d = target - k
        with np.errstate(divide='ignore', invalid='ignore'):
            t_each = np.where(d < 0, (lo - k) / d, np.where(d > 0, (hi - k) / d, np.inf))
        t_each = np.where(free, np.maximum(t_each, 0.0), np.inf)
        t = min(float(t_each.min()), 1.0)
        k = np.clip(k + t * d, lo, hi)
        stop = free & (t_each <= t)
        k[stop] = np.where(d[stop] < 0, lo[stop], hi[stop])
        free &= ~stop
        if not np.any(free):
            break
    return np.clip(k, lo, hi)


@dataclass(frozen=True)
class Culprit:
    """
    An element that the plan could not reach, with the reason.

    The planner writes a culprit's reason when it is first read (:func:`_culprits` keeps its
    kind and values): a node streaming infeasible plans reads the reasons only when it
    publishes its diagnostics. The text is the same either way.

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

    def __getattr__(self, name: str):
        """Write a planner culprit's reason on first access (only ``reason`` is missing)."""
        why = self.__dict__.get('_why') if name == 'reason' else None
        if why is None:
            raise AttributeError(name)
        text = self.__dict__['reason'] = _REASONS[why[0]](*why[1])
        return text

    @property
    def reason_kind(self) -> str:
        """
        Return which sentence the reason is, without its values.

        Two culprits of one element whose reasons differ only in their numbers have the same
        kind (a key for diagnostics that must not change with every plan). For a culprit
        made by hand, the reason itself.
        """
        why = self.__dict__.get('_why')
        return why[0] if why is not None else self.reason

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
    if symmetric and K.shape == (n, n):
        with np.errstate(invalid='ignore'):  # inf - inf: NaN, checked below
            asymmetric = (K - K.T).any()
        if not asymmetric:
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
    K_fixed = passive_stiffness(grasp) + 0.5 * (K_geo + K_geo.T)
    if not np.isfinite(K_fixed).all():  # name the input (a grasp built in code)
        check_grasp_finite(grasp)
        raise InputError('contacts', 'the passive and preload stiffness is not finite '
                                     '(overflow)')
    return K_fixed


@_quiet_floats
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
    :return: the plan; a grasp without planned springs gives one with no springs.
    :raises InputError: when no desired stiffness is given or an input is invalid (NaN, inf,
        asymmetric, negative weight, bounds outside 0 <= min <= max or an infinite min, a NaN
        or inf in the grasp's poses, fixed stiffnesses or preload forces, lower bounds whose
        springs alone make K_o overflow).
    :raises ShapeError: when an array (desired, weights, bounds) has the wrong shape.
    """
    n = grasp.dim
    if desired is None:
        desired = grasp.desired_stiffness
    if desired is None:
        raise InputError('desired_stiffness', 'planning needs a desired stiffness (none given, '
                                              'and the grasp has none)')
    K_des = _check_matrix('desired_stiffness', desired, n)
    if weights is None:
        weights = grasp.weights
    if weights is None:
        W = None
    else:
        W = _check_matrix('weights', weights, n)
        if (W < 0).any():
            raise InputError('weights', negative_weight(W, grasp.space))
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
        lo, hi = _bounds_of_plan(grasp, lower, upper, n_k)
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
        sw = _weight_roots(w) * an.row_scale
        A = an.B * sw[:, None]
        nonzero_rows = (w > 0) & rows.nonzero_rows
        n_nonzero = int(np.count_nonzero(nonzero_rows))
        trace_requested = grasp.space == 'spatial' and bool(np.all(nonzero_rows[_TRACE_ROWS]))
    y = sw * (b_des - b_fixed) if has_fixed else sw * b_des
    if not math.isfinite(float(y.sum())) and not np.isfinite(y).all():
        if has_fixed and not np.isfinite(sw * b_fixed).all():
            raise InputError('contacts', 'the planning problem is not finite (the preload '
                                         'forces or the passive springs overflow)')
        raise InputError('desired_stiffness', 'the planning problem is not finite (the '
                                              'weighted targets overflow)')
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
        requested_rank = n_k
    else:
        sv = _singular_values(A[nonzero_rows]) if n_nonzero else np.zeros(0)
        requested_rank = _rank_of(sv)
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
    # (the certificate of A itself has A's column norms: without weights, or with weights
    # when the zero rows are negligible)
    squares = cert.column_squares if cert is not None and negligible else None
    k = _snap_to_bounds(A, k, lo, hi, squares=squares, default_box=default_box)
    achieved = an.B @ k
    if not np.isfinite(achieved).all():  # (a warning of overflow in that rare case)
        k, achieved = _springs_in_range(an.B, A, y, lo, hi, unique)
    if has_fixed:
        achieved += b_fixed
    residual = achieved - b_des
    # feasibility tolerance, relative to the sizes of the target, the achieved and the fixed
    # stiffness in the same weighted, scaled units as the residual (never to a norm of A,
    # which a single large column such as a soft finger's torsion at 1/L^2 inflates)
    size = max(_norm(sw * b_des) if has_fixed else _norm(y), _norm(sw * achieved))
    if has_fixed:
        size = max(size, _norm(sw * b_fixed))
    if W is not None and n_k:
        # weights may keep off-diagonals whose diagonals are don't-care: the rounding of
        # B k there is relative to the springs' contributions before they cancel, |A| k
        # (without weights the diagonals, which never cancel, bound it: no term needed)
        size = max(size, _norm(np.abs(A) @ k))
    # (no absolute floor: a floor of 1e-300 planned a target 1e-300 off by 2e-4 as feasible;
    # size 0 means a residual of 0)
    tol = FEASIBILITY_RTOL * size
    # a norm that overflowed (a target near 1e308) must not compare as inf <= inf
    res = _norm(sw * residual)
    feasible = math.isfinite(res) and math.isfinite(tol) and res <= tol
    culprits: tuple[Culprit, ...] = ()
    if not feasible:
        culprits = tuple(_culprits(an, b_des, achieved, residual, sw, tol, lo, hi,
                                   np.zeros_like(b_des) if b_fixed is None else b_fixed,
                                   n_nonzero, requested_rank, missing))
    all_springs = _all_springs(grasp, k) if has_fixed else k
    ranges = None
    if with_ranges:
        ranges = MappingProxyType(element_ranges(grasp, analysis=an, lower=lower, upper=upper))
    # the per-element residual mapping is built on first access (the residual array is
    # private to this result; the springs mapping is not, since spring_vector is exposed).
    # The result's own arrays are read-only: spring_vector is the buffer its fingertip
    # stiffness is computed from on first access, which a write would change
    achieved_matrix = achieved.take(symmetric_gather_index(n)).reshape(n, n)
    k.flags.writeable = False
    achieved_matrix.flags.writeable = False
    return _construct(
        PlanResult,
        analysis=an, feasible=feasible, springs=MappingProxyType(dict(zip(an.columns,
                                                                          k.tolist()))),
        spring_vector=k,
        fingertip_stiffness=_LazyMapping(functools.partial(
            fingertip_stiffness, grasp, all_springs, R_all=prep.R_all,
            structure=prep.structure)),
        desired_stiffness=K_des, weights=_ones(n).copy() if W is None else W,
        achieved_stiffness=achieved_matrix,
        fixed_stiffness=K_fixed,
        residual=_LazyMapping(functools.partial(_named_values, an.elements, residual)),
        culprits=culprits, requested_rank=requested_rank, missing_springs=missing,
        ranges=ranges)


def _named_values(names: tuple[str, ...], values: FloatArray) -> dict[str, float]:
    """Return {name: float value} in order (a lazily built result mapping)."""
    return dict(zip(names, values.tolist()))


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


def _weight_roots(w: FloatArray) -> FloatArray:
    """
    Return sqrt(w) of element weights, times a power of 2 when its largest is extreme.

    Weights are relative: multiplying them all by c scales the weighted residual by sqrt(c)
    and changes neither the plan nor its feasibility. Roots whose largest is below 2^-33 or
    from 2^33 up (weights beyond about 1e-20 or 1e20) are brought into [1, 2) at their
    largest, exactly (a power of 2; in the root's domain, so that a weight 1e-300 times the
    largest is not lost); weights of 1e-200 or 1e200 with a small or large target underflowed
    or overflowed the weighted problem (planned as feasible with every spring at 0, or
    rejected as not finite). Other weights are used as they are.
    """
    r = np.sqrt(w)
    unit = _unit_exponent(float(r.max(initial=0.0)), 32)
    return np.ldexp(r, unit) if unit else r


def _unit_exponent(peak: float, limit: int) -> int:
    """
    Return k with ``peak * 2^k`` in [1, 2), for a peak below 2^-(limit + 1) or from 2^(limit + 1).

    0 for a peak within that range, and for 0, inf and NaN (nothing to scale).
    """
    if not 0.0 < peak < math.inf:
        return 0
    e = math.frexp(peak)[1]  # peak in [2^(e-1), 2^e)
    return 0 if -limit <= e <= limit + 1 else 1 - e


def _column_norms(A: FloatArray) -> FloatArray:
    """Return the 2-norms of A's columns, each as :func:`_norm` computes it."""
    squares = np.einsum('ij,ij->j', A, A)
    out = np.sqrt(squares)
    for j in np.flatnonzero(~((squares > _SQUARES_MIN) & (squares < _SQUARES_MAX))):
        out[j] = _norm(A[:, j])  # underflowed or overflowed: in units of its largest
    return out


#: Sums of squares within these bounds neither underflowed nor overflowed (sqrt(v . v) holds).
_SQUARES_MIN, _SQUARES_MAX = 1e-280, 1e280


def _norm(v: FloatArray) -> float:
    """
    Return the 2-norm of a vector (cheaper than numpy.linalg.norm on small vectors).

    sqrt(v . v), except when the sum of squares left the range where it is exact to rounding
    (entries below about 1e-150 underflow to zero when squared, above 1e150 they overflow:
    numpy.linalg.norm does the same): then the norm of v / max|v|, times max|v|. NaN stays
    NaN; an inf entry gives inf. numpy.vdot gives the bits of v @ v without the overflow
    warning that a library caller (warnings as errors) would get for entries above 1e154.
    """
    squares = float(np.vdot(v, v))
    if _SQUARES_MIN < squares < _SQUARES_MAX:
        return math.sqrt(squares)
    peak = float(np.max(np.abs(v), initial=0.0))
    if not 0.0 < peak < math.inf:  # 0, inf or NaN
        return peak
    u = v / peak
    return peak * math.sqrt(float(u @ u))


def _negligible_rows(A: FloatArray, rows: npt.NDArray[np.bool_]) -> bool:
    """Return True when dropping these rows cannot move A's singular values beyond rounding."""
    if not rows.any() or not A.size:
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
_TRACE_ROW_SET = frozenset(_TRACE_ROWS.tolist())


def _culprits(an: Analysis, b_des, achieved, residual, sw, tol, lo, hi, b_fixed,
              n_requested: int, requested_rank: int, missing: int) -> list[Culprit]:
    """
    Name the elements that the nearest plan misses, each with a reason.

    Elements in order of their weighted residual: every one above max(tol, 1e-6 of the
    largest), and at least as many as it takes for the rest's residual norm to be within tol
    (so that a residual spread thinly over many elements, none above tol but together above
    it, still names the elements that make the plan infeasible; never none).
    """
    out = []
    weighted = np.abs(sw * residual)
    peak = float(np.max(weighted, initial=0.0))
    threshold = max(tol, 1e-6 * peak)
    unit = peak if 0.0 < peak < math.inf else 1.0
    # ranked by the weighted residual to 1e-9 of the largest, ties in element order: residuals
    # equal but for rounding (y_ry and z_rz mirror each other when x_rx is met) then rank
    # alike whatever the BLAS (a sort on the raw values let its last bits decide)
    with np.errstate(over='ignore', invalid='ignore'):
        key = np.round(weighted / unit, 9)
    order = np.lexsort((np.arange(weighted.size), -key))
    # rest[j] = norm of the residual without the j largest elements, in units of the largest
    # (whose squares neither underflow nor overflow, as the residual's norm, _norm); an inf
    # or NaN residual keeps its own units (inf is as far above tol as the true value)
    with np.errstate(over='ignore', invalid='ignore'):
        tail = np.cumsum(((weighted[order] / unit) ** 2)[::-1])[::-1]
    rest = unit * np.sqrt(np.append(tail, 0.0))
    n_needed = max(1, int(np.argmax(rest <= tol)))
    trace_asked = trace_gap = 0.0
    if an.space == 'spatial':
        trace_asked = float(np.sum(b_des[_TRACE_ROWS]))
        trace_gap = float(np.sum(sw[_TRACE_ROWS] * (b_des - b_fixed)[_TRACE_ROWS]))
    trace_conflict = abs(trace_gap) > threshold
    # the loop reads Python floats and ints (numpy scalars cost about 0.1 us per access and
    # ``i in ndarray`` a few us; the values are the same doubles)
    weighted_l, b_des_l, b_fixed_l = weighted.tolist(), b_des.tolist(), b_fixed.tolist()
    achieved_l = achieved.tolist()
    elements, classification = an.elements, an.classification
    extremes = None  # every element's range over the spring box, built once when needed
    for rank, i in enumerate(order.tolist()):
        if weighted_l[i] <= threshold and rank >= n_needed:
            break
        e = elements[i]
        cls = classification[e]
        v = b_des_l[i]
        fixed = b_fixed_l[i]
        if cls == 'zero' and abs(v - fixed) > 0:  # (before the trace: its row is zero)
            why = ('zero', (e, v)) if fixed == 0.0 else ('zero_fixed', (e, fixed, v))
        elif trace_conflict and i in _TRACE_ROW_SET:
            why = ('trace', (e, trace_asked, v, achieved_l[i]))
        elif cls == 'positive' and v < fixed:
            why = ('positive', (e, v)) if fixed == 0.0 else ('positive_fixed', (e, fixed, v))
        elif cls == 'negative' and v > fixed:
            why = ('negative', (e, v)) if fixed == 0.0 else ('negative_fixed', (e, fixed, v))
        else:
            if extremes is None:
                extremes = _box_extremes(an, lo, hi)
            low = extremes[0][i] + fixed
            high = extremes[1][i] + fixed
            if v < low - 1e-9 * max(abs(low), 1.0) or v > high + 1e-9 * max(abs(high), 1.0):
                why = ('range', (e, low, high, v))
            elif missing > 0:
                needed = requested_rank + missing
                why = ('dependent' if needed == n_requested else 'dependent_trace',
                       (e, n_requested, needed, requested_rank, missing, v, achieved_l[i]))
            else:
                why = ('conflict', (e, v, achieved_l[i]))
        # the reason is written when first read (Culprit.__getattr__)
        out.append(_construct(Culprit, element=e, desired=v, achieved=achieved_l[i],
                              classification=cls, _why=why))
    return out


def _dependent_reason(e, n_requested, needed, requested_rank, missing, v, achieved,
                      identity=''):
    """Return the reason of an element the contacts cannot set apart from the others."""
    return (f'{e} cannot be set independently of the other requested elements: '
            f'{n_requested} requested elements need {needed} independent '
            f'springs{identity}, these contacts give {requested_rank} '
            f'({missing} missing); {_fmt(v)} was asked, {_fmt(achieved)} is the nearest')


#: Culprit reasons by kind (:func:`_culprits`): kind -> the sentence of its values.
_REASONS = {
    'trace': lambda e, asked, v, achieved: (
        f'{e}: x_rx + y_ry + z_rz is zero for any springs (each spring acts along its own '
        f'line, d . (r x d) = 0), but the asked values sum to {_fmt(asked)}; {_fmt(v)} was '
        f'asked, {_fmt(achieved)} is the nearest'),
    'zero': lambda e, v: f'{e} is forced to zero with these contacts; {_fmt(v)} was asked',
    'zero_fixed': lambda e, fixed, v: (
        f'{e} is fixed at {_fmt(fixed)} by the passive contacts and preloads; {_fmt(v)} was '
        f'asked'),
    'positive': lambda e, v: (
        f'{e} can only be positive with these contacts; {_fmt(v)} was asked'),
    'positive_fixed': lambda e, fixed, v: (
        f'{e} can only be at least {_fmt(fixed)} with these contacts; {_fmt(v)} was asked'),
    'negative': lambda e, v: (
        f'{e} can only be negative with these contacts; {_fmt(v)} was asked'),
    'negative_fixed': lambda e, fixed, v: (
        f'{e} can only be at most {_fmt(fixed)} with these contacts; {_fmt(v)} was asked'),
    'range': lambda e, low, high, v: (
        f'{e} can only reach [{_fmt(low)}, {_fmt(high)}] within the spring bounds; '
        f'{_fmt(v)} was asked'),
    'dependent': _dependent_reason,
    'dependent_trace': functools.partial(
        _dependent_reason, identity=' (x_rx + y_ry + z_rz = 0 holds for any springs)'),
    'conflict': lambda e, v, achieved: (
        f'{e} conflicts with the other requested elements under K_ff >= 0 and the spring '
        f'bounds; {_fmt(v)} was asked, {_fmt(achieved)} is the nearest'),
}


#: The (cached) element extremes over the spring box: (B, row scale, bounds) bytes -> lists.
_BOX_EXTREMES: dict = {}


def _box_extremes(an: Analysis, lo: FloatArray, hi: FloatArray
                  ) -> tuple[list[float], list[float]]:
    """
    Return :func:`_element_extremes` of the classified rows of B over [lo, hi], as lists.

    They depend on the contact geometry and the bounds only, not on the target, so they are
    cached, keyed on the bytes (and shapes) of everything they are computed from: B, the row
    scale and both bounds. A node replanning on a periodic motion sees the same few again.
    """
    B, s = an.B, an.row_scale
    key = (B.shape, B.tobytes(), s.tobytes(), lo.shape, lo.tobytes(), hi.shape, hi.tobytes())
    out = _BOX_EXTREMES.get(key)
    if out is None:
        low, high = _element_extremes(_classified_rows(an), lo, hi)
        out = (low.tolist(), high.tolist())
        if len(_BOX_EXTREMES) >= 256:  # bound the cache, as _row_classes does
            _BOX_EXTREMES.clear()
        _BOX_EXTREMES[key] = out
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


def _element_extremes(rows: FloatArray, lo: FloatArray, hi: FloatArray
                      ) -> tuple[FloatArray, FloatArray]:
    """
    Return min and max over the spring box of every row . k (separable: each k at a bound).

    :param rows: rows of B, shape (n_e, n_k).
    :param lo: lower bounds, shape (n_k,), finite.
    :param hi: upper bounds, shape (n_k,), inf for none.
    :return: (low, high), each shape (n_e,); -inf / +inf where an unbounded spring counts.
    """
    unbounded = ~np.isfinite(hi)
    hi_finite = np.where(unbounded, 0.0, hi)
    pos = np.maximum(rows, 0.0)
    neg = np.minimum(rows, 0.0)
    low = pos @ lo + neg @ hi_finite
    high = pos @ hi_finite + neg @ lo
    if np.any(unbounded):
        low = np.where(np.any(neg[:, unbounded] < 0.0, axis=1), -np.inf, low)
        high = np.where(np.any(pos[:, unbounded] > 0.0, axis=1), np.inf, high)
    return low, high


@_quiet_floats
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
        low, high = _element_extremes(_classified_rows(an), lo, hi)
        for e in names:
            i = index[e]
            out[e] = (float(low[i] + b_fixed[i]), float(high[i] + b_fixed[i]))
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


@_quiet_floats
def scan_centers(grasp: Grasp, positions: FloatArray, desired: FloatArray | None = None,
                 weights: FloatArray | None = None) -> list[CenterCandidate]:
    """
    Plan the same desired K_o about each candidate centre (the paper's O_0 versus O_1).

    The desired stiffness is read in each candidate's frame, which keeps the grasp's
    compliance-frame orientation; only the position moves.

    :param grasp: the grasp.
    :param positions: candidate centres, shape (n_candidates, 3) (planar: (n, 2), or
        (n, 3) such as ``Pose.position``), m, in the grasp's reference frame (a line or grid
        the user gives); none: an empty list.
    :param desired: desired K_o (default the grasp's).
    :param weights: element weights (default the grasp's).
    :return: one entry per candidate, in order.
    :raises ShapeError: for positions that are not rows of 3 (planar: 2 or 3) coordinates.
    """
    P = float_array('positions', positions)
    if P.size == 0:  # no candidate
        return []
    P = np.atleast_2d(P)
    widths = (3,) if grasp.space == 'spatial' else (2, 3)  # planar: x, y (z as given)
    if P.ndim != 2 or P.shape[1] not in widths:
        raise ShapeError('positions', ' or '.join(f'(n_candidates, {w})' for w in widths)
                         + f' for a {grasp.space} grasp', str(P.shape))
    out = []
    for p in P:
        pos = np.zeros(3)
        pos[:p.size] = p
        g = grasp.with_center(Pose(pos, grasp.center.rotation))
        result = plan_grasp(g, desired, weights)
        out.append(CenterCandidate(pos[:p.size].copy(), result.feasible, result.culprits,
                                   result.classification))
    return out
