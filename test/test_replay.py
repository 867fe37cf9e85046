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
Golden tests of the offline replay, the scenario generator and the replay command.

The committed bags under test/data/ hold a scenario's inputs and the outputs the planner
produced for them. Replaying them must reproduce those outputs to 1e-9; a change of the
planning code that alters outputs fails here until the goldens are regenerated on purpose
(see test/data/README.md).
"""

from collections import Counter
import io
import json
import math
import os
from pathlib import Path
import re
import subprocess
import sys
from types import SimpleNamespace

import compliance_planner.bag_io as bag_io
import compliance_planner.replay as replay
import compliance_planner.scenarios as scenarios
import numpy as np
import pytest
import yaml

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / 'test' / 'data'
PARAMS = ROOT / 'config' / 'allegro_right.yaml'
TOLERANCE = 1e-9


@pytest.mark.parametrize('name', scenarios.COMMITTED)
def test_offline_replay_reproduces_the_goldens(name):
    """Every output topic, message by message, within 1e-9 (diagnostics' text to its digits)."""
    summary = replay.replay_offline(DATA / f'{name}.mcap', None, params_file=PARAMS)
    assert summary.compared == summary.messages_out > 0
    assert not summary.mismatches, summary.mismatches
    assert summary.max_deviation <= TOLERANCE, summary.report()
    assert not summary.notes, summary.notes  # e.g. a timer callback that raised, kept going


_GOLDENS_ON_ANOTHER_KERNEL = """
import json, sys
import compliance_planner.replay as replay
import compliance_planner.scenarios as scenarios
out = {}
for name in scenarios.COMMITTED:
    s = replay.replay_offline(f'test/data/{name}.mcap', None,
                              params_file='config/allegro_right.yaml')
    out[name] = (s.compared, s.max_deviation, s.mismatches)
json.dump(out, sys.stdout)
"""


def _cpu_flags() -> set[str]:
    try:
        text = Path('/proc/cpuinfo').read_text()
    except OSError:
        return set()
    for line in text.splitlines():
        if line.startswith('flags'):
            return set(line.split(':', 1)[1].split())
    return set()


def _openblas_core(env: dict) -> str:
    """Return the OpenBLAS core type that numpy and scipy load under ``env`` (its report)."""
    run = subprocess.run([sys.executable, '-c', 'import numpy, scipy.linalg'], cwd=str(ROOT),
                         env=dict(env, OPENBLAS_VERBOSE='2'), capture_output=True, text=True,
                         timeout=120)
    return ' '.join(line for line in run.stderr.splitlines() if line.startswith('Core:'))


@pytest.mark.slow
@pytest.mark.parametrize('kernel,flag', [('Prescott', 'pni'), ('Nehalem', 'sse4_2'),
                                         ('Sandybridge', 'avx')])
def test_the_goldens_reproduce_on_another_blas_kernel(kernel, flag):
    """
    Replayed with OpenBLAS's kernels of another CPU, the goldens still hold to 1e-9.

    The goldens are made on one machine and checked on others, whose BLAS kernels round
    differently (a clean clone on another CPU once failed: 6.5e-7 in a damping). The
    causes were the solvers' rounding on springs at a bound (1e-14 of the largest), which
    reached the damping through a square root, culprits of equal residual ranked by their
    last bits, and diagnostics' text compared to its last digit; the planner now puts such
    springs at their bound, ranks ties in element order, and the comparison reads a
    diagnostic's numbers to its digits. OPENBLAS_CORETYPE picks the kernels of an older CPU
    (one whose instructions this CPU has); a kernel that is this machine's own is skipped,
    as it would test nothing.
    """
    import platform
    if platform.machine() not in ('x86_64', 'AMD64'):
        pytest.skip('the OpenBLAS core types named here are x86-64 kernels')
    if flag not in _cpu_flags():
        pytest.skip(f'this CPU has no {flag}')
    env = {k: v for k, v in os.environ.items() if not k.startswith('OPENBLAS_')}
    forced = dict(env, OPENBLAS_CORETYPE=kernel)
    own, other = _openblas_core(env), _openblas_core(forced)
    if not other or other == own:
        pytest.skip(f'OpenBLAS loads the same kernels ({own!r}) with {kernel}')
    run = subprocess.run([sys.executable, '-c', _GOLDENS_ON_ANOTHER_KERNEL], cwd=str(ROOT),
                         env=forced, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    results = json.loads(run.stdout)
    assert sorted(results) == sorted(scenarios.COMMITTED)
    for name, (compared, deviation, mismatches) in results.items():
        assert compared > 0 and not mismatches, (name, mismatches)
        assert deviation <= TOLERANCE, (name, deviation)


def test_a_diagnostics_text_compares_its_numbers_to_its_digits():
    """Words exactly; integers exactly; other numbers to 1e-9 or their last written digit."""
    same, differs = 0.0, math.inf
    cases = [
        ('5.04693e-34 0.00131131', '2.01877e-33 0.00131131', same),  # rounding of zero
        ('1.00000 was asked', '0.999999 was asked', same),  # the last digit rounds either way
        ('0.439261 is the nearest', '-0.439261 is the nearest', differs),
        ('0.43926', '0.43928', differs),  # beyond the digits written
        ('20 requested elements', '21 requested elements', differs),
        ('99999 springs', '99998 springs', differs),  # counts are integers: exact
        ('99999 plans', '100000 plans', differs),
        ('-0 N/m', '0 N/m', same),  # %g of -0.0 and 0.0
        ('-0 N/m', '1e-40 N/m', same),
        ('k 123457 N/m', 'k 123456 N/m', same),  # %g: 123456.5 (1 +- 1e-15), no point
        ('k 123457 N/m', 'k 123459 N/m', differs),
        ('culprit y_ry', 'culprit z_rz', differs),
        ('infeasible inf', 'infeasible inf', same),
        ('nan', 'inf', differs),
        ('stiffness 1 2', 'stiffness 1 2 3', differs),
        # a stamp (%.9f) to its last digit, not to 6 significant ones; long integers exactly
        ('stamp 1750000000.700000000 s', 'stamp 1750000010.700000000 s', differs),
        ('stamp 1750000000.700000000 s', 'stamp 1750000000.700000001 s', same),
        ('stamp 1750000000.700000166 s', 'stamp 1750000000.700000167 s', same),  # (floats:
        ('stamp 1750000000.700000000 s', 'stamp 1750000000.700000110 s', differs),  # 2e-7)
        ('x 0e+400', 'x 0e+401', same),
        ('diagonal 0 0 250', 'diagonal 1.4 0 250', differs),  # a zero holds no digit
        ('0.0 N/m', '0.14 N/m', differs),
        ('0 N/m', '-5e-34 N/m', same),
        ('x 1e+999999999', 'x 2e+999999999', differs),  # (beyond decimal's range: no crash)
        ('t 1750000000700000000 ns', 't 1750000000800000000 ns', differs),
        ('1234567 messages', '1234570 messages', differs),
        ('contact tip_01', 'contact tip_1', differs),  # digits of a name are words
        ('run_123456 done', 'run_123457 done', differs),  # (not a %g value of six digits)
        ('ah_joint12 at 0.5', 'ah_joint13 at 0.5', differs),
        ('1e+06 N/m', '1.00001e+06 N/m', same),
        ('1e+06 N/m', '1.00003e+06 N/m', differs),
    ]
    for a, b, expected in cases:
        assert replay._text_deviation(a, b) == expected, (a, b)
        assert replay._text_deviation(b, a) == expected, (b, a)


def _report_deviation(text: str) -> float:
    """Return the largest deviation a replay's printed summary gives (0 on the goldens' CPU)."""
    found = re.findall(r'max deviation (\S+)', text)
    assert len(found) == 1, text
    return float(found[0])


def _fields(plain, path=''):
    """Yield (path, value) for every leaf of a message made plain by ``replay._plain``."""
    if isinstance(plain, dict):
        for name, item in plain.items():
            yield from _fields(item, f'{path}.{name}')
    elif isinstance(plain, list):
        for i, item in enumerate(plain):
            yield from _fields(item, f'{path}[{i}]')
    else:
        yield path, plain


def _inputs(source, topics=None):
    return [(m.topic, m.log_time, list(_fields(replay._plain(m.message))))
            for m in bag_io.read_messages(source, topics=topics)]


@pytest.mark.parametrize('name', scenarios.COMMITTED)
def test_committed_inputs_are_what_the_generator_makes(name):
    """
    The inputs in test/data/ are regenerated: the same messages, values to 1e-12.

    On one machine the generator is deterministic to the bit, but the last bits of its
    kinematics and trigonometry depend on the CPU's vector instructions (bags made on one
    machine differed on an AMD EPYC in up to three bits of a double), so floats are compared
    to 1e-12 (relative) and everything else exactly.
    """
    generated = io.BytesIO()
    scenarios.write_scenario(scenarios.build_scenario(name, PARAMS), generated)
    generated.seek(0)
    ours = _inputs(generated)  # (all its topics: a stray one fails the comparison)
    committed = _inputs(DATA / f'{name}.mcap', bag_io.INPUT_TOPICS)
    assert [m[:2] for m in ours] == [m[:2] for m in committed]
    for (topic, t, a), (_, _, b) in zip(ours, committed):
        assert [p for p, _ in a] == [p for p, _ in b], (topic, t)
        for (p, x), (_, y) in zip(a, b):
            if isinstance(x, float) and math.isnan(x):
                assert math.isnan(y), (topic, t, p, x, y)
            elif isinstance(x, float):
                assert x == y or abs(x - y) <= 1e-12 * max(abs(x), abs(y), 1e-3), (
                    topic, t, p, x, y)
            else:
                assert x == y, (topic, t, p, x, y)


def test_the_committed_scenarios_are_the_bags_under_test_data():
    """scenarios.COMMITTED, which the golden tests run over, names every bag in test/data/."""
    assert sorted(p.stem for p in DATA.glob('*.mcap')) == sorted(scenarios.COMMITTED)
    assert set(scenarios.COMMITTED) <= set(scenarios.SCENARIOS)


def test_committed_bags_stay_small():
    """Under 1 MB each, about 1.6 MB in total (with the damping topics)."""
    sizes = {p.name: p.stat().st_size for p in DATA.glob('*.mcap')}
    assert all(size <= 1_000_000 for size in sizes.values()), sizes
    total = sum(sizes.values())
    assert total <= 1_700_000, f'{total} bytes under test/data'
    assert (DATA / 'README.md').is_file()


def test_scenarios_cover_the_behaviours():
    """Rejections in nan_message, a finger out of contact, staleness, and a 1 kHz joint rate."""
    summary = replay.replay_offline(DATA / 'nan_message.mcap', None, params_file=PARAMS)
    assert summary.rejected == 2  # one NaN joint state, one NaN desired stiffness
    loss = scenarios.build_scenario('contact_loss', PARAMS)
    rows = [m[2]['poses'][2]['position']['x'] for m in loss.messages if m[0] == '/contacts']
    assert rows[0] == rows[0] and rows[-1] != rows[-1]  # ring: in contact, then NaN
    gap = scenarios.build_scenario('stale_gap', PARAMS)
    times = [t for topic, t, _ in gap.messages if topic == '/joint_states']
    assert max(b - a for a, b in zip(times, times[1:])) > 500_000_000  # > timeouts.input
    sphere = scenarios.build_scenario('sphere_grasp', PARAMS)
    times = [t for topic, t, _ in sphere.messages if topic == '/joint_states']
    assert {b - a for a, b in zip(times, times[1:])} == {1_000_000}


@pytest.mark.parametrize('duration_ms', [0, 20, 150])
def test_a_scenario_lasts_the_duration_asked_for_zero_included(duration_ms):
    """
    ``duration_ms`` overrides a scenario's length, 0 too: one instant, the first, at T0.

    From the rates in the module's docstring: joint states every 1 ms from T0 through T0 +
    duration, contacts every 20 ms, the frame every 100 ms, the desired stiffness once at
    T0; ``duration_s`` is the span from the first message to the last, in seconds.
    """
    sc = scenarios.build_scenario('sphere_grasp', PARAMS, duration_ms=duration_ms)
    count = Counter(topic for topic, _, _ in sc.messages)
    assert count == {'/joint_states': duration_ms + 1, '/contacts': duration_ms // 20 + 1,
                     '/compliance_frame': duration_ms // 100 + 1, '/desired_stiffness': 1}
    assert sc.messages[0][1] == scenarios.T0_NS
    assert sc.messages[-1][1] == scenarios.T0_NS + duration_ms * 1_000_000
    assert sc.duration_s == duration_ms / 1000


def test_the_scenarios_default_durations_are_the_documented_ones():
    """Each scenario's own length as its description says (long_run: docs/bags.md's 60 s)."""
    durations_s = {'sphere_grasp': 1.0, 'box_grasp': 1.0, 'stiffness_sweep': 1.0,
                   'contact_loss': 1.0, 'stale_gap': 1.5, 'nan_message': 0.5, 'long_run': 60.0}
    assert set(scenarios.SCENARIOS) == set(durations_s)
    for name, (description, factory) in scenarios.SCENARIOS.items():
        assert factory().duration_ms == round(1000 * durations_s[name]), name
        assert f'{durations_s[name]:g} s' in description, (name, description)


def _first_index_stiffness_edited(edit) -> bytes:
    """Return sphere_grasp with ``edit(data)`` applied to its first index-finger stiffness."""
    buf = io.BytesIO()
    changed = False
    with bag_io.BagRecorder(buf) as rec:
        for m in bag_io.read_messages(DATA / 'sphere_grasp.mcap'):
            msg = m.message
            if not changed and m.topic == '/fingers/index/stiffness':
                data = list(msg.data)
                edit(data)
                layout = {'dim': [{'label': d.label, 'size': d.size, 'stride': d.stride}
                                  for d in msg.layout.dim], 'data_offset': 0}
                msg = {'layout': layout, 'data': data}
                changed = True
            rec.write(m.topic, msg if isinstance(msg, dict) else m.data, m.log_time)
    return buf.getvalue()


def test_a_changed_output_is_detected():
    """Perturb one recorded value by 1e-6: the replay reports it and the command exits 1."""
    def perturb(data):
        data[0] += 1e-6
    bag = _first_index_stiffness_edited(perturb)
    summary = replay.replay_offline(io.BytesIO(bag), None, params_file=PARAMS)
    assert summary.deviation_by_topic['/fingers/index/stiffness'] == pytest.approx(1e-6)
    assert summary.max_deviation > TOLERANCE


def test_the_command_exits_1_beyond_its_tolerance_default_1e_9(tmp_path, capsys):
    """
    A recorded value off by 1e-7: exit 1 by default (--tolerance 1e-9) and with 5e-8, 0 with 1e-6.

    docs/bags.md and the command's help give the default 1e-9, and exit 1 beyond it.
    """
    from compliance_planner.cli import EXIT_INFEASIBLE, EXIT_OK, main

    def perturb(data):
        data[0] += 1e-7
    bag = tmp_path / 'perturbed.mcap'
    bag.write_bytes(_first_index_stiffness_edited(perturb))
    run = ['replay', str(bag), '--params', str(PARAMS)]
    assert main(run) == EXIT_INFEASIBLE
    assert 'deviate from the recorded ones by more than 1e-09' in capsys.readouterr().err
    assert main(run + ['--tolerance', '5e-8']) == EXIT_INFEASIBLE
    assert 'by more than 5e-08' in capsys.readouterr().err
    assert main(run + ['--tolerance', '1e-6']) == EXIT_OK
    assert main(run + ['--tolerance', '1.000001e-7']) == EXIT_OK


def test_a_mismatch_names_the_value_or_field_that_differs():
    """
    An inf in a recorded stiffness, another text in a status: each mismatch names it.

    Before: "9 values recorded, 9 produced, or NaN against a number" (the counts matched, and
    no NaN was there) and "/diagnostics[4]: message differs" (which status, which field?).
    Found by an audit of the bag contract.
    """
    produced = []

    def to_inf(data):
        produced.append(data[2])
        data[2] = math.inf
    bag = _first_index_stiffness_edited(to_inf)
    summary = replay.replay_offline(io.BytesIO(bag), None, params_file=PARAMS)
    assert (f'/fingers/index/stiffness[0]: data[2]: recorded inf, produced {produced[0]!r}'
            in summary.mismatches), summary.mismatches
    n = len(summary.deviation_by_topic)  # the headline says where the inf is
    assert (f'max deviation inf (on 1 of {n} topics: /fingers/index/stiffness; the others at '
            'most 0)') in summary.report(), summary.report()
    a = {'status': [{'name': 'p', 'message': 'feasible plan', 'level': 0},
                    {'name': 'f', 'message': 'ok 1.5', 'level': 0}]}
    b = {'status': [{'name': 'p', 'message': 'feasible plan', 'level': 0},
                    {'name': 'f', 'message': 'ok 2.5', 'level': 0}]}
    assert replay._first_difference(a, b) == (
        "status[1].message: recorded 'ok 1.5', produced 'ok 2.5'")
    b['status'].pop()
    assert replay._first_difference(a, b) == 'status: 2 items recorded, 1 produced'


def test_equal_infinities_are_no_mismatch():
    """
    An inf on both sides is equal, as NaN against NaN: no mismatch, no NaN deviation.

    Before: inf - inf is NaN, so an array was a mismatch "data[1]: recorded inf, produced
    inf", and in a message's floats the NaN deviation hid a real difference beside it (max
    keeps a NaN that comes first). Found by the review of the mismatch texts.
    """
    a, b = np.array([1.0, math.inf, -math.inf]), np.array([1.0, math.inf, -math.inf])
    assert replay._values_deviation(a, b) == 0.0
    assert replay._values_deviation(a, np.array([1.0, math.inf, math.inf])) == math.inf
    assert replay._struct_deviation({'x': [math.inf, 1.0]}, {'x': [math.inf, 1.0]}) == 0.0
    assert replay._struct_deviation({'x': [math.inf, 1.0]}, {'x': [math.inf, 5.0]}) == 4.0
    assert replay._struct_deviation([math.inf], [-math.inf]) == math.inf


def test_an_array_of_another_size_is_a_mismatch_not_its_common_prefix():
    """
    A produced array with a value more or less than recorded deviates by inf, said as sizes.

    The first values being equal must not hide the missing or extra one: an empty layout (the
    replay's finger outputs with ``hand`` layouts off) says nothing about the size.
    """
    def msg(values):
        return SimpleNamespace(layout=SimpleNamespace(dim=[], data_offset=0), data=values)
    topic = '/fingers/index/stiffness'
    for recorded, produced in (([1.0, 2.0, 3.0], [1.0, 2.0, 3.0, 4.0]),
                               ([1.0, 2.0, 3.0], [1.0, 2.0]), ([1.0], [])):
        summary = replay.ReplaySummary()
        replay.compare_outputs({topic: [msg(recorded)]}, {topic: [msg(produced)]}, summary)
        assert summary.compared == 1
        assert summary.deviation_by_topic == {topic: math.inf}
        assert summary.max_deviation == math.inf
        assert summary.mismatches == [f'{topic}[0]: {len(recorded)} values recorded, '
                                      f'{len(produced)} produced']


def test_a_nan_against_a_number_is_a_mismatch_not_a_zero_deviation():
    """
    A NaN produced where a number was recorded (or the reverse) deviates by inf, named.

    NaN against NaN is equal (a plan that is NaN on both sides), but NaN against 2.0 has no
    finite deviation: max() over the element-wise differences is NaN, which must not be read
    as "no deviation". The same in a message compared field by field (a diagnostic's floats).
    """
    def msg(values):
        return SimpleNamespace(layout=SimpleNamespace(dim=[], data_offset=0), data=values)
    topic = '/fingers/index/stiffness'
    for recorded, produced, i in (([1.0, 2.0], [1.0, math.nan], 1),
                                  ([math.nan, 2.0], [0.0, 2.0], 0)):
        summary = replay.ReplaySummary()
        replay.compare_outputs({topic: [msg(recorded)]}, {topic: [msg(produced)]}, summary)
        assert summary.max_deviation == math.inf
        assert summary.mismatches == [f'{topic}[0]: data[{i}]: recorded {recorded[i]!r}, '
                                      f'produced {produced[i]!r}']
    summary = replay.ReplaySummary()
    replay.compare_outputs({topic: [msg([math.nan, 2.0])]},
                           {topic: [msg([math.nan, 2.0 + 1e-12])]}, summary)
    assert summary.mismatches == [] and summary.max_deviation == pytest.approx(1e-12, rel=1e-3)
    assert replay._struct_deviation({'x': [1.0, 2.0]}, {'x': [1.0, math.nan]}) == math.inf


def test_a_layout_that_differs_is_a_mismatch_even_with_the_same_values():
    """The same values under another layout (labels, sizes, strides, data_offset) deviate."""
    def msg(dims, values, offset=0):
        return SimpleNamespace(layout=SimpleNamespace(
            dim=[SimpleNamespace(label=a, size=b, stride=c) for a, b, c in dims],
            data_offset=offset), data=values)
    topic = '/fingers/index/joint_stiffness'
    values = [1.0, 2.0, 3.0, 4.0]
    rows = [('rows', 2, 4), ('cols', 2, 2)]
    for other in (msg([], values), msg([('rows', 2, 4), ('cols', 2, 1)], values),
                  msg([('cols', 2, 4), ('rows', 2, 2)], values), msg(rows, values, 1)):
        summary = replay.ReplaySummary()
        replay.compare_outputs({topic: [msg(rows, values)]}, {topic: [other]}, summary)
        assert summary.max_deviation == math.inf
        assert summary.mismatches == [f'{topic}[0]: layout differs']
    summary = replay.ReplaySummary()
    replay.compare_outputs({topic: [msg(rows, values)]}, {topic: [msg(rows, values)]}, summary)
    assert summary.max_deviation == 0.0 and not summary.mismatches


def test_a_status_level_a_marker_id_or_a_field_that_differs_is_a_mismatch():
    """
    Fields other than floats compare for equality: a status level, a marker id, a key.

    A /diagnostics array whose only difference is a level (OK against ERROR), or a marker
    array whose only difference is an id, is a mismatch of deviation inf naming the field;
    the same messages are no mismatch (mutation survivors: integers, bytes and keys left
    out of the comparison).
    """
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from visualization_msgs.msg import Marker, MarkerArray

    def status(level):
        return DiagnosticArray(status=[DiagnosticStatus(
            level=level, name='compliance_planner: index', message='m')])

    def markers(marker_id):
        marker = Marker(id=marker_id, ns='stiffness')
        marker.pose.orientation.w = 1.0
        marker.scale.x = marker.scale.y = marker.scale.z = 0.1
        return MarkerArray(markers=[marker])
    cases = [('/diagnostics', status(DiagnosticStatus.OK), status(DiagnosticStatus.ERROR),
              'status[0].level'),
             ('/compliance_planner/markers', markers(3), markers(4), 'markers[0].id')]
    for topic, recorded, other, field in cases:
        # as the replay compares them: decoded from their CDR bytes
        recorded, other = (replay.decoded_outputs([(topic, 0, m)], 'compliance_planner')[topic][0]
                           for m in (recorded, other))
        summary = replay.ReplaySummary()
        replay.compare_outputs({topic: [recorded]}, {topic: [recorded]}, summary)
        assert summary.max_deviation == 0.0 and not summary.mismatches
        summary = replay.ReplaySummary()
        replay.compare_outputs({topic: [recorded]}, {topic: [other]}, summary)
        assert summary.max_deviation == math.inf
        assert len(summary.mismatches) == 1 and summary.mismatches[0].startswith(
            f'{topic}[0]: {field}: recorded '), summary.mismatches
    assert replay._struct_deviation({'a': 1.0}, {'b': 1.0}) == math.inf
    assert replay._struct_deviation({'a': 1.0}, {'a': 1.0, 'b': 1.0}) == math.inf
    assert replay._struct_deviation({'level': 1, 'x': 1.0}, {'level': 2, 'x': 1.0}) == math.inf
    assert replay._struct_deviation({'x': [1.0, math.nan]}, {'x': [1.0, 2.0]}) == math.inf


def test_outputs_published_at_other_times_are_detected(tmp_path, capsys):
    """The same outputs 1 ns later than recorded: a mismatch naming the times, exit 1."""
    from compliance_planner.cli import EXIT_INFEASIBLE, main
    path = tmp_path / 'late.mcap'
    topic = '/fingers/middle/joint_stiffness'
    with open(path, 'wb') as f, bag_io.BagRecorder(f) as rec:
        for m in bag_io.read_messages(DATA / 'box_grasp.mcap', decode=False):
            rec.write(m.topic, m.data, m.log_time + (m.topic == topic))  # order kept
    n = sum(1 for _ in bag_io.read_messages(path, topics=[topic], decode=False))
    summary = replay.replay_offline(path, None, params_file=PARAMS)
    assert summary.max_deviation <= TOLERANCE  # the values are the recorded ones
    assert len(summary.mismatches) == 1, summary.mismatches
    assert summary.mismatches[0].startswith(f'{topic}[0]: published at log time ')
    assert summary.mismatches[0].endswith(f'(and {n - 1} more)')
    assert main(['replay', str(path), '--params', str(PARAMS)]) == EXIT_INFEASIBLE
    assert 'published at log time' in capsys.readouterr().out


def test_outputs_missing_from_a_recording_exit_1_and_say_why(tmp_path, capsys):
    """A recording with fewer outputs on a topic than the replay makes (a wall-clock one)."""
    from compliance_planner.cli import EXIT_INFEASIBLE, main
    path = tmp_path / 'fewer.mcap'
    dropped = 0
    with open(path, 'wb') as f, bag_io.BagRecorder(f) as rec:
        for m in bag_io.read_messages(DATA / 'sphere_grasp.mcap', decode=False):
            if m.topic == '/fingers/ring/stiffness' and dropped < 3:
                dropped += 1  # as a node coalescing inputs would: fewer outputs
                continue
            rec.write(m.topic, m.data, m.log_time)
    assert main(['replay', str(path), '--params', str(PARAMS)]) == EXIT_INFEASIBLE
    captured = capsys.readouterr()
    assert 'mismatch: /fingers/ring/stiffness:' in captured.out
    assert 'outputs deviate from the recorded ones' in captured.err
    assert 'more or fewer outputs than recorded' in captured.err
    assert 'bag clock' in captured.err
    assert 'other parameters than --params' in captured.err


def test_replay_command(tmp_path, capsys):
    """CLI: summary printed, OUT.mcap written with inputs and outputs, exit 0 on the goldens."""
    from compliance_planner.cli import EXIT_OK, main
    out = tmp_path / 'out.mcap'
    rc = main(['replay', str(DATA / 'nan_message.mcap'), '--out', str(out),
               '--params', str(PARAMS)])
    text = capsys.readouterr().out
    assert rc == EXIT_OK, text
    assert 'rejected:     2' in text and _report_deviation(text) <= TOLERANCE
    topics = {i.topic for i in bag_io.list_topics(out)}
    assert '/joint_states' in topics and '/fingers/thumb/joint_stiffness' in topics
    # OUT is itself a golden: replaying it reproduces its outputs
    again = replay.replay_offline(out, None, params_file=PARAMS)
    assert again.max_deviation <= TOLERANCE and not again.mismatches


def test_parameter_files_are_layered_as_the_nodes_params_files(tmp_path, capsys):
    """
    ``--params A --params B``: B's values over A's, as the node's two --params-file.

    The first file was dropped silently: a preset replayed alone, "parameter
    'hand.base_frame' is required". The layered replay equals one of a merged file, and a
    started node gets the files in the same order.
    """
    from compliance_planner.cli import EXIT_INFEASIBLE, main
    from compliance_planner.node_process import node_command
    preset = tmp_path / 'no_ramps.yaml'
    preset.write_text(yaml.safe_dump({'compliance_planner': {'ros__parameters': {
        'planner': {'max_stiffness_rate': 0.0, 'max_joint_stiffness_rate': 0.0}}}}))
    merged = yaml.safe_load(PARAMS.read_text())
    merged['compliance_planner']['ros__parameters']['planner'].update(
        max_stiffness_rate=0.0, max_joint_stiffness_rate=0.0)
    merged_path = tmp_path / 'merged.yaml'
    merged_path.write_text(yaml.safe_dump(merged))
    bag = DATA / 'sphere_grasp.mcap'
    out_layered, out_merged = tmp_path / 'layered.mcap', tmp_path / 'merged.mcap'
    layered = replay.replay_offline(bag, out_layered, params_file=[PARAMS, preset])
    one = replay.replay_offline(bag, out_merged, params_file=merged_path)
    assert layered.mismatches and layered.max_deviation > 1.0  # no ramps: not the goldens
    again = replay.replay_offline(out_layered, None, params_file=merged_path)
    assert not again.mismatches and again.max_deviation <= TOLERANCE
    assert (layered.plans, layered.messages_out) == (one.plans, one.messages_out)
    assert bag_io.read_metadata(out_layered)['compliance_planner']['params'] == (
        f'{PARAMS.name}, {preset.name}')
    rc = main(['replay', str(bag), '--params', str(PARAMS), '--params', str(preset)])
    text = capsys.readouterr().out
    assert rc == EXIT_INFEASIBLE  # (the summary prints the deviation to 3 digits)
    assert _report_deviation(text) == float(f'{layered.max_deviation:.3g}')
    command = node_command([PARAMS, preset], ['-p', 'x:=1'])
    assert command[command.index('--ros-args'):] == [
        '--ros-args', '--params-file', str(PARAMS), '--params-file', str(preset), '-p', 'x:=1']


def test_replay_skips_unknown_topics_and_accepts_short_type_names(tmp_path, capsys):
    """A foreign bag: pkg/Type schema names, an unknown topic and a wrong-type topic."""
    from mcap_ros2.writer import Writer
    path = tmp_path / 'foreign.mcap'
    with open(path, 'wb') as f:
        w = Writer(f)
        js = w.register_msgdef('sensor_msgs/JointState',
                               bag_io.load_schema_text('sensor_msgs/msg/JointState'))
        arr = w.register_msgdef('std_msgs/Float64MultiArray',
                                bag_io.load_schema_text(bag_io.FLOAT64_MULTI_ARRAY))
        w.write_message('/joint_states', js, {'name': ['joint_0.0'], 'position': [0.1]},
                        log_time=1)
        w.write_message('/tf_like', arr, {'data': [1.0]}, log_time=2)
        w.write_message('/contacts', arr, {'data': [1.0]}, log_time=3)  # wrong type
        w.finish()
    from compliance_planner.cli import main
    assert main(['replay', str(path), '--params', str(PARAMS)]) == 0
    text = capsys.readouterr().out
    assert 'messages in:  1' in text
    assert ('skipped /tf_like (std_msgs/Float64MultiArray, 1 messages): not an input of the '
            'planner') in text
    assert ('skipped /contacts (std_msgs/Float64MultiArray, 1 messages): an input of the '
            'planner, which takes geometry_msgs/msg/PoseArray, not this type') in text
    # a channel without a schema (schema id 0) is said to be one, not to be of another type
    assert replay._skip_reason('/contacts', '', bag_io.NODE_NAME) == (
        'an input of the planner, which takes geometry_msgs/msg/PoseArray, but its channel '
        'has no schema')


def test_a_skipped_topic_is_said_with_the_number_of_its_messages(tmp_path):
    """Each skipped topic counts all its messages (3 of an unknown one, 2 of a wrong type)."""
    from mcap_ros2.writer import Writer
    path = tmp_path / 'foreign.mcap'
    with open(path, 'wb') as f:
        w = Writer(f)
        js = w.register_msgdef('sensor_msgs/msg/JointState',
                               bag_io.load_schema_text('sensor_msgs/msg/JointState'))
        arr = w.register_msgdef(bag_io.FLOAT64_MULTI_ARRAY,
                                bag_io.load_schema_text(bag_io.FLOAT64_MULTI_ARRAY))
        w.write_message('/joint_states', js, {'name': ['joint_0.0'], 'position': [0.1]},
                        log_time=1)
        for k in range(3):
            w.write_message('/tf_like', arr, {'data': [float(k)]}, log_time=2 + k)
        for k in range(2):
            w.write_message('/contacts', arr, {'data': [1.0]}, log_time=10 + k)
        w.finish()
    summary = replay.replay_offline(path, None, params_file=PARAMS)
    assert summary.messages_in == 1
    assert summary.skipped == {'/tf_like': (bag_io.FLOAT64_MULTI_ARRAY, 3),
                               '/contacts': (bag_io.FLOAT64_MULTI_ARRAY, 2)}
    assert {t: s['count'] for t, s in summary.to_dict()['skipped'].items()} == {
        '/tf_like': 3, '/contacts': 2}
    lines = summary.report().splitlines()
    assert (f'skipped /contacts ({bag_io.FLOAT64_MULTI_ARRAY}, 2 messages): an input of the '
            'planner, which takes geometry_msgs/msg/PoseArray, not this type') in lines
    assert (f'skipped /tf_like ({bag_io.FLOAT64_MULTI_ARRAY}, 3 messages): not an input of '
            'the planner') in lines


def test_replay_skips_an_unknown_topic_whose_schema_does_not_parse(tmp_path, capsys):
    """A topic the planner does not know is skipped even when its schema does not parse."""
    from mcap.writer import Writer
    path = tmp_path / 'weird.mcap'
    with open(path, 'wb') as f:
        w = Writer(f)
        w.start('ros2', 'test')
        schemas = {}
        for name, text in (('sensor_msgs/msg/JointState',
                            bag_io.load_schema_text('sensor_msgs/msg/JointState')),
                           ('my_pkg/msg/Weird', 'this is not ! a msg def @@@')):
            schemas[name] = w.register_schema(name, 'ros2msg', text.encode())
        js = w.register_channel('/joint_states', 'cdr', schemas['sensor_msgs/msg/JointState'])
        weird = w.register_channel('/weird', 'cdr', schemas['my_pkg/msg/Weird'])
        first = next(bag_io.read_messages(DATA / 'sphere_grasp.mcap', topics=['/joint_states'],
                                          decode=False))
        w.add_message(js, log_time=1, data=first.data, publish_time=1)
        w.add_message(weird, log_time=2, data=b'\x00\x01\x00\x00junk', publish_time=2)
        w.finish()
    with pytest.raises(bag_io.BagError, match='does not parse'):
        list(bag_io.read_messages(path))
    from compliance_planner.cli import main
    assert main(['replay', str(path), '--params', str(PARAMS)]) == 0
    captured = capsys.readouterr()
    assert 'messages in:  1' in captured.out
    assert 'skipped /weird (my_pkg/msg/Weird, 1 messages): not an input of the planner' in (
        captured.out)
    assert 'Error processing' not in captured.out + captured.err  # the parser's own print


def test_live_without_node_is_a_clear_error(capsys, ros_domain_id):
    """--live with no node on the domain: the command says so and exits 2."""
    pytest.importorskip('rclpy')
    from compliance_planner.cli import EXIT_BAD_INPUT, main
    rc = main(['replay', str(DATA / 'nan_message.mcap'), '--live', '--timeout', '1',
               '--params', str(PARAMS)])
    assert rc == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert 'no node answered on /compliance_planner/get_parameters' in err
    assert 'start one, or use --start-node; or give its --node-name' in err


def test_outputs_module_builds_the_node_layouts():
    """The shared translation: labels and layouts of docs/node.md, in publish order."""
    import compliance_planner.outputs as outputs
    summary, inputs, recorded = replay.read_inputs(DATA / 'sphere_grasp.mcap')
    msg = recorded['/fingers/index/joint_stiffness'][0].message
    assert [(d.label, d.size, d.stride) for d in msg.layout.dim] == [
        ('joint_0.0,joint_1.0,joint_2.0,joint_3.0', 4, 16),
        ('joint_0.0,joint_1.0,joint_2.0,joint_3.0', 4, 4)]
    msg = recorded['/compliance_planner/achieved_stiffness'][0].message
    assert [d.label for d in msg.layout.dim] == [outputs.OBJECT_LABEL] * 2
    diag = recorded['/diagnostics'][0].message
    assert {s.hardware_id for s in diag.status} == {'palm_link'}
    assert '/compliance_planner/markers' in recorded


def test_replay_bad_inputs_exit_2(tmp_path, capsys, monkeypatch):
    """A file that is not MCAP, and a missing parameter file, are bad input (exit 2)."""
    from compliance_planner.cli import EXIT_BAD_INPUT, EXIT_OK, main
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'not an mcap file at all')
    assert main(['replay', str(junk)]) == EXIT_BAD_INPUT
    assert 'not an MCAP file' in capsys.readouterr().err
    assert main(['replay', str(DATA / 'nan_message.mcap'), '--params',
                 str(tmp_path / 'missing.yaml')]) == EXIT_BAD_INPUT
    assert 'cannot read the parameter file' in capsys.readouterr().err
    # without --params, from another directory, the bundled Allegro configuration is used
    monkeypatch.chdir(tmp_path)
    assert main(['replay', str(DATA / 'nan_message.mcap'), '--out',
                 str(tmp_path / 'out.mcap')]) == EXIT_OK


@pytest.mark.parametrize('extra, named', [
    (['--clock'], '--clock goes with --live'),
    (['--start-node', '--rate', 'recorded'], '--rate, --start-node go with --live'),
    (['--timeout', '0'], '--timeout goes with --live'),
    (['--node-arg=-p', '--node-arg=planner.spring_max:=1.0'], '--node-arg goes with --live'),
    (['--live', '--node-arg=-p'], '--node-arg goes with --start-node'),
])
def test_live_only_options_without_live_are_bad_input(tmp_path, capsys, extra, named):
    """An offline replay given --clock, --start-node, ...: exit 2 before replaying anything."""
    from compliance_planner.cli import EXIT_BAD_INPUT, main
    out = tmp_path / 'out.mcap'
    assert main(['replay', str(DATA / 'nan_message.mcap'), '--out', str(out),
                 *extra]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert err.startswith(f'compliance-planner: error: {named}'), err
    assert not out.exists()


def _params():
    from compliance_planner.parameters import (
        parameter_specs, read_parameter_file, with_defaults,
    )
    values = read_parameter_file(PARAMS)
    return with_defaults(values, parameter_specs(values['hand.fingers']))


def _timers_fired(inputs):
    """Return an OfflineNode advanced to each input time and its (time, timer index) calls."""
    node = replay.OfflineNode(PARAMS)
    fired = []
    node._timers = [[p, (lambda t, i=i: fired.append((t, i)))]
                    for i, (p, _) in enumerate(node._timers)]
    for t in inputs:
        node.advance(t)
    return node, fired


def test_timer_model_fires_at_the_first_input_then_at_multiples_of_the_period():
    params = _params()
    periods = replay.timer_periods(params)  # watchdog, diagnostics, markers
    assert periods == [replay.timer_period_ns(params['publish.watchdog_rate']),
                       replay.timer_period_ns(params['publish.diagnostics_rate']),
                       replay.timer_period_ns(params['publish.markers_rate'])]
    t0 = 1_750_000_000_003_000_000  # 3 ms past a multiple of every period
    inputs = [t0, t0 + 5_000_000, t0 + 250_000_000]
    ticks = replay.timer_due_times(params, inputs)
    assert ticks[t0] is True and ticks[t0 + 5_000_000] is False
    expected = {t0} | {t for p in periods
                       for t in range((t0 // p + 1) * p, inputs[-1] + 1, p)}
    assert {t for t, due in ticks.items() if due} == expected
    assert set(ticks) == expected | set(inputs)
    # the offline node fires its timers at exactly those times, in creation order
    node, fired = _timers_fired(inputs)
    per_timer = sorted([(t0, i) for i in range(3)] + [
        (t, i) for i, p in enumerate(periods)
        for t in range((t0 // p + 1) * p, inputs[-1] + 1, p)])
    assert fired == per_timer  # time order; ties in creation order


def test_a_clock_jump_fires_the_timers_once_as_rcl_does():
    """
    A gap over CLOCK_JUMP_NS: every timer fires once at the next input, not period by period.

    rcl_timer_call moves a missed timer's next call past the clock by whole periods, and a
    jump onto one of its due times calls it once too (as the node does on a jumping /clock:
    test_replay_live.py::test_a_clock_jump_plays_live_as_offline).
    """
    params = _params()
    periods = replay.timer_periods(params)
    t0 = 1_750_000_000_003_000_000  # 3 ms past a multiple of every period
    w = periods[0]
    off_grid = t0 + 10 ** 14 + 1  # 1e5 s later, on no timer's grid
    on_grid = (off_grid + 2 * replay.CLOCK_JUMP_NS) // w * w + w  # the watchdog's grid only
    assert all(off_grid % p for p in periods) and on_grid % w == 0
    assert all(on_grid % p for p in periods[1:])
    inputs = [t0, off_grid, off_grid + w // 2, on_grid]
    node, fired = _timers_fired(inputs)
    assert node.clock_jumps == [(t0, off_grid), (off_grid + w // 2, on_grid)]
    assert replay.clock_jumps(inputs) == node.clock_jumps
    # by hand: the start, then after each jump every timer once (creation order), on the
    # watchdog's grid too, and the periods between
    expected = [(t0, i) for i in range(3)] + [(off_grid, i) for i in range(3)]
    expected += [(t, 0) for t in range((off_grid // w + 1) * w, off_grid + w // 2 + 1, w)]
    expected += [(on_grid, 0), (on_grid, 1), (on_grid, 2)]
    assert fired == expected
    assert node._next == [on_grid + w] + [(on_grid // p + 1) * p for p in periods[1:]]
    # the live replay on the bag clock ticks at those times (and at every input)
    ticks = replay.timer_due_times(params, inputs)
    assert {t for t, due in ticks.items() if due} == {t for t, _ in fired}
    assert set(ticks) == {t for t, _ in fired} | set(inputs)
    # the rule itself: not due, due (no jump), jumped past, jumped onto the grid
    assert replay.rcl_timer_calls(100, 10, 99) == (0, 100)
    assert replay.rcl_timer_calls(100, 10, 100) == (1, 110)
    assert replay.rcl_timer_calls(100, 10, 1005) == (1, 1010)
    assert replay.rcl_timer_calls(100, 10, 1000) == (1, 1010)


def test_a_bag_whose_first_log_time_is_0_replays_without_56_years_of_timers(tmp_path, capsys):
    """A recorder's log time 0 before the rest: one clock jump, said in the summary."""
    from compliance_planner.cli import EXIT_OK, main
    path = tmp_path / 'zero.mcap'
    msgs = list(bag_io.read_messages(DATA / 'nan_message.mcap', decode=False))
    inputs = [m for m in msgs if m.topic in bag_io.INPUT_TOPICS]
    with open(path, 'wb') as f, bag_io.BagRecorder(f) as rec:
        rec.write(inputs[0].topic, inputs[0].data, 0)
        for m in inputs:
            rec.write(m.topic, m.data, m.log_time)
    summary = replay.replay_offline(path, None, params_file=PARAMS)
    assert summary.clock_jumps == [(0, inputs[0].log_time)]
    golden = replay.replay_offline(DATA / 'nan_message.mcap', None, params_file=PARAMS)
    # the one early input adds its own steps and the timers once after the jump, no more
    assert golden.messages_out < summary.messages_out < golden.messages_out + 100
    assert main(['replay', str(path), '--params', str(PARAMS)]) == EXIT_OK
    assert 'clock jump: ' in capsys.readouterr().out


def test_timer_periods_are_what_rclpy_gives_the_node():
    rclpy = pytest.importorskip('rclpy')
    from rclpy.context import Context
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node('timers', context=ctx, use_global_arguments=False)
        for rate in (50.0, 7.0, 1.0, 3.3):
            timer = node.create_timer(1.0 / rate, lambda: None)
            assert timer.timer_period_ns == replay.timer_period_ns(rate), rate
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


def _inputs_rewritten(path, change):
    """Return a bag of ``path``'s inputs (uncompressed), ``change(i, topic, data)`` applied."""
    items = [(m.topic, m.log_time, change(i, m.topic, bytes(m.data)))
             for i, m in enumerate(bag_io.read_messages(path, decode=False))
             if m.topic in bag_io.INPUT_TOPICS]
    buf = io.BytesIO()
    with bag_io.BagRecorder(buf, compression='none') as rec:
        rec.write_many(items)
    return buf.getvalue()


def test_damaged_bags_give_a_bag_error_not_a_traceback():
    from compliance_planner.errors import CompliancePlannerError
    src = DATA / 'sphere_grasp.mcap'
    first_js = next(i for i, m in enumerate(bag_io.read_messages(src, decode=False))
                    if m.topic == '/joint_states')
    # a JointState whose CDR ends inside its name strings: neither decoder reads it. Reading
    # the bag raises; the replay rejects that one message, as the node rejects bytes it
    # cannot decode, and goes on
    cut = _inputs_rewritten(src, lambda i, t, d: d[:24] if i == first_js else d)
    with pytest.raises(bag_io.BagError, match='/joint_states: the message at log time'):
        list(bag_io.read_messages(io.BytesIO(cut)))
    kept = [m for m in bag_io.read_messages(io.BytesIO(cut), undecodable='keep')
            if isinstance(m.message, bag_io.UndecodableMessage)]
    assert len(kept) == 1 and kept[0].topic == '/joint_states'
    intact = _inputs_rewritten(src, lambda i, t, d: d)
    base, _ = replay.replay_bytes(intact, params_file=PARAMS)
    summary, out = replay.replay_bytes(cut, params_file=PARAMS)
    assert summary.rejected == base.rejected + 1
    texts = [st.message for m in bag_io.read_messages(io.BytesIO(out), undecodable='keep')
             if m.topic == '/diagnostics' for st in m.message.status]
    assert any('joint_states' in t and 'does not decode' in t for t in texts), texts[:5]
    # a file cut inside a record: read up to the last complete one, as a killed recorder's
    whole = src.read_bytes()
    summary, _ = replay.replay_bytes(whole[:3 * len(whole) // 4 + 5], params_file=PARAMS)
    assert 0 < summary.messages_in
    # ... and one cut inside its first chunk holds nothing: said, not a replay of nothing
    with pytest.raises(bag_io.BagError, match='ends before its first complete message'):
        replay.replay_bytes(whole[:len(whole) // 2], params_file=PARAMS)
    # bytes of a compressed chunk overwritten: the chunk does not decompress
    for k in range(1, 9):
        damaged = bytearray(whole)
        at = k * len(whole) // 10
        damaged[at:at + 64] = bytes(64)
        try:
            replay.replay_bytes(bytes(damaged), params_file=PARAMS)
        except CompliancePlannerError as exc:
            assert isinstance(exc, bag_io.BagError), exc


def test_bytes_changed_inside_a_chunk_fail_its_crc_and_are_not_replayed():
    """
    A chunk whose bytes changed (a bad disk, a broken copy) is damage, exit 2, not data.

    Eight bytes overwritten inside the zstd chunk of a golden still decompressed, and the
    replay planned from the garbage (max deviation 5e+274, or 0.58: a plausible-looking
    error); a bag without recorded outputs would have exited 0. The chunk's CRC says so.
    """
    whole = (DATA / 'sphere_grasp.mcap').read_bytes()
    plain = _inputs_rewritten(DATA / 'sphere_grasp.mcap', lambda i, t, d: d)  # uncompressed
    crc = r'does not match its CRC|crc validation failed in Chunk'
    for data in (whole, plain, whole[:3 * len(whole) // 4]):  # the last: no summary
        for at in (300, len(data) // 3):
            damaged = bytearray(data)
            damaged[at:at + 8] = bytes(b ^ 0xFF for b in damaged[at:at + 8])
            with pytest.raises(bag_io.BagError, match=crc):
                replay.replay_bytes(bytes(damaged), params_file=PARAMS)
    assert replay.replay_bytes(plain, params_file=PARAMS)[0].messages_in > 0


@pytest.mark.parametrize('name', ['sphere_grasp', 'contact_loss'])
def test_a_bag_cut_short_is_said_and_its_missing_end_is_not_a_deviation(name, tmp_path):
    """
    A golden cut after some chunks: a note says so, and it still compares equal (exit 0).

    The replay produces the outputs of the last inputs read, which the cut took from the
    recording: before, they were mismatches ("107 recorded, 108 produced", exit 1) that
    blamed the parameters or the wall clock.
    """
    whole = (DATA / f'{name}.mcap').read_bytes()
    assert bag_io.closed_properly(DATA / f'{name}.mcap')
    full, _ = replay.replay_bytes(whole, params_file=PARAMS)
    assert replay.CUT_SHORT not in full.notes
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(whole[:3 * len(whole) // 4 + 5])
    assert not bag_io.closed_properly(cut)
    summary = replay.replay_offline(cut, None, params_file=PARAMS)
    assert 0 < summary.messages_in < full.messages_in
    assert summary.notes == [replay.CUT_SHORT]
    assert summary.compared > 0 and not summary.mismatches, summary.mismatches
    assert summary.max_deviation <= 1e-9
    run = subprocess.run([sys.executable, '-m', 'compliance_planner.cli', 'replay', str(cut),
                          '--params', str(PARAMS)], capture_output=True, text=True,
                         cwd=str(ROOT))
    assert run.returncode == 0, run.stderr
    assert 'note: the bag ends without its summary and end magic: it was cut short' in run.stdout


def test_a_nodes_own_recording_cut_short_compares_plan_by_plan_without_what_the_cut_took(
        tmp_path):
    """
    A node's recording (its metadata) on a wall clock, cut: the plans after the cut are excused.

    Outputs 1 us after their inputs fail the message-by-message comparison, so the plans are
    compared with the recorded steps (compare_plans). The cut took the answers of the last
    plans: before, each was a mismatch ("no step of the node after it", exit 1).
    """
    msgs = list(bag_io.read_messages(DATA / 'sphere_grasp.mcap', decode=False))

    def late(m):
        return m.log_time + (0 if m.topic in bag_io.INPUT_TOPICS else 1000)

    def record(path, msgs):
        with bag_io.BagRecorder(path, metadata={'node': '/compliance_planner'},
                                chunk_size=8192,
                                topic_types={m.topic: m.type_name for m in msgs}) as rec:
            for m in sorted(msgs, key=late):
                rec.write(m.topic, m.data, late(m), publish_time=late(m))
    full = tmp_path / 'full.mcap'
    record(full, msgs)
    data = full.read_bytes()
    whole = replay.replay_offline(full, None, params_file=PARAMS)
    assert whole.per_plan and not whole.mismatches, whole.mismatches
    achieved = '/compliance_planner/achieved_stiffness'
    partial = early = 0
    cut = tmp_path / 'cut.mcap'
    for n in range(len(data) // 10, len(data), len(data) // 10):
        cut.write_bytes(data[:n])
        counts = Counter(m.topic for m in bag_io.read_messages(cut, decode=False))
        summary = replay.replay_offline(cut, None, params_file=PARAMS)
        assert summary.notes == [replay.CUT_SHORT] and summary.per_plan, n
        assert not summary.mismatches, (n, summary.mismatches)
        if not counts[achieved]:  # cut before the first step closed: nothing to compare
            early += 1
            continue
        partial += len({counts[t] for t in whole.deviation_by_topic}) > 1
        # every plan topic still compares (before: those with one message more than the
        # achieved stiffness, the last step's, were left out without a word)
        assert summary.deviation_by_topic.keys() == whole.deviation_by_topic.keys(), n
        assert 0 < summary.compared <= whole.compared
        # (the plans' ramps answer the timers of the bag's clock: the whole compares no closer)
        assert summary.max_deviation <= whole.max_deviation
    assert partial  # some cut in the middle of a step
    for n in range(1000, len(data) // 10, 512):  # and one before the first step closes
        cut.write_bytes(data[:n])
        try:
            counts = Counter(m.topic for m in bag_io.read_messages(cut, decode=False))
        except bag_io.BagError:
            continue
        if not counts[achieved] and any(counts[t] for t in whole.deviation_by_topic):
            summary = replay.replay_offline(cut, None, params_file=PARAMS)
            assert not summary.mismatches, (n, summary.mismatches)
            early += 1
            break
    assert early
    # a node that stopped answering long before the cut: those plans are still mismatches
    t_stop = msgs[0].log_time + (msgs[-1].log_time - msgs[0].log_time) * 3 // 10
    stopped = tmp_path / 'stopped.mcap'
    record(stopped, [m for m in msgs if m.topic in bag_io.INPUT_TOPICS or m.log_time < t_stop])
    stopped_data = stopped.read_bytes()
    cut.write_bytes(stopped_data[:9 * len(stopped_data) // 10])
    summary = replay.replay_offline(cut, None, params_file=PARAMS)
    assert summary.notes == [replay.CUT_SHORT]
    assert len(summary.mismatches) > 10, summary.mismatches
    # ... and one that never answered a plan, its diagnostics recorded: still mismatches
    plan_topics = set(whole.deviation_by_topic)
    record(stopped, [m for m in msgs if m.topic not in plan_topics])
    stopped_data = stopped.read_bytes()
    cut.write_bytes(stopped_data[:9 * len(stopped_data) // 10])
    summary = replay.replay_offline(cut, None, params_file=PARAMS)
    assert summary.notes == [replay.CUT_SHORT] and summary.compared == 0
    assert len(summary.mismatches) > 10, summary.mismatches
    # a topic that skipped a step (one message fewer) is not compared shifted by a step
    gap = '/fingers/index/damping'
    first = next(i for i, m in enumerate(msgs) if m.topic == gap)
    record(stopped, msgs[:first] + msgs[first + 1:])
    stopped_data = stopped.read_bytes()
    cut.write_bytes(stopped_data[:len(stopped_data) // 2])
    summary = replay.replay_offline(cut, None, params_file=PARAMS)
    assert gap not in summary.deviation_by_topic
    assert summary.max_deviation <= whole.max_deviation


def test_a_hand_stacks_topic_names_are_remapped_onto_the_nodes(tmp_path, capsys):
    """
    --remap /right_hand/joint_states:=/joint_states ...: a bag with other names replays.

    Before, each of its inputs was skipped as "not an input of the planner" (exit 0, nothing
    replayed) and there was no way to say which topic is which.
    """
    from compliance_planner.cli import main
    src = DATA / 'sphere_grasp.mcap'
    renamed = tmp_path / 'right_hand.mcap'
    with open(renamed, 'wb') as f, bag_io.BagRecorder(f) as rec:
        for m in bag_io.read_messages(src, decode=False):
            if m.topic in bag_io.INPUT_TOPICS:
                rec.register('/right_hand' + m.topic, m.type_name)
                rec.write('/right_hand' + m.topic, m.data, m.log_time)
            else:  # the node's outputs, under its own names: compared
                rec.write(m.topic, m.data, m.log_time)
    base = replay.replay_offline(src, None, params_file=PARAMS)
    topics = ('/joint_states', '/contacts', '/compliance_frame', '/desired_stiffness')
    remap = {f'/right_hand{t}': t for t in topics}
    bare = replay.replay_offline(renamed, None, params_file=PARAMS)
    assert bare.messages_in == 0 and '/right_hand/joint_states' in bare.skipped
    out = tmp_path / 'out.mcap'
    summary = replay.replay_offline(renamed, out, params_file=PARAMS, remap=remap)
    assert (summary.messages_in, summary.plans, summary.rejected) == (
        base.messages_in, base.plans, base.rejected)
    assert 'read /right_hand/joint_states as /joint_states' in summary.notes
    assert not summary.skipped
    # the outputs are the golden's, message by message, as those of the bag under its names
    assert summary.compared > 0 and summary.max_deviation <= 1e-9 and not summary.mismatches
    assert summary.deviation_by_topic == base.deviation_by_topic
    assert bare.mismatches  # without the inputs: none of the recorded outputs produced
    rules = [f'{a}:={b}' for a, b in remap.items()]
    args = ['replay', str(renamed), '--params', str(PARAMS)]
    assert main(args + [x for r in rules for x in ('--remap', r)]) == 0
    assert 'note: read /right_hand/contacts as /contacts' in capsys.readouterr().out
    for bad, why in (('/a/joint_states=/joint_states', 'expected /FROM:=/TO'),
                     ('/a/joint_states:=/joints', '/joints is not a topic of the node')):
        assert main(args + ['--remap', bad]) == 2
        assert why in capsys.readouterr().err


def test_log_times_past_int32_seconds_are_a_bag_error():
    src = DATA / 'sphere_grasp.mcap'
    items = [(m.topic, m.log_time + 2 ** 62, bytes(m.data))
             for m in bag_io.read_messages(src, decode=False) if m.topic in bag_io.INPUT_TOPICS]
    buf = io.BytesIO()
    with bag_io.BagRecorder(buf, compression='none') as rec:
        rec.write_many(items)
    with pytest.raises(bag_io.BagError, match='int32 seconds'):
        replay.replay_bytes(buf.getvalue(), params_file=PARAMS)
    assert replay.MAX_STAMP_NS // 10 ** 9 == 2 ** 31 - 1


def _first_record(data: bytes, opcode: int) -> int:
    """Return the offset of the first MCAP record with ``opcode`` (after the magic)."""
    at = 8
    while data[at] != opcode:
        at += 9 + int.from_bytes(data[at + 1:at + 9], 'little')
    return at


def test_damage_inside_a_bag_without_summary_is_not_taken_for_its_end():
    whole = (DATA / 'nan_message.mcap').read_bytes()
    cut = bytearray(whole[:3 * len(whole) // 4])  # a killed recorder: no summary
    assert list(bag_io.read_messages(io.BytesIO(bytes(cut)), decode=False))
    chunk = _first_record(bytes(cut), 0x06)
    cut[chunk] = 0x05  # the first chunk's opcode made a Message's: its channel id is unknown
    with pytest.raises(bag_io.BagError, match='a record before byte .* does not parse'):
        replay.replay_bytes(bytes(cut), params_file=PARAMS)
    # a topic filter that matches nothing in an intact stretch: no messages, no error
    assert list(bag_io.read_messages(io.BytesIO(whole[:3 * len(whole) // 4]),
                                     topics=['/nothing'])) == []


def test_live_comparison_reports_a_recorded_output_that_does_not_decode():
    import numpy as np
    from compliance_planner.replay_live import compare_responses, LiveResponse
    topic = '/fingers/index/stiffness'
    recorded = bag_io.BagMessage(topic, bag_io.FLOAT64_MULTI_ARRAY,
                                 'std_msgs/msg/Float64MultiArray', 5, 5, b'',
                                 bag_io.UndecodableMessage('cut short'))
    summary = replay.ReplaySummary()
    compare_responses({topic: [recorded]},
                      [LiveResponse(0, '/contacts', 5, {topic: np.zeros(9)})], summary)
    assert summary.mismatches == [f'{topic}: the recorded output for the response to input 0 '
                                  'does not decode']


def test_live_comparison_excuses_the_responses_a_cut_took_from_the_recording():
    """
    A cut bag's live comparison: responses the cut took from the recording are not mismatches.

    compare_responses with cut_ns: a response from the bag's last recorded output on, with no
    recorded output, is not compared; one before it still is a mismatch.
    """
    import numpy as np
    from compliance_planner.replay_live import compare_responses, LiveResponse
    topic = '/fingers/index/stiffness'
    recorded = bag_io.BagMessage(topic, bag_io.FLOAT64_MULTI_ARRAY,
                                 'std_msgs/msg/Float64MultiArray', 10, 10, b'', None)
    responses = [LiveResponse(0, '/contacts', 5, {topic: np.zeros(9)}),
                 LiveResponse(1, '/contacts', 20, {topic: np.zeros(9)})]
    for cut_ns, missed in ((None, [0, 1]), (10, [0])):
        summary = replay.ReplaySummary()
        compare_responses({topic: [recorded]}, responses, summary, cut_ns=cut_ns)
        assert summary.mismatches == [f'{topic}: no recorded output for the response to input '
                                      f'{i} (/contacts, t={responses[i].log_time})'
                                      for i in missed]


def test_live_comparison_keeps_each_topics_worst_and_excuses_a_cut_from_its_time_on():
    """
    compare_responses: per topic the worst response's max |a - b|; a cut excuses from cut_ns on.

    Two responses on one topic, the first off by 1.0 and the second by 0.25: the topic's
    deviation and the summary's are 1.0 (the worst, not the last). A response at cut_ns on a
    topic with nothing recorded then is excused ("from then on", the docstring), and so it
    is not one before it.
    """
    import numpy as np
    from compliance_planner.replay_live import compare_responses, LiveResponse
    topic, other = '/fingers/index/stiffness', '/fingers/ring/stiffness'
    recorded = [bag_io.BagMessage(topic, bag_io.FLOAT64_MULTI_ARRAY,
                                  'std_msgs/msg/Float64MultiArray', t, t, b'',
                                  SimpleNamespace(data=[0.0] * 9)) for t in (5, 10)]
    summary = replay.ReplaySummary()
    compare_responses({topic: recorded}, [LiveResponse(0, '/contacts', 5, {topic: np.ones(9)}),
                                          LiveResponse(1, '/contacts', 10,
                                                       {topic: np.full(9, 0.25)})], summary)
    assert (summary.compared, summary.max_deviation) == (2, 1.0) and not summary.mismatches
    assert summary.deviation_by_topic == {topic: 1.0}
    for t, missed in ((10, []), (9, [f'{other}: no recorded output for the response to input 2 '
                                     f'(/contacts, t=9)'])):
        summary = replay.ReplaySummary()
        compare_responses({topic: recorded},
                          [LiveResponse(2, '/contacts', t, {other: np.zeros(9)})], summary,
                          cut_ns=10)
        assert summary.mismatches == missed, t


def test_live_steps_at_the_recorded_rate_pair_the_kth_messages_of_topics_with_as_many():
    """
    _step_sets: step k is the k-th achieved stiffness and k-th message of the topics as long.

    Only the plan topics with as many messages as steps are in the sets (its docstring); one
    with fewer or more is left out of every set.
    """
    from compliance_planner.replay_live import _step_sets
    a, f, g, h = '/x/achieved_stiffness', '/fingers/index/stiffness', '/g', '/h'
    received = [(a, 0, b'a1', 3, 0), (f, 0, b'f1', 3, 0), (g, 0, b'g1', 4, 0),
                (h, 0, b'h1', 4, 0), (a, 0, b'a2', 5, 0), (f, 0, b'f2', 5, 0),
                (h, 0, b'h2', 5, 0), (h, 0, b'h3', 5, 0), ('/diagnostics', 0, b'd', 5, 0)]
    steps = [(3, {'plans': '1'}), (5, {'plans': '2'})]
    assert _step_sets(received, steps, {a, f, g, h}) == [
        (3, {a: b'a1', f: b'f1'}, {'plans': '1'}), (5, {a: b'a2', f: b'f2'}, {'plans': '2'})]


def test_live_inputs_dropped_are_those_sent_less_those_the_node_handled_meanwhile():
    """
    _dropped: per topic, sent - (handled after - handled before), when the node took fewer.

    A topic the node took every message of is not named; a node whose count went back (it
    restarted) took none of them.
    """
    from compliance_planner.replay_live import _dropped
    sent = {'/contacts': 300, '/joint_states': 10, '/compliance_frame': 4}
    before = {'/contacts': 5, '/compliance_frame': 9}
    after = {'/contacts': 105, '/joint_states': 10, '/compliance_frame': 2}
    assert _dropped(sent, before, after) == {'/contacts': 200, '/compliance_frame': 4}


def _rosbag2(path, msgs):
    """Write BagMessages (``decode=False``) as a rosbag2 bag of one MCAP file (rosbags)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_typestore, Stores
    store = get_typestore(Stores.ROS2_JAZZY)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {}
        for m in msgs:
            if m.topic not in conns:
                conns[m.topic] = w.add_connection(m.topic, m.type_name, typestore=store)
            w.write(conns[m.topic], m.log_time, m.data)
    return next(Path(path).glob('*.mcap'))


def test_a_rosbag2_directory_is_replayed_as_its_one_mcap_file(tmp_path, capsys):
    """A bag directory (rosbags' rosbag2 writer, as ros2 bag record -s mcap): its one file."""
    pytest.importorskip('rosbags.rosbag2')
    bag = tmp_path / 'rb'
    _rosbag2(bag, bag_io.read_messages(DATA / 'nan_message.mcap', decode=False))
    from compliance_planner.cli import EXIT_BAD_INPUT, EXIT_OK, main
    assert main(['replay', str(bag), '--params', str(PARAMS)]) == EXIT_OK
    out = capsys.readouterr().out
    assert 'rejected:     2' in out and _report_deviation(out) <= TOLERANCE
    assert bag_io.bag_file(bag) == next(bag.glob('*.mcap'))
    (bag / 'metadata.yaml').write_text('rosbag2_bagfile_information:\n'
                                       '  storage_identifier: sqlite3\n')
    assert main(['replay', str(bag)]) == EXIT_BAD_INPUT
    assert "stored as 'sqlite3', not MCAP" in capsys.readouterr().err
    empty = tmp_path / 'empty_dir'
    empty.mkdir()
    assert main(['replay', str(empty)]) == EXIT_BAD_INPUT
    assert 'a directory without an MCAP file' in capsys.readouterr().err
    assert main(['replay', str(tmp_path / 'missing')]) == EXIT_BAD_INPUT
    assert 'no such bag' in capsys.readouterr().err


def test_a_split_bag_whose_last_file_was_cut_short_is_said_and_compares(tmp_path, capsys):
    """
    The last file of a split bag cut short (its recorder killed): the note, and exit 0.

    The files are joined into one finished MCAP file in memory; before, that file's proper
    end hid the cut, and the outputs the cut took were mismatches (exit 1, blaming --params).
    """
    from compliance_planner.cli import EXIT_OK, main
    msgs = list(bag_io.read_messages(DATA / 'sphere_grasp.mcap', decode=False))
    t_mid = msgs[len(msgs) // 2].log_time
    split = tmp_path / 'split'
    split.mkdir()
    for name, keep in (('bag_0.mcap', lambda t: t < t_mid), ('bag_1.mcap', lambda t: t >= t_mid)):
        with bag_io.BagRecorder(split / name, chunk_size=8192) as rec:
            for m in msgs:
                if keep(m.log_time):
                    rec.write(m.topic, m.data, m.log_time)
    last = split / 'bag_1.mcap'
    data = last.read_bytes()
    last.write_bytes(data[:len(data) // 2])
    assert main(['replay', str(split), '--params', str(PARAMS), '--json']) == EXIT_OK
    got = json.loads(capsys.readouterr().out)
    assert replay.CUT_SHORT in got['notes'] and not got['mismatches']
    assert got['compared'] > 0 and got['max_deviation'] <= TOLERANCE
    assert bag_io.closed_properly(bag_io.open_bag(bag_io.bag_files(split))) is False
    last.write_bytes(data)  # whole again: no note
    assert bag_io.closed_properly(bag_io.open_bag(bag_io.bag_files(split))) is True


def test_a_cut_recording_keeps_its_metadata(tmp_path):
    """
    A node's recording cut short still names its node, so its namespace is read off.

    The recorder writes its metadata first; before, a bag without a summary had none
    (read_metadata returned {}), and a namespaced node's cut recording skipped every input.
    """
    source = DATA / 'sphere_grasp.mcap'
    spaced = tmp_path / 'spaced.mcap'
    msgs = list(bag_io.read_messages(source, decode=False))
    with bag_io.BagRecorder(spaced, metadata={'node': '/hand/compliance_planner'},
                            topic_types={'/hand' + m.topic: m.type_name for m in msgs},
                            chunk_size=8192) as rec:
        for m in msgs:
            rec.write('/hand' + m.topic, m.data, m.log_time, publish_time=m.publish_time)
    data = spaced.read_bytes()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[:len(data) // 2])
    assert bag_io.read_metadata(cut) == bag_io.read_metadata(spaced) != {}
    assert replay.recording_namespace(cut) == '/hand'
    summary = replay.replay_offline(cut, None, params_file=PARAMS)
    assert summary.messages_in > 0 and not summary.skipped
    assert replay.CUT_SHORT in summary.notes


def test_a_split_rosbag2_bag_replays_as_the_bag_it_was_split_from(tmp_path, capsys):
    """
    A bag split in three files (``ros2 bag record --max-bag-size``) replays as the whole.

    Written by rosbags, the parts are put in one directory whose metadata.yaml names them in
    recording order; the replay reproduces the committed outputs (inputs and outputs alike
    split), message by message, and OUT.mcap holds every input once. Without metadata.yaml
    the files are taken in the order of their numbers (bag_2 before bag_10).
    """
    pytest.importorskip('rosbags.rosbag2')
    from compliance_planner.cli import EXIT_BAD_INPUT, EXIT_OK, main
    msgs = list(bag_io.read_messages(DATA / 'contact_loss.mcap', decode=False))
    # cut where the log time changes, as a recorder splits: after a message, before the next
    cuts = [next(i for i in range(len(msgs) * k // 3, len(msgs))
                 if msgs[i - 1].log_time < msgs[i].log_time) for k in (1, 2)]
    cuts = [0, *cuts, len(msgs)]
    split = tmp_path / 'split'
    split.mkdir()
    names = ['split_0.mcap', 'split_2.mcap', 'split_10.mcap']  # recording order
    for name, a, b in zip(names, cuts, cuts[1:]):
        _rosbag2(tmp_path / name, msgs[a:b]).rename(split / name)
    files = ''.join(f'    - {n}\n' for n in names)
    (split / 'metadata.yaml').write_text(
        f'rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: mcap\n'
        f'  relative_file_paths:\n{files}')
    assert bag_io.bag_files(split) == [split / n for n in names]
    out = tmp_path / 'out.mcap'
    assert main(['replay', str(split), '--out', str(out), '--params', str(PARAMS)]) == EXIT_OK
    report = capsys.readouterr().out
    whole = replay.replay_offline(DATA / 'contact_loss.mcap', None, params_file=PARAMS)
    assert whole.compared > 0 and f'messages in:  {whole.messages_in}\n' in report
    assert _report_deviation(report) <= TOLERANCE and f'plans:        {whole.plans}\n' in report
    inputs = [m for m in msgs if m.topic in bag_io.INPUT_TOPICS]
    replayed = [m for m in bag_io.read_messages(out, decode=False)
                if m.topic in bag_io.INPUT_TOPICS]
    assert [(m.topic, m.log_time, m.data) for m in replayed] == [
        (m.topic, m.log_time, m.data) for m in inputs]
    # no metadata.yaml: by the numbers the names end with
    (split / 'metadata.yaml').unlink()
    assert bag_io.bag_files(split) == [split / n for n in names]
    assert bag_io.main(['info', str(split)]) == 0
    listed = capsys.readouterr().out
    n = sum(m.topic == '/joint_states' for m in msgs)
    assert any(line.split()[0] == '/joint_states' and line.split()[-1] == str(n)
               for line in listed.splitlines())
    joined = bag_io.open_bag(bag_io.bag_files(split))
    assert [(m.topic, m.log_time, m.data) for m in bag_io.read_messages(joined, decode=False)
            ] == [(m.topic, m.log_time, m.data) for m in msgs]
    # a metadata.yaml that names a file which is not there: said, exit 2
    (split / 'metadata.yaml').write_text(
        'rosbag2_bagfile_information:\n  storage_identifier: mcap\n'
        '  relative_file_paths:\n    - split_0.mcap\n    - split_1.mcap\n')
    assert main(['replay', str(split)]) == EXIT_BAD_INPUT
    assert 'names split_1.mcap, which is not there' in capsys.readouterr().err
    with pytest.raises(bag_io.BagError, match='a split bag of 3 files'):
        (split / 'metadata.yaml').unlink()
        bag_io.bag_file(split)
    (split / 'split_2.mcap').write_bytes(b'not a bag')  # one part is not MCAP: named, exit 2
    assert main(['replay', str(split)]) == EXIT_BAD_INPUT
    assert 'split_2.mcap: not an MCAP file (bad magic)' in capsys.readouterr().err


def test_outputs_recorded_and_never_produced_exit_1(tmp_path, capsys):
    """
    A topic recorded and not produced at all is a mismatch with nothing compared: exit 1.

    Before, the exit status looked at the deviation only when some message was compared, so
    "5 recorded, 0 produced" printed its mismatch and exited 0.
    """
    from compliance_planner.cli import EXIT_INFEASIBLE, main
    path = tmp_path / 'outputs_only.mcap'
    with bag_io.BagRecorder(path) as rec:  # a desired stiffness and no contacts: no plan
        rec.write('/desired_stiffness', bag_io.float64_multi_array(np.eye(6) * 100.0, rows=6),
                  1_000_000_000)
        for k in range(5):
            rec.write('/compliance_planner/achieved_stiffness', np.zeros(36), 1_000_000_000 + k)
    assert main(['replay', str(path), '--params', str(PARAMS)]) == EXIT_INFEASIBLE
    captured = capsys.readouterr()
    assert '5 recorded, 0 produced' in captured.out and 'deviate' in captured.err


def test_outputs_a_node_recorded_after_the_last_input_are_left_out_with_a_note(
        tmp_path, capsys):
    """
    A node's recording on the bag clock goes on after the last input: not a mismatch.

    A node run by ``replay --live --clock`` with ``record.path`` also records what it
    publishes at the driver's closing tick; the replay ends at the last input. Before, those
    outputs made "112 recorded, 111 produced", then a plan-by-plan comparison whose steps
    tie with the inputs' log times, off by 195 N/m, exit 1. Here: the golden with the last
    step's outputs once more, 1 s after the last input.
    """
    from compliance_planner.cli import EXIT_OK, main
    path = tmp_path / 'longer.mcap'
    messages = list(bag_io.read_messages(DATA / 'box_grasp.mcap', decode=False))
    t_last = max(m.log_time for m in messages if m.topic in bag_io.INPUT_TOPICS)
    last = {m.topic: m for m in messages if m.topic not in bag_io.INPUT_TOPICS}
    with open(path, 'wb') as f, bag_io.BagRecorder(
            f, metadata={'node': '/compliance_planner'}) as rec:
        for m in messages:
            rec.write(m.topic, m.data, m.log_time)
        for m in last.values():
            rec.write(m.topic, m.data, t_last + 10 ** 9)
    summary = replay.replay_offline(path, None, params_file=PARAMS)
    assert not summary.mismatches and not summary.per_plan, summary.mismatches
    assert summary.max_deviation <= TOLERANCE
    golden = replay.replay_offline(DATA / 'box_grasp.mcap', None, params_file=PARAMS)
    assert summary.compared == golden.compared
    note = f'{len(last)} recorded outputs after the last input (log time {t_last} ns)'
    assert any(n.startswith(note) for n in summary.notes), summary.notes
    assert main(['replay', str(path), '--params', str(PARAMS)]) == EXIT_OK
    assert note in capsys.readouterr().out


def test_a_bag_without_planner_inputs_says_that_nothing_was_replayed(tmp_path, capsys):
    """An empty bag, or one whose topics are all unknown: a warning, not a silent 0 0 0."""
    from compliance_planner.cli import EXIT_OK, main
    path = tmp_path / 'empty.mcap'
    with open(path, 'wb') as f, bag_io.BagRecorder(f):
        pass
    assert main(['replay', str(path), '--params', str(PARAMS)]) == EXIT_OK
    captured = capsys.readouterr()
    assert 'messages in:  0' in captured.out
    assert 'no planner input' in captured.err and 'nothing was replayed' in captured.err
    assert main(['replay', str(DATA / 'nan_message.mcap'), '--params', str(PARAMS)]) == EXIT_OK
    assert 'nothing was replayed' not in capsys.readouterr().err


def test_inputs_under_other_names_are_a_mismatch_with_the_remap_to_give(tmp_path, capsys):
    """
    A golden with its inputs under /right_hand: exit 1 and the --remap options that replay it.

    Before: every output a mismatch, yet exit 0 (nothing was replayed), and no word of the
    inputs that were there under other names; with only some of them renamed, the hint
    blamed the parameters or the wall clock.
    """
    from compliance_planner.cli import EXIT_INFEASIBLE, EXIT_OK, main
    msgs = list(bag_io.read_messages(DATA / 'sphere_grasp.mcap', decode=False))

    def renamed(path, topics):
        def name(t):
            return '/right_hand' + t if t in topics else t
        with bag_io.BagRecorder(path, topic_types={name(m.topic): m.type_name
                                                   for m in msgs}) as rec:
            for m in msgs:
                rec.write(name(m.topic), m.data, m.log_time)
        return path
    every = renamed(tmp_path / 'all.mcap', set(bag_io.INPUT_TOPICS))
    assert main(['replay', str(every), '--params', str(PARAMS)]) == EXIT_INFEASIBLE
    captured = capsys.readouterr()
    assert 'nothing was replayed; the bag has them under other names: replay with' in captured.err
    remaps = re.findall(r'--remap (\S+)', captured.err)
    assert sorted(remaps) == sorted(f'/right_hand{t}:={t}' for t in (
        '/joint_states', '/contacts', '/compliance_frame', '/desired_stiffness'))
    assert '(and ' in captured.out and 'more mismatches: --json lists all)' in captured.out
    args = [a for r in remaps for a in ('--remap', r)]
    assert main(['replay', str(every), '--params', str(PARAMS)] + args) == EXIT_OK
    one = renamed(tmp_path / 'one.mcap', {'/joint_states'})
    assert main(['replay', str(one), '--params', str(PARAMS)]) == EXIT_INFEASIBLE
    err = capsys.readouterr().err
    assert ('inputs of the planner were skipped under other names: replay with --remap '
            '/right_hand/joint_states:=/joint_states') in err
    assert 'other parameters than --params' not in err
    # a copy of an input that was replayed is no input under another name
    summary = replay.ReplaySummary(skipped={'/left_hand/joint_states': (
        'sensor_msgs/msg/JointState', 5)}, skip_reasons={
        '/left_hand/joint_states': replay.NOT_AN_INPUT}, input_topics=frozenset(
        {'/joint_states'}))
    assert replay.remap_hint(summary) == ''
    # two hands: both candidates named, for one to be chosen; both given: refused
    summary = replay.ReplaySummary(
        skipped={f'/{h}/joint_states': ('sensor_msgs/JointState', 5) for h in ('l', 'r')},
        skip_reasons={f'/{h}/joint_states': replay.NOT_AN_INPUT for h in ('l', 'r')})
    assert replay.remap_hint(summary) == ('one of --remap /l/joint_states:=/joint_states, '
                                          '--remap /r/joint_states:=/joint_states')
    remaps, problem = replay.parse_remaps(['/l/joint_states:=/joint_states',
                                           '/r/joint_states:=/joint_states'])
    assert problem == ('--remap maps two topics onto /joint_states: /l/joint_states and '
                       '/r/joint_states')
    # outputs alone: said as such, exit 1 (not "deviate by more than 1e-09" with none compared)
    outputs_only = tmp_path / 'outputs.mcap'
    with bag_io.BagRecorder(outputs_only, topic_types={m.topic: m.type_name for m in msgs}) as rec:
        for m in msgs:
            if m.topic not in bag_io.INPUT_TOPICS:
                rec.write(m.topic, m.data, m.log_time)
    assert main(['replay', str(outputs_only), '--params', str(PARAMS)]) == EXIT_INFEASIBLE
    err = capsys.readouterr().err
    assert 'holds outputs of the planner but none of its inputs' in err
    assert 'deviate' not in err


def test_bag_info_piped_into_a_reader_that_stops_is_not_an_error():
    """`python -m compliance_planner.bag_io info BAG | head -1`: no BrokenPipeError."""
    import subprocess
    import sys
    proc = subprocess.Popen([sys.executable, '-m', 'compliance_planner.bag_io', 'info',
                             str(DATA / 'sphere_grasp.mcap')], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, cwd=ROOT)
    proc.stdout.close()  # the reader is gone before the first line
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 0, err
    assert 'Traceback' not in err and 'BrokenPipe' not in err


def _as_node_recording(path, drop_timer_steps=True, change=None):
    """
    Rewrite sphere_grasp as a node's own recording (metadata ``node``) whose timers differ.

    The outputs of the replay's timer steps are left out (a node on its wall clock has its
    own); ``change(topic, k, message)`` may return a new k-th message (a dict) of an output.
    """
    node = replay.OfflineNode(PARAMS)
    _, inputs, _ = replay.read_inputs(DATA / 'sphere_grasp.mcap')
    node.run(inputs)
    timer = {m for s in node.steps if s.cause is None for m in s.messages}
    seen = {}
    with open(path, 'wb') as f, bag_io.BagRecorder(
            f, metadata={'node': '/compliance_planner'}) as rec:
        for m in bag_io.read_messages(DATA / 'sphere_grasp.mcap'):
            k = seen.get(m.topic, 0)
            seen[m.topic] = k + 1
            if drop_timer_steps and (m.topic, k) in timer:
                continue
            data = m.data
            if change is not None and m.topic not in bag_io.INPUT_TOPICS:
                data = change(m.topic, k, m.message) or data
            rec.write(m.topic, data, m.log_time)
    return node


def test_a_nodes_wall_clock_recording_is_compared_plan_by_plan(tmp_path, capsys):
    """record.path on the wall clock: the plans are matched to the recording's steps."""
    from compliance_planner.cli import EXIT_INFEASIBLE, EXIT_OK, main
    path = tmp_path / 'node.mcap'
    node = _as_node_recording(path)
    plans = sum(1 for s in node.steps if s.planned and s.cause is not None)
    summary = replay.replay_offline(path, None, params_file=PARAMS)
    assert summary.per_plan and not summary.mismatches, summary.mismatches
    assert summary.compared == 25 * plans  # 4 fingers x 6 topics + achieved stiffness
    assert summary.max_deviation <= TOLERANCE
    assert main(['replay', str(path), '--params', str(PARAMS)]) == EXIT_OK
    assert 'plan by plan' in capsys.readouterr().out
    # a changed plan value is found: the 3rd plan step's index stiffness
    third = [s for s in node.steps if s.planned and s.cause is not None][2]
    k3 = dict(third.messages)['/fingers/index/stiffness']

    def change(topic, k, msg):
        if topic == '/fingers/index/stiffness' and k == k3:
            data = list(msg.data)
            data[0] += 1e-3
            return {'layout': {'dim': [{'label': d.label, 'size': d.size, 'stride': d.stride}
                                       for d in msg.layout.dim], 'data_offset': 0},
                    'data': data}
    changed = tmp_path / 'changed.mcap'
    _as_node_recording(changed, change=change)
    summary = replay.replay_offline(changed, None, params_file=PARAMS)
    assert summary.per_plan
    assert summary.deviation_by_topic['/fingers/index/stiffness'] == pytest.approx(1e-3)
    assert main(['replay', str(changed), '--params', str(PARAMS)]) == EXIT_INFEASIBLE
    # a recording that is not the node's keeps the message-by-message comparison
    golden = replay.replay_offline(DATA / 'sphere_grasp.mcap', None, params_file=PARAMS)
    assert not golden.per_plan and golden.compared == golden.messages_out


def test_a_recorded_plan_that_does_not_decode_deviates_by_inf_plan_by_plan(tmp_path, capsys):
    """
    A node's wall-clock recording whose 3rd plan's index stiffness is bytes that do not decode.

    Compared plan by plan, that plan deviates by inf (exit 1), as the message-by-message
    comparison of the same bytes in a golden finds (it cannot be what the replay made).
    """
    from compliance_planner.cli import EXIT_INFEASIBLE, main
    topic, damaged = '/fingers/index/stiffness', b'\x00\x01\x00\x00\x05'  # ends early
    node = _as_node_recording(tmp_path / 'node.mcap')
    third = [s for s in node.steps if s.planned and s.cause is not None][2]
    k3 = dict(third.messages)[topic]
    path = tmp_path / 'damaged.mcap'
    _as_node_recording(path, change=lambda t, k, msg: damaged if (t, k) == (topic, k3) else None)
    summary = replay.replay_offline(path, None, params_file=PARAMS)
    assert summary.per_plan and summary.max_deviation == math.inf
    assert summary.deviation_by_topic[topic] == math.inf
    # and named: which topic, which plan, why (the list was empty)
    assert summary.mismatches == [f'{topic} of the plan at log time {third.t_ns} ns (input '
                                  f'{third.cause}): the recorded message does not decode']
    assert summary.mismatched_topics == {topic}
    assert max(d for t, d in summary.deviation_by_topic.items() if t != topic) <= TOLERANCE
    assert main(['replay', str(path), '--params', str(PARAMS)]) == EXIT_INFEASIBLE
    # the same bytes in a golden, compared message by message
    buf = io.BytesIO()
    with bag_io.BagRecorder(buf) as rec:
        first = True
        for m in bag_io.read_messages(DATA / 'sphere_grasp.mcap', decode=False):
            data = m.data
            if m.topic == topic and first:
                data, first = damaged, False
            rec.write(m.topic, data, m.log_time)
    golden = replay.replay_offline(io.BytesIO(buf.getvalue()), None, params_file=PARAMS)
    assert not golden.per_plan and golden.deviation_by_topic[topic] == math.inf


def test_a_recorded_plan_of_another_layout_deviates_by_inf_plan_by_plan(tmp_path):
    """
    The 3rd plan's index stiffness recorded with the same values under another layout.

    Compared plan by plan it deviates by inf, named "layout differs", as the message-by-message
    comparison finds (the plan-by-plan one compared the values alone; found by a review).
    """
    topic = '/fingers/index/stiffness'
    node = _as_node_recording(tmp_path / 'node.mcap')
    third = [s for s in node.steps if s.planned and s.cause is not None][2]
    k3 = dict(third.messages)[topic]

    def other_layout(t, k, msg):
        if (t, k) != (topic, k3):
            return None
        dims = [] if msg.layout.dim else [{'label': 'other', 'size': len(msg.data),
                                           'stride': len(msg.data)}]
        return {'layout': {'dim': dims, 'data_offset': 0}, 'data': list(msg.data)}
    path = tmp_path / 'relabelled.mcap'
    _as_node_recording(path, change=other_layout)
    summary = replay.replay_offline(path, None, params_file=PARAMS)
    assert summary.per_plan and summary.deviation_by_topic[topic] == math.inf
    assert summary.mismatches == [f'{topic} of the plan at log time {third.t_ns} ns (input '
                                  f'{third.cause}): layout differs']
    assert max(d for t, d in summary.deviation_by_topic.items() if t != topic) <= TOLERANCE


def test_steps_answer_their_causes_in_order():
    """By hand: a step before its cause was sent is the node's own and answers none."""
    sent = [-1, 0, 0, 3, 3, 5]  # per step, the latest input sent before it
    assert replay.answers_in_order(sent, [0, 2, 3]) == [(1, 0), (3, 1), (4, 2)]
    assert replay.answers_in_order(sent, []) == []
    assert replay.answers_in_order([], [0]) == []
    assert replay.answers_in_order([4, 4], [0, 1, 2]) == [(0, 0), (1, 1)]


def _rewrite(source, dest, *, metadata=None, topic=lambda t: t, label=None, statuses=None,
             extra=()):
    """
    Copy a bag as another node would have recorded it.

    ``topic`` renames topics; ``label`` renames the planner's statuses
    (``compliance_planner: ...`` -> ``<label>: ...``); ``statuses(list of dicts)`` returns a
    /diagnostics message's statuses; ``extra``: (log time, DiagnosticArray dict) to add.
    """
    msgs = list(bag_io.read_messages(source))
    items = []
    for m in msgs:
        data = m.data
        if m.topic == '/diagnostics' and (label or statuses):
            d = replay._plain(m.message)
            sts = d['status']
            if label:
                sts = [dict(st, name=label + st['name'][len('compliance_planner'):])
                       for st in sts]
            if statuses:
                sts = statuses(sts)
            data = dict(d, status=sts)
        items.append((topic(m.topic), m.log_time, data))
    items += [('/diagnostics', t, d) for t, d in extra]
    items.sort(key=lambda item: item[1])
    types = {topic(m.topic): m.type_name for m in msgs}
    with bag_io.BagRecorder(dest, metadata=metadata or {}, topic_types=types) as rec:
        for t, log_time, data in items:
            rec.write(t, data, log_time)


def _status(name, message='ok'):
    return {'level': 0, 'name': name, 'message': message, 'hardware_id': 'hw',
            'values': []}


def _replay_json(capsys, *args, params=PARAMS):
    from compliance_planner.cli import main
    code = main(['replay', *map(str, args), '--params', str(params), '--json'])
    return code, json.loads(capsys.readouterr().out)


def test_a_renamed_nodes_own_recording_compares_message_by_message(tmp_path, capsys):
    """Its statuses are named hand_a: ...; replayed with --node-name hand_a, they compare."""
    from compliance_planner.cli import EXIT_OK
    source = DATA / 'nan_message.mcap'
    own = tmp_path / 'own.mcap'
    _rewrite(source, own, metadata={'node': '/compliance_planner'})
    code, plain = _replay_json(capsys, own)
    assert code == EXIT_OK and not plain['per_plan'] and plain['compared'] > 0
    renamed = tmp_path / 'hand_a.mcap'
    _rewrite(source, renamed, metadata={'node': '/hand_a'}, label='hand_a',
             topic=lambda t: t.replace('/compliance_planner/', '/hand_a/'))
    params = tmp_path / 'any_node.yaml'  # the bundled file, for any node name
    text = PARAMS.read_text()
    assert text.count('\ncompliance_planner:\n') == 1
    params.write_text(text.replace('\ncompliance_planner:\n', '\n/**:\n'))
    code, got = _replay_json(capsys, renamed, '--node-name', 'hand_a', params=params)
    assert code == EXIT_OK, got['mismatches']
    assert not got['per_plan'] and not got['mismatches']
    assert got['compared'] == plain['compared']
    assert got['max_deviation'] == plain['max_deviation'] <= TOLERANCE
    out = tmp_path / 'out.mcap'
    code, _ = _replay_json(capsys, renamed, '--node-name', 'hand_a', '--out', out,
                           params=params)
    names = {st.name for m in bag_io.read_messages(out) if m.topic == '/diagnostics'
             for st in m.message.status}
    assert names and all(n.startswith('hand_a: ') for n in names), names


def test_other_nodes_statuses_on_diagnostics_are_not_the_planners(tmp_path, capsys):
    """A driver's DiagnosticArrays, and its statuses beside the planner's, are left out."""
    from compliance_planner.cli import EXIT_OK
    source = DATA / 'nan_message.mcap'
    plain_code, plain = _replay_json(capsys, source)
    times = [m.log_time for m in bag_io.read_messages(source, decode=False)]
    driver = [(t, {'header': {'stamp': {'sec': 0, 'nanosec': 0}, 'frame_id': ''},
                   'status': [_status('allegro_driver: hardware')]}) for t in times[::50]]
    mixed = tmp_path / 'mixed.mcap'
    _rewrite(source, mixed, extra=driver,
             statuses=lambda sts: sts + [_status('left_hand/compliance_planner: planner')])
    code, got = _replay_json(capsys, mixed)
    assert code == plain_code == EXIT_OK, got['mismatches']
    assert not got['mismatches'] and got['compared'] == plain['compared']
    assert any('allegro_driver, left_hand/compliance_planner' in n for n in got['notes'])


def test_the_nodes_outputs_status_from_the_dds_graph_is_not_compared(tmp_path, capsys):
    """
    The node's ``outputs`` WARN (another node on a finger topic) in a recording: not compared.

    It comes from the DDS graph, which no replay has; before, every /diagnostics from it on
    was a mismatch (6 statuses recorded, 5 produced) and the replay exited 1 (found by a
    review of the status).
    """
    from compliance_planner.cli import EXIT_OK
    source = DATA / 'nan_message.mcap'
    plain_code, plain = _replay_json(capsys, source)
    warn = dict(_status('compliance_planner: outputs', 'another node publishes on '
                        '/fingers/ring/joint_stiffness: ...'), level=1)
    own = tmp_path / 'graph.mcap'
    _rewrite(source, own, metadata={'node': '/compliance_planner'},
             statuses=lambda sts: sts + [dict(warn, hardware_id=sts[0]['hardware_id'])])
    code, got = _replay_json(capsys, own)
    assert code == plain_code == EXIT_OK, got['mismatches']
    assert not got['mismatches'] and got['compared'] == plain['compared']


def test_a_recording_with_adapter_statuses_leaves_diagnostics_out_offline(tmp_path, capsys):
    """
    The node's adapters publish /diagnostics of their own: offline, it is not compared.

    The rest compares message by message (before: a node's own recording fell back to the
    comparison plan by plan, as if recorded on the wall clock, with a false deviation).
    """
    from compliance_planner.cli import EXIT_OK
    source = DATA / 'stiffness_sweep.mcap'
    plain_code, plain = _replay_json(capsys, source)
    own = tmp_path / 'adapters.mcap'
    _rewrite(source, own, metadata={'node': '/compliance_planner'},
             statuses=lambda sts: sts + [_status('compliance_planner: adapter ros2_control')])
    code, got = _replay_json(capsys, own)
    assert code == plain_code == EXIT_OK, got['mismatches']
    assert not got['per_plan'] and not got['mismatches']
    n_diagnostics = sum(1 for m in bag_io.read_messages(source, decode=False)
                        if m.topic == '/diagnostics')
    assert got['compared'] == plain['compared'] - n_diagnostics > 0
    assert '/diagnostics' not in got['deviation_by_topic']
    assert any('/diagnostics not compared' in n and 'ros2_control' in n for n in got['notes'])
    assert got['max_deviation'] <= TOLERANCE


def test_a_diagnostics_mismatch_of_an_own_bag_clock_recording_is_reported(tmp_path, capsys):
    """Every step compares: the recording is on the bag's clock; the mismatch stays."""
    from compliance_planner.cli import EXIT_OK
    source = DATA / 'nan_message.mcap'
    own = tmp_path / 'own.mcap'

    def change_first(sts):
        return [dict(sts[0], message=sts[0]['message'] + ' (changed)')] + sts[1:]
    _rewrite(source, own, metadata={'node': '/compliance_planner'}, statuses=change_first)
    code, got = _replay_json(capsys, own)
    assert code != EXIT_OK and not got['per_plan']
    assert got['mismatches'] and all(m.startswith('/diagnostics[') for m in got['mismatches'])


def test_a_namespaced_nodes_own_recording_is_read_without_its_namespace(tmp_path, capsys):
    """/hand/joint_states ... with metadata node /hand/compliance_planner: replayed as at root."""
    from compliance_planner.cli import EXIT_OK, main
    source = DATA / 'nan_message.mcap'
    spaced = tmp_path / 'spaced.mcap'
    # as the node in /hand records: its topics and its status names ('hand/compliance_planner:')
    _rewrite(source, spaced, metadata={'node': '/hand/compliance_planner'},
             topic=lambda t: '/hand' + t, label='hand/compliance_planner')
    assert replay.recording_namespace(spaced) == '/hand'
    assert replay.recording_namespace(source) == ''
    assert main(['replay', str(source), '--params', str(PARAMS), '--json']) == EXIT_OK
    plain = json.loads(capsys.readouterr().out)
    assert main(['replay', str(spaced), '--params', str(PARAMS), '--json']) == EXIT_OK
    got = json.loads(capsys.readouterr().out)
    assert got['namespace'] == '/hand' and not got['skipped']
    for key in ('messages_in', 'messages_out', 'plans', 'rejected', 'compared'):
        assert got[key] == plain[key], key
    assert plain['messages_in'] > 0 and plain['compared'] > 0
    assert got['max_deviation'] == plain['max_deviation'] <= TOLERANCE


def test_contacts_from_the_fingertips_skip_a_bags_contacts_as_the_node_does(tmp_path):
    """
    With ``contacts.source: fingertips`` the node has no contacts subscription.

    The offline replay skips a bag's /contacts, saying why, and gives what the same bag without
    them gives (before, each was fed, rejected and counted, with an ERROR diagnostic).
    """
    text = PARAMS.read_text()
    assert text.count('source: "topic"') == 1
    params = tmp_path / 'fingertips.yaml'
    params.write_text(text.replace('source: "topic"', 'source: "fingertips"'))
    source = DATA / 'sphere_grasp.mcap'

    def bag(keep):
        buf = io.BytesIO()
        with bag_io.BagRecorder(buf, compression='none') as rec:
            rec.write_many([(m.topic, m.log_time, bytes(m.data))
                            for m in bag_io.read_messages(source, decode=False)
                            if m.topic in bag_io.INPUT_TOPICS and keep(m.topic)])
        return buf.getvalue()

    n_contacts = sum(1 for m in bag_io.read_messages(source, decode=False)
                     if m.topic == '/contacts')
    assert n_contacts > 10
    with_contacts, out = replay.replay_bytes(bag(lambda t: True), params_file=params)
    without, out_without = replay.replay_bytes(bag(lambda t: t != '/contacts'),
                                               params_file=params)
    assert with_contacts.skipped['/contacts'][1] == n_contacts
    assert 'contacts.source is fingertips' in with_contacts.skip_reasons['/contacts']
    assert 'contacts.source is fingertips' in with_contacts.report()
    assert with_contacts.plans > 0
    assert (with_contacts.rejected, with_contacts.plans) == (without.rejected, without.plans)
    assert out == out_without


def test_a_stream_of_bad_messages_paces_diagnostics_and_names_each_input():
    """
    Every other joint state NaN at 1 kHz: about 10 /diagnostics a second, not 500.

    The first rejection goes out at once, and so does another input's (a NaN desired
    stiffness 150 ms later, cleared by a valid one 1 ms after): each input's ERROR is seen.
    Before, every rejected message and every status change published an array (found by an
    audit of the node in a hand stack: 97-110 arrays a second).
    """
    sc = scenarios.build_scenario('sphere_grasp', PARAMS, duration_ms=1000)
    t0 = scenarios.T0_NS
    first_nan = t0 + 200 * 10 ** 6
    nan_desired = t0 + 350 * 10 ** 6
    msgs, k = [], 0
    for topic, t, m in sc.messages:
        if topic == '/joint_states' and first_nan <= t < t0 + 700 * 10 ** 6:
            k += 1
            if k % 2:
                m = dict(m, position=[math.nan] + list(m['position'][1:]))
        msgs.append((topic, t, m))
    desired = next(m for topic, _, m in sc.messages if topic == '/desired_stiffness')
    msgs += [('/desired_stiffness', nan_desired, dict(desired, data=[math.nan] * 36)),
             ('/desired_stiffness', nan_desired + 10 ** 6, desired)]
    msgs.sort(key=lambda x: x[1])
    buf = io.BytesIO()
    scenarios.write_scenario(scenarios.Scenario('x', 'x', tuple(msgs)), buf)
    summary, out = replay.replay_bytes(buf.getvalue(), params_file=PARAMS)
    assert summary.rejected == 251
    arrays = [(m.log_time, m.message.status[0]) for m in bag_io.read_messages(
        io.BytesIO(out), topics=['/diagnostics'])]
    during = [(t, st) for t, st in arrays if first_nan <= t < t0 + 700 * 10 ** 6]
    assert len(during) <= 0.5 / 0.1 + 2, len(during)
    at = {t: st.message for t, st in during}
    assert 'rejected joint_states message' in at.get(first_nan, ''), at
    assert 'rejected desired_stiffness message' in at.get(nan_desired, ''), at


_LEFT_URDF = 'example-robot-data:robots/allegro_hand_description/urdf/allegro_left_hand.urdf'


def _two_hand_file(path, *, spaced):
    """
    Write a two-hand file: the bundled file under ``/**`` and, per ``spaced`` key, overrides.

    ``spaced``: namespace -> True for the right hand's URDF (the bundled file's: the goldens'
    hand), False for the left hand's.
    """
    text = PARAMS.read_text()
    right = 'example-robot-data:robots/allegro_hand_description/urdf/allegro_right_hand.urdf'
    assert text.count('\ncompliance_planner:\n') == 1 and right in text
    text = text.replace('\ncompliance_planner:\n', '\n/**:\n')
    for ns, is_right in spaced.items():
        text += (f'{ns}/compliance_planner:\n  ros__parameters:\n    hand:\n      urdf_path: '
                 f'"{right if is_right else _LEFT_URDF}"\n')
    path.write_text(text)
    return path


def _spaced_recording(source, dest, ns):
    _rewrite(source, dest, metadata={'node': f'{ns}/compliance_planner'},
             topic=lambda t: ns + t, label=f'{ns[1:]}/compliance_planner')
    return dest


@pytest.mark.parametrize('ns, spaced', [
    # /** for both hands, the left hand's URDF for /left_hand: the right node reads /** alone
    ('/right_hand', {'/left_hand': False}),
    # a key for each namespace: each node its own
    ('/right_hand', {'/left_hand': False, '/right_hand': True}),
    ('/left_hand', {'/left_hand': True, '/right_hand': False}),
])
def test_a_namespaced_recording_reads_the_keys_its_node_read(tmp_path, capsys, ns, spaced):
    """
    A two-hand parameter file: the replay of one node's recording reads that node's keys.

    Before, the file's one namespaced key was read whatever its namespace (the left hand's
    URDF for the right node's recording: deviation 3.2, exit 1), and a key for each of two
    namespaces was refused ('2 namespaced keys ... keep one').
    """
    from compliance_planner.cli import EXIT_OK
    source = DATA / 'nan_message.mcap'
    code, plain = _replay_json(capsys, source)
    assert code == EXIT_OK and plain['compared'] > 0
    own = _spaced_recording(source, tmp_path / 'own.mcap', ns)
    params = _two_hand_file(tmp_path / 'two_hands.yaml', spaced=spaced)
    code, got = _replay_json(capsys, own, params=params)
    assert code == EXIT_OK, got['mismatches'][:3]
    assert got['namespace'] == ns and not got['notes']
    assert got['compared'] == plain['compared']
    assert got['max_deviation'] <= TOLERANCE


def test_a_file_without_the_recorded_nodes_keys_is_read_at_the_root_saying_so(tmp_path,
                                                                              capsys):
    """
    A bare-keyed file (the bundled one) for a namespaced recording: read, with a note.

    Its ``compliance_planner:`` is not read by the node in /hand; nothing else in the file is
    either, so the replay reads it as the node at the root would and says which key it read.
    A file with only another namespace's key is refused, not read for this node.
    """
    from compliance_planner.cli import EXIT_BAD_INPUT, EXIT_OK
    source = DATA / 'nan_message.mcap'
    own = _spaced_recording(source, tmp_path / 'own.mcap', '/right_hand')
    code, got = _replay_json(capsys, own)
    assert code == EXIT_OK
    assert len(got['notes']) == 1, got['notes']
    note = got['notes'][0]
    assert str(PARAMS) in note and "read 'compliance_planner' instead" in note
    assert 'the node /right_hand/compliance_planner reads' in note
    other = tmp_path / 'left_only.yaml'
    other.write_text(PARAMS.read_text().replace('\ncompliance_planner:\n',
                                                '\n/left_hand/compliance_planner:\n'))
    from compliance_planner.cli import main
    assert main(['replay', str(own), '--params', str(other)]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert 'no parameters for the node' in err and '/left_hand/compliance_planner' in err


@pytest.mark.parametrize('layered', [False, True])
def test_a_refused_file_names_the_recorded_node_and_the_keys_it_reads(tmp_path, capsys,
                                                                      layered):
    """
    A file with only the other hand's key, for /right_hand/compliance_planner's recording.

    The refusal names that node and the keys it reads (docs/bags.md: /**,
    /right_hand/compliance_planner, ...). Before, it named the node compliance_planner and
    told the user to key the file ``compliance_planner:``, which the recorded node does not
    read. The same when the file is layered after one the node reads.
    """
    from compliance_planner.cli import EXIT_BAD_INPUT, main
    own = _spaced_recording(DATA / 'nan_message.mcap', tmp_path / 'own.mcap', '/right_hand')
    other = tmp_path / 'left_only.yaml'
    other.write_text(PARAMS.read_text().replace('\ncompliance_planner:\n',
                                                '\n/left_hand/compliance_planner:\n'))
    star = tmp_path / 'star.yaml'
    star.write_text(PARAMS.read_text().replace('\ncompliance_planner:\n', '\n/**:\n'))
    files = ['--params', str(star)] if layered else []
    assert main(['replay', str(own), *files, '--params', str(other)]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert f'{other}: no parameters for the node /right_hand/compliance_planner:' in err, err
    assert 'key must be /right_hand/compliance_planner: or /**:' in err, err
    assert 'must be compliance_planner:' not in err
    assert "the file has '/left_hand/compliance_planner'" in err


def test_the_unknown_parameter_warning_reads_the_recorded_nodes_keys(tmp_path, capsys):
    """A typo under the other hand's key is not warned about; one under the node's own is."""
    from compliance_planner.cli import main
    source = DATA / 'nan_message.mcap'
    own = _spaced_recording(source, tmp_path / 'own.mcap', '/right_hand')
    params = _two_hand_file(tmp_path / 'two.yaml',
                            spaced={'/left_hand': False, '/right_hand': True})
    text = params.read_text()
    for ns, warned in (('/left_hand', False), ('/right_hand', True)):
        typo = tmp_path / f'typo_{ns[1:]}.yaml'
        typo.write_text(text.replace(f'{ns}/compliance_planner:\n  ros__parameters:\n',
                                     f'{ns}/compliance_planner:\n  ros__parameters:\n'
                                     '    gains:\n      null_space_stifness: 1.0\n'))
        main(['replay', str(own), '--params', str(typo)])
        err = capsys.readouterr().err
        assert ('null_space_stifness' in err) == warned, (ns, err)


@pytest.mark.parametrize('recorder, node_name', [
    # a golden (another recorder's bag: the node at the root, /compliance_planner/...)
    (None, 'left_hand/compliance_planner'),
    (None, 'hand_b'),
    # a renamed node's own recording (/hand_a/achieved_stiffness), replayed as the default node
    ('/hand_a', 'compliance_planner'),
    # a namespaced node's own recording, replayed as the other hand's node
    ('/right_hand/compliance_planner', 'left_hand/compliance_planner'),
])
def test_the_recorded_nodes_private_topics_are_read_as_the_replay_nodes(
        tmp_path, capsys, recorder, node_name):
    """
    ``--node-name``: the recording's ``~/achieved_stiffness`` and ``~/markers`` compare.

    Only the private topics follow the node's name (docs/bags.md); the recorded node's are
    read as the replay's node's, saying so. Before, ``--node-name left_hand/compliance_planner``
    skipped the golden's /compliance_planner/achieved_stiffness ('not an input of the
    planner') and every step mismatched with 'no recorded output' (exit 1).
    """
    from compliance_planner.cli import EXIT_OK
    source = DATA / 'nan_message.mcap'
    code, plain = _replay_json(capsys, source)
    assert code == EXIT_OK and plain['compared'] > 0
    params = tmp_path / 'any_node.yaml'
    params.write_text(PARAMS.read_text().replace('\ncompliance_planner:\n', '\n/**:\n'))
    bag = source
    if recorder:
        ns, _, name = recorder.rpartition('/')
        bag = tmp_path / 'own.mcap'
        _rewrite(source, bag, metadata={'node': recorder}, label=recorder.lstrip('/'),
                 topic=lambda t: ns + t.replace('/compliance_planner/', f'/{name}/'))
    code, got = _replay_json(capsys, bag, '--node-name', node_name, params=params)
    assert code == EXIT_OK, got['mismatches'][:3]
    assert not got['skipped'] and not got['mismatches']
    assert got['compared'] == plain['compared']
    assert got['max_deviation'] <= TOLERANCE
    recorded = (recorder or '/compliance_planner').lstrip('/')
    assert any(n.startswith(f'read /{recorded}/achieved_stiffness as '
                            f'/{node_name}/achieved_stiffness') for n in got['notes'])


def test_a_node_name_with_a_leading_slash_is_read_as_without_it(tmp_path, capsys):
    """
    ``--node-name /left_hand/compliance_planner``, the full name as ROS writes it.

    The golden's private topics are read as that node's and compared (docs/bags.md), as with
    ``left_hand/compliance_planner``. Before, the note said they were read so, and then they
    were skipped as 'not an input of the planner': fewer messages compared, exit 0.
    """
    from compliance_planner.cli import EXIT_OK
    source = DATA / 'nan_message.mcap'
    code, plain = _replay_json(capsys, source)
    assert code == EXIT_OK and plain['compared'] > 0
    params = tmp_path / 'any_node.yaml'
    params.write_text(PARAMS.read_text().replace('\ncompliance_planner:\n', '\n/**:\n'))
    for name in ('/left_hand/compliance_planner', '/hand_b/'):
        code, got = _replay_json(capsys, source, '--node-name', name, params=params)
        assert code == EXIT_OK, got['mismatches'][:3]
        assert not got['skipped'], got['skipped']
        assert got['compared'] == plain['compared']
        ours = name.strip('/')
        assert any(n.startswith('read /compliance_planner/achieved_stiffness as '
                                f'/{ours}/achieved_stiffness') for n in got['notes'])


def test_a_live_replay_drives_the_node_named_without_the_leading_slash(monkeypatch, capsys):
    """``--live --node-name /left_hand/compliance_planner`` drives the node as named so."""
    pytest.importorskip('rclpy')
    import compliance_planner.replay_live as replay_live
    from compliance_planner.cli import EXIT_BAD_INPUT, main
    seen = []

    def fake(source, out, *, node_name, **kwargs):
        seen.append(node_name)
        raise replay_live.LiveReplayError('stopped by the test')

    monkeypatch.setattr(replay_live, 'replay_live', fake)
    code = main(['replay', str(DATA / 'nan_message.mcap'), '--live',
                 '--node-name', '/left_hand/compliance_planner'])
    assert code == EXIT_BAD_INPUT and 'stopped by the test' in capsys.readouterr().err
    assert seen == ['left_hand/compliance_planner']


def test_an_empty_node_name_is_refused(capsys):
    """``--node-name /`` names no node: an argument error, not a replay of the node ``/``."""
    from compliance_planner.cli import main
    with pytest.raises(SystemExit) as info:
        main(['replay', str(DATA / 'nan_message.mcap'), '--node-name', '/'])
    assert info.value.code == 2
    assert 'argument --node-name: expected a node name' in capsys.readouterr().err


def test_a_recording_replayed_under_its_own_nodes_name_compares_its_private_topics(
        tmp_path, capsys):
    """
    /right_hand/compliance_planner's own recording, ``--node-name right_hand/compliance_planner``.

    Its private topics are already the replay node's (/right_hand/compliance_planner/...):
    read as they are (docs/bags.md) and compared, as with the default name. Before, the
    namespace was stripped from them too (/compliance_planner/achieved_stiffness), which were
    then skipped as 'not an input of the planner': 62 messages fewer compared, exit 0.
    """
    from compliance_planner.cli import EXIT_OK
    source = DATA / 'nan_message.mcap'
    code, plain = _replay_json(capsys, source)
    assert code == EXIT_OK and plain['compared'] > 0
    own = _spaced_recording(source, tmp_path / 'own.mcap', '/right_hand')
    params = tmp_path / 'any_node.yaml'
    params.write_text(PARAMS.read_text().replace('\ncompliance_planner:\n', '\n/**:\n'))
    for name in ('right_hand/compliance_planner', '/right_hand/compliance_planner'):
        code, got = _replay_json(capsys, own, '--node-name', name, params=params)
        assert code == EXIT_OK, got['mismatches'][:3]
        assert not got['skipped'] and not got['mismatches'], got['skipped']
        assert got['compared'] == plain['compared']
        assert got['max_deviation'] <= TOLERANCE
        assert '/right_hand/compliance_planner/achieved_stiffness' in got['deviation_by_topic']
        assert not any('achieved_stiffness' in n for n in got['notes']), got['notes']
