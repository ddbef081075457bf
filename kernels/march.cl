/* OpenCL entry points of the vdsl marcher.  Compiled as: <scene prelude> #include "march.cl"
 * (vdsl/runtime/march.py inlines the includes from kernels/ and runtime_c/).
 *
 *   vdsl_render_kernel: global size (width, height); one work-item per pixel.
 *   vdsl_dsm_advance_kernel:  global size (nu, nv) of a DSM face, once per vertex plane;
 *   vdsl_dsm_resample_kernel: global size (dims along the face's axes b, c), after each advance.
 *   The batched build (the default) replaces the advance by three kernels per plane (and
 *   round): vdsl_dsm_list_kernel and vdsl_dsm_sum_kernel (nu, nv), vdsl_dsm_density_kernel.
 *   Each runs at one work-group shape, its global size rounded up to whole groups (CLScene:
 *   PoCL builds a kernel per shape), so every kernel returns at once past its true size.
 *   vdsl_params_size_kernel: sizeof(vdsl_render_params) and the compiled DSM lights (host checks).
 *
 * stats: int[VDSL_CL_STATS_WORDS], slots VDSL_CL_STAT_* (march_codes.h) = [nan_count,
 * have_first, x, y, z (float bits), nonfinite_count, 0, 0]; the "first" NaN location is the
 * first one to win an atomic race (any NaN location).
 */

/* PoCL's kernel library (3.0, LLVM 14) calls floor, ceil, fabs, sqrt, isnan and isfinite out of
 * line, and each call spills the live registers: the DSM lookup's floors, the sanitiser's isnan,
 * the ray set-up's sqrt sit in every sample's path.  Clang's builtins are the instructions, with
 * the library's bits (tests/runtime/test_opencl_dsm.py): march.c and dsm.c get them through
 * these macros (scalar float and double only, which is all those files use).
 * -DVDSL_CL_LIBRARY_MATH keeps the library's (benchmarks/opencl_dsm.py compares). */
#if defined(__clang__) && !defined(VDSL_CL_LIBRARY_MATH)
#define VDSL_CL_M static inline __attribute__((overloadable, always_inline))
VDSL_CL_M float vdsl_m_floor(float a) { return __builtin_floorf(a); }
VDSL_CL_M float vdsl_m_ceil(float a) { return __builtin_ceilf(a); }
VDSL_CL_M float vdsl_m_fabs(float a) { return __builtin_fabsf(a); }
VDSL_CL_M float vdsl_m_sqrt(float a) { return __builtin_sqrtf(a); }
VDSL_CL_M int vdsl_m_isnan(float a) { return __builtin_isnan(a); }
VDSL_CL_M int vdsl_m_isfinite(float a) { return __builtin_isfinite(a); }
#if defined(cl_khr_fp64)
VDSL_CL_M double vdsl_m_floor(double a) { return __builtin_floor(a); }
VDSL_CL_M double vdsl_m_ceil(double a) { return __builtin_ceil(a); }
VDSL_CL_M double vdsl_m_fabs(double a) { return __builtin_fabs(a); }
VDSL_CL_M double vdsl_m_sqrt(double a) { return __builtin_sqrt(a); }
VDSL_CL_M int vdsl_m_isnan(double a) { return __builtin_isnan(a); }
VDSL_CL_M int vdsl_m_isfinite(double a) { return __builtin_isfinite(a); }
#endif
#undef floor
#undef ceil
#undef fabs
#undef sqrt
#undef isnan
#undef isfinite
#define floor(a) vdsl_m_floor(a)
#define ceil(a) vdsl_m_ceil(a)
#define fabs(a) vdsl_m_fabs(a)
#define sqrt(a) vdsl_m_sqrt(a)
#define isnan(a) vdsl_m_isnan(a)
#define isfinite(a) vdsl_m_isfinite(a)
#endif

#include "march.c"

VDSL_INLINE void vdsl_cl_flush(const vdsl_acc *a, __global int *stats) {
    if (a->nan_count) {
        atomic_add(&stats[VDSL_CL_STAT_NAN_COUNT], a->nan_count);
        if (a->have_first && atomic_cmpxchg(&stats[VDSL_CL_STAT_HAVE_FIRST], 0, 1) == 0) {
            stats[VDSL_CL_STAT_FIRST_NAN] = as_int(a->fx);
            stats[VDSL_CL_STAT_FIRST_NAN + 1] = as_int(a->fy);
            stats[VDSL_CL_STAT_FIRST_NAN + 2] = as_int(a->fz);
        }
    }
    if (a->nonfinite_count) atomic_add(&stats[VDSL_CL_STAT_NONFINITE_COUNT], a->nonfinite_count);
}

__kernel void vdsl_render_kernel(__global const vdsl_render_params *p, VDSL_SCENE_DATA_T scene,
                                 __global const float *dsm, int use_dsm,
                                 __global float *rgba, __global int *stats) {
    int px = (int)get_global_id(0), py = (int)get_global_id(1);
    if (px >= p->width || py >= p->height) return;
    vdsl_acc acc;
    vdsl_acc_init(&acc);
    float out[4];
    vdsl_march_pixel(p, scene, use_dsm ? dsm : 0, px, py, out, &acc, 0);   /* no deep output */
    __global float *o = rgba + ((size_t)py * (size_t)p->width + (size_t)px) * 4;
    o[0] = out[0]; o[1] = out[1]; o[2] = out[2]; o[3] = out[3];
    vdsl_cl_flush(&acc, stats);
}

/* DSM build, one face `fi` of `faces` (from the host's vdsl_dsm_faces), one plane q per
   pair of launches: advance every texel's running integral `run` (nu x nv floats, zeroed before
   q = 0) to plane q, then resample plane q's vertices from I.  The same dsm.c functions as
   the C build (which streams bands of texel rows through all planes instead). */
__kernel void vdsl_dsm_advance_kernel(__global const vdsl_render_params *p, VDSL_SCENE_DATA_T scene,
                                      __global const vdsl_dsm_face *faces, int fi, int q,
                                      __global float *run, __global int *stats) {
    __global const vdsl_dsm_face *f = faces + fi;
    int i = (int)get_global_id(0), j = (int)get_global_id(1);
    if (i >= f->nu || j >= f->nv) return;
    vdsl_acc acc;
    vdsl_acc_init(&acc);
    size_t o = (size_t)j * (size_t)f->nu + (size_t)i;
    run[o] = vdsl_dsm_advance(p, scene, f, i, j, q, run[o], &acc);
    vdsl_cl_flush(&acc, stats);
}

__kernel void vdsl_dsm_resample_kernel(__global const vdsl_render_params *p,
                                       __global const vdsl_dsm_face *faces, int fi, int q,
                                       __global const float *run, __global float *store) {
    __global const vdsl_dsm_face *f = faces + fi;
    int ib = (int)get_global_id(0), ic = (int)get_global_id(1);
    if (ib >= p->dsm_dims[f->light][f->axis_b] || ic >= p->dsm_dims[f->light][f->axis_c]) return;
    vdsl_dsm_resample(p, f, q, ib, ic, run, 0, f->nv - 1, store);
}

/* The batched DSM build (CLScene, the default): the same rays, pieces and sums as the advance
   kernel above, but the densities -- the build's cost -- evaluated by a kernel of their own with
   no control flow around them, which PoCL runs as many work-items per vector instruction as the
   lanes allow (8 floats on AVX2), as the C build batches them; inside the advance kernel's loops
   each work-item runs scalar.  Per plane q, in rounds (one, unless a ray has more than `cap`
   pieces in the plane):
     vdsl_dsm_list_kernel (per texel): the next (at most cap) pieces of the ray's plane-q piece
       after the skip[o] it has summed (vdsl_dsm_advance's head), one reservation of slots in
       the sample list: midpoint xyz, length b - a and in-volume mask, by the expressions of
       vdsl_density_m and vdsl_integrate_piece; cnt = -1 where the ray is done, has no piece
       or (rounds > 0) no more; a ray with more pieces sets ovf and counter[1].
     vdsl_dsm_density_kernel (per listed sample, their number read back): raw densities.
     vdsl_dsm_sum_kernel (per texel): the listed densities summed in order with the arithmetic
       of vdsl_integrate_piece, stopping where the sum passes tau_max / kappa; a ray that has
       more keeps its sum in part[o] (vdsl_real, unrounded) for the next round.  So `run` is bit
       for bit the advance kernel's (tests/runtime/test_opencl_dsm.py).
   then vdsl_dsm_resample_kernel.  List: xyz[3 slot], len[slot], mask[slot],
   raw[v * slots + slot]; the ray arrays (nu x nv) are read and written by their own texel only.
   counter: [0] slots taken, [1] 1 if some ray has more pieces (the host zeroes both). */
#ifndef VDSL_DSM_CAP
#define VDSL_DSM_CAP 32       /* pieces listed per ray and round at most (the host's cap <= this) */
#endif

__kernel void vdsl_dsm_list_kernel(__global const vdsl_render_params *p, VDSL_SCENE_DATA_T scene,
                                   __global const vdsl_dsm_face *faces, int fi, int q, int round,
                                   __global const float *run, __global int *cnt,
                                   __global int *base, __global int *ovf,
                                   __global const int *skip, int cap,
                                   __global vdsl_real *xyz, __global vdsl_real *len,
                                   __global int *mask, __global int *counter) {
    __global const vdsl_dsm_face *f = faces + fi;
    int i = (int)get_global_id(0), j = (int)get_global_id(1);
    if (i >= f->nu || j >= f->nv) return;
    size_t o = (size_t)j * (size_t)f->nu + (size_t)i;
    vdsl_real lim = vdsl_shadow_lim(p), h = vdsl_shadow_h(p);
    int sk = round > 0 ? skip[o] : 0;
    cnt[o] = -1;
    ovf[o] = 0;
    vdsl_real or_[3], nr[3], t0, t1;
    if ((round > 0 && sk == 0) || VR(run[o]) > lim
        || !vdsl_dsm_piece(p, f, i, j, q, h, or_, nr, &t0, &t1)) return;
    vdsl_ray_iv r;
    vdsl_ray_intervals(p, VDSL_NUM_VOLUMES, or_, nr, VR(0), t1, &r);
    vdsl_march_it it;
    vdsl_march_begin(&it, t0, t1, h, VR(0));
    for (int k = 0; k < sk && vdsl_march_next(scene, &r, &it); ++k) {}   /* summed already */
    vdsl_real ta[VDSL_DSM_CAP], tb[VDSL_DSM_CAP];
    int n = 0, over = 0, m = cap < VDSL_DSM_CAP ? cap : VDSL_DSM_CAP;
    while (vdsl_march_next(scene, &r, &it)) {
        if (n == m) { over = 1; break; }
        ta[n] = it.a; tb[n] = it.b; ++n;
    }
    int b0 = n ? atomic_add(&counter[0], n) : 0;
    if (over) counter[1] = 1;
    for (int k = 0; k < n; ++k) {
        size_t s = (size_t)b0 + (size_t)k;
        vdsl_real tm = VR(0.5) * (ta[k] + tb[k]);
        xyz[3 * s] = r.o[0] + tm * r.d[0];
        xyz[3 * s + 1] = r.o[1] + tm * r.d[1];
        xyz[3 * s + 2] = r.o[2] + tm * r.d[2];
        len[s] = tb[k] - ta[k];
        int bits = 0;
        for (int v = 0; v < VDSL_NUM_VOLUMES; ++v)
            if (r.ok[v] && tm >= r.a[v] && tm <= r.b[v]) bits |= 1 << v;
        mask[s] = bits;
    }
    cnt[o] = n; base[o] = b0; ovf[o] = over;
}

__kernel void vdsl_dsm_sum_kernel(__global const vdsl_render_params *p,
                                  __global const vdsl_dsm_face *faces, int fi,
                                  __global float *run, __global vdsl_real *part,
                                  __global const int *cnt, __global const int *base,
                                  __global const int *ovf, __global int *skip, int slots,
                                  __global const vdsl_real *xyz, __global const vdsl_real *len,
                                  __global const int *mask, __global const vdsl_real *raw,
                                  __global int *stats) {
    __global const vdsl_dsm_face *f = faces + fi;
    int i = (int)get_global_id(0), j = (int)get_global_id(1);
    if (i >= f->nu || j >= f->nv) return;
    size_t o = (size_t)j * (size_t)f->nu + (size_t)i;
    int n = cnt[o];
    if (n < 0) return;              /* run stays (vdsl_dsm_advance's early outs), or is final */
    vdsl_acc acc;
    vdsl_acc_init(&acc);
    vdsl_real lim = vdsl_shadow_lim(p), sum = skip[o] > 0 ? part[o] : VR(run[o]);
    int done = 0;
    for (int k = 0; k < n; ++k) {
        size_t s = (size_t)base[o] + (size_t)k;
        vdsl_real rho = VR(0);                    /* vdsl_density_m's sum, volume by volume */
        for (int v = 0; v < VDSL_NUM_VOLUMES; ++v) {
            vdsl_real r = VR(0);
            if ((mask[s] >> v) & 1)
                r = vdsl_sanitize_density(raw[(size_t)v * (size_t)slots + s], xyz[3 * s],
                                          xyz[3 * s + 1], xyz[3 * s + 2], &acc);
            rho += r;
        }
        sum += rho * len[s];
        if (sum > lim) { done = 1; break; }       /* T^L < threshold */
    }
    if (ovf[o] && !done) {                        /* more pieces: the next round lists them */
        part[o] = sum;
        skip[o] += n;
    } else {
        run[o] = sum < VR(3e38) ? (float)sum : 3e38f;   /* never Inf/NaN into the DSM */
        skip[o] = 0;
    }
    vdsl_cl_flush(&acc, stats);
}

/* Raw densities of the n listed samples of one parity (sanitised where they are summed).  No
   per-item early return, which would keep PoCL from running the work-items as vector lanes: the items
   past n (the global size is a whole number of groups, <= slots) recompute sample n - 1 into
   their own unused slots. */
__kernel void vdsl_dsm_density_kernel(VDSL_SCENE_DATA_T scene, int n, int slots,
                                      __global const vdsl_real *xyz, __global const int *mask,
                                      __global vdsl_real *raw) {
    if (n <= 0) return;     /* uniform (an argument): the build launch at scene compile, which
                               must not evaluate a density (its scene data is a dummy) */
    int s = (int)get_global_id(0), r = s < n ? s : n - 1;
    for (int v = 0; v < VDSL_NUM_VOLUMES; ++v)
        if (VDSL_NUM_VOLUMES == 1 || ((mask[r] >> v) & 1))
            raw[(size_t)v * (size_t)slots + (size_t)s] =
                vdsl_scene_density(scene, v, xyz[3 * r], xyz[3 * r + 1], xyz[3 * r + 2]);
}

/* Host checks: out[0] = sizeof(vdsl_render_params); out[1] = the lights whose compiled shadow
   method (VDSL_LIGHT_SHADOW) is DSM, for p with every light_shadow NONE: 0 when the methods
   come from the parameters (march.h's default). */
__kernel void vdsl_params_size_kernel(__global const vdsl_render_params *p, __global int *out) {
    int n = 0;
    for (int l = 0; l < VDSL_NUM_LIGHTS; ++l) n += VDSL_LIGHT_SHADOW(l) == VDSL_SHADOW_DSM;
    out[0] = (int)sizeof(vdsl_render_params);
    out[1] = n;
}
