/* Meepzoids (seed 11.4): Rodrigues' exp and the seed's iteration, eqs. 11.16-11.20, as
 * documented in meepzoid.h and docs/meepzoids.md. float64 throughout. */
#include "meepzoid.h"

#include <math.h>
#include <pthread.h>
#include <stdlib.h>
#include <string.h>

#define MZ_MAX_THREADS 64

void vdsl_meepzoid_rodrigues(const double w[3], double R[9])
{
    const double w1 = w[0], w2 = w[1], w3 = w[2];
    const double t2 = w1 * w1 + w2 * w2 + w3 * w3;
    const double t = sqrt(t2);
    double s, c;
    if (t < 0.05) {
        /* sin t / t and (1 - cos t) / t^2 by their series: the next terms are below 1e-16 */
        s = 1.0 - t2 / 6.0 * (1.0 - t2 / 20.0 * (1.0 - t2 / 42.0 * (1.0 - t2 / 72.0)));
        c = 0.5 * (1.0 - t2 / 12.0 * (1.0 - t2 / 30.0 * (1.0 - t2 / 56.0 * (1.0 - t2 / 90.0))));
    } else {
        const double sh = sin(0.5 * t) / t;
        s = sin(t) / t;
        c = 2.0 * sh * sh;
    }
    /* K_ab = sum_k eps_abk w_k: K = [[0, w3, -w2], [-w3, 0, w1], [w2, -w1, 0]];
       K^2 = w w^T - t^2 I */
    const double K[9] = {0.0, w3, -w2, -w3, 0.0, w1, w2, -w1, 0.0};
    for (int a = 0; a < 3; a++)
        for (int b = 0; b < 3; b++) {
            const double k2 = w[a] * w[b] - (a == b ? t2 : 0.0);
            R[3 * a + b] = (a == b ? 1.0 : 0.0) + s * K[3 * a + b] + c * k2;
        }
}

void vdsl_meepzoid_rodrigues_many(int64_t n, const double *w, double *R)
{
    for (int64_t i = 0; i < n; i++)
        vdsl_meepzoid_rodrigues(w + 3 * i, R + 9 * i);
}

int vdsl_meepzoid_colors(int N, int J)
{
    for (int m = 2;; m++) {
        int ok = 1;
        for (int j = -J; j <= J && ok; j++)
            for (int n = -N; n <= N && ok; n++)
                if (j != 0 && n != 0 && n != j && (n - j) % m == 0)
                    ok = 0;
        if (ok)
            return m;
    }
}

/* ---- geometry ------------------------------------------------------------------------------ */

typedef struct {
    int n[3];
    double h[3];
    int N, J;
    int64_t stride[3];
    double alpha[VDSL_MZ_MAX_N + 1];                               /* alpha[n], n = 1..N */
    double wt[2 * VDSL_MZ_MAX_N + 1][2 * VDSL_MZ_MAX_N + 1];       /* alpha_n / alpha_j */
    double inv[2 * VDSL_MZ_MAX_N + 1];                              /* 1 / alpha_j */
} Geo;

static double alpha_of(const Geo *g, int n)
{
    return n > 0 ? g->alpha[n] : (n < 0 ? -g->alpha[-n] : 0.0);
}

static int geo_init(Geo *g, const int32_t n[3], const double h[3], int N, int J, const double *alpha)
{
    if (N < 1 || N > VDSL_MZ_MAX_N || J < 1 || J > N)
        return VDSL_MZ_EBADARG;
    for (int d = 0; d < 3; d++) {
        if (n[d] < 1 || !(h[d] > 0.0))
            return VDSL_MZ_EBADARG;
        g->n[d] = n[d];
        g->h[d] = h[d];
    }
    g->N = N;
    g->J = J;
    g->stride[2] = 1;
    g->stride[1] = n[2];
    g->stride[0] = (int64_t)n[1] * n[2];
    g->alpha[0] = 0.0;
    for (int i = 1; i <= N; i++) {
        g->alpha[i] = alpha[i - 1];
        if (alpha[i - 1] == 0.0)
            return VDSL_MZ_EBADARG;
    }
    for (int j = -N; j <= N; j++) {
        if (j == 0)
            continue;
        g->inv[j + VDSL_MZ_MAX_N] = 1.0 / alpha_of(g, j);
        for (int m = -N; m <= N; m++)
            g->wt[j + VDSL_MZ_MAX_N][m + VDSL_MZ_MAX_N] = alpha_of(g, m) / alpha_of(g, j);
    }
    return 0;
}

/* equation (j, d) at a node whose axis-d index is x: its gradient equation sits at y = x - j */
static int valid(const Geo *g, int d, int x, int j)
{
    const int y = x - j;
    return y >= g->N && y <= g->n[d] - 1 - g->N;
}

static int64_t nnodes(const Geo *g)
{
    return (int64_t)g->n[0] * g->n[1] * g->n[2];
}

/* The equations a node averages: those with 0 < |j| <= J whose stencil fits, or where there is
   none (near the grid's corners when J < N), those with 0 < |j| <= N (docs/meepzoids.md). */
static int node_J(const Geo *g, const int idx[3])
{
    for (int d = 0; d < 3; d++)
        for (int j = -g->J; j <= g->J; j++)
            if (j != 0 && valid(g, d, idx[d], j))
                return g->J;
    return g->N;
}

/* every node must have at least one valid equation with |j| <= N */
static int check_coverage(const Geo *g)
{
    int some_without[3];
    for (int d = 0; d < 3; d++) {
        some_without[d] = 0;
        for (int x = 0; x < g->n[d]; x++) {
            int any = 0;
            for (int j = -g->N; j <= g->N; j++)
                if (j != 0 && valid(g, d, x, j))
                    any = 1;
            if (!any)
                some_without[d] = 1;
        }
    }
    return some_without[0] && some_without[1] && some_without[2] ? VDSL_MZ_ESMALL : 0;
}

/* F(X) at node p = (i0, i1, i2): eq. 11.20's right-hand side over the valid equations */
static void node_update(const Geo *g, const int idx[3], int64_t p, const double *B, const double *X,
                        double out[3])
{
    double acc0 = 0.0, acc1 = 0.0, acc2 = 0.0;
    int count = 0;
    const int Jn = node_J(g, idx);
    for (int d = 0; d < 3; d++) {
        const int64_t st = g->stride[d];
        for (int j = -Jn; j <= Jn; j++) {
            if (j == 0 || !valid(g, d, idx[d], j))
                continue;
            count++;
            const double *wt = g->wt[j + VDSL_MZ_MAX_N] + VDSL_MZ_MAX_N;
            for (int m = -g->N; m <= g->N; m++) {
                if (m == 0 || m == j)
                    continue;
                const double w = wt[m];
                const double *q = X + 3 * (p + (int64_t)(m - j) * st);
                acc0 += w * q[0];
                acc1 += w * q[1];
                acc2 += w * q[2];
            }
        }
    }
    const double r = 1.0 / (double)count;   /* count > 0: check_coverage */
    out[0] = B[3 * p] - acc0 * r;
    out[1] = B[3 * p + 1] - acc1 * r;
    out[2] = B[3 * p + 2] - acc2 * r;
}

/* ---- threads over i-planes ----------------------------------------------------------------- */

enum { JOB_RHS, JOB_COLOR, JOB_JACOBI, JOB_RESID, JOB_SC, JOB_LSRHS };

typedef struct {
    const Geo *g;
    int kind, color, ncolors;
    int i0, i1;
    const double *G, *omega, *B, *src;
    double *dst;
    double *plane_sq;   /* per i-plane sum of squared updates */
    double *sc;         /* least squares: (sin t / t, (1 - cos t) / t^2) per node */
} Job;

/* Rodrigues' two coefficients, as vdsl_meepzoid_rodrigues */
static void rodrigues_sc(const double w[3], double *s, double *c)
{
    const double t2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2];
    const double t = sqrt(t2);
    if (t < 0.05) {
        *s = 1.0 - t2 / 6.0 * (1.0 - t2 / 20.0 * (1.0 - t2 / 42.0 * (1.0 - t2 / 72.0)));
        *c = 0.5 * (1.0 - t2 / 12.0 * (1.0 - t2 / 30.0 * (1.0 - t2 / 56.0 * (1.0 - t2 / 90.0))));
    } else {
        const double sh = sin(0.5 * t) / t;
        *s = sin(t) / t;
        *c = 2.0 * sh * sh;
    }
}

/* column d of exp(K) at node y, from omega and the node's (s, c); or of G */
static void column(const Job *J, int64_t y, int d, double col[3])
{
    if (J->G) {
        for (int a = 0; a < 3; a++)
            col[a] = J->G[9 * y + 3 * d + a];
        return;
    }
    const double *w = J->omega + 3 * y;
    const double s = J->sc[2 * y], c = J->sc[2 * y + 1];
    const double t2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2];
    /* K e_d (K_ab = sum_k eps_abk w_k) and K^2 e_d = w w_d - t^2 e_d */
    double k[3];
    if (d == 0) { k[0] = 0.0; k[1] = -w[2]; k[2] = w[1]; }
    else if (d == 1) { k[0] = w[2]; k[1] = 0.0; k[2] = -w[0]; }
    else { k[0] = -w[1]; k[1] = w[0]; k[2] = 0.0; }
    for (int a = 0; a < 3; a++)
        col[a] = (a == d ? 1.0 : 0.0) + s * k[a] + c * (w[a] * w[d] - (a == d ? t2 : 0.0));
}

static void *run_job(void *arg)
{
    Job *J = (Job *)arg;
    const Geo *g = J->g;
    const int n1 = g->n[1], n2 = g->n[2];
    for (int i = J->i0; i < J->i1; i++) {
        double sq = 0.0;
        for (int jy = 0; jy < n1; jy++) {
            int k0 = 0, step = 1;
            if (J->kind == JOB_COLOR) {
                step = J->ncolors;
                k0 = ((J->color - i - jy) % step + step) % step;
            }
            for (int k = k0; k < n2; k += step) {
                const int idx[3] = {i, jy, k};
                const int64_t p = ((int64_t)i * n1 + jy) * n2 + k;
                if (J->kind == JOB_SC) {
                    rodrigues_sc(J->omega + 3 * p, &J->sc[2 * p], &J->sc[2 * p + 1]);
                    continue;
                }
                if (J->kind == JOB_LSRHS) {
                    const int64_t np_ = nnodes(g);
                    double acc[3] = {0.0, 0.0, 0.0};
                    for (int d = 0; d < 3; d++) {
                        const double ih = 0.5 / g->h[d];
                        const int up = idx[d] + 1 < g->n[d], down = idx[d] > 0;
                        double hi[3] = {0.0, 0.0, 0.0}, lo[3] = {0.0, 0.0, 0.0};
                        /* + g(p + 1/2) / h - g(p - 1/2) / h: G_d(p) cancels between two edges */
                        if (up)
                            column(J, p + g->stride[d], d, hi);
                        if (down)
                            column(J, p - g->stride[d], d, lo);
                        if (up != down) {
                            double here[3];
                            column(J, p, d, here);
                            for (int a = 0; a < 3; a++) {
                                if (up) hi[a] += here[a];
                                else lo[a] += here[a];
                            }
                        }
                        for (int a = 0; a < 3; a++)
                            acc[a] += (hi[a] - lo[a]) * ih;
                    }
                    for (int a = 0; a < 3; a++)
                        J->dst[a * np_ + p] = acc[a];
                    continue;
                }
                if (J->kind == JOB_RHS) {
                    double acc[3] = {0.0, 0.0, 0.0};
                    int count = 0;
                    const int Jn = node_J(g, idx);
                    for (int d = 0; d < 3; d++)
                        for (int j = -Jn; j <= Jn; j++) {
                            if (j == 0 || !valid(g, d, idx[d], j))
                                continue;
                            count++;
                            const int64_t y = p - (int64_t)j * g->stride[d];
                            const double f = g->h[d] * g->inv[j + VDSL_MZ_MAX_N];
                            double col[3];
                            if (J->G) {
                                for (int a = 0; a < 3; a++)
                                    col[a] = J->G[9 * y + 3 * d + a];
                            } else {
                                double R[9];
                                vdsl_meepzoid_rodrigues(J->omega + 3 * y, R);
                                for (int a = 0; a < 3; a++)
                                    col[a] = R[3 * a + d];
                            }
                            for (int a = 0; a < 3; a++)
                                acc[a] += f * col[a];
                        }
                    for (int a = 0; a < 3; a++)
                        J->dst[3 * p + a] = count ? acc[a] / (double)count : 0.0;
                    continue;
                }
                double v[3];
                node_update(g, idx, p, J->B, J->src, v);
                const double *old = J->src + 3 * p;
                const double d0 = v[0] - old[0], d1 = v[1] - old[1], d2 = v[2] - old[2];
                sq += d0 * d0 + d1 * d1 + d2 * d2;
                double *o = J->dst + 3 * p;
                if (J->kind == JOB_RESID) {
                    o[0] = d0; o[1] = d1; o[2] = d2;
                } else {   /* in place for a colour pass (dst == src), the other buffer for Jacobi */
                    o[0] = v[0]; o[1] = v[1]; o[2] = v[2];
                }
            }
        }
        if (J->plane_sq)
            J->plane_sq[i] += sq;
    }
    return NULL;
}

static void run_planes(Job proto, int threads)
{
    const int n0 = proto.g->n[0];
    int T = threads < 1 ? 1 : (threads > MZ_MAX_THREADS ? MZ_MAX_THREADS : threads);
    if (T > n0)
        T = n0;
    if (T <= 1) {
        proto.i0 = 0;
        proto.i1 = n0;
        run_job(&proto);
        return;
    }
    Job jobs[MZ_MAX_THREADS];
    pthread_t tid[MZ_MAX_THREADS];
    int started[MZ_MAX_THREADS];
    for (int t = 0; t < T; t++) {
        jobs[t] = proto;
        jobs[t].i0 = (int)((int64_t)n0 * t / T);
        jobs[t].i1 = (int)((int64_t)n0 * (t + 1) / T);
        started[t] = pthread_create(&tid[t], NULL, run_job, &jobs[t]) == 0;
        if (!started[t])
            run_job(&jobs[t]);   /* no thread: the same planes, here */
    }
    for (int t = 0; t < T; t++)
        if (started[t])
            pthread_join(tid[t], NULL);
}

/* ---- entry points -------------------------------------------------------------------------- */

/* The entry points' common start: the geometry, the caller's arguments (args_ok), the stencil's
   coverage of the grid (when `coverage`), and a cleared job over the geometry. */
static int entry_begin(Geo *g, Job *job, const int32_t n[3], const double h[3], int N, int J,
                       const double *alpha, int args_ok, int coverage)
{
    int e = geo_init(g, n, h, N, J, alpha);
    if (e)
        return e;
    if (!args_ok)
        return VDSL_MZ_EBADARG;
    if (coverage && (e = check_coverage(g)))
        return e;
    memset(job, 0, sizeof *job);
    job->g = g;
    return 0;
}

int vdsl_meepzoid_rhs(const int32_t n[3], const double h[3], int N, int J, const double *alpha,
                      const double *G, const double *omega, double *B, int threads)
{
    Geo g;
    Job job;
    int e = entry_begin(&g, &job, n, h, N, J, alpha, (G || omega) && B, 1);
    if (e)
        return e;
    job.kind = JOB_RHS;
    job.G = G;
    job.omega = omega;
    job.dst = B;
    run_planes(job, threads);
    return 0;
}

static double spread(const Geo *g)
{
    /* ||x - centre||_2 over the nodes: sum_d (nodes) h_d^2 (n_d^2 - 1) / 12 */
    double s = 0.0;
    for (int d = 0; d < 3; d++)
        s += g->h[d] * g->h[d] * ((double)g->n[d] * g->n[d] - 1.0) / 12.0;
    return sqrt(s * (double)nnodes(g));
}

int vdsl_meepzoid_iterate(const int32_t n[3], const double h[3], int N, int J, const double *alpha,
                          const double *B, double *X, double *work, int method, int iterations,
                          double tolerance, int threads, double *residuals)
{
    Geo g;
    int e = geo_init(&g, n, h, N, J, alpha);
    if (e)
        return e;
    if (!B || !X || iterations < 0 || (method == VDSL_MZ_JACOBI && !work) ||
        method < 0 || method > 2)
        return VDSL_MZ_EBADARG;
    if ((e = check_coverage(&g)))
        return e;
    double *plane_sq = (double *)malloc(sizeof(double) * (size_t)g.n[0]);
    if (!plane_sq)
        return VDSL_MZ_ENOMEM;
    const double norm = spread(&g);
    const int m = vdsl_meepzoid_colors(N, N);   /* corner nodes may use |j| up to N */
    double *cur = X, *other = work;
    int k;
    for (k = 0; k < iterations; k++) {
        memset(plane_sq, 0, sizeof(double) * (size_t)g.n[0]);
        Job job;
        memset(&job, 0, sizeof job);
        job.g = &g;
        job.B = B;
        job.plane_sq = plane_sq;
        if (method == VDSL_MZ_JACOBI) {
            job.kind = JOB_JACOBI;
            job.src = cur;
            job.dst = other;
            run_planes(job, threads);
            double *t = cur; cur = other; other = t;
        } else if (method == VDSL_MZ_MULTICOLOR) {
            job.kind = JOB_COLOR;
            job.ncolors = m;
            job.src = job.dst = cur;
            for (int c = 0; c < m; c++) {
                job.color = c;
                run_planes(job, threads);
            }
        } else {
            job.kind = JOB_COLOR;   /* one colour, storage order, one thread: plain Gauss-Seidel */
            job.ncolors = 1;
            job.color = 0;
            job.src = job.dst = cur;
            run_planes(job, 1);
        }
        double sq = 0.0;
        for (int i = 0; i < g.n[0]; i++)   /* plane order: the same sum on any thread count */
            sq += plane_sq[i];
        const double r = norm > 0.0 ? sqrt(sq) / norm : sqrt(sq);
        if (residuals)
            residuals[k] = r;
        if (r < tolerance) {
            k++;
            break;
        }
    }
    if (cur != X)
        memcpy(X, cur, sizeof(double) * 3 * (size_t)nnodes(&g));
    free(plane_sq);
    return k;
}

int vdsl_meepzoid_residual(const int32_t n[3], const double h[3], int N, int J, const double *alpha,
                           const double *B, const double *X, double *out, int threads)
{
    Geo g;
    Job job;
    int e = entry_begin(&g, &job, n, h, N, J, alpha, B && X && out, 1);
    if (e)
        return e;
    job.kind = JOB_RESID;
    job.B = B;
    job.src = X;
    job.dst = out;
    run_planes(job, threads);
    return 0;
}

int vdsl_meepzoid_ls_rhs(const int32_t n[3], const double h[3], const double *G, const double *omega,
                         double *rhs, int threads)
{
    Geo g;
    Job job;
    const double one = 0.5;
    int e = entry_begin(&g, &job, n, h, 1, 1, &one, (G || omega) && rhs, 0);
    if (e)
        return e;
    job.G = G;
    job.omega = omega;
    double *sc = NULL;
    if (!G) {
        sc = (double *)malloc(sizeof(double) * 2 * (size_t)nnodes(&g));
        if (!sc)
            return VDSL_MZ_ENOMEM;
        job.sc = sc;
        job.kind = JOB_SC;
        run_planes(job, threads);
    }
    job.kind = JOB_LSRHS;
    job.dst = rhs;
    run_planes(job, threads);
    free(sc);
    return 0;
}
