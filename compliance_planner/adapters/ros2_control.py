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
Adapter ``ros2_control``: joint gains as std_msgs/Float64MultiArray in a controller's order.

For a forward command controller on a gain command interface (``stiffness``, ``damping``) or
a joint impedance controller's gain topic. One job: order, scale and publish the (ramped)
joint gains.

Parameters (``output.ros2_control.*``):

- ``mode``: ``whole_hand`` (one message) or ``per_finger`` (one per finger).
- ``topic``: topic name; with ``per_finger`` it holds ``{finger}``. Defaults
  ``joint_gain_controller/commands`` and ``{finger}_gain_controller/commands``.
- ``joints``: the controller's joint order, driver names (``output.joint_map.driver``; the
  planner's names when there is no map); empty = the map's order.
- ``layout``: ``stiffness``, ``damping``, ``stiffness_damping`` (all P then all D, the default)
  or ``interleaved`` (P0, D0, P1, D1, ...), for a controller whose gain topic takes both; or
  ``separate``: the stiffness on ``topic`` and the damping on ``damping_topic``, for two stock
  ``forward_command_controller/ForwardCommandController`` (one command interface per joint
  each: it drops a message of any other size). Defaults ``joint_stiffness_controller/
  commands`` and ``joint_damping_controller/commands`` (per finger ``{finger}_...``).
- ``gains``: ``diagonal`` (one value per joint, default) or ``matrix`` (the m x m row-major
  K_theta, then D_theta, over the message's joints; zero between fingers).
- ``stiffness_scale``, ``damping_scale``: controller units per SI unit (see ``UNITS``).
- ``initial_stiffness``, ``initial_damping``: the controller's gains before our first command
  (its configured defaults), SI; the ramp starts there (a topic cannot be read back).
  Required: not set (-1), the adapter refuses to start (:func:`initial_gains`).
"""

from typing import Mapping, Sequence

from compliance_planner.adapters import (
    AdapterStatus, contained, FingerCommand, FingerRamps, FollowsJointLimits, initial_gains,
    joint_bounds, JointMap, now_seconds, positive_parameter, TIMER_FAILED, UNHEARD, WAITING,
)
from compliance_planner.errors import InputError
from compliance_planner.parameters import timer_period_s
import numpy as np
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

#: The unit conversion of this adapter: sent = scale * SI.
UNITS = {
    'stiffness': 'output.ros2_control.stiffness_scale * N*m/rad (default 1.0: N*m/rad)',
    'damping': 'output.ros2_control.damping_scale * N*m*s/rad (default 1.0: N*m*s/rad)',
}

LAYOUTS = ('stiffness', 'damping', 'stiffness_damping', 'interleaved', 'separate')
MODES = ('whole_hand', 'per_finger')
GAIN_FORMS = ('diagonal', 'matrix')


def _choice(values: Mapping[str, object], name: str, default: str, options) -> str:
    value = values.get(name) or default
    if value not in options:
        raise InputError(name, f"expected one of {', '.join(options)}, got {value!r}")
    return str(value)


def pack(k: np.ndarray, d: np.ndarray, layout: str) -> np.ndarray:
    """
    Lay out stiffness and damping in one array.

    :param k: stiffness values (flattened row-major if a matrix).
    :param d: damping values, same size.
    :param layout: one of :data:`LAYOUTS`.
    :return: the data of the message.
    """
    k = np.asarray(k, dtype=float).reshape(-1)
    d = np.asarray(d, dtype=float).reshape(-1)
    if layout == 'stiffness':
        return k
    if layout == 'damping':
        return d
    if layout == 'stiffness_damping':
        return np.concatenate([k, d])
    return np.stack([k, d], axis=1).reshape(-1)


#: The adapter's ERROR while a gain it should send is not finite (withheld).
NON_FINITE = 'non-finite gains were not published'


class Ros2ControlAdapter(FollowsJointLimits):
    """Publish ramped joint gains in a ros2_control controller's joint order."""

    name = 'ros2_control'

    def __init__(self, node, values: Mapping[str, object],
                 fingers: Mapping[str, Sequence[str]]) -> None:
        """
        Create the publishers and the ramps.

        :param node: the planner's rclpy Node.
        :param values: flat parameters (``output.*``, ``limits.*``).
        :param fingers: finger -> its planner joint names.
        :raises InputError: naming the bad parameter.
        """
        pre = 'output.ros2_control.'
        self._node = node
        hand_joints = [j for js in fingers.values() for j in js]
        self._map = JointMap.from_parameters(values, hand_joints)
        self._mode = _choice(values, pre + 'mode', 'whole_hand', MODES)
        self._layout = _choice(values, pre + 'layout', 'stiffness_damping', LAYOUTS)
        self._form = _choice(values, pre + 'gains', 'diagonal', GAIN_FORMS)
        self._k_scale = positive_parameter(values, pre + 'stiffness_scale', 1.0)
        self._d_scale = positive_parameter(values, pre + 'damping_scale', 1.0)
        order = tuple(values.get(pre + 'joints') or self._map.driver)
        unknown = [j for j in order if j not in self._map.driver]
        if unknown:
            raise InputError(pre + 'joints', f'not in output.joint_map.driver: {unknown}')
        # planner joint of each controller joint, and where each lives in its finger
        self._order = order
        owner = {j: f for f, js in fingers.items() for j in js}
        self._slots = []  # (controller joint, finger, index in the finger)
        for dj in order:
            pj = self._map.planner[self._map.driver.index(dj)]
            self._slots.append((dj, owner[pj], list(fingers[owner[pj]]).index(pj)))
        used = {f for _, f, _ in self._slots}
        self._fingers = {f: tuple(js) for f, js in fingers.items() if f in used}
        # the ramp timer's period: a target after a pause ramps from there, never a step
        ramp_period = timer_period_s(float(values.get('output.ramp_rate') or 50.0))
        self._ramps = FingerRamps(joint_bounds(values, self._fingers), max_dt=ramp_period)
        self._initial = initial_gains(values, pre, 'ros2_control')
        prefix = 'joint' if self._mode == 'whole_hand' else '{finger}'
        # (parameter, layout of its messages, default topic) of each topic the adapter feeds
        kinds = ([('topic', 'stiffness', f'{prefix}_stiffness_controller/commands'),
                  ('damping_topic', 'damping', f'{prefix}_damping_controller/commands')]
                 if self._layout == 'separate' else
                 [('topic', self._layout, f'{prefix}_gain_controller/commands')])
        groups = ({'': list(self._slots)} if self._mode == 'whole_hand' else
                  {f: [s for s in self._slots if s[1] == f] for f in self._fingers})
        self._pubs = {}
        for param, layout, default_topic in kinds:
            topic = str(values.get(pre + param) or default_topic)
            if self._mode == 'per_finger' and '{finger}' not in topic:
                raise InputError(pre + param,
                                 f"per_finger needs '{{finger}}' in it, got {topic!r}")
            for key, slots in groups.items():
                name = topic if self._mode == 'whole_hand' else topic.format(finger=key)
                msg = Float64MultiArray()
                labels = ','.join(s[0] for s in slots)
                size = len(self._pack(slots, {}, layout).tolist())
                msg.layout.dim = [MultiArrayDimension(label=f'{layout}:{labels}', size=size,
                                                      stride=size)]
                self._pubs[(key, layout)] = (
                    node.create_publisher(Float64MultiArray, name, 10), msg, slots, layout)
        # each finger's publishers: its ramp starts once every one has a controller
        self._finger_pubs = {f: [pub for pub, _, slots, _ in self._pubs.values()
                                 if any(s[1] == f for s in slots)] for f in self._fingers}
        self._unit = {f: np.ones(len(js)) if self._form == 'diagonal' else np.eye(len(js))
                      for f, js in self._fingers.items()}
        self._unheard: list[str] = []
        self._published = 0
        self._error = ''
        self._timer = node.create_timer(ramp_period, contained(self._on_timer, self._fail))

    def _pack(self, slots, gains, layout: str) -> np.ndarray:
        """
        Return a message's values: the ramped gains of each finger in ``gains``.

        A finger of a whole-hand message that has no ramp yet (no command came for it: its
        damping withheld since the start, say) keeps the gains in force
        (``initial_stiffness`` / ``initial_damping``, as a ramp starts from), not 0.
        """
        m = len(slots)
        k0, d0 = self._initial
        if self._form == 'diagonal':
            k = np.full(m, k0)
            d = np.full(m, d0)
            for a, (_, f, i) in enumerate(slots):
                if f in gains:
                    k[a] = gains[f].stiffness[i]
                    d[a] = gains[f].damping[i]
        else:
            k = np.diag(np.full(m, k0))
            d = np.diag(np.full(m, d0))
            for a, (_, fa, ia) in enumerate(slots):
                for b, (_, fb, ib) in enumerate(slots):
                    if fa == fb and fa in gains:
                        k[a, b] = gains[fa].stiffness[ia, ib]
                        d[a, b] = gains[fa].damping[ia, ib]
        return pack(self._k_scale * k, self._d_scale * d, layout)

    def push(self, commands: Sequence[FingerCommand], now: float) -> None:
        """
        Take the planned gains and publish the next ramp step.

        :param commands: per-finger commands (SI, planner joint order).
        :param now: node clock, s.
        """
        for c in commands:
            if c.finger not in self._fingers:
                continue
            if self._form == 'diagonal':
                self._ramps.set_target(c.finger, c.joint_stiffness_diagonal,
                                       c.joint_damping_diagonal)
            else:
                self._ramps.set_target(c.finger, c.joint_stiffness, c.joint_damping)
        self._activate_heard(now)
        self._send(now)

    def _activate_heard(self, now: float) -> bool:
        """Start the ramps whose controllers listen (:meth:`FingerRamps.activate_heard`)."""
        started, self._unheard = self._ramps.activate_heard(
            self._finger_pubs, self._unit, self._initial, now)
        return started

    def _send(self, now: float) -> None:
        gains = self._ramps.advance(now)
        if not gains:
            return
        withheld = False
        for pub, msg, slots, layout in self._pubs.values():
            if not any(f in gains for _, f, _ in slots):
                continue
            data = self._pack(slots, gains, layout)
            if not np.all(np.isfinite(data)):
                withheld = True
                continue
            msg.data = [float(x) for x in data]
            pub.publish(msg)
            self._published += 1
        if withheld:
            self._error = NON_FINITE
        elif self._error == NON_FINITE:  # gains that went out again: the ERROR clears
            self._error = ''

    def update_limits(self, values: Mapping[str, object]) -> None:
        """
        Take the limits set at run time, and send a gain in force that dropped to them now.

        The node may publish nothing new for a while (``timeouts.on_stale: hold`` with stale
        inputs), and a ramp at rest is not stepped by the timer: without this, the
        controller would keep gains above a lowered limit until the next plan.
        """
        super().update_limits(values)
        if self._ramps.last():
            self._send(now_seconds(self._node))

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
        """Return the adapter's state."""
        values = (('messages published', str(self._published)),
                  ('layout', f'{self._layout} ({self._form})'),
                  ('units', f'stiffness x{self._k_scale:g}, damping x{self._d_scale:g}'))
        if self._error:
            return AdapterStatus(self.name, 2, self._error, values)
        if self._unheard:
            return AdapterStatus(self.name, 1, UNHEARD + ', '.join(self._unheard), values)
        if self._ramps.ramping:
            return AdapterStatus(self.name, 0, 'ramping towards the planned gains', values)
        if not self._published:
            return AdapterStatus(self.name, 0, WAITING, values)
        return AdapterStatus(self.name, 0, 'gains published', values)

    def close(self) -> None:
        """Destroy the publishers and the timer."""
        self._node.destroy_timer(self._timer)
        for pub, _, _, _ in self._pubs.values():
            self._node.destroy_publisher(pub)


__all__ = ['GAIN_FORMS', 'LAYOUTS', 'MODES', 'pack', 'Ros2ControlAdapter', 'UNITS']
