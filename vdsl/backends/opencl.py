"""The OpenCL backend: generated OpenCL C, built by pyopencl on the chosen device.

PoCL's CPU device by default (vdsl/runtime/opencl_device.py; VDSL_OPENCL_DEVICE overrides);
on a GPU the same kernels run unchanged. Built binaries are cached on disk by pyopencl, in
vdsl's cache folder, keyed by the source's hash.
"""
from __future__ import annotations

import numpy as np

from ..codegen.emit import FieldIR, emit_source, entry_names
from ..codegen.cstyle import UnsupportedInDialect
from ..errors import InternalError, VolError
from ..runtime.opencl_device import get_context, get_queue
from .base import DTYPE, Executable
from .cbuild import cache_dir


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


class OpenCLExecutable(Executable):
    def __init__(self, fields: list[FieldIR], precision: str = "float32"):
        self.precision = precision
        try:
            self.source = emit_source(fields, "opencl", precision)
        except UnsupportedInDialect as exc:
            raise VolError(f"the opencl backend cannot compile this field: {exc}") from None
        self.ctx = get_context()
        self.queue = get_queue()
        self.program = build_program(self.source)
        self.ncomp = {fn: len(c) for f in fields for fn, c in entry_names(f)}
        self.kernels = {fn: getattr(self.program, f"{fn}_batch") for fn in self.ncomp}

    def run(self, fn: str, points) -> np.ndarray:
        import pyopencl as cl
        pts = self._points(points)
        n = len(pts)
        k = self.ncomp[fn]
        out = np.empty((n, k), dtype=DTYPE[self.precision])
        if n == 0:
            return out
        mf = cl.mem_flags
        d_in = cl.Buffer(self.ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=pts)
        d_out = cl.Buffer(self.ctx, mf.WRITE_ONLY, out.nbytes)
        self.kernels[fn](self.queue, (n,), None, d_in, d_out, np.int64(n))
        cl.enqueue_copy(self.queue, out, d_out)
        self.queue.finish()
        return out


def compile_opencl(fields, precision="float32"):
    return OpenCLExecutable(fields, precision)
