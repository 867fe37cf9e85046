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

The replay loop is timed (model loading, reading and writing excluded: the goal's metric,
``speed_x_real_time``), and inside it the time spent in ``PlannerCore.step`` (planning, rate
limits, guard), in the damping (``DampingOutputs.compute_step``) and in building a step's
messages (``StepMessages.serialized``: the CDR bytes of the Float64MultiArray topics), to
separate the replay's own cost (callbacks, message building) from the planning code's. The
whole replay is timed too, phase by phase: setup (parameters, model), reading IN (inputs
decoded by the fast CDR decoder, ``bag_io.read_messages(fast=True)``), the loop, writing OUT
(``replay.write_out``: merged in log-time order, encoded by ``compliance_planner.cdr``,
written by ``bag_io``'s MCAP writer). Reading and writing the inputs alone is timed
separately (``read_and_write_only_s``), as the replay does it. The floor of the loop
(``joint_states_only_loop_s``): a node fed only the scenario's joint states, which plans
nothing; what is left of the goal's time after it, per published step, is
``step_budget_for_goal_us``, against ``loop_per_step_us``.

The default run writes bench/results/replay.json; a shorter one (``--seconds``) only prints
its results unless ``--output`` is given.

Run: .venv/bin/python bench/bench_replay.py [--seconds 60] [--output PATH]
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
from provenance import code_version  # noqa: E402  (bench/)

PARAMS = ROOT / 'config' / 'allegro_right.yaml'
GOAL = 20.0
DEFAULT_SECONDS = 60.0
RESULTS = ROOT / 'bench' / 'results' / 'replay.json'


def _timed(fn, acc: list):
    """Return ``fn`` wrapped to add its run time to ``acc[0]`` and its calls to ``acc[1]``."""
    def timed(*args, **kwargs):
        t = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            acc[0] += time.perf_counter() - t
            acc[1] += 1
    return timed


def main() -> int:
    """Run the benchmark, print the results and write them (default run or ``--output``)."""
    parser = argparse.ArgumentParser()
    parser.add_argument('--seconds', type=float, default=DEFAULT_SECONDS)
    parser.add_argument('--output', type=Path, default=None,
                        help='write the results here (default: bench/results/replay.json '
                             'for the default duration, nothing otherwise)')
    args = parser.parse_args()
    output = args.output
    if output is None and args.seconds == DEFAULT_SECONDS:
        output = RESULTS
    scenario = scenarios.build_scenario('long_run', PARAMS,
                                        duration_ms=int(args.seconds * 1000))
    bag = io.BytesIO()
    scenarios.write_scenario(scenario, bag)
    data = bag.getvalue()
    t0 = time.perf_counter()
    node = replay.OfflineNode(PARAMS)
    setup = time.perf_counter() - t0
    in_step = [0.0, 0]  # time spent in PlannerCore.step (planning included)
    in_damping = [0.0, 0]  # DampingOutputs.compute_step
    in_messages = [0.0, 0]  # StepMessages.serialized
    node.core.step = _timed(node.core.step, in_step)
    node.damping.compute_step = _timed(node.damping.compute_step, in_damping)
    node._messages.serialized = _timed(node._messages.serialized, in_messages)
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
    # the floor of the loop: the same node fed the joint states alone (decoded, checked and
    # kept, the timers run; no plan is ever due): what the loop costs before any step
    joint_states = [m for m in inputs if m.topic == '/joint_states']
    floor_node = replay.OfflineNode(PARAMS)
    t2 = time.perf_counter()
    floor_node.run(joint_states)
    floor = time.perf_counter() - t2
    steps = len(node.steps)
    loop = summary.wall_time_s
    result = {
        'scenario': 'long_run', 'recorded_s': summary.bag_duration_s,
        'joint_state_rate_hz': scenarios.JOINT_RATE_HZ,
        'contact_rate_hz': 1000 // scenarios.CONTACT_PERIOD_MS,
        'messages_in': summary.messages_in, 'messages_out': summary.messages_out,
        'plans': summary.plans, 'bag_bytes': len(data), 'out_bytes': len(out),
        'replay_loop_s': loop, 'speed_x_real_time': summary.speed,
        'total_s_with_read_write_and_setup': total,
        'speed_x_real_time_total': summary.bag_duration_s / total,
        'read_and_write_only_s': io_only,
        'infeasible': summary.infeasible,
        'core_steps': in_step[1],
        'core_step_s': in_step[0],
        'core_step_share_of_loop': in_step[0] / loop,
        'replay_overhead_s': loop - in_step[0],
        'loop_per_plan_ms': 1e3 * loop / max(summary.plans, 1),
        'steps': steps,
        'loop_per_step_us': 1e6 * loop / max(steps, 1),
        'joint_states_only_loop_s': floor,
        # what each published step (plan or rate-limited step: core, damping, messages,
        # diagnostics) may cost for the goal, once the joint states are taken in
        'step_budget_for_goal_us': 1e6 * (summary.bag_duration_s / GOAL - floor)
        / max(steps, 1),
        'core_step_per_plan_ms': 1e3 * in_step[0] / max(summary.plans, 1),
        'replans_on_joint_states': summary.plans > 1000 // scenarios.CONTACT_PERIOD_MS
        * summary.bag_duration_s * 1.5,
        'goal_x_real_time': GOAL, 'goal_met': summary.speed >= GOAL,
        # the whole replay, phase by phase (total = setup + read + loop + write + the rest)
        'setup_s': setup,
        'read_s': summary.read_time_s,
        'write_s': summary.write_time_s,
        'damping_s': in_damping[0],
        'message_building_s': in_messages[0],
        'loop_other_s': loop - in_step[0] - in_damping[0] - in_messages[0],
        'python': platform.python_version(), 'machine': platform.machine(),
        'code': code_version(),
    }
    text = json.dumps(result, indent=2) + '\n'
    if output is not None:
        output.write_text(text)
    print(text, end='')
    return 0


if __name__ == '__main__':
    sys.exit(main())
