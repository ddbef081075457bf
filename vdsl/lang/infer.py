"""Kinds of expressions, binding of form arguments, and typed parameter values.

One ExprChecker serves a whole script. It records, keyed by node identity, each expression's
kind, each built-in call's Bound arguments, each Name's resolution, folded constants, and why
an expression that might have been an sdf is only a scalar (quoted by declaration errors).
Errors are raised (VolError subclasses); the caller collects one per declaration or setting.
"""
from __future__ import annotations

import difflib
import math
from dataclasses import dataclass

from vdsl.core.errors import Span, VolError, VolKindError, VolNameError, VolValueError
from vdsl.lang import ast
from vdsl.lang import kinds as K
from vdsl.model import values as V
from vdsl.lang.fold import BadConstant, NotConstant, fold
from vdsl.lang.signatures import (CONTEXT, CONTEXT_TYPES, FORMS, OPTIONAL, REQUIRED, FieldDefault,
                                  Form, P, is_field_type)

PREDECLARED = {"x": "vector", "identity": "matrix"}
RESERVED = set(FORMS) | set(PREDECLARED) | {"true", "false"}

# Where a contextual value may be written (for "hg() is only valid in ..." messages).
CONTEXT_PLACES = {
    "grid": "stamp(grid = ...)", "aabb": "stamp(bounds = ...) or volume { bounds = ... }",
    "blend": "stamp(blend = ...)", "phase": "render { phase = ... }",
    "transmittance": "render { transmittance = ... }", "shadow": "light { shadow = ... }", "falloff": "light { falloff = ... }", "solver": "meepzoid(solver = ...)",
    "precision": "render { precision = ... }", "bool": "a true/false setting such as jitter",
}
_CONST_WORDS = {"number": "number", "int": "integer", "vector3": "vector (a, b, c)",
                "color3": "color rgb(r, g, b)", "number|vector3": "number or vector (a, b, c)"}
_CONST_KINDS = {"number": ("scalar",), "int": ("scalar",), "vector3": ("vector",),
                "color3": ("color",), "number|vector3": ("scalar", "vector")}
_NORMALISED = {"axis", "normal"}
_CSG_BOUND = ("max/min of distances is only a bound on the distance, not the exact distance, "
              "away from the surface")


@dataclass(frozen=True)
class Bound:
    """A built-in call with every parameter present (see vdsl.lang.check for conventions)."""
    form: str
    args: dict


def suggest(name: str, candidates) -> str:
    close = difflib.get_close_matches(name, sorted(set(candidates)), n=1, cutoff=0.6)
    return f" (did you mean '{close[0]}'?)" if close else ""


def _a(kind: str) -> str:
    return f"an {kind}" if kind[0] in "aeiou" else f"a {kind}"


def _show(v) -> str:
    if isinstance(v, tuple):
        return "(" + ", ".join(f"{c:g}" for c in v) + ")"
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def context_type_of(name: str) -> str | None:
    for t, forms in CONTEXT.items():
        if name in forms:
            return t
    return None


class ExprChecker:
    def __init__(self, decl_kinds: dict[str, str], params: dict[str, float]):
        self.decl_kinds = decl_kinds
        self.params = params          # filled in as params are folded
        self.kinds: dict[int, str] = {}
        self.bound: dict[int, Bound] = {}
        self.resolved: dict[int, tuple] = {}
        self.consts: dict[int, object] = {}
        self.demoted: dict[int, tuple[str, Span]] = {}
        self.keep: list = []          # synthesised nodes, kept alive for the id() keys
        self.particle_names: set[str] = set()   # `particles` declarations: not fields

    # ---- constants -------------------------------------------------------------------------
    def _lookup(self, node: ast.Name):
        n = node.id
        if n in self.params:
            return self.params[n]
        if n in self.decl_kinds:
            raise NotConstant(node, f"'{n}' is {_a(self.decl_kinds[n])} field, not a constant")
        if n == "x":
            raise NotConstant(node, "'x' is the position field, not a constant")
        if n in PREDECLARED:
            raise NotConstant(node, f"'{n}' is a field, not a constant")
        raise NotConstant(node, f"'{n}' is not a constant")

    def const(self, e):
        key = id(e)
        if key not in self.consts:
            self.consts[key] = fold(e, self._lookup)
        return self.consts[key]

    def is_const(self, e) -> bool:
        try:
            self.const(e)
            return True
        except (NotConstant, BadConstant):
            return False

    # ---- kinds -----------------------------------------------------------------------------
    def infer(self, e) -> str:
        key = id(e)
        if key in self.kinds:
            return self.kinds[key]
        method = getattr(self, "_" + type(e).__name__.lower())
        k = method(e)
        self.kinds[key] = k
        return k

    def _demote(self, node, reason: str, span: Span | None = None) -> str:
        self.demoted.setdefault(id(node), (reason, span or node.span))
        return "scalar"

    def _inherit(self, node, source) -> None:
        if id(source) in self.demoted:
            self.demoted.setdefault(id(node), self.demoted[id(source)])

    def _number(self, e: ast.Number) -> str:
        if not math.isfinite(e.value):
            raise VolValueError(f"the number {e.text} is too large", e.span)
        return "scalar"

    def _string(self, e: ast.String) -> str:
        raise VolKindError('text in quotes is only valid as a file name: read("guides.ply")', e.span)

    def _particles(self, n: str, span: Span) -> None:
        if n in self.particle_names and n not in self.decl_kinds:
            raise VolKindError(f"'{n}' is a particles set, not a field (its points are used by "
                               "children(...) and prog.particles)", span)

    def _name(self, e: ast.Name) -> str:
        n = e.id
        self._particles(n, e.span)
        if n in self.decl_kinds:
            self.resolved[id(e)] = ("decl", n)
            return self.decl_kinds[n]
        if n in self.params:
            self.resolved[id(e)] = ("param", self.params[n])
            return "scalar"
        if n in PREDECLARED:
            self.resolved[id(e)] = (n,)
            return PREDECLARED[n]
        if n in ("true", "false"):
            raise VolKindError(f"'{n}' is a bool, not a field", e.span)
        if n in FORMS:
            form = FORMS[n]
            hint = f"{n}()" if not form.params else f"{n}(...)"
            raise VolNameError(f"'{n}' is a built-in form; call it: {hint}", e.span)
        ctx = context_type_of(n)
        if ctx is not None:
            raise VolNameError(f"'{n}' is {_a(ctx)} value, valid only in {CONTEXT_PLACES[ctx]}",
                               e.span)
        names = list(self.decl_kinds) + list(self.params) + list(PREDECLARED)
        raise VolNameError(f"unknown name '{n}'{suggest(n, names)}", e.span)

    def _deg(self, e: ast.Deg) -> str:
        k = self.infer(e.operand)
        if not K.accepts("scalar", k):
            raise VolKindError(f"'deg' converts a scalar angle, not {_a(k)}", e.span)
        return "scalar"

    def _vector(self, e: ast.Vector) -> str:
        if len(e.items) != 3:
            raise VolKindError(f"a vector has 3 components; this one has {len(e.items)}", e.span)
        for c in e.items:
            k = self.infer(c)
            if not K.accepts("scalar", k):
                raise VolKindError(f"a vector's components must be scalar fields; this one is "
                                   f"{_a(k)}", c.span)
        return "vector"

    def _unary(self, e: ast.Unary) -> str:
        k = self.infer(e.operand)
        res = K.unary("neg", k)
        if res is None:  # pragma: no cover - every kind negates
            raise VolKindError(K.kind_error_message("neg", k, None), e.span)
        self._inherit(e, e.operand)
        return res

    def _binary(self, e: ast.Binary) -> str:
        lk, rk = self.infer(e.left), self.infer(e.right)
        res = K.RULES.get((e.op, lk, rk))
        if res is None:
            raise VolKindError(K.kind_error_message(e.op, lk, rk), e.span)
        if res == K.SDF_IF_CONST:
            res = K.binary(e.op, lk, rk, right_const=self.is_const(e.right),
                           left_const=self.is_const(e.left))
            if res == "sdf":
                self._inherit(e, e.left if lk == "sdf" else e.right)
            else:
                self._demote(e, f"'{e.op}' of an sdf and a non-constant scalar is not a distance "
                                "(only adding a constant keeps distances, eq. 10.5)")
        elif res == "scalar" and "sdf" in (lk, rk):
            what = "two sdfs" if lk == rk else "an sdf"
            self._demote(e, f"'{e.op}' of {what} is not a distance")
        return res

    def _member(self, e: ast.Member) -> str:
        k = self.infer(e.target)
        comps = {"vector": "xyz", "color": "rgb"}.get(k)
        if comps is None:
            raise VolKindError(f"'.{e.name}' takes a component of a vector (.x .y .z) or a color "
                               f"(.r .g .b), not of {_a(k)}", e.name_span)
        if len(e.name) != 1 or e.name not in comps:
            raise VolNameError(f"{_a(k)} has no component '.{e.name}'; use "
                               + " ".join("." + c for c in comps), e.name_span)
        return "scalar"

    def _index(self, e: ast.Index) -> str:
        k = self.infer(e.target)
        if k not in ("vector", "color", "matrix"):
            raise VolKindError(f"only vectors, colors and matrices can be indexed, not {_a(k)}",
                               e.span)
        ik = self.infer(e.index)
        i = self._const_value(P("index", "int"), e.index, "an index", ik)
        if i not in (0, 1, 2):
            raise VolValueError(f"index {i} is out of range: use 0, 1 or 2", e.index.span)
        return "vector" if k == "matrix" else "scalar"

    def _call(self, e: ast.Call) -> str:
        n = e.callee.id
        self._particles(n, e.callee.span)
        if n in self.decl_kinds:
            return self._compose(e)
        if n in self.params:
            raise VolKindError(f"'{n}' is a param (a constant), not a field: it cannot be applied",
                               e.callee.span)
        if n in FORMS:
            return self._form(FORMS[n], e)
        ctx = context_type_of(n)
        if ctx is not None:
            raise VolNameError(f"{n}() is {_a(ctx)} value, valid only in {CONTEXT_PLACES[ctx]}",
                               e.callee.span)
        if n in PREDECLARED:
            raise VolKindError(f"'{n}' is a field but not a declared one; compose a declared "
                               f"field instead (f(X), eq. 1.11)", e.callee.span)
        names = list(FORMS) + list(self.decl_kinds)
        raise VolNameError(f"unknown function '{n}'{suggest(n, names)}", e.callee.span)

    def _compose(self, e: ast.Call) -> str:
        n = e.callee.id
        if len(e.args) != 1 or e.args[0].name is not None:
            raise VolKindError(f"composition {n}(X) takes one vector field X (eq. 1.11), "
                               f"given {len(e.args)} argument(s)", e.span)
        X = e.args[0].value
        k = self.infer(X)
        if k != "vector":
            raise VolKindError(f"composition {n}(X) needs a vector field X (eq. 1.11), "
                               f"got {_a(k)}", X.span)
        self.resolved[id(e.callee)] = ("decl", n)
        self.kinds[id(e.callee)] = self.decl_kinds[n]
        self.bound[id(e)] = Bound("compose", {"f": e.callee, "X": X})
        fk = self.decl_kinds[n]
        if fk == "sdf":
            return self._demote(e, f"composing the sdf '{n}' with a map keeps distances only "
                                   "for rigid maps")
        return fk

    # ---- forms -----------------------------------------------------------------------------
    def bind(self, form: Form, call: ast.Call, what: str | None = None) -> dict:
        """Arguments by parameter name (a variadic parameter gets a tuple); missing omitted."""
        what = what or f"{form.name}()"
        params = form.params
        out: dict = {}
        var: list = []
        variadic = next((p for p in params if p.variadic), None)
        i = 0
        named_seen = False
        for a in call.args:
            if a.name is not None:
                named_seen = True
                continue
            if named_seen:
                raise VolError(f"{what}: a positional argument cannot follow a named one",
                               a.span)
            if i < len(params) and params[i].variadic:
                var.append(a.value)
                continue
            if i >= len(params):
                n_pos = sum(1 for p in params if not p.variadic)
                takes = "no arguments" if not params else \
                    f"at most {n_pos} positional argument{'s' if n_pos != 1 else ''}"
                raise VolError(f"{what} takes {takes}", a.span)
            out[params[i].name] = a.value
            i += 1
        for a in call.args:
            if a.name is None:
                continue
            p = form.param(a.name)
            if p is None or p.variadic:
                names = [q.name for q in params if not q.variadic]
                raise VolNameError(f"{what} has no argument '{a.name}'"
                                   f"{suggest(a.name, names)}", a.name_span or a.span)
            if p.name in out:
                raise VolError(f"{what}: argument '{p.name}' is given twice", a.span)
            out[p.name] = a.value
        if variadic is not None:
            if len(var) < variadic.variadic:
                raise VolError(f"{what} needs at least {variadic.variadic} fields, got {len(var)}",
                               call.span)
            out[variadic.name] = tuple(var)
        for p in params:
            if p.default is REQUIRED and not p.variadic and p.name not in out:
                raise VolError(f"{what} needs argument '{p.name}'", call.span)
        return out

    def _form(self, form: Form, call: ast.Call) -> str:
        given = self.bind(form, call)
        args = {}
        for p in form.params:
            where = f"{form.name}() argument '{p.name}'"
            if p.name not in given:
                args[p.name] = self.default(p)
            elif p.variadic:
                args[p.name] = tuple(self.value(p, x, where, form) for x in given[p.name])
            else:
                args[p.name] = self.value(p, given[p.name], where, form)
        for ok, msg in form.checks:
            if not ok(args):
                raise VolValueError(f"{form.name}(): {msg}", call.span)
        kind = self._result(form, call, args)
        self.bound[id(call)] = Bound(form.name, args)
        return kind

    def default(self, p: P):
        if p.default is OPTIONAL:
            return None
        if isinstance(p.default, FieldDefault):
            from vdsl.lang.parse import parse_expr
            node = parse_expr(p.default.text)
            self.keep.append(node)
            self.infer(node)
            return node
        return p.default

    def _result(self, form: Form, call: ast.Call, args: dict) -> str:
        r = form.result
        fields = [v for p in form.params if is_field_type(p.type)
                  for v in (args[p.name] if p.variadic else (args[p.name],)) if v is not None]
        if r in K.FIELD_KINDS:
            if r == "scalar" and any(self.kinds[id(f)] == "sdf" for f in fields):
                why = (f"{form.name}() of sdfs is not a distance: {_CSG_BOUND}"
                       if form.group == "CSG" else f"{form.name}() of an sdf is not a distance")
                self._demote(call, why)
            return r
        if r == "vdb":    # the kind is the file's: its header is read now
            from vdsl.formats.vdb import VdbFileError, form_kind
            try:
                return form_kind(args, getattr(self, "base_dir", None))
            except VdbFileError as e:
                raise VolValueError(f"vdb(): {e.message}", call.span) from None
        f = args.get("f", args.get("noise"))
        fk = self.kinds[id(f)]
        if r == "grad":
            return "matrix" if fk == "vector" else "vector"
        if r == "transform":
            if fk != "sdf":
                self._inherit(call, f)
                return fk
            t = args.get("t")
            if form.name == "scale" and isinstance(t, tuple) and len(set(t)) > 1:
                return self._demote(call, f"scale() by the per-axis factor {_show(t)} is not "
                                          "uniform, so it does not keep distances (table 1.1 "
                                          "keeps an sdf only under a single factor t)")
            self._inherit(call, f)
            return "sdf"
        if fk == "sdf":  # 'same', 'stamp'
            why = ("stamp() gives interpolated samples, not exact distances"
                   if r == "stamp" else f"{form.name}() of an sdf is not a distance")
            return self._demote(call, why)
        return fk

    # ---- typed values ----------------------------------------------------------------------
    def value(self, p: P, e, where: str, form: Form | None = None):
        """The value of `e` for parameter/setting p: an Expr for field types, else python."""
        t = p.type
        if t in CONTEXT_TYPES:
            return self._context(t, e, where)
        if t == "particles":
            if not isinstance(e, ast.Name) or e.id not in self.particle_names:
                raise VolKindError(f"{where} must name a particles declaration"
                                   + (suggest(e.id, self.particle_names) if isinstance(e, ast.Name) else ""),
                                   e.span)
            return e.id
        if t == "attribute":
            # a particle attribute (its name; the stamper checks it against the loaded set) or a
            # constant number
            if isinstance(e, ast.Name) and e.id not in self.params and e.id not in self.decl_kinds:
                return e
            return float(self._const_value(P(p.name, "number"), e, where, self.infer(e)))
        if t == "text":   # a quoted string (vdb("smoke.vdb", grid = "density"))
            if not isinstance(e, ast.String):
                raise VolKindError(f'{where} must be text in quotes, e.g. "smoke.vdb"', e.span)
            return e.value
        k = self.infer(e)
        if is_field_type(t):
            if not K.accepts(t, k):
                raise VolKindError(self._mismatch(p, k, e, where, form), e.span)
            return e
        return self._const_value(p, e, where, k)

    def _mismatch(self, p: P, k: str, e, where: str, form: Form | None) -> str:
        name = form.name if form is not None else None
        if name == "grad":
            return (f"grad() of {_a(k)} field is not defined: gradients of color and matrix "
                    "fields are never needed (seed 1.2)")
        if p.type == "sdf" and k == "scalar":
            why = self.demoted.get(id(e))
            because = f" ({why[0]})" if why else ""
            if name == "cpt":
                return (f"cpt() needs an sdf, but its argument is a scalar{because}; use "
                        "npt(f) or inpt(f) for an implicit function, or cpt(redistance(f))")
            return (f"{where} must be an sdf, but it is a scalar{because}; a scalar is never "
                    "accepted as an sdf: use redistance(f) or as_sdf(f)")
        want = " or ".join(p.type.split("|")).replace("any", "a field")
        hint = ""
        if p.type == "color" and k in ("scalar", "sdf"):
            hint = "; make a color with rgb(r, g, b)"
        return f"{where} must be {want if want.startswith('a ') else _a(want)}, got {_a(k)}{hint}"

    def _const_value(self, p: P, e, where: str, k: str):
        t = p.type
        wanted = _CONST_KINDS[t]
        if not any(K.accepts(w, k) for w in wanted):
            raise VolKindError(f"{where} must be a constant {_CONST_WORDS[t]}, got {_a(k)}", e.span)
        try:
            v = self.const(e)
        except NotConstant as nc:
            raise VolKindError(f"{where} must be a constant {_CONST_WORDS[t]}, but {nc.why}",
                               nc.node.span) from None
        except BadConstant as bc:
            raise VolValueError(f"{where}: {bc.why}", bc.node.span) from None
        if t == "int":
            if v != int(v):
                raise VolValueError(f"{where} must be an integer, got {_show(v)}", e.span)
            v = int(v)
        if p.range is not None and not p.range.ok(v):
            hint = ""
            if p.range.unit == "deg" and p.range.hi is not None and v > p.range.hi:
                hint = f" (an angle without 'deg' is in radians: {_show(v)} rad = {math.degrees(v):g} deg)"
            raise VolValueError(f"{where} must be {p.range.describe()}, got {_show(v)}{hint}",
                                e.span)
        if p.name in _NORMALISED and isinstance(v, tuple):
            n = math.sqrt(sum(c * c for c in v))
            v = tuple(c / n for c in v)
        return v

    def _context(self, t: str, e, where: str):
        forms = CONTEXT[t]
        words = " | ".join(f.name if not f.params else f"{f.name}(...)" for f in forms.values())
        if isinstance(e, ast.Name):
            name, call = e.id, None
        elif isinstance(e, ast.Call):
            name, call = e.callee.id, e
        else:
            raise VolKindError(f"{where} must be {words}", e.span)
        f = forms.get(name)
        if f is None:
            raise VolNameError(f"{where} must be {words}; got '{name}'{suggest(name, forms)}",
                               e.span if call is None else e.callee.span)
        given = self.bind(f, call, f"{name}()") if call is not None else {}
        if call is None and any(p.default is REQUIRED for p in f.params):
            raise VolError(f"'{name}' needs arguments: {name}(...)", e.span)
        args = {}
        for p in f.params:
            args[p.name] = (self.value(p, given[p.name], f"{name}() argument '{p.name}'")
                            if p.name in given else self.default(p))
        if call is not None:
            self.bound[id(call)] = Bound(name, args)
        self.kinds[id(e)] = t
        return self._make(t, name, args, e)

    def _make(self, t: str, name: str, a: dict, e):
        if t == "grid" and name == "frustum":
            res = a["res"]
            if not all(r == int(r) and 1 <= r <= 65536 for r in res):
                raise VolValueError(f"frustum() res must be three whole numbers in [1, 65536], "
                                    f"got {_show(res)}", e.span)
            if not a["near"] < a["far"]:
                raise VolValueError(f"frustum() needs near < far, got {_show(a['near'])} and "
                                    f"{_show(a['far'])}", e.span)
            block = a["block"]
            if block & (block - 1) or not 2 <= block <= 32:
                raise VolValueError(f"frustum() block must be a power of two in [2, 32], got {block}",
                                    e.span)
            return V.GridSpec("frustum", 1.0, block, a["levels"], tuple(int(r) for r in res),
                              a["near"], a["far"], a["eye"], a["look_at"], a["up"], a["fov"],
                              a["aspect"], span=e.span)
        if t == "grid":
            return V.GridSpec(name, a["voxel"], a.get("block", 8), a.get("levels", 1), span=e.span)
        if t == "aabb":
            if not all(lo < hi for lo, hi in zip(a["lo"], a["hi"])):
                raise VolValueError(f"aabb(lo, hi) needs lo < hi in every component, got "
                                    f"{_show(a['lo'])} and {_show(a['hi'])}", e.span)
            return V.AABB(a["lo"], a["hi"])
        if t == "blend":
            return V.Blend(name, a.get("a"))
        if t == "phase":
            return V.Phase(name, a.get("g"), a.get("mu"), a.get("n"))
        if t == "transmittance":
            return V.Transmittance(name, a.get("n"))
        if t == "shadow":
            return V.Shadow(name, a.get("voxel"))
        if t == "bool":
            return name == "true"
        return name  # precision
