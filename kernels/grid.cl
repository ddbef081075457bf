/* OpenCL entry points over the shared grid lookups (runtime_c/grid_lookup.h, built with
 * -I runtime_c). The header, index and data buffers are the host arrays byte for byte; a dense
 * grid passes a one-element dummy index buffer. Used by the tests (C vs OpenCL, bit for bit)
 * and as an example for the marcher. */
#include "grid_lookup.h"

__kernel void vdsl_grid_lookup_kernel(__global const vdsl_grid_header *h,
                                      __global const int *index,
                                      __global const vdsl_grid_real *data,
                                      __global const long *ijk,
                                      __global vdsl_grid_real *out)
{
    const size_t p = get_global_id(0);
    const int ch = h->channels;
    int c;
    for (c = 0; c < ch; c++)
        out[p * ch + c] = vdsl_grid_lookup_c(h, index, data, ijk[3 * p], ijk[3 * p + 1],
                                             ijk[3 * p + 2], c);
}

/* The same through the per-kind lookups (what a kernel bound to one grid kind calls). */
__kernel void vdsl_grid_lookup_kind_kernel(__global const vdsl_grid_header *h,
                                           __global const int *index,
                                           __global const vdsl_grid_real *data,
                                           __global const long *ijk,
                                           __global vdsl_grid_real *out)
{
    const size_t p = get_global_id(0);
    const int ch = h->channels;
    const long i = ijk[3 * p], j = ijk[3 * p + 1], k = ijk[3 * p + 2];
    int c;
    for (c = 0; c < ch; c++)
        out[p * ch + c] = h->kind == VDSL_GRID_SPARSE2 ? vdsl_grid_lookup_sparse2_c(h, index, data, i, j, k, c)
                        : h->kind == VDSL_GRID_SPARSE1 ? vdsl_grid_lookup_sparse1_c(h, index, data, i, j, k, c)
                                                       : vdsl_grid_lookup_dense_c(h, index, data, i, j, k, c);
}

__kernel void vdsl_grid_sample_kernel(__global const vdsl_grid_header *h,
                                      __global const int *index,
                                      __global const vdsl_grid_real *data,
                                      __global const vdsl_grid_real *xyz,
                                      int order, int boundary,
                                      __global vdsl_grid_real *out)
{
    const size_t p = get_global_id(0);
    const int ch = h->channels;
    vdsl_grid_real v[VDSL_MAX_CHANNELS];
    int c;
    vdsl_grid_sample(h, index, data, xyz[3 * p], xyz[3 * p + 1], xyz[3 * p + 2], order, boundary, v);
    for (c = 0; c < ch; c++)
        out[p * ch + c] = v[c];
}

__kernel void vdsl_grid_gradient_kernel(__global const vdsl_grid_header *h,
                                        __global const int *index,
                                        __global const vdsl_grid_real *data,
                                        __global const vdsl_grid_real *xyz,
                                        int fd_order, int order, int boundary,
                                        __global vdsl_grid_real *out)
{
    const size_t p = get_global_id(0);
    const int ch = h->channels;
    vdsl_grid_real v[3 * VDSL_MAX_CHANNELS];
    int c;
    vdsl_grid_gradient(h, index, data, xyz[3 * p], xyz[3 * p + 1], xyz[3 * p + 2], fd_order,
                       order, boundary, v);
    for (c = 0; c < 3 * ch; c++)
        out[p * 3 * ch + c] = v[c];
}

/* Frustum grids (seed section 4.3): f is the host vdsl_frustum struct byte for byte. The
 * mapping divides and takes square roots, so these agree with C to rounding, not bit for bit. */
__kernel void vdsl_frustum_sample_kernel(__global const vdsl_frustum *f,
                                         __global const vdsl_grid_header *h,
                                         __global const int *index,
                                         __global const vdsl_grid_real *data,
                                         __global const vdsl_grid_real *xyz,
                                         int order, int boundary,
                                         __global vdsl_grid_real *out)
{
    const size_t p = get_global_id(0);
    const int ch = h->channels;
    vdsl_grid_real v[VDSL_MAX_CHANNELS];
    int c;
    vdsl_frustum_sample(f, h, index, data, xyz[3 * p], xyz[3 * p + 1], xyz[3 * p + 2], order,
                        boundary, v);
    for (c = 0; c < ch; c++)
        out[p * ch + c] = v[c];
}

/* World-space gradient of a frustum grid (chain rule, vdsl_frustum_gradient). */
__kernel void vdsl_frustum_gradient_kernel(__global const vdsl_frustum *f,
                                           __global const vdsl_grid_header *h,
                                           __global const int *index,
                                           __global const vdsl_grid_real *data,
                                           __global const vdsl_grid_real *xyz,
                                           int fd_order, int order, int boundary,
                                           __global vdsl_grid_real *out)
{
    const size_t p = get_global_id(0);
    const int ch = h->channels;
    vdsl_grid_real v[3 * VDSL_MAX_CHANNELS];
    int c;
    vdsl_frustum_gradient(f, h, index, data, xyz[3 * p], xyz[3 * p + 1], xyz[3 * p + 2],
                          fd_order, order, boundary, v);
    for (c = 0; c < 3 * ch; c++)
        out[p * 3 * ch + c] = v[c];
}
