/* Host-side grid API (C99): create, set/get, stamp, batch sampling, statistics.
 *
 * The flat layout and the inline lookups (usable from generated code, the marcher and OpenCL)
 * are in grid_lookup.h, included here. Memory is owned by the grid (malloc/realloc with
 * geometric growth) and freed by vdsl_grid_destroy. See docs/grids.md.
 */
#ifndef VDSL_GRID_H
#define VDSL_GRID_H

#include "grid_lookup.h"

#ifndef VDSL_OPENCL
#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Field callbacks used by stamping. xyz holds n points interleaved (x0,y0,z0,x1,...); out gets
 * n*channels values (channel fastest). The interval callback bounds the field over the box
 * [lo, hi]: out[2c] <= field_c <= out[2c+1]; equal bounds mean "exactly this constant". */
typedef void (*vdsl_batch_fn)(int64_t n, const vdsl_grid_real *xyz, vdsl_grid_real *out);
typedef void (*vdsl_interval_fn)(const vdsl_grid_real lo[3], const vdsl_grid_real hi[3], vdsl_grid_real *out);

#define VDSL_BLEND_ADD 0
#define VDSL_BLEND_REPLACE 1
#define VDSL_BLEND_MAX 2
#define VDSL_BLEND_MIN 3
#define VDSL_BLEND_ALPHA 4 /* g*alpha + f*(1 - alpha) */

/* The blend of a stamped value f into the grid's value g (seed 4.6): the one rule of the grid
   stamper (grid.c) and the particle stamper (particles.c). */
static inline vdsl_grid_real vdsl_blend1(int blend, vdsl_grid_real alpha, vdsl_grid_real g,
                                         vdsl_grid_real f)
{
    switch (blend) {
    case VDSL_BLEND_ADD: return g + f;
    case VDSL_BLEND_REPLACE: return f;
    case VDSL_BLEND_MAX: return f > g ? f : g;
    case VDSL_BLEND_MIN: return f < g ? f : g;
    default: return g * alpha + f * ((vdsl_grid_real)1 - alpha);
    }
}

#define VDSL_OK 0
#define VDSL_ERR_ARG -1
#define VDSL_ERR_NOMEM -2
#define VDSL_ERR_RANGE -3

typedef struct vdsl_grid {
    vdsl_grid_header h;      /* copied as-is to devices */
    int32_t *index;          /* h.index_len used of index_cap */
    vdsl_grid_real *data;         /* h.data_len used of data_cap */
    int32_t *block_coords;   /* (bi,bj,bk) of each allocated block, 3*h.nblocks used */
    int64_t index_cap, data_cap, coords_cap;
} vdsl_grid;

/* kind: VDSL_GRID_DENSE / SPARSE1 / SPARSE2. block: voxels per block edge, a power of two in
 * 2..32 (also the batch size of stamping on dense grids). tile: blocks per tile edge for SPARSE2
 * (power of two 2..32; 0 = same as block). background: `channels` values (NULL = zeros).
 * origin/voxel_size: world transform (NULL = 0 / 1). Returns NULL on bad arguments or no memory. */
vdsl_grid *vdsl_grid_create(int kind, int32_t nx, int32_t ny, int32_t nz, int channels,
                            int block, int tile, const vdsl_grid_real *background,
                            const vdsl_grid_real *origin, const vdsl_grid_real *voxel_size);
void vdsl_grid_destroy(vdsl_grid *g);

/* Single voxels. set allocates the block (tile) if needed. Return VDSL_OK / VDSL_ERR_*. */
int vdsl_grid_set(vdsl_grid *g, int64_t i, int64_t j, int64_t k, const vdsl_grid_real *value);
int vdsl_grid_get(const vdsl_grid *g, int64_t i, int64_t j, int64_t k, vdsl_grid_real *value);
/* Batches: ijk is n*3 int64; values n*channels. set_many returns the number that failed. */
int64_t vdsl_grid_set_many(vdsl_grid *g, int64_t n, const int64_t *ijk, const vdsl_grid_real *values);
void vdsl_grid_get_many(const vdsl_grid *g, int64_t n, const int64_t *ijk, vdsl_grid_real *values);

/* Batch sampling at world points (n*3), order 1 = trilinear, N >= 2 Lagrange of order N;
 * frustum NULL = rectangular transform. out: n*channels. */
int vdsl_grid_sample_many(const vdsl_grid *g, const vdsl_frustum *frustum, int64_t n,
                          const vdsl_grid_real *xyz, int order, int boundary, vdsl_grid_real *out);
/* Gradient (rectangular grids): out n*3*channels, [point][axis][channel]. */
int vdsl_grid_gradient_many(const vdsl_grid *g, int64_t n, const vdsl_grid_real *xyz, int fd_order,
                            int order, int boundary, vdsl_grid_real *out);
/* Gradient of a frustum grid in world space (chain rule through eq. 4.5, see
 * vdsl_frustum_gradient): out n*3*channels, [point][axis][channel]. */
int vdsl_frustum_gradient_many(const vdsl_grid *g, const vdsl_frustum *frustum, int64_t n,
                               const vdsl_grid_real *xyz, int fd_order, int order, int boundary,
                               vdsl_grid_real *out);

/* Stamping (seed section 4.6, algorithms 3/4): for every sample whose position lies in the
 * world box [lo, hi] (inclusive), g = blend(g, f(x)). Only blocks overlapping the box are
 * visited; regions where `interval` reports a constant c are not evaluated, and blocks that
 * would stay at background are not allocated. frustum: NULL for rectangular grids; for frustum
 * grids positions come from eq. 4.6 and the interval callback is given the bounding box of the
 * region's sample positions. Returns VDSL_OK or VDSL_ERR_*. */
int vdsl_grid_stamp(vdsl_grid *g, const vdsl_frustum *frustum, vdsl_batch_fn field,
                    vdsl_interval_fn interval, const vdsl_grid_real *lo, const vdsl_grid_real *hi,
                    int blend, vdsl_grid_real alpha);

/* Frustum set-up from a camera (section 3.4): view direction n and up v are normalised and
 * made orthogonal, u = v x n. fov_deg is the horizontal field of view. */
void vdsl_frustum_init(vdsl_frustum *f, const vdsl_grid_real eye[3], const vdsl_grid_real view[3],
                       const vdsl_grid_real up[3], vdsl_grid_real fov_deg, vdsl_grid_real aspect,
                       vdsl_grid_real dnear, vdsl_grid_real dfar, int32_t nx, int32_t ny, int32_t nz);
void vdsl_frustum_world_to_cell_many(const vdsl_frustum *f, int64_t n, const vdsl_grid_real *xyz,
                                     vdsl_grid_real *out);
void vdsl_frustum_cell_to_world_many(const vdsl_frustum *f, int64_t n, const vdsl_grid_real *cijk,
                                     vdsl_grid_real *out);

/* Number of values replaced since the process started because they were NaN (-> the channel's
 * background) or beyond +-1e30 (Inf included; -> +-1e30): field values and blend results written
 * by stamping (docs/stability.md). vdsl_grid_set never replaces: it refuses such values with
 * VDSL_ERR_ARG, as vdsl_grid_create refuses such a background. Process-wide, not thread-safe. */
int64_t vdsl_grid_nonfinite_replaced(void);

/* Statistics and raw access. */
int64_t vdsl_grid_bytes(const vdsl_grid *g);          /* header + used arrays */
int64_t vdsl_grid_capacity_bytes(const vdsl_grid *g); /* header + allocated arrays */
int vdsl_grid_shrink_to_fit(vdsl_grid *g);
double vdsl_grid_fraction_allocated(const vdsl_grid *g); /* voxels in allocated blocks / nvoxels */
int64_t vdsl_grid_header_size(void);
int64_t vdsl_grid_frustum_size(void);
int vdsl_grid_real_size(void);
vdsl_grid_header *vdsl_grid_header_ptr(vdsl_grid *g);
int32_t *vdsl_grid_index_ptr(vdsl_grid *g);
vdsl_grid_real *vdsl_grid_data_ptr(vdsl_grid *g);
int32_t *vdsl_grid_block_coords_ptr(vdsl_grid *g);

#ifdef __cplusplus
}
#endif
#endif /* !VDSL_OPENCL */
#endif
