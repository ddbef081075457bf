/* C unit tests for the grid runtime. Built and run by tests/runtime/test_grid_c.py, in the
 * float build and the float64 build (-DVDSL_GRID_DOUBLE). Exit status 0 = all passed. */
#include "grid.h"

#include <stdio.h>
#include <stdlib.h>
#include <math.h>

static int failures = 0;
#define CHECK(cond)                                                                     \
    do {                                                                                \
        if (!(cond)) {                                                                  \
            fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond);    \
            failures++;                                                                 \
        }                                                                               \
    } while (0)

static const int KINDS[3] = {VDSL_GRID_DENSE, VDSL_GRID_SPARSE1, VDSL_GRID_SPARSE2};

static vdsl_grid_real poly(vdsl_grid_real x, vdsl_grid_real y, vdsl_grid_real z)
{
    return (vdsl_grid_real)(0.5 + 0.25 * x - 0.125 * y + 0.0625 * z + 0.01 * x * y - 0.02 * y * z + 0.001 * x * x * z);
}

static void test_set_get(void)
{
    int kk, bs;
    for (bs = 4; bs <= 8; bs *= 2)
        for (kk = 0; kk < 3; kk++) {
            vdsl_grid_real bg = (vdsl_grid_real)-1.5, v, out;
            vdsl_grid *g = vdsl_grid_create(KINDS[kk], 37, 20, 9, 1, bs, 0, &bg, NULL, NULL);
            int64_t i, j, k;
            CHECK(g != NULL);
            if (!g) continue;
            CHECK(vdsl_grid_get(g, 3, 4, 5, &out) == VDSL_OK && out == bg);
            CHECK(vdsl_grid_get(g, 37, 0, 0, &out) == VDSL_ERR_RANGE && out == bg);
            CHECK(vdsl_grid_get(g, -1, 0, 0, &out) == VDSL_ERR_RANGE && out == bg);
            for (k = 0; k < 9; k += 2)
                for (j = 0; j < 20; j += 3)
                    for (i = 0; i < 37; i += 5) {
                        v = (vdsl_grid_real)(i + 100 * j + 10000 * k);
                        CHECK(vdsl_grid_set(g, i, j, k, &v) == VDSL_OK);
                    }
            for (k = 0; k < 9; k++)
                for (j = 0; j < 20; j++)
                    for (i = 0; i < 37; i++) {
                        vdsl_grid_get(g, i, j, k, &out);
                        v = (k % 2 == 0 && j % 3 == 0 && i % 5 == 0) ? (vdsl_grid_real)(i + 100 * j + 10000 * k) : bg;
                        CHECK(out == v);
                        CHECK(vdsl_grid_lookup(&g->h, g->index, g->data, i, j, k) == v);
                    }
            v = 1;
            CHECK(vdsl_grid_set(g, 0, 0, 9, &v) == VDSL_ERR_RANGE);
            CHECK(vdsl_grid_shrink_to_fit(g) == VDSL_OK);
            CHECK(vdsl_grid_bytes(g) <= vdsl_grid_capacity_bytes(g));
            vdsl_grid_destroy(g);
        }
}

static void test_float4(void)
{
    int kk;
    for (kk = 0; kk < 3; kk++) {
        vdsl_grid_real bg[4] = {0.1f, 0.2f, 0.3f, 0.4f}, v[4] = {1, 2, 3, 4}, out[4];
        vdsl_grid *g = vdsl_grid_create(KINDS[kk], 16, 16, 16, 4, 4, 0, bg, NULL, NULL);
        CHECK(g != NULL);
        if (!g) continue;
        vdsl_grid_get(g, 5, 5, 5, out);
        CHECK(out[0] == bg[0] && out[3] == bg[3]);
        vdsl_grid_set(g, 5, 5, 5, v);
        vdsl_grid_get(g, 5, 5, 5, out);
        CHECK(out[0] == 1 && out[1] == 2 && out[2] == 3 && out[3] == 4);
        CHECK(vdsl_grid_lookup_c(&g->h, g->index, g->data, 5, 5, 5, 2) == 3);
        /* trilinear at a sample position returns it exactly */
        vdsl_grid_sample(&g->h, g->index, g->data, 5.5f, 5.5f, 5.5f, 1, VDSL_BOUNDARY_BACKGROUND, out);
        CHECK(out[0] == 1 && out[3] == 4);
        vdsl_grid_destroy(g);
    }
}

static void test_huge(void)
{
    /* the appendix's 2750^3 grid: 2.08e10 voxels, addressed without the dense volume */
    int kk;
    for (kk = 1; kk < 3; kk++) {
        vdsl_grid_real v = 42, out = 0;
        vdsl_grid *g = vdsl_grid_create(KINDS[kk], 2750, 2750, 2750, 1, 8, 0, NULL, NULL, NULL);
        CHECK(g != NULL);
        if (!g) continue;
        CHECK(g->h.nvoxels == (int64_t)2750 * 2750 * 2750);
        CHECK(vdsl_grid_set(g, 2749, 2749, 2749, &v) == VDSL_OK);
        CHECK(vdsl_grid_set(g, 0, 2749, 1234, &v) == VDSL_OK);
        CHECK(vdsl_grid_get(g, 2749, 2749, 2749, &out) == VDSL_OK && out == 42);
        CHECK(vdsl_grid_get(g, 2748, 2749, 2749, &out) == VDSL_OK && out == 0);
        CHECK(vdsl_grid_get(g, 0, 2749, 1234, &out) == VDSL_OK && out == 42);
        CHECK(g->h.nblocks == 2);
        CHECK(vdsl_grid_sample_linear(&g->h, g->index, g->data, 2749.5f, 2749.5f, 2749.5f) == 42);
        vdsl_grid_destroy(g);
    }
}

static void test_interp_same_across_kinds(void)
{
    vdsl_grid *g[3];
    int kk, p, ord;
    for (kk = 0; kk < 3; kk++) {
        int64_t i, j, k;
        g[kk] = vdsl_grid_create(KINDS[kk], 24, 24, 24, 1, 4, 2, NULL, NULL, NULL);
        for (k = 4; k < 20; k++)
            for (j = 4; j < 20; j++)
                for (i = 4; i < 20; i++) {
                    vdsl_grid_real v = poly((vdsl_grid_real)i, (vdsl_grid_real)j, (vdsl_grid_real)k);
                    vdsl_grid_set(g[kk], i, j, k, &v);
                }
    }
    srand(1);
    for (p = 0; p < 500; p++) {
        vdsl_grid_real x = (vdsl_grid_real)(24.0 * rand() / RAND_MAX), y = (vdsl_grid_real)(24.0 * rand() / RAND_MAX),
                  z = (vdsl_grid_real)(24.0 * rand() / RAND_MAX);
        for (ord = 1; ord <= 3; ord++) {
            vdsl_grid_real a[3], gr[3][3];
            for (kk = 0; kk < 3; kk++) {
                vdsl_grid_sample(&g[kk]->h, g[kk]->index, g[kk]->data, x, y, z, ord, VDSL_BOUNDARY_CLAMP, a + kk);
                vdsl_grid_gradient(&g[kk]->h, g[kk]->index, g[kk]->data, x, y, z, 2, ord, VDSL_BOUNDARY_BACKGROUND, gr[kk]);
            }
            CHECK(a[0] == a[1] && a[1] == a[2]);
            CHECK(gr[0][0] == gr[1][0] && gr[1][1] == gr[2][1] && gr[0][2] == gr[2][2]);
        }
        /* inside the filled region, order 2 reproduces the (cubic) polynomial */
        if (x > 7 && x < 17 && y > 7 && y < 17 && z > 7 && z < 17) {
            vdsl_grid_real a;
            vdsl_grid_sample(&g[1]->h, g[1]->index, g[1]->data, x, y, z, 2, 0, &a);
            CHECK(fabs((double)a - (double)poly(x - 0.5f, y - 0.5f, z - 0.5f)) < 1e-3);
        }
    }
    for (kk = 0; kk < 3; kk++)
        vdsl_grid_destroy(g[kk]);
}

/* sphere of radius R at C: f = 1 inside, 0 outside */
static const vdsl_grid_real SC[3] = {300.5f, 200.25f, 1000.0f};
static const vdsl_grid_real SR = 20;
static int64_t evals = 0;
static void sphere(int64_t n, const vdsl_grid_real *xyz, vdsl_grid_real *out)
{
    int64_t p;
    evals += n;
    for (p = 0; p < n; p++) {
        const double dx = xyz[3 * p] - SC[0], dy = xyz[3 * p + 1] - SC[1], dz = xyz[3 * p + 2] - SC[2];
        out[p] = (vdsl_grid_real)(dx * dx + dy * dy + dz * dz <= (double)SR * SR ? 1 : 0);
    }
}
static void sphere_iv(const vdsl_grid_real lo[3], const vdsl_grid_real hi[3], vdsl_grid_real *out)
{
    double dmin = 0, dmax = 0;
    int d;
    for (d = 0; d < 3; d++) {
        const double a = lo[d] - SC[d], b = hi[d] - SC[d];
        const double m = a > 0 ? a : (b < 0 ? -b : 0);
        const double M = fabs(a) > fabs(b) ? fabs(a) : fabs(b);
        dmin += m * m;
        dmax += M * M;
    }
    out[0] = (vdsl_grid_real)(dmax <= (double)SR * SR ? 1 : 0);
    out[1] = (vdsl_grid_real)(dmin <= (double)SR * SR ? 1 : 0);
}

static void test_stamp_sparse_cost(void)
{
    int kk;
    for (kk = 1; kk < 3; kk++) {
        vdsl_grid *g = vdsl_grid_create(KINDS[kk], 4096, 4096, 4096, 1, 8, 0, NULL, NULL, NULL);
        const vdsl_grid_real lo[3] = {0, 0, 0}, hi[3] = {4096, 4096, 4096};
        int64_t ball_blocks;
        vdsl_grid_real out;
        CHECK(g != NULL);
        if (!g) continue;
        evals = 0;
        /* the box is the whole grid: the interval callback alone keeps the cost local */
        CHECK(vdsl_grid_stamp(g, NULL, sphere, sphere_iv, lo, hi, VDSL_BLEND_REPLACE, 0) == VDSL_OK);
        /* blocks touching a ball of radius 20 with block 8: at most (40/8+2)^3 = 343 */
        ball_blocks = g->h.nblocks;
        CHECK(ball_blocks > 50 && ball_blocks <= 343);
        CHECK(evals <= 512 * ball_blocks * 2);
        vdsl_grid_get(g, 300, 200, 1000, &out);
        CHECK(out == 1);
        vdsl_grid_get(g, 300, 200, 1030, &out);
        CHECK(out == 0);
        vdsl_grid_destroy(g);
    }
}

static void test_frustum(void)
{
    vdsl_frustum f;
    const vdsl_grid_real eye[3] = {1, 2, 3}, view[3] = {0.3f, -0.2f, -1}, up[3] = {0, 1, 0};
    int p;
    vdsl_frustum_init(&f, eye, view, up, 50, 16.0f / 9.0f, 0.5f, 20, 64, 36, 100);
    for (p = 0; p < 200; p++) {
        vdsl_grid_real c[3], w[3], c2[3];
        c[0] = (vdsl_grid_real)(64.0 * rand() / RAND_MAX);
        c[1] = (vdsl_grid_real)(36.0 * rand() / RAND_MAX);
        c[2] = (vdsl_grid_real)(100.0 * rand() / RAND_MAX);
        vdsl_frustum_cell_to_world(&f, c[0], c[1], c[2], w);
        vdsl_frustum_world_to_cell(&f, w[0], w[1], w[2], c2);
        CHECK(fabs((double)c2[0] - c[0]) < 1e-3 && fabs((double)c2[1] - c[1]) < 1e-3 &&
              fabs((double)c2[2] - c[2]) < 1e-3);
    }
}

/* The per-kind lookups equal the generic ones and the stored values, in and out of range, in
 * allocated and empty blocks and tiles (tile 2 with blocks 4: some tiles stay empty). */
static void test_per_kind_lookups(void)
{
    int kk, c;
    for (kk = 0; kk < 3; kk++) {
        vdsl_grid_real bg[4] = {-1, -2, -3, -4};
        vdsl_grid *g = vdsl_grid_create(KINDS[kk], 37, 21, 19, 4, 4, 2, bg, NULL, NULL);
        int64_t i, j, k, n = 0;
        CHECK(g != NULL);
        if (!g) continue;
        for (k = 0; k < 19; k += 3)
            for (j = 0; j < 21; j += 5)
                for (i = 0; i < 20; i += 2) {
                    vdsl_grid_real v[4] = {(vdsl_grid_real)i, (vdsl_grid_real)j, (vdsl_grid_real)k, (vdsl_grid_real)(i + j + k)};
                    CHECK(vdsl_grid_set(g, i, j, k, v) == VDSL_OK);
                }
        for (k = -2; k < 21; k++)
            for (j = -2; j < 23; j++)
                for (i = -2; i < 39; i++)
                    for (c = 0; c < 4; c++) {
                        const int set = i >= 0 && i < 20 && i % 2 == 0 && j >= 0 && j < 21 &&
                                        j % 5 == 0 && k >= 0 && k < 19 && k % 3 == 0;
                        const vdsl_grid_real want = !set ? bg[c] : (c == 0 ? (vdsl_grid_real)i : c == 1 ? (vdsl_grid_real)j
                                                               : c == 2 ? (vdsl_grid_real)k : (vdsl_grid_real)(i + j + k));
                        const vdsl_grid_real gen = vdsl_grid_lookup_c(&g->h, g->index, g->data, i, j, k, c);
                        const vdsl_grid_real kind = KINDS[kk] == VDSL_GRID_SPARSE2
                                                   ? vdsl_grid_lookup_sparse2_c(&g->h, g->index, g->data, i, j, k, c)
                                               : KINDS[kk] == VDSL_GRID_SPARSE1
                                                   ? vdsl_grid_lookup_sparse1_c(&g->h, g->index, g->data, i, j, k, c)
                                                   : vdsl_grid_lookup_dense_c(&g->h, g->index, g->data, i, j, k, c);
                        n += gen != want || kind != want;
                        /* vdsl_grid_offset: -1 outside and in empty blocks (two-level: never
                         * an offset into the background block), a real offset for set voxels */
                        if (c == 0) {
                            const int64_t o = vdsl_grid_offset(&g->h, g->index, i, j, k);
                            const int out = i < 0 || j < 0 || k < 0 || i >= 37 || j >= 21 || k >= 19;
                            n += (out && o != -1) || (set && o < 0);
                            if (KINDS[kk] == VDSL_GRID_SPARSE2)
                                n += o >= 0 && o < 4 * 64;
                        }
                    }
        CHECK(n == 0);
        vdsl_grid_destroy(g);
    }
}

/* Two-level growth keeps slot 0 (the empty tile) and data block 0 (the background block)
 * untouched, whatever is allocated. */
static void test_two_level_shared_slots(void)
{
    vdsl_grid_real bg = 7, v = 1;
    vdsl_grid *g = vdsl_grid_create(VDSL_GRID_SPARSE2, 64, 64, 64, 1, 4, 2, &bg, NULL, NULL);
    int64_t e, i;
    const int64_t T3 = 8, B3 = 64;
    for (i = 0; i < 64; i += 3)
        CHECK(vdsl_grid_set(g, i, (i * 7) % 64, (i * 13) % 64, &v) == VDSL_OK);
    CHECK(g->h.index_len == g->h.ntop + (g->h.ntiles + 1) * T3);
    CHECK(g->h.data_len == (g->h.nblocks + 1) * B3);
    for (e = 0; e < T3; e++)
        CHECK(g->index[g->h.ntop + e] == 0);
    for (e = 0; e < B3; e++)
        CHECK(g->data[e] == bg);
    for (e = 0; e < g->h.ntop; e++)
        CHECK(g->index[e] >= 0 && g->index[e] <= g->h.ntiles);
    for (e = g->h.ntop; e < g->h.index_len; e++)
        CHECK(g->index[e] >= 0 && g->index[e] <= g->h.nblocks);
    vdsl_grid_destroy(g);
}

int main(void)
{
    test_per_kind_lookups();
    test_two_level_shared_slots();
    test_set_get();
    test_float4();
    test_huge();
    test_interp_same_across_kinds();
    test_stamp_sparse_cost();
    test_frustum();
    if (failures) {
        fprintf(stderr, "%d check(s) failed\n", failures);
        return 1;
    }
    printf("test_grid: all passed (sizeof(vdsl_grid_real)=%d)\n", (int)sizeof(vdsl_grid_real));
    return 0;
}
