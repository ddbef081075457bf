"""The LLVM backend: llvmlite IR, optimised with the new pass manager, linked by MCJIT.

An LLVMLibrary owns its execution engines (and so the machine code): a Field keeps its library
alive, and the engines are dropped with it.

Compile latency. The batch entries are explicit vector IR (vdsl/codegen/llvm.py), so the
pipeline runs without the loop and SLP vectorisers (the loop vectoriser was the costliest pass
on long fields, and its scalar remainder loop a second copy of each body for code generation).
Only what is called is emitted: by default the `<fn>_batch` entries; export_all adds every
entry of docs/embedding.md, `points` the point functions. The batches are spread over up to
PARTS modules by size; each module is compiled on its own thread from the moment its text is
built (in its own LLVM context and target machine, to an object file), and the objects are
linked into one engine. llvmlite serialises its C calls under one lock; the two long ones (the
pass pipeline, code generation) touch only their own context and target machine, so they are
made on the unlocked C function (`_unlocked`).

Guards. Where vdsl/ir/guards.py frees min/max of their NaN test (Prospero: all 2,878), the
batch runs the unguarded body for groups of points inside its cube and the exact point
function per lane otherwise. That exact function is needed only off the cube, so (LAZY_EXACT)
it is built and compiled after the library is returned, on a background thread, at LLVM's O0
(COLD: the same operations, so the same values); its address goes into the batch's
EXACT_POINTER global. `run` waits for it where a point lies outside the cube, the scenes wait
for it before marching (scene/llvm_scene.py), and the batch entry itself yields until it is
set, so no caller can see a missing fallback.
"""
from __future__ import annotations

import atexit
import ctypes
import ctypes.util
import os
import threading
import time

import llvmlite.binding as llvm
import numpy as np
from llvmlite import ir
from llvmlite.binding import ffi

from vdsl.codegen.emit import FieldIR
from vdsl.codegen.llvm import EXACT_POINTER, check_fields, default_guard, emit_into, entries, host_lanes, host_x86
from vdsl.codegen.text import llvm_string
from vdsl.core.errors import InternalError
from vdsl.backends.base import DTYPE, Executable, split_run

_init_lock = threading.Lock()
_initialised = False
PARTS = 2                # modules compiled side by side (at most the core count)
# the new pass manager's O2. On explicit vector IR O1-O3 compile and run alike (Prospero); O0
# (no IR pass) compiles noise fields ~30% sooner but runs Prospero's gradient 1.7x slower
SPEED_LEVEL = 2
_DEFAULT = object()
LAZY_EXACT = True        # compile guarded batches' exact fallbacks after returning (below)


def _machine(opt: int = 3):
    """A fresh target machine (code generation level `opt`): an MCJIT engine takes ownership
    of the one it is given."""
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
        cpu=llvm.get_host_cpu_name(), features=llvm.get_host_cpu_features().flatten(), opt=opt)


def _unlocked(name: str):
    """llvmlite's C function `name` without its global lock (or with it, if this llvmlite
    keeps the function elsewhere)."""
    fn = getattr(ffi.lib, name)
    return getattr(fn, "_cfn", fn)


def _optimise(mod, tm, speed_level: int) -> None:
    pto = llvm.PipelineTuningOptions(speed_level=speed_level)
    pto.loop_vectorization = False
    pto.slp_vectorization = False
    pb = llvm.create_pass_builder(tm, pto)
    pm = pb.getModulePassManager()
    _unlocked("LLVMPY_RunNewModulePassManager")(pm, mod, pb)


def _object_code(mod, tm) -> bytes:
    with ffi.OutputString() as err:
        mb = _unlocked("LLVMPY_TargetMachineEmitToMemory")(tm, mod, 1, err)
        if not mb:
            raise RuntimeError(str(err))
    try:
        return ctypes.string_at(ffi.lib.LLVMPY_GetBufferStart(mb), ffi.lib.LLVMPY_GetBufferSize(mb))
    finally:
        ffi.lib.LLVMPY_DisposeMemoryBuffer(mb)


def _failed(text: str, exc: Exception):
    """Invalid generated IR is vdsl's bug: keep the evidence."""
    import hashlib

    from vdsl.toolchain.cbuild import cache_dir
    path = cache_dir() / f"failed-{hashlib.sha256(text.encode()).hexdigest()[:16]}.ll"
    path.write_text(text)
    return InternalError(f"generated LLVM IR is invalid; it is saved in {path}\n{str(exc)[:2000]}")


# (pass pipeline speed level, code generation level): hot code (what is called), and the exact
# point functions that guarded batches fall back to only for points outside their cube, which
# LLVM's O0 (FastISel, the fast register allocator) compiles ~2x sooner (the same operations:
# no level changes a floating-point result)
HOT = (SPEED_LEVEL, 3)
COLD = (0, 0)


def compile_text(text: str, levels=HOT, timings: dict | None = None) -> bytes:
    """Object code of one module text, in a fresh LLVM context and target machine."""
    t0 = time.perf_counter()
    ctx = llvm.create_context()
    tm = _machine(levels[1])
    try:
        mod = llvm.parse_assembly(text, context=ctx)
        mod.verify()
    except RuntimeError as exc:
        raise _failed(text, exc) from None
    t1 = time.perf_counter()
    _optimise(mod, tm, levels[0])
    t2 = time.perf_counter()
    obj = _object_code(mod, tm)
    if timings is not None:
        timings.update(parse=t1 - t0, opt=t2 - t1, mc=time.perf_counter() - t2)
    mod.close()
    return obj


class Compiler:
    """Module texts to object code, each on its own thread as soon as it is submitted (the
    Python that builds the next text runs meanwhile: llvmlite's long calls release the GIL)."""

    def __init__(self):
        self.jobs: list = []       # [thread, object or None, error or None, timings]

    def submit(self, text: str, levels=HOT, label: str = "") -> None:
        job = [None, None, None, {"label": label}]

        def run():
            try:
                job[1] = compile_text(text, levels, job[3])
            except BaseException as exc:      # re-raised on the caller's thread in wait()
                job[2] = exc

        job[0] = threading.Thread(target=run, name=f"vdsl-llvm-{label}", daemon=True)
        job[0].start()
        self.jobs.append(job)

    def wait(self) -> list[bytes]:
        for job in self.jobs:
            job[0].join()
        for job in self.jobs:
            if job[2] is not None:
                raise job[2]
        return [job[1] for job in self.jobs]

    @property
    def timings(self) -> list[dict]:
        return [job[3] for job in self.jobs]


_pending: set = set()           # background compiles of exact point functions


@atexit.register
def _join_pending():
    """LLVM must not be torn down under a thread still compiling."""
    for t in list(_pending):
        t.join()


def _link(objs: list[bytes]):
    engine = llvm.create_mcjit_compiler(llvm.parse_assembly(""), _machine())
    for obj in objs:
        engine.add_object_file(llvm.ObjectFileRef.from_data(obj))
    engine.finalize_object()
    return engine


def _partition(units: list[tuple[int, object]], parts: int) -> list[list]:
    """Units (weight, item) into at most `parts` bins of about equal weight, heaviest first."""
    bins: list[list] = [[] for _ in range(max(1, parts))]
    load = [0] * len(bins)
    for w, item in sorted(units, key=lambda u: -u[0]):
        i = load.index(min(load))
        bins[i].append(item)
        load[i] += w
    return [b for b in bins if b]


def _build_text(emit) -> str:
    module = ir.Module(name=llvm_string("vdsl"))
    emit(module)
    return str(module)


def _module_text(emit) -> str:
    """A module's text, on the caller's thread (benchmarks/compile_bench.py times this)."""
    return _build_text(emit)


class LLVMLibrary(Executable):
    """export_all keeps every entry of docs/embedding.md (<fn>, <fn>_batch, <fn>_grid) callable
    through self.engine; by default only the batch entries are (and the point functions with
    `points`). `guard` (default: vdsl.ir.guards.unguard where it exists) gives each entry a
    fast body for points inside a cube; None compiles the exact body only."""

    def __init__(self, fields: list[FieldIR], precision: str = "float32", export_all: bool = False,
                 points: bool = False, parts: int | None = None, guard=_DEFAULT):
        self.precision = precision
        t0 = time.perf_counter()
        check_fields(fields)
        self.lanes = lanes = host_lanes(precision)
        x86 = host_x86()
        guard = default_guard() if guard is _DEFAULT else guard
        parts = min(parts or PARTS, os.cpu_count() or 1)
        comp = Compiler()
        texts = []

        def submit(emit, levels, label):
            texts.append(_module_text(emit))
            comp.submit(texts[-1], levels, label)

        # the batches first (the hot code, the longest to compile), each module on its own
        # thread as soon as it is built; then the exact point functions where they are called
        # (export_all, points). A guarded batch falls back to them for points outside its
        # cube: with LAZY_EXACT they are built after this returns, on a background thread
        # (run() waits for them where a point is outside; the batch itself waits too)
        ents = entries(fields, guard)
        wanted = export_all or points
        lazy = LAZY_EXACT and not wanted
        units = [(len((e.fast or e).ssa.instrs), e) for e in ents]
        for group in _partition(units, parts):
            submit(lambda m, group=group: [emit_into(m, e, precision, lanes, point=False, batch=True, grid=False,
                                                     x86=x86, indirect=lazy, splat=True) for e in group],
                   HOT, "batch")
        guarded = [e for e in ents if e.fast is not None]
        if wanted or (guarded and not lazy):
            submit(lambda m: [emit_into(m, e, precision, lanes, point=True, batch=False, grid=export_all)
                              for e in (ents if wanted else guarded)], HOT if wanted else COLD, "points")
        self.ir_text = "\n".join(texts)
        t1 = time.perf_counter()
        objs = comp.wait()
        t2 = time.perf_counter()
        self.engine = _link(objs)
        self.timings = {"python": t1 - t0, "wait": t2 - t1, "link": time.perf_counter() - t2,
                        "modules": comp.timings}
        self.radius = {e.fn: e.fast.radius for e in guarded}
        self._exact = None
        if guarded and lazy:
            self._start_exact(guarded, precision, lanes)
        real = ctypes.c_float if precision == "float32" else ctypes.c_double
        ptr = ctypes.POINTER(real)
        proto = ctypes.CFUNCTYPE(None, ptr, ptr, ctypes.c_int64)
        self._ptr = ptr
        self.fns, self.ncomp = {}, {}
        for e in ents:
            addr = self.engine.get_function_address(f"{e.fn}_batch")
            if not addr:
                raise InternalError(f"the LLVM backend did not link {e.fn}_batch")
            self.fns[e.fn] = proto(addr)
            self.ncomp[e.fn] = len(e.ssa.outputs)

    def _start_exact(self, guarded, precision, lanes) -> None:
        """Build, compile and load the guarded entries' exact point functions on a thread, then
        point each batch's EXACT_POINTER at its function."""
        state = {"error": None, "engine": None, "timings": {}}

        def job():
            try:
                text = _build_text(lambda m: [emit_into(m, e, precision, lanes, point=True, batch=False,
                                                         grid=False) for e in guarded])
                engine = _link([compile_text(text, COLD, state["timings"])])
                for e in guarded:
                    addr = engine.get_function_address(e.fn)
                    slot = self.engine.get_global_value_address(EXACT_POINTER.format(fn=e.fn))
                    if not addr or not slot:
                        raise InternalError(f"the LLVM backend did not link the exact {e.fn}")
                    state["engine"] = engine        # before the address: the code must outlive it
                    ctypes.c_uint64.from_address(slot).value = addr
            except BaseException as exc:            # raised by wait_exact()
                state["error"] = exc
            finally:
                _pending.discard(threading.current_thread())

        t = threading.Thread(target=job, name="vdsl-llvm-exact", daemon=True)
        self._exact = (t, state)
        _pending.add(t)
        t.start()

    def wait_exact(self) -> None:
        """Wait until the exact point functions of guarded batches are loaded (their callers
        outside the cube wait for them anyway); raise what their compile raised."""
        if self._exact is None:
            return
        t, state = self._exact
        t.join()
        if state["error"] is not None:
            raise state["error"]
        self.timings["exact"] = state["timings"]

    def run(self, fn: str, points) -> np.ndarray:
        pts = self._points(points)
        if self._exact is not None and self._exact[0].is_alive() and fn in self.radius:
            with np.errstate(invalid="ignore"):
                if not np.all(np.abs(pts) <= self.radius[fn]):
                    self.wait_exact()
        k = self.ncomp[fn]
        out = np.empty((len(pts), k), dtype=DTYPE[self.precision])
        size = np.dtype(DTYPE[self.precision]).itemsize
        base_in, base_out, f = pts.ctypes.data, out.ctypes.data, self.fns[fn]
        split_run(lambda a, b: f(ctypes.cast(base_in + 3 * a * size, self._ptr),
                                 ctypes.cast(base_out + k * a * size, self._ptr), b - a), len(pts))
        return out


def compile_llvm(fields, precision="float32"):
    return LLVMLibrary(fields, precision)
