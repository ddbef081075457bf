"""`particles` declarations: where a set of points comes from, and the children forms.

    particles guides = read("guides.ply")        # .ply | .csv | .npz, relative to the script
    particles given  = external()                # arrays from vdsl.loads(..., particles={...})
    particles kids   = children(guides, count = 100, method = sphere_fill(radius = radius),
                                radius = 0.3 * radius / pow(count, 1/3))

Checked in two steps because a file's extra attributes are known only once it is read:
`structure(decl, ex)` (at check time: the source form, constants, the guides' name) and
`bind(defn, guide_kinds, ...)` (at load time: the method's and the attributes' expressions,
kinds per guide attribute). Attribute expressions are numbers per particle, not fields: they use
the guide's attributes, params, `frame`, `count`, and per child `index`, `offset` (the child's
displacement the method produced), `rand(k)` and what the method adds (`level`, `bump`,
`arclength`); a declared field may be evaluated at a point, `ball(position)`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from vdsl.core.errors import VolError, VolKindError, VolNameError, VolValueError
from vdsl.lang import ast
from vdsl.lang import kinds as K
from vdsl.lang.fold import BadConstant, NotConstant
from vdsl.lang.infer import Bound, ExprChecker, suggest
from vdsl.lang.signatures import FORMS

STANDARD_KINDS = {"position": "vector", "radius": "scalar", "color": "vector",
                  "velocity": "vector", "age": "scalar", "id": "scalar"}

# The forms an attribute expression may call (NumPy per particle): the math primitives and
# the hand-written numeric forms.
ALLOWED_FORMS = {n for n, f in FORMS.items() if f.group == "math"} | {
    "dot", "cross", "length", "normalize", "rgb"}


@dataclass(frozen=True)
class MP:
    """A method parameter: type 'scalar' | 'vector' (per guide), 'int', 'number', 'bool', 'field';
    default: source text of an expression, a python value, or None (required)."""
    name: str
    type: str
    default: object = None
    doc: str = ""


@dataclass(frozen=True)
class Method:
    name: str
    params: tuple[MP, ...]
    outputs: tuple[tuple[str, str], ...]   # extra names for attribute expressions
    doc: str
    seed: str
    counted: bool = True                   # False: the method fixes the count (cauliflower)


def _m(name, params, doc, seed, outputs=(), counted=True):
    return Method(name, tuple(params), tuple(outputs), doc, seed, counted)


_MIX = [MP("mixin", "scalar", "0", "weight of the previous step (0: uncorrelated)"),
        MP("mixout", "scalar", "", "weight of the new random step; default 1 - mixin")]

METHODS = {m.name: m for m in [
    _m("box_fill", [MP("size", "vector", "2 * radius * (1, 1, 1)", "edge lengths of the box")],
       "uniform in a box centred on the guide", "A.1 uniform space filling (rectangle)"),
    _m("sphere_fill", [MP("radius", "scalar", "radius", "ball radius")],
       "uniform in a ball (radial density proportional to r^2)", "A.1 uniform space filling (sphere)"),
    _m("sphere_surface", [MP("radius", "scalar", "radius", "sphere radius")],
       "uniform on a sphere: what the appendix's first child example's code produces",
       "A.1 creating child particles"),
    _m("cauliflower", [MP("clumps", "int", 20, "bumps on each sphere"),
                       MP("levels", "int", 3, "recursion depth"),
                       MP("scale", "scalar", "0.5", "bump radius / parent radius"),
                       MP("radius", "scalar", "radius", "radius of the first sphere")],
       "spheres on the surfaces of spheres, recursively: clumps + clumps^2 + .. children",
       "A.1 cauliflowers", outputs=(("level", "scalar"), ("bump", "scalar")), counted=False),
    _m("curve", [MP("length", "scalar", "10 * radius", "arc length of the curve"),
                 MP("curvature", "scalar", "1 / radius", "curvature kappa (> 0)"),
                 MP("helicity", "scalar", "0", "torsion / curvature"),
                 MP("tangent", "vector", "(1, 0, 0)", "initial tangent"),
                 MP("normal", "vector", "(0, 1, 0)", "initial normal (made perpendicular)")],
       "points evenly spaced in arc length on a curve of constant curvature and torsion",
       "A.1 curves in space", outputs=(("arclength", "scalar"),)),
    _m("random_walk", [MP("step", "scalar", "0.1 * radius", "walkstep"), *_MIX,
                       MP("spherical", "bool", False, "fixed step length, random direction")],
       "Cartesian (steps uniform in a cube of side step) or spherical (length step) walk, "
       "correlated by mixin", "A.1 basic / correlated / spherical random walk"),
    _m("levy_flight", [MP("mu", "scalar", "2.2", "power law exponent (> 1)"),
                       MP("min", "scalar", "0.03 * radius", "shortest step"), *_MIX],
       "random walk whose step lengths have density ~ l^-mu above min", "A.1 Levy flight"),
    _m("directed_walk", [MP("step", "scalar", "0.1 * radius", "length of the random part"),
                         MP("direction", "vector", "velocity", "drift direction"),
                         MP("bias", "scalar", "0.5", "drift per step, in units of step"), *_MIX],
       "spherical walk with a drift of bias*step along direction per step", "A.1 directed walk"),
    _m("surface_walk", [MP("field", "field"), MP("step", "scalar", "0.1 * radius", "stepIS"), *_MIX,
                        MP("iterations", "int", 8, "Newton (npt) steps of the projection"),
                        MP("threshold", "number", 1e-7, "|f| where the projection stops")],
       "walk on the surface f = 0, each child projected onto it (cpt for an sdf, inpt else)",
       "A.1 walking the surface of implicit surfaces"),
    _m("fill_walk", [MP("field", "field"), MP("step", "scalar", "0.1 * radius", "stepIS"), *_MIX,
                     MP("outside", "bool", False, "fill f < 0 instead of f > 0")],
       "walk confined to the inside (f > 0) or outside of an implicit function",
       "A.1 filling the inside (and outside) of implicit surfaces"),
    _m("implicit_fill", [MP("field", "field"), MP("radius", "scalar", "radius", "ball searched"),
                         MP("outside", "bool", False, "fill f < 0 instead of f > 0")],
       "uniform in the part of the guide's ball where f > 0 (or f < 0), by rejection",
       "A.1 filling the inside (and outside) of implicit surfaces"),
]}

CHILDREN_PARAMS = ("guides", "count", "method", "seed")


@dataclass
class ParticleDef:
    """One `particles` declaration after check time."""
    name: str
    source: str                       # 'file' | 'external' | 'children'
    decl: ast.ParticlesDecl
    call: ast.Call
    path: str | None = None
    guides: str | None = None
    count: int | None = None
    seed: int = 0
    method: str | None = None
    method_call: ast.Call | None = None
    method_args: dict = field(default_factory=dict)     # name -> AST expr (given)
    attrs: dict = field(default_factory=dict)           # name -> ast.Arg


@dataclass
class ChildrenSpec:
    """A children declaration bound to its guides' attribute kinds (load time)."""
    defn: ParticleDef
    method: Method
    count: int
    guide_ex: ExprChecker             # tables of the per-guide expressions
    child_ex: ExprChecker             # tables of the per-child expressions
    params: dict                      # method parameter -> AST expr | int | bool | field name
    attrs: dict                       # child attribute -> AST expr
    kinds: dict                       # the children's attribute kinds
    fields: dict = field(default_factory=dict)   # role -> synthesised AST (npt/grad of field)


def _ident_arg(call: ast.Call, what: str):
    if len(call.args) != 1 or call.args[0].name is not None or not isinstance(call.args[0].value, ast.String):
        raise VolError(f'{what} takes one file name in quotes: read("guides.ply")', call.span)
    return call.args[0].value.value


def structure(decl: ast.ParticlesDecl, ex: ExprChecker, particle_names) -> ParticleDef:
    """The source form of a declaration (raises VolError)."""
    v = decl.value
    if not isinstance(v, ast.Call):
        raise VolKindError(f"particles '{decl.name}' needs a source: read(\"file.ply\"), "
                           "external() or children(guides, ...)", v.span)
    n = v.callee.id
    if n == "read":
        path = _ident_arg(v, "read()")
        if not path:
            raise VolValueError("read() needs a file name", v.span)
        return ParticleDef(decl.name, "file", decl, v, path=path)
    if n == "external":
        if v.args:
            raise VolError("external() takes no arguments: the arrays come from "
                           "vdsl.loads(..., particles={name: arrays})", v.span)
        return ParticleDef(decl.name, "external", decl, v)
    if n != "children":
        raise VolNameError(f"unknown particles source '{n}'"
                           f"{suggest(n, ['read', 'external', 'children'])}; use read(\"file\"), "
                           "external() or children(guides, ...)", v.callee.span)
    d = ParticleDef(decl.name, "children", decl, v)
    pos = [a for a in v.args if a.name is None]
    named = [a for a in v.args if a.name is not None]
    if len(pos) > 1:
        raise VolError("children() takes the guides as its only positional argument", pos[1].span)
    given: dict[str, ast.Arg] = {}
    for a in named:
        if a.name in given:
            raise VolError(f"children(): '{a.name}' is given twice", a.span)
        given[a.name] = a
    if pos:
        if "guides" in given:
            raise VolError("children(): 'guides' is given twice", given["guides"].span)
        given["guides"] = pos[0]
    if "guides" not in given:
        raise VolError("children() needs the guides: children(guides, count = N, method = ...)", v.span)
    g = given.pop("guides").value
    if not isinstance(g, ast.Name) or g.id not in particle_names:
        raise VolNameError("children(): the guides must name a particles declaration"
                           + (suggest(g.id, particle_names) if isinstance(g, ast.Name) else ""), g.span)
    if g.id == decl.name:
        raise VolError(f"particles '{decl.name}' cannot be the children of itself", g.span)
    d.guides = g.id
    if "method" not in given:
        raise VolError("children() needs a method: method = sphere_fill(...) (one of "
                       + ", ".join(METHODS) + ")", v.span)
    m = given.pop("method").value
    mname = m.id if isinstance(m, ast.Name) else m.callee.id if isinstance(m, ast.Call) else None
    if mname not in METHODS:
        raise VolNameError(f"children(): unknown method{' ' + repr(mname) if mname else ''}"
                           f"{suggest(mname or '', METHODS)}; methods: {', '.join(METHODS)}", m.span)
    d.method = mname
    method = METHODS[mname]
    if isinstance(m, ast.Call):
        d.method_call = m
        names = [p.name for p in method.params]
        for i, a in enumerate(m.args):
            key = a.name
            if key is None:
                if i >= len(names):
                    raise VolError(f"{mname}() takes at most {len(names)} arguments", a.span)
                key = names[i]
            if key not in names:
                raise VolNameError(f"{mname}() has no argument '{key}'{suggest(key, names)}",
                                   a.name_span or a.span)
            if key in d.method_args:
                raise VolError(f"{mname}(): argument '{key}' is given twice", a.span)
            d.method_args[key] = a.value
    for p in method.params:
        if p.default is None and p.name not in d.method_args:
            raise VolError(f"{mname}() needs argument '{p.name}'", m.span)
    if "count" in given:
        a = given.pop("count")
        if not method.counted:
            raise VolError(f"{mname} fixes the number of children (clumps + clumps^2 + ..); "
                           "drop 'count'", a.span)
        d.count = _const_int(ex, a.value, "children() argument 'count'", 0)
    elif method.counted:
        raise VolError("children() needs a count: count = N children per guide", v.span)
    if "seed" in given:
        d.seed = _const_int(ex, given.pop("seed").value, "children() argument 'seed'", 0)
    for key, a in given.items():
        if key == "id":
            raise VolError("children(): 'id' is assigned by vdsl (guide id * count + index), so "
                           "that randomness follows the guides", a.name_span or a.span)
        d.attrs[key] = a
    # ints / bools of the method are constants: fold now
    for p in method.params:
        if p.name in d.method_args and p.type == "number":
            e = d.method_args[p.name]
            try:
                v = ex.const(e)
            except (NotConstant, BadConstant) as err:
                raise VolKindError(f"{mname}() argument '{p.name}' must be a constant number: "
                                   f"{err.why}", err.node.span) from None
            if isinstance(v, tuple) or not v > 0:
                raise VolValueError(f"{mname}() argument '{p.name}' must be a number > 0", e.span)
            d.method_args[p.name] = float(v)
        elif p.name in d.method_args and p.type in ("int", "bool"):
            e = d.method_args[p.name]
            if p.type == "bool":
                if not (isinstance(e, ast.Name) and e.id in ("true", "false")):
                    raise VolKindError(f"{mname}() argument '{p.name}' must be true or false", e.span)
                d.method_args[p.name] = e.id == "true"
            else:
                d.method_args[p.name] = _const_int(ex, e, f"{mname}() argument '{p.name}'", 1)
        elif p.name in d.method_args and p.type == "field":
            e = d.method_args[p.name]
            if not isinstance(e, ast.Name) or e.id not in ex.decl_kinds:
                raise VolKindError(f"{mname}() argument '{p.name}' must name a declared scalar or "
                                   "sdf field (the implicit function, positive inside)", e.span)
            if not K.accepts("scalar", ex.decl_kinds[e.id]):
                raise VolKindError(f"{mname}() argument '{p.name}': '{e.id}' is "
                                   f"{ex.decl_kinds[e.id]}, not a scalar or sdf field", e.span)
            d.method_args[p.name] = e.id
    if mname == "cauliflower":
        c = d.method_args.get("clumps", 20)
        lv = d.method_args.get("levels", 3)
        d.count = sum(c ** k for k in range(1, lv + 1))
        if d.count > 100_000_000:
            raise VolValueError(f"cauliflower: {d.count} children per guide is too many", m.span)
    return d


def _const_int(ex: ExprChecker, e, where: str, lo: int) -> int:
    try:
        v = ex.const(e)
    except NotConstant as nc:
        raise VolKindError(f"{where} must be a constant integer, but {nc.why}", nc.node.span) from None
    except BadConstant as bc:
        raise VolValueError(f"{where}: {bc.why}", bc.node.span) from None
    if isinstance(v, tuple) or v != int(v) or v < lo:
        raise VolValueError(f"{where} must be an integer >= {lo}, got {v}", e.span)
    return int(v)


class AttrChecker(ExprChecker):
    """Kinds of particle attribute expressions: names are attributes, not fields."""

    def __init__(self, attrs: dict[str, str], decl_kinds: dict[str, str], params: dict,
                 per_child: bool):
        super().__init__(dict(decl_kinds), params)
        self.attrs = dict(attrs)
        self.per_child = per_child

    def _name(self, e: ast.Name) -> str:
        n = e.id
        if n in self.attrs:
            self.resolved[id(e)] = ("attr", n)
            return self.attrs[n]
        if n in ("index", "offset", "level", "bump", "arclength") and not self.per_child:
            raise VolNameError(f"'{n}' is a per-child value: method parameters are per guide", e.span)
        if n in self.decl_kinds:
            raise VolKindError(f"'{n}' is a field: evaluate it at a point, e.g. {n}(position)", e.span)
        if n == "x":
            raise VolNameError("'x' (the position field) has no meaning per particle; use "
                               "'position'", e.span)
        try:
            return super()._name(e)
        except VolNameError:
            names = list(self.attrs) + list(self.params)
            raise VolNameError(f"unknown name '{n}'{suggest(n, names)} (particle attributes: "
                               f"{', '.join(self.attrs)})", e.span) from None

    def _string(self, e: ast.String) -> str:
        raise VolKindError("text is only valid as a file name in read(\"...\")", e.span)

    def _call(self, e: ast.Call) -> str:
        n = e.callee.id
        if n == "rand":
            if not self.per_child:
                raise VolNameError("rand(k) is per child; method parameters are per guide", e.span)
            if len(e.args) != 1 or e.args[0].name is not None:
                raise VolError("rand(k) takes one constant integer stream k >= 0", e.span)
            k = _const_int(self, e.args[0].value, "rand() stream", 0)
            self.bound[id(e)] = Bound("rand", {"stream": k})
            return "scalar"
        if n in self.attrs:
            raise VolKindError(f"'{n}' is a particle attribute, not a function", e.callee.span)
        if n in FORMS and n not in ALLOWED_FORMS:
            raise VolKindError(f"{n}() makes a field; particle attributes are numbers per "
                               f"particle (available: {', '.join(sorted(ALLOWED_FORMS))}, "
                               "rand(k), or a declared field at a point: f(position))", e.callee.span)
        k = super()._call(e)
        if k == "matrix":
            raise VolKindError("particle attributes are scalars or vectors, not matrices", e.span)
        return k

    def infer(self, e) -> str:
        k = super().infer(e)
        if k == "matrix":
            raise VolKindError("particle attributes are scalars or vectors, not matrices", e.span)
        return k


def bind(d: ParticleDef, guide_kinds: dict[str, str], decl_kinds: dict[str, str], params: dict,
         main_ex: ExprChecker) -> ChildrenSpec:
    """Kinds of a children declaration's expressions, given its guides' attributes."""
    from vdsl.lang.parse import parse_expr
    method = METHODS[d.method]
    pars = dict(params)
    pars["count"] = float(d.count)
    gex = AttrChecker(guide_kinds, decl_kinds, pars, per_child=False)
    out: dict = {}
    for p in method.params:
        if p.type in ("int", "number", "bool", "field"):
            out[p.name] = d.method_args.get(p.name, p.default)
            continue
        e = d.method_args.get(p.name)
        if e is None:
            if p.default == "":
                continue             # mixout: 1 - mixin
            e = parse_expr(p.default)
            gex.keep.append(e)
        k = gex.infer(e)
        if not K.accepts(p.type, k):
            raise VolKindError(f"{d.method}() argument '{p.name}' must be a {p.type} (per guide), "
                               f"got {k}", e.span)
        out[p.name] = e
    child_kinds = dict(guide_kinds)
    child_kinds["offset"] = "vector"
    child_kinds["index"] = "scalar"
    for name, kind in method.outputs:
        child_kinds[name] = kind
    cex = AttrChecker(child_kinds, decl_kinds, pars, per_child=True)
    attrs: dict = {}
    kinds = dict(guide_kinds)
    kinds["guide"] = "scalar"
    for name, kind in method.outputs:
        if name != "bump":
            kinds[name] = kind
    for name, a in d.attrs.items():
        k = cex.infer(a.value)
        want = STANDARD_KINDS.get(name, guide_kinds.get(name))
        if want is not None and not K.accepts(want, k) and not (want == "vector" and k == "color"):
            raise VolKindError(f"children(): attribute '{name}' is {want}, but this is {k}", a.value.span)
        if k == "color":
            k = "vector"
        attrs[name] = a.value
        kinds[name] = "scalar" if k == "sdf" else k
    fields = {}
    f = out.get("field")
    if f is not None:
        fe = parse_expr(f)
        main_ex.keep.append(fe)
        main_ex.infer(fe)
        fields["f"] = fe
        ge = parse_expr(f"grad({f})")
        main_ex.keep.append(ge)
        main_ex.infer(ge)
        fields["grad"] = ge
        if d.method == "surface_walk":
            text = (f"cpt({f})" if decl_kinds[f] == "sdf" else
                    f"inpt({f}, threshold = {out['threshold']!r}, iterations = {out['iterations']})")
            pe = parse_expr(text)
            main_ex.keep.append(pe)
            main_ex.infer(pe)
            fields["project"] = pe
    return ChildrenSpec(d, method, d.count, gex, cex, out, attrs, kinds, fields)


def describe_source(d: ParticleDef) -> str:
    if d.source == "file":
        return f'read("{d.path}")'
    if d.source == "external":
        return "external()"
    return f"children({d.guides}, {d.method})"

