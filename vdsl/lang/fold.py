"""Constant folding: the value of an expression built from literals, params, `deg`,
arithmetic, vectors, rgb() and the math forms. Angles come out in radians.

fold(expr, lookup) -> float | tuple[float, float, float]; `lookup(name)` gives a param's value
or raises NotConstant. Raises NotConstant (with the offending node) for anything field-valued
and BadConstant for arithmetic with no finite real result (1/0, log(-1), 10^400).
"""
from __future__ import annotations

import math

from vdsl.lang import ast


class NotConstant(Exception):
    def __init__(self, node, why: str):
        super().__init__(why)
        self.node = node
        self.why = why


class BadConstant(Exception):
    def __init__(self, node, why: str):
        super().__init__(why)
        self.node = node
        self.why = why


def _clamp(f, lo, hi):
    return min(max(f, lo), hi)


_MATH1 = {"exp": math.exp, "log": math.log, "sqrt": math.sqrt, "sin": math.sin,
          "cos": math.cos, "tan": math.tan, "abs": abs}
_MATHN = {"min": min, "max": max, "pow": math.pow, "clamp": _clamp}


def _finite(node, v):
    if isinstance(v, tuple):
        if not all(isinstance(c, float) and math.isfinite(c) for c in v):
            raise BadConstant(node, "this constant has no finite value")
        return v
    if not isinstance(v, float) or not math.isfinite(v):
        raise BadConstant(node, "this constant has no finite value")
    return v


def _arith(op, a, b):
    ta, tb = isinstance(a, tuple), isinstance(b, tuple)
    if op == "+":
        return tuple(x + y for x, y in zip(a, b)) if ta and tb else a + b
    if op == "-":
        return tuple(x - y for x, y in zip(a, b)) if ta and tb else a - b
    if op == "*":
        if ta and tb:
            return tuple(x * y for x, y in zip(a, b))
        if ta:
            return tuple(x * b for x in a)
        if tb:
            return tuple(a * y for y in b)
        return a * b
    if op == "/":
        return tuple(x / b for x in a) if ta else a / b
    if op == "^":
        r = math.pow(a, b)
        return r
    raise TypeError(op)


def fold(e, lookup):
    try:
        return _finite(e, _fold(e, lookup))
    except (ZeroDivisionError, OverflowError, ValueError, TypeError, IndexError) as exc:
        raise BadConstant(e, f"this constant has no finite real value ({exc})") from None


def _fold(e, lookup):
    if isinstance(e, ast.Number):
        return float(e.value)
    if isinstance(e, ast.Name):
        return lookup(e)
    if isinstance(e, ast.Deg):
        v = _fold(e.operand, lookup)
        if isinstance(v, tuple):
            raise TypeError("deg of a vector")
        return math.radians(v)
    if isinstance(e, ast.Unary):
        v = _fold(e.operand, lookup)
        return tuple(-c for c in v) if isinstance(v, tuple) else -v
    if isinstance(e, ast.Binary):
        if e.op == "@":
            raise NotConstant(e, "matrix products are not folded")
        return _finite(e, _arith(e.op, _fold(e.left, lookup), _fold(e.right, lookup)))
    if isinstance(e, ast.Vector):
        return tuple(_scalar(_fold(c, lookup)) for c in e.items)
    if isinstance(e, ast.Member):
        v = _fold(e.target, lookup)
        return v["xyzrgb".index(e.name) % 3] if isinstance(v, tuple) and e.name in "xyzrgb" \
            and len(e.name) == 1 else _bad(e)
    if isinstance(e, ast.Index):
        v, i = _fold(e.target, lookup), _fold(e.index, lookup)
        return v[int(i)]
    if isinstance(e, ast.Call):
        name = e.callee.id
        args = [a.value for a in e.args]
        if name == "rgb" and len(args) == 3 and all(a.name is None for a in e.args):
            return tuple(_scalar(_fold(a, lookup)) for a in args)
        if all(a.name is None for a in e.args):
            if name in _MATH1 and len(args) == 1:
                return _finite(e, float(_MATH1[name](_scalar(_fold(args[0], lookup)))))
            if name in _MATHN and args:
                vals = [_scalar(_fold(a, lookup)) for a in args]
                return _finite(e, float(_MATHN[name](*vals)))
        raise NotConstant(e, f"{name}() is not a constant")
    raise NotConstant(e, "not a constant")


def _scalar(v):
    if isinstance(v, tuple):
        raise TypeError("a vector where a number is needed")
    return v


def _bad(e):
    raise NotConstant(e, "not a constant")
