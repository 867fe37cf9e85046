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

"""Safety on the way out: bounds, rates, and no step on activation or on re-planning."""

from compliance_planner.errors import InputError, ShapeError
from compliance_planner.gain_safety import clamp_gains, GainBounds, GainRamp, rate_limit
import numpy as np
from numpy.testing import assert_allclose
import pytest

DT = 0.01  # s, a 100 Hz publisher


def _run(ramp, targets, t0=0.0):
    """Feed (stiffness, damping) targets one per DT; return the published sequence."""
    out = []
    for i, (k, d) in enumerate(targets):
        out.append(ramp.step(k, d, t0 + (i + 1) * DT))
    return out


def _assert_no_step(prev, seq, k_rate, d_rate):
    """Check that every published value is within rate * DT of the one before."""
    k_prev, d_prev = prev
    for g in seq:
        assert np.all(np.abs(g.stiffness - k_prev) <= k_rate * DT * (1 + 1e-12) + 1e-15), (
            g.stiffness, k_prev)
        assert np.all(np.abs(g.damping - d_prev) <= d_rate * DT * (1 + 1e-12) + 1e-15), (
            g.damping, d_prev)
        k_prev, d_prev = g.stiffness, g.damping


def test_activation_starts_at_the_gains_in_force_and_ramps_to_a_step_target():
    b = GainBounds.create(4, stiffness_max=10.0, damping_max=0.5, stiffness_rate_max=20.0,
                          damping_rate_max=1.0)
    ramp = GainRamp(b)
    k0 = np.array([1.0, 2.0, 3.0, 4.0])
    d0 = np.full(4, 0.1)
    first = ramp.activate(k0, d0, now=0.0)
    assert_allclose(first.stiffness, k0, atol=0)  # the first output IS the gains in force
    assert_allclose(first.damping, d0, atol=0)
    target = (np.array([8.0, 2.0, 0.0, 9.0]), np.array([0.3, 0.1, 0.0, 0.2]))
    seq = _run(ramp, [target] * 100)
    _assert_no_step((k0, d0), seq, 20.0, 1.0)
    assert seq[0].ramping and not seq[-1].ramping
    assert_allclose(seq[-1].stiffness, target[0])
    assert_allclose(seq[-1].damping, target[1])
    # 7 N*m/rad at 20 N*m/rad/s takes 0.35 s = 35 steps: reached exactly then, not before
    assert seq[33].ramping and not seq[35].ramping


def test_replanning_mid_ramp_does_not_step():
    b = GainBounds.create(2, stiffness_rate_max=5.0, damping_rate_max=0.5)
    ramp = GainRamp(b)
    ramp.activate(np.zeros(2), np.zeros(2), now=0.0)
    up = (np.array([4.0, 4.0]), np.array([0.4, 0.4]))
    down = (np.array([0.5, 3.0]), np.array([0.0, 0.4]))
    seq = _run(ramp, [up] * 30 + [down] * 30 + [up] * 100)
    _assert_no_step((np.zeros(2), np.zeros(2)), seq, 5.0, 0.5)
    # the re-plan at step 30 reverses the first joint from where it was, not from a target
    assert_allclose(seq[29].stiffness[0], 1.5)
    assert_allclose(seq[30].stiffness[0], 1.45)
    assert_allclose(seq[-1].stiffness, up[0])


def test_bounds_clip_the_target_and_in_force_gains_outside_are_ramped_in():
    b = GainBounds.create(3, stiffness_min=0.5, stiffness_max=[10.0, 10.0, 12.0],
                          damping_max=0.2, stiffness_rate_max=100.0, damping_rate_max=10.0)
    ramp = GainRamp(b)
    ramp.activate(np.array([20.0, 0.0, 5.0]), np.array([1.0, 0.0, 0.1]), now=0.0)
    target = (np.array([50.0, 0.0, 11.0]), np.array([0.5, 0.1, 0.1]))
    seq = _run(ramp, [target] * 50)
    _assert_no_step((np.array([20.0, 0.0, 5.0]), np.array([1.0, 0.0, 0.1])), seq, 100.0, 10.0)
    assert seq[0].bounded
    assert_allclose(seq[-1].stiffness, [10.0, 0.5, 11.0])
    assert_allclose(seq[-1].damping, [0.2, 0.1, 0.1])
    # once inside, it stays inside
    inside = [g for g in seq if np.all(g.stiffness <= [10.0, 10.0, 12.0])]
    assert inside and all(np.all(g.stiffness >= 0.0) for g in inside)


def test_matrix_gains_stay_psd_and_rate_limited(rng):
    n = 4
    A = rng.normal(size=(n, n))
    B = rng.normal(size=(n, 2))
    K0 = A @ A.T
    K1 = 30.0 * B @ B.T  # rank 2: PSD, singular
    rates = np.array([5.0, 10.0, 10.0, 20.0])
    b = GainBounds.create(n, stiffness_max=[8.0, 50.0, 50.0, 50.0], stiffness_rate_max=rates,
                          damping_rate_max=rates)
    ramp = GainRamp(b)
    ramp.activate(K0, 0.1 * K0, now=0.0)
    bounded = clamp_gains(K1, np.zeros(n), np.array([8.0, 50.0, 50.0, 50.0]))
    elem_rate = np.minimum.outer(rates, rates)
    # along a straight line the slowest element sets the time to arrive
    steps = int(np.ceil(np.max(np.abs(bounded - K0) / elem_rate) / DT))
    seq = _run(ramp, [(K1, 0.1 * K1)] * (steps + 2))
    assert seq[steps - 2].ramping
    prev = K0
    for g in seq:
        assert np.all(np.abs(g.stiffness - prev) <= elem_rate * DT * (1 + 1e-9) + 1e-12)
        assert np.linalg.eigvalsh(g.stiffness)[0] >= -1e-9
        assert np.linalg.eigvalsh(g.damping)[0] >= -1e-9
        prev = g.stiffness
    assert_allclose(seq[-1].stiffness, bounded, rtol=1e-9)
    assert bounded[0, 0] <= 8.0 * (1 + 1e-12)


def test_clamp_matrix_keeps_coupling_sign_and_psd(rng):
    A = rng.normal(size=(3, 3))
    K = 100.0 * A @ A.T
    lo = np.array([1.0, 1.0, 500.0])
    hi = np.array([10.0, 1e9, 1e9])
    C = clamp_gains(K, lo, hi)
    assert np.all(np.diag(C) <= hi * (1 + 1e-12))
    assert np.all(np.diag(C) >= lo * (1 - 1e-12))
    assert np.linalg.eigvalsh(C)[0] >= -1e-9
    assert_allclose(np.sign(C[0, 1]), np.sign(K[0, 1]))
    v = clamp_gains(np.array([-1.0, 5.0, 20.0]), np.zeros(3), np.full(3, 10.0))
    assert_allclose(v, [0.0, 5.0, 10.0])


def test_clamp_matrix_puts_a_joint_above_its_limit_at_the_limit(rng):
    """A joint above its limit gets its limit (as a vector clips it), the others keep theirs."""
    A = rng.normal(size=(4, 4))
    K = 10.0 * A @ A.T + np.eye(4)
    hi = np.diag(K).copy()
    hi[[0, 2]] *= [0.25, 0.6]  # two joints above their limits
    hi[3] *= 4.0
    C = clamp_gains(K, np.zeros(4), hi)
    # the congruence S K S with S_ii = sqrt(hi_i / K_ii) is the least scaling that meets hi
    assert_allclose(np.diag(C), np.minimum(np.diag(K), hi), rtol=1e-12)
    assert_allclose(np.diag(C), clamp_gains(np.diag(K), np.zeros(4), hi), rtol=1e-12)
    assert np.linalg.eigvalsh(C)[0] >= -1e-12 * np.abs(C).max()


def test_rate_limit_holds_for_no_time_and_moves_freely_without_limit():
    assert_allclose(rate_limit(np.ones(2), np.zeros(2), np.ones(2), 0.0), np.ones(2))
    assert_allclose(rate_limit(np.ones(2), np.zeros(2), np.full(2, np.inf), 0.1), np.zeros(2))


def test_non_finite_target_and_time_going_back_hold_the_gains():
    ramp = GainRamp(GainBounds.create(2, stiffness_rate_max=1.0, damping_rate_max=1.0))
    ramp.activate(np.ones(2), np.ones(2), now=1.0)
    g = ramp.step(np.array([np.nan, 2.0]), np.ones(2), now=1.1)
    assert_allclose(g.stiffness, 1.0)
    assert 'not finite' in g.notes[0]
    g = ramp.step(np.full(2, 5.0), np.ones(2), now=0.5)  # clock jumped back
    assert_allclose(g.stiffness, 1.0)
    assert any('backwards' in n for n in g.notes)
    # and counts from there: 0.1 s later it moves 0.1, not frozen until the clock is back
    # at 1.1 s (a sim-time reset froze the adapters' commands for as long as the jump)
    g = ramp.step(np.full(2, 5.0), np.ones(2), now=0.6)
    assert_allclose(g.stiffness, 1.1)


@pytest.mark.parametrize('bad', [np.nan, np.inf, -np.inf])
def test_a_nan_or_infinite_time_holds_the_gains_and_does_not_stop_the_ramp(bad):
    """
    A NaN ``now`` set the ramp's time to NaN: every later step moved by min(NaN, max_dt).

    That is NaN gains for good; with a zero rate, now = inf gave 0 * inf = NaN. The rule, as
    for a clock that goes back: hold for this step, then ramp by rate * dt again.
    """
    for rate in (10.0, 0.0):
        ramp = GainRamp(GainBounds.create(2, stiffness_rate_max=rate), max_dt=0.02)
        ramp.activate(np.ones(2), np.ones(2), 0.0)
        g = ramp.step(np.full(2, 5.0), np.ones(2), bad)
        assert_allclose(g.stiffness, 1.0, rtol=0, atol=0)
        assert_allclose(g.damping, 1.0, rtol=0, atol=0)
        assert any('time is not finite' in n for n in g.notes)
        g = ramp.step(np.full(2, 5.0), np.ones(2), 0.01)  # counts from 0.0, its last time
        assert np.all(np.isfinite(g.stiffness))
        assert_allclose(g.stiffness, 1.0 + rate * 0.01, rtol=1e-12)
    with pytest.raises(InputError, match='^now: must be a finite time'):
        GainRamp(GainBounds.create(2)).activate(np.ones(2), np.ones(2), bad)


def test_gains_near_the_largest_double_are_never_let_out_non_finite():
    """(G + G^T) / 2 overflowed for entries beyond 9e307: clamp_gains returned inf or NaN."""
    big = np.full((2, 2), 1e308)
    out = clamp_gains(big, np.zeros(2), np.full(2, np.inf))
    assert np.all(np.isfinite(out))
    assert_allclose(out, big, rtol=1e-15)  # symmetric and within the bounds: unchanged
    out = clamp_gains(big, np.zeros(2), np.full(2, 10.0))
    assert np.all(np.isfinite(out)) and np.all(np.diag(out) <= 10.0 * (1 + 1e-12))
    ramp = GainRamp(GainBounds.create(2, stiffness_max=10.0))
    ramp.activate(np.eye(2), np.eye(2), 0.0)
    g = ramp.step(big, np.eye(2), 0.1)
    assert np.all(np.isfinite(g.stiffness)) and np.all(np.diag(g.stiffness) <= 10.0 + 1e-9)
    ramp = GainRamp(GainBounds.create(2))
    ramp.activate(-big, np.eye(2), 0.0)
    ramp.set_bounds(GainBounds.create(2, stiffness_max=1.0))
    assert np.all(np.isfinite(ramp.current[0]))
    # a step whose difference overflows (from -1e308 to 1e308) is held, not let out
    g = ramp.step(big, np.eye(2), 0.1)
    assert np.all(np.isfinite(g.stiffness)) and np.all(np.isfinite(g.damping))
    with pytest.raises(InputError, match='^gains: must be finite'):
        clamp_gains([np.nan, 1.0], np.zeros(2), np.ones(2))


def test_values_that_are_not_numbers_are_refused_by_name():
    """A string gave numpy's bare ValueError (could not convert string to float)."""
    with pytest.raises(InputError, match='^stiffness_max: holds a value that is not a number'):
        GainBounds.create(2, stiffness_max='a')
    ramp = GainRamp(GainBounds.create(2))
    with pytest.raises(InputError, match='^stiffness_in_force: '):
        ramp.activate('a', np.ones(2), 0.0)
    ramp.activate(np.ones(2), np.ones(2), 0.0)
    with pytest.raises(InputError, match='^stiffness_target: holds a value that is not a'):
        ramp.step('a', np.ones(2), 0.1)
    with pytest.raises(InputError, match='^damping_target: '):
        ramp.step(np.ones(2), ['x', 1.0], 0.1)
    for now in ('a', None):
        with pytest.raises(InputError, match='^now: must be a time'):
            ramp.step(np.ones(2), np.ones(2), now)
    assert_allclose(ramp.step(np.ones(2), np.ones(2), 0.1).stiffness, 1.0)


def test_inactive_ramp_and_bad_bounds_are_rejected():
    ramp = GainRamp(GainBounds.create(2))
    with pytest.raises(InputError, match='not active'):
        ramp.step(np.ones(2), np.ones(2), now=0.0)
    with pytest.raises(ShapeError):
        ramp.activate(np.ones(3), np.ones(3), now=0.0)
    with pytest.raises(InputError, match='not finite'):
        ramp.activate(np.array([np.inf, 1.0]), np.ones(2), now=0.0)
    with pytest.raises(InputError, match='<= stiffness_max'):
        GainBounds.create(2, stiffness_min=5.0, stiffness_max=1.0)
    with pytest.raises(ShapeError):
        GainBounds.create(2, damping_max=[1.0, 2.0, 3.0])
    with pytest.raises(InputError, match='>= 0'):
        GainBounds.create(2, stiffness_rate_max=-1.0)
    ramp.activate(np.ones(2), np.ones(2), now=0.0)
    ramp.deactivate()
    assert not ramp.active and ramp.current is None


def test_a_ramp_after_a_pause_moves_one_timer_period_not_the_pause():
    """max_dt (the ramp timer's period) bounds the time a step moves for."""
    ramp = GainRamp(GainBounds.create(2, stiffness_rate_max=1.0, damping_rate_max=1.0),
                    max_dt=0.02)
    ramp.activate(np.ones(2), np.ones(2), now=0.0)
    g = ramp.step(np.full(2, 5.0), np.ones(2), now=3.0)  # first step after 3 s at rest
    assert_allclose(g.stiffness, 1.02)
    assert g.ramping
    g = ramp.step(np.full(2, 5.0), np.ones(2), now=3.01)  # then as the timer ticks
    assert_allclose(g.stiffness, 1.03)
    free = GainRamp(GainBounds.create(2, stiffness_rate_max=1.0, damping_rate_max=1.0))
    free.activate(np.ones(2), np.ones(2), now=0.0)
    assert_allclose(free.step(np.full(2, 5.0), np.ones(2), now=3.0).stiffness, 4.0)


@pytest.mark.parametrize('matrix', [False, True])
def test_bounds_lowered_at_run_time_hold_at_once_and_raised_ones_ramp(matrix):
    """
    set_bounds: a stiffness above a lowered maximum drops to it at once; a raised one ramps.

    The node's own setpoints hold limits lowered at run time at once; the adapters' ramps kept
    the bounds they were made with (a raised limit went on clipping, a lowered one was ramped
    down to by the rate).
    """
    n = 4
    rate = 1.0
    ramp = GainRamp(GainBounds.create(n, stiffness_max=10.0, stiffness_rate_max=rate))
    k = np.full(n, 8.0)
    d = np.full(n, 0.1)
    if matrix:
        k, d = np.diag(k) + 0.5, np.diag(d)
    ramp.activate(k, d, now=0.0)
    ramp.set_bounds(GainBounds.create(n, stiffness_max=5.0, stiffness_rate_max=rate))
    out = ramp.step(k, d, now=0.01)
    diag = np.diag(out.stiffness) if matrix else out.stiffness
    assert np.all(diag <= 5.0 * (1 + 1e-12)), diag
    if matrix:  # scaled, not clipped: still symmetric PSD
        assert np.linalg.eigvalsh(out.stiffness)[0] >= 0.0
    ramp.set_bounds(GainBounds.create(n, stiffness_max=20.0, stiffness_rate_max=rate))
    up = ramp.step(2.0 * k, d, now=0.02)  # toward 16: by the rate, 0.01 per 0.01 s
    up_diag = np.diag(up.stiffness) if matrix else up.stiffness
    assert np.all(up_diag - diag <= rate * 0.01 * (1 + 1e-9)) and up.ramping
    with pytest.raises(ShapeError):
        ramp.set_bounds(GainBounds.create(n + 1, stiffness_max=5.0))


def test_bounds_refuse_a_minimum_above_its_maximum_on_any_one_joint():
    """A per-joint minimum above that joint's maximum is refused, even when the others are fine."""
    with pytest.raises(InputError, match='^stiffness_min: must be <= stiffness_max'):
        GainBounds.create(3, stiffness_min=[0.0, 5.0, 0.0], stiffness_max=[10.0, 1.0, 10.0])
    with pytest.raises(InputError, match='^damping_min: must be <= damping_max'):
        GainBounds.create(2, damping_min=[0.1, 0.0], damping_max=[0.05, 1.0])
    GainBounds.create(2, stiffness_min=[1.0, 0.0], stiffness_max=[1.0, 0.0])  # equal is fine


@pytest.mark.parametrize('field', ['stiffness_min', 'damping_min'])
def test_an_infinite_minimum_is_refused(field):
    """
    A minimum of inf is refused: no finite gain meets it.

    The ramp would chase it for good (every step up by the rate, never reached) or, with no
    rate limit, let out inf. A maximum may be inf (none).
    """
    with pytest.raises(InputError, match=f'^{field}: values must be numbers'):
        GainBounds.create(2, **{field: [0.0, np.inf]})
    GainBounds.create(2, stiffness_max=np.inf, damping_max=np.inf)  # fine: no maximum


def test_a_held_non_finite_target_is_a_step_the_next_one_counts_from():
    """
    The output held for a non-finite target is an output: the next moves rate x the time since.

    Every output is within the rate of the one before (the module's "no step" rule): held at
    t = 1 s, the next output at 1.1 s moves at most 0.1 s x 1 N*m/rad/s from it, not the 1.1
    s since the activation.
    """
    ramp = GainRamp(GainBounds.create(1, stiffness_rate_max=1.0, damping_rate_max=1.0))
    ramp.activate(np.zeros(1), np.zeros(1), now=0.0)
    held = ramp.step(np.array([np.nan]), np.zeros(1), now=1.0)
    assert_allclose(held.stiffness, 0.0)
    out = ramp.step(np.array([10.0]), np.zeros(1), now=1.1)
    assert_allclose(out.stiffness, 0.1, rtol=1e-9)


@pytest.mark.parametrize('matrix', [False, True])
def test_bounded_is_true_when_either_gain_was_bounded(matrix):
    """SafeGains.bounded: the target was changed by the bounds, the stiffness or the damping."""
    ramp = GainRamp(GainBounds.create(2, stiffness_max=5.0, damping_max=1.0))
    shape = (lambda v: np.diag(v)) if matrix else (lambda v: np.asarray(v, dtype=float))
    ramp.activate(shape([1.0, 1.0]), shape([0.1, 0.1]), now=0.0)
    assert not ramp.step(shape([4.0, 4.0]), shape([0.5, 0.5]), now=0.1).bounded
    for k, d in (([9.0, 4.0], [0.5, 0.5]), ([4.0, 4.0], [0.5, 3.0])):
        out = ramp.step(shape(k), shape(d), now=0.2)
        assert out.bounded and 'bounded to the per-joint limits' in out.notes[0], (k, d)


def test_ramping_until_the_output_equals_the_target_to_the_tolerance():
    """
    SafeGains.ramping: True while the output has not reached the target (to 1e-12 relative).

    A rate that leaves the first step 1e-7 of the target short is still ramping; the next
    step reaches it.
    """
    ramp = GainRamp(GainBounds.create(1, stiffness_rate_max=(1.0 - 1e-7) / 0.1))
    ramp.activate(np.zeros(1), np.zeros(1), now=0.0)
    out = ramp.step(np.ones(1), np.zeros(1), now=0.1)
    assert_allclose(out.stiffness, 1.0 - 1e-7, rtol=1e-12)
    assert out.ramping and 'ramping towards the target gains' in out.notes
    out = ramp.step(np.ones(1), np.zeros(1), now=0.2)
    assert_allclose(out.stiffness, 1.0, rtol=0, atol=0)
    assert not out.ramping


@pytest.mark.parametrize('matrix', [False, True])
def test_a_minimum_raised_at_run_time_is_ramped_to(matrix):
    """
    set_bounds: only a lowered maximum holds at once; a raised minimum bounds the targets.

    The gains in force go up to it by the rate limit, never by a step.
    """
    ramp = GainRamp(GainBounds.create(2, stiffness_rate_max=1.0))
    k = np.eye(2) if matrix else np.ones(2)
    ramp.activate(k, 0.0 * k, now=0.0)
    ramp.set_bounds(GainBounds.create(2, stiffness_min=5.0, stiffness_rate_max=1.0))
    assert_allclose(ramp.current[0], k, rtol=0, atol=0)
    out = ramp.step(k, 0.0 * k, now=0.01)
    diag = np.diag(out.stiffness) if matrix else out.stiffness
    assert_allclose(diag, 1.01, rtol=1e-12)
    assert out.bounded and out.ramping


@pytest.mark.filterwarnings('error::RuntimeWarning')  # numpy's warning is not the caller's
def test_a_damping_step_that_overflows_is_held():
    """As for the stiffness: a damping step from -1e308 to 1e308 is held, not let out as inf."""
    big = np.full((2, 2), 1e308)
    ramp = GainRamp(GainBounds.create(2))
    ramp.activate(np.eye(2), -big, 0.0)
    g = ramp.step(np.eye(2), big, 0.1)
    assert np.all(np.isfinite(g.damping)) and np.all(np.isfinite(g.stiffness))
    assert_allclose(g.damping, -big, rtol=0, atol=0)
    assert 'the step overflows: holding the gains' in g.notes


@pytest.mark.filterwarnings('error::RuntimeWarning')  # numpy's warning is not the caller's
@pytest.mark.parametrize('rate', [1.0, np.inf])
def test_vector_steps_between_gains_near_the_largest_double_stay_finite(rate):
    """
    Per-joint gains from -1e308 to 1e308: their difference overflows, the step does not.

    At a finite rate the gains move by rate * dt (below the rounding of 1e308 here) and still
    ramp; at an infinite rate the difference is inf and the gains are held.
    """
    big = np.full(2, 1e308)
    ramp = GainRamp(GainBounds.create(2, damping_rate_max=rate))
    ramp.activate(np.ones(2), -big, 0.0)
    g = ramp.step(np.ones(2), big, 0.1)
    assert np.all(np.isfinite(g.damping)) and g.ramping
    want = -big + rate * 0.1 if np.isfinite(rate) else -big
    assert_allclose(g.damping, want, rtol=0, atol=0)
    assert ('the step overflows: holding the gains' in g.notes) == (not np.isfinite(rate))


def test_gains_in_force_of_two_shapes_are_refused():
    """activate: the stiffness and damping in force must have one shape (vectors or matrices)."""
    ramp = GainRamp(GainBounds.create(2))
    with pytest.raises(ShapeError, match='^damping_in_force'):
        ramp.activate(np.ones(2), np.eye(2), now=0.0)
    assert not ramp.active
