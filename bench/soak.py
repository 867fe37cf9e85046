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
Soak and stress of the node: mixed valid and invalid inputs at a fixed rate, memory and latency.

The node runs as its own process (``python -m compliance_planner.planner_node --ros-args
--params-file config/allegro_right.yaml``) with this repo's loopback DDS settings on a private
ROS_DOMAIN_ID; this process publishes at ``--rate`` Hz, cycling joint states, contacts and
(every ``--invalid-every``-th message) one injected fault from test/test_fuzz_node_logic.py,
and records

- the node's resident memory (VmRSS from /proc) every ``--sample`` s;
- latency: time from publishing a valid contacts message to receiving the next
  ``fingers/thumb/stiffness`` output (input-to-output, both clocks in this process);
- every output checked finite, symmetric and PSD (as the node tests do);
- whether the node is still running at the end.

Start and end figures are the first and last ``--window`` seconds (after ``--warmup``); a run
shorter than two windows compares its first and last thirds instead (``window_s`` in the
result).

The exit status is the verdict (``verdict`` in the result, each failed check named on stderr):
1 when the node died, sent an unsafe output, or drifted: its memory grew by more than
``--max-memory-growth`` percent over the run after the warm-up (a least-squares line through the
samples, so one sample does not decide), or its end window's p50 or p99 latency is more than
``--max-latency-ratio`` times its start window's (ratios within the run: the machine's speed
cancels). A flood is too short for drift: only the first two checks.

Usage::

    .venv/bin/python bench/soak.py --duration 600 --rate 1000     # the 10 min soak
    .venv/bin/python bench/soak.py --flood                        # 10 kHz for 10 s

Results go to bench/results/soak.json (``--out``), one entry per run name.
"""

import argparse
import json
import os
from pathlib import Path
import platform
import signal
import subprocess
import sys
import threading
import time

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / 'test'))

import conftest  # noqa: E402,F401 - sets the loopback DDS environment
from conftest import ros_env  # noqa: E402
import numpy as np  # noqa: E402
from provenance import code_version  # noqa: E402  (bench/)
import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from test_fuzz_node_logic import (  # noqa: E402
    Baseline, contact_message, desired_values, joint_message, weight_values,
)
from test_reliability_node import (  # noqa: E402
    array_msg, check_matrix_message, contacts_msg, joints_msg, OUTPUT_KINDS,
)

FAULTS = ['contacts:zero_quaternion', 'contacts:foreign_frame', 'contacts:too_few_poses',
          'contacts:inf_position', 'contacts:old_stamp', 'joint_states:nan_position',
          'joint_states:length_mismatch', 'joint_states:missing_finger',
          'joint_states:unknown_names_only', 'desired_stiffness:nan',
          'desired_stiffness:asymmetric', 'desired_stiffness:wrong_size_35',
          'desired_stiffness:huge_1e12', 'desired_stiffness:indefinite',
          'desired_stiffness_weights:negative']


def rss_kib(pid: int) -> int:
    """Return a process's resident memory, KiB."""
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1])
    return -1


def percentiles(values) -> dict:
    if not values:
        return {'n': 0}
    a = np.asarray(values) * 1e6
    return {'n': int(a.size), 'p50_us': round(float(np.percentile(a, 50)), 1),
            'p99_us': round(float(np.percentile(a, 99)), 1),
            'max_us': round(float(a.max()), 1)}


def drift(memory, warmup: float, latency: dict) -> dict:
    """
    Return the drift figures of a run: memory growth over it and the end/start latency ratios.

    :param memory: (t_s, rss_kib) samples; those before ``warmup`` are left out.
    :param warmup: the warm-up, s.
    :param latency: the result's ``latency_input_to_output`` (``start``, ``end`` percentiles).
    """
    samples = np.array([(t, m) for t, m in memory if t >= warmup and m > 0], dtype=float)
    growth = slope = None
    if samples.shape[0] >= 2 and np.ptp(samples[:, 0]) > 0:
        slope, intercept = np.polyfit(samples[:, 0], samples[:, 1], 1)
        t0, t1 = samples[0, 0], samples[-1, 0]
        start = slope * t0 + intercept
        growth = 100.0 * slope * (t1 - t0) / start
        slope *= 60.0
    out = {'memory_growth_pct': None if growth is None else round(float(growth), 3),
           'memory_slope_kib_per_min': None if slope is None else round(float(slope), 2)}
    for q in ('p50', 'p99'):
        a, b = latency['start'].get(f'{q}_us'), latency['end'].get(f'{q}_us')
        out[f'latency_{q}_end_over_start'] = round(b / a, 3) if a and b is not None else None
    return out


def verdict(result: dict, max_memory_growth: float | None,
            max_latency_ratio: float | None) -> dict:
    """
    Return the run's verdict: the checks that failed (each with its reason) and ``passed``.

    :param result: the run's result (``node_alive_at_end``, ``unsafe_outputs``, ``drift``).
    :param max_memory_growth: the memory check's limit, percent; None for no drift checks.
    :param max_latency_ratio: the latency checks' limit (end window / start window).
    """
    failed = []
    if not result['node_alive_at_end']:
        failed.append('the node was not running at the end')
    if result['unsafe_outputs']:
        failed.append(f'{len(result["unsafe_outputs"])} unsafe outputs (first: '
                      f'{result["unsafe_outputs"][0]})')
    d = result['drift']
    if max_memory_growth is not None:
        g = d['memory_growth_pct']
        if g is None:
            failed.append('memory growth: too few memory samples after the warm-up')
        elif g > max_memory_growth:
            failed.append(f'memory grew {g:.3g} % over the run (limit {max_memory_growth:g} %)')
    if max_latency_ratio is not None:
        for q in ('p50', 'p99'):
            r = d[f'latency_{q}_end_over_start']
            if r is None:
                failed.append(f'latency {q}: no latency in the start or the end window')
            elif r > max_latency_ratio:
                failed.append(f'latency {q} of the end window is {r:.3g}x that of the start '
                              f'window (limit {max_latency_ratio:g}x)')
    return {'failed': failed, 'passed': not failed,
            'limits': {'max_memory_growth_pct': max_memory_growth,
                       'max_latency_ratio': max_latency_ratio}}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--duration', type=float, default=600.0)
    parser.add_argument('--rate', type=float, default=1000.0)
    parser.add_argument('--invalid-every', type=int, default=10)
    parser.add_argument('--warmup', type=float, default=10.0)
    parser.add_argument('--window', type=float, default=60.0)
    parser.add_argument('--sample', type=float, default=5.0)
    parser.add_argument('--flood', action='store_true', help='10 kHz for 10 s')
    parser.add_argument('--max-memory-growth', type=float, default=2.0,
                        help='percent over the run after the warm-up (default 2)')
    parser.add_argument('--max-latency-ratio', type=float, default=2.0,
                        help='limit of p50 and p99 of the end window over the start window '
                             '(default 2)')
    parser.add_argument('--name', default=None)
    parser.add_argument('--out', default=str(ROOT / 'bench' / 'results' / 'soak.json'))
    args = parser.parse_args(argv)
    if args.flood:
        args.duration, args.rate = 10.0, 10_000.0
        args.warmup, args.window, args.sample = 1.0, 2.0, 1.0
    name = args.name or ('flood' if args.flood else 'soak')
    env = ros_env()
    env.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    params = ROOT / 'config' / 'allegro_right.yaml'
    node = subprocess.Popen([sys.executable, '-m', 'compliance_planner.planner_node',
                             '--ros-args', '--params-file', str(params)], env=env,
                            cwd=str(ROOT), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(env['ROS_DOMAIN_ID']))
    client = rclpy.create_node('soak_client', context=context)
    base = Baseline()
    from geometry_msgs.msg import PoseArray
    from sensor_msgs.msg import JointState
    pubs = {'contacts': client.create_publisher(PoseArray, '/contacts', 10),
            'joint_states': client.create_publisher(JointState, '/joint_states', 10),
            'desired_stiffness': client.create_publisher(Float64MultiArray,
                                                         '/desired_stiffness', 10),
            'desired_stiffness_weights': client.create_publisher(
                Float64MultiArray, '/desired_stiffness_weights', 10)}
    lock = threading.Lock()
    state = {'last_valid_send': None, 'latencies': [], 'outputs': 0, 'unsafe': []}

    def output_cb(topic, square):
        def cb(msg):
            t = time.monotonic()
            reason = check_matrix_message(topic, msg.data, square=square)
            with lock:
                state['outputs'] += 1
                if reason and len(state['unsafe']) < 20:
                    state['unsafe'].append(reason)
                if topic == 'fingers/thumb/stiffness' and state['last_valid_send'] is not None:
                    state['latencies'].append((t, t - state['last_valid_send']))
                    state['last_valid_send'] = None
        return cb

    for f in base.template.config.fingers:
        for kind in OUTPUT_KINDS:
            topic = f'fingers/{f}/{kind}'
            client.create_subscription(Float64MultiArray, f'/{topic}',
                                       output_cb(topic, kind != 'joint_stiffness_diagonal'), 10)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(client)
    spin = threading.Thread(target=executor.spin, daemon=True)
    spin.start()
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline and not all(
            p.get_subscription_count() for p in pubs.values()):
        time.sleep(0.05)
    rng = np.random.default_rng(11)
    pubs['desired_stiffness'].publish(array_msg(base.desired))
    time.sleep(0.2)
    memory = []
    period = 1.0 / args.rate
    sent = {'valid': 0, 'invalid': 0}
    start = time.monotonic()
    next_t, next_sample, i = start, start, 0
    js = joints_msg(base.joint_names, base.joint_positions, time.time_ns())
    valid_contacts = contacts_msg(base.positions, base.quaternions, base.frame, 0)
    from compliance_planner.conversions import set_stamp
    while True:
        now = time.monotonic()
        if now - start >= args.duration or node.poll() is not None:
            break
        if now >= next_sample:
            memory.append((round(now - start, 2), rss_kib(node.pid)))
            next_sample += args.sample
        if i % args.invalid_every == args.invalid_every - 1:
            fault = FAULTS[(i // args.invalid_every) % len(FAULTS)]
            topic, what = fault.split(':')
            if topic == 'contacts':
                P, Q, frame, s = contact_message(base, what, rng)
                msg = contacts_msg(P, Q, frame, s - base.stamp_ns + time.time_ns())
            elif topic == 'joint_states':
                names, pos = joint_message(base, what, rng)
                msg = JointState()
                msg.name = [str(n) for n in names]
                msg.position = [float(v) for v in pos]
            elif topic == 'desired_stiffness':
                msg = array_msg(desired_values(base, what, rng))
            else:
                msg = array_msg(weight_values(what, rng))
            pubs[topic].publish(msg)
            sent['invalid'] += 1
        elif i % 2:
            set_stamp(valid_contacts.header.stamp, time.time_ns())
            with lock:
                if state['last_valid_send'] is None:
                    state['last_valid_send'] = time.monotonic()
            pubs['contacts'].publish(valid_contacts)
            sent['valid'] += 1
        else:
            set_stamp(js.header.stamp, time.time_ns())
            pubs['joint_states'].publish(js)
            sent['valid'] += 1
        if i % 1000 == 999:  # now and then a new valid target, so that plans change
            pubs['desired_stiffness'].publish(array_msg(desired_values(base, 'valid', rng)))
        i += 1
        next_t += period
        delay = next_t - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    elapsed = time.monotonic() - start
    time.sleep(0.5)
    alive = node.poll() is None
    memory.append((round(time.monotonic() - start, 2), rss_kib(node.pid) if alive else -1))
    with lock:
        lat = list(state['latencies'])
        outputs, unsafe = state['outputs'], list(state['unsafe'])
    t_lo = start + args.warmup
    # windows that do not overlap: a run shorter than two of them compares its first and
    # last thirds
    span = max(elapsed - args.warmup, 0.0)
    window = args.window if span >= 2.0 * args.window else span / 3.0
    first = [d for t, d in lat if t_lo <= t < t_lo + window]
    last = [d for t, d in lat if t >= start + elapsed - window]
    mem_start = [m for t, m in memory if t >= args.warmup]
    executor.shutdown(timeout_sec=1.0)
    client.destroy_node()
    rclpy.try_shutdown(context=context)
    stderr = ''
    if alive:
        node.send_signal(signal.SIGINT)
        try:
            node.wait(timeout=10)
        except subprocess.TimeoutExpired:
            node.kill()
    else:
        stderr = node.stderr.read()[-2000:]
    result = {
        'command': 'python bench/soak.py ' + ' '.join(argv or sys.argv[1:]),
        'code': code_version(),
        'machine': f'{platform.machine()} {os.cpu_count()} CPUs',
        'started': time.strftime('%Y-%m-%dT%H:%M:%S%z', time.localtime(time.time() - elapsed)),
        'duration_s': round(elapsed, 1), 'rate_hz': args.rate,
        'achieved_rate_hz': round((sent['valid'] + sent['invalid']) / elapsed, 1),
        'sent': sent, 'outputs_received': outputs, 'unsafe_outputs': unsafe,
        'node_alive_at_end': alive, 'node_stderr_tail': stderr,
        'memory_kib': {'start': mem_start[0] if mem_start else None,
                       'end': memory[-1][1], 'max': max(m for _, m in memory),
                       'samples': memory},
        'latency_input_to_output': {'start': percentiles(first), 'end': percentiles(last),
                                    'all': percentiles([d for _, d in lat]),
                                    'window_s': round(window, 1)},
    }
    result['drift'] = drift(memory, args.warmup, result['latency_input_to_output'])
    judged = not args.flood
    result['verdict'] = verdict(result, args.max_memory_growth if judged else None,
                                args.max_latency_ratio if judged else None)
    out = Path(args.out)
    data = json.loads(out.read_text()) if out.exists() else {}
    data[name] = result
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(data, indent=2) + '\n')
    summary = {k: v for k, v in result.items() if k not in ('memory_kib',)}
    summary['memory_kib'] = {k: v for k, v in result['memory_kib'].items() if k != 'samples'}
    print(json.dumps(summary, indent=2))
    for reason in result['verdict']['failed']:
        print(f'soak: FAILED: {reason}', file=sys.stderr)
    return 0 if result['verdict']['passed'] else 1


if __name__ == '__main__':
    sys.exit(main())
