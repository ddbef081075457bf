"""vdsl: a compiler for volumetric fields (see README.md and docs/)."""
from __future__ import annotations

from .errors import (InternalError, VolError, VolKindError, VolNameError, VolRenderError,
                     VolSyntaxError, VolValueError)
from .program import Field, Program, load, loads

__version__ = "0.1.0"
__all__ = ["load", "loads", "Program", "Field", "VolError", "VolSyntaxError", "VolKindError",
           "VolNameError", "VolValueError", "VolRenderError", "InternalError", "render", "import_vm"]


def render(prog, **kw):
    from .renderer import render as _render
    return _render(prog, **kw)


def import_vm(path):
    from .ir.vm import import_vm as _import
    return _import(path)
