/* Host-side grid implementation (C99, libm only). See grid.h and docs/grids.md. */
#include "grid.h"
#include "particles.h"

#include <stdlib.h>
#include <string.h>

/* The rule (docs/stability.md): no NaN or Inf is ever written into a grid, and stored values
 * stay within +-VDSL_GRID_VALUE_MAX = 1e30 (the marcher's density cap), so that interpolation
 * and finite differences (differences of values, divided by the voxel size) cannot overflow
 * either.  A stamped field value or blend result that is NaN becomes the channel's background;
 * one beyond +-1e30 (Inf included) becomes +-1e30; every replacement is counted (process-wide,
 * read with vdsl_grid_nonfinite_replaced).  vdsl_grid_set refuses such values (VDSL_ERR_ARG)
 * and vdsl_grid_create such a background. */
#define VDSL_GRID_VALUE_MAX ((vdsl_grid_real)1e30)
static int64_t g_nonfinite_replaced = 0;

int64_t vdsl_grid_nonfinite_replaced(void) { return g_nonfinite_replaced; }

static int is_finite_real(vdsl_grid_real v) { return v <= VDSL_GRID_VALUE_MAX && v >= -VDSL_GRID_VALUE_MAX; }

static vdsl_grid_real finite_or(vdsl_grid_real v, vdsl_grid_real bg)
{
    if (is_finite_real(v)) return v;
    g_nonfinite_replaced++;
    if (v != v) return bg;
    return v > 0 ? VDSL_GRID_VALUE_MAX : -VDSL_GRID_VALUE_MAX;
}

/* layout checks: the header must have no implicit padding so that OpenCL sees the same bytes */
typedef char vdsl_header_size_check[(sizeof(vdsl_grid_header) ==
                                     4 * 8 + 16 * 4 + 16 * sizeof(vdsl_grid_real)) ? 1 : -1];
typedef char vdsl_frustum_size_check[(sizeof(vdsl_frustum) == 24 * sizeof(vdsl_grid_real)) ? 1 : -1];

static int ilog2_pow2(int v)
{
    int l = 0;
    if (v < 2 || v > 32 || (v & (v - 1)))
        return -1;
    while ((1 << l) < v)
        l++;
    return l;
}

static int grow(void **p, int64_t *cap, int64_t need, size_t elem)
{
    int64_t nc;
    void *q;
    if (need <= *cap)
        return VDSL_OK;
    nc = *cap > 0 ? *cap : 64;
    while (nc < need)
        nc = nc + nc / 2 + 64;
    q = realloc(*p, (size_t)nc * elem);
    if (!q)
        return VDSL_ERR_NOMEM;
    *p = q;
    *cap = nc;
    return VDSL_OK;
}

vdsl_grid *vdsl_grid_create(int kind, int32_t nx, int32_t ny, int32_t nz, int channels,
                            int block, int tile, const vdsl_grid_real *background,
                            const vdsl_grid_real *origin, const vdsl_grid_real *voxel_size)
{
    vdsl_grid *g;
    vdsl_grid_header *h;
    int lb, lt = 0, c;
    if (nx <= 0 || ny <= 0 || nz <= 0 || (channels != 1 && channels != 4))
        return NULL;
    if (kind != VDSL_GRID_DENSE && kind != VDSL_GRID_SPARSE1 && kind != VDSL_GRID_SPARSE2)
        return NULL;
    lb = ilog2_pow2(block);
    if (lb < 0)
        return NULL;
    if (kind == VDSL_GRID_SPARSE2) {
        lt = ilog2_pow2(tile ? tile : block);
        if (lt < 0)
            return NULL;
    }
    g = (vdsl_grid *)calloc(1, sizeof(vdsl_grid));
    if (!g)
        return NULL;
    h = &g->h;
    h->kind = kind;
    h->channels = channels;
    h->log2_block = lb;
    h->log2_tile = lt;
    h->nx = nx; h->ny = ny; h->nz = nz;
    h->nvoxels = (int64_t)nx * ny * nz;
    h->bx = (int32_t)(((int64_t)nx + block - 1) >> lb);
    h->by = (int32_t)(((int64_t)ny + block - 1) >> lb);
    h->bz = (int32_t)(((int64_t)nz + block - 1) >> lb);
    for (c = 0; c < 4; c++) {
        h->background[c] = background ? background[c < channels ? c : 0] : 0;
        if (!is_finite_real(h->background[c])) {
            free(g);
            return NULL;
        }
    }
    for (c = 0; c < 3; c++) {
        h->origin[c] = origin ? origin[c] : 0;
        h->voxel_size[c] = voxel_size ? voxel_size[c] : 1;
        h->inv_voxel_size[c] = (vdsl_grid_real)1 / h->voxel_size[c];
        if (!(h->voxel_size[c] > 0)) {
            free(g);
            return NULL;
        }
    }
    if (kind == VDSL_GRID_DENSE) {
        const int64_t n = h->nvoxels * channels;
        int64_t e;
        if (grow((void **)&g->data, &g->data_cap, n, sizeof(vdsl_grid_real)) != VDSL_OK) {
            free(g);
            return NULL;
        }
        for (e = 0; e < n; e++)
            g->data[e] = h->background[e % channels];
        h->data_len = n;
        h->ntop = 0;
        h->nblocks = 0;
        return g;
    }
    if (kind == VDSL_GRID_SPARSE1) {
        h->ntop = (int64_t)h->bx * h->by * h->bz;
        if (h->ntop > ((int64_t)1 << 40) ||
            grow((void **)&g->index, &g->index_cap, h->ntop, sizeof(int32_t)) != VDSL_OK) {
            free(g);
            return NULL;
        }
        memset(g->index, 0xff, (size_t)h->ntop * sizeof(int32_t)); /* all -1 */
        h->index_len = h->ntop;
        return g;
    }
    {
        /* two-level: tile slot 0 is the shared empty tile (all entries 0) and data block 0 the
         * shared background block, so every top entry and every tile entry is a valid slot and
         * a lookup is a fixed chain of loads with no empty tests (docs/grids.md) */
        const int32_t t = 1 << lt;
        const int64_t T3 = (int64_t)1 << (3 * lt), nb = ((int64_t)1 << (3 * lb)) * channels;
        int64_t e;
        h->tx = (h->bx + t - 1) >> lt;
        h->ty = (h->by + t - 1) >> lt;
        h->tz = (h->bz + t - 1) >> lt;
        h->ntop = (int64_t)h->tx * h->ty * h->tz;
        if (h->ntop > ((int64_t)1 << 40) ||
            grow((void **)&g->index, &g->index_cap, h->ntop + T3, sizeof(int32_t)) != VDSL_OK ||
            grow((void **)&g->data, &g->data_cap, nb, sizeof(vdsl_grid_real)) != VDSL_OK) {
            free(g->index);
            free(g->data);
            free(g);
            return NULL;
        }
        memset(g->index, 0, (size_t)(h->ntop + T3) * sizeof(int32_t));
        h->index_len = h->ntop + T3;
        for (e = 0; e < nb; e++)
            g->data[e] = h->background[e % channels];
        h->data_len = nb;
        return g;
    }
}

void vdsl_grid_destroy(vdsl_grid *g)
{
    if (!g)
        return;
    free(g->index);
    free(g->data);
    free(g->block_coords);
    free(g);
}

/* Slot in index holding block (bi,bj,bk)'s number; -1 if its tile is unallocated and alloc=0
 * (two-level: the shared empty tile is never written, so a tile is allocated first). */
static int64_t block_slot(vdsl_grid *g, int64_t bi, int64_t bj, int64_t bk, int alloc, int *err)
{
    vdsl_grid_header *h = &g->h;
    if (h->kind == VDSL_GRID_SPARSE1)
        return bi + (int64_t)h->bx * (bj + (int64_t)h->by * bk);
    {
        const int32_t lt = h->log2_tile;
        const int64_t tm = ((int64_t)1 << lt) - 1, T3 = (int64_t)1 << (3 * lt);
        const int64_t top = (bi >> lt) + (int64_t)h->tx * ((bj >> lt) + (int64_t)h->ty * (bk >> lt));
        int32_t t = g->index[top];
        if (t == 0) {
            if (!alloc)
                return -1;
            if (h->ntiles == 0x7fffffff ||
                grow((void **)&g->index, &g->index_cap, h->index_len + T3, sizeof(int32_t)) != VDSL_OK) {
                *err = VDSL_ERR_NOMEM;
                return -1;
            }
            memset(g->index + h->index_len, 0, (size_t)T3 * sizeof(int32_t));
            h->index_len += T3;
            t = g->index[top] = ++h->ntiles; /* slots 1..ntiles; 0 is the empty tile */
        }
        return h->ntop + ((int64_t)t << (3 * lt)) + ((bi & tm) | ((bj & tm) << lt) | ((bk & tm) << (2 * lt)));
    }
}

/* Block number of (bi,bj,bk), allocating it (filled with background) when alloc; -1 if absent. */
static int32_t block_get(vdsl_grid *g, int64_t bi, int64_t bj, int64_t bk, int alloc, int *err)
{
    vdsl_grid_header *h = &g->h;
    const int64_t slot = block_slot(g, bi, bj, bk, alloc, err);
    int64_t B3, n, e;
    int32_t b;
    const int32_t empty = h->kind == VDSL_GRID_SPARSE2 ? 0 : -1; /* two-level: block 0 = background */
    if (slot < 0)
        return -1;
    b = g->index[slot];
    if (b != empty)
        return b;
    if (!alloc)
        return -1;
    B3 = (int64_t)1 << (3 * h->log2_block);
    n = B3 * h->channels;
    if (h->nblocks >= 0x7fffffff - (empty == 0) ||
        grow((void **)&g->data, &g->data_cap, h->data_len + n, sizeof(vdsl_grid_real)) != VDSL_OK ||
        grow((void **)&g->block_coords, &g->coords_cap, 3 * ((int64_t)h->nblocks + 1), sizeof(int32_t)) != VDSL_OK) {
        *err = VDSL_ERR_NOMEM;
        return -1;
    }
    for (e = 0; e < n; e++)
        g->data[h->data_len + e] = h->background[e % h->channels];
    h->data_len += n;
    /* block_coords[q] is the q-th allocated block; its data block is q (one-level) or q + 1
     * (two-level, after the background block) */
    g->block_coords[3 * (int64_t)h->nblocks] = (int32_t)bi;
    g->block_coords[3 * (int64_t)h->nblocks + 1] = (int32_t)bj;
    g->block_coords[3 * (int64_t)h->nblocks + 2] = (int32_t)bk;
    b = h->nblocks++ + (empty == 0);
    g->index[slot] = b;
    return b;
}

/* For particles.c (particle stamping commits its regions through the same allocator). */
int32_t vdsl_grid_block_find(vdsl_grid *g, int64_t bi, int64_t bj, int64_t bk, int alloc, int *err)
{
    return block_get(g, bi, bj, bk, alloc, err);
}

void vdsl_grid_count_replaced(int64_t n) { g_nonfinite_replaced += n; }

int vdsl_grid_set(vdsl_grid *g, int64_t i, int64_t j, int64_t k, const vdsl_grid_real *value)
{
    vdsl_grid_header *h = &g->h;
    int64_t o;
    int c, err = VDSL_OK;
    if ((uint64_t)i >= (uint64_t)h->nx || (uint64_t)j >= (uint64_t)h->ny || (uint64_t)k >= (uint64_t)h->nz)
        return VDSL_ERR_RANGE;
    for (c = 0; c < h->channels; c++)
        if (!is_finite_real(value[c]))
            return VDSL_ERR_ARG;
    if (h->kind != VDSL_GRID_DENSE) {
        const int lb = h->log2_block;
        if (block_get(g, i >> lb, j >> lb, k >> lb, 1, &err) < 0)
            return err ? err : VDSL_ERR_NOMEM;
    }
    o = vdsl_grid_offset(h, g->index, i, j, k);
    for (c = 0; c < h->channels; c++)
        g->data[o + c] = value[c];
    return VDSL_OK;
}

int vdsl_grid_get(const vdsl_grid *g, int64_t i, int64_t j, int64_t k, vdsl_grid_real *value)
{
    const vdsl_grid_header *h = &g->h;
    const int64_t o = vdsl_grid_offset(h, g->index, i, j, k);
    int c;
    for (c = 0; c < h->channels; c++)
        value[c] = o < 0 ? h->background[c] : g->data[o + c];
    return ((uint64_t)i >= (uint64_t)h->nx || (uint64_t)j >= (uint64_t)h->ny || (uint64_t)k >= (uint64_t)h->nz)
               ? VDSL_ERR_RANGE : VDSL_OK;
}

int64_t vdsl_grid_set_many(vdsl_grid *g, int64_t n, const int64_t *ijk, const vdsl_grid_real *values)
{
    int64_t p, failed = 0;
    for (p = 0; p < n; p++)
        if (vdsl_grid_set(g, ijk[3 * p], ijk[3 * p + 1], ijk[3 * p + 2], values + p * g->h.channels) != VDSL_OK)
            failed++;
    return failed;
}

void vdsl_grid_get_many(const vdsl_grid *g, int64_t n, const int64_t *ijk, vdsl_grid_real *values)
{
    int64_t p;
    for (p = 0; p < n; p++)
        vdsl_grid_get(g, ijk[3 * p], ijk[3 * p + 1], ijk[3 * p + 2], values + p * g->h.channels);
}

int vdsl_grid_sample_many(const vdsl_grid *g, const vdsl_frustum *frustum, int64_t n,
                          const vdsl_grid_real *xyz, int order, int boundary, vdsl_grid_real *out)
{
    int64_t p;
    const int ch = g->h.channels;
    if (order < 1 || order > VDSL_MAX_INTERP_ORDER)
        return VDSL_ERR_ARG;
    for (p = 0; p < n; p++) {
        if (frustum)
            vdsl_frustum_sample(frustum, &g->h, g->index, g->data, xyz[3 * p], xyz[3 * p + 1],
                                xyz[3 * p + 2], order, boundary, out + p * ch);
        else
            vdsl_grid_sample(&g->h, g->index, g->data, xyz[3 * p], xyz[3 * p + 1], xyz[3 * p + 2],
                             order, boundary, out + p * ch);
    }
    return VDSL_OK;
}

int vdsl_grid_gradient_many(const vdsl_grid *g, int64_t n, const vdsl_grid_real *xyz, int fd_order,
                            int order, int boundary, vdsl_grid_real *out)
{
    int64_t p;
    const int ch = g->h.channels;
    if (order < 1 || order > VDSL_MAX_INTERP_ORDER || fd_order < 1 || fd_order > VDSL_MAX_FD_ORDER)
        return VDSL_ERR_ARG;
    for (p = 0; p < n; p++)
        vdsl_grid_gradient(&g->h, g->index, g->data, xyz[3 * p], xyz[3 * p + 1], xyz[3 * p + 2],
                           fd_order, order, boundary, out + p * 3 * ch);
    return VDSL_OK;
}

int vdsl_frustum_gradient_many(const vdsl_grid *g, const vdsl_frustum *frustum, int64_t n,
                               const vdsl_grid_real *xyz, int fd_order, int order, int boundary,
                               vdsl_grid_real *out)
{
    int64_t p;
    const int ch = g->h.channels;
    if (!frustum || order < 1 || order > VDSL_MAX_INTERP_ORDER || fd_order < 1 ||
        fd_order > VDSL_MAX_FD_ORDER)
        return VDSL_ERR_ARG;
    for (p = 0; p < n; p++)
        vdsl_frustum_gradient(frustum, &g->h, g->index, g->data, xyz[3 * p], xyz[3 * p + 1],
                              xyz[3 * p + 2], fd_order, order, boundary, out + p * 3 * ch);
    return VDSL_OK;
}

/* --------------------------------------------------------------------------------------------
 * stamping */
typedef struct stamp_ctx {
    vdsl_grid *g;
    const vdsl_frustum *fr;
    vdsl_batch_fn field;
    vdsl_interval_fn interval;
    int blend;
    vdsl_grid_real alpha;
    int64_t v0[3], v1[3];     /* voxel range [v0, v1) of samples inside the box */
    vdsl_grid_real lo[3], hi[3];   /* the box (frustum grids test each sample) */
    vdsl_grid_real *xyz, *vals;    /* per-block buffers */
    int64_t *offs;
    int err;
} stamp_ctx;

static vdsl_grid_real sample_pos(const stamp_ctx *s, int axis, int64_t i)
{
    const vdsl_grid_header *h = &s->g->h;
    return h->origin[axis] + ((vdsl_grid_real)i + (vdsl_grid_real)0.5) * h->voxel_size[axis];
}

/* Voxel range of block b clipped to the stamp range; returns 0 if empty. */
static int block_range(const stamp_ctx *s, const int64_t *b, int64_t *a0, int64_t *a1)
{
    const int lb = s->g->h.log2_block;
    int d;
    for (d = 0; d < 3; d++) {
        a0[d] = b[d] << lb;
        a1[d] = (b[d] + 1) << lb;
        if (a0[d] < s->v0[d]) a0[d] = s->v0[d];
        if (a1[d] > s->v1[d]) a1[d] = s->v1[d];
        if (a0[d] >= a1[d])
            return 0;
    }
    return 1;
}

/* Element offset of voxel (i,j,k) in block number bn (sparse) or dense. */
static int64_t voxel_off(const vdsl_grid *g, int32_t bn, int64_t i, int64_t j, int64_t k)
{
    const vdsl_grid_header *h = &g->h;
    if (h->kind == VDSL_GRID_DENSE)
        return (i + (int64_t)h->nx * (j + (int64_t)h->ny * k)) * h->channels;
    {
        const int lb = h->log2_block;
        const int64_t m = ((int64_t)1 << lb) - 1;
        return (((int64_t)bn << (3 * lb)) + ((i & m) | ((j & m) << lb) | ((k & m) << (2 * lb)))) * h->channels;
    }
}

/* Blend a constant into the part of block b inside the range, allocating it if needed. */
static void const_block(stamp_ctx *s, const int64_t *b, const vdsl_grid_real *cval, int alloc)
{
    vdsl_grid *g = s->g;
    const int ch = g->h.channels;
    int64_t a0[3], a1[3], i, j, k;
    int32_t bn = 0;
    int c;
    if (!block_range(s, b, a0, a1))
        return;
    if (g->h.kind != VDSL_GRID_DENSE) {
        bn = block_get(g, b[0], b[1], b[2], alloc, &s->err);
        if (bn < 0)
            return;
    }
    for (k = a0[2]; k < a1[2]; k++)
        for (j = a0[1]; j < a1[1]; j++)
            for (i = a0[0]; i < a1[0]; i++) {
                vdsl_grid_real *p;
                if (s->fr) {
                    vdsl_grid_real w[3];
                    vdsl_frustum_cell_to_world(s->fr, (vdsl_grid_real)i + (vdsl_grid_real)0.5,
                                               (vdsl_grid_real)j + (vdsl_grid_real)0.5,
                                               (vdsl_grid_real)k + (vdsl_grid_real)0.5, w);
                    if (!(w[0] >= s->lo[0] && w[0] <= s->hi[0] && w[1] >= s->lo[1] && w[1] <= s->hi[1] &&
                          w[2] >= s->lo[2] && w[2] <= s->hi[2]))
                        continue;
                }
                p = g->data + voxel_off(g, bn, i, j, k);
                for (c = 0; c < ch; c++)
                    p[c] = finite_or(vdsl_blend1(s->blend, s->alpha, p[c], cval[c]), g->h.background[c]);
            }
}

/* Evaluate the field over the part of block b inside the range and blend it in. */
static void eval_block(stamp_ctx *s, const int64_t *b)
{
    vdsl_grid *g = s->g;
    const vdsl_grid_header *h = &g->h;
    const int ch = h->channels;
    int64_t a0[3], a1[3], i, j, k, n = 0, p;
    int32_t bn = 0;
    int c;
    if (!block_range(s, b, a0, a1))
        return;
    for (k = a0[2]; k < a1[2]; k++)
        for (j = a0[1]; j < a1[1]; j++)
            for (i = a0[0]; i < a1[0]; i++) {
                vdsl_grid_real *x = s->xyz + 3 * n;
                if (s->fr) {
                    vdsl_frustum_cell_to_world(s->fr, (vdsl_grid_real)i + (vdsl_grid_real)0.5,
                                               (vdsl_grid_real)j + (vdsl_grid_real)0.5,
                                               (vdsl_grid_real)k + (vdsl_grid_real)0.5, x);
                    if (!(x[0] >= s->lo[0] && x[0] <= s->hi[0] && x[1] >= s->lo[1] && x[1] <= s->hi[1] &&
                          x[2] >= s->lo[2] && x[2] <= s->hi[2]))
                        continue;
                } else {
                    x[0] = sample_pos(s, 0, i);
                    x[1] = sample_pos(s, 1, j);
                    x[2] = sample_pos(s, 2, k);
                }
                s->offs[n] = voxel_off(g, 0, i, j, k); /* dense: absolute; sparse: within block */
                n++;
            }
    if (n == 0)
        return;
    s->field(n, s->xyz, s->vals);
    for (p = 0; p < n * ch; p++)
        s->vals[p] = finite_or(s->vals[p], h->background[p % ch]);
    if (h->kind == VDSL_GRID_DENSE) {
        bn = 0;
    } else {
        bn = block_get(g, b[0], b[1], b[2], 0, &s->err);
        if (bn < 0) {
            /* unallocated: allocate only if some blended value differs from the background */
            int keep = 0;
            for (p = 0; p < n && !keep; p++)
                for (c = 0; c < ch; c++) {
                    const vdsl_grid_real bg = h->background[c];
                    if (vdsl_blend1(s->blend, s->alpha, bg, s->vals[p * ch + c]) != bg) {
                        keep = 1;
                        break;
                    }
                }
            if (!keep)
                return;
            bn = block_get(g, b[0], b[1], b[2], 1, &s->err);
            if (bn < 0)
                return;
        }
    }
    {
        vdsl_grid_real *base = g->data;
        if (h->kind != VDSL_GRID_DENSE)
            base += ((int64_t)bn << (3 * h->log2_block)) * ch;
        for (p = 0; p < n; p++) {
            vdsl_grid_real *d = base + s->offs[p];
            for (c = 0; c < ch; c++)
                d[c] = finite_or(vdsl_blend1(s->blend, s->alpha, d[c], s->vals[p * ch + c]), h->background[c]);
        }
    }
}

static int blend_is_identity(const stamp_ctx *s, const vdsl_grid_real *cval)
{
    int c;
    for (c = 0; c < s->g->h.channels; c++) {
        switch (s->blend) {
        case VDSL_BLEND_ADD: if (cval[c] != 0) return 0; break;
        case VDSL_BLEND_ALPHA: if (s->alpha != 1) return 0; break;
        default: return 0;
        }
    }
    return 1;
}

static void stamp_region(stamp_ctx *s, const int64_t *b0, const int64_t *b1)
{
    vdsl_grid *g = s->g;
    const vdsl_grid_header *h = &g->h;
    const int ch = h->channels;
    const int lb = h->log2_block;
    int64_t a0[3], a1[3], vol = 1;
    int d, c;
    if (s->err)
        return;
    for (d = 0; d < 3; d++) {
        a0[d] = b0[d] << lb;
        a1[d] = b1[d] << lb;
        if (a0[d] < s->v0[d]) a0[d] = s->v0[d];
        if (a1[d] > s->v1[d]) a1[d] = s->v1[d];
        if (a0[d] >= a1[d])
            return;
        vol *= b1[d] - b0[d];
    }
    if (s->interval && !s->fr) {
        vdsl_grid_real lo[3], hi[3], bounds[2 * VDSL_MAX_CHANNELS];
        int constant = 1;
        for (d = 0; d < 3; d++) {
            lo[d] = sample_pos(s, d, a0[d]);
            hi[d] = sample_pos(s, d, a1[d] - 1);
        }
        s->interval(lo, hi, bounds);
        for (c = 0; c < ch; c++)
            if (!(bounds[2 * c] == bounds[2 * c + 1]))
                constant = 0;
        if (constant) {
            vdsl_grid_real cval[VDSL_MAX_CHANNELS];
            int noop_on_bg = 1;
            int64_t b[3];
            for (c = 0; c < ch; c++) {
                cval[c] = bounds[2 * c];
                if (vdsl_blend1(s->blend, s->alpha, h->background[c], cval[c]) != h->background[c])
                    noop_on_bg = 0;
            }
            if (blend_is_identity(s, cval))
                return;
            if (noop_on_bg && h->kind != VDSL_GRID_DENSE) {
                /* only allocated blocks change: walk whichever is smaller */
                if ((int64_t)h->nblocks < vol) {
                    int64_t q;
                    const int64_t nb = h->nblocks;
                    for (q = 0; q < nb; q++) {
                        const int32_t *bc = g->block_coords + 3 * q;
                        if (bc[0] >= b0[0] && bc[0] < b1[0] && bc[1] >= b0[1] && bc[1] < b1[1] &&
                            bc[2] >= b0[2] && bc[2] < b1[2]) {
                            b[0] = bc[0]; b[1] = bc[1]; b[2] = bc[2];
                            const_block(s, b, cval, 0);
                        }
                    }
                    return;
                }
                for (b[2] = b0[2]; b[2] < b1[2]; b[2]++)
                    for (b[1] = b0[1]; b[1] < b1[1]; b[1]++)
                        for (b[0] = b0[0]; b[0] < b1[0]; b[0]++)
                            const_block(s, b, cval, 0);
                return;
            }
            for (b[2] = b0[2]; b[2] < b1[2]; b[2]++)
                for (b[1] = b0[1]; b[1] < b1[1]; b[1]++)
                    for (b[0] = b0[0]; b[0] < b1[0]; b[0]++)
                        const_block(s, b, cval, 1);
            return;
        }
    }
    if (vol == 1) {
        eval_block(s, b0);
        return;
    }
    {
        /* split the longest axis (in blocks) */
        int64_t m0[3], m1[3];
        int ax = 0;
        for (d = 1; d < 3; d++)
            if (b1[d] - b0[d] > b1[ax] - b0[ax])
                ax = d;
        for (d = 0; d < 3; d++) {
            m0[d] = b1[d];
            m1[d] = b0[d];
        }
        m0[ax] = m1[ax] = b0[ax] + (b1[ax] - b0[ax]) / 2;
        stamp_region(s, b0, m0);
        stamp_region(s, m1, b1);
    }
}

static int64_t ceil_index(vdsl_grid_real c)
{
    /* smallest i with i + 1/2 >= c, clamped to a sane range */
    double u = (double)c - 0.5;
    if (!(u > -4.0e9)) u = -4.0e9;
    if (u > 4.0e9) u = 4.0e9;
    {
        int64_t i = (int64_t)u;
        while ((double)i < u) i++;
        while ((double)(i - 1) >= u) i--;
        return i;
    }
}

int vdsl_grid_stamp(vdsl_grid *g, const vdsl_frustum *frustum, vdsl_batch_fn field,
                    vdsl_interval_fn interval, const vdsl_grid_real *lo, const vdsl_grid_real *hi,
                    int blend, vdsl_grid_real alpha)
{
    stamp_ctx s;
    vdsl_grid_header *h = &g->h;
    const int64_t B = (int64_t)1 << h->log2_block;
    int64_t b0[3], b1[3];
    int d;
    if (!field || blend < VDSL_BLEND_ADD || blend > VDSL_BLEND_ALPHA)
        return VDSL_ERR_ARG;
    memset(&s, 0, sizeof s);
    s.g = g;
    s.fr = frustum;
    s.field = field;
    s.interval = interval;
    s.blend = blend;
    s.alpha = alpha;
    for (d = 0; d < 3; d++) {
        const int32_t n = d == 0 ? h->nx : (d == 1 ? h->ny : h->nz);
        s.lo[d] = lo[d];
        s.hi[d] = hi[d];
        if (frustum) {
            s.v0[d] = 0;
            s.v1[d] = n;
        } else {
            /* sample i is inside iff lo <= origin + (i + 1/2) vs <= hi; computed exactly as
             * sample_pos does, so the range and the positions agree */
            int64_t i0 = ceil_index((lo[d] - h->origin[d]) * h->inv_voxel_size[d]);
            int64_t i1 = ceil_index((hi[d] - h->origin[d]) * h->inv_voxel_size[d]) + 1;
            if (i0 < 0) i0 = 0;
            if (i1 > n) i1 = n;
            while (i0 < i1 && sample_pos(&s, d, i0) < lo[d]) i0++;
            while (i0 > 0 && sample_pos(&s, d, i0 - 1) >= lo[d]) i0--;
            while (i1 > i0 && sample_pos(&s, d, i1 - 1) > hi[d]) i1--;
            while (i1 < n && sample_pos(&s, d, i1) <= hi[d]) i1++;
            s.v0[d] = i0;
            s.v1[d] = i1;
        }
        if (s.v0[d] >= s.v1[d])
            return VDSL_OK;
        b0[d] = s.v0[d] >> h->log2_block;
        b1[d] = ((s.v1[d] - 1) >> h->log2_block) + 1;
    }
    s.xyz = (vdsl_grid_real *)malloc((size_t)(3 * B * B * B) * sizeof(vdsl_grid_real));
    s.vals = (vdsl_grid_real *)malloc((size_t)(h->channels * B * B * B) * sizeof(vdsl_grid_real));
    s.offs = (int64_t *)malloc((size_t)(B * B * B) * sizeof(int64_t));
    if (!s.xyz || !s.vals || !s.offs) {
        free(s.xyz); free(s.vals); free(s.offs);
        return VDSL_ERR_NOMEM;
    }
    stamp_region(&s, b0, b1);
    free(s.xyz);
    free(s.vals);
    free(s.offs);
    return s.err;
}

/* --------------------------------------------------------------------------------------------
 * frustum */
static void normalize3(vdsl_grid_real *a)
{
    const double l = sqrt((double)a[0] * a[0] + (double)a[1] * a[1] + (double)a[2] * a[2]);
    a[0] = (vdsl_grid_real)(a[0] / l);
    a[1] = (vdsl_grid_real)(a[1] / l);
    a[2] = (vdsl_grid_real)(a[2] / l);
}

void vdsl_frustum_init(vdsl_frustum *f, const vdsl_grid_real eye[3], const vdsl_grid_real view[3],
                       const vdsl_grid_real up[3], vdsl_grid_real fov_deg, vdsl_grid_real aspect,
                       vdsl_grid_real dnear, vdsl_grid_real dfar, int32_t nx, int32_t ny, int32_t nz)
{
    int d;
    vdsl_grid_real dd;
    memset(f, 0, sizeof *f);
    for (d = 0; d < 3; d++) {
        f->eye[d] = eye[d];
        f->n[d] = view[d];
        f->v[d] = up[d];
    }
    normalize3(f->n);
    dd = f->v[0] * f->n[0] + f->v[1] * f->n[1] + f->v[2] * f->n[2];
    for (d = 0; d < 3; d++)
        f->v[d] -= dd * f->n[d];
    normalize3(f->v);
    /* u = v x n (section 3.4) */
    f->u[0] = f->v[1] * f->n[2] - f->v[2] * f->n[1];
    f->u[1] = f->v[2] * f->n[0] - f->v[0] * f->n[2];
    f->u[2] = f->v[0] * f->n[1] - f->v[1] * f->n[0];
    normalize3(f->u);
    f->tan_half_fov = (vdsl_grid_real)tan((double)fov_deg * 3.14159265358979323846 / 360.0);
    f->inv_tan_half_fov = (vdsl_grid_real)1 / f->tan_half_fov;
    f->aspect = aspect;
    f->dnear = dnear;
    f->dfar = dfar;
    f->inv_depth = (vdsl_grid_real)1 / (dfar - dnear);
    f->res[0] = (vdsl_grid_real)nx;
    f->res[1] = (vdsl_grid_real)ny;
    f->res[2] = (vdsl_grid_real)nz;
}

void vdsl_frustum_world_to_cell_many(const vdsl_frustum *f, int64_t n, const vdsl_grid_real *xyz,
                                     vdsl_grid_real *out)
{
    int64_t p;
    for (p = 0; p < n; p++)
        vdsl_frustum_world_to_cell(f, xyz[3 * p], xyz[3 * p + 1], xyz[3 * p + 2], out + 3 * p);
}

void vdsl_frustum_cell_to_world_many(const vdsl_frustum *f, int64_t n, const vdsl_grid_real *cijk,
                                     vdsl_grid_real *out)
{
    int64_t p;
    for (p = 0; p < n; p++)
        vdsl_frustum_cell_to_world(f, cijk[3 * p], cijk[3 * p + 1], cijk[3 * p + 2], out + 3 * p);
}

/* --------------------------------------------------------------------------------------------
 * statistics and raw access */
int64_t vdsl_grid_bytes(const vdsl_grid *g)
{
    return (int64_t)sizeof(vdsl_grid) + g->h.index_len * (int64_t)sizeof(int32_t) +
           g->h.data_len * (int64_t)sizeof(vdsl_grid_real) + 3 * (int64_t)g->h.nblocks * (int64_t)sizeof(int32_t);
}

int64_t vdsl_grid_capacity_bytes(const vdsl_grid *g)
{
    return (int64_t)sizeof(vdsl_grid) + g->index_cap * (int64_t)sizeof(int32_t) +
           g->data_cap * (int64_t)sizeof(vdsl_grid_real) + g->coords_cap * (int64_t)sizeof(int32_t);
}

static int shrink(void **p, int64_t *cap, int64_t len, size_t elem)
{
    void *q;
    if (*cap <= len || len == 0)
        return VDSL_OK;
    q = realloc(*p, (size_t)len * elem);
    if (!q)
        return VDSL_ERR_NOMEM;
    *p = q;
    *cap = len;
    return VDSL_OK;
}

int vdsl_grid_shrink_to_fit(vdsl_grid *g)
{
    int r = shrink((void **)&g->index, &g->index_cap, g->h.index_len, sizeof(int32_t));
    r |= shrink((void **)&g->data, &g->data_cap, g->h.data_len, sizeof(vdsl_grid_real));
    r |= shrink((void **)&g->block_coords, &g->coords_cap, 3 * (int64_t)g->h.nblocks, sizeof(int32_t));
    return r ? VDSL_ERR_NOMEM : VDSL_OK;
}

double vdsl_grid_fraction_allocated(const vdsl_grid *g)
{
    if (g->h.kind == VDSL_GRID_DENSE)
        return 1.0;
    return (double)g->h.nblocks * (double)((int64_t)1 << (3 * g->h.log2_block)) / (double)g->h.nvoxels;
}

int64_t vdsl_grid_header_size(void) { return (int64_t)sizeof(vdsl_grid_header); }
int64_t vdsl_grid_frustum_size(void) { return (int64_t)sizeof(vdsl_frustum); }
int vdsl_grid_real_size(void) { return (int)sizeof(vdsl_grid_real); }
vdsl_grid_header *vdsl_grid_header_ptr(vdsl_grid *g) { return &g->h; }
int32_t *vdsl_grid_index_ptr(vdsl_grid *g) { return g->index; }
vdsl_grid_real *vdsl_grid_data_ptr(vdsl_grid *g) { return g->data; }
int32_t *vdsl_grid_block_coords_ptr(vdsl_grid *g) { return g->block_coords; }
