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

"""The batched damping of a step (DampingOutputs.compute_step) against the checked functions."""

from pathlib import Path

from compliance_planner import damping as dm
from compliance_planner.damping_outputs import DampingOutputs, DampingSettings
from compliance_planner.node_logic import FingerOutput
import numpy as np
from numpy.testing import assert_allclose
import pytest
import scipy.linalg

ROOT = Path(__file__).resolve().parent.parent
ALLEGRO = ROOT / 'config' / 'allegro_right.yaml'
RTOL = 1e-10  # relative to the matrix norm


def _spd(rng, n, scale=1.0):
    A = rng.normal(size=(n, n))
    return scale * (A @ A.T + n * np.eye(n))


def _psd(rng, n, rank, scale=1.0):
    A = rng.normal(size=(n, rank))
    K = scale * (A @ A.T)
    return 0.5 * (K + K.T)


class _Hand:
    """A hand model stand-in: per finger a fixed J (3, n) and M (n, n)."""

    def __init__(self, fingers):
        self.fingers = dict(fingers)  # name -> (J, M)
        self.q = np.zeros(1)

    def joint_inertia(self, finger):
        return self.fingers[finger][1]

    def contact_jacobian(self, finger, point=None):
        return self.fingers[finger][0]


def _settings(fingers, *, zeta=1.0, method='modal', floor=0.0, armature=None, d_max=None,
              singular_value_min=0.0):
    armature = armature or {}
    d_max = d_max or {}
    return DampingSettings(
        zeta=zeta, method=method, zero_mode_damping=floor,
        armature={f: np.asarray(armature.get(f, np.zeros(n)), float) for f, n in fingers.items()},
        joint_damping_max={f: d_max.get(f) for f in fingers},
        singular_value_min=singular_value_min)


def _output(finger, K_f, K, position=None):
    n = K.shape[0]
    return FingerOutput(finger, tuple(f'{finger}_{i}' for i in range(n)), True, K_f, K,
                        np.maximum(np.diag(K), 0.0).copy(), position)


def _reference(hand, out, s):
    f = out.finger
    J = hand.contact_jacobian(f, out.position)
    return dm.finger_damping(
        finger=f, joints=out.joint_names, J=J, M=hand.joint_inertia(f),
        K_theta=out.joint_stiffness, K_f=out.stiffness,
        joint_stiffness_diagonal=out.joint_stiffness_diagonal, zeta=s.zeta, method=s.method,
        zero_mode_damping=s.zero_mode_damping, armature=s.armature.get(f, 0.0),
        joint_damping_max=s.joint_damping_max.get(f), singular_value_min=s.singular_value_min)


def _close(a, b, scale):
    assert np.linalg.norm(np.asarray(a) - np.asarray(b)) <= RTOL * max(scale, 1e-300), (a, b)


def _assert_matches(hand, out, s, d):
    """Assert that the published damping agrees with finger_damping and passed the guard."""
    ref = _reference(hand, out, s)
    norm_t = float(np.linalg.norm(ref.joint_damping))
    _close(d.joint_damping, ref.joint_damping, norm_t)
    _close(d.joint_damping_diagonal, ref.joint_damping_diagonal, norm_t)
    _close(d.fingertip_damping, ref.fingertip_damping,
           float(np.linalg.norm(ref.fingertip_damping)))
    for D in (d.joint_damping, d.fingertip_damping):  # the guard: finite, symmetric PSD
        assert np.all(np.isfinite(D))
        assert np.array_equal(D, D.T)
        # PSD to roundoff (guard_gain's removal of roundoff eigenvalues below 0 rebuilds D,
        # which eigvalsh may find at -1e-16 of its norm again)
        assert np.linalg.eigvalsh(D)[0] >= -1e-13 * np.linalg.norm(D)
    assert np.all(d.joint_damping_diagonal >= 0.0)
    assert d.joint_names == out.joint_names


# --- the batched kernel ----------------------------------------------------------------------

@pytest.mark.parametrize('floor', [0.0, 3.0])
def test_batched_kernel_is_the_modal_damping(rng, floor):
    n, b = 4, 6
    Ks, Ms, Gs, Bs = [], [], [], []
    for i in range(b):
        K = _psd(rng, n, rank=i % (n + 1), scale=10.0 ** rng.uniform(-2, 3))  # zero modes
        M = _spd(rng, n, 1e-4)
        L, L_inv = dm._cholesky_factors(M)
        Ks.append(K)
        Ms.append(M)
        Gs.append(L_inv)
        Bs.append(L)
    D, modal = dm._modal_kernel_batch(np.array(Ks), np.array(Gs), np.array(Bs), 0.7, floor,
                                      dm.ZERO_MODE_RTOL)
    assert modal.shape == (b, n) and np.all(np.isfinite(modal))
    for i in range(b):
        ref = dm.modal_damping(Ks[i], Ms[i], zeta=0.7, zero_mode_damping=floor)
        assert np.array_equal(D[i], D[i].T)
        _close(D[i], ref.damping, float(np.linalg.norm(ref.damping)))


def test_batched_kernel_with_zero_padding(rng):
    """A 2x2 problem padded to 3x3 (zero rows of K and G, zero columns of B): the same D."""
    K = _psd(rng, 2, 1)  # one zero mode too
    M = _spd(rng, 2, 1e-3)
    L, L_inv = dm._cholesky_factors(M)
    pad = np.zeros((3, 3))
    Kp, Gp, Bp = pad.copy(), pad.copy(), pad.copy()
    Kp[:2, :2], Gp[:2, :2], Bp[:2, :2] = K, L_inv, L
    for floor in (0.0, 2.0):
        D, _ = dm._modal_kernel_batch(Kp[None], Gp[None], Bp[None], 1.0, floor,
                                      dm.ZERO_MODE_RTOL)
        ref = dm.modal_damping(K, M, zero_mode_damping=floor).damping
        _close(D[0, :2, :2], ref, float(np.linalg.norm(ref)))
        assert np.all(D[0, 2] == 0.0) and np.all(D[0, :, 2] == 0.0)


# --- compute_step against the checked functions -------------------------------------------

@pytest.fixture(scope='module')
def allegro():
    pytest.importorskip('pinocchio')
    from compliance_planner.finger_kinematics import load_hand
    return load_hand(ALLEGRO)


def _random_step(rng, hand, fingers, *, rank_deficient=True, points=True):
    outs = []
    for f in fingers:
        n = len(hand.finger(f).joints)
        rank = int(rng.integers(0, n + 1)) if rank_deficient else n
        K = _psd(rng, n, rank, scale=10.0 ** rng.uniform(-1, 1))
        K_f = _psd(rng, 3, int(rng.integers(0, 4)) if rank_deficient else 3,
                   scale=10.0 ** rng.uniform(1, 3))
        position = None if not points or rng.random() < 0.5 else (
            hand.tip_position(f) + rng.normal(scale=0.003, size=3))
        outs.append(_output(f, K_f, K, position))
    return outs


@pytest.mark.parametrize('floor', [0.0, 2.5])
def test_compute_step_matches_the_checked_functions_at_random_postures(rng, allegro, floor):
    hand = allegro
    fingers = {f: len(hand.finger(f).joints) for f in hand.finger_names}
    for trial in range(12):
        q = hand.configuration({j: float(rng.uniform(0.0, 1.0))
                                for f in hand.config.fingers for j in f.joints})
        hand.update(q)
        s = _settings(fingers, zeta=float(rng.uniform(0.3, 1.5)), floor=floor,
                      armature={f: rng.uniform(0.0, 1e-4, size=n) for f, n in fingers.items()}
                      if trial % 2 else None,
                      d_max={f: np.full(n, 0.05) for f, n in fingers.items()} if trial % 3 == 0
                      else None,
                      singular_value_min=hand.config.singular_value_min)
        outs = DampingOutputs(hand, s)
        for _ in range(3):  # new stiffnesses at the same q and contacts (factors reused)
            step = _random_step(rng, hand, fingers)
            result = outs.compute_step(step)
            assert list(result) == [o.finger for o in step] and outs.errors() == {}
            for o in step:
                _assert_matches(hand, o, s, result[o.finger])


def test_compute_step_full_rank_allegro_is_certified_and_matches(rng, allegro):
    """Full-rank stiffnesses (the node's common case): no eigvalsh is needed by the guard."""
    hand = allegro
    hand.update(hand.configuration({j: 0.4 for f in hand.config.fingers for j in f.joints}))
    fingers = {f: len(hand.finger(f).joints) for f in hand.finger_names}
    s = _settings(fingers, singular_value_min=hand.config.singular_value_min)
    outs = DampingOutputs(hand, s)
    outs.compute_step(_random_step(rng, hand, fingers, points=False))  # the factors
    step = _random_step(rng, hand, fingers, rank_deficient=False, points=False)
    calls = []
    real = np.linalg.eigvalsh

    def counting(a, *args, **kwargs):
        calls.append(np.shape(a))
        return real(a, *args, **kwargs)

    np.linalg.eigvalsh = counting
    try:
        result = outs.compute_step(step)
    finally:
        np.linalg.eigvalsh = real
    assert calls == []
    for o in step:
        _assert_matches(hand, o, s, result[o.finger])
        for D in (result[o.finger].joint_damping, result[o.finger].fingertip_damping):
            assert np.linalg.eigvalsh(D)[0] > 0.0  # what the certificate promised


def test_fingers_with_different_joint_counts(rng):
    fingers = {}
    for name, n in (('two', 2), ('three', 3), ('four_a', 4), ('five', 5), ('four_b', 4)):
        fingers[name] = (rng.normal(scale=0.05, size=(3, n)), _spd(rng, n, 1e-4))
    hand = _Hand(fingers)
    counts = {f: v[1].shape[0] for f, v in fingers.items()}
    s = _settings(counts, zeta=0.8, floor=1.5, d_max={'four_b': np.full(4, 1e-3)},
                  singular_value_min=1e-6)  # 'two' controls 2 directions only
    outs = DampingOutputs(hand, s)
    for rank_f in (3, 1, 0):
        step = [_output(f, _psd(rng, 3, rank_f, 200.0), _psd(rng, n, max(n - 1, 1)))
                for f, n in counts.items()]
        result = outs.compute_step(step)
        assert outs.errors() == {}
        for o in step:
            _assert_matches(hand, o, s, result[o.finger])
    assert np.all(result['four_b'].joint_damping_diagonal <= 1e-3)


def test_lost_directions_get_no_fingertip_damping(rng):
    """A singular finger (r < 3): D_f stays on the controlled directions, as the checked one."""
    J = np.outer([1.0, 0.0, 0.0], [0.05, 0.04, 0.02, 0.01]) + np.outer(
        [0.0, 1.0, 0.0], [0.0, 0.03, 0.02, 0.01])  # rank 2
    hand = _Hand({'index': (J, _spd(rng, 4, 1e-4)), 'middle': (J.copy(), _spd(rng, 4, 1e-4))})
    s = _settings({'index': 4, 'middle': 4}, singular_value_min=1e-3)
    outs = DampingOutputs(hand, s)
    step = [_output(f, _spd(rng, 3, 100.0), _spd(rng, 4)) for f in ('index', 'middle')]
    result = outs.compute_step(step)
    for o in step:
        _assert_matches(hand, o, s, result[o.finger])
        assert abs(result[o.finger].fingertip_damping[2] @ [0.0, 0.0, 1.0]) < 1e-12


def test_one_finger_compute_equals_the_checked_functions(rng):
    """compute() of a lone finger (no stack to share) against finger_damping itself."""
    J = rng.normal(scale=0.05, size=(3, 4))
    M = _spd(rng, 4, 1e-4)
    s = _settings({'index': 4})
    o = _output('index', _spd(rng, 3, 100.0), _spd(rng, 4))
    a = DampingOutputs(_Hand({'index': (J, M)}), s).compute(o)
    ref = dm.finger_damping(
        finger='index', joints=tuple(o.joint_names), J=J, M=M, K_theta=o.joint_stiffness,
        K_f=o.stiffness, joint_stiffness_diagonal=o.joint_stiffness_diagonal, zeta=s.zeta,
        method=s.method, zero_mode_damping=s.zero_mode_damping,
        singular_value_min=s.singular_value_min)
    for got, want in ((a.joint_damping, ref.joint_damping),
                      (a.joint_damping_diagonal, ref.joint_damping_diagonal),
                      (a.fingertip_damping, ref.fingertip_damping)):
        assert_allclose(got, want, rtol=0, atol=RTOL * max(np.abs(want).max(), 1e-300))


def test_only_changed_fingers_are_recomputed(rng):
    fingers = {f: (rng.normal(scale=0.05, size=(3, 4)), _spd(rng, 4, 1e-4))
               for f in ('index', 'middle', 'ring')}
    hand = _Hand(fingers)
    outs = DampingOutputs(hand, _settings(dict.fromkeys(fingers, 4)))
    step = [_output(f, _spd(rng, 3, 100.0), _spd(rng, 4)) for f in fingers]
    first = outs.compute_step(step)
    assert outs.computed == 3
    again = outs.compute_step(step)
    assert outs.computed == 3 and all(again[f] is first[f] for f in fingers)
    step[1] = _output('middle', 2.0 * step[1].stiffness, 2.0 * step[1].joint_stiffness)
    changed = outs.compute_step(step)
    assert outs.computed == 4
    assert changed['index'] is first['index'] and changed['ring'] is first['ring']
    assert_allclose(changed['middle'].joint_damping, np.sqrt(2.0) * first['middle'].joint_damping,
                    rtol=1e-9)
    hand.q = np.ones(1)  # new joint states: every finger again
    outs.compute_step(step)
    assert outs.computed == 7


# --- the guard and the fallback ---------------------------------------------------------------

@pytest.mark.parametrize('bad', ['nan', 'inf', 'asymmetric', 'shape'])
def test_bad_stiffness_keeps_the_last_safe_damping_others_unaffected(rng, bad):
    fingers = {f: (rng.normal(scale=0.05, size=(3, 4)), _spd(rng, 4, 1e-4))
               for f in ('index', 'middle', 'ring', 'thumb')}
    hand = _Hand(fingers)
    s = _settings(dict.fromkeys(fingers, 4))
    outs = DampingOutputs(hand, s)
    good = outs.compute_step([_output(f, _spd(rng, 3, 100.0), _spd(rng, 4)) for f in fingers])
    step = [_output(f, _spd(rng, 3, 100.0), _spd(rng, 4)) for f in fingers]
    K = step[1].joint_stiffness.copy()
    if bad == 'nan':
        K[0, 1] = K[1, 0] = np.nan
    elif bad == 'inf':
        K[2, 2] = np.inf
    elif bad == 'asymmetric':
        K[0, 3] += 1.0
    else:
        K = K[:3, :3]
    step[1] = _output('middle', step[1].stiffness, K)
    result = outs.compute_step(step)
    assert result['middle'] is good['middle']  # the last safe damping
    assert set(outs.errors()) == {'middle'}
    assert outs.errors()['middle'].startswith(
        'damping withheld, last safe damping kept: damping synthesis failed')
    for o in step:
        if o.finger != 'middle':
            _assert_matches(hand, o, s, result[o.finger])
    # a good stiffness again: published, the error cleared
    step[1] = _output('middle', _spd(rng, 3, 100.0), _spd(rng, 4))
    result = outs.compute_step(step)
    assert outs.errors() == {}
    _assert_matches(hand, step[1], s, result['middle'])


def test_nan_fingertip_stiffness_and_nan_inertia(rng):
    fingers = {f: (rng.normal(scale=0.05, size=(3, 4)), _spd(rng, 4, 1e-4))
               for f in ('index', 'middle')}
    hand = _Hand(fingers)
    outs = DampingOutputs(hand, _settings(dict.fromkeys(fingers, 4)))
    K_f = _spd(rng, 3, 100.0)
    K_f[1, 1] = np.nan
    result = outs.compute_step([_output('index', K_f, _spd(rng, 4)),
                                _output('middle', _spd(rng, 3, 100.0), _spd(rng, 4))])
    assert result['index'] is None and result['middle'] is not None  # no safe damping yet
    assert set(outs.errors()) == {'index'}
    M = fingers['middle'][1].copy()
    M[0, 0] = np.nan
    hand.fingers['middle'] = (fingers['middle'][0], M)
    hand.q = np.ones(1)
    kept = result['middle']
    result = outs.compute_step([_output('index', _spd(rng, 3, 100.0), _spd(rng, 4)),
                                _output('middle', _spd(rng, 3, 100.0), _spd(rng, 4))])
    assert result['middle'] is kept and set(outs.errors()) == {'middle'}
    assert result['index'] is not None


def test_guard_withholds_a_damping_that_is_not_psd(rng, monkeypatch):
    """A kernel result that is not PSD (here: forced) is never published."""
    import compliance_planner.damping_outputs as do
    fingers = {f: (rng.normal(scale=0.05, size=(3, 4)), _spd(rng, 4, 1e-4))
               for f in ('index', 'middle')}
    hand = _Hand(fingers)
    outs = DampingOutputs(hand, _settings(dict.fromkeys(fingers, 4)))
    good = outs.compute_step([_output(f, _spd(rng, 3, 100.0), _spd(rng, 4)) for f in fingers])
    real = do._modal_kernel_batch

    def broken(*args):
        D, modal = real(*args)
        D = D.copy()
        D[2] -= 10.0 * np.linalg.norm(D[2]) * np.eye(D.shape[1])  # middle's D_theta < 0
        modal = modal.copy()
        modal[2, 0] = -1.0  # no certificate either
        return D, modal

    monkeypatch.setattr(do, '_modal_kernel_batch', broken)
    result = outs.compute_step([_output(f, _spd(rng, 3, 100.0), _spd(rng, 4)) for f in fingers])
    assert result['middle'] is good['middle']
    assert 'fingers/middle/joint_damping: not positive semi-definite' in outs.errors()['middle']
    assert result['index'] is not good['index'] and 'index' not in outs.errors()


def test_other_method_uses_the_checked_functions(rng):
    fingers = {f: (rng.normal(scale=0.05, size=(3, 4)), _spd(rng, 4, 1e-4))
               for f in ('index', 'middle')}
    hand = _Hand(fingers)
    s = _settings(dict.fromkeys(fingers, 4), method='unit_mass')
    outs = DampingOutputs(hand, s)
    step = [_output(f, _spd(rng, 3, 100.0), _spd(rng, 4)) for f in fingers]
    result = outs.compute_step(step)
    for o in step:
        ref = _reference(hand, o, s)
        assert_allclose(result[o.finger].joint_damping, ref.joint_damping, rtol=1e-12)
        assert_allclose(result[o.finger].fingertip_damping, ref.fingertip_damping, rtol=1e-12)


@pytest.mark.parametrize('n', [2, 3, 4, 5])
def test_stacked_geometries_equal_one_finger_at_a_time(n):
    from compliance_planner.damping_outputs import _geometries, _geometry
    rng = np.random.default_rng(n)
    items = []
    for k in range(5):
        J = rng.normal(size=(3, n)) * 0.05
        if k == 2:  # a lost fingertip direction: not stacked, same answer
            U, s, Vt = np.linalg.svd(J)
            s[-1] = 1e-6
            J = (U[:, :s.size] * s) @ Vt[:s.size]
        M = _spd(rng, n, 1e-4)
        arm = np.full(n, 1e-5 * k)
        items.append((J, M, arm))
    svmin = 1e-3
    stacked = _geometries(items, svmin)
    for (J, M, arm), g in zip(items, stacked):
        one = _geometry(J, M, arm, svmin)
        assert (g is None) == (one is None)
        if g is None:
            continue
        assert g.U_r.shape == one.U_r.shape
        for a, b in ((g.M, one.M), (g.Lam, one.Lam), (g.G, one.G), (g.B, one.B)):
            assert_allclose(a, b, rtol=0, atol=1e-9 * max(np.abs(b).max(), 1e-300))
        assert_allclose(g.cond, one.cond, rtol=1e-8)
        # what the kernel uses: G^T G is the inverse inertia, B B^T the inertia
        assert_allclose(g.B[0] @ g.B[0].T, one.B[0] @ one.B[0].T, rtol=1e-10,
                        atol=1e-10 * np.abs(one.M).max())


def test_stacked_geometries_reject_what_the_checks_reject():
    from compliance_planner.damping_outputs import _geometries, _geometry
    rng = np.random.default_rng(0)
    good = (rng.normal(size=(3, 4)) * 0.05, _spd(rng, 4, 1e-4), np.zeros(4))
    bad_M = (good[0], -_spd(rng, 4, 1e-4), np.zeros(4))  # not positive definite
    nan_J = (np.full((3, 4), np.nan), good[1], np.zeros(4))
    for items in ([good, bad_M, good], [nan_J, good], [good, good]):
        got = _geometries(items, 1e-3)
        want = [_geometry(*it, 1e-3) for it in items]
        assert [g is None for g in got] == [w is None for w in want]


def test_an_exactly_lost_direction_is_not_stacked_and_is_lost_at_threshold_zero():
    """
    gains.singular_value_min = 0 (the schema allows it) with a stretched finger (s = 0).

    The node withheld that finger's damping ('damping synthesis failed: Singular matrix'):
    the fingertip inertia inverted a singular matrix. The rule (controlled_directions): an
    exactly lost direction is lost whatever the threshold, as with a small positive one.
    """
    from compliance_planner.damping_outputs import _geometries, _geometry
    rng = np.random.default_rng(7)
    U, _, Vt = np.linalg.svd(rng.normal(size=(3, 4)), full_matrices=False)
    stretched = U @ np.diag([0.1, 0.0, 0.0]) @ Vt
    items = [(rng.normal(size=(3, 4)) * 0.05, _spd(rng, 4, 1e-4), np.zeros(4)),
             (stretched, _spd(rng, 4, 1e-4), np.zeros(4))]
    for got, want in zip(_geometries(items, 0.0), _geometries(items, 1e-6)):
        assert got is not None and want is not None
        assert got.U_r.shape == want.U_r.shape
        assert_allclose(got.Lam, want.Lam, rtol=1e-12, atol=0.0)
    assert _geometries(items, 0.0)[1].U_r.shape == (3, 1)
    assert _geometry(*items[1], 0.0).U_r.shape == (3, 1)


def test_uncertain_dampings_get_guard_gains_own_decision(rng, allegro, monkeypatch):
    """Zero-damping modes (no certificate): each published D is guard_gain of the kernel's D."""
    import compliance_planner.damping_outputs as do
    from compliance_planner.node_logic import guard_gain
    hand = allegro
    fingers = {f: len(hand.finger(f).joints) for f in hand.finger_names}
    kernel = do._modal_kernel_batch
    raw = []

    def recorded(*args):
        D, modal = kernel(*args)
        raw.append(D.copy())
        return D, modal

    monkeypatch.setattr(do, '_modal_kernel_batch', recorded)
    clipped = zeros = 0
    for trial in range(8):
        hand.update(hand.configuration({j: float(rng.uniform(0.0, 1.0))
                                        for f in hand.config.fingers for j in f.joints}))
        outs = DampingOutputs(hand, _settings(fingers, singular_value_min=1e-9))
        step = _random_step(rng, hand, fingers, points=False)  # ranks 0 to full
        raw.clear()
        result = outs.compute_step(step)
        assert len(raw) == 1  # one batch: every finger has 4 joints
        D = raw[0]
        for k, o in enumerate(step):
            d = result[o.finger]
            for name, published, K in (('joint_damping', d.joint_damping, D[2 * k]),
                                       ('damping', d.fingertip_damping, D[2 * k + 1, :3, :3])):
                expected, reason = guard_gain(name, K)
                assert reason is None
                assert_allclose(published, expected, rtol=0,
                                atol=1e-14 * max(np.abs(expected).max(), 1e-300))
                clipped += bool(np.linalg.eigh(K)[0][0] < 0.0)
                zeros += not np.any(K)
                if not np.any(K):
                    assert published.tobytes() == np.zeros_like(K).tobytes()
    assert clipped > 0 and zeros > 0  # the roundoff clip and the zero case ran


def test_a_cached_damping_cannot_be_changed_by_its_caller(rng, allegro):
    """A damping is cached and handed out again: a caller that scaled it in place changed it."""
    hand = allegro
    hand.update(hand.configuration({j: 0.4 for f in hand.config.fingers for j in f.joints}))
    fingers = {f: len(hand.finger(f).joints) for f in hand.finger_names}
    outs = DampingOutputs(hand, _settings(fingers,
                                          singular_value_min=hand.config.singular_value_min))
    step = _random_step(rng, hand, fingers)
    first = outs.compute_step(step)
    for d in first.values():
        for a in (d.joint_damping, d.joint_damping_diagonal, d.fingertip_damping):
            with pytest.raises(ValueError, match='read-only'):
                a *= -1.0
        for name in ('J', 'M'):  # the cache's own arrays too
            with pytest.raises(ValueError, match='read-only'):
                d.inputs[name] *= -1.0
    again = outs.compute_step(step)  # the cache: the same objects, unchanged
    for f, d in again.items():
        assert d is first[f] and (d.joint_damping_diagonal >= 0.0).all()


# --- mutation audit: settings, caches, fallbacks and the certificate -------------------------

def test_unit_mass_dampings_keep_joint_damping_max(rng):
    """The checked path (another method) clips the diagonal D gains too: clip(diag(D), 0, max)."""
    fingers = {f: (rng.normal(scale=0.05, size=(3, 4)), _spd(rng, 4, 1e-4))
               for f in ('index', 'middle')}
    limit = np.array([1e-3, 1e6, 2e-3, 1e6])
    s = _settings(dict.fromkeys(fingers, 4), method='unit_mass', zeta=0.7,
                  d_max={'index': limit})
    outs = DampingOutputs(_Hand(fingers), s)
    step = [_output(f, _spd(rng, 3, 100.0), _spd(rng, 4)) for f in fingers]
    result = outs.compute_step(step)
    for o, cap in zip(step, (limit, np.full(4, np.inf))):
        D = 2.0 * 0.7 * np.real(scipy.linalg.sqrtm(o.joint_stiffness))  # eq. D3
        assert_allclose(result[o.finger].joint_damping_diagonal,
                        np.clip(np.diag(D), 0.0, cap), rtol=1e-9)
    assert result['index'].joint_damping_diagonal[0] == 1e-3  # the limit binds


def test_the_checked_fallback_adds_the_armature(rng, monkeypatch):
    """An input the batch does not take goes to finger_damping's terms, armature included."""
    import compliance_planner.damping_outputs as do
    J, M = rng.normal(scale=0.05, size=(3, 4)), _spd(rng, 4, 1e-4)
    hand = _Hand({'index': (J, M)})
    s = _settings({'index': 4}, armature={'index': np.full(4, 1e-3)})
    monkeypatch.setattr(do, '_geometry', lambda *args: None)  # the batch takes nothing
    o = _output('index', _spd(rng, 3, 100.0), _spd(rng, 4))
    d = DampingOutputs(hand, s).compute(o)
    # eq. D2 on M + armature, by scipy's generalized eigh
    M_a = M + 1e-3 * np.eye(4)
    w2, V = scipy.linalg.eigh(o.joint_stiffness, M_a)
    D = M_a @ V @ np.diag(2.0 * np.sqrt(w2)) @ V.T @ M_a
    assert_allclose(d.joint_damping, D, rtol=1e-9)


def test_a_new_joint_stiffness_alone_is_recomputed(rng):
    """
    The cache key has K_theta: the same K_f and P gains with K_theta doubled is a new damping.

    K -> 2K at the same M: the same modes, w -> sqrt(2) w, so D -> sqrt(2) D (eq. D2).
    """
    J, M = rng.normal(scale=0.05, size=(3, 4)), _spd(rng, 4, 1e-4)
    outs = DampingOutputs(_Hand({'index': (J, M)}), _settings({'index': 4}))
    o = _output('index', _spd(rng, 3, 100.0), _spd(rng, 4))
    first = outs.compute(o)
    o2 = FingerOutput(o.finger, o.joint_names, o.in_contact, o.stiffness,
                      2.0 * o.joint_stiffness, o.joint_stiffness_diagonal, o.position)
    second = outs.compute(o2)
    assert_allclose(second.joint_damping, np.sqrt(2.0) * first.joint_damping, rtol=1e-9)


def test_a_repeated_bad_stiffness_still_gives_the_last_safe_damping(rng):
    """The same withheld output again (a held plan) is served from the cache: the last safe."""
    fingers = {f: (rng.normal(scale=0.05, size=(3, 4)), _spd(rng, 4, 1e-4))
               for f in ('index', 'middle')}
    outs = DampingOutputs(_Hand(fingers), _settings(dict.fromkeys(fingers, 4)))
    good = outs.compute_step([_output(f, _spd(rng, 3, 100.0), _spd(rng, 4)) for f in fingers])
    K = _spd(rng, 4)
    K[0, 1] = K[1, 0] = np.nan
    step = [_output('index', _spd(rng, 3, 100.0), _spd(rng, 4)),
            _output('middle', _spd(rng, 3, 100.0), K)]
    for _ in range(2):
        result = outs.compute_step(step)
        assert result['middle'] is good['middle'] and set(outs.errors()) == {'middle'}


def test_a_new_singular_value_min_reaches_a_lone_finger(rng):
    """
    configure() with a larger ``singular_value_min``: the finger's lost direction goes.

    J with singular values 0.05, 0.03, 1e-3: at threshold 1e-4 all three directions are
    controlled, at 5e-3 the third is lost and D_f has nothing along it (docs), as
    finger_damping with that threshold.
    """
    U = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    Vt = np.linalg.qr(rng.normal(size=(4, 4)))[0][:3]
    J = U @ np.diag([0.05, 0.03, 1e-3]) @ Vt
    hand = _Hand({'index': (J, _spd(rng, 4, 1e-4))})
    outs = DampingOutputs(hand, _settings({'index': 4}, singular_value_min=1e-4))
    o = _output('index', _spd(rng, 3, 100.0), _spd(rng, 4))
    before = outs.compute(o)
    assert abs(U[:, 2] @ before.fingertip_damping @ U[:, 2]) > 0.0
    s = _settings({'index': 4}, singular_value_min=5e-3)
    outs.configure(s)
    after = outs.compute(o)
    assert_allclose(after.fingertip_damping @ U[:, 2], np.zeros(3),
                    atol=1e-12 * np.abs(after.fingertip_damping).max())
    _assert_matches(hand, o, s, after)


def _certified(K, M, zeta, floor):
    """
    Return whether the documented certificate holds for the joint damping of (K, M).

    The smallest modal damping (2 zeta w, or the floor on a zero mode) at least
    ``_CERTIFICATE_RTOL`` (1e-8) times the largest (the floor included) times cond(M) (the
    joint map's B B^T is M).
    """
    w2 = scipy.linalg.eigh(K, M, eigvals_only=True)
    zero = w2 <= dm.ZERO_MODE_RTOL * np.abs(w2).max()
    modal = np.where(zero, floor, 2.0 * zeta * np.sqrt(np.maximum(w2, 0.0)))
    lo, hi = modal.min(), max(modal.max(), floor)
    w_M = np.linalg.eigvalsh(M)
    return lo > 1e-8 * (w_M[-1] / w_M[0]) * hi


@pytest.mark.parametrize('case', ['ill_conditioned', 'large_floor', 'well_conditioned'])
def test_the_certificate_skips_the_psd_test_only_where_its_bound_holds(rng, monkeypatch, case):
    """
    A joint damping goes out without an eigenvalue test only when the certificate holds.

    M = diag(m) with cond(M) = 2e6 and K = M diag(w^2): w from 1 to 1e3 (ratio 1e-3 < 1e-8
    cond), or a zero mode whose floor 1e3 is above every 2 zeta w (2 < 1e-8 cond 1e3); with a
    well conditioned M the certificate holds and no joint matrix needs the test.
    """
    import compliance_planner.damping_outputs as do
    if case == 'well_conditioned':
        m, w2, floor = np.array([1e-4, 2e-4, 1.5e-4, 1e-4]), np.array([1.0, 4.0, 9.0, 2.0]), 0.0
    else:
        m = np.array([1e-4, 2e-4, 5e-5, 1e-10])
        w2 = np.array([1.0, 1e2, 1e4, 1e6]) if case == 'ill_conditioned' else np.array(
            [0.0, 1.0, 4.0, 25.0])
        floor = 0.0 if case == 'ill_conditioned' else 1e3
    M, K = np.diag(m), np.diag(m * w2)
    expected = _certified(K, M, 1.0, floor)
    assert expected == (case == 'well_conditioned')
    fingers = {f: (rng.normal(scale=0.05, size=(3, 4)), M) for f in ('index', 'middle')}
    outs = DampingOutputs(_Hand(fingers), _settings(dict.fromkeys(fingers, 4), floor=floor))
    real = do.psd_by_eigh
    tested = []

    def counting(S, scale):
        tested.extend(S.shape[0] * [S.shape[1:]])
        return real(S, scale)

    monkeypatch.setattr(do, 'psd_by_eigh', counting)
    step = [_output(f, _spd(rng, 3, 100.0), K) for f in fingers]
    result = outs.compute_step(step)
    assert outs.errors() == {}
    assert tested.count((4, 4)) == (0 if expected else 2)
    for o in step:
        _assert_matches(_Hand(fingers), o, outs.settings, result[o.finger])


@pytest.mark.filterwarnings('ignore::RuntimeWarning')  # the overflow itself
def test_a_damping_that_overflows_is_withheld_not_published(rng):
    """
    K = M = 1e307 I, zeta = 10: every w = 1, D = 2 zeta M = 2e308 overflows to inf.

    The modal dampings (20) are finite and the certificate holds, but the guard lets nothing
    non-finite out: the damping is withheld, the finger in errors(), no damping yet.
    """
    J = np.linalg.qr(rng.normal(size=(4, 4)))[0][:3]  # singular values 1
    M = 1e307 * np.eye(4)
    fingers = {'index': (J, M), 'middle': (J.copy(), M.copy())}
    outs = DampingOutputs(_Hand(fingers), _settings(dict.fromkeys(fingers, 4), zeta=10.0))
    result = outs.compute_step([_output(f, np.eye(3), M.copy()) for f in fingers])
    assert result == {'index': None, 'middle': None}
    assert set(outs.errors()) == {'index', 'middle'}


def test_damping_settings_read_the_per_finger_parameters():
    """damping.<finger>.{armature, joint_damping_max}: the values given, empty = 0 / no limit."""
    from compliance_planner.damping_outputs import damping_settings
    values = {'hand.fingers': ['index', 'thumb'], 'hand.index.joints': ['a', 'b', 'c'],
              'hand.thumb.joints': ['d', 'e'], 'damping.index.armature': [1e-5, 2e-5, 3e-5],
              'damping.index.joint_damping_max': [0.1, 0.2, 0.3],
              'damping.thumb.armature': [], 'damping.thumb.joint_damping_max': [],
              'damping.ratio': 0.7, 'damping.method': 'unit_mass',
              'damping.zero_mode_damping': 2.0, 'gains.singular_value_min': 1e-3}
    s = damping_settings(values)
    assert s.armature['index'].tolist() == [1e-5, 2e-5, 3e-5]
    assert s.armature['thumb'].tolist() == [0.0, 0.0]
    assert s.joint_damping_max['index'].tolist() == [0.1, 0.2, 0.3]
    assert s.joint_damping_max['thumb'] is None
    assert (s.zeta, s.method, s.zero_mode_damping, s.singular_value_min) == (
        0.7, 'unit_mass', 2.0, 1e-3)


def test_a_numerically_singular_inertia_is_warned_about():
    """
    An inertia singular to double precision (cond 2e17 > 1 / eps) is warned about.

    A massless link leaves roundoff, not an exact 0, in the smallest eigenvalue: its sign
    decides nothing.
    """
    hand = _Hand({'index': (np.zeros((3, 3)), np.diag([1e-4, 2e-4, 1e-21])),
                  'thumb': (np.zeros((3, 3)), np.diag([1e-4, 2e-4, 3e-4]))})
    hand.finger_names = ('index', 'thumb')
    warnings = DampingOutputs(hand, _settings({'index': 3, 'thumb': 3})).inertia_warnings()
    assert len(warnings) == 1 and warnings[0].startswith("finger 'index'")
