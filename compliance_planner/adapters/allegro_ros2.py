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
Adapter ``allegro_ros2``: per-joint P and D gains as parameters of the Allegro ROS 2 driver.

The driver's hardware node declares ``p_gain/<Finger>/<joint>`` and ``d_gain/<Finger>/<joint>``
(doubles), joints ``ah_joint<F><J>`` with F = 0 thumb, 1 index, 2 middle, 3 ring and J = 0..3
from base to tip, and applies a change from its on-set callback. One job: read the gains in
force (GetParameters), then send the ramped diagonal gains (SetParameters), asynchronously
(``call_async``; never blocks the node), at most ``rate`` calls per second on average (on a
schedule of one call per period, so that a tick a little early does not skip a period) and
one call in flight, and check each ``SetParametersResult.successful``.

Parameters (``output.allegro_ros2.*``; the joint names come from ``output.joint_map``):

- ``node``: the driver's node (default ``/dev_ah_v4``); services ``<node>/get_parameters``
  and ``<node>/set_parameters``.
- ``p_gain_name``, ``d_gain_name``: name templates, default ``p_gain/{finger}/{joint}`` and
  ``d_gain/{finger}/{joint}``; placeholders ``{finger}`` (label from ``finger_labels``),
  ``{joint}`` (driver joint name), ``{finger_digit}``, ``{joint_digit}``.
- ``finger_labels``: label per finger digit, default ``[Thumb, Index, Middle, Ring]``.
- ``stiffness_scale``, ``damping_scale``: driver units per SI unit (see ``UNITS``).
- ``rate``: largest number of SetParameters calls per second (default 5.0).
- ``timeout``: s after which an unanswered call is dropped and reported (default 2.0).
"""

from typing import Mapping, Sequence

from compliance_planner.adapters import (
    AdapterStatus, allegro_digits, contained, FingerCommand, FingerRamps, FollowsJointLimits,
    joint_bounds, JointMap, now_seconds, positive_parameter, WAITING,
)
from compliance_planner.errors import InputError
from compliance_planner.parameters import timer_period_s
import numpy as np
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters

#: The unit conversion of this adapter: sent = scale * SI. The driver does not state its
#: units; calibrate the scales on your hand (docs/damping_and_adapters.md).
UNITS = {
    'stiffness': 'output.allegro_ros2.stiffness_scale * N*m/rad (default 1.0, uncalibrated)',
    'damping': 'output.allegro_ros2.damping_scale * N*m*s/rad (default 1.0, uncalibrated)',
}

DEFAULT_FINGER_LABELS = ('Thumb', 'Index', 'Middle', 'Ring')


class AllegroRos2Adapter(FollowsJointLimits):
    """Set the Allegro ROS 2 driver's p_gain/d_gain parameters from the planned gains."""

    name = 'allegro_ros2'

    def __init__(self, node, values: Mapping[str, object],
                 fingers: Mapping[str, Sequence[str]]) -> None:
        """
        Create the service clients, the ramps and the rate timer.

        :param node: the planner's rclpy Node.
        :param values: flat parameters (``output.*``, ``limits.*``).
        :param fingers: finger -> its planner joint names.
        :raises InputError: for a joint without a driver name, a driver name that is not
            ``...joint<F><J>``, or a bad template or scale.
        """
        pre = 'output.allegro_ros2.'
        self._node = node
        hand_joints = [j for js in fingers.values() for j in js]
        jmap = JointMap.from_parameters(values, hand_joints)
        labels = tuple(values.get(pre + 'finger_labels') or DEFAULT_FINGER_LABELS)
        p_tmpl = str(values.get(pre + 'p_gain_name') or 'p_gain/{finger}/{joint}')
        d_tmpl = str(values.get(pre + 'd_gain_name') or 'd_gain/{finger}/{joint}')
        self._k_scale = positive_parameter(values, pre + 'stiffness_scale', 1.0)
        self._d_scale = positive_parameter(values, pre + 'damping_scale', 1.0)
        self._period = timer_period_s(positive_parameter(values, pre + 'rate', 5.0))
        self._timeout = positive_parameter(values, pre + 'timeout', 2.0)
        target = str(values.get(pre + 'node') or '/dev_ah_v4').rstrip('/')
        self._target = target
        # per finger: the (p name, d name) of each of its joints, in the finger's order
        self._names: dict[str, list[tuple[str, str]]] = {}
        for f, joints in fingers.items():
            names = []
            for j in joints:
                dj = jmap.to_driver(j)
                fd, jd = allegro_digits(dj)
                if fd >= len(labels):
                    raise InputError(pre + 'finger_labels', f'no label for finger digit {fd} '
                                                            f'of {dj!r}')
                fields = {'finger': labels[fd], 'joint': dj, 'finger_digit': fd,
                          'joint_digit': jd}
                try:
                    names.append((p_tmpl.format(**fields), d_tmpl.format(**fields)))
                except (KeyError, IndexError, ValueError) as exc:
                    raise InputError(pre + 'p_gain_name', f'bad template: {exc}') from None
            self._names[f] = names
        # one call moves the gains by at most the rate limits times the call period, however
        # long ago the last call (or the read of the gains in force) was
        self._fingers = dict(fingers)
        self._ramps = FingerRamps(joint_bounds(values, fingers), max_dt=self._period)
        self._get = node.create_client(GetParameters, f'{target}/get_parameters')
        self._set = node.create_client(SetParameters, f'{target}/set_parameters')
        self._future = None
        self._future_names: list[tuple[str, float]] = []
        self._sent_at = -np.inf
        # when the next call may go: one period after the one before on schedule, so that a
        # timer tick a little early (jitter) does not skip a whole period
        self._due = -np.inf
        self._last_sent: dict[str, float] = {}
        # (kind, message) of the last failures: 'set' for a set the driver refused or
        # answered wrongly (cleared by a set it takes), 'call' for the others (no answer, a
        # failed call, a read it could not answer in full: cleared by any full answer)
        self._failures: list[tuple[str, str]] = []
        self._calls = 0
        self._accepted = 0
        self._state = 'waiting for the driver'
        # at least once per timeout, so that an unanswered call is reported even when the
        # rate is lower than that and no plan pushes
        self._timer = node.create_timer(min(self._period, self._timeout),
                                        contained(self._on_timer, self._fail))
        self._on_get = contained(self._on_get_done, self._fail)
        self._on_set = contained(self._on_set_done, self._fail)

    # --- names ------------------------------------------------------------------------

    @property
    def parameter_names(self) -> dict[str, list[tuple[str, str]]]:
        """Return finger -> [(p_gain name, d_gain name)] per joint, finger joint order."""
        return {f: list(v) for f, v in self._names.items()}

    # --- flow -------------------------------------------------------------------------

    def push(self, commands: Sequence[FingerCommand], now: float) -> None:
        """
        Take the planned diagonal gains; send now if the rate allows, else from the timer.

        :param commands: per-finger commands (SI, planner joint order).
        :param now: node clock, s.
        """
        for c in commands:
            self._ramps.set_target(c.finger, c.joint_stiffness_diagonal,
                                   c.joint_damping_diagonal)
        self._tick(now)

    def _on_timer(self) -> None:
        self._tick(now_seconds(self._node))

    def _tick(self, now: float) -> None:
        if now < self._sent_at:
            # the clock went back (a sim-time reset): count the period and the answer's
            # timeout from now, or nothing would be sent, nor time out, until it is back there
            self._sent_at = now - self._period
            self._due = now
        if self._future is not None:
            if not self._future.done() and now - self._sent_at > self._timeout:
                self._future.cancel()
                self._fail(f'{self._target}: no answer within {self._timeout:g} s')
                self._future = None
                self._lost()
            else:
                return
        if now < self._due - 0.25 * self._period:  # (a tick may come a little early)
            return
        if not self._ramps.fingers or not all(self._ramps.ramp(f).active
                                              for f in self._ramps.fingers):
            self._read_gains_in_force(now)
            return
        if not self._set.service_is_ready():  # gone (a restart?): its gains are unknown
            self._lost('waiting for the driver')
            return
        gains = self._ramps.advance(now)
        params = []
        for f, g in gains.items():
            for (p_name, d_name), k, d in zip(self._names[f], g.stiffness, g.damping):
                params.append((p_name, float(self._k_scale * k)))
                params.append((d_name, float(self._d_scale * d)))
        changed = [(n, v) for n, v in params if self._last_sent.get(n) != v]
        if not changed:
            return
        req = SetParameters.Request()
        req.parameters = [Parameter(name=n, value=ParameterValue(
            type=ParameterType.PARAMETER_DOUBLE, double_value=v)) for n, v in changed]
        self._send(self._set, req, changed, self._on_set, now)

    def _read_gains_in_force(self, now: float) -> None:
        if not self._get.service_is_ready():
            self._state = 'waiting for the driver'
            return
        names = [n for f in self._ramps.fingers for pair in self._names[f] for n in pair]
        req = GetParameters.Request()
        req.names = names
        self._state = 'reading the gains in force'
        self._send(self._get, req, [(n, 0.0) for n in names], self._on_get, now)

    def _send(self, client, req, names, done, now: float) -> None:
        self._future_names = names
        self._sent_at = now
        # the next one period after this one's due time, which keeps rate calls per second
        # on average however the ticks jitter (a tick may come a quarter period early), and
        # at least three quarters of a period from now: after a pause no second call follows
        # at once, and calls are never closer than half a period
        self._due = max(self._due + self._period, now + 0.75 * self._period)
        self._calls += 1
        self._future = client.call_async(req)
        self._future.add_done_callback(done)

    def _result(self, future):
        self._future = None
        if future.cancelled():
            return None
        exc = future.exception()
        if exc is not None:
            self._fail(f'{self._target}: call failed: {exc}')
            return None
        return future.result()

    def _on_get_done(self, future) -> None:
        res = self._result(future)
        if res is None:
            return
        names = [n for n, _ in self._future_names]
        if len(res.values) != len(names):
            # an rclpy node answers nothing at all when one name is not declared
            self._fail(f'{self._target}: asked {len(names)} gain parameters, got '
                       f'{len(res.values)}: it does not declare all of them (e.g. '
                       f'{names[0]!r}); check output.allegro_ros2.p_gain_name, d_gain_name '
                       'and the joint map')
            return
        by_name = {}
        for n, v in zip(names, res.values):
            if v.type != ParameterType.PARAMETER_DOUBLE:
                self._fail(f'{self._target}: no double parameter {n!r} (type {v.type}); '
                           'check output.allegro_ros2.p_gain_name and the joint map')
                return
            by_name[n] = v.double_value
        bad = [f'{n} = {v:g}' for n, v in by_name.items() if not (np.isfinite(v) and v >= 0.0)]
        if bad:  # no ramp can start from them: read again at the rate until they are usable
            self._fail(f'{self._target}: gains in force that are not finite and >= 0 ('
                       + ', '.join(bad[:4]) + (', ...' if len(bad) > 4 else '')
                       + '): nothing is sent until the driver holds usable gains')
            return
        now = now_seconds(self._node)
        for f in self._ramps.fingers:
            k = np.array([by_name[p] for p, _ in self._names[f]]) / self._k_scale
            d = np.array([by_name[q] for _, q in self._names[f]]) / self._d_scale
            self._ramps.activate(f, k, d, now)
        self._last_sent.update(by_name)
        # the driver answers in full again: a timeout or failed call before is over (a
        # refused set is not: it stays until a set goes through)
        self._failures = [(k, m) for k, m in self._failures if k == 'set']
        self._state = 'active'

    def _lost(self, state: str | None = None) -> None:
        """
        Forget the gains in force: the next call reads them again, and the ramp starts there.

        After a set that did not get through (no driver, no answer, a rejection, an answer
        that does not match the request), the driver
        holds other gains than the ramp's: a ramp that went on would send them a step once it
        is back (the ramp's whole way so far), and one that a restarted driver's factory
        gains replaced would never be sent again (only changes are sent).
        """
        self._ramps.deactivate()
        self._last_sent.clear()
        if state is not None:
            self._state = state

    def _on_set_done(self, future) -> None:
        res = self._result(future)
        if res is None:
            self._lost()
            return
        sent = self._future_names
        if len(res.results) != len(sent):
            self._fail(f'{self._target}: sent {len(sent)} parameters, got '
                       f'{len(res.results)} results', 'set')
            self._lost()
            return
        bad = []
        for (n, v), r in zip(sent, res.results):
            if r.successful:
                self._last_sent[n] = v
                self._accepted += 1
            else:
                bad.append(f'{n} = {v:g}' + (f' ({r.reason})' if r.reason else ''))
        if bad:
            self._fail(f'{self._target} rejected {len(bad)} of {len(sent)}: ' + '; '.join(bad),
                       'set')
            self._lost()
        else:
            self._failures.clear()
            self._state = 'active'

    def _fail(self, message: str, kind: str = 'call') -> None:
        self._failures = (self._failures + [(kind, message)])[-5:]
        self._state = 'error'

    # --- status -----------------------------------------------------------------------

    def status(self) -> AdapterStatus:
        """Return the adapter's state; failures name the parameters and the driver's reason."""
        values = (('driver node', self._target), ('calls', str(self._calls)),
                  ('parameters accepted', str(self._accepted)),
                  ('units', f'p x{self._k_scale:g}, d x{self._d_scale:g} (uncalibrated '
                            'unless set)'))
        if self._failures:
            return AdapterStatus(self.name, 2, self._failures[-1][1], values)
        if self._state != 'active':
            return AdapterStatus(self.name, 1, self._state, values)
        if self._ramps.ramping:
            return AdapterStatus(self.name, 0, 'ramping towards the planned gains', values)
        if not self._accepted:
            return AdapterStatus(self.name, 0, WAITING, values)
        return AdapterStatus(self.name, 0, 'gains set', values)

    def close(self) -> None:
        """Destroy the clients and the timer."""
        self._node.destroy_timer(self._timer)
        self._node.destroy_client(self._get)
        self._node.destroy_client(self._set)


__all__ = ['AllegroRos2Adapter', 'DEFAULT_FINGER_LABELS', 'UNITS']
