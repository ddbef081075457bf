/* vdsl ray marcher: the interface between generated scene code and the marcher.
 *
 * ONE source, compiled as C99 (host, shared library loaded through ctypes) and as OpenCL C
 * (kernels/march.cl), through the macros of vdsl_platform.h.  The marcher itself lives in
 * march.c; it is compiled together with a generated "scene prelude".  The full discussion
 * (equations, corrections to the seed, DSM design) is docs/marcher.md.
 *
 * ------------------------------------------------------------------------------------------
 * 1. Translation unit layout
 * ------------------------------------------------------------------------------------------
 *   C:       <prelude>  #include "march.c"          (vdsl/runtime/march.py appends the include)
 *   OpenCL:  <prelude>  #include "march.cl"         (march.cl includes march.c, then the kernels)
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
 *       #define VDSL_PHASE                0 isotropic | 1 Henyey-Greenstein | 2 Fournier-Forand
 *       #define VDSL_TRANSMITTANCE        0 constant (3.25) | 1 linear (3.26) | 2 sampled (3.27-28)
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
 *   (b) #include "march.h"   (optional; march.c includes it anyway.  Include it first if the
 *                             scene functions need VDSL_REAL's default or the constants.)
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
 *       Optional (VDSL_HAS_INTERVAL_HOOK), per-block empty-space skipping inside a volume:
 *       VDSL_INLINE int vdsl_scene_next_interval(VDSL_SCENE_DATA_T scene, int v,
 *               const VDSL_REAL o[3], const VDSL_REAL d[3], VDSL_REAL box0, VDSL_REAL box1,
 *               VDSL_REAL t, VDSL_REAL *a, VDSL_REAL *b);
 *           Ray x(s) = o + s d (d unit).  [box0, box1] is the ray's interval in volume v's AABB
 *           (already clipped to the march range).  Return 1 and the FIRST interval [a, b] of
 *           possibly non-zero density of volume v with b > t STRICTLY and box0 <= a <= b <= box1
 *           (a may be < t), or 0 if there is none.  The default (no hook) returns [box0, box1]
 *           when box1 > t.  Strictness of b > t is what makes the segment loop terminate.
 *   Where volumes overlap their densities add and their colours mix in proportion to density.
 *
 * ------------------------------------------------------------------------------------------
 * 2. Runtime parameters: vdsl_render_params (below).  Flat POD of 4-byte fields only (no
 *    vector types), so the layout is identical in C and OpenCL C; `size` must equal
 *    sizeof(vdsl_render_params) (checked by vdsl_check_params / the Python driver).
 *    Fields marked "derived" are filled by vdsl_prepare_params() (host C, double precision).
 *
 * 3. Entry points (C): see the prototypes at the end of this header.  OpenCL: kernels
 *    vdsl_render_kernel, vdsl_dsm_advance_kernel and vdsl_dsm_resample_kernel in
 *    kernels/march.cl.
 *
 * 4. Deep shadow maps (seed 3.3, eqs. 3.29-3.30): per DSM light, integrated density on a
 *    block-sparse vertex grid (dsm_* fields), built once before the primary march by rays
 *    from the light, one set per cube face around it (vdsl_dsm_face), marched plane by plane
 *    through the grid's vertex planes with their running integrals resampled bilinearly into
 *    each plane's vertices: O(texels x planes), not O(vertices x march length).
 * ------------------------------------------------------------------------------------------
 */
#ifndef VDSL_MARCH_H
#define VDSL_MARCH_H

#include "vdsl_platform.h"

#ifndef VDSL_REAL
#define VDSL_REAL float
#endif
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

#define VDSL_SHADOW_NONE 0
#define VDSL_SHADOW_MARCH 1
#define VDSL_SHADOW_DSM 2
#ifndef VDSL_LIGHT_SHADOW
#define VDSL_LIGHT_SHADOW(i) (p->light_shadow[(i)])
#endif

#define VDSL_MAX_LIGHTS 16
#define VDSL_MAX_VOLUMES 16
#define VDSL_PARAMS_MAGIC 0x7644534du /* "vDSM" */

/* Phase-function switch values (VDSL_PHASE and params.phase). */
#define VDSL_PHASE_ISOTROPIC 0
#define VDSL_PHASE_HG 1
#define VDSL_PHASE_FF 2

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
    /* per light: point light position and colour c^L (no distance fall-off, seed 3.4) */
    float light_pos[VDSL_MAX_LIGHTS][4];
    float light_color[VDSL_MAX_LIGHTS][4];
    int32_t light_shadow[VDSL_MAX_LIGHTS];    /* VDSL_SHADOW_* (used if VDSL_LIGHT_SHADOW is default) */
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

/* Statistics of one call (C).  OpenCL uses an int buffer: [nan_count, have_first, x, y, z
   (float bits), nonfinite_count, 0, 0]. */
typedef struct vdsl_render_stats {
    int64_t nan_count;       /* density evaluations that returned NaN (read as 0) */
    int64_t nonfinite_count; /* colour values / outputs that were NaN or Inf (replaced by 0) */
    int64_t samples;         /* density samples taken (primary + secondary) */
    float first_nan[4];      /* location of the first NaN density seen (xyz), w = 1 if set */
} vdsl_render_stats;

#define VDSL_DSM_LOG2B 3                   /* DSM blocks: 8^3 vertices */
#define VDSL_DSM_B (1 << VDSL_DSM_LOG2B)

/* One cube face of a light's DSM build (vdsl_dsm_faces fills them on the host): the
   vertices x whose offset d = x - L has dominant axis `axis` (ties: lowest axis) with
   sign(d_axis) = sign, id = 2*axis + (sign > 0).  Rays from L through the texels
   (u, v) = (u0 + i du, v0 + j dv), 0 <= i < nu, 0 <= j < nv, i.e. along
   sign*e_axis + u*e_b + v*e_c (b = axis_b < c = axis_c the other axes), cross the vertex
   planes k = k_first + q*sign, 0 <= q < nplanes (nearest the light first; k_last the
   farthest).  Flat POD of 4-byte fields, identical in C and OpenCL C. */
typedef struct vdsl_dsm_face {
    int32_t light, id, axis, sign, axis_b, axis_c;
    int32_t nu, nv;
    int32_t k_first, k_last, nplanes;
    float u0, du, v0, dv;
    int32_t pad;
} vdsl_dsm_face;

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
/* The DSM build (docs/marcher.md section 7): vdsl_dsm_faces fills out[0..n) (n <= 6
   returned) with the faces of light l; vdsl_dsm_build_face marches the rays of texel rows
   [j0, j1] of one face (cell rows [j0, j1)) and writes the vertices of those cells into the
   allocated blocks of `store` (index set up, data zeroed by the caller).  Thread-safe for
   disjoint row ranges; cost O(texels x planes) per face.  0 on success. */
int32_t vdsl_dsm_faces(const vdsl_render_params *p, int32_t l, vdsl_dsm_face *out);
int32_t vdsl_dsm_build_face(const vdsl_render_params *p, const void *scene,
                            const vdsl_dsm_face *f, int32_t j0, int32_t j1, float *store,
                            vdsl_render_stats *stats);
void vdsl_test_dsm_lookup(const vdsl_render_params *p, const float *store, int32_t l,
                          int64_t n, const float *pts, float *out);
void vdsl_test_shadow_integral(const vdsl_render_params *p, const void *scene, int32_t l,
                               int64_t n, const float *pts, float *out);
/* Test helpers (used by tests/runtime): */
int32_t vdsl_test_ray_box(const float lo[3], const float hi[3], const float o[3],
                          const float d[3], float t[2]);
int32_t vdsl_test_segments(const vdsl_render_params *p, const float o[3], const float d[3],
                           float t_lo, float t_hi, float *out, int32_t max_segments);
void vdsl_test_phase(const vdsl_render_params *p, const double *cos_theta, double *out, int32_t n);
void vdsl_test_camera_ray(const vdsl_render_params *p, float px, float py, float out_dir[3]);
#endif

#endif
