/* Deep shadow maps (seed 3.3, eqs. 3.29-3.30): the DSM's part of the marcher's interface.
 * march.h includes this header; the implementation is dsm.c, which march.c includes (the DSM
 * build marches with march.c's segment/lattice iterator, and the primary march looks DSMs up).
 * The store's layout is described at the dsm_* fields of vdsl_render_params (march.h); the
 * design is docs/marcher.md section 7.
 */
#ifndef VDSL_DSM_H
#define VDSL_DSM_H

#include "march.h"

#define VDSL_DSM_B (1 << VDSL_DSM_LOG2B)   /* DSM blocks: 8^3 vertices (march_codes.h) */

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
/* The DSM build (docs/marcher.md section 7): vdsl_dsm_faces fills out[0..n) (n <= 6
   returned) with the faces of light l; vdsl_dsm_build_face marches the rays of texel rows
   [j0, j1] of one face (cell rows [j0, j1)) and writes the vertices of those cells into the
   allocated blocks of `store` (index set up, data zeroed by the caller).  Thread-safe for
   disjoint row ranges; cost O(texels x planes) per face.  0 on success. */
int32_t vdsl_dsm_faces(const vdsl_render_params *p, int32_t l, vdsl_dsm_face *out);
int32_t vdsl_dsm_build_face(const vdsl_render_params *p, const void *scene,
                            const vdsl_dsm_face *f, int32_t j0, int32_t j1, float *store,
                            vdsl_render_stats *stats);
#endif

#endif
