"""vdsl: a compiler for volumetric fields (see README.md and docs/)."""
from __future__ import annotations

from vdsl.core.errors import (InternalError, VolError, VolKindError, VolNameError, VolRenderError,
                     VolSyntaxError, VolValueError)
from vdsl.api.program import Field, Program, load, loads

__version__ = "0.1.0"
__all__ = ["load", "loads", "Program", "Field", "VolError", "VolSyntaxError", "VolKindError",
           "VolNameError", "VolValueError", "VolRenderError", "InternalError", "render", "render_sequence", "import_vm",
           "export_vdb", "read_vdb"]


def render(prog, **kw):
    from vdsl.rendering.frame import render as _render
    return _render(prog, **kw)


def render_sequence(path_or_text, frames, output_pattern, **kw):
    """Render frames of a script to files, on a Dask cluster or in process (docs/distributed.md)."""
    from vdsl.rendering.sequence import render_sequence as _render_sequence
    return _render_sequence(path_or_text, frames, output_pattern, **kw)


def export_vdb(prog, path, fields=None, **options):
    """Write a program's fields as OpenVDB grids (docs/interop.md); returns the names."""
    from vdsl.api.export import export_vdb as _export
    return _export(prog, path, fields, **options)


def read_vdb(path, grid=None):
    """The grids of an OpenVDB file (vdsl.formats.vdb.VdbGrid), or the one named `grid`."""
    from vdsl.formats.vdb import read_vdb as _read
    return _read(path, grid)


def import_vm(path):
    from vdsl.api.program import import_vm as _import
    return _import(path)
