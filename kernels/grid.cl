/* OpenCL entry points over the shared grid lookups (runtime_c/grid_lookup.h, built with
 * -I runtime_c). The header, index and data buffers are the host arrays byte for byte; a dense
 * grid passes a one-element dummy index buffer. Used by the tests (C vs OpenCL, bit for bit)
 * and as an example for the marcher. */
#include "grid_lookup.h"

__kernel void vdsl_grid_lookup_kernel(__global const vdsl_grid_header *h,
                                      __global const int *index,
                                      __global const vdsl_real *data,
                                      __global const long *ijk,
                                      __global vdsl_real *out)
{
    const size_t p = get_global_id(0);
    const int ch = h->channels;
    int c;
    for (c = 0; c < ch; c++)
        out[p * ch + c] = vdsl_grid_lookup_c(h, index, data, ijk[3 * p], ijk[3 * p + 1],
                                             ijk[3 * p + 2], c);
}

__kernel void vdsl_grid_sample_kernel(__global const vdsl_grid_header *h,
                                      __global const int *index,
                                      __global const vdsl_real *data,
                                      __global const vdsl_real *xyz,
                                      int order, int boundary,
                                      __global vdsl_real *out)
{
    const size_t p = get_global_id(0);
    const int ch = h->channels;
    vdsl_real v[VDSL_MAX_CHANNELS];
    int c;
    vdsl_grid_sample(h, index, data, xyz[3 * p], xyz[3 * p + 1], xyz[3 * p + 2], order, boundary, v);
    for (c = 0; c < ch; c++)
        out[p * ch + c] = v[c];
}

__kernel void vdsl_grid_gradient_kernel(__global const vdsl_grid_header *h,
                                        __global const int *index,
                                        __global const vdsl_real *data,
                                        __global const vdsl_real *xyz,
                                        int fd_order, int order, int boundary,
                                        __global vdsl_real *out)
{
    const size_t p = get_global_id(0);
    const int ch = h->channels;
    vdsl_real v[3 * VDSL_MAX_CHANNELS];
    int c;
    vdsl_grid_gradient(h, index, data, xyz[3 * p], xyz[3 * p + 1], xyz[3 * p + 2], fd_order,
                       order, boundary, v);
    for (c = 0; c < 3 * ch; c++)
        out[p * 3 * ch + c] = v[c];
}
