"""Meepzoids (seed 11.4): solve grad X = exp(sum_k tau_k omega_k) for a point transform X on a
rectangular grid. Two solvers (docs/meepzoids.md):

* `iterate`: the seed's iteration, eq. 11.20, in C (runtime_c/meepzoid.c), float64, in a
  multicolour Gauss-Seidel order (or Jacobi, or storage-order Gauss-Seidel for reference);
  bit-identical on any thread count.
* `least_squares`: X minimising sum over grid edges |(X(i+e_d) - X(i))/h_d - g_d|^2, g_d the
  mean of the two nodes' columns G_d = M e_d; its normal equations are the 7-point Poisson
  equation L X = div g with Neumann boundaries (only edges inside the grid), which the DCT-II
  diagonalises exactly: O(N log N) with scipy.fft.

Convention (eqs. 11.12, 11.16): M = grad X is the Jacobian, M[a, b] = dX_a / dx_b, and
M = exp(K), K_ab = sum_k epsilon_abk omega_k (section 1.4's tau_k, eq. 1.46). Nodes sit at
lo + (i + 1/2) h (a Grid's sample positions). The integration constant X_t (`translate`) fixes
the mean: mean over the nodes of X(x) - x equals X_t; for a rigid result (constant omega) that
is X(c) = c + X_t at the box centre c.
"""
from __future__ import annotations

import ctypes as C
import math
import os
from dataclasses import dataclass, field

import numpy as np

from vdsl.core.resources import runtime_dir
from vdsl.toolchain.cbuild import load_library

METHODS = {"multicolor": 0, "jacobi": 1, "lexicographic": 2}
MAX_FD_ORDER = 8
_lib = None


class MeepzoidError(ValueError):
    """Bad arguments to a meepzoid solver (grid too small for the order, unknown method...)."""


def library() -> C.CDLL:
    global _lib
    if _lib is None:
        rt = runtime_dir()
        lib = load_library({"meepzoid.c": (rt / "meepzoid.c").read_text()}, name="vdsl_meepzoid",
                           include_dirs=[rt], extra_flags=["-pthread"])
        D, I32, I64 = C.POINTER(C.c_double), C.POINTER(C.c_int32), C.c_int64
        lib.vdsl_meepzoid_rodrigues_many.argtypes = [I64, D, D]
        lib.vdsl_meepzoid_rodrigues_many.restype = None
        lib.vdsl_meepzoid_colors.argtypes = [C.c_int, C.c_int]
        lib.vdsl_meepzoid_colors.restype = C.c_int
        lib.vdsl_meepzoid_rhs.argtypes = [I32, D, C.c_int, C.c_int, D, D, D, D, C.c_int]
        lib.vdsl_meepzoid_rhs.restype = C.c_int
        lib.vdsl_meepzoid_iterate.argtypes = [I32, D, C.c_int, C.c_int, D, D, D, D, C.c_int,
                                              C.c_int, C.c_double, C.c_int, D]
        lib.vdsl_meepzoid_iterate.restype = C.c_int
        lib.vdsl_meepzoid_residual.argtypes = [I32, D, C.c_int, C.c_int, D, D, D, D, C.c_int]
        lib.vdsl_meepzoid_residual.restype = C.c_int
        lib.vdsl_meepzoid_ls_rhs.argtypes = [I32, D, D, D, D, C.c_int]
        lib.vdsl_meepzoid_ls_rhs.restype = C.c_int
        _lib = lib
    return _lib


def _d(a):
    return a.ctypes.data_as(C.POINTER(C.c_double))


def _check(rc: int, N: int, J: int, shape) -> int:
    if rc == -3:
        raise MeepzoidError(f"grid {tuple(shape)} is too small for fd_order {N}, J {J}: some node "
                            f"has no difference equation whose stencil fits (need about "
                            f"{2 * N + 2} nodes on an axis)")
    if rc == -2:
        raise MemoryError("meepzoid: out of memory")
    if rc < 0:
        raise MeepzoidError(f"meepzoid: bad arguments (fd_order {N}, J {J}: need 1 <= J <= N <= "
                            f"{MAX_FD_ORDER})")
    return rc


# ---- Rodrigues' formula ----------------------------------------------------------------------
def _sc(t2):
    """sin t / t and (1 - cos t) / t^2 as functions of t^2: Taylor series below t = 0.05 (the
    next terms are below 1e-16), else sin t / t and 2 (sin(t/2) / t)^2, which has no
    cancellation at small t and is exact at large ones (no special case near pi: exp is
    well conditioned everywhere; only its inverse, the log, is not near pi)."""
    t2 = np.asarray(t2, dtype=np.float64)
    t = np.sqrt(t2)
    small = t < 0.05
    ts = np.where(small, 1.0, t)
    s = np.where(small, 1.0 - t2 / 6.0 * (1.0 - t2 / 20.0 * (1.0 - t2 / 42.0 * (1.0 - t2 / 72.0))),
                 np.sin(ts) / ts)
    sh = np.sin(0.5 * ts) / ts
    c = np.where(small, 0.5 * (1.0 - t2 / 12.0 * (1.0 - t2 / 30.0 * (1.0 - t2 / 56.0 * (1.0 - t2 / 90.0)))),
                 2.0 * sh * sh)
    return s, c


def skew(omega) -> np.ndarray:
    """K = sum_k tau_k omega_k, (tau_k)_ab = epsilon_abk: K v = v x omega (eq. 1.46)."""
    w = np.asarray(omega, dtype=np.float64)
    K = np.zeros(w.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = w[..., 2], -w[..., 1], w[..., 0]
    K[..., 1, 0], K[..., 2, 0], K[..., 2, 1] = -w[..., 2], w[..., 1], -w[..., 0]
    return K


def rodrigues(omega) -> np.ndarray:
    """exp(sum_k tau_k omega_k) (eq. 11.15) for omega (..., 3): (..., 3, 3), row a, column b.
    Rotation by the angle -|omega| about omega (right-hand rule): K v = v x omega."""
    w = np.asarray(omega, dtype=np.float64)
    t2 = np.einsum("...i,...i->...", w, w)
    s, c = _sc(t2)
    K = skew(w)
    K2 = w[..., :, None] * w[..., None, :] - t2[..., None, None] * np.eye(3)
    return np.eye(3) + s[..., None, None] * K + c[..., None, None] * K2


def rodrigues_c(omega) -> np.ndarray:
    """The C runtime's Rodrigues (the one the iteration uses), for tests."""
    w = np.ascontiguousarray(np.asarray(omega, dtype=np.float64).reshape(-1, 3))
    out = np.empty((len(w), 3, 3))
    library().vdsl_meepzoid_rodrigues_many(len(w), _d(w), _d(out))
    return out.reshape(np.shape(omega)[:-1] + (3, 3))


def rotation_column(omega, d: int) -> np.ndarray:
    """Column d of exp(K), exp(K) e_d = e_d + s K e_d + c (omega omega_d - t^2 e_d), without
    forming the matrix (3 values per node, not 9)."""
    w = np.asarray(omega, dtype=np.float64)
    t2 = np.einsum("...i,...i->...", w, w)
    s, c = _sc(t2)
    Kcol = np.zeros(w.shape)
    # K e_d: column d of K (K_ab = sum_k eps_abk w_k)
    if d == 0:
        Kcol[..., 1], Kcol[..., 2] = -w[..., 2], w[..., 1]
    elif d == 1:
        Kcol[..., 0], Kcol[..., 2] = w[..., 2], -w[..., 0]
    else:
        Kcol[..., 0], Kcol[..., 1] = -w[..., 1], w[..., 0]
    col = s[..., None] * Kcol + c[..., None] * w * w[..., d:d + 1]
    col[..., d] += 1.0 - c * t2
    return col


# ---- the problem's grid ----------------------------------------------------------------------
@dataclass(frozen=True)
class Box:
    """The nodes of a meepzoid grid: shape n, spacing h, nodes at lo + (i + 1/2) h."""
    lo: tuple
    h: tuple
    shape: tuple

    @staticmethod
    def from_bounds(lo, hi, voxel: float) -> "Box":
        shape = tuple(max(1, int(math.ceil((b - a) / voxel - 1e-9))) for a, b in zip(lo, hi))
        return Box(tuple(float(a) for a in lo), (float(voxel),) * 3, shape)

    def axes(self):
        return [self.lo[d] + (np.arange(self.shape[d]) + 0.5) * self.h[d] for d in range(3)]

    def positions(self) -> np.ndarray:
        x, y, z = np.meshgrid(*self.axes(), indexing="ij")
        return np.stack([x, y, z], axis=-1)

    @property
    def centre(self) -> np.ndarray:
        return np.array([self.lo[d] + 0.5 * self.shape[d] * self.h[d] for d in range(3)])


def rigid(box: Box, omega, translate=(0.0, 0.0, 0.0)) -> np.ndarray:
    """The exact meepzoid of a constant omega: X = exp(K) (x - c) + c + X_t."""
    R = rodrigues(np.asarray(omega, dtype=np.float64))
    c = box.centre
    return (box.positions() - c) @ R.T + c + np.asarray(translate, dtype=np.float64)


def _pin(X: np.ndarray, box: Box, translate) -> np.ndarray:
    """Fix the integration constant: mean(X - x) = X_t (both solvers' equations leave it free)."""
    mean_x = box.centre  # the nodes are symmetric about the centre
    shift = mean_x + np.asarray(translate, dtype=np.float64) - X.reshape(-1, 3).mean(axis=0)
    X += shift
    return X


def _columns_of(omega, jacobian):
    """(n0, n1, n2, 3 [d], 3 [a]) columns G_d = M e_d, C-contiguous, or None (from omega in C)."""
    if jacobian is None:
        return None
    M = np.asarray(jacobian, dtype=np.float64)
    return np.ascontiguousarray(np.swapaxes(M, -1, -2))


def _fd_alpha(N: int) -> np.ndarray:
    from vdsl.runtime.gridmath import fd_alpha
    return np.array([float(a) for a in fd_alpha(N)])


# ---- the seed's iteration --------------------------------------------------------------------
@dataclass
class IterationResult:
    X: np.ndarray                  # (n0, n1, n2, 3)
    sweeps: int
    residuals: np.ndarray          # relative residual of each sweep
    B: np.ndarray = field(repr=False, default=None)   # eq. 11.19's first sum (constant part)


def threads_default() -> int:
    return os.cpu_count() or 1


def iteration_rhs(box: Box, omega=None, *, jacobian=None, N: int = 1, J: int = 1,
                  threads: int | None = None) -> np.ndarray:
    """B = eq. 11.19's first sum, over the valid equations (runtime_c/meepzoid.h)."""
    lib = library()
    n = np.array(box.shape, np.int32)
    h = np.array(box.h, np.float64)
    alpha = _fd_alpha(N) if 1 <= N <= MAX_FD_ORDER else np.zeros(1)
    G = _columns_of(omega, jacobian)
    w = None if omega is None else np.ascontiguousarray(np.asarray(omega, dtype=np.float64))
    if G is None and w is None:
        raise MeepzoidError("iteration_rhs: give omega or jacobian")
    B = np.empty(tuple(box.shape) + (3,))
    rc = lib.vdsl_meepzoid_rhs(n.ctypes.data_as(C.POINTER(C.c_int32)), _d(h), N, J, _d(alpha),
                               _d(G) if G is not None else None, _d(w) if G is None else None,
                               _d(B), threads or threads_default())
    _check(rc, N, J, box.shape)
    return B


def iterate(box: Box, omega=None, *, jacobian=None, N: int = 1, J: int = 1, iterations: int = 1000,
            tolerance: float = 1e-6, method: str = "multicolor", translate=(0.0, 0.0, 0.0),
            X0=None, threads: int | None = None, pin: bool = True,
            parity: bool = True) -> IterationResult:
    """The seed's iteration (eq. 11.20) from X^0 = x (or X0), then mean(X - x) = translate.
    parity: with N = 1, fit the 8 sublattice constants the iteration leaves free (fit_parity).
    `jacobian` (n0, n1, n2, 3, 3) replaces exp(K(omega)) (for tests with a known X)."""
    if method not in METHODS:
        raise MeepzoidError(f"method must be one of {', '.join(METHODS)}, got '{method}'")
    if not 1 <= J <= N <= MAX_FD_ORDER:
        raise MeepzoidError(f"need 1 <= J <= fd_order <= {MAX_FD_ORDER}, got J {J}, fd_order {N}")
    lib = library()
    threads = threads or threads_default()
    B = iteration_rhs(box, omega, jacobian=jacobian, N=N, J=J, threads=threads)
    X = np.ascontiguousarray(box.positions() if X0 is None else np.array(X0, dtype=np.float64))
    work = np.empty_like(X) if method == "jacobi" else None
    res = np.zeros(max(int(iterations), 1))
    n = np.array(box.shape, np.int32)
    h = np.array(box.h, np.float64)
    alpha = _fd_alpha(N)
    k = lib.vdsl_meepzoid_iterate(n.ctypes.data_as(C.POINTER(C.c_int32)), _d(h), N, J, _d(alpha),
                                  _d(B), _d(X), _d(work) if work is not None else None,
                                  METHODS[method], int(iterations), float(tolerance), threads, _d(res))
    k = _check(k, N, J, box.shape)
    if parity and N == 1:
        fit_parity(box, X, omega, jacobian=jacobian)
    if pin:
        _pin(X, box, translate)
    return IterationResult(X, k, res[:k].copy(), B)


PARITY_SLAB = 8      # planes per slab of fit_parity's edge sums


def fit_parity(box: Box, X: np.ndarray, omega=None, *, jacobian=None) -> np.ndarray:
    """The order-1 central difference couples a node only to nodes of its own parity
    (i mod 2, j mod 2, k mod 2): eq. 11.20 with N = 1 leaves 8 sublattices, each with its own
    integration constant, at whatever the sweeps made of X^0 (docs/meepzoids.md). Choose the 8
    constants (less the overall one) that best satisfy the edge equations between neighbours,
    X(i+e_d) - X(i) = h_d g_d, in least squares; X is updated in place."""
    idx = [(a, b, c) for a in (0, 1) for b in (0, 1) for c in (0, 1)]
    A = np.zeros((8, 8))
    rhs = np.zeros((8, 3))
    n0 = box.shape[0]
    w = None if omega is None else np.asarray(omega, dtype=np.float64)
    J = None if jacobian is None else np.asarray(jacobian, dtype=np.float64)
    for d in range(3):
        # edges (i, i + e_d) in slabs of PARITY_SLAB planes along axis 0: the edge targets of a
        # slab only, so the temporaries are a slab's, not the grid's (docs/meepzoids.md)
        rows = n0 - 1 if d == 0 else n0
        for a0 in range(0, rows, PARITY_SLAB):
            b0 = min(a0 + PARITY_SLAB, rows)
            hi = b0 + 1 if d == 0 else b0              # the nodes the slab's edges join
            G = rotation_column(w[a0:hi], d) if J is None else J[a0:hi, ..., :, d]
            lo_, up_ = [slice(None)] * 3, [slice(None)] * 3
            lo_[d], up_[d] = slice(None, -1), slice(1, None)
            r = np.diff(X[a0:hi], axis=d)
            r -= (0.5 * box.h[d]) * (G[tuple(lo_)] + G[tuple(up_)])
            del G
            for si, s in enumerate(idx):
                t = list(s)
                t[d] ^= 1
                ti = idx.index(tuple(t))
                part = r[(s[0] - a0) % 2::2, s[1]::2, s[2]::2]   # the slab's rows start at a0
                cnt = part.shape[0] * part.shape[1] * part.shape[2]
                if not cnt:
                    continue
                # edge residual after the shift: r + c_t - c_s
                v = np.zeros(8)
                v[ti] += 1.0
                v[si] -= 1.0
                A += cnt * np.outer(v, v)
                rhs -= np.outer(v, part.sum(axis=(0, 1, 2)))
    c = np.linalg.lstsq(A, rhs, rcond=None)[0]
    for si, s in enumerate(idx):
        X[s[0]::2, s[1]::2, s[2]::2] += c[si]
    return X


def iteration_residual(box: Box, B: np.ndarray, X: np.ndarray, *, N: int = 1, J: int = 1,
                       threads: int | None = None) -> np.ndarray:
    """F(X) - X of eq. 11.20 (without X_t) at every node, from C."""
    lib = library()
    n = np.array(box.shape, np.int32)
    h = np.array(box.h, np.float64)
    out = np.empty_like(np.asarray(X, dtype=np.float64))
    Xc = np.ascontiguousarray(X, dtype=np.float64)
    rc = lib.vdsl_meepzoid_residual(n.ctypes.data_as(C.POINTER(C.c_int32)), _d(h), N, J,
                                    _d(_fd_alpha(N)), _d(np.ascontiguousarray(B)), _d(Xc), _d(out),
                                    threads or threads_default())
    _check(rc, N, J, box.shape)
    return out


def colors(N: int, J: int) -> int:
    return int(library().vdsl_meepzoid_colors(N, J))


# ---- least squares ---------------------------------------------------------------------------
def edge_targets(box: Box, omega=None, *, jacobian=None):
    """Per axis d: g_d on the edges (i, i + e_d), the mean of the two nodes' columns G_d;
    yielded one axis at a time, so that no more than one axis's arrays are alive."""
    for d in range(3):
        G = (rotation_column(omega, d) if jacobian is None
             else np.asarray(jacobian, dtype=np.float64)[..., :, d])
        a = [slice(None)] * 3
        b = [slice(None)] * 3
        a[d], b[d] = slice(1, None), slice(None, -1)
        g = 0.5 * (G[tuple(a)] + G[tuple(b)])
        del G
        yield g


def least_squares(box: Box, omega=None, *, jacobian=None, translate=(0.0, 0.0, 0.0),
                  workers: int | None = None) -> np.ndarray:
    """X minimising the edge misfit (module doc) by one DCT-II Poisson solve per component.
    The right-hand side (the edge targets' divergence) comes from C; memory: omega, the
    right-hand side and X, 3 values per node each, plus 2 per node of Rodrigues coefficients."""
    from scipy import fft
    workers = workers or threads_default()
    n = tuple(box.shape)
    lib = library()
    G = _columns_of(omega, jacobian)
    w = None if G is not None else np.ascontiguousarray(np.asarray(omega, dtype=np.float64))
    if G is None and w is None:
        raise MeepzoidError("least_squares: give omega or jacobian")
    rhs = np.empty((3,) + n)
    nn = np.array(n, np.int32)
    h = np.array(box.h, np.float64)
    rc = lib.vdsl_meepzoid_ls_rhs(nn.ctypes.data_as(C.POINTER(C.c_int32)), _d(h),
                                  _d(G) if G is not None else None, _d(w) if w is not None else None,
                                  _d(rhs), workers)
    _check(rc, 1, 1, n)
    del G
    rhat = fft.dctn(rhs, type=2, axes=(1, 2, 3), norm="ortho", workers=workers, overwrite_x=True)
    del rhs
    lam = np.zeros(n)
    for d in range(3):
        k = np.arange(n[d])
        ev = -(2.0 - 2.0 * np.cos(np.pi * k / n[d])) / box.h[d] ** 2   # Neumann Laplacian, DCT-II
        shape = [1, 1, 1]
        shape[d] = n[d]
        lam = lam + ev.reshape(shape)
    lam[0, 0, 0] = 1.0
    rhat /= lam
    rhat[:, 0, 0, 0] = 0.0     # the free constant: set by translate below
    Xc = fft.idctn(rhat, type=2, axes=(1, 2, 3), norm="ortho", workers=workers, overwrite_x=True)
    del rhat
    X = np.ascontiguousarray(np.moveaxis(Xc, 0, -1))
    del Xc
    return _pin(X, box, translate)


# ---- measures --------------------------------------------------------------------------------
def edge_misfit(box: Box, X: np.ndarray, omega=None, *, jacobian=None) -> float:
    """RMS over grid edges of (X(i+e_d) - X(i))/h_d - g_d: what least_squares minimises."""
    tot, cnt = 0.0, 0
    for d, g in enumerate(edge_targets(box, omega, jacobian=jacobian)):
        r = np.diff(X, axis=d) / box.h[d] - g
        tot += float(np.sum(r * r))
        cnt += r.shape[0] * r.shape[1] * r.shape[2]
    return math.sqrt(tot / max(cnt, 1))


def central_misfit(box: Box, X: np.ndarray, omega=None, *, jacobian=None, N: int = 1) -> float:
    """RMS over nodes whose stencil fits of the order-N central difference minus G_d: the
    discrete equations the seed's iteration is built from (eq. 11.16)."""
    alpha = _fd_alpha(N)
    tot, cnt = 0.0, 0
    for d in range(3):
        G = (rotation_column(omega, d) if jacobian is None
             else np.asarray(jacobian, dtype=np.float64)[..., :, d])
        m = box.shape[d]
        if m < 2 * N + 1:
            continue
        sl = [slice(None)] * 3
        sl[d] = slice(N, m - N)
        D = np.zeros_like(G[tuple(sl)])
        for k in range(1, N + 1):
            p = [slice(None)] * 3
            q = [slice(None)] * 3
            p[d], q[d] = slice(N + k, m - N + k), slice(N - k, m - N - k)
            D += alpha[k - 1] * (X[tuple(p)] - X[tuple(q)])
        r = D / box.h[d] - G[tuple(sl)]
        tot += float(np.sum(r * r))
        cnt += r.shape[0] * r.shape[1] * r.shape[2]
    return math.sqrt(tot / max(cnt, 1))


def jacobian_of(box: Box, X: np.ndarray) -> np.ndarray:
    """grad X by np.gradient (2nd order, one-sided at the edges): (n0, n1, n2, 3, 3), [a, b]."""
    g = [np.gradient(X[..., a], *box.h, edge_order=2) for a in range(3)]
    return np.stack([np.stack(g[a], axis=-1) for a in range(3)], axis=-2)


def orthogonality_error(box: Box, X: np.ndarray) -> np.ndarray:
    """|grad X grad X^T - I| (Frobenius) at every node."""
    Jm = jacobian_of(box, X)
    E = Jm @ np.swapaxes(Jm, -1, -2) - np.eye(3)
    return np.sqrt(np.einsum("...ab,...ab->...", E, E))


def sdf_gradient_error(box: Box, X: np.ndarray, centre=None) -> np.ndarray:
    """| |grad (f o X)| - 1 | for the sphere sdf f(y) = r - |y - centre| (any r):
    grad (f o X) = grad X^T grad f(X) (eq. 11.12)."""
    c = box.centre if centre is None else np.asarray(centre, dtype=np.float64)
    Jm = jacobian_of(box, X)
    d = X - c
    gf = -d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-300)
    g = np.einsum("...ab,...a->...b", Jm, gf)
    return np.abs(np.linalg.norm(g, axis=-1) - 1.0)
