"""stamp(f, grid=..., bounds=..., blend=..., interp=N, fd_order=N): algorithm 3 of seed 4.6.

Lowering calls `stamper`: it lowers f, compiles it with the C backend, stamps it into a grid
of the requested kind through the grid runtime (only blocks overlapping the bounds are
visited), and returns the gridded field: one `gridsample` node per component, whose
derivative is the finite-difference gradient of order fd_order. Grids are cached per
(field, settings), so a program lowered twice stamps once.
"""
from __future__ import annotations

import math
import time
import warnings

from vdsl.core.errors import NOWHERE, VolRenderError
from vdsl.ir import build as B
from vdsl.ir import gridref
from vdsl.ir.evaluate import interval
from vdsl.ir.fieldvalue import FieldValue
from vdsl.ir.node import VARS
from vdsl.ir.simplify import simplify


class GridWarning(UserWarning):
    """A stamped field returned NaN, Inf or |v| > 1e30 somewhere; the grid stores the background
    (NaN) or +-1e30 instead (docs/stability.md)."""


_cache: dict[tuple, int] = {}
STAMP_SECONDS = [0.0]   # time spent stamping in this process (vdslc render --stats: "stamp")
BLEND_NAMES = {"add": "add", "replace": "replace", "max": "max", "min": "min", "alpha": "alpha"}


def _bounds(node, given):
    if given is not None:
        return tuple(given.lo), tuple(given.hi)
    from vdsl.scene.bounds import infer_bounds
    return infer_bounds(B.abs_(node))   # where the field can differ from the background 0


def _stamp_component(node, spec, lo, hi, blend, kind_label):
    from vdsl.backends.c import compile_c
    from vdsl.codegen.emit import FieldIR
    from vdsl.runtime.grid import Grid
    key = (id(node), spec, lo, hi, blend)
    if key in _cache:
        return _cache[key]
    voxel = float(spec.voxel)
    shape = [max(1, int(math.ceil((h - l) / voxel - 1e-9))) for l, h in zip(lo, hi)]
    kind = "dense" if spec.kind == "dense" else ("sparse2" if spec.levels == 2 else "sparse1")
    grid = Grid(shape, kind, block=spec.block if kind != "dense" else 8, background=0.0,
                voxel_size=voxel, origin=lo)
    exe = compile_c([FieldIR("stamp", "scalar", (node,), None)], "float32")

    tally = {"calls": 0, "decided": 0}

    def bounds_over(blo, bhi):
        # Interval bounds of the field's IR over a region of blocks: where they pin the field
        # to one constant that leaves the background unchanged, the stamper skips the region.
        # The bounds are computed in Python; once they have decided fewer than 1 in 8 of 64+
        # regions, they stop being asked (an unknown bound is always sound).
        if tally["calls"] >= 64 and tally["decided"] * 8 < tally["calls"]:
            return -math.inf, math.inf
        tally["calls"] += 1
        (ilo, ihi), = interval([node], blo[None, :].astype(float), bhi[None, :].astype(float))
        if ilo[0] == ihi[0]:
            tally["decided"] += 1
        return float(ilo[0]), float(ihi[0])

    from vdsl.runtime.grid import nonfinite_replaced
    replaced = nonfinite_replaced()
    t0 = time.perf_counter()
    grid.stamp(exe.address("vdsl_stamp"), (lo, hi), blend=BLEND_NAMES[blend.mode],
               alpha=blend.alpha if blend.alpha is not None else 0.5, interval=bounds_over)
    STAMP_SECONDS[0] += time.perf_counter() - t0
    replaced = nonfinite_replaced() - replaced
    if replaced:
        warnings.warn(f"stamp(): {replaced} grid value(s) were NaN, Inf or beyond +-1e30 and were "
                      f"stored as the background (NaN) or +-1e30", GridWarning, stacklevel=3)
    grid._exe = exe  # keep the stamped code alive with the grid
    data = grid.data
    vlo = float(min(0.0, data.min())) if data.size else 0.0
    vhi = float(max(0.0, data.max())) if data.size else 0.0
    gid = gridref.register(grid)
    _cache[key] = (gid, vlo, vhi)
    return _cache[key]


def stamper(lowerer, args) -> FieldValue:
    f = lowerer.value(args["f"])
    spec, blend = args["grid"], args["blend"]
    interp, fd_order = int(args["interp"]), int(args["fd_order"])
    comps = []
    for c in simplify(list(f.comps)):
        b = _bounds(c, args.get("bounds"))
        if b is None:
            raise VolRenderError("stamp(): the field can be non-zero arbitrarily far away; give "
                                 "bounds = aabb(lo, hi)", NOWHERE, lowerer.c.filename, lowerer.c.source)
        lo, hi = b
        gid, vlo, vhi = _stamp_component(c, spec, tuple(lo), tuple(hi), blend, f.kind)
        attr = (gid, interp, gridref.BOUNDARY["background"], fd_order, vlo, vhi, float(spec.voxel))
        comps.append(B.gridsample(*VARS, attr))
    kind = "color" if f.kind == "color" else "scalar"
    return FieldValue(kind, tuple(comps))

