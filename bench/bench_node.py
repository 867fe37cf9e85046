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
Benchmark the planner node against an rclpy echo node measured in the same run.

1. Latency, ping-pong: publish one desired stiffness, wait until every finger output (3 per
   finger) has arrived; p50/p99 over ``--samples`` (2000 by default: the p99 of 300 is about
   the fourth largest sample, which moved the ratio between 1.5 and 2.9 from run to run). The same
   for an echo node (one Float64MultiArray of 36 in, the same out) and for the floor node
   below (the node's 12 finger messages and K_o, made once, for each desired stiffness: what
   the outputs' pattern costs in rclpy with no planning, ``floor_p99_ratio``). The driver
   takes every output as serialized bytes (``raw=True``, ``--driver-receive``) and notes the
   time in the callback of the last one, so that its own deserialization is not counted. Node,
   echo node and driver all spin the same executor (``--executor``; the node's default, ``events``,
   unless told otherwise), so the ratio compares the node with rclpy itself, not two
   executors.
2. Load: desired stiffness and joint states at ``--rate`` Hz for ``--seconds`` s; plans
   completed (``~/achieved_stiffness`` is the last message of each plan), dropped updates
   (desired sent minus plans; inputs keep only the latest, so an overloaded node drops) and
   the node's CPU (utime + stime from /proc, in cores). The sender keeps a fixed schedule
   (``sent_rate_hz``) but never sends two desired stiffnesses less than half a period apart
   (``send_gap_ms``): after a late wake-up it used to send a back-to-back pair, which a
   depth-1 reader coalesces into one update even when it is idle (in one run 11 pairs less
   than 0.2 ms apart beside 12 drops of the node). Without them both the node and the floor
   node still drop a few updates: stalls of the scheduler on two shared cores. Run twice:
   with nothing but ``~/achieved_stiffness`` subscribed (``load_1khz``, the goal's; the node
   computes no damping then, ``damping.compute`` ``on_demand``), and with per-joint PD controllers
   listening to every finger's ``joint_stiffness_diagonal`` and ``joint_damping_diagonal``
   (``load_1khz_per_joint_controllers``: the damping is computed as well). Beside them the
   same traffic to a floor node (``load_1khz_floor_node``, in the echo node's process): the
   planner's subscriptions and its messages per desired stiffness (13, each sent only while
   subscribed, as the planner does), as serialized bytes, without any planning: what rclpy
   and Fast DDS cost alone for that pattern.
3. The node's own callbacks per update, in one process (``callbacks_in_process``): hot (back
   to back), paced at ``--rate`` and with the caches flushed between updates, and
   ``node_cpu_estimate_cores`` = the floor node's CPU plus rate x the paced cost, to set
   beside ``load_1khz``'s measured CPU; the same around a plan that costs nothing
   (``plumbing_*``), what the goals leave for the plan.

Every process runs with DDS on loopback (``node_process.loopback_env``: LOCALHOST discovery,
its own ROS_DOMAIN_ID, the repo's Fast DDS profile). Writes ``bench/results/node.json``.
Usage: ``.venv/bin/python bench/bench_node.py [--samples 2000] [--rate 1000] [--seconds 10]``.
``--publication-mode ASYNCHRONOUS --compare none --out PATH`` repeats the README's comparison
of Fast DDS's publication modes (every process; the setup records the mode).
"""

import argparse
import copy
import json
import math
import os
from pathlib import Path
import subprocess
import sys
import threading
import time

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from provenance import code_version  # noqa: E402  (bench/)

CONFIG = ROOT / 'config' / 'allegro_right.yaml'
NODE_OVERRIDES = ['-p', 'planner.max_stiffness_rate:=0.0', '-p',
                  'planner.max_joint_stiffness_rate:=0.0', '-p', 'timeouts.input:=0.0']


def echo_main(executor: str) -> None:
    """
    Run the echo node (echo_in -> echo_out) and the floor node, spun as the node spins.

    The floor node has the planner's traffic without its work: it takes ``floor/joint_states``
    and ``floor/desired_stiffness`` as the planner does (serialized, depth 10 and 1) and for
    each desired stiffness publishes what a plan publishes with no damping consumer: the three
    finger topics of each finger of the configuration and ``floor/achieved_stiffness``, with
    the node's layouts (``outputs.FingerEncoders``: dims labelled with the joint names), as
    serialized bytes made once, each only while it has a subscriber (the planner's rule).
    """
    import compliance_planner.outputs as out
    from compliance_planner.parameters import read_parameter_file
    from compliance_planner.planner_node import make_executor, spin
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    values = read_parameter_file(CONFIG)
    rclpy.init()
    node = rclpy.create_node('echo')
    pub = node.create_publisher(Float64MultiArray, 'echo_out', 1)
    node.create_subscription(Float64MultiArray, 'echo_in', pub.publish, 1)
    outputs = []
    kit = out.rclpy_kit()
    for f in values['hand.fingers']:
        joints = tuple(values[f'hand.{f}.joints'])
        n = len(joints)
        data = out.FingerEncoders(kit, joints, serialize_message).encode(
            np.ones((3, 3)), np.ones((n, n)), np.ones(n))
        for name, message in zip(('stiffness', 'joint_stiffness', 'joint_stiffness_diagonal'),
                                 data):
            outputs.append((node.create_publisher(Float64MultiArray, f'floor/fingers/{f}/{name}',
                                                  1), message))
    achieved = out.Float64ArrayEncoder(out.achieved_message(kit), 36, serialize_message)
    outputs.append((node.create_publisher(Float64MultiArray, 'floor/achieved_stiffness', 1),
                    achieved.encode(np.ones((6, 6)))))

    def plan(_data):
        for p, data in outputs:  # as the planner: only the topics someone subscribes to
            if p.handle.get_subscription_count():
                p.publish(data)

    node.create_subscription(Float64MultiArray, 'floor/desired_stiffness', plan, 1, raw=True)
    node.create_subscription(JointState, 'floor/joint_states', lambda _d: None, 10, raw=True)
    ex = make_executor(executor)
    ex.add_node(node)
    try:
        spin(ex)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        rclpy.try_shutdown()


def node_lat_ok(ping) -> bool:
    """Return True when one ping of the node gets all its outputs."""
    return ping(1) is not None


def cpu_seconds(pid: int) -> float:
    """Return utime + stime of a process, s."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def percentiles(samples_s: list[float]) -> dict:
    a = np.asarray(samples_s) * 1e6
    return {'p50_us': float(np.percentile(a, 50)), 'p99_us': float(np.percentile(a, 99)),
            'max_us': float(a.max()), 'n': int(a.size)}


def run(args) -> dict:
    from compliance_planner.node_process import loopback_env, node_command, stop_process
    env = loopback_env(args.domain_id)
    env['PYTHONPATH'] = str(ROOT) + os.pathsep + env.get('PYTHONPATH', '')
    os.environ.update({k: env[k] for k in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID',
                                           'FASTDDS_DEFAULT_PROFILES_FILE',
                                           'FASTRTPS_DEFAULT_PROFILES_FILE')})
    overrides = NODE_OVERRIDES + ['-p', f'publish.executor:={args.executor}']
    node_proc = subprocess.Popen(node_command(CONFIG, overrides), env=env, cwd=str(ROOT))
    echo_proc = subprocess.Popen([sys.executable, __file__, '--echo', '--executor',
                                  args.executor], env=env, cwd=str(ROOT))
    try:
        return _measure(args, node_proc, echo_proc)
    finally:
        for p in (node_proc, echo_proc):
            stop_process(p, timeout=5.0)


def _traffic():
    """
    Return the benchmark's grasp, desired stiffness and input messages.

    The demo's grasp on the Allegro hand, a stiffness it realises (the demo's first phase)
    and the contacts (PoseArray) and joint states (JointState) of that grasp.
    """
    import compliance_planner.conversions as conv
    from compliance_planner.demo import PHASE_SPRINGS, realisable_stiffness, scenario_grasp
    from compliance_planner.finger_kinematics import load_hand
    from compliance_planner.parameters import core_config, read_parameter_file
    from geometry_msgs.msg import Pose, PoseArray
    from sensor_msgs.msg import JointState

    grasp = scenario_grasp(load_hand(CONFIG))
    center = core_config(_full(read_parameter_file(CONFIG))).default_center
    K0 = realisable_stiffness(grasp, PHASE_SPRINGS[0], center)
    contacts = PoseArray()
    contacts.header.frame_id = 'palm_link'
    conv.fill_poses(contacts.poses, Pose, grasp['positions'], grasp['quaternions'])
    js = JointState(name=grasp['joint_names'], position=grasp['joint_positions'])
    return grasp, K0, contacts, js


def _measure(args, node_proc, echo_proc) -> dict:
    import compliance_planner.conversions as conv
    from compliance_planner.planner_node import make_executor
    from geometry_msgs.msg import PoseArray
    import rclpy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    grasp, K0, contacts, js = _traffic()
    rclpy.init()
    node = rclpy.create_node('bench_driver')
    ex = make_executor(args.executor)
    ex.add_node(node)
    pub_js = node.create_publisher(JointState, 'joint_states', 10)
    pub_c = node.create_publisher(PoseArray, 'contacts', 1)
    pub_d = node.create_publisher(Float64MultiArray, 'desired_stiffness', 1)
    pub_e = node.create_publisher(Float64MultiArray, 'echo_in', 1)
    floor_d = node.create_publisher(Float64MultiArray, 'floor/desired_stiffness', 1)
    count = {'fingers': 0, 'echo': 0, 'achieved': 0, 'floor_fingers': 0, 'floor': 0}
    last = {}  # perf_counter time of the latest message, per key
    raw = args.driver_receive == 'raw'

    def bump(key):
        def cb(_msg):
            count[key] += 1
            last[key] = time.perf_counter()
        return cb

    subs = []  # the finger outputs of the node and of the floor node, for their latency
    for prefix, key in (('', 'fingers'), ('floor/', 'floor_fingers')):
        for f in grasp['fingers']:
            for n in ('stiffness', 'joint_stiffness', 'joint_stiffness_diagonal'):
                subs.append(node.create_subscription(
                    Float64MultiArray, f'{prefix}fingers/{f}/{n}', bump(key), 10, raw=raw))
    node.create_subscription(Float64MultiArray, 'echo_out', bump('echo'), 10, raw=raw)
    # K_o of both, subscribed from the start: 13 messages per ping from the node and the floor
    node.create_subscription(Float64MultiArray, 'compliance_planner/achieved_stiffness',
                             bump('achieved'), 100, raw=raw)
    node.create_subscription(Float64MultiArray, 'floor/achieved_stiffness', bump('floor'), 100,
                             raw=raw)

    def spin_until(cond, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.001)
            if cond():
                return True
        return False

    assert spin_until(lambda: pub_d.get_subscription_count() and pub_e.get_subscription_count()
                      and pub_c.get_subscription_count() and floor_d.get_subscription_count(),
                      30.0), 'nodes did not come up'
    pub_js.publish(js)
    spin_until(lambda: False, 0.3)
    pub_c.publish(contacts)
    spin_until(lambda: False, 0.3)
    n_out = 3 * len(grasp['fingers'])
    desired = Float64MultiArray()

    def pinger(pub, key, n_out, message):
        def ping(i):  # one input; the time when the last of its n_out outputs arrived
            msg = message(i)
            start = count[key]
            t0 = time.perf_counter()
            pub.publish(msg)
            ok = spin_until(lambda: count[key] - start >= n_out, 2.0)
            return last[key] - t0 if ok else None
        return ping

    def varied(i):  # a new desired stiffness each ping
        desired.data = conv.to_double_array(K0 * (1.0 + 1e-4 * (i % 100)))
        return desired

    echo_msg = Float64MultiArray()
    echo_msg.data = conv.to_double_array(K0)
    ping_node = pinger(pub_d, 'fingers', n_out, varied)
    ping_floor = pinger(floor_d, 'floor_fingers', n_out, varied)
    ping_echo = pinger(pub_e, 'echo', 1, lambda _i: echo_msg)

    for _ in range(20):  # warm-up; repeat the grasp until the node has it (volatile QoS can
        # drop a message sent right after discovery)
        if count['fingers'] == 0:
            pub_js.publish(js)
            pub_c.publish(contacts)
            spin_until(lambda: False, 0.2)
        ping_node(0)
        ping_floor(0)
        ping_echo(0)
    if not node_lat_ok(ping_node):
        raise RuntimeError(f'the node does not answer: {count}')
    if not node_lat_ok(ping_floor):
        raise RuntimeError(f'the floor node does not answer: {count}')
    node_lat, floor_lat, echo_lat = [], [], []
    timeouts = {'node_all_finger_outputs': 0, 'floor_node_all_finger_outputs': 0, 'echo': 0}
    for i in range(args.samples):  # interleaved, so all see the same machine load
        for fn, out, key in ((ping_node, node_lat, 'node_all_finger_outputs'),
                             (ping_floor, floor_lat, 'floor_node_all_finger_outputs'),
                             (ping_echo, echo_lat, 'echo')):
            dt = fn(i)
            if dt is not None:
                out.append(dt)
            else:  # let its late outputs arrive, so that they do not answer the next ping
                timeouts[key] += 1
                spin_until(lambda: False, 0.5)
            spin_until(lambda: False, 0.002)
    latency = {'node_all_finger_outputs': percentiles(node_lat),
               'floor_node_all_finger_outputs': percentiles(floor_lat),
               'echo': percentiles(echo_lat), 'timeouts': timeouts}
    echo_p99 = latency['echo']['p99_us']
    latency['p99_ratio'] = latency['node_all_finger_outputs']['p99_us'] / echo_p99
    # the same 12 finger messages without any planning: what the outputs' pattern costs
    latency['floor_p99_ratio'] = latency['floor_node_all_finger_outputs']['p99_us'] / echo_p99

    # load: desired + joint states at args.rate for args.seconds, paced in a thread
    for s in subs:
        node.destroy_subscription(s)
    spin_until(lambda: False, 0.3)

    def load_run(target=(pub_d, pub_js, 'achieved', node_proc.pid)):
        to_desired, to_joints, key, pid = target
        sent = {'desired': 0}
        stop = threading.Event()

        gaps = []

        def pace():
            # on a fixed schedule, but never two desired stiffnesses less than half a period
            # apart: after a late wake-up (this thread shares the GIL with the spinning one)
            # it catches up at up to twice the rate instead of sending a back-to-back pair,
            # which any depth-1 reader coalesces into one update, the floor node's too
            period = 1.0 / args.rate
            t_sched = time.perf_counter()
            t_prev = None
            i = 0
            while not stop.is_set():
                desired.data = conv.to_double_array(K0 * (1.0 + 1e-4 * (i % 100)))
                to_desired.publish(desired)
                t_sent = time.perf_counter()
                if t_prev is not None:
                    gaps.append(t_sent - t_prev)
                t_prev = t_sent
                to_joints.publish(js)
                sent['desired'] += 1
                i += 1
                t_sched += period
                delay = max(t_sched, t_sent + 0.5 * period) - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)

        plans0 = count[key]
        cpu0, wall0 = cpu_seconds(pid), time.perf_counter()
        th = threading.Thread(target=pace, daemon=True)
        th.start()
        spin_until(lambda: False, args.seconds)
        stop.set()
        th.join()
        cpu1, wall1 = cpu_seconds(pid), time.perf_counter()
        spin_until(lambda: False, 0.5)  # drain
        plans = count[key] - plans0
        return {'rate_hz': args.rate, 'seconds': round(wall1 - wall0, 3),
                'desired_sent': sent['desired'], 'joint_states_sent': sent['desired'],
                'plans_published': plans, 'dropped_updates': max(0, sent['desired'] - plans),
                'node_cpu_cores': (cpu1 - cpu0) / (wall1 - wall0),
                'sent_rate_hz': sent['desired'] / (wall1 - wall0),
                'send_gap_ms': None if not gaps else {
                    'min': float(np.min(gaps)) * 1e3, 'p50': float(np.percentile(gaps, 50)) * 1e3,
                    'p99': float(np.percentile(gaps, 99)) * 1e3, 'max': float(np.max(gaps)) * 1e3}}

    load = load_run()
    # the same traffic to the floor node (rclpy and Fast DDS alone, in the echo process)
    floor_js = node.create_publisher(JointState, 'floor/joint_states', 10)
    assert spin_until(lambda: (floor_d.get_subscription_count()
                               and floor_js.get_subscription_count()), 10.0)
    spin_until(lambda: False, 0.3)
    floor = load_run((floor_d, floor_js, 'floor', echo_proc.pid))
    # again with per-joint PD controllers listening: joint_stiffness_diagonal and
    # joint_damping_diagonal of every finger (the node then computes the damping too)
    pd_subs = [node.create_subscription(Float64MultiArray, f'fingers/{f}/{n}', bump('pd'), 10,
                                        raw=raw)
               for f in grasp['fingers']
               for n in ('joint_stiffness_diagonal', 'joint_damping_diagonal')]
    count['pd'] = 0
    assert spin_until(lambda: all(s.get_publisher_count() for s in pd_subs), 10.0)
    pd0 = count['pd']
    load_pd = load_run()
    load_pd['pd_messages_received'] = count['pd'] - pd0
    node.destroy_node()
    rclpy.try_shutdown()
    return {'latency': latency, 'load_1khz': load, 'load_1khz_floor_node': floor,
            'load_1khz_per_joint_controllers': load_pd}


def callbacks_in_process(args, n: int = 3000) -> dict:
    """
    Time the node's own callbacks per update (desired stiffness + joint state), in one process.

    The load run's traffic handed straight to the node's subscription callbacks as serialized
    bytes (no executor, no DDS receive), ``~/achieved_stiffness`` subscribed as in
    ``load_1khz`` (by a subscription in this process: cheaper to deliver to than another
    process's): back to back (``hot_us``, caches warm), paced at ``--rate`` with a sleep
    between updates (``paced_us``), as the node sees them, and back to back with 8 MB written
    between updates (``caches_flushed_us``). On this shared VM the paced cost is 1.3-2.3x the
    hot one and close to the flushed one: the caches are cold again after each sleep.
    ``floor + rate x paced`` then estimates the node's CPU (``node_cpu_estimate_cores``, set
    beside ``load_1khz``'s by the caller). ``plumbing_hot_us`` / ``plumbing_paced_us``: the
    same with ``PlannerCore._plan`` replaced by one that keeps the last targets, what the
    callbacks cost around a plan that costs nothing (``plumbing_cpu_estimate_cores`` = floor
    + rate x ``plumbing_paced_us``). ``contacts_hot_us``: back to back with a new contacts
    message in place of the desired stiffness in each update (the contact points moved in x
    and y by up to 0.1 mm each, 100 variants, the desired stiffness the last one: a hand
    stack streaming its contacts), so that every plan recomputes the plan geometry
    (Jacobians, spring bounds, B and its analysis, spring maps); the demo's stiffness is
    realisable only at the demo's grasp, so these plans are infeasible and name the culprits
    too (``contacts_infeasible_plans`` counts them). Not part of the goals' traffic.
    ``plans`` counts the plans of each phase (one per update when every desired stiffness or
    contacts message is new).
    """
    import compliance_planner.conversions as conv
    from compliance_planner.planner_node import CompliancePlannerNode
    import rclpy
    from rclpy.context import Context
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Float64MultiArray

    _, K0, contacts, js_msg = _traffic()
    ctx = Context()
    rclpy.init(context=ctx, args=['--ros-args', '--params-file', str(CONFIG), *NODE_OVERRIDES,
                                  '-p', f'publish.executor:={args.executor}'])
    try:
        node = CompliancePlannerNode(context=ctx)
        listener = rclpy.create_node('bench_callbacks', context=ctx)
        listener.create_subscription(Float64MultiArray, '/compliance_planner/achieved_stiffness',
                                     lambda _m: None, 10, raw=True)
        end = time.monotonic() + 10.0
        while not node._achieved_pub.get_subscription_count() and time.monotonic() < end:
            time.sleep(0.01)
        if not node._achieved_pub.get_subscription_count():
            raise RuntimeError('the in-process listener did not match ~/achieved_stiffness')
        cb = {s.topic_name.rsplit('/', 1)[-1]: s.callback for s in node.subscriptions}
        js = serialize_message(js_msg)
        cb['joint_states'](js)
        cb['contacts'](serialize_message(contacts))
        desired = [serialize_message(Float64MultiArray(
            data=conv.to_double_array(K0 * (1.0 + 1e-4 * i)))) for i in range(100)]
        moved = []
        for i in range(100):
            c = copy.deepcopy(contacts)
            for j, pose in enumerate(c.poses):
                pose.position.x += 1e-4 * math.sin(i + j)
                pose.position.y += 1e-4 * math.cos(i + 2 * j)
            moved.append(serialize_message(c))
        junk = bytearray(8 << 20)
        plans = {}

        def updates(name: str, between=None, topic='desired_stiffness', inputs=desired
                    ) -> float:
            busy = 0.0
            plans0 = node._core.plan_count
            for i in range(n):
                t = time.perf_counter()
                cb[topic](inputs[i % 100])
                cb['joint_states'](js)
                dt = time.perf_counter() - t
                busy += dt
                if between is not None:
                    between(dt)
            plans[name] = node._core.plan_count - plans0
            return busy / n * 1e6

        def flush(_dt):
            junk[::64] = bytes(len(junk) // 64)

        def pace(dt):
            time.sleep(max(0.0, 1.0 / args.rate - dt))

        updates('warm-up')
        hot = updates('hot')
        paced = updates('paced', pace)
        flushed = updates('caches_flushed', flush)
        updates('contacts warm-up', topic='contacts', inputs=moved)
        infeasible = [0]
        core_plan = node._core._plan

        def counted_plan():
            core_plan()
            infeasible[0] += not node._core.last_result.feasible

        node._core._plan = counted_plan
        contacts_hot = updates('contacts_hot', topic='contacts', inputs=moved)
        node._core._plan = core_plan
        cb['contacts'](serialize_message(contacts))  # the grasp of the other phases again
        # the counterfactual of a plan that costs nothing: PlannerCore._plan (the contacts in
        # the base frame, kinematics and Jacobians, the plan geometry, plan_grasp, the gains
        # and the output guard) replaced by one that keeps the last targets; the rest of the
        # callbacks runs: parsing, staleness, the outputs and K_o, publishing, the joint
        # states' bookkeeping, the status key (rate limits are off in this benchmark)
        core = node._core

        def no_plan():
            core._dirty = False
            core.plan_count += 1

        core._plan = no_plan
        updates('plumbing warm-up')
        plumbing_hot = updates('plumbing_hot')
        plumbing_paced = updates('plumbing_paced', pace)
        node.destroy_node()
        listener.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    return {'updates': n, 'hot_us': hot, 'paced_us': paced, 'caches_flushed_us': flushed,
            'paced_over_hot': paced / hot, 'contacts_hot_us': contacts_hot,
            'contacts_infeasible_plans': infeasible[0],
            'plumbing_hot_us': plumbing_hot,
            'plumbing_paced_us': plumbing_paced, 'plans': plans}


def _full(values):
    from compliance_planner.parameters import parameter_specs, with_defaults
    return with_defaults(values, parameter_specs(values['hand.fingers']))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--echo', action='store_true', help=argparse.SUPPRESS)
    parser.add_argument('--samples', type=int, default=2000)
    parser.add_argument('--rate', type=float, default=1000.0)
    parser.add_argument('--seconds', type=float, default=10.0)
    parser.add_argument('--domain-id', type=int, default=None)
    parser.add_argument('--out', default=str(ROOT / 'bench' / 'results' / 'node.json'))
    parser.add_argument('--executor', choices=('events', 'single_threaded'), default='events',
                        help='executor of node, echo node and driver (the goals use it)')
    parser.add_argument('--compare', choices=('events', 'single_threaded', 'none'),
                        default='single_threaded',
                        help='also run with this executor, recorded beside (none: skip)')
    parser.add_argument('--driver-receive', choices=('raw', 'messages'), default='raw',
                        help='how the driver takes the outputs: raw (serialized bytes, '
                             'raw=True; the default) or messages (deserialized)')
    parser.add_argument('--publication-mode', choices=('SYNCHRONOUS', 'ASYNCHRONOUS'),
                        default=None,
                        help='the Fast DDS publication mode of every process '
                             '(RMW_FASTRTPS_PUBLICATION_MODE; default: the one of the '
                             'environment, else that of rmw_fastrtps, synchronous in Jazzy)')
    args = parser.parse_args()
    if args.publication_mode:  # before any rclpy context: the node, echo node and driver
        os.environ['RMW_FASTRTPS_PUBLICATION_MODE'] = args.publication_mode
    if args.echo:
        echo_main(args.executor)
        return 0
    results = run(args)
    results['callbacks_in_process'] = cb = callbacks_in_process(args)
    floor_cores = results['load_1khz_floor_node']['node_cpu_cores']
    cb['node_cpu_estimate_cores'] = floor_cores + args.rate * cb['paced_us'] * 1e-6
    cb['plumbing_cpu_estimate_cores'] = floor_cores + args.rate * cb['plumbing_paced_us'] * 1e-6
    lat, load = results['latency'], results['load_1khz']
    results['goals'] = {
        'p99_at_most_2x_echo': lat['p99_ratio'] <= 2.0,
        'no_drops_at_1khz': load['dropped_updates'] == 0,
        'under_half_a_core': load['node_cpu_cores'] < 0.5,
    }
    results['setup'] = {
        'executor': f'{args.executor} (node, echo node and driver)',
        'driver_receive': (f'{args.driver_receive}; latency = time of the last output '
                           'message in its callback - time before publishing the input'),
        'node_overrides': NODE_OVERRIDES + ['-p', f'publish.executor:={args.executor}'],
        'config': str(CONFIG.relative_to(ROOT)),
        'publication_mode': os.environ.get('RMW_FASTRTPS_PUBLICATION_MODE', 'rmw default'),
        'machine': f'{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} at the end',
        'code': code_version(),
    }
    if args.compare not in ('none', args.executor):
        other = argparse.Namespace(**{**vars(args), 'executor': args.compare})
        results[f'with_{args.compare}'] = run(other)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(results, indent=2) + '\n')
    print(json.dumps(results, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
