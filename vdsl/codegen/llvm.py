"""LLVM IR from the same linear SSA, through llvmlite's IR builder.

Every field entry becomes the ABI of docs/embedding.md: `void <fn>(real x, real y, real z,
real* out)` whose body is the SSA (one LLVM value per instruction), the loop
`<fn>_batch(real* xyz, real* out, i64 n)`, and `<fn>_grid(nx, ny, nz, origin, spacing, out)`
into which the point function is inlined. Operations are spelled by the primitive table's
`llvm` slot, which calls back into the small context object `_Ctx` for constants, intrinsics
and libm functions.

`<fn>_batch` is explicit vector IR: the body once more over <W x real> values (W lanes from
the host's vector registers, `host_lanes`), W points per step, the last partial group through
a zero-padded buffer, so the one vector body serves every n and LLVM's loop vectoriser (the
costliest pass on long fields, and a second scalar copy of the body as its remainder loop) is
not needed. The same table slots spell the vector body: `_Ctx` splats constants, names the
intrinsics' vector forms (whose lowering calls the same scalar libm function per lane), calls
libm per lane, and evaluates the operations in LANEWISE (whose slots build scalar IR) lane by
lane. Nothing is reassociated or contracted: every lane computes what the point function does.

A guard (`guard(roots) -> (fast_roots, radius)`; `default_guard`: vdsl/ir/guards.py's
unguard, which proves the second argument of min/max never NaN inside a cube and relabels them
min_ordered/max_ordered) gives a faster body valid where |x|, |y|, |z| <= radius: a group whose
lanes are all inside runs it (min/max as the bare minps/maxps, VECTOR_LLVM), any other group
runs the exact point function per lane, so the values are the exact body's everywhere. The one
latitude: of +0 and -0, min/max may return either (as LLVM's minnum, which it commutes freely).
`emit_module` (what `vdslc emit --target llvm` writes) is unguarded unless asked.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from llvmlite import ir

from vdsl.codegen.emit import FieldIR, check_symbols, entry_names, linearised
from vdsl.codegen.ssa import SSA, linearise
from vdsl.codegen.text import llvm_string

_REAL = {"float32": ir.FloatType(), "float64": ir.DoubleType()}
_I32, _I64 = ir.IntType(32), ir.IntType(64)
# operations whose llvm slot builds scalar IR only (vdsl/ir/hashgrad.py llvm_build: scalar i32
# constants and a table load; vdsl/ir/gridref.py llvm_call: a runtime call per point): the
# vector body evaluates them lane by lane, through the same slot
LANEWISE = frozenset({"hashgrad", "gridsample", "gridgrad"})


def _bare(which: str, pred: str):
    """min_ordered/max_ordered over vectors: `a pred b ? a : b` (< for min, > for max), the bare
    x86 minps/maxps. Where b is not NaN (what ir/guards.py proves) it is minnum/maxnum: a NaN a
    gives b, and of +0 and -0 it gives b, which minnum leaves open ("either operand"; LLVM
    commutes it freely, so the point function's choice is not fixed either). On x86 it is the
    target's own intrinsic, which the optimiser leaves alone (the generic select costs
    InstCombine ~20% more on Prospero's 2,900 of them) and which is minps whatever the DAG
    combiner makes of selects."""
    def rule(cg, a, t):
        name = _x86_minmax(which, cg)
        if name is None:
            return cg.b.select(cg.b.fcmp_ordered(pred, a[0], a[1]), a[0], a[1])
        fn = cg.module.globals.get(name)
        if fn is None:
            fn = ir.Function(cg.module, ir.FunctionType(cg.real, [cg.real, cg.real]), name)
        return cg.b.call(fn, [a[0], a[1]])
    return rule


def _x86_minmax(which: str, cg) -> str | None:
    """llvm.x86.{sse,sse2,avx}.{min,max}.{ps,pd}[.256] for this vector type, or None (not x86,
    or a width without one: AVX-512's takes a rounding argument)."""
    if not cg.x86:
        return None
    bits = cg.lanes * (32 if cg.scalar == ir.FloatType() else 64)
    suffix = "ps" if cg.scalar == ir.FloatType() else "pd"
    if bits == 128:
        return f"llvm.x86.{'sse' if suffix == 'ps' else 'sse2'}.{which}.{suffix}"
    if bits == 256:
        return f"llvm.x86.avx.{which}.{suffix}.256"
    return None


# the vector spelling of operations whose table `llvm` slot is the scalar rule (the table's
# cvec slot is C's): min/max with b proved not NaN drop minnum's NaN test
VECTOR_LLVM = {"min_ordered": _bare("min", "<"), "max_ordered": _bare("max", ">")}


def host_lanes(precision: str) -> int:
    """Lanes of the host's widest vector register for `precision`: 64 bytes with AVX-512F, 32
    with AVX, else 16 (SSE2, NEON)."""
    import llvmlite.binding as llvm
    feats = llvm.get_host_cpu_features()
    width = 64 if feats.get("avx512f") else 32 if feats.get("avx") else 16
    return width // (4 if precision == "float32" else 8)


def host_x86() -> bool:
    """Whether the host (for which the JIT and `vdslc emit --target llvm` build) is x86."""
    import llvmlite.binding as llvm
    return llvm.get_process_triple().split("-")[0] in ("x86_64", "i386", "i486", "i586", "i686")


class _Ctx:
    """What the table's llvm slots build with: cg.b (the builder), cg.real (the value type:
    the scalar, or <lanes x scalar> in a vector body), cg.const, cg.intrinsic, cg.libm."""

    def __init__(self, module: ir.Module, builder: ir.IRBuilder, real, lanes: int = 1, x86: bool = False,
                 splat: bool = False):
        self.module, self.b, self.scalar, self.lanes, self.x86 = module, builder, real, lanes, x86
        self.splat = splat
        self.real = real if lanes == 1 else ir.VectorType(real, lanes)
        self._consts: dict[float, ir.Constant] = {}

    def const(self, v: float):
        c = self._consts.get(v)
        if c is None:
            s = ir.Constant(self.scalar, v)
            if self.lanes == 1:
                c = s
            elif self.splat:    # LLVM 19's `splat (float C)`: one operand's text, not `lanes`
                c = _Text(self.real, f"splat ({s.type} {s.get_reference()})")
            else:
                c = ir.Constant(self.real, [s] * self.lanes)
            # -0.0 == 0.0 as a key: keep both apart
            if v != 0.0:
                self._consts[v] = c
        return c

    def intrinsic(self, name: str, args):
        suffix = self.scalar.intrinsic_name
        full = f"{name}.{suffix if self.lanes == 1 else f'v{self.lanes}{suffix}'}"
        fn = self.module.globals.get(full)
        if fn is None:
            fn = ir.Function(self.module, ir.FunctionType(self.real, [self.real] * len(args)), full)
        return self.b.call(fn, list(args))

    def libm(self, name: str, args):
        if self.lanes > 1:      # no vector libm without fast-math: the scalar call per lane
            return self.per_lane(lambda cg, a: cg.libm(name, a), args)
        cname = name + ("f" if self.real == ir.FloatType() else "")
        fn = self.module.globals.get(cname)
        if fn is None:
            fn = ir.Function(self.module, ir.FunctionType(self.real, [self.real] * len(args)), cname)
        return self.b.call(fn, list(args))

    def per_lane(self, rule, args):
        """rule(scalar_ctx, lane_args) -> scalar value, over the lanes into one vector."""
        cg = _Ctx(self.module, self.b, self.scalar)
        out = _poison(self.real)
        for j in range(self.lanes):
            lane = ir.Constant(_I32, j)
            out = self.b.insert_element(out, rule(cg, [self.b.extract_element(a, lane) for a in args]), lane)
        return out


class _Text(ir.FormattedConstant):
    """A constant spelled as given (llvmlite would spell a vector element by element)."""

    def __init__(self, typ, text: str):
        super().__init__(ir.IntType(8), text)
        self.type = typ


def _poison(t):
    return _Text(t, "poison")


def _body(cg: _Ctx, ssa: SSA, coords) -> list:
    from vdsl.ir.primitives import PRIMITIVES
    vals: dict[int, object] = {}

    def operand(node):
        if node.op == "const":
            return cg.const(node.attr)
        if node.op == "var":
            return coords["xyz".index(node.attr)]
        return vals[id(node)]

    for ins in ssa.instrs:
        rule, node = PRIMITIVES[ins.op].llvm, ins.node
        args = [operand(a) for a in node.args]
        if cg.lanes > 1 and ins.op in VECTOR_LLVM:
            rule = VECTOR_LLVM[ins.op]
        if cg.lanes > 1 and ins.op in LANEWISE:
            vals[id(node)] = cg.per_lane(lambda s, a: rule(s, a, node.attr), args)
        else:
            vals[id(node)] = rule(cg, args, node.attr)
    return [operand(o) for o in ssa.outputs]


def _point_function(module: ir.Module, fn: str, ssa: SSA, real) -> ir.Function:
    """void <fn>(real x, real y, real z, real* out): the SSA body, inlined into the grid loop."""
    ptr = real.as_pointer()
    func = ir.Function(module, ir.FunctionType(ir.VoidType(), [real, real, real, ptr]), fn)
    func.attributes.add("alwaysinline")
    b = ir.IRBuilder(func.append_basic_block("entry"))
    results = _body(_Ctx(module, b, real), ssa, list(func.args[:3]))
    for c, v in enumerate(results):
        b.store(v, b.gep(func.args[3], [ir.Constant(_I64, c)]))
    b.ret_void()
    return func


def _declare_point(module: ir.Module, fn: str, real) -> ir.Function:
    """The point function of another module (a part compiled apart, llvm_jit)."""
    f = module.globals.get(fn)
    if f is None:
        f = ir.Function(module, ir.FunctionType(ir.VoidType(), [real, real, real, real.as_pointer()]), fn)
    return f


def _loop(b: ir.IRBuilder, func, n, body, start=None):
    """for (i = start; i < n; ++i) body(b, i)"""
    start = ir.Constant(_I64, 0) if start is None else start
    pre = b.block
    loop = func.append_basic_block("loop")
    done = func.append_basic_block("done")
    b.cbranch(b.icmp_signed("<", start, n), loop, done)
    b.position_at_end(loop)
    i = b.phi(_I64)
    i.add_incoming(start, pre)
    body(b, i)
    nxt = b.add(i, ir.Constant(_I64, 1))
    i.add_incoming(nxt, b.block)
    b.cbranch(b.icmp_signed("<", nxt, n), loop, done)
    b.position_at_end(done)


def _concat(b: ir.IRBuilder, vecs: list):
    """One vector of the given vectors' lanes, in order (padded to a power of two of them)."""
    vecs = list(vecs)
    while len(vecs) > 1:
        if len(vecs) % 2:
            vecs.append(_poison(vecs[0].type))
        w = vecs[0].type.count
        mask = ir.Constant(ir.VectorType(_I32, 2 * w), list(range(2 * w)))
        vecs = [b.shuffle_vector(vecs[i], vecs[i + 1], mask) for i in range(0, len(vecs), 2)]
    return vecs[0]


def _shuffle(b: ir.IRBuilder, v, idx: list[int]):
    mask = ir.Constant(ir.VectorType(_I32, len(idx)), idx)
    return b.shuffle_vector(v, _poison(v.type), mask)


@dataclass(frozen=True)
class Fast:
    """A body valid only inside the cube |x|, |y|, |z| <= radius (a guard's result)."""
    ssa: SSA
    radius: float


def _inside(b: ir.IRBuilder, cg: _Ctx, coords, radius: float):
    """i1: every lane's |x|, |y|, |z| <= radius (false for NaN)."""
    r = radius
    if cg.scalar == ir.FloatType() and float(np.float32(r)) > r:
        r = float(np.nextafter(np.float32(r), np.float32(0)))      # round towards the cube
    lim = cg.const(r)
    ok = None
    for c in coords:
        t = b.fcmp_ordered("<=", cg.intrinsic("llvm.fabs", [c]), lim)
        ok = t if ok is None else b.and_(ok, t)
    bits = b.bitcast(ok, ir.IntType(cg.lanes))
    return b.icmp_unsigned("==", bits, ir.Constant(ir.IntType(cg.lanes), (1 << cg.lanes) - 1))


EXACT_POINTER = "{fn}.exact"    # the global through which a batch calls its exact point function


def exact_pointer(module: ir.Module, fn: str, real) -> ir.GlobalVariable:
    """The global (null until set) holding the address of `fn`'s exact point function."""
    ft = ir.FunctionType(ir.VoidType(), [real, real, real, real.as_pointer()]).as_pointer()
    gv = ir.GlobalVariable(module, ft, EXACT_POINTER.format(fn=fn))
    gv.initializer = ir.Constant(ft, None)
    gv.align = 8
    return gv


def _await_pointer(b: ir.IRBuilder, func, gv: ir.GlobalVariable):
    """The function address in gv, yielding the CPU until it is set (llvm_jit sets it when the
    exact functions' module is loaded; its Python entry waits for that first where a point lies
    outside the cube, so this loop is the rest of the ABI's callers' guarantee)."""
    spin, ready = func.append_basic_block("await"), func.append_basic_block("ready")
    b.branch(spin)
    b.position_at_end(spin)
    fp = b.load_atomic(gv, "acquire", 8)
    null = b.icmp_unsigned("==", b.ptrtoint(fp, _I64), ir.Constant(_I64, 0))
    wait = func.append_basic_block("yield")
    b.cbranch(null, wait, ready)
    b.position_at_end(wait)
    yf = b.module.globals.get("sched_yield") or ir.Function(b.module, ir.FunctionType(_I32, []), "sched_yield")
    b.call(yf, [])
    b.branch(spin)
    b.position_at_end(ready)
    return fp


def _batch_function(module: ir.Module, fn: str, ssa: SSA, real, lanes: int,
                    fast: Fast | None = None, point: ir.Function | None = None, x86: bool = False,
                    splat: bool = False) -> None:
    """<fn>_batch(xyz, out, n): groups of `lanes` points through the vector body; the last
    partial group is copied into a zero-padded buffer, run whole, and its first n % lanes
    results copied out. With `fast`, a group all inside its cube runs fast.ssa, any other the
    exact point function `point` lane by lane: a function of this module, or a global holding
    its address (EXACT_POINTER: set once a module compiled apart is loaded)."""
    W, k = lanes, len(ssa.outputs)
    ptr = real.as_pointer()
    vt = ir.VectorType(real, W)
    size = 4 if real == ir.FloatType() else 8
    func = ir.Function(module, ir.FunctionType(ir.VoidType(), [ptr, ptr, _I64]), f"{fn}_batch")
    xyz, out, n = func.args
    xyz.add_attribute("noalias")
    out.add_attribute("noalias")
    b = ir.IRBuilder(func.append_basic_block("entry"))
    tmp_in = b.bitcast(b.alloca(ir.ArrayType(real, 3 * W)), ptr)
    tmp_out = b.bitcast(b.alloca(ir.ArrayType(real, k * W)), ptr)
    cW = ir.Constant(_I64, W)
    full = b.sdiv(n, cW)                                        # whole groups
    rem = b.sub(n, b.mul(full, cW))                             # points in the last, partial one
    groups = b.add(full, b.zext(b.icmp_signed(">", rem, ir.Constant(_I64, 0)), _I64))

    def group(b, g):
        is_full = b.icmp_signed("<", g, full)
        src = b.gep(xyz, [b.mul(g, ir.Constant(_I64, 3 * W))])
        dst = b.gep(out, [b.mul(g, ir.Constant(_I64, k * W))])
        direct, fill, body = (func.append_basic_block(s) for s in ("direct", "fill", "body"))
        b.cbranch(is_full, direct, fill)
        b.position_at_end(direct)
        b.branch(body)
        b.position_at_end(fill)
        b.store(ir.Constant(ir.VectorType(real, 3 * W), None), b.bitcast(tmp_in, ir.VectorType(real, 3 * W).as_pointer()))
        _loop(b, func, b.mul(rem, ir.Constant(_I64, 3)),
              lambda b, j: b.store(b.load(b.gep(src, [j])), b.gep(tmp_in, [j])))
        fill_end = b.block
        b.branch(body)
        b.position_at_end(body)
        pin, pout = b.phi(ptr), b.phi(ptr)
        pin.add_incoming(src, direct)
        pin.add_incoming(tmp_in, fill_end)
        pout.add_incoming(dst, direct)
        pout.add_incoming(tmp_out, fill_end)
        v = b.load(b.bitcast(pin, ir.VectorType(real, 3 * W).as_pointer()), align=size)
        coords = [_shuffle(b, v, list(range(c, 3 * W, 3))) for c in range(3)]
        cg = _Ctx(module, b, real, W, x86, splat)

        def store(results):
            if k == 1:
                b.store(results[0], b.bitcast(pout, vt.as_pointer()), align=size)
            else:       # interleave: point j's components are out[k j .. k j + k - 1]
                wide = _concat(b, results)
                inter = _shuffle(b, wide, [c * W + j for j in range(W) for c in range(k)])
                b.store(inter, b.bitcast(pout, inter.type.as_pointer()), align=size)

        if fast is None:
            store(_body(cg, ssa, coords))
        else:
            fastb, slowb, joined = (func.append_basic_block(s) for s in ("fast", "exact", "joined"))
            b.cbranch(_inside(b, cg, coords, fast.radius), fastb, slowb)
            b.position_at_end(fastb)
            store(_body(cg, fast.ssa, coords))
            b.branch(joined)
            b.position_at_end(slowb)
            target = point
            if isinstance(point, ir.GlobalVariable):
                target = _await_pointer(b, func, point)
            for j in range(W):
                lane = ir.Constant(_I32, j)
                b.call(target, [b.extract_element(c, lane) for c in coords]
                       + [b.gep(pout, [ir.Constant(_I64, k * j)])],
                       attrs=("noinline",) if target is point else ())
            b.branch(joined)
            b.position_at_end(joined)
        flush, after = func.append_basic_block("flush"), func.append_basic_block("next")
        b.cbranch(is_full, after, flush)
        b.position_at_end(flush)
        _loop(b, func, b.mul(rem, ir.Constant(_I64, k)),
              lambda b, j: b.store(b.load(b.gep(tmp_out, [j])), b.gep(dst, [j])))
        b.branch(after)
        b.position_at_end(after)

    _loop(b, func, groups, group)
    b.ret_void()


def _grid_function(module: ir.Module, fn: str, point: ir.Function, k: int, real) -> None:
    """<fn>_grid(nx, ny, nz, origin, spacing, out): points origin + (i, j, k) * spacing, i fastest."""
    i64 = _I64
    ptr = real.as_pointer()
    func = ir.Function(module, ir.FunctionType(ir.VoidType(), [i64, i64, i64, ptr, ptr, ptr]), f"{fn}_grid")
    nx, ny, nz, origin, spacing, out = func.args
    b = ir.IRBuilder(func.append_basic_block("entry"))
    o = [b.load(b.gep(origin, [ir.Constant(i64, c)])) for c in range(3)]
    h = [b.load(b.gep(spacing, [ir.Constant(i64, c)])) for c in range(3)]

    def coord(b, c, idx):
        return b.fadd(o[c], b.fmul(b.sitofp(idx, real), h[c]))

    def over_z(b, iz):
        def over_y(b, iy):
            def over_x(b, ix):
                lin = b.add(b.mul(b.add(b.mul(iz, ny), iy), nx), ix)
                b.call(point, [coord(b, 0, ix), coord(b, 1, iy), coord(b, 2, iz),
                               b.gep(out, [b.mul(lin, ir.Constant(i64, k))])])
            _loop(b, func, nx, over_x)
        _loop(b, func, ny, over_y)

    _loop(b, func, nz, over_z)
    b.ret_void()


def default_guard():
    """A guard over vdsl/ir/guards.py's unguard (one Bounds shared by the entries of a compile:
    a gradient repeats its value's nodes), or None where that module is absent. `rewrites`:
    the operations it may rewrite."""
    try:
        from vdsl.ir.guards import ORDERED, Bounds, unguard
    except ImportError:
        return None
    bounds = Bounds()

    def guard(roots):
        u = unguard(roots, bounds)
        return u.roots, u.radius
    guard.rewrites = frozenset(ORDERED)
    return guard


@dataclass
class Entry:
    """One field entry: its name, SSA, and the fast body a guard gave (or None)."""
    fn: str
    ssa: SSA
    fast: Fast | None


def entries(fields: list[FieldIR], guard=None) -> list[Entry]:
    """guard(roots) -> (fast roots, the radius of the cube they hold in, or None)."""
    out = []
    for fn, _what, ssa in linearised(fields):
        fast = None
        if guard is not None:
            roots, radius = guard(list(ssa.outputs))
            if radius is not None and list(roots) != list(ssa.outputs):
                fast = Fast(linearise(list(roots)), float(radius))
        out.append(Entry(fn, ssa, fast))
    return out


def emit_into(module: ir.Module, e: Entry, precision: str, lanes: int, *, point: bool,
              batch: bool, grid: bool, x86: bool = False, indirect: bool = False,
              splat: bool = False) -> None:
    """The chosen functions of entry `e` into `module`; a guarded batch without its point
    function here calls it in another module: declared, or with `indirect` through the global
    exact_pointer. x86: the target is x86 (its own min/max intrinsics spell the unguarded
    min/max). splat: vector constants in LLVM 19's short form (the JIT's LLVM reads it; the
    text `emit_module` writes for other toolchains spells them out)."""
    real = _REAL[precision]
    pf = _point_function(module, e.fn, e.ssa, real) if point or grid else None
    if batch:
        if e.fast is not None and pf is None:
            pf = exact_pointer(module, e.fn, real) if indirect else _declare_point(module, e.fn, real)
        _batch_function(module, e.fn, e.ssa, real, lanes, e.fast, pf, x86, splat)
    if grid:
        _grid_function(module, e.fn, pf, len(e.ssa.outputs), real)


def check_fields(fields: list[FieldIR]) -> None:
    # entry names are C identifiers (emit.entry_names), which LLVM takes unquoted
    check_symbols([(f.name, fn, {"", "_batch", "_grid"}) for f in fields for fn, _ in entry_names(f)],
                  set(), "llvm")


def emit_module(fields: list[FieldIR], precision: str = "float32", name: str = "vdsl",
                lanes: int | None = None, guard=None) -> ir.Module:
    """Every entry's <fn>, <fn>_batch (vector, `lanes` wide: the host's by default) and <fn>_grid
    in one module."""
    check_fields(fields)
    # llvmlite writes the module name into `; ModuleID = "..."` as it is, so it is escaped here
    module = ir.Module(name=llvm_string(name))
    lanes = lanes or host_lanes(precision)
    x86 = host_x86()
    for e in entries(fields, guard):
        emit_into(module, e, precision, lanes, point=True, batch=True, grid=True, x86=x86)
    return module


def emit_llvm(fields: list[FieldIR], precision: str = "float32") -> str:
    return str(emit_module(fields, precision))
