"""Export a program's fields as OpenVDB grids (`vdslc export`, `Program.export_vdb`).

A field that is gridded already (stamp(...) or vdb(...) on a rectangular grid) is written as
its grid is; any other field is stamped first on a grid of `voxel` (default: stamp()'s 0.05)
over `bounds` (default: the box of the volume whose density it is, else the box interval
analysis proves, as stamp() infers it). sdf fields become narrow-band level sets (VDB's
sign: negative inside; background = half_width voxels in world units), scalar fields fog
volumes, vector and color fields Vec3S grids. Metadata: name, class, creator, and vdsl's
settings (script, field, kind, voxel, params).
"""
from __future__ import annotations

import math
from pathlib import Path

from vdsl.core.errors import NOWHERE, VolValueError
from vdsl.model import values as V

__all__ = ["export_vdb", "default_fields"]


def _located(prog, msg):
    return VolValueError(msg, NOWHERE, prog.filename, None)   # about the whole script


def _version() -> str:
    """The installed package's version (vdsl/__init__.py sits above this layer)."""
    try:
        from importlib.metadata import version
        return version("vdsl")
    except Exception:  # noqa: BLE001 - not installed: a source checkout
        return "(source)"


def default_fields(prog) -> list[str]:
    """The fields `vdslc export` writes without --field: every gridded field (stamp or vdb)
    and every field a volume's density names."""
    out = []
    for name in prog.checked.decls:
        if prog.checked.kinds[name] in ("matrix",):
            continue
        if _grids_of(prog, name) is not None:
            out.append(name)
    from vdsl.lang import ast
    for vol in getattr(prog.checked, "volumes", None) or ():
        d = vol.density
        if isinstance(d, ast.Name) and d.id in prog.checked.decls and d.id not in out:
            out.append(d.id)
    return out


def _grids_of(prog, name):
    """The Grids behind a field whose components are all gridsample nodes at the point."""
    from vdsl.ir import gridref
    from vdsl.ir.node import VARS
    v = prog._lowerer.field(name)
    grids = []
    for c in v.comps:
        if c.op == "select" and c.args[1].op == "gridsample":
            c = c.args[1]          # vdb(): the grid inside its box (lowering/library.py)
        if c.op != "gridsample" or tuple(c.args) != tuple(VARS):
            return None
        g = gridref.grid(c.attr[0])
        if g.frustum is not None:
            return None
        grids.append(g)
    return v.kind, grids


def _volume_bounds(prog, name):
    from vdsl.lang import ast
    for vol in getattr(prog.checked, "volumes", None) or ():
        d = vol.density
        if isinstance(d, ast.Name) and d.id == name and vol.bounds is not None:
            return tuple(vol.bounds.lo), tuple(vol.bounds.hi)
    return None


def _stamped(prog, name, voxel, bounds, band):
    from vdsl.ir import gridref
    from vdsl.ir.simplify import simplify
    from vdsl.scene.stamping import _bounds, _stamp_component
    v = prog._lowerer.field(name)
    spec = V.GridSpec("sparse", float(voxel), 8, 1)
    box = bounds or _volume_bounds(prog, name)
    grids = []
    for c in simplify(list(v.comps)):
        if box is not None:
            lo, hi = box
        else:
            if v.kind == "sdf":
                # a level set needs the inside and the band: where f + band > 0, padded
                from vdsl.ir import build as B
                from vdsl.scene.bounds import infer_bounds
                b = infer_bounds(B.add(c, float(band)))
                if b is not None:
                    b = (tuple(x - band for x in b[0]), tuple(x + band for x in b[1]))
            else:
                b = _bounds(c, None)
            if b is None:
                raise _located(prog, f"export: field '{name}' can be non-zero arbitrarily far "
                                     f"away; give --bounds (or bounds= in Python)")
            lo, hi = b
        lo, hi = tuple(float(x) for x in lo), tuple(float(x) for x in hi)
        # a whole number of voxels: every sample of the grid lies in the box and is stamped
        hi = tuple(l + max(1, math.ceil((h - l) / voxel - 1e-9)) * voxel for l, h in zip(lo, hi))
        if any(h <= l for l, h in zip(lo, hi)):
            raise _located(prog, f"export: field '{name}' has an empty box {lo}..{hi}; give "
                                 f"--bounds")
        gid, _lo, _hi = _stamp_component(c, spec, lo, hi, V.Blend("add"), v.kind)
        grids.append(gridref.grid(gid))
    return v.kind, grids


def export_vdb(prog, path, fields=None, *, voxel: float | None = None, bounds=None,
               compression: str = "blosc", half_width: float = 3.0) -> list[str]:
    """Write the named fields (default: default_fields) of `prog` to the VDB file `path`;
    returns the names written. bounds: ((x0, y0, z0), (x1, y1, z1)) for fields stamped here;
    voxel: their voxel size (gridded fields keep their own grids unless voxel or bounds is
    given)."""
    from vdsl.formats.vdb import VdbFileError, write_vdb
    from vdsl.runtime.vdbgrid import vdb_from_grids
    names = list(fields) if fields else default_fields(prog)
    if not names:
        raise _located(prog, "export: the script has no gridded field and no volume density; "
                             "name the fields to write with --field NAME")
    for n in names:
        prog._require(n)
    if voxel is not None and not voxel > 0:
        raise _located(prog, f"export: the voxel size must be > 0, got {voxel:g}")
    out = []
    for n in names:
        kind = prog.checked.kinds[n]
        if kind == "matrix":
            raise _located(prog, f"export: field '{n}' is a matrix; VDB grids hold scalars "
                                 f"and vectors")
        got = None if (voxel is not None or bounds is not None) else _grids_of(prog, n)
        if got is None:
            vox = voxel if voxel is not None else 0.05
            got = _stamped(prog, n, vox, bounds, half_width * vox)
        kind, grids = got
        h = grids[0].header
        meta = {"vdsl_script": Path(prog.filename).name, "vdsl_field": n, "vdsl_kind": kind,
                "vdsl_voxel": float(min(h.voxel_size[:])),
                "vdsl_params": ", ".join(f"{k}={v:g}" for k, v in sorted(prog.params.items()))}
        try:
            vg = vdb_from_grids(grids if len(grids) != 1 else grids[0], n,
                                level_set=(kind == "sdf"), half_width=half_width, metadata=meta)
        except VdbFileError as e:
            raise _located(prog, f"export: {e.message}") from None
        out.append(vg)
    try:
        write_vdb(path, out, compression=compression, creator=f"vdsl {_version()}")
    except VdbFileError as e:
        raise _located(prog, f"export: {e.message}") from None
    except OSError as e:
        raise _located(prog, f"export: cannot write {path}: {e.strerror or e}") from None
    return names
