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

r"""
Deterministic scenario bags: the inputs a hand stack would record, for the Allegro hand.

Every scenario is a pure function of its name, the hand configuration and its arguments (no
clock, no unseeded randomness), so regenerating gives byte-identical bags. Inputs use the
hand stack's default topic names (:data:`~compliance_planner.bag_io.INPUT_TOPICS`):

- ``/joint_states`` at 1 kHz: every finger joint, positions on a 2^-14 rad grid (an encoder's
  resolution, which also keeps the bags small), a slow squeeze of the grasp.
- ``/contacts`` at 50 Hz (a tactile rate): one pose per finger in ``hand.fingers`` order, in
  the base frame, at the finger's contact point from forward kinematics at the same joint
  positions; the pose's z axis is the contact normal pointing into the object. A finger out
  of contact is a row of NaN.
- ``/compliance_frame`` at 10 Hz: the object's centre, axes of the base frame.
- ``/desired_stiffness``: 36 doubles, 6x6 row-major, linear first, about the compliance frame.

Scenarios (:data:`SCENARIOS`): ``sphere_grasp``, ``box_grasp``, ``stiffness_sweep``,
``contact_loss``, ``stale_gap``, ``nan_message``, and ``long_run`` (the benchmark's 60 s run,
not committed). Header stamps equal log times, from :data:`T0_NS`.

Regenerate the committed bags (inputs, then the planner's outputs by offline replay)::

    .venv/bin/python -m compliance_planner.scenarios --params config/allegro_right.yaml \\
        --out test/data
"""

import argparse
from dataclasses import dataclass
from pathlib import Path
import sys
from typing import Any, Callable, Iterator, Sequence

import compliance_planner.bag_io as bag_io
from compliance_planner.errors import CompliancePlannerError
from compliance_planner.spatial import FloatArray, rotation_to_quaternion
import numpy as np

#: Start time of every scenario: 2025-06-15T12:00:00Z, in ns.
T0_NS = 1_750_000_000 * 1_000_000_000
MS = 1_000_000

JOINT_RATE_HZ = 1000
CONTACT_PERIOD_MS = 20
FRAME_PERIOD_MS = 100

#: Joint positions are multiples of this (rad).
JOINT_RESOLUTION = 2.0 ** -14

#: Nominal joint angles (rad) of each grasp, per finger, proximal first.
GRASPS = {
    'sphere': {'index': (0.0, 0.7, 0.6, 0.5), 'middle': (0.0, 0.7, 0.6, 0.5),
               'ring': (0.0, 0.7, 0.6, 0.5), 'thumb': (1.3, 0.5, 0.3, 0.6)},
    'box': {'index': (0.05, 1.0, 0.3, 0.2), 'middle': (0.0, 1.0, 0.3, 0.2),
            'ring': (-0.05, 1.0, 0.3, 0.2), 'thumb': (1.4, 0.3, 0.4, 0.5)},
}

#: Squeeze: every flexion joint (not the first of a finger) moves by this amplitude (rad).
SQUEEZE_AMPLITUDE = 0.02
SQUEEZE_HZ = 0.5


def desired_stiffness(k_lin: float, k_rot: float) -> FloatArray:
    """
    Return a diagonal desired object stiffness.

    :param k_lin: translational stiffness, N/m.
    :param k_rot: rotational stiffness, N*m/rad.
    :return: shape (6, 6), order (x, y, z, rx, ry, rz).
    """
    return np.diag([k_lin] * 3 + [k_rot] * 3).astype(float)


@dataclass(frozen=True)
class Scenario:
    """
    A generated recording.

    :ivar name: file stem.
    :ivar description: one line, for test/data/README.md.
    :ivar messages: (topic, log time ns, message as a dict for the encoder), in log-time order.
    """

    name: str
    description: str
    messages: tuple[tuple[str, int, dict], ...]

    @property
    def duration_s(self) -> float:
        """Return the time from the first to the last message, s."""
        if not self.messages:
            return 0.0
        return (self.messages[-1][1] - self.messages[0][1]) / 1e9


def _stamp(t_ns: int) -> dict:
    sec, nanosec = divmod(int(t_ns), 1_000_000_000)
    return {'sec': sec, 'nanosec': nanosec}


def _header(t_ns: int, frame_id: str) -> dict:
    return {'stamp': _stamp(t_ns), 'frame_id': frame_id}


def _frame_from_normal(normal: FloatArray) -> FloatArray:
    """Return a rotation whose z axis is ``normal``, x as close to the base x as possible."""
    z = np.asarray(normal, dtype=float) / np.linalg.norm(normal)
    ref = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = ref - z * float(ref @ z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


class _Hand:
    """Forward kinematics of the configured hand, for contact points consistent with q."""

    def __init__(self, params_file: str | Path) -> None:
        from compliance_planner.finger_kinematics import load_hand
        self.model = load_hand(params_file)
        self.fingers = self.model.finger_names
        self.base_frame = self.model.base_frame
        self.joints = {f: self.model.finger(f).joints for f in self.fingers}
        self.joint_names = [j for f in self.fingers for j in self.joints[f]]

    def tips(self, theta: dict[str, FloatArray]) -> FloatArray:
        """Return the contact points (n_fingers, 3), base frame, for joint angles per finger."""
        positions = {j: float(v) for f in self.fingers for j, v in zip(self.joints[f], theta[f])}
        self.model.update(self.model.configuration(positions))
        return np.array([self.model.tip_position(f) for f in self.fingers])


def _quantize(values: FloatArray) -> FloatArray:
    return np.round(np.asarray(values, dtype=float) / JOINT_RESOLUTION) * JOINT_RESOLUTION


def _theta(grasp: str, fingers: Sequence[str], t_s: float) -> dict[str, FloatArray]:
    """Return the joint angles per finger at t: the nominal grasp plus a squeeze."""
    squeeze = SQUEEZE_AMPLITUDE * (1.0 - np.cos(2.0 * np.pi * SQUEEZE_HZ * t_s)) / 2.0
    out = {}
    for f in fingers:
        nominal = np.array(GRASPS[grasp][f], dtype=float)
        delta = np.full(nominal.size, squeeze)
        delta[0] = 0.0
        out[f] = _quantize(nominal + delta)
    return out


def _object_center(tips: FloatArray, fingers: Sequence[str]) -> FloatArray:
    """Return the middle of the thumb and the other fingers' centroid."""
    thumb = [i for i, f in enumerate(fingers) if f == 'thumb']
    others = [i for i, f in enumerate(fingers) if f != 'thumb']
    if not thumb or not others:
        return tips.mean(axis=0)
    return 0.5 * (tips[thumb[0]] + tips[others].mean(axis=0))


def _normals(shape: str, tips: FloatArray, center: FloatArray) -> FloatArray:
    """Return inward contact normals: radial for a sphere, the nearest face's for a box."""
    inward = center - tips
    if shape == 'sphere':
        return inward / np.linalg.norm(inward, axis=1, keepdims=True)
    normals = np.zeros_like(inward)
    for i, v in enumerate(inward):
        k = int(np.argmax(np.abs(v)))
        normals[i, k] = np.sign(v[k])
    return normals


@dataclass
class _Spec:
    """What a scenario varies; the generator does the rest."""

    grasp: str = 'sphere'
    duration_ms: int = 1000
    stiffness: Callable[[int], FloatArray | None] = None  # ms -> 6x6 to publish, or None
    contact_lost: Callable[[int, str], bool] = lambda t_ms, finger: False
    silent: Callable[[int], bool] = lambda t_ms: False  # no joint states / contacts at t
    corrupt: Callable[[str, int, dict], dict] = lambda topic, t_ms, msg: msg
    weights: Callable[[int], FloatArray | None] = lambda t_ms: None  # ms -> 6x6 weights or None


def _translational_weights(t_ms: int) -> FloatArray | None:
    """Weights that ask only the translational block (a plannable target for four fingers)."""
    if t_ms != 0:
        return None
    W = np.zeros((6, 6))
    W[:3, :3] = 1.0
    return W


def _default_stiffness(t_ms: int) -> FloatArray | None:
    return desired_stiffness(300.0, 3.0) if t_ms == 0 else None


def _generate(hand: _Hand, spec: _Spec) -> Iterator[tuple[str, int, dict]]:
    stiffness = spec.stiffness or _default_stiffness
    base = hand.base_frame
    theta0 = _theta(spec.grasp, hand.fingers, 0.0)
    center = _object_center(hand.tips(theta0), hand.fingers)
    for t_ms in range(spec.duration_ms + 1):
        t_ns = T0_NS + t_ms * MS
        t_s = t_ms / 1000.0
        out = []
        if t_ms % FRAME_PERIOD_MS == 0:
            out.append(('/compliance_frame', {
                'header': _header(t_ns, base),
                'pose': {'position': dict(zip('xyz', map(float, center))),
                         'orientation': {'x': 0.0, 'y': 0.0, 'z': 0.0, 'w': 1.0}}}))
        W = spec.weights(t_ms)
        if W is not None:
            out.append(('/desired_stiffness_weights', bag_io.float64_multi_array(W, rows=6)))
        K = stiffness(t_ms)
        if K is not None:
            out.append(('/desired_stiffness', bag_io.float64_multi_array(K, rows=6)))
        if not spec.silent(t_ms):
            theta = _theta(spec.grasp, hand.fingers, t_s)
            out.append(('/joint_states', {
                'header': _header(t_ns, ''),
                'name': list(hand.joint_names),
                'position': [float(v) for f in hand.fingers for v in theta[f]],
                'velocity': [], 'effort': []}))
            if t_ms % CONTACT_PERIOD_MS == 0:
                tips = hand.tips(theta)
                normals = _normals(spec.grasp, tips, center)
                poses = []
                for finger, p, n in zip(hand.fingers, tips, normals):
                    if spec.contact_lost(t_ms, finger):
                        nan = float('nan')
                        poses.append({'position': {'x': nan, 'y': nan, 'z': nan},
                                      'orientation': {'x': nan, 'y': nan, 'z': nan, 'w': nan}})
                        continue
                    q = rotation_to_quaternion(_frame_from_normal(n))
                    poses.append({'position': dict(zip('xyz', map(float, p))),
                                  'orientation': dict(zip('xyzw', map(float, q)))})
                out.append(('/contacts', {'header': _header(t_ns, base), 'poses': poses}))
        for topic, msg in out:
            yield topic, t_ns, spec.corrupt(topic, t_ms, msg)


def _sweep(t_ms: int) -> FloatArray | None:
    """Every 50 ms a step on a log scale: 50 -> 5000 N/m, 0.5 -> 50 N*m/rad (20 steps)."""
    if t_ms % 50 or t_ms >= 1000:
        return None
    s = 10.0 ** (2.0 * (t_ms // 50) / 19.0)
    return desired_stiffness(50.0 * s, 0.5 * s)


def _nan_corrupt(topic: str, t_ms: int, msg: dict) -> dict:
    """One joint state (t = 250 ms) and one desired stiffness (t = 300 ms) hold a NaN."""
    if topic == '/joint_states' and t_ms == 250:
        msg = dict(msg, position=[float('nan')] + msg['position'][1:])
    if topic == '/desired_stiffness' and t_ms == 300:
        msg = dict(msg, data=[float('nan')] + msg['data'][1:])
    return msg


def _nan_stiffness(t_ms: int) -> FloatArray | None:
    if t_ms in (0, 300):
        return desired_stiffness(300.0, 3.0)
    if t_ms == 350:  # a valid one after the NaN: planning resumes
        return desired_stiffness(400.0, 4.0)
    return None


#: name -> (description, spec factory taking the duration in ms or None for the default).
SCENARIOS: dict[str, tuple[str, Callable[[], _Spec]]] = {
    'sphere_grasp': ('four-finger grasp of a sphere (radial normals), 300 N/m, 3 N*m/rad, 1 s',
                     lambda: _Spec(grasp='sphere')),
    'box_grasp': ('four-finger grasp of a box (face normals: fingers on one face, thumb on the '
                  'opposite), weights on the translational block only (plannable), 1 s',
                  lambda: _Spec(grasp='box', weights=_translational_weights)),
    'stiffness_sweep': ('sphere grasp; desired stiffness stepped every 50 ms from 50 to 5000 '
                        'N/m (0.5 to 50 N*m/rad), the stiff end beyond the limits, 1 s',
                        lambda: _Spec(grasp='sphere', stiffness=_sweep)),
    'contact_loss': ('sphere grasp; the ring finger loses contact (NaN row) at 500 ms, 1 s',
                     lambda: _Spec(grasp='sphere',
                                   contact_lost=lambda t, f: f == 'ring' and t >= 500)),
    'stale_gap': ('sphere grasp; no joint states or contacts from 400 to 1099 ms (longer than '
                  'timeouts.input = 0.5 s), 1.5 s',
                  lambda: _Spec(grasp='sphere', duration_ms=1500,
                                silent=lambda t: 400 <= t < 1100)),
    'nan_message': ('sphere grasp; a NaN joint position at 250 ms and a NaN desired stiffness '
                    'at 300 ms, a valid stiffness at 350 ms, 0.5 s',
                    lambda: _Spec(grasp='sphere', duration_ms=500, stiffness=_nan_stiffness,
                                  corrupt=_nan_corrupt)),
    'long_run': ('sphere grasp, 60 s (the replay benchmark; not committed)',
                 lambda: _Spec(grasp='sphere', duration_ms=60_000)),
}

#: The scenarios committed under test/data/.
COMMITTED = ('sphere_grasp', 'box_grasp', 'stiffness_sweep', 'contact_loss', 'stale_gap',
             'nan_message')


def build_scenario(name: str, params_file: str | Path, *,
                   duration_ms: int | None = None) -> Scenario:
    """
    Generate a scenario's input messages.

    :param name: a key of :data:`SCENARIOS`.
    :param params_file: the hand's ``ros__parameters`` file (config/allegro_right.yaml).
    :param duration_ms: override the scenario's duration.
    :raises InputError: for an unknown scenario name.
    """
    from compliance_planner.errors import InputError
    if name not in SCENARIOS:
        raise InputError('scenario', f'unknown {name!r}; known: {", ".join(SCENARIOS)}')
    description, factory = SCENARIOS[name]
    spec = factory()
    if duration_ms is not None:
        spec.duration_ms = int(duration_ms)
    return Scenario(name, description, tuple(_generate(_Hand(params_file), spec)))


def write_scenario(scenario: Scenario, output: Any) -> int:
    """
    Write a scenario's inputs to an MCAP file (or stream).

    :return: the number of messages written.
    """
    with bag_io.BagRecorder(output, metadata={'scenario': scenario.name,
                                              'description': scenario.description,
                                              'generator': 'compliance_planner.scenarios'}
                            ) as rec:
        for topic, t_ns, msg in scenario.messages:
            rec.write(topic, msg, t_ns)
        return rec.message_count


def main(argv: Sequence[str] | None = None) -> int:
    """Generate scenario bags; with the default --with-outputs, add the planner's outputs."""
    parser = argparse.ArgumentParser(prog='python -m compliance_planner.scenarios',
                                     description='Generate the deterministic scenario bags.')
    parser.add_argument('--params', default=None,
                        help='ros__parameters file of the hand and planner (default the '
                             "bundled config/allegro_right.yaml, the repo's or the installed "
                             'copy)')
    parser.add_argument('--out', default='test/data', help='output folder')
    parser.add_argument('names', nargs='*', default=list(COMMITTED),
                        help=f'scenarios (default the committed ones); known: '
                             f'{", ".join(SCENARIOS)}')
    parser.add_argument('--inputs-only', action='store_true',
                        help='write only the inputs (no offline replay)')
    parser.add_argument('--duration-ms', type=int, default=None,
                        help="length of each scenario, ms (default the scenario's own)")
    args = parser.parse_args(argv)
    if args.params is None:
        from compliance_planner.demo import default_config
        args.params = str(default_config())
    try:
        return _generate_bags(args)
    except CompliancePlannerError as exc:
        print(f'{parser.prog}: error: {exc}', file=sys.stderr)
        return 2


def _generate_bags(args: argparse.Namespace) -> int:
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    for name in args.names:
        scenario = build_scenario(name, args.params, duration_ms=args.duration_ms)
        path = out_dir / f'{name}.mcap'
        if args.inputs_only:
            write_scenario(scenario, path)
        else:
            import io
            from compliance_planner.replay import replay_offline
            buf = io.BytesIO()
            write_scenario(scenario, buf)
            summary = replay_offline(buf, path, params_file=args.params, copy_inputs=True)
            print(f'{path}: {summary.one_line()}')
            continue
        print(f'{path}: {len(scenario.messages)} messages, {path.stat().st_size} bytes')
    return 0


if __name__ == '__main__':
    sys.exit(main())
