"""Writing OpenVDB files (the layout: vdsl/formats/vdb/__init__.py)."""
from __future__ import annotations

import struct
import uuid
import zlib

import numpy as np

from vdsl.core.fileio import atomic_writer
from vdsl.formats.vdb.grid import (COMPRESSIONS, COMPRESS_ACTIVE_MASK, COMPRESS_BLOSC,
                                   COMPRESS_NONE, COMPRESS_ZIP, FILE_VERSION, LIBRARY_VERSION,
                                   MAGIC, SEP, VdbFileError, VdbGrid, META_SCALARS)


def _string(s: str) -> bytes:
    e = s.encode("utf-8")
    return struct.pack("<I", len(e)) + e


def _meta_bytes(meta: dict) -> bytes:
    parts = []
    for k, v in meta.items():
        if isinstance(v, bool) or isinstance(v, np.bool_):
            t, raw = "bool", struct.pack("<?", bool(v))
        elif isinstance(v, (int, np.integer)):
            t, raw = ("int32", struct.pack("<i", int(v))) if -2**31 <= v < 2**31 else \
                ("int64", struct.pack("<q", int(v)))
        elif isinstance(v, np.float32):
            t, raw = "float", struct.pack("<f", float(v))
        elif isinstance(v, (float, np.floating)):
            t, raw = "double", struct.pack("<d", float(v))
        elif isinstance(v, str):
            t, raw = "string", v.encode("utf-8")
        elif isinstance(v, tuple) and len(v) == 2 and v[0] in ("vec3i", "vec3d", "vec3s", "int64",
                                                               "float", "int32"):
            t = v[0]
            raw = struct.pack(META_SCALARS[t], *(v[1] if isinstance(v[1], (tuple, list)) else (v[1],)))
        elif isinstance(v, (tuple, list)) and len(v) == 3:
            if all(isinstance(x, (int, np.integer)) for x in v):
                t, raw = "vec3i", struct.pack("<3i", *map(int, v))
            else:
                t, raw = "vec3d", struct.pack("<3d", *map(float, v))
        else:
            raise VdbFileError(f"metadata '{k}': cannot store a {type(v).__name__} in a VDB file")
        parts.append(_string(str(k)) + _string(t) + struct.pack("<I", len(raw)) + raw)
    return struct.pack("<I", len(meta)) + b"".join(parts)



def _encode(raw: bytes, comp: int, typesize: int) -> bytes:
    """One data chunk as OpenVDB writes it for the compression flags."""
    n = len(raw)
    if comp & COMPRESS_BLOSC:
        if n == 0:
            return struct.pack("<q", 0)
        import blosc
        c = blosc.compress(raw, typesize=typesize, clevel=9, shuffle=blosc.SHUFFLE, cname="lz4")
        if len(c) >= n:
            return struct.pack("<q", -n) + raw
        return struct.pack("<q", len(c)) + c
    if comp & COMPRESS_ZIP:
        if n == 0:
            return struct.pack("<q", 0)
        c = zlib.compress(raw, 6)
        if len(c) >= n:
            return struct.pack("<q", -n) + raw
        return struct.pack("<q", len(c)) + c
    return raw


def _values_record(vals, active, bg, comp, comps):
    """Compression byte + chunk of one node's values (vals (N,) or (N,c) float32, active (N,))."""
    if not comp & COMPRESS_ACTIVE_MASK:
        return b"\x06" + _encode(np.ascontiguousarray(vals).tobytes(), comp, 4)
    inact = ~active
    bgv = np.asarray(bg, np.float32)
    eq = (lambda a, b_: a == b_) if comps == 1 else (lambda a, b_: np.all(a == b_, axis=-1))
    is_bg = eq(vals, bgv) & inact
    is_nbg = eq(vals, -bgv) & inact & ~is_bg
    other = inact & ~is_bg & ~is_nbg
    if other.any():
        return b"\x06" + _encode(np.ascontiguousarray(vals).tobytes(), comp, 4)
    head = b"\x00"
    if is_nbg.any():
        if is_bg.any():
            head = b"\x03" + np.packbits(is_bg, bitorder="little").tobytes()
        else:
            head = b"\x01"
    return head + _encode(np.ascontiguousarray(vals[active]).tobytes(), comp, 4)


def _leaf_meta(values, active, bg, comps):
    """Per leaf, vectorised: compression byte 0, 1, 3 (is_bg: its selection mask) or 6.
    Only leaves with inactive voxels are examined (a full leaf is 0)."""
    n = len(active)
    meta = np.zeros(n, np.uint8)
    is_bg = {}
    rows = np.nonzero(~active.all(axis=1))[0]
    if not len(rows):
        return meta, is_bg
    v, inact = values[rows], ~active[rows]
    bgv = np.asarray(bg, np.float32)
    if comps == 1:
        eq_bg, eq_nbg = v == bgv, v == -bgv
    else:
        eq_bg, eq_nbg = np.all(v == bgv, axis=2), np.all(v == -bgv, axis=2)
    b = eq_bg & inact
    nb = eq_nbg & inact & ~b
    other = (inact & ~b & ~nb).any(axis=1)
    has_bg, has_nbg = b.any(axis=1), nb.any(axis=1)
    m = np.where(other, 6, np.where(has_nbg, np.where(has_bg, 3, 1), 0)).astype(np.uint8)
    meta[rows] = m
    for r in np.nonzero(m == 3)[0]:
        is_bg[int(rows[r])] = b[r]
    return meta, is_bg


def write_vdb(path, grids, *, compression: str = "blosc", metadata: dict | None = None,
              creator: str = "vdsl") -> None:
    """Write grids (VdbGrid with value_type float or vec3s) as a VDB file (version 224),
    atomically. compression: none (active-mask only), zip, blosc, or raw (no compression at
    all). Fog volumes and level sets are written as OpenVDB does (zip is not used on them by
    OpenVDB, but is valid and read by it)."""
    if compression not in COMPRESSIONS:
        raise VdbFileError(f"{path}: unknown compression '{compression}' "
                           f"(one of {', '.join(COMPRESSIONS)})", str(path))
    comp = COMPRESSIONS[compression]
    head = struct.pack("<qIII", MAGIC, FILE_VERSION, *LIBRARY_VERSION) + b"\x01"
    head += str(uuid.uuid4()).upper().encode("ascii")
    fmeta = {"creator": creator}
    fmeta.update(metadata or {})
    head += _meta_bytes(fmeta) + struct.pack("<i", len(grids))
    pieces = [head]
    pos = len(head)
    names = [g.name for g in grids]
    used = set()
    for g in grids:
        unique = g.name
        if not unique or names.count(g.name) > 1:
            unique = f"{g.name}{SEP}0"
        n = 1
        while unique in used:
            unique = f"{g.name}{SEP}{n}"
            n += 1
        used.add(unique)
        try:
            body_head, topo, bufs = _grid_bytes(g, comp, creator, compression)
        except VdbFileError as e:
            raise VdbFileError(f"{path}: {e.message}", str(path)) from None
        tname = "Tree_float_5_4_3" if g.channels == 1 else "Tree_vec3s_5_4_3"
        desc = _string(unique) + _string(tname) + _string("")
        gpos = pos + len(desc) + 24
        bpos = gpos + len(body_head) + len(topo)
        epos = bpos + sum(b.nbytes if isinstance(b, _RawRecords) else len(b) for b in bufs)
        pieces += [desc, struct.pack("<3q", gpos, bpos, epos), body_head, topo]
        pieces += bufs
        pos = epos

    def write(tmp):
        with open(tmp, "wb") as f:
            if not any(isinstance(p, _RawRecords) for p in pieces):
                f.writelines(pieces)     # leaf records as slices of the grid's arrays: no join
                return
            run = []
            for p in pieces:
                if isinstance(p, _RawRecords):
                    f.writelines(run)
                    run = []
                    f.writelines(p)
                else:
                    run.append(p)
            f.writelines(run)
    atomic_writer(path, write)


CHUNK = 2048      # leaves per piece of an uncompressed grid's buffers (about 4 MB)


class _RawRecords:
    """The leaf records of an uncompressed grid (mask, byte 6, 512 values each), put together
    CHUNK leaves at a time in one reused buffer: no copy of the whole grid in fresh pages. The
    file writer writes each piece before it asks for the next."""

    def __init__(self, packed, values_u8, fin, row):
        self.packed, self.values_u8, self.fin, self.row = packed, values_u8, fin, row
        self.nbytes = len(fin) * (65 + row)

    def __iter__(self):
        buf = np.empty((min(CHUNK, max(len(self.fin), 1)), 65 + self.row), np.uint8)
        buf[:, 64] = 6
        for a in range(0, len(self.fin), CHUNK):
            idx = self.fin[a:a + CHUNK]
            k = len(idx)
            buf[:k, :64] = self.packed[idx]
            buf[:k, 65:] = self.values_u8[idx]
            yield memoryview(buf[:k]).cast("B")


def _grid_bytes(g: VdbGrid, comp: int, creator: str, compression: str):
    comps = g.channels
    if comps not in (1, 3):
        raise VdbFileError(f"grid '{g.name}': {comps} channels (1 or 3 are written)")
    vs = np.asarray(g.voxel_size, float)
    t = np.asarray(g.translation, float)
    if not (np.all(vs > 0) and np.all(np.isfinite(vs)) and np.all(np.isfinite(t))):
        raise VdbFileError(f"grid '{g.name}': voxel size {tuple(vs)} must be finite and positive")
    origins = np.asarray(g.origins, np.int64).reshape(-1, 3)
    if np.any(origins % 8):
        raise VdbFileError(f"grid '{g.name}': leaf origins must be multiples of 8")
    values = np.ascontiguousarray(g.values, np.float32)
    active = np.asarray(g.active, bool)
    bg = np.asarray(g.background, np.float32).reshape(()) if comps == 1 else \
        np.asarray(g.background, np.float32).reshape(3)
    if not np.all(np.isfinite(values)):
        raise VdbFileError(f"grid '{g.name}': values must be finite")
    # ---- metadata (stats as OpenVDB's writer adds them: vdb_print shows them)
    bbox = g.active_bbox()
    meta = {"class": g.grid_class, "name": g.name, "creator": creator,
            "file_compression": _comp_name(comp), "is_local_space": False,
            "file_voxel_count": ("int64", int(g.active_voxel_count)),
            "file_mem_bytes": ("int64", int(values.nbytes + active.size // 8))}
    if bbox is not None:
        meta["file_bbox_min"] = ("vec3i", bbox[0])
        meta["file_bbox_max"] = ("vec3i", bbox[1])
    if comps == 3:
        meta["vector_type"] = g.metadata.get("vector_type", "invariant")
    for k, v in g.metadata.items():
        # file_* statistics are recomputed; values of unknown types were read as raw bytes
        if k not in meta and not k.startswith("file_") and not isinstance(v, bytes):
            meta[k] = v
    gc = comp
    head = struct.pack("<I", gc) + _meta_bytes(meta)
    uniform = bool(np.all(vs == vs[0]))
    if np.all(t == 0):
        mtype = "UniformScaleMap" if uniform else "ScaleMap"
        mp = struct.pack("<15d", *vs, *vs, *(1 / vs), *(1 / vs ** 2), *(0.5 / vs))
    else:
        mtype = "UniformScaleTranslateMap" if uniform else "ScaleTranslateMap"
        mp = struct.pack("<18d", *t, *vs, *vs, *(1 / vs), *(1 / vs ** 2), *(0.5 / vs))
    head += _string(mtype) + mp
    # ---- topology
    # leaves and tiles keyed by their root, internal-2 and internal-1 slots
    order = np.lexsort((origins[:, 2], origins[:, 1], origins[:, 0])) if len(origins) else \
        np.zeros(0, np.int64)
    values0, active0 = values, active
    packed0 = np.packbits(active0, axis=1, bitorder="little")   # (n, 64): cheap to reorder
    origins, active = origins[order], packed0[order]
    tiles = list(g.tiles or [])
    for (o, l2, v, a) in tiles:
        if l2 not in (3, 7, 12) or any(int(c) % (1 << l2) for c in o):
            raise VdbFileError(f"grid '{g.name}': tile {o} of log2 size {l2} misaligned")
    root_of = origins & ~4095
    keys = {}
    for i, r in enumerate(map(tuple, root_of)):
        keys.setdefault(r, []).append(i)
    root_tiles = [tl for tl in tiles if tl[1] == 12]
    sub_tiles = [tl for tl in tiles if tl[1] != 12]
    for (o, l2, v, a) in sub_tiles:
        keys.setdefault(tuple(int(c) & ~4095 for c in o), [])
    topo = [struct.pack("<i", 1), bg.tobytes(), struct.pack("<II", len(root_tiles), len(keys))]
    for (o, l2, v, a) in sorted(root_tiles, key=lambda x: tuple(x[0])):
        topo.append(struct.pack("<3i", *map(int, o)) + np.asarray(v, np.float32).tobytes()
                    + struct.pack("<?", bool(a)))
    vshape = () if comps == 1 else (3,)
    leaf_order = []
    for r in sorted(keys):
        topo.append(struct.pack("<3i", *r))
        rl = np.asarray(keys[r], np.int64)
        rt = [tl for tl in sub_tiles if tuple(int(c) & ~4095 for c in tl[0]) == r]
        _internal(topo, leaf_order, np.asarray(r, np.int64), 5, 7, origins, rl, rt, bg, comp,
                  comps, vshape, active)
    topo_b = b"".join(topo)
    # ---- buffers: leaves in the order the topology visits them, sliced from `values` in place
    fin = order[np.asarray(leaf_order, np.int64)] if leaf_order else np.zeros(0, np.int64)
    bufs = []
    if len(fin):
        masks = packed0[fin].tobytes()
        if comp & COMPRESS_ACTIVE_MASK:
            lmeta, is_bg = _leaf_meta(values0, active0, bg, comps)
            lmeta = lmeta[fin]
        else:
            lmeta, is_bg = np.full(len(fin), 6, np.uint8), None
        cnt = active0.sum(axis=1)[fin]
        partial = (lmeta != 6) & (cnt < 512)
        rows = fin[np.nonzero(partial)[0]]
        pvals = np.ascontiguousarray(values0[rows][active0[rows]])
        poff = np.zeros(len(fin) + 1, np.int64)
        poff[1:][partial] = cnt[partial]
        poff = np.cumsum(poff) * (4 * comps)
        vmv = memoryview(values0.reshape(-1).view(np.uint8))
        pmv = memoryview(pvals.reshape(-1).view(np.uint8))
        row = 512 * 4 * comps
        sel3 = {int(i): np.packbits(is_bg[int(fin[i])], bitorder="little").tobytes()
                for i in np.nonzero(lmeta == 3)[0]}
        metab = [bytes((m,)) for m in range(7)]
        pack = struct.Struct("<q").pack
        if comp & COMPRESS_BLOSC:
            import blosc
            bext, shuf = blosc.blosc_extension, blosc.SHUFFLE

            def enc(buf):
                k = len(buf)
                if k == 0:
                    return pack(0)
                c = bext.compress(buf, 4, 9, shuf, "lz4")
                return pack(len(c)) + c if len(c) < k else pack(-k) + bytes(buf)
        elif comp & COMPRESS_ZIP:
            def enc(buf):
                k = len(buf)
                if k == 0:
                    return pack(0)
                c = zlib.compress(buf, 6)
                return pack(len(c)) + c if len(c) < k else pack(-k) + bytes(buf)
        else:
            def enc(buf):
                return buf          # a view of the values: written as it is
        app = bufs.append
        if comp == COMPRESS_NONE:
            # no compression at all: every record is mask, byte 6, 512 values. Records are put
            # together CHUNK leaves at a time in one reused buffer (the writer writes each
            # piece before asking for the next): no copy of the whole grid in fresh pages
            return head, topo_b, [_RawRecords(packed0, values0.reshape(len(values0), -1).view(np.uint8),
                                              fin, row)]
        for i, (m, r, part) in enumerate(zip(lmeta.tolist(), fin.tolist(), partial.tolist())):
            app(masks[i * 64:i * 64 + 64])
            app(metab[m])
            if m == 3:
                app(sel3[i])
            app(enc(pmv[poff[i]:poff[i + 1]] if part else vmv[r * row:r * row + row]))
    return head, topo_b, bufs


def _internal(topo, leaf_order, origin, log2, child_total, origins, idx, tiles, bg, comp,
              comps, vshape, active):
    """Topology of one internal node (log2 5 or 4) holding leaves origins[idx] and tiles."""
    dim = 1 << log2
    nvals = 1 << (3 * log2)
    rel = (origins[idx] - origin) >> child_total          # slot of each leaf's child
    slot = (rel[:, 0] << (2 * log2)) | (rel[:, 1] << log2) | rel[:, 2] if len(idx) else \
        np.zeros(0, np.int64)
    cmask = np.zeros(nvals, bool)
    cmask[slot] = True
    vmask = np.zeros(nvals, bool)
    vals = np.empty((nvals,) + vshape, np.float32)
    vals[...] = bg
    here, below = [], []
    for tl in tiles:
        o, l2 = np.asarray(tl[0], np.int64), tl[1]
        if l2 == child_total:
            here.append(tl)
        else:
            below.append(tl)
    for (o, l2, v, a) in here:
        r = (np.asarray(o, np.int64) - origin) >> child_total
        s = int((r[0] << (2 * log2)) | (r[1] << log2) | r[2])
        if cmask[s]:
            continue        # a leaf there wins over a tile
        vals[s] = v
        vmask[s] = bool(a)
    # tiles below this level need a child node in their slot
    for (o, l2, v, a) in below:
        r = (np.asarray(o, np.int64) - origin) >> child_total
        cmask[int((r[0] << (2 * log2)) | (r[1] << log2) | r[2])] = True
    vmask &= ~cmask
    vals[cmask] = 0
    topo.append(np.packbits(cmask, bitorder="little").tobytes())
    topo.append(np.packbits(vmask, bitorder="little").tobytes())
    # child positions are neither active nor background: exclude them as OpenVDB does
    vv = vals.copy()
    vv[cmask] = bg
    rec = _values_record(vv, vmask, bg, comp, comps)
    topo.append(rec)
    children = np.nonzero(cmask)[0]
    if log2 == 5:
        for s in children:
            co = origin + (np.array([s >> 10, (s >> 5) & 31, s & 31], np.int64) << 7)
            sel = idx[slot == s]
            ct = [tl for tl in below if all((int(c) & ~127) == int(q) for c, q in zip(tl[0], co))]
            _internal(topo, leaf_order, co, 4, 3, origins, sel, ct, bg, comp, comps, vshape, active)
    else:
        # leaves ordered by slot; their masks follow the node
        srt = idx[np.argsort(slot, kind="stable")]
        leaf_order.extend(srt.tolist())
        topo.append(active[srt].tobytes())       # `active`: the leaves' packed masks
    del dim


def _comp_name(c):
    if c == 0:
        return "none"
    s = [n for bit, n in ((1, "zip"), (4, "blosc"), (2, "active values")) if c & bit]
    return " + ".join(s)

