/* vdsl ray marcher (seed chapter 3).  One source for C99 and OpenCL C; see march.h for the
 * interface with generated scene code and docs/marcher.md for the mathematics.
 *
 * Compiled after the scene prelude (vdsl_scene_density, ... and the VDSL_* switches).  In
 * order: types and statistics; rays, AABBs and segments (algorithms 1-2); densities; THE
 * segment/lattice iterator that every march walks (vdsl_march_it: the primary march, the
 * secondary march and the DSM build); phase functions; the secondary march; deep shadow maps
 * (dsm.c, included here); camera; sample colour; the primary march; host entry points.
 */
#include "march.h"

#ifndef VDSL_OPENCL
#include <tgmath.h> /* exp/expm1/floor/... follow the argument type, as in OpenCL C */
#include <stddef.h>
#include <stdlib.h>
#endif

#if defined(VDSL_OPENCL)
  #if defined(cl_khr_fp64)     /* enabled by march.h */
    typedef double vdsl_preal; /* precision of the phase-function evaluation */
    #define VDSL_FF_TAYLOR 1e-4
  #else
    typedef float vdsl_preal;
    #define VDSL_FF_TAYLOR 2e-2
  #endif
  typedef long vdsl_i64;
#else
  typedef double vdsl_preal;
  #define VDSL_FF_TAYLOR 1e-4
  typedef int64_t vdsl_i64;
#endif

#define VR(x) ((vdsl_real)(x))
#define VDSL_PI_R VR(3.14159265358979323846)
#define VDSL_DENSITY_MAX VR(1e30)

typedef VDSL_GLOBAL const vdsl_render_params *vdsl_params_ptr;
typedef VDSL_GLOBAL const float *vdsl_dsm_ptr;

/* Private per-work-item statistics, flushed by the entry points. */
typedef struct vdsl_acc {
    int nan_count;
    int nonfinite_count;
    vdsl_i64 samples;
    int have_first;
    float fx, fy, fz;
} vdsl_acc;

VDSL_INLINE void vdsl_acc_init(vdsl_acc *a) {
    a->nan_count = 0; a->nonfinite_count = 0; a->samples = 0; a->have_first = 0;
    a->fx = a->fy = a->fz = 0.0f;
}

#ifndef VDSL_OPENCL
/* Adds a work-item's statistics to the caller's (host entry points, here and in dsm.c). */
static void vdsl_flush(const vdsl_acc *a, vdsl_render_stats *st) {
    if (!st) return;
    st->nan_count += a->nan_count;
    st->nonfinite_count += a->nonfinite_count;
    st->samples += a->samples;
    if (a->have_first && st->first_nan[3] == 0.0f) {
        st->first_nan[0] = a->fx; st->first_nan[1] = a->fy; st->first_nan[2] = a->fz;
        st->first_nan[3] = 1.0f;
    }
}
#endif

/* ---------------------------------------------------------------------------------------- */
/* hashing for jitter: deterministic, keyed by pixel, frame and seed (no RNG state)          */
/* ---------------------------------------------------------------------------------------- */
VDSL_INLINE uint32_t vdsl_hash32(uint32_t x) {
    x ^= x >> 16; x *= 0x7feb352du;
    x ^= x >> 15; x *= 0x846ca68bu;
    x ^= x >> 16;
    return x;
}
VDSL_INLINE vdsl_real vdsl_u01(uint32_t h) { /* [0, 1) with 24 bits */
    return VR((float)(h >> 8) * (1.0f / 16777216.0f));
}

/* ---------------------------------------------------------------------------------------- */
/* ray - AABB (slab method).  Robust for axis-parallel rays and +-0 direction components      */
/* (handled by an explicit branch, never 0*inf), rays starting inside (t0 < 0 is returned as  */
/* is; callers clip), and grazing rays (closed boxes: touching a face/edge/corner is a hit,   */
/* possibly of zero length).  Empty or NaN boxes never hit.                                   */
/* ---------------------------------------------------------------------------------------- */
VDSL_INLINE int vdsl_ray_box(VDSL_GLOBAL const float *lo, VDSL_GLOBAL const float *hi,
                             const vdsl_real o[3], const vdsl_real d[3],
                             vdsl_real *t0, vdsl_real *t1) {
    vdsl_real a = -VR(INFINITY), b = VR(INFINITY);
    for (int k = 0; k < 3; ++k) {
        vdsl_real l = VR(lo[k]), h = VR(hi[k]);
        if (!(l <= h)) return 0;
        if (d[k] == VR(0)) {           /* true for +0 and -0 */
            if (o[k] < l || o[k] > h) return 0;
        } else {
            /* division, not a reciprocal: (l - o) is finite or +-inf, d is non-zero, so no NaN */
            vdsl_real ta = (l - o[k]) / d[k], tb = (h - o[k]) / d[k];
            if (ta > tb) { vdsl_real s = ta; ta = tb; tb = s; }
            if (ta > a) a = ta;
            if (tb < b) b = tb;
        }
    }
    if (!(a <= b)) return 0;
    *t0 = a; *t1 = b;
    return 1;
}

/* Per-ray intervals of the volume AABBs, clipped to [t_lo, t_hi]. */
typedef struct vdsl_ray_iv {
    vdsl_real o[3], d[3];
    vdsl_real a[VDSL_MAX_VOLUMES], b[VDSL_MAX_VOLUMES];
    int ok[VDSL_MAX_VOLUMES];
} vdsl_ray_iv;

VDSL_INLINE void vdsl_ray_intervals(vdsl_params_ptr p, int nv, const vdsl_real o[3],
                                    const vdsl_real d[3], vdsl_real t_lo, vdsl_real t_hi,
                                    vdsl_ray_iv *r) {
    for (int k = 0; k < 3; ++k) { r->o[k] = o[k]; r->d[k] = d[k]; }
    for (int v = 0; v < nv; ++v) {
        vdsl_real a, b;
        int ok = vdsl_ray_box(p->vol_lo[v], p->vol_hi[v], o, d, &a, &b);
        if (ok) {
            if (a < t_lo) a = t_lo;
            if (b > t_hi) b = t_hi;
            ok = a <= b;
        }
        r->ok[v] = ok; r->a[v] = ok ? a : VR(0); r->b[v] = ok ? b : VR(0);
    }
}

/* First occupied interval [a, b] of volume v with b > t (strict): 1, or 2 where b is only
   where the hook stopped looking (the interval may go on: march.h (c)); 0 if none. */
VDSL_INLINE int vdsl_next_interval(VDSL_SCENE_DATA_T scene, const vdsl_ray_iv *r, int v,
                                   vdsl_real t, vdsl_real *a, vdsl_real *b) {
    if (!r->ok[v] || !(r->b[v] > t)) return 0;
#if defined(VDSL_HAS_INTERVAL_HOOK) && VDSL_HAS_INTERVAL_HOOK
    return vdsl_scene_next_interval(scene, v, r->o, r->d, r->a[v], r->b[v], t, a, b);
#else
    (void)scene;
    *a = r->a[v]; *b = r->b[v];
    return 1;
#endif
}

/* The corrected FindClosestSegment (seed algorithm 2; see docs/marcher.md): the connected
 * component [lo, hi] of (union of the volumes' intervals) intersected with [t, inf) that is
 * closest to t, intervals that touch counted as connected.  Returns 0 when no interval ends
 * after t.  The returned hi is > t, or the segment is a single point lo = hi > t, so a caller
 * that continues from t = hi advances strictly through a finite set of endpoints: the loop of
 * algorithm 1 terminates, and the segments are exactly the union of the intervals. */
VDSL_INLINE int vdsl_find_segment(VDSL_SCENE_DATA_T scene, const vdsl_ray_iv *r, int nv,
                                  vdsl_real t, vdsl_real *seg_lo, vdsl_real *seg_hi) {
    vdsl_real lo = VR(INFINITY);
    /* nv is a runtime count up to VDSL_MAX_VOLUMES (the test hooks pass p->num_volumes) */
    vdsl_real fa[VDSL_MAX_VOLUMES], fb[VDSL_MAX_VOLUMES];
    int fr[VDSL_MAX_VOLUMES];
    int found = 0;
    for (int v = 0; v < nv; ++v) {
        vdsl_real a = VR(0), b = VR(0);
        fr[v] = vdsl_next_interval(scene, r, v, t, &a, &b);
        if (fr[v]) {
            if (a < t) a = t;
            if (!found || a < lo) lo = a;
            found = 1;
        }
        fa[v] = a; fb[v] = b;
    }
    if (!found) return 0;
    /* The first answers that start at lo already give the intervals holding lo (asking again
       at lo would cost the hooks another search).  Splitting a component anywhere is allowed
       (the next search starts where this segment ends, and march_next snaps both ends to the
       lattice), so a "provisional" end (2: a Lipschitz hook stopped looking there) stops the
       merging: the hook is asked again only once the march gets there. */
    vdsl_real hi = lo;
    int more = 1;
    for (int v = 0; v < nv; ++v)
        if (fr[v] && fa[v] <= lo) {
            if (fb[v] > hi) hi = fb[v];
            if (fr[v] == 2) more = 0;
        }
    int changed = more;
    while (changed) {           /* hi strictly increases through interval ends: terminates */
        changed = 0;
        for (int v = 0; v < nv; ++v) {
            vdsl_real a, b;
            int rr = vdsl_next_interval(scene, r, v, hi, &a, &b);
            if (rr && a <= hi) {
                hi = b;
                if (rr == 2) { changed = 0; break; }
                changed = 1;
            }
        }
    }
    *seg_lo = lo; *seg_hi = hi;
    return 1;
}

/* ---------------------------------------------------------------------------------------- */
/* density with masking by the volumes' ray intervals and NaN accounting                      */
/* ---------------------------------------------------------------------------------------- */
VDSL_INLINE vdsl_real vdsl_sanitize_density(vdsl_real r, vdsl_real x, vdsl_real y, vdsl_real z,
                                            vdsl_acc *acc) {
    if (isnan(r)) {
        if (!acc->have_first) { acc->have_first = 1; acc->fx = (float)x; acc->fy = (float)y; acc->fz = (float)z; }
        acc->nan_count += 1;
        return VR(0);
    }
    if (!(r > VR(0))) return VR(0);
    return r < VDSL_DENSITY_MAX ? r : VDSL_DENSITY_MAX;
}

/* Total density at ray parameter t; per-volume densities into rv (may be NULL).  Volume v
   counts iff t_mask lies in its ray interval: t_mask is the midpoint of the sub-interval
   being integrated, so end-point samples (linear mode) take the one-sided limit. */
VDSL_INLINE vdsl_real vdsl_density_m(VDSL_SCENE_DATA_T scene, const vdsl_ray_iv *r, int nv,
                                     vdsl_real t, vdsl_real t_mask, vdsl_real *rv, vdsl_acc *acc) {
    vdsl_real x = r->o[0] + t * r->d[0], y = r->o[1] + t * r->d[1], z = r->o[2] + t * r->d[2];
    vdsl_real sum = VR(0);
    acc->samples += 1;
    for (int v = 0; v < nv; ++v) {
        vdsl_real rho = VR(0);
        if (r->ok[v] && t_mask >= r->a[v] && t_mask <= r->b[v])
            rho = vdsl_sanitize_density(vdsl_scene_density(scene, v, x, y, z), x, y, z, acc);
        if (rv) rv[v] = rho;
        sum += rho;
    }
    return sum;
}

/* ---------------------------------------------------------------------------------------- */
/* batched density (C only): VDSL_BATCH samples of one ray per call of the scene's vector    */
/* entry, instead of one scalar call per sample                                               */
/* ---------------------------------------------------------------------------------------- */
/* The prelude sets VDSL_BATCH (> 1) and, with VDSL_HAS_DENSITY_BATCH, defines
       VDSL_INLINE void vdsl_scene_density_n(VDSL_SCENE_DATA_T scene, int v, int n,
           const vdsl_real *x, const vdsl_real *y, const vdsl_real *z, vdsl_real *out);
   giving out[j] = vdsl_scene_density(scene, v, x[j], y[j], z[j]) for j < n <= VDSL_BATCH,
   bit for bit (the generated vector point functions are tested bitwise against the scalar
   ones).  The loops below then consume the batch's samples in order with the same arithmetic
   as the one-sample loop, so the image is the same; only stats.samples grows by the samples a
   ray that terminates inside a batch evaluated and did not use (< VDSL_BATCH per ray). */
#ifndef VDSL_BATCH
#define VDSL_BATCH 1
#endif
#if defined(VDSL_OPENCL)           /* a work-item is already one lane of the device's vectors */
#undef VDSL_BATCH
#define VDSL_BATCH 1
#endif
#if VDSL_BATCH > 1
#if !(defined(VDSL_HAS_DENSITY_BATCH) && VDSL_HAS_DENSITY_BATCH)
/* no vector entry: the scalar one per sample (the batched loops stay testable without one) */
VDSL_INLINE void vdsl_scene_density_n(VDSL_SCENE_DATA_T scene, int v, int n, const vdsl_real *x,
                                      const vdsl_real *y, const vdsl_real *z, vdsl_real *out) {
    for (int j = 0; j < n; ++j) out[j] = vdsl_scene_density(scene, v, x[j], y[j], z[j]);
}
#endif
/* sum[j], rv[j][v] (rv may be NULL) for the samples at t[j] masked at tm[j], j < n: what n
   calls of vdsl_density_m give, NaN accounting in the same order */
VDSL_INLINE void vdsl_density_batch(VDSL_SCENE_DATA_T scene, const vdsl_ray_iv *r, int n,
                                    const vdsl_real *t, const vdsl_real *tm, vdsl_real *sum,
                                    vdsl_real (*rv)[VDSL_NUM_VOLUMES], vdsl_acc *acc) {
    vdsl_real x[VDSL_BATCH], y[VDSL_BATCH], z[VDSL_BATCH];
    vdsl_real gx[VDSL_BATCH], gy[VDSL_BATCH], gz[VDSL_BATCH], g[VDSL_BATCH];
    vdsl_real raw[VDSL_NUM_VOLUMES][VDSL_BATCH];
    int in[VDSL_NUM_VOLUMES][VDSL_BATCH];
    for (int j = 0; j < n; ++j) {
        x[j] = r->o[0] + t[j] * r->d[0]; y[j] = r->o[1] + t[j] * r->d[1]; z[j] = r->o[2] + t[j] * r->d[2];
    }
    for (int v = 0; v < VDSL_NUM_VOLUMES; ++v) {
        int m = 0;      /* the samples inside volume v's interval, gathered */
        for (int j = 0; j < n; ++j) {
            in[v][j] = r->ok[v] && tm[j] >= r->a[v] && tm[j] <= r->b[v];
            if (in[v][j]) { gx[m] = x[j]; gy[m] = y[j]; gz[m] = z[j]; ++m; }
        }
        if (m) vdsl_scene_density_n(scene, v, m, gx, gy, gz, g);
        m = 0;
        for (int j = 0; j < n; ++j) raw[v][j] = in[v][j] ? g[m++] : VR(0);
    }
    acc->samples += n;
    for (int j = 0; j < n; ++j) {
        vdsl_real s = VR(0);
        for (int v = 0; v < VDSL_NUM_VOLUMES; ++v) {
            vdsl_real rho = in[v][j] ? vdsl_sanitize_density(raw[v][j], x[j], y[j], z[j], acc) : VR(0);
            if (rv) rv[j][v] = rho;
            s += rho;
        }
        sum[j] = s;
    }
}
/* vdsl_density_batch over any n, VDSL_BATCH at a time */
VDSL_INLINE void vdsl_density_many(VDSL_SCENE_DATA_T scene, const vdsl_ray_iv *r, int n,
                                   const vdsl_real *t, const vdsl_real *tm, vdsl_real *sum,
                                   vdsl_real (*rv)[VDSL_NUM_VOLUMES], vdsl_acc *acc) {
    for (int j = 0; j < n; j += VDSL_BATCH) {
        int m = n - j < VDSL_BATCH ? n - j : VDSL_BATCH;
        vdsl_density_batch(scene, r, m, t + j, tm + j, sum + j, rv ? rv + j : 0, acc);
    }
}
#endif

/* The next volume-interval end point after t (INFINITY if none).  Sub-intervals of the march
   end at these "events" as well as at lattice points, so each sub-interval lies wholly inside
   or outside every volume: AABB boundaries inside a merged segment are integrated exactly. */
VDSL_INLINE vdsl_real vdsl_next_event(const vdsl_ray_iv *r, int nv, vdsl_real t) {
    vdsl_real e = VR(INFINITY);
#if VDSL_NUM_VOLUMES > 1
    for (int v = 0; v < nv; ++v) {
        if (!r->ok[v]) continue;
        if (r->a[v] > t && r->a[v] < e) e = r->a[v];
        if (r->b[v] > t && r->b[v] < e) e = r->b[v];
    }
#else
    (void)r; (void)nv; (void)t;
#endif
    return e;
}

/* ---------------------------------------------------------------------------------------- */
/* the segment/lattice iterator: the one loop of every march (primary, secondary, DSM build) */
/* ---------------------------------------------------------------------------------------- */
/* Walks the pieces [a, b] of a ray r (intervals from vdsl_ray_intervals) from t0 to t_end:
   the segments of the volumes' intervals (vdsl_find_segment, AABB skipping), each cut at the
   lattice points t_k = (k + off) h of the RAY (measured from its origin, so sample positions
   do not depend on where a segment or a piece starts), at the volume events inside it
   (vdsl_next_event: each piece lies wholly inside or outside every volume) and at t_end.

       vdsl_march_it it;
       vdsl_march_begin(&it, t0, t_end, h, off);
       while (vdsl_march_next(scene, &r, &it)) { ... it.a, it.b, it.fresh, it.k ... }

   A consumer may stop at any piece.  State is plain values: pbrt-v4's single majorant
   iterator is the model (no callbacks, which OpenCL C lacks). */
typedef struct vdsl_march_it {
    vdsl_real a, b;      /* the current piece (b > a, or a = b for a single-point segment) */
    vdsl_i64 k;          /* lattice counter (after an event: of the lattice point before it);
                            keys the sampled mode's jitter */
    int fresh;           /* the piece starts a segment or follows an event (linear mode
                            re-evaluates the density at a) */
    /* iteration state */
    vdsl_real t, t_end;  /* where the next segment search starts; where pieces stop */
    vdsl_real h, off;    /* the lattice (k + off) h */
    vdsl_real s1, ev;    /* end of the current segment; the next event in it */
    int in_seg, next_fresh;
} vdsl_march_it;

VDSL_INLINE void vdsl_march_begin(vdsl_march_it *it, vdsl_real t0, vdsl_real t_end,
                                  vdsl_real h, vdsl_real off) {
    it->a = it->b = t0;
    it->k = 0;
    it->fresh = it->next_fresh = 1;
    it->t = t0; it->t_end = t_end;
    it->h = h; it->off = off;
    it->s1 = t0; it->ev = VR(INFINITY);
    it->in_seg = 0;
}

#if defined(VDSL_HAS_INTERVAL_HOOK) && VDSL_HAS_INTERVAL_HOOK
/* With an interval hook a segment may begin and end inside the boxes, off the lattice.  Widened
   to the lattice points around it, but never before the search start it->t nor past t_end or
   the boxes holding its ends (those limits are piece ends of the hook-free march too), its
   pieces are exactly pieces of the march without the hook: skipping changes no sample
   position, and where the hook's gaps hold no density, no value (docs/marcher.md §3). */
VDSL_INLINE void vdsl_snap_segment(const vdsl_ray_iv *r, const vdsl_march_it *it,
                                   vdsl_real *s0, vdsl_real *s1) {
    vdsl_real lo = *s0, hi = *s1, blo = lo, bhi = hi;
    for (int v = 0; v < VDSL_NUM_VOLUMES; ++v) {
        if (!r->ok[v]) continue;
        if (r->a[v] <= lo && lo <= r->b[v] && r->a[v] < blo) blo = r->a[v];
        if (r->a[v] <= hi && hi <= r->b[v] && r->b[v] > bhi) bhi = r->b[v];
    }
    vdsl_i64 k = (vdsl_i64)floor(lo / it->h - it->off);
    vdsl_real q = ((vdsl_real)k + it->off) * it->h;     /* the iterator's own lattice formula */
    while (q > lo) { --k; q = ((vdsl_real)k + it->off) * it->h; }
    if (q < it->t) q = it->t;
    if (q < blo) q = blo;
    *s0 = q;
    k = (vdsl_i64)ceil(hi / it->h - it->off);
    q = ((vdsl_real)k + it->off) * it->h;
    while (q < hi) { ++k; q = ((vdsl_real)k + it->off) * it->h; }
    if (q > bhi) q = bhi;
    if (q > it->t_end) q = it->t_end;
    *s1 = q;
}
#endif

/* The next piece into it->a, it->b (1), or 0 when the ray is done.  Termination: within a
   segment every piece advances a (the lattice counter grows until a lattice point passes a;
   b stops at events and the segment end, which lie beyond a); segments advance as in
   vdsl_find_segment. */
VDSL_INLINE int vdsl_march_next(VDSL_SCENE_DATA_T scene, const vdsl_ray_iv *r, vdsl_march_it *it) {
    for (;;) {
        if (it->in_seg) {
            vdsl_real a = it->b;            /* the previous piece's end (the segment start) */
            while (a < it->s1) {
                ++it->k;
                vdsl_real b = ((vdsl_real)it->k + it->off) * it->h;
                if (!(b > a)) continue;     /* float rounding near a lattice point */
                if (b > it->ev) { b = it->ev; --it->k; }   /* stop at the event, keep the lattice point */
                if (b > it->s1) b = it->s1;
                it->a = a; it->b = b;
                it->fresh = it->next_fresh;
                it->next_fresh = b >= it->ev;
                if (it->next_fresh) it->ev = vdsl_next_event(r, VDSL_NUM_VOLUMES, b);
                return 1;
            }
            it->t = it->s1;
            it->in_seg = 0;
        }
        vdsl_real s0, s1;
        if (!(it->t < it->t_end)
            || !vdsl_find_segment(scene, r, VDSL_NUM_VOLUMES, it->t, &s0, &s1)
            || s0 >= it->t_end)
            return 0;
        if (s1 > it->t_end) s1 = it->t_end;
#if defined(VDSL_HAS_INTERVAL_HOOK) && VDSL_HAS_INTERVAL_HOOK
        vdsl_snap_segment(r, it, &s0, &s1);
#endif
        it->k = (vdsl_i64)floor(s0 / it->h - it->off);
        it->b = s0;
        it->s1 = s1;
        it->ev = vdsl_next_event(r, VDSL_NUM_VOLUMES, s0);
        it->next_fresh = 1;
        it->in_seg = 1;
    }
}

/* ---------------------------------------------------------------------------------------- */
/* phase functions, normalised over the sphere.  c = cos(theta) = n_P . n^L with n_P the ray  */
/* direction (camera -> point) and n^L the unit vector point -> light: c = 1 when the light    */
/* is straight behind the point as seen from the camera, i.e. light continuing forward to the  */
/* camera: g > 0 (HG) is forward scattering.                                                   */
/* ---------------------------------------------------------------------------------------- */
VDSL_INLINE vdsl_real vdsl_phase_iso(void) {
    return VR(1) / (VR(4) * VDSL_PI_R);
}

VDSL_INLINE vdsl_real vdsl_phase_hg(vdsl_params_ptr p, vdsl_real c) {   /* (3.8) */
    /* Cancellation-free as |g| -> 1 (docs/stability.md): 1 + g^2 - 2gc is written as a sum of
       two non-negative terms, (1 - g)^2 + 2g(1 - c) for g >= 0 and (1 + g)^2 - 2g(1 + c) for
       g < 0, and 1 - g^2 as (1 - g)(1 + g).  |g| is clamped to 1 - 2^-24: a g that the checker
       accepted (|g| < 1) may round to +-1 in the float parameter block, where (3.8) is 0/0. */
    const vdsl_real gmax = VR(0.99999994039535522);   /* 1 - 2^-24 */
    vdsl_real g = VR(p->phase_g);
    if (g > gmax) g = gmax;
    if (g < -gmax) g = -gmax;
    vdsl_real den = g >= VR(0) ? (VR(1) - g) * (VR(1) - g) + VR(2) * g * (VR(1) - c)
                               : (VR(1) + g) * (VR(1) + g) - VR(2) * g * (VR(1) + c);
    return (VR(1) - g) * (VR(1) + g) / (VR(4) * VDSL_PI_R * den * sqrt(den));
}

/* Fournier-Forand (3.9-3.12), cancellation-free form:
   with s2 = sin^2(theta/2) = (1 - cos)/2, k = delta_180, delta = k s2, the bracket of 3.9 is
   B = (1 - k)(delta^nu - 1) + nu (1 - delta)(1 - 1/s2)  (using delta/s2 = k), and
   P = B / (4 pi (1-delta)^2 delta^nu) + c2 (3 cos^2 - 1).
   B has a double zero at delta = 1 (a removable 0/0 inside the sphere when k > 1): Taylor there.
   theta -> 0: P ~ theta^(-2(1+nu)) is integrable but infinite; s2 is clamped at 1e-30.
   theta = pi: s2 = 1 exactly, nothing special. */
VDSL_INLINE vdsl_preal vdsl_phase_ff(vdsl_params_ptr p, vdsl_preal cc) {
    vdsl_preal nu = (vdsl_preal)p->ff_nu, k = (vdsl_preal)p->ff_k;
    vdsl_preal s2 = ((vdsl_preal)1 - cc) * (vdsl_preal)0.5;
    if (!(s2 > (vdsl_preal)1e-30)) s2 = (vdsl_preal)1e-30;
    if (s2 > (vdsl_preal)1) s2 = (vdsl_preal)1;
    vdsl_preal delta = k * s2;
    vdsl_preal e = delta - (vdsl_preal)1;
    vdsl_preal ldel = log(delta);
    vdsl_preal q; /* B / (1 - delta)^2 */
    if (fabs(e) < (vdsl_preal)VDSL_FF_TAYLOR) {
        q = (vdsl_preal)p->ff_b2 + (vdsl_preal)p->ff_b3 * e;
    } else {
        vdsl_preal B = ((vdsl_preal)1 - k) * expm1(nu * ldel)
                     + nu * ((vdsl_preal)1 - delta) * ((vdsl_preal)1 - (vdsl_preal)1 / s2);
        q = B / (e * e);
    }
    vdsl_preal A = q * exp(-nu * ldel) / ((vdsl_preal)4 * (vdsl_preal)3.14159265358979323846);
    return A + (vdsl_preal)p->ff_c2 * ((vdsl_preal)3 * cc * cc - (vdsl_preal)1);
}

VDSL_INLINE vdsl_real vdsl_phase(vdsl_params_ptr p, vdsl_real c) {
    if (c > VR(1)) c = VR(1);
    if (c < VR(-1)) c = VR(-1);
#if VDSL_PHASE == VDSL_PHASE_HG
    return vdsl_phase_hg(p, c);
#elif VDSL_PHASE == VDSL_PHASE_FF
    return (vdsl_real)vdsl_phase_ff(p, (vdsl_preal)c);
#else
    (void)p;
    return vdsl_phase_iso();
#endif
}

/* ---------------------------------------------------------------------------------------- */
/* integral of density along a ray: shared by the secondary march (3.5) and the DSM build    */
/* ---------------------------------------------------------------------------------------- */
VDSL_INLINE vdsl_real vdsl_shadow_h(vdsl_params_ptr p) {
    return VR(p->shadow_step > 0.0f ? p->shadow_step : p->step);
}
/* kappa * integral > tau_max means T^L < threshold: integration stops there */
VDSL_INLINE vdsl_real vdsl_shadow_lim(vdsl_params_ptr p) {
    vdsl_real kappa = VR(p->kappa);
    return kappa > VR(0) ? VR(p->tau_max) / kappa : VR(INFINITY);
}

/* Adds the integral of density over [t0, t1] of ray r (intervals from vdsl_ray_intervals) to
   *sum: the iterator's pieces with lattice k h from the ray origin, midpoint samples.
   Because the lattice belongs to the ray, not to the piece, integrating [0, D] in pieces
   visits the same lattice points as in one go (plus the piece ends).  Returns 1 (and stops)
   once *sum > lim. */
VDSL_INLINE int vdsl_integrate_piece(VDSL_SCENE_DATA_T scene, const vdsl_ray_iv *r,
                                     vdsl_real t0, vdsl_real t1, vdsl_real h, vdsl_real lim,
                                     vdsl_real *sum, vdsl_acc *acc) {
    vdsl_real integral = *sum;
    vdsl_march_it it;
    vdsl_march_begin(&it, t0, t1, h, VR(0));
#if VDSL_BATCH > 1
    for (;;) {          /* VDSL_BATCH pieces ahead, then consumed in order */
        vdsl_real qa[VDSL_BATCH], qb[VDSL_BATCH], qt[VDSL_BATCH], qrho[VDSL_BATCH];
        int n = 0;
        while (n < VDSL_BATCH && vdsl_march_next(scene, r, &it)) {
            qa[n] = it.a; qb[n] = it.b; qt[n] = VR(0.5) * (it.a + it.b); ++n;
        }
        if (n) vdsl_density_batch(scene, r, n, qt, qt, qrho, 0, acc);
        for (int j = 0; j < n; ++j) {
            integral += qrho[j] * (qb[j] - qa[j]);
            if (integral > lim) { *sum = integral; return 1; }   /* T^L < threshold */
        }
        if (n < VDSL_BATCH) break;
    }
#else
    while (vdsl_march_next(scene, r, &it)) {
        vdsl_real tm = VR(0.5) * (it.a + it.b);
        vdsl_real rho = vdsl_density_m(scene, r, VDSL_NUM_VOLUMES, tm, tm, 0, acc);
        integral += rho * (it.b - it.a);
        if (integral > lim) { *sum = integral; return 1; }   /* T^L < threshold */
    }
#endif
    *sum = integral;
    return 0;
}

/* secondary march: integral of density (no kappa) from x along unit n over [0, D] (eq. 3.5
   without the exp, eq. 3.29); lattice k * shadow_step from x. */
VDSL_INLINE vdsl_real vdsl_shadow_integral(vdsl_params_ptr p, VDSL_SCENE_DATA_T scene,
                                           const vdsl_real x[3], const vdsl_real n[3],
                                           vdsl_real D, vdsl_acc *acc) {
    vdsl_ray_iv r;
    vdsl_ray_intervals(p, VDSL_NUM_VOLUMES, x, n, VR(0), D, &r);
    vdsl_real integral = VR(0);
    vdsl_integrate_piece(scene, &r, VR(0), D, vdsl_shadow_h(p), vdsl_shadow_lim(p), &integral, acc);
    return integral;
}

/* deep shadow maps: lookup (used by the sample colour below) and build */
#include "dsm.c"

/* ---------------------------------------------------------------------------------------- */
/* camera (seed 3.4, with u_C = n_C x v_C so that +x is on the right; see docs/marcher.md)   */
/* ---------------------------------------------------------------------------------------- */
VDSL_INLINE void vdsl_camera_ray_p(vdsl_params_ptr p, vdsl_real px, vdsl_real py, vdsl_preal d[3]) {
    /* px, py: pixel coordinates of the sample, (0,0) the top-left corner of the image.
       Normalised image coordinates: x right, y up (3.35).  Computed in vdsl_preal (double
       where available): at a narrow field of view the pixel offsets u, v are tiny against
       n_C and a float sum would quantise them (docs/stability.md, far coordinates). */
    vdsl_preal xn = (vdsl_preal)px / (vdsl_preal)p->width;
    vdsl_preal yn = (vdsl_preal)1 - (vdsl_preal)py / (vdsl_preal)p->height;
    vdsl_preal u = ((vdsl_preal)2 * xn - (vdsl_preal)1) * (vdsl_preal)p->tan_u;
    vdsl_preal v = ((vdsl_preal)2 * yn - (vdsl_preal)1) * (vdsl_preal)p->tan_v;
    vdsl_preal len2 = (vdsl_preal)0;
    for (int k = 0; k < 3; ++k) {    /* q + n_C (3.36), normalised (3.37) */
        d[k] = u * (vdsl_preal)p->cam_u[k] + v * (vdsl_preal)p->cam_v[k] + (vdsl_preal)p->cam_n[k];
        len2 += d[k] * d[k];
    }
    vdsl_preal inv = (vdsl_preal)1 / sqrt(len2);
    for (int k = 0; k < 3; ++k) d[k] *= inv;
}

VDSL_INLINE void vdsl_camera_ray(vdsl_params_ptr p, vdsl_real px, vdsl_real py, vdsl_real d[3]) {
    vdsl_preal dp[3];
    vdsl_camera_ray_p(p, px, py, dp);
    for (int k = 0; k < 3; ++k) d[k] = (vdsl_real)dp[k];
}

/* ---------------------------------------------------------------------------------------- */
/* colour of a sample: c^T = c^E + c^S c^I (3.3, 3.7)                                         */
/* ---------------------------------------------------------------------------------------- */
VDSL_INLINE vdsl_real vdsl_clean(vdsl_real c, vdsl_acc *acc) {
    if (isfinite(c)) return c;
    acc->nonfinite_count += 1;
    return VR(0);
}

VDSL_INLINE void vdsl_sample_color(vdsl_params_ptr p, VDSL_SCENE_DATA_T scene, vdsl_dsm_ptr dsm,
                                   const vdsl_ray_iv *r, vdsl_real t, const vdsl_real *rv,
                                   vdsl_real rho, vdsl_real out[3], vdsl_acc *acc) {
    vdsl_real x[3];
    for (int k = 0; k < 3; ++k) { x[k] = r->o[k] + t * r->d[k]; out[k] = VR(0); }
    /* mixing weights: density proportions; where the sample's density is 0 (possible in linear
       and sampled modes) equal weights over the volumes whose interval holds t */
    vdsl_real w[VDSL_NUM_VOLUMES];
    if (rho > VR(0)) {
        for (int v = 0; v < VDSL_NUM_VOLUMES; ++v) w[v] = rv[v] / rho;
    } else {
        int cnt = 0;
        for (int v = 0; v < VDSL_NUM_VOLUMES; ++v) {
            w[v] = (r->ok[v] && t >= r->a[v] && t <= r->b[v]) ? VR(1) : VR(0);
            cnt += w[v] > VR(0);
        }
        for (int v = 0; v < VDSL_NUM_VOLUMES; ++v) w[v] = cnt ? w[v] / (vdsl_real)cnt : VR(0);
    }
#if VDSL_HAS_EMISSION
    for (int v = 0; v < VDSL_NUM_VOLUMES; ++v) {
        if (w[v] > VR(0)) {
            vdsl_real e[3];
            vdsl_scene_emission(scene, v, x[0], x[1], x[2], e);
            for (int k = 0; k < 3; ++k) out[k] += w[v] * vdsl_clean(e[k], acc);
        }
    }
#endif
#if VDSL_HAS_SCATTER && VDSL_NUM_LIGHTS > 0
    vdsl_real cs[3] = {VR(0), VR(0), VR(0)};
    for (int v = 0; v < VDSL_NUM_VOLUMES; ++v) {
        if (w[v] > VR(0)) {
            vdsl_real c[3];
            vdsl_scene_color(scene, v, x[0], x[1], x[2], c);
            for (int k = 0; k < 3; ++k) cs[k] += w[v] * vdsl_clean(c[k], acc);
        }
    }
    vdsl_real ci[3] = {VR(0), VR(0), VR(0)};
    for (int l = 0; l < VDSL_NUM_LIGHTS; ++l) {
        vdsl_real nl[3], D2 = VR(0);
        for (int k = 0; k < 3; ++k) { nl[k] = VR(p->light_pos[l][k]) - x[k]; D2 += nl[k] * nl[k]; }
        vdsl_real D = sqrt(D2);
        vdsl_real cth = VR(1);
        if (D > VR(0)) {
            cth = VR(0);
            for (int k = 0; k < 3; ++k) { nl[k] /= D; cth += nl[k] * r->d[k]; }
        }
        vdsl_real TL = VR(1);
        int method = VDSL_LIGHT_SHADOW(l);
        if (method == VDSL_SHADOW_DSM && dsm && p->dsm_dims[l][0] > 0) {
            TL = exp(-VR(p->kappa) * VDSL_DSM_LOOKUP(p, dsm, l, x));
        } else if (method != VDSL_SHADOW_NONE && D > VR(0)) {
            TL = exp(-VR(p->kappa) * vdsl_shadow_integral(p, scene, x, nl, D, acc));
        }
        vdsl_real f = TL * vdsl_phase(p, cth);
        int fo = p->light_falloff[l];    /* c^L / D^p; none (0) leaves f untouched */
        if (fo > 0 && D > VR(0)) f /= fo == 2 ? D2 : fo == 1 ? D : D2 * D;
        for (int k = 0; k < 3; ++k) ci[k] += VR(p->light_color[l][k]) * f;
    }
    for (int k = 0; k < 3; ++k) out[k] += cs[k] * ci[k];
#else
    (void)p; (void)dsm;
#endif
}

/* ---------------------------------------------------------------------------------------- */
/* deep output (vdslc render --deep, docs/deep.md): the pieces of a pixel's march merged into */
/* at most `cap` samples [Z, ZBack, R, G, B, A], front to back                                 */
/* ---------------------------------------------------------------------------------------- */
/* Merge rule: equal-opacity bins.  A piece with density whose front sees the pixel's alpha so
   far A_front = 1 - T lies in bin floor(cap * A_front) (at most cap - 1); it opens a new sample
   when that bin is past the open sample's, or when it does not touch the open sample's back
   (empty space between them), as long as fewer than cap samples exist; otherwise it is merged
   into the open sample: alpha 1 - prod(1 - a_i) (optical depths add), colour the over-composite
   of its pieces, sum_i c_i prod_{j<i} (1 - a_j).  Flattening the samples front to back (over)
   is the flat pixel up to rounding.  Z and ZBack are camera-space depths (OpenEXR's
   worldToCamera z): ray distance times the cosine of the ray's angle to the view axis. */
typedef struct vdsl_deep {
    float *out;              /* cap x 6 floats: Z, ZBack, R, G, B, A (premultiplied) */
    int cap, n;              /* capacity (deep_samples); samples opened */
    int bin;                 /* the open sample's bin */
    vdsl_real front, back;   /* its ray parameters */
    vdsl_real tau, T, L[3];  /* its optical depth, transmittance and colour so far */
    vdsl_preal zs, shift;    /* depth per unit ray parameter; the local frame's shift */
} vdsl_deep;

/* non-finite values read as 0, as vdsl_clean does, but not counted again: the flat pixel's
   cleaning already counts them */
VDSL_INLINE float vdsl_deep_f(vdsl_real x) { return isfinite(x) ? (float)x : 0.0f; }

VDSL_INLINE void vdsl_deep_close(vdsl_deep *d) {
    if (d->n == 0) return;
    float *o = d->out + 6 * (d->n - 1);
    o[0] = (float)(((vdsl_preal)d->front + d->shift) * d->zs);
    o[1] = (float)(((vdsl_preal)d->back + d->shift) * d->zs);
    for (int q = 0; q < 3; ++q) o[2 + q] = vdsl_deep_f(d->L[q]);
    o[5] = vdsl_deep_f(-expm1(-d->tau));
}

/* the piece [a, b] with optical depth tau, colour c (3.3; NULL: none), seen through the
   pixel's optical depth tau_front */
VDSL_INLINE void vdsl_deep_add(vdsl_deep *d, vdsl_real a, vdsl_real b, vdsl_real tau,
                               const vdsl_real *c, vdsl_real tau_front) {
    int bin = (int)((vdsl_real)d->cap * -expm1(-tau_front));
    if (bin > d->cap - 1) bin = d->cap - 1;
    if (d->n == 0 || (d->n < d->cap && (bin > d->bin || a > d->back))) {
        vdsl_deep_close(d);
        d->n += 1;
        d->bin = bin;
        d->front = a;
        d->tau = VR(0); d->T = VR(1);
        d->L[0] = d->L[1] = d->L[2] = VR(0);
    }
    if (c) {
        vdsl_real wgt = d->T * -expm1(-tau);
        for (int q = 0; q < 3; ++q) d->L[q] += c[q] * wgt;
    }
    d->T *= exp(-tau);
    d->tau += tau;
    d->back = b;
}

/* One piece [a, b] (midpoint tm, length ds = b - a) of the primary march with mean density
   rho_mean (its sample at tm: rho, per volume rv): its colour into L (3.23) and its
   transmittance into T (3.24), and into the deep samples when deep is not NULL.  Returns 0
   once T < threshold (early termination). */
VDSL_INLINE int vdsl_march_absorb(vdsl_params_ptr p, VDSL_SCENE_DATA_T scene, vdsl_dsm_ptr dsm,
                                  const vdsl_ray_iv *r, vdsl_real a, vdsl_real b, vdsl_real tm,
                                  vdsl_real ds,
                                  vdsl_real rho_mean, vdsl_real rho, const vdsl_real *rv,
                                  vdsl_real *T, vdsl_real *tau_sum, vdsl_real L[3], vdsl_acc *acc,
                                  vdsl_deep *deep) {
    if (!(rho_mean > VR(0))) return 1;
    vdsl_real tau = VR(p->kappa) * rho_mean * ds;
#if VDSL_HAS_EMISSION || (VDSL_HAS_SCATTER && VDSL_NUM_LIGHTS > 0)
    vdsl_real one_minus_dT = -expm1(-tau);   /* 1 - Delta T, exact for thin steps */
    vdsl_real c[3];
    vdsl_sample_color(p, scene, dsm, r, tm, rv, rho, c, acc);
    vdsl_real wgt = *T * one_minus_dT;
    for (int q = 0; q < 3; ++q) L[q] += c[q] * wgt;                                       /* 3.23 */
    if (deep) vdsl_deep_add(deep, a, b, tau, c, *tau_sum);
#else
    (void)scene; (void)dsm; (void)r; (void)tm; (void)rho; (void)rv; (void)L; (void)acc;
    if (deep) vdsl_deep_add(deep, a, b, tau, 0, *tau_sum);
#endif
    *T *= exp(-tau);                                                                       /* 3.24 */
    *tau_sum += tau;
    return *T >= VR(p->threshold);
}

/* ---------------------------------------------------------------------------------------- */
/* the primary march (3.22-3.24) of one pixel                                                 */
/* ---------------------------------------------------------------------------------------- */
VDSL_INLINE void vdsl_march_pixel(vdsl_params_ptr p, VDSL_SCENE_DATA_T scene, vdsl_dsm_ptr dsm,
                                  int px, int py, float out[4], vdsl_acc *acc, vdsl_deep *deep) {
    vdsl_real o[3], d[3];
    vdsl_preal dp[3];
    vdsl_camera_ray_p(p, (vdsl_real)px + VR(0.5), (vdsl_real)py + VR(0.5), dp);
    for (int k = 0; k < 3; ++k) { o[k] = VR(p->eye[k]); d[k] = (vdsl_real)dp[k]; }
    vdsl_real step = VR(p->step), thr = VR(p->threshold);
    /* Local frame (docs/stability.md): the ray origin moves forward along the ray to the
       lattice point K*step just before the first box entry (K >= 0 from the unclipped boxes,
       so it does not depend on near/far), computed in vdsl_preal.  Ray parameters then stay
       small where samples are taken, so a camera far from the volumes (1e4..1e6) keeps the
       step resolution instead of ulp(distance); the lattice (k + off) * step is the same set
       of points in both frames because the shift is a whole number of steps. */
    vdsl_preal shift = (vdsl_preal)0;
    {
        vdsl_real emin = VR(INFINITY);
        for (int v = 0; v < VDSL_NUM_VOLUMES; ++v) {
            vdsl_real a, b;
            if (vdsl_ray_box(p->vol_lo[v], p->vol_hi[v], o, d, &a, &b) && b >= VR(0)) {
                if (a < VR(0)) a = VR(0);
                if (a < emin) emin = a;
            }
        }
        if (emin < VR(INFINITY) && emin > VR(0)) {
            vdsl_preal K = floor((vdsl_preal)emin / (vdsl_preal)step);
            if (K > (vdsl_preal)0) shift = K * (vdsl_preal)step;
        }
        /* Rounding the new origin moves the whole ray by up to half its ulp: worth it only
           when the origin lands nearer the world origin than the distance it moved (a camera
           far from the volumes); a scene translated far away together with its camera keeps
           the eye, which is exact. */
        vdsl_preal omax = (vdsl_preal)0;
        for (int k = 0; k < 3; ++k) {
            vdsl_preal ok = fabs((vdsl_preal)p->eye[k] + shift * dp[k]);
            if (ok > omax) omax = ok;
        }
        if (!(omax < shift)) shift = (vdsl_preal)0;
    }
    if (shift > (vdsl_preal)0)
        for (int k = 0; k < 3; ++k)
            o[k] = (vdsl_real)((vdsl_preal)p->eye[k] + shift * dp[k]);
    if (deep) {
        deep->n = 0;
        deep->shift = shift;
        deep->zs = (vdsl_preal)0;
        for (int k = 0; k < 3; ++k) deep->zs += dp[k] * (vdsl_preal)p->cam_n[k];
    }
    vdsl_ray_iv r;
    vdsl_ray_intervals(p, VDSL_NUM_VOLUMES, o, d, (vdsl_real)((vdsl_preal)p->t_near - shift),
                       (vdsl_real)((vdsl_preal)p->t_far - shift), &r);

    uint32_t key = vdsl_hash32(vdsl_hash32((uint32_t)py * (uint32_t)p->width + (uint32_t)px)
                               ^ vdsl_hash32(p->frame * 0x9E3779B9u + p->seed));
#if VDSL_JITTER
    vdsl_real off = vdsl_u01(key);   /* lattice t_k = (k + off) step, one offset per pixel */
#else
    vdsl_real off = VR(0);
    (void)key;
#endif
    vdsl_real T = VR(1);
    vdsl_real tau_sum = VR(0);   /* optical depth so far: alpha = -expm1(-tau_sum), not 1 - T */
    vdsl_real L[3] = {VR(0), VR(0), VR(0)};
    vdsl_real rv[VDSL_NUM_VOLUMES];
    vdsl_march_it it;
    vdsl_march_begin(&it, (vdsl_real)((vdsl_preal)p->t_near - shift), VR(INFINITY), step, off);
#if VDSL_TRANSMITTANCE == VDSL_TRANSMITTANCE_LINEAR
    vdsl_real rho_a = VR(0);    /* density at the piece's start: the previous piece's rho_b */
#endif
    int live = T > thr;         /* a threshold >= 1 marches nothing */
#if VDSL_BATCH > 1
    /* VDSL_BATCH pieces ahead: their samples in batches (the mean-density samples of every
       piece first, then the colour samples of the pieces with density), then consumed in
       order with the one-sample loop's arithmetic (below) */
    while (live) {
        vdsl_real qa[VDSL_BATCH], qb[VDSL_BATCH], qt[VDSL_BATCH], qmean[VDSL_BATCH];
        vdsl_real qrho[VDSL_BATCH], qrv[VDSL_BATCH][VDSL_NUM_VOLUMES];
        int n = 0;
  #if VDSL_TRANSMITTANCE == VDSL_TRANSMITTANCE_LINEAR
        int qfresh[VDSL_BATCH];
  #elif VDSL_TRANSMITTANCE == VDSL_TRANSMITTANCE_SAMPLED
        vdsl_i64 qk[VDSL_BATCH];
  #endif
        while (n < VDSL_BATCH && vdsl_march_next(scene, &r, &it)) {
            qa[n] = it.a; qb[n] = it.b; qt[n] = VR(0.5) * (it.a + it.b);
  #if VDSL_TRANSMITTANCE == VDSL_TRANSMITTANCE_LINEAR
            qfresh[n] = it.fresh;
  #elif VDSL_TRANSMITTANCE == VDSL_TRANSMITTANCE_SAMPLED
            qk[n] = it.k;
  #endif
            ++n;
        }
        if (n == 0) break;
  #if VDSL_TRANSMITTANCE == VDSL_TRANSMITTANCE_CONSTANT
        vdsl_density_many(scene, &r, n, qt, qt, qrho, qrv, acc);                       /* 3.25 */
        for (int j = 0; j < n; ++j) qmean[j] = qrho[j];
  #else
    #if VDSL_TRANSMITTANCE == VDSL_TRANSMITTANCE_LINEAR
        vdsl_real st[2 * VDSL_BATCH], sm[2 * VDSL_BATCH], sv[2 * VDSL_BATCH];
        int ns = 0;
        for (int j = 0; j < n; ++j) {
            if (qfresh[j]) { st[ns] = qa[j]; sm[ns] = qt[j]; ++ns; }
            st[ns] = qb[j]; sm[ns] = qt[j]; ++ns;
        }
        vdsl_density_many(scene, &r, ns, st, sm, sv, 0, acc);
        ns = 0;
        for (int j = 0; j < n; ++j) {
            if (qfresh[j]) rho_a = sv[ns++];
            vdsl_real rho_b = sv[ns++];
            qmean[j] = VR(0.5) * (rho_a + rho_b);                                        /* 3.26 */
            rho_a = rho_b;
        }
    #else
        vdsl_real st[VDSL_TRANSMITTANCE_SAMPLES * VDSL_BATCH], sm[VDSL_TRANSMITTANCE_SAMPLES * VDSL_BATCH];
        vdsl_real sv[VDSL_TRANSMITTANCE_SAMPLES * VDSL_BATCH];
        int ns = 0;
        for (int j = 0; j < n; ++j) {
            vdsl_real ds = qb[j] - qa[j];
            for (int i = 0; i < VDSL_TRANSMITTANCE_SAMPLES; ++i) {
      #if VDSL_JITTER
                vdsl_real u = vdsl_u01(vdsl_hash32(key ^ vdsl_hash32((uint32_t)qk[j] * 0x85ebca6bu + (uint32_t)i)));
      #else
                vdsl_real u = VR(0.5);
      #endif
                st[ns] = qa[j] + ((vdsl_real)i + u) * ds / VR(VDSL_TRANSMITTANCE_SAMPLES);
                sm[ns] = qt[j]; ++ns;
            }
        }
        vdsl_density_many(scene, &r, ns, st, sm, sv, 0, acc);
        ns = 0;
        for (int j = 0; j < n; ++j) {
            vdsl_real m = VR(0);                                                          /* 3.27-3.28 */
            for (int i = 0; i < VDSL_TRANSMITTANCE_SAMPLES; ++i) m += sv[ns++];
            qmean[j] = m / VR(VDSL_TRANSMITTANCE_SAMPLES);
        }
    #endif
        {   /* the colour samples, at the midpoints of the pieces with density */
            vdsl_real ct[VDSL_BATCH], cv[VDSL_BATCH], crv[VDSL_BATCH][VDSL_NUM_VOLUMES];
            int nc = 0;
            for (int j = 0; j < n; ++j) if (qmean[j] > VR(0)) ct[nc++] = qt[j];
            vdsl_density_many(scene, &r, nc, ct, ct, cv, crv, acc);
            nc = 0;
            for (int j = 0; j < n; ++j) {
                qrho[j] = VR(0);
                if (qmean[j] > VR(0)) {
                    qrho[j] = cv[nc];
                    for (int v = 0; v < VDSL_NUM_VOLUMES; ++v) qrv[j][v] = crv[nc][v];
                    ++nc;
                }
            }
        }
  #endif
        for (int j = 0; j < n && live; ++j)
            live = vdsl_march_absorb(p, scene, dsm, &r, qa[j], qb[j], qt[j], qb[j] - qa[j],
                                     qmean[j], qrho[j], qrv[j], &T, &tau_sum, L, acc, deep);
        if (n < VDSL_BATCH) break;
    }
    (void)rv;
#else
    while (live && vdsl_march_next(scene, &r, &it)) {
        vdsl_real a = it.a, b = it.b;
        vdsl_real ds = b - a, tm = VR(0.5) * (a + b);
#if VDSL_TRANSMITTANCE == VDSL_TRANSMITTANCE_CONSTANT
        vdsl_real rho = vdsl_density_m(scene, &r, VDSL_NUM_VOLUMES, tm, tm, rv, acc);    /* 3.25 */
        vdsl_real rho_mean = rho;
#elif VDSL_TRANSMITTANCE == VDSL_TRANSMITTANCE_LINEAR
        if (it.fresh) rho_a = vdsl_density_m(scene, &r, VDSL_NUM_VOLUMES, a, tm, 0, acc);
        vdsl_real rho_b = vdsl_density_m(scene, &r, VDSL_NUM_VOLUMES, b, tm, 0, acc);
        vdsl_real rho_mean = VR(0.5) * (rho_a + rho_b);                                    /* 3.26 */
        rho_a = rho_b;
        vdsl_real rho = VR(0);
        if (rho_mean > VR(0)) rho = vdsl_density_m(scene, &r, VDSL_NUM_VOLUMES, tm, tm, rv, acc);
#else
        vdsl_real rho_mean = VR(0);                                                       /* 3.27-3.28 */
        for (int i = 0; i < VDSL_TRANSMITTANCE_SAMPLES; ++i) {
  #if VDSL_JITTER
            vdsl_real u = vdsl_u01(vdsl_hash32(key ^ vdsl_hash32((uint32_t)it.k * 0x85ebca6bu + (uint32_t)i)));
  #else
            vdsl_real u = VR(0.5);
  #endif
            vdsl_real ts = a + ((vdsl_real)i + u) * ds / VR(VDSL_TRANSMITTANCE_SAMPLES);
            rho_mean += vdsl_density_m(scene, &r, VDSL_NUM_VOLUMES, ts, tm, 0, acc);
        }
        rho_mean /= VR(VDSL_TRANSMITTANCE_SAMPLES);
        vdsl_real rho = VR(0);
        if (rho_mean > VR(0)) rho = vdsl_density_m(scene, &r, VDSL_NUM_VOLUMES, tm, tm, rv, acc);
#endif
        if (!vdsl_march_absorb(p, scene, dsm, &r, a, b, tm, ds, rho_mean, rho, rv, &T, &tau_sum,
                               L, acc, deep))
            break;    /* early termination */
    }
#endif
    for (int q = 0; q < 3; ++q) out[q] = (float)vdsl_clean(L[q], acc);
    /* 1 - T cancels for optically thin rays (T = 0.9999999 in float: alpha 1e-7 or 0);
       T = exp(-tau_sum) up to rounding, so -expm1(-tau_sum) is the same alpha, exact */
    vdsl_real alpha = -expm1(-tau_sum);
    out[3] = (float)vdsl_clean(alpha, acc);
    if (deep) vdsl_deep_close(deep);
}

/* ---------------------------------------------------------------------------------------- */
/* host entry points (C)                                                                      */
/* ---------------------------------------------------------------------------------------- */
#ifndef VDSL_OPENCL

int32_t vdsl_params_size(void) { return (int32_t)sizeof(vdsl_render_params); }
int32_t vdsl_stats_size(void) { return (int32_t)sizeof(vdsl_render_stats); }

void vdsl_prepare_params(vdsl_render_params *p) {
    p->magic = VDSL_PARAMS_MAGIC;
    p->size = (uint32_t)sizeof(vdsl_render_params);
    double n[3], up[3], u[3], v[3], len = 0.0;
    for (int k = 0; k < 3; ++k) { n[k] = p->dir[k]; up[k] = p->up[k]; len += n[k] * n[k]; }
    len = sqrt(len);
    if (!(len > 0.0)) { n[0] = 0.0; n[1] = 0.0; n[2] = -1.0; len = 1.0; }
    for (int k = 0; k < 3; ++k) n[k] /= len;
    /* v_C: up with its component along n_C removed (Gram-Schmidt) */
    double dn = up[0] * n[0] + up[1] * n[1] + up[2] * n[2];
    double vl = 0.0;
    for (int k = 0; k < 3; ++k) { v[k] = up[k] - dn * n[k]; vl += v[k] * v[k]; }
    vl = sqrt(vl);
    if (!(vl > 1e-12)) { /* up parallel to dir: pick any perpendicular */
        double a[3] = {0.0, 1.0, 0.0};
        if (fabs(n[1]) > 0.9) { a[0] = 0.0; a[1] = 0.0; a[2] = 1.0; }
        dn = a[0] * n[0] + a[1] * n[1] + a[2] * n[2];
        vl = 0.0;
        for (int k = 0; k < 3; ++k) { v[k] = a[k] - dn * n[k]; vl += v[k] * v[k]; }
        vl = sqrt(vl);
    }
    for (int k = 0; k < 3; ++k) v[k] /= vl;
    /* u_C = n_C x v_C (the seed writes v_C x n_C, which puts +x on the left) */
    u[0] = n[1] * v[2] - n[2] * v[1];
    u[1] = n[2] * v[0] - n[0] * v[2];
    u[2] = n[0] * v[1] - n[1] * v[0];
    for (int k = 0; k < 3; ++k) {
        p->cam_n[k] = (float)n[k]; p->cam_u[k] = (float)u[k]; p->cam_v[k] = (float)v[k];
    }
    p->cam_n[3] = p->cam_u[3] = p->cam_v[3] = 0.0f;
    double aspect = p->aspect > 0.0f ? p->aspect
                  : (p->height > 0 ? (double)p->width / (double)p->height : 1.0);
    double tu = tan(0.5 * (double)p->fov);
    p->tan_u = (float)tu;
    p->tan_v = (float)(tu / aspect);
    double thr = p->threshold;
    p->tau_max = thr > 0.0 ? (float)(-log(thr)) : INFINITY;
    /* Fournier-Forand constants */
    double mu = p->phase_mu, nidx = p->phase_n;
    double nu = 0.5 * (3.0 - mu);
    double kk = (nidx != 1.0) ? 4.0 / (3.0 * (nidx - 1.0) * (nidx - 1.0)) : 1.0;
    double c2;
    if (fabs(kk - 1.0) < 1e-7) c2 = -nu / (16.0 * 3.14159265358979323846);
    else c2 = (1.0 - pow(kk, nu)) / (16.0 * 3.14159265358979323846 * (kk - 1.0) * pow(kk, nu));
    p->ff_nu = (float)nu;
    p->ff_k = (float)kk;
    p->ff_c2 = (float)c2;
    /* Taylor of B/(1-delta)^2 at delta = 1: B''(1)/2 + B'''(1)/6 (delta - 1) */
    p->ff_b2 = (float)(0.5 * (nu * (nu - 1.0) * (1.0 - kk) - 2.0 * kk * nu));
    p->ff_b3 = (float)((nu * (nu - 1.0) * (nu - 2.0) * (1.0 - kk) + 6.0 * kk * nu) / 6.0);
}

int32_t vdsl_check_params(const vdsl_render_params *p) {
    if (p->magic != VDSL_PARAMS_MAGIC || p->size != (uint32_t)sizeof(vdsl_render_params)) return -1;
    if (p->num_volumes != VDSL_NUM_VOLUMES || p->num_lights != VDSL_NUM_LIGHTS) return -2;
    if (!(p->step > 0.0f)) return -3;
    if (p->width <= 0 || p->height <= 0) return -4;
    return 0;
}

void vdsl_render_rows_deep(const vdsl_render_params *p, const void *scene, const float *dsm,
                           int32_t y0, int32_t y1, float *rgba, float *deep, int32_t *counts,
                           int32_t cap, vdsl_render_stats *stats) {
    /* deep == NULL: the flat image only (vdsl_render_rows_ex) */
    if (vdsl_check_params(p) != 0 || (deep && cap < 1)) return;
    if (y0 < 0) y0 = 0;
    if (y1 > p->height) y1 = p->height;
    VDSL_SCENE_DATA_T sc = (VDSL_SCENE_DATA_T)scene;
    for (int32_t y = y0; y < y1; ++y) {
        vdsl_acc acc;
        vdsl_acc_init(&acc);
        for (int32_t x = 0; x < p->width; ++x) {
            size_t i = (size_t)y * (size_t)p->width + (size_t)x;
            if (!deep) {
                vdsl_march_pixel(p, sc, dsm, x, y, rgba + i * 4, &acc, 0);
                continue;
            }
            vdsl_deep d;
            d.out = deep + i * (size_t)cap * 6;
            d.cap = cap;
            vdsl_march_pixel(p, sc, dsm, x, y, rgba + i * 4, &acc, &d);
            counts[i] = d.n;
        }
        vdsl_flush(&acc, stats);
    }
}

void vdsl_render_rows_ex(const vdsl_render_params *p, const void *scene, const float *dsm,
                         int32_t y0, int32_t y1, float *rgba, vdsl_render_stats *stats) {
    vdsl_render_rows_deep(p, scene, dsm, y0, y1, rgba, NULL, NULL, 0, stats);
}

void vdsl_render_rows(const vdsl_render_params *p, int32_t y0, int32_t y1, float *rgba) {
    vdsl_render_rows_ex(p, NULL, NULL, y0, y1, rgba, NULL);
}

#endif /* !VDSL_OPENCL */
