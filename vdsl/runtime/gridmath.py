"""Interpolation weights and finite-difference coefficients for gridded fields, derived in code.

Everything here is solved exactly with rational arithmetic (fractions.Fraction) from the seed's
equations, never typed in by hand:

* Lagrange interpolation of order N (seed §4.7): the weights w_j(t), j = -N+1..N, t = y/Δx in
  [0, 1), solve eq. 4.12  sum_j j^m w_j = t^m, m = 0..2N-1.  Written as polynomials in t,
  w_j = sum_r q_r^j t^r (eq. 4.15) with the q solving eq. 4.16 (delta_mr = sum_{j!=0} j^m q_r^j),
  and w_0 = 1 - sum_{j!=0} w_j (eq. 4.14).
* Central finite differences of order N (seed §4.8): a_n = alpha_n/Δx, a_{-n} = -a_n, with
  eq. 4.26  sum_{n=1}^N n alpha_n = 1/2  and eq. 4.27  sum_{n=1}^N n^(2k+1) alpha_n = 0 for
  k = 1..N-1 (the seed prints "k > 1"; read literally that leaves N-1 equations for N unknowns,
  see docs/grids.md).

`generate_header()` writes runtime_c/grid_coeffs.h, the C/OpenCL tables used by the inline
lookups; a test checks the committed header equals a fresh generation.

The seed's tables are transcribed in TABLE_4_2 / TABLE_4_3 only to be *checked* against the
derivation (tests/runtime/test_gridmath.py); the code never uses them.
"""
from __future__ import annotations

from fractions import Fraction
from functools import lru_cache

import numpy as np

MAX_INTERP_ORDER = 8   # Lagrange order N: 2N taps per axis
MAX_FD_ORDER = 8


# ----------------------------------------------------------------------------------------------
# exact linear algebra
def solve_exact(A, B):
    """Solve A X = B over the rationals (Gauss-Jordan). A: n x n, B: n x k (lists)."""
    n = len(A)
    M = [[Fraction(x) for x in A[i]] + [Fraction(x) for x in B[i]] for i in range(n)]
    for c in range(n):
        p = next((r for r in range(c, n) if M[r][c] != 0), None)
        if p is None:
            raise ValueError("singular system")
        M[c], M[p] = M[p], M[c]
        piv = M[c][c]
        M[c] = [x / piv for x in M[c]]
        for r in range(n):
            if r != c and M[r][c] != 0:
                f = M[r][c]
                M[r] = [a - f * b for a, b in zip(M[r], M[c])]
    return [row[n:] for row in M]


# ----------------------------------------------------------------------------------------------
# Lagrange interpolation (eqs. 4.9-4.18)
def stencil(N: int) -> list[int]:
    """Offsets j = -N+1..N of the 2N taps of order-N interpolation (eq. 4.9)."""
    return list(range(-N + 1, N + 1))


@lru_cache(maxsize=None)
def lagrange_q(N: int) -> dict[int, tuple[Fraction, ...]]:
    """q_r^j of eq. 4.15/4.16 for j != 0: {j: (q_1^j, ..., q_{2N-1}^j)}."""
    if N < 1:
        raise ValueError("order N >= 1")
    J = [j for j in stencil(N) if j != 0]
    R = range(1, 2 * N)
    A = [[Fraction(j) ** m for j in J] for m in R]          # eq. 4.16: rows m, columns j
    I = [[Fraction(int(m == r)) for r in R] for m in R]     # delta_mr
    Q = solve_exact(A, I)                                   # rows j, columns r
    return {j: tuple(Q[a]) for a, j in enumerate(J)}


@lru_cache(maxsize=None)
def lagrange_poly(N: int) -> dict[int, tuple[Fraction, ...]]:
    """Full weight polynomials: {j: (c_0, c_1, ..., c_{2N-1})} with w_j(t) = sum_r c_r t^r.

    j != 0 from eq. 4.15 (c_0 = 0); j = 0 from eq. 4.14 (w_0 = 1 - sum of the others)."""
    q = lagrange_q(N)
    out = {}
    for j in stencil(N):
        if j == 0:
            out[0] = (Fraction(1),) + tuple(-sum(q[jj][r] for jj in q) for r in range(2 * N - 1))
        else:
            out[j] = (Fraction(0),) + q[j]
    return out


def lagrange_weights_exact(N: int, t) -> list[Fraction]:
    """Weights w_j(t) solving eq. 4.12 directly (independent of the q table), t rational."""
    t = Fraction(t)
    J = stencil(N)
    A = [[Fraction(j) ** m for j in J] for m in range(2 * N)]
    b = [[t ** m] for m in range(2 * N)]
    return [x[0] for x in solve_exact(A, b)]


def lagrange_weights(N: int, t) -> np.ndarray:
    """Float64 weights w_j(t) for t array-like; shape (..., 2N), order j = -N+1..N."""
    t = np.asarray(t, dtype=np.float64)
    P = lagrange_poly(N)
    cols = []
    for j in stencil(N):
        c = P[j]
        acc = np.zeros_like(t)
        for r in range(len(c) - 1, -1, -1):   # Horner
            acc = acc * t + float(c[r])
        cols.append(acc)
    return np.stack(cols, axis=-1)


# ----------------------------------------------------------------------------------------------
# finite differences (eqs. 4.21-4.28)
@lru_cache(maxsize=None)
def fd_alpha(N: int) -> tuple[Fraction, ...]:
    """alpha_1..alpha_N from eqs. 4.26 and 4.27 with k = 1..N-1 (the consistent range)."""
    if N < 1:
        raise ValueError("order N >= 1")
    n = range(1, N + 1)
    A = [[Fraction(i) for i in n]] + [[Fraction(i) ** (2 * k + 1) for i in n] for k in range(1, N)]
    b = [[Fraction(1, 2)]] + [[Fraction(0)]] * (N - 1)
    return tuple(x[0] for x in solve_exact(A, b))


def fd_alpha_as_table_4_3(N: int) -> tuple[Fraction, ...]:
    """Reproduces the seed's table 4.3 (a reconstruction of how it was computed, for the test
    that documents the discrepancy): the system [1; n^3; n^5; ...] is solved TRANSPOSED with
    right-hand side (1/2, 0, ..., 0), i.e. sum_n alpha_n = 1/2 stands in for eq. 4.26 and the
    remaining rows are indexed by n instead of k. Not a derivative approximation for N >= 2."""
    n = range(1, N + 1)
    A = [[Fraction(1)] * N] + [[Fraction(i) ** (2 * k + 1) for i in n] for k in range(1, N)]
    At = [[A[m][c] for m in range(N)] for c in range(N)]
    b = [[Fraction(1, 2)]] + [[Fraction(0)]] * (N - 1)
    return tuple(x[0] for x in solve_exact(At, b))


def fd_weights(N: int) -> np.ndarray:
    """Float64 stencil a_n*Δx for n = -N..N (antisymmetric, a_0 = 0)."""
    a = [float(x) for x in fd_alpha(N)]
    return np.array([-x for x in a[::-1]] + [0.0] + a)


# ----------------------------------------------------------------------------------------------
# the seed's tables, transcribed only to be checked
F = Fraction
TABLE_4_2 = {  # N: {j: (q_1^j, q_2^j, ...)}
    1: {1: (F(1),)},
    2: {-1: (F(-1, 3), F(1, 2), F(-1, 6)),
        1: (F(1), F(1, 2), F(-1, 2)),
        2: (F(-1, 6), F(0), F(1, 6))},
    3: {-2: (F(1, 20), F(-1, 24), F(-1, 24), F(1, 24), F(-1, 120)),
        -1: (F(-1, 2), F(2, 3), F(-1, 24), F(-1, 6), F(1, 24)),
        1: (F(1), F(2, 3), F(-7, 12), F(-1, 6), F(1, 12)),
        2: (F(-1, 4), F(-1, 24), F(7, 24), F(1, 24), F(-1, 24)),
        3: (F(1, 30), F(0), F(-1, 24), F(0), F(1, 120))},
}
TABLE_4_3 = {  # N: (alpha_1, ..., alpha_N) as printed
    1: (0.5,),
    2: (0.57142857142857151, -0.071428571428571438),
    3: (0.60810810810810767, -0.1188063063063063, 0.010698198198198195),
    4: (0.63039399624765435, -0.15064623723160311, 0.02101573900354391, -0.00076349801959558095),
    5: (0.64535955746772966, -0.17321459058935865, 0.029559879293859895,
        -0.0017378184115276803, 3.2972239295226059e-05),
    6: (0.65609985088633171, -0.18996590374149147, 0.036481469793162628,
        -0.0026999821278442119, 8.5528288191602389e-05, -9.6309840124388086e-07),
    7: (0.66418180822321082, -0.20286437997462345, 0.042119156095069443,
        -0.0035797086604024858, 0.00014591197349313843, -2.8080248121598451e-06,
        2.0367364328490342e-08),
    8: (0.67048320765246205, -0.213090576806653, 0.046767457952830598, -0.004362453117772256,
        0.00020752664200811052, -5.2279046772863686e-06, 6.598736368669243e-08,
        -3.26811256996574e-10),
}


# ----------------------------------------------------------------------------------------------
# header generation
def _lit(x: Fraction, suffix: str) -> str:
    if suffix == "f":
        v = np.float32(float(x))      # correctly rounded double, then to nearest float
        # float(Fraction) is correctly rounded; double->float can double-round, so fix up:
        exact = x
        lo = np.nextafter(v, np.float32(-np.inf))
        hi = np.nextafter(v, np.float32(np.inf))
        v = min((lo, v, hi), key=lambda c: (abs(Fraction(float(c)) - exact),))
        s = repr(float(v))
    else:
        s = repr(float(x))
    if "e" not in s and "." not in s:
        s += ".0"
    return s + suffix


def generate_header() -> str:
    lines = [
        "/* GENERATED by vdsl/runtime/gridmath.py generate_header(); do not edit.",
        " * Regenerate: python -m vdsl.runtime.gridmath > runtime_c/grid_coeffs.h",
        " *",
        " * VDSL_LAGRANGE_TABLE_INIT: for order N = 1..8, the 2N weight polynomials of eq. 4.15 (j = -N+1..N,",
        " * j = 0 from eq. 4.14), each 2N coefficients c_0..c_{2N-1} (w_j(t) = sum c_r t^r); the",
        " * block for order N starts at VDSL_LAGRANGE_OFFSET(N) = 4*sum_{n<N} n^2, entry [jj*2N + r]",
        " * with jj = j + N - 1.",
        " * VDSL_FD_TABLE_INIT: alpha_1..alpha_N of eqs. 4.26/4.27 for N = 1..8, at VDSL_FD_OFFSET(N).",
        " */",
        "#ifndef VDSL_GRID_COEFFS_H",
        "#define VDSL_GRID_COEFFS_H",
        f"#define VDSL_MAX_INTERP_ORDER {MAX_INTERP_ORDER}",
        f"#define VDSL_MAX_FD_ORDER {MAX_FD_ORDER}",
        "#define VDSL_LAGRANGE_OFFSET(N) (4 * ((N) - 1) * (N) * (2 * (N) - 1) / 6)",
        "#define VDSL_FD_OFFSET(N) (((N) - 1) * (N) / 2)",
    ]
    for suffix, guard in (("", "#if defined(VDSL_GRID_DOUBLE)"), ("f", "#else")):
        lines.append(guard)
        lag, fd = [], []
        for N in range(1, MAX_INTERP_ORDER + 1):
            P = lagrange_poly(N)
            row = [_lit(c, suffix) for j in stencil(N) for c in P[j]]
            lag.append(f"  /* N={N} */ " + ", ".join(row) + ",")
        for N in range(1, MAX_FD_ORDER + 1):
            fd.append(f"  /* N={N} */ " + ", ".join(_lit(a, suffix) for a in fd_alpha(N)) + ",")
        lines.append("#define VDSL_LAGRANGE_TABLE_INIT { \\")
        lines += [l + " \\" for l in lag]
        lines.append("}")
        lines.append("#define VDSL_FD_TABLE_INIT { \\")
        lines += [l + " \\" for l in fd]
        lines.append("}")
    lines.append("#endif")
    lines.append("#endif")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    import sys
    sys.stdout.write(generate_header())
