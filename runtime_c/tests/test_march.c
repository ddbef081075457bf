/* Stand-alone C test of the marcher (no Python): a hand-written scene prelude, the ray-box
 * cases, the segment union, and the emission / transmittance closed forms of a slab.
 *   cc -std=c99 -O2 -I runtime_c runtime_c/tests/test_march.c -lm -o test_march && ./test_march
 * Run by tests/runtime/test_march_c.py.  Exit status 0 on success. */
#define VDSL_NUM_VOLUMES 2
#define VDSL_NUM_LIGHTS 0
#define VDSL_HAS_EMISSION 1
#define VDSL_TRANSMITTANCE 0
#include "march.h"

VDSL_INLINE VDSL_REAL vdsl_scene_density(VDSL_SCENE_DATA_T scene, int v, VDSL_REAL x,
                                         VDSL_REAL y, VDSL_REAL z) {
    (void)scene; (void)x; (void)y; (void)z;
    return v == 0 ? 2.0f : 0.5f;
}
VDSL_INLINE void vdsl_scene_emission(VDSL_SCENE_DATA_T scene, int v, VDSL_REAL x, VDSL_REAL y,
                                     VDSL_REAL z, VDSL_REAL out[3]) {
    (void)scene; (void)v; (void)x; (void)y; (void)z;
    out[0] = 0.25f; out[1] = 0.5f; out[2] = 1.0f;
}

#include "march.c"
#include "test_hooks.c"   /* vdsl_test_ray_box, vdsl_test_segments */

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int failures = 0;
#define CHECK(cond, ...) do { if (!(cond)) { ++failures; printf("FAIL %s:%d: ", __FILE__, __LINE__); \
    printf(__VA_ARGS__); printf("\n"); } } while (0)

static void test_ray_box(void) {
    float lo[3] = {0, 0, 0}, hi[3] = {1, 1, 1}, t[2];
    float o1[3] = {0.5f, 0.5f, 2}, d1[3] = {-0.0f, 0.0f, -1};
    CHECK(vdsl_test_ray_box(lo, hi, o1, d1, t) && t[0] == 1.0f && t[1] == 2.0f, "axis/-0 hit");
    float o2[3] = {0.0f, 0.5f, 2};        /* grazing the face x = 0 */
    CHECK(vdsl_test_ray_box(lo, hi, o2, d1, t) && t[0] == 1.0f && t[1] == 2.0f, "grazing face");
    float o3[3] = {1.5f, 0.5f, 2};
    CHECK(!vdsl_test_ray_box(lo, hi, o3, d1, t), "miss");
    float o4[3] = {0.5f, 0.5f, 0.5f}, d4[3] = {1, 0, 0};
    CHECK(vdsl_test_ray_box(lo, hi, o4, d4, t) && t[0] == -0.5f && t[1] == 0.5f, "inside");
}

static void test_segments(void) {
    vdsl_render_params p;
    memset(&p, 0, sizeof p);
    /* along -z from z = 10: boxes covering t in [1,2], [2,3] (touching), [5,6], [5.5,5.7] */
    float iv[4][2] = {{5, 6}, {2, 3}, {1, 2}, {5.5f, 5.7f}};
    p.num_volumes = 4;
    for (int i = 0; i < 4; ++i) {
        p.vol_lo[i][0] = 0; p.vol_lo[i][1] = 0; p.vol_lo[i][2] = 10 - iv[i][1];
        p.vol_hi[i][0] = 1; p.vol_hi[i][1] = 1; p.vol_hi[i][2] = 10 - iv[i][0];
    }
    float o[3] = {0.5f, 0.5f, 10}, d[3] = {0, 0, -1}, out[16];
    int n = vdsl_test_segments(&p, o, d, 0.0f, INFINITY, out, 8);
    CHECK(n == 2, "segment count %d", n);
    CHECK(out[0] == 1 && out[1] == 3 && out[2] == 5 && out[3] == 6, "segments %g %g %g %g",
          out[0], out[1], out[2], out[3]);
}

static void test_slab(void) {
    vdsl_render_params p;
    memset(&p, 0, sizeof p);
    p.width = 9; p.height = 7;
    p.eye[2] = 4; p.dir[2] = -1; p.up[1] = 1;
    p.fov = 0.6f; p.aspect = 0;
    p.t_near = 0; p.t_far = 1e30f;
    p.step = 0.033f; p.kappa = 0.7f; p.threshold = 1e-6f;
    p.num_volumes = 2; p.num_lights = 0;
    for (int v = 0; v < 2; ++v)
        for (int k = 0; k < 3; ++k) { p.vol_lo[v][k] = -1; p.vol_hi[v][k] = 1; }
    p.vol_lo[1][2] = 0.0f;                        /* volume 1: the upper half, overlapping */
    vdsl_prepare_params(&p);
    CHECK(vdsl_check_params(&p) == 0, "params");
    float *rgba = calloc((size_t)p.width * p.height * 4, sizeof(float));
    vdsl_render_stats st;
    memset(&st, 0, sizeof st);
    vdsl_render_rows_ex(&p, NULL, NULL, 0, p.height, rgba, &st);
    /* centre pixel: chord 2 through volume 0 (rho 2) and 1 through volume 1 (rho 0.5) */
    float *c = rgba + ((size_t)(p.height / 2) * p.width + p.width / 2) * 4;
    double T = exp(-0.7 * (2.0 * 2.0 + 0.5 * 1.0));
    CHECK(fabs(c[3] - (1.0 - T)) < 2e-6, "alpha %.8f vs %.8f", c[3], 1.0 - T);
    for (int i = 0; i < p.width * p.height; ++i) {
        float a = rgba[4 * i + 3];
        CHECK(fabsf(rgba[4 * i + 0] - 0.25f * a) < 2e-6f && fabsf(rgba[4 * i + 2] - a) < 2e-6f,
              "emission pixel %d", i);
    }
    CHECK(st.nan_count == 0 && st.samples > 0, "stats");
    free(rgba);
}

int main(void) {
    test_ray_box();
    test_segments();
    test_slab();
    if (failures) { printf("%d failures\n", failures); return 1; }
    printf("ok\n");
    return 0;
}
