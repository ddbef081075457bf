/* Test hooks: C entry points into the marcher's internals, for the tests only; the shipped
 * scene libraries do not contain them (tests/runtime/test_march_abi.py checks).  Compiled
 * after the marcher, in the same translation unit:
 *     <prelude>  #include "march.c"  #include "test_hooks.c"
 * by tests/runtime/_march_helpers.py (hooks(), which also sets the ctypes argtypes and wraps
 * each hook) and by the stand-alone runtime_c/tests/test_march.c.
 */
#ifndef VDSL_TEST_HOOKS_C
#define VDSL_TEST_HOOKS_C

/* DSM lookups at points, and the secondary-march integral from points to light l. */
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

#endif
