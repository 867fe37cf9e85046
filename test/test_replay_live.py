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
Golden tests of the live replay: the node in its own process plans as the committed bags say.

On the bag's clock (``clock=True``, ``--clock``): the node started with ``use_sim_time`` gets
a ``/clock`` tick at every input and timer time, so everything it publishes for a committed
bag -- plans, ramps, damping, markers, diagnostics -- equals the committed goldens message by
message (:func:`test_live_replay_on_the_bag_clock_reproduces_the_goldens`, every scenario).

On its own (wall) clock, below:

The node is started as ``python -m compliance_planner.planner_node --ros-args --params-file
config/allegro_right.yaml`` plus three overrides that take the wall clock out of its outputs:
no rate limits (``planner.max_stiffness_rate``, ``planner.max_joint_stiffness_rate`` = 0) and
no staleness (``timeouts.input`` = 0). The node runs on the wall clock, so with the rate limits
of allegro_right.yaml its ramps depend on how fast the replay goes; and in these short bags no
golden plan ever reaches its target under those limits (every committed plan output is
mid-ramp), so the committed output values cannot be compared with a live node directly.

Compared, for a committed bag's inputs replayed in lockstep (``rate='fast'``):

- which inputs cause a plan, and the plan, rejection and infeasible counts: live == the
  committed goldens (their offline replay, which reproduces them to 1e-9);
- per plan, matched by the input that caused it: the finger ``stiffness``, ``joint_stiffness``,
  ``joint_stiffness_diagonal``, ``damping``, ``joint_damping``, ``joint_damping_diagonal`` and
  ``~/achieved_stiffness`` the node publishes, against the offline replay (the same
  OfflineNode that reproduces the goldens) of the same inputs with the same three overrides,
  to 1e-9.
"""

import math
import os
from pathlib import Path
import re
import subprocess

from conftest import ros_env
import numpy as np
import pytest
import yaml

pytest.importorskip('rclpy')
pytest.importorskip('pinocchio')

import compliance_planner.bag_io as bag_io  # noqa: E402, I100, I202
from compliance_planner.node_process import node_command, stop_process  # noqa: E402
import compliance_planner.replay as replay  # noqa: E402
from compliance_planner.scenarios import COMMITTED  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / 'test' / 'data'
PARAMS = ROOT / 'config' / 'allegro_right.yaml'
TOLERANCE = 1e-9
#: Overrides that make the node's plan outputs independent of wall-clock timing.
UNTIMED = ['-p', 'planner.max_stiffness_rate:=0.0', '-p', 'planner.max_joint_stiffness_rate:=0.0',
           '-p', 'timeouts.input:=0.0']
#: ... and input queues deep enough that a node a loaded machine stalls takes every input.
DEEP = UNTIMED + ['-p', 'qos.depth:=100', '-p', 'qos.joint_states_depth:=1000']


@pytest.fixture
def node_process(ros_domain_id):
    env = ros_env(ros_domain_id)
    env['PYTHONPATH'] = str(ROOT) + os.pathsep + env.get('PYTHONPATH', '')
    proc = subprocess.Popen(node_command(PARAMS, DEEP), env=env, cwd=str(ROOT),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    yield proc
    stop_process(proc)


def _untimed_params(tmp_path: Path) -> Path:
    """Write allegro_right.yaml with the three overrides of the live node."""
    data = yaml.safe_load(PARAMS.read_text())
    p = data['compliance_planner']['ros__parameters']
    p['planner']['max_stiffness_rate'] = 0.0
    p['planner']['max_joint_stiffness_rate'] = 0.0
    p['timeouts']['input'] = 0.0
    path = tmp_path / 'untimed.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


def _offline(bag: Path, params: Path):
    """Return (plan steps by the input that caused them, messages by topic, summary)."""
    node = replay.OfflineNode(params)
    summary, inputs, _ = replay.read_inputs(bag)
    produced = node.run(inputs)
    by_topic = {}
    for topic, _, msg in produced:
        by_topic.setdefault(topic, []).append(
            np.asarray(msg.data, dtype=float) if hasattr(msg, 'data') else None)
    plans = {s.cause: s for s in node.steps if s.planned and s.cause is not None}
    return plans, by_topic, node


@pytest.mark.parametrize('name, sync', [('nan_message', True), ('contact_loss', True),
                                        ('nan_message', False)])
def test_live_replay_reproduces_the_golden_plans(name, sync, node_process, tmp_path,
                                                 monkeypatch):
    import compliance_planner.replay_live as rl
    from compliance_planner.replay_live import replay_live
    connect = rl._Driver.connect

    def connect_and_check(driver, proc):
        connect(driver, proc)
        assert driver.use_sync  # this node offers ~/sync
        driver.use_sync = sync  # False: the get_parameters round trips, as for an older node
    monkeypatch.setattr(rl._Driver, 'connect', connect_and_check)
    bag = DATA / f'{name}.mcap'
    golden = replay.replay_offline(bag, None, params_file=PARAMS)
    assert not golden.mismatches and golden.max_deviation <= TOLERANCE, golden.report()
    golden_plans, _, _ = _offline(bag, PARAMS)
    untimed = _untimed_params(tmp_path)
    plans, expected, _ = _offline(bag, untimed)
    assert sorted(plans) == sorted(golden_plans)  # the overrides change no trigger
    out = tmp_path / 'live.mcap'
    live = replay_live(bag, out, params_file=PARAMS, rate='fast', timeout=20.0)
    assert node_process.poll() is None
    assert [r.index for r in live.responses] == sorted(golden_plans)
    assert (live.plans, live.rejected, live.infeasible) == (
        golden.plans, golden.rejected, golden.infeasible)
    compared = 0
    worst = {'stiffness': 0.0, 'damping': 0.0}
    for r in live.responses:
        assert set(r.values) == {topic for topic, _ in plans[r.index].messages}
        for topic, ordinal in plans[r.index].messages:
            ref = expected[topic][ordinal]
            got = r.values[topic]
            assert got.shape == ref.shape, topic
            kind = 'damping' if topic.rsplit('/', 1)[-1] in bag_io.DAMPING_OUTPUTS else (
                'stiffness')
            worst[kind] = max(worst[kind], float(np.max(np.abs(got - ref), initial=0.0)))
            compared += 1
    # per plan: 4 fingers x (3 stiffness + 3 damping topics), achieved_stiffness
    assert compared == len(plans) * 25
    assert max(worst.values()) <= TOLERANCE, f'max deviation {worst} over {compared} messages'
    # OUT holds the inputs and what the node published
    topics = {i.topic for i in bag_io.list_topics(out)}
    assert {'/joint_states', '/fingers/ring/stiffness', '/fingers/ring/joint_damping',
            '/diagnostics'} <= topics


@pytest.mark.parametrize('name', COMMITTED)
def test_live_replay_on_the_bag_clock_reproduces_the_goldens(name, ros_domain_id, tmp_path):
    from compliance_planner.replay_live import replay_live
    out = tmp_path / 'live.mcap'  # (ros_domain_id: the started node's domain, via os.environ)
    live = replay_live(DATA / f'{name}.mcap', out, params_file=PARAMS, clock=True,
                       start_node=True, timeout=20.0)
    golden = replay.replay_offline(DATA / f'{name}.mcap', None, params_file=PARAMS)
    assert not live.mismatches, live.mismatches
    # every committed output message, plan or not, diagnostics and markers included
    assert live.compared == golden.compared == golden.messages_out > 0
    assert live.max_deviation <= TOLERANCE, live.report()
    assert set(live.deviation_by_topic) == set(golden.deviation_by_topic)
    assert (live.plans, live.rejected, live.infeasible) == (
        golden.plans, golden.rejected, golden.infeasible)
    # OUT holds the inputs and the outputs on the bag's clock
    recorded = {}
    for m in bag_io.read_messages(out, decode=False):
        recorded.setdefault(m.topic, []).append(m.log_time)
    t = sorted(recorded['/joint_states'])
    assert all(t[0] <= x <= t[-1] for x in recorded['/fingers/ring/stiffness'])


def test_a_bag_cut_short_replays_live_on_its_clock_without_deviation(ros_domain_id, tmp_path):
    """
    A golden cut after some chunks, live on the bag clock: a note, and no mismatch.

    The offline replay already left out what the cut took from the recording; the live one
    compared it and exited 1 ("107 recorded, 108 produced").
    """
    from compliance_planner.replay_live import replay_live
    whole = (DATA / 'sphere_grasp.mcap').read_bytes()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(whole[:3 * len(whole) // 4 + 5])
    live = replay_live(cut, None, params_file=PARAMS, clock=True, start_node=True,
                       timeout=20.0)
    assert replay.CUT_SHORT in live.notes
    assert live.compared > 0 and not live.mismatches, live.mismatches
    assert live.max_deviation <= TOLERANCE


def test_contacts_from_the_fingertips_replay_live_without_the_bags_contacts(
        ros_domain_id, tmp_path):
    """
    contacts.source fingertips: the node never subscribes to contacts, so --live skips them.

    Before, the driver waited for a contacts subscription that never came and failed ("no
    node answered ... with subscriptions to every input"), whether the bag had contacts or not.
    """
    from compliance_planner.replay_live import replay_live
    text = PARAMS.read_text()
    assert text.count('source: "topic"') == 1
    params = tmp_path / 'fingertips.yaml'
    params.write_text(text.replace('source: "topic"', 'source: "fingertips"'))
    inputs = tmp_path / 'inputs.mcap'  # sphere_grasp's inputs, contacts included
    with bag_io.BagRecorder(inputs) as rec:
        rec.write_many([(m.topic, m.log_time, bytes(m.data))
                        for m in bag_io.read_messages(DATA / 'sphere_grasp.mcap', decode=False)
                        if m.topic in bag_io.INPUT_TOPICS])
    offline = replay.replay_offline(inputs, None, params_file=params)
    live = replay_live(inputs, None, params_file=params, clock=True, start_node=True,
                       timeout=20.0)
    assert live.skipped['/contacts'] == offline.skipped['/contacts']
    assert 'contacts.source is fingertips' in live.skip_reasons['/contacts']
    assert (live.plans, live.rejected, live.infeasible) == (
        offline.plans, offline.rejected, offline.infeasible)
    assert live.plans > 0


def test_the_started_nodes_own_contacts_source_decides_what_is_published(
        ros_domain_id, tmp_path):
    """
    ``-p contacts.source:=fingertips`` in --node-arg: the node's value, not the file's, counts.

    Before, the driver took contacts.source from the parameter file alone and waited for a
    contacts subscription that the node started so never makes.
    """
    from compliance_planner.replay_live import replay_live
    text = PARAMS.read_text()
    params = tmp_path / 'fingertips.yaml'
    params.write_text(text.replace('source: "topic"', 'source: "fingertips"'))
    offline = replay.replay_offline(DATA / 'sphere_grasp.mcap', None, params_file=params)
    live = replay_live(DATA / 'sphere_grasp.mcap', None, params_file=PARAMS, clock=True,
                       start_node=True, timeout=20.0,
                       node_args=['-p', 'contacts.source:=fingertips'])
    assert live.skipped['/contacts'] == offline.skipped['/contacts']
    assert offline.skipped['/contacts'][1] > 0
    assert 'contacts.source is fingertips' in live.skip_reasons['/contacts']
    assert (live.plans, live.rejected, live.infeasible) == (
        offline.plans, offline.rejected, offline.infeasible)
    assert live.plans > 0


def test_a_started_node_that_does_not_subscribe_is_named_with_the_topics(ros_domain_id):
    """--start-node with a remap: the inputs it does not take, and not 'use --start-node'."""
    from compliance_planner.replay_live import LiveReplayError, replay_live
    with pytest.raises(LiveReplayError) as info:
        replay_live(DATA / 'box_grasp.mcap', None, params_file=PARAMS, start_node=True,
                    timeout=5.0, node_args=['-r', 'joint_states:=/hand/joint_states'])
    text = str(info.value)
    assert ('the node started here answers on /compliance_planner/get_parameters but does '
            'not subscribe to /joint_states within 5 s') in text, text
    assert 'use --start-node' not in text


def test_a_started_node_that_exits_is_a_clear_error_with_its_reason(ros_domain_id, tmp_path):
    """--start-node with a parameter the node refuses: its own reason, not only its code."""
    from compliance_planner.replay_live import LiveReplayError, replay_live
    text = PARAMS.read_text()
    params = tmp_path / 'bad.yaml'
    params.write_text(re.sub(r'max_deflection: [^\n#]*', 'max_deflection: -5.0', text, count=1))
    assert params.read_text() != text
    with pytest.raises(LiveReplayError) as info:
        replay_live(DATA / 'box_grasp.mcap', None, params_file=params, start_node=True,
                    timeout=20.0)
    assert 'the node exited with code 1; its output ended with:' in str(info.value)
    assert "parameter 'limits.max_deflection': must be > 0; got -5" in str(info.value)


def test_clock_mode_needs_the_single_threaded_executor_and_says_a_node_was_not_fresh(
        ros_domain_id):
    """
    --clock against a running node: its executor is checked, and a node that ran is noted.

    With the default executor the first diagnostics went out before the driver's first tick
    ("6 recorded, 5 produced"); a second replay on the same node counted both replays' plans.
    The executor the node's ``~/sync`` names is checked too: ``COMPLIANCE_PLANNER_EXECUTOR``
    overrides the parameter (the check passed such a node, which failed as above).
    """
    from compliance_planner.replay_live import CLOCK_NODE_ARGS, LiveReplayError, replay_live
    env = ros_env(ros_domain_id)
    env['PYTHONPATH'] = str(ROOT) + os.pathsep + env.get('PYTHONPATH', '')
    bag = DATA / 'nan_message.mcap'
    for args, fresh, overridden in ((['-p', 'use_sim_time:=true'], None, False),
                                    (list(CLOCK_NODE_ARGS), None, True),
                                    (list(CLOCK_NODE_ARGS), True, False)):
        node_env = dict(env, COMPLIANCE_PLANNER_EXECUTOR='events') if overridden else env
        proc = subprocess.Popen(node_command(PARAMS, args), env=node_env, cwd=str(ROOT),
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            if fresh is None:
                match = ("~/sync says 'events', though publish.executor is 'single_threaded'"
                         if overridden else 'publish.executor:=single_threaded')
                with pytest.raises(LiveReplayError, match=match):
                    replay_live(bag, None, params_file=PARAMS, clock=True, timeout=20.0)
                continue
            first = replay_live(bag, None, params_file=PARAMS, clock=True, timeout=20.0)
            assert not any('had handled' in n for n in first.notes), first.notes
            second = replay_live(bag, None, params_file=PARAMS, clock=True, timeout=20.0)
            assert any('the node had handled' in n and 'start it fresh' in n
                       for n in second.notes), second.notes
        finally:
            stop_process(proc)


def test_a_node_started_for_the_bag_clock_does_not_inherit_the_executor_variable(
        monkeypatch, tmp_path):
    """
    ``--start-node --clock``: COMPLIANCE_PLANNER_EXECUTOR is not passed to the node.

    It would override CLOCK_NODE_ARGS' ``publish.executor:=single_threaded`` (8 of 9 such
    replays of sphere_grasp deviated); without --clock the node gets it, as set.
    """
    import compliance_planner.replay_live as replay_live_module
    seen = []
    monkeypatch.setattr(replay_live_module.subprocess, 'Popen',
                        lambda command, env, **kwargs: seen.append(env))
    monkeypatch.setenv('COMPLIANCE_PLANNER_EXECUTOR', 'events')
    with open(tmp_path / 'log', 'w+') as log:
        replay_live_module._start_node(PARAMS, [], log, clock=True)
        replay_live_module._start_node(PARAMS, [], log)
    assert 'COMPLIANCE_PLANNER_EXECUTOR' not in seen[0]
    assert seen[1]['COMPLIANCE_PLANNER_EXECUTOR'] == 'events'


def test_clock_mode_needs_a_node_on_simulated_time(node_process, tmp_path):
    from compliance_planner.replay_live import LiveReplayError, replay_live
    bag = DATA / 'nan_message.mcap'
    with pytest.raises(ValueError, match='lockstep'):
        replay_live(bag, None, params_file=PARAMS, rate='recorded', clock=True)
    with pytest.raises(LiveReplayError, match='use_sim_time'):  # node_process: wall clock
        replay_live(bag, None, params_file=PARAMS, clock=True, timeout=20.0)
    assert node_process.poll() is None


def test_live_replay_at_the_recorded_rate_answers_every_plan(node_process, tmp_path):
    """
    ``rate='recorded'``: each of the node's plans is matched to the input that caused it.

    The inputs go out at their recorded timing with no barrier, so a plan's outputs arrive
    after later inputs, and DDS delivers one topic's backlog before another's. Every plan
    is still compared (all 25 plan topics), and the topics that do not depend on the joint
    positions the node happened to take in meanwhile (finger stiffness, achieved
    stiffness) equal the offline replay's to 1e-9.
    """
    from compliance_planner.replay_live import replay_live
    params = _untimed_params(tmp_path)
    recorded = tmp_path / 'untimed.mcap'  # the inputs and the untimed node's outputs
    golden = replay.replay_offline(DATA / 'nan_message.mcap', recorded, params_file=params)
    live = replay_live(recorded, None, params_file=PARAMS, rate='recorded', timeout=20.0)
    assert not live.dropped and not live.notes, live.notes  # a deep queue takes every input
    # at the recorded timing: the last input goes out its recorded offset after the first
    assert live.wall_time_s >= live.bag_duration_s - 1e-3 > 0, live.report()
    assert live.plans == golden.plans > 0 and live.rejected == golden.rejected
    assert len(live.responses) == live.plans, live.report()
    assert live.compared == 25 * live.plans
    assert not live.mismatches, live.mismatches
    q_free = [t for t in live.deviation_by_topic
              if t.endswith('/stiffness') or t.endswith('achieved_stiffness')]
    assert len(q_free) == 5
    assert max(live.deviation_by_topic[t] for t in q_free) <= TOLERANCE, live.report()
    assert math.isfinite(live.max_deviation)
    # again, to the node that has now handled all that: nothing dropped, every plan compared
    # (the node's counts from the run before were taken as inputs sent and not handled)
    again = replay_live(recorded, None, params_file=PARAMS, rate='recorded', timeout=20.0)
    assert not again.dropped and not again.notes, again.notes
    assert again.compared == 25 * golden.plans  # (the node's state from before plans twice more)
    # its counts are this run's alone (the node's from before subtracted): those the offline
    # replay of the inputs played twice over makes after the first time
    msgs = [m for m in bag_io.read_messages(recorded, decode=False)
            if m.topic in bag_io.INPUT_TOPICS]
    span = msgs[-1].log_time - msgs[0].log_time + 1_000_000  # (no clock jump)
    twice = tmp_path / 'twice.mcap'
    with open(twice, 'wb') as f, bag_io.BagRecorder(f) as rec:
        for k in range(2):
            for m in msgs:
                rec.write(m.topic, m.data, m.log_time + k * span)
    both = replay.replay_offline(twice, None, params_file=params)
    assert (again.plans, again.rejected, again.infeasible) == (
        both.plans - golden.plans, both.rejected - golden.rejected,
        both.infeasible - golden.infeasible)


def test_the_recorded_rate_keeps_the_offsets_but_not_a_clock_jump(ros_domain_id, tmp_path):
    """
    ``rate='recorded'``: inputs at their recorded offsets; a clock jump is not waited for.

    sphere_grasp's first inputs at 0 s, its first contacts again at 0.6 s and after a jump of
    over ``replay.CLOCK_JUMP_NS``: the replay takes at least the 0.6 s (a loop that does not
    wait, or waits half, takes less: the message-dense goldens hide it, as publishing 1 kHz
    joint states one by one takes about real time) and far less than the jump; the outputs
    answering the last contacts are not recorded before them.
    """
    from compliance_planner.replay_live import replay_live
    msgs = [m for m in bag_io.read_messages(DATA / 'sphere_grasp.mcap', decode=False)
            if m.topic in bag_io.INPUT_TOPICS]
    t0 = msgs[0].log_time
    first = [m for m in msgs if m.log_time == t0]
    contacts = next(m for m in first if m.topic == '/contacts')
    t_jump = t0 + 600_000_000 + replay.CLOCK_JUMP_NS + 10 ** 9
    bag = tmp_path / 'sparse.mcap'
    with open(bag, 'wb') as f, bag_io.BagRecorder(f) as rec:
        for m in first:
            rec.write(m.topic, m.data, m.log_time)
        rec.write('/contacts', contacts.data, t0 + 600_000_000)
        rec.write('/contacts', contacts.data, t_jump)
    out = tmp_path / 'live.mcap'
    live = replay_live(bag, out, params_file=PARAMS, rate='recorded', start_node=True,
                       node_args=UNTIMED, timeout=20.0)
    assert live.messages_in == len(first) + 2 and len(live.clock_jumps) == 1
    assert 0.6 - 1e-3 <= live.wall_time_s < 20.0, live.wall_time_s
    achieved = [m.log_time for m in bag_io.read_messages(out, decode=False)
                if m.topic.endswith('/achieved_stiffness')]
    assert live.plans >= 2 and max(achieved) >= t_jump, (achieved, live.plans)


def test_inputs_a_node_at_the_recorded_rate_drops_are_counted_and_not_compared(
        ros_domain_id, tmp_path, capsys):
    """
    A burst of contacts at one log time, to a node with the default queue (depth 1).

    The node plans with the latest and drops the rest: its ``~/sync`` counts say how many it
    took, the summary says so, and its plans are not paired with recorded inputs they may not
    answer (before, they were compared in order and deviated by hundreds of N/m).
    """
    from compliance_planner.replay_live import replay_live
    msgs = list(bag_io.read_messages(DATA / 'sphere_grasp.mcap', decode=False))
    inputs = [m for m in msgs if m.topic in bag_io.INPUT_TOPICS]
    t_cut = inputs[0].log_time + 30_000_000  # the grasp planned, then the burst
    contacts = [m for m in inputs if m.topic == '/contacts' and m.log_time <= t_cut][-1]
    burst = tmp_path / 'burst.mcap'
    with open(burst, 'wb') as f, bag_io.BagRecorder(f) as rec:
        for m in inputs:
            if m.log_time <= t_cut:
                rec.write(m.topic, m.data, m.log_time)
        for _ in range(300):
            rec.write('/contacts', contacts.data, t_cut + 1_000_000)
    golden = tmp_path / 'golden.mcap'
    offline = replay.replay_offline(burst, golden, params_file=PARAMS)
    live = replay_live(golden, None, params_file=PARAMS, rate='recorded', start_node=True,
                       node_args=UNTIMED, timeout=20.0)  # qos.depth: the default, 1
    assert offline.messages_in == live.messages_in
    taken = live.messages_in - sum(live.dropped.values())
    assert 0 < live.dropped.get('/contacts', 0) < 300, live.dropped
    assert live.plans < offline.plans and live.plans <= taken, (live.plans, taken)
    assert len(live.notes) == 1 and 'did not take every input' in live.notes[0], live.notes
    assert '--rate fast' in live.notes[0]
    assert live.compared == 0 and not live.mismatches
    assert live.to_dict()['dropped'] == live.dropped
    # in place of the deviation the contract asks for, why there is none; and not exit 0
    assert 'did not take every input' in live.not_compared
    assert live.to_dict()['not_compared'] == live.not_compared
    assert f'not compared with the recorded outputs: {live.not_compared}' in live.report()
    from compliance_planner.cli import EXIT_INFEASIBLE, main
    rc = main(['replay', str(golden), '--params', str(PARAMS), '--live', '--rate', 'recorded',
               '--start-node', '--timeout', '20'] + [f'--node-arg={a}' for a in UNTIMED])
    assert rc == EXIT_INFEASIBLE
    assert 'the recorded outputs were not compared' in capsys.readouterr().err


@pytest.mark.parametrize('shift_s', [100.0, 99.749])  # off every grid; onto the 1 s grid
def test_a_clock_jump_plays_live_as_offline(shift_s, ros_domain_id, tmp_path):
    """
    A gap of over 60 s: the node on a jumping /clock fires its timers as the offline model.

    The second half of nan_message's inputs is moved by ``shift_s``: the clock jumps from
    250 ms to just past 100 s, or onto a whole second (a due time of every timer). Live on
    the bag clock, the node publishes what the offline replay does, message by message and
    at the same log times.
    """
    from compliance_planner.replay_live import replay_live
    msgs = [m for m in bag_io.read_messages(DATA / 'nan_message.mcap', decode=False)
            if m.topic in bag_io.INPUT_TOPICS]
    mid = msgs[len(msgs) // 2].log_time
    shift = round(shift_s * 1e9)
    jumped = tmp_path / 'jumped.mcap'
    with open(jumped, 'wb') as f, bag_io.BagRecorder(f) as rec:
        for m in msgs:
            rec.write(m.topic, m.data, m.log_time + (shift if m.log_time >= mid else 0))
    golden = tmp_path / 'golden.mcap'
    offline = replay.replay_offline(jumped, golden, params_file=PARAMS)
    assert len(offline.clock_jumps) == 1
    landing = offline.clock_jumps[0][1]
    assert (landing % 10 ** 9 == 0) == (shift_s == 99.749)
    live = replay_live(golden, None, params_file=PARAMS, clock=True, start_node=True,
                       timeout=20.0)
    assert not live.mismatches, live.mismatches
    assert live.compared == offline.messages_out > 0
    assert live.max_deviation <= TOLERANCE, live.report()
    assert live.clock_jumps == offline.clock_jumps


def test_the_nodes_own_recording_replays_plan_by_plan(ros_domain_id, tmp_path):
    """
    record.path on the node's wall clock, replayed offline: every plan equals the node's.

    Its timers' steps fall at other times than a replay's on the bag clock, so the recording
    is compared plan by plan (``ReplaySummary.per_plan``). Without staleness and rate limits
    (the wall clock's gaps would make inputs stale at other steps) a plan does not depend on
    those steps: replayed with the node's parameters, every plan equals the node's.
    """
    from compliance_planner.replay_live import replay_live
    rec = tmp_path / 'node.mcap'
    replay_live(DATA / 'nan_message.mcap', None, params_file=PARAMS, start_node=True,
                node_args=UNTIMED + ['-p', f'record.path:={rec}'], timeout=20.0)
    summary = replay.replay_offline(rec, None, params_file=_untimed_params(tmp_path))
    assert summary.per_plan and not summary.mismatches, summary.mismatches
    assert summary.plans > 0 and summary.compared == 25 * summary.plans
    assert summary.max_deviation <= TOLERANCE, summary.report()


def test_the_nodes_own_recording_on_the_bag_clock_replays_message_by_message(
        ros_domain_id, tmp_path):
    """
    record.path on the bag clock (--live --clock): everything compares, up to the last input.

    The node also records what it publishes at the driver's closing tick, after the last
    input, which the replay does not reach. Before, those outputs failed the comparison
    message by message, and the plan-by-plan one that followed paired the plans with
    timer steps at the same log times: off by 195 N/m, exit 1.
    """
    from compliance_planner.replay_live import replay_live
    rec = tmp_path / 'node.mcap'
    live = replay_live(DATA / 'contact_loss.mcap', None, params_file=PARAMS, clock=True,
                       start_node=True, node_args=['-p', f'record.path:={rec}'], timeout=20.0)
    assert not live.mismatches and live.max_deviation <= TOLERANCE, live.mismatches
    summary = replay.replay_offline(rec, None, params_file=PARAMS)
    assert not summary.per_plan and not summary.mismatches, summary.mismatches
    golden = replay.replay_offline(DATA / 'contact_loss.mcap', None, params_file=PARAMS)
    assert summary.compared == golden.compared
    assert summary.max_deviation <= TOLERANCE, summary.report()
    assert any('after the last input' in n for n in summary.notes), summary.notes


def test_an_input_cut_inside_a_word_is_rejected_live_as_offline(ros_domain_id, tmp_path):
    """
    A /contacts message cut to 30 bytes: the node's /diagnostics say what the replay's do.

    rmw_fastrtps pads a serialized message to 4 bytes, so the node decodes 32 bytes and
    gave another reason ("pose sequence runs past the end of the data") than the offline
    replay's decoder on 30 ("unpack_from requires a buffer of at least 32 bytes"):
    a /diagnostics mismatch (its status message), exit 1.
    """
    from compliance_planner.replay_live import replay_live
    cut, out = tmp_path / 'cut.mcap', tmp_path / 'out.mcap'
    n = 0
    with bag_io.BagRecorder(cut) as rec:
        for m in bag_io.read_messages(DATA / 'box_grasp.mcap', topics=bag_io.INPUT_TOPICS,
                                      decode=False):
            n += m.topic == '/contacts'
            rec.write(m.topic, m.data[:30] if m.topic == '/contacts' and n == 10 else m.data,
                      m.log_time)
    offline = replay.replay_offline(cut, out, params_file=PARAMS)
    assert offline.rejected == 1
    live = replay_live(out, None, params_file=PARAMS, clock=True, start_node=True,
                       timeout=20.0)
    assert live.rejected == 1 and not live.mismatches, live.mismatches
    assert live.compared == offline.messages_out and live.max_deviation <= TOLERANCE


def test_a_sync_request_without_answer_is_sent_again(monkeypatch):
    """
    ~/sync asked again after SYNC_RETRY_S without an answer, until the replay's timeout.

    A service's first request or response can be lost while DDS still matches the client's
    endpoints: a clean-clone run once waited its whole 20 s for the answer to one request.
    """
    import json
    import compliance_planner.replay_live as rl

    class Future:
        def __init__(self, answered):
            self.answered = answered

        def done(self):
            return self.answered

        def result(self):
            return type('R', (), {'message': json.dumps({'clock_ns': 7, 'handled': {'/c': 3}}),
                                  'values': []})

    class Sync:
        srv_name = '/compliance_planner/sync'

        def __init__(self, lost):
            self.lost, self.calls, self.removed = lost, 0, 0

        def call_async(self, request):
            self.calls += 1
            return Future(self.calls > self.lost)

        def remove_pending_request(self, future):
            self.removed += 1

    clock = [0.0]

    def spin_until(done, seconds):  # a fake clock: waiting costs the whole wait if unanswered
        if done():
            return True
        clock[0] += seconds
        return False

    driver = type('D', (), {})()
    driver._sync_request, driver.timeout, driver.spin_until = None, 20.0, spin_until
    driver._call = lambda client, request: rl._Driver._call(driver, client, request)
    monkeypatch.setattr(rl.time, 'monotonic', lambda: clock[0])
    driver._sync = Sync(lost=2)
    assert rl._Driver._node_state(driver) == (7, {'/c': 3})
    assert driver._sync.calls == 3 and driver._sync.removed == 2
    assert clock[0] == pytest.approx(2 * rl.SYNC_RETRY_S)
    driver._sync, clock[0] = Sync(lost=10 ** 6), 0.0
    with pytest.raises(rl.LiveReplayError, match='did not answer'):
        rl._Driver._node_state(driver)
    assert clock[0] == pytest.approx(20.0)
    # the node's parameters are asked the same way (a parameter it lacks: None)
    driver.client, clock[0] = Sync(lost=1), 0.0
    assert rl._Driver.node_parameter(driver, 'contacts.source') is None
    assert driver.client.calls == 2 and driver.client.removed == 1


def test_the_lockstep_waits_for_what_the_node_published(monkeypatch):
    """
    After each input the driver waits for the outputs ``~/sync`` counts, no more, no less.

    A stand-in driver on a fake clock. Before, it waited for every plan topic once one had
    arrived: a wall-clock timer step that began before an input had some outputs in the
    window already, and the lockstep lost PLAN_SETTLE_S (0.5 s) waiting for the rest, once
    or twice per 1 s bag. A message that never comes (a depth-1 output queue may let one go)
    costs PLAN_SETTLE_S once, not at every barrier after it.
    """
    import compliance_planner.replay_live as rl
    clock = [0.0]
    monkeypatch.setattr(rl.time, 'monotonic', lambda: clock[0])
    topics = ('/fingers/index/stiffness', '/fingers/index/joint_stiffness',
              '/compliance_planner/achieved_stiffness')
    inbox = []  # (arrival time, topic)

    class Executor:
        def spin_once(self, timeout_sec=None):
            due = [m for m in inbox if m[0] <= clock[0]]
            if due:
                inbox.remove(due[0])
                driver._on(due[0][1], b'')
            else:
                clock[0] += timeout_sec or 0.0

    driver = object.__new__(rl._Driver)
    driver.executor, driver.use_sync, driver.recording = Executor(), True, True
    driver.plan_topics, driver.output_topics = set(topics), frozenset(topics)
    driver.achieved_topic, driver.steps, driver.received = topics[2], None, []
    driver.current, driver.clock_ns, driver.window, driver.arrived = 0, 0, {}, {}
    driver.round, driver.step_rounds = 0, []
    driver._wait_handled = lambda clock_ns=None: None
    driver.node_published = dict.fromkeys(topics, 5)  # counted before the replay
    driver.published0 = dict(driver.node_published)

    def step(arrivals, published):
        driver.window = {}  # as the replay loop before it sends an input
        inbox.extend(arrivals)
        driver.node_published = {t: n + published.get(t, 0)
                                 for t, n in driver.node_published.items()}
        start = clock[0]
        driver.barrier()
        return clock[0] - start

    # a timer step: its first output came before the input was sent, the rest after
    driver._on(topics[0], b'')
    assert step([(clock[0], topics[1]), (clock[0], topics[2])], dict.fromkeys(topics, 1)) == 0.0
    # an output on its way: waited for, until it is here
    later = clock[0] + 0.2
    assert step([(later, topics[2])], {topics[2]: 1}) == pytest.approx(0.2, abs=0.01)
    # an output that never comes: PLAN_SETTLE_S, once
    assert step([], {topics[1]: 1}) == pytest.approx(rl.PLAN_SETTLE_S, abs=0.01)
    assert step([], {}) == 0.0
    assert step([(clock[0], topics[0])], {topics[0]: 1}) == 0.0
    assert driver.arrived == {topics[0]: 2, topics[1]: 1, topics[2]: 2}
    # an output published just after the count arrives while the barrier waits for a late
    # one: the next count includes it, and it is not waited for again (it was, 0.5 s)
    assert step([(clock[0] + 0.01, topics[1]), (clock[0] + 0.005, topics[2])],
                {topics[1]: 1}) == pytest.approx(0.01, abs=0.006)
    assert step([], {topics[2]: 1}) == 0.0
    # a node whose ~/sync says nothing of it: the window as before
    driver.node_published, driver.window = None, {}
    inbox.append((clock[0], topics[0]))
    start = clock[0]
    driver.barrier()
    assert clock[0] - start == pytest.approx(rl.PLAN_SETTLE_S, abs=0.01)


def _diagnostic_array(*names_plans):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    return DiagnosticArray(status=[DiagnosticStatus(name=name, values=[
        KeyValue(key='plans', value=str(plans))]) for name, plans in names_plans])


def test_only_the_target_nodes_statuses_are_counted_and_recorded():
    """
    /diagnostics from another node (another hand's planner): not counted, not recorded.

    Before, any status named ``...: planner`` was taken as the node's (a second hand's
    0 plans became the summary's), and every array on /diagnostics was recorded into OUT.
    """
    from rclpy.serialization import deserialize_message, serialize_message
    import compliance_planner.replay_live as rl
    from diagnostic_msgs.msg import DiagnosticArray
    driver = object.__new__(rl._Driver)
    driver._diag_type, driver.recording, driver.received, driver.arrived = (
        DiagnosticArray, True, [], {})
    driver.current, driver.clock_ns, driver.plan_topics, driver.steps = 3, 0, set(), None
    driver.planner, driver.diagnostics_seen = None, 0
    driver.round, driver.step_rounds, driver.achieved_topic = 0, [], '/a'
    driver.status_label = 'right/compliance_planner'
    mine = serialize_message(_diagnostic_array(('right/compliance_planner: planner', 61),
                                               ('right/compliance_planner: finger index', 0)))
    driver._on('/diagnostics', mine)
    for other in (('left/compliance_planner: planner', 0), ('compliance_planner: planner', 5),
                  ('right/compliance_planner_2: planner', 7)):
        driver._on('/diagnostics', serialize_message(_diagnostic_array(other)))
    assert driver.planner == {'plans': '61'} and driver.diagnostics_seen == 1
    assert [data for *_, data, _, _ in driver.received] == [mine]
    assert driver.arrived == {'/diagnostics': 1}
    # an array with others' statuses too: the node's alone are kept
    driver._on('/diagnostics', serialize_message(_diagnostic_array(
        ('left/compliance_planner: planner', 0), ('right/compliance_planner: planner', 62))))
    kept = deserialize_message(driver.received[-1][2], DiagnosticArray)
    assert [st.name for st in kept.status] == ['right/compliance_planner: planner']
    assert driver.planner == {'plans': '62'} and driver.diagnostics_seen == 2
    # the node's own `outputs` WARN (the DDS graph's, docs/bags.md): left out, as offline;
    # an array of it alone is neither recorded nor counted
    n = len(driver.received)
    driver._on('/diagnostics', serialize_message(_diagnostic_array(
        ('right/compliance_planner: outputs', 1), ('right/compliance_planner: planner', 63))))
    kept = deserialize_message(driver.received[-1][2], DiagnosticArray)
    assert [st.name for st in kept.status] == ['right/compliance_planner: planner']
    driver._on('/diagnostics', serialize_message(_diagnostic_array(
        ('right/compliance_planner: outputs', 1))))
    assert len(driver.received) == n + 1 and driver.arrived == {'/diagnostics': 3}
    assert driver.planner == {'plans': '63'} and driver.diagnostics_seen == 3


def test_another_hand_in_the_domain_does_not_change_the_live_replay(ros_domain_id, tmp_path):
    """
    A second planner (namespace /left_hand) on the same /diagnostics, --live --clock.

    Before: ``plans: 0`` (the left hand's status), its arrays recorded into OUT at log
    time 0, and a mismatch of /diagnostics (exit 1).
    """
    from compliance_planner.replay_live import replay_live
    text = PARAMS.read_text()
    assert text.count('\ncompliance_planner:\n') == 1
    params = tmp_path / 'any_node.yaml'
    params.write_text(text.replace('\ncompliance_planner:\n', '\n/**:\n'))
    env = ros_env(ros_domain_id)
    env['PYTHONPATH'] = str(ROOT) + os.pathsep + env.get('PYTHONPATH', '')
    left = subprocess.Popen(node_command(params, ['-r', '__ns:=/left_hand']), env=env,
                            cwd=str(ROOT), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        _wait_for_status('left_hand/compliance_planner: planner', left)
        out = tmp_path / 'live.mcap'
        live = replay_live(DATA / 'box_grasp.mcap', out, params_file=PARAMS, clock=True,
                           start_node=True, timeout=20.0)
        assert left.poll() is None
    finally:
        stop_process(left)
    golden = replay.replay_offline(DATA / 'box_grasp.mcap', None, params_file=PARAMS)
    assert not live.mismatches, live.mismatches
    assert (live.plans, live.rejected, live.infeasible) == (
        golden.plans, golden.rejected, golden.infeasible)
    assert live.plans > 0 and live.compared == golden.compared
    names = {st.name.split(': ')[0] for m in bag_io.read_messages(out, topics={'/diagnostics'})
             for st in m.message.status}
    assert names == {'compliance_planner'}


def _wait_for_status(name: str, proc, seconds: float = 20.0) -> None:
    """Return once a status named ``name`` was heard on /diagnostics."""
    import time
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from diagnostic_msgs.msg import DiagnosticArray
    ctx = Context()
    rclpy.init(context=ctx, args=[])
    heard = []
    try:
        node = rclpy.create_node('status_listener', context=ctx, use_global_arguments=False,
                                 start_parameter_services=False)
        node.create_subscription(DiagnosticArray, '/diagnostics', lambda m: heard.extend(
            st.name for st in m.status), 10)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        end = time.monotonic() + seconds
        while name not in heard and time.monotonic() < end and proc.poll() is None:
            executor.spin_once(timeout_sec=0.1)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    assert name in heard, f'no {name!r} on /diagnostics within {seconds:g} s'


def test_a_node_with_transient_local_setpoints_is_driven(ros_domain_id, tmp_path):
    """
    ``-p qos.durability:=transient_local``: the driver's inputs match the node's setpoints.

    Before, the inputs were published volatile: the node's transient local subscriptions did
    not match (incompatible QoS warnings) and the replay failed blaming a remap (exit 2).
    """
    from compliance_planner.replay_live import replay_live
    bag, out = DATA / 'nan_message.mcap', tmp_path / 'live.mcap'
    live = replay_live(bag, out, params_file=PARAMS, clock=True, start_node=True,
                       timeout=20.0, node_args=['-p', 'qos.durability:=transient_local'])
    golden = replay.replay_offline(bag, None, params_file=PARAMS)
    assert not live.mismatches and live.max_deviation <= TOLERANCE, live.mismatches
    assert live.compared == golden.compared > 0
    assert (live.plans, live.rejected, live.infeasible) == (
        golden.plans, golden.rejected, golden.infeasible)
    # OUT's metadata: the parameter file and the overrides the node ran with (D)
    assert bag_io.read_metadata(out)['compliance_planner']['params'] == (
        f'{PARAMS.name}, -p qos.durability:=transient_local, -p use_sim_time:=true, '
        '-p publish.executor:=single_threaded')


def test_the_overrides_of_a_started_node_are_named_as_ros2_writes_them():
    """-p and --param NAME:=VALUE, a --params-file by its name; remaps are no parameters."""
    from compliance_planner.replay_live import node_overrides
    assert node_overrides(['-p', 'a.b:=1', '-r', 'x:=/y', '--param', 'c:=[1, 2]',
                           '--params-file', '/tmp/more.yaml', '-p']) == [
        '-p a.b:=1', '-p c:=[1, 2]', 'more.yaml']
    assert node_overrides([]) == []


def test_a_subscription_with_an_incompatible_qos_is_named_in_the_error(ros_domain_id):
    """
    A node whose /joint_states subscription requests a deadline: the error says QoS.

    The driver's publishers offer no deadline, so that subscription never matches; before,
    the error named only a remap, a namespace or a slow start as causes.
    """
    import threading
    import rclpy
    from rclpy.context import Context
    from rclpy.duration import Duration
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile
    from compliance_planner.replay_live import LiveReplayError, replay_live
    from geometry_msgs.msg import PoseArray, PoseStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    ctx = Context()
    rclpy.init(context=ctx, args=[])
    node = rclpy.create_node('compliance_planner', context=ctx, use_global_arguments=False)
    types = {bag_io.JOINT_STATE: JointState, bag_io.POSE_ARRAY: PoseArray,
             bag_io.POSE_STAMPED: PoseStamped, bag_io.FLOAT64_MULTI_ARRAY: Float64MultiArray}
    for topic, kind in bag_io.INPUT_TOPICS.items():
        qos = QoSProfile(depth=10)
        if topic == '/joint_states':
            qos.deadline = Duration(seconds=1)
        node.create_subscription(types[kind], topic, lambda msg: None, qos)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.05)
    spinning = threading.Thread(target=spin, daemon=True)
    spinning.start()
    try:
        with pytest.raises(LiveReplayError) as info:
            replay_live(DATA / 'nan_message.mcap', None, params_file=PARAMS, timeout=5.0)
    finally:
        stop.set()
        spinning.join(5.0)
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    text = str(info.value)
    assert 'does not subscribe to /joint_states within 5 s' in text, text
    assert 'requests a QoS' in text and '/joint_states (DEADLINE)' in text, text


#: publish.mode timer: the publish timer steps between the diagnostics
TIMER_MODE = {'compliance_planner': {'ros__parameters': {
    'publish': {'mode': 'timer', 'rate': 30.0, 'diagnostics_rate': 7.0, 'markers_rate': 3.0},
    'timeouts': {'on_stale': 'hold'}}}}


@pytest.mark.parametrize('mode, bag', [('timer', 'stale_gap'), ('on_input', 'sphere_grasp')])
def test_the_closing_tick_adds_no_plan_to_the_live_counts(ros_domain_id, tmp_path, mode, bag):
    """
    --live --clock: the counts are the node's at its last input (its ~/sync gives them).

    publish.mode timer: the closing tick (the next diagnostics time) also fires the publish
    timer, which plans what the last input left pending. Before, that plan was counted: 30
    plans, 30 infeasible, against the offline replay's (and OUT's last /diagnostics') 29.
    on_input (sphere_grasp): the counts worked out from the statuses could not tell which
    steps planned, and a note said the counts might include the closing tick's.
    """
    from compliance_planner.replay_live import replay_live
    params = [PARAMS]
    if mode == 'timer':
        timer = tmp_path / 'timer.yaml'
        timer.write_text(yaml.safe_dump(TIMER_MODE))
        params.append(timer)
    golden = tmp_path / 'golden.mcap'
    offline = replay.replay_offline(DATA / f'{bag}.mcap', golden, params_file=params)
    live = replay_live(golden, None, params_file=params, clock=True, start_node=True,
                       timeout=20.0)
    assert not live.mismatches and live.max_deviation <= TOLERANCE, live.mismatches
    assert live.compared == offline.messages_out > 0
    assert (live.plans, live.rejected, live.infeasible) == (
        offline.plans, offline.rejected, offline.infeasible)
    assert offline.plans > 0 and not live.notes, live.notes


def test_closing_counts_leave_out_the_closing_ticks_plans():
    """Which counts of the statuses before and at the closing tick are the node's at the end."""
    from compliance_planner.replay_live import closing_counts

    def status(plans, infeasible, feasible='False', rejected=2):
        return {'plans': str(plans), 'infeasible_plans': str(infeasible),
                'rejected_messages': str(rejected), 'feasible': feasible}
    before, closing = status(29, 29, rejected=1), status(30, 30)
    assert closing_counts(before, 0, closing, 0) == (closing, None)  # no step: as published
    assert closing_counts(None, 3, None, 1) == (None, None)
    assert closing_counts(before, 0, None, 1) == (before, None)
    # no step since the last status: its counts (the rejections: the closing status's)
    assert closing_counts(before, 0, closing, 1) == (status(29, 29), None)
    # steps since, none of which planned
    assert closing_counts(status(30, 30), 4, closing, 1) == (closing, None)
    # every step planned, the closing tick's too: its plan (infeasible or not) taken off
    assert closing_counts(status(26, 26), 3, closing, 1) == (status(29, 29), None)
    assert closing_counts(status(26, 25), 3, status(30, 29, 'True'), 1) == (
        status(29, 29, 'True'), None)
    # some did: not known which, the closing counts and a note
    counts, note = closing_counts(status(27, 27), 3, closing, 1)
    assert counts == closing and 'closing tick' in note
    counts, note = closing_counts(None, 3, closing, 1)
    assert counts == closing and 'closing tick' in note


def test_a_renamed_live_node_compares_the_goldens_private_topics(ros_domain_id, tmp_path):
    """
    ``--node-name hand_b`` against a node so named: the golden's achieved stiffness compares.

    The golden's ``/compliance_planner/achieved_stiffness`` and ``~/markers`` are read as
    ``/hand_b/...`` (only the private topics follow ``--node-name``); before, they were
    skipped as 'not an input of the planner' and every step mismatched with 'no recorded
    output'. (ros_domain_id: the started node's domain, via os.environ.)
    """
    from compliance_planner.replay_live import replay_live
    text = PARAMS.read_text()
    assert text.count('\ncompliance_planner:\n') == 1
    params = tmp_path / 'any_node.yaml'
    params.write_text(text.replace('\ncompliance_planner:\n', '\n/**:\n'))
    source = DATA / 'box_grasp.mcap'
    live = replay_live(source, None, params_file=params, clock=True, start_node=True,
                       node_name='hand_b', node_args=['-r', '__node:=hand_b'], timeout=20.0)
    golden = replay.replay_offline(source, None, params_file=PARAMS)
    assert not live.mismatches, live.mismatches[:3]
    assert not live.skipped, live.skipped
    assert live.compared == golden.compared > 0
    assert '/hand_b/achieved_stiffness' in live.deviation_by_topic
    assert live.max_deviation <= TOLERANCE


def test_every_test_that_starts_a_node_has_a_domain_of_its_own():
    """
    A test that starts a node takes ``ros_domain_id`` (or ``node_process``, which does).

    Without it, the node joins whatever ROS_DOMAIN_ID the shell exports (another test run's,
    a user's robot) and the replay sets one for the rest of the pytest process.
    """
    import inspect
    import sys
    module = sys.modules[__name__]
    starts = ('start_node=True', "'--start-node'", 'node_command(')
    missing = []
    for name, func in inspect.getmembers(module, inspect.isfunction):
        if (not name.startswith('test_') or func.__module__ != __name__
                or func is test_every_test_that_starts_a_node_has_a_domain_of_its_own):
            continue
        source = inspect.getsource(func)
        params = inspect.signature(func).parameters
        if any(s in source for s in starts) and not (
                'ros_domain_id' in params or 'node_process' in params):
            missing.append(name)
    assert not missing, missing
