"""Derived interpolation weights / FD coefficients against the seed's tables and equations."""
from fractions import Fraction as F

import numpy as np
import pytest

from vdsl.core.resources import runtime_dir
from vdsl.runtime import gridmath as gm


@pytest.mark.parametrize("N", range(1, 9))
def test_q_solves_eq_4_16_and_sanity_4_17(N):
    q = gm.lagrange_q(N)
    J = [j for j in gm.stencil(N) if j != 0]
    for m in range(1, 2 * N):
        for r in range(1, 2 * N):
            assert sum(F(j) ** m * q[j][r - 1] for j in J) == (1 if m == r else 0)
    for j in J:                                   # eq. 4.17: at y = Δx only w_1 = 1
        assert sum(q[j]) == (1 if j == 1 else 0)


@pytest.mark.parametrize("N", range(1, 7))
def test_q_route_equals_direct_solution_of_eq_4_12(N):
    P = gm.lagrange_poly(N)
    for t in (F(0), F(1, 3), F(5, 7), F(99, 100)):
        direct = gm.lagrange_weights_exact(N, t)
        via_q = [sum(c * t ** r for r, c in enumerate(P[j])) for j in gm.stencil(N)]
        assert direct == via_q


@pytest.mark.parametrize("N", range(1, 9))
def test_weights_exact_on_polynomials_up_to_2N_minus_1(N):
    t = F(3, 11)
    w = gm.lagrange_weights_exact(N, t)
    for deg in range(2 * N):
        assert sum(wj * F(j) ** deg for wj, j in zip(w, gm.stencil(N))) == t ** deg
    # and not beyond: degree 2N is not reproduced
    assert sum(wj * F(j) ** (2 * N) for wj, j in zip(w, gm.stencil(N))) != t ** (2 * N)


@pytest.mark.parametrize("N", sorted(gm.TABLE_4_2))
def test_table_4_2_against_derivation(N):
    """Every printed entry of table 4.2 (N = 1, 2, 3) agrees with the solution of eq. 4.16."""
    q = gm.lagrange_q(N)
    for j, row in gm.TABLE_4_2[N].items():
        assert q[j] == row, (N, j, q[j], row)


def test_eq_4_8_negative_branch_is_wrong():
    """Eq. 4.8 subtracts 1 for x < 0; floor already rounds down, so that gives y >= Δx, outside
    the stencil's [0, Δx) residual. The code uses x_m = floor(x/Δx) Δx for every x."""
    x, dx = -0.25, 1.0
    seed = (np.floor(x / dx) - 1) * dx
    assert x - seed == 1.75          # y/Δx = 1.75, not in [0, 1)
    assert 0 <= x - np.floor(x / dx) * dx < dx


@pytest.mark.parametrize("N", range(1, 9))
def test_fd_alpha_solves_eqs_4_26_4_27(N):
    a = gm.fd_alpha(N)
    assert sum(n * a[n - 1] for n in range(1, N + 1)) == F(1, 2)
    for k in range(1, N):
        assert sum(F(n) ** (2 * k + 1) * a[n - 1] for n in range(1, N + 1)) == 0


def test_fd_standard_central_differences():
    assert gm.fd_alpha(1) == (F(1, 2),)
    assert gm.fd_alpha(2) == (F(2, 3), F(-1, 12))
    assert gm.fd_alpha(3) == (F(3, 4), F(-3, 20), F(1, 60))


@pytest.mark.parametrize("N", range(1, 9))
def test_fd_exact_on_polynomials_up_to_2N(N):
    a = gm.fd_alpha(N)
    x0 = F(2, 7)
    for deg in range(2 * N + 2):
        approx = sum(a[n - 1] * ((x0 + n) ** deg - (x0 - n) ** deg) for n in range(1, N + 1))
        exact = deg * x0 ** (deg - 1) if deg else 0
        assert (approx == exact) == (deg <= 2 * N), (N, deg)


@pytest.mark.parametrize("N", range(1, 9))
def test_table_4_3_disagrees_with_its_equations(N):
    """Table 4.3 is not the solution of eqs. 4.26/4.27 for N >= 2 (N = 2 prints 4/7, -1/14 where
    the equations, i.e. the standard 5-point central difference, give 2/3, -1/12). The printed
    numbers are reproduced by solving the TRANSPOSED system [1; n^3; n^5; ...] with right-hand
    side (1/2, 0, ...): sum alpha_n = 1/2 replaced eq. 4.26 and rows/columns were swapped."""
    table = np.array(gm.TABLE_4_3[N])
    derived = np.array([float(x) for x in gm.fd_alpha(N)])
    recon = np.array([float(x) for x in gm.fd_alpha_as_table_4_3(N)])
    np.testing.assert_allclose(recon, table, rtol=1e-9, atol=1e-15)
    if N == 1:
        np.testing.assert_allclose(derived, table)
    else:
        assert np.max(np.abs(derived - table)) > 0.05 * abs(derived[0])
        # the printed coefficients do not even approximate d/dx x = 1 correctly
        assert abs(2 * sum(n * a for n, a in zip(range(1, N + 1), table)) - 1) > 0.1


def test_eq_4_27_literal_range_is_underdetermined():
    """Read literally ("k > 1"), eqs. 4.26/4.27 give N - 1 equations for N unknowns (k = 2..N-1
    plus 4.26); the consistent range is k = 1..N-1."""
    for N in range(2, 9):
        n = np.arange(1, N + 1, dtype=float)

        def system(ks):
            return np.array([n] + [n ** (2 * k + 1) for k in ks])   # eq. 4.26, then 4.27 rows

        literal = system(range(2, N))        # "k > 1", up to the N - 1 the unknowns allow
        consistent = system(range(1, N))
        assert np.linalg.matrix_rank(literal) < N          # no unique solution
        assert np.linalg.matrix_rank(consistent) == N      # one: the standard coefficients


def test_committed_header_is_current():
    assert (runtime_dir() / "grid_coeffs.h").read_text() == gm.generate_header()
