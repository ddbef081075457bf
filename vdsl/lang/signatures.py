"""THE table of built-in forms: one entry per form, parameters in order.

Parameter types:
  field kinds   'scalar' 'sdf' 'vector' 'color' 'matrix' 'any', or alternatives 'scalar|vector'
  constants     'number' (a constant scalar folded at check time from literals, params,
                arithmetic, math functions and `deg`), 'int', 'vector3' (a constant triple),
                'color3' (a constant color, e.g. rgb(1, 1, 1) * 10), 'bool', 'number|vector3'
  contextual    'grid' 'aabb' 'blend' 'phase' 'transmittance' 'shadow' 'precision'
                (built by the words and constructors in CONTEXT below)
  names         'particles' (a particles declaration), 'attribute' (a particle attribute's
                name, checked when the particles are loaded, or a constant number)
Defaults: REQUIRED, OPTIONAL (absent -> None), a python value, or for field-typed parameters
source text (FieldDefault) that the checker parses and checks like user text.
Result: a kind, or one of the rules 'transform', 'grad', 'same', 'stamp' (see check.py).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

from vdsl.ir.primitives import PRIMITIVES
from vdsl.model import values as V


class _Marker:
    def __init__(self, name: str):
        self.name = name

    def __repr__(self) -> str:
        return self.name


REQUIRED = _Marker("required")
OPTIONAL = _Marker("optional")


@dataclass(frozen=True)
class FieldDefault:
    text: str


@dataclass(frozen=True)
class Range:
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple | None = None
    nonzero: bool = False          # vector3: must not be (0, 0, 0)
    unit: str = ""                 # 'deg': values are radians, shown in degrees

    def ok(self, v) -> bool:
        if isinstance(v, tuple):
            return not self.nonzero or any(c != 0 for c in v)
        if self.nonzero and v == 0:
            return False
        if self.choices is not None and v not in self.choices:
            return False
        if self.lo is not None and (v < self.lo or self.lo_open and v == self.lo):
            return False
        if self.hi is not None and (v > self.hi or self.hi_open and v == self.hi):
            return False
        return True

    def _show(self, x: float) -> str:
        if self.unit == "deg":
            return f"{math.degrees(x):g} deg"
        return f"{x:g}"

    def describe(self) -> str:
        if self.nonzero:
            return "nonzero"
        if self.choices is not None:
            return "one of " + ", ".join(str(c) for c in self.choices)
        if self.lo is not None and self.hi is not None:
            a = "(" if self.lo_open else "["
            b = ")" if self.hi_open else "]"
            return f"in {a}{self._show(self.lo)}, {self._show(self.hi)}{b}"
        if self.lo is not None:
            return f"{'>' if self.lo_open else '>='} {self._show(self.lo)}"
        if self.hi is not None:
            return f"{'<' if self.hi_open else '<='} {self._show(self.hi)}"
        return "any value"


def gt(x, hi=None):
    return Range(lo=x, lo_open=True, hi=hi)


def ge(x, hi=None):
    return Range(lo=x, hi=hi)


NONZERO = Range(nonzero=True)


@dataclass(frozen=True)
class P:
    name: str
    type: str
    default: object = REQUIRED
    range: Range | None = None
    variadic: int = 0              # > 0: collects that many or more positional arguments
    doc: str = ""


@dataclass(frozen=True)
class Form:
    name: str
    params: tuple[P, ...]
    result: str
    doc: str
    seed: str
    group: str
    checks: tuple[tuple[Callable[[dict], bool], str], ...] = field(default=(), compare=False)

    def param(self, name: str) -> P | None:
        return next((p for p in self.params if p.name == name), None)


def _f(group, name, params, result, doc, seed, checks=()):
    return Form(name, tuple(params), result, doc, seed, group, tuple(checks))


def _primitive_forms() -> list[Form]:
    """The math forms that are one primitive each, from the primitive table: its `form` slot
    (parameter names, doc, seed) and its `kind` (parameter kinds, result). Their builders
    (vdsl/lowering/library.py) and constant folding (vdsl/lang/fold.py) come from it too."""
    out = []
    for op, p in PRIMITIVES.items():
        if p.form is not None:
            params = [P(name, kind) for name, kind in zip(p.form.params, p.arg_kinds, strict=True)]
            out.append(_f("math", op, params, p.result_kind, p.form.doc, p.form.seed))
    return out


_ORIGIN = (0.0, 0.0, 0.0)
_ZAXIS = (0.0, 0.0, 1.0)

_LIST = [
    # math (2.3: eqs. 2.9-2.11) -- also folded when their arguments are constants. The forms
    # that are one primitive come from the table; min/max (variadic), pow (integer exponents
    # lower to products, see Lowerer.power) and clamp (constant bounds) are written here
    *_primitive_forms(),
    _f("math", "min", [P("fields", "scalar", variadic=2)], "scalar",
       "smallest of the arguments", "1.3"),
    _f("math", "max", [P("fields", "scalar", variadic=2)], "scalar",
       "largest of the arguments", "1.3"),
    _f("math", "pow", [P("f", "scalar"), P("e", "scalar")], "scalar", "f raised to e", "1.3"),
    _f("math", "clamp", [P("f", "scalar"), P("lo", "number"), P("hi", "number")], "scalar",
       "f limited to [lo, hi]", "eq. 2.9", [(lambda a: a["lo"] <= a["hi"], "lo must not exceed hi")]),
    # linear algebra (1.3)
    _f("linear algebra", "dot", [P("v", "vector"), P("w", "vector")], "scalar",
       "inner product v . w", "1.3"),
    _f("linear algebra", "cross", [P("v", "vector"), P("w", "vector")], "vector",
       "cross product v x w", "1.3"),
    _f("linear algebra", "outer", [P("v", "vector"), P("w", "vector")], "matrix",
       "outer product v w", "eq. 1.10"),
    _f("linear algebra", "length", [P("v", "vector")], "scalar", "Euclidean length |v|", "1.3"),
    _f("linear algebra", "normalize", [P("v", "vector")], "vector", "v / |v|", "1.3"),
    _f("linear algebra", "transpose", [P("m", "matrix")], "matrix", "transpose of m", "1.3"),
    # CSG and blends (2.3)
    _f("CSG", "union", [P("fields", "scalar", variadic=2)], "scalar",
       "max of the arguments", "eq. 2.4"),
    _f("CSG", "intersect", [P("fields", "scalar", variadic=2)], "scalar",
       "min of the arguments", "eq. 2.5"),
    _f("CSG", "cutout", [P("a", "scalar"), P("b", "scalar")], "scalar",
       "min(a, -b): b cut out of a", "eq. 2.6"),
    _f("CSG", "mask", [P("f", "scalar")], "scalar", "1 where f > 0, else 0", "eq. 2.7"),
    _f("CSG", "ramp", [P("f", "scalar"), P("lo", "number", 0.0), P("hi", "number", 1.0)], "scalar",
       "clamp((f - lo) / (hi - lo), 0, 1)", "eq. 2.17",
       [(lambda a: a["lo"] != a["hi"], "lo and hi must differ")]),
    _f("CSG", "blinn", [P("fields", "scalar", variadic=2),
                        P("s", "number", 1.0, gt(0), doc="sharpness s_i, one for all"),
                        P("beta", "number", 1.0, doc="zero level beta")], "scalar",
       "sum of exp(f_i / s) minus beta", "eqs. 2.12-2.14"),
    _f("CSG", "shell", [P("f", "scalar"), P("thickness", "number", range=gt(0))], "scalar",
       "(f + h/2) cutout (f - h/2): a hollow shell of thickness h", "eq. 2.15"),
    # implicit library (table 2.1); sphere, plane, cylinder are exact distances
    _f("implicit", "sphere", [P("radius", "number", 1.0, gt(0)), P("center", "vector3", _ORIGIN)],
       "sdf", "radius - |x - center|", "eq. 2.1, table 2.1"),
    _f("implicit", "ellipse", [P("r_major", "number", range=gt(0)), P("r_minor", "number", range=gt(0)),
                               P("axis", "vector3", _ZAXIS, NONZERO)], "scalar",
       "1 - Z^2/r_major^2 - |x_perp|^2/r_minor^2, Z along axis", "table 2.1"),
    _f("implicit", "torus", [P("r_major", "number", range=gt(0)), P("r_minor", "number", range=gt(0)),
                             P("axis", "vector3", _ZAXIS, NONZERO)], "scalar",
       "4 R^2 |x_perp|^2 - (|x|^2 + R^2 - r^2)^2", "table 2.1"),
    _f("implicit", "box", [P("radius", "number", 1.0, gt(0)), P("q", "int", 2, ge(1, 32))], "scalar",
       "R^2q - x^2q - y^2q - z^2q", "table 2.1"),
    _f("implicit", "plane", [P("point", "vector3", _ORIGIN), P("normal", "vector3", (0.0, 1.0, 0.0), NONZERO)],
       "sdf", "-(x - point) . normal (positive below the plane)", "table 2.1"),
    _f("implicit", "cone", [P("axis", "vector3", _ZAXIS, NONZERO), P("height", "number", 1.0, gt(0)),
                            P("angle", "number", math.radians(30), Range(0, math.pi / 2, True, True, unit="deg"))],
       "scalar", "x . n - |x| cos(angle), cut at 0 and height", "table 2.1"),
    _f("implicit", "cylinder", [P("radius", "number", 1.0, gt(0)), P("axis", "vector3", _ZAXIS, NONZERO)],
       "sdf", "R - |x - (x . n) n|", "table 2.1"),
    _f("implicit", "icosahedron", [], "scalar", "the icosahedral cosine sum of table 2.1", "table 2.1"),
    _f("implicit", "steiner", [], "scalar", "-(x^2 y^2 + x^2 z^2 + y^2 z^2 - xyz)", "table 2.1"),
    # transforms (1.4, table 1.1); axis is normalised by the checker
    _f("transforms", "translate", [P("f", "any"), P("by", "vector3")], "transform",
       "f(x - by): moves features by `by`", "eqs. 1.13-1.14, table 1.1"),
    _f("transforms", "scale", [P("f", "any"), P("t", "number|vector3", range=NONZERO),
                               P("about", "vector3", _ORIGIN)], "transform",
       "grows f by t about a point, with each kind's value factor", "eqs. 1.15-1.24, table 1.1"),
    _f("transforms", "rotate", [P("f", "any"), P("axis", "vector3", range=NONZERO), P("angle", "number"),
                                P("about", "vector3", _ORIGIN)], "transform",
       "rotates f by angle about axis (right-hand rule) through a point", "eqs. 1.25-1.30, 1.48, table 1.1"),
    # gradient (1.2)
    _f("gradient", "grad", [P("f", "scalar|vector")], "grad",
       "gradient: scalar|sdf -> vector, vector -> matrix", "1.2, eq. 1.12"),
    # surface maps (10)
    _f("surface maps", "cpt", [P("f", "sdf")], "vector",
       "closest point transform x - f grad f", "eq. 10.1"),
    _f("surface maps", "npt", [P("f", "scalar")], "vector",
       "near point transform x - f grad f / |grad f|^2", "eq. 10.15"),
    _f("surface maps", "inpt", [P("f", "scalar"), P("threshold", "number", 1e-4, gt(0)),
                                P("iterations", "int", 8, ge(1, 1000))], "vector",
       "iterated near point transform", "algorithm 5"),
    _f("surface maps", "redistance", [P("f", "scalar"), P("threshold", "number", 1e-4, gt(0)),
                                      P("iterations", "int", 8, ge(1, 1000))], "sdf",
       "sign(f) |inpt(f) - x|: turns an implicit function into an sdf", "eq. 10.16"),
    _f("surface maps", "as_sdf", [P("f", "scalar")], "sdf",
       "asserts that f is a signed distance (no computation)", "5.1"),
    # noise (6)
    _f("noise", "perlin", [P("seed", "int", 0, ge(0, 2**31 - 1))], "scalar",
       "Perlin gradient noise, values in about [-1, 1]", "6.2"),
    _f("noise", "fractal", [P("noise", "scalar|vector|color"), P("octaves", "int", 4, ge(1, 32)),
                            P("roughness", "number", 0.5, gt(0)), P("frequency", "number", 1.0, gt(0)),
                            P("fjump", "number", 2.0, gt(0)), P("offset", "vector3", _ORIGIN)], "same",
       "fractal sum (1-r)/(1-r^N) sum r^n noise((x - offset) f fj^n)", "eq. 6.1",
       [(lambda a: a["roughness"] != 1.0, "roughness 1 makes eq. 6.1's factor (1-r)/(1-r^N) 0/0")]),
    _f("noise", "terrain", [P("noise", "scalar"), P("a_plus", "number", 1.0), P("gamma_plus", "number", 1.0, gt(0)),
                            P("a_minus", "number", 1.0), P("gamma_minus", "number", 1.0, gt(0))], "scalar",
       "a_plus n^gamma_plus where n >= 0, -a_minus |n|^gamma_minus where n < 0", "eq. 6.2"),
    # literals (1.1)
    _f("literals", "rgb", [P("r", "scalar"), P("g", "scalar"), P("b", "scalar")], "color",
       "a color field from three scalar fields", "1.1"),
    _f("literals", "mat", [P("r0", "vector"), P("r1", "vector"), P("r2", "vector")], "matrix",
       "a matrix field from three row vector fields", "1.1"),
    # grids (4)
    _f("grids", "stamp", [P("f", "scalar|color"), P("grid", "grid", V.GridSpec("sparse", 0.05, 8, 1)),
                          P("bounds", "aabb", OPTIONAL), P("blend", "blend", V.Blend("add")),
                          P("interp", "int", 1, ge(1, 4), doc="interpolation order N: 2N points per axis (1 = trilinear, eqs. 4.9-4.18)"),
                          P("fd_order", "int", 1, ge(1, 8),
                            doc="finite-difference order N: 2N points per axis (eqs. 4.21-4.28)"),
                          P("particles", "particles", OPTIONAL,
                            doc="one instance of f per particle, f in the particle's frame (docs/particles.md)"),
                          P("scale", "attribute", OPTIONAL, doc="per-particle scale s: f(x / s) (default radius)"),
                          P("orient", "attribute", OPTIONAL,
                            doc="a vector attribute: rotation axis * angle (radians)"),
                          P("weight", "attribute", OPTIONAL, doc="per-particle value weight (default 1)"),
                          P("band", "number", OPTIONAL, gt(0),
                            doc="narrow band: write only |value| < band voxels"),
                          P("splat", "bool", False,
                            doc="spread weight * f(0) over the 8 samples around each particle (trilinear)")],
       "stamp",
       "samples f onto a grid and interpolates it back (a gridded field); with particles, one "
       "instance of f per particle, moved, scaled, rotated and weighted by its attributes",
       "4.6, algorithms 3-4; eqs. 4.18, 4.28"),
    # OpenVDB files (docs/interop.md): lowered by vdsl/lowering/lower.py from vdsl/runtime/vdbgrid.py
    _f("grids", "vdb", [P("file", "text", doc="a .vdb file, relative to the script's folder"),
                        P("grid", "text", OPTIONAL, doc="the grid's name (default: the file's only or first grid)"),
                        P("interp", "int", 1, ge(1, 4), doc="interpolation order N, as stamp()'s"),
                        P("fd_order", "int", 1, ge(1, 8), doc="finite-difference order N, as stamp()'s")],
       "vdb",
       "a grid read from an OpenVDB file, sampled as a gridded field: float grids scalar, level "
       "sets sdf (sign flipped: positive inside), vec3 grids vector; the file's transform and "
       "background; its active voxels' box as bounds",
       "4.6; eqs. 4.18, 4.28"),
    # meepzoids (11.4, docs/meepzoids.md): lowered by vdsl/scene/meepzoids.py
    _f("grids", "meepzoid", [P("omega", "vector", doc="the seed's omega_1..3: grad X = exp(sum tau_k omega_k)"),
                             P("grid", "grid", V.GridSpec("dense", 0.05)), P("bounds", "aabb"),
                             P("translate", "vector3", _ORIGIN, doc="X_t: mean of X(x) - x over the grid"),
                             P("solver", "solver", "least_squares"),
                             P("fd_order", "int", 1, ge(1, 4), doc="iterate's difference order N; gradient order"),
                             P("J", "int", 1, ge(1, 4), doc="iterate: equations j = -J..J per axis (eq. 11.19)"),
                             P("iterations", "int", 5000, ge(1, 1000000)),
                             P("tolerance", "number", 1e-6, gt(0), doc="iterate: relative residual"),
                             P("interp", "int", 1, ge(1, 4))],
       "vector", "a gridded point transform X whose Jacobian approximates the rotation field "
       "exp(sum tau_k omega_k): f(X) stays near an sdf", "11.4, eqs. 11.12-11.20",
       [(lambda a: a["J"] <= a["fd_order"], "J must not exceed fd_order"),
        (lambda a: a["grid"].kind == "dense", "meepzoid() needs grid = dense(voxel = ...)")]),
]

FORMS: dict[str, Form] = {f.name: f for f in _LIST}


# Contextual values: for each value type, its words (bare, no arguments) and constructors.
def _c(type_, name, params, doc, seed):
    return Form(name, tuple(params), type_, doc, seed, "context")


CONTEXT: dict[str, dict[str, Form]] = {}
for _form in [
    _c("grid", "sparse", [P("voxel", "number", 0.05, gt(0)), P("block", "int", 8, ge(1, 64)),
                          P("levels", "int", 1, ge(1, 2))], "sparse block grid", "4.2, appendix B"),
    _c("grid", "dense", [P("voxel", "number", 0.05, gt(0))], "full grid", "4.1"),
    _c("grid", "frustum", [P("res", "vector3", (128.0, 128.0, 128.0)), P("near", "number", 0.1, gt(0)),
                           P("far", "number", 10.0, gt(0)), P("eye", "vector3", OPTIONAL),
                           P("look_at", "vector3", OPTIONAL), P("up", "vector3", (0.0, 1.0, 0.0), Range(nonzero=True)),
                           P("fov", "number", OPTIONAL, Range(0, math.pi, True, True, unit="deg")),
                           P("aspect", "number", OPTIONAL, gt(0)), P("block", "int", 8, ge(1, 64)),
                           P("levels", "int", 2, ge(0, 2))],
       "grid of res cells in a camera's frustum (eye, look_at, fov: the scene camera's if not "
       "given; levels 0 dense, 1-2 sparse)", "4.3, eqs. 4.3-4.6"),
    _c("aabb", "aabb", [P("lo", "vector3"), P("hi", "vector3")], "axis-aligned box lo..hi", "3.5"),
    _c("blend", "add", [], "add to the grid value", "4.6"),
    _c("blend", "replace", [], "replace the grid value", "4.6"),
    _c("blend", "max", [], "keep the larger value", "4.6"),
    _c("blend", "min", [], "keep the smaller value", "4.6"),
    _c("blend", "alpha", [P("a", "number", range=ge(0, 1))], "g a + f (1 - a)", "4.6"),
    _c("phase", "isotropic", [], "P = 1", "3.1"),
    _c("phase", "hg", [P("g", "number", 0.0, Range(-1, 1, True, True))], "Henyey-Greenstein", "eq. 3.8"),
    _c("phase", "ff", [P("mu", "number", range=Range(3, 5, True, True),
                         doc="slope of the hyperbolic size distribution; 3 < mu < 5 (docs/marcher.md)"),
                       P("n", "number", range=gt(1))],
       "Fournier-Forand", "eqs. 3.9-3.12"),
    _c("transmittance", "constant", [], "density constant over a step", "eq. 3.25"),
    _c("transmittance", "linear", [], "density linear over a step", "eq. 3.26"),
    _c("transmittance", "sampled", [P("n", "int", 4, ge(1, 1024))], "mean of n random samples per step",
       "eqs. 3.27-3.28"),
    _c("shadow", "march", [], "secondary ray march to the light", "eq. 3.5"),
    _c("shadow", "dsm", [P("voxel", "number", 0.05, gt(0))], "deep shadow map", "3.3, eq. 3.29"),
    _c("shadow", "none", [], "no attenuation toward the light", "3.1"),
    _c("falloff", "none", [], "no distance fall-off: c^L (the seed's eq. 3.4)", "eq. 3.4"),
    _c("falloff", "linear", [], "c^L / D (Maya's linear decay)", ""),
    _c("falloff", "inverse_square", [], "c^L / D^2 (Blender, Mitsuba, pbrt, Arnold)", ""),
    _c("falloff", "cubic", [], "c^L / D^3 (Maya's cubic decay)", ""),
    _c("precision", "float32", [], "single precision", ""),
    _c("precision", "float64", [], "double precision", ""),
    _c("bool", "true", [], "true", ""),
    _c("bool", "false", [], "false", ""),
    _c("solver", "least_squares", [], "Poisson solve of min |grad X - M|^2 (DCT)", "11.4"),
    _c("solver", "iterate", [], "the seed's iteration, multicolour Gauss-Seidel", "11.4, eq. 11.20"),
]:
    CONTEXT.setdefault(_form.result, {})[_form.name] = _form

CONTEXT_TYPES = frozenset(CONTEXT)
CONSTANT_TYPES = frozenset({"number", "int", "vector3", "color3", "bool", "number|vector3"})
NAME_TYPES = frozenset({"particles", "attribute", "text"})   # text: a quoted string


def is_field_type(t: str) -> bool:
    return t not in CONSTANT_TYPES and t not in CONTEXT_TYPES and t not in NAME_TYPES


def forms_markdown() -> str:
    """The forms table shown in docs/language.md (a test compares the two)."""
    out = []
    group = None
    for f in _LIST:
        if f.group != group:
            group = f.group
            out += ["", f"#### {group}", "", "| form | parameters | result | implements | meaning |",
                    "|---|---|---|---|---|"]
        out.append(f"| `{f.name}` | {_esc(_params_md(f))} | {_esc(_result_md(f))} | {f.seed} | {_esc(f.doc)} |")
    return "\n".join(out).strip()


def context_markdown() -> str:
    out = ["| setting value type | words and constructors | implements |", "|---|---|---|"]
    for t, forms in CONTEXT.items():
        shown = []
        for f in forms.values():
            shown.append(f"`{f.name}`" if not f.params else f"`{f.name}({_esc(_params_md(f, plain=True))})`")
        seeds = "; ".join(dict.fromkeys(f.seed for f in forms.values() if f.seed))
        words = " \\| ".join(shown)
        out.append(f"| {t} | {words} | {seeds} |")
    return "\n".join(out)


def _esc(text: str) -> str:
    return text.replace("|", "\\|")


def _params_md(f: Form, plain: bool = False) -> str:
    parts = []
    for p in f.params:
        s = f"{p.name}, ..." if p.variadic else p.name
        s += f": {p.type}"
        if p.default is OPTIONAL:
            s += " (optional)"
        elif p.default is not REQUIRED:
            s += f" = {_show_default(p)}"
        if p.range is not None:
            s += f", {p.range.describe()}"
        if p.variadic:
            s += f" (at least {p.variadic})"
        parts.append(s)
    if not parts:
        return "" if plain else "none"
    return "; ".join(parts)


def _show_default(p: P) -> str:
    d = p.default
    if isinstance(d, FieldDefault):
        return d.text
    if isinstance(d, float) and p.range is not None and p.range.unit == "deg" or p.name == "angle":
        return f"{math.degrees(d):g} deg"
    if isinstance(d, tuple):
        return "(" + ", ".join(f"{c:g}" for c in d) + ")"
    if isinstance(d, float):
        return f"{d:g}"
    if isinstance(d, V.GridSpec) and d.kind == "dense":
        return f"dense(voxel={d.voxel:g})"
    if isinstance(d, V.GridSpec):
        return f"sparse(voxel={d.voxel:g}, block={d.block}, levels={d.levels})"
    if isinstance(d, V.Blend):
        return d.mode
    return str(d)


_RESULTS = {"transform": "f's kind (table 1.1; see sdf rules)", "grad": "vector or matrix",
            "same": "noise's kind (sdf -> scalar)", "stamp": "f's kind (sdf -> scalar)",
            "vdb": "scalar, sdf (level set) or vector, from the file"}


def _result_md(f: Form) -> str:
    return _RESULTS.get(f.result, f.result)
