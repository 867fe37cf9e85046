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
``compliance-planner replay``: feed a recorded bag through the planner, offline or live.

Offline (default): the recorded inputs, in recorded (log-time) order, drive
:class:`~compliance_planner.node_logic.PlannerCore` -- the code the node runs -- on the
recorded timeline (``now`` = log time), configured by the node's parameter file, and the
outputs are built by :mod:`compliance_planner.outputs`, the translation the node publishes
with, the damping beside each stiffness by the node's ``DampingOutputs`` and the damping
values and errors of the diagnostics by ``damping_statuses``
(:mod:`compliance_planner.damping_outputs`), as the node (its adapters are not run).
:class:`OfflineNode` mirrors the node's callbacks and timers: a step after each
accepted contacts, desired stiffness, weights or compliance frame message and after a joint
state while a plan waits for one; ``/diagnostics`` when a message is rejected, when the status
changes and at ``publish.diagnostics_rate``; the watchdog (or publish timer) and ``~/markers``
timers. No DDS, no rclpy.

``--live``: the inputs are published over loopback DDS to a running node (or one started with
``--start-node``), in lockstep (default) or at the recorded timing, and what the node publishes
is recorded (:mod:`compliance_planner.replay_live`); ``--clock`` runs the node on the bag's
clock (simulated time), so that its outputs reproduce the offline replay's message by message.

Both write OUT.mcap (the inputs, then the outputs under the node's topic names) and print a
summary; if IN.mcap holds outputs already, the largest deviation from them.
"""

import bisect
from collections import Counter
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from decimal import Decimal
import gc
import io
import math
from operator import attrgetter, itemgetter
import os
from pathlib import Path
import re
import stat
import sys
import time
from typing import Any, BinaryIO, Iterable, Iterator, Mapping, Sequence

import compliance_planner.bag_io as bag_io
import compliance_planner.conversions as conv
from compliance_planner.damping_outputs import (
    damping_settings, damping_status_key, damping_statuses, DampingOutputs,
)
from compliance_planner.errors import CompliancePlannerError, InputError, undecodable
from compliance_planner.node_logic import DiagnosticsPace
import compliance_planner.outputs as outputs
from compliance_planner.parameters import timer_period_s
import numpy as np


def timer_period_ns(rate_hz: float) -> int:
    """Return the period of a node timer at ``rate_hz`` as rclpy's ``create_timer`` sets it."""
    return int(timer_period_s(rate_hz) * 1e9)  # rclpy: int(timer_period_sec * S_TO_NS)


def timer_periods(params: dict) -> list[int]:
    """
    Return the periods (ns) of the node's timers, in the node's creation order.

    The watchdog (``publish.watchdog_rate``; ``publish.rate`` in timer mode), diagnostics
    (``publish.diagnostics_rate``) and, when ``publish.markers_rate`` > 0, markers timers.

    :param params: the node's parameters (dotted names, defaults filled in).
    """
    mode = str(params.get('publish.mode', 'on_input'))
    rate = float(params['publish.rate'] if mode == 'timer' else params['publish.watchdog_rate'])
    periods = [timer_period_ns(rate), timer_period_ns(float(params['publish.diagnostics_rate']))]
    if float(params['publish.markers_rate']) > 0.0:
        periods.append(timer_period_ns(float(params['publish.markers_rate'])))
    return periods


def first_due(period_ns: int, t_ns: int) -> int:
    """Return a timer's first due time after ``t_ns``: the next multiple of its period."""
    return (int(t_ns) // period_ns + 1) * period_ns


#: A gap between two inputs longer than this is a jump of the bag's clock, ns: the timers
#: fire once after it, as rcl fires a timer whose due times a jumping clock passed, not once
#: for every period of the gap (a recorder's log time 0 before 2026 would be 56 years of
#: them).
CLOCK_JUMP_NS = 60 * 10 ** 9


def rcl_timer_calls(next_call_ns: int, period_ns: int, now_ns: int) -> tuple[int, int]:
    """
    Return how often a node's timer is called when its clock reads ``now_ns``, and its next due.

    Once if it is due (``next_call_ns <= now_ns``), however many of its due times the clock
    jumped past, and then it counts its periods on from its next due time after ``now_ns``
    (``rcl_timer_call``: one period on, and more while that is not past the clock). Measured
    with the node on a ``/clock`` that jumps, onto one of a timer's due times too
    (test/test_replay_live.py): the timer is not called a second time at that time.

    :param next_call_ns: the timer's next call time.
    :param period_ns: its period (> 0).
    :param now_ns: the clock.
    """
    if next_call_ns > now_ns:
        return 0, next_call_ns
    return 1, next_call_ns + ((now_ns - next_call_ns) // period_ns + 1) * period_ns


def clock_jumps(input_times: Iterable[int]) -> list[tuple[int, int]]:
    """Return the (from, to) log times, ns, of the gaps over :data:`CLOCK_JUMP_NS`."""
    jumps = []
    latest = None
    for t in input_times:
        t = int(t)
        if latest is not None and t - latest > CLOCK_JUMP_NS:
            jumps.append((latest, t))
        latest = t if latest is None else max(latest, t)
    return jumps


def timer_due_times(params: dict, input_times: Iterable[int]) -> dict[int, bool]:
    """
    Return the clock ticks of a replay on the bag's clock: time -> whether a timer is due.

    The replay's timer model (:meth:`OfflineNode.advance`, and a node on simulated time that
    started before the bag, as rcl times it): every timer fires at the first input's time,
    then at each multiple of its period (rcl counts periods from the timer's creation, at clock
    0, and fires a timer once when the clock passes one or more of its due times). The ticks
    are the input times and the due times up to the last input, except inside a gap between
    inputs longer than :data:`CLOCK_JUMP_NS`: the clock jumps over it to the next input, whose
    tick makes every timer due in the gap ready (:func:`rcl_timer_calls`).

    :param params: the node's parameters (dotted names, defaults filled in).
    :param input_times: the inputs' log times, ns, in order.
    """
    times = [int(t) for t in input_times]
    if not times:
        return {}
    ticks = dict.fromkeys(times, False)
    ticks[times[0]] = True
    # the stretches the clock runs through, between its jumps
    jumps = clock_jumps(times)
    spans = list(zip([times[0]] + [b for _, b in jumps], [a for a, _ in jumps] + [max(times)]))
    for period in timer_periods(params):
        next_due = first_due(period, times[0])
        for k, (t0, t1) in enumerate(spans):
            if k:  # the jump's tick: the timers due in the gap are ready at t0
                calls, next_due = rcl_timer_calls(next_due, period, t0)
                if calls:
                    ticks[t0] = True
            for t in range(next_due, t1 + 1, period):
                ticks[t] = True
            _, next_due = rcl_timer_calls(next_due, period, t1)  # past the stretch
    return ticks


#: Topics of the node's outputs compared against the goldens (plan outputs, no wall-clock).
PLAN_OUTPUTS = bag_io.FINGER_OUTPUTS + bag_io.DAMPING_OUTPUTS


@dataclass
class ReplaySummary:
    """
    What a replay did.

    :ivar messages_in: input messages fed to the planner.
    :ivar messages_out: output messages written.
    :ivar plans: plans computed.
    :ivar infeasible: plans whose target was not met (nearest plan published).
    :ivar rejected: input messages the planner rejected (NaN, wrong size, wrong frame).
    :ivar skipped: topics not fed (unknown name or type), topic -> (schema name, count).
    :ivar skip_reasons: topic -> why it was skipped (every skipped topic).
    :ivar compared: output messages compared with outputs recorded in the input bag.
    :ivar max_deviation: largest absolute difference of any compared value (NaN when none).
    :ivar deviation_by_topic: topic -> largest absolute difference.
    :ivar mismatches: count mismatches or non-numeric differences, described.
    :ivar per_plan: the outputs were compared plan by plan (a node's own recording on its
        wall clock, :func:`compare_plans`), not message by message.
    :ivar clock_jumps: (from, to) log times, ns, of the gaps between inputs longer than
        :data:`CLOCK_JUMP_NS`, over which the clock jumped (the timers fired once after each).
    :ivar namespace: the namespace of the node whose own recording IN is ('' at the root): its
        topics were read without it (:func:`recording_namespace`).
    :ivar bag_duration_s: recorded duration of the inputs, s.
    :ivar wall_time_s: time the replay took, s (the replay loop: not reading, writing or
        comparing).
    :ivar read_time_s: time reading IN took, s (offline replay; not in :meth:`to_dict`).
    :ivar write_time_s: time writing OUT took, s (offline replay; not in :meth:`to_dict`).
    :ivar notes: what the reader of the summary must know to judge it (a bag cut short, inputs
        a live node did not take), one sentence each.
    :ivar input_topics: the node's input topics that were replayed (not in :meth:`to_dict`).
    :ivar not_compared: why the outputs IN holds were not compared ('' when they were, or
        when it holds none): a live node at the recorded rate that did not take every input.
    :ivar mismatched_topics: the topics of ``mismatches`` compared message by message (not in
        :meth:`to_dict`).
    """

    messages_in: int = 0
    messages_out: int = 0
    plans: int = 0
    infeasible: int = 0
    rejected: int = 0
    skipped: dict[str, tuple[str, int]] = field(default_factory=dict)
    skip_reasons: dict[str, str] = field(default_factory=dict)
    compared: int = 0
    max_deviation: float = math.nan
    deviation_by_topic: dict[str, float] = field(default_factory=dict)
    mismatches: list[str] = field(default_factory=list)
    per_plan: bool = False
    clock_jumps: list[tuple[int, int]] = field(default_factory=list)
    namespace: str = ''
    bag_duration_s: float = 0.0
    wall_time_s: float = 0.0
    read_time_s: float = 0.0
    write_time_s: float = 0.0
    notes: list[str] = field(default_factory=list)
    input_topics: frozenset[str] = frozenset()
    not_compared: str = ''
    mismatched_topics: set[str] = field(default_factory=set)

    @property
    def speed(self) -> float:
        """Return recorded duration / wall time (x real time)."""
        return self.bag_duration_s / self.wall_time_s if self.wall_time_s > 0 else math.inf

    def one_line(self) -> str:
        """Return the summary in one line."""
        dev = ('' if not self.compared else
               f', max deviation {self.max_deviation:.3g} over {self.compared} messages')
        return (f'{self.messages_in} in, {self.messages_out} out, {self.plans} plans, '
                f'{self.infeasible} infeasible, {self.rejected} rejected{dev}')

    def to_dict(self) -> dict:
        """Return the JSON form."""
        return {'messages_in': self.messages_in, 'messages_out': self.messages_out,
                'plans': self.plans, 'infeasible': self.infeasible, 'rejected': self.rejected,
                'skipped': {t: {'type': s, 'count': c,
                                'reason': self.skip_reasons.get(t, NOT_AN_INPUT)}
                            for t, (s, c) in self.skipped.items()},
                'compared': self.compared,
                'max_deviation': None if math.isnan(self.max_deviation) else self.max_deviation,
                'deviation_by_topic': self.deviation_by_topic, 'mismatches': self.mismatches,
                'per_plan': self.per_plan, 'clock_jumps': [list(j) for j in self.clock_jumps],
                'namespace': self.namespace, 'notes': self.notes,
                'bag_duration_s': self.bag_duration_s, 'wall_time_s': self.wall_time_s,
                'not_compared': self.not_compared}

    def report(self) -> str:
        """Return the multi-line summary printed by the command."""
        lines = [f'messages in:  {self.messages_in}', f'messages out: {self.messages_out}',
                 f'plans:        {self.plans}', f'infeasible:   {self.infeasible}',
                 f'rejected:     {self.rejected}']
        lines.extend(f'note: {n}' for n in self.notes)
        if self.namespace:
            lines.append(f'recorded by the node in namespace {self.namespace}: its topics are '
                         'read without it')
        for topic, (schema, count) in sorted(self.skipped.items()):
            lines.append(f'skipped {topic} ({schema or "no schema"}, {count} messages): '
                         + self.skip_reasons.get(topic, NOT_AN_INPUT))
        if self.compared:
            how = (" plan by plan (a node's own recording on its wall clock: the steps of its "
                   'timers are not compared)' if self.per_plan else '')
            worst = [t for t, d in self.deviation_by_topic.items() if d == math.inf]
            rest = [d for d in self.deviation_by_topic.values() if d < math.inf]
            where = ''
            if worst and rest:  # say which: often only a count of /diagnostics or markers
                named = ', '.join(sorted(worst)[:3]) + (' ...' if len(worst) > 3 else '')
                where = (f' (on {len(worst)} of {len(self.deviation_by_topic)} topics: '
                         f'{named}; the others at most {max(rest):.3g})')
            lines.append(f'compared with the recorded outputs{how}: {self.compared} messages, '
                         f'max deviation {self.max_deviation:.3g}{where}')
            for topic, dev in sorted(self.deviation_by_topic.items()):
                lines.append(f'  {topic}: {dev:.3g}')
        if self.not_compared:
            lines.append(f'not compared with the recorded outputs: {self.not_compared}')
        for m in self.mismatches[:10]:
            lines.append(f'mismatch: {m}')
        if len(self.mismatches) > 10:
            lines.append(f'(and {len(self.mismatches) - 10} more mismatches: --json lists all)')
        for a, b in self.clock_jumps[:10]:
            lines.append(f'clock jump: {(b - a) / 1e9:.9g} s without input, from log time {a} '
                         f'to {b} ns: the timers fired once after it, not for every period')
        if len(self.clock_jumps) > 10:
            lines.append(f'(and {len(self.clock_jumps) - 10} more clock jumps: --json lists '
                         'all)')
        if self.wall_time_s > 0:
            lines.append(f'{self.bag_duration_s:.3f} s of recording in {self.wall_time_s:.3f} s '
                         f'({self.speed:.1f}x real time)')
        return '\n'.join(lines)


# --- the node's behaviour, offline --------------------------------------------------------
# Messages are built by compliance_planner.outputs, the translation the node publishes with;
# OfflineNode mirrors the node's callbacks and timers (planner_node.CompliancePlannerNode):
# which input steps the core, when /diagnostics goes out, what the timers do.

#: Exceptions the node's step catches (it logs them and publishes nothing).
_STEP_ERRORS = (CompliancePlannerError, ValueError, np.linalg.LinAlgError)


def _build(params_file, node_name: str, full_name: str | None = None):
    """Return (core, hand, flat parameters with defaults) as the node builds them."""
    import compliance_planner.parameters as prm
    values = prm.read_parameter_files(params_file, node_name=node_name, full_name=full_name)
    label = params_label(params_file)
    try:
        specs = prm.parameter_specs(values.get('hand.fingers') or ())
    except InputError as exc:
        raise InputError('params', f'{label}: {exc}') from exc
    values = prm.with_defaults(values, specs)
    try:
        core, hand, _ = prm.build_core(values)
    except InputError as exc:
        raise InputError('params', f'{label}: {exc}') from exc
    return core, hand, values


def params_label(params_file, *, names: bool = False) -> str:
    """Return a parameter file, or the files layered, as messages and metadata name them."""
    from compliance_planner.parameters import parameter_files
    return ', '.join(p.name if names else str(p) for p in parameter_files(params_file))


def build_core(params_file: str | Path, *, node_name: str = bag_io.NODE_NAME,
               full_name: str | None = None):
    """
    Build the planner core as the node does (``parameters.build_core``), from its file.

    :param full_name: the full name of the node whose parameter keys are read (a recording's
        node, :func:`recorded_node`; ``parameters.read_parameter_files``).
    :return: (core, flat parameters with defaults).
    :raises InputError: if a parameter is invalid.
    """
    core, _, values = _build(params_file, node_name, full_name)
    return core, values


@dataclass
class StepRecord:
    """
    One step that published outputs offline.

    :ivar t_ns: log time.
    :ivar cause: index (in the replayed inputs) of the input whose callback stepped, or None
        for a timer step.
    :ivar planned: a new plan was computed.
    :ivar feasible: the plan met the target.
    :ivar reached: every finger's published setpoint is its target (no rate limit active).
    :ivar messages: (topic, ordinal of the message on its topic).
    """

    t_ns: int
    cause: int | None
    planned: bool
    feasible: bool
    reached: bool
    messages: list[tuple[str, int]]


class OfflineNode:
    """
    The planner node's callbacks, timers and publishing on a recorded timeline, without ROS.

    :meth:`feed` takes one recorded input and returns what the node publishes in that
    callback, as (topic, log time ns, message); :meth:`advance` runs the node's timers due up
    to a time (watchdog or publish timer, diagnostics, markers, in the node's creation order;
    each fires at the first message's time, then at the multiples of its period:
    :func:`timer_due_times`, the timing of a node on the bag's clock). Messages are built by
    :mod:`compliance_planner.outputs`, the node's translation: each step's stiffness,
    damping (:attr:`damping`, the node's ``DampingOutputs``) and achieved stiffness messages,
    in the node's publish order, as
    :class:`~compliance_planner.cdr.SerializedArray` objects (their CDR bytes, with
    ``layout`` and ``data``: ``outputs.StepMessages.serialized``); ``/diagnostics`` with the
    damping values and errors the node adds (not its adapters' statuses: no adapter runs
    offline) and ``~/markers`` as :class:`~compliance_planner.outputs.PlainMessage` objects.
    """

    def __init__(self, params_file: str | Path | Sequence[str | Path], *,
                 node_name: str = bag_io.NODE_NAME, full_name: str | None = None) -> None:
        """
        Build the planner core and the damping outputs from the node's parameter file.

        ``full_name``: the node whose parameter keys are read, when not ``node_name`` at the
        root (a namespaced node's own recording: :func:`recorded_node`).
        """
        self.core, self.hand, params = _build(params_file, node_name, full_name)
        self.damping = DampingOutputs(self.hand, damping_settings(params))
        self.fingers = self.core.config.fingers
        self.node_name = node_name
        self._label = outputs.status_label('/' + node_name)  # as the node, at the root
        self.mode = str(params.get('publish.mode', 'on_input'))
        self.base_frame = str(params['hand.base_frame'])
        self.marker_scale = float(params.get('publish.marker_scale', 2.0e-5))
        self._kit = outputs.plain_kit()
        self._messages = outputs.StepMessages(
            self._kit, {f: tuple(self.core.config.joints[f]) for f in self.fingers})
        self._topic = {}  # relative -> resolved names
        # [period ns, callback]: the node's timers in creation order
        callbacks = tuple(self._guard(c) for c in (
            self._on_timer, self._on_diagnostics_timer, self._on_markers))
        self._timers = [list(pc) for pc in zip(timer_periods(params), callbacks)]
        #: (log time ns, callback, error) of each timer callback that raised: the node's
        #: guard logs it and the node goes on (so does the replay, saying so in a note)
        self.timer_errors: list[tuple[int, str, str]] = []
        self._next: list[int] | None = None
        self._clock_ns: int | None = None  # the time advanced to last
        #: (from, to) log times, ns, of the clock jumps (gaps over CLOCK_JUMP_NS) replayed
        self.clock_jumps: list[tuple[int, int]] = []
        self._last_output = None
        self._last_status_key = None
        self._pace = DiagnosticsPace()
        self._markers_dirty = False
        self._out: list[tuple[str, int, Any]] = []
        self._count: dict[str, int] = {}
        self._cause: int | None = None
        self.steps: list[StepRecord] = []

    # --- publishing ---

    def _emit(self, topic: str, t_ns: int, msg: Any) -> tuple[str, int]:
        name = self._topic.get(topic)
        if name is None:
            name = self._topic[topic] = outputs.resolve_topic(topic, self.node_name)
        n = self._count.get(name, 0)
        self._count[name] = n + 1
        self._out.append((name, t_ns, msg))
        return name, n

    def _publish(self, out, t_ns: int) -> None:
        dampings = self.damping.compute_step(out.fingers)  # as the node, after the stiffness
        sent = [self._emit(topic, t_ns, msg)
                for topic, msg in self._messages.serialized(out, dampings=dampings)]
        self.steps.append(StepRecord(t_ns, self._cause, out.planned, out.feasible,
                                     all(f.target_reached for f in out.fingers), sent))
        self._last_output = out
        self._markers_dirty = True

    def _status_key(self, now: float) -> tuple:
        """Return the node's status key without the adapters' part (no adapters offline)."""
        return self.core.status_key(now), damping_status_key(self.damping)

    def _publish_diagnostics(self, t_ns: int) -> None:
        now = t_ns * 1e-9  # as the node: clock ns * 1e-9
        msg = outputs.diagnostics_message(
            self._kit, damping_statuses(self.core.diagnostics(now), self.damping),
            outputs.diagnostics_stamp_ns(self._last_output, t_ns), hardware_id=self.base_frame,
            label=self._label)
        self._emit(outputs.DIAGNOSTICS_TOPIC, t_ns, msg)
        self._last_status_key = self._status_key(now)
        self._pace.published(now)

    def _diagnostics_event(self, t_ns: int, rejected: str | None = None) -> None:
        """As the node: an event's ``/diagnostics`` (a rejection of an input), as paced."""
        if self._pace.event(t_ns * 1e-9, rejected):
            self._publish_diagnostics(t_ns)

    def _step(self, t_ns: int, *, always: bool = False) -> None:
        now = t_ns * 1e-9  # as the node: clock ns * 1e-9
        try:
            out = self.core.step(now, always=always)
        except _STEP_ERRORS:
            out = None
        if out is not None:
            self._publish(out, t_ns)
        if self._status_key(now) != self._last_status_key:
            self._diagnostics_event(t_ns)
        elif self._pace.pending:  # what was held back is what went out last: nothing new
            self._pace.pending = False

    def _after_input(self, accepted: bool, t_ns: int, topic: str) -> None:
        if not accepted:
            self._diagnostics_event(t_ns, topic)
        elif self.mode == 'on_input':
            self._step(t_ns)

    def _rejected(self, topic: str, exc: Exception, t_ns: int) -> None:
        self.core.reject_message(topic, exc)
        self._diagnostics_event(t_ns, topic)

    # --- timers ---

    def _on_timer(self, t_ns: int) -> None:
        self._step(t_ns, always=self.mode == 'timer')

    def _on_diagnostics_timer(self, t_ns: int) -> None:
        self._publish_diagnostics(t_ns)

    def _on_markers(self, t_ns: int) -> None:
        if self._last_output is None or not self._markers_dirty:
            return
        msg = outputs.markers_message(self._kit, self._last_output, frame_id=self.base_frame,
                                      marker_scale=self.marker_scale,
                                      tip_positions=self.core.tip_positions)
        self._emit(outputs.MARKERS_TOPIC, t_ns, msg)
        self._markers_dirty = False

    def _take(self) -> list[tuple[str, int, Any]]:
        out, self._out = self._out, []
        return out

    def _guard(self, callback):
        """Return a timer callback whose exceptions are kept, as the node's guard logs them."""
        def guarded(t_ns: int) -> None:
            try:
                callback(t_ns)
            except Exception as exc:  # noqa: B902 - a callback must never stop the node
                self.timer_errors.append((int(t_ns), callback.__name__, repr(exc)))
        return guarded

    def advance(self, t_ns: int) -> list[tuple[str, int, Any]]:
        """Run the timers due at or before ``t_ns``; return what they published."""
        self._cause = None
        if self._next is None:  # the clock starts: every timer fires (see timer_due_times)
            for _, callback in self._timers:
                callback(t_ns)
            self._next = [first_due(period, t_ns) for period, _ in self._timers]
        elif t_ns - self._clock_ns > CLOCK_JUMP_NS:  # a jump: as rcl, not period by period
            self.clock_jumps.append((self._clock_ns, t_ns))
            for i, (period, callback) in enumerate(self._timers):  # in creation order
                calls, self._next[i] = rcl_timer_calls(self._next[i], period, t_ns)
                if calls:
                    callback(t_ns)
        self._clock_ns = t_ns if self._clock_ns is None else max(self._clock_ns, t_ns)
        while True:
            due = min(self._next)
            if due > t_ns:
                break
            i = self._next.index(due)  # ties: creation order, as the executor takes them
            self._timers[i][1](due)
            self._next[i] += self._timers[i][0]
        return self._take()

    def run(self, inputs: list, *, release: bool = False) -> list[tuple[str, int, Any]]:
        """
        Replay recorded inputs in order, the timers due before each.

        :meth:`advance` to each input's log time, then its callback (:meth:`feed`, its index
        in ``inputs`` as the cause).

        :param inputs: BagMessages (``topic``, ``log_time``, ``message``), log-time order.
        :param release: set each entry of ``inputs`` to None once fed (the offline replay lets
            the decoded inputs go).
        :return: everything published, as (topic, log time ns, message).
        """
        produced: list[tuple[str, int, Any]] = []
        for i in range(len(inputs)):
            m = inputs[i]
            if release:
                inputs[i] = None
            produced += self.advance(m.log_time)
            produced += self.feed(m.topic, m.message, m.log_time, index=i)
        return produced

    def feed(self, topic: str, msg: Any, t_ns: int, *, index: int | None = None
             ) -> list[tuple[str, int, Any]]:
        """
        Run the node's callback of one input received at ``t_ns``; return what it published.

        :param topic: the input topic (:data:`~compliance_planner.bag_io.INPUT_TOPICS`).
        :param msg: the decoded message.
        :param t_ns: receive time (the log time), ns.
        :param index: the input's index, kept in :attr:`steps` as the cause.
        """
        now = t_ns * 1e-9  # as the node: clock ns * 1e-9
        self._cause = index
        if isinstance(msg, bag_io.UndecodableMessage):  # as the node: bytes it cannot decode
            name = topic.lstrip('/')
            self._rejected(name, undecodable(name, msg.error), t_ns)
            return self._take()
        try:
            self._callback(topic, msg, t_ns, now)
        except Exception as exc:  # noqa: B902 - as the node's guard: that input is rejected
            self._rejected(topic.lstrip('/'), exc, t_ns)
        return self._take()

    def _callback(self, topic: str, msg: Any, t_ns: int, now: float) -> None:
        """Run the node's ``_on_*`` callback of an input: its message converted, then the core."""
        core = self.core
        if topic == '/joint_states':
            d = conv.joint_state_to_numpy(msg)
            if not core.on_joint_states(d.names, d.positions, stamp_ns=d.stamp_ns, now=now):
                self._diagnostics_event(t_ns, 'joint_states')
            elif self.mode == 'on_input' and core.plan_pending:
                self._step(t_ns)
        elif topic == '/contacts':
            d = conv.pose_array_to_numpy(msg)
            self._after_input(core.on_contacts(d.positions, d.quaternions, frame_id=d.frame_id,
                                               stamp_ns=d.stamp_ns, now=now), t_ns, 'contacts')
        elif topic == '/compliance_frame':
            d = conv.pose_stamped_to_numpy(msg)
            self._after_input(core.on_compliance_frame(
                d.position, d.quaternion, frame_id=d.frame_id, stamp_ns=d.stamp_ns, now=now),
                t_ns, 'compliance_frame')
        elif topic == '/desired_stiffness':
            self._after_input(core.on_desired(conv.float64_array_values(msg), stamp_ns=t_ns,
                                              now=now), t_ns, 'desired_stiffness')
        elif topic == '/desired_stiffness_weights':
            self._after_input(core.on_weights(conv.float64_array_values(msg), stamp_ns=t_ns,
                                              now=now), t_ns, 'desired_stiffness_weights')


# --- comparing with recorded outputs ------------------------------------------------------


def _numbers(msg: Any) -> np.ndarray | None:
    data = getattr(msg, 'data', None)
    if data is None:
        return None
    return np.asarray(data, dtype=float).reshape(-1)


def _layout(msg: Any) -> tuple:
    layout = getattr(msg, 'layout', None)
    if layout is None:
        return ()
    return (tuple((str(d.label), int(d.size), int(d.stride)) for d in layout.dim),
            int(layout.data_offset))


def _differences(va: np.ndarray, vb: np.ndarray) -> np.ndarray:
    """
    Return |a - b| element-wise, same shapes: 0 where both are NaN or the same inf.

    NaN where a NaN meets a number (inf - inf, too, is NaN: hence the equality test).
    """
    same = (np.isnan(va) & np.isnan(vb)) | (va == vb)
    with np.errstate(invalid='ignore'):
        return np.where(same, 0.0, np.abs(va - vb))


def _values_deviation(va: np.ndarray, vb: np.ndarray) -> float:
    """Return max |a - b| (NaN equals NaN, inf the same inf; a NaN against a number is inf)."""
    if va.shape != vb.shape:
        return math.inf
    d = float(np.max(_differences(va, vb), initial=0.0))
    return d if not math.isnan(d) else math.inf


def _values_difference(va: np.ndarray, vb: np.ndarray) -> str:
    """Say how two arrays whose deviation is inf differ: their sizes, or the first value."""
    if va.shape != vb.shape:
        return f'{va.size} values recorded, {vb.size} produced'
    i = int(np.argmax(~(_differences(va, vb) < math.inf)))  # the first NaN or inf difference
    return f'data[{i}]: recorded {float(va[i])!r}, produced {float(vb[i])!r}'


def _first_difference(a: Any, b: Any, path: str = '') -> str:
    """
    Name the first field where two canonical messages differ beyond rounding, with both values.

    As :func:`_struct_deviation` compares them: ``status[0].message: recorded '...',
    produced '...'`` (texts cut to 80 characters).
    """
    def shown(v):
        text = repr(v)
        return text if len(text) <= 80 else text[:77] + '...'
    if isinstance(a, dict) and isinstance(b, dict) and a.keys() == b.keys():
        for k in a:
            if _struct_deviation(a[k], b[k]) == math.inf:
                return _first_difference(a[k], b[k], f'{path}.{k}' if path else str(k))
    elif isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b)):
            if _struct_deviation(x, y) == math.inf:
                return _first_difference(x, y, f'{path}[{i}]')
    elif isinstance(a, list) and isinstance(b, list):
        return f'{path or "message"}: {len(a)} items recorded, {len(b)} produced'
    return f'{path or "message"}: recorded {shown(a)}, produced {shown(b)}'


def log_times(items: Iterable[tuple[str, int, Any]]) -> dict[str, list[int]]:
    """Return topic -> the log times (ns) of (topic, log time, message) items, in order."""
    times: dict[str, list[int]] = {}
    for topic, t, _ in items:
        times.setdefault(topic, []).append(int(t))
    return times


def _compare_times(topic: str, ta: list[int], tb: list[int], summary: ReplaySummary) -> None:
    """Add a mismatch when messages of a topic are published at other times than recorded."""
    late = [k for k, (a, b) in enumerate(zip(ta, tb)) if a != b]
    if late:
        k = late[0]
        more = f' (and {len(late) - 1} more)' if len(late) > 1 else ''
        summary.mismatches.append(f'{topic}[{k}]: published at log time {tb[k]} ns, recorded '
                                  f'at {ta[k]} ns{more}')
        summary.mismatched_topics.add(topic)


def compare_outputs(recorded: dict[str, list], produced: dict[str, list],
                    summary: ReplaySummary, *, topics: Iterable[str] | None = None,
                    recorded_times: dict[str, list[int]] | None = None,
                    produced_times: dict[str, list[int]] | None = None) -> None:
    """
    Compare produced outputs with recorded ones, message by message in order, per topic.

    Float64MultiArray topics are compared by value (NaN equals NaN) and layout; other topics
    field by field, floats by value and everything else (strings, ints) for equality (both
    decoded from CDR, so defaults compare alike). With both ``recorded_times`` and
    ``produced_times``, each message's log time too (exactly: a replay on the bag's clock
    publishes at the recorded times; the Float64MultiArray outputs carry no stamp, so only
    their log times show when they were published). Fills ``compared``, ``max_deviation``,
    ``deviation_by_topic`` and ``mismatches``.

    :param recorded: topic -> messages decoded from the input bag.
    :param produced: topic -> messages produced by the replay (decoded or PlainMessage).
    :param topics: restrict to these topics (default every recorded output topic).
    :param recorded_times: topic -> the recorded messages' log times, ns (:func:`log_times`).
    :param produced_times: topic -> the produced messages' log times, ns.
    """
    names = sorted(recorded) if topics is None else sorted(t for t in topics if t in recorded)
    worst = 0.0
    timed = recorded_times is not None and produced_times is not None
    for topic in names:
        a, b = recorded.get(topic, []), produced.get(topic, [])
        before = len(summary.mismatches)
        if len(a) != len(b):
            summary.mismatches.append(f'{topic}: {len(a)} recorded, {len(b)} produced')
        if timed:
            _compare_times(topic, recorded_times.get(topic, []), produced_times.get(topic, []),
                           summary)
        if not (a and b):  # nothing to compare: no deviation to show for it
            if len(summary.mismatches) > before:
                summary.mismatched_topics.add(topic)
            continue
        dev = 0.0
        for k, (ra, rb) in enumerate(zip(a, b)):
            summary.compared += 1
            va, vb = _numbers(ra), _numbers(rb)
            if va is None or vb is None:
                ca, cb = _canonical(ra), _canonical(rb)
                d = _struct_deviation(ca, cb)
                if d == math.inf:
                    summary.mismatches.append(f'{topic}[{k}]: {_first_difference(ca, cb)}')
                dev = max(dev, d)
                continue
            if _layout(ra) != _layout(rb):
                summary.mismatches.append(f'{topic}[{k}]: layout differs')
                dev = math.inf
            d = _values_deviation(va, vb)
            if d == math.inf:
                summary.mismatches.append(f'{topic}[{k}]: {_values_difference(va, vb)}')
            dev = max(dev, d)
        summary.deviation_by_topic[topic] = dev
        worst = max(worst, dev)
        if len(summary.mismatches) > before:
            summary.mismatched_topics.add(topic)
    if summary.compared:
        summary.max_deviation = worst


def planner_diagnostics(messages: Sequence, recorded_label: str, label: str, *,
                        adapters: bool) -> tuple[list, str | None, list[str]]:
    """
    Return the planner's own recorded ``/diagnostics``, named as the replay names them.

    A bag's ``/diagnostics`` may hold other nodes' statuses (a hand driver's, the other
    hand's planner): only those named ``<recorded_label>: ...`` (:func:`outputs.status_label`
    of the node that recorded) are the planner's; they are renamed ``<label>: ...``, and a
    message with none of them is left out, and so is its ``outputs`` status
    (:data:`outputs.GRAPH_STATUS`: another node on its finger topics). Statuses of the
    node's adapters (``<recorded_label>: adapter <name>``) come with ``/diagnostics``
    messages of their own when they change: a replay that runs no adapter (``adapters``
    False, offline) cannot compare ``/diagnostics`` then.

    :param messages: the recorded ``/diagnostics`` (BagMessages, log-time order).
    :param recorded_label: the recording node's status label.
    :param label: the replay's status label.
    :param adapters: whether the replay runs the node's adapters.
    :return: (the planner's messages, with plain dicts as messages; why ``/diagnostics``
        cannot be compared, or None; the other nodes' status labels seen, sorted).
    """
    prefix = recorded_label + ': '
    graph = prefix + outputs.GRAPH_STATUS  # (the DDS graph's: no replay has it)
    kept, others, adapter_names = [], set(), set()
    for m in messages:
        d = _plain(m.message)
        mine = []
        for st in d.get('status', []):
            name = str(st.get('name', ''))
            if not name.startswith(prefix):
                others.add(name.split(': ', 1)[0])
                continue
            if name == graph:
                continue
            if name.startswith(prefix + 'adapter '):
                adapter_names.add(name[len(prefix) + len('adapter '):])
            mine.append(dict(st, name=label + name[len(recorded_label):]))
        if mine:
            kept.append(replace(m, message=dict(d, status=mine)))
    if adapter_names and not adapters:
        return [], (f'the node ran adapters ({", ".join(sorted(adapter_names))}), whose '
                    'statuses the offline replay does not have and whose changes publish '
                    '/diagnostics of their own'), sorted(others)
    if messages and not kept:
        return [], (f'it holds no status of {recorded_label} (only of: '
                    f'{", ".join(sorted(others))})'), sorted(others)
    return kept, None, sorted(others)


def compare_recorded(recorded: dict[str, list], produced: list[tuple[str, int, Any]],
                     summary: ReplaySummary, *, node_name: str,
                     end_ns: int | None = None, recorded_label: str | None = None,
                     adapters: bool = False) -> None:
    """
    Compare a replay on the bag's clock with the recorded outputs: messages and log times.

    A bag cut short (:data:`CUT_SHORT` in the summary's notes) is compared without what its
    cut took from the recording (:func:`within_cut`), offline and live alike. The replay ends
    at its last input (``end_ns``, given for a node's own recording, :func:`node_recording`):
    what the node recorded after it is not compared (:func:`after_the_last_input`), and a
    note says so when the rest compares. ``/diagnostics``: the planner's statuses only
    (:func:`planner_diagnostics`), a note naming what is left out.

    :param recorded: topic -> the recorded outputs (BagMessages, log-time order).
    :param produced: what the replay published, as (topic, log time, message).
    :param end_ns: the log time of the last input replayed, ns (None: compare everything).
    :param recorded_label: the status label of the node that recorded (default the replay's,
        :func:`outputs.status_label` of ``/<node_name>``).
    :param adapters: whether the replay runs the node's adapters (live) or not (offline).
    """
    label = outputs.status_label('/' + node_name)
    diagnostics = recorded.get(outputs.DIAGNOSTICS_TOPIC)
    if diagnostics:
        recorded = dict(recorded)
        kept, why, others = planner_diagnostics(diagnostics, recorded_label or label, label,
                                                adapters=adapters)
        if why:
            del recorded[outputs.DIAGNOSTICS_TOPIC]
            summary.notes.append(f'{outputs.DIAGNOSTICS_TOPIC} not compared: {why}')
        else:
            recorded[outputs.DIAGNOSTICS_TOPIC] = kept
            if others:
                summary.notes.append(f'{outputs.DIAGNOSTICS_TOPIC}: the statuses of '
                                     f'{", ".join(others)} are not the planner\'s: not '
                                     'compared')
    recorded, after = after_the_last_input(recorded, end_ns)
    if CUT_SHORT in summary.notes:  # what the recording ends before is not a deviation
        produced = within_cut(recorded, produced)
    compare_outputs({t: [m.message for m in ms] for t, ms in recorded.items()},
                    decoded_outputs(produced, node_name), summary,
                    recorded_times={t: [m.log_time for m in ms] for t, ms in recorded.items()},
                    produced_times=log_times(produced))
    if after and not summary.mismatches:
        summary.notes.append(f'{after} recorded output{"s" if after > 1 else ""} after the '
                             f'last input (log time {end_ns} ns) not compared: the replay '
                             'ends there')


def after_the_last_input(recorded: dict[str, list], end_ns: int | None
                         ) -> tuple[dict[str, list], int]:
    """
    Return the recorded outputs up to the last input's log time, and how many were after it.

    A replay publishes nothing after its last input; a node that recorded itself went on
    until it stopped (its timers' steps, the closing tick of ``--live --clock``), which is
    not the replay's to reproduce.

    :param recorded: topic -> the recorded outputs (BagMessages, log-time order).
    :param end_ns: the log time of the last input replayed, ns (None: keep everything).
    """
    if end_ns is None:
        return recorded, 0
    kept = {t: [m for m in ms if m.log_time <= end_ns] for t, ms in recorded.items()}
    return kept, sum(len(ms) for ms in recorded.values()) - sum(len(ms) for ms in kept.values())


def last_recorded_ns(recorded: dict[str, list]) -> int | None:
    """Return the log time of the last recorded output, ns (where a bag cut short ends)."""
    return max((ms[-1].log_time for ms in recorded.values() if ms), default=None)


def within_cut(recorded: dict[str, list], produced: list[tuple[str, int, Any]]
               ) -> list[tuple[str, int, Any]]:
    """
    Return the outputs of a replay that a bag cut short could hold (:data:`CUT_SHORT`).

    The file ends at its last complete record, the outputs in log-time order: what was
    produced after the last recorded output's log time, and at that time more messages of a
    topic than were recorded then, was cut off, not left out by the node.

    :param recorded: topic -> the recorded outputs (BagMessages, log-time order).
    :param produced: what the replay published, as (topic, log time, message), in order.
    """
    t_cut = last_recorded_ns(recorded)
    if t_cut is None:
        return produced
    room = Counter(t for t, ms in recorded.items() for m in ms if m.log_time == t_cut)
    kept = []
    for item in produced:
        topic, t = item[0], item[1]
        if t > t_cut:
            continue
        if t == t_cut:
            if room[topic] <= 0:
                continue
            room[topic] -= 1
        kept.append(item)
    return kept


def answers_in_order(sent: Sequence[int], causes: Sequence[int]) -> list[tuple[int, int]]:
    """
    Return (k, j) pairs: step k of a node answers cause j, both in order.

    A node handles its inputs in order, so its steps answer the causes in order: each cause
    the first step after it was sent (``sent[k]``: the index of the latest input sent, or
    recorded, before step k); a step that comes before its cause was sent is one of the
    node's own (a timer's) and answers none.

    :param sent: per step, the latest input index before it.
    :param causes: the input indices that caused a step, ascending.
    """
    pairs = []
    j = 0
    for k, latest in enumerate(sent):
        if j < len(causes) and causes[j] <= latest:
            pairs.append((k, j))
            j += 1
    return pairs


def compare_plans(input_times: Sequence[int], steps: Sequence[StepRecord],
                  produced: list[tuple[str, int, Any]], recorded: dict[str, list],
                  summary: ReplaySummary, *, node_name: str) -> None:
    """
    Compare the replay's plans with the steps a node recorded on its own wall clock.

    The node's timers woke at other times than a replay's on the bag clock, so its ramp and
    watchdog steps cannot be matched; its plans can. The node records an input before its
    callback plans, so its steps come in input order: step k of the recording (its k-th
    achieved stiffness, and the k-th message of every plan topic with as many) answers the
    next of the replay's plans whose input was recorded before it; a recorded step with no
    such plan left (a timer's) is not compared. Fills ``compared``, ``max_deviation``,
    ``deviation_by_topic`` and ``mismatches`` (a plan the recording has no step for, but in a
    bag cut short (:data:`CUT_SHORT`) one whose answer, as late as the slowest recorded, would
    have come after the bag's last record), and sets ``per_plan``.

    :param input_times: the replayed inputs' log times, ns, in order.
    :param steps: the replay's steps (:attr:`OfflineNode.steps`).
    :param produced: what the replay published, as (topic, log time, message).
    :param recorded: topic -> the recorded outputs (BagMessages, log-time order).
    """
    achieved = outputs.resolve_topic(outputs.ACHIEVED_TOPIC, node_name)
    node_steps = [m.log_time for m in recorded.get(achieved, ())]
    cut = CUT_SHORT in summary.notes
    # a plan topic has one message per step; in a bag cut short the last step may be partly
    # recorded, one message more than the achieved stiffness, which closes a step (the first
    # steps compare; a topic with fewer skipped a step, and would compare shifted)
    topics = [t for t, ms in recorded.items()
              if (len(ms) == len(node_steps) or cut and len(ms) == len(node_steps) + 1)
              and bag_io.known_topic_type(t, node_name=node_name) == bag_io.FLOAT64_MULTI_ARRAY]
    ours: dict[str, list] = {}
    for topic, _, msg in produced:
        ours.setdefault(topic, []).append(msg)
    plans = [s for s in steps if s.planned and s.cause is not None]
    summary.per_plan = True
    summary.compared, summary.max_deviation = 0, math.nan
    summary.deviation_by_topic, summary.mismatches = {}, []
    summary.mismatched_topics = set()
    # per recorded step, the last input recorded before it
    sent = [bisect.bisect_right(input_times, t) - 1 for t in node_steps]
    pairs = answers_in_order(sent, [s.cause for s in plans])
    for k, j in pairs:
        mine = dict(plans[j].messages)
        for topic in topics:
            if topic not in mine or k >= len(recorded[topic]):
                continue
            ra, rb = recorded[topic][k].message, ours[topic][mine[topic]]
            va, vb = _numbers(ra), _numbers(rb)
            same_layout = va is None or vb is None or _layout(ra) == _layout(rb)
            d = (math.inf if va is None or vb is None or not same_layout
                 else _values_deviation(va, vb))
            summary.compared += 1
            if d == math.inf:  # named, as the message-by-message comparison names it
                why = ('the recorded message does not decode' if va is None else
                       'the produced message has no data' if vb is None else
                       'layout differs' if not same_layout else _values_difference(va, vb))
                summary.mismatches.append(f'{topic} of the plan at log time {plans[j].t_ns} '
                                          f'ns (input {plans[j].cause}): {why}')
                summary.mismatched_topics.add(topic)
            summary.deviation_by_topic[topic] = max(summary.deviation_by_topic.get(topic, 0.0),
                                                    d)
    unpaired = plans[len(pairs):]
    if cut and unpaired:
        # the cut took the answers that would have come after the bag's last record: of a
        # plan as late as the slowest answer recorded (with none, every plan when nothing the
        # node published was recorded after the first: the cut came before its answer), and
        # of the first plan left when its answer is there in part (a plan topic with a
        # message more than the steps)
        t_end = max(x for x in (last_recorded_ns(recorded), *input_times[-1:])
                    if x is not None)
        after_first = any(ms and ms[-1].log_time > unpaired[0].t_ns
                          for t, ms in recorded.items() if t not in topics)
        late = max((node_steps[k] - plans[j].t_ns for k, j in pairs),
                   default=0 if after_first else math.inf)
        in_part = any(len(recorded[t]) > len(node_steps) for t in topics)
        unpaired = [s for i, s in enumerate(unpaired)
                    if s.t_ns + late < t_end and not (i == 0 and in_part)]
    for s in unpaired:
        summary.mismatches.append(f'the plan at log time {s.t_ns} ns (input {s.cause}): no '
                                  'step of the node after it')
    if summary.compared:
        summary.max_deviation = max(summary.deviation_by_topic.values())


def _plain(v: Any) -> Any:
    """Return a decoded message as nested dicts and lists (NaN kept as float)."""
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if hasattr(v, '__slots__') and not isinstance(v, (str, bytes)):
        return {k: _plain(getattr(v, k)) for k in v.__slots__}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, (bytes, bytearray)):
        return list(v)
    return v


def _canonical(msg: Any) -> Any:
    """
    Return a decoded message as nested dicts and lists, for comparison.

    A MarkerArray's ellipsoids are compared by shape, ``R diag(scale) R^T`` with R the
    marker's orientation, not by orientation: the principal axes of a stiffness with equal
    principal values are arbitrary, and roundoff turns them (and flips the quaternion's sign).
    """
    d = _plain(msg)
    if isinstance(d, dict) and isinstance(d.get('markers'), list):
        from compliance_planner.spatial import quaternion_to_rotation
        for m in d['markers']:
            o, sc = m['pose']['orientation'], m['scale']
            R = quaternion_to_rotation(np.array([o['x'], o['y'], o['z'], o['w']]))
            shape = R @ np.diag([sc['x'], sc['y'], sc['z']]) @ R.T
            m['pose']['orientation'] = None
            m['scale'] = [float(v) for v in shape.reshape(-1)]
    return d


#: A number written in a diagnostic's text (``%g`` and friends: 0.00131131, -5.04693e-34,
#: inf, nan); digits that go on a name (``tip_01``, ``joint12``, ``f1.x``) are its words.
_NUMBER = re.compile(r'(?<![A-Za-z_\d.])[-+]?(?:(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?'
                     r'|(?<![A-Za-z_])(?:inf|nan)(?![A-Za-z_]))')


#: Numbers in a diagnostic's text within this of each other are alike (rounding of zero).
_ROUNDING_OF_ZERO = Decimal('1e-9')


def _same_number_text(a: str, b: str) -> bool:
    """
    Return True when two numbers written in text agree to what the text can hold.

    Integers (counts, indices: no point or exponent on either side) must be written alike
    (-0 is 0), but for two of six digits: ``%g`` writes a value of six digits
    before the point without one (123457), so those compare as the rest (a count of six
    digits, to one). The rest: within
    1e-9 (a value that is rounding of zero, 5e-34 on one BLAS and 2e-33 on another) or within
    one unit of the last digit (:func:`_last_digit_unit`, the coarser of the two: the 6th
    significant digit of ``%g``, the 9th decimal of a stamp), as the last digit of a value
    computed to 1e-15 may round either way; a changed value beyond that shows in the numeric
    topics.
    """
    if a == b:
        return True
    da, db = a.lstrip('+-'), b.lstrip('+-')
    if da.isdigit() and db.isdigit() and not len(da) == len(db) == 6:
        return da == db and int(a) == int(b)  # (-0 and 0: %g of -0.0 and 0.0)
    try:  # in decimal: a stamp's 19 digits are more than a float holds
        x, y = Decimal(a), Decimal(b)
        if not (x.is_finite() and y.is_finite()):
            return False
        unit = max(_last_digit_unit(x), _last_digit_unit(y))
        # (1.5: the unit, and not two: the last digits of two roundings differ by one)
        return abs(x - y) <= max(_ROUNDING_OF_ZERO, Decimal('1.5') * unit)
    except ArithmeticError:  # an exponent beyond what decimal holds: not alike
        return False


def _last_digit_unit(value: Decimal) -> Decimal:
    """
    Return one unit of a written number's last digit, at most of its 6th significant one.

    ``%g`` leaves out trailing zeros, so ``1e+06`` holds 1.00000e+06 (a unit of 10) and
    ``0.00125`` holds 0.00125000 (1e-8); a stamp's ``1750000000.700000000``, 1e-9.
    """
    if not value:  # a zero holds no digit: only rounding of zero is alike (0 and 1.4 differ)
        return _ROUNDING_OF_ZERO
    written = Decimal((0, (1,), value.as_tuple().exponent))
    return min(written, Decimal((0, (1,), value.adjusted() - 5)))


def _text_deviation(a: str, b: str) -> float:
    """
    Return 0 when two texts are equal but for the rounding of the numbers in them, else inf.

    The words between the numbers must be equal; the numbers, :func:`_same_number_text`.
    """
    if a == b:
        return 0.0
    if _NUMBER.split(a) != _NUMBER.split(b):
        return math.inf
    na, nb = _NUMBER.findall(a), _NUMBER.findall(b)
    if len(na) == len(nb) and all(map(_same_number_text, na, nb)):
        return 0.0
    return math.inf


def _struct_deviation(a: Any, b: Any) -> float:
    """
    Return the largest difference of two messages' floats; inf if anything else differs.

    Strings compare by :func:`_text_deviation` (a diagnostic's values are text).
    """
    if isinstance(a, str) and isinstance(b, str):
        return _text_deviation(a, b)
    if isinstance(a, float) and isinstance(b, float):
        if math.isnan(a) or math.isnan(b):
            return 0.0 if math.isnan(a) and math.isnan(b) else math.inf
        return 0.0 if a == b else abs(a - b)  # (inf - inf is NaN)
    if isinstance(a, dict) and isinstance(b, dict):
        if a.keys() != b.keys():
            return math.inf
        return max((_struct_deviation(a[k], b[k]) for k in a), default=0.0)
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return math.inf
        return max((_struct_deviation(x, y) for x, y in zip(a, b)), default=0.0)
    return 0.0 if a == b else math.inf


def decoded_outputs(items: list[tuple[str, int, Any]], node_name: str) -> dict[str, list]:
    """
    Return produced messages by topic, the non-numeric ones round-tripped through CDR.

    Messages given as CDR bytes (a live node's) are decoded the same way, whatever the type.
    """
    by_topic: dict[str, list] = {}
    other = []
    for topic, t, msg in items:
        if (type(msg) is not bytes and bag_io.known_topic_type(topic, node_name=node_name)
                == bag_io.FLOAT64_MULTI_ARRAY):
            by_topic.setdefault(topic, []).append(msg)
        else:
            by_topic.setdefault(topic, [])
            other.append((topic, t, msg))
    if other:
        buf = io.BytesIO()
        with bag_io.BagRecorder(buf, node_name=node_name, compression='none') as rec:
            for topic, t, msg in other:
                rec.write(topic, msg, t)
        decoded = {}
        for m in bag_io.read_messages(io.BytesIO(buf.getvalue())):
            decoded.setdefault(m.topic, []).append(m.message)
        by_topic.update(decoded)
    return by_topic


# --- offline replay -----------------------------------------------------------------------


@contextmanager
def _gc_paused() -> Iterator[None]:
    """
    Pause the cyclic garbage collector while a bag is read into memory, and while replayed.

    Reading keeps every decoded message -- about ten objects per JointState, 750 000 for a
    60 s bag at 1 kHz -- and makes no reference cycles, yet the collector would traverse the
    growing heap again and again (half the reading time); the replay loop likewise keeps
    every output for OUT.mcap (165 000 for that bag: 11 % of the loop, same peak memory with
    the collector paused). Reference counting frees everything as usual; the collector runs
    again afterwards.
    """
    if not gc.isenabled():
        yield
        return
    gc.disable()
    try:
        yield
    finally:
        gc.enable()


def _split_inputs(source, summary: ReplaySummary, node_name: str,
                  remap: Mapping[str, str] | None = None):
    """Return (inputs in order, recorded outputs by topic) and note skipped topics."""
    with _gc_paused():
        return _split(source, summary, node_name, remap or {})


#: Why a topic the planner does not know is skipped.
NOT_AN_INPUT = 'not an input of the planner'


def _skip_reason(topic: str, type_name: str, node_name: str,
                 info: bag_io.TopicInfo | None = None) -> str:
    """Return why a bag's topic is not fed to the planner nor compared."""
    expected = bag_io.known_topic_type(topic, node_name=node_name)
    if expected is None:
        return NOT_AN_INPUT
    role = 'an input' if topic in bag_io.INPUT_TOPICS else 'an output'
    verb = 'takes' if topic in bag_io.INPUT_TOPICS else 'publishes'
    if not type_name:  # a channel without a schema (schema id 0)
        return f'{role} of the planner, which {verb} {expected}, but its channel has no schema'
    if expected != type_name:
        return f'{role} of the planner, which {verb} {expected}, not this type'
    return (f'{role} of the planner, but {info.message_encoding or "no"} messages with '
            f'{info.schema_encoding or "no"} schema, not CDR with ros2msg' if info is not None
            else f'{role} of the planner, but not readable')


def recording_namespace(source) -> str:
    """
    Return the namespace of the node whose own recording a bag is, or '' (root, or no node).

    The node's recorder (``record.path``) writes its full name (``/right_hand/compliance_planner``)
    in the bag's ``compliance_planner`` metadata; its topics are then under the namespace.
    """
    node = _metadata(source).get('compliance_planner', {}).get('node', '')
    namespace = node.rsplit('/', 1)[0] if node.startswith('/') else ''
    return namespace if namespace not in ('', '/') else ''


#: The node's private output topics, ``~/<name>``: under ``/<node>/<name>``.
_PRIVATE = (outputs.ACHIEVED_TOPIC[2:], outputs.MARKERS_TOPIC[2:])


def _private_topics(source, topics, node_name: str) -> dict[str, str]:
    """
    Return the bag's private topics of the node that recorded it -> the replay's node's.

    A node's private topics (``~/achieved_stiffness``, ``~/markers``) are under its full name:
    the recorded node's (metadata ``node`` of its own recording; for another recorder's bag,
    the node at the root with the default name, ``/compliance_planner``), the replay's node's
    ``/<node_name>``. The rest of the node's topics are under the root names whichever its
    name (docs/bags.md), so these are the recording's that ``--node-name`` renames. A topic
    the bag already holds under the replay node's name is kept.
    """
    recorded, ours = _recorder_name(source, topics, node_name), '/' + node_name.strip('/')
    if recorded == ours:
        return {}
    return {f'{recorded}/{name}': f'{ours}/{name}' for name in _PRIVATE
            if f'{recorded}/{name}' in topics and f'{ours}/{name}' not in topics}


def _recorder_name(source, topics, node_name: str) -> str:
    """
    Return the full name of the node whose outputs a bag holds.

    A node's own recording names it; another recorder's bag is taken as the replay's node's
    when it holds that node's private topics, else as the node at the root with the default
    name (``/compliance_planner``: the goldens, a ``ros2 bag record`` of the node).
    """
    named = recorded_node(source)
    if named:
        return named
    ours = '/' + node_name.strip('/')
    if any(f'{ours}/{name}' in topics for name in _PRIVATE):
        return ours
    return '/' + bag_io.NODE_NAME


def _split(source, summary: ReplaySummary, node_name: str, remap: Mapping[str, str]):
    inputs = []
    recorded = {}
    channels = bag_io.list_topics(source)  # a topic can have several channels
    types = {info.topic: info for info in channels}
    # the node's name of each of the bag's topics: a hand stack's names given with --remap
    # FROM:=TO, and a namespaced node's own recording read without its namespace, as the
    # replay's node (at the root) names its topics
    if remap:
        summary.notes.extend(f'read {a} as {b}' for a, b in remap.items() if a in types)
        missing = [a for a in remap if a not in types]
        if missing:
            summary.notes.append('--remap names topics the bag does not have: '
                                 + ', '.join(missing))
    namespace = recording_namespace(source)
    summary.namespace = namespace
    names = {}
    private = _private_topics(source, types, node_name)
    # the replay node's own private topics, which the bag may hold already (the recorded
    # node's, replayed under its own --node-name): read as they are, not without the namespace
    own = {f'/{node_name.strip("/")}/{name}' for name in _PRIVATE}
    for t in types:
        if t in remap:
            names[t] = remap[t]
        elif t in private:
            names[t] = private[t]
        elif t in own:
            continue
        elif namespace and t.startswith(namespace + '/'):
            names[t] = t[len(namespace):]
    for a, b in private.items():  # (the namespace's own name is said apart)
        if a not in remap and (a[len(namespace):] if namespace else a) != b:
            summary.notes.append(f'read {a} as {b} (a private topic of the recorded node, '
                                 'as the one of the replay node)')
    for m in bag_io.read_messages(source, fast=True, undecodable='keep'):
        if m.topic in names:
            m = replace(m, topic=names[m.topic])
        expected = bag_io.known_topic_type(m.topic, node_name=node_name)
        if expected is None or expected != m.type_name:
            name, count = summary.skipped.get(m.topic, (m.schema_name, 0))
            if not count:
                summary.skip_reasons[m.topic] = _skip_reason(m.topic, m.type_name, node_name)
            summary.skipped[m.topic] = (name, count + 1)
            continue
        if m.topic in bag_io.INPUT_TOPICS:
            inputs.append(m)
        else:
            recorded.setdefault(m.topic, []).append(m)
    for info in channels:  # channels mcap-ros2 cannot decode at all
        topic = names.get(info.topic, info.topic)
        if topic not in summary.skipped and not info.readable:
            summary.skipped[topic] = (info.schema_name, info.message_count)
            summary.skip_reasons[topic] = _skip_reason(topic, info.type_name, node_name, info)
    if not bag_io.closed_properly(source):
        summary.notes.append(CUT_SHORT)
    # in log-time order, ties in file order: MCAP does not require time order in a file, and
    # a bag without a summary is read in file order (with one, this changes nothing)
    by_time = attrgetter('log_time')
    inputs.sort(key=by_time)
    for messages in recorded.values():
        messages.sort(key=by_time)
    last = inputs[-1] if inputs else None
    if last is not None and last.log_time > MAX_STAMP_NS:
        raise bag_io.BagError(f'{last.topic}: log time {last.log_time} ns is past what the '
                              'stamps of the outputs (builtin_interfaces/Time, int32 seconds) '
                              'hold')
    return inputs, recorded


#: The note of a bag that does not end as an MCAP file does.
CUT_SHORT = ('the bag ends without its summary and end magic: it was cut short (a recorder '
             'that was killed, a partial copy), and only its messages up to the last complete '
             'record were read; outputs recorded for the last inputs may be missing from it')

#: The latest time a builtin_interfaces/Time stamp holds (int32 seconds), ns.
MAX_STAMP_NS = conv.STAMP_MAX_NS


def read_inputs(source: str | Path | BinaryIO, *, node_name: str = bag_io.NODE_NAME,
                remap: Mapping[str, str] | None = None):
    """
    Return a bag's planner inputs in log-time order and its recorded outputs by topic.

    :return: (summary with ``skipped`` filled, inputs and topic -> recorded outputs, as
        BagMessages).
    """
    summary = ReplaySummary()
    inputs, recorded = _split_inputs(source, summary, node_name, remap)
    return summary, inputs, recorded


def write_out(out: str | Path | BinaryIO, inputs, produced: list[tuple[str, int, Any]], *,
              node_name: str, metadata: dict[str, str], copy_inputs: bool = True) -> None:
    """
    Write OUT.mcap: the inputs (CDR as recorded) and the outputs, in log-time order.

    At equal log times the inputs come first, each list in its own order: a stable sort by
    log time of the inputs followed by the outputs (a merge, when both are in log-time order
    already, as the offline replay's are).

    :param inputs: the inputs (``topic``, ``log_time`` and ``data``, as BagMessages have).
    :param produced: the outputs, (topic, log time ns, message or CDR bytes).
    """
    _write(out, [(m.topic, m.log_time, m.data) for m in inputs] if copy_inputs else [],
           produced, node_name=node_name, metadata=metadata)


def _write(out: str | Path | BinaryIO, inputs: list[tuple[str, int, bytes]],
           produced: list[tuple[str, int, Any]], *, node_name: str,
           metadata: dict[str, str]) -> None:
    """Write :func:`write_out`'s OUT.mcap from the inputs as (topic, log time, CDR bytes)."""
    merged = inputs + produced
    merged.sort(key=itemgetter(1))
    try:
        with bag_io.BagRecorder(out, node_name=node_name, metadata=metadata) as rec:
            rec.write_many(merged)
    except OSError as exc:  # a full disk, a closed pipe
        raise bag_io.BagError(f'{out}: cannot write: {exc.strerror or exc}') from None


def replay_offline(source: str | Path | BinaryIO, out: str | Path | BinaryIO | None, *,
                   params_file: str | Path | Sequence[str | Path],
                   node_name: str = bag_io.NODE_NAME,
                   copy_inputs: bool = True, node: OfflineNode | None = None,
                   remap: Mapping[str, str] | None = None) -> ReplaySummary:
    """
    Replay a bag's inputs through the node's callbacks and timers offline; write and compare.

    :param source: IN.mcap (path or stream).
    :param out: OUT.mcap (path or stream), or None to write nothing.
    :param params_file: the node's parameter file, or files layered in order (as the node's
        several ``--params-file``: :func:`~compliance_planner.parameters.read_parameter_files`).
    :param node_name: the node's name (its private topics are ``/<node_name>/...``).
    :param copy_inputs: also write the inputs to OUT (as the node's recorder does).
    :param node: the OfflineNode to run (default a new one; pass one to read its
        :attr:`~OfflineNode.steps` afterwards).
    :param remap: a bag's topic -> the node's topic it is read as (``--remap FROM:=TO``:
        a hand stack's names for the inputs, ``/right_hand/joint_states`` say).
    :return: the summary.
    """
    start = time.perf_counter()
    summary, inputs, recorded = read_inputs(source, node_name=node_name, remap=remap)
    summary.read_time_s = time.perf_counter() - start
    # a node's own recording: the parameter keys that node read (its namespace's, not another's)
    full_name = recorded_node(source)
    node = node or OfflineNode(params_file, node_name=node_name, full_name=full_name)
    import compliance_planner.parameters as prm
    summary.notes.extend(prm.parameter_key_notes(params_file, node_name=node_name,
                                                 full_name=full_name))
    inputs = skip_unsubscribed(inputs, node.core.config.contact_source, summary)
    # what OUT.mcap needs of the inputs; each decoded input is let go once fed (the garbage
    # collector, which runs in the loop, need not traverse the fed ones)
    records = [(m.topic, m.log_time, m.data) for m in inputs]
    start = time.perf_counter()  # the replay loop only: not reading, model loading, writing
    with _gc_paused():  # the outputs kept for OUT.mcap grow as the inputs did when read
        produced = node.run(inputs, release=True)
    summary.wall_time_s = time.perf_counter() - start
    summary.messages_in = len(records)
    summary.input_topics = frozenset(r[0] for r in records)
    summary.messages_out = len(produced)
    summary.plans = node.core.plan_count
    summary.rejected = node.core.rejected_count
    summary.infeasible = node.core.infeasible_count
    summary.clock_jumps = list(node.clock_jumps)
    if node.timer_errors:
        t, name, error = node.timer_errors[0]
        n = len(node.timer_errors)
        summary.notes.append(f'a timer callback of the node raised ({n} time'
                             f'{"s" if n > 1 else ""}; the node logs each and goes on); the '
                             f'first, {name} at log time {t} ns: {error}')
    if records:
        summary.bag_duration_s = (records[-1][1] - records[0][1]) / 1e9
    if out is not None:
        start = time.perf_counter()
        _write(out, records if copy_inputs else [], produced, node_name=node_name,
               metadata={'replay': 'offline', 'params': params_label(params_file, names=True)})
        summary.write_time_s = time.perf_counter() - start
    if recorded:
        own = node_recording(source)
        compare_recorded(recorded, produced, summary, node_name=node_name,
                         end_ns=records[-1][1] if own and records else None,
                         recorded_label=recording_label(source, node_name))
        if own and summary.mismatched_topics - _NOT_STEPS:
            # a node's own recording (record.path) whose steps do not compare message by
            # message: recorded on the node's wall clock, whose timers a replay does not
            # repeat (on the bag's clock they do: a mismatch of /diagnostics alone stays)
            compare_plans([r[1] for r in records], node.steps, produced, recorded, summary,
                          node_name=node_name)
    return summary


#: Why a bag's /contacts is skipped when the parameters take the contacts from the fingertips.
CONTACTS_FROM_FINGERTIPS = ('an input of the planner, but contacts.source is fingertips: the '
                            'node does not subscribe to it (the contacts come from the '
                            'contacts.<finger>.* parameters)')


def unsubscribed_topics(contact_source: str) -> dict[str, str]:
    """
    Return the input topics that a node so configured does not subscribe to, with why.

    With ``contacts.source: fingertips`` the node has no ``contacts`` subscription.
    """
    return {'/contacts': CONTACTS_FROM_FINGERTIPS} if contact_source == 'fingertips' else {}


def skip_unsubscribed(inputs: list, contact_source: str, summary: ReplaySummary) -> list:
    """
    Return the inputs without those the node would never receive (:func:`unsubscribed_topics`).

    They are skipped, saying why, as topics it does not know are: fed (or published live)
    they were each rejected and counted, or waited for a subscription that never comes.
    """
    unsubscribed = unsubscribed_topics(contact_source)
    if not unsubscribed:
        return inputs
    kept = []
    for m in inputs:
        if m.topic in unsubscribed:
            name, count = summary.skipped.get(m.topic, (m.schema_name, 0))
            summary.skipped[m.topic] = (name, count + 1)
            summary.skip_reasons[m.topic] = unsubscribed[m.topic]
        else:
            kept.append(m)
    return kept


#: Output topics that are not a step's: their mismatches alone do not tell a recording made
#: on the node's wall clock (its steps' topics then differ too).
_NOT_STEPS = frozenset({outputs.DIAGNOSTICS_TOPIC})


def recording_label(source, node_name: str) -> str:
    """
    Return the status label of the node that recorded a bag (:func:`outputs.status_label`).

    A node's own recording names it (metadata ``node``: ``right_hand/compliance_planner``);
    another recorder's bag is taken as the replay's node's (``node_name``) when it holds that
    node's private topics, else as the root node's with the default name, whose private
    topics the replay reads as its own (:func:`_private_topics`).
    """
    try:
        topics = {info.topic for info in bag_io.list_topics(source)}
    except bag_io.BagError:
        topics = set()
    return outputs.status_label(_recorder_name(source, topics, node_name))


def recorded_node(source) -> str | None:
    """
    Return the full name of the node whose own recording a bag is, or None.

    Its metadata ``node`` (``/right_hand/compliance_planner``); None for another recorder's
    bag. The offline replay reads the parameter keys that node read.
    """
    node = _metadata(source).get('compliance_planner', {}).get('node', '')
    return node if isinstance(node, str) and node.startswith('/') else None


def node_recording(source) -> bool:
    """Return whether a bag is a node's own recording (``record.path``: metadata ``node``)."""
    return 'node' in _metadata(source).get('compliance_planner', {})


def _metadata(source) -> dict[str, dict[str, str]]:
    try:
        return bag_io.read_metadata(source)
    except bag_io.BagError:
        return {}


# --- the command --------------------------------------------------------------------------


def _out_problem(args, files: Sequence[Path]) -> str | None:
    """Return why ``--out`` or ``--tolerance`` cannot be used, or None (``files``: IN's)."""
    if not (math.isfinite(args.tolerance) and args.tolerance >= 0.0):
        return f'--tolerance: expected a finite value >= 0, got {args.tolerance}'
    if args.out is None:
        return None
    out = Path(args.out)
    if out.is_dir():
        return f'--out {out}: is a directory'
    if not out.parent.is_dir():
        return f'--out {out}: no directory {out.parent}'
    # (samefile: the same path, a symlink, or a hard link to IN, which resolve() misses)
    if out.exists() and any(os.path.samefile(out, f) for f in files):
        return f'--out {out}: is IN.mcap itself; write the outputs elsewhere'
    # found before the replay, not after it: a file that cannot be created or written (the
    # file a symlink names, opened without truncating it; one created for the test is removed)
    try:
        mode = os.stat(out).st_mode  # (through links: /dev/stdout to a pipe is the pipe)
    except FileNotFoundError:
        mode = None
    except OSError as exc:  # a loop of links, a component that is no directory
        return f'--out {out}: cannot write: {exc.strerror or exc}'
    if mode is not None and not stat.S_ISREG(mode):
        if stat.S_ISFIFO(mode) or stat.S_ISSOCK(mode):
            return f'--out {out}: is a pipe or socket; OUT.mcap must be a file (its writer seeks)'
        return None  # a device (/dev/null): written as it is
    target = Path(os.path.realpath(out))
    existed = target.exists()
    try:
        with open(target, 'ab'):
            pass
    except OSError as exc:
        return f'--out {out}: cannot write: {exc.strerror or exc}'
    if not existed:
        target.unlink(missing_ok=True)
    return None


def _cmd_replay(args) -> int:
    from compliance_planner.cli import EXIT_BAD_INPUT, EXIT_INFEASIBLE, EXIT_OK
    try:  # a file, or a rosbag2 directory (its files joined when it is split)
        files = bag_io.bag_files(args.bag)
        source = bag_io.open_bag(files)
    except bag_io.BagError as exc:
        print(f'compliance-planner: error: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    remap, problem = parse_remaps(args.remap, node_name=args.node_name)
    problem = problem or _out_problem(args, files) or _live_only_problem(args)
    if problem:  # before the replay, not after it
        print(f'compliance-planner: error: {problem}', file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.params is None:
        from compliance_planner.demo import default_config
        args.params = [str(default_config())]
    from compliance_planner.parameters import parameter_file_warning
    # the keys the replay reads: offline, those of the node whose own recording IN is
    warning = parameter_file_warning(args.params, node_name=args.node_name,
                                     full_name=None if args.live else recorded_node(source))
    if warning:
        print(f'compliance-planner: warning: {params_label(args.params)}: {warning}',
              file=sys.stderr)
    if args.live:
        try:
            from compliance_planner.replay_live import replay_live
        except ImportError as exc:
            print(f'compliance-planner: error: --live needs rclpy: {exc}', file=sys.stderr)
            return EXIT_BAD_INPUT
        from compliance_planner.replay_live import LiveReplayError
        try:
            summary = replay_live(source, args.out, params_file=args.params, remap=remap,
                                  rate=args.rate or 'fast', node_name=args.node_name,
                                  timeout=10.0 if args.timeout is None else args.timeout,
                                  start_node=args.start_node, node_args=args.node_arg,
                                  clock=args.clock)
        except (LiveReplayError, ValueError) as exc:
            print(f'compliance-planner: error: {exc}', file=sys.stderr)
            return EXIT_BAD_INPUT
    else:
        summary = replay_offline(source, args.out, params_file=args.params,
                                 node_name=args.node_name, remap=remap)
    if args.json:
        from compliance_planner.cli import print_json
        print_json(summary.to_dict())
    else:
        print(summary.report())
    remaps = remap_hint(summary)
    if not summary.messages_in:
        print(f'compliance-planner: warning: {args.bag}: no planner input (' + ', '.join(
            bag_io.INPUT_TOPICS) + ' under these names and types): nothing was replayed'
            + (f'; the bag has them under other names: replay with {remaps}' if remaps
               else ''), file=sys.stderr)
    # (a topic recorded and never produced is a mismatch with nothing compared: exit 1 too,
    # also when nothing was replayed: a bag of outputs whose inputs it did not find)
    if not summary.messages_in and summary.mismatches:
        print('compliance-planner: the bag holds outputs of the planner but none of its '
              'inputs: nothing reproduced them', file=sys.stderr)
        return EXIT_INFEASIBLE
    if summary.not_compared:  # outputs to reproduce, and no deviation from them measured
        print(f'compliance-planner: the recorded outputs were not compared: '
              f'{summary.not_compared}', file=sys.stderr)
        return EXIT_INFEASIBLE
    if summary.mismatches or (
            summary.compared and not summary.max_deviation <= args.tolerance):
        print(f'compliance-planner: outputs deviate from the recorded ones by more than '
              f'{args.tolerance:g}', file=sys.stderr)
        if remaps:
            print(f'compliance-planner: inputs of the planner were skipped under other names: '
                  f'replay with {remaps}', file=sys.stderr)
        elif CUT_SHORT in summary.notes:
            print('compliance-planner: the bag was cut short (see the note above): the outputs '
                  'of its last inputs may not have been recorded', file=sys.stderr)
        elif any(m.endswith(' produced') for m in summary.mismatches):
            print('compliance-planner: some topics have more or fewer outputs than recorded: '
                  'either the bag was recorded with other parameters than --params (rates, '
                  "timeouts, publish mode: replay with the recording's own), or a node "
                  "recorded it on the wall clock, where its timers' wake-ups and latest-only "
                  'coalescing are not repeated by a replay on the bag clock; such outputs '
                  'compare message by message when recorded on the bag clock (replay --live '
                  '--clock, or the offline replay itself)', file=sys.stderr)
        if args.live and not args.clock:
            print('compliance-planner: the node ran on its wall clock (no --clock), so its '
                  "ramps, staleness and timers are not the recording's; --live --clock "
                  '--start-node runs it on the bag clock, where its outputs reproduce the '
                  'recorded ones message by message', file=sys.stderr)
        return EXIT_INFEASIBLE
    return EXIT_OK


def remap_hint(summary: ReplaySummary) -> str:
    """
    Return the ``--remap`` options for skipped topics that look like the node's inputs, or ''.

    A skipped topic is taken for an input under another name when it ends with the input's
    own name (``/right_hand/joint_states`` for ``/joint_states``), has its type and the input
    itself was not replayed. An input that several skipped topics could be (two hands) gets
    its candidates named, for the user to choose one.
    """
    candidates: dict[str, list[str]] = {}
    for topic, (schema_name, _) in summary.skipped.items():
        try:
            type_name = bag_io.normalize_type_name(schema_name or '')
        except CompliancePlannerError:
            continue
        for name, input_type in bag_io.INPUT_TOPICS.items():
            if (topic.endswith(name) and topic != name and name not in summary.input_topics
                    and name not in summary.skipped and input_type == type_name
                    and summary.skip_reasons.get(topic) == NOT_AN_INPUT):
                candidates.setdefault(name, []).append(topic)
    hints = []
    for name, topics in candidates.items():
        if len(topics) == 1:
            hints.append(f'--remap {topics[0]}:={name}')
        else:
            hints.append('one of ' + ', '.join(f'--remap {t}:={name}' for t in sorted(topics)))
    return ' '.join(hints)


def parse_remaps(rules: Sequence[str], *, node_name: str = bag_io.NODE_NAME
                 ) -> tuple[dict[str, str], str | None]:
    """
    Return (bag topic -> node topic, None) of ``--remap FROM:=TO`` rules, or ({}, the problem).

    Both names absolute; TO one of the node's topics (an input, or an output to compare).
    """
    out: dict[str, str] = {}
    for rule in rules:
        a, sep, b = rule.partition(':=')
        if not sep or not a.startswith('/') or not b.startswith('/'):
            return {}, f'--remap {rule!r}: expected /FROM:=/TO, two absolute topic names'
        if bag_io.known_topic_type(b, node_name=node_name) is None:
            return {}, (f'--remap {rule!r}: {b} is not a topic of the node; its inputs are '
                        + ', '.join(bag_io.INPUT_TOPICS))
        if a in out:
            return {}, f'--remap names {a} twice'
        if b in out.values():  # two streams into one input: two hands interleaved
            return {}, (f'--remap maps two topics onto {b}: '
                        + ', '.join(k for k, v in out.items() if v == b) + f' and {a}')
        out[a] = b
    return out, None


def _live_only_problem(args) -> str | None:
    """Return why live-only options are given to an offline replay, or None."""
    if args.live:
        if args.node_arg and not args.start_node:
            return '--node-arg goes with --start-node (the node it starts)'
        return None
    given = [flag for flag, value in (('--rate', args.rate is not None),
                                      ('--clock', args.clock),
                                      ('--start-node', args.start_node),
                                      ('--node-arg', bool(args.node_arg)),
                                      ('--timeout', args.timeout is not None)) if value]
    if not given:
        return None
    return (f'{", ".join(given)} go{"es" if len(given) == 1 else ""} with --live (a replay '
            'through a node over DDS); without --live the replay is offline, through the '
            "node's planning code in this process")


#: ``compliance-planner replay --help``: plain text (the module docstring is Sphinx markup).
REPLAY_DESCRIPTION = (
    'Offline (default): feed the recorded inputs (/joint_states, /contacts, /compliance_frame, '
    '/desired_stiffness, /desired_stiffness_weights), in recorded order and on the recorded '
    'timeline, through the planning code the node runs, configured by its parameter file, '
    'with its callbacks and timers (no DDS, no rclpy), and write the outputs the '
    'node publishes: finger stiffness, joint gains and damping, ~/achieved_stiffness, '
    '~/markers and /diagnostics (adapters are not run offline). --live instead publishes the '
    'inputs to a running node over loopback DDS and records what it publishes. Both print a '
    'summary, and the largest deviation from the outputs IN.mcap already holds. Exit status: '
    '0 ok, 1 outputs that deviate from the recorded ones by more than --tolerance (or more or '
    'fewer of them) or that could not be compared with them (--live at the recorded rate, '
    'the node dropped an input that plans), 2 bad input.')


def node_name_arg(text: str) -> str:
    """
    Return ``--node-name`` without a leading or trailing ``/`` (the form the replay uses).

    ``/left_hand/compliance_planner``, the full name as ROS and a recording's metadata write
    it, is ``left_hand/compliance_planner``: the replay (offline and live) then reads the
    recording's private topics and the parameter keys of that node, as ``gains`` does.
    """
    import argparse
    name = text.strip('/')
    if not name:
        raise argparse.ArgumentTypeError(f'expected a node name such as '
                                         f'left_hand/{bag_io.NODE_NAME}, got {text!r}')
    return name


def add_parser(subparsers) -> None:
    """Register ``compliance-planner replay`` (called by ``cli._add_extensions``)."""
    p = subparsers.add_parser(
        'replay', help='feed a recorded MCAP bag through the planner (offline or --live)',
        description=REPLAY_DESCRIPTION)
    p.add_argument('bag', metavar='IN.mcap',
                   help='recorded inputs (and optionally outputs): an MCAP file, or a rosbag2 '
                        'directory (a split bag: its files in order)')
    p.add_argument('--out', metavar='OUT.mcap', default=None,
                   help='write the inputs and the produced outputs here')
    p.add_argument('--params', action='append', default=None, metavar='PARAMS.yaml',
                   help="the node's parameter file (ros__parameters YAML; default the bundled "
                        'config/allegro_right.yaml); given again, the files are layered as '
                        "the node's --params-file are (a preset of config/presets/ after the "
                        "hand file; rcl's rule: per node key, a later file's values win, the "
                        'keys in the order they first appear)')
    p.add_argument('--live', action='store_true',
                   help='publish the inputs to a running node over loopback DDS instead')
    p.add_argument('--rate', choices=('fast', 'recorded'), default=None,
                   help='with --live: fast = lockstep, each input once the node has handled '
                        'the previous one (default); recorded = at the recorded timing')
    p.add_argument('--clock', action='store_true',
                   help='with --live (lockstep): run the node on the clock of the bag (/clock '
                        'ticks at every input and timer time; a node with use_sim_time, which '
                        '--start-node starts): the outputs then reproduce the offline replay')
    p.add_argument('--start-node', action='store_true',
                   help='with --live: start the node (python -m compliance_planner.planner_node '
                        '--ros-args --params-file PARAMS, one per --params) instead of '
                        'connecting to a running one')
    p.add_argument('--node-arg', action='append', default=[], metavar='ARG',
                   help='with --start-node: one more argument after --ros-args (repeat), e.g. '
                        '--node-arg=-p --node-arg=planner.max_stiffness_rate:=0.0')
    p.add_argument('--timeout', type=float, default=None,
                   help='with --live: seconds to wait for the node, and for each reply '
                        '(default 10)')
    p.add_argument('--node-name', default=bag_io.NODE_NAME, type=node_name_arg,
                   help='name of the node, with its namespace if any (e.g. '
                        'left_hand/compliance_planner, or /left_hand/compliance_planner as ROS '
                        'writes it): its private topics are /<name>/..., '
                        "and the recording's are read as those; live, the node to drive; "
                        "with --params, the node whose keys are read unless IN is a node's "
                        f'own recording, which names its node (default {bag_io.NODE_NAME})')
    p.add_argument('--remap', action='append', default=[], metavar='FROM:=TO',
                   help="read the bag's topic FROM as the node's topic TO, e.g. "
                        '/right_hand/joint_states:=/joint_states (repeat for each topic)')
    p.add_argument('--tolerance', type=float, default=1e-9,
                   help='largest deviation from recorded outputs accepted (exit 1 beyond; '
                        'default 1e-9)')
    p.add_argument('--json', action='store_true', help='print the summary as JSON')
    p.set_defaults(func=_cmd_replay)


def replay_bytes(data: bytes, *, params_file: str | Path, **kwargs: Any
                 ) -> tuple[ReplaySummary, bytes]:
    """Replay an in-memory bag; return the summary and OUT's bytes (for tests and benches)."""
    out = io.BytesIO()
    summary = replay_offline(io.BytesIO(data), out, params_file=params_file, **kwargs)
    return summary, out.getvalue()


__all__ = ['add_parser', 'build_core', 'compare_outputs', 'decoded_outputs', 'first_due',
           'OfflineNode', 'read_inputs', 'replay_bytes', 'replay_offline', 'ReplaySummary',
           'skip_unsubscribed', 'StepRecord', 'timer_due_times', 'timer_period_ns',
           'timer_periods', 'unsubscribed_topics', 'write_out']
