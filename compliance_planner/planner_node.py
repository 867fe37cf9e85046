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
The ``compliance_planner`` ROS 2 node: translation between messages and :class:`PlannerCore`.

Run as ``compliance_planner_node --ros-args --params-file config/allegro_right.yaml``. All the
logic (validation, latest-only inputs, staleness, rate limits, the output guard) is in
:mod:`compliance_planner.node_logic`; this module declares the parameters of
``parameters.yaml``, converts messages (:mod:`compliance_planner.conversions`) and publishes
what :meth:`PlannerCore.step` returns. Topics and parameters: docs/node.md.
"""

import copy
import functools
import json
import os
import signal
import sys
import time
from typing import Callable, Sequence

from compliance_planner.adapters import FingerCommand, make_adapters
import compliance_planner.cdr as cdr
import compliance_planner.conversions as conv
from compliance_planner.damping_outputs import (
    damping_settings, damping_status_key, damping_statuses, DampingOutputs,
)
from compliance_planner.errors import CompliancePlannerError, undecodable
from compliance_planner.node_logic import (
    DiagnosticsPace, ERROR, gain_limits, OK, PlannerCore, STALE, Status, STATUS_PREFIX,
    StatusLog, StepOutput, WARN,
)
from compliance_planner.node_process import loopback_env
import compliance_planner.outputs as outputs
from compliance_planner.parameters import (
    build_core, check_type, core_config, cross_check, descriptor_fields, NODE_NAME,
    parameter_specs, ParameterSpec, timer_period_s, unknown_parameters,
    unknown_parameters_warning, validate_value, with_defaults,
)
from compliance_planner.yaml_file import key_matches, read_yaml, YamlFileError
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseArray, PoseStamped
import numpy as np
from rcl_interfaces.msg import (
    FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult,
)
import rclpy
from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.exceptions import ParameterException, ParameterUninitializedException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.qos import (
    DurabilityPolicy, HistoryPolicy, qos_policy_name_from_kind, QoSProfile, ReliabilityPolicy,
)
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.signals import (
    get_current_signal_handlers_options, SignalHandlerOptions, uninstall_signal_handlers,
)
from rclpy.utilities import remove_ros_args
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

_TYPES = {
    'bool': Parameter.Type.BOOL, 'int': Parameter.Type.INTEGER,
    'double': Parameter.Type.DOUBLE, 'string': Parameter.Type.STRING,
    'bool_array': Parameter.Type.BOOL_ARRAY, 'int_array': Parameter.Type.INTEGER_ARRAY,
    'double_array': Parameter.Type.DOUBLE_ARRAY, 'string_array': Parameter.Type.STRING_ARRAY,
}
_LEVELS = {OK: DiagnosticStatus.OK, WARN: DiagnosticStatus.WARN,
           ERROR: DiagnosticStatus.ERROR, STALE: DiagnosticStatus.STALE}
#: How to start the node (there is no launch wheel: the console script with --ros-args).
USAGE = ('compliance_planner_node --ros-args --params-file PARAMS.yaml [-p NAME:=VALUE ...]')


def _usage() -> str:
    """Return USAGE with the bundled Allegro file as the example (the repo's or installed)."""
    from compliance_planner.demo import default_config
    return f'{USAGE}\n  e.g. PARAMS.yaml = {default_config()} (the bundled Allegro hand)'


HELP = """Plan per-finger stiffness setpoints and joint gains for a desired object stiffness.

Subscribes to contacts, desired_stiffness, desired_stiffness_weights, compliance_frame and
joint_states; publishes fingers/<finger>/{stiffness,joint_stiffness,joint_stiffness_diagonal}
(and the damping topics), ~/achieved_stiffness, ~/markers and /diagnostics. Every topic and
parameter is described in docs/node.md. DDS stays on loopback unless the environment says
otherwise (ROS_AUTOMATIC_DISCOVERY_RANGE, FASTDDS_DEFAULT_PROFILES_FILE); ROS_DOMAIN_ID is the
environment's."""
#: Smallest ellipsoid semi-axis of a marker, m (a zero stiffness stays visible).
MIN_MARKER_RADIUS = outputs.MIN_MARKER_RADIUS


def descriptor_for(spec: ParameterSpec) -> ParameterDescriptor:
    """
    Return the ParameterDescriptor of a schema leaf.

    :param spec: the leaf.
    """
    fields = descriptor_fields(spec)
    d = ParameterDescriptor(name=spec.name, type=_TYPES[spec.param_type].value,
                            description=fields['description'], read_only=fields['read_only'],
                            additional_constraints=fields['additional_constraints'])
    if fields['range'] is not None:
        lo, hi = fields['range']
        if spec.param_type == 'int':
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(lo),
                                                         to_value=float(hi), step=0.0)]
    return d


def _plain_value(value):
    """Return a parameter value as the schema's validators take it (lists, not arrays)."""
    if hasattr(value, 'tolist'):
        return value.tolist()
    return list(value) if isinstance(value, tuple) else value


#: s of steady time after which a /diagnostics held back by DiagnosticsPace goes out even
#: if the node clock stood still (a paused or missing /clock); on a running clock it goes out
#: within 0.1 s of it, with the next step.
PACE_BACKSTOP_S = 1.0


class _FingerPublishers:
    """
    Three publishers of one finger and the encoders of their messages.

    Publishes serialized bytes (:class:`outputs.FingerEncoders`): the same messages as
    :class:`outputs.FingerMessages` would give, without rclpy's per-message conversion.
    """

    def __init__(self, node: Node, finger: str, joints: tuple[str, ...], qos: QoSProfile,
                 names: tuple[str, str, str], published: dict[str, int], on_matched=None):
        """
        Create the publishers; ``on_matched(index)`` runs when topic ``index`` gains readers.

        :param on_matched: called with the topic's index (0-2) when a subscription matches.
        """
        def events(index):
            if on_matched is None:
                return None

            def matched(info):
                if info.current_count_change > 0:
                    on_matched(index)
            return PublisherEventCallbacks(matched=node._guard(matched))

        self.publishers = tuple(
            node.create_publisher(Float64MultiArray, outputs.finger_topic(finger, n), qos,
                                  event_callbacks=events(i))
            for i, n in enumerate(names))
        self._encoders = outputs.FingerEncoders(outputs.rclpy_kit(), joints, serialize_message)
        self._published = published  # resolved topic -> messages published (~/sync)
        self._topics = tuple(pub.topic_name for pub in self.publishers)
        for topic in self._topics:
            published.setdefault(topic, 0)

    def publish(self, cartesian, joint, diagonal, *, every: bool = False) -> None:
        """
        Publish the three messages, each only while its topic has a subscriber.

        A message no subscription is matched to reaches nobody (the outputs are volatile), so
        it is neither encoded nor written; ``every`` publishes all three regardless (the
        recording hooks the publishers and records what they publish).
        """
        enc = self._encoders
        for pub, topic, encoder, value in zip(self.publishers, self._topics,
                                              (enc.cartesian, enc.joint, enc.diagonal),
                                              (cartesian, joint, diagonal)):
            if every or pub.handle.get_subscription_count():
                pub.publish(encoder.encode(value))
                self._published[topic] += 1

    def resend(self, index: int, value) -> None:
        """
        Publish topic ``index`` (0-2) again with ``value``, for a subscriber that just matched.

        Not recorded: the class's ``publish``, not the recording's hook on the instance (the
        offline replay cannot know of subscribers). Counted in ``~/sync``'s ``published``.
        """
        enc = self._encoders
        Publisher.publish(self.publishers[index],
                          (enc.cartesian, enc.joint, enc.diagonal)[index].encode(value))
        self._published[self._topics[index]] += 1


def _naming_the_node(init):
    """Wrap ``__init__``: a start-up error carries the node's full name (``exc.node``)."""
    @functools.wraps(init)
    def wrapper(self, *args, **kwargs):
        try:
            init(self, *args, **kwargs)
        except (CompliancePlannerError, ParameterException) as exc:
            try:
                exc.node = self.get_fully_qualified_name()
            except Exception:  # noqa: B902 - Node.__init__ itself failed: no name to give
                pass
            raise
    return wrapper


class CompliancePlannerNode(Node):
    """
    Plan per-finger stiffness setpoints and joint gains from contacts and a desired stiffness.

    Inputs (relative names): ``contacts`` (PoseArray), ``desired_stiffness`` and
    ``desired_stiffness_weights`` (Float64MultiArray), ``compliance_frame`` (PoseStamped),
    ``joint_states`` (JointState). Outputs: ``fingers/<finger>/{stiffness, joint_stiffness,
    joint_stiffness_diagonal}``, ``fingers/<finger>/{damping, joint_damping,
    joint_damping_diagonal}``, ``~/achieved_stiffness``, ``/diagnostics``, ``~/markers``, the
    adapters' outputs (``output.adapter``) and, with ``record.path``, an MCAP recording.
    """

    @_naming_the_node
    def __init__(self, *, params_files: Sequence[str] = (), **kwargs) -> None:
        """
        Declare the parameters, load the hand and create the topics.

        :param params_files: the command line's ``--params-file`` files: one with no key for
            this node (rcl drops it without a word) stops it, naming the file, before anything
            else is read or made (a recording file, say).
        :param kwargs: passed to rclpy's Node (context, parameter_overrides, cli_args, ...).
        :raises CompliancePlannerError: for invalid parameters (every reason listed) or a bad
            hand model.
        """
        super().__init__(NODE_NAME, **kwargs)
        problem = _unapplied_params_file(params_files, self.get_fully_qualified_name())
        if problem:
            raise CompliancePlannerError(problem)
        base_specs = parameter_specs(())
        self._declare(base_specs['hand.fingers'])
        try:
            fingers = list(self.get_parameter('hand.fingers').value or [])
        except ParameterUninitializedException:
            fingers = []
        if not fingers:
            raise CompliancePlannerError(
                'hand.fingers is not set: start the node with a parameter file, '
                f"{_usage()}; the file's top-level key must be this node's name "
                f'({self.get_fully_qualified_name()}, or its bare name outside a namespace) '
                'or /** (a node started with -r __ns:=... or -r __node:=... needs such a key)')
        self._specs = parameter_specs(fingers)
        # rclpy's overrides (parameter files and -p, by name; no public accessor), checked
        # all at once before rclpy declares them (it stops at the first value out of range)
        overrides = getattr(self, '_parameter_overrides', None) or {}
        # an empty list in a parameter file or -p (name:=[]) reaches rclpy as "not set" (its
        # type cannot be inferred): for an array whose default is empty, that is the default
        given = {name: _plain_value(p.value) for name, p in overrides.items()
                 if name in self._specs and not (
                     p.type_ == Parameter.Type.NOT_SET and self._specs[name].default == []
                     and self._specs[name].param_type.endswith('_array'))}
        reasons = [r for r in (validate_value(self._specs[name], v, given.get)
                               for name, v in given.items()) if r]
        if reasons:
            raise CompliancePlannerError('invalid parameter: ' + '; '.join(reasons))
        for spec in self._specs.values():
            if spec.name != 'hand.fingers':
                self._declare(spec)
        # the overrides that no declaration took: rclpy ignores them, so a misspelt name
        # would keep its default
        warning = unknown_parameters_warning(overrides, self._specs)
        if warning:
            self.get_logger().warning(warning)
        values = self._values()
        core, self._hand, self._gains = build_core(values)
        self._core: PlannerCore = core
        self._fingers = tuple(fingers)
        self._mode = values['publish.mode']
        self._marker_scale = float(values['publish.marker_scale'])
        self._base_frame = values['hand.base_frame']
        self._last_output: StepOutput | None = None
        self._last_status_key = None
        self._pace = DiagnosticsPace()
        #: (steady time, node time) when an event's /diagnostics was held back (None: none
        #: is), the node time updated at each steady tick that saw it move: on a node clock
        #: that stood still since the tick before (a paused or missing /clock, also after a
        #: last small move or a jump back) the steady timer publishes it after
        #: PACE_BACKSTOP_S, as no step after 0.1 s of that clock comes; on a clock that
        #: runs, a step does, as in the offline replay
        self._held_since: tuple[float, float] | None = None
        #: the node clock read 0 waiting for /clock (an input taken then, a step): the first
        #: step on the clock calls clock_started (timer mode steps on the clock only)
        self._clock_waited = False
        #: re-sends to subscriptions that matched while waiting for /clock (nothing is sent
        #: at node time 0), made at the first step on the clock
        self._resends_waited: dict[tuple, Callable[[], None]] = {}
        self._status_log = StatusLog()  # what of the statuses the console shows
        self._markers_dirty = False
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._guard(self._post_set_parameters))

        reliability = (ReliabilityPolicy.BEST_EFFORT if values['qos.reliability'] == 'best_effort'
                       else ReliabilityPolicy.RELIABLE)
        qos_in = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(values['qos.depth']),
                            reliability=reliability)
        # the setpoints may be latched (transient local) by a hand stack: qos.durability
        durability = (DurabilityPolicy.TRANSIENT_LOCAL
                      if values['qos.durability'] == 'transient_local'
                      else DurabilityPolicy.VOLATILE)
        qos_setpoint = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(values['qos.depth']),
                                  reliability=reliability, durability=durability)
        qos_js = QoSProfile(history=HistoryPolicy.KEEP_LAST,
                            depth=int(values['qos.joint_states_depth']), reliability=reliability)
        qos_out = QoSProfile(history=HistoryPolicy.KEEP_LAST,
                             depth=int(values['qos.output_depth']),
                             reliability=ReliabilityPolicy.RELIABLE)
        #: resolved topic -> messages published, of every finger topic, the achieved
        #: stiffness, /diagnostics and ~/markers (~/sync: the live replay waits for these)
        self._published: dict[str, int] = {}
        self._finger_pubs = {
            f: _FingerPublishers(self, f, tuple(values[f'hand.{f}.joints']), qos_out,
                                 outputs.FINGER_OUTPUTS, self._published,
                                 lambda i, f=f: self._resend_stiffness(f, i))
            for f in fingers}
        self._achieved_pub = self.create_publisher(
            Float64MultiArray, outputs.ACHIEVED_TOPIC, qos_out,
            event_callbacks=PublisherEventCallbacks(matched=self._guard(self._resend_achieved)))
        self._achieved_topic = self._achieved_pub.topic_name
        self._published[self._achieved_topic] = 0
        self._achieved_encoder = outputs.Float64ArrayEncoder(
            outputs.achieved_message(outputs.rclpy_kit()), 36, serialize_message)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._markers_pub = self.create_publisher(MarkerArray, '~/markers', qos_out)
        self._diag_topic, self._markers_topic = (self._diag_pub.topic_name,
                                                 self._markers_pub.topic_name)
        self._published.update({self._diag_topic: 0, self._markers_topic: 0})

        self._handled: dict[str, int] = {}  # resolved input topic -> callbacks run (~/sync)
        #: the executor that spins this node (set by main; None when another spins it)
        self.executor_kind: str | None = None
        if values['contacts.source'] == 'topic':  # fingertips: contacts from the kinematics
            self._subscribe(PoseArray, 'contacts', self._on_contacts, qos_in)
        self._subscribe(Float64MultiArray, 'desired_stiffness', self._on_desired,
                        qos_setpoint)
        self._subscribe(Float64MultiArray, 'desired_stiffness_weights', self._on_weights,
                        qos_setpoint)
        self._subscribe(PoseStamped, 'compliance_frame', self._on_compliance_frame,
                        qos_setpoint)
        self._subscribe(JointState, 'joint_states', self._on_joint_states, qos_js)
        self.create_service(Trigger, '~/sync', self._on_sync)

        if self._mode == 'timer':
            self.create_timer(timer_period_s(values['publish.rate']),
                              self._guard(self._on_publish_timer))
        else:
            self.create_timer(timer_period_s(values['publish.watchdog_rate']),
                              self._guard(self._on_watchdog))
        #: output topics another node publishes on too (looked at the periodic rate)
        self._shared_outputs: tuple[str, ...] = ()
        self.create_timer(timer_period_s(values['publish.diagnostics_rate']),
                          self._guard(self._on_diagnostics_timer))
        # the console's (StatusLog): on a steady clock, which runs when a sim clock does not
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(StatusLog.MIN_INTERVAL_S, self._guard(self._flush_status_log),
                          clock=steady)
        # /diagnostics while use_sim_time waits for /clock (the timer above does not run)
        self.create_timer(timer_period_s(values['publish.diagnostics_rate']),
                          self._guard(self._on_clock_wait_timer), clock=steady)
        if float(values['publish.markers_rate']) > 0.0:
            self.create_timer(timer_period_s(values['publish.markers_rate']),
                              self._guard(self._on_markers))
        self._setup_outputs(values, qos_out)  # damping, adapters, then the recording
        self.get_logger().info(
            f'planning for fingers {", ".join(fingers)} in frame {self._base_frame!r}, '
            f'publish mode {self._mode}')

    # --- parameters -----------------------------------------------------------------------

    def _declare(self, spec: ParameterSpec) -> None:
        descriptor = descriptor_for(spec)
        typed = _TYPES[spec.param_type]
        if spec.required:
            self.declare_parameter(spec.name, typed, descriptor)
        elif isinstance(spec.default, list) and not spec.default:
            # an empty list, whose type rclpy cannot infer: declared by type, then (left not
            # set by the overrides) given the empty list of that type, before the callbacks
            # exist and the descriptor makes it read-only. A parameter left not set makes
            # rclpy's get_parameters answer nothing at all for a request that names it, so
            # `ros2 param dump` read no value.
            writable = copy.copy(descriptor)
            writable.read_only = False
            self.declare_parameter(spec.name, typed, writable)
            if self.get_parameter_or(spec.name).type_ == Parameter.Type.NOT_SET:
                self.set_parameters([Parameter(spec.name, typed, [])])
            if descriptor.read_only:
                self.set_descriptor(spec.name, descriptor)
        else:
            default = spec.default
            if spec.param_type == 'double':
                default = float(default)
            elif spec.param_type == 'double_array':
                default = [float(v) for v in default]
            self.declare_parameter(spec.name, default, descriptor)

    def _values(self) -> dict:
        """Return every declared parameter's value, schema defaults for those not set."""
        out = {}
        for name in self._specs:
            p = self.get_parameter_or(name, None)
            v = None if p is None or p.type_ == Parameter.Type.NOT_SET else p.value
            out[name] = _plain_value(v)
        return with_defaults(out, self._specs)

    def _typed(self, parameter_list: list[Parameter]
               ) -> tuple[list[Parameter], SetParametersResult | None]:
        """
        Return the parameters to set, or the refusal of one whose type is not its declared one.

        rclpy refuses a value of another type with ``Wrong parameter type, expected
        'Type.DOUBLE' got 'Type.INTEGER'`` (what ``ros2 param set ... 100`` gets for a double):
        here the refusal is the start-up check's, naming the parameter and the value
        (:func:`parameters.check_type`). An empty list of another array type is the empty list
        of the declared one (its type is only the sender's guess). Read-only parameters are
        left to rclpy, whose answer says so.
        """
        specs = getattr(self, '_specs', {})
        typed = []
        for p in parameter_list:
            spec = specs.get(p.name)
            if (spec is None or p.type_ == Parameter.Type.NOT_SET
                    or not self.has_parameter(p.name)):
                typed.append(p)
                continue
            descriptor = self.describe_parameter(p.name)
            declared = _TYPES[spec.param_type]
            if descriptor.read_only or p.type_ == declared:
                typed.append(p)
                continue
            value = _plain_value(p.value)
            if isinstance(value, list) and not value and spec.param_type.endswith('_array'):
                typed.append(Parameter(p.name, declared, []))
                continue
            reason = check_type(spec, value) or (
                f'parameter {p.name!r}: expected a {spec.param_type}, got {value!r}')
            return typed, SetParametersResult(successful=False, reason=reason)
        return typed, None

    def set_parameters(self, parameter_list: list[Parameter]) -> list[SetParametersResult]:
        """Set parameters one by one (rclpy's), a value of another type refused by name."""
        results = []
        for p in parameter_list:
            typed, refusal = self._typed([p])
            results.append(refusal or super().set_parameters(typed)[0])
        return results

    def set_parameters_atomically(self, parameter_list: list[Parameter]) -> SetParametersResult:
        """
        Set parameters all at once, or none; an unknown name is refused with the closest name.

        rclpy's parameter services call this; for a name the node does not declare rclpy
        raises, and the services answer ``Invalid access to undeclared parameter(s): []``
        (no name). Here the answer names them, as the start-up check does; a value of another
        type than the parameter's gets the start-up check's reason too (:meth:`_typed`).
        """
        unknown = [p.name for p in parameter_list if not self.has_parameter(p.name)]
        if unknown:
            return SetParametersResult(
                successful=False, reason='unknown parameters, not set: '
                + ', '.join(unknown_parameters(unknown, self._specs)))
        typed, refusal = self._typed(parameter_list)
        return refusal or super().set_parameters_atomically(typed)

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Validate a parameter change (apply happens in the post-set callback)."""
        current = self._values()
        proposed = dict(current)
        for p in params:
            v = p.value
            proposed[p.name] = list(v) if isinstance(v, (tuple, list)) or hasattr(
                v, 'tolist') else v
        for p in params:
            spec = self._specs.get(p.name)
            if spec is None:
                continue  # e.g. use_sim_time
            if p.type_ == Parameter.Type.NOT_SET:
                return SetParametersResult(successful=False,
                                           reason=f'parameter {p.name!r} cannot be unset')
            reason = validate_value(spec, proposed[p.name], proposed.get)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        try:
            core_config(proposed)
            gain_limits(proposed, self._hand.joint_torque_max)
        except (CompliancePlannerError, ValueError, KeyError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        reasons = cross_check(proposed)
        reasons += [r for r in (getattr(a, 'limits_problem', lambda _: None)(proposed)
                                for a in getattr(self, '_adapters', ())) if r]
        if reasons:
            return SetParametersResult(successful=False, reason='; '.join(reasons))
        return SetParametersResult(successful=True)

    def _post_set_parameters(self, params: list[Parameter]) -> None:
        """Apply accepted parameters: new limits, bounds, weights, rates; replan."""
        values = self._values()
        self._core.configure(core_config(values))
        self._gains.set_limits(gain_limits(values, self._hand.joint_torque_max))
        for adapter in getattr(self, '_adapters', ()):  # bounds default to limits.<finger>.*
            update = getattr(adapter, 'update_limits', None)
            if update is not None:
                update(values)
        self._marker_scale = float(values['publish.marker_scale'])
        self._damping.configure(damping_settings(values))
        if self._mode == 'on_input':
            self._step()

    # --- inputs ---------------------------------------------------------------------------

    def _now(self) -> tuple[int, float]:
        """Return the node clock's time (ns, s): system time unless ROS time is active."""
        clock = self.get_clock()
        if clock.clock_type == ClockType.ROS_TIME and not clock.ros_time_is_active:
            ns = time.time_ns()  # what the clock reads (rcutils system time), without a Time
        else:
            ns = clock.now().nanoseconds
            if ns == 0 and clock.ros_time_is_active:  # waiting for /clock: an input then is
                self._clock_waited = True  # taken at 0 (clock_started at the first step on it)
        return ns, ns * 1e-9

    def _guard(self, callback, topic: str | None = None):
        """
        Wrap a subscription, timer or parameter callback so that nothing it raises stops the node.

        An unexpected exception is logged (throttled); for an input it also rejects that
        message with an ERROR diagnostic naming the input, and the last safe outputs stay.

        :param callback: the bound method.
        :param topic: the input it handles, or None for a timer or the parameter callback.
        :return: the wrapped callback.
        """
        def guarded(*args):
            try:
                return callback(*args)
            except KeyboardInterrupt:
                # Ctrl-C landed inside the callback: rclpy's handler shuts the context down and
                # the spin loop ends on it; out of a callback the executor logs a FATAL
                if self.context.ok():
                    raise
                return None
            except Exception as exc:  # noqa: B902 - a callback must never stop the node
                if not self.context.ok():
                    # a shutdown (Ctrl-C, SIGTERM) that landed mid-callback: a publish on the
                    # invalid context raises, and so would the log; nothing to report
                    return None
                try:
                    self.get_logger().error(f'{callback.__name__} failed: {exc!r}',
                                            throttle_duration_sec=5.0)
                except Exception:  # noqa: B902 - the log itself failed: keep the node up
                    pass
                if topic is not None:
                    try:
                        self._rejected(topic, exc, self._now()[1])
                    except Exception:  # noqa: B902 - keep the node up even then
                        pass
            return None
        guarded.__name__ = callback.__name__
        return guarded

    def _subscribe(self, msg_type, topic: str, callback, qos: QoSProfile) -> None:
        """
        Subscribe to an input as serialized bytes, decoded by :mod:`compliance_planner.cdr`.

        rclpy would build a message object per message (for a JointState, 16 name strings);
        the CDR decoder gives the same fields and values as attributes, 3-4x cheaper. Data
        it does not handle (another encapsulation) goes to rclpy's ``deserialize_message``;
        data neither decodes is rejected as the input's bad message. The ``_on_*`` callbacks
        take message objects as well (tests, tools).
        """
        name = conv.type_name(msg_type)
        counts, resolved = self._handled, []

        def decode_then_handle(data):
            try:
                if isinstance(data, bytes):
                    try:
                        data = cdr.decode(name, data)
                    except cdr.CdrError as exc:
                        try:
                            data = deserialize_message(data, msg_type)
                        except Exception:  # noqa: B902 - rclpy raises RMWError and others
                            # a rejection with the reason the offline replay gives for the
                            # same bytes (not a callback that failed: no such log line)
                            self._rejected(topic, undecodable(topic, exc), self._now()[1])
                            return None
                return callback(data)
            finally:  # handled (accepted or not): what ~/sync reports
                counts[resolved[0]] += 1

        decode_then_handle.__name__ = callback.__name__

        def incompatible(info):  # rclpy's default only logs it: a status says it too
            policy = qos_policy_name_from_kind(info.last_policy_kind)
            hint = _QOS_HINTS.get(policy, '')
            if policy == 'DURABILITY' and qos.durability == DurabilityPolicy.TRANSIENT_LOCAL:
                hint = _TRANSIENT_LOCAL_HINT
            warning = (f'{topic}: a publisher offers a QoS this subscription cannot take '
                       f'({policy}): its messages are not received{hint}')
            self.get_logger().warning(warning)
            self._core.on_link_warning(topic, warning)
        sub = self.create_subscription(
            msg_type, topic, self._guard(decode_then_handle, topic), qos, raw=True,
            event_callbacks=SubscriptionEventCallbacks(
                incompatible_qos=self._guard(incompatible)))
        resolved.append(sub.topic_name)
        counts[sub.topic_name] = 0

    def _on_sync(self, request: Trigger.Request, response: Trigger.Response
                 ) -> Trigger.Response:
        """
        Answer ``~/sync``: the node clock and the messages handled per input topic.

        ``message`` is JSON, ``{"clock_ns": <node clock, ns>, "handled": {<resolved input
        topic>: <messages whose callback has run>}, "published": {<resolved finger, achieved
        stiffness, diagnostics or markers topic>: <messages published>}, "counts": {"plans",
        "infeasible_plans", "rejected_messages": the planner status's counts, now}}``: the
        lockstep of
        ``compliance-planner replay --live`` waits on it (DDS orders nothing across topics, so
        a reply on another topic is no proof that an input, or a /clock tick, was handled, or
        that a step's outputs are all there). Started by :func:`main`, also ``"executor"``:
        the one that spins the node, ``events`` or ``single_threaded``
        (``COMPLIANCE_PLANNER_EXECUTOR`` can differ from the parameter).
        """
        response.success = True
        core = self._core
        state = {'clock_ns': self.get_clock().now().nanoseconds, 'handled': self._handled,
                 'published': self._published,
                 'counts': {'plans': core.plan_count, 'infeasible_plans': core.infeasible_count,
                            'rejected_messages': core.rejected_count}}
        if self.executor_kind is not None:
            state['executor'] = self.executor_kind
        response.message = json.dumps(state)
        return response

    def _on_contacts(self, msg: PoseArray) -> None:
        ns, now = self._now()
        try:
            d = conv.pose_array_to_numpy(msg)
        except (CompliancePlannerError, ValueError) as exc:
            self._rejected('contacts', exc, now)
            return
        ok = self._core.on_contacts(d.positions, d.quaternions, frame_id=d.frame_id,
                                    stamp_ns=d.stamp_ns, now=now)
        self._after_input(ok, now, 'contacts')

    def _on_desired(self, msg: Float64MultiArray) -> None:
        ns, now = self._now()
        ok = self._core.on_desired(conv.float64_array_values(msg), stamp_ns=ns, now=now)
        self._after_input(ok, now, 'desired_stiffness')

    def _on_weights(self, msg: Float64MultiArray) -> None:
        ns, now = self._now()
        ok = self._core.on_weights(conv.float64_array_values(msg), stamp_ns=ns, now=now)
        self._after_input(ok, now, 'desired_stiffness_weights')

    def _on_compliance_frame(self, msg: PoseStamped) -> None:
        ns, now = self._now()
        d = conv.pose_stamped_to_numpy(msg)
        ok = self._core.on_compliance_frame(d.position, d.quaternion, frame_id=d.frame_id,
                                            stamp_ns=d.stamp_ns, now=now)
        self._after_input(ok, now, 'compliance_frame')

    def _on_joint_states(self, msg: JointState) -> None:
        ns, now = self._now()
        try:
            d = conv.joint_state_to_numpy(msg)
        except (CompliancePlannerError, ValueError) as exc:
            self._rejected('joint_states', exc, now)
            return
        ok = self._core.on_joint_states(d.names, d.positions, stamp_ns=d.stamp_ns, now=now)
        if not ok:
            self._diagnostics_event(now, 'joint_states')
        elif self._mode == 'on_input' and self._core.plan_pending:
            self._step(now)

    def _rejected(self, topic: str, exc: Exception, now: float) -> None:
        self._core.reject_message(topic, exc)
        self._diagnostics_event(now, topic)

    def _after_input(self, accepted: bool, now: float, topic: str) -> None:
        if not accepted:
            self._diagnostics_event(now, topic)
            return
        if self._mode == 'on_input':
            self._step(now)

    # --- outputs --------------------------------------------------------------------------

    def _waiting_for_clock(self) -> bool:
        """Return True while use_sim_time is true and no /clock has come (node time 0)."""
        clock = self.get_clock()
        return clock.ros_time_is_active and clock.now().nanoseconds == 0

    def _on_diagnostics_timer(self) -> None:
        """Look for other publishers on the output topics, then publish /diagnostics."""
        pubs = [*self._finger_pubs.values(), *getattr(self, '_damping_pubs', {}).values()]
        self._shared_outputs = tuple(
            topic for topic in (p.topic_name for fp in pubs for p in fp.publishers)
            if self.count_publishers(topic) > 1)
        self._publish_diagnostics()

    def _on_clock_wait_timer(self) -> None:
        """Publish /diagnostics while waiting for /clock once inputs came (steady clock)."""
        if any(self._handled.values()) and self._waiting_for_clock():
            self._publish_diagnostics()

    def _step(self, now: float | None = None, *, always: bool = False) -> None:
        if now is None:
            now = self._now()[1]
        # use_sim_time and no /clock yet: at node time 0 the inputs' ages, the ramps and the
        # stamps mean nothing, so nothing is planned or published (the inputs are kept)
        waiting = self._waiting_for_clock()
        if waiting:
            self._clock_waited = True
        elif self._clock_waited:  # the first step on the clock: what came at 0 came now
            self._clock_waited = False
            self._core.clock_started(now)
        try:
            out = None if waiting else self._core.step(now, always=always)
        except (CompliancePlannerError, ValueError, np.linalg.LinAlgError) as exc:
            self.get_logger().error(f'step failed: {exc}', throttle_duration_sec=5.0)
            out = None
        if out is not None:
            self._publish(out)
        if self._resends_waited and not waiting:
            resends, self._resends_waited = self._resends_waited, {}
            for resend in resends.values():  # (after a publish: a harmless duplicate)
                resend()
        if self._status_key(now) != self._last_status_key:
            self._diagnostics_event(now)
        elif self._pace.pending:  # what was held back is what went out last: nothing new
            self._pace.pending = False
            self._held_since = None

    def _diagnostics_event(self, now: float, rejected: str | None = None) -> None:
        """Publish ``/diagnostics`` for an event (a rejection of an input), as paced."""
        if self._pace.event(now, rejected):
            self._publish_diagnostics()
        elif self._held_since is None:
            self._held_since = (time.monotonic(), now)

    # a controller that subscribes after the node (the usual bring-up order, a restart) gets
    # the setpoint in force at once: the outputs are volatile and go out only on change

    def _finger_output(self, finger: str):
        out = self._last_output
        return None if out is None else next(
            (f for f in out.fingers if f.finger == finger), None)

    def _resend_later(self, key: tuple, resend: Callable[[], None]) -> bool:
        """Keep a re-send for the first step on the clock while waiting for /clock (a reset)."""
        if not self._waiting_for_clock():
            return False
        self._resends_waited[key] = resend  # nothing is published at node time 0
        return True

    def _resend_stiffness(self, finger: str, index: int) -> None:
        """Send a stiffness topic's last setpoint again: a subscriber matched."""
        if self._resend_later(('stiffness', finger, index),
                              lambda: self._resend_stiffness(finger, index)):
            return
        f = self._finger_output(finger)
        if f is not None:
            self._finger_pubs[finger].resend(
                index, (f.stiffness, f.joint_stiffness, f.joint_stiffness_diagonal)[index])

    def _resend_damping(self, finger: str, index: int) -> None:
        """Send a damping topic's last damping again (computed now if none was): it matched."""
        if self._resend_later(('damping', finger, index),
                              lambda: self._resend_damping(finger, index)):
            return
        d = self._last_dampings.get(finger)
        if d is None and self._last_output is not None and not self._damping_active:
            # nothing consumed the damping at the last step: the new subscriber does, so
            # compute it now, for the setpoint in force (published to every damping reader)
            self._publish_damping(self._last_output, every=False)
            return
        if d is not None:
            self._damping_pubs[finger].resend(
                index, (d.fingertip_damping, d.joint_damping, d.joint_damping_diagonal)[index])

    def _resend_achieved(self, info) -> None:
        """Send the last achieved stiffness again when a subscriber matched (not recorded)."""
        if info.current_count_change <= 0 or self._resend_later(
                ('achieved',), lambda: self._resend_achieved(info)):
            return
        if self._last_output is not None:
            Publisher.publish(self._achieved_pub, self._achieved_encoder.encode(
                self._last_output.achieved_stiffness))
            self._published[self._achieved_topic] += 1

    def _on_watchdog(self) -> None:
        self._step()

    def _on_publish_timer(self) -> None:
        self._step(always=True)

    def _publish(self, out: StepOutput) -> None:
        every = self._recorder is not None
        for f in out.fingers:
            self._finger_pubs[f.finger].publish(f.stiffness, f.joint_stiffness,
                                                f.joint_stiffness_diagonal, every=every)
        dampings = self._publish_damping(out, every=every)
        if every or self._achieved_pub.handle.get_subscription_count():
            self._achieved_pub.publish(self._achieved_encoder.encode(out.achieved_stiffness))
            self._published[self._achieved_topic] += 1
        self._last_output = out
        self._markers_dirty = True
        self._push_adapters(out, dampings)

    def _publish_diagnostics(self) -> None:
        ns, now = self._now()
        statuses = self._output_statuses(self._core.diagnostics(now))
        msg = outputs.diagnostics_message(
            outputs.rclpy_kit(), statuses,
            outputs.diagnostics_stamp_ns(self._last_output, ns), hardware_id=self._base_frame,
            label=outputs.status_label(self.get_fully_qualified_name()))
        self._diag_pub.publish(msg)
        self._published[self._diag_topic] += 1
        self._last_status_key = self._status_key(now)
        self._pace.published(now)
        self._held_since = None
        self._log_status_changes(statuses)

    def _flush_status_log(self) -> None:
        """Log the status changes held back (a steady timer: a sim clock may be paused)."""
        held = self._held_since
        if held is not None:
            now = self._now()[1]
            # the clock moved since the hold or the last tick (a step may come): wait; it
            # stood still since (also after a last small move or a jump back): publish
            if now != held[1]:
                self._held_since = (held[0], now)
            elif time.monotonic() - held[0] >= PACE_BACKSTOP_S:
                self._publish_diagnostics()  # (logs the changes too)
                return
        if self._status_log.pending:
            self._log_status_changes(self._output_statuses(self._core.diagnostics(
                self._now()[1])))

    def _log_status_changes(self, statuses) -> None:
        logger = self.get_logger()
        label = outputs.status_label(self.get_fully_qualified_name())
        for st in self._status_log.changes(time.monotonic(), statuses):
            line = f'{outputs.status_name(st.name, label)}: {st.message}'
            # one call site per severity: rclpy's logger raises when a site's severity changes
            if st.level == ERROR:
                logger.error(line)
            elif st.level == OK:
                logger.info(line)
            else:
                logger.warning(line)

    def _on_markers(self) -> None:
        if self._last_output is None or not self._markers_dirty:
            return
        if self._recorder is None and not self._markers_pub.handle.get_subscription_count():
            return  # nobody would receive them; built once a subscriber (or recording) appears
        self._markers_pub.publish(self.markers(self._last_output))
        self._published[self._markers_topic] += 1
        self._markers_dirty = False

    def markers(self, out: StepOutput) -> MarkerArray:
        """
        Return the stiffness ellipsoids of a step: desired and achieved, one per fingertip.

        Semi-axes are ``publish.marker_scale`` times the principal stiffnesses (translational
        block), at least 1 mm, along the principal axes.

        :param out: the step.
        """
        return outputs.markers_message(outputs.rclpy_kit(), out, frame_id=self._base_frame,
                                       marker_scale=self._marker_scale,
                                       tip_positions=self._core.tip_positions)

    # --- damping, adapters, recording (docs/damping_and_adapters.md) ---------------------

    def _setup_outputs(self, values: dict, qos_out: QoSProfile) -> None:
        """Create the damping publishers, the adapters and, last, the recording."""
        self._damping = DampingOutputs(self._hand, damping_settings(values))
        for problem in (self._hand.configuration_warnings()
                        + self._damping.inertia_warnings()):
            self.get_logger().warning(problem)
        self._damping_always = values['damping.compute'] == 'always'
        self._damping_active = True  # until a step finds nothing consuming the damping
        joints = {f: tuple(values[f'hand.{f}.joints']) for f in self._fingers}
        self._damping_pubs = {
            f: _FingerPublishers(self, f, joints[f], qos_out, outputs.DAMPING_OUTPUTS,
                                 self._published, lambda i, f=f: self._resend_damping(f, i))
            for f in self._fingers}
        self._last_dampings: dict = {}  # finger -> the damping last published (re-sent)
        hand = self._hand
        self._adapters = make_adapters(
            self, values, joints,
            frame_rotation=lambda frame: hand.frame_placement(frame).rotation)
        #: adapter name -> why its last push raised (its gains did not go out); cleared by
        #: the next push that does not
        self._adapter_errors: dict[str, str] = {}
        self._recorder = None
        path = str(values.get('record.path') or '')
        if path:  # after every publisher and subscription exists: it hooks them all
            from compliance_planner.node_recording import NodeRecorder
            self._recorder = NodeRecorder(self, path)
            if self._recorder.path != path:
                self.get_logger().warning(f'record.path {path} exists: recording to '
                                          f'{self._recorder.path} (nothing is overwritten)')
            self.get_logger().info(f'recording {len(self._recorder.topics)} topics to '
                                   f'{self._recorder.path}')

    def _damping_wanted(self) -> bool:
        """Return whether the damping of a step is needed (``damping.compute``)."""
        if self._damping_always or self._recorder is not None or self._adapters:
            return True
        # the handles' own count: rclpy's wrapper (a context manager per call) costs 3x
        return any(pub.handle.get_subscription_count() for pubs in self._damping_pubs.values()
                   for pub in pubs.publishers)

    def _publish_damping(self, out: StepOutput, *, every: bool) -> dict:
        """
        Publish each finger's damping beside its stiffness; return finger -> damping.

        :param every: publish to topics without a subscriber as well (recording).
        """
        self._damping_active = self._damping_wanted()
        if not self._damping_active:
            self._last_dampings = {}  # none for this setpoint: not re-sent on a match
            return {}
        dampings = {}
        # all fingers at once, batched; cached while the stiffness and q are unchanged; the
        # order and selection of outputs.StepMessages (the replay's)
        for finger, d in outputs.published_dampings(self._damping.compute_step(out.fingers)):
            self._damping_pubs[finger].publish(d.fingertip_damping, d.joint_damping,
                                               d.joint_damping_diagonal, every=every)
            dampings[finger] = d
        self._last_dampings = dampings
        return dampings

    def _push_adapters(self, out: StepOutput, dampings: dict) -> None:
        """Feed the published gains to every adapter (node clock)."""
        if not self._adapters:
            return
        cmds = [FingerCommand.from_outputs(f, dampings[f.finger]) for f in out.fingers
                if f.finger in dampings]
        now = self._now()[1]
        for a in self._adapters:
            try:
                a.push(cmds, now)
            except (CompliancePlannerError, ValueError, np.linalg.LinAlgError) as exc:
                self._adapter_errors[a.name] = f'push failed, these gains were not sent: {exc}'
                self.get_logger().error(f'adapter {a.name}: {exc}', throttle_duration_sec=5.0)
            else:
                self._adapter_errors.pop(a.name, None)

    def _adapter_statuses(self) -> list[Status]:
        """Return each adapter's status; ERROR with the reason while its pushes raise."""
        out = []
        for a in self._adapters:
            st = a.status()
            level, message = min(int(st.level), ERROR), st.message
            error = self._adapter_errors.get(st.name)
            if error is not None:
                level, message = ERROR, error
            out.append(Status(level, f'{STATUS_PREFIX}: adapter {st.name}', message,
                              tuple(st.values)))
        return out

    def _output_statuses(self, statuses) -> list[Status]:
        """Add the damping values (and guard errors) to the finger statuses, then adapters."""
        if self._waiting_for_clock():
            statuses = [_waiting_for_clock_status(st) if st.name == f'{STATUS_PREFIX}: planner'
                        else st for st in statuses]
        return (damping_statuses(statuses, self._damping,  # as the offline replay
                                 active=self._damping_active)
                + self._adapter_statuses() + self._recording_statuses()
                + self._shared_output_statuses())

    def _shared_output_statuses(self) -> list[Status]:
        """Return a WARN while another node publishes on an output topic, else nothing."""
        shared = self._shared_outputs
        if not shared:
            return []
        more = f', ... ({len(shared)} topics)' if len(shared) > 3 else ''
        return [Status(WARN, f'{STATUS_PREFIX}: outputs',
                       f'another node publishes on {", ".join(shared[:3])}{more}: their '
                       "subscribers get both nodes' setpoints (two hands' planners in one "
                       'namespace? start each in its own: docs/hands.md)',
                       (('topics', ', '.join(shared)),))]

    def _recording_statuses(self) -> list[Status]:
        """Return an ERROR once the recording stopped (a write error), else nothing."""
        rec = getattr(self, '_recorder', None)
        if rec is None or rec.stopped is None:
            return []
        return [Status(ERROR, f'{STATUS_PREFIX}: recording', rec.stopped, (('path', rec.path),))]

    def _status_key(self, now: float) -> tuple:
        """Return the core's status key with the damping errors and adapter states."""
        return (self._core.status_key(now), self._waiting_for_clock(),
                damping_status_key(self._damping, active=self._damping_active),
                tuple((st.level, st.message) for st in self._adapter_statuses()),
                bool(self._recording_statuses()), self._shared_outputs)

    @property
    def adapters(self) -> tuple:
        """Return the hand-stack adapters, in ``output.adapter`` order."""
        return tuple(self._adapters)

    @property
    def recorder(self):
        """Return the recording (:class:`NodeRecorder`), or None when off."""
        return self._recorder

    def destroy_node(self) -> None:
        """Close the adapters and the recording, then destroy the node."""
        for a in getattr(self, '_adapters', ()):
            try:
                a.close()
            except Exception as exc:  # noqa: B902 - closing the others matters more
                self.get_logger().error(f'adapter {a.name}: close failed: {exc}')
        self._adapters = []
        recorder, self._recorder = getattr(self, '_recorder', None), None
        if recorder is not None:
            recorder.close()
        super().destroy_node()

    @property
    def core(self) -> PlannerCore:
        """Return the PlannerCore this node runs."""
        return self._core


#: The planner status while use_sim_time is true and no /clock has come.
WAITING_FOR_CLOCK = ('waiting for /clock (use_sim_time is true): node time is 0, nothing is '
                     'planned or published until a /clock message comes')


def _waiting_for_clock_status(status: Status) -> Status:
    """Return the planner status as a WARN (at least) that names the missing /clock."""
    # an OK note (e.g. 'waiting for inputs': nothing has stepped) would only mislead
    message = WAITING_FOR_CLOCK + (f'; {status.message}' if status.level > OK else '')
    return Status(max(status.level, WARN), status.name, message, status.values)


def _stderr_has_fd() -> bool:
    """Return True when ``sys.stderr`` has a file descriptor (``faulthandler`` needs one)."""
    try:
        return sys.stderr is not None and sys.stderr.fileno() >= 0
    except (AttributeError, OSError, ValueError):  # io.UnsupportedOperation is both
        return False


def make_executor(kind: str = 'events', *, context=None, environ: bool = True):
    """
    Return the executor of ``publish.executor``: EventsExecutor or SingleThreadedExecutor.

    ``rclpy.experimental.EventsExecutor`` dispatches a message in 10-22 us against 135-210 us
    (docs/node.md). Its ``spin()`` does not return on SIGINT or SIGTERM in rclpy 7.1.6:
    :func:`spin` drives it by ``spin_once`` with a timeout instead, which does. It calls
    ``faulthandler.enable()``, which raises when ``sys.stderr`` has no file descriptor (a
    Jupyter kernel, pytest's ``capsys``): there ``events`` gives the SingleThreadedExecutor.

    :param kind: ``events`` or ``single_threaded``; the environment variable
        ``COMPLIANCE_PLANNER_EXECUTOR`` overrides it (same values) when ``environ`` is True.
    :param context: the rclpy Context (default: the global one).
    :param environ: let ``COMPLIANCE_PLANNER_EXECUTOR`` choose (the node's choice; the replay
        driver, whose environment a node it starts inherits, takes ``kind`` as it is).
    """
    if environ:
        kind = os.environ.get('COMPLIANCE_PLANNER_EXECUTOR', '') or kind
    if kind == 'events':
        if not _stderr_has_fd():
            return SingleThreadedExecutor(context=context)
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    if kind != 'single_threaded':
        raise CompliancePlannerError(
            f"executor must be 'events' or 'single_threaded', got {kind!r}")
    return SingleThreadedExecutor(context=context)


def executor_kind(executor) -> str:
    """Return ``single_threaded`` or ``events``: what :func:`make_executor` made."""
    return 'single_threaded' if isinstance(executor, SingleThreadedExecutor) else 'events'


def spin(executor, context=None, *, period: float = 0.1) -> None:
    """
    Spin until the context shuts down (SIGINT, SIGTERM or ``rclpy.shutdown``).

    :param executor: from :func:`make_executor`, with the node added.
    :param context: the rclpy Context (default: the global one).
    :param period: longest wait of one ``spin_once``, s (how soon a signal is noticed).
    """
    context = context or rclpy.get_default_context()
    while context.ok():
        try:
            executor.spin_once(timeout_sec=period)
        except Exception:  # noqa: B902 - a signal can shut the context down mid-call
            if context.ok():
                raise
            # e.g. RCLError 'failed to initialize wait set: the given context is not valid'
            # when SIGTERM lands between ok() and the wait: that is a shutdown, not an error
            break


#: What to do about a QoS policy a publisher offers and the node's inputs cannot take.
_QOS_HINTS = {
    'RELIABILITY': ' (the inputs are subscribed reliable, qos.reliability: a best-effort '
                   'publisher, e.g. with the sensor-data QoS, needs qos.reliability: '
                   'best_effort)',
    'DURABILITY': ' (the inputs are subscribed volatile: a publisher must offer volatile or '
                  'transient local; a latched message published before the node started is '
                  'not received, publish it again or set qos.durability: transient_local)',
}
_TRANSIENT_LOCAL_HINT = (' (qos.durability: transient_local subscribes the setpoints transient '
                         'local: every publisher of them must offer transient local, or set '
                         'qos.durability: volatile)')


def _params_file_problem(argv: Sequence[str]) -> str | None:
    """
    Return why a ``--params-file`` of the command line cannot be read, or None.

    The file is read as the project's other YAML files are: rcl's own parser keeps the last of
    a repeated key without a word, and quotes its C parser in a traceback for invalid YAML.
    """
    for flag, path in zip(argv, list(argv[1:]) + [None]):
        if flag == '--params-file':
            if path is None:
                return '--params-file needs a path'
            if not os.path.isfile(path):
                return f'cannot read the parameter file {path}: no such file'
            if not os.access(path, os.R_OK):
                return f'cannot read the parameter file {path}: permission denied'
            try:
                read_yaml(path, what='the parameter file')
            except YamlFileError as exc:
                return f'parameter file {path}: {exc.reason}'
    return None


def _params_files(argv: Sequence[str]) -> list[str]:
    return [path for flag, path in zip(argv, argv[1:]) if flag == '--params-file']


def _unapplied_params_file(paths: Sequence[str], node_name: str) -> str | None:
    """
    Return why a ``--params-file`` has keys but none for the node, or None.

    rcl drops such a file without a word: a preset written for the node at the root
    (``compliance_planner:``) given to the node in a namespace would leave the node on the
    values of the files before it (another hand's URDF, say). An empty file sets nothing, and
    is no error.
    """
    for path in paths:
        data = read_yaml(path, what='the parameter file') or {}
        keys = [k for k in data if isinstance(k, str)] if isinstance(data, dict) else []
        if not data or any(key_matches(k, node_name) for k in keys):
            continue
        found = ', '.join(repr(k) for k in keys[:10]) or 'none'
        bare = [k for k in keys if '/' not in k and k != '**']
        root = (f'; a bare {bare[0]}: applies only to the node at the root'
                if bare and node_name.count('/') > 1 else '')
        return (f'parameter file {path} has no key for this node ({node_name}): its keys are '
                f'{found}{root}; write {node_name}: or /**: (rcl would ignore the file)')
    return None


def _stray_arguments(argv: Sequence[str]) -> list[str]:
    """Return the arguments that are not ROS arguments (after argv[0]), help flags aside."""
    return [a for a in remove_ros_args(list(argv))[1:] if a not in ('-h', '--help')]


def main(args: list[str] | None = None) -> int:
    """
    Run the node until shutdown (the ``compliance_planner_node`` console script).

    :param args: command line (default sys.argv), ``--ros-args --params-file ...``.
    :return: process exit code.
    """
    # DDS stays on this machine unless the environment says otherwise: LOCALHOST discovery and
    # the loopback plus shared-memory profile are defaults, never overrides (README)
    loopback_env(env=os.environ, keep_existing=True)
    argv = sys.argv if args is None else args
    problem = _params_file_problem(argv)
    if problem:  # rclpy's own error is a traceback quoting its C parser
        print(f'compliance_planner_node: {problem}', file=sys.stderr)
        return 1
    try:
        plain = remove_ros_args(list(argv))
    except _rclpy.RCLInvalidROSArgsError as exc:  # rclpy's own error is a traceback
        # (without rcl's source file and line, nor its 'error not set')
        reason = str(exc).split(', at ')[0].replace('. Error: error not set', '')
        hint = (" (an empty value is written name:='')"
                if "Couldn't parse parameter override rule" in reason else '')
        print(f'compliance_planner_node: invalid ROS arguments: {reason}{hint}; usage: '
              + USAGE, file=sys.stderr)
        return 1
    if any(a in ('-h', '--help') for a in plain[1:]):
        print(f'usage: {_usage()}\n\n{HELP}')
        return 0
    stray = _stray_arguments(argv)
    if stray:  # rclpy would ignore them, and a --params-file before --ros-args with them
        print(f'compliance_planner_node: unrecognized arguments: {" ".join(stray)} (ROS '
              f'arguments, --params-file and -p among them, go after --ros-args); usage: '
              f'{USAGE}', file=sys.stderr)
        return 1
    interrupted = []

    def on_sigint(signum, frame) -> None:
        # rclpy's handler shuts the context down, then calls this one: the spin loop ends.
        # Python's default raised KeyboardInterrupt wherever the signal landed, inside a
        # callback too, which the executor logged as a FATAL with a traceback. A second
        # Ctrl-C does raise it: a callback that does not return is interrupted.
        if interrupted:
            raise KeyboardInterrupt
        interrupted.append(signum)
        rclpy.try_shutdown()

    # only where rclpy's handlers are not installed yet (the console script): they are
    # installed by the init below, on top of this one, and taken off again at the end
    own = get_current_signal_handlers_options() == SignalHandlerOptions.NO
    previous = _set_sigint(on_sigint) if own else None
    try:
        rclpy.init(args=args)
        if interrupted:  # before rclpy's handler was there
            rclpy.try_shutdown()
        node = None
        code = 0
        try:
            node = CompliancePlannerNode(params_files=_params_files(argv))
            executor = make_executor(node.get_parameter('publish.executor').value)
            node.executor_kind = executor_kind(executor)  # ~/sync says which one spins it
            executor.add_node(node)
            spin(executor)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        except CompliancePlannerError as exc:
            print(f'compliance_planner_node: {_named(node, exc)}{exc}', file=sys.stderr)
            code = 1
        except ParameterException as exc:  # a -p or file value rclpy rejects at declaration
            print(f'compliance_planner_node: {_named(node, exc)}invalid parameter: {exc}',
                  file=sys.stderr)
            code = 1
        except Exception:
            if rclpy.ok():
                raise
            # Ctrl-C during start-up: rclpy's signal handler shut the context down under the
            # constructor, whose next rcl call fails (RCLError: the context is invalid)
        finally:
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()
    finally:
        if previous is not None:  # rclpy's first (they would keep ours), then the one before
            uninstall_signal_handlers()
            _set_sigint(previous)
    return code


def _named(node, exc: Exception) -> str:
    """Return ``'<node full name>: '`` for a start-up error (two hands started together)."""
    name = node.get_fully_qualified_name() if node is not None else getattr(exc, 'node', '')
    return f'{name}: ' if name else ''


def _set_sigint(handler):
    """Install a SIGINT handler; return the one before (None: not set, not the main thread)."""
    if handler is None:
        return None
    try:
        return signal.signal(signal.SIGINT, handler)
    except ValueError:  # main() called from another thread: signals are the main thread's
        return None


if __name__ == '__main__':
    sys.exit(main())
