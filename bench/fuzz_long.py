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
The long fuzz run: the core's properties for >= 1e5 examples, results in bench/results/fuzz.json.

The properties of test/test_fuzz_core.py (and test_fuzz_node_logic.py) run in chunks with their
own seeds; every chunk's record goes to the JSON file.

Usage (not part of ``make test``; about 15 ms per planning example on this machine)::

    .venv/bin/python bench/fuzz_long.py --examples 100000 [--node-examples 5000] \
        [--chunk 5000] [--out bench/results/fuzz.json]

A chunk that fails stops at its first failing example (hypothesis shrinks it); the failure
and the shrunk example are recorded and the next chunk goes on. Examples that only hit a
known bug (``KNOWN_BUGS`` in test_fuzz_core.py, each pinned by a strict xfail test) are
counted as ``known:<bug>``, not as failures.
"""

import argparse
from collections import Counter
import json
import os
from pathlib import Path
import platform
import sys
import time

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / 'test'))

from hypothesis import given, HealthCheck, seed, settings, strategies as st  # noqa: E402
import numpy as np  # noqa: E402
from provenance import code_version  # noqa: E402  (bench/)
import test_fuzz_core as core_fuzz  # noqa: E402


def _run_chunk(prop, strategy, n: int, chunk_seed: int, counts: Counter) -> dict:
    """
    Run one chunk; return its record.

    A failing chunk records its shrunk example (``example``: the repr of the last input that
    failed, which is the one hypothesis shrank to unless the failure is flaky): the seed alone
    does not bring it back (a chunk that failed in a long run passed when run again from its
    seed in a new process).
    """
    ran = [0]
    failing = [None]

    @seed(chunk_seed)
    @settings(max_examples=n, deadline=None, database=None, derandomize=False,
              suppress_health_check=list(HealthCheck), print_blob=True)
    @given(strategy)
    def run(case):
        ran[0] += 1
        try:
            outcome = prop(case)
        except Exception:  # noqa: B902 - noted, then hypothesis shrinks it
            with np.printoptions(precision=17, threshold=10_000):
                failing[0] = repr(case)[:20_000]
            raise
        counts[outcome] += 1

    start = time.monotonic()
    failure = None
    try:
        run()
    except Exception as exc:  # noqa: B902 - a failing chunk is recorded, the run goes on
        failure = f'{type(exc).__name__}: {exc}'[:4000]
    seconds = round(time.monotonic() - start, 1)
    record = {'seed': chunk_seed, 'examples': ran[0], 'seconds': seconds, 'failure': failure}
    if failure is not None:
        record['example'] = failing[0]
    return record


def _node_prop():
    import test_fuzz_node_logic as node_fuzz
    base = node_fuzz._baseline()

    def prop(args):
        actions, example_seed, start_valid = args
        core = base.core()
        rng = np.random.default_rng(example_seed)
        now = 100.0
        if start_valid:
            base.feed_valid(core, now)
        k_max = max(base.template.config.spring_max, base.template.config.free_space_stiffness)
        kj_max = max(base.k_joint_max, base.template.config.free_space_joint_stiffness)
        published = 0
        for action in actions:
            now, rejected = node_fuzz.apply_action(core, base, action, now, rng)
            if rejected is not None:
                node_fuzz.check_diagnostics(core, now, rejected)
            out = core.step(now, always=action[0] == 'step' and bool(action[1]))
            node_fuzz.check_output(out, k_max=k_max, kj_max=kj_max)
            published += out is not None
        return 'published' if published else 'nothing_published'

    strategy = st.tuples(st.lists(node_fuzz._action, min_size=1, max_size=40),
                         st.integers(0, 2 ** 32 - 1), st.booleans())
    return prop, strategy


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--examples', type=int, default=100_000)
    parser.add_argument('--node-examples', type=int, default=0)
    parser.add_argument('--chunk', type=int, default=5000)
    parser.add_argument('--seed', type=int, default=20261213)
    parser.add_argument('--out', default=str(ROOT / 'bench' / 'results' / 'fuzz.json'))
    args = parser.parse_args(argv)
    suites = [('plan_grasp properties (test_fuzz_core.check_plan_case)', core_fuzz.check_plan_case,
               core_fuzz.plan_cases(), args.examples)]
    if args.node_examples:
        prop, strategy = _node_prop()
        suites.append(('PlannerCore input sequences (test_fuzz_node_logic)', prop, strategy,
                       args.node_examples))
    report = {'command': 'python bench/fuzz_long.py ' + ' '.join(argv or sys.argv[1:]),
              'code': code_version(),
              'machine': f'{platform.machine()} {os.cpu_count()} CPUs, Python '
                         f'{platform.python_version()}',
              'started': time.strftime('%Y-%m-%dT%H:%M:%S%z'), 'suites': []}
    t0 = time.monotonic()
    for name, prop, strategy, total in suites:
        counts: Counter = Counter()
        chunks = []
        done, i = 0, 0
        while done < total:
            n = min(args.chunk, total - done)
            rec = _run_chunk(prop, strategy, n, args.seed + i, counts)
            chunks.append(rec)
            done += n
            i += 1
            failed = ' FAILED ' + rec['failure'][:200] if rec['failure'] else ''
            print(f'{name}: chunk {i} seed {rec["seed"]}: {rec["examples"]} examples in '
                  f'{rec["seconds"]} s{failed}', flush=True)
        examples = sum(c['examples'] for c in chunks)
        report['suites'].append({
            'name': name, 'examples': examples,
            'seconds': round(sum(c['seconds'] for c in chunks), 1),
            'failed_chunks': sum(1 for c in chunks if c['failure']),
            'outcomes': dict(sorted(counts.items())), 'chunks': chunks})
    report['seconds'] = round(time.monotonic() - t0, 1)
    report['result'] = ('pass' if not any(s['failed_chunks'] for s in report['suites'])
                        else 'fail')
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(report, indent=2) + '\n')
    print(json.dumps({k: v for k, v in report.items() if k != 'suites'}, indent=2))
    for s in report['suites']:
        print(s['name'], s['examples'], 'examples', s['seconds'], 's', s['outcomes'])
    return 0 if report['result'] == 'pass' else 1


if __name__ == '__main__':
    sys.exit(main())
