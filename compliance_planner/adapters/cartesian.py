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
Adapter ``cartesian``: fingertip stiffness and damping for Cartesian finger impedance control.

One job: rotate the planned fingertip K_f and D_f (base frame) into the controller's frame,
``K_c = R^T K_f R`` with ``R = R_base_ctrl``, ramp them, and publish one
std_msgs/Float64MultiArray per finger and gain:

- ``format: matrix`` (default): the 3x3 matrix, row-major, 9 values (x, y, z of the frame).
- ``format: diagonal``: 6 values ``x, y, z, rx, ry, rz``, the diagonal of the rotated matrix
  (its Frobenius-nearest diagonal in that frame) then ``rotational_stiffness`` (or
  ``rotational_damping``) three times, for controllers that take a 6-DoF diagonal impedance.
  The dropped off-diagonal part is reported (``diagonal error``).

Parameters (``output.cartesian.*``):

- ``frame``: the controller's frame, a URDF link; empty = ``hand.base_frame``. Its rotation
  comes from the node (``frame_rotation``, the hand model's placement) at every push.
- ``stiffness_topic`` / ``damping_topic``: with ``{finger}``; defaults
  ``{finger}_cartesian_impedance/stiffness`` and ``.../damping``; an empty damping topic
  sends no damping.
- ``stiffness_scale``, ``damping_scale``: controller units per SI unit (see ``UNITS``).
- ``stiffness_max``, ``damping_max`` (per axis, N/m and N*s/m), ``stiffness_rate_max``,
  ``damping_rate_max`` (per second; 0 = none), ``initial_stiffness``, ``initial_damping``
  (the controller's gains before our first command, isotropic), ``rotational_stiffness``
  (N*m/rad), ``rotational_damping`` (N*m*s/rad).
"""

from typing import Callable, Mapping, Sequence

from compliance_planner.adapters import (
    AdapterStatus, contained, FingerCommand, FingerRamps, initial_gains, now_seconds,
    positive_parameter, TIMER_FAILED, UNHEARD, WAITING,
)
from compliance_planner.errors import CompliancePlannerError, InputError
from compliance_planner.gain_safety import GainBounds
from compliance_planner.parameters import timer_period_s
from compliance_planner.spatial import FloatArray
import numpy as np
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

#: The unit conversion of this adapter: sent = scale * SI, in the controller's frame.
UNITS = {
    'stiffness': 'output.cartesian.stiffness_scale * N/m (rotational: N*m/rad), '
                 'default 1.0',
    'damping': 'output.cartesian.damping_scale * N*s/m (rotational: N*m*s/rad), default 1.0',
}

FORMATS = ('matrix', 'diagonal')


def to_frame(G_base: FloatArray, R_base_ctrl: FloatArray) -> FloatArray:
    """
    Express a 3x3 fingertip gain in another frame: ``R^T G R``.

    :param G_base: gain, base frame, shape (3, 3).
    :param R_base_ctrl: the controller frame's axes in the base frame, shape (3, 3).
    :return: the gain in the controller's frame, shape (3, 3).
    """
    R = np.asarray(R_base_ctrl, dtype=float)
    return R.T @ np.asarray(G_base, dtype=float) @ R


def _rate(values: Mapping[str, object], name: str) -> float:
    v = float(values.get(name) or 0.0)
    return v if v > 0.0 else np.inf


class CartesianAdapter:
    """Publish each finger's ramped fingertip K and D in the controller's frame."""

    name = 'cartesian'

    def __init__(self, node, values: Mapping[str, object],
                 fingers: Mapping[str, Sequence[str]], *,
                 frame_rotation: Callable[[str], FloatArray] | None = None) -> None:
        """
        Create the publishers and the ramps.

        :param node: the planner's rclpy Node.
        :param values: flat parameters (``output.cartesian.*``, ``hand.base_frame``).
        :param fingers: finger -> its planner joint names.
        :param frame_rotation: frame -> R_base_frame, shape (3, 3); needed when
            ``output.cartesian.frame`` is not the base frame.
        :raises InputError: for a bad format, topic, or a frame without ``frame_rotation``.
        """
        pre = 'output.cartesian.'
        self._node = node
        self._format = str(values.get(pre + 'format') or 'matrix')
        if self._format not in FORMATS:
            raise InputError(pre + 'format', f"expected one of {', '.join(FORMATS)}, "
                                             f'got {self._format!r}')
        base = str(values.get('hand.base_frame') or '')
        self._frame = str(values.get(pre + 'frame') or base)
        if self._frame and self._frame != base and frame_rotation is None:
            raise InputError(pre + 'frame', f'frame {self._frame!r} is not the base frame: '
                                            'the adapter needs frame_rotation')
        self._rotation = (None if not self._frame or self._frame == base else frame_rotation)
        if self._rotation is not None:  # read-only: a frame the hand lacks fails here, once
            try:
                R = np.asarray(self._rotation(self._frame), dtype=float)
            except (CompliancePlannerError, KeyError, ValueError) as exc:
                raise InputError(pre + 'frame', f'{self._frame!r} is not a frame of the hand '
                                                f'model ({exc})') from exc
            if R.shape != (3, 3):
                raise InputError(pre + 'frame', f'the rotation of {self._frame!r} has shape '
                                                f'{R.shape}, expected (3, 3)')
        self._k_scale = positive_parameter(values, pre + 'stiffness_scale', 1.0)
        self._d_scale = positive_parameter(values, pre + 'damping_scale', 1.0)
        self._k_rot = positive_parameter(values, pre + 'rotational_stiffness', 0.0, zero=True)
        self._d_rot = positive_parameter(values, pre + 'rotational_damping', 0.0, zero=True)
        self._initial = initial_gains(values, pre, 'cartesian')
        bounds = GainBounds.create(
            3, stiffness_max=float(values.get(pre + 'stiffness_max') or np.inf),
            damping_max=float(values.get(pre + 'damping_max') or np.inf),
            stiffness_rate_max=_rate(values, pre + 'stiffness_rate_max'),
            damping_rate_max=_rate(values, pre + 'damping_rate_max'))
        # the ramp timer's period: a target after a pause ramps from there, never a step
        ramp_period = timer_period_s(float(values.get('output.ramp_rate') or 50.0))
        self._ramps = FingerRamps({f: bounds for f in fingers}, max_dt=ramp_period)
        k_topic = str(values.get(pre + 'stiffness_topic')
                      or '{finger}_cartesian_impedance/stiffness')
        d_topic = values.get(pre + 'damping_topic')
        d_topic = '{finger}_cartesian_impedance/damping' if d_topic is None else str(d_topic)
        for param, t in (('stiffness_topic', k_topic), ('damping_topic', d_topic)):
            if t and '{finger}' not in t:
                raise InputError(pre + param, f"needs '{{finger}}', got {t!r}")
        size = 9 if self._format == 'matrix' else 6
        label = ('row-major x,y,z' if size == 9 else 'x,y,z,rx,ry,rz') + f' in {self._frame}'
        self._pubs = {}
        for f in fingers:
            pubs = []
            for kind, t in (('stiffness', k_topic), ('damping', d_topic)):
                if not t:
                    continue
                msg = Float64MultiArray()
                msg.layout.dim = [MultiArrayDimension(label=f'{kind} {label}', size=size,
                                                      stride=size)]
                pubs.append((kind, node.create_publisher(Float64MultiArray,
                                                         t.format(finger=f), 10), msg))
            self._pubs[f] = pubs
        self._diagonal_error: dict[str, float] = {}
        self._finger_pubs = {f: [pub for _, pub, _ in pubs] for f, pubs in self._pubs.items()}
        one = np.ones(3) if self._format == 'diagonal' else np.eye(3)
        self._unit = dict.fromkeys(self._pubs, one)
        self._unheard: list[str] = []
        self._published = 0
        self._error = ''
        self._timer = node.create_timer(ramp_period, contained(self._on_timer, self._fail))

    @property
    def frame(self) -> str:
        """Return the name of the controller's frame, in which every value is published."""
        return self._frame

    def push(self, commands: Sequence[FingerCommand], now: float) -> None:
        """
        Take the planned fingertip gains and publish the next ramp step.

        :param commands: per-finger commands (K_f, D_f in the base frame, SI).
        :param now: node clock, s.
        """
        R = None if self._rotation is None else np.asarray(self._rotation(self._frame), float)
        for c in commands:
            if c.finger not in self._pubs:
                continue
            K = c.fingertip_stiffness if R is None else to_frame(c.fingertip_stiffness, R)
            D = c.fingertip_damping if R is None else to_frame(c.fingertip_damping, R)
            if self._format == 'diagonal':
                norm = float(np.linalg.norm(K))
                off = float(np.linalg.norm(K - np.diag(np.diag(K))))
                self._diagonal_error[c.finger] = off / norm if norm > 0.0 else 0.0
                K, D = np.diag(K).copy(), np.diag(D).copy()
            self._ramps.set_target(c.finger, K, D)
        self._activate_heard(now)
        self._send(now)

    def _activate_heard(self, now: float) -> bool:
        """Start the ramps whose controllers listen (:meth:`FingerRamps.activate_heard`)."""
        started, self._unheard = self._ramps.activate_heard(
            self._finger_pubs, self._unit, self._initial, now)
        return started

    def _send(self, now: float) -> None:
        for f, g in self._ramps.advance(now).items():
            for kind, pub, msg in self._pubs[f]:
                G = g.stiffness if kind == 'stiffness' else g.damping
                scale = self._k_scale if kind == 'stiffness' else self._d_scale
                data = scale * np.asarray(G).reshape(-1)
                if self._format == 'diagonal':
                    rot = self._k_rot if kind == 'stiffness' else self._d_rot
                    data = np.concatenate([data, np.full(3, scale * rot)])
                msg.data = [float(x) for x in data]
                pub.publish(msg)
                self._published += 1

    def _on_timer(self) -> None:
        now = now_seconds(self._node)
        # every tick: a ramp starts once its controller listens, and starts again from the
        # gains in force after its controller went away (a restart)
        if self._activate_heard(now) or self._ramps.ramping:
            self._send(now)
        if self._error.startswith(TIMER_FAILED):  # a tick that did not raise: it clears
            self._error = ''

    def _fail(self, reason: str) -> None:
        self._error = f'{TIMER_FAILED}: {reason}'

    def status(self) -> AdapterStatus:
        """Return the adapter's state (with the diagonal format's dropped coupling)."""
        values = [('frame', self._frame), ('format', self._format),
                  ('messages published', str(self._published))]
        values += [(f'diagonal error {f}', f'{100 * e:.1f} %')
                   for f, e in self._diagonal_error.items()]
        if self._error:
            return AdapterStatus(self.name, 2, self._error, tuple(values))
        if self._unheard:
            return AdapterStatus(self.name, 1, UNHEARD + ', '.join(self._unheard),
                                 tuple(values))
        msg = ('ramping towards the planned gains' if self._ramps.ramping
               else 'gains published' if self._published else WAITING)
        return AdapterStatus(self.name, 0, msg, tuple(values))

    def close(self) -> None:
        """Destroy the publishers and the timer."""
        self._node.destroy_timer(self._timer)
        for pubs in self._pubs.values():
            for _, pub, _ in pubs:
                self._node.destroy_publisher(pub)


__all__ = ['CartesianAdapter', 'FORMATS', 'to_frame', 'UNITS']
