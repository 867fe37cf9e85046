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

"""The picture report: its numbers against the plan and by hand, the PNG, the command."""

import math
from pathlib import Path
import struct
import subprocess
import sys

from compliance_planner.api import analyze, forward, load_grasp, plan
from compliance_planner.cli import EXIT_BAD_INPUT, EXIT_OK, main
from compliance_planner.report import (
    build_report, DEFAULT_DPI, FIGSIZE, png_size, render_report, report_data, ROW_MARGIN,
    sign_matrix, stiffness_ellipsoid,
)
from compliance_planner.spatial import symmetric_to_elements
import numpy as np
import pytest
import yaml

ROOT = Path(__file__).resolve().parent.parent
PNG_SIGNATURE = b'\x89PNG\r\n\x1a\n'
Q_ROT_Y = [0.0, math.sqrt(0.5), 0.0, math.sqrt(0.5)]  # +90 deg about y: z -> +x
Q_ROT_Y_NEG = [0.0, -math.sqrt(0.5), 0.0, math.sqrt(0.5)]  # -90 deg about y: z -> -x


def _planar(desired=None, upper=None) -> dict:
    """Return a three-finger planar grasp; f3's frame is turned by pi (rounding in B)."""
    contacts = [{'name': 'f1', 'position': [-0.03, 0.02], 'orientation': 0.0},
                {'name': 'f2', 'position': [-0.03, -0.02], 'orientation': 0.0},
                {'name': 'f3', 'position': [0.03, 0.01], 'orientation': math.pi}]
    if upper is not None:
        for c in contacts:
            c['bounds'] = {'max': [upper, upper]}
    data = {'space': 'planar', 'compliance_center': {'position': [0.0, 0.0]},
            'contacts': contacts}
    if desired is not None:
        data['desired_stiffness'] = np.asarray(desired, dtype=float).tolist()
    return data


def _spatial(desired=None) -> dict:
    """Return a three-finger spatial grasp (one soft finger), desired optional."""
    data = {'space': 'spatial', 'contacts': [
        {'name': 'thumb', 'position': [0.04, 0.0, 0.0], 'orientation': Q_ROT_Y_NEG},
        {'name': 'index', 'position': [-0.04, 0.02, 0.01], 'orientation': Q_ROT_Y},
        {'name': 'middle', 'position': [-0.04, -0.02, 0.01], 'orientation': Q_ROT_Y,
         'model': 'soft_finger'}]}
    if desired is not None:
        data['desired_stiffness'] = np.asarray(desired, dtype=float).tolist()
    return data


def _write(tmp_path: Path, name: str, data: dict) -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


def _feasible_desired(data: dict, tmp_path: Path, springs) -> np.ndarray:
    """Return a K_o that the grasp realises by construction: forward of given springs."""
    grasp = load_grasp(_write(tmp_path, 'tmp_structure.yaml', data))
    return forward(grasp, np.asarray(springs, dtype=float)).stiffness


# ---------------------------------------------------------------------------------------------
# the data behind the picture


def test_sign_table_matches_the_hand_computed_planar_pattern(tmp_path):
    """Rows g = [d, r x d]: x_phi = -r_y for x springs, y_phi = r_x for y springs (eq. 12)."""
    grasp = load_grasp(_write(tmp_path, 'g.yaml', _planar()))
    data = report_data(grasp)
    assert data.columns == ('f1.x', 'f1.y', 'f2.x', 'f2.y', 'f3.x', 'f3.y')
    expected = np.array([
        [1, 0, 1, 0, 1, 0],      # x_x
        [0, 0, 0, 0, 0, 0],      # x_y: f3's 1e-16 entries count as zero
        [-1, 0, 1, 0, -1, 0],    # x_phi = -r_y: f1 above, f2 below, f3 above the centre
        [0, 1, 0, 1, 0, 1],      # y_y
        [0, -1, 0, -1, 0, 1],    # y_phi = r_x: f1, f2 left, f3 right
        [1, 1, 1, 1, 1, 1],      # phi_phi
    ])
    np.testing.assert_array_equal(data.signs, expected)
    assert data.classes == ('positive', 'zero', 'free', 'positive', 'free', 'positive')
    assert not data.has_plan and data.desired is None and data.window is None


@pytest.mark.parametrize('space', ['planar', 'spatial'])
def test_classes_beside_the_table_follow_from_its_signs(tmp_path, space):
    """Each row's class is the one its signs imply, and the analysis' own class."""
    grasp = load_grasp(_write(tmp_path, 'g.yaml', _planar() if space == 'planar'
                              else _spatial()))
    an = analyze(grasp)
    data = report_data(grasp, analysis=an)
    for row, cls, element in zip(data.signs, data.classes, data.elements):
        implied = ('free' if (row > 0).any() and (row < 0).any() else 'positive'
                   if (row > 0).any() else 'negative' if (row < 0).any() else 'zero')
        assert cls == implied == an.classification[element]
    np.testing.assert_array_equal(sign_matrix(an) != 0, data.signs != 0)


def test_plotted_numbers_come_from_the_plan(tmp_path):
    """Desired, achieved, springs and fingertip blocks are the plan's; achieved is forward's."""
    springs = [400.0, 700.0, 300.0, 900.0, 650.0, 500.0]
    K_des = _feasible_desired(_planar(), tmp_path, springs)
    grasp = load_grasp(_write(tmp_path, 'g.yaml', _planar(K_des)))
    result = plan(grasp)
    data = report_data(grasp, result)
    assert data.has_plan and data.feasible is True
    np.testing.assert_allclose(data.desired, symmetric_to_elements(K_des))
    np.testing.assert_allclose(data.achieved, symmetric_to_elements(result.achieved_stiffness))
    planned = np.concatenate([c.springs for c in data.contacts])
    np.testing.assert_allclose(planned, [result.springs[s] for s in result.columns])
    # independent: the drawn springs, pushed forward, give the drawn achieved values
    np.testing.assert_allclose(symmetric_to_elements(forward(grasp, planned).stiffness),
                               data.achieved, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(data.achieved, data.desired, rtol=1e-6, atol=1e-6)
    assert not data.culprit.any() and data.culprit_reasons == ()
    # each row spans +-ROW_MARGIN times its largest value
    m = np.maximum(np.abs(data.shown_desired), np.abs(data.shown_achieved))
    nonzero = m > 0
    np.testing.assert_allclose(data.window[nonzero], ROW_MARGIN * m[nonzero])


def test_culprits_are_marked_where_the_plan_names_them(tmp_path):
    """Asking x_y != 0 (forced zero) and x_phi > 0 on a grasp makes them culprits."""
    K = np.diag([500.0, 2000.0, 2.0])
    K[0, 1] = K[1, 0] = 100.0
    grasp = load_grasp(_write(tmp_path, 'g.yaml', _planar(K)))
    result = plan(grasp)
    data = report_data(grasp, result)
    assert data.feasible is False
    named = {c.element for c in result.culprits}
    assert 'x_y' in named
    assert {e for e, bad in zip(data.elements, data.culprit) if bad} == named
    assert data.culprit_reasons == tuple(c.reason for c in result.culprits)
    # x_y is forced zero: achieved is rounding noise, drawn as exactly 0
    i = data.elements.index('x_y')
    assert abs(data.achieved[i]) < 1e-9 and data.shown_achieved[i] == 0.0
    assert data.window[i] == pytest.approx(ROW_MARGIN * 100.0)


def test_ranges_infinite_without_bounds_and_clipped(tmp_path):
    """Unbounded springs: x_x in [0, inf) drawn with an arrow; forced zeros stay [0, 0]."""
    springs = [400.0, 700.0, 300.0, 900.0, 650.0, 500.0]
    K_des = _feasible_desired(_planar(), tmp_path, springs)
    grasp = load_grasp(_write(tmp_path, 'g.yaml', _planar(K_des)))
    data = report_data(grasp, plan(grasp))
    lo = dict(zip(data.elements, data.range_low))
    hi = dict(zip(data.elements, data.range_high))
    assert (lo['x_x'], hi['x_x']) == (0.0, math.inf)
    assert (lo['x_phi'], hi['x_phi']) == (-math.inf, math.inf)
    assert (lo['x_y'], hi['x_y']) == (0.0, 0.0)  # not +-inf from f3's 1e-16 entries
    clipped = dict(zip(data.elements, data.range_clipped_high))
    assert clipped['x_x'] and not clipped['x_y']


def test_ranges_with_bounds_are_sums_over_the_springs(tmp_path):
    """With every spring in [0, 1000]: x_x <= 3 * 1000, y_phi in [-1000 (0.03 + 0.03), 30]."""
    K_des = _feasible_desired(_planar(), tmp_path, [400.0, 700.0, 300.0, 900.0, 650.0, 500.0])
    grasp = load_grasp(_write(tmp_path, 'g.yaml', _planar(K_des, upper=1000.0)))
    data = report_data(grasp, plan(grasp))
    r = {e: (a, b) for e, a, b in zip(data.elements, data.range_low, data.range_high)}
    np.testing.assert_allclose(r['x_x'], (0.0, 3000.0))
    np.testing.assert_allclose(r['y_phi'], (-60.0, 30.0))
    phi_phi_max = 1000.0 * (2 * 0.02 ** 2 + 0.01 ** 2 + 3 * 0.03 ** 2)  # r_y^2 and r_x^2
    np.testing.assert_allclose(r['phi_phi'], (0.0, phi_phi_max))
    assert not data.range_clipped_high[data.elements.index('x_y')]


def test_ellipsoid_radii_are_eigenvalues_and_axis_aligned_for_diagonal_k():
    """diag(100, 300, 200): radii 100, 200, 300 along x, z, y; a rotated K keeps its radii."""
    e = stiffness_ellipsoid(np.diag([100.0, 300.0, 200.0]))
    np.testing.assert_allclose(e.radii, [100.0, 200.0, 300.0])
    np.testing.assert_allclose(np.abs(e.axes), np.eye(3)[:, [0, 2, 1]], atol=1e-12)
    c, s = math.cos(0.4), math.sin(0.4)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    e = stiffness_ellipsoid(R @ np.diag([100.0, 300.0, 200.0]) @ R.T)
    np.testing.assert_allclose(e.radii, [100.0, 200.0, 300.0])
    np.testing.assert_allclose(np.abs(e.axes.T @ R), np.eye(3)[[0, 2, 1]], atol=1e-12)
    np.testing.assert_allclose(e.axes @ np.diag(e.radii) @ e.axes.T, e.matrix, atol=1e-9)


@pytest.mark.parametrize('space', ['planar', 'spatial'])
def test_ellipsoids_come_from_the_translational_blocks(tmp_path, space):
    """Centre: eigenvalues of K_t desired/achieved; the fingertip K_t sum to the achieved one."""
    if space == 'planar':
        data_in, k = _planar(), 2
        springs = [400.0, 700.0, 300.0, 900.0, 650.0, 500.0]
    else:
        data_in, k = _spatial(), 3
        springs = [400.0, 700.0, 300.0, 900.0, 650.0, 500.0, 350.0, 450.0, 550.0, 0.3]
    K_des = _feasible_desired(data_in, tmp_path, springs)
    data_in['desired_stiffness'] = K_des.tolist()
    grasp = load_grasp(_write(tmp_path, 'g.yaml', data_in))
    result = plan(grasp)
    data = report_data(grasp, result)
    np.testing.assert_allclose(data.center_desired.radii, np.linalg.eigvalsh(K_des[:k, :k]))
    np.testing.assert_allclose(data.center_achieved.radii,
                               np.linalg.eigvalsh(result.achieved_stiffness[:k, :k]))
    tips = sum(c.ellipsoid.matrix for c in data.contacts)
    np.testing.assert_allclose(tips, result.achieved_stiffness[:k, :k], rtol=1e-9, atol=1e-9)
    for c in data.contacts:
        assert c.ellipsoid.matrix.shape == (k, k)
    lam_max = max(float(np.max(np.abs(e.radii))) for e in
                  [data.center_desired, data.center_achieved] + [c.ellipsoid
                                                                 for c in data.contacts])
    assert data.ellipsoid_scale * lam_max == pytest.approx(0.5 * data.length_scale)


# ---------------------------------------------------------------------------------------------
# the picture


def _ihdr(png: bytes) -> tuple[int, int]:
    """Read width and height straight from the IHDR chunk (independent of png_size)."""
    assert png[:8] == PNG_SIGNATURE
    length, kind = struct.unpack('>I4s', png[8:16])
    assert (length, kind) == (13, b'IHDR')
    return struct.unpack('>II', png[16:24])


@pytest.mark.parametrize('case', ['planar', 'spatial', 'planar_no_desired',
                                  'spatial_no_desired'])
def test_png_has_the_fixed_size(tmp_path, case):
    """Every layout gives a PNG of FIGSIZE * dpi pixels."""
    space = case.split('_')[0]
    data_in = _planar() if space == 'planar' else _spatial()
    if 'no_desired' not in case:
        n = 3 if space == 'planar' else 6
        data_in['desired_stiffness'] = (np.eye(n) * 500.0).tolist()
    grasp = load_grasp(_write(tmp_path, 'g.yaml', data_in))
    png = render_report(build_report(grasp))
    assert _ihdr(png) == (int(FIGSIZE[0] * DEFAULT_DPI), int(FIGSIZE[1] * DEFAULT_DPI))
    assert png_size(png) == _ihdr(png)
    assert len(png) > 20_000  # something was drawn


def test_dpi_and_palette_keep_the_size_predictable(tmp_path):
    """At dpi 50 the PNG is 800 x 500; the palette PNG has the same size and is smaller."""
    grasp = load_grasp(_write(tmp_path, 'g.yaml', _spatial(np.eye(6) * 500.0)))
    data = build_report(grasp)
    full = render_report(data, dpi=50)
    small = render_report(data, dpi=50, palette=True)
    assert _ihdr(full) == _ihdr(small) == (800, 500)
    assert len(small) < len(full)


# ---------------------------------------------------------------------------------------------
# the command


def test_cli_writes_the_report(tmp_path, capsys):
    path = _write(tmp_path, 'g.yaml', _planar(np.diag([500.0, 2000.0, 2.0])))
    out = tmp_path / 'r.png'
    assert main(['report', str(path), '--out', str(out), '--dpi', '40']) == EXIT_OK
    assert _ihdr(out.read_bytes()) == (640, 400)
    assert 'r.png' in capsys.readouterr().out


def test_cli_writes_the_report_of_an_infeasible_plan_with_status_0(tmp_path):
    K = np.diag([500.0, 2000.0, 2.0])
    K[0, 1] = K[1, 0] = 100.0
    path = _write(tmp_path, 'g.yaml', _planar(K))
    out = tmp_path / 'r.png'
    assert main(['report', str(path), '--out', str(out), '--dpi', '30']) == EXIT_OK
    assert out.read_bytes()[:8] == PNG_SIGNATURE


@pytest.mark.parametrize('problem', ['bad_file', 'missing_file', 'not_png', 'no_dir',
                                     'asymmetric', 'bad_dpi'])
def test_cli_bad_input_is_status_2_and_writes_nothing(tmp_path, capsys, problem):
    path = _write(tmp_path, 'g.yaml', _planar())
    out = tmp_path / 'r.png'
    args = ['report', str(path), '--out', str(out)]
    if problem == 'bad_file':
        path.write_text('space: planar\ncontacts: [{name: a, position: [0, 0, 0]}]\n')
    elif problem == 'missing_file':
        args[1] = str(tmp_path / 'nope.yaml')
    elif problem == 'not_png':
        out = tmp_path / 'r.svg'
        args[3] = str(out)
    elif problem == 'no_dir':
        out = tmp_path / 'missing' / 'r.png'
        args[3] = str(out)
    elif problem == 'asymmetric':
        K = np.eye(3)
        K[0, 1] = 5.0
        _write(tmp_path, 'g.yaml', _planar(K))
    elif problem == 'bad_dpi':
        args += ['--dpi', '0']
    assert main(args) == EXIT_BAD_INPUT
    assert not out.exists()
    assert 'error' in capsys.readouterr().err


def test_nothing_but_the_renderer_imports_matplotlib():
    """The core, the api, the cli with its extensions and report's data half stay light."""
    code = '\n'.join([
        'import sys',
        'import compliance_planner.api, compliance_planner.cli as cli',
        'cli.build_parser()',
        'import compliance_planner.report as r',
        'g = compliance_planner.api.grasp_from_dict(dict(space="planar", contacts=['
        'dict(name="a", position=[0.1, 0.0])], desired_stiffness=[[1, 0, 0], [0, 0, 0], '
        '[0, 0, 0]]))',
        'r.build_report(g)',
        'print("matplotlib" in sys.modules)'])
    done = subprocess.run([sys.executable, '-c', code], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == 'False'


@pytest.mark.parametrize('name', ['l_peg_3d', 'l_peg_3d without desired_stiffness'])
def test_the_grasp_legend_is_inside_the_canvas_in_either_layout(tmp_path, monkeypatch, name):
    """The 3D panel's legend, below it: whole on the canvas, with or without a plan."""
    from matplotlib.figure import Figure
    data = yaml.safe_load((ROOT / 'config' / 'examples' / 'l_peg_3d.yaml').read_text())
    if 'without' in name:
        del data['desired_stiffness']
    figures = []
    save = Figure.savefig
    monkeypatch.setattr(Figure, 'savefig',
                        lambda fig, *a, **k: figures.append(fig) or save(fig, *a, **k))
    assert main(['report', str(_write(tmp_path, 'g.yaml', data)), '--out',
                 str(tmp_path / 'r.png')]) == EXIT_OK
    fig = figures[-1]
    renderer = fig.canvas.get_renderer()
    candidates = fig.legends + [ax.get_legend() for ax in fig.axes if ax.get_legend()]
    legends = [lg for lg in candidates
               if any('compliance centre' in t.get_text() for t in lg.get_texts())]
    assert len(legends) == 1
    box, canvas = legends[0].get_window_extent(renderer), fig.bbox
    assert (box.x0 >= canvas.x0 and box.x1 <= canvas.x1 and box.y0 >= canvas.y0
            and box.y1 <= canvas.y1), (box, canvas)
