"""`particles` declarations -> attribute tables (dicts of NumPy arrays).

    load_sources(checked, given, base_dir) -> {name: table}     files and Python arrays, read
        when the script is loaded; a bad file is a VolError at the script's read(...) call
    Particles(checked, tables, compile_node, field_at)           binds every children
        declaration (kinds, at load) and builds a table on first use, in guide chunks
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from vdsl.core.errors import VolError, VolNameError, VolValueError, combine
from vdsl.formats.particles import ParticleFileError, from_arrays, read_particles
from vdsl.lang.particles import ChildrenSpec, bind
from vdsl.particles import methods as M
from vdsl.particles.expr import Env, evaluate
from vdsl.particles.random import Stream, uniform


def kinds_of(table: dict) -> dict[str, str]:
    return {k: "color" if k == "color" else ("vector" if v.ndim == 2 else "scalar")
            for k, v in table.items()}


def load_sources(checked, given: dict | None, base_dir: Path) -> dict:
    given = dict(given or {})
    errors: list[VolError] = []
    out = {}
    for name in list(given):
        if name not in checked.particles or checked.particles[name].source == "children":
            what = ("is children(...), computed by the script" if name in checked.particles
                    else "is not declared")
            errors.append(VolNameError(f"particles={{'{name}': ...}}: '{name}' {what}; declare "
                                       f"'particles {name} = external()'", None, "<api>"))
            given.pop(name)
    for name, d in checked.particles.items():
        try:
            if name in given:
                out[name] = from_arrays(given[name], f"particles['{name}']")
            elif d.source == "external":
                raise VolValueError(f"particles '{name}' = external() needs its arrays: "
                                    f"vdsl.loads(text, particles={{'{name}': {{'position': ...}}}})",
                                    d.call.span)
            elif d.source == "file":
                p = Path(d.path)
                out[name] = read_particles(p if p.is_absolute() else base_dir / p)
        except ParticleFileError as e:
            errors.append(VolValueError(str(e), d.call.span))
        except VolError as e:
            errors.append(e)
    for e in errors:
        if e.filename != "<api>":
            e.located(checked.filename, checked.source)
    if errors:
        raise combine(errors)
    return out


_METHOD_FNS = {"box_fill": M.box_fill, "sphere_fill": M.sphere_fill,
               "sphere_surface": M.sphere_surface, "curve": M.curve, "levy_flight": M.levy_flight,
               "directed_walk": M.directed_walk}


class Particles:
    def __init__(self, checked, tables: dict, compile_node, field_at):
        self.checked = checked
        self.tables = dict(tables)
        self.compile_node = compile_node      # AST node of the main checker -> f(points)
        self.field_at = field_at              # (declared field name, points) -> values
        self.specs: dict[str, ChildrenSpec] = {}
        self.kinds = {n: kinds_of(t) for n, t in tables.items()}
        errors = []
        for name in self._order():
            d = checked.particles[name]
            if d.source != "children":
                continue
            if d.guides not in self.kinds:
                continue                      # its guides failed: reported there
            try:
                spec = bind(d, self.kinds[d.guides], checked.kinds, checked.params, checked._ex)
            except VolError as e:
                errors.append(e.located(checked.filename, checked.source))
                continue
            self.specs[name] = spec
            self.kinds[name] = spec.kinds
        if errors:
            raise combine(errors)

    def _order(self):
        seen, out = set(), []
        defs = self.checked.particles

        def visit(n):
            if n in seen or n not in defs:
                return
            seen.add(n)
            if defs[n].guides:
                visit(defs[n].guides)
            out.append(n)
        for n in defs:
            visit(n)
        return out

    def count(self, name: str) -> int:
        if name in self.tables:
            return len(self.tables[name]["position"])
        s = self.specs[name]
        return self.count(s.defn.guides) * s.count

    def table(self, name: str, chunk: int | None = None) -> dict:
        if name in self.tables and chunk is None:
            return self.tables[name]
        if name in self.tables:
            return self.tables[name]
        guides = self.table(self.specs[name].defn.guides)
        t = self._children(self.specs[name], guides, chunk)
        if chunk is None:
            self.tables[name] = t
        return t

    def _children(self, spec: ChildrenSpec, guides: dict, chunk: int | None) -> dict:
        G = len(guides["position"])
        C = spec.count
        step = chunk or max(1, (1 << 18) // max(C, 1))
        parts = [self._chunk(spec, {k: v[a:a + step] for k, v in guides.items()}, a)
                 for a in range(0, G, step)] or [self._chunk(spec, {k: v[:0] for k, v in guides.items()}, 0)]
        return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}

    def _fields(self, spec):
        out = {}
        for role, node in spec.fields.items():
            fn = self.compile_node(node)
            out[role] = fn
        return out

    def _chunk(self, spec: ChildrenSpec, g: dict, first_row: int) -> dict:
        d, C = spec.defn, spec.count
        G = len(g["position"])
        genv = Env(G, g, field=self.field_at)
        p = {}
        for name, v in spec.params.items():
            p[name] = evaluate(spec.guide_ex, v, genv) if not isinstance(v, (bool, int, float, str)) else v
        rng = Stream(g["id"], np.arange(C, dtype=np.uint64), d.seed)
        m = d.method
        try:
            if m in _METHOD_FNS:
                res = _METHOD_FNS[m](p, rng, C, None)
            elif m == "cauliflower":
                res = M.cauliflower(p, rng, C, None, p["clumps"], p["levels"])
            elif m == "random_walk":
                res = M.random_walk(p, rng, C, None, p["spherical"])
            else:
                fields = self._fields(spec)
                if m == "surface_walk":
                    res = M.surface_walk(p, rng, C, fields, g["position"])
                elif m == "fill_walk":
                    res = M.fill_walk(p, rng, C, fields, g["position"], p["outside"])
                else:
                    res = M.implicit_fill(p, rng, C, fields, g["position"], p["outside"])
        except M.NoRoom as e:
            raise VolValueError(f"implicit_fill: guide id {int(g['id'][e.guide_row])} found no "
                                f"point where the field is {'< 0' if p['outside'] else '> 0'} "
                                f"in {e.tries} tries within its radius", d.method_call.span
                                ).located(self.checked.filename, self.checked.source) from None
        n = G * C
        child = {k: np.repeat(v, C, axis=0) for k, v in g.items()}
        child["offset"] = res["offset"].reshape(n, 3)
        child["index"] = np.tile(np.arange(C, dtype=np.float64), G)
        for k in ("level", "bump", "arclength"):
            if k in res:
                child[k] = np.ascontiguousarray(res[k], dtype=np.float64).reshape(n)
        ids = np.repeat(g["id"], C)
        idx = np.tile(np.arange(C, dtype=np.uint64), G)

        def rand(k):
            return uniform(ids, idx, k, d.seed)
        env = Env(n, child, rand=rand, field=self.field_at)
        out = {k: v for k, v in child.items() if k in g}
        out["position"] = g["position"].repeat(C, axis=0) + child["offset"]
        if "bump" in res:
            out["radius"] = child["bump"]
        for k in ("level", "arclength"):
            if k in res:
                out[k] = child[k]
        for name, e in spec.attrs.items():
            v = evaluate(spec.child_ex, e, env)
            if not np.isfinite(v).all():
                bad = int(np.argmax(~np.isfinite(v).reshape(n, -1).all(axis=1)))
                raise VolValueError(f"children(): attribute '{name}' is not finite for child "
                                    f"{bad % C} of guide id {int(ids[bad])} ({v[bad]})", e.span
                                    ).located(self.checked.filename, self.checked.source)
            out[name] = v
        if not np.isfinite(out["position"]).all():
            bad = int(np.argmax(~np.isfinite(out["position"]).all(axis=1)))
            raise VolValueError(f"children(): {d.method} gives a non-finite position for child "
                                f"{bad % C} of guide id {int(ids[bad])}", d.method_call.span
                                if d.method_call is not None else d.call.span
                                ).located(self.checked.filename, self.checked.source)
        out["id"] = ids * np.int64(C) + idx.astype(np.int64)
        out["guide"] = np.repeat(np.arange(first_row, first_row + G, dtype=np.float64), C)
        order = ("position", "radius", "color", "velocity", "age", "id")
        return {k: out[k] for k in (*order, *sorted(set(out) - set(order)))}
