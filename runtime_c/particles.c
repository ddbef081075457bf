/* Particle-driven stamping (seed 4.6); see particles.h and docs/particles.md. */
#define _POSIX_C_SOURCE 200809L
#include "particles.h"

#include <pthread.h>
#include <stdlib.h>
#include <string.h>

#define REGION_LOG2 5                 /* regions of 32^3 samples: the unit of work and binning */
#define REGION (1 << REGION_LOG2)
#define BATCH 4096                    /* template points per call */
#define MAX_THREADS 64
#define VALUE_MAX ((vdsl_grid_real)1e30)

typedef vdsl_grid_real real;

int64_t vdsl_particle_stamp_size(void) { return (int64_t)sizeof(vdsl_particle_stamp); }

typedef struct job {
    vdsl_grid *g;
    const vdsl_frustum *fr;
    vdsl_batch_fn tmpl;
    const vdsl_particle_stamp *ps;
    int64_t n[3];                     /* grid samples per axis */
    int64_t r[3];                     /* regions per axis */
    int64_t nregions;
    int fresh;                        /* no block allocated before: skip the lookups */
    int64_t *start;                   /* nregions + 1: offsets into list */
    int32_t *list;                    /* particle indices, region by region, in index order */
    int64_t *order;                   /* the non-empty regions, ascending */
    int64_t nonempty;
    /* scheduling: next region to take, next to commit (in order) */
    int64_t next_take, next_commit;
    struct rslot **pending;           /* per region (in order): its finished buffer, or NULL */
    pthread_mutex_t lock;
    pthread_cond_t committed;
    int err;
    /* template mask (particles.h): its cells' inverse size, and for max (min) a value no sample
     * of the grid is below (above) during the stamp, when one is known */
    real mask_inv[3];
    real *mask_abs;                   /* per cell: min |T| (0 unless L > 0 or H < 0) */
    uint8_t *mask_zero;               /* per cell: T == 0 (L == H == 0) */
    int mask_blend;                   /* 1 add, 2 max, 3 min (with a known floor/ceiling), else 0 */
    int has_floor;                    /* background and grid values all finite, within +-1e30 */
    real floor_v, ceil_v;
} job;

static int64_t clamp64(double v, int64_t lo, int64_t hi)
{
    if (!(v > (double)lo)) return lo;   /* NaN -> lo */
    if (v > (double)hi) return hi;
    return (int64_t)v;
}

/* Cell coordinates of a splatted point (the same arithmetic for its range and its weights);
 * 0 behind a frustum's camera. */
static int splat_cell(const job *J, int64_t p, real *c)
{
    const vdsl_grid_header *h = &J->g->h;
    const real *P = J->ps->pos + 3 * p;
    int d;
    if (J->fr) {
        const vdsl_frustum *f = J->fr;
        const real s = f->n[0] * (P[0] - f->eye[0]) + f->n[1] * (P[1] - f->eye[1]) +
                       f->n[2] * (P[2] - f->eye[2]);
        if (!(s > 0)) return 0;
        vdsl_frustum_world_to_cell(f, P[0], P[1], P[2], c);
    } else {
        for (d = 0; d < 3; d++)
            c[d] = (P[d] - h->origin[d]) * h->inv_voxel_size[d];
    }
    return 1;
}

/* Sample index range [a0, a1) of particle p on each axis; 0 if it touches no sample. Samples
 * sit at cell coordinate i + 1/2; a bound [clo, chi] in cell coordinates covers
 * ceil(clo - 1/2) .. floor(chi - 1/2). The bound is widened by 1e-3 cell against rounding in
 * the corner transforms (the template itself decides what is written). */
static int particle_range(const job *J, int64_t p, int64_t *a0, int64_t *a1)
{
    const vdsl_particle_stamp *ps = J->ps;
    const vdsl_grid_header *h = &J->g->h;
    const real *P = ps->pos + 3 * p;
    double clo[3], chi[3];
    int d;
    if (ps->splat) {
        real c[3];
        if (!splat_cell(J, p, c)) return 0;
        for (d = 0; d < 3; d++) {
            /* the 8 samples around c: floor(c - 1/2) and the next */
            const real b = VDSL_FLOOR(c[d] - (real)0.5);
            if (!(b > (real)-1e9 && b < (real)1e9)) return 0;
            a0[d] = clamp64((double)b, 0, J->n[d]);
            a1[d] = clamp64((double)b + 2, 0, J->n[d]);
            if (a0[d] >= a1[d]) return 0;
        }
        return 1;
    }
    {
        const real s = ps->scale ? ps->scale[p] : (real)1;
        const real *R = ps->rot ? ps->rot + 9 * p : NULL;
        double wlo[3] = {1e300, 1e300, 1e300}, whi[3] = {-1e300, -1e300, -1e300};
        double lo[3], hi[3];
        int corner;
        if (!(s > 0) || !(s < 1e30)) return 0;
        for (d = 0; d < 3; d++) {
            lo[d] = (double)ps->support_lo[d] - (double)ps->pad / s;
            hi[d] = (double)ps->support_hi[d] + (double)ps->pad / s;
            if (!(lo[d] <= hi[d])) return 0;
        }
        for (corner = 0; corner < 8; corner++) {
            const double y[3] = {corner & 1 ? hi[0] : lo[0], corner & 2 ? hi[1] : lo[1],
                                 corner & 4 ? hi[2] : lo[2]};
            for (d = 0; d < 3; d++) {
                const double w = (double)P[d] + (double)s * (R ? R[3 * d] * y[0] + R[3 * d + 1] * y[1] +
                                                                     R[3 * d + 2] * y[2] : y[d]);
                if (w < wlo[d]) wlo[d] = w;
                if (w > whi[d]) whi[d] = w;
            }
        }
        if (!J->fr) {
            for (d = 0; d < 3; d++) {
                clo[d] = (wlo[d] - h->origin[d]) * h->inv_voxel_size[d];
                chi[d] = (whi[d] - h->origin[d]) * h->inv_voxel_size[d];
            }
        } else {
            /* frustum: eq. 4.5's cells of the world box. Its perspective image (u, v) is the
             * hull of the corners' images when the whole box is in front of the camera;
             * distance ranges from the box's nearest point to its farthest corner. */
            const vdsl_frustum *f = J->fr;
            double smin = 1e300, near2 = 0, far2 = 0;
            for (corner = 0; corner < 8; corner++) {
                const double x[3] = {corner & 1 ? whi[0] : wlo[0], corner & 2 ? whi[1] : wlo[1],
                                     corner & 4 ? whi[2] : wlo[2]};
                double s2 = 0, dd = 0;
                for (d = 0; d < 3; d++) {
                    s2 += f->n[d] * (x[d] - f->eye[d]);
                    dd += (x[d] - f->eye[d]) * (x[d] - f->eye[d]);
                }
                if (s2 < smin) smin = s2;
                if (dd > far2) far2 = dd;
            }
            for (d = 0; d < 3; d++) {
                const double e = f->eye[d];
                const double q = e < wlo[d] ? wlo[d] - e : (e > whi[d] ? e - whi[d] : 0);
                near2 += q * q;
            }
            clo[2] = (sqrt(near2) - f->dnear) * f->inv_depth * f->res[2];
            chi[2] = (sqrt(far2) - f->dnear) * f->inv_depth * f->res[2];
            if (smin > 0) {
                clo[0] = clo[1] = 1e300;
                chi[0] = chi[1] = -1e300;
                for (corner = 0; corner < 8; corner++) {
                    real c[3];
                    vdsl_frustum_world_to_cell(f, (real)(corner & 1 ? whi[0] : wlo[0]),
                                               (real)(corner & 2 ? whi[1] : wlo[1]),
                                               (real)(corner & 4 ? whi[2] : wlo[2]), c);
                    for (d = 0; d < 2; d++) {
                        if (c[d] < clo[d]) clo[d] = c[d];
                        if (c[d] > chi[d]) chi[d] = c[d];
                    }
                }
            } else {
                clo[0] = clo[1] = -1e300;   /* reaches behind the eye's plane: every column */
                chi[0] = chi[1] = 1e300;
            }
        }
        for (d = 0; d < 3; d++) {
            const double e = 1e-3;
            double u = clo[d] - 0.5 - e, v = chi[d] - 0.5 + e;
            double fu, fv;
            if (!(u == u) || !(v == v)) return 0;
            if (u < -1e15) u = -1e15;
            if (v > 1e15) v = 1e15;
            fu = (double)(int64_t)u;
            if (fu < u) fu += 1;          /* ceil */
            fv = (double)(int64_t)v;
            if (fv > v) fv -= 1;          /* floor */
            a0[d] = clamp64(fu, 0, J->n[d]);
            a1[d] = clamp64(fv + 1, 0, J->n[d]);
            if (a0[d] >= a1[d]) return 0;
        }
        return 1;
    }
}

/* ---- binning ------------------------------------------------------------------------------ */
typedef struct bin_arg {
    job *J;
    int64_t p0, p1;
    int64_t *count;                   /* nregions: this thread's incidences per region */
    int64_t touching;
} bin_arg;

static void for_regions(const job *J, const int64_t *a0, const int64_t *a1, int64_t *r0, int64_t *r1)
{
    int d;
    for (d = 0; d < 3; d++) {
        r0[d] = a0[d] >> REGION_LOG2;
        r1[d] = ((a1[d] - 1) >> REGION_LOG2) + 1;
    }
    (void)J;
}

static void *bin_count(void *arg)
{
    bin_arg *B = (bin_arg *)arg;
    const job *J = B->J;
    int64_t p, a0[3], a1[3], r0[3], r1[3], x, y, z;
    for (p = B->p0; p < B->p1; p++) {
        if (!particle_range(J, p, a0, a1))
            continue;
        B->touching++;
        for_regions(J, a0, a1, r0, r1);
        for (z = r0[2]; z < r1[2]; z++)
            for (y = r0[1]; y < r1[1]; y++)
                for (x = r0[0]; x < r1[0]; x++)
                    B->count[x + J->r[0] * (y + J->r[1] * z)]++;
    }
    return NULL;
}

static void *bin_fill(void *arg)
{
    bin_arg *B = (bin_arg *)arg;   /* count now holds this thread's write cursor per region */
    const job *J = B->J;
    int64_t p, a0[3], a1[3], r0[3], r1[3], x, y, z;
    for (p = B->p0; p < B->p1; p++) {
        if (!particle_range(J, p, a0, a1))
            continue;
        for_regions(J, a0, a1, r0, r1);
        for (z = r0[2]; z < r1[2]; z++)
            for (y = r0[1]; y < r1[1]; y++)
                for (x = r0[0]; x < r1[0]; x++)
                    J->list[B->count[x + J->r[0] * (y + J->r[1] * z)]++] = (int32_t)p;
    }
    return NULL;
}

/* ---- one region ------------------------------------------------------------------------- */
#define NSLOT 4                       /* region buffers per thread: finished regions wait in
                                       * them for their turn to commit while the thread goes on */
/* fn(&bins[t]) for t < T, bins[t] on a thread of its own (bins[0] on this one); a thread that
   cannot start runs here, so the result never depends on how many did. */
static void fan_out(void *(*fn)(void *), bin_arg *bins, int T)
{
    pthread_t tid[MAX_THREADS];
    int started[MAX_THREADS];
    int t;
    for (t = 1; t < T; t++)
        started[t] = pthread_create(&tid[t], NULL, fn, &bins[t]) == 0;
    for (t = 1; t < T; t++)
        if (!started[t]) fn(&bins[t]);
    fn(&bins[0]);
    for (t = 1; t < T; t++)
        if (started[t]) pthread_join(tid[t], NULL);
}

typedef struct rslot {
    real *buf;
    uint8_t *state;
    int32_t *touched;
    int32_t ntouched;
    int32_t busy;                     /* computed, waiting to be committed */
    int32_t *gblock;
    int64_t base[3];
} rslot;

typedef struct worker {
    job *J;
    int lb, nb;                       /* log2 block, blocks per region edge */
    int64_t B3;
    real *buf;                        /* region samples, block by block (grid block layout) */
    uint8_t *state;                   /* per block: 0 untouched, 1 loaded, 2 loaded + changed */
    int32_t *touched;                 /* blocks loaded in this region */
    int32_t ntouched;
    int32_t *gblock;                  /* per block: the grid's block number or -1 (sparse) */
    int64_t base[3];                  /* the region's first sample */
    /* template batch */
    real *xyz, *out, *mult;
    int32_t *off;
    int32_t nbatch;
    int64_t evaluated, changed, replaced;
    rslot slot[NSLOT];
} worker;

static real finite_or(worker *W, real v, real bg)
{
    if (v <= VALUE_MAX && v >= -VALUE_MAX) return v;
    W->replaced++;
    if (v != v) return bg;
    return v > 0 ? VALUE_MAX : -VALUE_MAX;
}

/* Make block q of the region hold the grid's values (lazily, on first touch). */
static void load_block(worker *W, int32_t q)
{
    const vdsl_grid *g = W->J->g;
    const vdsl_grid_header *h = &g->h;
    real *dst = W->buf + (int64_t)q * W->B3;
    const real bg = h->background[0];
    int64_t e;
    W->state[q] = 1;
    W->touched[W->ntouched++] = q;
    if (h->kind == VDSL_GRID_DENSE) {
        /* dense grids never move their payload, and regions are disjoint: read directly */
        const int nb = W->nb, lb = W->lb, B = 1 << lb;
        const int64_t bi = W->base[0] + ((q % nb) << lb), bj = W->base[1] + (((q / nb) % nb) << lb),
                      bk = W->base[2] + ((q / nb / nb) << lb);
        int li, lj, lk;
        for (lk = 0; lk < B; lk++)
            for (lj = 0; lj < B; lj++)
                for (li = 0; li < B; li++) {
                    const int64_t i = bi + li, j = bj + lj, k = bk + lk;
                    dst[li | (lj << lb) | (lk << (2 * lb))] =
                        (i < h->nx && j < h->ny && k < h->nz) ? g->data[i + (int64_t)h->nx * (j + (int64_t)h->ny * k)] : bg;
                }
        return;
    }
    if (W->gblock[q] < 0) {
        for (e = 0; e < W->B3; e++)
            dst[e] = bg;
    }
    /* allocated blocks were copied in at the start of the region, under the lock */
}

/* One blend over the batch: the blend is chosen once per batch, not per sample (the same
 * operations per sample as vdsl_blend1). */
#define FLUSH_LOOP(BLEND_EXPR)                                                                  \
    for (e = 0; e < W->nbatch; e++) {                                                           \
        const int32_t o = W->off[e];                                                            \
        real v = W->mult[e] * W->out[e], old, nv;                                               \
        if (band > 0 && !(v < band && v > -band))                                               \
            continue;                                                                           \
        v = finite_or(W, v, bg);                                                                \
        old = W->buf[o];                                                                        \
        nv = finite_or(W, (BLEND_EXPR), bg);                                                    \
        if (nv != old) {                                                                        \
            W->buf[o] = nv;                                                                     \
            W->state[o >> shift] = 2;                                                           \
            W->changed++;                                                                       \
        }                                                                                       \
    }

static void flush(worker *W)
{
    const job *J = W->J;
    const vdsl_particle_stamp *ps = J->ps;
    const real bg = J->g->h.background[0];
    const int blend = ps->blend;
    const real alpha = ps->alpha, band = ps->band;
    const int shift = 3 * W->lb;
    int32_t e;
    if (W->nbatch == 0)
        return;
    J->tmpl(W->nbatch, W->xyz, W->out);
    W->evaluated += W->nbatch;
    switch (blend) {
    case VDSL_BLEND_ADD: FLUSH_LOOP(old + v) break;
    case VDSL_BLEND_REPLACE: FLUSH_LOOP(v) break;
    case VDSL_BLEND_MAX: FLUSH_LOOP(v > old ? v : old) break;
    case VDSL_BLEND_MIN: FLUSH_LOOP(v < old ? v : old) break;
    default: FLUSH_LOOP(vdsl_blend1(blend, alpha, old, v)) break;
    }
    W->nbatch = 0;
}
#undef FLUSH_LOOP

static int32_t buf_offset(const worker *W, int64_t li, int64_t lj, int64_t lk)
{
    const int lb = W->lb;
    const int64_t m = ((int64_t)1 << lb) - 1;
    const int32_t q = (int32_t)((li >> lb) + W->nb * ((lj >> lb) + W->nb * (lk >> lb)));
    return (int32_t)(q * W->B3 + ((li & m) | ((lj & m) << lb) | ((lk & m) << (2 * lb))));
}

static void touch(worker *W, int32_t o)
{
    const int32_t q = o >> (3 * W->lb);
    if (!W->state[q])
        load_block(W, q);
}

/* The mask test (particles.h) of one sample in mask cell `cell` (-1: none) of a particle whose
 * values are v = mult * T: 1 when v provably leaves the grid unchanged. fl(mult * T) lies
 * between fl(mult * L) and fl(mult * H) (rounding is monotone), so |v| >= fl(|mult| * A) with A
 * = min |T| over the cell, and v <= fl(mult * H) (mult >= 0) or fl(mult * L) (mult < 0). */
typedef struct mask_test {
    real amult;                       /* |mult| */
    const real *bound;                /* H or L: the bound giving v's maximum (max) / minimum (min) */
    real bmult;
} mask_test;

static inline int masked_out(const job *J, const mask_test *M, int64_t cell)
{
    const vdsl_particle_stamp *ps = J->ps;
    if (cell < 0)
        return 0;
    if (ps->band > 0 && M->amult * J->mask_abs[cell] >= ps->band)
        return 1;     /* outside the band: never written */
    switch (J->mask_blend) {
    case 1: return J->mask_zero[cell];                           /* g + 0 == g */
    case 2: return M->bmult * M->bound[cell] <= J->floor_v;     /* max(g, v) == g */
    case 3: return M->bmult * M->bound[cell] >= J->ceil_v;      /* min(g, v) == g */
    default: return 0;
    }
}

static void mask_setup(const job *J, mask_test *M, real mult)
{
    const vdsl_particle_stamp *ps = J->ps;
    M->amult = mult < 0 ? -mult : mult;
    M->bmult = mult;
    if (J->mask_blend == 2)
        M->bound = mult >= 0 ? ps->mask_hi : ps->mask_lo;
    else
        M->bound = mult >= 0 ? ps->mask_lo : ps->mask_hi;
}

static int64_t mask_axis(const job *J, int d, real y)
{
    const real t = (y - J->ps->mask_box_lo[d]) * J->mask_inv[d];
    if (!(t >= 0 && t < (real)J->ps->mask_n[d]))
        return -1;
    return (int64_t)t;
}

static int64_t mask_cell(const job *J, const real *y)
{
    const int32_t *n = J->ps->mask_n;
    const int64_t a = mask_axis(J, 0, y[0]), b = mask_axis(J, 1, y[1]), c = mask_axis(J, 2, y[2]);
    if (a < 0 || b < 0 || c < 0)
        return -1;
    return a + n[0] * (b + (int64_t)n[1] * c);
}

/* The sample y (its position in the particle's frame, already at W->xyz[nbatch]) at buffer
   offset o: outside the support box [ylo, yhi] nothing; else its block is touched (every
   sample of the box, so blocks are allocated in the same order with or without the mask) and,
   unless the mask proves it leaves the grid unchanged, it joins the batch. */
static inline void admit(worker *W, const job *J, const mask_test *M, int use_mask, const real *y,
                         const real *ylo, const real *yhi, int32_t o, real mult)
{
    if (!(y[0] >= ylo[0] && y[0] <= yhi[0] && y[1] >= ylo[1] && y[1] <= yhi[1] &&
          y[2] >= ylo[2] && y[2] <= yhi[2]))
        return;
    touch(W, o);
    if (use_mask && masked_out(J, M, mask_cell(J, y)))
        return;
    W->off[W->nbatch] = o;
    W->mult[W->nbatch] = mult;
    if (++W->nbatch == BATCH)
        flush(W);
}

static void stamp_particle(worker *W, int64_t p, const int64_t *c0, const int64_t *c1)
{
    const job *J = W->J;
    const vdsl_particle_stamp *ps = J->ps;
    const vdsl_grid_header *h = &J->g->h;
    const real *P = ps->pos + 3 * p;
    const real s = ps->scale ? ps->scale[p] : (real)1;
    const real inv_s = (real)1 / s;
    const real *R = ps->rot ? ps->rot + 9 * p : NULL;
    const real w = ps->weight ? ps->weight[p] : (real)1;
    const real mult = ps->value_power != 0 ? w * s : w;
    const real padl = ps->pad * inv_s;
    const int use_mask = ps->mask_lo && mult <= VALUE_MAX && mult >= -VALUE_MAX;
    real ylo[3], yhi[3];
    int64_t i, j, k;
    mask_test M;
    mask_setup(J, &M, mult);
    for (i = 0; i < 3; i++) {
        ylo[i] = ps->support_lo[i] - padl;
        yhi[i] = ps->support_hi[i] + padl;
    }
    if (!J->fr) {
        /* rectangular grids: x, d = x - p and each term of R^T d depend on one index, so they
         * are computed once per row, column and slice (the same operations in the same order
         * as per sample: the same bits), and so are the buffer offsets and, without a
         * rotation, y, its box test and its mask cell */
        const int lb = W->lb;
        const int32_t m = (1 << lb) - 1;
        real t[3][3][REGION], yy[3][REGION];
        int32_t off[3][REGION];
        int64_t mc[3][REGION];
        uint8_t ok[3][REGION];
        int64_t nax[3];
        int d, e;
        for (d = 0; d < 3; d++) {
            nax[d] = c1[d] - c0[d];
            for (e = 0; e < nax[d]; e++) {
                const int64_t ii = c0[d] + e;
                const int32_t li = (int32_t)(ii - W->base[d]);
                const real x = h->origin[d] + ((real)ii + (real)0.5) * h->voxel_size[d];
                const real dd = x - P[d];
                const int32_t blk = li >> lb, loc = li & m;
                if (R) {
                    t[d][0][e] = R[3 * d] * dd;       /* the terms R[3d + c] * d_d of y_c */
                    t[d][1][e] = R[3 * d + 1] * dd;
                    t[d][2][e] = R[3 * d + 2] * dd;
                } else {
                    yy[d][e] = dd * inv_s;
                    ok[d][e] = yy[d][e] >= ylo[d] && yy[d][e] <= yhi[d];
                    mc[d][e] = use_mask ? mask_axis(J, d, yy[d][e]) : -1;
                }
                off[d][e] = (d == 0 ? blk * (int32_t)W->B3 + loc
                             : d == 1 ? W->nb * blk * (int32_t)W->B3 + (loc << lb)
                                      : W->nb * W->nb * blk * (int32_t)W->B3 + (loc << (2 * lb)));
            }
        }
        if (!R) {
            /* no rotation: y, its box test and its mask cell are per axis. The box test holds
             * on one run [i0, i1) of each row (y_x is monotone in i); the row's blocks are
             * touched in order at the run's start and each block boundary, which loads them in
             * the order the per-sample touches did (the first touch decides it) */
            const int32_t *mn = ps->mask_n;
            int64_t i0 = 0, i1;
            while (i0 < nax[0] && !ok[0][i0]) i0++;
            i1 = i0;
            while (i1 < nax[0] && ok[0][i1]) i1++;
            for (i = i1; i < nax[0]; i++)
                if (ok[0][i])
                    i1 = -1;             /* not one run (cannot happen): per sample below */
            for (k = 0; k < nax[2]; k++)
                for (j = 0; j < nax[1]; j++) {
                    const int32_t ojk = off[1][j] + off[2][k];
                    const real *rowa = NULL;
                    const uint8_t *rowz = NULL;
                    const real *rowb = NULL;
                    if (!(ok[1][j] && ok[2][k]))
                        continue;
                    if (use_mask && mc[1][j] >= 0 && mc[2][k] >= 0) {
                        const int64_t rc = mn[0] * (mc[1][j] + (int64_t)mn[1] * mc[2][k]);
                        rowa = J->mask_abs + rc;
                        rowz = J->mask_zero + rc;
                        rowb = M.bound + rc;
                    }
                    if (i1 >= 0) {
                        for (i = i0; i < i1; i++)
                            if (i == i0 || ((c0[0] + i - W->base[0]) & m) == 0)
                                touch(W, ojk + off[0][i]);
                    }
                    for (i = 0; i < nax[0]; i++) {
                        real *y;
                        int64_t c;
                        if (!ok[0][i])
                            continue;
                        if (i1 < 0)
                            touch(W, ojk + off[0][i]);
                        c = mc[0][i];
                        if (rowa && c >= 0) {
                            if (ps->band > 0 && M.amult * rowa[c] >= ps->band)
                                continue;
                            if (J->mask_blend == 1 ? rowz[c]
                                : J->mask_blend == 2 ? M.bmult * rowb[c] <= J->floor_v
                                : J->mask_blend == 3 ? M.bmult * rowb[c] >= J->ceil_v : 0)
                                continue;
                        }
                        y = W->xyz + 3 * W->nbatch;
                        y[0] = yy[0][i];
                        y[1] = yy[1][j];
                        y[2] = yy[2][k];
                        W->off[W->nbatch] = ojk + off[0][i];
                        W->mult[W->nbatch] = mult;
                        if (++W->nbatch == BATCH)
                            flush(W);
                    }
                }
            return;
        }
        for (k = 0; k < nax[2]; k++)
            for (j = 0; j < nax[1]; j++) {
                const int32_t ojk = off[1][j] + off[2][k];
                for (i = 0; i < nax[0]; i++) {
                    real *y = W->xyz + 3 * W->nbatch;
                    /* R^T d / s, summed in the per-sample order */
                    y[0] = (t[0][0][i] + t[1][0][j] + t[2][0][k]) * inv_s;
                    y[1] = (t[0][1][i] + t[1][1][j] + t[2][1][k]) * inv_s;
                    y[2] = (t[0][2][i] + t[1][2][j] + t[2][2][k]) * inv_s;
                    admit(W, J, &M, use_mask, y, ylo, yhi, ojk + off[0][i], mult);
                }
            }
        return;
    }
    for (k = c0[2]; k < c1[2]; k++)
        for (j = c0[1]; j < c1[1]; j++)
            for (i = c0[0]; i < c1[0]; i++) {
                real x[3], d[3], *y;
                vdsl_frustum_cell_to_world(J->fr, (real)i + (real)0.5, (real)j + (real)0.5,
                                           (real)k + (real)0.5, x);
                d[0] = x[0] - P[0];
                d[1] = x[1] - P[1];
                d[2] = x[2] - P[2];
                y = W->xyz + 3 * W->nbatch;
                if (R) {   /* R^T d / s */
                    y[0] = (R[0] * d[0] + R[3] * d[1] + R[6] * d[2]) * inv_s;
                    y[1] = (R[1] * d[0] + R[4] * d[1] + R[7] * d[2]) * inv_s;
                    y[2] = (R[2] * d[0] + R[5] * d[1] + R[8] * d[2]) * inv_s;
                } else {
                    y[0] = d[0] * inv_s;
                    y[1] = d[1] * inv_s;
                    y[2] = d[2] * inv_s;
                }
                /* a particle's stamp region is its (padded) support box in its own frame */
                admit(W, J, &M, use_mask, y, ylo, yhi,
                      buf_offset(W, i - W->base[0], j - W->base[1], k - W->base[2]), mult);
            }
}

static void splat_particle(worker *W, int64_t p, const int64_t *c0, const int64_t *c1)
{
    const job *J = W->J;
    const vdsl_particle_stamp *ps = J->ps;
    const vdsl_grid_header *h = &J->g->h;
    const real amount = (ps->weight ? ps->weight[p] : (real)1) * ps->value_scale;
    const real bg = h->background[0];
    real c[3], f[3];
    int64_t b[3], i, j, k;
    int d;
    if (!splat_cell(J, p, c))
        return;
    for (d = 0; d < 3; d++) {
        const real t = c[d] - (real)0.5;
        const real fl = VDSL_FLOOR(t);
        b[d] = (int64_t)fl;
        f[d] = t - fl;
    }
    for (k = c0[2]; k < c1[2]; k++)
        for (j = c0[1]; j < c1[1]; j++)
            for (i = c0[0]; i < c1[0]; i++) {
                const real wx = i == b[0] ? (real)1 - f[0] : f[0];
                const real wy = j == b[1] ? (real)1 - f[1] : f[1];
                const real wz = k == b[2] ? (real)1 - f[2] : f[2];
                const int32_t o = buf_offset(W, i - W->base[0], j - W->base[1], k - W->base[2]);
                real v, old, nv;
                touch(W, o);
                v = finite_or(W, amount * (wx * wy * wz), bg);
                old = W->buf[o];
                nv = finite_or(W, vdsl_blend1(ps->blend, ps->alpha, old, v), bg);
                if (nv != old) {
                    W->buf[o] = nv;
                    W->state[o >> (3 * W->lb)] = 2;
                    W->changed++;
                }
            }
}

static void region_coords(const job *J, int64_t r, int64_t *base)
{
    base[0] = (r % J->r[0]) << REGION_LOG2;
    base[1] = ((r / J->r[0]) % J->r[1]) << REGION_LOG2;
    base[2] = (r / J->r[0] / J->r[1]) << REGION_LOG2;
}

static void do_region(worker *W, int64_t r)
{
    job *J = W->J;
    vdsl_grid *g = J->g;
    const vdsl_grid_header *h = &g->h;
    const int lb = W->lb, nb = W->nb;
    const int64_t B = (int64_t)1 << lb;
    int64_t e, q;
    region_coords(J, r, W->base);
    W->ntouched = 0;
    if (h->kind != VDSL_GRID_DENSE && J->fresh) {
        for (q = 0; q < (int64_t)nb * nb * nb; q++)
            W->gblock[q] = -1;
    } else if (h->kind != VDSL_GRID_DENSE) {
        /* which blocks exist: only this region's commit can change that, so it is stable */
        int any = 0;
        pthread_mutex_lock(&J->lock);
        for (q = 0; q < (int64_t)nb * nb * nb; q++) {
            const int64_t bi = (W->base[0] >> lb) + q % nb, bj = (W->base[1] >> lb) + (q / nb) % nb,
                          bk = (W->base[2] >> lb) + q / nb / nb;
            int err = 0;
            int32_t bn = -1;
            if (bi < h->bx && bj < h->by && bk < h->bz)
                bn = vdsl_grid_block_find(g, bi, bj, bk, 0, &err);
            W->gblock[q] = bn;
            if (bn >= 0) {
                memcpy(W->buf + q * W->B3, g->data + ((int64_t)bn << (3 * lb)), (size_t)W->B3 * sizeof(real));
                any = 1;
            }
        }
        pthread_mutex_unlock(&J->lock);
        (void)any;
    }
    for (e = J->start[r]; e < J->start[r + 1]; e++) {
        const int64_t p = J->list[e];
        int64_t a0[3], a1[3];
        int d, empty = 0;
        particle_range(J, p, a0, a1);
        for (d = 0; d < 3; d++) {
            if (a0[d] < W->base[d]) a0[d] = W->base[d];
            if (a1[d] > W->base[d] + REGION) a1[d] = W->base[d] + REGION;
            if (a0[d] >= a1[d]) empty = 1;
        }
        if (empty)
            continue;
        if (J->ps->splat)
            splat_particle(W, p, a0, a1);
        else
            stamp_particle(W, p, a0, a1);
    }
    flush(W);
    (void)B;
}

static void commit_region(job *J, rslot *S)
{
    vdsl_grid *g = J->g;
    const vdsl_grid_header *h = &g->h;
    const int lb = h->log2_block, nb = 1 << (REGION_LOG2 - lb);
    const int64_t B3 = (int64_t)1 << (3 * lb);
    const int64_t B = (int64_t)1 << lb;
    int32_t t;
    for (t = 0; t < S->ntouched; t++) {
        const int32_t q = S->touched[t];
        const int64_t bi = (S->base[0] >> lb) + q % nb, bj = (S->base[1] >> lb) + (q / nb) % nb,
                      bk = (S->base[2] >> lb) + q / nb / nb;
        const real *src = S->buf + (int64_t)q * B3;
        const int changed = S->state[q] == 2;
        S->state[q] = 0;
        if (!changed || J->err)
            continue;
        if (h->kind == VDSL_GRID_DENSE) {
            int64_t li, lj, lk;
            for (lk = 0; lk < B; lk++)
                for (lj = 0; lj < B; lj++)
                    for (li = 0; li < B; li++) {
                        const int64_t i = (bi << lb) + li, j = (bj << lb) + lj, k = (bk << lb) + lk;
                        if (i < h->nx && j < h->ny && k < h->nz)
                            g->data[i + (int64_t)h->nx * (j + (int64_t)h->ny * k)] =
                                src[li | (lj << lb) | (lk << (2 * lb))];
                    }
        } else {
            int err = 0;
            const int32_t bn = vdsl_grid_block_find(g, bi, bj, bk, 1, &err);
            if (bn < 0) {
                J->err = err ? err : VDSL_ERR_NOMEM;
                continue;
            }
            memcpy(g->data + ((int64_t)bn << (3 * lb)), src, (size_t)B3 * sizeof(real));
        }
    }
}

static void *work(void *arg)
{
    worker *W = (worker *)arg;
    job *J = W->J;
    for (;;) {
        int64_t seq = -1;
        rslot *S = NULL;
        int k;
        pthread_mutex_lock(&J->lock);
        for (;;) {
            if (J->next_take >= J->nonempty || J->err)
                break;
            for (k = 0; k < NSLOT && !S; k++)
                if (!W->slot[k].busy)
                    S = &W->slot[k];
            if (S) {
                seq = J->next_take++;
                break;
            }
            pthread_cond_wait(&J->committed, &J->lock);   /* all buffers wait: one frees */
        }
        pthread_mutex_unlock(&J->lock);
        if (seq < 0)
            break;
        W->buf = S->buf;
        W->state = S->state;
        W->touched = S->touched;
        W->gblock = S->gblock;
        do_region(W, J->order[seq]);
        S->ntouched = W->ntouched;
        S->base[0] = W->base[0];
        S->base[1] = W->base[1];
        S->base[2] = W->base[2];
        /* commit in region order (the payload layout is then the same on any thread count):
         * whoever finishes the next region commits it and every finished one after it */
        pthread_mutex_lock(&J->lock);
        S->busy = 1;
        J->pending[seq] = S;
        while (J->next_commit < J->nonempty && J->pending[J->next_commit]) {
            rslot *C = J->pending[J->next_commit];
            commit_region(J, C);
            C->busy = 0;
            J->pending[J->next_commit++] = NULL;
        }
        pthread_cond_broadcast(&J->committed);
        pthread_mutex_unlock(&J->lock);
    }
    return NULL;
}

static void free_worker(worker *W)
{
    int k;
    for (k = 0; k < NSLOT; k++) {
        free(W->slot[k].buf); free(W->slot[k].state); free(W->slot[k].touched); free(W->slot[k].gblock);
    }
    free(W->xyz); free(W->out); free(W->mult); free(W->off);
}

static int init_worker(worker *W, job *J)
{
    const int lb = J->g->h.log2_block;
    const int64_t nblk = (int64_t)1 << (3 * (REGION_LOG2 - lb));
    int k, bad = 0;
    memset(W, 0, sizeof *W);
    W->J = J;
    W->lb = lb;
    W->nb = 1 << (REGION_LOG2 - lb);
    W->B3 = (int64_t)1 << (3 * lb);
    for (k = 0; k < NSLOT; k++) {
        rslot *S = &W->slot[k];
        S->buf = (real *)malloc((size_t)REGION * REGION * REGION * sizeof(real));
        S->state = (uint8_t *)calloc((size_t)nblk, 1);
        S->touched = (int32_t *)malloc((size_t)nblk * sizeof(int32_t));
        S->gblock = (int32_t *)malloc((size_t)nblk * sizeof(int32_t));
        bad |= !S->buf || !S->state || !S->touched || !S->gblock;
    }
    W->xyz = (real *)malloc((size_t)3 * BATCH * sizeof(real));
    W->out = (real *)malloc((size_t)BATCH * sizeof(real));
    W->mult = (real *)malloc((size_t)BATCH * sizeof(real));
    W->off = (int32_t *)malloc((size_t)BATCH * sizeof(int32_t));
    if (bad || !W->xyz || !W->out || !W->mult || !W->off) {
        free_worker(W);
        return VDSL_ERR_NOMEM;
    }
    return VDSL_OK;
}
int vdsl_particles_stamp(vdsl_grid *g, const vdsl_frustum *frustum, vdsl_batch_fn tmpl,
                         const vdsl_particle_stamp *ps, int64_t *stats)
{
    job J;
    vdsl_grid_header *h = &g->h;
    int T, t, d, err = VDSL_OK;
    int64_t total = 0, r, touching = 0, regions = 0;
    int64_t *counts = NULL;
    bin_arg bins[MAX_THREADS];
    worker W[MAX_THREADS];
    pthread_t tid[MAX_THREADS];
    int started[MAX_THREADS];
    if (stats)
        stats[0] = stats[1] = stats[2] = stats[3] = 0;
    if (!ps || ps->n < 0 || ps->n > 0x7fffffff || h->channels != 1 || (!tmpl && !ps->splat) ||
        ps->blend < VDSL_BLEND_ADD || ps->blend > VDSL_BLEND_ALPHA || h->log2_block > REGION_LOG2)
        return VDSL_ERR_ARG;
    if (ps->n == 0)
        return VDSL_OK;
    memset(&J, 0, sizeof J);
    J.g = g;
    J.fr = frustum;
    J.tmpl = tmpl;
    J.ps = ps;
    J.n[0] = h->nx; J.n[1] = h->ny; J.n[2] = h->nz;
    for (d = 0; d < 3; d++)
        J.r[d] = (J.n[d] + REGION - 1) >> REGION_LOG2;
    J.nregions = J.r[0] * J.r[1] * J.r[2];
    J.fresh = h->kind != VDSL_GRID_DENSE && h->nblocks == 0;
    T = ps->threads < 1 ? 1 : (ps->threads > MAX_THREADS ? MAX_THREADS : ps->threads);
    if ((int64_t)T > ps->n) T = (int)ps->n;
    if (ps->mask_lo) {
        if (!ps->mask_hi || ps->splat)
            return VDSL_ERR_ARG;
        for (d = 0; d < 3; d++) {
            if (ps->mask_n[d] < 1 || !(ps->mask_box_hi[d] > ps->mask_box_lo[d]))
                return VDSL_ERR_ARG;
            J.mask_inv[d] = (real)ps->mask_n[d] / (ps->mask_box_hi[d] - ps->mask_box_lo[d]);
        }
        {
            /* the blend rules need every value the stamp meets to be finite (finite_or would
             * rewrite a NaN or an overflow even under v = 0); max never lowers a sample (min
             * never raises one): every value it meets is at least the lowest of the background
             * and the grid's values (at most the highest) */
            const real bg = h->background[0];
            int64_t e2, len = J.fresh ? 0 : (int64_t)h->data_len;
            J.has_floor = bg <= VALUE_MAX && bg >= -VALUE_MAX;
            J.floor_v = J.ceil_v = bg;
            for (e2 = 0; e2 < len && J.has_floor; e2++) {
                const real v = g->data[e2];
                if (!(v <= VALUE_MAX && v >= -VALUE_MAX)) J.has_floor = 0;
                if (v < J.floor_v) J.floor_v = v;
                if (v > J.ceil_v) J.ceil_v = v;
            }
        }
        J.mask_blend = !J.has_floor ? 0 : ps->blend == VDSL_BLEND_ADD ? 1
                       : ps->blend == VDSL_BLEND_MAX ? 2 : ps->blend == VDSL_BLEND_MIN ? 3 : 0;
        {
            const int64_t nc = (int64_t)ps->mask_n[0] * ps->mask_n[1] * ps->mask_n[2];
            int64_t c;
            J.mask_abs = (real *)malloc((size_t)nc * sizeof(real));
            J.mask_zero = (uint8_t *)malloc((size_t)nc);
            if (!J.mask_abs || !J.mask_zero) {
                free(J.mask_abs); free(J.mask_zero);
                return VDSL_ERR_NOMEM;
            }
            for (c = 0; c < nc; c++) {
                const real L = ps->mask_lo[c], H = ps->mask_hi[c];
                J.mask_abs[c] = L > 0 && L <= VALUE_MAX ? L : (H < 0 && H >= -VALUE_MAX ? -H : 0);
                J.mask_zero[c] = L == 0 && H == 0;
            }
        }
    }

    /* 1. count incidences per (thread chunk, region); 2. offsets in (region, chunk) order so
     * that each region lists its particles in index order; 3. fill */
    counts = (int64_t *)calloc((size_t)T * (size_t)J.nregions, sizeof(int64_t));
    J.start = (int64_t *)calloc((size_t)J.nregions + 1, sizeof(int64_t));
    if (!counts || !J.start) {
        free(counts); free(J.start); free(J.mask_abs); free(J.mask_zero);
        return VDSL_ERR_NOMEM;
    }
    for (t = 0; t < T; t++) {
        bins[t].J = &J;
        bins[t].p0 = ps->n * t / T;
        bins[t].p1 = ps->n * (t + 1) / T;
        bins[t].count = counts + (int64_t)t * J.nregions;
        bins[t].touching = 0;
    }
    fan_out(bin_count, bins, T);
    for (r = 0; r < J.nregions; r++) {
        J.start[r] = total;
        for (t = 0; t < T; t++) {
            const int64_t c = bins[t].count[r];
            bins[t].count[r] = total;
            total += c;
        }
        if (J.start[r] != total)
            regions++;
    }
    J.start[J.nregions] = total;
    for (t = 0; t < T; t++)
        touching += bins[t].touching;
    J.list = (int32_t *)malloc((size_t)(total > 0 ? total : 1) * sizeof(int32_t));
    J.order = (int64_t *)malloc((size_t)(regions > 0 ? regions : 1) * sizeof(int64_t));
    if (!J.list || !J.order) {
        free(counts); free(J.start); free(J.list); free(J.order); free(J.mask_abs); free(J.mask_zero);
        return VDSL_ERR_NOMEM;
    }
    fan_out(bin_fill, bins, T);
    free(counts);
    for (r = 0, J.nonempty = 0; r < J.nregions; r++)
        if (J.start[r + 1] > J.start[r])
            J.order[J.nonempty++] = r;
    J.pending = (rslot **)calloc((size_t)(J.nonempty > 0 ? J.nonempty : 1), sizeof(rslot *));
    if (!J.pending) {
        free(J.start); free(J.list); free(J.order); free(J.mask_abs); free(J.mask_zero);
        return VDSL_ERR_NOMEM;
    }

    /* stamp the regions */
    pthread_mutex_init(&J.lock, NULL);
    pthread_cond_init(&J.committed, NULL);
    if (T > J.nonempty) T = J.nonempty > 0 ? (int)J.nonempty : 1;
    for (t = 0; t < T; t++)
        if (init_worker(&W[t], &J) != VDSL_OK) {
            T = t;
            err = VDSL_ERR_NOMEM;
            break;
        }
    if (T > 0 && err == VDSL_OK) {
        for (t = 1; t < T; t++)
            started[t] = pthread_create(&tid[t], NULL, work, &W[t]) == 0;
        work(&W[0]);
        for (t = 1; t < T; t++)
            if (started[t]) pthread_join(tid[t], NULL);
    }
    for (t = 0; t < T; t++) {
        if (stats) {
            stats[0] += W[t].evaluated;
            stats[1] += W[t].changed;
        }
        vdsl_grid_count_replaced(W[t].replaced);
        free_worker(&W[t]);
    }
    if (stats) {
        stats[2] = touching;
        stats[3] = J.nonempty;
    }
    pthread_cond_destroy(&J.committed);
    pthread_mutex_destroy(&J.lock);
    free(J.start); free(J.list); free(J.order); free(J.pending);
    free(J.mask_abs); free(J.mask_zero);
    return err ? err : J.err;
}
