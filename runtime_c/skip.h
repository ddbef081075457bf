/* Empty-space skipping: a 3D-DDA (Amanatides & Woo) through a coarse occupancy grid.
 *
 * ONE source for C99 and OpenCL C (vdsl_platform.h).  The grid of a volume is built by
 * vdsl/scene/skipping.py from interval bounds of the volume's density over cells of its AABB
 * (a cell's bit is 0 only where the bound proves density <= 0 and no NaN, for float32
 * evaluation, over the cell padded by a margin); it lives in the scene-data buffer as 4-byte
 * words:
 *     g[0..2]   lo      corner of cell (0, 0, 0)          (float)
 *     g[3..5]   h       cell size along x, y, z           (float, > 0)
 *     g[6..8]   n       cells along x, y, z               (float holding an integer, >= 1)
 *     g[9..15]  unused
 *     g[16..]   bits    uint32 words: cell (i, j, k) = i + n0 (j + n1 k) is bit (c & 31) of word
 *                       c >> 5; 1 = the density may be non-zero there
 * vdsl_skip_next implements march.h's vdsl_scene_next_interval for one volume: from t, walk
 * the cells along the ray, skip empty ones, and return the run of non-empty cells that follows
 * (consecutive non-empty cells merged) as [a, b], with b > t STRICTLY and box0 <= a <= b <= box1.
 *
 * Rounding: cell boundaries are crossed at t computed directly per axis (not accumulated), so
 * the DDA's idea of which cell holds x(t) is off by a few ulps of the coordinates; the builder
 * pads every cell by far more than that (skipping.py), so every point the marcher samples in a
 * skipped interval lies in the padded box of an empty cell.  Anything odd (non-finite ray,
 * leaving the grid before box1) counts as non-empty: skipping is only ever an optimisation.
 * References: NanoVDB's HDDA and Open VKL's interval iterators (ideas, not code).
 */
#ifndef VDSL_SKIP_H
#define VDSL_SKIP_H

#include "vdsl_platform.h"

#define VDSL_SKIP_HEADER 16

VDSL_INLINE int vdsl_skip_occupied(VDSL_GLOBAL const float *g, const int c[3], const int n[3]) {
    VDSL_GLOBAL const uint32_t *bits = (VDSL_GLOBAL const uint32_t *)(g + VDSL_SKIP_HEADER);
    uint32_t i = (uint32_t)c[0] + (uint32_t)n[0] * ((uint32_t)c[1] + (uint32_t)n[1] * (uint32_t)c[2]);
    return (int)((bits[i >> 5] >> (i & 31u)) & 1u);
}

/* The first run of possibly non-zero cells along x(s) = o + s d that ends after t, clipped to
   [box0, box1] (the ray's interval in the volume's AABB): 1 and [*a, *b], or 0 if none. */
VDSL_INLINE int vdsl_skip_next(VDSL_GLOBAL const float *g, const vdsl_real o[3],
                               const vdsl_real d[3], vdsl_real box0, vdsl_real box1,
                               vdsl_real t, vdsl_real *a, vdsl_real *b) {
    if (!(box1 > t)) return 0;
    vdsl_real s = t > box0 ? t : box0;
    vdsl_real lo[3], h[3];
    int n[3], c[3], st[3];
    for (int k = 0; k < 3; ++k) {
        lo[k] = (vdsl_real)g[k]; h[k] = (vdsl_real)g[3 + k]; n[k] = (int)g[6 + k];
        if (!(isfinite(o[k]) && isfinite(d[k]) && isfinite(s))) {  /* no proof: all of it */
            *a = box0; *b = box1;
            return 1;
        }
        vdsl_real q = floor((o[k] + s * d[k] - lo[k]) / h[k]);
        int ck = 0;
        if (q > (vdsl_real)0) ck = q < (vdsl_real)(n[k] - 1) ? (int)q : n[k] - 1;
        c[k] = ck;
        st[k] = d[k] > (vdsl_real)0 ? 1 : (d[k] < (vdsl_real)0 ? -1 : 0);
    }
    int in_run = 0;
    vdsl_real ra = s;
    /* every pass moves one axis index one cell (monotonically per axis): at most n0+n1+n2 */
    for (int guard = n[0] + n[1] + n[2] + 2; guard > 0; --guard) {
        int occ = vdsl_skip_occupied(g, c, n);
        if (occ && !in_run) {
            in_run = 1;
            ra = s;
        } else if (!occ && in_run) {
            if (s > t) { *a = ra; *b = s; return 1; }
            in_run = 0;                    /* a run that ended by t (a zero-length corner) */
        }
        vdsl_real te = box1;               /* where the ray leaves this cell (or the box) */
        int ax = -1;
        for (int k = 0; k < 3; ++k) {
            if (st[k] == 0) continue;
            vdsl_real bd = lo[k] + (vdsl_real)(c[k] + (st[k] > 0 ? 1 : 0)) * h[k];
            vdsl_real tk = (bd - o[k]) / d[k];
            if (tk < te) { te = tk; ax = k; }
        }
        if (ax < 0) {                      /* the box ends inside this cell */
            if (in_run) { *a = ra; *b = box1; return 1; }
            return 0;
        }
        if (te > s) s = te;
        c[ax] += st[ax];
        if (c[ax] < 0 || c[ax] >= n[ax]) break;   /* off the grid before box1: rounding */
    }
    *a = in_run ? ra : s;                  /* conservative: the rest may be non-empty */
    *b = box1;
    return 1;
}

#endif
