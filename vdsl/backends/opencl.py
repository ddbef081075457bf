"""The OpenCL backend: generated OpenCL C, built by pyopencl on the chosen device.

PoCL's CPU device by default (vdsl/toolchain/opencl_device.py; VDSL_OPENCL_DEVICE overrides);
on a GPU the same kernels run unchanged. Built binaries are cached on disk by pyopencl, in
vdsl's cache folder, keyed by the source's hash.

On a CPU device, an entry whose every operation has a vector spelling runs its `_batch_simd`
kernel (W points per work-item as OpenCL vectors; codegen/cstyle.py), others the scalar
`_batch` (VDSL_OPENCL_SIMD=0|1 overrides; runtime/opencl_device.py). Gridded
fields get each grid they read as three read-only buffers (header, index, data), uploaded
once per compiled program.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from vdsl.codegen.emit import FieldIR, emit_source, entry_plans
from vdsl.codegen.cstyle import UnsupportedInDialect
from vdsl.core.errors import InternalError, VolError
from vdsl.toolchain.opencl_device import get_context, get_queue, prefers_simd
from vdsl.backends.base import DTYPE, Executable
from vdsl.toolchain.cbuild import cache_dir


# Work-group sizes, fixed: PoCL generates a kernel's work-group code once per local size (and
# once more for small grids), so letting it choose per launch would rebuild a long kernel for
# new point counts (4 s for Prospero). The kernels ignore the work-items past n.
LOCAL = {"simd": 8, "scalar": 64}


def build_program(source: str, options: list[str] | None = None):
    import pyopencl as cl
    ctx = get_context()
    folder = cache_dir() / "opencl"
    folder.mkdir(parents=True, exist_ok=True)
    try:
        return cl.Program(ctx, source).build(options=options or [], cache_dir=str(folder))
    except cl.RuntimeError as exc:  # a compile error in generated code is vdsl's bug
        import hashlib
        path = folder / f"failed-{hashlib.sha256(source.encode()).hexdigest()[:16]}.cl"
        path.write_text(source)
        raise InternalError(f"generated OpenCL C failed to build; the source is saved in {path}\n{exc}") from None


def grid_buffers(ctx, gids) -> list:
    """Device buffers (header, index, data) of each grid in gids, in the kernels' order."""
    import pyopencl as cl
    from vdsl.ir import gridref
    mf = cl.mem_flags
    return [cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=a)
            for g in gids for a in gridref.cl_arrays(g)]


class OpenCLExecutable(Executable):
    def __init__(self, fields: list[FieldIR], precision: str = "float32"):
        import pyopencl as cl
        self.precision = precision
        try:
            self.source = emit_source(fields, "opencl", precision)
        except UnsupportedInDialect as exc:
            raise VolError(f"the opencl backend cannot compile this field: {exc}") from None
        self.ctx = get_context()
        self.queue = get_queue()
        self.program = build_program(self.source)
        simd = prefers_simd()
        self.plans = {fn: p if simd else replace(p, lanes=0)
                      for fn, p in entry_plans(fields, "opencl", precision).items()}
        self.ncomp = {fn: p.ncomp for fn, p in self.plans.items()}
        self.kernels = {fn: getattr(self.program, f"{fn}_batch_simd" if p.lanes else f"{fn}_batch")
                        for fn, p in self.plans.items()}
        self.grids = {fn: grid_buffers(self.ctx, p.grids) for fn, p in self.plans.items()}
        dev = self.ctx.devices[0]
        self.local = {fn: min(LOCAL["simd" if p.lanes else "scalar"],  # a long kernel may allow fewer
                              self.kernels[fn].get_work_group_info(cl.kernel_work_group_info.WORK_GROUP_SIZE, dev))
                      for fn, p in self.plans.items()}

    def run(self, fn: str, points) -> np.ndarray:
        import pyopencl as cl
        pts = self._points(points)
        n = len(pts)
        plan = self.plans[fn]
        out = np.empty((n, plan.ncomp), dtype=DTYPE[self.precision])
        if n == 0:
            return out
        mf = cl.mem_flags
        d_in = cl.Buffer(self.ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=pts)
        d_out = cl.Buffer(self.ctx, mf.WRITE_ONLY, out.nbytes)
        items = -(-n // plan.lanes) if plan.lanes else n
        local = self.local[fn]
        self.kernels[fn](self.queue, (-(-items // local) * local,), (local,), d_in, d_out, np.int64(n),
                         *self.grids[fn])
        cl.enqueue_copy(self.queue, out, d_out)
        self.queue.finish()
        return out


def compile_opencl(fields, precision="float32"):
    return OpenCLExecutable(fields, precision)
