"""Plain constructors for IR nodes, one per primitive, plus a few compound helpers.

They intern and nothing else: simplification is a separate pass (ir/simplify.py), so what a
rule builds is what it says.
"""
from __future__ import annotations

from vdsl.ir.node import Node, const, make

ZERO = const(0.0)
ONE = const(1.0)


def _n(v) -> Node:
    return v if isinstance(v, Node) else const(v)


def add(a, b): return make("add", (_n(a), _n(b)))
def sub(a, b): return make("sub", (_n(a), _n(b)))
def mul(a, b): return make("mul", (_n(a), _n(b)))
def div(a, b): return make("div", (_n(a), _n(b)))
def neg(a): return make("neg", (_n(a),))
def pow_(a, b): return make("pow", (_n(a), _n(b)))
def sqrt(a): return make("sqrt", (_n(a),))
def exp(a): return make("exp", (_n(a),))
def log(a): return make("log", (_n(a),))
def sin(a): return make("sin", (_n(a),))
def cos(a): return make("cos", (_n(a),))
def tan(a): return make("tan", (_n(a),))
def abs_(a): return make("abs", (_n(a),))
def floor(a): return make("floor", (_n(a),))
def min_(a, b): return make("min", (_n(a), _n(b)))
def max_(a, b): return make("max", (_n(a), _n(b)))
def gt(a, b): return make("gt", (_n(a), _n(b)))
def ge(a, b): return make("ge", (_n(a), _n(b)))
def select(c, a, b): return make("select", (_n(c), _n(a), _n(b)))
def gridsample(x, y, z, attr: tuple): return make("gridsample", (_n(x), _n(y), _n(z)), attr)


def gridgrad(args, attr: tuple, axis: int):
    return make("gridgrad", tuple(args), tuple(attr[:7]) + (int(axis),))


def grid_hessian_row(node, g):
    """Adjoint contributions of a gridgrad node: central differences of it over one voxel."""
    h = node.attr[6]
    out = []
    for j in range(3):
        plus = [add(a, h) if i == j else a for i, a in enumerate(node.args)]
        minus = [sub(a, h) if i == j else a for i, a in enumerate(node.args)]
        d = div(sub(make("gridgrad", tuple(plus), node.attr), make("gridgrad", tuple(minus), node.attr)), 2 * h)
        out.append(mul(g, d))
    return tuple(out)


def assume(a, lo: float, hi: float): return make("assume", (_n(a),), (float(lo), float(hi)))
def hashgrad(ix, iy, iz, seed: int, comp: int):
    return make("hashgrad", (_n(ix), _n(iy), _n(iz)), (int(seed), int(comp)))


def square(a): return mul(a, a)
def sign(a): return sub(gt(a, 0.0), gt(0.0, a))
def clamp(a, lo, hi): return min_(max_(a, lo), hi)


def sum_(terms):
    terms = list(terms)
    if not terms:
        return ZERO
    acc = terms[0]
    for t in terms[1:]:
        acc = add(acc, t)
    return acc


def powi(a, n: int):
    """a**n for a small integer n, by repeated squaring (no pow call, exact derivative)."""
    a = _n(a)
    if n == 0:
        return ONE
    if n < 0:
        return div(ONE, powi(a, -n))
    result = None
    base = a
    while n:
        if n & 1:
            result = base if result is None else mul(result, base)
        n >>= 1
        if n:
            base = mul(base, base)
    return result
