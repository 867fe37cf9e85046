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
The fast paths of the batched damping against the paths they replace, bit for bit.

``_guard_uncertified`` (the guard of the matrices the certificate leaves uncertain) against
``DampingOutputs._guard_batch``, and ``_geometries`` against its previous code (kept here
verbatim as ``_previous_geometries``): the same published bits, the same errors, for good and
bad inputs. A fast path that diverged by roundoff would flip guard decisions (a clip of the
roundoff below zero) that the goldens do not see.
"""

import math
from pathlib import Path
from typing import Sequence

import compliance_planner.damping_outputs as do
from compliance_planner.damping_outputs import (
    _Geometry, _geometry, _symmetric_parts, DampingOutputs, DampingSettings,
)
from compliance_planner.node_logic import FingerOutput
from compliance_planner.spatial import FloatArray
import numpy as np
import pytest
from test_damping_batch import _Hand, _psd, _spd  # a hand stand-in, random (P)SD matrices

ROOT = Path(__file__).resolve().parent.parent
ALLEGRO = ROOT / 'config' / 'allegro_right.yaml'
_sum = np.add.reduce


def _previous_geometries(items: Sequence[tuple[FloatArray, FloatArray, FloatArray]],
                         singular_value_min: float) -> list[_Geometry | None]:
    """
    Return damping_outputs._geometries as it was before its fast paths (verbatim).

    The previous docstring: return :func:`_geometry` of several fingers of one joint count,
    stacked where it can.

    The same terms by the same reductions on stacks (one eigvalsh, Cholesky, inverse and SVD
    for all fingers; their results agree with the one-finger calls to roundoff). A finger
    with a lost fingertip direction, or any stack a check rejects, is passed to
    :func:`_geometry`, which decides and gives the same result as before.

    :param items: (J (3, n), M (n, n), armature (n,)) per finger, the same n.
    :param singular_value_min: ``damping.singular_value_min``, m/rad.
    """
    def each(idx):
        return [_geometry(*items[i], singular_value_min) for i in idx]

    F = len(items)
    n = items[0][1].shape[0] if items and items[0][1].ndim == 2 else 0
    if F < 2 or n == 0 or any(J.shape != (3, n) or M.shape != (n, n) or arm.shape != (n,)
                              for J, M, arm in items):
        return each(range(F))
    J = np.array([it[0] for it in items], dtype=float)
    M_a = np.array([it[1] for it in items], dtype=float)
    diag = np.arange(n)
    M_a[:, diag, diag] += np.array([it[2] for it in items], dtype=float)
    if not (math.isfinite(float(_sum(np.abs(J), axis=None)))
            and math.isfinite(float(_sum(np.abs(M_a), axis=None)))):
        return each(range(F))
    M_a, accepted = _symmetric_parts(M_a)
    w_M = np.linalg.eigvalsh(M_a) if accepted.all() else None
    if w_M is None or not float(w_M[:, 0].min()) > 0.0:
        return each(range(F))
    try:
        L = np.linalg.cholesky(M_a)
    except np.linalg.LinAlgError:
        return each(range(F))
    Linv = np.linalg.inv(L)
    U, sv, _ = np.linalg.svd(J, full_matrices=True)
    s_full = np.zeros((F, 3))
    s_full[:, :sv.shape[1]] = sv
    full = (s_full >= singular_value_min).all(axis=1)  # r = 3: the stacked fingertip terms
    out: list[_Geometry | None] = [None] * F
    rows = np.flatnonzero(full)
    if rows.size:
        JU = U[rows].transpose(0, 2, 1) @ J[rows]  # U_r^T J, (b, 3, n)
        try:
            C = JU @ np.linalg.solve(M_a[rows], JU.transpose(0, 2, 1))
            Lam = np.linalg.inv(0.5 * (C + C.transpose(0, 2, 1)))
            Lam, ok = _symmetric_parts(0.5 * (Lam + Lam.transpose(0, 2, 1)))
            w_Lam = np.linalg.eigvalsh(np.where(ok[:, None, None], Lam, np.eye(3)))
            ok &= w_Lam[:, 0] > 0.0
            L_r = np.linalg.cholesky(np.where(ok[:, None, None], Lam, np.eye(3)))
            L_r_inv = np.linalg.inv(L_r)
        except np.linalg.LinAlgError:
            return each(range(F))
        m = max(n, 3)
        G, B = np.zeros((rows.size, 2, m, m)), np.zeros((rows.size, 2, m, m))
        B[:, 0, :n, :n], G[:, 0, :n, :n] = L[rows], Linv[rows]
        G[:, 1, :3, :3] = L_r_inv @ U[rows].transpose(0, 2, 1)
        B[:, 1, :3, :3] = U[rows] @ L_r
        # cond(B B^T): B B^T is M_a for the joints and U_r Lambda_r U_r^T (U_r orthogonal)
        # at the fingertip, so the eigenvalues above give it without another SVD
        w_J, w_T = w_M[rows], w_Lam
        finite = (np.isfinite(L[rows]).all(axis=(1, 2)) & np.isfinite(Linv[rows]).all(axis=(1, 2))
                  & np.isfinite(L_r).all(axis=(1, 2)) & np.isfinite(L_r_inv).all(axis=(1, 2)))
        for k, i in enumerate(rows):
            if not (ok[k] and finite[k]):
                continue  # decided by _geometry below
            cond = np.array([w_J[k, -1] / w_J[k, 0], w_T[k, -1] / w_T[k, 0]])
            out[i] = _Geometry(M_a[i].copy(), U[i].copy(), Lam[k].copy(), G[k], B[k], cond)
    rest = [i for i in range(F) if out[i] is None]
    for i, g in zip(rest, each(rest)):
        out[i] = g
    return out


def _same(a, b) -> bool:
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def _assert_same_geometries(got, want):
    assert [g is None for g in got] == [w is None for w in want]
    for g, w in zip(got, want):
        if g is not None:
            for field in ('M', 'U_r', 'Lam', 'G', 'B', 'cond'):
                assert _same(np.asarray(getattr(g, field)), np.asarray(getattr(w, field))), field


def _lost_direction(J):
    U, s, Vt = np.linalg.svd(J)
    s[-1] = 1e-6
    return (U[:, :s.size] * s) @ Vt[:s.size]


@pytest.mark.parametrize('n', [2, 3, 4, 5])
def test_geometries_equal_the_previous_code_bit_for_bit(n):
    """Good and bad inputs: symmetric or not, -0.0, lost directions, huge, NaN, not PD."""
    rng = np.random.default_rng(10 + n)
    svmin = 1e-3
    for trial in range(40):
        items = []
        for k in range(4):
            J = rng.normal(size=(3, n)) * 0.05
            M = _spd(rng, n, 1e-4)
            M = np.triu(M) + np.triu(M, 1).T  # bitwise symmetric, as HandModel's
            arm = np.full(n, 1e-5 * k)
            kind = int(rng.integers(0, 13)) if k == trial % 4 else 0
            if kind == 1:  # symmetric to roundoff only: _symmetric_parts decides
                M[0, -1] *= 1.0 + 1e-12
            elif kind == 2:  # -0.0 against 0.0: equal values, not the same bits
                M[0, -1], M[-1, 0] = -0.0, 0.0
            elif kind == 3:
                J = _lost_direction(J)  # a row left out of the fingertip stack
            elif kind == 4:
                M = M * 1e305  # huge: the sum of magnitudes overflows
            elif kind == 5:
                M = -M  # not positive definite
            elif kind == 6:
                J = J.copy()
                J[0, 0] = np.nan
            elif kind == 7:
                M = M.copy()
                M[0, -1] = 10.0 * np.abs(M).max()  # rejected as asymmetric
            elif kind == 8:
                J = J * 1e-170  # Lambda_r overflows
            elif kind == 9:
                M = M * 1e-300  # tiny (subnormal products)
            elif kind == 10:
                J = J * 1e150  # C overflows, Lambda_r underflows
            elif kind == 11:
                M = np.diag(np.diag(M)) * np.r_[1.0, np.zeros(n - 1)]  # singular
            elif kind == 12:  # Lambda_r near or beyond the largest float
                J, M = J * 1e-4, M * 1e300
            items.append((J, M, arm))
        with np.errstate(all='ignore'):
            want = _previous_geometries(items, svmin)
            got = do._geometries(items, svmin)
        _assert_same_geometries(got, want)


def test_exact_symmetric_parts_is_the_symmetric_part():
    """Where it says True, _symmetric_parts returns K itself (bits) and accepts every matrix."""
    rng = np.random.default_rng(3)
    for scale in (1.0, 1e-310, 1e300, 8e307):
        K = rng.uniform(-1.0, 1.0, size=(5, 4, 4)) * scale
        K = np.triu(K) + np.triu(K, 1).transpose(0, 2, 1)
        K[0, 0, 1] = K[0, 1, 0] = -0.0
        with np.errstate(over='ignore'):
            abs_sum = float(_sum(np.abs(K), axis=None))
            S, accepted = _symmetric_parts(K)
        exact = do._exact_symmetric_parts(K, abs_sum)
        assert exact == (abs_sum <= np.finfo(float).max / 2.0)
        if exact:
            assert _same(S, K) and accepted.all()
    K[1, 0, 1] = np.nextafter(K[1, 1, 0], np.inf)
    assert not do._exact_symmetric_parts(K, 1.0)


def _settings(fingers, *, floor=0.0, d_max=None, singular_value_min=0.0):
    return DampingSettings(
        zeta=0.8, method='modal', zero_mode_damping=floor,
        armature={f: np.zeros(n) for f, n in fingers.items()},
        joint_damping_max={f: (d_max or {}).get(f) for f in fingers},
        singular_value_min=singular_value_min)


def _output(finger, K_f, K, position=None):
    n = K.shape[0]
    return FingerOutput(finger, tuple(f'{finger}_{i}' for i in range(n)), True, K_f, K,
                        np.maximum(np.diag(K), 0.0).copy(), position)


class _Both:
    """The same steps through the fast guard and through _guard_batch alone."""

    def __init__(self, monkeypatch, hand, settings):
        self.fast = DampingOutputs(hand, settings)
        self.checked = DampingOutputs(hand, settings)
        self.taken = 0
        real = do._guard_uncertified

        def counted(*args):
            out = real(*args)
            self.taken += out is not None
            return out

        monkeypatch.setattr(do, '_guard_uncertified', counted)
        self._monkeypatch = monkeypatch

    def step(self, outs):
        fast = self.fast.compute_step(outs)
        with self._monkeypatch.context() as m:
            m.setattr(do, '_guard_uncertified', lambda *args: None)
            checked = self.checked.compute_step(outs)
        assert self.fast.errors() == self.checked.errors()
        assert self.fast.computed == self.checked.computed
        assert list(fast) == list(checked)
        for f in fast:
            a, b = fast[f], checked[f]
            assert (a is None) == (b is None)
            if a is not None:
                for x, y in ((a.joint_damping, b.joint_damping),
                             (a.joint_damping_diagonal, b.joint_damping_diagonal),
                             (a.fingertip_damping, b.fingertip_damping)):
                    assert _same(x, y), f
        return fast


@pytest.fixture(scope='module')
def allegro():
    pytest.importorskip('pinocchio')
    from compliance_planner.finger_kinematics import load_hand
    return load_hand(ALLEGRO)


@pytest.mark.parametrize('floor', [0.0, 2.5])
def test_guard_fast_path_equals_guard_batch_bit_for_bit(rng, allegro, monkeypatch, floor):
    """Ranks 0 to full (zero modes, zero matrices, roundoff clips), limits with -0.0."""
    hand = allegro
    fingers = {f: len(hand.finger(f).joints) for f in hand.finger_names}
    for trial in range(6):
        hand.update(hand.configuration({j: float(rng.uniform(0.0, 1.0))
                                        for f in hand.config.fingers for j in f.joints}))
        d_max = ({f: np.r_[0.05, -0.0, np.full(n - 2, 1e3)] for f, n in fingers.items()}
                 if trial % 3 == 0 else None)
        both = _Both(monkeypatch, hand, _settings(fingers, floor=floor, d_max=d_max,
                                                  singular_value_min=1e-9))
        for _ in range(6):
            outs = []
            for f, n in fingers.items():
                rank = int(rng.integers(0, n + 1))
                outs.append(_output(f, _psd(rng, 3, int(rng.integers(0, 4)), 300.0),
                                    _psd(rng, n, rank, 3.0)))
            both.step(outs)
        # with a floor, zero modes get it: certified, the fast guard is not needed
        assert (both.taken > 0) == (floor == 0.0)


@pytest.mark.parametrize('bad', ['not_psd', 'nan', 'huge', 'abs_sum_overflow', 'nan_modal',
                                 'zero'])
def test_guard_fast_path_falls_back_for_what_the_guard_decides(rng, monkeypatch, bad):
    """A matrix the guard withholds or that is too large: _guard_batch's decision and reason."""
    fingers = {f: (rng.normal(scale=0.05, size=(3, 4)), _spd(rng, 4, 1e-4))
               for f in ('index', 'middle', 'ring')}
    hand = _Hand(fingers)
    both = _Both(monkeypatch, hand, _settings(dict.fromkeys(fingers, 4)))
    kernel = do._modal_kernel_batch

    def broken(*args):
        D, modal = kernel(*args)
        D, modal = D.copy(), modal.copy()
        if bad == 'not_psd':
            D[2] -= 10.0 * np.linalg.norm(D[2]) * np.eye(D.shape[1])
            modal[2, 0] = -1.0
        elif bad == 'nan':
            D[3, 0, 0] = np.nan
        elif bad == 'huge':  # beyond _FLOAT_MAX / 4, the sum of D finite
            D[2, 0, 0], D[2, 1, 1] = 1.5e308, -1.5e308
        elif bad == 'abs_sum_overflow':  # each entry below _FLOAT_MAX / 4, their sum of
            # magnitudes beyond the float range, their sum finite (v v^T, v = (1, -1, 1, -1))
            v = np.array([1.0, -1.0, 1.0, -1.0])
            D[2] = 4e307 * np.outer(v, v)
            assert math.isfinite(float(np.sum(D))) and not math.isfinite(np.abs(D[2]).sum())
        elif bad == 'nan_modal':  # (cannot be with a finite D: forced)
            modal[3, 0] = np.nan
        else:
            D[2] = 0.0
        return D, modal

    step = [_output(f, _psd(rng, 3, 2, 100.0), _psd(rng, 4, 3)) for f in fingers]
    both.step(step)  # the last safe dampings
    taken = both.taken
    monkeypatch.setattr(do, '_modal_kernel_batch', broken)
    with np.errstate(all='ignore'):
        both.step([_output(f, _psd(rng, 3, 2, 100.0), _psd(rng, 4, 3)) for f in fingers])
    # a zero matrix is the fast path's (guard_gain's zeros); the others are _guard_batch's
    assert both.taken == taken + (bad == 'zero')
    if bad == 'not_psd':
        assert 'fingers/middle/joint_damping: not positive semi-definite' in (
            both.fast.errors()['middle'])
    if bad == 'abs_sum_overflow':  # guard_gain's reason, as before the fast path
        assert 'fingers/middle/joint_damping: non-finite value' in both.fast.errors()['middle']
