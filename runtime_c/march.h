/* vdsl ray marcher: the interface between generated scene code and the marcher.
 *
 * ONE source, compiled as C99 (host, shared library loaded through ctypes) and as OpenCL C
 * (kernels/march.cl), through the macros of vdsl_platform.h.  The marcher itself lives in
 * march.c, the deep shadow maps in dsm.c (dsm.h: their part of this interface); they are
 * compiled together with a generated "scene prelude".  The codes and sizes Python shares
 * (VDSL_SHADOW_*, VDSL_PHASE_*, VDSL_TRANSMITTANCE_*, VDSL_MAX_*) are in march_codes.h,
 * generated from vdsl/runtime/abi.py.  The full discussion (equations, corrections to the
 * seed, DSM design) is docs/marcher.md.
 *
 * ------------------------------------------------------------------------------------------
 * 1. Translation unit layout
 * ------------------------------------------------------------------------------------------
 *   C:       <prelude>  #include "march.c"          (vdsl/runtime/abi.py appends the include)
 *   OpenCL:  <prelude>  #include "march.cl"         (march.cl includes march.c, then the kernels)
 * march.c includes dsm.c.
 * The include path is runtime_c/ (and kernels/ for OpenCL); the Python driver inlines the
 * includes for OpenCL.  The same prelude text serves both targets.
 *
 * The prelude is, in this order:
 *   (a) effect switches (all optional; defaults below):
 *       #define VDSL_REAL                 float | double   (arithmetic of the march; default float)
 *       #define VDSL_NUM_VOLUMES          N  (>= 1, <= VDSL_MAX_VOLUMES; volumes are 0..N-1)
 *       #define VDSL_NUM_LIGHTS           M  (>= 0, <= VDSL_MAX_LIGHTS)
 *       #define VDSL_HAS_EMISSION         0|1 (vdsl_scene_emission is called only if 1)
 *       #define VDSL_HAS_SCATTER          0|1 (vdsl_scene_color + lights, only if 1; default
 *                                              VDSL_NUM_LIGHTS > 0)
 *       #define VDSL_PHASE                VDSL_PHASE_ISOTROPIC 0 | VDSL_PHASE_HG 1 (Henyey-
 *                                         Greenstein) | VDSL_PHASE_FF 2 (Fournier-Forand)
 *       #define VDSL_TRANSMITTANCE        VDSL_TRANSMITTANCE_CONSTANT 0 (3.25) | _LINEAR 1 (3.26)
 *                                         | _SAMPLED 2 (3.27-28)
 *       #define VDSL_TRANSMITTANCE_SAMPLES N  (for mode 2; default 4)
 *       #define VDSL_JITTER               0|1
 *       #define VDSL_LIGHT_SHADOW(i)      expression giving light i's shadow method:
 *                                         VDSL_SHADOW_NONE 0 | VDSL_SHADOW_MARCH 1 | VDSL_SHADOW_DSM 2.
 *                                         Default: the runtime value p->light_shadow[i] (`p` is
 *                                         the params pointer in scope where it is used).  A
 *                                         constant expression removes the other branches.
 *       #define VDSL_SCENE_DATA_T         type of the opaque scene-data pointer handed to the
 *                                         scene functions (default `VDSL_GLOBAL const float *`);
 *                                         must be a global pointer type in OpenCL.
 *       #define VDSL_HAS_INTERVAL_HOOK 1  optional empty-space hook, see (c).
 *       #define VDSL_BATCH                N  density samples of one ray per scene call (C only;
 *                                         default 1; march.c: the batched loops)
 *       #define VDSL_HAS_DENSITY_BATCH 1  the prelude defines vdsl_scene_density_n, see (c).
 *   (b) #include "march.h"   (optional; march.c includes it anyway.  Include it first if the
 *                             scene functions need VDSL_REAL's default, vdsl_real or the
 *                             constants.)
 *   (c) the scene functions (VDSL_INLINE = static inline):
 *       VDSL_INLINE VDSL_REAL vdsl_scene_density(VDSL_SCENE_DATA_T scene, int v,
 *                                                VDSL_REAL x, VDSL_REAL y, VDSL_REAL z);
 *           density rho_v(x) of volume v (>= 0; negative is read as 0, NaN is counted in the
 *           stats, reported, and read as 0; values above 1e30 are clamped).  Called only for
 *           points inside volume v's AABB (the contract: density is zero outside bounds).
 *       VDSL_INLINE void vdsl_scene_color(VDSL_SCENE_DATA_T scene, int v,
 *                                         VDSL_REAL x, VDSL_REAL y, VDSL_REAL z, VDSL_REAL out[3]);
 *           scattering colour c^S of volume v (eq. 3.3); required iff VDSL_HAS_SCATTER.
 *       VDSL_INLINE void vdsl_scene_emission(VDSL_SCENE_DATA_T scene, int v,
 *                                            VDSL_REAL x, VDSL_REAL y, VDSL_REAL z, VDSL_REAL out[3]);
 *           emission colour c^E of volume v; required iff VDSL_HAS_EMISSION.
 *       Optional (VDSL_HAS_DENSITY_BATCH, with VDSL_BATCH > 1), n <= VDSL_BATCH samples at once:
 *       VDSL_INLINE void vdsl_scene_density_n(VDSL_SCENE_DATA_T scene, int v, int n,
 *               const VDSL_REAL *x, const VDSL_REAL *y, const VDSL_REAL *z, VDSL_REAL *out);
 *           out[j] = vdsl_scene_density(scene, v, x[j], y[j], z[j]), bit for bit (without it,
 *           march.c calls vdsl_scene_density per sample).
 *       Optional (VDSL_HAS_INTERVAL_HOOK), per-block empty-space skipping inside a volume:
 *       VDSL_INLINE int vdsl_scene_next_interval(VDSL_SCENE_DATA_T scene, int v,
 *               const VDSL_REAL o[3], const VDSL_REAL d[3], VDSL_REAL box0, VDSL_REAL box1,
 *               VDSL_REAL t, VDSL_REAL *a, VDSL_REAL *b);
 *           Ray x(s) = o + s d (d unit).  [box0, box1] is the ray's interval in volume v's AABB
 *           (already clipped to the march range).  Return 1 and the FIRST interval [a, b] of
 *           possibly non-zero density of volume v with b > t STRICTLY and box0 <= a <= b <= box1
 *           (a may be < t), or 0 if there is none.  The default (no hook) returns [box0, box1]
 *           when box1 > t.  Strictness of b > t is what makes the segment loop terminate.
 *           It may return 2 instead of 1 where b is only where it stopped looking (density may
 *           go on past b; it will be asked again at b): vdsl_find_segment then merges no
 *           further (skip.h vdsl_lip_next, the Lipschitz skip, does so inside dense stretches).
 *           With a hook, march.c widens each segment to the lattice points around it
 *           (vdsl_snap_segment), so a hook whose gaps hold no density changes no pixel.
 *           vdsl/scene/skipping.py generates one (runtime_c/skip.h: a DDA through interval-
 *           bounded occupancy cells) for scenes compiled by prelude_and_data.
 *   Where volumes overlap their densities add and their colours mix in proportion to density.
 *
 * ------------------------------------------------------------------------------------------
 * 2. Runtime parameters: vdsl_render_params (below).  Flat POD of 4-byte fields only (no
 *    vector types), so the layout is identical in C and OpenCL C; `size` must equal
 *    sizeof(vdsl_render_params) (checked by vdsl_check_params / the Python driver).
 *    Fields marked "derived" are filled by vdsl_prepare_params() (host C, double precision).
 *
 * 3. Entry points (C): see the prototypes at the end of this header and of dsm.h.  OpenCL:
 *    kernels vdsl_render_kernel, vdsl_dsm_advance_kernel and vdsl_dsm_resample_kernel in
 *    kernels/march.cl.
 *
 * 4. Deep shadow maps (seed 3.3, eqs. 3.29-3.30; dsm.h, dsm.c): per DSM light, integrated
 *    density on a block-sparse vertex grid (dsm_* fields), built once before the primary march
 *    by rays from the light, one set per cube face around it (vdsl_dsm_face), marched plane by
 *    plane through the grid's vertex planes with their running integrals resampled bilinearly
 *    into each plane's vertices: O(texels x planes), not O(vertices x march length).
 * ------------------------------------------------------------------------------------------
 */
#ifndef VDSL_MARCH_H
#define VDSL_MARCH_H

#include "vdsl_platform.h"
#include "march_codes.h"

#if defined(VDSL_OPENCL) && defined(cl_khr_fp64)
#pragma OPENCL EXTENSION cl_khr_fp64 : enable   /* VDSL_REAL double; march.c's vdsl_preal */
#endif
#ifndef VDSL_REAL
#define VDSL_REAL float
#endif
/* The one meaning of vdsl_real: the scene's arithmetic, the marcher's and the generated fields'
   alike (their code typedefs the same type: one precision per scene, vdsl/scene/prelude.py).
   Grid payloads are vdsl_grid_real (grid_lookup.h), the phase functions' and DSM geometry's
   double-where-available vdsl_preal (march.c). */
typedef VDSL_REAL vdsl_real;
#ifndef VDSL_NUM_VOLUMES
#define VDSL_NUM_VOLUMES 1
#endif
#ifndef VDSL_NUM_LIGHTS
#define VDSL_NUM_LIGHTS 0
#endif
#ifndef VDSL_HAS_EMISSION
#define VDSL_HAS_EMISSION 0
#endif
#ifndef VDSL_HAS_SCATTER
#define VDSL_HAS_SCATTER (VDSL_NUM_LIGHTS > 0)
#endif
#ifndef VDSL_PHASE
#define VDSL_PHASE 0
#endif
#ifndef VDSL_TRANSMITTANCE
#define VDSL_TRANSMITTANCE 0
#endif
#ifndef VDSL_TRANSMITTANCE_SAMPLES
#define VDSL_TRANSMITTANCE_SAMPLES 4
#endif
#ifndef VDSL_JITTER
#define VDSL_JITTER 0
#endif
#ifndef VDSL_SCENE_DATA_T
#define VDSL_SCENE_DATA_T VDSL_GLOBAL const float *
#endif

#ifndef VDSL_LIGHT_SHADOW
#define VDSL_LIGHT_SHADOW(i) (p->light_shadow[(i)])
#endif

typedef struct vdsl_render_params {
    uint32_t magic;          /* VDSL_PARAMS_MAGIC */
    uint32_t size;           /* sizeof(vdsl_render_params) */
    int32_t width, height;   /* image size in pixels */
    /* camera (seed 3.4) */
    float eye[4];            /* x_C (xyz; w unused) */
    float dir[4];            /* view direction n_C, any length */
    float up[4];             /* up hint, any length, not parallel to dir */
    float fov;               /* horizontal field of view f_C, radians */
    float aspect;            /* a_C = horizontal / vertical image extent; <= 0: width/height */
    float t_near, t_far;     /* march range along each (unit) pixel ray, distance from x_C */
    /* march */
    float step;              /* primary step Delta s (global t-lattice t_k = (k + o) step) */
    float shadow_step;       /* secondary march and DSM build step; <= 0: step */
    float kappa;             /* extinction scale kappa */
    float threshold;         /* early termination: stop when T < threshold (and shadow rays
                                when exp(-kappa * integral) < threshold) */
    int32_t phase;           /* VDSL_PHASE_* (informative; the compiled VDSL_PHASE decides) */
    float phase_g;           /* HG asymmetry g, |g| < 1; g > 0 forward scattering */
    float phase_mu, phase_n; /* FF: Junge slope mu (3 < mu < 5), relative index n > 1 */
    int32_t num_volumes;     /* must equal VDSL_NUM_VOLUMES */
    int32_t num_lights;      /* must equal VDSL_NUM_LIGHTS */
    uint32_t seed, frame;    /* jitter key (with the pixel index) */
    /* per volume: AABB (lo <= hi, may be infinite) */
    float vol_lo[VDSL_MAX_VOLUMES][4];
    float vol_hi[VDSL_MAX_VOLUMES][4];
    /* per light: point light position and colour c^L (seed 3.4) */
    float light_pos[VDSL_MAX_LIGHTS][4];
    float light_color[VDSL_MAX_LIGHTS][4];
    int32_t light_shadow[VDSL_MAX_LIGHTS];    /* VDSL_SHADOW_* (used if VDSL_LIGHT_SHADOW is default) */
    int32_t light_falloff[VDSL_MAX_LIGHTS];   /* exponent p of the fall-off c^L / D^p: 0 none
                                                 (seed 3.4), 1, 2 inverse square, 3 */
    /* per light: deep shadow map (integrated density, eq. 3.29) on the vertex grid
       x(i,j,k) = dsm_lo + dsm_voxel * (i,j,k), 0 <= i < dsm_dims[0] ..., stored block-sparse
       in one buffer of 4-byte words (the `dsm` store): 8^3-vertex blocks; the int32 block
       index (entry bi + bx*(bj + by*bk), bx = ceil(dims[0]/8), ...; -1 = not allocated, reads
       0) at word dsm_offset[l]; block b's floats at word dsm_data[l] + 512*b, vertex
       (i&7) + 8*((j&7) + 8*(k&7)).  dims[0] == 0: no DSM (a DSM light then falls back to the
       secondary march).  docs/marcher.md section 7. */
    float dsm_lo[VDSL_MAX_LIGHTS][4];
    float dsm_voxel[VDSL_MAX_LIGHTS];
    int32_t dsm_dims[VDSL_MAX_LIGHTS][4];
    uint32_t dsm_offset[VDSL_MAX_LIGHTS];    /* word offset of the block index */
    uint32_t dsm_data[VDSL_MAX_LIGHTS];      /* word offset of block 0 */
    /* derived (vdsl_prepare_params) */
    float cam_n[4];          /* unit n_C */
    float cam_u[4];          /* unit u_C = n_C x v_C  (right; the contract's orientation) */
    float cam_v[4];          /* unit v_C: up orthogonalised against n_C */
    float tan_u, tan_v;      /* tan(f_C/2), tan(f_C/2)/a_C */
    float tau_max;           /* -log(threshold) */
    float ff_nu, ff_k, ff_c2, ff_b2, ff_b3;   /* FF constants: nu, delta_180, 3cos^2-1 term
                                                 coefficient, Taylor coefficients at delta=1 */
    int32_t pad[3];
} vdsl_render_params;

/* Statistics of one call (C).  OpenCL uses an int buffer of VDSL_CL_STATS_WORDS, slots
   VDSL_CL_STAT_*: [nan_count, have_first, x, y, z (float bits), nonfinite_count, 0, 0]. */
typedef struct vdsl_render_stats {
    int64_t nan_count;       /* density evaluations that returned NaN (read as 0) */
    int64_t nonfinite_count; /* colour values / outputs that were NaN or Inf (replaced by 0) */
    int64_t samples;         /* density samples taken (primary + secondary) */
    float first_nan[4];      /* location of the first NaN density seen (xyz), w = 1 if set */
} vdsl_render_stats;

#ifndef VDSL_OPENCL
/* Fill the derived fields; call after setting the inputs, before rendering. */
void vdsl_prepare_params(vdsl_render_params *p);
int32_t vdsl_params_size(void);
int32_t vdsl_stats_size(void);
/* 0 if p is usable, else a negative code: -1 magic/size, -2 counts, -3 step, -4 size. */
int32_t vdsl_check_params(const vdsl_render_params *p);
/* Render rows [y0, y1) (row 0 is the top of the image) into rgba (width*height*4 floats,
   premultiplied, alpha = 1 - T).  scene: the opaque VDSL_SCENE_DATA_T pointer (may be NULL);
   dsm: the DSM store (4-byte words: int32 block indices and float data, see dsm_offset; may
   be NULL: DSM lights fall back to the secondary march); stats may be NULL; otherwise it is
   ACCUMULATED into (zero it first).  Thread-safe for disjoint rows. */
void vdsl_render_rows_ex(const vdsl_render_params *p, const void *scene, const float *dsm,
                         int32_t y0, int32_t y1, float *rgba, vdsl_render_stats *stats);
void vdsl_render_rows(const vdsl_render_params *p, int32_t y0, int32_t y1, float *rgba);
/* vdsl_render_rows_ex that also writes each pixel's deep samples (docs/deep.md): pixel i =
   y*width + x gets counts[i] <= cap samples of 6 floats [Z, ZBack, R, G, B, A] (camera-space
   depths, premultiplied colour) at deep + i*cap*6, front to back. */
void vdsl_render_rows_deep(const vdsl_render_params *p, const void *scene, const float *dsm,
                           int32_t y0, int32_t y1, float *rgba, float *deep, int32_t *counts,
                           int32_t cap, vdsl_render_stats *stats);
#endif

#include "dsm.h"

#endif
