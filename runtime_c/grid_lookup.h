/* Grid layout and inline lookups, one source for C99 and OpenCL C (see docs/grids.md).
 *
 * A grid is three flat, pointer-free arrays that move unchanged between host and device:
 *   vdsl_grid_header  h      small POD header (sizes, transform, background)
 *   int32_t           index  block index (empty for dense grids)
 *   vdsl_grid_real         data   voxel payload, `channels` values per voxel (1 = float, 4 = RGBA)
 *
 * Kinds:
 *   VDSL_GRID_DENSE   data[(i + nx*(j + ny*k))*channels + c]
 *   VDSL_GRID_SPARSE1 index[bi + bx*(bj + by*bk)] = block number b or -1 (empty, background);
 *                     the block's B^3 voxels are data[(b*B^3 + li + B*(lj + B*lk))*channels + c]
 *                     with (bi,li) = (i >> log2_block, i & (B-1)) and likewise for j, k
 *   VDSL_GRID_SPARSE2 index[0 .. ntop) is the top level: index[ti + tx*(tj + ty*tk)] = tile
 *                     slot t, ti = bi >> log2_tile; tile t's T^3 block entries are
 *                     index[ntop + t*T^3 + (bi&(T-1)) + T*((bj&(T-1)) + T*(bk&(T-1)))], each
 *                     a data block number, then data as for SPARSE1. No -1 entries: slot 0
 *                     is a shared all-zero (empty) tile and data block 0 a shared block of
 *                     background values, so empty regions read the background through the
 *                     same loads (allocated tiles: slots 1..ntiles; blocks: 1..nblocks).
 * All voxel, block and element offsets are computed in int64_t (2750^3 = 2.1e10 voxels is
 * fine); block and tile numbers are int32 (at most 2^31-1 of each).
 *
 * Sample positions: voxel (i,j,k) is a cell; its sample sits at the cell CENTRE
 *   x_ijk = origin + (i + 1/2, j + 1/2, k + 1/2) * voxel_size
 * so `origin` is the world position of the grid's lower-left-back corner and the grid covers
 * [origin, origin + n*voxel_size). The continuous "cell coordinate" is c = (x - origin)/voxel_size
 * (stored as a multiply by inv_voxel_size); sample i sits at c = i + 1/2.
 *
 * Floating point: every multiply-add is an explicit fma and there are no divisions, so C and
 * OpenCL give bit-identical results whatever the contraction settings.
 *
 * Build with -DVDSL_GRID_DOUBLE for a float64 variant (vdsl_grid_real = double) used by the tests;
 * the OpenCL kernels use the default float build.
 */
#ifndef VDSL_GRID_LOOKUP_H
#define VDSL_GRID_LOOKUP_H

#include "vdsl_platform.h"
#include "grid_coeffs.h"

#if defined(VDSL_GRID_DOUBLE)
  #ifdef VDSL_OPENCL
    #pragma OPENCL EXTENSION cl_khr_fp64 : enable
  #endif
  typedef double vdsl_grid_real;
  #define VDSL_FLOOR floor
  #define VDSL_FMA fma
  #define VDSL_SQRT sqrt
#else
  typedef float vdsl_grid_real;
  #ifdef VDSL_OPENCL
    #define VDSL_FLOOR floor
    #define VDSL_FMA fma
    #define VDSL_SQRT sqrt
  #else
    #define VDSL_FLOOR floorf
    #define VDSL_FMA fmaf
    #define VDSL_SQRT sqrtf
  #endif
#endif

#ifdef VDSL_OPENCL
  #define VDSL_TABLE __constant
#else
  #define VDSL_TABLE static const
#endif

#define VDSL_GRID_DENSE 0
#define VDSL_GRID_SPARSE1 1
#define VDSL_GRID_SPARSE2 2

#define VDSL_BOUNDARY_BACKGROUND 0 /* outside [0,n) reads the background value */
#define VDSL_BOUNDARY_CLAMP 1      /* indices are clamped to [0, n-1] */

#define VDSL_MAX_CHANNELS 4

typedef struct vdsl_grid_header {
    int64_t nvoxels;      /* nx*ny*nz */
    int64_t ntop;         /* SPARSE1: bx*by*bz; SPARSE2: tx*ty*tz (top-level entries) */
    int64_t index_len;    /* int32 entries used in index */
    int64_t data_len;     /* vdsl_grid_real entries used in data */
    int32_t kind;         /* VDSL_GRID_DENSE / SPARSE1 / SPARSE2 */
    int32_t channels;     /* 1 or 4 */
    int32_t log2_block;   /* B = 1 << log2_block voxels per block edge */
    int32_t log2_tile;    /* T = 1 << log2_tile blocks per tile edge (SPARSE2) */
    int32_t nx, ny, nz;   /* voxels per axis */
    int32_t bx, by, bz;   /* blocks per axis, ceil(n / B) */
    int32_t tx, ty, tz;   /* tiles per axis, ceil(b / T) (SPARSE2, else 0) */
    int32_t nblocks;      /* blocks allocated */
    int32_t ntiles;       /* tiles allocated (SPARSE2) */
    int32_t pad0;
    vdsl_grid_real background[4];
    vdsl_grid_real origin[3];
    vdsl_grid_real voxel_size[3];
    vdsl_grid_real inv_voxel_size[3];
    vdsl_grid_real pad1[3];
} vdsl_grid_header;

/* Per-kind value offsets: the element offset at which voxel (i,j,k)'s first channel can be read,
 * or -1 outside the grid (one-level: also in an empty block; two-level empty voxels read the
 * shared background block instead, same value, no test).
 *
 * Each reads every header field it needs first and unconditionally, so that in a caller's loop
 * over one grid they are loop-invariant loads the compiler can hoist, and addresses in Horner
 * form so that few values stay live. Random lookups miss the cache; their cost is set by how
 * many misses the core keeps in flight, which falls as the instructions per lookup grow (25
 * extra instructions per dense lookup doubled its cost here), so instruction count matters
 * more than the dependent loads. A loop over one grid should call its kind's function (the kind
 * never changes); the generic vdsl_grid_offset / vdsl_grid_lookup(_c) dispatch per call
 * (docs/grids.md, "Per-kind lookups"). */
VDSL_INLINE int64_t vdsl_grid_value_offset_dense(const VDSL_GLOBAL vdsl_grid_header *h,
                                                 const VDSL_GLOBAL int32_t *index,
                                                 int64_t i, int64_t j, int64_t k)
{
    const int64_t nx = h->nx, ny = h->ny, nz = h->nz, ch = h->channels;
    (void)index;
    if ((uint64_t)i >= (uint64_t)nx || (uint64_t)j >= (uint64_t)ny || (uint64_t)k >= (uint64_t)nz)
        return -1;
    return (i + nx * (j + ny * k)) * ch;
}

/* Sparse kinds test bounds in blocks (bi < bx, ...; two-level: tiles, ti < tx, ...), not
 * voxels: the voxels of a partial block past n are filled with the background when the block
 * is allocated and never written (set and stamping stop at n), and an unallocated partial block
 * reads the background anyway, so the value is the same, and the test reuses the sizes the
 * addressing needs anyway (fewer live registers in a caller's loop). vdsl_grid_offset keeps
 * the exact voxel test. */
VDSL_INLINE int64_t vdsl_grid_value_offset_sparse1(const VDSL_GLOBAL vdsl_grid_header *h,
                                                   const VDSL_GLOBAL int32_t *index,
                                                   int64_t i, int64_t j, int64_t k)
{
    const int64_t bx = h->bx, by = h->by, bz = h->bz, ch = h->channels;
    const int32_t lb = h->log2_block;
    const int64_t bi = i >> lb, bj = j >> lb, bk = k >> lb;
    int32_t b;
    if ((uint64_t)bi >= (uint64_t)bx || (uint64_t)bj >= (uint64_t)by || (uint64_t)bk >= (uint64_t)bz)
        return -1;
    b = index[bi + bx * (bj + by * bk)];
    if (b < 0)
        return -1;
    /* b*B^3 + li + B*(lj + B*lk) in Horner form: only lb stays live */
    return (((((((int64_t)b << lb) | (k & (((int64_t)1 << lb) - 1))) << lb) |
              (j & (((int64_t)1 << lb) - 1))) << lb) | (i & (((int64_t)1 << lb) - 1))) * ch;
}

/* Two-level offset of an in-bounds voxel from the sizes the caller has read: the top entry,
 * then t*T^3 + local block, then b*B^3 + local voxel, in Horner form (see sparse1). Never -1:
 * an empty top entry names the shared empty tile (slot 0), whose entries, like every empty
 * entry, name the shared background block (data block 0), so a lookup is a fixed chain of three
 * dependent loads (top, tile, data) with no empty tests. */
VDSL_INLINE int64_t vdsl_grid_sparse2_offset_in(const VDSL_GLOBAL int32_t *index,
                                                int64_t ntop, int64_t tx, int64_t ty, int32_t lb,
                                                int32_t lt, int64_t ch,
                                                int64_t i, int64_t j, int64_t k)
{
    const int64_t bi = i >> lb, bj = j >> lb, bk = k >> lb;
    const int64_t mt = ((int64_t)1 << lt) - 1, mb = ((int64_t)1 << lb) - 1;
    const int64_t t = index[(bi >> lt) + tx * ((bj >> lt) + ty * (bk >> lt))];
    const int64_t b = index[ntop + ((((((t << lt) | (bk & mt)) << lt) | (bj & mt)) << lt) |
                                    (bi & mt))];
    return (((((((b << lb) | (k & mb)) << lb) | (j & mb)) << lb) | (i & mb))) * ch;
}

/* Tile coordinates inside the top level (the two-level bounds test). */
VDSL_INLINE int vdsl_grid_sparse2_inside(int64_t tx, int64_t ty, int64_t tz, int32_t st,
                                         int64_t i, int64_t j, int64_t k)
{
    return (uint64_t)(i >> st) < (uint64_t)tx && (uint64_t)(j >> st) < (uint64_t)ty &&
           (uint64_t)(k >> st) < (uint64_t)tz;
}

VDSL_INLINE int64_t vdsl_grid_value_offset_sparse2(const VDSL_GLOBAL vdsl_grid_header *h,
                                                   const VDSL_GLOBAL int32_t *index,
                                                   int64_t i, int64_t j, int64_t k)
{
    const int64_t tx = h->tx, ty = h->ty, tz = h->tz, ch = h->channels, ntop = h->ntop;
    const int32_t lb = h->log2_block, lt = h->log2_tile;
    if (!vdsl_grid_sparse2_inside(tx, ty, tz, lb + lt, i, j, k))
        return -1;
    return vdsl_grid_sparse2_offset_in(index, ntop, tx, ty, lb, lt, ch, i, j, k);
}

/* Value offset of any kind (dispatch per call). */
VDSL_INLINE int64_t vdsl_grid_value_offset(const VDSL_GLOBAL vdsl_grid_header *h,
                                           const VDSL_GLOBAL int32_t *index,
                                           int64_t i, int64_t j, int64_t k)
{
    switch (h->kind) {
    case VDSL_GRID_SPARSE2: return vdsl_grid_value_offset_sparse2(h, index, i, j, k);
    case VDSL_GRID_SPARSE1: return vdsl_grid_value_offset_sparse1(h, index, i, j, k);
    default: return vdsl_grid_value_offset_dense(h, index, i, j, k);
    }
}

/* Element offset in data of voxel (i,j,k)'s first channel, or -1 where the value is the
 * background (outside the grid or in an unallocated block/tile). */
VDSL_INLINE int64_t vdsl_grid_offset(const VDSL_GLOBAL vdsl_grid_header *h,
                                     const VDSL_GLOBAL int32_t *index,
                                     int64_t i, int64_t j, int64_t k)
{
    int64_t o;
    /* exact voxel bounds (the value offsets test blocks, see above) */
    if ((uint64_t)i >= (uint64_t)h->nx || (uint64_t)j >= (uint64_t)h->ny ||
        (uint64_t)k >= (uint64_t)h->nz)
        return -1;
    o = vdsl_grid_value_offset(h, index, i, j, k);
    /* two-level: offsets inside data block 0 (the background block) mean "background" */
    if (h->kind == VDSL_GRID_SPARSE2 && o < ((int64_t)h->channels << (3 * h->log2_block)))
        return -1;
    return o;
}

/* Per-kind lookups of channel c at voxel (i,j,k) (background where unallocated or outside); in a
 * loop over one grid, call the kind's function (see the value offsets above). */
#define VDSL_GRID_LOOKUP_KIND(KIND)                                                              \
    VDSL_INLINE vdsl_grid_real vdsl_grid_lookup_##KIND##_c(const VDSL_GLOBAL vdsl_grid_header *h,      \
                                                      const VDSL_GLOBAL int32_t *index,          \
                                                      const VDSL_GLOBAL vdsl_grid_real *data,         \
                                                      int64_t i, int64_t j, int64_t k, int c)    \
    {                                                                                            \
        const vdsl_grid_real bg = h->background[c];                                                   \
        const int64_t o = vdsl_grid_value_offset_##KIND(h, index, i, j, k);                      \
        return o < 0 ? bg : data[o + c];                                                         \
    }                                                                                            \
    VDSL_INLINE vdsl_grid_real vdsl_grid_lookup_##KIND(const VDSL_GLOBAL vdsl_grid_header *h,          \
                                                  const VDSL_GLOBAL int32_t *index,              \
                                                  const VDSL_GLOBAL vdsl_grid_real *data,             \
                                                  int64_t i, int64_t j, int64_t k)               \
    {                                                                                            \
        return vdsl_grid_lookup_##KIND##_c(h, index, data, i, j, k, 0);                          \
    }
VDSL_GRID_LOOKUP_KIND(dense)
VDSL_GRID_LOOKUP_KIND(sparse1)

/* two-level: inside the grid the offset is never -1, so nothing is tested after the bounds
 * (written out so the compiler need not prove o >= 0: one test and a select fewer) */
VDSL_INLINE vdsl_grid_real vdsl_grid_lookup_sparse2_c(const VDSL_GLOBAL vdsl_grid_header *h,
                                                 const VDSL_GLOBAL int32_t *index,
                                                 const VDSL_GLOBAL vdsl_grid_real *data,
                                                 int64_t i, int64_t j, int64_t k, int c)
{
    const int64_t tx = h->tx, ty = h->ty, tz = h->tz, ch = h->channels, ntop = h->ntop;
    const int32_t lb = h->log2_block, lt = h->log2_tile;
    const vdsl_grid_real bg = h->background[c];
    if (!vdsl_grid_sparse2_inside(tx, ty, tz, lb + lt, i, j, k))
        return bg;
    return data[vdsl_grid_sparse2_offset_in(index, ntop, tx, ty, lb, lt, ch, i, j, k) + c];
}
VDSL_INLINE vdsl_grid_real vdsl_grid_lookup_sparse2(const VDSL_GLOBAL vdsl_grid_header *h,
                                               const VDSL_GLOBAL int32_t *index,
                                               const VDSL_GLOBAL vdsl_grid_real *data,
                                               int64_t i, int64_t j, int64_t k)
{
    return vdsl_grid_lookup_sparse2_c(h, index, data, i, j, k, 0);
}

/* Value of channel c at voxel (i,j,k) (background where unallocated or outside). */
VDSL_INLINE vdsl_grid_real vdsl_grid_lookup_c(const VDSL_GLOBAL vdsl_grid_header *h,
                                         const VDSL_GLOBAL int32_t *index,
                                         const VDSL_GLOBAL vdsl_grid_real *data,
                                         int64_t i, int64_t j, int64_t k, int c)
{
    const int64_t o = vdsl_grid_value_offset(h, index, i, j, k);
    return o < 0 ? h->background[c] : data[o + c];
}

/* Channel 0 at voxel (i,j,k). */
VDSL_INLINE vdsl_grid_real vdsl_grid_lookup(const VDSL_GLOBAL vdsl_grid_header *h,
                                       const VDSL_GLOBAL int32_t *index,
                                       const VDSL_GLOBAL vdsl_grid_real *data,
                                       int64_t i, int64_t j, int64_t k)
{
    return vdsl_grid_lookup_c(h, index, data, i, j, k, 0);
}

VDSL_INLINE int64_t vdsl_grid_clampi(int64_t i, int32_t n)
{
    return i < 0 ? 0 : (i >= n ? (int64_t)n - 1 : i);
}

/* The boundary rule on voxel indices: clamp moves them onto the edge, background leaves them
   (out-of-range indices then read the background). */
VDSL_INLINE void vdsl_grid_boundary(const VDSL_GLOBAL vdsl_grid_header *h, int boundary,
                                    int64_t *i, int64_t *j, int64_t *k)
{
    if (boundary == VDSL_BOUNDARY_CLAMP) {
        *i = vdsl_grid_clampi(*i, h->nx);
        *j = vdsl_grid_clampi(*j, h->ny);
        *k = vdsl_grid_clampi(*k, h->nz);
    }
}

/* Offset of a voxel under a boundary rule. */
VDSL_INLINE int64_t vdsl_grid_offset_b(const VDSL_GLOBAL vdsl_grid_header *h,
                                       const VDSL_GLOBAL int32_t *index,
                                       int64_t i, int64_t j, int64_t k, int boundary)
{
    vdsl_grid_boundary(h, boundary, &i, &j, &k);
    return vdsl_grid_offset(h, index, i, j, k);
}

/* Value offset (vdsl_grid_value_offset) under a boundary rule; interpolation taps use it. */
VDSL_INLINE int64_t vdsl_grid_value_offset_b(const VDSL_GLOBAL vdsl_grid_header *h,
                                             const VDSL_GLOBAL int32_t *index,
                                             int64_t i, int64_t j, int64_t k, int boundary)
{
    vdsl_grid_boundary(h, boundary, &i, &j, &k);
    return vdsl_grid_value_offset(h, index, i, j, k);
}

/* Keeps a cell coordinate castable to int64 (NaN and far-away points land far outside). */
#define VDSL_GRID_COORD_LIMIT ((vdsl_grid_real)4.0e9)
VDSL_INLINE vdsl_grid_real vdsl_grid_sane(vdsl_grid_real u)
{
    return !(u >= -VDSL_GRID_COORD_LIMIT) ? -VDSL_GRID_COORD_LIMIT
                                          : (u > VDSL_GRID_COORD_LIMIT ? VDSL_GRID_COORD_LIMIT : u);
}

/* World position -> cell coordinate (sample i at i + 1/2). */
VDSL_INLINE void vdsl_grid_world_to_cell(const VDSL_GLOBAL vdsl_grid_header *h,
                                         vdsl_grid_real x, vdsl_grid_real y, vdsl_grid_real z, vdsl_grid_real *c)
{
    c[0] = (x - h->origin[0]) * h->inv_voxel_size[0];
    c[1] = (y - h->origin[1]) * h->inv_voxel_size[1];
    c[2] = (z - h->origin[2]) * h->inv_voxel_size[2];
}

/* Trilinear interpolation (seed section 4.1) at cell coordinate (cx,cy,cz); writes channels
 * values to out. */
VDSL_INLINE void vdsl_grid_sample_linear_cell(const VDSL_GLOBAL vdsl_grid_header *h,
                                              const VDSL_GLOBAL int32_t *index,
                                              const VDSL_GLOBAL vdsl_grid_real *data,
                                              vdsl_grid_real cx, vdsl_grid_real cy, vdsl_grid_real cz,
                                              int boundary, vdsl_grid_real *out)
{
    const vdsl_grid_real ux = vdsl_grid_sane(cx - (vdsl_grid_real)0.5), uy = vdsl_grid_sane(cy - (vdsl_grid_real)0.5),
                    uz = vdsl_grid_sane(cz - (vdsl_grid_real)0.5);
    const vdsl_grid_real fx = VDSL_FLOOR(ux), fy = VDSL_FLOOR(uy), fz = VDSL_FLOOR(uz);
    const vdsl_grid_real wx = ux - fx, wy = uy - fy, wz = uz - fz;
    const int64_t i = (int64_t)fx, j = (int64_t)fy, k = (int64_t)fz;
    int64_t o[8];
    int n, c;
    for (n = 0; n < 8; n++)
        o[n] = vdsl_grid_value_offset_b(h, index, i + (n & 1), j + ((n >> 1) & 1),
                                        k + ((n >> 2) & 1), boundary);
    for (c = 0; c < h->channels; c++) {
        vdsl_grid_real g[8];
        vdsl_grid_real a0, a1, a2, a3, b0, b1;
        for (n = 0; n < 8; n++)
            g[n] = o[n] < 0 ? h->background[c] : data[o[n] + c];
        a0 = VDSL_FMA(wx, g[1] - g[0], g[0]);
        a1 = VDSL_FMA(wx, g[3] - g[2], g[2]);
        a2 = VDSL_FMA(wx, g[5] - g[4], g[4]);
        a3 = VDSL_FMA(wx, g[7] - g[6], g[6]);
        b0 = VDSL_FMA(wy, a1 - a0, a0);
        b1 = VDSL_FMA(wy, a3 - a2, a2);
        out[c] = VDSL_FMA(wz, b1 - b0, b0);
    }
}

/* Trilinear sample of channel 0 at world (x,y,z), background outside. */
VDSL_INLINE vdsl_grid_real vdsl_grid_sample_linear(const VDSL_GLOBAL vdsl_grid_header *h,
                                              const VDSL_GLOBAL int32_t *index,
                                              const VDSL_GLOBAL vdsl_grid_real *data,
                                              vdsl_grid_real x, vdsl_grid_real y, vdsl_grid_real z)
{
    vdsl_grid_real c[3], out[VDSL_MAX_CHANNELS];
    vdsl_grid_world_to_cell(h, x, y, z, c);
    vdsl_grid_sample_linear_cell(h, index, data, c[0], c[1], c[2], VDSL_BOUNDARY_BACKGROUND, out);
    return out[0];
}

VDSL_TABLE vdsl_grid_real vdsl_lagrange_table[] = VDSL_LAGRANGE_TABLE_INIT;
VDSL_TABLE vdsl_grid_real vdsl_fd_table[] = VDSL_FD_TABLE_INIT;

/* The 2N weights w_j(t), j = -N+1..N, of order-N interpolation (eq. 4.15, Horner). */
VDSL_INLINE void vdsl_lagrange_weights(int order, vdsl_grid_real t, vdsl_grid_real *w)
{
    const int n2 = 2 * order;
    const int base = VDSL_LAGRANGE_OFFSET(order);
    int jj, r;
    for (jj = 0; jj < n2; jj++) {
        vdsl_grid_real acc = vdsl_lagrange_table[base + jj * n2 + n2 - 1];
        for (r = n2 - 2; r >= 0; r--)
            acc = VDSL_FMA(acc, t, vdsl_lagrange_table[base + jj * n2 + r]);
        w[jj] = acc;
    }
}

/* Order-N interpolation (eq. 4.18) at cell coordinate; order 1 is trilinear. order is
 * clamped to 1..VDSL_MAX_INTERP_ORDER. */
VDSL_INLINE void vdsl_grid_sample_cell(const VDSL_GLOBAL vdsl_grid_header *h,
                                       const VDSL_GLOBAL int32_t *index,
                                       const VDSL_GLOBAL vdsl_grid_real *data,
                                       vdsl_grid_real cx, vdsl_grid_real cy, vdsl_grid_real cz,
                                       int order, int boundary, vdsl_grid_real *out)
{
    vdsl_grid_real wx[2 * VDSL_MAX_INTERP_ORDER], wy[2 * VDSL_MAX_INTERP_ORDER],
        wz[2 * VDSL_MAX_INTERP_ORDER];
    vdsl_grid_real ux, uy, uz, fx, fy, fz;
    int64_t i, j, k;
    int a, b, d, c, n2;
    if (order <= 1) {
        vdsl_grid_sample_linear_cell(h, index, data, cx, cy, cz, boundary, out);
        return;
    }
    if (order > VDSL_MAX_INTERP_ORDER)
        order = VDSL_MAX_INTERP_ORDER;
    n2 = 2 * order;
    ux = vdsl_grid_sane(cx - (vdsl_grid_real)0.5);
    uy = vdsl_grid_sane(cy - (vdsl_grid_real)0.5);
    uz = vdsl_grid_sane(cz - (vdsl_grid_real)0.5);
    fx = VDSL_FLOOR(ux); fy = VDSL_FLOOR(uy); fz = VDSL_FLOOR(uz);
    vdsl_lagrange_weights(order, ux - fx, wx);
    vdsl_lagrange_weights(order, uy - fy, wy);
    vdsl_lagrange_weights(order, uz - fz, wz);
    i = (int64_t)fx - order + 1; j = (int64_t)fy - order + 1; k = (int64_t)fz - order + 1;
    for (c = 0; c < h->channels; c++)
        out[c] = 0;
    for (d = 0; d < n2; d++) {
        for (b = 0; b < n2; b++) {
            const vdsl_grid_real wyz = wy[b] * wz[d];
            for (a = 0; a < n2; a++) {
                const int64_t o = vdsl_grid_value_offset_b(h, index, i + a, j + b, k + d, boundary);
                const vdsl_grid_real w = wx[a] * wyz;
                for (c = 0; c < h->channels; c++)
                    out[c] = VDSL_FMA(w, o < 0 ? h->background[c] : data[o + c], out[c]);
            }
        }
    }
}

/* Order-N interpolation at world (x,y,z); writes `channels` values. */
VDSL_INLINE void vdsl_grid_sample(const VDSL_GLOBAL vdsl_grid_header *h,
                                  const VDSL_GLOBAL int32_t *index,
                                  const VDSL_GLOBAL vdsl_grid_real *data,
                                  vdsl_grid_real x, vdsl_grid_real y, vdsl_grid_real z,
                                  int order, int boundary, vdsl_grid_real *out)
{
    vdsl_grid_real c[3];
    vdsl_grid_world_to_cell(h, x, y, z, c);
    vdsl_grid_sample_cell(h, index, data, c[0], c[1], c[2], order, boundary, out);
}

/* Gradient in cell units (d/dc, one cell per unit) by central differences of order fd_order
 * (eq. 4.28 with a step of one cell) of the order-`order` interpolant, at cell coordinate c0.
 * out[axis*channels + c]. Rectangular gradients scale it by 1/voxel_size, frustum gradients
 * multiply it by the mapping's Jacobian. */
VDSL_INLINE void vdsl_grid_gradient_cell(const VDSL_GLOBAL vdsl_grid_header *h,
                                         const VDSL_GLOBAL int32_t *index,
                                         const VDSL_GLOBAL vdsl_grid_real *data, const vdsl_grid_real *c0,
                                         int fd_order, int order, int boundary, vdsl_grid_real *out)
{
    vdsl_grid_real cp[3], cm[3], fp[VDSL_MAX_CHANNELS], fm[VDSL_MAX_CHANNELS], acc[VDSL_MAX_CHANNELS];
    int axis, n, c, base;
    if (fd_order < 1)
        fd_order = 1;
    if (fd_order > VDSL_MAX_FD_ORDER)
        fd_order = VDSL_MAX_FD_ORDER;
    base = VDSL_FD_OFFSET(fd_order);
    for (axis = 0; axis < 3; axis++) {
        for (c = 0; c < h->channels; c++)
            acc[c] = 0;
        for (n = 1; n <= fd_order; n++) {
            const vdsl_grid_real alpha = vdsl_fd_table[base + n - 1];
            cp[0] = c0[0]; cp[1] = c0[1]; cp[2] = c0[2];
            cm[0] = c0[0]; cm[1] = c0[1]; cm[2] = c0[2];
            cp[axis] += (vdsl_grid_real)n;
            cm[axis] -= (vdsl_grid_real)n;
            vdsl_grid_sample_cell(h, index, data, cp[0], cp[1], cp[2], order, boundary, fp);
            vdsl_grid_sample_cell(h, index, data, cm[0], cm[1], cm[2], order, boundary, fm);
            for (c = 0; c < h->channels; c++)
                acc[c] = VDSL_FMA(alpha, fp[c] - fm[c], acc[c]);
        }
        for (c = 0; c < h->channels; c++)
            out[axis * h->channels + c] = acc[c];
    }
}

/* Gradient by central differences of order fd_order (eq. 4.28) of the order-`order`
 * interpolant, at world (x,y,z). out[axis*channels + c] = d(channel c)/d(axis). */
VDSL_INLINE void vdsl_grid_gradient(const VDSL_GLOBAL vdsl_grid_header *h,
                                    const VDSL_GLOBAL int32_t *index,
                                    const VDSL_GLOBAL vdsl_grid_real *data,
                                    vdsl_grid_real x, vdsl_grid_real y, vdsl_grid_real z,
                                    int fd_order, int order, int boundary, vdsl_grid_real *out)
{
    vdsl_grid_real c0[3];
    int axis, c;
    vdsl_grid_world_to_cell(h, x, y, z, c0);
    vdsl_grid_gradient_cell(h, index, data, c0, fd_order, order, boundary, out);
    for (axis = 0; axis < 3; axis++)
        for (c = 0; c < h->channels; c++)
            out[axis * h->channels + c] *= h->inv_voxel_size[axis];
}

/* ---------------------------------------------------------------------------------------------
 * Frustum grids (seed section 4.3): a rectangular grid of res[0] x res[1] x res[2] cells paired
 * with a camera. Cell coordinates (eq. 4.5, i = x N_x etc.) replace the rectangular transform;
 * sample (i,j,k) sits at cell coordinate (i + 1/2, j + 1/2, k + 1/2) as for rectangular grids.
 * eye = x_C, n = n_C (view), u = u_C = v_C x n_C (horizontal), v = v_C (up), all unit;
 * tan_half_fov = tan(f_C/2), aspect = a_C, depth is distance from the eye (eq. 4.4). */
typedef struct vdsl_frustum {
    vdsl_grid_real eye[3], n[3], u[3], v[3];
    vdsl_grid_real tan_half_fov, inv_tan_half_fov, aspect, dnear;
    vdsl_grid_real dfar, inv_depth, pad0, pad1;
    vdsl_grid_real res[3], pad2;
} vdsl_frustum;

/* World -> cell coordinates (eqs. 3.31, 3.32, 4.3, 4.4, 4.5). Points must be in front of the
 * camera (n . (x - eye) > 0). */
VDSL_INLINE void vdsl_frustum_world_to_cell(const VDSL_GLOBAL vdsl_frustum *f,
                                            vdsl_grid_real x, vdsl_grid_real y, vdsl_grid_real z, vdsl_grid_real *out)
{
    const vdsl_grid_real dx = x - f->eye[0], dy = y - f->eye[1], dz = z - f->eye[2];
    const vdsl_grid_real s = VDSL_FMA(f->n[0], dx, VDSL_FMA(f->n[1], dy, f->n[2] * dz));
    const vdsl_grid_real inv_s = (vdsl_grid_real)1 / s;
    const vdsl_grid_real qx = dx * inv_s - f->n[0], qy = dy * inv_s - f->n[1], qz = dz * inv_s - f->n[2];
    const vdsl_grid_real u = VDSL_FMA(qx, f->u[0], VDSL_FMA(qy, f->u[1], qz * f->u[2]));
    const vdsl_grid_real v = VDSL_FMA(qx, f->v[0], VDSL_FMA(qy, f->v[1], qz * f->v[2]));
    const vdsl_grid_real dist = VDSL_SQRT(VDSL_FMA(dx, dx, VDSL_FMA(dy, dy, dz * dz)));
    const vdsl_grid_real one_half = (vdsl_grid_real)0.5;
    out[0] = one_half * VDSL_FMA(u, f->inv_tan_half_fov, (vdsl_grid_real)1) * f->res[0];
    out[1] = one_half * VDSL_FMA(v * f->aspect, f->inv_tan_half_fov, (vdsl_grid_real)1) * f->res[1];
    out[2] = (dist - f->dnear) * f->inv_depth * f->res[2];
}

/* Cell coordinates -> world (eq. 4.6). */
VDSL_INLINE void vdsl_frustum_cell_to_world(const VDSL_GLOBAL vdsl_frustum *f,
                                            vdsl_grid_real ci, vdsl_grid_real cj, vdsl_grid_real ck,
                                            vdsl_grid_real *out)
{
    const vdsl_grid_real two = (vdsl_grid_real)2, one = (vdsl_grid_real)1;
    const vdsl_grid_real u = (two * (ci / f->res[0]) - one) * f->tan_half_fov;
    const vdsl_grid_real v = (two * (cj / f->res[1]) - one) * f->tan_half_fov / f->aspect;
    const vdsl_grid_real Z = VDSL_FMA(ck / f->res[2], f->dfar - f->dnear, f->dnear);
    const vdsl_grid_real px = VDSL_FMA(u, f->u[0], VDSL_FMA(v, f->v[0], f->n[0]));
    const vdsl_grid_real py = VDSL_FMA(u, f->u[1], VDSL_FMA(v, f->v[1], f->n[1]));
    const vdsl_grid_real pz = VDSL_FMA(u, f->u[2], VDSL_FMA(v, f->v[2], f->n[2]));
    const vdsl_grid_real s = Z / VDSL_SQRT(VDSL_FMA(px, px, VDSL_FMA(py, py, pz * pz)));
    out[0] = VDSL_FMA(px, s, f->eye[0]);
    out[1] = VDSL_FMA(py, s, f->eye[1]);
    out[2] = VDSL_FMA(pz, s, f->eye[2]);
}

/* Order-N sample of a frustum grid at world (x,y,z). Points behind the camera read background
 * (or the clamped edge). */
VDSL_INLINE void vdsl_frustum_sample(const VDSL_GLOBAL vdsl_frustum *f,
                                     const VDSL_GLOBAL vdsl_grid_header *h,
                                     const VDSL_GLOBAL int32_t *index,
                                     const VDSL_GLOBAL vdsl_grid_real *data,
                                     vdsl_grid_real x, vdsl_grid_real y, vdsl_grid_real z,
                                     int order, int boundary, vdsl_grid_real *out)
{
    vdsl_grid_real c[3];
    const vdsl_grid_real s = VDSL_FMA(f->n[0], x - f->eye[0],
                                 VDSL_FMA(f->n[1], y - f->eye[1], f->n[2] * (z - f->eye[2])));
    if (!(s > 0)) {
        c[0] = c[1] = c[2] = (vdsl_grid_real)-1e30;
    } else {
        vdsl_frustum_world_to_cell(f, x, y, z, c);
    }
    vdsl_grid_sample_cell(h, index, data, c[0], c[1], c[2], order, boundary, out);
}

/* Jacobian of eq. 4.5's world -> cell map at world (x,y,z) in front of the camera:
 * J[3*a + d] = d c_a / d x_d. With d = x - eye, s = n.d, u = (d.u_C)/s, v = (d.v_C)/s (n is
 * orthogonal to u_C and v_C): du/dx = (u_C - u n)/s, dv/dx = (v_C - v n)/s, d|d|/dx = d/|d|, so
 * dc_x/dx = N_x/(2 tan) du/dx, dc_y/dx = N_y a/(2 tan) dv/dx, dc_z/dx = N_z/(far - near) d/|d|.
 * Returns 0 (J zeroed) behind the camera (s <= 0), where samples are constant. */
VDSL_INLINE int vdsl_frustum_jacobian(const VDSL_GLOBAL vdsl_frustum *f,
                                      vdsl_grid_real x, vdsl_grid_real y, vdsl_grid_real z, vdsl_grid_real *J)
{
    const vdsl_grid_real dx = x - f->eye[0], dy = y - f->eye[1], dz = z - f->eye[2];
    const vdsl_grid_real s = VDSL_FMA(f->n[0], dx, VDSL_FMA(f->n[1], dy, f->n[2] * dz));
    vdsl_grid_real inv_s, u, v, inv_dist, ku, kv, kz;
    int d;
    /* s below 1e-30 (the eye's plane, to float precision) counts as behind the camera: there
       1/s overflows and u * n[d] becomes inf * 0 = NaN (a review counterexample, s = 1e-38) */
    if (!(s > (vdsl_grid_real)1e-30)) {
        for (d = 0; d < 9; d++)
            J[d] = 0;
        return 0;
    }
    inv_s = (vdsl_grid_real)1 / s;
    u = VDSL_FMA(dx, f->u[0], VDSL_FMA(dy, f->u[1], dz * f->u[2])) * inv_s;
    v = VDSL_FMA(dx, f->v[0], VDSL_FMA(dy, f->v[1], dz * f->v[2])) * inv_s;
    inv_dist = (vdsl_grid_real)1 / VDSL_SQRT(VDSL_FMA(dx, dx, VDSL_FMA(dy, dy, dz * dz)));
    ku = (vdsl_grid_real)0.5 * f->res[0] * f->inv_tan_half_fov * inv_s;
    kv = (vdsl_grid_real)0.5 * f->res[1] * f->aspect * f->inv_tan_half_fov * inv_s;
    kz = f->res[2] * f->inv_depth * inv_dist;
    for (d = 0; d < 3; d++) {
        J[d] = ku * (f->u[d] - u * f->n[d]);
        J[3 + d] = kv * (f->v[d] - v * f->n[d]);
    }
    J[6] = kz * dx;
    J[7] = kz * dy;
    J[8] = kz * dz;
    return 1;
}

/* World-space gradient of a frustum grid's order-`order` field at world (x,y,z): the chain
 * rule grad_x f = J^T grad_c f, with grad_c f the order-fd_order central difference of eq. 4.28
 * taken in cell coordinates (step one cell, as for rectangular grids) and J the exact Jacobian
 * of the mapping (vdsl_frustum_jacobian). out[axis*channels + c]. Zero behind the camera. The
 * Jacobian entries and the products are capped at +-1e30 so that points at the eye's plane
 * (J ~ 1/s) give large finite values, never Inf or 0*Inf = NaN. */
#define VDSL_FRUSTUM_GRAD_CAP ((vdsl_grid_real)1e30)
VDSL_INLINE vdsl_grid_real vdsl_frustum_cap(vdsl_grid_real v)
{
    /* NaN (inf * 0 where 1/s or 1/dist overflowed near the eye) reads 0 */
    return v > VDSL_FRUSTUM_GRAD_CAP ? VDSL_FRUSTUM_GRAD_CAP
         : (v < -VDSL_FRUSTUM_GRAD_CAP ? -VDSL_FRUSTUM_GRAD_CAP : (v == v ? v : (vdsl_grid_real)0));
}
VDSL_INLINE void vdsl_frustum_gradient(const VDSL_GLOBAL vdsl_frustum *f,
                                       const VDSL_GLOBAL vdsl_grid_header *h,
                                       const VDSL_GLOBAL int32_t *index,
                                       const VDSL_GLOBAL vdsl_grid_real *data,
                                       vdsl_grid_real x, vdsl_grid_real y, vdsl_grid_real z,
                                       int fd_order, int order, int boundary, vdsl_grid_real *out)
{
    vdsl_grid_real J[9], c0[3], gc[3 * VDSL_MAX_CHANNELS];
    int d, a, c;
    if (!vdsl_frustum_jacobian(f, x, y, z, J)) {
        for (d = 0; d < 3 * h->channels; d++)
            out[d] = 0;
        return;
    }
    for (d = 0; d < 9; d++)
        J[d] = vdsl_frustum_cap(J[d]);
    vdsl_frustum_world_to_cell(f, x, y, z, c0);
    vdsl_grid_gradient_cell(h, index, data, c0, fd_order, order, boundary, gc);
    for (d = 0; d < 3; d++)
        for (c = 0; c < h->channels; c++) {
            vdsl_grid_real acc = 0;
            for (a = 0; a < 3; a++)
                acc += vdsl_frustum_cap(gc[a * h->channels + c] * J[3 * a + d]);
            out[d * h->channels + c] = acc;
        }
}

#endif
