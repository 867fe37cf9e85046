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
Plan latency, side by side with the baselines on the same problems (not a CI test).

For 3, 4, 5 and 10 spatial point contacts (random poses, a reachable target K_o = B x with
x >= 0) this times, in one run and interleaved:

- ``plan``: :func:`compliance_planner.planning.plan_grasp` from the grasp (B, classification,
  rank, solve, result); ``plan+fingertips`` also reads the per-contact 3x3 fingertip
  stiffnesses, which the result builds on first access;
- ``linprog``: ``scipy.optimize.linprog(method='highs')`` on the feasibility LP
  ``B k = b, k >= 0`` of the same B (B already built);
- ``lstsq``: one ``numpy.linalg.lstsq`` of the same B (B already built);
- ``naive_eq5``: ``scipy.optimize.least_squares`` over the diagonal K_f >= 0 with the residual
  ``elements(G^T diag(k) G) - b`` (eq. 5 evaluated directly).

Medians over many repetitions; results and the goals go to bench/results/plan.json.
Run: ``.venv/bin/python bench/bench_plan.py``.
"""

import argparse
import json
import os
from pathlib import Path
import platform
import sys
import time

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from compliance_planner.grasp import Contact, Grasp, grasp_map  # noqa: E402
from compliance_planner.planning import analyze_grasp, plan_grasp  # noqa: E402
from compliance_planner.spatial import (  # noqa: E402
    elements_to_symmetric, Pose, rotation_exp, upper_triangle_indices,
)
import numpy as np  # noqa: E402
from provenance import code_version  # noqa: E402  (bench/)
import scipy  # noqa: E402
from scipy.optimize import least_squares, linprog  # noqa: E402

FINGERS = (3, 4, 5, 10)
GOAL_FINGERS = 5
GOAL_VS_LINPROG = 25.0  # plan at least this many times faster than linprog
GOAL_VS_LSTSQ = 3.0  # plan at most this many lstsq


def random_grasp(rng, n):
    """Return n random point contacts with friction about a random compliance frame."""
    contacts = tuple(Contact(f'f{i}', Pose(rng.normal(size=3) * 0.05,
                                           rotation_exp(rng.normal(size=3))))
                     for i in range(n))
    return Grasp('spatial', Pose(rng.normal(size=3) * 0.01, rotation_exp(rng.normal(size=3))),
                 contacts)


def median_us(fn, repeat):
    """Return the median wall time of fn() in microseconds."""
    fn()
    times = np.empty(repeat)
    for i in range(repeat):
        t0 = time.perf_counter()
        fn()
        times[i] = time.perf_counter() - t0
    return float(np.median(times) * 1e6)


def case(rng, n, repeat):
    """Time every method on one grasp of n fingers; return the medians and checks."""
    grasp = random_grasp(rng, n)
    B = analyze_grasp(grasp).B
    x = rng.uniform(100.0, 1000.0, B.shape[1])
    b = B @ x
    K = elements_to_symmetric(b, 6)
    G = grasp_map(grasp)
    rows, cols = upper_triangle_indices(6)
    n_k = B.shape[1]

    def plan():
        return plan_grasp(grasp, K)

    def plan_fingertips():
        return dict(plan_grasp(grasp, K).fingertip_stiffness)

    def lp():
        return linprog(np.zeros(n_k), A_eq=B, b_eq=b, bounds=(0, None), method='highs')

    def lstsq():
        return np.linalg.lstsq(B, b, rcond=None)

    def naive():
        def residual(k):
            return ((G.T * k) @ G)[rows, cols] - b
        return least_squares(residual, np.full(n_k, 500.0), bounds=(0.0, np.inf))

    result = plan()
    checks = {'plan_feasible': bool(result.feasible),
              'plan_rel_error': float(np.abs(result.achieved_stiffness - K).max()
                                      / np.abs(K).max()),
              'linprog_status': int(lp().status),
              'naive_rel_error': float(np.abs(naive().fun).max() / np.abs(b).max())}
    slow = max(repeat // 10, 20)
    medians = {}
    # interleave the methods in rounds so that load changes hit all of them alike
    samples = {k: [] for k in ('plan', 'plan+fingertips', 'linprog', 'lstsq', 'naive_eq5')}
    for _ in range(5):
        samples['plan'].append(median_us(plan, repeat // 5))
        samples['plan+fingertips'].append(median_us(plan_fingertips, repeat // 5))
        samples['lstsq'].append(median_us(lstsq, repeat // 5))
        samples['linprog'].append(median_us(lp, slow // 5))
        samples['naive_eq5'].append(median_us(naive, slow // 5))
    medians = {k: float(np.median(v)) for k, v in samples.items()}
    return {'fingers': n, 'springs': n_k, 'median_us': medians, 'checks': checks,
            'ratios': {'linprog_over_plan': medians['linprog'] / medians['plan'],
                       'plan_over_lstsq': medians['plan'] / medians['lstsq'],
                       'naive_eq5_over_plan': medians['naive_eq5'] / medians['plan']}}


def main(argv=None) -> int:
    """Run the benchmark, print a table and write bench/results/plan.json."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--output', type=Path, default=ROOT / 'bench' / 'results' / 'plan.json',
                        help='where to write the results (default: %(default)s)')
    args = parser.parse_args(argv)
    rng = np.random.default_rng(20261213)
    repeat = int(os.environ.get('BENCH_REPEAT', '2000'))
    cases = [case(rng, n, repeat) for n in FINGERS]
    print(f'{"fingers":>7} {"plan us":>9} {"+tips us":>9} {"lstsq us":>9} {"linprog us":>11} '
          f'{"naive us":>9} {"linprog/plan":>13} {"plan/lstsq":>11}')
    for c in cases:
        m, r = c['median_us'], c['ratios']
        print(f'{c["fingers"]:>7} {m["plan"]:9.1f} {m["plan+fingertips"]:9.1f} '
              f'{m["lstsq"]:9.1f} {m["linprog"]:11.1f} {m["naive_eq5"]:9.1f} '
              f'{r["linprog_over_plan"]:13.1f} {r["plan_over_lstsq"]:11.2f}')
    five = next(c for c in cases if c['fingers'] == GOAL_FINGERS)
    goals = {
        f'{GOAL_FINGERS}_fingers_linprog_over_plan_at_least': GOAL_VS_LINPROG,
        f'{GOAL_FINGERS}_fingers_plan_over_lstsq_at_most': GOAL_VS_LSTSQ,
        'linprog_goal_met': five['ratios']['linprog_over_plan'] >= GOAL_VS_LINPROG,
        'lstsq_goal_met': five['ratios']['plan_over_lstsq'] <= GOAL_VS_LSTSQ,
    }
    print('goals:', goals)
    out = {
        'machine': {'platform': platform.platform(), 'processor': platform.processor(),
                    'python': platform.python_version(), 'numpy': np.__version__,
                    'scipy': scipy.__version__, 'cpus': os.cpu_count(),
                    'load_average': list(os.getloadavg())},
        'method': 'median of 5 interleaved rounds, each the median of its repetitions',
        'repeat': repeat, 'cases': cases, 'goals': goals, 'code': code_version(),
    }
    path = args.output
    path.write_text(json.dumps(out, indent=2) + '\n')
    print(f'wrote {path}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
