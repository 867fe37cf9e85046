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
Safety on the way out: per-joint gain bounds, a rate limit, and a ramp from the gains in force.

numpy only. One :class:`GainRamp` per finger and per output (each adapter has its own gains
in force). Gains are either one value per joint, shape (n,), or a matrix, shape (n, n); the
stiffness is in N*m/rad and the damping in N*m*s/rad for joint gains (N/m and N*s/m for
fingertip gains: the maths is the same, "joint" then means "axis").

- **Bounds** (:func:`clamp_gains`): a vector is clipped to ``[lo, hi]`` element by element.
  A symmetric matrix G keeps its coupling and stays positive semi-definite: first
  ``G <- S G S`` with ``S = diag(min(1, sqrt(hi_i / G_ii)))`` (a congruence, so PSD is kept and
  ``G_ii <= hi_i``), then ``G <- G + diag(max(lo_i - G_ii, 0))`` (adds a PSD diagonal).
- **Rate** (per joint, per second): a vector moves each element by at most ``rate_i dt``. A
  matrix moves along the straight line to its target, ``G + s (T - G)`` with the largest
  ``s <= 1`` that keeps every element's change within ``min(rate_i, rate_j) dt``: a convex
  combination of PSD matrices is PSD, so every published matrix is.
- **No step**: :meth:`GainRamp.activate` takes the gains in force (read from the driver, or
  the controller's configured defaults) and the first output equals them; every later output
  is within the rate of the previous one, whatever the target does (re-planning only changes
  the target). Gains in force outside the bounds are ramped into them, not jumped.
- A non-finite target is not followed: the ramp holds and says so; so does a NaN or infinite
  time (the ramp counts on from its last finite time), and a step that would overflow.
"""

from dataclasses import dataclass
import math

from compliance_planner.errors import InputError, ShapeError
from compliance_planner.spatial import float_array, FloatArray
import numpy as np


def _per_joint(name: str, value, n: int, *, allow_inf: bool = True) -> FloatArray:
    v = float_array(name, value).reshape(-1)
    if v.size == 1:
        v = np.full(n, float(v[0]))
    if v.shape != (n,):
        raise ShapeError(name, f'1 or {n} values', f'{v.size} values')
    if np.any(np.isnan(v)) or (not allow_inf and not np.all(np.isfinite(v))):
        raise InputError(name, f'values must be numbers, got {v.tolist()}')
    if np.any(v < 0.0):
        raise InputError(name, f'values must be >= 0, got {v.tolist()}')
    return v


@dataclass(frozen=True)
class GainBounds:
    """
    Per-joint bounds and rates of one finger's gains.

    :ivar stiffness_min: shape (n,), N*m/rad.
    :ivar stiffness_max: shape (n,), N*m/rad (inf = none).
    :ivar damping_min: shape (n,), N*m*s/rad.
    :ivar damping_max: shape (n,), N*m*s/rad (inf = none).
    :ivar stiffness_rate_max: largest change per second, shape (n,), N*m/rad/s (inf = none).
    :ivar damping_rate_max: largest change per second, shape (n,), N*m*s/rad/s (inf = none).
    """

    stiffness_min: FloatArray
    stiffness_max: FloatArray
    damping_min: FloatArray
    damping_max: FloatArray
    stiffness_rate_max: FloatArray
    damping_rate_max: FloatArray

    @property
    def size(self) -> int:
        """Return n, the number of joints."""
        return int(self.stiffness_min.size)

    @staticmethod
    def create(n: int, *, stiffness_min=0.0, stiffness_max=np.inf, damping_min=0.0,
               damping_max=np.inf, stiffness_rate_max=np.inf, damping_rate_max=np.inf
               ) -> 'GainBounds':
        """
        Build bounds for n joints from scalars (same for every joint) or per-joint lists.

        :param n: number of joints.
        :return: the bounds.
        :raises ShapeError: for a list of the wrong length.
        :raises InputError: for a negative value, NaN, or a minimum above its maximum.
        """
        b = GainBounds(
            _per_joint('stiffness_min', stiffness_min, n, allow_inf=False),
            _per_joint('stiffness_max', stiffness_max, n),
            _per_joint('damping_min', damping_min, n, allow_inf=False),
            _per_joint('damping_max', damping_max, n),
            _per_joint('stiffness_rate_max', stiffness_rate_max, n),
            _per_joint('damping_rate_max', damping_rate_max, n))
        for what, lo, hi in (('stiffness', b.stiffness_min, b.stiffness_max),
                             ('damping', b.damping_min, b.damping_max)):
            if np.any(lo > hi):
                raise InputError(f'{what}_min', f'must be <= {what}_max: {lo.tolist()} > '
                                                f'{hi.tolist()}')
        return b


def clamp_gains(G: FloatArray, lo: FloatArray, hi: FloatArray) -> FloatArray:
    """
    Bound gains per joint: clip a vector; scale and shift a matrix so that it stays PSD.

    :param G: gains, shape (n,) or (n, n) (symmetric).
    :param lo: per-joint minimum, shape (n,).
    :param hi: per-joint maximum, shape (n,) (inf allowed).
    :return: bounded gains, same shape as G; for a matrix ``lo_i <= G_ii <= hi_i``.
    :raises InputError: for gains that are not finite.
    """
    G = float_array('gains', G)
    if not math.isfinite(float(np.max(np.abs(G), initial=0.0))):  # (a sum may overflow)
        raise InputError('gains', f'must be finite, got {G.tolist()}')
    if G.ndim == 1:
        return np.clip(G, lo, hi)
    G = 0.5 * G + 0.5 * G.T  # (G + G^T) / 2 overflows for entries beyond 9e307
    diag = np.diag(G)
    with np.errstate(divide='ignore', invalid='ignore'):
        s = np.where(diag > hi, np.sqrt(hi / np.where(diag > 0.0, diag, 1.0)), 1.0)
    G = G * np.outer(s, s)
    return G + np.diag(np.maximum(lo - np.diag(G), 0.0))


def rate_limit(current: FloatArray, target: FloatArray, rate: FloatArray, dt: float
               ) -> FloatArray:
    """
    Move current towards target by at most ``rate * dt`` per element (matrices: on a line).

    :param current: shape (n,) or (n, n).
    :param target: same shape.
    :param rate: per-joint rate, shape (n,), per second (inf = no limit).
    :param dt: time step, s (<= 0 holds).
    :return: the next gains; not finite where the difference to the target overflows (a
        step between entries near the largest double), without numpy's warning.
    """
    current = np.asarray(current, dtype=float)
    with np.errstate(over='ignore', invalid='ignore'):
        delta = np.asarray(target, dtype=float) - current
        if dt <= 0.0:
            return current.copy()
        if current.ndim == 1:
            step = rate * dt
            return current + np.clip(delta, -step, step)
        step = np.minimum.outer(rate, rate) * dt
        big = np.abs(delta) > step
        s = float(np.min(step[big] / np.abs(delta[big]))) if np.any(big) else 1.0
        return current + min(s, 1.0) * delta


@dataclass(frozen=True)
class SafeGains:
    """
    What a :class:`GainRamp` lets out.

    :ivar stiffness: shape (n,) or (n, n), N*m/rad.
    :ivar damping: same shape as the stiffness, N*m*s/rad.
    :ivar bounded: True when the target was changed by the bounds.
    :ivar ramping: True while the output has not reached the (bounded) target.
    :ivar notes: sentences for the diagnostics.
    """

    stiffness: FloatArray
    damping: FloatArray
    bounded: bool
    ramping: bool
    notes: tuple[str, ...] = ()


def _time(now, *, finite: bool = True) -> float:
    """Return now as a float, or raise InputError naming it when it is not a (finite) number."""
    try:
        t = float(now)
    except (TypeError, ValueError):
        raise InputError('now', f'must be a time in s, got {now!r}') from None
    if finite and not math.isfinite(t):
        raise InputError('now', f'must be a finite time in s, got {t}')
    return t


class GainRamp:
    """
    Bounds, rate limit and activation ramp of one finger's gains.

    Example::

        ramp = GainRamp(GainBounds.create(4, stiffness_max=10.0, stiffness_rate_max=20.0))
        ramp.activate(k_in_force, d_in_force, now=0.0)   # first output = the gains in force
        out = ramp.step(k_planned, d_planned, now=0.01)  # within 0.2 N*m/rad of them
    """

    def __init__(self, bounds: GainBounds, *, tolerance: float = 1e-12,
                 max_dt: float = math.inf) -> None:
        """
        Create an inactive ramp.

        :param bounds: the finger's bounds and rates.
        :param tolerance: relative difference below which the target counts as reached.
        :param max_dt: the longest time a step moves for, s: the period of the timer that
            steps a moving ramp. A step after a pause (a ramp at rest is not stepped) then
            starts a ramp instead of moving by rate x the pause at once.
        """
        self._bounds = bounds
        self._tolerance = float(tolerance)
        self._max_dt = float(max_dt)
        self._k: FloatArray | None = None
        self._d: FloatArray | None = None
        self._t = 0.0

    @property
    def bounds(self) -> GainBounds:
        """Return the bounds."""
        return self._bounds

    def set_bounds(self, bounds: GainBounds) -> None:
        """
        Take new bounds (limits changed at run time); a stiffness above the new maximum drops.

        The gains let out hold the new ``stiffness_max`` from the next step on, at once, not
        by the rate limit (as the planner's own setpoints do); the other bounds apply to the
        targets from then on.

        :raises ShapeError: for bounds of another joint count.
        """
        if bounds.size != self._bounds.size:
            raise ShapeError('bounds', f'{self._bounds.size} joints', f'{bounds.size}')
        self._bounds = bounds
        if self._k is not None:
            self._k = clamp_gains(self._k, np.full(bounds.size, -np.inf), bounds.stiffness_max)

    @property
    def active(self) -> bool:
        """Return True after :meth:`activate`."""
        return self._k is not None

    @property
    def current(self) -> tuple[FloatArray, FloatArray] | None:
        """Return the gains last let out (stiffness, damping), or None when inactive."""
        if self._k is None:
            return None
        return self._k.copy(), self._d.copy()

    def _check(self, what: str, G: FloatArray) -> FloatArray:
        G = float_array(what, G)
        n = self._bounds.size
        if G.shape not in ((n,), (n, n)):
            raise ShapeError(what, f'({n},) or ({n}, {n})', str(G.shape))
        return G

    def activate(self, stiffness_in_force: FloatArray, damping_in_force: FloatArray,
                 now: float) -> SafeGains:
        """
        Start from the gains in force; they are the first output, unchanged.

        :param stiffness_in_force: shape (n,) or (n, n), N*m/rad.
        :param damping_in_force: same shape, N*m*s/rad.
        :param now: time, s, finite.
        :return: the gains in force.
        :raises InputError: for non-finite gains in force or time, or shapes that differ.
        """
        now = _time(now)
        k = self._check('stiffness_in_force', stiffness_in_force)
        d = self._check('damping_in_force', damping_in_force)
        if k.shape != d.shape:
            raise ShapeError('damping_in_force', str(k.shape), str(d.shape))
        if not (np.all(np.isfinite(k)) and np.all(np.isfinite(d))):
            raise InputError('gains in force', 'are not finite')
        self._k, self._d, self._t = k.copy(), d.copy(), now
        return SafeGains(k.copy(), d.copy(), False, False, ('activated from the gains in force',))

    def deactivate(self) -> None:
        """Forget the gains in force; the next use must :meth:`activate` again."""
        self._k = self._d = None

    def step(self, stiffness_target: FloatArray, damping_target: FloatArray, now: float
             ) -> SafeGains:
        """
        Return the next gains on the way to the target (bounded, rate limited).

        :param stiffness_target: shape of the gains in force, N*m/rad.
        :param damping_target: same shape, N*m*s/rad.
        :param now: time, s; a time before the last step holds the gains for that step, and
            the ramp counts from it on. A NaN or infinite time holds the gains too, as a
            clock that goes back does, but the ramp keeps counting from its last finite time
            (counting from NaN or inf would hold the gains for good).
        :return: the gains to send.
        :raises InputError: when not active, or for a ``now`` that is not a number.
        """
        if self._k is None:
            raise InputError('gain ramp', 'not active: activate() it with the gains in force')
        now = _time(now, finite=False)
        b = self._bounds
        kt = self._check('stiffness_target', stiffness_target)
        dt_ = self._check('damping_target', damping_target)
        notes: list[str] = []
        if kt.shape != self._k.shape or dt_.shape != self._d.shape:
            raise ShapeError('gain target', str(self._k.shape), f'{kt.shape} and {dt_.shape}')
        if not math.isfinite(now):
            return SafeGains(self._k.copy(), self._d.copy(), False, True,
                             (f'time is not finite ({now}): holding the gains for this step',))
        if not (np.all(np.isfinite(kt)) and np.all(np.isfinite(dt_))):
            self._t = max(self._t, float(now))
            return SafeGains(self._k.copy(), self._d.copy(), False, True,
                             ('target is not finite: holding the gains',))
        kb = clamp_gains(kt, b.stiffness_min, b.stiffness_max)
        db = clamp_gains(dt_, b.damping_min, b.damping_max)
        bounded = not (np.allclose(kb, kt, rtol=1e-12, atol=0.0)
                       and np.allclose(db, dt_, rtol=1e-12, atol=0.0))
        if bounded:
            notes.append('target gains bounded to the per-joint limits')
        dt = now - self._t
        if dt < 0.0:
            # a sim-time reset: hold for this step and count from here (counting from the
            # latest time would hold the gains until the clock is back there)
            notes.append('time went backwards: holding the gains for this step')
            self._t = now
            dt = 0.0
        else:
            self._t = now
            dt = min(dt, self._max_dt)
        k = rate_limit(self._k, kb, b.stiffness_rate_max, dt)
        d = rate_limit(self._d, db, b.damping_rate_max, dt)
        if not (math.isfinite(float(np.max(np.abs(k), initial=0.0)))
                and math.isfinite(float(np.max(np.abs(d), initial=0.0)))):
            # (a step between entries near the largest double overflows): not let out
            return SafeGains(self._k.copy(), self._d.copy(), bounded, True,
                             tuple(notes) + ('the step overflows: holding the gains',))
        self._k, self._d = k, d
        ramping = not (self._reached(self._k, kb) and self._reached(self._d, db))
        if ramping:
            notes.append('ramping towards the target gains')
        return SafeGains(self._k.copy(), self._d.copy(), bounded, ramping, tuple(notes))

    def _reached(self, G: FloatArray, T: FloatArray) -> bool:
        scale = max(float(np.max(np.abs(T), initial=0.0)), 1e-300)
        with np.errstate(over='ignore'):  # G - T of entries near the largest double: inf
            return float(np.max(np.abs(G - T), initial=0.0)) <= self._tolerance * scale


__all__ = ['clamp_gains', 'GainBounds', 'GainRamp', 'rate_limit', 'SafeGains']
