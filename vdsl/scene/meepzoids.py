"""meepzoid(omega = W, grid = dense(voxel = ...), bounds = aabb(...), ...): seed 11.4.

Lowering calls `meepzoider`: it lowers W (a vector field: the seed's omega_1..3), compiles it
with the C backend in float64, samples it at the grid's nodes (lo + (i + 1/2) voxel), solves
grad X = exp(sum_k tau_k omega_k) with the chosen solver (vdsl/runtime/meepzoid.py), stores the
displacement D = X - x in three dense float32 Grids and returns X = x + D(x) as a vector field
of `gridsample` nodes. So f(X) composes like any transform and its gradient is the chain rule
through the grids' finite differences (order fd_order), as for stamp() fields, in every
backend. Outside the bounds the grids clamp to their edge values (D stays at the edge's
displacement, so X continues as a translate of x there). Solves are cached per settings.
"""
from __future__ import annotations

import math
import os
import time

import numpy as np

from vdsl.core.errors import NOWHERE, VolRenderError
from vdsl.ir import build as B
from vdsl.ir import gridref
from vdsl.ir.fieldvalue import FieldValue
from vdsl.ir.node import VARS
from vdsl.ir.simplify import simplify

BYTES_PER_NODE = 200      # omega, positions, X, B and a work vector in float64, grids in float32
_cache: dict[tuple, tuple] = {}
SOLVE_SECONDS = [0.0]


def memory_limit() -> int:
    """Half the machine's physical memory (the solve's arrays must fit with room to spare)."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")) // 2
    except (ValueError, OSError, AttributeError):
        return 8 << 30


def _err(lowerer, msg, span=None):
    return VolRenderError(msg, span or NOWHERE, lowerer.c.filename, lowerer.c.source)


def solve(box, omega, settings) -> np.ndarray:
    """X (n0, n1, n2, 3) by the solver named in settings (solver, fd_order, J, iterations,
    tolerance, translate)."""
    from vdsl.runtime import meepzoid as mz
    if settings["solver"] == "least_squares":
        return mz.least_squares(box, omega, translate=settings["translate"])
    r = mz.iterate(box, omega, N=settings["fd_order"], J=settings["J"],
                   iterations=settings["iterations"], tolerance=settings["tolerance"],
                   translate=settings["translate"])
    return r.X


def meepzoider(lowerer, args) -> FieldValue:
    from vdsl.backends.c import compile_c
    from vdsl.codegen.emit import FieldIR
    from vdsl.runtime import meepzoid as mz
    from vdsl.runtime.grid import Grid
    w = lowerer.value(args["omega"])
    spec, bounds = args["grid"], args["bounds"]
    span = getattr(spec, "span", None)
    if w.kind != "vector" or len(w.comps) != 3:   # the checker's kinds say so already
        raise _err(lowerer, f"meepzoid(): omega must be a vector field, got {w.kind}")
    voxel = float(spec.voxel)
    box = mz.Box.from_bounds(tuple(bounds.lo), tuple(bounds.hi), voxel)
    nodes = math.prod(box.shape)
    need = nodes * BYTES_PER_NODE
    if need > memory_limit() or max(box.shape) >= 2 ** 31:
        raise _err(lowerer, f"meepzoid(): voxel {voxel:g} gives a {box.shape[0]} x {box.shape[1]} x "
                            f"{box.shape[2]} grid, about {need / 2**30:.1f} GiB to solve; this "
                            f"machine allows {memory_limit() / 2**30:.1f} GiB: use a larger voxel",
                   span)
    settings = {"solver": args["solver"], "fd_order": int(args["fd_order"]), "J": int(args["J"]),
                "iterations": int(args["iterations"]), "tolerance": float(args["tolerance"]),
                "translate": tuple(float(c) for c in args["translate"])}
    comps = simplify(list(w.comps))
    key = (tuple(id(c) for c in comps), box, tuple(sorted(settings.items())))
    hit = _cache.get(key)
    if hit is None:
        exe = compile_c([FieldIR("mzomega", "vector", tuple(comps), None)], "float64")
        pts = box.positions()
        omega = exe.run("vdsl_mzomega", pts.reshape(-1, 3)).reshape(pts.shape)
        if not np.isfinite(omega).all():
            raise _err(lowerer, "meepzoid(): omega is NaN or infinite somewhere in the bounds", span)
        t0 = time.perf_counter()
        try:
            X = solve(box, omega, settings)
        except mz.MeepzoidError as exc:
            raise _err(lowerer, f"meepzoid(): {exc}", span) from None
        SOLVE_SECONDS[0] += time.perf_counter() - t0
        if not np.isfinite(X).all() or np.abs(X - pts).max() > 1e6 * (1 + np.abs(pts).max()):
            raise _err(lowerer, f"meepzoid(): the seed's iteration diverged with fd_order "
                                f"{settings['fd_order']}, J {settings['J']} (docs/meepzoids.md: "
                                f"it converges for fd_order 1); use solver = least_squares", span)
        D = (X - pts).astype(np.float32)
        del X, omega
        ii, jj, kk = np.meshgrid(*(np.arange(n) for n in box.shape), indexing="ij")
        ijk = np.stack([ii.ravel(), jj.ravel(), kk.ravel()], axis=1)
        grids = []
        for a in range(3):
            g = Grid(box.shape, "dense", background=0.0, voxel_size=voxel, origin=box.lo)
            g.set(ijk, D[..., a].ravel())
            vals = D[..., a]
            grids.append((gridref.register(g), float(min(0.0, vals.min())), float(max(0.0, vals.max()))))
        hit = _cache[key] = tuple(grids)
    interp, fd = int(args["interp"]), int(args["fd_order"])
    out = []
    for a, (gid, vlo, vhi) in enumerate(hit):
        attr = (gid, interp, gridref.BOUNDARY["clamp"], fd, vlo, vhi, voxel)
        out.append(B.add(VARS[a], B.gridsample(*VARS, attr)))
    return FieldValue("vector", tuple(out))
