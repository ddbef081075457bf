"""stamp(f, grid=..., bounds=..., blend=..., interp=N, fd_order=N): algorithm 3 of seed 4.6.

Lowering calls `stamper`: it lowers f, compiles it with the C backend, stamps it into a grid
of the requested kind through the grid runtime (only blocks overlapping the bounds are
visited), and returns the gridded field: one `gridsample` node per component, whose
derivative is the finite-difference gradient of order fd_order. Grids are cached per
(field, settings), so a program lowered twice stamps once.

With `particles = P` (docs/particles.md) f is a template in the particle's frame, stamped once
per particle by runtime_c/particles.c (algorithm 4 with the particles' attributes driving
position, scale, rotation and weight), or splatted (`splat = true`).

`grid = frustum(...)` (seed 4.3) is a rectangular grid in cell coordinates (origin 0, voxel
1) stamped at eq. 4.6's positions; the gridded field samples it at eqs. 3.31-3.32 and 4.3-4.5
of x written in IR (`frustum_cells`), so every backend reads it as a plain grid and its
gradient is the chain rule through the mapping.
"""
from __future__ import annotations

import math
import time
import warnings

import numpy as np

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


# Keys hold the template nodes themselves, not their ids: nodes are hash-consed weakly
# (ir/node.py), so a dead template's id can be a new, different node's (a test stamping two
# fields one after the other read the first one's grid). What a key names by id (a particle
# table's array) is kept alive in _alive for as long as the key.
_cache: dict[tuple, object] = {}
_alive: dict[tuple, object] = {}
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
    key = (node, spec, lo, hi, blend)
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
    if args.get("particles") is not None:
        return _particle_stamper(lowerer, args)
    if args["grid"].kind == "frustum":
        return _frustum_stamper(lowerer, args)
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



# ---- frustum grids (seed 4.3) ----------------------------------------------------------------


def _err(lowerer, msg, span=None):
    return VolRenderError(msg, span or NOWHERE, lowerer.c.filename, lowerer.c.source)


def frustum_of(lowerer, spec):
    """The runtime Frustum of a frustum() grid spec; eye/look_at/fov/aspect the scene camera's
    where the spec leaves them out (a frustum matching the camera)."""
    from vdsl.runtime.grid import Frustum
    cam = getattr(lowerer.c, "camera", None)
    eye, look, fov, up = spec.eye, spec.look_at, spec.fov, spec.up
    view = None
    if eye is None or look is None or fov is None:
        if cam is None and (eye is None or look is None):
            raise _err(lowerer, "frustum() without eye and look_at takes them from the scene's "
                                "camera, but the script has no camera block", spec.span)
        if cam is not None:
            if eye is None:
                eye = cam.eye
                if look is None and cam.direction is not None:
                    view = cam.direction
                elif look is None:
                    look = cam.look_at
                if spec.up == (0.0, 1.0, 0.0):
                    up = cam.up
            if fov is None:
                fov = cam.fov
    if fov is None:
        fov = math.radians(40.0)
    if view is None:
        view = tuple(a - b for a, b in zip(look, eye))
    if not any(abs(c) > 0 for c in view):
        raise _err(lowerer, "frustum(): look_at equals eye, so there is no view direction", spec.span)
    res = spec.res
    aspect = spec.aspect if spec.aspect is not None else res[0] / res[1]
    return Frustum(eye, view, up, math.degrees(fov), aspect, spec.near, spec.far, res)


def frustum_cells(fr, point=VARS):
    """Continuous cell coordinates of world `point` (eqs. 3.31, 3.32, 4.3, 4.4, 4.5), as IR,
    the same steps as grid_lookup.h's vdsl_frustum_world_to_cell. Behind the camera's plane
    (n . (x - eye) <= 0) the point maps far outside the grid, which reads the background."""
    st = fr.struct
    e, n, u, v = (tuple(float(c) for c in getattr(st, a)) for a in ("eye", "n", "u", "v"))
    d = tuple(B.sub(p, ei) for p, ei in zip(point, e))
    s = B.add(B.add(B.mul(n[0], d[0]), B.mul(n[1], d[1])), B.mul(n[2], d[2]))
    ok = B.gt(s, 0.0)
    inv = B.div(1.0, B.select(ok, s, 1.0))
    q = tuple(B.sub(B.mul(di, inv), ni) for di, ni in zip(d, n))
    uu = B.add(B.add(B.mul(q[0], u[0]), B.mul(q[1], u[1])), B.mul(q[2], u[2]))
    vv = B.add(B.add(B.mul(q[0], v[0]), B.mul(q[1], v[1])), B.mul(q[2], v[2]))
    dist = B.sqrt(B.add(B.add(B.mul(d[0], d[0]), B.mul(d[1], d[1])), B.mul(d[2], d[2])))
    it, asp = float(st.inv_tan_half_fov), float(st.aspect)
    res = [float(r) for r in st.res]
    cx = B.mul(B.mul(0.5, B.add(B.mul(uu, it), 1.0)), res[0])
    cy = B.mul(B.mul(0.5, B.add(B.mul(B.mul(vv, asp), it), 1.0)), res[1])
    cz = B.mul(B.mul(B.sub(dist, float(st.dnear)), float(st.inv_depth)), res[2])
    far = -1e6
    return tuple(B.select(ok, c, far) for c in (cx, cy, cz))


def _grid_kind(spec):
    if spec.kind == "dense" or (spec.kind == "frustum" and spec.levels == 0):
        return "dense"
    return "sparse2" if spec.levels == 2 else "sparse1"


def _gridded(grid, spec, args, point, voxel):
    """gridsample nodes reading `grid` at `point` (VARS, or a frustum's cell coordinates)."""
    data = grid.data
    bg = float(grid.header.background[0])
    vlo = float(min(bg, data.min())) if data.size else bg
    vhi = float(max(bg, data.max())) if data.size else bg
    gid = gridref.register(grid)
    attr = (gid, int(args["interp"]), gridref.BOUNDARY["background"], int(args["fd_order"]),
            vlo, vhi, float(voxel))
    return B.gridsample(*point, attr)


def _frustum_stamper(lowerer, args) -> FieldValue:
    from vdsl.backends.c import compile_c
    from vdsl.codegen.emit import FieldIR
    from vdsl.runtime.grid import Grid, nonfinite_replaced
    f = lowerer.value(args["f"])
    spec, blend = args["grid"], args["blend"]
    fr = frustum_of(lowerer, spec)
    cells = frustum_cells(fr)
    comps = []
    for c in simplify(list(f.comps)):
        b = _bounds(c, args.get("bounds"))
        if b is None:
            raise _err(lowerer, "stamp(): the field can be non-zero arbitrarily far away; give "
                                "bounds = aabb(lo, hi)", spec.span)
        key = ("frustum", c, spec, tuple(b[0]), tuple(b[1]), blend)
        grid = _cache.get(key)
        if grid is None:
            grid = Grid(spec.res, _grid_kind(spec), block=spec.block, background=0.0,
                        voxel_size=1.0, origin=(0.0, 0.0, 0.0), frustum=fr)
            exe = compile_c([FieldIR("stamp", "scalar", (c,), None)], "float32")
            replaced = nonfinite_replaced()
            t0 = time.perf_counter()
            grid.stamp(exe.address("vdsl_stamp"), b, blend=BLEND_NAMES[blend.mode],
                       alpha=blend.alpha if blend.alpha is not None else 0.5)
            STAMP_SECONDS[0] += time.perf_counter() - t0
            _warn_replaced(nonfinite_replaced() - replaced)
            grid._exe = exe
            grid.frustum = None   # sampled in cell coordinates: the mapping is in the IR
            _cache[key] = grid
        comps.append(_gridded(grid, spec, args, cells, 1.0))
    return FieldValue("color" if f.kind == "color" else "scalar", tuple(comps))


def _warn_replaced(replaced):
    if replaced:
        warnings.warn(f"stamp(): {replaced} grid value(s) were NaN, Inf or beyond +-1e30 and were "
                      f"stored as the background (NaN) or +-1e30", GridWarning, stacklevel=4)


# ---- particle-driven stamping (seed 4.6, algorithm 4) ----------------------------------------


def _attribute(lowerer, table, name, value, default, want, where):
    """An attribute argument: a constant (float), an attribute (ast.Name) or the default."""
    n = len(table["position"])
    if value is None:
        value = default
    if value is None:
        return None
    if isinstance(value, (int, float)):
        return np.full((n,) if want == "scalar" else (n, 3), float(value))
    if isinstance(value, str):
        attr, span = value, None
    else:
        attr, span = value.id, value.span
    if attr not in table:
        import difflib
        near = difflib.get_close_matches(attr, list(table), n=1)
        hint = f"; did you mean '{near[0]}'?" if near else ""
        raise _err(lowerer, f"stamp(): {where}: particles '{name}' have no attribute '{attr}'{hint} "
                            f"(they have {', '.join(table)})", span)
    a = np.asarray(table[attr], dtype=np.float64)
    if want == "scalar" and a.ndim != 1 or want == "vector" and a.shape[1:] != (3,):
        raise _err(lowerer, f"stamp(): {where}: attribute '{attr}' is a "
                            f"{'vector' if a.ndim == 2 else 'scalar'}, not a {want}", span)
    return a


def rotations(rv: np.ndarray) -> np.ndarray:
    """(n, 3, 3) right-hand rotations by the rotation vectors rv (axis * angle in radians),
    Rodrigues' formula as lowering/library.rotation_matrix."""
    rv = np.asarray(rv, dtype=np.float64)
    ang = np.linalg.norm(rv, axis=1)
    ax = np.divide(rv, ang[:, None], out=np.zeros_like(rv), where=ang[:, None] > 0)
    K = np.zeros((len(rv), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -ax[:, 2], ax[:, 1], -ax[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = ax[:, 2], -ax[:, 1], ax[:, 0]
    c, s = np.cos(ang)[:, None, None], np.sin(ang)[:, None, None]
    return c * np.eye(3) + s * K + (1 - c) * ax[:, :, None] * ax[:, None, :]


def _particle_stamper(lowerer, args) -> FieldValue:
    from vdsl.backends.c import compile_c
    from vdsl.codegen.emit import FieldIR
    from vdsl.runtime.grid import Grid, nonfinite_replaced
    f = lowerer.value(args["f"])
    spec, blend = args["grid"], args["blend"]
    name = args["particles"]
    get = getattr(lowerer, "particle_table", None)
    if get is None:
        raise _err(lowerer, "stamp(particles = ...) needs the particles of a loaded program", spec.span)
    table = get(name)
    P = np.asarray(table["position"], dtype=np.float64)
    n = len(P)
    splat = bool(args.get("splat"))
    scale = _attribute(lowerer, table, name, args.get("scale"), "radius" if "radius" in table else 1.0,
                       "scalar", "scale")
    weight = _attribute(lowerer, table, name, args.get("weight"), None, "scalar", "weight")
    orient = _attribute(lowerer, table, name, args.get("orient"), None, "vector", "orient")
    if scale is not None and n and not (np.all(scale > 0) and np.all(np.isfinite(scale))):
        raise _err(lowerer, f"stamp(): scale: every particle's scale must be > 0 and finite "
                            f"(particle {int(np.argmin(scale > 0))} has {scale[np.argmin(scale > 0)]:g})",
                   getattr(args.get("scale"), "span", spec.span))
    R = rotations(orient) if orient is not None else None
    sdf = f.kind == "sdf"
    frustum = spec.kind == "frustum"
    fr = frustum_of(lowerer, spec) if frustum else None
    voxel = 1.0 if frustum else float(spec.voxel)
    band = args.get("band")
    if band is not None and frustum:
        raise _err(lowerer, "stamp(): band is in voxels of a rectangular grid; frustum cells "
                            "have no one size", spec.span)
    band_w = float(band) * voxel if band is not None else 0.0
    kind = "color" if f.kind == "color" else "scalar"
    comps = []
    for c in simplify(list(f.comps)):
        # the template's local support: where it can change the grid
        if args.get("bounds") is not None:
            lo, hi = tuple(args["bounds"].lo), tuple(args["bounds"].hi)
            pad = band_w if sdf else 0.0
        elif splat:
            lo, hi, pad = (0.0,) * 3, (0.0,) * 3, 0.0
        else:
            from vdsl.scene.bounds import infer_bounds
            b = infer_bounds(c) if sdf and band is not None else infer_bounds(B.abs_(c))
            if b is None:
                why = ("an sdf template is non-zero everywhere: give band = N (voxels) for a narrow "
                       "band, or bounds = aabb(lo, hi) in the particle's frame" if sdf else
                       "the template can be non-zero arbitrarily far from its centre; give bounds "
                       "= aabb(lo, hi) in the particle's frame")
                raise _err(lowerer, f"stamp(): {why}", spec.span)
            lo, hi = b
            pad = band_w if sdf else 0.0
        bg = -band_w if sdf and band is not None else 0.0
        key = ("particles", c, spec, name, id(table["position"]), lo, hi, pad, blend, band_w, splat,
               repr(args.get("scale")), repr(args.get("weight")), repr(args.get("orient")))
        grid = _cache.get(key)
        if grid is None:
            exe = compile_c([FieldIR("stamp", "scalar", (c,), None)], "float32")
            if frustum:
                grid = Grid(spec.res, _grid_kind(spec), block=spec.block, background=bg,
                            voxel_size=1.0, origin=(0.0, 0.0, 0.0), frustum=fr)
            else:
                glo, ghi = _particle_extent(P, scale, R, lo, hi, pad, splat, voxel)
                if glo is None:
                    glo, ghi = np.zeros(3), np.full(3, voxel)
                # sample centres on the world lattice k * voxel: grids of other particle sets
                # (and other tools' index spaces) line up with this one
                glo = (np.floor(glo / voxel) - 0.5) * voxel
                shape = [max(1, int(math.ceil((h - l) / voxel - 1e-9))) for l, h in zip(glo, ghi)]
                grid = Grid(shape, _grid_kind(spec), block=spec.block, background=bg,
                            voxel_size=voxel, origin=tuple(glo))
            amount = 1.0
            if splat:
                amount = float(np.asarray(exe.run("vdsl_stamp", np.zeros((1, 3)))).reshape(-1)[0])
            replaced = nonfinite_replaced()
            t0 = time.perf_counter()
            mask = None
            if not splat and (band_w > 0 or blend.mode in ("add", "max", "min")):
                mask = template_mask(c, lo, hi, pad / float(np.min(scale)) if scale is not None
                                     and n else pad)
            grid.stamp_particles(exe.address("vdsl_stamp"), P, scale=None if splat else scale,
                                 rotation=R, weight=weight, support=(lo, hi), pad=pad, sdf=sdf,
                                 band=band_w, blend=BLEND_NAMES[blend.mode],
                                 alpha=blend.alpha if blend.alpha is not None else 0.5,
                                 splat=splat, amount=amount, mask=mask)
            STAMP_SECONDS[0] += time.perf_counter() - t0
            _warn_replaced(nonfinite_replaced() - replaced)
            grid._exe = exe
            grid.frustum = None
            _cache[key] = grid
            _alive[key] = table["position"]
        point = frustum_cells(fr) if frustum else VARS
        comps.append(_gridded(grid, spec, args, point, voxel))
    return FieldValue(kind, tuple(comps))


MASK_CELLS = 32   # template mask cells per axis (0: no mask)


def template_mask(node, lo, hi, pad_local, cells=None):
    """The template mask of runtime_c/particles.h: the local box [lo - pad_local, hi +
    pad_local] (pad_local: the largest pad / s over the particles) cut into cells^3 cells, and
    per cell float32 bounds [L, H] of the compiled float32 template at any float32 point of
    the cell, from ir/float32_bounds.float32_bounds (interval rules widened by each operation's
    float32 error). Cells are padded by 1/8 of their width so that a y the runtime files into
    a cell by rounded arithmetic still lies in the box bounded; a cell where NaN or overflow is
    possible gets [-inf, inf] (nothing proven). Returns (box_lo, box_hi, L, H), L and H
    (nz, ny, nx) float32 rounded outward, or None (no mask)."""
    from vdsl.ir.float32_bounds import float32_bounds
    cells = MASK_CELLS if cells is None else cells
    if cells <= 0 or not math.isfinite(pad_local):
        return None
    blo = np.asarray(lo, np.float64) - pad_local
    bhi = np.asarray(hi, np.float64) + pad_local
    ext = bhi - blo
    if not (np.all(np.isfinite(ext)) and np.all(ext > 0)):
        return None
    blo, bhi = blo - 1e-3 * ext - 1e-6, bhi + 1e-3 * ext + 1e-6   # the particles' boxes, rounded
    cw = (bhi - blo) / cells
    k = np.arange(cells)
    kz, ky, kx = np.meshgrid(k, k, k, indexing="ij")            # x fastest, as the runtime
    idx = np.stack([kx.ravel(), ky.ravel(), kz.ravel()], 1)
    clo = blo + (idx - 0.125) * cw
    chi = blo + (idx + 1.125) * cw
    with np.errstate(all="ignore"):
        up, nan1 = float32_bounds(node, clo, chi)
        negup, nan2 = float32_bounds(B.neg(node), clo, chi)
    L, H = -np.asarray(negup, np.float64), np.asarray(up, np.float64)
    bad = np.asarray(nan1) | np.asarray(nan2) | ~np.isfinite(L) | ~np.isfinite(H) | ~(L <= H)
    L, H = np.where(bad, -np.inf, L), np.where(bad, np.inf, H)
    L32, H32 = L.astype(np.float32), H.astype(np.float32)
    L32 = np.where(L32.astype(np.float64) > L, np.nextafter(L32, np.float32(-np.inf)), L32)
    H32 = np.where(H32.astype(np.float64) < H, np.nextafter(H32, np.float32(np.inf)), H32)
    shape = (cells, cells, cells)
    return tuple(blo), tuple(bhi), L32.reshape(shape), H32.reshape(shape)


def _particle_extent(P, scale, R, lo, hi, pad, splat, voxel):
    """World box holding every particle's bound (the grid's extent), one voxel of margin
    (splats touch the samples around each point)."""
    if not len(P):
        return None, None
    if splat:
        return P.min(axis=0) - voxel, P.max(axis=0) + voxel
    s = scale if scale is not None else np.ones(len(P))
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    c, h = (lo + hi) / 2, (hi - lo) / 2
    if R is None:
        cw = P + s[:, None] * c
        hw = s[:, None] * h
    else:
        cw = P + s[:, None] * np.einsum("nij,j->ni", R, c)
        hw = s[:, None] * np.einsum("nij,j->ni", np.abs(R), h)
    hw = hw + pad
    return (cw - hw).min(axis=0) - voxel, (cw + hw).max(axis=0) + voxel
