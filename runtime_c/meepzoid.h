/* Meepzoids (seed 11.4): the seed's iterative solve of grad X = exp(sum_k tau_k omega_k) on a
 * rectangular grid (eqs. 11.16-11.20), in float64. See docs/meepzoids.md.
 *
 * Layout: an n[0] x n[1] x n[2] grid of nodes, C order (index p = (i*n1 + j)*n2 + k), vector
 * values interleaved (v[3p + c]). Node spacing h[d]. alpha[0..N-1] = alpha_1..alpha_N of the
 * antisymmetric central difference (eq. 4.21 with a_n = alpha_n / h), alpha_{-n} = -alpha_n.
 *
 * Convention (eqs. 11.12 and 11.16): M = grad X is the Jacobian, M[a][b] = dX_a/dx_b, so
 * column d of M, G_d = M e_d, is the derivative of X along axis d.
 *
 * Boundary: the discrete gradient equation at node y along axis d,
 *     r_d(y) = sum_n alpha_n X(y + n e_d) - h_d G_d(y) = 0,
 * is used only where its whole stencil lies in the grid (N <= y_d <= n_d - 1 - N). Eq. 11.18's
 * equation (j, d) at node x is that equation at y = x - j e_d, so each node averages the valid
 * ones among its 6J equations (count c(x) instead of eq. 11.19's 6J).
 */
#ifndef VDSL_MEEPZOID_H
#define VDSL_MEEPZOID_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define VDSL_MZ_MAX_N 8
#define VDSL_MZ_MULTICOLOR 0   /* Gauss-Seidel in (i+j+k) mod m colour order: parallel, deterministic */
#define VDSL_MZ_JACOBI 1       /* every node from the previous sweep */
#define VDSL_MZ_LEXICOGRAPHIC 2 /* Gauss-Seidel in storage order (one thread: the reference order) */

/* Errors (negative returns). */
#define VDSL_MZ_EBADARG -1
#define VDSL_MZ_ENOMEM -2
#define VDSL_MZ_ESMALL -3      /* a node has no valid equation: the grid is too small for N, J */

/* R = exp(sum_k tau_k w_k), (tau_k)_ab = epsilon_abk (seed eq. 1.46), by Rodrigues' formula
 * R = I + s K + c K^2 with s = sin t / t, c = (1 - cos t) / t^2, t = |w|; Taylor series below
 * t = 0.05, c = 2 (sin(t/2) / t)^2 above (no cancellation). R[3a + b], row a. */
void vdsl_meepzoid_rodrigues(const double w[3], double R[9]);
void vdsl_meepzoid_rodrigues_many(int64_t n, const double *w, double *R);

/* The number of colours the multicolour order uses for (N, J): the smallest m >= 2 such that
 * no stencil offset (n - j), 0 < |j| <= J, is a multiple of m, so no node reads a node of its
 * own colour. The iteration uses m(N, N): nodes near corners may fall back to |j| <= N. */
int vdsl_meepzoid_colors(int N, int J);

/* B(x) = (1/c(x)) sum_{valid (j,d)} (h_d / alpha_j) G_d(x - j e_d): the first sum of eq.
 * 11.19, constant over the iteration. Columns from G (9 per node: G[9p + 3d + a] = (G_d)_a) or,
 * when G is NULL, from omega (3 per node) by Rodrigues. Returns 0 or an error. */
int vdsl_meepzoid_rhs(const int32_t n[3], const double h[3], int N, int J, const double *alpha,
                      const double *G, const double *omega, double *B, int threads);

/* Sweeps of eq. 11.20 without X_t (see docs/meepzoids.md: the integration constant has no
 * place in a fixed-point equation that every translate of a solution also satisfies):
 *     X(x) <- B(x) - (1/c(x)) sum_{valid (j,d)} (1/alpha_j) sum_{n != j} alpha_n X(x + (n-j) e_d).
 * X (3 per node) holds the initial guess and receives the result; work is 3 doubles per node
 * for Jacobi, else unused (may be NULL). Stops after `iterations` sweeps or when the relative
 * residual ||X^{k+1} - X^k||_2 / ||x - centre||_2 (the norm of the identity map's spread)
 * falls below tolerance. residuals[k] (if not NULL, room for `iterations`) receives each
 * sweep's. Returns the number of sweeps done, or an error. The result does not depend on
 * `threads`: nodes of one colour read no node of that colour, and the residual is summed per
 * i-plane and then in plane order. */
int vdsl_meepzoid_iterate(const int32_t n[3], const double h[3], int N, int J, const double *alpha,
                          const double *B, double *X, double *work, int method, int iterations,
                          double tolerance, int threads, double *residuals);

/* The fixed-point residual F(X) - X of the sweep above at every node (3 per node), without
 * updating X: what a converged X makes zero (eq. 11.19's discrete equations). */
int vdsl_meepzoid_residual(const int32_t n[3], const double h[3], int N, int J, const double *alpha,
                           const double *B, const double *X, double *out, int threads);

/* The least-squares solve's right-hand side (vdsl/runtime/meepzoid.py least_squares): the
 * divergence of the edge targets g_d(i + 1/2) = (G_d(i) + G_d(i + e_d)) / 2 over the edges
 * inside the grid, rhs(i) = sum_d (g_d(i + 1/2) - g_d(i - 1/2)) / h_d, missing edges omitted
 * (the Neumann condition of the normal equations). Columns from G (9 per node, as above) or
 * from omega by Rodrigues. Output component-major: rhs[c * nodes + p]. Returns 0 or an error. */
int vdsl_meepzoid_ls_rhs(const int32_t n[3], const double h[3], const double *G, const double *omega,
                         double *rhs, int threads);

#ifdef __cplusplus
}
#endif

#endif
