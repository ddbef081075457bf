"""The checker: gives every expression a kind, folds constants, checks the scene.

Public API (stable; the lowering code consumes exactly this):

    from vdsl.lang.parse import parse     # parse(text, filename="<string>") -> ast.Program
    from vdsl.lang.check import check     # check(program, overrides=None) -> Checked

    check(program: ast.Program, overrides: dict[str, float] | None = None) -> Checked
        Raises VolError; when several independent errors are found (one per declaration,
        param or scene setting) the raised error carries them all in `.errors`, sorted by
        position. An override naming no param is a VolNameError (file "<command line>").

    class Checked:
        filename: str; source: str; program: ast.Program
        params: dict[str, float]        final param values, overrides applied; always has
                                        'frame' (predeclared, default 0)
        decls: dict[str, ast.Decl]      declaration order
        kinds: dict[str, str]           declared kind per declaration
        particles: dict[str, lang.particles.ParticleDef]   `particles` declarations (their
                                        sources; children are bound at load time, api/)
        volumes: list[Volume]; lights: list[Light]; camera: Camera | None
        render: RenderSettings          defaults when the script has no render block
        kind(expr) -> str               'scalar' 'vector' 'matrix' 'color' 'sdf' for fields;
                                        for a contextual value node its type ('phase', 'grid',
                                        'aabb', 'blend', 'transmittance', 'shadow',
                                        'precision', 'bool')
        bound(call) -> Bound            Bound(form, args), every parameter present, in the
                                        order of vdsl.lang.signatures.FORMS[form].params:
              field-typed parameter      -> the ast expression
              number / int / bool        -> float / int / bool
              vector3 / color3           -> tuple of 3 floats; parameters named 'axis' and
                                            'normal' are normalised to unit length
              number|vector3 (scale t)   -> float or tuple of 3 floats
              variadic (union, min, max, blinn 'fields') -> tuple of ast expressions
              contextual (grid, bounds, blend, ...) -> values.GridSpec, AABB, Blend, Phase,
                                            Transmittance, Shadow; an absent optional -> None
              angles (rotate angle, cone angle, camera fov) are radians
            Composition f(X) of a declared field: Bound("compose", {"f": ast.Name, "X": expr}).
            Contextual constructor calls (hg(0.4), sparse(...), aabb(...)) are bound too.
        const(expr) -> float | tuple     folded value of a constant expression (deg -> radians)
        resolve(name) -> tuple           ('decl', name) | ('param', value) | ('x',) | ('identity',)

    describe(checked) -> list[tuple[str, str]]   what `vdslc check` prints, in source order:
        (param name, 'param'), (declaration name, kind), (block name, 'volume' | 'light' |
        'camera'), ('render', 'render')
    parse_define(text) -> tuple[str, float]     `-D NAME=VALUE`; VolError in "<command line>"
"""
from __future__ import annotations

import math
import re
import sys
from contextlib import contextmanager
from pathlib import Path

from vdsl.core.errors import Span, VolError, VolKindError, VolNameError, VolValueError, combine
from vdsl.lang import ast
from vdsl.lang import kinds as K
from vdsl.lang.fold import BadConstant, NotConstant
from vdsl.lang.infer import RESERVED, Bound, ExprChecker, suggest
from vdsl.lang.particles import structure as particle_structure
from vdsl.lang.scene import SETTINGS, Volume
from vdsl.model.scene import FALLOFF_POWER, Camera, Light, RenderSettings
from vdsl.lang.signatures import OPTIONAL, REQUIRED

__all__ = ["check", "Checked", "Bound", "describe", "parse_define"]


class Checked:
    def __init__(self, program: ast.Program, params, decls, ex: ExprChecker, volumes, lights,
                 camera, render):
        self.filename = program.filename
        self.source = program.source
        self.program = program
        self.params: dict[str, float] = params
        self.decls: dict[str, ast.Decl] = decls
        self.kinds: dict[str, str] = {n: d.kind for n, d in decls.items()}
        self.volumes: list[Volume] = volumes
        self.lights: list[Light] = lights
        self.camera: Camera | None = camera
        self.render: RenderSettings = render
        self._ex = ex
        self.particles: dict = {}

    def kind(self, expr) -> str:
        return self._ex.kinds[id(expr)]

    def bound(self, call) -> Bound:
        return self._ex.bound[id(call)]

    def const(self, expr):
        try:
            return self._ex.const(expr)
        except (NotConstant, BadConstant) as e:
            raise VolKindError(e.why, e.node.span).located(self.filename, self.source) from None

    def resolve(self, name) -> tuple:
        return self._ex.resolved[id(name)]


@contextmanager
def _deep_enough():
    # Expressions are capped at parse.MAX_DEPTH levels; the checker recurses a few frames per
    # level, which can pass Python's default limit of 1000.
    old = sys.getrecursionlimit()
    sys.setrecursionlimit(max(old, 5000))
    try:
        yield
    finally:
        sys.setrecursionlimit(old)


def check(program: ast.Program, overrides: dict[str, float] | None = None) -> Checked:
    with _deep_enough():
        return _Check(program, overrides or {}).run()


def _names_in(expr):
    """Every Name node under expr (iteratively), including called names."""
    stack = [expr]
    while stack:
        e = stack.pop()
        if isinstance(e, ast.Name):
            yield e
        elif isinstance(e, (ast.Deg, ast.Unary)):
            stack.append(e.operand)
        elif isinstance(e, ast.Binary):
            stack += [e.left, e.right]
        elif isinstance(e, ast.Vector):
            stack += list(e.items)
        elif isinstance(e, ast.Member):
            stack.append(e.target)
        elif isinstance(e, ast.Index):
            stack += [e.target, e.index]
        elif isinstance(e, ast.Call):
            stack.append(e.callee)
            stack += [a.value for a in e.args]


def _order(names: list[str], deps: dict[str, list[str]]):
    """(post-order of the dependency graph, cycles found) -- iterative DFS."""
    state: dict[str, int] = {}
    post: list[str] = []
    cycles: list[list[str]] = []
    for root in names:
        if root in state:
            continue
        state[root] = 1
        stack = [(root, iter(deps[root]))]
        path = [root]
        while stack:
            node, it = stack[-1]
            nxt = next(it, None)
            if nxt is None:
                state[node] = 2
                post.append(node)
                stack.pop()
                path.pop()
            elif nxt not in state:
                state[nxt] = 1
                stack.append((nxt, iter(deps[nxt])))
                path.append(nxt)
            elif state[nxt] == 1:
                cycles.append(path[path.index(nxt):] + [nxt])
    return post, cycles


class _Check:
    def __init__(self, program: ast.Program, overrides: dict):
        self.p = program
        self.overrides = overrides
        self.errors: list[VolError] = []
        self.params: dict[str, float] = {}
        self.param_defs: dict[str, ast.Param] = {}
        self.decls: dict[str, ast.Decl] = {}
        self.pdecls: dict[str, ast.ParticlesDecl] = {}

    def err(self, e: VolError) -> None:
        self.errors.append(e)

    def run(self) -> Checked:
        override_errors = self._check_overrides()
        self._collect_names()
        ex = self.ex = ExprChecker({n: d.kind for n, d in self.decls.items()}, self.params)
        ex.particle_names = set(self.pdecls)
        # vdb("file.vdb") paths: relative to the script's folder (or the current one)
        ex.base_dir = Path(self.p.filename).parent if Path(self.p.filename).is_file() else None
        self._fold_params()
        self._check_decls()
        particles = self._check_particles()
        scene = self._check_scene()
        for e in self.errors:
            e.located(self.p.filename, self.p.source)
        errors = self.errors + override_errors
        if errors:
            raise combine(errors)
        out = Checked(self.p, dict(self.params), self.decls, ex, *scene)
        out.particles = particles
        return out

    # ---- names -----------------------------------------------------------------------------
    def _check_overrides(self) -> list[VolError]:
        declared = {i.name for i in self.p.items if isinstance(i, ast.Param)} | {"frame"}
        out = []
        for name, value in self.overrides.items():
            if name not in declared:
                out.append(VolNameError(f"-D {name}: the script has no param '{name}'"
                                        f"{suggest(name, declared)}", filename="<command line>"))
                continue
            try:
                v = float(value)
            except (TypeError, ValueError):
                v = math.nan
            if isinstance(value, bool) or not math.isfinite(v):
                out.append(VolValueError(f"-D {name}: the value must be a finite number, "
                                         f"got {value!r}", filename="<command line>"))
        return out

    def _collect_names(self) -> None:
        seen: dict[str, Span] = {}
        for item in self.p.items:
            if not isinstance(item, (ast.Param, ast.Decl, ast.ParticlesDecl)):
                continue
            n = item.name
            if n in RESERVED:
                what = "a built-in form" if n not in ("x", "identity", "true", "false") else \
                    "predeclared"
                self.err(VolNameError(f"'{n}' is {what} and cannot be redeclared", item.name_span))
                continue
            if n in seen:
                self.err(VolNameError(f"'{n}' is already declared (line {seen[n].line})",
                                      item.name_span))
                continue
            seen[n] = item.span
            if isinstance(item, ast.Param):
                self.param_defs[n] = item
            elif isinstance(item, ast.ParticlesDecl):
                self.pdecls[n] = item
            else:
                self.decls[n] = item
        for n in self.param_defs:
            self.params[n] = 0.0          # placeholder until folded (also for failed ones)
        self.params.setdefault("frame", 0.0)

    def _fold_params(self) -> None:
        names = list(self.param_defs)
        deps = {n: [m.id for m in _names_in(self.param_defs[n].value) if m.id in self.param_defs]
                for n in names}
        post, cycles = _order(names, deps)
        bad = self._report_cycles(cycles, self.param_defs, "param")
        for n in post:
            p = self.param_defs[n]
            if n not in bad:
                try:
                    k = self.ex.infer(p.value)
                    if not K.accepts("scalar", k):
                        raise VolKindError(f"param '{n}' must be a number, got {k}", p.value.span)
                    try:
                        self.params[n] = self.ex.const(p.value)
                    except NotConstant as nc:
                        raise VolKindError(f"param '{n}' must be a constant: {nc.why}",
                                           nc.node.span) from None
                    except BadConstant as bc:
                        raise VolValueError(f"param '{n}': {bc.why}", bc.node.span) from None
                except VolError as e:
                    self.err(e)
            if n in self.overrides:
                try:
                    self.params[n] = float(self.overrides[n])
                except (TypeError, ValueError):
                    pass
        if "frame" in self.overrides and "frame" not in self.param_defs:
            try:
                self.params["frame"] = float(self.overrides["frame"])
            except (TypeError, ValueError):
                pass

    def _report_cycles(self, cycles, defs, what: str) -> set[str]:
        bad: set[str] = set()
        order = list(defs)
        for cyc in cycles:
            members = set(cyc)
            if members & bad:
                bad |= members
                continue
            bad |= members
            first = min(cyc[:-1], key=order.index)
            i = cyc.index(first)
            path = cyc[i:-1] + cyc[:i] + [first]
            if len(path) == 2:
                msg = f"{what} '{first}' is defined in terms of itself"
            else:
                msg = f"cyclic definition: {' -> '.join(path)}"
            self.err(VolError(msg, defs[first].name_span))
        return bad

    # ---- declarations ----------------------------------------------------------------------
    def _check_decls(self) -> None:
        names = list(self.decls)
        deps = {n: [m.id for m in _names_in(self.decls[n].value) if m.id in self.decls]
                for n in names}
        _, cycles = _order(names, deps)
        bad = self._report_cycles(cycles, self.decls, "declaration")
        for n, d in self.decls.items():
            if n in bad:
                continue
            try:
                k = self.ex.infer(d.value)
                if not K.accepts(d.kind, k):
                    raise self._decl_mismatch(d, k)
            except VolError as e:
                self.err(e)

    def _decl_mismatch(self, d: ast.Decl, k: str) -> VolError:
        if d.kind == "sdf" and k == "scalar":
            why = self.ex.demoted.get(id(d.value))
            if why is not None:
                return VolKindError(f"'{d.name}' is declared sdf but its value is a scalar: "
                                    f"{why[0]}; use redistance(...) to compute distances or "
                                    "as_sdf(...) to assert them", why[1])
            return VolKindError(f"'{d.name}' is declared sdf but its value is a scalar; a scalar "
                                "is never accepted as an sdf: use redistance(...) or as_sdf(...)",
                                d.value.span)
        return VolKindError(f"'{d.name}' is declared {d.kind} but its value is {_a(k)}",
                            d.value.span)

    # ---- particles -------------------------------------------------------------------------
    def _check_particles(self) -> dict:
        defs = {}
        for n, d in self.pdecls.items():
            try:
                defs[n] = particle_structure(d, self.ex, self.pdecls)
            except VolError as e:
                self.err(e)
        deps = {n: [d.guides] if d.guides in defs else [] for n, d in defs.items()}
        _, cycles = _order(list(defs), deps)
        bad = self._report_cycles(cycles, {n: self.pdecls[n] for n in defs}, "particles")
        return {n: d for n, d in defs.items() if n not in bad}

    # ---- scene -----------------------------------------------------------------------------
    def _settings(self, b: ast.Block):
        table = {p.name: p for p in SETTINGS[b.type]}
        label = f"{b.type} '{b.name}'" if b.name else b.type
        values, spans = {}, {}
        for s in b.settings:
            p = table.get(s.name)
            if p is None:
                self.err(VolNameError(f"unknown {b.type} setting '{s.name}'"
                                      f"{suggest(s.name, table)}", s.name_span))
                continue
            if s.name in spans:
                self.err(VolError(f"{label}: '{s.name}' is set twice", s.name_span))
                continue
            spans[s.name] = s.span
            try:
                values[s.name] = self.ex.value(p, s.value, f"{b.type} setting '{s.name}'")
            except VolError as e:
                self.err(e)
                values[s.name] = None
        ok = all(v is not None or table[n].default is OPTIONAL for n, v in values.items())
        for p in SETTINGS[b.type]:
            if p.name not in spans:
                if p.default is REQUIRED:
                    self.err(VolError(f"{label} needs a '{p.name}' setting",
                                      b.name_span or b.span))
                    ok = False
                else:
                    values[p.name] = self.ex.default(p)
        return values, spans, ok

    def _check_scene(self):
        volumes, lights = [], []
        cameras, renders = [], []
        seen: dict[tuple[str, str], ast.Block] = {}
        for b in self.p.items:
            if not isinstance(b, ast.Block):
                continue
            key = (b.type, b.name or "")
            if b.type in ("volume", "light") and key in seen:
                self.err(VolNameError(f"{b.type} '{b.name}' is already defined "
                                      f"(line {seen[key].span.line})", b.name_span or b.span))
            seen.setdefault(key, b)
            {"volume": volumes, "light": lights, "camera": cameras, "render": renders}[b.type].append(b)
        for extra, what in ((cameras[1:], "camera"), (renders[1:], "render")):
            for b in extra:
                first = cameras[0] if what == "camera" else renders[0]
                self.err(VolError(f"only one {what} block is allowed (the first is at line "
                                  f"{first.span.line})", b.span))
        render = self._render(renders[0]) if renders else RenderSettings()
        camera = self._camera(cameras[0], render) if cameras else None
        vols = [v for v in (self._volume(b) for b in volumes) if v is not None]
        lits = [v for v in (self._light(b) for b in lights) if v is not None]
        return vols, lits, camera, render

    def _volume(self, b):
        v, spans, ok = self._settings(b)
        if not ok:
            return None
        dens = v["density"]
        if self.ex.is_const(dens) and self.ex.const(dens) < 0:
            self.err(VolValueError(f"volume setting 'density' must be >= 0, got "
                                   f"{self.ex.const(dens):g}", dens.span))
        return Volume(b.name, dens, v["color"], v["emission"], v["bounds"], b.span, spans)

    def _light(self, b):
        v, spans, ok = self._settings(b)
        if not ok:
            return None
        if any(c < 0 for c in v["color"]):
            self.err(VolValueError("light setting 'color' must have components >= 0",
                                   spans.get("color", b.span)))
        return Light(v["position"], v["color"], v["shadow"], falloff=FALLOFF_POWER[v["falloff"]], name=b.name,
                     span=b.span, spans=spans)

    def _camera(self, b, render: RenderSettings):
        v, spans, ok = self._settings(b)
        if not ok:
            return None
        if not v["far"] > v["near"]:
            self.err(VolValueError(f"camera setting 'far' must be greater than near "
                                   f"({v['near']:g}), got {v['far']:g}",
                                   spans.get("far", spans.get("near", b.span))))
        view = tuple(a - e for a, e in zip(v["look_at"], v["eye"]))
        if not any(view):
            self.err(VolValueError("camera 'look_at' must differ from 'eye'",
                                   spans.get("look_at", b.span)))
        else:
            up = v["up"]
            cr = (view[1] * up[2] - view[2] * up[1], view[2] * up[0] - view[0] * up[2],
                  view[0] * up[1] - view[1] * up[0])
            norm = math.sqrt(sum(c * c for c in view)) * math.sqrt(sum(c * c for c in up))
            if math.sqrt(sum(c * c for c in cr)) <= 1e-9 * norm:
                self.err(VolValueError("camera 'up' must not be parallel to the view direction "
                                       "(look_at - eye)", spans.get("up", b.span)))
        aspect = v["aspect"] if v["aspect"] is not None else render.width / render.height
        return Camera(eye=v["eye"], look_at=v["look_at"], up=v["up"], fov=v["fov"], aspect=aspect,
                      near=v["near"], far=v["far"], name=b.name, span=b.span, spans=spans)

    def _render(self, b) -> RenderSettings:
        v, spans, ok = self._settings(b)
        d = RenderSettings()
        get = {k: (val if val is not None or k in ("precision", "shadow_step") else getattr(d, k))
               for k, val in v.items()}
        return RenderSettings(span=b.span, spans=spans, **get)


def _a(kind: str) -> str:
    return f"an {kind}" if kind[0] in "aeiou" else f"a {kind}"


def describe(checked: Checked) -> list[tuple[str, str]]:
    out = []
    for item in checked.program.items:
        if isinstance(item, ast.Param):
            out.append((item.name, "param"))
        elif isinstance(item, ast.Decl):
            out.append((item.name, item.kind))
        elif isinstance(item, ast.ParticlesDecl):
            out.append((item.name, "particles"))
        else:
            out.append((item.name or item.type, item.type))
    return out


_DEFINE = re.compile(r"\s*([A-Za-z_][A-Za-z_0-9]*)\s*=\s*(\S.*?)\s*$")


def parse_define(text: str) -> tuple[str, float]:
    """`NAME=VALUE` from `-D`: VALUE a finite number, optionally followed by `deg`."""
    src = str(text)
    m = _DEFINE.match(src)
    if m is None:
        raise VolError("expected -D NAME=VALUE, e.g. -D gamma=1.2", Span(1, 1),
                       "<command line>", src)
    name, raw = m.group(1), m.group(2)
    scale = 1.0
    if raw.endswith("deg"):
        raw, scale = raw[:-3].strip(), math.pi / 180
    try:
        value = float(raw) * scale
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        col = m.start(2) + 1
        raise VolValueError(f"-D {name}: expected a finite number, got '{m.group(2)}'",
                            Span(1, col, 1, col + len(m.group(2))), "<command line>", src)
    return name, value
