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
``make demo``: the planner node on the Allegro hand, driven through a bundled scenario.

Starts ``compliance_planner.planner_node`` as a subprocess (same python, the repo's parameter
file, DDS on loopback with its own ROS_DOMAIN_ID), then a driver node in this process plays:

1. a four-finger grasp of a ball (joint positions of an ordinary Allegro grasp posture;
   contacts at the fingertips computed from the kinematics, normals towards the ball's centre)
   with a desired stiffness that the grasp can realise;
2. mid-way, a stiffer desired stiffness;
3. the ring finger released (NaN contact): it ramps to its free-space gains, and the three
   remaining fingers get the nearest plan.

It prints each finger's setpoints at the end of each phase, checks them against the planning
core run in this process on the same inputs, and prints a summary. Exit code 0 when the node
answered and matched the core. ``python -m compliance_planner.demo --help`` for options.
"""

import argparse
import os
from pathlib import Path
import subprocess
import sys
import time

from compliance_planner.node_process import loopback_env, node_command, stop_process
import numpy as np

#: An ordinary Allegro right-hand grasp posture (rad): fingers half closed, thumb opposed.
GRASP_POSTURE = {
    'joint_0.0': 0.0, 'joint_1.0': 0.5, 'joint_2.0': 0.5, 'joint_3.0': 0.5,
    'joint_4.0': 0.0, 'joint_5.0': 0.5, 'joint_6.0': 0.5, 'joint_7.0': 0.5,
    'joint_8.0': 0.0, 'joint_9.0': 0.5, 'joint_10.0': 0.5, 'joint_11.0': 0.5,
    'joint_12.0': 1.39, 'joint_13.0': 0.3, 'joint_14.0': 1.2, 'joint_15.0': 0.4,
}
#: Springs (contact x, y, z) used to build realisable desired stiffnesses, N/m.
PHASE_SPRINGS = ((60.0, 60.0, 120.0), (90.0, 90.0, 200.0))
RELEASED_FINGER = 'ring'
ROOT = Path(__file__).resolve().parent.parent


def settled_outputs(core, grasp: dict, positions, K, t0: float, *, period: float = 0.02,
                    steps: int = 20_000):
    """
    Return (the core's outputs once every ramp has ended, the time then) for fixed inputs.

    The grasp's joint states, the contacts at ``positions`` and K are fed at every step from
    t0, ``period`` apart (the watchdog's): a step counts at most two periods of the timer
    that steps, so a long gap is no jump to the target. The reference the node's outputs
    are compared with, here and in the tests.

    :return: (the last outputs, or None when the core published none; the last step's time).
    """
    out, now = None, t0
    for k in range(steps):
        now = t0 + period * k
        core.on_joint_states(grasp['joint_names'], grasp['joint_positions'], stamp_ns=1,
                             now=now)
        core.on_contacts(positions, grasp['quaternions'], frame_id=core.config.base_frame,
                         stamp_ns=1, now=now)
        core.on_desired(np.asarray(K).reshape(-1), stamp_ns=1, now=now)
        out = core.step(now) or out
        if out is not None and all(f.target_reached for f in out.fingers):
            break
    return out, now


def default_config() -> Path:
    """Return the Allegro parameter file (the repo's, else the installed share copy)."""
    from compliance_planner.share import installed_share_directory, share_file
    found = share_file('config/allegro_right.yaml')
    return found if found is not None else (
        installed_share_directory() / 'config' / 'allegro_right.yaml')


def contact_frame(point: np.ndarray, center: np.ndarray) -> np.ndarray:
    """
    Return a contact frame at a point whose z axis points to the object's centre.

    :param point: contact point, base frame, m.
    :param center: object centre, base frame, m.
    :return: R_base_contact, shape (3, 3).
    """
    z = center - point
    z = z / np.linalg.norm(z)
    helper = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def scenario_grasp(hand) -> dict:
    """
    Return the demo grasp computed from the kinematics.

    :param hand: a ``finger_kinematics.HandModel`` of the Allegro right hand.
    :return: ``joint_names``, ``joint_positions``, ``positions`` (n, 3) and ``quaternions``
        (n, 4) of the contacts, ``rotations``, ``center`` (3,), ``fingers``.
    """
    from compliance_planner.spatial import rotation_to_quaternion
    hand.update(hand.configuration(GRASP_POSTURE, require_fingers=True))
    fingers = hand.finger_names
    P = np.array([hand.tip_position(f) for f in fingers])
    center = P.mean(axis=0)
    Rs = [contact_frame(p, center) for p in P]
    return {'joint_names': list(GRASP_POSTURE), 'joint_positions':
            [float(v) for v in GRASP_POSTURE.values()], 'positions': P,
            'quaternions': np.array([rotation_to_quaternion(R) for R in Rs]),
            'rotations': Rs, 'center': center, 'fingers': fingers}


def realisable_stiffness(grasp: dict, springs: tuple[float, float, float],
                         center_pose) -> np.ndarray:
    """
    Return K_o = sum_i G_i^T diag(k) G_i for the same springs at every contact (eq. 5).

    :param grasp: from :func:`scenario_grasp`.
    :param springs: (k_x, k_y, k_z) in each contact frame, N/m.
    :param center_pose: the compliance frame (spatial.Pose) in the base frame.
    :return: shape (6, 6), compliance frame.
    """
    from compliance_planner.node_logic import object_stiffness
    K_fs = [(R * np.asarray(springs)) @ R.T for R in grasp['rotations']]
    return object_stiffness(center_pose, list(grasp['positions']), K_fs)


def shortened(text: str, width: int) -> str:
    """Return ``text`` cut to ``width`` characters at a word, ``...`` saying so."""
    if len(text) <= width:
        return text
    cut = text.rfind(' ', 0, width - 4)
    return text[:cut if cut > 0 else width - 4].rstrip(' ;,|') + ' ...'


def _fmt(v) -> str:
    return '[' + ' '.join(f'{x:8.3f}' for x in np.asarray(v).reshape(-1)) + ']'


def run(args: argparse.Namespace) -> int:
    """Run the demo; return the exit code."""
    config = Path(args.config)
    from compliance_planner.errors import CompliancePlannerError
    from compliance_planner.parameters import build_core, read_parameter_file
    try:  # the same planning code, for the comparison; a bad file stops before the node starts
        core, hand, _ = build_core(read_parameter_file(config))
    except CompliancePlannerError as exc:
        print(f'compliance_planner demo: error: {exc}', file=sys.stderr)
        return 2
    env = loopback_env(args.domain_id)
    os.environ.update({k: env[k] for k in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID',
                                           'FASTDDS_DEFAULT_PROFILES_FILE',
                                           'FASTRTPS_DEFAULT_PROFILES_FILE',
                                           'RMW_IMPLEMENTATION')})
    print(f'compliance_planner demo: config {config}, ROS_DOMAIN_ID {env["ROS_DOMAIN_ID"]}, '
          'DDS on loopback + shared memory', flush=True)
    in_repo = (ROOT / 'compliance_planner').is_dir()
    child = subprocess.Popen(node_command(config), env=env, cwd=str(ROOT) if in_repo else None)
    try:
        return _drive(args, core, hand, child)
    finally:
        stop_process(child, timeout=5.0)


def _drive(args, core, hand, child: subprocess.Popen) -> int:
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from compliance_planner.node_logic import ERROR, WARN
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Pose as PoseMsg, PoseArray
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    import compliance_planner.conversions as conv

    grasp = scenario_grasp(hand)
    fingers = grasp['fingers']
    base = core.config.base_frame
    center = core.config.default_center
    desired = [realisable_stiffness(grasp, k, center) for k in PHASE_SPRINGS]
    released = list(fingers).index(RELEASED_FINGER)

    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('compliance_planner_demo_driver', context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    pub_js = node.create_publisher(JointState, 'joint_states', 10)
    pub_contacts = node.create_publisher(PoseArray, 'contacts', 1)
    pub_desired = node.create_publisher(Float64MultiArray, 'desired_stiffness', 1)
    latest: dict[str, np.ndarray] = {}
    counts: dict[str, int] = {}
    warnings: list[str] = []

    def keep(topic):
        def cb(msg):
            latest[topic] = conv.float64_array_values(msg).copy()
            counts[topic] = counts.get(topic, 0) + 1
        return cb

    for f in fingers:
        for name in ('stiffness', 'joint_stiffness', 'joint_stiffness_diagonal'):
            node.create_subscription(Float64MultiArray, f'fingers/{f}/{name}',
                                     keep(f'{f}/{name}'), 10)
    node.create_subscription(Float64MultiArray, 'compliance_planner/achieved_stiffness',
                             keep('achieved'), 10)

    def on_diag(msg):
        counts['diagnostics'] = counts.get('diagnostics', 0) + 1
        for s in msg.status:
            lvl = s.level[0] if isinstance(s.level, bytes) else int(s.level)
            if lvl in (WARN, ERROR):
                text = f'{"WARN" if lvl == WARN else "ERROR"} {s.name}: {s.message}'
                if text not in warnings:
                    warnings.append(text)

    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)

    def contacts_msg(release: bool) -> PoseArray:
        msg = PoseArray()
        msg.header.frame_id = core.config.base_frame
        conv.set_stamp(msg.header.stamp, node.get_clock().now().nanoseconds)
        conv.fill_poses(msg.poses, PoseMsg, grasp['positions'][:len(fingers)],
                        grasp['quaternions'], released=released if release else None)
        return msg

    def joint_msg() -> JointState:
        msg = JointState()
        conv.set_stamp(msg.header.stamp, node.get_clock().now().nanoseconds)
        msg.name = grasp['joint_names']
        msg.position = grasp['joint_positions']
        return msg

    # wait for the node (discovery) before the scenario starts
    deadline = time.monotonic() + args.startup_timeout
    while pub_desired.get_subscription_count() == 0 or pub_contacts.get_subscription_count(
    ) == 0:
        if child.poll() is not None or time.monotonic() > deadline:
            print('the node did not start', file=sys.stderr)
            return 1
        executor.spin_once(timeout_sec=0.05)
    print(f'node up; fingers {", ".join(fingers)}; released later: {RELEASED_FINGER}',
          flush=True)

    phases = [('grasp, desired stiffness A', desired[0], False),
              ('desired stiffness changes to B (stiffer)', desired[1], False),
              (f'{RELEASED_FINGER} released, desired B', desired[1], True)]
    worst = 0.0
    t_core = 0.0
    for k, (title, K, release) in enumerate(phases):
        print(f'\n== phase {k + 1}: {title}', flush=True)
        start = time.monotonic()
        sent = 0
        while time.monotonic() - start < args.phase_seconds:
            pub_js.publish(joint_msg())
            pub_contacts.publish(contacts_msg(release))
            if sent % 5 == 0:
                msg = Float64MultiArray()
                msg.data = conv.to_double_array(K)
                pub_desired.publish(msg)
            sent += 1
            end = time.monotonic() + 0.02
            while time.monotonic() < end:
                executor.spin_once(timeout_sec=max(0.0, end - time.monotonic()))
        # the same inputs through the core; long after the ramps, as the node is now
        P = np.array(grasp['positions'])
        if release:
            P[released] = np.nan
        expected, t_core = settled_outputs(core, grasp, P, K, t_core + 100.0)
        result = core.last_result
        feas = 'feasible' if result is not None and result.feasible else 'INFEASIBLE (nearest)'
        print(f'plan: {feas}', flush=True)
        for fo in expected.fingers:
            got_k = latest.get(f'{fo.finger}/stiffness')
            got_d = latest.get(f'{fo.finger}/joint_stiffness_diagonal')
            got_t = latest.get(f'{fo.finger}/joint_stiffness')
            state = 'in contact' if fo.in_contact else 'free      '
            if got_k is None or got_d is None or got_t is None:
                print(f'  {fo.finger:7s} {state} no output received', flush=True)
                worst = np.inf
                continue
            err = max(float(np.max(np.abs(got_k - fo.stiffness.reshape(-1)))),
                      float(np.max(np.abs(got_t - fo.joint_stiffness.reshape(-1)))),
                      float(np.max(np.abs(got_d - fo.joint_stiffness_diagonal))))
            worst = max(worst, err)
            print(f'  {fo.finger:7s} {state} K_f diag (N/m, {base}) '
                  f'{_fmt(np.diag(got_k.reshape(3, 3)))}  joint gains (N*m/rad) {_fmt(got_d)}'
                  f'  |node-core| {err:.1e}', flush=True)
        got_a = latest.get('achieved')
        if got_a is not None:
            A = got_a.reshape(6, 6)
            print(f'  K_o diag (x y z N/m, rx ry rz N*m/rad, compliance frame): achieved '
                  f'{_fmt(np.diag(A))}  desired {_fmt(np.diag(K))}', flush=True)
    print('\n== summary', flush=True)
    total = sum(v for k, v in counts.items() if k != 'diagnostics')
    print(f'messages received: {total} setpoint messages, {counts.get("diagnostics", 0)} '
          'diagnostics arrays', flush=True)
    for w in warnings[:8]:
        print('  ' + shortened(w, 240), flush=True)
    ok = np.isfinite(worst) and worst < 1e-6
    print(f'largest |node - core| over all setpoints: {worst:.2e} -> '
          f'{"OK" if ok else "MISMATCH"}', flush=True)
    node.destroy_node()
    executor.shutdown()
    rclpy.try_shutdown(context=ctx)
    return 0 if ok else 1


def main(argv: list[str] | None = None) -> int:
    """Parse arguments and run the demo."""
    parser = argparse.ArgumentParser(prog='python -m compliance_planner.demo',
                                     description=__doc__.split('\n\n')[0])
    parser.add_argument('--config', default=str(default_config()),
                        help='parameter file (default: config/allegro_right.yaml)')
    parser.add_argument('--domain-id', type=int, default=None,
                        help='ROS_DOMAIN_ID (default: one of its own from the pid, whatever '
                        "the environment exports: the demo does not join a hand stack's "
                        "domain; make demo passes the Makefile's)")
    parser.add_argument('--phase-seconds', type=float, default=2.0,
                        help='duration of each of the three phases, s (default 2)')
    parser.add_argument('--startup-timeout', type=float, default=15.0,
                        help='how long to wait for the node, s (default 15)')
    return run(parser.parse_args(argv))


if __name__ == '__main__':
    sys.exit(main())
