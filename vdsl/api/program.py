"""The Python API's program: a checked script, its lowered fields and their compiled forms.

`load`/`loads` parse and check; `Program.field(name, backend)` lowers, differentiates,
simplifies and compiles one field once per (program, field, backend, precision), cached in
memory here and, for C and OpenCL, on disk by the build layers.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vdsl.backends import BACKENDS, compile_fields
from vdsl.backends.field import Field
from vdsl.backends.base import PRECISIONS
from vdsl.codegen.emit import FieldIR
from vdsl.codegen.text import SymbolError, field_name, is_c_identifier
from vdsl.core.errors import VolError, VolNameError
from vdsl.ir.diff import gradient, jacobian
from vdsl.lowering.lower import Lowerer
from vdsl.ir.node import count_nodes
from vdsl.ir.simplify import simplifier, simplify



_compiled: dict[tuple, object] = {}


@dataclass(frozen=True)
class FieldStats:
    name: str
    kind: str
    nodes: int
    nodes_simplified: int
    grad_nodes: int | None            # gradient DAG, primal included, before simplification
    grad_nodes_simplified: int | None


class Program:
    def __init__(self, checked, stamper=None, particle_tables=None):
        self.checked = checked
        self.filename = checked.filename
        self.source = checked.source
        self.params = dict(checked.params)
        self._lowerer = Lowerer(checked, stamper=stamper)
        if stamper is not None:   # the grid runtime is here: meepzoid() fields use it too
            from vdsl.scene.meepzoids import meepzoider
            self._lowerer.meepzoider = meepzoider
        self._ir: dict[str, FieldIR] = {}
        self._values: dict[str, tuple] = {}
        self._stats: dict[str, FieldStats] = {}
        h = hashlib.sha256(self.source.encode())
        h.update(repr(sorted(self.params.items())).encode())
        self.key = h.hexdigest()[:16]
        self._particle_tables = dict(particle_tables or {})
        self._particle_sets: dict = {}
        self._node_fns: dict = {}
        if getattr(checked, "particles", None):
            self._particle_set("numpy")      # binds children declarations: errors at load
            self._lowerer.particle_table = lambda name: self._particle_set("numpy").table(name, None)

    # ---- particles (docs/particles.md) ---------------------------------------------------
    def _particle_set(self, backend: str):
        ps = self._particle_sets.get(backend)
        if ps is None:
            from vdsl.particles.build import Particles
            precision = "float64" if backend == "numpy" else "float32"
            ps = Particles(self.checked, self._particle_tables,
                           lambda node: self._node_fn(node, backend, precision),
                           lambda name, pts: self.field(name, backend, precision)(pts))
            self._particle_sets[backend] = ps
        return ps

    def _node_fn(self, node, backend: str, precision: str):
        """A compiled expression the children methods evaluate (f, grad f, cpt/inpt of f)."""
        key = (id(node), backend, precision)
        fn = self._node_fns.get(key)
        if fn is None:
            v = self._lowerer.value(node)
            name = f"particles_aux{len(self._node_fns)}"
            fir = FieldIR(name, v.kind, tuple(simplify(v.comps, simplifier())), None)
            exe = compile_fields([fir], backend, precision)
            ncomp = len(fir.value)

            def fn(points, exe=exe, name=name, ncomp=ncomp):
                out = np.asarray(exe.run(f"vdsl_{name}", np.ascontiguousarray(points, dtype=np.float64)),
                                 dtype=np.float64)
                return out[:, 0] if ncomp == 1 else out
            self._node_fns[key] = fn
        return fn

    @property
    def particle_names(self) -> list[str]:
        return list(getattr(self.checked, "particles", {}) or {})

    def particles(self, name: str, backend: str = "numpy", chunk: int | None = None) -> dict:
        """The attributes of a `particles` declaration as NumPy arrays: position (N, 3), radius,
        color (N, 3), velocity (N, 3), age, id (int64), and the rest. Children are computed on
        first use (implicit functions by `backend`; `chunk`: guides per batch, which never
        changes the result)."""
        if name not in self.particle_names:
            import difflib
            near = difflib.get_close_matches(name, self.particle_names, n=1)
            hint = f"; did you mean '{near[0]}'?" if near else ""
            raise VolNameError(f"no particles named '{name}'{hint}", None, "<api>")
        t = self._particle_set(backend).table(name, chunk)
        return {k: v.copy() for k, v in t.items()}

    def particle_summary(self, name: str) -> str:
        """'N points: attr (kind), ...' without computing children (for vdslc check)."""
        ps = self._particle_set("numpy")
        kinds = ps.kinds.get(name, {})
        return f"particles  {ps.count(name)} points: " + ", ".join(kinds)

    @property
    def kinds(self) -> dict[str, str]:
        return dict(self.checked.kinds)

    def export_vdb(self, path, fields=None, **options) -> list[str]:
        """Write fields as OpenVDB grids (vdsl/api/export.py: voxel, bounds, compression,
        half_width); returns the names written."""
        from vdsl.api.export import export_vdb
        return export_vdb(self, path, fields, **options)

    def _require(self, name: str):
        if name not in self.checked.decls:
            import difflib
            near = difflib.get_close_matches(name, list(self.checked.decls), n=1)
            hint = f"; did you mean '{near[0]}'?" if near else ""
            raise VolNameError(f"no field named '{name}'{hint}", None, "<command line>")

    @classmethod
    def from_fields(cls, fields: dict, filename: str = "<ir>", source: str = "") -> "Program":
        """A program made of already-lowered fields (e.g. an imported .vm file). Each name must
        make `vdsl_<name>` a C identifier (codegen/text.field_name makes one from any text)."""
        for name in fields:
            if not (isinstance(name, str) and is_c_identifier(f"vdsl_{name}")):
                raise VolNameError(f"{name!r} cannot name a field: use letters, digits and '_' "
                                   f"(e.g. {field_name(name)!r})", None, filename, source or None)
        self = cls.__new__(cls)
        self.checked = _Prelowered(filename, source, fields)
        self.filename, self.source, self.params = filename, source, {}
        self._lowerer = self.checked
        self._ir, self._values, self._stats = {}, {}, {}
        self.key = hashlib.sha256(source.encode() + filename.encode()).hexdigest()[:16]
        return self

    def lowered(self, name: str):
        self._require(name)
        return self._lowerer.field(name)

    def ir(self, name: str) -> FieldIR:
        """The field's simplified components and symbolic gradient (None for colour/matrix)."""
        if name in self._ir:
            return self._ir[name]
        v = self.lowered(name)
        rw = simplifier()
        value = self._value(name)
        grad_raw = None
        if v.kind in ("scalar", "sdf"):
            grad_raw = gradient(value[0])
        elif v.kind == "vector":
            grad_raw = jacobian(value)
        grad = tuple(simplify(grad_raw, rw)) if grad_raw is not None else None
        fir = FieldIR(name, v.kind, value, grad)
        self._ir[name] = fir
        self._stats[name] = FieldStats(
            name, v.kind, count_nodes(v.comps), count_nodes(value),
            count_nodes(list(value) + list(grad_raw)) if grad_raw is not None else None,
            count_nodes(list(value) + list(grad)) if grad is not None else None)
        return fir

    def _value(self, name: str) -> tuple:
        """The simplified components alone: compiling f(points) need not wait for grad f
        (Prospero: the gradient and its simplification are ~1.3 s of a ~4 s cold compile)."""
        hit = self._values.get(name)
        if hit is None:
            hit = self._values[name] = tuple(simplify(self.lowered(name).comps, simplifier()))
        return hit

    def stats(self, name: str) -> FieldStats:
        self.ir(name)
        return self._stats[name]

    def field(self, name: str, backend: str = "llvm", precision: str = "float32") -> "Field":
        if backend not in BACKENDS:
            raise ValueError(f"unknown backend {backend!r}; choose one of {', '.join(BACKENDS)}")
        if precision not in PRECISIONS:
            raise ValueError(f"unknown precision {precision!r}; choose float32 or float64")
        kind = self.lowered(name).kind

        def compiled(which: str):
            """The value and the gradient entries compile separately, on first use (and the
            gradient is derived only then)."""
            key = (self.key, name, backend, precision, which)
            exe = _compiled.get(key)
            if exe is None:
                if which == "value":
                    part = FieldIR(name, kind, self._value(name), None)
                else:
                    grad = self.ir(name).grad
                    part = FieldIR(f"{name}_grad", "vector" if len(grad) == 3 else "matrix", grad, None)
                try:
                    exe = _compiled[key] = compile_fields([part], backend, precision)
                except SymbolError as exc:
                    raise self._symbol_error(exc, name) from None
            return exe

        return Field(lambda: self.ir(name), compiled, precision, name=name, kind=kind)

    def emit(self, target: str = "c", field: str | None = None, precision: str = "float32") -> str:
        """Source text of the fields (or the scene's kernels); the script's path and names
        reach it only as safe text (codegen/text.py)."""
        if field is None and getattr(self.checked, "volumes", None):
            return self.emit_scene(target, precision)
        names = [field] if field else list(self.checked.decls)
        firs = [self.ir(n) for n in names]
        try:
            return self._emit_fields(firs, target, precision)
        except SymbolError as exc:
            raise self._symbol_error(exc, exc.field) from None

    def _symbol_error(self, exc: SymbolError, name: str | None) -> VolNameError:
        """A name the generated code cannot take, at its declaration where the script has one."""
        decl = self.checked.decls.get(name) if name else None
        return VolNameError(str(exc), getattr(decl, "name_span", None), self.filename, self.source or None)

    def _emit_fields(self, firs, target: str, precision: str) -> str:
        from vdsl.codegen.emit import emit_header, emit_source
        from vdsl.codegen.llvm import emit_llvm
        if target == "c":
            return emit_source(firs, "c", precision, banner=self.filename)
        if target == "h":
            return emit_header(firs, precision)
        if target == "opencl":
            return emit_source(firs, "opencl", precision, banner=self.filename)
        if target == "llvm":
            return emit_llvm(firs, precision)
        raise ValueError(f"unknown target {target!r}; choose c, opencl or llvm")


    def emit_scene(self, target: str = "c", precision: str = "float32") -> str:
        """The scene's kernels: the prelude the marcher (runtime_c/march.c) is compiled with, for
        C and OpenCL; for LLVM, the volumes' density/colour/emission entries."""
        from vdsl.scene.frame import frame_volumes
        from vdsl.scene.prelude import prelude
        if target in ("c", "opencl"):
            text, _ = prelude(self, target, precision)
            main = '#include "march.c"' if target == "c" else '#include "march.cl"'
            return (text + f"\n/* Compile with -I runtime_c{' -I kernels' if target == 'opencl' else ''}: */\n"
                    f"{main}\n")
        if target == "llvm":
            from vdsl.codegen.llvm import emit_llvm
            firs = []
            for i, (d, c, e) in enumerate(frame_volumes(self)[0]):
                firs.append(FieldIR(f"vol{i}_density", "scalar", d.comps, None))
                firs.append(FieldIR(f"vol{i}_color", "color", c.comps, None))
                if e is not None:
                    firs.append(FieldIR(f"vol{i}_emission", "color", e.comps, None))
            return emit_llvm(firs, precision)
        raise ValueError(f"unknown target {target!r}; choose c, opencl or llvm")


class _Prelowered:
    """Stands in for a checked script and its lowerer when fields arrive already lowered."""

    def __init__(self, filename, source, fields):
        self.filename, self.source, self.params = filename, source, {}
        self._fields = dict(fields)
        self.decls = {n: None for n in fields}
        self.kinds = {n: v.kind for n, v in fields.items()}

    def field(self, name):
        return self._fields[name]


def loads(text: str, name: str = "<string>", particles=None, base_dir=None, **params) -> Program:
    """A checked program. `particles`: {name: {attribute: array}} for the script's
    `particles NAME = external()` declarations (docs/particles.md); a number there is the
    override of a param named 'particles', as before. `base_dir`: where read("...") paths are
    relative to (default: the script's folder when `name` is a file, else the current one)."""
    from vdsl.lang.check import check
    from vdsl.lang.parse import parse
    if particles is not None and not hasattr(particles, "items"):
        params["particles"], particles = particles, None
    checked = check(parse(text, filename=name), overrides={k: float(v) for k, v in params.items()})
    from vdsl.scene.stamping import stamper
    tables = None
    if checked.particles or particles:
        from vdsl.particles.build import load_sources
        if base_dir is None:
            base_dir = Path(name).parent if Path(name).is_file() else Path.cwd()
        tables = load_sources(checked, particles, Path(base_dir))
    return Program(checked, stamper=stamper, particle_tables=tables)


def load(path, particles=None, **params) -> Program:
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise VolError(f"cannot read {p}: {exc.strerror or exc}", None, str(p)) from None
    except UnicodeDecodeError:
        raise VolError(f"{p} is not UTF-8 text", None, str(p)) from None
    return loads(text, name=str(path), particles=particles, base_dir=p.parent, **params)


def import_vm(path, name: str | None = None) -> Program:
    """A Program with one scalar field from a Prospero `.vm` file (lowering/vm.py), named after
    the file's stem (made an identifier: 'my-file.vm' gives 'my_file') unless `name` is given,
    positive inside."""
    from vdsl.lowering.vm import read_vm
    fname, field, text = read_vm(path, name if name is not None else field_name(Path(path).stem))
    return Program.from_fields({fname: field}, filename=str(path), source=text)
