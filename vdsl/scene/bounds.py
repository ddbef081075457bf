"""Bounds inference: an AABB containing every point where a density can be positive.

Interval analysis of the density's IR (the primitive table's interval slot) over an octree:
start from a large cube, keep the cells whose upper bound is > 0, split them, repeat; the
answer is the union of the kept cells (conservative by construction, tight to a cell). If a
kept cell still touches the starting cube the density may be positive arbitrarily far away,
and the user is asked for `bounds`.
"""
from __future__ import annotations

import numpy as np

from vdsl.ir.evaluate import interval

START = 1.0e4        # half-size of the first cube: scenes beyond 10 km need explicit bounds
MAX_CELLS = 60_000   # cells kept per level before refinement stops (the bound stays sound)
LEVELS = 22          # 2e4 / 2^22 ~ 5e-3: tight to half a percent on unit-sized volumes


def infer_bounds(node, start: float = START):
    """(lo, hi) as tuples, or None when no finite bound exists. node: the density's IR root."""
    lo = np.full((1, 3), -start)
    size = 2 * start
    for _ in range(LEVELS):
        hi = lo + size
        (ilo, ihi), = interval([node], lo, hi)
        keep = ihi > 0
        if not np.any(keep):
            return ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))  # nothing is ever positive
        lo = lo[keep]
        touches = np.any(lo <= -start, axis=1) | np.any(lo + size >= start, axis=1)
        if np.any(touches) and size < start:
            return None
        if len(lo) * 8 > MAX_CELLS:
            break
        size /= 2
        offs = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], float) * size
        lo = (lo[:, None, :] + offs[None, :, :]).reshape(-1, 3)
    hi = lo + size
    return tuple(lo.min(axis=0).tolist()), tuple(hi.max(axis=0).tolist())
