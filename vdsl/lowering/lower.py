"""Lowering: checked AST -> FieldValues of IR nodes (the checker has already said it is sound).

Every expression node lowers once (memo by node identity); declarations lower once by name.
The AST is shallow (the parser caps nesting), so lowering may recurse on it; the DAG it builds
is never walked recursively.
"""
from __future__ import annotations

import numpy as np

from vdsl.lang import ast
from vdsl.ir import build as B
from vdsl.ir.fieldvalue import (NCOMP, POSITION, FieldValue, mat_mat, mat_vec, scalar, vec_mat)
from vdsl.lowering.library import BUILDERS


class Lowerer:
    def __init__(self, checked, stamper=None):
        self.c = checked
        self.memo: dict[int, FieldValue] = {}
        self.decls: dict[str, FieldValue] = {}
        self.stamper = stamper  # builds gridded fields (vdsl/scene/stamping.py); None: stamp is an error
        self.particle_table = None  # name -> attribute table, set by the program (stamp(particles=))
        self.meepzoider = None  # solves meepzoid() (vdsl/scene/meepzoids.py), set by the program

    # -- entry points ---------------------------------------------------------------------
    def field(self, name: str) -> FieldValue:
        v = self.decls.get(name)
        if v is None:
            decl = self.c.decls[name]
            v = self.value(decl.value)
            want = self.c.kinds[name]
            if v.kind != want:  # e.g. an sdf declared scalar, or a dilated sdf declared sdf
                v = v.as_kind(want)
            self.decls[name] = v
        return v

    def value(self, e) -> FieldValue:
        v = self.memo.get(id(e))
        if v is None:
            v = self._lower(e)
            self.memo[id(e)] = v
        return v

    def scalar(self, e):
        v = self.value(e)
        assert len(v.comps) == 1, v.kind
        return v.s

    def comps(self, e):
        return self.value(e).comps

    def power(self, base, e):
        """f ^ e: repeated multiplication for small integer constants, pow otherwise."""
        ev = self.value(e) if not isinstance(e, (int, float)) else scalar(float(e))
        p = ev.s
        if p.op == "const" and float(p.attr).is_integer() and abs(p.attr) <= 16:
            return B.powi(base, int(p.attr))
        return B.pow_(base, p)

    def stamp(self, args) -> FieldValue:
        if self.stamper is None:
            raise RuntimeError("stamp() needs the grid runtime")
        return self.stamper(self, args)

    def meepzoid(self, args) -> FieldValue:
        if self.meepzoider is None:
            raise RuntimeError("meepzoid() needs the grid runtime")
        return self.meepzoider(self, args)

    # -- the cases ---------------------------------------------------------------------
    def _lower(self, e) -> FieldValue:
        if isinstance(e, ast.Number):
            return scalar(float(e.value))
        if isinstance(e, ast.Deg):
            return scalar(float(self.c.const(e)))
        if isinstance(e, ast.Name):
            return self._name(e)
        if isinstance(e, ast.Vector):
            return FieldValue("vector", tuple(self.scalar(i) for i in e.items))
        if isinstance(e, ast.Unary):
            v = self.value(e.operand)
            return FieldValue(self.c.kind(e), tuple(B.neg(c) for c in v.comps))
        if isinstance(e, ast.Binary):
            return self._binary(e)
        if isinstance(e, ast.Member):
            v = self.value(e.target)
            return scalar(v.comps["xyzrgb".index(e.name) % 3])
        if isinstance(e, ast.Index):
            v = self.value(e.target)
            return scalar(v.comps[int(self.c.const(e.index))])
        if isinstance(e, ast.Call):
            return self._call(e)
        raise TypeError(f"cannot lower {type(e).__name__}")

    def _name(self, e):
        what = self.c.resolve(e)
        tag = what[0]
        if tag == "decl":
            return self.field(what[1])
        if tag == "param":
            return scalar(float(what[1]))
        if tag == "x":
            return POSITION
        if tag == "identity":
            return FieldValue("matrix", tuple(B._n(float(v)) for v in np.eye(3).reshape(-1)))
        raise TypeError(f"unexpected name {e.id}: {what}")

    def _binary(self, e):
        kind = self.c.kind(e)
        if kind == "sdf?":
            kind = "scalar"
        a, b = self.value(e.left), self.value(e.right)
        op = e.op
        if op in "+-":
            f = B.add if op == "+" else B.sub
            return FieldValue(kind, tuple(f(x, y) for x, y in zip(a.comps, b.comps)))
        if op == "*":
            if len(a.comps) == 1:
                return FieldValue(kind, tuple(B.mul(a.s, y) for y in b.comps))
            if len(b.comps) == 1:
                return FieldValue(kind, tuple(B.mul(x, b.s) for x in a.comps))
            return FieldValue(kind, tuple(B.mul(x, y) for x, y in zip(a.comps, b.comps)))  # colour*colour
        if op == "/":
            return FieldValue(kind, tuple(B.div(x, b.s) for x in a.comps))
        if op == "^":
            return FieldValue(kind, (self.power(a.s, e.right),))
        if op == "@":
            if a.kind == "matrix" and b.kind == "vector":
                return FieldValue("vector", mat_vec(a.comps, b.comps))
            if a.kind == "vector" and b.kind == "matrix":
                return FieldValue("vector", vec_mat(a.comps, b.comps))
            return FieldValue("matrix", mat_mat(a.comps, b.comps))
        raise TypeError(f"operator {op}")

    def _call(self, e):
        bound = self.c.bound(e)
        if bound.form == "compose":
            f = self.value(bound.args["f"])
            X = self.value(bound.args["X"])
            return f.compose(X.comps)
        v = BUILDERS[bound.form](self, bound.args)
        want = self.c.kind(e)
        if want in NCOMP and v.kind != want and NCOMP[want] == len(v.comps):
            v = v.as_kind(want)
        return v
