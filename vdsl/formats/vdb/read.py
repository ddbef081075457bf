"""Reading OpenVDB files (the layout: vdsl/formats/vdb/__init__.py)."""
from __future__ import annotations

import os
import struct
import zlib
from pathlib import Path

import numpy as np
from vdsl.formats.vdb.grid import (COMPRESS_ACTIVE_MASK, COMPRESS_BLOSC, COMPRESS_ZIP, HALF_SUFFIX,
                                   LEVEL_SET, MAGIC, MIN_VERSION, SEP, VdbFileError, VdbGrid, LOG2,
                                   META_SCALARS, TOTAL_LOG2, VALUE_TYPES)



class _Bytes:
    """A bounds-checked cursor over the file's bytes."""

    def __init__(self, data, path):
        self.mv = memoryview(data)
        self.n = len(data)
        self.pos = 0
        self.path = path

    def fail(self, what, at=None):
        at = self.pos if at is None else at
        where = f" (at byte {at} of {self.n})" if self.n else ""
        raise VdbFileError(f"{self.path}: {what}{where}", self.path)

    def need(self, k, what):
        if k < 0 or self.pos + k > self.n:
            self.fail(f"truncated or corrupt file: {what} needs {k} bytes, "
                      f"{self.n - self.pos} left")

    def take(self, k, what):
        self.need(k, what)
        p = self.pos
        self.pos = p + k
        return self.mv[p:p + k]

    def unpack(self, fmt, what):
        k = struct.calcsize(fmt)
        self.need(k, what)
        v = struct.unpack_from(fmt, self.mv, self.pos)
        self.pos += k
        return v

    def u32(self, what):
        return self.unpack("<I", what)[0]

    def i32(self, what):
        return self.unpack("<i", what)[0]

    def i64(self, what):
        return self.unpack("<q", what)[0]

    def string(self, what, limit=1 << 20):
        k = self.u32(what + " length")
        if k > limit:
            self.fail(f"corrupt file: {what} of {k} bytes")
        return bytes(self.take(k, what)).decode("utf-8", "replace")




def _read_meta(b: _Bytes) -> dict:
    count = b.u32("metadata count")
    if count > b.n - b.pos:
        b.fail(f"corrupt file: {count} metadata entries")
    out = {}
    for _ in range(count):
        name = b.string("metadata name")
        tname = b.string("metadata type")
        size = b.u32(f"metadata '{name}' size")
        raw = b.take(size, f"metadata '{name}'")
        if tname.startswith("__"):          # IO-only records (delayed-load tables)
            continue
        if tname == "string":
            out[name] = bytes(raw).decode("utf-8", "replace")
        elif tname in META_SCALARS:
            fmt = META_SCALARS[tname]
            if struct.calcsize(fmt) != size:
                b.fail(f"corrupt file: metadata '{name}' of type {tname} has {size} bytes")
            v = struct.unpack(fmt, raw)
            out[name] = v[0] if len(v) == 1 else tuple(v)
        else:
            out[name] = bytes(raw)          # unknown type: kept as its bytes
    return out


def _read_map(b: _Bytes):
    """(map type, voxel size (3,), translation (3,)) of an axis-aligned linear map."""
    mtype = b.string("transform type")

    def vec(what):
        return np.array(b.unpack("<3d", what))
    t = np.zeros(3)
    if mtype in ("ScaleMap", "UniformScaleMap"):
        s = vec("map scale")
        for w in ("voxel size", "inverse scale", "inverse scale squared", "inverse twice scale"):
            vec(w)
    elif mtype == "TranslationMap":
        t, s = vec("map translation"), np.ones(3)
    elif mtype in ("ScaleTranslateMap", "UniformScaleTranslateMap"):
        t = vec("map translation")
        s = vec("map scale")
        for w in ("voxel size", "inverse scale", "inverse scale squared", "inverse twice scale"):
            vec(w)
    elif mtype == "AffineMap":
        m = np.array(b.unpack("<16d", "affine matrix")).reshape(4, 4)   # row vectors: x' = x M
        off = m[:3, :3] - np.diag(np.diag(m[:3, :3]))
        if np.any(off != 0) or np.any(m[:3, 3] != 0) or m[3, 3] != 1:
            b.fail("unsupported transform: an AffineMap with rotation, shear or projection "
                   "(only axis-aligned scale and translation are read)")
        s, t = np.diag(m[:3, :3]).copy(), m[3, :3].copy()
    else:
        b.fail(f"unsupported transform '{mtype}' (supported: UniformScaleMap, ScaleMap, "
               f"TranslationMap, ScaleTranslateMap, UniformScaleTranslateMap, axis-aligned "
               f"AffineMap)")
    if not (np.all(np.isfinite(s)) and np.all(s > 0) and np.all(np.isfinite(t))):
        b.fail(f"unsupported transform: voxel size {tuple(s)} (must be finite and positive)")
    return mtype, s, t


def _mask_bits(raw, nbits):
    return np.unpackbits(np.frombuffer(raw, np.uint8), bitorder="little")[:nbits].astype(bool)


class _TreeReader:
    """Reads one tree: topology (masks, tiles) then buffers (leaf values)."""

    def __init__(self, b: _Bytes, dtype, comps, half, compression):
        self.b, self.dtype, self.comps, self.half, self.comp = b, np.dtype(dtype), comps, half, compression
        self.vsize = self.dtype.itemsize * comps                 # bytes of a stored full value
        self.fsize = (2 if half else self.dtype.itemsize) * comps  # bytes of a value in a chunk
        self.fdtype = np.dtype("<f2") if half else self.dtype
        self.tiles = []
        self.leaf_origins = []      # per internal-1 node: (k,3) origins
        self.leaf_masks = []        # per internal-1 node: (k,64) uint8

    def value(self, what):
        raw = self.b.take(self.vsize, what)
        v = np.frombuffer(raw, self.dtype).astype(np.float32)
        return float(v[0]) if self.comps == 1 else tuple(float(x) for x in v)

    def _chunk(self, nbytes, dest=None):
        """One data chunk of nbytes decoded bytes; into memoryview dest, or returned."""
        b = self.b
        if nbytes == 0 and self.half:
            return b""                  # half readers read nothing for an empty array
        if self.comp & (COMPRESS_BLOSC | COMPRESS_ZIP):
            k = b.i64("chunk size")
            if k <= 0:
                if -k != nbytes:
                    b.fail(f"corrupt file: a raw chunk of {-k} bytes where {nbytes} were expected")
                raw = b.take(-k, "raw chunk")
            else:
                src = b.take(k, "compressed chunk")
                raw = _blosc_decode(b, src, nbytes) if self.comp & COMPRESS_BLOSC else \
                    _zip_decode(b, src, nbytes)
        else:
            raw = b.take(nbytes, "values")
        if dest is not None:
            dest[:] = raw
            return None
        return raw

    def node_values(self, nvals, active_bits, what):
        """Compressed values of an internal node: (nvals,) or (nvals, comps) float32."""
        b = self.b
        meta = b.unpack("<b", what + " compression byte")[0]
        bg = self.bg
        nbg = -np.asarray(bg, np.float32)
        v0 = bg if meta == 0 else nbg
        v1 = bg
        if meta in (2, 4, 5):
            v0 = self.value(what + " inactive value")
            if meta == 5:
                v1 = self.value(what + " inactive value")
        elif meta not in (0, 1, 3, 6):
            b.fail(f"corrupt file: {what} compression byte {meta}")
        sel = None
        if meta in (3, 4, 5):
            sel = _mask_bits(b.take(nvals // 8, what + " selection mask"), nvals)
        count = nvals
        if self.comp & COMPRESS_ACTIVE_MASK and meta != 6:
            count = int(active_bits.sum())
        raw = self._chunk(count * self.fsize)
        vals = np.frombuffer(raw, self.fdtype).astype(np.float32)
        if self.comps > 1:
            vals = vals.reshape(-1, self.comps)
        if count == nvals:
            return vals
        shape = (nvals,) if self.comps == 1 else (nvals, self.comps)
        out = np.empty(shape, np.float32)
        out[...] = np.asarray(v0, np.float32)
        if sel is not None:
            out[sel] = np.asarray(v1, np.float32)
        out[active_bits] = vals
        return out

    def internal(self, origin, level):
        b = self.b
        log2 = LOG2[level]
        nvals = 1 << (3 * log2)
        child_total = TOTAL_LOG2["int1" if level == "int2" else "leaf"]
        cmask = _mask_bits(b.take(nvals // 8, "child mask"), nvals)
        vmask = _mask_bits(b.take(nvals // 8, "value mask"), nvals)
        vals = self.node_values(nvals, vmask, "internal node values")
        dim = 1 << log2
        idx = np.arange(nvals)
        local = np.stack([idx >> (2 * log2), (idx >> log2) & (dim - 1), idx & (dim - 1)], 1)
        off = np.asarray(origin) + (local << child_total)
        # tiles: active ones, and inactive ones whose value is not the background
        tile = ~cmask
        if self.comps == 1:
            differs = vals != np.float32(self.bg)
        else:
            differs = np.any(vals != np.asarray(self.bg, np.float32), axis=1)
        keep = np.nonzero(tile & (vmask | differs))[0]
        for i in keep:
            v = vals[i]
            self.tiles.append((tuple(int(c) for c in off[i]), child_total,
                               float(v) if self.comps == 1 else tuple(float(x) for x in v),
                               bool(vmask[i])))
        children = np.nonzero(cmask)[0]
        if level == "int2":
            for i in children:
                self.internal(off[i], "int1")
        else:
            k = len(children)
            raw = b.take(64 * k, "leaf masks")
            self.leaf_origins.append(off[children].astype(np.int32))
            self.leaf_masks.append(np.frombuffer(raw, np.uint8).reshape(k, 64))

    def topology(self):
        b = self.b
        nbuf = b.i32("buffer count")
        if nbuf != 1:
            b.fail(f"unsupported tree: {nbuf} buffers per leaf (1 expected)")
        self.bg = self.value("background")
        ntiles = b.u32("root tile count")
        nchild = b.u32("root child count")
        rec = 12 + self.vsize + 1
        if ntiles * rec > b.n - b.pos or nchild * 12 > b.n - b.pos:
            b.fail(f"corrupt file: {ntiles} root tiles and {nchild} children")
        for _ in range(ntiles):
            o = b.unpack("<3i", "root tile origin")
            v = self.value("root tile value")
            act = b.unpack("<?", "root tile state")[0]
            if any(c % 4096 for c in o):
                b.fail(f"corrupt file: root tile origin {o} not a multiple of 4096")
            if act or v != self.bg:
                self.tiles.append((o, 12, v, bool(act)))
        for _ in range(nchild):
            o = b.unpack("<3i", "root child origin")
            if any(c % 4096 for c in o):
                b.fail(f"corrupt file: root child origin {o} not a multiple of 4096")
            self.internal(np.asarray(o, np.int64), "int2")

    def buffers(self):
        """All leaf values, one pass over the leaf records (per leaf: mask, compression byte,
        optional inactive values and selection mask, one chunk)."""
        b = self.b
        if self.leaf_origins:
            origins = np.concatenate(self.leaf_origins)
            masks8 = np.concatenate(self.leaf_masks)
        else:
            origins = np.zeros((0, 3), np.int32)
            masks8 = np.zeros((0, 64), np.uint8)
        n = len(origins)
        active = np.unpackbits(masks8, axis=1, bitorder="little").astype(bool)
        counts = active.sum(axis=1)
        comps, vshape = self.comps, (() if self.comps == 1 else (self.comps,))
        out = np.empty((n, 512) + vshape, np.float32)
        mask_comp = bool(self.comp & COMPRESS_ACTIVE_MASK)
        direct = self.fdtype == np.float32 and comps in (1, 3)
        outb = memoryview(out.reshape(-1).view(np.uint8)) if direct else None
        fs = self.fsize
        row = 512 * fs
        bg = np.asarray(self.bg, np.float32)
        mv, end = b.mv, b.n
        if not self.comp & (COMPRESS_BLOSC | COMPRESS_ZIP) and n:
            fast = self._uncompressed(masks8, active, counts, out, bg)
            if fast:
                return origins, out, active
        blosc_ext = None
        if self.comp & COMPRESS_BLOSC:
            import blosc
            blosc_ext = blosc.blosc_extension
        zipped = bool(self.comp & COMPRESS_ZIP) and blosc_ext is None
        # leaves whose stored values do not fill the leaf are decoded, in order, into `pbuf`
        # and scattered under their masks at the end (one vectorised pass)
        partial = counts < 512 if mask_comp else np.zeros(n, bool)
        pbuf = np.empty(int(counts[partial].sum()) * fs if direct else 0, np.uint8)
        pmv = memoryview(pbuf)
        out_addr, p_addr = out.ctypes.data, pbuf.ctypes.data
        poff = 0
        part_rows, part_fill, part_vals = [], [], []
        head = struct.Struct("<q4xI4xI").unpack_from
        size8 = struct.Struct("<q").unpack_from
        for li in range(n):
            # mask (64 bytes, identical to the topology's) + compression byte
            p = b.pos
            if p + 65 > end:
                b.need(65, "leaf record")
            meta = mv[p + 64]
            b.pos = p + 65
            if meta > 6:
                b.fail(f"corrupt file: leaf compression byte {meta}", p + 64)
            cnt = counts[li] if mask_comp and meta != 6 else 512
            if meta != 0 or cnt != 512:
                v0 = bg if meta == 0 else -bg
                v1, sel = bg, None
                if meta in (2, 4, 5):
                    v0 = np.asarray(self.value("leaf inactive value"), np.float32)
                    if meta == 5:
                        v1 = np.asarray(self.value("leaf inactive value"), np.float32)
                if meta in (3, 4, 5):
                    sel = _mask_bits(b.take(64, "leaf selection mask"), 512)
                if cnt != 512:
                    part_rows.append(li)
                    part_fill.append((v0, v1, sel))
            nbytes = int(cnt) * fs
            if cnt == 512:
                dmv, daddr, doff = outb, out_addr, li * row
            else:
                dmv, daddr, doff = pmv, p_addr, poff
                poff += nbytes
            if not direct:
                raw = self._chunk(nbytes)
                vals = np.frombuffer(raw, self.fdtype).astype(np.float32)
                if cnt == 512:
                    out[li] = vals.reshape(out[li].shape)
                else:
                    part_vals.append(vals.reshape(-1))
                continue
            q = b.pos
            if nbytes == 0 and self.half:
                continue
            if blosc_ext is not None or zipped:
                if q + 8 > end:
                    b.need(8, "chunk size")
                k = size8(mv, q)[0]
                q += 8
                if k <= 0:
                    if -k != nbytes:
                        b.fail(f"corrupt file: a raw chunk of {-k} bytes where {nbytes} were "
                               f"expected", q - 8)
                    if q + nbytes > end:
                        b.pos = q
                        b.need(nbytes, "leaf values")
                    dmv[doff:doff + nbytes] = mv[q:q + nbytes]
                    b.pos = q + nbytes
                    continue
                if q + k > end:
                    b.pos = q
                    b.need(k, "compressed leaf values")
                if nbytes == 0:
                    pass        # an empty array's chunk: nothing to decode
                elif blosc_ext is not None:
                    if k < 16:
                        b.fail("corrupt file: a Blosc chunk shorter than its header", q)
                    _, nb, cb = head(mv, q - 8)
                    if nb != nbytes or cb != k:
                        b.fail(f"corrupt file: a Blosc chunk of {nb} bytes where {nbytes} were "
                               f"expected", q)
                    try:
                        got = blosc_ext.decompress_ptr(mv[q:q + k], daddr + doff)
                    except Exception as e:  # noqa: BLE001 - blosc raises bare errors
                        b.fail(f"corrupt file: Blosc decoding failed ({e})", q)
                    if got != nbytes:
                        b.fail(f"corrupt file: a Blosc chunk decoded to {got} bytes", q)
                else:
                    dmv[doff:doff + nbytes] = _zip_decode(b, mv[q:q + k], nbytes)
                b.pos = q + k
            else:
                if q + nbytes > end:
                    b.need(nbytes, "leaf values")
                dmv[doff:doff + nbytes] = mv[q:q + nbytes]
                b.pos = q + nbytes
        if part_rows:
            rows = np.asarray(part_rows)
            sub = np.empty((len(rows), 512) + vshape, np.float32)
            for r, (v0, v1, sel) in enumerate(part_fill):
                sub[r] = v0
                if sel is not None:
                    sub[r][sel] = v1
            pv = pbuf[:poff].view(np.float32) if direct else np.concatenate(part_vals)
            sub[active[rows]] = pv.reshape(-1, comps) if comps > 1 else pv
            out[rows] = sub
        return origins, out, active


def _leaf_records_uncompressed(self, masks8, active, counts, out, bg):
    """Uncompressed leaf records without mask compression in one vectorised pass: every
    record is then 64 mask bytes, a compression byte (0, 1 or 6: nothing else stored) and all
    512 values, so they form one (n, record) array. The records' masks must equal the
    topology's and their bytes must be there, else False (the loop reads them). With mask
    compression the records' sizes vary and the loop, one memory copy per leaf, is faster
    than NumPy's masked gathers over the whole file."""
    if self.comp & COMPRESS_ACTIVE_MASK:
        return False
    b = self.b
    n, fs = len(masks8), self.fsize
    rec = 65 + 512 * fs
    start = b.pos
    if start + n * rec > b.n:
        return False
    region = np.frombuffer(b.mv, np.uint8, n * rec, start).reshape(n, rec)
    meta = region[:, 64]
    if not ((meta <= 1) | (meta == 6)).all() or not np.array_equal(region[:, :64], masks8):
        return False
    if self.fdtype == np.float32:
        out.reshape(n, -1).view(np.uint8)[:] = region[:, 65:]     # one strided copy
    else:
        out.reshape(-1)[:] = np.ascontiguousarray(region[:, 65:]).reshape(-1).view(self.fdtype)
    b.pos = start + n * rec
    return True


_TreeReader._uncompressed = _leaf_records_uncompressed


def _blosc_decode(b, src, nbytes):
    import blosc
    if len(src) < 16:
        b.fail("corrupt file: a Blosc chunk shorter than its header")
    hdr = struct.unpack_from("<4BIII", src, 0)
    if hdr[4] != nbytes or hdr[6] != len(src):
        b.fail(f"corrupt file: a Blosc chunk of {hdr[4]} bytes where {nbytes} were expected")
    if not blosc.cbuffer_validate(src):
        b.fail("corrupt file: an invalid Blosc chunk")
    try:
        out = blosc.decompress(src)
    except Exception as e:  # noqa: BLE001 - blosc raises bare errors on corrupt data
        b.fail(f"corrupt file: Blosc decoding failed ({e})")
    if len(out) != nbytes:
        b.fail(f"corrupt file: a Blosc chunk decoded to {len(out)} bytes, {nbytes} expected")
    return out


def _zip_decode(b, src, nbytes):
    try:
        d = zlib.decompressobj()
        out = d.decompress(src, nbytes + 1)
    except zlib.error as e:
        b.fail(f"corrupt file: zlib decoding failed ({e})")
    if len(out) != nbytes:
        b.fail(f"corrupt file: a zip chunk decoded to {len(out)} bytes, {nbytes} expected")
    return out


def _parse_type(b, gtype):
    half = gtype.endswith(HALF_SUFFIX)
    base = gtype[:-len(HALF_SUFFIX)] if half else gtype
    parts = base.split("_")
    if len(parts) < 2 or parts[0] != "Tree":
        b.fail(f"unsupported grid type '{gtype}'")
    vt, dims = parts[1], parts[2:]
    if vt not in VALUE_TYPES:
        b.fail(f"unsupported grid value type '{vt}' in '{gtype}' (supported: float, double, "
               f"vec3s, vec3d)")
    if dims != ["5", "4", "3"]:
        b.fail(f"unsupported tree configuration {'-'.join(dims) or '?'} in '{gtype}' "
               f"(only 5-4-3 is read)")
    return vt, half


def read_vdb_header(path) -> dict:
    """The file's version, metadata and grid descriptors (name, type, class) without reading
    any tree: what a checker needs to know a grid's kind."""
    return _read(path, header_only=True)


def grid_names(path) -> list[str]:
    return [d["name"] for d in read_vdb_header(path)["grids"]]


def resolve(path, base_dir=None) -> Path:
    p = Path(path)
    return p if p.is_absolute() else Path(base_dir or ".") / p


def form_kind(args: dict, base_dir=None) -> str:
    """The field kind of `vdb(file, grid = name)` from the file's header: float grids scalar,
    level sets sdf, vec3 grids vector. Resolves args["file"] (relative to base_dir) and
    args["grid"] (default: the first grid) in place; VdbFileError says what is wrong."""
    given = args["file"]
    path = resolve(given, base_dir)
    if not path.is_file():
        raise VdbFileError(f"no file '{given}' (looked for {path})", str(path))
    descs = read_vdb_header(path)["grids"]
    if not descs:
        raise VdbFileError(f"{path}: the file holds no grids", str(path))
    name = args.get("grid")
    d = descs[0] if name is None else next((x for x in descs if x["name"] == name), None)
    if d is None:
        names = ", ".join(repr(x["name"]) for x in descs)
        raise VdbFileError(f"{path}: no grid named '{name}' (the file's grids: {names})", str(path))
    vt, _half = _parse_type(_Bytes(b"", str(path)), d["type"])
    args["file"], args["grid"] = str(path.resolve()), d["name"]
    if VALUE_TYPES[vt][1] == 3:
        return "vector"
    return "sdf" if d["grid_class"] == LEVEL_SET else "scalar"


def read_vdb(path, grid: str | None = None):
    """All grids of the file (a list), or the one named `grid`."""
    grids = _read(path, only=grid)["grids"]
    if grid is not None:
        return grids[0]
    return grids


def _read(path, header_only=False, only=None):
    path = str(path)
    mm = None
    try:
        with open(path, "rb") as f:
            if header_only:
                # the checker's view: map the file and touch only the descriptors and metadata
                # (grids are skipped by their offsets), nothing is kept that points into it
                import mmap
                size = os.fstat(f.fileno()).st_size
                data = mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) if size else b""
            else:
                data = f.read()
    except (OSError, ValueError) as e:
        raise VdbFileError(f"{path}: cannot read the file ({getattr(e, 'strerror', None) or e})",
                           path) from None
    try:
        return _parse(_Bytes(data, path), path, header_only, only)
    finally:
        if mm is not None:
            try:
                mm.close()
            except BufferError:     # a view is still alive: the collector closes it
                pass


def _parse(b, path, header_only, only):
    if b.n < 8 or struct.unpack_from("<q", b.mv, 0)[0] != MAGIC:
        b.fail("not a VDB file (no OpenVDB magic number)", 0)
    b.pos = 8
    version = b.u32("file version")
    if version < MIN_VERSION:
        b.fail(f"VDB file version {version} is older than {MIN_VERSION} (OpenVDB 3, 2014), "
               f"which is not read")
    lib = (b.u32("library major version"), b.u32("library minor version"))
    has_offsets = b.unpack("<B", "grid offsets flag")[0] != 0
    uid = bytes(b.take(36, "file UUID")).decode("ascii", "replace")
    file_meta = _read_meta(b)
    count = b.i32("grid count")
    if count < 0 or count > b.n - b.pos:
        b.fail(f"corrupt file: {count} grids")
    descs, grids, by_unique = [], [], {}
    for _ in range(count):
        unique = b.string("grid name")
        gtype = b.string("grid type")
        parent = b.string("instance parent")
        gpos, bpos, epos = b.unpack("<3q", "grid offsets")
        name = unique.split(SEP)[0]
        if has_offsets:
            if not (0 < gpos <= b.n and gpos <= epos <= b.n):
                b.fail(f"corrupt file: grid '{name}' offsets {gpos}..{epos}")
            b.pos = gpos
        comp = b.u32("compression flags") if version >= 222 else COMPRESS_ZIP
        if comp & ~7:
            b.fail(f"corrupt file: compression flags {comp:#x}")
        meta = _read_meta(b)
        desc = dict(name=name, unique_name=unique, type=gtype, instance_of=parent.split(SEP)[0],
                    grid_class=meta.get("class", "unknown"), metadata=meta, compression=comp)
        descs.append(desc)
        want = only is None or name == only
        if header_only or not want:
            if has_offsets:
                b.pos = epos
                continue
            # a stream (no offsets): the grid is read to reach the next descriptor
        vt, half = _parse_type(b, gtype)
        mtype, vs, t = _read_map(b)
        dtype, comps = VALUE_TYPES[vt]
        if parent:
            src = by_unique.get(parent)
            if src is None:
                b.fail(f"corrupt file: grid '{name}' instances unknown grid '{parent}'")
            origins, values, active, tiles, bg = src
        else:
            tr = _TreeReader(b, dtype, comps, half, comp)
            tr.topology()
            origins, values, active = tr.buffers()
            tiles, bg = tr.tiles, tr.bg
            by_unique[unique] = (origins, values, active, tiles, bg)
        if has_offsets and b.pos != epos:
            b.fail(f"corrupt file: grid '{name}' ends at byte {b.pos}, its descriptor says {epos}")
        if want and not header_only:
            grids.append(VdbGrid(name=name, origins=origins, values=values, active=active,
                                 background=bg, grid_class=desc["grid_class"],
                                 voxel_size=tuple(float(v) for v in vs),
                                 translation=tuple(float(v) for v in t), metadata=meta,
                                 tiles=list(tiles), value_type=vt, half=half, map_type=mtype,
                                 compression=comp))
            if only is not None:
                break
    if header_only:
        return dict(version=version, library=lib, uuid=uid, metadata=file_meta, grids=descs)
    if only is not None and not grids:
        names = ", ".join(repr(d["name"]) for d in descs) or "none"
        raise VdbFileError(f"{path}: no grid named '{only}' (the file's grids: {names})", path)
    return dict(version=version, library=lib, uuid=uid, metadata=file_meta, grids=grids)

