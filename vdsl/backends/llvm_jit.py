"""The LLVM backend: llvmlite IR, optimised with the new pass manager, run by MCJIT.

An LLVMLibrary owns its execution engine (and so the machine code): a Field keeps its library
alive, and the engine is dropped with it.

Compile latency. Only the `<fn>_batch` entries are called from here (unless export_all), so
the point functions and `<fn>_grid` loops of the emitted module are made internal before
optimising: the point function is inlined into the batch loop and dropped, the grid loop is
dropped unoptimised, and O3 works on one copy of each body instead of three (the batch entry
gets the same machine code). The loop vectoriser's cost on one loop grows with the body's
size times the length of its arithmetic chains (LLVM 22's VPlan CSE infers each recipe's type
afresh by walking its chain): the 7,900-instruction layer3 gradient of fig_11_5_cumulo took
14 s to optimise in float64 and 30 s in float32 (2.3 s without it, for code 1.8x slower).
Above VECTORIZE_WORK the loop is left to the SLP vectoriser alone; of the examples' 176
entries only that one is above it (and Prospero's gradient), docs/performance.md.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import re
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
            # Machine sinking moves instructions into the blocks that use them; fields are one
            # straight-line block inside the batch loop, where it finds nothing to move, yet its
            # register-pressure queries cost ~1 s of Prospero's ~4 s of code generation
            llvm.set_option("vdsl", "-disable-machine-sink")
            libm = ctypes.util.find_library("m")
            if libm:
                llvm.load_library_permanently(libm)
            _initialised = True
    target = llvm.Target.from_default_triple()
    return target.create_target_machine(
        cpu=llvm.get_host_cpu_name(), features=llvm.get_host_cpu_features().flatten(), opt=3)


# chain_work() above which the loop vectoriser is not run: the largest example entry below it
# (fig_11_7_ppt_torus's gradient, 4e5) vectorises in ~2 s; fig_11_5_cumulo's layer3 gradient
# (1.1e6) took 14-33 s
VECTORIZE_WORK = 600_000
# instructions whose result type the vectoriser reads off their operands (so its type inference
# walks back through them); calls, loads, casts and compares end a chain
_CHAIN_OPS = frozenset({"fadd", "fsub", "fmul", "fdiv", "frem", "fneg", "add", "sub", "mul",
                        "xor", "and", "or", "shl", "lshr", "ashr", "select"})
_DEF = re.compile(r'^\s*(%"[^"]+"|%[-\w.$]+) = (\w+) (.*)$', re.M)
_USE = re.compile(r'%"[^"]+"|%[-\w.$]+')


def chain_work(ir_text: str) -> int:
    """Per function, the sum over its instructions of the longest chain of arithmetic ending at
    each (a chain restarts at a call, load, cast or compare), which the loop vectoriser's cost
    on the loop the function is inlined into grows with; the largest over the module. Linear in
    the text (~20 ms for 8,000 instructions)."""
    most = 0
    for body in ir_text.split("\ndefine ")[1:]:      # value names are local to a function
        depth: dict[str, int] = {}
        total = 0
        for name, op, rest in _DEF.findall(body):
            d = 0
            if op in _CHAIN_OPS:
                d = 1 + max((depth.get(u, 0) for u in _USE.findall(rest)), default=0)
            depth[name] = d
            total += d
        most = max(most, total)
    return most


class LLVMLibrary(Executable):
    """export_all keeps every entry of docs/embedding.md (<fn>, <fn>_batch, <fn>_grid) callable
    through self.engine, each optimised; by default only the batch entries are."""

    def __init__(self, fields: list[FieldIR], precision: str = "float32", export_all: bool = False):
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
        if not export_all:            # what is never called from here need not be optimised
            entries = {f"{fn}_batch" for f in fields for fn, _ in entry_names(f)}
            for fn in mod.functions:
                if not fn.is_declaration and fn.name not in entries:
                    fn.linkage = llvm.Linkage.internal
        self.vectorize_work = chain_work(self.ir_text)
        pto = llvm.PipelineTuningOptions(speed_level=3)
        pto.loop_vectorization = self.vectorize_work <= VECTORIZE_WORK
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
