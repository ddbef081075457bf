"""vdsl: a compiler for volumetric fields (see README.md and docs/)."""
from __future__ import annotations

from vdsl.core.errors import (InternalError, VolError, VolKindError, VolNameError, VolRenderError,
                     VolSyntaxError, VolValueError)
from vdsl.api.program import Field, Program, load, loads

__version__ = "0.1.0"
__all__ = ["load", "loads", "Program", "Field", "VolError", "VolSyntaxError", "VolKindError",
           "VolNameError", "VolValueError", "VolRenderError", "InternalError", "render", "render_sequence", "import_vm"]


def render(prog, **kw):
    from vdsl.rendering.frame import render as _render
    return _render(prog, **kw)


def render_sequence(path_or_text, frames, output_pattern, **kw):
    """Render frames of a script to files, on a Dask cluster or in process (docs/distributed.md)."""
    from vdsl.rendering.sequence import render_sequence as _render_sequence
    return _render_sequence(path_or_text, frames, output_pattern, **kw)


def import_vm(path):
    from vdsl.api.program import import_vm as _import
    return _import(path)
