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
   [box0, box1] (the ray's interval in the volume's AABB): 1 and [*a, *b], or 0 if none.
   horizon: stop walking the run once it reaches this far past max(its start, t), returning 2
   and [*a, *b] with *b where the walk stopped (the run may go on; INFINITY: never). */
VDSL_INLINE int vdsl_skip_walk(VDSL_GLOBAL const float *g, const vdsl_real o[3],
                               const vdsl_real d[3], vdsl_real box0, vdsl_real box1,
                               vdsl_real t, vdsl_real horizon, vdsl_real *a, vdsl_real *b) {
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
        if (in_run && te - (ra > t ? ra : t) >= horizon) { *a = ra; *b = te; return 2; }
        if (te > s) s = te;
        c[ax] += st[ax];
        if (c[ax] < 0 || c[ax] >= n[ax]) break;   /* off the grid before box1: rounding */
    }
    *a = in_run ? ra : s;                  /* conservative: the rest may be non-empty */
    *b = box1;
    return 1;
}

VDSL_INLINE int vdsl_skip_next(VDSL_GLOBAL const float *g, const vdsl_real o[3],
                               const vdsl_real d[3], vdsl_real box0, vdsl_real box1,
                               vdsl_real t, vdsl_real *a, vdsl_real *b) {
    return vdsl_skip_walk(g, o, d, box0, box1, t, (vdsl_real)INFINITY, a, b);
}

/* ------------------------------------------------------------------------------------------
 * Lipschitz skipping (vdsl/scene/lipschitz.py, docs/marcher.md §3 "Lipschitz skipping").
 * The compiler proved, for volume v, a sub-expression s of its density (signed so that) the
 * compiled density is <= 0 wherever the compiled s >= thr0, that s is L-Lipschitz over the
 * (padded) box, and that the compiled s is within E of the real s there.  With
 * thr = thr0 + 2E (+ rounding) and inv_l <= 1/L, at a ray point p where s(p) > thr the
 * density is 0 in the ball of radius (s(p) - thr) / L around p, less the position rounding
 * of p and of the sample points (perr (|w| + 1): 2^-19 of the coordinates' and the ray
 * parameter's magnitude, far above the few ulps the march's o + t d is off).
 * The prelude defines, before including this file (VDSL_HAS_LIPSCHITZ):
 *     VDSL_INLINE VDSL_REAL vdsl_scene_lipschitz(VDSL_SCENE_DATA_T scene, int v,
 *                                                VDSL_REAL x, VDSL_REAL y, VDSL_REAL z);
 * (the signed s of volume v, compiled like the density).
 * vdsl_lip_next is vdsl_scene_next_interval for such a volume: inside the grid's runs (g; 0:
 * no grid, the whole box; each run walked at most 4 strides ahead, vdsl_skip_walk) it
 * sphere-traces from t, stepping over each proved ball, and stops where a ball is smaller
 * than gmin (not worth an evaluation): returns 1 and [a, b] with b the grid run's end, or 2
 * and [a, b] with b = a + max(stride, the distance over which s stays below thr) or where the
 * run's walk stopped: b is only where this answer stops looking (march.c vdsl_find_segment
 * does not merge past it, and asks again there); 0 when nothing is left before box1.  NaN s:
 * no skip.
 * ------------------------------------------------------------------------------------------ */
#if defined(VDSL_HAS_LIPSCHITZ) && VDSL_HAS_LIPSCHITZ
#ifndef VDSL_LIP_ITERS
#define VDSL_LIP_ITERS 48
#endif
VDSL_INLINE int vdsl_lip_next(VDSL_SCENE_DATA_T scene, int v, VDSL_GLOBAL const float *g,
                              const vdsl_real o[3], const vdsl_real d[3], vdsl_real box0,
                              vdsl_real box1, vdsl_real t, vdsl_real *a, vdsl_real *b,
                              vdsl_real thr, vdsl_real inv_l, vdsl_real perr, vdsl_real gmin,
                              vdsl_real stride) {
    const vdsl_real shrink = (vdsl_real)0.9999847412109375;   /* 1 - 2^-16 */
    const vdsl_real horizon = (vdsl_real)4 * stride;
    vdsl_real u = t, ra = (vdsl_real)0, rb = -(vdsl_real)INFINITY;
    int rc = 1;                             /* the run's code: 2 if rb is where the walk stopped */
    for (int it = 0; it < VDSL_LIP_ITERS; ++it) {
        if (!(u < rb)) {                    /* past the run known so far: the next one from u */
            if (g) {
                rc = vdsl_skip_walk(g, o, d, box0, box1, u, horizon, &ra, &rb);
                if (!rc) return 0;
            } else {
                if (!(box1 > u)) return 0;
                ra = box0; rb = box1; rc = 1;
            }
        }
        vdsl_real w = ra > u ? ra : u;      /* box0 <= w < rb <= box1, or w = rb (a point run) */
        vdsl_real s = vdsl_scene_lipschitz(scene, v, o[0] + w * d[0], o[1] + w * d[1],
                                           o[2] + w * d[2]);
        vdsl_real R = (s - thr) * inv_l;    /* the proved ball's radius (NaN: none) */
        vdsl_real gap = (R * shrink - perr * ((w < (vdsl_real)0 ? -w : w) + (vdsl_real)1)) * shrink;
        if (!(gap >= gmin)) {               /* no ball worth it (or NaN): non-empty from w */
            vdsl_real len = -R > stride ? -R : stride;
            vdsl_real e = w + len;
            if (!(e > w)) e = rb;
            if (e > rb && rc == 2 && g) {   /* deep inside: the run's end further on */
                vdsl_real a2, b2;
                int r2 = vdsl_skip_walk(g, o, d, box0, box1, w, e - w, &a2, &b2);
                if (r2 && a2 <= w && b2 > rb) { rb = b2; rc = r2; }   /* the same run, longer */
            }
            *a = w;
            if (!(e < rb)) { *b = rb; return rc; }
            *b = e;
            return 2;
        }
        u = w + gap;                        /* [w, w + gap] holds no sample with density */
        if (!(u < box1)) return 0;
    }
    vdsl_real e = u + stride;               /* a grazing ray: march a stretch, then ask again */
    *a = u;
    *b = (e > u && e < box1) ? e : box1;
    return 2;
}
#endif

#endif
