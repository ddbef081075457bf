"""The LLVM backend: llvmlite IR, optimised with the new pass manager, run by MCJIT.

An LLVMLibrary owns its execution engine (and so the machine code): a Field keeps its library
alive, and the engine is dropped with it.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import threading

import llvmlite.binding as llvm
import numpy as np

from vdsl.codegen.emit import FieldIR, entry_names
from vdsl.codegen.llvm import emit_module
from vdsl.core.errors import InternalError
from vdsl.backends.base import DTYPE, Executable, split_run

_init_lock = threading.Lock()
_initialised = False


def _machine():
    """A fresh target machine: an MCJIT engine takes ownership of the one it is given."""
    global _initialised
    with _init_lock:
        if not _initialised:
            llvm.initialize_native_target()
            llvm.initialize_native_asmprinter()
            libm = ctypes.util.find_library("m")
            if libm:
                llvm.load_library_permanently(libm)
            _initialised = True
    target = llvm.Target.from_default_triple()
    return target.create_target_machine(
        cpu=llvm.get_host_cpu_name(), features=llvm.get_host_cpu_features().flatten(), opt=3)


class LLVMLibrary(Executable):
    def __init__(self, fields: list[FieldIR], precision: str = "float32"):
        self.precision = precision
        tm = _machine()
        self.ir_text = str(emit_module(fields, precision))
        try:
            mod = llvm.parse_assembly(self.ir_text)
            mod.verify()
        except RuntimeError as exc:  # invalid generated IR is vdsl's bug: keep the evidence
            import hashlib

            from vdsl.toolchain.cbuild import cache_dir
            path = cache_dir() / f"failed-{hashlib.sha256(self.ir_text.encode()).hexdigest()[:16]}.ll"
            path.write_text(self.ir_text)
            raise InternalError(f"generated LLVM IR is invalid; it is saved in {path}\n{str(exc)[:2000]}") from None
        pto = llvm.PipelineTuningOptions(speed_level=3)
        pto.loop_vectorization = True
        pto.slp_vectorization = True
        pb = llvm.create_pass_builder(tm, pto)
        pb.getModulePassManager().run(mod, pb)
        self.module = mod
        self.engine = llvm.create_mcjit_compiler(mod, tm)
        self.engine.finalize_object()
        real = ctypes.c_float if precision == "float32" else ctypes.c_double
        ptr = ctypes.POINTER(real)
        proto = ctypes.CFUNCTYPE(None, ptr, ptr, ctypes.c_int64)
        self._ptr = ptr
        self.fns, self.ncomp = {}, {}
        for f in fields:
            for fn, comps in entry_names(f):
                addr = self.engine.get_function_address(f"{fn}_batch")
                self.fns[fn] = proto(addr)
                self.ncomp[fn] = len(comps)

    def run(self, fn: str, points) -> np.ndarray:
        pts = self._points(points)
        k = self.ncomp[fn]
        out = np.empty((len(pts), k), dtype=DTYPE[self.precision])
        size = np.dtype(DTYPE[self.precision]).itemsize
        base_in, base_out, f = pts.ctypes.data, out.ctypes.data, self.fns[fn]
        split_run(lambda a, b: f(ctypes.cast(base_in + 3 * a * size, self._ptr),
                                 ctypes.cast(base_out + k * a * size, self._ptr), b - a), len(pts))
        return out


def compile_llvm(fields, precision="float32"):
    return LLVMLibrary(fields, precision)
