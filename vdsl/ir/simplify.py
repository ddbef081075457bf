"""Simplification: a rule table over the generic rewriter.

Rules: constant folding (float64, through the primitive table's NumPy semantics); identities
x+0, x-0, x*1, x/1, --x, |-x|, ||x||, pow(x, 1|2); normal forms for negation and subtraction (x+(-y) -> x-y,
-(a-b) -> b-a, constants first in commutative operations); select and min/max with equal or
constant arguments.

The NaN/Inf policy: x*0 -> 0 and x-x -> 0 apply only when x is provably finite (built from
finite constants, variables and TOTAL_OPS), so simplification never removes a NaN or an Inf the
program would compute. Dead nodes disappear by construction: only what roots reach is emitted.
"""
from __future__ import annotations

import math

import numpy as np

from vdsl.ir import build as B
from vdsl.ir.node import Node, const
from vdsl.ir.primitives import PRIMITIVES, TOTAL_OPS
from vdsl.ir.rewrite import Rewriter, rewrite

_finite_memo: dict[int, tuple[Node, bool]] = {}


def is_finite(node: Node) -> bool:
    """True when node cannot evaluate to NaN or Inf for finite inputs (iterative)."""
    stack = [node]
    while stack:
        n = stack[-1]
        if id(n) in _finite_memo and _finite_memo[id(n)][0] is n:
            stack.pop()
            continue
        if n.op == "const":
            _finite_memo[id(n)] = (n, math.isfinite(n.attr))
            stack.pop()
            continue
        if n.op not in TOTAL_OPS:
            _finite_memo[id(n)] = (n, False)
            stack.pop()
            continue
        pending = [a for a in n.args if not (id(a) in _finite_memo and _finite_memo[id(a)][0] is a)]
        if pending:
            stack.extend(pending)
            continue
        _finite_memo[id(n)] = (n, all(_finite_memo[id(a)][1] for a in n.args))
        stack.pop()
    return _finite_memo[id(node)][1]


def _c(node: Node, v: float) -> bool:
    return node.op == "const" and node.attr == v


def fold(n: Node):
    if n.args and all(a.op == "const" for a in n.args):
        args = [np.array([a.attr]) for a in n.args]
        v = PRIMITIVES[n.op].numpy(*args, attr=n.attr)[0]
        return const(float(v))
    return None


def _add(n):
    a, b = n.args
    if _c(b, 0.0) and not (a.op == "const"):
        return a
    if _c(a, 0.0):
        return b
    if b.op == "neg":
        return B.sub(a, b.args[0])
    if a.op == "neg":
        return B.sub(b, a.args[0])
    if b.op == "const" and a.op != "const":
        return B.add(b, a)
    if a is b:
        return B.mul(2.0, a)  # exact in binary floating point
    return None


def _sub(n):
    a, b = n.args
    if _c(b, 0.0):
        return a
    if _c(a, 0.0):
        return B.neg(b)
    if b.op == "neg":
        return B.add(a, b.args[0])
    if a is b and is_finite(a):
        return B.ZERO
    return None


def _mul(n):
    a, b = n.args
    if b.op == "const" and a.op != "const":
        return B.mul(b, a)
    if _c(a, 1.0):
        return b
    if _c(a, -1.0):
        return B.neg(b)
    if _c(a, 0.0) and is_finite(b):
        return B.ZERO
    if a.op == "neg" and b.op == "neg":
        return B.mul(a.args[0], b.args[0])
    if a.op == "neg":
        return B.neg(B.mul(a.args[0], b))
    if b.op == "neg":
        return B.neg(B.mul(a, b.args[0]))
    return None


def _div(n):
    a, b = n.args
    if _c(b, 1.0):
        return a
    if _c(b, -1.0):
        return B.neg(a)
    if b.op == "const" and b.attr != 0.0 and math.isfinite(b.attr):
        m, e = math.frexp(b.attr)
        if abs(m) == 0.5:  # a power of two: multiplying by its reciprocal is exact
            return B.mul(const(1.0 / b.attr), a)
    if _c(a, 0.0) and b.op == "const" and b.attr != 0.0 and not math.isnan(b.attr):
        return B.ZERO
    return None


def _neg(n):
    (a,) = n.args
    if a.op == "neg":
        return a.args[0]
    if a.op == "sub":
        return B.sub(a.args[1], a.args[0])
    return None


def _abs(n):
    (a,) = n.args
    if a.op in ("neg", "abs"):      # |-a| = |a|, ||a|| = |a|: exact, NaN stays NaN
        return B.abs_(a.args[0]) if a.op == "neg" else a
    return None


def _pow(n):
    a, b = n.args
    if _c(b, 1.0):
        return a
    if _c(b, 2.0):
        return B.mul(a, a)
    if _c(b, 0.5):
        return B.sqrt(a)
    return None


def _select(n):
    c, a, b = n.args
    if c.op == "const":
        return a if (c.attr != 0.0) else b
    if a is b:
        return a
    if _c(a, 1.0) and _c(b, 0.0) and c.op in ("gt", "ge"):
        return c
    return None


def _minmax(n):
    a, b = n.args
    if a is b:
        return a
    return None


RULES = {op: [fold] for op in PRIMITIVES if op not in ("const", "var")}
for _op, _rule in [("add", _add), ("sub", _sub), ("mul", _mul), ("div", _div), ("neg", _neg),
                   ("pow", _pow), ("select", _select), ("min", _minmax), ("max", _minmax),
                   ("abs", _abs)]:
    RULES[_op] = RULES[_op] + [_rule]


def simplify(roots, rewriter: Rewriter | None = None) -> list[Node]:
    return rewrite(roots, RULES, rewriter=rewriter)


def simplifier() -> Rewriter:
    """A rewriter whose memo can be reused across several simplify calls (field, gradient...)."""
    return Rewriter(RULES)
