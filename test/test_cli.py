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


"""The compliance-planner command: exit status and JSON fields, on grasp files in tmp_path."""

import json
import os
from pathlib import Path
import subprocess
import sys

# not "from compliance_planner import cli": the package's lazy __getattr__ recurses on it
import compliance_planner.cli as cli
from compliance_planner.spatial import element_names
import numpy as np
import pytest
import yaml

EXAMPLES = Path(__file__).resolve().parent.parent / 'config' / 'examples'
ABOVE = [[0.05, 0.0, 0.02], [-0.03, 0.04, 0.03], [-0.02, -0.05, 0.01]]


def write_grasp(tmp_path, desired, *, name='grasp.yaml', stiffness=None, **extra):
    """Write a grasp of three aligned point contacts above the centre; return its path."""
    contacts = []
    for i, p in enumerate(ABOVE):
        c = {'name': f'f{i}', 'position': p, 'orientation': [0.0, 0.0, 0.0, 1.0]}
        if stiffness is not None:
            c['stiffness'] = stiffness
        contacts.append(c)
    data = {'space': 'spatial', 'compliance_center': {'position': [0.0, 0.0, 0.0]},
            'contacts': contacts, **extra}
    if desired is not None:
        data['desired_stiffness'] = np.asarray(desired, dtype=float).tolist()
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return str(path)


def feasible_target():
    """Return the K_o of 300 N/m on every spring (plannable by construction)."""
    K = np.zeros((6, 6))
    for p in ABOVE:
        for d in np.eye(3):
            g = np.concatenate([d, np.cross(p, d)])
            K += 300.0 * np.outer(g, g)
    return K


def run(capsys, argv):
    """Run the command in-process; return (exit status, stdout, stderr)."""
    rc = cli.main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


ANALYZE_FIELDS = {'space', 'axes', 'elements', 'columns', 'B', 'classification', 'rank'}


def test_analyze_json(tmp_path, capsys):
    rc, out, _ = run(capsys, ['analyze', write_grasp(tmp_path, None), '--json'])
    assert rc == 0
    data = json.loads(out)
    assert ANALYZE_FIELDS <= set(data)
    assert data['elements'] == list(element_names('spatial'))
    assert data['columns'] == [f'f{i}.{a}' for i in range(3) for a in 'xyz']
    assert np.shape(data['B']) == (21, 9)
    assert data['classification']['x_ry'] == 'positive'
    assert data['classification']['x_y'] == 'zero'
    assert data['rank'] == int(np.linalg.matrix_rank(np.array(data['B'])))


def test_analyze_text(tmp_path, capsys):
    rc, out, _ = run(capsys, ['analyze', write_grasp(tmp_path, None)])
    assert rc == 0
    assert 'x_ry' in out and 'positive' in out and 'rank' in out
    assert 'no spring to plan' not in out
    # every contact passive (the forward example): the zero classes are explained
    forward = Path(__file__).resolve().parent.parent / 'config' / 'examples' / 'forward'
    rc, out, _ = run(capsys, ['analyze', str(forward / 'l_peg_3d_springs.yaml')])
    assert rc == 0
    assert 'rank 0 of 21 elements, 0 planned springs' in out
    assert 'no spring to plan (every contact is passive)' in out


def test_forward_json(tmp_path, capsys):
    path = write_grasp(tmp_path, None, stiffness=[300.0, 300.0, 300.0])
    rc, out, _ = run(capsys, ['forward', path, '--json'])
    assert rc == 0
    data = json.loads(out)
    assert {'elements', 'stiffness'} <= set(data)
    np.testing.assert_allclose(data['stiffness'], feasible_target(), rtol=1e-12, atol=1e-9)


def test_bundled_forward_example_gives_what_the_plan_of_its_grasp_achieves(capsys):
    """Forward on the L-peg with its springs = the K_o plan finds for l_peg_3d.yaml (eq. 5)."""
    examples = Path(__file__).resolve().parent.parent / 'config' / 'examples'
    rc, out, _ = run(capsys, ['forward', str(examples / 'forward' / 'l_peg_3d_springs.yaml'),
                              '--json'])
    assert rc == 0
    forward = json.loads(out)
    rc, out, _ = run(capsys, ['plan', str(examples / 'l_peg_3d.yaml'), '--json'])
    assert rc == 0
    plan = json.loads(out)
    assert plan['feasible'] is True and forward['elements'] == plan['elements']
    springs = yaml.safe_load((examples / 'forward' / 'l_peg_3d_springs.yaml').read_text())
    for c in springs['contacts']:  # the plan's springs are the file's (a unique plan)
        for axis, k in zip('xyz', c['stiffness']):
            assert plan['springs'][f'{c["name"]}.{axis}'] == pytest.approx(k, rel=1e-9)
    K = np.array(forward['stiffness'])
    np.testing.assert_allclose(K, plan['achieved_stiffness'], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(K, K.T, rtol=0.0, atol=1e-9)
    assert np.linalg.eigvalsh(K).min() > 0.0


@pytest.mark.parametrize('ranges', [False, True])
def test_plan_json_feasible(tmp_path, capsys, ranges):
    argv = ['plan', write_grasp(tmp_path, feasible_target()), '--json']
    rc, out, _ = run(capsys, argv + (['--ranges'] if ranges else []))
    assert rc == 0
    data = json.loads(out)
    assert ANALYZE_FIELDS | {'feasible', 'springs', 'fingertip_stiffness',
                             'achieved_stiffness', 'residual', 'culprits'} <= set(data)
    assert data['feasible'] is True and data['culprits'] == []
    assert set(data['springs']) == set(data['columns'])
    assert all(v == pytest.approx(300.0, rel=1e-9) for v in data['springs'].values())
    frames = data['fingertip_stiffness']['f0']
    assert set(frames) == {'compliance_frame', 'contact_frame'}
    np.testing.assert_allclose(frames['contact_frame'], np.eye(3) * 300.0, rtol=1e-9)
    np.testing.assert_allclose(data['achieved_stiffness'], feasible_target(), rtol=1e-9,
                               atol=1e-9)
    assert set(data['residual']) == set(element_names('spatial'))
    if ranges:
        assert data['ranges']['x_x'] == [0.0, None]  # unbounded above: JSON null
        assert data['ranges']['x_y'] == [0.0, 0.0]
    else:
        assert 'ranges' not in data


def test_plan_infeasible_exits_1_and_still_prints_the_nearest_plan(tmp_path, capsys):
    K = feasible_target()
    K[0, 4] = K[4, 0] = -3.0  # x_ry is sign-fixed positive here
    rc, out, _ = run(capsys, ['plan', write_grasp(tmp_path, K), '--json'])
    assert rc == 1
    data = json.loads(out)
    assert data['feasible'] is False
    reasons = {c['element']: c['reason'] for c in data['culprits']}
    assert reasons['x_ry'] == 'x_ry can only be positive with these contacts; -3 was asked'
    assert len(data['springs']) == 9
    rc, out, _ = run(capsys, ['plan', write_grasp(tmp_path, K)])
    assert rc == 1
    assert 'feasible: no' in out and 'x_ry can only be positive' in out


@pytest.mark.parametrize('command', ['analyze', 'forward', 'plan'])
def test_bad_file_exits_2(tmp_path, capsys, command):
    path = tmp_path / 'bad.yaml'
    path.write_text(yaml.safe_dump({'contacts': [{'name': 'a', 'position': [0.0, 1.0]}]}))
    rc, out, err = run(capsys, [command, str(path)])
    assert rc == 2
    assert out == ''
    assert 'contacts[0].position' in err and 'expected 3 values' in err
    assert f'error: {path}: contacts[0].position' in err  # which file (README: file, field)


def test_plan_without_desired_stiffness_exits_2(tmp_path, capsys):
    rc, _, err = run(capsys, ['plan', write_grasp(tmp_path, None)])
    assert rc == 2
    assert 'desired_stiffness' in err


def test_command_runs_as_a_module(tmp_path):
    # the real entry point in a subprocess: exit status 1 and strict JSON on stdout
    K = feasible_target()
    K[0, 4] = K[4, 0] = -3.0
    proc = subprocess.run([sys.executable, '-m', 'compliance_planner.cli', 'plan',
                           write_grasp(tmp_path, K), '--json'],
                          capture_output=True, text=True, timeout=60,
                          cwd=Path(__file__).resolve().parent.parent)
    assert proc.returncode == 1, proc.stderr
    assert json.loads(proc.stdout)['feasible'] is False


def test_a_large_output_whose_reader_goes_away_ends_with_the_pipe_status():
    """
    `scan --json | head -c 10` on an output of megabytes: exit 141, not 0 on a cut output.

    One write of the whole text into the pipe came back short when the reader left, without
    an error, and the command ended with 0 (an empty stderr, a cut JSON); written in pieces,
    a later piece meets the closed pipe.
    """
    root = Path(__file__).resolve().parent.parent
    proc = subprocess.Popen(
        [sys.executable, '-m', 'compliance_planner.cli', 'scan',
         str(root / 'config' / 'examples' / 'l_peg_3d.yaml'), '--line', '0', '0', '0', '0.1',
         '0', '0', '--steps', '1500', '--json'],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=str(root))
    try:
        assert len(proc.stdout.read(10)) == 10  # the first bytes, then the reader is gone
        proc.stdout.close()
        err = proc.stderr.read().decode()
        assert proc.wait(timeout=120) == cli.EXIT_PIPE_CLOSED, err
        assert err == ''
    finally:
        proc.kill()
        proc.wait()


def test_output_to_a_closed_pipe_is_not_a_traceback(tmp_path):
    # `compliance-planner plan FILE | head`: the reader gone before the first line
    import os
    read_end, write_end = os.pipe()
    os.close(read_end)
    try:
        proc = subprocess.run([sys.executable, '-m', 'compliance_planner.cli', 'plan',
                               write_grasp(tmp_path, feasible_target())], stdout=write_end,
                              stderr=subprocess.PIPE, text=True, timeout=60,
                              cwd=Path(__file__).resolve().parent.parent)
    finally:
        os.close(write_end)
    assert proc.returncode == cli.EXIT_PIPE_CLOSED
    assert proc.stderr == ''


def test_module_tools_report_bad_input_in_one_line(tmp_path, capsys):
    import compliance_planner.bag_io as bag_io
    import compliance_planner.scenarios as scenarios
    not_a_bag = tmp_path / 'notes.txt'
    not_a_bag.write_text('# not a bag\n' * 10)
    for argv, words in ((['info', str(tmp_path / 'missing.mcap')], 'No such file'),
                        (['info', str(not_a_bag)], 'does not parse')):
        assert bag_io.main(argv) == 2
        err = capsys.readouterr().err
        assert err.startswith('python -m compliance_planner.bag_io: error: ' + argv[1])
        assert words in err and err.count('\n') == 1
    assert scenarios.main(['--out', str(tmp_path), 'bogus']) == 2
    err = capsys.readouterr().err
    assert err.startswith('python -m compliance_planner.scenarios: error: scenario: '
                          "unknown 'bogus'")


def test_scenarios_default_parameter_file_does_not_depend_on_the_working_directory(
        tmp_path, monkeypatch, capsys):
    import compliance_planner.scenarios as scenarios
    monkeypatch.chdir(tmp_path)  # no config/ here
    assert scenarios.main(['--out', str(tmp_path / 'bags'), '--inputs-only',
                           '--duration-ms', '20', 'sphere_grasp']) == 0
    assert (tmp_path / 'bags' / 'sphere_grasp.mcap').stat().st_size > 0


def test_scenarios_write_the_planner_outputs_unless_inputs_only(tmp_path, capsys):
    """
    ``python -m compliance_planner.scenarios``: inputs and the offline replay's outputs.

    By default a bag gets the planner's outputs too (its docstring: the committed bags are
    regenerated so); ``--inputs-only`` writes the planner's input topics alone.
    """
    import compliance_planner.bag_io as bag_io
    import compliance_planner.scenarios as scenarios
    topics = {}
    for flag in ([], ['--inputs-only']):
        out = tmp_path / ('inputs' if flag else 'both')
        assert scenarios.main(['--out', str(out), '--duration-ms', '20'] + flag
                              + ['sphere_grasp']) == 0
        topics[bool(flag)] = {i.topic for i in bag_io.list_topics(out / 'sphere_grasp.mcap')}
    assert topics[True] == set(bag_io.INPUT_TOPICS) & topics[False]
    assert {'/fingers/index/stiffness', '/diagnostics'} <= topics[False] - topics[True]


@pytest.mark.parametrize('args, field', [
    (['--point', '0', '0'], '--point'),  # 2 values for a spatial grasp
    (['--line', '0', '0', '0', '1'], '--line'),  # 4 values instead of 6
    (['--line', '0', '0', '0', '0', '0', '0.1', '--steps', '0'], '--steps'),
    (['--point', '0', 'nan', '0'], '--point'),
    (['--line', '0', '0', '0', '0', '0', '0.1', '--steps', str(10 ** 20)], '--steps'),
])
def test_scan_bad_candidates_exit_2_naming_the_option(tmp_path, capsys, args, field):
    path = write_grasp(tmp_path, np.diag([100.0, 100.0, 100.0, 1.0, 1.0, 1.0]))
    assert cli.main(['scan', str(path), *args]) == cli.EXIT_BAD_INPUT
    assert f'error: {field}:' in capsys.readouterr().err


def test_numbers_beyond_a_double_in_a_grasp_file_exit_2(tmp_path, capsys):
    path = Path(write_grasp(tmp_path, np.diag([100.0, 100.0, 100.0, 1.0, 1.0, 1.0])))
    data = yaml.safe_load(path.read_text())
    data['contacts'][0]['position'][0] = 10 ** 400  # YAML ints are unbounded
    path.write_text(yaml.safe_dump(data))
    assert cli.main(['plan', str(path)]) == cli.EXIT_BAD_INPUT
    assert 'contacts[0].position: holds a number too large for a double' in (
        capsys.readouterr().err)


@pytest.mark.parametrize('out, tolerance, expected', [
    ('missing_dir/o.mcap', '1e-9', 'no directory'),
    ('.', '1e-9', 'is a directory'),
    ('IN', '1e-9', 'is IN.mcap itself'),
    ('HARDLINK', '1e-9', 'is IN.mcap itself'),  # (resolve() does not see a hard link)
    ('FIFO', '1e-9', 'is a pipe or socket'),  # (its writer seeks; opening it would block)
    ('READONLY/o.mcap', '1e-9', 'cannot write'),
    ('o.mcap', '-1', '--tolerance: expected a finite value >= 0'),
    ('o.mcap', 'nan', '--tolerance: expected a finite value >= 0'),
])
def test_replay_refuses_bad_out_and_tolerance_before_replaying(
        tmp_path, capsys, monkeypatch, out, tolerance, expected):
    import shutil
    bag = tmp_path / 'in.mcap'
    shutil.copy(Path(__file__).resolve().parent / 'data' / 'sphere_grasp.mcap', bag)
    before = bag.read_bytes()
    monkeypatch.chdir(tmp_path)
    target = str(bag) if out == 'IN' else out
    if out == 'HARDLINK':
        target = str(tmp_path / 'link.mcap')
        os.link(bag, target)
    if out == 'FIFO':
        target = str(tmp_path / 'fifo')
        os.mkfifo(target)
    if out.startswith('READONLY'):  # a file the directory cannot take (root may write any)
        import compliance_planner.replay as replay_module

        def refuse(path, mode='r', *args, **kwargs):
            if 'READONLY' in str(path):
                raise PermissionError(13, 'Permission denied')
            return open(path, mode, *args, **kwargs)
        (tmp_path / 'READONLY').mkdir()
        monkeypatch.setattr(replay_module, 'open', refuse, raising=False)
    assert cli.main(['replay', str(bag), '--out', target, '--tolerance', tolerance]) == (
        cli.EXIT_BAD_INPUT)
    assert expected in capsys.readouterr().err
    assert bag.read_bytes() == before


def test_replay_writes_through_a_dangling_symlink_out_and_keeps_the_link(tmp_path):
    """The up-front check of --out creates and removes the file the link names, not the link."""
    link, target = tmp_path / 'link.mcap', tmp_path / 'target.mcap'
    link.symlink_to(target)
    bag = Path(__file__).resolve().parent / 'data' / 'nan_message.mcap'
    assert cli.main(['replay', str(bag), '--out', str(link)]) == cli.EXIT_OK
    assert link.is_symlink() and target.is_file() and target.stat().st_size > 0


@pytest.mark.filterwarnings('error::RuntimeWarning')  # numpy's are not the user's to read
@pytest.mark.parametrize('command, change, expected', [
    (['plan'], lambda c: c.update(force=[1e308, 1e308, 1e308]),
     'contacts: the planning problem is not finite (the preload forces'),

    (['report', '--out', 'r.png'], lambda c: c.update(position=[1e154, 1e154, 1e154]),
     'report: the grasp is too large to draw'),
])
def test_grasps_too_large_to_plan_or_draw_exit_2(tmp_path, capsys, monkeypatch, command,
                                                 change, expected):
    path = Path(write_grasp(tmp_path, np.diag([100.0, 100.0, 100.0, 1.0, 1.0, 1.0])))
    data = yaml.safe_load(path.read_text())
    change(data['contacts'][0])
    path.write_text(yaml.safe_dump(data))
    monkeypatch.chdir(tmp_path)
    assert cli.main([command[0], str(path), *command[1:]]) == cli.EXIT_BAD_INPUT
    assert expected in capsys.readouterr().err


@pytest.mark.filterwarnings('error::RuntimeWarning')  # numpy's are not the user's to read
@pytest.mark.parametrize('index', [(0, 0), (3, 3), (0, 4)])
@pytest.mark.parametrize('value', [1e308, -1e308, 1.7976931348623157e308])
def test_a_desired_stiffness_near_the_largest_double_is_bad_input_named(
        tmp_path, capsys, index, value):
    """Entries past 9e307 are finite: loading keeps them so, planning names the target."""
    K = feasible_target()
    i, j = index
    K[i, j] = K[j, i] = value
    path = write_grasp(tmp_path, K)
    from compliance_planner.grasp_file import load_grasp
    assert np.isfinite(load_grasp(path).desired_stiffness).all()
    for command in ('plan', 'analyze'):
        status = cli.main([command, path, '--json'])
        err = capsys.readouterr().err
        assert 'Traceback' not in err
        assert 'non-finite value at index' not in err  # the file's value was finite
        if command == 'plan':  # out of reach (1: infeasible, culprits), or overflowing (2)
            assert status in (cli.EXIT_INFEASIBLE, cli.EXIT_BAD_INPUT), err
            if status == cli.EXIT_BAD_INPUT:
                assert 'desired_stiffness: the planning problem is not finite' in err
        else:
            assert status == cli.EXIT_OK, err  # analyze needs no target


def test_forward_that_overflows_is_bad_input_not_nulls(tmp_path, capsys):
    path = Path(write_grasp(tmp_path, None, stiffness=[1e300, 1e300, 1e300]))
    data = yaml.safe_load(path.read_text())
    data['contacts'][0]['position'] = [1e10, 0.0, 0.0]  # 1e300 N/m at 1e10 m: 1e320 N*m/rad
    path.write_text(yaml.safe_dump(data))
    assert cli.main(['forward', str(path), '--json']) == cli.EXIT_BAD_INPUT
    captured = capsys.readouterr()
    assert 'contacts: K_o overflows' in captured.err and 'Warning' not in captured.err
    assert captured.out == ''
    data['contacts'][0]['position'] = [1e-2, 0.0, 0.0]
    path.write_text(yaml.safe_dump(data))
    assert cli.main(['forward', str(path), '--json']) == cli.EXIT_OK


def test_every_subcommand_documents_its_arguments_and_exit_status():
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == 'command')
    assert {'analyze', 'forward', 'plan', 'scan', 'gains', 'report', 'replay'} <= set(sub.choices)
    for name, p in sub.choices.items():
        assert 'Exit status' in (p.description or ''), name
        for action in p._actions:
            assert action.help, f'{name} {action.dest}'


def test_text_output_says_a_reason_shared_by_culprits_once():
    from compliance_planner.planning import Culprit
    shared = ('cannot be set independently of the other requested elements: 21 requested '
              'elements need 20 independent springs, these contacts give 12 (8 missing)')
    culprits = [
        Culprit('x_x', 300.0, 784.5, 'positive',
                f'x_x {shared}; 300 was asked, 784.5 is the nearest'),
        Culprit('ry_ry', 3.0, 1.4, 'positive',
                'ry_ry can only reach [0, 1.4] within the spring bounds; 3 was asked'),
        Culprit('rx_ry', 0.0, 0.04, 'free', f'rx_ry {shared}; 0 was asked, 0.04 is the nearest'),
    ]
    lines = cli._culprit_lines(culprits)
    assert lines == [
        f'  - x_x, rx_ry: {shared}:',
        '      x_x    300 asked, 784.5 the nearest',
        '      rx_ry  0 asked, 0.04 the nearest',
        '  - ry_ry can only reach [0, 1.4] within the spring bounds; 3 was asked']
    # one culprit: its reason as it is
    assert cli._culprit_lines(culprits[:1]) == [f'  - {culprits[0].reason}']


def test_forward_warns_when_the_preloads_are_not_in_moment_balance(tmp_path, capsys):
    forward = Path(__file__).resolve().parent.parent / 'config' / 'examples' / 'forward'
    g = yaml.safe_load((forward / 'l_peg_3d_springs.yaml').read_text())
    rc, out, err = run(capsys, ['forward', str(forward / 'l_peg_3d_springs.yaml'), '--json'])
    assert rc == 0 and err == ''  # no preloads
    for c in g['contacts']:
        c['force'] = [1.0, 0.5, 5.0]  # the same force in every contact frame: a net moment
    path = tmp_path / 'unbalanced.yaml'
    path.write_text(yaml.safe_dump(g))
    rc, out, err = run(capsys, ['forward', str(path), '--json'])
    assert rc == 0
    K = np.array(json.loads(out)['stiffness'])
    assert np.abs(K - K.T).max() > 0.1  # what the warning explains
    assert 'not in moment balance about the compliance centre' in err
    assert 'K_o, are not symmetric' in err
    # plan says it too: it plans with the symmetric part
    g['desired_stiffness'] = (0.5 * (K + K.T)).tolist()
    path.write_text(yaml.safe_dump(g))
    rc, out, err = run(capsys, ['plan', str(path), '--json'])
    assert rc in (0, 1) and 'not in moment balance about the compliance centre' in err
    assert 'the plan uses its symmetric part' in err
    achieved = np.array(json.loads(out)['achieved_stiffness'])
    assert np.allclose(achieved, 0.5 * (K + K.T), rtol=1e-9, atol=1e-9)


def test_plan_warns_about_a_desired_stiffness_no_springs_can_give(tmp_path, capsys):
    K = feasible_target()
    rc, _, err = run(capsys, ['plan', write_grasp(tmp_path, K)])
    assert rc == 0 and err == ''  # PSD (and reachable): nothing to say
    K[0, 0] = -1000.0  # a sign error
    rc, _, err = run(capsys, ['plan', write_grasp(tmp_path, K)])
    assert rc == 1
    w_min = np.linalg.eigvalsh(K)[0]
    assert (f'warning: the desired stiffness is not positive semi-definite (smallest '
            f'eigenvalue {w_min:.6g})') in err
    # with don't-care elements the asked matrix need not be PSD: no warning
    W = np.ones((6, 6))
    W[0, :] = W[:, 0] = 0.0
    rc, _, err = run(capsys, ['plan', write_grasp(tmp_path, K, weights=W.tolist())])
    assert 'not positive semi-definite' not in err


def test_scan_text_names_the_largest_misses_and_counts_the_rest(capsys):
    example = Path(__file__).resolve().parent.parent / 'config' / 'examples' / 'l_peg_3d.yaml'
    argv = ['scan', str(example), '--line', '0', '0', '0', '0', '0', '0.1', '--steps', '3']
    rc, out, _ = run(capsys, argv + ['--json'])
    assert rc == 0
    candidates = json.loads(out)['candidates']
    rc, out, _ = run(capsys, argv)
    lines = out.splitlines()
    assert len(lines) == len(candidates) == 3
    for line, c in zip(lines, candidates):
        if c['feasible']:
            assert line.endswith('  plannable')
            continue
        names = [k['element'] for k in c['culprits']]
        assert len(names) > 5  # the case this checks
        assert line.endswith(f'not plannable: {len(names)} elements missed: '
                             + ', '.join(names[:5]) + f' and {len(names) - 5} more')


def test_every_grasp_error_names_the_contact_by_its_index(tmp_path, capsys):
    """contacts[0].stiffness, as the grasp file's own errors say it (forward said contacts[f1])."""
    from compliance_planner.cli import main
    rc = main(['forward', str(Path(__file__).resolve().parent.parent / 'config' / 'examples'
                              / 'l_peg_left.yaml')])
    err = capsys.readouterr().err
    assert rc == 2
    assert "contacts[0].stiffness: contact 'f1' has none: forward needs a fixed stiffness" in err


@pytest.mark.parametrize('distance, warned', [(1e-6, True), (0.02, False)])
def test_a_soft_finger_grasp_too_small_for_the_row_scaling_is_warned(
        tmp_path, capsys, distance, warned):
    """
    Soft fingers in a grasp under 1 mm: plan and analyze warn that the result may be wrong.

    A torsion column is O(1) in the rotational rows whatever the grasp's size, so rows
    scaled by 1/L^2 let it outweigh the others: one soft contact 1 um from the centre
    classed x_x as forced to zero and planned x_y = 50 N/m as feasible with 0 achieved.
    """
    desired = np.diag([100.0, 100.0, 100.0, 0.0, 0.0, 0.01])
    desired[0, 1] = desired[1, 0] = 50.0
    data = {'space': 'spatial', 'compliance_center': {'position': [0.0, 0.0, 0.0]},
            'contacts': [{'name': 'tip', 'position': [distance, 0.0, 0.0],
                          'model': 'soft_finger'}],
            'desired_stiffness': desired.tolist()}
    path = tmp_path / 'soft.yaml'
    path.write_text(yaml.safe_dump(data))
    extra = {'scan': ['--line', '0', '0', '0', '0', '0', '0.001'],
             'report': ['--out', str(tmp_path / 'report.png')]}
    for command in ('plan', 'analyze', 'scan', 'report'):
        cli.main([command, str(path)] + extra.get(command, []))
        err = capsys.readouterr().err
        assert ('soft-finger torsion springs in a grasp of' in err) == warned, (command, err)


#: The grasp file of the planning core's issue, as written there: its one contact has both a
#: fixed stiffness and bounds (every optional field shown at once), plus a desired stiffness.
ISSUE_EXAMPLE = """\
space: spatial                      # or planar
compliance_center:
  position: [0.0, 0.0, 0.0]         # m (planar: [x, y])
  orientation: [0.0, 0.0, 0.0, 1.0] # x, y, z, w (planar: angle in rad)
contacts:
  - name: thumb                     # unique
    hand: right                     # optional
    position: [0.02, 0.01, 0.03]    # contact point, m
    orientation: [0.0, 0.0, 0.0, 1.0]  # contact frame, z = inward normal
    model: point_with_friction      # or frictionless, soft_finger
    stiffness: [300.0, 300.0, 800.0]   # optional: fixed springs: passive
    bounds: {min: [0.0, 0.0, 0.0], max: [2000.0, 2000.0, 2000.0]}  # optional, per spring
    force: [0.0, 0.0, 5.0]          # optional preload in the contact frame, N (eq. 4 term)
desired_stiffness: [[100, 0, 0, 0, 0, 0], [0, 100, 0, 0, 0, 0], [0, 0, 100, 0, 0, 0],
                    [0, 0, 0, 1, 0, 0], [0, 0, 0, 0, 1, 0], [0, 0, 0, 0, 0, 1]]
"""


def test_the_issue_grasp_file_example_loads_and_its_unused_bounds_are_warned(tmp_path, capsys):
    """
    The documented example (fixed stiffness and bounds on one contact) is accepted.

    Its contact is passive, so nothing is planned and the bounds are not used: analyze and plan
    say so on stderr; forward (which never reads bounds) computes K_o of the fixed springs.
    """
    path = tmp_path / 'example.yaml'
    path.write_text(ISSUE_EXAMPLE)
    for command in ('analyze', 'plan', 'forward'):
        code = cli.main([command, str(path), '--json'])
        captured = capsys.readouterr()
        assert code in (0, 1), (command, code, captured.err)  # plan: 1 = infeasible
        json.loads(captured.out)
        warned = "contacts[0] ('thumb') has bounds and a fixed stiffness" in captured.err
        assert warned == (command != 'forward'), (command, captured.err)


def test_plan_text_marks_the_elements_of_weight_0_as_not_planned(tmp_path, capsys):
    """The tip grasp's rotational block has weight 0: it printed as a desired 0."""
    rc, out, _ = run(capsys, ['plan', str(EXAMPLES / 'allegro' / 'tip_grasp.yaml')])
    assert rc == 0
    lines = out.split('desired stiffness')[1].split('achieved stiffness')[0].splitlines()
    assert lines[0] == (' (N/m, N/rad, N*m/rad; compliance frame; - = weight 0, not '
                        'planned):')
    rows = {ln.split()[0]: ln.split()[1:] for ln in lines[2:8]}
    assert rows['x'] == ['300', '0', '0', '-', '-', '-']
    assert rows['rz'] == ['-'] * 6
    rc, out, _ = run(capsys, ['plan', write_grasp(tmp_path, feasible_target())])
    assert '- = weight 0' not in out and ' - ' not in out.split('desired stiffness')[1]


def test_errors_found_after_reading_the_file_name_it(tmp_path, capsys):
    """A check after the file is read (planning, forward) named the field alone."""
    path = Path(write_grasp(tmp_path, np.diag([100.0, 100.0, 100.0, 1.0, 1.0, 1.0])))
    data = yaml.safe_load(path.read_text())
    del data['desired_stiffness']
    path.write_text(yaml.safe_dump(data))
    assert cli.main(['plan', str(path)]) == cli.EXIT_BAD_INPUT
    assert capsys.readouterr().err.startswith(
        f'compliance-planner: error: {path}: desired_stiffness: planning needs a desired '
        'stiffness')
    assert cli.main(['forward', str(path)]) == cli.EXIT_BAD_INPUT
    assert capsys.readouterr().err.startswith(
        f'compliance-planner: error: {path}: contacts[0].stiffness: ')
    # an option's error is the option's, not the file's
    assert cli.main(['scan', str(path), '--line', '0', '0']) == cli.EXIT_BAD_INPUT
    assert capsys.readouterr().err.startswith('compliance-planner: error: --line: ')


def test_weights_that_are_all_zero_are_a_warning(tmp_path, capsys):
    """No element asked for: any springs meet it; it said feasible and nothing else."""
    path = Path(write_grasp(tmp_path, np.diag([100.0, 100.0, 100.0, 1.0, 1.0, 1.0])))
    data = yaml.safe_load(path.read_text())
    data['weights'] = np.zeros((6, 6)).tolist()
    path.write_text(yaml.safe_dump(data))
    extras = {'plan': [], 'scan': ['--line', '0', '0', '0', '0', '0', '0.01'],
              'report': ['--out', str(tmp_path / 'report.png')]}
    for command, extra in extras.items():
        command = [command]
        assert cli.main([*command, str(path), *extra]) == cli.EXIT_OK
        assert (f'compliance-planner: warning: {path}: weights: every weight is 0'
                in capsys.readouterr().err), command


@pytest.mark.parametrize('command', ['gains', 'plan', 'forward', 'scan'])
def test_hand_options_say_how_files_layer_and_which_node_is_read(capsys, command):
    """--hand repeats (layered in order, as --params-file), and --node-name picks the key."""
    with pytest.raises(SystemExit):
        cli.main([command, '--help'])
    text = ' '.join(capsys.readouterr().out.split())
    assert 'repeat to layer files in order' in text
    assert '--hand config/allegro_right.yaml --hand config/presets/allegro_left.yaml' in text
    assert '--node-name' in text and 'right_hand/compliance_planner' in text


def test_an_invalid_parameter_of_layered_hand_files_names_both_files(tmp_path, capsys):
    """A value the node refuses in the second --hand: the error names the files, layered."""
    pytest.importorskip('pinocchio')
    root = Path(__file__).resolve().parent.parent
    hand = str(root / 'config' / 'allegro_right.yaml')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('compliance_planner:\n  ros__parameters:\n    limits:\n'
                   '      max_deflection: -1.0\n')
    grasp = root / 'config' / 'examples' / 'allegro' / 'tip_grasp.yaml'
    q = root / 'config' / 'examples' / 'allegro' / 'tip_grasp_q.yaml'
    rc = cli.main(['gains', str(grasp), '--hand', hand, '--hand', str(bad),
                   '--joint-positions', str(q)])
    err = capsys.readouterr().err
    assert rc == cli.EXIT_BAD_INPUT
    assert err.startswith(f'compliance-planner: error: {hand} + {bad}: ') and \
        'limits.max_deflection' in err, err
