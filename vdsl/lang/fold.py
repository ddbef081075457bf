"""Constant folding: the value of an expression built from literals, params, `deg`,
arithmetic, vectors, rgb() and the math forms. Angles come out in radians.

fold(expr, lookup) -> float | tuple[float, float, float]; `lookup(name)` gives a param's value
or raises NotConstant. Raises NotConstant (with the offending node) for anything field-valued
and BadConstant for arithmetic with no finite real result (1/0, log(-1), 10^400).

Math forms fold with the primitive table's float64 NumPy semantics (its `numpy` slot), the
same that the IR's simplifier folds with: `^`, min, max and clamp through the pow, min and max
entries, and every form that is one primitive (the table's `form` slot) through its own.
"""
from __future__ import annotations

import math
from functools import reduce

import numpy as np

from vdsl.ir.primitives import PRIMITIVES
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


def _apply(node, op: str, args):
    """The table's float64 value of op(args); BadConstant where it is not a finite number."""
    v = float(PRIMITIVES[op].numpy(*(np.float64(a) for a in args)))
    if not math.isfinite(v):
        shown = ", ".join(f"{a:g}" for a in args)
        raise BadConstant(node, f"this constant has no finite real value ({op}({shown}) is {v})")
    return v


def _hand_form(node, name: str, vals: list):
    """min, max, pow, clamp (written by hand in vdsl/lang/signatures.py), by their primitives."""
    if name in ("min", "max"):
        return reduce(lambda a, b: _apply(node, name, (a, b)), vals)
    if name == "pow" and len(vals) == 2:
        return _apply(node, "pow", vals)
    if name == "clamp" and len(vals) == 3:
        f, lo, hi = vals
        return _apply(node, "min", (_apply(node, "max", (f, lo)), hi))
    raise TypeError(f"{name}() takes other arguments")


def _finite(node, v):
    if isinstance(v, tuple):
        if not all(isinstance(c, float) and math.isfinite(c) for c in v):
            raise BadConstant(node, "this constant has no finite value")
        return v
    if not isinstance(v, float) or not math.isfinite(v):
        raise BadConstant(node, "this constant has no finite value")
    return v


def _arith(node, op, a, b):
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
        return _apply(node, "pow", (_scalar(a), _scalar(b)))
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
        return _finite(e, _arith(e, e.op, _fold(e.left, lookup), _fold(e.right, lookup)))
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
        prim = PRIMITIVES.get(name)
        if prim is not None and prim.form is not None:
            vals = _bind(e, prim.form.params, lookup)
            if vals is not None:
                return _apply(e, name, vals)
        elif name in ("min", "max", "pow", "clamp") and args and all(a.name is None for a in e.args):
            return _hand_form(e, name, [_scalar(_fold(a, lookup)) for a in args])
        raise NotConstant(e, f"{name}() is not a constant")
    raise NotConstant(e, "not a constant")


def _bind(e, params, lookup):
    """The folded arguments of a call, in the order of params (positional, then by name), or
    None when they do not bind (the checker reports that)."""
    given = {}
    for i, a in enumerate(e.args):
        key = a.name if a.name is not None else (params[i] if i < len(params) else None)
        if key not in params or key in given:
            return None
        given[key] = a.value
    if len(given) != len(params):
        return None
    return [_scalar(_fold(given[p], lookup)) for p in params]


def _scalar(v):
    if isinstance(v, tuple):
        raise TypeError("a vector where a number is needed")
    return v


def _bad(e):
    raise NotConstant(e, "not a constant")
