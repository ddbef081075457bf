/* OpenCL entry points of the vdsl marcher.  Compiled as: <scene prelude> #include "march.cl"
 * (vdsl/runtime/march.py inlines the includes from kernels/ and runtime_c/).
 *
 *   vdsl_render_kernel: global size (width, height); one work-item per pixel.
 *   vdsl_dsm_advance_kernel:  global size (nu, nv) of a DSM face, once per vertex plane;
 *   vdsl_dsm_resample_kernel: global size (dims along the face's axes b, c), after each advance.
 *   Each runs at one work-group shape, its global size rounded up to whole groups (CLScene:
 *   PoCL builds a kernel per shape), so every kernel returns at once past its true size.
 *   vdsl_params_size_kernel: sizeof(vdsl_render_params) and the compiled DSM lights (host checks).
 *
 * stats: int[VDSL_CL_STATS_WORDS], slots VDSL_CL_STAT_* (march_codes.h) = [nan_count,
 * have_first, x, y, z (float bits), nonfinite_count, 0, 0]; the "first" NaN location is the
 * first one to win an atomic race (any NaN location).
 */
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

/* Host checks: out[0] = sizeof(vdsl_render_params); out[1] = the lights whose compiled shadow
   method (VDSL_LIGHT_SHADOW) is DSM, for p with every light_shadow NONE: 0 when the methods
   come from the parameters (march.h's default). */
__kernel void vdsl_params_size_kernel(__global const vdsl_render_params *p, __global int *out) {
    int n = 0;
    for (int l = 0; l < VDSL_NUM_LIGHTS; ++l) n += VDSL_LIGHT_SHADOW(l) == VDSL_SHADOW_DSM;
    out[0] = (int)sizeof(vdsl_render_params);
    out[1] = n;
}
