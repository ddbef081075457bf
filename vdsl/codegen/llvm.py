"""LLVM IR from the same linear SSA, through llvmlite's IR builder.

Every field entry becomes `void <fn>_batch(real* xyz, real* out, i64 n)`: a loop over points
whose body is the SSA, one LLVM value per instruction. Operations are spelled by the primitive
table's `llvm` slot, which calls back into the small context object `_Ctx` for intrinsics and
libm functions.
"""
from __future__ import annotations

from llvmlite import ir

from .emit import FieldIR, linearised
from .ssa import SSA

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
    from ..ir.primitives import PRIMITIVES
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


def _batch_function(module: ir.Module, fn: str, ssa: SSA, real) -> None:
    i64 = ir.IntType(64)
    ptr = real.as_pointer()
    func = ir.Function(module, ir.FunctionType(ir.VoidType(), [ptr, ptr, i64]), f"{fn}_batch")
    xyz, out, n = func.args
    xyz.add_attribute("noalias")
    out.add_attribute("noalias")
    entry = func.append_basic_block("entry")
    loop = func.append_basic_block("loop")
    done = func.append_basic_block("done")
    b = ir.IRBuilder(entry)
    b.cbranch(b.icmp_signed(">", n, ir.Constant(i64, 0)), loop, done)
    b.position_at_end(loop)
    i = b.phi(i64, "i")
    i.add_incoming(ir.Constant(i64, 0), entry)
    base = b.mul(i, ir.Constant(i64, 3))
    coords = [b.load(b.gep(xyz, [b.add(base, ir.Constant(i64, c))])) for c in range(3)]
    cg = _Ctx(module, b, real)
    results = _body(cg, ssa, coords)
    k = len(results)
    obase = b.mul(i, ir.Constant(i64, k))
    for c, v in enumerate(results):
        b.store(v, b.gep(out, [b.add(obase, ir.Constant(i64, c))]))
    nxt = b.add(i, ir.Constant(i64, 1))
    i.add_incoming(nxt, b.block)
    b.cbranch(b.icmp_signed("<", nxt, n), loop, done)
    b.position_at_end(done)
    b.ret_void()


def emit_module(fields: list[FieldIR], precision: str = "float32", name: str = "vdsl") -> ir.Module:
    module = ir.Module(name=name)
    real = _REAL[precision]
    for fn, _what, ssa in linearised(fields):
        _batch_function(module, fn, ssa, real)
    return module


def emit_llvm(fields: list[FieldIR], precision: str = "float32") -> str:
    return str(emit_module(fields, precision))
