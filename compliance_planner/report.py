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
The picture report: ``compliance-planner report GRASP_FILE --out report.png``.

Two halves, so that the numbers can be tested without looking at pixels:

- :func:`report_data` (pure numpy) turns a grasp, its :class:`~compliance_planner.planning.
  Analysis` and optionally a :class:`~compliance_planner.planning.PlanResult` into a
  :class:`ReportData`: the sign pattern of B, each element's class, desired and achieved value
  of every element with its achievable range and a culprit mask, the springs per contact and the
  stiffness ellipsoids.
- :func:`render_report` draws a :class:`ReportData` into PNG bytes with matplotlib, imported
  here lazily (nothing else in the package imports matplotlib). It draws on a
  ``matplotlib.figure.Figure`` with the Agg canvas directly, so it needs no display and leaves
  pyplot's global backend alone.

Stiffness ellipsoid (our choice, stated in the picture too): for the translational block K_t
(3x3; planar 2x2) with eigen-decomposition ``K_t = V diag(lambda) V^T``, the semi-axis along
eigenvector ``v_i`` is ``c lambda_i``, radius proportional to stiffness (stiff directions are
long). One scale ``c`` (m per N/m) is used for every ellipsoid of a picture, so the fingertip
ellipsoids (whose sum is the achieved K_t at the centre) compare with the centre ones.
"""

from dataclasses import dataclass, replace
import io
import math
from pathlib import Path
import struct
import textwrap
from typing import Mapping

from compliance_planner.cli import (
    add_hand_options, EXIT_OK, load_grasp_args, warn_grasp, warn_zero_weights)
from compliance_planner.errors import InputError
from compliance_planner.grasp import Grasp, spring_axes
from compliance_planner.planning import (
    Analysis, analyze_grasp, CLASSIFICATION_RTOL, element_ranges, plan_grasp, PlanResult,
)
from compliance_planner.spatial import FloatArray, symmetric_eigh, symmetric_to_elements
import numpy as np

#: Figure size in inches; the PNG is ``FIGSIZE * dpi`` pixels.
FIGSIZE = (16.0, 10.0)
#: Default resolution, dots per inch (1600 x 1000 pixels).
DEFAULT_DPI = 100
#: Each row of the desired-versus-achieved panel spans +-ROW_MARGIN times its largest value.
ROW_MARGIN = 1.25
#: Values smaller than this times the largest (rows scaled to alike units) are drawn as 0.
NOISE_RTOL = 1e-9
#: The largest ellipsoid semi-axis, as a fraction of the grasp length L.
ELLIPSOID_FRACTION = 0.5

CLASS_COLORS = {'zero': '#9e9e9e', 'positive': '#c0392b', 'negative': '#2166ac',
                'free': '#1b7837'}
CULPRIT_COLOR = '#7b3294'
CLASS_SYMBOLS = {'zero': '0', 'positive': '+', 'negative': '\u2212', 'free': '0, \u00b1'}
SIGN_COLORS = {-1: '#92c5de', 0: '#f2f2f2', 1: '#f4a582'}
AXIS_COLORS = {'x': '#d62728', 'y': '#2ca02c', 'z': '#1f77b4', 'tz': '#8c564b'}

_ROTATIONAL = {'rx', 'ry', 'rz', 'phi'}


def element_unit(element: str) -> str:
    """
    Return the unit of a stiffness element ``a_b``.

    :param element: element name such as ``x_x``, ``x_phi`` or ``rz_rz``.
    :return: ``N/m``, ``N/rad`` or ``N*m/rad``.
    """
    rotational = sum(a in _ROTATIONAL for a in element.split('_'))
    return ('N/m', 'N/rad', 'N*m/rad')[rotational]


@dataclass(frozen=True)
class Ellipsoid:
    """
    The stiffness ellipsoid of a translational stiffness block.

    :ivar matrix: K_t, shape (k, k) (k = 3 spatial, 2 planar), compliance frame, N/m.
    :ivar radii: eigenvalues of K_t, ascending, N/m; semi-axis i is ``scale * radii[i]``.
    :ivar axes: eigenvectors as columns, shape (k, k), compliance frame.
    """

    matrix: FloatArray
    radii: FloatArray
    axes: FloatArray

    @property
    def positive_semidefinite(self) -> bool:
        """Return False when an eigenvalue is negative (drawn clipped to zero)."""
        scale = max(float(np.max(np.abs(self.radii), initial=0.0)), 1e-300)
        return bool(np.all(self.radii >= -1e-9 * scale))


def stiffness_ellipsoid(K_t: FloatArray) -> Ellipsoid:
    """
    Return the ellipsoid of a symmetric translational stiffness: radii = eigenvalues.

    :param K_t: symmetric matrix, shape (k, k), N/m.
    :return: the ellipsoid; ``axes @ diag(radii) @ axes.T == K_t``.
    """
    K_t = np.asarray(K_t, dtype=float)
    radii, axes = symmetric_eigh(K_t)
    return Ellipsoid(0.5 * K_t + 0.5 * K_t.T, radii, axes)


def translational_block(space: str, K: FloatArray) -> FloatArray:
    """
    Return the translational block of an operational stiffness.

    :param space: ``'spatial'`` (K 6x6 -> 3x3) or ``'planar'`` (K 3x3 -> 2x2).
    :param K: the stiffness.
    :return: K_t.
    """
    k = 2 if space == 'planar' else 3
    return np.asarray(K, dtype=float)[:k, :k].copy()


@dataclass(frozen=True)
class ContactView:
    """
    What the report shows of one contact.

    :ivar name: contact name.
    :ivar model: contact model.
    :ivar passive: True for fixed springs (a virtual finger).
    :ivar position: contact point in the grasp's reference frame, m, shape (3,).
    :ivar rotation: R_ref_contact, shape (3, 3).
    :ivar spring_axes: the contact's spring axes (``x``, ``y``, ``z``, ``tz``).
    :ivar springs: stiffness per spring (planned or fixed), or None without a plan.
    :ivar upper: upper bound per spring (inf for none), or None.
    :ivar ellipsoid: fingertip stiffness ellipsoid (compliance frame), or None.
    """

    name: str
    model: str
    passive: bool
    position: FloatArray
    rotation: FloatArray
    spring_axes: tuple[str, ...]
    springs: FloatArray | None
    upper: FloatArray | None
    ellipsoid: Ellipsoid | None


@dataclass(frozen=True)
class ReportData:
    """
    Everything the picture shows, as numbers (see :func:`report_data`).

    Element arrays are in element order (rows of B), spring arrays in column order.

    :ivar source: the grasp file.
    :ivar space: ``'spatial'`` or ``'planar'``.
    :ivar axes: operational axes.
    :ivar elements: element names.
    :ivar columns: planned spring names (columns of B).
    :ivar passive_columns: fixed springs (not in B).
    :ivar signs: sign of each entry of the row-scaled B, -1, 0 or +1, shape (n_e, n_k).
    :ivar classes: class of each element.
    :ivar rank: rank of the scaled B.
    :ivar length_scale: grasp length L, m.
    :ivar center_position: compliance centre in the reference frame, m.
    :ivar center_rotation: R_ref_c.
    :ivar contacts: one view per contact.
    :ivar has_plan: True when a desired stiffness was planned.
    :ivar feasible: plan feasibility, None without a plan.
    :ivar desired: desired value per element, or None.
    :ivar achieved: achieved value per element, or None.
    :ivar weights: weight per element, or None.
    :ivar range_low: smallest achievable value per element (each element alone, springs within
        their bounds, passive and preload included), -inf when unbounded, or None.
    :ivar range_high: largest achievable value per element, inf when unbounded, or None.
    :ivar culprit: True for the elements the plan names as culprits, or None.
    :ivar culprit_reasons: the plan's reasons, in its order.
    :ivar missing_springs: independent springs missing for the requested elements.
    :ivar window: half-width of each element's row in the plan panel (same unit as the
        element); a row shows [-window, window].
    :ivar center_desired: ellipsoid of the desired K_t, or None.
    :ivar center_achieved: ellipsoid of the achieved K_t, or None.
    :ivar ellipsoid_scale: m of semi-axis per N/m of eigenvalue (0 without ellipsoids).
    """

    source: str
    space: str
    axes: tuple[str, ...]
    elements: tuple[str, ...]
    columns: tuple[str, ...]
    passive_columns: tuple[str, ...]
    signs: np.ndarray
    classes: tuple[str, ...]
    rank: int
    length_scale: float
    center_position: FloatArray
    center_rotation: FloatArray
    contacts: tuple[ContactView, ...]
    has_plan: bool = False
    feasible: bool | None = None
    desired: FloatArray | None = None
    achieved: FloatArray | None = None
    weights: FloatArray | None = None
    range_low: FloatArray | None = None
    range_high: FloatArray | None = None
    culprit: np.ndarray | None = None
    culprit_reasons: tuple[str, ...] = ()
    missing_springs: int = 0
    window: FloatArray | None = None
    center_desired: Ellipsoid | None = None
    center_achieved: Ellipsoid | None = None
    ellipsoid_scale: float = 0.0

    @property
    def shown_desired(self) -> FloatArray | None:
        """Return the desired values as drawn (rounding noise shown as 0, see snap_noise)."""
        return None if self.desired is None else snap_noise(
            self.desired, self._noise_floor(), self.row_scale)

    @property
    def shown_achieved(self) -> FloatArray | None:
        """Return the achieved values as drawn (rounding noise shown as 0, see snap_noise)."""
        return None if self.achieved is None else snap_noise(
            self.achieved, self._noise_floor(), self.row_scale)

    @property
    def row_scale(self) -> FloatArray:
        """Return s_e = L^-(rotational axes of e), which makes the elements' units alike."""
        return _row_scale(self.elements, self.length_scale)

    def _noise_floor(self) -> float:
        """Return the size below which a (row-scaled) value is rounding noise."""
        s = self.row_scale
        values = [np.abs(v * s) for v in (self.desired, self.achieved) if v is not None]
        return NOISE_RTOL * float(np.max(np.concatenate(values), initial=0.0)) if values else 0.0

    @property
    def range_clipped_low(self) -> np.ndarray | None:
        """Return True where the range's lower end lies outside its row (drawn as an arrow)."""
        if self.range_low is None:
            return None
        return self.range_low < -self.window

    @property
    def range_clipped_high(self) -> np.ndarray | None:
        """Return True where the range's upper end lies outside its row (drawn as an arrow)."""
        if self.range_high is None:
            return None
        return self.range_high > self.window


def _row_scale(elements: tuple[str, ...], L: float) -> FloatArray:
    """Return s_e = L^-(number of rotational axes in element e)."""
    return np.array([L ** -sum(a in _ROTATIONAL for a in e.split('_')) for e in elements])


def snap_noise(values: FloatArray, floor: float, row_scale: FloatArray) -> FloatArray:
    """
    Return values with those whose row-scaled size is at most ``floor`` set to 0.

    A plan's achieved value of a forced-zero element is 1e-13 rather than 0; drawn on a row
    scaled to its own size it would look like a real value.

    :param values: element values.
    :param floor: threshold on ``|value * row_scale|``.
    :param row_scale: s_e per element.
    """
    values = np.asarray(values, dtype=float)
    return np.where(np.abs(values * row_scale) <= floor, 0.0, values)


def sign_matrix(analysis: Analysis, *, rtol: float = CLASSIFICATION_RTOL) -> np.ndarray:
    """
    Return the sign of every entry of the row-scaled B, with the classification's tolerance.

    :param analysis: the grasp's analysis.
    :param rtol: entries below rtol times the largest magnitude count as zero.
    :return: int array, shape (n_e, n_k), values -1, 0, +1.
    """
    Bs = analysis.B * analysis.row_scale[:, None]
    if Bs.size == 0:
        return np.zeros(Bs.shape, dtype=int)
    tol = rtol * float(np.max(np.abs(Bs)))
    return np.where(Bs > tol, 1, np.where(Bs < -tol, -1, 0)).astype(int)


def clean_ranges(grasp: Grasp, analysis: Analysis) -> dict[str, tuple[float, float]]:
    """
    Return each element's achievable range, with B's rounding-level entries taken as zero.

    :func:`~compliance_planner.planning.element_ranges` on the raw B turns an entry of 1e-16
    (a contact frame rotated by pi) times an unbounded spring into an infinite range for an
    element that the classification calls ``zero``. Here B's entries below the classification
    tolerance are zeroed first, so that the ranges drawn agree with the sign table.

    :param grasp: the grasp.
    :param analysis: its analysis.
    :return: element -> (min, max), +-inf where unbounded.
    """
    B = np.where(sign_matrix(analysis) == 0, 0.0, analysis.B)
    return element_ranges(grasp, analysis=replace(analysis, B=B))


def _row_window(desired: FloatArray, achieved: FloatArray, low: FloatArray,
                high: FloatArray) -> FloatArray:
    """Return each row's half-width: ROW_MARGIN times its largest desired/achieved value."""
    out = np.empty(desired.size)
    for i in range(desired.size):
        m = max(abs(desired[i]), abs(achieved[i]))
        if m <= 0.0:
            ends = [abs(v) for v in (low[i], high[i]) if math.isfinite(v)]
            m = max(ends, default=0.0)
        out[i] = ROW_MARGIN * (m if m > 0.0 else 1.0)
    return out


def report_data(grasp: Grasp, plan_result: PlanResult | None = None, *,
                analysis: Analysis | None = None,
                ranges: Mapping[str, tuple[float, float]] | None = None) -> ReportData:
    """
    Prepare every number the report draws (no plotting, no matplotlib).

    :param grasp: the grasp.
    :param plan_result: a plan of this grasp, or None to show only its structure.
    :param analysis: its analysis (default the plan's, else computed).
    :param ranges: element -> (min, max); default computed by :func:`clean_ranges` over the
        contacts' own bounds (pass the plan's ``ranges`` when it was planned with extra bounds).
    :return: the report's data.
    """
    if analysis is None:
        analysis = plan_result.analysis if plan_result is not None else analyze_grasp(grasp)
    springs_all = None
    fingertip = None
    if plan_result is not None:
        fingertip = plan_result.fingertip_stiffness
        springs_all = {}
        for c in grasp.contacts:
            names = [f'{c.name}.{a}' for a in spring_axes(grasp.space, c.model)]
            if c.passive:
                springs_all[c.name] = np.asarray(c.stiffness, dtype=float)
            else:
                springs_all[c.name] = np.array([plan_result.springs[s] for s in names])
    contacts = []
    for c in grasp.contacts:
        axes = spring_axes(grasp.space, c.model)
        ellipsoid = None
        if fingertip is not None:
            k = 2 if grasp.space == 'planar' else 3
            ellipsoid = stiffness_ellipsoid(
                np.asarray(fingertip[c.name]['compliance_frame'], dtype=float)[:k, :k])
        upper = None if c.upper is None else np.asarray(c.upper, dtype=float)
        contacts.append(ContactView(
            name=c.name, model=c.model, passive=c.passive, position=c.pose.position.copy(),
            rotation=c.pose.rotation.copy(), spring_axes=axes,
            springs=None if springs_all is None else springs_all[c.name], upper=upper,
            ellipsoid=ellipsoid))
    common = {
        'source': grasp.source, 'space': grasp.space, 'axes': tuple(grasp.axes),
        'elements': tuple(analysis.elements), 'columns': tuple(analysis.columns),
        'passive_columns': tuple(analysis.passive_columns), 'signs': sign_matrix(analysis),
        'classes': tuple(analysis.classification[e] for e in analysis.elements),
        'rank': analysis.rank, 'length_scale': analysis.length_scale,
        'center_position': grasp.center.position.copy(),
        'center_rotation': grasp.center.rotation.copy(), 'contacts': tuple(contacts),
    }
    if plan_result is None:
        return ReportData(**common)
    if ranges is None:
        ranges = clean_ranges(grasp, analysis)
    low = np.array([ranges[e][0] for e in analysis.elements], dtype=float)
    high = np.array([ranges[e][1] for e in analysis.elements], dtype=float)
    desired = symmetric_to_elements(plan_result.desired_stiffness)
    achieved = symmetric_to_elements(plan_result.achieved_stiffness)
    culprit_names = {c.element for c in plan_result.culprits}
    s = _row_scale(analysis.elements, analysis.length_scale)
    floor = NOISE_RTOL * float(np.max(np.abs(np.concatenate([desired * s, achieved * s]))))
    center_desired = stiffness_ellipsoid(
        translational_block(grasp.space, plan_result.desired_stiffness))
    center_achieved = stiffness_ellipsoid(
        translational_block(grasp.space, plan_result.achieved_stiffness))
    lam = [np.abs(center_desired.radii), np.abs(center_achieved.radii)]
    lam += [np.abs(c.ellipsoid.radii) for c in contacts if c.ellipsoid is not None]
    lam_max = float(np.max(np.concatenate(lam), initial=0.0))
    scale = ELLIPSOID_FRACTION * analysis.length_scale / lam_max if lam_max > 0 else 0.0
    return ReportData(
        **common, has_plan=True, feasible=plan_result.feasible, desired=desired,
        achieved=achieved, weights=symmetric_to_elements(plan_result.weights),
        range_low=low, range_high=high,
        culprit=np.array([e in culprit_names for e in analysis.elements]),
        culprit_reasons=tuple(c.reason for c in plan_result.culprits),
        missing_springs=plan_result.missing_springs,
        window=_row_window(snap_noise(desired, floor, s), snap_noise(achieved, floor, s), low,
                           high), center_desired=center_desired,
        center_achieved=center_achieved, ellipsoid_scale=scale)


def build_report(grasp: Grasp) -> ReportData:
    """
    Analyze the grasp and, when it has a desired stiffness, plan it with ranges.

    :param grasp: the grasp.
    :return: the report's data.
    """
    analysis = analyze_grasp(grasp)
    if grasp.desired_stiffness is None:
        return report_data(grasp, analysis=analysis)
    result = plan_grasp(grasp, analysis=analysis)
    return report_data(grasp, result, analysis=analysis)


def png_size(png: bytes) -> tuple[int, int]:
    """
    Return (width, height) in pixels from a PNG's IHDR chunk.

    :param png: the file's bytes.
    :raises InputError: when the bytes are not a PNG.
    """
    if png[:8] != b'\x89PNG\r\n\x1a\n' or png[12:16] != b'IHDR':
        raise InputError('png', 'not a PNG file')
    width, height = struct.unpack('>II', png[16:24])
    return width, height


# ---------------------------------------------------------------------------------------------
# Rendering (matplotlib, imported lazily)


def _fmt(v: float) -> str:
    """Format a value for a label: 3 significant digits, inf as the symbol."""
    if math.isnan(v):
        return '?'
    if math.isinf(v):
        return '\u221e' if v > 0 else '\u2212\u221e'
    if v == 0 or 1e-3 <= abs(v) < 1e5:
        text = np.format_float_positional(v, precision=4, unique=False, fractional=False,
                                          trim='-')
    else:
        text = f'{v:.3g}'
    return text.replace('-', '\u2212')


def _group_bounds(names: tuple[str, ...], key) -> list[int]:
    """Return the indices where key(name) changes (group separators)."""
    return [i for i in range(1, len(names)) if key(names[i]) != key(names[i - 1])]


def _draw_sign_table(ax, data: ReportData) -> None:
    """Draw B's sign pattern (elements by springs) with each element's class beside it."""
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Rectangle
    n_e, n_k = data.signs.shape
    ax.set_title('Sign pattern of B (scaled rows), cf. eq. 12\u201317', fontsize=10, loc='left')
    if n_k:
        cmap = ListedColormap([SIGN_COLORS[-1], SIGN_COLORS[0], SIGN_COLORS[1]])
        ax.imshow(data.signs, cmap=cmap, vmin=-1, vmax=1, aspect='auto',
                  interpolation='nearest', extent=(-0.5, n_k - 0.5, n_e - 0.5, -0.5))
        symbol = {-1: '\u2212', 0: '0', 1: '+'}
        for i in range(n_e):
            for j in range(n_k):
                s = int(data.signs[i, j])
                ax.text(j, i, symbol[s], ha='center', va='center', fontsize=7,
                        color='#c8c8c8' if s == 0 else 'black')
        for j in _group_bounds(data.columns, lambda s: s.rsplit('.', 1)[0]):
            ax.axvline(j - 0.5, color='black', lw=0.8)
    else:
        ax.text(0.0, (n_e - 1) / 2, 'no planned springs', ha='center', va='center', fontsize=9)
    for i in _group_bounds(data.elements, lambda e: e.split('_')[0]):
        ax.axhline(i - 0.5, color='black', lw=0.6, xmax=n_k / (n_k + 2.6) if n_k else 1)
    x0 = n_k - 0.5 + 0.3
    for i, cls in enumerate(data.classes):
        ax.add_patch(Rectangle((x0, i - 0.45), 2.2, 0.9, color=CLASS_COLORS[cls], lw=0))
        ax.text(x0 + 1.1, i, cls, ha='center', va='center', fontsize=7, color='white',
                fontweight='bold')
    ax.set_xlim(-0.5, x0 + 2.3)
    ax.set_ylim(n_e - 0.5, -0.5)
    ax.set_xticks(list(range(n_k)) + [x0 + 1.1])
    ax.set_xticklabels(list(data.columns) + ['class'], rotation=90, fontsize=7)
    ax.set_yticks(range(n_e))
    ax.set_yticklabels(data.elements, fontsize=7)
    if data.culprit is not None:
        for label, bad in zip(ax.get_yticklabels(), data.culprit):
            if bad:
                label.set_color(CULPRIT_COLOR)
                label.set_fontweight('bold')
    ax.tick_params(length=0)
    for side in ('top', 'right'):
        ax.spines[side].set_visible(False)


def _draw_pattern(ax, data: ReportData) -> None:
    """Draw the n x n pattern of what each element of K_o can be, in the style of eq. 13/16."""
    from matplotlib.patches import Rectangle
    n = len(data.axes)
    k = 0
    for i in range(n):
        for j in range(i, n):
            cls = data.classes[k]
            bad = data.culprit is not None and bool(data.culprit[k])
            for (a, b) in {(i, j), (j, i)}:
                ax.add_patch(Rectangle((b - 0.5, a - 0.5), 1, 1, facecolor=CLASS_COLORS[cls],
                                       alpha=0.85, edgecolor='white', lw=1.5))
                if bad:
                    ax.add_patch(Rectangle((b - 0.42, a - 0.42), 0.84, 0.84, fill=False,
                                           edgecolor='black', lw=2.0, ls='--'))
                ax.text(b, a, CLASS_SYMBOLS[cls], ha='center', va='center', color='white',
                        fontsize=11 if n == 3 else 9, fontweight='bold')
            k += 1
    ax.set_xlim(-0.5, n - 0.5)
    ax.set_ylim(n - 0.5, -0.5)
    ax.set_aspect('equal')
    ax.set_xticks(range(n))
    ax.set_xticklabels(data.axes, fontsize=8)
    ax.set_yticks(range(n))
    ax.set_yticklabels(data.axes, fontsize=8)
    ax.xaxis.tick_top()
    ax.tick_params(length=0)
    for spine in ax.spines.values():
        spine.set_visible(False)
    note = ('0 forced zero, + only positive, \u2212 only negative, 0, \u00b1 free'
            + ('; dashed: culprit' if data.culprit is not None and data.culprit.any() else ''))
    ax.set_title('What K_o can be (cf. eq. 13, 16)', fontsize=10, loc='left', pad=18)
    ax.set_xlabel(note, fontsize=7)


def _draw_plan(ax, ax_text, data: ReportData) -> None:
    """Draw desired versus achieved per element, each row on its own scale, with its range."""
    n_e = len(data.elements)
    red = CULPRIT_COLOR
    ax.axvline(0.0, color='#888888', lw=0.8, zorder=0)
    desired, achieved = data.shown_desired, data.shown_achieved
    for i in range(n_e):
        w = data.window[i]
        ax.plot([-1, 1], [i, i], color='#eeeeee', lw=0.6, zorder=0)
        lo, hi = data.range_low[i], data.range_high[i]
        if not (math.isnan(lo) or math.isnan(hi)):
            a, b = max(lo / w, -1.0), min(hi / w, 1.0)
            if b >= a:
                ax.plot([a, b], [i, i], color=CLASS_COLORS[data.classes[i]], alpha=0.3,
                        lw=7, solid_capstyle='butt', zorder=1)
            if data.range_clipped_low[i]:
                ax.plot([-1.0], [i], marker='<', color=CLASS_COLORS[data.classes[i]],
                        alpha=0.6, ms=6, zorder=1)
            if data.range_clipped_high[i]:
                ax.plot([1.0], [i], marker='>', color=CLASS_COLORS[data.classes[i]],
                        alpha=0.6, ms=6, zorder=1)
        d, v = desired[i] / w, achieved[i] / w
        bad = bool(data.culprit[i])
        care = data.weights[i] > 0
        if bad:
            ax.plot([d, v], [i, i], color=red, lw=1.5, zorder=2)
        ax.plot([d], [i], marker='D', ms=6, mfc='none', mec='black' if care else '#aaaaaa',
                mew=1.2, zorder=3)
        ax.plot([v], [i], marker='X' if bad else 'o', ms=7 if bad else 5,
                color=red if bad else '#1f77b4', zorder=4)
        shown_d, shown_a = _fmt(desired[i]), _fmt(achieved[i])
        if bad and shown_d == shown_a:  # a culprit must not read as reached
            shown_d, shown_a = (f'{v:.7g}'.replace('-', '\u2212')
                                for v in (desired[i], achieved[i]))
        text = (f'{shown_d} \u2192 {shown_a} '
                f'{element_unit(data.elements[i])}  [{_fmt(lo)}, {_fmt(hi)}]'
                + ('' if care else '  (weight 0)'))
        ax_text.text(0.0, i, text, va='center', ha='left', fontsize=7,
                     color=red if bad else 'black', fontweight='bold' if bad else 'normal')
    ax.set_ylim(n_e - 0.5, -0.5)
    ax.set_xlim(-1.08, 1.08)
    ax.set_yticks([])
    ax.set_xticks([-1, 0, 1])
    ax.set_xticklabels(['\u2212', '0', '+'])
    ax.tick_params(length=0)
    for side in ('top', 'right', 'left'):
        ax.spines[side].set_visible(False)
    ax.set_title('Desired vs achieved' + ('' if data.feasible else ' (nearest plan)'),
                 fontsize=10, loc='left')
    ax.set_xlabel(f'each row scaled to \u00b1{ROW_MARGIN:g} max(|desired|, |achieved|)',
                  fontsize=7)
    ax_text.set_ylim(n_e - 0.5, -0.5)
    ax_text.set_xlim(0, 1)
    ax_text.axis('off')
    ax_text.set_title('desired \u2192 achieved  [range]', fontsize=8, loc='right')
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch
    handles = [Line2D([], [], marker='D', mfc='none', mec='black', ls='none', label='desired'),
               Line2D([], [], marker='o', color='#1f77b4', ls='none', label='achieved'),
               Line2D([], [], marker='X', color=red, ls='none', label='culprit'),
               Patch(color='#888888', alpha=0.3, label='range of the element alone'),
               Line2D([], [], marker='>', color='#888888', ls='none',
                      label='range goes on (\u221e: unbounded springs)')]
    ax.legend(handles=handles, loc='upper center', bbox_to_anchor=(0.75, -0.07), ncol=2,
              fontsize=7, frameon=False)


def _draw_springs(ax, data: ReportData) -> None:
    """Draw the planned (and fixed) spring stiffness of every contact as grouped bars."""
    from matplotlib.patches import Patch
    names = [c.name for c in data.contacts]
    width = 0.8 / max(max(len(c.spring_axes) for c in data.contacts), 1)
    top = 0.0
    for g, c in enumerate(data.contacts):
        k = len(c.spring_axes)
        for j, (axis, value) in enumerate(zip(c.spring_axes, c.springs)):
            x = g + (j - (k - 1) / 2) * width
            ax.bar(x, value, width * 0.9, color=AXIS_COLORS[axis],
                   alpha=0.45 if c.passive else 0.9, hatch='//' if c.passive else None,
                   edgecolor='white' if not c.passive else AXIS_COLORS[axis], lw=0.5)
            ax.text(x, value, ' ' + _fmt(value), ha='center', va='bottom', rotation=90,
                    fontsize=6)
            top = max(top, value)
            if c.upper is not None and math.isfinite(c.upper[j]):
                ax.plot([x - width * 0.45, x + width * 0.45], [c.upper[j]] * 2, color='black',
                        lw=1.2)
                top = max(top, c.upper[j])
    ax.set_xticks(range(len(names)))
    ax.set_xticklabels([n + (' (passive)' if c.passive else '')
                        for n, c in zip(names, data.contacts)], fontsize=8,
                       rotation=30 if len(names) > 4 else 0)
    ax.set_ylim(0, top * 1.25 if top > 0 else 1.0)
    ax.set_ylabel('N/m (tz: N\u00b7m/rad)', fontsize=8)
    ax.tick_params(labelsize=7)
    ax.set_title('Planned spring stiffness per contact', fontsize=10, loc='left')
    used = sorted({a for c in data.contacts for a in c.spring_axes}, key='xyztz'.find)
    handles = [Patch(color=AXIS_COLORS[a], label=f'{a} spring') for a in used]
    from matplotlib.lines import Line2D
    if any(c.upper is not None for c in data.contacts):
        handles.append(Line2D([], [], color='black', label='upper bound'))
    ax.legend(handles=handles, fontsize=7, ncol=len(handles), loc='upper left', frameon=False)
    for side in ('top', 'right'):
        ax.spines[side].set_visible(False)


def _ellipsoid_points(e: Ellipsoid, scale: float, R_ref_c: FloatArray, center: FloatArray,
                      planar: bool, n: int = 24) -> np.ndarray:
    """Return surface points (3, n, n) (planar: outline (2, n)) of an ellipsoid, ref frame."""
    radii = np.clip(e.radii, 0.0, None) * scale
    if planar:
        t = np.linspace(0, 2 * np.pi, 4 * n)
        local = np.vstack([np.cos(t), np.sin(t)]) * radii[:, None]
        return R_ref_c[:2, :2] @ e.axes @ local + center[:2, None]
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, n), np.linspace(0, np.pi, n // 2))
    sphere = np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)])
    pts = np.einsum('ij,jkl->ikl', R_ref_c @ e.axes @ np.diag(radii), sphere)
    return pts + center[:, None, None]


def _scale_note(data: ReportData) -> str:
    """Return the ellipsoid caption with its scale."""
    if data.ellipsoid_scale <= 0:
        return ''
    note = (f'Stiffness ellipsoids of K_t (translational block): semi-axis along each '
            f'eigenvector \u221d its eigenvalue, 1 mm \u2194 {_fmt(1e-3 / data.ellipsoid_scale)}'
            ' N/m (one scale for all).')
    if data.center_desired is not None and not data.center_desired.positive_semidefinite:
        note += ' Desired K_t has a negative eigenvalue (drawn as 0).'
    return note


def _drawable(P: np.ndarray) -> np.ndarray:
    """Return the points of the grasp panel, or raise when they cannot set axis limits."""
    with np.errstate(over='ignore', invalid='ignore'):
        ok = np.isfinite(P).all() and np.isfinite(P.max(axis=0) - P.min(axis=0)).all()
    if not ok:
        raise InputError('report', 'the grasp is too large to draw: its extent or its '
                                   'stiffness ellipsoids overflow')
    return P


def _draw_grasp(fig, spec, data: ReportData):
    """Draw contacts, their frames, the compliance centre and the ellipsoids (3D or 2D)."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch
    planar = data.space == 'planar'
    L = data.length_scale
    arrow = 0.3 * L
    R_c = data.center_rotation
    c0 = data.center_position
    ax = fig.add_subplot(spec) if planar else fig.add_subplot(spec, projection='3d')
    pts = [c0] + [c.position for c in data.contacts]
    frame_axes = ('x', 'y') if planar else ('x', 'y', 'z')
    desired_color, achieved_color = '#ff7f0e', '#1f77b4'
    if planar:
        for c in data.contacts:
            ax.plot(*c.position[:2], 'o', color='black', ms=6, zorder=5)
            for k, a in enumerate(frame_axes):
                d = c.rotation[:2, k] * arrow
                ax.annotate('', xy=c.position[:2] + d, xytext=c.position[:2],
                            arrowprops={'arrowstyle': '->', 'color': AXIS_COLORS[a], 'lw': 1.5})
                pts.append(c.position + np.append(d, 0.0))
            ax.annotate(c.name + (' (passive)' if c.passive else ''), c.position[:2],
                        xytext=(6, 6), textcoords='offset points', fontsize=8)
        for k, a in enumerate(frame_axes):
            d = R_c[:2, k] * arrow * 0.7
            ax.annotate('', xy=c0[:2] + d, xytext=c0[:2],
                        arrowprops={'arrowstyle': '->', 'color': AXIS_COLORS[a], 'lw': 1.0,
                                    'ls': '--'})
        ax.plot(*c0[:2], marker='*', color='black', ms=12, zorder=6)
        ax.annotate('O', c0[:2], xytext=(8, -12), textcoords='offset points', fontsize=9,
                    fontweight='bold')
        if data.center_achieved is not None:
            s = data.ellipsoid_scale
            for e, color, ls, fill in ((data.center_desired, desired_color, '--', False),
                                       (data.center_achieved, achieved_color, '-', True)):
                xy = _ellipsoid_points(e, s, R_c, c0, True)
                ax.plot(xy[0], xy[1], color=color, ls=ls, lw=1.5)
                if fill:
                    ax.fill(xy[0], xy[1], color=color, alpha=0.2)
                pts += list(np.vstack([xy, np.zeros(xy.shape[1])]).T)
            for c in data.contacts:
                xy = _ellipsoid_points(c.ellipsoid, s, R_c, c.position, True)
                ax.fill(xy[0], xy[1], color=achieved_color, alpha=0.2)
                ax.plot(xy[0], xy[1], color=achieved_color, lw=0.8)
                pts += list(np.vstack([xy, np.zeros(xy.shape[1])]).T)
        P = _drawable(np.array(pts))
        lo, hi = P[:, :2].min(axis=0), P[:, :2].max(axis=0)
        pad = 0.1 * max(float(np.max(hi - lo)), L)
        lo, hi = lo - pad, hi + pad
        box = ax.get_position()
        ratio = (box.width * FIGSIZE[0]) / (box.height * FIGSIZE[1])
        span = hi - lo
        want = np.array([max(span[0], span[1] * ratio), max(span[1], span[0] / ratio)])
        mid = 0.5 * (lo + hi)
        ax.set_xlim(mid[0] - want[0] / 2, mid[0] + want[0] / 2)
        ax.set_ylim(mid[1] - want[1] / 2, mid[1] + want[1] / 2)
        ax.set_aspect('equal', adjustable='box')
        ax.set_xlabel('x (m)', fontsize=8)
        ax.set_ylabel('y (m)', fontsize=8)
        ax.grid(True, color='#eeeeee')
    else:
        for c in data.contacts:
            ax.scatter(*c.position, color='black', s=20, depthshade=False)
            for k, a in enumerate(frame_axes):
                d = c.rotation[:, k] * arrow
                ax.quiver(*c.position, *d, color=AXIS_COLORS[a], lw=1.5,
                          arrow_length_ratio=0.2)
                pts.append(c.position + d)
            ax.text(*(c.position + 0.05 * L), c.name + (' (passive)' if c.passive else ''),
                    fontsize=8)
        for k, a in enumerate(frame_axes):
            d = R_c[:, k] * arrow * 0.7
            ax.quiver(*c0, *d, color=AXIS_COLORS[a], lw=0.8, linestyle='--',
                      arrow_length_ratio=0.15)
        ax.scatter(*c0, marker='*', color='black', s=120, depthshade=False)
        ax.text(*c0, '   O', fontsize=9, fontweight='bold', ha='left', va='top')
        if data.center_achieved is not None:
            s = data.ellipsoid_scale
            X = _ellipsoid_points(data.center_desired, s, R_c, c0, False)
            ax.plot_wireframe(*X, color=desired_color, lw=0.5, alpha=0.7,
                              rstride=2, cstride=2)
            pts += list(X.reshape(3, -1).T)
            for e, where in [(data.center_achieved, c0)] + [
                    (c.ellipsoid, c.position) for c in data.contacts]:
                X = _ellipsoid_points(e, s, R_c, where, False)
                ax.plot_surface(*X, color=achieved_color, alpha=0.25, lw=0, shade=True)
                pts += list(X.reshape(3, -1).T)
        P = _drawable(np.array(pts))
        mid = 0.5 * (P.min(axis=0) + P.max(axis=0))
        half = 0.55 * max(float(np.max(P.max(axis=0) - P.min(axis=0))), L)
        ax.set_xlim(mid[0] - half, mid[0] + half)
        ax.set_ylim(mid[1] - half, mid[1] + half)
        ax.set_zlim(mid[2] - half, mid[2] + half)
        ax.set_box_aspect((1, 1, 1))
        for label, setter in (('x (m)', ax.set_xlabel), ('y (m)', ax.set_ylabel),
                              ('z (m)', ax.set_zlabel)):
            setter(label, fontsize=8)
        ax.tick_params(labelsize=6)
    normal = 'x' if planar else 'z'
    handles = [Line2D([], [], color=AXIS_COLORS[a], label=f'contact {a} axis'
                      + (' (inward normal)' if a == normal else '')) for a in frame_axes]
    handles.append(Line2D([], [], marker='*', color='black', ls='none',
                          label='compliance centre (dashed: its frame)'))
    if data.center_achieved is not None:
        handles += [Line2D([], [], color=desired_color, ls='--', label='desired K_t'),
                    Patch(color=achieved_color, alpha=0.3, label='achieved K_t (centre, tips)')]
    if planar:
        ax.legend(handles=handles, fontsize=7, loc='upper left', frameon=False)
    else:  # below the 3D box, in figure coordinates: inside the canvas whatever the layout
        box = spec.get_position(fig)
        fig.legend(handles=handles, fontsize=7, loc='upper center', ncol=2, frameon=False,
                   bbox_to_anchor=(0.5 * (box.x0 + box.x1), box.y0 + 0.01))
    title = 'Grasp in the reference frame'
    ax.set_title(title, fontsize=10, loc='left')
    return ax


def render_report(data: ReportData, *, dpi: int = DEFAULT_DPI, palette: bool = False) -> bytes:
    """
    Draw the report and return it as PNG bytes of exactly ``FIGSIZE * dpi`` pixels.

    :param data: from :func:`report_data` or :func:`build_report`.
    :param dpi: resolution; the PNG is ``round(16 * dpi) x round(10 * dpi)`` pixels.
    :param palette: write a 256-colour palette PNG (about 3 times smaller; for docs).
    :return: the PNG file's bytes.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.gridspec import GridSpec, GridSpecFromSubplotSpec
    fig = Figure(figsize=FIGSIZE, dpi=dpi)
    FigureCanvasAgg(fig)
    n_k = len(data.columns)
    sign_width = 0.9 + 0.045 * (n_k + 3)
    if data.has_plan:
        gs = GridSpec(2, 3, figure=fig, width_ratios=[sign_width, 1.45, 1.5],
                      height_ratios=[1.7, 1.0], left=0.06, right=0.985, top=0.9,
                      bottom=0.1, wspace=0.12, hspace=0.45)
        top_mid = GridSpecFromSubplotSpec(1, 2, subplot_spec=gs[0, 1], width_ratios=[1.0, 1.0],
                                          wspace=0.02)
        ax_sign = fig.add_subplot(gs[0, 0])
        _draw_sign_table(ax_sign, data)
        ax_plan = fig.add_subplot(top_mid[0, 0])
        ax_text = fig.add_subplot(top_mid[0, 1])
        _draw_plan(ax_plan, ax_text, data)
        bottom = GridSpecFromSubplotSpec(1, 2, subplot_spec=gs[1, 0:2],
                                         width_ratios=[0.8, 1.6], wspace=0.25)
        _draw_pattern(fig.add_subplot(bottom[0, 0]), data)
        _draw_springs(fig.add_subplot(bottom[0, 1]), data)
        _draw_grasp(fig, gs[:, 2], data)
    else:
        gs = GridSpec(2, 2, figure=fig, width_ratios=[sign_width, 2.4],
                      height_ratios=[1.7, 1.0], left=0.06, right=0.985, top=0.9,
                      bottom=0.1, wspace=0.12, hspace=0.45)
        _draw_sign_table(fig.add_subplot(gs[0, 0]), data)
        _draw_pattern(fig.add_subplot(gs[1, 0]), data)
        _draw_grasp(fig, gs[:, 1], data)
    n_e = len(data.elements)
    if not data.has_plan:
        verdict = 'no desired_stiffness in the file: structure only'
    elif data.feasible:
        verdict = 'desired stiffness: feasible'
    else:
        verdict = f'desired stiffness: infeasible ({len(data.culprit_reasons)} culprits)'
    passive = f', passive: {", ".join(data.passive_columns)}' if data.passive_columns else ''
    fig.suptitle(f'{Path(data.source).name} \u2014 {data.space}, {n_k} planned springs, '
                 f'rank {data.rank} of {n_e} elements{passive} \u2014 {verdict}',
                 fontsize=13, x=0.06, ha='left')
    notes = [_scale_note(data)] if data.has_plan else []
    if data.culprit_reasons:
        shown = data.culprit_reasons[:3]
        notes += ['Culprits: ' + '; '.join(shown)
                  + (f'; and {len(data.culprit_reasons) - 3} more' if len(
                      data.culprit_reasons) > 3 else '')]
    if data.missing_springs:
        notes.append(f'The requested elements need {data.missing_springs} more independent '
                     'springs to be set freely.')
    text = '\n'.join(textwrap.fill(t, 230) for t in notes if t)
    if text:
        fig.text(0.06, 0.01, text, fontsize=7.5, va='bottom', ha='left')
    buf = io.BytesIO()
    fig.savefig(buf, format='png', dpi=dpi)
    if not palette:
        return buf.getvalue()
    from PIL import Image  # a dependency of matplotlib
    image = Image.open(io.BytesIO(buf.getvalue())).convert('RGB')
    small = io.BytesIO()
    quantized = image.quantize(colors=256, method=Image.Quantize.MEDIANCUT)
    quantized.save(small, format='PNG', optimize=True)
    return small.getvalue()


def write_report(grasp: Grasp, path: str | Path, *, dpi: int = DEFAULT_DPI,
                 palette: bool = False) -> tuple[int, int]:
    """
    Build, render and write the report of a grasp; nothing is written when a step fails.

    :param grasp: the grasp.
    :param path: output file; must end in ``.png``.
    :param dpi: resolution.
    :param palette: write a 256-colour palette PNG.
    :return: (width, height) of the PNG in pixels.
    :raises InputError: for a bad path or dpi (and whatever planning raises for bad input).
    """
    path = Path(path)
    if path.suffix.lower() != '.png':
        raise InputError('--out', f'the report is a PNG file; give a name ending in .png, got '
                                  f'{str(path)!r}')
    if not 10 <= dpi <= 600:
        raise InputError('--dpi', f'expected 10 to 600, got {dpi}')
    png = render_report(build_report(grasp), dpi=dpi, palette=palette)
    try:
        path.write_bytes(png)
    except OSError as exc:
        raise InputError('--out', f'cannot write {str(path)!r}: {exc.strerror}') from None
    return png_size(png)


def _cmd_report(args) -> int:
    """Run ``compliance-planner report``."""
    out = Path(args.out)
    grasp = load_grasp_args(args)[0]
    warn_zero_weights(grasp, args.file)
    warn_grasp(grasp)
    width, height = write_report(grasp, out, dpi=args.dpi, palette=args.palette)
    print(f'wrote {out} ({width} x {height} px)')
    return EXIT_OK


def add_parser(subparsers) -> None:
    """
    Register ``report`` with the ``compliance-planner`` command.

    :param subparsers: the command's ``add_subparsers()`` object.
    """
    p = subparsers.add_parser(
        'report', help='a PNG picture: sign table, desired vs achieved, springs, grasp',
        description='Draw a plannability report of a grasp file into a PNG (headless). '
                    'Without a desired_stiffness only the sign table and the grasp are drawn. '
                    'Exit status 0 when written (also for an infeasible plan), 2 for bad input '
                    '(nothing is written).')
    p.add_argument('file', help='grasp file (YAML)')
    p.add_argument('--out', required=True, help='PNG file to write')
    p.add_argument('--dpi', type=int, default=DEFAULT_DPI,
                   help=f'resolution, 10 to 600 (default {DEFAULT_DPI}: '
                        f'{int(FIGSIZE[0] * DEFAULT_DPI)} x {int(FIGSIZE[1] * DEFAULT_DPI)} px)')
    p.add_argument('--palette', action='store_true',
                   help='256-colour PNG, about 3 times smaller (used for the README images)')
    add_hand_options(p)
    p.set_defaults(func=_cmd_report)
