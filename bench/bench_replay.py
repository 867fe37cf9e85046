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
Offline replay speed of the 60 s, 1 kHz ``long_run`` scenario; goal >= 20x real time.

Writes bench/results/replay.json. The replay loop is timed (model loading, reading and
writing excluded), and inside it the time spent in ``PlannerCore.step`` (planning, rate
limits, guard), to separate the replay's own cost (callbacks, message building) from the
planning code's; reading and writing the bags alone is timed separately, as the replay does
it (inputs decoded by the fast CDR decoder, ``bag_io.read_messages(fast=True)``; outputs
encoded by ``compliance_planner.cdr`` where it applies).

Run: .venv/bin/python bench/bench_replay.py [--seconds 60]
"""

import argparse
import io
import json
from pathlib import Path
import platform
import sys
import time

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import compliance_planner.bag_io as bag_io  # noqa: E402
import compliance_planner.replay as replay  # noqa: E402
import compliance_planner.scenarios as scenarios  # noqa: E402

PARAMS = ROOT / 'config' / 'allegro_right.yaml'
GOAL = 20.0


def main() -> int:
    """Run the benchmark and write the results."""
    parser = argparse.ArgumentParser()
    parser.add_argument('--seconds', type=float, default=60.0)
    args = parser.parse_args()
    scenario = scenarios.build_scenario('long_run', PARAMS,
                                        duration_ms=int(args.seconds * 1000))
    bag = io.BytesIO()
    scenarios.write_scenario(scenario, bag)
    data = bag.getvalue()
    t0 = time.perf_counter()
    node = replay.OfflineNode(PARAMS)
    core_step = node.core.step
    in_step = [0.0, 0]

    def timed_step(*args, **kwargs):  # time spent in PlannerCore.step (planning included)
        t = time.perf_counter()
        try:
            return core_step(*args, **kwargs)
        finally:
            in_step[0] += time.perf_counter() - t
            in_step[1] += 1

    node.core.step = timed_step
    summary, out = replay.replay_bytes(data, params_file=PARAMS, node=node)
    total = time.perf_counter() - t0
    # the read + dispatch + write path alone: no planning
    t1 = time.perf_counter()
    inputs = list(bag_io.read_messages(io.BytesIO(data), fast=True))
    sink = io.BytesIO()
    with bag_io.BagRecorder(sink) as rec:
        for m in inputs:
            rec.write(m.topic, m.data, m.log_time)
    io_only = time.perf_counter() - t1
    result = {
        'scenario': 'long_run', 'recorded_s': summary.bag_duration_s,
        'joint_state_rate_hz': scenarios.JOINT_RATE_HZ,
        'contact_rate_hz': 1000 // scenarios.CONTACT_PERIOD_MS,
        'messages_in': summary.messages_in, 'messages_out': summary.messages_out,
        'plans': summary.plans, 'bag_bytes': len(data), 'out_bytes': len(out),
        'replay_loop_s': summary.wall_time_s, 'speed_x_real_time': summary.speed,
        'total_s_with_read_write_and_setup': total,
        'speed_x_real_time_total': summary.bag_duration_s / total,
        'read_and_write_only_s': io_only,
        'infeasible': summary.infeasible,
        'core_steps': in_step[1],
        'core_step_s': in_step[0],
        'core_step_share_of_loop': in_step[0] / summary.wall_time_s,
        'replay_overhead_s': summary.wall_time_s - in_step[0],
        'loop_per_plan_ms': 1e3 * summary.wall_time_s / max(summary.plans, 1),
        'core_step_per_plan_ms': 1e3 * in_step[0] / max(summary.plans, 1),
        'replans_on_joint_states': summary.plans > 1000 // scenarios.CONTACT_PERIOD_MS
        * summary.bag_duration_s * 1.5,
        'goal_x_real_time': GOAL, 'goal_met': summary.speed >= GOAL,
        'python': platform.python_version(), 'machine': platform.machine(),
    }
    path = ROOT / 'bench' / 'results' / 'replay.json'
    path.write_text(json.dumps(result, indent=2) + '\n')
    print(json.dumps(result, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
