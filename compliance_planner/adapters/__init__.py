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
Adapters that push the planned gains into real hand stacks (``output.adapter``).

This module holds what every adapter shares and imports no ROS: the per-finger command
(:class:`FingerCommand`, SI units, base frame), the joint-name map between the planner's
URDF names and a driver's names (:class:`JointMap`), the bounds of the way out
(:func:`joint_bounds_from_parameters`) and the factory :func:`make_adapters`. Each adapter
lives in its own module, has one job, and declares its unit conversion in ``UNITS``:

- :mod:`.ros2_control`: Float64MultiArray gains in a controller's joint order.
- :mod:`.allegro_ros2`: ``p_gain/<Finger>/<joint>`` parameters of the Allegro ROS 2 driver,
  through its SetParameters service (asynchronous, rate limited, answers checked).
- :mod:`.leap`: the closest scalar kP/kD of the LEAP hand node (a recommendation).
- :mod:`.cartesian`: fingertip stiffness/damping for Cartesian finger impedance controllers.

Every adapter takes the planner's rclpy Node and its parameters (flat ``output.*`` names, as
rclpy gives them) and exposes ``push(commands, now)`` (call after each plan; never blocks),
``status()`` (a diagnostic-ready :class:`AdapterStatus`) and ``close()``. Each commanding
adapter (ros2_control, allegro_ros2, cartesian) keeps one
:class:`~compliance_planner.gain_safety.GainRamp` per finger: the gains it sends never step.
leap publishes a recommendation (for its launch file), not a command: it is not ramped.
"""

from dataclasses import dataclass
import math
import re
from typing import Callable, Iterable, Mapping, Protocol, Sequence

from compliance_planner.errors import CompliancePlannerError, InputError, ShapeError
from compliance_planner.gain_safety import GainBounds, GainRamp, SafeGains
from compliance_planner.spatial import FloatArray
import numpy as np

#: Adapter names accepted in ``output.adapter``.
ADAPTER_NAMES = ('ros2_control', 'allegro_ros2', 'leap', 'cartesian')


@dataclass(frozen=True)
class FingerCommand:
    """
    What the planner wants one finger to run, in SI units.

    :ivar finger: finger name.
    :ivar joints: the planner's joint names (URDF), order of the rows and columns.
    :ivar joint_stiffness: K_theta, shape (n, n), N*m/rad.
    :ivar joint_damping: D_theta, shape (n, n), N*m*s/rad.
    :ivar joint_stiffness_diagonal: one P gain per joint, shape (n,), N*m/rad.
    :ivar joint_damping_diagonal: one D gain per joint, shape (n,), N*m*s/rad.
    :ivar fingertip_stiffness: K_f, shape (3, 3), base frame, N/m.
    :ivar fingertip_damping: D_f, shape (3, 3), base frame, N*s/m.
    """

    finger: str
    joints: tuple[str, ...]
    joint_stiffness: FloatArray
    joint_damping: FloatArray
    joint_stiffness_diagonal: FloatArray
    joint_damping_diagonal: FloatArray
    fingertip_stiffness: FloatArray
    fingertip_damping: FloatArray

    @staticmethod
    def from_outputs(output, damping) -> 'FingerCommand':
        """
        Combine a node finger output and its damping into a command.

        :param output: an object with ``finger``, ``joint_names``, ``stiffness`` (K_f),
            ``joint_stiffness`` and ``joint_stiffness_diagonal`` (the node's FingerOutput).
        :param damping: an object with ``joint_damping``, ``joint_damping_diagonal`` and
            ``fingertip_damping`` (:class:`~compliance_planner.damping.FingerDamping`).
        :return: the command.
        """
        return FingerCommand(
            finger=output.finger, joints=tuple(output.joint_names),
            joint_stiffness=np.asarray(output.joint_stiffness, dtype=float),
            joint_damping=np.asarray(damping.joint_damping, dtype=float),
            joint_stiffness_diagonal=np.asarray(output.joint_stiffness_diagonal, dtype=float),
            joint_damping_diagonal=np.asarray(damping.joint_damping_diagonal, dtype=float),
            fingertip_stiffness=np.asarray(output.stiffness, dtype=float),
            fingertip_damping=np.asarray(damping.fingertip_damping, dtype=float))


#: An adapter's status before it has sent any gains (no plan yet, or none for its fingers).
WAITING = 'waiting for the first plan (no gains sent yet)'
#: The start of an adapter's ERROR after its ramp timer raised (the next tick that does not
#: clears it: ros2_control, cartesian).
TIMER_FAILED = 'ramp timer failed'


@dataclass(frozen=True)
class AdapterStatus:
    """
    An adapter's state for the diagnostics (level as in diagnostic_msgs: 0 OK, 1 WARN, 2 ERROR).

    :ivar name: adapter name.
    :ivar level: 0, 1 or 2.
    :ivar message: one sentence; for WARN and ERROR the reason.
    :ivar values: (key, value) pairs.
    """

    name: str
    level: int
    message: str
    values: tuple[tuple[str, str], ...] = ()


class Adapter(Protocol):
    """
    What the node calls on every adapter.

    An adapter whose bounds come from ``limits.*`` (allegro_ros2, ros2_control) also has
    ``update_limits(values)``, which the node calls after a parameter change, and
    ``limits_problem(values)``, which its on-set callback asks first.
    """

    name: str

    def push(self, commands: Sequence[FingerCommand], now: float) -> None:
        """Take the latest commands (node clock, s); send now or later, never block."""

    def status(self) -> AdapterStatus:
        """Return the adapter's state."""

    def close(self) -> None:
        """Destroy the adapter's publishers, clients and timers."""


@dataclass(frozen=True)
class JointMap:
    """
    The planner's joint names and a driver's, pairwise, in the driver's order.

    :ivar planner: planner (URDF) joint names, shape (m,).
    :ivar driver: the driver's names of the same joints, shape (m,).
    """

    planner: tuple[str, ...]
    driver: tuple[str, ...]

    def __post_init__(self) -> None:
        """Check that the two lists pair up."""
        if len(self.planner) != len(self.driver):
            raise ShapeError('output.joint_map.driver', f'{len(self.planner)} names',
                             f'{len(self.driver)} names')
        for what, names in (('planner', self.planner), ('driver', self.driver)):
            if len(set(names)) != len(names):
                dup = sorted({n for n in names if names.count(n) > 1})
                raise InputError(f'output.joint_map.{what}', f'names a joint twice: {dup}')

    @staticmethod
    def identity(joints: Sequence[str]) -> 'JointMap':
        """Return the map that keeps the planner's names and order."""
        return JointMap(tuple(joints), tuple(joints))

    @staticmethod
    def from_parameters(values: Mapping[str, object], hand_joints: Sequence[str]) -> 'JointMap':
        """
        Read ``output.joint_map.planner`` / ``.driver``; both empty = the planner's names.

        :param values: flat parameters.
        :param hand_joints: every finger joint of the hand, hand order.
        :return: the map.
        :raises InputError: for a planner name that is not a finger joint.
        """
        planner = tuple(values.get('output.joint_map.planner') or ())
        driver = tuple(values.get('output.joint_map.driver') or ())
        if not planner and not driver:
            return JointMap.identity(hand_joints)
        m = JointMap(planner, driver)
        unknown = [j for j in planner if j not in hand_joints]
        if unknown:
            raise InputError('output.joint_map.planner', f'not finger joints of the hand: '
                                                         f'{unknown}')
        return m

    def to_driver(self, joint: str) -> str:
        """
        Return the driver's name of a planner joint.

        :raises InputError: for a joint outside the map.
        """
        try:
            return self.driver[self.planner.index(joint)]
        except ValueError:
            raise InputError('output.joint_map', f'no driver name for joint {joint!r}') from None


#: ``ah_joint<finger digit><joint digit>`` and the like (optional prefix).
_DIGITS = re.compile(r'joint(\d)(\d)$')


def allegro_digits(driver_joint: str) -> tuple[int, int]:
    """
    Return (finger digit, joint digit) of an Allegro ROS 2 joint name such as ``ah_joint10``.

    :param driver_joint: e.g. ``ah_joint10`` (index finger, base joint) or ``joint33``.
    :return: e.g. (1, 0).
    :raises InputError: for a name that does not end in ``joint<d><d>``.
    """
    m = _DIGITS.search(driver_joint)
    if m is None:
        raise InputError('output.joint_map.driver',
                         f'{driver_joint!r} is not an Allegro ROS 2 joint name (joint<F><J>)')
    return int(m.group(1)), int(m.group(2))


def _param(values: Mapping[str, object], name: str, default):
    value = values.get(name, default)
    return default if value is None else value


def positive_parameter(values: Mapping[str, object], name: str, default: float, *,
                       zero: bool = False) -> float:
    """
    Return a scale, rate, timeout or gain parameter: finite and > 0 (``default`` when unset).

    :param zero: 0 is allowed too (a gain).
    :raises InputError: naming the parameter, for a negative or a non-finite value, or 0.
    """
    value = values.get(name)
    value = default if value is None else float(value)
    if not math.isfinite(value) or value < 0.0 or (value == 0.0 and not zero):
        raise InputError(name, f'must be finite and {">=" if zero else ">"} 0, got {value}')
    return value


def initial_gains(values: Mapping[str, object], prefix: str, adapter: str
                  ) -> tuple[float, float]:
    """
    Return an adapter's (initial_stiffness, initial_damping): the gains in force before it.

    A controller fed by a topic cannot be read back, so its gains before the first command
    (its configured defaults) must be given: the ramp starts there. No default is safe (0
    would make the hand limp for the ramp's first steps, any other value a step), so a value
    not set (-1, the schema's default, or absent) is refused.

    :param values: node parameters.
    :param prefix: the adapter's parameter prefix, e.g. ``output.ros2_control.``.
    :param adapter: the adapter's name, for the message.
    :raises InputError: naming the parameters not set.
    """
    out, missing = [], []
    for name in ('initial_stiffness', 'initial_damping'):
        v = values.get(prefix + name)
        v = -1.0 if v is None else float(v)
        if not v >= 0.0:
            missing.append(prefix + name)
        out.append(v)
    if missing:
        raise InputError(', '.join(missing),
                         f"required with the {adapter} adapter: the controller's gains before "
                         'the first command (its configured defaults), where the ramp starts; '
                         'a topic cannot be read back, and a wrong value is a step on '
                         'activation (0 only for a controller that starts with zero gains)')
    return out[0], out[1]


def joint_bounds_from_parameters(values: Mapping[str, object], finger: str, n: int
                                 ) -> GainBounds:
    """
    Read the way-out bounds of a finger's joint gains.

    ``output.safety.<finger>.{stiffness_min, stiffness_max, damping_min, damping_max}``
    (1 or n values; stiffness_max defaults to ``limits.<finger>.joint_stiffness_max``) and
    ``output.safety.{stiffness_rate_max, damping_rate_max}`` (per second; 0 or empty = none).

    :param values: flat parameters.
    :param finger: finger name.
    :param n: its number of joints.
    :return: the bounds.
    """
    pre = f'output.safety.{finger}.'
    k_max = values.get(pre + 'stiffness_max') or values.get(f'limits.{finger}.joint_stiffness_max')

    def rate(name: str):
        v = np.asarray(_param(values, 'output.safety.' + name, 0.0) or 0.0, dtype=float)
        return np.where(v > 0.0, v, np.inf)

    return GainBounds.create(
        n, stiffness_min=_param(values, pre + 'stiffness_min', 0.0) or 0.0,
        stiffness_max=k_max if k_max is not None and len(np.atleast_1d(k_max)) else np.inf,
        damping_min=_param(values, pre + 'damping_min', 0.0) or 0.0,
        damping_max=values.get(pre + 'damping_max') or np.inf,
        stiffness_rate_max=rate('stiffness_rate_max'), damping_rate_max=rate('damping_rate_max'))


def joint_bounds(values: Mapping[str, object], fingers: Mapping[str, Sequence[str]]
                 ) -> dict[str, GainBounds]:
    """Return finger -> :func:`joint_bounds_from_parameters` for fingers -> their joints."""
    return {f: joint_bounds_from_parameters(values, f, len(js)) for f, js in fingers.items()}


class FollowsJointLimits:
    """
    What the adapters whose bounds default to ``limits.*`` share: following the limits.

    ``update_limits`` takes them; ``limits_problem`` checks parameters before they are set.

    The adapter keeps its :class:`FingerRamps` as ``_ramps`` and its fingers' joints as
    ``_fingers``.
    """

    name: str
    _ramps: 'FingerRamps'
    _fingers: Mapping[str, Sequence[str]]

    def update_limits(self, values: Mapping[str, object]) -> None:
        """
        Take the limits set at run time: ``limits.<finger>.joint_stiffness_max``.

        It bounds the gains sent unless ``output.safety.<finger>.stiffness_max`` is set; a
        gain in force above a lowered limit drops to it with the next call, not by the rate.
        """
        self._ramps.set_bounds(joint_bounds(values, self._fingers))

    def limits_problem(self, values: Mapping[str, object]) -> str | None:
        """
        Return why these parameters give this adapter no valid bounds, or None.

        The node's on-set callback refuses such a change (a ``limits.<finger>.
        joint_stiffness_max`` lowered below ``output.safety.<finger>.stiffness_min``, say)
        instead of accepting it and failing in :meth:`update_limits`.
        """
        for finger, joints in self._fingers.items():
            try:
                joint_bounds_from_parameters(values, finger, len(joints))
            except CompliancePlannerError as exc:
                return (f'adapter {self.name}, finger {finger}: {exc} (its joint gains are '
                        f'bounded by output.safety.{finger}.*, whose stiffness_max defaults '
                        f'to limits.{finger}.joint_stiffness_max)')
        return None


class FingerRamps:
    """
    One :class:`~compliance_planner.gain_safety.GainRamp` per finger, with its latest target.

    Adapters call :meth:`set_target` on each push and :meth:`advance` whenever they send
    (after each push, and from a timer while :attr:`ramping`), so a ramp keeps moving when
    the planner publishes only on input.
    """

    def __init__(self, bounds: Mapping[str, GainBounds], *, max_dt: float = math.inf) -> None:
        """
        Create inactive ramps.

        :param bounds: finger -> its bounds (in the adapter's gain space, SI).
        :param max_dt: the period of the adapter's ramp timer, s (``GainRamp``'s ``max_dt``):
            a target after a pause starts a ramp, not a step.
        """
        self._ramps = {f: GainRamp(b, max_dt=max_dt) for f, b in bounds.items()}
        self._targets: dict[str, tuple[FloatArray, FloatArray]] = {}
        self._last: dict[str, SafeGains] = {}

    @property
    def fingers(self) -> tuple[str, ...]:
        """Return the fingers."""
        return tuple(self._ramps)

    def ramp(self, finger: str) -> GainRamp:
        """Return a finger's ramp."""
        return self._ramps[finger]

    def set_bounds(self, bounds: Mapping[str, GainBounds]) -> None:
        """Take new bounds for the fingers named (:meth:`GainRamp.set_bounds`)."""
        for f, b in bounds.items():
            if f in self._ramps:
                self._ramps[f].set_bounds(b)

    def activate(self, finger: str, stiffness: FloatArray, damping: FloatArray, now: float
                 ) -> None:
        """Start a finger's ramp from the gains in force."""
        self._last[finger] = self._ramps[finger].activate(stiffness, damping, now)

    def deactivate(self, *fingers: str) -> None:
        """Forget the gains in force of these fingers (none named: all); they activate again."""
        for f in fingers or tuple(self._ramps):
            self._ramps[f].deactivate()
            self._last.pop(f, None)

    def activate_heard(self, publishers: Mapping[str, Sequence], unit: Mapping[str, FloatArray],
                       initial: tuple[float, float], now: float) -> tuple[bool, list[str]]:
        """
        Start the ramp of each finger with a target once every topic it is sent on is heard.

        For the topic adapters: a topic keeps no message, so a ramp started before its
        controller listens would reach it as a step (its first message the ramp's end). A
        started ramp whose topics all lose every subscription (the controller went away: a
        restart, a respawn) is stopped: the controller comes back with its configured gains,
        so its ramp starts again from ``initial`` once it listens, instead of sending it the
        ramp's position (a step).

        :param publishers: finger -> the publishers it is sent on.
        :param unit: finger -> the gains' shape of ones (a diagonal) or identity (a matrix).
        :param initial: (initial_stiffness, initial_damping): the gains in force.
        :param now: time, s.
        :return: (whether a ramp started, the topics no subscription listens to yet).
        """
        started, waiting = False, set()
        k0, d0 = initial
        for f in self._targets:
            topics = unheard(publishers[f])
            if self._ramps[f].active:
                # its controller went away: it comes back with its own gains (only when every
                # topic of the finger lost its readers: with layout separate a ramp started
                # again for a restarted damping controller would step the stiffness one down)
                if topics and len(topics) == len(publishers[f]):
                    self.deactivate(f)
                    waiting.update(topics)
                continue
            if topics:
                waiting.update(topics)
                continue
            self.activate(f, k0 * unit[f], d0 * unit[f], now)
            started = True
        return started, sorted(waiting)

    def set_target(self, finger: str, stiffness: FloatArray, damping: FloatArray) -> None:
        """Set a finger's target (SI); it is followed on the next :meth:`advance`."""
        if finger in self._ramps:
            self._targets[finger] = (np.asarray(stiffness, float), np.asarray(damping, float))

    @property
    def ramping(self) -> bool:
        """Return True while an active finger has not reached its target."""
        return any(g.ramping for g in self._last.values())

    def advance(self, now: float) -> dict[str, SafeGains]:
        """
        Step every active finger that has a target; inactive ones are left out.

        :param now: time, s.
        :return: finger -> the gains to send (also the last gains of fingers without target).
        """
        for f, (k, d) in self._targets.items():
            if self._ramps[f].active:
                self._last[f] = self._ramps[f].step(k, d, now)
        return dict(self._last)

    def last(self) -> dict[str, SafeGains]:
        """Return the last gains let out, per finger."""
        return dict(self._last)


#: The status of a topic adapter whose controller does not listen yet (topics appended).
UNHEARD = ('no controller subscribes yet (its ramp starts from initial_stiffness / '
           'initial_damping when one does): ')


def unheard(publishers: Iterable) -> list[str]:
    """Return the topics of these publishers that no subscription is matched to."""
    return [pub.topic_name for pub in publishers if not pub.get_subscription_count()]


def contained(callback: Callable[..., None], fail: Callable[[str], None]
              ) -> Callable[..., None]:
    """
    Return ``callback`` with any exception it raises given to ``fail`` as a reason.

    For an adapter's own timers and service-future callbacks, which the node's guard does not
    wrap: an exception out of a future's done callback ends the process under the
    EventsExecutor (a segmentation fault), and the planner must keep running whatever a
    driver answers.

    :param callback: the timer or done callback.
    :param fail: the adapter's failure report (its status then says ERROR with the reason).
    """
    def run(*args) -> None:
        try:
            callback(*args)
        except Exception as exc:  # noqa: B902 - whatever it is, the node keeps running
            fail(f'{type(exc).__name__}: {exc}')
    return run


def now_seconds(node) -> float:
    """Return the node clock's time, s."""
    return node.get_clock().now().nanoseconds * 1e-9


def adapter_names(values: Mapping[str, object]) -> tuple[str, ...]:
    """
    Return the adapters named in ``output.adapter`` (a list; empty = none).

    :raises InputError: for an unknown or repeated name.
    """
    names = tuple(values.get('output.adapter') or ())
    bad = [a for a in names if a not in ADAPTER_NAMES]
    if bad:
        raise InputError('output.adapter', f'unknown adapter {bad}; expected some of '
                                           f'{", ".join(ADAPTER_NAMES)}')
    if len(set(names)) != len(names):
        raise InputError('output.adapter', f'names an adapter twice: {list(names)}')
    return names


def make_adapters(node, values: Mapping[str, object], fingers: Mapping[str, Sequence[str]], *,
                  frame_rotation=None) -> list:
    """
    Create the adapters named in ``output.adapter``.

    :param node: the planner's rclpy Node.
    :param values: flat parameters (``output.*``, ``limits.*``).
    :param fingers: finger -> its planner joint names, hand order.
    :param frame_rotation: callable ``frame -> R_base_frame`` (3, 3), for the Cartesian
        adapter's controller frame (e.g. ``lambda f: hand.frame_placement(f).rotation``).
    :return: the adapters, in ``output.adapter`` order.
    """
    out = []
    for name in adapter_names(values):
        if name == 'ros2_control':
            from compliance_planner.adapters.ros2_control import Ros2ControlAdapter
            out.append(Ros2ControlAdapter(node, values, fingers))
        elif name == 'allegro_ros2':
            from compliance_planner.adapters.allegro_ros2 import AllegroRos2Adapter
            out.append(AllegroRos2Adapter(node, values, fingers))
        elif name == 'leap':
            from compliance_planner.adapters.leap import LeapAdapter
            out.append(LeapAdapter(node, values, fingers))
        else:
            from compliance_planner.adapters.cartesian import CartesianAdapter
            out.append(CartesianAdapter(node, values, fingers, frame_rotation=frame_rotation))
    return out


__all__ = ['ADAPTER_NAMES', 'Adapter', 'adapter_names', 'AdapterStatus', 'allegro_digits',
           'contained', 'FingerCommand', 'FingerRamps', 'FollowsJointLimits', 'joint_bounds',
           'joint_bounds_from_parameters', 'JointMap',
           'make_adapters', 'now_seconds', 'TIMER_FAILED', 'unheard', 'UNHEARD', 'WAITING']
