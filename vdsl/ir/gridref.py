"""Gridded fields in the IR: which grid a `gridsample`/`gridgrad` node reads.

A node's attribute names its grid by a small integer; this registry keeps the Grid objects
(vdsl/runtime/grid.py, float32 payload) alive for the life of the process and hands backends
what they need: the Grid for NumPy, the C entry points and grid pointers for C and LLVM, which
call the grid runtime's `vdsl_grid_sample_many` / `vdsl_grid_gradient_many` through function
pointers bound at load time (so generated code includes no runtime header); for OpenCL, the
grid's three arrays as kernel arguments and grid_lookup.h's inline lookups (cl_header), or,
for the OpenCL marcher, every grid of a scene packed into its one scene-data buffer
(cl_pack, cl_scene_pointers).
"""
from __future__ import annotations

import ctypes

import numpy as np

_grids: dict[int, object] = {}
BOUNDARY = {"background": 0, "clamp": 1}


def register(grid) -> int:
    gid = len(_grids)
    _grids[gid] = grid
    return gid


def grid(gid: int):
    return _grids[gid]


def sample(gid, x, y, z, interp: int, boundary: int):
    g = _grids[gid]
    pts = np.stack([x, y, z], axis=1)
    out = g.sample(pts, interp=interp, boundary="clamp" if boundary else "background")
    return np.asarray(out, dtype=np.float64).reshape(len(pts))


def gradient(gid, x, y, z, axis: int, interp: int, boundary: int, fd_order: int):
    g = _grids[gid]
    pts = np.stack([x, y, z], axis=1)
    out = g.gradient(pts, fd_order=fd_order, interp=interp,
                     boundary="clamp" if boundary else "background")
    return np.asarray(out, dtype=np.float64).reshape(len(pts), 3)[:, axis]


def entry_addresses() -> tuple[int, int]:
    """Addresses of vdsl_grid_sample_many and vdsl_grid_gradient_many (float32 runtime)."""
    from vdsl.runtime.grid import library
    lib = library(False)
    return (ctypes.cast(lib.vdsl_grid_sample_many, ctypes.c_void_p).value,
            ctypes.cast(lib.vdsl_grid_gradient_many, ctypes.c_void_p).value)


def grid_address(gid: int) -> int:
    return _grids[gid].address


C_HELPER = r"""
/* Gridded fields: the host binds the grid runtime's entry points and its grids
 * (vdsl_bind_grids; docs/embedding.md). The payload is float32. */
typedef int (*vdsl_grid_sample_fn)(const void *g, const void *frustum, int64_t n, const float *xyz,
                                   int order, int boundary, float *out);
typedef int (*vdsl_grid_gradient_fn)(const void *g, int64_t n, const float *xyz, int fd_order,
                                     int order, int boundary, float *out);
static vdsl_grid_sample_fn vdsl_grid_sampler;
static vdsl_grid_gradient_fn vdsl_grid_differ;
#include <stdlib.h>
/* The grids by id, copied from the host's array. Ids are the process's registry order, so a
 * long-lived host (a test worker, an editor session) passes more than any fixed size: the
 * table grows. A grown table is a new copy and the old one is never freed, so a thread that
 * reads the table while the host binds again sees either one, both valid for its ids. */
static const void *const *vdsl_grid_table;
void vdsl_bind_grids(void *sample, void *gradient, const void **grids, int n) {
  vdsl_grid_sampler = (vdsl_grid_sample_fn)sample;
  vdsl_grid_differ = (vdsl_grid_gradient_fn)gradient;
  if (n <= 0) return;
  const void **t = (const void **)malloc(sizeof(void *) * (size_t)n);
  if (!t) return;
  for (int i = 0; i < n; ++i) t[i] = grids[i];
  vdsl_grid_table = t;
}
VDSL_INLINE vdsl_real vdsl_gridsample(vdsl_real x, vdsl_real y, vdsl_real z, int gid,
                                      int order, int boundary) {
  float p[3] = {(float)x, (float)y, (float)z}, out[1];
  vdsl_grid_sampler(vdsl_grid_table[gid], 0, 1, p, order, boundary, out);
  return (vdsl_real)out[0];
}
VDSL_INLINE vdsl_real vdsl_gridgrad(vdsl_real x, vdsl_real y, vdsl_real z, int gid, int axis,
                                    int order, int boundary, int fd_order) {
  float p[3] = {(float)x, (float)y, (float)z}, out[3];
  vdsl_grid_differ(vdsl_grid_table[gid], 1, p, fd_order, order, boundary, out);
  return (vdsl_real)out[axis];
}
"""


def cl_header() -> str:
    """runtime_c/grid_lookup.h (and the headers it includes) for OpenCL C, includes inlined so the
    program source is self-contained and its cache key covers the lookups. Placed before the
    field prelude; its payload type is `vdsl_grid_real` (float32), apart from the field's
    `vdsl_real`, so a float64 field reads the float32 payload."""
    from vdsl.core.resources import runtime_dir
    from vdsl.toolchain.includes import inline_includes
    return inline_includes('#include "grid_lookup.h"\n', [runtime_dir()]) + "\n"


CL_HELPER = r"""
/* Gridded fields: grid g reaches the kernels as three buffer arguments, the host arrays byte for
 * byte (header, int32 index, float32 data; docs/embedding.md), passed down to the point
 * functions as vdsl_g<g>_h, vdsl_g<g>_i, vdsl_g<g>_d. The lookups are grid_lookup.h's, as for
 * C (runtime_c/grid.c) and kernels/grid.cl, so the samples agree bit for bit. */
#define VDSL_GRID_BUFFERS(g) vdsl_g##g##_h, vdsl_g##g##_i, vdsl_g##g##_d
#define vdsl_gridsample(x, y, z, g, order, boundary) \
  vdsl_cl_gridsample(VDSL_GRID_BUFFERS(g), x, y, z, order, boundary)
#define vdsl_gridgrad(x, y, z, g, axis, order, boundary, fd_order) \
  vdsl_cl_gridgrad(VDSL_GRID_BUFFERS(g), x, y, z, axis, order, boundary, fd_order)
VDSL_INLINE vdsl_real vdsl_cl_gridsample(__global const vdsl_grid_header *h, __global const int *index,
                                         __global const vdsl_grid_real *data, vdsl_real x,
                                         vdsl_real y, vdsl_real z, int order, int boundary) {
  vdsl_grid_real out[VDSL_MAX_CHANNELS];
  vdsl_grid_sample(h, index, data, (vdsl_grid_real)x, (vdsl_grid_real)y, (vdsl_grid_real)z, order,
                   boundary, out);
  return (vdsl_real)out[0];
}
VDSL_INLINE vdsl_real vdsl_cl_gridgrad(__global const vdsl_grid_header *h, __global const int *index,
                                       __global const vdsl_grid_real *data, vdsl_real x, vdsl_real y,
                                       vdsl_real z, int axis, int order, int boundary, int fd_order) {
  vdsl_grid_real out[3 * VDSL_MAX_CHANNELS];
  vdsl_grid_gradient(h, index, data, (vdsl_grid_real)x, (vdsl_grid_real)y, (vdsl_grid_real)z,
                     fd_order, order, boundary, out);
  return (vdsl_real)out[axis];
}
"""

# Kernel parameters and call arguments that carry grid g into generated OpenCL C.
CL_PARAMS = ("__global const vdsl_grid_header *vdsl_g{g}_h, __global const int *vdsl_g{g}_i, "
             "__global const vdsl_grid_real *vdsl_g{g}_d")
CL_ARGS = "vdsl_g{g}_h, vdsl_g{g}_i, vdsl_g{g}_d"


def cl_arrays(gid: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Header bytes, int32 index (a one-entry dummy for dense grids: OpenCL has no empty
    buffers) and float32 data of grid gid: the kernel arguments of CL_PARAMS."""
    g = _grids[gid]
    hdr = np.frombuffer(g.header_bytes(), np.uint8)
    idx = g.index if len(g.index) else np.full(1, -1, np.int32)
    data = g.data.ravel()
    if not len(data):
        data = np.zeros(1, np.float32)
    return tuple(np.ascontiguousarray(a) for a in (hdr, idx, data))


SCENE_ALIGN = 16   # byte alignment of each array in a packed scene buffer (int64 header fields)


def _align(n: int) -> int:
    return -(-n // SCENE_ALIGN) * SCENE_ALIGN


def cl_layout(gids) -> tuple[dict[int, tuple[int, int, int]], int]:
    """Layout of grids gids packed into one buffer for the OpenCL marcher, whose kernels take a
    single scene-data argument: per grid (each once, by increasing id, so the layout depends on
    the set of grids only) its cl_arrays (header, index, data), each at a SCENE_ALIGN-byte
    offset. Returns ({gid: (header, index, data) byte offsets}, total bytes). The prelude spells
    the offsets as constants (cl_scene_pointers) and the host packs the same layout (cl_pack)."""
    offsets, at = {}, 0
    for g in sorted(set(gids)):
        offs = []
        for a in cl_arrays(g):
            at = _align(at)
            offs.append(at)
            at += a.nbytes
        offsets[g] = tuple(offs)
    return offsets, _align(max(at, 1))   # whole float32s, never empty


def cl_pack(gids) -> np.ndarray:
    """The buffer of cl_layout(gids), as float32 (the marcher's default VDSL_SCENE_DATA_T; the
    header and index bytes ride along reinterpreted)."""
    offsets, total = cl_layout(gids)
    buf = np.zeros(total, np.uint8)
    for g, offs in offsets.items():
        for at, a in zip(offs, cl_arrays(g)):
            buf[at:at + a.nbytes] = a.view(np.uint8).ravel()
    return buf.view(np.float32)


def cl_scene_pointers(g: int, offsets: tuple[int, int, int], scene: str = "scene") -> list[str]:
    """Declarations of grid g's three pointers (the names CL_ARGS passes) into the packed
    scene buffer `scene` at byte offsets `offsets` (cl_layout); OpenCL C allows casts between
    __global pointer types."""
    base = f"(__global const char *){scene}"
    return [f"__global const {t} *vdsl_g{g}_{n} = (__global const {t} *)({base} + {o}ul);"
            for t, n, o in zip(("vdsl_grid_header", "int", "vdsl_grid_real"), "hid", offsets)]


def llvm_call(cg, args, gid: int, which: str, extra: tuple):
    """Call the grid runtime from LLVM IR through constant function and grid addresses."""
    from llvmlite import ir
    b = cg.b
    f32 = ir.FloatType()
    i32, i64 = ir.IntType(32), ir.IntType(64)
    fptr = f32.as_pointer()
    vptr = ir.IntType(8).as_pointer()
    with b.goto_entry_block():
        p = b.alloca(ir.ArrayType(f32, 3))
        out = b.alloca(ir.ArrayType(f32, 12))
    pp = b.bitcast(p, fptr)
    op = b.bitcast(out, fptr)
    for c in range(3):
        v = args[c] if cg.real == f32 else b.fptrunc(args[c], f32)
        b.store(v, b.gep(pp, [ir.Constant(i32, c)]))
    sample_addr, grad_addr = entry_addresses()
    gptr = b.inttoptr(ir.Constant(i64, grid_address(gid)), vptr)
    if which == "sample":
        order, boundary = extra
        fnty = ir.FunctionType(ir.IntType(32), [vptr, vptr, i64, fptr, i32, i32, fptr])
        fn = b.inttoptr(ir.Constant(i64, sample_addr), fnty.as_pointer())
        b.call(fn, [gptr, ir.Constant(vptr, None), ir.Constant(i64, 1), pp,
                    ir.Constant(i32, order), ir.Constant(i32, boundary), op])
        idx = 0
    else:
        axis, order, boundary, fd_order = extra
        fnty = ir.FunctionType(ir.IntType(32), [vptr, i64, fptr, i32, i32, i32, fptr])
        fn = b.inttoptr(ir.Constant(i64, grad_addr), fnty.as_pointer())
        b.call(fn, [gptr, ir.Constant(i64, 1), pp, ir.Constant(i32, fd_order),
                    ir.Constant(i32, order), ir.Constant(i32, boundary), op])
        idx = axis
    v = b.load(b.gep(op, [ir.Constant(i32, idx)]))
    return v if cg.real == f32 else b.fpext(v, cg.real)
