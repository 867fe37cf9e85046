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

"""bench/soak.py's verdict: the drift figures and checks that make its exit status (no timing)."""

import importlib.util
from pathlib import Path
import sys

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope='module')
def soak():
    """Return bench/soak.py as a module (bench/ on the path, as when it runs as a script)."""
    sys.path.insert(0, str(ROOT / 'bench'))
    spec = importlib.util.spec_from_file_location('soak', ROOT / 'bench' / 'soak.py')
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(ROOT / 'bench'))
    return module


def latency(p50_start, p99_start, p50_end, p99_end):
    """Return a latency_input_to_output entry with these percentiles (us)."""
    return {'start': {'p50_us': p50_start, 'p99_us': p99_start},
            'end': {'p50_us': p50_end, 'p99_us': p99_end}}


def result(samples, lat, alive=True, unsafe=()):
    """Return the parts of a soak result that the verdict reads, drift computed."""
    return {'node_alive_at_end': alive, 'unsafe_outputs': list(unsafe),
            'drift': None, 'samples': samples, 'lat': lat}


def judged(soak, samples, lat, limits=(2.0, 2.0), warmup=10.0, **kw):
    """Return the verdict of a run with these memory samples and latencies."""
    r = result(samples, lat, **kw)
    r['drift'] = soak.drift(samples, warmup, lat)
    return r['drift'], soak.verdict(r, *limits)


def test_memory_growth_is_the_fitted_line_over_the_run(soak):
    """A straight RSS ramp gives its own growth; samples in the warm-up do not count."""
    # 100,000 KiB at t = 10 s, growing 50 KiB per 5 s sample for 600 s: 6,000 KiB, 6 %
    samples = [(0.0, 50_000)] + [(10.0 + 5.0 * k, 100_000 + 50 * k) for k in range(121)]
    d, v = judged(soak, samples, latency(100, 200, 100, 200))
    assert d['memory_growth_pct'] == pytest.approx(6.0, abs=1e-3)
    assert d['memory_slope_kib_per_min'] == pytest.approx(600.0, abs=0.01)
    assert not v['passed']
    assert v['failed'] == ['memory grew 6 % over the run (limit 2 %)']


def test_one_memory_spike_does_not_decide(soak):
    """A flat RSS with one sample 10 % up (a last sample, say) stays under the limit."""
    samples = [(10.0 + 5.0 * k, 100_000) for k in range(120)] + [(610.0, 110_000)]
    d, v = judged(soak, samples, latency(100, 200, 100, 200))
    assert 0.0 < d['memory_growth_pct'] < 2.0
    assert v['passed'], v


@pytest.mark.parametrize('lat, failing', [
    (latency(100, 200, 100, 200), []),
    (latency(100, 200, 190, 390), []),
    (latency(100, 200, 250, 200), ['p50']),
    (latency(100, 200, 100, 500), ['p99']),
    (latency(100, 200, None, None), ['p50', 'p99']),
])
def test_latency_drift_is_end_over_start(soak, lat, failing):
    """The end window's p50 and p99 over the start window's, each against the limit."""
    flat = [(10.0 + 5.0 * k, 100_000) for k in range(10)]
    d, v = judged(soak, flat, lat)
    assert [q for q in ('p50', 'p99') if any(f'latency {q}' in f for f in v['failed'])] == failing
    if lat['end']['p99_us'] is not None:
        assert d['latency_p99_end_over_start'] == pytest.approx(
            lat['end']['p99_us'] / lat['start']['p99_us'], abs=1e-3)


def test_safety_fails_even_without_drift_checks(soak):
    """A dead node or an unsafe output fails; a flood (no limits) skips only the drift checks."""
    growing = [(10.0 + k, 100_000 * (1 + k)) for k in range(5)]
    bad_latency = latency(100, 200, 1000, 2000)
    _, v = judged(soak, growing, bad_latency, limits=(None, None))
    assert v['passed'], v
    _, v = judged(soak, growing, bad_latency, limits=(None, None), alive=False,
                  unsafe=['fingers/thumb/stiffness: not finite'])
    assert v['failed'] == ['the node was not running at the end',
                           '1 unsafe outputs (first: fingers/thumb/stiffness: not finite)']
