/* Deep shadow maps (seed 3.3, eqs. 3.29-3.30; docs/marcher.md section 7): the lookup the
 * primary march makes and the build, per cube face around the light.  One source for C99 and
 * OpenCL C (dsm.h: the interface).  Included by march.c after the secondary march, whose
 * integral (vdsl_integrate_piece, the segment/lattice iterator) the build's rays share.
 */
#include "dsm.h"

/* ---------------------------------------------------------------------------------------- */
/* deep shadow map (3.29-3.30): integrated density on the vertices x = dsm_lo + h (i, j, k),  */
/* block-sparse, built per cube face around the light by rays through a projective lattice.  */
/* docs/marcher.md section 7.                                                                 */
/*                                                                                            */
/* Store: one buffer of 4-byte words for all lights.  Light l: int32 block index at word      */
/* dsm_offset[l], entry bi + bx (bj + by bk) (SPARSE1 order of grid_lookup.h; bx = ceil(nx/8))*/
/* = block number b or -1; block b's 8^3 floats at word dsm_data[l] + 512 b, vertex           */
/* (i&7) + 8 ((j&7) + 8 (k&7)).  grid_lookup.h's lookups are not used: its samples sit at    */
/* cell centres while DSM values sit on vertices.  The few lines below follow the same flat   */
/* layout instead.                                                                            */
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
/* host entry points (C)                                                                      */
/* ---------------------------------------------------------------------------------------- */
#ifndef VDSL_OPENCL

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

#endif /* !VDSL_OPENCL */
