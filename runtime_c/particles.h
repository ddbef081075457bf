/* Particle-driven stamping (seed section 4.6: "each particle ... can represent a field to be
 * stamped into a grid"), C99 + POSIX threads. Built into the grid library with grid.c.
 *
 * One template field T, compiled once, is stamped per particle i in the particle's local frame:
 *
 *     y = R_i^T (x - p_i) / s_i          (x: a sample position, world)
 *     v = w_i * s_i^value_power * T(y)   (value_power 1 for sdf templates: distances scale)
 *     g = blend(g, v)                    (particles in index order at every sample)
 *
 * A particle stamps the samples whose local y lies in the template's support box (padded by
 * pad / s_i); only samples in that box's world bound are visited: the box,
 * padded by pad / s_i, mapped to world (8 corners) and then to voxel (or frustum cell) indices.
 * band > 0 writes only samples with |v| < band (a narrow band). splat = 1 instead spreads
 * w_i * value_scale over the 8 samples around p_i with trilinear weights (point splatting).
 *
 * Threads never contend: particles are binned by 32^3-voxel regions (a stable counting sort,
 * so a region's particles keep their index order), each thread stamps whole regions into its
 * own buffer, and the regions are committed to the grid (blocks allocated, values copied) in
 * region order. The grid is therefore the same bit for bit, payload layout included, for any
 * thread count. */
#ifndef VDSL_PARTICLES_H
#define VDSL_PARTICLES_H

#include "grid.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct vdsl_particle_stamp {
    int64_t n;
    const vdsl_grid_real *pos;     /* n*3 world positions */
    const vdsl_grid_real *rot;     /* n*9 row-major R (local -> world), NULL = identity */
    const vdsl_grid_real *scale;   /* n, NULL = 1 */
    const vdsl_grid_real *weight;  /* n, NULL = 1 */
    vdsl_grid_real support_lo[3], support_hi[3]; /* where T can change the grid (local frame) */
    vdsl_grid_real pad;            /* world distance added around every bound */
    vdsl_grid_real value_power;    /* 0 or 1 */
    vdsl_grid_real band;           /* > 0: write only |v| < band */
    vdsl_grid_real alpha;          /* the alpha blend's a */
    vdsl_grid_real value_scale;    /* splat: the amount per unit weight (T(0)) */
    int32_t blend;
    int32_t splat;
    int32_t threads;
    int32_t pad0;
    /* optional template mask (NULL = none): float bounds [mask_lo, mask_hi] of T over the cells
     * of a local box cut into mask_n cells (x fastest), proven by interval analysis (each cell
     * padded against rounding; -inf/inf where nothing is proven). A sample whose y falls in a
     * cell where v provably leaves the grid unchanged (|v| >= band, or v = 0 for add, v <= every
     * value for max, >= for min) is not evaluated: the grid is the same bit for bit. */
    const vdsl_grid_real *mask_lo, *mask_hi;
    vdsl_grid_real mask_box_lo[3], mask_box_hi[3];
    int32_t mask_n[3];
    int32_t pad1;
} vdsl_particle_stamp;

/* stats (nullable, 4 entries): samples evaluated, samples changed, particles that touch the
 * grid, regions stamped. Returns VDSL_OK / VDSL_ERR_ARG / VDSL_ERR_NOMEM. Float grids only
 * (channels 1); a template of colour is stamped one channel at a time. */
int vdsl_particles_stamp(vdsl_grid *g, const vdsl_frustum *frustum, vdsl_batch_fn tmpl,
                         const vdsl_particle_stamp *ps, int64_t *stats);
int64_t vdsl_particle_stamp_size(void);

/* grid.c's block allocator and counter, for particles.c (not for other callers) */
int32_t vdsl_grid_block_find(vdsl_grid *g, int64_t bi, int64_t bj, int64_t bk, int alloc, int *err);
void vdsl_grid_count_replaced(int64_t n);

#ifdef __cplusplus
}
#endif
#endif
