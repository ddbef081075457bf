"""LLVM IR from the same linear SSA, through llvmlite's IR builder.

Every field entry becomes the ABI of docs/embedding.md: `void <fn>(real x, real y, real z,
real* out)` whose body is the SSA (one LLVM value per instruction), and the loops
`<fn>_batch(real* xyz, real* out, i64 n)` and `<fn>_grid(nx, ny, nz, origin, spacing, out)`
into which it is inlined. Operations are spelled by the primitive
table's `llvm` slot, which calls back into the small context object `_Ctx` for intrinsics and
libm functions.
"""
from __future__ import annotations

from llvmlite import ir

from vdsl.codegen.emit import FieldIR, check_symbols, entry_names, linearised
from vdsl.codegen.ssa import SSA
from vdsl.codegen.text import llvm_string

_REAL = {"float32": ir.FloatType(), "float64": ir.DoubleType()}


class _Ctx:
    def __init__(self, module: ir.Module, builder: ir.IRBuilder, real):
        self.module, self.b, self.real = module, builder, real

    def const(self, v: float):
        return ir.Constant(self.real, v)

    def intrinsic(self, name: str, args):
        fnty = ir.FunctionType(self.real, [self.real] * len(args))
        fn = self.module.declare_intrinsic(name, [self.real], fnty)
        return self.b.call(fn, list(args))

    def libm(self, name: str, args):
        cname = name + ("f" if self.real == ir.FloatType() else "")
        fn = self.module.globals.get(cname)
        if fn is None:
            fn = ir.Function(self.module, ir.FunctionType(self.real, [self.real] * len(args)), cname)
        return self.b.call(fn, list(args))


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
        vals[id(ins.node)] = PRIMITIVES[ins.op].llvm(cg, [operand(a) for a in ins.node.args], ins.node.attr)
    return [operand(o) for o in ssa.outputs]


def _point_function(module: ir.Module, fn: str, ssa: SSA, real) -> ir.Function:
    """void <fn>(real x, real y, real z, real* out): the SSA body, inlined into the loops."""
    ptr = real.as_pointer()
    func = ir.Function(module, ir.FunctionType(ir.VoidType(), [real, real, real, ptr]), fn)
    func.attributes.add("alwaysinline")
    b = ir.IRBuilder(func.append_basic_block("entry"))
    results = _body(_Ctx(module, b, real), ssa, list(func.args[:3]))
    for c, v in enumerate(results):
        b.store(v, b.gep(func.args[3], [ir.Constant(ir.IntType(64), c)]))
    b.ret_void()
    return func


def _loop(b: ir.IRBuilder, func, n, body):
    """for (i = 0; i < n; ++i) body(b, i)"""
    i64 = ir.IntType(64)
    pre = b.block
    loop = func.append_basic_block("loop")
    done = func.append_basic_block("done")
    b.cbranch(b.icmp_signed(">", n, ir.Constant(i64, 0)), loop, done)
    b.position_at_end(loop)
    i = b.phi(i64)
    i.add_incoming(ir.Constant(i64, 0), pre)
    body(b, i)
    nxt = b.add(i, ir.Constant(i64, 1))
    i.add_incoming(nxt, b.block)
    b.cbranch(b.icmp_signed("<", nxt, n), loop, done)
    b.position_at_end(done)


def _batch_function(module: ir.Module, fn: str, point: ir.Function, k: int, real) -> None:
    i64 = ir.IntType(64)
    ptr = real.as_pointer()
    func = ir.Function(module, ir.FunctionType(ir.VoidType(), [ptr, ptr, i64]), f"{fn}_batch")
    xyz, out, n = func.args
    xyz.add_attribute("noalias")
    out.add_attribute("noalias")
    b = ir.IRBuilder(func.append_basic_block("entry"))

    def body(b, i):
        base = b.mul(i, ir.Constant(i64, 3))
        coords = [b.load(b.gep(xyz, [b.add(base, ir.Constant(i64, c))])) for c in range(3)]
        b.call(point, coords + [b.gep(out, [b.mul(i, ir.Constant(i64, k))])])

    _loop(b, func, n, body)
    b.ret_void()


def _grid_function(module: ir.Module, fn: str, point: ir.Function, k: int, real) -> None:
    """<fn>_grid(nx, ny, nz, origin, spacing, out): points origin + (i, j, k) * spacing, i fastest."""
    i64 = ir.IntType(64)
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


def emit_module(fields: list[FieldIR], precision: str = "float32", name: str = "vdsl") -> ir.Module:
    # entry names are C identifiers (emit.entry_names), which LLVM takes unquoted; llvmlite
    # writes the module name into `; ModuleID = "..."` as it is, so it is escaped here
    check_symbols([(f.name, fn, {"", "_batch", "_grid"}) for f in fields for fn, _ in entry_names(f)],
                  set(), "llvm")
    module = ir.Module(name=llvm_string(name))
    real = _REAL[precision]
    for fn, _what, ssa in linearised(fields):
        point = _point_function(module, fn, ssa, real)
        _batch_function(module, fn, point, len(ssa.outputs), real)
        _grid_function(module, fn, point, len(ssa.outputs), real)
    return module


def emit_llvm(fields: list[FieldIR], precision: str = "float32") -> str:
    return str(emit_module(fields, precision))
