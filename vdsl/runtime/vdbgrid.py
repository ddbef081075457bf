"""vdsl grids <-> OpenVDB grids (vdsl/formats/vdb/).

A VDB leaf is an 8^3 block in index space; a vdsl grid's block is B^3 voxels (B = 8 by
default) of a box whose voxel i has its centre at origin + (i + 1/2) * voxel_size, while VDB
voxel n has its centre at n * voxel_size + translation. So a VDB grid whose leaves start at
index `lo` (a multiple of 8) maps to the vdsl grid of origin translation + (lo - 1/2) * voxel
with vdsl index i = n - lo: the blocks of the two layouts coincide for B = 8.

    grids = grids_from_vdb(vg, kind="sparse1")        # one float grid per component
    vg = vdb_from_grids(grids, name="density")         # fog volume
    vg = vdb_from_grids([g], name="d", level_set=True)  # narrow-band level set

Level sets change sign: VDB's are negative inside, vdsl's sdf kind is positive inside
(docs/interop.md), so values and background are negated both ways.
"""
from __future__ import annotations

import numpy as np

from vdsl.formats.vdb import FOG, LEVEL_SET, VdbFileError, VdbGrid
from vdsl.runtime.grid import Grid

_LOCAL = np.stack(np.meshgrid(np.arange(8), np.arange(8), np.arange(8), indexing="ij"),
                  -1).reshape(512, 3)            # VDB order: i*64 + j*8 + k
MAX_VOXELS = 1 << 31                             # a grid box larger than this is refused
CHUNK = 4096                                     # leaves per batch of set/get calls


def _extent(vg: VdbGrid):
    """(lo, hi) index box (lo multiple of 8, hi exclusive) of the leaves and active tiles."""
    los, his = [], []
    if len(vg.origins):
        los.append(vg.origins.min(axis=0))
        his.append(vg.origins.max(axis=0) + 8)
    for (o, l2, _v, act) in vg.tiles:
        if act:
            los.append(np.asarray(o))
            his.append(np.asarray(o) + (1 << l2))
    if not los:
        return None
    return np.min(los, axis=0).astype(np.int64), np.max(his, axis=0).astype(np.int64)


def grids_from_vdb(vg: VdbGrid, kind: str = "sparse1", block: int = 8, source: str = "<vdb>"):
    """One channel-1 Grid per component of the VDB grid (1 or 3), background and values as
    stored (level sets negated to vdsl's sign). Tiles are expanded into voxels inside the box
    of the leaves and active tiles; voxels outside that box read as the background."""
    ext = _extent(vg)
    sign = -1.0 if vg.grid_class == LEVEL_SET else 1.0
    comps = vg.channels
    bg = np.broadcast_to(np.asarray(vg.background, np.float64), (comps,)) * sign
    vs = np.asarray(vg.voxel_size, np.float64)
    if ext is None:
        lo, hi = np.zeros(3, np.int64), np.full(3, 8, np.int64)
    else:
        lo, hi = ext
    shape = hi - lo
    if int(np.prod(shape)) > MAX_VOXELS:
        raise VdbFileError(f"{source}: grid '{vg.name}' spans {tuple(int(s) for s in shape)} "
                           f"voxels, more than vdsl grids hold ({MAX_VOXELS})", source)
    origin = np.asarray(vg.translation, np.float64) + (lo - 0.5) * vs
    grids = [Grid(tuple(int(s) for s in shape), kind, block=block, background=float(bg[c]),
                  voxel_size=tuple(vs), origin=tuple(origin)) for c in range(comps)]
    # tiles first (a leaf there overrides them), clipped to the box
    for (o, l2, v, _act) in sorted(vg.tiles, key=lambda t: -t[1]):
        vv = np.broadcast_to(np.asarray(v, np.float64), (comps,)) * sign
        if np.all(vv == bg):
            continue
        a = np.maximum(np.asarray(o, np.int64), lo)
        b = np.minimum(np.asarray(o, np.int64) + (1 << l2), hi)
        if np.any(b <= a):
            continue
        ii = np.stack(np.meshgrid(*[np.arange(a[d], b[d]) - lo[d] for d in range(3)],
                                  indexing="ij"), -1).reshape(-1, 3)
        for s in range(0, len(ii), CHUNK * 512):
            for c in range(comps):
                grids[c].set(ii[s:s + CHUNK * 512], np.float32(vv[c]))
    n = len(vg.origins)
    for s in range(0, n, CHUNK):
        org = vg.origins[s:s + CHUNK].astype(np.int64) - lo
        ijk = (org[:, None, :] + _LOCAL[None, :, :]).reshape(-1, 3)
        vals = vg.values[s:s + CHUNK]
        for c in range(comps):
            v = np.ascontiguousarray((vals if comps == 1 else vals[..., c]).reshape(-1), np.float32)
            if sign < 0:
                v = -v
            keep = v != np.float32(bg[c])      # only what differs from the background
            if keep.all():
                grids[c].set(ijk, v)
            else:
                grids[c].set(ijk[keep], v[keep])
    return grids


def _leaf_cover(g: Grid) -> np.ndarray:
    """Origins (vdsl index) of the 8^3 leaves covering the grid's allocated blocks."""
    if g.kind == "dense":
        nb = [(s + 7) // 8 for s in g.shape]
        li = np.stack(np.meshgrid(*[np.arange(k) for k in nb], indexing="ij"), -1).reshape(-1, 3)
        return li * 8
    bc = np.asarray(g.block_coords, np.int64)
    B = g.block
    if B == 8:
        return bc * 8
    if len(bc) == 0:
        return np.zeros((0, 3), np.int64)
    per = max(1, B // 8)
    if B >= 8:
        sub = np.stack(np.meshgrid(*[np.arange(per)] * 3, indexing="ij"), -1).reshape(-1, 3)
        leaves = (bc[:, None, :] * per + sub[None]).reshape(-1, 3)
    else:
        leaves = (bc * B) // 8
    return np.unique(leaves, axis=0) * 8


def vdb_from_grids(grids, name: str, *, level_set: bool = False, half_width: float = 3.0,
                   metadata: dict | None = None) -> VdbGrid:
    """A VdbGrid from one channel-1 Grid (float) or three of one geometry (vec3s), or one
    4-channel Grid (its first three channels). Fog volumes: every voxel whose value differs
    from the background is active. Level sets (one grid, vdsl sign): values clamped to the
    narrow band of half_width voxels, |d| < band active, background = the band in world units,
    the interior below the leaves as inactive tiles of -band (VDB sign)."""
    if isinstance(grids, Grid):
        grids = [grids]
    grids = list(grids)
    g0 = grids[0]
    if g0.frustum is not None:
        raise VdbFileError(f"grid '{name}': frustum grids have no VDB transform")
    h = g0.header
    # the grid stores float32: write the shortest decimals that round to it (0.1, not
    # 0.10000000149), which are the values the script gave
    vs = np.array([float(str(np.float32(v))) for v in h.voxel_size[:]], np.float64)
    origin = np.array([float(str(np.float32(v))) for v in h.origin[:]], np.float64)
    four = len(grids) == 1 and g0.channels == 4
    comps = 3 if (four or len(grids) == 3) else 1
    if not four and any(g.channels != 1 for g in grids):
        raise VdbFileError(f"grid '{name}': expected channel-1 grids or one 4-channel grid")
    if len(grids) not in (1, 3) or any(g.shape != g0.shape or g.block != g0.block
                                       or g.kind != g0.kind for g in grids):
        raise VdbFileError(f"grid '{name}': 1 or 3 grids of one geometry are written")
    if level_set and comps != 1:
        raise VdbFileError(f"grid '{name}': a level set has one component")
    # leaves: the union of every grid's allocated blocks
    cover = np.unique(np.concatenate([_leaf_cover(g) for g in grids]), axis=0) \
        if len(grids) > 1 else _leaf_cover(g0)          # one grid's blocks are distinct
    cover = cover.reshape(-1, 3).astype(np.int64)
    n = len(cover)
    vals = np.empty((n, 512) if comps == 1 else (n, 512, 3), np.float32)
    inside = np.zeros((n, 512), bool)
    shape = np.asarray(g0.shape)
    for s in range(0, n, CHUNK):
        ijk = (cover[s:s + CHUNK, None, :] + _LOCAL[None]).reshape(-1, 3)
        inside[s:s + CHUNK] = np.all(ijk < shape, axis=1).reshape(-1, 512)
        if four:
            vals[s:s + CHUNK] = g0.get(ijk)[:, :3].reshape(-1, 512, 3)
        elif comps == 3:
            for c, g in enumerate(grids):
                vals[s:s + CHUNK, :, c] = g.get(ijk).reshape(-1, 512)
        else:
            vals[s:s + CHUNK] = g0.get(ijk).reshape(-1, 512)
    bg = np.array(h.background[:comps], np.float32)
    meta = dict(metadata or {})
    tiles = []
    if level_set:
        band = np.float32(half_width * float(vs.min()))
        d = -vals                                   # VDB sign: negative inside
        active = (np.abs(d) < band) & inside
        d = np.where(active, d, np.where(d < 0, -band, band)).astype(np.float32)
        keep = active.any(axis=1)
        # the interior: leaf slots of the box with no leaf whose centre is inside
        tiles = _interior_tiles(g0, cover[keep], band)
        vals, active, cover = d[keep], active[keep], cover[keep]
        background, gclass = float(band), LEVEL_SET
        meta.setdefault("vdsl_half_width_voxels", float(half_width))
    else:
        if comps == 1:
            active = (vals != bg[0]) & inside
        else:
            active = np.any(vals != bg, axis=2) & inside
        vals = np.where((active if comps == 1 else active[..., None]), vals, bg if comps == 3
                        else bg[0]).astype(np.float32)
        keep = active.any(axis=1)
        vals, active, cover = vals[keep], active[keep], cover[keep]
        background = float(bg[0]) if comps == 1 else tuple(float(x) for x in bg)
        gclass = FOG if comps == 1 else "unknown"     # vectors: no class, as OpenVDB's
    # vdsl index i is VDB index i: translation puts VDB voxel 0's centre at vdsl voxel 0's
    translation = origin + 0.5 * vs
    return VdbGrid(name=name, origins=cover.astype(np.int32), values=vals, active=active,
                   background=background, grid_class=gclass, voxel_size=tuple(float(x) for x in vs),
                   translation=tuple(float(x) for x in translation), metadata=meta, tiles=tiles,
                   value_type="float" if comps == 1 else "vec3s")


def _interior_tiles(g: Grid, leaves: np.ndarray, band) -> list:
    """Inactive 8^3 tiles of -band (VDB sign) where the grid's sdf (vdsl sign) is inside."""
    nb = [(s + 7) // 8 for s in g.shape]
    slots = np.stack(np.meshgrid(*[np.arange(k) for k in nb], indexing="ij"), -1).reshape(-1, 3) * 8
    if len(leaves):
        taken = np.zeros(nb, bool)
        li = leaves // 8
        taken[li[:, 0], li[:, 1], li[:, 2]] = True
        slots = slots[~taken.reshape(-1)]
    if not len(slots):
        return []
    centre = np.minimum(slots + 4, np.asarray(g.shape) - 1)
    inside = g.get(centre) > 0
    return [(tuple(int(c) for c in o), 3, float(-band), False) for o in slots[inside]]


_loaded: dict[tuple, tuple] = {}


def load_field_grids(path: str, name: str, kind: str = "sparse1"):
    """(grid class, [(Grid, lo, hi, voxel)] per component, box) of a file's grid, read once
    per (file, grid, modification time): lo/hi bound the stored values and background (the
    gridsample node's interval), voxel the smallest voxel size; box: the world centres of the
    first and last active voxels and the voxel size, when every voxel outside the active ones
    is the background (the field is the background beyond the box and its interpolation
    support), else None."""
    import os
    st = os.stat(path)
    key = (path, name, kind, st.st_mtime_ns, st.st_size)
    hit = _loaded.get(key)
    if hit is not None:
        return hit
    from vdsl.formats.vdb import read_vdb
    vg = read_vdb(path, grid=name)
    out = []
    for g in grids_from_vdb(vg, kind, source=path):
        bg = float(g.header.background[0])
        data = g.data
        lo = float(min(bg, data.min())) if data.size else bg
        hi = float(max(bg, data.max())) if data.size else bg
        out.append((g, lo, hi, float(min(vg.voxel_size))))
    box = None
    bb = vg.active_bbox()
    if bb is not None and _inactive_is_background(vg):
        box = (vg.index_to_world(bb[0]), vg.index_to_world(bb[1]), np.asarray(vg.voxel_size))
    _loaded[key] = (vg.grid_class, out, box)
    return _loaded[key]


def _inactive_is_background(vg: VdbGrid) -> bool:
    bg = np.asarray(vg.background, np.float32)
    if any(not np.all(np.asarray(t[2], np.float32) == bg) for t in vg.tiles if not t[3]):
        return False
    for s in range(0, len(vg.origins), CHUNK):
        v, a = vg.values[s:s + CHUNK], vg.active[s:s + CHUNK]
        same = v == bg if vg.channels == 1 else np.all(v == bg, axis=-1)
        if not np.all(same | a):
            return False
    return True
