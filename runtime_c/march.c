/* vdsl ray marcher (seed chapter 3).  One source for C99 and OpenCL C; see march.h for the
 * interface with generated scene code and docs/marcher.md for the mathematics.
 *
 * Compiled after the scene prelude (vdsl_scene_density, ... and the VDSL_* switches).
 */
#include "march.h"

#ifndef VDSL_OPENCL
#include <tgmath.h> /* exp/expm1/floor/... follow the argument type, as in OpenCL C */
#include <stddef.h>
#include <stdlib.h>
#endif

#if defined(VDSL_OPENCL)
  #if defined(cl_khr_fp64)
    #pragma OPENCL EXTENSION cl_khr_fp64 : enable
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

typedef VDSL_REAL vdsl_real;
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

/* First occupied interval [a, b] of volume v with b > t (strict). */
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
    int found = 0;
    for (int v = 0; v < nv; ++v) {
        vdsl_real a, b;
        if (vdsl_next_interval(scene, r, v, t, &a, &b)) {
            if (a < t) a = t;
            if (!found || a < lo) lo = a;
            found = 1;
        }
    }
    if (!found) return 0;
    vdsl_real hi = lo;
    int changed = 1;
    while (changed) {           /* hi strictly increases through interval ends: terminates */
        changed = 0;
        for (int v = 0; v < nv; ++v) {
            vdsl_real a, b;
            if (vdsl_next_interval(scene, r, v, hi, &a, &b) && a <= hi) {
                hi = b;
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
   *sum.  Sub-intervals end at the lattice t_k = k h measured from the ray origin, at volume
   events and at t0, t1; midpoint samples; AABB skipping.  Because the lattice belongs to the
   ray, not to the piece, integrating [0, D] in pieces visits the same lattice points as in
   one go (plus the piece ends).  Returns 1 (and stops) once *sum > lim. */
VDSL_INLINE int vdsl_integrate_piece(VDSL_SCENE_DATA_T scene, const vdsl_ray_iv *r,
                                     vdsl_real t0, vdsl_real t1, vdsl_real h, vdsl_real lim,
                                     vdsl_real *sum, vdsl_acc *acc) {
    vdsl_real integral = *sum;
    vdsl_real t = t0, s0, s1;
    while (t < t1 && vdsl_find_segment(scene, r, VDSL_NUM_VOLUMES, t, &s0, &s1)) {
        if (s0 >= t1) break;
        if (s1 > t1) s1 = t1;
        vdsl_i64 k = (vdsl_i64)floor(s0 / h);
        vdsl_real a = s0;
        vdsl_real ev = vdsl_next_event(r, VDSL_NUM_VOLUMES, a);
        while (a < s1) {
            ++k;
            vdsl_real b = (vdsl_real)k * h;
            if (!(b > a)) continue;
            if (b > ev) { b = ev; --k; }    /* stop at the event, keep the lattice point */
            if (b > s1) b = s1;
            vdsl_real tm = VR(0.5) * (a + b);
            vdsl_real rho = vdsl_density_m(scene, r, VDSL_NUM_VOLUMES, tm, tm, 0, acc);
            integral += rho * (b - a);
            a = b;
            if (integral > lim) { *sum = integral; return 1; }   /* T^L < threshold */
            if (a >= ev) ev = vdsl_next_event(r, VDSL_NUM_VOLUMES, a);
        }
        t = s1;
    }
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

/* ---------------------------------------------------------------------------------------- */
/* deep shadow map (3.29-3.30): integrated density on the vertices x = dsm_lo + h (i, j, k),  */
/* block-sparse, built per cube face around the light by rays through a projective lattice.  */
/* docs/marcher.md section 7.                                                                 */
/*                                                                                            */
/* Store: one buffer of 4-byte words for all lights.  Light l: int32 block index at word      */
/* dsm_offset[l], entry bi + bx (bj + by bk) (SPARSE1 order of grid_lookup.h; bx = ceil(nx/8))*/
/* = block number b or -1; block b's 8^3 floats at word dsm_data[l] + 512 b, vertex           */
/* (i&7) + 8 ((j&7) + 8 (k&7)).  grid_lookup.h itself is not included: it typedefs vdsl_real */
/* as float/double by its own switch, which clashes with march.c's VDSL_REAL typedef (an     */
/* error in OpenCL C / C99), and its samples sit at cell centres while DSM values sit on      */
/* vertices.  The few lines below follow the same flat layout instead.                        */
/* ---------------------------------------------------------------------------------------- */
#ifndef VDSL_DSM_LOOKUP
#define VDSL_DSM_LOOKUP vdsl_dsm_lookup
#endif
typedef VDSL_GLOBAL const int32_t *vdsl_dsm_iptr;
typedef VDSL_GLOBAL const vdsl_dsm_face *vdsl_face_ptr;

/* Word offset of vertex (i, j, k) of light l's DSM, or -1 in an unallocated block. */
VDSL_INLINE vdsl_i64 vdsl_dsm_slot(vdsl_params_ptr p, vdsl_dsm_iptr index, int l,
                                   int i, int j, int k) {
    int bx = (p->dsm_dims[l][0] + VDSL_DSM_B - 1) >> VDSL_DSM_LOG2B;
    int by = (p->dsm_dims[l][1] + VDSL_DSM_B - 1) >> VDSL_DSM_LOG2B;
    int32_t b = index[(vdsl_i64)p->dsm_offset[l] + (i >> VDSL_DSM_LOG2B)
                      + (vdsl_i64)bx * ((j >> VDSL_DSM_LOG2B) + (vdsl_i64)by * (k >> VDSL_DSM_LOG2B))];
    if (b < 0) return -1;
    const int m = VDSL_DSM_B - 1;
    return (vdsl_i64)p->dsm_data[l] + ((vdsl_i64)b << (3 * VDSL_DSM_LOG2B))
           + ((i & m) | ((j & m) << VDSL_DSM_LOG2B) | ((k & m) << (2 * VDSL_DSM_LOG2B)));
}

/* Unallocated blocks read 0.  That is exact where it matters: blocks are allocated wherever
   a lookup can happen (positive density, plus one block of margin; renderer.dsm_blocks_needed),
   and lookups happen only at samples with positive density (vdsl_march_pixel). */
VDSL_INLINE vdsl_real vdsl_dsm_value(vdsl_params_ptr p, vdsl_dsm_ptr dsm, int l, int i, int j, int k) {
    vdsl_i64 o = vdsl_dsm_slot(p, (vdsl_dsm_iptr)dsm, l, i, j, k);
    return o < 0 ? VR(0) : VR(dsm[o]);
}

VDSL_INLINE vdsl_real vdsl_dsm_lookup(vdsl_params_ptr p, vdsl_dsm_ptr dsm, int l,
                                      const vdsl_real x[3]) {
    int i0[3];
    vdsl_real f[3];
    vdsl_real inv = VR(1) / VR(p->dsm_voxel[l]);
    for (int k = 0; k < 3; ++k) {
        int n = p->dsm_dims[l][k];
        vdsl_real g = (x[k] - VR(p->dsm_lo[l][k])) * inv;
        vdsl_real gmax = (vdsl_real)(n - 1);
        if (!(g > VR(0))) g = VR(0);      /* also NaN */
        if (g > gmax) g = gmax;
        int i = (int)floor(g);
        if (i > n - 2) i = n - 2;
        if (i < 0) i = 0;
        i0[k] = i; f[k] = g - (vdsl_real)i;
    }
    vdsl_real c[2][2];
    for (int dz = 0; dz < 2; ++dz)
        for (int dy = 0; dy < 2; ++dy) {
            vdsl_real a = vdsl_dsm_value(p, dsm, l, i0[0], i0[1] + dy, i0[2] + dz);
            vdsl_real b = vdsl_dsm_value(p, dsm, l, i0[0] + 1, i0[1] + dy, i0[2] + dz);
            c[dz][dy] = a + f[0] * (b - a);
        }
    vdsl_real c0 = c[0][0] + f[1] * (c[0][1] - c[0][0]), c1 = c[1][0] + f[1] * (c[1][1] - c[1][0]);
    return c0 + f[2] * (c1 - c0);
}

/* --- the build.  Face f: the vertices whose x - L has dominant axis f->axis with sign
   f->sign (ties to the lowest axis; the vertex at L belongs to none and stays 0).  Its rays
   leave the light through texels (u_i, v_j) = (u0 + i du, v0 + j dv), direction
   e = sign e_a + u e_b + v e_c, and cross the vertex planes k = k_first + q sign (q = 0 the
   nearest) in order; each carries its own running integral (no diffusion between rays). --- */

/* Face id 2 axis + (d_axis > 0) of the offset d = x - L, or -1 at the light (or NaN). */
VDSL_INLINE int vdsl_dsm_owner(const vdsl_preal d[3]) {
    vdsl_preal m = fabs(d[0]);
    int a = 0;
    if (fabs(d[1]) > m) { a = 1; m = fabs(d[1]); }
    if (fabs(d[2]) > m) { a = 2; m = fabs(d[2]); }
    if (!(m > (vdsl_preal)0)) return -1;
    return 2 * a + (d[a] > (vdsl_preal)0);
}

/* Offset x - L of vertex idx; the one expression used for ownership and plane distances.
   In vdsl_preal (double where available): for a far light x - L is large and float would
   misplace the planes and the rays by its ulp.  Not contracted to an fma (C99 mode does not
   contract; OpenCL would): a vertex on a diagonal |d_a| = |d_b| must go to the same face in
   C and OpenCL. */
VDSL_INLINE vdsl_preal vdsl_dsm_offset_c(vdsl_params_ptr p, int l, int c, int idx) {
#ifdef VDSL_OPENCL
    #pragma OPENCL FP_CONTRACT OFF
#endif
    return ((vdsl_preal)p->dsm_lo[l][c] + (vdsl_preal)p->dsm_voxel[l] * (vdsl_preal)idx)
           - (vdsl_preal)p->light_pos[l][c];
}

/* Distance along the face axis from the light to the face's q-th plane (> 0 for its planes). */
VDSL_INLINE vdsl_preal vdsl_dsm_plane_dist(vdsl_params_ptr p, vdsl_face_ptr f, int q) {
    return (vdsl_preal)f->sign * vdsl_dsm_offset_c(p, f->light, f->axis, f->k_first + f->sign * q);
}

/* The piece of texel (i, j)'s ray between planes q - 1 (q = 0: the light) and q, in the ray's
   local frame: origin o = L + S n with S = K h the lattice point a step before the ray enters
   the volumes' boxes (as the primary march's frame, docs/stability.md: sample parameters stay
   small however far the light is; S depends on the texel only, so every piece of a ray shares
   it and the lattice k h), unit n, and [t0, t1] relative to o.  Set up in vdsl_preal.
   Returns 0 when the piece cannot hold density (it ends before the boxes, or the ray misses
   them). */
VDSL_INLINE int vdsl_dsm_piece(vdsl_params_ptr p, vdsl_face_ptr f, int i, int j, int q,
                               vdsl_real h, vdsl_real o[3], vdsl_real n[3],
                               vdsl_real *t0, vdsl_real *t1) {
    vdsl_preal e[3];
    e[f->axis] = (vdsl_preal)f->sign;
    e[f->axis_b] = (vdsl_preal)f->u0 + (vdsl_preal)f->du * (vdsl_preal)i;
    e[f->axis_c] = (vdsl_preal)f->v0 + (vdsl_preal)f->dv * (vdsl_preal)j;
    vdsl_preal len = sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]);
    vdsl_preal T0 = q > 0 ? vdsl_dsm_plane_dist(p, f, q - 1) * len : (vdsl_preal)0;
    vdsl_preal T1 = vdsl_dsm_plane_dist(p, f, q) * len;
    if (!(T0 > (vdsl_preal)0)) T0 = (vdsl_preal)0;
    if (!(T1 > T0)) return 0;
    vdsl_real L[3];
    for (int c = 0; c < 3; ++c) { e[c] /= len; n[c] = (vdsl_real)e[c]; L[c] = VR(p->light_pos[f->light][c]); }
    vdsl_real emin = VR(INFINITY);
    for (int v = 0; v < VDSL_NUM_VOLUMES; ++v) {
        vdsl_real a, b;
        if (vdsl_ray_box(p->vol_lo[v], p->vol_hi[v], L, n, &a, &b) && b >= VR(0)) {
            if (a < VR(0)) a = VR(0);
            if (a < emin) emin = a;
        }
    }
    if (!(emin < VR(INFINITY))) return 0;
    /* a step (and the float entry's rounding) of margin: S never passes the true entry */
    vdsl_preal S = floor((vdsl_preal)emin * (vdsl_preal)0.999999f / (vdsl_preal)h - (vdsl_preal)1);
    S = S > (vdsl_preal)0 ? S * (vdsl_preal)h : (vdsl_preal)0;
    if (!(T1 > S)) return 0;                      /* the piece lies before the boxes */
    for (int c = 0; c < 3; ++c) o[c] = (vdsl_real)((vdsl_preal)L[c] + S * e[c]);
    *t0 = T0 > S ? (vdsl_real)(T0 - S) : VR(0);
    *t1 = (vdsl_real)(T1 - S);
    return *t1 > *t0;
}

/* Running integral `run` of texel (i, j) advanced from plane q - 1 (q = 0: from the light) to
   plane q.  Once kappa run > tau_max it stays (T^L < threshold, as the secondary march stops). */
VDSL_INLINE float vdsl_dsm_advance(vdsl_params_ptr p, VDSL_SCENE_DATA_T scene, vdsl_face_ptr f,
                                   int i, int j, int q, float run, vdsl_acc *acc) {
    vdsl_real sum = VR(run), lim = vdsl_shadow_lim(p), h = vdsl_shadow_h(p);
    if (sum > lim) return run;
    vdsl_real o[3], n[3], t0, t1;
    if (!vdsl_dsm_piece(p, f, i, j, q, h, o, n, &t0, &t1)) return run;
    vdsl_ray_iv r;
    vdsl_ray_intervals(p, VDSL_NUM_VOLUMES, o, n, VR(0), t1, &r);
    vdsl_integrate_piece(scene, &r, t0, t1, h, lim, &sum, acc);
    return sum < VR(3e38) ? (float)sum : 3e38f;   /* never Inf/NaN into the DSM */
}

/* Vertex (ib, ic) (indices along axes b, c) of plane q: if face f owns it, its DSM value is
   bilinear in (u, v) between the 4 rays around it, read from rows [row0, row1] of run (nu per
   row); written if its texel cell row lies in [row0, row1) and its block is allocated.
   Returns 1 when written. */
VDSL_INLINE int vdsl_dsm_resample(vdsl_params_ptr p, vdsl_face_ptr f, int q, int ib, int ic,
                                  VDSL_GLOBAL const float *run, int row0, int row1,
                                  VDSL_GLOBAL float *store) {
    int l = f->light, idx[3];
    idx[f->axis] = f->k_first + f->sign * q; idx[f->axis_b] = ib; idx[f->axis_c] = ic;
    vdsl_preal d[3];
    for (int c = 0; c < 3; ++c) d[c] = vdsl_dsm_offset_c(p, l, c, idx[c]);
    if (vdsl_dsm_owner(d) != f->id) return 0;
    vdsl_preal A = fabs(d[f->axis]);
    vdsl_preal gu = (d[f->axis_b] / A - (vdsl_preal)f->u0) / (vdsl_preal)f->du;
    vdsl_preal gv = (d[f->axis_c] / A - (vdsl_preal)f->v0) / (vdsl_preal)f->dv;
    int ci = (int)floor(gu), cj = (int)floor(gv);
    if (ci > f->nu - 2) ci = f->nu - 2;
    if (ci < 0) ci = 0;
    if (cj > f->nv - 2) cj = f->nv - 2;
    if (cj < 0) cj = 0;
    if (cj < row0 || cj >= row1) return 0;          /* another band's vertex */
    vdsl_i64 o = vdsl_dsm_slot(p, (vdsl_dsm_iptr)store, l, idx[0], idx[1], idx[2]);
    if (o < 0) return 0;                              /* never looked up */
    vdsl_real fu = (vdsl_real)(gu - (vdsl_preal)ci), fv = (vdsl_real)(gv - (vdsl_preal)cj);
    fu = fu < VR(0) ? VR(0) : (fu > VR(1) ? VR(1) : fu);
    fv = fv < VR(0) ? VR(0) : (fv > VR(1) ? VR(1) : fv);
    VDSL_GLOBAL const float *r0 = run + (vdsl_i64)(cj - row0) * f->nu + ci, *r1 = r0 + f->nu;
    vdsl_real a = VR(r0[0]) + fu * (VR(r0[1]) - VR(r0[0]));
    vdsl_real b = VR(r1[0]) + fu * (VR(r1[1]) - VR(r1[0]));
    store[o] = (float)(a + fv * (b - a));
    return 1;
}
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
        for (int k = 0; k < 3; ++k) ci[k] += VR(p->light_color[l][k]) * f;
    }
    for (int k = 0; k < 3; ++k) out[k] += cs[k] * ci[k];
#else
    (void)p; (void)dsm;
#endif
}

/* ---------------------------------------------------------------------------------------- */
/* the primary march (3.22-3.24) of one pixel                                                 */
/* ---------------------------------------------------------------------------------------- */
VDSL_INLINE void vdsl_march_pixel(vdsl_params_ptr p, VDSL_SCENE_DATA_T scene, vdsl_dsm_ptr dsm,
                                  int px, int py, float out[4], vdsl_acc *acc) {
    vdsl_real o[3], d[3];
    vdsl_preal dp[3];
    vdsl_camera_ray_p(p, (vdsl_real)px + VR(0.5), (vdsl_real)py + VR(0.5), dp);
    for (int k = 0; k < 3; ++k) { o[k] = VR(p->eye[k]); d[k] = (vdsl_real)dp[k]; }
    vdsl_real step = VR(p->step), kappa = VR(p->kappa), thr = VR(p->threshold);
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
    vdsl_real t = (vdsl_real)((vdsl_preal)p->t_near - shift), s0, s1;
    int done = !(T > thr);
    while (!done && vdsl_find_segment(scene, &r, VDSL_NUM_VOLUMES, t, &s0, &s1)) {
        vdsl_i64 k = (vdsl_i64)floor(s0 / step - off);
        vdsl_real a = s0;
        vdsl_real ev = vdsl_next_event(&r, VDSL_NUM_VOLUMES, a);
#if VDSL_TRANSMITTANCE == 1
        vdsl_real rho_a = VR(0);
        int fresh = 1;          /* rho_a must be (re)evaluated: segment start or after an event */
#endif
        while (a < s1) {
            ++k;
            vdsl_real b = ((vdsl_real)k + off) * step;
            if (!(b > a)) continue;      /* float rounding near a lattice point */
            if (b > ev) { b = ev; --k; }  /* stop at a volume boundary, keep the lattice point */
            if (b > s1) b = s1;
            vdsl_real ds = b - a, tm = VR(0.5) * (a + b);
#if VDSL_TRANSMITTANCE == 0
            vdsl_real rho = vdsl_density_m(scene, &r, VDSL_NUM_VOLUMES, tm, tm, rv, acc);    /* 3.25 */
            vdsl_real rho_mean = rho;
#elif VDSL_TRANSMITTANCE == 1
            if (fresh) rho_a = vdsl_density_m(scene, &r, VDSL_NUM_VOLUMES, a, tm, 0, acc);
            vdsl_real rho_b = vdsl_density_m(scene, &r, VDSL_NUM_VOLUMES, b, tm, 0, acc);
            vdsl_real rho_mean = VR(0.5) * (rho_a + rho_b);                                    /* 3.26 */
            rho_a = rho_b;
            fresh = b >= ev;
            vdsl_real rho = VR(0);
            if (rho_mean > VR(0)) rho = vdsl_density_m(scene, &r, VDSL_NUM_VOLUMES, tm, tm, rv, acc);
#else
            vdsl_real rho_mean = VR(0);                                                       /* 3.27-3.28 */
            for (int i = 0; i < VDSL_TRANSMITTANCE_SAMPLES; ++i) {
  #if VDSL_JITTER
                vdsl_real u = vdsl_u01(vdsl_hash32(key ^ vdsl_hash32((uint32_t)k * 0x85ebca6bu + (uint32_t)i)));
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
            if (rho_mean > VR(0)) {
                vdsl_real tau = kappa * rho_mean * ds;
                vdsl_real one_minus_dT = -expm1(-tau);   /* 1 - Delta T, exact for thin steps */
#if VDSL_HAS_EMISSION || (VDSL_HAS_SCATTER && VDSL_NUM_LIGHTS > 0)
                vdsl_real c[3];
                vdsl_sample_color(p, scene, dsm, &r, tm, rv, rho, c, acc);
                vdsl_real wgt = T * one_minus_dT;
                for (int q = 0; q < 3; ++q) L[q] += c[q] * wgt;                               /* 3.23 */
#else
                (void)rho;
#endif
                T *= exp(-tau);                                                                /* 3.24 */
                tau_sum += tau;
                if (!(T >= thr)) { done = 1; break; }   /* early termination */
            }
            a = b;
            if (a >= ev) ev = vdsl_next_event(&r, VDSL_NUM_VOLUMES, a);
        }
        t = s1;
    }
    for (int q = 0; q < 3; ++q) out[q] = (float)vdsl_clean(L[q], acc);
    /* 1 - T cancels for optically thin rays (T = 0.9999999 in float: alpha 1e-7 or 0);
       T = exp(-tau_sum) up to rounding, so -expm1(-tau_sum) is the same alpha, exact */
    vdsl_real alpha = -expm1(-tau_sum);
    out[3] = (float)vdsl_clean(alpha, acc);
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

void vdsl_render_rows_ex(const vdsl_render_params *p, const void *scene, const float *dsm,
                         int32_t y0, int32_t y1, float *rgba, vdsl_render_stats *stats) {
    if (vdsl_check_params(p) != 0) return;
    if (y0 < 0) y0 = 0;
    if (y1 > p->height) y1 = p->height;
    VDSL_SCENE_DATA_T sc = (VDSL_SCENE_DATA_T)scene;
    for (int32_t y = y0; y < y1; ++y) {
        vdsl_acc acc;
        vdsl_acc_init(&acc);
        for (int32_t x = 0; x < p->width; ++x) {
            float *o = rgba + ((size_t)y * (size_t)p->width + (size_t)x) * 4;
            vdsl_march_pixel(p, sc, dsm, x, y, o, &acc);
        }
        vdsl_flush(&acc, stats);
    }
}

void vdsl_render_rows(const vdsl_render_params *p, int32_t y0, int32_t y1, float *rgba) {
    vdsl_render_rows_ex(p, NULL, NULL, y0, y1, rgba, NULL);
}

/* The faces of light l's DSM (at most 6; returns how many), computed once on the host in
   double so that C and OpenCL build from the same lattices.  A face is kept when its pyramid
   |x_b - L_b|, |x_c - L_c| <= |x_a - L_a| (on the light's side sign) meets the vertex box;
   its planes run from the nearest one the pyramid reaches (less a voxel of margin) to the
   farthest; (u, v) covers the box's vertices seen through the face, clipped to [-1, 1], with
   a spacing that puts neighbouring rays at most one voxel apart on the farthest plane. */
int32_t vdsl_dsm_faces(const vdsl_render_params *p, int32_t l, vdsl_dsm_face *out) {
    if (l < 0 || l >= p->num_lights || l >= VDSL_MAX_LIGHTS || p->dsm_dims[l][0] <= 0) return 0;
    double h = p->dsm_voxel[l];
    if (!(h > 0.0)) return 0;
    double lo[3], hi[3], L[3];
    int dims[3];
    for (int c = 0; c < 3; ++c) {
        dims[c] = p->dsm_dims[l][c];
        lo[c] = p->dsm_lo[l][c];
        hi[c] = lo[c] + h * (dims[c] - 1);
        L[c] = p->light_pos[l][c];
    }
    int n = 0;
    for (int a = 0; a < 3; ++a) {
        int b = a == 0 ? 1 : 0, c = a == 2 ? 1 : 2;
        /* nearest the pyramid can reach the box: |d_b|, |d_c| <= A needs A >= these */
        double reach = 0.0;
        int oth[2] = {b, c};
        for (int q = 0; q < 2; ++q) {
            int m = oth[q];
            double dist = L[m] < lo[m] ? lo[m] - L[m] : (L[m] > hi[m] ? L[m] - hi[m] : 0.0);
            if (dist > reach) reach = dist;
        }
        for (int sg = -1; sg <= 1; sg += 2) {
            /* planes k with A_k = sg (lo_a + k h - L_a) > 0 and >= reach - h, nearest first */
            double k_near = sg > 0 ? ceil((L[a] + fmax(reach - h, 0.0) - lo[a]) / h)
                                   : floor((L[a] - fmax(reach - h, 0.0) - lo[a]) / h);
            int kf, kl;
            if (sg > 0) {
                kf = (int)fmax(k_near, 0.0);
                while (kf < dims[a] && !(lo[a] + h * kf - L[a] > 0.0)) ++kf;
                kl = dims[a] - 1;
                if (kf > kl) continue;
            } else {
                kf = (int)fmin(k_near, (double)(dims[a] - 1));
                while (kf >= 0 && !(L[a] - (lo[a] + h * kf) > 0.0)) --kf;
                kl = 0;
                if (kf < 0) continue;
            }
            int np = sg > 0 ? kl - kf + 1 : kf - kl + 1;
            double A0 = sg * (lo[a] + h * kf - L[a]), A1 = sg * (lo[a] + h * kl - L[a]);
            double uv[2][2];
            int empty = 0;
            for (int q = 0; q < 2; ++q) {
                int m = oth[q];
                double d0 = lo[m] - L[m], d1 = hi[m] - L[m];
                double e0 = fmin(fmin(d0 / A0, d0 / A1), fmin(d1 / A0, d1 / A1));
                double e1 = fmax(fmax(d0 / A0, d0 / A1), fmax(d1 / A0, d1 / A1));
                uv[q][0] = fmax(e0, -1.0);
                uv[q][1] = fmin(e1, 1.0);
                /* a box that only touches the pyramid's edge (|u| = 1 within rounding) may
                   still give this face diagonal vertices: keep a one-texel-wide range */
                if (uv[q][0] > uv[q][1] + 1e-9) empty = 1;
                else if (uv[q][0] > uv[q][1]) uv[q][1] = uv[q][0];
            }
            if (empty) continue;
            vdsl_dsm_face *f = out + n++;
            f->light = l; f->axis = a; f->sign = sg; f->axis_b = b; f->axis_c = c;
            f->id = 2 * a + (sg > 0);
            f->k_first = kf; f->k_last = kl; f->nplanes = np;
            double g = h / A1;     /* texel spacing in (u, v): one voxel on the farthest plane */
            int cnt[2];
            double sp[2];
            for (int q = 0; q < 2; ++q) {
                double w = uv[q][1] - uv[q][0];
                double m = ceil(w / g - 1e-9);
                if (m < 1.0) m = 1.0;
                if (m > 1e6) m = 1e6;     /* guards a pathological box; never reached for sane input */
                cnt[q] = (int)m + 1;
                sp[q] = w > 0.0 ? w / m : g;
            }
            f->nu = cnt[0]; f->nv = cnt[1];
            f->u0 = (float)uv[0][0]; f->du = (float)sp[0];
            f->v0 = (float)uv[1][0]; f->dv = (float)sp[1];
            f->pad = 0;
        }
    }
    return n;
}

/* Rays of texel rows [j0, j1] of face f (cells rows [j0, j1), j1 <= nv - 1), marched plane by
   plane; after each plane the face's vertices whose cell row is in [j0, j1) are resampled.
   Disjoint row ranges write disjoint vertices: thread-safe.  State: (j1 - j0 + 1) nu floats. */
int32_t vdsl_dsm_build_face(const vdsl_render_params *p, const void *scene,
                            const vdsl_dsm_face *f, int32_t j0, int32_t j1, float *store,
                            vdsl_render_stats *stats) {
    if (vdsl_check_params(p) != 0 || f->light < 0 || f->light >= p->num_lights) return -1;
    if (j0 < 0) j0 = 0;
    if (j1 > f->nv - 1) j1 = f->nv - 1;
    if (j1 <= j0) return 0;
    VDSL_SCENE_DATA_T sc = (VDSL_SCENE_DATA_T)scene;
    int nu = f->nu, rows = j1 - j0 + 1, l = f->light;
    float *run = (float *)calloc((size_t)rows * (size_t)nu, sizeof(float));
    if (!run) return -2;
    vdsl_acc acc;
    vdsl_acc_init(&acc);
    int nb = p->dsm_dims[l][f->axis_b], nc = p->dsm_dims[l][f->axis_c];
    double h = p->dsm_voxel[l];
    double Lb = p->light_pos[l][f->axis_b], Lc = p->light_pos[l][f->axis_c];
    double lob = p->dsm_lo[l][f->axis_b], loc = p->dsm_lo[l][f->axis_c];
    for (int q = 0; q < f->nplanes; ++q) {
        for (int r = 0; r < rows; ++r)
            for (int i = 0; i < nu; ++i)
                run[(size_t)r * nu + i] = vdsl_dsm_advance(p, sc, f, i, j0 + r, q, run[(size_t)r * nu + i], &acc);
        /* candidate vertices (a superset; vdsl_dsm_resample decides exactly): c rows whose
           v lies in the band (to the grid's end for the outer bands), b within |d_b| <= A */
        double A = (double)vdsl_dsm_plane_dist(p, f, q);
        double vl = f->v0 + (double)f->dv * j0, vh = f->v0 + (double)f->dv * j1;
        int c0 = j0 == 0 ? 0 : (int)floor((Lc + vl * A - loc) / h) - 2;
        int c1 = j1 == f->nv - 1 ? nc - 1 : (int)ceil((Lc + vh * A - loc) / h) + 2;
        int b0 = (int)floor((Lb - A - lob) / h) - 2, b1 = (int)ceil((Lb + A - lob) / h) + 2;
        if (c0 < 0) c0 = 0;
        if (c1 > nc - 1) c1 = nc - 1;
        if (b0 < 0) b0 = 0;
        if (b1 > nb - 1) b1 = nb - 1;
        for (int ic = c0; ic <= c1; ++ic)
            for (int ib = b0; ib <= b1; ++ib)
                vdsl_dsm_resample(p, f, q, ib, ic, run, j0, j1, store);
    }
    free(run);
    vdsl_flush(&acc, stats);
    return 0;
}

/* Test helpers: DSM lookups at points, and the secondary-march integral from points to light l. */
void vdsl_test_dsm_lookup(const vdsl_render_params *p, const float *store, int32_t l,
                          int64_t n, const float *pts, float *out) {
    for (int64_t i = 0; i < n; ++i) {
        vdsl_real x[3] = {pts[3 * i], pts[3 * i + 1], pts[3 * i + 2]};
        out[i] = (float)vdsl_dsm_lookup(p, store, l, x);
    }
}

void vdsl_test_shadow_integral(const vdsl_render_params *p, const void *scene, int32_t l,
                               int64_t n, const float *pts, float *out) {
    vdsl_acc acc;
    vdsl_acc_init(&acc);
    for (int64_t i = 0; i < n; ++i) {
        vdsl_real x[3], d[3], D2 = VR(0);
        for (int c = 0; c < 3; ++c) {
            x[c] = pts[3 * i + c];
            d[c] = VR(p->light_pos[l][c]) - x[c];
            D2 += d[c] * d[c];
        }
        vdsl_real D = sqrt(D2);
        out[i] = 0.0f;
        if (!(D > VR(0))) continue;
        for (int c = 0; c < 3; ++c) d[c] /= D;
        out[i] = (float)vdsl_shadow_integral(p, (VDSL_SCENE_DATA_T)scene, x, d, D, &acc);
    }
}

int32_t vdsl_test_ray_box(const float lo[3], const float hi[3], const float o[3],
                          const float d[3], float t[2]) {
    vdsl_real oo[3], dd[3], a, b;
    for (int k = 0; k < 3; ++k) { oo[k] = o[k]; dd[k] = d[k]; }
    if (!vdsl_ray_box(lo, hi, oo, dd, &a, &b)) return 0;
    t[0] = (float)a; t[1] = (float)b;
    return 1;
}

/* Segments of the ray over the p->num_volumes boxes (runtime count), clipped to [t_lo, t_hi];
   out[2i], out[2i+1].  Returns the number of segments (all of them, even beyond max). */
int32_t vdsl_test_segments(const vdsl_render_params *p, const float o[3], const float d[3],
                           float t_lo, float t_hi, float *out, int32_t max_segments) {
    vdsl_real oo[3], dd[3], s0, s1, t = (vdsl_real)t_lo;
    for (int k = 0; k < 3; ++k) { oo[k] = o[k]; dd[k] = d[k]; }
    int nv = p->num_volumes;
    if (nv > VDSL_MAX_VOLUMES) nv = VDSL_MAX_VOLUMES;
    vdsl_ray_iv r;
    vdsl_ray_intervals(p, nv, oo, dd, (vdsl_real)t_lo, (vdsl_real)t_hi, &r);
    int32_t n = 0;
    while (vdsl_find_segment((VDSL_SCENE_DATA_T)0, &r, nv, t, &s0, &s1)) {
        if (n < max_segments) { out[2 * n] = (float)s0; out[2 * n + 1] = (float)s1; }
        ++n;
        t = s1;
        if (n > 100000) return -1; /* never reached: termination is proven; guards the test */
    }
    return n;
}

/* Phase function selected at RUN time by p->phase (the marcher uses the compile-time
   VDSL_PHASE), evaluated at double cos(theta) for the FF (the marcher passes VDSL_REAL). */
void vdsl_test_phase(const vdsl_render_params *p, const double *cos_theta, double *out, int32_t n) {
    for (int32_t i = 0; i < n; ++i) {
        double c = cos_theta[i];
        if (c > 1.0) c = 1.0;
        if (c < -1.0) c = -1.0;
        if (p->phase == VDSL_PHASE_HG) out[i] = (double)vdsl_phase_hg(p, (vdsl_real)c);
        else if (p->phase == VDSL_PHASE_FF) out[i] = (double)vdsl_phase_ff(p, c);
        else out[i] = (double)vdsl_phase_iso();
    }
}

void vdsl_test_camera_ray(const vdsl_render_params *p, float px, float py, float out_dir[3]) {
    vdsl_real d[3];
    vdsl_camera_ray(p, (vdsl_real)px, (vdsl_real)py, d);
    for (int k = 0; k < 3; ++k) out_dir[k] = (float)d[k];
}

#endif /* !VDSL_OPENCL */
