"""Gridded fields: stamp(f, grid=..., ...) lowered onto the grid runtime (filled in with runtime_c)."""
from __future__ import annotations

from .errors import VolError

stamper = None  # set once the grid runtime is wired in (see Lowerer.stamp)
