"""The C backend: generated C99 built by cc into a cached shared library, called via ctypes.

The library's batch entries are explicitly SIMD (codegen/cstyle.py C_SIMD: VDSL_LANES points
per call, chosen by the preprocessor from the target); `extra_flags` reach the compiler, e.g.
["-DVDSL_LANES=1"] for the scalar form, which gives the same bits."""
from __future__ import annotations

import ctypes

import numpy as np

from vdsl.codegen.emit import FieldIR, emit_source, entry_names
from vdsl.backends.base import DTYPE, Executable, split_run
from vdsl.toolchain.cbuild import load_library

_CT = {"float32": ctypes.c_float, "float64": ctypes.c_double}


def bind_grids(lib) -> None:
    """Point a generated library's gridded fields at the grid runtime and the stamped grids."""
    if not hasattr(lib, "vdsl_bind_grids"):
        return
    from vdsl.ir import gridref
    sample, grad = gridref.entry_addresses()
    n = len(gridref._grids)
    table = (ctypes.c_void_p * max(n, 1))(*[gridref.grid_address(i) for i in range(n)])
    lib.vdsl_bind_grids(ctypes.c_void_p(sample), ctypes.c_void_p(grad), table, n)


class CExecutable(Executable):
    def __init__(self, fields: list[FieldIR], precision: str = "float32", extra_flags=()):
        self.precision = precision
        self.source = emit_source(fields, "c", precision)
        self.lib = load_library({"fields.c": self.source}, name="vdsl-fields",
                                extra_flags=list(extra_flags))
        bind_grids(self.lib)
        ptr = ctypes.POINTER(_CT[precision])
        self.ncomp = {}
        self.fns = {}
        for f in fields:
            for fn, comps in entry_names(f):
                cfn = getattr(self.lib, f"{fn}_batch")
                cfn.argtypes = [ctypes.c_int64, ptr, ptr]
                cfn.restype = None
                self.fns[fn] = cfn
                self.ncomp[fn] = len(comps)

    def address(self, fn: str) -> int:
        """Raw address of `<fn>_batch` (for the grid stamper's callback)."""
        return ctypes.cast(self.fns[fn], ctypes.c_void_p).value

    def run(self, fn: str, points) -> np.ndarray:
        pts = self._points(points)
        out = np.empty((len(pts), self.ncomp[fn]), dtype=DTYPE[self.precision])
        k = self.ncomp[fn]
        size = ctypes.sizeof(_CT[self.precision])
        base_in, base_out = pts.ctypes.data, out.ctypes.data
        f = self.fns[fn]
        split_run(lambda a, b: f(b - a, ctypes.cast(base_in + 3 * a * size, f.argtypes[1]),
                                 ctypes.cast(base_out + k * a * size, f.argtypes[2])), len(pts))
        return out


def compile_c(fields, precision="float32", extra_flags=()):
    return CExecutable(fields, precision, extra_flags)
