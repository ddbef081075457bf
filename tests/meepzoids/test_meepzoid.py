"""Meepzoids (seed 11.4, docs/meepzoids.md): Rodrigues' exp, the seed's iteration (eq. 11.20)
and the least-squares solve, against closed forms (rigid rotations, a known compatible map),
scipy's expm, and an independent NumPy transcription of eq. 11.19."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

from vdsl.runtime import meepzoid as mz
from vdsl.runtime.gridmath import fd_alpha

W0 = np.array([0.3, -0.2, 0.5])
T0 = (0.1, -0.05, 0.2)


def _box(n, lo=-1.0, hi=1.0):
    return mz.Box.from_bounds((lo,) * 3, (hi,) * 3, (hi - lo) / n)


def _const(box, w=W0):
    return np.broadcast_to(np.asarray(w, float), box.shape + (3,)).copy()


# ---- Rodrigues --------------------------------------------------------------------------------
ANGLES = [0.0, 1e-300, 1e-12, 1e-8, 1e-4, 0.01, 0.0499999, 0.05, 0.0500001, 0.5, 1.0, 2.0,
          math.pi - 1e-9, math.pi - 1e-6, math.pi, math.pi + 1e-6, 2 * math.pi, 10.0, 100.0]


@pytest.mark.parametrize("impl", [mz.rodrigues, mz.rodrigues_c])
def test_rodrigues_orthogonal_and_exact_for_all_angles(impl):
    rng = np.random.default_rng(7)
    axes = rng.normal(size=(len(ANGLES), 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    w = axes * np.array(ANGLES)[:, None]
    R = impl(w)
    eye = np.broadcast_to(np.eye(3), R.shape)
    assert np.abs(R @ np.swapaxes(R, 1, 2) - eye).max() < 1e-12      # the brief asks 1e-6
    assert np.abs(np.linalg.det(R) - 1.0).max() < 1e-12
    for wi, Ri in zip(w, R):
        assert np.abs(Ri - expm(mz.skew(wi))).max() < 1e-12 * max(1.0, np.linalg.norm(wi))
    # |omega| -> 0: exp(K) = I + K + K^2/2 + O(t^3), with K v = v x omega (eq. 1.46)
    wi = np.array([1e-7, -2e-7, 3e-7])
    K = mz.skew(wi)
    assert np.abs(impl(wi[None])[0] - (np.eye(3) + K + K @ K / 2)).max() < 1e-20
    v = np.array([0.2, 0.7, -0.4])
    assert np.allclose(K @ v, np.cross(v, wi), rtol=0, atol=1e-22)


def test_rotation_columns_and_c_match_numpy():
    w = np.random.default_rng(3).normal(size=(500, 3)) * 2
    R = mz.rodrigues(w)
    assert np.abs(mz.rodrigues_c(w) - R).max() < 1e-14
    for d in range(3):
        assert np.abs(mz.rotation_column(w, d) - R[:, :, d]).max() < 1e-14


# ---- constant omega: the exact answer is the rigid motion -------------------------------------
def test_least_squares_reaches_rigid_rotation():
    box = _box(20)
    X = mz.least_squares(box, _const(box), translate=T0)
    assert np.abs(X - mz.rigid(box, W0, T0)).max() < 1e-12
    # translate fixes the mean of X - x; for the rigid map that is X(centre) = centre + X_t
    assert np.allclose((X - box.positions()).reshape(-1, 3).mean(0), T0, atol=1e-14)


def test_iteration_reaches_rigid_rotation_after_parity_fit():
    box = _box(16)
    r = mz.iterate(box, _const(box), N=1, J=1, iterations=5000, tolerance=1e-12, translate=T0)
    assert r.residuals[-1] < 1e-12
    assert np.abs(r.X - mz.rigid(box, W0, T0)).max() < 1e-8


def test_raw_order1_iteration_leaves_one_constant_per_parity_sublattice():
    """Eq. 11.20 with N = 1 couples x only to x +- 2 e_d: it converges, but each of the 8 parity
    sublattices keeps its own integration constant, so the raw result is not the rotation."""
    box = _box(16)
    r = mz.iterate(box, _const(box), N=1, J=1, iterations=5000, tolerance=1e-12, parity=False)
    e = r.X - mz.rigid(box, W0)
    assert np.abs(e).max() > 0.1 * box.h[0]          # visibly off
    for a in (0, 1):
        for b in (0, 1):
            for c in (0, 1):
                s = e[a::2, b::2, c::2]
                assert np.abs(s - s.reshape(-1, 3).mean(0)).max() < 1e-8


def _compatible(box):
    """A smooth map Y with a known Jacobian (not a rotation field), to measure FD order."""
    P = box.positions()
    Y = P + 0.2 * np.stack([np.sin(2 * P[..., 1]), np.cos(1.5 * P[..., 2]),
                            np.sin(P[..., 0] + P[..., 1])], -1)
    M = np.zeros(P.shape + (3,))
    M[...] = np.eye(3)
    M[..., 0, 1] += 0.4 * np.cos(2 * P[..., 1])
    M[..., 1, 2] += -0.3 * np.sin(1.5 * P[..., 2])
    c = 0.2 * np.cos(P[..., 0] + P[..., 1])
    M[..., 2, 0] += c
    M[..., 2, 1] += c
    Y += box.centre - Y.reshape(-1, 3).mean(0)      # the same integration constant
    return Y, M


def test_both_solvers_second_order_on_a_known_map():
    errs = {"ls": [], "it": []}
    for n in (12, 24):
        box = _box(n)
        Y, M = _compatible(box)
        errs["ls"].append(np.abs(mz.least_squares(box, jacobian=M) - Y).max())
        r = mz.iterate(box, jacobian=M, N=1, iterations=20000, tolerance=1e-13)
        errs["it"].append(np.abs(r.X - Y).max())
    for k, (e1, e2) in errs.items():
        assert 3.3 < e1 / e2 < 5.0, (k, e1, e2)       # h^2: ratio 4


# ---- the iteration's fixed point and eq. 11.19 -----------------------------------------------
def _eq_11_19_rhs(X, B_terms, N, J, h):
    """Eq. 11.19 (without X_t) at the nodes whose 6J equations all fit, transcribed directly."""
    a = [float(x) for x in fd_alpha(N)]
    al = {n: (a[n - 1] if n > 0 else -a[-n - 1]) for n in range(-N, N + 1) if n}
    P = N + J
    n0 = X.shape[0]
    core = slice(P, n0 - P)
    out = np.zeros(X[core, core, core].shape)
    for j in [j for j in range(-J, J + 1) if j]:
        for d in range(3):
            def sh(arr, o):
                s = [core, core, core]
                s[d] = slice(P + o, n0 - P + o)
                return arr[tuple(s) + (slice(None),)]
            out += (1 / al[j]) * h * sh(B_terms[d], -j)
            for n in [n for n in al if n != j]:
                out -= (1 / al[j]) * al[n] * sh(X, n - j)
    return out / (6 * J), core


@pytest.mark.parametrize("N,J", [(1, 1), (2, 1)])
def test_fixed_point_satisfies_eq_11_19(N, J):
    box = _box(16)
    P = box.positions()
    w = 0.4 * np.stack([np.sin(P[..., 1] * 2), np.cos(P[..., 0]), np.sin(P[..., 2] + 1)], -1)
    r = mz.iterate(box, w, N=N, J=J, iterations=20000, tolerance=1e-13, parity=False)
    assert r.residuals[-1] < 1e-13
    cols = [mz.rotation_column(w, d) for d in range(3)]
    rhs, core = _eq_11_19_rhs(r.X, cols, N, J, box.h[0])
    assert np.abs(rhs - r.X[core, core, core]).max() < 1e-10
    # the C residual of the same equations agrees, everywhere (boundary rule included) ~ 0
    assert np.abs(mz.iteration_residual(box, r.B, r.X, N=N, J=J)).max() < 1e-10


def test_eq_11_20_has_no_fixed_point_with_x_t_inside():
    """Every translate of a solution solves eq. 11.19 without X_t, so with X_t inside, each sweep
    moves X by X_t: the integration constant must be set outside the iteration (we pin the mean)."""
    box = _box(12)
    w = _const(box)
    X = mz.rigid(box, W0)
    B = mz.iteration_rhs(box, w, N=2, J=2)
    for c in ([0.0, 0.0, 0.0], [0.3, -1.0, 2.0]):
        res = mz.iteration_residual(box, B, X + np.array(c), N=2, J=2)
        assert np.abs(res).max() < 1e-12      # F(X + c) - (X + c) = 0: X_t would add X_t per sweep


def test_least_squares_misfit_below_iterations():
    box = _box(16)
    P = box.positions()
    w = 0.5 * np.stack([np.sin(P[..., 1] * 2), np.cos(P[..., 0] * 1.5), np.sin(P[..., 2])], -1)
    X_ls = mz.least_squares(box, w)
    X_it = mz.iterate(box, w, N=1, iterations=20000, tolerance=1e-12).X
    m_ls, m_it = mz.edge_misfit(box, X_ls, w), mz.edge_misfit(box, X_it, w)
    assert m_ls < m_it
    # and least squares is the minimiser: any perturbation raises it
    pert = X_ls + 1e-3 * np.random.default_rng(0).normal(size=X_ls.shape)
    assert mz.edge_misfit(box, pert, w) > m_ls


@pytest.mark.parametrize("method", ["multicolor", "jacobi"])
def test_one_and_two_threads_bit_for_bit(method):
    box = mz.Box((-1.0, -1.0, -1.0), (0.1, 0.1, 0.1), (20, 18, 17))
    P = box.positions()
    w = 0.6 * np.stack([np.sin(P[..., 1] * 3), np.cos(P[..., 0] * 2), P[..., 2] ** 2], -1)
    a = mz.iterate(box, w, N=2, J=1, iterations=60, tolerance=0.0, method=method, threads=1)
    b = mz.iterate(box, w, N=2, J=1, iterations=60, tolerance=0.0, method=method, threads=2)
    assert a.sweeps == b.sweeps == 60
    assert a.X.tobytes() == b.X.tobytes()
    assert a.residuals.tobytes() == b.residuals.tobytes()


def test_colouring_separates_every_stencil():
    for N in range(1, 5):
        for J in range(1, N + 1):
            m = mz.colors(N, J)
            offs = {n - j for j in range(-J, J + 1) for n in range(-N, N + 1) if j and n and n != j}
            assert all(o % m for o in offs)                    # no node reads its own colour
            assert all(any(o % k == 0 for o in offs) for k in range(2, m))   # and m is the fewest


def test_grid_too_small_is_an_error():
    with pytest.raises(mz.MeepzoidError, match="too small"):
        mz.iterate(_box(4), _const(_box(4)), N=3, J=3)
