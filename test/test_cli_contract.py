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
The command's output contract as README.md documents it, checked against hand computations.

Each expectation comes from the README's text (field names, units, frames, orders) and from
eq. 5 worked out here (K_o = sum k g g^T, g = [d; p x d]), not from the code's own output.
"""

import json
import math
from pathlib import Path

import compliance_planner.cli as cli
from compliance_planner.spatial import element_names
import numpy as np
import pytest
import yaml

EXAMPLES = Path(__file__).resolve().parent.parent / 'config' / 'examples'
ABOVE = [[0.05, 0.0, 0.02], [-0.03, 0.04, 0.03], [-0.02, -0.05, 0.01]]
#: Contact frames turned about z by these angles (rad), so that the two frames differ.
TURNS = [0.4, -1.1, 2.0]
#: Distinct springs along each contact's x, y, z (N/m).
SPRINGS = [[100.0, 250.0, 400.0], [150.0, 300.0, 500.0], [120.0, 220.0, 330.0]]


def rot_z(a):
    """Return the rotation by a about z."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def upper(K):
    """Return the upper triangle, row-major (README "Conventions")."""
    n = K.shape[0]
    return np.array([K[i, j] for i in range(n) for j in range(i, n)])


def spring_g(p, d):
    """Return g = [d; p x d] of a spring along d at p (about the origin)."""
    return np.concatenate([d, np.cross(p, d)])


def target(springs=SPRINGS):
    """Return sum k g g^T over the contacts' springs along their turned frames (eq. 5)."""
    K = np.zeros((6, 6))
    for p, a, ks in zip(ABOVE, TURNS, springs):
        R = rot_z(a)
        for axis, k in enumerate(ks):
            g = spring_g(np.array(p), R[:, axis])
            K += k * np.outer(g, g)
    return K


def write_grasp(tmp_path, desired, name='grasp.yaml', center=(0.0, 0.0, 0.0)):
    """Write the three turned point contacts with a desired K_o; return the path."""
    contacts = []
    for i, (p, a) in enumerate(zip(ABOVE, TURNS)):
        contacts.append({'name': f'f{i}', 'position': p,
                         'orientation': [0.0, 0.0, math.sin(a / 2), math.cos(a / 2)]})
    data = {'space': 'spatial', 'compliance_center': {'position': list(center)},
            'contacts': contacts}
    if desired is not None:
        data['desired_stiffness'] = np.asarray(desired, dtype=float).tolist()
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return str(path)


def strict_json(text):
    """Parse text as one strict JSON object (NaN and Infinity refused)."""
    def refuse(name):
        raise AssertionError(f'{name} in the JSON output: not strict JSON')
    return json.loads(text, parse_constant=refuse)


def run(capsys, argv):
    """Run the command in-process; return (exit status, stdout, stderr)."""
    rc = cli.main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


def test_analyze_json_b_is_eq5_unscaled(tmp_path, capsys):
    """B's column for a spring is upper(g g^T) in N/m, N/rad, N*m/rad: not row-scaled."""
    rc, out, _ = run(capsys, ['analyze', write_grasp(tmp_path, None), '--json'])
    assert rc == 0
    data = strict_json(out)
    assert data['elements'] == list(element_names('spatial'))
    B = np.array(data['B'])
    for i, (p, a) in enumerate(zip(ABOVE, TURNS)):
        for axis, name in enumerate('xyz'):
            g = spring_g(np.array(p), rot_z(a)[:, axis])
            col = data['columns'].index(f'f{i}.{name}')
            np.testing.assert_allclose(B[:, col], upper(np.outer(g, g)), rtol=1e-9,
                                       atol=1e-12)


def test_plan_json_fingertip_stiffness_in_both_frames(tmp_path, capsys):
    """README: compliance_frame and contact_frame 3x3 of the translational springs."""
    rc, out, _ = run(capsys, ['plan', write_grasp(tmp_path, target()), '--json'])
    assert rc == 0
    data = strict_json(out)
    assert data['feasible'] is True
    for i, (a, ks) in enumerate(zip(TURNS, SPRINGS)):
        frames = data['fingertip_stiffness'][f'f{i}']
        np.testing.assert_allclose(frames['contact_frame'], np.diag(ks), rtol=1e-7, atol=1e-6)
        R = rot_z(a)  # contact frame in the compliance frame (both about the grasp's axes)
        np.testing.assert_allclose(frames['compliance_frame'], R @ np.diag(ks) @ R.T,
                                   rtol=1e-7, atol=1e-6)
    np.testing.assert_allclose(data['desired_stiffness'], target(), rtol=1e-12)


def infeasible(tmp_path, capsys):
    """Plan a target that misses many elements; return the JSON and the text outputs."""
    K = target()
    K[3:, 3:] += np.diag([5.0, -2.0, 3.0])  # rotational block off what the springs give
    K[0, 4] = K[4, 0] = K[0, 4] - 40.0
    K[1, 2] = K[2, 1] = K[1, 2] + 25.0
    path = write_grasp(tmp_path, K)
    rc, out, _ = run(capsys, ['plan', path, '--json', '--ranges'])
    assert rc == 1
    rc_text, text, _ = run(capsys, ['plan', path, '--ranges'])
    assert rc_text == 1
    return K, strict_json(out), text


def test_plan_json_achieved_residual_and_culprits_agree_with_eq5(tmp_path, capsys):
    K, data, _ = infeasible(tmp_path, capsys)
    assert data['feasible'] is False
    # achieved: the K_o of the planned springs, by eq. 5
    springs = [[data['springs'][f'f{i}.{a}'] for a in 'xyz'] for i in range(3)]
    achieved = target(springs)
    np.testing.assert_allclose(data['achieved_stiffness'], achieved, rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(data['desired_stiffness'], K, rtol=1e-12)
    # residual: element -> achieved - desired
    elements = data['elements']
    res = dict(zip(elements, upper(achieved) - upper(K)))
    assert list(data['residual']) == elements
    for e in elements:
        assert data['residual'][e] == pytest.approx(res[e], rel=1e-6, abs=1e-6)
    # culprits: each with element, desired, achieved, classification, reason
    culprits = data['culprits']
    assert culprits
    # misses compared in the row-scaled units of docs/theory.md: s_e = L^-(rotational axes)
    L = data['length_scale']
    size = {e: abs(v) * L ** -sum(a.startswith('r') for a in e.split('_'))
            for e, v in res.items()}
    peak = max(size.values())
    named = [c['element'] for c in culprits]
    for c in culprits:
        assert set(c) == {'element', 'desired', 'achieved', 'classification', 'reason'}
        e = c['element']
        assert c['desired'] == pytest.approx(upper(K)[elements.index(e)], rel=1e-12)
        assert c['achieved'] == pytest.approx(upper(achieved)[elements.index(e)], rel=1e-6,
                                              abs=1e-6)
        assert c['classification'] == data['classification'][e]
        assert c['classification'] in {'zero', 'positive', 'negative', 'free'}
        assert c['reason'].startswith(e)
    # every element that misses by much is named, the largest misses first
    big = {e for e, v in size.items() if v > 1e-3 * peak}
    assert len(big) > 3 and big <= set(named)
    sizes = [size[e] for e in named]
    assert all(a >= b - 1e-9 * peak for a, b in zip(sizes, sizes[1:]))
    # missing_springs: requested elements (weight 1, not forced zero) less the one trace
    # identity x_rx + y_ry + z_rz = 0, less the rank of their rows of B
    B = np.array(data['B'])
    req = [i for i, e in enumerate(elements) if data['classification'][e] != 'zero']
    rank = np.linalg.matrix_rank(B[req] / np.abs(B[req]).max(axis=1, keepdims=True))
    assert data['requested_rank'] == rank
    trace = int(all(data['classification'][e] != 'zero' for e in ('x_rx', 'y_ry', 'z_rz')))
    assert data['missing_springs'] == max(0, len(req) - trace - rank)


def test_plan_text_names_every_culprit_and_the_json_ranges(tmp_path, capsys):
    _, data, text = infeasible(tmp_path, capsys)
    assert text.count('feasible: no (nearest plan below)') == 1
    section = text.split('\nculprits:\n', 1)[1].split('\n\n', 1)[0]
    for c in data['culprits']:
        assert c['element'] in section
    ranges = text.split('achievable ranges (N/m, N/rad, N*m/rad; compliance frame):\n')[1]
    rows = {}
    for line in ranges.splitlines():
        e, span = line.split(None, 1)
        lo, hi = span.strip('[]').split(', ')
        rows[e] = (float(lo), float(hi))
    assert list(rows) == data['elements']
    for e, (lo, hi) in data['ranges'].items():
        assert lo is None or rows[e][0] == pytest.approx(lo, rel=1e-5)
        assert hi is None or rows[e][1] == pytest.approx(hi, rel=1e-5)
        assert (hi is not None) or rows[e][1] == math.inf
        assert rows[e][0] <= rows[e][1]


def test_analyze_text_pattern_is_written_with_the_class_signs(tmp_path, capsys):
    """README: each element 0 (zero), + / - (sign-fixed) or +- (free), as eq. 13 and 16."""
    path = write_grasp(tmp_path, None)
    rc, out, _ = run(capsys, ['analyze', path, '--json'])
    classes = strict_json(out)['classification']
    rc, text, _ = run(capsys, ['analyze', path])
    assert rc == 0
    grid = text.rstrip('\n').splitlines()[-7:]
    axes = grid[0].split()
    assert axes == ['x', 'y', 'z', 'rx', 'ry', 'rz']
    sign = {'zero': '0', 'positive': '+', 'negative': '-', 'free': '+-'}
    seen = set()
    for i, line in enumerate(grid[1:]):
        cells = line.split()
        assert cells[0] == axes[i]
        for j, cell in enumerate(cells[1:]):
            e = f'{axes[min(i, j)]}_{axes[max(i, j)]}'
            assert cell == sign[classes[e]], e
            seen.add(classes[e])
    assert {'positive', 'negative'} <= seen  # the case checks both signs


def test_forward_json_fields_as_the_readme_lists_them(tmp_path, capsys):
    """elements, stiffness (with the preload term), spring_stiffness (eq. 5), preload."""
    data = yaml.safe_load(Path(write_grasp(tmp_path, None)).read_text())
    for c, ks in zip(data['contacts'], SPRINGS):
        c['stiffness'] = ks
    path = tmp_path / 'springs.yaml'
    path.write_text(yaml.safe_dump(data))
    rc, out, _ = run(capsys, ['forward', str(path), '--json'])
    assert rc == 0
    got = strict_json(out)
    assert set(got) == {'elements', 'stiffness', 'spring_stiffness', 'preload_stiffness'}
    np.testing.assert_allclose(got['spring_stiffness'], target(), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(got['preload_stiffness'], np.zeros((6, 6)), atol=0.0)
    np.testing.assert_allclose(got['stiffness'], target(), rtol=1e-9, atol=1e-9)


def test_scan_json_candidates_in_the_order_of_the_line(tmp_path, capsys):
    """Each candidate is the plan about that centre, from the line's start to its end."""
    K = target()
    path = write_grasp(tmp_path, K)
    rc, out, _ = run(capsys, ['scan', path, '--line', '0', '0', '0', '0.2', '0', '0',
                              '--steps', '3', '--json'])
    data = strict_json(out)
    assert list(data) == ['candidates']
    candidates = data['candidates']
    expected = [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.2, 0.0, 0.0]]
    np.testing.assert_allclose([c['position'] for c in candidates], expected, atol=1e-15)
    # the desired K_o is the springs' about the origin only: plannable there alone
    assert [c['feasible'] for c in candidates] == [True, False, False]
    assert rc == 0
    for c, centre in zip(candidates, expected):
        assert set(c) == {'position', 'feasible', 'culprits', 'classification'}
        # another reader: analyze and plan of the grasp with its centre moved there
        moved = write_grasp(tmp_path, K, name='moved.yaml', center=centre)
        _, out, _ = run(capsys, ['analyze', moved, '--json'])
        assert c['classification'] == strict_json(out)['classification']
        _, out, _ = run(capsys, ['plan', moved, '--json'])
        plan = strict_json(out)
        assert c['feasible'] == plan['feasible']
        assert [k['element'] for k in c['culprits']] == [k['element'] for k in plan['culprits']]
    rc, text, _ = run(capsys, ['scan', path, '--point', '0.2', '0', '0', '0.1', '0', '0'])
    assert rc == 1  # no candidate plannable
    assert [line.split(']')[0] for line in text.splitlines()] == ['[0.2, 0, 0', '[0.1, 0, 0']


def test_ctrl_c_exits_130_without_a_traceback(tmp_path, capsys, monkeypatch):
    """README: Ctrl-C stops any command with exit status 130 and no traceback."""
    import compliance_planner.api as api

    def interrupted(grasp):
        raise KeyboardInterrupt
    monkeypatch.setattr(api, 'analyze', interrupted)
    rc, out, err = run(capsys, ['analyze', write_grasp(tmp_path, None)])
    assert rc == 130
    assert out == '' and 'Traceback' not in err and 'interrupted' in err


def test_report_rows_culprits_and_reasons_as_docs_report_md_says(tmp_path, capsys):
    """Each row spans +-1.25 max(|desired|, |achieved|); every culprit marked, reasons kept."""
    from compliance_planner.api import load_grasp, plan
    from compliance_planner.report import report_data
    K, data, _ = infeasible(tmp_path, capsys)
    grasp = load_grasp(write_grasp(tmp_path, K, name='again.yaml'))
    result = plan(grasp)
    rd = report_data(grasp, result)
    desired, achieved = upper(K), upper(np.array(data['achieved_stiffness']))
    for i, e in enumerate(rd.elements):
        m = max(abs(desired[i]), abs(achieved[i]))
        if m > 1e-6 * np.abs(desired).max():  # (rounding noise is drawn as 0)
            assert rd.window[i] == pytest.approx(1.25 * m, rel=1e-6), e
    named = [c['element'] for c in data['culprits']]
    assert len(named) > 3
    assert [e for e, c in zip(rd.elements, rd.culprit) if c] == [
        e for e in data['elements'] if e in named]
    assert rd.culprit_reasons == tuple(c['reason'] for c in data['culprits'])


def test_report_dpi_bounds_are_10_and_600_inclusive(tmp_path, capsys, monkeypatch):
    """docs/report.md: exit 2 for a --dpi outside 10..600 (its ends are inside)."""
    import compliance_planner.report as report
    png = (b'\x89PNG\r\n\x1a\n' + b'\x00\x00\x00\rIHDR' + (16).to_bytes(4, 'big')
           + (10).to_bytes(4, 'big') + b'\x08\x02\x00\x00\x00')
    monkeypatch.setattr(report, 'render_report', lambda data, dpi, palette: png)
    path = write_grasp(tmp_path, target())
    for dpi, status in ((10, 0), (600, 0), (9, 2), (601, 2)):
        out = tmp_path / f'r{dpi}.png'
        rc = cli.main(['report', path, '--out', str(out), '--dpi', str(dpi)])
        capsys.readouterr()
        assert rc == status, dpi
        assert out.exists() == (status == 0)


def test_report_bad_input_leaves_an_existing_png_as_it_was(tmp_path, capsys):
    """docs/report.md: on bad input nothing is written (rendered in memory first)."""
    data = yaml.safe_load(Path(write_grasp(tmp_path, target())).read_text())
    data['contacts'][0]['position'] = [1e154, 1e154, 1e154]  # too large to draw
    path = tmp_path / 'huge.yaml'
    path.write_text(yaml.safe_dump(data))
    out = tmp_path / 'r.png'
    out.write_bytes(b'the report of yesterday')
    with np.errstate(all='ignore'):
        rc = cli.main(['report', str(path), '--out', str(out)])
    assert rc == 2, capsys.readouterr().err
    assert out.read_bytes() == b'the report of yesterday'


def test_library_to_dict_is_strict_json_with_unbounded_ranges(tmp_path):
    """PlanResult.to_dict() is the JSON of `plan --json`: `null` for an unbounded range."""
    from compliance_planner.api import load_grasp, plan
    out = plan(load_grasp(write_grasp(tmp_path, target())), ranges=True).to_dict()
    data = strict_json(json.dumps(out, allow_nan=False))
    assert data['ranges']['x_x'] == [0.0, None]


def test_report_units_and_a_negative_desired_eigenvalue():
    """README units N/m, N/rad, N*m/rad; docs/report.md: a negative eigenvalue is said."""
    from compliance_planner.report import element_unit, stiffness_ellipsoid
    assert [element_unit(e) for e in ('x_y', 'x_rx', 'rz_ry', 'y_phi', 'phi_phi')] == [
        'N/m', 'N/rad', 'N*m/rad', 'N/rad', 'N*m/rad']
    e = stiffness_ellipsoid(np.diag([100.0, -5.0, 50.0]))
    np.testing.assert_allclose(e.radii, [-5.0, 50.0, 100.0])
    assert not e.positive_semidefinite
    assert stiffness_ellipsoid(np.diag([100.0, 0.0, 50.0])).positive_semidefinite


@pytest.mark.parametrize('dont_care', [(), ('rx', 'ry', 'rz'), ('x', 'rz')])
def test_plan_json_missing_springs_counts_the_requested_elements(tmp_path, capsys, dont_care):
    """
    missing_springs = requested elements - the trace identity - the rank of their rows of B.

    Requested: weight > 0 and not forced zero; x_rx + y_ry + z_rz = 0 for every spring (eq.
    11), so asking all three costs one equation no spring supplies (docs/theory.md).
    """
    W = np.ones((6, 6))
    axes = ['x', 'y', 'z', 'rx', 'ry', 'rz']
    for a in dont_care:  # every element of these axes is a don't-care
        W[axes.index(a), :] = W[:, axes.index(a)] = 0.0
    data = yaml.safe_load(Path(write_grasp(tmp_path, target())).read_text())
    data['weights'] = W.tolist()
    path = tmp_path / 'weighted.yaml'
    path.write_text(yaml.safe_dump(data))
    rc, out, _ = run(capsys, ['plan', str(path), '--json'])
    got = strict_json(out)
    elements = got['elements']
    w = upper(W)
    req = [i for i, e in enumerate(elements) if w[i] > 0 and got['classification'][e] != 'zero']
    B = np.array(got['B'])[req]
    rank = np.linalg.matrix_rank(B / np.abs(B).max(axis=1, keepdims=True))
    trace = int(all(w[elements.index(e)] > 0 and got['classification'][e] != 'zero'
                    for e in ('x_rx', 'y_ry', 'z_rz')))
    assert got['requested_rank'] == rank
    assert got['missing_springs'] == max(0, len(req) - trace - rank)
    assert rc == (0 if got['feasible'] else 1)


def test_print_json_writes_numpy_non_finite_values_as_null():
    """One strict JSON object: numpy scalars and arrays too, NaN and inf as null."""
    import io
    buf = io.StringIO()
    cli.print_json({'a': np.float64('inf'), 'b': np.array([1.0, np.nan]), 'c': np.int64(3),
                    'd': [float('-inf')], 'e': {'f': np.float32(0.5)},
                    'g': np.float32('nan')}, buf)
    assert buf.getvalue().endswith('}\n')
    assert strict_json(buf.getvalue()) == {'a': None, 'b': [1.0, None], 'c': 3, 'd': [None],
                                           'e': {'f': 0.5}, 'g': None}


def test_analyze_json_passive_columns_and_length_scale(tmp_path, capsys):
    """A contact with fixed springs is passive: its springs are not columns of B."""
    data = yaml.safe_load(Path(write_grasp(tmp_path, None)).read_text())
    data['contacts'][2]['stiffness'] = [300.0, 300.0, 800.0]
    path = tmp_path / 'passive.yaml'
    path.write_text(yaml.safe_dump(data))
    rc, out, _ = run(capsys, ['analyze', str(path), '--json'])
    assert rc == 0
    got = strict_json(out)
    assert got['passive_columns'] == ['f2.x', 'f2.y', 'f2.z']
    assert got['columns'] == [f'f{i}.{a}' for i in range(2) for a in 'xyz']
    assert np.shape(got['B']) == (21, 6)
    # docs/theory.md: L, the largest contact distance from the centre (m)
    assert got['length_scale'] == pytest.approx(max(np.linalg.norm(p) for p in ABOVE))


def readme_fields(command):
    """Return the backticked names of README's `<command> --json` bullet."""
    import re
    text = (Path(__file__).resolve().parent.parent / 'README.md').read_text()
    bullet = re.search(rf'^- `{command} --json[^`]*`:(.*?)(?=^- |^\S)', text, re.S | re.M)
    assert bullet, command
    return set(re.findall(r'`([A-Za-z_]+)`', bullet.group(1)))


def test_every_json_field_is_one_the_readme_lists(tmp_path, capsys):
    """The README's field lists and the JSON keys agree (a key renamed or undocumented)."""
    path = write_grasp(tmp_path, target())
    _, out, _ = run(capsys, ['analyze', path, '--json'])
    analyze = set(strict_json(out))
    assert analyze <= readme_fields('analyze')
    assert {'space', 'axes', 'elements', 'columns', 'B', 'classification', 'rank'} <= analyze
    for extra in ([], ['--ranges']):
        _, out, _ = run(capsys, ['plan', path, '--json', *extra])
        assert set(strict_json(out)) - analyze <= readme_fields('plan')
    _, out, _ = run(capsys, ['scan', path, '--point', '0', '0', '0', '--json'])
    candidate = strict_json(out)['candidates'][0]
    assert {'candidates'} | set(candidate) <= readme_fields('scan')
    data = yaml.safe_load(Path(path).read_text())
    for c in data['contacts']:
        c['stiffness'] = [100.0, 100.0, 100.0]
    springs = tmp_path / 'springs.yaml'
    springs.write_text(yaml.safe_dump(data))
    _, out, _ = run(capsys, ['forward', str(springs), '--json'])
    assert set(strict_json(out)) <= readme_fields('forward')
