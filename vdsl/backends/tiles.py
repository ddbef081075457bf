"""Interval tiles with per-tile tape simplification: fast 2D masks of scalar fields.

The field's IR is linearised once (vdsl.codegen.ssa.linearise, the SSA every backend reads) into
a flat tape for the C tape VM (runtime_c/tape.{h,c}). Rendering a slice z = const:

1. each top-level tile is evaluated with float32 interval arithmetic; a min/max whose operand
   intervals do not overlap is decided for the whole tile;
2. a tile whose interval is entirely > 0 is filled inside, entirely <= 0 outside; otherwise the
   tape is shortened (decided min/max dropped, dead code removed) and the sub-tiles recurse
   with the shorter tape;
3. leaf tiles are evaluated per pixel, in float32, 64 lanes per operation.

The intervals of a tile's (up to 16) sub-tiles are evaluated together, one SIMD lane each.

Top-level tiles are shared among POSIX threads inside the C call (the GIL is released).
The mask is bit-identical to brute-force float32 evaluation by the LLVM and C backends (same
SSA, same float32 rounding of constants and coordinates, IEEE operations, no contraction), see
runtime_c/tape.h for the argument and tests/backends/test_tiles.py for the checks.

Operations the tape VM reads: const, var, add, sub, mul (x*x becomes square), div, neg, sqrt,
min, max, abs, exp, log, sin, cos. Anything else raises TapeUnsupported; `render_mask` then falls
back to brute force (LLVM backend) unless fallback=False.

LLVM's part here: it is the brute-force reference and the fallback; the pruned tapes are
interpreted by the C VM, not JIT-compiled (see docs/performance.md, "Fields").
"""
from __future__ import annotations

import ctypes as C
import statistics
import time
from dataclasses import dataclass

import numpy as np

from vdsl.codegen.ssa import linearise
from vdsl.ir.node import Node

# keep in sync with runtime_c/tape.h
OPCODES = {name: i for i, name in enumerate([
    "const", "add", "sub", "mul", "div", "min", "max",
    "addi", "subi", "rsubi", "muli", "divi", "rdivi", "mini", "maxi",
    "neg", "square", "sqrt", "abs", "exp", "log", "sin", "cos", "copy"])}
NAMES = {v: k for k, v in OPCODES.items()}
SUPPORTED = frozenset({"const", "var", "add", "sub", "mul", "div", "neg", "sqrt", "min", "max",
                       "abs", "exp", "log", "sin", "cos"})
_RR = {"add", "sub", "mul", "div", "min", "max"}
_UNARY = {"neg", "sqrt", "abs", "exp", "log", "sin", "cos"}
# (op, constant first?) -> immediate form; commutative ops ignore the side
_IMM = {("add", False): "addi", ("add", True): "addi", ("mul", False): "muli", ("mul", True): "muli",
        ("min", False): "mini", ("min", True): "mini", ("max", False): "maxi", ("max", True): "maxi",
        ("sub", False): "subi", ("sub", True): "rsubi", ("div", False): "divi", ("div", True): "rdivi"}

DEFAULT_SIZES = (128, 32, 8)
MAX_LEVELS = 8


class TapeUnsupported(ValueError):
    """The expression uses an operation the tape VM does not evaluate."""


class _Ins(C.Structure):
    _fields_ = [("op", C.c_uint32), ("out", C.c_uint32), ("a", C.c_uint32), ("b", C.c_uint32)]


class _Stats(C.Structure):
    _fields_ = [("tiles", C.c_int64 * MAX_LEVELS), ("filled_in", C.c_int64 * MAX_LEVELS),
                ("filled_out", C.c_int64 * MAX_LEVELS), ("tape_len", C.c_int64 * MAX_LEVELS),
                ("leaf_pixels", C.c_int64), ("leaf_ops", C.c_int64)]


_lib = None


def library():
    """The tape VM, built once (cached on disk by cbuild) with its signatures set."""
    global _lib
    if _lib is not None:
        return _lib
    from vdsl.core.resources import runtime_dir
    from vdsl.toolchain.cbuild import load_library
    rt = runtime_dir()
    lib = load_library({"tape.c": (rt / "tape.c").read_text()}, name="vdsl_tape",
                       include_dirs=[rt], extra_flags=["-pthread", "-ffp-contract=off", "-mprefer-vector-width=512"])
    VP, FP, I32, I64 = C.c_void_p, C.POINTER(C.c_float), C.c_int32, C.c_int64
    sigs = {
        "vdsl_tape_new": (VP, [I32, VP, I32]),
        "vdsl_tape_nslots": (I32, [VP]),
        "vdsl_tape_free": (None, [VP]),
        "vdsl_tape_length": (I32, [VP]),
        "vdsl_tape_out_slot": (I32, [VP]),
        "vdsl_tape_copy_out": (None, [VP, VP]),
        "vdsl_tape_interval": (I32, [VP, FP, FP, FP, C.POINTER(I32)]),
        "vdsl_tape_shorten": (VP, [VP, FP, FP]),
        "vdsl_tape_eval": (C.c_int, [VP, I64, FP, FP]),
        "vdsl_tape_render": (C.c_int, [VP, I32, I32, FP, FP, C.c_float, C.POINTER(I32), I32, I32,
                                       C.POINTER(C.c_uint8), FP, C.POINTER(_Stats)]),
    }
    for name, (res, args) in sigs.items():
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = res, args
    _lib = lib
    return lib


def _fp(a: np.ndarray):
    return a.ctypes.data_as(C.POINTER(C.c_float))


def _f32(v: float) -> float:
    return float(np.float32(v))


# ---- building tapes from the SSA ----------------------------------------------------------------

def tape_arrays(root: Node) -> tuple[np.ndarray, int]:
    """The tape of `root` as an (n, 4) uint32 array (op, out, a, b|imm bits) and its result slot.

    Built from vdsl.codegen.ssa.linearise: one tape instruction per SSA instruction, plus a
    `const` instruction where a constant cannot be an immediate (both operands constant, a
    unary of a constant, a constant result)."""
    ssa = linearise([root])
    rows: list[tuple[int, int, int, int]] = []
    slot: dict[int, int] = {}

    def imm_bits(v: float) -> int:
        return int(np.array([v], dtype=np.float32).view(np.uint32)[0])

    def emit(op: str, a: int = 0, b: int = 0) -> int:
        s = 3 + len(rows)
        rows.append((OPCODES[op], s, a, b))
        return s

    def reg(node: Node) -> int:
        if node.op == "var":
            return "xyz".index(node.attr)
        if node.op == "const":
            return emit("const", 0, imm_bits(node.attr))
        return slot[id(node)]

    for ins in ssa.instrs:
        node = ins.node
        op = node.op
        if op not in SUPPORTED:
            raise TapeUnsupported(
                f"the tape VM has no '{op}' operation (it reads {', '.join(sorted(SUPPORTED))}); "
                f"evaluate this field by brute force instead")
        if op in _UNARY:
            slot[id(node)] = emit(op, reg(node.args[0]))
            continue
        a, b = node.args
        if op == "mul" and a is b:
            slot[id(node)] = emit("square", reg(a))
        elif a.op != "const" and b.op != "const":
            slot[id(node)] = emit(op, reg(a), reg(b))
        elif b.op == "const":
            slot[id(node)] = emit(_IMM[(op, False)], reg(a), imm_bits(b.attr))
        else:
            slot[id(node)] = emit(_IMM[(op, True)], reg(b), imm_bits(a.attr))
    out = reg(root)
    arr = np.array(rows, dtype=np.uint32).reshape(-1, 4)
    return arr, out


class Tape:
    """A tape in the C VM (owned; freed with the object)."""

    def __init__(self, root: Node | None = None, *, _handle=None):
        self.lib = library()
        if _handle is None:
            arr, out = tape_arrays(root)
            arr = np.ascontiguousarray(arr)
            h = self.lib.vdsl_tape_new(len(arr), arr.ctypes.data, out)
            if not h:
                raise ValueError("the tape VM rejected the tape (invalid SSA)")
            self.ssa_ops = len(linearise([root]).instrs)
            _handle = h
        else:
            self.ssa_ops = None
        self.handle = _handle

    def __del__(self):
        h, self.handle = getattr(self, "handle", None), None
        if h and getattr(self, "lib", None) is not None:
            self.lib.vdsl_tape_free(h)

    def __len__(self) -> int:
        return self.lib.vdsl_tape_length(self.handle)

    @property
    def out_slot(self) -> int:
        return self.lib.vdsl_tape_out_slot(self.handle)

    def instructions(self) -> np.ndarray:
        """(n, 4) uint32: op, out, a, b (or float32 bits of the immediate)."""
        arr = np.zeros((len(self), 4), dtype=np.uint32)
        if len(arr):
            self.lib.vdsl_tape_copy_out(self.handle, arr.ctypes.data)
        return arr

    def opcode_counts(self) -> dict[str, int]:
        ops, counts = np.unique(self.instructions()[:, 0], return_counts=True)
        return {NAMES[int(o)]: int(c) for o, c in zip(ops, counts)}

    def interval(self, lo, hi) -> tuple[float, float, bool, int]:
        """(lo, hi, maybe_nan, decided min/max) of the result over the box [lo, hi]."""
        lo = np.ascontiguousarray(lo, dtype=np.float32)
        hi = np.ascontiguousarray(hi, dtype=np.float32)
        out = np.zeros(2, dtype=np.float32)
        nan = C.c_int32(0)
        d = self.lib.vdsl_tape_interval(self.handle, _fp(lo), _fp(hi), _fp(out), C.byref(nan))
        return float(out[0]), float(out[1]), bool(nan.value), int(d)

    def shorten(self, lo, hi) -> "Tape":
        """The tape simplified for the box [lo, hi]: equal to this one at every point inside."""
        lo = np.ascontiguousarray(lo, dtype=np.float32)
        hi = np.ascontiguousarray(hi, dtype=np.float32)
        h = self.lib.vdsl_tape_shorten(self.handle, _fp(lo), _fp(hi))
        if not h:
            raise MemoryError("vdsl_tape_shorten")
        return Tape(_handle=h)

    def eval(self, points) -> np.ndarray:
        """float32 values at points (N, 3)."""
        pts = np.ascontiguousarray(np.asarray(points, dtype=np.float32).reshape(-1, 3))
        out = np.empty(len(pts), dtype=np.float32)
        if self.lib.vdsl_tape_eval(self.handle, len(pts), _fp(pts), _fp(out)) != 0:
            raise MemoryError("vdsl_tape_eval")
        return out


# ---- rendering ----------------------------------------------------------------------------------

def pixel_axes(n: int, extent: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """float32 x per column and y per row: meshgrid(linspace(-e, e, n), -linspace(-e, e, n))."""
    lin = np.linspace(-extent, extent, n)
    return lin.astype(np.float32), (-lin).astype(np.float32)


def pixel_points(n: int, extent: float = 1.0, z: float = 0.0) -> np.ndarray:
    """The (n*n, 3) float32 points of the same image, row-major (rows top to bottom)."""
    lin = np.linspace(-extent, extent, n)
    X, Y = np.meshgrid(lin, -lin)
    return np.stack([X.ravel(), Y.ravel(), np.full(n * n, z)], axis=1).astype(np.float32)


def _root_of(src, field: str | None):
    """(IR root, description, brute-force evaluator factory) of a Program, FieldIR or Node."""
    from vdsl.codegen.emit import FieldIR
    if isinstance(src, Node):
        fir = FieldIR("f", "scalar", (src,), None)
        return src, lambda: _compile_brute(fir)
    if isinstance(src, FieldIR):
        if len(src.value) != 1:
            raise ValueError(f"render_mask needs a scalar field; {src.name} has {len(src.value)} components")
        return src.value[0], lambda: _compile_brute(src)
    # a Program
    names = [n for n, k in src.kinds.items() if k in ("scalar", "sdf")]
    if field is None:
        if len(names) != 1:
            raise ValueError(f"name the field to render (field=...): scalar fields are {', '.join(names)}")
        field = names[0]
    fir = src.ir(field)
    if len(fir.value) != 1:
        raise ValueError(f"render_mask needs a scalar field; {field} is a {fir.kind}")
    return fir.value[0], lambda: src.field(field, backend="llvm")


def _compile_brute(fir):
    from vdsl.backends import compile_fields
    from vdsl.backends.field import Field
    return Field(fir, compile_fields([fir], "llvm", "float32"))


@dataclass
class RenderStats:
    tiles: list[int]
    filled_in: list[int]
    filled_out: list[int]
    mean_tape: list[float]
    leaf_pixels: int
    leaf_ops: int


class TileRenderer:
    """A field's tape, ready to render masks of z = const slices."""

    def __init__(self, src, field: str | None = None, sizes=DEFAULT_SIZES, threads: int = 2):
        root, self._brute_factory = _root_of(src, field)
        self.root = root
        self.tape = Tape(root)
        self.sizes = tuple(int(s) for s in sizes)
        if not 1 <= len(self.sizes) <= MAX_LEVELS or min(self.sizes) < 1 or any(
                a % b or a // b > 4 for a, b in zip(self.sizes, self.sizes[1:])):
            raise ValueError(f"tile sizes must be 1..{MAX_LEVELS} levels, each dividing the previous "
                             f"by at most 4 (16 sub-tiles: one interval lane each), e.g. {DEFAULT_SIZES}")
        self.threads = int(threads)
        self._axes: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
        self.last_stats: RenderStats | None = None

    def render(self, n: int = 1024, extent: float = 1.0, z: float = 0.0, *, values: bool = False,
               threads: int | None = None, stats: bool = False, out: np.ndarray | None = None):
        """uint8 mask (n, n), 1 inside (value > 0); with values=True also the float32 values
        (NaN in tiles decided by intervals)."""
        key = (n, float(extent))
        axes = self._axes.get(key)
        if axes is None:
            axes = self._axes[key] = pixel_axes(n, extent)
        xs, ys = axes
        mask = out if out is not None else np.empty((n, n), dtype=np.uint8)
        val = np.empty((n, n), dtype=np.float32) if values else None
        st = _Stats() if stats else None
        sizes = (C.c_int32 * len(self.sizes))(*self.sizes)
        rc = self.tape.lib.vdsl_tape_render(
            self.tape.handle, n, n, _fp(xs), _fp(ys), _f32(z), sizes, len(self.sizes),
            int(threads or self.threads), mask.ctypes.data_as(C.POINTER(C.c_uint8)),
            _fp(val) if val is not None else None, C.byref(st) if st is not None else None)
        if rc != 0:
            raise MemoryError("vdsl_tape_render failed") if rc == -2 else ValueError("vdsl_tape_render: bad arguments")
        if st is not None:
            L = len(self.sizes)
            self.last_stats = RenderStats(
                list(st.tiles[:L]), list(st.filled_in[:L]), list(st.filled_out[:L]),
                [st.tape_len[i] / max(st.tiles[i], 1) for i in range(L)], st.leaf_pixels, st.leaf_ops)
        return (mask, val) if values else mask

    def brute_force(self, n: int = 1024, extent: float = 1.0, z: float = 0.0) -> np.ndarray:
        """float32 values (n, n) from the LLVM backend at the same pixels (the reference)."""
        f = self._brute_factory()
        return f(pixel_points(n, extent, z)).reshape(n, n)


_renderers: dict[tuple, TileRenderer] = {}


def renderer(src, field: str | None = None, sizes=DEFAULT_SIZES, threads: int = 2) -> TileRenderer:
    """A cached TileRenderer per (source, field, sizes)."""
    key = (id(src), field, tuple(sizes))
    r = _renderers.get(key)
    if r is None or (r.root is not _root_of(src, field)[0]):
        r = _renderers[key] = TileRenderer(src, field, sizes, threads)
    r.threads = threads
    return r


def render_mask(src, n: int = 1024, extent: float = 1.0, threads: int = 2, *, field: str | None = None,
                z: float = 0.0, sizes=DEFAULT_SIZES, fallback: bool = True) -> np.ndarray:
    """Inside/outside mask (n, n) uint8 (1 where the field is > 0) of the slice z over
    [-extent, extent]^2, rows top to bottom (y up), by interval tiles. src: a Program (its only
    scalar field, or `field`), a FieldIR or an IR Node. Fields the tape VM cannot read are
    evaluated by brute force with the LLVM backend (fallback=False raises TapeUnsupported)."""
    try:
        r = renderer(src, field, sizes, threads)
    except TapeUnsupported:
        if not fallback:
            raise
        _root, factory = _root_of(src, field)
        f = factory()
        return (f(pixel_points(n, extent, z)).reshape(n, n) > 0).astype(np.uint8)
    return r.render(n, extent, z)


def time_render(src, n: int = 1024, extent: float = 1.0, *, repeats: int = 20, threads: int = 2,
                field: str | None = None, sizes=DEFAULT_SIZES) -> dict:
    """Median / min / max wall time (seconds) of `repeats` renders (after one warm-up), with the
    mask of the last and the render statistics."""
    r = renderer(src, field, sizes, threads)
    out = np.empty((n, n), dtype=np.uint8)
    r.render(n, extent, out=out, stats=True)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        r.render(n, extent, out=out)
        times.append(time.perf_counter() - t0)
    return {"median_s": statistics.median(times), "min_s": min(times), "max_s": max(times),
            "repeats": repeats, "threads": threads, "sizes": r.sizes, "mask": out.copy(),
            "stats": r.last_stats, "tape_len": len(r.tape)}
