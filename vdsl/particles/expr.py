"""Attribute expressions evaluated over NumPy arrays, one value per particle.

The checker (vdsl/lang/particles.AttrChecker) has given every node its kind and bound every
call; here a scalar is an (n,) array, a vector or color an (n, 3) array, constants broadcast.
"""
from __future__ import annotations

from functools import reduce

import numpy as np

from vdsl.ir.primitives import PRIMITIVES
from vdsl.lang import ast


class Env:
    """What names mean: attributes (arrays), rand(k) (a callable), fields at points."""

    def __init__(self, n: int, attrs: dict, rand=None, field=None):
        self.n = n
        self.attrs = attrs
        self.rand = rand
        self.field = field


def evaluate(ex, e, env: Env) -> np.ndarray:
    """The value of e for every particle: (n,) or (n, 3) float64."""
    v = np.asarray(_ev(ex, e, env), dtype=np.float64)
    k = ex.kinds[id(e)]
    shape = (env.n, 3) if k in ("vector", "color") else (env.n,)
    return np.ascontiguousarray(np.broadcast_to(v, shape))


def _vec(ex, e) -> bool:
    return ex.kinds[id(e)] in ("vector", "color")


def _ev(ex, e, env):
    if isinstance(e, ast.Number):
        return np.float64(e.value)
    if isinstance(e, ast.Deg):
        return np.float64(ex.const(e))
    if isinstance(e, ast.Name):
        what = ex.resolved[id(e)]
        if what[0] == "attr":
            return env.attrs[what[1]]
        if what[0] == "param":
            return np.float64(what[1])
        raise TypeError(f"unexpected name {e.id}: {what}")
    if isinstance(e, ast.Vector):
        comps = [np.broadcast_to(_ev(ex, c, env), (env.n,)) for c in e.items]
        return np.stack(comps, axis=-1)
    if isinstance(e, ast.Unary):
        return -_ev(ex, e.operand, env)
    if isinstance(e, ast.Member):
        v = _ev(ex, e.target, env)
        return v[..., "xyzrgb".index(e.name) % 3]
    if isinstance(e, ast.Index):
        v = _ev(ex, e.target, env)
        return v[..., int(ex.const(e.index))]
    if isinstance(e, ast.Binary):
        a, b = _ev(ex, e.left, env), _ev(ex, e.right, env)
        av, bv = _vec(ex, e.left), _vec(ex, e.right)
        if av and not bv:
            b = np.asarray(b)[..., None]
        elif bv and not av:
            a = np.asarray(a)[..., None]
        if e.op == "+":
            return a + b
        if e.op == "-":
            return a - b
        if e.op == "*":
            return a * b
        if e.op == "/":
            return a / b
        if e.op == "^":
            return np.power(a, b)
        raise TypeError(f"operator {e.op}")
    if isinstance(e, ast.Call):
        bound = ex.bound[id(e)]
        f, a = bound.form, bound.args
        if f == "rand":
            return env.rand(a["stream"])
        if f == "compose":
            X = np.broadcast_to(_ev(ex, a["X"], env), (env.n, 3))
            return env.field(a["f"].id, np.ascontiguousarray(X))
        if f == "rgb":
            return np.stack([np.broadcast_to(_ev(ex, a[c], env), (env.n,)) for c in ("r", "g", "b")], -1)
        if f in ("min", "max"):
            vals = [_ev(ex, x, env) for x in a["fields"]]
            return reduce(np.minimum if f == "min" else np.maximum, vals)
        if f == "clamp":
            return np.clip(_ev(ex, a["f"], env), a["lo"], a["hi"])
        if f == "pow":
            return np.power(_ev(ex, a["f"], env), _ev(ex, a["e"], env))
        if f == "dot":
            return np.sum(_ev(ex, a["v"], env) * _ev(ex, a["w"], env), axis=-1)
        if f == "cross":
            return np.cross(np.broadcast_to(_ev(ex, a["v"], env), (env.n, 3)),
                            np.broadcast_to(_ev(ex, a["w"], env), (env.n, 3)))
        if f == "length":
            return np.sqrt(np.sum(np.square(_ev(ex, a["v"], env)), axis=-1))
        if f == "normalize":
            v = _ev(ex, a["v"], env)
            return v / np.sqrt(np.sum(np.square(v), axis=-1))[..., None]
        prim = PRIMITIVES.get(f)
        if prim is not None and prim.form is not None:
            return prim.numpy(*(_ev(ex, a[p], env) for p in prim.form.params))
        raise TypeError(f"{f}() is not a particle expression")
    raise TypeError(f"cannot evaluate {type(e).__name__}")
